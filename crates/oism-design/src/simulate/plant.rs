//! The plant simulator (docs/method.md §5.2): each plant advanced *exactly* over a sample by its
//! matrix exponential, with a zero-order hold on u, γ and d.
//!
//! Per plant, once: `exp([[A_a, B_a, I], [0, 0, 0]]·dt) = [[Φ_a, Γ_a, Δ_a], [0, I, 0], [0, 0, I]]`
//! (Van Loan), then `x_a ← Φ_a x_a + Γ_a (u + γ) + Δ_a d_a` at every sample.
use nalgebra::DMatrix;
use oism_core::{Controller, Error, Result};

// ---------------------------------------------------------------------------------------------
// The exact discretisation.

/// The zero-order-hold discretisation of one plant.
#[derive(Clone, Debug)]
pub struct Discrete {
    /// Φ = e^{A dt}.
    pub phi: DMatrix<f64>,
    /// Γ = ∫_0^dt e^{A s} ds B.
    pub gamma_u: DMatrix<f64>,
    /// Δ = ∫_0^dt e^{A s} ds.
    pub gamma_d: DMatrix<f64>,
}

/// Van Loan: `exp([[A, B, I], [0, 0, 0]]·dt)` by nalgebra's matrix exponential.
pub fn discretise(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64) -> Discrete {
    let (n, m) = (a.nrows(), b.ncols());
    let s = 2 * n + m;
    let mut big = DMatrix::zeros(s, s);
    big.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
    big.view_mut((0, n), (n, m)).copy_from(&(b * dt));
    for i in 0..n {
        big[(i, n + m + i)] = dt;
    }
    let e = big.exp();
    Discrete {
        phi: e.view((0, 0), (n, n)).into_owned(),
        gamma_u: e.view((0, n), (n, m)).into_owned(),
        gamma_d: e.view((0, n + m), (n, n)).into_owned(),
    }
}

/// The stacked plants advanced exactly over one sample (docs/method.md §5.2), allocation-free:
/// per plant `x_a ← Φ_a x_a + Γ_a (u + γ) + Δ_a d_a` with the matrices of [`discretise`]
/// stored row-major, and `y = C x` block by block. `Δ_a d_a` is precomputed when d is constant.
#[derive(Clone, Debug)]
pub struct PlantSim {
    n: usize,
    xo: Vec<usize>,
    yo: Vec<usize>,
    /// Per plant: Φ (n_a×n_a), Γ (n_a×m), Δ (n_a×n_a), C (p_a×n_a), row-major (Γ for the
    /// column-form product).
    phi: Vec<Vec<f64>>,
    gam: Vec<oism_core::num::DenseOp>,
    del: Vec<Vec<f64>>,
    c: Vec<Vec<f64>>,
    /// `Δ d` for a constant d (None: d is time-varying).
    del_d: Option<Vec<f64>>,
    /// The fused layout for small plants (all n_a ≤ [`FUSED_MAX`]) and a constant d: per plant,
    /// the rows `[Φ_i | Γ_i | (Δ d)_i]` (n_a + m + 1 numbers each), then C_a row-major, one
    /// contiguous run; empty otherwise (the block-by-block path).
    fused: Vec<f64>,
    /// y = C x of the current x, kept up to date by the fused path.
    y: Vec<f64>,
    /// `(n_a, p_a)` when the fused layout holds plants all of one size.
    uniform: Option<(usize, usize)>,
    m: usize,
    /// p̄ (`y` is longer on the vector path).
    p: usize,
    /// The uniform fused path in AVX2 vectors (x, xn and y then have 4 numbers of room at the
    /// end: a plant's vector store reaches past its block).
    #[cfg(target_arch = "x86_64")]
    lanes: Option<Lanes>,
    x: Vec<f64>,
    xn: Vec<f64>,
}

/// [`fused_block`] for plants all of one size (n_a ≤ 4, p_a ≤ 4), the rows of a plant one per
/// lane: `((0 + Φ_·0 x_0) + …) + Γ_·k (u + γ)_k … + (Δ d)_·`, then `C x` the same way, lane
/// by lane the scalar kernel's operations in its order (no fused multiply-add), so its numbers.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Debug)]
struct Lanes {
    simd: pulp::x86::V3,
    na: usize,
    pa: usize,
    /// Per plant: the columns of Φ (n_a), of Γ (m), Δ d, then of C (n_a), each in 4 lanes
    /// (zero-padded).
    cols: Vec<pulp::f64x4>,
}

#[cfg(target_arch = "x86_64")]
impl Lanes {
    fn new(fused: &[f64], np: usize, na: usize, pa: usize, m: usize) -> Option<Self> {
        let simd = pulp::x86::V3::try_new()?;
        if na > 4 || pa > 4 || m > 3 || np == 0 {
            return None;
        }
        let (w, stride) = (na + m + 1, na * (na + m + 1) + pa * na);
        let mut cols = vec![];
        for blk in fused.chunks_exact(stride).take(np) {
            let (rows, c) = blk.split_at(na * w);
            for j in 0..na + m + 1 {
                let mut v = [0.0; 4];
                for (i, vi) in v.iter_mut().enumerate().take(na) {
                    *vi = rows[i * w + j];
                }
                cols.push(pulp::cast(v));
            }
            for j in 0..na {
                let mut v = [0.0; 4];
                for (i, vi) in v.iter_mut().enumerate().take(pa) {
                    *vi = c[i * na + j];
                }
                cols.push(pulp::cast(v));
            }
        }
        Some(Lanes { simd, na, pa, cols })
    }
}

#[cfg(target_arch = "x86_64")]
struct LanesJob<'a> {
    l: &'a Lanes,
    x: &'a [f64],
    xn: &'a mut [f64],
    y: &'a mut [f64],
    ug: &'a [f64],
}

#[cfg(target_arch = "x86_64")]
impl pulp::WithSimd for LanesJob<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        macro_rules! arms {
            ($(($na:literal, $m:literal)),*) => {
                match (self.l.na, self.ug.len()) {
                    $( ($na, $m) => self.run::<$na, $m>(), )*
                    _ => unreachable!("n_a ≤ 4, m ≤ 3"),
                }
            };
        }
        arms!(
            (1, 1),
            (2, 1),
            (3, 1),
            (4, 1),
            (1, 2),
            (2, 2),
            (3, 2),
            (4, 2),
            (1, 3),
            (2, 3),
            (3, 3),
            (4, 3)
        )
    }
}

#[cfg(target_arch = "x86_64")]
impl LanesJob<'_> {
    #[inline(always)]
    fn run<const NA: usize, const M: usize>(self) {
        use pulp::{f64x4, Simd};
        let s = self.l.simd;
        let pa = self.l.pa;
        let ug: &[f64; M] = self.ug.try_into().expect("m inputs");
        let stride = 2 * NA + M + 1;
        let zero = s.splat_f64s(0.0);
        let mac = |acc: f64x4, c: f64x4, v: f64| s.add_f64s(acc, s.mul_f64s(c, s.splat_f64s(v)));
        for (a, c) in self.l.cols.chunks_exact(stride).enumerate() {
            let xa: &[f64; NA] = self.x[a * NA..(a + 1) * NA].try_into().expect("block");
            let mut v = zero;
            for j in 0..NA {
                v = mac(v, c[j], xa[j]);
            }
            for k in 0..M {
                v = mac(v, c[NA + k], ug[k]);
            }
            let xs: [f64; 4] = pulp::cast(s.add_f64s(v, c[NA + M]));
            self.xn[a * NA..a * NA + 4].copy_from_slice(&xs);
            let mut w = zero;
            for j in 0..NA {
                w = mac(w, c[NA + M + 1 + j], xs[j]);
            }
            let ys: [f64; 4] = pulp::cast(w);
            self.y[a * pa..a * pa + 4].copy_from_slice(&ys);
        }
    }
}

/// The largest plant the fused per-sample kernel takes (fixed-size rows up to it; m ≤ 3).
pub const FUSED_MAX: usize = 6;

impl PlantSim {
    /// The discretised plants of a controller at its sample time, from the true `x0` (n̄).
    pub fn new(ctrl: &Controller, x0: &[f64]) -> Result<Self> {
        Self::with_plant(ctrl, ctrl.plant(), x0)
    }

    /// As [`Self::new`], with true plants that differ from the controller's model (same sizes).
    pub fn with_plant(
        ctrl: &Controller,
        plant: &oism_core::StackedPlant,
        x0: &[f64],
    ) -> Result<Self> {
        let n = plant.n();
        if n != ctrl.n() || plant.p() != ctrl.p() || plant.m() != ctrl.m() {
            return Err(Error::shape(
                "plant",
                format!("n̄ = {}, p̄ = {}, m = {}", ctrl.n(), ctrl.p(), ctrl.m()),
                format!("n̄ = {n}, p̄ = {}, m = {}", plant.p(), plant.m()),
            ));
        }
        if x0.len() != n {
            return Err(Error::shape(
                "x0",
                format!("({n},)"),
                format!("({},)", x0.len()),
            ));
        }
        oism_core::error::check_finite("x0", x0)?;
        if !oism_core::num::norm(x0).is_finite() {
            return Err(Error::value(
                "x0",
                "its norm overflows (entries too large for floating point)",
            ));
        }
        let rm = oism_core::num::row_major;
        let (mut phi, mut gam, mut del, mut c) = (vec![], vec![], vec![], vec![]);
        for b in plant.blocks() {
            let ds = discretise(&b.a, &b.b, ctrl.dt());
            phi.push(rm(&ds.phi));
            gam.push(oism_core::num::DenseOp::new(&ds.gamma_u));
            del.push(rm(&ds.gamma_d));
            c.push(rm(&b.c));
        }
        let dt = &ctrl.config().d;
        let mut sim = PlantSim {
            n,
            xo: plant.x_offsets().to_vec(),
            yo: plant.y_offsets().to_vec(),
            phi,
            gam,
            del,
            c,
            del_d: None,
            fused: vec![],
            y: vec![0.0; plant.p()],
            uniform: None,
            m: plant.m(),
            p: plant.p(),
            #[cfg(target_arch = "x86_64")]
            lanes: None,
            x: x0.to_vec(),
            xn: vec![0.0; n],
        };
        if dt.rows() == 1 {
            let mut dd = vec![0.0; n];
            sim.apply_delta(&dt.values, &mut dd);
            let sizes_ok =
                sim.m <= 3 && (0..sim.phi.len()).all(|a| sim.xo[a + 1] - sim.xo[a] <= FUSED_MAX);
            if sizes_ok {
                // One pass over memory per sample: Φ, Γ, Δd and C of each plant side by side.
                let m = sim.m;
                for (a, b) in plant.blocks().iter().enumerate() {
                    let (o, na) = (sim.xo[a], sim.xo[a + 1] - sim.xo[a]);
                    let ds = discretise(&b.a, &b.b, ctrl.dt());
                    for i in 0..na {
                        sim.fused.extend((0..na).map(|j| ds.phi[(i, j)]));
                        sim.fused.extend((0..m).map(|k| ds.gamma_u[(i, k)]));
                        sim.fused.push(dd[o + i]);
                    }
                    sim.fused.extend_from_slice(&sim.c[a]);
                }
                let mut y = vec![0.0; plant.p()];
                sim.output_blocks(&mut y);
                sim.y = y;
                let size = |a: usize| (sim.xo[a + 1] - sim.xo[a], sim.yo[a + 1] - sim.yo[a]);
                let np = sim.phi.len();
                // (p_a ≥ 1: chunks of y.)
                sim.uniform = (np > 0 && size(0).1 > 0 && (1..np).all(|a| size(a) == size(0)))
                    .then(|| size(0));
                #[cfg(target_arch = "x86_64")]
                if let Some((na, pa)) = sim.uniform {
                    sim.lanes = Lanes::new(&sim.fused, np, na, pa, m);
                    if sim.lanes.is_some() {
                        // Room for the last plant's 4-lane stores.
                        sim.x.resize(n + 4, 0.0);
                        sim.xn.resize(n + 4, 0.0);
                        sim.y.resize(plant.p() + 4, 0.0);
                    }
                }
            }
            sim.del_d = Some(dd);
        }
        Ok(sim)
    }

    fn apply_delta(&self, d: &[f64], out: &mut [f64]) {
        for (a, del) in self.del.iter().enumerate() {
            let (o, na) = (self.xo[a], self.xo[a + 1] - self.xo[a]);
            for i in 0..na {
                out[o + i] = dot_rm(&del[i * na..(i + 1) * na], &d[o..o + na]);
            }
        }
    }

    /// The true state.
    pub fn x(&self) -> &[f64] {
        &self.x[..self.n]
    }

    /// `y = C x` (p̄).
    #[inline]
    pub fn output(&self, y: &mut [f64]) {
        if self.fused.is_empty() {
            self.output_blocks(y);
        } else {
            y.copy_from_slice(&self.y[..self.p]);
        }
    }

    /// `y = C x` in place when the fused path keeps it (no copy), else None ([`Self::output`]).
    #[inline]
    pub fn output_ref(&self) -> Option<&[f64]> {
        (!self.fused.is_empty()).then_some(&self.y[..self.p])
    }

    fn output_blocks(&self, y: &mut [f64]) {
        for (a, c) in self.c.iter().enumerate() {
            let (o, na) = (self.xo[a], self.xo[a + 1] - self.xo[a]);
            let (oy, pa) = (self.yo[a], self.yo[a + 1] - self.yo[a]);
            oism_core::num::block_mv(c, &self.x[o..o + na], &mut y[oy..oy + pa]);
        }
    }

    /// One exact sample with `u + γ` (m) held and the known input `d` (n̄; ignored when d is
    /// constant, whose `Δ d` is precomputed).
    #[inline]
    pub fn advance(&mut self, ug: &[f64], d: &[f64]) {
        use oism_core::num::{block_mv, mat_vec_acc};
        if !self.fused.is_empty() {
            return self.advance_fused(ug);
        }
        debug_assert_eq!(
            ug.len(),
            self.gam.first().map_or(0, |g| g.len() / self.xo[1])
        );
        for a in 0..self.phi.len() {
            let (o, e) = (self.xo[a], self.xo[a + 1]);
            let out = &mut self.xn[o..e];
            block_mv(&self.phi[a], &self.x[o..e], out);
            self.gam[a].apply_acc(1.0, ug, out);
            match &self.del_d {
                Some(dd) => out.iter_mut().zip(&dd[o..e]).for_each(|(v, dv)| *v += dv),
                None => mat_vec_acc(1.0, &self.del[a], &d[o..e], out),
            }
        }
        std::mem::swap(&mut self.x, &mut self.xn);
        debug_assert_eq!(self.x.len(), self.n);
    }
}

impl PlantSim {
    /// [`Self::advance`] on the fused layout, with `y = C x` of the new state: the same
    /// operations in the same order as the block-by-block path (`Φ_i x` from 0, then
    /// `+ Γ_ik (u + γ)_k` by k, then `+ (Δ d)_i`; `C_a x_a` from 0), so the same numbers.
    fn advance_fused(&mut self, ug: &[f64]) {
        #[cfg(target_arch = "x86_64")]
        if let Some(l) = &self.lanes {
            let job = LanesJob {
                l,
                x: &self.x,
                xn: &mut self.xn,
                y: &mut self.y,
                ug,
            };
            pulp::Simd::vectorize(l.simd, job);
            return std::mem::swap(&mut self.x, &mut self.xn);
        }
        match self.m {
            1 => self.advance_fused_m::<1>(ug),
            2 => self.advance_fused_m::<2>(ug),
            _ => self.advance_fused_m::<3>(ug),
        }
    }

    #[inline(always)]
    fn advance_fused_m<const M: usize>(&mut self, ug: &[f64]) {
        let ug: &[f64; M] = ug.try_into().expect("m inputs");
        if let Some((na, pa)) = self.uniform {
            return match na {
                1 => self.advance_uniform::<1, M>(ug, pa),
                2 => self.advance_uniform::<2, M>(ug, pa),
                3 => self.advance_uniform::<3, M>(ug, pa),
                4 => self.advance_uniform::<4, M>(ug, pa),
                5 => self.advance_uniform::<5, M>(ug, pa),
                _ => self.advance_uniform::<6, M>(ug, pa),
            };
        }
        let mut off = 0;
        for a in 0..self.xo.len() - 1 {
            let (o, e) = (self.xo[a], self.xo[a + 1]);
            let (oy, ey) = (self.yo[a], self.yo[a + 1]);
            let (fused, x, y) = (&self.fused[off..], &mut self.x[o..e], &mut self.y[oy..ey]);
            off += match e - o {
                1 => fused_block::<1, M>(fused, x, y, ug),
                2 => fused_block::<2, M>(fused, x, y, ug),
                3 => fused_block::<3, M>(fused, x, y, ug),
                4 => fused_block::<4, M>(fused, x, y, ug),
                5 => fused_block::<5, M>(fused, x, y, ug),
                _ => fused_block::<6, M>(fused, x, y, ug),
            };
        }
    }

    /// All plants of one size (n_a, p_a): the blocks side by side in equal strides, one size
    /// dispatch a sample instead of one a plant (p_a ≤ 3 fixed at compile time too).
    #[inline(always)]
    fn advance_uniform<const NA: usize, const M: usize>(&mut self, ug: &[f64; M], pa: usize) {
        match pa {
            1 => self.advance_uniform_p::<NA, M, 1>(ug, 1),
            2 => self.advance_uniform_p::<NA, M, 2>(ug, 2),
            3 => self.advance_uniform_p::<NA, M, 3>(ug, 3),
            _ => self.advance_uniform_p::<NA, M, 0>(ug, pa),
        }
    }

    /// [`Self::advance_uniform`] with `PA = p_a` (0: p_a known at run time only).
    #[inline(always)]
    fn advance_uniform_p<const NA: usize, const M: usize, const PA: usize>(
        &mut self,
        ug: &[f64; M],
        pa: usize,
    ) {
        let pa = if PA == 0 { pa } else { PA };
        let stride = NA * (NA + M + 1) + pa * NA;
        for ((rows, x), y) in self
            .fused
            .chunks_exact(stride)
            .zip(self.x.chunks_exact_mut(NA))
            .zip(self.y.chunks_exact_mut(pa))
        {
            fused_block::<NA, M>(rows, x, y, ug);
        }
    }
}

/// One plant of [`PlantSim::advance_fused`]: `rows` starts with its n_a rows
/// `[Φ_i | Γ_i | (Δ d)_i]` and C_a; returns the numbers used.
#[inline(always)]
fn fused_block<const NA: usize, const M: usize>(
    rows: &[f64],
    x: &mut [f64],
    y: &mut [f64],
    ug: &[f64; M],
) -> usize {
    let w = NA + M + 1;
    let (state, c) = rows.split_at(NA * w);
    let xa: [f64; NA] = (&*x).try_into().expect("block");
    let mut xn = [0.0f64; NA];
    for (xi, r) in xn.iter_mut().zip(state.chunks_exact(w)) {
        let (phi, rest) = r.split_first_chunk::<NA>().expect("row");
        let (gam, dd) = rest.split_first_chunk::<M>().expect("row");
        let mut s = 0.0;
        for j in 0..NA {
            s += phi[j] * xa[j];
        }
        for k in 0..M {
            s += gam[k] * ug[k];
        }
        *xi = s + dd[0];
    }
    x.copy_from_slice(&xn);
    let pa = y.len();
    for (yi, cr) in y.iter_mut().zip(c[..pa * NA].chunks_exact(NA)) {
        let cr: &[f64; NA] = cr.try_into().expect("row");
        let mut s = 0.0;
        for j in 0..NA {
            s += cr[j] * xn[j];
        }
        *yi = s;
    }
    NA * w + pa * NA
}

#[inline(always)]
fn dot_rm(a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        s += x * y;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{examples, minmax_lq, Bound, ControllerSpec, MinMaxOptions};
    use nalgebra::DVector;

    /// The AVX2 lanes give the scalar fused kernel's numbers bit for bit (the §6 plants: n_a = 3,
    /// p_a = 2, m = 1; and the random family's n_a = 4, m = 1).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn lanes_are_the_fused_kernel_bit_for_bit() {
        let (fam, _) = crate::testing::random_system(3, 5, 4, 2, 1, None, -0.5);
        for sys in [examples::paper_system(), fam] {
            let x0v: Vec<f64> = (0..sys.n()).map(|i| 0.3 * i as f64 - 1.0).collect();
            let des = minmax_lq(
                &sys,
                &DVector::from_column_slice(&x0v),
                1.0,
                &MinMaxOptions::default(),
            )
            .unwrap();
            let (ctrl, _) = ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-3)
                .from_design(&des)
                .unwrap();
            let mut fast = PlantSim::new(&ctrl, &x0v).unwrap();
            if fast.lanes.is_none() {
                assert!(
                    pulp::x86::V3::try_new().is_none(),
                    "lanes whenever AVX2 is there"
                );
                return;
            }
            let mut slow = fast.clone();
            slow.lanes = None;
            let d = ctrl.config().d.values.clone();
            let (mut yf, mut ys) = (vec![0.0; sys.p()], vec![0.0; sys.p()]);
            for k in 0..50 {
                let ug = [(0.37 * k as f64).sin() * 3.0];
                fast.advance(&ug, &d);
                slow.advance(&ug, &d);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(fast.x()), bits(slow.x()), "x, step {k}");
                fast.output(&mut yf);
                slow.output(&mut ys);
                assert_eq!(bits(&yf), bits(&ys), "y, step {k}");
            }
        }
    }

    /// The fused layout advances and observes the plants as `Φ x + Γ (u + γ) + Δ d`, `C x`
    /// block by block (the formula of [`discretise`], evaluated here with nalgebra).
    #[test]
    fn fused_update_is_the_exact_discretisation() {
        let sys = examples::paper_system();
        let des = minmax_lq(&sys, &examples::paper_x0(), 1.0, &MinMaxOptions::default()).unwrap();
        let (ctrl, _) = ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-3)
            .from_design(&des)
            .unwrap();
        let x0: Vec<f64> = (0..sys.n()).map(|i| 0.3 * i as f64 - 1.0).collect();
        let mut sim = PlantSim::new(&ctrl, &x0).unwrap();
        assert!(
            !sim.fused.is_empty(),
            "§6 (n_a = 3, m = 1, constant d) takes the fused path"
        );
        let d = ctrl.config().d.values.clone();
        let mut x = DVector::from_column_slice(&x0);
        let mut y = vec![0.0; sys.p()];
        for k in 0..5 {
            let ug = [0.7 - 0.4 * k as f64];
            sim.advance(&ug, &d);
            let mut next = x.clone();
            for (a, b) in ctrl.plant().blocks().iter().enumerate() {
                let (o, e) = (sim.xo[a], sim.xo[a + 1]);
                let ds = discretise(&b.a, &b.b, ctrl.dt());
                let xa = x.rows(o, e - o).into_owned();
                let da = DVector::from_column_slice(&d[o..e]);
                let v = &ds.phi * xa + &ds.gamma_u * ug[0] + &ds.gamma_d * da;
                next.rows_mut(o, e - o).copy_from(&v);
            }
            x = next;
            let diff = (DVector::from_column_slice(sim.x()) - &x).amax();
            assert!(diff <= 1e-13 * x.amax().max(1.0), "step {k}: {diff:e}");
            sim.output(&mut y);
            let mut yref = vec![0.0; sys.p()];
            sim.output_blocks(&mut yref);
            assert_eq!(y, yref, "step {k}: the kept y is C x of the current x");
        }
    }
}
