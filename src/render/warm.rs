//! Keeping rayon's threads awake across a frame.
//!
//! A frame is a few parallel stages (shading table, compositing bands, warp rows) with short
//! sequential steps between them, and frames follow each other closely. Between two stages
//! rayon's idle threads spin only briefly, then sleep, and waking a sleeping thread can cost
//! as much as a small frame's whole parallel gain (figures in `docs/performance.md`). So, when
//! a renderer is asked to ([`crate::Renderer::set_thread_spin`]), as OpenMP runtimes do by
//! default (an active wait policy), `touch` keeps one task per other thread polling for work
//! ([`rayon::yield_now`], which runs any job it finds) until the given time after the last
//! touch; then the tasks end and the threads sleep as usual. With one thread nothing is
//! spawned. The polling tasks never touch the image, so results do not change.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The polling time the CLI and the benchmarks use (see `docs/performance.md`).
pub const SPIN: Duration = Duration::from_millis(2);

static EPOCH: OnceLock<Instant> = OnceLock::new();
/// Nanoseconds since `EPOCH` until which the spinning tasks poll.
static DEADLINE: AtomicU64 = AtomicU64::new(0);
/// Spinning tasks alive.
static SPINNERS: AtomicUsize = AtomicUsize::new(0);

fn now() -> u64 {
    EPOCH.get_or_init(Instant::now).elapsed().as_nanos() as u64
}

/// Extends the polling deadline to `polling` from now and, unless they are still polling,
/// starts a polling task on every other thread of the current pool.
pub(crate) fn touch(polling: Duration) {
    let threads = rayon::current_num_threads();
    if threads < 2 || polling.is_zero() {
        return;
    }
    DEADLINE.fetch_max(now() + polling.as_nanos() as u64, Ordering::Relaxed);
    if SPINNERS
        .compare_exchange(0, threads, Ordering::Relaxed, Ordering::Relaxed)
        .is_ok()
    {
        let me = rayon::current_thread_index();
        // One task per thread of the pool; the calling thread's returns at once (it has
        // its own work to do).
        rayon::spawn_broadcast(move |ctx| {
            if Some(ctx.index()) != me {
                spin();
            }
            SPINNERS.fetch_sub(1, Ordering::Relaxed);
        });
    }
}

/// Polls for work (running any job found) until the deadline.
fn spin() {
    while now() < DEADLINE.load(Ordering::Relaxed) {
        if rayon::yield_now() != Some(rayon::Yield::Executed) {
            std::hint::spin_loop();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polling_tasks_start_with_two_threads_and_end_after_the_deadline() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let spin = SPIN;
        let t0 = Instant::now();
        pool.install(|| touch(spin));
        // The other thread's task polls until the deadline, SPIN after the touch.
        let alive = SPINNERS.load(Ordering::Relaxed);
        assert!(alive >= 1 || t0.elapsed() >= spin);
        let t = Instant::now();
        while SPINNERS.load(Ordering::Relaxed) > 0 {
            assert!(
                t.elapsed() < spin * 500 + Duration::from_millis(100),
                "polling tasks still alive long after the deadline"
            );
            std::thread::sleep(spin / 4);
        }
    }
}
