//! The plant simulator (spec §5): each plant advanced *exactly* over a sample by its matrix
//! exponential, with a zero-order hold on u, γ and d.
//!
//! Per plant, once: `exp([[A_a, B_a, I], [0, 0, 0]]·dt) = [[Φ_a, Γ_a, Δ_a], [0, I, 0], [0, 0, I]]`
//! (Van Loan), then `x_a ← Φ_a x_a + Γ_a (u + γ) + Δ_a d_a` at every sample. The loop is the
//! controller of `oism_core`, fed `y = C x` at each sample.
//!
//! **Result and divergence.** [`simulate`] returns `Err` only for bad input or a failing
//! [`Gamma::Function`]; a diverging loop (the controller's [`Error::Divergence`], or the plant's
//! state non-finite or above the controller's divergence limit) returns `Ok` with the partial
//! [`Trajectory`] up to and including the failing sample, and the error in
//! [`Trajectory::diverged`].
use nalgebra::DMatrix;
use oism_core::{Controller, Error, Result, State};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::sync::Arc;

// ---------------------------------------------------------------------------------------------
// A tiny PRNG.

/// SplitMix64 (Steele, Lea & Flood 2014; the seeding generator of `xoshiro`): a 64-bit state
/// advanced by the golden-ratio increment and mixed by two xor-shift-multiply rounds. Good enough
/// for test signals and random test systems; not for cryptography.
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator with the given seed.
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }
    /// The mixing function (a stateless hash of one word).
    pub fn mix(mut z: u64) -> u64 {
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        Self::mix(self.0)
    }
    /// Uniform in [0, 1) (53 bits).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// A stateless uniform number in [−1, 1] for (seed, knot, channel).
fn knot_value(seed: u64, knot: u64, channel: u64) -> f64 {
    let h = SplitMix64::mix(
        SplitMix64::mix(seed ^ 0x5851_F42D_4C95_7F2D)
            .wrapping_add(knot.wrapping_mul(0x9E37_79B9_7F4A_7C15))
            ^ channel.wrapping_mul(0xD6E8_FEB8_6659_FD93),
    );
    ((h >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

// ---------------------------------------------------------------------------------------------
// γ.

/// An amplitude: one number for all m channels, or one per channel.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Amplitude {
    /// The same on every channel.
    Scalar(f64),
    /// One per channel (length m).
    Vector(Vec<f64>),
}

impl Amplitude {
    fn get(&self, i: usize) -> f64 {
        match self {
            Amplitude::Scalar(a) => *a,
            Amplitude::Vector(v) => v[i],
        }
    }
    /// The Euclidean norm of the per-channel amplitudes over m channels (scaled by the largest,
    /// so `1e200` gives `1e200·√m`, not an overflow; +∞ only when the norm itself is beyond the
    /// float range).
    pub fn norm(&self, m: usize) -> f64 {
        match self {
            Amplitude::Scalar(a) => a.abs() * (m as f64).sqrt(),
            Amplitude::Vector(v) => crate::linalg::safe_norm_vec(&v[..m.min(v.len())]),
        }
    }
    fn validate(&self, name: &str, m: usize) -> Result<()> {
        match self {
            Amplitude::Scalar(a) => oism_core::error::check_finite(name, &[*a]),
            Amplitude::Vector(v) => {
                if v.len() != m {
                    return Err(Error::shape(
                        name,
                        format!("a scalar or ({m},)"),
                        format!("({},)", v.len()),
                    ));
                }
                oism_core::error::check_finite(name, v)
            }
        }
    }
}

/// A γ given as a function of (t, x) (for example a wrapped Python callable).
pub type GammaFn = Arc<dyn Fn(f64, &[f64]) -> Result<Vec<f64>> + Send + Sync>;

/// One sine term `a_i sin(ω t + φ)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sine {
    /// Amplitude.
    pub amplitude: Amplitude,
    /// Frequency ω (rad/s).
    pub omega: f64,
    /// Phase φ (rad).
    pub phase: f64,
}

/// The matched uncertainty γ(t, x) ∈ R^m, held over each sample. On channel i:
///
/// | variant | γ_i | bound on |γ| ([`Gamma::bound`]) |
/// |---|---|---|
/// | `Zero` | 0 | 0 |
/// | `Constant(a)` | a_i | |a| |
/// | `Sine` | a_i sin(ωt + φ) | |a| |
/// | `Sines` | Σ_j a_{j,i} sin(ω_j t + φ_j) | Σ_j |a_j| |
/// | `Random` | a_i·ρ_i(t), ρ_i ∈ [−1, 1] | |a| |
/// | `Tanh` | a_i tanh(c x_index) | |a| |
/// | `Function` | f(t, x) | unknown |
///
/// (`|a|` is the Euclidean norm over the m channels; a scalar amplitude a gives `|a| = a√m`.)
/// `Random`: on knots `t_j = j·interval` each channel takes an independent uniform value in
/// [−1, 1] from a stateless SplitMix64 hash of (seed, j, i); piecewise constant between knots,
/// or (`smooth`) blended by `(1 − cos πw)/2`, which is C¹ and stays within the knot values.
#[derive(Clone)]
pub enum Gamma {
    /// γ = 0.
    Zero,
    /// A constant.
    Constant(Amplitude),
    /// One sine.
    Sine(Sine),
    /// A sum of sines.
    Sines(Vec<Sine>),
    /// Bounded random, reproducible from the seed.
    Random {
        /// Amplitude a.
        amplitude: Amplitude,
        /// Seed.
        seed: u64,
        /// Knot spacing (s), > 0.
        interval: f64,
        /// Smooth blend between knots (else piecewise constant).
        smooth: bool,
    },
    /// State dependent `a_i tanh(c x_index)` (x is the stacked true state).
    Tanh {
        /// Amplitude a.
        amplitude: Amplitude,
        /// Slope c.
        c: f64,
        /// Index into the stacked state.
        index: usize,
    },
    /// Any function of (t, x) returning m numbers; its errors pass through [`simulate`].
    Function(GammaFn),
}

impl fmt::Debug for Gamma {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Gamma::Zero => write!(f, "Zero"),
            Gamma::Constant(a) => write!(f, "Constant({a:?})"),
            Gamma::Sine(s) => write!(f, "Sine({s:?})"),
            Gamma::Sines(s) => write!(f, "Sines({s:?})"),
            Gamma::Random {
                amplitude,
                seed,
                interval,
                smooth,
            } => {
                write!(f, "Random {{ amplitude: {amplitude:?}, seed: {seed}, interval: {interval}, smooth: {smooth} }}")
            }
            Gamma::Tanh {
                amplitude,
                c,
                index,
            } => write!(
                f,
                "Tanh {{ amplitude: {amplitude:?}, c: {c}, index: {index} }}"
            ),
            Gamma::Function(_) => write!(f, "Function(..)"),
        }
    }
}

impl Gamma {
    /// `sin t` on every channel (the spec §6 example).
    pub fn sine(amplitude: f64, omega: f64, phase: f64) -> Self {
        Gamma::Sine(Sine {
            amplitude: Amplitude::Scalar(amplitude),
            omega,
            phase,
        })
    }

    /// Checks the parameters for m inputs and n̄ states.
    pub fn validate(&self, m: usize, n: usize) -> Result<()> {
        let fin = |name: &str, v: f64| oism_core::error::check_finite(name, &[v]);
        match self {
            Gamma::Zero | Gamma::Function(_) => Ok(()),
            Gamma::Constant(a) => a.validate("gamma.amplitude", m),
            Gamma::Sine(s) => {
                s.amplitude.validate("gamma.amplitude", m)?;
                fin("gamma.omega", s.omega)?;
                fin("gamma.phase", s.phase)
            }
            Gamma::Sines(v) => {
                for s in v {
                    s.amplitude.validate("gamma.amplitude", m)?;
                    fin("gamma.omega", s.omega)?;
                    fin("gamma.phase", s.phase)?;
                }
                Ok(())
            }
            Gamma::Random {
                amplitude,
                interval,
                ..
            } => {
                amplitude.validate("gamma.amplitude", m)?;
                if !(interval.is_finite() && *interval > 0.0) {
                    return Err(Error::value(
                        "gamma.interval",
                        format!("{interval} must be > 0"),
                    ));
                }
                Ok(())
            }
            Gamma::Tanh {
                amplitude,
                c,
                index,
            } => {
                amplitude.validate("gamma.amplitude", m)?;
                fin("gamma.c", *c)?;
                if *index >= n {
                    return Err(Error::value(
                        "gamma.index",
                        format!("{index} is not a state index (n̄ = {n})"),
                    ));
                }
                Ok(())
            }
        }
    }

    /// A bound on `|γ(t, x)|` over all t and x (None for `Function`); see the table above.
    pub fn bound(&self, m: usize) -> Option<f64> {
        match self {
            Gamma::Zero => Some(0.0),
            Gamma::Constant(a)
            | Gamma::Random { amplitude: a, .. }
            | Gamma::Tanh { amplitude: a, .. } => Some(a.norm(m)),
            Gamma::Sine(s) => Some(s.amplitude.norm(m)),
            Gamma::Sines(v) => Some(v.iter().map(|s| s.amplitude.norm(m)).sum()),
            Gamma::Function(_) => None,
        }
    }

    /// `out = γ(t, x)` (m).
    pub fn eval(&self, t: f64, x: &[f64], out: &mut [f64]) -> Result<()> {
        let m = out.len();
        match self {
            Gamma::Zero => out.iter_mut().for_each(|o| *o = 0.0),
            Gamma::Constant(a) => (0..m).for_each(|i| out[i] = a.get(i)),
            Gamma::Sine(s) => {
                let v = (s.omega * t + s.phase).sin();
                (0..m).for_each(|i| out[i] = s.amplitude.get(i) * v);
            }
            Gamma::Sines(v) => {
                out.iter_mut().for_each(|o| *o = 0.0);
                for s in v {
                    let w = (s.omega * t + s.phase).sin();
                    (0..m).for_each(|i| out[i] += s.amplitude.get(i) * w);
                }
            }
            Gamma::Random {
                amplitude,
                seed,
                interval,
                smooth,
            } => {
                let s = (t / interval).max(0.0);
                let j = s.floor();
                let w = s - j;
                let j = j as u64;
                for i in 0..m {
                    let v0 = knot_value(*seed, j, i as u64);
                    let v = if *smooth {
                        let v1 = knot_value(*seed, j + 1, i as u64);
                        v0 + (v1 - v0) * 0.5 * (1.0 - (std::f64::consts::PI * w).cos())
                    } else {
                        v0
                    };
                    out[i] = amplitude.get(i) * v;
                }
            }
            Gamma::Tanh {
                amplitude,
                c,
                index,
            } => {
                let v = (c * x[*index]).tanh();
                (0..m).for_each(|i| out[i] = amplitude.get(i) * v);
            }
            Gamma::Function(f) => {
                let v = f(t, x)?;
                if v.len() != m {
                    return Err(Error::shape(
                        "gamma(t, x)",
                        format!("({m},)"),
                        format!("({},)", v.len()),
                    ));
                }
                oism_core::error::check_finite("gamma(t, x)", &v)?;
                out.copy_from_slice(&v);
            }
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// The exact discretisation.

/// The zero-order-hold discretisation of one plant.
#[derive(Clone, Debug)]
pub struct Discrete {
    /// Φ = e^{A dt}.
    pub phi: DMatrix<f64>,
    /// Γ = ∫_0^dt e^{A s} ds B.
    pub gamma_u: DMatrix<f64>,
    /// Δ = ∫_0^dt e^{A s} ds.
    pub gamma_d: DMatrix<f64>,
}

/// Van Loan: `exp([[A, B, I], [0, 0, 0]]·dt)` by nalgebra's matrix exponential.
pub fn discretise(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64) -> Discrete {
    let (n, m) = (a.nrows(), b.ncols());
    let s = 2 * n + m;
    let mut big = DMatrix::zeros(s, s);
    big.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
    big.view_mut((0, n), (n, m)).copy_from(&(b * dt));
    for i in 0..n {
        big[(i, n + m + i)] = dt;
    }
    let e = big.exp();
    Discrete {
        phi: e.view((0, 0), (n, n)).into_owned(),
        gamma_u: e.view((0, n), (n, m)).into_owned(),
        gamma_d: e.view((0, n + m), (n, n)).into_owned(),
    }
}

/// The stacked plants advanced exactly over one sample (spec §5), allocation-free: per plant
/// `x_a ← Φ_a x_a + Γ_a (u + γ) + Δ_a d_a` with the matrices of [`discretise`] stored
/// row-major, and `y = C x` block by block. `Δ_a d_a` is precomputed when d is constant.
#[derive(Clone, Debug)]
pub struct PlantSim {
    n: usize,
    xo: Vec<usize>,
    yo: Vec<usize>,
    /// Per plant: Φ (n_a×n_a), Γ (n_a×m), Δ (n_a×n_a), C (p_a×n_a), row-major (Γ for the
    /// column-form product).
    phi: Vec<Vec<f64>>,
    gam: Vec<oism_core::num::DenseOp>,
    del: Vec<Vec<f64>>,
    c: Vec<Vec<f64>>,
    /// `Δ d` for a constant d (None: d is time-varying).
    del_d: Option<Vec<f64>>,
    x: Vec<f64>,
    xn: Vec<f64>,
}

impl PlantSim {
    /// The discretised plants of a controller at its sample time, from the true `x0` (n̄).
    pub fn new(ctrl: &Controller, x0: &[f64]) -> Result<Self> {
        Self::with_plant(ctrl, ctrl.plant(), x0)
    }

    /// As [`Self::new`], with true plants that differ from the controller's model (same sizes).
    pub fn with_plant(
        ctrl: &Controller,
        plant: &oism_core::StackedPlant,
        x0: &[f64],
    ) -> Result<Self> {
        let n = plant.n();
        if n != ctrl.n() || plant.p() != ctrl.p() || plant.m() != ctrl.m() {
            return Err(Error::shape(
                "plant",
                format!("n̄ = {}, p̄ = {}, m = {}", ctrl.n(), ctrl.p(), ctrl.m()),
                format!("n̄ = {n}, p̄ = {}, m = {}", plant.p(), plant.m()),
            ));
        }
        if x0.len() != n {
            return Err(Error::shape(
                "x0",
                format!("({n},)"),
                format!("({},)", x0.len()),
            ));
        }
        oism_core::error::check_finite("x0", x0)?;
        let rm = |a: &DMatrix<f64>| -> Vec<f64> {
            (0..a.nrows())
                .flat_map(|i| (0..a.ncols()).map(move |j| (i, j)))
                .map(|(i, j)| a[(i, j)])
                .collect()
        };
        let (mut phi, mut gam, mut del, mut c) = (vec![], vec![], vec![], vec![]);
        for b in plant.blocks() {
            let ds = discretise(&b.a, &b.b, ctrl.dt());
            phi.push(rm(&ds.phi));
            gam.push(oism_core::num::DenseOp::new(&ds.gamma_u));
            del.push(rm(&ds.gamma_d));
            c.push(rm(&b.c));
        }
        let dt = &ctrl.config().d;
        let mut sim = PlantSim {
            n,
            xo: plant.x_offsets().to_vec(),
            yo: plant.y_offsets().to_vec(),
            phi,
            gam,
            del,
            c,
            del_d: None,
            x: x0.to_vec(),
            xn: vec![0.0; n],
        };
        if dt.rows() == 1 {
            let mut dd = vec![0.0; n];
            sim.apply_delta(&dt.values, &mut dd);
            sim.del_d = Some(dd);
        }
        Ok(sim)
    }

    fn apply_delta(&self, d: &[f64], out: &mut [f64]) {
        for (a, del) in self.del.iter().enumerate() {
            let (o, na) = (self.xo[a], self.xo[a + 1] - self.xo[a]);
            for i in 0..na {
                out[o + i] = dot_rm(&del[i * na..(i + 1) * na], &d[o..o + na]);
            }
        }
    }

    /// The true state.
    pub fn x(&self) -> &[f64] {
        &self.x
    }

    /// `y = C x` (p̄).
    #[inline]
    pub fn output(&self, y: &mut [f64]) {
        for (a, c) in self.c.iter().enumerate() {
            let (o, na) = (self.xo[a], self.xo[a + 1] - self.xo[a]);
            let (oy, pa) = (self.yo[a], self.yo[a + 1] - self.yo[a]);
            oism_core::num::block_mv(c, &self.x[o..o + na], &mut y[oy..oy + pa]);
        }
    }

    /// One exact sample with `u + γ` (m) held and the known input `d` (n̄; ignored when d is
    /// constant, whose `Δ d` is precomputed).
    #[inline]
    pub fn advance(&mut self, ug: &[f64], d: &[f64]) {
        use oism_core::num::{block_mv, mat_vec_acc};
        debug_assert_eq!(
            ug.len(),
            self.gam.first().map_or(0, |g| g.len() / self.xo[1])
        );
        for a in 0..self.phi.len() {
            let (o, e) = (self.xo[a], self.xo[a + 1]);
            let out = &mut self.xn[o..e];
            block_mv(&self.phi[a], &self.x[o..e], out);
            self.gam[a].apply_acc(1.0, ug, out);
            match &self.del_d {
                Some(dd) => out.iter_mut().zip(&dd[o..e]).for_each(|(v, dv)| *v += dv),
                None => mat_vec_acc(1.0, &self.del[a], &d[o..e], out),
            }
        }
        std::mem::swap(&mut self.x, &mut self.xn);
        debug_assert_eq!(self.x.len(), self.n);
    }
}

#[inline(always)]
fn dot_rm(a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        s += x * y;
    }
    s
}

// ---------------------------------------------------------------------------------------------
// The simulation.

/// The LQ weights of spec §4, for the achieved costs, with the designed costs to compare.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CostWeights {
    /// Q_a per plant.
    #[serde(with = "oism_core::serde_mat::list")]
    pub q: Vec<DMatrix<f64>>,
    /// G_a per plant (terminal).
    #[serde(with = "oism_core::serde_mat::list")]
    pub g: Vec<DMatrix<f64>>,
    /// R.
    #[serde(with = "oism_core::serde_mat")]
    pub r: DMatrix<f64>,
    /// The designed h_a(λ*), if known.
    #[serde(default)]
    pub designed: Option<Vec<f64>>,
    /// The designed value J(λ*) = max_a h_a, if known.
    #[serde(default)]
    pub designed_value: Option<f64>,
}

impl CostWeights {
    /// The weights of a system, with the designed costs of a min-max design if given.
    pub fn from_system(sys: &crate::MultiPlant, design: Option<&crate::MinMaxDesign>) -> Self {
        CostWeights {
            q: sys.plants.iter().map(|p| p.q.clone()).collect(),
            g: sys.plants.iter().map(|p| p.g.clone()).collect(),
            r: sys.r.clone(),
            designed: design.map(|d| d.costs.clone()),
            designed_value: design.map(|d| d.value),
        }
    }
}

/// Options of [`simulate_with`].
#[derive(Clone, Debug)]
pub struct SimOptions {
    /// Final time (default: the controller's horizon).
    pub horizon: Option<f64>,
    /// Feed the controller the true state (the Fig. 5 baseline).
    pub full_state: bool,
    /// Record every this many samples (≥ 1); the last sample is always recorded.
    pub record_every: usize,
    /// The controller's estimate x̃(0) (default zero).
    pub x_tilde0: Option<Vec<f64>>,
    /// LQ weights for the achieved costs.
    pub costs: Option<CostWeights>,
    /// Start of the "settled" window for [`Summary::settled_error`] (default: half the horizon).
    pub settle_time: Option<f64>,
    /// Tolerance on `|x − x̂|` for [`Summary::settling_time`] (default: 5 % of max |x|).
    pub settle_tol: Option<f64>,
    /// Standard deviation of white Gaussian noise added to each output sample the controller
    /// sees (0: none). The plant and the costs are not affected.
    pub noise: f64,
    /// Seed of the output noise.
    pub noise_seed: u64,
    /// What the controller was designed for, to check the run against ([`Summary::checks`]).
    pub promise: Option<Promise>,
    /// The true plants, when they differ from the controller's model (model error studies).
    pub true_plant: Option<oism_core::StackedPlant>,
}

/// What a controller promises and under which assumptions (for [`Summary::checks`]).
#[derive(Clone, Debug, Default)]
pub struct Promise {
    /// The bound q(t) ≥ |γ(t)| of A2 it was tuned for (its largest value if a table).
    pub q: Option<f64>,
    /// The bound μ ≥ |x_a(0)| of A3.
    pub mu: Option<f64>,
    /// The design's nominal x(0): the designed costs are promised from it.
    pub x0: Option<Vec<f64>>,
}

/// One check of a run against the design's promise.
#[derive(Clone, Debug, Serialize)]
pub struct Check {
    /// Its name.
    pub name: String,
    /// Passed (true), failed (false) or not applicable to this run (None).
    pub passed: Option<bool>,
    /// The measured figure (None when not measured).
    pub value: Option<f64>,
    /// The threshold it is held against (None when there is none).
    pub threshold: Option<f64>,
    /// What was measured, against what.
    pub detail: String,
}

/// Relative error `|x − x̂| / max|x|` allowed from t_c on.
pub const CONVERGED_TOL: f64 = 0.01;
/// `max|s| / (max β·dt)` allowed.
pub const SLIDING_TOL: f64 = 5.0;
/// Achieved worst cost over the designed value, minus one, allowed.
pub const COST_TOL: f64 = 0.02;

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            horizon: None,
            full_state: false,
            record_every: 1,
            x_tilde0: None,
            costs: None,
            settle_time: None,
            settle_tol: None,
            noise: 0.0,
            noise_seed: 0,
            promise: None,
            true_plant: None,
        }
    }
}

/// Rows of `width` numbers (row-major), one row per recorded sample.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Series {
    /// Numbers per row.
    pub width: usize,
    /// Row-major data.
    pub data: Vec<f64>,
}

impl Series {
    fn with_rows(width: usize, rows: usize) -> Self {
        Series {
            width,
            data: Vec::with_capacity(width * rows),
        }
    }
    fn push(&mut self, row: &[f64]) {
        self.data.extend_from_slice(row);
    }
    /// Rows.
    pub fn rows(&self) -> usize {
        self.data.len().checked_div(self.width).unwrap_or(0)
    }
    /// Row i.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.width..(i + 1) * self.width]
    }
    /// As a matrix (rows × width).
    pub fn to_matrix(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(self.rows(), self.width, &self.data)
    }
}

/// Summary numbers of a run (over *every* sample, not only the recorded ones).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Summary {
    /// Samples stepped.
    pub steps: usize,
    /// max |s| over all samples.
    pub max_abs_s: f64,
    /// max β(t)·dt (for comparison with max |s|).
    pub max_beta_dt: f64,
    /// max |x| over all samples.
    pub max_state: f64,
    /// The start of the settled window.
    pub settle_time: f64,
    /// max |x − x̂| over samples with t ≥ settle_time.
    pub settled_error: f64,
    /// max |u0(x̂) − u0(x)| over samples with t ≥ settle_time.
    pub settled_u0_gap: f64,
    /// The tolerance used for `settling_time`.
    pub settle_tol: f64,
    /// The first recorded time after which `|x − x̂| ≤ settle_tol` at every later sample (None
    /// if it never settles).
    pub settling_time: Option<f64>,
    /// max |x − x̂| per plant over t ≥ settle_time.
    pub settled_error_per_plant: Vec<f64>,
    /// Achieved h_a (if weights were given): ½ x_a(T)'G_a x_a(T) + ½ ∫ x_a'Q_a x_a + u0'R u0,
    /// trapezoid on x and exact on the held u0, over every sample. The design's functional: it
    /// charges u0 only, as the paper does (u1 is in `effort_u` and `applied_costs`).
    pub costs: Option<Vec<f64>>,
    /// max_a of the achieved costs.
    pub worst_cost: Option<f64>,
    /// Designed h_a(λ*).
    pub designed_costs: Option<Vec<f64>>,
    /// Designed value.
    pub designed_value: Option<f64>,
    /// achieved/designed − 1 per plant (None when a designed cost is 0, or not finite).
    pub cost_rel_error: Option<Vec<f64>>,
    /// worst achieved / designed value − 1 (None when the designed value is 0, or not finite).
    pub worst_cost_rel_error: Option<f64>,
    /// ½ ∫ u0'R u0 dt (if weights were given): the control energy the design's functional
    /// charges, and the one inside `costs`.
    pub effort_u0: Option<f64>,
    /// ½ ∫ u'R u dt with the applied u = u0 + u1 (if weights were given): what the actuator
    /// spends, the switching term included.
    pub effort_u: Option<f64>,
    /// h_a with the applied u = u0 + u1 in place of u0: `costs − effort_u0 + effort_u`.
    pub applied_costs: Option<Vec<f64>>,
    /// max_a of `applied_costs`.
    pub worst_applied_cost: Option<f64>,
    /// Chattering: the total variation of u1 per second, `Σ_k |u1(t_{k+1}) − u1(t_k)| / T`
    /// over every sample (a discontinuous u1 that switches every sample gives ≈ 2β/dt).
    pub u1_variation_rate: f64,
    /// The time from which the estimate is checked: the designed t_c, or 0.05 T for an
    /// observer that designs none.
    pub t_c: f64,
    /// Whether `t_c` was designed (false: the 0.05 T stand-in).
    pub t_c_designed: bool,
    /// max |x − x̂| over samples with t ≥ t_c.
    pub converged_error: f64,
    /// |x(0) − x̂(0)|.
    pub initial_error: f64,
    /// |x(0) − x̃(0)| (the prior's error).
    pub prior_error: f64,
    /// max over t of |x − x̂| / (2 b(t)), b the a-priori bound (finite-time observer only).
    pub max_error_over_bound: Option<f64>,
    /// min over t of β(t) − |γ(t)| − |G C A (x − x̂)|: the sliding condition's margin.
    pub min_sliding_margin: f64,
    /// max |γ(t)|.
    pub max_gamma: f64,
    /// When the finite-time observer fell back to the prior x̃ (its estimates contradicted the
    /// data: model error or noise beyond the design), if it did.
    pub fallback_time: Option<f64>,
    /// The run against the design's promise: estimate converged by t_c, sliding kept, cost
    /// within 2 % of the design, and the assumptions (|γ| ≤ q, |x_a(0)| ≤ μ, T within the
    /// design's horizon).
    pub checks: Vec<Check>,
}

impl Summary {
    /// The checks that failed.
    pub fn failed_checks(&self) -> impl Iterator<Item = &Check> {
        self.checks.iter().filter(|c| c.passed == Some(false))
    }
}

/// A recorded run. Rows are recorded samples.
#[derive(Clone, Debug, Default)]
pub struct Trajectory {
    /// Times.
    pub t: Vec<f64>,
    /// True state (n̄).
    pub x: Series,
    /// Estimate x̂ (n̄; equal to x in a full-state run).
    pub x_hat: Series,
    /// Output (p̄).
    pub y: Series,
    /// Applied control u (m).
    pub u: Series,
    /// u0 (m).
    pub u0: Series,
    /// u1 (m).
    pub u1: Series,
    /// s (m).
    pub s: Series,
    /// `u0(x) = −(K x + k)` at the true state (m), for the Fig. 5 comparison.
    pub u0_true: Series,
    /// γ (m).
    pub gamma: Series,
    /// Summary numbers.
    pub summary: Summary,
    /// The divergence that stopped the run, if any (the series end at the failing sample).
    pub diverged: Option<Error>,
}

fn quad(q: &DMatrix<f64>, x: &[f64]) -> f64 {
    let n = x.len();
    let mut acc = 0.0;
    for j in 0..n {
        let mut col = 0.0;
        for i in 0..n {
            col += q[(i, j)] * x[i];
        }
        acc += col * x[j];
    }
    acc
}

/// [`simulate_with`] with `horizon`, `full_state` and `record_every`, other options default.
pub fn simulate(
    ctrl: &Controller,
    x0_true: &[f64],
    gamma: &Gamma,
    horizon: f64,
    full_state: bool,
    record_every: usize,
) -> Result<Trajectory> {
    simulate_with(
        ctrl,
        x0_true,
        gamma,
        &SimOptions {
            horizon: Some(horizon),
            full_state,
            record_every,
            ..Default::default()
        },
    )
}

/// Runs the closed loop from the true initial state `x0_true` (n̄) to the horizon.
pub fn simulate_with(
    ctrl: &Controller,
    x0_true: &[f64],
    gamma: &Gamma,
    opts: &SimOptions,
) -> Result<Trajectory> {
    let plant = ctrl.plant();
    let (n, p, m, np) = (plant.n(), plant.p(), plant.m(), plant.n_plants());
    let dt = ctrl.dt();
    if x0_true.len() != n {
        return Err(Error::shape(
            "x0",
            format!("({n},)"),
            format!("({},)", x0_true.len()),
        ));
    }
    oism_core::error::check_finite("x0", x0_true)?;
    gamma.validate(m, n)?;
    let horizon = opts.horizon.unwrap_or(ctrl.config().horizon);
    if !(horizon.is_finite() && horizon >= 0.0) {
        return Err(Error::value(
            "horizon",
            format!("{horizon} must be finite and >= 0"),
        ));
    }
    if opts.record_every == 0 {
        return Err(Error::value("record_every", "must be >= 1"));
    }
    if !(opts.noise.is_finite() && opts.noise >= 0.0) {
        return Err(Error::value(
            "noise",
            format!("{} must be finite and >= 0", opts.noise),
        ));
    }
    let xo = plant.x_offsets().to_vec();
    let yo = plant.y_offsets().to_vec();
    if let Some(w) = &opts.costs {
        if w.q.len() != np || w.g.len() != np {
            return Err(Error::shape(
                "costs.q/g",
                format!("{np} matrices"),
                format!("{}/{}", w.q.len(), w.g.len()),
            ));
        }
        for a in 0..np {
            let na = xo[a + 1] - xo[a];
            crate::linalg::check_shape(&format!("costs.q[{a}]"), &w.q[a], na, na)?;
            crate::linalg::check_shape(&format!("costs.g[{a}]"), &w.g[a], na, na)?;
        }
        crate::linalg::check_shape("costs.r", &w.r, m, m)?;
    }
    let steps = (horizon / dt).round() as usize;
    let mut sim = match &opts.true_plant {
        Some(tp) => PlantSim::with_plant(ctrl, tp, x0_true)?,
        None => PlantSim::new(ctrl, x0_true)?,
    };
    let d_varies = ctrl.config().d.rows() > 1;
    let settle_time = opts.settle_time.unwrap_or(0.5 * horizon);
    let _ = &yo;

    let mut y = vec![0.0; p];
    let mut rng = SplitMix64::new(opts.noise_seed);
    let noisy = opts.noise > 0.0;
    let mut add_noise = |y: &mut [f64]| {
        if noisy {
            y.iter_mut().for_each(|v| *v += opts.noise * rng.normal());
        }
    };
    sim.output(&mut y);
    add_noise(&mut y);
    // The first step sees the same (noisy) y(0) as the initial state: s(0) = 0 exactly.
    let y0 = y.clone();
    let mut st = State::new(ctrl, &y, opts.x_tilde0.as_deref())?;
    let (t_c, t_c_designed) = match ctrl.observer().convergence_time() {
        Some(t) if !opts.full_state => (t, true),
        _ => (0.05 * horizon, false),
    };
    let bound = ctrl.observer().finite_time().map(|f| f.bound().clone());
    let gca_rm = oism_core::num::row_major(plant.gca());
    let gca_f = plant.gca().norm();
    let b_min = bound.as_ref().map_or(0.0, |b| match b {
        oism_core::Profile::Constant(c) => *c,
        oism_core::Profile::Exp { c0, c1, .. } => c0 + c1.min(0.0),
        oism_core::Profile::Table(t) => t.values.iter().copied().fold(f64::INFINITY, f64::min),
    });
    let prior_error = {
        let xt = opts.x_tilde0.clone().unwrap_or_else(|| vec![0.0; n]);
        oism_core::num::norm(
            &x0_true
                .iter()
                .zip(&xt)
                .map(|(a, b)| a - b)
                .collect::<Vec<_>>(),
        )
    };
    let mut max_err_b: Option<f64> = bound.as_ref().map(|_| 0.0);
    let mut min_margin = f64::INFINITY;
    let mut max_gamma = 0.0f64;
    let mut converged_error = 0.0f64;
    let mut initial_error = 0.0;
    let mut gerr = vec![0.0; m];
    let mut u = vec![0.0; m];
    let mut g = vec![0.0; m];
    let mut d = vec![0.0; n];
    let mut row = vec![0.0; m * (n + 1)];
    let mut u0x = vec![0.0; m];
    let mut ug = vec![0.0; m];

    // Recorded rows, reserved up front (no reallocation while the loop runs).
    let rows = steps / opts.record_every + 2;
    let mut tr = Trajectory {
        t: Vec::with_capacity(rows),
        x: Series::with_rows(n, rows),
        x_hat: Series::with_rows(n, rows),
        y: Series::with_rows(p, rows),
        u: Series::with_rows(m, rows),
        u0: Series::with_rows(m, rows),
        u1: Series::with_rows(m, rows),
        s: Series::with_rows(m, rows),
        u0_true: Series::with_rows(m, rows),
        gamma: Series::with_rows(m, rows),
        ..Default::default()
    };
    let mut sm = Summary {
        settle_time,
        settled_error_per_plant: vec![0.0; np],
        ..Default::default()
    };
    let mut running = vec![0.0; np];
    // ∫ u0'R u0 and ∫ u'R u (the effort), Σ |Δu1| (the chattering).
    let (mut effort_u0, mut effort_u, mut u1_tv) = (0.0, 0.0, 0.0);
    let mut u1_prev = vec![0.0; m];
    let limit = ctrl.config().divergence_limit;
    let mut err = vec![0.0; n];

    for j in 0..=steps {
        crate::interrupt::poll()?;
        let t = j as f64 * dt;
        if j == 0 {
            y.copy_from_slice(&y0);
        } else {
            sim.output(&mut y);
            add_noise(&mut y);
        }
        let x = sim.x();
        let xn_norm = oism_core::num::norm(x);
        if !(xn_norm.is_finite() && xn_norm <= limit) {
            let (pl, v) = plant.worst_block(x);
            tr.diverged = Some(Error::Divergence {
                t,
                step: j,
                plant: pl,
                quantity: "x".into(),
                value: v,
            });
            break;
        }
        let res = if opts.full_state {
            ctrl.step_full_state(&mut st, j, &y, x, &mut u)
        } else {
            ctrl.step(&mut st, j, &y, &mut u)
        };
        if let Err(e) = res {
            if matches!(e, Error::Divergence { .. }) {
                tr.diverged = Some(e);
                break;
            }
            return Err(e);
        }
        gamma.eval(t, x, &mut g)?;
        let record = j % opts.record_every == 0 || j == steps;
        let settled = t >= settle_time;
        if record || settled {
            ctrl.lq_control(t, x, &mut row, &mut u0x);
        }
        // Summary over every sample.
        sm.steps = j;
        sm.max_abs_s = sm.max_abs_s.max(oism_core::num::norm(st.s()));
        sm.max_beta_dt = sm.max_beta_dt.max(st.beta() * dt);
        sm.max_state = sm.max_state.max(xn_norm);
        for i in 0..n {
            err[i] = x[i] - st.x_hat()[i];
        }
        let en = oism_core::num::norm(&err);
        if j == 0 {
            initial_error = en;
        }
        if t >= t_c - 1e-9 * dt {
            converged_error = converged_error.max(en);
        }
        // b(t) ≥ min b: the table is read only when the sample could set a new maximum.
        if let (Some(b), Some(mb)) = (&bound, max_err_b.as_mut()) {
            if en.is_nan() || en > *mb * 2.0 * b_min {
                *mb = mb.max(en / (2.0 * b.eval(t)));
            }
        }
        let gn = oism_core::num::norm(&g);
        max_gamma = max_gamma.max(gn);
        // |GCA e| ≤ ‖GCA‖_F |e|: the product only when the sample could set a new minimum.
        let slack = st.beta() - gn;
        let lower = slack - gca_f * en;
        if lower.is_nan() || lower < min_margin {
            oism_core::num::mat_vec(&gca_rm, &err, &mut gerr);
            min_margin = min_margin.min(slack - oism_core::num::norm(&gerr));
        }
        if settled {
            sm.settled_error = sm.settled_error.max(en);
            let gap: f64 = st
                .u0()
                .iter()
                .zip(&u0x)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt();
            sm.settled_u0_gap = sm.settled_u0_gap.max(gap);
            for a in 0..np {
                sm.settled_error_per_plant[a] =
                    sm.settled_error_per_plant[a].max(oism_core::num::norm(&err[xo[a]..xo[a + 1]]));
            }
        }
        if let Some(w) = &opts.costs {
            let wx = if j == 0 || j == steps { 0.5 * dt } else { dt };
            let ucost = if j < steps {
                dt * quad(&w.r, st.u0())
            } else {
                0.0
            };
            effort_u0 += ucost;
            if j < steps {
                effort_u += dt * quad(&w.r, &u);
            }
            for a in 0..np {
                let xa = &x[xo[a]..xo[a + 1]];
                running[a] += wx * quad(&w.q[a], xa) + ucost;
                if j == steps {
                    running[a] = 0.5 * running[a] + 0.5 * quad(&w.g[a], xa);
                }
            }
        }
        if j > 0 {
            u1_tv += st
                .u1()
                .iter()
                .zip(&u1_prev)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt();
        }
        u1_prev.copy_from_slice(st.u1());
        if record {
            tr.t.push(t);
            tr.x.push(x);
            tr.x_hat.push(st.x_hat());
            tr.y.push(&y);
            tr.u.push(&u);
            tr.u0.push(st.u0());
            tr.u1.push(st.u1());
            tr.s.push(st.s());
            tr.u0_true.push(&u0x);
            tr.gamma.push(&g);
        }
        if j == steps {
            break;
        }
        // Advance the plants exactly over the sample (ZOH on u, γ, d).
        if d_varies {
            ctrl.config().d.eval_into(t, &mut d);
        }
        for i in 0..m {
            ug[i] = u[i] + g[i];
        }
        sim.advance(&ug, &d);
    }
    // Settling time from the recorded samples.
    let tol = opts.settle_tol.unwrap_or(0.05 * sm.max_state);
    sm.settle_tol = tol;
    let mut settled_from: Option<f64> = None;
    for i in 0..tr.t.len() {
        let e: f64 =
            tr.x.row(i)
                .iter()
                .zip(tr.x_hat.row(i))
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt();
        if e > tol {
            settled_from = None;
        } else if settled_from.is_none() {
            settled_from = Some(tr.t[i]);
        }
    }
    sm.settling_time = settled_from;
    if let (Some(w), None) = (&opts.costs, &tr.diverged) {
        let worst = running.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        sm.worst_cost = Some(worst);
        // A relative error needs a designed cost > 0 (x0 = 0 and d = 0 design costs of 0):
        // None otherwise, never ±∞ or NaN.
        if let Some(des) = &w.designed {
            let rel: Vec<f64> = running.iter().zip(des).map(|(a, b)| a / b - 1.0).collect();
            if des.iter().all(|b| *b > 0.0) && rel.iter().all(|r| r.is_finite()) {
                sm.cost_rel_error = Some(rel);
            }
        }
        if let Some(v) = w.designed_value {
            sm.worst_cost_rel_error = Some(worst / v - 1.0).filter(|r| v > 0.0 && r.is_finite());
        }
        let (e0, e) = (0.5 * effort_u0, 0.5 * effort_u);
        let applied: Vec<f64> = running.iter().map(|h| h - e0 + e).collect();
        sm.worst_applied_cost = Some(applied.iter().copied().fold(f64::NEG_INFINITY, f64::max));
        sm.applied_costs = Some(applied);
        sm.effort_u0 = Some(e0);
        sm.effort_u = Some(e);
        sm.costs = Some(running);
        sm.designed_costs = w.designed.clone();
        sm.designed_value = w.designed_value;
    }
    sm.u1_variation_rate = if sm.steps > 0 {
        u1_tv / (sm.steps as f64 * dt)
    } else {
        0.0
    };
    sm.t_c = t_c;
    sm.t_c_designed = t_c_designed;
    sm.converged_error = converged_error;
    sm.initial_error = initial_error;
    sm.prior_error = prior_error;
    sm.max_error_over_bound = max_err_b;
    sm.min_sliding_margin = min_margin;
    sm.max_gamma = max_gamma;
    sm.fallback_time = st.observer().fallback_sample().map(|k| k as f64 * dt);
    sm.checks = checks(ctrl, &sm, opts, x0_true, horizon, tr.diverged.is_some());
    tr.summary = sm;
    Ok(tr)
}

/// The run against the promise (see [`Summary::checks`]).
fn checks(
    ctrl: &Controller,
    sm: &Summary,
    opts: &SimOptions,
    x0: &[f64],
    horizon: f64,
    diverged: bool,
) -> Vec<Check> {
    let mut out = vec![];
    let check =
        |name: &str, passed: Option<bool>, value: f64, threshold: f64, detail: String| Check {
            name: name.into(),
            passed,
            value: value.is_finite().then_some(value),
            threshold: threshold.is_finite().then_some(threshold),
            detail,
        };
    if diverged {
        out.push(check(
            "diverged",
            Some(false),
            f64::NAN,
            0.0,
            "the loop diverged before the horizon".into(),
        ));
    }
    if opts.full_state {
        out.push(check(
            "estimate_converged",
            None,
            0.0,
            CONVERGED_TOL,
            "full-state run: no estimate".into(),
        ));
    } else {
        let rel = sm.converged_error / sm.max_state.max(f64::MIN_POSITIVE);
        out.push(check(
            "estimate_converged",
            Some(rel <= CONVERGED_TOL && !diverged),
            rel,
            CONVERGED_TOL,
            format!(
                "max|x − x̂| / max|x| over t >= t_c = {:.4} s ({})",
                sm.t_c,
                if sm.t_c_designed {
                    "designed"
                } else {
                    "no designed t_c: 0.05 T"
                }
            ),
        ));
    }
    if let Some(t) = sm.fallback_time {
        out.push(check(
            "estimate_consistent",
            Some(false),
            t,
            f64::NAN,
            format!("the finite-time estimates contradicted the data at t = {t:.4} s (model error or noise beyond the design): x̂ fell back to the prior x̃"),
        ));
    }
    // Output noise enters s = G y + σ directly: its own part, 6σ‖G‖√p̄, is allowed on top.
    let noise_s = 6.0
        * opts.noise
        * oism_core::num::norm(ctrl.plant().g().as_slice())
        * (ctrl.p() as f64).sqrt();
    let ratio = sm.max_abs_s / sm.max_beta_dt.max(f64::MIN_POSITIVE);
    let allowed = SLIDING_TOL + noise_s / sm.max_beta_dt.max(f64::MIN_POSITIVE);
    out.push(check(
        "sliding_kept",
        Some(ratio <= allowed && !diverged),
        ratio,
        allowed,
        format!(
            "max|s| / (max β·dt) over the run (min β − |γ| − |GCA(x − x̂)| = {:.3e}{})",
            sm.min_sliding_margin,
            if opts.noise > 0.0 {
                "; the output noise's own part of s allowed"
            } else {
                ""
            }
        ),
    ));
    let des_x0 = opts.promise.as_ref().and_then(|p| p.x0.as_ref());
    let design_horizon = ctrl.config().horizon;
    let same_x0 = des_x0.is_some_and(|d| {
        d.len() == x0.len()
            && d.iter()
                .zip(x0)
                .all(|(a, b)| (a - b).abs() <= 1e-12 * (1.0 + a.abs()))
    });
    match (sm.worst_cost, sm.designed_value) {
        (Some(w), Some(v))
            if v > 0.0 && same_x0 && (horizon - design_horizon).abs() <= 0.5 * ctrl.dt() =>
        {
            let rel = w / v - 1.0;
            out.push(check(
                "cost",
                Some(rel <= COST_TOL),
                rel,
                COST_TOL,
                format!("worst achieved cost {w:.6} against the designed V* = {v:.6}"),
            ));
        }
        _ => out.push(check(
            "cost",
            None,
            f64::NAN,
            COST_TOL,
            "not applicable: the design's cost is promised from its own x(0) over its horizon"
                .into(),
        )),
    }
    let promise = opts.promise.clone().unwrap_or_default();
    match promise.q {
        Some(q) => out.push(check(
            "gamma_within_q",
            Some(sm.max_gamma <= q * (1.0 + 1e-12)),
            sm.max_gamma,
            q,
            format!("max|γ(t)| against the q = {q} the gains were tuned for (A2)"),
        )),
        None => out.push(check(
            "gamma_within_q",
            None,
            sm.max_gamma,
            f64::NAN,
            "no q known".into(),
        )),
    }
    match promise.mu {
        Some(mu) => {
            let xo = ctrl.plant().x_offsets();
            let worst = (0..xo.len() - 1)
                .map(|a| oism_core::num::norm(&x0[xo[a]..xo[a + 1]]))
                .fold(0.0, f64::max);
            out.push(check(
                "x0_within_mu",
                Some(worst <= mu * (1.0 + 1e-12)),
                worst,
                mu,
                format!("max_a |x_a(0)| against μ = {mu} (A3)"),
            ))
        }
        None => out.push(check(
            "x0_within_mu",
            None,
            f64::NAN,
            f64::NAN,
            "no μ known".into(),
        )),
    }
    out.push(check(
        "horizon_within_design",
        Some(horizon <= design_horizon + 0.5 * ctrl.dt()),
        horizon,
        design_horizon,
        "T of the run against the design's horizon (the schedule is held beyond it)".into(),
    ));
    out
}
