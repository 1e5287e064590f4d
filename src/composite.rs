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

use rayon::prelude::*;

use crate::classify::{AxisVolume, ClassifiedVolume, Mode, ViewTable};
use crate::factor::Factorization;
use crate::rle::{Encodings, PairRun, RleVolume, Span};
use crate::sample::{self, Accumulate, Max, Mean, Min};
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
        IntermediateImage {
            width,
            height,
            pixels: Pixels::Rgba(data),
            bounds: [0, width, 0, height],
            sampling: (1, 0),
        }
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
    composite_with(cv, enc, f, p, true)
}

/// [`composite`], optionally without the row pairs' pixel runs (`pairs = false`: the spans of
/// both rows are walked instead; the tests compare the two).
fn composite_with(
    cv: &ClassifiedVolume,
    enc: &Encodings,
    f: &Factorization,
    p: &CompositeParams,
    pairs: bool,
) -> IntermediateImage {
    let near = p.interp == Interp::Nearest;
    let t = &p.table.entries[..];
    if p.mode == Mode::Composite {
        let rle = enc.axis(cv, f.axis);
        let shade_len = p.shade.map_or(0, |s| s.len());
        let shaded = shade_len > 0 && !rle.normal.is_empty();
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
    let mut img = accumulate_intensity(cv, f, t, p.mode, near);
    for px in img.rgba_mut() {
        *px = sample::finish_intensity(cv, p.mode, *px);
    }
    img
}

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
    let grow = 2 * margin - 1;
    let [w, h] = [(f.inter_size[0] + grow) * s, (f.inter_size[1] + grow) * s];
    let mut phases = Vec::with_capacity(s * s);
    for b in 0..s {
        for a in 0..s {
            phases.push((a, b, composite(cv, enc, &f.phase(s, a, b, margin), p)));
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
    IntermediateImage {
        width: w,
        height: h,
        pixels,
        bounds,
        sampling: (s, margin),
    }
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
    let bounds = content_bounds(tb.rle, f, tb.slice_samples > 1);
    let pixels = if grey {
        Pixels::Grey(rle_pixels::<Grey, EARLY>(tb, f, dc, shaded, near, bounds))
    } else {
        Pixels::Rgba(rle_pixels::<Rgba, EARLY>(tb, f, dc, shaded, near, bounds))
    };
    IntermediateImage {
        width: w,
        height: h,
        pixels,
        bounds,
        sampling: (1, 0),
    }
}

/// The shading × interpolation part of the dispatch, for one pixel type.
fn rle_pixels<P: Px, const EARLY: bool>(
    tb: &Tables,
    f: &Factorization,
    dc: Option<DepthCue>,
    shaded: bool,
    near: bool,
    bounds: [usize; 4],
) -> Vec<P> {
    match (shaded, near) {
        (false, false) => run_rle::<false, false, P, EARLY>(tb, f, dc, bounds),
        (false, true) => run_rle::<false, true, P, EARLY>(tb, f, dc, bounds),
        (true, false) => run_rle::<true, false, P, EARLY>(tb, f, dc, bounds),
        (true, true) => run_rle::<true, true, P, EARLY>(tb, f, dc, bounds),
    }
}

/// The box of intermediate pixels any non-transparent voxel can reach: each slice's box of
/// non-transparent voxels, shifted by the slice's offset and widened by the one pixel a voxel
/// reaches to its right and below.
/// With slice interpolation (`beyond`), planes beyond the outer slices reach one pixel further.
fn content_bounds(rle: &RleVolume, f: &Factorization, beyond: bool) -> [usize; 4] {
    let [w, h] = f.inter_size;
    let mut b = [usize::MAX, 0, usize::MAX, 0];
    for k in f.slice_order() {
        let [i0, i1, j0, j1] = rle.slice_box[k].map(|x| x as usize);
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

/// The intensity modes' accumulators over the dense slices, one monomorphised loop per mode
/// and interpolation.
fn accumulate_intensity(
    cv: &ClassifiedVolume,
    f: &Factorization,
    t: &[[f32; 4]],
    mode: Mode,
    near: bool,
) -> IntermediateImage {
    let av = cv.axis(f.axis);
    match (mode, near) {
        (Mode::Mip, false) => run::<Max, false>(av, f, t),
        (Mode::Mip, true) => run::<Max, true>(av, f, t),
        (Mode::Minip, false) => run::<Min, false>(av, f, t),
        (Mode::Minip, true) => run::<Min, true>(av, f, t),
        (_, false) => run::<Mean, false>(av, f, t),
        (_, true) => run::<Mean, true>(av, f, t),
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
    let mut img = accumulate_intensity(cv, f, &table.entries, mode, interp == Interp::Nearest);
    for px in img.rgba_mut() {
        *px = [sample::intensity_value(mode, *px), px[1], 0.0, 0.0];
    }
    img
}

#[inline(always)]
fn blend2(a: [f32; 4], b: [f32; 4], wa: f32, wb: f32) -> [f32; 4] {
    [
        a[0] * wa + b[0] * wb,
        a[1] * wa + b[1] * wb,
        a[2] * wa + b[2] * wb,
        a[3] * wa + b[3] * wb,
    ]
}

/// Dense compositing of the intensity modes (every in-volume voxel counts).
fn run<A: Accumulate, const NEAREST: bool>(
    av: &AxisVolume,
    f: &Factorization,
    t: &[[f32; 4]],
) -> IntermediateImage {
    let [w, h] = f.inter_size;
    let mut data = vec![A::init::<f32>(); w * h];
    let [ni, nj, _] = av.n;
    for k in f.slice_order() {
        let o = f.slice_offset(k);
        let (fi0, fj0) = (o[0].floor(), o[1].floor());
        let (fi, fj) = ((o[0] - fi0) as f32, (o[1] - fj0) as f32);
        let (ui0, vj0) = (fi0 as usize, fj0 as usize);
        let wgt = [
            fj * fi,
            fj * (1.0 - fi),
            (1.0 - fj) * fi,
            (1.0 - fj) * (1.0 - fi),
        ];
        let (ni_off, nj_off) = (usize::from(fi <= 0.5), usize::from(fj <= 0.5));
        let base = k * av.slice;
        for b in 0..=nj {
            let row = &mut data[(vj0 + b) * w + ui0..(vj0 + b) * w + ui0 + ni + 1];
            if NEAREST {
                let src = base + (b + nj_off) * av.row + ni_off;
                for (a, px) in row.iter_mut().enumerate() {
                    A::add(px, t[av.class[src + a] as usize]);
                }
            } else {
                let r0 = base + b * av.row;
                let r1 = r0 + av.row;
                for (a, px) in row.iter_mut().enumerate() {
                    let c = &av.class[r0 + a..r0 + a + 2];
                    let d = &av.class[r1 + a..r1 + a + 2];
                    let top = blend2(t[c[0] as usize], t[c[1] as usize], wgt[0], wgt[1]);
                    let bot = blend2(t[d[0] as usize], t[d[1] as usize], wgt[2], wgt[3]);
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
    IntermediateImage::rgba(w, h, data)
}

/// Per-plane compositing parameters. A plane is a slice, or (with slice interpolation) a
/// plane between slice `k` and the next one `k2`, blended from both with fraction `t`.
struct SliceParams {
    k: usize,
    /// The second slice of an interpolated plane.
    k2: Option<usize>,
    ui0: usize,
    vj0: usize,
    /// The voxel rows `[j0, j1)` that hold non-transparent voxels (empty when none do).
    rows: (usize, usize),
    /// Opacity weights of the left and right voxel of rows (j − 1, j) of slice k, then of
    /// slice k2: the bilinear weights times (1 − t) and t.
    aw: [[f32; 2]; 4],
    /// The same times the plane's fog factor (colour channels).
    cw: [[f32; 2]; 4],
    /// The plane's fog factor.
    cf: f32,
    /// Nearest: 1 when pixel (i, j) takes voxel column i (else i − 1) and row j (else j − 1);
    /// an interpolated plane takes the nearer slice (`k2` when t > 1/2).
    ni_off: usize,
    nj_off: usize,
    near_k2: bool,
}

/// What every scanline of a frame reads: the encoding and the per-view tables.
struct Tables<'a> {
    rle: &'a RleVolume,
    t: &'a [[f32; 4]],
    shade: &'a [[[f32; 4]; 2]],
    /// The shading table's first channel, `[D, S]`, for grey scenes: a quarter of the bytes,
    /// so that it stays in the first-level cache.
    shade_grey: &'a [[f32; 2]],
    /// For grey scenes, each class's premultiplied grey and opacity (`t`'s channels 0 and 3).
    t_grey: Vec<[f32; 2]>,
    max_opacity: f32,
    /// Sample planes per slice spacing (1: the slices only).
    slice_samples: usize,
    /// Composite bilinear planes of one slice from the encoding's pixel runs of row pairs
    /// ([`scan_pairs`]) rather than from the rows' spans ([`scan_rows`]); the same result.
    pairs: bool,
}

impl Tables<'_> {
    /// Premultiplied (and shaded) colour of the packed voxel `q`; grey scenes fill only
    /// channels 0 and 3.
    #[inline(always)]
    fn voxel<const SHADED: bool, P: Px>(&self, q: usize) -> [f32; 4] {
        // SAFETY: `q` is a voxel of a span of `self.rle`, built by `RleVolume::build` (its
        // only constructor), whose spans lie inside `class` and, when shading, inside
        // `normal` (the same length).
        let (c, n) = unsafe {
            (
                *self.rle.class.get_unchecked(q),
                if SHADED {
                    *self.rle.normal.get_unchecked(q)
                } else {
                    0
                },
            )
        };
        self.decode::<SHADED, P>(c, n)
    }

    /// Premultiplied (and shaded) colour of a voxel of class `c` and normal index `n` from
    /// the encoding (grey scenes fill only channels 0 and 3).
    #[inline(always)]
    fn decode<const SHADED: bool, P: Px>(&self, c: u16, n: u16) -> [f32; 4] {
        // SAFETY: `c` and `n` come from the encoding (its packed voxels or its row taps, zero
        // or stored values), and `composite` checked that `t` and the shading tables are
        // longer than the largest class and normal index stored.
        let e = unsafe { *self.t.get_unchecked(c as usize) };
        if SHADED {
            let n = n as usize;
            if P::GREY {
                // SAFETY: as above.
                let s = unsafe { *self.shade_grey.get_unchecked(n) };
                [e[0] * s[0] + e[3] * s[1], 0.0, 0.0, e[3]]
            } else {
                // SAFETY: as above.
                let s = unsafe { self.shade.get_unchecked(n) };
                sample::shade(e, s)
            }
        } else {
            e
        }
    }
}

/// The first pixel at or after `u` that is not opaque, from the scanline's opaque-pixel bits
/// (bit u of word u / 64 set once pixel u passed the threshold): the ones from `u` on are
/// counted a word at a time. The scanline's bit set has a bit past its last pixel that is
/// never set, where the search stops.
///
/// These bits do the work of Lacroute's opaque-pixel links (later slices skip opaque pixels
/// without touching their voxels): a jump over k opaque pixels reads k/64 words instead of
/// following links, nothing is written while searching, and a scanline's state is 1/32 of
/// the links' bytes (a two-thread band of 4× scanlines: 4 KB instead of 120 KB, inside the
/// first-level cache). Measured against path-halving links: the compositor 11% faster at 1×,
/// 5-6% at 2× and 4×, the same pixels skipped (the images bitwise the same).
#[inline(always)]
fn next_open(bits: &[u64], u: usize) -> usize {
    let (mut wi, sh) = (u / 64, u % 64);
    // The bits from u on, zeros shifted in at the top.
    let word = bits[wi] >> sh;
    if word & 1 == 0 {
        return u;
    }
    let ones = (!word).trailing_zeros() as usize;
    if ones < 64 - sh {
        return u + ones;
    }
    loop {
        wi += 1;
        let w = bits[wi];
        if w != u64::MAX {
            return wi * 64 + (!w).trailing_zeros() as usize;
        }
    }
}

/// The open pixels from `u` on within `u`'s word of opaque-pixel bits: `Ok(n)`, pixels
/// `u .. u + n` are open (n ≥ 1; they can be composited with no per-pixel test, and the bits
/// of those that become opaque set in that one word); `Err(o)` when `u` is opaque, `o` being
/// the next open pixel ([`next_open`]).
#[inline(always)]
fn open_stretch(bits: &[u64], u: usize) -> Result<usize, usize> {
    let sh = u % 64;
    // Zeros shift in at the top: a zero word is open to the word's end.
    let word = bits[u / 64] >> sh;
    if word & 1 != 0 {
        Err(next_open(bits, u))
    } else if word == 0 {
        Ok(64 - sh)
    } else {
        Ok(word.trailing_zeros() as usize)
    }
}

/// Where the stretch of open pixels from pixel `x` of a run ending at `e` ends, `x` being
/// intermediate pixel `u`: `Ok(end)`, at most `e` ([`open_stretch`]; `e` without early
/// termination), or `Err(o)`, the next open intermediate pixel, when `u` is opaque.
#[inline(always)]
fn stretch_end<const EARLY: bool>(
    lk: &[u64],
    u: usize,
    x: usize,
    e: usize,
) -> Result<usize, usize> {
    if !EARLY {
        return Ok(e);
    }
    open_stretch(lk, u).map(|n| e.min(x + n))
}

/// Words of opaque-pixel bits per scanline of `w` pixels (one bit past the last).
fn opaque_words(w: usize) -> usize {
    (w + 1).div_ceil(64)
}

/// One "over" step front to back, and the pixel's opaque bit when it passes the threshold.
#[inline(always)]
fn over_step<P: Px, const EARLY: bool>(
    px: &mut P,
    smp: [f32; 4],
    lk: &mut [u64],
    u: usize,
    max_opacity: f32,
) {
    if px.over(smp) >= max_opacity && EARLY {
        lk[u / 64] |= 1 << (u % 64);
    }
}

/// An intermediate pixel while compositing: RGBA, or grey and opacity.
trait Px: Copy + Send + Sync {
    /// Whether only channels 0 and 3 of a sample count.
    const GREY: bool;
    const ZERO: Self;
    /// Front-to-back "over" of premultiplied sample `smp`; returns the new opacity.
    fn over(&mut self, smp: [f32; 4]) -> f32;
    /// Multiplies the colour (not the opacity) by `c`.
    fn scale_colour(&mut self, c: f32);
}

type Rgba = [f32; 4];
type Grey = [f32; 2];

impl Px for Rgba {
    const GREY: bool = false;
    const ZERO: Self = [0.0; 4];
    #[inline(always)]
    fn over(&mut self, smp: [f32; 4]) -> f32 {
        let tr = 1.0 - self[3];
        for c in 0..4 {
            self[c] += tr * smp[c];
        }
        self[3]
    }
    #[inline(always)]
    fn scale_colour(&mut self, c: f32) {
        self[0] *= c;
        self[1] *= c;
        self[2] *= c;
    }
}

impl Px for Grey {
    const GREY: bool = true;
    const ZERO: Self = [0.0; 2];
    #[inline(always)]
    fn over(&mut self, smp: [f32; 4]) -> f32 {
        let tr = 1.0 - self[1];
        self[0] += tr * smp[0];
        self[1] += tr * smp[3];
        self[1]
    }
    #[inline(always)]
    fn scale_colour(&mut self, c: f32) {
        self[0] *= c;
    }
}

/// Past any voxel or pixel index.
const FAR: usize = usize::MAX / 4;

/// The span cursor of one voxel row: the current span's first voxel, end (one past its last
/// voxel) and packed offset minus its start, so that voxel i is at `off + i` when
/// `start <= i < end`. Past the last span, start and end are [`FAR`].
#[derive(Clone, Copy)]
struct Cursor {
    start: usize,
    end: usize,
    off: usize,
}

impl Cursor {
    #[inline(always)]
    fn at(spans: &[Span], x: usize) -> Cursor {
        match spans.get(x) {
            Some(s) => Cursor {
                start: s.start as usize,
                end: (s.start + s.len) as usize,
                off: (s.offset as usize).wrapping_sub(s.start as usize),
            },
            None => Cursor {
                start: FAR,
                end: FAR,
                off: 0,
            },
        }
    }

    /// Whether voxel `i` lies in the current span.
    #[inline(always)]
    fn has(&self, i: usize) -> bool {
        // One compare: below `start` the difference wraps past any span length.
        i.wrapping_sub(self.start) < self.end - self.start
    }
}

/// Composites one plane into intermediate scanline `row`, bilinearly: pixel `a` (relative to
/// the plane's offset) blends voxels a − 1 and a of each of the `R` voxel rows (rows j − 1
/// and j of slice k, and of slice k2 for an interpolated plane). The spans of all rows are
/// walked together; a voxel is decoded only for a pixel that is still open, and a pixel's
/// right-hand voxels are carried over as the next pixel's left-hand ones.
#[inline(always)]
fn scan_rows<const SHADED: bool, P: Px, const EARLY: bool, const R: usize>(
    tb: &Tables,
    p: &SliceParams,
    row: &mut [P],
    lk: &mut [u64],
    rows: [&[Span]; R],
) {
    const ZERO: [f32; 4] = [0.0; 4];
    let mut idx = [0usize; R];
    let mut cur: [Cursor; R] = std::array::from_fn(|r| Cursor::at(rows[r], 0));
    let mut a = 0usize;
    // The right-hand taps (voxel `last` of every row) of the last pixel composited.
    let mut last = FAR;
    let mut carry = [ZERO; R];
    // The last pixel the rows' spans feed.
    let limit = rows
        .iter()
        .filter_map(|r| r.last())
        .map(|s| (s.start + s.len) as usize)
        .max()
        .unwrap_or(0);
    let tap = |c: &Cursor, i: usize| {
        if c.has(i) {
            tb.voxel::<SHADED, P>(c.off.wrapping_add(i))
        } else {
            ZERO
        }
    };
    loop {
        // A span of voxels [s, e) feeds pixels [s, e].
        // Unrolled by hand (R is 2 or 4): a loop around the inner loops would keep the
        // cursors in memory.
        let mut advance = |r: usize| {
            while cur[r].end < a {
                idx[r] += 1;
                cur[r] = Cursor::at(rows[r], idx[r]);
            }
            cur[r].start
        };
        let mut next = advance(0).min(advance(1));
        if R == 4 {
            next = next.min(advance(2)).min(advance(3));
        }
        if next >= FAR {
            break;
        }
        a = a.max(next);
        let u = p.ui0 + a;
        if EARLY {
            let o = next_open(lk, u);
            if o != u {
                a = o - p.ui0;
                // Past the last pixel the spans feed: done, without walking the spans under
                // the opaque pixels.
                if a > limit {
                    break;
                }
                continue;
            }
        }
        let left = if last + 1 == a {
            carry
        } else {
            // a − 1 wraps for a = 0, which no span holds.
            let l = a.wrapping_sub(1);
            std::array::from_fn(|r| tap(&cur[r], l))
        };
        let right: [[f32; 4]; R] = std::array::from_fn(|r| tap(&cur[r], a));
        carry = right;
        last = a;
        // Summed in the same order for every R: left then right voxel, row after row.
        let blend = |c: usize, w: &[[f32; 2]; 4]| {
            let mut acc = left[0][c] * w[0][0] + right[0][c] * w[0][1];
            acc += left[1][c] * w[1][0];
            acc += right[1][c] * w[1][1];
            if R == 4 {
                acc += left[2][c] * w[2][0];
                acc += right[2][c] * w[2][1];
                acc += left[3][c] * w[3][0];
                acc += right[3][c] * w[3][1];
            }
            acc
        };
        let smp = if P::GREY {
            [blend(0, &p.cw), 0.0, 0.0, blend(3, &p.aw)]
        } else {
            [
                blend(0, &p.cw),
                blend(1, &p.cw),
                blend(2, &p.cw),
                blend(3, &p.aw),
            ]
        };
        over_step::<P, EARLY>(&mut row[u], smp, lk, u, tb.max_opacity);
        a += 1;
    }
}

/// [`scan_rows`] for the two voxel rows of one slice, from the encoding's pixel runs of the
/// row pair ([`RleVolume::pair_runs`]): each pixel of a run reads its two right-hand taps from
/// the rows' tap arrays ([`RleVolume::row_taps`]) and takes the previous pixel's as its
/// left-hand ones, with no span bookkeeping.
/// The same samples, summed in the same order, as [`scan_rows`].
#[inline(always)]
fn scan_pairs<const SHADED: bool, P: Px, const EARLY: bool>(
    tb: &Tables,
    p: &SliceParams,
    row: &mut [P],
    lk: &mut [u64],
    (runs, base): (&[PairRun], [usize; 2]),
) {
    if P::GREY {
        return scan_pairs_grey::<SHADED, P, EARLY>(tb, p, row, lk, (runs, base));
    }
    const ZERO: [f32; 4] = [0.0; 4];
    let taps = tb.rle.row_taps();
    // A pixel's taps in rows b − 1 and b, each (class, normal).
    let dec = |(a, b): ([u16; 2], [u16; 2])| {
        [
            tb.decode::<SHADED, P>(a[0], a[1]),
            tb.decode::<SHADED, P>(b[0], b[1]),
        ]
    };
    let w = &p.aw;
    let cw = &p.cw;
    // The first pixel not yet composited or skipped.
    let mut a = 0usize;
    for run in runs {
        let (s, e, [t0, t1]) = (
            run.start as usize,
            (run.start + run.len) as usize,
            [
                base[0] + run.taps[0] as usize,
                base[1] + run.taps[1] as usize,
            ],
        );
        if e <= a {
            continue;
        }
        // As in `scan_pairs_grey`.
        let n = e - s;
        let (ru, rd) = (&taps[t0..t0 + n], &taps[t1..t1 + n]);
        let rpx = &mut row[p.ui0 + s..p.ui0 + e];
        // Pixel x's right-hand taps, both rows.
        let tap = |x: usize| (ru[x - s], rd[x - s]);
        let mut x = a.max(s);
        // Zero at the run's start; else the right-hand taps of the pixel before.
        let mut left = if x > s { dec(tap(x - 1)) } else { [ZERO; 2] };
        while x < e {
            // As in `scan_pairs_grey`: a stretch of open pixels at a time.
            let u = p.ui0 + x;
            let end = match stretch_end::<EARLY>(lk, u, x, e) {
                Ok(end) => end,
                Err(o) => {
                    x = o - p.ui0;
                    if x < e {
                        left = dec(tap(x - 1));
                    }
                    continue;
                }
            };
            let (wi, mut bit, mut opaque) = (u / 64, 1u64 << (u % 64), 0u64);
            let (q0, q1) = (x - s, end - s);
            let (up, down, px) = (&ru[q0..q1], &rd[q0..q1], &mut rpx[q0..q1]);
            for ((a, b), px) in up.iter().zip(down).zip(px.iter_mut()) {
                let right = dec((*a, *b));
                // The order of `scan_rows`' sums.
                let blend = |c: usize, w: &[[f32; 2]; 4]| {
                    let mut acc = left[0][c] * w[0][0] + right[0][c] * w[0][1];
                    acc += left[1][c] * w[1][0];
                    acc += right[1][c] * w[1][1];
                    acc
                };
                let smp = [blend(0, cw), blend(1, cw), blend(2, cw), blend(3, w)];
                let alpha = px.over(smp);
                if EARLY {
                    // As in `scan_pairs_grey`.
                    let with = opaque | bit;
                    opaque = if alpha >= tb.max_opacity {
                        with
                    } else {
                        opaque
                    };
                    bit <<= 1;
                }
                left = right;
            }
            if EARLY {
                lk[wi] |= opaque;
            }
            x = end;
        }
        a = x;
    }
}

/// [`scan_pairs`] for grey scenes: each tap as (grey, opacity) and each weight as (colour
/// weight, opacity weight), so that both channels are blended together, in the same order.
/// (Its run walk repeats `scan_pairs`': one walk generic over the tap type, with the decoding
/// and blending as closures, measured 5.6% more compositor instructions; with the stretch
/// loop as the closure, 2% more.)
#[inline(always)]
fn scan_pairs_grey<const SHADED: bool, P: Px, const EARLY: bool>(
    tb: &Tables,
    p: &SliceParams,
    row: &mut [P],
    lk: &mut [u64],
    (runs, base): (&[PairRun], [usize; 2]),
) {
    let taps = tb.rle.row_taps();
    let max_opacity = tb.max_opacity;
    // A pixel's right-hand taps in rows b − 1 and b, each (class, normal), decoded (the
    // tables as locals: read through `tb`, their addresses were reloaded for every pixel).
    let (t_grey, shade_grey) = (&tb.t_grey[..], tb.shade_grey);
    let dec = |(a, b): ([u16; 2], [u16; 2])| {
        // SAFETY: `a` and `b` are row taps of the encoding, and `composite` checked that the
        // tables cover the largest class and normal index it stores (`t_grey` is as long as
        // `t`; `shade_grey`, read only when shading, has `shade_len` entries).
        let look = |t: &[[f32; 2]], i: u16| unsafe { *t.get_unchecked(i as usize) };
        let e = [look(t_grey, a[0]), look(t_grey, b[0])];
        let s = if SHADED {
            [look(shade_grey, a[1]), look(shade_grey, b[1])]
        } else {
            [[0.0; 2]; 2]
        };
        grey_lanes::Taps::new::<SHADED>(e, s)
    };
    let w = grey_lanes::Weights::new(&p.cw, &p.aw);
    let zero = grey_lanes::Taps::zero();
    let mut a = 0usize;
    for run in runs {
        let (s, e, [t0, t1]) = (
            run.start as usize,
            (run.start + run.len) as usize,
            [
                base[0] + run.taps[0] as usize,
                base[1] + run.taps[1] as usize,
            ],
        );
        if e <= a {
            continue;
        }
        // The run's right-hand taps in both rows and its pixels, sliced once per run.
        let n = e - s;
        let (ru, rd) = (&taps[t0..t0 + n], &taps[t1..t1 + n]);
        let rpx = &mut row[p.ui0 + s..p.ui0 + e];
        // Pixel x's right-hand taps, both rows.
        let tap = |x: usize| (ru[x - s], rd[x - s]);
        let mut x = a.max(s);
        let mut left = if x > s { dec(tap(x - 1)) } else { zero };
        while x < e {
            // The stretch x..end of open pixels within one word of opaque bits (the rest of
            // the run without early termination): composited with no per-pixel test, the
            // bits of the pixels it makes opaque gathered and set once.
            let u = p.ui0 + x;
            let end = match stretch_end::<EARLY>(lk, u, x, e) {
                Ok(end) => end,
                Err(o) => {
                    x = o - p.ui0;
                    if x < e {
                        left = dec(tap(x - 1));
                    }
                    continue;
                }
            };
            let (wi, mut bit, mut opaque) = (u / 64, 1u64 << (u % 64), 0u64);
            let (q0, q1) = (x - s, end - s);
            let (up, down, px) = (&ru[q0..q1], &rd[q0..q1], &mut rpx[q0..q1]);
            for ((a, b), px) in up.iter().zip(down).zip(px.iter_mut()) {
                let right = dec((*a, *b));
                let [g, o] = grey_lanes::sample(left, right, &w);
                let alpha = px.over([g, 0.0, 0.0, o]);
                if EARLY {
                    // The pixel's bit when it became opaque: a select and a doubling, not a
                    // shift by a variable count.
                    let with = opaque | bit;
                    opaque = if alpha >= max_opacity { with } else { opaque };
                    bit <<= 1;
                }
                left = right;
            }
            if EARLY {
                lk[wi] |= opaque;
            }
            x = end;
        }
        a = x;
    }
}

// `grey_lanes`: the arithmetic of `scan_pairs_grey`'s pixels: a pixel's two right-hand taps
// decoded as (grey, opacity) of rows b − 1 and b, and its bilinear sample from its left and
// right taps, summed in the order of `scan_rows` (row b − 1's left and right, then row b's
// left, then its right; each tap's grey `g·D + a·S` when shaded), so that both give the same
// bits. On x86-64 the four values of a pixel's taps are one SSE register, `[g_(b−1), g_b,
// a_(b−1), a_b]`: a third fewer instructions per pixel than the compiler's code for the
// arrays (66 → 42 in the loop's body).
#[cfg(target_arch = "x86_64")]
use grey_sse as grey_lanes;

// (Other targets.)
#[cfg(not(target_arch = "x86_64"))]
use grey_arrays as grey_lanes;

/// `grey_lanes` on x86-64.
#[cfg(target_arch = "x86_64")]
mod grey_sse {
    use std::arch::x86_64::*;

    /// A pixel's taps, `[g_(b−1), g_b, a_(b−1), a_b]`.
    #[derive(Clone, Copy)]
    pub(super) struct Taps(__m128);

    /// The left and right taps' weights in the lanes of [`Taps`] (colour weights for the grey
    /// lanes, opacity weights for the opacity lanes).
    pub(super) struct Weights {
        l: __m128,
        r: __m128,
    }

    impl Weights {
        /// From a plane's colour and opacity weights (`[row][left, right]`, rows b − 1, b).
        #[inline(always)]
        pub(super) fn new(cw: &[[f32; 2]; 4], aw: &[[f32; 2]; 4]) -> Weights {
            // SAFETY: SSE is part of x86-64 (no CPU feature needed beyond the target's).
            unsafe {
                Weights {
                    l: _mm_setr_ps(cw[0][0], cw[1][0], aw[0][0], aw[1][0]),
                    r: _mm_setr_ps(cw[0][1], cw[1][1], aw[0][1], aw[1][1]),
                }
            }
        }
    }

    impl Taps {
        /// No voxel in either row.
        #[inline(always)]
        pub(super) fn zero() -> Taps {
            // SAFETY: as in `Weights::new`.
            Taps(unsafe { _mm_setzero_ps() })
        }

        /// From each row's class (premultiplied grey, opacity) `e` and, when shaded, its
        /// normal's (D, S) `s`.
        #[inline(always)]
        pub(super) fn new<const SHADED: bool>(e: [[f32; 2]; 2], s: [[f32; 2]; 2]) -> Taps {
            // SAFETY: as in `Weights::new`.
            unsafe {
                let ev = _mm_setr_ps(e[0][0], e[0][1], e[1][0], e[1][1]);
                if SHADED {
                    let sv = _mm_setr_ps(s[0][0], s[0][1], s[1][0], s[1][1]);
                    // [g·D, a·S] per row; lanes 0 and 2 of m + swapped m: g·D + a·S.
                    let m = _mm_mul_ps(ev, sv);
                    let sum = _mm_add_ps(m, _mm_shuffle_ps::<0b10_11_00_01>(m, m));
                    Taps(_mm_shuffle_ps::<0b11_01_10_00>(sum, ev))
                } else {
                    Taps(_mm_shuffle_ps::<0b11_01_10_00>(ev, ev))
                }
            }
        }
    }

    /// The pixel's (grey, opacity) from its left and right taps.
    #[inline(always)]
    pub(super) fn sample(l: Taps, r: Taps, w: &Weights) -> [f32; 2] {
        // SAFETY: as in `Weights::new`.
        unsafe {
            let (pl, pr) = (_mm_mul_ps(l.0, w.l), _mm_mul_ps(r.0, w.r));
            // Lanes 0 and 2: row b − 1's left + right, then + row b's left, then its right.
            let mut t = _mm_add_ps(pl, pr);
            t = _mm_add_ps(t, _mm_shuffle_ps::<0b11_11_01_01>(pl, pl));
            t = _mm_add_ps(t, _mm_shuffle_ps::<0b11_11_01_01>(pr, pr));
            [_mm_cvtss_f32(t), _mm_cvtss_f32(_mm_movehl_ps(t, t))]
        }
    }
}

/// `grey_lanes` on arrays, for other targets (and the tests): the same operations in the
/// same order.
#[cfg(any(test, not(target_arch = "x86_64")))]
mod grey_arrays {
    /// A pixel's taps, (grey, opacity) of rows b − 1 and b.
    #[derive(Clone, Copy)]
    pub(super) struct Taps([[f32; 2]; 2]);

    /// (colour, opacity) weights of the left and right taps, `[row][left, right]`.
    pub(super) struct Weights([[[f32; 2]; 2]; 2]);

    impl Weights {
        /// From a plane's colour and opacity weights (`[row][left, right]`, rows b − 1, b).
        pub(super) fn new(cw: &[[f32; 2]; 4], aw: &[[f32; 2]; 4]) -> Weights {
            Weights(std::array::from_fn(|r| {
                std::array::from_fn(|x| [cw[r][x], aw[r][x]])
            }))
        }
    }

    impl Taps {
        /// No voxel in either row.
        pub(super) fn zero() -> Taps {
            Taps([[0.0; 2]; 2])
        }

        /// From each row's class (premultiplied grey, opacity) `e` and, when shaded, its
        /// normal's (D, S) `s`.
        #[inline(always)]
        pub(super) fn new<const SHADED: bool>(e: [[f32; 2]; 2], s: [[f32; 2]; 2]) -> Taps {
            Taps(if SHADED {
                std::array::from_fn(|r| [e[r][0] * s[r][0] + e[r][1] * s[r][1], e[r][1]])
            } else {
                e
            })
        }
    }

    /// The pixel's (grey, opacity) from its left and right taps.
    #[inline(always)]
    pub(super) fn sample(l: Taps, r: Taps, w: &Weights) -> [f32; 2] {
        let mul = |a: [f32; 2], b: [f32; 2]| [a[0] * b[0], a[1] * b[1]];
        let add = |a: [f32; 2], b: [f32; 2]| [a[0] + b[0], a[1] + b[1]];
        let w = &w.0;
        let mut acc = add(mul(l.0[0], w[0][0]), mul(r.0[0], w[0][1]));
        acc = add(acc, mul(l.0[1], w[1][0]));
        add(acc, mul(r.0[1], w[1][1]))
    }
}

/// Composites one slice into intermediate scanline `row` with the nearest voxel: pixel `a`
/// takes voxel `a + ni_off − 1` of row `r`.
#[inline(always)]
fn scan_nearest<const SHADED: bool, P: Px, const EARLY: bool>(
    tb: &Tables,
    p: &SliceParams,
    row: &mut [P],
    lk: &mut [u64],
    r: &[Span],
) {
    // Voxel i feeds pixel i + d.
    let d = 1 - p.ni_off;
    let (mut x, mut a) = (0usize, 0usize);
    let mut c = Cursor::at(r, 0);
    loop {
        while c.end + d <= a {
            x += 1;
            c = Cursor::at(r, x);
        }
        if c.start >= FAR {
            break;
        }
        a = a.max(c.start + d);
        let u = p.ui0 + a;
        if EARLY {
            let o = next_open(lk, u);
            if o != u {
                a = o - p.ui0;
                continue;
            }
        }
        let v = tb.voxel::<SHADED, P>(c.off.wrapping_add(a - d));
        let smp = [v[0] * p.cf, v[1] * p.cf, v[2] * p.cf, v[3]];
        over_step::<P, EARLY>(&mut row[u], smp, lk, u, tb.max_opacity);
        a += 1;
    }
}

/// Composite mode over the run-length encoding, in parallel bands of intermediate scanlines;
/// each band composites all slices front to back. Every pixel's value depends only on its own
/// samples, so the result is the same for any thread count. `bounds` is the
/// [`content_bounds`] box, outside which every pixel stays zero.
fn run_rle<const SHADED: bool, const NEAREST: bool, P: Px, const EARLY: bool>(
    tb: &Tables,
    f: &Factorization,
    depth_cue: Option<DepthCue>,
    bounds: [usize; 4],
) -> Vec<P> {
    let zs = tb.slice_samples.max(1);
    let rle = tb.rle;
    let [w, h] = f.inter_size;
    let [_, nj, _] = rle.n;
    let dcoef = f.depth_coefficients();
    let k0 = f.slice_order().next().unwrap_or(0) as f64;
    // Sample planes front to back, as (slice k, second slice, weight t of the second, position
    // along k): every slice; with slice interpolation `zs − 1` planes between each slice and
    // the next one along the ray, and as many beyond the outer slices, blended with the empty
    // space outside (as a trilinear sample there is), so that the outer slices weigh as much
    // as the others.
    let order: Vec<usize> = f.slice_order().collect();
    let dir = if f.k_increases { 1.0 } else { -1.0 };
    let mut planes: Vec<(usize, Option<usize>, f64, f64)> = Vec::new();
    if let (Some(&first), true) = (order.first(), zs > 1) {
        for m in (1..zs).rev() {
            let t = m as f64 / zs as f64;
            planes.push((first, None, t, first as f64 - dir * t));
        }
    }
    for (q, &k) in order.iter().enumerate() {
        planes.push((k, None, 0.0, k as f64));
        if let Some(&k2) = order.get(q + 1) {
            for m in 1..zs {
                let t = m as f64 / zs as f64;
                planes.push((k, Some(k2), t, k as f64 + (k2 as f64 - k as f64) * t));
            }
        }
    }
    if let (Some(&last), true) = (order.last(), zs > 1) {
        for m in 1..zs {
            let t = m as f64 / zs as f64;
            planes.push((last, None, t, last as f64 + dir * t));
        }
    }
    // Planes outside the slices need the margin `composite_supersampled` leaves; without it
    // (a plain intermediate image) they are left out.
    let fits = |pos: f64| {
        let o = f.shear_point(0.0, 0.0, pos);
        o[0] >= 0.0
            && o[1] >= 0.0
            && o[0] + (rle.n[0] + 1) as f64 <= w as f64
            && o[1] + (rle.n[1] + 1) as f64 <= h as f64
    };
    planes.retain(|&(_, _, _, pos)| fits(pos));
    let params: Vec<SliceParams> = planes
        .into_iter()
        .map(|(k, k2, t, pos)| {
            // The plane's offset in the intermediate image.
            let o = f.shear_point(0.0, 0.0, pos);
            let (fi0, fj0) = (o[0].floor(), o[1].floor());
            let (fi, fj) = ((o[0] - fi0) as f32, (o[1] - fj0) as f32);
            let cf = depth_cue.map_or(1.0, |d| (-d.density * dcoef[2] * (pos - k0)).exp() as f32);
            let tf = t as f32;
            let (w1, w2) = (1.0 - tf, tf);
            let aw = [
                [fj * fi * w1, fj * (1.0 - fi) * w1],
                [(1.0 - fj) * fi * w1, (1.0 - fj) * (1.0 - fi) * w1],
                [fj * fi * w2, fj * (1.0 - fi) * w2],
                [(1.0 - fj) * fi * w2, (1.0 - fj) * (1.0 - fi) * w2],
            ];
            // The voxel rows holding anything, in this slice and the second one.
            let jb = |k: usize| {
                let b = rle.slice_box[k];
                (b[0] < b[1]).then_some((b[2] as usize, b[3] as usize))
            };
            // Nearest: a plane beyond the outer slice nearer the empty side than the slice is
            // empty.
            let outside = NEAREST && k2.is_none() && t > 0.5;
            let rows = match (jb(k).filter(|_| !outside), k2.and_then(jb)) {
                (Some(a), Some(b)) => (a.0.min(b.0), a.1.max(b.1)),
                (Some(a), None) | (None, Some(a)) => a,
                // vlo > vhi below: no scanline.
                (None, None) => (usize::MAX / 4, 0),
            };
            SliceParams {
                k,
                k2,
                ui0: fi0 as usize,
                vj0: fj0 as usize,
                rows,
                aw,
                cw: aw.map(|r| r.map(|x| x * cf)),
                cf,
                ni_off: usize::from(fi <= 0.5),
                nj_off: usize::from(fj <= 0.5),
                near_k2: t > 0.5,
            }
        })
        .collect();
    // Depth cueing's per-pixel fog factor is separable, `row(v)·column(u)`: the columns' factors
    // once per frame, over the content box only.
    let fog = depth_cue.map(|d| Fog::new(d, dcoef, k0, bounds));
    // Each band zeroes its own rows just before compositing them (in parallel, and into the
    // cache the band then works in) rather than the whole image being zeroed up front.
    let n = w * h;
    let mut data: Vec<P> = Vec::with_capacity(n);
    // Bands: enough for load balancing across threads.
    let band = (h / (rayon::current_num_threads() * 8)).clamp(4, 64);
    data.spare_capacity_mut()[..n]
        .par_chunks_mut(band * w)
        .enumerate()
        .for_each(|(bi, chunk)| {
            for px in chunk.iter_mut() {
                px.write(P::ZERO);
            }
            // SAFETY: every element of `chunk` was written just above, and `MaybeUninit<P>`
            // has the layout of `P`.
            let chunk: &mut [P] = unsafe {
                std::slice::from_raw_parts_mut(chunk.as_mut_ptr().cast::<P>(), chunk.len())
            };
            let v0 = bi * band;
            let rows = chunk.len() / w;
            let stride = opaque_words(w);
            let mut opaque_bits: Vec<u64> = if EARLY {
                vec![0; rows * stride]
            } else {
                Vec::new()
            };
            for p in &params {
                // Scanlines that non-empty voxel rows j0..j1 feed: vj0 + j0 ..= vj0 + j1.
                let (j0, j1) = p.rows;
                let vlo = v0.max(p.vj0 + j0);
                let vhi = (v0 + rows).min(p.vj0 + j1 + 1);
                for v in vlo..vhi {
                    // Scanline v blends voxel rows b − 1 (weight fj) and b (weight 1 − fj).
                    let b = v - p.vj0;
                    let rows_of = |k: usize| -> [&[Span]; 2] {
                        [
                            if b > 0 { rle.row(b - 1, k) } else { &[] },
                            if b < nj { rle.row(b, k) } else { &[] },
                        ]
                    };
                    let r = v - v0;
                    let row = &mut chunk[r * w..(r + 1) * w];
                    let lk = if EARLY {
                        &mut opaque_bits[r * stride..(r + 1) * stride]
                    } else {
                        &mut []
                    };
                    if !NEAREST && p.k2.is_none() && tb.pairs {
                        let runs = rle.pair_runs(b, p.k);
                        if !runs.0.is_empty() {
                            scan_pairs::<SHADED, P, EARLY>(tb, p, row, lk, runs);
                        }
                        continue;
                    }
                    let [ra, rb] = rows_of(if NEAREST && p.near_k2 {
                        p.k2.unwrap_or(p.k)
                    } else {
                        p.k
                    });
                    if NEAREST {
                        let src = if p.nj_off == 1 { rb } else { ra };
                        if !src.is_empty() {
                            scan_nearest::<SHADED, P, EARLY>(tb, p, row, lk, src);
                        }
                    } else if let Some(k2) = p.k2 {
                        let [rc, rd] = rows_of(k2);
                        if [ra, rb, rc, rd].iter().any(|r| !r.is_empty()) {
                            scan_rows::<SHADED, P, EARLY, 4>(tb, p, row, lk, [ra, rb, rc, rd]);
                        }
                    } else if !(ra.is_empty() && rb.is_empty()) {
                        scan_rows::<SHADED, P, EARLY, 2>(tb, p, row, lk, [ra, rb]);
                    }
                }
            }
            if let Some(fog) = &fog {
                fog.apply(chunk, w, v0);
            }
        });
    // SAFETY: the bands cover the first n elements, and each band wrote all of its own.
    unsafe { data.set_len(n) };
    data
}

/// The per-pixel part of the fog factor, `front·exp(−ρ(du·u + dv·v + d0 + dk·k0))`, as a row
/// factor times a column factor, each from its own `exp` (no product chain along the row);
/// applied only inside the content box, where the pixels can be non-zero.
struct Fog {
    /// `ρ`, `front·exp(−ρ(d0 + dk·k0))` and `dv`.
    density: f64,
    front: f64,
    dv: f64,
    /// Rows `[v_lo, v_hi)` and first column of the content box.
    rows: (usize, usize),
    u_lo: usize,
    /// `exp(−ρ·du·u)` for the box's columns.
    columns: Vec<f64>,
}

impl Fog {
    fn new(d: DepthCue, dcoef: [f64; 4], k0: f64, bounds: [usize; 4]) -> Fog {
        let [du, dv, dk, d0] = dcoef;
        let [u_lo, u_hi, v_lo, v_hi] = bounds;
        Fog {
            density: d.density,
            front: d.front * (-d.density * (d0 + dk * k0)).exp(),
            dv,
            rows: (v_lo, v_hi),
            u_lo,
            columns: (u_lo..u_hi)
                .map(|u| (-d.density * du * u as f64).exp())
                .collect(),
        }
    }

    /// Scales the colour of the band of rows starting at intermediate row `v0`.
    fn apply<P: Px>(&self, band: &mut [P], w: usize, v0: usize) {
        let rows = band.len() / w;
        for v in self.rows.0.max(v0)..self.rows.1.min(v0 + rows) {
            let fac = self.front * (-self.density * self.dv * v as f64).exp();
            let row = &mut band[(v - v0) * w + self.u_lo..][..self.columns.len()];
            for (px, c) in row.iter_mut().zip(&self.columns) {
                px.scale_colour((fac * c) as f32);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Axis, NanPolicy, Renderer, Scene, TransferFunction, View};

    /// Bit patterns of an intermediate image's pixels.
    fn bits(img: &IntermediateImage) -> Vec<u32> {
        match &img.pixels {
            Pixels::Rgba(d) => d.iter().flatten().map(|x| x.to_bits()).collect(),
            Pixels::Grey(d) => d.iter().flatten().map(|x| x.to_bits()).collect(),
        }
    }

    #[test]
    fn next_open_and_open_stretch_follow_the_opaque_bits() {
        let mut seed = 7u64;
        let mut checked = 0;
        for w in [1usize, 5, 63, 64, 65, 127, 128, 200, 513] {
            for density in [0.0, 0.3, 0.9, 0.99, 1.0] {
                let mut bits = vec![0u64; opaque_words(w)];
                let mut opaque = vec![false; w];
                for (u, o) in opaque.iter_mut().enumerate() {
                    seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    if ((seed >> 11) as f64 / (1u64 << 53) as f64) < density {
                        *o = true;
                        bits[u / 64] |= 1 << (u % 64);
                    }
                }
                for u in 0..=w {
                    let want = (u..w).find(|&x| !opaque[x]).unwrap_or(w);
                    assert_eq!(next_open(&bits, u), want, "w {w} density {density} u {u}");
                    // The open stretch from an open pixel: up to the next opaque one or the
                    // end of its word (the bit past the last pixel is open).
                    let stretch = if want == u {
                        let word_end = (u / 64 + 1) * 64;
                        Ok((u..word_end)
                            .find(|&x| x < w && opaque[x])
                            .unwrap_or(word_end)
                            - u)
                    } else {
                        Err(want)
                    };
                    assert_eq!(
                        open_stretch(&bits, u),
                        stretch,
                        "w {w} density {density} u {u}"
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked > 5000);
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_sse_grey_pixels_have_the_bits_of_the_array_ones() {
        let mut seed = 11u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            // Values in [0, 1), a few exactly 0 or 1, and some tiny ones.
            match seed >> 60 {
                0 => 0.0,
                1 => 1.0,
                2 => ((seed >> 11) as f64 / (1u64 << 53) as f64 * 1e-30) as f32,
                _ => ((seed >> 11) as f64 / (1u64 << 53) as f64) as f32,
            }
        };
        let bits = |v: [f32; 2]| v.map(f32::to_bits);
        for _ in 0..20_000 {
            let mut pair = || [[rnd(), rnd()], [rnd(), rnd()]];
            let (el, sl, er, sr) = (pair(), pair(), pair(), pair());
            let mut w4 = || std::array::from_fn(|_| [rnd(), rnd()]);
            let (cw, aw): ([[f32; 2]; 4], [[f32; 2]; 4]) = (w4(), w4());
            let (ws, wa) = (
                grey_sse::Weights::new(&cw, &aw),
                grey_arrays::Weights::new(&cw, &aw),
            );
            let sse = grey_sse::sample(
                grey_sse::Taps::new::<true>(el, sl),
                grey_sse::Taps::new::<true>(er, sr),
                &ws,
            );
            let arr = grey_arrays::sample(
                grey_arrays::Taps::new::<true>(el, sl),
                grey_arrays::Taps::new::<true>(er, sr),
                &wa,
            );
            assert_eq!(bits(sse), bits(arr), "shaded {el:?} {sl:?} {er:?} {sr:?}");
            let sse = grey_sse::sample(
                grey_sse::Taps::zero(),
                grey_sse::Taps::new::<false>(er, sr),
                &ws,
            );
            let arr = grey_arrays::sample(
                grey_arrays::Taps::zero(),
                grey_arrays::Taps::new::<false>(er, sr),
                &wa,
            );
            assert_eq!(bits(sse), bits(arr), "unshaded {er:?}");
        }
    }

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
            let vol = crate::Volume::new(dims, [1.0; 3], crate::volume::Samples::U8(data)).unwrap();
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
            let a = composite_with(r.classified(), r.encodings(), &f, &p, true);
            let b = composite_with(r.classified(), r.encodings(), &f, &p, false);
            let (a, b) = (bits(&a), bits(&b));
            assert!(a == b, "n_i {ni}: pair runs and spans differ");
            assert!(a.iter().filter(|&&x| x != 0).count() > 100_000);
        }
    }

    #[test]
    fn row_pair_runs_composite_exactly_what_the_spans_do() {
        let sc = Scene::demo();
        let (vol, shaded) = sc.renderer().unwrap();
        // A colour scene without lights, for the RGBA loops.
        let rgb = TransferFunction::new(
            vec![(0.0, 0.0), (30.0, 0.0), (150.0, 0.7)],
            vec![(0.0, [0.9, 0.3, 0.2]), (255.0, [0.2, 0.6, 0.9])],
        )
        .unwrap();
        let plain = Renderer::new(&vol, &rgb, NanPolicy::Error).unwrap();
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
                };
                let a = composite_with(r.classified(), r.encodings(), &f, &p, true);
                let b = composite_with(r.classified(), r.encodings(), &f, &p, false);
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
}
