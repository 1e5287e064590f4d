//! What every scanline of a frame reads: the encoding and the per-view tables, and the
//! decoding of a voxel's class and normal into a premultiplied, shaded colour.

use super::cut::CutRows;
use super::pixel::Px;
use crate::rle::RleVolume;
use crate::sample;

/// What every scanline of a frame reads: the encoding and the per-view tables.
pub(super) struct Tables<'a> {
    pub(super) rle: &'a RleVolume,
    pub(super) t: &'a [[f32; 4]],
    pub(super) shade: &'a [[[f32; 4]; 2]],
    /// The shading table's first channel, `[D, S]`, for grey scenes: a quarter of the bytes,
    /// so that it stays in the first-level cache.
    pub(super) shade_grey: &'a [[f32; 2]],
    /// For grey scenes, each class's premultiplied grey and opacity (`t`'s channels 0 and 3).
    pub(super) t_grey: Vec<[f32; 2]>,
    pub(super) max_opacity: f32,
    /// Sample planes per slice spacing (1: the slices only).
    pub(super) slice_samples: usize,
    /// Composite bilinear planes of one slice from the encoding's pixel runs of row pairs
    /// ([`scan_pairs`]) rather than from the rows' spans ([`scan_rows`]); the same result.
    pub(super) pairs: bool,
    /// The cut, if any: each scanline's spans are clipped to the voxels it keeps (the pair
    /// runs, made for whole rows, serve only where it keeps both rows whole).
    pub(super) clip: Option<&'a CutRows>,
    /// Set when the frame is no longer wanted ([`super::CompositeParams::cancel`]).
    pub(super) cancel: Option<&'a std::sync::atomic::AtomicBool>,
    /// Composite the bands with the loops compiled for AVX2: set only where the CPU has it
    /// ([`crate::cpu::avx2`]).
    pub(super) avx2: bool,
}

impl Tables<'_> {
    /// Whether the frame has been abandoned: checked once per band of scanlines.
    #[inline]
    pub(super) fn cancelled(&self) -> bool {
        self.cancel
            .is_some_and(|c| c.load(std::sync::atomic::Ordering::Relaxed))
    }

    /// Premultiplied (and shaded) colour of the packed voxel `q`; grey scenes fill only
    /// channels 0 and 3.
    #[inline(always)]
    pub(super) fn voxel<const SHADED: bool, P: Px>(&self, q: usize) -> [f32; 4] {
        debug_assert!(q < self.rle.classes().len() && (!SHADED || q < self.rle.normals().len()));
        // SAFETY: `q` is a voxel of a span of `self.rle`, built by `RleVolume::build` (its
        // only constructor), whose spans lie inside `class` and, when shading, inside
        // `normal` (the same length).
        let (c, n) = unsafe {
            (
                *self.rle.classes().get_unchecked(q),
                if SHADED {
                    *self.rle.normals().get_unchecked(q)
                } else {
                    0
                },
            )
        };
        self.decode::<SHADED, P>(c, n)
    }

    /// Premultiplied (and shaded) colour of a voxel of class `c` and normal index `n` from
    /// the encoding (grey scenes fill only channels 0 and 3).
    #[inline(always)]
    pub(super) fn decode<const SHADED: bool, P: Px>(&self, c: u16, n: u16) -> [f32; 4] {
        debug_assert!((c as usize) < self.t.len());
        // SAFETY: `c` and `n` come from the encoding (its packed voxels or its row taps, zero
        // or stored values), and `composite` checked that `t` and the shading tables are
        // longer than the largest class and normal index stored.
        let e = unsafe { *self.t.get_unchecked(c as usize) };
        if SHADED {
            let n = n as usize;
            if P::GREY {
                debug_assert!(n < self.shade_grey.len());
                // SAFETY: as above.
                let s = unsafe { *self.shade_grey.get_unchecked(n) };
                [e[0] * s[0] + e[3] * s[1], 0.0, 0.0, e[3]]
            } else {
                debug_assert!(n < self.shade.len());
                // SAFETY: as above.
                let s = unsafe { self.shade.get_unchecked(n) };
                sample::shade(e, s)
            }
        } else {
            e
        }
    }
}
