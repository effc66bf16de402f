//! `Controller::step` and `step_full_state` never allocate: a counting global allocator
//! watches 10^5 steps of each observer variant.
use nalgebra::DMatrix;
use oism_core::{
    Controller, ControllerConfig, Coordinates, Injection, ObserverConfig, PlantBlocks, Profile,
    State, Table,
};
use stats_alloc::{Region, StatsAlloc, INSTRUMENTED_SYSTEM};
use std::alloc::System;

// `stats_alloc` holds the (unsafe) allocator code, so this crate stays `forbid(unsafe_code)`.
#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

fn plants() -> Vec<PlantBlocks> {
    let c = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.2]);
    let mk = |a: [f64; 3], b: f64| PlantBlocks {
        a: DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, a[0], a[1], a[2]]),
        b: DMatrix::from_row_slice(3, 1, &[0.0, 0.0, b]),
        c: c.clone(),
    };
    vec![
        mk([-1.0, -2.0, -2.0], 1.0),
        mk([0.4, -0.3, -1.0], 1.5),
        mk([-0.5, 0.2, -0.6], 0.8),
    ]
}

fn config(
    injection: Injection,
    coordinates: Coordinates,
    filter_order: usize,
    lag: bool,
) -> ControllerConfig {
    let (n, p, m) = (9, 6, 1);
    // A time-varying schedule on a grid (exercises the interpolation) and a constant d.
    let rows = 51;
    let mut sched = Vec::with_capacity(rows * m * (n + 1));
    for i in 0..rows {
        for j in 0..n {
            sched.push(0.1 * (j as f64 + 1.0) * (1.0 + 0.01 * i as f64));
        }
        sched.push(0.05);
    }
    let mut d = vec![0.0; n];
    for a in 0..3 {
        d[3 * a + 2] = 0.2;
    }
    ControllerConfig {
        plants: plants(),
        dt: 1e-5,
        horizon: 10.0,
        // With slopes: the cubic Hermite lookup the designs produce.
        schedule: Table::new(0.0, 0.02, m * (n + 1), sched.clone())
            .unwrap()
            .with_slopes(sched.iter().map(|v| 0.5 * v).collect())
            .unwrap(),
        d: Table::constant(&d).unwrap(),
        beta: Profile::Exp {
            c0: 1.3,
            c1: 5.0,
            rate: 0.5,
        },
        beta_fallback: Some(Profile::Constant(8.0)),
        observer: ObserverConfig {
            l_gain: DMatrix::from_fn(n, p, |i, j| if i == j { 1.0 } else { 0.0 }),
            tau: 3e-3,
            filter_order,
            injection,
            coordinates,
            lag_compensation: lag,
        },
        switching: oism_core::Switching::default(),
        divergence_limit: 1e12,
    }
}

fn run(cfg: ControllerConfig, full_state: bool, steps: usize) {
    let ctrl = Controller::new(cfg).unwrap();
    let (n, p, m) = (ctrl.n(), ctrl.p(), ctrl.m());
    let mut y = vec![0.0; p];
    let mut x = vec![0.0; n];
    let mut u = vec![0.0; m];
    let fill = |k: usize, y: &mut [f64], x: &mut [f64]| {
        let t = k as f64 * 1e-5;
        for (i, v) in y.iter_mut().enumerate() {
            *v = 0.3 * (t * (i as f64 + 1.0)).sin();
        }
        for (i, v) in x.iter_mut().enumerate() {
            *v = 0.2 * (t + i as f64).cos();
        }
    };
    fill(0, &mut y, &mut x);
    let mut st = State::new(&ctrl, &y, None).unwrap();
    // The counter is process-wide, so an allocation by another thread (the test harness) can
    // land in the window: up to three attempts, one of which must be clean. An allocation in
    // `step` would show in every attempt, `steps` times over.
    let mut k0 = 0;
    let mut seen = vec![];
    for _attempt in 0..3 {
        let region = Region::new(GLOBAL);
        let mut acc = 0.0;
        for k in k0..k0 + steps {
            fill(k, &mut y, &mut x);
            if full_state {
                ctrl.step_full_state(&mut st, k, &y, &x, &mut u).unwrap();
            } else {
                ctrl.step(&mut st, k, &y, &mut u).unwrap();
            }
            acc += u[0] + st.x_hat()[0] + st.s()[0] + st.u0()[0] + st.u1()[0];
        }
        let stats = region.change();
        assert!(acc.is_finite());
        let n = stats.allocations + stats.reallocations;
        if n == 0 {
            return;
        }
        assert!(
            n < steps / 100,
            "step allocates: {stats:?} over {steps} steps"
        );
        seen.push(stats);
        k0 += steps;
    }
    panic!("allocations in every attempt: {seen:?}");
}

#[test]
fn step_does_not_allocate() {
    let uv = || Injection::UnitVector {
        gains: vec![Profile::Exp {
            c0: 0.05,
            c1: 5.0,
            rate: 1.0,
        }],
    };
    // The default observer over 10^5 steps, the other variants over 2·10^4 (debug builds are slow).
    run(
        config(uv(), Coordinates::SlidingCompensated, 2, false),
        false,
        100_000,
    );
    run(config(uv(), Coordinates::Paper, 1, false), false, 20_000);
    // The boundary-layer u1.
    let mut layer = config(uv(), Coordinates::SlidingCompensated, 2, false);
    layer.switching = oism_core::Switching::BoundaryLayer { width: 1.0 };
    run(layer, false, 20_000);
    // A schedule without slopes (older files): the linear lookup.
    let mut linear = config(uv(), Coordinates::SlidingCompensated, 2, false);
    linear.schedule.slopes.clear();
    run(linear, false, 20_000);
    run(
        config(uv(), Coordinates::SlidingCompensated, 3, true),
        false,
        20_000,
    );
    let table = Profile::Table(Table::new(0.0, 0.1, 1, vec![5.0, 4.0, 3.0, 2.0]).unwrap());
    run(
        config(
            Injection::SuperTwisting {
                alpha: vec![table.clone()],
                lambda: vec![Profile::Constant(3.0)],
            },
            Coordinates::SlidingCompensated,
            0,
            false,
        ),
        false,
        20_000,
    );
    run(
        config(
            Injection::Differentiator {
                lipschitz: table,
                lambda: vec![],
            },
            Coordinates::SlidingCompensated,
            0,
            false,
        ),
        false,
        100_000,
    );
    run(
        config(uv(), Coordinates::SlidingCompensated, 2, false),
        true,
        20_000,
    );
    // The finite-time observer: a truncated y(0)-only window, two checked ones (the last
    // repeating), over several periods, with and without its fall-back to the prior.
    for tol in [f64::INFINITY, 1e-9] {
        let w = |window, spacing, floor| oism_core::finite_time::Window {
            window,
            spacing,
            floor,
            residual_tol: tol,
            error_bound: 1e-6,
        };
        run(
            config(
                Injection::FiniteTime {
                    windows: vec![w(0, 1, 1e-3), w(40, 2, 0.0), w(400, 4, 0.0)],
                    bound: Profile::Constant(100.0),
                },
                Coordinates::SlidingCompensated,
                0,
                false,
            ),
            false,
            20_000,
        );
    }
}
