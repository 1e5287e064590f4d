//! Composite mode over the run-length encoding: the sample planes, then bands of
//! intermediate scanlines in parallel, each band compositing every plane front to back.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use super::cut::{edge_pixel, CutRows};
use super::fog::Fog;
use super::opaque::opaque_words;
use super::pairs::scan_pairs;
use super::pixel::Px;
use super::planes::{sample_planes, weigh_planes, SliceParams};
use super::rows::{scan_nearest, scan_rows, FAR};
use super::tables::Tables;
use crate::factor::Factorization;
use crate::rle::{PairRun, RleVolume, Span};
use crate::shading::DepthCue;

/// Every pixel: the window of a scanline without a cut.
pub(super) const ALL: (usize, usize) = (0, FAR);

/// Composite mode over the run-length encoding: lists the sample planes, weighs them, then
/// composites bands of intermediate scanlines in parallel, each band every plane front to
/// back. Every pixel's value depends only on its own
/// samples, so the result is the same for any thread count. `bounds` is the
/// `content_bounds` box, outside which every pixel stays zero. `CUT`: the tables carry a cut
/// (a loop of its own, so that frames without one have no trace of it).
pub(super) fn run_rle<
    const SHADED: bool,
    const NEAREST: bool,
    P: Px,
    const EARLY: bool,
    const CUT: bool,
>(
    tb: &Tables,
    f: &Factorization,
    depth_cue: Option<DepthCue>,
    bounds: [usize; 4],
) -> Vec<P> {
    let zs = tb.slice_samples.max(1);
    let rle = tb.rle;
    let [w, h] = f.inter_size;
    let dcoef = f.depth_coefficients();
    let k0 = f.slice_order().next().unwrap_or(0) as f64;
    let planes = sample_planes(f, zs, rle.n());
    let params = weigh_planes(&planes, f, rle, depth_cue, NEAREST);
    // Depth cueing's per-pixel fog factor is separable, `row(v)·column(u)`: the columns' factors
    // once per frame, over the content box only.
    let fog = depth_cue.map(|d| Fog::new(d, dcoef, k0, bounds));
    // Each band zeroes its own rows just before compositing them (in parallel, and into the
    // cache the band then works in) rather than the whole image being zeroed up front.
    let n = w * h;
    let mut data: Vec<P> = Vec::with_capacity(n);
    // Bands: enough for load balancing across threads.
    let band = (h / (rayon::current_num_threads() * 8)).clamp(4, 64);
    let frame = Frame {
        tb,
        params: &params,
        fog: fog.as_ref(),
        w,
        band,
    };
    data.spare_capacity_mut()[..n]
        .par_chunks_mut(band * w)
        .enumerate()
        .for_each(|(bi, chunk)| {
            #[cfg(target_arch = "x86_64")]
            if tb.avx2 {
                // SAFETY: `Tables::avx2` is set only where the CPU has AVX2, BMI1 and BMI2.
                return unsafe { band_avx2::<SHADED, NEAREST, P, EARLY, CUT>(&frame, bi, chunk) };
            }
            composite_band::<SHADED, NEAREST, P, EARLY, CUT>(&frame, bi, chunk)
        });
    // SAFETY: the bands cover the first n elements, and each band wrote all of its own.
    unsafe { data.set_len(n) };
    data
}

/// What every band of a frame reads.
struct Frame<'a, 'b> {
    tb: &'a Tables<'b>,
    params: &'a [SliceParams],
    fog: Option<&'a Fog>,
    /// Intermediate image width.
    w: usize,
    /// Scanlines per band.
    band: usize,
}

/// [`composite_band`] compiled for AVX2 (with BMI1 and BMI2): the same operations, in the same
/// order, as the baseline's, in fewer instructions ([`crate::cpu`]).
///
/// # Safety
/// The CPU has AVX2, BMI1 and BMI2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi1,bmi2")]
unsafe fn band_avx2<
    const SHADED: bool,
    const NEAREST: bool,
    P: Px,
    const EARLY: bool,
    const CUT: bool,
>(
    frame: &Frame,
    bi: usize,
    chunk: &mut [MaybeUninit<P>],
) {
    composite_band::<SHADED, NEAREST, P, EARLY, CUT>(frame, bi, chunk)
}

/// Band `bi` of [`run_rle`]'s image, `chunk` (its rows, uninitialised): zeroed, then every
/// plane composited into it front to back.
#[inline(always)]
fn composite_band<
    const SHADED: bool,
    const NEAREST: bool,
    P: Px,
    const EARLY: bool,
    const CUT: bool,
>(
    &Frame {
        tb,
        params,
        fog,
        w,
        band,
    }: &Frame,
    bi: usize,
    chunk: &mut [MaybeUninit<P>],
) {
    let rle = tb.rle;
    for px in chunk.iter_mut() {
        px.write(P::ZERO);
    }
    // SAFETY: every element of `chunk` was written just above, and `MaybeUninit<P>`
    // has the layout of `P`.
    let chunk: &mut [P] =
        unsafe { std::slice::from_raw_parts_mut(chunk.as_mut_ptr().cast::<P>(), chunk.len()) };
    if tb.cancelled() {
        return;
    }
    let v0 = bi * band;
    let rows = chunk.len() / w;
    let stride = opaque_words(w);
    // With a cut, each scanline's spans clipped to the voxels it keeps.
    let mut cut: [Vec<Span>; 4] = Default::default();
    debug_assert_eq!(CUT, tb.clip.is_some());
    let mut opaque_bits: Vec<u64> = if EARLY {
        vec![0; rows * stride]
    } else {
        Vec::new()
    };
    for p in params {
        // Scanlines that non-empty voxel rows j0..j1 feed: vj0 + j0 ..= vj0 + j1.
        let (mut j0, mut j1) = p.rows;
        if let (true, Some(c)) = (CUT, tb.clip) {
            // Planes of slices outside the crop, and rows outside it, hold nothing.
            if !(c.slice_in(p.k) || p.k2.is_some_and(|k| c.slice_in(k))) {
                continue;
            }
            let (ja, jb) = c.rows_in();
            (j0, j1) = (j0.max(ja), j1.min(jb));
            if j0 >= j1 {
                continue;
            }
        }
        let vlo = v0.max(p.vj0 + j0);
        let vhi = (v0 + rows).min(p.vj0 + j1 + 1);
        // The slice's row pairs, when its bilinear plane is composited from them.
        let pairs = (!NEAREST && p.k2.is_none() && tb.pairs)
            .then(|| rle.slice_pairs(p.k))
            .flatten();
        for v in vlo..vhi {
            // Scanline v blends voxel rows b − 1 (weight fj) and b (weight 1 − fj).
            let b = v - p.vj0;
            let r = v - v0;
            let row = &mut chunk[r * w..(r + 1) * w];
            let opaque = if EARLY {
                &mut opaque_bits[r * stride..(r + 1) * stride]
            } else {
                &mut []
            };
            if let Some(pairs) = &pairs {
                let runs = pairs.at(b);
                if runs.0.is_empty() {
                    continue;
                }
                match tb.clip.filter(|_| CUT) {
                    None => scan_pairs::<SHADED, P, EARLY, false>(tb, p, row, opaque, runs, ALL),
                    Some(c) => {
                        let rows = (b, pair_rows(rle, b, p.k));
                        cut_pair::<SHADED, P, EARLY>(tb, c, p, (row, opaque), runs, rows, &mut cut)
                    }
                }
                continue;
            }
            let [c0, c1, c2, c3] = &mut cut;
            if NEAREST {
                // The one voxel row the scanline takes: b, or b − 1.
                let k = if p.near_k2 { p.k2.unwrap_or(p.k) } else { p.k };
                let j = if p.nj_off == 1 { b } else { b.wrapping_sub(1) };
                let mut src = if j < rle.n()[1] { rle.row(j, k) } else { &[] };
                if let (true, Some(c)) = (CUT, tb.clip) {
                    src = c.cut(src, j, k, ALL, c0);
                }
                if !src.is_empty() {
                    scan_nearest::<SHADED, P, EARLY>(tb, p, row, opaque, src, rle.voxel_base(k));
                }
                continue;
            }
            let k = p.k;
            let [mut ra, mut rb] = pair_rows(rle, b, k);
            if let (true, Some(c)) = (CUT, tb.clip) {
                ra = c.cut(ra, b.wrapping_sub(1), k, ALL, c0);
                rb = c.cut(rb, b, k, ALL, c1);
            }
            if let Some(k2) = p.k2 {
                let [mut rc, mut rd] = pair_rows(rle, b, k2);
                if let (true, Some(c)) = (CUT, tb.clip) {
                    rc = c.cut(rc, b.wrapping_sub(1), k2, ALL, c2);
                    rd = c.cut(rd, b, k2, ALL, c3);
                }
                if [ra, rb, rc, rd].iter().any(|r| !r.is_empty()) {
                    let (b0, b1) = (rle.voxel_base(k), rle.voxel_base(k2));
                    scan_rows::<SHADED, P, EARLY, 4, false>(
                        tb,
                        p,
                        row,
                        opaque,
                        [ra, rb, rc, rd],
                        [b0, b0, b1, b1],
                        ALL,
                    );
                }
            } else if !(ra.is_empty() && rb.is_empty()) {
                let b0 = rle.voxel_base(k);
                scan_rows::<SHADED, P, EARLY, 2, false>(tb, p, row, opaque, [ra, rb], [b0; 2], ALL);
            }
        }
    }
    if let Some(fog) = fog {
        fog.apply(chunk, w, v0);
    }
}

/// The spans of voxel rows b − 1 and b of slice k (empty for a missing row); a function
/// rather than a closure so that it is always inlined.
#[inline(always)]
fn pair_rows(rle: &RleVolume, b: usize, k: usize) -> [&[Span]; 2] {
    [
        if b > 0 { rle.row(b - 1, k) } else { &[] },
        if b < rle.n()[1] { rle.row(b, k) } else { &[] },
    ]
}

/// [`run_rle`]'s pair path for one scanline under a cut: the pair's runs where the cut
/// keeps every voxel the pixels read, the few pixels either side one by one, or, when the
/// cut takes a whole row, the other row's cut spans.
#[allow(clippy::too_many_arguments)]
#[inline(never)]
fn cut_pair<const SHADED: bool, P: Px, const EARLY: bool>(
    tb: &Tables,
    c: &CutRows,
    p: &SliceParams,
    (row, opaque): (&mut [P], &mut [u64]),
    runs: (&[PairRun], [usize; 2]),
    (b, [ra, rb]): (usize, [&[Span]; 2]),
    cut: &mut [Vec<Span>; 4],
) {
    let (l, h) = c.pair_window(b, p.k);
    if (l, h) == ALL {
        return scan_pairs::<SHADED, P, EARLY, false>(tb, p, row, opaque, runs, ALL);
    }
    if l < h {
        scan_pairs::<SHADED, P, EARLY, true>(tb, p, row, opaque, runs, (l, h));
        // The few pixels either side that read a voxel the cut keeps and one it does not.
        let iv = c.pair_intervals([ra, rb], b, p.k);
        let lo = iv.iter().flatten().map(|i| i.0).min().unwrap_or(0);
        let hi = iv.iter().flatten().map(|i| i.1 + 1).max().unwrap_or(0);
        let kept = |r: usize, x: usize| iv[r].is_some_and(|(a, e)| a <= x && x < e);
        for a in (lo..l).chain(h.max(lo)..hi) {
            let keep = std::array::from_fn(|r| [a > 0 && kept(r, a - 1), kept(r, a)]);
            edge_pixel::<SHADED, P, EARLY>(tb, p, row, opaque, runs, a, keep);
        }
        return;
    }
    // A row all cut: the other's cut spans, every pixel.
    let [c0, c1, ..] = cut;
    let ra = c.cut(ra, b.wrapping_sub(1), p.k, ALL, c0);
    let rb = c.cut(rb, b, p.k, ALL, c1);
    if !(ra.is_empty() && rb.is_empty()) {
        let b0 = tb.rle.voxel_base(p.k);
        scan_rows::<SHADED, P, EARLY, 2, false>(tb, p, row, opaque, [ra, rb], [b0; 2], ALL);
    }
}
