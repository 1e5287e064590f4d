//! Samples to bytes and back, in either byte order, and the names each format gives the
//! sample types.

use super::Endian;
use crate::volume::{SampleType, Samples};

/// Bytes read, decoded or handed on at a time when samples are read or converted (and,
/// from a mapped file, between releases of its pages): few enough to bound what is held
/// beside the samples, many enough that each step's overhead costs nothing.
pub(super) const CHUNK: usize = 1 << 22;

/// Decodes `bytes` (exactly a whole number of samples) into samples.
pub fn decode_samples(bytes: &[u8], t: SampleType, e: Endian) -> Samples {
    let mut out = with_capacity(t, bytes.len() / t.size());
    append(&mut out, bytes, e);
    out.into()
}

/// Reads `n` samples from `r` straight into their array, a chunk of bytes at a time, so that
/// loading needs the samples' memory and one chunk, not the file's bytes beside them.
pub fn read_samples(
    r: &mut impl std::io::Read,
    n: usize,
    t: SampleType,
    e: Endian,
) -> std::io::Result<Samples> {
    if t == SampleType::U8 {
        let mut v = vec![0u8; n];
        r.read_exact(&mut v)?;
        return Ok(Samples::U8(v.into()));
    }
    let step = CHUNK / t.size() * t.size();
    let mut out = Decoder::new(t, n, e);
    let mut buf = vec![0u8; step.min(n * t.size())];
    while out.out.len() < n {
        let b = &mut buf[..((n - out.out.len()) * t.size()).min(step)];
        r.read_exact(b)?;
        out.push(b);
    }
    Ok(out.finish())
}

/// How a file stores its samples: as one of the renderer's types, or as a type it reads as
/// one of them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Stored {
    /// As the renderer stores them.
    As(SampleType),
    /// Signed bytes, read as i16 (every value kept).
    I8,
    /// Doubles, read as f32 (rounded to nearest).
    F64,
}

impl Stored {
    /// Bytes per stored sample.
    pub(super) fn width(self) -> usize {
        match self {
            Stored::As(t) => t.size(),
            Stored::I8 => 1,
            Stored::F64 => 8,
        }
    }
    /// The type the samples are read as.
    pub(super) fn read_as(self) -> SampleType {
        match self {
            Stored::As(t) => t,
            Stored::I8 => SampleType::I16,
            Stored::F64 => SampleType::F32,
        }
    }
}

/// Samples decoded from bytes that arrive in pieces of any length (a sample split between
/// two pieces is joined), so that a decompressor's blocks, or a mapped file's pages, decode
/// as they come.
pub(super) struct Decoder {
    out: Growing,
    stored: Stored,
    e: Endian,
    /// The bytes of a sample the last piece began.
    carry: Vec<u8>,
}

impl Decoder {
    /// A decoder of samples of type `t` in byte order `e`, with room for `n`.
    pub(super) fn new(t: SampleType, n: usize, e: Endian) -> Decoder {
        Decoder::of(Stored::As(t), n, e)
    }
    /// A decoder of samples stored as `stored` in byte order `e` into the type they are read
    /// as, with room for `n`.
    pub(super) fn of(stored: Stored, n: usize, e: Endian) -> Decoder {
        Decoder {
            out: with_capacity(stored.read_as(), n),
            stored,
            e,
            carry: Vec::new(),
        }
    }
    /// Decodes the next piece of bytes.
    pub(super) fn push(&mut self, mut bytes: &[u8]) {
        let size = self.stored.width();
        if !self.carry.is_empty() {
            let take = (size - self.carry.len()).min(bytes.len());
            self.carry.extend_from_slice(&bytes[..take]);
            bytes = &bytes[take..];
            if self.carry.len() < size {
                return;
            }
            let mut carry = std::mem::take(&mut self.carry);
            self.append(&carry);
            carry.clear();
            self.carry = carry;
        }
        let whole = bytes.len() / size * size;
        self.append(&bytes[..whole]);
        self.carry.extend_from_slice(&bytes[whole..]);
    }
    /// The samples decoded (bytes of an unfinished last sample are dropped).
    pub(super) fn finish(self) -> Samples {
        self.out.into()
    }
    /// Appends the samples `bytes` (whole stored samples) hold.
    fn append(&mut self, bytes: &[u8]) {
        match (self.stored, &mut self.out) {
            (Stored::I8, Growing::I16(v)) => v.extend(bytes.iter().map(|&b| b as i8 as i16)),
            (Stored::F64, Growing::F32(v)) => {
                let big = self.e == Endian::Big;
                v.extend(bytes.chunks_exact(8).map(|c| {
                    let a: [u8; 8] = c.try_into().expect("8 bytes");
                    (if big {
                        f64::from_be_bytes(a)
                    } else {
                        f64::from_le_bytes(a)
                    }) as f32
                }))
            }
            (_, out) => append(out, bytes, self.e),
        }
    }
}

/// A reader that counts the bytes read through it and notes a clean end, to tell a stream
/// that ended early from one that failed.
pub(super) struct Counted<R> {
    inner: R,
    /// Bytes read so far.
    pub(super) n: usize,
    /// Whether a read reached the end of the stream without error.
    pub(super) ended: bool,
}

impl<R> Counted<R> {
    pub(super) fn new(inner: R) -> Counted<R> {
        Counted {
            inner,
            n: 0,
            ended: false,
        }
    }
}

impl<R: std::io::Read> std::io::Read for Counted<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let got = self.inner.read(buf)?;
        self.n += got;
        self.ended |= got == 0 && !buf.is_empty();
        Ok(got)
    }
}

/// Samples being decoded, in arrays that grow.
enum Growing {
    U8(Vec<u8>),
    U16(Vec<u16>),
    I16(Vec<i16>),
    F32(Vec<f32>),
}

impl Growing {
    fn len(&self) -> usize {
        match self {
            Growing::U8(v) => v.len(),
            Growing::U16(v) => v.len(),
            Growing::I16(v) => v.len(),
            Growing::F32(v) => v.len(),
        }
    }
}

impl From<Growing> for Samples {
    fn from(g: Growing) -> Samples {
        match g {
            Growing::U8(v) => Samples::U8(v.into()),
            Growing::U16(v) => Samples::U16(v.into()),
            Growing::I16(v) => Samples::I16(v.into()),
            Growing::F32(v) => Samples::F32(v.into()),
        }
    }
}

/// No samples of type `t`, room for `n`.
fn with_capacity(t: SampleType, n: usize) -> Growing {
    match t {
        SampleType::U8 => Growing::U8(Vec::with_capacity(n)),
        SampleType::U16 => Growing::U16(Vec::with_capacity(n)),
        SampleType::I16 => Growing::I16(Vec::with_capacity(n)),
        SampleType::F32 => Growing::F32(Vec::with_capacity(n)),
    }
}

/// Appends the samples `bytes` hold (a whole number of `out`'s type) in byte order `e`.
fn append(out: &mut Growing, bytes: &[u8], e: Endian) {
    /// With the little- or the big-endian decoder, as `big` says.
    fn conv<const N: usize, T>(
        out: &mut Vec<T>,
        b: &[u8],
        big: bool,
        [le, be]: [fn([u8; N]) -> T; 2],
    ) {
        let f = if big { be } else { le };
        out.extend(
            b.chunks_exact(N)
                .map(|c| f(c.try_into().expect("chunk size"))),
        );
    }
    let big = e == Endian::Big;
    match out {
        Growing::U8(v) => v.extend_from_slice(bytes),
        Growing::U16(v) => conv(v, bytes, big, [u16::from_le_bytes, u16::from_be_bytes]),
        Growing::I16(v) => conv(v, bytes, big, [i16::from_le_bytes, i16::from_be_bytes]),
        Growing::F32(v) => conv(v, bytes, big, [f32::from_le_bytes, f32::from_be_bytes]),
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
        Samples::U8(v) => v.to_vec(),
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

#[cfg(test)]
mod tests {
    use super::*;

    const TYPES: [SampleType; 4] = [
        SampleType::U8,
        SampleType::U16,
        SampleType::I16,
        SampleType::F32,
    ];

    /// Read a chunk at a time, the samples are each sample's bytes decoded on their own, in
    /// both byte orders, for counts that end inside a chunk, on its end and past it.
    #[test]
    fn samples_read_in_chunks_are_each_samples_bytes_decoded() {
        let bytes: Vec<u8> = (0..(1usize << 22) * 2 + 12)
            .map(|i| (i * 7 + i / 251) as u8)
            .collect();
        for t in TYPES {
            for e in [Endian::Little, Endian::Big] {
                for n in [
                    1,
                    (1 << 22) / t.size(),
                    (1 << 22) / t.size() + 1,
                    bytes.len() / 4,
                ] {
                    let b = &bytes[..n * t.size()];
                    let got = read_samples(&mut &b[..], n, t, e).unwrap();
                    assert_eq!(got.len(), n);
                    let one = |i: usize| -> [u8; 4] {
                        let mut c = [0u8; 4];
                        c[..t.size()].copy_from_slice(&b[i * t.size()..(i + 1) * t.size()]);
                        if e == Endian::Big {
                            c[..t.size()].reverse();
                        }
                        c
                    };
                    for i in (0..n).step_by(997).chain([n - 1]) {
                        let c = one(i);
                        let ok = match &got {
                            Samples::U8(v) => v[i] == c[0],
                            Samples::U16(v) => v[i] == u16::from_le_bytes([c[0], c[1]]),
                            Samples::I16(v) => v[i] == i16::from_le_bytes([c[0], c[1]]),
                            Samples::F32(v) => v[i].to_bits() == u32::from_le_bytes(c),
                        };
                        assert!(ok, "{t:?} {e:?} {n}: sample {i}");
                    }
                    assert_eq!(decode_samples(b, t, e).len(), n);
                }
            }
        }
        // A short file is an error, not a short volume.
        let b = [0u8; 7];
        assert!(read_samples(&mut &b[..], 4, SampleType::U16, Endian::Little).is_err());
    }

    /// Bytes pushed in pieces of any length, samples split between pieces, decode to the
    /// samples the bytes decode to in one piece; stored types the renderer reads as others
    /// (signed bytes, doubles) to each sample's bytes converted on their own.
    #[test]
    fn a_decoder_joins_samples_split_between_pieces() {
        let bytes: Vec<u8> = (0..4000usize).map(|i| (i * 31 + i / 7) as u8).collect();
        let stored = TYPES
            .map(Stored::As)
            .into_iter()
            .chain([Stored::I8, Stored::F64]);
        for st in stored {
            for e in [Endian::Little, Endian::Big] {
                let whole = match st {
                    Stored::As(t) => decode_samples(&bytes, t, e),
                    Stored::I8 => Samples::I16(bytes.iter().map(|&b| b as i8 as i16).collect()),
                    Stored::F64 => Samples::F32(
                        bytes
                            .chunks_exact(8)
                            .map(|c| {
                                let mut a: [u8; 8] = c.try_into().unwrap();
                                if e == Endian::Big {
                                    a.reverse();
                                }
                                f64::from_le_bytes(a) as f32
                            })
                            .collect(),
                    ),
                };
                assert_eq!(whole.len(), bytes.len() / st.width());
                for piece in [1, 3, 5, 7, 1000, 4000] {
                    let mut d = Decoder::of(st, 0, e);
                    for p in bytes.chunks(piece) {
                        d.push(p);
                    }
                    let got = d.finish();
                    assert_eq!(got.sample_type(), st.read_as(), "{st:?}");
                    // (Compared as bytes: some of the f32 bit patterns are NaNs.)
                    assert_eq!(
                        encode_samples(&got, e),
                        encode_samples(&whole, e),
                        "{st:?} {e:?} pieces of {piece}"
                    );
                }
            }
        }
    }
}
