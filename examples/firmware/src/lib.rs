//! A firmware control task on a controller exported by `oism export --rust` (docs/embedded.md).
//!
//! `controller.rs` is the paper's example (examples/paper.toml: dt = 1e-4, q = 1, μ = 2),
//! exported in f32; `tests/test_export.py` regenerates it and fails when it is not current.
//! Nothing here allocates: the tables are `static`, the state lives in a caller's array of
//! `STATE_LEN` scalars (a `static mut` or a stack array on a real target), and the crate is
//! `no_std` with no global allocator (std only for the host test harness).
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]

/// The exported controller: `CONTROLLER`, `STATE_LEN`, `N`, `M`, `P`, `X0`, `X_TILDE0`.
#[allow(clippy::all, clippy::excessive_precision, missing_docs)]
pub mod controller {
    include!("controller.rs");
}

use controller::{CONTROLLER, M, P, STATE_LEN};
use oism_core::embedded::{State, StepError};

/// The control task: the loop's state over the caller's storage and the sample counter.
pub struct ControlTask<'s> {
    state: State<'s, f32>,
    k: usize,
}

impl<'s> ControlTask<'s> {
    /// Starts the task from the first measurement `y0` (validates the tables once).
    pub fn start(storage: &'s mut [f32; STATE_LEN], y0: &[f32; P]) -> Result<Self, StepError> {
        let state = State::new(&CONTROLLER, storage, y0, Some(&controller::X_TILDE0))?;
        Ok(ControlTask { state, k: 0 })
    }

    /// One sample, at the timer tick `k·dt`: the measured `y` in, the `u` to hold until the
    /// next tick out.
    pub fn sample(&mut self, y: &[f32; P]) -> Result<[f32; M], StepError> {
        let mut u = [0.0f32; M];
        CONTROLLER.step(&mut self.state, self.k, y, &mut u)?;
        self.k += 1;
        Ok(u)
    }

    /// The current estimate x̂ (n̄).
    pub fn x_hat(&self) -> &[f32] {
        self.state.x_hat()
    }
}

/// What the main loop of a target does: wait for the tick, read the sensors, step, write the
/// actuators — `samples` times (a target loops forever). Returns the samples done; a
/// divergence stops it with its error (the actuators should then go to a safe state).
pub fn run(
    storage: &mut [f32; STATE_LEN],
    mut read_sensors: impl FnMut(usize) -> [f32; P],
    mut write_actuators: impl FnMut(&[f32; M]),
    samples: usize,
) -> Result<usize, StepError> {
    let y0 = read_sensors(0);
    let mut task = ControlTask::start(storage, &y0)?;
    for k in 0..samples {
        // The first step sees the y(0) the state was started from (s(0) = 0 exactly).
        let y = if k == 0 { y0 } else { read_sensors(k) };
        let u = task.sample(&y)?;
        write_actuators(&u);
    }
    Ok(samples)
}

#[cfg(not(test))]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    // panic = "abort": the step itself does not panic on tables that validate.
    loop {}
}

#[cfg(test)]
mod tests {
    use super::controller::{CONTROLLER, N, X0};
    use super::*;

    /// The plants of the tables (x' = A x + B u + d), advanced by fine Euler steps in f64.
    fn advance(x: &mut [f64; N], u: &[f32; M], dt: f64) {
        let pl = &CONTROLLER.plant;
        let sub = 20;
        let h = dt / sub as f64;
        for _ in 0..sub {
            let mut dx = [0.0f64; N];
            let mut at = 0;
            for a in 0..pl.x_offsets.len() - 1 {
                let (o, e) = (pl.x_offsets[a], pl.x_offsets[a + 1]);
                let na = e - o;
                for i in 0..na {
                    for j in 0..na {
                        dx[o + i] += pl.a_blocks[at + i * na + j] as f64 * x[o + j];
                    }
                }
                at += na * na;
            }
            for i in 0..N {
                for j in 0..M {
                    dx[i] += pl.b[i * M + j] as f64 * u[j] as f64;
                }
                dx[i] += CONTROLLER.d.values[i] as f64;
            }
            for i in 0..N {
                x[i] += h * dx[i];
            }
        }
    }

    fn output(x: &[f64; N]) -> [f32; P] {
        let pl = &CONTROLLER.plant;
        let mut y = [0.0f32; P];
        let mut at = 0;
        for a in 0..pl.x_offsets.len() - 1 {
            let (o, e) = (pl.x_offsets[a], pl.x_offsets[a + 1]);
            let (q, r) = (pl.y_offsets[a], pl.y_offsets[a + 1]);
            let na = e - o;
            for i in 0..r - q {
                let mut s = 0.0;
                for j in 0..na {
                    s += pl.c_blocks[at + i * na + j] as f64 * x[o + j];
                }
                y[q + i] = s as f32;
            }
            at += (r - q) * na;
        }
        y
    }

    /// The exported f32 loop steers the paper's plants from x(0): the estimate converges and
    /// the state stays bounded by |x(0)| over the horizon (d = [0, 0, 0.2] keeps it off zero:
    /// oism's f64 simulator ends at |x(T)| = 1.251 from 1.658).
    #[test]
    fn the_exported_loop_regulates_the_paper_plants() {
        let dt = CONTROLLER.dt as f64;
        let steps = (CONTROLLER.horizon as f64 / dt).round() as usize;
        let mut storage = [0.0f32; STATE_LEN];
        let mut x = X0.map(f64::from);
        let mut task = ControlTask::start(&mut storage, &output(&x)).unwrap();
        let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
        let x0 = norm(&x);
        let mut late_error = 0.0f64;
        for k in 0..steps {
            let u = task.sample(&output(&x)).unwrap();
            if k as f64 * dt > 0.5 {
                let e: Vec<f64> = x
                    .iter()
                    .zip(task.x_hat())
                    .map(|(a, b)| a - *b as f64)
                    .collect();
                late_error = late_error.max(norm(&e));
            }
            advance(&mut x, &u, dt);
        }
        // Euler plant vs the exactly sampled model and f32 tables: small, not zero.
        assert!(
            late_error < 1e-2,
            "max |x - x_hat| after 0.5 s = {late_error}"
        );
        assert!(
            norm(&x) < 0.8 * x0,
            "|x(T)| = {} from |x(0)| = {x0}",
            norm(&x)
        );
    }

    #[test]
    fn run_steps_and_refuses_bad_data() {
        let mut storage = [0.0f32; STATE_LEN];
        let x = X0.map(f64::from);
        let mut us = 0;
        let done = run(&mut storage, |_| output(&x), |_| us += 1, 100).unwrap();
        assert_eq!((done, us), (100, 100));
        let mut storage = [0.0f32; STATE_LEN];
        let mut task = ControlTask::start(&mut storage, &output(&x)).unwrap();
        let mut y = output(&x);
        y[0] = f32::NAN;
        assert!(matches!(task.sample(&y), Err(StepError::NotFinite { .. })));
    }
}
