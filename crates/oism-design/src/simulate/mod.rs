//! The closed loop in simulation (docs/method.md §5, §5.2): the controller of `oism_core` fed
//! `y = C x` at each sample by plants advanced *exactly* over the sample, with a zero-order hold
//! on u, γ and d.
//!
//! The parts, each in its own file: the γ signals and the rng they and the output noise use
//! (`gamma.rs`: [`Gamma`], [`Amplitude`], [`Sine`], [`SplitMix64`]); the exact discretisation and
//! the plant simulator (`plant.rs`: [`discretise`], [`PlantSim`]); the run summary and its checks
//! against the design's promise (`summary.rs`: [`Summary`], [`Check`], [`Promise`]). This file
//! holds the options, [`simulate`](fn@simulate) / [`simulate_with`] and the loop.
//!
//! **Result and divergence.** [`simulate`](fn@simulate) returns `Err` only for bad input or a
//! failing [`Gamma::Function`]; a diverging loop (the controller's [`Error::Divergence`], or the
//! plant's state non-finite or above the controller's divergence limit) returns `Ok` with the
//! partial [`Trajectory`] up to and including the failing sample, and the error in
//! [`Trajectory::diverged`].
use nalgebra::DMatrix;
use oism_core::{Controller, Error, Result, State};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

mod embedded;
mod gamma;
mod plant;
mod summary;

pub use embedded::{simulate_embedded, EmbeddedRun};
pub use gamma::{Amplitude, Gamma, GammaFn, Sine, SplitMix64};
pub use plant::{discretise, Discrete, PlantSim};
use summary::{checks, CostSum};
pub use summary::{Check, Promise, Summary, CONVERGED_TOL, COST_TOL, SLIDING_TOL};

/// The LQ weights of docs/method.md §4, for the achieved costs, with the designed costs to
/// compare.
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

/// Samples between two Ctrl-C polls of the loop (`interrupt::poll` looks at the clock every
/// `interrupt::STRIDE` polls: every 256 samples, 9 ms at n̄ = 256).
const POLL_EVERY: u32 = 16;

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
    /// Compute only what a sweep reports (max |s|, the settled error, the costs, divergence):
    /// skips the per-sample work that only feeds the checks and the other figures — u0 at the
    /// true state on every settled sample (`settled_u0_gap`, 0 here), the per-plant settled
    /// errors, |x − x̂|/2b(t) and the sliding margin (left at their initial values) — and leaves
    /// [`Summary::checks`] empty. The reported figures are the same as without it.
    pub metrics_only: bool,
}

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
            metrics_only: false,
        }
    }
}

/// One series of a trajectory's recording, as a view: `width` numbers of every row of the
/// recording's one row-major buffer (a row holds t, x, x̂, y, u, u0, u1, s, u0(x), γ side by
/// side, `stride` numbers; the loop appends each row to one stream, into memory the allocator
/// keeps for the next run, never zeroed first). Reads in row order, as the numbers of a
/// `rows × width` row-major matrix: `len`, `iter`, indexing, [`Block::row`] (a slice).
#[derive(Clone, Default)]
pub struct Block {
    buf: Arc<Vec<f64>>,
    start: usize,
    width: usize,
    stride: usize,
    rows: usize,
}

impl Block {
    /// Where the block starts in each row of the recording's buffer
    /// ([`Trajectory::into_buffer`]): row i is at `i * stride + start`.
    pub fn start(&self) -> usize {
        self.start
    }
    /// Numbers per row of the recording's buffer.
    pub fn stride(&self) -> usize {
        self.stride
    }
    /// Rows (recorded samples).
    pub fn rows(&self) -> usize {
        self.rows
    }
    /// Numbers (rows × width).
    pub fn len(&self) -> usize {
        self.rows * self.width
    }
    /// No numbers.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Row i (`width` numbers).
    #[inline]
    pub fn row(&self, i: usize) -> &[f64] {
        assert!(i < self.rows, "row {i} of {}", self.rows);
        let a = i * self.stride + self.start;
        &self.buf[a..a + self.width]
    }
    /// The numbers in row order.
    pub fn iter(&self) -> BlockIter<'_> {
        BlockIter {
            block: self,
            next_row: 0,
            cur: [].iter(),
        }
    }
    /// The first number.
    pub fn first(&self) -> Option<&f64> {
        (!self.is_empty()).then(|| &self[0])
    }
    /// The last number.
    pub fn last(&self) -> Option<&f64> {
        (!self.is_empty()).then(|| &self[self.len() - 1])
    }
    /// The numbers in row order, copied.
    pub fn to_vec(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(self.len());
        for i in 0..self.rows {
            v.extend_from_slice(self.row(i));
        }
        v
    }
}

impl std::ops::Index<usize> for Block {
    type Output = f64;
    #[inline]
    fn index(&self, k: usize) -> &f64 {
        assert!(k < self.len(), "index {k} of {}", self.len());
        &self.row(k / self.width)[k % self.width]
    }
}

/// [`Block::iter`]: row by row.
#[derive(Clone, Debug)]
pub struct BlockIter<'a> {
    block: &'a Block,
    next_row: usize,
    cur: std::slice::Iter<'a, f64>,
}

impl<'a> Iterator for BlockIter<'a> {
    type Item = &'a f64;
    #[inline]
    fn next(&mut self) -> Option<&'a f64> {
        loop {
            if let Some(v) = self.cur.next() {
                return Some(v);
            }
            if self.next_row >= self.block.rows {
                return None;
            }
            self.cur = self.block.row(self.next_row).iter();
            self.next_row += 1;
        }
    }
    fn size_hint(&self) -> (usize, Option<usize>) {
        let n = self.cur.len() + (self.block.rows - self.next_row) * self.block.width;
        (n, Some(n))
    }
}

impl ExactSizeIterator for BlockIter<'_> {}

impl<'a> IntoIterator for &'a Block {
    type Item = &'a f64;
    type IntoIter = BlockIter<'a>;
    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

impl PartialEq for Block {
    fn eq(&self, other: &Self) -> bool {
        self.len() == other.len() && self.iter().eq(other.iter())
    }
}

impl std::fmt::Debug for Block {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl Serialize for Block {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_seq(self.iter())
    }
}

/// Rows of `width` numbers, one row per recorded sample (read in row order).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Series {
    /// Numbers per row.
    pub width: usize,
    /// The numbers, row by row (a view on the recording: [`Block`]).
    pub data: Block,
}

impl Series {
    /// Rows.
    pub fn rows(&self) -> usize {
        self.data.rows()
    }
    /// Row i.
    pub fn row(&self, i: usize) -> &[f64] {
        self.data.row(i)
    }
    /// As a matrix (rows × width).
    pub fn to_matrix(&self) -> DMatrix<f64> {
        DMatrix::from_fn(self.rows(), self.width, |i, j| self.row(i)[j])
    }
}

/// A recorded run. Rows are recorded samples; every series (and `t`) is a view on one
/// row-major buffer.
#[derive(Clone, Debug, Default)]
pub struct Trajectory {
    /// Times.
    pub t: Block,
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

impl Trajectory {
    /// The series in recording order: x, x̂, y, u, u0, u1, s, u0(x), γ.
    pub fn series(&self) -> [&Series; 9] {
        [
            &self.x,
            &self.x_hat,
            &self.y,
            &self.u,
            &self.u0,
            &self.u1,
            &self.s,
            &self.u0_true,
            &self.gamma,
        ]
    }

    /// Takes the recording's one buffer out (moved when no clone of this trajectory shares
    /// it, copied otherwise): row-major, `t.rows()` rows of `t.stride()` numbers, `t` and each
    /// series at their [`Block::start`] in every row (read the starts first). The blocks read
    /// as empty afterwards; the summary and `diverged` stay.
    pub fn into_buffer(&mut self) -> Vec<f64> {
        let buf = std::mem::take(&mut self.t.buf);
        self.t = Block::default();
        for sr in [
            &mut self.x,
            &mut self.x_hat,
            &mut self.y,
            &mut self.u,
            &mut self.u0,
            &mut self.u1,
            &mut self.s,
            &mut self.u0_true,
            &mut self.gamma,
        ] {
            sr.data = Block::default();
        }
        Arc::try_unwrap(buf).unwrap_or_else(|b| (*b).clone())
    }
}

/// Appends a recorded field: moves inlined up to 16 numbers (not a call to memcpy).
#[inline(always)]
fn push_row(buf: &mut Vec<f64>, src: &[f64]) {
    macro_rules! arms {
        ($($n:literal),*) => {
            match src.len() {
                $( $n => buf.extend_from_slice(<&[f64; $n]>::try_from(src).expect("row")), )*
                _ => buf.extend_from_slice(src),
            }
        };
    }
    arms!(1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16)
}

/// Recorded rows between two passes of u0 at the true state over the recording (done while
/// the rows are in L1: one dispatch for them all instead of one a row).
const U0X_EVERY: usize = 32;

/// The recording while the loop runs: one row-major buffer, `cap` rows reserved up front (no
/// reallocation) and appended row by row. Appending leaves the reserved memory unwritten
/// until the row is recorded (the crate forbids `unsafe`: a preallocated buffer would be
/// zeroed first, a second pass over every page).
struct Recorder {
    buf: Vec<f64>,
    /// Numbers per row of t, x, x̂, y, u, u0, u1, s, u0(x), γ.
    widths: [usize; 10],
    /// Σ widths.
    stride: usize,
    cap: usize,
    /// Where u0(x) is in a row.
    u0x_at: usize,
    /// The rows whose u0(x) is written.
    filled: usize,
}

impl Recorder {
    fn new(widths: [usize; 10], cap: usize) -> Self {
        let stride = widths.iter().sum();
        Recorder {
            buf: Vec::with_capacity(cap * stride),
            widths,
            stride,
            cap,
            u0x_at: widths[..8].iter().sum(),
            filled: 0,
        }
    }

    /// Appends one row: t, x, x̂, y and the step's u, u0, u1, s, then γ, u0(x) left at 0 for
    /// [`Recorder::fill_u0x`] (`cap` counts the samples the loop records, so the rows reserved
    /// are never exceeded). Out of line: the loop's registers are not spilled for it.
    #[inline(never)]
    #[allow(clippy::too_many_arguments)]
    fn record(
        &mut self,
        ctrl: &Controller,
        t: f64,
        x: &[f64],
        y: &[f64],
        st: &State,
        u: &[f64],
        g: &[f64],
    ) {
        let buf = &mut self.buf;
        debug_assert!(buf.len() + self.stride <= buf.capacity());
        buf.push(t);
        push_row(buf, x);
        push_row(buf, st.x_hat());
        push_row(buf, y);
        let (u0, u1, s) = (st.u0(), st.u1(), st.s());
        // m = 1 (most systems): the six as one move.
        if let ([u], [u0], [u1], [s], [g]) = (u, u0, u1, s, g) {
            buf.extend_from_slice(&[*u, *u0, *u1, *s, 0.0, *g]);
        } else {
            for f in [u, u0, u1, s] {
                push_row(buf, f);
            }
            buf.resize(buf.len() + u.len(), 0.0);
            push_row(buf, g);
        }
        if buf.len() >= (self.filled + U0X_EVERY) * self.stride {
            self.fill_u0x(ctrl);
        }
    }

    /// u0(x) = −(K(t) x + k(t)) of the rows recorded since the last pass, from their t and x
    /// (bit for bit the controller's `lq_control` at the sample).
    fn fill_u0x(&mut self, ctrl: &Controller) {
        let from = self.filled * self.stride;
        ctrl.lq_control_rows(&mut self.buf[from..], self.stride, 0, 1, self.u0x_at);
        self.filled = self.buf.len() / self.stride;
    }

    /// The series of `tr`: views on the buffer (shrunk to the rows recorded when fewer were
    /// recorded than reserved, a diverged run).
    fn finish(mut self, ctrl: &Controller, tr: &mut Trajectory) {
        self.fill_u0x(ctrl);
        let rows = self.buf.len() / self.stride;
        if rows < self.cap {
            self.buf.shrink_to_fit();
        }
        let buf = Arc::new(self.buf);
        let (widths, stride) = (self.widths, self.stride);
        let mut starts = [0; 10];
        for k in 1..10 {
            starts[k] = starts[k - 1] + widths[k - 1];
        }
        let block = |k: usize| Block {
            buf: buf.clone(),
            start: starts[k],
            width: widths[k],
            stride,
            rows,
        };
        let series = |k: usize| Series {
            width: widths[k],
            data: block(k),
        };
        tr.t = block(0);
        tr.x = series(1);
        tr.x_hat = series(2);
        tr.y = series(3);
        tr.u = series(4);
        tr.u0 = series(5);
        tr.u1 = series(6);
        tr.s = series(7);
        tr.u0_true = series(8);
        tr.gamma = series(9);
    }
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
    // x0 is the plant simulator's (PlantSim::with_plant checks it: one validator per argument).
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
    if horizon >= dt {
        // x, x̂ (n̄ each), y (p̄), u, u0, u1, s, u0(x), γ (m each) per recorded sample.
        crate::limits::check_run(horizon, dt, Some(opts.record_every), 2 * n + p + 6 * m)?;
    }
    if !(opts.noise.is_finite() && opts.noise >= 0.0) {
        return Err(Error::value(
            "noise",
            format!("{} must be finite and >= 0", opts.noise),
        ));
    }
    let xo = plant.x_offsets().to_vec();
    let steps = (horizon / dt).round() as usize;
    let mut costs = match &opts.costs {
        Some(w) => Some(CostSum::new(w, &xo, m, steps, dt)?),
        None => None,
    };
    let mut sim = match &opts.true_plant {
        Some(tp) => PlantSim::with_plant(ctrl, tp, x0_true)?,
        None => PlantSim::new(ctrl, x0_true)?,
    };
    let d_varies = ctrl.config().d.rows() > 1;
    let settle_time = opts.settle_time.unwrap_or(0.5 * horizon);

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

    // The recorded rows, counted (j = 0, every record_every-th, and the last) and reserved up
    // front in one buffer: no reallocation while the loop runs.
    let rows =
        steps / opts.record_every + 1 + usize::from(!steps.is_multiple_of(opts.record_every));
    let mut rec = Recorder::new([1, n, n, p, m, m, m, m, m, m], rows);
    // |x − x̂| of each recorded row (for the settling time).
    let mut rec_err: Vec<f64> = Vec::with_capacity(rows);
    let mut tr = Trajectory::default();
    let mut sm = Summary {
        settle_time,
        ..Default::default()
    };
    // The max gap kept squared, one square root at the end: √ is monotone and correctly
    // rounded, so √(max a²) = max √(a²) bit for bit (NaN is skipped by both).
    let mut gap2 = 0.0f64;
    let mut plant_err2 = vec![0.0f64; np];
    // Plants of one size: their blocks by fixed-size chunks.
    let uniform_na = {
        let na = xo.get(1).map_or(0, |e| e - xo[0]);
        (na > 0 && xo.windows(2).all(|w| w[1] - w[0] == na)).then_some(na)
    };
    let gap_bound = summary::GapBound::new(&ctrl.config().schedule, n, m);
    // Σ |Δu1| (the chattering).
    let mut u1_tv = 0.0;
    let mut u1_prev = vec![0.0; m];
    let limit = ctrl.config().divergence_limit;
    let mut err = vec![0.0; n];
    let lean = opts.metrics_only;
    let t_c_from = t_c - 1e-9 * dt;
    // The settled window's per-sample figures (skipped by `metrics_only`).
    let settled_figures = !lean;

    use oism_core::num::{dot_small, map2_small, norm_small};
    let mut next_record = 0usize;
    let mut poll_in = 0u32;
    for j in 0..=steps {
        // The Ctrl-C poll every POLL_EVERY samples (a thread-local access each).
        if poll_in == 0 {
            crate::interrupt::poll()?;
            poll_in = POLL_EVERY;
        }
        poll_in -= 1;
        let t = j as f64 * dt;
        // Without noise the controller reads the plant simulator's y in place.
        let yv: &[f64] = match (noisy, sim.output_ref()) {
            (false, Some(yr)) => yr,
            _ => {
                if j == 0 {
                    y.copy_from_slice(&y0);
                } else {
                    sim.output(&mut y);
                    add_noise(&mut y);
                }
                &y
            }
        };
        let x = sim.x();
        // The `_small` kernels: the same sums in the same order as `norm`/`dot`, unrolled at
        // the length (no loop set-up for vectors of a few numbers).
        let xn_norm = norm_small(x);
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
            ctrl.step_full_state(&mut st, j, yv, x, &mut u)
        } else {
            ctrl.step(&mut st, j, yv, &mut u)
        };
        if let Err(e) = res {
            if matches!(e, Error::Divergence { .. }) {
                tr.diverged = Some(e);
                break;
            }
            return Err(e);
        }
        gamma.eval(t, x, &mut g)?;
        // A countdown instead of j % record_every (a division per sample).
        let record = j == next_record || j == steps;
        if j == next_record {
            next_record = next_record.saturating_add(opts.record_every);
        }
        let settled = t >= settle_time;
        // Summary over every sample.
        let x_hat = st.x_hat();
        sm.steps = j;
        sm.max_abs_s = sm.max_abs_s.max(norm_small(st.s()));
        sm.max_beta_dt = sm.max_beta_dt.max(st.beta() * dt);
        sm.max_state = sm.max_state.max(xn_norm);
        map2_small(&mut err, x, x_hat, |a, b| a - b);
        let en = norm_small(&err);
        if j == 0 {
            initial_error = en;
        }
        if t >= t_c_from {
            converged_error = converged_error.max(en);
        }
        // u0 at the true state on a settled sample whose gap could set a new max (a NaN bound
        // is never below: the sample is computed); the recorded rows get theirs from the
        // recorder, in passes over the rows.
        let below = |b: f64| b * b < gap2 * (1.0 - 1e-9);
        let gap_due = settled && settled_figures && !below(gap_bound.at(t, en, xn_norm));
        if gap_due {
            ctrl.lq_control(t, x, &mut row, &mut u0x);
        }
        // b(t) ≥ min b: the table is read only when the sample could set a new maximum.
        if let (Some(b), Some(mb), false) = (&bound, max_err_b.as_mut(), lean) {
            if en.is_nan() || en > *mb * 2.0 * b_min {
                *mb = mb.max(en / (2.0 * b.eval(t)));
            }
        }
        let gn = norm_small(&g);
        max_gamma = max_gamma.max(gn);
        // |GCA e| ≤ ‖GCA‖_F |e|: the product only when the sample could set a new minimum.
        let slack = st.beta() - gn;
        let lower = slack - gca_f * en;
        if !lean && (lower.is_nan() || lower < min_margin) {
            oism_core::num::mat_vec(&gca_rm, &err, &mut gerr);
            min_margin = min_margin.min(slack - oism_core::num::norm(&gerr));
        }
        if settled {
            sm.settled_error = sm.settled_error.max(en);
        }
        if settled && settled_figures {
            if gap_due {
                let g2: f64 = st
                    .u0()
                    .iter()
                    .zip(&u0x)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>();
                gap2 = gap2.max(g2);
            }
            // Squared, as the gap: one square root per plant at the end.
            match uniform_na {
                Some(1) => summary::max_sq_blocks::<1>(&mut plant_err2, &err),
                Some(2) => summary::max_sq_blocks::<2>(&mut plant_err2, &err),
                Some(3) => summary::max_sq_blocks::<3>(&mut plant_err2, &err),
                Some(4) => summary::max_sq_blocks::<4>(&mut plant_err2, &err),
                _ => {
                    for (e, w) in plant_err2.iter_mut().zip(xo.windows(2)) {
                        let ea = &err[w[0]..w[1]];
                        *e = e.max(dot_small(ea, ea));
                    }
                }
            }
        }
        if let Some(c) = costs.as_mut() {
            c.add(j, x, st.u0(), Some(&u));
        }
        // Σ |Δu1| and the previous u1 in one pass (m numbers: no call to memcpy).
        let mut dv = 0.0;
        for (a, b) in st.u1().iter().zip(u1_prev.iter_mut()) {
            dv += (a - *b) * (a - *b);
            *b = *a;
        }
        if j > 0 {
            u1_tv += dv.sqrt();
        }
        if record {
            rec_err.push(en);
            rec.record(ctrl, t, x, yv, &st, &u, &g);
        }
        if j == steps {
            break;
        }
        // Advance the plants exactly over the sample (ZOH on u, γ, d).
        if d_varies {
            ctrl.config().d.eval_into(t, &mut d);
        }
        map2_small(&mut ug, &u, &g, |a, b| a + b);
        sim.advance(&ug, &d);
    }
    rec.finish(ctrl, &mut tr);
    sm.settled_u0_gap = gap2.sqrt();
    sm.settled_error_per_plant = plant_err2.iter().map(|e| e.sqrt()).collect();
    // Settling time from the recorded samples.
    let tol = opts.settle_tol.unwrap_or(0.05 * sm.max_state);
    sm.settle_tol = tol;
    // The first recorded row after the last one above tol (rows of NaN count as settled).
    let settled_from = match rec_err.iter().rposition(|e| *e > tol) {
        Some(i) => i + 1,
        None => 0,
    };
    sm.settling_time = (settled_from < rec_err.len()).then(|| tr.t[settled_from]);
    if let (Some(w), Some(c), None) = (&opts.costs, costs, &tr.diverged) {
        let CostSum {
            running,
            effort_u0,
            effort_u,
            ..
        } = c;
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
    if !opts.metrics_only {
        sm.checks = checks(ctrl, &sm, opts, x0_true, horizon, tr.diverged.is_some());
    }
    tr.summary = sm;
    Ok(tr)
}
