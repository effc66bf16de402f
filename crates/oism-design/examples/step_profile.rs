//! The N = 64 closed loop (bench `scaling/step/64`'s controller) for profiling the step and
//! hashing its numbers: `step_profile [N] [steps]` (the tuned controller is cached in
//! /tmp/oism_step_N.json). Prints a hash of every x̂ and u.
use nalgebra::DVector;
use oism_core::State;
use oism_design::simulate::{Gamma, PlantSim};
use oism_design::testing::random_system;
use oism_design::{load, minmax_lq, save, Bound, ControllerSpec, MinMaxOptions, SavedController};

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().unwrap_or_else(|| "64".into()).parse().unwrap();
    let steps: usize = args
        .next()
        .unwrap_or_else(|| "3000".into())
        .parse()
        .unwrap();
    let cache = format!("/tmp/oism_step_{n}.json");
    let (sys, _) = random_system(1, n, 4, 2, 1, None, -0.5);
    let x0 = DVector::from_fn(sys.n(), |i, _| ((i * 7) % 5) as f64 * 0.2 - 0.4);
    let saved = match load(&cache) {
        Ok(s) => s,
        Err(_) => {
            let des = minmax_lq(&sys, &x0, 5.0, &MinMaxOptions::default()).unwrap();
            let (ctrl, gains) = ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-4)
                .from_design(&des)
                .unwrap();
            let s = SavedController::new(&ctrl, None, None, None, Some(&gains));
            save(&cache, &s).unwrap();
            load(&cache).unwrap()
        }
    };
    let ctrl = saved.build().unwrap();
    let mut sim = PlantSim::new(&ctrl, x0.as_slice()).unwrap();
    let mut y = vec![0.0; ctrl.p()];
    sim.output(&mut y);
    let mut st = State::new(&ctrl, &y, None).unwrap();
    let (mut u, mut g) = (vec![0.0; ctrl.m()], vec![0.0; ctrl.m()]);
    let d = ctrl.config().d.values[..ctrl.n()].to_vec();
    let gamma = Gamma::sine(1.0, 1.0, 0.0);
    let mut h: u64 = 0xcbf29ce484222325;
    let mut mix = |v: f64| {
        h ^= v.to_bits();
        h = h.wrapping_mul(0x100000001b3);
    };
    let t0 = std::time::Instant::now();
    for k in 0..steps {
        let t = k as f64 * ctrl.dt();
        sim.output(&mut y);
        ctrl.step(&mut st, k, &y, &mut u).unwrap();
        st.x_hat().iter().for_each(|v| mix(*v));
        u.iter().for_each(|v| mix(*v));
        gamma.eval(t, sim.x(), &mut g).unwrap();
        for i in 0..u.len() {
            g[i] += u[i];
        }
        sim.advance(&g, &d);
    }
    let el = t0.elapsed();
    println!(
        "N = {n}, {steps} steps: hash {h:016x}, fallback {:?}, {:.2} us/step",
        st.observer().fallback(),
        el.as_secs_f64() * 1e6 / steps as f64
    );
}
