//! f32 against f64 in the firmware loop (`oism_core::embedded`), release only:
//!
//! `cargo run --release -p oism-design --example f32_study -- [cases] [suite T]`
//!
//! For P1 (the paper's example, T = 5, γ = sin t) and the first `cases` systems of the
//! output-feedback suite (`testing::suite_case(i, T)`, default 4 cases, T = 1, γ random within
//! q), at dt = 1e-4 and 1e-5: the default controller of the min-max design, run in closed loop
//! on the exact plant simulator by `simulate_embedded` in f64, in f32, and in f32 with the
//! controller's windows designed for output noise 1e-6 (`ControllerSpec::noise`). Printed as a
//! markdown table (BENCHMARKS.md, "f32 against f64"): |x − x̂| after t_c, worst cost / V*,
//! max|s|/(β dt), when the observer fell back to its prior, and the step's throughput
//! (samples/s), timed on a replay of the run's own outputs (the step alone, not the plant
//! simulator), every loop in the same run, beside `Controller::step`'s on the same outputs.
use oism_core::embedded::{self, Real, Tables};
use oism_core::Controller;
use oism_design::simulate::{simulate_embedded, EmbeddedRun, Gamma};
use oism_design::testing::{self, suite_case};
use oism_design::tuning::{Bound, ControllerSpec};
use oism_design::{CostWeights, MinMaxDesign};
use std::time::Instant;

/// The output noise (σ per sample) the f32 controller's finite-time windows are designed for in
/// the third row: above f32's rounding of the outputs, so that the windows' run-time checks
/// (residual, consistency) allow for it.
const F32_NOISE: f64 = 1e-6;

struct Case {
    name: String,
    des: MinMaxDesign,
    x0: Vec<f64>,
    gamma: Gamma,
    q: f64,
    mu: f64,
    horizon: f64,
}

/// The closed-loop run in `T` and the step's samples/s on a replay of its outputs (best of 3).
fn measure<T: Real>(ctrl: &Controller, c: &Case) -> (EmbeddedRun, f64, f64) {
    let owned = ctrl
        .embedded::<T>()
        .expect("the default controller exports");
    let tab: Tables<'_, T> = owned.tables();
    let costs = CostWeights::from_system(&c.des.system, Some(&c.des));
    let run = simulate_embedded(
        ctrl,
        &tab,
        &c.x0,
        &c.gamma,
        c.horizon,
        Some(&costs),
        true,
        |_, _, _| {},
    )
    .expect("the run");
    let p = ctrl.p();
    let ys: Vec<T> = run.outputs.iter().map(|v| T::from_f64(*v)).collect();
    let samples = ys.len() / p;
    let mut buf = owned.state_buffer();
    let mut u = vec![T::ZERO; ctrl.m()];
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let mut st = embedded::State::new(&tab, &mut buf, &ys[..p], None).unwrap();
        let t0 = Instant::now();
        for k in 0..samples {
            // A divergence (none in these runs) would end the replay; the timing counts it.
            if tab
                .step(&mut st, k, &ys[k * p..(k + 1) * p], &mut u)
                .is_err()
            {
                break;
            }
        }
        std::hint::black_box(&u);
        best = best.min(t0.elapsed().as_secs_f64());
    }
    // `Controller::step` on the same outputs (in f64), timed alike.
    let y64: Vec<f64> = ys.iter().map(|v| v.to_f64()).collect();
    let mut uc = vec![0.0; ctrl.m()];
    let mut best_c = f64::INFINITY;
    for _ in 0..3 {
        let mut st = oism_core::State::new(ctrl, &y64[..p], None).unwrap();
        let t0 = Instant::now();
        for k in 0..samples {
            if ctrl
                .step(&mut st, k, &y64[k * p..(k + 1) * p], &mut uc)
                .is_err()
            {
                break;
            }
        }
        std::hint::black_box(&uc);
        best_c = best_c.min(t0.elapsed().as_secs_f64());
    }
    (run, samples as f64 / best, samples as f64 / best_c)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let cases: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(4);
    let suite_t: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1.0);
    let mut all = Vec::new();
    let des = testing::paper_design().expect("the P1 design");
    all.push(Case {
        name: "P1".into(),
        x0: des.x0.as_slice().to_vec(),
        des,
        gamma: Gamma::sine(1.0, 1.0, 0.0),
        q: 1.0,
        mu: 1.5,
        horizon: testing::PAPER_HORIZON,
    });
    for i in 0..cases {
        let (case, des) = suite_case(i, suite_t);
        all.push(Case {
            name: format!("suite {i}"),
            x0: case.x0.as_slice().to_vec(),
            des,
            gamma: case.gamma.clone(),
            q: case.q,
            mu: case.mu,
            horizon: suite_t,
        });
    }
    println!(
        "| system | n̄ | m | l | dt | T | loop | \\|x − x̂\\| after t_c | worst/V* | max\\|s\\|/(β dt) | fell back at | samples/s | Controller::step samples/s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for dt in [1e-4, 1e-5] {
        for c in &all {
            let build = |noise: f64| {
                let mut spec = ControllerSpec::new(Bound::Constant(c.q), c.mu, dt);
                spec.noise = noise;
                spec.from_design(&c.des)
                    .expect("the default controller builds")
                    .0
            };
            let ctrl = build(0.0);
            let ctrl_n = build(F32_NOISE);
            let runs = [
                ("f64", measure::<f64>(&ctrl, c)),
                ("f32", measure::<f32>(&ctrl, c)),
                ("f32, noise 1e-6", measure::<f32>(&ctrl_n, c)),
            ];
            for (name, (r, rate, rate_c)) in runs {
                println!(
                    "| {} | {} | {} | {} | {dt:e} | {} | {name} | {:.2e} | {} | {:.3} | {} | {:.3e} | {:.3e} |",
                    c.name,
                    ctrl.n(),
                    ctrl.m(),
                    ctrl.observability_index(),
                    c.horizon,
                    r.converged_error,
                    r.worst_cost
                        .map_or("diverged".to_string(), |w| format!("{:.6}", w / c.des.value)),
                    r.max_abs_s / r.max_beta_dt,
                    r.fallback_time
                        .map_or("—".to_string(), |t| format!("{t:.4} s")),
                    rate,
                    rate_c,
                );
            }
        }
    }
}
