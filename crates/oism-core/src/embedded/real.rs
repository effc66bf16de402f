//! The scalar of the embedded loop (f32 or f64) and the dense kernels it runs on, generic over
//! it. Each kernel does its arithmetic in the same order as the one the allocating loop uses
//! (`crate::num`: four partial sums in a dot product from 8 terms on, products with fewer
//! than 32 rows by columns), so that the f64 embedded loop reproduces `Controller::step`.
use core::fmt::Debug;
use core::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};
use nalgebra::ComplexField;

/// A floating-point scalar of the embedded loop: implemented for `f32` and `f64`. The square
/// root and the exponential come from nalgebra (`libm` without `std`).
pub trait Real:
    Copy
    + PartialOrd
    + Default
    + Debug
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + 'static
{
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// The nearest value to an f64 (±∞ beyond the range).
    fn from_f64(v: f64) -> Self;
    /// The value as an f64 (exact for both).
    fn to_f64(self) -> f64;
    /// `k` as this scalar (`k as f64` for f64).
    fn from_usize(k: usize) -> Self;
    /// `√x`.
    fn sqrt(self) -> Self;
    /// `e^x`.
    fn exp(self) -> Self;
    /// Neither NaN nor ±∞.
    fn is_finite(self) -> bool;
    /// NaN.
    fn is_nan(self) -> bool;
    /// Whether the loop's running sums (the prior z̃, the estimate r̂, the windows' sums) carry
    /// a compensation term (Kahan): true for f32, whose 24 bits would otherwise lose the O(dt)
    /// increments of an O(1) state; false for f64 (the same arithmetic as `Controller`).
    const COMPENSATED: bool;
}

macro_rules! real {
    ($t:ty, $comp:expr) => {
        impl Real for $t {
            const COMPENSATED: bool = $comp;
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            #[inline]
            fn from_f64(v: f64) -> Self {
                v as $t
            }
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline]
            fn from_usize(k: usize) -> Self {
                k as $t
            }
            #[inline]
            fn sqrt(self) -> Self {
                <$t as ComplexField>::sqrt(self)
            }
            #[inline]
            fn exp(self) -> Self {
                <$t as ComplexField>::exp(self)
            }
            #[inline]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
            #[inline]
            fn is_nan(self) -> bool {
                <$t>::is_nan(self)
            }
        }
    };
}
real!(f32, true);
real!(f64, false);

/// Products with fewer rows than this run by columns (as `crate::num::COLUMN_FORM_ROWS`).
pub(crate) const COLUMN_FORM_ROWS: usize = 32;

/// `a · b` over the common length (four partial sums from 8 terms on).
#[inline]
pub(crate) fn dot<T: Real>(a: &[T], b: &[T]) -> T {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    if n < 8 {
        let mut s = T::ZERO;
        for i in 0..n {
            s += a[i] * b[i];
        }
        return s;
    }
    let mut s = [T::ZERO; 4];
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

/// Euclidean norm.
#[inline]
pub(crate) fn norm<T: Real>(v: &[T]) -> T {
    dot(v, v).sqrt()
}

/// `out = M x`, M row-major with `x.len()` columns and `out.len()` rows.
#[inline]
pub(crate) fn mat_vec<T: Real>(m: &[T], x: &[T], out: &mut [T]) {
    let c = x.len();
    if c == 1 {
        let x0 = x[0];
        let r = out.len();
        for (o, mv) in out.iter_mut().zip(&m[..r]) {
            *o = *mv * x0;
        }
        return;
    }
    for (o, row) in out.iter_mut().zip(m.chunks_exact(c)) {
        *o = dot(row, x);
    }
}

/// `out += alpha · M x` by row dot products (M row-major).
#[inline]
pub(crate) fn mat_vec_acc<T: Real>(alpha: T, m: &[T], x: &[T], out: &mut [T]) {
    let c = x.len();
    if c == 1 {
        let ax = alpha * x[0];
        let r = out.len();
        for (o, mv) in out.iter_mut().zip(&m[..r]) {
            *o += *mv * ax;
        }
        return;
    }
    for (o, row) in out.iter_mut().zip(m.chunks_exact(c)) {
        *o += alpha * dot(row, x);
    }
}

/// `out += alpha · M x` for a row-major M (`out.len()` rows, `x.len()` columns): by columns
/// (axpy) below [`COLUMN_FORM_ROWS`] rows, by row dot products above, as the allocating loop.
#[inline]
pub(crate) fn apply_acc<T: Real>(alpha: T, m: &[T], x: &[T], out: &mut [T]) {
    let (r, c) = (out.len(), x.len());
    if r >= COLUMN_FORM_ROWS {
        return mat_vec_acc(alpha, m, x, out);
    }
    // The column form adds `M_ij · (alpha x_j)` to out_i for j = 0, 1, … in turn: the same
    // additions, row by row over the row-major storage, four rows at a time (four independent
    // chains, so that the loop is not bound by the add latency).
    let m = &m[..r * c];
    let (o4, o1) = out.split_at_mut(r / 4 * 4);
    let (m4, m1) = m.split_at(r / 4 * 4 * c);
    for (o, rows) in o4.chunks_exact_mut(4).zip(m4.chunks_exact(4 * c)) {
        let (r0, rest) = rows.split_at(c);
        let (r1, rest) = rest.split_at(c);
        let (r2, r3) = rest.split_at(c);
        let (mut a0, mut a1, mut a2, mut a3) = (o[0], o[1], o[2], o[3]);
        for j in 0..c {
            let xj = alpha * x[j];
            a0 += r0[j] * xj;
            a1 += r1[j] * xj;
            a2 += r2[j] * xj;
            a3 += r3[j] * xj;
        }
        o[0] = a0;
        o[1] = a1;
        o[2] = a2;
        o[3] = a3;
    }
    for (o, row) in o1.iter_mut().zip(m1.chunks_exact(c)) {
        let mut acc = *o;
        for (mv, xj) in row.iter().zip(x) {
            acc += *mv * (alpha * *xj);
        }
        *o = acc;
    }
}

/// `out = scale · v/|v|` (0 for v = 0; the sign for one entry).
#[inline]
pub(crate) fn unit_into<T: Real>(v: &[T], scale: T, out: &mut [T]) {
    if v.len() == 1 {
        out[0] = if v[0] > T::ZERO {
            scale
        } else if v[0] < T::ZERO {
            -scale
        } else {
            T::ZERO
        };
        return;
    }
    let n = norm(v);
    if n > T::ZERO {
        let f = scale / n;
        for (o, x) in out.iter_mut().zip(v) {
            *o = f * *x;
        }
    } else {
        out.iter_mut().for_each(|o| *o = T::ZERO);
    }
}

/// `x += v` into a running sum with compensation `c` (Kahan: `x − c` is the sum to about twice
/// the scalar's precision) when [`Real::COMPENSATED`]; a plain `x += v` otherwise.
#[inline]
pub(crate) fn add1<T: Real>(x: &mut T, c: &mut T, v: T) {
    if T::COMPENSATED {
        let y = v - *c;
        let t = *x + y;
        *c = (t - *x) - y;
        *x = t;
    } else {
        *x += v;
    }
}

/// [`add1`] entry by entry.
#[inline]
pub(crate) fn add_into<T: Real>(x: &mut [T], c: &mut [T], v: &[T]) {
    for ((xi, ci), vi) in x.iter_mut().zip(c.iter_mut()).zip(v) {
        add1(xi, ci, *vi);
    }
}
