//! The tuning alone at N random plants (the loop_scaling family), for profiling and for
//! comparing the gains before and after a change:
//! `cargo run --release -p oism-design --example tune_profile -- N [gains.json]`
//! (the design is cached in /tmp/oism_design_N.json; the gains are written as JSON).
use nalgebra::DVector;
use oism_core::Table;
use oism_design::testing::random_system;
use oism_design::{minmax_lq, Bound, ControllerSpec, MinMaxOptions};
use std::time::Instant;

#[path = "common/cpu.rs"]
mod cpu;
use cpu::cpu_seconds;

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().unwrap_or_else(|| "16".into()).parse().unwrap();
    let out = args.next();
    let cache = format!("/tmp/oism_design_{n}.json");
    let (sys, _) = random_system(1, n, 4, 2, 1, None, -0.5);
    let (schedule, d, horizon): (Table, Table, f64) = match std::fs::read_to_string(&cache) {
        Ok(s) => serde_json::from_str(&s).unwrap(),
        Err(_) => {
            let x0 = DVector::from_fn(sys.n(), |i, _| ((i * 7) % 5) as f64 * 0.2 - 0.4);
            let des = minmax_lq(&sys, &x0, 5.0, &MinMaxOptions::default()).unwrap();
            let v = (des.schedule, des.d_table, des.horizon);
            std::fs::write(&cache, serde_json::to_string(&v).unwrap()).unwrap();
            v
        }
    };
    let spec = ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-4);
    let c0 = cpu_seconds();
    let t = Instant::now();
    let (_ctrl, gains) = spec.build(&sys, schedule, d, horizon).unwrap();
    let wall = t.elapsed();
    let c1 = cpu_seconds();
    eprintln!(
        "N = {n}: tuning + Controller::new {wall:?} (CPU {:.2} s)",
        c1 - c0
    );
    if let Some(path) = out {
        std::fs::write(path, serde_json::to_string_pretty(&gains).unwrap()).unwrap();
    }
}
