//! Compositing a perspective view's slices ([`PerspectiveFactorization`]): each slice scaled
//! about the eye as well as sheared, so a slice's voxels no longer land one per intermediate
//! pixel and one set of bilinear weights per slice no longer serves. Per slice and
//! intermediate row the two voxel rows it samples are decoded once (their spans' shaded,
//! opacity-corrected colours in a zeroed row buffer), each pixel of the union of the spans'
//! footprints blends four of them with its own weights, and pixels already opaque are
//! skipped (early ray termination). Transparent voxels are never decoded, nor the spans whose
//! every pixel is already opaque in the rows still to composite, and pixels no span reaches
//! are never visited. Grey scenes composite grey and opacity, two channels.
//!
//! Opacity correction follows the ray: the distance between two slices along a ray from the
//! eye grows with the ray's angle to the principal axis, so each voxel's colour comes from the
//! view table of the ray through it (the tables are a few ratios apart across the image,
//! [`PerspectiveParams::tables`]). Depth cueing is exact per sample: depth is affine in the
//! intermediate position on each slice, so the fog factor is one multiplication per pixel.
//!
//! The bands of intermediate rows composite in parallel, each through every slice.

use std::sync::atomic::{AtomicBool, Ordering};

use rayon::prelude::*;

use super::{IntermediateImage, Pixels};
use crate::factor::PerspectiveFactorization;
use crate::rle::{RleVolume, Span};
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
    let slices: Vec<SliceMap> = f.slice_order().map(|k| SliceMap::new(f, k, s)).collect();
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
                rows: RowCache::new(rle.n()[0]),
                runs: Vec::new(),
                runs_of: None,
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
}

impl SliceMap {
    fn new(f: &PerspectiveFactorization, k: usize, s: usize) -> Self {
        let s = s as f64;
        let (sk, o) = (f.scale(k), f.slice_offset(k));
        let d = f.depth_plane(k);
        SliceMap {
            k,
            scale: sk * s,
            offset: [o[0] * s, o[1] * s],
            depth: [d[0] / s, d[1] / s, d[2]],
            base: (sk, o),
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

impl SliceMap {
    /// The pixels of a row that span `sp`'s voxels reach: samples in (start − 1, end).
    #[inline]
    fn span_pixels(&self, sp: &Span, w: usize) -> (usize, usize) {
        let (a, b) = (sp.start as f64 - 1.0, (sp.start + sp.len) as f64);
        reach(self.offset[0], self.scale, (a, b), w)
    }
}

/// A decoded voxel row: colours at index i + 1 (zero where a voxel is transparent or not
/// decoded, and at −1 and n_i), which row `j` it holds (−2: none), and the index ranges
/// written (the spans decoded), to be zeroed again.
struct CachedRow<T> {
    j: isize,
    colours: Vec<T>,
    written: Vec<(usize, usize)>,
}

/// Two decoded voxel rows of the current slice.
struct RowCache<T> {
    rows: [CachedRow<T>; 2],
}

impl<T: Chan> RowCache<T> {
    fn new(ni: usize) -> Self {
        let row = || CachedRow {
            j: -2,
            colours: vec![T::default(); ni + 3],
            written: Vec::new(),
        };
        RowCache {
            rows: [row(), row()],
        }
    }

    /// The slot holding row j (of the current slice; both are loaded first).
    fn slot(&self, j: isize) -> usize {
        usize::from(self.rows[0].j != j)
    }
}

/// One band of intermediate rows while it composites.
struct Band<'a, 'b, T> {
    rle: &'a RleVolume,
    f: &'a PerspectiveFactorization,
    p: &'a PerspectiveParams<'a>,
    width: usize,
    v0: usize,
    pixels: &'b mut [T],
    rows: RowCache<T>,
    /// The pixel runs of the current pair of voxel rows ([`Band::pair_runs`]).
    runs: Vec<(usize, usize)>,
    /// The first of the two voxel rows `runs` is for (none at a slice's start).
    runs_of: Option<isize>,
    /// Per row of the band, its opaque-pixel links ([`find`]): `width + 1` entries a row.
    next: Vec<u32>,
}

impl<T: Chan> Band<'_, '_, T> {
    /// Composites slice `m` into the band's rows.
    fn slice(&mut self, m: &SliceMap) {
        let nj = self.rle.n()[1] as f64;
        let rows = self.pixels.len() / self.width;
        // Rows whose sample y = (V − o_j)/scale lies in (−1, n_j).
        let (lo, hi) = reach(m.offset[1], m.scale, (-1.0, nj), self.v0 + rows);
        let lo = lo.max(self.v0);
        for slot in 0..2 {
            self.clear(slot);
        }
        self.runs_of = None;
        for v in lo..hi {
            let y = (v as f64 - m.offset[1]) / m.scale;
            // y > −1: the floor by truncation of y + 1.
            let j1 = (y + 1.0) as isize;
            let fy = (y + 1.0 - j1 as f64) as f32;
            self.row(v, j1 - 1, fy, m);
        }
    }

    /// Zeroes what the row in `slot` wrote into its buffer, and marks the slot empty.
    fn clear(&mut self, slot: usize) {
        let row = &mut self.rows.rows[slot];
        for &(a, b) in &row.written {
            row.colours[a..b].fill(T::default());
        }
        row.written.clear();
        row.j = -2;
    }

    /// Decodes row `j` of slice `m` into the cache (evicting the lower row) unless it is there.
    /// With early termination, a span is decoded only if a pixel it can reach in the rows
    /// from `v` on (the rows before are done with this slice) is not yet opaque: the others
    /// are never composited again, so its voxels stay zero unread.
    fn load(&mut self, j: isize, m: &SliceMap, v: usize) {
        if self.rows.rows.iter().any(|r| r.j == j) {
            return;
        }
        let slot = usize::from(self.rows.rows[0].j >= self.rows.rows[1].j);
        self.clear(slot);
        self.rows.rows[slot].j = j;
        if j < 0 || j as usize >= self.rle.n()[1] {
            return;
        }
        let (f, p) = (self.f, self.p);
        let (sk, o) = m.base;
        let nt = p.n_tables.max(1);
        let nc = p.tables.len() / nt;
        let [r_lo, r_hi] = p.ratio_sq;
        let to_index = if nt > 1 && r_hi > r_lo {
            (nt - 1) as f64 / (r_hi - r_lo)
        } else {
            0.0
        };
        // The ray's squared ratio through voxel i of this row, less the smallest, is
        // `a + (b + c·i)²` ([`PerspectiveFactorization::ratio_sq`]), scaled to table steps.
        let [a, b, c] = f.ratio_sq_row(sk, o, j as f64);
        let (a, b, c) = (
            (a - r_lo) * to_index,
            b * to_index.sqrt(),
            c * to_index.sqrt(),
        );
        let top = nt as i64 - 1;
        let classes = self.rle.classes();
        let normals = self.rle.normals();
        let row = &mut self.rows.rows[slot];
        let (buf, written) = (&mut row.colours, &mut row.written);
        let (w, next) = (self.width, &mut self.next);
        let band_rows = next.len() / (w + 1);
        // The rows that sample voxel row j: y = (V − o_j)/scale in (j − 1, j + 1).
        let rows = {
            let jf = j as f64;
            let (lo, hi) = reach(
                m.offset[1],
                m.scale,
                (jf - 1.0, jf + 1.0),
                self.v0 + band_rows,
            );
            let lo = lo.max(v).max(self.v0) - self.v0;
            lo..hi.saturating_sub(self.v0).max(lo)
        };
        let early = p.max_opacity < 1.0;
        for sp in self.rle.row(j as usize, m.k) {
            if early {
                let (lo, hi) = m.span_pixels(sp, w);
                let seen = lo < hi
                    && rows.clone().any(|r| {
                        let links = &mut next[r * (w + 1)..(r + 1) * (w + 1)];
                        find(links, lo) < hi
                    });
                if !seen {
                    continue;
                }
            }
            let (i0, q0, len) = (sp.start as usize, sp.offset as usize, sp.len as usize);
            written.push((i0 + 1, i0 + 1 + len));
            let out = &mut buf[i0 + 1..i0 + 1 + len];
            let cls = &classes[q0..q0 + len];
            let mut x = b + c * sp.start as f64;
            for (d, (o, &cl)) in out.iter_mut().zip(cls).enumerate() {
                let t = if nt > 1 {
                    let t = round(a + x * x).clamp(0, top) as usize;
                    x += c;
                    t
                } else {
                    0
                };
                let e = p.tables[t * nc + cl as usize];
                let n = if normals.is_empty() {
                    0
                } else {
                    normals[q0 + d]
                };
                *o = T::decode(e, &p.shade, n);
            }
        }
    }

    /// The pixel runs the spans of voxel rows `j0` and `j0 + 1` of slice `m` reach (voxel
    /// positions x in (a − 1, b) for a span of voxels a .. b), in order and disjoint, into
    /// `self.runs`; kept while the next intermediate rows sample the same two rows.
    fn pair_runs(&mut self, j0: isize, m: &SliceMap) {
        if self.runs_of == Some(j0) {
            return;
        }
        self.runs_of = Some(j0);
        self.runs.clear();
        let w = self.width;
        let nj = self.rle.n()[1] as isize;
        let row = |j: isize| {
            if (0..nj).contains(&j) {
                self.rle.row(j as usize, m.k)
            } else {
                &[]
            }
        };
        let (mut a, mut b) = (row(j0).iter().peekable(), row(j0 + 1).iter().peekable());
        // Each row's spans are in order, so their pixel runs are: a merge, not a sort.
        loop {
            let sp = match (a.peek(), b.peek()) {
                (Some(x), Some(y)) if x.start <= y.start => a.next(),
                (Some(_), Some(_)) => b.next(),
                (Some(_), None) => a.next(),
                (None, _) => b.next(),
            };
            let Some(sp) = sp else { break };
            let (lo, hi) = m.span_pixels(sp, w);
            if lo >= hi {
                continue;
            }
            match self.runs.last_mut() {
                Some(last) if lo <= last.1 => last.1 = last.1.max(hi),
                _ => self.runs.push((lo, hi)),
            }
        }
    }

    /// Composites intermediate row `v`, which samples voxel rows `j0` and `j0 + 1` at weight
    /// `fy` toward the second. With early termination, when every pixel the rows reach is
    /// already opaque the rows are not even decoded.
    fn row(&mut self, v: usize, j0: isize, fy: f32, m: &SliceMap) {
        let ni = self.rle.n()[0];
        let w = self.width;
        self.pair_runs(j0, m);
        if self.runs.is_empty() {
            return;
        }
        let max_a = self.p.max_opacity;
        let early = max_a < 1.0;
        if early {
            let next = &mut self.next[(v - self.v0) * (w + 1)..(v - self.v0 + 1) * (w + 1)];
            if !self.runs.iter().any(|&(lo, hi)| find(next, lo) < hi) {
                return;
            }
        }
        self.load(j0, m, v);
        self.load(j0 + 1, m, v);
        let row_a = &self.rows.rows[self.rows.slot(j0)].colours;
        let row_b = &self.rows.rows[self.rows.slot(j0 + 1)].colours;
        let r0 = (v - self.v0) * w;
        let out = &mut self.pixels[r0..r0 + w];
        // This row's opaque-pixel links: `next[u]` leads to the first pixel at or after u
        // that is not opaque (u itself when it is not), `next[w] = w`.
        let next = &mut self.next[(v - self.v0) * (w + 1)..(v - self.v0 + 1) * (w + 1)];
        let inv = 1.0 / m.scale;
        let fog = self.p.depth_cue.map(|dc| {
            let row = m.depth[1] * v as f64 + m.depth[2];
            (dc, row, (-dc.density * m.depth[0]).exp())
        });
        let last = ni as f64 + 1.0;
        for r in 0..self.runs.len() {
            let (lo, hi) = self.runs[r];
            let mut u = if early { find(next, lo) } else { lo };
            while u < hi {
                // Until the next opaque pixel: x + 1 and the fog factor step by step.
                let mut x1 = (u as f64 - m.offset[0]) * inv + 1.0;
                let mut g = fog.map_or(1.0, |(dc, row, _)| dc.factor(row + m.depth[0] * u as f64));
                let step = fog.map_or(1.0, |(_, _, s)| s);
                while u < hi {
                    if early && next[u] as usize != u {
                        // An opaque pixel: on to the next one that is not.
                        u = find(next, u);
                        break;
                    }
                    // x + 1 in (0, n_i + 1): taps x1 and x1 + 1 (the floor by truncation).
                    let x1c = x1.clamp(0.0, last - 1e-9);
                    let i = x1c as i32 as usize;
                    let fx = (x1c - i as f64) as f32;
                    let (a0, a1, b0, b1) = (row_a[i], row_a[i + 1], row_b[i], row_b[i + 1]);
                    let here = g as f32;
                    x1 += inv;
                    g *= step;
                    let px = &mut out[u];
                    let c = T::lerp(T::lerp(a0, a1, fx), T::lerp(b0, b1, fx), fy);
                    if c.alpha() > 0.0 {
                        T::over(px, c, here);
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
