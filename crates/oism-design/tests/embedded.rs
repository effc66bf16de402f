//! The firmware loop (`oism_core::embedded`) in closed loop against `Controller::step`
//! (`simulate_with`): the default controller of the design on the paper's example (P1) and on
//! seeded output-feedback suite systems of several sizes, over the whole run — u, x̂ and s
//! sample by sample, and the achieved worst cost. Then f32 against f64 on P1: bounds on what
//! single precision costs.
use oism_design::simulate::{
    simulate_embedded, simulate_with, Gamma, SimOptions, Trajectory, CONVERGED_TOL, SLIDING_TOL,
};
use oism_design::testing::{self, suite_case};
use oism_design::tuning::{Bound, ControllerSpec};
use oism_design::{minmax_lq, CostWeights, MinMaxDesign};

/// Largest |a − b| / (1 + |b|_∞).
fn rel(a: &[f64], b: &[f64]) -> f64 {
    let s = 1.0 + b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs() / s))
}

/// The largest relative difference over the run between the Controller's recorded trajectory
/// and the f64 embedded loop, and the two worst costs.
fn compare(
    ctrl: &oism_core::Controller,
    des: &MinMaxDesign,
    x0: &[f64],
    gamma: &Gamma,
    horizon: f64,
) -> (f64, f64, f64) {
    let costs = CostWeights::from_system(&des.system, Some(des));
    let tr: Trajectory = simulate_with(
        ctrl,
        x0,
        gamma,
        &SimOptions {
            horizon: Some(horizon),
            costs: Some(costs.clone()),
            ..Default::default()
        },
    )
    .unwrap();
    assert!(tr.diverged.is_none());
    let owned = ctrl.embedded::<f64>().unwrap();
    let mut worst = 0.0f64;
    let mut seen = 0;
    let run = simulate_embedded(
        ctrl,
        &owned.tables(),
        x0,
        gamma,
        horizon,
        Some(&costs),
        false,
        |j, x, st| {
            worst = worst
                .max(rel(x, tr.x.row(j)))
                .max(rel(st.u(), tr.u.row(j)))
                .max(rel(st.x_hat(), tr.x_hat.row(j)))
                .max(rel(st.s(), tr.s.row(j)));
            seen += 1;
        },
    )
    .unwrap();
    assert!(run.diverged.is_none());
    assert_eq!(seen, tr.t.len(), "every sample compared");
    (
        worst,
        run.worst_cost.unwrap(),
        tr.summary.worst_cost.unwrap(),
    )
}

#[test]
fn p1_embedded_f64_is_the_controller_over_the_whole_run() {
    let des = testing::paper_design().unwrap();
    let (ctrl, _) = ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-4)
        .from_design(&des)
        .unwrap();
    let (d, we, wc) = compare(
        &ctrl,
        &des,
        des.x0.as_slice(),
        &Gamma::sine(1.0, 1.0, 0.0),
        testing::PAPER_HORIZON,
    );
    eprintln!("P1: max relative difference {d:.3e}; worst cost {we} vs {wc}");
    assert!(d <= 1e-12, "P1: relative difference {d:.3e}");
    assert!((we / wc - 1.0).abs() <= 1e-12, "{we} vs {wc}");
}

#[test]
fn suite_embedded_f64_is_the_controller_over_the_whole_run() {
    // l = 1..4, m = 1 and 2, N = 2..4: n̄ from 4 to 24.
    for i in [0, 1, 2, 3, 4, 6] {
        let (case, des) = suite_case(i, 1.0);
        let (ctrl, _) = ControllerSpec::new(Bound::Constant(case.q), case.mu, 1e-4)
            .from_design(&des)
            .unwrap();
        let (d, we, wc) = compare(&ctrl, &des, case.x0.as_slice(), &case.gamma, 1.0);
        eprintln!(
            "suite case {i} (n̄ = {}, m = {}, l = {}): max relative difference {d:.3e}",
            ctrl.n(),
            ctrl.m(),
            ctrl.observability_index()
        );
        assert!(d <= 1e-12, "case {i}: relative difference {d:.3e}");
        assert!((we / wc - 1.0).abs() <= 1e-12, "case {i}: {we} vs {wc}");
    }
}

/// f32 on P1 (dt = 1e-4): the design's promise holds in single precision — |x − x̂| after t_c
/// within the suite's CONVERGED_TOL of max|x| (measured 6.6e-6 absolute, f64 5e-10), the worst
/// cost within 0.1 % of f64's, the sliding within SLIDING_TOL (the figures are in
/// BENCHMARKS.md, "f32 against f64").
#[test]
fn p1_f32_costs_little() {
    let sys = testing::paper_example();
    let x0 = testing::paper_x0();
    let des = minmax_lq(&sys, &x0, 5.0, &Default::default()).unwrap();
    let (ctrl, _) = ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-4)
        .from_design(&des)
        .unwrap();
    let costs = CostWeights::from_system(&sys, Some(&des));
    let gamma = Gamma::sine(1.0, 1.0, 0.0);
    let r64 = simulate_embedded(
        &ctrl,
        &ctrl.embedded::<f64>().unwrap().tables(),
        x0.as_slice(),
        &gamma,
        5.0,
        Some(&costs),
        false,
        |_, _, _| {},
    )
    .unwrap();
    let r32 = simulate_embedded(
        &ctrl,
        &ctrl.embedded::<f32>().unwrap().tables(),
        x0.as_slice(),
        &gamma,
        5.0,
        Some(&costs),
        false,
        |_, _, _| {},
    )
    .unwrap();
    assert!(r32.diverged.is_none());
    let (c32, c64) = (r32.worst_cost.unwrap(), r64.worst_cost.unwrap());
    eprintln!(
        "P1 f32: |x − x̂| after t_c {:.3e} (f64 {:.3e}); worst/V* {:.6} (f64 {:.6}); max|s|/βdt {:.3} (f64 {:.3})",
        r32.converged_error,
        r64.converged_error,
        c32 / des.value,
        c64 / des.value,
        r32.max_abs_s / r32.max_beta_dt,
        r64.max_abs_s / r64.max_beta_dt
    );
    assert!((c32 / c64 - 1.0).abs() <= 1e-3, "worst cost {c32} vs {c64}");
    assert!(
        r32.converged_error <= CONVERGED_TOL * r32.max_state,
        "f32 |x − x̂| after t_c = {:.3e} (max |x| {:.3})",
        r32.converged_error,
        r32.max_state
    );
    assert!(r32.max_abs_s <= SLIDING_TOL * r32.max_beta_dt);
}

/// f32 on a suite system (l = 2) with the windows designed for output noise 1e-6 (above f32's
/// rounding of y): no fall-back, the design's promise holds (measured |x − x̂| after t_c 4.4e-3,
/// worst/V* 0.99999). With the f64 design the same system falls back within 2 ms (what
/// BENCHMARKS.md, "f32 against f64", reports), which this test also pins.
#[test]
fn suite_f32_needs_windows_designed_for_its_rounding() {
    let (case, des) = suite_case(1, 1.0);
    let costs = CostWeights::from_system(&case.system, Some(&des));
    let run = |noise: f64| {
        let mut spec = ControllerSpec::new(Bound::Constant(case.q), case.mu, 1e-4);
        spec.noise = noise;
        let (ctrl, _) = spec.from_design(&des).unwrap();
        simulate_embedded(
            &ctrl,
            &ctrl.embedded::<f32>().unwrap().tables(),
            case.x0.as_slice(),
            &case.gamma,
            1.0,
            Some(&costs),
            false,
            |_, _, _| {},
        )
        .unwrap()
    };
    let designed = run(1e-6);
    assert!(designed.diverged.is_none() && designed.fallback_time.is_none());
    assert!(
        designed.converged_error <= CONVERGED_TOL * designed.max_state,
        "{:.3e}",
        designed.converged_error
    );
    let w = designed.worst_cost.unwrap() / des.value;
    assert!((w - 1.0).abs() <= 0.02, "worst/V* {w}");
    assert!(designed.max_abs_s <= SLIDING_TOL * designed.max_beta_dt);
    let plain = run(0.0);
    assert!(plain.fallback_time.is_some_and(|t| t < 0.01));
}
