//! Classification: each voxel becomes an index into a table of classes, and each class has a
//! colour and opacity from the transfer function.
//!
//! Integer volumes whose value range has at most 65 535 distinct values classify exactly
//! (one class per value); wider integer ranges and float volumes are quantised into 65 535
//! equal bins over their finite range. One more class, [`ClassifiedVolume::EMPTY`]'s index,
//! is the transparent padding around every slice (and NaN voxels under
//! [`NanPolicy::Transparent`]).
//!
//! Per view, [`ClassifiedVolume::view_table`] turns the classes into premultiplied RGBA with
//! the opacity corrected for that view's sample distance; the compositor and the ray caster
//! both sample that table, so they share classification exactly.

use std::sync::OnceLock;

use crate::error::{Error, Result};
use crate::transfer::{correct_opacity, TransferFunction};
use crate::volume::{Samples, Volume};

/// What to do with NaN and infinite voxels in float volumes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum NanPolicy {
    /// Refuse the volume with an error saying how many there are and where the first is.
    #[default]
    Error,
    /// Treat them as empty space.
    Transparent,
    /// Treat them as the value 0.
    Zero,
}

impl NanPolicy {
    /// Parses `error`, `transparent` or `zero`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "error" => Ok(NanPolicy::Error),
            "transparent" => Ok(NanPolicy::Transparent),
            "zero" => Ok(NanPolicy::Zero),
            _ => Err(Error::invalid(format!(
                "unknown NaN policy '{s}' (error, transparent, zero)"
            ))),
        }
    }
}

/// How the compositor combines samples along a ray.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Mode {
    /// Front-to-back "over" compositing of premultiplied colour.
    #[default]
    Composite,
    /// Maximum intensity projection of the scalar value.
    Mip,
    /// Minimum intensity projection of the scalar value.
    Minip,
    /// Mean of the scalar value along the ray.
    Average,
}

impl Mode {
    /// Parses `composite`, `mip`, `minip` or `average`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "composite" => Ok(Mode::Composite),
            "mip" => Ok(Mode::Mip),
            "minip" => Ok(Mode::Minip),
            "average" | "mean" => Ok(Mode::Average),
            _ => Err(Error::invalid(format!(
                "unknown mode '{s}' (composite, mip, minip, average)"
            ))),
        }
    }
}

/// A volume classified against a transfer function.
pub struct ClassifiedVolume {
    dims: [usize; 3],
    spacing: [f64; 3],
    classes: Vec<u16>,
    /// Scalar value of each class (the empty class last, with value `lo`).
    values: Vec<f64>,
    /// Straight (non-premultiplied) RGB and uncorrected opacity per class.
    rgba: Vec<[f64; 4]>,
    lo: f64,
    hi: f64,
    tf: TransferFunction,
    axes: [OnceLock<AxisVolume>; 3],
}

/// The class indices of a volume permuted so that axis `k` is the slice axis, with a one-voxel
/// empty border around each slice (so a bilinear footprint never leaves the array).
pub struct AxisVolume {
    /// Slice dimensions (n_i, n_j) and slice count n_k.
    pub n: [usize; 3],
    /// Padded row length, n_i + 2.
    pub row: usize,
    /// Padded slice size, (n_i + 2)(n_j + 2).
    pub slice: usize,
    /// Indices, i fastest; voxel (i, j, k) is at `k·slice + (j+1)·row + (i+1)`.
    pub data: Vec<u16>,
}

/// Per-view lookup tables: premultiplied, opacity-corrected RGBA for compositing, and
/// `[value, 1, 0, 0]` for the intensity modes (`[0; 4]` for the empty class).
pub struct ViewTable {
    /// One entry per class.
    pub entries: Vec<[f32; 4]>,
}

const MAX_CLASSES: usize = 65_535;

impl ClassifiedVolume {
    /// Classifies `vol` with `tf`. Non-finite samples are handled by `nan`.
    pub fn new(vol: &Volume, tf: &TransferFunction, nan: NanPolicy) -> Result<Self> {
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
        let empty = k as u16;
        let mut values: Vec<f64> = (0..k).map(|c| lo + c as f64 * step).collect();
        values.push(lo);
        let mut rgba: Vec<[f64; 4]> = values[..k]
            .iter()
            .map(|&v| {
                let c = tf.color(v);
                [c[0], c[1], c[2], tf.opacity(v)]
            })
            .collect();
        rgba.push([0.0; 4]);
        let scale = if hi > lo {
            (k - 1) as f64 / (hi - lo)
        } else {
            0.0
        };
        let quant = |v: f64| -> u16 {
            if v.is_finite() {
                (((v - lo) * scale).round() as usize).min(k - 1) as u16
            } else if nan == NanPolicy::Zero {
                (((0.0 - lo) * scale).round() as usize).min(k - 1) as u16
            } else {
                empty
            }
        };
        let classes: Vec<u16> = match vol.samples() {
            Samples::U8(v) if k == 256 && lo == 0.0 => v.iter().map(|&x| x as u16).collect(),
            Samples::U8(v) => v.iter().map(|&x| quant(x as f64)).collect(),
            Samples::U16(v) => v.iter().map(|&x| quant(x as f64)).collect(),
            Samples::I16(v) => v.iter().map(|&x| quant(x as f64)).collect(),
            Samples::F32(v) => v.iter().map(|&x| quant(x as f64)).collect(),
        };
        Ok(ClassifiedVolume {
            dims: vol.dims(),
            spacing: vol.spacing(),
            classes,
            values,
            rgba,
            lo,
            hi,
            tf: tf.clone(),
            axes: Default::default(),
        })
    }

    /// The index of the empty (transparent) class.
    pub fn empty_class(&self) -> u16 {
        (self.values.len() - 1) as u16
    }
    /// Volume dimensions (x, y, z).
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }
    /// Voxel spacing (x, y, z).
    pub fn spacing(&self) -> [f64; 3] {
        self.spacing
    }
    /// The finite value range the classes span.
    pub fn range(&self) -> (f64, f64) {
        (self.lo, self.hi)
    }
    /// The transfer function this volume was classified with.
    pub fn transfer_function(&self) -> &TransferFunction {
        &self.tf
    }
    /// Class index of voxel (x, y, z).
    #[inline]
    pub fn class(&self, x: usize, y: usize, z: usize) -> u16 {
        self.classes[x + self.dims[0] * (y + self.dims[1] * z)]
    }
    /// The scalar value a class stands for.
    pub fn class_value(&self, c: u16) -> f64 {
        self.values[c as usize]
    }

    /// The per-view table for `mode` and a sample distance of `ratio` unit distances.
    pub fn view_table(&self, mode: Mode, ratio: f64) -> ViewTable {
        let last = self.values.len() - 1;
        let entries = match mode {
            Mode::Composite => self
                .rgba
                .iter()
                .map(|c| {
                    let a = correct_opacity(c[3], ratio);
                    [
                        (c[0] * a) as f32,
                        (c[1] * a) as f32,
                        (c[2] * a) as f32,
                        a as f32,
                    ]
                })
                .collect(),
            _ => self
                .values
                .iter()
                .enumerate()
                .map(|(i, &v)| {
                    if i == last {
                        [0.0; 4]
                    } else {
                        [v as f32, 1.0, 0.0, 0.0]
                    }
                })
                .collect(),
        };
        ViewTable { entries }
    }

    /// Premultiplied RGBA (uncorrected opacity 1) for a scalar value, used to colour the
    /// intensity modes' results.
    pub fn intensity_color(&self, v: f64) -> [f32; 3] {
        let c = self.tf.color(v);
        [c[0] as f32, c[1] as f32, c[2] as f32]
    }

    /// The slice-ordered, padded copy for principal axis `axis` (0 = x, 1 = y, 2 = z), built on
    /// first use and cached.
    pub fn axis(&self, axis: usize) -> &AxisVolume {
        self.axes[axis].get_or_init(|| self.build_axis(axis))
    }

    /// Bytes held by the cached axis copies so far.
    pub fn axis_bytes(&self) -> usize {
        self.axes
            .iter()
            .filter_map(|a| a.get())
            .map(|a| a.data.len() * 2)
            .sum()
    }

    fn build_axis(&self, axis: usize) -> AxisVolume {
        let (ci, cj) = ((axis + 1) % 3, (axis + 2) % 3);
        let n = [self.dims[ci], self.dims[cj], self.dims[axis]];
        let row = n[0] + 2;
        let slice = row * (n[1] + 2);
        let mut data = vec![self.empty_class(); slice * n[2]];
        let stride = [1, self.dims[0], self.dims[0] * self.dims[1]];
        for k in 0..n[2] {
            for j in 0..n[1] {
                let base = k * stride[axis] + j * stride[cj];
                let out = k * slice + (j + 1) * row + 1;
                for i in 0..n[0] {
                    data[out + i] = self.classes[base + i * stride[ci]];
                }
            }
        }
        AxisVolume {
            n,
            row,
            slice,
            data,
        }
    }
}
