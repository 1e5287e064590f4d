//! Image output: PNG (8- or 16-bit RGBA) and OpenEXR (32-bit float RGBA), chosen by extension.
//!
//! Every file is written to a temporary file beside the target and renamed into place, so a
//! failed write never leaves a half-written output behind.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::warp::Image;

/// PNG bit depth.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Bits {
    /// 8 bits per channel.
    #[default]
    Eight,
    /// 16 bits per channel.
    Sixteen,
}

/// The image formats written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageFormat {
    /// PNG, straight (non-premultiplied) alpha.
    Png,
    /// OpenEXR, premultiplied alpha (the EXR convention).
    Exr,
}

impl ImageFormat {
    /// The format a path's extension names.
    pub fn from_path(path: &Path) -> Result<Self> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .as_deref()
        {
            Some("png") => Ok(ImageFormat::Png),
            Some("exr") => Ok(ImageFormat::Exr),
            _ => Err(Error::invalid(format!(
                "cannot tell the image format of '{}': use a .png or .exr name",
                path.display()
            ))),
        }
    }
}

fn temp_name(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |tmp| {
        let mut f = std::fs::File::create(tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })
}

fn write_atomic_with(path: &Path, write: impl FnOnce(&Path) -> std::io::Result<()>) -> Result<()> {
    let tmp = temp_name(path);
    let res = write(&tmp).and_then(|_| std::fs::rename(&tmp, path));
    if let Err(e) = res {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// Straight (un-premultiplied) RGBA of a premultiplied pixel, clamped to [0, 1].
pub fn unpremultiply(p: [f32; 4]) -> [f32; 4] {
    let a = p[3].clamp(0.0, 1.0);
    if a <= 0.0 {
        return [0.0; 4];
    }
    [
        (p[0] / a).clamp(0.0, 1.0),
        (p[1] / a).clamp(0.0, 1.0),
        (p[2] / a).clamp(0.0, 1.0),
        a,
    ]
}

/// Encodes an image as PNG bytes.
pub fn png_bytes(img: &Image, bits: Bits) -> Result<Vec<u8>> {
    let (w, h) = (img.width as u32, img.height as u32);
    let mut out = std::io::Cursor::new(Vec::new());
    let fmt = image::ImageFormat::Png;
    let res = match bits {
        Bits::Eight => {
            let buf: Vec<u8> = img
                .data
                .iter()
                .flat_map(|&p| unpremultiply(p).map(|c| (c * 255.0).round() as u8))
                .collect();
            image::RgbaImage::from_raw(w, h, buf)
                .expect("buffer size")
                .write_to(&mut out, fmt)
        }
        Bits::Sixteen => {
            let buf: Vec<u16> = img
                .data
                .iter()
                .flat_map(|&p| unpremultiply(p).map(|c| (c * 65535.0).round() as u16))
                .collect();
            image::ImageBuffer::<image::Rgba<u16>, _>::from_raw(w, h, buf)
                .expect("buffer size")
                .write_to(&mut out, fmt)
        }
    };
    res.map_err(|e| Error::invalid(format!("PNG encoding failed: {e}")))?;
    Ok(out.into_inner())
}

/// Writes `img` to `path` (format from the extension; `bits` applies to PNG).
pub fn save_image(img: &Image, path: &Path, bits: Bits) -> Result<()> {
    match ImageFormat::from_path(path)? {
        ImageFormat::Png => write_atomic(path, &png_bytes(img, bits)?),
        ImageFormat::Exr => write_atomic_with(path, |tmp| {
            let w = img.width;
            exr::prelude::write_rgba_file(tmp, img.width, img.height, |x, y| {
                let p = img.data[y * w + x];
                (p[0], p[1], p[2], p[3])
            })
            .map_err(|e| std::io::Error::other(e.to_string()))
        }),
    }
}

/// Luminance (Rec. 601 weights) of a premultiplied pixel, as composited (alpha ignored: use
/// an opaque background).
pub fn luminance(p: [f32; 4]) -> f32 {
    (0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]).clamp(0.0, 1.0)
}

/// Encodes an image's luminance as a grey PNG.
pub fn grey_png_bytes(img: &Image, bits: Bits) -> Result<Vec<u8>> {
    let (w, h) = (img.width as u32, img.height as u32);
    let mut out = std::io::Cursor::new(Vec::new());
    let fmt = image::ImageFormat::Png;
    let res = match bits {
        Bits::Eight => image::GrayImage::from_raw(
            w,
            h,
            img.data
                .iter()
                .map(|&p| (luminance(p) * 255.0).round() as u8)
                .collect(),
        )
        .expect("buffer size")
        .write_to(&mut out, fmt),
        Bits::Sixteen => image::ImageBuffer::<image::Luma<u16>, _>::from_raw(
            w,
            h,
            img.data
                .iter()
                .map(|&p| (luminance(p) * 65535.0).round() as u16)
                .collect::<Vec<u16>>(),
        )
        .expect("buffer size")
        .write_to(&mut out, fmt),
    };
    res.map_err(|e| Error::invalid(format!("PNG encoding failed: {e}")))?;
    Ok(out.into_inner())
}

/// Writes the luminance of `img` as a grey PNG, or (for `.exr`) the full float image.
pub fn save_grey(img: &Image, path: &Path, bits: Bits) -> Result<()> {
    match ImageFormat::from_path(path)? {
        ImageFormat::Png => write_atomic(path, &grey_png_bytes(img, bits)?),
        ImageFormat::Exr => save_image(img, path, bits),
    }
}
