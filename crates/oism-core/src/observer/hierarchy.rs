//! The paper's hierarchy of sliding-mode levels (paper eqs. (35)–(37), (47), (49);
//! docs/method.md §3.3), for any observability index l. With [`Injection::UnitVector`] it is the
//! paper's observer; [`Injection::SuperTwisting`] runs the same levels with another injection
//! (see `super_twisting`).
//!
//! ```text
//! x_a^k' = Ã^k x̃ + Ã^{k−1} F + E v^k,         E = L̄ (C L̄)⁻¹
//! s^k    = y − C x_a^1                            (k = 1)
//! s^k    = v̄^{k−1} + C Ã^{k−1} x̃ − C x_a^k     (k > 1)
//! v^k    = M_k(t) unit(s^k)
//! τ v̄^k' + v̄^k = v^k                             (the paper's filter, eq. (49))
//! x̂ = x̃ + H⁺ [y − C x̃; v̄^1; …; v̄^l]          (eq. (47))
//! ```
//!
//! **Realisation.** Only `C x_a^k` enters `s^k`, and `C E = I`, so the hierarchy is realised in
//! output coordinates `ζ^k := C x_a^k` (p̄ numbers per level instead of n̄):
//! `ζ^k' = C Ã^k x̃ + C Ã^{k−1} F + v^k`. In exact arithmetic this is the paper's observer for every
//! choice of L̄ (L̄ drops out); in floating point it makes `s^k(0) = 0` hold *exactly*:
//! `ζ^1(0) = y(0)` and `ζ^k(0) = C Ã^{k−1} x̃(0)` (i.e. `x_a^1(0) = E y(0)`,
//! `x_a^k(0) = Ã^{k−1} x̃(0)`), computed by the same kernels as in the step. The powers
//! `Ã^k x̃`, `Ã^{k−1} F` are applied as repeated structured products, never as matrices.
//!
//! **Filters** ([`ObserverConfig::filter_order`]): the paper's first-order filter (`1`), or `q`
//! cascaded first-order stages of time constant τ/q each (default `2`). A ±M switching signal
//! leaves a ripple of about `M·dt/τ` after one stage and about `M·(dt/τ)^q`-ish after q stages,
//! while the lag on a moving `v_eq` stays about `τ·|v_eq'|` (docs/observer.md). With
//! [`ObserverConfig::lag_compensation`] the estimate is `q w_{q−1} − (q−1) w_q`.
//!
//! [`Injection::UnitVector`]: super::Injection::UnitVector
//! [`Injection::SuperTwisting`]: super::Injection::SuperTwisting
//! [`ObserverConfig::filter_order`]: super::ObserverConfig::filter_order
//! [`ObserverConfig::lag_compensation`]: super::ObserverConfig::lag_compensation
use super::ObserverConfig;
use crate::gains::Profile;
use crate::model::StackedPlant;
use crate::num;
use alloc::{vec, vec::Vec};
use nalgebra::DVector;

/// The injection of each level: what `v^k` is, what the filters take, what integrates.
pub(super) trait LevelInjection {
    /// `v^k` (level `i = k − 1`) from `s^k`.
    fn inject(&self, i: usize, t: f64, s: &DVector<f64>, v: &mut DVector<f64>);
    /// The input of level i's filter (`v^k` itself by default).
    fn filter_input<'a>(&'a self, _i: usize, v: &'a DVector<f64>) -> &'a DVector<f64> {
        v
    }
    /// After the filters: the injection's own integrators, if any (`tmp` has p̄ numbers).
    fn integrate(
        &mut self,
        _i: usize,
        _t: f64,
        _dt: f64,
        _s: &DVector<f64>,
        _tmp: &mut DVector<f64>,
    ) {
    }
    /// The estimate of `v_eq^k` without filter stages.
    fn unfiltered<'a>(&'a self, _i: usize, v: &'a DVector<f64>) -> &'a DVector<f64> {
        v
    }
}

/// The paper's `v^k = M_k(t) unit(s^k)`.
pub(super) struct UnitVector<'a> {
    /// `M_k(t)`, l entries or one.
    pub(super) gains: &'a [Profile],
}

impl LevelInjection for UnitVector<'_> {
    #[inline]
    fn inject(&self, i: usize, t: f64, s: &DVector<f64>, v: &mut DVector<f64>) {
        let mk = ObserverConfig::gain(self.gains, i, t);
        num::unit_into(s.as_slice(), mk, v.as_mut_slice());
    }
}

/// The levels' state: ζ^k, the filter stages, s^k, v^k and the estimates of `v_eq^k`.
#[derive(Debug, Clone)]
pub(super) struct HierarchyState {
    /// ζ^k = C x_a^k, l × p̄.
    pub(super) zeta: Vec<DVector<f64>>,
    /// Filter stages per level, l × order × p̄ (the last stage is v̄^k).
    filt: Vec<Vec<DVector<f64>>>,
    /// The estimates of the equivalent injections, l × p̄ (what enters V and s^{k+1}).
    pub(super) est: Vec<DVector<f64>>,
    /// Last s^k and v^k (l × p̄).
    pub(super) sk: Vec<DVector<f64>>,
    vk: Vec<DVector<f64>>,
    // Work space.
    pow_f: Vec<DVector<f64>>,
    tmp_p: DVector<f64>,
    tmp_n: DVector<f64>,
}

impl HierarchyState {
    /// `ζ^1(0) = y_o(0)`, `ζ^k(0) = C Ã^{k−1} x̃(0)` (from `pow_x[k] = Ã^k x̃(0)`), filters zero,
    /// so that every `s^k(0) = 0` exactly.
    pub(super) fn new(
        plant: &StackedPlant,
        order: usize,
        y0: &DVector<f64>,
        pow_x: &[DVector<f64>],
    ) -> Self {
        let (n, p, l) = (plant.n(), plant.p(), plant.observability_index());
        let mut h = HierarchyState {
            zeta: vec![DVector::zeros(p); l],
            filt: vec![vec![DVector::zeros(p); order]; l],
            est: vec![DVector::zeros(p); l],
            sk: vec![DVector::zeros(p); l],
            vk: vec![DVector::zeros(p); l],
            pow_f: vec![DVector::zeros(n); l],
            tmp_p: DVector::zeros(p),
            tmp_n: DVector::zeros(n),
        };
        h.zeta[0].copy_from(y0);
        for k in 2..=l {
            plant.mul_c(&pow_x[k - 1], &mut h.tmp_p);
            h.zeta[k - 1].copy_from(&h.tmp_p);
        }
        h
    }

    /// One explicit Euler step of ζ^k, the filters and the injection's integrators; `pow_x[k]`
    /// is `Ã^k x̃` (k = 1..=l), `tmp_m` work space of m̄ numbers.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn advance<I: LevelInjection>(
        &mut self,
        inj: &mut I,
        plant: &StackedPlant,
        cfg: &ObserverConfig,
        pow_x: &[DVector<f64>],
        tmp_m: &mut DVector<f64>,
        t: f64,
        dt: f64,
        y_o: &DVector<f64>,
        f_o: &DVector<f64>,
    ) {
        let (p, l) = (plant.p(), plant.observability_index());
        let st = self;
        // Ã^{k−1} F for k ≥ 2 (k = 1 reads F itself).
        if l >= 2 {
            st.pow_f[0].as_mut_slice().copy_from_slice(f_o.as_slice());
            for k in 1..l {
                let (lo, hi) = st.pow_f.split_at_mut(k);
                plant.mul_a_tilde(&lo[k - 1], &mut hi[0], tmp_m);
            }
        }
        // Sliding variables and injections, all from the values at this sample.
        for k in 1..=l {
            let i = k - 1;
            if k == 1 {
                for ((s, y), z) in st.sk[0]
                    .as_mut_slice()
                    .iter_mut()
                    .zip(y_o.as_slice())
                    .zip(st.zeta[0].as_slice())
                {
                    *s = y - z;
                }
            } else {
                plant.mul_c(&pow_x[k - 1], &mut st.tmp_p);
                let vb = st.est[i - 1].as_slice();
                for (((s, v), c), z) in st.sk[i]
                    .as_mut_slice()
                    .iter_mut()
                    .zip(vb)
                    .zip(st.tmp_p.as_slice())
                    .zip(st.zeta[i].as_slice())
                {
                    *s = (v + c) - z;
                }
            }
            inj.inject(i, t, &st.sk[i], &mut st.vk[i]);
        }
        // ζ^k += dt (C Ã^k x̃ + C Ã^{k−1} F + v^k).
        for k in 1..=l {
            let i = k - 1;
            // C (Ã^k x̃ + Ã^{k−1} F) as one product.
            let fk = if k == 1 { f_o } else { &st.pow_f[k - 1] };
            for (t, (a, b)) in st
                .tmp_n
                .as_mut_slice()
                .iter_mut()
                .zip(pow_x[k].as_slice().iter().zip(fk.as_slice()))
            {
                *t = a + b;
            }
            plant.c_into(st.tmp_n.as_slice(), st.tmp_p.as_mut_slice());
            for ((z, c), v) in st.zeta[i]
                .as_mut_slice()
                .iter_mut()
                .zip(st.tmp_p.as_slice())
                .zip(st.vk[i].as_slice())
            {
                *z += dt * (c + v);
            }
        }
        // Filters: the input of level k is the injection's (v^k, or w^k for super-twisting);
        // stages are updated last to first so that each uses its predecessor's value at this
        // sample.
        let q = cfg.filter_order;
        if q > 0 {
            let a = dt / (cfg.tau / q as f64);
            for i in 0..l {
                for stg in (0..q).rev() {
                    let (lo, hi) = st.filt[i].split_at_mut(stg);
                    let input = if stg > 0 {
                        &lo[stg - 1]
                    } else {
                        inj.filter_input(i, &st.vk[i])
                    };
                    for (o, x) in hi[0].as_mut_slice().iter_mut().zip(input.as_slice()) {
                        *o += a * (x - *o);
                    }
                }
            }
        }
        for i in 0..l {
            inj.integrate(i, t, dt, &st.sk[i], &mut st.tmp_p);
        }
        // The estimates of v_eq^k.
        for i in 0..l {
            match (st.filt[i].len(), cfg.lag_compensation) {
                (0, _) => {
                    let (e, w) = (&mut st.est[i], inj.unfiltered(i, &st.vk[i]));
                    e.as_mut_slice().copy_from_slice(w.as_slice());
                }
                (q, true) if q >= 2 => {
                    let qf = q as f64;
                    for j in 0..p {
                        st.est[i][j] =
                            qf * st.filt[i][q - 2][j] - (qf - 1.0) * st.filt[i][q - 1][j];
                    }
                }
                (q, _) => {
                    let (e, f) = (&mut st.est[i], &st.filt[i][q - 1]);
                    e.as_mut_slice().copy_from_slice(f.as_slice());
                }
            }
        }
    }
}
