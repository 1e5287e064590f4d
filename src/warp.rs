//! The warp: 2D affine resampling of the intermediate image into the final image
//! (Lacroute & Levoy 1994, §3), composited over a background colour.
//!
//! Each final pixel centre is mapped back through the inverse warp and the intermediate image
//! is sampled bilinearly there (zero outside it). Rows are warped in parallel; every pixel is
//! computed independently, so the result does not depend on the thread count.

use glam::DVec3;
use rayon::prelude::*;

use crate::composite::IntermediateImage;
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
            let p = img.data[(y * w + x) as usize];
            let wt = wu * wv;
            for c in 0..4 {
                out[c] += p[c] * wt;
            }
        }
    }
    out
}

/// Composites premultiplied pixel `p` over premultiplied `background`.
#[inline]
pub fn over(p: [f32; 4], background: [f32; 4]) -> [f32; 4] {
    let t = 1.0 - p[3];
    [
        p[0] + t * background[0],
        p[1] + t * background[1],
        p[2] + t * background[2],
        p[3] + t * background[3],
    ]
}

/// Warps `inter` into a `width × height` image and composites it over `background`
/// (premultiplied RGBA). When the warp is the identity and the sizes match, this is a copy.
pub fn warp(
    inter: &IntermediateImage,
    f: &Factorization,
    width: usize,
    height: usize,
    background: [f32; 4],
) -> Image {
    let over = |p: [f32; 4]| over(p, background);
    let mut data = vec![[0.0f32; 4]; width * height];
    if f.warp_is_identity() && inter.width == width && inter.height == height {
        data.par_iter_mut()
            .zip(inter.data.par_iter())
            .for_each(|(o, &p)| *o = over(p));
        return Image {
            width,
            height,
            data,
        };
    }
    let inv = f.warp.inverse();
    data.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let p = inv * DVec3::new(x as f64, y as f64, 1.0);
            *o = over(sample_bilinear(inter, p.x, p.y));
        }
    });
    Image {
        width,
        height,
        data,
    }
}
