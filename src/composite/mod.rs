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
//! It is also the accurate order for thin media: on 4096 samples of α = 1e-4 it is within
//! 8.1e-8 of the f64 result, where back-to-front (`A = a + (1 − a)·A`, which rescales the whole
//! sum by a rounded `1 − a` at every step) is 2.3e-5 off; on a mixed ray (thin with an opaque
//! sample every 512) both stay within 1e-5 (7.1e-6 and 1.9e-6). Measured by
//! `tests/stability.rs`.
//!
//! Depth cueing costs nothing per voxel: depth is linear in (u, v, k), so the fog factor
//! `front·exp(−ρ·depth)` splits into a per-slice factor, folded into the slice's colour weights,
//! and a per-pixel factor applied once after the last slice.
//!
//! Two optional refinements keep the constant-weights-per-plane structure and trade time for
//! accuracy (see `shearwarp compare`): **supersampling** within slices
//! ([`composite_supersampled`]: `s²` sub-pixel phases, each an ordinary composite, interleaved
//! into an `s`-times finer intermediate image), and **slice interpolation**
//! ([`CompositeParams::slice_samples`]: planes between neighbouring slices, each blended from
//! both slices with one set of eight weights, so that rays are sampled more densely than one
//! sample per slice).

mod bands;
mod cut;
mod fog;
mod intensity;
mod opaque;
mod pairs;
mod pairs_grey;
pub mod perspective;
mod pixel;
mod planes;
pub mod preintegrated;
mod rows;
pub mod shadow;
mod shadow_cuts;
#[cfg(target_arch = "x86_64")]
mod shadow_grey;
mod shadow_light;
mod supersample;
mod tables;

pub use intensity::project_values;
pub use supersample::composite_supersampled;

use bands::run_rle;
pub use cut::Cut;
use intensity::accumulate_intensity;
use pixel::{Grey, Px, Rgba};
use tables::Tables;

use std::sync::atomic::{AtomicBool, Ordering};

use crate::classify::{ClassifiedVolume, Mode, ViewTable};
use crate::factor::Factorization;
use crate::rle::Encodings;
use crate::sample;
use crate::settings::Interp;
use crate::shading::{DepthCue, ShadeTable};

/// The intermediate image: premultiplied colour and opacity, aligned with the slices.
#[derive(Clone, Debug)]
pub struct IntermediateImage {
    /// Width (along i).
    pub width: usize,
    /// Height (along j).
    pub height: usize,
    /// Pixels, row-major.
    pub pixels: Pixels,
    /// `[u_lo, u_hi, v_lo, v_hi]` (half-open): every pixel outside this box is exactly zero.
    pub bounds: [usize; 4],
    /// `(s, m)`: pixel (X, Y) lies at (X/s − m, Y/s − m) of the factorisation's intermediate
    /// image; `(1, 0)` for a plain composite. Warp with
    /// [`Factorization::supersampled_warp`]`(s, m)`.
    pub sampling: (usize, usize),
}

/// The intermediate image's pixels: RGBA, or grey and opacity when every colour is grey
/// (half the memory for the compositor and the warp to move).
#[derive(Clone, Debug)]
pub enum Pixels {
    /// Premultiplied RGBA.
    Rgba(Vec<[f32; 4]>),
    /// Premultiplied grey and opacity.
    Grey(Vec<[f32; 2]>),
}

impl IntermediateImage {
    /// Pixel (u, v) as premultiplied RGBA.
    pub fn get(&self, u: usize, v: usize) -> [f32; 4] {
        let i = v * self.width + u;
        match &self.pixels {
            Pixels::Rgba(d) => d[i],
            Pixels::Grey(d) => [d[i][0], d[i][0], d[i][0], d[i][1]],
        }
    }

    /// True when the pixels are stored as grey and opacity.
    pub fn is_grey(&self) -> bool {
        matches!(self.pixels, Pixels::Grey(_))
    }

    fn rgba(width: usize, height: usize, data: Vec<[f32; 4]>) -> Self {
        Self::plain(width, height, Pixels::Rgba(data), [0, width, 0, height])
    }

    /// A plain (not supersampled) composite of `pixels` with content box `bounds`.
    fn plain(width: usize, height: usize, pixels: Pixels, bounds: [usize; 4]) -> Self {
        IntermediateImage {
            width,
            height,
            pixels,
            bounds,
            sampling: (1, 0),
        }
    }

    /// What an abandoned frame's compositing returns ([`CompositeParams::cancel`]): no
    /// pixels, never warped.
    fn abandoned() -> Self {
        IntermediateImage::plain(0, 0, Pixels::Rgba(Vec::new()), [0; 4])
    }

    fn rgba_mut(&mut self) -> &mut [[f32; 4]] {
        match &mut self.pixels {
            Pixels::Rgba(d) => d,
            Pixels::Grey(_) => unreachable!("the intensity modes composite RGBA"),
        }
    }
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
    /// Composite mode: sample planes per slice spacing along the ray; values above 1 add
    /// planes between neighbouring slices, each blended from both with one set of eight
    /// trilinear weights, and beyond the outer slices. The view table's opacity must be
    /// corrected for the shorter spacing (`sample_ratio / slice_samples`). The planes beyond
    /// the outer slices need the margin [`composite_supersampled`] gives the image;
    /// [`composite`] alone leaves out those that do not fit.
    pub slice_samples: usize,
    /// The cut (crop box and clip planes) in this volume's voxels, if any: voxels it does not
    /// keep count as transparent.
    pub clip: Option<&'a Cut>,
    /// Set (by another thread) when the frame is no longer wanted: composite mode stops at
    /// the next band of scanlines, and no further supersampling phase starts (the image
    /// returned is then not to be used).
    pub cancel: Option<&'a AtomicBool>,
}

impl CompositeParams<'_> {
    /// Whether the frame has been abandoned ([`CompositeParams::cancel`]).
    pub fn cancelled(&self) -> bool {
        self.cancel.is_some_and(|c| c.load(Ordering::Relaxed))
    }
}

/// Composites every slice of `cv` for factorisation `f` into a new intermediate image.
///
/// Composite mode walks the run-length encoding ([`crate::rle`]) with opaque-pixel skipping,
/// in parallel bands of intermediate scanlines; the intensity modes, which have no
/// transparency to skip, composite the dense slices.
pub fn composite(
    cv: &ClassifiedVolume,
    enc: &Encodings,
    f: &Factorization,
    p: &CompositeParams,
) -> IntermediateImage {
    let route = Route {
        pairs: true,
        avx2: crate::cpu::avx2(),
    };
    composite_with(cv, enc, f, p, route)
}

/// Which of the loops that give the same result [`composite_with`] takes (the tests compare
/// them).
#[derive(Clone, Copy)]
struct Route {
    /// The row pairs' pixel runs (else the spans of both rows are walked).
    pairs: bool,
    /// The bands compiled for AVX2; only where the CPU has it ([`crate::cpu::avx2`]).
    avx2: bool,
}

/// [`composite`] by the loops of `route`.
fn composite_with(
    cv: &ClassifiedVolume,
    enc: &Encodings,
    f: &Factorization,
    p: &CompositeParams,
    Route { pairs, avx2 }: Route,
) -> IntermediateImage {
    debug_assert!(!avx2 || crate::cpu::avx2());
    if p.cancelled() {
        return IntermediateImage::abandoned();
    }
    let near = p.interp == Interp::Nearest;
    let t = &p.table.entries[..];
    if p.mode == Mode::Composite {
        let rle = enc.axis(cv, f.axis);
        let shade_len = p.shade.map_or(0, |s| s.len());
        let cut = p.clip.map(|c| c.rows(rle, f.axis));
        let shaded = shade_len > 0 && !rle.normals().is_empty();
        let grey = cv.is_grey() && p.shade.is_none_or(|s| s.is_grey());
        // A grey scene reads only the grey table's entries (see `ShadeTable::entries`).
        let shade: &[[[f32; 4]; 2]] = match p.shade {
            Some(s) if !grey => s.entries(),
            _ => &[],
        };
        let tb = Tables {
            rle,
            t,
            shade,
            shade_grey: match p.shade.and_then(|s| s.grey_entries()) {
                Some(g) if grey && shaded => g,
                _ => &[],
            },
            t_grey: if grey {
                t.iter().map(|e| [e[0], e[3]]).collect()
            } else {
                Vec::new()
            },
            max_opacity: p.max_opacity,
            slice_samples: p.slice_samples,
            // The pair runs stand for a transparent voxel by class 0: it must be empty.
            pairs: pairs && rle.has_pairs() && t.first() == Some(&[0.0; 4]),
            clip: cut,
            cancel: p.cancel,
            avx2,
        };
        // What `Tables::voxel` relies on to index without bounds checks.
        assert!(
            (rle.max_class() as usize) < t.len(),
            "the view table has {} classes, the volume uses class {}",
            t.len(),
            rle.max_class()
        );
        // (The table read, `shade` or `shade_grey` when `grey && shaded`, has `shade_len`.)
        assert!(
            !shaded || (rle.max_normal() as usize) < shade_len,
            "the shading table has {shade_len} entries, the volume uses normal {}",
            rle.max_normal()
        );
        let dc = p.depth_cue;
        return if p.max_opacity < 1.0 {
            rle_dispatch::<true>(&tb, f, dc, shaded, near, grey)
        } else {
            rle_dispatch::<false>(&tb, f, dc, shaded, near, grey)
        };
    }
    let mut img = accumulate_intensity(cv, f, t, p.mode, near, p.clip.map(Cut::voxels));
    for px in img.rgba_mut() {
        *px = sample::finish_intensity(cv, p.mode, *px);
    }
    img
}

/// Picks the monomorphised compositing loop for the scene's configuration, once per frame.
fn rle_dispatch<const EARLY: bool>(
    tb: &Tables,
    f: &Factorization,
    dc: Option<DepthCue>,
    shaded: bool,
    near: bool,
    grey: bool,
) -> IntermediateImage {
    let (w, h) = (f.inter_size[0], f.inter_size[1]);
    // With a cut, its boxes of kept voxels: as tight as the volume's with the cut voxels
    // emptied, so that the warp, which starts its fixed-point walk at the box, gives the
    // same pixels.
    let beyond = tb.slice_samples > 1;
    let bounds = match tb.clip {
        None => content_bounds(f, beyond, |k| tb.rle.slice_box(k).map(|x| x as usize)),
        Some(c) => content_bounds(f, beyond, |k| c.slice_box(k)),
    };
    let pixels = if grey {
        Pixels::Grey(rle_pixels::<Grey, EARLY>(tb, f, dc, shaded, near, bounds))
    } else {
        Pixels::Rgba(rle_pixels::<Rgba, EARLY>(tb, f, dc, shaded, near, bounds))
    };
    IntermediateImage::plain(w, h, pixels, bounds)
}

/// The shading × interpolation × cut part of the dispatch, for one pixel type.
fn rle_pixels<P: Px, const EARLY: bool>(
    tb: &Tables,
    f: &Factorization,
    dc: Option<DepthCue>,
    shaded: bool,
    near: bool,
    bounds: [usize; 4],
) -> Vec<P> {
    match (shaded, near, tb.clip.is_some()) {
        (false, false, false) => run_rle::<false, false, P, EARLY, false>(tb, f, dc, bounds),
        (false, true, false) => run_rle::<false, true, P, EARLY, false>(tb, f, dc, bounds),
        (true, false, false) => run_rle::<true, false, P, EARLY, false>(tb, f, dc, bounds),
        (true, true, false) => run_rle::<true, true, P, EARLY, false>(tb, f, dc, bounds),
        (false, false, true) => run_rle::<false, false, P, EARLY, true>(tb, f, dc, bounds),
        (false, true, true) => run_rle::<false, true, P, EARLY, true>(tb, f, dc, bounds),
        (true, false, true) => run_rle::<true, false, P, EARLY, true>(tb, f, dc, bounds),
        (true, true, true) => run_rle::<true, true, P, EARLY, true>(tb, f, dc, bounds),
    }
}

/// The box of intermediate pixels any non-transparent voxel can reach: each slice's box of
/// non-transparent voxels (`slice_box(k)`, `[i0, i1, j0, j1]`), shifted by the slice's offset
/// and widened by the one pixel a voxel reaches to its right and below.
/// With slice interpolation (`beyond`), planes beyond the outer slices reach one pixel further.
fn content_bounds(
    f: &Factorization,
    beyond: bool,
    slice_box: impl Fn(usize) -> [usize; 4],
) -> [usize; 4] {
    let [w, h] = f.inter_size;
    let mut b = [usize::MAX, 0, usize::MAX, 0];
    for k in f.slice_order() {
        let [i0, i1, j0, j1] = slice_box(k);
        if i0 >= i1 {
            continue;
        }
        let o = f.slice_offset(k);
        let (u0, v0) = (o[0].floor() as usize, o[1].floor() as usize);
        b = [
            b[0].min(u0 + i0),
            b[1].max(u0 + i1 + 1),
            b[2].min(v0 + j0),
            b[3].max(v0 + j1 + 1),
        ];
    }
    if b[0] >= b[1] {
        return [0, 0, 0, 0];
    }
    let e = usize::from(beyond);
    [
        b[0].saturating_sub(e),
        (b[1] + e).min(w),
        b[2].saturating_sub(e),
        (b[3] + e).min(h),
    ]
}

/// What the compositor's tests share.
#[cfg(test)]
mod test_support {
    use super::{IntermediateImage, Pixels};

    /// Bit patterns of an intermediate image's pixels.
    pub(super) fn bits(img: &IntermediateImage) -> Vec<u32> {
        match &img.pixels {
            Pixels::Rgba(d) => d.iter().flatten().map(|x| x.to_bits()).collect(),
            Pixels::Grey(d) => d.iter().flatten().map(|x| x.to_bits()).collect(),
        }
    }

    /// A reproducible stream of values in [0, 1) from `seed`, a few exactly 0 or 1 and some
    /// tiny ones.
    pub(super) fn values(mut seed: u64) -> impl FnMut() -> f32 {
        move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let s = seed >> 11;
            match s >> 49 {
                0 => 0.0,
                1 => 1.0,
                2 => (s as f64 / (1u64 << 53) as f64 * 1e-30) as f32,
                _ => (s as f64 / (1u64 << 53) as f64) as f32,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::test_support::bits;
    use super::*;
    use crate::{Axis, NanPolicy, Renderer, Scene, TransferFunction, View};

    #[test]
    fn pair_runs_are_built_up_to_the_longest_scanline_their_16_bits_hold() {
        // Scanlines of 65534 voxels (the longest whose n_i + 1 pixels fit 16 bits) get pair
        // runs; 65535 do not, and composite from the spans. Runs reach the scanline's end.
        let tf = TransferFunction::new(
            vec![(0.0, 0.0), (20.0, 0.0), (200.0, 0.8)],
            vec![(0.0, [1.0; 3])],
        )
        .unwrap();
        for ni in [65534usize, 65535] {
            let dims = [ni, 3, 3];
            let mut data = vec![0u8; ni * 9];
            for (idx, d) in data.iter_mut().enumerate() {
                let (x, y, z) = (idx % ni, (idx / ni) % 3, idx / (3 * ni));
                if x % 97 < 40 || x + 3 >= ni {
                    *d = (60 + (x * 7 + y * 13 + z * 5) % 190) as u8;
                }
            }
            let vol = crate::Volume::new(dims, [1.0; 3], crate::volume::Samples::U8(data.into()))
                .unwrap();
            let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
            let v = View::builder()
                .rotate(Axis::X, 10.0)
                .size(64, 64)
                .build()
                .unwrap();
            let f = r.factorize(&v).unwrap();
            assert_eq!(f.axis, 2, "the view looks along z: scanlines along x");
            let s = crate::settings::RenderSettings::default();
            let table = r.classified().view_table(s.mode, f.sample_ratio);
            let p = CompositeParams {
                mode: s.mode,
                interp: Interp::Bilinear,
                table: &table,
                shade: None,
                depth_cue: None,
                max_opacity: 0.95,
                slice_samples: 1,
                clip: None,
                cancel: None,
            };
            let rle = r.encodings().axis(r.classified(), 2);
            assert_eq!(rle.has_pairs(), ni < 65535, "n_i {ni}");
            if rle.has_pairs() {
                let last = (0..=3)
                    .flat_map(|b| (0..3).flat_map(move |k| rle.pair_runs(b, k).0.iter()))
                    .map(|r| r.start as usize + r.len as usize)
                    .max();
                assert_eq!(last, Some(ni + 1), "a run ends at the last pixel");
            }
            let a = composite_with(r.classified(), r.encodings(), &f, &p, BASELINE_PAIRS);
            let b = composite_with(r.classified(), r.encodings(), &f, &p, BASELINE_SPANS);
            let (a, b) = (bits(&a), bits(&b));
            assert!(a == b, "n_i {ni}: pair runs and spans differ");
            assert!(a.iter().filter(|&&x| x != 0).count() > 100_000);
        }
    }

    /// The demo scene, its volume and renderer (grey, shaded), and a renderer of a colour
    /// transfer function without lights on the same volume, for the RGBA loops.
    fn demo_grey_and_colour() -> (Scene, crate::Volume, Renderer, Renderer) {
        let sc = Scene::demo();
        let (vol, shaded) = sc.renderer().unwrap();
        let rgb = TransferFunction::new(
            vec![(0.0, 0.0), (30.0, 0.0), (150.0, 0.7)],
            vec![(0.0, [0.9, 0.3, 0.2]), (255.0, [0.2, 0.6, 0.9])],
        )
        .unwrap();
        let plain = Renderer::new(&vol, &rgb, NanPolicy::Error).unwrap();
        (sc, vol, shaded, plain)
    }

    #[test]
    fn row_pair_runs_composite_exactly_what_the_spans_do() {
        let (sc, _, shaded, plain) = demo_grey_and_colour();
        let base = sc.settings().unwrap();
        // VolPack's view turned about y (principal axes x and z, both slice orders), and one
        // looking down y.
        let v0 = sc.view().unwrap();
        let mut views: Vec<View> = (0..4)
            .map(|i| v0.rotated(Axis::Y, 50.0 + 95.0 * i as f64))
            .collect();
        views.push(
            View::builder()
                .rotate(Axis::X, 80.0)
                .size(200, 150)
                .build()
                .unwrap(),
        );
        let mut compared = 0;
        let unlit = crate::settings::RenderSettings::default();
        for (r, settings, max_opacity) in [
            (&shaded, &base, 0.95),
            (&shaded, &base, 1.0),
            (&plain, &unlit, 0.9),
            (&plain, &unlit, 1.0),
        ] {
            for v in &views {
                let f = r.factorize(v).unwrap();
                let s = crate::settings::RenderSettings {
                    max_opacity,
                    ..settings.clone()
                };
                let table = r.classified().view_table(s.mode, f.sample_ratio);
                let shade = r.shade_table(&f, &s).unwrap();
                let p = CompositeParams {
                    mode: s.mode,
                    interp: Interp::Bilinear,
                    table: &table,
                    shade: shade.as_ref(),
                    depth_cue: s.depth_cue,
                    max_opacity,
                    slice_samples: 1,
                    clip: None,
                    cancel: None,
                };
                let a = composite_with(r.classified(), r.encodings(), &f, &p, BASELINE_PAIRS);
                let b = composite_with(r.classified(), r.encodings(), &f, &p, BASELINE_SPANS);
                assert_eq!(a.bounds, b.bounds);
                let (a, b) = (bits(&a), bits(&b));
                assert!(a == b, "pair runs and spans differ");
                compared += a.iter().filter(|&&x| x != 0).count();
            }
        }
        assert!(
            compared > 10_000,
            "too few non-zero pixels compared: {compared}"
        );
    }

    const BASELINE_PAIRS: Route = Route {
        pairs: true,
        avx2: false,
    };
    const BASELINE_SPANS: Route = Route {
        pairs: false,
        avx2: false,
    };

    /// The bands compiled for AVX2 give the baseline's bits: grey and colour, shaded and not,
    /// bilinear and nearest, early termination on and off, with and without depth cueing,
    /// supersampled between slices, under a cut (skipped where the CPU has no AVX2).
    #[test]
    fn the_avx2_bands_composite_the_bits_of_the_baseline_ones() {
        if !crate::cpu::avx2() {
            eprintln!("no AVX2 here: nothing to compare");
            return;
        }
        let (sc, vol, shaded, plain) = demo_grey_and_colour();
        let base = sc.settings().unwrap();
        let v0 = sc.view().unwrap();
        let views: Vec<View> = (0..3)
            .map(|i| v0.rotated(Axis::Y, 35.0 + 110.0 * i as f64))
            .collect();
        let clip = crate::clip::Clip {
            crop: Some(crate::clip::Crop::parse("10:100,:,20:").unwrap()),
            planes: vec![crate::clip::ClipPlane::parse("1,0.5,0.2,60").unwrap()],
        };
        let dims = vol.dims();
        let vc = clip.voxels(dims, vol.spacing()).unwrap().unwrap();
        let cut = cut::Cut::new(vc);
        let unlit = crate::settings::RenderSettings::default();
        let (mut compared, mut runs) = (0, 0);
        for (r, settings) in [(&shaded, &base), (&plain, &unlit)] {
            for v in &views {
                let f = r.factorize(v).unwrap();
                let table = r.classified().view_table(settings.mode, f.sample_ratio);
                let shade = r.shade_table(&f, settings).unwrap();
                for (interp, max_opacity, depth_cue, slice_samples, clip) in [
                    (Interp::Bilinear, 0.95, settings.depth_cue, 1, None),
                    (Interp::Bilinear, 1.0, None, 1, None),
                    (Interp::Nearest, 0.95, settings.depth_cue, 1, None),
                    (Interp::Bilinear, 0.95, settings.depth_cue, 2, None),
                    (Interp::Bilinear, 0.95, None, 1, Some(&cut)),
                ] {
                    let p = CompositeParams {
                        mode: settings.mode,
                        interp,
                        table: &table,
                        shade: shade.as_ref(),
                        depth_cue,
                        max_opacity,
                        slice_samples,
                        clip,
                        cancel: None,
                    };
                    let a = composite_with(r.classified(), r.encodings(), &f, &p, BASELINE_PAIRS);
                    let avx2 = Route {
                        pairs: true,
                        avx2: true,
                    };
                    let b = composite_with(r.classified(), r.encodings(), &f, &p, avx2);
                    assert_eq!(a.bounds, b.bounds);
                    let (a, b) = (bits(&a), bits(&b));
                    assert!(
                        a == b,
                        "AVX2 and baseline bands differ ({interp:?}, {max_opacity})"
                    );
                    compared += a.iter().filter(|&&x| x != 0).count();
                    runs += 1;
                }
            }
        }
        assert!(
            runs == 30 && compared > 50_000,
            "{runs} runs, {compared} pixels"
        );
    }
}
