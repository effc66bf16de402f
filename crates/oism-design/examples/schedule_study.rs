//! The tables of docs/schedule.md (release only):
//!
//! `cargo run --release -p oism-design --example schedule_study -- offgrid`
//! `cargo run --release -p oism-design --example schedule_study -- cost [dt ...]`
//! `cargo run --release -p oism-design --example schedule_study -- d`
//!
//! `offgrid`: the min-max design of the paper's example (P1), its gain schedule at the grid's
//! midpoints, interpolated linearly (no slopes) and by cubic Hermite (the design's slopes),
//! against the nodes of the same Riccati problem solved on a grid twice as fine.
//! `cost`: full-state runs with γ = 0 and β = 0 (pure sampled LQ) from the design's x(0) (P1 and the first suite cases):
//! the achieved worst cost / V* − 1, and the schedule's own part of the achieved costs (against a
//! run at the same dt with the schedule on an 8× finer grid), linear and cubic Hermite.
//! `d`: P1 with d_a = [0, 0, 0.2 sin ωt]: the design's grid, its `d_error`, and the error of
//! k(t) = R⁻¹B'p(t) at the nodes against the same problem at λ* on an 8× finer grid, without
//! the refinement for d (`d_tol = ∞`, the former behaviour) and with it (the default).
use oism_core::{Controller, Profile, Table};
use oism_design::simulate::{simulate_with, Gamma, SimOptions};
use oism_design::testing::suite_case;
use oism_design::tuning::{Bound, ControllerSpec};
use oism_design::{examples, minmax_lq, CostWeights, MinMaxDesign};

fn design() -> MinMaxDesign {
    oism_design::testing::paper_design().unwrap()
}

fn linear(t: &Table) -> Table {
    let mut t = t.clone();
    t.slopes.clear();
    t
}

/// max over midpoints of |row(t) − reference| / max over nodes of |row| (max norms), for the
/// K part and the k part separately.
fn offgrid(des: &MinMaxDesign) {
    let sys = &des.system;
    let tab = &des.schedule;
    let fine = tab.rows() - 1;
    let rtab = oism_design::testing::schedule_at(des, 2 * fine).unwrap();
    let (n, m) = (sys.n(), sys.m());
    let scale = |range: std::ops::Range<usize>| {
        (0..tab.rows())
            .flat_map(|i| tab.row(i)[range.clone()].to_vec())
            .fold(0.0f64, |a, v| a.max(v.abs()))
    };
    let (sk, sv) = (scale(0..m * n), scale(m * n..m * (n + 1)));
    println!(
        "P1 min-max design: {fine} steps (h = {:.3e}), reference on {} steps",
        tab.h,
        2 * fine
    );
    println!("| interpolation | max off-grid error of K / max|K| | of k / max|k| |");
    println!("|---|---|---|");
    for (name, t) in [("linear", linear(tab)), ("cubic Hermite", tab.clone())] {
        let mut out = vec![0.0; tab.width];
        let (mut ek, mut ev) = (0.0f64, 0.0f64);
        for i in 0..fine {
            let tm = (i as f64 + 0.5) * tab.h;
            t.eval_into(tm, &mut out);
            let r = rtab.row(2 * i + 1);
            for j in 0..tab.width {
                let e = (out[j] - r[j]).abs();
                if j < m * n {
                    ek = ek.max(e);
                } else {
                    ev = ev.max(e);
                }
            }
        }
        println!("| {name} | {:.2e} | {:.2e} |", ek / sk, ev / sv.max(1e-300));
    }
}

/// A reference schedule: the same Riccati problem on an 8× finer grid, cubic Hermite.
fn reference(des: &MinMaxDesign) -> Table {
    oism_design::testing::schedule_at(des, 8 * (des.schedule.rows() - 1)).unwrap()
}

/// Per-plant achieved costs of a full-state run with γ = 0 under `sched`.
fn costs(des: &MinMaxDesign, dt: f64, sched: &Table) -> Vec<f64> {
    let (ctrl, _) = ControllerSpec::new(Bound::Constant(1.0), 1.5, dt)
        .from_design(des)
        .unwrap();
    let mut cfg = ctrl.config().clone();
    cfg.schedule = sched.clone();
    // β = 0: with γ = 0 and the full state u1 only chatters, and its O(β dt) kicks would hide the
    // schedule's part of the costs.
    cfg.beta = Profile::Constant(0.0);
    cfg.beta_fallback = None;
    let ctrl = Controller::new(cfg).unwrap();
    let o = SimOptions {
        horizon: Some(des.horizon),
        costs: Some(CostWeights::from_system(&des.system, Some(des))),
        full_state: true,
        record_every: 1 << 30,
        ..Default::default()
    };
    simulate_with(&ctrl, des.x0.as_slice(), &Gamma::Zero, &o)
        .unwrap()
        .summary
        .costs
        .unwrap()
}

/// The schedule's own part of the achieved costs: max_a |h_a(table) − h_a(reference)| / h_a*
/// at the same dt (the sampling error is common to both and cancels), and worst / V* − 1.
fn cost(cases: &[(String, MinMaxDesign)], dts: &[f64]) {
    println!("| system | dt | worst / V* − 1 (Hermite) | schedule part, linear | schedule part, cubic Hermite |");
    println!("|---|---|---|---|---|");
    for (name, des) in cases {
        let rf = reference(des);
        for &dt in dts {
            let r = costs(des, dt, &rf);
            let part = |t: &Table| {
                costs(des, dt, t)
                    .iter()
                    .zip(&r)
                    .zip(&des.costs)
                    .map(|((a, b), c)| ((a - b) / c).abs())
                    .fold(0.0f64, f64::max)
            };
            let her = costs(des, dt, &des.schedule);
            let worst = her.iter().copied().fold(f64::NEG_INFINITY, f64::max) / des.value - 1.0;
            println!(
                "| {name} | {dt:.0e} | {worst:+.2e} | {:.2e} | {:.2e} |",
                part(&linear(&des.schedule)),
                part(&des.schedule)
            );
        }
    }
}

/// P1 with the third state of every plant driven by 0.2 sin(ωt).
fn p1_with_sine_d(omega: f64) -> oism_design::MultiPlant {
    let base = examples::paper_system();
    let plants = base
        .plants
        .iter()
        .map(|p| {
            let mut p = p.clone();
            p.d = oism_design::KnownInput::Function(std::sync::Arc::new(move |t: f64| {
                Ok(nalgebra::DVector::from_column_slice(&[
                    0.0,
                    0.0,
                    0.2 * (omega * t).sin(),
                ]))
            }));
            p
        })
        .collect();
    oism_design::MultiPlant::new(plants, base.r.clone()).unwrap()
}

fn d_study() {
    println!("| d | d_tol | grid steps | d_error / max\\|d\\| | max\\|k − k_ref\\| / max\\|k\\| at the nodes | V* |");
    println!("|---|---|---|---|---|---|");
    for omega in [3.0, 10.0] {
        let sys = p1_with_sine_d(omega);
        for d_tol in [f64::INFINITY, oism_design::minmax::D_TOL] {
            let opts = oism_design::MinMaxOptions {
                d_tol,
                ..Default::default()
            };
            let des = minmax_lq(&sys, &examples::paper_x0(), examples::PAPER_T, &opts).unwrap();
            let steps = des.schedule.rows() - 1;
            let rf = oism_design::testing::schedule_at(&des, 8 * steps).unwrap();
            let mn = sys.m() * sys.n();
            let (mut e, mut sc) = (0.0f64, 0.0f64);
            for i in 0..=steps {
                let (a, b) = (&des.schedule.row(i)[mn..], &rf.row(8 * i)[mn..]);
                for (x, y) in a.iter().zip(b) {
                    e = e.max((x - y).abs());
                    sc = sc.max(y.abs());
                }
            }
            println!(
                "| 0.2 sin {omega}t | {d_tol:e} | {steps} | {:.2e} | {:.2e} | {:.8} |",
                des.d_error / 0.2,
                e / sc,
                des.value
            );
        }
    }
}

/// The suite cases of the cost table (`testing::suite_case(i, 2.0)`).
const SUITE_CASES: usize = 8;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let des = design();
    match args.first().map(String::as_str) {
        Some("offgrid") | None => offgrid(&des),
        Some("cost") => {
            let dts: Vec<f64> = if args.len() > 1 {
                args[1..].iter().map(|a| a.parse().unwrap()).collect()
            } else {
                vec![1e-4, 1e-5]
            };
            let mut cases = vec![("P1".to_string(), des)];
            for i in 0..SUITE_CASES {
                cases.push((format!("suite {i}"), suite_case(i, 2.0).1));
            }
            cost(&cases, &dts)
        }
        Some("d") => d_study(),
        Some(other) => {
            eprintln!("unknown study {other}: offgrid | cost [dt ...] | d");
            std::process::exit(2);
        }
    }
}
