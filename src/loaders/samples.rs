//! Samples to bytes and back, in either byte order, and the names each format gives the
//! sample types.

use super::Endian;
use crate::volume::{SampleType, Samples};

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

/// The names the file formats give each sample type: NRRD's (the first is the one written;
/// all are read) and MetaImage's.
const NAMES: [(SampleType, &[&str], &str); 4] = [
    (
        SampleType::U8,
        &["uchar", "unsigned char", "uint8", "uint8_t"],
        "MET_UCHAR",
    ),
    (
        SampleType::U16,
        &[
            "ushort",
            "unsigned short",
            "unsigned short int",
            "uint16",
            "uint16_t",
        ],
        "MET_USHORT",
    ),
    (
        SampleType::I16,
        &[
            "short",
            "short int",
            "signed short",
            "signed short int",
            "int16",
            "int16_t",
        ],
        "MET_SHORT",
    ),
    (SampleType::F32, &["float"], "MET_FLOAT"),
];

/// NRRD's name for `t`.
pub(super) fn nrrd_name(t: SampleType) -> &'static str {
    NAMES.iter().find(|n| n.0 == t).map_or("", |n| n.1[0])
}

/// The sample type NRRD's `name` stands for.
pub(super) fn from_nrrd(name: &str) -> Option<SampleType> {
    NAMES.iter().find(|n| n.1.contains(&name)).map(|n| n.0)
}

/// MetaImage's name for `t`.
pub(super) fn met_name(t: SampleType) -> &'static str {
    NAMES.iter().find(|n| n.0 == t).map_or("", |n| n.2)
}

/// The sample type MetaImage's `name` stands for.
pub(super) fn from_met(name: &str) -> Option<SampleType> {
    NAMES.iter().find(|n| n.2 == name).map(|n| n.0)
}
