//! Loads a saved controller (the JSON format of `oism_design::io`) and runs the closed loop with
//! the exact plant simulator, no Python:
//!
//! ```text
//! cargo run -p oism-design --example run_saved -- path.json [T]
//! cargo run -p oism-design --example run_saved -- --write-example path.json
//! ```
//!
//! The plant starts at the saved nominal `x0` (zero if absent); γ(t) = q·sin t with the saved
//! bound q (1 if absent). `--write-example` designs the docs/method.md §6 example (min-max LQ, default
//! tuning with q = 1, μ = 2, dt = 1e-4: the README's, `oism demo`'s and
//! `oism.examples.paper()`'s) and saves it, so that the first form has something to load.
use oism_design::examples::{PAPER_DT, PAPER_MU, PAPER_Q};
use oism_design::simulate::{simulate_with, Gamma, SimOptions};
use oism_design::tuning::{Bound, ControllerSpec};
use oism_design::{load, minmax_lq, save, testing, CostWeights, SavedController};
use std::process::ExitCode;

fn write_example(path: &str) -> oism_design::Result<()> {
    let sys = testing::paper_example();
    let x0 = testing::paper_x0();
    let des = minmax_lq(&sys, &x0, testing::PAPER_HORIZON, &Default::default())?;
    let (ctrl, gains) =
        ControllerSpec::new(Bound::Constant(PAPER_Q), PAPER_MU, PAPER_DT).from_design(&des)?;
    let saved = SavedController::new(
        &ctrl,
        Some(CostWeights::from_system(&sys, Some(&des))),
        Some(x0.as_slice().to_vec()),
        Some(PAPER_Q),
        Some(&gains),
    );
    save(path, &saved)?;
    println!(
        "wrote {path}: λ* = {:?}, designed value {:.6}",
        des.weights, des.value
    );
    Ok(())
}

fn run(path: &str, horizon: Option<f64>) -> oism_design::Result<()> {
    let saved = load(path)?;
    let ctrl = saved.build()?;
    let n = ctrl.n();
    let x0 = saved.x0.clone().unwrap_or_else(|| vec![0.0; n]);
    let q = saved.q_bound.unwrap_or(1.0);
    let opts = SimOptions {
        horizon,
        costs: saved.costs.clone(),
        record_every: 1000,
        ..Default::default()
    };
    let t0 = std::time::Instant::now();
    let tr = simulate_with(&ctrl, &x0, &Gamma::sine(q, 1.0, 0.0), &opts)?;
    let s = &tr.summary;
    println!(
        "{} plants, n̄ = {n}, l = {}, dt = {}, {} steps in {:.2?}",
        ctrl.plant().n_plants(),
        ctrl.observability_index(),
        ctrl.dt(),
        s.steps,
        t0.elapsed()
    );
    println!("t        |x|        |x − x̂|    u0        u1        s");
    for i in (0..tr.t.len()).step_by((tr.t.len() / 20).max(1)) {
        let x = tr.x.row(i);
        let e: f64 = x
            .iter()
            .zip(tr.x_hat.row(i))
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt();
        let nx: f64 = x.iter().map(|a| a * a).sum::<f64>().sqrt();
        println!(
            "{:<8.3} {:<10.4} {:<10.3e} {:<9.4} {:<9.4} {:.2e}",
            tr.t[i],
            nx,
            e,
            tr.u0.row(i)[0],
            tr.u1.row(i)[0],
            tr.s.row(i)[0]
        );
    }
    println!(
        "max |s| = {:.3e} (β·dt ≤ {:.3e})",
        s.max_abs_s, s.max_beta_dt
    );
    println!(
        "settled error (t ≥ {}) = {:.3e}, settling time {:?}",
        s.settle_time, s.settled_error, s.settling_time
    );
    if let Some(c) = &s.costs {
        println!("achieved costs {c:?}");
        if let Some(d) = &s.designed_costs {
            println!("designed costs {d:?}");
        }
        if let Some(r) = s.worst_cost_rel_error {
            println!("worst vs designed value: {:+.3} %", 100.0 * r);
        }
    }
    if let Some(e) = &tr.diverged {
        println!("diverged: {e}");
    }
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let res = match args.as_slice() {
        [flag, path] if flag == "--write-example" => write_example(path),
        [path] => run(path, None),
        [path, t] => match t.parse() {
            Ok(t) => run(path, Some(t)),
            Err(_) => {
                eprintln!("T must be a number");
                return ExitCode::FAILURE;
            }
        },
        _ => {
            eprintln!("usage: run_saved path.json [T]  |  run_saved --write-example path.json");
            return ExitCode::FAILURE;
        }
    };
    match res {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
