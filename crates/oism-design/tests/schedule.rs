//! The gain schedule's interpolation (docs/schedule.md): cubic Hermite with the Riccati and shift
//! equations' right-hand sides as node slopes, against linear interpolation of the same nodes.
use oism_core::{Controller, Profile, Table};
use oism_design::simulate::{simulate_with, Gamma, SimOptions};
use oism_design::tuning::{Bound, ControllerSpec};
use oism_design::{examples, minmax_lq, CostWeights, MinMaxDesign, SavedController};

fn design() -> MinMaxDesign {
    oism_design::testing::paper_design().unwrap()
}

fn linear(t: &Table) -> Table {
    let mut t = t.clone();
    t.slopes.clear();
    t
}

/// The same Riccati problem at λ* on `k` steps (its nodes are exact to rounding).
fn reference(des: &MinMaxDesign, k: usize) -> Table {
    oism_design::testing::schedule_at(des, k).unwrap()
}

/// Max over the grid's midpoints of |K(t) − K_ref(t)| / max|K| (and the same for k): measured
/// on P1 1.3e-5 linear, 4.9e-10 cubic Hermite (docs/schedule.md).
#[test]
fn off_grid_error_at_midpoints_is_fourth_order() {
    let des = design();
    let tab = &des.schedule;
    assert!(tab.is_hermite(), "the design's schedule carries slopes");
    let steps = tab.rows() - 1;
    let rf = reference(&des, 2 * steps);
    let scale = tab.values.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let err = |t: &Table| {
        let mut out = vec![0.0; t.width];
        let mut e = 0.0f64;
        for i in 0..steps {
            t.eval_into((i as f64 + 0.5) * t.h, &mut out);
            for (a, b) in out.iter().zip(rf.row(2 * i + 1)) {
                e = e.max((a - b).abs());
            }
        }
        e / scale
    };
    let (lin, her) = (err(&linear(tab)), err(tab));
    assert!(
        lin > 1e-7,
        "linear off-grid error {lin:.2e} (the test would not see a change)"
    );
    assert!(her * 10.0 <= lin, "Hermite {her:.2e} vs linear {lin:.2e}");
    assert!(her <= 1e-8, "Hermite off-grid error {her:.2e}");
    // Nodes are reproduced exactly by both.
    let mut out = vec![0.0; tab.width];
    tab.eval_into(7.0 * tab.h, &mut out);
    assert_eq!(out.as_slice(), tab.row(7));
}

/// The schedule's own part of the achieved costs (full state, γ = 0, β = 0: a sampled LQ loop),
/// against a run at the same dt whose schedule is on an 8× finer grid: measured on P1 4.8e-7
/// linear, 7e-13 cubic Hermite, at every dt.
#[test]
fn cost_floor_of_the_schedule_drops() {
    let des = design();
    let dt = 1e-3;
    let run = |sched: &Table| {
        let (ctrl, _) = ControllerSpec::new(Bound::Constant(1.0), 1.5, dt)
            .from_design(&des)
            .unwrap();
        let mut cfg = ctrl.config().clone();
        cfg.schedule = sched.clone();
        cfg.beta = Profile::Constant(0.0);
        cfg.beta_fallback = None;
        let o = SimOptions {
            costs: Some(CostWeights::from_system(&des.system, Some(&des))),
            full_state: true,
            record_every: 1 << 30,
            ..Default::default()
        };
        let ctrl = Controller::new(cfg).unwrap();
        simulate_with(&ctrl, des.x0.as_slice(), &Gamma::Zero, &o)
            .unwrap()
            .summary
            .costs
            .unwrap()
    };
    let rf = run(&reference(&des, 8 * (des.schedule.rows() - 1)));
    let part = |sched: &Table| {
        run(sched)
            .iter()
            .zip(&rf)
            .zip(&des.costs)
            .map(|((a, b), c)| ((a - b) / c).abs())
            .fold(0.0f64, f64::max)
    };
    let (lin, her) = (part(&linear(&des.schedule)), part(&des.schedule));
    assert!(lin > 1e-8, "linear part {lin:.2e}");
    assert!(
        her * 10.0 <= lin,
        "Hermite part {her:.2e} vs linear {lin:.2e}"
    );
}

/// A saved controller without `slopes` (written before they existed) loads and interpolates
/// linearly; one with them round-trips.
#[test]
fn tables_without_slopes_still_load() {
    let des = design();
    let (ctrl, gains) = ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-3)
        .from_design(&des)
        .unwrap();
    let saved = SavedController::new(&ctrl, None, None, None, Some(&gains));
    let json = saved.to_json().unwrap();
    assert!(json.contains("\"slopes\""));
    let back = SavedController::from_json(&json).unwrap();
    assert_eq!(back.controller.schedule, ctrl.config().schedule);
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    v["controller"]["schedule"]
        .as_object_mut()
        .unwrap()
        .remove("slopes");
    // A document written before slopes existed is a version-1 one (no checksum).
    v.as_object_mut().unwrap().remove("checksum");
    v["version"] = serde_json::json!(1);
    let old = SavedController::from_json(&v.to_string()).unwrap();
    assert!(!old.controller.schedule.is_hermite());
    assert_eq!(
        old.controller.schedule.values,
        ctrl.config().schedule.values
    );
    assert!(Controller::new(old.controller).is_ok());
    // Slopes of the wrong length are a shape error, not a panic in the loop.
    let mut bad = ctrl.config().clone();
    bad.schedule.slopes.pop();
    assert!(matches!(
        Controller::new(bad),
        Err(oism_core::Error::Shape { .. })
    ));
}

/// P1 with d_a = [0, 0, 0.2 sin 3t] (a callable d).
fn p1_with_sine_d() -> oism_design::MultiPlant {
    let base = examples::paper_system();
    let plants = base
        .plants
        .iter()
        .map(|p| {
            let mut p = p.clone();
            p.d = oism_design::KnownInput::Function(std::sync::Arc::new(|t: f64| {
                Ok(nalgebra::DVector::from_column_slice(&[
                    0.0,
                    0.0,
                    0.2 * (3.0 * t).sin(),
                ]))
            }));
            p
        })
        .collect();
    oism_design::MultiPlant::new(plants, base.r.clone()).unwrap()
}

/// max over the design's nodes of |k − k_ref| / max|k_ref|, k_ref from the same problem at λ*
/// on `factor`× the grid.
fn k_error(des: &MinMaxDesign, factor: usize) -> f64 {
    let steps = des.schedule.rows() - 1;
    let rf = reference(des, factor * steps);
    let mn = des.system.m() * des.system.n();
    let (mut e, mut sc) = (0.0f64, 0.0f64);
    for i in 0..=steps {
        for (x, y) in des.schedule.row(i)[mn..]
            .iter()
            .zip(&rf.row(factor * i)[mn..])
        {
            e = e.max((x - y).abs());
            sc = sc.max(y.abs());
        }
    }
    e / sc
}

/// A callable d is sampled on a grid fine enough for it: the default refines P1's grid for
/// d = 0.2 sin 3t until `d_error ≤ d_tol·max|d|` (measured: 778 → 5834 steps, d_error/max|d|
/// 4.7e-5 → 8.3e-7, k(t) at the nodes 3.1e-5 → 5.4e-7 relative); `d_tol = ∞` (the former
/// behaviour) and a given grid keep the grid, and `d_error` says what it leaves.
#[test]
fn callable_d_is_sampled_for_its_time_scale() {
    use oism_design::minmax::D_TOL;
    use oism_design::MinMaxOptions;
    let sys = p1_with_sine_d();
    let x0 = examples::paper_x0();
    let design = |opts: MinMaxOptions| minmax_lq(&sys, &x0, examples::PAPER_T, &opts).unwrap();
    let coarse = design(MinMaxOptions {
        d_tol: f64::INFINITY,
        ..Default::default()
    });
    let fine = design(Default::default());
    let (nc, nf) = (coarse.schedule.rows() - 1, fine.schedule.rows() - 1);
    assert!(nf > nc, "grid {nc} -> {nf}");
    assert!(fine.d_error <= D_TOL * 0.2, "d_error {}", fine.d_error);
    assert!(coarse.d_error >= 10.0 * fine.d_error);
    let (ec, ef) = (k_error(&coarse, 8), k_error(&fine, 2));
    assert!(ef * 10.0 <= ec, "k error {ec:.2e} -> {ef:.2e}");
    // A given grid is kept.
    let given = design(MinMaxOptions {
        grid: Some(nc),
        ..Default::default()
    });
    assert_eq!(given.schedule.rows() - 1, nc);
    assert!((given.d_error - coarse.d_error).abs() <= 1e-15);
    // A constant d (P1's own) has no interpolation error; a bad d_tol is refused.
    assert_eq!(self::design().d_error, 0.0);
    assert!(minmax_lq(
        &sys,
        &x0,
        1.0,
        &MinMaxOptions {
            d_tol: 0.0,
            ..Default::default()
        }
    )
    .is_err());
}

/// Both Riccati methods give slopes that are the time derivative of their own values (central
/// differences of the nodes, O(h²)), and the structured sweep's Hermite schedule agrees with the
/// dense one between nodes.
#[test]
fn slopes_are_the_derivative_for_both_methods() {
    use oism_design::{minmax_lq_with, RiccatiMethod};
    let sys = examples::paper_system();
    let x0 = examples::paper_x0();
    let mut tabs = vec![];
    for method in [RiccatiMethod::Dense, RiccatiMethod::Structured] {
        let des =
            minmax_lq_with(&sys, &x0, examples::PAPER_T, &Default::default(), method).unwrap();
        let t = des.schedule.clone();
        assert!(t.is_hermite(), "{method:?}");
        let scale = t.slopes.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let mut e = 0.0f64;
        for i in 1..t.rows() - 1 {
            for j in 0..t.width {
                let fd = (t.row(i + 1)[j] - t.row(i - 1)[j]) / (2.0 * t.h);
                e = e.max((fd - t.slope_row(i)[j]).abs());
            }
        }
        assert!(
            e <= 1e-3 * scale,
            "{method:?}: slope vs difference {e:.2e} (scale {scale:.2e})"
        );
        tabs.push(t);
    }
    let mut a = vec![0.0; tabs[0].width];
    let mut b = vec![0.0; tabs[1].width];
    let scale = tabs[0].values.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let mut e = 0.0f64;
    for k in 0..200 {
        let t = (k as f64 + 0.37) * examples::PAPER_T / 200.0;
        tabs[0].eval_into(t, &mut a);
        tabs[1].eval_into(t, &mut b);
        e = a.iter().zip(&b).fold(e, |e, (x, y)| e.max((x - y).abs()));
    }
    assert!(
        e <= 1e-6 * scale,
        "dense vs structured between nodes {e:.2e}"
    );
}
