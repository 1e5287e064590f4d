//! `shearwarp compare`: error against run time, against the reference ray caster.

use std::path::PathBuf;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use shearwarp::Result;

use super::scene_args::SceneArgs;

/// The options of `compare`. The scene's sampling (interpolation, supersampling, slice
/// samples), turntable and grey output do not apply: the report runs its own methods on its
/// own views, so `--help` leaves them out (they still parse, and are checked).
#[derive(Args)]
#[command(
    mut_arg("frames", |a| a.hide(true)),
    mut_arg("step_deg", |a| a.hide(true)),
    mut_arg("interp", |a| a.hide(true)),
    mut_arg("supersample", |a| a.hide(true)),
    mut_arg("slice_samples", |a| a.hide(true)),
    mut_arg("grey", |a| a.hide(true))
)]
pub(super) struct CompareArgs {
    #[command(flatten)]
    pub(super) scene: SceneArgs,
    /// Write one row per method and view to this CSV file.
    #[arg(long, value_name = "FILE")]
    pub(super) csv: Option<PathBuf>,
    /// Write an SVG plot of error against time (one per view: NAME-VIEW.svg).
    #[arg(long, value_name = "FILE.svg")]
    pub(super) plot: Option<PathBuf>,
    /// The methods to run instead of the standard ones, comma-separated: `sw` or `rc`, then any
    /// of `-nearest`, `-early`, `-ssN` and `-zM` (shear-warp: samples per voxel within slices and
    /// per slice spacing, 1 to 8), `-stepS` (ray caster, in voxels): `sw-ss4-z8,rc-step0.25`.
    /// With --shadows the standard ones are those shadows take (bilinear; the trilinear ray
    /// caster, whose reference has shadow rays).
    #[arg(long, value_name = "LIST", value_delimiter = ',')]
    pub(super) methods: Option<Vec<String>>,
    /// The reference every error is measured against: the classic ray caster (trilinear, step
    /// 1/8, f64) or the same pre-integrated (`preintegrated`: the transfer function applied to
    /// the interpolated scalar field).
    #[arg(long, value_name = "REF", default_value = "classic", value_parser = ["classic", "preintegrated"])]
    pub(super) reference: String,
    /// Timed repetitions per method and view (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub(super) reps: usize,
}

/// Runs `compare`.
pub(super) fn compare(a: CompareArgs) -> Result<()> {
    use shearwarp::report;
    let sc = a.scene.scene()?;
    let settings = sc.settings()?;
    let methods = match &a.methods {
        Some(list) => list
            .iter()
            .map(|m| report::Method::parse(m.trim()))
            .collect::<Result<Vec<_>>>()?,
        None => report::Method::standard_for(&settings),
    };
    sc.view()?; // (checked before the volume is read)
    let (vol, renderer) = sc.renderer()?;
    let views = report::standard_views(&sc.view_for(vol.direction())?)?;
    let bar = ProgressBar::new((views.len() * (1 + methods.len() * a.reps)) as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} renders {elapsed}, about {eta} left")
            .expect("template"),
    );
    let (reference, ref_name) = if a.reference == "preintegrated" {
        (
            shearwarp::RayCastSettings::preintegrated_reference(),
            "pre-integrated ",
        )
    } else {
        (shearwarp::RayCastSettings::reference(), "")
    };
    let rows = report::run(
        &renderer,
        &views,
        &settings,
        &methods,
        &reference,
        a.reps,
        &mut |p| bar.set_position(p.done),
    )?;
    bar.finish_and_clear();
    let d = vol.dims();
    out!(
        "volume {}x{}x{} image {}x{}; error against the {}reference ray caster (trilinear, step 1/8, f64); median of {} runs",
        d[0], d[1], d[2], sc.view.size[0], sc.view.size[1], ref_name, a.reps
    );
    out!("{}", report::table(&rows).trim_end());
    if let Some(p) = &a.csv {
        shearwarp::files::write_atomic(p, report::to_csv(&rows).as_bytes())?;
    }
    if let Some(p) = &a.plot {
        let stem = p.file_stem().and_then(|s| s.to_str()).unwrap_or("plot");
        for (name, _) in &views {
            let rv: Vec<_> = rows.iter().filter(|r| &r.view == name).cloned().collect();
            let out = p.with_file_name(format!("{stem}-{name}.svg"));
            let title = format!(
                "error against time, {} view, {}x{}x{}",
                name, d[0], d[1], d[2]
            );
            shearwarp::files::write_atomic(&out, report::plot_svg(&rv, &title).as_bytes())?;
        }
    }
    Ok(())
}
