//! MetaImage (`.mhd` with detached data, `.mha` with attached data), raw or zlib.
//!
//! The orientation is `TransformMatrix` (also spelled `Rotation` or `Orientation`): nine
//! numbers, each three one voxel axis's direction in ITK's patient space, LPS. ITK writes it
//! into every file it makes, so a MetaImage from ITK carries an orientation even when it is
//! the identity.

use std::path::Path;

use super::header::{
    fields, header_lines, independent, parse_dims, parse_list, parse_spacing, samples, skip_field,
    Compression, Data, Names,
};
use super::samples::{from_met, met_name};
use super::source::Source;
use super::{sample_bytes, within, Endian};
use crate::error::{Error, Result};
use crate::volume::{Direction, Volume};

pub(super) fn parse_mhd(src: Source, path: &Path, limit: Option<u64>) -> Result<Volume> {
    let bytes = src.bytes;
    let (lines, data_start) = header_lines(bytes, path, |l| {
        l.trim_start()
            .to_ascii_lowercase()
            .starts_with("elementdatafile")
    })?;
    let f = fields(&lines, "=", |_| false, ("MetaImage", "Key = Value"), path)?;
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
        Some(o) => from_met(o).ok_or_else(|| {
            Error::format(
                path,
                format!("unsupported MetaImage ElementType '{o}' (MET_UCHAR, MET_USHORT, MET_SHORT and MET_FLOAT are read)"),
            )
        })?,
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
    let direction = match get("transformmatrix")
        .or_else(|| get("rotation"))
        .or_else(|| get("orientation"))
    {
        Some(m) => Some(transform_matrix(m, path)?),
        None => None,
    };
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
    within(need, limit, path)?;
    let names = Names {
        format: "MetaImage",
        skip: "HeaderSize",
    };
    let file = get("elementdatafile")
        .ok_or_else(|| Error::format(path, "MetaImage header has no ElementDataFile"))?;
    let data = if file.eq_ignore_ascii_case("LOCAL") {
        Data::Attached(src.tail(data_start))
    } else if file.eq_ignore_ascii_case("LIST") || file.contains('%') {
        return Err(Error::format(
            path,
            "MetaImage multi-file data (LIST or a pattern) is not supported",
        ));
    } else {
        Data::Detached(file, src.map_from)
    };
    let skip = skip_field(get("headersize"), &names, path)?;
    let samples = samples(path, data, skip, (need, comp), (t, endian), &names, false)?;
    let mut vol = Volume::new(dims, spacing, samples)?;
    vol.set_direction(direction);
    Ok(vol)
}

/// `TransformMatrix`'s nine numbers (three axis directions in LPS) as a direction in RAS.
fn transform_matrix(m: &str, path: &Path) -> Result<Direction> {
    let v: Vec<f64> = parse_list(m, "MetaImage TransformMatrix", path)?;
    let v = <[f64; 9]>::try_from(v)
        .map_err(|_| Error::format(path, "MetaImage TransformMatrix needs nine numbers"))?;
    let axes: Direction = std::array::from_fn(|a| [-v[3 * a], -v[3 * a + 1], v[3 * a + 2]]);
    independent(&axes, "MetaImage TransformMatrix", path)?;
    Ok(axes)
}

/// The header [`super::save`] writes, its data in `file` (`LOCAL`: after the header),
/// zlib-compressed when `compress`.
pub(super) fn header(vol: &Volume, endian: Endian, compress: bool, file: &str) -> String {
    let (d, sp) = (vol.dims(), vol.spacing());
    // The orientation, in ITK's LPS, when the volume has one.
    let matrix = vol.direction().map_or(String::new(), |m| {
        let lps = m.map(|a| [-a[0], -a[1], a[2]]);
        let n: Vec<String> = lps.iter().flatten().map(|x| x.to_string()).collect();
        format!("TransformMatrix = {}\n", n.join(" "))
    });
    format!(
        "ObjectType = Image\nNDims = 3\nDimSize = {} {} {}\nElementSpacing = {} {} {}\n{matrix}ElementType = {}\nBinaryDataByteOrderMSB = {}\nCompressedData = {}\nElementDataFile = {file}\n",
        d[0], d[1], d[2], sp[0], sp[1], sp[2],
        met_name(vol.sample_type()),
        if endian == Endian::Big { "True" } else { "False" },
        if compress { "True" } else { "False" }
    )
}
