//! The sliding mode's gains (docs/method.md §2, §2.1): the law of u1 ([`DEFAULT_SWITCHING`]),
//! **β(t)** `= (1 + β_margin)(q(t) + e_GCA(t)) + ε_s` (the paper's eq. (14), `e_GCA` a bound on
//! `|GCA (x − x̂)|` for the estimate in use), and **β_fallback**, the same with the prior's
//! envelope alone, for when the finite-time observer drops an estimate.
use super::finite_time::WindowChoice;
use super::luenberger::Bounds;
use super::spec::ControllerSpec;
use super::Grid;
use oism_core::{Profile, Result, Switching};

/// The default law of u1 of [`ControllerSpec::new`] (docs/sliding.md has the figures it was
/// chosen from).
pub const DEFAULT_SWITCHING: Switching = Switching::BoundaryLayer { width: 1.0 };

/// β(t) (given or derived) and its samples on the grid.
pub(super) fn beta(
    spec: &ControllerSpec,
    grid: &Grid,
    ft: Option<&WindowChoice>,
    bounds: &Bounds,
    gca_norm: f64,
    horizon: f64,
    kappa: f64,
    r0: f64,
    q_const: Option<f64>,
    overridden: &mut Vec<String>,
) -> Result<(Profile, Vec<f64>)> {
    let (h, ng) = (grid.h, grid.ng);
    let bm = 1.0 + spec.beta_margin;
    let b_gca = bounds.gca();
    let b_r = bounds.r();
    // |GCA (x − x̂(t))| ≤ e_gca(t): before the first window x̂ = x̃ and the envelope b_GCA holds;
    // after window i, the projection gives b_GCA + |GCA|·b, and the estimate's design gives
    // ESTIMATE_MARGIN·|GCA|·e_i·G (e_i its predicted error, G the peak of ‖e^{Âτ}‖ over one
    // window, which is as long as an estimate ages): the smaller of the two.
    let e_gca = |t: f64, i: usize| -> f64 {
        let Some(w) = ft else { return b_gca[i] };
        match w.all.iter().rev().find(|r| r.t <= t + 1e-12 * horizon) {
            None => b_gca[i],
            Some(r) => (b_gca[i] + gca_norm * b_r[i]).min(gca_norm * r.error_bound),
        }
    };
    // β(t) = (1 + β_margin)(q(t) + b_GCA(t)) + ε_s. Always time varying unless overridden (the
    // paper's constant β is `time_varying_gains = false`: its largest value).
    // With the finite-time observer, from t_c on |GCA(x − x̂)| ≤ |GCA r| + |GCA|·b (the
    // projection): the added term starts one grid step early so that interpolation covers t_c.
    let beta_vals: Vec<f64> = (0..=ng)
        .map(|i| {
            let t = i as f64 * h;
            // The worst of the neighbouring grid points, so that interpolation covers a switch.
            let e = [t - h, t, t + h]
                .iter()
                .map(|&s| e_gca(s.max(0.0), i))
                .fold(0.0, f64::max);
            bm * (spec.q.eval(t) + e) + spec.eps_s
        })
        .collect();
    let beta = match &spec.beta {
        Some(b) => {
            b.validate("beta")?;
            overridden.push("beta".into());
            b.clone()
        }
        None if ft.is_some() => {
            if spec.time_varying_gains {
                grid.table(beta_vals.clone())?
            } else {
                Profile::Constant(beta_vals.iter().copied().fold(0.0, f64::max))
            }
        }
        None => grid.profile(
            &beta_vals,
            q_const.map(|q| (bm * q + spec.eps_s, bm * gca_norm * kappa * r0)),
        )?,
    };
    let beta_vals: Vec<f64> = (0..=ng).map(|i| beta.eval(i as f64 * h)).collect();
    Ok((beta, beta_vals))
}

/// β(t) after the finite-time observer dropped an estimate (x̂ = x̃): `(1 + β_margin)(q(t) +
/// b_GCA(t)) + ε_s`, the prior's bound. None without the finite-time observer or with β given.
pub(super) fn beta_fallback(
    spec: &ControllerSpec,
    grid: &Grid,
    finite_time: bool,
    bounds: &Bounds,
) -> Result<Option<Profile>> {
    if !finite_time || spec.beta.is_some() {
        return Ok(None);
    }
    let (h, ng) = (grid.h, grid.ng);
    let bm = 1.0 + spec.beta_margin;
    let b_gca = bounds.gca();
    Ok(Some(
        grid.table(
            (0..=ng)
                .map(|i| {
                    let t = i as f64 * h;
                    let q = [t - h, t, t + h]
                        .iter()
                        .map(|&s| spec.q.eval(s.max(0.0)))
                        .fold(0.0, f64::max);
                    bm * (q + b_gca[i]) + spec.eps_s
                })
                .collect(),
        )?,
    ))
}
