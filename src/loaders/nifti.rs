//! NIfTI-1 and NIfTI-2 (`.nii`, `.nii.gz`, and the `.hdr`/`.img` pair), either byte order.
//!
//! A reader of our own rather than the `nifti` crate: the format is a fixed binary header
//! (348 bytes in NIfTI-1, 540 in NIfTI-2), and reading it here keeps every size the header
//! claims checked against the bytes present before anything is allocated, with errors that
//! name the field, without the crate's `ndarray` dependency tree.
//!
//! The first volume of a 4D file is read, or the one `LoadOptions::frame` names. Sample types the renderer does not store are
//! converted: i8 to i16; i32 and u32 to i16 or u16 when every value fits, else f32; f64 to
//! f32. A non-identity `scl_slope`/`scl_inter` is applied, to i16 when every scaled value is
//! an integer that fits, else to f32. The spacing is `pixdim[1..=3]` in the units of
//! `xyzt_units`; the orientation is the sform's, else the qform's (volumes render in stored
//! voxel order unless a named view asks for a side).

use std::io::Read;
use std::path::Path;

use super::header::short;
use super::samples::{read_samples, Counted, CHUNK};
use super::source::{Input, Source};
use super::{check_dims, sample_bytes};
use crate::error::{Error, Result};
use crate::volume::{Direction, SampleType, Samples, Volume};

/// The fields of a NIfTI header the reader uses, from either version.
struct Header {
    /// 1 or 2.
    version: u8,
    little: bool,
    /// `dim[1..=3]`.
    dims: [usize; 3],
    /// The volumes in the file: `dim[4..]`'s product.
    frames: u64,
    datatype: i16,
    bitpix: i16,
    pixdim: [f64; 3],
    vox_offset: u64,
    slope: f64,
    inter: f64,
    /// Data in a separate `.img` file (magic `ni1` / `ni2`).
    pair: bool,
    /// The voxel axes' directions in RAS, from the sform (preferred) or the qform, and which.
    direction: Option<(Direction, &'static str)>,
    /// `xyzt_units`' spatial part: 0 unknown, 1 metre, 2 millimetre, 3 micron.
    units: u8,
}

/// NIfTI-1's and NIfTI-2's header sizes.
const SIZE_1: usize = 348;
const SIZE_2: usize = 540;

/// Bytes a header of either version needs to be told apart (the larger one).
const PROBE: usize = SIZE_2;

/// Whether `head` (a file's first bytes, decompressed) starts a NIfTI header.
pub(super) fn looks_like(head: &[u8]) -> bool {
    let size = |b: [u8; 4]| (i32::from_le_bytes(b), i32::from_be_bytes(b));
    let Some(first) = head.get(..4) else {
        return false;
    };
    let (le, be) = size(first.try_into().expect("4 bytes"));
    let v1 = (le == SIZE_1 as i32 || be == SIZE_1 as i32)
        && matches!(head.get(344..348), Some(b"n+1\0") | Some(b"ni1\0"));
    let v2 = (le == SIZE_2 as i32 || be == SIZE_2 as i32)
        && matches!(head.get(4..8), Some(b"n+2\0") | Some(b"ni2\0"));
    v1 || v2
}

/// The first bytes of a file, decompressed when it is gzip.
pub(super) fn probe(bytes: &[u8]) -> Vec<u8> {
    if is_gzip(bytes) {
        let mut out = Vec::with_capacity(PROBE);
        let _ = flate2::read::MultiGzDecoder::new(bytes)
            .take(PROBE as u64)
            .read_to_end(&mut out);
        out
    } else {
        bytes[..bytes.len().min(PROBE)].to_vec()
    }
}

fn is_gzip(bytes: &[u8]) -> bool {
    bytes.starts_with(&[0x1f, 0x8b])
}

/// Reads volume `frame` (the first when `None`) of a NIfTI file (`bytes`, possibly
/// gzip-compressed) at `path`.
/// How it was read goes to `notes`.
pub(super) fn parse_nifti(
    src: Source,
    path: &Path,
    frame: Option<usize>,
    limit: Option<u64>,
    notes: &mut Vec<String>,
) -> Result<Volume> {
    let bytes = src.bytes;
    let head = probe(bytes);
    let h = header(&head, path)?;
    check_datatype(h.datatype, h.bitpix, path)?;
    // As many bytes as the renderer's type of the same width would need.
    let need = sample_bytes(h.dims, SampleType::U8, path)?
        .checked_mul(width(h.datatype))
        .ok_or_else(|| Error::format(path, "NIfTI dimensions overflow the address space"))?;
    super::within(need, limit, path)?;
    let t_index = frame.unwrap_or(0) as u64;
    if t_index >= h.frames {
        return Err(Error::invalid(format!(
            "{}: frame {t_index} asked for, the file holds {} volume(s) (0 to {})",
            path.display(),
            h.frames,
            h.frames - 1
        )));
    }
    let offset = (need as u64)
        .checked_mul(t_index)
        .and_then(|o| o.checked_add(h.vox_offset))
        .ok_or_else(|| Error::format(path, "NIfTI frame offset overflows"))?;
    let endian = if h.little {
        super::Endian::Little
    } else {
        super::Endian::Big
    };
    let scaled = h.slope != 1.0 || h.inter != 0.0;
    let native = native_type(h.datatype).filter(|_| !scaled);
    // The file that holds the samples: this one, or a pair's .img. An uncompressed .img
    // stored as the renderer stores it gives only its frame's bytes (in place, or read
    // straight into the samples); otherwise it is opened as a whole.
    let (img, img_file);
    let found = if h.pair {
        img = pair_data_file(path)?;
        match native {
            Some(t) if !starts_gzip(&img)? => {
                let len = std::fs::metadata(&img)
                    .map_err(|e| Error::io(&img, e))?
                    .len();
                if offset > len {
                    return Err(past_end(offset, len, &img));
                }
                // (A 4D file holds more volumes after the first.)
                short(
                    usize::try_from(len - offset).unwrap_or(usize::MAX),
                    need,
                    &img,
                )?;
                let n = (need / t.size(), t, endian);
                Found::Samples(
                    super::source::samples_at(&img, (len, offset), n, src.map_from)
                        .map_err(|e| Error::io(&img, e))?,
                )
            }
            _ => {
                img_file = Input::open(&img, src.map_from).map_err(|e| Error::io(&img, e))?;
                Found::In(img_file.source(src.map_from), img.as_path())
            }
        }
    } else {
        Found::In(src, path)
    };
    let samples = match found {
        Found::Samples(s) => s,
        Found::In(data, data_path) => {
            match (is_gzip(data.bytes), native) {
                // Stored as the renderer stores them: read in place, or decompressed
                // straight into their array.
                (false, Some(t)) => data.samples(
                    uncompressed_at(data.bytes, offset, need, data_path)?,
                    t,
                    endian,
                ),
                (true, Some(t)) => inflate_at(data, offset, need, (t, endian), data_path)?,
                // Converted: two passes over the bytes a chunk at a time (the value range,
                // then the values in the type that holds them), a gzip file decompressed
                // for each.
                (gzip, None) => {
                    let bytes = if gzip {
                        Bytes::Gzip(data, offset, need)
                    } else {
                        Bytes::Plain(data, uncompressed_at(data.bytes, offset, need, data_path)?)
                    };
                    convert(
                        |f: &mut dyn FnMut(&[u8])| bytes.each(width(h.datatype), data_path, f),
                        h.datatype,
                        h.little,
                        (h.slope, h.inter),
                    )?
                }
            }
        }
    };
    let spacing = h.pixdim.map(|p| {
        if p.is_finite() && p != 0.0 {
            p.abs()
        } else {
            1.0
        }
    });
    let mut vol = Volume::new(h.dims, spacing, samples)?;
    vol.set_direction(h.direction.map(|(d, _)| d));
    notes.push(format!(
        "NIfTI-{}, {}, {} endian{}{}",
        h.version,
        if h.pair {
            "a .hdr/.img pair"
        } else {
            "one file"
        },
        if h.little { "little" } else { "big" },
        if is_gzip(bytes) { ", gzip" } else { "" },
        h.direction.map_or(String::new(), |(_, from)| format!(
            ", orientation from the {from}"
        ))
    ));
    notes.push(
        match h.units {
            1 => "spacing in metres (xyzt_units)",
            2 => "spacing in millimetres (xyzt_units)",
            3 => "spacing in microns (xyzt_units)",
            _ => "spacing in units the file does not give (xyzt_units 0)",
        }
        .to_string(),
    );
    let stored = datatype_name(h.datatype);
    if stored != vol.sample_type().name() {
        notes.push(format!(
            "stored as {stored}, read as {}",
            vol.sample_type().name()
        ));
    }
    if h.slope != 1.0 || h.inter != 0.0 {
        notes.push(format!(
            "scl_slope {} and scl_inter {} applied",
            h.slope, h.inter
        ));
    }
    if h.frames > 1 {
        notes.push(format!(
            "volume {t_index} of {} (0 to {})",
            h.frames,
            h.frames - 1
        ));
    }
    Ok(vol)
}

/// Whether the file at `path` begins as gzip does.
fn starts_gzip(path: &Path) -> Result<bool> {
    let mut magic = [0u8; 2];
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let got = f.read(&mut magic).map_err(|e| Error::io(path, e))?;
    Ok(is_gzip(&magic[..got]))
}

/// The error for a `vox_offset` past the end of a file of `len` bytes.
fn past_end(vox_offset: u64, len: u64, path: &Path) -> Error {
    Error::format(
        path,
        format!("NIfTI vox_offset {vox_offset} is past the end of the file ({len} bytes)"),
    )
}

/// The byte offset `vox_offset` as an index into the file's bytes.
fn start_of(vox_offset: u64, path: &Path) -> Result<usize> {
    usize::try_from(vox_offset)
        .map_err(|_| Error::format(path, format!("NIfTI vox_offset {vox_offset} is too large")))
}

/// The `need` sample bytes from `vox_offset` on in an uncompressed file's bytes.
fn uncompressed_at<'a>(
    file: &'a [u8],
    vox_offset: u64,
    need: usize,
    path: &Path,
) -> Result<&'a [u8]> {
    let data = file
        .get(start_of(vox_offset, path)?..)
        .ok_or_else(|| past_end(vox_offset, file.len() as u64, path))?;
    // (A 4D file holds more volumes after the first.)
    short(data.len(), need, path)?;
    Ok(&data[..need])
}

/// Where `need` sample bytes from `vox_offset` begin and end in a file's decompressed bytes.
fn gzip_until(vox_offset: u64, need: usize, path: &Path) -> Result<(usize, usize)> {
    let start = start_of(vox_offset, path)?;
    let end = start
        .checked_add(need)
        .ok_or_else(|| Error::format(path, "NIfTI vox_offset plus the samples overflow"))?;
    Ok((start, end))
}

/// The error for gzip data that end at byte `got`, before the samples' end `end`.
fn gzip_short(got: usize, end: usize, path: &Path) -> Error {
    Error::format(
        path,
        format!(
            "gzip data decompresses to {got} bytes, the header promises samples up to byte {end}"
        ),
    )
}

/// Where a NIfTI volume's samples were found: already read (a pair's frame), or in a file's
/// bytes, to be read from them.
enum Found<'a> {
    Samples(Samples),
    In(Source<'a>, &'a Path),
}

/// The sample bytes of a file that a conversion reads twice.
enum Bytes<'a> {
    /// Uncompressed: the file and the samples' bytes in it (a mapped file's pages are
    /// released behind each chunk).
    Plain(Source<'a>, &'a [u8]),
    /// A gzip file, and the samples' offset and length in its decompressed bytes.
    Gzip(Source<'a>, u64, usize),
}

impl Bytes<'_> {
    /// Hands `f` the samples' bytes in chunks of whole samples of `w` bytes (a mapped file's
    /// pages released behind each; a gzip file decompressed from its start, one chunk at a
    /// time).
    fn each(&self, w: usize, path: &Path, f: &mut dyn FnMut(&[u8])) -> Result<()> {
        let step = CHUNK / w * w;
        match *self {
            Bytes::Plain(src, b) => {
                src.each(b, w, f);
                Ok(())
            }
            Bytes::Gzip(file, vox_offset, need) => {
                let (start, end) = gzip_until(vox_offset, need, path)?;
                let corrupt =
                    |err: std::io::Error| Error::format(path, format!("corrupt gzip data: {err}"));
                let mut stream = Counted::new(flate2::bufread::MultiGzDecoder::new(file.reader()));
                std::io::copy(&mut (&mut stream).take(start as u64), &mut std::io::sink())
                    .map_err(corrupt)?;
                let mut buf = vec![0u8; step.min(need)];
                let mut left = need;
                while left > 0 {
                    let b = &mut buf[..left.min(step)];
                    match stream.read_exact(b) {
                        Ok(()) => f(b),
                        Err(_) if stream.ended => return Err(gzip_short(stream.n, end, path)),
                        Err(err) => return Err(corrupt(err)),
                    }
                    left -= b.len();
                }
                Ok(())
            }
        }
    }
}

/// The samples from `vox_offset` on in a gzip file, decompressed straight into their array
/// (the bytes before them skipped, a chunk at a time).
fn inflate_at(
    file: Source<'_>,
    vox_offset: u64,
    need: usize,
    (t, e): (SampleType, super::Endian),
    path: &Path,
) -> Result<Samples> {
    let (start, end) = gzip_until(vox_offset, need, path)?;
    let corrupt = |err: std::io::Error| Error::format(path, format!("corrupt gzip data: {err}"));
    let mut stream = flate2::bufread::MultiGzDecoder::new(file.reader());
    let skipped = std::io::copy(&mut (&mut stream).take(start as u64), &mut std::io::sink())
        .map_err(corrupt)?;
    if skipped < start as u64 {
        return Err(gzip_short(skipped as usize, end, path));
    }
    let mut counted = Counted::new(&mut stream);
    match read_samples(&mut counted, need / t.size(), t, e) {
        Ok(s) => Ok(s),
        Err(_) if counted.ended => Err(gzip_short(start + counted.n, end, path)),
        Err(err) => Err(corrupt(err)),
    }
}

/// The sample type the renderer stores a datatype in unchanged, if any.
fn native_type(datatype: i16) -> Option<SampleType> {
    match datatype {
        2 => Some(SampleType::U8),
        4 => Some(SampleType::I16),
        512 => Some(SampleType::U16),
        16 => Some(SampleType::F32),
        _ => None,
    }
}

/// The `.img` (or `.img.gz`) beside a `.hdr`.
fn pair_data_file(path: &Path) -> Result<std::path::PathBuf> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let stem = name
        .strip_suffix(".hdr")
        .or_else(|| name.strip_suffix(".HDR"))
        .unwrap_or(name);
    for ext in ["img", "img.gz", "IMG"] {
        let p = path.with_file_name(format!("{stem}.{ext}"));
        if p.exists() {
            return Ok(p);
        }
    }
    Err(Error::format(
        path,
        format!("NIfTI header names a separate data file, but {stem}.img is missing"),
    ))
}

/// Parses the header at the start of `b` (decompressed).
fn header(b: &[u8], path: &Path) -> Result<Header> {
    if b.len() < 4 {
        return Err(Error::format(path, "file too short for a NIfTI header"));
    }
    let first: [u8; 4] = b[..4].try_into().expect("4 bytes");
    let (le, be) = (i32::from_le_bytes(first), i32::from_be_bytes(first));
    let (version, little) = match (le, be) {
        (348, _) => (1, true),
        (_, 348) => (1, false),
        (540, _) => (2, true),
        (_, 540) => (2, false),
        _ => {
            return Err(Error::format(
                path,
                format!("NIfTI sizeof_hdr is {le}, expected 348 (NIfTI-1) or 540 (NIfTI-2)"),
            ))
        }
    };
    let size = if version == 1 { SIZE_1 } else { SIZE_2 };
    if b.len() < size {
        return Err(Error::format(
            path,
            format!(
                "NIfTI-{version} header is {size} bytes, the file has only {}",
                b.len()
            ),
        ));
    }
    let r = Fields { b, little };
    let (magic, dim, datatype, bitpix, pixdim, vox_offset, slope, inter) = if version == 1 {
        (
            &b[344..348],
            std::array::from_fn::<i64, 8, _>(|i| r.i16(40 + 2 * i) as i64),
            r.i16(70),
            r.i16(72),
            std::array::from_fn::<f64, 3, _>(|i| r.f32(80 + 4 * i) as f64),
            r.f32(108) as f64,
            r.f32(112) as f64,
            r.f32(116) as f64,
        )
    } else {
        (
            &b[4..8],
            std::array::from_fn(|i| r.i64(16 + 8 * i)),
            r.i16(12),
            r.i16(14),
            std::array::from_fn(|i| r.f64(112 + 8 * i)),
            r.i64(168) as f64,
            r.f64(176),
            r.f64(184),
        )
    };
    let pair = match (version, magic) {
        (1, b"n+1\0") | (2, b"n+2\0") => false,
        (1, b"ni1\0") | (2, b"ni2\0") => true,
        _ => {
            return Err(Error::format(
                path,
                format!("NIfTI-{version} magic is {magic:?}, expected n+{version} or ni{version}"),
            ))
        }
    };
    let ndim = dim[0];
    if !(1..=7).contains(&ndim) {
        return Err(Error::format(
            path,
            format!("NIfTI dim[0] is {ndim}, expected 1 to 7"),
        ));
    }
    let mut dims = [1usize; 3];
    let mut frames = 1u64;
    for (i, d) in dim.iter().enumerate().skip(1).take(ndim as usize) {
        if *d < 1 {
            return Err(Error::format(
                path,
                format!("NIfTI dim[{i}] is {d}, not positive"),
            ));
        }
        if i <= 3 {
            dims[i - 1] = usize::try_from(*d)
                .map_err(|_| Error::format(path, format!("NIfTI dim[{i}] {d} is too large")))?;
        } else {
            frames = frames.saturating_mul(*d as u64);
        }
    }
    check_dims(dims, path)?;
    if !(vox_offset.is_finite() && vox_offset >= 0.0) {
        return Err(Error::format(
            path,
            format!("NIfTI vox_offset {vox_offset} is not a non-negative number"),
        ));
    }
    let vox_offset = vox_offset as u64;
    if !pair && vox_offset < size as u64 {
        return Err(Error::format(
            path,
            format!("NIfTI vox_offset {vox_offset} lies inside the {size}-byte header"),
        ));
    }
    // Orientation: the sform's matrix, else the qform's quaternion (with pixdim[0] as qfac).
    let (qcode, scode, quat, srow, qfac) = if version == 1 {
        (
            r.i16(252) as i32,
            r.i16(254) as i32,
            [256, 260, 264].map(|o| r.f32(o) as f64),
            [280, 296, 312].map(|o| [0, 4, 8].map(|c| r.f32(o + c) as f64)),
            r.f32(76) as f64,
        )
    } else {
        (
            r.i32(344),
            r.i32(348),
            [352, 360, 368].map(|o| r.f64(o)),
            [400, 432, 464].map(|o| [0, 8, 16].map(|c| r.f64(o + c))),
            r.f64(104),
        )
    };
    let direction = if scode > 0 {
        // Column c of the sform's 3x3 is where voxel axis c goes.
        Some((
            std::array::from_fn(|c| [srow[0][c], srow[1][c], srow[2][c]]),
            "sform",
        ))
    } else if qcode > 0 {
        let [b, c, d] = quat;
        let a = (1.0 - (b * b + c * c + d * d)).max(0.0).sqrt();
        let q = if qfac < 0.0 { -1.0 } else { 1.0 };
        let m = [
            [
                a * a + b * b - c * c - d * d,
                2.0 * (b * c - a * d),
                2.0 * (b * d + a * c),
            ],
            [
                2.0 * (b * c + a * d),
                a * a + c * c - b * b - d * d,
                2.0 * (c * d - a * b),
            ],
            [
                2.0 * (b * d - a * c),
                2.0 * (c * d + a * b),
                a * a + d * d - c * c - b * b,
            ],
        ];
        Some((
            std::array::from_fn(|col| {
                let s = if col == 2 { q } else { 1.0 };
                [m[0][col] * s, m[1][col] * s, m[2][col] * s]
            }),
            "qform",
        ))
    } else {
        None
    };
    let identity = slope == 0.0 || !slope.is_finite() || (slope == 1.0 && inter == 0.0);
    let (slope, inter) = if identity {
        (1.0, 0.0)
    } else if inter.is_finite() {
        (slope, inter)
    } else {
        return Err(Error::format(
            path,
            format!("NIfTI scl_inter {inter} is not finite"),
        ));
    };
    let units = if version == 1 {
        b[123] & 7
    } else {
        (r.i32(500) & 7) as u8
    };
    Ok(Header {
        units,
        version,
        little,
        dims,
        frames,
        datatype,
        bitpix,
        pixdim,
        vox_offset,
        slope,
        inter,
        pair,
        direction,
    })
}

/// Little- or big-endian reads of a header's fields (the offsets are inside the header,
/// whose length was checked).
struct Fields<'a> {
    b: &'a [u8],
    little: bool,
}

impl Fields<'_> {
    fn bytes<const N: usize>(&self, o: usize) -> [u8; N] {
        let mut a: [u8; N] = self.b[o..o + N]
            .try_into()
            .expect("field inside the header");
        if !self.little {
            a.reverse();
        }
        a
    }
    fn i16(&self, o: usize) -> i16 {
        i16::from_le_bytes(self.bytes(o))
    }
    fn i32(&self, o: usize) -> i32 {
        i32::from_le_bytes(self.bytes(o))
    }
    fn i64(&self, o: usize) -> i64 {
        i64::from_le_bytes(self.bytes(o))
    }
    fn f32(&self, o: usize) -> f32 {
        f32::from_le_bytes(self.bytes(o))
    }
    fn f64(&self, o: usize) -> f64 {
        f64::from_le_bytes(self.bytes(o))
    }
}

/// Checks that `datatype` is one read (u8, i8, u16, i16, u32, i32, f32, f64) and that
/// `bitpix` agrees with it.
fn check_datatype(datatype: i16, bitpix: i16, path: &Path) -> Result<()> {
    let bits = match datatype {
        2 | 256 => 8,
        4 | 512 => 16,
        8 | 16 | 768 => 32,
        64 => 64,
        other => {
            return Err(Error::format(
                path,
                format!(
                    "unsupported NIfTI datatype {other} (u8, i8, u16, i16, u32, i32, f32 and \
                     f64 are read)"
                ),
            ))
        }
    };
    if bitpix != bits {
        return Err(Error::format(
            path,
            format!("NIfTI bitpix {bitpix} does not match datatype {datatype} ({bits} bits)"),
        ));
    }
    Ok(())
}

/// The name of a datatype [`check_datatype`] accepts.
fn datatype_name(datatype: i16) -> &'static str {
    match datatype {
        2 => "u8",
        256 => "i8",
        4 => "i16",
        512 => "u16",
        8 => "i32",
        768 => "u32",
        16 => "f32",
        _ => "f64",
    }
}

/// Bytes per sample of a datatype [`check_datatype`] accepts.
fn width(datatype: i16) -> usize {
    match datatype {
        2 | 256 => 1,
        4 | 512 => 2,
        64 => 8,
        _ => 4,
    }
}

/// The samples `datatype`'s values in the file's byte order stand for, scaled by `slope` and
/// `inter` when they are not the identity, in the narrowest type the renderer stores that
/// holds them all: i16 or u16 when they are whole and in range, else f32. `each` hands its
/// callback the bytes in chunks of whole values; it is called twice (the range, then the
/// values), so nothing of the file's size is kept beside the samples.
fn convert(
    each: impl Fn(&mut dyn FnMut(&[u8])) -> Result<()>,
    datatype: i16,
    little: bool,
    (slope, inter): (f64, f64),
) -> Result<Samples> {
    let scaled = slope != 1.0 || inter != 0.0;
    let w = width(datatype);
    let value = |c: &[u8]| -> f64 {
        let mut a = [0u8; 8];
        a[..w].copy_from_slice(c);
        if !little {
            a[..w].reverse();
        }
        let x = match datatype {
            2 => a[0] as f64,
            256 => a[0] as i8 as f64,
            4 => i16::from_le_bytes([a[0], a[1]]) as f64,
            512 => u16::from_le_bytes([a[0], a[1]]) as f64,
            8 => i32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            768 => u32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            16 => f32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            _ => f64::from_le_bytes(a),
        };
        if scaled {
            x * slope + inter
        } else {
            x
        }
    };
    let integer = matches!(datatype, 2 | 256 | 4 | 512 | 8 | 768);
    // Pass 1: whether every value is whole, and their range.
    let (mut whole, mut lo, mut hi, mut n) =
        (integer || scaled, f64::INFINITY, f64::NEG_INFINITY, 0);
    each(&mut |b: &[u8]| {
        n += b.len() / w;
        for c in b.chunks_exact(w) {
            let x = value(c);
            whole &= x.fract() == 0.0;
            lo = lo.min(x);
            hi = hi.max(x);
        }
    })?;
    let fits = |a: f64, b: f64| whole && (n == 0 || (lo >= a && hi <= b));
    // Pass 2: the values in that type.
    macro_rules! collect {
        ($variant:ident, $t:ty) => {{
            let mut v: Vec<$t> = Vec::with_capacity(n);
            each(&mut |b: &[u8]| v.extend(b.chunks_exact(w).map(|c| value(c) as $t)))?;
            Samples::$variant(v.into())
        }};
    }
    Ok(if fits(i16::MIN as f64, i16::MAX as f64) {
        collect!(I16, i16)
    } else if fits(0.0, u16::MAX as f64) {
        collect!(U16, u16)
    } else {
        collect!(F32, f32)
    })
}

/// A NIfTI-1 single file (`n+1`, little endian, data at byte 352) holding `vol`: its sample
/// type, dimensions and spacing (in millimetres), no orientation (qform and sform codes 0).
pub(super) fn nifti_bytes(vol: &Volume) -> Vec<u8> {
    let mut h = vec![0u8; 352];
    let put = |h: &mut Vec<u8>, o: usize, b: &[u8]| h[o..o + b.len()].copy_from_slice(b);
    put(&mut h, 0, &(SIZE_1 as i32).to_le_bytes());
    let d = vol.dims();
    let dim: [i16; 8] = [3, d[0] as i16, d[1] as i16, d[2] as i16, 1, 1, 1, 1];
    for (i, v) in dim.iter().enumerate() {
        put(&mut h, 40 + 2 * i, &v.to_le_bytes());
    }
    let (code, bits): (i16, i16) = match vol.sample_type() {
        SampleType::U8 => (2, 8),
        SampleType::U16 => (512, 16),
        SampleType::I16 => (4, 16),
        SampleType::F32 => (16, 32),
    };
    put(&mut h, 70, &code.to_le_bytes());
    put(&mut h, 72, &bits.to_le_bytes());
    let s = vol.spacing();
    let pixdim: [f32; 8] = [
        1.0,
        s[0] as f32,
        s[1] as f32,
        s[2] as f32,
        1.0,
        1.0,
        1.0,
        1.0,
    ];
    for (i, v) in pixdim.iter().enumerate() {
        put(&mut h, 76 + 4 * i, &v.to_le_bytes());
    }
    put(&mut h, 108, &352f32.to_le_bytes());
    put(&mut h, 112, &1f32.to_le_bytes());
    h[123] = 2; // xyzt_units: millimetres
    if let Some(m) = vol.direction() {
        // sform_code 1 (scanner anatomical); srow_x, srow_y, srow_z: the index-to-RAS map.
        put(&mut h, 254, &1i16.to_le_bytes());
        for (c, axis) in m.iter().enumerate() {
            for (r, x) in axis.iter().enumerate() {
                let v = (x * s[c]) as f32;
                put(&mut h, 280 + 16 * r + 4 * c, &v.to_le_bytes());
            }
        }
    }
    put(&mut h, 148, b"written by shearwarp");
    put(&mut h, 344, b"n+1\0");
    h.extend(super::samples::encode_samples(
        vol.samples(),
        super::Endian::Little,
    ));
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_file_reads_back_and_looks_like_nifti() {
        let vol = Volume::new(
            [3, 2, 2],
            [0.5, 1.0, 2.5],
            Samples::I16((0..12).map(|i| i * 300 - 1500).collect()),
        )
        .unwrap();
        let bytes = nifti_bytes(&vol);
        assert!(looks_like(&probe(&bytes)));
        let back = parse_nifti(
            Source::memory(&bytes),
            Path::new("t.nii"),
            None,
            None,
            &mut Vec::new(),
        )
        .unwrap();
        assert_eq!(back.samples(), vol.samples());
        assert_eq!(back.spacing(), vol.spacing());
        let h = header(&bytes, Path::new("t.nii")).unwrap();
        assert_eq!((h.little, h.pair, h.vox_offset), (true, false, 352));
    }
}
