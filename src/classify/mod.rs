//! Classification: each voxel becomes a class index, and each class has a colour and an
//! opacity from the transfer function; with shading, each voxel also gets a normal index.
//!
//! Class 0 is always the empty (transparent) class: the padding around every slice, voxels at
//! or under the minimum opacity, and NaN voxels under [`NanPolicy::Transparent`].
//!
//! - **Scalar classes** (used by MIP, MinIP and average, and by 1D transfer functions):
//!   integer volumes whose value range has at most 65 535 distinct values get one class per
//!   value (exact); wider ranges and float volumes are quantised into 65 535 equal bins over
//!   their finite range.
//! - **Composite classes** with a gradient-opacity ramp (2D classification): the opacity
//!   `tf(v) · ramp(|∇f|)` is quantised to 8 bits, as VolPack does, and the colour to 256 levels
//!   over the value range; a class is one (colour level, opacity) pair.
//!
//! Per view, [`ClassifiedVolume::view_table`] turns the classes into premultiplied RGBA with
//! the opacity corrected for that view's sample distance. The compositor and the ray caster
//! both sample that table, so they share classification exactly.

mod blocks;
mod build;
mod preintegrate;
mod scalar;
mod voxels;

pub use blocks::BLOCK;
pub use preintegrate::PreIntegration;
pub(crate) use voxels::DenseVoxels;
pub use voxels::Voxels;

use std::sync::{Arc, OnceLock};

use rayon::prelude::*;

use blocks::BlockStore;
use scalar::Scalars;

use crate::error::{Error, Result};
use crate::transfer::{OpacityCorrection, TransferFunction};
use crate::volume::{Samples, Volume};

/// What to do with NaN and infinite voxels in float volumes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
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

/// Options for classification.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ClassifyOptions {
    /// Handling of non-finite float voxels.
    pub nan: NanPolicy,
    /// Compute a normal per voxel now, so that views can be shaded (a [`crate::Renderer`]
    /// without them makes them on its first lit frame).
    pub shading: bool,
    /// Refuse, before classifying, a classified volume that could keep more than this many
    /// bytes: counted from the 8³ blocks whose values can be visible under the transfer
    /// function (each keeps its classes and normals). `None`: no limit.
    pub max_memory: Option<u64>,
}

impl From<NanPolicy> for ClassifyOptions {
    fn from(nan: NanPolicy) -> Self {
        ClassifyOptions {
            nan,
            shading: false,
            max_memory: None,
        }
    }
}

/// How the compositor combines samples along a ray.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Front-to-back "over" compositing of premultiplied colour.
    #[default]
    Composite,
    /// Maximum intensity projection of the scalar value.
    Mip,
    /// Minimum intensity projection of the scalar value.
    Minip,
    /// Mean of the scalar value along the ray.
    #[serde(alias = "mean")]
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
    /// True for the modes that project the scalar value (no opacity, no shading).
    pub fn is_intensity(self) -> bool {
        self != Mode::Composite
    }
}

/// A volume classified against a transfer function.
///
/// It shares the volume's samples (no copy) and makes the per-voxel scalar class array from
/// them on first use (the intensity modes, the ray caster and a 1D classification's RLE need
/// it; a 2D classification's compositing does not). The 2D composite classes and the normals
/// are kept only in the 8³ blocks that hold a non-transparent voxel.
pub struct ClassifiedVolume {
    dims: [usize; 3],
    spacing: [f64; 3],
    samples: Arc<Samples>,
    /// The scalar classes and what reclassification reuses.
    scalars: Scalars,
    /// True when the composite classes differ from the scalar ones (2D classification):
    /// they are then in `store`.
    two_d: bool,
    /// The 2D composite classes and the normals of the occupied blocks.
    store: BlockStore,
    /// Every voxel's composite class and normal, made on first use (the ray caster's).
    dense: OnceLock<[Vec<u16>; 2]>,
    /// Uncorrected opacity and straight colour per composite class.
    alpha: Vec<f64>,
    rgb: Vec<[f64; 3]>,
    /// Composite classes present in the volume with non-zero opacity.
    used: Vec<u16>,
    /// The largest composite class index present.
    max_class: u16,
    tf: TransferFunction,
    scalar_axes: [OnceLock<AxisVolume>; 3],
    opts: ClassifyOptions,
    /// Per block of `scalars.blocks`, false when every voxel is transparent (for the RLE).
    occupied: Vec<bool>,
    /// Pre-integrated classification's inputs, made on first use.
    pre: OnceLock<PreVoxels>,
    /// Per principal axis, the normals and ramp factors in the slice order and padding of
    /// [`ClassifiedVolume::axis`], for pre-integrated compositing.
    pre_axes: [OnceLock<PreAxis>; 3],
    /// Every voxel's gradient, for normals per sample, made on first use.
    gradients: OnceLock<Vec<Gradient>>,
    /// The same per principal axis, in the layout of [`ClassifiedVolume::axis`].
    gradient_axes: [OnceLock<Vec<Gradient>>; 3],
}

/// A voxel's gradient, quantised to 16 bits per component on one scale for the whole
/// volume (normals per sample read only its direction after interpolation, so the scale
/// drops out).
pub(crate) type Gradient = [i16; 3];

/// Normal indices and gradient-ramp factors laid out as [`AxisVolume::class`] (empty when
/// the volume has no normals or no ramp), so that a slice's samples read them as its
/// classes.
pub(crate) struct PreAxis {
    pub normals: Vec<u16>,
    pub ramp: Vec<f32>,
}

/// What pre-integrated compositing and ray casting read ([`ClassifiedVolume::pre_voxels`]).
pub(crate) struct PreVoxels {
    /// Value per scalar class; NaN for class 0 (padding, NaN voxels made transparent).
    pub class_values: Vec<f32>,
    /// Gradient-ramp factor per voxel, x fastest; empty without a ramp.
    pub ramp: Vec<f32>,
    /// The integral tables.
    pub pre: PreIntegration,
}

/// Scalar class indices permuted so that axis `k` is the slice axis, with a one-voxel empty
/// border around each slice (so a bilinear footprint never leaves the array): the dense
/// slices the intensity modes composite (they have no transparency to skip and are never
/// shaded).
pub(crate) struct AxisVolume {
    /// Slice dimensions (n_i, n_j) and slice count n_k.
    pub n: [usize; 3],
    /// Padded row length, n_i + 2.
    pub row: usize,
    /// Padded slice size, (n_i + 2)(n_j + 2).
    pub slice: usize,
    /// Class indices; voxel (i, j, k) is at `k·slice + (j+1)·row + (i+1)`.
    pub class: Vec<u16>,
}

/// Per-view lookup table over classes: premultiplied, opacity-corrected RGBA for compositing,
/// or `[value, 1, 0, 0]` for the intensity modes; class 0 is `[0; 4]`.
#[doc(hidden)]
pub struct ViewTable {
    /// One entry per class.
    pub entries: Vec<[f32; 4]>,
}

/// Colour levels of 2D composite classes.
const COLOR_LEVELS: usize = 256;
/// Opacity levels of 2D composite classes (8 bits, 0 = empty).
const ALPHA_LEVELS: usize = 255;

impl ClassifiedVolume {
    /// Classifies `vol` with `tf`.
    pub fn new(vol: &Volume, tf: &TransferFunction, opts: ClassifyOptions) -> Result<Self> {
        Self::with_progress(vol, tf, opts, &|_| {})
    }

    /// Classifies `vol` with `tf`, reporting the fraction of slices done.
    pub fn with_progress(
        vol: &Volume,
        tf: &TransferFunction,
        opts: ClassifyOptions,
        progress: &(dyn Fn(f64) + Sync),
    ) -> Result<Self> {
        build::classify(vol, tf, opts, progress, None)
    }

    /// Classifies the same volume again for a new transfer function, reusing what does not
    /// depend on it (the scalar classes, the value range, the per-block value ranges) and
    /// visiting only the 8³ blocks that can be non-transparent under `tf`. The samples are
    /// the ones kept from the volume it was classified from.
    pub fn reclassify(&mut self, tf: &TransferFunction) -> Result<()> {
        let kept = Volume::from_shared(self.dims, self.spacing, Arc::clone(&self.samples));
        let scalars = std::mem::take(&mut self.scalars);
        *self = build::classify(&kept, tf, self.opts, &|_| {}, Some(scalars))?;
        Ok(())
    }

    /// Volume dimensions (x, y, z).
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }
    /// Voxel spacing (x, y, z).
    pub fn spacing(&self) -> [f64; 3] {
        self.spacing
    }
    /// The finite value range the scalar classes span.
    pub fn range(&self) -> (f64, f64) {
        (self.scalars.lo, self.scalars.hi)
    }
    /// The transfer function this volume was classified with.
    pub fn transfer_function(&self) -> &TransferFunction {
        &self.tf
    }
    /// True when normals were computed (views can be shaded).
    pub fn has_normals(&self) -> bool {
        self.opts.shading
    }
    /// Composite classes with non-zero opacity that occur in the volume.
    pub fn used_classes(&self) -> &[u16] {
        &self.used
    }
    /// The per-voxel scalar classes, x fastest (made from the samples on first use).
    pub fn scalar_classes(&self) -> &[u16] {
        self.scalars.classes(&self.samples)
    }
    /// Each voxel's class for `mode` and its normal index (0 without shading).
    pub fn voxels(&self, mode: Mode) -> Voxels<'_> {
        Voxels {
            dims: self.dims,
            nb: self.scalars.blocks.nb,
            dense: (!self.two_d || mode.is_intensity()).then(|| self.scalar_classes()),
            store: &self.store,
            shaded: self.opts.shading,
        }
    }

    /// Every voxel's class for `mode` and, with shading, its normal index, as dense arrays
    /// (x fastest) made and kept on first use, 2 bytes a voxel each: quicker to read voxel
    /// by voxel than [`ClassifiedVolume::voxels`] (the ray caster reads them).
    pub(crate) fn dense_voxels(&self, mode: Mode) -> DenseVoxels<'_> {
        if mode.is_intensity() || !(self.two_d || self.opts.shading) {
            return DenseVoxels {
                classes: self.scalar_classes(),
                normals: &[],
            };
        }
        let [class, normal] = self.dense.get_or_init(|| {
            let all = self.voxels(Mode::Composite);
            [
                if self.two_d {
                    all.classes()
                } else {
                    Vec::new()
                },
                if self.opts.shading {
                    all.normals()
                } else {
                    Vec::new()
                },
            ]
        });
        DenseVoxels {
            classes: if self.two_d {
                class
            } else {
                self.scalar_classes()
            },
            normals: normal,
        }
    }

    /// The integral tables for pre-integrated classification of this volume's transfer
    /// function over its value range.
    pub fn preintegration(&self) -> PreIntegration {
        PreIntegration::new(&self.tf, self.scalars.lo, self.scalars.hi)
    }

    /// The scalar value a scalar class stands for.
    pub fn class_value(&self, c: u16) -> f64 {
        self.scalars.values[c as usize]
    }
    /// Uncorrected opacity of a composite class.
    pub fn class_alpha(&self, c: u16) -> f64 {
        self.alpha[c as usize]
    }

    /// The per-view table for `mode` and a sample distance of `ratio` unit distances.
    #[doc(hidden)]
    pub fn view_table(&self, mode: Mode, ratio: f64) -> ViewTable {
        ViewTable {
            entries: self.view_tables(mode, &[ratio]),
        }
    }

    /// [`Self::view_table`]'s entries for each of `ratios`, one table after another (each as
    /// long as one table): each class's (or opacity level's) logarithm taken once for all of
    /// them.
    pub fn view_tables(&self, mode: Mode, ratios: &[f64]) -> Vec<[f32; 4]> {
        if mode.is_intensity() {
            // The value itself, whatever the distance.
            let mut one: Vec<[f32; 4]> = self
                .scalars
                .values
                .iter()
                .map(|&v| [v as f32, 1.0, 0.0, 0.0])
                .collect();
            one[0] = [0.0; 4];
            return ratios.iter().flat_map(|_| one.iter().copied()).collect();
        }
        let len = self.max_class as usize + 1;
        let mut entries = vec![[0.0f32; 4]; len * ratios.len()];
        if self.two_d {
            // 2D classes: the corrected opacity depends on the opacity level only; each level
            // a class uses is corrected once per ratio.
            let level = |c: u16| (c as usize - 1) % ALPHA_LEVELS + 1;
            let mut corr: Vec<Option<OpacityCorrection>> = vec![None; ALPHA_LEVELS + 1];
            for &c in &self.used {
                let aq = level(c);
                corr[aq]
                    .get_or_insert_with(|| OpacityCorrection::new(aq as f64 / ALPHA_LEVELS as f64));
            }
            let mut at = vec![0.0f64; ALPHA_LEVELS + 1];
            for (t, &r) in ratios.iter().enumerate() {
                for (a, c) in at.iter_mut().zip(&corr) {
                    if let Some(c) = c {
                        *a = c.at(r);
                    }
                }
                for &c in &self.used {
                    entries[t * len + c as usize] = premultiply(self.rgb[c as usize], at[level(c)]);
                }
            }
            return entries;
        }
        for &c in &self.used {
            let corr = OpacityCorrection::new(self.alpha[c as usize]);
            for (t, &r) in ratios.iter().enumerate() {
                entries[t * len + c as usize] = premultiply(self.rgb[c as usize], corr.at(r));
            }
        }
        entries
    }

    /// The colour the transfer function gives value `v` (for the intensity modes' results).
    pub(crate) fn intensity_color(&self, v: f64) -> [f32; 3] {
        let c = self.tf.color(v);
        [c[0] as f32, c[1] as f32, c[2] as f32]
    }

    /// The slice-ordered, padded copy of the scalar classes for principal axis `axis`
    /// (0 = x, 1 = y, 2 = z), for the intensity modes; built on first use and cached.
    pub(crate) fn axis(&self, axis: usize) -> &AxisVolume {
        self.scalar_axes[axis].get_or_init(|| self.build_axis(axis))
    }

    /// Per composite class, whether it has non-zero opacity (what the run-length encoding
    /// keeps).
    pub(crate) fn opaque_classes(&self) -> Vec<bool> {
        self.alpha.iter().map(|&a| a > 0.0).collect()
    }

    /// What pre-integrated classification reads of the voxels, made on first use: each
    /// scalar class's value (NaN for class 0, empty), each voxel's gradient-ramp factor (x
    /// fastest; empty without a ramp) and the integral tables.
    pub(crate) fn pre_voxels(&self) -> &PreVoxels {
        self.pre.get_or_init(|| {
            let pre = self.preintegration();
            let mut class_values: Vec<f32> =
                self.scalars.values.iter().map(|&v| v as f32).collect();
            class_values[0] = f32::NAN;
            let classes = self.scalar_classes();
            let ramp = if self.tf.gradient_points().is_some() {
                let at = self.value_gradient(&class_values, classes);
                (0..classes.len())
                    .into_par_iter()
                    .map(|i| {
                        let g = at(i);
                        let m = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt() as f64;
                        self.tf.gradient_factor(m) as f32
                    })
                    .collect()
            } else {
                Vec::new()
            };
            PreVoxels {
                class_values,
                ramp,
                pre,
            }
        })
    }

    /// [`PreAxis`] for principal axis `axis`, built on first use.
    pub(crate) fn pre_axis(&self, axis: usize) -> &PreAxis {
        self.pre_axes[axis].get_or_init(|| {
            let normals = if self.opts.shading {
                self.permute(axis, self.dense_voxels(Mode::Composite).normals, 0)
            } else {
                Vec::new()
            };
            let ramp = &self.pre_voxels().ramp;
            let ramp = if ramp.is_empty() {
                Vec::new()
            } else {
                self.permute(axis, ramp, 0.0)
            };
            PreAxis { normals, ramp }
        })
    }

    /// Every voxel's gradient (x fastest) for normals per sample: the central differences the
    /// voxels' own normals take (zero on the volume's outer layer and where a value is
    /// padding), smoothed by ¼ ½ ¼ along each axis, quantised ([`Gradient`]); made on first
    /// use. The smoothing is the derivative of a smoother reconstruction than the trilinear
    /// one: it takes out differences that alternate from voxel to voxel, which on a CT's
    /// slices shade a surface in bands one slice apart.
    pub(crate) fn gradients(&self) -> &[Gradient] {
        self.gradients.get_or_init(|| {
            let dims = self.dims;
            let classes = self.scalar_classes();
            let at = self.value_gradient(&self.pre_voxels().class_values, classes);
            let mut g: Vec<[f32; 3]> = (0..classes.len()).into_par_iter().map(at).collect();
            let stride = [1, dims[0], dims[0] * dims[1]];
            for (axis, &s) in stride.iter().enumerate() {
                g = (0..g.len())
                    .into_par_iter()
                    .map(|i| {
                        let c = (i / s) % dims[axis];
                        if c == 0 || c + 1 >= dims[axis] {
                            return g[i];
                        }
                        let (a, b, d) = (g[i - s], g[i], g[i + s]);
                        std::array::from_fn(|k| 0.25 * a[k] + 0.5 * b[k] + 0.25 * d[k])
                    })
                    .collect();
            }
            let top = g
                .par_iter()
                .map(|g| g[0].abs().max(g[1].abs()).max(g[2].abs()))
                .reduce(|| 0.0f32, f32::max);
            let q = if top.is_finite() && top > 0.0 {
                32767.0 / top
            } else {
                0.0
            };
            g.par_iter()
                .map(|g| g.map(|c| (c * q).round() as i16))
                .collect()
        })
    }

    /// The gradient of voxel `i` (x fastest) from the values of its scalar classes
    /// (`class_values`, NaN for padding, which counts as 0), as [`crate::shading::gradient_at`]
    /// takes it: the gradient-opacity ramp's and the normals per sample's.
    fn value_gradient<'a>(
        &self,
        class_values: &'a [f32],
        classes: &'a [u16],
    ) -> impl Fn(usize) -> [f32; 3] + Sync + 'a {
        let (dims, scale) = (self.dims, crate::shading::gradient_scale(self.spacing));
        let value = move |i: usize| {
            let v = class_values[classes[i] as usize];
            if v.is_nan() {
                0.0
            } else {
                v
            }
        };
        move |i: usize| {
            let (x, y, z) = (
                i % dims[0],
                (i / dims[0]) % dims[1],
                i / (dims[0] * dims[1]),
            );
            crate::shading::gradient_at(dims, scale, &value, x, y, z)
        }
    }

    /// [`ClassifiedVolume::gradients`] in the slice order and padding of
    /// [`ClassifiedVolume::axis`] for principal axis `axis`, made on first use.
    pub(crate) fn gradient_axis(&self, axis: usize) -> &[Gradient] {
        self.gradient_axes[axis].get_or_init(|| self.permute(axis, self.gradients(), [0; 3]))
    }

    /// Per [`BLOCK`]³ block (x fastest), false only where every voxel is transparent.
    pub(crate) fn occupied_blocks(&self) -> &[bool] {
        &self.occupied
    }

    /// What composite mode's run-length encoding along rows in direction `along` (0 = x)
    /// holds: `(voxels, spans)`, the non-transparent voxels and their runs along the rows.
    /// One pass over the occupied blocks, reading each voxel's class: what the encoding's
    /// size follows, counted before it is built.
    pub fn composite_runs(&self, along: usize) -> (u64, u64) {
        use rayon::prelude::*;
        let d = self.dims;
        let nb = d.map(|n| n.div_ceil(BLOCK));
        let voxels = self.voxels(Mode::Composite);
        let opaque = self.opaque_classes();
        let visible = |p: [usize; 3]| {
            let c = voxels.class(p[0], p[1], p[2]) as usize;
            opaque.get(c).copied().unwrap_or(false)
        };
        let (o1, o2) = ((along + 1) % 3, (along + 2) % 3);
        self.occupied
            .par_iter()
            .enumerate()
            .filter(|(_, o)| **o)
            .map(|(i, _)| {
                let b = [i % nb[0], (i / nb[0]) % nb[1], i / (nb[0] * nb[1])];
                let lo = b.map(|x| x * BLOCK);
                let hi: [usize; 3] = std::array::from_fn(|c| (lo[c] + BLOCK).min(d[c]));
                let (mut n, mut starts) = (0u64, 0u64);
                for u in lo[o1]..hi[o1] {
                    for w in lo[o2]..hi[o2] {
                        let mut p = [0usize; 3];
                        (p[o1], p[o2]) = (u, w);
                        // The voxel before the block along the row starts a run or not.
                        let mut prev = lo[along] > 0 && {
                            p[along] = lo[along] - 1;
                            visible(p)
                        };
                        for a in lo[along]..hi[along] {
                            p[along] = a;
                            let v = visible(p);
                            n += u64::from(v);
                            starts += u64::from(v && !prev);
                            prev = v;
                        }
                    }
                }
                (n, starts)
            })
            .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
    }

    /// True when every class present has a grey colour (r = g = b), so that a grey light and
    /// material give a grey image and one colour channel suffices.
    pub fn is_grey(&self) -> bool {
        self.used.iter().all(|&c| {
            let [r, g, b] = self.rgb[c as usize];
            r == g && g == b
        })
    }

    /// Bytes held by the classified volume, including the axis copies built so far (not the
    /// samples it shares with the volume).
    pub fn memory_bytes(&self) -> usize {
        let axes: usize = self
            .scalar_axes
            .iter()
            .filter_map(|a| a.get())
            .map(|a| a.class.len() * 2)
            .sum();
        let dense = self.dense.get().map_or(0, |[c, n]| 2 * (c.len() + n.len()));
        let gradients: usize = std::iter::once(&self.gradients)
            .chain(&self.gradient_axes)
            .filter_map(|g| g.get())
            .map(|g| g.len() * std::mem::size_of::<Gradient>())
            .sum();
        axes + self.scalars.classes.get().map_or(0, |s| s.len() * 2)
            + self.store.bytes()
            + dense
            + gradients
    }

    fn build_axis(&self, axis: usize) -> AxisVolume {
        let (ci, cj) = ((axis + 1) % 3, (axis + 2) % 3);
        let n = [self.dims[ci], self.dims[cj], self.dims[axis]];
        let row = n[0] + 2;
        AxisVolume {
            n,
            row,
            slice: row * (n[1] + 2),
            class: self.permute(axis, self.scalar_classes(), 0),
        }
    }

    /// `src` (one value per voxel, x fastest) in the slice order of principal axis `axis`,
    /// each slice padded by `pad` (the layout of [`AxisVolume::class`]).
    fn permute<T: Copy + Send + Sync>(&self, axis: usize, src: &[T], pad: T) -> Vec<T> {
        let (ci, cj) = ((axis + 1) % 3, (axis + 2) % 3);
        let n = [self.dims[ci], self.dims[cj], self.dims[axis]];
        let row = n[0] + 2;
        let slice = row * (n[1] + 2);
        let stride = [1, self.dims[0], self.dims[0] * self.dims[1]];
        let mut data = vec![pad; slice * n[2]];
        data.par_chunks_mut(slice).enumerate().for_each(|(k, out)| {
            for j in 0..n[1] {
                let base = k * stride[axis] + j * stride[cj];
                let o = (j + 1) * row + 1;
                for (i, d) in out[o..o + n[0]].iter_mut().enumerate() {
                    *d = src[base + i * stride[ci]];
                }
            }
        });
        data
    }
}

fn premultiply(c: [f64; 3], a: f64) -> [f32; 4] {
    [
        (c[0] * a) as f32,
        (c[1] * a) as f32,
        (c[2] * a) as f32,
        a as f32,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tables for many ratios at once are, bit for bit, each class's colour times its
    /// opacity corrected one ratio at a time by `correct_opacity` (its opacity level's, for
    /// 2D classes), zero for the classes not in use; 1D and 2D (gradient-opacity) classes.
    #[test]
    fn view_tables_at_once_are_the_tables_one_at_a_time() {
        let n = 10usize;
        let v: Vec<u16> = (0..n * n * n)
            .map(|i| ((i * 37) % 400 + (i / n) % 7 * 11) as u16)
            .collect();
        let vol = Volume::new([n; 3], [1.0; 3], Samples::U16(v.into())).unwrap();
        let ratios = [1.0, 1.0137, 1.25, 3.0, 0.4];
        for gradient in [false, true] {
            let mut tf = TransferFunction::preset(crate::Preset::Grey, 0.0, 400.0);
            if gradient {
                tf = tf
                    .with_gradient_opacity(vec![(0.0, 0.2), (40.0, 1.0)])
                    .unwrap();
            }
            let cv = ClassifiedVolume::new(&vol, &tf, ClassifyOptions::default()).unwrap();
            assert_eq!(cv.two_d, gradient);
            let all = cv.view_tables(Mode::Composite, &ratios);
            let len = all.len() / ratios.len();
            assert_eq!(len, cv.max_class as usize + 1);
            for (t, &r) in ratios.iter().enumerate() {
                let mut one = vec![[0.0f32; 4]; len];
                for &c in &cv.used {
                    let a = if cv.two_d {
                        ((c as usize - 1) % ALPHA_LEVELS + 1) as f64 / ALPHA_LEVELS as f64
                    } else {
                        cv.alpha[c as usize]
                    };
                    let a = crate::transfer::correct_opacity(a, r);
                    one[c as usize] = premultiply(cv.rgb[c as usize], a);
                }
                assert!(one.iter().any(|e| e[3] > 0.0 && e[3] < 1.0));
                for (a, b) in all[t * len..(t + 1) * len].iter().zip(&one) {
                    assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits), "ratio {r}");
                }
            }
        }
    }

    #[test]
    fn the_gradients_for_normals_per_sample_lose_what_alternates_from_slice_to_slice() {
        // The x slope alternates 3, 7, 3, … from slice to slice (as the CT's bone edges move
        // between neighbouring slices); ¼ ½ ¼ along z leaves its mean, 5, on every slice.
        let n = 12;
        let mut v = Vec::new();
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    let odd = z % 2;
                    v.push(100 + 3 * x + 2 * y + 5 * z + odd * 4 * x);
                }
            }
        }
        let vol = Volume::new([n as usize; 3], [1.0; 3], Samples::U16(v.into())).unwrap();
        let tf = TransferFunction::preset(crate::Preset::Grey, 0.0, 400.0);
        let cv = ClassifiedVolume::new(&vol, &tf, ClassifyOptions::default()).unwrap();
        let g = cv.gradients();
        let n = n as usize;
        let mut seen = 0;
        // Two voxels in from the faces, where no zero gradient of the outer layer is mixed in.
        for z in 2..n - 2 {
            for y in 2..n - 2 {
                for x in 2..n - 2 {
                    let [gx, gy, gz] = g[x + n * (y + n * z)].map(f64::from);
                    assert!((gx / gy - 2.5).abs() < 1e-3, "{x} {y} {z}: {gx} {gy} {gz}");
                    assert!((gz / gx - 1.0).abs() < 1e-3, "{x} {y} {z}: {gx} {gy} {gz}");
                    seen += 1;
                }
            }
        }
        assert_eq!(seen, 8 * 8 * 8);
        // The volume's outer layer keeps a zero gradient.
        assert_eq!(g[0], [0; 3]);
    }

    /// Classes and normals with and without the block bounds, and how many blocks the
    /// bounds skip that hold a voxel whose value alone is visible (so that only the gradient
    /// bound can skip them).
    fn with_and_without(vol: &Volume, tf: &TransferFunction, nan: NanPolicy) -> usize {
        let opts = ClassifyOptions {
            nan,
            shading: true,
            max_memory: None,
        };
        let fast = ClassifiedVolume::new(vol, tf, opts).unwrap();
        // Every block classified, none ruled out by its bounds.
        let scalars = Scalars::new(vol, nan).unwrap();
        let plan = build::Plan::new(vol, tf, opts, &scalars);
        let all = vec![true; scalars.blocks.min.len()];
        let slow = build::assemble(vol, plan, scalars, all, &|_| {});
        let (fv, sv) = (fast.voxels(Mode::Composite), slow.voxels(Mode::Composite));
        assert!(fv.classes() == sv.classes());
        assert!(fv.normals() == sv.normals());
        assert!(fv.normals().iter().any(|&n| n != 0));
        assert_eq!(fast.used_classes(), slow.used_classes());
        assert!(!fast.used_classes().is_empty());
        // Occupancy: false only where every voxel is transparent; exact in 2D.
        let d = vol.dims();
        let c = fv.classes();
        let mut occupied = vec![false; fast.occupied.len()];
        let mut visible_value = vec![false; fast.occupied.len()];
        let alpha_lut = |c: u16| {
            if c == 0 {
                0.0
            } else {
                tf.opacity(fast.scalars.values[c as usize])
            }
        };
        for z in 0..d[2] {
            for y in 0..d[1] {
                for x in 0..d[0] {
                    let i = x + d[0] * (y + d[1] * z);
                    let b = fast.scalars.blocks.index(x, y, z);
                    occupied[b] |= c[i] != 0;
                    visible_value[b] |= alpha_lut(fast.scalar_classes()[i]) > tf.min_opacity();
                }
            }
        }
        assert_eq!(fast.occupied, occupied);
        let mut skipped = 0;
        for b in 0..occupied.len() {
            skipped += (visible_value[b] && !occupied[b]) as usize;
        }
        skipped
    }

    /// A memory limit refuses a classification from the blocks that can be visible, before
    /// classifying: the bound it names holds what is kept, and a limit of exactly the bound
    /// classifies.
    #[test]
    fn a_memory_limit_refuses_from_the_visible_blocks_a_bound_on_what_is_kept() {
        let d = [40, 33, 27];
        let v: Vec<u8> = (0..d[0] * d[1] * d[2])
            .map(|i| ((i % d[0]) * 6 + (i / d[0] % d[1]) * 2) as u8)
            .collect();
        let vol = Volume::new(d, [1.0; 3], Samples::U8(v.into())).unwrap();
        for (shading, ramp) in [(true, true), (true, false), (false, true)] {
            let mut tf = TransferFunction::new(
                vec![(0.0, 0.0), (120.0, 0.0), (121.0, 0.8)],
                vec![(0.0, [1.0; 3])],
            )
            .unwrap();
            if ramp {
                tf = tf
                    .with_gradient_opacity(vec![(0.0, 0.0), (1.0, 1.0)])
                    .unwrap();
            }
            let opts = |max_memory| ClassifyOptions {
                nan: NanPolicy::Error,
                shading,
                max_memory,
            };
            let need = match ClassifiedVolume::new(&vol, &tf, opts(Some(0))) {
                Err(crate::Error::TooLarge {
                    what,
                    need,
                    limit: 0,
                }) => {
                    assert!(
                        what.contains("classified volume") && what.contains("blocks"),
                        "{what}"
                    );
                    need
                }
                Err(e) => panic!("{e}"),
                Ok(_) => panic!("a limit of 0 classified"),
            };
            let cv = ClassifiedVolume::new(&vol, &tf, opts(Some(need))).unwrap();
            let free = ClassifiedVolume::new(&vol, &tf, opts(None)).unwrap();
            assert!(cv.store.bytes() as u64 <= need && cv.store.bytes() > 0);
            assert!(cv.voxels(Mode::Composite).classes() == free.voxels(Mode::Composite).classes());
            assert!(ClassifiedVolume::new(&vol, &tf, opts(Some(need - 1))).is_err());
            // Fewer visible blocks, a smaller bound.
            let tf2 = TransferFunction::new(
                vec![(0.0, 0.0), (250.0, 0.0), (251.0, 0.8)],
                vec![(0.0, [1.0; 3])],
            )
            .unwrap();
            let less = match ClassifiedVolume::new(&vol, &tf2, opts(Some(0))) {
                Err(crate::Error::TooLarge { need, .. }) => need,
                Ok(_) => 0,
                Err(e) => panic!("{e}"),
            };
            assert!(less < need, "{less} < {need}");
        }
    }

    #[test]
    fn the_block_bounds_skip_only_transparent_blocks() {
        // Flat plateaus (skipped by the gradient bound) meeting in a step at a block face
        // (x = 15 | 16: voxel 15's gradient, 7, reads a value outside its own block) and a
        // noisy band, on an anisotropic grid; the ramp lets gradients above 6 through, and
        // the bound at the step, 0.5 · 20 · |(0.7, 1, 0.28)| = 12.5, is not twice that.
        let d = [37, 29, 21];
        let mut v = Vec::new();
        for z in 0..d[2] {
            for y in 0..d[1] {
                for x in 0..d[0] {
                    let plateau = if x < 16 { 40.0 } else { 60.0 };
                    let noise = if (8..12).contains(&y) {
                        ((x * 7 + y * 13 + z * 5) % 11) as f32
                    } else {
                        0.0
                    };
                    v.push(plateau + noise + (z / 10) as f32 * 3.0);
                }
            }
        }
        let tf = TransferFunction::new(vec![(0.0, 0.0), (30.0, 1.0)], vec![(0.0, [1.0; 3])])
            .unwrap()
            .with_gradient_opacity(vec![(0.0, 0.0), (6.0, 0.0), (6.0, 0.5), (40.0, 1.0)])
            .unwrap()
            .with_min_opacity(0.01)
            .unwrap();
        let u8s = Volume::new(
            d,
            [1.0, 0.7, 2.5],
            Samples::U8(v.iter().map(|&x| x as u8).collect()),
        )
        .unwrap();
        assert!(with_and_without(&u8s, &tf, NanPolicy::Error) > 0);
        // Floats (quantised classes) with NaN voxels treated as empty.
        let mut f = v.clone();
        f[5 + d[0] * (20 + d[1] * 3)] = f32::NAN;
        f[30 + d[0] * (2 + d[1] * 17)] = f32::INFINITY;
        // One huge value: classes 15 apart, so that the bound must allow for quantisation.
        f[36 + d[0] * (28 + d[1] * 20)] = 1e6;
        let floats = Volume::new(d, [1.0, 0.7, 2.5], Samples::F32(f.into())).unwrap();
        assert!(with_and_without(&floats, &tf, NanPolicy::Transparent) > 0);
        assert!(with_and_without(&floats, &tf, NanPolicy::Zero) > 0);
        // A diagonal step 40 -> 60 (the plane x + y + z = 47.5) on an isotropic grid: next to
        // it |∇f| = 10·√3, exactly the bound from the true range, 20. One huge value makes
        // classes 16 apart, so that the two sides' classes are one class, 16, apart: without
        // allowing for quantisation the bound (13.9) would skip voxels the ramp, open above
        // 16, lets through.
        let mut f: Vec<f32> = (0..d[0] * d[1] * d[2])
            .map(|i| {
                let (x, y, z) = (i % d[0], (i / d[0]) % d[1], i / (d[0] * d[1]));
                if x + y + z >= 48 {
                    60.0
                } else {
                    40.0
                }
            })
            .collect();
        f[0] = 40.0 + 16.0 * 65_534.0;
        let tf = TransferFunction::new(vec![(0.0, 0.0), (30.0, 1.0)], vec![(0.0, [1.0; 3])])
            .unwrap()
            .with_gradient_opacity(vec![(0.0, 0.0), (16.0, 0.0), (16.0, 0.5), (40.0, 1.0)])
            .unwrap();
        let diagonal = Volume::new(d, [1.0; 3], Samples::F32(f.into())).unwrap();
        with_and_without(&diagonal, &tf, NanPolicy::Error);
    }
}
