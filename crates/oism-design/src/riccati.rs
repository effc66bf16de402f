//! The finite-horizon LQ problem (docs/method.md §4), for any (A, B, Q, R, G, d):
//!
//! ```text
//! −P' = P A + A'P − P S P + Q,   P(T) = G,     S = B R⁻¹ B'
//! −p' = (A − S P)' p + P d,      p(T) = 0,     u = −R⁻¹B'(P x + p)
//! ```
//!
//! Method: the Hamiltonian system `x' = A x − S ψ + d, ψ' = −Q x − A'ψ` is linear, and
//! `ψ = P x + p` holds along it. Over one grid step its transition is a matrix exponential
//! (nalgebra's `exp`, on a Van Loan block that also integrates d, exact for d piecewise linear in
//! t). Stepping it backward and re-projecting onto `ψ = P x + p` at every node
//! (`P_k = Y X⁻¹`) gives P and p at the nodes to rounding error, whatever the step, with none of
//! the blow-up of propagating the Hamiltonian over the whole horizon. Costs are integrated on
//! the exact trajectory with 3-point Gauss–Legendre per step (order 6).
use crate::linalg::{check_psd, check_shape};
use nalgebra::{DMatrix, DVector};
use oism_core::{Error, Result};

/// Sub-steps per grid step of the cost quadrature: composite Boole's rule (order 6, local
/// error −(8/945)(h/4)^7 f^(6), as small as 3-point Gauss–Legendre), whose equally spaced points
/// all come from one quarter-step transition.
pub const SUBSTEPS: usize = 4;
/// Boole's weights on one grid step, in units of h (sum 1).
pub const BOOLE: [f64; 5] = [
    7.0 / 90.0,
    32.0 / 90.0,
    12.0 / 90.0,
    32.0 / 90.0,
    7.0 / 90.0,
];

/// Known input sampled on the grid: `None` (zero), one constant, or one value per node
/// (interpolated linearly between nodes).
#[derive(Clone, Debug)]
pub enum GridInput {
    /// d = 0.
    Zero,
    /// Constant d.
    Constant(DVector<f64>),
    /// d at each of the K+1 nodes.
    Nodes(Vec<DVector<f64>>),
}

impl GridInput {
    fn at(&self, k: usize, n: usize) -> DVector<f64> {
        match self {
            GridInput::Zero => DVector::zeros(n),
            GridInput::Constant(d) => d.clone(),
            GridInput::Nodes(v) => v[k].clone(),
        }
    }
    fn is_zero(&self) -> bool {
        matches!(self, GridInput::Zero)
    }
}

/// The exact transition over a step `s` of `z' = σ(M z + E1 d(t))`, z = [x; ψ], for d linear over
/// the step: `z(s) = Φ z(0) + Γ0 d(0) + Γ1 (d(s) − d(0))/s` (Van Loan).
#[derive(Clone, Debug)]
struct Transition {
    phi: DMatrix<f64>,
    gamma0: DMatrix<f64>,
    gamma1: DMatrix<f64>,
}

impl Transition {
    /// `sign` = +1 forward, −1 backward; `forced`: d ≠ 0; `linear` adds the ramp term.
    fn new(m: &DMatrix<f64>, n: usize, s: f64, sign: f64, forced: bool, linear: bool) -> Self {
        let nz = m.nrows();
        if !forced {
            let phi = (m * (sign * s)).exp();
            return Transition {
                phi,
                gamma0: DMatrix::zeros(nz, n),
                gamma1: DMatrix::zeros(nz, n),
            };
        }
        let size = nz + n + if linear { n } else { 0 };
        let mut big = DMatrix::zeros(size, size);
        big.view_mut((0, 0), (nz, nz)).copy_from(&(m * (sign * s)));
        for i in 0..n {
            big[(i, nz + i)] = sign * s; // E1 = [I; 0] forcing
            if linear {
                big[(nz + i, nz + n + i)] = 1.0; // d(τ) = d0 + τ·(Δ/s) with τ in units of s
            }
        }
        let e = big.exp();
        let phi = e.view((0, 0), (nz, nz)).into_owned();
        let gamma0 = e.view((0, nz), (nz, n)).into_owned();
        let gamma1 = if linear {
            e.view((0, nz + n), (nz, n)).into_owned()
        } else {
            DMatrix::zeros(nz, n)
        };
        Transition {
            phi,
            gamma0,
            gamma1,
        }
    }
    fn apply(
        &self,
        z: &DVector<f64>,
        d0: &DVector<f64>,
        d1: &DVector<f64>,
        linear: bool,
    ) -> DVector<f64> {
        let mut out = &self.phi * z + &self.gamma0 * d0;
        if linear {
            out += &self.gamma1 * (d1 - d0);
        }
        out
    }
}

/// A solved finite-horizon LQ problem on a uniform grid `t_k = k T / K`.
#[derive(Clone, Debug)]
pub struct LqSchedule {
    /// Horizon.
    pub horizon: f64,
    /// Grid nodes (K+1).
    pub t: Vec<f64>,
    /// P at the nodes.
    pub p_mat: Vec<DMatrix<f64>>,
    /// p at the nodes.
    pub p_vec: Vec<DVector<f64>>,
    /// R⁻¹B'.
    pub rinv_bt: DMatrix<f64>,
    /// Max relative residual of the Riccati and shift equations over the nodes.
    pub residual: f64,
    a: DMatrix<f64>,
    s: DMatrix<f64>,
    q: DMatrix<f64>,
    d: GridInput,
}

/// Along the nominal optimal motion from x0: state and control at every quarter step
/// (`SUBSTEPS·K + 1` points, the grid nodes among them), with the composite Boole weights.
/// Costs and the min-max master's bilinear forms are computed from these.
#[derive(Clone, Debug)]
pub struct Motion {
    /// x at `t = j h / SUBSTEPS`.
    pub x: Vec<DVector<f64>>,
    /// u at the same points.
    pub u: Vec<DVector<f64>>,
    /// Quadrature weights (absolute, in time units).
    pub w: Vec<f64>,
}

impl Motion {
    /// `self − other`, sample by sample.
    pub fn minus(&self, other: &Motion) -> Motion {
        let sub =
            |a: &[DVector<f64>], b: &[DVector<f64>]| a.iter().zip(b).map(|(x, y)| x - y).collect();
        Motion {
            x: sub(&self.x, &other.x),
            u: sub(&self.u, &other.u),
            w: self.w.clone(),
        }
    }
    /// `½ x(T)'G x(T) + ½ ∫ x'Qx + u'Ru` for the plant whose states start at `off`.
    pub fn cost(&self, off: usize, q: &DMatrix<f64>, g: &DMatrix<f64>, r: &DMatrix<f64>) -> f64 {
        self.cross(self, off, q, g, r)
    }
    /// The bilinear form behind [`Motion::cost`]: `½ x_T'G y_T + ½ ∫ x'Q y + u'R v`.
    pub fn cross(
        &self,
        other: &Motion,
        off: usize,
        q: &DMatrix<f64>,
        g: &DMatrix<f64>,
        r: &DMatrix<f64>,
    ) -> f64 {
        let n = q.nrows();
        let xt = self.x.last().unwrap().rows(off, n);
        let yt = other.x.last().unwrap().rows(off, n);
        let mut run = 0.0;
        for (i, (xi, yi)) in self.x.iter().zip(&other.x).enumerate() {
            let (xa, ya) = (xi.rows(off, n), yi.rows(off, n));
            run += self.w[i] * (xa.dot(&(q * ya)) + self.u[i].dot(&(r * &other.u[i])));
        }
        0.5 * (xt.dot(&(g * yt)) + run)
    }
}

/// Checks the inputs of [`finite_horizon_lq`] and chooses K when not given.
fn check_lq(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    g: &DMatrix<f64>,
    horizon: f64,
) -> Result<()> {
    let n = a.nrows();
    check_shape("A", a, n, n)?;
    if b.ncols() == 0 {
        return Err(Error::shape(
            "B",
            format!("{n} x m with m >= 1"),
            format!("{}x0", b.nrows()),
        ));
    }
    check_shape("B", b, n, b.ncols())?;
    let m = b.ncols();
    check_shape("Q", q, n, n)?;
    check_shape("R", r, m, m)?;
    check_shape("G", g, n, n)?;
    check_psd("Q", q, false)?;
    check_psd("G", g, false)?;
    check_psd("R", r, true)?;
    if !(horizon.is_finite() && horizon > 0.0) {
        return Err(Error::value(
            "T",
            format!("horizon must be finite and > 0, got {horizon}"),
        ));
    }
    // Data whose derived products overflow would make the decompositions loop on NaN.
    crate::linalg::check_lq_scale(a, b, r, q, g, horizon)?;
    Ok(())
}

/// Default number of grid steps: the Hamiltonian's scale times T over 0.025, at least 200, at
/// most 50 000. The transitions are exact for any step; the grid sets how finely the loop's
/// gains are interpolated, how accurate the order-6 cost quadrature is, and how well the
/// sixth-order finite differences of the residual check resolve P (≈1e-10 on docs/method.md §6).
///
/// The scale is `max(‖A‖, √(‖S‖‖Q‖), ‖S‖‖G‖)`: the Hamiltonian's eigenvalues are about
/// ±√eig(SQ) plus those of A, and near T, `−P' ≈ −PSP` from `P(T) = G` has the rate ‖S‖‖G‖.
pub fn default_grid(
    a: &DMatrix<f64>,
    s: &DMatrix<f64>,
    q: &DMatrix<f64>,
    g: &DMatrix<f64>,
    horizon: f64,
) -> usize {
    let (sn, qn, gn) = (s.norm(), q.norm(), g.norm());
    grid_for_scale(a.norm().max((sn * qn).sqrt()).max(sn * gn), horizon)
}

/// [`finite_horizon_lq`] for a known input given as a [`KnownInput`](crate::model::KnownInput) (zero, constant, or a
/// function of t, sampled at the nodes and taken as linear between them), on the default grid
/// when `steps` is None.
pub fn finite_horizon_lq_input(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    horizon: f64,
    g: &DMatrix<f64>,
    d: &crate::model::KnownInput,
    steps: Option<usize>,
) -> Result<LqSchedule> {
    use crate::model::KnownInput;
    check_lq(a, b, q, r, g, horizon)?;
    let n = a.nrows();
    let k = match steps {
        Some(k) => k,
        None => {
            let chol = nalgebra::Cholesky::new(crate::linalg::sym(r))
                .ok_or_else(|| Error::value("R", "must be positive definite"))?;
            let s = b * chol.solve(&b.transpose());
            default_grid(a, &s, q, g, horizon)
        }
    };
    // The sixth-order residual stencil needs 8 nodes.
    if k < 8 {
        return Err(Error::value(
            "grid",
            format!("grid of {k} steps is too coarse (at least 8)"),
        ));
    }
    let grid = match d {
        KnownInput::Zero => GridInput::Zero,
        KnownInput::Constant(_) => GridInput::Constant(d.eval(0.0, n, "d")?),
        KnownInput::Function(_) => {
            let h = horizon / k as f64;
            GridInput::Nodes(
                (0..=k)
                    .map(|i| d.eval(i as f64 * h, n, "d"))
                    .collect::<Result<_>>()?,
            )
        }
    };
    finite_horizon_lq(a, b, q, r, horizon, g, grid, Some(k))
}

/// [`default_grid`] for a given bound on the Hamiltonian's scale (a rate, 1/time).
pub fn grid_for_scale(scale: f64, horizon: f64) -> usize {
    ((horizon * scale.max(1e-3) / 0.025).ceil() as usize).clamp(200, 50_000)
}

/// Solves the finite-horizon LQ problem on K uniform steps (docs/method.md §4), with its residual.
pub fn finite_horizon_lq(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    horizon: f64,
    g: &DMatrix<f64>,
    d: GridInput,
    steps: Option<usize>,
) -> Result<LqSchedule> {
    let mut s = solve_lq(a, b, q, r, horizon, g, d, steps)?;
    s.residual = s.compute_residual();
    // compute_residual stops early (NaN) once interrupted: report the interrupt.
    crate::interrupt::poll_now()?;
    Ok(s)
}

/// [`finite_horizon_lq`] without the residual (`residual` is NaN), for inner loops.
pub fn solve_lq(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    horizon: f64,
    g: &DMatrix<f64>,
    d: GridInput,
    steps: Option<usize>,
) -> Result<LqSchedule> {
    check_lq(a, b, q, r, g, horizon)?;
    let n = a.nrows();
    let r_chol = nalgebra::Cholesky::new(crate::linalg::sym(r))
        .ok_or_else(|| Error::value("R", "must be positive definite"))?;
    let rinv_bt = r_chol.solve(&b.transpose());
    let s = crate::linalg::sym(&(b * &rinv_bt));
    let k_steps = match steps {
        Some(k) if k < 8 => {
            return Err(Error::value(
                "grid",
                format!("grid of {k} steps is too coarse (at least 8)"),
            ))
        }
        Some(k) if k > 10_000_000 => {
            return Err(Error::value(
                "grid",
                format!("grid of {k} steps is too fine"),
            ))
        }
        Some(k) => k,
        None => default_grid(a, &s, q, g, horizon),
    };
    if let GridInput::Nodes(v) = &d {
        if v.len() != k_steps + 1 {
            return Err(Error::shape("d", format!("{} nodes", k_steps + 1), v.len()));
        }
    }
    let h = horizon / k_steps as f64;
    let ham = hamiltonian(a, &s, q);
    let linear = matches!(d, GridInput::Nodes(_));
    let back = Transition::new(&ham, n, h, -1.0, !d.is_zero(), linear);
    let t: Vec<f64> = (0..=k_steps).map(|k| k as f64 * h).collect();
    let mut p_mat = vec![DMatrix::zeros(n, n); k_steps + 1];
    let mut p_vec = vec![DVector::zeros(n); k_steps + 1];
    p_mat[k_steps] = crate::linalg::sym(g);
    let mut z = DVector::zeros(2 * n);
    for k in (0..k_steps).rev() {
        crate::interrupt::poll()?;
        let (pn, pv) = (&p_mat[k + 1], &p_vec[k + 1]);
        let (phi11, phi12) = (back.phi.view((0, 0), (n, n)), back.phi.view((0, n), (n, n)));
        let (phi21, phi22) = (back.phi.view((n, 0), (n, n)), back.phi.view((n, n), (n, n)));
        let x_mat = phi11 + phi12 * pn;
        let y_mat = phi21 + phi22 * pn;
        // The constant parts: z = Φ [0; p] + Γ (d).
        z.rows_mut(n, n).copy_from(pv);
        z.rows_mut(0, n).fill(0.0);
        let c = back.apply(&z, &d.at(k + 1, n), &d.at(k, n), linear);
        let (a_off, b_off) = (c.rows(0, n).into_owned(), c.rows(n, n).into_owned());
        // P_k = Y X⁻¹  ⇔  X' P_k' = Y'.
        let pk = x_mat
            .transpose()
            .lu()
            .solve(&y_mat.transpose())
            .ok_or_else(|| {
                Error::design(format!(
                    "Riccati step at t = {:.4} is singular (conjugate point?)",
                    t[k]
                ))
            })?
            .transpose();
        let pk = crate::linalg::sym(&pk);
        let pvk = &b_off - &pk * &a_off;
        if !pk.iter().all(|v| v.is_finite()) || !pvk.iter().all(|v| v.is_finite()) {
            return Err(Error::design(format!(
                "Riccati solution is not finite at t = {:.4}",
                t[k]
            )));
        }
        p_mat[k] = pk;
        p_vec[k] = pvk;
    }
    Ok(LqSchedule {
        horizon,
        t,
        p_mat,
        p_vec,
        rinv_bt,
        residual: f64::NAN,
        a: a.clone(),
        s,
        q: q.clone(),
        d,
    })
}

fn hamiltonian(a: &DMatrix<f64>, s: &DMatrix<f64>, q: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    let mut m = DMatrix::zeros(2 * n, 2 * n);
    m.view_mut((0, 0), (n, n)).copy_from(a);
    m.view_mut((0, n), (n, n)).copy_from(&(-s));
    m.view_mut((n, 0), (n, n)).copy_from(&(-q));
    m.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    m
}

/// Sixth-order finite-difference weights for f'(x_i): central, and one-sided at the ends.
const CENTRAL6: [f64; 7] = [
    -1.0 / 60.0,
    3.0 / 20.0,
    -3.0 / 4.0,
    0.0,
    3.0 / 4.0,
    -3.0 / 20.0,
    1.0 / 60.0,
];
const FORWARD6: [f64; 7] = [
    -49.0 / 20.0,
    6.0,
    -15.0 / 2.0,
    20.0 / 3.0,
    -15.0 / 4.0,
    6.0 / 5.0,
    -1.0 / 6.0,
];

impl LqSchedule {
    /// Grid steps K.
    pub fn steps(&self) -> usize {
        self.t.len() - 1
    }
    /// Step length.
    pub fn h(&self) -> f64 {
        self.horizon / self.steps() as f64
    }

    /// dP/dt and dp/dt at node k from the differential equations themselves.
    fn rhs(&self, k: usize) -> (DMatrix<f64>, DVector<f64>) {
        let n = self.a.nrows();
        let p = &self.p_mat[k];
        let pa = p * &self.a;
        let dp = -(&pa + pa.transpose() - p * &self.s * p + &self.q);
        let acl = &self.a - &self.s * p;
        let dv = -(acl.transpose() * &self.p_vec[k] + p * self.d.at(k, n));
        (dp, dv)
    }

    /// Max over nodes of the relative residual of both equations, with the derivative taken by
    /// sixth-order finite differences of the stored solution: an independent check that the
    /// nodes lie on one solution of the ODEs.
    pub fn compute_residual(&self) -> f64 {
        let kk = self.steps();
        let h = self.h();
        let n = self.a.nrows();
        let mut worst: f64 = 0.0;
        for k in 0..=kk {
            if crate::interrupt::poll().is_err() {
                return f64::NAN; // the caller's next poll reports the interrupt
            }
            let (w, idx): ([f64; 7], Vec<usize>) = if k >= 3 && k + 3 <= kk {
                (CENTRAL6, (k - 3..=k + 3).collect())
            } else if k < 3 {
                (FORWARD6, (k..=k + 6).collect())
            } else {
                (FORWARD6.map(|c| -c), (0..7).map(|i| k - i).collect())
            };
            // Compared as increments over one step (h·P'), so that nothing is divided by a
            // tiny h. The rounding of the stored nodes, ~ε Σ|c_i|‖P_i‖, is what a finite
            // difference cannot resolve below: it floors the scale, so for steps too short to
            // resolve P' (T = 1e-300) the residual stays finite, at most O(1) (unverified).
            let mut dp_fd = DMatrix::zeros(n, n);
            let mut dv_fd = DVector::zeros(n);
            let (mut noise_p, mut noise_v) = (0.0, 0.0);
            for (c, &i) in w.iter().zip(&idx) {
                if *c != 0.0 {
                    dp_fd += &self.p_mat[i] * *c;
                    dv_fd += &self.p_vec[i] * *c;
                    noise_p += c.abs() * self.p_mat[i].norm();
                    noise_v += c.abs() * self.p_vec[i].norm();
                }
            }
            let eps16 = 16.0 * f64::EPSILON;
            let p = &self.p_mat[k];
            let pa = p * &self.a;
            let psp = p * &self.s * p;
            let (dp, dv) = self.rhs(k);
            let scale_p = 2.0 * pa.norm() + psp.norm() + self.q.norm() + dp.norm();
            let floor_p = (h * scale_p).max(eps16 * noise_p).max(f64::MIN_POSITIVE);
            worst = worst.max((&dp_fd - &dp * h).norm() / floor_p);
            if !self.d.is_zero() || self.p_vec[k].norm() > 0.0 {
                let acl = &self.a - &self.s * p;
                let scale_v = (acl.transpose() * &self.p_vec[k]).norm()
                    + (p * self.d.at(k, n)).norm()
                    + dv.norm();
                if scale_v > 1e-300 {
                    let floor_v = (h * scale_v).max(eps16 * noise_v).max(f64::MIN_POSITIVE);
                    worst = worst.max((&dv_fd - &dv * h).norm() / floor_v);
                }
            }
        }
        worst
    }

    /// P(t), p(t) by cubic Hermite interpolation (the node derivatives come from the ODEs).
    pub fn at(&self, t: f64) -> (DMatrix<f64>, DVector<f64>) {
        let kk = self.steps();
        let h = self.h();
        let s = (t / h).clamp(0.0, kk as f64);
        let k = (s as usize).min(kk - 1);
        let w = s - k as f64;
        let (h00, h10, h01, h11) = (
            2.0 * w.powi(3) - 3.0 * w * w + 1.0,
            w.powi(3) - 2.0 * w * w + w,
            -2.0 * w.powi(3) + 3.0 * w * w,
            w.powi(3) - w * w,
        );
        let (d0p, d0v) = self.rhs(k);
        let (d1p, d1v) = self.rhs(k + 1);
        let p = &self.p_mat[k] * h00 + d0p * (h10 * h) + &self.p_mat[k + 1] * h01 + d1p * (h11 * h);
        let v = &self.p_vec[k] * h00 + d0v * (h10 * h) + &self.p_vec[k + 1] * h01 + d1v * (h11 * h);
        (p, v)
    }

    /// `(K(t), k(t)) = (R⁻¹B'P(t), R⁻¹B'p(t))`.
    pub fn gain(&self, t: f64) -> (DMatrix<f64>, DVector<f64>) {
        let (p, v) = self.at(t);
        (&self.rinv_bt * p, &self.rinv_bt * v)
    }

    /// The gain schedule at the nodes as a [`oism_core::Table`]: each row K (m×n row-major) then
    /// k, with the slopes `K' = R⁻¹B'P'`, `k' = R⁻¹B'p'` from the Riccati and shift equations at
    /// the node (so the loop interpolates by cubic Hermite, fourth order).
    pub fn gain_table(&self) -> oism_core::Table {
        let m = self.rinv_bt.nrows();
        let n = self.a.nrows();
        let mut vals = Vec::with_capacity(self.t.len() * m * (n + 1));
        let mut slopes = Vec::with_capacity(self.t.len() * m * (n + 1));
        let push = |out: &mut Vec<f64>, pm: &DMatrix<f64>, pv: &DVector<f64>| {
            let kmat = &self.rinv_bt * pm;
            for i in 0..m {
                for j in 0..n {
                    out.push(kmat[(i, j)]);
                }
            }
            out.extend((&self.rinv_bt * pv).iter());
        };
        for k in 0..self.t.len() {
            push(&mut vals, &self.p_mat[k], &self.p_vec[k]);
            let (dp, dv) = self.rhs(k);
            push(&mut slopes, &dp, &dv);
        }
        oism_core::Table {
            t0: 0.0,
            h: self.h(),
            width: m * (n + 1),
            values: vals,
            slopes,
        }
    }

    /// The optimal motion from `x0`: exact transitions between nodes, re-projected onto
    /// `ψ = P x + p` at each node, sampled every quarter step for Boole's rule.
    pub fn motion(&self, x0: &DVector<f64>) -> Result<Motion> {
        let n = self.a.nrows();
        crate::linalg::check_vec("x0", x0.as_slice(), n)?;
        let kk = self.steps();
        let h = self.h();
        let ham = hamiltonian(&self.a, &self.s, &self.q);
        let linear = matches!(self.d, GridInput::Nodes(_));
        let sub = Transition::new(&ham, n, h / SUBSTEPS as f64, 1.0, !self.d.is_zero(), linear);
        let npts = SUBSTEPS * kk + 1;
        let mut xs = Vec::with_capacity(npts);
        let mut us = Vec::with_capacity(npts);
        let mut w = vec![0.0; npts];
        let mut x = x0.clone();
        let mut z = DVector::zeros(2 * n);
        for k in 0..kk {
            crate::interrupt::poll()?;
            for (j, c) in BOOLE.iter().enumerate() {
                w[SUBSTEPS * k + j] += c * h;
            }
            // Re-project onto ψ = P x + p at the node, then exact quarter steps to the next one.
            z.rows_mut(0, n).copy_from(&x);
            z.rows_mut(n, n)
                .copy_from(&(&self.p_mat[k] * &x + &self.p_vec[k]));
            let (d0, d1) = (self.d.at(k, n), self.d.at(k + 1, n));
            for j in 0..SUBSTEPS {
                xs.push(z.rows(0, n).into_owned());
                us.push(-(&self.rinv_bt * z.rows(n, n)));
                let fa = j as f64 / SUBSTEPS as f64;
                let fb = (j + 1) as f64 / SUBSTEPS as f64;
                let (da, db) = (&d0 + (&d1 - &d0) * fa, &d0 + (&d1 - &d0) * fb);
                z = sub.apply(&z, &da, &db, linear);
            }
            x = z.rows(0, n).into_owned();
            if !x.iter().all(|v| v.is_finite()) {
                return Err(Error::design(format!(
                    "nominal motion is not finite at t = {:.4}",
                    self.t[k + 1]
                )));
            }
        }
        let kt = self.p_mat.len() - 1;
        us.push(-(&self.rinv_bt * (&self.p_mat[kt] * &x + &self.p_vec[kt])));
        xs.push(x);
        Ok(Motion { x: xs, u: us, w })
    }
}
