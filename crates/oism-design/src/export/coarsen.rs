//! Coarsening the time tables to fit a flash budget.
//!
//! **Rule.** The time tables are the gain schedule, d(t) and every tabulated profile (β,
//! β_fallback, the estimator's bound b(t)); the plant and observer matrices are fixed. A table
//! of R rows on `t0 + i·h` is replaced by R' ≤ R rows on the uniform grid over the same span,
//! `h' = (R − 1)·h/(R' − 1)`: each new row is the full table's interpolant at the new node
//! (cubic Hermite where the table has slopes, else linear), and — for a Hermite table — its
//! new slopes are the time derivative of that same interpolant there, so values and slopes
//! stay consistent (at a node shared with the full grid both are the full table's own).
//! Every table is shrunk by the same factor ρ ∈ (0, 1], `R' = max(2, 1 + ⌊(R − 1)·ρ⌋)`, the
//! largest ρ (by bisection) whose tables fit the budget. Tables of one row stay as they are.
use super::literal::Precision;
use super::TableSize;
use oism_core::observer::Injection;
use oism_core::{Controller, Error, Profile, Result, Table};

/// `(table, rows before, rows after)`.
pub type RowChange = (String, usize, usize);

/// The interpolant of a table and its time derivative at t (width numbers each).
fn eval_with_slope(t: &Table, at: f64, value: &mut [f64], slope: &mut [f64]) {
    t.eval_into(at, value);
    if !t.is_hermite() {
        return;
    }
    let (i, w) = t.locate(at);
    let h = t.h;
    // d/dt of the Hermite basis (oism_core::schedule::hermite_weights) at w: (1/h) d/dw.
    let c = [
        (6.0 * w * w - 6.0 * w) / h,
        (6.0 * w - 6.0 * w * w) / h,
        3.0 * w * w - 4.0 * w + 1.0,
        3.0 * w * w - 2.0 * w,
    ];
    let (a, b) = (t.row(i), t.row(i + 1));
    let (da, db) = (t.slope_row(i), t.slope_row(i + 1));
    for j in 0..t.width {
        slope[j] = c[0] * a[j] + c[1] * b[j] + c[2] * da[j] + c[3] * db[j];
    }
}

/// The table resampled on `rows` rows over the same span (see the module documentation).
pub fn resample(t: &Table, rows: usize) -> Result<Table> {
    let old = t.rows();
    if old <= 2 || rows >= old {
        return Ok(t.clone());
    }
    let rows = rows.max(2);
    let span = (old - 1) as f64 * t.h;
    let h = span / (rows - 1) as f64;
    let w = t.width;
    let mut values = vec![0.0; rows * w];
    let mut slopes = vec![0.0; if t.is_hermite() { rows * w } else { 0 }];
    let mut sl = vec![0.0; w];
    for i in 0..rows {
        // The last node is the span's end exactly (no rounding past the grid).
        let at = if i == rows - 1 {
            t.t0 + span
        } else {
            t.t0 + i as f64 * h
        };
        eval_with_slope(t, at, &mut values[i * w..(i + 1) * w], &mut sl);
        if t.is_hermite() {
            slopes[i * w..(i + 1) * w].copy_from_slice(&sl);
        }
    }
    let out = Table::new(t.t0, h, w, values)?;
    if t.is_hermite() {
        out.with_slopes(slopes)
    } else {
        Ok(out)
    }
}

fn new_rows(rows: usize, rho: f64) -> usize {
    if rows <= 2 {
        return rows;
    }
    (1 + ((rows - 1) as f64 * rho).floor() as usize).clamp(2, rows)
}

fn profile_rows(p: &Profile) -> Option<usize> {
    match p {
        Profile::Table(t) => Some(t.rows()),
        _ => None,
    }
}

fn resample_profile(p: &Profile, rho: f64) -> Result<Profile> {
    Ok(match p {
        Profile::Table(t) => Profile::Table(resample(t, new_rows(t.rows(), rho))?),
        other => other.clone(),
    })
}

/// The controller with its time tables shrunk by ρ (rebuilt, so validated).
fn shrink(ctrl: &Controller, rho: f64) -> Result<Controller> {
    let mut cfg = ctrl.config().clone();
    cfg.schedule = resample(&cfg.schedule, new_rows(cfg.schedule.rows(), rho))?;
    cfg.d = resample(&cfg.d, new_rows(cfg.d.rows(), rho))?;
    cfg.beta = resample_profile(&cfg.beta, rho)?;
    if let Some(b) = &cfg.beta_fallback {
        cfg.beta_fallback = Some(resample_profile(b, rho)?);
    }
    if let Injection::FiniteTime { bound, .. } = &mut cfg.observer.injection {
        *bound = resample_profile(bound, rho)?;
    }
    Controller::new(cfg)
}

/// Bytes of the time tables after shrinking by ρ (from the full sizes: each table's bytes
/// scale with its rows).
fn time_bytes(ctrl: &Controller, rho: f64, prec: Precision) -> usize {
    let cfg = ctrl.config();
    let s = prec.bytes();
    let tab = |t: &Table| {
        if t.rows() == 1 {
            return 0; // a constant: not a time table (counted with the fixed ones)
        }
        new_rows(t.rows(), rho) * t.width * s * if t.is_hermite() { 2 } else { 1 }
    };
    let prof = |p: &Profile| match p {
        Profile::Table(t) => tab(t),
        _ => 0,
    };
    let mut b = tab(&cfg.schedule) + tab(&cfg.d) + prof(&cfg.beta);
    if let Some(p) = &cfg.beta_fallback {
        b += prof(p);
    }
    if let Injection::FiniteTime { bound, .. } = &cfg.observer.injection {
        b += prof(bound);
    }
    b
}

/// The controller coarsened to fit `budget` bytes, with `(table, rows before, rows after)`.
pub(crate) fn to_budget(
    ctrl: &Controller,
    full: &[TableSize],
    budget: usize,
    prec: Precision,
) -> Result<(Controller, Vec<RowChange>)> {
    let full_time: usize = full.iter().filter(|s| s.coarsenable).map(|s| s.bytes).sum();
    let full_total: usize = full.iter().map(|s| s.bytes).sum();
    let fixed = full_total - full_time;
    let floor = time_bytes(ctrl, 0.0, prec);
    if fixed + floor > budget {
        return Err(Error::value(
            "max_bytes",
            format!(
                "{budget} bytes cannot hold the tables: the plant and observer matrices take {fixed} bytes and the time tables at least {floor} (two rows each); the full export is {full_total} bytes"
            ),
        ));
    }
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if fixed + time_bytes(ctrl, mid, prec) <= budget {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let coarse = shrink(ctrl, lo)?;
    let (a, b) = (ctrl.config(), coarse.config());
    let mut rows = vec![
        ("schedule".to_string(), a.schedule.rows(), b.schedule.rows()),
        ("d".to_string(), a.d.rows(), b.d.rows()),
    ];
    let mut push = |name: &str, x: Option<&Profile>, y: Option<&Profile>| {
        if let (Some(r0), Some(r1)) = (x.and_then(profile_rows), y.and_then(profile_rows)) {
            rows.push((name.to_string(), r0, r1));
        }
    };
    push("beta", Some(&a.beta), Some(&b.beta));
    push(
        "beta_fallback",
        a.beta_fallback.as_ref(),
        b.beta_fallback.as_ref(),
    );
    let bound = |c: &oism_core::ControllerConfig| match &c.observer.injection {
        Injection::FiniteTime { bound, .. } => Some(bound.clone()),
        _ => None,
    };
    push("observer.bound", bound(a).as_ref(), bound(b).as_ref());
    rows.retain(|(_, r0, r1)| r0 != r1);
    Ok((coarse, rows))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cubic is reproduced by the coarse Hermite table (values and slopes consistent).
    #[test]
    fn resampling_keeps_hermite_consistent() {
        let f = |t: f64| 1.0 - 2.0 * t + 0.5 * t * t * t;
        let df = |t: f64| -2.0 + 1.5 * t * t;
        let h = 0.01;
        let nodes: Vec<f64> = (0..201).map(|i| i as f64 * h).collect();
        let full = Table::new(0.0, h, 1, nodes.iter().map(|&t| f(t)).collect())
            .unwrap()
            .with_slopes(nodes.iter().map(|&t| df(t)).collect())
            .unwrap();
        let coarse = resample(&full, 7).unwrap();
        assert_eq!(coarse.rows(), 7);
        assert!((coarse.h - 2.0 / 6.0).abs() < 1e-15);
        for k in 0..100 {
            let t = 0.013 + k as f64 * 0.0197;
            assert!((coarse.eval1(t) - f(t)).abs() < 1e-12, "t = {t}");
        }
        // Linear tables stay linear.
        let lin = Table::new(0.0, h, 1, nodes.iter().map(|&t| 3.0 * t).collect()).unwrap();
        let c = resample(&lin, 5).unwrap();
        assert!(!c.is_hermite());
        assert!((c.eval1(1.234) - 3.702).abs() < 1e-12);
        assert_eq!(new_rows(779, 0.0), 2);
        assert_eq!(new_rows(779, 1.0), 779);
        assert_eq!(new_rows(1, 0.3), 1);
    }
}
