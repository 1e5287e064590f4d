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
//! Voxels come from the run-length encoding (transparent ones are never touched) and are
//! spread onto the pixels they feed; opaque pixels are skipped (early termination).

use rayon::prelude::*;

use super::cut::{Cut, CutRows};
use super::fog::Fog;
use super::opaque::{next_open, opaque_words};
use super::planes::{sample_planes, weigh_planes, SliceParams};
use super::rows::{Cursor, FAR};
use super::{content_bounds, IntermediateImage, Pixels};
use crate::classify::{ClassifiedVolume, ViewTable};
use crate::factor::{Factorization, LightShear};
use crate::rle::{Encodings, RleVolume, Span};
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
    /// Depth cueing.
    pub depth_cue: Option<DepthCue>,
    /// Early termination threshold; ≥ 1 never stops early.
    pub max_opacity: f32,
    /// The cut in this volume's voxels, if any: voxels it does not keep are transparent to
    /// the viewer and to the light.
    pub clip: Option<&'a Cut>,
}

/// A spread sample: the colour without the shadow light (premultiplied), the opacity, and
/// the shadow light's share of the colour.
type Acc = [f32; 8];
const ZERO: Acc = [0.0; 8];

/// What every band reads.
struct Frame<'a> {
    rle: &'a RleVolume,
    cut: Option<&'a CutRows>,
    t: &'a [[f32; 4]],
    light_alpha: Vec<f32>,
    base: &'a [[[f32; 4]; 2]],
    lit: &'a [[[f32; 4]; 2]],
    shaded: bool,
    max_opacity: f32,
}

/// A slice as the light sees it: its offset in the shadow buffer and its weights.
struct LightSlice {
    k: usize,
    ui0: usize,
    vj0: isize,
    /// Weights of the left and right voxel of rows j − 1 and j.
    w: [[f32; 2]; 2],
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

/// Composites every slice of `cv` for factorisation `f` into a new intermediate image, with
/// one-pass shadows (RGBA pixels, bilinear, one sample per slice).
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
    let shaded = !rle.normals().is_empty();
    assert!(
        !shaded || (rle.max_normal() as usize) < p.shading.base.len().min(p.shading.lit.len()),
        "the shading tables have fewer entries than the volume's normals"
    );
    let fr = Frame {
        rle,
        cut,
        t,
        light_alpha: p.light_table.entries.iter().map(|e| e[3]).collect(),
        base: &p.shading.base,
        lit: &p.shading.lit,
        shaded,
        max_opacity: p.max_opacity,
    };
    let [w, h] = f.inter_size;
    let bounds = match cut {
        None => content_bounds(f, false, |k| rle.slice_box(k).map(|x| x as usize)),
        Some(c) => content_bounds(f, false, |k| c.slice_box(k)),
    };
    let planes = sample_planes(f, 1, rle.n());
    let params = weigh_planes(&planes, f, rle, p.depth_cue, false);
    let light: Vec<LightSlice> = params
        .iter()
        .map(|sp| {
            let o = p.light.slice_offset(sp.k);
            let (fi0, fj0) = (o[0].floor(), o[1].floor());
            let (fi, fj) = ((o[0] - fi0) as f32, (o[1] - fj0) as f32);
            LightSlice {
                k: sp.k,
                ui0: fi0 as usize,
                vj0: fj0 as isize,
                w: [
                    [fj * fi, fj * (1.0 - fi)],
                    [(1.0 - fj) * fi, (1.0 - fj) * (1.0 - fi)],
                ],
            }
        })
        .collect();
    let lookups: Vec<Lookup> = params
        .iter()
        .map(|sp| {
            let (o, lo) = (f.slice_offset(sp.k), p.light.slice_offset(sp.k));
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
    let mut data = vec![[0.0f32; 4]; w * h];
    let [_, _, v_lo, v_hi] = bounds;
    if v_lo < v_hi {
        // Few bands: each composites the light rows its scanlines read, and neighbouring
        // bands' rows overlap by the drift of the two shears over the slices.
        let bands = (rayon::current_num_threads() * 2).max(1);
        let band = (v_hi - v_lo).div_ceil(bands).max(1);
        let early = p.max_opacity < 1.0;
        // Grey classes under grey light: one colour channel computed.
        let grey = cv.is_grey() && grey_table(fr.base) && grey_table(fr.lit);
        data[v_lo * w..v_hi * w]
            .par_chunks_mut(band * w)
            .enumerate()
            .for_each(|(bi, chunk)| {
                let v0 = v_lo + bi * band;
                let args = (&fr, &params[..], &light[..], &lookups[..], &reach[..]);
                match (early, grey) {
                    (true, true) => run_band::<true, true>(args, p, chunk, w, v0),
                    (true, false) => run_band::<true, false>(args, p, chunk, w, v0),
                    (false, true) => run_band::<false, true>(args, p, chunk, w, v0),
                    (false, false) => run_band::<false, false>(args, p, chunk, w, v0),
                }
                if let Some(fog) = &fog {
                    fog.apply(chunk, w, v0);
                }
            });
    }
    IntermediateImage {
        width: w,
        height: h,
        pixels: Pixels::Rgba(data),
        bounds,
        sampling: (1, 0),
    }
}

/// What a band reads: the frame, the image slices, the light slices, the lookups and the
/// rows they reach (see [`run_band`]).
type Band<'a> = (
    &'a Frame<'a>,
    &'a [SliceParams],
    &'a [LightSlice],
    &'a [Lookup],
    &'a [(isize, isize)],
);

/// The shadow-buffer rows a scanline reads (None: outside the buffer).
type LightRows<'a> = (Option<&'a [f32]>, Option<&'a [f32]>);

/// Whether every entry of a shading table is grey.
fn grey_table(t: &[[[f32; 4]; 2]]) -> bool {
    t.iter()
        .all(|e| e.iter().all(|c| c[0] == c[1] && c[1] == c[2]))
}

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
    if s <= 1 {
        return composite_shadowed(cv, enc, f, p);
    }
    super::supersample::supersampled(f, s, 1, |phase| composite_shadowed(cv, enc, phase, p))
}

/// The spans of row `j` (if it exists) of slice `k`, cut when there is a cut.
fn row_spans<'s>(fr: &'s Frame, j: isize, k: usize, buf: &'s mut Vec<Span>) -> &'s [Span] {
    let nj = fr.rle.n()[1] as isize;
    if j < 0 || j >= nj {
        return &[];
    }
    let spans = fr.rle.row(j as usize, k);
    match fr.cut {
        None => spans,
        Some(c) => c.cut(spans, j as usize, k, (0, FAR), buf),
    }
}

/// Composites the scanlines `v0 ..` of `chunk` (whole rows of width `w`) through every
/// slice, with the band's own shadow-buffer rows. `reach[n]`: the least and greatest row
/// shift `fy` of image slices `n ..` (the light rows the band still reads from slice n on).
fn run_band<const EARLY: bool, const GREY: bool>(
    (fr, params, light, lookups, reach): Band,
    p: &ShadowParams,
    chunk: &mut [[f32; 4]],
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
    // Shadow-buffer rows l0 .. l1, one column of margin each side (column x + 1 holds
    // buffer column x), so that reads one pixel beyond the buffer find zero.
    let sw = lw + 2;
    let mut shadow = vec![0.0f32; (l1 - l0).max(0) as usize * sw];
    let stride = opaque_words(w);
    let mut opaque = vec![0u64; if EARLY { rows * stride } else { 0 }];
    // The light's own early termination: buffer pixels past the threshold take no more.
    let lstride = opaque_words(sw);
    let mut lopaque = vec![
        0u64;
        if EARLY {
            (l1 - l0).max(0) as usize * lstride
        } else {
            0
        }
    ];
    let (mut buf_a, mut buf_b) = (Vec::new(), Vec::new());
    for (n, sp) in params.iter().enumerate() {
        if n >= p.bias {
            let ls = &light[n - p.bias];
            let (q0, q1) = window(n);
            for q in q0.max(l0)..q1.min(l1) {
                let b = q - ls.vj0;
                let ra = row_spans(fr, b - 1, ls.k, &mut buf_a);
                let rb = row_spans(fr, b, ls.k, &mut buf_b);
                if ra.is_empty() && rb.is_empty() {
                    continue;
                }
                let r = (q - l0) as usize;
                shadow_row::<EARLY>(
                    fr,
                    ls,
                    [ra, rb],
                    &mut shadow[r * sw..(r + 1) * sw],
                    if EARLY {
                        &mut lopaque[r * lstride..(r + 1) * lstride]
                    } else {
                        &mut []
                    },
                );
            }
        }
        let lk = lookups[n];
        let (j0, j1) = sp.rows;
        let vlo = v0.max(sp.vj0 + j0);
        let vhi = (v0 + rows).min(sp.vj0 + j1 + 1);
        for v in vlo..vhi {
            let b = (v - sp.vj0) as isize;
            let ra = row_spans(fr, b - 1, sp.k, &mut buf_a);
            let rb = row_spans(fr, b, sp.k, &mut buf_b);
            if ra.is_empty() && rb.is_empty() {
                continue;
            }
            let r = v - v0;
            let srow = |q: isize| {
                (l0..l1)
                    .contains(&q)
                    .then(|| &shadow[(q - l0) as usize * sw..][..sw])
            };
            let q = v as isize + lk.fy;
            let light_rows = (srow(q), srow(q + 1));
            image_row::<EARLY, GREY>(
                fr,
                sp,
                (lk, light_rows),
                [ra, rb],
                &mut chunk[r * w..(r + 1) * w],
                if EARLY {
                    &mut opaque[r * stride..(r + 1) * stride]
                } else {
                    &mut []
                },
            );
        }
    }
}

/// Walks the pixels one slice's voxel rows j − 1 and j (`rows`) feed, as `scan_rows` does:
/// pixel `a` (intermediate pixel `u0 + a`) has the left-hand taps of voxel a − 1 and the
/// right-hand ones of voxel a of both rows (`tap` of a packed voxel, `zero` outside the
/// spans), the right-hand ones carried over as the next pixel's left-hand ones; with
/// `EARLY`, pixels whose bit is set in `bits` are jumped over a word at a time. `body` gets
/// the intermediate pixel and the taps, and returns whether the pixel became opaque.
#[inline(always)]
fn walk<T: Copy, const EARLY: bool>(
    rows: [&[Span]; 2],
    u0: usize,
    bits: &mut [u64],
    zero: T,
    tap: impl Fn(usize) -> T,
    mut body: impl FnMut(usize, [T; 2], [T; 2]) -> bool,
) {
    let mut idx = [0usize; 2];
    let mut cur = [Cursor::at(rows[0], 0), Cursor::at(rows[1], 0)];
    let limit = rows
        .iter()
        .filter_map(|r| r.last())
        .map(|s| (s.start + s.len) as usize)
        .max()
        .unwrap_or(0);
    let at = |c: &Cursor, i: usize| {
        if c.has(i) {
            tap(c.off.wrapping_add(i))
        } else {
            zero
        }
    };
    let (mut a, mut last, mut carry) = (0usize, FAR, [zero; 2]);
    loop {
        for r in 0..2 {
            while cur[r].end < a {
                idx[r] += 1;
                cur[r] = Cursor::at(rows[r], idx[r]);
            }
        }
        let next = cur[0].start.min(cur[1].start);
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
            [at(&cur[0], l), at(&cur[1], l)]
        };
        let right = [at(&cur[0], a), at(&cur[1], a)];
        carry = right;
        last = a;
        if body(u, left, right) && EARLY {
            bits[u / 64] |= 1 << (u % 64);
        }
        a += 1;
    }
}

/// Composites the light opacity of one slice's voxel rows j − 1 and j into the
/// shadow-buffer row `srow` (column x + 1 holds buffer column x), `S += (1 − S)·α`, setting
/// the opaque bits (columns as stored) of pixels that pass the threshold.
fn shadow_row<const EARLY: bool>(
    fr: &Frame,
    ls: &LightSlice,
    rows: [&[Span]; 2],
    srow: &mut [f32],
    bits: &mut [u64],
) {
    let classes = fr.rle.classes();
    let w = ls.w;
    walk::<f32, EARLY>(
        rows,
        1 + ls.ui0,
        bits,
        0.0,
        |q| fr.light_alpha[classes[q] as usize],
        |u, l, r| {
            let a = l[0] * w[0][0] + r[0] * w[0][1] + l[1] * w[1][0] + r[1] * w[1][1];
            let s = &mut srow[u];
            *s += (1.0 - *s) * a;
            *s >= fr.max_opacity
        },
    );
}

/// Composites one slice's voxel rows j − 1 and j into intermediate scanline `row`, the
/// shadow light's share of each sample scaled by its transmittance, read from the
/// shadow-buffer rows `light_rows` (None: outside the buffer, unshadowed). `GREY`: only the
/// first colour channel is computed (grey scenes).
#[allow(clippy::too_many_arguments)]
fn image_row<const EARLY: bool, const GREY: bool>(
    fr: &Frame,
    sp: &SliceParams,
    (lk, light_rows): (Lookup, LightRows),
    rows: [&[Span]; 2],
    row: &mut [[f32; 4]],
    opaque: &mut [u64],
) {
    let (classes, normals) = (fr.rle.classes(), fr.rle.normals());
    let tap = |q: usize| -> Acc {
        let e = fr.t[classes[q] as usize];
        if !fr.shaded {
            return [e[0], e[1], e[2], e[3], 0.0, 0.0, 0.0, 0.0];
        }
        let n = normals[q] as usize;
        let (b, l) = (&fr.base[n], &fr.lit[n]);
        let sh = |s: &[[f32; 4]; 2], c: usize| e[c] * s[0][c] + e[3] * s[1][c];
        if GREY {
            [sh(b, 0), 0.0, 0.0, e[3], sh(l, 0), 0.0, 0.0, 0.0]
        } else {
            [
                sh(b, 0),
                sh(b, 1),
                sh(b, 2),
                e[3],
                sh(l, 0),
                sh(l, 1),
                sh(l, 2),
                0.0,
            ]
        }
    };
    // The buffer's opacity at (x, y) bilinearly, zero outside it.
    let (gx, gy) = (lk.gx, lk.gy);
    let at = |r: Option<&[f32]>, x: isize| -> [f32; 2] {
        match (r, usize::try_from(x + 1)) {
            (Some(r), Ok(i)) => [
                r.get(i).copied().unwrap_or(0.0),
                r.get(i + 1).copied().unwrap_or(0.0),
            ],
            _ => [0.0; 2],
        }
    };
    let (aw, cw) = (sp.aw, sp.cw);
    walk::<Acc, EARLY>(rows, sp.ui0, opaque, ZERO, tap, |u, l, r| {
        let blend = |c: usize| {
            let w = if c == 3 { &aw } else { &cw };
            l[0][c] * w[0][0] + r[0][c] * w[0][1] + l[1][c] * w[1][0] + r[1][c] * w[1][1]
        };
        let alpha = blend(3);
        if alpha <= 0.0 {
            return false;
        }
        let chans = if GREY { 1 } else { 3 };
        let mut smp = [0.0f32; 4];
        smp[3] = alpha;
        let lit: [f32; 3] = std::array::from_fn(|c| if c < chans { blend(4 + c) } else { 0.0 });
        let tr = if lit.iter().any(|&x| x != 0.0) {
            let x = u as isize + lk.fx;
            let (top, bottom) = (at(light_rows.0, x), at(light_rows.1, x));
            let occ = (top[0] * (1.0 - gx) + top[1] * gx) * (1.0 - gy)
                + (bottom[0] * (1.0 - gx) + bottom[1] * gx) * gy;
            1.0 - occ
        } else {
            0.0
        };
        for c in 0..chans {
            smp[c] = blend(c) + tr * lit[c];
        }
        if GREY {
            smp[1] = smp[0];
            smp[2] = smp[0];
        }
        let px = &mut row[u];
        let left = 1.0 - px[3];
        for c in 0..4 {
            px[c] += left * smp[c];
        }
        px[3] >= fr.max_opacity
    });
}
