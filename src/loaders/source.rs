//! A loader's input: a file mapped into memory, or bytes already in memory. Samples a mapped
//! file stores as this machine does (its byte order, aligned) are read in place: they stay
//! in the page cache instead of being copied into memory of their own.

use std::path::Path;
use std::sync::Arc;

use super::samples::{Decoder, Stored, CHUNK};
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
        if let (Some((file, at)), true) = (self.in_file(part), native) {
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
        self.decode(part, Stored::As(t), e)
    }

    /// The samples `part` (a whole number stored as `stored` in byte order `e`, a part of
    /// these bytes) holds, decoded into an array a chunk at a time; the pages of a mapped
    /// file behind the chunk are released as it goes, so that decoding a mapped file holds
    /// the samples and one chunk, not the file's pages beside them.
    pub(super) fn decode(&self, part: &[u8], stored: Stored, e: Endian) -> Samples {
        let w = stored.width();
        let mut d = Decoder::of(stored, part.len() / w, e);
        self.each(part, w, &mut |c| d.push(c));
        d.finish()
    }

    /// Hands `part` (a part of these bytes) to `f` a chunk of whole `w`-byte values at a
    /// time, releasing the pages of a mapped file behind each chunk (see
    /// [`Source::decode`]).
    pub(super) fn each(&self, part: &[u8], w: usize, f: &mut dyn FnMut(&[u8])) {
        for c in part.chunks(CHUNK / w * w) {
            f(c);
            self.release(c);
        }
    }

    /// These bytes as a reader (for a decompressor, which reads its input once, front to
    /// back), releasing a mapped file's pages behind it a chunk at a time.
    pub(super) fn reader(&self) -> Reader<'a> {
        Reader {
            src: *self,
            at: 0,
            released: 0,
        }
    }

    /// Releases the pages of the mapped file behind `part`, when these bytes are a mapped
    /// file and `part` lies in it (else nothing).
    pub(super) fn release(&self, part: &[u8]) {
        if let Some((file, at)) = self.in_file(part) {
            file.release(at..at + part.len());
        }
    }

    /// The mapped file these bytes are and where `part` starts in it, when they are one and
    /// `part` lies in it.
    fn in_file(&self, part: &[u8]) -> Option<(&'a Arc<MappedFile>, usize)> {
        let file = self.file?;
        let at = (part.as_ptr() as usize).wrapping_sub(file.bytes().as_ptr() as usize);
        (at <= file.bytes().len() && part.len() <= file.bytes().len() - at).then_some((file, at))
    }
}

/// A [`Source`]'s bytes read front to back ([`Source::reader`]).
pub(super) struct Reader<'a> {
    src: Source<'a>,
    /// Bytes read so far.
    at: usize,
    /// Bytes whose pages have been released.
    released: usize,
}

impl Reader<'_> {
    /// Releases the pages behind what has been read, once they are a chunk's worth or the
    /// end is reached.
    fn behind(&mut self) {
        let end = self.at == self.src.bytes.len();
        if self.at - self.released >= CHUNK || (end && self.at > self.released) {
            self.src.release(&self.src.bytes[self.released..self.at]);
            self.released = self.at;
        }
    }
}

impl std::io::Read for Reader<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let rest = &self.src.bytes[self.at..];
        let n = rest.len().min(buf.len());
        buf[..n].copy_from_slice(&rest[..n]);
        self.at += n;
        self.behind();
        Ok(n)
    }
}

impl std::io::BufRead for Reader<'_> {
    fn fill_buf(&mut self) -> std::io::Result<&[u8]> {
        Ok(&self.src.bytes[self.at..])
    }
    fn consume(&mut self, n: usize) {
        self.at = (self.at + n).min(self.src.bytes.len());
        self.behind();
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::loaders::samples::decode_samples;

    /// A file in the temporary folder, removed when dropped.
    struct TempFile(std::path::PathBuf);

    impl Drop for TempFile {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }

    /// Decoding or decompressing a mapped file releases its pages behind it: afterwards the
    /// mapping holds at most about a chunk, where it held every page read before, and the
    /// samples are the bytes decoded in one piece.
    #[test]
    #[cfg(target_os = "linux")]
    fn decoding_a_mapped_file_releases_its_pages_behind_it() {
        let bytes: Vec<u8> = (0..24usize << 20)
            .map(|i| (i * 7 + i / 65537) as u8)
            .collect();
        let f =
            TempFile(std::env::temp_dir().join(format!("shearwarp-source-{}", std::process::id())));
        std::fs::write(&f.0, &bytes).unwrap();
        let input = Input::open(&f.0, 0).unwrap();
        let Input::Mapped(file) = &input else {
            panic!("a file of any size is mapped with map_from 0")
        };
        let src = input.source(0);
        let touch = || {
            std::hint::black_box(
                src.bytes
                    .iter()
                    .step_by(4096)
                    .map(|&b| b as u64)
                    .sum::<u64>(),
            )
        };
        let resident = || file.resident().expect("smaps lists the mapping");
        let part = &src.bytes[352..352 + (20 << 20)];
        for stored in [Stored::As(SampleType::U16), Stored::F64, Stored::I8] {
            touch();
            assert!(resident() >= 24 << 20, "every page read is resident");
            let got = src.decode(part, stored, Endian::Big);
            assert!(
                resident() <= 5 << 20,
                "{stored:?}: {} bytes stay",
                resident()
            );
            assert_eq!(got.len(), part.len() / stored.width());
            if let Stored::As(t) = stored {
                assert_eq!(got, decode_samples(part, t, Endian::Big));
            }
        }
        // Read through to the end as a decompressor reads: released a chunk at a time, and
        // the same bytes.
        touch();
        let mut all = Vec::new();
        std::io::Read::read_to_end(&mut src.tail(1000).reader(), &mut all).unwrap();
        assert_eq!(all, &bytes[1000..]);
        assert!(resident() <= 64 << 10, "{} bytes stay", resident());
        touch();
        let mut r = src.reader();
        let mut seen = 0;
        loop {
            let b = std::io::BufRead::fill_buf(&mut r).unwrap();
            if b.is_empty() {
                break;
            }
            let n = b.len().min(12345);
            assert_eq!(b[..n], bytes[seen..seen + n]);
            std::io::BufRead::consume(&mut r, n);
            seen += n;
        }
        assert_eq!(seen, bytes.len());
        assert!(resident() <= 64 << 10, "{} bytes stay", resident());
    }
}
