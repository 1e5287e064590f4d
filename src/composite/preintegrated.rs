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
        // A slice's own offset is never negative.
        let on = On::new(f, k, k as f64);
        Place {
            u0: on.u0 as usize,
            v0: on.v0 as usize,
            ..on.at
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

    /// The weighted sums of the ramp factors and of the voxels' shading `[D, S]` over `t`
    /// (normals per sample shade from the gradients instead: [`Ctx::gradient`]).
    #[inline(always)]
    fn extras<const SHADED: bool, const RAMP: bool>(&self, t: &Taps) -> (f32, [[f32; 4]; 2]) {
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

/// A sample's weighted sums over its voxels that are not empty: their weight, value, ramp
/// factor, shading `[D, S]` (voxel normals) and gradient (normals per sample).
#[derive(Clone, Copy, Default)]
struct Sums {
    w: f32,
    v: f32,
    g: f32,
    lit: [[f32; 4]; 2],
    grad: [f32; 3],
}

impl Sums {
    /// Every sum times `s`.
    #[inline(always)]
    fn scaled(&self, s: f32) -> Sums {
        Sums {
            w: self.w * s,
            v: self.v * s,
            g: self.g * s,
            lit: self.lit.map(|l| l.map(|c| c * s)),
            grad: self.grad.map(|c| c * s),
        }
    }

    /// The sums of `self` and `o`.
    #[inline(always)]
    fn plus(&self, o: &Sums) -> Sums {
        Sums {
            w: self.w + o.w,
            v: self.v + o.v,
            g: self.g + o.g,
            lit: std::array::from_fn(|l| std::array::from_fn(|c| self.lit[l][c] + o.lit[l][c])),
            grad: std::array::from_fn(|c| self.grad[c] + o.grad[c]),
        }
    }
}

/// Where a sample plane meets slice `at.k`'s voxels: the plane's offset's integer part in the
/// intermediate image (signed: a plane beyond an outer slice can start left of it) and the
/// voxels' bilinear weights there (`at.fi`, `at.fj`; `at.u0`, `at.v0` unused).
#[derive(Clone, Copy)]
struct On {
    u0: isize,
    v0: isize,
    at: Place,
}

impl On {
    /// Slice `pl` at its own position.
    fn slice(pl: &Place) -> On {
        On {
            u0: pl.u0 as isize,
            v0: pl.v0 as isize,
            at: *pl,
        }
    }

    /// Slice `k` where the plane at position `pos` along the slice axis lies.
    fn new(f: &Factorization, k: usize, pos: f64) -> On {
        let o = f.shear_point(0.0, 0.0, pos);
        let (fi0, fj0) = (o[0].floor(), o[1].floor());
        On {
            u0: fi0 as isize,
            v0: fj0 as isize,
            at: Place {
                k,
                u0: 0,
                v0: 0,
                fi: (o[0] - fi0) as f32,
                fj: (o[1] - fj0) as f32,
            },
        }
    }
}

/// A plane between two slices (or beyond an outer one): where it meets the slice in front's
/// and the slice behind's voxels, and its position along the slice axis.
#[derive(Clone, Copy)]
struct PlanePlace {
    front: On,
    back: On,
    pos: f64,
}

impl Ctx<'_> {
    /// [`Sums`] over `t`.
    #[inline(always)]
    fn sums<const SHADED: bool, const RAMP: bool>(&self, t: &Taps) -> Sums {
        let (w, v) = t.value(self);
        if SHADED && !self.gradients.is_empty() {
            let (_, grad) = self.gradient(t);
            return Sums {
                w,
                v,
                g: self.ramp::<RAMP>(t),
                lit: [[0.0; 4]; 2],
                grad: grad.map(|c| c * w),
            };
        }
        let (g, lit) = self.extras::<SHADED, RAMP>(t);
        Sums {
            w,
            v,
            g,
            lit,
            grad: [0.0; 3],
        }
    }

    /// [`Sums`] of the voxels of `on` that sample intermediate pixel `(u, v)`; none where
    /// the pixel lies outside them.
    #[inline(always)]
    fn sums_on<const SHADED: bool, const RAMP: bool, const CUT: bool>(
        &self,
        on: &On,
        (u, v): (usize, usize),
    ) -> Sums {
        let (a, b) = (u as isize - on.u0, v as isize - on.v0);
        if a < 0 || b < 0 || a as usize > self.ni || b as usize > self.nj {
            return Sums::default();
        }
        self.sums::<SHADED, RAMP>(&self.taps::<CUT>(&on.at, a as usize, b as usize))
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
    /// Per slice (order index), the `planes − 1` planes in front of it: between it and the
    /// slice in front, or before the first slice; the last entry, those behind the last.
    plane_places: Vec<Vec<PlanePlace>>,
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
                                self.exit_planes::<SHADED, RAMP, CUT>(px, n_slice, &ft, (u, v));
                            }
                            continue;
                        }
                        if self.planes > 1 {
                            // The planes sample voxels the two slices' samples do not: their
                            // segments are tested one by one.
                            self.planes_between::<SHADED, RAMP, CUT>(
                                px,
                                n_slice,
                                pl,
                                front,
                                &taps,
                                (u, v),
                            );
                            if n_slice + 1 == self.places.len() {
                                self.exit_planes::<SHADED, RAMP, CUT>(
                                    px,
                                    self.places.len(),
                                    &taps,
                                    (u, v),
                                );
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
    /// The `planes − 1` segments behind the slice in front (`fp`, its sample `taps` at
    /// intermediate pixel `uv`) where the ray leaves the voxels, up to the next slice (order
    /// index `n`; `places.len()` past the last): each plane samples the front slice's voxels
    /// where the ray crosses it, with their weight falling off linearly towards the next
    /// slice, as a trilinear sample between them does.
    #[inline(never)]
    fn exit_planes<const SHADED: bool, const RAMP: bool, const CUT: bool>(
        &self,
        px: &mut [f32; 4],
        n: usize,
        taps: &Taps,
        uv: (usize, usize),
    ) {
        let ctx = self.ctx;
        let mut prev = ctx.sums::<SHADED, RAMP>(taps);
        if prev.w <= 0.0 {
            return;
        }
        let m = self.planes;
        for (q, plane) in self.plane_places[n].iter().enumerate() {
            let t1 = (q + 1) as f32 / m as f32;
            let cur = ctx
                .sums_on::<SHADED, RAMP, CUT>(&plane.front, uv)
                .scaled(1.0 - t1);
            self.plane_segment::<SHADED, RAMP>(px, &prev, &cur, plane.pos);
            prev = cur;
        }
    }

    /// The `planes` segments from the slice in front (`front`) to slice `pl` (order index
    /// `n`, its sample `taps`) at intermediate pixel `uv`, composited into `px`. Each plane
    /// between them is the trilinear sample where the ray crosses it: the two slices'
    /// voxels at the plane's own bilinear weights, blended by its distance from each (the
    /// ray moves across the slices by up to a voxel from one to the next, so blending the
    /// slices' own samples instead leaves an error that more planes do not remove). Without
    /// a slice in front (the ray's first), the planes in front of this one see its voxels
    /// alone, with the weight falling off away from it.
    #[inline(never)]
    #[allow(clippy::too_many_arguments)]
    fn planes_between<const SHADED: bool, const RAMP: bool, const CUT: bool>(
        &self,
        px: &mut [f32; 4],
        n: usize,
        pl: &Place,
        front: Option<&Place>,
        taps: &Taps,
        (u, v): (usize, usize),
    ) {
        let ctx = self.ctx;
        let back = ctx.sums::<SHADED, RAMP>(taps);
        let mut prev = front
            .map(|fp| ctx.sums_on::<SHADED, RAMP, CUT>(&On::slice(fp), (u, v)))
            .unwrap_or_default();
        let m = self.planes;
        for (q, plane) in self.plane_places[n].iter().enumerate() {
            let t1 = (q + 1) as f32 / m as f32;
            let mut cur = ctx
                .sums_on::<SHADED, RAMP, CUT>(&plane.back, (u, v))
                .scaled(t1);
            if front.is_some() {
                let f = ctx.sums_on::<SHADED, RAMP, CUT>(&plane.front, (u, v));
                cur = cur.plus(&f.scaled(1.0 - t1));
            }
            self.plane_segment::<SHADED, RAMP>(px, &prev, &cur, plane.pos);
            prev = cur;
        }
        self.plane_segment::<SHADED, RAMP>(px, &prev, &back, pl.k as f64);
    }

    /// The segment from plane sample `a` to plane sample `b` (at position `pos` along the
    /// slice axis), composited into `px` with `b`'s weight; from `b` alone where `a` has no
    /// voxels.
    #[inline(always)]
    fn plane_segment<const SHADED: bool, const RAMP: bool>(
        &self,
        px: &mut [f32; 4],
        a: &Sums,
        b: &Sums,
        pos: f64,
    ) {
        if b.w < TINY_WEIGHT {
            return;
        }
        let vb = b.v / b.w;
        let va = if a.w < TINY_WEIGHT { vb } else { a.v / a.w };
        let x = self.pre.nodes(va, vb);
        if self.pre.transparent_at(x) {
            return;
        }
        let lit = if SHADED && !self.ctx.gradients.is_empty() {
            // The segment's normal from the gradient at its middle.
            let gb = b.grad.map(|c| c / b.w);
            let ga = if a.w < TINY_WEIGHT {
                gb
            } else {
                a.grad.map(|c| c / a.w)
            };
            self.ctx.lit(mid(ga, gb), b.w)
        } else {
            b.lit
        };
        let c = self.segment::<SHADED, RAMP>(x, b.w, b.g, lit);
        let cf = self
            .cue_k
            .map_or(1.0, |(rho_dk, k0)| (-rho_dk * (pos - k0)).exp() as f32);
        over(px, c, b.w, cf);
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
    let m = p.planes.max(1);
    let dir = if f.k_increases { 1.0 } else { -1.0 };
    let plane_places = (0..=places.len())
        .map(|n| {
            let front = n.checked_sub(1).map(|i| places[i].k);
            let back = places.get(n).map(|pl| pl.k);
            (1..m)
                .filter_map(|q| {
                    let t = q as f64 / m as f64;
                    let (kf, kb, pos) = match (front, back) {
                        (Some(kf), Some(kb)) => (kf, kb, kf as f64 + (kb as f64 - kf as f64) * t),
                        (None, Some(kb)) => (kb, kb, kb as f64 - dir * (1.0 - t)),
                        (Some(kf), None) => (kf, kf, kf as f64 + dir * t),
                        (None, None) => return None,
                    };
                    Some(PlanePlace {
                        front: On::new(f, kf, pos),
                        back: On::new(f, kb, pos),
                        pos,
                    })
                })
                .collect()
        })
        .collect();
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
        planes: m,
        cue_k: p.depth_cue.map(|d| (d.density * dcoef[2], k0)),
        plane_places,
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
