//! Sample planes and their weights: the slices front to back (and, with slice
//! interpolation, the planes between and beyond them), each with its offset in the
//! intermediate image and **one set of bilinear weights** for all its pixels.

use crate::factor::Factorization;
use crate::rle::RleVolume;
use crate::shading::DepthCue;

/// A sample plane: slice `k`, or a plane between slice `k` and the next one along the ray
/// `k2` (or beyond an outer slice, `k2` none), at fraction `t` of the way, at position `pos`
/// along the slice axis.
#[derive(Clone, Copy, Debug)]
pub(super) struct Plane {
    pub(super) k: usize,
    pub(super) k2: Option<usize>,
    pub(super) t: f64,
    pub(super) pos: f64,
}

/// The sample planes front to back: every slice; with `zs` samples per slice spacing,
/// `zs − 1` planes between each slice and the next one along the ray, and as many beyond the
/// outer slices, blended with the empty space outside (as a trilinear sample there is), so
/// that the outer slices weigh as much as the others. Planes outside the slices need the
/// margin `composite_supersampled` leaves; without it (a plain intermediate image) they are
/// left out. `n` is the encoding's (n_i, n_j, n_k).
pub(super) fn sample_planes(f: &Factorization, zs: usize, n: [usize; 3]) -> Vec<Plane> {
    let [w, h] = f.inter_size;
    let plane = |k, k2, t, pos| Plane { k, k2, t, pos };
    let order: Vec<usize> = f.slice_order().collect();
    let dir = if f.k_increases { 1.0 } else { -1.0 };
    let mut planes: Vec<Plane> = Vec::new();
    if let (Some(&first), true) = (order.first(), zs > 1) {
        for m in (1..zs).rev() {
            let t = m as f64 / zs as f64;
            planes.push(plane(first, None, t, first as f64 - dir * t));
        }
    }
    for (q, &k) in order.iter().enumerate() {
        planes.push(plane(k, None, 0.0, k as f64));
        if let Some(&k2) = order.get(q + 1) {
            for m in 1..zs {
                let t = m as f64 / zs as f64;
                planes.push(plane(k, Some(k2), t, k as f64 + (k2 as f64 - k as f64) * t));
            }
        }
    }
    if let (Some(&last), true) = (order.last(), zs > 1) {
        for m in 1..zs {
            let t = m as f64 / zs as f64;
            planes.push(plane(last, None, t, last as f64 + dir * t));
        }
    }
    let fits = |pos: f64| {
        let o = f.shear_point(0.0, 0.0, pos);
        o[0] >= 0.0
            && o[1] >= 0.0
            && o[0] + (n[0] + 1) as f64 <= w as f64
            && o[1] + (n[1] + 1) as f64 <= h as f64
    };
    planes.retain(|p| fits(p.pos));
    planes
}

/// Each plane's offset in the intermediate image, its one set of bilinear weights (times
/// the slice blend and the plane's fog factor), and the voxel rows that hold anything.
/// `nearest`: nearest-voxel sampling.
pub(super) fn weigh_planes(
    planes: &[Plane],
    f: &Factorization,
    rle: &RleVolume,
    depth_cue: Option<DepthCue>,
    nearest: bool,
) -> Vec<SliceParams> {
    let dcoef = f.depth_coefficients();
    let k0 = f.slice_order().next().unwrap_or(0) as f64;
    planes
        .iter()
        .map(|&Plane { k, k2, t, pos }| {
            // The plane's offset in the intermediate image.
            let o = f.shear_point(0.0, 0.0, pos);
            let (fi0, fj0) = (o[0].floor(), o[1].floor());
            let (fi, fj) = ((o[0] - fi0) as f32, (o[1] - fj0) as f32);
            let cf = depth_cue.map_or(1.0, |d| (-d.density * dcoef[2] * (pos - k0)).exp() as f32);
            let tf = t as f32;
            let (w1, w2) = (1.0 - tf, tf);
            let aw = [
                [fj * fi * w1, fj * (1.0 - fi) * w1],
                [(1.0 - fj) * fi * w1, (1.0 - fj) * (1.0 - fi) * w1],
                [fj * fi * w2, fj * (1.0 - fi) * w2],
                [(1.0 - fj) * fi * w2, (1.0 - fj) * (1.0 - fi) * w2],
            ];
            // The voxel rows holding anything, in this slice and the second one.
            let jb = |k: usize| {
                let b = rle.slice_box(k);
                (b[0] < b[1]).then_some((b[2] as usize, b[3] as usize))
            };
            // Nearest: a plane beyond the outer slice nearer the empty side than the slice is
            // empty.
            let outside = nearest && k2.is_none() && t > 0.5;
            let rows = match (jb(k).filter(|_| !outside), k2.and_then(jb)) {
                (Some(a), Some(b)) => (a.0.min(b.0), a.1.max(b.1)),
                (Some(a), None) | (None, Some(a)) => a,
                // vlo > vhi below: no scanline.
                (None, None) => (usize::MAX / 4, 0),
            };
            SliceParams {
                k,
                k2,
                ui0: fi0 as usize,
                vj0: fj0 as usize,
                rows,
                aw,
                cw: aw.map(|r| r.map(|x| x * cf)),
                cf,
                ni_off: usize::from(fi <= 0.5),
                nj_off: usize::from(fj <= 0.5),
                near_k2: t > 0.5,
            }
        })
        .collect()
}

/// Per-plane compositing parameters. A plane is a slice, or (with slice interpolation) a
/// plane between slice `k` and the next one `k2`, blended from both with fraction `t`.
pub(super) struct SliceParams {
    pub(super) k: usize,
    /// The second slice of an interpolated plane.
    pub(super) k2: Option<usize>,
    pub(super) ui0: usize,
    pub(super) vj0: usize,
    /// The voxel rows `[j0, j1)` that hold non-transparent voxels (empty when none do).
    pub(super) rows: (usize, usize),
    /// Opacity weights of the left and right voxel of rows (j − 1, j) of slice k, then of
    /// slice k2: the bilinear weights times (1 − t) and t.
    pub(super) aw: [[f32; 2]; 4],
    /// The same times the plane's fog factor (colour channels).
    pub(super) cw: [[f32; 2]; 4],
    /// The plane's fog factor.
    pub(super) cf: f32,
    /// Nearest: 1 when pixel (i, j) takes voxel column i (else i − 1) and row j (else j − 1);
    /// an interpolated plane takes the nearer slice (`k2` when t > 1/2).
    pub(super) ni_off: usize,
    pub(super) nj_off: usize,
    pub(super) near_k2: bool,
}
