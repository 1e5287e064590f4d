//! Where a volume's samples live: in an array of their own, or in a file mapped into memory
//! (read in place: the operating system pages them in as they are read, from its page cache).

use std::fmt;
use std::ops::{Deref, DerefMut, Range};
use std::sync::Arc;

/// The sample types a [`Store`] holds: plain numbers, for which every bit pattern of their
/// size is a value, so a file's bytes can be read as them in place.
pub trait Element: Copy + Send + Sync + PartialEq + fmt::Debug + 'static + sealed::Sealed {}

impl Element for u8 {}
impl Element for u16 {}
impl Element for i16 {}
impl Element for f32 {}

mod sealed {
    pub trait Sealed {}
    impl Sealed for u8 {}
    impl Sealed for u16 {}
    impl Sealed for i16 {}
    impl Sealed for f32 {}
}

/// A file mapped read-only into memory.
#[derive(Debug)]
pub struct MappedFile(memmap2::Mmap);

impl MappedFile {
    /// Maps `file` read-only.
    ///
    /// The file must not be written or truncated while the mapping lives (a truncation
    /// makes a later read of the lost pages a bus error): the contract of every memory-mapped
    /// reader, which is why the loaders map only the files they read volumes from.
    pub fn new(file: &std::fs::File) -> std::io::Result<MappedFile> {
        // SAFETY: a read-only shared mapping of a file opened for reading. Rust's aliasing
        // rules hold as long as nothing writes the file while it is mapped (above).
        unsafe { memmap2::Mmap::map(file) }.map(MappedFile)
    }
    /// The file's bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.0
    }

    /// Tells the operating system that the file's bytes `range` are not needed soon: their
    /// pages leave this process's resident memory (they stay in the page cache, and a later
    /// read maps them again). A range past the file's end is cut at it.
    pub fn release(&self, range: Range<usize>) {
        #[cfg(unix)]
        {
            let (start, end) = (range.start.min(self.0.len()), range.end.min(self.0.len()));
            if start >= end {
                return;
            }
            // SAFETY: MADV_DONTNEED on a shared read-only file mapping drops the pages from
            // this process only; the next read of them faults the same bytes back in from
            // the file (which is not written while mapped, see `MappedFile::new`), so no
            // slice borrowed from the mapping sees a change, including the bytes outside the
            // range on its first and last pages (memmap2 rounds the start down to a page;
            // the range lies within the mapping, checked above).
            let _ = unsafe {
                self.0.unchecked_advise_range(
                    memmap2::UncheckedAdvice::DontNeed,
                    start,
                    end - start,
                )
            };
        }
        #[cfg(not(unix))]
        let _ = range;
    }

    /// Bytes of the mapping resident in this process (its `Rss` in `/proc/self/smaps`), for
    /// tests of what releasing leaves; `None` where that cannot be read.
    #[cfg(test)]
    pub(crate) fn resident(&self) -> Option<usize> {
        let start = self.0.as_ptr() as usize;
        let smaps = std::fs::read_to_string("/proc/self/smaps").ok()?;
        let mut lines = smaps.lines();
        while let Some(l) = lines.next() {
            let range = l.split_whitespace().next()?;
            let Some((a, b)) = range.split_once('-') else {
                continue;
            };
            let (a, b) = (
                usize::from_str_radix(a, 16).ok()?,
                usize::from_str_radix(b, 16).ok()?,
            );
            if !(a..b).contains(&start) {
                continue;
            }
            let rss = lines.find(|l| l.starts_with("Rss:"))?;
            let kb: usize = rss.split_whitespace().nth(1)?.parse().ok()?;
            return Some(kb << 10);
        }
        None
    }
}

/// Samples of type `T`: owned, or read in place from a mapped file. Either way they read as
/// a slice (`Deref<Target = [T]>`); writing to mapped samples copies them into an array
/// first.
pub struct Store<T: Element> {
    inner: Inner<T>,
}

enum Inner<T> {
    Owned(Vec<T>),
    Mapped {
        file: Arc<MappedFile>,
        /// Byte offset of the first sample in the file.
        offset: usize,
        /// Number of samples.
        len: usize,
    },
}

impl<T: Element> Store<T> {
    /// The `len` samples of `file` from byte `offset`, read in place, when they are there
    /// and aligned for `T` (`None` otherwise). The bytes must be in the machine's byte order
    /// (the caller checks).
    pub fn mapped(file: &Arc<MappedFile>, offset: usize, len: usize) -> Option<Store<T>> {
        let size = std::mem::size_of::<T>();
        let end = len.checked_mul(size)?.checked_add(offset)?;
        let bytes = file.bytes();
        let first = bytes.as_ptr() as usize + offset;
        if end > bytes.len() || !first.is_multiple_of(std::mem::align_of::<T>()) {
            return None;
        }
        Some(Store {
            inner: Inner::Mapped {
                file: Arc::clone(file),
                offset,
                len,
            },
        })
    }

    /// True when the samples are read in place from a mapped file.
    pub fn is_mapped(&self) -> bool {
        matches!(self.inner, Inner::Mapped { .. })
    }

    /// The samples as an array of their own (a copy when they are mapped).
    pub fn into_vec(self) -> Vec<T> {
        match self.inner {
            Inner::Owned(v) => v,
            Inner::Mapped { .. } => self.to_vec(),
        }
    }

    /// Tells the operating system that samples `range` are not needed soon: mapped samples
    /// leave this process's resident memory (they stay in the page cache, and a later read
    /// maps them again); owned samples are untouched. A pass over a volume larger than
    /// memory calls this behind itself, so that what stays resident follows what is still
    /// read.
    pub fn release(&self, range: Range<usize>) {
        if let Inner::Mapped { file, offset, len } = &self.inner {
            let size = std::mem::size_of::<T>();
            let (start, end) = (range.start.min(*len), range.end.min(*len));
            if start < end {
                file.release(offset + start * size..offset + end * size);
            }
        }
    }
}

impl<T: Element> Deref for Store<T> {
    type Target = [T];
    #[inline]
    fn deref(&self) -> &[T] {
        match &self.inner {
            Inner::Owned(v) => v,
            Inner::Mapped { file, offset, len } => {
                // SAFETY: `mapped` checked that `len` samples from `offset` lie within the
                // mapping and that the first is aligned for `T`; every bit pattern is a `T`
                // (`Element`); the mapping lives as long as `file`, which `self` holds, and
                // is only read.
                unsafe {
                    std::slice::from_raw_parts(file.bytes().as_ptr().add(*offset).cast::<T>(), *len)
                }
            }
        }
    }
}

impl<T: Element> DerefMut for Store<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        if let Inner::Mapped { .. } = self.inner {
            self.inner = Inner::Owned(self.to_vec());
        }
        match &mut self.inner {
            Inner::Owned(v) => v,
            Inner::Mapped { .. } => unreachable!("copied above"),
        }
    }
}

impl<T: Element> From<Vec<T>> for Store<T> {
    fn from(v: Vec<T>) -> Self {
        Store {
            inner: Inner::Owned(v),
        }
    }
}

impl<T: Element> FromIterator<T> for Store<T> {
    fn from_iter<I: IntoIterator<Item = T>>(iter: I) -> Self {
        Vec::from_iter(iter).into()
    }
}

impl<T: Element> Clone for Store<T> {
    /// Owned samples are copied; mapped ones share the mapping.
    fn clone(&self) -> Self {
        Store {
            inner: match &self.inner {
                Inner::Owned(v) => Inner::Owned(v.clone()),
                Inner::Mapped { file, offset, len } => Inner::Mapped {
                    file: Arc::clone(file),
                    offset: *offset,
                    len: *len,
                },
            },
        }
    }
}

impl<T: Element> PartialEq for Store<T> {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl<T: Element> fmt::Debug for Store<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let how = if self.is_mapped() { "mapped" } else { "owned" };
        write!(f, "Store({how}, {} samples)", self.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn mapped_file(bytes: &[u8]) -> (tempfile_path::Guard, Arc<MappedFile>) {
        let guard = tempfile_path::Guard::new(bytes);
        let f = std::fs::File::open(&guard.0).unwrap();
        (guard, Arc::new(MappedFile::new(&f).unwrap()))
    }

    /// A file in the temporary folder, removed when dropped.
    mod tempfile_path {
        pub struct Guard(pub std::path::PathBuf);
        impl Guard {
            pub fn new(bytes: &[u8]) -> Guard {
                use std::sync::atomic::{AtomicUsize, Ordering};
                static N: AtomicUsize = AtomicUsize::new(0);
                let p = std::env::temp_dir().join(format!(
                    "shearwarp-store-{}-{}",
                    std::process::id(),
                    N.fetch_add(1, Ordering::Relaxed)
                ));
                std::fs::write(&p, bytes).unwrap();
                Guard(p)
            }
        }
        impl Drop for Guard {
            fn drop(&mut self) {
                let _ = std::fs::remove_file(&self.0);
            }
        }
    }

    #[test]
    fn mapped_samples_read_the_files_bytes_in_place_and_survive_release() {
        let values: Vec<u16> = (0..5000u16).map(|i| i.wrapping_mul(7919)).collect();
        let mut bytes = vec![0u8; 2];
        for v in &values {
            bytes.write_all(&v.to_ne_bytes()).unwrap();
        }
        let (_g, file) = mapped_file(&bytes);
        let s = Store::<u16>::mapped(&file, 2, values.len()).expect("aligned, in bounds");
        assert!(s.is_mapped());
        assert_eq!(&*s, &values[..]);
        // Dropping the pages changes nothing a later read sees.
        s.release(0..values.len());
        s.release(100..4000);
        assert_eq!(&*s, &values[..]);
        // Misaligned, or past the end: not mapped.
        assert!(Store::<u16>::mapped(&file, 1, 10).is_none());
        assert!(Store::<u16>::mapped(&file, 2, values.len() + 1).is_none());
        assert!(Store::<u16>::mapped(&file, 2, usize::MAX).is_none());
    }

    /// Released pages leave the process (the mapping's resident bytes fall from the whole
    /// file to at most the pages shared with bytes outside the range) and read back the same.
    #[test]
    #[cfg(target_os = "linux")]
    fn released_pages_leave_the_process_and_read_back_the_same() {
        let bytes: Vec<u8> = (0..8usize << 20)
            .map(|i| (i * 13 + i / 4099) as u8)
            .collect();
        let (_g, file) = mapped_file(&bytes);
        let sum = |b: &[u8]| b.iter().step_by(512).map(|&x| x as u64).sum::<u64>();
        let want = sum(&bytes);
        assert_eq!(sum(file.bytes()), want);
        let before = file.resident().expect("smaps lists the mapping");
        assert!(before >= 8 << 20, "every page read is resident: {before}");
        file.release(1000..(8 << 20) - 1000);
        let after = file.resident().unwrap();
        assert!(after <= 64 << 10, "released, {after} bytes stay resident");
        assert_eq!(sum(file.bytes()), want);
        // Past the end: cut at it.
        file.release(0..usize::MAX);
        assert!(file.resident().unwrap() <= 64 << 10);
    }

    #[test]
    fn writing_mapped_samples_copies_them_and_leaves_the_file_alone() {
        let bytes: Vec<u8> = (0..=255).collect();
        let (g, file) = mapped_file(&bytes);
        let mut s = Store::<u8>::mapped(&file, 0, 256).unwrap();
        let shared = s.clone();
        s[3] = 99;
        assert!(!s.is_mapped() && shared.is_mapped());
        assert_eq!((s[3], shared[3], s[4]), (99, 3, 4));
        assert_eq!(std::fs::read(&g.0).unwrap(), bytes);
        assert_eq!(shared.into_vec(), bytes);
    }
}
