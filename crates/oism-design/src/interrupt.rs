//! Cancelling long work (Ctrl-C in Python) without changing any signature.
//!
//! A caller installs a *check* (`Fn() -> bool`, true = stop) for the duration of a call with
//! [`with_check`]; the long loops (the simulator's samples, the Riccati sweeps and the nominal
//! motions, the min-max iterations, the tuning's grids, the sweep's runs) call [`poll`], which
//! looks at the clock every [`STRIDE`] calls and runs the check when [`INTERVAL`] has passed
//! since the last one. Once the check says stop, every later poll on that call fails with
//! [`Error::Interrupted`] (sticky), so a loop that swallows one error still stops at its next
//! poll. Without a check installed, `poll` is one thread-local read.
//!
//! The check is ambient (a thread-local of the calling thread) rather than a parameter so
//! that pure Rust callers keep their signatures and nothing is threaded through a dozen
//! internal functions. The check runs only on the thread that installed it (the Python
//! bindings' check takes the GIL and calls `PyErr_CheckSignals`, which only acts on the main
//! thread); parallel work ([`parallel`]) runs on a helper thread while the calling thread keeps
//! running the check, and the workers watch a shared stop flag.
//!
//! ```
//! use std::sync::atomic::{AtomicBool, Ordering};
//! use std::sync::Arc;
//! use oism_design::interrupt::{poll, with_check};
//! let cancel = Arc::new(AtomicBool::new(true));
//! let c = cancel.clone();
//! let r = with_check(Arc::new(move || c.load(Ordering::Relaxed)), || {
//!     loop {
//!         poll()?; // fails within INTERVAL of the check saying stop
//!     }
//!     #[allow(unreachable_code)]
//!     Ok::<(), oism_design::Error>(())
//! });
//! assert_eq!(r, Err(oism_design::Error::Interrupted));
//! ```
use oism_core::{Error, Result};
use std::cell::{Cell, RefCell};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A cancellation check: true means stop.
pub type Check = Arc<dyn Fn() -> bool + Send + Sync>;

/// The least time between two runs of the check (the issue's bound is 0.1 s between checks
/// and 1 s to the error; 20 ms leaves room for a slow step between polls).
pub const INTERVAL: Duration = Duration::from_millis(20);

/// Polls between two looks at the clock (a poll costs ~1 ns; a clock read ~20 ns).
pub const STRIDE: u32 = 16;

struct Context {
    /// The check (None on a worker thread, which only watches `stop`).
    check: Option<Check>,
    stop: Arc<AtomicBool>,
    last: Instant,
    ticks: u32,
}

thread_local! {
    static CURRENT: RefCell<Option<Context>> = const { RefCell::new(None) };
    /// Whether `CURRENT` holds a context: [`poll`]'s fast path, one plain thread-local load
    /// (a `Cell<bool>` has no destructor, so no lazy registration to check, and no borrow flag).
    static ACTIVE: Cell<bool> = const { Cell::new(false) };
}

/// Restores the previous context when the scope ends (also on a panic).
struct Restore(Option<Context>);

impl Drop for Restore {
    fn drop(&mut self) {
        let prev = self.0.take();
        ACTIVE.with(|a| a.set(prev.is_some()));
        CURRENT.with(|c| *c.borrow_mut() = prev);
    }
}

fn install<T>(ctx: Context, f: impl FnOnce() -> T) -> T {
    let prev = CURRENT.with(|c| c.borrow_mut().replace(ctx));
    ACTIVE.with(|a| a.set(true));
    let _restore = Restore(prev);
    f()
}

/// Runs `f` with `check` installed on this thread: [`poll`] inside it fails with
/// [`Error::Interrupted`] within [`INTERVAL`] (plus [`STRIDE`] loop steps) of the check
/// returning true; the first check runs at the first look at the clock.
pub fn with_check<T>(check: Check, f: impl FnOnce() -> T) -> T {
    install(
        Context {
            check: Some(check),
            stop: Arc::new(AtomicBool::new(false)),
            // Due at once: the first clock look (after STRIDE polls) runs the check.
            last: Instant::now()
                .checked_sub(INTERVAL)
                .unwrap_or_else(Instant::now),
            ticks: 0,
        },
        f,
    )
}

fn look(ctx: &mut Context, now: bool) -> Result<()> {
    if ctx.stop.load(Ordering::Relaxed) {
        return Err(Error::Interrupted);
    }
    if let Some(check) = &ctx.check {
        ctx.ticks = ctx.ticks.wrapping_add(1);
        if !now && !ctx.ticks.is_multiple_of(STRIDE) {
            return Ok(());
        }
        let t = Instant::now();
        if now || t.duration_since(ctx.last) >= INTERVAL {
            ctx.last = t;
            if check() {
                ctx.stop.store(true, Ordering::Relaxed);
                return Err(Error::Interrupted);
            }
        }
    }
    Ok(())
}

/// For the inner loops: `Err(Interrupted)` once the installed check has said stop (run at
/// most every [`INTERVAL`]); `Ok` when no check is installed.
#[inline]
pub fn poll() -> Result<()> {
    if !ACTIVE.with(Cell::get) {
        return Ok(());
    }
    CURRENT.with(|c| match c.borrow_mut().as_mut() {
        None => Ok(()),
        Some(ctx) => look(ctx, false),
    })
}

/// For coarse loops (one pass is long): runs the check now.
pub fn poll_now() -> Result<()> {
    CURRENT.with(|c| match c.borrow_mut().as_mut() {
        None => Ok(()),
        Some(ctx) => look(ctx, true),
    })
}

/// True once the installed check has said stop (no check run).
pub fn stopped() -> bool {
    CURRENT.with(|c| {
        c.borrow()
            .as_ref()
            .is_some_and(|ctx| ctx.stop.load(Ordering::Relaxed))
    })
}

/// What a parallel task runs under: the calling thread's stop flag, if it has a check.
#[derive(Clone)]
pub struct Worker(Option<Arc<AtomicBool>>);

impl Worker {
    /// Runs `f` (on any thread) with [`poll`] watching the stop flag.
    pub fn run<T>(&self, f: impl FnOnce() -> T) -> T {
        match &self.0 {
            None => f(),
            Some(stop) => install(
                Context {
                    check: None,
                    stop: stop.clone(),
                    last: Instant::now(),
                    ticks: 0,
                },
                f,
            ),
        }
    }
}

/// Runs parallel work `f` (e.g. a rayon iterator whose tasks each run inside
/// [`Worker::run`]). Without a check on this thread, `f` runs here. With one, `f` runs on a
/// helper thread while this thread runs the check every [`INTERVAL`]; when it says stop, the
/// workers' polls fail and `f`'s error is returned.
pub fn parallel<T: Send>(f: impl FnOnce(&Worker) -> Result<T> + Send) -> Result<T> {
    let (check, stop) = match CURRENT.with(|c| {
        c.borrow()
            .as_ref()
            .and_then(|ctx| ctx.check.clone().map(|k| (k, ctx.stop.clone())))
    }) {
        None => return f(&Worker(None)),
        Some(cs) => cs,
    };
    // Checked once before any work, as a loop's first clock look would.
    if stop.load(Ordering::Relaxed) || check() {
        stop.store(true, Ordering::Relaxed);
        return Err(Error::Interrupted);
    }
    let worker = Worker(Some(stop.clone()));
    let out = std::thread::scope(|s| {
        let h = s.spawn(|| worker.run(|| f(&worker)));
        while !h.is_finished() {
            std::thread::sleep(INTERVAL / 2);
            if !stop.load(Ordering::Relaxed) && check() {
                stop.store(true, Ordering::Relaxed);
            }
        }
        h.join()
    });
    match out {
        Ok(r) => {
            if stop.load(Ordering::Relaxed) {
                return Err(Error::Interrupted);
            }
            r
        }
        Err(panic) => std::panic::resume_unwind(panic),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    #[test]
    fn no_check_never_stops() {
        for _ in 0..1000 {
            assert!(poll().is_ok());
        }
        assert!(poll_now().is_ok());
        assert!(!stopped());
    }

    #[test]
    fn the_check_runs_on_a_wall_clock_cadence_and_stops_for_good() {
        let calls = Arc::new(AtomicUsize::new(0));
        let c = calls.clone();
        let t0 = Instant::now();
        let mut polls = 0usize;
        let r: Result<()> = with_check(
            Arc::new(move || {
                c.fetch_add(1, Ordering::Relaxed);
                t0.elapsed() > Duration::from_millis(100)
            }),
            || loop {
                polls += 1;
                poll()?;
            },
        );
        assert_eq!(r, Err(Error::Interrupted));
        let n = calls.load(Ordering::Relaxed);
        // At most one check per STRIDE polls (and per INTERVAL), not one per poll.
        assert!(
            n >= 1 && n <= polls / STRIDE as usize,
            "{n} checks in {polls} polls"
        );
        // Outside the scope nothing is installed any more.
        assert_eq!(poll(), Ok(()), "outside the scope");
    }

    #[test]
    fn parallel_work_stops_when_the_calling_threads_check_says_so() {
        use rayon::prelude::*;
        let t0 = Instant::now();
        let r: Result<Vec<u64>> = with_check(
            Arc::new(move || t0.elapsed() > Duration::from_millis(50)),
            || {
                parallel(|w| {
                    (0..4u64)
                        .into_par_iter()
                        .map(|i| {
                            w.run(|| loop {
                                poll()?;
                                if i == u64::MAX {
                                    return Ok(i);
                                }
                            })
                        })
                        .collect()
                })
            },
        );
        assert_eq!(r, Err(Error::Interrupted));
        // Without a check, parallel work runs as usual.
        let ok: Result<Vec<u64>> =
            parallel(|w| (0..4u64).into_par_iter().map(|i| w.run(|| Ok(i))).collect());
        assert_eq!(ok, Ok(vec![0, 1, 2, 3]));
    }
}
