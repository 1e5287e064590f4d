//! The shear-warp factorisation of a perspective view (Lacroute's thesis, §2.3): each slice is
//! sheared *and scaled* about the eye onto one reference plane, composited there, and a 2D
//! projective warp maps that intermediate image into the final one.
//!
//! In the permuted voxel coordinates (i, j, k) with the eye at `e = (e_i, e_j, e_k)`, the ray
//! from the eye through voxel point `(i, j, k)` crosses the reference slice `k_r` at
//! `e + s_k · ((i, j) − (e_i, e_j))`, with `s_k = (k_r − e_k) / (k − e_k)`: slice k is scaled by
//! `s_k` about the eye's foot and shifted by `e·(1 − s_k)`. The reference slice is the one
//! farthest from the eye, so that `s_k ≥ 1` for every slice: no slice is ever shrunk below one
//! intermediate pixel per voxel, and so none needs filtering over a footprint wider than
//! bilinear interpolation's (the price: slices near the eye cover up to
//! `(k_r − e_k) / (k_front − e_k)` times as many pixels per side). The warp takes an
//! intermediate pixel, a point on the reference slice, to where the view projects it.
//!
//! The eye must lie outside the volume, a voxel clear of its outer slices along the principal
//! axis, and in front of all of it; nearer, the view is refused (Lacroute splits a wide view
//! into parts with different principal axes; this factoriser does not).
//!
//! Everything here is computed in f64.

use glam::{DMat3, DMat4, DVec3, DVec4};

use super::{view_matrix, View};
use crate::error::{Error, Result};

/// The factorised perspective view: principal axis, the eye, each slice's scale and offset,
/// and the projective warp.
#[derive(Clone, Debug, PartialEq)]
pub struct PerspectiveFactorization {
    /// The principal axis (0 = x, 1 = y, 2 = z): the slice axis k.
    pub axis: usize,
    /// The volume axes that play i, j, k: `[(c+1)%3, (c+2)%3, c]`.
    pub perm: [usize; 3],
    /// Volume size in (i, j, k).
    pub n: [usize; 3],
    /// The eye in voxel coordinates (i, j, k).
    pub eye: [f64; 3],
    /// True when slice k = 0 is nearest the eye (rays travel toward +k).
    pub k_increases: bool,
    /// The slice drawn at one intermediate pixel per voxel (scale 1): the farthest from the eye.
    pub reference: usize,
    /// Translation `(t_i, t_j)` keeping intermediate positions non-negative.
    pub translation: [f64; 2],
    /// Intermediate image size (width along i, height along j).
    pub inter_size: [usize; 2],
    /// 2D projective map from intermediate (u, v, 1) to homogeneous final (x·w, y·w, w).
    pub warp: DMat3,
    /// Voxel space (x, y, z, 1) to homogeneous image space (x·w, y·w, view z, w): the
    /// orthographic view matrix followed by the perspective division's numerators.
    pub projection: DMat4,
    /// The orthographic view matrix of the same view (view z gives the depth).
    pub view_matrix: DMat4,
    /// The view's object rotation (object space to eye space), for lighting.
    pub rotation: DMat3,
    /// Voxel spacing along (i, j, k), in units of the smallest spacing.
    spacing: [f64; 3],
}

impl PerspectiveFactorization {
    /// Factorises the perspective `view` for a volume of `dims` voxels with `spacing`; an error
    /// for an orthographic view, or where the eye is inside or too near the volume.
    pub fn new(view: &View, dims: [usize; 3], spacing: [f64; 3]) -> Result<Self> {
        let (Some(dist), Some(fov)) = (view.eye_distance(), view.perspective()) else {
            return Err(Error::invalid(
                "an orthographic view is factorised by Factorization",
            ));
        };
        let m = view_matrix(&view.orthographic(), dims, spacing);
        let centre = m * DVec4::new(
            dims[0] as f64 / 2.0,
            dims[1] as f64 / 2.0,
            dims[2] as f64 / 2.0,
            1.0,
        );
        let (cx, cy) = (centre.x, centre.y);
        // (X, Y, Z) ↦ (X + cx·Z/D, Y + cy·Z/D, Z, 1 + Z/D): the image point moves toward the
        // volume's centre by D / (D + Z); the eye is at (cx, cy, −D).
        let p = DMat4::from_cols(
            DVec4::X,
            DVec4::Y,
            DVec4::new(cx / dist, cy / dist, 1.0, 1.0 / dist),
            DVec4::W,
        );
        let full = p * m;
        let eye = (m.inverse() * DVec4::new(cx, cy, -dist, 1.0)).truncate();
        let too_near = || {
            Error::invalid(format!(
                "the eye is inside the volume or within a voxel of it: a {fov}° field of view \
                 puts it {dist:.3} of the volume's largest extent from the centre; a smaller \
                 --perspective angle moves it back"
            ))
        };
        if !eye.is_finite() {
            return Err(Error::invalid("view matrix is singular"));
        }
        let hi = dims.map(|d| d.saturating_sub(1) as f64);
        let corners: Vec<DVec3> = (0..8)
            .map(|b| {
                DVec3::new(
                    if b & 1 == 1 { hi[0] } else { 0.0 },
                    if b & 2 == 2 { hi[1] } else { 0.0 },
                    if b & 4 == 4 { hi[2] } else { 0.0 },
                )
            })
            .collect();
        if corners.iter().any(|q| (full * q.extend(1.0)).w <= 1e-6) {
            return Err(too_near());
        }
        // Principal axis: of the axes whose outer slices the eye is a voxel clear of, the one
        // every ray to a corner is most aligned with (ties to the lowest index, as the
        // orthographic factoriser breaks them).
        let mut best: Option<(usize, f64)> = None;
        for c in 0..3 {
            if !(eye[c] < -1.0 || eye[c] > dims[c] as f64) {
                continue;
            }
            let score = corners
                .iter()
                .map(|q| {
                    let d = *q - eye;
                    d[c].abs() / d.length()
                })
                .fold(f64::INFINITY, f64::min);
            if best.is_none_or(|(_, b)| score > b * (1.0 + 1e-12)) {
                best = Some((c, score));
            }
        }
        let Some((c, _)) = best else {
            return Err(too_near());
        };
        let perm = [(c + 1) % 3, (c + 2) % 3, c];
        let n = perm.map(|a| dims[a]);
        let e = perm.map(|a| eye[a]);
        let k_increases = e[2] < 0.0;
        let reference = if k_increases { n[2] - 1 } else { 0 };
        let scale = |k: f64| (reference as f64 - e[2]) / (k - e[2]);
        // The pixels a slice's voxels reach: voxel positions in (−1, n) on i and j.
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for k in [0.0, (n[2] - 1) as f64] {
            let s = scale(k);
            for a in 0..2 {
                for x in [-1.0, n[a] as f64] {
                    let u = e[a] + (x - e[a]) * s;
                    lo[a] = lo[a].min(u);
                    hi[a] = hi[a].max(u);
                }
            }
        }
        let translation = [-lo[0], -lo[1]];
        let inter_size = [
            (hi[0] - lo[0]).floor() as usize + 2,
            (hi[1] - lo[1]).floor() as usize + 2,
        ];
        // Intermediate (u, v) is the voxel point (u − t_i, v − t_j, k_r).
        let col = |a: usize| full.col(a);
        let cu = col(perm[0]);
        let cv = col(perm[1]);
        let c1 =
            col(perm[2]) * reference as f64 + col(3) - cu * translation[0] - cv * translation[1];
        let h = |v: DVec4| DVec3::new(v.x, v.y, v.w);
        let warp = DMat3::from_cols(h(cu), h(cv), h(c1));
        let d0 = spacing[0].min(spacing[1]).min(spacing[2]);
        Ok(PerspectiveFactorization {
            axis: c,
            perm,
            n,
            eye: e,
            k_increases,
            reference,
            translation,
            inter_size,
            warp,
            projection: full,
            view_matrix: m,
            rotation: view.rotation(),
            spacing: perm.map(|a| spacing[a] / d0),
        })
    }

    /// The eye in voxel space (x, y, z): [`Self::eye`] in the volume's own axis order.
    pub fn eye_voxel(&self) -> [f64; 3] {
        let mut e = [0.0; 3];
        for (&a, &x) in self.perm.iter().zip(&self.eye) {
            e[a] = x;
        }
        e
    }

    /// Slice k's scale about the eye's foot: at least 1, and 1 for the reference slice.
    pub fn scale(&self, k: usize) -> f64 {
        (self.reference as f64 - self.eye[2]) / (k as f64 - self.eye[2])
    }

    /// Slice k's offset: its voxel (i, j) lands at `scale(k)·(i, j) + slice_offset(k)`.
    pub fn slice_offset(&self, k: usize) -> [f64; 2] {
        let s = self.scale(k);
        [
            self.eye[0] * (1.0 - s) + self.translation[0],
            self.eye[1] * (1.0 - s) + self.translation[1],
        ]
    }

    /// Intermediate-image position of voxel (i, j, k) (in permuted coordinates).
    pub fn shear_point(&self, i: f64, j: f64, k: f64) -> [f64; 2] {
        let s = (self.reference as f64 - self.eye[2]) / (k - self.eye[2]);
        [
            self.eye[0] + (i - self.eye[0]) * s + self.translation[0],
            self.eye[1] + (j - self.eye[1]) * s + self.translation[1],
        ]
    }

    /// Slice indices from the eye outward.
    pub fn slice_order(&self) -> Box<dyn Iterator<Item = usize>> {
        let n = self.n[2];
        if self.k_increases {
            Box::new(0..n)
        } else {
            Box::new((0..n).rev())
        }
    }

    /// Applies the projective warp to an intermediate-image point.
    pub fn warp_point(&self, u: f64, v: f64) -> [f64; 2] {
        let p = self.warp * DVec3::new(u, v, 1.0);
        [p.x / p.z, p.y / p.z]
    }

    /// Where the view projects voxel-space point `p` (x, y, z) in the final image.
    pub fn project(&self, p: [f64; 3]) -> [f64; 2] {
        let h = self.projection * DVec4::new(p[0], p[1], p[2], 1.0);
        [h.x / h.w, h.y / h.w]
    }

    /// Depth on slice k as an affine function of intermediate position: `[du, dv, d0]` with
    /// depth `du·u + dv·v + d0`, 0 at the front of the view window (view z = −0.5) and 1 at
    /// its back, as [`super::Factorization::depth`].
    pub fn depth_plane(&self, k: usize) -> [f64; 3] {
        let z = |a: usize| self.view_matrix.col(a).z;
        let (zi, zj, zk, z0) = (z(self.perm[0]), z(self.perm[1]), z(self.perm[2]), z(3));
        let s = self.scale(k);
        let [oi, oj] = self.slice_offset(k);
        [
            zi / s,
            zj / s,
            zk * k as f64 + z0 + 0.5 - (zi * oi + zj * oj) / s,
        ]
    }

    /// The square of the physical distance between consecutive slices along the ray through
    /// intermediate point (u, v), in units of the smallest voxel spacing (the opacity
    /// correction's exponent, squared; the same at every slice the ray crosses).
    pub fn ratio_sq(&self, u: f64, v: f64) -> f64 {
        let [si, sj, sk] = self.spacing;
        let dk = self.reference as f64 - self.eye[2];
        let a = (u - self.translation[0] - self.eye[0]) * si;
        let b = (v - self.translation[1] - self.eye[1]) * sj;
        (a * a + b * b) / (dk * dk) + sk * sk
    }

    /// [`Self::ratio_sq`] along row j of a slice of scale `s` and offset `o`: `[a, b, c]`
    /// with the ratio at voxel i `a + (b + c·i)²`.
    pub fn ratio_sq_row(&self, s: f64, o: [f64; 2], j: f64) -> [f64; 3] {
        let [si, sj, sk] = self.spacing;
        let dk = self.reference as f64 - self.eye[2];
        let y = (o[1] + s * j - self.translation[1] - self.eye[1]) * sj / dk;
        [
            y * y + sk * sk,
            (o[0] - self.translation[0] - self.eye[0]) * si / dk,
            s * si / dk,
        ]
    }

    /// The smallest and largest [`Self::ratio_sq`] over the intermediate image.
    pub fn ratio_sq_range(&self) -> [f64; 2] {
        let (w, h) = (self.inter_size[0] as f64, self.inter_size[1] as f64);
        let foot = [
            (self.eye[0] + self.translation[0]).clamp(0.0, w),
            (self.eye[1] + self.translation[1]).clamp(0.0, h),
        ];
        let lo = self.ratio_sq(foot[0], foot[1]);
        let hi = [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)]
            .iter()
            .map(|&(u, v)| self.ratio_sq(u, v))
            .fold(lo, f64::max);
        [lo, hi]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factor::{Axis, Factorization};

    /// A small deterministic generator (tests only).
    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn warp_after_shear_and_scale_is_the_perspective_projection() {
        let mut seed = 7u64;
        let mut tried = 0;
        for _ in 0..300 {
            let dims = [
                8 + (lcg(&mut seed) * 60.0) as usize,
                8 + (lcg(&mut seed) * 60.0) as usize,
                8 + (lcg(&mut seed) * 60.0) as usize,
            ];
            let spacing = [
                0.5 + lcg(&mut seed),
                0.5 + lcg(&mut seed),
                0.5 + 2.0 * lcg(&mut seed),
            ];
            let view = View::builder()
                .rotate(Axis::Y, 360.0 * lcg(&mut seed))
                .rotate(Axis::X, 360.0 * lcg(&mut seed))
                .rotate(Axis::Z, 360.0 * lcg(&mut seed))
                .size(
                    100 + (lcg(&mut seed) * 400.0) as usize,
                    100 + (lcg(&mut seed) * 400.0) as usize,
                )
                .zoom(0.5 + 2.0 * lcg(&mut seed))
                .pan([lcg(&mut seed) - 0.5, lcg(&mut seed) - 0.5])
                .perspective(5.0 + 50.0 * lcg(&mut seed))
                .build()
                .unwrap();
            let Ok(f) = PerspectiveFactorization::new(&view, dims, spacing) else {
                continue;
            };
            tried += 1;
            for _ in 0..20 {
                let q = [
                    lcg(&mut seed) * dims[f.perm[0]] as f64,
                    lcg(&mut seed) * dims[f.perm[1]] as f64,
                    lcg(&mut seed) * (dims[f.perm[2]] - 1) as f64,
                ];
                let mut p = [0.0; 3];
                for (a, &x) in f.perm.iter().zip(&q) {
                    p[*a] = x;
                }
                let [u, v] = f.shear_point(q[0], q[1], q[2]);
                assert!(u >= 0.0 && v >= 0.0, "{u} {v}");
                assert!(u < f.inter_size[0] as f64 && v < f.inter_size[1] as f64);
                let a = f.warp_point(u, v);
                let b = f.project(p);
                let scale = 1.0 + b[0].abs().max(b[1].abs());
                for c in 0..2 {
                    assert!((a[c] - b[c]).abs() < 1e-9 * scale, "{a:?} {b:?}");
                }
                // Every slice is drawn at one intermediate pixel per voxel or more.
                assert!(f.scale(q[2] as usize) >= 1.0 - 1e-12);
            }
        }
        assert!(tried > 200, "only {tried} of 300 views factorised");
    }

    #[test]
    fn a_distant_eye_converges_to_the_orthographic_view() {
        let dims = [40, 30, 20];
        let spacing = [1.0, 1.2, 2.0];
        let ortho = View::builder()
            .rotate(Axis::Y, 30.0)
            .rotate(Axis::X, -20.0)
            .size(256, 200)
            .build()
            .unwrap();
        let o = Factorization::new(&ortho, dims, spacing).unwrap();
        let mut last = f64::INFINITY;
        for fov in [20.0, 5.0, 1.0, 0.2, 0.01] {
            let view = View::builder()
                .rotation(ortho.rotation())
                .size(256, 200)
                .perspective(fov)
                .build()
                .unwrap();
            let f = PerspectiveFactorization::new(&view, dims, spacing).unwrap();
            assert_eq!(f.axis, o.axis);
            assert_eq!(f.k_increases, o.k_increases);
            // The farthest corner's image moves toward its orthographic place.
            let mut far = 0.0f64;
            for b in 0..8 {
                let p = [
                    if b & 1 == 1 { 39.0 } else { 0.0 },
                    if b & 2 == 2 { 29.0 } else { 0.0 },
                    if b & 4 == 4 { 19.0 } else { 0.0 },
                ];
                let q = o.view_matrix * DVec4::new(p[0], p[1], p[2], 1.0);
                let r = f.project(p);
                far = far.max((r[0] - q.x).abs().max((r[1] - q.y).abs()));
            }
            assert!(far < last, "{fov}: {far} >= {last}");
            last = far;
        }
        // At 0.01° the eye is 5730 extents away: a corner half an extent nearer than the
        // centre and 128 pixels from it moves 128 · 0.5 / 5730 = 0.011 pixels.
        assert!(last < 0.015, "{last}");
    }

    #[test]
    fn an_eye_inside_the_volume_is_refused() {
        let view = View::builder().perspective(140.0).build().unwrap();
        let e = PerspectiveFactorization::new(&view, [64, 64, 64], [1.0; 3]).unwrap_err();
        assert!(e.to_string().contains("the eye is inside"), "{e}");
        let far = View::builder().perspective(30.0).build().unwrap();
        assert!(PerspectiveFactorization::new(&far, [64, 64, 64], [1.0; 3]).is_ok());
        // The orthographic factoriser refuses a perspective view rather than ignoring it.
        assert!(Factorization::new(&far, [64, 64, 64], [1.0; 3]).is_err());
        for bad in [0.0, -5.0, 151.0, f64::NAN] {
            assert!(View::builder().perspective(bad).build().is_err(), "{bad}");
        }
    }
}
