//! Compositing one plane into one intermediate scanline from the voxel rows' spans: the
//! bilinear walk over two rows (four for an interpolated plane) and the nearest-voxel walk.

use super::opaque::{next_open, over_step};
use super::pixel::Px;
use super::planes::SliceParams;
use super::tables::Tables;
use crate::rle::Span;

/// Past any voxel or pixel index.
pub(super) const FAR: usize = usize::MAX / 4;

/// The span cursor of one voxel row: the current span's first voxel, end (one past its last
/// voxel) and packed index minus its start, so that voxel i is at `off + i` in the
/// encoding's packed voxels when `start <= i < end`. Past the last span, start and end are
/// [`FAR`].
#[derive(Clone, Copy)]
pub(super) struct Cursor {
    pub(super) start: usize,
    pub(super) end: usize,
    pub(super) off: usize,
}

impl Cursor {
    /// At span `x` of `spans`, a row of the slice whose voxels start at `base` in the packed
    /// voxels ([`crate::rle::RleVolume::voxel_base`]).
    #[inline(always)]
    pub(super) fn at(spans: &[Span], x: usize, base: usize) -> Cursor {
        match spans.get(x) {
            Some(s) => Cursor {
                start: s.start as usize,
                end: (s.start + s.len) as usize,
                off: (base + s.offset as usize).wrapping_sub(s.start as usize),
            },
            None => Cursor {
                start: FAR,
                end: FAR,
                off: 0,
            },
        }
    }

    /// Whether voxel `i` lies in the current span.
    #[inline(always)]
    pub(super) fn has(&self, i: usize) -> bool {
        // One compare: below `start` the difference wraps past any span length.
        i.wrapping_sub(self.start) < self.end - self.start
    }
}

/// `[f(0), f(1), ..]`, always inlined (`std::array::from_fn` of the taps was left out of
/// line in some of the walks' instances, a call per pixel).
#[inline(always)]
pub(super) fn each<T: Copy, const R: usize>(f: impl Fn(usize) -> T) -> [T; R] {
    let mut out = [f(0); R];
    for (r, o) in out.iter_mut().enumerate().skip(1) {
        *o = f(r);
    }
    out
}

/// The last pixel the rows' spans feed (a span of voxels [s, e) feeds pixels [s, e]).
#[inline(always)]
pub(super) fn last_pixel(rows: &[&[Span]]) -> usize {
    rows.iter()
        .filter_map(|r| r.last())
        .map(|s| (s.start + s.len) as usize)
        .max()
        .unwrap_or(0)
}

/// Composites one plane into intermediate scanline `row`, bilinearly: pixel `a` (relative to
/// the plane's offset) blends voxels a − 1 and a of each of the `R` voxel rows (rows j − 1
/// and j of slice k, and of slice k2 for an interpolated plane). The spans of all rows are
/// walked together; a voxel is decoded only for a pixel that is still open, and a pixel's
/// right-hand voxels are carried over as the next pixel's left-hand ones. `WIN`: only the
/// pixels `window` (relative to the plane's offset, half-open). `bases`: where each row's
/// slice's voxels start ([`crate::rle::RleVolume::voxel_base`]).
#[inline(always)]
pub(super) fn scan_rows<
    const SHADED: bool,
    P: Px,
    const EARLY: bool,
    const R: usize,
    const WIN: bool,
>(
    tb: &Tables,
    p: &SliceParams,
    row: &mut [P],
    opaque: &mut [u64],
    rows: [&[Span]; R],
    bases: [usize; R],
    window: (usize, usize),
) {
    const ZERO: [f32; 4] = [0.0; 4];
    let mut idx = [0usize; R];
    let mut cur: [Cursor; R] = std::array::from_fn(|r| Cursor::at(rows[r], 0, bases[r]));
    let mut a = if WIN { window.0 } else { 0 };
    // The right-hand taps (voxel `last` of every row) of the last pixel composited.
    let mut last = FAR;
    let mut carry = [ZERO; R];
    let limit = last_pixel(&rows);
    let tap = |c: &Cursor, i: usize| {
        if c.has(i) {
            tb.voxel::<SHADED, P>(c.off.wrapping_add(i))
        } else {
            ZERO
        }
    };
    loop {
        // A span of voxels [s, e) feeds pixels [s, e].
        // Unrolled by hand (R is 2 or 4): a loop around the inner loops would keep the
        // cursors in memory.
        let mut advance = |r: usize| {
            while cur[r].end < a {
                idx[r] += 1;
                cur[r] = Cursor::at(rows[r], idx[r], bases[r]);
            }
            cur[r].start
        };
        let mut next = advance(0).min(advance(1));
        if R == 4 {
            next = next.min(advance(2)).min(advance(3));
        }
        if next >= FAR {
            break;
        }
        a = a.max(next);
        if WIN && a >= window.1 {
            break;
        }
        let u = p.ui0 + a;
        if EARLY {
            let o = next_open(opaque, u);
            if o != u {
                a = o - p.ui0;
                // Past the last pixel the spans feed: done, without walking the spans under
                // the opaque pixels.
                if a > limit {
                    break;
                }
                continue;
            }
        }
        let left = if last + 1 == a {
            carry
        } else {
            // a − 1 wraps for a = 0, which no span holds.
            let l = a.wrapping_sub(1);
            each(|r| tap(&cur[r], l))
        };
        let right: [[f32; 4]; R] = each(|r| tap(&cur[r], a));
        carry = right;
        last = a;
        let smp = sample::<P, R>(&left, &right, p);
        over_step::<P, EARLY>(&mut row[u], smp, opaque, u, tb.max_opacity);
        a += 1;
    }
}

/// A pixel's sample from its left and right taps in each of the `R` voxel rows (2, or 4
/// for an interpolated plane) with the plane's weights, summed in the same order for every
/// R: left then right voxel, row after row (grey pixels: channels 0 and 3 only).
#[inline(always)]
pub(super) fn sample<P: Px, const R: usize>(
    left: &[[f32; 4]; R],
    right: &[[f32; 4]; R],
    p: &SliceParams,
) -> [f32; 4] {
    let blend = |c: usize, w: &[[f32; 2]; 4]| {
        let mut acc = left[0][c] * w[0][0] + right[0][c] * w[0][1];
        acc += left[1][c] * w[1][0];
        acc += right[1][c] * w[1][1];
        if R == 4 {
            acc += left[2][c] * w[2][0];
            acc += right[2][c] * w[2][1];
            acc += left[3][c] * w[3][0];
            acc += right[3][c] * w[3][1];
        }
        acc
    };
    if P::GREY {
        [blend(0, &p.cw), 0.0, 0.0, blend(3, &p.aw)]
    } else {
        [
            blend(0, &p.cw),
            blend(1, &p.cw),
            blend(2, &p.cw),
            blend(3, &p.aw),
        ]
    }
}

/// Composites one slice into intermediate scanline `row` with the nearest voxel: pixel `a`
/// takes voxel `a + ni_off − 1` of row `r`.
#[inline(always)]
pub(super) fn scan_nearest<const SHADED: bool, P: Px, const EARLY: bool>(
    tb: &Tables,
    p: &SliceParams,
    row: &mut [P],
    opaque: &mut [u64],
    r: &[Span],
    base: usize,
) {
    // Voxel i feeds pixel i + d.
    let d = 1 - p.ni_off;
    let (mut x, mut a) = (0usize, 0usize);
    let mut c = Cursor::at(r, 0, base);
    loop {
        while c.end + d <= a {
            x += 1;
            c = Cursor::at(r, x, base);
        }
        if c.start >= FAR {
            break;
        }
        a = a.max(c.start + d);
        let u = p.ui0 + a;
        if EARLY {
            let o = next_open(opaque, u);
            if o != u {
                a = o - p.ui0;
                continue;
            }
        }
        let v = tb.voxel::<SHADED, P>(c.off.wrapping_add(a - d));
        let smp = [v[0] * p.cf, v[1] * p.cf, v[2] * p.cf, v[3]];
        over_step::<P, EARLY>(&mut row[u], smp, opaque, u, tb.max_opacity);
        a += 1;
    }
}
