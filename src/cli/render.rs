//! `shearwarp render`: a volume (or the built-in demo) to PNG or EXR, one frame or a
//! turntable, optionally timed.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use shearwarp::output::ImageFormat;
use shearwarp::{
    save_image, Bits, Error, Mode, RenderSettings, Renderer, Result, Scene, View, Volume,
};

use super::animation::{self, Animation};
use super::scene_args::SceneArgs;

/// The options of `render`.
#[derive(Args)]
pub(super) struct RenderArgs {
    #[command(flatten)]
    pub(super) scene: SceneArgs,
    /// Output image (.png or .exr); with --frames > 1 the frame number is added to the name,
    /// or put where a printf-style %03d stands (frame_%03d.png). A .gif or .apng name writes
    /// the frames as one looping animation, .mp4 through ffmpeg.
    #[arg(short, long, default_value = "render.png")]
    pub(super) output: PathBuf,
    /// Frames per second of an animation (.gif, .apng, .mp4).
    #[arg(long, default_value_t = 25.0)]
    pub(super) fps: f64,
    /// PNG bits per channel: 8 or 16.
    #[arg(long, default_value_t = 8)]
    pub(super) bits: u8,
    /// Print timings: per-frame render time (median, min, max) and the preprocessing time.
    #[arg(long)]
    pub(super) timing: bool,
    /// Render without writing the frames (for timing).
    #[arg(long)]
    pub(super) no_write: bool,
    /// Memory limit for each of the volume's samples, its classification, its encodings and
    /// one render's buffers, checked before each is allocated: a size with a unit
    /// (512M, 16G; K, M, G, T are powers of 1024), a number of MiB, or `auto`: three
    /// quarters of the machine's physical memory (4G where it cannot be read).
    #[arg(long, default_value = "auto", value_name = "SIZE")]
    pub(super) max_memory: String,
    /// Write the resolved scene (after the flags) to this TOML file and render nothing.
    #[arg(long, value_name = "FILE")]
    pub(super) write_scene: Option<PathBuf>,
}

/// Runs `render`.
pub(super) fn render(a: RenderArgs) -> Result<()> {
    // Validate every option before any work.
    let bits = match a.bits {
        8 => Bits::Eight,
        16 => Bits::Sixteen,
        b => return Err(Error::invalid(format!("--bits {b} must be 8 or 16"))),
    };
    let sc = a.scene.scene()?;
    if let Some(p) = &a.write_scene {
        // The transfer function the data chooses is recorded, so that the scene renders the
        // same picture when read back.
        let sc = match (&sc.volume.path, sc.transfer.preset) {
            (Some(_), None) => sc
                .clone()
                .with_default_transfer_recorded(&sc.load_volume()?)?,
            _ => sc,
        };
        return shearwarp::files::write_atomic(p, sc.to_toml().as_bytes());
    }
    let anim = Animation::from_path(&a.output);
    let format = match anim {
        Some(_) if bits != Bits::Eight => {
            return Err(Error::invalid(
                "animations (.gif, .apng, .mp4) are 8 bits a channel: drop --bits 16",
            ))
        }
        Some(_) if !(a.fps.is_finite() && a.fps > 0.0 && a.fps <= 1000.0) => {
            return Err(Error::invalid(format!(
                "--fps {} must be above 0 and at most 1000",
                a.fps
            )))
        }
        Some(_) => ImageFormat::Png,
        None => ImageFormat::from_path(&a.output)?,
    };
    if !a.no_write {
        shearwarp::files::check_output_dir(&a.output)?;
    }
    let mut settings = sc.settings()?;
    settings.validate_shear_warp()?;
    settings.max_memory = parse_size(&a.max_memory)?;
    // (Validated now; made again for the volume's orientation once it is loaded.)
    let frames = sc.views()?.len();
    let (w, h) = (sc.view.size[0], sc.view.size[1]);
    sc.classify_options()?;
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

    let (vol, renderer, views, t) = preprocess(&sc, &settings)?;
    let times = render_frames(&a, &sc, &renderer, &views, &settings, format, bits)?;
    if a.timing {
        print_timing(&times, &t, &renderer, vol.dims(), (w, h))?;
    } else if a.no_write {
        eprintln!("rendered {frames} frame(s), wrote nothing (--no-write)");
    } else if anim.is_some() {
        eprintln!("wrote {} ({frames} frames)", a.output.display());
    } else if frames > 1 {
        eprintln!(
            "wrote {} frames, {} .. {}",
            frames,
            frame_path(&a.output, 0, frames).display(),
            frame_path(&a.output, frames - 1, frames).display()
        );
    } else {
        eprintln!("wrote {}", frame_path(&a.output, 0, frames).display());
    }
    Ok(())
}

/// Preprocessing's timings, in ms, and the principal axes encoded.
struct Prep {
    load_ms: f64,
    class_ms: f64,
    rle_ms: f64,
    axes: Vec<usize>,
}

/// Loads and classifies the scene's volume and encodes the principal axes the views need,
/// each step timed.
fn preprocess(
    sc: &Scene,
    settings: &RenderSettings,
) -> Result<(Volume, Renderer, Vec<View>, Prep)> {
    let opts = shearwarp::ClassifyOptions {
        max_memory: Some(settings.max_memory),
        ..sc.classify_options()?
    };
    let t_load = Instant::now();
    let vol = sc.load_volume_within(Some(settings.max_memory))?;
    let load_ms = t_load.elapsed().as_secs_f64() * 1e3;
    let views = sc.views_for(vol.direction())?;
    let tf = sc.transfer_for(&vol)?;
    // Preprocessing a big volume takes seconds: a bar on a terminal (hidden elsewhere).
    let bar = ProgressBar::new(1000);
    bar.set_style(
        ProgressStyle::with_template("{msg:12} {bar:40} {percent:>3}% {elapsed}")
            .expect("template"),
    );
    let step = |msg: &'static str| {
        bar.set_message(msg);
        bar.set_position(0);
        let bar = bar.clone();
        move |f: f64| bar.set_position((f.clamp(0.0, 1.0) * 1000.0) as u64)
    };
    let t_class = Instant::now();
    let mut renderer = Renderer::with_progress(&vol, &tf, opts, &step("classifying"))?;
    let class_ms = t_class.elapsed().as_secs_f64() * 1e3;
    // A turntable is a stream of frames: keep the pool's threads awake between them.
    renderer.set_thread_spin(shearwarp::render::warm::SPIN);
    // Encode the principal axes the frames need up front, so that frame times are rendering
    // only (otherwise the first frame on each axis pays for its encoding).
    let t_rle = Instant::now();
    let axes = if sc.render.mode == Mode::Composite {
        renderer.prepare_with_progress(&views, settings, &step("encoding"))?
    } else {
        Vec::new()
    };
    let rle_ms = t_rle.elapsed().as_secs_f64() * 1e3;
    bar.finish_and_clear();

    Ok((
        vol,
        renderer,
        views,
        Prep {
            load_ms,
            class_ms,
            rle_ms,
            axes,
        },
    ))
}

/// Renders (and, unless `--no-write`, writes) every frame; returns each frame's render time
/// in ms.
fn render_frames(
    a: &RenderArgs,
    sc: &Scene,
    renderer: &Renderer,
    views: &[View],
    settings: &RenderSettings,
    format: ImageFormat,
    bits: Bits,
) -> Result<Vec<f64>> {
    let frames = views.len();
    let bar = if frames > 1 && !a.timing {
        let b = ProgressBar::new(frames as u64);
        b.set_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} frames {elapsed}, about {eta} left")
                .expect("template"),
        );
        Some(b)
    } else {
        None
    };
    // Each frame is rendered into the pixels its file needs (8-bit PNGs straight from the
    // warp, no float image), and timed so, with or without --no-write.
    use shearwarp::output::save_grey;
    let png8 = format == ImageFormat::Png && bits == Bits::Eight;
    let (write, ms) = (!a.no_write, |t: Instant| t.elapsed().as_secs_f64() * 1e3);
    let mut times = Vec::with_capacity(frames);
    let anim = Animation::from_path(&a.output);
    let mut movie: Vec<Vec<u8>> = Vec::new();
    for (i, v) in views.iter().enumerate() {
        let out = frame_path(&a.output, i, frames);
        let t = Instant::now();
        if anim.is_some() {
            // Straight RGBA8 frames, kept for the encoder (grey ones spread to RGBA).
            let rgba: Vec<u8> = if sc.render.grey {
                let img = renderer.render_as::<u8>(v, settings)?;
                times.push(ms(t));
                img.data.iter().flat_map(|&g| [g, g, g, 255]).collect()
            } else {
                let img = renderer.render_as::<[u8; 4]>(v, settings)?;
                times.push(ms(t));
                img.data.iter().flatten().copied().collect()
            };
            if write {
                movie.push(rgba);
            }
            if let Some(b) = &bar {
                b.inc(1);
            }
            continue;
        }
        match (png8, sc.render.grey) {
            (true, true) => {
                let img = renderer.render_as::<u8>(v, settings)?;
                times.push(ms(t));
                if write {
                    save_image(&img, &out, bits)?;
                }
            }
            (true, false) => {
                let img = renderer.render_as::<[u8; 4]>(v, settings)?;
                times.push(ms(t));
                if write {
                    save_image(&img, &out, bits)?;
                }
            }
            (false, grey) => {
                let img = renderer.render(v, settings)?;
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
    if let (Some(kind), true) = (anim, write) {
        let (w, h) = (sc.view.size[0] as u32, sc.view.size[1] as u32);
        animation::write(kind, &a.output, &movie, (w, h), a.fps)?;
    }
    Ok(times)
}

/// Prints `--timing`'s two lines: frame times, then preprocessing, memory and sizes.
fn print_timing(
    times: &[f64],
    t: &Prep,
    renderer: &Renderer,
    d: [usize; 3],
    (w, h): (usize, usize),
) -> Result<()> {
    let mut times = times.to_vec();
    times.sort_by(f64::total_cmp);
    out!(
        "ms_per_frame median {:.3} min {:.3} max {:.3}",
        times[times.len() / 2],
        times[0],
        times[times.len() - 1]
    );
    out!(
        "preprocess_ms {:.3} (classify {:.3} + rle {:.3}, axes {:?}) classified_bytes {} peak_rss_bytes {} volume {}x{}x{} image {}x{} frames {} load_ms {:.3} encoded_bytes {}",
        t.class_ms + t.rle_ms,
        t.class_ms,
        t.rle_ms,
        t.axes,
        renderer.memory_bytes(),
        peak_rss_bytes(),
        d[0],
        d[1],
        d[2],
        w,
        h,
        times.len(),
        t.load_ms,
        renderer.encoding_bytes()
    );
    Ok(())
}
fn frame_path(out: &Path, i: usize, frames: usize) -> PathBuf {
    if let Some(p) = animation::pattern_path(out, i) {
        return p;
    }
    if frames <= 1 || Animation::from_path(out).is_some() {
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

/// A memory size: a number with a unit K, M, G or T (powers of 1024; `B`, `iB` may follow,
/// any case), or a plain number of MiB.
pub(super) fn parse_size(s: &str) -> Result<u64> {
    let bad = || {
        Error::invalid(format!(
            "--max-memory '{s}' is not a size (examples: 512M, 16G, 4096, auto)"
        ))
    };
    let t = s.trim().to_ascii_lowercase();
    if t == "auto" {
        return Ok(physical_memory().map_or(shearwarp::settings::DEFAULT_MAX_MEMORY, |m| m / 4 * 3));
    }
    let t = t.trim_end_matches("ib").trim_end_matches('b');
    let (num, shift) = match t.char_indices().last() {
        Some((i, 'k')) => (&t[..i], 10),
        Some((i, 'm')) => (&t[..i], 20),
        Some((i, 'g')) => (&t[..i], 30),
        Some((i, 't')) => (&t[..i], 40),
        _ => (t, 20),
    };
    let v: f64 = num.trim().parse().map_err(|_| bad())?;
    if !v.is_finite() || v <= 0.0 {
        return Err(bad());
    }
    let bytes = v * (1u64 << shift) as f64;
    if bytes >= u64::MAX as f64 {
        return Err(bad());
    }
    Ok(bytes as u64)
}

/// The machine's physical memory (`MemTotal` of `/proc/meminfo`), where it can be read.
fn physical_memory() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024).filter(|&b| b > 0)
}

#[cfg(test)]
mod tests {
    use super::{parse_size, physical_memory};

    /// `auto` is three quarters of the physical memory where it is known, else the library's
    /// default; always a usable size.
    #[test]
    fn auto_is_three_quarters_of_the_physical_memory() {
        let auto = parse_size("auto").unwrap();
        assert_eq!(parse_size(" AUTO ").unwrap(), auto);
        match physical_memory() {
            Some(m) => {
                assert!(auto <= m && auto >= m / 2, "{auto} of {m}");
                assert_eq!(auto, m / 4 * 3);
            }
            None => assert_eq!(auto, shearwarp::settings::DEFAULT_MAX_MEMORY),
        }
    }

    #[test]
    fn sizes_take_units_or_mib() {
        assert_eq!(parse_size("512M").unwrap(), 512 << 20);
        assert_eq!(parse_size("16G").unwrap(), 16 << 30);
        assert_eq!(parse_size("16gib").unwrap(), 16 << 30);
        assert_eq!(parse_size("1.5G").unwrap(), 3 << 29);
        assert_eq!(parse_size("64k").unwrap(), 64 << 10);
        assert_eq!(parse_size("2T").unwrap(), 2 << 40);
        assert_eq!(parse_size("4096").unwrap(), 4096 << 20);
        for bad in ["", "G", "-1G", "0", "lots", "1e30T", "nan"] {
            assert!(parse_size(bad).is_err(), "{bad}");
        }
    }
}
