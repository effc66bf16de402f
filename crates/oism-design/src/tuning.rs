//! The gains of the OISM and the observer, derived from the paper's conditions (spec §2–§3).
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
//!   δ-term `|CÃ^{k−1}B|·2β(t)` (the switching the observer sees, `|δ| ≤ 2β`, spec §2) is included in
//!   the paper's coordinates only: in sliding-compensated coordinates (`z = x − B s`) the observer
//!   sees no switching at all. With `time_varying_gains = false` the gains are the constants
//!   `M_k(0)`, as in the paper.
//! - super-twisting gains `α_k(t) = (1 + M_margin)|CÃ^k Â|·b(t) + M_floor` (a bound on
//!   `|v_eq^k'| = |CÃ^k Â r|`) and `λ_k(t) = 1.5 √α_k(t)`;
//! - **τ** `= √dt` by default (the paper: `τ = dt^η`, `0 < η < 1`, with η = 1/2), raised if needed
//!   so that each filter stage has `τ/order ≥ 2 dt`.
use crate::model::MultiPlant;
use crate::MinMaxDesign;
use nalgebra::{DMatrix, DVector};
use oism_core::{
    Controller, ControllerConfig, Coordinates, Error, Injection, ObserverConfig, PlantBlocks,
    Profile, Result, Switching, Table,
};
use serde::Serialize;

/// The default law of u1 of [`ControllerSpec::new`] (docs/sliding.md has the figures it was
/// chosen from).
pub const DEFAULT_SWITCHING: Switching = Switching::BoundaryLayer { width: 1.0 };

// ---------------------------------------------------------------------------------------------
// Lyapunov and Riccati solvers (nalgebra linear algebra only).

/// Largest n for which [`lyap`] uses the Kronecker form with a dense LU (n² unknowns); above it,
/// the squared Smith iteration.
pub const LYAP_KRONECKER_MAX: usize = 20;

/// Solves `A X + X A' + Q = 0` (Q symmetric). For n ≤ [`LYAP_KRONECKER_MAX`]: the n²×n² Kronecker
/// system by LU (any A with `λ_i + λ_j ≠ 0`); above: the squared Smith iteration on the Cayley
/// transform (A must be Hurwitz). The result is symmetrised and its residual checked.
pub fn lyap(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    let x = if n <= LYAP_KRONECKER_MAX {
        lyap_kron(a, q)?
    } else {
        lyap_smith(a, q)?
    };
    let x = (&x + x.transpose()) * 0.5;
    let res = (a * &x + &x * a.transpose() + q).norm();
    let scale = (a.norm() * x.norm() + q.norm()).max(f64::MIN_POSITIVE);
    if res.is_nan() || res > 1e-8 * scale {
        return Err(Error::design(format!(
            "Lyapunov solve failed: relative residual {:.3e}",
            res / scale
        )));
    }
    Ok(x)
}

fn lyap_kron(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    let mut k = DMatrix::zeros(n * n, n * n);
    // vec(AX + XA'): row i + j n, X entries k + l n.
    for j in 0..n {
        for i in 0..n {
            let row = i + j * n;
            for kk in 0..n {
                k[(row, kk + j * n)] += a[(i, kk)];
                k[(row, i + kk * n)] += a[(j, kk)];
            }
        }
    }
    let rhs = DVector::from_iterator(n * n, q.iter().map(|v| -v));
    let sol = k
        .lu()
        .solve(&rhs)
        .ok_or_else(|| Error::design("Lyapunov equation is singular (λ_i + λ_j = 0)"))?;
    Ok(DMatrix::from_column_slice(n, n, sol.as_slice()))
}

fn lyap_smith(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    let p = (a.norm() / (n as f64).sqrt()).max(1e-12);
    let id = DMatrix::<f64>::identity(n, n);
    let s = (a - &id * p)
        .try_inverse()
        .ok_or_else(|| Error::design("Smith iteration: A − pI is singular"))?;
    let mut u = &s * (a + &id * p);
    let mut x = (&s * q * s.transpose()) * (2.0 * p);
    for _ in 0..100 {
        let inc = &u * &x * u.transpose();
        let done = inc.norm() <= 1e-15 * x.norm();
        x += inc;
        if done {
            return Ok(x);
        }
        u = &u * &u;
        if !u.iter().all(|v| v.is_finite()) {
            break;
        }
    }
    Err(Error::design(
        "Smith iteration did not converge (is A Hurwitz?)",
    ))
}

/// Solves the CARE `A'X + X A − X B R⁻¹ B' X + Q = 0` for its stabilising solution: a first
/// solution from the matrix sign function of the Hamiltonian `[[A, −S], [−Q, −A']]`
/// (`S = B R⁻¹ B'`; Newton iteration with determinant scaling, Byers 1987), then polished by
/// Newton–Kleinman (each step a [`lyap`] solve). If the sign iteration fails, Newton–Kleinman
/// starts from Bass's stabilising gain `K0 = B' W⁻¹`, `(A + αI) W + W (A + αI)' = 2 B B'`.
/// Needs (A, B) stabilisable and (Q, A) detectable.
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    let rinv = r
        .clone()
        .try_inverse()
        .ok_or_else(|| Error::design("CARE: R is singular"))?;
    let s = b * &rinv * b.transpose();
    let k0 = match care_sign(a, &s, q) {
        Some(x) => &rinv * b.transpose() * x,
        None => {
            let alpha = a.norm() + 1.0;
            let aa = -(a + DMatrix::<f64>::identity(n, n) * alpha);
            let w = lyap(&aa, &((b * b.transpose()) * 2.0))?;
            let winv = w.try_inverse().ok_or_else(|| {
                Error::design("CARE: (A, B) is not controllable (Bass Gramian singular)")
            })?;
            b.transpose() * winv
        }
    };
    let mut k = k0;
    let mut x_prev: Option<DMatrix<f64>> = None;
    for _ in 0..60 {
        let acl = a - b * &k;
        let rhs = q + k.transpose() * r * &k;
        // (A − BK)'X + X(A − BK) + Q + K'RK = 0.
        let x = lyap(&acl.transpose(), &rhs)?;
        k = &rinv * b.transpose() * &x;
        if let Some(xp) = &x_prev {
            if (&x - xp).norm() <= 1e-12 * x.norm().max(1.0) {
                return check_care(a, b, q, &rinv, x);
            }
        }
        x_prev = Some(x);
    }
    match x_prev {
        Some(x) => check_care(a, b, q, &rinv, x),
        None => Err(Error::design("CARE: no iterate")),
    }
}

/// The sign-function solution of the CARE, or None if the iteration does not converge.
fn care_sign(a: &DMatrix<f64>, s: &DMatrix<f64>, q: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let mut z = DMatrix::zeros(2 * n, 2 * n);
    z.view_mut((0, 0), (n, n)).copy_from(a);
    z.view_mut((0, n), (n, n)).copy_from(&(-s));
    z.view_mut((n, 0), (n, n)).copy_from(&(-q));
    z.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let mut converged = false;
    for _ in 0..100 {
        let lu = z.clone().lu();
        let det = lu.determinant();
        let zi = lu.try_inverse()?;
        let c = if det.is_finite() && det != 0.0 {
            det.abs().powf(1.0 / (2.0 * n as f64))
        } else {
            1.0
        };
        let zn = (&z / c + &zi * c) * 0.5;
        let change = (&zn - &z).norm();
        let scale = zn.norm();
        z = zn;
        if !scale.is_finite() {
            return None;
        }
        if change <= 1e-12 * scale {
            converged = true;
            break;
        }
    }
    if !converged {
        return None;
    }
    // [W12; W22 + I] X = −[W11 + I; W21].
    let mut lhs = DMatrix::zeros(2 * n, n);
    let mut rhs = DMatrix::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&z.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n))
        .copy_from(&(z.view((n, n), (n, n)) + DMatrix::<f64>::identity(n, n)));
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(z.view((0, 0), (n, n)) + DMatrix::<f64>::identity(n, n))));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-z.view((n, 0), (n, n))));
    let x = crate::linalg::svd(&lhs, true, true)?
        .solve(&rhs, 1e-14)
        .ok()?;
    let x = (&x + x.transpose()) * 0.5;
    x.iter().all(|v| v.is_finite()).then_some(x)
}

fn check_care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    rinv: &DMatrix<f64>,
    x: DMatrix<f64>,
) -> Result<DMatrix<f64>> {
    let s = b * rinv * b.transpose();
    let res = (a.transpose() * &x + &x * a - &x * &s * &x + q).norm();
    let scale =
        (2.0 * a.norm() * x.norm() + x.norm().powi(2) * s.norm() + q.norm()).max(f64::MIN_POSITIVE);
    if res.is_nan() || res > 1e-8 * scale {
        return Err(Error::design(format!(
            "CARE: relative residual {:.3e}",
            res / scale
        )));
    }
    let acl = a - &s * &x;
    let worst = crate::linalg::complex_eigenvalues(&acl)
        .map(|z| z.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max))
        .unwrap_or(f64::NAN);
    if worst.is_nan() || worst >= 0.0 {
        return Err(Error::design(format!(
            "CARE: solution is not stabilising (max Re λ = {worst:.3e})"
        )));
    }
    Ok(x)
}

// ---------------------------------------------------------------------------------------------
// Tuning.

/// The bound `q(t) ≥ |γ(t)|` of A2.
#[derive(Clone, Debug, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Bound {
    /// A constant.
    Constant(f64),
    /// A table of q(t) (width 1).
    Table(Table),
}

impl Bound {
    fn eval(&self, t: f64) -> f64 {
        match self {
            Bound::Constant(c) => *c,
            Bound::Table(tab) => {
                let mut o = [0.0];
                tab.eval_into(t, &mut o);
                o[0]
            }
        }
    }
    fn validate(&self) -> Result<()> {
        let p = match self {
            Bound::Constant(c) => Profile::Constant(*c),
            Bound::Table(t) => Profile::Table(t.clone()),
        };
        p.validate("q")
    }
}

/// How the decaying bound on `|M r(t)|` (r = x − x̃, |r(0)| ≤ r0) is obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum BoundKind {
    /// The paper's eq. (24) with spec §3's constants: `|M|·κ e^{−ηt} r0`, κ = √cond(P_l),
    /// η = 1/(2λ_max(P_l)). Exponential profiles; conservative in κ and in the rate.
    Lyapunov,
    /// The exact envelope `r0 · sup_{s ≥ t} ‖M e^{Â s}‖₂` on a grid (nalgebra's `exp`), made
    /// rigorous between grid points; tabulated profiles. Decays at the true rate of Â.
    #[default]
    Envelope,
}

/// Which output injection the observer uses (see [`oism_core::observer`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum InjectionKind {
    /// [`InjectionKind::FiniteTime`] in sliding-compensated coordinates (every l),
    /// [`InjectionKind::UnitVector`] in the paper's (the measured best of docs/observer.md).
    #[default]
    Auto,
    /// The finite-time estimate from a window of outputs with the exact sampled error model
    /// (see [`oism_core::finite_time`]).
    FiniteTime,
    /// The paper's unit vector with a low-pass filter.
    UnitVector,
    /// Super-twisting.
    SuperTwisting,
    /// Levant's differentiator of order l on the Luenberger output error (no hierarchy).
    Differentiator,
}

/// Everything the tuning needs, with the defaults of [`ControllerSpec::new`]; every `Option`
/// override replaces the derived value.
#[derive(Clone, Debug)]
pub struct ControllerSpec {
    /// `q(t) ≥ |γ(t)|` (A2).
    pub q: Bound,
    /// `μ ≥ |x_a(0)|` for every plant (A3).
    pub mu: f64,
    /// Sample time.
    pub dt: f64,
    /// Filter time constant (default `max(√dt, 2·order·dt)`).
    pub tau: Option<f64>,
    /// The controller's estimate x̃(0) (default zero); enters `r_0 = √N μ + |x̃(0)|`.
    pub x_tilde0: Option<DVector<f64>>,
    /// Filter stages (default 2; the paper: 1).
    pub filter_order: usize,
    /// Observer coordinates (default sliding-compensated; the paper: `Paper`).
    pub coordinates: Coordinates,
    /// Injection (default [`InjectionKind::Auto`]; the paper: unit vector).
    pub injection: InjectionKind,
    /// Gains following the decaying bound (default true; the paper: constant).
    pub time_varying_gains: bool,
    /// The bound on |r(t)| the gains follow (default [`BoundKind::Envelope`]).
    pub bound: BoundKind,
    /// Lag compensation of the filter (see `oism_core::ObserverConfig::lag_compensation`).
    pub lag_compensation: bool,
    /// Include the δ-term `|CÃ^{k−1}B|·2β` in M_k (default: in the paper's coordinates only).
    pub delta_term: Option<bool>,
    /// ε_s in β (default 0.1).
    pub eps_s: f64,
    /// Relative margin on β's bound (default 0.2).
    pub beta_margin: f64,
    /// Relative margin on M_k's (and α_k's) bound (default 0.2).
    pub m_margin: f64,
    /// Additive floor of M_k and α_k (default 0.05).
    pub m_floor: f64,
    /// Override L (n̄×p̄).
    pub l_gain: Option<DMatrix<f64>>,
    /// Override κ.
    pub kappa: Option<f64>,
    /// Override η.
    pub eta: Option<f64>,
    /// Override β(t).
    pub beta: Option<Profile>,
    /// Override M_k(t) (l entries or 1).
    pub m_gains: Option<Vec<Profile>>,
    /// Override α_k(t) of super-twisting.
    pub st_alpha: Option<Vec<Profile>>,
    /// Override λ_k(t) of super-twisting.
    pub st_lambda: Option<Vec<Profile>>,
    /// Override L(t) of the differentiator.
    pub lipschitz: Option<Profile>,
    /// Divergence threshold (default [`oism_core::DEFAULT_DIVERGENCE_LIMIT`]).
    pub divergence_limit: Option<f64>,
    /// The law of u1 (default [`DEFAULT_SWITCHING`]; the paper: `Switching::Unit`).
    pub switching: Switching,
    /// The designed convergence time t_c of the finite-time observer (default: chosen from T, dt
    /// and `noise`, see [`choose_window`]).
    pub t_c: Option<f64>,
    /// The standard deviation of white noise on each output sample that t_c is designed for
    /// (default 0: only the model's rounding).
    pub noise: f64,
}

impl ControllerSpec {
    /// The defaults for a bound q, μ and dt.
    pub fn new(q: Bound, mu: f64, dt: f64) -> Self {
        ControllerSpec {
            q,
            mu,
            dt,
            tau: None,
            x_tilde0: None,
            filter_order: 2,
            coordinates: Coordinates::SlidingCompensated,
            injection: InjectionKind::Auto,
            time_varying_gains: true,
            bound: BoundKind::Envelope,
            lag_compensation: false,
            delta_term: None,
            eps_s: 0.1,
            beta_margin: 0.2,
            m_margin: 0.2,
            m_floor: 0.05,
            l_gain: None,
            kappa: None,
            eta: None,
            beta: None,
            m_gains: None,
            st_alpha: None,
            st_lambda: None,
            lipschitz: None,
            divergence_limit: None,
            switching: DEFAULT_SWITCHING,
            t_c: None,
            noise: 0.0,
        }
    }

    /// The paper's realisation: first-order filter, τ = √dt, constant gains, paper coordinates.
    pub fn paper(q: Bound, mu: f64, dt: f64) -> Self {
        ControllerSpec {
            filter_order: 1,
            coordinates: Coordinates::Paper,
            time_varying_gains: false,
            injection: InjectionKind::UnitVector,
            switching: Switching::Unit,
            ..Self::new(q, mu, dt)
        }
    }

    /// Builds the controller for a system, a gain schedule (rows `K(t)` then `k(t)`), a table of
    /// `d(t)` and a horizon.
    pub fn build(
        &self,
        sys: &MultiPlant,
        schedule: Table,
        d: Table,
        horizon: f64,
    ) -> Result<(Controller, Gains)> {
        let gains = tune(sys, self, horizon)?;
        let config = ControllerConfig {
            plants: plant_blocks(sys),
            dt: self.dt,
            horizon,
            schedule,
            d,
            beta: gains.beta.clone(),
            beta_fallback: gains.beta_fallback.clone(),
            observer: ObserverConfig {
                l_gain: DMatrix::from_row_iterator(
                    sys.n(),
                    sys.p(),
                    gains.l_gain.iter().flatten().copied(),
                ),
                tau: gains.tau,
                filter_order: gains.filter_order,
                injection: match gains.injection {
                    InjectionKind::UnitVector => Injection::UnitVector {
                        gains: gains.m.clone(),
                    },
                    InjectionKind::SuperTwisting => Injection::SuperTwisting {
                        alpha: gains.st_alpha.clone(),
                        lambda: gains.st_lambda.clone(),
                    },
                    InjectionKind::Auto => unreachable!("resolved by tune"),
                    InjectionKind::FiniteTime => Injection::FiniteTime {
                        windows: gains
                            .windows
                            .iter()
                            .map(|w| oism_core::finite_time::Window {
                                window: w.window,
                                spacing: w.spacing,
                                floor: w.floor,
                                residual_tol: w.residual_tol,
                                error_bound: w.error_bound,
                            })
                            .collect(),
                        bound: gains.b.clone(),
                    },
                    InjectionKind::Differentiator => Injection::Differentiator {
                        lipschitz: gains.lipschitz.clone(),
                        lambda: vec![],
                    },
                },
                coordinates: self.coordinates,
                lag_compensation: gains.lag_compensation,
            },
            switching: self.switching,
            divergence_limit: self
                .divergence_limit
                .unwrap_or(oism_core::DEFAULT_DIVERGENCE_LIMIT),
        };
        Ok((Controller::new(config)?, gains))
    }

    /// [`Self::build`] with the schedule, d-table and horizon of a min-max design.
    pub fn from_design(&self, des: &MinMaxDesign) -> Result<(Controller, Gains)> {
        self.build(
            &des.system,
            des.schedule.clone(),
            des.d_table.clone(),
            des.horizon,
        )
    }
}

/// The loop's view of the plants.
pub fn plant_blocks(sys: &MultiPlant) -> Vec<PlantBlocks> {
    sys.plants
        .iter()
        .map(|p| PlantBlocks {
            a: p.a.clone(),
            b: p.b.clone(),
            c: p.c.clone(),
        })
        .collect()
}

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
    /// floor σ_f (see [`choose_window`]).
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

/// `√(‖M‖₁ ‖M‖_∞) ≥ ‖M‖₂` in O(rows·cols): the bound the envelope uses for large n̄.
fn norm2_upper(m: &DMatrix<f64>) -> f64 {
    let n1 = (0..m.ncols())
        .map(|c| m.column(c).abs().sum())
        .fold(0.0, f64::max);
    let ni = (0..m.nrows())
        .map(|r| m.row(r).abs().sum())
        .fold(0.0, f64::max);
    (n1 * ni).sqrt()
}

/// [`Gains::h_conditioning`] below this is warned about: the estimate's rounding alone is then
/// amplified beyond ~1e-16/1e-6 = 1e-10 relative, and any output noise by over 1e6.
pub const MIN_CONDITIONING: f64 = 1e-6;

/// [`Gains::window_conditioning`] below this is warned about (the paper's example: 1.4e-3 at
/// dt = 1e-3; its window's noise gain grows as the inverse).
pub const MIN_WINDOW_CONDITIONING: f64 = 1e-9;

/// σ_min/σ_max over the min(rows, cols) singular values (0 for a zero or empty matrix).
fn conditioning(m: &DMatrix<f64>) -> f64 {
    let sv = crate::linalg::singular_values(m);
    let (lo, hi) = sv.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
        (lo.min(*v), hi.max(*v))
    });
    if hi > 0.0 && hi.is_finite() {
        lo / hi
    } else {
        0.0
    }
}

fn norm2(m: &DMatrix<f64>) -> f64 {
    crate::linalg::singular_values(m)
        .iter()
        .copied()
        .fold(0.0, f64::max)
}

/// The tabulation grid of a profile over [0, horizon]: at least 200 intervals, and fine enough
/// for the decay rate and for a table q.
fn grid(horizon: f64, eta: f64, q: &Bound) -> (f64, usize) {
    let mut h = horizon / 200.0;
    if eta > 0.0 {
        h = h.min(0.05 / eta);
    }
    if let Bound::Table(t) = q {
        if t.rows() > 1 {
            h = h.min(t.h);
        }
    }
    let n = ((horizon / h).ceil() as usize).clamp(1, 100_000);
    (horizon / n as f64, n)
}

/// `r0 · c_h · max_{j ≥ i−1} ‖M e^{Â j h}‖₂` for i = 0..=ng and each M, with
/// `c_h = e^{‖Â‖ h} ≥ max_{θ ≤ h} ‖e^{Âθ}‖`: for |r(0)| ≤ r0, `|M r(s)| ≤` the value at t_i for
/// every s ≥ t_i − h, so the table interpolated linearly between grid points bounds
/// `sup_{s ≥ t} |M r(s)|` at every t in [0, T].
fn envelope(
    ahat: &DMatrix<f64>,
    mats: &[DMatrix<f64>],
    r0: f64,
    h: f64,
    ng: usize,
) -> Vec<Vec<f64>> {
    // nalgebra's matrix exponential squares ⌈log2 ‖Âh‖⌉ times: an overflowing norm would never
    // end. Such a bound is infinite anyway (and refused as a non-finite table).
    let scale = crate::linalg::safe_norm(ahat) * h;
    if scale.is_nan() || scale >= 1e30 {
        return vec![vec![f64::INFINITY; ng + 1]; mats.len()];
    }
    let step = (ahat * h).exp();
    let ch = (norm2(ahat) * h).exp();
    let n = ahat.nrows();
    let mut e = DMatrix::<f64>::identity(n, n);
    let mut norms = vec![vec![0.0; ng + 1]; mats.len()];
    // M = I from n̄ ≥ 64 on: ‖E‖₂ ≤ √(‖E‖₁ ‖E‖_∞), O(n̄²) instead of an SVD per grid point
    // (that SVD was most of the tuning time at N = 64); a bound is all the envelope needs.
    let identity: Vec<bool> = mats
        .iter()
        .map(|m| n >= 64 && m.is_square() && m.nrows() == n && *m == DMatrix::identity(n, n))
        .collect();
    for j in 0..=ng {
        if crate::interrupt::poll().is_err() {
            break; // the caller's next poll reports the interrupt
        }
        for (k, m) in mats.iter().enumerate() {
            norms[k][j] = if identity[k] {
                norm2_upper(&e)
            } else {
                norm2(&(m * &e))
            };
        }
        e = &e * &step;
    }
    norms
        .into_iter()
        .map(|v| {
            let mut out = vec![0.0; ng + 1];
            let mut run = 0.0f64;
            for j in (0..=ng).rev() {
                run = run.max(v[j]);
                out[j] = run;
            }
            // Shift by one grid step (so that interpolation stays above the sup).
            (0..=ng)
                .map(|i| r0 * ch * out[i.saturating_sub(1)])
                .collect()
        })
        .collect()
}

#[allow(dead_code)]
fn tabulate(f: impl Fn(f64) -> f64, h: f64, n: usize) -> Result<Profile> {
    let v: Vec<f64> = (0..=n).map(|i| f(i as f64 * h)).collect();
    Ok(Profile::Table(Table::new(0.0, h, 1, v)?))
}

/// Derives the gains (see the module documentation).
pub fn tune(sys: &MultiPlant, spec: &ControllerSpec, horizon: f64) -> Result<Gains> {
    let (n, p, l) = (sys.n(), sys.p(), sys.observability_index);
    spec.q.validate()?;
    let injection = match spec.injection {
        InjectionKind::Auto if spec.coordinates == Coordinates::SlidingCompensated => {
            InjectionKind::FiniteTime
        }
        InjectionKind::Auto => InjectionKind::UnitVector,
        k => k,
    };
    if injection == InjectionKind::FiniteTime && spec.coordinates != Coordinates::SlidingCompensated
    {
        return Err(Error::value(
            "coordinates",
            "the finite-time observer needs sliding-compensated coordinates",
        ));
    }
    if !(spec.noise.is_finite() && spec.noise >= 0.0) {
        return Err(Error::value(
            "noise",
            format!("{} must be finite and >= 0", spec.noise),
        ));
    }
    for (name, v) in [
        ("mu", spec.mu),
        ("eps_s", spec.eps_s),
        ("beta_margin", spec.beta_margin),
        ("m_margin", spec.m_margin),
        ("m_floor", spec.m_floor),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Error::value(name, format!("{v} must be finite and >= 0")));
        }
    }
    if !(spec.dt.is_finite() && spec.dt > 0.0) {
        return Err(Error::value(
            "dt",
            format!("sample time {} must be finite and > 0", spec.dt),
        ));
    }
    if !(horizon.is_finite() && horizon > 0.0) {
        return Err(Error::value(
            "horizon",
            format!("{horizon} must be finite and > 0"),
        ));
    }
    if spec.filter_order > 8 || (spec.filter_order == 0 && injection == InjectionKind::UnitVector) {
        return Err(Error::value(
            "filter_order",
            format!(
                "{} (need 1..=8; 0 only with super-twisting)",
                spec.filter_order
            ),
        ));
    }
    let mut overridden = vec![];
    let at = &sys.a_tilde;
    let c = &sys.c;
    // L.
    let l_gain = match &spec.l_gain {
        Some(lg) => {
            crate::linalg::check_shape("l_gain", lg, n, p)?;
            overridden.push("l_gain".to_string());
            lg.clone()
        }
        None => {
            let pp = care(
                &at.transpose(),
                &c.transpose(),
                &DMatrix::identity(n, n),
                &DMatrix::identity(p, p),
            )?;
            &pp * c.transpose()
        }
    };
    let ahat = at - &l_gain * c;
    let mut poles: Vec<f64> = crate::linalg::complex_eigenvalues(&ahat)
        .map(|z| z.iter().map(|z| z.re).collect())
        .unwrap_or_else(|| vec![f64::NAN; n]);
    poles.sort_by(|a, b| b.partial_cmp(a).unwrap_or(std::cmp::Ordering::Equal));
    if poles[0].is_nan() || poles[0] >= 0.0 {
        return Err(Error::value(
            "l_gain",
            format!("Ã − L C is not Hurwitz (max Re λ = {:.3e})", poles[0]),
        ));
    }
    // κ, η from Â'P + PÂ = −I (lyap solves A X + X A' + Q = 0, so pass A = Â').
    let pl = lyap(&ahat.transpose(), &DMatrix::identity(n, n))?;
    let ev = crate::linalg::symmetric_eigenvalues(&pl)
        .ok_or_else(|| Error::design("the Lyapunov solution of Â'P + PÂ = −I is not finite"))?;
    let (emin, emax) = (ev.min(), ev.max());
    let kappa = match spec.kappa {
        Some(k) => {
            overridden.push("kappa".into());
            k
        }
        None => (emax / emin).sqrt(),
    };
    let eta = match spec.eta {
        Some(e) => {
            overridden.push("eta".into());
            e
        }
        None => 1.0 / (2.0 * emax),
    };
    if !(kappa.is_finite() && kappa >= 1.0 && eta.is_finite() && eta > 0.0) {
        return Err(Error::value(
            "kappa/eta",
            format!("need κ >= 1 and η > 0 (got κ = {kappa}, η = {eta})"),
        ));
    }
    let xt0 = match &spec.x_tilde0 {
        Some(v) => {
            if v.len() != n {
                return Err(Error::shape(
                    "x_tilde0",
                    format!("({n},)"),
                    format!("({},)", v.len()),
                ));
            }
            v.norm()
        }
        None => 0.0,
    };
    let r0 = (sys.n_plants() as f64).sqrt() * spec.mu + xt0;
    let gca = &sys.g * c * &sys.a;
    let gca_norm = norm2(&gca);
    let mut c_atk = vec![];
    let mut c_atk1_b = vec![];
    let mut c_atk_ahat = vec![];
    let mut pw = DMatrix::<f64>::identity(n, n);
    for _ in 1..=l {
        c_atk1_b.push(norm2(&(c * &pw * &sys.b)));
        pw = &pw * at;
        c_atk.push(norm2(&(c * &pw)));
        c_atk_ahat.push(norm2(&(c * &pw * &ahat)));
    }
    let mut pa = c.clone();
    for _ in 0..=l {
        pa = &pa * &ahat;
    }
    let c_ahat_l1_norm = norm2(&pa);
    let (h, ng) = match spec.bound {
        BoundKind::Lyapunov => grid(horizon, eta, &spec.q),
        BoundKind::Envelope => {
            let (_, ng) = grid(horizon, 0.0, &spec.q);
            let ng = ng.max(500);
            (horizon / ng as f64, ng)
        }
    };
    let q_max = (0..=ng)
        .map(|i| spec.q.eval(i as f64 * h))
        .fold(0.0, f64::max);
    let bm = 1.0 + spec.beta_margin;
    let mm = 1.0 + spec.m_margin;
    // The bounds b_M(t) ≥ |M r(s)| for s ≥ t: M = GCA, CÃ^k, CÃ^kÂ, CÂ^{l+1}.
    let mut mats = vec![gca.clone()];
    let mut pw = DMatrix::<f64>::identity(n, n);
    for _ in 1..=l {
        pw = &pw * at;
        mats.push(c * &pw);
    }
    let mut pw = DMatrix::<f64>::identity(n, n);
    for _ in 1..=l {
        pw = &pw * at;
        mats.push(c * &pw * &ahat);
    }
    mats.push(pa.clone());
    mats.push(DMatrix::identity(n, n));
    let bounds: Vec<Vec<f64>> = match spec.bound {
        BoundKind::Lyapunov => mats
            .iter()
            .map(|m| {
                let nm = norm2(m);
                (0..=ng)
                    .map(|i| nm * kappa * r0 * (-eta * i as f64 * h).exp())
                    .collect()
            })
            .collect(),
        BoundKind::Envelope => envelope(&ahat, &mats, r0, h, ng),
    };
    crate::interrupt::poll_now()?;
    let b_gca = &bounds[0];
    let b_catk = &bounds[1..=l];
    let b_catk_ahat = &bounds[l + 1..=2 * l];
    let b_lip = &bounds[2 * l + 1];
    let b_r = &bounds[2 * l + 2];
    let b = Profile::Table(Table::new(0.0, h, 1, b_r.clone())?);
    // The finite-time window (its estimate is used from t_c on).
    let ft = if injection == InjectionKind::FiniteTime {
        Some(choose_window(
            sys,
            &l_gain,
            spec,
            horizon,
            &b,
            r0,
            l,
            &mut overridden,
        )?)
    } else {
        None
    };
    // |GCA (x − x̂(t))| ≤ e_gca(t): before the first window x̂ = x̃ and the envelope b_GCA holds;
    // after window i, the projection gives b_GCA + |GCA|·b, and the estimate's design gives
    // ESTIMATE_MARGIN·|GCA|·e_i·G (e_i its predicted error, G the peak of ‖e^{Âτ}‖ over one
    // window, which is as long as an estimate ages): the smaller of the two.
    let e_gca = |t: f64, i: usize| -> f64 {
        let Some(w) = &ft else { return b_gca[i] };
        match w.all.iter().rev().find(|r| r.t <= t + 1e-12 * horizon) {
            None => b_gca[i],
            Some(r) => (b_gca[i] + gca_norm * b_r[i]).min(gca_norm * r.error_bound),
        }
    };
    // A profile from samples on the grid: Exp if it is one (Lyapunov, constant q), a constant
    // (its value at 0, the largest) for constant gains, a table otherwise.
    let profile = |vals: &[f64], exp: Option<(f64, f64)>| -> Result<Profile> {
        if !spec.time_varying_gains {
            return Ok(Profile::Constant(vals.iter().copied().fold(0.0, f64::max)));
        }
        if let (BoundKind::Lyapunov, Some((c0, c1))) = (spec.bound, exp) {
            return Ok(Profile::Exp { c0, c1, rate: eta });
        }
        Ok(Profile::Table(Table::new(0.0, h, 1, vals.to_vec())?))
    };
    let q_const = match spec.q {
        Bound::Constant(q) => Some(q),
        Bound::Table(_) => None,
    };
    // β(t) = (1 + β_margin)(q(t) + b_GCA(t)) + ε_s. Always time varying unless overridden (the
    // paper's constant β is `time_varying_gains = false`: its largest value).
    // With the finite-time observer, from t_c on |GCA(x − x̂)| ≤ |GCA r| + |GCA|·b (the
    // projection): the added term starts one grid step early so that interpolation covers t_c.
    let beta_vals: Vec<f64> = (0..=ng)
        .map(|i| {
            let t = i as f64 * h;
            // The worst of the neighbouring grid points, so that interpolation covers a switch.
            let e = [t - h, t, t + h]
                .iter()
                .map(|&s| e_gca(s.max(0.0), i))
                .fold(0.0, f64::max);
            bm * (spec.q.eval(t) + e) + spec.eps_s
        })
        .collect();
    let beta = match &spec.beta {
        Some(b) => {
            b.validate("beta")?;
            overridden.push("beta".into());
            b.clone()
        }
        None if ft.is_some() => {
            if spec.time_varying_gains {
                Profile::Table(Table::new(0.0, h, 1, beta_vals.clone())?)
            } else {
                Profile::Constant(beta_vals.iter().copied().fold(0.0, f64::max))
            }
        }
        None => profile(
            &beta_vals,
            q_const.map(|q| (bm * q + spec.eps_s, bm * gca_norm * kappa * r0)),
        )?,
    };
    let beta_vals: Vec<f64> = (0..=ng).map(|i| beta.eval(i as f64 * h)).collect();
    let delta_term = spec
        .delta_term
        .unwrap_or(spec.coordinates == Coordinates::Paper);
    let m = match &spec.m_gains {
        Some(g) => {
            overridden.push("m_gains".into());
            g.clone()
        }
        None => (0..l)
            .map(|k| {
                let vals: Vec<f64> = (0..=ng)
                    .map(|i| {
                        let d = if delta_term {
                            c_atk1_b[k] * 2.0 * beta_vals[i]
                        } else {
                            0.0
                        };
                        mm * (b_catk[k][i] + d) + spec.m_floor
                    })
                    .collect();
                let exp = match (delta_term, &spec.beta, q_const) {
                    (false, _, _) => Some((spec.m_floor, mm * c_atk[k] * kappa * r0)),
                    (true, None, Some(q)) => Some((
                        mm * c_atk1_b[k] * 2.0 * (bm * q + spec.eps_s) + spec.m_floor,
                        mm * (c_atk[k] * kappa * r0
                            + c_atk1_b[k] * 2.0 * bm * gca_norm * kappa * r0),
                    )),
                    _ => None,
                };
                profile(&vals, exp)
            })
            .collect::<Result<Vec<_>>>()?,
    };
    let st_alpha = match &spec.st_alpha {
        Some(g) => {
            overridden.push("st_alpha".into());
            g.clone()
        }
        None => (0..l)
            .map(|k| {
                let vals: Vec<f64> = b_catk_ahat[k]
                    .iter()
                    .map(|b| mm * b + spec.m_floor)
                    .collect();
                profile(&vals, Some((spec.m_floor, mm * c_atk_ahat[k] * kappa * r0)))
            })
            .collect::<Result<Vec<_>>>()?,
    };
    let st_lambda = match &spec.st_lambda {
        Some(g) => {
            overridden.push("st_lambda".into());
            g.clone()
        }
        None => st_alpha
            .iter()
            .map(|a| {
                let vals: Vec<f64> = (0..=ng)
                    .map(|i| 1.5 * a.eval(i as f64 * h).sqrt())
                    .collect();
                profile(&vals, None)
            })
            .collect::<Result<Vec<_>>>()?,
    };
    // The differentiator's L(t) ≥ |C Â^{l+1} r(t)|.
    let lipschitz = match &spec.lipschitz {
        Some(g) => {
            overridden.push("lipschitz".into());
            g.clone()
        }
        None => {
            let vals: Vec<f64> = b_lip.iter().map(|b| mm * b + spec.m_floor).collect();
            profile(
                &vals,
                Some((spec.m_floor, mm * c_ahat_l1_norm * kappa * r0)),
            )?
        }
    };
    // τ.
    let min_tau = 2.0 * spec.filter_order.max(1) as f64 * spec.dt;
    let (tau, tau_rule) = match spec.tau {
        Some(t) => {
            overridden.push("tau".into());
            (t, "given".to_string())
        }
        None => {
            let t = spec.dt.sqrt();
            if t >= min_tau {
                (t, "τ = √dt".to_string())
            } else {
                (
                    min_tau,
                    format!("τ = 2·order·dt (√dt = {t:.3e} was below it)"),
                )
            }
        }
    };
    // The stack the estimate inverts: the differentiator's (Â, C), the hierarchy's (Ã, C).
    let (h_pinv_norm, h_conditioning) = match injection {
        InjectionKind::Differentiator => {
            let mut hh = DMatrix::zeros((l + 1) * p, n);
            let mut blk = c.clone();
            for k in 0..=l {
                hh.rows_mut(k * p, p).copy_from(&blk);
                blk = &blk * &ahat;
            }
            (norm2(&crate::linalg::pinv(&hh)), conditioning(&hh))
        }
        _ => (norm2(&sys.h_pinv), conditioning(&sys.h)),
    };
    let mut warnings = vec![];
    if h_conditioning.is_nan() || h_conditioning < MIN_CONDITIONING {
        warnings.push(format!(
            "the observability stack H is poorly conditioned: σ_min/σ_max = {h_conditioning:.3e} < {MIN_CONDITIONING:.0e} (|H⁺| = {h_pinv_norm:.3e}, l = {l}): a direction of the state barely reaches the outputs, so rounding and noise enter the estimate amplified by ~{:.1e}; improve C (measure that direction) or rescale the states",
            1.0 / h_conditioning.max(f64::MIN_POSITIVE)
        ));
    }
    if let Some(w) = &ft {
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
    Ok(Gains {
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
        r_bound0: match spec.bound {
            BoundKind::Lyapunov => kappa * r0,
            BoundKind::Envelope => r0 * (norm2(&ahat) * h).exp(),
        },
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
        b,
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
        beta_fallback: match (&ft, &spec.beta) {
            (Some(_), None) => Some(Profile::Table(Table::new(
                0.0,
                h,
                1,
                (0..=ng)
                    .map(|i| {
                        let t = i as f64 * h;
                        let q = [t - h, t, t + h]
                            .iter()
                            .map(|&s| spec.q.eval(s.max(0.0)))
                            .fold(0.0, f64::max);
                        bm * (q + b_gca[i]) + spec.eps_s
                    })
                    .collect(),
            )?)),
            _ => None,
        },
        taylor_order: ft.as_ref().map_or(0, |w| w.taylor),
    })
}

/// The chosen windows of the finite-time observer.
#[derive(Clone, Debug)]
pub struct WindowChoice {
    /// t_c = K_w dt.
    pub t_c: f64,
    /// K_w.
    pub window: usize,
    /// Δ.
    pub spacing: usize,
    /// S.
    pub points: usize,
    /// ‖N‖_F.
    pub noise_gain: f64,
    /// σ_min/σ_max of Ψ.
    pub conditioning: f64,
    /// Predicted error at t_c.
    pub predicted: f64,
    /// Target error.
    pub target: f64,
    /// predicted ≤ target.
    pub meets: bool,
    /// How it was chosen.
    pub rule: String,
    /// Every window (the earlier, shorter ones improve on the prior before t_c), shortest first.
    pub all: Vec<WindowReport>,
    /// Taylor order of the exact update.
    pub taylor: usize,
}

/// The factor on a window's predicted (RMS) error in the bound that β covers after it.
pub const ESTIMATE_MARGIN: f64 = 10.0;

/// `max_{0 ≤ τ ≤ t} ‖e^{Â τ}‖₂` (on 50 steps, times `e^{‖Â‖ h}` between them).
fn window_peak(ahat: &DMatrix<f64>, t: f64) -> f64 {
    let h = t / 50.0;
    let scale = crate::linalg::safe_norm(ahat) * h;
    if !(scale.is_finite() && scale < 700.0) {
        return f64::INFINITY;
    }
    let step = (ahat * h).exp();
    let mut e = DMatrix::<f64>::identity(ahat.nrows(), ahat.nrows());
    let mut peak = 1.0f64;
    let n = ahat.nrows();
    for _ in 0..50 {
        e = &e * &step;
        // From n̄ ≥ 64 on the O(n̄²) bound √(‖E‖₁ ‖E‖_∞) ≥ ‖E‖₂ (as in `envelope`).
        peak = peak.max(if n >= 64 { norm2_upper(&e) } else { norm2(&e) });
    }
    peak * (norm2(ahat) * h).exp()
}

/// The last window is used only if its predicted error is at most this part of r0; an earlier
/// one if at most ten times that and half the prior's bound b(t).
pub const USEFUL_FRACTION: f64 = 1.0;

/// The part of r0 that a window's error bound always allows (see [`choose_window`]).
pub const CHECK_FLOOR: f64 = 1e-3;

/// Windows shorter than this (samples) get no run-time check.
pub const MIN_CHECKED_WINDOW: usize = 10;

/// Largest number of stored window gains (Σ S·n̄·p̄ numbers, 8 MB).
pub const WINDOW_STORAGE_MAX: usize = 1 << 20;

/// Relative floor of the window's model error at dt = 1e-4: `σ_f = r0 ‖C‖ · max(MODEL_FLOOR ·
/// (dt/1e-4)², 1e-14)`. What remains is the curvature of s within a sample (its linear part
/// is modelled), which accumulates as dt²; measured on the output-feedback suite (the error
/// of each window's estimate over its noise gain reached 4e-11 at r0‖C‖ ≈ 6, docs/observer.md).
pub const MODEL_FLOOR: f64 = 3e-12;

/// The windows of the finite-time observer.
///
/// The last window ends at t_c: the given `spec.t_c`, or the first of `{0.005, 0.01, 0.02,
/// 0.05}·T` whose predicted error `√(σ² + σ_f²)·‖N‖_F` (σ: `spec.noise`, σ_f: [`MODEL_FLOOR`])
/// is at most the target `1e-3 μ`, else the candidate with the smallest predicted error
/// (flagged as missing the target). Before it, windows of K/2, K/4, … samples (while they have
/// enough points) whose predicted error is below half the prior's bound b(t) replace the prior
/// early: the transient before t_c is what the cost pays for. At most 101 points a window and
/// [`WINDOW_STORAGE_MAX`] stored numbers in all.
pub fn choose_window(
    sys: &MultiPlant,
    l_gain: &DMatrix<f64>,
    spec: &ControllerSpec,
    horizon: f64,
    b: &Profile,
    r0: f64,
    l: usize,
    overridden: &mut Vec<String>,
) -> Result<WindowChoice> {
    use oism_core::finite_time::{ErrorModel, Window};
    let plant = oism_core::StackedPlant::new(plant_blocks(sys))?;
    let model = ErrorModel::new(&plant, l_gain, spec.dt)?;
    let (n, p) = (sys.n(), sys.p());
    let dt = spec.dt;
    let floor = r0 * norm2(&sys.c) * (MODEL_FLOOR * (dt / 1e-4).powi(2)).max(1e-14);
    let sigma = (spec.noise * spec.noise + floor * floor).sqrt();
    let target = 1e-3 * spec.mu.max(f64::MIN_POSITIVE);
    let max_points = (WINDOW_STORAGE_MAX / (n * p).max(1)).clamp(2, 101);
    // Enough points for the outputs to determine the state, with room to average.
    let min_points = ((2 * n).div_ceil(p) + 1).min(max_points);
    // Truncation of the early windows: a direction of r is estimated only if noise (σ_eff per
    // output sample) moves it by less than r0 (dropping it leaves up to r0 there).
    // The early windows are replaced within one window and projected onto b(t), so they may
    // trust the model more: a tenth of the floor.
    let sigma_early = (spec.noise * spec.noise + 0.01 * floor * floor).sqrt();
    let early_floor = sigma_early / r0.max(f64::MIN_POSITIVE);
    // Δ first (the fewest samples between points that keeps S ≤ max_points), then K rounded up
    // to a multiple of it: windows of any length, not only multiples of 100.
    let shape = |k: usize| -> (usize, usize, usize) {
        let spacing = if k == 0 {
            1
        } else {
            k.div_ceil(max_points - 1).max(1)
        };
        let window = spacing * k.div_ceil(spacing);
        (window, spacing, window / spacing + 1)
    };
    let build_with = |k: usize, floor: f64| -> Result<WindowReport> {
        crate::interrupt::poll_now()?;
        let (window, spacing, points) = shape(k);
        let g = model.window(Window {
            window,
            spacing,
            floor,
            residual_tol: f64::INFINITY,
            error_bound: f64::INFINITY,
        })?;
        Ok(WindowReport {
            t: window as f64 * dt,
            window,
            spacing,
            points,
            noise_gain: g.noise_gain,
            conditioning: g.conditioning,
            predicted_error: sigma * g.noise_gain,
            floor,
            rank: g.rank,
            residual_tol: f64::INFINITY,
            error_bound: f64::INFINITY,
        })
    };
    let build = |k: usize| -> Result<WindowReport> {
        let w = build_with(k.max(min_points - 1), 0.0)?;
        if w.rank < n {
            return Err(Error::value(
                "t_c",
                format!(
                    "a window of {} samples does not determine the state",
                    w.window
                ),
            ));
        }
        Ok(w)
    };
    let steps = |t: f64| ((t / dt).round() as usize).max(1);
    let (last, rule) = if let Some(t) = spec.t_c {
        if !(t.is_finite() && t > 0.0 && t < horizon) {
            return Err(Error::value(
                "t_c",
                format!("{t} must be finite, > 0 and below the horizon {horizon}"),
            ));
        }
        overridden.push("t_c".into());
        (build(steps(t))?, format!("given ({t} s)"))
    } else {
        let mut best: Option<WindowReport> = None;
        let mut last_err = None;
        let mut chosen = None;
        for frac in [0.005, 0.01, 0.02, 0.05] {
            let k = steps(frac * horizon);
            if (k as f64) * dt >= horizon {
                continue;
            }
            match build(k) {
                Ok(w) if w.predicted_error <= target => {
                    let rule = format!(
                        "the shortest of {{0.005, 0.01, 0.02, 0.05}}·T whose predicted error {:.2e} <= 1e-3·μ (σ = {:.1e}, l = {l})",
                        w.predicted_error, spec.noise
                    );
                    chosen = Some((w, rule));
                    break;
                }
                Ok(w) => {
                    if best
                        .as_ref()
                        .is_none_or(|b| w.predicted_error < b.predicted_error)
                    {
                        best = Some(w);
                    }
                }
                Err(e) => last_err = Some(e),
            }
        }
        match (chosen, best) {
            (Some(c), _) => c,
            (None, Some(w)) => {
                let rule = format!(
                    "none of {{0.005, 0.01, 0.02, 0.05}}·T meets 1e-3·μ = {:.2e} (σ = {:.1e}, l = {l}); the least predicted error {:.2e} was taken",
                    target, spec.noise, w.predicted_error
                );
                (w, rule)
            }
            (None, None) => {
                return Err(last_err.unwrap_or_else(|| {
                    Error::value(
                        "t_c",
                        format!("the horizon {horizon} is too short for a window of {min_points} points at dt = {dt}"),
                    )
                }))
            }
        }
    };
    if last.t >= horizon {
        return Err(Error::value(
            "t_c",
            format!(
                "the window ({} s) does not fit in the horizon {horizon}",
                last.t
            ),
        ));
    }
    // Earlier windows: 0.7 K, 0.49 K, …, 1 and y(0) alone (truncated where they cannot resolve a
    // direction), kept when their predicted error is a small part of the prior's r0.
    let mut all = vec![last.clone()];
    let mut stored = last.points * n * p;
    let mut k = last.window * 7 / 10;
    loop {
        // The storage cap is checked before the (SVD) work of a window.
        let (window, _, points) = shape(k);
        if window < all[0].window && stored + points * n * p <= WINDOW_STORAGE_MAX {
            if let Ok(w) = build_with(k, early_floor) {
                if w.predicted_error <= (0.5 * b.eval(w.t)).min(10.0 * USEFUL_FRACTION * r0) {
                    stored += w.points * n * p;
                    all.insert(0, w);
                }
            }
        }
        // y(0) alone (k = 0) only without designed noise: with noise x̂(0) stays the prior
        // x̃(0), never worse whatever the noise draws.
        if k == 0 || (k == 1 && spec.noise > 0.0) {
            break;
        }
        k = if k <= 2 { k - 1 } else { k * 7 / 10 };
    }
    // The run-time check of each full-rank window: its error is designed below
    // ESTIMATE_MARGIN·e_i·G (what β covers), so the output residual stays below ‖C‖ times that
    // plus the noise (6σ per output).
    let peak = window_peak(&(&sys.a_tilde - l_gain * &sys.c), last.t);
    let c_norm = norm2(&sys.c);
    for w in &mut all {
        // A truncated window leaves the unresolved part of r(0) (≤ r0) in its error. The
        // floor CHECK_FLOOR·r0 keeps the run-time checks to gross contradictions (model error):
        // the model's own residual in the first samples is not white, and reached 100× a short
        // window's predicted error on §6.
        w.error_bound = peak
            * (ESTIMATE_MARGIN * w.predicted_error
                + CHECK_FLOOR * r0
                + if w.rank < n { r0 } else { 0.0 });
        // Windows of a few samples see the largest intra-sample motion of s (the error is
        // largest at the start), which the floor does not cover (measured: up to 4× their
        // predicted error, which ε_s in β absorbs): no run-time check for them.
        if w.rank == n && w.window >= MIN_CHECKED_WINDOW {
            w.residual_tol = c_norm * w.error_bound + 6.0 * sigma * (p as f64).sqrt();
        }
    }
    let last = all.last().cloned().unwrap_or(last);
    // A window whose predicted error is not a small part of r0 (noise beyond what the windows
    // can average) would only replace the prior by noise: then no window at all, and x̂ is the
    // exactly advanced Luenberger x̃.
    let (all, rule) = if last.predicted_error > USEFUL_FRACTION * r0 {
        (
            vec![],
            format!(
                "no window: the least predicted error {:.2e} exceeds {USEFUL_FRACTION}·r0 = {:.2e} (σ = {:.1e}, l = {l}), so x̂ is the Luenberger prior x̃ alone",
                last.predicted_error,
                USEFUL_FRACTION * r0,
                spec.noise
            ),
        )
    } else {
        (all, rule)
    };
    let none = all.is_empty();
    Ok(WindowChoice {
        t_c: if none { 0.0 } else { last.t },
        window: if none { 0 } else { last.window },
        spacing: if none { 0 } else { last.spacing },
        points: if none { 0 } else { last.points },
        noise_gain: last.noise_gain,
        conditioning: last.conditioning,
        predicted: last.predicted_error,
        target,
        meets: !none && last.predicted_error <= target,
        rule,
        all,
        taylor: model.taylor_order(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rand_mat(seed: u64, r: usize, c: usize) -> DMatrix<f64> {
        let mut s = crate::simulate::SplitMix64::new(seed);
        DMatrix::from_fn(r, c, |_, _| s.uniform() * 2.0 - 1.0)
    }

    #[test]
    fn lyapunov_both_paths() {
        for &n in &[4usize, 25] {
            let a = rand_mat(n as u64, n, n) - DMatrix::identity(n, n) * (n as f64);
            let q = DMatrix::identity(n, n);
            let x = lyap(&a, &q).unwrap();
            assert!((&a * &x + &x * a.transpose() + &q).norm() < 1e-9 * x.norm());
            let x2 = lyap_smith(&a, &q).unwrap();
            assert!((x2 - &x).norm() < 1e-8 * x.norm(), "n = {n}");
        }
    }

    #[test]
    fn care_stabilises_an_unstable_pair() {
        let a = DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 2.0, 1.0, 0.5]);
        let b = DMatrix::from_row_slice(3, 1, &[0.0, 0.0, 1.0]);
        let x = care(&a, &b, &DMatrix::identity(3, 3), &DMatrix::identity(1, 1)).unwrap();
        let acl = &a - &b * b.transpose() * &x;
        assert!(acl.complex_eigenvalues().iter().all(|z| z.re < 0.0));
        assert!(x.symmetric_eigenvalues().min() > 0.0);
    }
}
