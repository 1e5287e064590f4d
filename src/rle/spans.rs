//! Encoding the scanlines: each voxel row's spans of non-transparent voxels, their classes
//! and normals packed, slices in parallel groups.

use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;

use super::{split_lengths, RleVolume, SliceBase, Span};
use crate::classify::{Voxels, BLOCK};

/// One slice's encoding while it is built.
struct Slice {
    rows: Vec<u32>,
    spans: Vec<Span>,
    class: Vec<u16>,
    normal: Vec<u16>,
    bbox: [u32; 4],
}

/// The slices' rows, spans, classes and normals joined into one encoding: row starts and
/// span offsets stay slice-local (each slice addresses its own entries with 32-bit offsets,
/// whatever the volume's size), and each slice's first span and voxel is returned; the voxel
/// arrays are copied in parallel.
#[allow(clippy::type_complexity)]
fn concat_slices(slices: &[Slice]) -> (Vec<u32>, Vec<Span>, Vec<u16>, Vec<u16>, Vec<SliceBase>) {
    let mut row_start = Vec::with_capacity(slices.iter().map(|s| s.rows.len() + 1).sum());
    let mut spans = Vec::with_capacity(slices.iter().map(|s| s.spans.len()).sum());
    let mut base = Vec::with_capacity(slices.len() + 1);
    let mut voxel = 0;
    for s in slices {
        base.push(SliceBase {
            span: spans.len(),
            voxel,
            ..SliceBase::default()
        });
        row_start.extend_from_slice(&s.rows);
        row_start.push(s.spans.len() as u32);
        spans.extend_from_slice(&s.spans);
        voxel += s.class.len();
    }
    base.push(SliceBase {
        span: spans.len(),
        voxel,
        ..SliceBase::default()
    });
    let join = |part: fn(&Slice) -> &[u16]| {
        let mut out = vec![0u16; slices.iter().map(|s| part(s).len()).sum()];
        split_lengths(&mut out, slices.iter().map(|s| part(s).len()))
            .into_par_iter()
            .zip(slices.par_iter())
            .for_each(|(dst, s)| dst.copy_from_slice(part(s)));
        out
    };
    (
        row_start,
        spans,
        join(|s| &s.class),
        join(|s| &s.normal),
        base,
    )
}

/// What encoding a slice reads besides the voxels: the slice sizes (n_i, n_j, n_k), the
/// volume axes that play i, j and k, the block strides and occupancy flags, and whether
/// there are normals.
struct Grid<'a> {
    n: [usize; 3],
    axes: [usize; 3],
    bstride: [usize; 3],
    occupied: Option<&'a [bool]>,
    shaded: bool,
}

/// Encodes slices `k0 .. k1`, row j of each slice of the group in turn (see `GROUP`).
fn encode_group(
    voxels: &Voxels,
    grid: &Grid,
    opaque: &impl Fn(u16) -> bool,
    k0: usize,
    k1: usize,
) -> Vec<Slice> {
    const B: usize = BLOCK;
    let (n, [ci, cj, axis], bstride) = (grid.n, grid.axes, grid.bstride);
    let (occupied, shaded) = (grid.occupied, grid.shaded);
    let mut out: Vec<Slice> = (k0..k1)
        .map(|_| Slice {
            rows: Vec::with_capacity(n[1]),
            spans: Vec::new(),
            class: Vec::new(),
            normal: Vec::new(),
            bbox: [u32::MAX, 0, u32::MAX, 0],
        })
        .collect();
    for j in 0..n[1] {
        for (s, k) in out.iter_mut().zip(k0..k1) {
            s.rows.push(s.spans.len() as u32);
            let blocks = (j / B) * bstride[cj] + (k / B) * bstride[axis];
            let mut run: Option<(usize, u32)> = None;
            let close = |s: &mut Slice, run: &mut Option<(usize, u32)>, i: usize| {
                if let Some((start, offset)) = run.take() {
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
            };
            let mut i0 = 0;
            while i0 < n[0] {
                let i1 = (i0 + B).min(n[0]);
                let mut p = [0; 3];
                (p[ci], p[cj], p[axis]) = (i0, j, k);
                let lanes = match occupied {
                    Some(o) if !o[blocks + (i0 / B) * bstride[ci]] => None,
                    _ => voxels.lanes(p, ci),
                };
                let Some((cl, nl)) = lanes else {
                    close(s, &mut run, i0);
                    i0 = i1;
                    continue;
                };
                for i in i0..i1 {
                    let c = cl.get(i - i0);
                    if opaque(c) {
                        if run.is_none() {
                            run = Some((i, s.class.len() as u32));
                        }
                        s.class.push(c);
                        if shaded {
                            s.normal.push(nl.map_or(0, |nl| nl.get(i - i0)));
                        }
                    } else {
                        close(s, &mut run, i);
                    }
                }
                i0 = i1;
            }
            close(s, &mut run, n[0]);
        }
    }
    out
}

impl RleVolume {
    /// Encodes the volume for principal axis `axis` (0 = x, 1 = y, 2 = z): the classes and
    /// normals of `voxels`; `opaque[c]` tells whether class `c` has non-zero opacity (a class
    /// at or past `opaque.len()` is transparent).
    /// `occupied`, when given, has one flag per [`BLOCK`]³ block of the volume (x
    /// fastest, the blocks of the last partial row, column and layer included), false only
    /// where every voxel of the block is transparent: those blocks are not read.
    pub fn build(
        axis: usize,
        voxels: &Voxels,
        opaque: &[bool],
        occupied: Option<&[bool]>,
    ) -> RleVolume {
        Self::build_with_progress(axis, voxels, opaque, occupied, &|_| {})
    }

    /// [`RleVolume::build`], reporting the fraction done (the spans slice group by slice
    /// group, then the row pairs slice by slice) to `progress`, from any thread.
    pub fn build_with_progress(
        axis: usize,
        voxels: &Voxels,
        opaque: &[bool],
        occupied: Option<&[bool]>,
        progress: &(dyn Fn(f64) + Sync),
    ) -> RleVolume {
        let dims = voxels.dims();
        let shaded = voxels.has_normals();
        const B: usize = BLOCK;
        // Indexed by any u16 without a bounds check per voxel.
        let mut table = vec![false; 1 << 16].into_boxed_slice();
        let known = opaque.len().min(1 << 16);
        table[..known].copy_from_slice(&opaque[..known]);
        let table: Box<[bool; 1 << 16]> = table.try_into().expect("65536 entries");
        let opaque = |c: u16| table[c as usize];
        let (ci, cj) = ((axis + 1) % 3, (axis + 2) % 3);
        let n = [dims[ci], dims[cj], dims[axis]];
        assert!(
            super::slice_fits(n),
            "a slice of {} x {} voxels has more entries than 32-bit offsets address",
            n[0],
            n[1]
        );
        let nb = dims.map(|d| d.div_ceil(B));
        if let Some(o) = occupied {
            assert_eq!(
                o.len(),
                nb[0] * nb[1] * nb[2],
                "one occupancy flag per block"
            );
        }
        let bstride = [1, nb[0], nb[0] * nb[1]];
        // Slices are encoded in groups of GROUP, row j of each slice of the group in turn:
        // for principal axes x and y the scanlines stride through memory, and the group's
        // rows j share their cache lines (32 u16 = 64 bytes along the slice axis).
        const GROUP: usize = 32;
        let grid = Grid {
            n,
            axes: [ci, cj, axis],
            bstride,
            occupied,
            shaded,
        };
        let count = n[2].div_ceil(GROUP);
        let done = AtomicUsize::new(0);
        let groups: Vec<Vec<Slice>> = (0..count)
            .into_par_iter()
            .map(|g| {
                let out = encode_group(
                    voxels,
                    &grid,
                    &opaque,
                    g * GROUP,
                    ((g + 1) * GROUP).min(n[2]),
                );
                let d = done.fetch_add(1, Ordering::Relaxed) + 1;
                progress(0.5 * d as f64 / count as f64);
                out
            })
            .collect();
        let slices: Vec<Slice> = groups.into_iter().flatten().collect();
        let (row_start, spans, class, normal, base) = concat_slices(&slices);
        let mut out = RleVolume {
            n,
            base,
            row_start,
            spans,
            class,
            normal,
            slice_box: slices.iter().map(|s| s.bbox).collect(),
            max_index: [0, 0],
            pair_start: Vec::new(),
            pair_runs: Vec::new(),
            row_base: Vec::new(),
            row_taps: Vec::new(),
        };
        drop(slices);
        out.max_index = [&out.class, &out.normal].map(|v| v.par_iter().copied().max().unwrap_or(0));
        // A run's start, length and taps are 16-bit: at most n_i + 1 pixels.
        if n[0] < u16::MAX as usize {
            out.build_pairs(&|f| progress(0.5 + 0.5 * f));
        }
        progress(1.0);
        out
    }
}
