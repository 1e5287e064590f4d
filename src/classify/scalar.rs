//! Scalar classes: each sample value's class (one per value of an integer range of at most
//! 65 535 values, else 65 535 equal bins of the finite range), the value each class stands
//! for, and the blocks' class ranges.

use std::sync::OnceLock;

use rayon::prelude::*;

use super::blocks::Blocks;
use super::NanPolicy;
use crate::error::{Error, Result};
use crate::volume::{Samples, Volume};

/// The most scalar classes (class 0, empty, aside).
pub(super) const MAX_CLASSES: usize = 65_535;

/// What a classification keeps of the samples whatever the transfer function (and so what
/// reclassification reuses): the map from samples to scalar classes, the classes themselves
/// (made on first use), the value of each class (class 0, empty, first), the finite value
/// range, and the blocks' class ranges.
#[derive(Default)]
pub(super) struct Scalars {
    pub(super) map: ScalarMap,
    pub(super) classes: OnceLock<Vec<u16>>,
    /// Scalar value of each scalar class (class 0, empty, has the value `lo`).
    pub(super) values: Vec<f64>,
    pub(super) lo: f64,
    pub(super) hi: f64,
    pub(super) blocks: Blocks,
}

impl Scalars {
    /// The scalar classes of `vol` under `nan` (float volumes' classes are made here, for
    /// their block ranges; integer volumes' are left to first use).
    pub(super) fn new(vol: &Volume, nan: NanPolicy) -> Result<Scalars> {
        let (count, first) = vol.non_finite();
        if count > 0 && nan == NanPolicy::Error {
            return Err(Error::NonFinite {
                count,
                first: first.unwrap_or([0; 3]),
            });
        }
        let stats = vol.stats(1);
        let (mut lo, mut hi) = (stats.min, stats.max);
        if count > 0 && nan == NanPolicy::Zero {
            lo = lo.min(0.0);
            hi = hi.max(0.0);
        }
        let integer = !matches!(vol.samples(), Samples::F32(_));
        let k = if integer && hi - lo < MAX_CLASSES as f64 {
            (hi - lo) as usize + 1
        } else {
            MAX_CLASSES
        };
        let step = if k > 1 {
            (hi - lo) / (k - 1) as f64
        } else {
            1.0
        };
        let mut values = vec![lo];
        values.extend((0..k).map(|c| lo + c as f64 * step));
        let scale = if hi > lo {
            (k - 1) as f64 / (hi - lo)
        } else {
            0.0
        };
        let mut map = ScalarMap {
            lut: Vec::new(),
            lo,
            scale,
            k,
            nan,
        };
        // Integer samples: the class of every possible value looked up, not recomputed.
        map.lut = match vol.samples() {
            Samples::U8(_) => (0..=u8::MAX).map(|x| map.quant(x as f64)).collect(),
            Samples::U16(_) => (0..=u16::MAX).map(|x| map.quant(x as f64)).collect(),
            Samples::I16(_) => (i16::MIN..=i16::MAX).map(|x| map.quant(x as f64)).collect(),
            Samples::F32(_) => Vec::new(),
        };
        // Classes are non-decreasing in the value, so integer samples' block ranges are taken
        // on the samples (fewer bytes) and mapped; float classes' on the classes.
        let dims = vol.dims();
        let lut = &map.lut;
        let scalar = OnceLock::new();
        // Mapped samples leave resident memory behind the pass over them.
        let release = |r: std::ops::Range<usize>| vol.samples().release(r);
        let blocks = match vol.samples() {
            Samples::U8(v) => Blocks::new(v, dims, |x| lut[x as usize], release),
            Samples::U16(v) => Blocks::new(v, dims, |x| lut[x as usize], release),
            Samples::I16(v) => Blocks::new(v, dims, |x| lut[i16_slot(x)], release),
            Samples::F32(_) => {
                let classes = scalar.get_or_init(|| map.all(vol.samples()));
                release(0..vol.len());
                Blocks::new(classes, dims, |c| c, |_| ())
            }
        };
        Ok(Scalars {
            map,
            classes: scalar,
            values,
            lo,
            hi,
            blocks,
        })
    }

    /// The class of every sample, x fastest (made on first use).
    pub(super) fn classes(&self, samples: &Samples) -> &[u16] {
        self.classes.get_or_init(|| self.map.all(samples))
    }
}

/// Sample value → scalar class: one class per value of an integer range of at most
/// [`MAX_CLASSES`] values, else [`MAX_CLASSES`] equal bins of the finite range.
#[derive(Default)]
pub(super) struct ScalarMap {
    /// Integer samples: the class of every value of the type (i16 offset by 32 768).
    pub(super) lut: Vec<u16>,
    pub(super) lo: f64,
    pub(super) scale: f64,
    pub(super) k: usize,
    pub(super) nan: NanPolicy,
}

impl ScalarMap {
    pub(super) fn quant(&self, v: f64) -> u16 {
        let (lo, k) = (self.lo, self.k);
        if v.is_finite() {
            1 + (((v - lo) * self.scale).round() as usize).min(k - 1) as u16
        } else if self.nan == NanPolicy::Zero {
            1 + (((0.0 - lo) * self.scale).round() as usize).min(k - 1) as u16
        } else {
            0
        }
    }

    /// The classes of the samples `start .. start + out.len()`.
    #[inline]
    pub(super) fn row(&self, s: &Samples, start: usize, out: &mut [u16]) {
        #[inline(always)]
        fn each<T: Copy>(out: &mut [u16], v: &[T], f: impl Fn(T) -> u16) {
            for (o, &x) in out.iter_mut().zip(v) {
                *o = f(x);
            }
        }
        let (lut, range) = (&self.lut, start..start + out.len());
        match s {
            Samples::U8(v) => each(out, &v[range], |x| lut[x as usize]),
            Samples::U16(v) => each(out, &v[range], |x| lut[x as usize]),
            Samples::I16(v) => each(out, &v[range], |x| lut[i16_slot(x)]),
            Samples::F32(v) => each(out, &v[range], |x| self.quant(x as f64)),
        }
    }

    /// The class of every sample.
    pub(super) fn all(&self, s: &Samples) -> Vec<u16> {
        // Classes written chunk by chunk (a loop the compiler vectorises for bytes).
        fn map<T: Copy + Sync>(v: &[T], f: impl Fn(T) -> u16 + Sync) -> Vec<u16> {
            let mut out = vec![0u16; v.len()];
            out.par_chunks_mut(1 << 16)
                .zip(v.par_chunks(1 << 16))
                .for_each(|(o, i)| o.iter_mut().zip(i).for_each(|(o, &x)| *o = f(x)));
            out
        }
        let lut = &self.lut;
        match s {
            Samples::U8(v) => {
                // One class per value from the smallest on (k = hi − lo + 1 ≤ 256):
                // arithmetic, which the compiler vectorises.
                let below = (self.lo as u16).wrapping_sub(1); // lo − 1, wrapping for lo = 0
                let lo = self.lo as usize;
                debug_assert!((lo..lo + self.k).all(|x| lut[x] == (x as u16).wrapping_sub(below)));
                map(v, |x| (x as u16).wrapping_sub(below))
            }
            Samples::U16(v) => map(v, |x| lut[x as usize]),
            Samples::I16(v) => map(v, |x| lut[i16_slot(x)]),
            Samples::F32(v) => map(v, |x| self.quant(x as f64)),
        }
    }
}

/// The index of an i16 value in a table over every i16 (from `i16::MIN` on).
#[inline(always)]
pub(super) fn i16_slot(x: i16) -> usize {
    (x as i32 - i16::MIN as i32) as usize
}
