//! What a run measured and how it holds against the design's promise: [`Summary`] (over every
//! sample), the [`Promise`] (the bound q of A2, μ of A3, the design's x(0); docs/method.md §1.1)
//! and the [`Check`]s with their tolerances (estimate converged by t_c, §3; sliding kept, |s| of
//! order β·dt, §2 and §5.2; achieved cost within [`COST_TOL`] of the min-max value, §4).
use super::{CostWeights, SimOptions};
use nalgebra::DMatrix;
use oism_core::{Controller, Error, Result};
use serde::Serialize;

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

/// The run against the promise (see [`Summary::checks`]).
pub(super) fn checks(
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

/// `x'Q x` for a square Q (column-major, as nalgebra stores it) of x's size: Σ_j (Σ_i q_ij x_i) x_j,
/// each column's sum in row order (fixed sizes up to 6: the same sums, unrolled).
#[inline]
fn quad(q: &DMatrix<f64>, x: &[f64]) -> f64 {
    let q = q.as_slice();
    match x.len() {
        0 => 0.0,
        1 => quad_n::<1>(q, x),
        2 => quad_n::<2>(q, x),
        3 => quad_n::<3>(q, x),
        4 => quad_n::<4>(q, x),
        5 => quad_n::<5>(q, x),
        6 => quad_n::<6>(q, x),
        n => {
            let mut acc = 0.0;
            for (col, xj) in q.chunks_exact(n).zip(x) {
                let mut c = 0.0;
                for (qij, xi) in col.iter().zip(x) {
                    c += qij * xi;
                }
                acc += c * xj;
            }
            acc
        }
    }
}

#[inline(always)]
fn quad_n<const N: usize>(q: &[f64], x: &[f64]) -> f64 {
    let x: &[f64; N] = x.try_into().expect("size");
    let mut acc = 0.0;
    for (col, xj) in q[..N * N].chunks_exact(N).zip(x) {
        let mut c = 0.0;
        for i in 0..N {
            c += col[i] * x[i];
        }
        acc += c * xj;
    }
    acc
}

/// The achieved costs of docs/method.md §4 summed over the samples of a run (the one formula
/// of `simulate_with` and `simulate_embedded`): per plant, trapezoid on ½∫x_a'Q_a x_a, the held
/// u0 exact on ½∫u0'R u0 (every sample but the last), ½ x_a(T)'G_a x_a(T) at the last; and
/// ∫u0'R u0, ∫u'R u (the effort) when the applied u is given.
pub(super) struct CostSum<'a> {
    w: &'a CostWeights,
    xo: &'a [usize],
    steps: usize,
    dt: f64,
    /// Σ per plant; the achieved h_a after the last sample.
    pub running: Vec<f64>,
    /// ∫ u0'R u0.
    pub effort_u0: f64,
    /// ∫ u'R u.
    pub effort_u: f64,
}

impl<'a> CostSum<'a> {
    /// Checks the weights' shapes against the plants (`xo`: the state offsets) and m.
    pub fn new(
        w: &'a CostWeights,
        xo: &'a [usize],
        m: usize,
        steps: usize,
        dt: f64,
    ) -> Result<Self> {
        let np = xo.len() - 1;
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
        Ok(CostSum {
            w,
            xo,
            steps,
            dt,
            running: vec![0.0; np],
            effort_u0: 0.0,
            effort_u: 0.0,
        })
    }

    /// Sample j at the true x, with the controller's u0 and (for the effort) the applied u.
    #[inline]
    pub fn add(&mut self, j: usize, x: &[f64], u0: &[f64], u: Option<&[f64]>) {
        let (dt, steps, w) = (self.dt, self.steps, self.w);
        let wx = if j == 0 || j == steps { 0.5 * dt } else { dt };
        let ucost = if j < steps { dt * quad(&w.r, u0) } else { 0.0 };
        self.effort_u0 += ucost;
        if let (Some(u), true) = (u, j < steps) {
            self.effort_u += dt * quad(&w.r, u);
        }
        for (a, r) in self.running.iter_mut().enumerate() {
            let xa = &x[self.xo[a]..self.xo[a + 1]];
            *r += wx * quad(&w.q[a], xa) + ucost;
            if j == steps {
                *r = 0.5 * *r + 0.5 * quad(&w.g[a], xa);
            }
        }
    }
}

/// An upper bound on the gap `|u0(x̂) − u0(x)|` of the LQ law `u0 = −(K(t) x + k(t))` as the
/// loop computes it, from the schedule's row norms: with `K(t) = Σ_r c_r K_r` (the rows and, for a
/// Hermite table, the slopes around t), `|K(t) e| ≤ Σ_r |c_r| ‖K_r‖ |e|` summed over the inputs,
/// plus the rounding of the two products (each within `(n̄ + 8)·ε` of `Σ_r |c_r| (‖K_r‖|x| +
/// |k_r|)`, taken 16 times over). The loop computes u0 at the true state only on samples whose
/// bound could set a new max gap: the max is the same, and u0(x) is not needed elsewhere.
pub(super) struct GapBound<'a> {
    tab: &'a oism_core::Table,
    /// Per table row: Σ_i ‖K_i‖ over the inputs, then Σ_i |k_i|; the same of the slopes.
    norms: Vec<[f64; 4]>,
    eps: f64,
}

impl<'a> GapBound<'a> {
    pub fn new(tab: &'a oism_core::Table, n: usize, m: usize) -> Self {
        let split = |r: &[f64]| -> [f64; 2] {
            let k: f64 = (0..m)
                .map(|i| oism_core::num::norm(&r[i * n..(i + 1) * n]))
                .sum();
            let c: f64 = r[m * n..m * n + m].iter().map(|v| v.abs()).sum();
            [k, c]
        };
        let norms = (0..tab.rows())
            .map(|i| {
                let [k, c] = split(tab.row(i));
                let [sk, sc] = if tab.is_hermite() {
                    split(tab.slope_row(i))
                } else {
                    [0.0, 0.0]
                };
                [k, c, sk, sc]
            })
            .collect();
        GapBound {
            tab,
            norms,
            eps: 16.0 * (n as f64 + 8.0) * f64::EPSILON,
        }
    }

    /// The bound at t for `|x − x̂| = e` and `|x| = xn` (NaN for non-finite input).
    #[inline]
    pub fn at(&self, t: f64, e: f64, xn: f64) -> f64 {
        let nm = &self.norms;
        // Σ |c_r| ‖K_r‖ (the exact gap's factor) and Σ |c_r| |k_r| (the rounding's), c_r ≤ 1.
        let (g, gk) = if nm.len() == 1 {
            (nm[0][0], nm[0][1])
        } else {
            let (i, w) = self.tab.locate(t);
            let (a, b) = (&nm[i], &nm[i + 1]);
            if self.tab.is_hermite() {
                let c = oism_core::schedule::hermite_weights(w, self.tab.h);
                let c = c.map(f64::abs);
                (
                    c[0] * a[0] + c[1] * b[0] + c[2] * a[2] + c[3] * b[2],
                    c[0] * a[1] + c[1] * b[1] + c[2] * a[3] + c[3] * b[3],
                )
            } else {
                (a[0] + b[0], a[1] + b[1])
            }
        };
        // |x̂| ≤ |x| + e; a relative 1e-9 on top for the rounding of the bound itself.
        (g * e + self.eps * (g * (2.0 * xn + e) + 2.0 * gk)) * (1.0 + 1e-9)
    }
}

/// `out_a = max(out_a, |e_a|²)` per plant block of NA states (the plants of one size): the
/// same sum as `dot_small(e_a, e_a)`, with no per-plant window or length dispatch.
#[inline(always)]
pub(super) fn max_sq_blocks<const NA: usize>(out: &mut [f64], err: &[f64]) {
    for (o, e) in out.iter_mut().zip(err.chunks_exact(NA)) {
        let e: &[f64; NA] = e.try_into().expect("block");
        *o = o.max(oism_core::num::dot_small(e, e));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::{simulate_with, Gamma, SplitMix64};
    use crate::{examples, minmax_lq, Bound, ControllerSpec, MinMaxOptions};

    fn paper_controller(dt: f64) -> Controller {
        let sys = examples::paper_system();
        let des = minmax_lq(&sys, &examples::paper_x0(), 5.0, &MinMaxOptions::default()).unwrap();
        ControllerSpec::new(Bound::Constant(1.0), 2.0, dt)
            .from_design(&des)
            .unwrap()
            .0
    }

    /// The bound holds for the gap as `lq_control` computes it, from errors of 1 down to 0
    /// (where the rounding of the two products is all there is).
    #[test]
    fn gap_bound_is_above_the_computed_gap() {
        let ctrl = paper_controller(1e-3);
        let (n, m) = (ctrl.n(), ctrl.m());
        let gb = GapBound::new(&ctrl.config().schedule, n, m);
        let mut rng = SplitMix64::new(7);
        let (mut row, mut a, mut b) = (vec![0.0; m * (n + 1)], vec![0.0; m], vec![0.0; m]);
        for k in 0..4000i32 {
            let t = rng.uniform() * 6.0 - 0.5;
            let scale = 10f64.powi(k % 8 - 1);
            let x: Vec<f64> = (0..n)
                .map(|_| scale * (2.0 * rng.uniform() - 1.0))
                .collect();
            let size = if k % 5 == 0 {
                0.0
            } else {
                10f64.powi(-(k % 17))
            };
            let xh: Vec<f64> = x
                .iter()
                .map(|v| v + size * (2.0 * rng.uniform() - 1.0))
                .collect();
            ctrl.lq_control(t, &x, &mut row, &mut a);
            ctrl.lq_control(t, &xh, &mut row, &mut b);
            let gap = a
                .iter()
                .zip(&b)
                .map(|(p, q)| (p - q) * (p - q))
                .sum::<f64>()
                .sqrt();
            let e =
                oism_core::num::norm(&x.iter().zip(&xh).map(|(p, q)| p - q).collect::<Vec<_>>());
            let bound = gb.at(t, e, oism_core::num::norm(&x));
            assert!(
                gap <= bound,
                "t = {t}: gap {gap:e} > bound {bound:e} (e = {e:e})"
            );
        }
    }

    /// Skipping u0(x) where the bound says the gap cannot set a new max leaves the max as if
    /// every settled sample were computed (here: every sample recorded, the gap from the rows).
    #[test]
    fn settled_u0_gap_is_the_max_over_every_settled_sample() {
        let ctrl = paper_controller(1e-3);
        let x0 = examples::paper_x0();
        let g = Gamma::sine(1.0, 1.0, 0.0);
        let run = |every: usize| {
            let opts = crate::simulate::SimOptions {
                horizon: Some(5.0),
                record_every: every,
                ..Default::default()
            };
            simulate_with(&ctrl, x0.as_slice(), &g, &opts).unwrap()
        };
        let (all, few) = (run(1), run(1_000_000));
        let mut gap = 0.0f64;
        for i in 0..all.t.len() {
            if all.t[i] >= all.summary.settle_time {
                let d: f64 = all
                    .u0
                    .row(i)
                    .iter()
                    .zip(all.u0_true.row(i))
                    .map(|(p, q)| (p - q) * (p - q))
                    .sum::<f64>()
                    .sqrt();
                gap = gap.max(d);
            }
        }
        assert!(gap > 0.0);
        assert_eq!(all.summary.settled_u0_gap.to_bits(), gap.to_bits());
        assert_eq!(few.summary.settled_u0_gap.to_bits(), gap.to_bits());
    }
}
