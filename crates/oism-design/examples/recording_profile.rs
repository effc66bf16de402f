//! What recording costs in `simulate_with`, without Python (the Rust side of
//! `benches/bench_recording.py`: P1, dt = 1e-4, T = 5, costs and promise as `oism.simulate`
//! passes them): `recording_profile [pairs]` alternates `record_every = 1` and `10^9` and
//! prints the best wall times and the share; `recording_profile 1 once` (or `never once`) runs
//! one of them once, for callgrind.
use oism_design::examples::{paper_system, paper_x0, PAPER_T};
use oism_design::simulate::{simulate_with, Gamma, Promise, SimOptions};
use oism_design::tuning::{Bound, ControllerSpec};
use oism_design::{minmax_lq, CostWeights, MinMaxOptions};
use std::time::Instant;

fn main() {
    let mut args = std::env::args().skip(1);
    let first = args.next().unwrap_or_else(|| "15".into());
    let once = args.next().is_some_and(|a| a == "once");
    let sys = paper_system();
    let x0 = paper_x0();
    let des = minmax_lq(&sys, &x0, PAPER_T, &MinMaxOptions::default()).unwrap();
    let (ctrl, _) = ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-4)
        .from_design(&des)
        .unwrap();
    let opts = |every: usize| SimOptions {
        horizon: Some(5.0),
        record_every: every,
        costs: Some(CostWeights::from_system(&sys, Some(&des))),
        promise: Some(Promise {
            q: Some(1.0),
            mu: Some(1.5),
            x0: Some(x0.as_slice().to_vec()),
        }),
        ..Default::default()
    };
    let gamma = Gamma::sine(1.0, 1.0, 0.0);
    let run = |every: usize| {
        let t = Instant::now();
        let tr = simulate_with(&ctrl, x0.as_slice(), &gamma, &opts(every)).unwrap();
        let el = t.elapsed().as_secs_f64();
        drop(tr);
        el
    };
    if once {
        let every = if first == "1" { 1 } else { 1_000_000_000 };
        eprintln!("{:.2} ms", run(every) * 1e3);
        return;
    }
    let pairs: usize = first.parse().unwrap();
    let (mut rec, mut bare) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..pairs {
        rec = rec.min(run(1));
        bare = bare.min(run(1_000_000_000));
    }
    println!(
        "record_every=1 {:.3} ms, 10^9 {:.3} ms: recording share {:.1} % (best wall)",
        rec * 1e3,
        bare * 1e3,
        (rec - bare) / rec * 100.0
    );
}
