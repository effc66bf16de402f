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
    let res = (a * &x + &x * a.transpose() + q).norm();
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

fn lyap_smith(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    let p = (a.norm() / (n as f64).sqrt()).max(1e-12);
    let id = DMatrix::<f64>::identity(n, n);
    let s = (a - &id * p)
        .try_inverse()
        .ok_or_else(|| Error::design("Smith iteration: A − pI is singular"))?;
    let mut u = &s * (a + &id * p);
    let mut x = (&s * q * s.transpose()) * (2.0 * p);
    for _ in 0..100 {
        let inc = &u * &x * u.transpose();
        let done = inc.norm() <= 1e-15 * x.norm();
        x += inc;
        if done {
            return Ok(x);
        }
        u = &u * &u;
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
    newton_kleinman(a, b, q, r, &rinv, k0)
}

/// The CARE's stabilising solution by Newton–Kleinman from a gain `k0` with `A − B k0`
/// Hurwitz (see [`care`]); an error where a Lyapunov solve fails (`k0` not stabilising) or
/// the result does not check.
pub(super) fn care_from(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    k0: DMatrix<f64>,
) -> Result<DMatrix<f64>> {
    let rinv = r
        .clone()
        .try_inverse()
        .ok_or_else(|| Error::design("CARE: R is singular"))?;
    newton_kleinman(a, b, q, r, &rinv, k0)
}

fn newton_kleinman(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    rinv: &DMatrix<f64>,
    k0: DMatrix<f64>,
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
                return check_care(a, b, q, rinv, x);
            }
        }
        x_prev = Some(x);
    }
    match x_prev {
        Some(x) => check_care(a, b, q, rinv, x),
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
) -> Result<DMatrix<f64>> {
    let s = b * rinv * b.transpose();
    let res = (a.transpose() * &x + &x * a - &x * &s * &x + q).norm();
    let scale =
        (2.0 * a.norm() * x.norm() + x.norm().powi(2) * s.norm() + q.norm()).max(f64::MIN_POSITIVE);
    if res.is_nan() || res > 1e-8 * scale {
        return Err(Error::design(format!(
            "CARE: relative residual {:.3e}",
            res / scale
        )));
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
    let mut q0 = match start.take() {
        Some(v) if v.len() == dim && v.norm() > 0.0 => v,
        // A deterministic start with no special direction.
        _ => DVector::from_fn(dim, |i, _| 1.0 + 0.1 * ((i * 37 % 11) as f64)),
    };
    q0 /= q0.norm();
    let mut basis: Vec<DVector<f64>> = vec![q0];
    let (mut alpha, mut beta) = (Vec::<f64>::new(), Vec::<f64>::new());
    let mut w = DVector::<f64>::zeros(dim);
    for j in 0..dim {
        apply(&basis[j], &mut w);
        let a = basis[j].dot(&w);
        alpha.push(a);
        // Full reorthogonalisation (twice is enough): also removes α q_j and β q_{j−1}.
        for _ in 0..2 {
            for q in &basis {
                let h = q.dot(&w);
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
        if theta > 0.0 && (resid <= tol * theta || b <= 1e-15 * theta || k == dim) {
            let mut y = DVector::<f64>::zeros(dim);
            for (i, q) in basis.iter().enumerate() {
                y.axpy(eig.eigenvectors[(i, top)], q, 1.0);
            }
            *start = Some(y);
            return Some((theta, resid));
        }
        if theta <= 0.0 && b == 0.0 {
            return Some((0.0, 0.0)); // X = 0 along the whole Krylov space from a generic start
        }
        if k == dim || !(b.is_finite() && b > 0.0) {
            break;
        }
        beta.push(b);
        basis.push(&w / b);
    }
    None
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
        let x2 = care_from(&a, &b, &q, &r, k0).unwrap();
        assert!((&x2 - &x).norm() <= 1e-10 * x.norm());
        // A gain that does not stabilise: an error, not a wrong answer.
        assert!(
            care_from(&a, &b, &q, &r, DMatrix::zeros(3, n)).is_err() || {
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
