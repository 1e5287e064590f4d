//! What the text-header formats (NRRD and MetaImage) share: the header's lines and
//! `key SEP value` fields, list and size parsing, and the data after the header (attached or
//! in a detached file, raw or compressed), checked against the sizes the header claims.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use super::samples::{read_samples, Counted};
use super::source::{samples_at, Input, Source};
use super::Endian;
use crate::error::{Error, Result};
use crate::volume::{voxel_count, SampleType, Samples};

/// Splits off a text header: returns its lines and the offset where data starts. The header
/// ends at the first empty line (or at `stop_after` returning true for a line) or at EOF.
pub(super) fn header_lines(
    bytes: &[u8],
    path: &Path,
    stop_after: impl Fn(&str) -> bool,
) -> Result<(Vec<String>, usize)> {
    let mut lines = Vec::new();
    let mut pos = 0;
    while pos < bytes.len() {
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map(|e| pos + e)
            .unwrap_or(bytes.len());
        let raw = &bytes[pos..end];
        let next = (end + 1).min(bytes.len());
        let line = std::str::from_utf8(raw)
            .map_err(|_| {
                Error::format(path, format!("header line {} is not text", lines.len() + 1))
            })?
            .trim_end_matches('\r')
            .to_string();
        if line.len() > 64 * 1024 {
            return Err(Error::format(path, "header line longer than 64 KiB"));
        }
        pos = next;
        if line.trim().is_empty() {
            return Ok((lines, pos));
        }
        let stop = stop_after(&line);
        lines.push(line);
        if stop {
            return Ok((lines, pos));
        }
        if lines.len() > 10_000 {
            return Err(Error::format(path, "header has more than 10000 lines"));
        }
    }
    Ok((lines, pos))
}

/// A header's fields: each line `key SEP value` (lines for which `skip` is true left out),
/// keys trimmed and lower-cased, values trimmed; a later line with the same key wins.
/// `format` and `form` name the format and the line's form in errors.
pub(super) fn fields(
    lines: &[String],
    sep: &str,
    skip: impl Fn(&str) -> bool,
    (format, form): (&str, &str),
    path: &Path,
) -> Result<HashMap<String, String>> {
    let mut f = HashMap::new();
    for line in lines {
        if skip(line) {
            continue;
        }
        let Some((k, v)) = line.split_once(sep) else {
            return Err(Error::format(
                path,
                format!("{format} header line '{line}' is not '{form}'"),
            ));
        };
        f.insert(k.trim().to_ascii_lowercase(), v.trim().to_string());
    }
    Ok(f)
}

pub(super) fn parse_list<T: std::str::FromStr>(v: &str, what: &str, path: &Path) -> Result<Vec<T>> {
    v.split_whitespace()
        .map(|t| {
            t.parse::<T>()
                .map_err(|_| Error::format(path, format!("{what}: '{t}' is not a number")))
        })
        .collect()
}

pub(super) fn three<T: Copy>(v: Vec<T>, what: &str, path: &Path) -> Result<[T; 3]> {
    <[T; 3]>::try_from(v.as_slice()).map_err(|_| {
        Error::format(
            path,
            format!("{what}: expected 3 values, found {}", v.len()),
        )
    })
}

pub(super) fn parse_dims(v: &str, what: &str, path: &Path) -> Result<[usize; 3]> {
    let vals: Vec<i128> = parse_list(v, what, path)?;
    let vals = three(vals, what, path)?;
    let mut dims = [0usize; 3];
    for (d, v) in dims.iter_mut().zip(vals) {
        if v <= 0 {
            return Err(Error::format(
                path,
                format!("{what}: dimensions must be positive, got {v}"),
            ));
        }
        *d = usize::try_from(v)
            .map_err(|_| Error::format(path, format!("{what}: dimension {v} is too large")))?;
    }
    voxel_count(dims).map_err(|e| Error::format(path, e.to_string()))?;
    Ok(dims)
}

pub(super) fn parse_spacing(v: &[f64], what: &str, path: &Path) -> Result<[f64; 3]> {
    let s = three(v.to_vec(), what, path)?;
    if s.iter().any(|x| !x.is_finite() || *x <= 0.0) {
        return Err(Error::format(
            path,
            format!("{what}: spacings must be positive and finite"),
        ));
    }
    Ok(s)
}

/// Refuses `have` bytes of uncompressed data where `need` are needed.
pub(super) fn short(have: usize, need: usize, path: &Path) -> Result<()> {
    if have < need {
        return Err(Error::format(
            path,
            format!(
                "data is truncated: {need} bytes needed, {have} present ({} short)",
                need - have
            ),
        ));
    }
    Ok(())
}

/// Decompresses `need` bytes of samples of type `t` in byte order `e` from `data` straight
/// into their array, a chunk at a time (never the whole decompressed stream beside the
/// samples), and refuses streams that hold fewer or more bytes than promised.
pub(super) fn inflate(
    data: Source<'_>,
    need: usize,
    comp: Compression,
    (t, e): (SampleType, Endian),
    path: &Path,
) -> Result<Samples> {
    let (name, mut stream): (_, Box<dyn Read>) = match comp {
        Compression::Gzip => (
            "gzip",
            Box::new(flate2::bufread::MultiGzDecoder::new(data.reader())),
        ),
        Compression::Zlib => (
            "zlib",
            Box::new(flate2::bufread::ZlibDecoder::new(data.reader())),
        ),
        Compression::None => unreachable!("only compressed data are inflated"),
    };
    let corrupt = |err: std::io::Error| Error::format(path, format!("corrupt {name} data: {err}"));
    let mut counted = Counted::new(&mut stream);
    match read_samples(&mut counted, need / t.size(), t, e) {
        Ok(samples) => {
            let mut one = [0u8; 1];
            if counted.read(&mut one).map_err(corrupt)? > 0 {
                return Err(Error::format(
                    path,
                    format!("{name} data holds more than the {need} bytes the header promises"),
                ));
            }
            Ok(samples)
        }
        Err(_) if counted.ended => Err(Error::format(
            path,
            format!(
                "{name} data decompresses to {} bytes, the header promises {need}",
                counted.n
            ),
        )),
        Err(err) => Err(corrupt(err)),
    }
}

#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) enum Compression {
    None,
    Gzip,
    Zlib,
}

/// `bytes` compressed as `comp` says, at the fast level every writer uses.
pub(super) fn compress(bytes: &[u8], comp: Compression) -> std::io::Result<Vec<u8>> {
    use std::io::Write;
    let level = flate2::Compression::fast();
    match comp {
        Compression::None => Ok(bytes.to_vec()),
        Compression::Gzip => {
            let mut e = flate2::write::GzEncoder::new(Vec::new(), level);
            e.write_all(bytes).and_then(|_| e.finish())
        }
        Compression::Zlib => {
            let mut e = flate2::write::ZlibEncoder::new(Vec::new(), level);
            e.write_all(bytes).and_then(|_| e.finish())
        }
    }
}

/// The data file `name` of the header at `header` (relative to the header's folder).
fn detached_path(header: &Path, name: &str) -> PathBuf {
    header.parent().unwrap_or(Path::new(".")).join(name)
}

/// Where a header's samples are: after the header in the same file, or in a file beside it.
pub(super) enum Data<'a> {
    /// The bytes after the header.
    Attached(Source<'a>),
    /// The name of the data file, relative to the header's folder, and from what size it is
    /// mapped.
    Detached(&'a str, u64),
}

/// How a text-header format names things in its errors: the format, and its field that
/// skips bytes before the samples.
pub(super) struct Names {
    pub(super) format: &'static str,
    pub(super) skip: &'static str,
}

/// The samples of type `t` and byte order `endian` a header describes: `need` bytes after a
/// skip of `skip` (−1: the last `need` bytes, uncompressed only), attached or in a detached
/// file, compressed as `comp`; short data and (unless `detached_may_trail` for a detached
/// file) bytes past the samples are refused. A detached data file is mapped; uncompressed
/// samples are read in place where they can be ([`Source::samples`]), compressed ones
/// decompressed into their array ([`inflate`]).
pub(super) fn samples(
    path: &Path,
    data: Data,
    skip: i64,
    (need, comp): (usize, Compression),
    (t, endian): (SampleType, Endian),
    names: &Names,
    detached_may_trail: bool,
) -> Result<Samples> {
    let window = |len: usize| -> Result<usize> {
        if skip == -1 && comp == Compression::None {
            Ok(len.saturating_sub(need))
        } else if skip >= 0 {
            Ok((skip as usize).min(len))
        } else {
            Err(Error::format(
                path,
                format!("{} {} {skip} is not valid", names.format, names.skip),
            ))
        }
    };
    let trailing = |data_path: &Path, have: usize, detached: bool| -> Result<()> {
        if comp == Compression::None && have > need && !(detached && detached_may_trail) {
            return Err(Error::format(
                data_path,
                format!(
                    "{} bytes follow the {} samples (the header promises {need})",
                    have - need,
                    names.format
                ),
            ));
        }
        Ok(())
    };
    match data {
        Data::Attached(src) => {
            let data = src.tail(window(src.bytes.len())?);
            if comp == Compression::None {
                short(data.bytes.len(), need, path)?;
                trailing(path, data.bytes.len(), false)?;
                return Ok(src.samples(&data.bytes[..need], t, endian));
            }
            inflate(data, need, comp, (t, endian), path)
        }
        Data::Detached(name, map_from) => {
            let p = detached_path(path, name);
            let cannot = |e: std::io::Error| {
                Error::format(
                    path,
                    format!("cannot read its data file {}: {e}", p.display()),
                )
            };
            if comp != Compression::None {
                let input = Input::open(&p, map_from).map_err(cannot)?;
                let src = input.source(map_from);
                let start = window(src.bytes.len())?;
                return inflate(src.tail(start), need, comp, (t, endian), &p);
            }
            // Uncompressed: the size checked first, then the samples read in place or
            // straight into their array.
            let len = std::fs::metadata(&p).map_err(cannot)?.len();
            let start = window(usize::try_from(len).unwrap_or(usize::MAX))?;
            let have = usize::try_from(len).unwrap_or(usize::MAX) - start;
            short(have, need, &p)?;
            trailing(&p, have, true)?;
            samples_at(
                &p,
                (len, start as u64),
                (need / t.size(), t, endian),
                map_from,
            )
            .map_err(cannot)
        }
    }
}

/// A header field that skips bytes: absent is 0.
pub(super) fn skip_field(v: Option<&str>, names: &Names, path: &Path) -> Result<i64> {
    match v {
        None => Ok(0),
        Some(s) => s.parse().map_err(|_| {
            Error::format(
                path,
                format!("{} {} '{s}' is not a number", names.format, names.skip),
            )
        }),
    }
}

/// Refuses three axis vectors that are not finite, have zero length, or do not span space.
pub(super) fn independent(m: &[[f64; 3]; 3], what: &str, path: &Path) -> Result<()> {
    let norm = m.map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt());
    if norm.iter().any(|n| !n.is_finite() || *n <= 0.0) {
        return Err(Error::format(
            path,
            format!("{what}: an axis of zero or non-finite length"),
        ));
    }
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    if det.abs() <= 1e-12 * norm.iter().product::<f64>() {
        return Err(Error::format(
            path,
            format!("{what}: the three vectors are not independent"),
        ));
    }
    Ok(())
}
