//! Hostile input to every Rust entry point (issue 6): shapes, NaN/Inf, indefinite weights,
//! broken assumptions, bad times. Each call must return `Ok` or a named `Error`, never panic.
//! (proptest stands in for cargo-fuzz, which needs a nightly toolchain this machine lacks.)
use nalgebra::{DMatrix, DVector};
use oism_core::State;
use oism_design::riccati::{finite_horizon_lq, GridInput};
use oism_design::simulate::{simulate_with, Gamma, SimOptions};
use oism_design::tuning::{Bound, ControllerSpec};
use oism_design::{examples, minmax_lq, Error, KnownInput, MinMaxOptions, MultiPlant, Plant};
use proptest::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Values that break things: NaN, ±Inf, huge, tiny, zero, and ordinary numbers.
fn nasty() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -2.0f64..2.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(0.0),
        1 => Just(1e300),
        1 => Just(-1e-300),
    ]
}

fn matrix(max: usize) -> impl Strategy<Value = DMatrix<f64>> {
    (0..=max, 0..=max).prop_flat_map(|(r, c)| {
        proptest::collection::vec(nasty(), r * c).prop_map(move |v| DMatrix::from_vec(r, c, v))
    })
}

/// Runs `f`; a panic fails the property, an `Err` is fine, and an `Ok` is returned.
fn no_panic<T>(
    what: &str,
    f: impl FnOnce() -> Result<T, Error>,
) -> Result<Option<T>, TestCaseError> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(v)) => Ok(Some(v)),
        Ok(Err(e)) => {
            prop_assert!(!e.to_string().is_empty(), "{what}: empty error message");
            Ok(None)
        }
        Err(_) => Err(TestCaseError::fail(format!("{what} panicked"))),
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, .. ProptestConfig::default() })]

    #[test]
    fn plant_and_system_constructors(a in matrix(4), b in matrix(4), c in matrix(4), q in matrix(4), r in matrix(2), d in proptest::collection::vec(nasty(), 0..5)) {
        let plant = no_panic("Plant::new", || Plant::new(a.clone(), b.clone(), c.clone(), Some(q.clone()), None, KnownInput::Constant(DVector::from_vec(d.clone()))))?;
        if let Some(p) = plant {
            let sys = no_panic("MultiPlant::new", || MultiPlant::new(vec![p.clone(), p], r.clone()))?;
            if let Some(sys) = sys {
                let x0 = DVector::from_element(sys.n(), 0.5);
                no_panic("minmax_lq", || minmax_lq(&sys, &x0, 1.0, &MinMaxOptions { max_iterations: 30, ..Default::default() }))?;
            }
        }
    }

    #[test]
    fn finite_horizon_lq_any_input(a in matrix(3), b in matrix(3), q in matrix(3), r in matrix(2), g in matrix(3), t in nasty(), steps in proptest::option::of(0usize..40)) {
        no_panic("finite_horizon_lq", || finite_horizon_lq(&a, &b, &q, &r, t, &g, GridInput::Zero, steps))?;
    }

    #[test]
    fn controller_spec_and_step(q in prop_oneof![3 => Just(1.0), 1 => nasty()], mu in prop_oneof![3 => Just(2.0), 1 => nasty()], dt in prop_oneof![3 => Just(1e-3), 1 => nasty()], tau in proptest::option::of(nasty()), y in proptest::collection::vec(nasty(), 0..8), k in 0usize..1_000_000) {
        let sys = examples::paper_system();
        let des = minmax_lq(&sys, &examples::paper_x0(), 1.0, &MinMaxOptions::default()).unwrap();
        let mut spec = ControllerSpec::new(Bound::Constant(q), mu, dt);
        spec.tau = tau;
        let built = no_panic("ControllerSpec::from_design", || spec.from_design(&des))?;
        if let Some((ctrl, _)) = built {
            let st = no_panic("State::new", || State::new(&ctrl, &y, None))?;
            let y6 = if y.len() == 6 && y.iter().all(|v| v.is_finite()) { y.clone() } else { vec![0.1; 6] };
            let mut st = match st { Some(s) => s, None => State::new(&ctrl, &y6, None).unwrap() };
            let mut u = vec![0.0; 1];
            for j in 0..3 {
                no_panic("step", || ctrl.step(&mut st, k + j, &y, &mut u))?;
            }
            let mut u_bad = vec![0.0; 3];
            no_panic("step with a wrong u buffer", || ctrl.step(&mut st, k, &y6, &mut u_bad))?;
            let x0 = vec![mu; y.len().max(1)];
            no_panic("simulate_with", || simulate_with(&ctrl, &x0, &Gamma::sine(q, 1.0, 0.0), &SimOptions { horizon: Some(0.01), ..Default::default() }))?;
        }
    }
}

#[test]
fn step_refuses_bad_samples_with_named_errors() {
    let sys = examples::paper_system();
    let des = minmax_lq(&sys, &examples::paper_x0(), 1.0, &MinMaxOptions::default()).unwrap();
    let (ctrl, _) = ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-3)
        .from_design(&des)
        .unwrap();
    let mut st = State::new(&ctrl, &[0.1; 6], None).unwrap();
    let mut u = [0.0];
    let nan = [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0];
    for y in [&nan[..], &[0.1; 5][..]] {
        let e = ctrl.step(&mut st, 0, y, &mut u).unwrap_err();
        assert!(
            matches!(
                e,
                Error::Value { .. } | Error::Shape { .. } | Error::Divergence { .. }
            ),
            "{e:?}"
        );
    }
    let mut u2 = [0.0; 2];
    assert!(ctrl.step(&mut st, 0, &[0.1; 6], &mut u2).is_err());
    // After refusals the state still steps normally.
    ctrl.step(&mut st, 0, &[0.1; 6], &mut u).unwrap();
    assert!(u[0].is_finite());
}

#[test]
fn each_error_kind_names_its_python_class() {
    let cases = [
        (Error::shape("A", "3x3", "2x2"), "ShapeError"),
        (Error::value("R", "must be positive definite"), "ValueError"),
        (
            Error::Assumption {
                assumption: "A4",
                message: "m".into(),
            },
            "AssumptionError",
        ),
        (
            Error::design("clarabel status NumericalError"),
            "DesignError",
        ),
        (
            Error::Divergence {
                t: 1.0,
                step: 10,
                plant: 0,
                quantity: "x_hat".into(),
                value: f64::NAN,
            },
            "DivergenceError",
        ),
    ];
    for (e, kind) in cases {
        let variant = match e {
            Error::Shape { .. } => "ShapeError",
            Error::Value { .. } => "ValueError",
            Error::Assumption { .. } => "AssumptionError",
            Error::Design { .. } => "DesignError",
            Error::Divergence { .. } => "DivergenceError",
            Error::Interrupted => "Interrupted",
        };
        assert_eq!(variant, kind);
        assert!(!e.to_string().is_empty());
    }
}

/// Finite but badly scaled data (issue 6): before the scaled, iteration-capped decompositions
/// these hung for ever (an SVD of an overflowed C Ã^k, a matrix exponential squared 2^64 times).
/// Now each is a named error, quickly.
#[test]
fn badly_scaled_data_is_a_named_error_not_a_hang() {
    use oism_design::linalg::check_lq_scale;
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, -1.0]);
    let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
    let c = DMatrix::<f64>::identity(2, 2);
    let other = Plant::new(&a * 1.1, &b * 1.2, c.clone(), None, None, KnownInput::Zero).unwrap();
    let start = std::time::Instant::now();
    for s in [1e20, 1e80, 1e150, 1e300] {
        let p = Plant::new(&a * s, b.clone(), c.clone(), None, None, KnownInput::Zero).unwrap();
        match MultiPlant::new(vec![p, other.clone()], DMatrix::identity(1, 1)) {
            Err(Error::Value { name, .. }) => assert_eq!(name, "plants", "{s}"),
            Err(Error::Assumption { .. }) => {}
            other => panic!("A·{s}: {other:?}"),
        }
    }
    let (q, r, g) = (
        DMatrix::<f64>::identity(2, 2),
        DMatrix::<f64>::identity(1, 1),
        DMatrix::<f64>::identity(2, 2),
    );
    assert!(check_lq_scale(&a, &b, &r, &q, &g, 5.0).is_ok());
    for (aa, bb, qq, gg, t, name) in [
        (a.clone(), &b * 1e80, q.clone(), g.clone(), 0.5, "B"),
        (a.clone(), b.clone(), &q * 1e150, g.clone(), 0.5, "Q"),
        (&a * 1e40, b.clone(), q.clone(), g.clone(), 0.5, "A"),
        (a.clone(), b.clone(), q.clone(), g.clone(), 1e300, "T"),
        (a.clone(), b.clone(), q.clone(), &g * 1e200, 0.5, "G"),
    ] {
        match check_lq_scale(&aa, &bb, &r, &qq, &gg, t) {
            Err(Error::Value { name: n, .. }) => assert_eq!(n, name),
            other => panic!("{name}: {other:?}"),
        }
    }
    assert!(
        start.elapsed().as_secs_f64() < 10.0,
        "took {:?}",
        start.elapsed()
    );
}

/// The two plants of issue 13 (the second unstable under a control that ignores it).
fn two_plants(d: KnownInput) -> MultiPlant {
    let a1 = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, -1.0]);
    let a2 = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.5, -0.2]);
    let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
    let c = DMatrix::<f64>::identity(2, 2);
    let p1 = Plant::new(a1, b.clone(), c.clone(), None, None, d.clone()).unwrap();
    let p2 = Plant::new(a2, &b * 1.5, c, None, None, d).unwrap();
    MultiPlant::new(vec![p1, p2], DMatrix::identity(1, 1)).unwrap()
}

fn certified(des: &oism_design::MinMaxDesign) {
    let s: f64 = des.weights.iter().sum();
    assert!((s - 1.0).abs() < 1e-9 && des.weights.iter().all(|w| *w >= 0.0));
    for v in [des.value, des.lower_bound, des.gap, des.riccati_residual] {
        assert!(v.is_finite(), "{des:?}");
    }
    assert!(des.gap <= 1e-6 * des.value.abs().max(1.0));
}

/// Issue 13 item 3: iterates whose motion overflows (the unweighted unstable plant over
/// T = 1e3, x0·1e150) used to reach the master as NaN and panic in its eigen-decomposition.
#[test]
fn minmax_survives_overflowing_iterates() {
    let opts = MinMaxOptions::default();
    let sys = two_plants(KnownInput::Zero);
    certified(&minmax_lq(&sys, &DVector::from_element(4, 1.0), 1e3, &opts).unwrap());
    let paper = examples::paper_system();
    let x0 = examples::paper_x0();
    certified(&minmax_lq(&paper, &x0, 1e3, &opts).unwrap());
    let big = minmax_lq(&paper, &(&x0 * 1e150), 50.0, &opts).unwrap();
    certified(&big);
    // 1e6·x0 made Clarabel report DualInfeasible before the master was normalised.
    certified(&minmax_lq(&paper, &(&x0 * 1e6), examples::PAPER_T, &opts).unwrap());
    // T = 1e-300: the residual was +∞ (finite differences over steps of 1e-302).
    certified(&minmax_lq(&sys, &DVector::from_element(4, 1.0), 1e-300, &opts).unwrap());
}

#[test]
fn minmax_beyond_the_float_range_says_what_to_change() {
    let sys = two_plants(KnownInput::Constant(DVector::from_element(2, 1e300)));
    match minmax_lq(
        &sys,
        &DVector::from_element(4, 1.0),
        5.0,
        &MinMaxOptions::default(),
    ) {
        Err(Error::Design { message }) => {
            assert!(message.contains("scale x0 and d down"), "{message}");
            assert!(!message.contains("internal error"), "{message}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn residual_and_gamma_bounds_stay_finite() {
    let one = DMatrix::<f64>::identity(1, 1);
    let lq =
        finite_horizon_lq(&one, &one, &one, &one, 1e-300, &one, GridInput::Zero, None).unwrap();
    assert!(
        lq.residual.is_finite() && lq.residual <= 1.0,
        "{}",
        lq.residual
    );
    use oism_design::simulate::Amplitude;
    assert_eq!(Amplitude::Scalar(1e200).norm(1), 1e200);
    assert!((Amplitude::Vector(vec![1e200, -1e200]).norm(2) / 1e200 - 2f64.sqrt()).abs() < 1e-15);
    assert_eq!(
        Gamma::Constant(Amplitude::Scalar(1e200)).bound(4),
        Some(2e200)
    );
}

/// Issue 13 item 1: a cancellation check installed around long work stops it with
/// `Error::Interrupted` (simulate, the Riccati sweep, min-max, the tuning, a sweep).
#[test]
fn long_work_stops_when_its_check_says_so() {
    use oism_design::interrupt::with_check;
    use std::sync::Arc;
    let stop = || -> oism_design::interrupt::Check { Arc::new(|| true) };
    let paper = examples::paper_system();
    let x0 = examples::paper_x0();
    let opts = MinMaxOptions::default();
    let r = with_check(stop(), || minmax_lq(&paper, &x0, examples::PAPER_T, &opts));
    assert!(matches!(r, Err(Error::Interrupted)), "{r:?}");
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, -1.0]);
    let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
    let i2 = DMatrix::<f64>::identity(2, 2);
    let r = with_check(stop(), || {
        finite_horizon_lq(
            &a,
            &b,
            &i2,
            &DMatrix::identity(1, 1),
            5.0,
            &i2,
            GridInput::Zero,
            None,
        )
    });
    assert!(matches!(r, Err(Error::Interrupted)));
    let des = minmax_lq(&paper, &x0, examples::PAPER_T, &opts).unwrap();
    let spec = ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-3);
    let r = with_check(stop(), || spec.from_design(&des));
    assert!(matches!(r, Err(Error::Interrupted)));
    let (ctrl, _) = spec.from_design(&des).unwrap();
    let r = with_check(stop(), || {
        simulate_with(
            &ctrl,
            x0.as_slice(),
            &Gamma::sine(1.0, 1.0, 0.0),
            &SimOptions::default(),
        )
    });
    assert!(matches!(r, Err(Error::Interrupted)));
    let weights = oism_design::CostWeights::from_system(&paper, Some(&des));
    let sweep_spec = oism_design::sweep::SweepSpec {
        seed: 1,
        x0: oism_design::sweep::X0Dist::Ball { mu: 1.0 },
        gamma: oism_design::sweep::GammaDist::RandomSines {
            q: 1.0,
            k: 2,
            omega_min: 0.5,
            omega_max: 2.0,
        },
        horizon: Some(0.5),
        settle_time: None,
    };
    let r = with_check(stop(), || {
        oism_design::sweep::sweep(&ctrl, &weights, &sweep_spec, &[0, 1, 2, 3])
    });
    assert!(matches!(r, Err(Error::Interrupted)), "{r:?}");
    // Without a check the same calls succeed.
    assert!(simulate_with(
        &ctrl,
        x0.as_slice(),
        &Gamma::sine(1.0, 1.0, 0.0),
        &SimOptions {
            horizon: Some(0.1),
            ..Default::default()
        }
    )
    .is_ok());
}

/// dt against the horizon has one rule, in the tuning (Python and configs defer to it): dt < T.
#[test]
fn dt_must_be_below_the_horizon_for_rust_callers_too() {
    let des = oism_design::testing::paper_design().unwrap();
    for dt in [des.horizon, 2.0 * des.horizon] {
        let spec = ControllerSpec::new(Bound::Constant(1.0), 2.0, dt);
        match spec.from_design(&des) {
            Err(oism_core::Error::Value { name, message }) => {
                assert_eq!(name, "dt");
                assert!(message.contains("horizon"), "{message}");
            }
            other => panic!(
                "dt = {dt}: expected a named dt error, got {:?}",
                other.map(|_| ())
            ),
        }
    }
}
