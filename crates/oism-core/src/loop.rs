//! The fixed-step closed loop (docs/method.md §5): configuration apart from state.
//!
//! - [`ControllerConfig`]: plain data (plants, sample time, gain schedule, known input, gains,
//!   observer options); serialisable with the `serde` feature.
//! - [`Controller`]: built once from a config, validated, immutable.
//! - [`State`]: every buffer, allocated once by [`State::new`].
//! - [`Controller::step`]: one sample, allocation-free.
//!
//! One step at sample `k` (`t = k·dt`), in the order of docs/method.md §5:
//!
//! 1. `V = [y − C x̃; v̄^1; …; v̄^l]`, `x̂ = x̃ + H⁺ V` (in sliding-compensated coordinates
//!    `y − C B s` replaces y and `x̂ = ẑ + B s`, see [`crate::observer`]);
//! 2. `u0 = −(K(t) x̂ + k(t))` from the schedule table (interpolated, never a matrix per sample);
//! 3. `s = G y + σ`, `u1 = −β(t) unit(s)` (or its boundary layer, [`oism::Switching`]),
//!    `u = u0 + u1`;
//! 4. explicit Euler updates of σ, x̃, the hierarchy and the filters.
//!
//! (s is computed before step 1 because the sliding-compensated observer needs it; it does not
//! depend on x̂.)
//!
//! **Divergence.** After steps 1–3 and 4, `x̂`, `u` and `σ` are checked: a NaN/Inf entry, or a norm
//! above [`ControllerConfig::divergence_limit`] (default [`DEFAULT_DIVERGENCE_LIMIT`] = 1e12), gives
//! [`Error::Divergence`] (for `x̂` with the plant whose block is worst; `usize::MAX` otherwise).
use crate::error::{check_finite, Error, Result};
use crate::gains::Profile;
use crate::model::{PlantBlocks, StackedPlant};
use crate::num;
use crate::observer::{Coordinates, Observer, ObserverConfig, ObserverState};
use crate::oism;
use crate::schedule::Table;
use alloc::{format, vec, vec::Vec};
use nalgebra::DVector;

/// The default bound on `|x̂|`, `|σ|` and `|u|` above which the loop reports divergence.
pub const DEFAULT_DIVERGENCE_LIMIT: f64 = 1e12;

#[cfg(feature = "serde")]
fn default_limit() -> f64 {
    DEFAULT_DIVERGENCE_LIMIT
}

/// Everything that defines a controller (plain data).
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ControllerConfig {
    /// The plants (the loop's model of them).
    pub plants: Vec<PlantBlocks>,
    /// Sample time dt > 0.
    pub dt: f64,
    /// Horizon T of the design (the schedule is clamped beyond it).
    pub horizon: f64,
    /// Gain schedule on a uniform grid: each row is `K(t)` (m×n̄ row-major) then `k(t)` (m),
    /// with `u0 = −(K x + k)`. One row means constant gains.
    pub schedule: Table,
    /// Stacked known input `d(t)` (n̄ per row).
    pub d: Table,
    /// OISM gain `β(t)`.
    pub beta: Profile,
    /// `β(t)` while the finite-time observer has dropped an estimate and x̂ is the prior x̃
    /// (None: `beta`).
    #[cfg_attr(feature = "serde", serde(default))]
    pub beta_fallback: Option<Profile>,
    /// The observer.
    pub observer: ObserverConfig,
    /// The law of u1 (default, and in older files: the paper's `−β unit(s)`).
    #[cfg_attr(feature = "serde", serde(default))]
    pub switching: oism::Switching,
    /// Divergence threshold on the norms of x̂, σ and u.
    #[cfg_attr(feature = "serde", serde(default = "default_limit"))]
    pub divergence_limit: f64,
}

/// The validated, immutable controller.
#[derive(Debug, Clone)]
pub struct Controller {
    config: ControllerConfig,
    plant: StackedPlant,
    observer: Observer,
    /// `G C d` when d is constant.
    gcd_const: Option<Vec<f64>>,
}

impl Controller {
    /// Validates the configuration and precomputes G, Ã-products, H⁺ (see [`StackedPlant`]).
    pub fn new(config: ControllerConfig) -> Result<Self> {
        Self::with_window_gains(config, Vec::new())
    }

    /// [`Self::new`] reusing finite-time window gains already computed for this plant, L and
    /// dt (by [`crate::finite_time::ErrorModel::window`], as the tuning does): each is used
    /// only where it matches the configuration's window and the model to the bit (see
    /// [`crate::finite_time::FiniteTime::new_with`]), so the controller is the same as
    /// [`Self::new`]'s.
    pub fn with_window_gains(
        config: ControllerConfig,
        prebuilt: Vec<crate::finite_time::WindowGains>,
    ) -> Result<Self> {
        let plant = StackedPlant::new(config.plants.clone())?;
        Self::with_plant(config, plant, prebuilt)
    }

    /// [`Self::with_window_gains`] on the stacked plant of `config.plants` built already (the
    /// design's: H⁺, an SVD, is not computed again). A plant of other blocks is refused.
    pub fn with_plant(
        config: ControllerConfig,
        plant: StackedPlant,
        prebuilt: Vec<crate::finite_time::WindowGains>,
    ) -> Result<Self> {
        if plant.blocks() != config.plants.as_slice() {
            return Err(Error::value(
                "plant",
                "the stacked plant is not the one of the configuration's plants",
            ));
        }
        let (n, m) = (plant.n(), plant.m());
        if !(config.dt.is_finite() && config.dt > 0.0) {
            return Err(Error::value(
                "dt",
                format!("sample time {} must be finite and > 0", config.dt),
            ));
        }
        if !(config.horizon.is_finite() && config.horizon >= config.dt) {
            return Err(Error::value(
                "horizon",
                format!(
                    "horizon {} must be finite and >= dt = {}",
                    config.horizon, config.dt
                ),
            ));
        }
        let check_table = |name: &str, t: &Table, width: usize| -> Result<()> {
            if t.width != width {
                return Err(Error::shape(
                    name,
                    format!("rows of width {width}"),
                    format!("width {}", t.width),
                ));
            }
            t.validated().map(|_| ()).map_err(|e| match e {
                Error::Value { message, .. } => Error::value(name, message),
                Error::Shape { expected, got, .. } => Error::Shape {
                    name: name.into(),
                    expected,
                    got,
                },
                e => e,
            })
        };
        check_table("schedule", &config.schedule, m * (n + 1))?;
        check_table("d", &config.d, n)?;
        config.beta.validate("beta")?;
        if let Some(b) = &config.beta_fallback {
            b.validate("beta_fallback")?;
        }
        config.switching.validate()?;
        let observer = Observer::new_with(config.observer.clone(), &plant, config.dt, prebuilt)?;
        if config.divergence_limit.is_nan() || config.divergence_limit <= 0.0 {
            return Err(Error::value(
                "divergence_limit",
                format!("{} must be > 0", config.divergence_limit),
            ));
        }
        let gcd_const = (config.d.rows() == 1).then(|| {
            let mut v = vec![0.0; m];
            plant.gc_into(&config.d.values, &mut v);
            v
        });
        Ok(Controller {
            config,
            plant,
            observer,
            gcd_const,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }
    /// The stacked plant with its derived quantities.
    pub fn plant(&self) -> &StackedPlant {
        &self.plant
    }
    /// The observer with its derived matrices.
    pub fn observer(&self) -> &Observer {
        &self.observer
    }
    /// Sample time.
    pub fn dt(&self) -> f64 {
        self.config.dt
    }
    /// n̄.
    pub fn n(&self) -> usize {
        self.plant.n()
    }
    /// m.
    pub fn m(&self) -> usize {
        self.plant.m()
    }
    /// p̄.
    pub fn p(&self) -> usize {
        self.plant.p()
    }
    /// The observability index l.
    pub fn observability_index(&self) -> usize {
        self.plant.observability_index()
    }

    /// `out = −(K(t) x + k(t))`, the min-max LQ control at a given state; `row` is scratch of
    /// length `m(n̄+1)`. Allocation-free.
    pub fn lq_control(&self, t: f64, x: &[f64], row: &mut [f64], out: &mut [f64]) {
        let (n, m) = (self.n(), self.m());
        let tab = &self.config.schedule;
        let _ = row; // kept for the signature: the rows are read in place
        let x = &x[..n];
        if tab.rows() == 1 {
            let r = tab.row(0);
            for i in 0..m {
                out[i] = -(num::dot(&r[i * n..(i + 1) * n], x) + r[m * n + i]);
            }
            return;
        }
        let (i0, w) = tab.locate(t);
        let (a, b) = (tab.row(i0), tab.row(i0 + 1));
        if tab.is_hermite() {
            // Cubic Hermite in t of the rows and their slopes: four dot products per input.
            let c = crate::schedule::hermite_weights(w, tab.h);
            let (da, db) = (tab.slope_row(i0), tab.slope_row(i0 + 1));
            for i in 0..m {
                // The four rows' dot products in one pass over x̂ (each exactly `num::dot`).
                let (j0, j1) = (i * n, (i + 1) * n);
                let rows = [&a[j0..j1], &b[j0..j1], &da[j0..j1], &db[j0..j1]];
                let d = num::dot4(rows, x);
                let k = m * n + i;
                let (la, lb) = (d[0] + a[k], d[1] + b[k]);
                let (lda, ldb) = (d[2] + da[k], d[3] + db[k]);
                out[i] = -(c[0] * la + c[1] * lb + c[2] * lda + c[3] * ldb);
            }
            return;
        }
        // u0 = −(K(t) x + k(t)) with K, k linear between two rows: two dot products per input.
        for i in 0..m {
            let ua = num::dot(&a[i * n..(i + 1) * n], x) + a[m * n + i];
            let ub = num::dot(&b[i * n..(i + 1) * n], x) + b[m * n + i];
            out[i] = -(ua + w * (ub - ua));
        }
    }

    fn check(
        &self,
        t: f64,
        k: usize,
        quantity: &'static str,
        v: &DVector<f64>,
        per_plant: bool,
    ) -> Result<()> {
        let nrm = num::norm(v.as_slice());
        if nrm.is_finite() && nrm <= self.config.divergence_limit {
            return Ok(());
        }
        let (plant, value) = if per_plant {
            self.plant.worst_block(v.as_slice())
        } else {
            (usize::MAX, nrm)
        };
        Err(Error::Divergence {
            t,
            step: k,
            plant,
            quantity: quantity.into(),
            value,
        })
    }

    fn load_y(&self, st: &mut State, y: &[f64], u_out: &[f64]) -> Result<()> {
        if y.len() != self.p() {
            return Err(Error::shape(
                "y",
                format!("({},)", self.p()),
                format!("({},)", y.len()),
            ));
        }
        if u_out.len() != self.m() {
            return Err(Error::shape(
                "u_out",
                format!("({},)", self.m()),
                format!("({},)", u_out.len()),
            ));
        }
        check_finite("y", y)?;
        st.y.as_mut_slice().copy_from_slice(y);
        Ok(())
    }

    /// One sample of the output-feedback loop (docs/method.md §5): reads `y = y(k·dt)`, writes the control
    /// `u_out` (m) to hold over `[k·dt, (k+1)·dt)`, and advances the state. Allocation-free.
    pub fn step(&self, st: &mut State, k: usize, y: &[f64], u_out: &mut [f64]) -> Result<()> {
        // The checks of `load_y` without its copy (y is read in place); its errors on failure.
        let finite = y.iter().fold(true, |a, v| a & v.is_finite());
        if !(finite && y.len() == self.p() && u_out.len() == self.m()) {
            self.load_y(st, y, u_out)?;
        }
        let (t, dt) = (k as f64 * self.config.dt, self.config.dt);
        let sc = self.config.observer.coordinates == Coordinates::SlidingCompensated;
        // s = G y + σ (does not depend on x̂).
        oism::sliding_variable(&self.plant, y, &st.sigma, &mut st.gy, &mut st.s);
        // Observer coordinates: y_o = y − C B s in sliding-compensated coordinates.
        st.y_o.as_mut_slice().copy_from_slice(y);
        if sc {
            self.plant.sub_cb(st.s.as_slice(), st.y_o.as_mut_slice());
            self.observer.sliding_input(&mut st.obs, st.s.as_slice());
        }
        // 1. x̂.
        self.observer
            .estimate(&self.plant, &mut st.obs, &st.y_o, &mut st.x_hat);
        if sc {
            self.plant.add_b(st.s.as_slice(), st.x_hat.as_mut_slice());
        }
        self.check(t, k, "x_hat", &st.x_hat, true)?;
        // 2.–3. u = u0 + u1.
        self.finish_control(st, t, k)?;
        // 4. Euler updates. F = B (u0 + G C A x̂) + d.
        self.drift(st, t);
        oism::advance_sigma(&mut st.sigma, &st.gc_axd, &st.u0, dt);
        if sc {
            self.plant
                .add_a_tilde_b(1.0, st.s.as_slice(), st.f.as_mut_slice());
        }
        self.observer
            .advance(&self.plant, &mut st.obs, t, dt, &st.y_o, &st.f);
        self.check(t, k, "sigma", &st.sigma, false)?;
        u_out.copy_from_slice(st.u.as_slice());
        st.steps += 1;
        Ok(())
    }

    /// The full-state baseline (for the paper's Fig. 5): the same OISM and LQ control, fed the
    /// true `x` (n̄) in place of x̂ (`x̂ := x`, `σ' = −G C (A x + d) − u0`). The observer is not
    /// advanced. Allocation-free.
    pub fn step_full_state(
        &self,
        st: &mut State,
        k: usize,
        y: &[f64],
        x: &[f64],
        u_out: &mut [f64],
    ) -> Result<()> {
        self.load_y(st, y, u_out)?;
        if x.len() != self.n() {
            return Err(Error::shape(
                "x",
                format!("({},)", self.n()),
                format!("({},)", x.len()),
            ));
        }
        check_finite("x", x)?;
        let (t, dt) = (k as f64 * self.config.dt, self.config.dt);
        oism::sliding_variable(
            &self.plant,
            st.y.as_slice(),
            &st.sigma,
            &mut st.gy,
            &mut st.s,
        );
        st.x_hat.as_mut_slice().copy_from_slice(x);
        self.finish_control(st, t, k)?;
        self.drift(st, t);
        oism::advance_sigma(&mut st.sigma, &st.gc_axd, &st.u0, dt);
        self.check(t, k, "sigma", &st.sigma, false)?;
        u_out.copy_from_slice(st.u.as_slice());
        st.steps += 1;
        Ok(())
    }

    fn finish_control(&self, st: &mut State, t: f64, k: usize) -> Result<()> {
        self.lq_control(
            t,
            st.x_hat.as_slice(),
            st.row.as_mut_slice(),
            st.u0.as_mut_slice(),
        );
        st.beta = match &self.config.beta_fallback {
            Some(b) if st.obs.fallback() => b.eval(t),
            _ => self.config.beta.eval(t),
        };
        oism::u1_law(
            &self.config.switching,
            st.beta,
            self.config.dt,
            &st.s,
            &mut st.u1,
        );
        for i in 0..self.m() {
            st.u[i] = st.u0[i] + st.u1[i];
        }
        self.check(t, k, "u", &st.u, false)
    }

    /// `st.f = F = B (u0 + G C A x̂) + d` and `st.gc_axd = G C (A x̂ + d)`.
    fn drift(&self, st: &mut State, t: f64) {
        let m = self.m();
        self.plant
            .gca_into(st.x_hat.as_slice(), st.gcax.as_mut_slice());
        let d: &[f64] = match &self.gcd_const {
            // Constant d: G C d once, d itself from the table.
            Some(gcd) => {
                st.gc_axd.as_mut_slice().copy_from_slice(gcd);
                &self.config.d.values
            }
            None => {
                self.config.d.eval_into(t, st.d.as_mut_slice());
                self.plant
                    .gc_into(st.d.as_slice(), st.gc_axd.as_mut_slice());
                st.d.as_slice()
            }
        };
        for i in 0..m {
            st.gc_axd[i] += st.gcax[i];
            st.gcax[i] += st.u0[i];
        }
        st.f.as_mut_slice().copy_from_slice(d);
        self.plant.add_b(st.gcax.as_slice(), st.f.as_mut_slice());
    }
}

/// The loop's state: σ, the observer, the outputs of the last step and all work space.
#[derive(Debug, Clone)]
pub struct State {
    sigma: DVector<f64>,
    obs: ObserverState,
    s: DVector<f64>,
    u0: DVector<f64>,
    u1: DVector<f64>,
    u: DVector<f64>,
    x_hat: DVector<f64>,
    steps: usize,
    beta: f64,
    // Work space.
    y: DVector<f64>,
    y_o: DVector<f64>,
    gy: DVector<f64>,
    row: DVector<f64>,
    d: DVector<f64>,
    f: DVector<f64>,
    gcax: DVector<f64>,
    gc_axd: DVector<f64>,
}

impl State {
    /// The initial state for a first output `y0` (p̄) and an estimate `x_tilde0` of x(0) (n̄;
    /// `None` = zero — the controller never sees the plant's true x(0)):
    /// `σ(0) = −G y0` (so `s(0) = 0` exactly) and the observer's initial values of
    /// [`Observer::init`] (so every `s^k(0) = 0` exactly).
    pub fn new(ctrl: &Controller, y0: &[f64], x_tilde0: Option<&[f64]>) -> Result<Self> {
        let (n, p, m) = (ctrl.n(), ctrl.p(), ctrl.m());
        if y0.len() != p {
            return Err(Error::shape(
                "y0",
                format!("({p},)"),
                format!("({},)", y0.len()),
            ));
        }
        check_finite("y0", y0)?;
        let xt0 = match x_tilde0 {
            None => DVector::zeros(n),
            Some(v) => {
                if v.len() != n {
                    return Err(Error::shape(
                        "x_tilde0",
                        format!("({n},)"),
                        format!("({},)", v.len()),
                    ));
                }
                check_finite("x_tilde0", v)?;
                DVector::from_column_slice(v)
            }
        };
        let y = DVector::from_column_slice(y0);
        let mut gy = DVector::zeros(m);
        let mut sigma = DVector::zeros(m);
        oism::initial_sigma(&ctrl.plant, &y, &mut gy, &mut sigma);
        // At t = 0 s = 0, so the observer's output y − C B s is y itself.
        let obs = ctrl.observer.init(&ctrl.plant, &y, &xt0);
        Ok(State {
            sigma,
            obs,
            s: DVector::zeros(m),
            u0: DVector::zeros(m),
            u1: DVector::zeros(m),
            u: DVector::zeros(m),
            x_hat: xt0.clone(),
            steps: 0,
            beta: 0.0,
            y: y.clone(),
            y_o: y,
            gy,
            row: DVector::zeros(m * (n + 1)),
            d: DVector::zeros(n),
            f: DVector::zeros(n),
            gcax: DVector::zeros(m),
            gc_axd: DVector::zeros(m),
        })
    }

    /// x̂ of the last step (n̄).
    pub fn x_hat(&self) -> &[f64] {
        self.x_hat.as_slice()
    }
    /// s of the last step (m).
    pub fn s(&self) -> &[f64] {
        self.s.as_slice()
    }
    /// u0 of the last step (m).
    pub fn u0(&self) -> &[f64] {
        self.u0.as_slice()
    }
    /// u1 of the last step (m).
    pub fn u1(&self) -> &[f64] {
        self.u1.as_slice()
    }
    /// u = u0 + u1 of the last step (m).
    pub fn u(&self) -> &[f64] {
        self.u.as_slice()
    }
    /// σ (after the last step's update).
    pub fn sigma(&self) -> &[f64] {
        self.sigma.as_slice()
    }
    /// The observer's state.
    pub fn observer(&self) -> &ObserverState {
        &self.obs
    }
    /// Steps taken.
    pub fn steps(&self) -> usize {
        self.steps
    }
    /// β(t) of the last step (0 before the first).
    pub fn beta(&self) -> f64 {
        self.beta
    }
}

/// A list of `l` copies of a profile (convenience for configs).
pub fn per_level(p: Profile, l: usize) -> Vec<Profile> {
    vec![p; l]
}
