//! The structured stacked plant (paper §II–III, docs/method.md §1):
//!
//! ```text
//! x = [x_1; …; x_N],  A = blkdiag(A_a),  B = [B_1; …; B_N],  C = blkdiag(C_a),
//! G = (CB)⁺,  Ã = (I − B G C) A,  H = [C; CÃ; …; CÃ^l],  x̂ = x̃ + H⁺ V.
//! ```
//!
//! The loop never forms a dense n̄×n̄ product: `A x` and `C x` are applied block by block, and
//! `Ã x = A x − B (G C (A x))` as a rank-m correction of `A x` (cost `Σ n_a² + 2 m n̄`).
//! The dense matrices exist only for the (once-only) construction and for the design code.
use crate::error::{check_finite, Error, Result};
use crate::num;
use alloc::{format, vec, vec::Vec};
use nalgebra::{DMatrix, DVector};

/// One plant `x_a' = A_a x_a + B_a (u + γ) + d_a`, `y_a = C_a x_a` (the loop's view: no weights).
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PlantBlocks {
    /// `A_a`, n_a×n_a.
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_mat"))]
    pub a: DMatrix<f64>,
    /// `B_a`, n_a×m.
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_mat"))]
    pub b: DMatrix<f64>,
    /// `C_a`, p_a×n_a.
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_mat"))]
    pub c: DMatrix<f64>,
}

/// The stacked plant with the derived quantities of docs/method.md §1–§3, computed once.
#[derive(Debug, Clone)]
pub struct StackedPlant {
    blocks: Vec<PlantBlocks>,
    pub(crate) x_off: Vec<usize>,
    pub(crate) y_off: Vec<usize>,
    n: usize,
    p: usize,
    m: usize,
    b: DMatrix<f64>,
    g: DMatrix<f64>,
    gc: DMatrix<f64>,
    gca: DMatrix<f64>,
    cb: DMatrix<f64>,
    atb: DMatrix<f64>,
    a_tilde: DMatrix<f64>,
    l: usize,
    h: DMatrix<f64>,
    h_pinv: DMatrix<f64>,
    /// Row-major copies for the loop's kernels: A_a, C_a per plant; B, G C, G C A, C B, G, Ã B.
    pub(crate) a_rm: Vec<Vec<f64>>,
    pub(crate) c_rm: Vec<Vec<f64>>,
    b_op: num::DenseOp,
    pub(crate) gc_rm: Vec<f64>,
    pub(crate) gca_rm: Vec<f64>,
    cb_op: num::DenseOp,
    pub(crate) g_rm: Vec<f64>,
    atb_op: num::DenseOp,
}

impl StackedPlant {
    /// Stacks the plants; checks shapes, finiteness, A4 (`rank CB = m`) and A5 through the
    /// observability of `(Ã, C)` (the full A1/A5 diagnostics, with the invariant zeros, are in
    /// `oism_design::MultiPlant`, which passes them in through [`Self::with_check`]).
    pub fn new(blocks: Vec<PlantBlocks>) -> Result<Self> {
        Self::with_check(blocks, |_, _| Ok(()))
    }

    /// [`Self::new`] with a caller's check of `(Ã, C)` run once `Ã` is formed and before the
    /// observability index is searched: the design code's A5 diagnostics (the invariant zeros)
    /// sit there, so that every check runs in one order on one set of matrices.
    pub fn with_check(
        blocks: Vec<PlantBlocks>,
        check: impl FnOnce(&DMatrix<f64>, &DMatrix<f64>) -> Result<()>,
    ) -> Result<Self> {
        if blocks.is_empty() {
            return Err(Error::value("plants", "at least one plant is needed"));
        }
        let m = blocks[0].b.ncols();
        if m == 0 {
            return Err(Error::shape(
                "plants[0].B",
                "n x m with m >= 1",
                format!("{}x0", blocks[0].b.nrows()),
            ));
        }
        let mut x_off = vec![0];
        let mut y_off = vec![0];
        for (i, bl) in blocks.iter().enumerate() {
            let n = bl.a.nrows();
            if n == 0 || bl.a.ncols() != n {
                return Err(Error::shape(
                    &format!("plants[{i}].A"),
                    "n x n with n >= 1",
                    format!("{}x{}", bl.a.nrows(), bl.a.ncols()),
                ));
            }
            if bl.b.nrows() != n || bl.b.ncols() != m {
                return Err(Error::shape(
                    &format!("plants[{i}].B"),
                    format!("{n}x{m}"),
                    format!("{}x{}", bl.b.nrows(), bl.b.ncols()),
                ));
            }
            if bl.c.nrows() == 0 || bl.c.ncols() != n {
                return Err(Error::shape(
                    &format!("plants[{i}].C"),
                    format!("p x {n} with p >= 1"),
                    format!("{}x{}", bl.c.nrows(), bl.c.ncols()),
                ));
            }
            check_finite(&format!("plants[{i}].A"), bl.a.as_slice())?;
            check_finite(&format!("plants[{i}].B"), bl.b.as_slice())?;
            check_finite(&format!("plants[{i}].C"), bl.c.as_slice())?;
            x_off.push(x_off[i] + n);
            y_off.push(y_off[i] + bl.c.nrows());
        }
        let (n, p) = (x_off[blocks.len()], y_off[blocks.len()]);
        let mut b = DMatrix::zeros(n, m);
        let mut a = DMatrix::zeros(n, n);
        let mut c = DMatrix::zeros(p, n);
        for (i, bl) in blocks.iter().enumerate() {
            let na = bl.a.nrows();
            b.view_mut((x_off[i], 0), (na, m)).copy_from(&bl.b);
            a.view_mut((x_off[i], x_off[i]), (na, na)).copy_from(&bl.a);
            c.view_mut((y_off[i], x_off[i]), (bl.c.nrows(), na))
                .copy_from(&bl.c);
        }
        let cb = &c * &b;
        overflow_check("C B", &cb)?;
        let rank_cb = num::rank(&cb);
        if rank_cb < m {
            return Err(Error::Assumption {
                assumption: "A4",
                message: format!(
                    "rank(CB) = {rank_cb} < m = {m}: the OISM needs CB of full column rank"
                ),
            });
        }
        let g = num::pinv(&cb);
        overflow_check("(C B)⁺", &g)?;
        let gc = &g * &c;
        let gca = &gc * &a;
        // Ã = A − B (G C A): the order of the loop's structured product (`a_tilde_into`).
        let a_tilde = &a - &b * &gca;
        overflow_check("Ã = (I − B (CB)⁺ C) A", &a_tilde)?;
        check(&a_tilde, &c)?;
        let (l, h) = observability_index(&a_tilde, &c)?;
        let h_pinv = num::pinv(&h);
        overflow_check("H⁺", &h_pinv)?;
        let atb = &a_tilde * &b;
        let rm = num::row_major;
        Ok(StackedPlant {
            a_rm: blocks.iter().map(|bl| rm(&bl.a)).collect(),
            c_rm: blocks.iter().map(|bl| rm(&bl.c)).collect(),
            b_op: num::DenseOp::new(&b),
            gc_rm: rm(&gc),
            gca_rm: rm(&gca),
            cb_op: num::DenseOp::new(&cb),
            g_rm: rm(&g),
            atb_op: num::DenseOp::new(&atb),
            blocks,
            x_off,
            y_off,
            n,
            p,
            m,
            b,
            g,
            gc,
            gca,
            cb,
            atb,
            a_tilde,
            l,
            h,
            h_pinv,
        })
    }

    /// The plants.
    pub fn blocks(&self) -> &[PlantBlocks] {
        &self.blocks
    }
    /// Number of plants N.
    pub fn n_plants(&self) -> usize {
        self.blocks.len()
    }
    /// n̄ = Σ n_a.
    pub fn n(&self) -> usize {
        self.n
    }
    /// p̄ = Σ p_a.
    pub fn p(&self) -> usize {
        self.p
    }
    /// m.
    pub fn m(&self) -> usize {
        self.m
    }
    /// State offsets of the plants (N+1 entries).
    pub fn x_offsets(&self) -> &[usize] {
        &self.x_off
    }
    /// Output offsets of the plants (N+1 entries).
    pub fn y_offsets(&self) -> &[usize] {
        &self.y_off
    }
    /// The observability index l of (Ã, C).
    pub fn observability_index(&self) -> usize {
        self.l
    }
    /// `B` (n̄×m).
    pub fn b(&self) -> &DMatrix<f64> {
        &self.b
    }
    /// `G = (CB)⁺` (m×p̄).
    pub fn g(&self) -> &DMatrix<f64> {
        &self.g
    }
    /// `C B` (p̄×m).
    pub fn cb(&self) -> &DMatrix<f64> {
        &self.cb
    }
    /// `G C` (m×n̄).
    pub fn gc(&self) -> &DMatrix<f64> {
        &self.gc
    }
    /// `G C A` (m×n̄).
    pub fn gca(&self) -> &DMatrix<f64> {
        &self.gca
    }
    /// `Ã B` (n̄×m).
    pub fn a_tilde_b(&self) -> &DMatrix<f64> {
        &self.atb
    }
    /// `H` ((l+1)p̄ × n̄).
    pub fn h(&self) -> &DMatrix<f64> {
        &self.h
    }
    /// `H⁺` (n̄ × (l+1)p̄).
    pub fn h_pinv(&self) -> &DMatrix<f64> {
        &self.h_pinv
    }
    /// Dense `A` (for design code; the loop uses [`Self::mul_a`]).
    pub fn a_dense(&self) -> DMatrix<f64> {
        let mut a = DMatrix::zeros(self.n, self.n);
        for (i, bl) in self.blocks.iter().enumerate() {
            a.view_mut((self.x_off[i], self.x_off[i]), (bl.a.nrows(), bl.a.nrows()))
                .copy_from(&bl.a);
        }
        a
    }
    /// Dense `C`.
    pub fn c_dense(&self) -> DMatrix<f64> {
        let mut c = DMatrix::zeros(self.p, self.n);
        for (i, bl) in self.blocks.iter().enumerate() {
            c.view_mut((self.y_off[i], self.x_off[i]), (bl.c.nrows(), bl.a.nrows()))
                .copy_from(&bl.c);
        }
        c
    }
    /// `Ã = A − B (G C A)` (n̄×n̄), as formed once at construction.
    pub fn a_tilde(&self) -> &DMatrix<f64> {
        &self.a_tilde
    }
    /// Dense `Ã` (a copy of [`Self::a_tilde`]).
    pub fn a_tilde_dense(&self) -> DMatrix<f64> {
        self.a_tilde.clone()
    }

    /// `out = A x`, block by block. Allocation-free.
    #[inline]
    pub fn mul_a(&self, x: &DVector<f64>, out: &mut DVector<f64>) {
        self.a_into(x.as_slice(), out.as_mut_slice());
    }

    /// `out = C x`, block by block. Allocation-free.
    #[inline]
    pub fn mul_c(&self, x: &DVector<f64>, out: &mut DVector<f64>) {
        self.c_into(x.as_slice(), out.as_mut_slice());
    }

    /// `out = Ã x = A x − B (G C (A x))`; `scratch` has length m. Allocation-free.
    #[inline]
    pub fn mul_a_tilde(
        &self,
        x: &DVector<f64>,
        out: &mut DVector<f64>,
        scratch: &mut DVector<f64>,
    ) {
        self.a_tilde_into(x.as_slice(), out.as_mut_slice(), scratch.as_mut_slice());
    }

    /// `out = A x` on slices (n̄ each), block by block: `Σ n_a²` multiply-adds.
    #[inline]
    pub fn a_into(&self, x: &[f64], out: &mut [f64]) {
        for (i, a) in self.a_rm.iter().enumerate() {
            let (o, e) = (self.x_off[i], self.x_off[i + 1]);
            num::block_mv(a, &x[o..e], &mut out[o..e]);
        }
    }

    /// `out = C x` on slices (n̄ → p̄), block by block: `Σ p_a n_a` multiply-adds.
    #[inline]
    pub fn c_into(&self, x: &[f64], out: &mut [f64]) {
        for (i, c) in self.c_rm.iter().enumerate() {
            let (o, e) = (self.x_off[i], self.x_off[i + 1]);
            num::block_mv(c, &x[o..e], &mut out[self.y_off[i]..self.y_off[i + 1]]);
        }
    }

    /// `out = Ã x = A x − B (G C (A x))` on slices (`scratch`: m): `Σ n_a² + 2 m n̄`.
    #[inline]
    pub fn a_tilde_into(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) {
        self.a_into(x, out);
        num::mat_vec(&self.gc_rm, out, scratch);
        self.sub_b(scratch, out);
    }

    /// `out += B v` (v: m).
    #[inline(always)]
    pub fn add_b(&self, v: &[f64], out: &mut [f64]) {
        self.b_op.apply_acc_inline(1.0, v, out);
    }

    /// `out −= B v` (v: m).
    #[inline(always)]
    pub fn sub_b(&self, v: &[f64], out: &mut [f64]) {
        self.b_op.apply_acc_inline(-1.0, v, out);
    }

    /// `out += alpha · (Ã B) v` (v: m).
    #[inline(always)]
    pub fn add_a_tilde_b(&self, alpha: f64, v: &[f64], out: &mut [f64]) {
        self.atb_op.apply_acc_inline(alpha, v, out);
    }

    /// `out = base + B v` (v: m): [`Self::add_b`] on a copy of `base`, in one pass.
    #[inline(always)]
    pub fn base_plus_b(&self, base: &[f64], v: &[f64], out: &mut [f64]) {
        self.b_op.apply_from_inline(base, 1.0, v, out);
    }

    /// `out = d + B g + (Ã B) s` (g, s: m): [`Self::base_plus_b`] then [`Self::add_a_tilde_b`]
    /// (the same operations in the same order), in one pass below 32 states.
    #[inline(always)]
    pub fn drift_into(&self, d: &[f64], g: &[f64], s: &[f64], out: &mut [f64]) {
        num::DenseOp::apply2_from_inline(d, (&self.b_op, g), (&self.atb_op, s), out);
    }

    /// `out = y − (C B) v` (v: m, y and out: p̄): [`Self::sub_cb`] on a copy of y, in one pass.
    #[inline(always)]
    pub fn y_minus_cb(&self, y: &[f64], v: &[f64], out: &mut [f64]) {
        self.cb_op.apply_from_inline(y, -1.0, v, out);
    }

    /// `out −= (C B) v` (v: m, out: p̄).
    #[inline(always)]
    pub fn sub_cb(&self, v: &[f64], out: &mut [f64]) {
        self.cb_op.apply_acc_inline(-1.0, v, out);
    }

    /// `out = G y` (y: p̄, out: m).
    #[inline(always)]
    pub fn g_into(&self, y: &[f64], out: &mut [f64]) {
        num::mat_vec_inline(&self.g_rm, y, out);
    }

    /// `out = G C v` (v: n̄, out: m).
    #[inline]
    pub fn gc_into(&self, v: &[f64], out: &mut [f64]) {
        num::mat_vec(&self.gc_rm, v, out);
    }

    /// `out = G C A v` (v: n̄, out: m).
    #[inline(always)]
    pub fn gca_into(&self, v: &[f64], out: &mut [f64]) {
        num::mat_vec_inline(&self.gca_rm, v, out);
    }

    /// Index of the plant that owns stacked state entry `i`.
    pub fn plant_of_state(&self, i: usize) -> usize {
        self.x_off
            .windows(2)
            .position(|w| i >= w[0] && i < w[1])
            .unwrap_or(usize::MAX)
    }

    /// The plant whose block of `x` (n̄ long) has the largest (or a non-finite) norm, with that norm.
    pub fn worst_block(&self, x: &[f64]) -> (usize, f64) {
        let mut worst = (usize::MAX, 0.0f64);
        for i in 0..self.blocks.len() {
            let v = num::norm(&x[self.x_off[i]..self.x_off[i + 1]]);
            if !v.is_finite() {
                return (i, v);
            }
            if worst.0 == usize::MAX || v > worst.1 {
                worst = (i, v);
            }
        }
        worst
    }
}

/// The error for a derived matrix that is not finite although every input is: the plants'
/// entries are too large (or too disparate) for floating point.
pub fn overflow_error(what: &str) -> Error {
    Error::value(
        "plants",
        format!("{what} overflows (is not finite): the plants' matrices are too badly scaled for floating point; rescale the states or time"),
    )
}

fn overflow_check(what: &str, m: &DMatrix<f64>) -> Result<()> {
    if num::all_finite(m) {
        Ok(())
    } else {
        Err(overflow_error(what))
    }
}

/// The least l ≥ 1 with rank `H = [C; CÃ; …; CÃ^l] = n̄`, and that H. A power `C Ã^k` that
/// overflows is an error of the plants' scale; no such l (up to n̄) is A5 failing.
pub fn observability_index(
    a_tilde: &DMatrix<f64>,
    c: &DMatrix<f64>,
) -> Result<(usize, DMatrix<f64>)> {
    let (n, p) = (a_tilde.nrows(), c.nrows());
    let mut rows: Vec<DMatrix<f64>> = vec![c.clone()];
    for l in 1..=n {
        let next = &rows[l - 1] * a_tilde;
        if !num::all_finite(&next) {
            return Err(overflow_error("the observability matrix [C; C Ã; …]"));
        }
        rows.push(next);
        let mut h = DMatrix::zeros((l + 1) * p, n);
        for (k, r) in rows.iter().enumerate() {
            h.rows_mut(k * p, p).copy_from(r);
        }
        if num::rank(&h) == n {
            return Ok((l, h));
        }
    }
    Err(Error::Assumption {
        assumption: "A5",
        message: "the observability matrix of (Ã, C) is numerically rank deficient: (Ã, C) is not observable, so the triple (A, B, C) has invariant zeros".into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn example() -> Vec<PlantBlocks> {
        let c = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.2]);
        let mk = |a: [f64; 3], b: f64| PlantBlocks {
            a: DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, a[0], a[1], a[2]]),
            b: DMatrix::from_row_slice(3, 1, &[0.0, 0.0, b]),
            c: c.clone(),
        };
        vec![
            mk([-1.0, -2.0, -2.0], 1.0),
            mk([0.4, -0.3, -1.0], 1.5),
            mk([-0.5, 0.2, -0.6], 0.8),
        ]
    }

    #[test]
    fn structured_products_match_dense() {
        let sp = StackedPlant::new(example()).unwrap();
        assert_eq!(
            (sp.n(), sp.p(), sp.m(), sp.observability_index()),
            (9, 6, 1, 1)
        );
        let x = DVector::from_fn(9, |i, _| (i as f64 * 0.7).sin());
        let (mut o, mut s) = (DVector::zeros(9), DVector::zeros(1));
        sp.mul_a_tilde(&x, &mut o, &mut s);
        assert!((o - sp.a_tilde_dense() * &x).amax() < 1e-14);
        let mut oc = DVector::zeros(6);
        sp.mul_c(&x, &mut oc);
        assert!((oc - sp.c_dense() * &x).amax() < 1e-14);
        // G C B = I
        assert!((sp.g() * sp.cb() - DMatrix::<f64>::identity(1, 1)).amax() < 1e-13);
        // H⁺ H = I
        assert!((sp.h_pinv() * sp.h() - DMatrix::<f64>::identity(9, 9)).amax() < 1e-10);
        assert_eq!(sp.plant_of_state(4), 1);
    }

    /// The step's one-pass products (`y − C B s`, `d + B g + Ã B s`) give the numbers of the
    /// separate ones bit for bit, below and above 32 states, for one and two inputs.
    #[test]
    fn one_pass_products_equal_the_separate_ones() {
        let two_inputs = |mut e: Vec<PlantBlocks>| {
            for (k, p) in e.iter_mut().enumerate() {
                let f = 1.0 + 0.1 * k as f64;
                p.b = DMatrix::from_row_slice(3, 2, &[0.0, 0.1, f, 0.3, 0.2, 1.0]);
            }
            e
        };
        let many = |n: usize| (0..n).flat_map(|_| example()).collect::<Vec<_>>();
        for blocks in [
            example(),
            many(12),
            two_inputs(example()),
            two_inputs(many(12)),
        ] {
            let sp = StackedPlant::new(blocks).unwrap();
            let (n, p, m) = (sp.n(), sp.p(), sp.m());
            let v = |len: usize, f: f64| {
                (0..len)
                    .map(|i| ((i as f64 + 1.0) * f).sin())
                    .collect::<Vec<_>>()
            };
            let (d, g, s, y) = (v(n, 0.7), v(m, 1.3), v(m, -0.4), v(p, 0.9));
            let mut want = d.clone();
            sp.add_b(&g, &mut want);
            sp.add_a_tilde_b(1.0, &s, &mut want);
            let mut got = vec![0.0; n];
            sp.drift_into(&d, &g, &s, &mut got);
            assert_eq!(got, want, "n = {n}, m = {m}");
            let mut want = y.clone();
            sp.sub_cb(&s, &mut want);
            let mut got = vec![0.0; p];
            sp.y_minus_cb(&y, &s, &mut got);
            assert_eq!(got, want, "n = {n}, m = {m}");
        }
    }

    #[test]
    fn refuses_bad_input() {
        let mut e = example();
        e[1].b = DMatrix::zeros(3, 2);
        assert!(matches!(StackedPlant::new(e), Err(Error::Shape { .. })));
        let mut e = example();
        e[0].a[(0, 0)] = f64::NAN;
        assert!(matches!(StackedPlant::new(e), Err(Error::Value { .. })));
        // C B = 0 for every plant: A4 fails.
        let mut e = example();
        for p in e.iter_mut() {
            p.c = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        }
        assert!(matches!(
            StackedPlant::new(e),
            Err(Error::Assumption {
                assumption: "A4",
                ..
            })
        ));
        // Finite plants whose C B overflows: the plants' scale, named, not a rank decision.
        let mut e = example();
        for p in e.iter_mut() {
            p.b *= 1e200;
            p.c *= 1e200;
        }
        match StackedPlant::new(e) {
            Err(Error::Value { name, message }) => {
                assert_eq!(name, "plants");
                assert!(message.starts_with("C B overflows"), "{message}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn the_callers_check_sees_a_tilde_before_the_index() {
        let mut seen = None;
        let sp = StackedPlant::with_check(example(), |at, c| {
            seen = Some((at.clone(), c.clone()));
            Ok(())
        })
        .unwrap();
        let (at, c) = seen.unwrap();
        assert_eq!(&at, sp.a_tilde());
        assert_eq!(c, sp.c_dense());
        let refused = StackedPlant::with_check(example(), |_, _| {
            Err(Error::Assumption {
                assumption: "A5",
                message: "the caller's".into(),
            })
        });
        assert!(
            matches!(refused, Err(Error::Assumption { message, .. }) if message == "the caller's")
        );
    }
}
