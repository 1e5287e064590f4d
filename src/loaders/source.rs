//! A loader's input: a file mapped into memory, or bytes already in memory. Samples a mapped
//! file stores as this machine does (its byte order, aligned) are read in place: they stay
//! in the page cache instead of being copied into memory of their own.

use std::path::Path;
use std::sync::Arc;

use super::samples::decode_samples;
use super::Endian;
use crate::volume::{MappedFile, SampleType, Samples, Store};

/// Files of at least this many bytes are mapped, smaller ones read, unless
/// [`super::LoadOptions::map_from`] says otherwise: mapping pays for itself in memory only
/// for big files, and a small one read keeps the allocations the frame loops were measured
/// with (docs/performance.md, "Big volumes").
pub const MAP_FROM: u64 = 64 << 20;

/// A file's bytes: mapped, or read into memory.
pub(super) enum Input {
    Mapped(Arc<MappedFile>),
    Read(Vec<u8>),
}

impl Input {
    /// The file at `path`, mapped when it holds at least `map_from` bytes and can be mapped
    /// (a pipe cannot), read otherwise.
    pub(super) fn open(path: &Path, map_from: u64) -> std::io::Result<Input> {
        let f = std::fs::File::open(path)?;
        let len = f.metadata()?.len();
        if len >= map_from {
            if let Ok(m) = MappedFile::new(&f) {
                return Ok(Input::Mapped(Arc::new(m)));
            }
        }
        let mut bytes = Vec::new();
        std::io::Read::read_to_end(&mut &f, &mut bytes)?;
        Ok(Input::Read(bytes))
    }
    /// The bytes to parse; files that they name are opened with the same `map_from`.
    pub(super) fn source(&self, map_from: u64) -> Source<'_> {
        match self {
            Input::Mapped(file) => Source {
                bytes: file.bytes(),
                file: Some(file),
                map_from,
            },
            Input::Read(bytes) => Source {
                bytes,
                file: None,
                map_from,
            },
        }
    }
}

/// The bytes a loader parses, the mapped file they are, if they are one, and from what size
/// the files they name are mapped.
#[derive(Clone, Copy)]
pub(super) struct Source<'a> {
    pub(super) bytes: &'a [u8],
    file: Option<&'a Arc<MappedFile>>,
    pub(super) map_from: u64,
}

impl<'a> Source<'a> {
    /// Bytes in memory: samples are decoded from them.
    pub(super) fn memory(bytes: &'a [u8]) -> Source<'a> {
        Source {
            bytes,
            file: None,
            map_from: MAP_FROM,
        }
    }
    /// These bytes from `start` on (at most to the end).
    pub(super) fn tail(&self, start: usize) -> Source<'a> {
        Source {
            bytes: &self.bytes[start.min(self.bytes.len())..],
            file: self.file,
            map_from: self.map_from,
        }
    }
    /// The samples `part` (a whole number of type `t` in byte order `e`, a part of these
    /// bytes) holds: read in place from the mapped file when it is one and the samples are
    /// stored as this machine stores them, decoded into an array otherwise.
    pub(super) fn samples(&self, part: &[u8], t: SampleType, e: Endian) -> Samples {
        let native = t == SampleType::U8 || (e == Endian::Little) == cfg!(target_endian = "little");
        if let (Some(file), true) = (self.file, native) {
            let start = file.bytes().as_ptr() as usize;
            let at = (part.as_ptr() as usize).wrapping_sub(start);
            if at <= file.bytes().len() && part.len() <= file.bytes().len() - at {
                let n = part.len() / t.size();
                let mapped = match t {
                    SampleType::U8 => Store::mapped(file, at, n).map(Samples::U8),
                    SampleType::U16 => Store::mapped(file, at, n).map(Samples::U16),
                    SampleType::I16 => Store::mapped(file, at, n).map(Samples::I16),
                    SampleType::F32 => Store::mapped(file, at, n).map(Samples::F32),
                };
                if let Some(s) = mapped {
                    return s;
                }
            }
        }
        decode_samples(part, t, e)
    }
}

/// `n` samples of type `t` in byte order `e` from byte `skip` of the file at `path`, whose
/// length `len` the caller has checked holds them: read in place from the mapped file when
/// it has at least `map_from` bytes (decoded from the mapping when not stored as this machine
/// stores them), else read straight into their array, a chunk at a time.
pub(super) fn samples_at(
    path: &Path,
    (len, skip): (u64, u64),
    (n, t, e): (usize, SampleType, Endian),
    map_from: u64,
) -> std::io::Result<Samples> {
    let mut f = std::fs::File::open(path)?;
    if len >= map_from {
        if let Ok(m) = MappedFile::new(&f) {
            let file = Arc::new(m);
            let src = Input::Mapped(file);
            let at = usize::try_from(skip).unwrap_or(usize::MAX);
            let s = src.source(map_from);
            let part = s
                .bytes
                .get(at..)
                .and_then(|b| b.get(..n * t.size()))
                .ok_or_else(|| std::io::Error::from(std::io::ErrorKind::UnexpectedEof))?;
            return Ok(s.samples(part, t, e));
        }
    }
    std::io::Seek::seek(&mut f, std::io::SeekFrom::Start(skip))?;
    super::samples::read_samples(&mut f, n, t, e)
}
