//! The gains of the paper's hierarchy of sliding-mode observers and its variants
//! (docs/method.md §3.3): **M_k(t)** `= (1 + M_margin)(|CÃ^k|·b(t) + δ-term) + M_floor` (the
//! paper's eq. (36); the δ-term `|CÃ^{k−1}B|·2β(t)` only where the observer sees the switching),
//! the super-twisting `α_k(t)`, `λ_k(t) = 1.5 √α_k(t)`, the differentiator's `L(t) ≥
//! |CÂ^{l+1} r(t)|`, the filter constant **τ** (`√dt`, raised to `2·order·dt`), and the
//! conditioning of the stack H the estimate inverts.
use super::luenberger::{Bounds, Projections};
use super::solvers::{conditioning, norm2};
use super::spec::{ControllerSpec, InjectionKind};
use super::Grid;
use crate::model::MultiPlant;
use nalgebra::DMatrix;
use oism_core::{Coordinates, Profile, Result};

/// Whether M_k includes the δ-term (default: in the paper's coordinates only; in
/// sliding-compensated coordinates the observer sees no switching at all).
pub(super) fn delta_term(spec: &ControllerSpec) -> bool {
    spec.delta_term
        .unwrap_or(spec.coordinates == Coordinates::Paper)
}

/// M_k(t), k = 1..l (given or derived from β's samples).
pub(super) fn m_gains(
    spec: &ControllerSpec,
    grid: &Grid,
    proj: &Projections,
    bounds: &Bounds,
    beta_vals: &[f64],
    delta_term: bool,
    kappa: f64,
    r0: f64,
    q_const: Option<f64>,
    overridden: &mut Vec<String>,
) -> Result<Vec<Profile>> {
    if let Some(g) = &spec.m_gains {
        overridden.push("m_gains".into());
        return Ok(g.clone());
    }
    let (l, ng) = (proj.c_atk.len(), grid.ng);
    let bm = 1.0 + spec.beta_margin;
    let mm = 1.0 + spec.m_margin;
    let (c_atk, c_atk1_b, gca_norm) = (&proj.c_atk, &proj.c_atk1_b, proj.gca_norm);
    let b_catk = bounds.catk();
    (0..l)
        .map(|k| {
            let vals: Vec<f64> = (0..=ng)
                .map(|i| {
                    let d = if delta_term {
                        c_atk1_b[k] * 2.0 * beta_vals[i]
                    } else {
                        0.0
                    };
                    mm * (b_catk[k][i] + d) + spec.m_floor
                })
                .collect();
            let exp = match (delta_term, &spec.beta, q_const) {
                (false, _, _) => Some((spec.m_floor, mm * c_atk[k] * kappa * r0)),
                (true, None, Some(q)) => Some((
                    mm * c_atk1_b[k] * 2.0 * (bm * q + spec.eps_s) + spec.m_floor,
                    mm * (c_atk[k] * kappa * r0 + c_atk1_b[k] * 2.0 * bm * gca_norm * kappa * r0),
                )),
                _ => None,
            };
            grid.profile(&vals, exp)
        })
        .collect()
}

/// Super-twisting's α_k(t) = (1 + M_margin)|CÃ^kÂ|·b(t) + M_floor (a bound on `|v_eq^k'|`) and
/// λ_k(t) = 1.5 √α_k(t), each given or derived.
pub(super) fn super_twisting(
    spec: &ControllerSpec,
    grid: &Grid,
    proj: &Projections,
    bounds: &Bounds,
    kappa: f64,
    r0: f64,
    overridden: &mut Vec<String>,
) -> Result<(Vec<Profile>, Vec<Profile>)> {
    let (l, ng, h) = (proj.c_atk.len(), grid.ng, grid.h);
    let mm = 1.0 + spec.m_margin;
    let b_catk_ahat = bounds.catk_ahat();
    let st_alpha = match &spec.st_alpha {
        Some(g) => {
            overridden.push("st_alpha".into());
            g.clone()
        }
        None => (0..l)
            .map(|k| {
                let vals: Vec<f64> = b_catk_ahat[k]
                    .iter()
                    .map(|b| mm * b + spec.m_floor)
                    .collect();
                grid.profile(
                    &vals,
                    Some((spec.m_floor, mm * proj.c_atk_ahat[k] * kappa * r0)),
                )
            })
            .collect::<Result<Vec<_>>>()?,
    };
    let st_lambda = match &spec.st_lambda {
        Some(g) => {
            overridden.push("st_lambda".into());
            g.clone()
        }
        None => st_alpha
            .iter()
            .map(|a| {
                let vals: Vec<f64> = (0..=ng)
                    .map(|i| 1.5 * a.eval(i as f64 * h).sqrt())
                    .collect();
                grid.profile(&vals, None)
            })
            .collect::<Result<Vec<_>>>()?,
    };
    Ok((st_alpha, st_lambda))
}

/// The differentiator's L(t) ≥ |C Â^{l+1} r(t)| (given or derived).
pub(super) fn lipschitz(
    spec: &ControllerSpec,
    grid: &Grid,
    proj: &Projections,
    bounds: &Bounds,
    kappa: f64,
    r0: f64,
    overridden: &mut Vec<String>,
) -> Result<Profile> {
    if let Some(g) = &spec.lipschitz {
        overridden.push("lipschitz".into());
        return Ok(g.clone());
    }
    let mm = 1.0 + spec.m_margin;
    let vals: Vec<f64> = bounds.lip().iter().map(|b| mm * b + spec.m_floor).collect();
    grid.profile(
        &vals,
        Some((spec.m_floor, mm * proj.c_ahat_l1_norm * kappa * r0)),
    )
}

/// τ and how it was chosen: given, or `√dt` (the paper's `τ = dt^η` with η = 1/2) raised so
/// that each filter stage has `τ/order ≥ 2 dt`.
pub(super) fn tau(spec: &ControllerSpec, overridden: &mut Vec<String>) -> (f64, String) {
    let min_tau = 2.0 * spec.filter_order.max(1) as f64 * spec.dt;
    match spec.tau {
        Some(t) => {
            overridden.push("tau".into());
            (t, "given".to_string())
        }
        None => {
            let t = spec.dt.sqrt();
            if t >= min_tau {
                (t, "τ = √dt".to_string())
            } else {
                (
                    min_tau,
                    format!("τ = 2·order·dt (√dt = {t:.3e} was below it)"),
                )
            }
        }
    }
}

/// `|H⁺|` and σ_min/σ_max of the stack the estimate inverts: the differentiator's (Â, C), the
/// hierarchy's (Ã, C).
pub(super) fn stack(sys: &MultiPlant, ahat: &DMatrix<f64>, injection: InjectionKind) -> (f64, f64) {
    let (n, p, l) = (sys.n(), sys.p(), sys.observability_index);
    match injection {
        InjectionKind::Differentiator => {
            let mut hh = DMatrix::zeros((l + 1) * p, n);
            let mut blk = sys.c.clone();
            for k in 0..=l {
                hh.rows_mut(k * p, p).copy_from(&blk);
                blk = &blk * ahat;
            }
            (norm2(&crate::linalg::pinv(&hh)), conditioning(&hh))
        }
        _ => (norm2(&sys.h_pinv), conditioning(&sys.h)),
    }
}
