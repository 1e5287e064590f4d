//! Per-sample operations shared by the slice compositor and the ray caster, so that both
//! classify, shade and accumulate identically: a voxel's premultiplied colour from the
//! per-view class table (and shading table), and the accumulation of samples along a ray for
//! each mode, in f32 or f64.

use std::ops::{Add, Div, Mul, Sub};

use crate::classify::{ClassifiedVolume, Mode};

/// The float types samples accumulate in.
pub trait Real:
    Copy
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Send
    + Sync
{
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// +∞.
    const INF: Self;
    /// From f32.
    fn of(x: f32) -> Self;
    /// To f32.
    fn to_f32(self) -> f32;
    /// Larger of two.
    fn maxr(self, o: Self) -> Self;
    /// Smaller of two.
    fn minr(self, o: Self) -> Self;
}

impl Real for f32 {
    const ZERO: f32 = 0.0;
    const ONE: f32 = 1.0;
    const INF: f32 = f32::INFINITY;
    #[inline(always)]
    fn of(x: f32) -> f32 {
        x
    }
    #[inline(always)]
    fn to_f32(self) -> f32 {
        self
    }
    #[inline(always)]
    fn maxr(self, o: f32) -> f32 {
        self.max(o)
    }
    #[inline(always)]
    fn minr(self, o: f32) -> f32 {
        self.min(o)
    }
}

impl Real for f64 {
    const ZERO: f64 = 0.0;
    const ONE: f64 = 1.0;
    const INF: f64 = f64::INFINITY;
    #[inline(always)]
    fn of(x: f32) -> f64 {
        x as f64
    }
    #[inline(always)]
    fn to_f32(self) -> f32 {
        self as f32
    }
    #[inline(always)]
    fn maxr(self, o: f64) -> f64 {
        self.max(o)
    }
    #[inline(always)]
    fn minr(self, o: f64) -> f64 {
        self.min(o)
    }
}

/// How one mode accumulates samples into a pixel. Composite samples are premultiplied RGBA;
/// intensity samples are `[value·w, w, 0, 0]` with `w` the weight of in-volume voxels.
pub trait Accumulate {
    /// True for modes that stop at an opacity threshold.
    const EARLY: bool;
    /// The empty pixel.
    fn init<R: Real>() -> [R; 4];
    /// Adds one sample behind what the pixel holds.
    fn add<R: Real>(px: &mut [R; 4], s: [R; 4]);
}

/// Front-to-back "over": `C += (1 − A)·c`, `A += (1 − A)·a`.
pub struct Over;
impl Accumulate for Over {
    const EARLY: bool = true;
    #[inline(always)]
    fn init<R: Real>() -> [R; 4] {
        [R::ZERO; 4]
    }
    #[inline(always)]
    fn add<R: Real>(px: &mut [R; 4], s: [R; 4]) {
        let t = R::ONE - px[3];
        px[0] = px[0] + t * s[0];
        px[1] = px[1] + t * s[1];
        px[2] = px[2] + t * s[2];
        px[3] = px[3] + t * s[3];
    }
}

// Intensity accumulators hold [value, coverage (largest in-volume weight), weight sum, value sum].

/// Maximum intensity.
pub struct Max;
impl Accumulate for Max {
    const EARLY: bool = false;
    #[inline(always)]
    fn init<R: Real>() -> [R; 4] {
        [R::ZERO - R::INF, R::ZERO, R::ZERO, R::ZERO]
    }
    #[inline(always)]
    fn add<R: Real>(px: &mut [R; 4], s: [R; 4]) {
        if s[1] > R::ZERO {
            px[0] = px[0].maxr(s[0] / s[1]);
            px[1] = px[1].maxr(s[1]);
        }
    }
}

/// Minimum intensity.
pub struct Min;
impl Accumulate for Min {
    const EARLY: bool = false;
    #[inline(always)]
    fn init<R: Real>() -> [R; 4] {
        [R::INF, R::ZERO, R::ZERO, R::ZERO]
    }
    #[inline(always)]
    fn add<R: Real>(px: &mut [R; 4], s: [R; 4]) {
        if s[1] > R::ZERO {
            px[0] = px[0].minr(s[0] / s[1]);
            px[1] = px[1].maxr(s[1]);
        }
    }
}

/// Mean intensity.
pub struct Mean;
impl Accumulate for Mean {
    const EARLY: bool = false;
    #[inline(always)]
    fn init<R: Real>() -> [R; 4] {
        [R::ZERO; 4]
    }
    #[inline(always)]
    fn add<R: Real>(px: &mut [R; 4], s: [R; 4]) {
        px[1] = px[1].maxr(s[1]);
        px[2] = px[2] + s[1];
        px[3] = px[3] + s[0];
    }
}

/// A voxel's premultiplied RGBA from its class entry `c` (`[α'r, α'g, α'b, α']`) and, when
/// shaded, its normal's shading entry `[D, S]`: `α'·(rgb ⊙ D + S)`.
#[inline(always)]
pub fn shade(c: [f32; 4], s: &[[f32; 4]; 2]) -> [f32; 4] {
    let [d, sp] = s;
    [
        c[0] * d[0] + c[3] * sp[0],
        c[1] * d[1] + c[3] * sp[1],
        c[2] * d[2] + c[3] * sp[2],
        c[3],
    ]
}

/// The projected scalar value of an intensity accumulator (NaN where nothing projects).
#[inline]
pub fn intensity_value<R: Real>(mode: Mode, px: [R; 4]) -> f32 {
    if px[1] <= R::ZERO {
        return f32::NAN;
    }
    match mode {
        Mode::Average => (px[3] / px[2]).to_f32(),
        _ => px[0].to_f32(),
    }
}

/// Turns an intensity accumulator into premultiplied RGBA: the colour transfer function at the
/// projected value, with opacity = the footprint coverage.
#[inline]
pub fn finish_intensity<R: Real>(cv: &ClassifiedVolume, mode: Mode, px: [R; 4]) -> [f32; 4] {
    let cov = px[1].to_f32().min(1.0);
    if cov <= 0.0 {
        return [0.0; 4];
    }
    let c = cv.intensity_color(intensity_value(mode, px) as f64);
    [c[0] * cov, c[1] * cov, c[2] * cov, cov]
}
