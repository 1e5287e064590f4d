//! TIFF stacks, as light-sheet and confocal microscopy write them: a multi-page TIFF (8- and
//! 16-bit grey, 32-bit float; one page a slice), or a folder of numbered 2D slices (TIFF or
//! PNG) in natural order (`slice2` before `slice10`).
//!
//! The spacing: x and y from the resolution tags (pixels per unit, so the spacing is their
//! inverse), z from ImageJ's image description (`spacing=`); both in ImageJ's `unit=` where
//! it gives one. Without them the spacing is 1. Every page or slice must have the first one's
//! size and type.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use tiff::decoder::{Decoder, DecodingResult, Limits};
use tiff::tags::Tag;
use tiff::ColorType;

use super::check_dims;
use crate::error::{Error, Result};
use crate::volume::{Samples, Volume};

/// Whether `bytes` start a TIFF file (either byte order, classic or BigTIFF).
pub(super) fn looks_like(bytes: &[u8]) -> bool {
    matches!(
        bytes.get(..4),
        Some(b"II*\0") | Some(b"MM\0*") | Some(b"II+\0") | Some(b"MM\0+")
    )
}

/// One decoded slice: its size and samples, and the stored type when it was converted.
struct Slice {
    size: (u32, u32),
    samples: Samples,
    converted: Option<&'static str>,
}

/// Reads a multi-page TIFF: one page a slice. How it was read goes to `notes`.
pub(super) fn parse_tiff(
    bytes: &[u8],
    path: &Path,
    limit: Option<u64>,
    notes: &mut Vec<String>,
) -> Result<Volume> {
    let err = |m: String| Error::format(path, m);
    let mut d = decoder(bytes, path)?;
    let mut slices = Vec::new();
    let xy = resolution_spacing(&mut d);
    let desc = d.get_tag_ascii_string(Tag::ImageDescription).ok();
    let z = desc.as_deref().and_then(|s| imagej_field(s, "spacing"));
    let unit = desc.as_deref().and_then(|s| imagej_text(s, "unit"));
    let mut used = 0usize;
    loop {
        let s = page(&mut d, path, slices.len())?;
        used += s.samples.len() * s.samples.sample_type().size();
        super::within(used, limit, path)?;
        slices.push(s);
        if !d.more_images() {
            break;
        }
        d.next_image()
            .map_err(|e| err(format!("TIFF page {}: {e}", slices.len())))?;
    }
    let spacing = [xy.0.unwrap_or(1.0), xy.1.unwrap_or(1.0), z.unwrap_or(1.0)];
    notes.push(format!("TIFF, {} page(s), one a slice", slices.len()));
    notes.push(spacing_note(xy, z));
    if let Some(u) = unit {
        notes.push(format!("spacing in {u} (ImageJ's unit=)"));
    }
    conversion_note(&slices, notes);
    stack(slices, spacing, path)
}

/// Reads a folder of numbered 2D slices, TIFF or PNG, in natural order of their names. How
/// it was read goes to `notes`.
pub(super) fn parse_folder(
    dir: &Path,
    limit: Option<u64>,
    notes: &mut Vec<String>,
) -> Result<Volume> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut files: Vec<PathBuf> = Vec::new();
    for e in entries {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        let ext = p
            .extension()
            .and_then(|x| x.to_str())
            .map(|x| x.to_ascii_lowercase());
        if matches!(ext.as_deref(), Some("tif" | "tiff" | "png")) {
            files.push(p);
        }
    }
    if files.is_empty() {
        return Err(Error::format(
            dir,
            "the folder holds no slices (.tif, .tiff or .png files)",
        ));
    }
    files.sort_by(|a, b| natural_cmp(&name(a), &name(b)));
    let mut slices = Vec::with_capacity(files.len());
    let mut xy = (None, None);
    let mut used = 0usize;
    for (k, f) in files.iter().enumerate() {
        let bytes = std::fs::read(f).map_err(|e| Error::io(f, e))?;
        let s = if looks_like(&bytes) {
            let mut d = decoder(&bytes, f)?;
            if k == 0 {
                xy = resolution_spacing(&mut d);
            }
            page(&mut d, f, 0)?
        } else {
            png_slice(&bytes, f)?
        };
        used += s.samples.len() * s.samples.sample_type().size();
        super::within(used, limit, dir)?;
        slices.push(s);
    }
    notes.push(format!(
        "a folder of {} slices, {} .. {}",
        files.len(),
        name(&files[0]),
        name(&files[files.len() - 1])
    ));
    notes.push(spacing_note(xy, None));
    conversion_note(&slices, notes);
    stack(slices, [xy.0.unwrap_or(1.0), xy.1.unwrap_or(1.0), 1.0], dir)
}

/// Where the spacing came from.
fn spacing_note(xy: (Option<f64>, Option<f64>), z: Option<f64>) -> String {
    let from = |v: Option<f64>, src: &str| match v {
        Some(_) => src.to_string(),
        None => "1 (not given)".to_string(),
    };
    format!(
        "spacing: x and y {}, z {}",
        from(xy.0.and(xy.1), "from the resolution tags"),
        from(z, "from ImageJ's spacing=")
    )
}

fn name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Compares names with runs of digits as numbers: `slice2` before `slice10`.
fn natural_cmp(a: &str, b: &str) -> std::cmp::Ordering {
    fn parts(s: &str) -> Vec<(bool, String)> {
        let mut out: Vec<(bool, String)> = Vec::new();
        for c in s.chars() {
            let digit = c.is_ascii_digit();
            match out.last_mut() {
                Some((d, run)) if *d == digit => run.push(c),
                _ => out.push((digit, c.to_string())),
            }
        }
        out
    }
    let (pa, pb) = (parts(a), parts(b));
    for (x, y) in pa.iter().zip(&pb) {
        let o = match (x.0, y.0) {
            (true, true) => {
                let (tx, ty) = (x.1.trim_start_matches('0'), y.1.trim_start_matches('0'));
                tx.len().cmp(&ty.len()).then_with(|| tx.cmp(ty))
            }
            _ => x.1.cmp(&y.1),
        };
        if o.is_ne() {
            return o;
        }
    }
    pa.len().cmp(&pb.len()).then_with(|| a.cmp(b))
}

fn decoder<'a>(bytes: &'a [u8], path: &Path) -> Result<Decoder<Cursor<&'a [u8]>>> {
    let mut limits = Limits::default();
    // A page is bounded by the file's own bytes (uncompressed it cannot be larger; LZW and
    // deflate can, so allow what a page of 16-bit samples of the file's area could be).
    limits.decoding_buffer_size = limits
        .decoding_buffer_size
        .max(bytes.len().saturating_mul(8));
    Decoder::new(Cursor::new(bytes))
        .map(|d| d.with_limits(limits))
        .map_err(|e| Error::format(path, format!("not a readable TIFF: {e}")))
}

/// The current page as a slice: 8- or 16-bit grey, or 32-bit float grey.
fn page(d: &mut Decoder<Cursor<&[u8]>>, path: &Path, k: usize) -> Result<Slice> {
    let err = |m: String| Error::format(path, format!("TIFF page {k}: {m}"));
    let size = d.dimensions().map_err(|e| err(e.to_string()))?;
    let colour = d.colortype().map_err(|e| err(e.to_string()))?;
    if !matches!(colour, ColorType::Gray(8 | 16 | 32)) {
        return Err(err(format!(
            "{colour:?} pixels; 8- and 16-bit grey and 32-bit float grey are read"
        )));
    }
    let mut converted = None;
    // 32-bit integers become f32 (exact to 2^24), as NIfTI's do.
    let samples = match d.read_image().map_err(|e| err(e.to_string()))? {
        DecodingResult::U8(v) => Samples::U8(v.into()),
        DecodingResult::U16(v) => Samples::U16(v.into()),
        DecodingResult::I16(v) => Samples::I16(v.into()),
        DecodingResult::F32(v) => Samples::F32(v.into()),
        DecodingResult::U32(v) => {
            converted = Some("u32");
            Samples::F32(v.into_iter().map(|x| x as f32).collect())
        }
        DecodingResult::I32(v) => {
            converted = Some("i32");
            Samples::F32(v.into_iter().map(|x| x as f32).collect())
        }
        _ => {
            return Err(err(
                "a sample format other than u8, u16, i16, u32, i32 or f32".into(),
            ))
        }
    };
    Ok(Slice {
        size,
        samples,
        converted,
    })
}

/// A PNG slice, as 8- or 16-bit grey.
fn png_slice(bytes: &[u8], path: &Path) -> Result<Slice> {
    let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Png)
        .map_err(|e| Error::format(path, format!("not a readable PNG: {e}")))?;
    let size = (img.width(), img.height());
    let samples = match img {
        image::DynamicImage::ImageLuma8(g) => Samples::U8(g.into_raw().into()),
        image::DynamicImage::ImageLuma16(g) => Samples::U16(g.into_raw().into()),
        other => {
            return Err(Error::format(
                path,
                format!(
                    "{:?} pixels; 8- and 16-bit grey PNG slices are read",
                    other.color()
                ),
            ))
        }
    };
    Ok(Slice {
        size,
        samples,
        converted: None,
    })
}

/// Says when stored 32-bit integers were read as f32.
fn conversion_note(slices: &[Slice], notes: &mut Vec<String>) {
    if let Some(t) = slices.iter().find_map(|s| s.converted) {
        notes.push(format!("stored as {t}, read as f32"));
    }
}

/// The slices as one volume, x fastest then y then slice; every slice the first's size and
/// type.
fn stack(slices: Vec<Slice>, spacing: [f64; 3], path: &Path) -> Result<Volume> {
    let (w, h) = slices[0].size;
    let dims = [w as usize, h as usize, slices.len()];
    check_dims(dims, path)?;
    let kind = std::mem::discriminant(&slices[0].samples);
    for (k, s) in slices.iter().enumerate() {
        if s.size != (w, h) || std::mem::discriminant(&s.samples) != kind {
            return Err(Error::format(
                path,
                format!(
                    "slice {k} is {}x{} {}, slice 0 is {w}x{h} {}",
                    s.size.0,
                    s.size.1,
                    s.samples.sample_type().name(),
                    slices[0].samples.sample_type().name()
                ),
            ));
        }
    }
    macro_rules! join {
        ($variant:ident) => {
            Samples::$variant(
                slices
                    .into_iter()
                    .flat_map(|s| match s.samples {
                        Samples::$variant(v) => v.into_vec(),
                        _ => unreachable!("every slice has the first's type"),
                    })
                    .collect(),
            )
        };
    }
    let samples = match slices[0].samples {
        Samples::U8(_) => join!(U8),
        Samples::U16(_) => join!(U16),
        Samples::I16(_) => join!(I16),
        Samples::F32(_) => join!(F32),
    };
    let spacing = spacing.map(|s| if s.is_finite() && s > 0.0 { s } else { 1.0 });
    Volume::new(dims, spacing, samples)
}

/// The x and y spacing from the resolution tags (their inverse), where present.
fn resolution_spacing(d: &mut Decoder<Cursor<&[u8]>>) -> (Option<f64>, Option<f64>) {
    let mut res = |t: Tag| -> Option<f64> {
        match d.find_tag(t).ok().flatten()? {
            tiff::decoder::ifd::Value::Rational(n, q) if n > 0 && q > 0 => {
                Some(q as f64 / n as f64)
            }
            _ => None,
        }
    };
    (res(Tag::XResolution), res(Tag::YResolution))
}

/// A `key=value` line of ImageJ's image description, as text (ImageJ writes `\u00B5m` for
/// microns).
fn imagej_text(desc: &str, key: &str) -> Option<String> {
    desc.lines()
        .filter_map(|l| l.split_once('='))
        .find(|(k, _)| k.trim() == key)
        .map(|(_, v)| v.trim().replace("\\u00B5", "\u{b5}"))
        .filter(|v| !v.is_empty())
}

/// A `key=value` line of ImageJ's image description, as a number.
fn imagej_field(desc: &str, key: &str) -> Option<f64> {
    desc.lines()
        .filter_map(|l| l.split_once('='))
        .find(|(k, _)| k.trim() == key)
        .and_then(|(_, v)| v.trim().parse().ok())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_sort_in_natural_order() {
        let mut v = [
            "slice10.tif",
            "slice2.tif",
            "slice1.tif",
            "slice02b.tif",
            "a.tif",
        ];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            v,
            [
                "a.tif",
                "slice1.tif",
                "slice2.tif",
                "slice02b.tif",
                "slice10.tif"
            ]
        );
    }
}
