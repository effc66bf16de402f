//! The firmware loop: a controller as borrowed tables, its state in caller storage, a step
//! that neither allocates nor panics on bad input, generic over the scalar (f32 or f64).
//!
//! - [`Tables`]: every number the step reads, as `&'a [T]` slices (row-major matrices) and
//!   scalars; `Copy`. From `static` arrays (the exporter prints them), by hand, or with
//!   `Controller::embedded::<T>()` → [`OwnedTables`] (feature `alloc`).
//!   [`Tables::validate`] checks it once.
//! - [`State`]: σ, the observer's prior and estimate, the last outputs and the work space in
//!   one caller-provided `&mut [T]` of [`Tables::state_len`] = [`state_len`]`(n̄, m, p̄, windows)`
//!   = `n̄·(12 + 2·windows) + 10·m + 3·p̄` scalars, plus a few counters.
//! - [`Tables::step`]: one sample — reads `y(k·dt)` (p̄), writes `u` (m) to hold over
//!   `[k·dt, (k+1)·dt)`. Errors are a small `Copy` [`StepError`] (no strings, no allocation).
//!
//! **Scope.** The embedded loop runs the default controller of `oism_design::tune`: the
//! finite-time estimator (`Injection::FiniteTime`, which implies sliding-compensated
//! coordinates), either [`crate::Switching`] law, every [`crate::Profile`] kind for β,
//! β_fallback and the estimator's bound b(t), a linear or cubic-Hermite schedule, a constant or
//! tabulated d. The other estimators (unit-vector hierarchy, super-twisting, differentiator)
//! are not supported: `Controller::embedded` refuses them with a named error. In f64 the step
//! computes what `Controller::step` computes for such a controller, operation for operation
//! (the same kernels' summation order), including the fall-back to the prior x̃ with
//! β_fallback and the divergence checks on x̂, u and σ; the only difference is the SIMD
//! (fused multiply-add) dot products `Controller` uses with `std` for products of 32 rows or
//! more, which change the last bits there.
//!
//! **f32.** The increments of the exact update are stored as such (`e^{Ã dt} − I`, `Φ − I`) and
//! the running sums of z̃, r̂ and the windows carry Kahan compensation terms, so that 24 bits
//! keep the O(dt) motion of an O(1) state. What remains is the rounding of y and of `e_y`
//! (~1e-7), which the windows' gains amplify: design an f32 controller's windows for output
//! noise of at least 1e-6 (`ControllerSpec::noise` in oism-design), or their run-time checks
//! trip on it and the observer falls back to the prior; with l = 4 (Ψ conditioned near 1e-10)
//! f32 cannot resolve the state at all. Measured in BENCHMARKS.md, "f32 against f64". In f32
//! `t = k·dt` is exact in k only up to k = 2²⁴ (the schedule, d and the profiles then see t
//! rounded to a few samples; they are clamped beyond the horizon anyway).
//!
//! One step at sample k (`t = k·dt`; as docs/method.md §5):
//! 1. `s = G y + σ`; `y_o = y − C B s`; `x̃ += J (s − s_prev)`;
//! 2. `e_y = y_o − C x̃`; the windows' sums `Σ N_j e_y(k_j)`, a completed window's estimate
//!    checked against the running one, the output residual checked; `x̂ = x̃ + clip(r̂, b(t)) +
//!    B s` (x̂ = x̃ + B s after a fall-back);
//! 3. `u0 = −(K(t) x̂ + k(t))`, `u1 = −β(t) unit(s)` (or the boundary layer), `u = u0 + u1`;
//! 4. `σ += dt·(−G C (A x̂ + d) − u0)`; `z̃ += (e^{Ã dt} − I) z̃ + Γ w`, `w = B(u0 + G C A x̂)
//!    + d + Ã B s + L e_y`; `r̂ += (Φ − I) r̂` (increments, so that f32 keeps the O(dt) motion).
//!
//! x̂ is checked after 2, u after 3 and σ after 4 (NaN/Inf or a norm above the limit:
//! [`StepError::Divergence`]).
pub(crate) mod real;
pub(crate) mod tables;

#[cfg(feature = "alloc")]
mod owned;

use core::fmt;
pub use real::Real;
use real::{add1, add_into, apply_acc, dot, mat_vec, mat_vec_acc, norm, unit_into};
pub use tables::{
    state_len, ObserverTables, PlantTables, ProfileView, SwitchingLaw, TableView, Tables,
    WindowTable, MAX_TAYLOR_ORDER, MAX_WINDOWS,
};

#[cfg(feature = "alloc")]
pub use owned::{OwnedProfile, OwnedTable, OwnedTables};

/// What can go wrong in the embedded loop: `Copy`, no strings (names are `&'static str`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepError {
    /// A slice has the wrong length (`y`, `u_out`, `y0`, `x_tilde0`, `state`, or a table field).
    Length {
        /// The argument or table field.
        name: &'static str,
        /// The length it needs (for `state`: at least this).
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// An entry is NaN or ±∞.
    NotFinite {
        /// The argument or table field.
        name: &'static str,
        /// The first bad entry.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A table field is out of range.
    Invalid {
        /// The table field.
        name: &'static str,
        /// The rule it breaks.
        reason: &'static str,
    },
    /// The loop diverged: a NaN/Inf or a norm above the tables' `divergence_limit`.
    Divergence {
        /// Sample index k.
        step: usize,
        /// Its time k·dt (s).
        t: f64,
        /// `"x_hat"`, `"u"` or `"sigma"`.
        quantity: &'static str,
        /// For x̂: the plant whose block is worst.
        plant: Option<usize>,
        /// The norm (may be NaN or ∞).
        value: f64,
    },
}

impl fmt::Display for StepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StepError::Length {
                name,
                expected,
                got,
            } => write!(f, "`{name}` has length {got}, expected {expected}"),
            StepError::NotFinite { name, index, value } => {
                write!(f, "`{name}`: entry {index} is {value} (must be finite)")
            }
            StepError::Invalid { name, reason } => write!(f, "`{name}`: {reason}"),
            StepError::Divergence {
                step,
                t,
                quantity,
                plant,
                value,
            } => match plant {
                Some(a) => write!(
                    f,
                    "the loop diverged at t = {t} (step {step}): |{quantity}| of plant {a} = {value}"
                ),
                None => write!(
                    f,
                    "the loop diverged at t = {t} (step {step}): |{quantity}| = {value}"
                ),
            },
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for StepError {}

#[cfg(feature = "alloc")]
impl From<StepError> for crate::Error {
    fn from(e: StepError) -> Self {
        use alloc::format;
        match e {
            StepError::Length {
                name,
                expected,
                got,
            } => crate::Error::shape(name, format!("({expected},)"), format!("({got},)")),
            StepError::NotFinite { name, index, value } => {
                crate::Error::value(name, format!("entry {index} is {value} (must be finite)"))
            }
            StepError::Invalid { name, reason } => crate::Error::value(name, reason),
            StepError::Divergence {
                step,
                t,
                quantity,
                plant,
                value,
            } => crate::Error::Divergence {
                t,
                step,
                plant: plant.unwrap_or(usize::MAX),
                quantity: quantity.into(),
                value,
            },
        }
    }
}

/// The loop's state over caller storage: the scalars in one `&'s mut [T]` of at least
/// [`Tables::state_len`] entries, and the estimator's counters.
///
/// Made by [`State::new`] for one [`Tables`]; stepping it with tables of other sizes is
/// refused ([`StepError::Length`] for `state`).
#[derive(Debug)]
pub struct State<'s, T> {
    buf: &'s mut [T],
    dims: Dims,
    c: Counters<T>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Dims {
    n: usize,
    m: usize,
    p: usize,
    windows: usize,
}

/// The integer part of the state.
#[derive(Debug, Clone, Copy)]
struct Counters<T> {
    /// Steps taken.
    steps: usize,
    /// The observer's samples advanced (its clock for b(t)).
    obs_k: usize,
    /// The window whose estimate is in use (None: x̂ is the prior).
    window: Option<usize>,
    /// The sample at which the estimates contradicted the data.
    fallback_at: Option<usize>,
    /// The last window's point index and the samples since it.
    point: usize,
    sub: usize,
    /// The last sample accumulated was one of the last window's points.
    at_point: bool,
    /// β(t) of the last step.
    beta: T,
}

/// The state buffer, split, in this order. Persistent: σ, s_prev, z̃, r̂, the windows' sums,
/// their compensation terms; the last step's outputs: s, u0, u1, u, x̂; then the work space of one step.
struct Split<'b, T> {
    sigma: &'b mut [T],
    s_prev: &'b mut [T],
    x_tilde: &'b mut [T],
    rhat: &'b mut [T],
    acc: &'b mut [T],
    /// Compensation terms of z̃, r̂ and the windows' sums (zero in f64).
    cx: &'b mut [T],
    cr: &'b mut [T],
    cacc: &'b mut [T],
    s: &'b mut [T],
    u0: &'b mut [T],
    u1: &'b mut [T],
    u: &'b mut [T],
    x_hat: &'b mut [T],
    y_o: &'b mut [T],
    ey: &'b mut [T],
    c_rhat: &'b mut [T],
    d: &'b mut [T],
    f: &'b mut [T],
    w: &'b mut [T],
    new: &'b mut [T],
    v: &'b mut [T],
    zacc: &'b mut [T],
    prod: &'b mut [T],
    gcax: &'b mut [T],
    gc_axd: &'b mut [T],
    ds: &'b mut [T],
    ms: &'b mut [T],
}

/// Where the outputs s, u0, u1, u, x̂ start in the buffer.
const fn outputs_at(d: Dims) -> usize {
    2 * d.m + 4 * d.n + 2 * d.n * d.windows
}

fn take<'b, T>(rest: &mut &'b mut [T], len: usize) -> &'b mut [T] {
    let (a, b) = core::mem::take(rest).split_at_mut(len);
    *rest = b;
    a
}

fn split<T>(buf: &mut [T], d: Dims) -> Split<'_, T> {
    let Dims { n, m, p, windows } = d;
    let mut r = buf;
    Split {
        sigma: take(&mut r, m),
        s_prev: take(&mut r, m),
        x_tilde: take(&mut r, n),
        rhat: take(&mut r, n),
        acc: take(&mut r, n * windows),
        cx: take(&mut r, n),
        cr: take(&mut r, n),
        cacc: take(&mut r, n * windows),
        s: take(&mut r, m),
        u0: take(&mut r, m),
        u1: take(&mut r, m),
        u: take(&mut r, m),
        x_hat: take(&mut r, n),
        y_o: take(&mut r, p),
        ey: take(&mut r, p),
        c_rhat: take(&mut r, p),
        d: take(&mut r, n),
        f: take(&mut r, n),
        w: take(&mut r, n),
        new: take(&mut r, n),
        v: take(&mut r, n),
        zacc: take(&mut r, n),
        prod: take(&mut r, n),
        gcax: take(&mut r, m),
        gc_axd: take(&mut r, m),
        ds: take(&mut r, m),
        ms: take(&mut r, m),
    }
}

impl<T: Copy> State<'_, T> {
    fn part(&self, at: usize, len: usize) -> &[T] {
        &self.buf[at..at + len]
    }
    /// s of the last step (m).
    pub fn s(&self) -> &[T] {
        self.part(outputs_at(self.dims), self.dims.m)
    }
    /// u0 of the last step (m).
    pub fn u0(&self) -> &[T] {
        self.part(outputs_at(self.dims) + self.dims.m, self.dims.m)
    }
    /// u1 of the last step (m).
    pub fn u1(&self) -> &[T] {
        self.part(outputs_at(self.dims) + 2 * self.dims.m, self.dims.m)
    }
    /// u = u0 + u1 of the last step (m).
    pub fn u(&self) -> &[T] {
        self.part(outputs_at(self.dims) + 3 * self.dims.m, self.dims.m)
    }
    /// x̂ of the last step (n̄; the initial estimate before the first).
    pub fn x_hat(&self) -> &[T] {
        self.part(outputs_at(self.dims) + 4 * self.dims.m, self.dims.n)
    }
    /// σ after the last step's update (m).
    pub fn sigma(&self) -> &[T] {
        self.part(0, self.dims.m)
    }
    /// The prior z̃ (sliding-compensated coordinates, n̄).
    pub fn x_tilde(&self) -> &[T] {
        self.part(2 * self.dims.m, self.dims.n)
    }
    /// Steps taken.
    pub fn steps(&self) -> usize {
        self.c.steps
    }
    /// β(t) of the last step (0 before the first).
    pub fn beta(&self) -> T {
        self.c.beta
    }
    /// The window whose estimate is in use (None: x̂ is the prior).
    pub fn estimate_window(&self) -> Option<usize> {
        self.c.window
    }
    /// True once the observer has fallen back to the prior (β_fallback applies).
    pub fn fallback(&self) -> bool {
        self.c.fallback_at.is_some()
    }
    /// The sample at which the observer fell back to the prior, if it did.
    pub fn fallback_sample(&self) -> Option<usize> {
        self.c.fallback_at
    }
}

impl<'s, T: Real> State<'s, T> {
    /// The initial state over `buf` (at least [`Tables::state_len`] scalars; zeroed here) for a
    /// first output `y0` (p̄) and an estimate `x_tilde0` of x(0) (n̄; None = zero):
    /// `σ(0) = −G y0` (so `s(0) = 0` exactly), z̃(0) = x̂(0) = x̃(0). Validates the tables.
    pub fn new(
        tables: &Tables<'_, T>,
        buf: &'s mut [T],
        y0: &[T],
        x_tilde0: Option<&[T]>,
    ) -> Result<Self, StepError> {
        tables.validate()?;
        let need = tables.state_len();
        if buf.len() < need {
            return Err(StepError::Length {
                name: "state",
                expected: need,
                got: buf.len(),
            });
        }
        let (n, m, p) = (tables.n, tables.m, tables.p);
        if y0.len() != p {
            return Err(StepError::Length {
                name: "y0",
                expected: p,
                got: y0.len(),
            });
        }
        tables::finite("y0", y0)?;
        if let Some(x) = x_tilde0 {
            if x.len() != n {
                return Err(StepError::Length {
                    name: "x_tilde0",
                    expected: n,
                    got: x.len(),
                });
            }
            tables::finite("x_tilde0", x)?;
        }
        let buf = &mut buf[..need];
        buf.iter_mut().for_each(|v| *v = T::ZERO);
        let dims = Dims {
            n,
            m,
            p,
            windows: tables.observer.windows.len(),
        };
        let b = split(&mut *buf, dims);
        // σ(0) = −G y0, with the kernel of s (so s(0) = 0 exactly).
        mat_vec(tables.plant.g, y0, b.ms);
        for (s, g) in b.sigma.iter_mut().zip(b.ms.iter()) {
            *s = -*g;
        }
        b.ms.iter_mut().for_each(|v| *v = T::ZERO);
        if let Some(x) = x_tilde0 {
            b.x_tilde.copy_from_slice(x);
            b.x_hat.copy_from_slice(x);
        }
        Ok(State {
            buf,
            dims,
            c: Counters {
                steps: 0,
                obs_k: 0,
                window: None,
                fallback_at: None,
                point: 0,
                sub: 0,
                at_point: false,
                beta: T::ZERO,
            },
        })
    }
}

/// `a += N e_y` into a window's running sum (compensated in f32: through `tmp`).
#[inline]
fn sum_block<T: Real>(block: &[T], ey: &[T], a: &mut [T], ca: &mut [T], tmp: &mut [T]) {
    if T::COMPENSATED {
        tmp.iter_mut().for_each(|v| *v = T::ZERO);
        mat_vec_acc(T::ONE, block, ey, tmp);
        add_into(a, ca, tmp);
    } else {
        mat_vec_acc(T::ONE, block, ey, a);
    }
}

/// A window's estimate from its running sum and compensation.
#[inline]
fn finish<T: Real>(a: &[T], ca: &[T], out: &mut [T]) {
    if T::COMPENSATED {
        for ((o, x), c) in out.iter_mut().zip(a).zip(ca) {
            *o = *x - *c;
        }
    } else {
        out.copy_from_slice(a);
    }
}

impl<T: Real> Tables<'_, T> {
    /// `out = A x` block by block.
    #[inline]
    fn a_into(&self, x: &[T], out: &mut [T]) {
        let pl = &self.plant;
        let mut at = 0;
        for a in 0..pl.x_offsets.len() - 1 {
            let (o, e) = (pl.x_offsets[a], pl.x_offsets[a + 1]);
            let na = e - o;
            mat_vec(&pl.a_blocks[at..at + na * na], &x[o..e], &mut out[o..e]);
            at += na * na;
        }
    }
    /// `out = C x` block by block.
    #[inline]
    fn c_into(&self, x: &[T], out: &mut [T]) {
        let pl = &self.plant;
        let mut at = 0;
        for a in 0..pl.x_offsets.len() - 1 {
            let (o, e) = (pl.x_offsets[a], pl.x_offsets[a + 1]);
            let (yo, ye) = (pl.y_offsets[a], pl.y_offsets[a + 1]);
            let len = (ye - yo) * (e - o);
            mat_vec(&pl.c_blocks[at..at + len], &x[o..e], &mut out[yo..ye]);
            at += len;
        }
    }
    /// `out = Ã x = A x − B (G C (A x))`; `ms`: m.
    #[inline]
    fn a_tilde_into(&self, x: &[T], out: &mut [T], ms: &mut [T]) {
        self.a_into(x, out);
        mat_vec(self.plant.gc, out, ms);
        apply_acc(-T::ONE, self.plant.b, ms, out);
    }
    /// `x ← e^{Ã dt} x + Γ w` by Horner on the blocks (as the allocating loop's
    /// `zoh_advance`): `x += dt ψ(Ã dt)(Ã x + w)`.
    fn zoh_advance(
        &self,
        x: &mut [T],
        cx: &mut [T],
        w: &[T],
        v: &mut [T],
        acc: &mut [T],
        prod: &mut [T],
        ms: &mut [T],
    ) {
        let dt = self.dt;
        self.a_tilde_into(x, v, ms);
        for (vi, wi) in v.iter_mut().zip(w) {
            *vi += *wi;
        }
        acc.copy_from_slice(v);
        for j in (1..=self.observer.taylor).rev() {
            let c = dt / T::from_usize(j + 1);
            self.a_tilde_into(acc, prod, ms);
            for ((a, vi), pr) in acc.iter_mut().zip(v.iter()).zip(prod.iter()) {
                *a = *vi + c * *pr;
            }
        }
        for ((xi, ci), a) in x.iter_mut().zip(cx.iter_mut()).zip(acc.iter()) {
            add1(xi, ci, dt * *a);
        }
    }

    /// `out = −(K(t) x + k(t))`, interpolated in the schedule.
    #[inline]
    fn lq_control(&self, t: T, x: &[T], out: &mut [T]) {
        let (n, m) = (self.n, self.m);
        let tab = &self.schedule;
        let x = &x[..n];
        if tab.rows == 1 {
            let r = tab.row(0);
            for i in 0..m {
                out[i] = -(dot(&r[i * n..(i + 1) * n], x) + r[m * n + i]);
            }
            return;
        }
        let (i0, w) = tab.locate(t);
        let (a, b) = (tab.row(i0), tab.row(i0 + 1));
        if tab.is_hermite() {
            let c = tables::hermite_weights(w, tab.h);
            let (da, db) = (tab.slope_row(i0), tab.slope_row(i0 + 1));
            let lin = |r: &[T], i: usize| dot(&r[i * n..(i + 1) * n], x) + r[m * n + i];
            for i in 0..m {
                out[i] =
                    -(c[0] * lin(a, i) + c[1] * lin(b, i) + c[2] * lin(da, i) + c[3] * lin(db, i));
            }
            return;
        }
        for i in 0..m {
            let ua = dot(&a[i * n..(i + 1) * n], x) + a[m * n + i];
            let ub = dot(&b[i * n..(i + 1) * n], x) + b[m * n + i];
            out[i] = -(ua + w * (ub - ua));
        }
    }

    /// The divergence check of one quantity.
    #[inline]
    fn check(
        &self,
        k: usize,
        t: T,
        quantity: &'static str,
        v: &[T],
        per_plant: bool,
    ) -> Result<(), StepError> {
        let nrm = norm(v);
        if nrm.is_finite() && nrm <= self.divergence_limit {
            return Ok(());
        }
        Err(self.diverged(k, t, quantity, v, nrm, per_plant))
    }

    #[cold]
    fn diverged(
        &self,
        k: usize,
        t: T,
        quantity: &'static str,
        v: &[T],
        nrm: T,
        per_plant: bool,
    ) -> StepError {
        let (mut plant, mut value) = (None, nrm.to_f64());
        if per_plant {
            // The plant whose block is worst (the first non-finite one).
            let o = self.plant.x_offsets;
            let mut worst = (0, T::ZERO);
            for a in 0..o.len() - 1 {
                let va = norm(&v[o[a]..o[a + 1]]);
                if !va.is_finite() {
                    worst = (a, va);
                    break;
                }
                if a == 0 || va > worst.1 {
                    worst = (a, va);
                }
            }
            plant = Some(worst.0);
            value = worst.1.to_f64();
        }
        StepError::Divergence {
            step: k,
            t: t.to_f64(),
            quantity,
            plant,
            value,
        }
    }

    /// At sample k: `acc_i += N_j e_y` for each window i with a point at k; a window that
    /// completes writes its estimate to `new` (its index is returned). The last window repeats
    /// with its own period (the clock in `c`).
    #[inline]
    fn accumulate(&self, c: &mut Counters<T>, k: usize, b: &mut Split<'_, T>) -> Option<usize> {
        let (n, p) = (self.n, self.p);
        let ob = &self.observer;
        let nw = ob.windows.len();
        let blk = n * p;
        let ey = &b.ey[..p];
        let mut done = None;
        let mut base = 0;
        for (i, w) in ob.windows.iter().enumerate().take(nw.saturating_sub(1)) {
            let (kw, d) = (w.window, w.spacing);
            if k <= kw && k.is_multiple_of(d) {
                let a = &mut b.acc[i * n..(i + 1) * n];
                let ca = &mut b.cacc[i * n..(i + 1) * n];
                let j = base + k / d;
                sum_block(&ob.window_blocks[j * blk..(j + 1) * blk], ey, a, ca, b.prod);
                if k == kw {
                    finish(a, ca, b.new);
                    done = Some(i);
                }
            }
            base += w.points;
        }
        let Some(w) = ob.windows.last() else {
            return done;
        };
        let i = nw - 1;
        let a = &mut b.acc[i * n..(i + 1) * n];
        let ca = &mut b.cacc[i * n..(i + 1) * n];
        let block = |j: usize| &ob.window_blocks[(base + j) * blk..(base + j + 1) * blk];
        c.at_point = c.sub == 0;
        if c.at_point {
            if c.point == 0 && k > 0 {
                // The end of a period: finish it, then start the next.
                sum_block(block(w.points - 1), ey, a, ca, b.prod);
                finish(a, ca, b.new);
                a.iter_mut().for_each(|v| *v = T::ZERO);
                ca.iter_mut().for_each(|v| *v = T::ZERO);
                done = Some(i);
            }
            sum_block(block(c.point), ey, a, ca, b.prod);
        }
        // The clock: one sample on, for a window of points − 1 intervals.
        c.sub += 1;
        if c.sub == w.spacing {
            c.sub = 0;
            c.point += 1;
            if c.point == w.points - 1 {
                c.point = 0;
            }
        }
        done
    }

    /// The finite-time estimate (as the allocating `FiniteTime::estimate`): x̂ holds z̃ on
    /// entry and gets `+ clip(r̂, b(t))` while an estimate is in use.
    #[inline]
    fn estimate(&self, c: &mut Counters<T>, b: &mut Split<'_, T>) {
        let ob = &self.observer;
        let k = c.obs_k;
        let t = T::from_usize(k) * self.dt;
        if let Some(i) = self.accumulate(c, k, b) {
            if c.fallback_at.is_none() {
                // Two estimates farther apart than their designed bounds: the data contradict
                // the model, neither is trusted again (only checked windows take part).
                let consistent = match c.window {
                    Some(cur)
                        if ob.windows[cur].residual_tol.is_finite()
                            && ob.windows[i].residual_tol.is_finite() =>
                    {
                        let mut d2 = T::ZERO;
                        for (a, r) in b.new.iter().zip(b.rhat.iter()) {
                            d2 += (*a - *r) * (*a - *r);
                        }
                        d2.sqrt() <= ob.windows[cur].error_bound + ob.windows[i].error_bound
                    }
                    _ => true,
                };
                if consistent {
                    b.rhat.copy_from_slice(b.new);
                    b.cr.iter_mut().for_each(|v| *v = T::ZERO);
                    c.window = Some(i);
                } else {
                    c.window = None;
                    c.fallback_at = Some(k);
                }
            }
        }
        let Some(cur) = c.window else { return };
        // The output residual |e_y − C r̂| at the last window's points.
        let tol = ob.windows[cur].residual_tol;
        if tol.is_finite() && c.at_point {
            self.c_into(b.rhat, b.c_rhat);
            let mut res = T::ZERO;
            for (cr, e) in b.c_rhat.iter().zip(b.ey.iter()) {
                res += (*e - *cr) * (*e - *cr);
            }
            let res = res.sqrt();
            if res.is_nan() || res > tol {
                c.window = None;
                c.fallback_at = Some(k);
                return;
            }
        }
        // x̂ = z̃ + clip(r̂, b(t)).
        let nr = norm(b.rhat);
        let bt = ob.bound.eval(t);
        let f = if nr > bt { bt / nr } else { T::ONE };
        for (x, r) in b.x_hat.iter_mut().zip(b.rhat.iter()) {
            *x += f * *r;
        }
    }

    /// The exact update of z̃ (input `w = f + L e_y` held over the sample) and, while an
    /// estimate is in use, `r̂ ← Φ r̂`.
    #[inline]
    fn advance_observer(&self, c: &Counters<T>, b: &mut Split<'_, T>) {
        let ob = &self.observer;
        b.w.copy_from_slice(b.f);
        apply_acc(T::ONE, ob.l_gain, b.ey, b.w);
        if ob.e_delta.is_empty() {
            self.zoh_advance(b.x_tilde, b.cx, b.w, b.v, b.zacc, b.prod, b.ms);
        } else {
            // z̃ += (e^{Ã dt} − I) z̃ + Γ w.
            b.v.iter_mut().for_each(|v| *v = T::ZERO);
            apply_acc(T::ONE, ob.e_delta, b.x_tilde, b.v);
            apply_acc(T::ONE, ob.gamma, b.w, b.v);
            add_into(b.x_tilde, b.cx, b.v);
        }
        if c.window.is_none() {
            return;
        }
        if ob.e_delta.is_empty() {
            // Φ r̂ = the update with w = −L C r̂.
            self.c_into(b.rhat, b.c_rhat);
            b.w.iter_mut().for_each(|v| *v = T::ZERO);
            apply_acc(-T::ONE, ob.l_gain, b.c_rhat, b.w);
            self.zoh_advance(b.rhat, b.cr, b.w, b.v, b.zacc, b.prod, b.ms);
        } else {
            // r̂ += (Φ − I) r̂.
            b.v.iter_mut().for_each(|v| *v = T::ZERO);
            apply_acc(T::ONE, ob.phi_delta, b.rhat, b.v);
            add_into(b.rhat, b.cr, b.v);
        }
    }

    /// One sample of the output-feedback loop: reads `y = y(k·dt)` (p̄), writes `u_out` (m) to
    /// hold over `[k·dt, (k+1)·dt)`, advances `st`. No allocation, no panic for a state made
    /// from these tables by [`State::new`]; bad lengths and a non-finite `y` are refused before
    /// anything changes, a divergence is reported after the quantity is computed (the state is
    /// then partly advanced: restart it).
    pub fn step(
        &self,
        st: &mut State<'_, T>,
        k: usize,
        y: &[T],
        u_out: &mut [T],
    ) -> Result<(), StepError> {
        let (n, m, p) = (self.n, self.m, self.p);
        let dims = Dims {
            n,
            m,
            p,
            windows: self.observer.windows.len(),
        };
        if st.dims != dims {
            return Err(StepError::Length {
                name: "state",
                expected: self.state_len(),
                got: st.buf.len(),
            });
        }
        if y.len() != p {
            return Err(StepError::Length {
                name: "y",
                expected: p,
                got: y.len(),
            });
        }
        if u_out.len() != m {
            return Err(StepError::Length {
                name: "u_out",
                expected: m,
                got: u_out.len(),
            });
        }
        tables::finite("y", y)?;
        let dt = self.dt;
        let t = T::from_usize(k) * dt;
        let pl = &self.plant;
        let c = &mut st.c;
        let b = &mut split(&mut *st.buf, dims);
        // s = G y + σ (G y first, as σ(0) was made: s(0) = 0 exactly).
        mat_vec(pl.g, y, b.s);
        for i in 0..m {
            b.s[i] += b.sigma[i];
        }
        // Observer coordinates: y_o = y − C B s; z̃ takes the motion of s within the last
        // sample, z̃ += J (s − s_prev).
        b.y_o.copy_from_slice(y);
        apply_acc(-T::ONE, pl.cb, b.s, b.y_o);
        for ((d, a), bb) in b.ds.iter_mut().zip(b.s.iter()).zip(b.s_prev.iter()) {
            *d = *a - *bb;
        }
        b.s_prev.copy_from_slice(b.s);
        if T::COMPENSATED {
            b.v.iter_mut().for_each(|v| *v = T::ZERO);
            apply_acc(T::ONE, self.observer.hold, b.ds, b.v);
            add_into(b.x_tilde, b.cx, b.v);
        } else {
            apply_acc(T::ONE, self.observer.hold, b.ds, b.x_tilde);
        }
        // 1. e_y = y_o − C z̃; x̂ = z̃ + clip(r̂, b(t)) + B s.
        self.c_into(b.x_tilde, b.ey);
        for (e, yo) in b.ey.iter_mut().zip(b.y_o.iter()) {
            *e = *yo - *e;
        }
        b.x_hat.copy_from_slice(b.x_tilde);
        self.estimate(c, b);
        apply_acc(T::ONE, pl.b, b.s, b.x_hat);
        self.check(k, t, "x_hat", b.x_hat, true)?;
        // 2.–3. u0 = −(K(t) x̂ + k(t)), u1 by the switching law, u = u0 + u1.
        self.lq_control(t, b.x_hat, b.u0);
        c.beta = match &self.beta_fallback {
            Some(bf) if c.fallback_at.is_some() => bf.eval(t),
            _ => self.beta.eval(t),
        };
        let beta = c.beta;
        match self.switching {
            SwitchingLaw::Unit => unit_into(b.s, -beta, b.u1),
            SwitchingLaw::BoundaryLayer { width } => {
                let phi = width * beta * dt;
                let ns = norm(b.s);
                if ns > phi || phi <= T::ZERO {
                    unit_into(b.s, -beta, b.u1);
                } else {
                    let f = -beta / phi;
                    for (o, v) in b.u1.iter_mut().zip(b.s.iter()) {
                        *o = f * *v;
                    }
                }
            }
        }
        for i in 0..m {
            b.u[i] = b.u0[i] + b.u1[i];
        }
        self.check(k, t, "u", b.u, false)?;
        // 4. F = B (u0 + G C A x̂) + d and G C (A x̂ + d); σ += dt (−G C (A x̂ + d) − u0).
        mat_vec(pl.gca, b.x_hat, b.gcax);
        if self.d.rows == 1 {
            mat_vec(pl.gc, self.d.values, b.gc_axd);
            b.f.copy_from_slice(self.d.values);
        } else {
            self.d.eval_into(t, b.d);
            mat_vec(pl.gc, b.d, b.gc_axd);
            b.f.copy_from_slice(b.d);
        }
        for i in 0..m {
            b.gc_axd[i] += b.gcax[i];
            b.gcax[i] += b.u0[i];
        }
        apply_acc(T::ONE, pl.b, b.gcax, b.f);
        for i in 0..m {
            b.sigma[i] += dt * (-b.gc_axd[i] - b.u0[i]);
        }
        // The observer's drift Ã B s + F, its exact update.
        apply_acc(T::ONE, pl.atb, b.s, b.f);
        self.advance_observer(c, b);
        c.obs_k += 1;
        self.check(k, t, "sigma", b.sigma, false)?;
        u_out.copy_from_slice(b.u);
        c.steps += 1;
        Ok(())
    }
}

/// [`Tables::step`] for f32, compiled into this crate (a C wrapper links it as is; the CI's
/// allocator check reads its code in the rlib).
pub fn step_f32(
    tables: &Tables<'_, f32>,
    st: &mut State<'_, f32>,
    k: usize,
    y: &[f32],
    u_out: &mut [f32],
) -> Result<(), StepError> {
    tables.step(st, k, y, u_out)
}

/// [`Tables::step`] for f64, compiled into this crate (see [`step_f32`]).
pub fn step_f64(
    tables: &Tables<'_, f64>,
    st: &mut State<'_, f64>,
    k: usize,
    y: &[f64],
    u_out: &mut [f64],
) -> Result<(), StepError> {
    tables.step(st, k, y, u_out)
}

/// [`State::new`] for f32, compiled into this crate (see [`step_f32`]).
pub fn state_f32<'s>(
    tables: &Tables<'_, f32>,
    buf: &'s mut [f32],
    y0: &[f32],
    x_tilde0: Option<&[f32]>,
) -> Result<State<'s, f32>, StepError> {
    State::new(tables, buf, y0, x_tilde0)
}

/// [`State::new`] for f64, compiled into this crate (see [`step_f32`]).
pub fn state_f64<'s>(
    tables: &Tables<'_, f64>,
    buf: &'s mut [f64],
    y0: &[f64],
    x_tilde0: Option<&[f64]>,
) -> Result<State<'s, f64>, StepError> {
    State::new(tables, buf, y0, x_tilde0)
}
