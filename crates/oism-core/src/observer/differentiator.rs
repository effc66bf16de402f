//! Levant's differentiator in place of the hierarchy (an option, docs/method.md §3.3):
//! the arbitrary-order robust exact differentiator of order l on the Luenberger output error
//! `e_y = y − C x̃ = C r`. Since `r' = Â r` (exactly, in sliding-compensated coordinates),
//! `e_y^{(i)} = C Â^i r`, so `x̂ = x̃ + H_Â⁺ [e_y; z_1; …; z_l]` with `H_Â = [C; C Â; …; C Â^l]`
//! (of full rank with the same l, as output injection keeps observability). Per output channel,
//! with `L(t) ≥ |e_y^{(l+1)}|` (recursive form, Levant 2003; Taylor terms of Livne & Levant 2014):
//!
//! ```text
//! v_0 = −λ_l L^{1/(l+1)} |z_0 − e_y|^{l/(l+1)} sign(z_0 − e_y) + z_1
//! v_i = −λ_{l−i} L^{1/(l+1−i)} |z_i − v_{i−1}|^{(l−i)/(l+1−i)} sign(z_i − v_{i−1}) + z_{i+1}
//! v_l = −λ_0 L sign(z_l − v_{l−1})
//! z_i ← z_i + dt v_i + Σ_{j=2}^{l−i} dt^j/j! z_{i+j}
//! ```
//!
//! with `z_0(0) = e_y(0)`, `z_i(0) = 0`, and Levant's λ = (1.1, 1.5, 2, 3, 5, 7, 10, 12)
//! ([`LEVANT_LAMBDA`]). In steady state its i-th derivative is accurate to about
//! `L·dt^{l+1−i}`, with no filter lag. The filter options do not apply to it.
//!
//! [`LEVANT_LAMBDA`]: super::LEVANT_LAMBDA
use super::{LEVANT_LAMBDA, MAX_DIFFERENTIATOR_ORDER};
use crate::gains::Profile;
use crate::model::StackedPlant;
use crate::num;
use alloc::{vec, vec::Vec};
use nalgebra::DVector;

/// The differentiator's parameters.
#[derive(Debug, Clone)]
pub(super) struct Differentiator {
    /// `L(t)`.
    pub(super) lipschitz: Profile,
    /// λ_0..λ_l.
    lambda: [f64; MAX_DIFFERENTIATOR_ORDER + 1],
}

/// Its state: `z_0..z_l` and the last `s^1 = z_0 − e_y`.
#[derive(Debug, Clone)]
pub(super) struct DifferentiatorState {
    /// z_0..z_l, (l+1) × p̄ (`z_k` estimates `C Â^k (x − x̃)`).
    pub(super) dz: Vec<DVector<f64>>,
    /// `z_0 − e_y` of the last step, p̄.
    pub(super) s: DVector<f64>,
}

impl Differentiator {
    /// λ given (λ_0..λ_l) or Levant's.
    pub(super) fn new(lipschitz: Profile, lam: &[f64], l: usize) -> Self {
        let mut lambda = [0.0; MAX_DIFFERENTIATOR_ORDER + 1];
        for i in 0..=l {
            lambda[i] = if lam.is_empty() {
                LEVANT_LAMBDA[i]
            } else {
                lam[i]
            };
        }
        Differentiator { lipschitz, lambda }
    }

    /// `z_0(0) = e_y(0) = y_o(0) − C x̃(0)`, `z_i(0) = 0`.
    pub(super) fn state(
        &self,
        plant: &StackedPlant,
        y0: &DVector<f64>,
        x_tilde0: &DVector<f64>,
    ) -> DifferentiatorState {
        let (p, l) = (plant.p(), plant.observability_index());
        let mut dz = vec![DVector::zeros(p); l + 1];
        let mut cx = DVector::zeros(p);
        plant.mul_c(x_tilde0, &mut cx);
        for j in 0..p {
            dz[0][j] = y0[j] - cx[j];
        }
        DifferentiatorState {
            dz,
            s: DVector::zeros(p),
        }
    }

    /// One step of every channel's differentiator of order l on `e_y`.
    pub(super) fn advance(
        &self,
        st: &mut DifferentiatorState,
        ey: &DVector<f64>,
        t: f64,
        dt: f64,
        l: usize,
    ) {
        let n = l; // the differentiator's order
        let p = ey.len();
        let lip = self.lipschitz.eval(t).max(0.0);
        // The gains λ_{n−i} L^{1/(ord+1)} are the same for every channel: once per step.
        let mut gain = [0.0; MAX_DIFFERENTIATOR_ORDER + 1];
        for i in 0..=n {
            let ord = (n - i) as f64;
            gain[i] = if i == n {
                self.lambda[0] * lip
            } else {
                self.lambda[n - i] * num::powf(lip, 1.0 / (ord + 1.0))
            };
        }
        for j in 0..p {
            let mut z = [0.0; MAX_DIFFERENTIATOR_ORDER + 1];
            let mut v = [0.0; MAX_DIFFERENTIATOR_ORDER + 1];
            for i in 0..=n {
                z[i] = st.dz[i][j];
            }
            let mut prev = ey[j];
            for i in 0..=n {
                let e = z[i] - prev;
                // |e|^{ord/(ord+1)}: √ for ord = 1, (∛|e|)² for ord = 2, powf above.
                let corr = gain[i]
                    * match n - i {
                        0 => 1.0,
                        1 => num::sqrt(e.abs()),
                        2 => {
                            let c = num::cbrt(e.abs());
                            c * c
                        }
                        ord => num::powf(e.abs(), ord as f64 / (ord as f64 + 1.0)),
                    }
                    * sign(e);
                v[i] = -corr + if i < n { z[i + 1] } else { 0.0 };
                prev = v[i];
            }
            st.s[j] = z[0] - ey[j];
            for i in 0..=n {
                let mut inc = dt * v[i];
                let mut fact = 1.0;
                let mut dtp = dt;
                for m in 2..=(n - i) {
                    fact *= m as f64;
                    dtp *= dt;
                    inc += dtp / fact * z[i + m];
                }
                st.dz[i][j] = z[i] + inc;
            }
        }
    }
}

#[inline]
fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}
