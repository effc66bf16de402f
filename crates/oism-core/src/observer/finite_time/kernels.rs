//! The large-n̄ step's kernels in explicit 4-lane SIMD (AVX2; plain multiplies and adds, never
//! fused): each lane runs the same operations in the same order as the scalar product it
//! replaces, so the numbers are those of the scalar kernels bit for bit (LLVM left those
//! scalar: the window rows at 3 instructions a multiply-add, the 4×4 blocks at 5).
use super::ZohScratch;
use alloc::vec::Vec;
use core::arch::x86_64::__m256d;
use pulp::{f64x4, x86::V3, Simd};

/// The exact update `x += dt ψ(Ã dt)(Ã x + w)` for plants of 4 states and one input: the
/// Horner steps of [`super::zoh_advance`] with every `Ã` product fused into two passes over
/// the states (A block by block with `G C (A x)` summed on the way; then `− B (G C A x)` and
/// the Horner update).
#[derive(Debug, Clone)]
pub(super) struct Horner4 {
    simd: V3,
    /// The blocks' columns: block b's column j at `16 b + 4 j`.
    at: Vec<f64>,
    /// G C (n̄, m = 1).
    gc: Vec<f64>,
    /// B (n̄, m = 1).
    b: Vec<f64>,
}

impl Horner4 {
    /// For row-major 4×4 blocks `a` back to back, `G C` and `B` (n̄ each); None without AVX2.
    pub(super) fn new(a: &[f64], gc: &[f64], b: &[f64]) -> Option<Self> {
        let simd = V3::try_new()?;
        let n = gc.len();
        if n < 8 || !n.is_multiple_of(4) || a.len() != 4 * n || b.len() != n {
            return None;
        }
        let mut at = Vec::with_capacity(a.len());
        for blk in a.chunks_exact(16) {
            for j in 0..4 {
                for i in 0..4 {
                    at.push(blk[4 * i + j]);
                }
            }
        }
        Some(Horner4 {
            simd,
            at,
            gc: gc.to_vec(),
            b: b.to_vec(),
        })
    }

    /// `x_k ← e^{Ã dt} x_k + Γ w_k` for K vectors in lockstep (Taylor order q).
    #[inline]
    pub(super) fn advance<const K: usize>(
        &self,
        q: usize,
        dt: f64,
        xs: [&mut [f64]; K],
        ws: [&[f64]; K],
        sc: [&mut ZohScratch; K],
    ) {
        let s = self.simd;
        s.vectorize(move || self.advance_imp(q, dt, xs, ws, sc))
    }

    #[inline(always)]
    fn advance_imp<const K: usize>(
        &self,
        q: usize,
        dt: f64,
        xs: [&mut [f64]; K],
        ws: [&[f64]; K],
        sc: [&mut ZohScratch; K],
    ) {
        let s = self.simd;
        let nb = self.gc.len() / 4;
        let ops = Ops {
            at: &V3::as_simd_f64s(&self.at).0[..4 * nb],
            gc: &V3::as_simd_f64s(&self.gc).0[..nb],
            b: &V3::as_simd_f64s(&self.b).0[..nb],
        };
        let mut it = xs.into_iter().zip(ws).zip(sc);
        let mut vs: [Vecs; K] = core::array::from_fn(|_| {
            let ((x, w), z) = it.next().expect("K vectors");
            Vecs {
                x: &mut V3::as_mut_simd_f64s(x).0[..nb],
                w: &V3::as_simd_f64s(w).0[..nb],
                v: &mut V3::as_mut_simd_f64s(&mut z.v).0[..nb],
                p: &mut V3::as_mut_simd_f64s(&mut z.prod).0[..nb],
            }
        });
        let c = |j: usize| s.splat_f64s(dt / (j + 1) as f64);
        let dtv = s.splat_f64s(dt);
        // Ã x; then v = Ã x + w and Ã v; then acc_j = v + dt/(j+1) Ã acc_{j+1} (acc_{q+1} = v)
        // and Ã acc_j for j = q..2; x += dt acc_1. Each pass forms its input from the previous
        // pass's product on the way.
        let mut ms = ops.pass::<K, INPUT_X>(s, [0.0; K], dtv, &mut vs);
        if q == 0 {
            return ops.finish::<K, true>(s, ms, dtv, dtv, &mut vs);
        }
        ms = ops.pass::<K, INPUT_V>(s, ms, dtv, &mut vs);
        for j in (2..=q).rev() {
            ms = ops.pass::<K, INPUT_ACC>(s, ms, c(j), &mut vs);
        }
        ops.finish::<K, false>(s, ms, c(1), dtv, &mut vs)
    }
}

/// The vectors of one exact update, in blocks of 4 states.
struct Vecs<'a> {
    x: &'a mut [f64x4],
    w: &'a [f64x4],
    v: &'a mut [f64x4],
    /// The last pass's product `A u` (before `− B G C A u`).
    p: &'a mut [f64x4],
}

/// The update's operators in blocks of 4 states.
struct Ops<'a> {
    at: &'a [f64x4],
    gc: &'a [f64x4],
    b: &'a [f64x4],
}

/// The input of a pass: x itself, `v = Ã x + w`, or `acc = v + c Ã u` (u: the last input).
const INPUT_X: u8 = 0;
const INPUT_V: u8 = 1;
const INPUT_ACC: u8 = 2;

impl Ops<'_> {
    /// The last pass's `Ã u = p + (−1 · (0 + b m))` for block `bi` (`m = G C p`): what the
    /// one-column product `out += −1 · B m` adds to a row.
    #[inline(always)]
    fn a_tilde(&self, s: V3, p: f64x4, bi: usize, m: f64x4) -> f64x4 {
        let (zero, minus) = (s.splat_f64s(0.0), s.splat_f64s(-1.0));
        let bm = s.mul_f64s(
            minus,
            s.add_f64s(zero, s.mul_f64s(self.b[..self.gc.len()][bi], m)),
        );
        s.add_f64s(p, bm)
    }

    /// One pass: the input block by block (from the last product for V and ACC), its product
    /// `p = A u` (lane i of block b: `((0 + a_i0 u_0) + a_i1 u_1) + …`, the fixed-size block
    /// product) and `G C p` as the row dot product sums it (four partial sums, one per lane,
    /// over the blocks; then `(s0 + s2) + (s1 + s3)`), returned.
    #[inline(always)]
    fn pass<const K: usize, const INPUT: u8>(
        &self,
        s: V3,
        ms: [f64; K],
        c: f64x4,
        vs: &mut [Vecs; K],
    ) -> [f64; K] {
        let zero = s.splat_f64s(0.0);
        let ms = ms.map(|m| s.splat_f64s(m));
        let mut acc = [zero; K];
        let nb = self.gc.len();
        let (at, gc) = (&self.at[..4 * nb], &self.gc[..nb]);
        // The slices as locals of length nb (no bounds checks in the loop).
        let mut loc = vs.each_mut().map(|z| {
            let z: &mut Vecs = z;
            (&z.x[..nb], &z.w[..nb], &mut z.v[..nb], &mut z.p[..nb])
        });
        for bi in 0..nb {
            let col = &at[4 * bi..4 * bi + 4];
            for ((x, w, v, p), (a, m)) in loc.iter_mut().zip(acc.iter_mut().zip(ms)) {
                let u = match INPUT {
                    INPUT_X => x[bi],
                    INPUT_V => {
                        v[bi] = s.add_f64s(self.a_tilde(s, p[bi], bi, m), w[bi]);
                        v[bi]
                    }
                    _ => s.add_f64s(v[bi], s.mul_f64s(c, self.a_tilde(s, p[bi], bi, m))),
                };
                let mut y = s.add_f64s(zero, s.mul_f64s(col[0], s.splat_f64s(u.0)));
                y = s.add_f64s(y, s.mul_f64s(col[1], s.splat_f64s(u.1)));
                y = s.add_f64s(y, s.mul_f64s(col[2], s.splat_f64s(u.2)));
                y = s.add_f64s(y, s.mul_f64s(col[3], s.splat_f64s(u.3)));
                p[bi] = y;
                *a = s.add_f64s(*a, s.mul_f64s(gc[bi], y));
            }
        }
        acc.map(|a| (a.0 + a.2) + (a.1 + a.3))
    }

    /// `x += dt acc` with `acc = v + c Ã u` (or, for Taylor order 0, `acc = v = Ã x + w`).
    #[inline(always)]
    fn finish<const K: usize, const ORDER0: bool>(
        &self,
        s: V3,
        ms: [f64; K],
        c: f64x4,
        dt: f64x4,
        vs: &mut [Vecs; K],
    ) {
        for (z, m) in vs.iter_mut().zip(ms) {
            let m = s.splat_f64s(m);
            for bi in 0..self.gc.len() {
                let t = self.a_tilde(s, z.p[bi], bi, m);
                let acc = if ORDER0 {
                    s.add_f64s(t, z.w[bi])
                } else {
                    s.add_f64s(z.v[bi], s.mul_f64s(c, t))
                };
                z.x[bi] = s.add_f64s(z.x[bi], s.mul_f64s(dt, acc));
            }
        }
    }
}

/// `out += alpha · M x` for a row-major M of `x.len() ≥ 8` columns: each row the row dot
/// product of `num::mat_vec_acc_wide` (four partial sums, one per lane, over the chunks of 4;
/// `(s0 + s2) + (s1 + s3)`, then the tail in order), two rows at a time.
#[inline]
pub(super) fn rows_acc(s: V3, alpha: f64, m: &[f64], x: &[f64], out: &mut [f64]) {
    s.vectorize(move || rows_acc_imp(s, alpha, m, x, out))
}

#[inline(always)]
fn rows_acc_imp(s: V3, alpha: f64, m: &[f64], x: &[f64], out: &mut [f64]) {
    let c = x.len();
    debug_assert!(c >= 8 && m.len() == c * out.len());
    let (xh, xt) = V3::as_simd_f64s(x);
    let zero = s.splat_f64s(0.0);
    let finish = |a: f64x4, row: &[f64]| {
        let mut r = (a.0 + a.2) + (a.1 + a.3);
        for (v, xi) in row[c - xt.len()..].iter().zip(xt) {
            r += v * xi;
        }
        alpha * r
    };
    let mut pairs = out.chunks_exact_mut(2);
    let mut rows = m.chunks_exact(2 * c);
    for (o, rr) in (&mut pairs).zip(&mut rows) {
        let (r0, r1) = rr.split_at(c);
        let (h0, h1) = (V3::as_simd_f64s(r0).0, V3::as_simd_f64s(r1).0);
        let (mut a0, mut a1) = (zero, zero);
        for ((v0, v1), xv) in h0.iter().zip(h1).zip(xh) {
            a0 = s.add_f64s(a0, s.mul_f64s(*v0, *xv));
            a1 = s.add_f64s(a1, s.mul_f64s(*v1, *xv));
        }
        o[0] += finish(a0, r0);
        o[1] += finish(a1, r1);
    }
    for (o, row) in pairs
        .into_remainder()
        .iter_mut()
        .zip(rows.remainder().chunks_exact(c))
    {
        let h = V3::as_simd_f64s(row).0;
        let mut a = zero;
        for (v, xv) in h.iter().zip(xh) {
            a = s.add_f64s(a, s.mul_f64s(*v, *xv));
        }
        *o += finish(a, row);
    }
}

/// `C x` for plants of 2 outputs and 4 states, two plants a vector: lanes (plant b's rows
/// 0, 1, plant b + 1's rows 0, 1), each `((0 + c_i0 x_0) + c_i1 x_1) + …` as the fixed-size
/// block product.
#[derive(Debug, Clone)]
pub(super) struct C24 {
    simd: V3,
    /// Per pair of plants, column j: `(C_b[0][j], C_b[1][j], C_{b+1}[0][j], C_{b+1}[1][j])`.
    cols: Vec<f64>,
    /// The last plant's C row-major when the count is odd.
    tail: Vec<f64>,
}

impl C24 {
    /// For row-major 2×4 blocks back to back; None without AVX2.
    pub(super) fn new(c: &[f64]) -> Option<Self> {
        let simd = V3::try_new()?;
        let pairs = c.chunks_exact(16);
        let tail = pairs.remainder().to_vec();
        let mut cols = Vec::with_capacity(c.len());
        for pr in pairs {
            for j in 0..4 {
                cols.extend([pr[j], pr[4 + j], pr[8 + j], pr[12 + j]]);
            }
        }
        Some(C24 { simd, cols, tail })
    }

    /// `out = C x`.
    #[inline]
    pub(super) fn apply(&self, x: &[f64], out: &mut [f64]) {
        let s = self.simd;
        s.vectorize(move || self.apply_imp(x, out))
    }

    #[inline(always)]
    fn apply_imp(&self, x: &[f64], out: &mut [f64]) {
        let s = self.simd;
        let zero = s.splat_f64s(0.0);
        let cols = V3::as_simd_f64s(&self.cols).0;
        let np = cols.len() / 4;
        let (xh, xr) = x.split_at(8 * np);
        let (oh, or) = out.split_at_mut(4 * np);
        let xh = V3::as_simd_f64s(xh).0;
        let oh = V3::as_mut_simd_f64s(oh).0;
        for ((c, xx), o) in cols.chunks_exact(4).zip(xh.chunks_exact(2)).zip(oh) {
            let (x0, x1): (__m256d, __m256d) = (pulp::cast(xx[0]), pulp::cast(xx[1]));
            let lo = s.avx._mm256_permute2f128_pd::<0x20>(x0, x1);
            let hi = s.avx._mm256_permute2f128_pd::<0x31>(x0, x1);
            let xj: [f64x4; 4] = [
                pulp::cast(s.avx._mm256_unpacklo_pd(lo, lo)),
                pulp::cast(s.avx._mm256_unpackhi_pd(lo, lo)),
                pulp::cast(s.avx._mm256_unpacklo_pd(hi, hi)),
                pulp::cast(s.avx._mm256_unpackhi_pd(hi, hi)),
            ];
            let mut y = s.add_f64s(zero, s.mul_f64s(c[0], xj[0]));
            y = s.add_f64s(y, s.mul_f64s(c[1], xj[1]));
            y = s.add_f64s(y, s.mul_f64s(c[2], xj[2]));
            y = s.add_f64s(y, s.mul_f64s(c[3], xj[3]));
            *o = y;
        }
        if !self.tail.is_empty() {
            crate::num::mv_fixed::<2, 4>(&self.tail, xr, or);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{plant, ramp};
    use super::super::{zoh_advance, Blocks, ZohScratch};
    use super::*;
    use crate::num;

    /// The SIMD kernels give the scalar kernels' numbers bit for bit: the exact update of one
    /// vector and of two, the window rows (column counts with and without a tail, odd row
    /// counts) and `C x` (even and odd plant counts).
    #[test]
    fn the_simd_kernels_equal_the_scalar_ones_bit_for_bit() {
        if V3::try_new().is_none() {
            return;
        }
        for plants in [8, 9, 17] {
            let pl = plant(&vec![4; plants]);
            let n = pl.n();
            let bl = Blocks::new(&pl);
            let h = bl.h4.as_ref().expect("4 states, one input");
            for q in [0, 1, 6] {
                let dt = 1e-3;
                let (x0, x1) = (ramp(n, 0.7), ramp(n, 1.3));
                let (w0, w1) = (ramp(n, 0.4), ramp(n, 2.1));
                let (mut want0, mut want1) = (x0.clone(), x1.clone());
                let mut sc = ZohScratch::new(n, 1);
                zoh_advance(&pl, q, dt, &mut want0, &w0, &mut sc);
                zoh_advance(&pl, q, dt, &mut want1, &w1, &mut sc);
                let mut got0 = x0.clone();
                h.advance(q, dt, [&mut got0], [&w0], [&mut ZohScratch::new(n, 1)]);
                assert_eq!(got0, want0, "{plants} plants, q = {q}");
                let (mut got0, mut got1) = (x0.clone(), x1.clone());
                let (mut s0, mut s1) = (ZohScratch::new(n, 1), ZohScratch::new(n, 1));
                h.advance(
                    q,
                    dt,
                    [&mut got0, &mut got1],
                    [&w0, &w1],
                    [&mut s0, &mut s1],
                );
                assert_eq!((got0, got1), (want0, want1), "{plants} plants, q = {q}");
            }
            let c = bl.c24.as_ref().expect("2 outputs, 4 states");
            let x = ramp(n, 0.3);
            let (mut want, mut got) = (vec![0.0; pl.p()], vec![0.0; pl.p()]);
            pl.c_into(&x, &mut want);
            c.apply(&x, &mut got);
            assert_eq!(got, want, "{plants} plants");
        }
        let s = V3::try_new().unwrap();
        for (rows, cols) in [(7, 8), (6, 9), (5, 13), (256, 128), (3, 31)] {
            let m = ramp(rows * cols, 0.37);
            let x = ramp(cols, 1.1);
            let mut want = ramp(rows, 0.5);
            let mut got = want.clone();
            num::mat_vec_acc_wide(1.0, &m, &x, &mut want);
            rows_acc(s, 1.0, &m, &x, &mut got);
            assert_eq!(got, want, "{rows}x{cols}");
        }
    }
}
