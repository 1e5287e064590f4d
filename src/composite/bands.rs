//! Composite mode over the run-length encoding: the sample planes, then bands of
//! intermediate scanlines in parallel, each band compositing every plane front to back.

use rayon::prelude::*;

use super::fog::Fog;
use super::opaque::opaque_words;
use super::pairs::scan_pairs;
use super::pixel::Px;
use super::planes::{sample_planes, weigh_planes};
use super::rows::{scan_nearest, scan_rows};
use super::tables::Tables;
use crate::clip::VoxelClip;
use crate::factor::Factorization;
use crate::rle::Span;
use crate::shading::DepthCue;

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
    let [_, nj, _] = rle.n();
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
    data.spare_capacity_mut()[..n]
        .par_chunks_mut(band * w)
        .enumerate()
        .for_each(|(bi, chunk)| {
            for px in chunk.iter_mut() {
                px.write(P::ZERO);
            }
            // SAFETY: every element of `chunk` was written just above, and `MaybeUninit<P>`
            // has the layout of `P`.
            let chunk: &mut [P] = unsafe {
                std::slice::from_raw_parts_mut(chunk.as_mut_ptr().cast::<P>(), chunk.len())
            };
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
            for p in &params {
                // Scanlines that non-empty voxel rows j0..j1 feed: vj0 + j0 ..= vj0 + j1.
                let (j0, j1) = p.rows;
                let vlo = v0.max(p.vj0 + j0);
                let vhi = (v0 + rows).min(p.vj0 + j1 + 1);
                for v in vlo..vhi {
                    // Scanline v blends voxel rows b − 1 (weight fj) and b (weight 1 − fj).
                    let b = v - p.vj0;
                    let rows_of = |k: usize| -> [&[Span]; 2] {
                        [
                            if b > 0 { rle.row(b - 1, k) } else { &[] },
                            if b < nj { rle.row(b, k) } else { &[] },
                        ]
                    };
                    let r = v - v0;
                    let row = &mut chunk[r * w..(r + 1) * w];
                    let opaque = if EARLY {
                        &mut opaque_bits[r * stride..(r + 1) * stride]
                    } else {
                        &mut []
                    };
                    if !NEAREST && p.k2.is_none() && tb.pairs {
                        let runs = rle.pair_runs(b, p.k);
                        if !runs.0.is_empty() {
                            scan_pairs::<SHADED, P, EARLY>(tb, p, row, opaque, runs);
                        }
                        continue;
                    }
                    let k = if NEAREST && p.near_k2 {
                        p.k2.unwrap_or(p.k)
                    } else {
                        p.k
                    };
                    let [mut ra, mut rb] = rows_of(k);
                    let [c0, c1, c2, c3] = &mut cut;
                    if let (true, Some(c)) = (CUT, tb.clip) {
                        ra = cut_row(ra, c, f.axis, b.wrapping_sub(1), k, c0);
                        rb = cut_row(rb, c, f.axis, b, k, c1);
                    }
                    if NEAREST {
                        let src = if p.nj_off == 1 { rb } else { ra };
                        if !src.is_empty() {
                            scan_nearest::<SHADED, P, EARLY>(tb, p, row, opaque, src);
                        }
                    } else if let Some(k2) = p.k2 {
                        let [mut rc, mut rd] = rows_of(k2);
                        if let (true, Some(c)) = (CUT, tb.clip) {
                            rc = cut_row(rc, c, f.axis, b.wrapping_sub(1), k2, c2);
                            rd = cut_row(rd, c, f.axis, b, k2, c3);
                        }
                        if [ra, rb, rc, rd].iter().any(|r| !r.is_empty()) {
                            scan_rows::<SHADED, P, EARLY, 4>(tb, p, row, opaque, [ra, rb, rc, rd]);
                        }
                    } else if !(ra.is_empty() && rb.is_empty()) {
                        scan_rows::<SHADED, P, EARLY, 2>(tb, p, row, opaque, [ra, rb]);
                    }
                }
            }
            if let Some(fog) = &fog {
                fog.apply(chunk, w, v0);
            }
        });
    // SAFETY: the bands cover the first n elements, and each band wrote all of its own.
    unsafe { data.set_len(n) };
    data
}

/// The part of `spans`, voxel row `j` of slice `k`, that the cut keeps, made in `buf`.
fn cut_row<'s>(
    spans: &'s [Span],
    clip: &VoxelClip,
    axis: usize,
    j: usize,
    k: usize,
    buf: &'s mut Vec<Span>,
) -> &'s [Span] {
    if spans.is_empty() {
        return spans;
    }
    let (lo, hi) = clip.interval(axis, j, k);
    let (lo, hi) = (lo as u32, hi as u32);
    buf.clear();
    for s in spans {
        let (a, e) = (s.start.max(lo), (s.start + s.len).min(hi));
        if a < e {
            buf.push(Span {
                start: a,
                len: e - a,
                offset: s.offset + (a - s.start),
            });
        }
    }
    buf
}
