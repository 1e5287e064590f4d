//! The command line: `shearwarp render | info | phantom`.
//!
//! Usage errors exit with code 2, data errors with code 1; nothing panics on bad input and no
//! output is left half-written.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use shearwarp::{
    demo_volume, load, save, save_image, Axis, Bits, Endian, Error, Interp, LoadOptions, Mode,
    NanPolicy, Phantom, Preset, RawSpec, RenderSettings, Renderer, Result, SampleType, SaveOptions,
    TransferFunction, View, Volume,
};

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
    Render(Box<RenderArgs>),
    /// Print a volume's dimensions, type, spacing, value range and a short histogram.
    Info(InfoArgs),
    /// Write a standard test volume: marschner-lobb, shepp-logan, sphere or slab.
    Phantom(PhantomArgs),
}

#[derive(Args, Clone)]
struct VolumeArgs {
    /// Dimensions X,Y,Z of a raw file (reads the file as raw).
    #[arg(long, value_name = "X,Y,Z")]
    dims: Option<String>,
    /// Sample type of a raw file: u8, u16, i16, f32.
    #[arg(long = "type", value_name = "TYPE")]
    sample_type: Option<String>,
    /// Byte order of a raw file: little or big.
    #[arg(long, default_value = "little")]
    endian: String,
    /// Bytes to skip at the start of a raw file.
    #[arg(long, default_value_t = 0)]
    header_bytes: u64,
    /// Override the voxel spacing.
    #[arg(long, value_name = "X,Y,Z")]
    spacing: Option<String>,
}

#[derive(Args)]
struct RenderArgs {
    /// Volume file (.den, .nrrd, .nhdr, .mhd, .mha, or raw with --dims/--type).
    volume: Option<PathBuf>,
    #[command(flatten)]
    vol: VolumeArgs,
    /// Output image (.png or .exr); with --frames > 1 the frame number is added to the name.
    #[arg(short, long, default_value = "render.png")]
    output: PathBuf,
    /// Opacity transfer function, VALUE:OPACITY,...
    #[arg(long, value_name = "V:A,...")]
    opacity: Option<String>,
    /// Colour transfer function, VALUE:R:G:B,... (components in [0, 1]).
    #[arg(long, value_name = "V:R:G:B,...")]
    color: Option<String>,
    /// Transfer-function preset: grey, ct-bone, mr (the demo default is mr).
    #[arg(long)]
    preset: Option<String>,
    /// Rotate the volume, AXIS:DEGREES; repeat, each applied after the ones before.
    #[arg(long, value_name = "AXIS:DEG", allow_hyphen_values = true)]
    rotate: Vec<String>,
    /// Image size, N or W,H.
    #[arg(long, default_value = "256")]
    size: String,
    /// Zoom factor (1 = the volume's largest extent spans the image).
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    zoom: f64,
    /// composite, mip, minip or average.
    #[arg(long, default_value = "composite")]
    mode: String,
    /// Sampling within a slice: bilinear or nearest.
    #[arg(long, default_value = "bilinear")]
    interp: String,
    /// Early ray termination at this opacity (1.0 = off).
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    max_opacity: f32,
    /// Background R,G,B[,A] in [0, 1], or "transparent".
    #[arg(long, default_value = "0,0,0")]
    background: String,
    /// PNG bits per channel: 8 or 16.
    #[arg(long, default_value_t = 8)]
    bits: u8,
    /// Frames of a turntable about y.
    #[arg(long, default_value_t = 1)]
    frames: usize,
    /// Degrees about y between turntable frames.
    #[arg(long, default_value_t = 5.0, allow_hyphen_values = true)]
    step_deg: f64,
    /// Print timings: per-frame render time (median, min, max) and the preprocessing time.
    #[arg(long)]
    timing: bool,
    /// NaN/Inf voxels: error, transparent or zero.
    #[arg(long, default_value = "error")]
    nan: String,
    /// Memory limit for one render's buffers, in MiB.
    #[arg(long, default_value_t = 4096)]
    max_memory: u64,
}

#[derive(Args)]
struct InfoArgs {
    /// Volume file.
    volume: PathBuf,
    #[command(flatten)]
    vol: VolumeArgs,
}

#[derive(Args)]
struct PhantomArgs {
    /// marschner-lobb, shepp-logan, sphere or slab.
    name: String,
    /// Edge length in voxels.
    #[arg(long, default_value_t = 64)]
    size: usize,
    /// Sample type: u8, u16, i16, f32.
    #[arg(long = "type", default_value = "u8")]
    sample_type: String,
    /// Output file (.nrrd, .nhdr, .mhd, .mha, .den, .raw).
    #[arg(short, long)]
    output: PathBuf,
    /// Compress the data (gzip for NRRD, zlib for MetaImage).
    #[arg(long)]
    compress: bool,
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
        Cmd::Render(a) => render(*a),
        Cmd::Info(a) => info(a),
        Cmd::Phantom(a) => phantom(a),
    };
    match res {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("shearwarp: error: {e}");
            if e.is_usage() {
                2
            } else {
                1
            }
        }
    }
}

fn triple<T: std::str::FromStr>(s: &str, what: &str) -> Result<[T; 3]> {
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

fn load_volume(path: &Path, a: &VolumeArgs) -> Result<Volume> {
    let raw = match (&a.dims, &a.sample_type) {
        (Some(d), Some(t)) => {
            let dims: [usize; 3] = triple(d, "--dims")?;
            if dims.contains(&0) {
                return Err(Error::invalid("--dims must be positive"));
            }
            Some(RawSpec {
                dims,
                sample_type: SampleType::parse(t)?,
                endian: Endian::parse(&a.endian)?,
                header_bytes: a.header_bytes,
            })
        }
        (None, None) => None,
        _ => return Err(Error::invalid("a raw file needs both --dims and --type")),
    };
    let spacing = a
        .spacing
        .as_deref()
        .map(|s| triple::<f64>(s, "--spacing"))
        .transpose()?;
    load(path, &LoadOptions { raw, spacing })
}

fn parse_size(s: &str) -> Result<(usize, usize)> {
    let parts: Vec<&str> = s.split(',').collect();
    let n = |t: &str| {
        t.trim()
            .parse::<usize>()
            .map_err(|_| Error::invalid(format!("--size: '{t}' is not a whole number")))
    };
    match parts.as_slice() {
        [a] => Ok((n(a)?, n(a)?)),
        [a, b] => Ok((n(a)?, n(b)?)),
        _ => Err(Error::invalid("--size takes N or W,H")),
    }
}

fn parse_background(s: &str) -> Result<[f32; 4]> {
    if s == "transparent" {
        return Ok([0.0; 4]);
    }
    let v: Vec<f32> = s
        .split(',')
        .map(|t| {
            t.trim()
                .parse::<f32>()
                .map_err(|_| Error::invalid(format!("--background: '{t}' is not a number")))
        })
        .collect::<Result<_>>()?;
    let (rgb, a) = match v.as_slice() {
        [r, g, b] => ([*r, *g, *b], 1.0),
        [r, g, b, a] => ([*r, *g, *b], *a),
        _ => {
            return Err(Error::invalid(
                "--background takes R,G,B[,A] or transparent",
            ))
        }
    };
    if rgb
        .iter()
        .chain([a].iter())
        .any(|c| !(0.0..=1.0).contains(c))
    {
        return Err(Error::invalid("--background components must be in [0, 1]"));
    }
    Ok([rgb[0] * a, rgb[1] * a, rgb[2] * a, a])
}

fn frame_path(out: &Path, i: usize, frames: usize) -> PathBuf {
    if frames <= 1 {
        return out.to_path_buf();
    }
    let stem = out.file_stem().and_then(|s| s.to_str()).unwrap_or("frame");
    let ext = out.extension().and_then(|s| s.to_str()).unwrap_or("png");
    out.with_file_name(format!("{stem}_{i:04}.{ext}"))
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

fn render(a: RenderArgs) -> Result<()> {
    // Validate every option before any work.
    let (w, h) = parse_size(&a.size)?;
    let bits = match a.bits {
        8 => Bits::Eight,
        16 => Bits::Sixteen,
        b => return Err(Error::invalid(format!("--bits {b} must be 8 or 16"))),
    };
    shearwarp::output::ImageFormat::from_path(&a.output)?;
    if a.frames == 0 {
        return Err(Error::invalid("--frames must be at least 1"));
    }
    if !a.step_deg.is_finite() {
        return Err(Error::invalid("--step-deg must be a finite number"));
    }
    let settings = RenderSettings {
        mode: Mode::parse(&a.mode)?,
        interp: Interp::parse(&a.interp)?,
        max_opacity: a.max_opacity,
        background: parse_background(&a.background)?,
        max_memory: a.max_memory.saturating_mul(1 << 20),
    };
    settings.validate()?;
    let nan = NanPolicy::parse(&a.nan)?;
    let mut builder = View::builder().size(w, h).zoom(a.zoom);
    let demo = a.volume.is_none();
    let rotations: Vec<String> = if a.rotate.is_empty() && demo {
        vec!["y:130".into(), "x:-15".into()]
    } else {
        a.rotate.clone()
    };
    for r in &rotations {
        let (ax, deg) = r
            .split_once(':')
            .ok_or_else(|| Error::invalid(format!("--rotate '{r}' is not AXIS:DEGREES")))?;
        let deg: f64 = deg
            .trim()
            .parse()
            .map_err(|_| Error::invalid(format!("--rotate '{r}': '{deg}' is not a number")))?;
        builder = builder.rotate(Axis::parse(ax)?, deg);
    }
    let view0 = builder.build()?;
    if let Some(p) = &a.volume {
        for i in 0..a.frames {
            if same_file(p, &frame_path(&a.output, i, a.frames)) {
                return Err(Error::invalid(format!(
                    "output {} is the input volume",
                    a.output.display()
                )));
            }
        }
    }

    let t_load = Instant::now();
    let vol = match &a.volume {
        Some(p) => load_volume(p, &a.vol)?,
        None => {
            let mut v = demo_volume()?;
            if let Some(s) = &a.vol.spacing {
                v.set_spacing(triple(s, "--spacing")?)?;
            }
            v
        }
    };
    let load_ms = t_load.elapsed().as_secs_f64() * 1e3;
    let stats = vol.stats(1);
    let preset = match &a.preset {
        Some(p) => Preset::parse(p)?,
        None if a.opacity.is_none() && vol.sample_type() == SampleType::I16 => Preset::CtBone,
        None => Preset::Mr,
    };
    let mut tf = TransferFunction::preset(preset, stats.min, stats.max);
    if let Some(o) = &a.opacity {
        tf = tf.with_opacity(TransferFunction::parse_opacity(o)?)?;
    }
    if let Some(c) = &a.color {
        tf = tf.with_color(TransferFunction::parse_color(c)?)?;
    }
    let t_class = Instant::now();
    let renderer = Renderer::new(&vol, &tf, nan)?;
    let class_ms = t_class.elapsed().as_secs_f64() * 1e3;

    let views: Vec<View> = (0..a.frames)
        .map(|i| view0.rotated(Axis::Y, a.step_deg * i as f64))
        .collect();
    let bar = if a.frames > 1 && !a.timing {
        let b = ProgressBar::new(a.frames as u64);
        b.set_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} frames {elapsed}")
                .expect("template"),
        );
        Some(b)
    } else {
        None
    };
    let mut times = Vec::with_capacity(a.frames);
    for (i, v) in views.iter().enumerate() {
        let t = Instant::now();
        let img = renderer.render(v, &settings)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        save_image(&img, &frame_path(&a.output, i, a.frames), bits)?;
        if let Some(b) = &bar {
            b.inc(1);
        }
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if a.timing {
        let d = vol.dims();
        println!(
            "volume {}x{}x{} image {}x{} frames {} load_ms {:.3} classify_ms {:.3}",
            d[0], d[1], d[2], w, h, a.frames, load_ms, class_ms
        );
        times.sort_by(f64::total_cmp);
        println!(
            "ms_per_frame median {:.3} min {:.3} max {:.3}",
            times[times.len() / 2],
            times[0],
            times[times.len() - 1]
        );
    } else {
        let last = frame_path(&a.output, a.frames - 1, a.frames);
        if a.frames > 1 {
            eprintln!(
                "wrote {} frames, {} .. {}",
                a.frames,
                frame_path(&a.output, 0, a.frames).display(),
                last.display()
            );
        } else {
            eprintln!("wrote {}", last.display());
        }
    }
    Ok(())
}

fn info(a: InfoArgs) -> Result<()> {
    let vol = load_volume(&a.volume, &a.vol)?;
    let d = vol.dims();
    let s = vol.spacing();
    let st = vol.stats(16);
    println!("file      {}", a.volume.display());
    println!("dims      {} x {} x {}", d[0], d[1], d[2]);
    println!("type      {}", vol.sample_type().name());
    println!("spacing   {} x {} x {}", s[0], s[1], s[2]);
    println!("range     {} .. {}", st.min, st.max);
    if st.non_finite > 0 {
        println!("non-finite {}", st.non_finite);
    }
    println!("histogram ({} bins over the range):", st.histogram.len());
    let peak = st.histogram.iter().copied().max().unwrap_or(1).max(1);
    let bw = (st.max - st.min) / st.histogram.len() as f64;
    for (i, c) in st.histogram.iter().enumerate() {
        let bar = "#".repeat(((*c as f64 / peak as f64) * 40.0).ceil() as usize);
        println!("  {:>12.4} {:>10} {bar}", st.min + bw * i as f64, c);
    }
    Ok(())
}

fn phantom(a: PhantomArgs) -> Result<()> {
    let p = Phantom::parse(&a.name)?;
    let t = SampleType::parse(&a.sample_type)?;
    let vol = p.volume(a.size, t)?;
    save(
        &vol,
        &a.output,
        SaveOptions {
            endian: Endian::Little,
            compress: a.compress,
        },
    )?;
    eprintln!("wrote {} ({}^3 {})", a.output.display(), a.size, t.name());
    Ok(())
}
