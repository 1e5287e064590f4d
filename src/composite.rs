//! The slice compositor: blends the sheared slices front to back into the intermediate
//! image (Lacroute & Levoy 1994, §4).
//!
//! Per slice, the integer offset and **one set of bilinear weights** come from the fractional
//! part of `shear · k + translation`; every intermediate pixel of that slice blends the same
//! four neighbouring voxels with those weights. The inner loop is generic over the mode and
//! the interpolation, so each combination is a separate monomorphised loop with no per-voxel
//! branch on settings.
//!
//! Compositing is front to back in f32: `C += (1 − A)·c`, `A += (1 − A)·a`, which allows early
//! ray termination and never lets A leave [0, 1] (each step adds a convex share of what is left).

use crate::classify::{AxisVolume, ClassifiedVolume, Mode, ViewTable};
use crate::factor::Factorization;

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

/// How one mode accumulates samples into a pixel.
trait Accumulate {
    const INIT: [f32; 4];
    /// True for modes that stop at an opacity threshold.
    const EARLY: bool;
    fn add(px: &mut [f32; 4], s: [f32; 4]);
}

struct Over;
impl Accumulate for Over {
    const INIT: [f32; 4] = [0.0; 4];
    const EARLY: bool = true;
    #[inline(always)]
    fn add(px: &mut [f32; 4], s: [f32; 4]) {
        let t = 1.0 - px[3];
        px[0] += t * s[0];
        px[1] += t * s[1];
        px[2] += t * s[2];
        px[3] += t * s[3];
    }
}

// Intensity modes: px = [value, coverage (max footprint weight), weight sum, value sum].
struct Max;
impl Accumulate for Max {
    const INIT: [f32; 4] = [f32::NEG_INFINITY, 0.0, 0.0, 0.0];
    const EARLY: bool = false;
    #[inline(always)]
    fn add(px: &mut [f32; 4], s: [f32; 4]) {
        if s[1] > 0.0 {
            px[0] = px[0].max(s[0] / s[1]);
            px[1] = px[1].max(s[1]);
        }
    }
}
struct Min;
impl Accumulate for Min {
    const INIT: [f32; 4] = [f32::INFINITY, 0.0, 0.0, 0.0];
    const EARLY: bool = false;
    #[inline(always)]
    fn add(px: &mut [f32; 4], s: [f32; 4]) {
        if s[1] > 0.0 {
            px[0] = px[0].min(s[0] / s[1]);
            px[1] = px[1].max(s[1]);
        }
    }
}
struct Mean;
impl Accumulate for Mean {
    const INIT: [f32; 4] = [0.0; 4];
    const EARLY: bool = false;
    #[inline(always)]
    fn add(px: &mut [f32; 4], s: [f32; 4]) {
        px[1] = px[1].max(s[1]);
        px[2] += s[1];
        px[3] += s[0];
    }
}

#[inline(always)]
fn lerp4(a: [f32; 4], b: [f32; 4], wa: f32, wb: f32) -> [f32; 4] {
    [
        a[0] * wa + b[0] * wb,
        a[1] * wa + b[1] * wb,
        a[2] * wa + b[2] * wb,
        a[3] * wa + b[3] * wb,
    ]
}

/// Composites every slice of `cv` for factorisation `f` into a new intermediate image.
/// `max_opacity` (composite mode) stops accumulating into a pixel once its opacity reaches
/// it; 1.0 or more never stops early.
pub fn composite(
    cv: &ClassifiedVolume,
    f: &Factorization,
    table: &ViewTable,
    mode: Mode,
    interp: Interp,
    max_opacity: f32,
) -> IntermediateImage {
    let av = cv.axis(f.axis);
    let mut img = match (mode, interp) {
        (Mode::Composite, Interp::Bilinear) => run::<Over, false>(av, f, table, max_opacity),
        (Mode::Composite, Interp::Nearest) => run::<Over, true>(av, f, table, max_opacity),
        (Mode::Mip, Interp::Bilinear) => run::<Max, false>(av, f, table, 2.0),
        (Mode::Mip, Interp::Nearest) => run::<Max, true>(av, f, table, 2.0),
        (Mode::Minip, Interp::Bilinear) => run::<Min, false>(av, f, table, 2.0),
        (Mode::Minip, Interp::Nearest) => run::<Min, true>(av, f, table, 2.0),
        (Mode::Average, Interp::Bilinear) => run::<Mean, false>(av, f, table, 2.0),
        (Mode::Average, Interp::Nearest) => run::<Mean, true>(av, f, table, 2.0),
    };
    if mode != Mode::Composite {
        finish_intensity(cv, mode, &mut img);
    }
    img
}

/// Turns intensity-mode accumulators into premultiplied RGBA: the colour transfer function at
/// the projected value, with opacity = the pixel's footprint coverage.
fn finish_intensity(cv: &ClassifiedVolume, mode: Mode, img: &mut IntermediateImage) {
    for px in img.data.iter_mut() {
        let cov = px[1].min(1.0);
        if cov <= 0.0 {
            *px = [0.0; 4];
            continue;
        }
        let v = match mode {
            Mode::Average => px[3] / px[2],
            _ => px[0],
        };
        let c = cv.intensity_color(v as f64);
        *px = [c[0] * cov, c[1] * cov, c[2] * cov, cov];
    }
}

/// The projected scalar values of an intensity-mode render (before colouring), for tests and
/// analysis: NaN where no voxel projects.
pub fn project_values(
    cv: &ClassifiedVolume,
    f: &Factorization,
    mode: Mode,
    interp: Interp,
) -> IntermediateImage {
    let table = cv.view_table(mode, f.sample_ratio);
    let av = cv.axis(f.axis);
    let mut img = match (mode, interp) {
        (Mode::Mip, Interp::Bilinear) => run::<Max, false>(av, f, &table, 2.0),
        (Mode::Mip, Interp::Nearest) => run::<Max, true>(av, f, &table, 2.0),
        (Mode::Minip, Interp::Bilinear) => run::<Min, false>(av, f, &table, 2.0),
        (Mode::Minip, Interp::Nearest) => run::<Min, true>(av, f, &table, 2.0),
        (_, Interp::Bilinear) => run::<Mean, false>(av, f, &table, 2.0),
        (_, Interp::Nearest) => run::<Mean, true>(av, f, &table, 2.0),
    };
    for px in img.data.iter_mut() {
        let v = if px[1] <= 0.0 {
            f32::NAN
        } else if matches!(mode, Mode::Mip | Mode::Minip) {
            px[0]
        } else {
            px[3] / px[2]
        };
        *px = [v, px[1], 0.0, 0.0];
    }
    img
}

fn run<A: Accumulate, const NEAREST: bool>(
    av: &AxisVolume,
    f: &Factorization,
    table: &ViewTable,
    max_opacity: f32,
) -> IntermediateImage {
    let [w, h] = f.inter_size;
    let mut data = vec![A::INIT; w * h];
    let t = &table.entries[..];
    let [ni, nj, _] = av.n;
    let early = A::EARLY && max_opacity < 1.0;
    for k in f.slice_order() {
        let o = f.slice_offset(k);
        let (fi0, fj0) = (o[0].floor(), o[1].floor());
        let (fi, fj) = ((o[0] - fi0) as f32, (o[1] - fj0) as f32);
        let (ui0, vj0) = (fi0 as usize, fj0 as usize);
        // Pixel u = ui0 + a blends voxel a−1 (weight fi) and voxel a (weight 1−fi); in the
        // padded slice, voxel a−1 is at column a and voxel a at column a+1. Rows likewise.
        let (w00, w01, w10, w11) = (
            fj * fi,
            fj * (1.0 - fi),
            (1.0 - fj) * fi,
            (1.0 - fj) * (1.0 - fi),
        );
        // Nearest: voxel a−1 when fi > 0.5 (round half up), else voxel a.
        let (ni_off, nj_off) = (usize::from(fi <= 0.5), usize::from(fj <= 0.5));
        let slice = &av.data[k * av.slice..(k + 1) * av.slice];
        for b in 0..=nj {
            let row = &mut data[(vj0 + b) * w + ui0..(vj0 + b) * w + ui0 + ni + 1];
            if NEAREST {
                let src = &slice[(b + nj_off) * av.row..(b + nj_off + 1) * av.row];
                for (a, px) in row.iter_mut().enumerate() {
                    if early && px[3] >= max_opacity {
                        continue;
                    }
                    A::add(px, t[src[a + ni_off] as usize]);
                }
            } else {
                let r0 = &slice[b * av.row..(b + 1) * av.row];
                let r1 = &slice[(b + 1) * av.row..(b + 2) * av.row];
                for (a, px) in row.iter_mut().enumerate() {
                    if early && px[3] >= max_opacity {
                        continue;
                    }
                    let top = lerp4(t[r0[a] as usize], t[r0[a + 1] as usize], w00, w01);
                    let bot = lerp4(t[r1[a] as usize], t[r1[a + 1] as usize], w10, w11);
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
    IntermediateImage {
        width: w,
        height: h,
        data,
    }
}
