//! `shearwarp diff`: two images compared as grey levels.

use std::path::{Path, PathBuf};

use clap::Args;

use shearwarp::{Error, Result};

/// The options of `diff`.
#[derive(Args)]
pub(super) struct DiffArgs {
    /// First image (for example VolPack's frame, volpack-x1.pgm).
    pub(super) a: PathBuf,
    /// Second image (for example shearwarp's frame).
    pub(super) b: PathBuf,
    /// Also write A and B side by side with their amplified difference to this PNG.
    #[arg(long, value_name = "PNG")]
    pub(super) side_by_side: Option<PathBuf>,
}

fn grey_image(p: &Path) -> Result<image::GrayImage> {
    let img = image::open(p).map_err(|e| Error::format(p, format!("cannot read image: {e}")))?;
    Ok(img.to_luma8())
}

/// Runs `diff`.
pub(super) fn diff(a: DiffArgs) -> Result<()> {
    let (x, y) = (grey_image(&a.a)?, grey_image(&a.b)?);
    if x.dimensions() != y.dimensions() {
        return Err(Error::invalid(format!(
            "images differ in size: {:?} and {:?}",
            x.dimensions(),
            y.dimensions()
        )));
    }
    let n = x.len() as f64;
    let (mut se, mut sum_a, mut sum_b, mut max) = (0.0f64, 0.0f64, 0.0f64, 0u8);
    for (p, q) in x.pixels().zip(y.pixels()) {
        let d = p[0] as f64 - q[0] as f64;
        se += d * d;
        sum_a += p[0] as f64;
        sum_b += q[0] as f64;
        max = max.max(p[0].abs_diff(q[0]));
    }
    out!(
        "rmse {:.3} grey levels; mean {:.2} vs {:.2}; max abs diff {max}; {}x{} pixels",
        (se / n).sqrt(),
        sum_a / n,
        sum_b / n,
        x.width(),
        x.height()
    );
    if let Some(out) = &a.side_by_side {
        let (w, h) = x.dimensions();
        let mut s = image::GrayImage::new(3 * w, h);
        for (px, py, p) in x.enumerate_pixels() {
            let q = y.get_pixel(px, py)[0];
            s.put_pixel(px, py, *p);
            s.put_pixel(px + w, py, image::Luma([q]));
            let d = (128.0 + 4.0 * (q as f64 - p[0] as f64)).clamp(0.0, 255.0) as u8;
            s.put_pixel(px + 2 * w, py, image::Luma([d]));
        }
        let mut bytes = std::io::Cursor::new(Vec::new());
        s.write_to(&mut bytes, image::ImageFormat::Png)
            .map_err(|e| Error::invalid(format!("PNG encoding failed: {e}")))?;
        shearwarp::files::write_atomic(out, bytes.get_ref())?;
    }
    Ok(())
}
