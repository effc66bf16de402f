//! Scalar functions that work with and without `std` (through nalgebra's `ComplexField`, which
//! uses `libm` under `no_std`), and the dense kernels shared by the loop.
use nalgebra::{Complex, ComplexField, DMatrix, DVector, Dyn, Schur, SymmetricEigen, SVD};

/// `return f::<N>(args)` with `N = n` fixed at compile time when `1 ≤ n ≤ 31` (the step's
/// short vectors: loops unrolled, one jump); falls through otherwise. The one jump table of
/// the small kernels here and in the loop.
macro_rules! fixed_len {
    ($n:expr, $f:ident($($arg:expr),* $(,)?)) => {
        $crate::num::fixed_len!(@arms $n, $f, ($($arg),*); 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12,
            13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31)
    };
    (@arms $n:expr, $f:ident, $args:tt; $($k:literal),*) => {
        match $n {
            $( $k => return $crate::num::fixed_len!(@call $f, $k, $args), )*
            _ => {}
        }
    };
    (@call $f:ident, $k:literal, ($($arg:expr),*)) => { $f::<$k>($($arg),*) };
}
pub(crate) use fixed_len;

/// `e^x`.
#[inline]
pub fn exp(x: f64) -> f64 {
    <f64 as ComplexField>::exp(x)
}

/// `√x`.
#[inline]
pub fn sqrt(x: f64) -> f64 {
    <f64 as ComplexField>::sqrt(x)
}

/// `∛x`.
#[inline]
pub fn cbrt(x: f64) -> f64 {
    <f64 as ComplexField>::cbrt(x)
}

/// `x^y` (x ≥ 0).
#[inline]
pub fn powf(x: f64, y: f64) -> f64 {
    if x == 0.0 {
        return if y == 0.0 { 1.0 } else { 0.0 };
    }
    <f64 as ComplexField>::powf(x, y)
}

/// Euclidean norm of a slice.
#[inline]
pub fn norm(v: &[f64]) -> f64 {
    sqrt(dot(v, v))
}

/// `a · b` over the common length, with four partial sums (independent chains, so that the
/// loop is not bound by the add latency).
#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    crate::embedded::real::dot(a, b)
}

/// `[r_0 · x, r_1 · x, r_2 · x, r_3 · x]` in one pass over x, each exactly [`dot`] (the same
/// four partial sums from 8 terms on, combined in the same order).
#[inline]
pub fn dot4(r: [&[f64]; 4], x: &[f64]) -> [f64; 4] {
    fixed_len!(x.len(), dot4_fixed(r, x));
    let n = x.len();
    let r = r.map(|v| &v[..n]);
    let mut out = [0.0; 4];
    if n < 8 {
        for (o, v) in out.iter_mut().zip(r) {
            for i in 0..n {
                *o += v[i] * x[i];
            }
        }
        return out;
    }
    let mut s = [[0.0; 4]; 4];
    let full = n / 4 * 4;
    for j in (0..full).step_by(4) {
        for (sk, v) in s.iter_mut().zip(r) {
            sk[0] += v[j] * x[j];
            sk[1] += v[j + 1] * x[j + 1];
            sk[2] += v[j + 2] * x[j + 2];
            sk[3] += v[j + 3] * x[j + 3];
        }
    }
    for ((o, sk), v) in out.iter_mut().zip(s).zip(r) {
        let mut t = (sk[0] + sk[2]) + (sk[1] + sk[3]);
        for i in full..n {
            t += v[i] * x[i];
        }
        *o = t;
    }
    out
}

/// [`dot4`] with the length fixed (small n̄: every loop unrolled, no bounds checks): the same
/// operations in the same order.
#[inline(always)]
fn dot4_fixed<const N: usize>(r: [&[f64]; 4], x: &[f64]) -> [f64; 4] {
    let x: &[f64; N] = x.try_into().expect("length");
    let r = r.map(|v| -> &[f64; N] { v[..N].try_into().expect("length") });
    let mut out = [0.0; 4];
    if N < 8 {
        for (o, v) in out.iter_mut().zip(r) {
            for i in 0..N {
                *o += v[i] * x[i];
            }
        }
        return out;
    }
    let full = N / 4 * 4;
    let mut s = [[0.0; 4]; 4];
    for c in 0..N / 4 {
        let j = 4 * c;
        for (sk, v) in s.iter_mut().zip(r) {
            for l in 0..4 {
                sk[l] += v[j + l] * x[j + l];
            }
        }
    }
    for ((o, sk), v) in out.iter_mut().zip(s).zip(r) {
        let mut t = (sk[0] + sk[2]) + (sk[1] + sk[3]);
        for i in full..N {
            t += v[i] * x[i];
        }
        *o = t;
    }
    out
}

/// `out = M x` for a row-major M with `x.len()` columns (`out.len()` rows).
#[inline]
pub fn mat_vec(m: &[f64], x: &[f64], out: &mut [f64]) {
    crate::embedded::real::mat_vec(m, x, out)
}

/// `out += alpha · M x` for a row-major M with `x.len()` columns (`out.len()` rows).
#[inline]
pub fn mat_vec_acc(alpha: f64, m: &[f64], x: &[f64], out: &mut [f64]) {
    crate::embedded::real::mat_vec_acc(alpha, m, x, out)
}

/// `out += alpha · M x` for a *column-major* M with `out.len()` rows (axpy by columns: for
/// few rows this vectorises where row dot products would not).
#[inline]
pub fn cm_mat_vec_acc(alpha: f64, m: &[f64], x: &[f64], out: &mut [f64]) {
    let r = out.len();
    for (col, xj) in m.chunks_exact(r).zip(x) {
        let a = alpha * xj;
        for (o, mv) in out.iter_mut().zip(col) {
            *o += mv * a;
        }
    }
}

/// The entries of a matrix in column-major order.
pub fn col_major(m: &DMatrix<f64>) -> alloc::vec::Vec<f64> {
    m.as_slice().to_vec()
}

/// Below this many rows a dense product is applied by columns ([`cm_mat_vec_acc`]).
pub const COLUMN_FORM_ROWS: usize = 32;

/// A dense matrix stored for `out += alpha · M x`: by columns below [`COLUMN_FORM_ROWS`]
/// rows, by rows (dot products) above.
#[derive(Debug, Clone)]
pub struct DenseOp {
    v: alloc::vec::Vec<f64>,
    by_columns: bool,
    /// The widest SIMD the CPU has, for the row form (runtime detection needs `std`).
    #[cfg(feature = "std")]
    arch: pulp::Arch,
}

impl DenseOp {
    /// The storage for M.
    pub fn new(m: &DMatrix<f64>) -> Self {
        let by_columns = m.nrows() < COLUMN_FORM_ROWS;
        DenseOp {
            v: if by_columns {
                col_major(m)
            } else {
                row_major(m)
            },
            by_columns,
            #[cfg(feature = "std")]
            arch: pulp::Arch::new(),
        }
    }
    /// Stored numbers (= multiply-adds of one product).
    pub fn len(&self) -> usize {
        self.v.len()
    }
    /// The matrix (of `rows` rows) row-major.
    pub fn to_row_major(&self, rows: usize) -> alloc::vec::Vec<f64> {
        if !self.by_columns || rows == 0 {
            return self.v.clone();
        }
        let cols = self.v.len() / rows;
        let mut out = alloc::vec::Vec::with_capacity(self.v.len());
        for i in 0..rows {
            for j in 0..cols {
                out.push(self.v[j * rows + i]);
            }
        }
        out
    }
    /// True for a 0×0 matrix.
    pub fn is_empty(&self) -> bool {
        self.v.is_empty()
    }
    /// `out += alpha · M x`.
    #[inline]
    pub fn apply_acc(&self, alpha: f64, x: &[f64], out: &mut [f64]) {
        #[cfg(feature = "std")]
        if !self.by_columns && x.len() == 1 {
            // One column (B, C B, Ã B, J for m = 1): what the SIMD row form below computes for
            // each row, `o += α (0 + M_i0 x_0)`, without a reduction per row (vectorises across
            // rows).
            let x0 = x[0];
            for (o, mv) in out.iter_mut().zip(&self.v) {
                *o += alpha * (0.0 + mv * x0);
            }
            return;
        }
        if !self.by_columns {
            // Large products (the O(n̄ p̄) ones): compiled for the CPU's widest SIMD at run time.
            #[cfg(feature = "std")]
            return self.arch.dispatch(SimdMatVecAcc {
                alpha,
                m: &self.v,
                x,
                out,
            });
            #[cfg(not(feature = "std"))]
            return mat_vec_acc(alpha, &self.v, x, out);
        }
        // The column form compiled for the CPU's widest SIMD too (plain multiplies and adds,
        // never fused: the same rounding as the SSE2 build, only more rows per instruction);
        // a single column costs less than the dispatch.
        #[cfg(feature = "std")]
        if x.len() > 1 {
            return self.arch.dispatch(ColumnForm {
                alpha,
                m: &self.v,
                x,
                out,
            });
        }
        column_form(alpha, &self.v, x, out)
    }
}

impl DenseOp {
    /// [`Self::apply_acc`] with the column form (below [`COLUMN_FORM_ROWS`] rows: B, C B, Ã B, J
    /// and C of a small plant) inlined at the caller, rows fixed, without the SIMD dispatch: the
    /// same operations in the same order, without the call.
    #[inline(always)]
    pub fn apply_acc_inline(&self, alpha: f64, x: &[f64], out: &mut [f64]) {
        if self.by_columns {
            fixed_len!(out.len(), cm_fixed(alpha, &self.v, x, out));
        }
        self.apply_acc(alpha, x, out)
    }
}

impl DenseOp {
    /// `out = base + M1 x1 + M2 x2`: [`Self::apply_from_inline`] with M1 then
    /// [`Self::apply_acc_inline`] with M2 (alpha = 1; the same operations in the same order), in
    /// one pass when both are stored by columns.
    #[inline(always)]
    pub fn apply2_from_inline(
        base: &[f64],
        (m1, x1): (&DenseOp, &[f64]),
        (m2, x2): (&DenseOp, &[f64]),
        out: &mut [f64],
    ) {
        #[inline(always)]
        fn fixed<const R: usize>(
            base: &[f64],
            (m1, x1): (&[f64], &[f64]),
            (m2, x2): (&[f64], &[f64]),
            out: &mut [f64],
        ) {
            let acc: [f64; R] = base.try_into().expect("rows");
            let acc = cm_fixed_from::<R>(acc, 1.0, m1, x1);
            let out: &mut [f64; R] = out.try_into().expect("rows");
            *out = cm_fixed_from::<R>(acc, 1.0, m2, x2);
        }
        if m1.by_columns && m2.by_columns && base.len() == out.len() {
            fixed_len!(out.len(), fixed(base, (&m1.v, x1), (&m2.v, x2), out));
        }
        m1.apply_from_inline(base, 1.0, x1, out);
        m2.apply_acc_inline(1.0, x2, out)
    }

    /// `out = base + alpha · M x`: [`Self::apply_acc_inline`] on a copy of `base` (the same
    /// operations in the same order), in one pass for the column form.
    #[inline(always)]
    pub fn apply_from_inline(&self, base: &[f64], alpha: f64, x: &[f64], out: &mut [f64]) {
        #[inline(always)]
        fn fixed<const R: usize>(base: &[f64], alpha: f64, m: &[f64], x: &[f64], out: &mut [f64]) {
            let acc: [f64; R] = base.try_into().expect("rows");
            let out: &mut [f64; R] = out.try_into().expect("rows");
            *out = cm_fixed_from::<R>(acc, alpha, m, x);
        }
        if self.by_columns && base.len() == out.len() {
            fixed_len!(out.len(), fixed(base, alpha, &self.v, x, out));
        }
        out.copy_from_slice(base);
        self.apply_acc_inline(alpha, x, out)
    }
}

/// [`mat_vec`] forced inline at the caller (the small products of every sample, G y and
/// G C A x̂ with m = 1): the same operations in the same order.
#[inline(always)]
pub fn mat_vec_inline(m: &[f64], x: &[f64], out: &mut [f64]) {
    let c = x.len();
    if c == 1 {
        let (x0, r) = (x[0], out.len());
        for (o, mv) in out.iter_mut().zip(&m[..r]) {
            *o = mv * x0;
        }
        return;
    }
    if out.len() == 1 {
        // (One row, m = 1: no loop.)
        out[0] = dot_small(&m[..c], x);
        return;
    }
    for (i, o) in out.iter_mut().enumerate() {
        *o = dot_small(&m[i * c..(i + 1) * c], x);
    }
}

/// [`dot`] with the length fixed below 32 (the step's vectors of n̄, p̄ or m numbers: every
/// loop unrolled, one jump instead of the loop's set-up), forced inline: the same partial sums
/// in the same order.
#[inline(always)]
pub fn dot_small(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    macro_rules! arms {
        ($($n:literal),*) => {
            match n {
                $( $n => return dot_fixed::<$n>(
                    a[..$n].try_into().expect("length"),
                    b[..$n].try_into().expect("length"),
                ), )*
                _ => {}
            }
        };
    }
    arms!(
        1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25,
        26, 27, 28, 29, 30, 31
    );
    dot_inline(a, b)
}

/// `dst.copy_from_slice(src)` with the length fixed below 32 (the step's short vectors: a few
/// moves instead of a `memcpy` call), forced inline.
///
/// # Panics
/// If the lengths differ.
#[inline(always)]
pub fn copy_small(dst: &mut [f64], src: &[f64]) {
    macro_rules! arms {
        ($($n:literal),*) => {
            if dst.len() == src.len() {
                match src.len() {
                    $( $n => {
                        let d: &mut [f64; $n] = dst.try_into().expect("length");
                        *d = *<&[f64; $n]>::try_from(src).expect("length");
                        return;
                    } )*
                    _ => {}
                }
            }
        };
    }
    arms!(
        1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25,
        26, 27, 28, 29, 30, 31
    );
    dst.copy_from_slice(src)
}

/// `out_i = f(a_i, b_i)` over `out.len()` entries, the length fixed below 32 (the step's
/// vectors of m numbers: no vector loop set-up for one or two entries), forced inline.
///
/// # Panics
/// If `a` or `b` is shorter than `out`.
#[inline(always)]
pub fn map2_small(out: &mut [f64], a: &[f64], b: &[f64], f: impl Fn(f64, f64) -> f64) {
    #[inline(always)]
    fn fixed<const N: usize>(o: &mut [f64], a: &[f64], b: &[f64], f: impl Fn(f64, f64) -> f64) {
        let o: &mut [f64; N] = o.try_into().expect("length");
        let a: &[f64; N] = a[..N].try_into().expect("length");
        let b: &[f64; N] = b[..N].try_into().expect("length");
        for i in 0..N {
            o[i] = f(a[i], b[i]);
        }
    }
    fixed_len!(out.len(), fixed(out, a, b, f));
    let (a, b) = (&a[..out.len()], &b[..out.len()]);
    for ((o, a), b) in out.iter_mut().zip(a).zip(b) {
        *o = f(*a, *b);
    }
}

/// Whether every entry is finite (no NaN, no ±∞), the length fixed below 32: no early exit,
/// so the short vectors of a sample are tested without a loop. Forced inline.
#[inline(always)]
pub fn all_finite_small(v: &[f64]) -> bool {
    #[inline(always)]
    fn fixed<const N: usize>(v: &[f64]) -> bool {
        let v: &[f64; N] = v.try_into().expect("length");
        let mut ok = true;
        for x in v {
            ok &= x.is_finite();
        }
        ok
    }
    fixed_len!(v.len(), fixed(v));
    v.iter().all(|x| x.is_finite())
}

/// A sample index as f64: `k as f64` for k < 2⁶³ (every index a loop reaches) by one signed
/// conversion instead of the unsigned one's six instructions.
#[inline(always)]
pub fn index_f64(k: usize) -> f64 {
    k as i64 as f64
}

/// [`norm`] by [`dot_small`] (forced inline; the same number).
#[inline(always)]
pub fn norm_small(v: &[f64]) -> f64 {
    sqrt(dot_small(v, v))
}

/// [`dot_inline`] at a fixed length: the same operations in the same order.
#[inline(always)]
fn dot_fixed<const N: usize>(a: &[f64; N], b: &[f64; N]) -> f64 {
    if N < 8 {
        let mut s = 0.0;
        for i in 0..N {
            s += a[i] * b[i];
        }
        return s;
    }
    let mut s = [0.0; 4];
    for c in 0..N / 4 {
        for l in 0..4 {
            s[l] += a[4 * c + l] * b[4 * c + l];
        }
    }
    let mut r = (s[0] + s[2]) + (s[1] + s[3]);
    for i in N / 4 * 4..N {
        r += a[i] * b[i];
    }
    r
}

/// `out += alpha · M x` for a column-major M, with the row count fixed below 33 rows.
#[inline(always)]
fn column_form(alpha: f64, m: &[f64], x: &[f64], out: &mut [f64]) {
    macro_rules! arms {
        ($($r:literal),*) => {
            match out.len() {
                $( $r => return cm_fixed::<$r>(alpha, m, x, out), )*
                _ => {}
            }
        };
    }
    arms!(
        1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25,
        26, 27, 28, 29, 30, 31, 32
    );
    cm_mat_vec_acc(alpha, m, x, out)
}

#[cfg(feature = "std")]
struct ColumnForm<'a> {
    alpha: f64,
    m: &'a [f64],
    x: &'a [f64],
    out: &'a mut [f64],
}

#[cfg(feature = "std")]
impl pulp::WithSimd for ColumnForm<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        column_form(self.alpha, self.m, self.x, self.out)
    }
}

/// [`mat_vec_acc`] (row dot products with four partial sums) compiled for the CPU's widest
/// SIMD at run time: the same operations in the same order (no fused multiply-adds), so the
/// same result as the SSE2 build and the firmware kernel.
#[inline]
pub fn mat_vec_acc_wide(alpha: f64, m: &[f64], x: &[f64], out: &mut [f64]) {
    #[cfg(feature = "std")]
    return pulp::Arch::new().dispatch(RowForm { alpha, m, x, out });
    #[cfg(not(feature = "std"))]
    mat_vec_acc(alpha, m, x, out)
}

#[cfg(feature = "std")]
struct RowForm<'a> {
    alpha: f64,
    m: &'a [f64],
    x: &'a [f64],
    out: &'a mut [f64],
}

#[cfg(feature = "std")]
impl pulp::WithSimd for RowForm<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let c = self.x.len();
        if c == 1 {
            return crate::embedded::real::mat_vec_acc(self.alpha, self.m, self.x, self.out);
        }
        for (o, row) in self.out.iter_mut().zip(self.m.chunks_exact(c)) {
            *o += self.alpha * dot_inline(row, self.x);
        }
    }
}

/// [`dot`] forced inline (so that it is compiled for the SIMD of the caller's dispatch): the
/// same four partial sums from 8 terms on, combined in the same order.
#[inline(always)]
fn dot_inline(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    if n < 8 {
        let mut s = 0.0;
        for i in 0..n {
            s += a[i] * b[i];
        }
        return s;
    }
    let mut s = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        s[0] += x[0] * y[0];
        s[1] += x[1] * y[1];
        s[2] += x[2] * y[2];
        s[3] += x[3] * y[3];
    }
    let mut r = (s[0] + s[2]) + (s[1] + s[3]);
    for (x, y) in ra.iter().zip(rb) {
        r += *x * *y;
    }
    r
}

/// `out = M x` (row-major M, as [`mat_vec`]) compiled for the CPU's widest SIMD at run time
/// (the same operations in the same order).
#[inline]
pub fn mat_vec_wide(m: &[f64], x: &[f64], out: &mut [f64]) {
    #[cfg(feature = "std")]
    if x.len() > 1 {
        return pulp::Arch::new().dispatch(RowsInto { m, x, out });
    }
    mat_vec(m, x, out)
}

#[cfg(feature = "std")]
struct RowsInto<'a> {
    m: &'a [f64],
    x: &'a [f64],
    out: &'a mut [f64],
}

#[cfg(feature = "std")]
impl pulp::WithSimd for RowsInto<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let c = self.x.len();
        for (o, row) in self.out.iter_mut().zip(self.m.chunks_exact(c)) {
            *o = dot_inline(row, self.x);
        }
    }
}

impl DenseOp {
    /// `out1 += a1 · M x1` and `out2 += a2 · M x2` in one pass over M: each result is what
    /// [`Self::apply_acc`] gives for it alone (the same operations in the same order), but a
    /// large M is read once for both.
    #[inline]
    pub fn apply_acc2(
        &self,
        a1: f64,
        x1: &[f64],
        out1: &mut [f64],
        a2: f64,
        x2: &[f64],
        out2: &mut [f64],
    ) {
        #[cfg(feature = "std")]
        if !self.by_columns && x1.len() > 1 && x1.len() == x2.len() && out1.len() == out2.len() {
            return self.arch.dispatch(SimdMatVecAcc2 {
                a1,
                a2,
                m: &self.v,
                x1,
                x2,
                out1,
                out2,
            });
        }
        self.apply_acc(a1, x1, out1);
        self.apply_acc(a2, x2, out2);
    }
}

/// [`SimdMatVecAcc`] for two vectors at once (each row read once; each dot product with the
/// same accumulators in the same order as the one-vector kernel).
#[cfg(feature = "std")]
struct SimdMatVecAcc2<'a> {
    a1: f64,
    a2: f64,
    m: &'a [f64],
    x1: &'a [f64],
    x2: &'a [f64],
    out1: &'a mut [f64],
    out2: &'a mut [f64],
}

#[cfg(feature = "std")]
impl pulp::WithSimd for SimdMatVecAcc2<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let c = self.x1.len();
        let (xh, xt) = S::as_simd_f64s(self.x1);
        let (zh, zt) = S::as_simd_f64s(self.x2);
        let rows = self.m.chunks_exact(c);
        for ((o1, o2), row) in self.out1.iter_mut().zip(self.out2.iter_mut()).zip(rows) {
            let (rh, rt) = S::as_simd_f64s(row);
            let zero = simd.splat_f64s(0.0);
            let (mut a0, mut a1, mut a2, mut a3) = (zero, zero, zero, zero);
            let (mut b0, mut b1, mut b2, mut b3) = (zero, zero, zero, zero);
            let (r4, r1) = rh.split_at(rh.len() / 4 * 4);
            let (x4, x1) = xh.split_at(r4.len());
            let (z4, z1) = zh.split_at(r4.len());
            for ((r, x), z) in r4
                .chunks_exact(4)
                .zip(x4.chunks_exact(4))
                .zip(z4.chunks_exact(4))
            {
                a0 = simd.mul_add_e_f64s(r[0], x[0], a0);
                a1 = simd.mul_add_e_f64s(r[1], x[1], a1);
                a2 = simd.mul_add_e_f64s(r[2], x[2], a2);
                a3 = simd.mul_add_e_f64s(r[3], x[3], a3);
                b0 = simd.mul_add_e_f64s(r[0], z[0], b0);
                b1 = simd.mul_add_e_f64s(r[1], z[1], b1);
                b2 = simd.mul_add_e_f64s(r[2], z[2], b2);
                b3 = simd.mul_add_e_f64s(r[3], z[3], b3);
            }
            for ((r, x), z) in r1.iter().zip(x1).zip(z1) {
                a0 = simd.mul_add_e_f64s(*r, *x, a0);
                b0 = simd.mul_add_e_f64s(*r, *z, b0);
            }
            let acc = simd.add_f64s(simd.add_f64s(a0, a1), simd.add_f64s(a2, a3));
            let bcc = simd.add_f64s(simd.add_f64s(b0, b1), simd.add_f64s(b2, b3));
            let mut s1 = simd.reduce_sum_f64s(acc);
            let mut s2 = simd.reduce_sum_f64s(bcc);
            for ((r, x), z) in rt.iter().zip(xt).zip(zt) {
                s1 += r * x;
                s2 += r * z;
            }
            *o1 += self.a1 * s1;
            *o2 += self.a2 * s2;
        }
    }
}

/// `out += alpha · M x` (row-major M), each row a dot product in the CPU's widest SIMD with
/// fused multiply-adds (pulp's runtime dispatch).
#[cfg(feature = "std")]
struct SimdMatVecAcc<'a> {
    alpha: f64,
    m: &'a [f64],
    x: &'a [f64],
    out: &'a mut [f64],
}

#[cfg(feature = "std")]
impl pulp::WithSimd for SimdMatVecAcc<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let c = self.x.len();
        if c == 0 {
            return;
        }
        let (xh, xt) = S::as_simd_f64s(self.x);
        for (o, row) in self.out.iter_mut().zip(self.m.chunks_exact(c)) {
            let (rh, rt) = S::as_simd_f64s(row);
            let zero = simd.splat_f64s(0.0);
            let (mut a0, mut a1, mut a2, mut a3) = (zero, zero, zero, zero);
            let (r4, r1) = rh.split_at(rh.len() / 4 * 4);
            let (x4, x1) = xh.split_at(r4.len());
            for (r, x) in r4.chunks_exact(4).zip(x4.chunks_exact(4)) {
                a0 = simd.mul_add_e_f64s(r[0], x[0], a0);
                a1 = simd.mul_add_e_f64s(r[1], x[1], a1);
                a2 = simd.mul_add_e_f64s(r[2], x[2], a2);
                a3 = simd.mul_add_e_f64s(r[3], x[3], a3);
            }
            for (r, x) in r1.iter().zip(x1) {
                a0 = simd.mul_add_e_f64s(*r, *x, a0);
            }
            let acc = simd.add_f64s(simd.add_f64s(a0, a1), simd.add_f64s(a2, a3));
            let mut sum = simd.reduce_sum_f64s(acc);
            for (r, x) in rt.iter().zip(xt) {
                sum += r * x;
            }
            *o += self.alpha * sum;
        }
    }
}

/// The operators of the small-n̄ finite-time update ([`SmallUpdate::apply`]), column-major,
/// for n̄ < [`COLUMN_FORM_ROWS`] rows: L (n̄×p̄),
/// `[e^{Ã dt} − I, Γ]` (n̄×2n̄, side by side) and `Φ − I` (n̄×n̄).
#[derive(Debug, Clone)]
pub struct SmallUpdate {
    l: alloc::vec::Vec<f64>,
    eg: alloc::vec::Vec<f64>,
    phi: alloc::vec::Vec<f64>,
    /// C's blocks row-major back to back when every plant has the same p_a×n_a ≤ 6×6, with
    /// that shape (see [`Self::with_c_blocks`]).
    c_blocks: Option<(alloc::vec::Vec<f64>, usize, usize)>,
    #[cfg(feature = "std")]
    arch: pulp::Arch,
}

impl SmallUpdate {
    /// From the matrices (None above [`COLUMN_FORM_ROWS`] rows or for mismatched shapes).
    pub fn new(
        l: &DMatrix<f64>,
        e: &DMatrix<f64>,
        gamma: &DMatrix<f64>,
        phi: &DMatrix<f64>,
    ) -> Option<Self> {
        let n = e.nrows();
        let square = |m: &DMatrix<f64>| m.nrows() == n && m.ncols() == n;
        if n == 0 || n >= COLUMN_FORM_ROWS || l.nrows() != n {
            return None;
        }
        if !(square(e) && square(gamma) && square(phi)) {
            return None;
        }
        let mut eg = col_major(e);
        eg.extend_from_slice(gamma.as_slice());
        Some(SmallUpdate {
            l: col_major(l),
            eg,
            phi: col_major(phi),
            c_blocks: None,
            #[cfg(feature = "std")]
            arch: pulp::Arch::new(),
        })
    }

    /// With C as `blocks` (row-major, back to back) of one shape `pa×na` (ignored unless both
    /// are 1..=6): [`Self::c_into`] then applies it block by block.
    pub fn with_c_blocks(mut self, blocks: alloc::vec::Vec<f64>, pa: usize, na: usize) -> Self {
        if (1..=6).contains(&pa) && (1..=6).contains(&na) && blocks.len().is_multiple_of(pa * na) {
            self.c_blocks = Some((blocks, pa, na));
        }
        self
    }

    /// `out = C x` block by block ([`block_mv`]'s sums: the numbers of `StackedPlant::c_into`),
    /// the shape dispatched once; false (nothing written) without uniform blocks.
    #[inline]
    pub fn c_into(&self, x: &[f64], out: &mut [f64]) -> bool {
        self.c_map(x, None, out)
    }

    /// `out = y − C x` ([`Self::c_into`]'s sums subtracted from y as they are formed: the
    /// numbers of `c_into` then `y − out`); false (nothing written) without uniform blocks.
    #[inline]
    pub fn c_residual(&self, x: &[f64], y: &[f64], out: &mut [f64]) -> bool {
        self.c_map(x, Some(y), out)
    }

    #[inline(always)]
    fn c_map(&self, x: &[f64], y: Option<&[f64]>, out: &mut [f64]) -> bool {
        let Some((c, pa, na)) = &self.c_blocks else {
            return false;
        };
        #[inline(always)]
        fn uni<const R: usize, const C: usize>(
            c: &[f64],
            x: &[f64],
            y: Option<&[f64]>,
            out: &mut [f64],
        ) {
            // (Indices, not zipped chunks: the 36 shapes in one function leave zip uninlined.)
            for b in 0..out.len() / R {
                let blk = &c[b * R * C..(b + 1) * R * C];
                let o = &mut out[b * R..(b + 1) * R];
                mv_fixed::<R, C>(blk, &x[b * C..(b + 1) * C], o);
                if let Some(y) = y {
                    for (o, y) in o.iter_mut().zip(&y[b * R..(b + 1) * R]) {
                        *o = y - *o;
                    }
                }
            }
        }
        macro_rules! shapes {
            ($($r:literal),*) => {
                match (*pa, *na) {
                    $(
                        ($r, 1) => uni::<$r, 1>(c, x, y, out),
                        ($r, 2) => uni::<$r, 2>(c, x, y, out),
                        ($r, 3) => uni::<$r, 3>(c, x, y, out),
                        ($r, 4) => uni::<$r, 4>(c, x, y, out),
                        ($r, 5) => uni::<$r, 5>(c, x, y, out),
                        ($r, 6) => uni::<$r, 6>(c, x, y, out),
                    )*
                    _ => return false,
                }
            };
        }
        shapes!(1, 2, 3, 4, 5, 6);
        true
    }

    /// `w = f + L e_y`, `x += (E x + Γ w)` and, with r, `r += (Φ − I) r` (each sum formed from zero
    /// before it is added): the products of [`DenseOp::apply_acc`] by columns (the same operations
    /// in the same order, so the same numbers), in one SIMD dispatch with the rows fixed.
    #[inline]
    pub fn apply(
        &self,
        ey: &[f64],
        f: &[f64],
        w: &mut [f64],
        x: &mut [f64],
        r: Option<&mut [f64]>,
    ) {
        let k = SmallKernel {
            u: self,
            ey,
            f,
            w,
            x,
            r,
        };
        #[cfg(feature = "std")]
        return self.arch.dispatch(k);
        #[cfg(not(feature = "std"))]
        k.run()
    }
}

struct SmallKernel<'a> {
    u: &'a SmallUpdate,
    ey: &'a [f64],
    f: &'a [f64],
    w: &'a mut [f64],
    x: &'a mut [f64],
    r: Option<&'a mut [f64]>,
}

impl SmallKernel<'_> {
    #[inline(always)]
    fn run(self) {
        macro_rules! arms {
            ($($r:literal),*) => {
                match self.x.len() {
                    $( $r => return self.fixed::<$r>(), )*
                    _ => unreachable!("SmallUpdate has fewer than COLUMN_FORM_ROWS rows"),
                }
            };
        }
        arms!(
            1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24,
            25, 26, 27, 28, 29, 30, 31
        );
    }

    #[inline(always)]
    fn fixed<const R: usize>(self) {
        let u = self.u;
        // w = f + L e_y (L's columns added to f in turn, as `cm_fixed`).
        let mut w: [f64; R] = self.f.try_into().expect("rows");
        for (col, e) in u.l.as_chunks::<R>().0.iter().zip(self.ey) {
            for i in 0..R {
                w[i] += col[i] * e;
            }
        }
        *<&mut [f64; R]>::try_from(self.w).expect("rows") = w;
        // x += (E x + Γ w): the columns of [E Γ] against [x; w], from zero.
        // (Square R×R blocks as arrays: every loop of fixed length, unrolled.)
        let x: &mut [f64; R] = self.x.try_into().expect("rows");
        let (ce, cg) = u.eg.as_chunks::<R>().0.split_at(R);
        let ce: &[[f64; R]; R] = ce.try_into().expect("square");
        let cg: &[[f64; R]; R] = cg.try_into().expect("square");
        let mut v = [0.0; R];
        for j in 0..R {
            for i in 0..R {
                v[i] += ce[j][i] * x[j];
            }
        }
        for j in 0..R {
            for i in 0..R {
                v[i] += cg[j][i] * w[j];
            }
        }
        for i in 0..R {
            x[i] += v[i];
        }
        let Some(r) = self.r else { return };
        let r: &mut [f64; R] = r.try_into().expect("rows");
        let cp: &[[f64; R]; R] = u.phi.as_chunks::<R>().0.try_into().expect("square");
        let mut v = [0.0; R];
        for j in 0..R {
            for i in 0..R {
                v[i] += cp[j][i] * r[j];
            }
        }
        for i in 0..R {
            r[i] += v[i];
        }
    }
}

#[cfg(feature = "std")]
impl pulp::WithSimd for SmallKernel<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        self.run()
    }
}

/// [`cm_mat_vec_acc`] with the row count fixed: the result stays in registers across columns.
#[inline(always)]
fn cm_fixed<const R: usize>(alpha: f64, m: &[f64], x: &[f64], out: &mut [f64]) {
    let out: &mut [f64; R] = out.try_into().expect("rows");
    *out = cm_fixed_from(*out, alpha, m, x);
}

/// `acc + alpha · M x` for a column-major M of R rows (the sums of [`cm_fixed`]).
#[inline(always)]
fn cm_fixed_from<const R: usize>(mut acc: [f64; R], alpha: f64, m: &[f64], x: &[f64]) -> [f64; R] {
    if let ([x0], Some(col)) = (x, m.first_chunk::<R>()) {
        // One column (B, J, C B for m = 1): the loop's one pass without its set-up.
        let a = alpha * x0;
        for i in 0..R {
            acc[i] += col[i] * a;
        }
        return acc;
    }
    for (col, xj) in m.as_chunks::<R>().0.iter().zip(x) {
        let a = alpha * xj;
        for i in 0..R {
            acc[i] += col[i] * a;
        }
    }
    acc
}

/// [`mat_vec`] for a small block (fully unrolled for up to 6×6). The shape is dispatched by
/// two jump tables (rows, then columns), not a chain of comparisons on the pair: the
/// structured products call this once per plant block, several times a sample.
#[inline]
pub fn block_mv(m: &[f64], x: &[f64], out: &mut [f64]) {
    macro_rules! cols {
        ($r:literal) => {
            match x.len() {
                1 => return mv_fixed::<$r, 1>(m, x, out),
                2 => return mv_fixed::<$r, 2>(m, x, out),
                3 => return mv_fixed::<$r, 3>(m, x, out),
                4 => return mv_fixed::<$r, 4>(m, x, out),
                5 => return mv_fixed::<$r, 5>(m, x, out),
                6 => return mv_fixed::<$r, 6>(m, x, out),
                _ => {}
            }
        };
    }
    match out.len() {
        1 => cols!(1),
        2 => cols!(2),
        3 => cols!(3),
        4 => cols!(4),
        5 => cols!(5),
        6 => cols!(6),
        _ => {}
    }
    mat_vec(m, x, out)
}

#[inline(always)]
pub(crate) fn mv_fixed<const R: usize, const C: usize>(m: &[f64], x: &[f64], out: &mut [f64]) {
    let m: &[[f64; C]; R] = m[..R * C]
        .as_chunks::<C>()
        .0
        .try_into()
        .expect("block shape");
    let x: &[f64; C] = x.try_into().expect("block shape");
    let out: &mut [f64; R] = out.try_into().expect("block shape");
    for i in 0..R {
        let mut s = 0.0;
        for j in 0..C {
            s += m[i][j] * x[j];
        }
        out[i] = s;
    }
}

/// The entries of a matrix in row-major order.
pub fn row_major(m: &DMatrix<f64>) -> alloc::vec::Vec<f64> {
    let mut v = alloc::vec::Vec::with_capacity(m.len());
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            v.push(m[(i, j)]);
        }
    }
    v
}

/// `out = scale · v/|v|`, and `out = 0` when `v = 0` (spec notation `unit`).
#[inline]
pub fn unit_into(v: &[f64], scale: f64, out: &mut [f64]) {
    crate::embedded::real::unit_into(v, scale, out)
}

/// Iteration cap of the iterative decompositions below, for a matrix of `rows x cols`: far
/// above what a finite, scaled matrix needs, so that only a decomposition that would never
/// converge (nalgebra's `new` loops forever on NaN) stops on it.
fn max_iterations(rows: usize, cols: usize) -> usize {
    10_000 + 1_000 * rows.max(cols)
}

/// True if every entry is finite.
pub fn all_finite(m: &DMatrix<f64>) -> bool {
    m.iter().all(|v| v.is_finite())
}

/// The matrix divided by its largest |entry| (so no intermediate of a decomposition can
/// overflow), and that scale (1 for a zero matrix). None if an entry is not finite.
fn scaled(m: &DMatrix<f64>) -> Option<(DMatrix<f64>, f64)> {
    if !all_finite(m) {
        return None;
    }
    let s = m.amax();
    if s > 0.0 {
        Some((m / s, s))
    } else {
        Some((m.clone(), 1.0))
    }
}

/// The SVD of `m` (singular values largest first), computed on `m / max|m_ij|` with a bounded
/// number of iterations and scaled back. None if `m` has a non-finite entry or the iteration
/// did not converge — never an endless loop, whatever the input.
pub fn svd(m: &DMatrix<f64>, compute_u: bool, compute_v: bool) -> Option<SVD<f64, Dyn, Dyn>> {
    let (ms, s) = scaled(m)?;
    let (r, c) = m.shape();
    let mut d = SVD::try_new(ms, compute_u, compute_v, f64::EPSILON, max_iterations(r, c))?;
    d.singular_values *= s;
    Some(d)
}

/// Eigenvalues of a symmetric matrix (through [`svd`]'s scaling and iteration cap). None if an
/// entry is not finite or the iteration did not converge.
pub fn symmetric_eigenvalues(m: &DMatrix<f64>) -> Option<DVector<f64>> {
    let (ms, s) = scaled(m)?;
    let n = m.nrows();
    let e = SymmetricEigen::try_new(ms, f64::EPSILON, max_iterations(n, n))?;
    Some(e.eigenvalues * s)
}

/// Eigenvalues of a square matrix (real Schur form, scaled and with an iteration cap). None if
/// an entry is not finite or the iteration did not converge.
pub fn complex_eigenvalues(m: &DMatrix<f64>) -> Option<alloc::vec::Vec<Complex<f64>>> {
    let (ms, s) = scaled(m)?;
    let n = m.nrows();
    let schur = Schur::try_new(ms, f64::EPSILON, max_iterations(n, n))?;
    Some(
        schur
            .complex_eigenvalues()
            .iter()
            .map(|z| Complex::new(z.re * s, z.im * s))
            .collect(),
    )
}

/// Singular values, largest first (all NaN if `m` has a non-finite entry: see [`svd`]).
pub fn singular_values(m: &DMatrix<f64>) -> DVector<f64> {
    if m.is_empty() {
        return DVector::zeros(0);
    }
    match svd(m, false, false) {
        Some(d) => {
            let mut s = d.singular_values;
            s.as_mut_slice()
                .sort_by(|a, b| b.partial_cmp(a).unwrap_or(core::cmp::Ordering::Equal));
            s
        }
        None => DVector::from_element(m.nrows().min(m.ncols()), f64::NAN),
    }
}

/// The spectral norm ‖M‖₂ = σ_max (0 for an empty matrix; a NaN singular value is ignored, so
/// check finiteness first): the one spectral norm of the workspace.
pub fn spectral_norm(m: &DMatrix<f64>) -> f64 {
    singular_values(m).iter().copied().fold(0.0, f64::max)
}

/// The Frobenius norm, computed on the matrix scaled by its largest entry (`a.norm()` overflows
/// to inf for entries above ~1e154).
pub fn safe_norm(a: &DMatrix<f64>) -> f64 {
    let s = a.amax();
    if s > 0.0 && s.is_finite() {
        (a / s).norm() * s
    } else {
        a.norm()
    }
}

/// The Euclidean norm of a slice, scaled by its largest entry (no overflow for finite entries
/// below ~1.8e308/√len).
pub fn safe_norm_vec(v: &[f64]) -> f64 {
    let s = v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    if s > 0.0 && s.is_finite() {
        sqrt(v.iter().map(|x| (x / s) * (x / s)).sum::<f64>()) * s
    } else {
        sqrt(v.iter().map(|x| x * x).sum::<f64>())
    }
}

/// Relative tolerance of numerical rank decisions (the same rule as `oism_design::linalg`).
pub const RANK_TOL: f64 = 1e-9;

/// Numerical rank with tolerance `RANK_TOL · max(rows, cols) · σ_max` (0 for a matrix with a
/// non-finite entry).
pub fn rank(m: &DMatrix<f64>) -> usize {
    let s = singular_values(m);
    if s.is_empty() || s[0].is_nan() || s[0] <= 0.0 {
        return 0;
    }
    let tol = RANK_TOL * (m.nrows().max(m.ncols()) as f64) * s[0];
    s.iter().filter(|&&v| v > tol).count()
}

/// Moore–Penrose pseudo-inverse (SVD) with the [`rank`] tolerance (all NaN for a matrix with
/// a non-finite entry, so that the caller's finiteness checks see it).
pub fn pinv(m: &DMatrix<f64>) -> DMatrix<f64> {
    if m.is_empty() {
        return DMatrix::zeros(m.ncols(), m.nrows());
    }
    let Some(d) = svd(m, true, true) else {
        return DMatrix::from_element(m.ncols(), m.nrows(), f64::NAN);
    };
    let smax = d.singular_values.max();
    let tol = RANK_TOL * (m.nrows().max(m.ncols()) as f64) * smax;
    d.pseudo_inverse(tol)
        .unwrap_or_else(|_| DMatrix::zeros(m.ncols(), m.nrows()))
}

#[cfg(test)]
mod decomposition_tests {
    use super::*;

    #[test]
    fn non_finite_input_gives_nan_not_an_endless_loop() {
        let m = DMatrix::from_row_slice(2, 2, &[1.0, f64::NAN, 0.0, 1.0]);
        assert!(svd(&m, true, true).is_none());
        assert!(symmetric_eigenvalues(&m).is_none());
        assert!(complex_eigenvalues(&m).is_none());
        assert!(singular_values(&m).iter().all(|v| v.is_nan()));
        assert_eq!(rank(&m), 0);
        assert!(pinv(&m).iter().all(|v| v.is_nan()));
        let inf = DMatrix::from_element(3, 2, f64::INFINITY);
        assert_eq!(rank(&inf), 0);
        assert_eq!(pinv(&inf).shape(), (2, 3));
    }

    #[test]
    fn huge_and_tiny_finite_entries_are_scaled() {
        // Entries whose squares overflow (or underflow): the plain SVD would see inf/0.
        for s in [1e300, 1e-300, 1.0] {
            let m = DMatrix::from_row_slice(2, 3, &[3.0 * s, 0.0, 0.0, 0.0, 4.0 * s, 0.0]);
            let sv = singular_values(&m);
            assert!(
                (sv[0] / (4.0 * s) - 1.0).abs() < 1e-14 && (sv[1] / (3.0 * s) - 1.0).abs() < 1e-14
            );
            assert_eq!(rank(&m), 2);
            let p = pinv(&m);
            assert!(((p[(1, 1)] * 4.0 * s) - 1.0).abs() < 1e-14, "{s}");
            let sym = DMatrix::from_row_slice(2, 2, &[2.0 * s, s, s, 2.0 * s]);
            let mut e = symmetric_eigenvalues(&sym).unwrap();
            e.as_mut_slice().sort_by(|a, b| a.partial_cmp(b).unwrap());
            assert!((e[0] / s - 1.0).abs() < 1e-12 && (e[1] / (3.0 * s) - 1.0).abs() < 1e-12);
            let rot = DMatrix::from_row_slice(2, 2, &[0.0, -s, s, 0.0]);
            let z = complex_eigenvalues(&rot).unwrap();
            assert!(z
                .iter()
                .all(|z| z.re.abs() <= 1e-12 * s && (z.im.abs() / s - 1.0).abs() < 1e-12));
        }
        assert_eq!(rank(&DMatrix::zeros(2, 2)), 0);
        assert_eq!(pinv(&DMatrix::zeros(2, 3)), DMatrix::zeros(3, 2));
        assert_eq!(singular_values(&DMatrix::zeros(0, 3)).len(), 0);
    }
}

#[cfg(test)]
mod short_vector_tests {
    use super::*;
    use alloc::{vec, vec::Vec};

    /// Deterministic entries in [−1, 1), with signed zeros, a huge and a tiny value mixed in.
    fn entries(seed: &mut u64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|_| {
                *seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let r = (*seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0;
                match *seed >> 60 {
                    0 => 0.0,
                    1 => -0.0,
                    2 => r * 1e300,
                    3 => r * 1e-300,
                    _ => r,
                }
            })
            .collect()
    }

    fn same(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    /// The fixed-length kernels of the step give the general kernels' numbers bit for bit, at
    /// every length below, at and above the fixed ones.
    #[test]
    fn the_short_vector_kernels_equal_the_general_ones_bit_for_bit() {
        let mut seed = 3;
        for n in 0..40 {
            for _ in 0..25 {
                let (a, b) = (entries(&mut seed, n), entries(&mut seed, n));
                assert!(same(&[dot_small(&a, &b)], &[dot(&a, &b)]), "dot {n}");
                assert!(same(&[norm_small(&a)], &[norm(&a)]), "norm {n}");
                let mut c = entries(&mut seed, n);
                copy_small(&mut c, &a);
                assert!(same(&c, &a), "copy {n}");
                map2_small(&mut c, &a, &b, |x, y| x - y);
                let want: Vec<f64> = a.iter().zip(&b).map(|(x, y)| x - y).collect();
                assert!(same(&c, &want), "map2 {n}");
            }
        }
    }

    /// `apply_from_inline` is `apply_acc_inline` on a copy of the base, in both storage forms.
    #[test]
    fn apply_from_equals_a_copy_then_apply_acc() {
        let mut seed = 5;
        for rows in [1, 2, 6, 9, 31, 32, 40] {
            for cols in [1, 2, 3, 5] {
                let m = DMatrix::from_column_slice(rows, cols, &entries(&mut seed, rows * cols));
                let op = DenseOp::new(&m);
                for alpha in [1.0, -1.0, 0.37] {
                    let (x, base) = (entries(&mut seed, cols), entries(&mut seed, rows));
                    let mut want = base.clone();
                    op.apply_acc_inline(alpha, &x, &mut want);
                    let mut got = vec![7.0; rows];
                    op.apply_from_inline(&base, alpha, &x, &mut got);
                    assert!(same(&got, &want), "{rows}x{cols} α = {alpha}");
                }
            }
        }
    }

    /// `c_residual` is `y − c_into` for every uniform block shape.
    #[test]
    fn the_output_residual_equals_y_minus_c_x() {
        let mut seed = 11;
        for (pa, na, blocks) in [(2, 3, 3), (1, 4, 5), (3, 2, 2), (6, 5, 1)] {
            let (n, p) = (na * blocks, pa * blocks);
            let sq = |s: &mut u64| DMatrix::from_column_slice(n, n, &entries(s, n * n));
            let l = DMatrix::from_column_slice(n, p, &entries(&mut seed, n * p));
            let (e, g, f) = (sq(&mut seed), sq(&mut seed), sq(&mut seed));
            let c = entries(&mut seed, pa * na * blocks);
            let su = SmallUpdate::new(&l, &e, &g, &f)
                .expect("small")
                .with_c_blocks(c, pa, na);
            let (x, y) = (entries(&mut seed, n), entries(&mut seed, p));
            let mut cx = vec![0.0; p];
            assert!(su.c_into(&x, &mut cx));
            let want: Vec<f64> = y.iter().zip(&cx).map(|(y, c)| y - c).collect();
            let mut got = vec![0.0; p];
            assert!(su.c_residual(&x, &y, &mut got));
            assert!(same(&got, &want), "{pa}x{na} x {blocks}");
        }
    }
}
