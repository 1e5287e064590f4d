//! Compositing a perspective view's slices ([`PerspectiveFactorization`]): each slice scaled
//! about the eye as well as sheared, so a slice's voxels no longer land one per intermediate
//! pixel and one set of bilinear weights per slice no longer serves. Per slice and
//! intermediate row, the row pair it samples comes as runs of voxel columns (the encoding's
//! pair runs and row taps, as the orthographic compositor reads them; built from the rows'
//! spans where the encoding has none); each pixel a run reaches blends its column's four taps
//! with its own weights, the taps decoded when the pixels step onto a new column (a column
//! serves a pixel or more: no slice is shrunk). Pixels already opaque are skipped (early ray
//! termination), and a row whose runs reach only opaque pixels is left before any decoding;
//! pixels no run reaches are never visited. Grey scenes composite grey and opacity, two
//! channels.
//!
//! Opacity correction follows the ray: the distance between two slices along a ray from the
//! eye grows with the ray's angle to the principal axis, so each voxel column's colours come
//! from the view table of the ray through the column's middle (the tables are a few ratios
//! apart across the image, [`PerspectiveParams::tables`]). Depth cueing is exact per sample:
//! depth is affine in the intermediate position on each slice, so the fog factor is one
//! multiplication per pixel.
//!
//! The bands of intermediate rows composite in parallel, each through every slice.

use std::sync::atomic::{AtomicBool, Ordering};

use rayon::prelude::*;

use super::{IntermediateImage, Pixels};
use crate::factor::PerspectiveFactorization;
use crate::rle::{merge_intervals, RleVolume, Span};
use crate::sample;
use crate::shading::DepthCue;

/// Intermediate rows per band: each band decodes the voxel rows its rows sample, so a
/// voxel row that feeds two bands is decoded twice; eight rows keep that small and the bands
/// many enough to balance over the threads.
const BAND_ROWS: usize = 8;

/// How voxels are shaded, and so whether the image is grey.
#[derive(Clone, Copy)]
pub enum Shade<'a> {
    /// Unlit, colours as the tables have them (RGBA).
    None,
    /// Unlit, every colour grey: the image is grey and opacity.
    NoneGrey,
    /// Lit: `[[D_r, D_g, D_b, 0], [S_r, S_g, S_b, 0]]` per normal index (RGBA).
    Rgba(&'a [[[f32; 4]; 2]]),
    /// Lit, every colour and light grey: `[D, S]` per normal index.
    Grey(&'a [[f32; 2]]),
}

impl Shade<'_> {
    fn grey(&self) -> bool {
        matches!(self, Shade::NoneGrey | Shade::Grey(_))
    }
}

/// A pixel of the perspective compositor: premultiplied RGBA, or grey and opacity.
trait Chan: Copy + Default + Send + Sync {
    /// A voxel's colour from its table entry (premultiplied RGBA) and shading.
    fn decode(e: [f32; 4], shade: &Shade, normal: u16) -> Self;
    /// The opacity.
    fn alpha(self) -> f32;
    /// `a + (b − a)·t`, every channel.
    fn lerp(a: Self, b: Self, t: f32) -> Self;
    /// `px += (1 − A)·c`, the colour also times the fog factor `g`.
    fn over(px: &mut Self, c: Self, g: f32);
    /// The intermediate image's pixels.
    fn image(data: Vec<Self>) -> Pixels;
}

impl Chan for [f32; 4] {
    #[inline(always)]
    fn decode(e: [f32; 4], shade: &Shade, n: u16) -> Self {
        match shade {
            Shade::Rgba(sh) => sample::shade(e, &sh[n as usize]),
            _ => e,
        }
    }
    #[inline(always)]
    fn alpha(self) -> f32 {
        self[3]
    }
    #[inline(always)]
    fn lerp(a: Self, b: Self, t: f32) -> Self {
        std::array::from_fn(|c| a[c] + (b[c] - a[c]) * t)
    }
    #[inline(always)]
    fn over(px: &mut Self, c: Self, g: f32) {
        let t = 1.0 - px[3];
        let tg = t * g;
        px[0] += tg * c[0];
        px[1] += tg * c[1];
        px[2] += tg * c[2];
        px[3] += t * c[3];
    }
    fn image(data: Vec<Self>) -> Pixels {
        Pixels::Rgba(data)
    }
}

impl Chan for [f32; 2] {
    #[inline(always)]
    fn decode(e: [f32; 4], shade: &Shade, n: u16) -> Self {
        match shade {
            Shade::Grey(sh) => {
                let s = sh[n as usize];
                [e[0] * s[0] + e[3] * s[1], e[3]]
            }
            _ => [e[0], e[3]],
        }
    }
    #[inline(always)]
    fn alpha(self) -> f32 {
        self[1]
    }
    #[inline(always)]
    fn lerp(a: Self, b: Self, t: f32) -> Self {
        [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]
    }
    #[inline(always)]
    fn over(px: &mut Self, c: Self, g: f32) {
        let t = 1.0 - px[1];
        px[0] += t * g * c[0];
        px[1] += t * c[1];
    }
    fn image(data: Vec<Self>) -> Pixels {
        Pixels::Grey(data)
    }
}

/// What a perspective composite reads besides the encoding.
pub struct PerspectiveParams<'a> {
    /// View tables (premultiplied, opacity-corrected RGBA per class, each as long as the
    /// encoding has classes) one after another, for ratios whose squares are evenly spaced
    /// over `ratio_sq` (one table when the image's rays all cross the slices at one distance).
    pub tables: &'a [[f32; 4]],
    /// How many tables `tables` holds (at least one).
    pub n_tables: usize,
    /// The smallest and largest squared slice distance over the image
    /// ([`PerspectiveFactorization::ratio_sq_range`]).
    pub ratio_sq: [f64; 2],
    /// Shading per normal index.
    pub shade: Shade<'a>,
    /// Depth cueing.
    pub depth_cue: Option<DepthCue>,
    /// Early ray termination threshold (1: off).
    pub max_opacity: f32,
    /// Intermediate-image samples per reference-slice voxel along each axis.
    pub supersample: usize,
    /// Set when the frame is no longer wanted: the bands not yet started are left empty.
    pub cancel: Option<&'a AtomicBool>,
}

/// Composites `rle`'s slices for the perspective view `f` into an intermediate image whose
/// pixel (U, V) lies at (U/s, V/s) of `f`'s (s the supersampling; warp with
/// [`PerspectiveFactorization::warp`] scaled by 1/s).
pub fn composite_perspective(
    rle: &RleVolume,
    f: &PerspectiveFactorization,
    p: &PerspectiveParams,
) -> IntermediateImage {
    if p.shade.grey() {
        composite_as::<[f32; 2]>(rle, f, p)
    } else {
        composite_as::<[f32; 4]>(rle, f, p)
    }
}

fn composite_as<T: Chan>(
    rle: &RleVolume,
    f: &PerspectiveFactorization,
    p: &PerspectiveParams,
) -> IntermediateImage {
    let s = p.supersample.max(1);
    let (w, h) = (f.inter_size[0] * s, f.inter_size[1] * s);
    let mut data = vec![T::default(); w * h];
    let slices: Vec<SliceMap> = f
        .slice_order()
        .map(|k| SliceMap::new(rle, f, p, k, s))
        .collect();
    data.par_chunks_mut(w * BAND_ROWS)
        .enumerate()
        .for_each(|(b, band)| {
            let rows = band.len() / w;
            if p.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
                return;
            }
            let mut band = Band {
                rle,
                f,
                p,
                width: w,
                v0: b * BAND_ROWS,
                pixels: band,
                pair: PairCache::default(),
                next: (0..rows).flat_map(|_| 0..=w as u32).collect(),
            };
            for m in &slices {
                band.slice(m);
            }
        });
    IntermediateImage {
        width: w,
        height: h,
        pixels: T::image(data),
        bounds: [0, w, 0, h],
        sampling: (s, 0),
    }
}

/// Where one slice lands in the (supersampled) intermediate image.
struct SliceMap {
    k: usize,
    /// Scale: intermediate pixels per voxel.
    scale: f64,
    /// Offset: voxel (i, j) lands at `scale·(i, j) + offset`.
    offset: [f64; 2],
    /// Depth `[du, dv, d0]` in supersampled pixels.
    depth: [f64; 3],
    /// The unscaled scale and offset, for the rays' ratios.
    base: (f64, [f64; 2]),
    /// The fog factor's ratio from one pixel to the next along a row (1 without fog).
    fog_step: f64,
    /// The rows of voxels that hold the slice's non-transparent ones, `[j_lo, j_hi)` (empty
    /// for an empty slice).
    rows: (usize, usize),
}

impl SliceMap {
    fn new(
        rle: &RleVolume,
        f: &PerspectiveFactorization,
        p: &PerspectiveParams,
        k: usize,
        s: usize,
    ) -> Self {
        let s = s as f64;
        let (sk, o) = (f.scale(k), f.slice_offset(k));
        let d = f.depth_plane(k);
        let depth = [d[0] / s, d[1] / s, d[2]];
        let [i_lo, i_hi, j_lo, j_hi] = rle.slice_box(k).map(|x| x as usize);
        SliceMap {
            k,
            scale: sk * s,
            offset: [o[0] * s, o[1] * s],
            depth,
            base: (sk, o),
            fog_step: p.depth_cue.map_or(1.0, |dc| (-dc.density * depth[0]).exp()),
            rows: if i_lo < i_hi && j_lo < j_hi {
                (j_lo, j_hi)
            } else {
                (0, 0)
            },
        }
    }
}

/// The pixels `p` in `0..limit` along one axis whose sample `(p − offset)/scale` lies in the
/// voxel interval `(a, b)`, half-open.
#[inline]
fn reach(offset: f64, scale: f64, (a, b): (f64, f64), limit: usize) -> (usize, usize) {
    // Floor and ceiling by truncation and a correction (no libm call: the positions are
    // pixel coordinates, far inside i64).
    let (x, y) = (offset + scale * a, offset + scale * b);
    let (tx, ty) = (x as i64, y as i64);
    let lo = tx + 1 - i64::from(tx as f64 > x);
    let hi = ty + i64::from((ty as f64) < y);
    (lo.max(0) as usize, (hi.max(0) as usize).min(limit))
}

/// A run of a row pair's voxel columns (as [`crate::rle::PairRun`]'s): column p's taps are
/// voxels p − 1 and p of both rows, and a run holds the columns whose taps are not all
/// transparent, `start .. start + len`; `taps[r]` is where column `start`'s right-hand tap of
/// row r (0: j0, 1: j0 + 1) lies in the tap array, the next columns' following it.
#[derive(Clone, Copy)]
struct Run {
    start: usize,
    len: usize,
    taps: [usize; 2],
}

/// The runs of the current pair of voxel rows and the pixels they reach.
#[derive(Default)]
struct PairCache {
    /// The first of the two rows (none at a slice's start).
    of: Option<isize>,
    runs: Vec<Run>,
    /// Per run, the row's pixels its columns reach (in order and disjoint).
    pixels: Vec<(usize, usize)>,
    /// The taps when the encoding holds no pair runs (built from the rows' spans).
    taps: Vec<[u16; 2]>,
}

/// One band of intermediate rows while it composites.
struct Band<'a, 'b, T> {
    rle: &'a RleVolume,
    f: &'a PerspectiveFactorization,
    p: &'a PerspectiveParams<'a>,
    width: usize,
    v0: usize,
    pixels: &'b mut [T],
    pair: PairCache,
    /// Per row of the band, its opaque-pixel links ([`find`]): `width + 1` entries a row.
    next: Vec<u32>,
}

impl<T: Chan> Band<'_, '_, T> {
    /// Composites slice `m` into the band's rows.
    fn slice(&mut self, m: &SliceMap) {
        let rows = self.pixels.len() / self.width;
        let (j_lo, j_hi) = m.rows;
        if j_lo >= j_hi {
            return;
        }
        // Rows whose sample y = (V − o_j)/scale lies in (j_lo − 1, j_hi): the others' taps
        // are all transparent.
        let (lo, hi) = reach(
            m.offset[1],
            m.scale,
            (j_lo as f64 - 1.0, j_hi as f64),
            self.v0 + rows,
        );
        let lo = lo.max(self.v0);
        self.pair.of = None;
        for v in lo..hi {
            let y = (v as f64 - m.offset[1]) / m.scale;
            // y > −1: the floor by truncation of y + 1.
            let j1 = (y + 1.0) as isize;
            let fy = (y + 1.0 - j1 as f64) as f32;
            self.row(v, j1 - 1, fy, m);
        }
    }

    /// The runs of voxel rows `j0` and `j0 + 1` of slice `m` and the pixels they reach, into
    /// `self.pair`; kept while the next intermediate rows sample the same two rows. From the
    /// encoding's pair runs and row taps where it has them, else built from the rows' spans.
    fn pair_runs(&mut self, j0: isize, m: &SliceMap) {
        if self.pair.of == Some(j0) {
            return;
        }
        let pc = &mut self.pair;
        pc.of = Some(j0);
        pc.runs.clear();
        pc.pixels.clear();
        let rle = self.rle;
        let nj = rle.n()[1] as isize;
        if rle.has_pairs() {
            let (runs, base) = rle.pair_runs((j0 + 1) as usize, m.k);
            pc.runs.extend(runs.iter().map(|r| Run {
                start: r.start as usize,
                len: r.len as usize,
                taps: [base[0] + r.taps[0] as usize, base[1] + r.taps[1] as usize],
            }));
        } else {
            pair_runs_from_spans(
                [0, 1].map(|d| {
                    let j = j0 + d;
                    if (0..nj).contains(&j) {
                        rle.row(j as usize, m.k)
                    } else {
                        &[]
                    }
                }),
                rle.slice_voxels(m.k),
                &mut pc.runs,
                &mut pc.taps,
            );
        }
        let w = self.width;
        pc.pixels.extend(pc.runs.iter().map(|r| {
            // Column p is sampled where x + 1 lies in [p, p + 1) (x = (u − o)/scale).
            let (a, b) = (r.start as f64 - 1.0, (r.start + r.len) as f64 - 1.0);
            reach(m.offset[0], m.scale, (a, b), w)
        }));
    }

    /// Composites intermediate row `v`, which samples voxel rows `j0` and `j0 + 1` at weight
    /// `fy` toward the second. With early termination, a row whose runs
    /// reach only opaque pixels is left at once.
    fn row(&mut self, v: usize, j0: isize, fy: f32, m: &SliceMap) {
        let w = self.width;
        self.pair_runs(j0, m);
        let max_a = self.p.max_opacity;
        let early = max_a < 1.0;
        let next = &mut self.next[(v - self.v0) * (w + 1)..(v - self.v0 + 1) * (w + 1)];
        let pc = &self.pair;
        if pc.runs.is_empty() || (early && !pc.pixels.iter().any(|&(lo, hi)| find(next, lo) < hi)) {
            return;
        }
        let (f, p) = (self.f, self.p);
        let taps = if self.rle.has_pairs() {
            self.rle.row_taps()
        } else {
            &pc.taps[..]
        };
        // The view table of the ray through voxel (i, j) of this slice: its squared ratio
        // less the smallest is `a + (b + c·i)²` along row j
        // ([`PerspectiveFactorization::ratio_sq_row`]), in table steps.
        let nt = p.n_tables.max(1);
        let nc = p.tables.len() / nt;
        let [r_lo, r_hi] = p.ratio_sq;
        let to_index = if nt > 1 && r_hi > r_lo {
            (nt - 1) as f64 / (r_hi - r_lo)
        } else {
            0.0
        };
        let (sk, o) = m.base;
        // Both rows' voxels of a column take the table of the ray through the column's
        // middle (the two rows' rays differ by less than a table step or two).
        let [qa, qb, qc] = {
            let [a, b, c] = f.ratio_sq_row(sk, o, j0 as f64 + 0.5);
            [
                (a - r_lo) * to_index,
                b * to_index.sqrt(),
                c * to_index.sqrt(),
            ]
        };
        let top = nt as i64 - 1;
        let shade = &p.shade;
        // Voxel column i's colours from its taps in both rows, by the table of the ray
        // through it.
        let dec = |i: usize, a: [u16; 2], b: [u16; 2]| {
            let t = if nt > 1 {
                let q = qb + qc * i as i64 as f64;
                round(qa + q * q).clamp(0, top) as usize
            } else {
                0
            };
            let tab = &p.tables[t * nc..(t + 1) * nc];
            [
                T::decode(tab[a[0] as usize], shade, a[1]),
                T::decode(tab[b[0] as usize], shade, b[1]),
            ]
        };
        let r0 = (v - self.v0) * w;
        let out = &mut self.pixels[r0..r0 + w];
        let inv = 1.0 / m.scale;
        let fog = self.p.depth_cue.map(|dc| {
            let row = m.depth[1] * v as f64 + m.depth[2];
            (dc, row, m.fog_step)
        });
        // x + 1 in 32.32 fixed point, a pixel's step.
        const ONE: f64 = 4_294_967_296.0;
        let dx = (inv * ONE).round() as i64;
        for (run, &(lo, hi)) in pc.runs.iter().zip(&pc.pixels) {
            let (s, n) = (run.start, run.len);
            let (ra_, rb_) = (
                &taps[run.taps[0]..run.taps[0] + n],
                &taps[run.taps[1]..run.taps[1] + n],
            );
            let mut u = if early { find(next, lo) } else { lo };
            while u < hi {
                // A stretch of translucent pixels: x + 1, the fog factor and the column's
                // decoded taps step by step.
                let x1 = (u as f64 - m.offset[0]) * inv + 1.0;
                let mut xf = (x1 * ONE).round() as i64;
                // (In f32: a stretch is at most a row long, a few hundred products.)
                let mut g =
                    fog.map_or(1.0, |(dc, row, _)| dc.factor(row + m.depth[0] * u as f64)) as f32;
                let step = fog.map_or(1.0, |(_, _, s)| s) as f32;
                // Column `col`'s left-hand and right-hand taps, decoded, rows j0 and j0 + 1.
                let mut col = usize::MAX;
                let (mut left, mut right) = ([T::default(); 2], [T::default(); 2]);
                while u < hi {
                    if early && next[u] as usize != u {
                        // An opaque pixel: on to the next one that is not.
                        u = find(next, u);
                        break;
                    }
                    // The column, kept inside the run whatever the rounding.
                    let ci = (xf >> 32).clamp(s as i64, (s + n - 1) as i64);
                    let c = ci as usize;
                    // The fraction's top 24 bits (all an f32 holds), through i32; where the
                    // clamp moved the column, the fraction saturates instead.
                    let fx = if xf >> 32 == ci {
                        ((xf as u32) >> 8) as i32 as f32 * (1.0 / 16_777_216.0)
                    } else if c == s {
                        0.0
                    } else {
                        1.0
                    };
                    if c != col {
                        let q = c - s;
                        left = if c == col.wrapping_add(1) {
                            right
                        } else if q > 0 {
                            dec(c - 1, ra_[q - 1], rb_[q - 1])
                        } else {
                            [T::default(); 2]
                        };
                        right = dec(c, ra_[q], rb_[q]);
                        col = c;
                    }
                    let here = g;
                    xf += dx;
                    g *= step;
                    let px = &mut out[u];
                    let smp = T::lerp(
                        T::lerp(left[0], right[0], fx),
                        T::lerp(left[1], right[1], fx),
                        fy,
                    );
                    if smp.alpha() > 0.0 {
                        T::over(px, smp, here);
                        if early && px.alpha() >= max_a {
                            next[u] = u as u32 + 1;
                        }
                    }
                    u += 1;
                }
            }
        }
    }
}

/// The runs of a row pair's columns (as [`crate::rle::RleVolume::pair_runs`] has them) built
/// from the two rows' spans, with their taps (class, normal; zero where a voxel is
/// transparent) into `taps`: a span of voxels a .. b gives columns a ..= b; overlapping or
/// touching column ranges merge ([`merge_intervals`]). `classes` and `normals` are the rows'
/// slice's ([`crate::rle::RleVolume::slice_voxels`]).
fn pair_runs_from_spans(
    rows: [&[Span]; 2],
    (classes, normals): (&[u16], &[u16]),
    runs: &mut Vec<Run>,
    taps: &mut Vec<[u16; 2]>,
) {
    taps.clear();
    merge_intervals(
        rows[0],
        rows[1],
        0,
        |sp| (sp.start, sp.start + sp.len + 1),
        |lo, hi| {
            let (lo, n, t) = (lo as usize, (hi - lo) as usize, taps.len());
            runs.push(Run {
                start: lo,
                len: n,
                taps: [t, t + n],
            });
            taps.resize(t + 2 * n, [0, 0]);
        },
    );
    // Every span lies in one column range: each row's spans walk the runs once.
    for (r, row) in rows.iter().enumerate() {
        let mut c = 0;
        for sp in row.iter() {
            let s0 = sp.start as usize;
            while runs[c].start + runs[c].len <= s0 {
                c += 1;
            }
            let base = runs[c].taps[r] + (s0 - runs[c].start);
            for d in 0..sp.len as usize {
                let q = sp.offset as usize + d;
                taps[base + d] = [classes[q], if normals.is_empty() { 0 } else { normals[q] }];
            }
        }
    }
}

/// `x` rounded to the nearest integer (ties to even) for |x| < 2⁵¹, by the bits of
/// `x + 1.5·2⁵²` (whose last mantissa bit is worth 1): no saturating conversion.
#[inline(always)]
fn round(x: f64) -> i64 {
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    (x + MAGIC).to_bits() as i64 - MAGIC.to_bits() as i64
}

/// The first pixel at or after `u` that is not opaque, by the links of `next` (shortened on
/// the way, so that a run of opaque pixels is crossed in a step or two the next time).
#[inline]
fn find(next: &mut [u32], u: usize) -> usize {
    let mut r = u;
    while next[r] as usize != r {
        r = next[r] as usize;
    }
    let mut q = u;
    while next[q] as usize != r {
        let n = next[q] as usize;
        next[q] = r as u32;
        q = n;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{NanPolicy, Renderer, TransferFunction};

    /// Every column's taps, both rows, from a row pair's runs (zero outside them).
    fn columns(runs: &[Run], taps: &[[u16; 2]], n: usize) -> Vec<[[u16; 2]; 2]> {
        let mut out = vec![[[0u16; 2]; 2]; n];
        for r in runs {
            for q in 0..r.len {
                out[r.start + q] = [taps[r.taps[0] + q], taps[r.taps[1] + q]];
            }
        }
        out
    }

    /// The runs built from the rows' spans (for encodings without pair runs) give every
    /// column the taps the encoding's own pair runs give it, on a volume of scattered
    /// blobs, along every axis; the runs are in order, disjoint and apart.
    #[test]
    fn runs_from_spans_have_the_taps_of_the_encodings_pair_runs() {
        let dims = [37usize, 11, 9];
        let mut s = 99u32;
        let data: Vec<u8> = (0..dims.iter().product::<usize>())
            .map(|idx| {
                s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                let x = idx % dims[0];
                if (x / 5 + idx / 97).is_multiple_of(3) || (s >> 29) == 0 {
                    (40 + (s >> 24) % 200) as u8
                } else {
                    0
                }
            })
            .collect();
        let vol =
            crate::Volume::new(dims, [1.0; 3], crate::volume::Samples::U8(data.into())).unwrap();
        let tf = TransferFunction::new(
            vec![(0.0, 0.0), (30.0, 0.0), (200.0, 0.8)],
            vec![(0.0, [1.0; 3])],
        )
        .unwrap();
        let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
        let mut checked = 0;
        for axis in 0..3 {
            let rle = r.encodings().axis(r.classified(), axis);
            assert!(rle.has_pairs());
            let [ni, nj, nk] = rle.n();
            let (mut runs, mut taps) = (Vec::new(), Vec::new());
            for k in 0..nk {
                for j0 in -1..nj as isize {
                    let row = |j: isize| {
                        if (0..nj as isize).contains(&j) {
                            rle.row(j as usize, k)
                        } else {
                            &[]
                        }
                    };
                    runs.clear();
                    pair_runs_from_spans(
                        [row(j0), row(j0 + 1)],
                        rle.slice_voxels(k),
                        &mut runs,
                        &mut taps,
                    );
                    for w in runs.windows(2) {
                        assert!(w[0].start + w[0].len < w[1].start, "runs touch or overlap");
                    }
                    let (pr, base) = rle.pair_runs((j0 + 1) as usize, k);
                    let enc: Vec<Run> = pr
                        .iter()
                        .map(|r| Run {
                            start: r.start as usize,
                            len: r.len as usize,
                            taps: [base[0] + r.taps[0] as usize, base[1] + r.taps[1] as usize],
                        })
                        .collect();
                    let want = columns(&enc, rle.row_taps(), ni + 1);
                    assert_eq!(
                        columns(&runs, &taps, ni + 1),
                        want,
                        "axis {axis} k {k} j0 {j0}"
                    );
                    // A column whose left-hand (the column before's right-hand) or right-hand
                    // taps are not all zero is in a run: its pixels are composited.
                    let covered = |rs: &[Run], p: usize| {
                        rs.iter().any(|r| (r.start..r.start + r.len).contains(&p))
                    };
                    for p in 0..=ni {
                        let open = |c: &[[u16; 2]; 2]| c[0][0] != 0 || c[1][0] != 0;
                        if open(&want[p]) || (p > 0 && open(&want[p - 1])) {
                            assert!(covered(&runs, p), "axis {axis} k {k} j0 {j0} column {p}");
                            assert!(covered(&enc, p));
                        }
                    }
                    checked += want.iter().filter(|c| c[0][0] != 0 || c[1][0] != 0).count();
                }
            }
        }
        assert!(checked > 1000, "too few non-empty columns: {checked}");
    }
}
