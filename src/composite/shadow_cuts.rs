//! Where the shadowed compositor cuts its scanlines into bands: at the rows that would have
//! split the frame before this one into equal times.
//!
//! A shadowed band cannot be shared out once it has started (it carries its own shadow-buffer
//! rows through every slice, and more bands composite more of those rows twice), so there is
//! one band per thread and the frame lasts as long as its slowest band. Bands of equal rows
//! are far from equal work: the volume is not spread evenly over the scanlines, and the light
//! rows a band composites follow the light's shear, not the image's. No count of voxels or rows
//! predicted the bands' times well enough; their times do, and consecutive frames (a turntable,
//! a drag in the viewer, supersampling's phases) differ little. So each frame's cuts are
//! where the last frame's band times, spread evenly over each band's rows, add up to equal
//! shares, moved half way from the last cuts so that one disturbed band (the machine's
//! other work) does not throw the next frame's cuts far. The image does not depend on the cuts
//! (each band composites exactly what one band would), only the time does.

use std::sync::Mutex;
use std::time::Duration;

/// The band cuts of the last shadowed frame and what they were for; kept by the renderer from
/// frame to frame. The first frame, a new principal axis or a new number of threads cut
/// evenly.
#[derive(Debug, Default)]
pub struct BandCuts {
    last: Mutex<Option<Cuts>>,
}

#[derive(Clone, Debug)]
struct Cuts {
    /// The principal axis and the number of bands the cuts were made for.
    key: (usize, usize),
    /// The inner boundaries, as fractions of the content's rows, increasing in (0, 1).
    at: Vec<f64>,
}

impl BandCuts {
    /// The boundaries of `bands` bands over the rows `lo .. hi`: `lo = r[0] ≤ r[1] ≤ … ≤
    /// r[bands] = hi`, each band at least one row while there are rows enough.
    pub(super) fn rows(&self, axis: usize, bands: usize, lo: usize, hi: usize) -> Vec<usize> {
        let bands = bands.max(1);
        let last = self.last.lock().ok().and_then(|c| c.clone());
        let at = match last {
            Some(c) if c.key == (axis, bands) => c.at,
            _ => (1..bands).map(|i| i as f64 / bands as f64).collect(),
        };
        let n = hi.saturating_sub(lo);
        let mut r = Vec::with_capacity(bands + 1);
        r.push(lo);
        for (i, &a) in at.iter().enumerate() {
            let prev = *r.last().unwrap_or(&lo);
            // At least one row for this band and for each band after it, where there are rows.
            let least = (prev + 1).min(hi);
            let most = hi.saturating_sub(bands - 1 - i).max(least);
            let x = lo + (a * n as f64).round() as usize;
            r.push(x.clamp(least, most));
        }
        r.push(hi);
        r
    }

    /// Records the times of the bands cut at `rows` (as [`BandCuts::rows`] gave them), for the
    /// next frame on the same axis.
    pub(super) fn record(&self, axis: usize, rows: &[usize], times: &[Duration]) {
        let bands = times.len();
        if bands < 2 || rows.len() != bands + 1 {
            return;
        }
        let (lo, hi) = (rows[0], rows[bands]);
        let t: Vec<f64> = times.iter().map(Duration::as_secs_f64).collect();
        let total: f64 = t.iter().sum();
        if hi <= lo + 1 || total <= 0.0 {
            return;
        }
        let n = (hi - lo) as f64;
        // Each inner cut moves half way from where it was to the row at which the cumulative
        // time, linear within each band, reaches i / bands.
        let mut at = Vec::with_capacity(bands - 1);
        let (mut band, mut before) = (0, 0.0);
        for i in 1..bands {
            let goal = total * i as f64 / bands as f64;
            while band + 1 < bands && before + t[band] < goal {
                before += t[band];
                band += 1;
            }
            let share = if t[band] > 0.0 {
                ((goal - before) / t[band]).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let row = rows[band] as f64 + share * (rows[band + 1] - rows[band]) as f64;
            let (old, even) = ((rows[i] - lo) as f64 / n, (row - lo as f64) / n);
            at.push(old + 0.5 * (even - old));
        }
        let Ok(mut last) = self.last.lock() else {
            return;
        };
        *last = Some(Cuts {
            key: (axis, bands),
            at,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: &[f64]) -> Vec<Duration> {
        v.iter()
            .map(|&x| Duration::from_secs_f64(x / 1e3))
            .collect()
    }

    #[test]
    fn the_first_frame_and_a_new_axis_cut_evenly() {
        let c = BandCuts::default();
        assert_eq!(c.rows(2, 2, 10, 110), vec![10, 60, 110]);
        c.record(2, &[10, 60, 110], &ms(&[3.0, 1.0]));
        assert_ne!(c.rows(2, 2, 10, 110), vec![10, 60, 110]);
        assert_eq!(c.rows(1, 2, 10, 110), vec![10, 60, 110]);
        assert_eq!(c.rows(2, 3, 0, 90), vec![0, 30, 60, 90]);
    }

    /// A band three times as slow as the other moves the cut half way to where the times,
    /// spread evenly over each band's rows, are equal; repeated, the cuts converge there.
    #[test]
    fn the_cut_moves_half_way_to_equal_times() {
        let c = BandCuts::default();
        c.record(0, &[0, 50, 100], &ms(&[3.0, 1.0]));
        // Equal times at 2/3 of the first band: row 33.3; half way from 50: 41.7.
        assert_eq!(c.rows(0, 2, 0, 100), vec![0, 42, 100]);
        // Repeated with times that follow the rows, the cut converges on the even one.
        let density = |r: f64| if r < 50.0 { 3.0 } else { 1.0 };
        let mut rows = c.rows(0, 2, 0, 100);
        for _ in 0..20 {
            let t = |a: usize, b: usize| (a..b).map(|r| density(r as f64)).sum::<f64>();
            c.record(0, &rows, &ms(&[t(0, rows[1]), t(rows[1], 100)]));
            rows = c.rows(0, 2, 0, 100);
        }
        assert!((rows[1] as i64 - 33).abs() <= 1, "{rows:?}");
    }

    #[test]
    fn every_band_keeps_a_row_and_the_cuts_stay_in_order() {
        let c = BandCuts::default();
        c.record(0, &[0, 1, 2, 3, 100], &ms(&[0.0, 0.0, 0.0, 9.0]));
        for (lo, hi) in [(0, 100), (5, 9), (5, 6), (7, 7)] {
            let r = c.rows(0, 4, lo, hi);
            assert_eq!(r.len(), 5);
            assert_eq!((r[0], r[4]), (lo, hi));
            assert!(r.windows(2).all(|w| w[0] <= w[1]), "{r:?}");
            if hi - lo >= 4 {
                assert!(r.windows(2).all(|w| w[0] < w[1]), "{r:?}");
            }
        }
        // Zero or mismatched times leave the cuts alone.
        let before = c.rows(0, 4, 0, 100);
        c.record(0, &before, &ms(&[0.0, 0.0, 0.0, 0.0]));
        c.record(0, &before, &ms(&[1.0, 1.0]));
        assert_eq!(c.rows(0, 4, 0, 100), before);
    }
}
