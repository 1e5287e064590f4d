//! Supersampling within slices: `s²` sub-pixel phases, each an ordinary composite of a
//! shifted factorisation, interleaved into an `s`-times finer intermediate image.

use super::{composite, CompositeParams, IntermediateImage, Pixels};
use crate::classify::{ClassifiedVolume, Mode};
use crate::factor::Factorization;
use crate::rle::Encodings;

/// Composites an `s`-times supersampled intermediate image: `s` samples per voxel along
/// each slice axis, so that a magnified view is not a blurred enlargement of one sample per
/// voxel. Each of the `s²` sub-pixel phases is an ordinary composite (one set of bilinear
/// weights per slice, run-length encoding and early termination as usual) of a shifted
/// factorisation ([`Factorization::phase`]); pixel (U, V) of phase (a, b) becomes pixel
/// (s·U + a, s·V + b). Warp the result with [`Factorization::supersampled_warp`] and the
/// image's `sampling`. `s = 1` without slice interpolation is [`composite`].
pub fn composite_supersampled(
    cv: &ClassifiedVolume,
    enc: &Encodings,
    f: &Factorization,
    p: &CompositeParams,
    s: usize,
) -> IntermediateImage {
    let s = s.max(1);
    // Slice interpolation adds sample planes up to a slice beyond the outer slices, whose
    // offsets reach a pixel past the plain image's: a margin of two pixels keeps them inside.
    let margin = if p.mode == Mode::Composite && p.slice_samples > 1 {
        2
    } else if s > 1 {
        1
    } else {
        return composite(cv, enc, f, p);
    };
    supersampled(f, s, margin, |phase| {
        (!p.cancelled()).then(|| composite(cv, enc, phase, p))
    })
    .unwrap_or_else(IntermediateImage::abandoned)
}

/// The `s²` phases of factorisation `f` (with `margin` pixels around each), each composited
/// by `composite`, interleaved into one image `s` times finer (as
/// [`composite_supersampled`] describes); `None` as soon as a phase gives none (the frame
/// was abandoned).
pub(super) fn supersampled(
    f: &Factorization,
    s: usize,
    margin: usize,
    composite: impl Fn(&Factorization) -> Option<IntermediateImage>,
) -> Option<IntermediateImage> {
    let grow = 2 * margin - 1;
    let [w, h] = [(f.inter_size[0] + grow) * s, (f.inter_size[1] + grow) * s];
    let mut phases = Vec::with_capacity(s * s);
    for b in 0..s {
        for a in 0..s {
            phases.push((a, b, composite(&f.phase(s, a, b, margin))?));
        }
    }
    let mut bounds = [usize::MAX, 0, usize::MAX, 0];
    for (a, b, img) in &phases {
        let [u0, u1, v0, v1] = img.bounds;
        if u0 < u1 && v0 < v1 {
            bounds = [
                bounds[0].min(u0 * s + a),
                bounds[1].max((u1 - 1) * s + a + 1),
                bounds[2].min(v0 * s + b),
                bounds[3].max((v1 - 1) * s + b + 1),
            ];
        }
    }
    if bounds[0] >= bounds[1] {
        bounds = [0, 0, 0, 0];
    }
    /// Pixel (U, V) of phase (a, b) to pixel (s·U + a, s·V + b); `pick` gets a phase's pixels
    /// of type T (every phase has the pixel type of the first).
    fn interleave<T: Copy + Default>(
        (w, h, s): (usize, usize, usize),
        phases: &[(usize, usize, IntermediateImage)],
        pick: impl Fn(&Pixels) -> Option<&[T]>,
    ) -> Vec<T> {
        let mut out = vec![T::default(); w * h];
        for (a, b, img) in phases {
            let d = pick(&img.pixels).expect("every phase has the same pixel type");
            for (v, row) in d.chunks(img.width).enumerate() {
                let y = v * s + b;
                for (u, px) in row.iter().enumerate() {
                    out[y * w + u * s + a] = *px;
                }
            }
        }
        out
    }
    let size = (w, h, s);
    let pixels = match &phases[0].2.pixels {
        Pixels::Grey(_) => Pixels::Grey(interleave(size, &phases, |p| match p {
            Pixels::Grey(d) => Some(&d[..]),
            Pixels::Rgba(_) => None,
        })),
        Pixels::Rgba(_) => Pixels::Rgba(interleave(size, &phases, |p| match p {
            Pixels::Rgba(d) => Some(&d[..]),
            Pixels::Grey(_) => None,
        })),
    };
    Some(IntermediateImage {
        width: w,
        height: h,
        pixels,
        bounds,
        sampling: (s, margin),
    })
}
