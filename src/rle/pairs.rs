//! The row pairs' pixel runs and the rows' taps they point into, built slice by slice:
//! the runs of each pair of neighbouring rows ([`slice_pairs`]), the rows' tap intervals
//! they point into, then the taps themselves and the whole volume's arrays
//! ([`RleVolume::build_pairs`]).

use rayon::prelude::*;

use super::{merge_intervals, split_lengths, PairRun, RleVolume, Span, RUN_GAP};

/// Pixel intervals `[lo, hi)` with the index of their first pixel's tap (slice-local).
#[derive(Clone, Copy)]
struct Interval {
    lo: u32,
    hi: u32,
    off: u32,
}

/// One slice's pairs: the runs (taps from their rows' starts; a missing row's stay 0, its base
/// being the zeros in front), their count per pair, each row's tap intervals
/// (`row_iv[row_first[j]..row_first[j + 1]]`), where its taps start (slice-local) and the
/// slice's taps.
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

/// Slice k's pair runs, its rows' tap intervals, and each run's taps in both its rows.
fn slice_pairs(rle: &RleVolume, k: usize) -> Pairs {
    let [ni, nj, _] = rle.n;
    let empty: &[Span] = &[];
    let rows = |b: usize, k: usize| {
        [
            if b > 0 { rle.row(b - 1, k) } else { empty },
            if b < nj { rle.row(b, k) } else { empty },
        ]
    };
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
}

impl RleVolume {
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
    /// both rows' intervals (a missing row at the zeros in front of its slice's taps). Each
    /// voxel is then stored once, not once per pair (half the bytes a frame reads), and the
    /// compositor reads row j for scanline pair (j − 1, j) and again, from the cache, for the
    /// next one.
    pub(super) fn build_pairs(&mut self, progress: &(dyn Fn(f64) + Sync)) {
        let [ni, nj, nk] = self.n;
        let shaded = !self.normal.is_empty();
        let done = std::sync::atomic::AtomicUsize::new(0);
        let per_slice: Vec<Pairs> = (0..nk)
            .into_par_iter()
            .map(|k| {
                let p = slice_pairs(self, k);
                let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                progress(d as f64 / nk as f64);
                p
            })
            .collect();
        // Each slice's taps: the zeros its missing rows' runs point at (a run has at most
        // n_i + 1 pixels), then its rows' taps.
        let zeros = ni + 1;
        let total = per_slice.iter().map(|p| zeros + p.taps).sum::<usize>();
        let mut taps = vec![[0u16; 2]; total];
        split_lengths(&mut taps, per_slice.iter().map(|p| zeros + p.taps))
            .into_par_iter()
            .zip(per_slice.par_iter())
            .enumerate()
            .for_each(|(k, (taps, p))| {
                let taps = &mut taps[zeros..];
                // Each span of row j lies inside one of its intervals: copy its voxels there.
                let vb = self.voxel_base(k);
                for j in 0..nj {
                    let mut at = TapCursor::new(&p.row_iv, &p.row_first, j);
                    for sp in self.row(j, k) {
                        let t0 = at.tap(sp.start, sp.len) as usize;
                        let (v0, n) = (vb + sp.offset as usize, sp.len as usize);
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
        // Each slice's pair starts and row bases count from its own first run and tap.
        let runs: usize = per_slice.iter().map(|p| p.runs.len()).sum();
        self.pair_start = Vec::with_capacity(nk * (nj + 2));
        self.pair_runs = Vec::with_capacity(runs);
        self.row_base = Vec::with_capacity(nk * (nj + 2));
        let mut tap0 = 0;
        for (base, p) in self.base.iter_mut().zip(&per_slice) {
            (base.run, base.tap) = (self.pair_runs.len(), tap0);
            let mut start = 0u32;
            for &c in &p.counts {
                self.pair_start.push(start);
                start += c;
            }
            self.pair_start.push(start);
            self.pair_runs.extend_from_slice(&p.runs);
            self.row_base.push(0);
            self.row_base
                .extend(p.row_base.iter().map(|b| b + zeros as u32));
            self.row_base.push(0);
            tap0 += zeros + p.taps;
        }
        if let Some(end) = self.base.last_mut() {
            (end.run, end.tap) = (self.pair_runs.len(), tap0);
        }
        self.row_taps = taps;
    }
}
