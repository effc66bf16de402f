//! The structure-exploiting finite-horizon LQ sweep of the stacked system (docs/method.md §4), for large n̄.
//!
//! The min-max LQ weights `Q = blkdiag(λ_a Q_a)`, `G = blkdiag(λ_a G_a)` and `A = blkdiag(A_a)` are
//! block diagonal, and `S = B R⁻¹ B'` has rank m. In backward time `τ = T − t` the Riccati and
//! shift equations are
//!
//! ```text
//! Π' = Π A + A'Π − W R⁻¹ W' + Q,    W = Π B,        Π(0) = G
//! π' = A'π − W R⁻¹ B'π + Π d,                      π(0) = 0
//! ```
//!
//! whose right-hand side costs `O(n̄²(n_a + m))` with the structure — against `O(n̄³)` for one
//! dense product — and Π is symmetric, so only its plant blocks `(a, b)`, `a ≤ b`, are stored.
//!
//! **Method: Taylor series.** The right-hand side is quadratic, so the Taylor coefficients of the
//! solution about a point follow by recursion, each order costing one structured product:
//!
//! ```text
//! (k+1) Π_{k+1} = Π_k A + A'Π_k − Σ_{i+j=k} W_i R⁻¹ W_j' + δ_{k0} Q,       W_i = Π_i B
//! (k+1) π_{k+1} = A'π_k − Σ_{i+j=k} W_i R⁻¹ B'π_j + Π_k d_0 + Π_{k−1} d_1
//! ```
//!
//! (d is linear over a step, `d = d_0 + d_1 σ`). Each step adds orders until the last two terms
//! are below [`TOL`] relative to the solution (halving the step if that needs more than
//! [`MAX_ORDER`] orders), so P and p are exact to rounding at any step, as with the dense
//! exact-transition method of [`crate::riccati`]. The series is also an exact *dense output*:
//! the gains `K(t) = R⁻¹B'P(t)`, `k(t) = R⁻¹B'p(t)` are polynomials on each step (only these,
//! m×(n̄+1) numbers per order, are kept — never a matrix per step).
//!
//! **The nominal motion** `x' = A x + B u + d`, `u = −(K(t) x + k(t))` is integrated forward by
//! the same Taylor recursion (with the gain polynomials, cost `O(n̄ n_a)` per order), so it is
//! the exact motion of the applied control, sampled at the composite-Boole points of the steps
//! ([`Motion`], as in the dense method). A control that is exact to ε changes a cost by O(ε²)
//! from the optimum, so the certified bracket of [`crate::minmax`] keeps its meaning.
//!
//! **Steps.** The step grid (the quadrature panels) is graded towards t = T, where the Riccati
//! solution moves fastest: its local rate is about `ρ_B + 1/(τ + 1/ρ_T)` with the bulk rate
//! `ρ_B = max_a (|A_a|, |Q_a|, √(|B_a R⁻¹ B_a'|·|Q_a|))` and the terminal rate
//! `ρ_T = max_a |B_a R⁻¹ B_a'|·|G_a|` — all per plant, so the number of steps does not grow with N.
//!
//! **Residual.** The solution is checked a posteriori by its *defect*: at the middle and end of
//! every step, `|P̃' − F(P̃)| / (|P̃A + A'P̃| + |P̃SP̃| + |Q| + |P̃'|)` (and the same for p), with
//! P̃ the truncated series and F the Riccati right-hand side evaluated independently.
use crate::model::MultiPlant;
use crate::riccati::{GridInput, Motion, BOOLE, SUBSTEPS};
use nalgebra::DVector;
use oism_core::num::{row_major, spectral_norm as spectral};
use oism_core::{Error, Result, Table};

/// `(d0, d1, X d0, X d1)`: the known-input products fused into a pass over X.
type DProducts<'a> = Option<(&'a [f64], &'a [f64], &'a mut [f64], &'a mut [f64])>;

/// The inputs of one Taylor order that every block row reads (see [`Structure::order`]).
#[derive(Clone, Copy)]
struct OrderArgs<'a> {
    x: &'a [f64],
    kh: &'a [Vec<f64>],
    wt: &'a [Vec<f64>],
    k: usize,
    scale: f64,
    q_add: Option<&'a [f64]>,
}

/// The n̄ from which one Taylor order runs its block rows in parallel (below, the pool's
/// overhead is comparable with the order's work).
pub const PARALLEL_MIN_N: usize = 64;

/// Relative size of the last two Taylor terms at which a series is truncated.
pub const TOL: f64 = 1e-16;
/// Most Taylor orders per step before the step is halved.
pub const MAX_ORDER: usize = 40;
/// Most halvings of one step.
const MAX_HALVINGS: usize = 20;

/// The λ-independent data of the stacked system, in the layout of the sweep.
#[derive(Clone, Debug)]
pub struct Structure {
    np: usize,
    sizes: Vec<usize>,
    xoff: Vec<usize>,
    /// Offset of block (a, b), a ≤ b, in the packed storage (index a·N + b).
    boff: Vec<usize>,
    len: usize,
    n: usize,
    m: usize,
    /// A_a row-major.
    a: Vec<Vec<f64>>,
    /// B' row-major (m×n̄).
    bt: Vec<f64>,
    /// R⁻¹ row-major (m×m).
    rinv: Vec<f64>,
    /// Q_a, G_a row-major.
    q: Vec<Vec<f64>>,
    g: Vec<Vec<f64>>,
}

/// Which of `Zero`, `Constant`, `Nodes` the known input is, with its value and slope over a step.
fn d_step(d: &GridInput, i0: usize, i1: usize, h: f64, n: usize) -> (Vec<f64>, Vec<f64>) {
    match d {
        GridInput::Zero => (vec![0.0; n], vec![0.0; n]),
        GridInput::Constant(v) => (v.as_slice().to_vec(), vec![0.0; n]),
        GridInput::Nodes(v) => {
            let d0 = v[i0].as_slice().to_vec();
            let d1 = (0..n).map(|i| (v[i1][i] - v[i0][i]) / h).collect();
            (d0, d1)
        }
    }
}

/// Binomial coefficients up to `MAX_ORDER + 1`.
fn binomials() -> Vec<Vec<f64>> {
    let k = MAX_ORDER + 2;
    let mut c = vec![vec![0.0; k]; k];
    for i in 0..k {
        c[i][0] = 1.0;
        for j in 1..=i {
            c[i][j] = c[i - 1][j - 1] + if j < i { c[i - 1][j] } else { 0.0 };
        }
    }
    c
}

/// The gain polynomials of one step over `t ∈ [t_end − h, t_end]`, in `σ = t_end − t`:
/// `K(σ) = Σ_j σ^j K_j` (m×n̄ row-major each) and `k(σ) = Σ_j σ^j v_j`.
#[derive(Clone, Debug)]
struct Segment {
    t_end: f64,
    h: f64,
    /// Index of the panel it belongs to, and its place in the panel (`sub` of `2^level`).
    panel: usize,
    level: u32,
    sub: usize,
    order: usize,
    kw: Vec<f64>,
    kv: Vec<f64>,
}

/// A solved sweep: the gain polynomials on every step and the largest relative defect.
#[derive(Clone, Debug)]
pub struct Sweep {
    segs: Vec<Segment>,
    n: usize,
    m: usize,
    /// Max relative defect (NaN when not computed).
    pub residual: f64,
    /// Taylor orders used, summed over the steps (a cost measure).
    pub orders: usize,
    /// The column ranges of K where it may be nonzero (the weighted plants'), increasing.
    cols: Vec<(usize, usize)>,
}

/// Work space of one sweep.
struct Work {
    cur: Vec<f64>,
    nxt: Vec<f64>,
    /// Value at the step end (and the defect accumulators).
    s_end: Vec<f64>,
    d_end: Vec<f64>,
    s_mid: Vec<f64>,
    d_mid: Vec<f64>,
    /// `W_k' = (Π_k B)'` and `K_k = R⁻¹ W_k'` (m×n̄ row-major each), k = 0..=order.
    w: Vec<Vec<f64>>,
    wh: Vec<Vec<f64>>,
    /// Π_k d_0, Π_k d_1.
    pd0: Vec<Vec<f64>>,
    pd1: Vec<Vec<f64>>,
    /// π_k and v_k = R⁻¹B'π_k.
    pi: Vec<Vec<f64>>,
    v: Vec<Vec<f64>>,
}

impl Structure {
    /// The layout and blocks of a system.
    pub fn new(sys: &MultiPlant) -> Self {
        let np = sys.n_plants();
        let sizes: Vec<usize> = sys.plants.iter().map(|p| p.n()).collect();
        let xoff = sys.x_offsets.clone();
        let mut boff = vec![usize::MAX; np * np];
        let mut len = 0;
        for a in 0..np {
            for b in a..np {
                boff[a * np + b] = len;
                len += sizes[a] * sizes[b];
            }
        }
        let rinv = sys.r.clone().cholesky().expect("R is PD").inverse();
        Structure {
            np,
            xoff,
            boff,
            len,
            n: sys.n(),
            m: sys.m(),
            a: sys.plants.iter().map(|p| row_major(&p.a)).collect(),
            bt: row_major(&sys.b.transpose()),
            rinv: row_major(&rinv),
            q: sys.plants.iter().map(|p| row_major(&p.q)).collect(),
            g: sys.plants.iter().map(|p| row_major(&p.g)).collect(),
            sizes,
        }
    }

    /// Numbers stored for one symmetric n̄×n̄ matrix (`Σ_{a≤b} n_a n_b`).
    pub fn packed_len(&self) -> usize {
        self.len
    }

    /// The bulk and terminal rates `(ρ_B, ρ_T)` of the module documentation.
    pub fn rates(sys: &MultiPlant) -> (f64, f64) {
        let rinv = sys.r.clone().cholesky().expect("R is PD").inverse();
        let (mut rb, mut rt) = (0.0f64, 0.0f64);
        for p in &sys.plants {
            let s = spectral(&(&p.b * &rinv * p.b.transpose()));
            let q = spectral(&p.q);
            rb = rb.max(p.a.norm()).max(p.q.norm()).max((s * q).sqrt());
            rt = rt.max(s * spectral(&p.g));
        }
        (rb, rt)
    }

    /// Panel boundaries `0 = t_0 < … < t_M = T`, graded towards T for the local rate
    /// `ρ_B + 1/(τ + 1/ρ_T)`: equal steps of `c` in `ξ(τ) = ρ_B τ + ln(1 + ρ_T τ)`, at least `min`.
    pub fn graded_panels(sys: &MultiPlant, horizon: f64, c: f64, min: usize) -> Vec<f64> {
        let (rb, rt) = Self::rates(sys);
        let rb = rb.max(1e-3);
        let xi = |tau: f64| rb * tau + (rt * tau).ln_1p();
        let total = xi(horizon);
        let count = ((total / c).ceil() as usize).clamp(min, 100_000);
        let mut taus = vec![0.0; count + 1];
        for (i, tau) in taus.iter_mut().enumerate().skip(1) {
            let target = total * i as f64 / count as f64;
            let (mut lo, mut hi) = (0.0, horizon);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if xi(mid) < target {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            *tau = 0.5 * (lo + hi);
        }
        taus[count] = horizon;
        let mut t: Vec<f64> = taus.iter().rev().map(|tau| horizon - tau).collect();
        t[0] = 0.0;
        t
    }

    /// Uniform panel boundaries.
    pub fn uniform_panels(horizon: f64, count: usize) -> Vec<f64> {
        (0..=count)
            .map(|i| horizon * i as f64 / count as f64)
            .collect()
    }

    fn work(&self) -> Work {
        Work {
            cur: vec![0.0; self.len],
            nxt: vec![0.0; self.len],
            s_end: vec![0.0; self.len],
            d_end: vec![0.0; self.len],
            s_mid: vec![0.0; self.len],
            d_mid: vec![0.0; self.len],
            w: vec![vec![0.0; self.n * self.m]; MAX_ORDER + 2],
            wh: vec![vec![0.0; self.n * self.m]; MAX_ORDER + 2],
            pd0: vec![vec![0.0; self.n]; MAX_ORDER + 2],
            pd1: vec![vec![0.0; self.n]; MAX_ORDER + 2],
            pi: vec![vec![0.0; self.n]; MAX_ORDER + 2],
            v: vec![vec![0.0; self.m]; MAX_ORDER + 2],
        }
    }

    /// `w = (X B)'` (m×n̄), `pd0 = X d0`, `pd1 = X d1` for a packed symmetric X; returns
    /// max |X_ij|.
    fn products(&self, x: &[f64], w: &mut [f64], mut pd: DProducts<'_>) -> f64 {
        w.iter_mut().for_each(|v| *v = 0.0);
        if let Some((_, _, p0, p1)) = pd.as_mut() {
            p0.iter_mut().for_each(|v| *v = 0.0);
            p1.iter_mut().for_each(|v| *v = 0.0);
        }
        let mut amax = 0.0f64;
        for a in 0..self.np {
            for b in a..self.np {
                let o = self.boff[a * self.np + b];
                let blk = &x[o..o + self.sizes[a] * self.sizes[b]];
                amax = blk.iter().fold(amax, |m, v| m.max(v.abs()));
                self.block_products(
                    a,
                    b,
                    blk,
                    w,
                    pd.as_mut()
                        .map(|(d0, d1, p0, p1)| (*d0, *d1, &mut **p0, &mut **p1)),
                );
            }
        }
        amax
    }

    /// The contributions of block (a, b) of a symmetric X to `(X B)'` (and `X d0`, `X d1`).
    #[inline]
    fn block_products(&self, a: usize, b: usize, blk: &[f64], w: &mut [f64], pd: DProducts<'_>) {
        let (na, nb, ra, rb, n) = (
            self.sizes[a],
            self.sizes[b],
            self.xoff[a],
            self.xoff[b],
            self.n,
        );
        for l in 0..self.m {
            let bt = &self.bt[l * n..(l + 1) * n];
            let wl = &mut w[l * n..(l + 1) * n];
            mat_vec_acc::<0>(blk, na, nb, &bt[rb..rb + nb], &mut wl[ra..ra + na]);
            if a != b {
                mat_t_vec_acc(blk, na, nb, &bt[ra..ra + na], &mut wl[rb..rb + nb]);
            }
        }
        if let Some((d0, d1, p0, p1)) = pd {
            mat_vec_acc::<0>(blk, na, nb, &d0[rb..rb + nb], &mut p0[ra..ra + na]);
            mat_vec_acc::<0>(blk, na, nb, &d1[rb..rb + nb], &mut p1[ra..ra + na]);
            if a != b {
                mat_t_vec_acc(blk, na, nb, &d0[ra..ra + na], &mut p0[rb..rb + nb]);
                mat_t_vec_acc(blk, na, nb, &d1[ra..ra + na], &mut p1[rb..rb + nb]);
            }
        }
    }

    /// `K = R⁻¹ W'` for `w = W'` (m×n̄ each).
    fn times_rinv(&self, w: &[f64], out: &mut [f64]) {
        let (n, m) = (self.n, self.m);
        for l in 0..m {
            let o = &mut out[l * n..(l + 1) * n];
            o.iter_mut().for_each(|v| *v = 0.0);
            for c in 0..m {
                let f = self.rinv[l * m + c];
                for (ov, wv) in o.iter_mut().zip(&w[c * n..(c + 1) * n]) {
                    *ov += f * wv;
                }
            }
        }
    }

    /// `R⁻¹ B' y` (m).
    fn rinv_bt(&self, y: &[f64], out: &mut [f64]) {
        let (n, m) = (self.n, self.m);
        let bty: Vec<f64> = (0..m)
            .map(|l| dot(&self.bt[l * n..(l + 1) * n], y))
            .collect();
        for l in 0..m {
            out[l] = (0..m).map(|c| self.rinv[l * m + c] * bty[c]).sum();
        }
    }

    /// One Taylor order: `nxt = scale·(X A + A'X − Σ_{i=0}^{k} Ŵ_i W_{k−i}' + add)` blockwise
    /// (`kh[i] = Ŵ_i' = K_i`, `wt[i] = W_i'`, m×n̄ each), where `add` is `blkdiag(λ_a Q_a)` when
    /// given; fused with `w_next = (nxt B)'` (and its d products) and the accumulations
    /// `acc_i += coef_i · nxt`. Returns max |nxt_ij|.
    ///
    /// One recursion ([`Self::order_rows`]) for every layout: compiled for a common plant size
    /// `K` (unrolled, wider vectors for the K-wide rows) when all plants have one of the sizes
    /// below, for any sizes otherwise (`K = 0`).
    #[allow(clippy::too_many_arguments)]
    fn order(
        &self,
        x: &[f64],
        nxt: &mut [f64],
        kh: &[Vec<f64>],
        wt: &[Vec<f64>],
        k: usize,
        scale: f64,
        q_add: Option<&[f64]>,
        w_next: &mut [f64],
        pd: DProducts<'_>,
        accs: &mut [(f64, &mut [f64])],
    ) -> f64 {
        let op = OrderArgs {
            x,
            kh,
            wt,
            k,
            scale,
            q_add,
        };
        macro_rules! fixed {
            ($($kk:literal),*) => {
                match self.uniform_size() {
                    $( Some($kk) => self.order_split::<$kk>(&op, nxt, w_next, pd, accs), )*
                    _ => self.order_split::<0>(&op, nxt, w_next, pd, accs),
                }
            };
        }
        fixed!(1, 2, 3, 4, 5, 6, 8)
    }

    /// [`Self::order_rows`] over all block rows: serial for small systems (and for plants of
    /// unequal sizes, `K = 0`); from [`PARALLEL_MIN_N`] on, the rows in chunks of about equal
    /// work on rayon's pool, each chunk with its own partial `w_next` and d products, summed in
    /// chunk order afterwards (so the result does not depend on the scheduling).
    fn order_split<const K: usize>(
        &self,
        op: &OrderArgs<'_>,
        nxt: &mut [f64],
        w_next: &mut [f64],
        mut pd: DProducts<'_>,
        accs: &mut [(f64, &mut [f64])],
    ) -> f64 {
        let np = self.np;
        let threads = rayon::current_num_threads();
        let zero = |w: &mut [f64], pd: &mut DProducts<'_>| {
            w.iter_mut().for_each(|v| *v = 0.0);
            if let Some((_, _, p0, p1)) = pd.as_mut() {
                p0.iter_mut().for_each(|v| *v = 0.0);
                p1.iter_mut().for_each(|v| *v = 0.0);
            }
        };
        if K == 0 || self.n < PARALLEL_MIN_N || threads < 2 {
            zero(w_next, &mut pd);
            return self.order_rows::<K>((0, np), 0, op, nxt, w_next, pd, accs);
        }
        // Row a holds np − a blocks: cut where the running count passes each chunk's share.
        let chunks = (2 * threads).min(np);
        let total = np * (np + 1) / 2;
        let mut cuts = vec![0usize];
        let mut run = 0;
        for a in 0..np {
            run += np - a;
            if run * chunks >= total * cuts.len() && a + 1 < np {
                cuts.push(a + 1);
            }
        }
        cuts.push(np);
        cuts.dedup();
        // Disjoint pieces of nxt and of every accumulator, one per chunk.
        let starts: Vec<usize> = cuts[..cuts.len() - 1]
            .iter()
            .map(|&a| self.boff[a * np + a])
            .collect();
        let mut nxt_parts = Vec::with_capacity(starts.len());
        let mut rest = &mut nxt[..];
        let mut acc_parts: Vec<Vec<(f64, &mut [f64])>> = (0..starts.len())
            .map(|_| Vec::with_capacity(accs.len()))
            .collect();
        for i in 0..starts.len() {
            let end = starts.get(i + 1).copied().unwrap_or(self.len);
            let (head, tail) = rest.split_at_mut(end - starts[i]);
            nxt_parts.push(head);
            rest = tail;
        }
        for (coef, acc) in accs.iter_mut() {
            let mut rest = &mut acc[..];
            for (i, part) in acc_parts.iter_mut().enumerate() {
                let end = starts.get(i + 1).copied().unwrap_or(self.len);
                let (head, tail) = rest.split_at_mut(end - starts[i]);
                part.push((*coef, head));
                rest = tail;
            }
        }
        let (n, m) = (self.n, self.m);
        let has_d = pd.is_some();
        let d = pd.as_ref().map(|(d0, d1, _, _)| (*d0, *d1));
        use rayon::prelude::*;
        // Per chunk: max |nxt|, its partial W B and its two partial d products.
        type Partial = (f64, Vec<f64>, Vec<f64>, Vec<f64>);
        let results: Vec<Partial> = nxt_parts
            .into_par_iter()
            .zip(acc_parts.into_par_iter())
            .enumerate()
            .map(|(i, (nxt_i, mut acc_i))| {
                let mut w = vec![0.0; n * m];
                let (mut p0, mut p1) = if has_d {
                    (vec![0.0; n], vec![0.0; n])
                } else {
                    (vec![], vec![])
                };
                let pdi = d.map(|(d0, d1)| (d0, d1, &mut p0[..], &mut p1[..]));
                let amax = self.order_rows::<K>(
                    (cuts[i], cuts[i + 1]),
                    starts[i],
                    op,
                    nxt_i,
                    &mut w,
                    pdi,
                    &mut acc_i,
                );
                (amax, w, p0, p1)
            })
            .collect();
        zero(w_next, &mut pd);
        let mut amax = 0.0f64;
        for (a, w, q0, q1) in results {
            amax = amax.max(a);
            w_next.iter_mut().zip(&w).for_each(|(o, v)| *o += v);
            if let Some((_, _, p0, p1)) = pd.as_mut() {
                p0.iter_mut().zip(&q0).for_each(|(o, v)| *o += v);
                p1.iter_mut().zip(&q1).for_each(|(o, v)| *o += v);
            }
        }
        amax
    }

    /// The common plant size, if all plants have the same.
    fn uniform_size(&self) -> Option<usize> {
        let k = self.sizes[0];
        self.sizes.iter().all(|&s| s == k).then_some(k)
    }

    /// The block rows `rows` of [`Self::order`] (`nxt`, `accs` start at packed offset `base`;
    /// `w_next` and the d products are accumulated into, not cleared), compiled for AVX2 where
    /// the CPU has it (no FMA contraction, so the same rounding).
    #[allow(clippy::too_many_arguments)]
    fn order_rows<const K: usize>(
        &self,
        rows: (usize, usize),
        base: usize,
        op: &OrderArgs<'_>,
        nxt: &mut [f64],
        w_next: &mut [f64],
        pd: DProducts<'_>,
        accs: &mut [(f64, &mut [f64])],
    ) -> f64 {
        // The closure is inlined into pulp's target-feature entry points.
        struct Op<'s, 'a, 'b, 'c, const K: usize> {
            st: &'s Structure,
            rows: (usize, usize),
            base: usize,
            op: &'a OrderArgs<'c>,
            nxt: &'a mut [f64],
            w_next: &'a mut [f64],
            pd: DProducts<'a>,
            accs: &'a mut [(f64, &'b mut [f64])],
        }
        impl<const K: usize> pulp::WithSimd for Op<'_, '_, '_, '_, K> {
            type Output = f64;
            #[inline(always)]
            fn with_simd<S: pulp::Simd>(self, simd: S) -> f64 {
                self.st.order_body::<K, S>(
                    simd,
                    self.rows,
                    self.base,
                    self.op,
                    self.nxt,
                    self.w_next,
                    self.pd,
                    self.accs,
                )
            }
        }
        let op = Op::<K> {
            st: self,
            rows,
            base,
            op,
            nxt,
            w_next,
            pd,
            accs,
        };
        // Rows of 4 are one AVX2 vector (AVX-512's are 8 wide).
        #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
        if K == 4 {
            if let Some(v3) = pulp::x86::V3::try_new() {
                return pulp::Simd::vectorize(v3, op);
            }
        }
        pulp::Arch::new().dispatch(op)
    }

    /// The recursion of [`Self::order`] on the block rows `rows`, for plants all of size `K`
    /// (`K > 0`: the sizes are constants, the block accumulates in registers) or of any sizes
    /// (`K = 0`).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn order_body<const K: usize, S: pulp::Simd>(
        &self,
        simd: S,
        rows: (usize, usize),
        base: usize,
        op: &OrderArgs<'_>,
        nxt: &mut [f64],
        w_next: &mut [f64],
        mut pd: DProducts<'_>,
        accs: &mut [(f64, &mut [f64])],
    ) -> f64 {
        let OrderArgs {
            x,
            kh,
            wt,
            k,
            scale,
            q_add,
        } = *op;
        let (np, n, m) = (self.np, self.n, self.m);
        let size = |a: usize| if K > 0 { K } else { self.sizes[a] };
        let off = |a: usize| if K > 0 { a * K } else { self.xoff[a] };
        // The block being formed: on the stack for a fixed size, in place otherwise.
        let mut local = [0.0f64; 64];
        let mut amax = 0.0f64;
        for a in rows.0..rows.1 {
            let (na, ra) = (size(a), off(a));
            for b in a..np {
                let (nb, rb) = (size(b), off(b));
                let o = self.boff[a * np + b];
                let len = na * nb;
                let out = &mut nxt[o - base..o - base + len];
                {
                    let acc: &mut [f64] = if K > 0 { &mut local[..K * K] } else { out };
                    block_lin(&x[o..o + len], &self.a[a], &self.a[b], na, nb, acc);
                    if K > 0 && K == S::F64_LANES {
                        // A row is one vector: the same products and differences, entry by
                        // entry, as `rank1_sub`.
                        use pulp::bytemuck::{bytes_of, cast_slice, cast_slice_mut};
                        let load = |v: &[f64]| -> S::f64s {
                            pulp::bytemuck::pod_read_unaligned(cast_slice(&v[..K]))
                        };
                        let mut rws = [simd.splat_f64s(0.0); K];
                        for (r, row) in rws.iter_mut().enumerate() {
                            *row = load(&acc[r * K..]);
                        }
                        for i in 0..=k {
                            for l in 0..m {
                                let u = &kh[i][l * n + ra..l * n + ra + K];
                                let v = load(&wt[k - i][l * n + rb..]);
                                for r in 0..K {
                                    let p = simd.mul_f64s(simd.splat_f64s(u[r]), v);
                                    rws[r] = simd.sub_f64s(rws[r], p);
                                }
                            }
                        }
                        for (r, row) in rws.iter().enumerate() {
                            cast_slice_mut::<f64, u8>(&mut acc[r * K..(r + 1) * K])
                                .copy_from_slice(bytes_of(row));
                        }
                    } else {
                        for i in 0..=k {
                            for l in 0..m {
                                let u = &kh[i][l * n + ra..l * n + ra + na];
                                let v = &wt[k - i][l * n + rb..l * n + rb + nb];
                                rank1_sub(acc, u, v);
                            }
                        }
                    }
                    if a == b {
                        if let Some(lam) = q_add {
                            for (e, q) in acc.iter_mut().zip(&self.q[a][..len]) {
                                *e += lam[a] * q;
                            }
                        }
                        // Keep the diagonal blocks exactly symmetric.
                        for i in 0..na {
                            for j in i + 1..na {
                                let v = 0.5 * (acc[i * na + j] + acc[j * na + i]);
                                acc[i * na + j] = v;
                                acc[j * na + i] = v;
                            }
                        }
                    }
                    // Four running maxima, not one chain of len dependent ones: the same max
                    // (exact in any order; f64::max skips NaN in any order too).
                    let mut mx = [0.0f64; 4];
                    for (i, e) in acc.iter_mut().enumerate() {
                        *e *= scale;
                        mx[i % 4] = mx[i % 4].max(e.abs());
                    }
                    amax = amax.max(mx[0].max(mx[1]).max(mx[2].max(mx[3])));
                }
                let blk: &[f64] = if K > 0 {
                    nxt[o - base..o - base + len].copy_from_slice(&local[..K * K]);
                    &local[..K * K]
                } else {
                    &nxt[o - base..o - base + len]
                };
                for (coef, accv) in accs.iter_mut() {
                    for (av, ov) in accv[o - base..o - base + len].iter_mut().zip(blk) {
                        *av += *coef * ov;
                    }
                }
                for l in 0..m {
                    let bt = &self.bt[l * n..(l + 1) * n];
                    let wl = &mut w_next[l * n..(l + 1) * n];
                    mat_vec_acc::<K>(blk, na, nb, &bt[rb..rb + nb], &mut wl[ra..ra + na]);
                    if a != b {
                        mat_t_vec_acc(blk, na, nb, &bt[ra..ra + na], &mut wl[rb..rb + nb]);
                    }
                }
                if let Some((d0, d1, p0, p1)) = pd.as_mut() {
                    for (dv, pv) in [(&d0[..], &mut p0[..]), (&d1[..], &mut p1[..])] {
                        mat_vec_acc::<K>(blk, na, nb, &dv[rb..rb + nb], &mut pv[ra..ra + na]);
                        if a != b {
                            mat_t_vec_acc(blk, na, nb, &dv[ra..ra + na], &mut pv[rb..rb + nb]);
                        }
                    }
                }
            }
        }
        amax
    }

    /// The right-hand side `F(X) = X A + A'X − W R⁻¹ W' + Q` at a packed X, with the Frobenius
    /// norms of its linear and quadratic parts (for the defect's scale).
    fn rhs(&self, lam: &[f64], x: &[f64], out: &mut [f64]) -> (f64, f64, f64) {
        let (n, m) = (self.n, self.m);
        let mut w = vec![0.0; n * m];
        self.products(x, &mut w, None);
        let mut wh = vec![0.0; n * m];
        self.times_rinv(&w, &mut wh);
        let (mut lin2, mut quad2, mut q2) = (0.0, 0.0, 0.0);
        let np = self.np;
        for a in 0..np {
            let (na, ra) = (self.sizes[a], self.xoff[a]);
            for b in a..np {
                let (nb, rb) = (self.sizes[b], self.xoff[b]);
                let o = self.boff[a * np + b];
                let p = &x[o..o + na * nb];
                let wt = if a == b { 1.0 } else { 2.0 };
                for i in 0..na {
                    for j in 0..nb {
                        let mut s = 0.0;
                        for l in 0..nb {
                            s += p[i * nb + l] * self.a[b][l * nb + j];
                        }
                        for l in 0..na {
                            s += self.a[a][l * na + i] * p[l * nb + j];
                        }
                        let mut qd = 0.0;
                        for l in 0..m {
                            qd += wh[l * n + ra + i] * w[l * n + rb + j];
                        }
                        let qv = if a == b {
                            lam[a] * self.q[a][i * nb + j]
                        } else {
                            0.0
                        };
                        out[o + i * nb + j] = s - qd + qv;
                        lin2 += wt * s * s;
                        quad2 += wt * qd * qd;
                        q2 += wt * qv * qv;
                    }
                }
            }
        }
        (lin2.sqrt(), quad2.sqrt(), q2.sqrt())
    }

    /// Frobenius norm of a packed symmetric matrix.
    fn frob(&self, x: &[f64]) -> f64 {
        let mut s = 0.0;
        for a in 0..self.np {
            for b in a..self.np {
                let o = self.boff[a * self.np + b];
                let wt = if a == b { 1.0 } else { 2.0 };
                s += wt
                    * x[o..o + self.sizes[a] * self.sizes[b]]
                        .iter()
                        .map(|v| v * v)
                        .sum::<f64>();
            }
        }
        s.sqrt()
    }

    /// `A'y` blockwise.
    fn at_times(&self, y: &[f64], out: &mut [f64]) {
        for a in 0..self.np {
            let (na, ra) = (self.sizes[a], self.xoff[a]);
            for i in 0..na {
                let mut s = 0.0;
                for l in 0..na {
                    s += self.a[a][l * na + i] * y[ra + l];
                }
                out[ra + i] = s;
            }
        }
    }

    /// `A y` blockwise.
    fn a_times(&self, y: &[f64], out: &mut [f64]) {
        for a in 0..self.np {
            let (na, ra) = (self.sizes[a], self.xoff[a]);
            for i in 0..na {
                let mut s = 0.0;
                for l in 0..na {
                    s += self.a[a][i * na + l] * y[ra + l];
                }
                out[ra + i] = s;
            }
        }
    }

    /// The backward sweep over the panels `t` (boundaries, increasing) at weights λ, with the
    /// known input `d` at the panel boundaries. `defect`: also compute the residual.
    ///
    /// Plants of zero weight are left out: with `Q` and `G` zero on their rows and columns, and
    /// `A` block diagonal, Π and π are exactly zero there (the subspace of matrices supported on
    /// the weighted blocks is invariant under the Riccati flow), so the sweep of the weighted
    /// plants alone gives the same gains, with zero columns for the others — and its cost goes
    /// with the square of the support, not of N.
    pub fn solve(&self, lam: &[f64], t: &[f64], d: &GridInput, defect: bool) -> Result<Sweep> {
        let keep: Vec<usize> = (0..self.np).filter(|&a| lam[a] != 0.0).collect();
        if !keep.is_empty() && keep.len() < self.np {
            let sub = self.restrict(&keep);
            let lam_s: Vec<f64> = keep.iter().map(|&a| lam[a]).collect();
            let rows = |v: &DVector<f64>| {
                DVector::from_iterator(
                    sub.n,
                    keep.iter().flat_map(|&a| {
                        v.as_slice()[self.xoff[a]..self.xoff[a] + self.sizes[a]]
                            .iter()
                            .cloned()
                    }),
                )
            };
            let d_s = match d {
                GridInput::Zero => GridInput::Zero,
                GridInput::Constant(v) => GridInput::Constant(rows(v)),
                GridInput::Nodes(v) => GridInput::Nodes(v.iter().map(rows).collect()),
            };
            let sw = sub.solve_all(&lam_s, t, &d_s, defect)?;
            return Ok(sw.expand(self, &sub, &keep));
        }
        self.solve_all(lam, t, d, defect)
    }

    /// The structure of the plants `keep` (increasing) alone.
    fn restrict(&self, keep: &[usize]) -> Structure {
        let np = keep.len();
        let sizes: Vec<usize> = keep.iter().map(|&a| self.sizes[a]).collect();
        let mut xoff = Vec::with_capacity(np);
        let mut n = 0;
        for s in &sizes {
            xoff.push(n);
            n += s;
        }
        let mut boff = vec![usize::MAX; np * np];
        let mut len = 0;
        for a in 0..np {
            for b in a..np {
                boff[a * np + b] = len;
                len += sizes[a] * sizes[b];
            }
        }
        let mut bt = Vec::with_capacity(self.m * n);
        for l in 0..self.m {
            for &a in keep {
                let r = l * self.n + self.xoff[a];
                bt.extend_from_slice(&self.bt[r..r + self.sizes[a]]);
            }
        }
        let pick = |v: &[Vec<f64>]| keep.iter().map(|&a| v[a].clone()).collect();
        Structure {
            np,
            sizes,
            xoff,
            boff,
            len,
            n,
            m: self.m,
            a: pick(&self.a),
            bt,
            rinv: self.rinv.clone(),
            q: pick(&self.q),
            g: pick(&self.g),
        }
    }

    /// [`Self::solve`] over every plant.
    fn solve_all(&self, lam: &[f64], t: &[f64], d: &GridInput, defect: bool) -> Result<Sweep> {
        let (n, np) = (self.n, self.np);
        let mut wk = self.work();
        // Π(0) = blkdiag(λ_a G_a).
        let mut p0 = vec![0.0; self.len];
        for a in 0..np {
            let o = self.boff[a * np + a];
            for (e, g) in self.g[a].iter().enumerate() {
                p0[o + e] = lam[a] * g;
            }
        }
        let mut pi0 = vec![0.0; n];
        let has_d = !matches!(d, GridInput::Zero);
        let mut segs = Vec::new();
        let mut residual: f64 = if defect { 0.0 } else { f64::NAN };
        let mut orders = 0;
        for panel in (0..t.len() - 1).rev() {
            crate::interrupt::poll()?;
            let h_panel = t[panel + 1] - t[panel];
            let (dp0, dp1) = d_step(d, panel, panel + 1, h_panel, n);
            // In τ from the panel's end: d(σ) = d(t_end) − slope·σ.
            let d_end: Vec<f64> = (0..n).map(|i| dp0[i] + dp1[i] * h_panel).collect();
            let d_sl: Vec<f64> = dp1.iter().map(|v| -v).collect();
            let mut level = 0u32;
            'retry: loop {
                let parts = 1usize << level;
                let h = h_panel / parts as f64;
                let mut p_try = p0.clone();
                let mut pi_try = pi0.clone();
                let mut new_segs = Vec::with_capacity(parts);
                let mut worst: f64 = 0.0;
                for sub in (0..parts).rev() {
                    let t_end = t[panel] + h * (sub + 1) as f64;
                    // d over this sub-step, from its end (σ = 0).
                    let back = h_panel - h * (sub + 1) as f64;
                    let dd0: Vec<f64> = (0..n).map(|i| d_end[i] + d_sl[i] * back).collect();
                    match self.step(lam, &mut wk, &p_try, &pi_try, &dd0, &d_sl, h, has_d, defect)? {
                        Some((seg_w, seg_v, order, def)) => {
                            orders += order;
                            worst = worst.max(def);
                            p_try.copy_from_slice(&wk.s_end);
                            pi_try.copy_from_slice(&wk.pi[MAX_ORDER + 1]);
                            new_segs.push(Segment {
                                t_end,
                                h,
                                panel,
                                level,
                                sub,
                                order,
                                kw: seg_w,
                                kv: seg_v,
                            });
                        }
                        None => {
                            level += 1;
                            if level as usize > MAX_HALVINGS {
                                return Err(Error::design(format!(
                                    "structured Riccati sweep: the Taylor series does not converge near t = {t_end:.4} (conjugate point?)"
                                )));
                            }
                            continue 'retry;
                        }
                    }
                }
                if !p_try.iter().all(|v| v.is_finite()) || !pi_try.iter().all(|v| v.is_finite()) {
                    return Err(Error::design(format!(
                        "Riccati solution is not finite at t = {:.4}",
                        t[panel]
                    )));
                }
                p0 = p_try;
                pi0 = pi_try;
                residual = residual.max(worst);
                segs.extend(new_segs);
                break;
            }
        }
        segs.reverse(); // increasing t
        Ok(Sweep {
            segs,
            n,
            m: self.m,
            residual,
            orders,
            cols: vec![(0, n)],
        })
    }

    /// One Taylor step of length h from (Π, π) at σ = 0: on success the end values are in
    /// `wk.s_end` and `wk.pi[MAX_ORDER + 1]`, and the gain coefficients, the order and the defect
    /// are returned; `None` if the series needs more than [`MAX_ORDER`] orders.
    #[allow(clippy::too_many_arguments, clippy::type_complexity)]
    fn step(
        &self,
        lam: &[f64],
        wk: &mut Work,
        p: &[f64],
        pi: &[f64],
        d0: &[f64],
        d1: &[f64],
        h: f64,
        has_d: bool,
        defect: bool,
    ) -> Result<Option<(Vec<f64>, Vec<f64>, usize, f64)>> {
        let (n, m) = (self.n, self.m);
        wk.cur.copy_from_slice(p);
        wk.s_end.copy_from_slice(p);
        if defect {
            wk.s_mid.copy_from_slice(p);
            wk.d_end.iter_mut().for_each(|v| *v = 0.0);
            wk.d_mid.iter_mut().for_each(|v| *v = 0.0);
        }
        let amax0 = {
            let (w0, rest) = wk.w.split_at_mut(1);
            let _ = rest;
            let (p0s, p1s) = (&mut wk.pd0[0], &mut wk.pd1[0]);
            self.products(
                &wk.cur,
                &mut w0[0],
                if has_d {
                    Some((d0, d1, p0s, p1s))
                } else {
                    None
                },
            )
        };
        {
            let (w0, wh0) = (&wk.w[0], &mut wk.wh[0]);
            self.times_rinv(w0, wh0);
        }
        wk.pi[0].copy_from_slice(pi);
        {
            let (pi0, v0) = (&wk.pi[0], &mut wk.v[0]);
            self.rinv_bt(pi0, v0);
        }
        let mut pi_end = pi.to_vec();
        let mut pi_mid = pi.to_vec();
        let mut dpi_end = vec![0.0; n];
        let mut dpi_mid = vec![0.0; n];
        let mut scale_p = amax0;
        let mut scale_v = pi.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let mut small = 0;
        let mut order = 0;
        let mut tmp = vec![0.0; n];
        for k in 0..MAX_ORDER {
            let hk1 = h.powi(k as i32 + 1);
            let hmk1 = (0.5 * h).powi(k as i32 + 1);
            let mut accs: Vec<(f64, &mut [f64])> = vec![(hk1, &mut wk.s_end[..])];
            if defect {
                accs.push(((k + 1) as f64 * h.powi(k as i32), &mut wk.d_end[..]));
                accs.push((hmk1, &mut wk.s_mid[..]));
                accs.push(((k + 1) as f64 * (0.5 * h).powi(k as i32), &mut wk.d_mid[..]));
            }
            let (wl, wr) = wk.w.split_at_mut(k + 1);
            let (_, p0r) = wk.pd0.split_at_mut(k + 1);
            let (_, p1r) = wk.pd1.split_at_mut(k + 1);
            let amax = self.order(
                &wk.cur,
                &mut wk.nxt,
                &wk.wh,
                wl,
                k,
                1.0 / (k + 1) as f64,
                if k == 0 { Some(lam) } else { None },
                &mut wr[0],
                if has_d {
                    Some((d0, d1, &mut p0r[0], &mut p1r[0]))
                } else {
                    None
                },
                &mut accs,
            );
            drop(accs);
            std::mem::swap(&mut wk.cur, &mut wk.nxt);
            {
                let (w, wh) = (&wk.w[k + 1], &mut wk.wh[k + 1]);
                self.times_rinv(w, wh);
            }
            // π_{k+1}.
            let mut vmax = 0.0f64;
            if has_d || scale_v > 0.0 {
                self.at_times(&wk.pi[k], &mut tmp);
                for r in 0..n {
                    let mut s = tmp[r] + wk.pd0[k][r];
                    if k >= 1 {
                        s += wk.pd1[k - 1][r];
                    }
                    for i in 0..=k {
                        for l in 0..m {
                            s -= wk.w[i][l * n + r] * wk.v[k - i][l];
                        }
                    }
                    tmp[r] = s / (k + 1) as f64;
                    vmax = vmax.max(tmp[r].abs());
                }
                wk.pi[k + 1].copy_from_slice(&tmp);
                let (pk, vk) = (&wk.pi[k + 1], &mut wk.v[k + 1]);
                self.rinv_bt(pk, vk);
                for r in 0..n {
                    let x = wk.pi[k + 1][r];
                    pi_end[r] += hk1 * x;
                    if defect {
                        pi_mid[r] += hmk1 * x;
                        dpi_end[r] += (k + 1) as f64 * h.powi(k as i32) * x;
                        dpi_mid[r] += (k + 1) as f64 * (0.5 * h).powi(k as i32) * x;
                    }
                }
            } else {
                wk.pi[k + 1].iter_mut().for_each(|v| *v = 0.0);
                wk.v[k + 1].iter_mut().for_each(|v| *v = 0.0);
            }
            if k == 0 {
                scale_p = scale_p.max(amax * h);
                scale_v = scale_v.max(vmax * h);
            }
            let term_p = amax * hk1 / scale_p.max(f64::MIN_POSITIVE);
            let term_v = if scale_v > 0.0 {
                vmax * hk1 / scale_v
            } else {
                0.0
            };
            if !(term_p.is_finite() && term_v.is_finite()) {
                return Ok(None);
            }
            if term_p <= TOL && term_v <= TOL {
                small += 1;
            } else {
                small = 0;
            }
            if small >= 2 {
                order = k + 1;
                break;
            }
        }
        if order == 0 {
            return Ok(None);
        }
        wk.pi[MAX_ORDER + 1].copy_from_slice(&pi_end);
        // Gain coefficients.
        let mut kw = Vec::with_capacity((order + 1) * n * m);
        let mut kv = Vec::with_capacity((order + 1) * m);
        for j in 0..=order {
            kw.extend_from_slice(&wk.wh[j]);
            kv.extend_from_slice(&wk.v[j]);
        }
        let mut def = 0.0f64;
        if defect {
            let mut f = vec![0.0; self.len];
            for (s, dv, sig, pv, dpv) in [
                (&wk.s_mid, &wk.d_mid, 0.5 * h, &pi_mid, &dpi_mid),
                (&wk.s_end, &wk.d_end, h, &pi_end, &dpi_end),
            ] {
                let (lin, quad, qn) = self.rhs(lam, s, &mut f);
                let fnorm = self.frob(&f);
                for (fe, de) in f.iter_mut().zip(dv.iter()) {
                    *fe -= de;
                }
                let scale = lin + quad + qn + fnorm;
                def = def.max(self.frob(&f) / scale.max(f64::MIN_POSITIVE));
                if has_d || pv.iter().any(|v| *v != 0.0) {
                    // dπ/dτ = A'π − W R⁻¹ B'π + Π d.
                    let dsig: Vec<f64> = (0..n).map(|i| d0[i] + d1[i] * sig).collect();
                    let mut w = vec![0.0; n * m];
                    let mut pdv = vec![0.0; n];
                    let mut junk = vec![0.0; n];
                    self.products(s, &mut w, Some((&dsig, &dsig, &mut pdv, &mut junk)));
                    let mut vv = vec![0.0; m];
                    self.rinv_bt(pv, &mut vv);
                    let mut atp = vec![0.0; n];
                    self.at_times(pv, &mut atp);
                    let mut e2 = 0.0;
                    let (mut n1, mut n2, mut n3, mut n4) = (0.0, 0.0, 0.0, 0.0);
                    for r in 0..n {
                        let wv: f64 = (0..m).map(|l| w[l * n + r] * vv[l]).sum();
                        let fr = atp[r] - wv + pdv[r];
                        e2 += (fr - dpv[r]).powi(2);
                        n1 += (atp[r] - wv).powi(2);
                        n2 += pdv[r].powi(2);
                        n3 += fr * fr;
                        n4 += dpv[r].powi(2);
                    }
                    let _ = n4;
                    let scale = n1.sqrt() + n2.sqrt() + n3.sqrt();
                    if scale > 1e-300 {
                        def = def.max(e2.sqrt() / scale);
                    }
                }
            }
        }
        Ok(Some((kw, kv, order, def)))
    }
}

impl Sweep {
    /// The sweep `self` of the plants `keep` of `full` (the structure `sub`) as a sweep of all
    /// plants: the gains of the others are zero.
    fn expand(self, full: &Structure, sub: &Structure, keep: &[usize]) -> Sweep {
        let (n, ns, m) = (full.n, sub.n, full.m);
        let segs = self
            .segs
            .into_iter()
            .map(|s| {
                let mut kw = vec![0.0; (s.order + 1) * n * m];
                for j in 0..=s.order {
                    for l in 0..m {
                        for (i, &a) in keep.iter().enumerate() {
                            let src = (j * m + l) * ns + sub.xoff[i];
                            let dst = (j * m + l) * n + full.xoff[a];
                            kw[dst..dst + full.sizes[a]]
                                .copy_from_slice(&s.kw[src..src + full.sizes[a]]);
                        }
                    }
                }
                Segment { kw, ..s }
            })
            .collect();
        Sweep {
            segs,
            n,
            m,
            residual: self.residual,
            orders: self.orders,
            cols: keep
                .iter()
                .map(|&a| (full.xoff[a], full.xoff[a] + full.sizes[a]))
                .collect(),
        }
    }

    fn seg_at(&self, t: f64) -> &Segment {
        // Segments are in increasing t; the first whose end is ≥ t.
        let i = self.segs.partition_point(|s| s.t_end < t);
        &self.segs[i.min(self.segs.len() - 1)]
    }

    /// `K(t)` (row-major m×n̄ into `kout`) and `k(t)` (m) at any t in [0, T].
    pub fn gain_into(&self, t: f64, kout: &mut [f64], vout: &mut [f64]) {
        let (n, m) = (self.n, self.m);
        let s = self.seg_at(t);
        let sig = (s.t_end - t).clamp(0.0, s.h);
        kout.iter_mut().for_each(|v| *v = 0.0);
        vout.iter_mut().for_each(|v| *v = 0.0);
        for j in (0..=s.order).rev() {
            let wj = &s.kw[j * n * m..(j + 1) * n * m];
            for r in 0..n {
                for l in 0..m {
                    kout[l * n + r] = kout[l * n + r] * sig + wj[l * n + r];
                }
            }
            for l in 0..m {
                vout[l] = vout[l] * sig + s.kv[j * m + l];
            }
        }
    }

    /// `dK/dt` and `dk/dt` at any t in [0, T], from the same step polynomials (in `σ = t_end − t`,
    /// so `d/dt = −d/dσ`).
    pub fn gain_slope_into(&self, t: f64, kout: &mut [f64], vout: &mut [f64]) {
        let (n, m) = (self.n, self.m);
        let s = self.seg_at(t);
        let sig = (s.t_end - t).clamp(0.0, s.h);
        kout.iter_mut().for_each(|v| *v = 0.0);
        vout.iter_mut().for_each(|v| *v = 0.0);
        for j in (1..=s.order).rev() {
            let c = -(j as f64);
            let wj = &s.kw[j * n * m..(j + 1) * n * m];
            for r in 0..n {
                for l in 0..m {
                    kout[l * n + r] = kout[l * n + r] * sig + c * wj[l * n + r];
                }
            }
            for l in 0..m {
                vout[l] = vout[l] * sig + c * s.kv[j * m + l];
            }
        }
    }

    /// The gain schedule on `fine` uniform steps over [0, T] (rows `K` row-major, then `k`),
    /// with its slopes (cubic Hermite in the loop).
    pub fn gain_table(&self, horizon: f64, fine: usize) -> Table {
        let (n, m) = (self.n, self.m);
        let w = m * (n + 1);
        let mut vals = vec![0.0; (fine + 1) * w];
        let mut slopes = vec![0.0; (fine + 1) * w];
        let h = horizon / fine as f64;
        for k in 0..=fine {
            let row = &mut vals[k * w..(k + 1) * w];
            let (kp, vp) = row.split_at_mut(m * n);
            self.gain_into(k as f64 * h, kp, vp);
            let row = &mut slopes[k * w..(k + 1) * w];
            let (kp, vp) = row.split_at_mut(m * n);
            self.gain_slope_into(k as f64 * h, kp, vp);
        }
        Table {
            t0: 0.0,
            h,
            width: w,
            values: vals,
            slopes,
        }
    }

    /// The nominal motion from `x0` under `u = −(K x + k)`, sampled at the composite-Boole
    /// points of the panels `t` (the same panels as the sweep), with `d` at the panel boundaries.
    pub fn motion(
        &self,
        st: &Structure,
        x0: &DVector<f64>,
        t: &[f64],
        d: &GridInput,
    ) -> Result<Motion> {
        let (n, m) = (self.n, self.m);
        let npan = t.len() - 1;
        let npts = SUBSTEPS * npan + 1;
        let mut xs = Vec::with_capacity(npts);
        let mut us = Vec::with_capacity(npts);
        let mut w = vec![0.0; npts];
        let binom = binomials();
        let mut x = x0.as_slice().to_vec();
        let mut seg_i = 0;
        for panel in 0..npan {
            crate::interrupt::poll()?;
            let hp = t[panel + 1] - t[panel];
            for (j, c) in BOOLE.iter().enumerate() {
                w[SUBSTEPS * panel + j] += c * hp;
            }
            let (dp0, dp1) = d_step(d, panel, panel + 1, hp, n);
            // The panel's segments, in increasing t.
            let first = seg_i;
            while seg_i < self.segs.len() && self.segs[seg_i].panel == panel {
                seg_i += 1;
            }
            let parts = seg_i - first;
            let last_panel = panel + 1 == npan;
            for (q, s) in self.segs[first..seg_i].iter().enumerate() {
                debug_assert_eq!(s.sub, q);
                let _ = s.level;
                let t_start = t[panel] + s.h * q as f64;
                // Sample points of the panel inside this segment (local s), quarter j.
                let mut pts: Vec<(usize, f64)> = Vec::new();
                let top = if last_panel { SUBSTEPS } else { SUBSTEPS - 1 };
                for j in 0..=top {
                    let sp = hp * j as f64 / SUBSTEPS as f64;
                    let idx = ((sp / s.h).floor() as usize).min(parts - 1);
                    if idx == q {
                        pts.push((SUBSTEPS * panel + j, sp - s.h * q as f64));
                    }
                }
                // Gain polynomial in s = t − t_start (σ = h − s).
                let kmax = s.order;
                let mut kh = vec![0.0; (kmax + 1) * n * m];
                let mut vh = vec![0.0; (kmax + 1) * m];
                for jj in 0..=kmax {
                    let sign = if jj % 2 == 0 { 1.0 } else { -1.0 };
                    for k in jj..=kmax {
                        let f = sign * binom[k][jj] * s.h.powi((k - jj) as i32);
                        let src = &s.kw[k * n * m..(k + 1) * n * m];
                        let dst = &mut kh[jj * n * m..(jj + 1) * n * m];
                        for l in 0..m {
                            for &(c0, c1) in &self.cols {
                                for e in l * n + c0..l * n + c1 {
                                    dst[e] += f * src[e];
                                }
                            }
                        }
                        for l in 0..m {
                            vh[jj * m + l] += f * s.kv[k * m + l];
                        }
                    }
                }
                let dd0: Vec<f64> = (0..n).map(|i| dp0[i] + dp1[i] * s.h * q as f64).collect();
                let mut samples = vec![];
                let xend = advance(
                    st,
                    &self.cols,
                    &x,
                    &kh,
                    &vh,
                    kmax,
                    &dd0,
                    &dp1,
                    s.h,
                    &pts,
                    &binom,
                    &mut samples,
                    0,
                )?;
                for (idx, xv, uv) in samples {
                    debug_assert_eq!(idx, xs.len());
                    let _ = idx;
                    xs.push(DVector::from_vec(xv));
                    us.push(DVector::from_vec(uv));
                }
                x = xend;
                if !x.iter().all(|v| v.is_finite()) {
                    return Err(Error::design(format!(
                        "nominal motion is not finite at t = {:.4}",
                        t_start + s.h
                    )));
                }
            }
        }
        if xs.len() != npts {
            return Err(Error::design("structured motion: sample count mismatch"));
        }
        Ok(Motion { x: xs, u: us, w })
    }
}

/// Taylor integration of `x' = A x + B u + d`, `u = −(Σ s^i K̂_i' x + k̂(s))`, `d = d0 + d1 s`
/// over [0, h], recording `(index, x, u)` at the local times `pts`. Halves itself if the series
/// needs more than [`MAX_ORDER`] orders. Returns x(h).
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn advance(
    st: &Structure,
    cols: &[(usize, usize)],
    x0: &[f64],
    kh: &[f64],
    vh: &[f64],
    kmax: usize,
    d0: &[f64],
    d1: &[f64],
    h: f64,
    pts: &[(usize, f64)],
    binom: &[Vec<f64>],
    out: &mut Vec<(usize, Vec<f64>, Vec<f64>)>,
    depth: usize,
) -> Result<Vec<f64>> {
    let (n, m) = (st.n, st.m);
    let mut xc: Vec<Vec<f64>> = vec![x0.to_vec()];
    let scale0 = x0.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let mut scale = scale0;
    let mut small = 0;
    let mut ok = false;
    let mut ax = vec![0.0; n];
    let mut uj = vec![0.0; m];
    for j in 0..MAX_ORDER + 20 {
        // u_j = −Σ_i K̂_i' x_{j−i} − k̂_j.
        for l in 0..m {
            uj[l] = if j <= kmax { -vh[j * m + l] } else { 0.0 };
        }
        for i in 0..=j.min(kmax) {
            let ki = &kh[i * n * m..(i + 1) * n * m];
            let xv = &xc[j - i];
            // Only the weighted plants' columns of K are nonzero.
            for &(c0, c1) in cols {
                for r in c0..c1 {
                    for l in 0..m {
                        uj[l] -= ki[l * n + r] * xv[r];
                    }
                }
            }
        }
        st.a_times(&xc[j], &mut ax);
        let mut next = vec![0.0; n];
        let mut amax = 0.0f64;
        for r in 0..n {
            let mut s = ax[r];
            for l in 0..m {
                s += st.bt[l * n + r] * uj[l];
            }
            if j == 0 {
                s += d0[r];
            } else if j == 1 {
                s += d1[r];
            }
            next[r] = s / (j + 1) as f64;
            amax = amax.max(next[r].abs());
        }
        xc.push(next);
        let hj = h.powi(j as i32 + 1);
        if j == 0 {
            scale = scale.max(amax * h);
        }
        let term = if scale > 0.0 { amax * hj / scale } else { 0.0 };
        if !term.is_finite() {
            break;
        }
        if term <= TOL && j + 1 > kmax.min(2) {
            small += 1;
        } else {
            small = 0;
        }
        if small >= 2 {
            ok = true;
            break;
        }
    }
    if !ok {
        if depth >= MAX_HALVINGS {
            return Err(Error::design(
                "structured motion: the Taylor series does not converge",
            ));
        }
        // Halve: the first half as is, the second with the gain polynomial shifted to h/2.
        let hh = 0.5 * h;
        let (p1, p2): (Vec<(usize, f64)>, Vec<(usize, f64)>) =
            pts.iter().partition(|(_, s)| *s < hh);
        let xm = advance(
            st,
            cols,
            x0,
            kh,
            vh,
            kmax,
            d0,
            d1,
            hh,
            &p1,
            binom,
            out,
            depth + 1,
        )?;
        let mut kh2 = vec![0.0; kh.len()];
        let mut vh2 = vec![0.0; vh.len()];
        for jj in 0..=kmax {
            for k in jj..=kmax {
                let f = binom[k][jj] * hh.powi((k - jj) as i32);
                for e in 0..n * m {
                    kh2[jj * n * m + e] += f * kh[k * n * m + e];
                }
                for l in 0..m {
                    vh2[jj * m + l] += f * vh[k * m + l];
                }
            }
        }
        let dm: Vec<f64> = (0..n).map(|i| d0[i] + d1[i] * hh).collect();
        let p2: Vec<(usize, f64)> = p2.into_iter().map(|(i, s)| (i, s - hh)).collect();
        return advance(
            st,
            cols,
            &xm,
            &kh2,
            &vh2,
            kmax,
            &dm,
            d1,
            hh,
            &p2,
            binom,
            out,
            depth + 1,
        );
    }
    let order = xc.len() - 1;
    let eval = |s: f64| -> Vec<f64> {
        let mut v = xc[order].clone();
        for j in (0..order).rev() {
            for r in 0..n {
                v[r] = v[r] * s + xc[j][r];
            }
        }
        v
    };
    for &(idx, s) in pts {
        let xv = eval(s);
        let mut uv = vec![0.0; m];
        for j in (0..=kmax).rev() {
            let kj = &kh[j * n * m..(j + 1) * n * m];
            for l in 0..m {
                let mut acc = vh[j * m + l];
                for &(c0, c1) in cols {
                    for r in c0..c1 {
                        acc += kj[l * n + r] * xv[r];
                    }
                }
                uv[l] = uv[l] * s - acc;
            }
        }
        out.push((idx, xv, uv));
    }
    Ok(eval(h))
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `y += X v` for a row-major na×nb block X: each row's dot product added to y (`K = 0`), or
/// accumulated into y term by term (`K × K` blocks, the fixed-size kernel's order).
#[inline(always)]
fn mat_vec_acc<const K: usize>(x: &[f64], na: usize, nb: usize, v: &[f64], y: &mut [f64]) {
    if K > 0 {
        let x: &[[f64; K]; K] = x.as_chunks::<K>().0.try_into().expect("block shape");
        let v: &[f64; K] = v.try_into().expect("block shape");
        let y: &mut [f64; K] = y.try_into().expect("block shape");
        for r in 0..K {
            for c in 0..K {
                y[r] += x[r][c] * v[c];
            }
        }
    } else {
        for i in 0..na {
            y[i] += dot(&x[i * nb..(i + 1) * nb], v);
        }
    }
}

/// `y += X' v` for a row-major na×nb block X.
#[inline(always)]
fn mat_t_vec_acc(x: &[f64], na: usize, nb: usize, v: &[f64], y: &mut [f64]) {
    for i in 0..na {
        let vi = v[i];
        for (yj, xj) in y.iter_mut().zip(&x[i * nb..(i + 1) * nb]) {
            *yj += vi * xj;
        }
    }
}

/// `out −= u v'` (row-major |u|×|v|).
#[inline(always)]
fn rank1_sub(out: &mut [f64], u: &[f64], v: &[f64]) {
    let nb = v.len();
    for (i, &ui) in u.iter().enumerate() {
        for (o, vj) in out[i * nb..(i + 1) * nb].iter_mut().zip(v) {
            *o -= ui * vj;
        }
    }
}

/// `out = X A_b + A_a' X` for a row-major na×nb block X, specialised for equal small sizes.
#[inline(always)]
fn block_lin(x: &[f64], aa: &[f64], ab: &[f64], na: usize, nb: usize, out: &mut [f64]) {
    macro_rules! fixed {
        ($($k:literal),*) => {
            match (na, nb) {
                $( ($k, $k) => return block_lin_fixed::<$k>(x, aa, ab, out), )*
                _ => {}
            }
        };
    }
    fixed!(1, 2, 3, 4, 5, 6, 8);
    for i in 0..na {
        for j in 0..nb {
            let mut s = 0.0;
            for l in 0..nb {
                s += x[i * nb + l] * ab[l * nb + j];
            }
            for l in 0..na {
                s += aa[l * na + i] * x[l * nb + j];
            }
            out[i * nb + j] = s;
        }
    }
}

#[inline(always)]
fn block_lin_fixed<const K: usize>(x: &[f64], aa: &[f64], ab: &[f64], out: &mut [f64]) {
    let x: &[[f64; K]; K] = x.as_chunks::<K>().0.try_into().expect("block shape");
    let aa: &[[f64; K]; K] = aa.as_chunks::<K>().0.try_into().expect("block shape");
    let ab: &[[f64; K]; K] = ab.as_chunks::<K>().0.try_into().expect("block shape");
    let out: &mut [[f64; K]; K] = out.as_chunks_mut::<K>().0.try_into().expect("block shape");
    for i in 0..K {
        let mut row = [0.0; K];
        for l in 0..K {
            let xil = x[i][l];
            let ail = aa[l][i];
            for j in 0..K {
                row[j] += xil * ab[l][j] + ail * x[l][j];
            }
        }
        out[i] = row;
    }
}

#[cfg(test)]
mod tests {
    use crate::minmax::{minmax_lq_with, MinMaxOptions, RiccatiMethod};
    use crate::testing::random_system;
    use nalgebra::DVector;

    /// A sweep at weights with zeros leaves those plants out: the same gains as the sweep of
    /// every plant (whose blocks of the unweighted plants stay exactly zero), bit for bit.
    #[test]
    fn zero_weights_leave_their_plants_out() {
        let (sys, _) = random_system(3, 8, 4, 2, 1, None, -0.5);
        let st = super::Structure::new(&sys);
        let t = super::Structure::uniform_panels(2.0, 60);
        let d = crate::riccati::GridInput::Constant(DVector::from_fn(sys.n(), |i, _| {
            0.1 * (i % 3) as f64 - 0.1
        }));
        let mut lam = vec![0.0; 8];
        (lam[1], lam[4], lam[5]) = (0.5, 0.3, 0.2);
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let (part, all) = one.install(|| {
            (
                st.solve(&lam, &t, &d, true).unwrap(),
                st.solve_all(&lam, &t, &d, true).unwrap(),
            )
        });
        assert_eq!(part.cols, vec![(4, 8), (16, 20), (20, 24)]);
        assert_eq!(part.orders, all.orders);
        assert_eq!(part.residual, all.residual);
        let (a, b) = (part.gain_table(2.0, 200), all.gain_table(2.0, 200));
        assert!(a.values.iter().any(|v| *v != 0.0));
        assert_eq!(a.values, b.values);
        assert_eq!(a.slopes, b.slopes);
        let x0 = DVector::from_fn(sys.n(), |i, _| 0.3 - 0.05 * i as f64);
        let (ma, mb) = (
            part.motion(&st, &x0, &t, &d).unwrap(),
            all.motion(&st, &x0, &t, &d).unwrap(),
        );
        assert_eq!(ma.x, mb.x);
        assert_eq!(ma.u, mb.u);
    }

    /// The structured design's weights are zero or at least WEIGHT_FLOOR (the master's
    /// interior point leaves ~1e-13 on the inactive plants, which the sweep sets to zero).
    #[test]
    fn inactive_weights_are_zero() {
        let (sys, _) = random_system(1, 8, 4, 2, 1, None, -0.5);
        let x0 = DVector::from_fn(sys.n(), |i, _| ((i * 7) % 5) as f64 * 0.2 - 0.4);
        let des = minmax_lq_with(
            &sys,
            &x0,
            2.0,
            &MinMaxOptions::default(),
            RiccatiMethod::Structured,
        )
        .unwrap();
        let support = des.weights.iter().filter(|w| **w > 0.0).count();
        assert!((2..8).contains(&support), "{:?}", des.weights);
        for w in &des.weights {
            assert!(
                *w == 0.0 || *w >= crate::minmax::WEIGHT_FLOOR,
                "{:?}",
                des.weights
            );
        }
        assert!(des.gap <= 1e-9 * des.value.abs().max(1.0));
    }

    /// The block rows split over the pool (n̄ ≥ PARALLEL_MIN_N) give the serial sweep's design:
    /// only the summation order of the `W B` and d products differs.
    #[test]
    fn parallel_rows_match_the_serial_sweep() {
        let (sys, _) = random_system(1, 16, 4, 2, 1, None, -0.5);
        assert!(sys.n() >= super::PARALLEL_MIN_N);
        let x0 = DVector::from_fn(sys.n(), |i, _| ((i * 7) % 5) as f64 * 0.2 - 0.4);
        let opts = MinMaxOptions::default();
        let run = || minmax_lq_with(&sys, &x0, 2.0, &opts, RiccatiMethod::Structured).unwrap();
        let two = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let (par, ser) = (two.install(run), one.install(run));
        assert!((par.value - ser.value).abs() <= 1e-9 * ser.value.abs());
        for (a, b) in par.weights.iter().zip(&ser.weights) {
            assert!((a - b).abs() <= 1e-7, "weights {a} vs {b}");
        }
        let scale = ser
            .schedule
            .values
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        let worst = par
            .schedule
            .values
            .iter()
            .zip(&ser.schedule.values)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert_eq!(par.schedule.values.len(), ser.schedule.values.len());
        assert!(
            worst <= 1e-9 * scale,
            "schedule differs by {worst:e} (scale {scale:e})"
        );
    }
}
