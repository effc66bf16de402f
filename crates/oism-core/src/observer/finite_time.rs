//! The finite-time estimate of the Luenberger error (the default observer, docs/method.md §3.2, measured in docs/observer.md).
//!
//! In sliding-compensated coordinates (`z = x − B s`, output `y_o = y − C B s`) the Luenberger
//! error `r = z − z̃` has no unknown input. With `z̃` advanced *exactly* over each sample
//! (zero-order hold on its input `w = Ã B s + F + L e_y`),
//!
//! ```text
//! z̃_{k+1} = e^{Ã dt} z̃_k + Γ w_k,   Γ = ∫_0^dt e^{Ã s} ds
//! r_{k+1} = Φ r_k,                   Φ = e^{Ã dt} − Γ L C          (exact, sampled)
//! e_y(k)  = y_o(k) − C z̃_k = C Φ^k r_0
//! ```
//!
//! so r is a linear function of the output errors over a window of `K_w` samples. At the
//! points `k_j = j Δ` (j = 0..S−1, `K_w = (S−1) Δ`) the least squares estimate of `r(K_w)` is
//!
//! ```text
//! r̂(K_w) = Φ^{K_w} Ψ⁺ [e_y(k_0); …; e_y(k_{S−1})],   Ψ = [C Φ^{k_0}; …; C Φ^{k_{S−1}}]
//! ```
//!
//! with `Ψ⁺` in square-root form (QR of Ψ, then the SVD of R; the Gramian `Ψ'Ψ` would square
//! condition numbers that reach 1e10 for l = 4). The loop only accumulates `N_j e_y(k_j)` with
//! precomputed blocks `N_j` (n̄×p̄): no least squares runs per sample. Shorter windows (truncated
//! SVD where they cannot resolve a direction) replace the prior x̃ early; the last one repeats
//! with period K_w, so an estimate is never older than one window. Between estimates
//! `r̂_{k+1} = Φ r̂_k`, and `x̂ = x̃ + clip(r̂, b(t))` with `b(t) ≥ |r(t)|` the a-priori bound:
//! `|x − x̂| ≤ |r| + b ≤ 2 b` whatever the estimate. Estimates that contradict each other or the
//! outputs beyond their designed bounds make the observer fall back to x̃ for the rest of the
//! run. Engel & Kreisselmeier (IEEE TAC 47(7), 2002) give the continuous form.
//!
//! Φ is built from the loop's own update applied to the unit vectors, so that the model is the
//! loop's discretisation to rounding. The update `z̃ += dt ψ(Ã dt)(Ã z̃ + w)`, `ψ(X) = Σ_j
//! X^j/(j+1)!`, runs by Horner with the structured `Ã` products of [`StackedPlant`], truncated
//! where the next term is below 2⁻⁶⁰ of the first (`O(q·(Σ n_a² + m n̄))` a sample); below
//! [`DENSE_BELOW`] states the same kernel's `e^{Ã dt} − I`, Γ and `Φ − I` are applied as dense
//! n̄×n̄ products (`x̃ += (e^{Ã dt} − I) x̃ + Γ w`, `r̂ += (Φ − I) r̂`), which are fewer
//! multiply-adds there; the increments are formed as `dt ψ(Ã dt)(…)`, never as a difference
//! from I, so that their O(dt) entries keep their relative precision (in f32 too).
use crate::error::{Error, Result};
use crate::gains::Profile;
use crate::model::StackedPlant;
use crate::num;
use alloc::{format, vec, vec::Vec};
use nalgebra::DMatrix;

#[cfg(all(feature = "std", target_arch = "x86_64"))]
mod kernels;

/// Most points of one window.
pub const MAX_POINTS: usize = 100_000;
/// Most stored numbers (S·p̄·n̄) of one window.
pub const MAX_WINDOW_NUMBERS: usize = 1 << 24;
/// Most windows of one observer.
pub const MAX_WINDOWS: usize = 64;

/// The largest Taylor order of the exact update (‖Ã‖·dt must be small enough for it).
pub const MAX_TAYLOR_ORDER: usize = 30;

/// One window of the finite-time observer (plain data): its estimate replaces the previous
/// one at sample `window`, from the outputs at the samples `0, spacing, 2·spacing, …, window`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Window {
    /// K: the sample at which the estimate is ready.
    pub window: usize,
    /// Δ: samples between two points (K must be a multiple).
    pub spacing: usize,
    /// Singular values of Ψ below this are dropped (0: only the rounding tolerance).
    #[cfg_attr(feature = "serde", serde(default))]
    pub floor: f64,
    /// While its estimate is in use, `|e_y − C r̂|` above this means the data contradict the
    /// model (model error, noise beyond the design): the estimate is dropped and x̂ falls back
    /// to the prior x̃ for the rest of the run (∞: never checked).
    #[cfg_attr(
        feature = "serde",
        serde(default = "infinite", deserialize_with = "null_is_infinite")
    )]
    pub residual_tol: f64,
    /// The designed bound on its estimate's error. A new estimate farther from the running one
    /// than the sum of the two bounds contradicts the model: the observer falls back to the
    /// prior x̃ for the rest of the run (∞: never checked).
    #[cfg_attr(
        feature = "serde",
        serde(default = "infinite", deserialize_with = "null_is_infinite")
    )]
    pub error_bound: f64,
}

#[cfg(feature = "serde")]
fn infinite() -> f64 {
    f64::INFINITY
}

/// JSON has no ∞ (serde_json writes it as null): null reads back as ∞.
#[cfg(feature = "serde")]
fn null_is_infinite<'de, D: serde::Deserializer<'de>>(d: D) -> core::result::Result<f64, D::Error> {
    use serde::Deserialize;
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
}

/// The sampled error model `r_{k+1} = Φ r_k` of the loop, built once.
#[derive(Debug, Clone)]
pub struct ErrorModel {
    phi: DMatrix<f64>,
    c: DMatrix<f64>,
    taylor: usize,
    /// `J = ∫_0^dt e^{Ã(dt−τ)} (τ/dt) dτ · Ã B` (n̄×m): the effect on z of s moving linearly
    /// from s_k to s_{k+1} within the sample, which the held `Ã B s_k` leaves out.
    hold: DMatrix<f64>,
    /// FNV-1a of the bits of Φ and C: what a window's gains depend on (see
    /// [`FiniteTime::new_with`]).
    key: u64,
}

/// FNV-1a over the shapes and the bit patterns of matrices: a cheap identity of the inputs
/// of [`ErrorModel::window`] (not a cryptographic hash: the inputs are not adversarial).
fn fingerprint(mats: &[&DMatrix<f64>]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |v: u64| {
        for b in v.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    for m in mats {
        eat(m.nrows() as u64);
        eat(m.ncols() as u64);
        m.iter().for_each(|v| eat(v.to_bits()));
    }
    h
}

/// The gains of one window.
#[derive(Debug, Clone)]
pub struct WindowGains {
    /// The window.
    pub spec: Window,
    /// N_j, n̄×p̄ row-major each, j = 0..S−1.
    pub(crate) blocks: Vec<Vec<f64>>,
    /// ‖[N_0 … N_{S−1}]‖_F: the RMS error of r̂(K) per unit of white output noise.
    pub noise_gain: f64,
    /// σ_min/σ_max of Ψ.
    pub conditioning: f64,
    /// Directions of r kept (n̄ when the window determines the whole state).
    pub rank: usize,
    /// The key of the [`ErrorModel`] that made them.
    model: u64,
}

impl WindowGains {
    /// The [`ErrorModel::key`] of the model that made them.
    pub fn model_key(&self) -> u64 {
        self.model
    }
    /// The number of points S.
    pub fn points(&self) -> usize {
        self.blocks.len()
    }
}

/// Taylor order q with `a^{q+1}/(q+1)! ≤ 2⁻⁶⁰` for `a = ‖Ã‖_F dt`.
fn taylor_order(a: f64) -> Option<usize> {
    let mut term = 1.0;
    for q in 1..=MAX_TAYLOR_ORDER {
        term *= a / (q + 1) as f64;
        if term <= 8.7e-19 {
            return Some(q);
        }
    }
    None
}

/// `M^k` by binary powering.
fn power(m: &DMatrix<f64>, mut k: usize) -> DMatrix<f64> {
    let n = m.nrows();
    let mut out = DMatrix::identity(n, n);
    let mut base = m.clone();
    while k > 0 {
        if k & 1 == 1 {
            out = &out * &base;
        }
        k >>= 1;
        if k > 0 {
            base = &base * &base;
        }
    }
    out
}

const NAME: &str = "observer.injection";

impl ErrorModel {
    /// Φ and J for a plant, a Luenberger gain `L` (n̄×p̄) and a sample time.
    pub fn new(plant: &StackedPlant, l_gain: &DMatrix<f64>, dt: f64) -> Result<Self> {
        let n = plant.n();
        let at = plant.a_tilde_dense();
        let taylor = taylor_order(at.norm() * dt).ok_or_else(|| {
            Error::value(
                "dt",
                format!(
                    "‖Ã‖·dt = {:.3e} is too large for the exact update of the finite-time observer",
                    at.norm() * dt
                ),
            )
        })?;
        // Φ column by column from the loop's own update (so that the model is the loop's
        // discretisation to rounding): Φ e_i = zoh(e_i, w = −L C e_i).
        let c = plant.c_dense();
        let lc = l_gain * &c;
        let mut phi = DMatrix::zeros(n, n);
        let mut scratch = ZohScratch::new(n, plant.m());
        let mut x = vec![0.0; n];
        let mut w = vec![0.0; n];
        for i in 0..n {
            x.iter_mut().for_each(|v| *v = 0.0);
            x[i] = 1.0;
            for (r, wr) in w.iter_mut().enumerate() {
                *wr = -lc[(r, i)];
            }
            zoh_advance(plant, taylor, dt, &mut x, &w, &mut scratch);
            phi.column_mut(i).copy_from_slice(&x);
        }
        if !num::all_finite(&phi) {
            return Err(Error::value(
                NAME,
                "the sampled error transition Φ is not finite",
            ));
        }
        // J = dt Σ_j (Ã dt)^j / (j+2)! · Ã B, column by column with the structured products.
        let atb = plant.a_tilde_b();
        let mut hold = DMatrix::zeros(n, plant.m());
        let mut term = vec![0.0; n];
        let mut next = vec![0.0; n];
        let mut sm = vec![0.0; plant.m()];
        for col in 0..plant.m() {
            for r in 0..n {
                term[r] = 0.5 * dt * atb[(r, col)];
            }
            for j in 0..=taylor {
                for r in 0..n {
                    hold[(r, col)] += term[r];
                }
                plant.a_tilde_into(&term, &mut next, &mut sm);
                let c = dt / (j + 3) as f64;
                for r in 0..n {
                    term[r] = c * next[r];
                }
            }
        }
        let key = fingerprint(&[&phi, &c]);
        Ok(ErrorModel {
            phi,
            c,
            taylor,
            hold,
            key,
        })
    }

    /// The Taylor order of the exact update.
    pub fn taylor_order(&self) -> usize {
        self.taylor
    }

    /// A hash of Φ and C to the bit (what the windows' gains depend on).
    pub fn key(&self) -> u64 {
        self.key
    }

    /// Φ (n̄×n̄).
    pub fn phi(&self) -> &DMatrix<f64> {
        &self.phi
    }

    /// The gains of one window: `N = Φ^K Ψ⁺` with `Ψ⁺` from the SVD of Ψ. Singular values
    /// below `w.floor` are dropped (truncated SVD): those directions of r are left at the prior's
    /// value instead of amplifying noise by more than `1/floor`. A window of 0 samples uses
    /// y(0) alone.
    pub fn window(&self, w: Window) -> Result<WindowGains> {
        let Window {
            window,
            spacing,
            floor,
            ..
        } = w;
        if spacing == 0 || (window > 0 && window % spacing != 0) {
            return Err(Error::value(
                NAME,
                format!("window = {window} samples must be a positive multiple of spacing = {spacing} >= 1"),
            ));
        }
        let (p, n) = self.c.shape();
        let points = window / spacing + 1;
        if points > MAX_POINTS || points.saturating_mul(p).saturating_mul(n) > MAX_WINDOW_NUMBERS {
            return Err(Error::value(
                NAME,
                format!("a window of {points} points of {p} outputs and {n} states is more than the {MAX_POINTS} points or {MAX_WINDOW_NUMBERS} stored numbers supported"),
            ));
        }
        let step = power(&self.phi, spacing);
        let mut psi = DMatrix::zeros(points * p, n);
        let mut blk = self.c.clone();
        for j in 0..points {
            psi.rows_mut(j * p, p).copy_from(&blk);
            blk = &blk * &step;
        }
        // A tall Ψ is reduced first: Ψ = Q R (Householder), the SVD of the n̄×n̄ R has Ψ's
        // singular values, and Ψ⁺ = R⁺ Q' (the SVD of the tall matrix itself was most of the
        // tuning time at N = 64).
        let qr = (psi.nrows() > 2 * n).then(|| psi.clone().qr());
        let core = qr.as_ref().map_or_else(|| psi.clone(), |q| q.r());
        let Some(svd) = num::svd(&core, true, true) else {
            return Err(Error::value(
                NAME,
                "the SVD of the window's output map failed",
            ));
        };
        let smax = svd.singular_values.max();
        let smin = svd.singular_values.min();
        let tol = (f64::EPSILON * (points * p) as f64 * smax).max(floor);
        let rank = svd.singular_values.iter().filter(|&&v| v > tol).count();
        if rank == 0 {
            return Err(Error::value(
                NAME,
                format!(
                    "the outputs over a window of {window} samples do not determine the state (σ_min/σ_max = {:.3e}): lengthen the window",
                    smin / smax
                ),
            ));
        }
        let pinv = svd
            .pseudo_inverse(tol)
            .map_err(|_| Error::value(NAME, "pseudo-inverse of the window's output map failed"))?;
        let pinv = match &qr {
            Some(q) => pinv * q.q().transpose(),
            None => pinv,
        };
        let nmat = power(&self.phi, window) * pinv;
        if !num::all_finite(&nmat) {
            return Err(Error::value(
                NAME,
                "the window's estimator gains are not finite",
            ));
        }
        Ok(WindowGains {
            spec: w,
            blocks: (0..points)
                .map(|j| num::row_major(&nmat.columns(j * p, p).into_owned()))
                .collect(),
            noise_gain: nmat.norm(),
            conditioning: smin / smax,
            rank,
            model: self.key,
        })
    }
}

/// The finite-time estimator derived from the configuration (built once).
#[derive(Debug, Clone)]
pub struct FiniteTime {
    /// The windows, shortest first; the last one's K is t_c/dt.
    windows: Vec<WindowGains>,
    /// Taylor order q of the exact update.
    taylor: usize,
    /// The a-priori bound b(t) ≥ |x − x̃|.
    bound: Profile,
    p: usize,
    pub(crate) hold: num::DenseOp,
    /// Below [`DENSE_BELOW`] states: `e^{Ã dt} − I`, `Γ` and `Φ − I` as dense operators (n̄² each, fewer
    /// multiply-adds than q + 1 structured products there), built from the same kernel.
    pub(crate) dense: Option<DenseUpdate>,
    /// The plants' A blocks for the structured `Ã` products of the update (without `dense`).
    blocks: Blocks,
    /// Below [`DENSE_BELOW`] states: C (p̄×n̄) as one column-form product (the blocks' sums with
    /// exact zeros between them: the same numbers, one call instead of one per plant).
    c_op: Option<num::DenseOp>,
    /// AVX2 where the CPU has it: the window rows in explicit 4-lane SIMD (the same numbers).
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    simd: Option<pulp::x86::V3>,
}

/// The block-diagonal A of the stacked plant, row-major blocks back to back, for the `Ã`
/// products of the exact update: the products of [`StackedPlant::a_tilde_into`] (the same
/// operations in the same order), with the shape dispatched once per product when every
/// plant has the same size (not once per block), and two vectors per pass (x̃ and r̂).
#[derive(Debug, Clone)]
struct Blocks {
    a: Vec<f64>,
    off: Vec<usize>,
    /// n_a when every plant has n_a ≤ 6 states (0 otherwise).
    uniform: usize,
    /// G C row-major (m×n̄), for `G C (A x)` in the SIMD dispatch.
    gc: Vec<f64>,
    /// Plants of 4 states and one input on a CPU with AVX2: the whole exact update in 4-lane
    /// SIMD (the same numbers).
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    h4: Option<kernels::Horner4>,
    /// Plants of 2 outputs and 4 states on a CPU with AVX2: `C x` in 4-lane SIMD.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    c24: Option<kernels::C24>,
}

impl Blocks {
    fn new(plant: &StackedPlant) -> Self {
        let mut a = Vec::new();
        for b in plant.blocks() {
            a.extend(num::row_major(&b.a));
        }
        let off = plant.x_offsets().to_vec();
        let na = off.get(1).copied().unwrap_or(0);
        let uniform = if na <= 6 && off.windows(2).all(|w| w[1] - w[0] == na) {
            na
        } else {
            0
        };
        let gc = num::row_major(plant.gc());
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        let h4 = (uniform == 4 && plant.m() == 1)
            .then(|| kernels::Horner4::new(&a, &gc, plant.b().as_slice()))
            .flatten();
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        let c24 = (uniform == 4 && plant.y_offsets().windows(2).all(|w| w[1] - w[0] == 2))
            .then(|| {
                let c: Vec<f64> = plant
                    .blocks()
                    .iter()
                    .flat_map(|b| num::row_major(&b.c))
                    .collect();
                kernels::C24::new(&c)
            })
            .flatten();
        Blocks {
            a,
            off,
            uniform,
            gc,
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            h4,
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            c24,
        }
    }

    /// `out = A x` (and `out2 = A x2`).
    #[inline]
    fn a_into(&self, x: &[f64], out: &mut [f64], two: Option<(&[f64], &mut [f64])>) {
        #[inline(always)]
        fn uni<const NA: usize>(
            a: &[f64],
            x: &[f64],
            out: &mut [f64],
            two: Option<(&[f64], &mut [f64])>,
        ) {
            let blocks = a.chunks_exact(NA * NA).zip(x.chunks_exact(NA));
            match two {
                None => {
                    for ((blk, xb), ob) in blocks.zip(out.chunks_exact_mut(NA)) {
                        num::mv_fixed::<NA, NA>(blk, xb, ob);
                    }
                }
                Some((x2, out2)) => {
                    let seconds = x2.chunks_exact(NA).zip(out2.chunks_exact_mut(NA));
                    for (((blk, xb), ob), (xb2, ob2)) in
                        blocks.zip(out.chunks_exact_mut(NA)).zip(seconds)
                    {
                        num::mv_fixed::<NA, NA>(blk, xb, ob);
                        num::mv_fixed::<NA, NA>(blk, xb2, ob2);
                    }
                }
            }
        }
        match self.uniform {
            1 => return uni::<1>(&self.a, x, out, two),
            2 => return uni::<2>(&self.a, x, out, two),
            3 => return uni::<3>(&self.a, x, out, two),
            4 => return uni::<4>(&self.a, x, out, two),
            5 => return uni::<5>(&self.a, x, out, two),
            6 => return uni::<6>(&self.a, x, out, two),
            _ => {}
        }
        let mut at = 0;
        let mut two = two;
        for w in self.off.windows(2) {
            let (o, e) = (w[0], w[1]);
            let blk = &self.a[at..at + (e - o) * (e - o)];
            num::block_mv(blk, &x[o..e], &mut out[o..e]);
            if let Some((x2, out2)) = two.as_mut() {
                num::block_mv(blk, &x2[o..e], &mut out2[o..e]);
            }
            at += (e - o) * (e - o);
        }
    }

    /// `out = Ã x = A x − B (G C (A x))` as [`StackedPlant::a_tilde_into`] (`ms`: m).
    #[inline]
    fn a_tilde_into(&self, plant: &StackedPlant, x: &[f64], out: &mut [f64], ms: &mut [f64]) {
        self.a_into(x, out, None);
        num::mat_vec_wide(&self.gc, out, ms);
        plant.sub_b(ms, out);
    }

    /// [`Self::a_tilde_into`] for two vectors in one pass over the blocks.
    #[inline]
    fn a_tilde_into2(
        &self,
        plant: &StackedPlant,
        (x, out, ms): (&[f64], &mut [f64], &mut [f64]),
        (x2, out2, ms2): (&[f64], &mut [f64], &mut [f64]),
    ) {
        self.a_into(x, out, Some((x2, &mut *out2)));
        num::mat_vec_wide(&self.gc, out, ms);
        plant.sub_b(ms, out);
        num::mat_vec_wide(&self.gc, out2, ms2);
        plant.sub_b(ms2, out2);
    }
}

/// States below which the exact update runs as dense products.
pub const DENSE_BELOW: usize = num::COLUMN_FORM_ROWS;

#[derive(Debug, Clone)]
pub(crate) struct DenseUpdate {
    pub(crate) e: num::DenseOp,
    pub(crate) gamma: num::DenseOp,
    pub(crate) phi: num::DenseOp,
    /// The three with L, for the loop's update in one pass (the same numbers).
    small: Option<num::SmallUpdate>,
}

impl FiniteTime {
    /// Derives Φ, every window's blocks `N_j` and the Taylor order for a plant, a Luenberger
    /// gain `L` (n̄×p̄) and a sample time. The windows must lengthen strictly.
    pub fn new(
        plant: &StackedPlant,
        l_gain: &DMatrix<f64>,
        dt: f64,
        windows: &[Window],
        bound: Profile,
    ) -> Result<Self> {
        Self::new_with(plant, l_gain, dt, windows, bound, Vec::new())
    }

    /// [`Self::new`] reusing window gains already computed by [`ErrorModel::window`] (the
    /// tuning computes them to choose the windows): a window's gains are taken from
    /// `prebuilt` where one was made by an error model with the same Φ and C to the bit and
    /// for the same K, Δ and floor, and computed otherwise (unused ones are dropped). The
    /// result is the same as [`Self::new`]'s; the check costs one Φ (cheap beside a window's
    /// least squares).
    pub fn new_with(
        plant: &StackedPlant,
        l_gain: &DMatrix<f64>,
        dt: f64,
        windows: &[Window],
        bound: Profile,
        mut prebuilt: Vec<WindowGains>,
    ) -> Result<Self> {
        bound.validate("observer.injection.bound")?;
        if windows.len() > MAX_WINDOWS {
            return Err(Error::value(
                NAME,
                format!(
                    "{} windows is more than the {MAX_WINDOWS} supported",
                    windows.len()
                ),
            ));
        }
        if windows.windows(2).any(|w| w[1].window <= w[0].window) {
            return Err(Error::value(NAME, "the windows must lengthen strictly"));
        }
        if windows
            .iter()
            .any(|w| !(w.residual_tol > 0.0 && w.error_bound > 0.0))
        {
            return Err(Error::value(
                NAME,
                "a window's residual_tol must be > 0 (∞: no check)",
            ));
        }
        if windows
            .iter()
            .any(|w| !(w.floor.is_finite() && w.floor >= 0.0))
        {
            return Err(Error::value(
                NAME,
                "a window's floor must be finite and >= 0",
            ));
        }
        if windows.last().is_some_and(|w| w.window == 0) {
            return Err(Error::value(
                NAME,
                "the last window needs at least one sample",
            ));
        }
        let model = ErrorModel::new(plant, l_gain, dt)?;
        let windows = windows
            .iter()
            .map(|w| {
                let same = |g: &WindowGains| {
                    g.model == model.key
                        && g.spec.window == w.window
                        && g.spec.spacing == w.spacing
                        && g.spec.floor.to_bits() == w.floor.to_bits()
                };
                match prebuilt.iter().position(same) {
                    // The checks' tolerances are not inputs of the gains: the window's own.
                    Some(i) => Ok(WindowGains {
                        spec: *w,
                        ..prebuilt.swap_remove(i)
                    }),
                    None => model.window(*w),
                }
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(FiniteTime {
            windows,
            taylor: model.taylor,
            bound,
            p: plant.p(),
            blocks: Blocks::new(plant),
            c_op: (plant.n() < DENSE_BELOW).then(|| num::DenseOp::new(&plant.c_dense())),
            hold: num::DenseOp::new(&model.hold),
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            simd: pulp::x86::V3::try_new(),
            dense: (plant.n() < DENSE_BELOW).then(|| {
                // e^{Ã dt} and Γ column by column from the kernel (w = 0, then x = 0, w = e_i).
                let n = plant.n();
                let mut e = DMatrix::zeros(n, n);
                let mut g = DMatrix::zeros(n, n);
                let mut sc = ZohScratch::new(n, plant.m());
                let (mut x, mut w) = (vec![0.0; n], vec![0.0; n]);
                for i in 0..n {
                    x.iter_mut().for_each(|v| *v = 0.0);
                    w.iter_mut().for_each(|v| *v = 0.0);
                    x[i] = 1.0;
                    // The increment e^{Ã dt} − I = dt ψ(Ã dt) Ã itself (not e^{Ã dt} less
                    // I): O(dt) entries with their full relative precision, so that the update
                    // `x̃ += (e^{Ã dt} − I) x̃ + Γ w` loses nothing in f32 either.
                    zoh_psi(plant, model.taylor, dt, &x, &w, &mut sc);
                    for (r, a) in sc.acc.iter().enumerate() {
                        e[(r, i)] = dt * a;
                    }
                    x.iter_mut().for_each(|v| *v = 0.0);
                    w[i] = 1.0;
                    zoh_advance(plant, model.taylor, dt, &mut x, &w, &mut sc);
                    g.column_mut(i).copy_from_slice(&x);
                }
                // Φ − I likewise, column by column with w = −L C e_i.
                let lc = l_gain * plant.c_dense();
                let mut phi = DMatrix::zeros(n, n);
                for i in 0..n {
                    x.iter_mut().for_each(|v| *v = 0.0);
                    x[i] = 1.0;
                    for (r, wr) in w.iter_mut().enumerate() {
                        *wr = -lc[(r, i)];
                    }
                    zoh_psi(plant, model.taylor, dt, &x, &w, &mut sc);
                    for (r, a) in sc.acc.iter().enumerate() {
                        phi[(r, i)] = dt * a;
                    }
                }
                DenseUpdate {
                    e: num::DenseOp::new(&e),
                    gamma: num::DenseOp::new(&g),
                    phi: num::DenseOp::new(&phi),
                    small: num::SmallUpdate::new(l_gain, &e, &g, &phi).map(|s| {
                        // C block by block when the plants share one shape (fewer products
                        // than the dense C, the same numbers as `StackedPlant::c_into`).
                        let bl = plant.blocks();
                        let (pa, na) = (bl[0].c.nrows(), bl[0].c.ncols());
                        let uniform = bl.iter().all(|b| b.c.shape() == (pa, na));
                        let c: Vec<f64> = bl.iter().flat_map(|b| num::row_major(&b.c)).collect();
                        if uniform {
                            s.with_c_blocks(c, pa, na)
                        } else {
                            s
                        }
                    }),
                }
            }),
        })
    }

    /// K of the last window: the estimate is final from this sample on (0 without windows:
    /// then x̂ is the exactly advanced Luenberger prior x̃ alone).
    pub fn window(&self) -> usize {
        self.windows.last().map_or(0, |w| w.spec.window)
    }
    /// The windows, shortest first.
    pub fn windows(&self) -> &[WindowGains] {
        &self.windows
    }
    /// The Taylor order of the exact update.
    pub fn taylor_order(&self) -> usize {
        self.taylor
    }
    /// The residual tolerance of window i.
    #[inline]
    fn residual_tol(&self, i: usize) -> f64 {
        self.windows[i].spec.residual_tol
    }
    /// The designed error bound of window i.
    #[inline]
    fn error_bound(&self, i: usize) -> f64 {
        self.windows[i].spec.error_bound
    }
    /// The a-priori bound b(t) the estimate is projected onto.
    pub fn bound(&self) -> &Profile {
        &self.bound
    }
    /// Stored numbers of the windows' gains.
    pub fn stored(&self) -> usize {
        self.windows
            .iter()
            .flat_map(|w| w.blocks.iter())
            .map(|b| b.len())
            .sum()
    }

    /// `acc += N_j e_y` (N_j row-major n̄×p̄): [`num::mat_vec_acc_wide`]'s numbers.
    #[inline]
    fn row_acc(&self, block: &[f64], ey: &[f64], acc: &mut [f64]) {
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        if let Some(s) = self.simd.filter(|_| ey.len() >= 8) {
            return kernels::rows_acc(s, 1.0, block, ey, acc);
        }
        num::mat_vec_acc_wide(1.0, block, ey, acc)
    }

    /// At sample k: `acc_i += N_j e_y` for every window i with a point at k. A window that
    /// completes at k writes its estimate to `rhat` (its index is returned). The last window
    /// repeats with its own period from then on (the model is time-invariant, so the same gains
    /// estimate r at the end of every later window): the estimate never ages by more than one
    /// window. `clock` follows the last window's period with counters (no division per
    /// sample); it must start at [`PeriodClock::default`] at k = 0 and see every sample.
    #[inline(always)]
    fn accumulate(
        &self,
        k: usize,
        ey: &[f64],
        acc: &mut [f64],
        rhat: &mut [f64],
        clock: &mut PeriodClock,
    ) -> Option<usize> {
        let nw = self.windows.len();
        let n = rhat.len();
        let ey = &ey[..self.p];
        let mut done = None;
        // The early windows: only while k ≤ K_i (a comparison first, the division after);
        // the windows lengthen, so those already past stay past (skipped for good).
        let early = nw.saturating_sub(1);
        while clock.first < early && self.windows[clock.first].spec.window < k {
            clock.first += 1;
        }
        for i in clock.first..early {
            let w = &self.windows[i];
            let (kw, d) = (w.spec.window, w.spec.spacing);
            if k > kw || !k.is_multiple_of(d) {
                continue;
            }
            let a = &mut acc[i * n..(i + 1) * n];
            self.row_acc(&w.blocks[k / d], ey, a);
            if k == kw {
                rhat.copy_from_slice(a);
                done = Some(i);
            }
        }
        let Some(w) = self.windows.last() else {
            return done;
        };
        let i = nw - 1;
        let a = &mut acc[i * n..(i + 1) * n];
        clock.at_point = clock.sub == 0;
        if clock.at_point {
            if clock.point == 0 && k > 0 {
                // The end of a period: finish it, then start the next.
                self.row_acc(&w.blocks[w.blocks.len() - 1], ey, a);
                rhat.copy_from_slice(a);
                a.iter_mut().for_each(|v| *v = 0.0);
                done = Some(i);
            }
            self.row_acc(&w.blocks[clock.point], ey, a);
        }
        clock.tick(w.spec.spacing, w.blocks.len() - 1);
        done
    }
}

/// Position within the last window's period: the point index and the samples since it.
#[derive(Debug, Clone, Copy, Default)]
struct PeriodClock {
    point: usize,
    sub: usize,
    /// The last sample accumulated was one of the last window's points.
    at_point: bool,
    /// The first early window not yet past.
    first: usize,
}

impl PeriodClock {
    /// Advances one sample for a window of `intervals` intervals of `spacing` samples.
    #[inline]
    fn tick(&mut self, spacing: usize, intervals: usize) {
        self.sub += 1;
        if self.sub == spacing {
            self.sub = 0;
            self.point += 1;
            if self.point == intervals {
                self.point = 0;
            }
        }
    }
}

/// The finite-time observer's run-time state, allocated once by [`FiniteTime::state`].
#[derive(Debug, Clone)]
pub struct FiniteTimeState {
    /// `Σ N_j e_y(k_j)` per window (n̄ each).
    acc: Vec<f64>,
    /// The estimate r̂ of `x − x̃` (propagated between windows).
    rhat: Vec<f64>,
    /// A window's new estimate, before it is checked against r̂.
    new: Vec<f64>,
    /// The window whose estimate is in use (None: x̂ is the prior x̃).
    window: Option<usize>,
    /// The sample at which the estimates contradicted the data (x̂ = x̃ from then on).
    fallback_at: Option<usize>,
    clock: PeriodClock,
    /// s of the previous sample, and its change.
    s_prev: Vec<f64>,
    ds: Vec<f64>,
    /// The inputs of the exact updates of x̃ and r̂ (n̄ each) and `C r̂` (p̄).
    w: Vec<f64>,
    w_r: Vec<f64>,
    c_rhat: Vec<f64>,
    zoh: ZohScratch,
    zoh_r: ZohScratch,
}

impl FiniteTimeState {
    /// r̂ once an estimate is in use (unprojected).
    pub fn estimate(&self) -> Option<&[f64]> {
        self.window.map(|_| self.rhat.as_slice())
    }
    /// The sample at which the observer fell back to the prior, if it did.
    pub fn fallback_sample(&self) -> Option<usize> {
        self.fallback_at
    }
}

impl FiniteTime {
    /// The run-time state for n̄ states, p̄ outputs and m inputs.
    pub fn state(&self, n: usize, p: usize, m: usize) -> FiniteTimeState {
        FiniteTimeState {
            acc: vec![0.0; n * self.windows.len()],
            rhat: vec![0.0; n],
            new: vec![0.0; n],
            window: None,
            fallback_at: None,
            clock: PeriodClock::default(),
            s_prev: vec![0.0; m],
            ds: vec![0.0; m],
            w: vec![0.0; n],
            w_r: vec![0.0; n],
            c_rhat: vec![0.0; p],
            zoh: ZohScratch::new(n, m),
            zoh_r: ZohScratch::new(n, m),
        }
    }

    /// Before the estimate of a sample: x̃ takes the motion of s within the last sample,
    /// `x̃ += J (s_k − s_{k−1})` (`s(0) = 0`, so nothing at k = 0).
    #[inline(always)]
    pub(crate) fn sliding_input(&self, fs: &mut FiniteTimeState, s: &[f64], x_tilde: &mut [f64]) {
        num::map2_small(&mut fs.ds, s, &fs.s_prev, |a, b| a - b);
        num::copy_small(&mut fs.s_prev, s);
        self.hold.apply_acc_inline(1.0, &fs.ds, x_tilde);
    }

    /// The estimate at sample k from `e_y = y_o − C x̃`: the windows' sums, a completed
    /// window's estimate checked against the running one, the output residual checked at the
    /// last window's points, and `x̂ = x̃ + clip(r̂, b(t))` (or x̃ without an estimate);
    /// `bound`: b(t) when the caller has it (the same number).
    #[inline(always)]
    pub(crate) fn estimate(
        &self,
        plant: &StackedPlant,
        fs: &mut FiniteTimeState,
        k: usize,
        t: f64,
        bound: Option<f64>,
        ey: &[f64],
        x_tilde: &[f64],
        x_hat: &mut [f64],
    ) {
        let fall_back = |fs: &mut FiniteTimeState| {
            fs.window = None;
            fs.fallback_at = Some(k);
        };
        if let Some(i) = self.accumulate(k, ey, &mut fs.acc, &mut fs.new, &mut fs.clock) {
            if fs.fallback_at.is_none() {
                // Two estimates farther apart than their designed bounds allow: the data
                // contradict the model, so neither is trusted again. Only checked windows (a
                // finite residual tolerance) take part.
                let consistent = match fs.window {
                    Some(cur)
                        if self.residual_tol(cur).is_finite()
                            && self.residual_tol(i).is_finite() =>
                    {
                        let d2: f64 = fs
                            .new
                            .iter()
                            .zip(&fs.rhat)
                            .map(|(a, b)| (a - b) * (a - b))
                            .sum();
                        num::sqrt(d2) <= self.error_bound(cur) + self.error_bound(i)
                    }
                    _ => true,
                };
                if consistent {
                    fs.rhat.copy_from_slice(&fs.new);
                    fs.window = Some(i);
                } else {
                    fall_back(fs);
                }
            }
        }
        let Some(cur) = fs.window else {
            return num::copy_small(x_hat, x_tilde);
        };
        // The data against the estimate: |e_y − C r̂| beyond the window's tolerance drops it
        // (x̂ = x̃ for the rest of the run; the loop's β covers the prior then). Checked at the
        // last window's points (every Δ samples).
        let tol = self.residual_tol(cur);
        if tol.is_finite() && fs.clock.at_point {
            self.c_into(plant, &fs.rhat, &mut fs.c_rhat);
            let res: f64 = fs
                .c_rhat
                .iter()
                .zip(ey)
                .map(|(c, e)| (e - c) * (e - c))
                .sum();
            let res = num::sqrt(res);
            if res.is_nan() || res > tol {
                fall_back(fs);
                return num::copy_small(x_hat, x_tilde);
            }
        }
        // x̂ = x̃ + clip(r̂, b(t)): never farther from x than the prior's bound allows.
        let nr = num::norm_small(&fs.rhat);
        let b = match bound {
            Some(b) => b,
            None => self.bound.eval(t),
        };
        let c = if nr > b { b / nr } else { 1.0 };
        num::map2_small(x_hat, x_tilde, &fs.rhat, |xt, r| xt + c * r);
    }

    /// The exact update of x̃ (input `f_o + L e_y` held over the sample) and, while an
    /// estimate is in use, of r̂ (`r̂ ← Φ r̂`).
    #[inline]
    pub(crate) fn advance(
        &self,
        plant: &StackedPlant,
        l_op: &num::DenseOp,
        fs: &mut FiniteTimeState,
        dt: f64,
        ey: &[f64],
        f_o: &[f64],
        x_tilde: &mut [f64],
    ) {
        if let Some(sm) = self.dense.as_ref().and_then(|d| d.small.as_ref()) {
            // Small n̄: L, [e^{Ã dt} − I, Γ] and Φ − I in one pass (what the branches below do).
            let r = fs.window.is_some().then_some(&mut fs.rhat[..]);
            return sm.apply(ey, f_o, &mut fs.w, x_tilde, r);
        }
        fs.w.copy_from_slice(f_o);
        // Without the dense update, r̂'s input `−L C r̂` is formed here too: one pass over L
        // for both products (L is n̄×p̄, the largest operator of the step).
        let fused = self.dense.is_none() && fs.window.is_some();
        if fused {
            self.c_into(plant, &fs.rhat, &mut fs.c_rhat);
            fs.w_r.iter_mut().for_each(|v| *v = 0.0);
            l_op.apply_acc2(1.0, ey, &mut fs.w, -1.0, &fs.c_rhat, &mut fs.w_r);
        } else {
            l_op.apply_acc(1.0, ey, &mut fs.w);
        }
        let zoh = &mut fs.zoh;
        match &self.dense {
            Some(d) => {
                // x̃ += (e^{Ã dt} − I) x̃ + Γ w.
                zoh.v.iter_mut().for_each(|v| *v = 0.0);
                d.e.apply_acc(1.0, x_tilde, &mut zoh.v);
                d.gamma.apply_acc(1.0, &fs.w, &mut zoh.v);
                for (x, v) in x_tilde.iter_mut().zip(&zoh.v) {
                    *x += v;
                }
            }
            // x̃ and r̂ (Φ r̂ = the update with w = −L C r̂) in one pass over the blocks.
            None if fused => {
                let (x2, w2, s2) = (&mut fs.rhat[..], &fs.w_r[..], &mut fs.zoh_r);
                self.zoh_advance2(plant, dt, (x_tilde, &fs.w, zoh), (x2, w2, s2));
                return;
            }
            None => self.zoh_advance(plant, dt, x_tilde, &fs.w, zoh),
        }
        if fs.window.is_none() {
            return;
        }
        match &self.dense {
            Some(d) => {
                // r̂ += (Φ − I) r̂.
                zoh.v.iter_mut().for_each(|v| *v = 0.0);
                d.phi.apply_acc(1.0, &fs.rhat, &mut zoh.v);
                for (r, v) in fs.rhat.iter_mut().zip(&zoh.v) {
                    *r += v;
                }
            }
            // Φ r̂ = the update with w = −L C r̂.
            None => unreachable!("the structured update of r̂ runs with x̃'s"),
        }
    }
}

impl FiniteTime {
    /// `out = C x` (p̄).
    #[inline]
    pub(crate) fn c_into(&self, plant: &StackedPlant, x: &[f64], out: &mut [f64]) {
        if let Some(s) = self.dense.as_ref().and_then(|d| d.small.as_ref()) {
            if s.c_into(x, out) {
                return;
            }
        }
        match &self.c_op {
            Some(c) => {
                out.iter_mut().for_each(|v| *v = 0.0);
                c.apply_acc(1.0, x, out);
            }
            None => {
                #[cfg(all(feature = "std", target_arch = "x86_64"))]
                if let Some(c) = &self.blocks.c24 {
                    return c.apply(x, out);
                }
                plant.c_into(x, out)
            }
        }
    }

    /// `out = y − C x` (p̄): [`Self::c_into`]'s numbers subtracted from y.
    #[inline(always)]
    pub(crate) fn output_error(&self, plant: &StackedPlant, x: &[f64], y: &[f64], out: &mut [f64]) {
        if let Some(s) = self.dense.as_ref().and_then(|d| d.small.as_ref()) {
            if s.c_residual(x, y, out) {
                return;
            }
        }
        self.c_into(plant, x, out);
        for (e, y) in out.iter_mut().zip(y) {
            *e = y - *e;
        }
    }

    /// [`zoh_advance`] with the blocks' products (the same operations in the same order).
    #[inline]
    fn zoh_advance(
        &self,
        plant: &StackedPlant,
        dt: f64,
        x: &mut [f64],
        w: &[f64],
        s: &mut ZohScratch,
    ) {
        let bl = &self.blocks;
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        if let Some(h) = &bl.h4 {
            return h.advance(self.taylor, dt, [x], [w], [s]);
        }
        bl.a_tilde_into(plant, x, &mut s.v, &mut s.m);
        for (v, wi) in s.v.iter_mut().zip(w) {
            *v += wi;
        }
        s.acc.copy_from_slice(&s.v);
        for j in (1..=self.taylor).rev() {
            let c = dt / (j + 1) as f64;
            bl.a_tilde_into(plant, &s.acc, &mut s.prod, &mut s.m);
            for ((a, v), pr) in s.acc.iter_mut().zip(&s.v).zip(&s.prod) {
                *a = v + c * pr;
            }
        }
        for (xi, a) in x.iter_mut().zip(&s.acc) {
            *xi += dt * a;
        }
    }

    /// [`Self::zoh_advance`] of two vectors with their inputs, the Horner steps in lockstep.
    #[inline]
    fn zoh_advance2(
        &self,
        plant: &StackedPlant,
        dt: f64,
        (x, w, s): (&mut [f64], &[f64], &mut ZohScratch),
        (x2, w2, s2): (&mut [f64], &[f64], &mut ZohScratch),
    ) {
        let bl = &self.blocks;
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        if let Some(h) = &bl.h4 {
            return h.advance(self.taylor, dt, [x, x2], [w, w2], [s, s2]);
        }
        bl.a_tilde_into2(plant, (x, &mut s.v, &mut s.m), (x2, &mut s2.v, &mut s2.m));
        for (s, w) in [(&mut *s, w), (&mut *s2, w2)] {
            for (v, wi) in s.v.iter_mut().zip(w) {
                *v += wi;
            }
            s.acc.copy_from_slice(&s.v);
        }
        for j in (1..=self.taylor).rev() {
            let c = dt / (j + 1) as f64;
            bl.a_tilde_into2(
                plant,
                (&s.acc, &mut s.prod, &mut s.m),
                (&s2.acc, &mut s2.prod, &mut s2.m),
            );
            for s in [&mut *s, &mut *s2] {
                for ((a, v), pr) in s.acc.iter_mut().zip(&s.v).zip(&s.prod) {
                    *a = v + c * pr;
                }
            }
        }
        for (x, s) in [(x, &*s), (x2, &*s2)] {
            for (xi, a) in x.iter_mut().zip(&s.acc) {
                *xi += dt * a;
            }
        }
    }
}

/// Work space of the exact update: three n̄ vectors and one m vector.
#[derive(Debug, Clone)]
pub(crate) struct ZohScratch {
    v: Vec<f64>,
    acc: Vec<f64>,
    prod: Vec<f64>,
    m: Vec<f64>,
}

impl ZohScratch {
    pub(crate) fn new(n: usize, m: usize) -> Self {
        ZohScratch {
            v: vec![0.0; n],
            acc: vec![0.0; n],
            prod: vec![0.0; n],
            m: vec![0.0; m],
        }
    }
}

/// `x ← e^{Ã dt} x + Γ w` (w held over the sample), as `x += dt ψ(Ã dt)(Ã x + w)` by Horner:
/// `acc = v; acc = v + dt/(j+1) Ã acc` for j = q..1, with `v = Ã x + w`. Allocation-free.
#[inline]
pub(crate) fn zoh_advance(
    plant: &StackedPlant,
    q: usize,
    dt: f64,
    x: &mut [f64],
    w: &[f64],
    s: &mut ZohScratch,
) {
    zoh_psi(plant, q, dt, x, w, s);
    for (xi, a) in x.iter_mut().zip(&s.acc) {
        *xi += dt * a;
    }
}

/// `s.acc = ψ(Ã dt)(Ã x + w)` by Horner (the increment of [`zoh_advance`] is `dt · s.acc`).
#[inline]
fn zoh_psi(plant: &StackedPlant, q: usize, dt: f64, x: &[f64], w: &[f64], s: &mut ZohScratch) {
    plant.a_tilde_into(x, &mut s.v, &mut s.m);
    for (v, wi) in s.v.iter_mut().zip(w) {
        *v += wi;
    }
    s.acc.copy_from_slice(&s.v);
    for j in (1..=q).rev() {
        let c = dt / (j + 1) as f64;
        plant.a_tilde_into(&s.acc, &mut s.prod, &mut s.m);
        for ((a, v), pr) in s.acc.iter_mut().zip(&s.v).zip(&s.prod) {
            *a = v + c * pr;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::PlantBlocks;

    /// Plants of `sizes` states each (2 outputs, 1 input), deterministic entries.
    pub(super) fn plant(sizes: &[usize]) -> StackedPlant {
        let mut seed = 1u64;
        let mut r = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let blocks = sizes
            .iter()
            .map(|&n| PlantBlocks {
                a: DMatrix::from_fn(n, n, |_, _| r()),
                b: DMatrix::from_fn(n, 1, |i, _| if i + 1 == n { 1.0 + r() } else { 0.1 * r() }),
                c: DMatrix::from_fn(2, n, |_, _| r()),
            })
            .collect();
        StackedPlant::new(blocks).unwrap()
    }

    pub(super) fn ramp(n: usize, f: f64) -> Vec<f64> {
        (0..n).map(|i| ((i as f64 + 1.0) * f).sin()).collect()
    }

    /// The step's own products give the plant's numbers bit for bit: the blocks' Ã products
    /// (one vector and two, uniform and mixed sizes, above and below 32 states), C as one
    /// column-form product, and the two-vector pass over L.
    #[test]
    fn the_step_kernels_equal_the_plants_products_bit_for_bit() {
        for sizes in [vec![4; 10], vec![3, 4, 2, 5], vec![7, 3], vec![2; 20]] {
            let pl = plant(&sizes);
            let (n, p) = (pl.n(), pl.p());
            let bl = Blocks::new(&pl);
            let (x, x2) = (ramp(n, 0.7), ramp(n, 1.3));
            let (mut want, mut want2, mut ms) = (vec![0.0; n], vec![0.0; n], vec![0.0; 1]);
            pl.a_tilde_into(&x, &mut want, &mut ms);
            pl.a_tilde_into(&x2, &mut want2, &mut ms);
            let (mut got, mut got2, mut ms2) = (vec![0.0; n], vec![0.0; n], vec![0.0; 1]);
            bl.a_tilde_into(&pl, &x, &mut got, &mut ms);
            assert_eq!(got, want, "{sizes:?}");
            got.iter_mut().for_each(|v| *v = 0.0);
            bl.a_tilde_into2(&pl, (&x, &mut got, &mut ms), (&x2, &mut got2, &mut ms2));
            assert_eq!((&got, &got2), (&want, &want2), "{sizes:?}");
            if n < DENSE_BELOW {
                let c = num::DenseOp::new(&pl.c_dense());
                let (mut want, mut got) = (vec![0.0; p], vec![0.0; p]);
                pl.c_into(&x, &mut want);
                c.apply_acc(1.0, &x, &mut got);
                assert_eq!(got, want, "{sizes:?}");
            }
            let l = DMatrix::from_fn(n, p, |i, j| ((i * 3 + j) as f64 * 0.37).cos());
            let op = num::DenseOp::new(&l);
            let (e, c) = (ramp(p, 0.9), ramp(p, 0.4));
            let (mut w, mut wr) = (ramp(n, 0.2), vec![0.0; n]);
            let (mut w1, mut wr1) = (w.clone(), wr.clone());
            op.apply_acc(1.0, &e, &mut w1);
            op.apply_acc(-1.0, &c, &mut wr1);
            op.apply_acc2(1.0, &e, &mut w, -1.0, &c, &mut wr);
            assert_eq!((w, wr), (w1, wr1), "{sizes:?}");
        }
    }
}

#[cfg(test)]
mod prebuilt_tests {
    use super::*;
    use crate::model::PlantBlocks;

    fn setup() -> (StackedPlant, DMatrix<f64>) {
        let blocks = (0..3)
            .map(|k| PlantBlocks {
                a: DMatrix::from_fn(3, 3, |i, j| if j == i + 1 { 1.0 } else { -0.1 * k as f64 }),
                b: DMatrix::from_fn(3, 1, |i, _| if i == 2 { 1.0 } else { 0.0 }),
                c: DMatrix::from_fn(1, 3, |_, j| [1.0, 0.0, 0.5][j]),
            })
            .collect();
        let pl = StackedPlant::new(blocks).unwrap();
        let l = DMatrix::from_fn(pl.n(), pl.p(), |i, j| if i / 3 == j { 2.0 } else { 0.0 });
        (pl, l)
    }

    /// Prebuilt gains are used only for the same model and window (K, Δ, floor), and give the
    /// same estimator as computing them: marked gains show which were taken.
    #[test]
    fn prebuilt_window_gains_are_used_only_where_they_match() {
        let (pl, l) = setup();
        let dt = 1e-3;
        let w = |window, floor| Window {
            window,
            spacing: 2,
            floor,
            residual_tol: f64::INFINITY,
            error_bound: f64::INFINITY,
        };
        let windows = [w(10, 1e-6), w(40, 0.0)];
        let bound = Profile::Constant(1.0);
        let plain = FiniteTime::new(&pl, &l, dt, &windows, bound.clone()).unwrap();
        let model = ErrorModel::new(&pl, &l, dt).unwrap();
        let pre: Vec<WindowGains> = windows.iter().map(|w| model.window(*w).unwrap()).collect();
        let with = FiniteTime::new_with(&pl, &l, dt, &windows, bound.clone(), pre.clone()).unwrap();
        for (a, b) in plain.windows().iter().zip(with.windows()) {
            assert_eq!(a.blocks, b.blocks);
            assert_eq!(a.spec, b.spec);
        }
        // Marked (the first block's first entry set to 7): taken where K, Δ, floor and the model
        // match; another floor, or another L, is computed afresh.
        let marked = |mut g: WindowGains| {
            g.blocks[0][0] = 7.0;
            g
        };
        let pre_m: Vec<WindowGains> = pre.into_iter().map(marked).collect();
        let tol = [
            Window {
                residual_tol: 3.0,
                error_bound: 2.0,
                ..windows[0]
            },
            windows[1],
        ];
        let got = FiniteTime::new_with(&pl, &l, dt, &tol, bound.clone(), pre_m.clone()).unwrap();
        assert_eq!(got.windows()[0].blocks[0][0], 7.0);
        assert_eq!(got.windows()[0].spec, tol[0]);
        assert_eq!(got.windows()[1].blocks[0][0], 7.0);
        let other_floor = [w(10, 2e-6), windows[1]];
        let got =
            FiniteTime::new_with(&pl, &l, dt, &other_floor, bound.clone(), pre_m.clone()).unwrap();
        assert_ne!(got.windows()[0].blocks[0][0], 7.0);
        assert_eq!(got.windows()[1].blocks[0][0], 7.0);
        let l2 = &l * 1.5;
        let got = FiniteTime::new_with(&pl, &l2, dt, &windows, bound, pre_m).unwrap();
        assert!(got.windows().iter().all(|g| g.blocks[0][0] != 7.0));
    }
}
