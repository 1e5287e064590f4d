//! The light's slices into the shadow buffer: opacity only, one float per light ray, four
//! rays at a time on SSE lanes on x86-64.
//!
//! The buffer holds only what the image reads of it, the light's opacity, so a light slice
//! costs a quarter of a register per ray where a grey pixel (grey and opacity) would cost
//! half. The sums and the "over" step are those of the classic compositor's opacity channel,
//! in the same order: a sample is row b − 1's left tap, then its right one, then row b's left
//! and right, each times its weight; the ray's opacity grows by (1 − its opacity) · sample.

use super::opaque::stretch_end;
use super::planes::SliceParams;
use crate::rle::PairRun;

/// One light slice's voxel rows b − 1 and b into shadow-buffer row `row`, from the row
/// pair's pixel runs (as the classic compositor's `scan_pairs`): `alpha` is the light's
/// opacity per class, `opaque` the row's bits of rays past `max_opacity`, which take no
/// more (and get their bits set here). Its run walk repeats `scan_pairs_grey`'s and the
/// shadowed image's `pair_row`'s on purpose: one walk shared through closures measured more
/// instructions (`docs/performance.md`, shadows).
///
/// # Safety
/// Every class in `taps` indexes `alpha`.
#[inline(always)]
pub(super) unsafe fn pairs_row(
    alpha: &[f32],
    taps: &[[u16; 2]],
    p: &SliceParams,
    row: &mut [f32],
    opaque: &mut [u64],
    (runs, base): (&[PairRun], [usize; 2]),
    max_opacity: f32,
) {
    // SAFETY: the caller's.
    let a = |t: [u16; 2]| unsafe { class_alpha(alpha, t) };
    let mut done = 0usize;
    for run in runs {
        let (s, e) = (run.start as usize, (run.start + run.len) as usize);
        if e <= done {
            continue;
        }
        let (t0, t1) = (
            base[0] + run.taps[0] as usize,
            base[1] + run.taps[1] as usize,
        );
        let n = e - s;
        let (ru, rd) = (&taps[t0..t0 + n], &taps[t1..t1 + n]);
        let rpx = &mut row[p.ui0 + s..p.ui0 + e];
        let mut x = done.max(s);
        // The left-hand taps: zero at the run's start, else the right-hand ones before.
        let left_of = |x: usize| {
            if x > s {
                [a(ru[x - s - 1]), a(rd[x - s - 1])]
            } else {
                [0.0; 2]
            }
        };
        let mut left = left_of(x);
        while x < e {
            let u = p.ui0 + x;
            let end = match stretch_end::<true>(opaque, u, x, e) {
                Ok(end) => end,
                Err(o) => {
                    x = o - p.ui0;
                    if x < e {
                        left = left_of(x);
                    }
                    continue;
                }
            };
            let (q0, q1) = (x - s, end - s);
            let stretch = (&ru[q0..q1], &rd[q0..q1], &mut rpx[q0..q1]);
            // SAFETY: the caller's.
            let newly = unsafe {
                light_stretch(alpha, &p.aw, &mut left, stretch, max_opacity, 1 << (u % 64))
            };
            opaque[u / 64] |= newly;
            x = end;
        }
        done = x;
    }
}

/// The light's opacity of tap `t`'s class.
///
/// # Safety
/// `t`'s class indexes `alpha`.
#[inline(always)]
unsafe fn class_alpha(alpha: &[f32], t: [u16; 2]) -> f32 {
    debug_assert!((t[0] as usize) < alpha.len());
    // SAFETY: the caller's.
    unsafe { *alpha.get_unchecked(t[0] as usize) }
}

/// A stretch of open rays: its right-hand taps in rows b − 1 and b, and the rays' opacities.
pub(super) type Stretch<'a, 'b> = (&'a [[u16; 2]], &'a [[u16; 2]], &'b mut [f32]);

/// Composites the stretch of open rays `px` (within one word of opaque bits, the first ray's
/// bit `bit`) with weights `w` (`[row][left, right]`, rows b − 1 and b); `left` holds the
/// first ray's left-hand taps' opacities and is left holding the last one's right-hand
/// ones. Four rays at a time on x86-64, the rest one by one. Returns the bits of the rays
/// that reached `max_opacity`.
///
/// # Safety
/// Every class in the taps indexes `alpha`.
#[inline(always)]
pub(super) unsafe fn light_stretch(
    alpha: &[f32],
    w: &[[f32; 2]; 4],
    left: &mut [f32; 2],
    (up, down, px): Stretch,
    max_opacity: f32,
    mut bit: u64,
) -> u64 {
    let n = px.len().min(up.len()).min(down.len());
    // SAFETY: the caller's.
    let a = |t: [u16; 2]| unsafe { class_alpha(alpha, t) };
    let mut newly = 0u64;
    let mut i = 0;
    #[cfg(target_arch = "x86_64")]
    // SAFETY: every index below is under `n`; the taps as the caller promises; SSE is part
    // of x86-64.
    unsafe {
        use std::arch::x86_64::*;
        let lanes = |r: usize, x: usize| _mm_set1_ps(w[r][x]);
        let (ul, ur, dl, dr) = (lanes(0, 0), lanes(0, 1), lanes(1, 0), lanes(1, 1));
        let (one, max_v) = (_mm_set1_ps(1.0), _mm_set1_ps(max_opacity));
        // The previous rays' right-hand taps, lane 3 the last's.
        let (mut pu, mut pd) = (_mm_set1_ps(left[0]), _mm_set1_ps(left[1]));
        // [prev₃, cur₀, cur₁, cur₂]: the four rays' left-hand taps.
        let shift_in = |prev: __m128, cur: __m128| {
            let t = _mm_shuffle_ps::<0b00_00_11_11>(prev, cur);
            _mm_shuffle_ps::<0b10_01_10_00>(t, cur)
        };
        let four = |t: &[[u16; 2]], i: usize| {
            _mm_setr_ps(
                a(*t.get_unchecked(i)),
                a(*t.get_unchecked(i + 1)),
                a(*t.get_unchecked(i + 2)),
                a(*t.get_unchecked(i + 3)),
            )
        };
        let out = px.as_mut_ptr();
        while i + 4 <= n {
            let (ru, rd) = (four(up, i), four(down, i));
            let mut s = _mm_add_ps(_mm_mul_ps(shift_in(pu, ru), ul), _mm_mul_ps(ru, ur));
            s = _mm_add_ps(s, _mm_mul_ps(shift_in(pd, rd), dl));
            s = _mm_add_ps(s, _mm_mul_ps(rd, dr));
            let o = _mm_loadu_ps(out.add(i));
            let o = _mm_add_ps(o, _mm_mul_ps(_mm_sub_ps(one, o), s));
            _mm_storeu_ps(out.add(i), o);
            // The stretch lies in one word: the four bits shifted to `bit` fit in it.
            newly |= (_mm_movemask_ps(_mm_cmpge_ps(o, max_v)) as u64) * bit;
            bit <<= 4;
            (pu, pd) = (ru, rd);
            i += 4;
        }
        if i > 0 {
            let last = |v: __m128| _mm_cvtss_f32(_mm_shuffle_ps::<0b11_11_11_11>(v, v));
            *left = [last(pu), last(pd)];
        }
    }
    while i < n {
        let (ru, rd) = (a(up[i]), a(down[i]));
        let mut s = left[0] * w[0][0] + ru * w[0][1];
        s += left[1] * w[1][0];
        s += rd * w[1][1];
        let o = &mut px[i];
        *o += (1.0 - *o) * s;
        if *o >= max_opacity {
            newly |= bit;
        }
        bit <<= 1;
        *left = [ru, rd];
        i += 1;
    }
    newly
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Four rays at a time give the bits of one at a time: the opacities, the opaque bits and
    /// the carried taps, on random tables, weights and stretches of 1 to 17 rays.
    #[test]
    fn four_rays_at_a_time_have_the_bits_of_one_at_a_time() {
        let mut rnd = super::super::test_support::values(5);
        // One at a time: the scalar loop alone (a stretch under four rays never reaches
        // the lanes), ray by ray.
        fn one_by_one(
            alpha: &[f32],
            w: &[[f32; 2]; 4],
            left: &mut [f32; 2],
            (up, down, px): Stretch,
            m: f32,
            bit: u64,
        ) -> u64 {
            let mut newly = 0;
            for i in 0..px.len() {
                let s = (&up[i..i + 1], &down[i..i + 1], &mut px[i..i + 1]);
                // SAFETY: the taps index the table (made below within its length).
                newly |= unsafe { light_stretch(alpha, w, left, s, m, bit << i) };
            }
            newly
        }
        let (mut compared, mut changed, mut opaque_bits) = (0, 0, 0u32);
        for round in 0..4000 {
            let alpha: Vec<f32> = (0..29).map(|_| rnd()).collect();
            let n = 1 + round % 17;
            let mut tap = || [((rnd() * 29.0) as u16).min(28), 0];
            let up: Vec<[u16; 2]> = (0..n).map(|_| tap()).collect();
            let down: Vec<[u16; 2]> = (0..n).map(|_| tap()).collect();
            let left0 = [rnd(), rnd()];
            let w: [[f32; 2]; 4] = std::array::from_fn(|_| [rnd() * 0.5, rnd() * 0.5]);
            let px: Vec<f32> = (0..n).map(|_| rnd() * 0.9).collect();
            let (m, bit) = (0.3 + rnd() * 0.7, 1u64 << (round % (65 - n)));
            let (mut a, mut b) = (px.clone(), px.clone());
            let (mut la, mut lb) = (left0, left0);
            // SAFETY: as above.
            let na = unsafe { light_stretch(&alpha, &w, &mut la, (&up, &down, &mut a), m, bit) };
            let nb = one_by_one(&alpha, &w, &mut lb, (&up, &down, &mut b), m, bit);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a), bits(&b), "round {round}: opacities");
            assert_eq!(na, nb, "round {round}: opaque bits");
            assert_eq!(bits(&la), bits(&lb), "round {round}: carried taps");
            changed += usize::from(bits(&a) != bits(&px));
            compared += 1;
            opaque_bits += na.count_ones();
        }
        // Nearly every stretch composited something (a sample can be zero by chance).
        assert!(
            compared == 4000 && changed > 3_950 && opaque_bits > 5_000,
            "{changed} {opaque_bits}"
        );
    }
}
