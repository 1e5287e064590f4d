//! The run-length-encoded classified volume (Lacroute & Levoy 1994, §4.1), one per principal
//! axis, built from a [`ClassifiedVolume`] on first use and kept in [`Encodings`] (which the
//! renderer owns beside the classified volume).
//!
//! The volume is permuted so that k is the slice axis; each voxel scanline (fixed j, k) is
//! stored as the spans of its non-transparent voxels (a voxel is transparent when its class
//! has zero opacity). Only non-transparent voxels are kept, packed: their class index and, when
//! shading, their normal index. The compositor walks the spans of the two scanlines that feed
//! an intermediate scanline together and never touches transparent voxels.
//!
//! For the common case, one bilinear plane per slice, the pairs of neighbouring scanlines are
//! also stored merged ([`RleVolume::pair_runs`]): the runs of intermediate pixels the pair
//! feeds, each pointing at its pixels' right-hand voxels (class and normal, zero where
//! transparent) in both scanlines' tap arrays ([`RleVolume::row_taps`]; a scanline's array
//! covers the runs of both pairs it is in, so each voxel is stored once). Which pixels a pair
//! feeds does not depend on the view, so this is built once with the encoding; the compositor
//! then reads two 4-byte entries per pixel instead of keeping a cursor in each row's spans.
//! Row taps rather than per-pair taps store every voxel once rather than twice, and a frame
//! reads about as many bytes as they hold. Runs at most [`RUN_GAP`] pixels apart are joined,
//! the pixels between with zero taps (a no-op to composite, and cheaper than entering another
//! run). The measurements behind each choice are in `docs/performance.md`.

use rayon::prelude::*;

use std::sync::OnceLock;

use crate::classify::{ClassifiedVolume, Mode, Voxels, BLOCK};

/// A row pair's pixel runs at most this many pixels apart are stored as one run, the pixels
/// between with zero taps ([`RleVolume::pair_runs`]). Compositing such a pixel adds a zero
/// sample, which leaves it bitwise as it was, and costs less than entering another run (the
/// compositor's instructions fall up to a gap of about 8: `docs/performance.md`).
pub const RUN_GAP: u32 = 8;

/// The run-length encodings of one classified volume, one per principal axis, each built on
/// first use: only the axes views actually use are ever encoded.
#[derive(Debug, Default)]
pub struct Encodings {
    axes: [OnceLock<RleVolume>; 3],
}

impl Encodings {
    /// No encoding built yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The encoding of `cv`'s composite classes (and normals) for principal axis `axis`
    /// (0 = x, 1 = y, 2 = z), built on first use. Every call must pass the same classified
    /// volume (after a reclassification, start from new `Encodings`).
    pub fn axis(&self, cv: &ClassifiedVolume, axis: usize) -> &RleVolume {
        self.axes[axis].get_or_init(|| {
            RleVolume::build(
                axis,
                &cv.voxels(Mode::Composite),
                &cv.opaque_classes(),
                Some(cv.occupied_blocks()),
            )
        })
    }

    /// The principal axes whose encoding has been built.
    pub fn built(&self) -> Vec<usize> {
        (0..3).filter(|&a| self.axes[a].get().is_some()).collect()
    }

    /// Bytes held by the encodings built so far.
    pub fn bytes(&self) -> usize {
        self.axes
            .iter()
            .filter_map(|r| r.get())
            .map(RleVolume::bytes)
            .sum()
    }
}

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

/// A run of intermediate pixels that a pair of neighbouring voxel rows feeds (see
/// [`RleVolume::pair_runs`]).
///
/// Eight bytes: a frame at 4x reads half a million of them per axis, so every field is 16-bit
/// (the encoding builds pair runs only when n_i + 1 fits in 16 bits; see
/// [`RleVolume::has_pairs`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PairRun {
    /// First pixel: voxel i's pixel, i.e. the pixel whose right-hand taps are voxels `start`.
    pub start: u16,
    /// Number of pixels.
    pub len: u16,
    /// Index of the run's first pixel's tap in row b − 1's and in row b's tap array, from the
    /// start of that row's taps (the bases [`RleVolume::pair_runs`] returns).
    pub taps: [u16; 2],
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
    /// The largest class and normal index stored (0 when none). Private, so that an
    /// `RleVolume` comes only from [`RleVolume::build`], whose spans all lie inside the packed
    /// arrays: the compositor relies on both (see `Tables::voxel`).
    max_index: [u16; 2],
    /// `pair_start[k·(n_j + 1) + b] ..` the next: the pixel runs of voxel rows (b − 1, b)
    /// of slice k.
    pair_start: Vec<u32>,
    pair_runs: Vec<PairRun>,
    /// `row_base[k·(n_j + 2) + j + 1]`: where row j's taps start in `row_taps`; rows −1 and
    /// n_j (missing) start at the zeros in front.
    row_base: Vec<u32>,
    row_taps: Vec<[u16; 2]>,
}

/// One slice's encoding while it is built.
struct Slice {
    rows: Vec<u32>,
    spans: Vec<Span>,
    class: Vec<u16>,
    normal: Vec<u16>,
    bbox: [u32; 4],
}

/// `out` cut into consecutive pieces of the given lengths.
fn split_lengths<T>(mut out: &mut [T], lens: impl Iterator<Item = usize>) -> Vec<&mut [T]> {
    let mut pieces = Vec::new();
    for l in lens {
        let (a, b) = std::mem::take(&mut out).split_at_mut(l);
        pieces.push(a);
        out = b;
    }
    pieces
}

/// Merges two lists of half-open intervals (`iv` of each item), each sorted by start, where
/// they overlap, touch or lie at most `gap` apart, and hands each merged interval `[lo, hi)`
/// to `out`, in order.
fn merge_intervals<T>(
    a: &[T],
    b: &[T],
    gap: u32,
    iv: impl Fn(&T) -> (u32, u32),
    mut out: impl FnMut(u32, u32),
) {
    let (mut x, mut y) = (0, 0);
    let mut open: Option<(u32, u32)> = None;
    loop {
        let next = match (a.get(x), b.get(y)) {
            (Some(p), Some(q)) if iv(p).0 <= iv(q).0 => {
                x += 1;
                iv(p)
            }
            (_, Some(q)) => {
                y += 1;
                iv(q)
            }
            (Some(p), None) => {
                x += 1;
                iv(p)
            }
            (None, None) => break,
        };
        open = match open {
            Some((lo, hi)) if next.0 <= hi + gap => Some((lo, hi.max(next.1))),
            Some(o) => {
                out(o.0, o.1);
                Some(next)
            }
            None => Some(next),
        };
    }
    if let Some((lo, hi)) = open {
        out(lo, hi);
    }
}

/// The slices' rows, spans, classes and normals joined into one encoding (row starts and
/// span offsets made global); the voxel arrays are copied in parallel.
fn concat_slices(slices: &[Slice]) -> (Vec<u32>, Vec<Span>, Vec<u16>, Vec<u16>) {
    let mut row_start = Vec::with_capacity(slices.iter().map(|s| s.rows.len()).sum::<usize>() + 1);
    let mut spans = Vec::with_capacity(slices.iter().map(|s| s.spans.len()).sum());
    let mut vox0 = 0u32;
    for s in slices {
        let span0 = spans.len() as u32;
        row_start.extend(s.rows.iter().map(|r| r + span0));
        spans.extend(s.spans.iter().map(|sp| Span {
            offset: sp.offset + vox0,
            ..*sp
        }));
        vox0 += s.class.len() as u32;
    }
    row_start.push(spans.len() as u32);
    let join = |part: fn(&Slice) -> &[u16]| {
        let mut out = vec![0u16; slices.iter().map(|s| part(s).len()).sum()];
        split_lengths(&mut out, slices.iter().map(|s| part(s).len()))
            .into_par_iter()
            .zip(slices.par_iter())
            .for_each(|(dst, s)| dst.copy_from_slice(part(s)));
        out
    };
    (row_start, spans, join(|s| &s.class), join(|s| &s.normal))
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
        let groups: Vec<Vec<Slice>> = (0..n[2].div_ceil(GROUP))
            .into_par_iter()
            .map(|g| {
                let (k0, k1) = (g * GROUP, ((g + 1) * GROUP).min(n[2]));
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
            })
            .collect();
        let slices: Vec<Slice> = groups.into_iter().flatten().collect();
        let (row_start, spans, class, normal) = concat_slices(&slices);
        let mut out = RleVolume {
            n,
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
            out.build_pairs();
        }
        out
    }

    /// Builds the pixel runs of every pair of neighbouring voxel rows (b − 1, b) of every
    /// slice, b = 0 ..= n_j (a missing row is empty): the runs of pixels a whose taps,
    /// voxels a − 1 and a of either row, hold a non-transparent voxel, joined across gaps of
    /// at most [`RUN_GAP`] pixels. A pixel's right-hand
    /// taps are voxel a of each row, as (class, normal), zero where the voxel is transparent;
    /// its left-hand taps are the previous pixel's right-hand ones, and zero at a run's start
    /// (voxel `start − 1` is transparent in both rows).
    ///
    /// The taps are stored per voxel row, not per pair: row j holds its (class, normal) for
    /// every pixel of the runs of the two pairs it is in, (j − 1, j) and (j, j + 1), merged
    /// into intervals ([`RleVolume::row_taps`]), and each run points at its first pixel in
    /// both rows' intervals (a missing row at the zeros in front). Each voxel is then stored
    /// once, not once per pair (half the bytes a frame reads), and the compositor reads row j
    /// for scanline pair (j − 1, j) and again, from the cache, for the next one.
    fn build_pairs(&mut self) {
        let [ni, nj, nk] = self.n;
        let shaded = !self.normal.is_empty();
        let empty: &[Span] = &[];
        let rows = |b: usize, k: usize| {
            [
                if b > 0 { self.row(b - 1, k) } else { empty },
                if b < nj { self.row(b, k) } else { empty },
            ]
        };
        /// Pixel intervals `[lo, hi)` with the index of their first pixel's tap (slice-local).
        #[derive(Clone, Copy)]
        struct Interval {
            lo: u32,
            hi: u32,
            off: u32,
        }
        // Per slice: the runs (taps from their rows' starts; a missing row's stay 0, its base
        // being the zeros in front), their count per pair, each row's tap intervals
        // (`row_iv[row_first[j]..row_first[j + 1]]`), where its taps start (slice-local) and
        // the slice's taps.
        struct Pairs {
            counts: Vec<u32>,
            runs: Vec<PairRun>,
            row_iv: Vec<Interval>,
            row_first: Vec<u32>,
            row_base: Vec<u32>,
            taps: usize,
        }
        /// Finds, for pixel ranges in order of start, the tap of their first pixel in the one
        /// interval of a row that holds each.
        struct TapCursor<'a> {
            iv: &'a [Interval],
            q: usize,
        }
        impl<'a> TapCursor<'a> {
            /// Over row j's intervals, `row_iv[row_first[j]..row_first[j + 1]]`.
            fn new(row_iv: &'a [Interval], row_first: &[u32], j: usize) -> Self {
                let iv = &row_iv[row_first[j] as usize..row_first[j + 1] as usize];
                TapCursor { iv, q: 0 }
            }
            fn tap(&mut self, start: u32, len: u32) -> u32 {
                while self.iv[self.q].hi <= start {
                    self.q += 1;
                }
                let iv = self.iv[self.q];
                debug_assert!(iv.lo <= start && start + len <= iv.hi);
                iv.off + start - iv.lo
            }
        }
        let per_slice: Vec<Pairs> = (0..nk)
            .into_par_iter()
            .map(|k| {
                let mut p = Pairs {
                    counts: Vec::with_capacity(nj + 1),
                    runs: Vec::new(),
                    row_iv: Vec::new(),
                    row_first: Vec::with_capacity(nj + 1),
                    row_base: Vec::with_capacity(nj),
                    taps: 0,
                };
                for b in 0..=nj {
                    let rows = rows(b, k);
                    let before = p.runs.len();
                    // A span of voxels [s, e) feeds pixels s ..= e; the pixel intervals of
                    // both rows, merged, are the runs.
                    let span = |sp: &Span| (sp.start, sp.start + sp.len + 1);
                    merge_intervals(rows[0], rows[1], RUN_GAP, span, |lo, hi| {
                        // (n_i + 1 < 2^16, checked by `build`.)
                        p.runs.push(PairRun {
                            start: lo as u16,
                            len: (hi - lo) as u16,
                            taps: [0; 2],
                        })
                    });
                    p.counts.push((p.runs.len() - before) as u32);
                }
                // Row j's intervals: the runs of pairs j and j + 1 merged, in order.
                let mut first = vec![0usize; nj + 2];
                for b in 0..=nj {
                    first[b + 1] = first[b] + p.counts[b] as usize;
                }
                for j in 0..nj {
                    p.row_first.push(p.row_iv.len() as u32);
                    p.row_base.push(p.taps as u32);
                    let (a, c) = (
                        &p.runs[first[j]..first[j + 1]],
                        &p.runs[first[j + 1]..first[j + 2]],
                    );
                    let run = |r: &PairRun| (r.start.into(), (r.start + r.len).into());
                    merge_intervals(a, c, 0, run, |lo, hi| {
                        p.row_iv.push(Interval {
                            lo,
                            hi,
                            off: p.taps as u32,
                        });
                        p.taps += (hi - lo) as usize;
                    });
                }
                p.row_first.push(p.row_iv.len() as u32);
                // Each run lies inside one interval of each of its rows: point at its first
                // pixel there, from the row's first tap (a row's taps cover pixels 0 ..= n_i at
                // most, so the offset is 16-bit).
                for b in 0..=nj {
                    for (r, j) in [b.wrapping_sub(1), b].into_iter().enumerate() {
                        if j >= nj {
                            continue;
                        }
                        let mut at = TapCursor::new(&p.row_iv, &p.row_first, j);
                        for run in &mut p.runs[first[b]..first[b + 1]] {
                            let t = at.tap(run.start.into(), run.len.into()) - p.row_base[j];
                            debug_assert!(t + u32::from(run.len) <= ni as u32 + 1);
                            run.taps[r] = t as u16;
                        }
                    }
                }
                p
            })
            .collect();
        // The zeros every missing row's run points at (a run has at most n_i + 1 pixels), then
        // the slices' row taps.
        let zeros = ni + 1;
        let total = zeros + per_slice.iter().map(|p| p.taps).sum::<usize>();
        let mut taps = vec![[0u16; 2]; total];
        split_lengths(&mut taps[zeros..], per_slice.iter().map(|p| p.taps))
            .into_par_iter()
            .zip(per_slice.par_iter())
            .enumerate()
            .for_each(|(k, (taps, p))| {
                // Each span of row j lies inside one of its intervals: copy its voxels there.
                for j in 0..nj {
                    let mut at = TapCursor::new(&p.row_iv, &p.row_first, j);
                    for sp in self.row(j, k) {
                        let t0 = at.tap(sp.start, sp.len) as usize;
                        let (v0, n) = (sp.offset as usize, sp.len as usize);
                        for (i, t) in taps[t0..t0 + n].iter_mut().enumerate() {
                            t[0] = self.class[v0 + i];
                        }
                        if shaded {
                            for (i, t) in taps[t0..t0 + n].iter_mut().enumerate() {
                                t[1] = self.normal[v0 + i];
                            }
                        }
                    }
                }
            });
        let runs: usize = per_slice.iter().map(|p| p.runs.len()).sum();
        self.pair_start = Vec::with_capacity(nk * (nj + 1) + 1);
        self.pair_runs = Vec::with_capacity(runs);
        self.row_base = Vec::with_capacity(nk * (nj + 2));
        let mut tap0 = zeros as u32;
        for p in &per_slice {
            let mut start = self.pair_runs.len() as u32;
            for &c in &p.counts {
                self.pair_start.push(start);
                start += c;
            }
            self.pair_runs.extend_from_slice(&p.runs);
            self.row_base.push(0);
            self.row_base.extend(p.row_base.iter().map(|b| b + tap0));
            self.row_base.push(0);
            tap0 += p.taps as u32;
        }
        self.row_taps = taps;
        self.pair_start.push(self.pair_runs.len() as u32);
    }

    /// Whether the pair runs were built (exactly when n_i + 1 < 2^16; else
    /// [`RleVolume::pair_runs`] is empty and the compositor walks the rows' spans).
    pub fn has_pairs(&self) -> bool {
        !self.pair_start.is_empty()
    }

    /// The pixel runs of voxel rows (b − 1, b) of slice k, b = 0 ..= n_j (see [`PairRun`]),
    /// and where the two rows' taps start in [`RleVolume::row_taps`]. Empty without
    /// [`RleVolume::has_pairs`].
    #[inline]
    pub fn pair_runs(&self, b: usize, k: usize) -> (&[PairRun], [usize; 2]) {
        if !self.has_pairs() {
            return (&[], [0; 2]);
        }
        let r = k * (self.n[1] + 1) + b;
        let q = k * (self.n[1] + 2) + b;
        (
            &self.pair_runs[self.pair_start[r] as usize..self.pair_start[r + 1] as usize],
            [self.row_base[q] as usize, self.row_base[q + 1] as usize],
        )
    }

    /// The right-hand taps of the pair runs' pixels, row by row: with `(runs, base) =
    /// pair_runs(b, k)`, `row_taps()[base[r] + run.taps[r] + q]` is (class, normal) of voxel
    /// `run.start + q` of the run's row r (0: b − 1, 1: b), zero for a transparent voxel or a
    /// missing row (normals zero without shading).
    pub fn row_taps(&self) -> &[[u16; 2]] {
        &self.row_taps
    }

    /// The largest class index stored (0 when none).
    pub fn max_class(&self) -> u16 {
        self.max_index[0]
    }

    /// The largest normal index stored (0 when none).
    pub fn max_normal(&self) -> u16 {
        self.max_index[1]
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
            + self.pair_start.len() * 4
            + self.pair_runs.len() * std::mem::size_of::<PairRun>()
            + self.row_base.len() * 4
            + self.row_taps.len() * 4
    }
}
