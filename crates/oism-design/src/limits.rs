//! Size limits: the largest requests oism accepts, checked before any allocation (an
//! allocation failure aborts the process, and in Python the interpreter with it). They hold for
//! every caller — [`crate::minmax_lq`], [`crate::simulate::simulate_with`] and the bindings
//! alike — so the bindings only convert.
use oism_core::{Error, Result};

pub use crate::io::MAX_FILE_BYTES;
pub use crate::structured::MAX_ORDER;

/// Finest design grid (steps).
pub const MAX_GRID: usize = 10_000_000;
/// Most floats a design grid may make a design store (grid × (n² + n), 2 GiB).
pub const MAX_GRID_VALUES: f64 = (1u64 << 28) as f64;
/// Most iterations of the min-max search.
pub const MAX_ITERATIONS: usize = 10_000;
/// Most samples (steps) of one run: T/dt above this is refused before the loop starts (at
/// ~1 µs per sample that is already a quarter of an hour).
pub const MAX_STEPS: f64 = 1e9;
/// Most floats a run may record (2^29, 4 GiB): the recorded rows are reserved up front.
pub const MAX_RECORDED_VALUES: f64 = (1u64 << 29) as f64;
/// Most sines per run of a sweep.
pub const MAX_SINES: usize = 10_000;
/// Most channels of a γ signal's `bound(m)`.
pub const MAX_CHANNELS: usize = 1_000_000;

/// A design grid of `k` steps for a state of size n: at least `min` steps, at most
/// [`MAX_GRID`], storing at most [`MAX_GRID_VALUES`] floats.
pub fn check_grid(k: usize, n: usize, min: usize) -> Result<()> {
    if k < min {
        return Err(Error::value(
            "grid",
            format!("grid of {k} steps is too coarse (at least {min})"),
        ));
    }
    if k > MAX_GRID {
        return Err(Error::value(
            "grid",
            format!("grid of {k} steps is too fine (at most {MAX_GRID})"),
        ));
    }
    let values = (k as f64 + 1.0) * ((n * n + n) as f64);
    if values > MAX_GRID_VALUES {
        return Err(Error::value(
            "grid",
            format!(
                "grid of {k} steps for n = {n} would store {values:.3e} floats (at most {MAX_GRID_VALUES:.3e}); use a coarser grid"
            ),
        ));
    }
    Ok(())
}

/// At most [`MAX_ITERATIONS`] iterations of the min-max search.
pub fn check_iterations(k: usize) -> Result<()> {
    if k > MAX_ITERATIONS {
        return Err(Error::value(
            "max_iterations",
            format!("must be <= {MAX_ITERATIONS}, got {k}"),
        ));
    }
    Ok(())
}

/// The length of a run before it starts: `T/dt` samples at most [`MAX_STEPS`], and (if it
/// records, every `record_every`-th sample of the `width` recorded floats per sample) at most
/// [`MAX_RECORDED_VALUES`] recorded floats.
pub fn check_run(horizon: f64, dt: f64, record_every: Option<usize>, width: usize) -> Result<()> {
    if !(horizon.is_finite() && horizon >= dt) {
        return Err(Error::value(
            "T",
            format!("must be finite and >= dt = {dt} (at least one step), got {horizon}"),
        ));
    }
    let steps = (horizon / dt).round();
    if steps.is_nan() || steps > MAX_STEPS {
        return Err(Error::value(
            "T",
            format!(
                "T = {horizon} with dt = {dt} is {steps:.3e} samples (at most {MAX_STEPS:e} per run)"
            ),
        ));
    }
    if let Some(k) = record_every {
        let rows = (steps / k.max(1) as f64).floor() + 2.0;
        let values = rows * (width as f64 + 1.0);
        if values > MAX_RECORDED_VALUES {
            return Err(Error::value(
                "record_every",
                format!(
                    "recording every {k}-th of {steps:.3e} samples would keep {values:.3e} floats (at most {MAX_RECORDED_VALUES:.3e}); raise record_every"
                ),
            ));
        }
    }
    Ok(())
}

/// A count `k` named `name` in `[1, max]`.
pub fn check_count(name: &str, k: i64, max: usize) -> Result<usize> {
    if k < 1 || k as u64 > max as u64 {
        return Err(Error::value(
            name,
            format!("must be in [1, {max}], got {k}"),
        ));
    }
    Ok(k as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_limit_is_a_named_error() {
        assert!(check_grid(24, 3, 24).is_ok());
        for (r, name) in [
            (check_grid(10, 3, 24), "grid"),
            (check_grid(MAX_GRID + 1, 1, 24), "grid"),
            (check_grid(1_000_000, 1000, 24), "grid"),
            (check_iterations(MAX_ITERATIONS + 1), "max_iterations"),
            (check_run(1e9, 1e-9, None, 0), "T"),
            (check_run(1.0, 1e-8, Some(1), 100), "record_every"),
            (check_count("k", 0, MAX_SINES).map(|_| ()), "k"),
        ] {
            match r {
                Err(Error::Value { name: n, .. }) => assert_eq!(n, name),
                other => panic!("{name}: {other:?}"),
            }
        }
    }
}
