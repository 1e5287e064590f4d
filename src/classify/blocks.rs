//! The 8³ blocks: each block's class range over the block grown by one voxel (which tells,
//! for any transfer function, whether the block can be visible), and the store of the 2D
//! classes and normals of the blocks that hold a visible voxel.

use rayon::prelude::*;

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
pub(super) struct Blocks {
    pub(super) nb: [usize; 3],
    pub(super) min: Vec<u16>,
    pub(super) max: Vec<u16>,
}

impl Blocks {
    /// The grown blocks' ranges of `data` (x fastest), mapped to classes by `class`, which
    /// must be non-decreasing; `release` is told each slab of samples read (see
    /// [`crate::volume::Samples::release`]).
    pub(super) fn new<T: Copy + Ord + Send + Sync>(
        data: &[T],
        dims: [usize; 3],
        class: impl Fn(T) -> u16 + Sync,
        release: impl Fn(std::ops::Range<usize>) + Sync,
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
                // The whole grown slab: its first slice may have been released by the slab
                // before, and read back in here.
                let z = grown(bz, dims[2]);
                let slice = dims[0] * dims[1];
                release(z.start * slice..z.end * slice);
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
    pub(super) fn active(
        &self,
        alpha: &[f64],
        min: f64,
        factor: impl Fn(u16, u16) -> f64,
    ) -> Vec<bool> {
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
    pub(super) fn index(&self, x: usize, y: usize, z: usize) -> usize {
        x / BLOCK + self.nb[0] * (y / BLOCK + self.nb[1] * (z / BLOCK))
    }
}

/// No stored block (see [`BlockStore`]).
pub(super) const NONE: u32 = u32::MAX;

/// The 2D composite classes and the normal indices of the blocks that hold a non-transparent
/// voxel, [`BLOCK`]³ values a block (x fastest; a partial block's missing voxels are 0), slab
/// by slab of blocks; every voxel of any other block has class and normal 0.
#[derive(Default)]
pub(super) struct BlockStore {
    /// Per block: its index among its slab's stored blocks, or [`NONE`] (empty when nothing
    /// is stored: 1D classification without shading).
    pub(super) slot: Vec<u32>,
    /// Per slab: the classes of its stored blocks (empty in 1D).
    pub(super) class: Vec<Vec<u16>>,
    /// Per slab: the normals of its stored blocks (empty without shading).
    pub(super) normal: Vec<Vec<u16>>,
}

impl BlockStore {
    pub(super) fn bytes(&self) -> usize {
        self.slot.len() * 4
            + 2 * self
                .class
                .iter()
                .chain(&self.normal)
                .map(Vec::len)
                .sum::<usize>()
    }
}
