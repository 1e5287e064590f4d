//! NRRD (`.nrrd` with attached data, `.nhdr` with detached data), raw or gzip.

use std::path::Path;

use super::header::{
    fields, header_lines, independent, parse_dims, parse_list, parse_spacing, samples, skip_field,
    Compression, Data, Names,
};
use super::samples::{from_nrrd, nrrd_name};
use super::source::Source;
use super::{sample_bytes, within, Endian};
use crate::error::{Error, Result};
use crate::volume::{Direction, SampleType, Volume};

fn nrrd_type(t: &str, path: &Path) -> Result<SampleType> {
    from_nrrd(t.trim()).ok_or_else(|| {
        Error::format(
            path,
            format!(
                "unsupported NRRD type '{}' (uchar, ushort, short and float are read)",
                t.trim()
            ),
        )
    })
}

pub(super) fn parse_nrrd(src: Source, path: &Path, limit: Option<u64>) -> Result<Volume> {
    let bytes = src.bytes;
    if !bytes.starts_with(b"NRRD000") {
        return Err(Error::format(path, "not a NRRD file (no NRRD000x magic)"));
    }
    let (lines, data_start) = header_lines(bytes, path, |_| false)?;
    // Comments, and `key:=value` pairs (whose key holds no ': '), are not fields.
    let not_a_field = |line: &str| {
        line.starts_with('#')
            || line
                .split_once(":=")
                .is_some_and(|(k, _)| !k.contains(": "))
    };
    let f = fields(
        lines.get(1..).unwrap_or(&[]),
        ": ",
        not_a_field,
        ("NRRD", "field: value"),
        path,
    )?;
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
    let mut direction = None;
    if let Some(s) = get("spacings") {
        let v: Vec<f64> = parse_list(s, "NRRD spacings", path)?;
        spacing = parse_spacing(&v, "NRRD spacings", path)?;
    } else if let Some(sd) = get("space directions") {
        (spacing, direction) = space_directions(sd, get("space"), path)?;
    }
    let need = sample_bytes(dims, t, path)?;
    within(need, limit, path)?;
    let names = Names {
        format: "NRRD",
        skip: "byte skip",
    };
    let data = match get("data file").or_else(|| get("datafile")) {
        Some(name) if name.starts_with("LIST") || name.contains('%') => {
            return Err(Error::format(
                path,
                "NRRD multi-file data ('LIST' or a file pattern) is not supported",
            ))
        }
        Some(name) => Data::Detached(name, src.map_from),
        None => Data::Attached(src.tail(data_start)),
    };
    let skip = skip_field(get("byte skip").or_else(|| get("byteskip")), &names, path)?;
    let samples = samples(path, data, skip, (need, comp), (t, endian), &names, true)?;
    let mut vol = Volume::new(dims, spacing, samples)?;
    vol.set_direction(direction);
    Ok(vol)
}

/// The spacing (each vector's length) and the directions (each normalised, in RAS when
/// `space` names an anatomical space) of `space directions: (..) (..) (..)`.
pub(super) fn space_directions(
    sd: &str,
    space: Option<&str>,
    path: &Path,
) -> Result<([f64; 3], Option<Direction>)> {
    let err = |m: String| Error::format(path, format!("NRRD space directions: {m}"));
    let vecs: Vec<&str> = sd
        .split(')')
        .map(str::trim)
        .filter(|v| !v.is_empty())
        .collect();
    if vecs.len() != 3 {
        return Err(err("expected three vectors".into()));
    }
    let mut m = [[0.0; 3]; 3];
    for (a, v) in vecs.iter().enumerate() {
        let inner = v.trim_start_matches('(');
        let comps: Vec<f64> = inner
            .split(',')
            .map(|c| {
                c.trim()
                    .parse::<f64>()
                    .map_err(|_| err(format!("'{v})' is not a vector")))
            })
            .collect::<Result<_>>()?;
        m[a] = <[f64; 3]>::try_from(comps).map_err(|_| err(format!("'{v})' is not a 3-vector")))?;
    }
    let norm = m.map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt());
    let spacing = parse_spacing(&norm, "NRRD space directions", path)?;
    independent(&m, "NRRD space directions", path)?;
    // Signs that take the space's axes to RAS.
    let to_ras = match space.map(|s| s.trim().to_ascii_lowercase()).as_deref() {
        Some("right-anterior-superior" | "ras") => Some([1.0, 1.0, 1.0]),
        Some("left-anterior-superior" | "las") => Some([-1.0, 1.0, 1.0]),
        Some("left-posterior-superior" | "lps") => Some([-1.0, -1.0, 1.0]),
        _ => None,
    };
    let direction =
        to_ras.map(|f| std::array::from_fn(|a| std::array::from_fn(|c| m[a][c] * f[c])));
    Ok((spacing, direction))
}

/// The header [`super::save`] writes (without the blank line or `data file` line that end
/// it), its data gzip-compressed when `compress`.
pub(super) fn header(vol: &Volume, endian: Endian, compress: bool) -> String {
    let (d, sp) = (vol.dims(), vol.spacing());
    let endian = if endian == Endian::Big {
        "big"
    } else {
        "little"
    };
    // The orientation as space directions (each axis's direction times its spacing), when
    // the volume has one; else the spacings.
    let geometry = match vol.direction() {
        Some(m) => {
            let v: Vec<String> = (0..3)
                .map(|a| {
                    format!(
                        "({},{},{})",
                        m[a][0] * sp[a],
                        m[a][1] * sp[a],
                        m[a][2] * sp[a]
                    )
                })
                .collect();
            format!(
                "space: right-anterior-superior\nspace directions: {}\n",
                v.join(" ")
            )
        }
        None => format!("spacings: {} {} {}\n", sp[0], sp[1], sp[2]),
    };
    format!(
        "NRRD0004\n# written by shearwarp\ntype: {}\ndimension: 3\nsizes: {} {} {}\n{geometry}endian: {endian}\nencoding: {}\n",
        nrrd_name(vol.sample_type()),
        d[0], d[1], d[2], if compress { "gzip" } else { "raw" }
    )
}
