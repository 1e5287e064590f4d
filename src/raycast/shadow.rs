//! The reference for one-pass shadows: the light's opacity along dense light rays, then
//! each viewing-ray sample's transmittance interpolated from them.
//!
//! Light rays are marched through the light's sheared space ([`LightShear`]) on a grid `h`
//! voxels apart across the rays, in steps of about the ray caster's step, sampling the
//! classified opacity trilinearly (opacity-corrected for the step); the accumulated opacity
//! is kept every `h` along each ray. A sample's light opacity is that grid's trilinear value
//! at its position, taken `bias − ½` slices toward the light (so that, as in the shear-warp
//! shadow buffer, the slices nearer the light than `bias` do not shadow it; a slice stands
//! for the half slice either side of it). The grid is independent of the compositor's shadow
//! buffer (a different sampling of the same integral), and finer.

use glam::DVec3;
use rayon::prelude::*;

use crate::classify::ClassifiedVolume;
use crate::clip::VoxelClip;
use crate::error::{Error, Result};
use crate::factor::{Factorization, LightShear};

/// The light's accumulated opacity on a grid in its sheared space.
pub(super) struct LightGrid {
    /// Grid spacing across and along the light rays (in voxels and slices).
    h: f64,
    /// Grid size (P, Q, depth).
    n: [usize; 3],
    /// Accumulated opacity, depth fastest.
    occ: Vec<f32>,
    perm: [usize; 3],
    shear: [f64; 2],
    translation: [f64; 2],
    /// +1 when the light (and the viewer) cross the slices toward +k.
    dir: f64,
    /// The slice nearest the light.
    k_front: f64,
    /// Depth offset of the lookup: `bias − ½` slices toward the light.
    back_off: f64,
}

impl LightGrid {
    /// Marches the light rays of `light` through `cv` (opacity per class from `alpha`, the
    /// view table's for the march's step) with grid spacing `h`, marching `sub` steps per
    /// grid cell.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn new(
        cv: &ClassifiedVolume,
        classes: &[u16],
        alpha: &[f32],
        clip: Option<&VoxelClip>,
        f: &Factorization,
        light: &LightShear,
        (h, sub, bias): (f64, usize, usize),
        max_memory: u64,
    ) -> Result<LightGrid> {
        let nk = f.n[2];
        let n = [
            (light.size[0] as f64 / h).ceil() as usize + 2,
            (light.size[1] as f64 / h).ceil() as usize + 2,
            ((nk + 2) as f64 / h).ceil() as usize + 1,
        ];
        let bytes = (n[0] as u64 * n[1] as u64).saturating_mul(n[2] as u64 * 4);
        if bytes > max_memory {
            return Err(Error::TooLarge {
                what: format!("the ray caster's {}x{}x{} light grid", n[0], n[1], n[2]),
                need: bytes,
                limit: max_memory,
            });
        }
        let dir = if f.k_increases { 1.0 } else { -1.0 };
        let k_front = if f.k_increases { 0.0 } else { (nk - 1) as f64 };
        let mut g = LightGrid {
            h,
            n,
            occ: vec![0.0; n[0] * n[1] * n[2]],
            perm: f.perm,
            shear: light.shear,
            translation: light.translation,
            dir,
            k_front,
            back_off: bias as f64 - 0.5,
        };
        let dims = cv.dims();
        let (perm, shear, tr) = (g.perm, g.shear, g.translation);
        let dk = h / sub as f64;
        g.occ
            .par_chunks_mut(n[2])
            .enumerate()
            .for_each(|(col, out)| {
                let (pp, qq) = ((col % n[0]) as f64 * h, (col / n[0]) as f64 * h);
                let mut a = 0.0f64;
                out[0] = 0.0;
                for (m, o) in out.iter_mut().enumerate().skip(1) {
                    for s in 0..sub {
                        // Depth 0 is one slice before the front slice.
                        let depth = (m - 1) as f64 * h + (s as f64 + 0.5) * dk;
                        let k = k_front + dir * (depth - 1.0);
                        let ijk = [pp - shear[0] * k - tr[0], qq - shear[1] * k - tr[1], k];
                        let mut p = [0.0; 3];
                        for c in 0..3 {
                            p[perm[c]] = ijk[c];
                        }
                        let al = trilinear_alpha(dims, classes, alpha, clip, DVec3::from(p));
                        a += (1.0 - a) * al;
                    }
                    *o = a as f32;
                }
            });
        Ok(g)
    }

    /// The light's opacity at voxel-space point `p` (x, y, z), `bias − ½` slices toward the
    /// light.
    pub(super) fn occlusion(&self, p: DVec3) -> f64 {
        let ijk = [p[self.perm[0]], p[self.perm[1]], p[self.perm[2]]];
        let k = ijk[2];
        let pp = ijk[0] + self.shear[0] * k + self.translation[0];
        let qq = ijk[1] + self.shear[1] * k + self.translation[1];
        let depth = self.dir * (k - self.k_front) + 1.0 - self.back_off;
        if depth <= 0.0 {
            return 0.0;
        }
        let g = [pp / self.h, qq / self.h, depth / self.h];
        let mut out = 0.0;
        let base = g.map(|x| x.floor());
        for dz in 0..2 {
            for dy in 0..2 {
                for dx in 0..2 {
                    let c = [
                        base[0] + dx as f64,
                        base[1] + dy as f64,
                        base[2] + dz as f64,
                    ];
                    let w: f64 = (0..3).map(|i| 1.0 - (g[i] - c[i]).abs()).product();
                    if w <= 0.0 || c.iter().any(|&x| x < 0.0) {
                        continue;
                    }
                    let c = c.map(|x| x as usize);
                    if c[0] >= self.n[0] || c[1] >= self.n[1] {
                        continue;
                    }
                    // Past the grid's far end the opacity stays the last value.
                    let z = c[2].min(self.n[2] - 1);
                    out += w * self.occ[(c[1] * self.n[0] + c[0]) * self.n[2] + z] as f64;
                }
            }
        }
        out
    }
}

/// The classified opacity at `p` (x, y, z), trilinearly; voxels outside the volume or the
/// cut are empty.
fn trilinear_alpha(
    dims: [usize; 3],
    classes: &[u16],
    alpha: &[f32],
    clip: Option<&VoxelClip>,
    p: DVec3,
) -> f64 {
    if p.x < -1.0 || p.y < -1.0 || p.z < -1.0 {
        return 0.0;
    }
    let mut out = 0.0;
    super::corners(p, |v, w| {
        if w == 0.0 {
            return;
        }
        if let Some(i) = super::kept(dims, clip, v) {
            out += w * alpha[classes[i] as usize] as f64;
        }
    });
    out
}
