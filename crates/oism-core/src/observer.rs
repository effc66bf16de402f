//! The hierarchical sliding-mode observer (paper §IV, spec §3), for any observability index l.
//!
//! **Luenberger part** (paper eq. (22)): `x̃' = Ã x̃ + F + L (y − C x̃)`, `F = B (u0 + G C A x̂) + d`,
//! so that `r = x − x̃` obeys `r' = Â r` with `Â = Ã − L C` on the sliding motion.
//!
//! **Hierarchy** (paper eqs. (35)–(37)), k = 1..l:
//!
//! ```text
//! x_a^k' = Ã^k x̃ + Ã^{k−1} F + E v^k,         E = L̄ (C L̄)⁻¹
//! s^k    = y − C x_a^1                            (k = 1)
//! s^k    = v̄^{k−1} + C Ã^{k−1} x̃ − C x_a^k     (k > 1)
//! v^k    = M_k(t) unit(s^k)
//! τ v̄^k' + v̄^k = v^k                             (the paper's filter, eq. (49))
//! x̂ = x̃ + H⁺ [y − C x̃; v̄^1; …; v̄^l]          (eq. (47))
//! ```
//!
//! **Realisation.** Only `C x_a^k` enters `s^k`, and `C E = I`, so the hierarchy is realised in
//! output coordinates `ζ^k := C x_a^k` (p̄ numbers per level instead of n̄):
//! `ζ^k' = C Ã^k x̃ + C Ã^{k−1} F + v^k`. In exact arithmetic this is the paper's observer for every
//! choice of L̄ (L̄ drops out); in floating point it makes `s^k(0) = 0` hold *exactly*:
//! `ζ^1(0) = y(0)` and `ζ^k(0) = C Ã^{k−1} x̃(0)` (i.e. `x_a^1(0) = E y(0)`,
//! `x_a^k(0) = Ã^{k−1} x̃(0)`), computed by the same kernels as in the step. The powers
//! `Ã^k x̃`, `Ã^{k−1} F` are applied as repeated structured products, never as matrices.
//!
//! **Options**, each beside the paper's choice:
//!
//! - [`ObserverConfig::filter_order`]: the paper's first-order filter (`1`), or `q` cascaded
//!   first-order stages of time constant τ/q each (default `2`). A ±M switching signal leaves a
//!   ripple of about `M·dt/τ` after one stage and about `M·(dt/τ)^q`-ish after q stages, while
//!   the lag on a moving `v_eq` stays about `τ·|v_eq'|` (spec §3, "Error budget").
//! - [`Injection::UnitVector`] with gains `M_k(t)` as [`Profile`]s: constant (paper) or following
//!   the decaying bound of `|r(t)|` (see `oism_design::tuning`).
//! - [`Injection::SuperTwisting`]: `v^k = λ_k |s^k|^{1/2} unit(s^k) + w^k`, `w^k' = α_k unit(s^k)`.
//!   Its continuous integral term `w^k` *is* the equivalent injection, so it replaces the
//!   unit vector + filter (the filter stages, if any, are applied to `w^k`; `filter_order = 0`
//!   uses `w^k` directly).
//! - [`Injection::Differentiator`]: the hierarchy replaced by Levant's arbitrary-order robust
//!   exact differentiator of order l on the Luenberger output error `e_y = y − C x̃ = C r`. Since
//!   `r' = Â r` (exactly, in sliding-compensated coordinates), `e_y^{(i)} = C Â^i r`, so
//!   `x̂ = x̃ + H_Â⁺ [e_y; z_1; …; z_l]` with `H_Â = [C; C Â; …; C Â^l]` (of full rank with the
//!   same l, as output injection keeps observability). Per output channel, with `L(t) ≥
//!   |e_y^{(l+1)}|` (recursive form, Levant 2003; Taylor terms of Livne & Levant 2014):
//!
//!   ```text
//!   v_0 = −λ_l L^{1/(l+1)} |z_0 − e_y|^{l/(l+1)} sign(z_0 − e_y) + z_1
//!   v_i = −λ_{l−i} L^{1/(l+1−i)} |z_i − v_{i−1}|^{(l−i)/(l+1−i)} sign(z_i − v_{i−1}) + z_{i+1}
//!   v_l = −λ_0 L sign(z_l − v_{l−1})
//!   z_i ← z_i + dt v_i + Σ_{j=2}^{l−i} dt^j/j! z_{i+j}
//!   ```
//!
//!   with `z_0(0) = e_y(0)`, `z_i(0) = 0`, and Levant's λ = (1.1, 1.5, 2, 3, 5, 7, 10, 12)
//!   ([`LEVANT_LAMBDA`]). In steady state its i-th derivative is accurate to about
//!   `L·dt^{l+1−i}`, with no filter lag. The filter options do not apply to it.
//! - [`Coordinates::SlidingCompensated`]: the observer runs on `z = x − B s`. Since `s' = δ`
//!   exactly (spec §2), `z' = Ã z + Ã B s + F` carries no switching term, and its output
//!   `C z = y − C B s` is known; then `x̂ = ẑ + B s`. [`Coordinates::Paper`] is the paper's.
//!
//! All updates are one explicit Euler step per sample (spec §5, step 4).
use crate::error::{Error, Result};
pub use crate::finite_time::Window;
use crate::finite_time::{FiniteTime, FiniteTimeState};
use crate::gains::Profile;
use crate::model::StackedPlant;
use crate::num;
use alloc::{format, vec, vec::Vec};
use nalgebra::{DMatrix, DVector};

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
    /// λ_0..λ_l of the differentiator.
    lambda: [f64; MAX_DIFFERENTIATOR_ORDER + 1],
    /// The finite-time estimator (for [`Injection::FiniteTime`]).
    finite: Option<FiniteTime>,
    dt: f64,
}

/// The observer's state and preallocated work space.
#[derive(Debug, Clone)]
pub struct ObserverState {
    /// x̃ (or z̃ in sliding-compensated coordinates), n̄.
    pub(crate) x_tilde: DVector<f64>,
    /// ζ^k = C x_a^k, l × p̄.
    pub(crate) zeta: Vec<DVector<f64>>,
    /// Filter stages per level, l × order × p̄ (the last stage is v̄^k).
    pub(crate) filt: Vec<Vec<DVector<f64>>>,
    /// Super-twisting integrators w^k, l × p̄ (empty otherwise).
    pub(crate) w: Vec<DVector<f64>>,
    /// Differentiator states z_0..z_l, (l+1) × p̄ (empty otherwise).
    pub(crate) dz: Vec<DVector<f64>>,
    /// The estimates of the equivalent injections, l × p̄ (what enters V and s^{k+1}).
    pub(crate) est: Vec<DVector<f64>>,
    /// Last s^k and v^k (l × p̄).
    pub(crate) sk: Vec<DVector<f64>>,
    pub(crate) vk: Vec<DVector<f64>>,
    // Work space.
    pow_x: Vec<DVector<f64>>,
    pow_f: Vec<DVector<f64>>,
    vbig: DVector<f64>,
    pub(crate) ey: DVector<f64>,
    tmp_p: DVector<f64>,
    tmp_n: DVector<f64>,
    tmp_m: DVector<f64>,
    tmp_r: alloc::vec::Vec<f64>,
    /// Samples advanced.
    pub(crate) k: usize,
    /// The finite-time observer's state (None for the other injections).
    ft: Option<FiniteTimeState>,
}

impl ObserverState {
    /// `v̄^k` (k = 1..l), the estimate of the equivalent injection `C Ã^k (x − x̃)` (for the
    /// differentiator: `z_k`, the estimate of `C Â^k (x − x̃)`).
    pub fn vbar(&self, k: usize) -> &DVector<f64> {
        &self.est[k - 1]
    }
    /// `x̃` (in the observer's coordinates).
    pub fn x_tilde(&self) -> &DVector<f64> {
        &self.x_tilde
    }
    /// `ζ^k = C x_a^k`, k = 1..l.
    pub fn zeta(&self, k: usize) -> &DVector<f64> {
        &self.zeta[k - 1]
    }
    /// The finite-time estimate r̂ of `x − x̃` once in use, unprojected.
    pub fn finite_time_estimate(&self) -> Option<&[f64]> {
        self.ft.as_ref().and_then(|f| f.estimate())
    }
    /// True once the finite-time estimates contradicted the data (two estimates farther apart
    /// than their designed bounds, or an output residual beyond its tolerance): from then on x̂
    /// is the prior x̃ and the loop's β covers it.
    pub fn fallback(&self) -> bool {
        self.fallback_sample().is_some()
    }
    /// The sample at which the observer fell back to the prior, if it did.
    pub fn fallback_sample(&self) -> Option<usize> {
        self.ft.as_ref().and_then(|f| f.fallback_sample())
    }
    /// Samples advanced.
    pub fn samples(&self) -> usize {
        self.k
    }
    /// `s^k` of the last step, k = 1..l (for the differentiator, `s^1 = z_0 − e_y`).
    pub fn s_level(&self, k: usize) -> &DVector<f64> {
        &self.sk[k - 1]
    }
}

impl Observer {
    /// Validates the configuration and derives `H⁺` (or `H_Â⁺`).
    pub fn new(config: ObserverConfig, plant: &StackedPlant, dt: f64) -> Result<Self> {
        config.validate(plant, dt)?;
        let l = plant.observability_index();
        let mut lambda = [0.0; MAX_DIFFERENTIATOR_ORDER + 1];
        let h_pinv = match &config.injection {
            Injection::Differentiator { lambda: lam, .. } => {
                for i in 0..=l {
                    lambda[i] = if lam.is_empty() {
                        LEVANT_LAMBDA[i]
                    } else {
                        lam[i]
                    };
                }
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
        let finite = match &config.injection {
            Injection::FiniteTime { windows, bound } => Some(FiniteTime::new(
                plant,
                &config.l_gain,
                dt,
                windows,
                bound.clone(),
            )?),
            _ => None,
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
            lambda,
            finite,
            dt,
        })
    }

    /// The finite-time estimator, if that is the injection.
    pub fn finite_time(&self) -> Option<&FiniteTime> {
        self.finite.as_ref()
    }

    /// The designed convergence time t_c = K_w·dt of the finite-time estimator (None for the
    /// other injections, which promise none).
    pub fn convergence_time(&self) -> Option<f64> {
        self.finite
            .as_ref()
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

    /// The initial state: x̃(0) given, `ζ^1(0) = y_o(0)`, `ζ^k(0) = C Ã^{k−1} x̃(0)`, filters and
    /// integrators zero, so that every `s^k(0) = 0` exactly (differentiator: `z_0(0) = e_y(0)`).
    pub fn init(
        &self,
        plant: &StackedPlant,
        y0: &DVector<f64>,
        x_tilde0: &DVector<f64>,
    ) -> ObserverState {
        let (n, p, m, l) = (plant.n(), plant.p(), plant.m(), plant.observability_index());
        let cfg = &self.config;
        let is_st = matches!(cfg.injection, Injection::SuperTwisting { .. });
        let is_d = matches!(cfg.injection, Injection::Differentiator { .. });
        let is_ft = matches!(cfg.injection, Injection::FiniteTime { .. });
        let order = if is_d || is_ft { 0 } else { cfg.filter_order };
        let mut st = ObserverState {
            x_tilde: x_tilde0.clone(),
            zeta: vec![DVector::zeros(p); l],
            filt: vec![vec![DVector::zeros(p); order]; l],
            w: if is_st {
                vec![DVector::zeros(p); l]
            } else {
                Vec::new()
            },
            dz: if is_d {
                vec![DVector::zeros(p); l + 1]
            } else {
                Vec::new()
            },
            est: vec![DVector::zeros(p); l],
            sk: vec![DVector::zeros(p); l],
            vk: vec![DVector::zeros(p); l],
            pow_x: vec![DVector::zeros(n); l + 1],
            pow_f: vec![DVector::zeros(n); l],
            vbig: DVector::zeros((l + 1) * p),
            ey: DVector::zeros(p),
            tmp_p: DVector::zeros(p),
            tmp_n: DVector::zeros(n),
            tmp_m: DVector::zeros(m),
            tmp_r: vec![0.0; self.apply.rank()],
            k: 0,
            ft: self.finite.as_ref().map(|f| f.state(n, p, m)),
        };
        st.zeta[0].copy_from(y0);
        Self::powers_x(plant, &mut st);
        for k in 2..=l {
            plant.mul_c(&st.pow_x[k - 1], &mut st.tmp_p);
            st.zeta[k - 1].copy_from(&st.tmp_p);
        }
        if is_d {
            plant.mul_c(&st.x_tilde, &mut st.tmp_p);
            for j in 0..p {
                st.dz[0][j] = y0[j] - st.tmp_p[j];
            }
        }
        st
    }

    /// `pow_x[k] = Ã^k x̃`, k = 1..=l (`pow_x[0]` is work space).
    fn powers_x(plant: &StackedPlant, st: &mut ObserverState) {
        plant.a_tilde_into(
            st.x_tilde.as_slice(),
            st.pow_x[1].as_mut_slice(),
            st.tmp_m.as_mut_slice(),
        );
        for k in 2..st.pow_x.len() {
            let (lo, hi) = st.pow_x.split_at_mut(k);
            plant.mul_a_tilde(&lo[k - 1], &mut hi[0], &mut st.tmp_m);
        }
    }

    /// Before [`Self::estimate`] in sliding-compensated coordinates: the finite-time observer's
    /// x̃ takes the motion of s within the last sample (`s(0) = 0`, so nothing at k = 0).
    #[inline]
    pub fn sliding_input(&self, st: &mut ObserverState, s: &[f64]) {
        if let (Some(ft), Some(fs)) = (&self.finite, st.ft.as_mut()) {
            ft.sliding_input(fs, s, st.x_tilde.as_mut_slice());
        }
    }

    /// Step 1 of spec §5: `e_y = y_o − C x̃`, `V = [e_y; v̄^1; …]`, `x̂_o = x̃ + H⁺ V`.
    pub fn estimate(
        &self,
        plant: &StackedPlant,
        st: &mut ObserverState,
        y_o: &DVector<f64>,
        x_hat_o: &mut DVector<f64>,
    ) {
        let p = plant.p();
        plant.c_into(st.x_tilde.as_slice(), st.ey.as_mut_slice());
        let vbig = st.vbig.as_mut_slice();
        for ((v, e), y) in vbig[..p]
            .iter_mut()
            .zip(st.ey.as_mut_slice())
            .zip(y_o.as_slice())
        {
            *e = y - *e;
            *v = *e;
        }
        x_hat_o
            .as_mut_slice()
            .copy_from_slice(st.x_tilde.as_slice());
        if let (Some(ft), Some(fs)) = (&self.finite, st.ft.as_mut()) {
            let t = st.k as f64 * self.dt;
            ft.estimate(plant, fs, st.k, t, st.ey.as_slice(), x_hat_o.as_mut_slice());
            return;
        }
        for k in 1..=plant.observability_index() {
            vbig[k * p..(k + 1) * p].copy_from_slice(st.est[k - 1].as_slice());
        }
        self.apply.apply(
            plant,
            st.vbig.as_slice(),
            &mut st.tmp_r,
            x_hat_o.as_mut_slice(),
        );
    }

    /// Step 4 of spec §5 for the observer: one explicit Euler step of x̃, ζ^k, the filters and the
    /// super-twisting integrators (or of the differentiator). Needs [`Self::estimate`] first (for
    /// `e_y`); `f_o` is the known drift F (plus `Ã B s` in sliding-compensated coordinates).
    pub fn advance(
        &self,
        plant: &StackedPlant,
        st: &mut ObserverState,
        t: f64,
        dt: f64,
        y_o: &DVector<f64>,
        f_o: &DVector<f64>,
    ) {
        let l = plant.observability_index();
        if let (Some(ft), Some(fs)) = (&self.finite, st.ft.as_mut()) {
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
        Self::powers_x(plant, st);
        match &self.config.injection {
            Injection::Differentiator { lipschitz, .. } => {
                self.advance_differentiator(st, lipschitz.eval(t), dt, l)
            }
            _ => self.advance_hierarchy(plant, st, t, dt, y_o, f_o),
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

    fn advance_differentiator(&self, st: &mut ObserverState, lip: f64, dt: f64, l: usize) {
        let n = l; // the differentiator's order
        let p = st.ey.len();
        let lip = lip.max(0.0);
        // The gains λ_{n−i} L^{1/(ord+1)} are the same for every channel: once per step.
        let mut gain = [0.0; MAX_DIFFERENTIATOR_ORDER + 1];
        for i in 0..=n {
            let ord = (n - i) as f64;
            gain[i] = if i == n {
                self.lambda[0] * lip
            } else {
                self.lambda[n - i] * num::powf(lip, 1.0 / (ord + 1.0))
            };
        }
        for j in 0..p {
            let mut z = [0.0; MAX_DIFFERENTIATOR_ORDER + 1];
            let mut v = [0.0; MAX_DIFFERENTIATOR_ORDER + 1];
            for i in 0..=n {
                z[i] = st.dz[i][j];
            }
            let mut prev = st.ey[j];
            for i in 0..=n {
                let e = z[i] - prev;
                // |e|^{ord/(ord+1)}: √ for ord = 1, (∛|e|)² for ord = 2, powf above.
                let corr = gain[i]
                    * match n - i {
                        0 => 1.0,
                        1 => num::sqrt(e.abs()),
                        2 => {
                            let c = num::cbrt(e.abs());
                            c * c
                        }
                        ord => num::powf(e.abs(), ord as f64 / (ord as f64 + 1.0)),
                    }
                    * sign(e);
                v[i] = -corr + if i < n { z[i + 1] } else { 0.0 };
                prev = v[i];
            }
            st.sk[0][j] = z[0] - st.ey[j];
            for i in 0..=n {
                let mut inc = dt * v[i];
                let mut fact = 1.0;
                let mut dtp = dt;
                for m in 2..=(n - i) {
                    fact *= m as f64;
                    dtp *= dt;
                    inc += dtp / fact * z[i + m];
                }
                st.dz[i][j] = z[i] + inc;
            }
        }
        for k in 1..=l {
            let (e, z) = (&mut st.est[k - 1], &st.dz[k]);
            e.copy_from(z);
        }
    }

    fn advance_hierarchy(
        &self,
        plant: &StackedPlant,
        st: &mut ObserverState,
        t: f64,
        dt: f64,
        y_o: &DVector<f64>,
        f_o: &DVector<f64>,
    ) {
        let (p, l) = (plant.p(), plant.observability_index());
        let cfg = &self.config;
        // Ã^{k−1} F for k ≥ 2 (k = 1 reads F itself).
        if l >= 2 {
            st.pow_f[0].as_mut_slice().copy_from_slice(f_o.as_slice());
            for k in 1..l {
                let (lo, hi) = st.pow_f.split_at_mut(k);
                plant.mul_a_tilde(&lo[k - 1], &mut hi[0], &mut st.tmp_m);
            }
        }
        // Sliding variables and injections, all from the values at this sample.
        for k in 1..=l {
            let i = k - 1;
            if k == 1 {
                for ((s, y), z) in st.sk[0]
                    .as_mut_slice()
                    .iter_mut()
                    .zip(y_o.as_slice())
                    .zip(st.zeta[0].as_slice())
                {
                    *s = y - z;
                }
            } else {
                plant.mul_c(&st.pow_x[k - 1], &mut st.tmp_p);
                let vb = st.est[i - 1].as_slice();
                for (((s, v), c), z) in st.sk[i]
                    .as_mut_slice()
                    .iter_mut()
                    .zip(vb)
                    .zip(st.tmp_p.as_slice())
                    .zip(st.zeta[i].as_slice())
                {
                    *s = (v + c) - z;
                }
            }
            match &cfg.injection {
                Injection::UnitVector { gains } => {
                    let mk = ObserverConfig::gain(gains, i, t);
                    num::unit_into(st.sk[i].as_slice(), mk, st.vk[i].as_mut_slice());
                }
                Injection::SuperTwisting { lambda, .. } => {
                    let lk = ObserverConfig::gain(lambda, i, t);
                    let ns = num::sqrt(num::norm(st.sk[i].as_slice()));
                    num::unit_into(st.sk[i].as_slice(), lk * ns, st.vk[i].as_mut_slice());
                    for j in 0..p {
                        st.vk[i][j] += st.w[i][j];
                    }
                }
                Injection::Differentiator { .. } | Injection::FiniteTime { .. } => {
                    unreachable!("handled by advance_differentiator / FiniteTime::advance")
                }
            }
        }
        // ζ^k += dt (C Ã^k x̃ + C Ã^{k−1} F + v^k).
        for k in 1..=l {
            let i = k - 1;
            // C (Ã^k x̃ + Ã^{k−1} F) as one product.
            let fk = if k == 1 { f_o } else { &st.pow_f[k - 1] };
            for (t, (a, b)) in st
                .tmp_n
                .as_mut_slice()
                .iter_mut()
                .zip(st.pow_x[k].as_slice().iter().zip(fk.as_slice()))
            {
                *t = a + b;
            }
            plant.c_into(st.tmp_n.as_slice(), st.tmp_p.as_mut_slice());
            for ((z, c), v) in st.zeta[i]
                .as_mut_slice()
                .iter_mut()
                .zip(st.tmp_p.as_slice())
                .zip(st.vk[i].as_slice())
            {
                *z += dt * (c + v);
            }
        }
        // Filters: the input of level k is v^k (unit vector) or w^k (super-twisting); stages are
        // updated last to first so that each uses its predecessor's value at this sample.
        let q = cfg.filter_order;
        if q > 0 {
            let a = dt / (cfg.tau / q as f64);
            let is_st = matches!(cfg.injection, Injection::SuperTwisting { .. });
            for i in 0..l {
                for stg in (0..q).rev() {
                    let (lo, hi) = st.filt[i].split_at_mut(stg);
                    let input = if stg > 0 {
                        &lo[stg - 1]
                    } else if is_st {
                        &st.w[i]
                    } else {
                        &st.vk[i]
                    };
                    for (o, x) in hi[0].as_mut_slice().iter_mut().zip(input.as_slice()) {
                        *o += a * (x - *o);
                    }
                }
            }
        }
        if let Injection::SuperTwisting { alpha, .. } = &cfg.injection {
            for i in 0..l {
                let ak = ObserverConfig::gain(alpha, i, t);
                num::unit_into(st.sk[i].as_slice(), ak * dt, st.tmp_p.as_mut_slice());
                for j in 0..p {
                    st.w[i][j] += st.tmp_p[j];
                }
            }
        }
        // The estimates of v_eq^k.
        for i in 0..l {
            match (st.filt[i].len(), cfg.lag_compensation) {
                (0, _) => {
                    let (e, w) = (&mut st.est[i], &st.w[i]);
                    e.as_mut_slice().copy_from_slice(w.as_slice());
                }
                (q, true) if q >= 2 => {
                    let qf = q as f64;
                    for j in 0..p {
                        st.est[i][j] =
                            qf * st.filt[i][q - 2][j] - (qf - 1.0) * st.filt[i][q - 1][j];
                    }
                }
                (q, _) => {
                    let (e, f) = (&mut st.est[i], &st.filt[i][q - 1]);
                    e.as_mut_slice().copy_from_slice(f.as_slice());
                }
            }
        }
    }
}

/// How the loop applies `H⁺` to `V = [y − C x̃; v̄^1; …; v̄^l]`.
///
/// `H = [C; CÃ; …; CÃ^l]` is `H_0 = [C; CA; …; CA^l]` — block diagonal, plant by plant, after a
/// permutation of its rows — plus a correction whose columns lie in the span of the
/// `C A^i B` (Ã = A − B G C A), of rank ≤ m l(l+1)/2. So when every plant block
/// `H_0a = [C_a; C_a A_a; …; C_a A_a^l]` has full column rank, `H⁺ − blkdiag(H_0a⁺)` has rank
/// ≤ 3 m l(l+1)/2 (through `(H'H)⁻¹`), and `H⁺ V` costs `Σ_a n_a (l+1) p_a + r (n̄ + (l+1)p̄)`
/// instead of `n̄ (l+1) p̄`. The factors are found numerically (SVD of the difference, checked
/// to reproduce H⁺ to 1e-12 relative) and used only when they are cheaper, from n̄ ≥ 32 on.
#[derive(Debug, Clone)]
enum PinvApply {
    /// n̄ × (l+1)p̄.
    Dense(num::DenseOp),
    /// `H⁺ = D + U W'`.
    Structured {
        /// Per plant `H_0a⁺` (n_a × (l+1)p_a, row-major; columns level by level).
        d: alloc::vec::Vec<alloc::vec::Vec<f64>>,
        /// U (n̄ × r) and W' (r × (l+1)p̄), row-major.
        u: alloc::vec::Vec<f64>,
        wt: alloc::vec::Vec<f64>,
        r: usize,
    },
}

impl PinvApply {
    fn rank(&self) -> usize {
        match self {
            PinvApply::Dense(_) => 0,
            PinvApply::Structured { r, .. } => *r,
        }
    }

    fn structured(plant: &StackedPlant, h_pinv: &DMatrix<f64>) -> Option<PinvApply> {
        let (n, p, l) = (plant.n(), plant.p(), plant.observability_index());
        if n < num::COLUMN_FORM_ROWS {
            return None;
        }
        let pp = (l + 1) * p;
        let (xo, yo) = (plant.x_offsets(), plant.y_offsets());
        let mut dmat = DMatrix::<f64>::zeros(n, pp);
        let mut d = vec![];
        for (a, bl) in plant.blocks().iter().enumerate() {
            let (na, pa) = (bl.a.nrows(), bl.c.nrows());
            let mut h0 = DMatrix::<f64>::zeros((l + 1) * pa, na);
            let mut blk = bl.c.clone();
            for k in 0..=l {
                h0.rows_mut(k * pa, pa).copy_from(&blk);
                blk = &blk * &bl.a;
            }
            if num::rank(&h0) < na {
                return None;
            }
            let da = num::pinv(&h0);
            for i in 0..na {
                for k in 0..=l {
                    for j in 0..pa {
                        dmat[(xo[a] + i, k * p + yo[a] + j)] = da[(i, k * pa + j)];
                    }
                }
            }
            d.push(num::row_major(&da));
        }
        let e = h_pinv - &dmat;
        let svd = e.svd(true, true);
        let (uu, vt) = (svd.u?, svd.v_t?);
        let scale = h_pinv.norm();
        let keep: alloc::vec::Vec<usize> = (0..svd.singular_values.len())
            .filter(|&i| svd.singular_values[i] > 1e-14 * scale)
            .collect();
        let r = keep.len();
        let cost = d.iter().map(|b| b.len()).sum::<usize>() + r * (n + pp);
        // Below COLUMN_FORM_ROWS states the dense product runs by columns with its result in
        // registers, which beats the block loops whatever the count (measured on spec §6).
        if n < num::COLUMN_FORM_ROWS || 4 * cost > 3 * n * pp {
            return None;
        }
        let mut u = vec![0.0; n * r];
        let mut wt = vec![0.0; r * pp];
        for (c, &i) in keep.iter().enumerate() {
            for row in 0..n {
                u[row * r + c] = uu[(row, i)] * svd.singular_values[i];
            }
            for col in 0..pp {
                wt[c * pp + col] = vt[(i, col)];
            }
        }
        let mut rebuilt = dmat;
        for row in 0..n {
            for col in 0..pp {
                rebuilt[(row, col)] += (0..r)
                    .map(|c| u[row * r + c] * wt[c * pp + col])
                    .sum::<f64>();
            }
        }
        if (&rebuilt - h_pinv).amax() > 1e-12 * h_pinv.amax() {
            return None;
        }
        Some(PinvApply::Structured { d, u, wt, r })
    }

    /// `out += H⁺ v`; `tmp` has the rank's length.
    #[inline]
    fn apply(&self, plant: &StackedPlant, v: &[f64], tmp: &mut [f64], out: &mut [f64]) {
        match self {
            PinvApply::Dense(h) => h.apply_acc(1.0, v, out),
            PinvApply::Structured { d, u, wt, r } => {
                let (xo, yo) = (plant.x_offsets(), plant.y_offsets());
                let p = plant.p();
                let levels = v.len() / p;
                for (a, da) in d.iter().enumerate() {
                    let (o, na) = (xo[a], xo[a + 1] - xo[a]);
                    let (oy, pa) = (yo[a], yo[a + 1] - yo[a]);
                    let cols = levels * pa;
                    for i in 0..na {
                        let row = &da[i * cols..(i + 1) * cols];
                        let mut acc = 0.0;
                        for k in 0..levels {
                            acc += num::dot(
                                &row[k * pa..(k + 1) * pa],
                                &v[k * p + oy..k * p + oy + pa],
                            );
                        }
                        out[o + i] += acc;
                    }
                }
                num::mat_vec(wt, v, &mut tmp[..*r]);
                num::mat_vec_acc(1.0, u, &tmp[..*r], out);
            }
        }
    }
}

#[inline]
fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::PlantBlocks;

    /// N plants of n = 4, p = 2, m = 1 with entries from a fixed xorshift sequence.
    fn stack(np: usize) -> StackedPlant {
        let mut st = 0x2545_F491_4F6C_DD1Du64;
        let mut rnd = || {
            st ^= st << 13;
            st ^= st >> 7;
            st ^= st << 17;
            (st >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let blocks = (0..np)
            .map(|_| PlantBlocks {
                a: DMatrix::from_fn(4, 4, |i, j| rnd() - if i == j { 0.5 } else { 0.0 }),
                b: DMatrix::from_fn(4, 1, |_, _| rnd()),
                c: DMatrix::from_fn(2, 4, |_, _| rnd()),
            })
            .collect();
        StackedPlant::new(blocks).unwrap()
    }

    #[test]
    fn block_plus_low_rank_pinv_matches_the_dense_one() {
        let plant = stack(12); // n̄ = 48, l = 2: H is 144×48
        let (n, p, l) = (plant.n(), plant.p(), plant.observability_index());
        let cfg = ObserverConfig {
            l_gain: DMatrix::zeros(n, p),
            tau: 0.1,
            filter_order: 1,
            injection: Injection::UnitVector {
                gains: vec![Profile::Constant(1.0)],
            },
            coordinates: Coordinates::Paper,
            lag_compensation: false,
        };
        let obs = Observer::new(cfg, &plant, 1e-3).unwrap();
        assert!(obs.structured_pinv(), "l = {l}");
        assert!(obs.pinv_cost() < n * (l + 1) * p / 2, "{}", obs.pinv_cost());
        let v = DVector::from_fn((l + 1) * p, |i, _| (i as f64 * 0.7).sin());
        let mut out = vec![0.0; n];
        let mut tmp = vec![0.0; obs.apply.rank()];
        obs.apply.apply(&plant, v.as_slice(), &mut tmp, &mut out);
        let want = plant.h_pinv() * &v;
        let err = out
            .iter()
            .zip(want.iter())
            .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
        assert!(err < 1e-11 * want.amax(), "error {err}");
        // Small systems keep the dense product.
        let small = stack(3);
        let cfg = ObserverConfig {
            l_gain: DMatrix::zeros(small.n(), small.p()),
            ..obs.config().clone()
        };
        assert!(!Observer::new(cfg, &small, 1e-3).unwrap().structured_pinv());
    }
}
