//! One-pass shadows (Lacroute's thesis, §5.3; VolPack's `VP_SHADOW`): a shadow buffer in
//! the light's sheared space, composited slice by slice a few slices behind the viewer's
//! compositing of the same slices.
//!
//! Light rays run along k in the light's sheared space ([`LightShear`]) as viewing rays do in
//! the intermediate image, so each slice is added to the shadow buffer with one set of
//! bilinear weights (opacity only, corrected for the light's path between slices). Because
//! the light and the viewer cross the slices in the same order, the buffer holds, when slice
//! `n` is composited into the image, the opacity of slices `0 ..= n − bias` along every light
//! ray. A sample's light transmittance is the buffer's bilinear sample at its position in the
//! light's space — a translation of its intermediate-image position that is the same for the
//! whole slice, so one set of weights per slice again — and scales the shadow light's share
//! of its colour ([`ShadowShading`]).
//!
//! A shadow-buffer pixel depends only on the voxels along its own light ray, as an
//! intermediate pixel does on its viewing ray. So bands of intermediate scanlines composite
//! in parallel with no barrier between slices: each band keeps the light rows its scanlines
//! read, from the first slice to the last (the window of rows slides by the difference of
//! the two shears per slice, so neighbouring bands' windows overlap by that drift).
//!
//! Voxels come from the run-length encoding, transparent ones never touched: the light's
//! slices from the row pairs' pixel runs into a buffer of opacities alone (`shadow_light`),
//! the image's from the same runs, planes between two slices from the four rows' spans. Opaque
//! pixels are skipped (early termination), and the light's rays stop at their own threshold
//! ([`LIGHT_OPAQUE`] where the image has none).

use std::time::{Duration, Instant};

use rayon::prelude::*;

use super::bands::ALL;
use super::cut::{Cut, CutRows};
use super::fog::Fog;
use super::opaque::{next_open, opaque_words, stretch_end};
use super::pixel::{Grey, Px, Rgba};
use super::planes::{sample_planes, weigh_planes, SliceParams};
use super::rows::{each, last_pixel, Cursor, FAR};
pub use super::shadow_cuts::BandCuts;
#[cfg(target_arch = "x86_64")]
use super::shadow_grey;
use super::shadow_light;
use super::{content_bounds, IntermediateImage, Pixels};
use crate::classify::{ClassifiedVolume, ViewTable};
use crate::factor::{Factorization, LightShear};
use crate::rle::{Encodings, PairRun, RleVolume, Span};
use crate::sample;
use crate::shading::{DepthCue, ShadowShading};

/// Everything the shadowed compositor needs for one view besides the volume and the
/// factorisation.
pub struct ShadowParams<'a> {
    /// Per-class table for the view's sample distance.
    pub table: &'a ViewTable,
    /// Per-class table for the light's distance between slices (its opacities are read).
    pub light_table: &'a ViewTable,
    /// The shading without the shadow light, and the shadow light's share.
    pub shading: &'a ShadowShading,
    /// The light's sheared space.
    pub light: &'a LightShear,
    /// Slices between a sample and the nearest slice that shadows it (at least 1).
    pub bias: usize,
    /// Sample planes per slice spacing along the ray (1: the slices only); `table`'s opacity
    /// must be corrected for the shorter spacing.
    pub planes: usize,
    /// Depth cueing.
    pub depth_cue: Option<DepthCue>,
    /// Early termination threshold; ≥ 1 never stops early.
    pub max_opacity: f32,
    /// The cut in this volume's voxels, if any: voxels it does not keep are transparent to
    /// the viewer and to the light.
    pub clip: Option<&'a Cut>,
    /// Whether to run the bands compiled for AVX2 (the same bits in fewer instructions);
    /// only where the CPU has AVX2, BMI1 and BMI2.
    pub avx2: bool,
    /// Where the last frame's bands were cut and how long they took, for this frame's cuts.
    pub cuts: &'a BandCuts,
}

/// What every band reads.
struct Frame<'a> {
    rle: &'a RleVolume,
    cut: Option<&'a CutRows>,
    max_opacity: f32,
    /// Whether the light's and the image's slices come from the row pairs' pixel runs (no
    /// cut, and both tables' class 0 transparent).
    pairs: bool,
}

/// What the light's slices need: its opacity per class and its threshold.
struct LightPass {
    alpha: Vec<f32>,
    /// The image's threshold, or with early termination off, [`LIGHT_OPAQUE`]: a light ray
    /// stopped there leaves out a transmittance under 1 − `LIGHT_OPAQUE`.
    max_opacity: f32,
}

/// How a voxel's colour is kept while compositing: grey scenes one colour channel, others
/// three, each as the colour without the shadow light and the shadow light's share.
trait Layout: Sync {
    /// A voxel's premultiplied colour without the shadow light, its opacity and the shadow
    /// light's share.
    type Tap: Copy;
    /// The intermediate pixel.
    type Pixel: Px;
    const ZERO: Self::Tap;
    /// The tap of packed voxel `q` of `rle`.
    #[inline(always)]
    fn tap(&self, rle: &RleVolume, q: usize) -> Self::Tap {
        debug_assert!(q < rle.classes().len() && q < rle.normals().len());
        // SAFETY: `q` is a voxel of a span of `rle` (its spans lie inside its classes and
        // normals, of the same length).
        let (c, n) = unsafe {
            (
                *rle.classes().get_unchecked(q),
                *rle.normals().get_unchecked(q),
            )
        };
        self.decode(c, n)
    }
    /// The tap of a voxel of class `c` and normal `n` from the encoding (`composite_shadowed`
    /// checked that the tables are longer than the largest class and normal index stored).
    fn decode(&self, c: u16, n: u16) -> Self::Tap;
    /// A pixel's sample from its left and right taps of rows j − 1 and j (and of the next
    /// slice's, R = 4) with the plane's opacity and colour weights: RGBA without the shadow
    /// light, and its share.
    fn sample<const R: usize>(
        l: &[Self::Tap; R],
        r: &[Self::Tap; R],
        aw: &[[f32; 2]; 4],
        cw: &[[f32; 2]; 4],
    ) -> ([f32; 4], [f32; 3]);
    /// Composites the stretch of open pixels `px` (within one word of opaque bits when
    /// `EARLY`, the first pixel's bit `bit`) from its right-hand taps; `left` holds the first
    /// pixel's left-hand taps and is left holding the last's right-hand ones. Returns the
    /// bits of the pixels that reached `max_opacity` (`EARLY`).
    #[inline(always)]
    fn stretch<const EARLY: bool>(
        &self,
        left: &mut [Self::Tap; 2],
        stretch: Stretch<Self::Pixel>,
        light: (LightRows, usize, &[f32; 4]),
        weights: (&[[f32; 2]; 4], &[[f32; 2]; 4]),
        max_opacity: f32,
        bit: u64,
    ) -> u64 {
        one_by_one::<Self, EARLY>(self, left, stretch, light, weights, max_opacity, bit)
    }
}

/// A stretch of open pixels: its right-hand taps (class, normal) in rows b − 1 and b, and
/// its pixels.
type Stretch<'a, 'b, P> = (&'a [[u16; 2]], &'a [[u16; 2]], &'b mut [P]);

/// [`Layout::stretch`] a pixel at a time: `light` is the shadow-buffer rows, the stored
/// column of the first pixel's left-hand light ray and the buffer's weights.
#[inline(always)]
fn one_by_one<L: Layout + ?Sized, const EARLY: bool>(
    layout: &L,
    left: &mut [L::Tap; 2],
    (up, down, px): Stretch<L::Pixel>,
    (rows, i0, g): (LightRows, usize, &[f32; 4]),
    (aw, cw): (&[[f32; 2]; 4], &[[f32; 2]; 4]),
    max_opacity: f32,
    mut bit: u64,
) -> u64 {
    let mut newly = 0u64;
    for (k, ((u, d), p)) in up.iter().zip(down).zip(px).enumerate() {
        let right = [layout.decode(u[0], u[1]), layout.decode(d[0], d[1])];
        let (smp, lit) = L::sample(left, &right, aw, cw);
        *left = right;
        let smp = lit_by(smp, lit, rows, i0 + k, g);
        let alpha = p.over(smp);
        if EARLY {
            let with = newly | bit;
            newly = if alpha >= max_opacity { with } else { newly };
            bit <<= 1;
        }
    }
    newly
}

/// Grey classes under grey light: per class `[g·α, α]`, per normal `[D, S]` without the
/// shadow light and the shadow light's `[D, S]`, in one entry.
struct Grey1 {
    t: Vec<[f32; 2]>,
    shade: Vec<[f32; 4]>,
}

/// Colour: the classes' premultiplied RGBA, the shading without the shadow light and its
/// share.
struct Rgb<'a> {
    t: &'a [[f32; 4]],
    base: &'a [[[f32; 4]; 2]],
    lit: &'a [[[f32; 4]; 2]],
}

/// `Σ_r l[r]·w[r][0] + r[r]·w[r][1]` for channel `c`, row after row (R = 2: rows j − 1 and
/// j of a slice; 4: and of the next slice, for a plane between them).
#[inline(always)]
fn bilerp<const N: usize, const R: usize>(
    l: &[[f32; N]; R],
    r: &[[f32; N]; R],
    w: &[[f32; 2]; 4],
    c: usize,
) -> f32 {
    let mut acc = l[0][c] * w[0][0] + r[0][c] * w[0][1];
    for k in 1..R {
        acc += l[k][c] * w[k][0];
        acc += r[k][c] * w[k][1];
    }
    acc
}

impl Layout for Grey1 {
    type Tap = [f32; 4];
    type Pixel = Grey;
    const ZERO: [f32; 4] = [0.0; 4];
    #[inline(always)]
    fn decode(&self, c: u16, n: u16) -> [f32; 4] {
        debug_assert!((c as usize) < self.t.len() && (n as usize) < self.shade.len());
        // SAFETY: as `Layout::decode` says, the tables are longer than the largest class
        // and normal index stored.
        let (e, s) = unsafe {
            (
                *self.t.get_unchecked(c as usize),
                *self.shade.get_unchecked(n as usize),
            )
        };
        [
            e[0] * s[0] + e[1] * s[1],
            e[1],
            e[0] * s[2] + e[1] * s[3],
            0.0,
        ]
    }
    #[inline(always)]
    fn sample<const R: usize>(
        l: &[[f32; 4]; R],
        r: &[[f32; 4]; R],
        aw: &[[f32; 2]; 4],
        cw: &[[f32; 2]; 4],
    ) -> ([f32; 4], [f32; 3]) {
        (
            [bilerp(l, r, cw, 0), 0.0, 0.0, bilerp(l, r, aw, 1)],
            [bilerp(l, r, cw, 2), 0.0, 0.0],
        )
    }
    /// Two pixels at a time on SSE lanes (`shadow_grey`).
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn stretch<const EARLY: bool>(
        &self,
        left: &mut [[f32; 4]; 2],
        (up, down, px): Stretch<Grey>,
        ((top, bottom), i0, g): (LightRows, usize, &[f32; 4]),
        (aw, cw): (&[[f32; 2]; 4], &[[f32; 2]; 4]),
        max_opacity: f32,
        bit: u64,
    ) -> u64 {
        let t = shadow_grey::Tables {
            classes: &self.t,
            shades: &self.shade,
        };
        let w = shadow_grey::Weights::new(cw, aw, g);
        debug_assert!(up.len() == px.len() && down.len() == px.len());
        debug_assert!(i0 + px.len() + 3 < top.len() && i0 + px.len() + 3 < bottom.len());
        // SAFETY: the taps are the encoding's, whose classes and normals the tables cover
        // (`Layout::decode`); the stretch's light columns are those `lit_by` reads, and the
        // rows are `ROW_PAD` longer than the buffer's columns.
        unsafe {
            shadow_grey::stretch::<EARLY>(
                &t,
                &w,
                left,
                (up, down, px),
                (top, bottom, i0),
                max_opacity,
                bit,
            )
        }
    }
}

impl Layout for Rgb<'_> {
    type Tap = [f32; 8];
    type Pixel = Rgba;
    const ZERO: [f32; 8] = [0.0; 8];
    #[inline(always)]
    fn decode(&self, c: u16, n: u16) -> [f32; 8] {
        let (c, n) = (c as usize, n as usize);
        debug_assert!(c < self.t.len() && n < self.base.len() && n < self.lit.len());
        // SAFETY: as for `Grey1::decode`.
        let (e, b, l) = unsafe {
            (
                *self.t.get_unchecked(c),
                self.base.get_unchecked(n),
                self.lit.get_unchecked(n),
            )
        };
        let (b, l) = (sample::shade(e, b), sample::shade(e, l));
        [b[0], b[1], b[2], e[3], l[0], l[1], l[2], 0.0]
    }
    #[inline(always)]
    fn sample<const R: usize>(
        l: &[[f32; 8]; R],
        r: &[[f32; 8]; R],
        aw: &[[f32; 2]; 4],
        cw: &[[f32; 2]; 4],
    ) -> ([f32; 4], [f32; 3]) {
        (
            [
                bilerp(l, r, cw, 0),
                bilerp(l, r, cw, 1),
                bilerp(l, r, cw, 2),
                bilerp(l, r, aw, 3),
            ],
            [
                bilerp(l, r, cw, 4),
                bilerp(l, r, cw, 5),
                bilerp(l, r, cw, 6),
            ],
        )
    }
}

/// Where an image slice reads the shadow buffer: pixel (u, v) reads buffer position
/// (u + dx, v + dy), `d = floor + frac`.
#[derive(Clone, Copy)]
struct Lookup {
    fx: isize,
    fy: isize,
    gx: f32,
    gy: f32,
}

impl Lookup {
    /// The buffer's bilinear weights (top left, top right, bottom left, bottom right), the
    /// same for the whole plane.
    fn weights(&self) -> [f32; 4] {
        let (gx, gy) = (self.gx, self.gy);
        [
            (1.0 - gx) * (1.0 - gy),
            gx * (1.0 - gy),
            (1.0 - gx) * gy,
            gx * gy,
        ]
    }

    /// Where intermediate pixel `u`'s left-hand buffer column is stored in a buffer row:
    /// buffer column u + fx is stored at u + fx + 1 (≥ 0, see `run_band`).
    fn column(&self, u: usize) -> usize {
        (u as isize + self.fx + 1) as usize
    }
}

/// Sample `smp` (without the shadow light) plus the shadow light's share `lit` times the
/// transmittance of the buffer rows `(top, bottom)` at stored column `i`, weights `g`
/// ([`Lookup::weights`]). Read whether or not the light's share is zero: a branch on it
/// costs more than the reads where normals face both ways.
#[inline(always)]
fn lit_by(
    mut smp: [f32; 4],
    lit: [f32; 3],
    (top, bottom): LightRows,
    i: usize,
    g: &[f32; 4],
) -> [f32; 4] {
    debug_assert!(i + 1 < top.len() && i + 1 < bottom.len());
    // SAFETY: a pixel reads buffer columns −1 ..= lw (its voxel position lies in [−1, n_i],
    // the plane's light offset in [0, lw − n_i − 1]), stored at 0 ..= lw + 1 of rows of
    // lw + ROW_PAD (the zero row outside the buffer is as long).
    let occ = unsafe {
        top.get_unchecked(i) * g[0]
            + top.get_unchecked(i + 1) * g[1]
            + bottom.get_unchecked(i) * g[2]
            + bottom.get_unchecked(i + 1) * g[3]
    };
    let tr = 1.0 - occ;
    for c in 0..3 {
        smp[c] += tr * lit[c];
    }
    smp
}

/// Composites every slice of `cv` for factorisation `f` into a new intermediate image, with
/// one-pass shadows (bilinear; `planes` sample planes per slice spacing, the shadow buffer
/// one per slice).
pub fn composite_shadowed(
    cv: &ClassifiedVolume,
    enc: &Encodings,
    f: &Factorization,
    p: &ShadowParams,
) -> IntermediateImage {
    let rle = enc.axis(cv, f.axis);
    let cut = p.clip.map(|c| c.rows(rle, f.axis));
    let t = &p.table.entries[..];
    assert!(
        (rle.max_class() as usize) < t.len().min(p.light_table.entries.len()),
        "the view tables have fewer classes than the volume uses"
    );
    let shading = p.shading;
    assert!(
        !rle.normals().is_empty(),
        "shadows need the volume's normals (a lit classification)"
    );
    assert!(
        (rle.max_normal() as usize) < shading.len(),
        "the shading tables have fewer entries than the volume's normals"
    );
    let fr = Frame {
        rle,
        cut,
        max_opacity: p.max_opacity,
        pairs: rle.has_pairs()
            && cut.is_none()
            && p.light_table.entries.first() == Some(&[0.0; 4])
            && p.table.entries.first() == Some(&[0.0; 4]),
    };
    let [w, h] = f.inter_size;
    let zs = p.planes.max(1);
    let bounds = match cut {
        None => content_bounds(f, zs > 1, |k| rle.slice_box(k).map(|x| x as usize)),
        Some(c) => content_bounds(f, zs > 1, |k| c.slice_box(k)),
    };
    let planes = sample_planes(f, zs, rle.n());
    let params = weigh_planes(&planes, f, rle, p.depth_cue, false);
    // Each slice as the light sees it, front to back, as a plane of the classic
    // compositor's (opacity only, no fog), one column right of its place: buffer column x
    // is stored at x + 1.
    let light: Vec<SliceParams> = f
        .slice_order()
        .map(|k| {
            let o = p.light.slice_offset(k);
            let b = rle.slice_box(k);
            let rows = if b[0] < b[1] {
                (b[2] as usize, b[3] as usize)
            } else {
                (usize::MAX / 4, 0)
            };
            let (fi0, fj0) = (o[0].floor(), o[1].floor());
            let (fi, fj) = ((o[0] - fi0) as f32, (o[1] - fj0) as f32);
            let w = [
                [fj * fi, fj * (1.0 - fi)],
                [(1.0 - fj) * fi, (1.0 - fj) * (1.0 - fi)],
            ];
            let aw = [w[0], w[1], [0.0; 2], [0.0; 2]];
            SliceParams {
                k,
                k2: None,
                ui0: fi0 as usize + 1,
                vj0: fj0 as usize,
                rows,
                aw,
                cw: aw,
                cf: 1.0,
                ni_off: 0,
                nj_off: 0,
                near_k2: false,
            }
        })
        .collect();
    let light_t = &p.light_table.entries[..];
    let light_pass = LightPass {
        alpha: light_t.iter().map(|e| e[3]).collect(),
        max_opacity: if p.max_opacity < 1.0 {
            p.max_opacity
        } else {
            LIGHT_OPAQUE
        },
    };
    // Per plane, the light slices in the buffer when it composites: those at least `bias`
    // slices nearer the light, counting a slice as the half slice either side of it (a
    // plane at fractional position s along the slice order takes the slices up to
    // round(s − bias)).
    let nk = rle.n()[2];
    let need: Vec<usize> = planes
        .iter()
        .map(|pl| {
            let s = if f.k_increases {
                pl.pos
            } else {
                (nk - 1) as f64 - pl.pos
            };
            ((s - p.bias as f64 + 0.5).floor() + 1.0).clamp(0.0, nk as f64) as usize
        })
        .collect();
    let lookups: Vec<Lookup> = planes
        .iter()
        .map(|pl| {
            let (o, lo) = (f.shear_point(0.0, 0.0, pl.pos), p.light.offset_at(pl.pos));
            let (dx, dy) = (lo[0] - o[0], lo[1] - o[1]);
            Lookup {
                fx: dx.floor() as isize,
                fy: dy.floor() as isize,
                gx: (dx - dx.floor()) as f32,
                gy: (dy - dy.floor()) as f32,
            }
        })
        .collect();
    // Suffix extremes of the row shifts: the rows a band still reads from each slice on.
    let mut reach = vec![(isize::MAX, isize::MIN); lookups.len()];
    let mut ext = (isize::MAX, isize::MIN);
    for (n, l) in lookups.iter().enumerate().rev() {
        ext = (ext.0.min(l.fy), ext.1.max(l.fy));
        reach[n] = ext;
    }
    let dcoef = f.depth_coefficients();
    let k0 = f.slice_order().next().unwrap_or(0) as f64;
    let fog = p.depth_cue.map(|d| Fog::new(d, dcoef, k0, bounds));
    let args = (
        &fr,
        &light_pass,
        &params[..],
        &light[..],
        (&lookups[..], &need[..]),
        &reach[..],
    );
    let early = p.max_opacity < 1.0;
    let run = (bounds, w, h, early, fog.as_ref());
    let grey = cv.is_grey().then(|| shading.grey()).flatten();
    let pixels = if let Some(shade) = grey {
        // Grey classes under grey light: one colour channel.
        let layout = Grey1 {
            t: p.table.entries.iter().map(|e| [e[0], e[3]]).collect(),
            shade,
        };
        Pixels::Grey(bands(&layout, args, p, run, f.axis))
    } else {
        let layout = Rgb {
            t: &p.table.entries,
            base: shading.base(),
            lit: shading.lit(),
        };
        Pixels::Rgba(bands(&layout, args, p, run, f.axis))
    };
    IntermediateImage::plain(w, h, pixels, bounds)
}

/// The content box, the image size, early termination and the fog, for [`bands`].
type Run<'a> = ([usize; 4], usize, usize, bool, Option<&'a Fog>);

/// The intermediate image's pixels: bands of scanlines in parallel, each through every
/// slice with its own shadow-buffer rows.
fn bands<L: Layout>(
    layout: &L,
    args: Band,
    p: &ShadowParams,
    run: Run,
    axis: usize,
) -> Vec<L::Pixel> {
    let ([_, _, v_lo, v_hi], w, h, early, fog) = run;
    let mut data = vec![L::Pixel::ZERO; w * h];
    if v_lo < v_hi {
        // One band per thread: each composites the light rows its scanlines read, and
        // neighbouring bands' rows overlap by the drift of the two shears over the slices,
        // so that more bands composite more light rows. Cut where the last frame's bands
        // would have taken equal times (`shadow_cuts`).
        let bands = rayon::current_num_threads().max(1);
        let rows = p.cuts.rows(axis, bands, v_lo, v_hi);
        let mut chunks = Vec::with_capacity(bands);
        let mut rest = &mut data[v_lo * w..v_hi * w];
        for r in rows.windows(2) {
            let (chunk, tail) = rest.split_at_mut((r[1] - r[0]) * w);
            chunks.push((r[0], chunk));
            rest = tail;
        }
        let times: Vec<Duration> = chunks
            .into_par_iter()
            .map(|(v0, chunk)| {
                let start = Instant::now();
                #[cfg(target_arch = "x86_64")]
                if p.avx2 {
                    assert!(
                        crate::cpu::avx2(),
                        "AVX2 bands asked for on a CPU without AVX2"
                    );
                    // SAFETY: the CPU has AVX2, BMI1 and BMI2 (just checked).
                    unsafe { band_avx2(layout, args, p, (chunk, w, v0), early) };
                } else {
                    each_band(layout, args, p, (chunk, w, v0), early);
                }
                #[cfg(not(target_arch = "x86_64"))]
                each_band(layout, args, p, (chunk, w, v0), early);
                if let Some(fog) = fog {
                    fog.apply(chunk, w, v0);
                }
                start.elapsed()
            })
            .collect();
        p.cuts.record(axis, &rows, &times);
    }
    data
}

/// [`run_band`] with or without early termination.
#[inline(always)]
fn each_band<L: Layout>(
    layout: &L,
    args: Band,
    p: &ShadowParams,
    (chunk, w, v0): (&mut [L::Pixel], usize, usize),
    early: bool,
) {
    if early {
        run_band::<L, true>(layout, args, p, chunk, w, v0);
    } else {
        run_band::<L, false>(layout, args, p, chunk, w, v0);
    }
}

/// [`each_band`] compiled for AVX2 (with BMI1 and BMI2): the same operations, in the same order,
/// as the baseline's, in fewer instructions (`crate::cpu`).
///
/// # Safety
/// The CPU has AVX2, BMI1 and BMI2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi1,bmi2")]
unsafe fn band_avx2<L: Layout>(
    layout: &L,
    args: Band,
    p: &ShadowParams,
    run: (&mut [L::Pixel], usize, usize),
    early: bool,
) {
    each_band(layout, args, p, run, early)
}

/// What a band reads: the frame, the light's opacities, the image's planes, the light's slices
/// front to back, per plane its lookup and the light slices in the buffer then, and the rows
/// the lookups reach (see [`run_band`]).
type Band<'a> = (
    &'a Frame<'a>,
    &'a LightPass,
    &'a [SliceParams],
    &'a [SliceParams],
    (&'a [Lookup], &'a [usize]),
    &'a [(isize, isize)],
);

/// The shadow-buffer rows a scanline reads (a row of zeros outside the buffer): the light's
/// opacity per ray.
type LightRows<'a> = (&'a [f32], &'a [f32]);

/// A shadow-buffer row holds its `lw` columns and this many more: one either side (buffer
/// column x is stored at x + 1, so that reads one ray beyond the buffer find zero) and four
/// more floats that the image's SSE loads of four floats may read past the last.
pub(super) const ROW_PAD: usize = 6;

/// [`composite_shadowed`] supersampled within slices `s` times (as
/// [`super::composite_supersampled`]): each phase composites its own shadow buffer, the
/// light's space being the same for all.
pub fn composite_shadowed_supersampled(
    cv: &ClassifiedVolume,
    enc: &Encodings,
    f: &Factorization,
    p: &ShadowParams,
    s: usize,
) -> IntermediateImage {
    // As `composite_supersampled`: planes beyond the outer slices need a margin of two.
    let margin = if p.planes > 1 {
        2
    } else if s > 1 {
        1
    } else {
        return composite_shadowed(cv, enc, f, p);
    };
    super::supersample::supersampled(f, s.max(1), margin, |phase| {
        Some(composite_shadowed(cv, enc, phase, p))
    })
    .expect("a shadowed frame is never abandoned")
}

/// The light's early termination where the image has none: the opacity past which a light
/// ray takes no more (what it leaves out of a sample's light is under 1/1000).
pub const LIGHT_OPAQUE: f32 = 0.999;

/// The spans of row `j` (if it exists) of slice `k`, cut when there is a cut.
#[inline(always)]
fn row_spans<'s>(fr: &'s Frame, j: isize, k: usize, buf: &'s mut Vec<Span>) -> &'s [Span] {
    let nj = fr.rle.n()[1] as isize;
    if j < 0 || j >= nj {
        return &[];
    }
    let spans = fr.rle.row(j as usize, k);
    match fr.cut {
        None => spans,
        Some(c) => c.cut(spans, j as usize, k, ALL, buf),
    }
}

/// Composites the scanlines `v0 ..` of `chunk` (whole rows of width `w`) through every
/// slice, with the band's own shadow-buffer rows. `reach[n]`: the least and greatest row
/// shift `fy` of image slices `n ..` (the light rows the band still reads from slice n on).
#[inline(always)]
fn run_band<L: Layout, const EARLY: bool>(
    layout: &L,
    (fr, light_pass, params, light, (lookups, need), reach): Band,
    p: &ShadowParams,
    chunk: &mut [L::Pixel],
    w: usize,
    v0: usize,
) {
    let rows = chunk.len() / w;
    if reach.is_empty() || rows == 0 {
        return;
    }
    let [lw, lh] = p.light.size;
    // The light rows the band's scanlines read from slice n on, within the buffer.
    let window = |n: usize| {
        let (lo, hi) = reach[n];
        (
            (v0 as isize + lo).max(0),
            ((v0 + rows - 1) as isize + hi + 2).min(lh as isize),
        )
    };
    let (l0, l1) = window(0);
    // Shadow-buffer rows l0 .. l1 (see `ROW_PAD`).
    let sw = lw + ROW_PAD;
    let mut shadow = vec![0f32; (l1 - l0).max(0) as usize * sw];
    let zeros = vec![0f32; sw];
    let taps = fr.rle.row_taps();
    // The light's and the image's slices from the row pairs' pixel runs where there is no cut.
    let pairs = fr.pairs;
    let stride = opaque_words(w);
    let mut opaque = vec![0u64; if EARLY { rows * stride } else { 0 }];
    // The light's own early termination, always on: buffer pixels past its threshold
    // (`light_pass.max_opacity`) take no more.
    let lstride = opaque_words(sw);
    let mut lopaque = vec![0u64; (l1 - l0).max(0) as usize * lstride];
    let (mut buf_a, mut buf_b, mut buf_c, mut buf_d) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut added = 0;
    for (n, sp) in params.iter().enumerate() {
        for ls in &light[added..need[n].max(added)] {
            let (q0, q1) = window(n);
            let (j0, j1) = ls.rows;
            let (q0, q1) = (
                q0.max(l0).max((ls.vj0 + j0) as isize),
                q1.min(l1).min((ls.vj0 + j1 + 1) as isize),
            );
            let light_pairs = if pairs {
                fr.rle.slice_pairs(ls.k)
            } else {
                None
            };
            for q in q0..q1 {
                let b = q as usize - ls.vj0;
                let r = (q - l0) as usize;
                let srow = &mut shadow[r * sw..(r + 1) * sw];
                let bits = &mut lopaque[r * lstride..(r + 1) * lstride];
                let (alpha, m) = (&light_pass.alpha[..], light_pass.max_opacity);
                if let Some(lp) = &light_pairs {
                    let runs = lp.at(b);
                    if !runs.0.is_empty() {
                        // SAFETY: `composite_shadowed` checked that the light's table covers
                        // the largest class stored.
                        unsafe { shadow_light::pairs_row(alpha, taps, ls, srow, bits, runs, m) };
                    }
                    continue;
                }
                let ra = row_spans(fr, b as isize - 1, ls.k, &mut buf_a);
                let rb = row_spans(fr, b as isize, ls.k, &mut buf_b);
                if !(ra.is_empty() && rb.is_empty()) {
                    light_row(fr, alpha, ls, srow, bits, [ra, rb], m);
                }
            }
        }
        added = added.max(need[n]);
        let lk = lookups[n];
        let (j0, j1) = sp.rows;
        let vlo = v0.max(sp.vj0 + j0);
        let vhi = (v0 + rows).min(sp.vj0 + j1 + 1);
        let image_pairs = if pairs && sp.k2.is_none() {
            fr.rle.slice_pairs(sp.k)
        } else {
            None
        };
        for v in vlo..vhi {
            let b = (v - sp.vj0) as isize;
            let r = v - v0;
            let srow = |q: isize| {
                if (l0..l1).contains(&q) {
                    &shadow[(q - l0) as usize * sw..][..sw]
                } else {
                    &zeros[..]
                }
            };
            let q = v as isize + lk.fy;
            let light_rows = (srow(q), srow(q + 1));
            let (row, bits) = (
                &mut chunk[r * w..(r + 1) * w],
                if EARLY {
                    &mut opaque[r * stride..(r + 1) * stride]
                } else {
                    &mut []
                },
            );
            if let Some(ip) = &image_pairs {
                let runs = ip.at(b as usize);
                if !runs.0.is_empty() {
                    pair_row::<L, EARLY>(layout, fr, sp, (lk, light_rows), runs, row, bits);
                }
                continue;
            }
            let ra = row_spans(fr, b - 1, sp.k, &mut buf_a);
            let rb = row_spans(fr, b, sp.k, &mut buf_b);
            if let Some(k2) = sp.k2 {
                // A plane between two slices: rows j − 1 and j of both.
                let rc = row_spans(fr, b - 1, k2, &mut buf_c);
                let rd = row_spans(fr, b, k2, &mut buf_d);
                if [ra, rb, rc, rd].iter().any(|r| !r.is_empty()) {
                    let rows4 = [ra, rb, rc, rd];
                    image_row::<L, EARLY, 4>(layout, fr, sp, (lk, light_rows), rows4, row, bits);
                }
                continue;
            }
            if ra.is_empty() && rb.is_empty() {
                continue;
            }
            image_row::<L, EARLY, 2>(layout, fr, sp, (lk, light_rows), [ra, rb], row, bits);
        }
    }
}

/// Walks the pixels one plane's voxel rows (`rows`: j − 1 and j of a slice, and of the next
/// slice for a plane between two) feed, as `scan_rows` does:
/// pixel `a` (intermediate pixel `u0 + a`) has the left-hand taps of voxel a − 1 and the
/// right-hand ones of voxel a of both rows (`tap` of a packed voxel, `zero` outside the
/// spans), the right-hand ones carried over as the next pixel's left-hand ones; with
/// `EARLY`, pixels whose bit is set in `bits` are jumped over a word at a time. `body` gets
/// the intermediate pixel and the taps, and returns whether the pixel became opaque.
/// `bases`: where each row's slice's voxels start (`RleVolume::voxel_base`).
#[inline(always)]
fn walk<T: Copy, const EARLY: bool, const R: usize>(
    rows: [&[Span]; R],
    bases: [usize; R],
    u0: usize,
    bits: &mut [u64],
    zero: T,
    tap: impl Fn(usize) -> T,
    mut body: impl FnMut(usize, [T; R], [T; R]) -> bool,
) {
    let mut idx = [0usize; R];
    let mut cur: [Cursor; R] = std::array::from_fn(|r| Cursor::at(rows[r], 0, bases[r]));
    let limit = last_pixel(&rows);
    let at = |c: &Cursor, i: usize| {
        if c.has(i) {
            tap(c.off.wrapping_add(i))
        } else {
            zero
        }
    };
    let (mut a, mut last, mut carry) = (0usize, FAR, [zero; R]);
    loop {
        let mut next = FAR;
        for r in 0..R {
            while cur[r].end < a {
                idx[r] += 1;
                cur[r] = Cursor::at(rows[r], idx[r], bases[r]);
            }
            next = next.min(cur[r].start);
        }
        if next >= FAR {
            break;
        }
        a = a.max(next);
        let u = u0 + a;
        if EARLY {
            let o = next_open(bits, u);
            if o != u {
                a = o - u0;
                if a > limit {
                    break;
                }
                continue;
            }
        }
        let left = if last.wrapping_add(1) == a {
            carry
        } else {
            let l = a.wrapping_sub(1);
            each(|r| at(&cur[r], l))
        };
        let right: [T; R] = each(|r| at(&cur[r], a));
        carry = right;
        last = a;
        if body(u, left, right) && EARLY {
            bits[u / 64] |= 1 << (u % 64);
        }
        a += 1;
    }
}

/// One light slice's voxel rows b − 1 and b (`rows`, cut) into shadow-buffer row `row`
/// from their spans, as [`shadow_light::pairs_row`] does from the pixel runs: the same sums
/// in the same order, rays past `max_opacity` skipped (and their bits set in `opaque`).
#[inline(always)]
fn light_row(
    fr: &Frame,
    alpha: &[f32],
    p: &SliceParams,
    row: &mut [f32],
    opaque: &mut [u64],
    rows: [&[Span]; 2],
    max_opacity: f32,
) {
    let classes = fr.rle.classes();
    let w = &p.aw;
    walk::<f32, true, 2>(
        rows,
        [fr.rle.voxel_base(p.k); 2],
        p.ui0,
        opaque,
        0.0,
        |q| alpha[classes[q] as usize],
        |u, l, r| {
            let mut s = l[0] * w[0][0] + r[0] * w[0][1];
            s += l[1] * w[1][0];
            s += r[1] * w[1][1];
            let o = &mut row[u];
            *o += (1.0 - *o) * s;
            *o >= max_opacity
        },
    );
}

/// Composites one plane's voxel rows (j − 1 and j of its slice, R = 2; and of the next slice
/// for a plane between two, R = 4) into intermediate scanline `row`, the shadow light's
/// share of each sample scaled by its transmittance, read from the shadow-buffer rows
/// `light_rows`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn image_row<L: Layout, const EARLY: bool, const R: usize>(
    layout: &L,
    fr: &Frame,
    sp: &SliceParams,
    (lk, light_rows): (Lookup, LightRows),
    rows: [&[Span]; R],
    row: &mut [L::Pixel],
    opaque: &mut [u64],
) {
    let rle = fr.rle;
    let g = lk.weights();
    let (aw, cw) = (&sp.aw, &sp.cw);
    // Rows 0 and 1 are of slice k, 2 and 3 (a plane between two) of slice k2.
    let bases = std::array::from_fn(|r| match (r, sp.k2) {
        (2.., Some(k2)) => rle.voxel_base(k2),
        _ => rle.voxel_base(sp.k),
    });
    walk::<L::Tap, EARLY, R>(
        rows,
        bases,
        sp.ui0,
        opaque,
        L::ZERO,
        |q| layout.tap(rle, q),
        |u, l, r| {
            let (smp, lit) = L::sample(&l, &r, aw, cw);
            if smp[3] <= 0.0 {
                return false;
            }
            let smp = lit_by(smp, lit, light_rows, lk.column(u), &g);
            row[u].over(smp) >= fr.max_opacity
        },
    );
}

/// [`image_row`] from the row pair's pixel runs (as the classic compositor's
/// `scan_pairs`): each pixel of a run decodes its two right-hand taps from the rows' tap
/// arrays and takes the previous pixel's as its left-hand ones; open pixels a stretch at a
/// time.
#[inline(always)]
fn pair_row<L: Layout, const EARLY: bool>(
    layout: &L,
    fr: &Frame,
    sp: &SliceParams,
    (lk, (top, bottom)): (Lookup, LightRows),
    (runs, base): (&[PairRun], [usize; 2]),
    row: &mut [L::Pixel],
    opaque: &mut [u64],
) {
    let taps = fr.rle.row_taps();
    // The buffer's bilinear weights, the same for the whole slice.
    let g = lk.weights();
    let dec = |(a, b): ([u16; 2], [u16; 2])| [layout.decode(a[0], a[1]), layout.decode(b[0], b[1])];
    let (aw, cw) = (&sp.aw, &sp.cw);
    let mut a = 0usize;
    for run in runs {
        let (s, e) = (run.start as usize, (run.start + run.len) as usize);
        if e <= a {
            continue;
        }
        let (t0, t1) = (
            base[0] + run.taps[0] as usize,
            base[1] + run.taps[1] as usize,
        );
        let n = e - s;
        let (ru, rd) = (&taps[t0..t0 + n], &taps[t1..t1 + n]);
        let tap = |x: usize| (ru[x - s], rd[x - s]);
        let mut x = a.max(s);
        let mut left = if x > s { dec(tap(x - 1)) } else { [L::ZERO; 2] };
        while x < e {
            let u = sp.ui0 + x;
            let end = match stretch_end::<EARLY>(opaque, u, x, e) {
                Ok(end) => end,
                Err(o) => {
                    x = o - sp.ui0;
                    if x < e {
                        left = dec(tap(x - 1));
                    }
                    continue;
                }
            };
            let (q0, q1) = (x - s, end - s);
            let stretch = (&ru[q0..q1], &rd[q0..q1], &mut row[u..sp.ui0 + end]);
            let light = ((top, bottom), lk.column(u), &g);
            let bit = 1u64 << (u % 64);
            let newly =
                layout.stretch::<EARLY>(&mut left, stretch, light, (aw, cw), fr.max_opacity, bit);
            if EARLY {
                opaque[u / 64] |= newly;
            }
            x = end;
        }
        a = x;
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{self, bits};
    use super::*;
    use crate::shading::Light;
    use crate::{Axis, Scene};

    /// The grey layout's stretches (two pixels at a time on SSE lanes on x86-64) give the
    /// bits of the one-pixel loop: the pixels, the opaque bits and the carried taps, on
    /// random tables, weights, buffer rows and stretches of 1 to 13 pixels.
    #[test]
    fn the_grey_stretches_have_the_bits_of_the_one_pixel_loop() {
        let mut rnd = test_support::values(7);
        let flat = |v: &[Grey]| -> Vec<u32> { v.iter().flatten().map(|x| x.to_bits()).collect() };
        let (mut compared, mut changed, mut opaque_bits) = (0, 0, 0u32);
        for round in 0..4000 {
            let layout = Grey1 {
                t: (0..37).map(|_| [rnd(), rnd()]).collect(),
                shade: (0..23).map(|_| [rnd(), rnd(), rnd(), rnd()]).collect(),
            };
            let idx = |v: f32, n: usize| ((v * n as f32) as usize).min(n - 1) as u16;
            let n = 1 + round % 13;
            let mut tap = || [idx(rnd(), 37), idx(rnd(), 23)];
            let up: Vec<[u16; 2]> = (0..n).map(|_| tap()).collect();
            let down: Vec<[u16; 2]> = (0..n).map(|_| tap()).collect();
            let (lu, ld) = (tap(), tap());
            let mut w4 = || std::array::from_fn(|_| [rnd(), rnd()]);
            let (cw, aw): ([[f32; 2]; 4], [[f32; 2]; 4]) = (w4(), w4());
            let g: [f32; 4] = std::array::from_fn(|_| rnd() * 0.5);
            // Buffer rows with a few columns either side of the stretch's (and the padding
            // the SSE loads read).
            let i0 = round % 3;
            let mut row = || -> Vec<f32> { (0..i0 + n + ROW_PAD).map(|_| rnd()).collect() };
            let (top, bottom) = (row(), row());
            let px: Vec<Grey> = (0..n).map(|_| [rnd() * 0.5, rnd() * 0.9]).collect();
            let (max_opacity, bit) = (0.5 + rnd() * 0.5, 1u64 << (round % (64 - n)));
            for left in [None, Some((lu, ld))] {
                let left0 = match left {
                    None => [[0.0; 4]; 2],
                    Some((a, b)) => [layout.decode(a[0], a[1]), layout.decode(b[0], b[1])],
                };
                let light = ((&top[..], &bottom[..]), i0, &g);
                let (mut la, mut lb) = (left0, left0);
                let (mut a, mut b) = (px.clone(), px.clone());
                let sa = (&up[..], &down[..], &mut a[..]);
                let na = layout.stretch::<true>(&mut la, sa, light, (&aw, &cw), max_opacity, bit);
                let sb = (&up[..], &down[..], &mut b[..]);
                let nb = one_by_one::<Grey1, true>(
                    &layout,
                    &mut lb,
                    sb,
                    light,
                    (&aw, &cw),
                    max_opacity,
                    bit,
                );
                assert_eq!(flat(&a), flat(&b), "round {round}: pixels");
                assert_eq!(na, nb, "round {round}: opaque bits");
                let lbits = |l: &[[f32; 4]; 2]| {
                    l.as_flattened()
                        .iter()
                        .map(|x| x.to_bits())
                        .collect::<Vec<_>>()
                };
                assert_eq!(lbits(&la), lbits(&lb), "round {round}: carried taps");
                changed += usize::from(flat(&a) != flat(&px));
                // Without early termination: the same pixels, no bits.
                let mut c = px.clone();
                let mut lc = left0;
                let sc = (&up[..], &down[..], &mut c[..]);
                let nc = layout.stretch::<false>(&mut lc, sc, light, (&aw, &cw), max_opacity, bit);
                assert_eq!(
                    (flat(&c), nc),
                    (flat(&a), 0),
                    "round {round}: no early termination"
                );
                compared += 1;
                opaque_bits += na.count_ones();
            }
        }
        // Both outcomes of the threshold were met often.
        // Nearly every stretch composited something (a sample can be zero by chance).
        assert!(
            compared == 8000 && changed > 7_900 && opaque_bits > 5_000,
            "{changed} {opaque_bits}"
        );
    }

    /// A shadowed frame's parts for `composite_shadowed`, as the renderer makes them.
    struct Parts {
        table: ViewTable,
        light_table: ViewTable,
        shading: ShadowShading,
        light: LightShear,
    }

    /// The image does not depend on how the scanlines are cut into bands: one to five
    /// threads (bands), cut evenly and then where made-up band times move the cuts, give the
    /// same bits, each band compositing the light rows it reads.
    #[test]
    fn the_bands_cut_anywhere_give_the_same_image() {
        let sc = Scene::demo();
        let (_, r) = sc.renderer().unwrap();
        let settings = sc.settings().unwrap();
        let mut lighting = settings.lighting.clone().expect("the demo is lit");
        lighting.lights = vec![Light {
            direction: [0.4, -0.6, 1.0],
            color: [1.0; 3],
        }];
        let f = r
            .factorize(&sc.view().unwrap().rotated(Axis::X, 25.0))
            .unwrap();
        let light = f
            .light_shear(lighting.lights[0].direction, r.classified().spacing())
            .unwrap();
        let parts = Parts {
            table: r.classified().view_table(settings.mode, f.sample_ratio),
            light_table: r.classified().view_table(settings.mode, light.sample_ratio),
            shading: ShadowShading::new(&lighting, 0, f.rotation),
            light,
        };
        let image = |threads: usize, cuts: &BandCuts| {
            let p = ShadowParams {
                table: &parts.table,
                light_table: &parts.light_table,
                shading: &parts.shading,
                light: &parts.light,
                bias: 2,
                planes: 1,
                depth_cue: settings.depth_cue,
                max_opacity: 0.95,
                clip: None,
                avx2: crate::cpu::avx2(),
                cuts,
            };
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let i = composite_shadowed(r.classified(), r.encodings(), &f, &p);
                (bits(&i), i.bounds)
            })
        };
        let (one, [_, _, lo, hi]) = image(1, &BandCuts::default());
        assert!(one.iter().filter(|&&x| x != 0).count() > 10_000);
        for threads in 2..=5 {
            let cuts = BandCuts::default();
            assert!(
                image(threads, &cuts).0 == one,
                "{threads} even bands differ"
            );
            // The first band made to look slow, then the last: the cuts move each way.
            for slow in [0, threads - 1] {
                let rows = cuts.rows(f.axis, threads, lo, hi);
                let times: Vec<Duration> = (0..threads)
                    .map(|b| Duration::from_millis(if b == slow { 40 } else { 1 }))
                    .collect();
                cuts.record(f.axis, &rows, &times);
                let moved = cuts.rows(f.axis, threads, lo, hi);
                assert_ne!(moved, rows);
                assert!(
                    image(threads, &cuts).0 == one,
                    "{threads} bands at {moved:?} differ"
                );
            }
        }
    }

    /// The bands compiled for AVX2 give the baseline's bits: grey and colour light, early
    /// termination on and off, planes between slices, supersampled, under a crop (skipped
    /// where the CPU has no AVX2).
    #[test]
    fn the_avx2_shadowed_bands_composite_the_bits_of_the_baseline_ones() {
        if !crate::cpu::avx2() {
            eprintln!("no AVX2 here: nothing to compare");
            return;
        }
        let sc = Scene::demo();
        let (vol, r) = sc.renderer().unwrap();
        let settings = sc.settings().unwrap();
        let mut lighting = settings.lighting.clone().expect("the demo is lit");
        lighting.lights = vec![Light {
            direction: [-0.5, -0.3, 1.0],
            color: [1.0; 3],
        }];
        let mut coloured = lighting.clone();
        coloured.lights[0].color = [1.0, 0.6, 0.3];
        let cut = Cut::new(
            crate::clip::Clip {
                crop: Some(crate::clip::Crop::parse("10:100,:,20:").unwrap()),
                planes: vec![],
            }
            .voxels(vol.dims(), vol.spacing())
            .unwrap()
            .unwrap(),
        );
        let v0 = sc.view().unwrap();
        let (mut compared, mut runs) = (0, 0);
        for v in [v0.clone(), v0.rotated(Axis::Y, 20.0)] {
            let f = r.factorize(&v).unwrap();
            for lit in [&lighting, &coloured] {
                let light = f
                    .light_shear(lit.lights[0].direction, r.classified().spacing())
                    .unwrap();
                for (max_opacity, planes, ss, clip) in [
                    (0.95, 1, 1, None),
                    (1.0, 1, 1, None),
                    (0.95, 2, 1, None),
                    (0.95, 1, 2, None),
                    (0.95, 1, 1, Some(&cut)),
                ] {
                    let parts = Parts {
                        table: r
                            .classified()
                            .view_table(settings.mode, f.sample_ratio / planes as f64),
                        light_table: r.classified().view_table(settings.mode, light.sample_ratio),
                        shading: ShadowShading::new(lit, 0, f.rotation),
                        light: light.clone(),
                    };
                    let cuts = BandCuts::default();
                    let p = |avx2| ShadowParams {
                        table: &parts.table,
                        light_table: &parts.light_table,
                        shading: &parts.shading,
                        light: &parts.light,
                        bias: 2,
                        planes,
                        depth_cue: settings.depth_cue,
                        max_opacity,
                        clip,
                        avx2,
                        cuts: &cuts,
                    };
                    let (cv, enc) = (r.classified(), r.encodings());
                    let a = composite_shadowed_supersampled(cv, enc, &f, &p(false), ss);
                    let b = composite_shadowed_supersampled(cv, enc, &f, &p(true), ss);
                    assert_eq!(a.bounds, b.bounds);
                    let (a, b) = (bits(&a), bits(&b));
                    assert!(
                        a == b,
                        "AVX2 and baseline differ ({max_opacity}, {planes}, {ss})"
                    );
                    compared += a.iter().filter(|&&x| x != 0).count();
                    runs += 1;
                }
            }
        }
        assert!(
            runs == 20 && compared > 50_000,
            "{runs} runs, {compared} pixels"
        );
    }
}
