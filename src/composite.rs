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

use rayon::prelude::*;

use crate::classify::{AxisVolume, ClassifiedVolume, Mode, ViewTable};
use crate::factor::Factorization;
use crate::rle::RleVolume;
use crate::sample::{self, Accumulate, Max, Mean, Min};
use crate::shading::{DepthCue, ShadeTable};

/// Sampling within a slice.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Interp {
    /// Nearest voxel.
    Nearest,
    /// Bilinear blend of the four neighbouring voxels.
    #[default]
    Bilinear,
}

impl Interp {
    /// Parses `nearest` or `bilinear` (also `trilinear`, which means bilinear here).
    pub fn parse(s: &str) -> crate::Result<Self> {
        match s {
            "nearest" => Ok(Interp::Nearest),
            "bilinear" | "linear" | "trilinear" => Ok(Interp::Bilinear),
            _ => Err(crate::Error::invalid(format!(
                "unknown interpolation '{s}' (nearest, bilinear)"
            ))),
        }
    }
}

/// The intermediate image: premultiplied RGBA, aligned with the slices.
#[derive(Clone, Debug)]
pub struct IntermediateImage {
    /// Width (along i).
    pub width: usize,
    /// Height (along j).
    pub height: usize,
    /// Pixels, row-major.
    pub data: Vec<[f32; 4]>,
    /// True when every pixel is grey (r = g = b), so that the warp may blend one channel.
    pub grey: bool,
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
}

/// Composites every slice of `cv` for factorisation `f` into a new intermediate image.
///
/// Composite mode walks the run-length encoding ([`crate::rle`]) with opaque-pixel skipping,
/// in parallel bands of intermediate scanlines; the intensity modes, which have no
/// transparency to skip, composite the dense slices.
pub fn composite(
    cv: &ClassifiedVolume,
    f: &Factorization,
    p: &CompositeParams,
) -> IntermediateImage {
    let near = p.interp == Interp::Nearest;
    let t = &p.table.entries[..];
    if p.mode == Mode::Composite {
        let rle = cv.rle(f.axis);
        let shade: &[[[f32; 4]; 2]] = p.shade.map_or(&[], |s| &s.entries[..]);
        let shaded = !shade.is_empty() && !rle.normal.is_empty();
        let grey = cv.is_grey() && p.shade.is_none_or(|s| s.is_grey());
        let (dc, mo) = (p.depth_cue, p.max_opacity);
        return match (shaded, near, grey) {
            (false, false, false) => run_rle::<false, false, false>(rle, f, t, shade, dc, mo),
            (false, false, true) => run_rle::<false, false, true>(rle, f, t, shade, dc, mo),
            (false, true, false) => run_rle::<false, true, false>(rle, f, t, shade, dc, mo),
            (false, true, true) => run_rle::<false, true, true>(rle, f, t, shade, dc, mo),
            (true, false, false) => run_rle::<true, false, false>(rle, f, t, shade, dc, mo),
            (true, false, true) => run_rle::<true, false, true>(rle, f, t, shade, dc, mo),
            (true, true, false) => run_rle::<true, true, false>(rle, f, t, shade, dc, mo),
            (true, true, true) => run_rle::<true, true, true>(rle, f, t, shade, dc, mo),
        };
    }
    let mut img = accumulate_intensity(cv, f, t, p.mode, near);
    for px in img.data.iter_mut() {
        *px = sample::finish_intensity(cv, p.mode, *px);
    }
    img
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
    for px in img.data.iter_mut() {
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
    IntermediateImage {
        width: w,
        height: h,
        data,
        grey: false,
    }
}

/// Per-slice compositing parameters.
struct SliceParams {
    k: usize,
    ui0: usize,
    vj0: usize,
    /// Bilinear weights of voxels (i−1, j−1), (i, j−1), (i−1, j), (i, j) for pixel (i, j).
    wgt: [f32; 4],
    /// The same times the slice's fog factor (colour channels).
    cw: [f32; 4],
    /// The slice's fog factor.
    cf: f32,
    /// Nearest: column and row offsets into the two decoded rows.
    ni_off: usize,
    nj_off: usize,
}

/// One decoded voxel scanline: premultiplied, shaded colours at `i + 1` for voxel `i`, zero
/// elsewhere. With early termination only the voxels that still feed an open pixel are
/// decoded; `written` records the ranges written so that exactly those are cleared again.
struct Scratch {
    buf: Vec<[f32; 4]>,
    row: Option<(usize, usize)>,
    written: Vec<(usize, usize)>,
}

impl Scratch {
    fn new(len: usize) -> Self {
        Scratch {
            buf: vec![[0.0; 4]; len],
            row: None,
            written: Vec::new(),
        }
    }

    fn clear(&mut self) {
        for &(s, e) in &self.written {
            self.buf[s..e].fill([0.0; 4]);
        }
        self.written.clear();
        self.row = None;
    }

    /// Decodes scanline (j, k). `open` gives, for the two intermediate scanlines this voxel
    /// row feeds, their opaque-pixel links (None: that scanline is not composited here, so it
    /// needs nothing); `None` altogether means every voxel is needed (no early termination).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn decode<const SHADED: bool, const GREY: bool>(
        &mut self,
        rle: &RleVolume,
        j: usize,
        k: usize,
        t: &[[f32; 4]],
        shade: &[[[f32; 4]; 2]],
        ui0: usize,
        mut open: Option<[Option<&mut [u32]>; 2]>,
    ) {
        self.clear();
        let colour = |c: u16, m: u16| -> [f32; 4] {
            let e = t[c as usize];
            if SHADED {
                let s = &shade[m as usize];
                if GREY {
                    [e[0] * s[0][0] + e[3] * s[1][0], 0.0, 0.0, e[3]]
                } else {
                    sample::shade(e, s)
                }
            } else {
                e
            }
        };
        let normal = |q: usize| if SHADED { rle.normal[q] } else { 0 };
        for sp in rle.row(j, k) {
            let (s, o, n) = (sp.start as usize, sp.offset as usize, sp.len as usize);
            let e = s + n;
            let Some(links) = open.as_mut() else {
                for i in s..e {
                    self.buf[i + 1] = colour(rle.class[o + i - s], normal(o + i - s));
                }
                self.written.push((s + 1, e + 1));
                continue;
            };
            // Voxel i feeds pixels ui0 + i and ui0 + i + 1 of both scanlines: it is needed when
            // one of them is still open. Jump over voxels whose pixels are all opaque.
            let mut i = s;
            while i < e {
                let mut u = usize::MAX;
                for l in links.iter_mut().flatten() {
                    u = u.min(next_open(l, ui0 + i));
                }
                let first = i.max((u - ui0).saturating_sub(1));
                if first >= e {
                    break;
                }
                self.buf[first + 1] = colour(rle.class[o + first - s], normal(o + first - s));
                match self.written.last_mut() {
                    Some(last) if last.1 == first + 1 => last.1 += 1,
                    _ => self.written.push((first + 1, first + 2)),
                }
                i = first + 1;
            }
        }
        self.row = Some((j, k));
    }
}

/// Path-halving find over opaque-pixel links: the first pixel at or after `u` that is not
/// opaque.
#[inline(always)]
fn next_open(links: &mut [u32], mut u: usize) -> usize {
    while links[u] as usize != u {
        let n = links[u] as usize;
        links[u] = links[n];
        u = n;
    }
    u
}

/// Composite mode over the run-length encoding, in parallel bands of intermediate scanlines;
/// each band composites all slices front to back. Every pixel's value depends only on its own
/// samples, so the result is the same for any thread count.
fn run_rle<const SHADED: bool, const NEAREST: bool, const GREY: bool>(
    rle: &RleVolume,
    f: &Factorization,
    t: &[[f32; 4]],
    shade: &[[[f32; 4]; 2]],
    depth_cue: Option<DepthCue>,
    max_opacity: f32,
) -> IntermediateImage {
    let [w, h] = f.inter_size;
    let [ni, nj, _] = rle.n;
    let early = max_opacity < 1.0;
    let dcoef = f.depth_coefficients();
    let k0 = f.slice_order().next().unwrap_or(0) as f64;
    let params: Vec<SliceParams> = f
        .slice_order()
        .map(|k| {
            let o = f.slice_offset(k);
            let (fi0, fj0) = (o[0].floor(), o[1].floor());
            let (fi, fj) = ((o[0] - fi0) as f32, (o[1] - fj0) as f32);
            let cf = depth_cue.map_or(1.0, |d| {
                (-d.density * dcoef[2] * (k as f64 - k0)).exp() as f32
            });
            let wgt = [
                fj * fi,
                fj * (1.0 - fi),
                (1.0 - fj) * fi,
                (1.0 - fj) * (1.0 - fi),
            ];
            SliceParams {
                k,
                ui0: fi0 as usize,
                vj0: fj0 as usize,
                wgt,
                cw: wgt.map(|x| x * cf),
                cf,
                ni_off: usize::from(fi <= 0.5),
                nj_off: usize::from(fj <= 0.5),
            }
        })
        .collect();
    let mut data = vec![[0.0f32; 4]; w * h];
    // Bands: enough for load balancing across threads, tall enough to reuse decoded rows.
    let band = (h / (rayon::current_num_threads() * 8)).clamp(4, 64);
    data.par_chunks_mut(band * w)
        .enumerate()
        .for_each(|(bi, chunk)| {
            let v0 = bi * band;
            let rows = chunk.len() / w;
            let mut links: Vec<u32> = Vec::with_capacity(rows * (w + 1));
            for _ in 0..rows {
                links.extend(0..=w as u32);
            }
            let zero = vec![[0.0f32; 4]; ni + 2];
            let mut scratch = [Scratch::new(ni + 2), Scratch::new(ni + 2)];
            let mut merged: Vec<(usize, usize)> = Vec::new();
            for p in &params {
                let vlo = v0.max(p.vj0);
                let vhi = (v0 + rows).min(p.vj0 + nj + 1);
                for v in vlo..vhi {
                    let b = v - p.vj0;
                    // Scanline v blends voxel rows b−1 (weight fj) and b (weight 1−fj).
                    let (ja, jb) = (b.checked_sub(1), (b < nj).then_some(b));
                    // Keep a decoded row that is still needed; decode the other. A voxel row j
                    // feeds scanlines p.vj0 + j (as row b) and p.vj0 + j + 1 (as row b − 1).
                    let cached = |s: &[Scratch; 2], j: Option<usize>| {
                        j.and_then(|j| s.iter().position(|x| x.row == Some((j, p.k))))
                    };
                    let (mut ia, mut ib) = (cached(&scratch, ja), cached(&scratch, jb));
                    let decode = |slot: usize,
                                  j: usize,
                                  scratch: &mut [Scratch; 2],
                                  links: &mut [u32]| {
                        let open = if early {
                            // The link rows of the two scanlines, when this band still composites
                            // them in this slice (scanlines before v are done).
                            let (va, vb) = (p.vj0 + j, p.vj0 + j + 1);
                            let inside = |x: usize| x >= v && x < vhi;
                            let stride = w + 1;
                            let (lo_rows, hi_rows) =
                                links.split_at_mut((vb - v0).min(rows) * stride);
                            let la = inside(va)
                                .then(|| &mut lo_rows[(va - v0) * stride..(va - v0 + 1) * stride]);
                            let lb = inside(vb).then(|| &mut hi_rows[..stride]);
                            Some([la, lb])
                        } else {
                            None
                        };
                        scratch[slot].decode::<SHADED, GREY>(rle, j, p.k, t, shade, p.ui0, open);
                    };
                    if let (None, Some(j)) = (ia, ja) {
                        let slot = ib.map_or(0, |o| 1 - o);
                        decode(slot, j, &mut scratch, &mut links);
                        ia = Some(slot);
                    }
                    if let (None, Some(j)) = (ib, jb) {
                        let slot = ia.map_or(1, |o| 1 - o);
                        decode(slot, j, &mut scratch, &mut links);
                        ib = Some(slot);
                    }
                    // Pixel intervals: a span of voxels [s, s+len) feeds pixels a in [s, s+len].
                    merged.clear();
                    let ra = ja.map_or(&[][..], |j| rle.row(j, p.k));
                    let rb = jb.map_or(&[][..], |j| rle.row(j, p.k));
                    let (mut x, mut y) = (0, 0);
                    while x < ra.len() || y < rb.len() {
                        let take_a = y >= rb.len() || (x < ra.len() && ra[x].start <= rb[y].start);
                        let sp = if take_a {
                            x += 1;
                            ra[x - 1]
                        } else {
                            y += 1;
                            rb[y - 1]
                        };
                        let (s, e) = (sp.start as usize, (sp.start + sp.len) as usize);
                        match merged.last_mut() {
                            Some(last) if s <= last.1 + 1 => last.1 = last.1.max(e),
                            _ => merged.push((s, e)),
                        }
                    }
                    if merged.is_empty() {
                        continue;
                    }
                    let bufa = ia.map_or(&zero[..], |i| &scratch[i].buf[..]);
                    let bufb = ib.map_or(&zero[..], |i| &scratch[i].buf[..]);
                    let row = &mut chunk[(v - v0) * w..(v - v0 + 1) * w];
                    let lk = &mut links[(v - v0) * (w + 1)..(v - v0 + 1) * (w + 1)];
                    for &(s, e) in &merged {
                        let (u0, u1) = (p.ui0 + s, p.ui0 + e);
                        let mut u = if early { next_open(lk, u0) } else { u0 };
                        while u <= u1 {
                            let a = u - p.ui0;
                            let smp = if NEAREST {
                                let src = if p.nj_off == 1 { bufb } else { bufa };
                                let v = src[a + p.ni_off];
                                [v[0] * p.cf, v[1] * p.cf, v[2] * p.cf, v[3]]
                            } else if GREY {
                                [
                                    bufa[a][0] * p.cw[0]
                                        + bufa[a + 1][0] * p.cw[1]
                                        + bufb[a][0] * p.cw[2]
                                        + bufb[a + 1][0] * p.cw[3],
                                    0.0,
                                    0.0,
                                    bufa[a][3] * p.wgt[0]
                                        + bufa[a + 1][3] * p.wgt[1]
                                        + bufb[a][3] * p.wgt[2]
                                        + bufb[a + 1][3] * p.wgt[3],
                                ]
                            } else {
                                let top = blend4(bufa[a], bufa[a + 1], p, 0);
                                let bot = blend4(bufb[a], bufb[a + 1], p, 2);
                                [
                                    top[0] + bot[0],
                                    top[1] + bot[1],
                                    top[2] + bot[2],
                                    top[3] + bot[3],
                                ]
                            };
                            let px = &mut row[u];
                            let tr = 1.0 - px[3];
                            px[0] += tr * smp[0];
                            if !GREY {
                                px[1] += tr * smp[1];
                                px[2] += tr * smp[2];
                            }
                            px[3] += tr * smp[3];
                            if early {
                                if px[3] >= max_opacity {
                                    lk[u] = u as u32 + 1;
                                }
                                u = next_open(lk, u + 1);
                            } else {
                                u += 1;
                            }
                        }
                    }
                }
                scratch[0].clear();
                scratch[1].clear();
            }
            if GREY {
                for px in chunk.iter_mut() {
                    px[1] = px[0];
                    px[2] = px[0];
                }
            }
            if let Some(d) = depth_cue {
                fog_fixup(chunk, w, v0, d, dcoef, k0);
            }
        });
    IntermediateImage {
        width: w,
        height: h,
        data,
        grey: GREY,
    }
}

#[inline(always)]
fn blend4(a: [f32; 4], b: [f32; 4], p: &SliceParams, o: usize) -> [f32; 4] {
    [
        a[0] * p.cw[o] + b[0] * p.cw[o + 1],
        a[1] * p.cw[o] + b[1] * p.cw[o + 1],
        a[2] * p.cw[o] + b[2] * p.cw[o + 1],
        a[3] * p.wgt[o] + b[3] * p.wgt[o + 1],
    ]
}

/// The per-pixel part of the fog factor, `front·exp(−ρ(du·u + dv·v + d0 + dk·k0))`, for the
/// rows starting at intermediate row `v0`.
fn fog_fixup(rows: &mut [[f32; 4]], w: usize, v0: usize, d: DepthCue, dcoef: [f64; 4], k0: f64) {
    let [du, dv, dk, d0] = dcoef;
    let step_u = (-d.density * du).exp();
    for (r, row) in rows.chunks_mut(w).enumerate() {
        let v = (v0 + r) as f64;
        let mut fac = d.front * (-d.density * (d0 + dk * k0 + dv * v)).exp();
        for px in row {
            let c = fac as f32;
            px[0] *= c;
            px[1] *= c;
            px[2] *= c;
            fac *= step_u;
        }
    }
}
