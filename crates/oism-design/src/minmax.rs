//! Min-max LQ over the simplex (docs/method.md §4): λ*, the certified bracket D(λ) ≤ V* ≤ J(λ), and the
//! gain schedule of the common control u0 = −(K(t) x + k(t)).
use crate::model::MultiPlant;
use crate::riccati::{solve_lq, GridInput, Motion};
use nalgebra::{DMatrix, DVector};
use oism_core::Error;
use oism_core::{Result, Table};

/// One outer iteration: a Riccati solve at `lambda`.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Iterate {
    /// The weights.
    pub lambda: Vec<f64>,
    /// h_a(u_λ).
    pub costs: Vec<f64>,
    /// D(λ) = Σ λ_a h_a(u_λ), a lower bound on V*.
    pub dual: f64,
    /// J(λ) = max_a h_a(u_λ), an upper bound on V*.
    pub upper: f64,
}

/// The result of [`minmax_lq`].
#[derive(Clone, Debug)]
pub struct MinMaxDesign {
    /// The system it was designed for.
    pub system: MultiPlant,
    /// Nominal initial state used for λ* (an estimate in practice).
    pub x0: DVector<f64>,
    /// Horizon T.
    pub horizon: f64,
    /// λ* on the simplex.
    pub weights: Vec<f64>,
    /// h_a(u_λ*).
    pub costs: Vec<f64>,
    /// J(λ*) = max_a h_a(u_λ*) ≥ V*.
    pub value: f64,
    /// max over iterates of D(λ) ≤ V*.
    pub lower_bound: f64,
    /// value − lower_bound ≥ 0.
    pub gap: f64,
    /// Riccati solves used.
    pub iterations: usize,
    /// All iterates, in order.
    pub history: Vec<Iterate>,
    /// Gain schedule on a uniform grid over [0, T]: each row is `K(t)` (m×n̄, row-major) then `k(t)` (m).
    pub schedule: Table,
    /// Stacked known input d(t) (n̄ per row) on the same grid as `schedule` (one row if constant).
    pub d_table: Table,
    /// Max relative Riccati residual over the grid (dense method: sixth-order finite
    /// differences of the stored nodes against the equations; structured sweep: the defect of
    /// its Taylor series at the middle and end of every step, see [`crate::structured`]).
    pub riccati_residual: f64,
    /// The estimated error of d between the schedule's nodes, where the design and the loop
    /// interpolate it linearly: `max_k |d(t_k + h/2) − (d_k + d_{k+1})/2|` (max norm of the
    /// stacked d; 0 for a constant d) over the schedule's grid (dense method) or the sweep's
    /// panels (structured). See [`MinMaxOptions::d_tol`].
    pub d_error: f64,
}

impl MinMaxDesign {
    /// `(K(t), k(t))` with u0 = −(K x + k).
    pub fn gain(&self, t: f64) -> (nalgebra::DMatrix<f64>, DVector<f64>) {
        schedule_gain(&self.schedule, self.system.m(), self.system.n(), t)
    }
}

/// `(K(t), k(t))` of a gain schedule whose rows are `K` (m×n̄, row-major) then `k` (m): the
/// one reading of the table, for a design and for a controller's copy of its schedule.
pub fn schedule_gain(
    schedule: &Table,
    m: usize,
    n: usize,
    t: f64,
) -> (nalgebra::DMatrix<f64>, DVector<f64>) {
    let mut row = vec![0.0; m * (n + 1)];
    schedule.eval_into(t, &mut row);
    (
        nalgebra::DMatrix::from_row_slice(m, n, &row[..m * n]),
        DVector::from_column_slice(&row[m * n..]),
    )
}

/// Options of [`minmax_lq`].
#[derive(Clone, Debug)]
pub struct MinMaxOptions {
    /// Relative gap target: stop when `value − lower_bound ≤ tol · max(1, |value|)`.
    pub tol: f64,
    /// Most Riccati solves.
    pub max_iterations: usize,
    /// Grid steps of the stored schedule over [0, T] (None: chosen from the dynamics by
    /// [`crate::riccati::default_grid`]). The λ search runs on a grid 4× coarser (at least 50
    /// steps): its transitions are exact at any step and its order-6 cost quadrature is then
    /// still accurate to ~1e-12; only the schedule the loop interpolates needs the fine grid.
    /// With the structured sweep (n̄ ≥ [`STRUCTURED_MIN_N`]) a given grid means uniform search
    /// steps of the same count; None means steps graded towards T and a schedule grid from
    /// per-plant rates (see [`crate::structured`]).
    pub grid: Option<usize>,
    /// A time-varying d is interpolated linearly between the grid's nodes: with `grid` None the
    /// grid is refined (capped at [`D_GRID_MAX`] steps) until the estimated interpolation error
    /// of d, [`MinMaxDesign::d_error`], is at most `d_tol · max|d|` (default [`D_TOL`]; ∞: no
    /// refinement). A given `grid` is kept as it is. The structured sweep (n̄ ≥
    /// [`STRUCTURED_MIN_N`]) takes d at its panel boundaries and is not refined: `d_error`
    /// reports its panels' error.
    pub d_tol: f64,
}

/// The default [`MinMaxOptions::d_tol`].
pub const D_TOL: f64 = 1e-6;
/// The most grid steps the refinement for d goes to (and at most [`D_GRID_VALUES`] / (n̄² + n̄)).
pub const D_GRID_MAX: usize = 50_000;
/// The most floats (n̄² + n̄ per node: P and p) the refinement for d may make the grid store.
pub const D_GRID_VALUES: usize = 1 << 24;

impl Default for MinMaxOptions {
    fn default() -> Self {
        MinMaxOptions {
            tol: 1e-9,
            max_iterations: 100,
            grid: None,
            d_tol: D_TOL,
        }
    }
}

/// One Riccati solve at λ, with the nominal motion it produces.
struct Column {
    lambda: Vec<f64>,
    /// h_a(u_λ) (may overflow to +∞ where the scaled ones do not).
    costs: Vec<f64>,
    /// The costs of the scaled problem (x0 and d times a power of two, see [`minmax_lq_with`]).
    costs_s: Vec<f64>,
    /// None when the motion overflowed (a plant with zero weight can be unstable under u_λ
    /// and grow past the float range over a long T): its costs are then +∞.
    motion: Option<Motion>,
}

impl Column {
    /// Usable by the master and Newton: a finite (scaled) motion with finite costs.
    fn finite(&self) -> bool {
        self.motion.is_some() && self.costs_s.iter().all(|h| h.is_finite())
    }
    /// Its costs are finite in the problem's own units.
    fn reportable(&self) -> bool {
        self.finite() && self.costs.iter().all(|h| h.is_finite())
    }
}

/// Which Riccati solver the design uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum RiccatiMethod {
    /// [`RiccatiMethod::Dense`] for n̄ < [`STRUCTURED_MIN_N`], [`RiccatiMethod::Structured`] above.
    #[default]
    Auto,
    /// The exact-transition method of [`crate::riccati`] (dense n̄×n̄ algebra, O(n̄³) per step).
    Dense,
    /// The structure-exploiting Taylor sweep of [`crate::structured`] (O(n̄²(n_a + m)) per
    /// order, on steps graded towards T).
    Structured,
}

/// Weights below this are zero to the master solver's tolerance (its interior point returns
/// ~1e-13 for the inactive plants): the structured sweep solves with them set to zero. Any λ on
/// the simplex gives a valid bracket, so this moves no bound's validity, only λ by ≤ N·1e-11.
pub const WEIGHT_FLOOR: f64 = 1e-11;

/// The smallest n̄ for which [`RiccatiMethod::Auto`] uses the structured sweep (measured
/// crossover, BENCHMARKS.md).
pub const STRUCTURED_MIN_N: usize = 24;

/// The LQ solver of the λ search (docs/method.md §2): the motion and costs at a weight λ, and
/// the gain schedule of λ*, each with its own grid and sampled known input. The dense Riccati
/// sweep ([`DenseSweep`]) and the structured one ([`StructuredSweep`]) are its two
/// implementations, chosen by [`RiccatiMethod`].
trait LqSolver: Send + Sync {
    /// The sampled known input the solves use.
    fn input(&self) -> &GridInput;
    /// The weights it solves at for the search's `lambda` (the iterate records these).
    fn weights(&self, lambda: &[f64]) -> Vec<f64> {
        lambda.to_vec()
    }
    /// The same solver with its known input times `s`.
    fn scaled(self: Box<Self>, s: f64) -> Box<dyn LqSolver>;
    /// The closed-loop motion at λ from `x0` (the input as sampled, scaled or not).
    fn motion(
        &self,
        sys: &MultiPlant,
        lambda: &[f64],
        x0: &DVector<f64>,
        horizon: f64,
    ) -> Result<Motion>;
    /// The schedule of λ* on the fine grid, and its Riccati residual; `d_fine` is the unscaled
    /// input on that grid and `1/scale` undoes the search's scaling of [`Self::input`].
    fn schedule(
        &self,
        sys: &MultiPlant,
        lambda: &[f64],
        horizon: f64,
        fine: usize,
        d_fine: &GridInput,
        scale: f64,
    ) -> Result<(Table, f64)>;
    /// The interpolation error of d where it is interpolated linearly.
    fn d_error(&self, sys: &MultiPlant, horizon: f64, fine: usize) -> Result<f64>;
}

/// The dense Riccati sweep on a uniform search grid of `steps`.
struct DenseSweep {
    d: GridInput,
    steps: usize,
}

/// The structured sweep of [`crate::structured`] on its panels.
struct StructuredSweep {
    st: Box<crate::structured::Structure>,
    panels: Vec<f64>,
    d: GridInput,
}

impl LqSolver for DenseSweep {
    fn input(&self) -> &GridInput {
        &self.d
    }
    fn scaled(self: Box<Self>, s: f64) -> Box<dyn LqSolver> {
        Box::new(DenseSweep {
            d: scaled_input(&self.d, s),
            steps: self.steps,
        })
    }
    fn motion(
        &self,
        sys: &MultiPlant,
        lambda: &[f64],
        x0: &DVector<f64>,
        horizon: f64,
    ) -> Result<Motion> {
        let q = sys.weighted_q(lambda);
        let g = sys.weighted_g(lambda);
        let sched = solve_lq(
            &sys.a,
            &sys.b,
            &q,
            &sys.r,
            horizon,
            &g,
            self.d.clone(),
            Some(self.steps),
        )?;
        sched.motion(x0)
    }
    fn schedule(
        &self,
        sys: &MultiPlant,
        lambda: &[f64],
        horizon: f64,
        fine: usize,
        d_fine: &GridInput,
        _scale: f64,
    ) -> Result<(Table, f64)> {
        let mut sched = solve_lq(
            &sys.a,
            &sys.b,
            &sys.weighted_q(lambda),
            &sys.r,
            horizon,
            &sys.weighted_g(lambda),
            d_fine.clone(),
            Some(fine),
        )?;
        sched.residual = sched.compute_residual();
        crate::interrupt::poll_now()?; // the residual stops early (NaN) once interrupted
        Ok((sched.gain_table(), sched.residual))
    }
    fn d_error(&self, sys: &MultiPlant, horizon: f64, fine: usize) -> Result<f64> {
        Ok(d_midpoint_error(sys, horizon, fine)?.0)
    }
}

impl LqSolver for StructuredSweep {
    fn input(&self) -> &GridInput {
        &self.d
    }
    /// Weights below [`WEIGHT_FLOOR`] set to zero (and the rest renormalised): the master's
    /// interior point leaves the inactive plants at its tolerance (~1e-13), not at zero, and
    /// the sweep leaves plants of zero weight out (its cost is quadratic in the support).
    fn weights(&self, lambda: &[f64]) -> Vec<f64> {
        let mut l = lambda.to_vec();
        if l.iter().any(|v| *v != 0.0 && *v < WEIGHT_FLOOR) {
            l.iter_mut()
                .filter(|v| **v < WEIGHT_FLOOR)
                .for_each(|v| *v = 0.0);
            if project_simplex(&mut l).is_none() {
                return lambda.to_vec();
            }
        }
        l
    }
    fn scaled(self: Box<Self>, s: f64) -> Box<dyn LqSolver> {
        let StructuredSweep { st, panels, d } = *self;
        Box::new(StructuredSweep {
            st,
            panels,
            d: scaled_input(&d, s),
        })
    }
    fn motion(
        &self,
        _sys: &MultiPlant,
        lambda: &[f64],
        x0: &DVector<f64>,
        _horizon: f64,
    ) -> Result<Motion> {
        let sw = self.st.solve(lambda, &self.panels, &self.d, false)?;
        sw.motion(&self.st, x0, &self.panels, &self.d)
    }
    fn schedule(
        &self,
        _sys: &MultiPlant,
        lambda: &[f64],
        horizon: f64,
        fine: usize,
        _d_fine: &GridInput,
        scale: f64,
    ) -> Result<(Table, f64)> {
        // The search's d was scaled (exactly, by a power of two): the schedule's is not.
        let sw = self.st.solve(
            lambda,
            &self.panels,
            &scaled_input(&self.d, 1.0 / scale),
            true,
        )?;
        Ok((sw.gain_table(horizon, fine), sw.residual))
    }
    fn d_error(&self, sys: &MultiPlant, _horizon: f64, _fine: usize) -> Result<f64> {
        Ok(d_node_error(sys, &self.panels)?.0)
    }
}

/// The values of a sampled known input.
fn input_values(d: &GridInput) -> Box<dyn Iterator<Item = &f64> + '_> {
    match d {
        GridInput::Zero => Box::new(std::iter::empty()),
        GridInput::Constant(v) => Box::new(v.iter()),
        GridInput::Nodes(v) => Box::new(v.iter().flat_map(|x| x.iter())),
    }
}

/// A sampled known input times `s`.
fn scaled_input(d: &GridInput, s: f64) -> GridInput {
    match d {
        GridInput::Zero => GridInput::Zero,
        GridInput::Constant(v) => GridInput::Constant(v * s),
        GridInput::Nodes(v) => GridInput::Nodes(v.iter().map(|x| x * s).collect()),
    }
}

/// The solve at λ from the *scaled* x0 (the solver's d is scaled alike); `unscale` (the
/// inverse of the scale) turns the scaled costs back into the problem's, `h·unscale²`.
fn solve(
    oracle: &dyn LqSolver,
    sys: &MultiPlant,
    lambda: &[f64],
    x0: &DVector<f64>,
    horizon: f64,
    unscale: f64,
) -> Result<Column> {
    let lambda = &oracle.weights(lambda)[..];
    let motion: Result<Motion> = oracle.motion(sys, lambda, x0, horizon);
    let motion = match motion {
        Ok(m) => Some(m),
        // The Riccati solve succeeded but the state left the float range: an iterate with
        // infinite costs (a valid, useless upper bound), not a failed design.
        Err(Error::Design { .. }) => None,
        Err(e) => return Err(e),
    };
    let costs_s: Vec<f64> = match &motion {
        Some(mo) => sys
            .plants
            .iter()
            .enumerate()
            .map(|(a, p)| {
                let h = mo.cost(sys.x_offsets[a], &p.q, &p.g, &sys.r);
                if h.is_nan() {
                    f64::INFINITY // ∞·0 in an overflowing quadratic form
                } else {
                    h
                }
            })
            .collect(),
        None => vec![f64::INFINITY; sys.n_plants()],
    };
    Ok(Column {
        lambda: lambda.to_vec(),
        // In two factors: unscale² alone may overflow where h·unscale² does not, and
        // 0·∞ would be NaN.
        costs: costs_s.iter().map(|h| h * unscale * unscale).collect(),
        costs_s,
        motion,
    })
}

/// The state of the outer search: every solve so far and the bracket.
struct Search {
    cols: Vec<Column>,
    history: Vec<Iterate>,
    lower: f64,
    best: usize,
    tol: f64,
}

impl Search {
    /// Records a solve; true when the certified gap is within tolerance.
    fn evaluate(&mut self, col: Column) -> bool {
        // Plants of zero weight are not in D(λ) (0·∞ = 0: their cost may have overflowed).
        let dual: f64 = col
            .costs
            .iter()
            .zip(&col.lambda)
            .filter(|(_, l)| **l > 0.0)
            .map(|(h, l)| h * l)
            .sum();
        let upper = col.costs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        self.history.push(Iterate {
            lambda: col.lambda.clone(),
            costs: col.costs.clone(),
            dual,
            upper,
        });
        if dual.is_finite() {
            self.lower = self.lower.max(dual);
        }
        if self.history.len() == 1 || upper < self.history[self.best].upper {
            self.best = self.history.len() - 1;
        }
        self.cols.push(col);
        self.gap() <= self.tol * self.history[self.best].upper.abs().max(1.0)
    }
    fn gap(&self) -> f64 {
        self.history[self.best].upper - self.lower
    }
    fn rel_gap(&self) -> f64 {
        self.gap() / self.history[self.best].upper.abs().max(1.0)
    }

    /// Newton steps on the face of the best iterate's support, Jacobian by forward differences
    /// (each difference solve is itself a certified iterate). Returns Some(true) when converged,
    /// None when the face does not fit (one active plant, or the step leaves the simplex).
    #[allow(clippy::too_many_arguments)]
    fn newton(
        &mut self,
        sys: &MultiPlant,
        x0: &DVector<f64>,
        horizon: f64,
        unscale: f64,
        oracle: &dyn LqSolver,
        max_it: usize,
    ) -> Result<Option<bool>> {
        if !self.cols[self.best].finite() {
            return Ok(None);
        }
        let lam0 = self.history[self.best].lambda.clone();
        let act: Vec<usize> = (0..lam0.len()).filter(|&a| lam0[a] > 1e-7).collect();
        if act.len() < 2 {
            return Ok(None);
        }
        let na = act.len() - 1;
        let resid = |h: &[f64]| DVector::from_fn(na, |i, _| h[act[i + 1]] - h[act[0]]);
        let mut lam = lam0;
        let mut f = resid(&self.cols[self.best].costs_s);
        for _ in 0..4 {
            if self.history.len() + na + 1 > max_it {
                return Ok(None);
            }
            let eps = 1e-6;
            let mut jac = DMatrix::zeros(na, na);
            for j in 0..na {
                let mut l = lam.clone();
                let shift = if l[act[0]] > eps { eps } else { -eps };
                l[act[j + 1]] += shift;
                l[act[0]] -= shift;
                let col = solve(oracle, sys, &l, x0, horizon, unscale)?;
                if !col.finite() {
                    return Ok(self.evaluate(col).then_some(true));
                }
                let fj = resid(&col.costs_s);
                jac.set_column(j, &((fj - &f) / shift));
                if self.evaluate(col) {
                    return Ok(Some(true));
                }
            }
            let Some(dy) = jac.lu().solve(&(-&f)) else {
                return Ok(None);
            };
            let mut next = lam.clone();
            for j in 0..na {
                next[act[j + 1]] += dy[j];
                next[act[0]] -= dy[j];
            }
            if next.iter().any(|v| !v.is_finite() || *v < -1e-12) {
                return Ok(None); // the face is wrong: let the master move λ
            }
            if project_simplex(&mut next).is_none() {
                return Ok(None);
            }
            let col = solve(oracle, sys, &next, x0, horizon, unscale)?;
            if !col.finite() {
                return Ok(self.evaluate(col).then_some(true));
            }
            f = resid(&col.costs_s);
            lam = next;
            if self.evaluate(col) {
                return Ok(Some(true));
            }
        }
        Ok(Some(false))
    }
}

/// Samples the stacked d on the grid: zero, constant, or one value per node.
pub fn grid_input(sys: &MultiPlant, horizon: f64, steps: usize) -> Result<GridInput> {
    if sys.d_is_time_varying() {
        let h = horizon / steps as f64;
        return Ok(GridInput::Nodes(
            (0..=steps)
                .map(|k| sys.d_at(k as f64 * h))
                .collect::<Result<_>>()?,
        ));
    }
    let d0 = sys.d_at(0.0)?;
    Ok(if d0.iter().all(|v| *v == 0.0) {
        GridInput::Zero
    } else {
        GridInput::Constant(d0)
    })
}

/// The restricted master problem over the columns found so far, as an SOCP for clarabel.
///
/// The state is affine in u with the same x0 and d, so along `u = u_b + Σ φ_i (u_i − u_b)` (u_b the
/// best column so far) every cost is an exact quadratic,
/// `h_a(φ) = h_a(u_b) + g_a'φ + ½ φ'W_a φ`, with `g_a`, `W_a` the bilinear cost forms of the
/// difference motions. The master
///
/// ```text
/// min_{φ, t} t   s.t.  h_a(φ) ≤ t  (a = 1..N)        (N rotated second-order cones)
/// ```
///
/// is the min-max problem restricted to the affine span of the columns, and the multipliers of
/// its N cone constraints are weights λ on the simplex (stationarity in t gives Σλ = 1). They are
/// the next λ: the LQ solve at λ is the exact minimiser of Σλ_a h_a over all u, so it adds the
/// column the restricted problem lacks (column generation, i.e. Dantzig–Wolfe on the dual of
/// Kelley's cutting-plane LP). Unlike Kelley's planes in λ, the master sees the curvature of
/// every h_a, which is why it converges in a handful of solves. The differences are formed
/// sample by sample before any product, so late columns that differ from u_b by 1e-8 keep
/// their relative precision (a Gram matrix of the columns themselves would lose it to
/// cancellation), and each direction is scaled to unit curvature.
///
/// Scaling (the multipliers λ do not change under either): the costs are normalised to
/// max_a h_a(u_b) ≈ 1 (the base motion times a power of two σ, costs times σ²), so the cone
/// problem is as well conditioned for |x0| = 1e6 as for 1; and each difference motion is
/// scaled by a power of two to entries ≤ 1 before any product, so the forms cannot overflow
/// for columns whose costs are far above the base's.
fn master(sys: &MultiPlant, base: &Column, others: &[&Column]) -> Result<Vec<f64>> {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{
        DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
    };
    let nplants = sys.n_plants();
    let base_motion = base
        .motion
        .as_ref()
        .ok_or_else(|| Error::design("min-max master: the best iterate has no finite motion"))?;
    let c_max = base.costs_s.iter().cloned().fold(0.0, f64::max);
    let sigma = if c_max > 0.0 && c_max.is_finite() {
        pow2(-(c_max.log2() / 2.0).round())
    } else {
        1.0
    };
    let base_s = scaled(base_motion, sigma);
    let deltas: Vec<Motion> = others
        .iter()
        .filter_map(|c| c.motion.as_ref())
        .map(|m| {
            let d = m.minus(base_motion);
            let big =
                d.x.iter()
                    .chain(&d.u)
                    .flat_map(|v| v.iter())
                    .fold(0.0f64, |a, v| a.max(v.abs()));
            let s = if big > 0.0 && big.is_finite() {
                pow2(-big.log2().ceil())
            } else {
                1.0
            };
            scaled(&d, s)
        })
        .collect();
    let k = deltas.len();
    let mut g = vec![DVector::<f64>::zeros(k); nplants];
    let mut w = vec![DMatrix::<f64>::zeros(k, k); nplants];
    for (a, p) in sys.plants.iter().enumerate() {
        let off = sys.x_offsets[a];
        for i in 0..k {
            g[a][i] = 2.0 * base_s.cross(&deltas[i], off, &p.q, &p.g, &sys.r);
            for j in 0..=i {
                let v = 2.0 * deltas[i].cross(&deltas[j], off, &p.q, &p.g, &sys.r);
                w[a][(i, j)] = v;
                w[a][(j, i)] = v;
            }
        }
    }
    let costs_s: Vec<f64> = base.costs_s.iter().map(|h| h * sigma * sigma).collect();
    if !(g.iter().all(|v| v.iter().all(|x| x.is_finite()))
        && w.iter().all(|m| m.iter().all(|x| x.is_finite()))
        && costs_s.iter().all(|h| h.is_finite()))
    {
        return Err(Error::design(
            "min-max master: the cost forms of the iterates are not finite (the nominal motions are too large for floating point); scale x0 and d down or shorten T",
        ));
    }
    // Unit curvature per direction, then drop the directions no plant sees (collinear columns).
    let wsum = w.iter().fold(DMatrix::zeros(k, k), |acc, x| acc + x);
    let scale = DVector::from_fn(k, |i, _| 1.0 / wsum[(i, i)].max(f64::MIN_POSITIVE).sqrt());
    let dsc = DMatrix::from_diagonal(&scale);
    let e = crate::linalg::sym(&(&dsc * &wsum * &dsc)).symmetric_eigen();
    let emax = e.eigenvalues.max().max(f64::MIN_POSITIVE);
    let keep: Vec<usize> = (0..k)
        .filter(|&i| e.eigenvalues[i] > 1e-11 * emax)
        .collect();
    if keep.is_empty() {
        return Err(Error::design(
            "min-max master: the iterates' motions differ in no direction any plant's cost sees, so λ cannot be improved; loosen `tol` or check that x0 and d excite the plants",
        ));
    }
    // φ = D V_keep ψ
    let basis = &dsc * DMatrix::from_fn(k, keep.len(), |r, c| e.eigenvectors[(r, keep[c])]);
    let kk = keep.len();
    let nv = kk + 1; // ψ, t
    let c0 = costs_s.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let mut b = Vec::new();
    let mut cones = Vec::new();
    for a in 0..nplants {
        let ga = basis.transpose() * &g[a];
        let wa = crate::linalg::sym(&(basis.transpose() * &w[a] * &basis));
        let ea = wa.symmetric_eigen();
        let eamax = ea.eigenvalues.max().max(f64::MIN_POSITIVE);
        let ka: Vec<usize> = (0..kk)
            .filter(|&i| ea.eigenvalues[i] > 1e-14 * eamax)
            .collect();
        let ca = costs_s[a] - c0;
        let mut lin = ga.iter().cloned().collect::<Vec<f64>>();
        lin.push(-1.0);
        rows.push(lin.clone()); // s0 = t − c_a − g'ψ + ½
        b.push(0.5 - ca);
        for &i in &ka {
            let sc = ea.eigenvalues[i].sqrt();
            let mut r = vec![0.0; nv];
            for j in 0..kk {
                r[j] = -sc * ea.eigenvectors[(j, i)];
            }
            rows.push(r);
            b.push(0.0);
        }
        rows.push(lin); // s_last = t − c_a − g'ψ − ½
        b.push(-0.5 - ca);
        cones.push(SupportedConeT::SecondOrderConeT(ka.len() + 2));
    }
    let m = rows.len();
    let (mut colptr, mut rowval, mut nzval) = (vec![0usize], Vec::new(), Vec::new());
    for j in 0..nv {
        for (i, r) in rows.iter().enumerate() {
            if r[j] != 0.0 {
                rowval.push(i);
                nzval.push(r[j]);
            }
        }
        colptr.push(rowval.len());
    }
    let a = CscMatrix::new(m, nv, colptr, rowval, nzval);
    let p = CscMatrix::<f64>::zeros((nv, nv));
    let mut q = vec![0.0; nv];
    q[kk] = 1.0;
    // Tight tolerances first (λ's accuracy sets how far the gap can close), looser ones if that
    // fails numerically. Any λ on the simplex gives a valid bracket, so a less accurate λ only
    // costs iterations, never correctness.
    let mut status = SolverStatus::Unsolved;
    let mut z = Vec::new();
    for tol in [1e-12, 1e-10, 1e-8] {
        let settings = DefaultSettings {
            verbose: std::env::var_os("OISM_CLARABEL_VERBOSE").is_some(),
            tol_gap_abs: tol,
            tol_gap_rel: tol,
            tol_feas: tol,
            max_iter: 200,
            ..Default::default()
        };
        let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
            .map_err(|e| Error::design(format!("clarabel setup failed: {e}")))?;
        solver.solve();
        status = solver.solution.status;
        if matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
            z = solver.solution.z.clone();
            break;
        }
    }
    if z.is_empty() {
        return Err(Error::design(format!(
            "clarabel could not solve the min-max master problem: status {status:?}"
        )));
    }
    // λ_a = z0 + z_last of cone a.
    let mut lam = Vec::with_capacity(nplants);
    let mut off = 0;
    for c in &cones {
        let SupportedConeT::SecondOrderConeT(dim) = *c else {
            unreachable!("only SOCs")
        };
        lam.push(z[off] + z[off + dim - 1]);
        off += dim;
    }
    project_simplex(&mut lam).ok_or_else(|| {
        Error::design(format!(
            "clarabel returned unusable multipliers (status {status:?})"
        ))
    })?;
    Ok(lam)
}

/// 2^e (exact scaling).
fn pow2(e: f64) -> f64 {
    2f64.powi(e.clamp(-1000.0, 1000.0) as i32)
}

/// `m` times `s`, sample by sample.
fn scaled(m: &Motion, s: f64) -> Motion {
    Motion {
        x: m.x.iter().map(|v| v * s).collect(),
        u: m.u.iter().map(|v| v * s).collect(),
        w: m.w.clone(),
    }
}

fn argmax(v: &[f64]) -> usize {
    (0..v.len()).fold(0, |b, i| if v[i] > v[b] { i } else { b })
}

/// Clips rounding-level negatives and renormalises onto the simplex.
fn project_simplex(lam: &mut [f64]) -> Option<()> {
    for v in lam.iter_mut() {
        if !v.is_finite() {
            return None;
        }
        *v = v.max(0.0);
    }
    let s: f64 = lam.iter().sum();
    if s <= 0.0 {
        return None;
    }
    lam.iter_mut().for_each(|v| *v /= s);
    Some(())
}

/// The min-max LQ design of docs/method.md §4: λ* with a certified bracket `lower_bound ≤ V* ≤ value`.
///
/// `x0` is the nominal initial state (an estimate in practice): P does not depend on it, but p
/// through the costs, and so λ*, do.
pub fn minmax_lq(
    sys: &MultiPlant,
    x0: &DVector<f64>,
    horizon: f64,
    opts: &MinMaxOptions,
) -> Result<MinMaxDesign> {
    minmax_lq_with(sys, x0, horizon, opts, RiccatiMethod::Auto)
}

/// [`minmax_lq`] with a chosen Riccati solver (both give the same design to ~1e-10; the dense
/// one is faster for small n̄, the structured one for large, see [`STRUCTURED_MIN_N`]).
pub fn minmax_lq_with(
    sys: &MultiPlant,
    x0: &DVector<f64>,
    horizon: f64,
    opts: &MinMaxOptions,
    method: RiccatiMethod,
) -> Result<MinMaxDesign> {
    let n = sys.n();
    crate::linalg::check_vec("x0", x0.as_slice(), n)?;
    if !oism_core::num::norm(x0.as_slice()).is_finite() {
        return Err(Error::value(
            "x0",
            "its norm overflows (entries too large for floating point)",
        ));
    }
    if !(horizon.is_finite() && horizon > 0.0) {
        return Err(Error::value(
            "T",
            format!("horizon must be finite and > 0, got {horizon}"),
        ));
    }
    if !(opts.tol.is_finite() && opts.tol > 0.0) {
        return Err(Error::value(
            "tol",
            format!("must be finite and > 0, got {}", opts.tol),
        ));
    }
    if opts.max_iterations == 0 {
        return Err(Error::value("max_iterations", "must be >= 1"));
    }
    crate::limits::check_iterations(opts.max_iterations)?;
    let nplants = sys.n_plants();
    let structured = match method {
        RiccatiMethod::Auto => n >= STRUCTURED_MIN_N,
        RiccatiMethod::Dense => false,
        RiccatiMethod::Structured => true,
    };
    if let Some(k) = opts.grid {
        crate::limits::check_grid(k, n, 24)?;
    }
    // The stacked data of the λ search (weights λ_a ≤ 1): Ā, B̄, R, blkdiag(Q_a), blkdiag(G_a).
    let ones = vec![1.0; nplants];
    crate::linalg::check_lq_scale(
        &sys.a,
        &sys.b,
        &sys.r,
        &sys.weighted_q(&ones),
        &sys.weighted_g(&ones),
        horizon,
    )?;
    if opts.d_tol.is_nan() || opts.d_tol <= 0.0 {
        return Err(Error::value(
            "d_tol",
            format!("must be > 0 (inf: no refinement), got {}", opts.d_tol),
        ));
    }
    let (fine, oracle): (usize, Box<dyn LqSolver>) = if structured {
        use crate::structured::Structure;
        let (fine, panels) = match opts.grid {
            Some(k) => (
                k,
                Structure::uniform_panels(horizon, (k / 4).max(50).min(k)),
            ),
            None => {
                // Per-plant rates: neither the steps nor the schedule grow with N.
                let (rb, rt) = Structure::rates(sys);
                (
                    crate::riccati::grid_for_scale(rb.max(rt), horizon),
                    Structure::graded_panels(sys, horizon, 0.1, 50),
                )
            }
        };
        let d = node_input(sys, &panels)?;
        (
            fine,
            Box::new(StructuredSweep {
                st: Box::new(Structure::new(sys)),
                panels,
                d,
            }),
        )
    } else {
        let fine = match opts.grid {
            Some(k) => k,
            // Block-aware scale: the stacked Frobenius norms grow with N, the rates do not.
            None => {
                let rinv = sys.r.clone().cholesky().expect("R checked PD").inverse();
                let s2 = (sys.b.transpose() * &sys.b * rinv)
                    .symmetric_eigenvalues()
                    .amax();
                let blocks = sys
                    .plants
                    .iter()
                    .map(|p| p.a.norm().max(p.q.norm()))
                    .fold(0.0, f64::max);
                grid_for_d(
                    sys,
                    horizon,
                    crate::riccati::grid_for_scale(blocks.max(s2), horizon),
                    opts.d_tol,
                )?
            }
        };
        let steps = (fine / 4).max(50).min(fine);
        let d = grid_input(sys, horizon, steps)?;
        (fine, Box::new(DenseSweep { d, steps }))
    };
    let mut st = Search {
        cols: Vec::new(),
        history: Vec::new(),
        lower: f64::NEG_INFINITY,
        best: 0,
        tol: opts.tol,
    };
    // The search runs on x0 and d times a power of two that brings their largest entry near 1:
    // exact (the motion is linear in (x0, d), the costs scale by its square), so ordinary
    // designs are unchanged bit for bit, while |x0| = 1e150 neither overflows the costs of
    // near-vertex iterates nor conditions the master differently from |x0| = 1.
    let magnitude = x0
        .iter()
        .chain(input_values(oracle.input()))
        .fold(0.0f64, |a, v| a.max(v.abs()));
    let scale = if magnitude > 0.0 && magnitude.is_finite() {
        pow2(-magnitude.log2().round())
    } else {
        1.0
    };
    let unscale = 1.0 / scale;
    let x0_s = x0 * scale;
    let oracle = if scale == 1.0 {
        oracle
    } else {
        oracle.scaled(scale)
    };
    let mut lambda = vec![1.0 / nplants as f64; nplants];
    let mut converged = false;
    while st.history.len() < opts.max_iterations {
        crate::interrupt::poll_now()?;
        if st.evaluate(solve(&*oracle, sys, &lambda, &x0_s, horizon, unscale)?) {
            converged = true;
            break;
        }
        // Phase 2: once the bracket is narrow, the active face is known and D is smooth on it;
        // λ* is where the active costs are equal, so Newton on `h_a − h_a0 = 0` over that face
        // converges quadratically where the master's duals stall at the solver's precision.
        if st.rel_gap() < 1e-4 && st.history.len() + 2 <= opts.max_iterations {
            if let Some(done) =
                st.newton(sys, &x0_s, horizon, unscale, &*oracle, opts.max_iterations)?
            {
                converged = done;
                if done {
                    break;
                }
            }
        }
        let bi = st.best;
        if !st.cols[bi].reportable() {
            return Err(overflow_error(&st.cols[bi], x0, sys, horizon));
        }
        let last = st.cols.last().expect("evaluated");
        if !last.finite() {
            // Its motion overflowed (a plant of small weight unstable under u_λ): back off
            // towards the best λ rather than give the master an unusable column.
            lambda = last
                .lambda
                .iter()
                .zip(&st.cols[bi].lambda)
                .map(|(a, b)| 0.5 * (a + b))
                .collect();
            continue;
        }
        let others: Vec<&Column> = st
            .cols
            .iter()
            .enumerate()
            .filter(|(i, c)| *i != bi && c.finite())
            .map(|(_, c)| c)
            .collect();
        lambda = if others.is_empty() {
            // One column: the master's multiplier sits on the worst plant.
            let mut l = vec![0.0; nplants];
            l[argmax(&st.cols[bi].costs_s)] = 1.0;
            l
        } else {
            master(sys, &st.cols[bi], &others)?
        };
    }
    let Search {
        cols,
        history,
        lower,
        best,
        ..
    } = st;
    let bi = best;
    if !cols[bi].reportable() {
        return Err(overflow_error(&cols[bi], x0, sys, horizon));
    }
    let value = history[bi].upper;
    let gap = (value - lower).max(0.0);
    if !converged {
        return Err(Error::design(format!(
            "min-max did not reach the gap target: gap {gap:.3e} > tol {:.1e} after {} Riccati solves (value {value:.10}, lower bound {lower:.10})",
            opts.tol,
            history.len()
        )));
    }
    // The schedule the loop uses, on the fine grid at λ*.
    let lam_best = cols[bi].lambda.clone();
    let d_fine = grid_input(sys, horizon, fine)?;
    let (schedule, riccati_residual) =
        oracle.schedule(sys, &lam_best, horizon, fine, &d_fine, scale)?;
    let best_col = &cols[bi];
    let d_table = match &d_fine {
        GridInput::Nodes(v) => Table {
            t0: 0.0,
            h: horizon / fine as f64,
            width: n,
            values: v.iter().flat_map(|x| x.iter().cloned()).collect(),
            slopes: Vec::new(),
        },
        GridInput::Constant(v) => Table::constant(v.as_slice())?,
        GridInput::Zero => Table::constant(&vec![0.0; n])?,
    };
    // Where d is interpolated linearly: the fine grid (dense), the sweep's panels (structured).
    let d_error = oracle.d_error(sys, horizon, fine)?;
    Ok(MinMaxDesign {
        system: sys.clone(),
        x0: x0.clone(),
        horizon,
        weights: best_col.lambda.clone(),
        costs: best_col.costs.clone(),
        value,
        lower_bound: lower,
        gap,
        iterations: history.len(),
        history,
        schedule,
        d_table,
        riccati_residual,
        d_error,
    })
}

/// The linear-interpolation error of d on `steps` uniform steps over [0, T], estimated at the
/// midpoints: `(max_k |d(t_k + h/2) − (d_k + d_{k+1})/2|, max_k |d_k|)` (max norms; zeros for
/// a constant d). The estimate is the error's leading term `h²/8 |d''|`.
pub fn d_midpoint_error(sys: &MultiPlant, horizon: f64, steps: usize) -> Result<(f64, f64)> {
    if !sys.d_is_time_varying() {
        return Ok((0.0, 0.0));
    }
    let h = horizon / steps as f64;
    let t: Vec<f64> = (0..=steps).map(|k| k as f64 * h).collect();
    d_node_error(sys, &t)
}

/// [`d_midpoint_error`] on any increasing nodes `t`.
pub fn d_node_error(sys: &MultiPlant, t: &[f64]) -> Result<(f64, f64)> {
    if !sys.d_is_time_varying() || t.is_empty() {
        return Ok((0.0, 0.0));
    }
    let amax = |v: &DVector<f64>| v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    let mut prev = sys.d_at(t[0])?;
    let (mut err, mut scale) = (0.0f64, amax(&prev));
    for w in t.windows(2) {
        let next = sys.d_at(w[1])?;
        let mid = sys.d_at(0.5 * (w[0] + w[1]))?;
        err = err.max(amax(&(mid - (&prev + &next) * 0.5)));
        scale = scale.max(amax(&next));
        prev = next;
    }
    Ok((err, scale))
}

/// `fine`, or a finer grid on which the estimated interpolation error of a time-varying d is
/// at most `d_tol · max|d|` (it falls as h²), capped at [`D_GRID_MAX`] steps.
pub fn grid_for_d(sys: &MultiPlant, horizon: f64, fine: usize, d_tol: f64) -> Result<usize> {
    if !sys.d_is_time_varying() || d_tol.is_infinite() {
        return Ok(fine);
    }
    let n = sys.n();
    let cap = D_GRID_MAX.min(D_GRID_VALUES / (n * n + n)).max(fine);
    let mut steps = fine;
    for _ in 0..6 {
        let (err, scale) = d_midpoint_error(sys, horizon, steps)?;
        let target = d_tol * scale;
        if err <= target || steps >= cap {
            break;
        }
        // Error ∝ h²: the predicted step count, 10 % to spare, at least 1.5× the last.
        let want = (steps as f64 * (err / target).sqrt() * 1.1).ceil() as usize;
        steps = want.max(steps * 3 / 2).min(cap);
    }
    Ok(steps)
}

/// The error for a design whose best iterate's costs are not finite: what to change.
fn overflow_error(col: &Column, x0: &DVector<f64>, sys: &MultiPlant, horizon: f64) -> Error {
    let d0 = sys
        .d_at(0.0)
        .map(|d| crate::linalg::safe_norm_vec(d.as_slice()));
    Error::design(format!(
        "the costs h_a = {:?} at λ = {:?} are not finite: the nominal motion overflows floating point over T = {horizon} (|x0| = {:.3e}, |d(0)| = {}); scale x0 and d down (P and K do not depend on them; with d = 0, λ* does not depend on the scale of x0) or shorten T",
        col.costs,
        col.lambda,
        crate::linalg::safe_norm_vec(x0.as_slice()),
        d0.map_or_else(|_| "?".into(), |v| format!("{v:.3e}")),
    ))
}

/// The known input at arbitrary node times: zero, constant, or its values at the nodes.
pub fn node_input(sys: &MultiPlant, t: &[f64]) -> Result<GridInput> {
    if sys.d_is_time_varying() {
        return Ok(GridInput::Nodes(
            t.iter().map(|&ti| sys.d_at(ti)).collect::<Result<_>>()?,
        ));
    }
    let d0 = sys.d_at(0.0)?;
    Ok(if d0.iter().all(|v| *v == 0.0) {
        GridInput::Zero
    } else {
        GridInput::Constant(d0)
    })
}
