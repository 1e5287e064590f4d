//! A loader's input: a file mapped into memory, or bytes already in memory. Samples a mapped
//! file stores as this machine does (its byte order, aligned) are read in place: they stay
//! in the page cache instead of being copied into memory of their own.

use std::path::Path;
use std::sync::Arc;

use super::samples::decode_samples;
use super::Endian;
use crate::volume::{MappedFile, SampleType, Samples, Store};

/// The bytes a loader parses, and the mapped file they are, if they are one.
#[derive(Clone, Copy)]
pub(super) struct Source<'a> {
    pub(super) bytes: &'a [u8],
    file: Option<&'a Arc<MappedFile>>,
}

impl<'a> Source<'a> {
    /// Bytes in memory: samples are decoded from them.
    pub(super) fn memory(bytes: &'a [u8]) -> Source<'a> {
        Source { bytes, file: None }
    }
    /// A mapped file's bytes: samples may be read in place.
    pub(super) fn mapped(file: &'a Arc<MappedFile>) -> Source<'a> {
        Source {
            bytes: file.bytes(),
            file: Some(file),
        }
    }
    /// These bytes from `start` on (at most to the end).
    pub(super) fn tail(&self, start: usize) -> Source<'a> {
        Source {
            bytes: &self.bytes[start.min(self.bytes.len())..],
            file: self.file,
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

/// Maps the file at `path` read-only.
pub(super) fn map(path: &Path) -> std::io::Result<Arc<MappedFile>> {
    let f = std::fs::File::open(path)?;
    MappedFile::new(&f).map(Arc::new)
}
