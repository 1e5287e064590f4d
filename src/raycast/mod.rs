//! The reference ray caster: one orthographic ray per final pixel, on exactly the same
//! classification, per-view tables, shading, opacity correction, depth cueing and
//! accumulation as the shear-warp path (the `sample` module), so that the difference between
//! the two is the resampling alone.
//!
//! Rays run along view +z through each pixel centre, sampling every `step` unit distances (one
//! unit = the smallest voxel spacing, in physical distance; the opacity correction exponent is
//! `step`). Sample positions are the same integer multiples of the step from the view plane
//! z = 0 on every ray. Samples blend the 8 (trilinear) or take the 1 (nearest, rounding half
//! up) neighbouring voxels' classified colours; voxels outside the volume, or cut away by the
//! settings' [`crate::Clip`], are empty. Rows are
//! traced in parallel; each pixel is computed independently, so the result does not depend on
//! the thread count.
//!
//! [`RayCastSettings::reference`] — trilinear, step 1/8, f64 accumulation, no early
//! termination — is the reference every error figure is measured against.

mod shadow;

use glam::{DVec3, DVec4};
use rayon::prelude::*;

use crate::classify::{ClassifiedVolume, Gradient, Mode};
use crate::clip::VoxelClip;
use crate::error::{Error, Result};
use crate::factor::{Factorization, PerspectiveFactorization, View};
use crate::sample::{self, Accumulate, Max, Mean, Min, Over, Real};
use crate::settings::{shade_table_for, Interp, RenderSettings};
use crate::shading::{DepthCue, ShadeTable, ShadowShading};
use crate::warp::{over, Image};

/// Accumulation precision.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    /// f32 (as the compositor).
    F32,
    /// f64.
    F64,
}

/// Ray-caster settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayCastSettings {
    /// Nearest or trilinear (`Interp::Bilinear` means trilinear here).
    pub interp: Interp,
    /// Distance between samples, in units of the smallest voxel spacing.
    pub step: f64,
    /// Stop a ray when its opacity reaches the render settings' `max_opacity`.
    pub early_termination: bool,
    /// Accumulation precision.
    pub precision: Precision,
    /// Pre-integrated classification: the transfer function applied to the trilinearly
    /// interpolated scalar between consecutive samples ([`crate::classify::PreIntegration`]),
    /// instead of interpolating classified voxels. Composite mode only; always f64.
    pub preintegrated: bool,
}

impl RayCastSettings {
    /// The reference: trilinear, step 1/8, f64, no early termination.
    pub fn reference() -> Self {
        RayCastSettings {
            interp: Interp::Bilinear,
            step: 0.125,
            early_termination: false,
            precision: Precision::F64,
            preintegrated: false,
        }
    }

    /// The reference for pre-integrated classification: as [`RayCastSettings::reference`],
    /// pre-integrated (the exact integral of the interpolated scalar field as the step
    /// shrinks).
    pub fn preintegrated_reference() -> Self {
        RayCastSettings {
            preintegrated: true,
            ..Self::reference()
        }
    }
}

/// Everything a ray needs, fixed for the view.
struct Setup<'a> {
    cv: &'a ClassifiedVolume,
    classes: &'a [u16],
    normals: &'a [u16],
    table: Vec<[f32; 4]>,
    shade: Option<ShadeTable>,
    depth_cue: Option<DepthCue>,
    inv: glam::DMat4,
    step: DVec3,
    /// Depth gained per step (depth = 0.5 + t·dz).
    dz: f64,
    /// A perspective view's eye in voxel space: the rays leave it (None: parallel rays).
    eye: Option<DVec3>,
    /// The orthographic view matrix (a perspective ray's depth per step).
    view_matrix: glam::DMat4,
    /// The step's physical length, in the voxels' units.
    ray_step: f64,
    /// The voxel spacing.
    spacing: DVec3,
    dims: [usize; 3],
    max_opacity: f32,
    /// The cut: voxels it does not keep are empty, as those outside the volume.
    clip: Option<VoxelClip>,
    /// Pre-integrated classification's inputs and the classes they index (the segments are
    /// the step long).
    pre: Option<(&'a crate::classify::PreVoxels, &'a [u16])>,
    /// The step in unit distances.
    step_len: f64,
    /// Every voxel's gradient when samples are shaded by their interpolated gradient's
    /// normal ([`RenderSettings::sample_normals`]); empty otherwise.
    gradients: &'a [Gradient],
    /// One-pass shadows' reference: the light's opacity grid, and the shading without the
    /// shadow light and its share.
    shadow: Option<(shadow::LightGrid, ShadowShading)>,
}

/// Casts `view` through `cv`.
pub fn raycast(
    cv: &ClassifiedVolume,
    view: &View,
    settings: &RenderSettings,
    rc: &RayCastSettings,
) -> Result<Image> {
    settings.validate()?;
    if !(rc.step.is_finite() && rc.step > 1e-4 && rc.step <= 1e3) {
        return Err(Error::invalid(format!(
            "ray step {} must be in [1e-4, 1000] voxels",
            rc.step
        )));
    }
    let f = Factorization::new(&view.orthographic(), cv.dims(), cv.spacing())?;
    // A perspective view's rays leave the eye; its eye and the shadows' light grid (made in
    // the orthographic view's sheared space) do not go together.
    let eye = match view.perspective() {
        Some(_) => {
            if settings.shadows.is_some() {
                return Err(Error::invalid(
                    "the ray caster's perspective views do not take --shadows",
                ));
            }
            let pf = PerspectiveFactorization::new(view, cv.dims(), cv.spacing())?;
            Some(DVec3::from(pf.eye_voxel()))
        }
        None => None,
    };
    let sp = DVec3::from(cv.spacing());
    let d0 = sp.min_element();
    let inv = f.view_matrix.inverse();
    let dir = (inv * DVec4::new(0.0, 0.0, 1.0, 0.0)).truncate();
    let step = dir * (rc.step * d0 / (dir * sp).length());
    let shade = shade_table_for(cv, f.rotation, settings)?;
    // Rays start on the view plane z = 0, so depth(t) = 0.5 + t·dz.
    let dz = (f.view_matrix * step.extend(0.0)).z;
    let dense = cv.dense_voxels(settings.mode);
    let clip = settings.clip.voxels(cv.dims(), cv.spacing())?;
    let shadow = match (&settings.shadows, &settings.lighting) {
        (Some(sh), Some(lighting)) if settings.mode == Mode::Composite => {
            if rc.interp != Interp::Bilinear || rc.preintegrated {
                return Err(Error::invalid(
                    "the ray caster's shadows sample trilinearly, not pre-integrated",
                ));
            }
            let light = f.light_shear(lighting.lights[sh.light].direction, cv.spacing())?;
            // Grid points a few steps apart, marched at about the ray caster's step.
            let h = (rc.step * 4.0).clamp(0.25, 1.0);
            let sub = (h * light.sample_ratio / rc.step).ceil().max(1.0) as usize;
            let table = cv.view_table(settings.mode, h / sub as f64 * light.sample_ratio);
            let alpha: Vec<f32> = table.entries.iter().map(|e| e[3]).collect();
            let grid = shadow::LightGrid::new(
                cv,
                dense.classes,
                &alpha,
                clip.as_ref(),
                &f,
                &light,
                (h, sub, sh.bias),
                settings.max_memory,
            )?;
            Some((grid, ShadowShading::new(lighting, sh.light, f.rotation)))
        }
        _ => None,
    };
    let sample_normals = settings.sample_normals && shade.is_some();
    if sample_normals {
        crate::settings::check_gradient_memory(cv, settings)?;
    }
    let setup = Setup {
        gradients: if sample_normals { cv.gradients() } else { &[] },
        cv,
        classes: dense.classes,
        normals: if shade.is_some() { dense.normals } else { &[] },
        table: cv.view_table(settings.mode, rc.step).entries,
        shade,
        depth_cue: if settings.mode == Mode::Composite {
            settings.depth_cue
        } else {
            None
        },
        inv,
        step,
        dz,
        eye,
        view_matrix: f.view_matrix,
        ray_step: rc.step * d0,
        spacing: sp,
        dims: cv.dims(),
        clip,
        shadow,
        pre: (rc.preintegrated && settings.mode == Mode::Composite)
            .then(|| (cv.pre_voxels(), cv.scalar_classes())),
        step_len: rc.step,
        max_opacity: if rc.early_termination {
            settings.max_opacity
        } else {
            2.0
        },
    };
    let (w, h) = (view.width(), view.height());
    let mut data = vec![[0.0f32; 4]; w * h];
    let near = rc.interp == Interp::Nearest;
    let f64p = rc.precision == Precision::F64;
    data.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let p = match (settings.mode, near, f64p) {
                (Mode::Composite, _, _) if setup.pre.is_some() => march_pre(&setup, x, y),
                (Mode::Composite, _, _) if setup.shadow.is_some() => march_shadowed(&setup, x, y),
                (Mode::Composite, false, false) => trace::<Over, f32, false>(&setup, x, y),
                (Mode::Composite, true, false) => trace::<Over, f32, true>(&setup, x, y),
                (Mode::Composite, false, true) => trace::<Over, f64, false>(&setup, x, y),
                (Mode::Composite, true, true) => trace::<Over, f64, true>(&setup, x, y),
                (Mode::Mip, n, _) => intensity::<Max>(&setup, x, y, n, settings.mode),
                (Mode::Minip, n, _) => intensity::<Min>(&setup, x, y, n, settings.mode),
                (Mode::Average, n, _) => intensity::<Mean>(&setup, x, y, n, settings.mode),
            };
            *o = over(p, settings.background);
        }
    });
    Ok(Image {
        width: w,
        height: h,
        data,
    })
}

impl Setup<'_> {
    /// The ray of pixel (x, y): its point on the view plane z = 0 (depth 0.5), its step in
    /// voxel space and the depth gained per step. Parallel rays share the step; a perspective
    /// view's run from the eye through the pixel's point (which the perspective projection
    /// leaves in place on that plane), with the same physical step length.
    #[inline]
    fn ray(&self, x: usize, y: usize) -> (DVec3, DVec3, f64) {
        let o = (self.inv * DVec4::new(x as f64, y as f64, 0.0, 1.0)).truncate();
        match self.eye {
            None => (o, self.step, self.dz),
            Some(e) => {
                let d = o - e;
                let step = d * (self.ray_step / (d * self.spacing).length());
                (o, step, (self.view_matrix * step.extend(0.0)).z)
            }
        }
    }
}

fn intensity<A: Accumulate>(s: &Setup, x: usize, y: usize, near: bool, mode: Mode) -> [f32; 4] {
    let px = if near {
        march::<A, f64, true>(s, x, y)
    } else {
        march::<A, f64, false>(s, x, y)
    };
    sample::finish_intensity(s.cv, mode, px)
}

fn trace<A: Accumulate, R: Real, const NEAREST: bool>(s: &Setup, x: usize, y: usize) -> [f32; 4] {
    march::<A, R, NEAREST>(s, x, y).map(|c| c.to_f32())
}

/// The t range (in steps) over which the ray o + t·d stays within [−1, n] on every axis.
fn t_range(o: DVec3, d: DVec3, dims: [usize; 3]) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for c in 0..3 {
        let (a, b) = (-1.0, dims[c] as f64);
        if d[c].abs() < 1e-300 {
            if o[c] < a || o[c] > b {
                return None;
            }
            continue;
        }
        let (t0, t1) = ((a - o[c]) / d[c], (b - o[c]) / d[c]);
        lo = lo.max(t0.min(t1));
        hi = hi.min(t0.max(t1));
    }
    (lo <= hi).then_some((lo, hi))
}

fn march<A: Accumulate, R: Real, const NEAREST: bool>(s: &Setup, x: usize, y: usize) -> [R; 4] {
    let mut px = A::init::<R>();
    let (o, step, dz) = s.ray(x, y);
    let Some((lo, hi)) = t_range(o, step, s.dims) else {
        return px;
    };
    let shade = s.shade.as_ref().map_or(&[][..], |t| t.entries());
    let early = A::EARLY && s.max_opacity < 1.0;
    let mut t = lo.ceil();
    while t <= hi {
        let p = o + step * t;
        let mut v = if NEAREST {
            // p ≥ −1 on every axis, so truncating p + 1.5 floors p + 0.5 (no libm floor).
            let q = p + DVec3::splat(1.5);
            voxel(s, shade, [q.x as i64 - 1, q.y as i64 - 1, q.z as i64 - 1])
        } else if s.gradients.is_empty() {
            trilinear(s, shade, p)
        } else {
            trilinear_sample_normal(s, shade, p)
        };
        if let Some(dc) = s.depth_cue {
            let f = dc.factor(0.5 + t * dz) as f32;
            v = [v[0] * f, v[1] * f, v[2] * f, v[3]];
        }
        A::add(&mut px, v.map(R::of));
        if early && px[3].to_f32() >= s.max_opacity {
            break;
        }
        t += 1.0;
    }
    px
}

/// A pre-integrated ray: at each sample the scalar, the gradient-ramp factor and the shading
/// are interpolated over the voxels around it that are not empty, the segment from the
/// previous sample's scalar to this one's is looked up, and its RGBA is weighted by the share
/// of non-empty voxels (so that a constant transfer function composites exactly what the
/// classic ray composites, up to the volume's faces and cuts).
fn march_pre(s: &Setup, x: usize, y: usize) -> [f32; 4] {
    let (pre, classes) = s.pre.expect("pre-integrated setup");
    let mut px = Over::init::<f64>();
    let (o, step, dz) = s.ray(x, y);
    let Some((lo, hi)) = t_range(o, step, s.dims) else {
        return [0.0; 4];
    };
    let shade = s.shade.as_ref().map_or(&[][..], |t| t.entries());
    let early = s.max_opacity < 1.0;
    let d = s.dims;
    let mut front: Option<f64> = None;
    // The previous sample's mean gradient (normals per sample).
    let mut front_grad: Option<[f64; 3]> = None;
    let mut t = lo.ceil();
    while t <= hi {
        let p = o + step * t;
        t += 1.0;
        let (mut w_in, mut ws, mut wg) = (0.0f64, 0.0f64, 0.0f64);
        let mut lit = [[0.0f64; 4]; 2];
        let mut grad = [0.0f64; 3];
        let per_sample = !s.gradients.is_empty();
        corners(p, |v, w| {
            if w == 0.0 {
                return;
            }
            let Some(i) = kept(d, s.clip.as_ref(), v) else {
                return;
            };
            let val = pre.class_values[classes[i] as usize];
            if val.is_nan() {
                return;
            }
            w_in += w;
            ws += w * val as f64;
            if !pre.ramp.is_empty() {
                wg += w * pre.ramp[i] as f64;
            }
            if per_sample {
                for (g, &c) in grad.iter_mut().zip(&s.gradients[i]) {
                    *g += w * c as f64;
                }
            } else if !shade.is_empty() {
                let e = &shade[s.normals[i] as usize];
                for k in 0..2 {
                    for c in 0..4 {
                        lit[k][c] += w * e[k][c] as f64;
                    }
                }
            }
        });
        if w_in <= 0.0 {
            front = None;
            front_grad = None;
            continue;
        }
        if per_sample {
            // The segment's normal from the gradient at its middle, as shear-warp takes it.
            let gb = grad.map(|c| c / w_in);
            let gf = front_grad.unwrap_or(gb);
            front_grad = Some(gb);
            let e = crate::shading::shade_at(
                shade,
                std::array::from_fn(|c| (0.5 * (gf[c] + gb[c])) as f32),
            );
            lit = e.map(|l| l.map(|c| c as f64 * w_in));
        }
        let back = ws / w_in;
        let g = if pre.ramp.is_empty() { 1.0 } else { wg / w_in };
        let mut v = pre
            .pre
            .segment_rgba(
                front.unwrap_or(back) as f32,
                back as f32,
                s.step_len,
                g as f32,
            )
            .map(f64::from);
        front = Some(back);
        if !shade.is_empty() {
            // α·(rgb ⊙ D + S), D and S the mean over the non-empty voxels.
            let (dd, sp) = (lit[0], lit[1]);
            v = [
                v[0] * dd[0] / w_in + v[3] * sp[0] / w_in,
                v[1] * dd[1] / w_in + v[3] * sp[1] / w_in,
                v[2] * dd[2] / w_in + v[3] * sp[2] / w_in,
                v[3],
            ];
        }
        let mut v = v.map(|c| c * w_in);
        if let Some(dc) = s.depth_cue {
            let k = dc.factor(0.5 + (t - 1.0) * dz);
            v = [v[0] * k, v[1] * k, v[2] * k, v[3]];
        }
        Over::add(&mut px, v);
        if early && px[3] >= s.max_opacity as f64 {
            break;
        }
    }
    px.map(|c| c as f32)
}

/// A ray with one-pass shadows' reference: each sample's colour without the shadow light,
/// plus the light's share times its transmittance from the light grid (trilinear, f64).
fn march_shadowed(s: &Setup, x: usize, y: usize) -> [f32; 4] {
    let (grid, shading) = s.shadow.as_ref().expect("shadowed setup");
    let mut px = Over::init::<f64>();
    let (o, step, dz) = s.ray(x, y);
    let Some((lo, hi)) = t_range(o, step, s.dims) else {
        return [0.0; 4];
    };
    let early = s.max_opacity < 1.0;
    let mut t = lo.ceil();
    while t <= hi {
        let p = o + step * t;
        let base = trilinear(s, shading.base(), p);
        if base[3] > 0.0 {
            let lit = trilinear(s, shading.lit(), p);
            let tr = 1.0 - grid.occlusion(p);
            let mut v: [f64; 4] = std::array::from_fn(|c| {
                base[c] as f64 + if c < 3 { tr * lit[c] as f64 } else { 0.0 }
            });
            if let Some(dc) = s.depth_cue {
                let k = dc.factor(0.5 + t * dz);
                v = [v[0] * k, v[1] * k, v[2] * k, v[3]];
            }
            Over::add(&mut px, v);
            if early && px[3] >= s.max_opacity as f64 {
                break;
            }
        }
        t += 1.0;
    }
    px.map(|c| c as f32)
}

/// The eight voxels around `p` (≥ −1 on every axis) and their trilinear weights, each
/// passed to `f`, x fastest.
#[inline(always)]
fn corners(p: DVec3, mut f: impl FnMut([i64; 3], f64)) {
    // p ≥ −1 on every axis, so truncating p + 1 floors it (no libm floor).
    let q = p + DVec3::ONE;
    let (x, y, z) = (q.x as i64 - 1, q.y as i64 - 1, q.z as i64 - 1);
    let fr = p - DVec3::new(x as f64, y as f64, z as f64);
    for (dz, wz) in [(0, 1.0 - fr.z), (1, fr.z)] {
        for (dy, wy) in [(0, 1.0 - fr.y), (1, fr.y)] {
            for (dx, wx) in [(0, 1.0 - fr.x), (1, fr.x)] {
                f([x + dx, y + dy, z + dz], wx * wy * wz);
            }
        }
    }
}

/// The index of voxel `v` of a `dims` volume, unless it lies outside the volume or the cut.
#[inline(always)]
fn kept(dims: [usize; 3], clip: Option<&VoxelClip>, v: [i64; 3]) -> Option<usize> {
    if (0..3).any(|c| v[c] < 0 || v[c] >= dims[c] as i64) || clip.is_some_and(|c| !c.keeps(v)) {
        return None;
    }
    Some(v[0] as usize + dims[0] * (v[1] as usize + dims[1] * v[2] as usize))
}

#[inline(always)]
fn voxel(s: &Setup, shade: &[[[f32; 4]; 2]], v: [i64; 3]) -> [f32; 4] {
    let Some(i) = kept(s.dims, s.clip.as_ref(), v) else {
        return [0.0; 4];
    };
    let c = s.table[s.classes[i] as usize];
    if shade.is_empty() {
        c
    } else {
        sample::shade(c, &shade[s.normals[i] as usize])
    }
}

#[inline(always)]
fn trilinear(s: &Setup, shade: &[[[f32; 4]; 2]], p: DVec3) -> [f32; 4] {
    let mut out = [0.0f32; 4];
    corners(p, |v, w| {
        let w = w as f32;
        if w == 0.0 {
            return;
        }
        let c = voxel(s, shade, v);
        for ch in 0..4 {
            out[ch] += w * c[ch];
        }
    });
    out
}

/// A trilinear sample of the classified colours, shaded once with the normal of the eight
/// voxels' gradients interpolated with the same weights (normals per sample).
#[inline(always)]
fn trilinear_sample_normal(s: &Setup, shade: &[[[f32; 4]; 2]], p: DVec3) -> [f32; 4] {
    let mut out = [0.0f32; 4];
    let mut grad = [0.0f64; 3];
    corners(p, |v, w| {
        if w == 0.0 {
            return;
        }
        let Some(i) = kept(s.dims, s.clip.as_ref(), v) else {
            return;
        };
        let c = s.table[s.classes[i] as usize];
        for ch in 0..4 {
            out[ch] += w as f32 * c[ch];
        }
        for (g, &c) in grad.iter_mut().zip(&s.gradients[i]) {
            *g += w * c as f64;
        }
    });
    if out[3] <= 0.0 {
        return out;
    }
    sample::shade(
        out,
        &crate::shading::shade_at(shade, grad.map(|c| c as f32)),
    )
}
