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

use std::sync::{Arc, OnceLock};

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::shading::{gradient_at, gradient_scale, normal_index};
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

/// Options for classification.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ClassifyOptions {
    /// Handling of non-finite float voxels.
    pub nan: NanPolicy,
    /// Compute a normal per voxel, so that views can be shaded.
    pub shading: bool,
}

impl From<NanPolicy> for ClassifyOptions {
    fn from(nan: NanPolicy) -> Self {
        ClassifyOptions {
            nan,
            shading: false,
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
    map: ScalarMap,
    scalar: OnceLock<Vec<u16>>,
    /// Scalar value of each scalar class (class 0, empty, has the value `lo`).
    values: Vec<f64>,
    lo: f64,
    hi: f64,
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
    blocks: Blocks,
    /// Per block of `blocks`, false when every voxel is transparent (for the RLE).
    occupied: Vec<bool>,
}

/// Scalar class indices permuted so that axis `k` is the slice axis, with a one-voxel empty
/// border around each slice (so a bilinear footprint never leaves the array): the dense
/// slices the intensity modes composite (they have no transparency to skip and are never
/// shaded).
pub struct AxisVolume {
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
pub struct ViewTable {
    /// One entry per class.
    pub entries: Vec<[f32; 4]>,
}

const MAX_CLASSES: usize = 65_535;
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
        Self::build(vol, tf, opts, progress, None, true)
    }

    /// Classifies the same volume again for a new transfer function, reusing what does not
    /// depend on it (the scalar classes, the value range, the per-block value ranges) and
    /// visiting only the 8³ blocks that can be non-transparent under `tf`. The samples are
    /// the ones kept from the volume it was classified from.
    pub fn reclassify(&mut self, tf: &TransferFunction) -> Result<()> {
        let kept = Volume::from_shared(self.dims, self.spacing, Arc::clone(&self.samples));
        let reuse = Reuse {
            map: std::mem::take(&mut self.map),
            scalar: std::mem::take(&mut self.scalar),
            values: std::mem::take(&mut self.values),
            lo: self.lo,
            hi: self.hi,
            blocks: std::mem::take(&mut self.blocks),
        };
        *self = Self::build(&kept, tf, self.opts, &|_| {}, Some(reuse), true)?;
        Ok(())
    }

    fn build(
        vol: &Volume,
        tf: &TransferFunction,
        opts: ClassifyOptions,
        progress: &(dyn Fn(f64) + Sync),
        reuse: Option<Reuse>,
        skip_blocks: bool,
    ) -> Result<Self> {
        let nan = opts.nan;
        let samples = vol.samples();
        let dims = vol.dims();
        let slice = dims[0] * dims[1];
        let (map, scalar, values, lo, hi, blocks) = match reuse {
            Some(r) => (r.map, r.scalar, r.values, r.lo, r.hi, r.blocks),
            None => scalar_classes(vol, nan)?,
        };
        let k = values.len() - 1;
        let scalar_alpha = |c: u16| -> f64 {
            if c == 0 {
                0.0
            } else {
                tf.opacity(values[c as usize])
            }
        };
        // Finite sample values for gradients (non-finite as 0, or as `lo` when transparent).
        let sub = if nan == NanPolicy::Zero {
            0.0
        } else {
            lo as f32
        };
        let value = |i: usize| -> f32 {
            // One match per call on the sample type; the u8 case (the common one) first.
            let v = match samples {
                Samples::U8(s) => return s[i] as f32,
                Samples::U16(s) => return s[i] as f32,
                Samples::I16(s) => return s[i] as f32,
                Samples::F32(s) => s[i],
            };
            if v.is_finite() {
                v
            } else {
                sub
            }
        };
        let gscale = gradient_scale(vol.spacing());
        let two_d = tf.gradient_points().is_some();
        let min = tf.min_opacity();
        let alpha_lut: Vec<f64> = (0..values.len()).map(|c| scalar_alpha(c as u16)).collect();
        // 2D classes quantise colour to COLOR_LEVELS bins of the scalar range; bins of the
        // same colour share one level, so a constant colour needs only ALPHA_LEVELS classes.
        let bins = COLOR_LEVELS.min(k);
        let bin_color: Vec<[f64; 3]> = (0..bins)
            .map(|b| {
                tf.color(if k <= COLOR_LEVELS {
                    values[b + 1]
                } else {
                    lo + (b as f64 + 0.5) / COLOR_LEVELS as f64 * (hi - lo)
                })
            })
            .collect();
        let mut level_colors: Vec<[f64; 3]> = Vec::new();
        let bin_level: Vec<usize> = bin_color
            .iter()
            .map(|c| match level_colors.iter().position(|l| l == c) {
                Some(i) => i,
                None => {
                    level_colors.push(*c);
                    level_colors.len() - 1
                }
            })
            .collect();
        // Each scalar class's colour level, looked up per voxel.
        // (At most COLOR_LEVELS levels: u16 keeps the table small for float volumes' classes.)
        let level_of: Vec<u16> = (0..values.len())
            .map(|c| {
                (if c == 0 {
                    0
                } else if k <= COLOR_LEVELS {
                    bin_level[c - 1]
                } else {
                    bin_level[(c - 1) * COLOR_LEVELS / k]
                }) as u16
            })
            .collect();
        let color_level = |c: u16| -> usize { level_of[c as usize] as usize };
        // The gradient ramp's end points as (squared magnitude, factor); NaN never compares.
        let (ramp_lo, ramp_hi) = match tf.gradient_points() {
            Some(p) if !p.is_empty() => {
                // Exactly what the ramp gives up to the end of its leading run of points of
                // one (clamped) value, and past the start of its trailing run: e.g. a ramp
                // closed up to 5 rejects those voxels without a square root.
                let f = |i: usize| p[i].1.clamp(0.0, 1.0);
                let (mut a, mut b) = (0, p.len() - 1);
                while a + 1 < p.len() && f(a + 1) == f(0) {
                    a += 1;
                }
                while b > 0 && f(b - 1) == f(p.len() - 1) {
                    b -= 1;
                }
                let sq = |x: f64| if x >= 0.0 { x * x } else { -1.0 };
                ((sq(p[a].0), f(0)), (sq(p[b].0), f(p.len() - 1)))
            }
            _ => ((f64::NAN, 1.0), (f64::NAN, 1.0)),
        };
        // Blocks that can hold a visible voxel: the largest opacity their classes reach times,
        // in 2D, the largest gradient factor their values allow. Every voxel a block's central
        // differences read lies in the block grown by one voxel, whose value range R bounds
        // |∇f| by R·|scale|/2 (voxels on the volume's faces get a zero gradient).
        let gnorm = gscale
            .iter()
            .map(|&s| s as f64 * s as f64)
            .sum::<f64>()
            .sqrt();
        // Quantised float classes stand for values within half a step of their own.
        let slack = if matches!(samples, Samples::F32(_)) && k > 1 {
            values[2] - values[1]
        } else {
            0.0
        };
        let mut active = blocks.active(&alpha_lut, min, |a, b| {
            if !two_d {
                return 1.0;
            }
            let r = values[b as usize] - values[a as usize] + slack;
            let g = 0.5 * r * gnorm;
            // Allowing for the f32 arithmetic of the gradients (values and their differences
            // rounded to f32).
            let tol = 1e-6 * g + 2.5e-7 * lo.abs().max(hi.abs()) * gnorm + 1e-9;
            tf.max_gradient_factor(g + tol)
        });
        if !skip_blocks {
            active.fill(true); // (tests: the same classes without the block bounds)
        }
        // The ramp is 0 up to ramp_lo: a voxel there is empty (a = base · 0 ≤ min).
        let closed_below = two_d && ramp_lo.1 == 0.0 && min >= 0.0;
        let nb = blocks.nb;
        let plane = nb[0] * nb[1];
        // Composite classes: colour levels × opacity levels, and the empty class.
        let classes_2d = 1 + level_colors.len() * ALPHA_LEVELS;
        // Per slab of BLOCK slices: which of its blocks hold a non-transparent voxel, (2D)
        // which classes occur, and the 2D classes and normals of the blocks that do, BLOCK³
        // values a block (x fastest) in block order.
        struct SlabOut {
            occupied: Vec<bool>,
            present: Vec<bool>,
            slot: Vec<u32>,
            class: Vec<u16>,
            normal: Vec<u16>,
        }
        let done = std::sync::atomic::AtomicUsize::new(0);
        let st = [1, dims[0], slice];
        const B3: usize = BLOCK * BLOCK * BLOCK;
        let work = |bz: usize| -> SlabOut {
            let mut out = SlabOut {
                occupied: vec![false; plane],
                present: vec![false; if two_d { classes_2d } else { 0 }],
                slot: vec![NONE; plane],
                class: Vec::new(),
                normal: Vec::new(),
            };
            // One block's classes and normals while it is classified.
            let (mut comp, mut norm) = ([0u16; B3], [0u16; B3]);
            let mut stored = 0u32;
            let (z0, z1) = (bz * BLOCK, ((bz + 1) * BLOCK).min(dims[2]));
            for by in 0..nb[1] {
                for bx in 0..nb[0] {
                    let b = bx + nb[0] * by;
                    if !active[bz * plane + b] {
                        continue;
                    }
                    let (x0, x1) = (bx * BLOCK, ((bx + 1) * BLOCK).min(dims[0]));
                    let (y0, y1) = (by * BLOCK, ((by + 1) * BLOCK).min(dims[1]));
                    // Central differences of the block read only voxels inside the volume.
                    let interior =
                        x0 > 0 && y0 > 0 && z0 > 0 && x1 < dims[0] && y1 < dims[1] && z1 < dims[2];
                    let mut any = false;
                    for z in z0..z1 {
                        for y in y0..y1 {
                            let row = z * slice + y * dims[0];
                            let local = BLOCK * (y - y0) + BLOCK * BLOCK * (z - z0);
                            // Integer samples in an interior block: the row's central
                            // differences at once, straight from the samples (the common
                            // case: vectorised, without the per-sample type dispatch).
                            let grads = match samples {
                                Samples::U8(s) if interior => {
                                    Some(row_gradients(s, row + x0, st, gscale))
                                }
                                Samples::U16(s) if interior => {
                                    Some(row_gradients(s, row + x0, st, gscale))
                                }
                                Samples::I16(s) if interior => {
                                    Some(row_gradients(s, row + x0, st, gscale))
                                }
                                _ => None,
                            };
                            // Their squared magnitudes (2D), as each voxel's below computes
                            // them; a row whose every one lies in a closed leading end of the
                            // ramp (factor 0) is empty, whatever its values.
                            let g2row: Option<[f32; BLOCK]> = match &grads {
                                Some(r) if two_d => Some(std::array::from_fn(|q| {
                                    r[0][q] * r[0][q] + r[1][q] * r[1][q] + r[2][q] * r[2][q]
                                })),
                                _ => None,
                            };
                            if let (true, Some(g2)) = (closed_below, &g2row) {
                                if g2.iter().all(|&v| v as f64 <= ramp_lo.0) {
                                    continue;
                                }
                            }
                            // The row's scalar classes, straight from the samples.
                            let w = (x1 - x0).min(BLOCK);
                            let mut row_classes = [0u16; BLOCK];
                            map.row(samples, row + x0, &mut row_classes[..w]);
                            for q in 0..w {
                                let x = x0 + q;
                                let sc = row_classes[q];
                                let base = alpha_lut[sc as usize];
                                // The gradient factor is at most 1, so a voxel whose value
                                // alone is at or under the minimum opacity stays empty in 2D.
                                if base <= min || sc == 0 {
                                    continue; // empty: no normal needed
                                }
                                let l = local + q;
                                let g = match &grads {
                                    Some(r) => [r[0][q], r[1][q], r[2][q]],
                                    None => gradient_at(dims, gscale, &value, x, y, z),
                                };
                                if two_d {
                                    let g2 = match &g2row {
                                        Some(g2) => g2[q],
                                        None => g[0] * g[0] + g[1] * g[1] + g[2] * g[2],
                                    } as f64;
                                    // In the ramp's constant ends, the factor without the
                                    // square root and the segment search.
                                    let factor = if g2 <= ramp_lo.0 {
                                        ramp_lo.1
                                    } else if g2 > ramp_hi.0 {
                                        ramp_hi.1
                                    } else {
                                        tf.gradient_factor(g2.sqrt())
                                    };
                                    let a = base * factor;
                                    if a <= min {
                                        continue;
                                    }
                                    // a ∈ (min, 1]: round half up by truncation.
                                    let aq = ((a * ALPHA_LEVELS as f64 + 0.5) as i32)
                                        .clamp(1, ALPHA_LEVELS as i32)
                                        as usize;
                                    let c = 1 + color_level(sc) * ALPHA_LEVELS + aq - 1;
                                    comp[l] = c as u16;
                                    out.present[c] = true;
                                }
                                any = true;
                                if opts.shading {
                                    norm[l] = normal_index(g);
                                }
                            }
                        }
                    }
                    out.occupied[b] = any;
                    if any {
                        out.slot[b] = stored;
                        stored += 1;
                        // (Only a stored block wrote: the buffers are zero again for the next.)
                        if two_d {
                            out.class.extend_from_slice(&comp);
                            comp.fill(0);
                        }
                        if opts.shading {
                            out.normal.extend_from_slice(&norm);
                            norm.fill(0);
                        }
                    }
                }
            }
            let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress(d as f64 / nb[2] as f64);
            out
        };
        let slabs: Vec<SlabOut> = if two_d || opts.shading {
            (0..nb[2]).into_par_iter().map(work).collect()
        } else {
            progress(1.0);
            Vec::new()
        };
        let occupied: Vec<bool> = if two_d || opts.shading {
            slabs
                .iter()
                .flat_map(|s| s.occupied.iter().copied())
                .collect()
        } else {
            active // no gradients: a block is occupied when its classes can be visible
        };
        // Per-class opacity and colour of the composite classes.
        let (alpha, rgb): (Vec<f64>, Vec<[f64; 3]>) = if two_d {
            let mut alpha = vec![0.0];
            let mut rgb = vec![[0.0; 3]];
            for &c in &level_colors {
                for aq in 1..=ALPHA_LEVELS {
                    alpha.push(aq as f64 / ALPHA_LEVELS as f64);
                    rgb.push(c);
                }
            }
            (alpha, rgb)
        } else {
            let alpha = alpha_lut
                .iter()
                .map(|&a| if a <= min { 0.0 } else { a })
                .collect();
            let rgb = values
                .iter()
                .enumerate()
                .map(|(c, &v)| if c == 0 { [0.0; 3] } else { tf.color(v) })
                .collect();
            (alpha, rgb)
        };
        let present = if two_d {
            debug_assert_eq!(alpha.len(), classes_2d);
            let mut seen = vec![false; alpha.len()];
            for sl in &slabs {
                seen.iter_mut().zip(&sl.present).for_each(|(x, y)| *x |= y);
            }
            seen
        } else {
            // (1D: the composite classes are the scalar ones, which its RLE reads anyway.)
            scalar
                .get_or_init(|| map.all(samples))
                .par_chunks(1 << 16)
                .fold(
                    || vec![false; alpha.len()],
                    |mut seen, chunk| {
                        for &c in chunk {
                            seen[c as usize] = true;
                        }
                        seen
                    },
                )
                .reduce(
                    || vec![false; alpha.len()],
                    |mut a, b| {
                        a.iter_mut().zip(b).for_each(|(x, y)| *x |= y);
                        a
                    },
                )
        };
        let max_class = (0..alpha.len()).rev().find(|&c| present[c]).unwrap_or(0) as u16;
        let used = (1..alpha.len())
            .filter(|&c| present[c] && alpha[c] > 0.0)
            .map(|c| c as u16)
            .collect();
        let mut store = BlockStore {
            slot: Vec::with_capacity(if slabs.is_empty() { 0 } else { plane * nb[2] }),
            class: Vec::with_capacity(slabs.len()),
            normal: Vec::with_capacity(slabs.len()),
        };
        for sl in slabs {
            store.slot.extend(sl.slot);
            store.class.push(sl.class);
            store.normal.push(sl.normal);
        }
        Ok(ClassifiedVolume {
            dims,
            spacing: vol.spacing(),
            samples: vol.shared_samples(),
            map,
            scalar,
            values,
            lo,
            hi,
            two_d,
            store,
            dense: OnceLock::new(),
            alpha,
            rgb,
            used,
            max_class,
            tf: tf.clone(),
            scalar_axes: Default::default(),
            opts,
            blocks,
            occupied,
        })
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
        (self.lo, self.hi)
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
        self.scalar.get_or_init(|| self.map.all(&self.samples))
    }
    /// Each voxel's class for `mode` and its normal index (0 without shading).
    pub fn voxels(&self, mode: Mode) -> Voxels<'_> {
        Voxels {
            dims: self.dims,
            nb: self.blocks.nb,
            dense: (!self.two_d || mode.is_intensity()).then(|| self.scalar_classes()),
            store: &self.store,
            shaded: self.opts.shading,
        }
    }

    /// Every voxel's class for `mode` and, with shading, its normal index, as dense arrays
    /// (x fastest) made and kept on first use, 2 bytes a voxel each: quicker to read voxel
    /// by voxel than [`ClassifiedVolume::voxels`] (the ray caster reads them).
    pub fn dense_voxels(&self, mode: Mode) -> DenseVoxels<'_> {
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

    /// The scalar value a scalar class stands for.
    pub fn class_value(&self, c: u16) -> f64 {
        self.values[c as usize]
    }
    /// Uncorrected opacity of a composite class.
    pub fn class_alpha(&self, c: u16) -> f64 {
        self.alpha[c as usize]
    }

    /// The per-view table for `mode` and a sample distance of `ratio` unit distances.
    pub fn view_table(&self, mode: Mode, ratio: f64) -> ViewTable {
        if mode.is_intensity() {
            let mut entries: Vec<[f32; 4]> = self
                .values
                .iter()
                .map(|&v| [v as f32, 1.0, 0.0, 0.0])
                .collect();
            entries[0] = [0.0; 4];
            return ViewTable { entries };
        }
        let len = self.max_class as usize + 1;
        let mut entries = vec![[0.0f32; 4]; len];
        if self.two_d {
            // 2D classes: the corrected opacity depends on the opacity level only.
            let corr: Vec<f64> = (0..=ALPHA_LEVELS)
                .map(|aq| correct_opacity(aq as f64 / ALPHA_LEVELS as f64, ratio))
                .collect();
            for &c in &self.used {
                let aq = (c as usize - 1) % ALPHA_LEVELS + 1;
                entries[c as usize] = premultiply(self.rgb[c as usize], corr[aq]);
            }
        } else {
            for &c in &self.used {
                let a = correct_opacity(self.alpha[c as usize], ratio);
                entries[c as usize] = premultiply(self.rgb[c as usize], a);
            }
        }
        ViewTable { entries }
    }

    /// The colour the transfer function gives value `v` (for the intensity modes' results).
    pub fn intensity_color(&self, v: f64) -> [f32; 3] {
        let c = self.tf.color(v);
        [c[0] as f32, c[1] as f32, c[2] as f32]
    }

    /// The slice-ordered, padded copy of the scalar classes for principal axis `axis`
    /// (0 = x, 1 = y, 2 = z), for the intensity modes; built on first use and cached.
    pub fn axis(&self, axis: usize) -> &AxisVolume {
        self.scalar_axes[axis].get_or_init(|| self.build_axis(axis))
    }

    /// Per composite class, whether it has non-zero opacity (what the run-length encoding
    /// keeps).
    pub(crate) fn opaque_classes(&self) -> Vec<bool> {
        self.alpha.iter().map(|&a| a > 0.0).collect()
    }

    /// Per [`BLOCK`]³ block (x fastest), false only where every voxel is transparent.
    pub(crate) fn occupied_blocks(&self) -> &[bool] {
        &self.occupied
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
        axes + self.scalar.get().map_or(0, |s| s.len() * 2) + self.store.bytes() + dense
    }

    fn build_axis(&self, axis: usize) -> AxisVolume {
        let (ci, cj) = ((axis + 1) % 3, (axis + 2) % 3);
        let n = [self.dims[ci], self.dims[cj], self.dims[axis]];
        let row = n[0] + 2;
        let slice = row * (n[1] + 2);
        let stride = [1, self.dims[0], self.dims[0] * self.dims[1]];
        let copy = |src: &[u16]| {
            let mut data = vec![0u16; slice * n[2]];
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
        };
        AxisVolume {
            n,
            row,
            slice,
            class: copy(self.scalar_classes()),
        }
    }
}

/// What reclassification keeps from a previous classification.
struct Reuse {
    map: ScalarMap,
    scalar: OnceLock<Vec<u16>>,
    values: Vec<f64>,
    lo: f64,
    hi: f64,
    blocks: Blocks,
}

/// The map from samples to scalar classes, the value of each class (class 0, empty, first),
/// the finite value range, and the blocks' class ranges (float volumes' scalar classes are
/// made here, for their block ranges; integer volumes' are left to first use).
#[allow(clippy::type_complexity)]
fn scalar_classes(
    vol: &Volume,
    nan: NanPolicy,
) -> Result<(ScalarMap, OnceLock<Vec<u16>>, Vec<f64>, f64, f64, Blocks)> {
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
    let blocks = match vol.samples() {
        Samples::U8(v) => Blocks::new(v, dims, |x| lut[x as usize]),
        Samples::U16(v) => Blocks::new(v, dims, |x| lut[x as usize]),
        Samples::I16(v) => Blocks::new(v, dims, |x| lut[i16_slot(x)]),
        Samples::F32(_) => Blocks::new(scalar.get_or_init(|| map.all(vol.samples())), dims, |c| c),
    };
    Ok((map, scalar, values, lo, hi, blocks))
}

/// Sample value → scalar class: one class per value of an integer range of at most
/// [`MAX_CLASSES`] values, else [`MAX_CLASSES`] equal bins of the finite range.
#[derive(Default)]
struct ScalarMap {
    /// Integer samples: the class of every value of the type (i16 offset by 32 768).
    lut: Vec<u16>,
    lo: f64,
    scale: f64,
    k: usize,
    nan: NanPolicy,
}

impl ScalarMap {
    fn quant(&self, v: f64) -> u16 {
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
    fn row(&self, s: &Samples, start: usize, out: &mut [u16]) {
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
    fn all(&self, s: &Samples) -> Vec<u16> {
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
fn i16_slot(x: i16) -> usize {
    (x as i32 - i16::MIN as i32) as usize
}

/// No stored block (see [`BlockStore`]).
const NONE: u32 = u32::MAX;

/// The 2D composite classes and the normal indices of the blocks that hold a non-transparent
/// voxel, [`BLOCK`]³ values a block (x fastest; a partial block's missing voxels are 0), slab
/// by slab of blocks; every voxel of any other block has class and normal 0.
#[derive(Default)]
struct BlockStore {
    /// Per block: its index among its slab's stored blocks, or [`NONE`] (empty when nothing
    /// is stored: 1D classification without shading).
    slot: Vec<u32>,
    /// Per slab: the classes of its stored blocks (empty in 1D).
    class: Vec<Vec<u16>>,
    /// Per slab: the normals of its stored blocks (empty without shading).
    normal: Vec<Vec<u16>>,
}

impl BlockStore {
    fn bytes(&self) -> usize {
        self.slot.len() * 4
            + 2 * self
                .class
                .iter()
                .chain(&self.normal)
                .map(Vec::len)
                .sum::<usize>()
    }
}

/// Every voxel's class for one mode and normal index, dense (from
/// [`ClassifiedVolume::dense_voxels`]).
pub struct DenseVoxels<'a> {
    /// The classes, x fastest.
    pub classes: &'a [u16],
    /// The normal indices, x fastest (empty without shading or for an intensity mode).
    pub normals: &'a [u16],
}

/// Each voxel's class (for one mode) and normal index, from [`ClassifiedVolume::voxels`].
pub struct Voxels<'a> {
    dims: [usize; 3],
    nb: [usize; 3],
    /// The classes when they are the scalar ones, x fastest; else they are in `store`.
    dense: Option<&'a [u16]>,
    store: &'a BlockStore,
    /// Normals were computed (they are in `store`).
    shaded: bool,
}

/// Up to [`BLOCK`] values along one axis inside one block: value q is `data[base + q·stride]`.
#[derive(Clone, Copy)]
pub(crate) struct Lane<'a> {
    data: &'a [u16],
    base: usize,
    stride: usize,
}

impl Lane<'_> {
    #[inline]
    pub(crate) fn get(&self, q: usize) -> u16 {
        self.data[self.base + q * self.stride]
    }
}

impl<'a> Voxels<'a> {
    /// Volume dimensions (x, y, z).
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Voxel (x, y, z)'s block and its place in a block.
    #[inline]
    fn block(&self, p: [usize; 3]) -> (usize, usize) {
        let b = p[0] / BLOCK + self.nb[0] * (p[1] / BLOCK + self.nb[1] * (p[2] / BLOCK));
        let l = p[0] % BLOCK + BLOCK * (p[1] % BLOCK + BLOCK * (p[2] % BLOCK));
        (b, l)
    }

    /// The slab of the block holding voxel `p` and the offset of that voxel in the slab's
    /// stored values, if the block is stored.
    #[inline]
    fn stored(&self, p: [usize; 3]) -> Option<(usize, usize)> {
        let (b, l) = self.block(p);
        match self.store.slot.get(b) {
            Some(&s) if s != NONE => Some((p[2] / BLOCK, s as usize * BLOCK.pow(3) + l)),
            _ => None,
        }
    }

    /// The class of voxel (x, y, z); 0 (empty) outside the volume.
    #[inline]
    pub fn class(&self, x: usize, y: usize, z: usize) -> u16 {
        self.get(x, y, z, false).0
    }

    /// The normal index of voxel (x, y, z); 0 without shading and outside the volume.
    #[inline]
    pub fn normal(&self, x: usize, y: usize, z: usize) -> u16 {
        self.get(x, y, z, true).1
    }

    /// The class of voxel (x, y, z) and, if `normal`, its normal index (else 0); both 0
    /// outside the volume.
    #[inline(always)]
    pub fn get(&self, x: usize, y: usize, z: usize, normal: bool) -> (u16, u16) {
        if x >= self.dims[0] || y >= self.dims[1] || z >= self.dims[2] {
            return (0, 0);
        }
        let at = self.stored([x, y, z]);
        let class = match (self.dense, at) {
            (Some(d), _) => d[x + self.dims[0] * (y + self.dims[1] * z)],
            (None, Some((slab, o))) => self.store.class[slab][o],
            (None, None) => 0,
        };
        let n = match at {
            Some((slab, o)) if normal => self.store.normal[slab].get(o).copied().unwrap_or(0),
            _ => 0,
        };
        (class, n)
    }

    /// Every voxel's class, x fastest (a copy).
    pub fn classes(&self) -> Vec<u16> {
        self.dense_copy(|x, y, z| self.class(x, y, z))
    }

    /// Every voxel's normal index, x fastest (a copy; all 0 without shading).
    pub fn normals(&self) -> Vec<u16> {
        self.dense_copy(|x, y, z| self.normal(x, y, z))
    }

    fn dense_copy(&self, f: impl Fn(usize, usize, usize) -> u16 + Sync) -> Vec<u16> {
        let [nx, ny, _] = self.dims;
        let mut out = vec![0u16; self.dims.iter().product()];
        out.par_chunks_mut(nx * ny).enumerate().for_each(|(z, s)| {
            for (i, o) in s.iter_mut().enumerate() {
                *o = f(i % nx, i / nx, z);
            }
        });
        out
    }

    /// True when there are normals.
    pub(crate) fn has_normals(&self) -> bool {
        self.shaded
    }

    /// The classes and normals (None: all 0) of the up to [`BLOCK`] voxels from `p` on along
    /// axis `axis`, inside `p`'s block (`p[axis]` a multiple of [`BLOCK`]); None when the
    /// block is not stored and the classes are not dense (all transparent).
    #[inline]
    pub(crate) fn lanes(&self, p: [usize; 3], axis: usize) -> Option<(Lane<'a>, Option<Lane<'a>>)> {
        let at = self.stored(p);
        let store = self.store;
        let in_block = [1, BLOCK, BLOCK * BLOCK][axis];
        let class = match (self.dense, at) {
            (Some(d), _) => Lane {
                data: d,
                base: p[0] + self.dims[0] * (p[1] + self.dims[1] * p[2]),
                stride: [1, self.dims[0], self.dims[0] * self.dims[1]][axis],
            },
            (None, Some((slab, o))) => Lane {
                data: &store.class[slab],
                base: o,
                stride: in_block,
            },
            (None, None) => return None,
        };
        let normal = at.and_then(|(slab, o)| {
            (!store.normal[slab].is_empty()).then(|| Lane {
                data: &store.normal[slab],
                base: o,
                stride: in_block,
            })
        });
        Some((class, normal))
    }
}

/// The gradients of the `BLOCK` interior voxels from `i` on, one row of a block, of integer
/// samples: what [`gradient_at`] computes there, `(f(i + stride) − f(i − stride)) · 0.5 ·
/// scale` per axis, as one array per axis.
#[inline(always)]
fn row_gradients<T: Copy + Into<f32>>(
    s: &[T],
    i: usize,
    stride: [usize; 3],
    scale: [f32; 3],
) -> [[f32; BLOCK]; 3] {
    let at = |o: usize| -> &[T; BLOCK] { s[o..o + BLOCK].try_into().expect("a block row") };
    let mut g = [[0.0f32; BLOCK]; 3];
    for (c, gc) in g.iter_mut().enumerate() {
        let (lo, hi) = (at(i - stride[c]), at(i + stride[c]));
        for q in 0..BLOCK {
            gc[q] = (hi[q].into() - lo[q].into()) * 0.5 * scale[c];
        }
    }
    g
}

/// Side of the blocks whose scalar-class range is summarised (VolPack's min-max octree
/// leaves play this part), that keep the 2D classes and normals, and of the occupancy flags
/// the run-length encoding reads.
pub const BLOCK: usize = 8;

/// Per-block minimum and maximum scalar class over the block grown by one voxel on every
/// side (clipped to the volume): the voxels the block's own voxels and their central
/// differences read. A block whose classes all have opacity at or under the minimum, or
/// (2D) whose value range cannot reach a gradient the ramp lets through, is transparent, so
/// it needs no gradients, normals or 2D classes.
#[derive(Default)]
struct Blocks {
    nb: [usize; 3],
    min: Vec<u16>,
    max: Vec<u16>,
}

impl Blocks {
    /// The grown blocks' ranges of `data` (x fastest), mapped to classes by `class`, which
    /// must be non-decreasing.
    fn new<T: Copy + Ord + Send + Sync>(
        data: &[T],
        dims: [usize; 3],
        class: impl Fn(T) -> u16 + Sync,
    ) -> Blocks {
        let nb = dims.map(|d| d.div_ceil(BLOCK));
        let plane = nb[0] * nb[1];
        // Block `b`'s range along an axis of size `d`, grown by one: [b·B − 1, (b + 1)·B + 1).
        let grown =
            |b: usize, d: usize| (b * BLOCK).saturating_sub(1)..((b + 1) * BLOCK + 1).min(d);
        let layers: Vec<(Vec<u16>, Vec<u16>)> = (0..nb[2])
            .into_par_iter()
            .map(|bz| {
                let (mut lo, mut hi) = (vec![0u16; plane], vec![0u16; plane]);
                let (mut mn, mut mx) = (data[..dims[0]].to_vec(), data[..dims[0]].to_vec());
                for by in 0..nb[1] {
                    // Element-wise over the rows of the grown block row (vectorised), then
                    // along x per block.
                    let first =
                        (grown(bz, dims[2]).start * dims[1] + grown(by, dims[1]).start) * dims[0];
                    mn.copy_from_slice(&data[first..first + dims[0]]);
                    mx.copy_from_slice(&data[first..first + dims[0]]);
                    for z in grown(bz, dims[2]) {
                        for y in grown(by, dims[1]) {
                            let row = &data[(z * dims[1] + y) * dims[0]..][..dims[0]];
                            for ((a, b), &v) in mn.iter_mut().zip(mx.iter_mut()).zip(row) {
                                *a = (*a).min(v);
                                *b = (*b).max(v);
                            }
                        }
                    }
                    for bx in 0..nb[0] {
                        let r = grown(bx, dims[0]);
                        let l = mn[r.clone()]
                            .iter()
                            .copied()
                            .min()
                            .expect("non-empty block");
                        let h = mx[r].iter().copied().max().expect("non-empty block");
                        lo[by * nb[0] + bx] = class(l);
                        hi[by * nb[0] + bx] = class(h);
                    }
                }
                (lo, hi)
            })
            .collect();
        let mut min = Vec::with_capacity(plane * nb[2]);
        let mut max = Vec::with_capacity(plane * nb[2]);
        for (lo, hi) in layers {
            min.extend(lo);
            max.extend(hi);
        }
        Blocks { nb, min, max }
    }

    /// Blocks that can hold a voxel of opacity above `min`: the largest class opacity over
    /// the block's class range (a sparse-table range maximum) times `factor(lo, hi)`, a bound
    /// on the gradient factor over that range, is above `min`.
    fn active(&self, alpha: &[f64], min: f64, factor: impl Fn(u16, u16) -> f64) -> Vec<bool> {
        let mut table = vec![alpha.to_vec()];
        let mut w = 1;
        while 2 * w <= alpha.len() {
            let prev = table.last().expect("level");
            let next: Vec<f64> = (0..=alpha.len() - 2 * w)
                .map(|i| prev[i].max(prev[i + w]))
                .collect();
            table.push(next);
            w *= 2;
        }
        let range_max = |a: usize, b: usize| {
            let l = (usize::BITS - 1 - (b - a + 1).leading_zeros()) as usize;
            table[l][a].max(table[l][b + 1 - (1 << l)])
        };
        self.min
            .iter()
            .zip(&self.max)
            .map(|(&a, &b)| {
                if a > b {
                    return false;
                }
                let m = range_max(a as usize, b as usize);
                m > min && m * factor(a, b) > min
            })
            .collect()
    }

    #[cfg(test)]
    fn index(&self, x: usize, y: usize, z: usize) -> usize {
        x / BLOCK + self.nb[0] * (y / BLOCK + self.nb[1] * (z / BLOCK))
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

    /// Classes and normals with and without the block bounds, and how many blocks the
    /// bounds skip that hold a voxel whose value alone is visible (so that only the gradient
    /// bound can skip them).
    fn with_and_without(vol: &Volume, tf: &TransferFunction, nan: NanPolicy) -> usize {
        let opts = ClassifyOptions { nan, shading: true };
        let fast = ClassifiedVolume::build(vol, tf, opts, &|_| {}, None, true).unwrap();
        let slow = ClassifiedVolume::build(vol, tf, opts, &|_| {}, None, false).unwrap();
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
                tf.opacity(fast.values[c as usize])
            }
        };
        for z in 0..d[2] {
            for y in 0..d[1] {
                for x in 0..d[0] {
                    let i = x + d[0] * (y + d[1] * z);
                    let b = fast.blocks.index(x, y, z);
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
        let floats = Volume::new(d, [1.0, 0.7, 2.5], Samples::F32(f)).unwrap();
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
        let diagonal = Volume::new(d, [1.0; 3], Samples::F32(f)).unwrap();
        with_and_without(&diagonal, &tf, NanPolicy::Error);
    }
}
