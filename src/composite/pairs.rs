//! Compositing one slice into one intermediate scanline from the row pair's pixel runs, RGBA
//! pixels.

use super::opaque::stretch_end;
use super::pairs_grey::scan_pairs_grey;
use super::pixel::Px;
use super::planes::SliceParams;
use super::tables::Tables;
use crate::rle::PairRun;

/// [`scan_rows`] for the two voxel rows of one slice, from the encoding's pixel runs of the
/// row pair ([`RleVolume::pair_runs`]): each pixel of a run reads its two right-hand taps from
/// the rows' tap arrays ([`RleVolume::row_taps`]) and takes the previous pixel's as its
/// left-hand ones, with no span bookkeeping.
/// The same samples, summed in the same order, as [`scan_rows`]. `CUT`: only the pixels
/// `window` (relative to the plane's offset, half-open).
#[inline(always)]
pub(super) fn scan_pairs<const SHADED: bool, P: Px, const EARLY: bool, const CUT: bool>(
    tb: &Tables,
    p: &SliceParams,
    row: &mut [P],
    opaque: &mut [u64],
    (runs, base): (&[PairRun], [usize; 2]),
    window: (usize, usize),
) {
    if let Some(row) = P::as_grey(row) {
        return scan_pairs_grey::<SHADED, EARLY, CUT>(tb, p, row, opaque, (runs, base), window);
    }
    const ZERO: [f32; 4] = [0.0; 4];
    let taps = tb.rle.row_taps();
    // A pixel's taps in rows b − 1 and b, each (class, normal).
    let dec = |(a, b): ([u16; 2], [u16; 2])| {
        [
            tb.decode::<SHADED, P>(a[0], a[1]),
            tb.decode::<SHADED, P>(b[0], b[1]),
        ]
    };
    let w = &p.aw;
    let cw = &p.cw;
    // The first pixel not yet composited or skipped.
    let mut a = 0usize;
    let runs = if CUT { runs_from(runs, window.0) } else { runs };
    for run in runs {
        if CUT && run.start as usize >= window.1 {
            break;
        }
        let (s, e, [t0, t1]) = (
            run.start as usize,
            (run.start + run.len) as usize,
            [
                base[0] + run.taps[0] as usize,
                base[1] + run.taps[1] as usize,
            ],
        );
        if e <= a {
            continue;
        }
        // As in `scan_pairs_grey`.
        let n = e - s;
        let (ru, rd) = (&taps[t0..t0 + n], &taps[t1..t1 + n]);
        let rpx = &mut row[p.ui0 + s..p.ui0 + e];
        // Pixel x's right-hand taps, both rows.
        let tap = |x: usize| (ru[x - s], rd[x - s]);
        let mut x = a.max(s);
        // With a cut, only the pixels of `window`.
        let e = if CUT {
            x = x.max(window.0);
            e.min(window.1)
        } else {
            e
        };
        if CUT && x >= e {
            continue;
        }
        // Zero at the run's start; else the right-hand taps of the pixel before.
        let mut left = if x > s { dec(tap(x - 1)) } else { [ZERO; 2] };
        while x < e {
            // As in `scan_pairs_grey`: a stretch of open pixels at a time.
            let u = p.ui0 + x;
            let end = match stretch_end::<EARLY>(opaque, u, x, e) {
                Ok(end) => end,
                Err(o) => {
                    x = o - p.ui0;
                    if x < e {
                        left = dec(tap(x - 1));
                    }
                    continue;
                }
            };
            let (wi, mut bit, mut newly) = (u / 64, 1u64 << (u % 64), 0u64);
            let (q0, q1) = (x - s, end - s);
            let (up, down, px) = (&ru[q0..q1], &rd[q0..q1], &mut rpx[q0..q1]);
            for ((a, b), px) in up.iter().zip(down).zip(px.iter_mut()) {
                let right = dec((*a, *b));
                // The order of `scan_rows`' sums.
                let blend = |c: usize, w: &[[f32; 2]; 4]| {
                    let mut acc = left[0][c] * w[0][0] + right[0][c] * w[0][1];
                    acc += left[1][c] * w[1][0];
                    acc += right[1][c] * w[1][1];
                    acc
                };
                let smp = [blend(0, cw), blend(1, cw), blend(2, cw), blend(3, w)];
                let alpha = px.over(smp);
                if EARLY {
                    // The pixel's bit when it became opaque: a select and a doubling, not a
                    // shift by a variable count.
                    let with = newly | bit;
                    newly = if alpha >= tb.max_opacity { with } else { newly };
                    bit <<= 1;
                }
                left = right;
            }
            if EARLY {
                opaque[wi] |= newly;
            }
            x = end;
        }
        a = x;
    }
}

/// The runs from the first that reaches pixel `x` (a cut's window starting there).
#[inline(always)]
pub(super) fn runs_from(runs: &[PairRun], x: usize) -> &[PairRun] {
    let x = x.min(u16::MAX as usize) as u16;
    &runs[runs.partition_point(|r| r.start + r.len <= x)..]
}
