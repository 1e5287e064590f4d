//! MetaImage (`.mhd` with detached data, `.mha` with attached data), raw or zlib.

use std::path::Path;

use super::header::{
    fields, header_lines, parse_dims, parse_list, parse_spacing, samples, skip_field, Compression,
    Data, Names,
};
use super::samples::{decode_samples, from_met, met_name};
use super::{sample_bytes, Endian};
use crate::error::{Error, Result};
use crate::volume::Volume;

pub(super) fn parse_mhd(bytes: &[u8], path: &Path) -> Result<Volume> {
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
    let names = Names {
        format: "MetaImage",
        skip: "HeaderSize",
    };
    let file = get("elementdatafile")
        .ok_or_else(|| Error::format(path, "MetaImage header has no ElementDataFile"))?;
    let data = if file.eq_ignore_ascii_case("LOCAL") {
        Data::Attached(&bytes[data_start..])
    } else if file.eq_ignore_ascii_case("LIST") || file.contains('%') {
        return Err(Error::format(
            path,
            "MetaImage multi-file data (LIST or a pattern) is not supported",
        ));
    } else {
        Data::Detached(file)
    };
    let skip = skip_field(get("headersize"), &names, path)?;
    let raw = samples(path, data, skip, (need, comp), &names, false)?;
    Volume::new(dims, spacing, decode_samples(&raw, t, endian))
}

/// The header [`super::save`] writes, its data in `file` (`LOCAL`: after the header),
/// zlib-compressed when `compress`.
pub(super) fn header(vol: &Volume, endian: Endian, compress: bool, file: &str) -> String {
    let (d, sp) = (vol.dims(), vol.spacing());
    format!(
        "ObjectType = Image\nNDims = 3\nDimSize = {} {} {}\nElementSpacing = {} {} {}\nElementType = {}\nBinaryDataByteOrderMSB = {}\nCompressedData = {}\nElementDataFile = {file}\n",
        d[0], d[1], d[2], sp[0], sp[1], sp[2],
        met_name(vol.sample_type()),
        if endian == Endian::Big { "True" } else { "False" },
        if compress { "True" } else { "False" }
    )
}
