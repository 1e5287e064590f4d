//! The pixels of each slice at which a pre-integrated segment can have opacity: the
//! encoding pre-integrated compositing walks, as the classic compositor walks the runs of
//! non-transparent voxels.
//!
//! A segment at padded pixel (a, b) of slice k runs from the slice in front's sample at the
//! same intermediate pixel (its four voxels lie within a voxel of this pixel's, along the
//! slice, since the shear moves a slice by under a voxel) to the bilinear sample of voxels
//! (a, a + 1) × (b, b + 1) of slice k (padded indices). Its opacity is zero unless its
//! gradient-ramp factor (the back voxels' weighted mean) is positive and the transfer
//! function has opacity between its two values. So a voxel is *live* when some voxel of its
//! 3×3×3 neighbourhood has a positive ramp factor (always, without a ramp) and the transfer
//! function has opacity over the value range of those voxels. Whichever way the slice in
//! front is shifted, one of the back sample's four voxels (the one on that side, empty or
//! not) has all eight of the segment's voxels in its neighbourhood, so a segment with
//! opacity, or the planes where a ray leaves the voxels after one, has a live voxel among its
//! back sample's four. The encoding keeps, per slice and pixel row, the runs of pixels with a
//! live voxel. It depends on the transfer function, not on the
//! view; a cut is applied by the compositor, per voxel, as before.

use rayon::prelude::*;

use crate::classify::ClassifiedVolume;

/// Pixels at most this far apart are kept in one run (the pixels between composite nothing:
/// each checks its own segment), fewer runs to enter.
const GAP: u32 = 4;

/// Per slice of one principal axis, the runs of padded pixels at which a pre-integrated
/// segment can have opacity.
#[derive(Debug)]
pub struct SegmentRuns {
    /// Pixel rows per slice, n_j + 1.
    rows: usize,
    /// `start[k·rows + b] .. start[k·rows + b + 1]` are the runs of pixel row b of slice k.
    start: Vec<u32>,
    /// Half-open runs `[a0, a1)` of padded pixel columns.
    runs: Vec<[u32; 2]>,
}

impl SegmentRuns {
    /// The runs of `cv`'s pre-integrated classification for principal axis `axis`.
    pub fn build(cv: &ClassifiedVolume, axis: usize) -> SegmentRuns {
        let av = cv.axis(axis);
        let pv = cv.pre_voxels();
        let ramp = &cv.pre_axis(axis).ramp;
        let [ni, nj, nk] = av.n;
        let dims = [ni + 2, nj + 2, nk];
        // Per padded voxel: the lowest and highest class (class 0 is empty and sorts nowhere)
        // and whether it has voxels with a positive ramp factor, each over the neighbourhood.
        let mut lo: Vec<u16> = av
            .class
            .par_iter()
            .map(|&c| if c == 0 { u16::MAX } else { c })
            .collect();
        let mut hi = av.class.clone();
        let mut lit: Vec<u8> = av
            .class
            .par_iter()
            .enumerate()
            .map(|(i, &c)| u8::from(c != 0 && (ramp.is_empty() || ramp[i] > 0.0)))
            .collect();
        spread(&mut lo, dims, u16::min);
        spread(&mut hi, dims, u16::max);
        spread(&mut lit, dims, u8::max);
        let seen = |lo: u16, hi: u16| {
            lo <= hi
                && !pv
                    .pre
                    .transparent(cv.class_value(lo) as f32, cv.class_value(hi) as f32)
        };
        let live: Vec<bool> = (0..lo.len())
            .into_par_iter()
            .map(|i| lit[i] != 0 && seen(lo[i], hi[i]))
            .collect();
        drop((lo, hi, lit));

        let (row, slice) = (dims[0], dims[0] * dims[1]);
        let rows = nj + 1;
        let per_slice: Vec<(Vec<u32>, Vec<[u32; 2]>)> = (0..nk)
            .into_par_iter()
            .map(|k| {
                let (mut counts, mut runs) = (Vec::with_capacity(rows), Vec::new());
                for b in 0..rows {
                    let first = runs.len();
                    let (r0, r1) = (k * slice + b * row, k * slice + (b + 1) * row);
                    let mut open: Option<[u32; 2]> = None;
                    for a in 0..=ni {
                        if !(live[r0 + a] || live[r0 + a + 1] || live[r1 + a] || live[r1 + a + 1]) {
                            continue;
                        }
                        let a = a as u32;
                        open = match open {
                            Some([s, e]) if a <= e + GAP => Some([s, a + 1]),
                            Some(run) => {
                                runs.push(run);
                                Some([a, a + 1])
                            }
                            None => Some([a, a + 1]),
                        };
                    }
                    runs.extend(open);
                    counts.push((runs.len() - first) as u32);
                }
                (counts, runs)
            })
            .collect();
        let mut start = Vec::with_capacity(nk * rows + 1);
        let mut all = Vec::new();
        start.push(0u32);
        for (counts, runs) in per_slice {
            for c in counts {
                start.push(start.last().copied().unwrap_or(0) + c);
            }
            all.extend(runs);
        }
        SegmentRuns {
            rows,
            start,
            runs: all,
        }
    }

    /// The runs `[a0, a1)` of padded pixel row `b` of slice `k`.
    #[inline(always)]
    pub fn row(&self, k: usize, b: usize) -> &[[u32; 2]] {
        let i = k * self.rows + b;
        &self.runs[self.start[i] as usize..self.start[i + 1] as usize]
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.start.len() * 4 + self.runs.len() * 8
    }
}

/// `data` (x fastest, `dims`) replaced by `op` over each element's 3×3×3 neighbourhood
/// (clipped to the array), one axis at a time.
fn spread<T: Copy + Send + Sync>(data: &mut [T], dims: [usize; 3], op: fn(T, T) -> T) {
    let [nx, ny, _] = dims;
    let slice = nx * ny;
    let window = |n: usize, i: usize, r: usize| i.saturating_sub(r)..(i + r + 1).min(n);
    data.par_chunks_mut(slice).for_each(|s| {
        let mut line = Vec::with_capacity(nx.max(ny));
        for y in 0..ny {
            line.clear();
            line.extend_from_slice(&s[y * nx..(y + 1) * nx]);
            for x in 0..nx {
                s[y * nx + x] = window(nx, x, 1)
                    .map(|i| line[i])
                    .reduce(op)
                    .expect("non-empty");
            }
        }
        for x in 0..nx {
            line.clear();
            line.extend((0..ny).map(|y| s[y * nx + x]));
            for y in 0..ny {
                s[y * nx + x] = window(ny, y, 1)
                    .map(|i| line[i])
                    .reduce(op)
                    .expect("non-empty");
            }
        }
    });
    let copy = data.to_vec();
    let nz = data.len() / slice.max(1);
    data.par_chunks_mut(slice).enumerate().for_each(|(z, s)| {
        for (i, d) in s.iter_mut().enumerate() {
            *d = window(nz, z, 1)
                .map(|zz| copy[zz * slice + i])
                .reduce(op)
                .expect("non-empty");
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::classify::{ClassifyOptions, NanPolicy};
    use crate::transfer::TransferFunction;
    use crate::volume::{Samples, Volume};

    /// Whether padded pixel (a, b) of slice k lies in a run.
    fn visited(r: &SegmentRuns, k: usize, a: usize, b: usize) -> bool {
        r.row(k, b)
            .iter()
            .any(|&[s, e]| (s as usize..e as usize).contains(&a))
    }

    #[test]
    fn every_segment_that_can_have_opacity_is_in_a_run() {
        // Sparse noise on an empty background (value ranges change from voxel to voxel), a
        // transfer function with opacity only in a band (segments between transparent
        // values can cross it) and a gradient ramp (voxels in flat places are transparent
        // whatever their value).
        let dims = [24, 20, 16];
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let v: Vec<u8> = (0..dims[0] * dims[1] * dims[2])
            .map(|_| {
                seed ^= seed << 13;
                seed ^= seed >> 7;
                seed ^= seed << 17;
                if seed % 1000 < 980 {
                    0
                } else {
                    (seed >> 24) as u8
                }
            })
            .collect();
        let vol = Volume::new(dims, [1.0; 3], Samples::U8(v.into())).unwrap();
        let tf = TransferFunction::new(
            vec![
                (0.0, 0.0),
                (100.0, 0.0),
                (104.0, 0.5),
                (108.0, 0.0),
                (255.0, 0.0),
            ],
            vec![(0.0, [1.0; 3])],
        )
        .unwrap()
        .with_gradient_opacity(vec![(0.0, 0.0), (40.0, 0.0), (41.0, 1.0)])
        .unwrap();
        let opts = ClassifyOptions {
            nan: NanPolicy::Error,
            shading: false,
            max_memory: None,
        };
        let cv = ClassifiedVolume::new(&vol, &tf, opts).unwrap();
        let pv = cv.pre_voxels();
        let (mut kept, mut all) = (0, 0);
        for axis in 0..3 {
            let runs = SegmentRuns::build(&cv, axis);
            let av = cv.axis(axis);
            let ramp = &cv.pre_axis(axis).ramp;
            let [ni, nj, nk] = av.n;
            let value = |k: usize, pa: usize, pb: usize| {
                let i = k * av.slice + pb * av.row + pa;
                let v = pv.class_values[av.class[i] as usize];
                (!v.is_nan()).then(|| (v, ramp[i]))
            };
            // The 2x2 voxels of padded pixel (a, b) (empty ones left out).
            let taps = |k: usize, a: usize, b: usize| -> Vec<(f32, f32)> {
                [(a, b), (a + 1, b), (a, b + 1), (a + 1, b + 1)]
                    .into_iter()
                    .filter_map(|(pa, pb)| value(k, pa, pb))
                    .collect()
            };
            let range = |t: &[(f32, f32)]| {
                let lo = t.iter().map(|x| x.0).fold(f32::INFINITY, f32::min);
                let hi = t.iter().map(|x| x.0).fold(f32::NEG_INFINITY, f32::max);
                (lo, hi)
            };
            for k in 0..nk {
                for b in 0..=nj {
                    for a in 0..=ni {
                        all += 1;
                        if visited(&runs, k, a, b) {
                            kept += 1;
                            continue;
                        }
                        let back = taps(k, a, b);
                        // Every slice in front, at every shift of under a voxel.
                        for kf in [k.wrapping_sub(1), k + 1].into_iter().filter(|&f| f < nk) {
                            for (fa, fb) in (0..9).map(|s| (a + s % 3, b + s / 3)) {
                                if fa < 1 || fb < 1 || fa > ni + 1 || fb > nj + 1 {
                                    continue;
                                }
                                let front = taps(kf, fa - 1, fb - 1);
                                let (lit, seen) = if back.is_empty() {
                                    // Where the ray leaves the voxels: the front sample's own.
                                    let (lo, hi) = range(&front);
                                    (
                                        front.iter().any(|x| x.1 > 0.0),
                                        !front.is_empty() && !pv.pre.transparent(lo, hi),
                                    )
                                } else {
                                    let both: Vec<_> = back.iter().chain(&front).copied().collect();
                                    let (lo, hi) = range(&both);
                                    (back.iter().any(|x| x.1 > 0.0), !pv.pre.transparent(lo, hi))
                                };
                                assert!(
                                    !(lit && seen),
                                    "axis {axis} slice {k} pixel ({a}, {b}) from slice {kf} ({fa}, {fb}) left out"
                                );
                            }
                        }
                    }
                }
            }
        }
        assert!(
            kept * 2 < all,
            "the runs leave out most pixels: {kept} of {all} kept"
        );
        assert!(kept > 0, "the blobs' shells are kept");
    }

    #[test]
    fn spread_takes_the_three_by_three_by_three_neighbourhood() {
        let dims = [7, 6, 4];
        let mut v = vec![0u8; 7 * 6 * 4];
        v[3 + 7 * 2 + 42 * 2] = 1;
        spread(&mut v, dims, u8::max);
        for z in 0..4usize {
            for y in 0..6usize {
                for x in 0..7usize {
                    let near = x.abs_diff(3) <= 1 && y.abs_diff(2) <= 1 && z.abs_diff(2) <= 1;
                    assert_eq!(v[x + 7 * y + 42 * z] == 1, near, "({x}, {y}, {z})");
                }
            }
        }
    }
}
