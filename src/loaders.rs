//! Reading and writing volume files: raw, VolPack `.den`, NRRD (`.nrrd`, `.nhdr`) and
//! MetaImage (`.mhd`, `.mha`).
//!
//! [`load`] picks the format from explicit raw options, then the extension, then the
//! content. Every size claimed by a header is checked against the bytes present before any
//! sample is decoded, so a lying header gives an error, never a huge allocation or a panic.

use std::io::Read;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::volume::{voxel_count, SampleType, Samples, Volume};

/// Byte order of multi-byte samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Endian {
    /// Least significant byte first.
    #[default]
    Little,
    /// Most significant byte first.
    Big,
}

impl Endian {
    /// Parses `little` or `big`.
    pub fn parse(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "little" | "le" => Ok(Endian::Little),
            "big" | "be" => Ok(Endian::Big),
            _ => Err(Error::invalid(format!(
                "unknown endian '{s}' (expected little or big)"
            ))),
        }
    }
}

/// How to read a headerless raw file.
#[derive(Clone, Debug, PartialEq)]
pub struct RawSpec {
    /// Dimensions (x, y, z).
    pub dims: [usize; 3],
    /// Sample type.
    pub sample_type: SampleType,
    /// Byte order.
    pub endian: Endian,
    /// Bytes to skip before the samples.
    pub header_bytes: u64,
}

/// Options for [`load`].
#[derive(Clone, Debug, Default)]
pub struct LoadOptions {
    /// Read the file as raw with this layout, whatever its extension.
    pub raw: Option<RawSpec>,
    /// Override the file's voxel spacing.
    pub spacing: Option<[f64; 3]>,
}

/// The file formats shearwarp reads and writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Headerless samples (needs a [`RawSpec`] to read).
    Raw,
    /// VolPack's `.den` (8-bit only).
    Den,
    /// NRRD with the data attached (`.nrrd`).
    Nrrd,
    /// NRRD header with a detached data file (`.nhdr`).
    Nhdr,
    /// MetaImage header with a separate data file (`.mhd`).
    Mhd,
    /// MetaImage with the data attached (`.mha`).
    Mha,
}

impl Format {
    /// The format a path's extension names, if any.
    pub fn from_path(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        Some(match ext.as_str() {
            "raw" | "bin" | "vol" => Format::Raw,
            "den" => Format::Den,
            "nrrd" => Format::Nrrd,
            "nhdr" => Format::Nhdr,
            "mhd" => Format::Mhd,
            "mha" => Format::Mha,
            _ => return None,
        })
    }
}

/// Loads a volume from a file (format from `opts.raw`, the extension, or the content).
pub fn load(path: &Path, opts: &LoadOptions) -> Result<Volume> {
    let mut vol = if let Some(spec) = &opts.raw {
        load_raw(path, spec)?
    } else {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let format = Format::from_path(path).or_else(|| sniff(&bytes));
        match format {
            Some(Format::Raw) | None => return Err(Error::UnknownFormat { path: path.into() }),
            Some(f) => decode(&bytes, f, path)?,
        }
    };
    if let Some(s) = opts.spacing {
        vol.set_spacing(s)?;
    }
    Ok(vol)
}

/// Decodes a volume from bytes in memory in the given format (not raw). `path` names the
/// source in errors and locates detached data files.
pub fn decode(bytes: &[u8], format: Format, path: &Path) -> Result<Volume> {
    match format {
        Format::Den => parse_den(bytes, path),
        Format::Nrrd | Format::Nhdr => parse_nrrd(bytes, path),
        Format::Mhd | Format::Mha => parse_mhd(bytes, path),
        Format::Raw => Err(Error::format(path, "raw data needs explicit dimensions")),
    }
}

fn sniff(bytes: &[u8]) -> Option<Format> {
    if bytes.starts_with(b"NRRD") {
        return Some(Format::Nrrd);
    }
    let head = String::from_utf8_lossy(&bytes[..bytes.len().min(256)]);
    if head.contains("NDims") || head.starts_with("ObjectType") {
        return Some(Format::Mha);
    }
    if bytes.len() >= 62 && (bytes[..2] == [1, 0] || bytes[..2] == [0, 1]) {
        return Some(Format::Den);
    }
    None
}

/// Loads a headerless raw file; its size must be exactly `header_bytes` plus the samples.
pub fn load_raw(path: &Path, spec: &RawSpec) -> Result<Volume> {
    let n = voxel_count(spec.dims)?;
    let need = (n as u128) * spec.sample_type.size() as u128 + spec.header_bytes as u128;
    let have = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len() as u128;
    if have != need {
        let (word, diff) = if have < need {
            ("short", need - have)
        } else {
            ("long", have - need)
        };
        return Err(Error::format(
            path,
            format!(
                "raw file is {have} bytes but {}x{}x{} {} samples after {} header bytes need {need}: {diff} bytes too {word}",
                spec.dims[0], spec.dims[1], spec.dims[2], spec.sample_type.name(), spec.header_bytes
            ),
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let samples = decode_samples(
        &bytes[spec.header_bytes as usize..],
        spec.sample_type,
        spec.endian,
    );
    Volume::new(spec.dims, [1.0; 3], samples)
}

/// Decodes `bytes` (exactly a whole number of samples) into samples.
pub fn decode_samples(bytes: &[u8], t: SampleType, e: Endian) -> Samples {
    fn conv<const N: usize, T>(b: &[u8], f: impl Fn([u8; N]) -> T) -> Vec<T> {
        b.chunks_exact(N)
            .map(|c| f(c.try_into().expect("chunk size")))
            .collect()
    }
    let big = e == Endian::Big;
    match t {
        SampleType::U8 => Samples::U8(bytes.to_vec()),
        SampleType::U16 => Samples::U16(conv(bytes, |c| {
            if big {
                u16::from_be_bytes(c)
            } else {
                u16::from_le_bytes(c)
            }
        })),
        SampleType::I16 => Samples::I16(conv(bytes, |c| {
            if big {
                i16::from_be_bytes(c)
            } else {
                i16::from_le_bytes(c)
            }
        })),
        SampleType::F32 => Samples::F32(conv(bytes, |c| {
            if big {
                f32::from_be_bytes(c)
            } else {
                f32::from_le_bytes(c)
            }
        })),
    }
}

/// Encodes samples into bytes of the given byte order.
pub fn encode_samples(s: &Samples, e: Endian) -> Vec<u8> {
    let big = e == Endian::Big;
    macro_rules! enc {
        ($v:expr) => {
            $v.iter()
                .flat_map(|x| {
                    if big {
                        x.to_be_bytes()
                    } else {
                        x.to_le_bytes()
                    }
                })
                .collect()
        };
    }
    match s {
        Samples::U8(v) => v.clone(),
        Samples::U16(v) => enc!(v),
        Samples::I16(v) => enc!(v),
        Samples::F32(v) => enc!(v),
    }
}

fn sample_bytes(dims: [usize; 3], t: SampleType, path: &Path) -> Result<usize> {
    let n = voxel_count(dims).map_err(|e| Error::format(path, e.to_string()))?;
    n.checked_mul(t.size()).ok_or_else(|| {
        Error::format(
            path,
            format!(
                "{}x{}x{} {} samples overflow the address space",
                dims[0],
                dims[1],
                dims[2],
                t.name()
            ),
        )
    })
}

fn check_dims(dims: [usize; 3], path: &Path) -> Result<()> {
    if dims.contains(&0) {
        return Err(Error::format(
            path,
            format!(
                "dimensions must be positive, header says {}x{}x{}",
                dims[0], dims[1], dims[2]
            ),
        ));
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// VolPack .den

const DEN_HEADER: usize = 62;

fn parse_den(bytes: &[u8], path: &Path) -> Result<Volume> {
    if bytes.len() < DEN_HEADER {
        return Err(Error::format(
            path,
            format!(
                ".den header is {DEN_HEADER} bytes, file has only {}",
                bytes.len()
            ),
        ));
    }
    let native = u16::from_le_bytes([bytes[0], bytes[1]]);
    let little = match native {
        1 => true,
        0x0100 => false,
        v => {
            return Err(Error::format(
                path,
                format!(".den version word is {v:#06x}, expected 1 (either byte order)"),
            ))
        }
    };
    let w16 = |o: usize| {
        let b = [bytes[o], bytes[o + 1]];
        if little {
            u16::from_le_bytes(b)
        } else {
            u16::from_be_bytes(b)
        }
    };
    // version, then 9 triples: orig min/max/len, extr min/max/len, map min/max/len.
    let map_len = [w16(50), w16(52), w16(54)];
    let dims = [
        map_len[0] as usize,
        map_len[1] as usize,
        map_len[2] as usize,
    ];
    check_dims(dims, path)?;
    let b4 = [bytes[58], bytes[59], bytes[60], bytes[61]];
    let count = if little {
        u32::from_le_bytes(b4)
    } else {
        u32::from_be_bytes(b4)
    } as usize;
    let n = dims[0] * dims[1] * dims[2];
    if count != n {
        return Err(Error::format(
            path,
            format!(
                ".den voxel count {count} does not equal the map lengths' product {}x{}x{} = {n}",
                dims[0], dims[1], dims[2]
            ),
        ));
    }
    let data = &bytes[DEN_HEADER..];
    if data.len() != n {
        return Err(Error::format(
            path,
            format!(
                ".den header promises {n} voxels but {} bytes follow it ({})",
                data.len(),
                if data.len() < n {
                    "truncated"
                } else {
                    "trailing data"
                }
            ),
        ));
    }
    Volume::new(dims, [1.0; 3], Samples::U8(data.to_vec()))
}

fn den_bytes(vol: &Volume) -> Result<Vec<u8>> {
    let Samples::U8(v) = vol.samples() else {
        return Err(Error::invalid(".den files hold 8-bit samples only"));
    };
    let d = vol.dims();
    if d.iter().any(|&x| x > u16::MAX as usize) || v.len() > u32::MAX as usize {
        return Err(Error::invalid(".den dimensions must fit in 16 bits"));
    }
    let mut out = Vec::with_capacity(DEN_HEADER + v.len());
    out.extend_from_slice(&1u16.to_le_bytes());
    // original, extracted and map groups, each a (min, max, len) triple of (x, y, z) words
    for _ in 0..3 {
        for f in [|_: usize| 0usize, |n: usize| n - 1, |n: usize| n] {
            for &n in &d {
                out.extend_from_slice(&(f(n) as u16).to_le_bytes());
            }
        }
    }
    out.extend_from_slice(&0u16.to_le_bytes());
    out.extend_from_slice(&(v.len() as u32).to_le_bytes());
    debug_assert_eq!(out.len(), DEN_HEADER);
    out.extend_from_slice(v);
    Ok(out)
}

// ---------------------------------------------------------------------------------------
// Shared helpers for text headers

/// Splits off a text header: returns its lines and the offset where data starts. The header
/// ends at the first empty line (or at `stop_after` returning true for a line) or at EOF.
fn header_lines(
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

fn parse_list<T: std::str::FromStr>(v: &str, what: &str, path: &Path) -> Result<Vec<T>> {
    v.split_whitespace()
        .map(|t| {
            t.parse::<T>()
                .map_err(|_| Error::format(path, format!("{what}: '{t}' is not a number")))
        })
        .collect()
}

fn three<T: Copy>(v: Vec<T>, what: &str, path: &Path) -> Result<[T; 3]> {
    <[T; 3]>::try_from(v.as_slice()).map_err(|_| {
        Error::format(
            path,
            format!("{what}: expected 3 values, found {}", v.len()),
        )
    })
}

fn parse_dims(v: &str, what: &str, path: &Path) -> Result<[usize; 3]> {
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

fn parse_spacing(v: &[f64], what: &str, path: &Path) -> Result<[f64; 3]> {
    let s = three(v.to_vec(), what, path)?;
    if s.iter().any(|x| !x.is_finite() || *x <= 0.0) {
        return Err(Error::format(
            path,
            format!("{what}: spacings must be positive and finite"),
        ));
    }
    Ok(s)
}

/// Takes exactly `need` bytes of sample data from `data`, decompressing if asked, and
/// refuses short data and (for gzip/zlib) streams that hold more than promised.
fn take_data(data: &[u8], need: usize, comp: Compression, path: &Path) -> Result<Vec<u8>> {
    match comp {
        Compression::None => {
            if data.len() < need {
                return Err(Error::format(
                    path,
                    format!(
                        "data is truncated: {need} bytes needed, {} present ({} short)",
                        data.len(),
                        need - data.len()
                    ),
                ));
            }
            Ok(data[..need].to_vec())
        }
        Compression::Gzip | Compression::Zlib => {
            let mut out = Vec::with_capacity(need.min(1 << 30));
            let limit = need as u64 + 1;
            let res = if comp == Compression::Gzip {
                flate2::read::MultiGzDecoder::new(data)
                    .take(limit)
                    .read_to_end(&mut out)
            } else {
                flate2::read::ZlibDecoder::new(data)
                    .take(limit)
                    .read_to_end(&mut out)
            };
            let name = if comp == Compression::Gzip {
                "gzip"
            } else {
                "zlib"
            };
            res.map_err(|e| Error::format(path, format!("corrupt {name} data: {e}")))?;
            if out.len() < need {
                return Err(Error::format(
                    path,
                    format!(
                        "{name} data decompresses to {} bytes, the header promises {need}",
                        out.len()
                    ),
                ));
            }
            if out.len() > need {
                return Err(Error::format(
                    path,
                    format!("{name} data holds more than the {need} bytes the header promises"),
                ));
            }
            Ok(out)
        }
    }
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Compression {
    None,
    Gzip,
    Zlib,
}

fn read_detached(header: &Path, name: &str) -> Result<(PathBuf, Vec<u8>)> {
    let p = header.parent().unwrap_or(Path::new(".")).join(name);
    let bytes = std::fs::read(&p).map_err(|e| {
        Error::format(
            header,
            format!("cannot read its data file {}: {e}", p.display()),
        )
    })?;
    Ok((p, bytes))
}

// ---------------------------------------------------------------------------------------
// NRRD

fn nrrd_type(t: &str, path: &Path) -> Result<SampleType> {
    Ok(match t.trim() {
        "uchar" | "unsigned char" | "uint8" | "uint8_t" => SampleType::U8,
        "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => {
            SampleType::U16
        }
        "short" | "short int" | "signed short" | "signed short int" | "int16" | "int16_t" => {
            SampleType::I16
        }
        "float" => SampleType::F32,
        other => {
            return Err(Error::format(
                path,
                format!(
                    "unsupported NRRD type '{other}' (uchar, ushort, short and float are read)"
                ),
            ))
        }
    })
}

fn parse_nrrd(bytes: &[u8], path: &Path) -> Result<Volume> {
    if !bytes.starts_with(b"NRRD000") {
        return Err(Error::format(path, "not a NRRD file (no NRRD000x magic)"));
    }
    let (lines, data_start) = header_lines(bytes, path, |_| false)?;
    let mut f = std::collections::HashMap::new();
    for line in lines.iter().skip(1) {
        if line.starts_with('#') {
            continue;
        }
        if let Some((k, _)) = line.split_once(":=") {
            if !k.contains(": ") {
                continue; // key/value pair
            }
        }
        let Some((k, v)) = line.split_once(": ") else {
            return Err(Error::format(
                path,
                format!("NRRD header line '{line}' is not 'field: value'"),
            ));
        };
        f.insert(k.trim().to_ascii_lowercase(), v.trim().to_string());
    }
    let get = |k: &str| f.get(k).map(String::as_str);
    let dim: usize = get("dimension")
        .ok_or_else(|| Error::format(path, "NRRD header has no 'dimension' field"))?
        .parse()
        .map_err(|_| Error::format(path, "NRRD 'dimension' is not a number"))?;
    if dim != 3 {
        return Err(Error::format(
            path,
            format!("NRRD dimension is {dim}; only 3D scalar volumes are read"),
        ));
    }
    let t = nrrd_type(
        get("type").ok_or_else(|| Error::format(path, "NRRD header has no 'type' field"))?,
        path,
    )?;
    let dims = parse_dims(
        get("sizes").ok_or_else(|| Error::format(path, "NRRD header has no 'sizes' field"))?,
        "NRRD sizes",
        path,
    )?;
    let endian = match get("endian") {
        Some(e) => Endian::parse(e).map_err(|_| {
            Error::format(path, format!("NRRD endian '{e}' is neither little nor big"))
        })?,
        None if t.size() > 1 => {
            return Err(Error::format(
                path,
                "NRRD header has no 'endian' field for multi-byte samples",
            ))
        }
        None => Endian::Little,
    };
    let comp = match get("encoding").map(|s| s.to_ascii_lowercase()) {
        None => return Err(Error::format(path, "NRRD header has no 'encoding' field")),
        Some(e) if e == "raw" => Compression::None,
        Some(e) if e == "gzip" || e == "gz" => Compression::Gzip,
        Some(e) => {
            return Err(Error::format(
                path,
                format!("unsupported NRRD encoding '{e}' (raw and gzip are read)"),
            ))
        }
    };
    let mut spacing = [1.0; 3];
    if let Some(s) = get("spacings") {
        let v: Vec<f64> = parse_list(s, "NRRD spacings", path)?;
        spacing = parse_spacing(&v, "NRRD spacings", path)?;
    } else if let Some(sd) = get("space directions") {
        spacing = space_directions(sd, path)?;
    }
    let need = sample_bytes(dims, t, path)?;
    let detached = get("data file").or_else(|| get("datafile"));
    let owned;
    let (data_path, data): (PathBuf, &[u8]) = match detached {
        Some(name) => {
            if name.starts_with("LIST") || name.contains('%') {
                return Err(Error::format(
                    path,
                    "NRRD multi-file data ('LIST' or a file pattern) is not supported",
                ));
            }
            let (p, b) = read_detached(path, name)?;
            owned = b;
            (p, &owned[..])
        }
        None => (path.to_path_buf(), &bytes[data_start..]),
    };
    let skip: i64 = match get("byte skip").or_else(|| get("byteskip")) {
        None => 0,
        Some(s) => s
            .parse()
            .map_err(|_| Error::format(path, format!("NRRD byte skip '{s}' is not a number")))?,
    };
    let data = if skip == -1 && comp == Compression::None {
        &data[data.len().saturating_sub(need)..]
    } else if skip >= 0 {
        let s = (skip as usize).min(data.len());
        &data[s..]
    } else {
        return Err(Error::format(
            path,
            format!("NRRD byte skip {skip} is not valid"),
        ));
    };
    let raw = take_data(data, need, comp, &data_path)?;
    if comp == Compression::None && detached.is_none() && data.len() > need {
        return Err(Error::format(
            path,
            format!(
                "{} bytes follow the NRRD samples (the header promises {need})",
                data.len() - need
            ),
        ));
    }
    Volume::new(dims, spacing, decode_samples(&raw, t, endian))
}

fn space_directions(sd: &str, path: &Path) -> Result<[f64; 3]> {
    let vecs: Vec<&str> = sd.split_whitespace().collect();
    if vecs.len() != 3 {
        return Err(Error::format(
            path,
            "NRRD space directions: expected three vectors",
        ));
    }
    let mut spacing = [0.0; 3];
    for (a, v) in vecs.iter().enumerate() {
        let inner = v.trim_start_matches('(').trim_end_matches(')');
        let comps: Vec<f64> = inner
            .split(',')
            .map(|c| {
                c.trim().parse::<f64>().map_err(|_| {
                    Error::format(
                        path,
                        format!("NRRD space directions: '{v}' is not a vector"),
                    )
                })
            })
            .collect::<Result<_>>()?;
        if comps.len() != 3 {
            return Err(Error::format(
                path,
                format!("NRRD space directions: '{v}' is not a 3-vector"),
            ));
        }
        for (b, c) in comps.iter().enumerate() {
            if b != a && *c != 0.0 {
                return Err(Error::format(
                    path,
                    "NRRD space directions are not diagonal; only axis-aligned volumes are read",
                ));
            }
        }
        spacing[a] = comps[a].abs();
    }
    parse_spacing(&spacing, "NRRD space directions", path)
}

// ---------------------------------------------------------------------------------------
// MetaImage

fn parse_mhd(bytes: &[u8], path: &Path) -> Result<Volume> {
    let (lines, data_start) = header_lines(bytes, path, |l| {
        l.trim_start()
            .to_ascii_lowercase()
            .starts_with("elementdatafile")
    })?;
    let mut f = std::collections::HashMap::new();
    for line in &lines {
        let Some((k, v)) = line.split_once('=') else {
            return Err(Error::format(
                path,
                format!("MetaImage header line '{line}' is not 'Key = Value'"),
            ));
        };
        f.insert(k.trim().to_ascii_lowercase(), v.trim().to_string());
    }
    let get = |k: &str| f.get(k).map(String::as_str);
    let ndims = get("ndims").ok_or_else(|| Error::format(path, "MetaImage header has no NDims"))?;
    if ndims != "3" {
        return Err(Error::format(
            path,
            format!("MetaImage NDims is {ndims}; only 3D volumes are read"),
        ));
    }
    let dims = parse_dims(
        get("dimsize").ok_or_else(|| Error::format(path, "MetaImage header has no DimSize"))?,
        "MetaImage DimSize",
        path,
    )?;
    let t = match get("elementtype") {
        Some("MET_UCHAR") => SampleType::U8,
        Some("MET_USHORT") => SampleType::U16,
        Some("MET_SHORT") => SampleType::I16,
        Some("MET_FLOAT") => SampleType::F32,
        Some(o) => {
            return Err(Error::format(
                path,
                format!("unsupported MetaImage ElementType '{o}' (MET_UCHAR, MET_USHORT, MET_SHORT and MET_FLOAT are read)"),
            ))
        }
        None => return Err(Error::format(path, "MetaImage header has no ElementType")),
    };
    if let Some(c) = get("elementnumberofchannels") {
        if c != "1" {
            return Err(Error::format(
                path,
                format!("MetaImage has {c} channels; only scalar volumes are read"),
            ));
        }
    }
    let mut spacing = [1.0; 3];
    if let Some(s) = get("elementspacing").or_else(|| get("elementsize")) {
        let v: Vec<f64> = parse_list(s, "MetaImage ElementSpacing", path)?;
        spacing = parse_spacing(&v, "MetaImage ElementSpacing", path)?;
    }
    let msb = get("binarydatabyteordermsb").or_else(|| get("elementbyteordermsb"));
    let endian = match msb.map(|s| s.to_ascii_lowercase()) {
        None => Endian::Little,
        Some(s) if s == "true" => Endian::Big,
        Some(s) if s == "false" => Endian::Little,
        Some(s) => {
            return Err(Error::format(
                path,
                format!("MetaImage byte order '{s}' is neither True nor False"),
            ))
        }
    };
    let comp = match get("compresseddata").map(|s| s.to_ascii_lowercase()) {
        None => Compression::None,
        Some(s) if s == "false" => Compression::None,
        Some(s) if s == "true" => Compression::Zlib,
        Some(s) => {
            return Err(Error::format(
                path,
                format!("MetaImage CompressedData '{s}' is neither True nor False"),
            ))
        }
    };
    let need = sample_bytes(dims, t, path)?;
    let file = get("elementdatafile")
        .ok_or_else(|| Error::format(path, "MetaImage header has no ElementDataFile"))?;
    let owned;
    let (data_path, data): (PathBuf, &[u8]) = if file.eq_ignore_ascii_case("LOCAL") {
        (path.to_path_buf(), &bytes[data_start..])
    } else {
        if file.eq_ignore_ascii_case("LIST") || file.contains('%') {
            return Err(Error::format(
                path,
                "MetaImage multi-file data (LIST or a pattern) is not supported",
            ));
        }
        let (p, b) = read_detached(path, file)?;
        owned = b;
        (p, &owned[..])
    };
    let hs: i64 = match get("headersize") {
        None => 0,
        Some(s) => s.parse().map_err(|_| {
            Error::format(path, format!("MetaImage HeaderSize '{s}' is not a number"))
        })?,
    };
    let data = if hs == -1 && comp == Compression::None {
        &data[data.len().saturating_sub(need)..]
    } else if hs >= 0 {
        &data[(hs as usize).min(data.len())..]
    } else {
        return Err(Error::format(
            path,
            format!("MetaImage HeaderSize {hs} is not valid"),
        ));
    };
    let raw = take_data(data, need, comp, &data_path)?;
    if comp == Compression::None && data.len() > need {
        return Err(Error::format(
            &data_path,
            format!(
                "{} bytes follow the samples (the header promises {need})",
                data.len() - need
            ),
        ));
    }
    Volume::new(dims, spacing, decode_samples(&raw, t, endian))
}

// ---------------------------------------------------------------------------------------
// Writing

/// Options for [`save`].
#[derive(Clone, Copy, Debug, Default)]
pub struct SaveOptions {
    /// Byte order for multi-byte samples.
    pub endian: Endian,
    /// Gzip the data (NRRD) or zlib it (MetaImage).
    pub compress: bool,
}

/// Writes a volume in the format its extension names. `.nhdr` and `.mhd` write their data
/// beside the header as `<stem>.raw` (or `.raw.gz`). Every file is written to a temporary
/// name and renamed into place.
pub fn save(vol: &Volume, path: &Path, opts: SaveOptions) -> Result<()> {
    let format = Format::from_path(path).ok_or_else(|| {
        Error::invalid(format!(
            "cannot tell the output format of {}: use .raw, .den, .nrrd, .nhdr, .mhd or .mha",
            path.display()
        ))
    })?;
    let d = vol.dims();
    let sp = vol.spacing();
    let data = || -> Result<Vec<u8>> {
        let raw = encode_samples(vol.samples(), opts.endian);
        if !opts.compress {
            return Ok(raw);
        }
        use std::io::Write;
        let res = if matches!(format, Format::Mhd | Format::Mha) {
            let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
            e.write_all(&raw).and_then(|_| e.finish())
        } else {
            let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
            e.write_all(&raw).and_then(|_| e.finish())
        };
        res.map_err(|e| Error::io(path, e))
    };
    let endian = if opts.endian == Endian::Big {
        "big"
    } else {
        "little"
    };
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("volume")
        .to_string();
    let side_name = format!("{stem}.raw{}", if opts.compress { ".gz" } else { "" });
    let side = path.with_file_name(&side_name);
    let nrrd_type = match vol.sample_type() {
        SampleType::U8 => "uchar",
        SampleType::U16 => "ushort",
        SampleType::I16 => "short",
        SampleType::F32 => "float",
    };
    let met_type = match vol.sample_type() {
        SampleType::U8 => "MET_UCHAR",
        SampleType::U16 => "MET_USHORT",
        SampleType::I16 => "MET_SHORT",
        SampleType::F32 => "MET_FLOAT",
    };
    let nrrd_header = || {
        format!(
            "NRRD0004\n# written by shearwarp\ntype: {nrrd_type}\ndimension: 3\nsizes: {} {} {}\nspacings: {} {} {}\nendian: {endian}\nencoding: {}\n",
            d[0], d[1], d[2], sp[0], sp[1], sp[2], if opts.compress { "gzip" } else { "raw" }
        )
    };
    let mhd_header = |file: &str| {
        format!(
            "ObjectType = Image\nNDims = 3\nDimSize = {} {} {}\nElementSpacing = {} {} {}\nElementType = {met_type}\nBinaryDataByteOrderMSB = {}\nCompressedData = {}\nElementDataFile = {file}\n",
            d[0], d[1], d[2], sp[0], sp[1], sp[2],
            if opts.endian == Endian::Big { "True" } else { "False" },
            if opts.compress { "True" } else { "False" }
        )
    };
    let write = crate::output::write_atomic;
    match format {
        Format::Raw => write(path, &encode_samples(vol.samples(), opts.endian)),
        Format::Den => write(path, &den_bytes(vol)?),
        Format::Nrrd => {
            let mut out = nrrd_header().into_bytes();
            out.push(b'\n');
            out.extend(data()?);
            write(path, &out)
        }
        Format::Nhdr => {
            write(&side, &data()?)?;
            write(
                path,
                format!("{}data file: {side_name}\n", nrrd_header()).as_bytes(),
            )
        }
        Format::Mhd => {
            write(&side, &data()?)?;
            write(path, mhd_header(&side_name).as_bytes())
        }
        Format::Mha => {
            let mut out = mhd_header("LOCAL").into_bytes();
            out.extend(data()?);
            write(path, &out)
        }
    }
}
