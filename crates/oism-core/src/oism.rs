//! Output integral sliding mode (paper §III, docs/method.md §2): it compensates the matched uncertainty γ
//! from t = 0, with no reaching phase.
//!
//! ```text
//! s  = G y + σ,                         σ(0) = −G y(0)   ⇒ s(0) = 0 exactly
//! σ' = −G C (A x̂ + d) − u0              (explicit Euler at the sample time)
//! u1 = −β(t) unit(s)                    (or a boundary layer, see [`Switching`])
//! ```
//!
//! With the Euler update of σ and a zero-order hold on u, γ and d, `s' = G C A (x − x̂_k) + u1_k + γ`
//! between samples, so the sampled sliding keeps `|s| = O(β·dt)`.
//!
//! `G y` is always computed by the same kernel into a buffer and `σ` added afterwards, so that at
//! the first sample `s = G y(0) + (−G y(0))` is exactly zero in floating point.
use crate::model::StackedPlant;
use crate::num;
use nalgebra::DVector;

/// `gy = G y` (the one kernel used for both σ(0) and s).
#[inline]
pub fn g_times_y(plant: &StackedPlant, y: &DVector<f64>, gy: &mut DVector<f64>) {
    plant.g_into(y.as_slice(), gy.as_mut_slice());
}

/// `σ(0) = −G y(0)`; `gy` is scratch of length m.
pub fn initial_sigma(
    plant: &StackedPlant,
    y0: &DVector<f64>,
    gy: &mut DVector<f64>,
    sigma: &mut DVector<f64>,
) {
    g_times_y(plant, y0, gy);
    for (s, g) in sigma.iter_mut().zip(gy.iter()) {
        *s = -*g;
    }
}

/// `s = G y + σ`; `gy` is scratch of length m.
#[inline(always)]
pub fn sliding_variable(
    plant: &StackedPlant,
    y: &[f64],
    sigma: &DVector<f64>,
    gy: &mut DVector<f64>,
    s: &mut DVector<f64>,
) {
    plant.g_into(y, gy.as_mut_slice());
    num::map2_small(s.as_mut_slice(), gy.as_slice(), sigma.as_slice(), |g, v| {
        g + v
    });
}

/// How u1 acts on s.
///
/// The paper's `u1 = −β unit(s)` switches every sample once sliding: its effort `½∫u1'Ru1 ≈
/// ½β²T` and its total variation ≈ 2β/dt per second do not shrink with dt. The boundary layer
/// `u1 = −β s / max(|s|, φ)`, `φ = width·β(t)·dt`, is the same law outside the layer and linear
/// inside it; with `width = 1` the sampled loop is dead-beat there (`s_{k+1} = dt·(γ_k +
/// GCA e_k)`), so u1 follows −γ one sample late, |s| stays below β·dt and u1 is continuous.
/// docs/sliding.md has the figures.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Switching {
    /// `u1 = −β unit(s)` (the paper; the default of older controller files).
    #[default]
    Unit,
    /// `u1 = −β s / max(|s|, φ)` with `φ = width·β(t)·dt`, `width ≥ 0.5`.
    BoundaryLayer {
        /// φ in units of β(t)·dt (1: dead-beat inside the layer, `s_{k+1} = (1 − 1/width) s_k +
        /// …` there; 0.5 is marginal, below it unstable).
        width: f64,
    },
}

impl Switching {
    /// Checks the parameters.
    pub fn validate(&self) -> crate::error::Result<()> {
        match self {
            Switching::Unit => Ok(()),
            Switching::BoundaryLayer { width } => {
                if width.is_finite() && *width >= 0.5 {
                    Ok(())
                } else {
                    Err(crate::error::Error::value(
                        "switching.width",
                        alloc::format!(
                            "boundary-layer width {width} (in units of β·dt) must be finite and >= 0.5 (below, the sampled layer is unstable)"
                        ),
                    ))
                }
            }
        }
    }
}

/// `u1 = −β unit(s)`.
#[inline(always)]
pub fn u1(beta: f64, s: &DVector<f64>, u1: &mut DVector<f64>) {
    num::unit_into(s.as_slice(), -beta, u1.as_mut_slice());
}

/// u1 by the given law at sample time `dt`.
#[inline(always)]
pub fn u1_law(law: &Switching, beta: f64, dt: f64, s: &DVector<f64>, out: &mut DVector<f64>) {
    match law {
        Switching::Unit => u1(beta, s, out),
        Switching::BoundaryLayer { width } => {
            let phi = width * beta * dt;
            let ns = num::norm_small(s.as_slice());
            if ns > phi || phi <= 0.0 {
                u1(beta, s, out);
            } else {
                let f = -beta / phi;
                let s = s.as_slice();
                num::map2_small(out.as_mut_slice(), s, s, |v, _| f * v);
            }
        }
    }
}

/// One explicit Euler step `σ += dt·(−G C (A x̂ + d) − u0)`, where `gc_ax_d` = `G C (A x̂ + d)`
/// (m) is supplied by the caller, who has computed it already.
#[inline(always)]
pub fn advance_sigma(sigma: &mut DVector<f64>, gc_ax_d: &DVector<f64>, u0: &DVector<f64>, dt: f64) {
    let sigma = sigma.as_mut_slice();
    if sigma.len() == 1 {
        // (m = 1, the common case: no loop.)
        sigma[0] += dt * (-gc_ax_d[0] - u0[0]);
        return;
    }
    for i in 0..sigma.len() {
        sigma[i] += dt * (-gc_ax_d[i] - u0[i]);
    }
}
