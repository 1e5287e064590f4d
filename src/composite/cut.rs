//! A cut (crop box and clip planes) in the compositor: the voxels each row of the encoding
//! keeps, found once per cut and axis, the box they span per slice, and the few cut spans
//! the pixels beside a row pair's window need.

use std::sync::OnceLock;

use super::opaque::{next_open, over_step};
use super::pixel::Px;
use super::planes::SliceParams;
use super::rows::{sample, FAR};
use super::tables::Tables;
use crate::clip::VoxelClip;
use crate::rle::{PairRun, RleVolume, Span};

/// A cut as the compositor uses it: the voxel test and, per principal axis, the rows of the
/// encoding it keeps (made on first use and kept for later frames). Made for
/// one renderer's encodings: after a reclassification, make a new one.
pub struct Cut {
    clip: VoxelClip,
    rows: [OnceLock<CutRows>; 3],
}

impl Cut {
    /// The cut `clip` (resolved for the volume), no rows found yet.
    pub fn new(clip: VoxelClip) -> Cut {
        Cut {
            clip,
            rows: Default::default(),
        }
    }

    /// The voxel test.
    pub fn voxels(&self) -> &VoxelClip {
        &self.clip
    }

    /// The rows of `rle`, the encoding of principal axis `axis`, the cut keeps.
    pub(super) fn rows(&self, rle: &RleVolume, axis: usize) -> &CutRows {
        self.rows[axis].get_or_init(|| CutRows::new(rle, &self.clip, axis))
    }
}

/// The interval of voxels each row of one encoding keeps under a cut.
pub(super) struct CutRows {
    /// Crop range along the encoding's j.
    j: (usize, usize),
    /// Per slice, the box `[i0, i1, j0, j1]` of the non-transparent voxels the cut keeps
    /// (`i0 ≥ i1` when none).
    boxes: Vec<[usize; 4]>,
    nj: usize,
    /// `[lo, hi)` of row j of slice k at `k·n_j + j`; rows outside the crop or without
    /// spans are left empty.
    rows: Vec<(u32, u32)>,
    /// [`CutRows::pair_window`] of rows `b − 1` and `b` of slice k at `k·(n_j + 1) + b`
    /// (`u32::MAX` for [`FAR`]).
    windows: Vec<(u32, u32)>,
}

impl CutRows {
    /// The kept interval of every row of `rle` (principal axis `axis`) that holds spans.
    pub(super) fn new(rle: &RleVolume, clip: &VoxelClip, axis: usize) -> CutRows {
        let [_, nj, nk] = rle.n();
        let j = clip.crop_range((axis + 2) % 3);
        let k = clip.crop_range(axis);
        let mut rows = vec![(0u32, 0u32); nj * nk];
        let mut boxes = vec![[usize::MAX, 0, usize::MAX, 0]; nk];
        for kk in k.0..k.1.min(nk) {
            let [i0, i1, j0, j1] = rle.slice_box(kk).map(|x| x as usize);
            if i0 >= i1 {
                continue;
            }
            let bx = &mut boxes[kk];
            for jj in j0.max(j.0)..j1.min(j.1) {
                let (lo, hi) = clip.interval(axis, jj, kk);
                let (lo, hi) = (lo as u32, hi as u32);
                rows[kk * nj + jj] = (lo, hi);
                // The first kept voxel: in the first span that ends past `lo`; the last: in
                // the last span that starts before `hi`.
                let spans = rle.row(jj, kk);
                let first = spans.get(spans.partition_point(|s| s.start + s.len <= lo));
                let last = spans
                    .partition_point(|s| s.start < hi)
                    .checked_sub(1)
                    .map(|i| &spans[i]);
                if let (Some(a), Some(e)) = (first, last) {
                    let (a, e) = (a.start.max(lo) as usize, (e.start + e.len).min(hi) as usize);
                    if a < e {
                        *bx = [bx[0].min(a), bx[1].max(e), bx[2].min(jj), jj + 1];
                    }
                }
            }
        }
        // Pixel a reads voxels a − 1 and a: from lo + 1 to hi − 1 both are kept, and beyond
        // a row's spans both are transparent.
        let mut windows = vec![(0u32, u32::MAX); (nj + 1) * nk];
        for kk in 0..nk {
            for b in 0..=nj {
                let w = &mut windows[kk * (nj + 1) + b];
                for jj in [b.wrapping_sub(1), b] {
                    let spans = if jj < nj { rle.row(jj, kk) } else { &[] };
                    let (Some(first), Some(last)) = (spans.first(), spans.last()) else {
                        continue;
                    };
                    let (lo, hi) = rows[kk * nj + jj];
                    if lo >= hi {
                        *w = (0, 0);
                        break;
                    }
                    if first.start < lo {
                        w.0 = w.0.max(lo + 1);
                    }
                    if last.start + last.len > hi {
                        w.1 = w.1.min(hi);
                    }
                }
            }
        }
        CutRows {
            j,
            boxes,
            nj,
            rows,
            windows,
        }
    }

    /// The crop's rows `[j0, j1)`.
    pub(super) fn rows_in(&self) -> (usize, usize) {
        self.j
    }

    /// Whether the cut keeps any non-transparent voxel of slice `k`.
    pub(super) fn slice_in(&self, k: usize) -> bool {
        self.boxes[k][0] < self.boxes[k][1]
    }

    /// The box `[i0, i1, j0, j1]` of slice `k`'s non-transparent voxels the cut keeps
    /// (`i0 ≥ i1` when none).
    pub(super) fn slice_box(&self, k: usize) -> [usize; 4] {
        self.boxes[k]
    }

    fn interval(&self, j: usize, k: usize) -> (u32, u32) {
        self.rows[k * self.nj + j]
    }

    /// The kept voxels `[lo, hi)` of rows `b − 1` and `b` of slice `k` (`rows`, their
    /// spans); `None` for a row without spans.
    pub(super) fn pair_intervals(
        &self,
        rows: [&[Span]; 2],
        b: usize,
        k: usize,
    ) -> [Option<(usize, usize)>; 2] {
        std::array::from_fn(|r| {
            (!rows[r].is_empty()).then(|| {
                let (lo, hi) = self.interval(b + r - 1, k);
                (lo as usize, hi as usize)
            })
        })
    }

    /// The pixels `[l, h)` of the scanline between rows `b − 1` and `b` of slice `k` whose
    /// four taps are all voxels the cut keeps or transparent ones: there the row pair's runs
    /// composite exactly what the cut spans do. `h` is [`FAR`] when no cut voxel lies right
    /// of the window; empty (`l ≥ h`) when a row's voxels are all cut.
    #[inline]
    pub(super) fn pair_window(&self, b: usize, k: usize) -> (usize, usize) {
        let (l, h) = self.windows[k * (self.nj + 1) + b];
        (l as usize, if h == u32::MAX { FAR } else { h as usize })
    }

    /// The spans of row `j` of slice `k` that the pixels `[p0, p1)` read (voxels
    /// `p0 − 1 .. p1`), cut to the voxels the cut keeps, made in `buf`.
    pub(super) fn cut<'s>(
        &self,
        spans: &'s [Span],
        j: usize,
        k: usize,
        (p0, p1): (usize, usize),
        buf: &'s mut Vec<Span>,
    ) -> &'s [Span] {
        if spans.is_empty() {
            return spans;
        }
        let (lo, hi) = self.interval(j, k);
        let lo = lo.max(p0.saturating_sub(1).min(u32::MAX as usize) as u32);
        let hi = hi.min(p1.min(u32::MAX as usize) as u32);
        buf.clear();
        if lo >= hi {
            return buf;
        }
        let from = spans.partition_point(|s| s.start + s.len <= lo);
        for s in &spans[from..] {
            if s.start >= hi {
                break;
            }
            let (a, e) = (s.start.max(lo), (s.start + s.len).min(hi));
            buf.push(Span {
                start: a,
                len: e - a,
                offset: s.offset + (a - s.start),
            });
        }
        buf
    }
}

/// Composites pixel `a` of one plane's scanline (bilinear, one slice) beside a row pair's
/// window: its taps from the pair's runs, each kept only where `keep` says the cut keeps
/// that voxel (`keep[r] = [voxel a − 1, voxel a]` of rows b − 1 and b), summed in the order
/// of `scan_rows`, so that it gives the bits the cut spans would.
#[inline(always)]
pub(super) fn edge_pixel<const SHADED: bool, P: Px, const EARLY: bool>(
    tb: &Tables,
    p: &SliceParams,
    row: &mut [P],
    opaque: &mut [u64],
    (runs, base): (&[PairRun], [usize; 2]),
    a: usize,
    keep: [[bool; 2]; 2],
) {
    const ZERO: [f32; 4] = [0.0; 4];
    let u = p.ui0 + a;
    if u >= row.len() || (EARLY && next_open(opaque, u) != u) {
        return;
    }
    let taps = tb.rle.row_taps();
    // The right-hand taps of pixel x in both rows (voxel x), from the run holding it.
    let at = |x: usize| -> Option<[[u16; 2]; 2]> {
        let i = runs.partition_point(|r| (r.start + r.len) as usize <= x);
        let r = runs.get(i).filter(|r| r.start as usize <= x)?;
        let d = x - r.start as usize;
        Some([
            taps[base[0] + r.taps[0] as usize + d],
            taps[base[1] + r.taps[1] as usize + d],
        ])
    };
    let decode = |t: Option<[[u16; 2]; 2]>, side: usize| -> [[f32; 4]; 2] {
        std::array::from_fn(|r| match t {
            Some(t) if keep[r][side] => tb.decode::<SHADED, P>(t[r][0], t[r][1]),
            _ => ZERO,
        })
    };
    let left = decode(a.checked_sub(1).and_then(at), 0);
    let right = decode(at(a), 1);
    let smp = sample::<P, 2>(&left, &right, p);
    over_step::<P, EARLY>(&mut row[u], smp, opaque, u, tb.max_opacity);
}
