//! The run-length-encoded classified volume (Lacroute & Levoy 1994, §4.1), one per principal
//! axis, built on first use and cached by [`crate::ClassifiedVolume`].
//!
//! The volume is permuted so that k is the slice axis; each voxel scanline (fixed j, k) is
//! stored as the spans of its non-transparent voxels (a voxel is transparent when its class
//! has zero opacity). Only non-transparent voxels are kept, packed: their class index and, when
//! shading, their normal index. The compositor walks the spans of the two scanlines that feed
//! an intermediate scanline together and never touches transparent voxels.

use rayon::prelude::*;

/// One run of non-transparent voxels in a scanline.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Span {
    /// First voxel (i) of the run.
    pub start: u32,
    /// Number of voxels.
    pub len: u32,
    /// Index of the run's first voxel in the packed arrays.
    pub offset: u32,
}

/// A run-length-encoded classified volume for one principal axis.
#[derive(Debug)]
pub struct RleVolume {
    /// Sizes (n_i, n_j, n_k).
    pub n: [usize; 3],
    /// `row_start[k·n_j + j] .. row_start[k·n_j + j + 1]` are the spans of scanline (j, k).
    pub row_start: Vec<u32>,
    /// All spans, scanline by scanline.
    pub spans: Vec<Span>,
    /// Class of each non-transparent voxel, packed.
    pub class: Vec<u16>,
    /// Normal index of each non-transparent voxel, packed (empty without shading).
    pub normal: Vec<u16>,
    /// Per slice k, the box `[i_lo, i_hi, j_lo, j_hi]` (half-open) holding its
    /// non-transparent voxels; empty (`i_lo >= i_hi`) for an empty slice.
    pub slice_box: Vec<[u32; 4]>,
}

impl RleVolume {
    /// Encodes the volume for principal axis `axis` (0 = x, 1 = y, 2 = z). `dims` are the
    /// volume's (x, y, z) sizes; `classes` and `normals` are x fastest; `opaque[c]` tells
    /// whether class `c` has non-zero opacity (every class index must be in range).
    pub fn build(
        dims: [usize; 3],
        axis: usize,
        classes: &[u16],
        normals: Option<&[u16]>,
        opaque: &[bool],
    ) -> RleVolume {
        let opaque = |c: u16| opaque[c as usize];
        let (ci, cj) = ((axis + 1) % 3, (axis + 2) % 3);
        let n = [dims[ci], dims[cj], dims[axis]];
        let stride = [1, dims[0], dims[0] * dims[1]];
        let (si, sj, sk) = (stride[ci], stride[cj], stride[axis]);
        struct Slice {
            rows: Vec<u32>,
            spans: Vec<Span>,
            class: Vec<u16>,
            normal: Vec<u16>,
            bbox: [u32; 4],
        }
        let slices: Vec<Slice> = (0..n[2])
            .into_par_iter()
            .map(|k| {
                let mut s = Slice {
                    rows: Vec::with_capacity(n[1]),
                    spans: Vec::new(),
                    class: Vec::new(),
                    normal: Vec::new(),
                    bbox: [u32::MAX, 0, u32::MAX, 0],
                };
                for j in 0..n[1] {
                    s.rows.push(s.spans.len() as u32);
                    let base = k * sk + j * sj;
                    let mut i = 0;
                    while i < n[0] {
                        if !opaque(classes[base + i * si]) {
                            i += 1;
                            continue;
                        }
                        let start = i;
                        let offset = s.class.len() as u32;
                        while i < n[0] {
                            let idx = base + i * si;
                            let c = classes[idx];
                            if !opaque(c) {
                                break;
                            }
                            s.class.push(c);
                            if let Some(nm) = normals {
                                s.normal.push(nm[idx]);
                            }
                            i += 1;
                        }
                        s.spans.push(Span {
                            start: start as u32,
                            len: (i - start) as u32,
                            offset,
                        });
                        let b = &mut s.bbox;
                        *b = [
                            b[0].min(start as u32),
                            b[1].max(i as u32),
                            b[2].min(j as u32),
                            b[3].max(j as u32 + 1),
                        ];
                    }
                }
                s
            })
            .collect();
        let mut out = RleVolume {
            n,
            row_start: Vec::with_capacity(n[1] * n[2] + 1),
            spans: Vec::with_capacity(slices.iter().map(|s| s.spans.len()).sum()),
            class: Vec::with_capacity(slices.iter().map(|s| s.class.len()).sum()),
            normal: Vec::with_capacity(slices.iter().map(|s| s.normal.len()).sum()),
            slice_box: slices.iter().map(|s| s.bbox).collect(),
        };
        for s in slices {
            let (span0, vox0) = (out.spans.len() as u32, out.class.len() as u32);
            out.row_start.extend(s.rows.iter().map(|r| r + span0));
            out.spans.extend(s.spans.iter().map(|sp| Span {
                offset: sp.offset + vox0,
                ..*sp
            }));
            out.class.extend(s.class);
            out.normal.extend(s.normal);
        }
        out.row_start.push(out.spans.len() as u32);
        out
    }

    /// The spans of scanline (j, k).
    #[inline]
    pub fn row(&self, j: usize, k: usize) -> &[Span] {
        let r = k * self.n[1] + j;
        &self.spans[self.row_start[r] as usize..self.row_start[r + 1] as usize]
    }

    /// Number of non-transparent voxels stored.
    pub fn voxels(&self) -> usize {
        self.class.len()
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.row_start.len() * 4
            + self.spans.len() * std::mem::size_of::<Span>()
            + (self.class.len() + self.normal.len()) * 2
    }
}
