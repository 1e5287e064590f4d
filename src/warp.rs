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

/// A final image: premultiplied RGBA in [0, 1], row-major, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Pixels, premultiplied RGBA.
    pub data: Vec<[f32; 4]>,
}

impl Image {
    /// An image filled with one colour.
    pub fn filled(width: usize, height: usize, c: [f32; 4]) -> Self {
        Image {
            width,
            height,
            data: vec![c; width * height],
        }
    }
    /// Pixel (x, y).
    pub fn get(&self, x: usize, y: usize) -> [f32; 4] {
        self.data[y * self.width + x]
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
}

/// One in 32.32 fixed point.
const FIX_ONE: f64 = 4_294_967_296.0;

/// Warps the pixels of `out`, the first at fixed-point intermediate position `(uf, vf)`, each
/// next one `step` further. Interior samples (all four taps inside the image) take the fast
/// path, blending all four channels at once.
#[inline(always)]
fn warp_row<T: Tap>(
    inter: &IntermediateImage,
    d: &[T],
    out: &mut [MaybeUninit<[f32; 4]>],
    (mut uf, mut vf): (i64, i64),
    (duf, dvf): (i64, i64),
    bg: [f32; 4],
) {
    let (w1, h1) = (inter.width as i64 - 1, inter.height as i64 - 1);
    let iw = inter.width;
    const SCALE: f32 = 1.0 / 4_294_967_296.0;
    let clamp = |x: f32| x.clamp(0.0, 1.0);
    for o in out.iter_mut() {
        let (ui, vi) = (uf >> 32, vf >> 32);
        if ui >= 0 && vi >= 0 && ui < w1 && vi < h1 {
            let fu = (uf as u32) as f32 * SCALE;
            let fv = (vf as u32) as f32 * SCALE;
            let i = vi as usize * iw + ui as usize;
            let (a, b) = (d[i], d[i + 1]);
            let (c, e) = (d[i + iw], d[i + iw + 1]);
            let p = T::lerp(T::lerp(a, b, fu), T::lerp(c, e, fu), fv).rgba();
            let t = 1.0 - p[3];
            o.write([
                clamp(p[0] + t * bg[0]),
                clamp(p[1] + t * bg[1]),
                clamp(p[2] + t * bg[2]),
                clamp(p[3] + t * bg[3]),
            ]);
        } else {
            o.write(over(
                sample_bilinear(inter, uf as f64 / FIX_ONE, vf as f64 / FIX_ONE),
                bg,
            ));
        }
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
    let over = |p: [f32; 4]| over(p, background);
    let n = width * height;
    // The image is written once, pixel by pixel: left uninitialised rather than zeroed first
    // (zeroing a 1024² RGBA image costs a sixth of the warp).
    let mut data: Vec<[f32; 4]> = Vec::with_capacity(n);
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
        let bg = background;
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
        match &inter.pixels {
            Pixels::Rgba(d) => warp_row(inter, d, out, (uf, vf), step, background),
            Pixels::Grey(d) => warp_row(inter, d, out, (uf, vf), step, background),
        }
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

fn fill(row: &mut [MaybeUninit<[f32; 4]>], v: [f32; 4]) {
    for o in row {
        o.write(v);
    }
}
