//! The linear-algebra solvers of the gains (docs/method.md §3.1): the Lyapunov equation
//! `A X + X A' + Q = 0` ([`lyap`]: Kronecker LU or squared Smith), the CARE
//! `A'X + X A − X B R⁻¹ B' X + Q = 0` ([`care`]: matrix sign then Newton–Kleinman), which gives
//! the Luenberger gain through its dual, and the spectral norms and conditioning the bounds use.
//! nalgebra linear algebra only.
use nalgebra::{DMatrix, DVector};
use oism_core::{Error, Result};

/// Largest n for which [`lyap`] uses the Kronecker form with a dense LU (n² unknowns); above it,
/// the squared Smith iteration.
pub const LYAP_KRONECKER_MAX: usize = 20;

/// Solves `A X + X A' + Q = 0` (Q symmetric). For n ≤ [`LYAP_KRONECKER_MAX`]: the n²×n² Kronecker
/// system by LU (any A with `λ_i + λ_j ≠ 0`); above: the squared Smith iteration on the Cayley
/// transform (A must be Hurwitz). The result is symmetrised and its residual checked.
pub fn lyap(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    let x = if n <= LYAP_KRONECKER_MAX {
        lyap_kron(a, q)?
    } else {
        lyap_smith(a, q)?
    };
    let x = (&x + x.transpose()) * 0.5;
    let res = if n >= 64 {
        let (ax, xa) = rayon::join(|| a * &x, || &x * a.transpose());
        (ax + xa + q).norm()
    } else {
        (a * &x + &x * a.transpose() + q).norm()
    };
    let scale = (a.norm() * x.norm() + q.norm()).max(f64::MIN_POSITIVE);
    if res.is_nan() || res > 1e-8 * scale {
        return Err(Error::design(format!(
            "Lyapunov solve failed: relative residual {:.3e}",
            res / scale
        )));
    }
    Ok(x)
}

fn lyap_kron(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    let mut k = DMatrix::zeros(n * n, n * n);
    // vec(AX + XA'): row i + j n, X entries k + l n.
    for j in 0..n {
        for i in 0..n {
            let row = i + j * n;
            for kk in 0..n {
                k[(row, kk + j * n)] += a[(i, kk)];
                k[(row, i + kk * n)] += a[(j, kk)];
            }
        }
    }
    let rhs = DVector::from_iterator(n * n, q.iter().map(|v| -v));
    let sol = k
        .lu()
        .solve(&rhs)
        .ok_or_else(|| Error::design("Lyapunov equation is singular (λ_i + λ_j = 0)"))?;
    Ok(DMatrix::from_column_slice(n, n, sol.as_slice()))
}

/// `a * b` with the product's columns in two halves on rayon's pool (from 64 rows and columns
/// on). Each entry is matrixmultiply's dot of a row of `a` and a column of `b` blocked over
/// the inner dimension, whatever columns it is computed with: the same bits as `a * b`.
pub(super) fn mul_par(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let (r, c) = (a.nrows(), b.ncols());
    if r < 64 || c < 64 {
        return a * b;
    }
    let h = c / 2;
    let mut out = DMatrix::zeros(r, c);
    let (mut left, mut right) = out.columns_range_pair_mut(0..h, h..c);
    rayon::join(
        || left.gemm(1.0, a, &b.columns(0, h), 0.0),
        || right.gemm(1.0, a, &b.columns(h, c - h), 0.0),
    );
    out
}

fn lyap_smith(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    let p = (a.norm() / (n as f64).sqrt()).max(1e-12);
    let id = DMatrix::<f64>::identity(n, n);
    let s = (a - &id * p)
        .try_inverse()
        .ok_or_else(|| Error::design("Smith iteration: A − pI is singular"))?;
    let (mut u, mut x) = if n >= 64 {
        // The products of the serial expressions below, two cores at a time (the same bits).
        let (u, sq) = rayon::join(|| &s * (a + &id * p), || &s * q);
        (u, mul_par(&sq, &s.transpose()) * (2.0 * p))
    } else {
        (&s * (a + &id * p), (&s * q * s.transpose()) * (2.0 * p))
    };
    for _ in 0..100 {
        // U X U' and the next U² are independent: from n = 64 on U X beside U², then (U X) U'
        // in two halves (the same products, so the same bits; the last U² is wasted).
        let (inc, u2) = if n >= 64 {
            let (ux, u2) = rayon::join(|| &u * &x, || &u * &u);
            (mul_par(&ux, &u.transpose()), u2)
        } else {
            (&u * &x * u.transpose(), DMatrix::zeros(0, 0))
        };
        let done = inc.norm() <= 1e-15 * x.norm();
        x += inc;
        if done {
            return Ok(x);
        }
        u = if n >= 64 { u2 } else { &u * &u };
        if !u.iter().all(|v| v.is_finite()) {
            break;
        }
    }
    Err(Error::design(
        "Smith iteration did not converge (is A Hurwitz?)",
    ))
}

/// Solves the CARE `A'X + X A − X B R⁻¹ B' X + Q = 0` for its stabilising solution: a first
/// solution from the matrix sign function of the Hamiltonian `[[A, −S], [−Q, −A']]`
/// (`S = B R⁻¹ B'`; Newton iteration with determinant scaling, Byers 1987), then polished by
/// Newton–Kleinman (each step a [`lyap`] solve). If the sign iteration fails, Newton–Kleinman
/// starts from Bass's stabilising gain `K0 = B' W⁻¹`, `(A + αI) W + W (A + αI)' = 2 B B'`.
/// Needs (A, B) stabilisable and (Q, A) detectable.
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    let rinv = r
        .clone()
        .try_inverse()
        .ok_or_else(|| Error::design("CARE: R is singular"))?;
    let s = b * &rinv * b.transpose();
    let k0 = match care_sign(a, &s, q) {
        Some(x) => &rinv * b.transpose() * x,
        None => {
            let alpha = a.norm() + 1.0;
            let aa = -(a + DMatrix::<f64>::identity(n, n) * alpha);
            let w = lyap(&aa, &((b * b.transpose()) * 2.0))?;
            let winv = w.try_inverse().ok_or_else(|| {
                Error::design("CARE: (A, B) is not controllable (Bass Gramian singular)")
            })?;
            b.transpose() * winv
        }
    };
    newton_kleinman(a, b, q, r, &rinv, k0, true)
}

/// The CARE's stabilising solution by Newton–Kleinman from a gain `k0` with `A − B k0`
/// Hurwitz (see [`care`]); an error where a Lyapunov solve fails (`k0` not stabilising) or,
/// with `check`, the result is not stabilising (an n×n eigendecomposition: the tuning passes
/// false and checks the closed loop's eigenvalues itself).
pub(super) fn care_from(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    k0: DMatrix<f64>,
    check: bool,
) -> Result<DMatrix<f64>> {
    let rinv = r
        .clone()
        .try_inverse()
        .ok_or_else(|| Error::design("CARE: R is singular"))?;
    newton_kleinman(a, b, q, r, &rinv, k0, check)
}

fn newton_kleinman(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    rinv: &DMatrix<f64>,
    k0: DMatrix<f64>,
    stable_check: bool,
) -> Result<DMatrix<f64>> {
    let mut k = k0;
    let mut x_prev: Option<DMatrix<f64>> = None;
    for _ in 0..60 {
        let acl = a - b * &k;
        let rhs = q + k.transpose() * r * &k;
        // (A − BK)'X + X(A − BK) + Q + K'RK = 0.
        let x = lyap(&acl.transpose(), &rhs)?;
        k = rinv * b.transpose() * &x;
        if let Some(xp) = &x_prev {
            if (&x - xp).norm() <= 1e-12 * x.norm().max(1.0) {
                return check_care(a, b, q, rinv, x, stable_check);
            }
        }
        x_prev = Some(x);
    }
    match x_prev {
        Some(x) => check_care(a, b, q, rinv, x, stable_check),
        None => Err(Error::design("CARE: no iterate")),
    }
}

/// The sign-function solution of the CARE, or None if the iteration does not converge.
fn care_sign(a: &DMatrix<f64>, s: &DMatrix<f64>, q: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let mut z = DMatrix::zeros(2 * n, 2 * n);
    z.view_mut((0, 0), (n, n)).copy_from(a);
    z.view_mut((0, n), (n, n)).copy_from(&(-s));
    z.view_mut((n, 0), (n, n)).copy_from(&(-q));
    z.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let mut converged = false;
    for _ in 0..100 {
        let lu = z.clone().lu();
        let det = lu.determinant();
        let zi = lu.try_inverse()?;
        let c = if det.is_finite() && det != 0.0 {
            det.abs().powf(1.0 / (2.0 * n as f64))
        } else {
            1.0
        };
        let zn = (&z / c + &zi * c) * 0.5;
        let change = (&zn - &z).norm();
        let scale = zn.norm();
        z = zn;
        if !scale.is_finite() {
            return None;
        }
        if change <= 1e-12 * scale {
            converged = true;
            break;
        }
    }
    if !converged {
        return None;
    }
    // [W12; W22 + I] X = −[W11 + I; W21].
    let mut lhs = DMatrix::zeros(2 * n, n);
    let mut rhs = DMatrix::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&z.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n))
        .copy_from(&(z.view((n, n), (n, n)) + DMatrix::<f64>::identity(n, n)));
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(z.view((0, 0), (n, n)) + DMatrix::<f64>::identity(n, n))));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-z.view((n, 0), (n, n))));
    let x = crate::linalg::svd(&lhs, true, true)?
        .solve(&rhs, 1e-14)
        .ok()?;
    let x = (&x + x.transpose()) * 0.5;
    x.iter().all(|v| v.is_finite()).then_some(x)
}

fn check_care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    rinv: &DMatrix<f64>,
    x: DMatrix<f64>,
    stable_check: bool,
) -> Result<DMatrix<f64>> {
    let s = b * rinv * b.transpose();
    let res = if a.nrows() >= 64 {
        // The same products and sums, two cores at a time (the same bits).
        let ((atx, xa), xsx) = rayon::join(
            || rayon::join(|| a.transpose() * &x, || &x * a),
            || mul_par(&(&x * &s), &x),
        );
        (atx + xa - xsx + q).norm()
    } else {
        (a.transpose() * &x + &x * a - &x * &s * &x + q).norm()
    };
    let scale =
        (2.0 * a.norm() * x.norm() + x.norm().powi(2) * s.norm() + q.norm()).max(f64::MIN_POSITIVE);
    if res.is_nan() || res > 1e-8 * scale {
        return Err(Error::design(format!(
            "CARE: relative residual {:.3e}",
            res / scale
        )));
    }
    if !stable_check {
        return Ok(x);
    }
    let acl = a - &s * &x;
    let worst = crate::linalg::complex_eigenvalues(&acl)
        .map(|z| z.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max))
        .unwrap_or(f64::NAN);
    if worst.is_nan() || worst >= 0.0 {
        return Err(Error::design(format!(
            "CARE: solution is not stabilising (max Re λ = {worst:.3e})"
        )));
    }
    Ok(x)
}

/// `√(‖M‖₁ ‖M‖_∞) ≥ ‖M‖₂` in O(rows·cols): the bound the envelope uses for large n̄.
pub(super) fn norm2_upper(m: &DMatrix<f64>) -> f64 {
    // One pass in storage (column) order: each column's sum and each row's running sum take
    // their terms in the same order as summing the column and the row alone.
    let mut rows = vec![0.0f64; m.nrows()];
    let mut n1 = 0.0f64;
    for col in m.column_iter() {
        let mut sum = 0.0;
        for (r, v) in rows.iter_mut().zip(col.iter()) {
            sum += v.abs();
            *r += v.abs();
        }
        n1 = n1.max(sum);
    }
    let ni = rows.into_iter().fold(0.0, f64::max);
    (n1 * ni).sqrt()
}

/// ‖X‖₂ by Lanczos on the smaller Gram matrix (`X X'` or `X'X`, applied as two products with X,
/// never formed), with full reorthogonalisation, stopped when the Ritz residual is below
/// `1e-13 θ` (so the eigenvalue is within that of an eigenvalue of the Gram matrix, and in
/// practice within rounding: the error is the residual squared over the gap). `start` is the
/// previous call's top Ritz vector (a warm start along a smooth family of matrices) and is
/// updated. The dense SVD where Lanczos does not converge or the entries are not finite.
pub(super) fn norm2_lanczos(x: &DMatrix<f64>, start: &mut Option<DVector<f64>>) -> f64 {
    let (r, c) = x.shape();
    if r.min(c) == 0 {
        return 0.0;
    }
    if !crate::linalg::all_finite(x) {
        return norm2(x);
    }
    let wide = r <= c; // the Gram in R^r: X (X' v)
    let mut tmp = DVector::<f64>::zeros(if wide { c } else { r });
    let apply = |v: &DVector<f64>, out: &mut DVector<f64>| {
        if wide {
            tmp.gemv_tr(1.0, x, v, 0.0);
            out.gemv(1.0, x, &tmp, 0.0);
        } else {
            tmp.gemv(1.0, x, v, 0.0);
            out.gemv_tr(1.0, x, &tmp, 0.0);
        }
    };
    lanczos_gram(r.min(c), apply, start, 1e-13).map_or_else(|| norm2(x), |(theta, _)| theta.sqrt())
}

/// ‖M E‖₂ for a wide M (rows ≤ n) and a square E by [`lanczos_gram`] on `M E E' M'`, applied
/// as four matrix-vector products: the product M E is never formed (it cost more than the
/// Lanczos runs along the envelope's grid). The dense SVD of M E where Lanczos does not
/// converge or E is not finite.
pub(super) fn norm2_lanczos_product(
    m: &DMatrix<f64>,
    e: &DMatrix<f64>,
    start: &mut Option<DVector<f64>>,
) -> f64 {
    let (r, n) = m.shape();
    if r > n || !crate::linalg::all_finite(e) {
        return norm2_lanczos(&(m * e), start);
    }
    if r == 0 {
        return 0.0;
    }
    let mut t1 = DVector::<f64>::zeros(n);
    let mut t2 = DVector::<f64>::zeros(n);
    let apply = |v: &DVector<f64>, out: &mut DVector<f64>| {
        t1.gemv_tr(1.0, m, v, 0.0);
        // E E' t1 in one pass over E (each column's dot, then its axpy while it is in
        // cache): the products are bound by reading E, not by the arithmetic.
        t2.fill(0.0);
        for col in e.column_iter() {
            let d = col.dot(&t1);
            t2.axpy(d, &col, 1.0);
        }
        out.gemv(1.0, m, &t2, 0.0);
    };
    // Stopped at a Ritz residual ρ ≤ 1e-10 θ, and θ + ρ returned: the Ritz value θ is below
    // the top eigenvalue, which (if it is the one converged to) is within ρ of it, so this is
    // above ‖M E‖₂² by at most 1e-10 of it where the plain θ at 1e-13 was below by ρ²/gap.
    lanczos_gram(r, apply, start, 1e-10)
        .map_or_else(|| norm2(&(m * e)), |(theta, rho)| (theta + rho).sqrt())
}

/// The top Ritz value θ and its residual ρ (stopped at `ρ ≤ tol θ`) of a positive
/// semidefinite operator on R^dim (a Gram matrix) by Lanczos with full reorthogonalisation
/// (see [`norm2_lanczos`]); None where it does not converge.
fn lanczos_gram(
    dim: usize,
    mut apply: impl FnMut(&DVector<f64>, &mut DVector<f64>),
    start: &mut Option<DVector<f64>>,
    tol: f64,
) -> Option<(f64, f64)> {
    let mut run = LanczosRun::new(dim, start.take(), tol);
    loop {
        let (v, w) = run.operands();
        apply(v, w);
        if let Some(done) = run.feed() {
            *start = run.ritz.take();
            return done;
        }
    }
}

/// One run of [`lanczos_gram`] driven from outside, so that several runs can share their
/// operator's passes over memory ([`norm2_lanczos_products`]): the operator is applied to
/// the first of [`Self::operands`] into the second, then [`Self::feed`] takes one step.
struct LanczosRun {
    dim: usize,
    tol: f64,
    basis: Vec<DVector<f64>>,
    alpha: Vec<f64>,
    beta: Vec<f64>,
    w: DVector<f64>,
    /// The top Ritz vector once converged.
    ritz: Option<DVector<f64>>,
}

impl LanczosRun {
    fn new(dim: usize, start: Option<DVector<f64>>, tol: f64) -> Self {
        let mut q0 = match start {
            Some(v) if v.len() == dim && v.norm() > 0.0 => v,
            // A deterministic start with no special direction.
            _ => DVector::from_fn(dim, |i, _| 1.0 + 0.1 * ((i * 37 % 11) as f64)),
        };
        q0 /= q0.norm();
        LanczosRun {
            dim,
            tol,
            basis: vec![q0],
            alpha: vec![],
            beta: vec![],
            w: DVector::<f64>::zeros(dim),
            ritz: None,
        }
    }

    /// The vector to apply the operator to, and where its product goes.
    fn operands(&mut self) -> (&DVector<f64>, &mut DVector<f64>) {
        (self.basis.last().expect("a basis vector"), &mut self.w)
    }

    /// One Lanczos step on the product: None to go on, else the result (None: no convergence).
    fn feed(&mut self) -> Option<Option<(f64, f64)>> {
        let (dim, w) = (self.dim, &mut self.w);
        let (basis, alpha, beta) = (&mut self.basis, &mut self.alpha, &mut self.beta);
        let j = basis.len() - 1;
        let a = basis[j].dot(w);
        alpha.push(a);
        // Full reorthogonalisation (twice is enough): also removes α q_j and β q_{j−1}.
        for _ in 0..2 {
            for q in basis.iter() {
                let h = q.dot(w);
                w.axpy(-h, q, 1.0);
            }
        }
        let b = w.norm();
        // The top Ritz pair of the tridiagonal T_j.
        let k = alpha.len();
        let t = DMatrix::from_fn(k, k, |i, l| {
            if i == l {
                alpha[i]
            } else if i + 1 == l || l + 1 == i {
                beta[i.min(l)]
            } else {
                0.0
            }
        });
        let eig = nalgebra::SymmetricEigen::new(t);
        let top = eig.eigenvalues.imax();
        let theta = eig.eigenvalues[top];
        let resid = b * eig.eigenvectors[(k - 1, top)].abs();
        if theta > 0.0 && (resid <= self.tol * theta || b <= 1e-15 * theta || k == dim) {
            let mut y = DVector::<f64>::zeros(dim);
            for (i, q) in basis.iter().enumerate() {
                y.axpy(eig.eigenvectors[(i, top)], q, 1.0);
            }
            self.ritz = Some(y);
            return Some(Some((theta, resid)));
        }
        if theta <= 0.0 && b == 0.0 {
            return Some(Some((0.0, 0.0))); // X = 0 along the whole Krylov space from a generic start
        }
        if k == dim || !(b.is_finite() && b > 0.0) {
            return Some(None);
        }
        beta.push(b);
        basis.push(&*w / b);
        None
    }
}

/// [`norm2_lanczos_product`] of several wide M with one square E, the runs in lockstep so
/// that each pass over E serves all of them (E is read once per step instead of once per M
/// and step; the arithmetic of each run is [`norm2_lanczos_product`]'s to the bit).
pub(super) fn norm2_lanczos_products(
    ms: &[&DMatrix<f64>],
    e: &DMatrix<f64>,
    starts: &mut [Option<DVector<f64>>],
) -> Vec<f64> {
    let n = e.nrows();
    let mut out = vec![0.0; ms.len()];
    if ms.iter().any(|m| m.nrows() > n || m.ncols() != n) || !crate::linalg::all_finite(e) {
        for ((m, st), o) in ms.iter().zip(starts.iter_mut()).zip(&mut out) {
            *o = norm2_lanczos_product(m, e, st);
        }
        return out;
    }
    let mut runs: Runs = ms
        .iter()
        .zip(starts.iter_mut())
        .enumerate()
        .filter(|(_, (m, _))| m.nrows() > 0)
        .map(|(k, (m, st))| {
            let run = LanczosRun::new(m.nrows(), st.take(), 1e-10);
            (k, run, DVector::zeros(n), DVector::zeros(n))
        })
        .collect();
    let arch = pulp::Arch::new();
    while !runs.is_empty() {
        arch.dispatch(Pass {
            ms,
            e,
            runs: &mut runs,
        });
        runs.retain_mut(|(k, run, _, _)| match run.feed() {
            None => true,
            Some(done) => {
                starts[*k] = run.ritz.take();
                out[*k] = done.map_or_else(|| norm2(&(ms[*k] * e)), |(t, r)| (t + r).sqrt());
                false
            }
        });
    }
    out
}

/// The runs still going: (index in ms, run, M' v, E E' M' v).
type Runs = Vec<(usize, LanczosRun, DVector<f64>, DVector<f64>)>;

/// One lockstep step of [`norm2_lanczos_products`]: every run's operator product, under
/// pulp's run-time target features (AVX2/AVX-512 where present), with the same operations
/// as nalgebra's gemv_tr, dot, axpy and gemv lane by lane (no FMA), so the same bits.
struct Pass<'a> {
    ms: &'a [&'a DMatrix<f64>],
    e: &'a DMatrix<f64>,
    runs: &'a mut Runs,
}

impl pulp::WithSimd for Pass<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let Pass { ms, e, runs } = self;
        for (k, run, t1, t2) in runs.iter_mut() {
            let v = run.operands().0.as_slice();
            let m = ms[*k];
            // Four columns' dots at once (independent sums: no wait on one add chain).
            let cols: Vec<&[f64]> = (0..m.ncols()).map(|j| col_slice(m, j)).collect();
            dots(simd, v, &cols, t1.as_mut_slice());
            t2.fill(0.0);
        }
        let mut d = vec![0.0; runs.len()];
        let (t1s, mut t2s): (Vec<&[f64]>, Vec<&mut [f64]>) = runs
            .iter_mut()
            .map(|(_, _, t1, t2)| (t1.as_slice(), t2.as_mut_slice()))
            .unzip();
        for j in 0..e.ncols() {
            let c = col_slice(e, j);
            dots(simd, c, &t1s, &mut d);
            for (t2, &dk) in t2s.iter_mut().zip(&d) {
                axpy(dk, c, t2);
            }
        }
        for (k, run, _, t2) in runs.iter_mut() {
            let w = run.operands().1.as_mut_slice();
            let m = ms[*k];
            for (j, (col, &x)) in m.column_iter().zip(t2.iter()).enumerate() {
                if j == 0 {
                    w.iter_mut()
                        .zip(col.as_slice())
                        .for_each(|(y, c)| *y = c * x);
                } else {
                    axpy(x, col.as_slice(), w);
                }
            }
        }
    }
}

/// nalgebra's `dot` of two column vectors on slices: eight running sums, combined as it does,
/// then the remainder; the same roundings, so the same bits (and vectorisable lane by lane).
#[inline(always)]
fn dot_nalgebra(x: &[f64], y: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let (xc, yc) = (x.chunks_exact(8), y.chunks_exact(8));
    let (xr, yr) = (xc.remainder(), yc.remainder());
    for (a, b) in xc.zip(yc) {
        let (a, b): (&[f64; 8], &[f64; 8]) = (a.try_into().unwrap(), b.try_into().unwrap());
        acc = std::array::from_fn(|l| acc[l] + a[l] * b[l]);
    }
    let mut res = 0.0;
    res += acc[0] + acc[4];
    res += acc[1] + acc[5];
    res += acc[2] + acc[6];
    res += acc[3] + acc[7];
    for (a, b) in xr.iter().zip(yr) {
        res += a * b;
    }
    res
}

/// [`dot_nalgebra`] with its eight running sums in SIMD registers (lane i of register r is
/// sum r·L + i): the same operations, so the same bits.
#[inline(always)]
fn dot_simd<S: pulp::Simd>(simd: S, x: &[f64], y: &[f64]) -> f64 {
    let lanes = S::F64_LANES;
    if lanes > 8 || 8 % lanes != 0 || x.len() != y.len() {
        return dot_nalgebra(x, y);
    }
    let (g, full) = (8 / lanes, x.len() / 8 * 8);
    let (xs, _) = S::as_simd_f64s(&x[..full]);
    let (ys, _) = S::as_simd_f64s(&y[..full]);
    let mut acc = [simd.splat_f64s(0.0); 8];
    for (a, b) in xs.chunks_exact(g).zip(ys.chunks_exact(g)) {
        for r in 0..g {
            acc[r] = simd.add_f64s(acc[r], simd.mul_f64s(a[r], b[r]));
        }
    }
    let acc: &[f64] = pulp::bytemuck::cast_slice(&acc[..g]);
    let mut res = 0.0;
    res += acc[0] + acc[4];
    res += acc[1] + acc[5];
    res += acc[2] + acc[6];
    res += acc[3] + acc[7];
    for (a, b) in x[full..].iter().zip(&y[full..]) {
        res += a * b;
    }
    res
}

/// Column j of a matrix as a slice.
#[inline(always)]
fn col_slice(m: &DMatrix<f64>, j: usize) -> &[f64] {
    let r = m.nrows();
    &m.as_slice()[j * r..(j + 1) * r]
}

/// `out[k] = dot_simd(x, ys[k])` for every k, up to four at once (each its own sums, in
/// [`dot_simd`]'s order: the same bits; a product `x_i y_i` is `y_i x_i` to the bit).
#[inline(always)]
fn dots<S: pulp::Simd>(simd: S, x: &[f64], ys: &[&[f64]], out: &mut [f64]) {
    let lanes = S::F64_LANES;
    if lanes > 8 || 8 % lanes != 0 || ys.iter().any(|y| y.len() != x.len()) {
        for (o, y) in out.iter_mut().zip(ys) {
            *o = dot_nalgebra(x, y);
        }
        return;
    }
    for (o, y) in out.chunks_mut(4).zip(ys.chunks(4)) {
        match y.len() {
            4 => o.copy_from_slice(&dots_k::<S, 4>(simd, x, [y[0], y[1], y[2], y[3]])),
            3 => o.copy_from_slice(&dots_k::<S, 3>(simd, x, [y[0], y[1], y[2]])),
            2 => o.copy_from_slice(&dots_k::<S, 2>(simd, x, [y[0], y[1]])),
            _ => o[0] = dot_simd(simd, x, y[0]),
        }
    }
}

/// K of [`dots`] in one pass over x.
#[inline(always)]
fn dots_k<S: pulp::Simd, const K: usize>(simd: S, x: &[f64], ys: [&[f64]; K]) -> [f64; K] {
    let (g, full) = (8 / S::F64_LANES, x.len() / 8 * 8);
    let (xs, _) = S::as_simd_f64s(&x[..full]);
    let yv: [&[S::f64s]; K] = std::array::from_fn(|k| S::as_simd_f64s(&ys[k][..full]).0);
    let mut acc = [[simd.splat_f64s(0.0); 8]; K];
    for (b, a) in xs.chunks_exact(g).enumerate() {
        for k in 0..K {
            for r in 0..g {
                acc[k][r] = simd.add_f64s(acc[k][r], simd.mul_f64s(a[r], yv[k][b * g + r]));
            }
        }
    }
    std::array::from_fn(|k| {
        let a: &[f64] = pulp::bytemuck::cast_slice(&acc[k][..g]);
        let mut res = 0.0;
        res += a[0] + a[4];
        res += a[1] + a[5];
        res += a[2] + a[6];
        res += a[3] + a[7];
        for (p, q) in x[full..].iter().zip(&ys[k][full..]) {
            res += p * q;
        }
        res
    })
}

/// nalgebra's `y.axpy(a, x, 1.0)` on slices (`y = a x + y`, its products by 1 being exact;
/// the sum's order does not change its rounding).
#[inline(always)]
fn axpy(a: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

/// σ_min/σ_max over the min(rows, cols) singular values (0 for a zero or empty matrix).
pub(super) fn conditioning(m: &DMatrix<f64>) -> f64 {
    let sv = crate::linalg::singular_values(m);
    let (lo, hi) = sv.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
        (lo.min(*v), hi.max(*v))
    });
    if hi > 0.0 && hi.is_finite() {
        lo / hi
    } else {
        0.0
    }
}

pub(super) use oism_core::num::spectral_norm as norm2;

#[cfg(test)]
mod tests {
    use super::*;

    fn rand_mat(seed: u64, r: usize, c: usize) -> DMatrix<f64> {
        let mut s = crate::simulate::SplitMix64::new(seed);
        DMatrix::from_fn(r, c, |_, _| s.uniform() * 2.0 - 1.0)
    }

    #[test]
    fn lyapunov_both_paths() {
        for &n in &[4usize, 25] {
            let a = rand_mat(n as u64, n, n) - DMatrix::identity(n, n) * (n as f64);
            let q = DMatrix::identity(n, n);
            let x = lyap(&a, &q).unwrap();
            assert!((&a * &x + &x * a.transpose() + &q).norm() < 1e-9 * x.norm());
            let x2 = lyap_smith(&a, &q).unwrap();
            assert!((x2 - &x).norm() < 1e-8 * x.norm(), "n = {n}");
        }
    }

    #[test]
    fn lanczos_norm_matches_the_svd() {
        // Wide, tall, low-rank, a near-degenerate top pair, and zero; cold and warm starts.
        let mut cases = vec![
            rand_mat(1, 40, 90),
            rand_mat(2, 90, 40),
            rand_mat(3, 64, 64),
        ];
        cases.push(rand_mat(4, 50, 3) * rand_mat(5, 3, 70));
        let mut d = DMatrix::<f64>::zeros(30, 30);
        for i in 0..30 {
            d[(i, i)] = 1.0 - 1e-9 * i as f64;
        }
        cases.push(d);
        for (k, m) in cases.iter().enumerate() {
            let exact = norm2(m);
            let mut start = None;
            let cold = norm2_lanczos(m, &mut start);
            assert!(
                (cold - exact).abs() <= 1e-12 * exact,
                "case {k}: {cold} vs {exact}"
            );
            // Warm start on a perturbed matrix (the envelope's next grid point).
            let m2 = m * 1.01 + rand_mat(9, m.nrows(), m.ncols()) * 1e-3;
            let warm = norm2_lanczos(&m2, &mut start);
            let exact2 = norm2(&m2);
            assert!(
                (warm - exact2).abs() <= 1e-12 * exact2,
                "case {k} warm: {warm} vs {exact2}"
            );
        }
        let mut start = None;
        assert_eq!(norm2_lanczos(&DMatrix::zeros(5, 8), &mut start), 0.0);
        let mut bad = rand_mat(6, 4, 4);
        bad[(1, 2)] = f64::NAN;
        // Non-finite entries: the SVD's answer, whatever it is.
        let (l, e) = (norm2_lanczos(&bad, &mut None), norm2(&bad));
        assert!(l.to_bits() == e.to_bits() || (l.is_nan() && e.is_nan()));
    }

    #[test]
    fn lanczos_product_norm_matches_the_svd_of_the_product() {
        // Wide M (the envelope's C Ã^k), a square E; cold and warm; a tall M goes by the product.
        for (k, (r, n)) in [(40usize, 90usize), (64, 64), (90, 40)]
            .into_iter()
            .enumerate()
        {
            let m = rand_mat(10 + k as u64, r, n);
            let e = rand_mat(20 + k as u64, n, n);
            let exact = norm2(&(&m * &e));
            let mut start = None;
            // Above the norm (θ + ρ), by at most 1e-10 of it.
            let v = norm2_lanczos_product(&m, &e, &mut start);
            assert!(
                v >= exact * (1.0 - 1e-14) && v <= exact * (1.0 + 1e-10),
                "{k}: {v} vs {exact}"
            );
            let e2 = &e * 0.99 + rand_mat(30, n, n) * 1e-3;
            let exact2 = norm2(&(&m * &e2));
            let v2 = norm2_lanczos_product(&m, &e2, &mut start);
            assert!(
                v2 >= exact2 * (1.0 - 1e-14) && v2 <= exact2 * (1.0 + 1e-10),
                "{k} warm"
            );
        }
    }

    #[test]
    fn the_lockstep_products_are_the_single_runs_to_the_bit() {
        // Five wide M (the batch of four and one), n not a multiple of 8, cold then warm
        // starts, and a zero-row M: values and Ritz vectors equal bit for bit.
        let n = 67;
        let ms: Vec<DMatrix<f64>> = [30usize, 41, 8, 67, 13, 0]
            .iter()
            .enumerate()
            .map(|(k, &r)| rand_mat(40 + k as u64, r, n))
            .collect();
        let refs: Vec<&DMatrix<f64>> = ms.iter().collect();
        let mut single: Vec<Option<DVector<f64>>> = vec![None; ms.len()];
        let mut batch = single.clone();
        for step in 0..3 {
            let e = rand_mat(50 + step, n, n) * (1.0 + step as f64);
            let want: Vec<f64> = ms
                .iter()
                .zip(single.iter_mut())
                .map(|(m, st)| norm2_lanczos_product(m, &e, st))
                .collect();
            let got = norm2_lanczos_products(&refs, &e, &mut batch);
            for k in 0..ms.len() {
                assert_eq!(got[k].to_bits(), want[k].to_bits(), "step {step}, M {k}");
                assert_eq!(batch[k], single[k], "step {step}, M {k} start");
            }
        }
    }

    #[test]
    fn the_split_product_is_the_product_to_the_bit() {
        // Square, odd and wide shapes, and one below the split's threshold.
        for (k, (r, m, c)) in [
            (256, 256, 256),
            (67, 130, 129),
            (128, 256, 256),
            (40, 70, 90),
        ]
        .into_iter()
        .enumerate()
        {
            let a = rand_mat(60 + k as u64, r, m);
            let b = rand_mat(70 + k as u64, m, c);
            let (want, got) = (&a * &b, mul_par(&a, &b));
            assert!(
                want.iter()
                    .zip(got.iter())
                    .all(|(x, y)| x.to_bits() == y.to_bits()),
                "{r}x{m} by {m}x{c}"
            );
        }
    }

    #[test]
    fn norm2_upper_is_the_one_and_infinity_norm_bound() {
        let m = rand_mat(7, 13, 29);
        let n1 = (0..29).map(|c| m.column(c).abs().sum()).fold(0.0, f64::max);
        let ni = (0..13).map(|r| m.row(r).abs().sum()).fold(0.0, f64::max);
        // The same sums in the same order: equal to the bit.
        assert_eq!(norm2_upper(&m).to_bits(), (n1 * ni).sqrt().to_bits());
        assert!(norm2_upper(&m) >= norm2(&m));
    }

    #[test]
    fn newton_kleinman_from_any_stabilising_gain_is_the_care_solution() {
        let n = 30;
        let a = rand_mat(11, n, n);
        let b = rand_mat(12, n, 3);
        let (q, r) = (DMatrix::identity(n, n), DMatrix::identity(3, 3));
        let x = care(&a, &b, &q, &r).unwrap();
        // A stabilising gain far from the optimum: the optimum's, doubled.
        let k0 = b.transpose() * &x * 2.0;
        let x2 = care_from(&a, &b, &q, &r, k0, true).unwrap();
        assert!((&x2 - &x).norm() <= 1e-10 * x.norm());
        // A gain that does not stabilise: an error, not a wrong answer.
        assert!(
            care_from(&a, &b, &q, &r, DMatrix::zeros(3, n), true).is_err() || {
                a.complex_eigenvalues().iter().all(|z| z.re < 0.0)
            }
        );
    }

    #[test]
    fn care_stabilises_an_unstable_pair() {
        let a = DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 2.0, 1.0, 0.5]);
        let b = DMatrix::from_row_slice(3, 1, &[0.0, 0.0, 1.0]);
        let x = care(&a, &b, &DMatrix::identity(3, 3), &DMatrix::identity(1, 1)).unwrap();
        let acl = &a - &b * b.transpose() * &x;
        assert!(acl.complex_eigenvalues().iter().all(|z| z.re < 0.0));
        assert!(x.symmetric_eigenvalues().min() > 0.0);
    }
}
