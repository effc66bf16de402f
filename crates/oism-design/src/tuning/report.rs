//! The report of the tuning (docs/method.md §2–§3): [`Gains`], every value chosen or given,
//! with the finite-time observer's windows as [`WindowReport`]s, and the conditioning
//! thresholds below which the tuning warns that the estimate cannot be trusted.
use super::spec::{BoundKind, InjectionKind};
use oism_core::Profile;
use serde::Serialize;

/// Every value the tuning chose (or was given), for inspection and for the saved JSON.
#[derive(Clone, Debug, Serialize)]
pub struct Gains {
    /// L (n̄×p̄) as rows.
    pub l_gain: Vec<Vec<f64>>,
    /// The real parts of the eigenvalues of `Â = Ã − L C`, largest first.
    pub observer_poles_re: Vec<f64>,
    /// κ.
    pub kappa: f64,
    /// η.
    pub eta: f64,
    /// `r_0 = √N μ + |x̃(0)|`.
    pub r0: f64,
    /// `q(0)` and `max q`.
    pub q0: f64,
    /// max q over the horizon.
    pub q_max: f64,
    /// `|G C A|` (spectral norm).
    pub gca_norm: f64,
    /// `|C Ã^k|`, k = 1..l.
    pub c_atk_norms: Vec<f64>,
    /// `|C Ã^{k−1} B|`, k = 1..l.
    pub c_atk1_b_norms: Vec<f64>,
    /// `|C Ã^k Â|`, k = 1..l (for super-twisting).
    pub c_atk_ahat_norms: Vec<f64>,
    /// Whether the δ-term is in M_k.
    pub delta_term: bool,
    /// The bound used.
    pub bound: BoundKind,
    /// Whether the gains follow the decaying bound (false: constant).
    pub time_varying_gains: bool,
    /// The bound on |r(t)| itself at t = 0 (`κ r0` or `r0 c_h`).
    pub r_bound0: f64,
    /// ε_s.
    pub eps_s: f64,
    /// β margin.
    pub beta_margin: f64,
    /// M margin.
    pub m_margin: f64,
    /// M floor.
    pub m_floor: f64,
    /// β(t).
    pub beta: Profile,
    /// M_k(t).
    pub m: Vec<Profile>,
    /// α_k(t) (super-twisting).
    pub st_alpha: Vec<Profile>,
    /// λ_k(t) (super-twisting).
    pub st_lambda: Vec<Profile>,
    /// `|C Â^{l+1}|` (for the differentiator).
    pub c_ahat_l1_norm: f64,
    /// `L(t)` of the differentiator.
    pub lipschitz: Profile,
    /// τ.
    pub tau: f64,
    /// How τ was chosen.
    pub tau_rule: String,
    /// The injection used.
    pub injection: InjectionKind,
    /// Filter stages.
    pub filter_order: usize,
    /// Lag compensation.
    pub lag_compensation: bool,
    /// `|H⁺|`.
    pub h_pinv_norm: f64,
    /// σ_min/σ_max of the stack H the estimate inverts (the (Ã, C) hierarchy's, or the (Â, C)
    /// one of the differentiator): below [`MIN_CONDITIONING`] a direction of the state is seen
    /// so faintly that rounding and noise are amplified by its inverse (a warning).
    pub h_conditioning: f64,
    /// What in this tuning the estimate cannot be trusted for (poor conditioning of H or of the
    /// finite-time window, a predicted error above its target), each stating its figure;
    /// `oism.Controller` issues each as an `oism.ConditioningWarning`.
    pub warnings: Vec<String>,
    /// Observability index l.
    pub observability_index: usize,
    /// Names of the overridden values.
    pub overridden: Vec<String>,
    /// b(t) ≥ |x − x̃(t)|: the a-priori bound on the Luenberger error (the finite-time
    /// observer projects `x̂ − x̃` onto it, so `|x − x̂| ≤ 2 b(t)`).
    pub b: Profile,
    /// The designed convergence time t_c (s): `x̂` is the finite-time estimate from t_c on (0
    /// for the other injections, which design none).
    pub t_c: f64,
    /// How t_c was chosen.
    pub t_c_rule: String,
    /// K_w = t_c/dt (samples), the finite-time observer's window.
    pub window: usize,
    /// Δ: samples between the window's points.
    pub window_spacing: usize,
    /// S: the window's points.
    pub window_points: usize,
    /// The output noise σ that t_c is designed for.
    pub noise: f64,
    /// RMS error of the estimate at t_c per unit output noise (‖N‖_F).
    pub window_noise_gain: f64,
    /// σ_min/σ_max of the window's output map.
    pub window_conditioning: f64,
    /// The predicted error of the estimate at t_c: `√(σ² + σ_f²)·‖N‖_F` with the rounding
    /// floor σ_f (see [`choose_window`](super::choose_window)).
    pub predicted_error: f64,
    /// The error the choice of t_c aims at (1e-3 μ).
    pub target_error: f64,
    /// Whether the predicted error meets the target.
    pub t_c_meets_target: bool,
    /// Every window of the finite-time observer, shortest first (the last ends at t_c).
    pub windows: Vec<WindowReport>,
    /// β(t) after the finite-time observer dropped an estimate (x̂ = x̃): `(1 + β_margin)(q(t)
    /// + b_GCA(t)) + ε_s`, the prior's bound.
    pub beta_fallback: Option<Profile>,
    /// Taylor order of the observer's exact update.
    pub taylor_order: usize,
}

/// One window of the finite-time observer as chosen.
#[derive(Clone, Debug, Serialize)]
pub struct WindowReport {
    /// The time its estimate is used from (s).
    pub t: f64,
    /// K (samples).
    pub window: usize,
    /// Δ (samples).
    pub spacing: usize,
    /// S.
    pub points: usize,
    /// ‖N‖_F.
    pub noise_gain: f64,
    /// σ_min/σ_max of Ψ.
    pub conditioning: f64,
    /// Predicted error of its estimate.
    pub predicted_error: f64,
    /// Singular values of its output map below this are dropped.
    pub floor: f64,
    /// Directions of the state it determines (n̄: all).
    pub rank: usize,
    /// Tolerance of the run-time check `|e_y − C r̂|` (∞: none, for truncated windows).
    pub residual_tol: f64,
    /// The designed bound on its estimate's error (what β covers): ESTIMATE_MARGIN·e·G, plus
    /// r0·G for a truncated window; two estimates farther apart than their bounds make the
    /// observer fall back to the prior.
    pub error_bound: f64,
}

/// [`Gains::h_conditioning`] below this is warned about: the estimate's rounding alone is then
/// amplified beyond ~1e-16/1e-6 = 1e-10 relative, and any output noise by over 1e6.
pub const MIN_CONDITIONING: f64 = 1e-6;

/// [`Gains::window_conditioning`] below this is warned about (the paper's example: 1.4e-3 at
/// dt = 1e-3; its window's noise gain grows as the inverse).
pub const MIN_WINDOW_CONDITIONING: f64 = 1e-9;

/// What in this tuning the estimate cannot be trusted for, each stating its figure: a poorly
/// conditioned stack H, a poorly conditioned finite-time window, a predicted error above its
/// target.
pub(super) fn warnings(
    h_conditioning: f64,
    h_pinv_norm: f64,
    l: usize,
    ft: Option<&super::WindowChoice>,
) -> Vec<String> {
    let mut warnings = vec![];
    if h_conditioning.is_nan() || h_conditioning < MIN_CONDITIONING {
        warnings.push(format!(
            "the observability stack H is poorly conditioned: σ_min/σ_max = {h_conditioning:.3e} < {MIN_CONDITIONING:.0e} (|H⁺| = {h_pinv_norm:.3e}, l = {l}): a direction of the state barely reaches the outputs, so rounding and noise enter the estimate amplified by ~{:.1e}; improve C (measure that direction) or rescale the states",
            1.0 / h_conditioning.max(f64::MIN_POSITIVE)
        ));
    }
    if let Some(w) = ft {
        if w.conditioning.is_nan() || w.conditioning < MIN_WINDOW_CONDITIONING {
            warnings.push(format!(
                "the finite-time observer's window is poorly conditioned: σ_min/σ_max of its output map = {:.3e} < {MIN_WINDOW_CONDITIONING:.0e} (noise gain ‖N‖_F = {:.3e}); the estimate amplifies output noise and model error by that much",
                w.conditioning, w.noise_gain
            ));
        }
        if !w.meets {
            warnings.push(format!(
                "the finite-time estimate is predicted to miss its target: error {:.3e} at t_c = {:.4} s > target {:.3e} (1e-3 μ); use a smaller dt, a longer T or a better conditioned C",
                w.predicted, w.t_c, w.target
            ));
        }
    }
    warnings
}
