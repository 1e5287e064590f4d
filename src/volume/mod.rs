//! The scalar volume: dimensions, voxel spacing and samples (u8, u16, i16 or f32).
//!
//! Samples are stored x fastest, then y, then z, in an array or read in place from a mapped
//! file ([`Store`]). Loaders live in [`crate::loaders`].

mod store;

use std::sync::Arc;

use rayon::prelude::*;

use crate::error::{Error, Result};

pub use store::{Element, MappedFile, Store};

/// The sample type of a volume.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SampleType {
    /// Unsigned 8-bit.
    #[serde(alias = "uint8", alias = "uchar")]
    U8,
    /// Unsigned 16-bit.
    #[serde(alias = "uint16", alias = "ushort")]
    U16,
    /// Signed 16-bit (CT in Hounsfield units, for example).
    #[serde(alias = "int16", alias = "short")]
    I16,
    /// 32-bit IEEE float.
    #[serde(alias = "float", alias = "float32")]
    F32,
}

impl SampleType {
    /// Bytes per sample.
    pub fn size(self) -> usize {
        match self {
            SampleType::U8 => 1,
            SampleType::U16 | SampleType::I16 => 2,
            SampleType::F32 => 4,
        }
    }
    /// Parses `u8`, `u16`, `i16` or `f32` (and a few common aliases).
    pub fn parse(s: &str) -> Result<Self> {
        Ok(match s.to_ascii_lowercase().as_str() {
            "u8" | "uint8" | "uchar" => SampleType::U8,
            "u16" | "uint16" | "ushort" => SampleType::U16,
            "i16" | "int16" | "short" => SampleType::I16,
            "f32" | "float" | "float32" => SampleType::F32,
            _ => {
                return Err(Error::invalid(format!(
                    "unknown sample type '{s}' (expected u8, u16, i16 or f32)"
                )))
            }
        })
    }
    /// The short name (`u8`, `u16`, `i16`, `f32`).
    pub fn name(self) -> &'static str {
        match self {
            SampleType::U8 => "u8",
            SampleType::U16 => "u16",
            SampleType::I16 => "i16",
            SampleType::F32 => "f32",
        }
    }
}

/// The samples of a volume, in their stored type.
#[derive(Clone, Debug, PartialEq)]
pub enum Samples {
    /// Unsigned 8-bit samples.
    U8(Store<u8>),
    /// Unsigned 16-bit samples.
    U16(Store<u16>),
    /// Signed 16-bit samples.
    I16(Store<i16>),
    /// Float samples.
    F32(Store<f32>),
}

impl Samples {
    /// Number of samples.
    pub fn len(&self) -> usize {
        match self {
            Samples::U8(v) => v.len(),
            Samples::U16(v) => v.len(),
            Samples::I16(v) => v.len(),
            Samples::F32(v) => v.len(),
        }
    }
    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// True when the samples are read in place from a mapped file.
    pub fn is_mapped(&self) -> bool {
        match self {
            Samples::U8(v) => v.is_mapped(),
            Samples::U16(v) => v.is_mapped(),
            Samples::I16(v) => v.is_mapped(),
            Samples::F32(v) => v.is_mapped(),
        }
    }
    /// Mapped samples `range` leave resident memory until read again ([`Store::release`]);
    /// nothing happens to owned samples.
    pub fn release(&self, range: std::ops::Range<usize>) {
        match self {
            Samples::U8(v) => v.release(range),
            Samples::U16(v) => v.release(range),
            Samples::I16(v) => v.release(range),
            Samples::F32(v) => v.release(range),
        }
    }
    /// The sample type.
    pub fn sample_type(&self) -> SampleType {
        match self {
            Samples::U8(_) => SampleType::U8,
            Samples::U16(_) => SampleType::U16,
            Samples::I16(_) => SampleType::I16,
            Samples::F32(_) => SampleType::F32,
        }
    }
    /// Sample `i` as f64.
    #[inline]
    pub fn get(&self, i: usize) -> f64 {
        match self {
            Samples::U8(v) => v[i] as f64,
            Samples::U16(v) => v[i] as f64,
            Samples::I16(v) => v[i] as f64,
            Samples::F32(v) => v[i] as f64,
        }
    }
}

/// A 3D scalar volume.
#[derive(Clone, Debug, PartialEq)]
pub struct Volume {
    dims: [usize; 3],
    spacing: [f64; 3],
    /// Shared, so that a classified volume can keep them without a copy.
    samples: Arc<Samples>,
    /// Where the voxel axes point, when the file says (see [`Volume::direction`]).
    direction: Option<Direction>,
    /// The imaging modality, when the file says (DICOM's `CT`, `MR`, ...).
    modality: Option<String>,
}

/// The patient-space directions of a volume's voxel axes: column `c` (`d[c]`) is the unit
/// vector of axis `c` in RAS coordinates (x increasing to the patient's right, y to
/// anterior, z to superior). A volume whose file gives no orientation has none, and its
/// stored axes are taken as RAS (the identity).
pub type Direction = [[f64; 3]; 3];

/// The nearest anatomical letter of each voxel axis (where it points), e.g. `RAS` for the
/// identity, `LPS` for DICOM's usual layout.
pub fn anatomical_letters(d: &Direction) -> String {
    d.iter()
        .map(|v| {
            let (i, c) = v
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                .expect("three components");
            let (pos, neg) = [('R', 'L'), ('A', 'P'), ('S', 'I')][i];
            if *c >= 0.0 {
                pos
            } else {
                neg
            }
        })
        .collect()
}

/// The range and a coarse histogram of a volume's finite values.
#[derive(Clone, Debug, PartialEq)]
pub struct Stats {
    /// Smallest finite value (0 if there is none).
    pub min: f64,
    /// Largest finite value (0 if there is none).
    pub max: f64,
    /// Count of NaN or infinite samples.
    pub non_finite: usize,
    /// Counts over `bins` equal bins of [min, max].
    pub histogram: Vec<u64>,
}

impl Volume {
    /// Builds a volume, checking that the sample count matches the dimensions and that the
    /// dimensions and spacing make sense.
    pub fn new(dims: [usize; 3], spacing: [f64; 3], samples: Samples) -> Result<Self> {
        if dims.contains(&0) {
            return Err(Error::invalid(format!(
                "volume dimensions must be positive, got {}x{}x{}",
                dims[0], dims[1], dims[2]
            )));
        }
        let n = voxel_count(dims)?;
        if n != samples.len() {
            return Err(Error::invalid(format!(
                "{}x{}x{} volume needs {n} samples, got {}",
                dims[0],
                dims[1],
                dims[2],
                samples.len()
            )));
        }
        check_spacing(spacing)?;
        Ok(Volume {
            direction: None,
            modality: None,
            dims,
            spacing,
            samples: Arc::new(samples),
        })
    }
    /// A volume on samples already checked against `dims` (a classified volume's own).
    pub(crate) fn from_shared(dims: [usize; 3], spacing: [f64; 3], samples: Arc<Samples>) -> Self {
        debug_assert_eq!(voxel_count(dims).ok(), Some(samples.len()));
        Volume {
            direction: None,
            modality: None,
            dims,
            spacing,
            samples,
        }
    }
    /// Dimensions (x, y, z) in voxels.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }
    /// Voxel spacing (x, y, z) in physical units.
    pub fn spacing(&self) -> [f64; 3] {
        self.spacing
    }
    /// Where the voxel axes point in patient space, when the file says.
    pub fn direction(&self) -> Option<Direction> {
        self.direction
    }

    /// The imaging modality the file names (DICOM's Modality, e.g. `CT` or `MR`), if any.
    pub fn modality(&self) -> Option<&str> {
        self.modality.as_deref()
    }

    /// Sets the imaging modality (empty: none).
    pub fn set_modality(&mut self, m: Option<String>) {
        self.modality = m.filter(|m| !m.trim().is_empty());
    }

    /// Sets where the voxel axes point (each column normalised; an axis of zero length, or a
    /// non-finite one, leaves the volume without orientation).
    pub fn set_direction(&mut self, d: Option<Direction>) {
        self.direction = d.and_then(|d| {
            let n = d.map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt());
            n.iter()
                .all(|x| x.is_finite() && *x > 0.0)
                .then(|| std::array::from_fn(|c| d[c].map(|x| x / n[c])))
        });
    }

    /// Replaces the voxel spacing (for `--spacing`).
    pub fn set_spacing(&mut self, spacing: [f64; 3]) -> Result<()> {
        check_spacing(spacing)?;
        self.spacing = spacing;
        Ok(())
    }
    /// The samples.
    pub fn samples(&self) -> &Samples {
        &self.samples
    }
    /// The samples, shared (no copy).
    pub fn shared_samples(&self) -> Arc<Samples> {
        Arc::clone(&self.samples)
    }
    /// Mutable access to the samples (their count cannot change); copies them first when
    /// they are shared (with a clone of this volume or a classified volume).
    pub fn samples_mut(&mut self) -> &mut Samples {
        Arc::make_mut(&mut self.samples)
    }
    /// The sample type.
    pub fn sample_type(&self) -> SampleType {
        self.samples.sample_type()
    }
    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.samples.len()
    }
    /// Always false: a volume has at least one voxel.
    pub fn is_empty(&self) -> bool {
        false
    }
    /// Linear index of voxel (x, y, z).
    #[inline]
    pub fn index(&self, x: usize, y: usize, z: usize) -> usize {
        x + self.dims[0] * (y + self.dims[1] * z)
    }
    /// Value of voxel (x, y, z) as f64.
    #[inline]
    pub fn value(&self, x: usize, y: usize, z: usize) -> f64 {
        self.samples.get(self.index(x, y, z))
    }
    /// Range and histogram of the finite values, over `bins` bins. Mapped samples leave
    /// resident memory behind the pass ([`Samples::release`]).
    pub fn stats(&self, bins: usize) -> Stats {
        let release = |i: usize| self.samples.release(i * CHUNK..(i + 1) * CHUNK);
        /// Integer samples: one pass over both ends per chunk, in a form the compiler
        /// vectorises, chunks in parallel.
        fn int_range<T: Copy + Ord + Into<f64> + Send + Sync>(
            v: &[T],
            release: impl Fn(usize) + Sync,
        ) -> (f64, f64, usize) {
            let ends = v
                .par_chunks(CHUNK)
                .enumerate()
                .map(|(i, c)| {
                    let first = (c[0], c[0]);
                    let ends = c.iter().fold(first, |(lo, hi), &x| (lo.min(x), hi.max(x)));
                    release(i);
                    ends
                })
                .reduce_with(|a, b| (a.0.min(b.0), a.1.max(b.1)));
            match ends {
                Some((lo, hi)) => (lo.into(), hi.into(), 0),
                None => (f64::INFINITY, f64::NEG_INFINITY, 0),
            }
        }
        fn float_range(v: &[f32], release: impl Fn(usize)) -> (f64, f64, usize) {
            let (mut lo, mut hi, mut nf) = (f64::INFINITY, f64::NEG_INFINITY, 0usize);
            for (i, c) in v.chunks(CHUNK).enumerate() {
                for &x in c {
                    let x = x as f64;
                    if x.is_finite() {
                        lo = lo.min(x);
                        hi = hi.max(x);
                    } else {
                        nf += 1;
                    }
                }
                release(i);
            }
            (lo, hi, nf)
        }
        let (mut min, mut max, nf) = match &*self.samples {
            Samples::U8(v) => int_range(v, release),
            Samples::U16(v) => int_range(v, release),
            Samples::I16(v) => int_range(v, release),
            Samples::F32(v) => float_range(v, release),
        };
        if min > max {
            min = 0.0;
            max = 0.0;
        }
        let bins = bins.max(1);
        let mut histogram = vec![0u64; bins];
        let width = max - min;
        if bins == 1 {
            histogram[0] = (self.len() - nf) as u64;
            return Stats {
                min,
                max,
                non_finite: nf,
                histogram,
            };
        }
        for c in 0..self.len().div_ceil(CHUNK) {
            for i in c * CHUNK..((c + 1) * CHUNK).min(self.len()) {
                let v = self.samples.get(i);
                if v.is_finite() {
                    let b = if width > 0.0 {
                        (((v - min) / width) * bins as f64) as usize
                    } else {
                        0
                    };
                    histogram[b.min(bins - 1)] += 1;
                }
            }
            release(c);
        }
        Stats {
            min,
            max,
            non_finite: nf,
            histogram,
        }
    }
    /// Count of non-finite samples and the coordinates of the first one.
    pub fn non_finite(&self) -> (usize, Option<[usize; 3]>) {
        let Samples::F32(v) = &*self.samples else {
            return (0, None);
        };
        let mut count = 0;
        let mut first = None;
        for (c, chunk) in v.chunks(CHUNK).enumerate() {
            for (j, s) in chunk.iter().enumerate() {
                if !s.is_finite() {
                    count += 1;
                    if first.is_none() {
                        let i = c * CHUNK + j;
                        let x = i % self.dims[0];
                        let y = (i / self.dims[0]) % self.dims[1];
                        let z = i / (self.dims[0] * self.dims[1]);
                        first = Some([x, y, z]);
                    }
                }
            }
            v.release(c * CHUNK..(c + 1) * CHUNK);
        }
        (count, first)
    }
}

/// Samples a pass over the whole volume reads between releases of what it has read.
const CHUNK: usize = 1 << 20;

/// Product of the dimensions, or an error if it overflows.
pub fn voxel_count(dims: [usize; 3]) -> Result<usize> {
    dims[0]
        .checked_mul(dims[1])
        .and_then(|n| n.checked_mul(dims[2]))
        .ok_or_else(|| {
            Error::invalid(format!(
                "volume dimensions {}x{}x{} overflow the voxel count",
                dims[0], dims[1], dims[2]
            ))
        })
}

fn check_spacing(spacing: [f64; 3]) -> Result<()> {
    if spacing.iter().any(|s| !s.is_finite() || *s <= 0.0) {
        return Err(Error::invalid(format!(
            "voxel spacing must be positive and finite, got {},{},{}",
            spacing[0], spacing[1], spacing[2]
        )));
    }
    Ok(())
}
