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
    x: Vec<f64>,
    xn: Vec<f64>,
}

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
            x: x0.to_vec(),
            xn: vec![0.0; n],
        };
        if dt.rows() == 1 {
            let mut dd = vec![0.0; n];
            sim.apply_delta(&dt.values, &mut dd);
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
        &self.x
    }

    /// `y = C x` (p̄).
    #[inline]
    pub fn output(&self, y: &mut [f64]) {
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

#[inline(always)]
fn dot_rm(a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        s += x * y;
    }
    s
}
