//! Image error metrics, over premultiplied RGBA clamped to [0, 1] (what is displayed):
//! RMSE, PSNR and maximum absolute error over all four channels, and SSIM on luminance
//! (Rec. 601 weights; Wang et al. 2004: 11 × 11 Gaussian window, σ = 1.5, C1 = 0.01²,
//! C2 = 0.03², averaged over the windows that fit in the image).

use crate::error::{Error, Result};
use crate::warp::Image;

/// The error of one image against a reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageError {
    /// Root-mean-square error over all channels.
    pub rmse: f64,
    /// Peak signal-to-noise ratio in dB, `10·log10(1 / MSE)` (infinite for identical images).
    pub psnr: f64,
    /// Largest absolute channel difference.
    pub max_abs: f64,
    /// Structural similarity of the luminance (1 for identical images).
    pub ssim: f64,
}

fn clamp01(x: f32) -> f64 {
    (x as f64).clamp(0.0, 1.0)
}

fn check(a: &Image, b: &Image) -> Result<()> {
    if a.width != b.width || a.height != b.height {
        return Err(Error::invalid(format!(
            "images differ in size: {}x{} and {}x{}",
            a.width, a.height, b.width, b.height
        )));
    }
    Ok(())
}

/// All four metrics of `img` against `reference`.
pub fn compare(img: &Image, reference: &Image) -> Result<ImageError> {
    check(img, reference)?;
    let (mut se, mut max) = (0.0f64, 0.0f64);
    for (p, q) in img.data.iter().zip(&reference.data) {
        for c in 0..4 {
            let d = clamp01(p[c]) - clamp01(q[c]);
            se += d * d;
            max = max.max(d.abs());
        }
    }
    let mse = se / (4 * img.data.len()).max(1) as f64;
    Ok(ImageError {
        rmse: mse.sqrt(),
        psnr: if mse == 0.0 {
            f64::INFINITY
        } else {
            10.0 * (1.0 / mse).log10()
        },
        max_abs: max,
        ssim: ssim(img, reference)?,
    })
}

fn luma(img: &Image) -> Vec<f64> {
    img.data
        .iter()
        .map(|p| 0.299 * clamp01(p[0]) + 0.587 * clamp01(p[1]) + 0.114 * clamp01(p[2]))
        .collect()
}

/// Separable Gaussian filter, keeping only the positions where the whole window fits.
fn filter(x: &[f64], w: usize, h: usize, k: &[f64]) -> (Vec<f64>, usize, usize) {
    let r = k.len();
    let (ow, oh) = (w + 1 - r, h + 1 - r);
    let mut tmp = vec![0.0; ow * h];
    for y in 0..h {
        for xo in 0..ow {
            tmp[y * ow + xo] = (0..r).map(|i| k[i] * x[y * w + xo + i]).sum();
        }
    }
    let mut out = vec![0.0; ow * oh];
    for yo in 0..oh {
        for xo in 0..ow {
            out[yo * ow + xo] = (0..r).map(|i| k[i] * tmp[(yo + i) * ow + xo]).sum();
        }
    }
    (out, ow, oh)
}

/// SSIM of the luminance of `a` against `b`.
pub fn ssim(a: &Image, b: &Image) -> Result<f64> {
    check(a, b)?;
    let (w, h) = (a.width, a.height);
    let r = 11.min(w).min(h);
    let sigma = 1.5 * r as f64 / 11.0;
    let c = (r as f64 - 1.0) / 2.0;
    let mut k: Vec<f64> = (0..r)
        .map(|i| (-((i as f64 - c).powi(2)) / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    k.iter_mut().for_each(|x| *x /= s);
    let (x, y) = (luma(a), luma(b));
    let xx: Vec<f64> = x.iter().map(|v| v * v).collect();
    let yy: Vec<f64> = y.iter().map(|v| v * v).collect();
    let xy: Vec<f64> = x.iter().zip(&y).map(|(p, q)| p * q).collect();
    let (mx, ow, oh) = filter(&x, w, h, &k);
    let (my, ..) = filter(&y, w, h, &k);
    let (sxx, ..) = filter(&xx, w, h, &k);
    let (syy, ..) = filter(&yy, w, h, &k);
    let (sxy, ..) = filter(&xy, w, h, &k);
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let n = ow * oh;
    let total: f64 = (0..n)
        .map(|i| {
            let (ux, uy) = (mx[i], my[i]);
            let vx = (sxx[i] - ux * ux).max(0.0);
            let vy = (syy[i] - uy * uy).max(0.0);
            let cov = sxy[i] - ux * uy;
            ((2.0 * ux * uy + c1) * (2.0 * cov + c2)) / ((ux * ux + uy * uy + c1) * (vx + vy + c2))
        })
        .sum();
    Ok(total / n as f64)
}
