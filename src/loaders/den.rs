//! VolPack's `.den` files: a 62-byte header of 16-bit words, then u8 voxels.

use std::path::Path;

use super::source::Source;
use super::{check_dims, Endian};
use crate::error::{Error, Result};
use crate::volume::{SampleType, Samples, Volume};

pub(super) const DEN_HEADER: usize = 62;

pub(super) fn parse_den(src: Source, path: &Path) -> Result<Volume> {
    let bytes = src.bytes;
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
    Volume::new(
        dims,
        [1.0; 3],
        src.samples(data, SampleType::U8, Endian::Little),
    )
}

pub(super) fn den_bytes(vol: &Volume) -> Result<Vec<u8>> {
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
