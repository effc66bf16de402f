//! Super-twisting injections in the paper's hierarchy (an option, docs/method.md §3.3):
//!
//! ```text
//! v^k  = λ_k |s^k|^{1/2} unit(s^k) + w^k,      w^k' = α_k unit(s^k)
//! ```
//!
//! Its continuous integral term `w^k` *is* the equivalent injection, so it replaces the unit
//! vector + filter: the filter stages, if any, are applied to `w^k`; `filter_order = 0` uses
//! `w^k` directly. The levels themselves are the hierarchy's (`hierarchy`).
use super::hierarchy::{HierarchyState, LevelInjection};
use super::ObserverConfig;
use crate::gains::Profile;
use crate::num;
use alloc::{vec, vec::Vec};
use nalgebra::DVector;

/// The hierarchy's levels plus the integrators `w^k`.
#[derive(Debug, Clone)]
pub(super) struct SuperTwistingState {
    /// ζ^k, the filters, s^k, v^k and the estimates.
    pub(super) levels: HierarchyState,
    /// The integrators w^k, l × p̄.
    w: Vec<DVector<f64>>,
}

impl SuperTwistingState {
    /// The levels as the hierarchy starts them, `w^k(0) = 0`.
    pub(super) fn new(levels: HierarchyState, l: usize, p: usize) -> Self {
        SuperTwistingState {
            levels,
            w: vec![DVector::zeros(p); l],
        }
    }

    /// The levels and the injection that drives them (with this state's integrators).
    pub(super) fn split<'a>(
        &'a mut self,
        alpha: &'a [Profile],
        lambda: &'a [Profile],
    ) -> (&'a mut HierarchyState, SuperTwisting<'a>) {
        (
            &mut self.levels,
            SuperTwisting {
                alpha,
                lambda,
                w: &mut self.w,
            },
        )
    }
}

/// The injection with its gains `α_k(t)`, `λ_k(t)` and the integrators.
pub(super) struct SuperTwisting<'a> {
    alpha: &'a [Profile],
    lambda: &'a [Profile],
    w: &'a mut [DVector<f64>],
}

impl LevelInjection for SuperTwisting<'_> {
    #[inline]
    fn inject(&self, i: usize, t: f64, s: &DVector<f64>, v: &mut DVector<f64>) {
        let lk = ObserverConfig::gain(self.lambda, i, t);
        let ns = num::sqrt(num::norm(s.as_slice()));
        num::unit_into(s.as_slice(), lk * ns, v.as_mut_slice());
        for (v, w) in v.as_mut_slice().iter_mut().zip(self.w[i].as_slice()) {
            *v += w;
        }
    }
    #[inline]
    fn filter_input<'b>(&'b self, i: usize, _v: &'b DVector<f64>) -> &'b DVector<f64> {
        &self.w[i]
    }
    #[inline]
    fn integrate(&mut self, i: usize, t: f64, dt: f64, s: &DVector<f64>, tmp: &mut DVector<f64>) {
        let ak = ObserverConfig::gain(self.alpha, i, t);
        num::unit_into(s.as_slice(), ak * dt, tmp.as_mut_slice());
        for (w, d) in self.w[i].as_mut_slice().iter_mut().zip(tmp.as_slice()) {
            *w += d;
        }
    }
    #[inline]
    fn unfiltered<'b>(&'b self, i: usize, _v: &'b DVector<f64>) -> &'b DVector<f64> {
        &self.w[i]
    }
}
