//! What the tuning is given (docs/method.md §2–§3): the bound `q(t) ≥ |γ(t)|` of A2
//! ([`Bound`]), the bound μ of A3, dt, the observer's options (coordinates, [`InjectionKind`],
//! the bound b(t) as [`BoundKind`]) and an override for every derived gain, with the defaults
//! of [`ControllerSpec::new`] and the paper's realisation [`ControllerSpec::paper`];
//! [`ControllerSpec::build`] turns it into a controller.
use super::sliding::DEFAULT_SWITCHING;
use super::Gains;
use crate::model::MultiPlant;
use crate::MinMaxDesign;
use nalgebra::{DMatrix, DVector};
use oism_core::{
    Controller, ControllerConfig, Coordinates, Error, Injection, ObserverConfig, PlantBlocks,
    Profile, Result, Switching, Table,
};
use serde::{Deserialize, Serialize};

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
    pub(super) fn eval(&self, t: f64) -> f64 {
        match self {
            Bound::Constant(c) => *c,
            Bound::Table(tab) => {
                let mut o = [0.0];
                tab.eval_into(t, &mut o);
                o[0]
            }
        }
    }
    /// The largest q (of a table: its largest entry).
    pub fn max(&self) -> f64 {
        match self {
            Bound::Constant(c) => *c,
            Bound::Table(t) => t.values.iter().copied().fold(0.0, f64::max),
        }
    }
    pub(super) fn validate(&self) -> Result<()> {
        let p = match self {
            Bound::Constant(c) => Profile::Constant(*c),
            Bound::Table(t) => Profile::Table(t.clone()),
        };
        p.validate("q")
    }
}

/// How the decaying bound on `|M r(t)|` (r = x − x̃, |r(0)| ≤ r0) is obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum BoundKind {
    /// The paper's eq. (24) with the constants of docs/method.md §3.1: `|M|·κ e^{−ηt} r0`, κ = √cond(P_l),
    /// η = 1/(2λ_max(P_l)). Exponential profiles; conservative in κ and in the rate.
    Lyapunov,
    /// The exact envelope `r0 · sup_{s ≥ t} ‖M e^{Â s}‖₂` on a grid (nalgebra's `exp`), made
    /// rigorous between grid points; tabulated profiles. Decays at the true rate of Â.
    #[default]
    Envelope,
}

/// Which output injection the observer uses (see [`oism_core::observer`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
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
    /// and `noise`, see [`choose_window`](super::choose_window)).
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
        let (gains, window_gains) = super::tune_with_windows(sys, self, horizon)?;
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
        // The windows' least squares and the stacked plant (H⁺: an SVD) done once (the
        // tuning's, checked to match).
        let c = Controller::with_plant(config, sys.stacked().clone(), window_gains)?;
        Ok((c, gains))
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

/// The loop's view of the plants (the blocks of the system's stacked plant).
pub fn plant_blocks(sys: &MultiPlant) -> Vec<PlantBlocks> {
    sys.stacked().blocks().to_vec()
}

/// Checks the scalars of a spec and the horizon, and resolves [`InjectionKind::Auto`].
pub(super) fn validate(spec: &ControllerSpec, horizon: f64) -> Result<InjectionKind> {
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
    // The one dt-against-T rule (the bindings and configs defer to it): at least two samples.
    if spec.dt >= horizon {
        return Err(Error::value(
            "dt",
            format!(
                "must be < the design's horizon T = {horizon}, got {}",
                spec.dt
            ),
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
    Ok(injection)
}
