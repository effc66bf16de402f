//! End to end for N random plants (n = 4, p = 2, m = 1, the benchmark family of BENCHMARKS.md):
//! the min-max design, the default tuning, and `simulate` over T = 5 — for timings outside
//! criterion and the peak memory (`/usr/bin/time -v`):
//! `cargo run --release -p oism-design --example loop_scaling -- N|paper [dt] [record_every]`
//! (`paper`: the docs/method.md §6 example instead of the random family).
use nalgebra::DVector;
use oism_design::testing::random_system;
use oism_design::{minmax_lq, simulate, Bound, ControllerSpec, Gamma, MinMaxOptions};
use std::time::Instant;

#[path = "common/cpu.rs"]
mod cpu;
use cpu::cpu_seconds;

fn main() {
    let mut args = std::env::args().skip(1);
    let which = args.next().unwrap_or_else(|| "64".into());
    let dt: f64 = args.next().map(|s| s.parse().unwrap()).unwrap_or(1e-4);
    let every: usize = args.next().map(|s| s.parse().unwrap()).unwrap_or(100);
    let (sys, x0) = if which == "paper" {
        (
            oism_design::examples::paper_system(),
            oism_design::examples::paper_x0(),
        )
    } else {
        let (sys, _) = random_system(1, which.parse().unwrap(), 4, 2, 1, None, -0.5);
        let x0 = DVector::from_fn(sys.n(), |i, _| ((i * 7) % 5) as f64 * 0.2 - 0.4);
        (sys, x0)
    };
    let nplants = sys.n_plants();
    let c0 = cpu_seconds();
    let t = Instant::now();
    let des = minmax_lq(&sys, &x0, 5.0, &MinMaxOptions::default()).unwrap();
    let t_design = t.elapsed();
    let c1 = cpu_seconds();
    let t = Instant::now();
    let (ctrl, gains) = ControllerSpec::new(Bound::Constant(1.0), 2.0, dt)
        .from_design(&des)
        .unwrap();
    let t_tune = t.elapsed();
    let c2 = cpu_seconds();
    let t = Instant::now();
    let tr = simulate(
        &ctrl,
        x0.as_slice(),
        &Gamma::sine(1.0, 1.0, 0.0),
        5.0,
        false,
        every,
    )
    .unwrap();
    let t_sim = t.elapsed();
    let samples = tr.summary.steps + 1;
    eprintln!(
        "N = {nplants} (n̄ = {}, l = {}, {:?}): design {t_design:?} (CPU {:.2} s), tuning {t_tune:?} \
         (CPU {:.2} s), simulate {t_sim:?} \
         = {:.0} samples/s; schedule {} rows x {} numbers, {} recorded rows; H⁺ product {} \
         multiply-adds ({}); diverged: {}",
        sys.n(),
        gains.observability_index,
        gains.injection,
        c1 - c0,
        c2 - c1,
        samples as f64 / t_sim.as_secs_f64(),
        des.schedule.rows(),
        des.schedule.width,
        tr.t.len(),
        ctrl.observer().pinv_cost(),
        if ctrl.observer().structured_pinv() { "block + low rank" } else { "dense" },
        tr.diverged.is_some()
    );
}
