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
    /// The Hermite schedule interval by interval, four rows side by side (None: other tables).
    hermite: Option<HermiteIntervals>,
    /// β(t) and the finite-time observer's b(t) are tables on one grid: one lookup for both.
    shared_grid: bool,
}

/// A cubic Hermite gain schedule laid out for `lq_control`: for interval i and input r, the
/// n̄ + 1 entries of K's row r then k_r, each as `[a, b, a', b']` (rows i, i+1 and their
/// slopes), so the four dot products run one per lane over contiguous memory.
#[derive(Debug, Clone)]
struct HermiteIntervals {
    t0: f64,
    h: f64,
    rows: usize,
    n: usize,
    m: usize,
    data: Vec<[f64; 4]>,
    /// AVX2 when the CPU has it (runtime detection needs `std`).
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    simd: Option<pulp::x86::V3>,
}

/// The widest n̄ whose schedule gets [`HermiteIntervals`] (each table row is stored twice;
/// above this the lookup is a small part of the step).
const HERMITE_LANES_MAX: usize = 31;

impl HermiteIntervals {
    fn new(tab: &Table, n: usize, m: usize) -> Option<Self> {
        let rows = tab.rows();
        if !tab.is_hermite() || rows < 2 || n == 0 || n > HERMITE_LANES_MAX {
            return None;
        }
        let mut data = Vec::with_capacity((rows - 1) * m * (n + 1));
        for i0 in 0..rows - 1 {
            let (a, b) = (tab.row(i0), tab.row(i0 + 1));
            let (da, db) = (tab.slope_row(i0), tab.slope_row(i0 + 1));
            for r in 0..m {
                for j in (r * n..(r + 1) * n).chain([m * n + r]) {
                    data.push([a[j], b[j], da[j], db[j]]);
                }
            }
        }
        Some(HermiteIntervals {
            t0: tab.t0,
            h: tab.h,
            rows,
            n,
            m,
            data,
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            simd: pulp::x86::V3::try_new(),
        })
    }

    /// `out = −(K(t) x + k(t))`: [`Table::locate`]'s interval and weight, then per input
    /// `−(c0 (a·x + a_k) + c1 (b·x + b_k) + c2 (a'·x + a'_k) + c3 (b'·x + b'_k))`, each dot
    /// product exactly `num::dot` (the whole lookup compiled for AVX2 when the CPU has it).
    #[inline(always)]
    fn u0(&self, t: f64, x: &[f64], out: &mut [f64]) {
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        if let Some(s) = self.simd {
            return pulp::Simd::vectorize(
                s,
                v3::U0 {
                    s,
                    hi: self,
                    t,
                    x,
                    out,
                },
            );
        }
        let (blk, c) = self.lookup(t);
        hermite_u0(blk, &x[..self.n], c, &mut out[..self.m])
    }

    /// The interval's block and the Hermite weights at t.
    #[inline(always)]
    fn lookup(&self, t: f64) -> (&[[f64; 4]], [f64; 4]) {
        let (i0, w) = crate::embedded::tables::locate(self.t0, self.h, self.rows, t);
        let len = self.m * (self.n + 1);
        (
            &self.data[i0 * len..(i0 + 1) * len],
            crate::schedule::hermite_weights(w, self.h),
        )
    }
}

/// [`HermiteIntervals::u0`]'s sums, one lane of `[f64; 4]` per row.
#[inline(always)]
fn hermite_u0(blk: &[[f64; 4]], x: &[f64], c: [f64; 4], out: &mut [f64]) {
    #[inline(always)]
    fn fixed<const N: usize>(blk: &[[f64; 4]], x: &[f64], c: [f64; 4], out: &mut [f64]) {
        let x: &[f64; N] = x.try_into().expect("n̄");
        for (r, o) in out.iter_mut().enumerate() {
            let b = &blk[r * (N + 1)..(r + 1) * (N + 1)];
            let l = hermite_lanes::<N>(b[..N].try_into().expect("n̄"), &b[N], x);
            *o = -(c[0] * l[0] + c[1] * l[1] + c[2] * l[2] + c[3] * l[3]);
        }
    }
    num::fixed_len!(x.len(), fixed(blk, x, c, out));
    unreachable!("n̄ ≤ HERMITE_LANES_MAX")
}

/// [`hermite_u0`] in AVX2 vectors (the same lane-wise operations: plain multiplies and adds).
#[cfg(all(feature = "std", target_arch = "x86_64"))]
mod v3 {
    use pulp::{f64x4, x86::V3, Simd};

    pub(super) struct U0<'a> {
        pub s: V3,
        pub hi: &'a super::HermiteIntervals,
        pub t: f64,
        pub x: &'a [f64],
        pub out: &'a mut [f64],
    }

    impl pulp::WithSimd for U0<'_> {
        type Output = ();
        #[inline(always)]
        fn with_simd<S: Simd>(self, _: S) {
            let (blk, c) = self.hi.lookup(self.t);
            let (x, out) = (&self.x[..self.hi.n], &mut self.out[..self.hi.m]);
            u0(self.s, blk, x, c, out)
        }
    }

    #[inline(always)]
    pub(super) fn u0(s: V3, blk: &[[f64; 4]], x: &[f64], c: [f64; 4], out: &mut [f64]) {
        #[inline(always)]
        fn fixed<const N: usize>(s: V3, blk: &[[f64; 4]], x: &[f64], c: [f64; 4], out: &mut [f64]) {
            let x: &[f64; N] = x.try_into().expect("n̄");
            let rows = V3::as_simd_f64s(blk.as_flattened()).0;
            let cv: f64x4 = pulp::cast(c);
            let zero = s.splat_f64s(0.0);
            let mac = |t: f64x4, r: f64x4, xj: f64| s.add_f64s(t, s.mul_f64s(r, s.splat_f64s(xj)));
            for (r, o) in out.iter_mut().enumerate() {
                let b = &rows[r * (N + 1)..(r + 1) * (N + 1)];
                let mut t = zero;
                if N < 8 {
                    for j in 0..N {
                        t = mac(t, b[j], x[j]);
                    }
                } else {
                    let mut acc = [zero; 4];
                    for q in 0..N / 4 * 4 {
                        acc[q % 4] = mac(acc[q % 4], b[q], x[q]);
                    }
                    t = s.add_f64s(s.add_f64s(acc[0], acc[2]), s.add_f64s(acc[1], acc[3]));
                    for j in N / 4 * 4..N {
                        t = mac(t, b[j], x[j]);
                    }
                }
                let p = s.mul_f64s(cv, s.add_f64s(t, b[N]));
                *o = -(p.0 + p.1 + p.2 + p.3);
            }
        }
        crate::num::fixed_len!(x.len(), fixed(s, blk, x, c, out));
        unreachable!("n̄ ≤ HERMITE_LANES_MAX")
    }
}

/// `[r_0 · x, …, r_3 · x] + k` lane by lane, each lane exactly `num::dot(r_l, x) + k_l` (a
/// sum from 0 below 8 terms, else four partial sums combined as `(s0 + s2) + (s1 + s3)` and
/// the remainder added in order). Lane-wise adds and products: no fused multiply-add.
#[inline(always)]
fn hermite_lanes<const N: usize>(rows: &[[f64; 4]; N], k: &[f64; 4], x: &[f64; N]) -> [f64; 4] {
    #[inline(always)]
    fn mac(acc: &mut [f64; 4], r: &[f64; 4], x: f64) {
        for l in 0..4 {
            acc[l] += r[l] * x;
        }
    }
    let mut t = [0.0; 4];
    if N < 8 {
        for j in 0..N {
            mac(&mut t, &rows[j], x[j]);
        }
    } else {
        let mut s = [[0.0; 4]; 4];
        for q in 0..N / 4 * 4 {
            mac(&mut s[q % 4], &rows[q], x[q]);
        }
        for l in 0..4 {
            t[l] = (s[0][l] + s[2][l]) + (s[1][l] + s[3][l]);
        }
        for j in N / 4 * 4..N {
            mac(&mut t, &rows[j], x[j]);
        }
    }
    for l in 0..4 {
        t[l] += k[l];
    }
    t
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
        let hermite = HermiteIntervals::new(&config.schedule, n, m);
        let shared_grid = match (&config.beta, observer.finite_time().map(|f| f.bound())) {
            (Profile::Table(a), Some(Profile::Table(b))) => {
                let same = |x: f64, y: f64| x.to_bits() == y.to_bits();
                a.width == 1
                    && b.width == 1
                    && a.values.len() > 1
                    && a.values.len() == b.values.len()
                    && same(a.t0, b.t0)
                    && same(a.h, b.h)
            }
            _ => false,
        };
        Ok(Controller {
            config,
            plant,
            observer,
            gcd_const,
            hermite,
            shared_grid,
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
        let _ = row; // kept for the signature: the rows are read in place
        self.u0_into(t, x, out)
    }

    /// [`Self::lq_control`] forced inline (the step's: one call less).
    #[inline(always)]
    fn u0_into(&self, t: f64, x: &[f64], out: &mut [f64]) {
        if let Some(hi) = &self.hermite {
            return hi.u0(t, x, out);
        }
        let (n, m) = (self.n(), self.m());
        let tab = &self.config.schedule;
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

    /// The divergence check of one quantity (inline; the error built out of line).
    #[inline(always)]
    fn check(
        &self,
        t: f64,
        k: usize,
        quantity: &'static str,
        v: &DVector<f64>,
        per_plant: bool,
    ) -> Result<()> {
        let nrm = num::norm_small(v.as_slice());
        if nrm.is_finite() && nrm <= self.config.divergence_limit {
            return Ok(());
        }
        self.diverged(t, k, quantity, v, per_plant, nrm)
    }

    #[cold]
    #[inline(never)]
    fn diverged(
        &self,
        t: f64,
        k: usize,
        quantity: &'static str,
        v: &DVector<f64>,
        per_plant: bool,
        nrm: f64,
    ) -> Result<()> {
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

    /// `(β(t), b(t))` by one [`Table::eval1`] lookup on their common grid (each the number of
    /// its own `eval1`); None unless [`Self::shared_grid`].
    #[inline(always)]
    fn shared_lookup(&self, t: f64) -> Option<(f64, f64)> {
        if !self.shared_grid {
            return None;
        }
        let (Profile::Table(beta), Some(Profile::Table(b))) = (
            &self.config.beta,
            self.observer.finite_time().map(|f| f.bound()),
        ) else {
            return None;
        };
        use crate::embedded::tables::{interp1, locate};
        let (i, w) = locate(beta.t0, beta.h, beta.values.len(), t);
        Some((
            interp1(&beta.values, &beta.slopes, beta.h, i, w),
            interp1(&b.values, &b.slopes, b.h, i, w),
        ))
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
        let finite = num::all_finite_small(y);
        if !(finite && y.len() == self.p() && u_out.len() == self.m()) {
            self.load_y(st, y, u_out)?;
        }
        let (t, dt) = (num::index_f64(k) * self.config.dt, self.config.dt);
        let sc = self.config.observer.coordinates == Coordinates::SlidingCompensated;
        // β(t) and b(t) by one lookup when the observer's t is this sample's (its count is k).
        let shared = if st.obs.samples() == k {
            self.shared_lookup(t)
        } else {
            None
        };
        // s = G y + σ (does not depend on x̂).
        oism::sliding_variable(&self.plant, y, &st.sigma, &mut st.gy, &mut st.s);
        // Observer coordinates: y_o = y − C B s in sliding-compensated coordinates.
        if sc {
            self.plant
                .y_minus_cb(y, st.s.as_slice(), st.y_o.as_mut_slice());
            self.observer.sliding_input(&mut st.obs, st.s.as_slice());
        } else {
            num::copy_small(st.y_o.as_mut_slice(), y);
        }
        // 1. x̂.
        self.observer.estimate_with(
            &self.plant,
            &mut st.obs,
            &st.y_o,
            &mut st.x_hat,
            shared.map(|g| g.1),
        );
        if sc {
            self.plant.add_b(st.s.as_slice(), st.x_hat.as_mut_slice());
        }
        self.check(t, k, "x_hat", &st.x_hat, true)?;
        // 2.–3. u = u0 + u1.
        self.finish_control(st, t, k, shared.map(|g| g.0))?;
        // 4. Euler updates. F = B (u0 + G C A x̂) + d (+ Ã B s for the observer).
        self.drift(st, t, sc);
        oism::advance_sigma(&mut st.sigma, &st.gc_axd, &st.u0, dt);
        self.observer
            .advance(&self.plant, &mut st.obs, t, dt, &st.y_o, &st.f);
        self.check(t, k, "sigma", &st.sigma, false)?;
        num::copy_small(u_out, st.u.as_slice());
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
        let (t, dt) = (num::index_f64(k) * self.config.dt, self.config.dt);
        oism::sliding_variable(
            &self.plant,
            st.y.as_slice(),
            &st.sigma,
            &mut st.gy,
            &mut st.s,
        );
        st.x_hat.as_mut_slice().copy_from_slice(x);
        self.finish_control(st, t, k, None)?;
        self.drift(st, t, false);
        oism::advance_sigma(&mut st.sigma, &st.gc_axd, &st.u0, dt);
        self.check(t, k, "sigma", &st.sigma, false)?;
        u_out.copy_from_slice(st.u.as_slice());
        st.steps += 1;
        Ok(())
    }

    /// Steps 2–3; `beta`: β(t) when the caller has it (the same number).
    #[inline(always)]
    fn finish_control(&self, st: &mut State, t: f64, k: usize, beta: Option<f64>) -> Result<()> {
        self.u0_into(t, st.x_hat.as_slice(), st.u0.as_mut_slice());
        st.beta = match &self.config.beta_fallback {
            Some(b) if st.obs.fallback() => b.eval(t),
            _ => match beta {
                Some(b) => b,
                None => self.config.beta.eval(t),
            },
        };
        oism::u1_law(
            &self.config.switching,
            st.beta,
            self.config.dt,
            &st.s,
            &mut st.u1,
        );
        num::map2_small(
            st.u.as_mut_slice(),
            st.u0.as_slice(),
            st.u1.as_slice(),
            |a, b| a + b,
        );
        self.check(t, k, "u", &st.u, false)
    }

    /// `st.f = F = B (u0 + G C A x̂) + d` (plus `Ã B s` with `sliding`, the sliding-compensated
    /// observer's drift) and `st.gc_axd = G C (A x̂ + d)`.
    #[inline(always)]
    fn drift(&self, st: &mut State, t: f64, sliding: bool) {
        let m = self.m();
        self.plant
            .gca_into(st.x_hat.as_slice(), st.gcax.as_mut_slice());
        let d: &[f64] = match &self.gcd_const {
            // Constant d: G C d once, d itself from the table.
            Some(gcd) => {
                num::copy_small(st.gc_axd.as_mut_slice(), gcd);
                &self.config.d.values
            }
            None => {
                self.config.d.eval_into(t, st.d.as_mut_slice());
                self.plant
                    .gc_into(st.d.as_slice(), st.gc_axd.as_mut_slice());
                st.d.as_slice()
            }
        };
        if m == 1 {
            // (No loop for one input.)
            st.gc_axd[0] += st.gcax[0];
            st.gcax[0] += st.u0[0];
        } else {
            for i in 0..m {
                st.gc_axd[i] += st.gcax[i];
                st.gcax[i] += st.u0[i];
            }
        }
        let (g, f) = (st.gcax.as_slice(), st.f.as_mut_slice());
        if sliding {
            self.plant.drift_into(d, g, st.s.as_slice(), f);
        } else {
            self.plant.base_plus_b(d, g, f);
        }
    }

    /// [`Controller::lq_control`] row by row of a row-major buffer (a recording: u0 at the
    /// true state after the rows are written): in each `stride`-number row of `rows`,
    /// `row[out_at..out_at + m] = −(K(t) x + k(t))` with t at `t_at` and x (n̄) at `x_at`,
    /// both before `out_at`. Bit for bit `lq_control` per row, the AVX2 dispatch once for all
    /// rows. Allocation-free.
    pub fn lq_control_rows(
        &self,
        rows: &mut [f64],
        stride: usize,
        t_at: usize,
        x_at: usize,
        out_at: usize,
    ) {
        let (n, m) = (self.n(), self.m());
        assert!(t_at < out_at && x_at + n <= out_at && out_at + m <= stride);
        if let Some(hi) = &self.hermite {
            return hi.u0_rows(rows, stride, [t_at, x_at, out_at]);
        }
        for r in rows.chunks_exact_mut(stride) {
            let (a, b) = r.split_at_mut(out_at);
            self.lq_control(a[t_at], &a[x_at..x_at + n], &mut [], &mut b[..m]);
        }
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

impl HermiteIntervals {
    /// [`HermiteIntervals::u0`] row by row ([`Controller::lq_control_rows`]; `at`: where t,
    /// x and the output are in a row): the same lookup and sums per row, the AVX2 dispatch
    /// once.
    fn u0_rows(&self, rows: &mut [f64], stride: usize, at: [usize; 3]) {
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        if let Some(s) = self.simd {
            struct Rows<'a> {
                s: pulp::x86::V3,
                hi: &'a HermiteIntervals,
                rows: &'a mut [f64],
                stride: usize,
                at: [usize; 3],
            }
            impl pulp::WithSimd for Rows<'_> {
                type Output = ();
                #[inline(always)]
                fn with_simd<S: pulp::Simd>(self, _: S) {
                    let ([t_at, x_at, out_at], n, m) = (self.at, self.hi.n, self.hi.m);
                    for r in self.rows.chunks_exact_mut(self.stride) {
                        let (a, b) = r.split_at_mut(out_at);
                        let (blk, c) = self.hi.lookup(a[t_at]);
                        v3::u0(self.s, blk, &a[x_at..x_at + n], c, &mut b[..m]);
                    }
                }
            }
            let r = Rows {
                s,
                hi: self,
                rows,
                stride,
                at,
            };
            return pulp::Simd::vectorize(s, r);
        }
        let [t_at, x_at, out_at] = at;
        for r in rows.chunks_exact_mut(stride) {
            let (a, b) = r.split_at_mut(out_at);
            let (blk, c) = self.lookup(a[t_at]);
            hermite_u0(blk, &a[x_at..x_at + self.n], c, &mut b[..self.m]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The four rows' dot products by `num::dot4`, as `lq_control` reads a Hermite table
    /// without the interval layout.
    fn reference(tab: &Table, n: usize, m: usize, t: f64, x: &[f64]) -> Vec<f64> {
        let (i0, w) = tab.locate(t);
        let c = crate::schedule::hermite_weights(w, tab.h);
        let (a, b) = (tab.row(i0), tab.row(i0 + 1));
        let (da, db) = (tab.slope_row(i0), tab.slope_row(i0 + 1));
        (0..m)
            .map(|i| {
                let (j0, j1, k) = (i * n, (i + 1) * n, m * n + i);
                let d = num::dot4([&a[j0..j1], &b[j0..j1], &da[j0..j1], &db[j0..j1]], x);
                let (la, lb) = (d[0] + a[k], d[1] + b[k]);
                let (lda, ldb) = (d[2] + da[k], d[3] + db[k]);
                -(c[0] * la + c[1] * lb + c[2] * lda + c[3] * ldb)
            })
            .collect()
    }

    /// The interval layout (scalar lanes and AVX2) gives `num::dot4`'s numbers bit for bit,
    /// at every n̄ it takes, inside and outside the grid and at its nodes.
    #[test]
    fn hermite_intervals_are_dot4_bit_for_bit() {
        let mut s = 0x9e3779b97f4a7c15u64;
        let mut f = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        for n in 1..=HERMITE_LANES_MAX {
            for m in 1..=3 {
                let (rows, width) = (7, m * (n + 1));
                let v: Vec<f64> = (0..rows * width).map(|_| 10.0 * f()).collect();
                let sl: Vec<f64> = (0..rows * width).map(|_| f()).collect();
                let tab = Table::new(0.5, 0.25, width, v)
                    .unwrap()
                    .with_slopes(sl)
                    .unwrap();
                let hi = HermiteIntervals::new(&tab, n, m).expect("layout");
                for t in [0.0, 0.5, 0.61, 0.75, 1.3, 1.999, 2.0, 3.7] {
                    let x: Vec<f64> = (0..n).map(|_| 3.0 * f()).collect();
                    let want = reference(&tab, n, m, t, &x);
                    let mut got = vec![0.0; m];
                    hi.u0(t, &x, &mut got);
                    let (blk, c) = hi.lookup(t);
                    let mut lanes = vec![0.0; m];
                    hermite_u0(blk, &x, c, &mut lanes);
                    for i in 0..m {
                        assert_eq!(got[i].to_bits(), want[i].to_bits(), "n̄ {n} m {m} t {t}");
                        assert_eq!(lanes[i].to_bits(), want[i].to_bits(), "n̄ {n} m {m} t {t}");
                    }
                }
            }
        }
        let one = Table::new(0.0, 1.0, 4, vec![1.0; 8]).unwrap();
        assert!(
            HermiteIntervals::new(&one, 3, 1).is_none(),
            "linear: no layout"
        );
    }
}
