//! Small helpers over nalgebra: ranks, subspaces and checks that several parts share.
use nalgebra::DMatrix;
use oism_core::{Error, Result};

// One rank rule for the whole of oism: the loop's crate owns it.
// The decompositions go through the core's scaled, iteration-capped wrappers: nalgebra's plain
// `svd()` / `symmetric_eigenvalues()` / `complex_eigenvalues()` loop forever on a NaN, which a
// product of large (finite) inputs can produce.
pub use oism_core::num::{
    all_finite, complex_eigenvalues, pinv, rank, safe_norm, safe_norm_vec, singular_values, svd,
    symmetric_eigenvalues, RANK_TOL,
};

/// Orthonormal basis of the column space (columns of the result).
pub fn orth(m: &DMatrix<f64>) -> DMatrix<f64> {
    if m.ncols() == 0 || m.nrows() == 0 {
        return DMatrix::zeros(m.nrows(), 0);
    }
    let Some(svd) = svd(m, true, false) else {
        return DMatrix::zeros(m.nrows(), 0);
    };
    let u = svd.u.expect("u requested");
    let smax = svd.singular_values.max();
    let tol = RANK_TOL * (m.nrows().max(m.ncols()) as f64) * smax.max(f64::MIN_POSITIVE);
    let keep: Vec<usize> = (0..svd.singular_values.len())
        .filter(|&i| svd.singular_values[i] > tol)
        .collect();
    DMatrix::from_fn(m.nrows(), keep.len(), |r, c| u[(r, keep[c])])
}

/// Orthonormal basis of the smallest `a`-invariant subspace containing range(`b`) (the
/// controllable subspace), grown one Krylov block at a time with re-orthogonalisation: robust
/// where the plain matrix `[B, AB, ...]` would be badly scaled.
pub fn krylov_basis(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    let scale = safe_norm(a).max(1.0);
    let mut basis = orth(b);
    let mut front = basis.clone();
    while basis.ncols() < n && front.ncols() > 0 {
        let mut w = a * &front / scale;
        // Two passes of Gram-Schmidt against the basis.
        for _ in 0..2 {
            let proj = basis.transpose() * &w;
            w -= &basis * proj;
        }
        let cand = orth_abs(&w, 1e-10);
        if cand.ncols() == 0 {
            break;
        }
        let mut nb = DMatrix::zeros(n, basis.ncols() + cand.ncols());
        nb.columns_mut(0, basis.ncols()).copy_from(&basis);
        nb.columns_mut(basis.ncols(), cand.ncols()).copy_from(&cand);
        basis = nb;
        front = cand;
    }
    basis
}

/// Like [`orth`] but with an absolute tolerance (for columns that are already scaled).
fn orth_abs(m: &DMatrix<f64>, tol: f64) -> DMatrix<f64> {
    if m.ncols() == 0 {
        return DMatrix::zeros(m.nrows(), 0);
    }
    let Some(svd) = svd(m, true, false) else {
        return DMatrix::zeros(m.nrows(), 0);
    };
    let u = svd.u.expect("u requested");
    let keep: Vec<usize> = (0..svd.singular_values.len())
        .filter(|&i| svd.singular_values[i] > tol)
        .collect();
    DMatrix::from_fn(m.nrows(), keep.len(), |r, c| u[(r, keep[c])])
}

/// Orthonormal basis of the orthogonal complement of range(`basis`) in R^n.
pub fn complement(basis: &DMatrix<f64>, n: usize) -> DMatrix<f64> {
    if basis.ncols() == 0 {
        return DMatrix::identity(n, n);
    }
    let proj = DMatrix::<f64>::identity(n, n) - basis * basis.transpose();
    orth_abs(&proj, 1e-8)
}

/// Symmetric part.
pub fn sym(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

/// Block-diagonal matrix.
pub fn blkdiag(blocks: &[&DMatrix<f64>]) -> DMatrix<f64> {
    let r: usize = blocks.iter().map(|b| b.nrows()).sum();
    let c: usize = blocks.iter().map(|b| b.ncols()).sum();
    let mut out = DMatrix::zeros(r, c);
    let (mut i, mut j) = (0, 0);
    for b in blocks {
        out.view_mut((i, j), (b.nrows(), b.ncols())).copy_from(*b);
        i += b.nrows();
        j += b.ncols();
    }
    out
}

/// Checks that a vector has length `n` and finite entries.
pub fn check_vec(name: &str, v: &[f64], n: usize) -> Result<()> {
    if v.len() != n {
        return Err(Error::shape(
            name,
            format!("({n},)"),
            format!("({},)", v.len()),
        ));
    }
    oism_core::error::check_finite(name, v)
}

/// Checks shape `rows x cols`.
pub fn check_shape(name: &str, m: &DMatrix<f64>, rows: usize, cols: usize) -> Result<()> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(Error::shape(
            name,
            format!("{rows}x{cols}"),
            format!("{}x{}", m.nrows(), m.ncols()),
        ));
    }
    oism_core::error::check_finite(name, m.as_slice())
}

/// Checks a square matrix is symmetric and positive semi-definite (`strict`: definite).
pub fn check_psd(name: &str, m: &DMatrix<f64>, strict: bool) -> Result<()> {
    oism_core::error::check_finite(name, m.as_slice())?;
    let scale = m.amax().max(1.0);
    // Differences and sums of the scaled matrix: no overflow even for entries near f64::MAX.
    let ms = m / scale;
    let asym = (&ms - ms.transpose()).amax() * scale;
    if asym > 1e-10 * scale {
        return Err(Error::value(
            name,
            format!("must be symmetric (max |M - M'| = {asym:.3e})"),
        ));
    }
    if m.nrows() == 0 {
        return Ok(());
    }
    let e = symmetric_eigenvalues(&sym(&ms))
        .map(|e| e * scale)
        .ok_or_else(|| Error::value(name, "its eigenvalues could not be computed"))?;
    let emin = e.min();
    if strict && (emin.is_nan() || emin <= 1e-12 * scale) {
        return Err(Error::value(
            name,
            format!("must be positive definite (smallest eigenvalue {emin:.3e})"),
        ));
    }
    if !strict && emin < -1e-10 * scale {
        return Err(Error::value(
            name,
            format!("must be positive semi-definite (smallest eigenvalue {emin:.3e})"),
        ));
    }
    Ok(())
}

/// Largest `‖H‖·T` ([`check_lq_scale`]) for which the Riccati flow is computed.
pub const MAX_LQ_SCALE: f64 = 1e30;

/// Refuses LQ data whose Riccati flow cannot be computed in floating point, before any work:
/// the Hamiltonian `[[A, −S], [−Q, −A']]` (`S = B R⁻¹ B'`) times the horizon must stay below
/// [`MAX_LQ_SCALE`] (its matrix exponential over a step would otherwise overflow — and
/// nalgebra's `exp` then squares ~2^64 times), and the quadratic term `G S G` at t = T must be
/// finite. The error names the argument that dominates (`A`, `B`, `Q`, `G` or `T`). Problems
/// this refuses have costs of order `e^{1e30}` anyway; ordinary ones are many orders of
/// magnitude below. Shapes and definiteness are not checked here (inconsistent shapes or a
/// non-PD R pass, for the solver's own checks to name).
pub fn check_lq_scale(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    r: &DMatrix<f64>,
    q: &DMatrix<f64>,
    g: &DMatrix<f64>,
    horizon: f64,
) -> Result<()> {
    let n = a.nrows();
    let m = b.ncols();
    let shapes_ok = a.ncols() == n
        && b.nrows() == n
        && r.shape() == (m, m)
        && q.shape() == (n, n)
        && g.shape() == (n, n)
        && n > 0
        && m > 0;
    let inputs_finite = [a, b, r, q, g].iter().all(|x| all_finite(x));
    if !shapes_ok || !inputs_finite || !horizon.is_finite() || horizon <= 0.0 {
        return Ok(());
    }
    let rmin = symmetric_eigenvalues(&sym(r)).map(|e| e.min());
    let Some(rmin) = rmin.filter(|v| *v > 0.0) else {
        return Ok(());
    };
    // log10 of each factor, so that nothing here overflows.
    let lg = |v: f64| {
        if v > 0.0 {
            v.log10()
        } else {
            f64::NEG_INFINITY
        }
    };
    let la = lg(safe_norm(a));
    let ls = 2.0 * lg(safe_norm(b)) - lg(rmin);
    let lq = lg(safe_norm(q));
    let lgg = lg(safe_norm(g));
    let lt = lg(horizon);
    let limit = MAX_LQ_SCALE.log10();
    let (lh, which) =
        [(la, "A"), (ls, "B"), (lq, "Q")]
            .into_iter()
            .fold(
                (f64::NEG_INFINITY, "A"),
                |acc, x| if x.0 > acc.0 { x } else { acc },
            );
    if lh + lt > limit {
        let (name, what) = if lt > lh {
            ("T", "the horizon")
        } else {
            (
                which,
                match which {
                    "A" => "‖A‖",
                    "B" => "‖B‖²/λmin(R)",
                    _ => "‖Q‖",
                },
            )
        };
        return Err(Error::value(
            name,
            format!(
                "the LQ problem is too badly scaled for floating point: ‖[A, −BR⁻¹B'; −Q, −A']‖·T ≈ 1e{:.0} > {MAX_LQ_SCALE:e} (dominated by {what}); rescale the states, the inputs or time",
                lh + lt
            ),
        ));
    }
    if lgg > 150.0 || 2.0 * lgg + ls.max(0.0) > 300.0 {
        return Err(Error::value(
            "G",
            format!(
                "the terminal weight is too large for floating point: ‖G‖ ≈ 1e{lgg:.0}, ‖G S G‖ ≈ 1e{:.0} (S = B R⁻¹ B'); rescale it",
                2.0 * lgg + ls
            ),
        ));
    }
    Ok(())
}
