//! The intensity modes (MIP, MinIP, average): no transparency to skip, so they accumulate
//! the dense, padded slices of scalar classes, one monomorphised loop per mode and
//! interpolation.

use super::IntermediateImage;
use crate::classify::{AxisVolume, ClassifiedVolume, Mode};
use crate::clip::VoxelClip;
use crate::factor::Factorization;
use crate::sample::{self, Accumulate, Max, Mean, Min};
use crate::settings::Interp;

/// The intensity modes' accumulators over the dense slices, one monomorphised loop per mode
/// and interpolation.
pub(super) fn accumulate_intensity(
    cv: &ClassifiedVolume,
    f: &Factorization,
    t: &[[f32; 4]],
    mode: Mode,
    near: bool,
    clip: Option<&VoxelClip>,
) -> IntermediateImage {
    let av = cv.axis(f.axis);
    match (mode, near) {
        (Mode::Mip, false) => run::<Max, false>(av, f, t, clip),
        (Mode::Mip, true) => run::<Max, true>(av, f, t, clip),
        (Mode::Minip, false) => run::<Min, false>(av, f, t, clip),
        (Mode::Minip, true) => run::<Min, true>(av, f, t, clip),
        (_, false) => run::<Mean, false>(av, f, t, clip),
        (_, true) => run::<Mean, true>(av, f, t, clip),
    }
}

/// The projected scalar values of an intensity-mode render (before colouring), for tests and
/// analysis: `[value, coverage, 0, 0]`, value NaN where no voxel projects.
pub fn project_values(
    cv: &ClassifiedVolume,
    f: &Factorization,
    mode: Mode,
    interp: Interp,
) -> IntermediateImage {
    let table = cv.view_table(mode, f.sample_ratio);
    let near = interp == Interp::Nearest;
    let mut img = accumulate_intensity(cv, f, &table.entries, mode, near, None);
    for px in img.rgba_mut() {
        *px = [sample::intensity_value(mode, *px), px[1], 0.0, 0.0];
    }
    img
}

#[inline(always)]
pub(super) fn blend2(a: [f32; 4], b: [f32; 4], wa: f32, wb: f32) -> [f32; 4] {
    [
        a[0] * wa + b[0] * wb,
        a[1] * wa + b[1] * wb,
        a[2] * wa + b[2] * wb,
        a[3] * wa + b[3] * wb,
    ]
}

/// Dense compositing of the intensity modes (every in-volume voxel counts; with a cut, every
/// voxel it keeps: the others are given the padding's empty class, slice by slice in a copy).
pub(super) fn run<A: Accumulate, const NEAREST: bool>(
    av: &AxisVolume,
    f: &Factorization,
    t: &[[f32; 4]],
    clip: Option<&VoxelClip>,
) -> IntermediateImage {
    let [w, h] = f.inter_size;
    let mut data = vec![A::init::<f32>(); w * h];
    let [ni, nj, _] = av.n;
    let mut cut = Vec::new();
    for k in f.slice_order() {
        let (class, base) = match clip {
            None => (&av.class[..], k * av.slice),
            Some(c) => {
                // Padded row b + 1 holds voxel row b, padded column i + 1 voxel i.
                cut.clear();
                cut.extend_from_slice(&av.class[k * av.slice..(k + 1) * av.slice]);
                for j in 0..nj {
                    let (lo, hi) = c.interval(f.axis, j, k);
                    let row = &mut cut[(j + 1) * av.row..(j + 2) * av.row];
                    for (i, x) in row.iter_mut().enumerate().skip(1).take(ni) {
                        if !(lo < i && i <= hi) {
                            *x = 0;
                        }
                    }
                }
                (&cut[..], 0)
            }
        };
        let o = f.slice_offset(k);
        let (fi0, fj0) = (o[0].floor(), o[1].floor());
        let (fi, fj) = ((o[0] - fi0) as f32, (o[1] - fj0) as f32);
        let (ui0, vj0) = (fi0 as usize, fj0 as usize);
        let wgt = [
            fj * fi,
            fj * (1.0 - fi),
            (1.0 - fj) * fi,
            (1.0 - fj) * (1.0 - fi),
        ];
        let (ni_off, nj_off) = (usize::from(fi <= 0.5), usize::from(fj <= 0.5));
        for b in 0..=nj {
            let row = &mut data[(vj0 + b) * w + ui0..(vj0 + b) * w + ui0 + ni + 1];
            if NEAREST {
                let src = base + (b + nj_off) * av.row + ni_off;
                for (a, px) in row.iter_mut().enumerate() {
                    A::add(px, t[class[src + a] as usize]);
                }
            } else {
                let r0 = base + b * av.row;
                let r1 = r0 + av.row;
                for (a, px) in row.iter_mut().enumerate() {
                    let c = &class[r0 + a..r0 + a + 2];
                    let d = &class[r1 + a..r1 + a + 2];
                    let top = blend2(t[c[0] as usize], t[c[1] as usize], wgt[0], wgt[1]);
                    let bot = blend2(t[d[0] as usize], t[d[1] as usize], wgt[2], wgt[3]);
                    A::add(
                        px,
                        [
                            top[0] + bot[0],
                            top[1] + bot[1],
                            top[2] + bot[2],
                            top[3] + bot[3],
                        ],
                    );
                }
            }
        }
    }
    IntermediateImage::rgba(w, h, data)
}
