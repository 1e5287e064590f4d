//! The command line: `shearwarp render | info | phantom | diff | compare | view`, one file
//! per subcommand.
//!
//! Usage errors exit with code 2, data errors with code 1; nothing panics on bad input and no
//! output is left half-written.

use clap::{Parser, Subcommand};

use shearwarp::{Error, Result};

/// `println!` that returns an error rather than panicking when stdout is closed (a reader
/// such as `head` that stops early).
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout(), $($t)*).map_err(|e| shearwarp::Error::io("<stdout>", e))?
    }};
}

mod animation;
#[cfg(feature = "viewer")]
mod command;
mod compare;
mod diff;
mod info;
mod phantom;
mod render;
mod scene_args;
#[cfg(feature = "viewer")]
mod view;

#[derive(Parser)]
#[command(
    name = "shearwarp",
    version,
    about = "Shear-warp volume renderer (Lacroute & Levoy 1994)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Render a volume (or, with no VOLUME, the built-in brainsmall.den demo) to PNG or EXR.
    Render(Box<render::RenderArgs>),
    /// Print a volume's dimensions, type, spacing, value range and a short histogram.
    Info(info::InfoArgs),
    /// Write a standard test volume: marschner-lobb, shepp-logan, sphere or slab.
    Phantom(phantom::PhantomArgs),
    /// Compare two images (PNG or PGM) as grey levels 0..255: RMSE, mean and max difference.
    Diff(diff::DiffArgs),
    /// Error against run time: shear-warp and ray-caster settings against the reference ray
    /// caster, on axis-aligned, 45° and oblique views and the scene's own; prints a table, writes CSV and SVG.
    Compare(Box<compare::CompareArgs>),
    /// A window to turn the volume in by hand: drag to rotate, wheel to zoom; refined once
    /// the view rests. `h` in the window (or `view --help`) lists the keys.
    #[cfg(feature = "viewer")]
    View(Box<view::ViewArgs>),
}

/// Runs the CLI and returns the process exit code.
pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() { 2 } else { 0 };
        }
    };
    let res = match cli.cmd {
        Cmd::Render(a) => render::render(*a),
        Cmd::Info(a) => info::info(a),
        Cmd::Phantom(a) => phantom::phantom(a),
        Cmd::Diff(a) => diff::diff(a),
        Cmd::Compare(a) => compare::compare(*a),
        #[cfg(feature = "viewer")]
        Cmd::View(a) => view::view(*a),
    };
    match res {
        Ok(()) => 0,
        // The reader of our output went away: stop quietly, as a pipeline expects.
        Err(Error::Io { source, .. }) if source.kind() == std::io::ErrorKind::BrokenPipe => 0,
        Err(e) => {
            match hint(&e) {
                Some(h) => eprintln!("shearwarp: error: {e} ({h})"),
                None => eprintln!("shearwarp: error: {e}"),
            }
            if e.is_usage() {
                2
            } else {
                1
            }
        }
    }
}

/// What to change on the command line for errors the library reports in its own terms.
fn hint(e: &Error) -> Option<&'static str> {
    match e {
        Error::NonFinite { .. } => Some("--nan transparent|zero renders it anyway"),
        Error::TooLarge { .. } => Some("raise the limit with --max-memory, e.g. --max-memory 16G"),
        Error::UnknownFormat { .. } => Some("give --dims X,Y,Z and --type for a raw file"),
        Error::SeveralSeries { .. } => Some("pick one with --series UID"),
        _ => None,
    }
}

/// Three comma-separated values.
pub(crate) fn triple<T: std::str::FromStr>(s: &str, what: &str) -> Result<[T; 3]> {
    let v: Vec<T> = s
        .split(',')
        .map(|t| {
            t.trim()
                .parse()
                .map_err(|_| Error::invalid(format!("{what}: '{t}' is not a number")))
        })
        .collect::<Result<_>>()?;
    <[T; 3]>::try_from(v)
        .map_err(|_| Error::invalid(format!("{what} needs three comma-separated values")))
}
