//! The closed loop of docs/method.md §5 on the docs/method.md §6 example and on random systems: invariants and
//! bounds, never pointwise values.
use nalgebra::{DMatrix, DVector};
use oism_core::{Coordinates, Error, Profile, State};
use oism_design::simulate::{
    discretise, simulate_with, Amplitude, Gamma, SimOptions, Sine, SplitMix64,
};
use oism_design::tuning::{Bound, BoundKind, ControllerSpec, InjectionKind};
use oism_design::{minmax_lq, testing, CostWeights, MultiPlant, SavedController};
use std::sync::Arc;

fn paper_x0_off() -> DVector<f64> {
    let mut x0 = testing::paper_x0();
    for (i, v) in x0.iter_mut().enumerate() {
        *v += if i % 2 == 0 { 0.3 } else { -0.3 };
    }
    x0
}

fn lqr_controller(sys: &MultiPlant, spec: &ControllerSpec, horizon: f64) -> oism_core::Controller {
    let sched = testing::lqr_schedule(sys).unwrap();
    let d = testing::d_table(sys, horizon, 100).unwrap();
    spec.build(sys, sched, d, horizon).unwrap().0
}

fn sine() -> Gamma {
    Gamma::sine(1.0, 1.0, 0.0)
}

fn opts(horizon: f64, settle: f64, record_every: usize) -> SimOptions {
    SimOptions {
        horizon: Some(horizon),
        settle_time: Some(settle),
        record_every,
        ..Default::default()
    }
}

/// Every observer variant starts with s(0) = 0 and s^k(0) = 0 bit-exactly.
#[test]
fn starts_on_the_surface_exactly() {
    let paper = testing::paper_example();
    let (l2, _, _) = testing::random_l2_case(1);
    for (sys, x0) in [
        (&paper, paper_x0_off()),
        (&l2, DVector::from_element(10, 0.3)),
    ] {
        for inj in [
            InjectionKind::UnitVector,
            InjectionKind::SuperTwisting,
            InjectionKind::Differentiator,
        ] {
            for coords in [Coordinates::Paper, Coordinates::SlidingCompensated] {
                let mut spec = ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-4);
                spec.injection = inj;
                spec.coordinates = coords;
                if inj == InjectionKind::SuperTwisting {
                    spec.filter_order = 0;
                }
                spec.x_tilde0 = Some(DVector::from_element(sys.n(), 0.1));
                let ctrl = lqr_controller(sys, &spec, 1.0);
                let y0 = &sys.c * &x0;
                let xt0 = vec![0.1; sys.n()];
                let mut st = State::new(&ctrl, y0.as_slice(), Some(&xt0)).unwrap();
                let mut u = vec![0.0; sys.m()];
                ctrl.step(&mut st, 0, y0.as_slice(), &mut u).unwrap();
                assert!(st.s().iter().all(|v| *v == 0.0), "s(0) = {:?}", st.s());
                for k in 1..=sys.observability_index {
                    let sk = st.observer().s_level(k);
                    if inj == InjectionKind::Differentiator && k > 1 {
                        continue; // the differentiator has one sliding variable
                    }
                    assert!(
                        sk.iter().all(|v| *v == 0.0),
                        "{inj:?} {coords:?}: s^{k}(0) = {sk:?}"
                    );
                }
                assert!(u.iter().all(|v| v.is_finite()));
            }
        }
    }
}

/// max |s| = O(β dt) and the estimate settles (§6, dt = 1e-4): stated bound ‖x − x̂‖ ≤ 0.01
/// for t ≥ 2.5 (measured ≈ 1e-3).
#[test]
fn sliding_and_estimate_bounds() {
    let sys = testing::paper_example();
    let ctrl = lqr_controller(
        &sys,
        &ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-4),
        3.0,
    );
    let tr = simulate_with(
        &ctrl,
        paper_x0_off().as_slice(),
        &sine(),
        &opts(3.0, 2.5, 50),
    )
    .unwrap();
    assert!(tr.diverged.is_none());
    let s = &tr.summary;
    assert_eq!(tr.s.row(0)[0], 0.0);
    assert!(
        s.max_abs_s <= 5.0 * s.max_beta_dt,
        "max|s| {} vs β dt {}",
        s.max_abs_s,
        s.max_beta_dt
    );
    assert!(s.settled_error <= 0.01, "settled error {}", s.settled_error);
    assert!(
        s.settling_time.is_some_and(|t| t < 1.0),
        "settling time {:?}",
        s.settling_time
    );
    assert!(s.settled_u0_gap <= 0.01, "u0 gap {}", s.settled_u0_gap);
}

/// The min-max design: each plant's achieved cost within 5 % of the designed h_a(λ*) and the
/// worst within 2 % of the value (output feedback, dt = 1e-4); u0(x̂) tracks u0(x).
#[test]
fn achieved_costs_match_the_min_max_design() {
    let sys = testing::paper_example();
    let x0 = testing::paper_x0();
    let des = minmax_lq(&sys, &x0, 5.0, &Default::default()).unwrap();
    let (ctrl, _gains) = ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-4)
        .from_design(&des)
        .unwrap();
    let costs = CostWeights::from_system(&sys, Some(&des));
    for full_state in [false, true] {
        let o = SimOptions {
            costs: Some(costs.clone()),
            full_state,
            settle_time: Some(2.5),
            record_every: 100,
            ..Default::default()
        };
        let tr = simulate_with(&ctrl, x0.as_slice(), &sine(), &o).unwrap();
        let s = &tr.summary;
        let worst = s.worst_cost_rel_error.unwrap();
        let each = s.cost_rel_error.as_ref().unwrap();
        assert!(
            worst.abs() <= 0.02,
            "full_state {full_state}: worst {worst}"
        );
        assert!(
            each.iter().all(|e| e.abs() <= 0.05),
            "full_state {full_state}: {each:?}"
        );
        if full_state {
            assert!(worst.abs() <= 0.005, "full-state worst {worst}");
            assert!(tr.x.data == tr.x_hat.data);
        } else {
            assert!(s.settled_u0_gap <= 0.01, "u0 gap {}", s.settled_u0_gap);
        }
    }
}

/// s' = G C A (x − x̂) + u1 + γ (docs/method.md §2), by finite differences over the samples: the
/// residual is the change of x within a sample, O(dt).
#[test]
fn sliding_variable_identity() {
    let sys = testing::paper_example();
    for dt in [1e-4, 1e-5] {
        let ctrl = lqr_controller(
            &sys,
            &ControllerSpec::new(Bound::Constant(1.0), 1.5, dt),
            1.0,
        );
        let tr = simulate_with(
            &ctrl,
            paper_x0_off().as_slice(),
            &sine(),
            &opts(2000.0 * dt, 1.0, 1),
        )
        .unwrap();
        let gca = ctrl.plant().gca();
        let mut worst = 0.0f64;
        for j in 0..tr.t.len() - 1 {
            let e = DVector::from_column_slice(tr.x.row(j))
                - DVector::from_column_slice(tr.x_hat.row(j));
            let rhs = (gca * e)[0] + tr.u1.row(j)[0] + tr.gamma.row(j)[0];
            let lhs = (tr.s.row(j + 1)[0] - tr.s.row(j)[0]) / dt;
            worst = worst.max((lhs - rhs).abs());
        }
        // |G C A| ≈ 2, |x'| ≲ 50 during the first samples: residual ≤ |GCA|·|x'|·dt/2.
        assert!(worst <= 100.0 * dt, "dt {dt}: residual {worst}");
    }
}

/// The settled estimation error falls at least 3× per decade of dt (τ tied to dt), defaults.
#[test]
fn estimation_error_falls_with_dt() {
    let sys = testing::paper_example();
    let mut errs = vec![];
    for dt in [1e-3, 1e-4, 1e-5] {
        let ctrl = lqr_controller(
            &sys,
            &ControllerSpec::new(Bound::Constant(1.0), 1.5, dt),
            3.0,
        );
        let tr = simulate_with(
            &ctrl,
            paper_x0_off().as_slice(),
            &sine(),
            &opts(3.0, 2.5, 1000),
        )
        .unwrap();
        errs.push(tr.summary.settled_error);
    }
    assert!(
        errs[0] >= 3.0 * errs[1] && errs[1] >= 3.0 * errs[2],
        "{errs:?}"
    );
}

fn l2_case() -> (MultiPlant, DVector<f64>, oism_core::Table) {
    let (sys, used, sched) = testing::random_l2_case(1);
    let mut rng = SplitMix64::new(used + 1000);
    let mut x0 = DVector::from_fn(10, |_, _| rng.normal());
    for a in 0..2 {
        let mut blk = x0.rows_mut(5 * a, 5);
        let nn = blk.norm();
        blk /= nn;
    }
    (sys, x0, sched)
}

fn l2_relative_error(dt: f64, horizon: f64) -> f64 {
    let (sys, x0, sched) = l2_case();
    assert_eq!(sys.observability_index, 2);
    let d = testing::d_table(&sys, horizon, 10).unwrap();
    let (ctrl, gains) = ControllerSpec::new(Bound::Constant(1.0), 1.0, dt)
        .build(&sys, sched, d, horizon)
        .unwrap();
    assert_eq!(gains.injection, InjectionKind::FiniteTime);
    let tr = simulate_with(&ctrl, x0.as_slice(), &sine(), &opts(horizon, 2.5, 1000)).unwrap();
    assert!(tr.diverged.is_none());
    tr.summary.settled_error / tr.summary.max_state
}

/// l = 2 (random N = 2, n = 5, p = 2, m = 1), default options, dt = 1e-4 (debug-friendly).
#[test]
fn l2_random_system_settles() {
    let rel = l2_relative_error(1e-4, 3.0);
    assert!(rel <= 0.01, "settled error {:.1} % of max|x|", 100.0 * rel);
}

/// The target case: l = 2 at dt = 1e-5, settled error ≤ 10 % of max |x|.
#[test]
fn l2_random_system_settles_at_1e5() {
    let rel = l2_relative_error(1e-5, 5.0);
    assert!(rel <= 0.01, "settled error {:.1} % of max|x|", 100.0 * rel);
}

/// The saved JSON reproduces the controller bit for bit.
#[test]
fn save_and_load_round_trip() {
    let sys = testing::paper_example();
    let mut spec = ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-4);
    spec.injection = InjectionKind::SuperTwisting;
    spec.filter_order = 0;
    let sched = testing::lqr_schedule(&sys).unwrap();
    let d = testing::d_table(&sys, 1.0, 10).unwrap();
    let (ctrl, gains) = spec.build(&sys, sched, d, 1.0).unwrap();
    let saved = SavedController::new(
        &ctrl,
        Some(CostWeights::from_system(&sys, None)),
        Some(testing::paper_x0().as_slice().to_vec()),
        Some(1.0),
        Some(&gains),
    );
    let path = std::env::temp_dir().join(format!("oism-roundtrip-{}.json", std::process::id()));
    oism_design::save(&path, &saved).unwrap();
    let back = oism_design::load(&path).unwrap();
    std::fs::remove_file(&path).ok();
    assert_eq!(back.controller, *ctrl.config());
    let ctrl2 = back.build().unwrap();
    let x0 = paper_x0_off();
    let a = simulate_with(&ctrl, x0.as_slice(), &sine(), &opts(0.05, 0.0, 1)).unwrap();
    let b = simulate_with(&ctrl2, x0.as_slice(), &sine(), &opts(0.05, 0.0, 1)).unwrap();
    assert_eq!(a.u.data, b.u.data);
    // A wrong format name is refused.
    let bad = saved
        .to_json()
        .unwrap()
        .replace("oism-controller", "something-else");
    assert!(matches!(
        SavedController::from_json(&bad),
        Err(Error::Value { .. })
    ));
}

/// Bad input gives the documented error variants.
#[test]
fn bad_input_is_refused() {
    let sys = testing::paper_example();
    // The unit-vector hierarchy (the filter's τ is checked against dt).
    let mut spec = ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-4);
    spec.injection = InjectionKind::UnitVector;
    let ctrl = lqr_controller(&sys, &spec, 1.0);
    let cfg = ctrl.config().clone();
    let with = |f: &dyn Fn(&mut oism_core::ControllerConfig)| {
        let mut c = cfg.clone();
        f(&mut c);
        oism_core::Controller::new(c)
    };
    assert!(matches!(with(&|c| c.dt = 0.0), Err(Error::Value { .. })));
    assert!(matches!(
        with(&|c| c.dt = f64::NAN),
        Err(Error::Value { .. })
    ));
    assert!(matches!(
        with(&|c| c.observer.tau = 1e-4),
        Err(Error::Value { .. })
    ));
    assert!(matches!(
        with(&|c| c.observer.l_gain = DMatrix::zeros(9, 5)),
        Err(Error::Shape { .. })
    ));
    assert!(matches!(
        with(&|c| c.schedule.values[3] = f64::NAN),
        Err(Error::Value { .. })
    ));
    assert!(matches!(
        with(&|c| c.d = oism_core::Table::constant(&[0.0; 4]).unwrap()),
        Err(Error::Shape { .. })
    ));
    assert!(matches!(
        with(&|c| c.beta = Profile::Constant(-1.0)),
        Err(Error::Value { .. })
    ));
    assert!(matches!(
        with(&|c| c.plants[0].c = DMatrix::zeros(2, 4)),
        Err(Error::Shape { .. })
    ));
    let mut st = State::new(&ctrl, &[0.0; 6], None).unwrap();
    let mut u = [0.0];
    assert!(matches!(
        ctrl.step(&mut st, 0, &[0.0; 5], &mut u),
        Err(Error::Shape { .. })
    ));
    assert!(matches!(
        ctrl.step(&mut st, 0, &[f64::NAN; 6], &mut u),
        Err(Error::Value { .. })
    ));
    assert!(matches!(
        State::new(&ctrl, &[0.0; 6], Some(&[0.0; 3])),
        Err(Error::Shape { .. })
    ));
    assert!(matches!(
        ControllerSpec::new(Bound::Constant(-1.0), 1.5, 1e-4).build(
            &sys,
            cfg.schedule.clone(),
            cfg.d.clone(),
            1.0
        ),
        Err(Error::Value { .. })
    ));
    assert!(simulate_with(&ctrl, &[0.0; 3], &sine(), &SimOptions::default()).is_err());
}

/// Divergence stops the run with the partial trajectory and a named quantity.
#[test]
fn divergence_is_reported_with_the_partial_trajectory() {
    let sys = testing::paper_example();
    let mut spec = ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-4);
    spec.divergence_limit = Some(1.0);
    let ctrl = lqr_controller(&sys, &spec, 1.0);
    let tr = simulate_with(
        &ctrl,
        paper_x0_off().as_slice(),
        &sine(),
        &opts(1.0, 0.5, 1),
    )
    .unwrap();
    match &tr.diverged {
        Some(Error::Divergence {
            step, quantity, t, ..
        }) => {
            assert_eq!(*step, 0);
            assert_eq!(*t, 0.0);
            assert!(["x_hat", "u", "sigma", "x"].contains(&quantity.as_str()));
        }
        other => panic!("expected a divergence, got {other:?}"),
    }
    // An unstable plant with no control diverges in x, and the run stops there.
    let mut zero = testing::lqr_schedule(&sys).unwrap();
    zero.values.iter_mut().for_each(|v| *v = 0.0);
    let mut spec = ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-3);
    spec.divergence_limit = Some(1e3);
    let (ctrl, _) = spec
        .build(&sys, zero, testing::d_table(&sys, 50.0, 10).unwrap(), 50.0)
        .unwrap();
    let tr = simulate_with(
        &ctrl,
        paper_x0_off().as_slice(),
        &Gamma::Zero,
        &opts(50.0, 1.0, 100),
    )
    .unwrap();
    assert!(
        matches!(tr.diverged, Some(Error::Divergence { .. })),
        "{:?}",
        tr.diverged
    );
    assert!(!tr.t.is_empty() && *tr.t.last().unwrap() < 50.0);
}

#[test]
fn gamma_signals_respect_their_bounds() {
    let m = 2;
    let x = [0.5, -2.0, 1.0];
    let cases = vec![
        Gamma::Constant(Amplitude::Vector(vec![0.3, -0.4])),
        Gamma::sine(1.0, 2.0, 0.3),
        Gamma::Sines(vec![
            Sine {
                amplitude: Amplitude::Scalar(0.5),
                omega: 1.0,
                phase: 0.0,
            },
            Sine {
                amplitude: Amplitude::Vector(vec![0.1, 0.2]),
                omega: 7.0,
                phase: 1.0,
            },
        ]),
        Gamma::Random {
            amplitude: Amplitude::Scalar(1.0),
            seed: 7,
            interval: 0.05,
            smooth: false,
        },
        Gamma::Random {
            amplitude: Amplitude::Vector(vec![1.0, 2.0]),
            seed: 7,
            interval: 0.05,
            smooth: true,
        },
        Gamma::Tanh {
            amplitude: Amplitude::Scalar(0.8),
            c: 3.0,
            index: 1,
        },
    ];
    let mut out = [0.0; 2];
    for g in &cases {
        g.validate(m, 3).unwrap();
        let b = g.bound(m).unwrap();
        for i in 0..2000 {
            let t = i as f64 * 0.0123;
            g.eval(t, &x, &mut out).unwrap();
            let n = (out[0] * out[0] + out[1] * out[1]).sqrt();
            assert!(n <= b * (1.0 + 1e-12), "{g:?} at {t}: {n} > {b}");
        }
    }
    // Random is reproducible from its seed and smooth is continuous.
    let r = &cases[4];
    let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
    r.eval(1.234, &x, &mut a).unwrap();
    r.eval(1.234, &x, &mut b).unwrap();
    assert_eq!(a, b);
    r.eval(0.05 - 1e-9, &x, &mut a).unwrap();
    r.eval(0.05 + 1e-9, &x, &mut b).unwrap();
    assert!((a[0] - b[0]).abs() < 1e-6);
    // A function's error passes through the simulator.
    let sys = testing::paper_example();
    let ctrl = lqr_controller(
        &sys,
        &ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-3),
        1.0,
    );
    let f = Gamma::Function(Arc::new(|t, _x| {
        if t > 0.01 {
            Err(Error::value("gamma", "boom"))
        } else {
            Ok(vec![0.0])
        }
    }));
    let e = simulate_with(&ctrl, paper_x0_off().as_slice(), &f, &opts(1.0, 0.5, 1)).unwrap_err();
    assert!(matches!(e, Error::Value { ref name, .. } if name == "gamma"));
    assert!(Gamma::Tanh {
        amplitude: Amplitude::Scalar(1.0),
        c: 1.0,
        index: 9
    }
    .validate(1, 9)
    .is_err());
    assert!(Gamma::Constant(Amplitude::Vector(vec![1.0]))
        .validate(2, 9)
        .is_err());
}

/// The zero-order-hold discretisation is exact (scalar case against the closed form).
#[test]
fn discretisation_is_exact() {
    let (a, b, dt) = (-0.7, 1.3, 0.1);
    let ds = discretise(
        &DMatrix::from_element(1, 1, a),
        &DMatrix::from_element(1, 1, b),
        dt,
    );
    let phi = (a * dt).exp();
    assert!((ds.phi[(0, 0)] - phi).abs() < 1e-15);
    assert!((ds.gamma_u[(0, 0)] - (phi - 1.0) / a * b).abs() < 1e-15);
    assert!((ds.gamma_d[(0, 0)] - (phi - 1.0) / a).abs() < 1e-15);
}

/// The envelope bound is above |M r(t)| for r' = Â r, |r(0)| = r0 (sampled directions).
#[test]
fn envelope_bounds_the_luenberger_error() {
    let sys = testing::paper_example();
    for bound in [BoundKind::Envelope, BoundKind::Lyapunov] {
        let mut spec = ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-4);
        spec.bound = bound;
        let g = oism_design::tuning::tune(&sys, &spec, 5.0).unwrap();
        let l = DMatrix::from_row_iterator(sys.n(), sys.p(), g.l_gain.iter().flatten().copied());
        let ahat = &sys.a_tilde - &l * &sys.c;
        let cat = &sys.c * &sys.a_tilde;
        let mut rng = SplitMix64::new(3);
        for _ in 0..20 {
            let mut r0 = DVector::from_fn(sys.n(), |_, _| rng.normal());
            r0 *= g.r0 / r0.norm();
            for i in 0..50 {
                let t = i as f64 * 0.1;
                let r = (&ahat * t).exp() * &r0;
                let need = (&cat * &r).norm() * (1.0 + g.m_margin) + g.m_floor;
                assert!(
                    g.m[0].eval(t) >= need * (1.0 - 1e-9),
                    "{bound:?} t {t}: M {} < {need}",
                    g.m[0].eval(t)
                );
            }
        }
        assert!(g.observer_poles_re.iter().all(|p| *p < 0.0));
    }
}

mod prop {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 12, .. ProptestConfig::default() })]
        /// Random well-posed systems: s(0) = 0 exactly, and finite outputs over 300 samples.
        #[test]
        fn random_systems_start_on_the_surface(seed in 0u64..10_000, np in 1usize..3, n in 2usize..4, extra_p in 1usize..2, st in any::<bool>()) {
            let (sys, _) = testing::random_system(seed, np, n, 1 + extra_p, 1, None, -0.5);
            let mut spec = ControllerSpec::new(Bound::Constant(0.5), 1.0, 1e-4);
            if st {
                spec.injection = InjectionKind::SuperTwisting;
                spec.filter_order = 0;
            }
            let sched = match testing::lqr_schedule(&sys) {
                Ok(t) => t,
                Err(_) => return Ok(()),
            };
            let d = testing::d_table(&sys, 1.0, 10).unwrap();
            let (ctrl, _) = spec.build(&sys, sched, d, 1.0).unwrap();
            let x0 = DVector::from_element(sys.n(), 0.5 / (sys.n() as f64).sqrt());
            let g = Gamma::Random { amplitude: Amplitude::Scalar(0.5), seed, interval: 0.01, smooth: true };
            let tr = simulate_with(&ctrl, x0.as_slice(), &g, &opts(0.03, 0.0, 1)).unwrap();
            prop_assert!(tr.diverged.is_none());
            prop_assert!(tr.s.row(0).iter().all(|v| *v == 0.0));
            prop_assert!(tr.u.data.iter().chain(&tr.x_hat.data).all(|v| v.is_finite()));
        }
    }
}
