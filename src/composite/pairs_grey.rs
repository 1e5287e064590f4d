//! Compositing one slice into one intermediate scanline from the row pair's pixel runs, grey
//! pixels: both channels blended together, two pixels at a time on SSE lanes on x86-64.

use super::opaque::stretch_end;
use super::pairs::runs_from;
use super::pixel::Grey;
use super::planes::SliceParams;
use super::tables::Tables;
use crate::rle::PairRun;

/// [`scan_pairs`] for grey scenes: each tap as (grey, opacity) and each weight as (colour
/// weight, opacity weight), so that both channels are blended together, in the same order.
/// Its run walk repeats `scan_pairs`' on purpose: one walk generic over the tap type measured
/// slower (`docs/performance.md`, "tried and dropped").
#[inline(always)]
pub(super) fn scan_pairs_grey<const SHADED: bool, const EARLY: bool, const CUT: bool>(
    tb: &Tables,
    p: &SliceParams,
    row: &mut [Grey],
    opaque: &mut [u64],
    (runs, base): (&[PairRun], [usize; 2]),
    window: (usize, usize),
) {
    let taps = tb.rle.row_taps();
    let max_opacity = tb.max_opacity;
    // The tables as locals: read through `tb`, their addresses were reloaded for every pixel.
    // SAFETY (of every decoding below): the taps are the encoding's row taps, and `composite`
    // checked that the tables cover the largest class and normal index it stores (`t_grey` is
    // as long as `t`; `shade_grey`, read only when shading, has `shade_len` entries).
    let tables = grey_lanes::Tables {
        classes: &tb.t_grey[..],
        shades: tb.shade_grey,
    };
    let w = grey_lanes::Weights::new(&p.cw, &p.aw);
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
        // Pixel x's left-hand taps: zero at the run's start, else pixel x − 1's right-hand ones.
        // SAFETY: as above.
        let left_of = |x: usize| unsafe {
            if x > s {
                grey_lanes::Left::of::<SHADED>(&tables, ru[x - s - 1], rd[x - s - 1])
            } else {
                grey_lanes::Left::zero()
            }
        };
        let mut left = left_of(x);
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
                        left = left_of(x);
                    }
                    continue;
                }
            };
            let (q0, q1) = (x - s, end - s);
            let stretch = (&ru[q0..q1], &rd[q0..q1], &mut rpx[q0..q1]);
            // SAFETY: as above.
            let newly = unsafe {
                grey_lanes::stretch::<SHADED, EARLY>(
                    &tables,
                    &w,
                    &mut left,
                    stretch,
                    max_opacity,
                    1u64 << (u % 64),
                )
            };
            if EARLY {
                opaque[u / 64] |= newly;
            }
            x = end;
        }
        a = x;
    }
}

// `grey_lanes`: the arithmetic of `scan_pairs_grey`'s pixels. A tap decodes to (grey,
// opacity), the grey `g·D + a·S` when shaded; a pixel's sample sums its four taps in the order
// of `scan_rows` (row b − 1's left and right, then row b's left, then its right) and is
// composited "over" as `Px::over` does it, so that every route gives the same bits. On x86-64
// two pixels are composited at once on SSE lanes: a row's taps of two neighbouring pixels are
// one register `[g, a, g', a']`, as are the two pixels' (grey, opacity) in the intermediate
// image (`docs/performance.md`).
#[cfg(target_arch = "x86_64")]
use grey_sse as grey_lanes;

// (Other targets.)
#[cfg(not(target_arch = "x86_64"))]
use grey_arrays as grey_lanes;

/// A stretch of open pixels: its right-hand taps in rows b − 1 and b, and its pixels.
type Stretch<'a, 'b> = (&'a [[u16; 2]], &'a [[u16; 2]], &'b mut [Grey]);

/// The classes' (premultiplied grey, opacity) and the normals' shading (D, S), grey.
pub(super) struct GreyTables<'a> {
    pub(super) classes: &'a [[f32; 2]],
    pub(super) shades: &'a [[f32; 2]],
}

impl GreyTables<'_> {
    /// Tap `t`'s (grey, opacity), shaded when `SHADED`.
    ///
    /// # Safety
    /// `t`'s class indexes `classes` and, when shading, its normal `shades`.
    #[inline(always)]
    unsafe fn tap<const SHADED: bool>(&self, t: [u16; 2]) -> [f32; 2] {
        debug_assert!((t[0] as usize) < self.classes.len());
        // SAFETY: the caller's.
        let e = unsafe { *self.classes.get_unchecked(t[0] as usize) };
        if SHADED {
            debug_assert!((t[1] as usize) < self.shades.len());
            // SAFETY: the caller's.
            let s = unsafe { *self.shades.get_unchecked(t[1] as usize) };
            [e[0] * s[0] + e[1] * s[1], e[1]]
        } else {
            e
        }
    }
}

/// `grey_lanes` on x86-64.
#[cfg(target_arch = "x86_64")]
mod grey_sse {
    use std::arch::x86_64::*;

    pub(super) use super::GreyTables as Tables;
    use super::Stretch;

    /// Two pixels' weights for row b − 1's left and right taps and row b's, each
    /// `[colour, opacity, colour, opacity]`.
    pub(super) struct Weights {
        ul: __m128,
        ur: __m128,
        dl: __m128,
        dr: __m128,
    }

    impl Weights {
        /// From a plane's colour and opacity weights (`[row][left, right]`, rows b − 1, b).
        #[inline(always)]
        pub(super) fn new(cw: &[[f32; 2]; 4], aw: &[[f32; 2]; 4]) -> Weights {
            // SAFETY: SSE is part of x86-64 (no CPU feature needed beyond the target's).
            let lanes =
                |r: usize, x: usize| unsafe { _mm_setr_ps(cw[r][x], aw[r][x], cw[r][x], aw[r][x]) };
            Weights {
                ul: lanes(0, 0),
                ur: lanes(0, 1),
                dl: lanes(1, 0),
                dr: lanes(1, 1),
            }
        }
    }

    /// The next pixel's left-hand taps, rows b − 1 and b, in the upper halves (lanes 2, 3).
    #[derive(Clone, Copy)]
    pub(super) struct Left {
        up: __m128,
        down: __m128,
    }

    impl Left {
        /// No voxel in either row.
        #[inline(always)]
        pub(super) fn zero() -> Left {
            // SAFETY: as in `Weights::new`.
            let z = unsafe { _mm_setzero_ps() };
            Left { up: z, down: z }
        }

        /// The taps `up` and `down`.
        ///
        /// # Safety
        /// As [`Tables::tap`].
        #[inline(always)]
        pub(super) unsafe fn of<const SHADED: bool>(
            t: &Tables,
            up: [u16; 2],
            down: [u16; 2],
        ) -> Left {
            // SAFETY: the caller's; SSE as in `Weights::new`.
            unsafe {
                let (u, d) = (one::<SHADED>(t, up), one::<SHADED>(t, down));
                Left {
                    up: _mm_movelh_ps(u, u),
                    down: _mm_movelh_ps(d, d),
                }
            }
        }
    }

    /// Tap `a` decoded into lanes 0, 1 (lanes 2, 3 zero).
    #[inline(always)]
    unsafe fn one<const SHADED: bool>(t: &Tables, a: [u16; 2]) -> __m128 {
        // SAFETY: the caller's (`Tables::tap`); SSE as in `Weights::new`.
        unsafe {
            let [g, o] = t.tap::<SHADED>(a);
            _mm_setr_ps(g, o, 0.0, 0.0)
        }
    }

    /// Taps `a` and `b` decoded, `[g_a, a_a, g_b, a_b]`.
    #[inline(always)]
    unsafe fn two<const SHADED: bool>(t: &Tables, a: [u16; 2], b: [u16; 2]) -> __m128 {
        debug_assert!((a[0] as usize) < t.classes.len() && (b[0] as usize) < t.classes.len());
        // SAFETY: the caller's (`Tables::tap`); SSE as in `Weights::new`.
        unsafe {
            let c = t.classes;
            let (ea, eb) = (
                *c.get_unchecked(a[0] as usize),
                *c.get_unchecked(b[0] as usize),
            );
            let e = _mm_setr_ps(ea[0], ea[1], eb[0], eb[1]);
            if !SHADED {
                return e;
            }
            debug_assert!((a[1] as usize) < t.shades.len() && (b[1] as usize) < t.shades.len());
            let n = t.shades;
            let (sa, sb) = (
                *n.get_unchecked(a[1] as usize),
                *n.get_unchecked(b[1] as usize),
            );
            let s = _mm_setr_ps(sa[0], sa[1], sb[0], sb[1]);
            // [g·D, a·S] per tap; lanes 0 and 2 of m + swapped m: g·D + a·S.
            let m = _mm_mul_ps(e, s);
            let sum = _mm_add_ps(m, _mm_shuffle_ps::<0b10_11_00_01>(m, m));
            // [sum_a, sum_b, a_a, a_b], then [sum_a, a_a, sum_b, a_b].
            let t = _mm_shuffle_ps::<0b11_01_10_00>(sum, e);
            _mm_shuffle_ps::<0b11_01_10_00>(t, t)
        }
    }

    /// Composites the stretch of open pixels `px` (one word of opaque bits at most, the first
    /// pixel's bit `bit`) from its right-hand taps `up`, `down`, two pixels at a time; `left`
    /// holds the first pixel's left-hand taps and is left holding the pixel after the last's.
    /// Returns the bits of the pixels that reached `max_opacity` (`EARLY`).
    ///
    /// # Safety
    /// Every tap of `up` and `down` as [`Tables::tap`] asks.
    #[inline(always)]
    pub(super) unsafe fn stretch<const SHADED: bool, const EARLY: bool>(
        t: &Tables,
        w: &Weights,
        left: &mut Left,
        (up, down, px): Stretch,
        max_opacity: f32,
        mut bit: u64,
    ) -> u64 {
        let n = px.len().min(up.len()).min(down.len());
        let mut newly = 0u64;
        // SAFETY: every index below is under `n`; the taps as the caller promises; SSE as in
        // `Weights::new`. `[f32; 2]` pixels are contiguous, so two of them are four floats.
        unsafe {
            let one_v = _mm_set1_ps(1.0);
            let max_v = _mm_set1_ps(max_opacity);
            // The pixel's sample from its left taps (lanes 2, 3 of `left`, as lanes 0, 1) and
            // right taps (`ru`, `rd`, lanes 0, 1): for the pixel pair, lanes 2, 3 too.
            let sample = |left: &Left, ru: __m128, rd: __m128| {
                let lu = _mm_shuffle_ps::<0b01_00_11_10>(left.up, ru);
                let ld = _mm_shuffle_ps::<0b01_00_11_10>(left.down, rd);
                let mut acc = _mm_add_ps(_mm_mul_ps(lu, w.ul), _mm_mul_ps(ru, w.ur));
                acc = _mm_add_ps(acc, _mm_mul_ps(ld, w.dl));
                _mm_add_ps(acc, _mm_mul_ps(rd, w.dr))
            };
            // Over: pixel + (1 − its opacity) · sample, lane by lane.
            let over = |p: __m128, smp: __m128| {
                let tr = _mm_sub_ps(one_v, _mm_shuffle_ps::<0b11_11_01_01>(p, p));
                _mm_add_ps(p, _mm_mul_ps(tr, smp))
            };
            // The two pixels' opacities reaching the threshold, as bits 0 and 1.
            let reached = |p: __m128| {
                let a = _mm_shuffle_ps::<0b11_01_11_01>(p, p);
                (_mm_movemask_ps(_mm_cmpge_ps(a, max_v)) & 3) as u64
            };
            let out = px.as_mut_ptr().cast::<f32>();
            let mut i = 0;
            while i + 2 <= n {
                let ru = two::<SHADED>(t, *up.get_unchecked(i), *up.get_unchecked(i + 1));
                let rd = two::<SHADED>(t, *down.get_unchecked(i), *down.get_unchecked(i + 1));
                let smp = sample(left, ru, rd);
                let p = over(_mm_loadu_ps(out.add(2 * i)), smp);
                _mm_storeu_ps(out.add(2 * i), p);
                if EARLY {
                    // `bit` is a power of two: the product is the two bits shifted to it.
                    newly |= reached(p) * bit;
                    bit <<= 2;
                }
                *left = Left { up: ru, down: rd };
                i += 2;
            }
            if i < n {
                // The last pixel of an odd stretch: lanes 0, 1 only.
                let ru = one::<SHADED>(t, *up.get_unchecked(i));
                let rd = one::<SHADED>(t, *down.get_unchecked(i));
                let smp = sample(left, ru, rd);
                let q = px.get_unchecked_mut(i);
                let p = over(_mm_setr_ps(q[0], q[1], 0.0, 0.0), smp);
                _mm_storel_epi64((q as *mut [f32; 2]).cast(), _mm_castps_si128(p));
                if EARLY {
                    newly |= (reached(p) & 1) * bit;
                }
                *left = Left {
                    up: _mm_movelh_ps(ru, ru),
                    down: _mm_movelh_ps(rd, rd),
                };
            }
        }
        newly
    }
}

/// `grey_lanes` on arrays, one pixel at a time, for other targets (and the tests): the same
/// operations in the same order.
#[cfg(any(test, not(target_arch = "x86_64")))]
mod grey_arrays {
    pub(super) use super::GreyTables as Tables;
    use super::Stretch;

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

    /// The next pixel's left-hand taps, (grey, opacity) of rows b − 1 and b.
    #[derive(Clone, Copy)]
    pub(super) struct Left([[f32; 2]; 2]);

    impl Left {
        /// No voxel in either row.
        pub(super) fn zero() -> Left {
            Left([[0.0; 2]; 2])
        }

        /// The taps `up` and `down`.
        ///
        /// # Safety
        /// As [`Tables::tap`].
        pub(super) unsafe fn of<const SHADED: bool>(
            t: &Tables,
            up: [u16; 2],
            down: [u16; 2],
        ) -> Left {
            // SAFETY: the caller's.
            unsafe { Left([t.tap::<SHADED>(up), t.tap::<SHADED>(down)]) }
        }
    }

    /// `grey_sse::stretch`, one pixel at a time.
    ///
    /// # Safety
    /// Every tap of `up` and `down` as [`Tables::tap`] asks.
    #[inline(always)]
    pub(super) unsafe fn stretch<const SHADED: bool, const EARLY: bool>(
        t: &Tables,
        w: &Weights,
        left: &mut Left,
        (up, down, px): Stretch,
        max_opacity: f32,
        mut bit: u64,
    ) -> u64 {
        let mul = |a: [f32; 2], b: [f32; 2]| [a[0] * b[0], a[1] * b[1]];
        let add = |a: [f32; 2], b: [f32; 2]| [a[0] + b[0], a[1] + b[1]];
        let w = &w.0;
        let mut newly = 0u64;
        for ((a, b), px) in up.iter().zip(down).zip(px.iter_mut()) {
            // SAFETY: the caller's.
            let right = unsafe { Left::of::<SHADED>(t, *a, *b) };
            let (l, r) = (left.0, right.0);
            let mut acc = add(mul(l[0], w[0][0]), mul(r[0], w[0][1]));
            acc = add(acc, mul(l[1], w[1][0]));
            let [g, o] = add(acc, mul(r[1], w[1][1]));
            let tr = 1.0 - px[1];
            px[0] += tr * g;
            px[1] += tr * o;
            if EARLY {
                // The pixel's bit when it became opaque: a select and a doubling, not a
                // shift by a variable count.
                let with = newly | bit;
                newly = if px[1] >= max_opacity { with } else { newly };
                bit <<= 1;
            }
            *left = right;
        }
        newly
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pixels and opaque bits after two passes over one stretch (the second starting from the
    /// left taps the first leaves), from left taps `left` (none: zero).
    type Passes = (Vec<[f32; 2]>, [u64; 2]);

    /// The SSE route and the one-pixel route over the same stretch.
    ///
    /// # Safety
    /// Every tap indexes `t`.
    #[cfg(target_arch = "x86_64")]
    unsafe fn both<const SHADED: bool>(
        t: &GreyTables,
        (cw, aw): (&[[f32; 2]; 4], &[[f32; 2]; 4]),
        left: Option<([u16; 2], [u16; 2])>,
        (up, down, px): (&[[u16; 2]], &[[u16; 2]], &[Grey]),
        (max_opacity, bit): (f32, u64),
    ) -> (Passes, Passes) {
        // SAFETY: the caller's.
        unsafe {
            let (sw, aw) = (
                grey_sse::Weights::new(cw, aw),
                grey_arrays::Weights::new(cw, aw),
            );
            let (mut ls, mut la) = match left {
                None => (grey_sse::Left::zero(), grey_arrays::Left::zero()),
                Some((u, d)) => (
                    grey_sse::Left::of::<SHADED>(t, u, d),
                    grey_arrays::Left::of::<SHADED>(t, u, d),
                ),
            };
            let (mut a, mut b) = (px.to_vec(), px.to_vec());
            let mut na = [0; 2];
            let mut nb = [0; 2];
            for pass in 0..2 {
                let sa = (up, down, &mut a[..]);
                na[pass] = grey_sse::stretch::<SHADED, true>(t, &sw, &mut ls, sa, max_opacity, bit);
                let sb = (up, down, &mut b[..]);
                nb[pass] =
                    grey_arrays::stretch::<SHADED, true>(t, &aw, &mut la, sb, max_opacity, bit);
            }
            ((a, na), (b, nb))
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_sse_stretches_have_the_bits_of_the_one_pixel_ones() {
        let mut rnd = super::super::test_support::values(11);
        let bits = |v: &[Grey]| -> Vec<u32> { v.iter().flatten().map(|x| x.to_bits()).collect() };
        let (mut compared, mut opaque_bits) = (0, 0u32);
        for round in 0..3000 {
            let classes: Vec<[f32; 2]> = (0..37).map(|_| [rnd(), rnd()]).collect();
            let shades: Vec<[f32; 2]> = (0..23).map(|_| [rnd(), rnd()]).collect();
            let t = GreyTables {
                classes: &classes,
                shades: &shades,
            };
            let idx = |v: f32, n: usize| ((v * n as f32) as usize).min(n - 1) as u16;
            // Stretches of 1 to 13 pixels: odd and even, with and without pairs.
            let n = 1 + round % 13;
            let mut tap = || [idx(rnd(), 37), idx(rnd(), 23)];
            let up: Vec<[u16; 2]> = (0..n).map(|_| tap()).collect();
            let down: Vec<[u16; 2]> = (0..n).map(|_| tap()).collect();
            let left = (tap(), tap());
            let mut w4 = || std::array::from_fn(|_| [rnd(), rnd()]);
            let (cw, aw): ([[f32; 2]; 4], [[f32; 2]; 4]) = (w4(), w4());
            let px: Vec<Grey> = (0..n).map(|_| [rnd() * 0.5, rnd() * 0.9]).collect();
            let threshold = (0.5 + rnd() * 0.5, 1u64 << (round % (64 - n)));
            for (shaded, left) in [
                (false, None),
                (false, Some(left)),
                (true, None),
                (true, Some(left)),
            ] {
                let stretch = (&up[..], &down[..], &px[..]);
                // SAFETY: every tap indexes the tables (made above within their lengths).
                let ((a, na), (b, nb)) = unsafe {
                    if shaded {
                        both::<true>(&t, (&cw, &aw), left, stretch, threshold)
                    } else {
                        both::<false>(&t, (&cw, &aw), left, stretch, threshold)
                    }
                };
                assert_eq!(bits(&a), bits(&b), "round {round} shaded {shaded}");
                assert_eq!(na, nb, "round {round} shaded {shaded}: opaque bits");
                assert_ne!(bits(&a), bits(&px), "round {round}: nothing composited");
                compared += 1;
                opaque_bits += na[1].count_ones();
            }
        }
        // Both outcomes of the threshold were met often.
        assert!(compared == 12_000 && opaque_bits > 10_000, "{opaque_bits}");
    }
}
