//! The Luenberger prior and its a-priori bound (docs/method.md §3.1): the gain **L** from the
//! dual Riccati equation `Ã P + P Ã' − P C'C P + I = 0`, `L = P C'`, with `Â = Ã − L C` Hurwitz;
//! **κ, η** from `Â'P_l + P_l Â = −I` (`κ = √cond(P_l)`, `η = 1/(2 λ_max(P_l))`, the paper's
//! eq. (24)); `r_0 = √N μ + |x̃(0)|`; and the envelope **b(t)** `≥ |x − x̃(t)|`, with the bounds
//! `b_M(t) ≥ sup_{s ≥ t} |M r(s)|` for every M the other gains need (GCA, CÃ^k, CÃ^kÂ,
//! CÂ^{l+1}, I), tabulated on the grid of [`super::Grid`].
use super::solvers::{care, lyap, norm2, norm2_lanczos_products, norm2_upper};
use super::spec::{Bound, BoundKind, ControllerSpec};
use crate::model::MultiPlant;
use nalgebra::{DMatrix, DVector};
use oism_core::{Error, Profile, Result, Table};
use std::collections::VecDeque;

/// L, Â, the real parts of Â's eigenvalues (largest first) and what was computed beside them.
pub(super) type Prior<T> = (DMatrix<f64>, DMatrix<f64>, Vec<f64>, T);

/// L (given or from the dual CARE), `Â = Ã − L C`, the real parts of its eigenvalues,
/// largest first, and `after(Â)` (computed beside the eigenvalues from n̄ ≥ 64 on); refuses a
/// non-Hurwitz Â (before any use of `after`'s result).
pub(super) fn gain<T: Send>(
    sys: &MultiPlant,
    spec: &ControllerSpec,
    overridden: &mut Vec<String>,
    after: impl Fn(&DMatrix<f64>) -> T + Sync,
) -> Result<Prior<T>> {
    let (n, p) = (sys.n(), sys.p());
    let at = &sys.a_tilde;
    let c = &sys.c;
    // The Newton–Kleinman solution from the plants' gains is checked stabilising by Â's own
    // eigenvalues (which the poles need anyway): one n̄×n̄ eigendecomposition instead of two.
    let mut unchecked = false;
    let l_gain = match &spec.l_gain {
        Some(lg) => {
            crate::linalg::check_shape("l_gain", lg, n, p)?;
            overridden.push("l_gain".to_string());
            lg.clone()
        }
        None => {
            let (a, b) = (at.transpose(), c.transpose());
            let (q, r) = (DMatrix::identity(n, n), DMatrix::identity(p, p));
            // From n̄ ≥ 64 on, Newton–Kleinman starts from the plants' own gains (Ã is
            // block-diagonal per plant but for the rank-m projection through the shared
            // input) instead of the matrix sign function of the 2n̄×2n̄ Hamiltonian (most of
            // this solve's time at N = 64). Both converge to the one stabilising solution;
            // the sign function is the fallback where the plants' gains do not stabilise Ã.
            let pp = match (n >= 64).then(|| per_plant_gain(sys)).flatten() {
                Some(k0) => match super::solvers::care_from(&a, &b, &q, &r, k0, false) {
                    Ok(x) => {
                        unchecked = true;
                        x
                    }
                    Err(_) => care(&a, &b, &q, &r)?,
                },
                None => care(&a, &b, &q, &r)?,
            };
            &pp * c.transpose()
        }
    };
    let ahat_of = |l_gain: &DMatrix<f64>| at - l_gain * c;
    let poles_of = |ahat: &DMatrix<f64>| {
        let mut poles: Vec<f64> = crate::linalg::complex_eigenvalues(ahat)
            .map(|z| z.iter().map(|z| z.re).collect())
            .unwrap_or_else(|| vec![f64::NAN; n]);
        poles.sort_by(|a, b| b.partial_cmp(a).unwrap_or(std::cmp::Ordering::Equal));
        poles
    };
    let hurwitz = |poles: &[f64]| !(poles[0].is_nan() || poles[0] >= 0.0);
    let mut ahat = ahat_of(&l_gain);
    // The poles (a Schur form of n̄×n̄) beside what needs only Â; checked first, as when the
    // two ran one after the other (none of the work beside them polls for an interrupt).
    let (mut poles, mut then) = if n >= 64 {
        let (p, t) = rayon::join(|| poles_of(&ahat), || after(&ahat));
        (p, Some(t))
    } else {
        (poles_of(&ahat), None)
    };
    let mut l_gain = l_gain;
    if unchecked && !hurwitz(&poles) {
        // Not the stabilising solution: the generic CARE, as where its own check failed.
        let (a, b) = (at.transpose(), c.transpose());
        let pp = care(&a, &b, &DMatrix::identity(n, n), &DMatrix::identity(p, p))?;
        l_gain = &pp * c.transpose();
        ahat = ahat_of(&l_gain);
        poles = poles_of(&ahat);
        then = None;
    }
    if !hurwitz(&poles) {
        return Err(Error::value(
            "l_gain",
            format!("Ã − L C is not Hurwitz (max Re λ = {:.3e})", poles[0]),
        ));
    }
    let then = then.unwrap_or_else(|| after(&ahat));
    Ok((l_gain, ahat, poles, then))
}

/// The block-diagonal `K0 = L0'` of the dual CARE's per-plant problems `Ã_ii P + P Ã_ii' −
/// P C_i'C_i P + I = 0` (`L0_i = P_i C_i'`, on Ã's diagonal blocks), or None where one of
/// them has no solution.
fn per_plant_gain(sys: &MultiPlant) -> Option<DMatrix<f64>> {
    let (n, p) = (sys.n(), sys.p());
    let mut k0 = DMatrix::<f64>::zeros(p, n);
    for (i, plant) in sys.plants.iter().enumerate() {
        let (xo, yo) = (sys.x_offsets[i], sys.y_offsets[i]);
        let (ni, pi) = (plant.a.nrows(), plant.c.nrows());
        let ai = sys.a_tilde.view((xo, xo), (ni, ni)).into_owned();
        let ci = sys.c.view((yo, xo), (pi, ni)).into_owned();
        let pp = care(
            &ai.transpose(),
            &ci.transpose(),
            &DMatrix::identity(ni, ni),
            &DMatrix::identity(pi, pi),
        )
        .ok()?;
        k0.view_mut((yo, xo), (pi, ni)).copy_from(&(&ci * &pp));
    }
    Some(k0)
}

/// κ and η (given or from `Â'P + PÂ = −I`), checked `κ ≥ 1`, `η > 0`.
pub(super) fn kappa_eta(
    ahat: &DMatrix<f64>,
    spec: &ControllerSpec,
    overridden: &mut Vec<String>,
) -> Result<(f64, f64)> {
    let n = ahat.nrows();
    // lyap solves A X + X A' + Q = 0, so pass A = Â'.
    let pl = lyap(&ahat.transpose(), &DMatrix::identity(n, n))?;
    let ev = crate::linalg::symmetric_eigenvalues(&pl)
        .ok_or_else(|| Error::design("the Lyapunov solution of Â'P + PÂ = −I is not finite"))?;
    let (emin, emax) = (ev.min(), ev.max());
    let kappa = match spec.kappa {
        Some(k) => {
            overridden.push("kappa".into());
            k
        }
        None => (emax / emin).sqrt(),
    };
    let eta = match spec.eta {
        Some(e) => {
            overridden.push("eta".into());
            e
        }
        None => 1.0 / (2.0 * emax),
    };
    if !(kappa.is_finite() && kappa >= 1.0 && eta.is_finite() && eta > 0.0) {
        return Err(Error::value(
            "kappa/eta",
            format!("need κ >= 1 and η > 0 (got κ = {kappa}, η = {eta})"),
        ));
    }
    Ok((kappa, eta))
}

/// `r_0 = √N μ + |x̃(0)|` (A3), checking the shape of x̃(0).
pub(super) fn r0(sys: &MultiPlant, spec: &ControllerSpec) -> Result<f64> {
    let n = sys.n();
    let xt0 = match &spec.x_tilde0 {
        Some(v) => {
            if v.len() != n {
                return Err(Error::shape(
                    "x_tilde0",
                    format!("({n},)"),
                    format!("({},)", v.len()),
                ));
            }
            v.norm()
        }
        None => 0.0,
    };
    Ok((sys.n_plants() as f64).sqrt() * spec.mu + xt0)
}

/// The matrices M whose `|M r|` the gains bound, with their spectral norms.
pub(super) struct Projections {
    /// G C A.
    pub gca: DMatrix<f64>,
    /// `|G C A|`.
    pub gca_norm: f64,
    /// `|C Ã^k|`, k = 1..l.
    pub c_atk: Vec<f64>,
    /// `|C Ã^{k−1} B|`, k = 1..l.
    pub c_atk1_b: Vec<f64>,
    /// `|C Ã^k Â|`, k = 1..l.
    pub c_atk_ahat: Vec<f64>,
    /// `C Â^{l+1}`.
    pub pa: DMatrix<f64>,
    /// `|C Â^{l+1}|`.
    pub c_ahat_l1_norm: f64,
}

/// The [`Projections`] of a system with Luenberger matrix Â.
pub(super) fn projections(sys: &MultiPlant, ahat: &DMatrix<f64>) -> Projections {
    let (n, l) = (sys.n(), sys.observability_index);
    let at = &sys.a_tilde;
    let c = &sys.c;
    let gca = &sys.g * c * &sys.a;
    // The matrices in order (GCA, then CÃ^{k−1}B, CÃ^k, CÃ^kÂ for each k, then CÂ^{l+1}), their
    // norms (an SVD each) on rayon's pool from n̄ ≥ 64 on.
    let mut mats = vec![];
    let mut pw = DMatrix::<f64>::identity(n, n);
    for _ in 1..=l {
        mats.push(c * &pw * &sys.b);
        pw = &pw * at;
        mats.push(c * &pw);
        mats.push(c * &pw * ahat);
    }
    let mut pa = c.clone();
    for _ in 0..=l {
        pa = &pa * ahat;
    }
    let all: Vec<&DMatrix<f64>> = std::iter::once(&gca)
        .chain(&mats)
        .chain(std::iter::once(&pa))
        .collect();
    let norms: Vec<f64> = if n >= 64 {
        use rayon::prelude::*;
        all.par_iter().map(|m| norm2(m)).collect()
    } else {
        all.iter().map(|m| norm2(m)).collect()
    };
    let per_k = |i: usize| (0..l).map(|k| norms[1 + 3 * k + i]).collect();
    Projections {
        gca_norm: norms[0],
        c_atk: per_k(1),
        c_atk1_b: per_k(0),
        c_atk_ahat: per_k(2),
        c_ahat_l1_norm: norms[3 * l + 1],
        gca,
        pa,
    }
}

/// The grid step h and interval count of the bound's tables: the Lyapunov bound's grid
/// follows its rate η, the envelope's has at least 500 intervals.
pub(super) fn grid_of(spec: &ControllerSpec, horizon: f64, eta: f64) -> (f64, usize) {
    match spec.bound {
        BoundKind::Lyapunov => grid(horizon, eta, &spec.q),
        BoundKind::Envelope => {
            let (_, ng) = grid(horizon, 0.0, &spec.q);
            let ng = ng.max(500);
            (horizon / ng as f64, ng)
        }
    }
}

/// The tabulation grid of a profile over [0, horizon]: at least 200 intervals, and fine enough
/// for the decay rate and for a table q.
fn grid(horizon: f64, eta: f64, q: &Bound) -> (f64, usize) {
    let mut h = horizon / 200.0;
    if eta > 0.0 {
        h = h.min(0.05 / eta);
    }
    if let Bound::Table(t) = q {
        if t.rows() > 1 {
            h = h.min(t.h);
        }
    }
    let n = ((horizon / h).ceil() as usize).clamp(1, 100_000);
    (horizon / n as f64, n)
}

/// How many of its last Ritz vectors the envelope's warm start extrapolates (the polynomial
/// through them): at N = 64, 2 (linear) took 23.0 k Lanczos steps along the grid, 3 took
/// 19.1 k, 4 took 15.7 k, 5 took 13.8 k, 6 took 13.7 k, 7 took 14.2 k.
const RITZ_HISTORY: usize = 5;

/// The next grid point's Ritz vector predicted from the last ones (oldest first): the value at
/// the next point of the polynomial through them, `Σ_i (−1)^i C(k, i+1) v_{−i}` (k vectors,
/// v_0 the latest), each v's sign first matched to the latest's (a Ritz vector's sign is
/// arbitrary). None without history.
fn extrapolate(hist: &VecDeque<DVector<f64>>) -> Option<DVector<f64>> {
    let latest = hist.back()?;
    let k = hist.len();
    let mut out = DVector::zeros(latest.len());
    let mut binom = 1.0;
    for (i, v) in hist.iter().rev().enumerate() {
        binom = binom * (k - i) as f64 / (i + 1) as f64;
        let sign = if latest.dot(v) < 0.0 { -1.0 } else { 1.0 };
        let coef = if i % 2 == 0 { binom } else { -binom };
        out.axpy(coef * sign, v, 1.0);
    }
    Some(out)
}

/// `r0 · c_h · max_{j ≥ i−1} ‖M e^{Â j h}‖₂` for i = 0..=ng and each M, with
/// `c_h = e^{‖Â‖ h} ≥ max_{θ ≤ h} ‖e^{Âθ}‖`: for |r(0)| ≤ r0, `|M r(s)| ≤` the value at t_i for
/// every s ≥ t_i − h, so the table interpolated linearly between grid points bounds
/// `sup_{s ≥ t} |M r(s)|` at every t in [0, T].
fn envelope(
    ahat: &DMatrix<f64>,
    ahat_norm: f64,
    mats: &[DMatrix<f64>],
    r0: f64,
    h: f64,
    ng: usize,
) -> Vec<Vec<f64>> {
    // nalgebra's matrix exponential squares ⌈log2 ‖Âh‖⌉ times: an overflowing norm would never
    // end. Such a bound is infinite anyway (and refused as a non-finite table).
    let scale = crate::linalg::safe_norm(ahat) * h;
    if scale.is_nan() || scale >= 1e30 {
        return vec![vec![f64::INFINITY; ng + 1]; mats.len()];
    }
    let step = (ahat * h).exp();
    let ch = (ahat_norm * h).exp();
    let n = ahat.nrows();
    let mut e = DMatrix::<f64>::identity(n, n);
    let mut norms = vec![vec![0.0; ng + 1]; mats.len()];
    // M = I from n̄ ≥ 64 on: ‖E‖₂ ≤ √(‖E‖₁ ‖E‖_∞), O(n̄²) instead of an SVD per grid point
    // (that SVD was most of the tuning time at N = 64); a bound is all the envelope needs.
    let identity: Vec<bool> = mats
        .iter()
        .map(|m| n >= 64 && m.is_square() && m.nrows() == n && *m == DMatrix::identity(n, n))
        .collect();
    if n >= 64 {
        // Large n̄: ‖M E‖₂ by Lanczos warm-started from the previous grid point's vector (an SVD
        // of every M E was most of the tuning time at N = 64), the norms of E_j computed in
        // parallel with the next power E_{j+1} (they do not depend on it), itself in two column
        // halves (the same bits).
        // Per M: the Ritz vectors of the last grid points, oldest first (the warm start's
        // extrapolation; emptied where a run gave none).
        let mut starts: Vec<VecDeque<DVector<f64>>> = vec![VecDeque::new(); mats.len()];
        for j in 0..=ng {
            if crate::interrupt::poll().is_err() {
                break; // the caller's next poll reports the interrupt
            }
            let (next, col) = rayon::join(
                || (j < ng).then(|| super::solvers::mul_par(&e, &step)),
                || {
                    // The wide M's in one lockstep Lanczos batch (one pass over E per step for
                    // all of them), each from the extrapolation of its last Ritz vectors.
                    let mut col = vec![0.0; mats.len()];
                    let mut wide = vec![];
                    let mut s0s = vec![];
                    for (k, (m, &id)) in mats.iter().zip(&identity).enumerate() {
                        if id {
                            col[k] = norm2_upper(&e);
                        } else if m.nrows() == 1 {
                            col[k] = crate::linalg::safe_norm(&(m * &e));
                        } else {
                            s0s.push(extrapolate(&starts[k]));
                            wide.push(k);
                        }
                    }
                    let ms: Vec<&DMatrix<f64>> = wide.iter().map(|&k| &mats[k]).collect();
                    let vals = norm2_lanczos_products(&ms, &e, &mut s0s);
                    for ((&k, v), s0) in wide.iter().zip(vals).zip(s0s) {
                        let hist = &mut starts[k];
                        match s0 {
                            Some(r) => hist.push_back(r),
                            None => hist.clear(),
                        }
                        if hist.len() > RITZ_HISTORY {
                            hist.pop_front();
                        }
                        col[k] = v;
                    }
                    col
                },
            );
            for (k, v) in col.into_iter().enumerate() {
                norms[k][j] = v;
            }
            if let Some(next) = next {
                e = next;
            }
        }
    } else {
        for j in 0..=ng {
            if crate::interrupt::poll().is_err() {
                break; // the caller's next poll reports the interrupt
            }
            for (k, m) in mats.iter().enumerate() {
                norms[k][j] = if identity[k] {
                    norm2_upper(&e)
                } else {
                    norm2(&(m * &e))
                };
            }
            e = &e * &step;
        }
    }
    norms
        .into_iter()
        .map(|v| {
            let mut out = vec![0.0; ng + 1];
            let mut run = 0.0f64;
            for j in (0..=ng).rev() {
                run = run.max(v[j]);
                out[j] = run;
            }
            // Shift by one grid step (so that interpolation stays above the sup).
            (0..=ng)
                .map(|i| r0 * ch * out[i.saturating_sub(1)])
                .collect()
        })
        .collect()
}

/// The tables `b_M(t_i) ≥ sup_{s ≥ t_i} |M r(s)|` on the grid, one per M of [`Projections`]
/// (GCA, CÃ^k, CÃ^kÂ, CÂ^{l+1}, and I for |r| itself), and the profile b(t) of the last.
pub(super) struct Bounds {
    rows: Vec<Vec<f64>>,
    l: usize,
    /// ‖Â‖₂ where the envelope needed it (one SVD of n̄×n̄ for both of its uses).
    pub ahat_norm: Option<f64>,
    /// b(t) ≥ |x − x̃(t)|.
    pub b: Profile,
}

impl Bounds {
    /// b_GCA.
    pub fn gca(&self) -> &[f64] {
        &self.rows[0]
    }
    /// b_{CÃ^k}, k = 1..l.
    pub fn catk(&self) -> &[Vec<f64>] {
        &self.rows[1..=self.l]
    }
    /// b_{CÃ^kÂ}, k = 1..l.
    pub fn catk_ahat(&self) -> &[Vec<f64>] {
        &self.rows[self.l + 1..=2 * self.l]
    }
    /// b_{CÂ^{l+1}} (the differentiator's).
    pub fn lip(&self) -> &[f64] {
        &self.rows[2 * self.l + 1]
    }
    /// b_I = the samples of b(t).
    pub fn r(&self) -> &[f64] {
        &self.rows[2 * self.l + 2]
    }
}

/// The [`Bounds`] for `|r(0)| ≤ r0` on the grid (h, ng): `|M|·κ e^{−ηt} r0` or the envelope.
pub(super) fn bounds(
    sys: &MultiPlant,
    ahat: &DMatrix<f64>,
    proj: &Projections,
    spec: &ControllerSpec,
    kappa: f64,
    eta: f64,
    r0: f64,
    (h, ng): (f64, usize),
) -> Result<Bounds> {
    let (n, l) = (sys.n(), sys.observability_index);
    let at = &sys.a_tilde;
    let c = &sys.c;
    // The bounds b_M(t) ≥ |M r(s)| for s ≥ t: M = GCA, CÃ^k, CÃ^kÂ, CÂ^{l+1}.
    let mut mats = vec![proj.gca.clone()];
    let mut pw = DMatrix::<f64>::identity(n, n);
    for _ in 1..=l {
        pw = &pw * at;
        mats.push(c * &pw);
    }
    let mut pw = DMatrix::<f64>::identity(n, n);
    for _ in 1..=l {
        pw = &pw * at;
        mats.push(c * &pw * ahat);
    }
    mats.push(proj.pa.clone());
    mats.push(DMatrix::identity(n, n));
    let mut ahat_norm = None;
    let rows: Vec<Vec<f64>> = match spec.bound {
        BoundKind::Lyapunov => mats
            .iter()
            .map(|m| {
                let nm = norm2(m);
                (0..=ng)
                    .map(|i| nm * kappa * r0 * (-eta * i as f64 * h).exp())
                    .collect()
            })
            .collect(),
        BoundKind::Envelope => {
            let nrm = norm2(ahat);
            ahat_norm = Some(nrm);
            envelope(ahat, nrm, &mats, r0, h, ng)
        }
    };
    crate::interrupt::poll_now()?;
    let b = Profile::Table(Table::new(0.0, h, 1, rows[2 * l + 2].clone())?);
    Ok(Bounds {
        rows,
        l,
        ahat_norm,
        b,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plants_start_gives_the_sign_functions_gain() {
        // n̄ = 64: L by Newton–Kleinman from the plants' own gains; against the generic CARE
        // (matrix sign function, then Newton–Kleinman).
        let (sys, _) = crate::testing::random_system(1, 16, 4, 2, 1, None, -0.5);
        let (n, p) = (sys.n(), sys.p());
        assert!(per_plant_gain(&sys).is_some());
        let spec = ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-4);
        let (l_gain, _, poles, ()) = gain(&sys, &spec, &mut vec![], |_| ()).unwrap();
        let pp = care(
            &sys.a_tilde.transpose(),
            &sys.c.transpose(),
            &DMatrix::identity(n, n),
            &DMatrix::identity(p, p),
        )
        .unwrap();
        let reference = &pp * sys.c.transpose();
        assert!((&l_gain - &reference).norm() <= 1e-12 * reference.norm());
        assert!(poles[0] < 0.0);
    }

    #[test]
    fn the_extrapolation_is_the_polynomial_through_the_ritz_vectors() {
        // Vectors on a polynomial of degree < k in the grid index are continued exactly (k =
        // 1, 2: the warm starts of before, to the bit), whatever the signs they come with.
        let at = |t: f64| {
            DVector::from_vec(vec![
                1.0 + 0.1 * t,
                2.0 - 0.01 * t * t,
                1e-3 * t * t * t,
                3.0,
            ])
        };
        for k in 1..=RITZ_HISTORY {
            let hist: VecDeque<DVector<f64>> = (0..k)
                .map(|i| at(i as f64) * if i % 2 == 0 { 1.0 } else { -1.0 })
                .collect();
            let got = extrapolate(&hist).unwrap();
            let sign = if k % 2 == 1 { 1.0 } else { -1.0 };
            let want = at(k as f64) * sign;
            if k >= 4 {
                assert!((&got - &want).norm() <= 1e-12 * want.norm(), "k = {k}");
            }
            if k <= 2 {
                let (c, p) = (hist.back().unwrap(), hist.front().unwrap());
                let old = if k == 1 {
                    c.clone()
                } else {
                    c * 2.0 - p * -1.0
                };
                assert_eq!(got, old, "k = {k}");
            }
        }
        assert!(extrapolate(&VecDeque::new()).is_none());
    }

    #[test]
    fn the_envelope_bounds_the_sampled_norms() {
        // b_M(t_i) ≥ r0 ‖M e^{Â s}‖ at s = t_i (the shift and c_h only add), for a wide M by
        // the Lanczos product and M = I by √(‖E‖₁‖E‖_∞).
        let (sys, _) = crate::testing::random_system(2, 16, 4, 2, 1, None, -0.5);
        let spec = ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-4);
        let (_, ahat, _, ()) = gain(&sys, &spec, &mut vec![], |_| ()).unwrap();
        let n = sys.n();
        let mats = vec![sys.c.clone() * &sys.a_tilde, DMatrix::identity(n, n)];
        let (h, ng) = (0.01, 50);
        let rows = envelope(&ahat, norm2(&ahat), &mats, 1.0, h, ng);
        for i in [0usize, 7, 30, 50] {
            let e = (&ahat * (i as f64 * h)).exp();
            for (m, row) in mats.iter().zip(&rows) {
                let exact = norm2(&(m * &e));
                assert!(
                    row[i] >= exact * (1.0 - 1e-12),
                    "t_{i}: {} < {exact}",
                    row[i]
                );
            }
        }
    }
}
