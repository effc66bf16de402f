//! The plants and the extended system (docs/method.md §1), with the assumption checks A1, A4 and A5.
use crate::linalg::{self, blkdiag, check_psd, check_shape};
use nalgebra::{Complex, DMatrix, DVector};
use oism_core::{Error, PlantBlocks, Result, StackedPlant};
use std::fmt;
use std::sync::Arc;

/// A known input `d(t)` of one plant or of the stacked system.
#[derive(Clone, Default)]
pub enum KnownInput {
    /// `d = 0`.
    #[default]
    Zero,
    /// A constant vector.
    Constant(DVector<f64>),
    /// A function of time (for example a Python callable). It may fail; its error is passed on.
    Function(Arc<dyn Fn(f64) -> Result<DVector<f64>> + Send + Sync>),
}

impl fmt::Debug for KnownInput {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            KnownInput::Zero => write!(f, "Zero"),
            KnownInput::Constant(v) => write!(f, "Constant({:?})", v.as_slice()),
            KnownInput::Function(_) => write!(f, "Function(..)"),
        }
    }
}

impl KnownInput {
    /// Value at `t`, checked to have length `n` and be finite.
    pub fn eval(&self, t: f64, n: usize, name: &str) -> Result<DVector<f64>> {
        let v = match self {
            KnownInput::Zero => return Ok(DVector::zeros(n)),
            KnownInput::Constant(v) => v.clone(),
            KnownInput::Function(f) => f(t)?,
        };
        if v.len() != n {
            return Err(Error::shape(
                name,
                format!("({n},)"),
                format!("({},)", v.len()),
            ));
        }
        oism_core::error::check_finite(name, v.as_slice())?;
        Ok(v)
    }
    /// True unless the input is the same at every t.
    pub fn is_time_varying(&self) -> bool {
        matches!(self, KnownInput::Function(_))
    }
}

/// One plant `x' = A x + B (u + γ) + d`, `y = C x`, with its LQ weights `Q`, `G` (docs/method.md §1, §4).
#[derive(Clone, Debug)]
pub struct Plant {
    /// n×n.
    pub a: DMatrix<f64>,
    /// n×m.
    pub b: DMatrix<f64>,
    /// p×n.
    pub c: DMatrix<f64>,
    /// n×n running weight, symmetric PSD.
    pub q: DMatrix<f64>,
    /// n×n terminal weight, symmetric PSD.
    pub g: DMatrix<f64>,
    /// Known input.
    pub d: KnownInput,
}

impl Plant {
    /// Checks shapes and weights. `q`, `g` default to the identity.
    pub fn new(
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        c: DMatrix<f64>,
        q: Option<DMatrix<f64>>,
        g: Option<DMatrix<f64>>,
        d: KnownInput,
    ) -> Result<Self> {
        let n = a.nrows();
        if n == 0 {
            return Err(Error::shape("A", "n x n with n >= 1", "0x0"));
        }
        check_shape("A", &a, n, n)?;
        if b.ncols() == 0 {
            return Err(Error::shape(
                "B",
                format!("{n} x m with m >= 1"),
                format!("{}x0", b.nrows()),
            ));
        }
        check_shape("B", &b, n, b.ncols())?;
        if c.nrows() == 0 {
            return Err(Error::shape(
                "C",
                format!("p x {n} with p >= 1"),
                format!("0x{}", c.ncols()),
            ));
        }
        check_shape("C", &c, c.nrows(), n)?;
        let q = q.unwrap_or_else(|| DMatrix::identity(n, n));
        let g = g.unwrap_or_else(|| DMatrix::identity(n, n));
        check_shape("Q", &q, n, n)?;
        check_shape("G", &g, n, n)?;
        check_psd("Q", &q, false)?;
        check_psd("G", &g, false)?;
        if let KnownInput::Constant(v) = &d {
            if v.len() != n {
                return Err(Error::shape(
                    "d",
                    format!("({n},)"),
                    format!("({},)", v.len()),
                ));
            }
            oism_core::error::check_finite("d", v.as_slice())?;
        }
        Ok(Plant {
            a,
            b,
            c,
            q: linalg::sym(&q),
            g: linalg::sym(&g),
            d,
        })
    }
    /// State dimension.
    pub fn n(&self) -> usize {
        self.a.nrows()
    }
    /// Output dimension.
    pub fn p(&self) -> usize {
        self.c.nrows()
    }
    /// Input dimension.
    pub fn m(&self) -> usize {
        self.b.ncols()
    }
}

/// N plants stacked (docs/method.md §1): `A = blkdiag(A_a)`, `B = [B_1; ...]`, `C = blkdiag(C_a)`, with the
/// quantities every later stage needs, computed once by the core's
/// [`oism_core::StackedPlant`] (held in the value, see [`MultiPlant::stacked`]).
#[derive(Clone, Debug)]
pub struct MultiPlant {
    /// The plants.
    pub plants: Vec<Plant>,
    /// m×m control weight, symmetric PD.
    pub r: DMatrix<f64>,
    /// n̄×n̄.
    pub a: DMatrix<f64>,
    /// n̄×m.
    pub b: DMatrix<f64>,
    /// p̄×n̄.
    pub c: DMatrix<f64>,
    /// `G = (CB)⁺` (m×p̄), with `G C B = I`.
    pub g: DMatrix<f64>,
    /// `Ã = (I − B G C) A`.
    pub a_tilde: DMatrix<f64>,
    /// Observability index l of (Ã, C).
    pub observability_index: usize,
    /// `H = [C; C Ã; ...; C Ã^l]`.
    pub h: DMatrix<f64>,
    /// `H⁺`.
    pub h_pinv: DMatrix<f64>,
    /// State offsets of each plant in the stack (N+1 entries).
    pub x_offsets: Vec<usize>,
    /// Output offsets of each plant (N+1 entries).
    pub y_offsets: Vec<usize>,
    /// The core's stacked plant, which computed `g` … `h_pinv` (the fields are its copies, for
    /// the design code's dense algebra).
    stacked: StackedPlant,
}

impl MultiPlant {
    /// Stacks the plants and checks A1, A4 and A5 (docs/method.md §1), in that order.
    pub fn new(plants: Vec<Plant>, r: DMatrix<f64>) -> Result<Self> {
        if plants.is_empty() {
            return Err(Error::value("plants", "at least one plant is needed"));
        }
        let m = plants[0].m();
        for (i, p) in plants.iter().enumerate() {
            if p.m() != m {
                return Err(Error::shape(
                    &format!("plants[{i}].B"),
                    format!("{} x {m} (m is common)", p.n()),
                    format!("{}x{}", p.n(), p.m()),
                ));
            }
        }
        check_shape("R", &r, m, m)?;
        check_psd("R", &r, true)?;
        for (i, p) in plants.iter().enumerate() {
            check_a1(i, p)?;
        }
        // The stacking, G, Ã, l, H and H⁺ are the core's (one model); the A5 diagnostics with
        // the invariant zeros run inside it, once Ã is formed.
        let (pb, nb) = (
            plants.iter().map(Plant::p).sum::<usize>(),
            plants.iter().map(Plant::n).sum::<usize>(),
        );
        let blocks = plants
            .iter()
            .map(|p| PlantBlocks {
                a: p.a.clone(),
                b: p.b.clone(),
                c: p.c.clone(),
            })
            .collect();
        // Ã and C as the check saw them: if the core's rank test of H then fails where the
        // Krylov test passed (the two tolerances meet near the boundary), the error still
        // lists the invariant zeros.
        let mut seen = None;
        let stacked = StackedPlant::with_check(blocks, |a_tilde, c| {
            check_a5(a_tilde, c, pb, nb, m)?;
            seen = Some((a_tilde.clone(), c.clone()));
            Ok(())
        })
        .map_err(|e| match (e, seen) {
            (
                Error::Assumption {
                    assumption: "A5", ..
                },
                Some((a_tilde, c)),
            ) => rank_deficient_h(&a_tilde, &c),
            (e, _) => e,
        })?;
        Ok(MultiPlant {
            plants,
            r: linalg::sym(&r),
            a: stacked.a_dense(),
            b: stacked.b().clone(),
            c: stacked.c_dense(),
            g: stacked.g().clone(),
            a_tilde: stacked.a_tilde().clone(),
            observability_index: stacked.observability_index(),
            h: stacked.h().clone(),
            h_pinv: stacked.h_pinv().clone(),
            x_offsets: stacked.x_offsets().to_vec(),
            y_offsets: stacked.y_offsets().to_vec(),
            stacked,
        })
    }

    /// The core's stacked plant that the fields above are copied from (what a
    /// `oism_core::Controller` of this system builds from its configuration).
    pub fn stacked(&self) -> &StackedPlant {
        &self.stacked
    }

    /// Number of plants.
    pub fn n_plants(&self) -> usize {
        self.plants.len()
    }
    /// n̄.
    pub fn n(&self) -> usize {
        self.a.nrows()
    }
    /// m.
    pub fn m(&self) -> usize {
        self.b.ncols()
    }
    /// p̄.
    pub fn p(&self) -> usize {
        self.c.nrows()
    }

    /// Invariant zeros of (A, B, C): the eigenvalues of Ã on the unobservable subspace of (Ã, C)
    /// (Lemma 1; with A4, `(zI − A)x = Bu, Cx = 0` iff `Ãx = zx, Cx = 0`). Empty when A5 holds.
    pub fn invariant_zeros(&self) -> Vec<Complex<f64>> {
        let obs = linalg::krylov_basis(&self.a_tilde.transpose(), &self.c.transpose());
        unobservable_eigenvalues(&self.a_tilde, &self.c, self.n() - obs.ncols())
    }

    /// The stacked known input `d(t)` (n̄).
    pub fn d_at(&self, t: f64) -> Result<DVector<f64>> {
        let mut out = DVector::zeros(self.n());
        for (i, p) in self.plants.iter().enumerate() {
            let v = p.d.eval(t, p.n(), &format!("plants[{i}].d"))?;
            out.rows_mut(self.x_offsets[i], p.n()).copy_from(&v);
        }
        Ok(out)
    }
    /// True if any plant has a time-varying d.
    pub fn d_is_time_varying(&self) -> bool {
        self.plants.iter().any(|p| p.d.is_time_varying())
    }
    /// `Q̄ = blkdiag(λ_a Q_a)`.
    pub fn weighted_q(&self, lambda: &[f64]) -> DMatrix<f64> {
        let blocks: Vec<DMatrix<f64>> = self
            .plants
            .iter()
            .zip(lambda)
            .map(|(p, l)| &p.q * *l)
            .collect();
        blkdiag(&blocks.iter().collect::<Vec<_>>())
    }
    /// `Ḡ = blkdiag(λ_a G_a)`.
    pub fn weighted_g(&self, lambda: &[f64]) -> DMatrix<f64> {
        let blocks: Vec<DMatrix<f64>> = self
            .plants
            .iter()
            .zip(lambda)
            .map(|(p, l)| &p.g * *l)
            .collect();
        blkdiag(&blocks.iter().collect::<Vec<_>>())
    }
}

/// A5 as the design code explains it, run by the core between forming Ã and searching the
/// observability index: p̄ = m (which with A4 forces invariant zeros) and the unobservable
/// subspace of (Ã, C), whose eigenvalues are the invariant zeros.
fn check_a5(
    a_tilde: &DMatrix<f64>,
    c: &DMatrix<f64>,
    pb: usize,
    nb: usize,
    m: usize,
) -> Result<()> {
    if pb == m {
        return Err(Error::Assumption {
            assumption: "A5",
            message: format!(
                "p̄ = m = {m}: with rank(CB) = m (A4) the triple (A, B, C) then has invariant zeros, so A4 and A5 cannot both hold; A5 needs more outputs than inputs (p̄ > m)"
            ),
        });
    }
    let obs = linalg::krylov_basis(&a_tilde.transpose(), &c.transpose());
    if obs.ncols() < nb {
        let zeros = unobservable_eigenvalues(a_tilde, c, nb - obs.ncols());
        return Err(Error::Assumption {
            assumption: "A5",
            message: format!(
                "(Ã, C) is not observable (rank {} < n̄ = {nb}), so the triple (A, B, C) has invariant zeros: {}",
                obs.ncols(),
                format_zeros(&zeros)
            ),
        });
    }
    Ok(())
}

/// A5 failing on the rank of `H = [C; CÃ; …; CÃ^n̄]` (the core's test): the unobservable
/// dimension from that rank, and its invariant zeros.
fn rank_deficient_h(a_tilde: &DMatrix<f64>, c: &DMatrix<f64>) -> Error {
    let (nb, p) = (a_tilde.nrows(), c.nrows());
    let mut h = DMatrix::zeros((nb + 1) * p, nb);
    let mut blk = c.clone();
    for k in 0..=nb {
        h.rows_mut(k * p, p).copy_from(&blk);
        blk = &blk * a_tilde;
    }
    let rank = linalg::rank(&h).min(nb - 1);
    let zeros = unobservable_eigenvalues(a_tilde, c, nb - rank);
    Error::Assumption {
        assumption: "A5",
        message: format!(
            "(Ã, C) is not observable (rank {rank} < n̄ = {nb}), so the triple (A, B, C) has invariant zeros: {}",
            format_zeros(&zeros)
        ),
    }
}

fn check_a1(i: usize, p: &Plant) -> Result<()> {
    let n = p.n();
    let ctrb = linalg::krylov_basis(&p.a, &p.b).ncols();
    if ctrb < n {
        return Err(Error::Assumption {
            assumption: "A1",
            message: format!("plant {i}: (A, B) is not controllable (controllable subspace has dimension {ctrb} < n = {n})"),
        });
    }
    let obsv = linalg::krylov_basis(&p.a.transpose(), &p.c.transpose()).ncols();
    if obsv < n {
        return Err(Error::Assumption {
            assumption: "A1",
            message: format!("plant {i}: (A, C) is not observable (observable subspace has dimension {obsv} < n = {n})"),
        });
    }
    Ok(())
}

/// The least l ≥ 1 with rank [C; CÃ; ...; CÃ^l] = n̄, and that matrix (None if there is none
/// or a power overflows; [`oism_core::model::observability_index`] says which).
pub fn observability_index(
    a_tilde: &DMatrix<f64>,
    c: &DMatrix<f64>,
) -> Option<(usize, DMatrix<f64>)> {
    oism_core::model::observability_index(a_tilde, c).ok()
}

/// Eigenvalues of Ã restricted to the unobservable subspace of (Ã, C), which has dimension `dim`.
fn unobservable_eigenvalues(
    a_tilde: &DMatrix<f64>,
    c: &DMatrix<f64>,
    dim: usize,
) -> Vec<Complex<f64>> {
    if dim == 0 {
        return vec![];
    }
    let u = unobservable_basis(a_tilde, c, dim);
    let restricted = u.transpose() * a_tilde * &u;
    // The iteration-capped, scaled eigenvalues (NaN if they cannot be computed: this only
    // formats an error message).
    let mut z: Vec<Complex<f64>> = linalg::complex_eigenvalues(&restricted)
        .unwrap_or_else(|| vec![Complex::new(f64::NAN, f64::NAN); restricted.nrows()]);
    z.sort_by(|a, b| {
        a.re.partial_cmp(&b.re)
            .unwrap_or(core::cmp::Ordering::Equal)
            .then(
                a.im.partial_cmp(&b.im)
                    .unwrap_or(core::cmp::Ordering::Equal),
            )
    });
    z
}

/// The null space of `[C; CÃ; …; CÃ^{n−1}]`: the right singular vectors of the `dim`
/// smallest singular values.
fn unobservable_basis(a_tilde: &DMatrix<f64>, c: &DMatrix<f64>, dim: usize) -> DMatrix<f64> {
    let n = a_tilde.nrows();
    let p = c.nrows();
    // One common scale per block, ‖C‖·‖Ã‖^k: a per-block normalisation would blow a block that
    // is pure rounding (C Ã^k ≈ 0) up to size one and tilt the null space.
    let na = linalg::safe_norm(a_tilde).max(1e-300);
    let a_s = a_tilde / na;
    let mut stack = DMatrix::zeros(n * p, n);
    let mut blk = c / linalg::safe_norm(c).max(1e-300);
    for k in 0..n {
        stack.rows_mut(k * p, p).copy_from(&blk);
        blk = &blk * &a_s;
    }
    let Some(svd) = linalg::svd(&stack, false, true) else {
        return DMatrix::from_element(n, dim, f64::NAN);
    };
    let vt = svd.v_t.expect("v requested");
    let mut idx: Vec<usize> = (0..svd.singular_values.len()).collect();
    idx.sort_by(|&i, &j| {
        svd.singular_values[i]
            .partial_cmp(&svd.singular_values[j])
            .unwrap_or(core::cmp::Ordering::Equal)
    });
    let mut u = DMatrix::zeros(n, dim);
    for (col, &i) in idx.iter().take(dim).enumerate() {
        u.set_column(col, &vt.row(i).transpose());
    }
    u
}

fn format_zeros(z: &[Complex<f64>]) -> String {
    let parts: Vec<String> = z
        .iter()
        .map(|c| {
            if c.im.abs() < 1e-12 {
                format!("{:.6}", c.re)
            } else {
                format!("{:.6}{:+.6}i", c.re, c.im)
            }
        })
        .collect();
    format!("[{}]", parts.join(", "))
}
