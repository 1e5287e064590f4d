//! The shadowed compositor's grey stretches two pixels at a time on SSE lanes (x86-64), as
//! the classic compositor's are (`pairs_grey`): the same operations in the same order as
//! the one-pixel loop of `shadow`, so both give the same bits.
//!
//! A grey tap has three numbers: the premultiplied grey without the shadow light, the
//! opacity, and the shadow light's grey. Two neighbouring pixels' taps of one voxel row are
//! two registers, `[g, a, g', a']` (the layout of the two pixels in the intermediate image)
//! and `[l, ·, l', ·]`; their light transmittances come from two unaligned loads of four
//! floats from each shadow-buffer row, at the two pixels' left-hand light rays and one
//! further, whose lanes 0 and 1 are the two pixels' bilinear taps.

use std::arch::x86_64::*;

use super::pixel::Grey;

/// A stretch of open pixels: its right-hand taps (class, normal) in rows b − 1 and b, and
/// its pixels.
pub(super) type Stretch<'a, 'b> = (&'a [[u16; 2]], &'a [[u16; 2]], &'b mut [Grey]);

/// The shadow-buffer rows above and below a stretch's light rays (the light's opacity per
/// ray), and the stored column of its first pixel's left-hand one.
pub(super) type Light<'a> = (&'a [f32], &'a [f32], usize);

/// The grey layout's tables: per class `[g·α, α]`, per normal `[D, S]` without the shadow
/// light and the shadow light's `[D, S]`.
pub(super) struct Tables<'a> {
    pub(super) classes: &'a [[f32; 2]],
    pub(super) shades: &'a [[f32; 4]],
}

/// A plane's weights for row b − 1's left and right taps and row b's, each
/// `[colour, opacity, colour, opacity]`, and the shadow buffer's four bilinear weights.
pub(super) struct Weights {
    ul: __m128,
    ur: __m128,
    dl: __m128,
    dr: __m128,
    g: [__m128; 4],
}

impl Weights {
    /// From a plane's colour and opacity weights (`[row][left, right]`, rows b − 1, b) and
    /// the buffer's weights (top left, top right, bottom left, bottom right).
    #[inline(always)]
    pub(super) fn new(cw: &[[f32; 2]; 4], aw: &[[f32; 2]; 4], g: &[f32; 4]) -> Weights {
        // SAFETY: SSE is part of x86-64 (no CPU feature needed beyond the target's).
        unsafe {
            let lanes = |r: usize, x: usize| _mm_setr_ps(cw[r][x], aw[r][x], cw[r][x], aw[r][x]);
            Weights {
                ul: lanes(0, 0),
                ur: lanes(0, 1),
                dl: lanes(1, 0),
                dr: lanes(1, 1),
                g: g.map(|x| _mm_set1_ps(x)),
            }
        }
    }
}

/// Taps `a` and `b` of one row decoded: `[g_a, α_a, g_b, α_b]` without the shadow light and
/// `[l_a, ·, l_b, ·]` its share (lanes 1 and 3 are not used).
///
/// # Safety
/// Both taps' classes index `t.classes` and their normals `t.shades`.
#[inline(always)]
unsafe fn two(t: &Tables, a: [u16; 2], b: [u16; 2]) -> (__m128, __m128) {
    debug_assert!((a[0] as usize) < t.classes.len() && (b[0] as usize) < t.classes.len());
    debug_assert!((a[1] as usize) < t.shades.len() && (b[1] as usize) < t.shades.len());
    // SAFETY: the caller's; SSE as in `Weights::new`.
    unsafe {
        let c = t.classes;
        let (ea, eb) = (
            *c.get_unchecked(a[0] as usize),
            *c.get_unchecked(b[0] as usize),
        );
        let e = _mm_setr_ps(ea[0], ea[1], eb[0], eb[1]);
        let (sa, sb) = (
            _mm_loadu_ps(t.shades.get_unchecked(a[1] as usize).as_ptr()),
            _mm_loadu_ps(t.shades.get_unchecked(b[1] as usize).as_ptr()),
        );
        // [g·D, α·S] per tap, without the light and the light's; g·D + α·S on lanes 0, 2.
        let mb = _mm_mul_ps(e, _mm_movelh_ps(sa, sb));
        let ml = _mm_mul_ps(e, _mm_movehl_ps(sb, sa));
        let base = _mm_add_ps(mb, _mm_shuffle_ps::<0b10_11_00_01>(mb, mb));
        let lit = _mm_add_ps(ml, _mm_shuffle_ps::<0b10_11_00_01>(ml, ml));
        // [g_a, g_b, α_a, α_b], then [g_a, α_a, g_b, α_b].
        let t = _mm_shuffle_ps::<0b11_01_10_00>(base, e);
        (_mm_shuffle_ps::<0b11_01_10_00>(t, t), lit)
    }
}

/// Composites the stretch of open pixels `px` (within one word of opaque bits when `EARLY`,
/// the first pixel's bit `bit`) two pixels at a time, the last of an odd stretch on lanes 0
/// and 1 alone; `left` holds the first pixel's left-hand taps (`[g, α, l, 0]` per row, as
/// `Grey1::decode` makes them) and is left holding the last pixel's right-hand ones. Returns
/// the bits of the pixels that reached `max_opacity` (`EARLY`).
///
/// # Safety
/// Every tap of `up` and `down` as [`two`] asks; the light rows hold stored columns
/// `light.2 ..= light.2 + px.len() + 3` (the last three are loaded, not used).
#[inline(always)]
pub(super) unsafe fn stretch<const EARLY: bool>(
    t: &Tables,
    w: &Weights,
    left: &mut [[f32; 4]; 2],
    (up, down, px): Stretch,
    (top, bottom, i0): Light,
    max_opacity: f32,
    mut bit: u64,
) -> u64 {
    let n = px.len().min(up.len()).min(down.len());
    debug_assert!(n == 0 || (i0 + n + 3 < top.len() && i0 + n + 3 < bottom.len()));
    let mut newly = 0u64;
    // SAFETY: every tap and pixel index below is under `n` (rounded down to even), every
    // light column under `i0 + n + 4`; the taps and columns as the caller promises; SSE as in
    // `Weights::new`. `[f32; 2]` pixels are contiguous, so two of them are four floats.
    unsafe {
        let one_v = _mm_set1_ps(1.0);
        let max_v = _mm_set1_ps(max_opacity);
        // Lanes 0 and 2: the colour lanes.
        let colour = _mm_castsi128_ps(_mm_setr_epi32(-1, 0, -1, 0));
        // The left-hand taps in lanes 2 and 3 (as `pairs_grey`'s `Left`).
        let at_left = |tap: &[f32; 4]| {
            (
                _mm_setr_ps(0.0, 0.0, tap[0], tap[1]),
                _mm_setr_ps(0.0, 0.0, tap[2], 0.0),
            )
        };
        let (mut lub, mut lul) = at_left(&left[0]);
        let (mut ldb, mut ldl) = at_left(&left[1]);
        // Both pixels' sums of their four taps in the order of the one-pixel loop: row b − 1's
        // left and right, then row b's left, then its right.
        let sample = |lu: __m128, ru: __m128, ld: __m128, rd: __m128| {
            let lu = _mm_shuffle_ps::<0b01_00_11_10>(lu, ru);
            let ld = _mm_shuffle_ps::<0b01_00_11_10>(ld, rd);
            let mut acc = _mm_add_ps(_mm_mul_ps(lu, w.ul), _mm_mul_ps(ru, w.ur));
            acc = _mm_add_ps(acc, _mm_mul_ps(ld, w.dl));
            _mm_add_ps(acc, _mm_mul_ps(rd, w.dr))
        };
        let (top, bottom) = (top.as_ptr(), bottom.as_ptr());
        // The buffer's opacity at two pixels (lanes 0 and 1) from the loads at columns c and
        // c + 1 of both rows, summed as `lit_by` does; the sample plus the shadow light's
        // share scaled by its transmittance (lanes 0 and 1 spread onto the pixels' lanes).
        let lit_by = |smp: __m128, lit: __m128, [t0, t1, b0, b1]: [__m128; 4]| {
            let mut occ = _mm_mul_ps(t0, w.g[0]);
            occ = _mm_add_ps(occ, _mm_mul_ps(t1, w.g[1]));
            occ = _mm_add_ps(occ, _mm_mul_ps(b0, w.g[2]));
            occ = _mm_add_ps(occ, _mm_mul_ps(b1, w.g[3]));
            let tr = _mm_sub_ps(one_v, occ);
            let tr = _mm_unpacklo_ps(tr, tr);
            _mm_add_ps(smp, _mm_and_ps(_mm_mul_ps(tr, lit), colour))
        };
        // Over: pixel + (1 − its opacity) · sample, lane by lane.
        let over = |p: __m128, smp: __m128| {
            let pt = _mm_sub_ps(one_v, _mm_shuffle_ps::<0b11_11_01_01>(p, p));
            _mm_add_ps(p, _mm_mul_ps(pt, smp))
        };
        // The two pixels' opacities reaching the threshold, as bits 0 and 1.
        let reached = |p: __m128| {
            let a = _mm_shuffle_ps::<0b11_01_11_01>(p, p);
            (_mm_movemask_ps(_mm_cmpge_ps(a, max_v)) & 3) as u64
        };
        let out = px.as_mut_ptr().cast::<f32>();
        let mut i = 0;
        while i + 2 <= n {
            let (rub, rul) = two(t, *up.get_unchecked(i), *up.get_unchecked(i + 1));
            let (rdb, rdl) = two(t, *down.get_unchecked(i), *down.get_unchecked(i + 1));
            let smp = sample(lub, rub, ldb, rdb);
            let lit = sample(lul, rul, ldl, rdl);
            let (tp, bp) = (top.add(i0 + i), bottom.add(i0 + i));
            let light = [tp, tp.add(1), bp, bp.add(1)].map(|q| _mm_loadu_ps(q));
            let p = over(_mm_loadu_ps(out.add(2 * i)), lit_by(smp, lit, light));
            _mm_storeu_ps(out.add(2 * i), p);
            if EARLY {
                // `bit` is a power of two: the product is the two bits shifted to it.
                newly |= reached(p) * bit;
                bit <<= 2;
            }
            (lub, lul, ldb, ldl) = (rub, rul, rdb, rdl);
            i += 2;
        }
        // The right-hand taps in lanes 2 and 3, as `[g, α, l, 0]`.
        let back = |b: __m128, l: __m128| {
            let (mut bs, mut ls) = ([0f32; 4], [0f32; 4]);
            _mm_storeu_ps(bs.as_mut_ptr(), b);
            _mm_storeu_ps(ls.as_mut_ptr(), l);
            [bs[2], bs[3], ls[2], 0.0]
        };
        if i < n {
            // The last pixel of an odd stretch: lanes 0 and 1 (its taps decoded twice, the
            // pixel loaded as two floats).
            let (u, d) = (*up.get_unchecked(i), *down.get_unchecked(i));
            let ((rub, rul), (rdb, rdl)) = (two(t, u, u), two(t, d, d));
            let smp = sample(lub, rub, ldb, rdb);
            let lit = sample(lul, rul, ldl, rdl);
            let (tp, bp) = (top.add(i0 + i), bottom.add(i0 + i));
            let light = [tp, tp.add(1), bp, bp.add(1)].map(|q| _mm_loadu_ps(q));
            let two_floats = |q: *const f32| _mm_castpd_ps(_mm_load_sd(q.cast::<f64>()));
            let p = over(two_floats(out.add(2 * i)), lit_by(smp, lit, light));
            _mm_store_sd(out.add(2 * i).cast::<f64>(), _mm_castps_pd(p));
            if EARLY {
                newly |= (reached(p) & 1) * bit;
            }
            *left = [back(rub, rul), back(rdb, rdl)];
        } else if n > 0 {
            *left = [back(lub, lul), back(ldb, ldl)];
        }
        newly
    }
}
