//! Classifying a volume, step by step:
//!
//! 1. the scalar classes ([`Scalars`], reused by reclassification);
//! 2. the colour levels of the 2D composite classes ([`ColourLevels`]);
//! 3. the gradient ramp's constant ends ([`RampEnds`]), where a voxel's factor needs no
//!    square root;
//! 4. the blocks that can hold a visible voxel ([`active_blocks`]);
//! 5. each slab of blocks' 2D classes and normals ([`classify_slab`], in parallel);
//! 6. the per-class opacity and colour, and which classes occur ([`assemble`]).

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

use rayon::prelude::*;

use super::blocks::{BlockStore, BLOCK, NONE};
use super::scalar::{ScalarMap, Scalars};
use super::{ClassifiedVolume, ClassifyOptions, NanPolicy, ALPHA_LEVELS, COLOR_LEVELS};
use crate::error::{Error, Result};
use crate::shading::{gradient_at, gradient_scale, normal_index};
use crate::transfer::TransferFunction;
use crate::volume::{Samples, Volume};

/// Classifies `vol` with `tf`, from `scalars` (computed when `None`).
pub(super) fn classify(
    vol: &Volume,
    tf: &TransferFunction,
    opts: ClassifyOptions,
    progress: &(dyn Fn(f64) + Sync),
    scalars: Option<Scalars>,
) -> Result<ClassifiedVolume> {
    let scalars = match scalars {
        Some(s) => s,
        None => Scalars::new(vol, opts.nan)?,
    };
    let plan = Plan::new(vol, tf, opts, &scalars);
    let active = active_blocks(&plan, &scalars, vol.samples());
    if let Some(limit) = opts.max_memory {
        let n = active.iter().filter(|&&a| a).count();
        let need = store_bound(&plan, active.len(), n);
        if need > limit {
            return Err(Error::TooLarge {
                what: format!(
                    "the classified volume ({n} of its {} blocks of {BLOCK}³ voxels can be visible)",
                    active.len()
                ),
                need,
                limit,
            });
        }
    }
    Ok(assemble(vol, plan, scalars, active, progress))
}

/// The most bytes the block store of a classification of `blocks` blocks, `visible` of which
/// can be visible, can keep: a slot per block, and for each block that can be visible its 2D
/// classes and normals, whichever are kept ([`assemble`]).
fn store_bound(plan: &Plan, blocks: usize, visible: usize) -> u64 {
    let per_voxel = 2 * u64::from(plan.two_d) + 2 * u64::from(plan.opts.shading);
    if per_voxel == 0 {
        return 0;
    }
    blocks as u64 * 4 + visible as u64 * (BLOCK * BLOCK * BLOCK) as u64 * per_voxel
}

/// What every voxel of one classification reads, besides the samples.
pub(super) struct Plan<'a> {
    tf: &'a TransferFunction,
    opts: ClassifyOptions,
    dims: [usize; 3],
    /// 2D classification (a gradient-opacity ramp): the composite classes are (colour level,
    /// opacity level) pairs, not the scalar classes.
    two_d: bool,
    /// Voxels at or under this opacity are empty.
    min: f64,
    /// Each scalar class's uncorrected opacity (0 for class 0).
    alpha_lut: Vec<f64>,
    /// The central differences' per-axis scale (spacing applied).
    gscale: [f32; 3],
    levels: ColourLevels,
    ramp: RampEnds,
    /// Finite stand-in for non-finite float samples in gradients.
    sub: f32,
}

impl<'a> Plan<'a> {
    /// What classifying `vol` with `tf` under `opts` reads, from its `scalars`.
    pub(super) fn new(
        vol: &Volume,
        tf: &'a TransferFunction,
        opts: ClassifyOptions,
        scalars: &Scalars,
    ) -> Plan<'a> {
        let values = &scalars.values;
        let alpha_lut = (0..values.len())
            .map(|c| if c == 0 { 0.0 } else { tf.opacity(values[c]) })
            .collect();
        Plan {
            tf,
            opts,
            dims: vol.dims(),
            two_d: tf.gradient_points().is_some(),
            min: tf.min_opacity(),
            alpha_lut,
            gscale: gradient_scale(vol.spacing()),
            levels: ColourLevels::new(tf, scalars),
            ramp: RampEnds::new(tf),
            // Non-finite samples count as 0, or as `lo` when transparent.
            sub: if opts.nan == NanPolicy::Zero {
                0.0
            } else {
                scalars.lo as f32
            },
        }
    }

    /// Composite classes: colour levels × opacity levels, and the empty class.
    fn classes_2d(&self) -> usize {
        1 + self.levels.colors.len() * ALPHA_LEVELS
    }
}

/// The colour levels of 2D composite classes: colour is quantised to [`COLOR_LEVELS`] bins of
/// the scalar range, and bins of the same colour share one level, so that a constant colour
/// needs only [`ALPHA_LEVELS`] classes.
struct ColourLevels {
    /// Each level's colour.
    colors: Vec<[f64; 3]>,
    /// Each scalar class's colour level (at most [`COLOR_LEVELS`] levels: u16 keeps the table
    /// small for float volumes' classes).
    level_of: Vec<u16>,
}

impl ColourLevels {
    fn new(tf: &TransferFunction, s: &Scalars) -> ColourLevels {
        let (values, lo, hi) = (&s.values, s.lo, s.hi);
        let k = values.len() - 1;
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
        let mut colors: Vec<[f64; 3]> = Vec::new();
        let bin_level: Vec<usize> = bin_color
            .iter()
            .map(|c| match colors.iter().position(|l| l == c) {
                Some(i) => i,
                None => {
                    colors.push(*c);
                    colors.len() - 1
                }
            })
            .collect();
        let level_of = (0..values.len())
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
        ColourLevels { colors, level_of }
    }
}

/// The gradient ramp's end points as (squared magnitude, factor): exactly what the ramp gives
/// up to the end of its leading run of points of one (clamped) value, and past the start of
/// its trailing run, so that e.g. a ramp closed up to 5 rejects those voxels without a square
/// root. NaN (no ramp) never compares.
struct RampEnds {
    lo: (f64, f64),
    hi: (f64, f64),
}

impl RampEnds {
    fn new(tf: &TransferFunction) -> RampEnds {
        match tf.gradient_points() {
            Some(p) if !p.is_empty() => {
                let f = |i: usize| p[i].1.clamp(0.0, 1.0);
                let (mut a, mut b) = (0, p.len() - 1);
                while a + 1 < p.len() && f(a + 1) == f(0) {
                    a += 1;
                }
                while b > 0 && f(b - 1) == f(p.len() - 1) {
                    b -= 1;
                }
                let sq = |x: f64| if x >= 0.0 { x * x } else { -1.0 };
                RampEnds {
                    lo: (sq(p[a].0), f(0)),
                    hi: (sq(p[b].0), f(p.len() - 1)),
                }
            }
            _ => RampEnds {
                lo: (f64::NAN, 1.0),
                hi: (f64::NAN, 1.0),
            },
        }
    }

    /// The ramp's factor for squared gradient magnitude `g2`; in its constant ends without
    /// the square root and the segment search.
    #[inline(always)]
    fn factor(&self, tf: &TransferFunction, g2: f64) -> f64 {
        if g2 <= self.lo.0 {
            self.lo.1
        } else if g2 > self.hi.0 {
            self.hi.1
        } else {
            tf.gradient_factor(g2.sqrt())
        }
    }
}

/// Blocks that can hold a visible voxel: the largest opacity their classes reach times, in
/// 2D, the largest gradient factor their values allow. Every voxel a block's central
/// differences read lies in the block grown by one voxel, whose value range R bounds |∇f| by
/// R·|scale|/2 (voxels on the volume's faces get a zero gradient).
pub(super) fn active_blocks(plan: &Plan, s: &Scalars, samples: &Samples) -> Vec<bool> {
    let (values, lo, hi) = (&s.values, s.lo, s.hi);
    let gnorm = plan
        .gscale
        .iter()
        .map(|&s| s as f64 * s as f64)
        .sum::<f64>()
        .sqrt();
    // Quantised float classes stand for values within half a step of their own.
    let k = values.len() - 1;
    let slack = if matches!(samples, Samples::F32(_)) && k > 1 {
        values[2] - values[1]
    } else {
        0.0
    };
    s.blocks.active(&plan.alpha_lut, plan.min, |a, b| {
        if !plan.two_d {
            return 1.0;
        }
        let r = values[b as usize] - values[a as usize] + slack;
        let g = 0.5 * r * gnorm;
        // Allowing for the f32 arithmetic of the gradients (values and their differences
        // rounded to f32).
        let tol = 1e-6 * g + 2.5e-7 * lo.abs().max(hi.abs()) * gnorm + 1e-9;
        plan.tf.max_gradient_factor(g + tol)
    })
}

/// One slab of [`BLOCK`] slices, classified: which of its blocks hold a non-transparent
/// voxel, (2D) which classes occur, and the 2D classes and normals of the blocks that do,
/// `BLOCK³` values a block (x fastest) in block order.
pub(super) struct SlabOut {
    occupied: Vec<bool>,
    present: Vec<bool>,
    slot: Vec<u32>,
    class: Vec<u16>,
    normal: Vec<u16>,
}

/// What classifying a block reads: the plan, the samples and their scalar map, and the
/// volume's strides.
struct BlockContext<'a> {
    plan: &'a Plan<'a>,
    map: &'a ScalarMap,
    samples: &'a Samples,
    /// Voxels per slice (n_x · n_y).
    slice: usize,
}

impl BlockContext<'_> {
    /// Sample `i` as a finite value for gradients (non-finite as the plan's stand-in).
    #[inline(always)]
    fn value(&self, i: usize) -> f32 {
        // One match per call on the sample type; the u8 case (the common one) first.
        let v = match self.samples {
            Samples::U8(s) => return s[i] as f32,
            Samples::U16(s) => return s[i] as f32,
            Samples::I16(s) => return s[i] as f32,
            Samples::F32(s) => s[i],
        };
        if v.is_finite() {
            v
        } else {
            self.plan.sub
        }
    }
}

/// Classifies the active blocks of slab `bz`, keeping the classes and normals of those that
/// hold a visible voxel.
fn classify_slab(
    plan: &Plan,
    map: &ScalarMap,
    samples: &Samples,
    active: &[bool],
    bz: usize,
) -> SlabOut {
    const B3: usize = BLOCK * BLOCK * BLOCK;
    let dims = plan.dims;
    let nb = dims.map(|d| d.div_ceil(BLOCK));
    let plane = nb[0] * nb[1];
    let ctx = BlockContext {
        plan,
        map,
        samples,
        slice: dims[0] * dims[1],
    };
    let mut out = SlabOut {
        occupied: vec![false; plane],
        present: vec![false; if plan.two_d { plan.classes_2d() } else { 0 }],
        slot: vec![NONE; plane],
        class: Vec::new(),
        normal: Vec::new(),
    };
    // One block's classes and normals while it is classified.
    let (mut comp, mut norm) = ([0u16; B3], [0u16; B3]);
    let mut stored = 0u32;
    for by in 0..nb[1] {
        for bx in 0..nb[0] {
            let b = bx + nb[0] * by;
            if !active[bz * plane + b] {
                continue;
            }
            let any = classify_block(&ctx, [bx, by, bz], &mut comp, &mut norm, &mut out.present);
            out.occupied[b] = any;
            if any {
                out.slot[b] = stored;
                stored += 1;
                // (Only a stored block wrote: the buffers are zero again for the next.)
                if plan.two_d {
                    out.class.extend_from_slice(&comp);
                    comp.fill(0);
                }
                if plan.opts.shading {
                    out.normal.extend_from_slice(&norm);
                    norm.fill(0);
                }
            }
        }
    }
    out
}

/// Classifies block `[bx, by, bz]`: each voxel's scalar class, its gradient (for the ramp and
/// the normal), its 2D class into `comp` (and `present`) and its normal into `norm`, at the
/// voxel's place in the block. Returns whether any voxel is visible (only then did it write).
#[inline(always)]
fn classify_block(
    ctx: &BlockContext,
    [bx, by, bz]: [usize; 3],
    comp: &mut [u16; BLOCK * BLOCK * BLOCK],
    norm: &mut [u16; BLOCK * BLOCK * BLOCK],
    present: &mut [bool],
) -> bool {
    let (plan, map, samples, slice) = (ctx.plan, ctx.map, ctx.samples, ctx.slice);
    let dims = plan.dims;
    let (two_d, min, tf, gscale) = (plan.two_d, plan.min, plan.tf, plan.gscale);
    let (alpha_lut, level_of, ramp) = (&plan.alpha_lut, &plan.levels.level_of, &plan.ramp);
    let shading = plan.opts.shading;
    // The ramp is 0 up to its low end: a voxel there is empty (a = base · 0 ≤ min).
    let closed_below = two_d && ramp.lo.1 == 0.0 && min >= 0.0;
    let st = [1, dims[0], slice];
    let value = |i: usize| ctx.value(i);
    let (z0, z1) = (bz * BLOCK, ((bz + 1) * BLOCK).min(dims[2]));
    let (x0, x1) = (bx * BLOCK, ((bx + 1) * BLOCK).min(dims[0]));
    let (y0, y1) = (by * BLOCK, ((by + 1) * BLOCK).min(dims[1]));
    // Central differences of the block read only voxels inside the volume.
    let interior = x0 > 0 && y0 > 0 && z0 > 0 && x1 < dims[0] && y1 < dims[1] && z1 < dims[2];
    let mut any = false;
    for z in z0..z1 {
        for y in y0..y1 {
            let row = z * slice + y * dims[0];
            let local = BLOCK * (y - y0) + BLOCK * BLOCK * (z - z0);
            // Integer samples in an interior block: the row's central differences at
            // once, straight from the samples (the common case: vectorised, without
            // the per-sample type dispatch).
            let grads = match samples {
                Samples::U8(s) if interior => Some(row_gradients(s, row + x0, st, gscale)),
                Samples::U16(s) if interior => Some(row_gradients(s, row + x0, st, gscale)),
                Samples::I16(s) if interior => Some(row_gradients(s, row + x0, st, gscale)),
                _ => None,
            };
            // Their squared magnitudes (2D), as each voxel's below computes them; a row
            // whose every one lies in a closed leading end of the ramp (factor 0) is
            // empty, whatever its values.
            let g2row: Option<[f32; BLOCK]> = match &grads {
                Some(r) if two_d => Some(std::array::from_fn(|q| {
                    r[0][q] * r[0][q] + r[1][q] * r[1][q] + r[2][q] * r[2][q]
                })),
                _ => None,
            };
            if let (true, Some(g2)) = (closed_below, &g2row) {
                if g2.iter().all(|&v| v as f64 <= ramp.lo.0) {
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
                // The gradient factor is at most 1, so a voxel whose value alone is at
                // or under the minimum opacity stays empty in 2D.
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
                    let a = base * ramp.factor(tf, g2);
                    if a <= min {
                        continue;
                    }
                    // a ∈ (min, 1]: round half up by truncation.
                    let aq = ((a * ALPHA_LEVELS as f64 + 0.5) as i32).clamp(1, ALPHA_LEVELS as i32)
                        as usize;
                    let c = 1 + level_of[sc as usize] as usize * ALPHA_LEVELS + aq - 1;
                    comp[l] = c as u16;
                    present[c] = true;
                }
                any = true;
                if shading {
                    norm[l] = normal_index(g);
                }
            }
        }
    }
    any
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

/// Classifies the `active` blocks slab by slab (in parallel, reporting the fraction of slabs
/// done) and puts the classified volume together: the block store, the per-class opacity and
/// colour, and which classes occur.
pub(super) fn assemble(
    vol: &Volume,
    plan: Plan,
    scalars: Scalars,
    active: Vec<bool>,
    progress: &(dyn Fn(f64) + Sync),
) -> ClassifiedVolume {
    let samples = vol.samples();
    let (two_d, opts) = (plan.two_d, plan.opts);
    let nb = scalars.blocks.nb;
    let plane = nb[0] * nb[1];
    let done = AtomicUsize::new(0);
    let slabs: Vec<SlabOut> = if two_d || opts.shading {
        (0..nb[2])
            .into_par_iter()
            .map(|bz| {
                let out = classify_slab(&plan, &scalars.map, samples, &active, bz);
                // Mapped samples leave resident memory behind the pass: the slab grown by
                // the slice on each side its gradients read (which a neighbouring slab may
                // have released, and this one read back in).
                let slice = plan.dims[0] * plan.dims[1];
                let z0 = (bz * BLOCK).saturating_sub(1);
                let z1 = ((bz + 1) * BLOCK + 1).min(plan.dims[2]);
                samples.release(z0 * slice..z1 * slice);
                let d = done.fetch_add(1, Ordering::Relaxed) + 1;
                progress(d as f64 / nb[2] as f64);
                out
            })
            .collect()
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
    let (alpha, rgb) = class_colours(&plan, &scalars.values);
    let present = if two_d {
        debug_assert_eq!(alpha.len(), plan.classes_2d());
        let mut seen = vec![false; alpha.len()];
        for sl in &slabs {
            seen.iter_mut().zip(&sl.present).for_each(|(x, y)| *x |= y);
        }
        seen
    } else {
        // (1D: the composite classes are the scalar ones, which its RLE reads anyway.)
        classes_present(scalars.classes(samples), alpha.len())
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
    ClassifiedVolume {
        dims: vol.dims(),
        spacing: vol.spacing(),
        samples: vol.shared_samples(),
        scalars,
        two_d,
        store,
        dense: OnceLock::new(),
        alpha,
        rgb,
        used,
        max_class,
        tf: plan.tf.clone(),
        scalar_axes: Default::default(),
        opts,
        occupied,
        pre: OnceLock::new(),
        pre_axes: Default::default(),
        gradients: OnceLock::new(),
        gradient_axes: Default::default(),
    }
}

/// Uncorrected opacity and straight colour per composite class.
fn class_colours(plan: &Plan, values: &[f64]) -> (Vec<f64>, Vec<[f64; 3]>) {
    if plan.two_d {
        let mut alpha = vec![0.0];
        let mut rgb = vec![[0.0; 3]];
        for &c in &plan.levels.colors {
            for aq in 1..=ALPHA_LEVELS {
                alpha.push(aq as f64 / ALPHA_LEVELS as f64);
                rgb.push(c);
            }
        }
        (alpha, rgb)
    } else {
        let alpha = plan
            .alpha_lut
            .iter()
            .map(|&a| if a <= plan.min { 0.0 } else { a })
            .collect();
        let rgb = values
            .iter()
            .enumerate()
            .map(|(c, &v)| if c == 0 { [0.0; 3] } else { plan.tf.color(v) })
            .collect();
        (alpha, rgb)
    }
}

/// Which of `n` classes occur in `classes`.
fn classes_present(classes: &[u16], n: usize) -> Vec<bool> {
    classes
        .par_chunks(1 << 16)
        .fold(
            || vec![false; n],
            |mut seen, chunk| {
                for &c in chunk {
                    seen[c as usize] = true;
                }
                seen
            },
        )
        .reduce(
            || vec![false; n],
            |mut a, b| {
                a.iter_mut().zip(b).for_each(|(x, y)| *x |= y);
                a
            },
        )
}
