//! The slice compositor: blends the sheared slices front to back into the intermediate
//! image (Lacroute & Levoy 1994, §4).
//!
//! Per slice, the integer offset and **one set of bilinear weights** come from the fractional
//! part of `shear · k + translation`; every intermediate pixel of that slice blends the same
//! four neighbouring voxels with those weights. The inner loop is generic over the mode, the
//! interpolation and shading, so each combination is a separate monomorphised loop with no
//! per-voxel branch on settings.
//!
//! Compositing is front to back in f32: `C += (1 − A)·c`, `A += (1 − A)·a`, which allows early
//! ray termination and never lets A leave [0, 1] (each step adds a convex share of what is left).
//!
//! Depth cueing costs nothing per voxel: depth is linear in (u, v, k), so the fog factor
//! `front·exp(−ρ·depth)` splits into a per-slice factor, folded into the slice's colour weights,
//! and a per-pixel factor applied once after the last slice.

use crate::classify::{AxisVolume, ClassifiedVolume, Mode, ViewTable};
use crate::factor::Factorization;
use crate::sample::{self, Accumulate, Max, Mean, Min, Over};
use crate::shading::{DepthCue, ShadeTable};

/// Sampling within a slice.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Interp {
    /// Nearest voxel.
    Nearest,
    /// Bilinear blend of the four neighbouring voxels.
    #[default]
    Bilinear,
}

impl Interp {
    /// Parses `nearest` or `bilinear` (also `trilinear`, which means bilinear here).
    pub fn parse(s: &str) -> crate::Result<Self> {
        match s {
            "nearest" => Ok(Interp::Nearest),
            "bilinear" | "linear" | "trilinear" => Ok(Interp::Bilinear),
            _ => Err(crate::Error::invalid(format!(
                "unknown interpolation '{s}' (nearest, bilinear)"
            ))),
        }
    }
}

/// The intermediate image: premultiplied RGBA, aligned with the slices.
#[derive(Clone, Debug)]
pub struct IntermediateImage {
    /// Width (along i).
    pub width: usize,
    /// Height (along j).
    pub height: usize,
    /// Pixels, row-major.
    pub data: Vec<[f32; 4]>,
}

/// Everything the compositor needs for one view besides the volume and the factorisation.
pub struct CompositeParams<'a> {
    /// How samples combine.
    pub mode: Mode,
    /// Sampling within a slice.
    pub interp: Interp,
    /// Per-class table for this view.
    pub table: &'a ViewTable,
    /// Shading table (composite mode, shaded volumes only).
    pub shade: Option<&'a ShadeTable>,
    /// Depth cueing (composite mode only).
    pub depth_cue: Option<DepthCue>,
    /// Early termination threshold (composite mode); ≥ 1 never stops early.
    pub max_opacity: f32,
}

/// Where a voxel's premultiplied RGBA comes from.
trait Fetch {
    fn fetch(av: &AxisVolume, t: &[[f32; 4]], shade: &[[[f32; 4]; 2]], p: usize) -> [f32; 4];
}
struct Unshaded;
impl Fetch for Unshaded {
    #[inline(always)]
    fn fetch(av: &AxisVolume, t: &[[f32; 4]], _: &[[[f32; 4]; 2]], p: usize) -> [f32; 4] {
        t[av.class[p] as usize]
    }
}
struct Shaded;
impl Fetch for Shaded {
    #[inline(always)]
    fn fetch(av: &AxisVolume, t: &[[f32; 4]], shade: &[[[f32; 4]; 2]], p: usize) -> [f32; 4] {
        sample::shade(t[av.class[p] as usize], &shade[av.normal[p] as usize])
    }
}

/// Composites every slice of `cv` for factorisation `f` into a new intermediate image.
pub fn composite(
    cv: &ClassifiedVolume,
    f: &Factorization,
    p: &CompositeParams,
) -> IntermediateImage {
    let av = cv.axis(f.axis, p.mode);
    let shade: &[[[f32; 4]; 2]] = p.shade.map_or(&[], |s| &s.entries[..]);
    let shaded = p.mode == Mode::Composite && !shade.is_empty() && !av.normal.is_empty();
    let dc = if p.mode == Mode::Composite {
        p.depth_cue
    } else {
        None
    };
    let near = p.interp == Interp::Nearest;
    let mo = p.max_opacity;
    let t = &p.table.entries[..];
    let mut img = match (p.mode, near, shaded) {
        (Mode::Composite, false, false) => run::<Over, Unshaded, false>(av, f, t, shade, dc, mo),
        (Mode::Composite, true, false) => run::<Over, Unshaded, true>(av, f, t, shade, dc, mo),
        (Mode::Composite, false, true) => run::<Over, Shaded, false>(av, f, t, shade, dc, mo),
        (Mode::Composite, true, true) => run::<Over, Shaded, true>(av, f, t, shade, dc, mo),
        (Mode::Mip, false, _) => run::<Max, Unshaded, false>(av, f, t, shade, None, 2.0),
        (Mode::Mip, true, _) => run::<Max, Unshaded, true>(av, f, t, shade, None, 2.0),
        (Mode::Minip, false, _) => run::<Min, Unshaded, false>(av, f, t, shade, None, 2.0),
        (Mode::Minip, true, _) => run::<Min, Unshaded, true>(av, f, t, shade, None, 2.0),
        (Mode::Average, false, _) => run::<Mean, Unshaded, false>(av, f, t, shade, None, 2.0),
        (Mode::Average, true, _) => run::<Mean, Unshaded, true>(av, f, t, shade, None, 2.0),
    };
    if p.mode.is_intensity() {
        finish_intensity(cv, p.mode, &mut img);
    }
    img
}

fn finish_intensity(cv: &ClassifiedVolume, mode: Mode, img: &mut IntermediateImage) {
    for px in img.data.iter_mut() {
        *px = sample::finish_intensity(cv, mode, *px);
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
    let av = cv.axis(f.axis, mode);
    let t = &table.entries[..];
    let mut img = match (mode, interp) {
        (Mode::Mip, Interp::Bilinear) => run::<Max, Unshaded, false>(av, f, t, &[], None, 2.0),
        (Mode::Mip, Interp::Nearest) => run::<Max, Unshaded, true>(av, f, t, &[], None, 2.0),
        (Mode::Minip, Interp::Bilinear) => run::<Min, Unshaded, false>(av, f, t, &[], None, 2.0),
        (Mode::Minip, Interp::Nearest) => run::<Min, Unshaded, true>(av, f, t, &[], None, 2.0),
        (_, Interp::Bilinear) => run::<Mean, Unshaded, false>(av, f, t, &[], None, 2.0),
        (_, Interp::Nearest) => run::<Mean, Unshaded, true>(av, f, t, &[], None, 2.0),
    };
    for px in img.data.iter_mut() {
        *px = [sample::intensity_value(mode, *px), px[1], 0.0, 0.0];
    }
    img
}

#[inline(always)]
fn blend2(a: [f32; 4], b: [f32; 4], wa: f32, wb: f32, ca: f32, cb: f32) -> [f32; 4] {
    [
        a[0] * ca + b[0] * cb,
        a[1] * ca + b[1] * cb,
        a[2] * ca + b[2] * cb,
        a[3] * wa + b[3] * wb,
    ]
}

fn run<A: Accumulate, F: Fetch, const NEAREST: bool>(
    av: &AxisVolume,
    f: &Factorization,
    t: &[[f32; 4]],
    shade: &[[[f32; 4]; 2]],
    depth_cue: Option<DepthCue>,
    max_opacity: f32,
) -> IntermediateImage {
    let [w, h] = f.inter_size;
    let mut data = vec![A::init::<f32>(); w * h];
    let [ni, nj, _] = av.n;
    let early = A::EARLY && max_opacity < 1.0;
    let dcoef = f.depth_coefficients();
    let k0 = f.slice_order().next().unwrap_or(0) as f64;
    for k in f.slice_order() {
        let o = f.slice_offset(k);
        let (fi0, fj0) = (o[0].floor(), o[1].floor());
        let (fi, fj) = ((o[0] - fi0) as f32, (o[1] - fj0) as f32);
        let (ui0, vj0) = (fi0 as usize, fj0 as usize);
        // Fog factor of this slice relative to the front slice (colour only).
        let cf = depth_cue.map_or(1.0, |d| {
            (-d.density * dcoef[2] * (k as f64 - k0)).exp() as f32
        });
        // Pixel u = ui0 + a blends voxel a−1 (weight fi) and voxel a (weight 1−fi); in the
        // padded slice, voxel a−1 is at column a and voxel a at column a+1. Rows likewise.
        let wgt = [
            fj * fi,
            fj * (1.0 - fi),
            (1.0 - fj) * fi,
            (1.0 - fj) * (1.0 - fi),
        ];
        let cw = wgt.map(|x| x * cf);
        // Nearest: voxel a−1 when fi > 0.5 (round half up), else voxel a.
        let (ni_off, nj_off) = (usize::from(fi <= 0.5), usize::from(fj <= 0.5));
        let base = k * av.slice;
        for b in 0..=nj {
            let row = &mut data[(vj0 + b) * w + ui0..(vj0 + b) * w + ui0 + ni + 1];
            if NEAREST {
                let src = base + (b + nj_off) * av.row + ni_off;
                for (a, px) in row.iter_mut().enumerate() {
                    if early && px[3] >= max_opacity {
                        continue;
                    }
                    let v = F::fetch(av, t, shade, src + a);
                    A::add(px, [v[0] * cf, v[1] * cf, v[2] * cf, v[3]]);
                }
            } else {
                let r0 = base + b * av.row;
                let r1 = r0 + av.row;
                for (a, px) in row.iter_mut().enumerate() {
                    if early && px[3] >= max_opacity {
                        continue;
                    }
                    let top = blend2(
                        F::fetch(av, t, shade, r0 + a),
                        F::fetch(av, t, shade, r0 + a + 1),
                        wgt[0],
                        wgt[1],
                        cw[0],
                        cw[1],
                    );
                    let bot = blend2(
                        F::fetch(av, t, shade, r1 + a),
                        F::fetch(av, t, shade, r1 + a + 1),
                        wgt[2],
                        wgt[3],
                        cw[2],
                        cw[3],
                    );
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
    if let Some(d) = depth_cue {
        // Per-pixel part of the fog factor, front·exp(−ρ(du·u + dv·v + d0 + dk·k0)).
        let [du, dv, dk, d0] = dcoef;
        let step_u = (-d.density * du).exp();
        let mut row_f = d.front * (-d.density * (d0 + dk * k0)).exp();
        let step_v = (-d.density * dv).exp();
        for row in data.chunks_mut(w) {
            let mut fac = row_f;
            for px in row {
                let c = fac as f32;
                px[0] *= c;
                px[1] *= c;
                px[2] *= c;
                fac *= step_u;
            }
            row_f *= step_v;
        }
    }
    IntermediateImage {
        width: w,
        height: h,
        data,
    }
}
