//! The observer (paper §IV, docs/method.md §3), for any observability index l: the Luenberger
//! prior that every estimator shares, and the estimator of its error chosen by [`Injection`],
//! one module and one state type each.
//!
//! **Luenberger prior** (paper eq. (22), docs/method.md §3.1): `x̃' = Ã x̃ + F + L (y − C x̃)`,
//! `F = B (u0 + G C A x̂) + d`, so that `r = x − x̃` obeys `r' = Â r` with `Â = Ã − L C` on the
//! sliding motion.
//!
//! **Estimators** of r (or of the equivalent injections `C Ã^k r`), each beside the paper's choice:
//!
//! - [`Injection::FiniteTime`] ([`finite_time`], the default, docs/method.md §3.2): the
//!   finite-time estimate of r from the outputs over windows, on the exact sampled error model.
//! - [`Injection::UnitVector`] (`hierarchy`, the paper's, docs/method.md §3.3): the hierarchy of
//!   sliding-mode levels with `v^k = M_k(t) unit(s^k)` and first- or higher-order filters, gains
//!   `M_k(t)` as [`Profile`]s: constant (paper) or following the decaying bound of `|r(t)|` (see
//!   `oism_design::tuning`); `x̂ = x̃ + H⁺ [y − C x̃; v̄^1; …; v̄^l]` (`pinv`).
//! - [`Injection::SuperTwisting`] (`super_twisting`): the same levels with super-twisting
//!   injections, whose integral term is the equivalent injection.
//! - [`Injection::Differentiator`] (`differentiator`): Levant's differentiator of order l on
//!   `e_y = y − C x̃` in place of the hierarchy, `x̂ = x̃ + H_Â⁺ [e_y; z_1; …; z_l]`.
//!
//! **Coordinates.** [`Coordinates::SlidingCompensated`]: the observer runs on `z = x − B s`.
//! Since `s' = δ` exactly (docs/method.md §2), `z' = Ã z + Ã B s + F` carries no switching
//! term, and its output `C z = y − C B s` is known; then `x̂ = ẑ + B s`.
//! [`Coordinates::Paper`] is the paper's.
//!
//! All updates are one explicit Euler step per sample (docs/method.md §5), except the
//! finite-time estimator's exact sampled prior.
mod differentiator;
pub mod finite_time;
mod hierarchy;
mod pinv;
mod super_twisting;

use crate::error::{Error, Result};
use crate::gains::Profile;
use crate::model::StackedPlant;
use crate::num;
use alloc::{format, vec, vec::Vec};
use differentiator::{Differentiator, DifferentiatorState};
pub use finite_time::Window;
use finite_time::{FiniteTime, FiniteTimeState};
use hierarchy::{HierarchyState, UnitVector};
use nalgebra::{DMatrix, DVector};
use pinv::PinvApply;
use super_twisting::SuperTwistingState;

/// In which coordinates the observer runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Coordinates {
    /// The paper's: the observer reconstructs x from y, and sees the switching term `B δ`.
    Paper,
    /// On `z = x − B s` (output `y − C B s`, drift `Ã B s + F`), free of the switching term.
    #[default]
    SlidingCompensated,
}

/// The output injection of each hierarchy level.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Injection {
    /// The paper's `v^k = M_k(t) unit(s^k)`, low-pass filtered. `gains` has l entries (or one,
    /// used at every level).
    UnitVector {
        /// `M_k(t)`, k = 1..l.
        gains: Vec<Profile>,
    },
    /// Super-twisting `v^k = λ_k |s^k|^{1/2} unit(s^k) + w^k`, `w^k' = α_k unit(s^k)`; `w^k`
    /// estimates the equivalent injection. l entries each (or one).
    SuperTwisting {
        /// `α_k(t)` (integral gain, must exceed the bound on `|v_eq^k'|`).
        alpha: Vec<Profile>,
        /// `λ_k(t)` (proportional gain, e.g. `1.5 √α_k`).
        lambda: Vec<Profile>,
    },
    /// The finite-time estimate of the Luenberger error from the outputs over a window of
    /// `window` samples, with the exact sampled error model (see [`crate::finite_time`]); the
    /// default. Needs sliding-compensated coordinates; the filter options do not apply.
    FiniteTime {
        /// The windows, lengthening: each estimate replaces the previous one (the first the
        /// prior x̃) at its sample K; the last K is t_c/dt.
        windows: Vec<Window>,
        /// b(t) ≥ |x − x̃(t)|, the a-priori bound that `x̂ − x̃` is projected onto.
        bound: Profile,
    },
    /// Levant's differentiator of order l on `e_y` in place of the hierarchy.
    Differentiator {
        /// `L(t)`, a bound on `|e_y^{(l+1)}| = |C Â^{l+1} r|`.
        lipschitz: Profile,
        /// `λ_0..λ_l` (empty: [`LEVANT_LAMBDA`]).
        #[cfg_attr(feature = "serde", serde(default))]
        lambda: Vec<f64>,
    },
}

/// Levant's parameters `λ_0, λ_1, …` of the recursive differentiator (orders up to 7).
pub const LEVANT_LAMBDA: [f64; 8] = [1.1, 1.5, 2.0, 3.0, 5.0, 7.0, 10.0, 12.0];

/// The largest order of [`Injection::Differentiator`] (so that l ≤ 7).
pub const MAX_DIFFERENTIATOR_ORDER: usize = 7;

/// The observer's configuration.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ObserverConfig {
    /// Luenberger gain L (n̄×p̄), with `Ã − L C` Hurwitz.
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_mat"))]
    pub l_gain: DMatrix<f64>,
    /// Filter time constant τ (> dt; each of the `filter_order` stages has τ/filter_order > dt).
    pub tau: f64,
    /// Number of cascaded first-order stages (1 = the paper's filter).
    pub filter_order: usize,
    /// The injection.
    pub injection: Injection,
    /// The coordinates.
    pub coordinates: Coordinates,
    /// Lag compensation of the filter (needs `filter_order ≥ 2`): the estimate of `v_eq^k` is
    /// `v̄ + τ v̄' = q w_{q−1} − (q−1) w_q` from the last two of the q stages, whose transfer
    /// `(1 + τs)/(1 + τs/q)^q` has no first-order lag (error `O(τ²)·v_eq''`) and rolls off as
    /// `(ωτ)^{−(q−1)}`. Default false (the paper's plain filter).
    #[cfg_attr(feature = "serde", serde(default))]
    pub lag_compensation: bool,
}

impl ObserverConfig {
    /// Checks the configuration against the plant and the sample time.
    pub fn validate(&self, plant: &StackedPlant, dt: f64) -> Result<()> {
        let (n, p, l) = (plant.n(), plant.p(), plant.observability_index());
        if self.l_gain.nrows() != n || self.l_gain.ncols() != p {
            return Err(Error::shape(
                "observer.l_gain",
                format!("{n}x{p}"),
                format!("{}x{}", self.l_gain.nrows(), self.l_gain.ncols()),
            ));
        }
        crate::error::check_finite("observer.l_gain", self.l_gain.as_slice())?;
        if !(self.tau.is_finite() && self.tau > 0.0) {
            return Err(Error::value(
                "observer.tau",
                format!("τ = {} must be finite and > 0", self.tau),
            ));
        }
        let check_list = |name: &str, g: &[Profile]| -> Result<()> {
            if g.len() != l && g.len() != 1 {
                return Err(Error::shape(
                    name,
                    format!("{l} gains (one per level) or 1"),
                    g.len(),
                ));
            }
            for (i, p) in g.iter().enumerate() {
                p.validate(&format!("{name}[{i}]"))?;
            }
            Ok(())
        };
        match &self.injection {
            Injection::UnitVector { gains } => {
                check_list("observer.injection.gains", gains)?;
                if self.filter_order == 0 {
                    return Err(Error::value(
                        "observer.filter_order",
                        "the unit-vector injection needs at least one filter stage",
                    ));
                }
            }
            Injection::SuperTwisting { alpha, lambda } => {
                check_list("observer.injection.alpha", alpha)?;
                check_list("observer.injection.lambda", lambda)?;
            }
            Injection::FiniteTime { bound, .. } => {
                bound.validate("observer.injection.bound")?;
                if self.coordinates != Coordinates::SlidingCompensated {
                    return Err(Error::value(
                        "observer.coordinates",
                        "the finite-time observer needs sliding-compensated coordinates (its error model has no unknown input only there)",
                    ));
                }
            }
            Injection::Differentiator { lipschitz, lambda } => {
                lipschitz.validate("observer.injection.lipschitz")?;
                if l > MAX_DIFFERENTIATOR_ORDER {
                    return Err(Error::value("observer.injection", format!("the differentiator supports l <= {MAX_DIFFERENTIATOR_ORDER}, the system has l = {l}")));
                }
                if !lambda.is_empty() && lambda.len() != l + 1 {
                    return Err(Error::shape(
                        "observer.injection.lambda",
                        format!("{} numbers (λ_0..λ_l) or none", l + 1),
                        lambda.len(),
                    ));
                }
                if lambda.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                    return Err(Error::value(
                        "observer.injection.lambda",
                        "entries must be finite and > 0",
                    ));
                }
            }
        }
        let no_filter = matches!(
            self.injection,
            Injection::Differentiator { .. } | Injection::FiniteTime { .. }
        );
        if self.lag_compensation && self.filter_order < 2 && !no_filter {
            return Err(Error::value(
                "observer.lag_compensation",
                "needs filter_order >= 2",
            ));
        }
        if self.filter_order > 8 {
            return Err(Error::value(
                "observer.filter_order",
                format!("{} stages is more than the 8 supported", self.filter_order),
            ));
        }
        if self.filter_order > 0 && !no_filter {
            let stage = self.tau / self.filter_order as f64;
            if stage <= dt {
                return Err(Error::value(
                    "observer.tau",
                    format!("each filter stage needs τ/{} = {stage} > dt = {dt} (explicit Euler stability)", self.filter_order),
                ));
            }
        }
        Ok(())
    }

    fn gain(list: &[Profile], k: usize, t: f64) -> f64 {
        if list.len() == 1 {
            list[0].eval(t)
        } else {
            list[k].eval(t)
        }
    }
}

/// The observer: its configuration with the matrices derived from it, built once.
#[derive(Debug, Clone)]
pub struct Observer {
    config: ObserverConfig,
    /// `H⁺` (hierarchy) or `H_Â⁺` (differentiator), n̄ × (l+1)p̄.
    h_pinv: DMatrix<f64>,
    /// How the loop applies it.
    apply: PinvApply,
    /// L for the loop's product.
    l_op: num::DenseOp,
    /// The estimator's parameters.
    estimator: Estimator,
    dt: f64,
}

/// The estimator of the Luenberger error, one variant per [`Injection`], with its parameters.
#[derive(Debug, Clone)]
enum Estimator {
    /// The paper's hierarchy, `M_k(t)`.
    UnitVector { gains: Vec<Profile> },
    /// The hierarchy with super-twisting injections, `α_k(t)`, `λ_k(t)`.
    SuperTwisting {
        alpha: Vec<Profile>,
        lambda: Vec<Profile>,
    },
    /// Levant's differentiator.
    Differentiator(Differentiator),
    /// The finite-time estimator.
    FiniteTime(alloc::boxed::Box<FiniteTime>),
}

/// The observer's state and preallocated work space: the Luenberger prior's, and the
/// estimator's (one variant per estimator, each with only its own buffers).
#[derive(Debug, Clone)]
pub struct ObserverState {
    /// x̃ (or z̃ in sliding-compensated coordinates), n̄.
    x_tilde: DVector<f64>,
    /// `e_y = y_o − C x̃` of the last estimate, p̄.
    ey: DVector<f64>,
    /// `pow_x[k] = Ã^k x̃`: k = 1..=l for the hierarchy, k = 1 for the differentiator (the
    /// prior's `Ã x̃`), none for the finite-time estimator (which runs its own prior).
    pow_x: Vec<DVector<f64>>,
    /// `V = [e_y; v̄^1; …; v̄^l]` and the work space of `H⁺ V` (empty for the finite-time one).
    vbig: DVector<f64>,
    tmp_r: Vec<f64>,
    tmp_m: DVector<f64>,
    /// p̄ zeros: what the accessors return for a quantity the estimator does not have.
    zeros: DVector<f64>,
    /// Samples advanced.
    k: usize,
    estimator: EstimatorState,
}

/// The estimator's own state.
#[derive(Debug, Clone)]
enum EstimatorState {
    UnitVector(HierarchyState),
    SuperTwisting(SuperTwistingState),
    Differentiator(DifferentiatorState),
    FiniteTime(alloc::boxed::Box<FiniteTimeState>),
}

impl ObserverState {
    fn levels(&self) -> Option<&HierarchyState> {
        match &self.estimator {
            EstimatorState::UnitVector(h) => Some(h),
            EstimatorState::SuperTwisting(s) => Some(&s.levels),
            _ => None,
        }
    }
    fn finite(&self) -> Option<&FiniteTimeState> {
        match &self.estimator {
            EstimatorState::FiniteTime(f) => Some(f),
            _ => None,
        }
    }
    /// `v̄^k` (k = 1..l), the estimate of the equivalent injection `C Ã^k (x − x̃)` (for the
    /// differentiator: `z_k`, the estimate of `C Â^k (x − x̃)`; zeros for the finite-time
    /// estimator).
    pub fn vbar(&self, k: usize) -> &DVector<f64> {
        match &self.estimator {
            EstimatorState::Differentiator(d) => &d.dz[k],
            EstimatorState::FiniteTime(_) => &self.zeros,
            _ => &self.levels().map_or(&[][..], |h| &h.est[..])[k - 1],
        }
    }
    /// `x̃` (in the observer's coordinates).
    pub fn x_tilde(&self) -> &DVector<f64> {
        &self.x_tilde
    }
    /// `ζ^k = C x_a^k`, k = 1..l, of the hierarchy (zeros for the estimators without one).
    pub fn zeta(&self, k: usize) -> &DVector<f64> {
        self.levels().map_or(&self.zeros, |h| &h.zeta[k - 1])
    }
    /// The finite-time estimate r̂ of `x − x̃` once in use, unprojected.
    pub fn finite_time_estimate(&self) -> Option<&[f64]> {
        self.finite().and_then(|f| f.estimate())
    }
    /// True once the finite-time estimates contradicted the data (two estimates farther apart
    /// than their designed bounds, or an output residual beyond its tolerance): from then on x̂
    /// is the prior x̃ and the loop's β covers it.
    pub fn fallback(&self) -> bool {
        self.fallback_sample().is_some()
    }
    /// The sample at which the observer fell back to the prior, if it did.
    pub fn fallback_sample(&self) -> Option<usize> {
        self.finite().and_then(|f| f.fallback_sample())
    }
    /// Samples advanced.
    pub fn samples(&self) -> usize {
        self.k
    }
    /// `s^k` of the last step, k = 1..l (for the differentiator, `s^1 = z_0 − e_y` and zeros
    /// above; zeros for the finite-time estimator).
    pub fn s_level(&self, k: usize) -> &DVector<f64> {
        match &self.estimator {
            EstimatorState::Differentiator(d) if k == 1 => &d.s,
            EstimatorState::Differentiator(_) | EstimatorState::FiniteTime(_) => &self.zeros,
            _ => &self.levels().map_or(&[][..], |h| &h.sk[..])[k - 1],
        }
    }
}

/// `pow_x[k] = Ã^k x`, k = 1..pow_x.len() (`pow_x[0]` is work space; nothing if fewer than 2).
fn powers_x(
    plant: &StackedPlant,
    x: &DVector<f64>,
    pow_x: &mut [DVector<f64>],
    tmp_m: &mut DVector<f64>,
) {
    if pow_x.len() < 2 {
        return;
    }
    plant.a_tilde_into(x.as_slice(), pow_x[1].as_mut_slice(), tmp_m.as_mut_slice());
    for k in 2..pow_x.len() {
        let (lo, hi) = pow_x.split_at_mut(k);
        plant.mul_a_tilde(&lo[k - 1], &mut hi[0], tmp_m);
    }
}

/// A state advanced by an observer that did not make it (a programming error: the loop pairs
/// each [`ObserverState`] with the [`Observer`] whose [`Observer::init`] made it).
#[cold]
fn mismatched() -> ! {
    panic!("ObserverState used with an Observer of another estimator kind (make it with Observer::init)")
}

impl Observer {
    /// Validates the configuration and derives `H⁺` (or `H_Â⁺`).
    pub fn new(config: ObserverConfig, plant: &StackedPlant, dt: f64) -> Result<Self> {
        Self::new_with(config, plant, dt, Vec::new())
    }

    /// [`Self::new`] reusing precomputed finite-time window gains where they match (see
    /// [`FiniteTime::new_with`]).
    pub fn new_with(
        config: ObserverConfig,
        plant: &StackedPlant,
        dt: f64,
        prebuilt: Vec<finite_time::WindowGains>,
    ) -> Result<Self> {
        config.validate(plant, dt)?;
        let l = plant.observability_index();
        let h_pinv = match &config.injection {
            Injection::Differentiator { .. } => {
                let (n, p) = (plant.n(), plant.p());
                let ahat = plant.a_tilde_dense() - &config.l_gain * plant.c_dense();
                let mut h = DMatrix::zeros((l + 1) * p, n);
                let mut blk = plant.c_dense();
                for k in 0..=l {
                    h.rows_mut(k * p, p).copy_from(&blk);
                    blk = &blk * &ahat;
                }
                if num::rank(&h) < n {
                    return Err(Error::value(
                        "observer.l_gain",
                        "[C; CÂ; …; CÂ^l] is rank deficient",
                    ));
                }
                num::pinv(&h)
            }
            _ => plant.h_pinv().clone(),
        };
        let estimator = match &config.injection {
            Injection::UnitVector { gains } => Estimator::UnitVector {
                gains: gains.clone(),
            },
            Injection::SuperTwisting { alpha, lambda } => Estimator::SuperTwisting {
                alpha: alpha.clone(),
                lambda: lambda.clone(),
            },
            Injection::Differentiator { lipschitz, lambda } => {
                Estimator::Differentiator(Differentiator::new(lipschitz.clone(), lambda, l))
            }
            Injection::FiniteTime { windows, bound } => {
                Estimator::FiniteTime(alloc::boxed::Box::new(FiniteTime::new_with(
                    plant,
                    &config.l_gain,
                    dt,
                    windows,
                    bound.clone(),
                    prebuilt,
                )?))
            }
        };
        let apply = match &config.injection {
            Injection::Differentiator { .. } | Injection::FiniteTime { .. } => None,
            _ => PinvApply::structured(plant, &h_pinv),
        }
        .unwrap_or_else(|| PinvApply::Dense(num::DenseOp::new(&h_pinv)));
        let l_op = num::DenseOp::new(&config.l_gain);
        Ok(Observer {
            config,
            h_pinv,
            apply,
            l_op,
            estimator,
            dt,
        })
    }

    /// The finite-time estimator, if that is the injection.
    pub fn finite_time(&self) -> Option<&FiniteTime> {
        match &self.estimator {
            Estimator::FiniteTime(f) => Some(f),
            _ => None,
        }
    }

    /// The designed convergence time t_c = K_w·dt of the finite-time estimator (None for the
    /// other injections, which promise none).
    pub fn convergence_time(&self) -> Option<f64> {
        self.finite_time()
            .filter(|f| !f.windows().is_empty())
            .map(|f| f.window() as f64 * self.dt)
    }

    /// True if `H⁺ V` is applied as block-diagonal plus low rank (else as a dense product).
    pub fn structured_pinv(&self) -> bool {
        matches!(self.apply, PinvApply::Structured { .. })
    }

    /// Multiply-adds of one `H⁺ V` product as the loop applies it.
    pub fn pinv_cost(&self) -> usize {
        match &self.apply {
            PinvApply::Dense(v) => v.len(),
            PinvApply::Structured { d, u, wt, .. } => {
                d.iter().map(|b| b.len()).sum::<usize>() + u.len() + wt.len()
            }
        }
    }

    /// The configuration.
    pub fn config(&self) -> &ObserverConfig {
        &self.config
    }

    /// `H⁺` (or `H_Â⁺` for the differentiator).
    pub fn h_pinv(&self) -> &DMatrix<f64> {
        &self.h_pinv
    }

    /// The initial state: x̃(0) given; the hierarchy's `ζ^1(0) = y_o(0)`,
    /// `ζ^k(0) = C Ã^{k−1} x̃(0)`, filters and integrators zero, so that every `s^k(0) = 0`
    /// exactly (differentiator: `z_0(0) = e_y(0)`).
    pub fn init(
        &self,
        plant: &StackedPlant,
        y0: &DVector<f64>,
        x_tilde0: &DVector<f64>,
    ) -> ObserverState {
        let (n, p, m, l) = (plant.n(), plant.p(), plant.m(), plant.observability_index());
        let (powers, levels) = match &self.estimator {
            Estimator::UnitVector { .. } | Estimator::SuperTwisting { .. } => (l + 1, l + 1),
            Estimator::Differentiator(_) => (2, l + 1),
            Estimator::FiniteTime(_) => (0, 0),
        };
        let mut pow_x = vec![DVector::zeros(n); powers];
        let mut tmp_m = DVector::zeros(m);
        powers_x(plant, x_tilde0, &mut pow_x, &mut tmp_m);
        let order = self.config.filter_order;
        let estimator = match &self.estimator {
            Estimator::UnitVector { .. } => {
                EstimatorState::UnitVector(HierarchyState::new(plant, order, y0, &pow_x))
            }
            Estimator::SuperTwisting { .. } => EstimatorState::SuperTwisting(
                SuperTwistingState::new(HierarchyState::new(plant, order, y0, &pow_x), l, p),
            ),
            Estimator::Differentiator(d) => {
                EstimatorState::Differentiator(d.state(plant, y0, x_tilde0))
            }
            Estimator::FiniteTime(f) => {
                EstimatorState::FiniteTime(alloc::boxed::Box::new(f.state(n, p, m)))
            }
        };
        ObserverState {
            x_tilde: x_tilde0.clone(),
            ey: DVector::zeros(p),
            pow_x,
            vbig: DVector::zeros(levels * p),
            tmp_r: vec![0.0; if levels > 0 { self.apply.rank() } else { 0 }],
            tmp_m,
            zeros: DVector::zeros(p),
            k: 0,
            estimator,
        }
    }

    /// Before [`Self::estimate`] in sliding-compensated coordinates: the finite-time observer's
    /// x̃ takes the motion of s within the last sample (`s(0) = 0`, so nothing at k = 0).
    #[inline(always)]
    pub fn sliding_input(&self, st: &mut ObserverState, s: &[f64]) {
        if let (Estimator::FiniteTime(ft), EstimatorState::FiniteTime(fs)) =
            (&self.estimator, &mut st.estimator)
        {
            ft.sliding_input(fs, s, st.x_tilde.as_mut_slice());
        }
    }

    /// Step 1 of the sampled loop (docs/method.md §5): `e_y = y_o − C x̃`, then the estimator's
    /// `x̂_o` (`x̃ + H⁺ V` with `V = [e_y; v̄^1; …]`, or the finite-time one).
    ///
    /// # Panics
    /// If `st` was made by an observer of another estimator kind.
    pub fn estimate(
        &self,
        plant: &StackedPlant,
        st: &mut ObserverState,
        y_o: &DVector<f64>,
        x_hat_o: &mut DVector<f64>,
    ) {
        self.estimate_with(plant, st, y_o, x_hat_o, None)
    }

    /// [`Self::estimate`] with the finite-time observer's b(t) at this sample given (the
    /// loop's, from the lookup it shares with β(t); None: evaluated here). Inline in the step.
    #[inline(always)]
    pub(crate) fn estimate_with(
        &self,
        plant: &StackedPlant,
        st: &mut ObserverState,
        y_o: &DVector<f64>,
        x_hat_o: &mut DVector<f64>,
        bound: Option<f64>,
    ) {
        let p = plant.p();
        // The finite-time estimator first (one test of the kind): e_y, then x̂ = x̃ + clip(r̂)
        // written there (one pass).
        if let (Estimator::FiniteTime(ft), EstimatorState::FiniteTime(fs)) =
            (&self.estimator, &mut st.estimator)
        {
            let (xt, ey) = (st.x_tilde.as_slice(), st.ey.as_mut_slice());
            ft.output_error(plant, xt, y_o.as_slice(), ey);
            let t = crate::num::index_f64(st.k) * self.dt;
            let x_hat = x_hat_o.as_mut_slice();
            return ft.estimate(plant, fs, st.k, t, bound, st.ey.as_slice(), xt, x_hat);
        }
        let (xt, ey) = (st.x_tilde.as_slice(), st.ey.as_mut_slice());
        plant.c_into(xt, ey);
        for (e, y) in ey.iter_mut().zip(y_o.as_slice()) {
            *e = y - *e;
        }
        let levels: &[DVector<f64>] = match (&self.estimator, &mut st.estimator) {
            (Estimator::UnitVector { .. }, EstimatorState::UnitVector(h)) => &h.est,
            (Estimator::SuperTwisting { .. }, EstimatorState::SuperTwisting(s)) => &s.levels.est,
            (Estimator::Differentiator(_), EstimatorState::Differentiator(d)) => &d.dz[1..],
            _ => mismatched(),
        };
        x_hat_o
            .as_mut_slice()
            .copy_from_slice(st.x_tilde.as_slice());
        let vbig = st.vbig.as_mut_slice();
        vbig[..p].copy_from_slice(st.ey.as_slice());
        for (k, v) in levels.iter().enumerate() {
            vbig[(k + 1) * p..(k + 2) * p].copy_from_slice(v.as_slice());
        }
        self.apply.apply(
            plant,
            st.vbig.as_slice(),
            &mut st.tmp_r,
            x_hat_o.as_mut_slice(),
        );
    }

    /// Step 4 of the sampled loop (docs/method.md §5) for the observer: one explicit Euler step
    /// of x̃ and of the estimator (the hierarchy's ζ^k, filters and super-twisting integrators,
    /// or the differentiator; the finite-time estimator advances its own exact prior). Needs
    /// [`Self::estimate`] first (for `e_y`); `f_o` is the known drift F (plus `Ã B s` in
    /// sliding-compensated coordinates).
    ///
    /// # Panics
    /// If `st` was made by an observer of another estimator kind.
    #[inline(always)]
    pub fn advance(
        &self,
        plant: &StackedPlant,
        st: &mut ObserverState,
        t: f64,
        dt: f64,
        y_o: &DVector<f64>,
        f_o: &DVector<f64>,
    ) {
        // The finite-time update inline (the loop's every sample); the others out of line.
        if let (Estimator::FiniteTime(ft), EstimatorState::FiniteTime(fs)) =
            (&self.estimator, &mut st.estimator)
        {
            ft.advance(
                plant,
                &self.l_op,
                fs,
                dt,
                st.ey.as_slice(),
                f_o.as_slice(),
                st.x_tilde.as_mut_slice(),
            );
            st.k += 1;
            return;
        }
        self.advance_levels(plant, st, t, dt, y_o, f_o)
    }

    /// [`Self::advance`] for the hierarchy and the differentiator.
    fn advance_levels(
        &self,
        plant: &StackedPlant,
        st: &mut ObserverState,
        t: f64,
        dt: f64,
        y_o: &DVector<f64>,
        f_o: &DVector<f64>,
    ) {
        let l = plant.observability_index();
        powers_x(plant, &st.x_tilde, &mut st.pow_x, &mut st.tmp_m);
        match (&self.estimator, &mut st.estimator) {
            (Estimator::UnitVector { gains }, EstimatorState::UnitVector(h)) => h.advance(
                &mut UnitVector { gains },
                plant,
                &self.config,
                &st.pow_x,
                &mut st.tmp_m,
                t,
                dt,
                y_o,
                f_o,
            ),
            (Estimator::SuperTwisting { alpha, lambda }, EstimatorState::SuperTwisting(s)) => {
                let (levels, mut inj) = s.split(alpha, lambda);
                levels.advance(
                    &mut inj,
                    plant,
                    &self.config,
                    &st.pow_x,
                    &mut st.tmp_m,
                    t,
                    dt,
                    y_o,
                    f_o,
                )
            }
            (Estimator::Differentiator(d), EstimatorState::Differentiator(ds)) => {
                d.advance(ds, &st.ey, t, dt, l)
            }
            _ => mismatched(),
        }
        // x̃ += dt (Ã x̃ + F + L e_y) (Ã x̃ is no longer needed: L e_y is added to it).
        let ax = st.pow_x[1].as_mut_slice();
        self.l_op.apply_acc(1.0, st.ey.as_slice(), ax);
        for ((x, a), f) in st
            .x_tilde
            .as_mut_slice()
            .iter_mut()
            .zip(ax.iter())
            .zip(f_o.as_slice())
        {
            *x += dt * (a + f);
        }
        st.k += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::PlantBlocks;

    fn observer(plant: &StackedPlant, injection: Injection) -> Observer {
        let cfg = ObserverConfig {
            l_gain: DMatrix::zeros(plant.n(), plant.p()),
            tau: 0.1,
            filter_order: 1,
            injection,
            coordinates: Coordinates::Paper,
            lag_compensation: false,
        };
        Observer::new(cfg, plant, 1e-3).unwrap()
    }

    /// Each estimator's state answers the accessors with its own buffers, and refuses to be
    /// advanced by an observer of another kind (rather than reading buffers it does not have).
    #[test]
    #[should_panic(expected = "ObserverState used with an Observer of another estimator kind")]
    fn a_state_belongs_to_its_estimator_kind() {
        let plant = StackedPlant::new(vec![PlantBlocks {
            a: DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, -1.0, -2.0, -2.0]),
            b: DMatrix::from_row_slice(3, 1, &[0.0, 0.0, 1.0]),
            c: DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.2]),
        }])
        .unwrap();
        let uv = observer(
            &plant,
            Injection::UnitVector {
                gains: vec![Profile::Constant(1.0)],
            },
        );
        let diff = observer(
            &plant,
            Injection::Differentiator {
                lipschitz: Profile::Constant(1.0),
                lambda: vec![],
            },
        );
        let y0 = DVector::from_element(plant.p(), 0.5);
        let x0 = DVector::zeros(plant.n());
        let mut st = uv.init(&plant, &y0, &x0);
        assert_eq!(st.zeta(1), &y0);
        let ds = diff.init(&plant, &y0, &x0);
        assert_eq!(ds.vbar(1), &DVector::zeros(plant.p()));
        assert_eq!(ds.s_level(1), &DVector::zeros(plant.p()));
        let mut x_hat = DVector::zeros(plant.n());
        uv.estimate(&plant, &mut st, &y0, &mut x_hat);
        diff.estimate(&plant, &mut st, &y0, &mut x_hat);
    }
}
