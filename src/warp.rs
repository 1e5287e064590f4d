//! The warp: 2D affine resampling of the intermediate image into the final image
//! (Lacroute & Levoy 1994, §3), composited over a background colour.
//!
//! Each final pixel centre is mapped back through the inverse warp and the intermediate image
//! is sampled bilinearly there (zero outside it). Rows are warped in parallel; every pixel is
//! computed independently, so the result does not depend on the thread count.

use std::mem::MaybeUninit;

use glam::{DMat3, DVec3};
use rayon::prelude::*;

use crate::composite::{IntermediateImage, Pixels};
use crate::factor::Factorization;

/// A final image, row-major, row 0 at the top: by default premultiplied RGBA in [0, 1];
/// [`FinalPixel`] lists the other pixel types the warp writes directly.
#[derive(Clone, Debug, PartialEq)]
pub struct Image<P = [f32; 4]> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Pixels.
    pub data: Vec<P>,
}

impl<P: Copy> Image<P> {
    /// An image filled with one colour.
    pub fn filled(width: usize, height: usize, c: P) -> Self {
        Image {
            width,
            height,
            data: vec![c; width * height],
        }
    }
    /// Pixel (x, y).
    pub fn get(&self, x: usize, y: usize) -> P {
        self.data[y * self.width + x]
    }
}

impl Image {
    /// The image in pixels of type `P`, each converted as the warp converts it ([`warp_as`]).
    pub fn convert<P: FinalPixel>(&self) -> Image<P> {
        Image {
            width: self.width,
            height: self.height,
            data: self.data.iter().map(|&p| P::from_rgba(p)).collect(),
        }
    }
}

/// A pixel type the warp writes directly, converted from the premultiplied RGBA of the
/// final pixel (composited over the background, each channel clamped to [0, 1]) as the warp
/// makes it, so that no float image is written to be converted afterwards (a 1024² float
/// image is 16 MB; its 8-bit luminance, 1 MB).
///
/// `[f32; 4]` is the pixel itself; [`crate::output`] adds the 8-bit PNG pixels (`u8`
/// luminance, `[u8; 4]` straight RGBA).
pub trait FinalPixel: Copy + Send + Sync {
    /// The pixel for premultiplied RGBA `p`.
    fn from_rgba(p: [f32; 4]) -> Self;
}

impl FinalPixel for [f32; 4] {
    #[inline(always)]
    fn from_rgba(p: [f32; 4]) -> Self {
        p
    }
}

/// Bilinear sample of the intermediate image at (u, v), zero outside.
#[inline]
pub fn sample_bilinear(img: &IntermediateImage, u: f64, v: f64) -> [f32; 4] {
    let (u0, v0) = (u.floor(), v.floor());
    let (fu, fv) = ((u - u0) as f32, (v - v0) as f32);
    let (w, h) = (img.width as i64, img.height as i64);
    let (iu, iv) = (u0 as i64, v0 as i64);
    let mut out = [0.0f32; 4];
    for (dv, wv) in [(0i64, 1.0 - fv), (1, fv)] {
        let y = iv + dv;
        if wv == 0.0 || y < 0 || y >= h {
            continue;
        }
        for (du, wu) in [(0i64, 1.0 - fu), (1, fu)] {
            let x = iu + du;
            if wu == 0.0 || x < 0 || x >= w {
                continue;
            }
            let p = img.get(x as usize, y as usize);
            let wt = wu * wv;
            for c in 0..4 {
                out[c] += p[c] * wt;
            }
        }
    }
    out
}

/// Composites premultiplied pixel `p` over premultiplied `background`, clamping to [0, 1]
/// (depth cueing with a front factor above 1 can brighten colours past 1; VolPack clamps its
/// image the same way).
#[inline]
pub fn over(p: [f32; 4], background: [f32; 4]) -> [f32; 4] {
    let t = 1.0 - p[3];
    [
        (p[0] + t * background[0]).clamp(0.0, 1.0),
        (p[1] + t * background[1]).clamp(0.0, 1.0),
        (p[2] + t * background[2]).clamp(0.0, 1.0),
        (p[3] + t * background[3]).clamp(0.0, 1.0),
    ]
}

/// An intermediate pixel as the warp reads it: all lanes blended at once.
trait Tap: Copy {
    fn lerp(a: Self, b: Self, t: f32) -> Self;
    fn rgba(self) -> [f32; 4];

    /// The bilinear sample of taps `i`, `i + 1` (weight `fu`), `i + iw` and `i + iw + 1`:
    /// the two horizontal lerps, then the vertical one, as RGBA.
    ///
    /// # Safety
    /// `i + iw + 1 < d.len()`.
    #[inline(always)]
    unsafe fn bilerp(d: &[Self], i: usize, iw: usize, fu: f32, fv: f32) -> [f32; 4] {
        debug_assert!(i + iw + 1 < d.len());
        // SAFETY: the caller's bound covers all four taps.
        let (a, b, c, e) = unsafe {
            (
                *d.get_unchecked(i),
                *d.get_unchecked(i + 1),
                *d.get_unchecked(i + iw),
                *d.get_unchecked(i + iw + 1),
            )
        };
        Self::lerp(Self::lerp(a, b, fu), Self::lerp(c, e, fu), fv).rgba()
    }
}

impl Tap for [f32; 4] {
    #[inline(always)]
    fn lerp(a: Self, b: Self, t: f32) -> Self {
        std::array::from_fn(|c| a[c] + (b[c] - a[c]) * t)
    }
    #[inline(always)]
    fn rgba(self) -> [f32; 4] {
        self
    }
}

/// Grey and opacity.
impl Tap for [f32; 2] {
    #[inline(always)]
    fn lerp(a: Self, b: Self, t: f32) -> Self {
        [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]
    }
    #[inline(always)]
    fn rgba(self) -> [f32; 4] {
        [self[0], self[0], self[0], self[1]]
    }

    /// Each row's two taps read as one 4-lane value and both rows' horizontal lerps done as
    /// one 4-lane lerp: the same operations per channel as the generic sample, in the same
    /// order, so the same bits.
    #[inline(always)]
    unsafe fn bilerp(d: &[Self], i: usize, iw: usize, fu: f32, fv: f32) -> [f32; 4] {
        debug_assert!(i + iw + 1 < d.len());
        // SAFETY: taps i, i + 1 and i + iw, i + iw + 1 are in bounds (the caller's bound), and
        // each pair is adjacent in memory; `[f32; 4]` has the alignment of `[f32; 2]`.
        let (r0, r1) = unsafe {
            (
                d.as_ptr().add(i).cast::<[f32; 4]>().read(),
                d.as_ptr().add(i + iw).cast::<[f32; 4]>().read(),
            )
        };
        let a = [r0[0], r0[1], r1[0], r1[1]];
        let b = [r0[2], r0[3], r1[2], r1[3]];
        let h: [f32; 4] = std::array::from_fn(|c| a[c] + (b[c] - a[c]) * fu);
        let p = [h[0] + (h[2] - h[0]) * fv, h[1] + (h[3] - h[1]) * fv];
        [p[0], p[0], p[0], p[1]]
    }
}

/// One in 32.32 fixed point.
const FIX_ONE: f64 = 4_294_967_296.0;

/// The pixels `x` in `0..n` whose fixed-point coordinate `c0 + x·d` has its integer part in
/// `0..last` (`last` = image size − 1: both taps of the pixel's bilinear sample inside), as a
/// half-open range (empty when `lo >= hi`). The coordinate is linear in `x`, so the set is an
/// interval.
fn interior_range(n: usize, c0: i64, d: i64, last: i64) -> (usize, usize) {
    // 0 <= c0 + x·d <= (last << 32) − 1, solved for x in exact integer arithmetic.
    let (c0, d, top) = (c0 as i128, d as i128, ((last as i128) << 32) - 1);
    let n = n as i128;
    if top < 0 {
        return (0, 0);
    }
    let floor = |a: i128, e: i128| a.div_euclid(e);
    let ceil = |a: i128, e: i128| -(-a).div_euclid(e);
    let (lo, hi) = if d == 0 {
        if (0..=top).contains(&c0) {
            (0, n)
        } else {
            (0, 0)
        }
    } else if d > 0 {
        (ceil(-c0, d), floor(top - c0, d) + 1)
    } else {
        (ceil(c0 - top, -d), floor(c0, -d) + 1)
    };
    let (lo, hi) = (lo.clamp(0, n), hi.clamp(0, n));
    (lo as usize, hi.max(lo) as usize)
}

/// Warps the pixels of `out`, the first at fixed-point intermediate position `(uf, vf)`, each
/// next one `step` further. The pixels whose four taps all lie inside the image (an interval
/// of the row, [`interior_range`]) take the fast path with no per-pixel test, blending all
/// channels at once; the few at the row's ends sample with [`sample_bilinear`].
#[inline(always)]
fn warp_row<T: Tap, O: FinalPixel>(
    inter: &IntermediateImage,
    d: &[T],
    out: &mut [MaybeUninit<O>],
    (uf, vf): (i64, i64),
    (duf, dvf): (i64, i64),
    bg: [f32; 4],
) {
    let (w1, h1) = (inter.width as i64 - 1, inter.height as i64 - 1);
    let iw = inter.width;
    assert!(d.len() >= inter.width * inter.height);
    let n = out.len();
    let (ua, ub) = interior_range(n, uf, duf, w1);
    let (va, vb) = interior_range(n, vf, dvf, h1);
    let (xa, xb) = (ua.max(va), ub.min(vb).max(ua.max(va)));
    let at = |x: usize| (uf + x as i64 * duf, vf + x as i64 * dvf);
    let edge = |o: &mut MaybeUninit<O>, x: usize| {
        let (u, v) = at(x);
        o.write(O::from_rgba(over(
            sample_bilinear(inter, u as f64 / FIX_ONE, v as f64 / FIX_ONE),
            bg,
        )));
    };
    let (head, rest) = out.split_at_mut(xa);
    let (body, tail) = rest.split_at_mut(xb - xa);
    for (x, o) in head.iter_mut().enumerate() {
        edge(o, x);
    }
    for (x, o) in tail.iter_mut().enumerate() {
        edge(o, xb + x);
    }
    const SCALE: f32 = 1.0 / 4_294_967_296.0;
    let clamp = |x: f32| x.clamp(0.0, 1.0);
    let (mut uf, mut vf) = at(xa);
    for o in body.iter_mut() {
        let (ui, vi) = ((uf >> 32) as usize, (vf >> 32) as usize);
        debug_assert!(ui + 1 < inter.width && vi + 1 < inter.height);
        let fu = (uf as u32) as f32 * SCALE;
        let fv = (vf as u32) as f32 * SCALE;
        let i = vi * iw + ui;
        // SAFETY: `interior_range` keeps every pixel of `body` at 0 <= ui < width − 1 and
        // 0 <= vi < height − 1, so i + iw + 1 <= (vi + 1)·iw + ui + 1 < width·height <= d.len()
        // (asserted above).
        let p = unsafe { T::bilerp(d, i, iw, fu, fv) };
        let t = 1.0 - p[3];
        o.write(O::from_rgba([
            clamp(p[0] + t * bg[0]),
            clamp(p[1] + t * bg[1]),
            clamp(p[2] + t * bg[2]),
            clamp(p[3] + t * bg[3]),
        ]));
        uf += duf;
        vf += dvf;
    }
}

/// Warps `inter` into a `width × height` image and composites it over `background`
/// (premultiplied RGBA). When the warp is the identity (an axis-aligned view at one pixel per
/// voxel) this is a copy.
pub fn warp(
    inter: &IntermediateImage,
    f: &Factorization,
    width: usize,
    height: usize,
    background: [f32; 4],
) -> Image {
    warp_with(inter, &f.warp, width, height, background)
}

/// [`warp`] with the warp given as a matrix from intermediate (u, v, 1) to final (x, y, 1),
/// e.g. [`Factorization::supersampled_warp`].
pub fn warp_with(
    inter: &IntermediateImage,
    m: &DMat3,
    width: usize,
    height: usize,
    background: [f32; 4],
) -> Image {
    warp_as(inter, m, width, height, background)
}

/// [`warp_with`] into pixels of type `P`: each final pixel converted as it is made.
pub fn warp_as<P: FinalPixel>(
    inter: &IntermediateImage,
    m: &DMat3,
    width: usize,
    height: usize,
    background: [f32; 4],
) -> Image<P> {
    warp_by(inter, m, (width, height), background, crate::cpu::avx2())
}

/// Warps `inter` by the projective map `m` from intermediate (u, v, 1) to homogeneous final
/// (x·w, y·w, w) (a perspective view's warp) into a `width × height` image over `background`:
/// each pixel's intermediate position by the inverse map and a division, then a bilinear
/// sample (zero outside the intermediate image).
pub fn warp_projective<P: FinalPixel>(
    inter: &IntermediateImage,
    m: &DMat3,
    (width, height): (usize, usize),
    background: [f32; 4],
) -> Image<P> {
    match &inter.pixels {
        Pixels::Rgba(d) => projective_rows(inter, d, m, (width, height), background),
        Pixels::Grey(d) => projective_rows(inter, d, m, (width, height), background),
    }
}

/// The real `x` where `a + b·x > 0`, as an interval `(lo, hi)` (empty when `lo >= hi`; also
/// when `a` or `b` is NaN).
fn positive_where(a: f64, b: f64) -> (f64, f64) {
    if b > 0.0 {
        (-a / b, f64::INFINITY)
    } else if b < 0.0 {
        (f64::NEG_INFINITY, -a / b)
    } else if a > 0.0 {
        (f64::NEG_INFINITY, f64::INFINITY)
    } else {
        (0.0, 0.0)
    }
}

/// The pixels `x` in `0..n` of a row whose homogeneous position `p + x·d` has w > 0 and u,
/// v strictly inside `(lo_u, hi_u) × (lo_v, hi_v)`, widened (`grow` > 0) or narrowed
/// (`grow` < 0) by `|grow|` pixels at each end, as a half-open range. Along a row u and v are
/// ratios of linear functions of x with a positive denominator, so each bound is a linear
/// inequality and the set an interval; the pixel margin absorbs the rounding of the bounds.
fn row_range(
    p: DVec3,
    d: DVec3,
    [lo_u, hi_u, lo_v, hi_v]: [f64; 4],
    n: usize,
    grow: f64,
) -> (usize, usize) {
    let mut lo = f64::NEG_INFINITY;
    let mut hi = f64::INFINITY;
    for (a, b) in [
        (p.z, d.z),
        (p.x - lo_u * p.z, d.x - lo_u * d.z),
        (hi_u * p.z - p.x, hi_u * d.z - d.x),
        (p.y - lo_v * p.z, d.y - lo_v * d.z),
        (hi_v * p.z - p.y, hi_v * d.z - d.y),
    ] {
        let (l, h) = positive_where(a, b);
        if l.is_nan() || h.is_nan() || l >= h {
            return (0, 0);
        }
        lo = lo.max(l);
        hi = hi.min(h);
    }
    let (lo, hi) = (lo - grow, hi + grow);
    if lo.is_nan() || hi.is_nan() || lo >= hi {
        return (0, 0);
    }
    let n = n as f64;
    let a = lo.floor().clamp(-1.0, n) + 1.0;
    let b = hi.ceil().clamp(0.0, n);
    (a as usize, (b as usize).max(a as usize))
}

/// [`warp_projective`] over the intermediate pixels `d`. Per row, the pixels whose sample can
/// touch the intermediate image form an interval, and within it those whose four taps all
/// lie inside (with a pixel's margin) a narrower one ([`row_range`]): outside the first every
/// pixel is the background; the second blends without bounds tests, its position a division
/// of the row's linearly stepping numerators by its denominator; the few pixels between pass
/// the exact tests and [`sample_bilinear`].
fn projective_rows<T: Tap + Sync, P: FinalPixel>(
    inter: &IntermediateImage,
    d: &[T],
    m: &DMat3,
    (width, height): (usize, usize),
    background: [f32; 4],
) -> Image<P> {
    let inv = m.inverse();
    let (iw, ih) = (inter.width, inter.height);
    assert!(d.len() >= iw * ih);
    let (wl, hl) = (iw as f64 - 1.0, ih as f64 - 1.0);
    let mut data = vec![P::from_rgba(background); width * height];
    let step = inv.x_axis;
    let avx2 = crate::cpu::avx2();
    data.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        let p0 = inv * DVec3::new(0.0, y as f64, 1.0);
        let (ta, tb) = row_range(p0, step, [-1.0, iw as f64, -1.0, ih as f64], width, 1.0);
        // (An image 2¹⁹ pixels wide or high, beyond [`fixed`]'s range, takes the exact path.)
        let (xa, xb) = if iw >= 2 && ih >= 2 && iw.max(ih) < 1 << 19 {
            let (a, b) = row_range(p0, step, [0.0, wl, 0.0, hl], width, -1.0);
            let a = a.clamp(ta, tb);
            (a, b.clamp(a, tb))
        } else {
            (ta, ta)
        };
        let edge = |o: &mut P, x: usize| {
            let q = p0 + step * x as f64;
            // w ≤ 0 (or NaN): behind the eye (never the volume, which is all in front of it).
            if q.z.is_nan() || q.z <= 0.0 {
                return;
            }
            let (u, v) = (q.x / q.z, q.y / q.z);
            if u > -1.0 && v > -1.0 && u < iw as f64 && v < ih as f64 {
                *o = P::from_rgba(over(sample_bilinear(inter, u, v), background));
            }
        };
        for x in (ta..xa).chain(xb..tb) {
            edge(&mut row[x], x);
        }
        let body = &mut row[xa..xb];
        let start = p0 + step * xa as f64;
        #[cfg(target_arch = "x86_64")]
        if avx2 {
            // SAFETY: `avx2` is set only where the CPU has AVX2, BMI1 and BMI2.
            return unsafe { projective_body_avx2(d, (iw, ih), body, start, step, background) };
        }
        projective_body(d, (iw, ih), body, start, step, background)
    });
    Image {
        width,
        height,
        data,
    }
}

/// The interior pixels of a projective warp's row, the first at homogeneous position `p`, each
/// next one `step` further: one division a pixel, then the bilinear sample without bounds
/// tests. The tap indices are clamped into the image, so memory is safe whatever the
/// rounding at the interval's ends (whose pixels [`row_range`]'s margin keeps a pixel inside).
#[inline(always)]
fn projective_body<T: Tap, P: FinalPixel>(
    d: &[T],
    (iw, ih): (usize, usize),
    out: &mut [P],
    p: DVec3,
    step: DVec3,
    bg: [f32; 4],
) {
    if out.is_empty() {
        return;
    }
    assert!(iw >= 2 && ih >= 2 && d.len() >= iw * ih);
    let last = iw * ih - iw - 2;
    const SCALE: f32 = 1.0 / 16_777_216.0;
    for (k, o) in out.iter_mut().enumerate() {
        let x = k as i32 as f64;
        let r = 1.0 / (p.z + step.z * x);
        let (uf, vf) = (fixed((p.x + step.x * x) * r), fixed((p.y + step.y * x) * r));
        let (ui, vi) = (uf >> 32, vf >> 32);
        // The fraction's top 24 bits (all an f32 holds), through i32: one conversion
        // instruction, where u32 to f32 takes several.
        let frac = |f: i64| ((f as u32) >> 8) as i32 as f32 * SCALE;
        let (fu, fv) = (frac(uf), frac(vf));
        // Clamped once, on the index: the interval's margin keeps every pixel's taps inside,
        // and the clamp keeps memory safe whatever the rounding (a negative index wraps to
        // a huge one and is clamped too).
        let i = ((vi * iw as i64 + ui) as usize).min(last);
        // SAFETY: i <= last = iw·ih − iw − 2, so i + iw + 1 < iw·ih <= d.len() (asserted above).
        let px = unsafe { T::bilerp(d, i, iw, fu, fv) };
        *o = P::from_rgba(over(px, bg));
    }
}

/// `x` in 32.32 fixed point (rounded to the nearest 2⁻³²) for |x| < 2¹⁹, by the bits of
/// `x + 1.5·2²⁰` (whose last mantissa bit is worth 2⁻³²): integer operations only, where a
/// float-to-integer conversion would cost a range and NaN test per coordinate. Outside that
/// range the result is meaningless (its users clamp it).
#[inline(always)]
fn fixed(x: f64) -> i64 {
    const MAGIC: f64 = 1.5 * 1_048_576.0;
    (x + MAGIC).to_bits() as i64 - MAGIC.to_bits() as i64
}

/// [`projective_body`] compiled for AVX2 (with BMI1 and BMI2), as [`pixels_row_avx2`].
///
/// # Safety
/// The CPU has AVX2, BMI1 and BMI2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi1,bmi2")]
unsafe fn projective_body_avx2<T: Tap, P: FinalPixel>(
    d: &[T],
    size: (usize, usize),
    out: &mut [P],
    p: DVec3,
    step: DVec3,
    bg: [f32; 4],
) {
    projective_body(d, size, out, p, step, bg)
}

/// [`warp_as`], its rows by the loop compiled for AVX2 when `avx2` (only where the CPU has
/// it, [`crate::cpu::avx2`]).
fn warp_by<P: FinalPixel>(
    inter: &IntermediateImage,
    m: &DMat3,
    (width, height): (usize, usize),
    background: [f32; 4],
    avx2: bool,
) -> Image<P> {
    debug_assert!(!avx2 || crate::cpu::avx2());
    let over = |p: [f32; 4]| P::from_rgba(over(p, background));
    let n = width * height;
    // The image is written once, pixel by pixel: left uninitialised rather than zeroed first
    // (zeroing a 1024² RGBA image costs a sixth of the warp).
    let mut data: Vec<P> = Vec::with_capacity(n);
    let out = &mut data.spare_capacity_mut()[..n];
    if crate::factor::is_identity(m) {
        // Intermediate pixel (x, y) is final pixel (x, y): copy the overlap, background
        // elsewhere.
        out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
            for (x, o) in row.iter_mut().enumerate() {
                let p = if x < inter.width && y < inter.height {
                    inter.get(x, y)
                } else {
                    [0.0; 4]
                };
                o.write(over(p));
            }
        });
        // SAFETY: the loop above wrote every one of the first n elements.
        unsafe { data.set_len(n) };
        return Image {
            width,
            height,
            data,
        };
    }
    let inv = m.inverse();
    let (du, dv) = (inv.x_axis.x, inv.x_axis.y);
    // Outside the content box every intermediate pixel is zero.
    let [ulo, uhi, vlo, vhi] = inter.bounds.map(|x| x as f64);
    out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        let p = inv * DVec3::new(0.0, y as f64, 1.0);
        let (u0, v0) = (p.x, p.y);
        // Pixels whose sample (u, v) can touch the content: lo − 1 < u < hi, and the same for
        // v (a pixel's margin either side; outside it the bilinear sample is exactly zero).
        let (mut lo, mut hi) = (0.0f64, width as f64 - 1.0);
        for (o, d, a, b) in [(u0, du, ulo, uhi), (v0, dv, vlo, vhi)] {
            if d.abs() < 1e-300 {
                if o <= a - 1.0 || o >= b {
                    hi = -1.0;
                }
                continue;
            }
            let (t0, t1) = ((a - 1.0 - o) / d, (b - o) / d);
            lo = lo.max(t0.min(t1) - 1.0);
            hi = hi.min(t0.max(t1) + 1.0);
        }
        let bg = P::from_rgba(background);
        if hi < lo {
            fill(row, bg);
            return;
        }
        let (xa, xb) = (
            lo.ceil().max(0.0) as usize,
            (hi.floor() as usize).min(width - 1),
        );
        fill(&mut row[..xa], bg);
        fill(&mut row[xb + 1..], bg);
        // 32.32 fixed-point coordinates: one integer add per pixel, and the integer and
        // fractional parts without float-to-int conversions.
        let fix = |x: f64| (x * FIX_ONE).round() as i64;
        let uf = fix(u0 + xa as f64 * du);
        let vf = fix(v0 + xa as f64 * dv);
        let step = (fix(du), fix(dv));
        let out = &mut row[xa..=xb];
        #[cfg(target_arch = "x86_64")]
        if avx2 {
            // SAFETY: `avx2` is set only where the CPU has AVX2, BMI1 and BMI2.
            return unsafe { pixels_row_avx2(inter, out, (uf, vf), step, background) };
        }
        pixels_row(inter, out, (uf, vf), step, background)
    });
    // SAFETY: every row above wrote all its pixels: the background before `xa` and after `xb`
    // (or the whole row) and `warp_row` every pixel from `xa` to `xb`.
    unsafe { data.set_len(n) };
    Image {
        width,
        height,
        data,
    }
}

/// [`warp_row`] for the intermediate image's pixel type.
#[inline(always)]
fn pixels_row<O: FinalPixel>(
    inter: &IntermediateImage,
    out: &mut [MaybeUninit<O>],
    start: (i64, i64),
    step: (i64, i64),
    bg: [f32; 4],
) {
    match &inter.pixels {
        Pixels::Rgba(d) => warp_row(inter, d, out, start, step, bg),
        Pixels::Grey(d) => warp_row(inter, d, out, start, step, bg),
    }
}

/// [`pixels_row`] compiled for AVX2 (with BMI1 and BMI2): the same operations in the same
/// order, the compiler's vectorised taps gathered in fewer instructions ([`crate::cpu`]).
///
/// # Safety
/// The CPU has AVX2, BMI1 and BMI2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi1,bmi2")]
unsafe fn pixels_row_avx2<O: FinalPixel>(
    inter: &IntermediateImage,
    out: &mut [MaybeUninit<O>],
    start: (i64, i64),
    step: (i64, i64),
    bg: [f32; 4],
) {
    pixels_row(inter, out, start, step, bg)
}

fn fill<P: Copy>(row: &mut [MaybeUninit<P>], v: P) {
    for o in row {
        o.write(v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_interior_range_is_exactly_the_pixels_with_both_taps_inside() {
        let one = 1i64 << 32;
        let mut checked = 0;
        for last in [0i64, 1, 2, 7] {
            for n in [0usize, 1, 5, 40] {
                for c0 in [
                    -3 * one - 5,
                    -one,
                    -1,
                    0,
                    1,
                    one / 3,
                    2 * one - 1,
                    7 * one + 9,
                ] {
                    for d in [-one - 7, -one / 2, -1, 0, 1, one / 5, one, 3 * one + 1] {
                        let (lo, hi) = interior_range(n, c0, d, last);
                        for x in 0..n {
                            let c = c0 + x as i64 * d;
                            let inside = (0..last).contains(&(c >> 32));
                            assert_eq!(
                                inside,
                                (lo..hi).contains(&x),
                                "n {n} c0 {c0} d {d} last {last} x {x}: range {lo}..{hi}"
                            );
                            checked += usize::from(inside);
                        }
                    }
                }
            }
        }
        assert!(checked > 1000, "too few interior pixels: {checked}");
    }

    /// A `w × h` intermediate image of fixed pseudo-random premultiplied pixels (opacity at
    /// least the colour) from `seed`, as RGBA and as grey and opacity.
    fn test_images(seed: u32, w: usize, h: usize) -> [IntermediateImage; 2] {
        let mut s = seed;
        let mut rnd = || {
            s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (s >> 8) as f32 / (1u32 << 24) as f32
        };
        let rgba: Vec<[f32; 4]> = (0..w * h)
            .map(|_| {
                let a = rnd();
                [a * rnd(), a * rnd(), a * rnd(), a]
            })
            .collect();
        let grey: Vec<[f32; 2]> = rgba.iter().map(|p| [p[0], p[3]]).collect();
        [Pixels::Rgba(rgba), Pixels::Grey(grey)].map(|pixels| IntermediateImage {
            width: w,
            height: h,
            pixels,
            bounds: [0, w, 0, h],
            sampling: (1, 0),
        })
    }

    /// Asserts that every pixel of `img` is `want(x, y)` to 1e-5 in every channel; how many
    /// are not the background `bg`.
    fn check_pixels(img: &Image, bg: [f32; 4], want: impl Fn(usize, usize) -> [f32; 4]) -> usize {
        let mut covered = 0;
        for y in 0..img.height {
            for x in 0..img.width {
                let (got, want) = (img.get(x, y), want(x, y));
                for ch in 0..4 {
                    assert!(
                        (got[ch] - want[ch]).abs() < 1e-5,
                        "pixel ({x}, {y}) channel {ch}: {got:?} vs {want:?}"
                    );
                }
                covered += usize::from(want != bg);
            }
        }
        covered
    }

    /// Every pixel of the warp, interior run or row end, is the bilinear sample at the inverse
    /// warp of its centre composited over the background.
    #[test]
    fn every_warped_pixel_is_the_bilinear_sample_over_the_background() {
        let bg = [0.1, 0.2, 0.3, 1.0];
        let mut compared = 0;
        for inter in test_images(12345, 23, 17) {
            for (ang, scale, tx, ty) in [
                (0.3f64, 1.0, 2.5, -1.25),
                (-1.1, 1.7, 10.0, 12.0),
                (2.0, 0.6, 20.0, 15.0),
                (0.0, 1.0, 0.5, 0.0),
            ] {
                let (c, sn) = (ang.cos() * scale, ang.sin() * scale);
                let m = DMat3::from_cols(
                    DVec3::new(c, sn, 0.0),
                    DVec3::new(-sn, c, 0.0),
                    DVec3::new(tx, ty, 1.0),
                );
                let img = warp_with(&inter, &m, 40, 36, bg);
                let inv = m.inverse();
                compared += check_pixels(&img, bg, |x, y| {
                    let p = inv * DVec3::new(x as f64, y as f64, 1.0);
                    over(sample_bilinear(&inter, p.x, p.y), bg)
                });
            }
        }
        assert!(compared > 2000, "too few covered pixels: {compared}");
    }

    /// Every pixel of a projective warp (interior run, row ends, beyond the horizon) is the
    /// bilinear sample at the inverse map of its centre composited over the background, to
    /// the rounding of its 24-bit weights.
    #[test]
    fn every_projectively_warped_pixel_is_the_bilinear_sample_over_the_background() {
        let bg = [0.1, 0.2, 0.3, 1.0];
        let (mut compared, behind) = (0, std::cell::Cell::new(0));
        for inter in test_images(777, 23, 17) {
            // The inverse map, final to intermediate: (angle, scale, translation, the w
            // row's x and y terms).
            for (ang, scale, tx, ty, g, e) in [
                (0.3f64, 1.0, 2.5, -1.25, 0.01, -0.02),
                (-1.1, 0.6, 10.0, 12.0, -0.01, 0.015),
                (2.0, 1.7, 20.0, 15.0, 0.0, 0.02),
                (0.0, 0.5, 0.5, 0.0, 0.002, 0.0),
                // w ≤ 0 (behind the eye) for x > 30.
                (0.2, 0.8, 3.0, 2.0, -1.0 / 30.0, 0.0),
            ] {
                let (c, sn) = (ang.cos() * scale, ang.sin() * scale);
                let inv = DMat3::from_cols(
                    DVec3::new(c, sn, g),
                    DVec3::new(-sn, c, e),
                    DVec3::new(tx, ty, 1.0),
                );
                let img: Image = warp_projective(&inter, &inv.inverse(), (40, 36), bg);
                compared += check_pixels(&img, bg, |x, y| {
                    let q = inv * DVec3::new(x as f64, y as f64, 1.0);
                    if q.z > 0.0 {
                        over(sample_bilinear(&inter, q.x / q.z, q.y / q.z), bg)
                    } else {
                        behind.set(behind.get() + 1);
                        bg
                    }
                });
            }
        }
        assert!(compared > 2000, "too few covered pixels: {compared}");
        assert!(behind.get() > 0, "no pixel beyond the horizon");
    }

    /// The rows warped by the loop compiled for AVX2 have the baseline's bits, for RGBA and
    /// grey intermediate images, into float and 8-bit pixels (skipped without AVX2).
    #[test]
    fn the_avx2_rows_warp_the_bits_of_the_baseline_ones() {
        if !crate::cpu::avx2() {
            eprintln!("no AVX2 here: nothing to compare");
            return;
        }
        let (w, h) = (37usize, 29usize);
        let grey: Vec<[f32; 2]> = (0..w * h)
            .map(|i| {
                let a = ((i * 37 % 101) as f32 / 100.0).min(1.0);
                [a * ((i * 53 % 97) as f32 / 96.0), a]
            })
            .collect();
        let rgba: Vec<[f32; 4]> = grey
            .iter()
            .enumerate()
            .map(|(i, &[g, a])| [g, g * ((i % 7) as f32 / 7.0), a * 0.3, a])
            .collect();
        let img = |pixels| IntermediateImage {
            width: w,
            height: h,
            pixels,
            bounds: [2, w - 3, 1, h - 2],
            sampling: (1, 0),
        };
        let mut compared = 0;
        for inter in [img(Pixels::Grey(grey)), img(Pixels::Rgba(rgba))] {
            for (ang, scale) in [(0.4f64, 1.9), (-2.2, 0.7), (1.0, 3.1)] {
                let (c, sn) = (ang.cos() * scale, ang.sin() * scale);
                let m = DMat3::from_cols(
                    DVec3::new(c, sn, 0.0),
                    DVec3::new(-sn, c, 0.0),
                    DVec3::new(40.0, 35.0, 1.0),
                );
                let bg = [0.1, 0.25, 0.2, 1.0];
                let size = (90, 80);
                let a: Image = warp_by(&inter, &m, size, bg, false);
                let b: Image = warp_by(&inter, &m, size, bg, true);
                let bits = |i: &Image| -> Vec<u32> {
                    i.data.iter().flatten().map(|x| x.to_bits()).collect()
                };
                assert!(bits(&a) == bits(&b), "float pixels differ ({ang}, {scale})");
                let (a8, b8): (Image<u8>, Image<u8>) = (
                    warp_by(&inter, &m, size, bg, false),
                    warp_by(&inter, &m, size, bg, true),
                );
                assert!(a8.data == b8.data, "8-bit pixels differ ({ang}, {scale})");
                compared += a.data.iter().filter(|p| **p != bg).count();
            }
        }
        assert!(compared > 5_000, "{compared}");
    }

    /// The grey warp (both rows' taps blended as one 4-lane lerp) gives the bits of the RGBA
    /// warp of the same grey image.
    #[test]
    fn the_grey_warp_has_the_bits_of_the_rgba_warp() {
        let (w, h) = (19usize, 13usize);
        let grey: Vec<[f32; 2]> = (0..w * h)
            .map(|i| {
                let a = ((i * 37 % 101) as f32 / 100.0).min(1.0);
                [a * ((i * 53 % 97) as f32 / 96.0), a]
            })
            .collect();
        let rgba: Vec<[f32; 4]> = grey.iter().map(|&[g, a]| [g, g, g, a]).collect();
        let img = |pixels| IntermediateImage {
            width: w,
            height: h,
            pixels,
            bounds: [0, w, 0, h],
            sampling: (1, 0),
        };
        let (g, c) = (img(Pixels::Grey(grey)), img(Pixels::Rgba(rgba)));
        let m = DMat3::from_cols(
            DVec3::new(1.3, 0.4, 0.0),
            DVec3::new(-0.5, 1.1, 0.0),
            DVec3::new(3.2, 1.7, 1.0),
        );
        let bg = [0.2, 0.2, 0.2, 1.0];
        let (a, b) = (warp_with(&g, &m, 33, 29, bg), warp_with(&c, &m, 33, 29, bg));
        let bits =
            |i: &Image| -> Vec<u32> { i.data.iter().flatten().map(|x| x.to_bits()).collect() };
        assert!(bits(&a) == bits(&b), "grey and RGBA warps differ");
        assert!(a.data.iter().filter(|p| **p != bg).count() > 200);
    }
}
