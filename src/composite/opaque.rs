//! Early ray termination: one bit per intermediate pixel, set once the pixel is opaque, so
//! that later slices skip opaque pixels without touching their voxels.

use super::pixel::Px;

/// The first pixel at or after `u` that is not opaque, from the scanline's opaque-pixel bits
/// (bit u of word u / 64 set once pixel u passed the threshold): the ones from `u` on are
/// counted a word at a time. The scanline's bit set has a bit past its last pixel that is
/// never set, where the search stops.
///
/// These bits do the work of Lacroute's opaque-pixel links (later slices skip opaque pixels
/// without touching their voxels): a jump over k opaque pixels reads k/64 words instead of
/// following links, nothing is written while searching, and a scanline's state is 1/32 of
/// the links' bytes (a two-thread band of 4× scanlines: 4 KB instead of 120 KB, inside the
/// first-level cache). Faster than path-halving links, skipping the same pixels (figures in
/// `docs/performance.md`).
#[inline(always)]
pub(super) fn next_open(bits: &[u64], u: usize) -> usize {
    let (mut wi, sh) = (u / 64, u % 64);
    // The bits from u on, zeros shifted in at the top.
    let word = bits[wi] >> sh;
    if word & 1 == 0 {
        return u;
    }
    let ones = (!word).trailing_zeros() as usize;
    if ones < 64 - sh {
        return u + ones;
    }
    loop {
        wi += 1;
        let w = bits[wi];
        if w != u64::MAX {
            return wi * 64 + (!w).trailing_zeros() as usize;
        }
    }
}

/// The open pixels from `u` on within `u`'s word of opaque-pixel bits: `Ok(n)`, pixels
/// `u .. u + n` are open (n ≥ 1; they can be composited with no per-pixel test, and the bits
/// of those that become opaque set in that one word); `Err(o)` when `u` is opaque, `o` being
/// the next open pixel ([`next_open`]).
#[inline(always)]
pub(super) fn open_stretch(bits: &[u64], u: usize) -> Result<usize, usize> {
    let sh = u % 64;
    // Zeros shift in at the top: a zero word is open to the word's end.
    let word = bits[u / 64] >> sh;
    if word & 1 != 0 {
        Err(next_open(bits, u))
    } else if word == 0 {
        Ok(64 - sh)
    } else {
        Ok(word.trailing_zeros() as usize)
    }
}

/// Where the stretch of open pixels from pixel `x` of a run ending at `e` ends, `x` being
/// intermediate pixel `u`: `Ok(end)`, at most `e` ([`open_stretch`]; `e` without early
/// termination), or `Err(o)`, the next open intermediate pixel, when `u` is opaque.
#[inline(always)]
pub(super) fn stretch_end<const EARLY: bool>(
    opaque: &[u64],
    u: usize,
    x: usize,
    e: usize,
) -> Result<usize, usize> {
    if !EARLY {
        return Ok(e);
    }
    open_stretch(opaque, u).map(|n| e.min(x + n))
}

/// Words of opaque-pixel bits per scanline of `w` pixels (one bit past the last).
pub(super) fn opaque_words(w: usize) -> usize {
    (w + 1).div_ceil(64)
}

/// One "over" step front to back, and the pixel's opaque bit when it passes the threshold.
#[inline(always)]
pub(super) fn over_step<P: Px, const EARLY: bool>(
    px: &mut P,
    smp: [f32; 4],
    opaque: &mut [u64],
    u: usize,
    max_opacity: f32,
) {
    if px.over(smp) >= max_opacity && EARLY {
        opaque[u / 64] |= 1 << (u % 64);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn next_open_and_open_stretch_follow_the_opaque_bits() {
        let mut seed = 7u64;
        let mut checked = 0;
        for w in [1usize, 5, 63, 64, 65, 127, 128, 200, 513] {
            for density in [0.0, 0.3, 0.9, 0.99, 1.0] {
                let mut bits = vec![0u64; opaque_words(w)];
                let mut opaque = vec![false; w];
                for (u, o) in opaque.iter_mut().enumerate() {
                    seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    if ((seed >> 11) as f64 / (1u64 << 53) as f64) < density {
                        *o = true;
                        bits[u / 64] |= 1 << (u % 64);
                    }
                }
                for u in 0..=w {
                    let want = (u..w).find(|&x| !opaque[x]).unwrap_or(w);
                    assert_eq!(next_open(&bits, u), want, "w {w} density {density} u {u}");
                    // The open stretch from an open pixel: up to the next opaque one or the
                    // end of its word (the bit past the last pixel is open).
                    let stretch = if want == u {
                        let word_end = (u / 64 + 1) * 64;
                        Ok((u..word_end)
                            .find(|&x| x < w && opaque[x])
                            .unwrap_or(word_end)
                            - u)
                    } else {
                        Err(want)
                    };
                    assert_eq!(
                        open_stretch(&bits, u),
                        stretch,
                        "w {w} density {density} u {u}"
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked > 5000);
    }
}
