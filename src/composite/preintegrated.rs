//! Pre-integrated compositing (Schulze, Kraus, Lang and Ertl 2003): each slice's sample is
//! the bilinearly interpolated scalar, not an interpolated classified colour, and what it
//! composites is the segment from the slice in front's scalar at the same intermediate pixel
//! to its own, from the classification's integral tables
//! ([`crate::classify::PreIntegration`]; orthographic shear-warp keeps one segment length
//! for every ray: the slices' spacing along it).
//!
//! The front value is sampled afresh from the slice in front rather than carried over, so
//! that skipping a pixel (early termination) or a block (nothing it can reach has opacity)
//! needs no bookkeeping. Empty voxels (the padding around each slice, NaN voxels made
//! transparent, voxels a cut removes) take no part in a sample: the value, the shading and
//! the gradient-ramp factor are averaged over the others, and the segment is weighted by
//! their share, so that a constant transfer function composites exactly what the classic
//! compositor does. Only the pixels of each slice at which a segment can have opacity are
//! visited ([`SegmentRuns`], view-independent, as the classic compositor's run-length
//! encoding).

use rayon::prelude::*;

use super::fog::Fog;
use super::IntermediateImage;
use crate::classify::{ClassifiedVolume, Gradient, PreIntegration};
use crate::clip::VoxelClip;
use crate::factor::Factorization;
use crate::rle::SegmentRuns;
use crate::shading::DepthCue;

/// What one frame of pre-integrated compositing reads.
pub struct PreParams<'a> {
    /// The segments' length in unit distances: `f.sample_ratio / planes`.
    pub length: f64,
    /// Shading entries `[D, S]` per normal index; empty without shading.
    pub shade: &'a [[[f32; 4]; 2]],
    /// Depth cueing.
    pub depth_cue: Option<DepthCue>,
    /// Early termination threshold; ≥ 1 never stops early.
    pub max_opacity: f32,
    /// Voxels the cut removes count as empty.
    pub clip: Option<&'a VoxelClip>,
    /// Segments per slice spacing: 1 composites one segment from each slice to the next;
    /// `m` splits it into `m` (the value, the non-empty share, the ramp factor and the
    /// shading blended linearly between the two slices' samples), each `length` long.
    pub planes: usize,
    /// Shade each sample by the normal of its voxels' gradients interpolated with its
    /// weights, not by the interpolated shading of each voxel's own normal.
    pub sample_normals: bool,
    /// The pixels of each slice where a segment can have opacity (for the factorisation's
    /// principal axis).
    pub runs: &'a SegmentRuns,
}

/// Sample weights under this composite nothing (see [`Job::segment`]).
const TINY_WEIGHT: f32 = 1e-20;

/// One slice's placement: the integer offset of its padded voxel (0, 0) in the intermediate
/// image and the bilinear weights of the voxels (a − 1, a) and (b − 1, b) for padded pixel
/// (a, b).
#[derive(Clone, Copy)]
struct Place {
    k: usize,
    u0: usize,
    v0: usize,
    fi: f32,
    fj: f32,
}

impl Place {
    fn new(f: &Factorization, k: usize) -> Place {
        let o = f.slice_offset(k);
        let (fi0, fj0) = (o[0].floor(), o[1].floor());
        Place {
            k,
            u0: fi0 as usize,
            v0: fj0 as usize,
            fi: (o[0] - fi0) as f32,
            fj: (o[1] - fj0) as f32,
        }
    }
}

/// The voxels a frame samples.
struct Ctx<'a> {
    av: &'a crate::classify::AxisVolume,
    pv: &'a crate::classify::PreVoxels,
    /// Normals and ramp factors in the layout of `av.class`.
    extra: &'a crate::classify::PreAxis,
    /// The voxels' gradients in the same layout, for normals per sample; empty otherwise.
    gradients: &'a [Gradient],
    clip: Option<&'a VoxelClip>,
    shade: &'a [[[f32; 4]; 2]],
    /// Volume axes of the slice axes i, j and the principal axis k.
    axes: [usize; 3],
    ni: usize,
    nj: usize,
}

/// The four voxels of a sample that are not empty: their index in `av.class` and weight.
struct Taps {
    n: usize,
    at: [(usize, f32); 4],
}

impl Taps {
    /// Their weight and the weighted sum of their values.
    #[inline(always)]
    fn value(&self, ctx: &Ctx) -> (f32, f32) {
        let (mut w, mut v) = (0.0, 0.0);
        for &(i, wt) in &self.at[..self.n] {
            w += wt;
            v += wt * ctx.pv.class_values[ctx.av.class[i] as usize];
        }
        (w, v)
    }
}

impl Ctx<'_> {
    /// The voxels (a − 1, a) × (b − 1, b) of slice `pl` that sample padded pixel (a, b) and
    /// are not empty.
    #[inline(always)]
    fn taps<const CUT: bool>(&self, pl: &Place, a: usize, b: usize) -> Taps {
        let mut t = Taps {
            n: 0,
            at: [(0, 0.0); 4],
        };
        let k = pl.k;
        let base = k * self.av.slice;
        if !CUT {
            // The padding around each slice is empty (NaN), so no bounds to test.
            let i0 = base + b * self.av.row + a;
            let (fi, fj) = (pl.fi, pl.fj);
            for (idx, wt) in [
                (i0, fi * fj),
                (i0 + 1, (1.0 - fi) * fj),
                (i0 + self.av.row, fi * (1.0 - fj)),
                (i0 + self.av.row + 1, (1.0 - fi) * (1.0 - fj)),
            ] {
                if wt != 0.0 && !self.pv.class_values[self.av.class[idx] as usize].is_nan() {
                    t.at[t.n] = (idx, wt);
                    t.n += 1;
                }
            }
            return t;
        }
        for (dj, wj) in [(0usize, pl.fj), (1, 1.0 - pl.fj)] {
            let pb = b + dj;
            if pb == 0 || pb > self.nj {
                continue;
            }
            for (di, wi) in [(0usize, pl.fi), (1, 1.0 - pl.fi)] {
                let wt = wi * wj;
                let pa = a + di;
                if wt == 0.0 || pa == 0 || pa > self.ni {
                    continue;
                }
                let idx = base + pb * self.av.row + pa;
                if self.pv.class_values[self.av.class[idx] as usize].is_nan() {
                    continue;
                }
                if CUT {
                    let mut q = [0i64; 3];
                    let [ci, cj, ax] = self.axes;
                    (q[ci], q[cj], q[ax]) = ((pa - 1) as i64, (pb - 1) as i64, k as i64);
                    if !self.clip.is_some_and(|cut| cut.keeps(q)) {
                        continue;
                    }
                }
                t.at[t.n] = (idx, wt);
                t.n += 1;
            }
        }
        t
    }

    /// The weighted sums of the ramp factors and of the shading `[D, S]` over `t`; with
    /// normals per sample, the shading of the taps' interpolated gradient times their weight.
    #[inline(always)]
    fn extras<const SHADED: bool, const RAMP: bool>(&self, t: &Taps) -> (f32, [[f32; 4]; 2]) {
        if SHADED && !self.gradients.is_empty() {
            let (w, grad) = self.gradient(t);
            return (self.ramp::<RAMP>(t), self.lit(grad, w));
        }
        let (mut g, mut lit) = (0.0, [[0.0f32; 4]; 2]);
        for &(i, wt) in &t.at[..t.n] {
            if RAMP {
                g += wt * self.extra.ramp[i];
            }
            if SHADED {
                let e = &self.shade[self.extra.normals[i] as usize];
                for (l, e) in lit.iter_mut().zip(e) {
                    for (x, y) in l.iter_mut().zip(e) {
                        *x += wt * y;
                    }
                }
            }
        }
        (g, lit)
    }
}

impl Ctx<'_> {
    /// The weighted sum of the taps' ramp factors (0 without a ramp).
    #[inline(always)]
    fn ramp<const RAMP: bool>(&self, t: &Taps) -> f32 {
        let mut g = 0.0;
        if RAMP {
            for &(i, wt) in &t.at[..t.n] {
                g += wt * self.extra.ramp[i];
            }
        }
        g
    }

    /// The taps' total weight and their gradients' mean (normals per sample).
    #[inline(always)]
    fn gradient(&self, t: &Taps) -> (f32, [f32; 3]) {
        let (mut w, mut grad) = (0.0f32, [0.0f32; 3]);
        for &(i, wt) in &t.at[..t.n] {
            w += wt;
            for (s, &c) in grad.iter_mut().zip(&self.gradients[i]) {
                *s += wt * c as f32;
            }
        }
        let inv = if w > 0.0 { 1.0 / w } else { 0.0 };
        (w, grad.map(|c| c * inv))
    }

    /// The shading `[D, S]` of gradient `grad`'s normal, times weight `w` (as
    /// [`Ctx::extras`] sums it).
    #[inline(always)]
    fn lit(&self, grad: [f32; 3], w: f32) -> [[f32; 4]; 2] {
        crate::shading::shade_at(self.shade, grad).map(|l| l.map(|c| c * w))
    }

    /// The mean gradient of slice `fp`'s sample at intermediate pixel `(u, v)`, if it has
    /// voxels there.
    #[inline(always)]
    fn front_gradient<const CUT: bool>(
        &self,
        fp: &Place,
        (u, v): (usize, usize),
    ) -> Option<[f32; 3]> {
        if u < fp.u0 || v < fp.v0 || u - fp.u0 > self.ni || v - fp.v0 > self.nj {
            return None;
        }
        let (w, g) = self.gradient(&self.taps::<CUT>(fp, u - fp.u0, v - fp.v0));
        (w > 0.0).then_some(g)
    }
}

/// The mean of two gradients: the one at a segment's middle, between its front and back
/// samples.
#[inline(always)]
fn mid(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    std::array::from_fn(|c| 0.5 * (a[c] + b[c]))
}

/// One frame's compositing, band by band.
struct Job<'a> {
    ctx: &'a Ctx<'a>,
    places: &'a [Place],
    cue: &'a [f32],
    pre: &'a PreIntegration,
    length: f64,
    max_opacity: f32,
    planes: usize,
    /// Depth cueing's `ρ·dk` and first slice, for the planes' factors.
    cue_k: Option<(f64, f64)>,
    w: usize,
    runs: &'a SegmentRuns,
}

impl Job<'_> {
    /// Composites every slice into the band of rows from `v_lo` (`chunk`, zeroed). Each
    /// pixel keeps the value of the last slice that sampled it and that slice's number, so
    /// that the next slice's front value is read back rather than sampled again; where the
    /// slice in front skipped the pixel (outside its runs, or opaque), it is sampled afresh.
    fn band<const SHADED: bool, const RAMP: bool, const CUT: bool>(
        &self,
        chunk: &mut [[f32; 4]],
        v_lo: usize,
    ) {
        let (w, ctx) = (self.w, self.ctx);
        let (ni, nj) = (ctx.ni, ctx.nj);
        let v_hi = v_lo + chunk.len() / w;
        // Per pixel: the last sampled value (−∞: nothing there) and the slice it is from.
        let mut last = vec![(0.0f32, usize::MAX); chunk.len()];
        for (n_slice, pl) in self.places.iter().enumerate() {
            let cf = self.cue[n_slice];
            let front = n_slice.checked_sub(1).map(|m| &self.places[m]);
            let b_lo = v_lo.saturating_sub(pl.v0);
            let b_hi = v_hi.saturating_sub(pl.v0).min(nj + 1);
            for b in b_lo..b_hi {
                let v = pl.v0 + b;
                let r0 = (v - v_lo) * w;
                let row = &mut chunk[r0..r0 + w];
                let last_row = &mut last[r0..r0 + w];
                for &[a_lo, a_hi] in self.runs.row(pl.k, b) {
                    for a in a_lo as usize..a_hi as usize {
                        let u = pl.u0 + a;
                        let px = &mut row[u];
                        if px[3] >= self.max_opacity {
                            continue;
                        }
                        let taps = ctx.taps::<CUT>(pl, a, b);
                        let (bw, bsum) = taps.value(ctx);
                        let (lv, ls) = last_row[u];
                        let bv = if bw > 0.0 {
                            bsum / bw
                        } else {
                            f32::NEG_INFINITY
                        };
                        last_row[u] = (bv, n_slice);
                        if bw <= 0.0 {
                            // Leaving the voxels: the planes behind the slice in front see
                            // only its voxels, with the weight falling off towards this one.
                            if let (true, Some(fp)) = (
                                self.planes > 1
                                    && ls.checked_add(1) == Some(n_slice)
                                    && lv != f32::NEG_INFINITY,
                                front,
                            ) {
                                let (fa, fb) = (u - fp.u0, v - fp.v0);
                                let ft = ctx.taps::<CUT>(fp, fa, fb);
                                self.exit_planes::<SHADED, RAMP>(px, fp, &ft);
                            }
                            continue;
                        }
                        let fv = match front {
                            _ if ls.checked_add(1) == Some(n_slice) => lv,
                            Some(fp) if u >= fp.u0 && v >= fp.v0 => {
                                let (fa, fb) = (u - fp.u0, v - fp.v0);
                                if fa <= ni && fb <= nj {
                                    let (w, s) = ctx.taps::<CUT>(fp, fa, fb).value(ctx);
                                    if w > 0.0 {
                                        s / w
                                    } else {
                                        f32::NEG_INFINITY
                                    }
                                } else {
                                    f32::NEG_INFINITY
                                }
                            }
                            _ => f32::NEG_INFINITY,
                        };
                        let fv = if fv == f32::NEG_INFINITY { bv } else { fv };
                        let x = self.pre.nodes(fv, bv);
                        if self.pre.transparent_at(x) {
                            continue;
                        }
                        if self.planes > 1 {
                            self.planes_between::<SHADED, RAMP, CUT>(px, pl, front, &taps, (u, v));
                            if n_slice + 1 == self.places.len() {
                                self.exit_planes::<SHADED, RAMP>(px, pl, &taps);
                            }
                            continue;
                        }
                        let (gs, lit) = if SHADED && !ctx.gradients.is_empty() {
                            // The segment's normal from the gradient at its middle.
                            let (_, gb) = ctx.gradient(&taps);
                            let gf = front
                                .and_then(|fp| ctx.front_gradient::<CUT>(fp, (u, v)))
                                .unwrap_or(gb);
                            (ctx.ramp::<RAMP>(&taps), ctx.lit(mid(gf, gb), bw))
                        } else {
                            ctx.extras::<SHADED, RAMP>(&taps)
                        };
                        let c = self.segment::<SHADED, RAMP>(x, bw, gs, lit);
                        over(px, c, bw, cf);
                    }
                }
            }
        }
    }
}

impl Job<'_> {
    /// The `planes − 1` segments behind slice `pl`'s sample (`taps`) where the ray leaves
    /// its voxels: the sample's value, ramp factor and shading, with the weight of its
    /// voxels falling off linearly away from the slice (the planes are taken at the slice's
    /// own bilinear weights, which the shear moves by under a voxel).
    #[inline(never)]
    fn exit_planes<const SHADED: bool, const RAMP: bool>(
        &self,
        px: &mut [f32; 4],
        pl: &Place,
        taps: &Taps,
    ) {
        let ctx = self.ctx;
        let (w0, sum) = taps.value(ctx);
        if w0 <= 0.0 {
            return;
        }
        let value = sum / w0;
        let x = self.pre.nodes(value, value);
        if self.pre.transparent_at(x) {
            return;
        }
        let (gs, lit) = ctx.extras::<SHADED, RAMP>(taps);
        let c = self.segment::<SHADED, RAMP>(x, w0, gs, lit);
        let m = self.planes;
        for q in 1..m {
            let t1 = q as f32 / m as f32;
            let w = w0 * (1.0 - t1);
            let cf = self.cue_k.map_or(1.0, |(rho_dk, k0)| {
                (-rho_dk * (pl.k as f64 - k0)).exp() as f32
            });
            over(px, c, w, cf);
        }
    }

    /// The `planes` segments from the slice in front's sample at intermediate pixel `uv` to
    /// slice `pl`'s (`taps`), composited into `px`. Without a sample in front (the ray's
    /// first slice, or none of its voxels there) the back sample stands for both.
    #[inline(never)]
    fn planes_between<const SHADED: bool, const RAMP: bool, const CUT: bool>(
        &self,
        px: &mut [f32; 4],
        pl: &Place,
        front: Option<&Place>,
        taps: &Taps,
        (u, v): (usize, usize),
    ) {
        let ctx = self.ctx;
        let (bw, bsum) = taps.value(ctx);
        let normals = SHADED && !ctx.gradients.is_empty();
        // With normals per sample the planes' shading comes from the gradients below.
        let extras = |t: &Taps| {
            if normals {
                (ctx.ramp::<RAMP>(t), [[0.0; 4]; 2])
            } else {
                ctx.extras::<SHADED, RAMP>(t)
            }
        };
        let (bg, blit) = extras(taps);
        let gb = if normals {
            ctx.gradient(taps).1
        } else {
            [0.0; 3]
        };
        let mut gf = gb;
        let back = (bw, bsum / bw, bg, blit, pl.k as f64);
        let mut fr = back;
        // No sample in front: the ray enters the volume at this slice, and the planes in
        // front of it see its voxels with the weight that falls off away from it, as the
        // trilinear weights of points before the first slice do.
        let mut entering = true;
        if let Some(fp) = front {
            if u >= fp.u0 && v >= fp.v0 && u - fp.u0 <= ctx.ni && v - fp.v0 <= ctx.nj {
                let ft = ctx.taps::<CUT>(fp, u - fp.u0, v - fp.v0);
                let (fw, fsum) = ft.value(ctx);
                if fw > 0.0 {
                    let (fg, flit) = extras(&ft);
                    fr = (fw, fsum / fw, fg, flit, fp.k as f64);
                    if normals {
                        gf = ctx.gradient(&ft).1;
                    }
                    entering = false;
                }
            }
        }
        let m = self.planes;
        let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
        for q in 1..=m {
            let (t0, t1) = ((q - 1) as f32 / m as f32, q as f32 / m as f32);
            let (va, vb) = (lerp(fr.1, back.1, t0), lerp(fr.1, back.1, t1));
            let w = if entering {
                back.0 * t1
            } else {
                lerp(fr.0, back.0, t1)
            };
            let sum_w = lerp(fr.0, back.0, t1);
            let lit: [[f32; 4]; 2] = if normals {
                // The plane's segment's normal from the gradient at its middle.
                let tm = 0.5 * (t0 + t1);
                ctx.lit(std::array::from_fn(|c| lerp(gf[c], gb[c], tm)), sum_w)
            } else {
                std::array::from_fn(|l| std::array::from_fn(|i| lerp(fr.3[l][i], back.3[l][i], t1)))
            };
            let x = self.pre.nodes(va, vb);
            let c = self.segment::<SHADED, RAMP>(x, sum_w, lerp(fr.2, back.2, t1), lit);
            let cf = self.cue_k.map_or(1.0, |(rho_dk, k0)| {
                let pos = fr.4 + (back.4 - fr.4) * t1 as f64;
                (-rho_dk * (pos - k0)).exp() as f32
            });
            over(px, c, w, cf);
        }
    }

    /// The segment at table positions `x` (its front and back values'
    /// [`PreIntegration::nodes`]), premultiplied and shaded, for voxels of total weight `w`
    /// whose weighted ramp factors sum to `g` and shading `[D, S]` to `lit`.
    #[inline(always)]
    fn segment<const SHADED: bool, const RAMP: bool>(
        &self,
        x: (f64, f64),
        w: f32,
        g: f32,
        lit: [[f32; 4]; 2],
    ) -> [f32; 4] {
        // Voxels of so little weight composite nothing visible (the caller scales by about
        // `w`), and dividing by it could overflow: a plane's weight lerped between a front
        // sample's and a back sample's of a tiny weight can round to zero.
        if w < TINY_WEIGHT {
            return [0.0; 4];
        }
        let g = if RAMP { g / w } else { 1.0 };
        let c = self.pre.segment_rgba_at(x, self.length, g);
        if !SHADED {
            return c;
        }
        let inv = 1.0 / w;
        let [d, s] = lit;
        [
            (c[0] * d[0] + c[3] * s[0]) * inv,
            (c[1] * d[1] + c[3] * s[1]) * inv,
            (c[2] * d[2] + c[3] * s[2]) * inv,
            c[3],
        ]
    }
}

/// Composites `c`, weighted by `w` and its colour by the depth cue's `cf`, behind `px`.
#[inline(always)]
fn over(px: &mut [f32; 4], c: [f32; 4], w: f32, cf: f32) {
    let t = 1.0 - px[3];
    px[0] += t * c[0] * w * cf;
    px[1] += t * c[1] * w * cf;
    px[2] += t * c[2] * w * cf;
    px[3] += t * c[3] * w;
}

/// Composites every slice of `cv` pre-integrated for factorisation `f`, with `s` samples
/// per voxel along each slice axis (`s²` phases, as [`super::composite_supersampled`]).
pub fn composite_preintegrated_supersampled(
    cv: &ClassifiedVolume,
    f: &Factorization,
    p: &PreParams,
    s: usize,
) -> IntermediateImage {
    if s <= 1 {
        return composite_preintegrated(cv, f, p);
    }
    super::supersample::supersampled(f, s, 1, |phase| Some(composite_preintegrated(cv, phase, p)))
        .expect("a pre-integrated frame is never abandoned")
}

/// Composites every slice of `cv` pre-integrated for factorisation `f`.
pub fn composite_preintegrated(
    cv: &ClassifiedVolume,
    f: &Factorization,
    p: &PreParams,
) -> IntermediateImage {
    let pv = cv.pre_voxels();
    let av = cv.axis(f.axis);
    let (ax, ci, cj) = (f.axis, (f.axis + 1) % 3, (f.axis + 2) % 3);
    let [ni, nj, _] = av.n;
    let [w, h] = f.inter_size;
    let order: Vec<usize> = f.slice_order().collect();
    let places: Vec<Place> = order.iter().map(|&k| Place::new(f, k)).collect();
    let dcoef = f.depth_coefficients();
    let k0 = order.first().copied().unwrap_or(0) as f64;
    let cue: Vec<f32> = places
        .iter()
        .map(|pl| {
            p.depth_cue.map_or(1.0, |d| {
                (-d.density * dcoef[2] * (pl.k as f64 - k0)).exp() as f32
            })
        })
        .collect();
    let max_opacity = p.max_opacity;

    let ctx = Ctx {
        av,
        pv,
        extra: cv.pre_axis(f.axis),
        gradients: if p.sample_normals && !p.shade.is_empty() {
            cv.gradient_axis(f.axis)
        } else {
            &[]
        },
        clip: p.clip,
        shade: p.shade,
        axes: [ci, cj, ax],
        ni,
        nj,
    };
    let shaded = !p.shade.is_empty() && !ctx.extra.normals.is_empty();
    let ramp = !ctx.extra.ramp.is_empty();
    let cut = p.clip.is_some();
    let job = Job {
        ctx: &ctx,
        places: &places,
        cue: &cue,
        pre: &pv.pre,
        length: p.length,
        max_opacity,
        planes: p.planes.max(1),
        cue_k: p.depth_cue.map(|d| (d.density * dcoef[2], k0)),
        w,
        runs: p.runs,
    };
    let n = w * h;
    let mut data = vec![[0.0f32; 4]; n];
    let band = (h / (rayon::current_num_threads() * 8)).clamp(4, 64);
    data.par_chunks_mut(band * w)
        .enumerate()
        .for_each(|(bi, chunk)| match (shaded, ramp, cut) {
            (false, false, false) => job.band::<false, false, false>(chunk, bi * band),
            (true, false, false) => job.band::<true, false, false>(chunk, bi * band),
            (false, true, false) => job.band::<false, true, false>(chunk, bi * band),
            (true, true, false) => job.band::<true, true, false>(chunk, bi * band),
            (false, false, true) => job.band::<false, false, true>(chunk, bi * band),
            (true, false, true) => job.band::<true, false, true>(chunk, bi * band),
            (false, true, true) => job.band::<false, true, true>(chunk, bi * band),
            (true, true, true) => job.band::<true, true, true>(chunk, bi * band),
        });
    let bounds = [0, w, 0, h];
    if let Some(d) = p.depth_cue {
        let fog = Fog::new(d, dcoef, k0, bounds);
        data.par_chunks_mut(band * w)
            .enumerate()
            .for_each(|(bi, chunk)| fog.apply(chunk, w, bi * band));
    }
    IntermediateImage::rgba(w, h, data)
}
