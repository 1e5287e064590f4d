//! `shearwarp info`: what a volume file holds.

use std::path::PathBuf;

use clap::Args;

use shearwarp::Result;

use super::scene_args::VolumeArgs;

/// The options of `info`.
#[derive(Args)]
pub(super) struct InfoArgs {
    /// Volume file.
    pub(super) volume: PathBuf,
    #[command(flatten)]
    pub(super) vol: VolumeArgs,
}

/// Runs `info`.
pub(super) fn info(a: InfoArgs) -> Result<()> {
    let (vol, file) = a.vol.load_with_info(&a.volume)?;
    let d = vol.dims();
    let s = vol.spacing();
    let st = vol.stats(16);
    out!("file      {}", a.volume.display());
    if let Some(f) = file.format {
        out!("format    {f:?}");
    }
    for n in &file.notes {
        out!("          {n}");
    }
    out!("dims      {} x {} x {}", d[0], d[1], d[2]);
    out!("type      {}", vol.sample_type().name());
    out!("spacing   {} x {} x {}", s[0], s[1], s[2]);
    out!("range     {} .. {}", st.min, st.max);
    if st.non_finite > 0 {
        out!("non-finite {}", st.non_finite);
    }
    out!("histogram ({} bins over the range):", st.histogram.len());
    let peak = st.histogram.iter().copied().max().unwrap_or(1).max(1);
    let bw = (st.max - st.min) / st.histogram.len() as f64;
    for (i, c) in st.histogram.iter().enumerate() {
        let bar = "#".repeat(((*c as f64 / peak as f64) * 40.0).ceil() as usize);
        out!("  {:>12.4} {:>10} {bar}", st.min + bw * i as f64, c);
    }
    Ok(())
}
