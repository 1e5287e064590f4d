//! Reading a classified volume voxel by voxel: each voxel's class and normal index from the
//! block store (or the dense scalar classes), and whole rows of a block at a time for the
//! run-length encoder.

use rayon::prelude::*;

use super::blocks::{BlockStore, BLOCK, NONE};

/// Every voxel's class for one mode and normal index, dense (from
/// [`ClassifiedVolume::dense_voxels`]).
pub(crate) struct DenseVoxels<'a> {
    /// The classes, x fastest.
    pub classes: &'a [u16],
    /// The normal indices, x fastest (empty without shading or for an intensity mode).
    pub normals: &'a [u16],
}

/// Each voxel's class (for one mode) and normal index, from [`ClassifiedVolume::voxels`](super::ClassifiedVolume::voxels).
pub struct Voxels<'a> {
    pub(super) dims: [usize; 3],
    pub(super) nb: [usize; 3],
    /// The classes when they are the scalar ones, x fastest; else they are in `store`.
    pub(super) dense: Option<&'a [u16]>,
    pub(super) store: &'a BlockStore,
    /// Normals were computed (they are in `store`).
    pub(super) shaded: bool,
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
