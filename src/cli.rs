//! The command line: `shearwarp render | info | phantom`.
//!
//! Usage errors exit with code 2, data errors with code 1; nothing panics on bad input and no
//! output is left half-written.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use shearwarp::scene::{parse_rotation, DepthCueSpec, LightSpec, MaterialSpec, VolumeSpec};
use shearwarp::{
    load, save, save_image, Bits, Endian, Error, LoadOptions, NanPolicy, Phantom, Preset, RawSpec,
    Renderer, Result, SampleType, SaveOptions, Scene, TransferFunction, Volume,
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
    /// Compare two images (PNG or PGM) as grey levels 0..255: RMSE, mean and max difference.
    Diff(DiffArgs),
    /// Error against run time: shear-warp and ray-caster settings against the reference ray
    /// caster, on axis-aligned, 45° and oblique views; prints a table, writes CSV and SVG.
    Compare(Box<CompareArgs>),
}

#[derive(Args)]
struct DiffArgs {
    /// First image (for example VolPack's frame, volpack-x1.pgm).
    a: PathBuf,
    /// Second image (for example shearwarp's frame).
    b: PathBuf,
    /// Also write A and B side by side with their amplified difference to this PNG.
    #[arg(long, value_name = "PNG")]
    side_by_side: Option<PathBuf>,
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
struct SceneArgs {
    /// Volume file (.den, .nrrd, .nhdr, .mhd, .mha, or raw with --dims/--type); without one
    /// (and without --scene) the built-in demo renders.
    volume: Option<PathBuf>,
    /// Volume file, overriding the scene's (same as the positional VOLUME).
    #[arg(long = "volume", value_name = "PATH", conflicts_with = "volume")]
    volume_flag: Option<PathBuf>,
    /// TOML scene file holding every render parameter; the flags below override it.
    #[arg(long)]
    scene: Option<PathBuf>,
    #[command(flatten)]
    vol: VolumeArgs,
    /// Opacity transfer function, VALUE:OPACITY,...
    #[arg(long, value_name = "V:A,...")]
    opacity: Option<String>,
    /// Colour transfer function, VALUE:R:G:B,... (components in [0, 1]).
    #[arg(long, value_name = "V:R:G:B,...")]
    color: Option<String>,
    /// Opacity factor over the gradient magnitude, MAG:FACTOR,... (2D classification).
    #[arg(long, value_name = "G:A,...")]
    gradient_opacity: Option<String>,
    /// Voxels at or under this opacity are empty.
    #[arg(long)]
    min_opacity: Option<f64>,
    /// Transfer-function preset: grey, ct-bone, mr.
    #[arg(long)]
    preset: Option<String>,
    /// A directional light DX,DY,DZ[,R,G,B] (eye space, toward the light); repeat for more
    /// (up to 6). Replaces the scene's lights.
    #[arg(long, value_name = "DX,DY,DZ[,R,G,B]", allow_hyphen_values = true)]
    light: Vec<String>,
    /// No shading (drop every light).
    #[arg(long)]
    no_shading: bool,
    /// Material AMBIENT,DIFFUSE,SPECULAR,SHININESS (grey coefficients).
    #[arg(long, value_name = "A,D,S,E")]
    material: Option<String>,
    /// Two-sided lighting (|n·l|).
    #[arg(long)]
    two_sided: bool,
    /// Depth cueing FRONT,DENSITY: colour times FRONT·exp(−DENSITY·depth).
    #[arg(long, value_name = "FRONT,DENSITY")]
    depth_cue: Option<String>,
    /// No depth cueing.
    #[arg(long)]
    no_depth_cue: bool,
    /// Rotate the volume, AXIS:DEG; repeat, each applied after the ones before (replaces the
    /// scene's rotations).
    #[arg(long, value_name = "AXIS:DEG", allow_hyphen_values = true)]
    rotate: Vec<String>,
    /// Image size, N or W,H.
    #[arg(long)]
    size: Option<String>,
    /// Zoom factor (1 = the volume's largest extent spans the image).
    #[arg(long, allow_hyphen_values = true)]
    zoom: Option<f64>,
    /// composite, mip, minip or average.
    #[arg(long)]
    mode: Option<String>,
    /// Sampling within a slice: bilinear or nearest.
    #[arg(long)]
    interp: Option<String>,
    /// Early ray termination at this opacity (1.0 = off).
    #[arg(long, allow_hyphen_values = true)]
    max_opacity: Option<f32>,
    /// Intermediate-image samples per voxel along each slice axis, 1 to 8 (1 = classic
    /// shear-warp; s costs about s² times the compositing and keeps magnified views sharp).
    #[arg(long)]
    supersample: Option<usize>,
    /// Samples per slice spacing along the ray, 1 to 8 (composite mode; 1 = one per slice,
    /// m adds m − 1 trilinearly blended planes between neighbouring slices).
    #[arg(long)]
    slice_samples: Option<usize>,
    /// Background R,G,B[,A] in [0, 1], or "transparent".
    #[arg(long)]
    background: Option<String>,
    /// Write a grey (luminance) image.
    #[arg(long)]
    grey: bool,
    /// Frames of a turntable about y.
    #[arg(long)]
    frames: Option<usize>,
    /// Degrees about y between turntable frames.
    #[arg(long, allow_hyphen_values = true)]
    step_deg: Option<f64>,
    /// NaN/Inf voxels: error, transparent or zero.
    #[arg(long)]
    nan: Option<String>,
}

#[derive(Args)]
struct RenderArgs {
    #[command(flatten)]
    scene: SceneArgs,
    /// Output image (.png or .exr); with --frames > 1 the frame number is added to the name.
    #[arg(short, long, default_value = "render.png")]
    output: PathBuf,
    /// PNG bits per channel: 8 or 16.
    #[arg(long, default_value_t = 8)]
    bits: u8,
    /// Print timings: per-frame render time (median, min, max) and the preprocessing time.
    #[arg(long)]
    timing: bool,
    /// Render without writing the frames (for timing).
    #[arg(long)]
    no_write: bool,
    /// Memory limit for one render's buffers, in MiB.
    #[arg(long, default_value_t = 4096)]
    max_memory: u64,
    /// Write the resolved scene (after the flags) to this TOML file and render nothing.
    #[arg(long, value_name = "FILE")]
    write_scene: Option<PathBuf>,
}

#[derive(Args)]
struct CompareArgs {
    #[command(flatten)]
    scene: SceneArgs,
    /// Write one row per method and view to this CSV file.
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Write an SVG plot of error against time (one per view: NAME-VIEW.svg).
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
    /// Timed repetitions per method and view (the median is reported).
    #[arg(long, default_value_t = 3)]
    reps: usize,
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
/// `println!` that returns an error rather than panicking when stdout is closed (a reader
/// such as `head` that stops early).
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout(), $($t)*).map_err(|e| Error::io("<stdout>", e))?
    }};
}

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
        Cmd::Diff(a) => diff(a),
        Cmd::Compare(a) => compare(*a),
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
        Error::TooLarge { .. } => Some("raise the limit with --max-memory, in MiB"),
        Error::UnknownFormat { .. } => Some("give --dims X,Y,Z and --type for a raw file"),
        _ => None,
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
    // Straight RGBA (the scene premultiplies).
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
    Ok([rgb[0], rgb[1], rgb[2], a])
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

fn floats(s: &str, what: &str) -> Result<Vec<f64>> {
    s.split(',')
        .map(|t| {
            let v: f64 = t
                .trim()
                .parse()
                .map_err(|_| Error::invalid(format!("{what}: '{t}' is not a number")))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(Error::invalid(format!("{what}: '{t}' is not finite")))
            }
        })
        .collect()
}

/// The scene to render: the --scene file, else the demo (no volume) or defaults for the
/// given volume, with every flag applied on top.
fn resolve_scene(a: &SceneArgs) -> Result<Scene> {
    let volume = a.volume.clone().or_else(|| a.volume_flag.clone());
    let mut sc = match (&a.scene, &volume) {
        (Some(p), _) => Scene::load(p)?,
        (None, None) => Scene::demo(),
        (None, Some(_)) => Scene {
            lights: vec![LightSpec {
                direction: [0.3, 0.3, 1.0],
                color: [1.0; 3],
            }],
            ..Scene::default()
        },
    };
    if let Some(p) = volume {
        sc.volume = VolumeSpec {
            path: Some(p),
            spacing: sc.volume.spacing,
            nan: sc.volume.nan.clone(),
            ..VolumeSpec::default()
        };
    }
    let v = &a.vol;
    match (&v.dims, &v.sample_type) {
        (Some(d), Some(t)) => {
            sc.volume.dims = Some(triple(d, "--dims")?);
            SampleType::parse(t)?;
            sc.volume.sample_type = Some(t.clone());
            sc.volume.endian = Some(v.endian.clone());
            sc.volume.header_bytes = Some(v.header_bytes);
        }
        (None, None) => {}
        _ => return Err(Error::invalid("a raw file needs both --dims and --type")),
    }
    if let Some(s) = &v.spacing {
        sc.volume.spacing = Some(triple(s, "--spacing")?);
    }
    if let Some(n) = &a.nan {
        NanPolicy::parse(n)?;
        sc.volume.nan = Some(n.clone());
    }
    let t = &mut sc.transfer;
    if let Some(p) = &a.preset {
        Preset::parse(p)?;
        t.preset = Some(p.clone());
        if a.scene.is_none() && a.volume.is_none() && a.volume_flag.is_none() {
            // A preset asked for on the demo replaces its transfer function wholesale.
            t.opacity = None;
            t.color = None;
            t.gradient_opacity = None;
            t.min_opacity = None;
        }
    }
    if let Some(o) = &a.opacity {
        t.opacity = Some(
            TransferFunction::parse_opacity(o)?
                .into_iter()
                .map(|(v, a)| [v, a])
                .collect(),
        );
    }
    if let Some(c) = &a.color {
        t.color = Some(
            TransferFunction::parse_color(c)?
                .into_iter()
                .map(|(v, c)| [v, c[0], c[1], c[2]])
                .collect(),
        );
    }
    if let Some(g) = &a.gradient_opacity {
        t.gradient_opacity = Some(
            TransferFunction::parse_opacity(g)?
                .into_iter()
                .map(|(v, a)| [v, a])
                .collect(),
        );
    }
    if let Some(m) = a.min_opacity {
        t.min_opacity = Some(m);
    }
    if !a.light.is_empty() {
        sc.lights = a
            .light
            .iter()
            .map(|l| {
                let f = floats(l, "--light")?;
                match f.as_slice() {
                    [x, y, z] => Ok(LightSpec {
                        direction: [*x, *y, *z],
                        color: [1.0; 3],
                    }),
                    [x, y, z, r, g, b] => Ok(LightSpec {
                        direction: [*x, *y, *z],
                        color: [*r, *g, *b],
                    }),
                    _ => Err(Error::invalid("--light takes DX,DY,DZ or DX,DY,DZ,R,G,B")),
                }
            })
            .collect::<Result<_>>()?;
    }
    if a.no_shading {
        sc.lights.clear();
    }
    if let Some(m) = &a.material {
        let f = floats(m, "--material")?;
        let [am, d, s, e] = <[f64; 4]>::try_from(f)
            .map_err(|_| Error::invalid("--material takes AMBIENT,DIFFUSE,SPECULAR,SHININESS"))?;
        sc.material = MaterialSpec {
            ambient: [am; 3],
            diffuse: [d; 3],
            specular: [s; 3],
            shininess: e,
        };
    }
    if a.two_sided {
        sc.two_sided = true;
    }
    if let Some(d) = &a.depth_cue {
        let f = floats(d, "--depth-cue")?;
        let [front, density] = <[f64; 2]>::try_from(f)
            .map_err(|_| Error::invalid("--depth-cue takes FRONT,DENSITY"))?;
        sc.depth_cue = Some(DepthCueSpec { front, density });
    }
    if a.no_depth_cue {
        sc.depth_cue = None;
    }
    if !a.rotate.is_empty() {
        for r in &a.rotate {
            parse_rotation(r)?;
        }
        sc.view.rotate = a.rotate.clone();
    }
    if let Some(s) = &a.size {
        let (w, h) = parse_size(s)?;
        sc.view.size = [w, h];
    }
    if let Some(z) = a.zoom {
        sc.view.zoom = z;
    }
    if let Some(f) = a.frames {
        sc.view.frames = f;
    }
    if let Some(d) = a.step_deg {
        sc.view.step_deg = d;
    }
    let r = &mut sc.render;
    if let Some(m) = &a.mode {
        r.mode = m.clone();
    }
    if let Some(i) = &a.interp {
        r.interp = i.clone();
    }
    if let Some(m) = a.max_opacity {
        r.max_opacity = m;
    }
    if let Some(s) = a.supersample {
        r.supersample = s;
    }
    if let Some(m) = a.slice_samples {
        r.slice_samples = m;
    }
    if let Some(b) = &a.background {
        r.background = parse_background(b)?;
    }
    if a.grey {
        r.grey = true;
    }
    Ok(sc)
}

fn render(a: RenderArgs) -> Result<()> {
    // Validate every option before any work.
    let bits = match a.bits {
        8 => Bits::Eight,
        16 => Bits::Sixteen,
        b => return Err(Error::invalid(format!("--bits {b} must be 8 or 16"))),
    };
    let sc = resolve_scene(&a.scene)?;
    if let Some(p) = &a.write_scene {
        return shearwarp::files::write_atomic(p, sc.to_toml().as_bytes());
    }
    let format = shearwarp::output::ImageFormat::from_path(&a.output)?;
    let mut settings = sc.settings()?;
    settings.max_memory = a.max_memory.saturating_mul(1 << 20);
    let views = sc.views()?;
    let frames = views.len();
    let (w, h) = (sc.view.size[0], sc.view.size[1]);
    let opts = sc.classify_options()?;
    if let Some(p) = &sc.volume.path {
        for i in 0..frames {
            if same_file(p, &frame_path(&a.output, i, frames)) {
                return Err(Error::invalid(format!(
                    "output {} is the input volume",
                    a.output.display()
                )));
            }
        }
    }

    let t_load = Instant::now();
    let vol = sc.load_volume()?;
    let load_ms = t_load.elapsed().as_secs_f64() * 1e3;
    let stats = vol.stats(1);
    let tf = sc.transfer_function(vol.sample_type(), stats.min, stats.max)?;
    let t_class = Instant::now();
    let mut renderer = Renderer::new(&vol, &tf, opts)?;
    let class_ms = t_class.elapsed().as_secs_f64() * 1e3;
    // A turntable is a stream of frames: keep the pool's threads awake between them.
    renderer.set_thread_spin(shearwarp::render::warm::SPIN);
    // Encode the principal axes the frames need up front, so that frame times are rendering
    // only (otherwise the first frame on each axis pays for its encoding).
    let t_rle = Instant::now();
    let axes = if sc.render.mode == "composite" {
        renderer.prepare(&views, &settings)?
    } else {
        Vec::new()
    };
    let rle_ms = t_rle.elapsed().as_secs_f64() * 1e3;

    let bar = if frames > 1 && !a.timing {
        let b = ProgressBar::new(frames as u64);
        b.set_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} frames {elapsed}")
                .expect("template"),
        );
        Some(b)
    } else {
        None
    };
    // Each frame is rendered into the pixels its file needs (8-bit PNGs straight from the
    // warp, no float image), and timed so, with or without --no-write.
    use shearwarp::files::write_atomic;
    use shearwarp::output::{grey8_png_bytes, rgba8_png_bytes, save_grey};
    let png8 = format == shearwarp::output::ImageFormat::Png && bits == Bits::Eight;
    let (write, ms) = (!a.no_write, |t: Instant| t.elapsed().as_secs_f64() * 1e3);
    let mut times = Vec::with_capacity(frames);
    for (i, v) in views.iter().enumerate() {
        let out = frame_path(&a.output, i, frames);
        let t = Instant::now();
        match (png8, sc.render.grey) {
            (true, true) => {
                let img = renderer.render_as::<u8>(v, &settings)?;
                times.push(ms(t));
                if write {
                    write_atomic(&out, &grey8_png_bytes(&img)?)?;
                }
            }
            (true, false) => {
                let img = renderer.render_as::<[u8; 4]>(v, &settings)?;
                times.push(ms(t));
                if write {
                    write_atomic(&out, &rgba8_png_bytes(&img)?)?;
                }
            }
            (false, grey) => {
                let img = renderer.render(v, &settings)?;
                times.push(ms(t));
                if write && grey {
                    save_grey(&img, &out, bits)?;
                } else if write {
                    save_image(&img, &out, bits)?;
                }
            }
        }
        if let Some(b) = &bar {
            b.inc(1);
        }
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if a.timing {
        let d = vol.dims();
        times.sort_by(f64::total_cmp);
        out!(
            "ms_per_frame median {:.3} min {:.3} max {:.3}",
            times[times.len() / 2],
            times[0],
            times[times.len() - 1]
        );
        out!(
            "preprocess_ms {:.3} (classify {:.3} + rle {:.3}, axes {:?}) classified_bytes {} peak_rss_bytes {} volume {}x{}x{} image {}x{} frames {} load_ms {:.3}",
            class_ms + rle_ms,
            class_ms,
            rle_ms,
            axes,
            renderer.memory_bytes(),
            peak_rss_bytes(),
            d[0],
            d[1],
            d[2],
            w,
            h,
            frames,
            load_ms
        );
    } else if a.no_write {
        eprintln!("rendered {frames} frame(s), wrote nothing (--no-write)");
    } else if frames > 1 {
        eprintln!(
            "wrote {} frames, {} .. {}",
            frames,
            frame_path(&a.output, 0, frames).display(),
            frame_path(&a.output, frames - 1, frames).display()
        );
    } else {
        eprintln!("wrote {}", a.output.display());
    }
    Ok(())
}

fn info(a: InfoArgs) -> Result<()> {
    let vol = load_volume(&a.volume, &a.vol)?;
    let d = vol.dims();
    let s = vol.spacing();
    let st = vol.stats(16);
    out!("file      {}", a.volume.display());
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

fn grey_image(p: &Path) -> Result<image::GrayImage> {
    let img = image::open(p).map_err(|e| Error::format(p, format!("cannot read image: {e}")))?;
    Ok(img.to_luma8())
}

fn diff(a: DiffArgs) -> Result<()> {
    let (x, y) = (grey_image(&a.a)?, grey_image(&a.b)?);
    if x.dimensions() != y.dimensions() {
        return Err(Error::invalid(format!(
            "images differ in size: {:?} and {:?}",
            x.dimensions(),
            y.dimensions()
        )));
    }
    let n = x.len() as f64;
    let (mut se, mut sum_a, mut sum_b, mut max) = (0.0f64, 0.0f64, 0.0f64, 0u8);
    for (p, q) in x.pixels().zip(y.pixels()) {
        let d = p[0] as f64 - q[0] as f64;
        se += d * d;
        sum_a += p[0] as f64;
        sum_b += q[0] as f64;
        max = max.max(p[0].abs_diff(q[0]));
    }
    out!(
        "rmse {:.3} grey levels; mean {:.2} vs {:.2}; max abs diff {max}; {}x{} pixels",
        (se / n).sqrt(),
        sum_a / n,
        sum_b / n,
        x.width(),
        x.height()
    );
    if let Some(out) = &a.side_by_side {
        let (w, h) = x.dimensions();
        let mut s = image::GrayImage::new(3 * w, h);
        for (px, py, p) in x.enumerate_pixels() {
            let q = y.get_pixel(px, py)[0];
            s.put_pixel(px, py, *p);
            s.put_pixel(px + w, py, image::Luma([q]));
            let d = (128.0 + 4.0 * (q as f64 - p[0] as f64)).clamp(0.0, 255.0) as u8;
            s.put_pixel(px + 2 * w, py, image::Luma([d]));
        }
        let mut bytes = std::io::Cursor::new(Vec::new());
        s.write_to(&mut bytes, image::ImageFormat::Png)
            .map_err(|e| Error::invalid(format!("PNG encoding failed: {e}")))?;
        shearwarp::files::write_atomic(out, bytes.get_ref())?;
    }
    Ok(())
}

fn compare(a: CompareArgs) -> Result<()> {
    use shearwarp::report;
    let sc = resolve_scene(&a.scene)?;
    let settings = sc.settings()?;
    let views = report::standard_views(&sc.view()?)?;
    let (vol, renderer) = sc.renderer()?;
    let methods = report::Method::standard();
    let bar = ProgressBar::new((views.len() * (1 + methods.len() * a.reps)) as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} renders {elapsed}").expect("template"),
    );
    let rows = report::run(&renderer, &views, &settings, &methods, a.reps, &mut |p| {
        bar.set_position(p.done)
    })?;
    bar.finish_and_clear();
    let d = vol.dims();
    out!(
        "volume {}x{}x{} image {}x{}; error against the reference ray caster (trilinear, step 1/8, f64); median of {} runs",
        d[0], d[1], d[2], sc.view.size[0], sc.view.size[1], a.reps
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

/// Peak resident set size of this process (VmHWM from /proc/self/status; 0 where unknown).
fn peak_rss_bytes() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<u64>().ok())
        })
        .map_or(0, |kb| kb * 1024)
}
