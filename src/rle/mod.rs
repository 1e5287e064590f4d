//! The run-length-encoded classified volume (Lacroute & Levoy 1994, §4.1), one per principal
//! axis, built from a [`ClassifiedVolume`] on first use and kept in [`Encodings`] (which the
//! renderer owns beside the classified volume).
//!
//! The volume is permuted so that k is the slice axis; each voxel scanline (fixed j, k) is
//! stored as the spans of its non-transparent voxels (a voxel is transparent when its class
//! has zero opacity). Only non-transparent voxels are kept, packed: their class index and, when
//! shading, their normal index. The compositor walks the spans of the two scanlines that feed
//! an intermediate scanline together and never touches transparent voxels.
//!
//! For the common case, one bilinear plane per slice, the pairs of neighbouring scanlines are
//! also stored merged ([`RleVolume::pair_runs`]): the runs of intermediate pixels the pair
//! feeds, each pointing at its pixels' right-hand voxels (class and normal, zero where
//! transparent) in both scanlines' tap arrays ([`RleVolume::row_taps`]; a scanline's array
//! covers the runs of both pairs it is in, so each voxel is stored once). Which pixels a pair
//! feeds does not depend on the view, so this is built once with the encoding; the compositor
//! then reads two 4-byte entries per pixel instead of keeping a cursor in each row's spans.
//! Row taps rather than per-pair taps store every voxel once rather than twice, and a frame
//! reads about as many bytes as they hold. Runs at most [`RUN_GAP`] pixels apart are joined,
//! the pixels between with zero taps (a no-op to composite, and cheaper than entering another
//! run). The measurements behind each choice are in `docs/performance.md`.

mod pairs;
mod segments;
mod spans;

pub use segments::SegmentRuns;

use std::sync::OnceLock;

use crate::classify::{ClassifiedVolume, Mode};

/// A row pair's pixel runs at most this many pixels apart are stored as one run, the pixels
/// between with zero taps ([`RleVolume::pair_runs`]). Compositing such a pixel adds a zero
/// sample, which leaves it bitwise as it was, and costs less than entering another run (the
/// compositor's instructions fall up to a gap of about 8: `docs/performance.md`).
pub const RUN_GAP: u32 = 8;

/// The run-length encodings of one classified volume, one per principal axis, each built on
/// first use: only the axes views actually use are ever encoded.
#[derive(Debug, Default)]
pub struct Encodings {
    axes: [OnceLock<RleVolume>; 3],
    /// Per principal axis, the pixels pre-integrated compositing visits.
    segments: [OnceLock<SegmentRuns>; 3],
}

impl Encodings {
    /// No encoding built yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The encoding of `cv`'s composite classes (and normals) for principal axis `axis`
    /// (0 = x, 1 = y, 2 = z), built on first use. Every call must pass the same classified
    /// volume (after a reclassification, start from new `Encodings`).
    pub fn axis(&self, cv: &ClassifiedVolume, axis: usize) -> &RleVolume {
        self.axis_with_progress(cv, axis, &|_| {})
    }

    /// [`Encodings::axis`], reporting the fraction of the encoding built to `progress` when
    /// it is built now.
    pub fn axis_with_progress(
        &self,
        cv: &ClassifiedVolume,
        axis: usize,
        progress: &(dyn Fn(f64) + Sync),
    ) -> &RleVolume {
        self.axes[axis].get_or_init(|| {
            RleVolume::build_with_progress(
                axis,
                &cv.voxels(Mode::Composite),
                &cv.opaque_classes(),
                Some(cv.occupied_blocks()),
                progress,
            )
        })
    }

    /// The runs of pixels at which `cv`'s pre-integrated segments can have opacity, for
    /// principal axis `axis`, built on first use (the same classified volume every call,
    /// as [`Encodings::axis`]).
    pub fn segments(&self, cv: &ClassifiedVolume, axis: usize) -> &SegmentRuns {
        self.segments[axis].get_or_init(|| SegmentRuns::build(cv, axis))
    }

    /// The principal axes whose encoding has been built.
    pub fn built(&self) -> Vec<usize> {
        (0..3).filter(|&a| self.axes[a].get().is_some()).collect()
    }

    /// Bytes held by the encodings built so far.
    pub fn bytes(&self) -> usize {
        let segments: usize = self
            .segments
            .iter()
            .filter_map(|r| r.get())
            .map(SegmentRuns::bytes)
            .sum();
        self.axes
            .iter()
            .filter_map(|r| r.get())
            .map(RleVolume::bytes)
            .sum::<usize>()
            + segments
    }
}

/// One run of non-transparent voxels in a scanline.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Span {
    /// First voxel (i) of the run.
    pub start: u32,
    /// Number of voxels.
    pub len: u32,
    /// Index of the run's first voxel in its slice's packed voxels (from
    /// [`RleVolume::voxel_base`]).
    pub offset: u32,
}

/// A run of intermediate pixels that a pair of neighbouring voxel rows feeds (see
/// [`RleVolume::pair_runs`]).
///
/// Eight bytes: a frame at 4x reads half a million of them per axis, so every field is 16-bit
/// (the encoding builds pair runs only when n_i + 1 fits in 16 bits; see
/// [`RleVolume::has_pairs`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PairRun {
    /// First pixel: voxel i's pixel, i.e. the pixel whose right-hand taps are voxels `start`.
    pub start: u16,
    /// Number of pixels.
    pub len: u16,
    /// Index of the run's first pixel's tap in row b − 1's and in row b's tap array, from the
    /// start of that row's taps (the bases [`RleVolume::pair_runs`] returns).
    pub taps: [u16; 2],
}

/// A run-length-encoded classified volume for one principal axis.
///
/// Its fields are private, so that an `RleVolume` comes only from [`RleVolume::build`], whose
/// spans all lie inside the packed arrays and whose largest indices are the ones stored: the
/// compositor relies on both to index without bounds checks (see `composite::tables`).
///
/// Each slice addresses its own entries (spans, voxels, pair runs, row taps) with 32-bit
/// offsets from where its entries start (a 64-bit base per slice), so the compact layout
/// holds for a volume of any size; only one slice's entries must fit in 32 bits
/// ([`slice_fits`]).
#[derive(Debug)]
pub struct RleVolume {
    /// Sizes (n_i, n_j, n_k).
    n: [usize; 3],
    /// Per slice k, where its entries start in the arrays below; entry n_k holds their
    /// lengths.
    base: Vec<SliceBase>,
    /// `row_start[k·(n_j + 1) + j] .. row_start[k·(n_j + 1) + j + 1]` are the spans of
    /// scanline (j, k), from slice k's first span.
    row_start: Vec<u32>,
    /// All spans, scanline by scanline (each span's `offset` from its slice's first voxel).
    spans: Vec<Span>,
    /// Class of each non-transparent voxel, packed.
    class: Vec<u16>,
    /// Normal index of each non-transparent voxel, packed (empty without shading).
    normal: Vec<u16>,
    /// Per slice k, the box `[i_lo, i_hi, j_lo, j_hi]` (half-open) holding its
    /// non-transparent voxels; empty (`i_lo >= i_hi`) for an empty slice.
    slice_box: Vec<[u32; 4]>,
    /// The largest class and normal index stored (0 when none).
    max_index: [u16; 2],
    /// `pair_start[k·(n_j + 2) + b] ..` the next: the pixel runs of voxel rows (b − 1, b)
    /// of slice k, from the slice's first run.
    pair_start: Vec<u32>,
    pair_runs: Vec<PairRun>,
    /// `row_base[k·(n_j + 2) + j + 1]`: where row j's taps start in `row_taps`, from slice
    /// k's first tap; rows −1 and n_j (missing) start at 0, the n_i + 1 zeros in front of
    /// each slice's taps.
    row_base: Vec<u32>,
    row_taps: Vec<[u16; 2]>,
}

/// One slice's row pairs ([`RleVolume::slice_pairs`]).
#[derive(Clone, Copy, Debug)]
pub struct SlicePairs<'a> {
    runs: &'a [PairRun],
    start: &'a [u32],
    row_base: &'a [u32],
    tap: usize,
}

impl<'a> SlicePairs<'a> {
    /// The pixel runs of voxel rows (b − 1, b), b = 0 ..= n_j, and where the two rows' taps
    /// start in [`RleVolume::row_taps`] ([`RleVolume::pair_runs`]).
    #[inline(always)]
    pub fn at(&self, b: usize) -> (&'a [PairRun], [usize; 2]) {
        let (s, t) = (self.start, self.row_base);
        (
            &self.runs[s[b] as usize..s[b + 1] as usize],
            [self.tap + t[b] as usize, self.tap + t[b + 1] as usize],
        )
    }
}

/// Where one slice's entries start in an [`RleVolume`]'s arrays: its spans, packed voxels,
/// pair runs and row taps. The slice's own offsets (span offsets, row starts, pair starts,
/// row bases) count from these, in 32 bits.
#[derive(Clone, Copy, Debug, Default)]
struct SliceBase {
    span: usize,
    voxel: usize,
    run: usize,
    tap: usize,
}

/// Whether the slices of an encoding of sizes (n_i, n_j, n_k) can address their entries with
/// 32-bit offsets: a slice holds at most n_j scanlines of n_i voxels and n_i + 1 pixel taps
/// (and fewer spans and runs). The volume's size does not matter ([`RleVolume`]).
pub fn slice_fits(n: [usize; 3]) -> bool {
    let [ni, nj, _] = n.map(|x| x as u64);
    (ni + 1) * (nj + 1) < u32::MAX as u64
}

/// `out` cut into consecutive pieces of the given lengths.
pub(super) fn split_lengths<T>(
    mut out: &mut [T],
    lens: impl Iterator<Item = usize>,
) -> Vec<&mut [T]> {
    let mut pieces = Vec::new();
    for l in lens {
        let (a, b) = std::mem::take(&mut out).split_at_mut(l);
        pieces.push(a);
        out = b;
    }
    pieces
}

/// Merges two lists of half-open intervals (`iv` of each item), each sorted by start, where
/// they overlap, touch or lie at most `gap` apart, and hands each merged interval `[lo, hi)`
/// to `out`, in order.
pub(crate) fn merge_intervals<T>(
    a: &[T],
    b: &[T],
    gap: u32,
    iv: impl Fn(&T) -> (u32, u32),
    mut out: impl FnMut(u32, u32),
) {
    let (mut x, mut y) = (0, 0);
    let mut open: Option<(u32, u32)> = None;
    loop {
        let next = match (a.get(x), b.get(y)) {
            (Some(p), Some(q)) if iv(p).0 <= iv(q).0 => {
                x += 1;
                iv(p)
            }
            (_, Some(q)) => {
                y += 1;
                iv(q)
            }
            (Some(p), None) => {
                x += 1;
                iv(p)
            }
            (None, None) => break,
        };
        open = match open {
            Some((lo, hi)) if next.0 <= hi + gap => Some((lo, hi.max(next.1))),
            Some(o) => {
                out(o.0, o.1);
                Some(next)
            }
            None => Some(next),
        };
    }
    if let Some((lo, hi)) = open {
        out(lo, hi);
    }
}

impl RleVolume {
    /// Sizes (n_i, n_j, n_k).
    pub fn n(&self) -> [usize; 3] {
        self.n
    }

    /// Class of each non-transparent voxel, packed (a span's voxels from its slice's
    /// [`RleVolume::voxel_base`] plus its `offset` on).
    #[inline(always)]
    pub fn classes(&self) -> &[u16] {
        &self.class
    }

    /// Normal index of each non-transparent voxel, packed (empty without shading).
    #[inline(always)]
    pub fn normals(&self) -> &[u16] {
        &self.normal
    }

    /// The box `[i_lo, i_hi, j_lo, j_hi]` (half-open) holding slice k's non-transparent
    /// voxels; empty (`i_lo >= i_hi`) for an empty slice.
    #[inline(always)]
    pub fn slice_box(&self, k: usize) -> [u32; 4] {
        self.slice_box[k]
    }

    /// Whether the pair runs were built (exactly when n_i + 1 < 2^16; else
    /// [`RleVolume::pair_runs`] is empty and the compositor walks the rows' spans).
    #[inline(always)]
    pub fn has_pairs(&self) -> bool {
        !self.pair_start.is_empty()
    }

    /// The pixel runs of voxel rows (b − 1, b) of slice k, b = 0 ..= n_j (see [`PairRun`]),
    /// and where the two rows' taps start in [`RleVolume::row_taps`]. Empty without
    /// [`RleVolume::has_pairs`].
    #[inline(always)]
    pub fn pair_runs(&self, b: usize, k: usize) -> (&[PairRun], [usize; 2]) {
        match self.slice_pairs(k) {
            Some(p) => p.at(b),
            None => (&[], [0; 2]),
        }
    }

    /// Slice k's row pairs, for a loop over its scanlines: `slice_pairs(k)?.at(b)` is
    /// `pair_runs(b, k)`, with the slice's bases looked up once. `None` without
    /// [`RleVolume::has_pairs`].
    #[inline(always)]
    pub fn slice_pairs(&self, k: usize) -> Option<SlicePairs<'_>> {
        if !self.has_pairs() {
            return None;
        }
        let (base, r) = (self.base[k], k * (self.n[1] + 2));
        Some(SlicePairs {
            runs: &self.pair_runs[base.run..self.base[k + 1].run],
            start: &self.pair_start[r..r + self.n[1] + 2],
            row_base: &self.row_base[r..r + self.n[1] + 2],
            tap: base.tap,
        })
    }

    /// The right-hand taps of the pair runs' pixels, row by row: with `(runs, base) =
    /// pair_runs(b, k)`, `row_taps()[base[r] + run.taps[r] + q]` is (class, normal) of voxel
    /// `run.start + q` of the run's row r (0: b − 1, 1: b), zero for a transparent voxel or a
    /// missing row (normals zero without shading).
    #[inline(always)]
    pub fn row_taps(&self) -> &[[u16; 2]] {
        &self.row_taps
    }

    /// The largest class index stored (0 when none).
    pub fn max_class(&self) -> u16 {
        self.max_index[0]
    }

    /// The largest normal index stored (0 when none).
    pub fn max_normal(&self) -> u16 {
        self.max_index[1]
    }

    /// The spans of scanline (j, k). Their offsets count from slice k's first voxel,
    /// [`RleVolume::voxel_base`]`(k)`.
    #[inline(always)]
    pub fn row(&self, j: usize, k: usize) -> &[Span] {
        let (s, r) = (self.base[k].span, k * (self.n[1] + 1) + j);
        &self.spans[s + self.row_start[r] as usize..s + self.row_start[r + 1] as usize]
    }

    /// Slice k's classes and normals (the latter empty without shading): voxel i of a span
    /// of the slice is at `offset + (i − start)` in each.
    #[inline(always)]
    pub fn slice_voxels(&self, k: usize) -> (&[u16], &[u16]) {
        let (a, b) = (self.base[k].voxel, self.base[k + 1].voxel);
        (
            &self.class[a..b],
            if self.normal.is_empty() {
                &[]
            } else {
                &self.normal[a..b]
            },
        )
    }

    /// Where slice k's voxels start in [`RleVolume::classes`] and [`RleVolume::normals`]:
    /// voxel i of a span of the slice (`start ≤ i < start + len`) is at
    /// `voxel_base(k) + offset + (i − start)`.
    #[inline(always)]
    pub fn voxel_base(&self, k: usize) -> usize {
        self.base[k].voxel
    }

    /// Number of non-transparent voxels stored.
    pub fn voxels(&self) -> usize {
        self.class.len()
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.base.len() * std::mem::size_of::<SliceBase>()
            + self.row_start.len() * 4
            + self.spans.len() * std::mem::size_of::<Span>()
            + (self.class.len() + self.normal.len()) * 2
            + self.pair_start.len() * 4
            + self.pair_runs.len() * std::mem::size_of::<PairRun>()
            + self.row_base.len() * 4
            + self.row_taps.len() * 4
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_slice_must_fit_in_32_bit_offsets() {
        // 2048 x 2048 x 1344 voxels (5.6 G, past 2^32 in all) have slices of 4 M entries.
        assert!(slice_fits([2048, 2048, 1344]));
        assert!(slice_fits([65534, 65534, 1 << 20]));
        // A slice of (n_i + 1)(n_j + 1) >= 2^32 entries does not.
        assert!(!slice_fits([65535, 65535, 1]));
        assert!(!slice_fits([1 << 20, 1 << 12, 1]));
    }
}
