//! Image output: PNG (8- or 16-bit RGBA) and OpenEXR (32-bit float RGBA), chosen by extension.
//!
//! Every file is written to a temporary file beside the target and renamed into place, so a
//! failed write never leaves a half-written output behind.

use std::path::Path;

use crate::error::{Error, Result};
use crate::files::{write_atomic, write_atomic_with};
use crate::warp::{FinalPixel, Image};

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

/// Straight (un-premultiplied) RGBA of a premultiplied pixel, clamped to [0, 1].
#[inline]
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

/// `x` clamped to [0, 1] and scaled to 0..=255, rounded half away from zero: the value of
/// `(x.clamp(0.0, 1.0) * 255.0).round() as u8` (NaN gives 0), without the `roundf` call
/// and saturating conversion that costs (2-4 ns a value here, a third of a 1024² warp).
/// For 0 <= s < 2²³ the integer part `t` converts exactly and `s − t` is exact, so the
/// comparison with 0.5 decides the rounding exactly.
#[inline(always)]
pub fn unit_to_u8(x: f32) -> u8 {
    // `max` first: NaN becomes 0 (`clamp` would keep it, and NaN has no integer part).
    #[allow(clippy::manual_clamp)]
    let s = x.max(0.0).min(1.0) * 255.0;
    debug_assert!((0.0..=255.0).contains(&s));
    // SAFETY: 0 <= s <= 255, finite, so its integer part fits an i32.
    let t = unsafe { s.to_int_unchecked::<i32>() };
    (t + i32::from(s - t as f32 >= 0.5)) as u8
}

/// 8-bit luminance of a premultiplied pixel ([`luminance`]), as grey PNGs store it.
impl FinalPixel for u8 {
    #[inline(always)]
    fn from_rgba(p: [f32; 4]) -> Self {
        unit_to_u8(luminance(p))
    }
}

/// Straight 8-bit RGBA of a premultiplied pixel ([`unpremultiply`]), as RGBA PNGs store it.
impl FinalPixel for [u8; 4] {
    #[inline(always)]
    fn from_rgba(p: [f32; 4]) -> Self {
        unpremultiply(p).map(unit_to_u8)
    }
}

/// Encodes an 8-bit image (straight RGBA, as [`FinalPixel`] for `[u8; 4]` makes it) as PNG.
pub fn rgba8_png_bytes(img: &Image<[u8; 4]>) -> Result<Vec<u8>> {
    let colour = image::ExtendedColorType::Rgba8;
    encode_png(img.data.as_flattened(), img.width, img.height, colour)
}

/// Encodes an 8-bit grey image (luminance, as [`FinalPixel`] for `u8` makes it) as PNG.
pub fn grey8_png_bytes(img: &Image<u8>) -> Result<Vec<u8>> {
    encode_png(
        &img.data,
        img.width,
        img.height,
        image::ExtendedColorType::L8,
    )
}

/// PNG bytes of `bytes` (16-bit samples in native byte order), `w × h` pixels of `colour`.
fn encode_png(
    bytes: &[u8],
    w: usize,
    h: usize,
    colour: image::ExtendedColorType,
) -> Result<Vec<u8>> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(bytes, w as u32, h as u32, colour)
        .map_err(|e| Error::invalid(format!("PNG encoding failed: {e}")))?;
    Ok(out)
}

/// 16-bit samples as native-order bytes, for [`encode_png`].
fn ne_bytes(samples: impl Iterator<Item = u16>) -> Vec<u8> {
    samples.flat_map(u16::to_ne_bytes).collect()
}

/// Encodes an image as PNG bytes.
pub fn png_bytes(img: &Image, bits: Bits) -> Result<Vec<u8>> {
    match bits {
        Bits::Eight => rgba8_png_bytes(&img.convert()),
        Bits::Sixteen => {
            let buf = ne_bytes(
                img.data
                    .iter()
                    .flat_map(|&p| unpremultiply(p).map(|c| (c * 65535.0).round() as u16)),
            );
            let colour = image::ExtendedColorType::Rgba16;
            encode_png(&buf, img.width, img.height, colour)
        }
    }
}

/// The pixel types an image is saved from: those [`crate::Renderer::render`] and
/// [`crate::Renderer::render_as`] return (float premultiplied RGBA, 8-bit straight RGBA,
/// 8-bit grey).
pub trait SavePixel: FinalPixel + sealed::Sealed {
    /// Writes `img` to `path` ([`save_image`]).
    #[doc(hidden)]
    fn save(img: &Image<Self>, path: &Path, bits: Bits) -> Result<()>;
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for [f32; 4] {}
    impl Sealed for [u8; 4] {}
    impl Sealed for u8 {}
}

/// Writes `img` to `path`, through a temporary file and a rename: PNG or EXR by the
/// extension, `bits` per PNG channel. Any pixel type the renderer returns: float RGBA as
/// rendered, 8-bit RGBA or grey as [`crate::Renderer::render_as`] makes them (16-bit PNGs of
/// 8-bit pixels hold the same values, scaled by 257; EXR holds them as floats).
pub fn save_image<P: SavePixel>(img: &Image<P>, path: &Path, bits: Bits) -> Result<()> {
    P::save(img, path, bits)
}

impl SavePixel for [f32; 4] {
    fn save(img: &Image, path: &Path, bits: Bits) -> Result<()> {
        save_float(img, path, bits)
    }
}

impl SavePixel for [u8; 4] {
    fn save(img: &Image<[u8; 4]>, path: &Path, bits: Bits) -> Result<()> {
        match (ImageFormat::from_path(path)?, bits) {
            (ImageFormat::Png, Bits::Eight) => write_atomic(path, &rgba8_png_bytes(img)?),
            (ImageFormat::Png, Bits::Sixteen) => {
                let buf = ne_bytes(img.data.iter().flatten().map(|&c| c as u16 * 257));
                let colour = image::ExtendedColorType::Rgba16;
                write_atomic(path, &encode_png(&buf, img.width, img.height, colour)?)
            }
            (ImageFormat::Exr, _) => {
                // Straight 8-bit to premultiplied float, the EXR convention.
                let premultiplied = |p: &[u8; 4]| {
                    let a = p[3] as f32 / 255.0;
                    let c = |i: usize| p[i] as f32 / 255.0 * a;
                    [c(0), c(1), c(2), a]
                };
                save_float(&to_float(img, premultiplied), path, bits)
            }
        }
    }
}

impl SavePixel for u8 {
    fn save(img: &Image<u8>, path: &Path, bits: Bits) -> Result<()> {
        match (ImageFormat::from_path(path)?, bits) {
            (ImageFormat::Png, Bits::Eight) => write_atomic(path, &grey8_png_bytes(img)?),
            (ImageFormat::Png, Bits::Sixteen) => {
                let buf = ne_bytes(img.data.iter().map(|&g| g as u16 * 257));
                let colour = image::ExtendedColorType::L16;
                write_atomic(path, &encode_png(&buf, img.width, img.height, colour)?)
            }
            (ImageFormat::Exr, _) => {
                let grey = |&g: &u8| {
                    let v = g as f32 / 255.0;
                    [v, v, v, 1.0]
                };
                save_float(&to_float(img, grey), path, bits)
            }
        }
    }
}

/// An 8-bit image as the float image EXR takes, pixel by pixel.
fn to_float<P>(img: &Image<P>, f: impl Fn(&P) -> [f32; 4]) -> Image {
    Image {
        width: img.width,
        height: img.height,
        data: img.data.iter().map(f).collect(),
    }
}

fn save_float(img: &Image, path: &Path, bits: Bits) -> Result<()> {
    match ImageFormat::from_path(path)? {
        ImageFormat::Png => write_atomic(path, &png_bytes(img, bits)?),
        ImageFormat::Exr => write_atomic_with(path, |tmp| {
            let w = img.width;
            use exr::prelude::{Image as ExrImage, SpecificChannels, Vec2, WritableImage};
            let channels = SpecificChannels::rgba(|Vec2(x, y): Vec2<usize>| {
                let p = img.data[y * w + x];
                (p[0], p[1], p[2], p[3])
            });
            // Compressed in order on one thread, so that the same image is the same file
            // (in parallel, the blocks land in the order they finish).
            ExrImage::from_channels((img.width, img.height), channels)
                .write()
                .non_parallel()
                .to_file(tmp)
                .map_err(|e| std::io::Error::other(e.to_string()))
        }),
    }
}

/// Luminance (Rec. 601 weights) of a premultiplied pixel, as composited (alpha ignored: use
/// an opaque background).
#[inline]
pub fn luminance(p: [f32; 4]) -> f32 {
    (0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]).clamp(0.0, 1.0)
}

/// Encodes an image's luminance as a grey PNG.
pub fn grey_png_bytes(img: &Image, bits: Bits) -> Result<Vec<u8>> {
    match bits {
        Bits::Eight => grey8_png_bytes(&img.convert()),
        Bits::Sixteen => {
            let buf = ne_bytes(
                img.data
                    .iter()
                    .map(|&p| (luminance(p) * 65535.0).round() as u16),
            );
            encode_png(&buf, img.width, img.height, image::ExtendedColorType::L16)
        }
    }
}

/// Writes the luminance of `img` as a grey PNG, or (for `.exr`) the full float image.
pub fn save_grey(img: &Image, path: &Path, bits: Bits) -> Result<()> {
    match ImageFormat::from_path(path)? {
        ImageFormat::Png => write_atomic(path, &grey_png_bytes(img, bits)?),
        ImageFormat::Exr => save_image(img, path, bits),
    }
}
