//! Compositing one slice into one intermediate scanline from the row pair's pixel runs, grey
//! pixels: both channels blended together, on SSE lanes on x86-64.

use super::opaque::stretch_end;
use super::pairs::runs_from;
use super::pixel::Px;
use super::planes::SliceParams;
use super::tables::Tables;
use crate::rle::PairRun;

/// [`scan_pairs`] for grey scenes: each tap as (grey, opacity) and each weight as (colour
/// weight, opacity weight), so that both channels are blended together, in the same order.
/// Its run walk repeats `scan_pairs`' on purpose: one walk generic over the tap type measured
/// slower (`docs/performance.md`, "tried and dropped").
#[inline(always)]
pub(super) fn scan_pairs_grey<const SHADED: bool, P: Px, const EARLY: bool, const CUT: bool>(
    tb: &Tables,
    p: &SliceParams,
    row: &mut [P],
    opaque: &mut [u64],
    (runs, base): (&[PairRun], [usize; 2]),
    window: (usize, usize),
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
        let look = |t: &[[f32; 2]], i: u16| {
            debug_assert!((i as usize) < t.len());
            // SAFETY: as above.
            unsafe { *t.get_unchecked(i as usize) }
        };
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
    let runs = if CUT { runs_from(runs, window.0) } else { runs };
    for run in runs {
        if CUT && run.start as usize >= window.1 {
            break;
        }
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
        // With a cut, only the pixels of `window`.
        let e = if CUT {
            x = x.max(window.0);
            e.min(window.1)
        } else {
            e
        };
        if CUT && x >= e {
            continue;
        }
        let mut left = if x > s { dec(tap(x - 1)) } else { zero };
        while x < e {
            // The stretch x..end of open pixels within one word of opaque bits (the rest of
            // the run without early termination): composited with no per-pixel test, the
            // bits of the pixels it makes opaque gathered and set once.
            let u = p.ui0 + x;
            let end = match stretch_end::<EARLY>(opaque, u, x, e) {
                Ok(end) => end,
                Err(o) => {
                    x = o - p.ui0;
                    if x < e {
                        left = dec(tap(x - 1));
                    }
                    continue;
                }
            };
            let (wi, mut bit, mut newly) = (u / 64, 1u64 << (u % 64), 0u64);
            let (q0, q1) = (x - s, end - s);
            let (up, down, px) = (&ru[q0..q1], &rd[q0..q1], &mut rpx[q0..q1]);
            for ((a, b), px) in up.iter().zip(down).zip(px.iter_mut()) {
                let right = dec((*a, *b));
                let [g, o] = grey_lanes::sample(left, right, &w);
                let alpha = px.over([g, 0.0, 0.0, o]);
                if EARLY {
                    // The pixel's bit when it became opaque: a select and a doubling, not a
                    // shift by a variable count.
                    let with = newly | bit;
                    newly = if alpha >= max_opacity { with } else { newly };
                    bit <<= 1;
                }
                left = right;
            }
            if EARLY {
                opaque[wi] |= newly;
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
// a_(b−1), a_b]`: fewer instructions per pixel than the compiler's code for the arrays
// (`docs/performance.md`).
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
