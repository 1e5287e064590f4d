//! Turntables as one file: an animated GIF or PNG, or an MP4 through ffmpeg; and numbered
//! frames named by a `%03d`-style pattern.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use shearwarp::files::write_atomic;
use shearwarp::{Error, Result};

/// How `-o` asks for the frames to be written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Animation {
    /// An animated GIF (`.gif`).
    Gif,
    /// An animated PNG (`.apng`).
    Apng,
    /// An H.264 MP4 (`.mp4`), encoded by ffmpeg.
    Mp4,
}

impl Animation {
    /// The animation a name asks for, if any.
    pub(super) fn from_path(p: &Path) -> Option<Animation> {
        match p
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .as_deref()
        {
            Some("gif") => Some(Animation::Gif),
            Some("apng") => Some(Animation::Apng),
            Some("mp4") => Some(Animation::Mp4),
            _ => None,
        }
    }
}

/// Frame `i`'s file for a name holding a printf-style number (`frame_%03d.png`, `f%d.png`),
/// if it holds one.
pub(super) fn pattern_path(out: &Path, i: usize) -> Option<PathBuf> {
    let name = out.file_name()?.to_str()?;
    let start = name.find('%')?;
    let rest = &name[start + 1..];
    let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
    if !rest[digits.len()..].starts_with('d') {
        return None;
    }
    let width: usize = digits.trim_start_matches('0').parse().unwrap_or(0);
    let number = if digits.starts_with('0') || digits.is_empty() {
        format!("{i:0width$}")
    } else {
        format!("{i:width$}")
    };
    let file = format!("{}{number}{}", &name[..start], &rest[digits.len() + 1..]);
    Some(out.with_file_name(file))
}

/// Writes `frames` (straight RGBA, `w` x `h` each) as one animation at `fps` frames a
/// second, looping, through a temporary file renamed into place.
pub(super) fn write(
    kind: Animation,
    out: &Path,
    frames: &[Vec<u8>],
    (w, h): (u32, u32),
    fps: f64,
) -> Result<()> {
    match kind {
        Animation::Gif => write_atomic(out, &gif(frames, (w, h), fps)?),
        Animation::Apng => write_atomic(out, &apng(frames, (w, h), fps)?),
        Animation::Mp4 => mp4(out, frames, (w, h), fps),
    }
}

fn gif(frames: &[Vec<u8>], (w, h): (u32, u32), fps: f64) -> Result<Vec<u8>> {
    use image::codecs::gif::{GifEncoder, Repeat};
    use image::{Delay, Frame, RgbaImage};
    let err = |e: image::ImageError| Error::invalid(format!("GIF encoding failed: {e}"));
    let mut bytes = Vec::new();
    {
        // Speed 10 of 1..30: quantisation good enough for a turntable, and quick.
        let mut enc = GifEncoder::new_with_speed(&mut bytes, 10);
        enc.set_repeat(Repeat::Infinite).map_err(err)?;
        let delay = Delay::from_numer_denom_ms(1000, fps.round().max(1.0) as u32);
        for f in frames {
            let img = RgbaImage::from_raw(w, h, f.clone()).expect("a frame of w x h RGBA");
            enc.encode_frame(Frame::from_parts(img, 0, 0, delay))
                .map_err(err)?;
        }
    }
    Ok(bytes)
}

fn apng(frames: &[Vec<u8>], (w, h): (u32, u32), fps: f64) -> Result<Vec<u8>> {
    let err = |e: png::EncodingError| Error::invalid(format!("APNG encoding failed: {e}"));
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, w, h);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_animated(frames.len() as u32, 0).map_err(err)?;
        // Delays as a fraction of a second: 1/fps to the millisecond.
        let (num, den) = ((1000.0 / fps).round().clamp(1.0, 65535.0) as u16, 1000u16);
        enc.set_frame_delay(num, den).map_err(err)?;
        let mut writer = enc.write_header().map_err(err)?;
        for f in frames {
            writer.write_image_data(f).map_err(err)?;
        }
        writer.finish().map_err(err)?;
    }
    Ok(bytes)
}

/// Pipes the frames to ffmpeg (H.264 in MP4, yuv420p so that players take it), into a
/// temporary file renamed into place.
fn mp4(out: &Path, frames: &[Vec<u8>], (w, h): (u32, u32), fps: f64) -> Result<()> {
    let name = out
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("out.mp4");
    let tmp = out.with_file_name(format!(".{name}.tmp-{}.mp4", std::process::id()));
    let spawned = Command::new("ffmpeg")
        .args([
            "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgba", "-s",
        ])
        .arg(format!("{w}x{h}"))
        .arg("-r")
        .arg(format!("{fps}"))
        .args(["-i", "-", "-an", "-pix_fmt", "yuv420p"])
        // Even sizes, as yuv420p needs.
        .args(["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-f", "mp4"])
        .arg(&tmp)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn();
    let mut child = match spawned {
        Ok(c) => c,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(Error::invalid(format!(
                "writing {} needs ffmpeg, which is not installed (or not on PATH); write a .gif or .apng, or numbered frames (frame_%03d.png)",
                out.display()
            )))
        }
        Err(e) => return Err(Error::io("ffmpeg", e)),
    };
    let mut stdin = child.stdin.take().expect("piped");
    let fed = frames.iter().try_for_each(|f| stdin.write_all(f));
    drop(stdin);
    let done = child
        .wait_with_output()
        .map_err(|e| Error::io("ffmpeg", e))?;
    if !done.status.success() || fed.is_err() {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::format(
            out,
            format!(
                "ffmpeg failed ({}): {}",
                done.status,
                String::from_utf8_lossy(&done.stderr).trim()
            ),
        ));
    }
    std::fs::rename(&tmp, out).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(out, e)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_number_frames_as_printf_does() {
        let p = |s: &str, i| pattern_path(Path::new(s), i).map(|p| p.display().to_string());
        assert_eq!(
            p("out/frame_%03d.png", 7).as_deref(),
            Some("out/frame_007.png")
        );
        assert_eq!(p("f%d.exr", 12).as_deref(), Some("f12.exr"));
        assert_eq!(p("f%4d.png", 3).as_deref(), Some("f   3.png"));
        assert_eq!(p("turn.png", 1), None);
        assert_eq!(p("100%.png", 1), None);
    }
}
