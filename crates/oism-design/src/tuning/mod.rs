//! The gains of the OISM and the observer, derived from the paper's conditions
//! (docs/method.md §2–§3).
//!
//! Given the bound `q(t) ≥ |γ(t)|` (A2), the bound `μ ≥ |x_a(0)|` (A3), the sample time dt and the
//! estimate x̃(0), [`tune`] chooses, each value shown in [`Gains`] and each overridable in
//! [`ControllerSpec`]:
//!
//! - **L** from the dual Riccati equation `Ã P + P Ã' − P C'C P + I = 0`, `L = P C'`
//!   ([`care`]: Newton–Kleinman from a Bass stabilising start, Lyapunov solves by [`lyap`]);
//! - **κ, η** from `Â'P_l + P_l Â = −I` (`Â = Ã − L C`): `κ = √cond(P_l)`, `η = 1/(2 λ_max(P_l))`,
//!   so that `|r(t)| ≤ b(t) := κ e^{−ηt} r_0` with `r_0 = √N μ + |x̃(0)|` (paper eq. (24));
//! - **β(t)** `= (1 + β_margin)(q(t) + |GCA|·b(t)) + ε_s` (paper eq. (14), with `b(t)` standing for
//!   the bound on `|x − x̂|`; x̂ improves on x̃, so `b` bounds it once the hierarchy slides);
//! - **M_k(t)** `= (1 + M_margin)(|CÃ^k|·b(t) + δ-term) + M_floor` (paper eq. (36)), where the
//!   δ-term `|CÃ^{k−1}B|·2β(t)` (the switching the observer sees, `|δ| ≤ 2β`, docs/method.md §2)
//!   is included in the paper's coordinates only: in sliding-compensated coordinates
//!   (`z = x − B s`) the observer sees no switching at all. With `time_varying_gains = false` the
//!   gains are the constants `M_k(0)`, as in the paper.
//! - super-twisting gains `α_k(t) = (1 + M_margin)|CÃ^k Â|·b(t) + M_floor` (a bound on
//!   `|v_eq^k'| = |CÃ^k Â r|`) and `λ_k(t) = 1.5 √α_k(t)`;
//! - **τ** `= √dt` by default (the paper: `τ = dt^η`, `0 < η < 1`, with η = 1/2), raised if needed
//!   so that each filter stage has `τ/order ≥ 2 dt`.
//!
//! One file per part: `solvers` (Lyapunov, CARE, norms), `spec` (what is given), `luenberger`
//! (L, κ, η, r_0, b(t)), `finite_time` (the windows and t_c), `sliding` (β, β_fallback, u1's
//! law), `hierarchy` (M_k, α_k, λ_k, L(t), τ), `report` (the [`Gains`] record); [`tune`] calls
//! them in that order of the paper's conditions.
mod finite_time;
mod hierarchy;
mod luenberger;
pub mod options;
mod report;
mod sliding;
mod solvers;
mod spec;

pub use finite_time::{
    choose_window, WindowChoice, CHECK_FLOOR, ESTIMATE_MARGIN, MIN_CHECKED_WINDOW, MODEL_FLOOR,
    USEFUL_FRACTION, WINDOW_STORAGE_MAX,
};
pub use report::{Gains, WindowReport, MIN_CONDITIONING, MIN_WINDOW_CONDITIONING};
pub use sliding::DEFAULT_SWITCHING;
pub use solvers::{care, lyap, LYAP_KRONECKER_MAX};
pub use spec::{plant_blocks, Bound, BoundKind, ControllerSpec, InjectionKind};

use crate::model::MultiPlant;
use nalgebra::DMatrix;
use oism_core::{Profile, Result, Table};
use solvers::norm2;

/// The grid over [0, T] the gains are tabulated on (chosen with the bound b(t), see
/// `luenberger`), and how a profile is made of samples on it.
pub(super) struct Grid {
    /// The step.
    pub h: f64,
    /// The intervals (ng + 1 samples).
    pub ng: usize,
    eta: f64,
    time_varying_gains: bool,
    bound: BoundKind,
}

impl Grid {
    /// A profile from samples on the grid: Exp if it is one (Lyapunov, constant q), a constant
    /// (its value at 0, the largest) for constant gains, a table otherwise.
    fn profile(&self, vals: &[f64], exp: Option<(f64, f64)>) -> Result<Profile> {
        if !self.time_varying_gains {
            return Ok(Profile::Constant(vals.iter().copied().fold(0.0, f64::max)));
        }
        if let (BoundKind::Lyapunov, Some((c0, c1))) = (self.bound, exp) {
            return Ok(Profile::Exp {
                c0,
                c1,
                rate: self.eta,
            });
        }
        self.table(vals.to_vec())
    }

    /// The table of samples on the grid.
    fn table(&self, vals: Vec<f64>) -> Result<Profile> {
        Ok(Profile::Table(Table::new(0.0, self.h, 1, vals)?))
    }
}

/// Derives the gains (see the module documentation).
pub fn tune(sys: &MultiPlant, spec: &ControllerSpec, horizon: f64) -> Result<Gains> {
    tune_with_windows(sys, spec, horizon).map(|(g, _)| g)
}

/// [`tune`] with the finite-time windows' gains it computed (for
/// `Controller::with_window_gains`, which would compute them again).
pub(super) fn tune_with_windows(
    sys: &MultiPlant,
    spec: &ControllerSpec,
    horizon: f64,
) -> Result<(Gains, Vec<oism_core::finite_time::WindowGains>)> {
    let (n, l) = (sys.n(), sys.observability_index);
    let injection = spec::validate(spec, horizon)?;
    let mut overridden = vec![];
    // The Luenberger prior and its bounds: κ, η and the projections (which need only Â)
    // beside Â's eigenvalues.
    let after = |ahat: &DMatrix<f64>| {
        let mut given = vec![];
        let ke = luenberger::kappa_eta(ahat, spec, &mut given);
        (ke, given, luenberger::projections(sys, ahat))
    };
    let (l_gain, ahat, poles, (ke, given, proj)) =
        luenberger::gain(sys, spec, &mut overridden, after)?;
    overridden.extend(given);
    let (kappa, eta) = ke?;
    let r0 = luenberger::r0(sys, spec)?;
    let (h, ng) = luenberger::grid_of(spec, horizon, eta);
    let q_max = (0..=ng)
        .map(|i| spec.q.eval(i as f64 * h))
        .fold(0.0, f64::max);
    let bounds_job = || luenberger::bounds(sys, &ahat, &proj, spec, kappa, eta, r0, (h, ng));
    let stack_job = || hierarchy::stack(sys, &ahat, injection);
    // The finite-time window (its estimate is used from t_c on); the windows' least squares
    // alongside the envelope (and the stack's conditioning). Â's norm is the envelope's (the
    // same Ã − L C to the bit).
    let (bounds, ft, window_gains, stack) = if injection == InjectionKind::FiniteTime {
        let job = || {
            let (b, st) = rayon::join(bounds_job, stack_job);
            b.map(|b| (b, st))
        };
        let view = |(b, _): &(luenberger::Bounds, _)| (b.b.clone(), b.ahat_norm);
        let ((bounds, stack), (w, g)) = finite_time::choose_window_with(
            sys,
            &l_gain,
            spec,
            horizon,
            job,
            view,
            r0,
            l,
            &mut overridden,
        )?;
        (bounds, Some(w), g, stack)
    } else {
        (bounds_job()?, None, vec![], stack_job())
    };
    let grid = Grid {
        h,
        ng,
        eta,
        time_varying_gains: spec.time_varying_gains,
        bound: spec.bound,
    };
    // The sliding mode's β, then the hierarchy's gains that follow it.
    let q_const = match spec.q {
        Bound::Constant(q) => Some(q),
        Bound::Table(_) => None,
    };
    let (beta, beta_vals) = sliding::beta(
        spec,
        &grid,
        ft.as_ref(),
        &bounds,
        proj.gca_norm,
        horizon,
        kappa,
        r0,
        q_const,
        &mut overridden,
    )?;
    let delta_term = hierarchy::delta_term(spec);
    let m = hierarchy::m_gains(
        spec,
        &grid,
        &proj,
        &bounds,
        &beta_vals,
        delta_term,
        kappa,
        r0,
        q_const,
        &mut overridden,
    )?;
    let (st_alpha, st_lambda) =
        hierarchy::super_twisting(spec, &grid, &proj, &bounds, kappa, r0, &mut overridden)?;
    let lipschitz = hierarchy::lipschitz(spec, &grid, &proj, &bounds, kappa, r0, &mut overridden)?;
    let (tau, tau_rule) = hierarchy::tau(spec, &mut overridden);
    let (h_pinv_norm, h_conditioning) = stack;
    let warnings = report::warnings(h_conditioning, h_pinv_norm, l, ft.as_ref());
    let r_bound0 = match spec.bound {
        BoundKind::Lyapunov => kappa * r0,
        BoundKind::Envelope => r0 * (bounds.ahat_norm.unwrap_or_else(|| norm2(&ahat)) * h).exp(),
    };
    let beta_fallback = sliding::beta_fallback(spec, &grid, ft.is_some(), &bounds)?;
    let luenberger::Projections {
        gca_norm,
        c_atk,
        c_atk1_b,
        c_atk_ahat,
        c_ahat_l1_norm,
        ..
    } = proj;
    let gains = Gains {
        l_gain: (0..n)
            .map(|i| l_gain.row(i).iter().copied().collect())
            .collect(),
        observer_poles_re: poles,
        kappa,
        eta,
        r0,
        q0: spec.q.eval(0.0),
        q_max,
        gca_norm,
        c_atk_norms: c_atk,
        c_atk1_b_norms: c_atk1_b,
        c_atk_ahat_norms: c_atk_ahat,
        delta_term,
        bound: spec.bound,
        time_varying_gains: spec.time_varying_gains,
        r_bound0,
        eps_s: spec.eps_s,
        beta_margin: spec.beta_margin,
        m_margin: spec.m_margin,
        m_floor: spec.m_floor,
        beta,
        m,
        st_alpha,
        st_lambda,
        c_ahat_l1_norm,
        lipschitz,
        tau,
        tau_rule,
        injection,
        filter_order: spec.filter_order,
        lag_compensation: spec.lag_compensation,
        h_pinv_norm,
        h_conditioning,
        warnings,
        observability_index: l,
        overridden,
        b: bounds.b,
        t_c: ft.as_ref().map_or(0.0, |w| w.t_c),
        t_c_rule: ft.as_ref().map_or_else(
            || "none (not the finite-time observer)".into(),
            |w| w.rule.clone(),
        ),
        window: ft.as_ref().map_or(0, |w| w.window),
        window_spacing: ft.as_ref().map_or(0, |w| w.spacing),
        window_points: ft.as_ref().map_or(0, |w| w.points),
        noise: spec.noise,
        window_noise_gain: ft.as_ref().map_or(0.0, |w| w.noise_gain),
        window_conditioning: ft.as_ref().map_or(0.0, |w| w.conditioning),
        predicted_error: ft.as_ref().map_or(0.0, |w| w.predicted),
        target_error: ft.as_ref().map_or(0.0, |w| w.target),
        t_c_meets_target: ft.as_ref().is_none_or(|w| w.meets),
        windows: ft.as_ref().map_or_else(Vec::new, |w| w.all.clone()),
        beta_fallback,
        taylor_order: ft.as_ref().map_or(0, |w| w.taylor),
    };
    Ok((gains, window_gains))
}
