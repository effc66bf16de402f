//! The controller as borrowed, `Copy` tables ([`Tables`]) and their one-time check.
use super::real::Real;
use super::StepError;

/// Rows of `width` numbers on the uniform grid `t0 + i·h`, `i = 0..rows`, interpolated linearly
/// (no slopes) or by cubic Hermite (slopes), clamped outside the grid. One row is a constant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableView<'a, T> {
    /// First grid time (s).
    pub t0: T,
    /// Grid step (s; ignored with one row).
    pub h: T,
    /// Number of rows (≥ 1).
    pub rows: usize,
    /// Numbers per row.
    pub width: usize,
    /// `rows × width`, row-major: row i is the value at `t0 + i·h`.
    pub values: &'a [T],
    /// d/dt of `values` at the nodes (1/s times their unit), the same layout; empty for
    /// linear interpolation.
    pub slopes: &'a [T],
}

/// A scalar gain of time (as [`crate::Profile`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ProfileView<'a, T> {
    /// The same value at every t.
    Constant(T),
    /// `c0 + c1·exp(−rate·t)` (rate in 1/s).
    Exp {
        /// Value as t → ∞.
        c0: T,
        /// Extra value at t = 0.
        c1: T,
        /// Decay rate (1/s).
        rate: T,
    },
    /// A one-column table.
    Table(TableView<'a, T>),
}

/// The law of u1 (as [`crate::Switching`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SwitchingLaw<T> {
    /// `u1 = −β unit(s)`.
    Unit,
    /// `u1 = −β s / max(|s|, φ)`, `φ = width·β(t)·dt`.
    BoundaryLayer {
        /// φ in units of β(t)·dt (≥ 0.5).
        width: T,
    },
}

/// The stacked plant's matrices the step needs (docs/method.md §1): `N` plants, `x_a` of
/// `n_a` states and `y_a` of `p_a` outputs; n̄ = Σ n_a, p̄ = Σ p_a. Every matrix row-major.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantTables<'a, T> {
    /// State offsets `0 = o_0 < o_1 < … < o_N = n̄` (N+1 entries): plant a owns `x[o_a..o_{a+1}]`.
    pub x_offsets: &'a [usize],
    /// Output offsets `0 < … < p̄` (N+1 entries): plant a owns `y[q_a..q_{a+1}]`.
    pub y_offsets: &'a [usize],
    /// `A_a` (n_a×n_a) of each plant, concatenated in plant order (Σ n_a² numbers).
    pub a_blocks: &'a [T],
    /// `C_a` (p_a×n_a) of each plant, concatenated in plant order (Σ p_a·n_a numbers).
    pub c_blocks: &'a [T],
    /// `B = [B_1; …; B_N]`, n̄×m.
    pub b: &'a [T],
    /// `G = (CB)⁺`, m×p̄.
    pub g: &'a [T],
    /// `G C`, m×n̄.
    pub gc: &'a [T],
    /// `G C A`, m×n̄.
    pub gca: &'a [T],
    /// `C B`, p̄×m.
    pub cb: &'a [T],
    /// `Ã B = (I − B G C) A B`, n̄×m.
    pub atb: &'a [T],
}

/// One window of the finite-time estimator (as [`crate::finite_time::Window`]); its blocks
/// `N_j` are in [`ObserverTables::window_blocks`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowTable<T> {
    /// K: the sample at which its estimate is ready.
    pub window: usize,
    /// Δ: samples between two points (K is a multiple, Δ ≥ 1).
    pub spacing: usize,
    /// S = K/Δ + 1, the number of points (and of blocks N_j).
    pub points: usize,
    /// Bound on the output residual `|e_y − C r̂|` while its estimate is in use (∞: unchecked).
    pub residual_tol: T,
    /// Designed bound on its estimate's error (∞: unchecked).
    pub error_bound: T,
}

/// The finite-time observer's data (docs/method.md §3.2): the exactly sampled Luenberger prior
/// and the windows' gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserverTables<'a, T> {
    /// Luenberger gain L, n̄×p̄.
    pub l_gain: &'a [T],
    /// `J`, n̄×m: the effect on z̃ of s moving linearly within a sample.
    pub hold: &'a [T],
    /// Taylor order q of the exact update `z̃ += dt ψ(Ã dt)(Ã z̃ + w)` (used when the dense
    /// matrices are empty; checked 1..=30 then).
    pub taylor: usize,
    /// `e^{Ã dt} − I`, n̄×n̄ (the increment: `z̃ += (e^{Ã dt} − I) z̃ + Γ w`, whose O(dt) entries
    /// keep their relative precision in f32) — or empty: then the update runs by Horner on the
    /// plant's blocks.
    pub e_delta: &'a [T],
    /// `Γ = ∫_0^dt e^{Ã s} ds` (s), n̄×n̄ — empty exactly when `e_delta` is.
    pub gamma: &'a [T],
    /// `Φ − I`, `Φ = e^{Ã dt} − Γ L C` (`r̂ += (Φ − I) r̂`), n̄×n̄ — empty exactly when
    /// `e_delta` is.
    pub phi_delta: &'a [T],
    /// The windows, lengthening strictly (at most 64).
    pub windows: &'a [WindowTable<T>],
    /// Every window's `N_j` (n̄×p̄ each), window by window, j = 0..S−1:
    /// Σ S_i·n̄·p̄ numbers.
    pub window_blocks: &'a [T],
    /// `b(t) ≥ |x − x̃(t)|`, the bound the estimate is clipped to (units of x).
    pub bound: ProfileView<'a, T>,
}

/// Everything the embedded step reads: a controller with the finite-time estimator (the
/// default of `oism_design::tune`) as borrowed data. `Copy`; build it by hand, from static
/// arrays printed by the exporter, or with `Controller::embedded` (feature `alloc`). Check it
/// once with [`Tables::validate`] ([`super::State::new`] does).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tables<'a, T> {
    /// n̄, the stacked state size.
    pub n: usize,
    /// m, the input size.
    pub m: usize,
    /// p̄, the stacked output size.
    pub p: usize,
    /// Sample time dt (s).
    pub dt: T,
    /// Horizon T of the design (s; the schedule is clamped beyond it).
    pub horizon: T,
    /// Gain schedule, width m(n̄+1): each row `K(t)` (m×n̄ row-major) then `k(t)` (m);
    /// `u0 = −(K x̂ + k)`.
    pub schedule: TableView<'a, T>,
    /// The stacked known input d(t), width n̄.
    pub d: TableView<'a, T>,
    /// OISM gain β(t) (units of u).
    pub beta: ProfileView<'a, T>,
    /// β(t) once the observer has fallen back to the prior (None: `beta`).
    pub beta_fallback: Option<ProfileView<'a, T>>,
    /// The law of u1.
    pub switching: SwitchingLaw<T>,
    /// Bound on |x̂|, |u|, |σ| above which the step reports divergence (> 0).
    pub divergence_limit: T,
    /// The stacked plant.
    pub plant: PlantTables<'a, T>,
    /// The finite-time observer.
    pub observer: ObserverTables<'a, T>,
}

/// Most windows (as `oism_core::finite_time::MAX_WINDOWS`).
pub const MAX_WINDOWS: usize = 64;
/// The largest Taylor order of the exact update (as `oism_core::finite_time::MAX_TAYLOR_ORDER`).
pub const MAX_TAYLOR_ORDER: usize = 30;

/// Scalars of caller storage for a loop of n̄ states, m inputs, p̄ outputs and `windows`
/// finite-time windows: `n̄·(12 + 2·windows) + 10·m + 3·p̄` (a `const fn`, to size a
/// `static`; the running sums' compensation terms are `n̄·(2 + windows)` of it).
pub const fn state_len(n: usize, m: usize, p: usize, windows: usize) -> usize {
    n * (12 + 2 * windows) + 10 * m + 3 * p
}

/// Cubic Hermite basis at `w ∈ [0, 1]` on a step `h` (as [`crate::schedule::hermite_weights`]).
#[inline]
pub(crate) fn hermite_weights<T: Real>(w: T, h: T) -> [T; 4] {
    let (two, three) = (T::from_f64(2.0), T::from_f64(3.0));
    let w2 = w * w;
    let w3 = w2 * w;
    [
        two * w3 - three * w2 + T::ONE,
        three * w2 - two * w3,
        (w3 - two * w2 + w) * h,
        (w3 - w2) * h,
    ]
}

/// Row i and weight w of `t` on the grid `t0 + k·h`, `k < rows` (clamped; needs two rows):
/// the value is `(1 − w)·row(i) + w·row(i+1)`. Shared by every table lookup (they agree bit
/// for bit).
#[inline(always)]
pub(crate) fn locate<T: Real>(t0: T, h: T, rows: usize, t: T) -> (usize, T) {
    // Indices below 2⁵³: through i64 and f64 the conversions are exact (one rounding to T, as
    // `from_usize`'s) and one instruction each.
    let index = |k: usize| T::from_f64(k as i64 as f64);
    let top = index(rows - 1);
    let mut s = (t - t0) / h;
    if s < T::ZERO {
        s = T::ZERO;
    }
    if s > top {
        s = top;
    }
    // 0 ≤ s ≤ top here (or NaN, 0 either way): the signed conversion is exact and cheaper.
    let i = (s.to_f64() as i64 as usize).min(rows - 2);
    (i, s - index(i))
}

/// A one-column table's value at [`locate`]'s `(i, w)`: cubic Hermite with slopes, else linear.
#[inline(always)]
pub(crate) fn interp1<T: Real>(values: &[T], slopes: &[T], h: T, i: usize, w: T) -> T {
    let (a, b) = (values[i], values[i + 1]);
    if !slopes.is_empty() {
        let c = hermite_weights(w, h);
        return c[0] * a + c[1] * b + c[2] * slopes[i] + c[3] * slopes[i + 1];
    }
    a + w * (b - a)
}

impl<'a, T: Real> TableView<'a, T> {
    /// Row `i`.
    #[inline]
    pub fn row(&self, i: usize) -> &'a [T] {
        &self.values[i * self.width..(i + 1) * self.width]
    }
    /// Slopes of row `i`.
    #[inline]
    pub fn slope_row(&self, i: usize) -> &'a [T] {
        &self.slopes[i * self.width..(i + 1) * self.width]
    }
    /// Whether it interpolates by cubic Hermite.
    #[inline]
    pub fn is_hermite(&self) -> bool {
        !self.slopes.is_empty()
    }
    /// Row i and weight w of `t` (clamped); needs two rows.
    #[inline]
    pub fn locate(&self, t: T) -> (usize, T) {
        locate(self.t0, self.h, self.rows, t)
    }
    /// The value at `t` into `out` (`width` long).
    #[inline]
    pub fn eval_into(&self, t: T, out: &mut [T]) {
        if self.rows == 1 {
            out.copy_from_slice(self.values);
            return;
        }
        let (i, w) = self.locate(t);
        let (a, b) = (self.row(i), self.row(i + 1));
        if self.is_hermite() {
            let c = hermite_weights(w, self.h);
            let (da, db) = (self.slope_row(i), self.slope_row(i + 1));
            for j in 0..self.width {
                out[j] = c[0] * a[j] + c[1] * b[j] + c[2] * da[j] + c[3] * db[j];
            }
            return;
        }
        for j in 0..self.width {
            out[j] = a[j] + w * (b[j] - a[j]);
        }
    }
    /// The value at `t` of a one-column table.
    #[inline]
    pub fn eval1(&self, t: T) -> T {
        if self.values.len() == 1 {
            return self.values[0];
        }
        let (i, w) = self.locate(t);
        interp1(self.values, self.slopes, self.h, i, w)
    }

    fn validate(&self, name: &'static str, width: usize) -> Result<(), StepError> {
        if self.width != width {
            return Err(StepError::Length {
                name,
                expected: width,
                got: self.width,
            });
        }
        if self.rows == 0 {
            return Err(StepError::Invalid {
                name,
                reason: "a table needs at least one row",
            });
        }
        expect_len(name, self.values.len(), self.rows * self.width)?;
        finite(name, self.values)?;
        if !self.slopes.is_empty() {
            expect_len(name, self.slopes.len(), self.values.len())?;
            finite(name, self.slopes)?;
        }
        if !self.t0.is_finite() {
            return Err(StepError::Invalid {
                name,
                reason: "t0 must be finite",
            });
        }
        if self.rows > 1 && !(self.h.is_finite() && self.h > T::ZERO) {
            return Err(StepError::Invalid {
                name,
                reason: "the grid step h must be finite and > 0",
            });
        }
        Ok(())
    }
}

impl<T: Real> ProfileView<'_, T> {
    /// Value at `t`.
    #[inline]
    pub fn eval(&self, t: T) -> T {
        match self {
            ProfileView::Constant(c) => *c,
            ProfileView::Exp { c0, c1, rate } => *c0 + *c1 * (-*rate * t).exp(),
            ProfileView::Table(tab) => tab.eval1(t),
        }
    }

    fn validate(&self, name: &'static str) -> Result<(), StepError> {
        let bad = |reason| Err(StepError::Invalid { name, reason });
        match self {
            ProfileView::Constant(c) => {
                if !(c.is_finite() && *c >= T::ZERO) {
                    return bad("a constant gain must be finite and >= 0");
                }
            }
            ProfileView::Exp { c0, c1, rate } => {
                if !(c0.is_finite() && c1.is_finite() && rate.is_finite()) {
                    return bad("c0, c1 and rate must be finite");
                }
                if *c0 < T::ZERO || *c0 + *c1 < T::ZERO || *rate < T::ZERO {
                    return bad("need c0 >= 0, c0 + c1 >= 0, rate >= 0");
                }
            }
            ProfileView::Table(tab) => {
                tab.validate(name, 1)?;
                if tab.values.iter().any(|v| *v < T::ZERO) {
                    return bad("table entries must be >= 0");
                }
            }
        }
        Ok(())
    }
}

fn expect_len(name: &'static str, got: usize, expected: usize) -> Result<(), StepError> {
    if got == expected {
        Ok(())
    } else {
        Err(StepError::Length {
            name,
            expected,
            got,
        })
    }
}

pub(crate) fn finite<T: Real>(name: &'static str, v: &[T]) -> Result<(), StepError> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(index) => Err(StepError::NotFinite {
            name,
            index,
            value: v[index].to_f64(),
        }),
    }
}

fn matrix<T: Real>(name: &'static str, v: &[T], rows: usize, cols: usize) -> Result<(), StepError> {
    expect_len(name, v.len(), rows * cols)?;
    finite(name, v)
}

/// Checks that `offsets` is `0 < … ` strictly increasing, ending at `end`.
fn offsets(name: &'static str, o: &[usize], end: usize) -> Result<(), StepError> {
    if o.len() < 2 || o[0] != 0 || o[o.len() - 1] != end || o.windows(2).any(|w| w[1] <= w[0]) {
        return Err(StepError::Invalid {
            name,
            reason: "offsets must increase strictly from 0 to the stacked size",
        });
    }
    Ok(())
}

impl<T: Real> Tables<'_, T> {
    /// Most windows (as `oism_core::finite_time::MAX_WINDOWS`).
    pub const MAX_WINDOWS: usize = 64;
    /// The largest Taylor order of the exact update (as `oism_core::finite_time::MAX_TAYLOR_ORDER`).
    pub const MAX_TAYLOR_ORDER: usize = 30;

    /// Scalars of caller storage the step needs ([`state_len`]).
    pub fn state_len(&self) -> usize {
        state_len(self.n, self.m, self.p, self.observer.windows.len())
    }

    /// Checks every length against n̄, m, p̄ and the windows, and every value's range, once:
    /// a [`super::State`] is only made for tables that pass, and the step then indexes no
    /// slice out of bounds.
    pub fn validate(&self) -> Result<(), StepError> {
        let (n, m, p) = (self.n, self.m, self.p);
        if n == 0 || m == 0 || p == 0 {
            return Err(StepError::Invalid {
                name: "n, m, p",
                reason: "sizes must be >= 1",
            });
        }
        if !(self.dt.is_finite() && self.dt > T::ZERO) {
            return Err(StepError::Invalid {
                name: "dt",
                reason: "the sample time must be finite and > 0",
            });
        }
        if !(self.horizon.is_finite() && self.horizon >= self.dt) {
            return Err(StepError::Invalid {
                name: "horizon",
                reason: "the horizon must be finite and >= dt",
            });
        }
        if self.divergence_limit.is_nan() || self.divergence_limit <= T::ZERO {
            return Err(StepError::Invalid {
                name: "divergence_limit",
                reason: "must be > 0",
            });
        }
        self.schedule.validate("schedule", m * (n + 1))?;
        self.d.validate("d", n)?;
        self.beta.validate("beta")?;
        if let Some(b) = &self.beta_fallback {
            b.validate("beta_fallback")?;
        }
        if let SwitchingLaw::BoundaryLayer { width } = self.switching {
            if !(width.is_finite() && width >= T::from_f64(0.5)) {
                return Err(StepError::Invalid {
                    name: "switching.width",
                    reason: "the boundary-layer width must be finite and >= 0.5",
                });
            }
        }
        let pl = &self.plant;
        offsets("plant.x_offsets", pl.x_offsets, n)?;
        offsets("plant.y_offsets", pl.y_offsets, p)?;
        expect_len("plant.y_offsets", pl.y_offsets.len(), pl.x_offsets.len())?;
        let (mut na2, mut pana) = (0, 0);
        for a in 0..pl.x_offsets.len() - 1 {
            let na = pl.x_offsets[a + 1] - pl.x_offsets[a];
            na2 += na * na;
            pana += (pl.y_offsets[a + 1] - pl.y_offsets[a]) * na;
        }
        matrix("plant.a_blocks", pl.a_blocks, na2, 1)?;
        matrix("plant.c_blocks", pl.c_blocks, pana, 1)?;
        matrix("plant.b", pl.b, n, m)?;
        matrix("plant.g", pl.g, m, p)?;
        matrix("plant.gc", pl.gc, m, n)?;
        matrix("plant.gca", pl.gca, m, n)?;
        matrix("plant.cb", pl.cb, p, m)?;
        matrix("plant.atb", pl.atb, n, m)?;
        let ob = &self.observer;
        matrix("observer.l_gain", ob.l_gain, n, p)?;
        matrix("observer.hold", ob.hold, n, m)?;
        if ob.e_delta.is_empty() {
            if !(ob.gamma.is_empty() && ob.phi_delta.is_empty()) {
                return Err(StepError::Invalid {
                    name: "observer.e_delta",
                    reason: "e_delta, gamma and phi_delta are all given or all empty",
                });
            }
            if ob.taylor == 0 || ob.taylor > MAX_TAYLOR_ORDER {
                return Err(StepError::Invalid {
                    name: "observer.taylor",
                    reason: "the Taylor order must be 1..=30",
                });
            }
        } else {
            matrix("observer.e_delta", ob.e_delta, n, n)?;
            matrix("observer.gamma", ob.gamma, n, n)?;
            matrix("observer.phi_delta", ob.phi_delta, n, n)?;
        }
        if ob.windows.len() > MAX_WINDOWS {
            return Err(StepError::Invalid {
                name: "observer.windows",
                reason: "at most 64 windows",
            });
        }
        let mut blocks = 0usize;
        for (i, w) in ob.windows.iter().enumerate() {
            let bad = |reason| {
                Err(StepError::Invalid {
                    name: "observer.windows",
                    reason,
                })
            };
            if w.spacing == 0 || w.window % w.spacing != 0 {
                return bad("a window's K must be a multiple of its spacing >= 1");
            }
            if w.points != w.window / w.spacing + 1 {
                return bad("a window's points must be K/spacing + 1");
            }
            if i > 0 && w.window <= ob.windows[i - 1].window {
                return bad("the windows must lengthen strictly");
            }
            if w.residual_tol.is_nan()
                || w.residual_tol <= T::ZERO
                || w.error_bound.is_nan()
                || w.error_bound <= T::ZERO
            {
                return bad("residual_tol and error_bound must be > 0 (∞: unchecked)");
            }
            blocks = blocks.saturating_add(w.points);
        }
        if ob.windows.last().is_some_and(|w| w.window == 0) {
            return Err(StepError::Invalid {
                name: "observer.windows",
                reason: "the last window needs at least one sample",
            });
        }
        matrix(
            "observer.window_blocks",
            ob.window_blocks,
            blocks.saturating_mul(n).saturating_mul(p),
            1,
        )?;
        ob.bound.validate("observer.bound")?;
        Ok(())
    }
}
