//! The closed loop of the firmware step ([`oism_core::embedded`]) in its own scalar (f32 or
//! f64), with the same exact plant simulator, γ and cost as [`simulate_with`](super::simulate_with):
//! y is rounded to the scalar before each step and u widened back to f64 for the plant.
//! With f64 tables the run reproduces `simulate_with`'s (the tests compare them sample by
//! sample); with f32 it measures what single precision costs (examples/f32_study.rs).
use super::summary::CostSum;
use super::{CostWeights, Gamma, PlantSim};
use oism_core::embedded::{self, Real, StepError, Tables};
use oism_core::{Controller, Error, Result};

/// Summary of a run of [`simulate_embedded`] (the numbers of [`super::Summary`] it has).
#[derive(Clone, Debug, Default)]
pub struct EmbeddedRun {
    /// Samples stepped.
    pub steps: usize,
    /// The designed convergence time t_c of the finite-time observer (s).
    pub t_c: f64,
    /// max |x − x̂| over t ≥ t_c.
    pub converged_error: f64,
    /// max |x| over the run.
    pub max_state: f64,
    /// max |s| over the run.
    pub max_abs_s: f64,
    /// max β(t)·dt over the run.
    pub max_beta_dt: f64,
    /// The worst plant's cost `½∫(x'Qx + u0'Ru0) + ½x(T)'Gx(T)` (as [`super::Summary::worst_cost`]),
    /// when weights are given and the run did not diverge.
    pub worst_cost: Option<f64>,
    /// The time at which the finite-time observer fell back to its prior (s), if it did.
    pub fallback_time: Option<f64>,
    /// The divergence that stopped the run: the step's, or the plant's state (`"x"`) non-finite
    /// or above the divergence limit.
    pub diverged: Option<StepError>,
    /// The outputs the controller saw, in its scalar (p̄ per sample), when asked for (to
    /// replay them, e.g. for timing the step alone).
    pub outputs: Vec<f64>,
}

/// Runs the embedded loop of `tables` (made from `ctrl`, e.g. by `ctrl.embedded::<T>()`) on
/// `ctrl`'s plants from the true `x0` for `horizon` seconds. `on_sample(j, x, state)` sees each
/// sample after its step. `keep_outputs` fills [`EmbeddedRun::outputs`].
pub fn simulate_embedded<T: Real>(
    ctrl: &Controller,
    tables: &Tables<'_, T>,
    x0: &[f64],
    gamma: &Gamma,
    horizon: f64,
    costs: Option<&CostWeights>,
    keep_outputs: bool,
    mut on_sample: impl FnMut(usize, &[f64], &embedded::State<'_, T>),
) -> Result<EmbeddedRun> {
    let plant = ctrl.plant();
    let (n, p, m) = (plant.n(), plant.p(), plant.m());
    if (tables.n, tables.m, tables.p) != (n, m, p) {
        return Err(Error::shape(
            "tables",
            format!("n̄ = {n}, m = {m}, p̄ = {p}"),
            format!("n̄ = {}, m = {}, p̄ = {}", tables.n, tables.m, tables.p),
        ));
    }
    gamma.validate(m, n)?;
    if !(horizon.is_finite() && horizon >= 0.0) {
        return Err(Error::value(
            "horizon",
            format!("{horizon} must be finite and >= 0"),
        ));
    }
    let dt = ctrl.dt();
    let steps = (horizon / dt).round() as usize;
    let mut sim = PlantSim::new(ctrl, x0)?;
    let d_varies = ctrl.config().d.rows() > 1;
    let xo = plant.x_offsets().to_vec();
    let t_c = ctrl.observer().convergence_time().unwrap_or(0.05 * horizon);
    let limit = ctrl.config().divergence_limit;

    let mut y = vec![0.0; p];
    let mut yt = vec![T::ZERO; p];
    let mut ut = vec![T::ZERO; m];
    let (mut g, mut ug, mut d) = (vec![0.0; m], vec![0.0; m], vec![0.0; n]);
    let (mut err, mut u0) = (vec![0.0; n], vec![0.0; m]);
    // simulate_with's cost (u0 only: the firmware's u is not summed into an effort).
    let mut cost = match costs {
        Some(w) => Some(CostSum::new(w, &xo, m, steps, dt)?),
        None => None,
    };
    let mut run = EmbeddedRun {
        t_c,
        ..Default::default()
    };
    if keep_outputs {
        run.outputs.reserve((steps + 1) * p);
    }
    sim.output(&mut y);
    yt.iter_mut()
        .zip(&y)
        .for_each(|(a, b)| *a = T::from_f64(*b));
    let mut buf = vec![T::ZERO; tables.state_len()];
    let mut st = embedded::State::new(tables, &mut buf, &yt, None).map_err(Error::from)?;
    for j in 0..=steps {
        let t = j as f64 * dt;
        if j > 0 {
            sim.output(&mut y);
            yt.iter_mut()
                .zip(&y)
                .for_each(|(a, b)| *a = T::from_f64(*b));
        }
        let x = sim.x();
        let xn = oism_core::num::norm(x);
        if !(xn.is_finite() && xn <= limit) {
            let (pl, value) = plant.worst_block(x);
            run.diverged = Some(StepError::Divergence {
                step: j,
                t,
                quantity: "x",
                plant: Some(pl),
                value,
            });
            break;
        }
        if keep_outputs {
            run.outputs.extend(yt.iter().map(|v| v.to_f64()));
        }
        match tables.step(&mut st, j, &yt, &mut ut) {
            Ok(()) => {}
            Err(e @ StepError::Divergence { .. }) => {
                run.diverged = Some(e);
                break;
            }
            Err(e) => return Err(e.into()),
        }
        on_sample(j, x, &st);
        gamma.eval(t, x, &mut g)?;
        run.steps = j;
        run.max_state = run.max_state.max(xn);
        let s: Vec<f64> = st.s().iter().map(|v| v.to_f64()).collect();
        run.max_abs_s = run.max_abs_s.max(oism_core::num::norm(&s));
        run.max_beta_dt = run.max_beta_dt.max(st.beta().to_f64() * dt);
        for i in 0..n {
            err[i] = x[i] - st.x_hat()[i].to_f64();
        }
        if t >= t_c - 1e-9 * dt {
            run.converged_error = run.converged_error.max(oism_core::num::norm(&err));
        }
        if let Some(c) = cost.as_mut() {
            u0.iter_mut()
                .zip(st.u0())
                .for_each(|(a, b)| *a = b.to_f64());
            c.add(j, x, &u0, None);
        }
        if j == steps {
            break;
        }
        if d_varies {
            ctrl.config().d.eval_into(t, &mut d);
        }
        for i in 0..m {
            ug[i] = ut[i].to_f64() + g[i];
        }
        sim.advance(&ug, &d);
    }
    run.fallback_time = st.fallback_sample().map(|k| k as f64 * dt);
    if let (Some(c), None) = (cost, &run.diverged) {
        run.worst_cost = Some(c.running.iter().copied().fold(f64::NEG_INFINITY, f64::max));
    }
    Ok(run)
}
