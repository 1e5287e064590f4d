//! `shearwarp info`: what a volume file holds.

use std::path::PathBuf;

use clap::Args;

use shearwarp::Result;

use super::scene_args::VolumeArgs;

/// The options of `info`.
#[derive(Args)]
pub(super) struct InfoArgs {
    /// Volume file, folder, or the DICOM files of one series.
    #[arg(required = true)]
    pub(super) volume: Vec<PathBuf>,
    #[command(flatten)]
    pub(super) vol: VolumeArgs,
}

/// Runs `info`.
pub(super) fn info(a: InfoArgs) -> Result<()> {
    let (vol, file) = a.vol.load_with_info(&a.volume)?;
    let d = vol.dims();
    let s = vol.spacing();
    let st = vol.stats(16);
    match a.volume.as_slice() {
        [one] => out!("file      {}", one.display()),
        [first, .., last] => out!(
            "files     {} .. {} ({})",
            first.display(),
            last.display(),
            a.volume.len()
        ),
        [] => {}
    }
    if let Some(f) = file.format {
        out!("format    {f:?}");
    }
    for n in &file.notes {
        out!("          {n}");
    }
    out!("dims      {} x {} x {}", d[0], d[1], d[2]);
    out!("type      {}", vol.sample_type().name());
    out!("spacing   {} x {} x {}", s[0], s[1], s[2]);
    if let Some(m) = vol.direction() {
        let axis = |a: usize| {
            // (+ 0.0: a negated zero prints as 0, not -0.)
            let c = m[a].map(|x| x + 0.0);
            format!("({:.4}, {:.4}, {:.4})", c[0], c[1], c[2])
        };
        out!(
            "axes      x {}, y {}, z {} in RAS: {}",
            axis(0),
            axis(1),
            axis(2),
            shearwarp::anatomical_letters(&m)
        );
    } else {
        out!("axes      no orientation in the file: the stored axes are taken as RAS");
    }
    out!("range     {} .. {}", st.min, st.max);
    let d = shearwarp::default_for(&vol);
    out!(
        "default   {} over {} .. {} ({})",
        d.preset.name(),
        d.lo,
        d.hi,
        d.why
    );
    out!(
        "          MIP, MinIP, average: grey window {} .. {}",
        d.window[0],
        d.window[1]
    );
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
