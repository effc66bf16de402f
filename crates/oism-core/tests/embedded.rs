//! The embedded loop (`oism_core::embedded`) against `Controller::step`: the same numbers
//! over whole runs (bit for bit below 32 states, where both use the same kernels' order; to
//! rounding above, where `Controller` uses fused multiply-adds), named errors (no allocation:
//! tests/embedded_no_alloc.rs).
use oism_core::embedded::{self, StepError, Tables};
use oism_core::{Controller, ControllerConfig, Error, Injection, Profile, State, Switching, Table};
use proptest::prelude::*;

mod common;
use common::{config, fill};

/// Largest |a − b| / (1 + |b|_∞) over a slice.
fn rel(a: &[f64], b: &[f64]) -> f64 {
    let s = 1.0 + b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs() / s))
}

/// Runs both loops on the same outputs for `steps` samples; returns the largest relative
/// difference of u, x̂ and s, and whether the observer fell back.
fn compare(cfg: ControllerConfig, steps: usize) -> (f64, bool) {
    let ctrl = Controller::new(cfg).unwrap();
    let owned = ctrl.embedded::<f64>().unwrap();
    let tab = owned.tables();
    let (p, m) = (ctrl.p(), ctrl.m());
    let mut y = vec![0.0; p];
    fill(0, &mut y);
    let mut st = State::new(&ctrl, &y, None).unwrap();
    let mut buf = owned.state_buffer();
    let mut es = embedded::State::new(&tab, &mut buf, &y, None).unwrap();
    let (mut u, mut ue) = (vec![0.0; m], vec![0.0; m]);
    let mut worst = 0.0f64;
    for k in 0..steps {
        fill(k, &mut y);
        ctrl.step(&mut st, k, &y, &mut u).unwrap();
        tab.step(&mut es, k, &y, &mut ue).unwrap();
        worst = worst
            .max(rel(&ue, &u))
            .max(rel(es.x_hat(), st.x_hat()))
            .max(rel(es.s(), st.s()))
            .max(rel(es.sigma(), st.sigma()));
        assert_eq!(es.fallback_sample(), st.observer().fallback_sample());
        assert_eq!(es.beta(), st.beta());
    }
    (worst, st.observer().fallback())
}

#[test]
fn embedded_f64_is_controller_step() {
    // Nine states: every kernel in the same order, so the same numbers bit for bit; with the
    // checked windows (tol) the observer falls back to the prior on these synthetic outputs.
    for tol in [f64::INFINITY, 1e-9] {
        let (d, fell) = compare(config(3, 1, tol), 5_000);
        assert_eq!(d, 0.0, "tol {tol}");
        assert_eq!(fell, tol.is_finite());
    }
    // Two inputs, the boundary layer, a linear schedule, a tabulated d and β.
    let mut c = config(3, 2, f64::INFINITY);
    c.switching = Switching::BoundaryLayer { width: 1.0 };
    c.schedule.slopes.clear();
    let n = 9;
    let mut dv = Vec::new();
    for i in 0..11 {
        dv.extend((0..n).map(|j| 0.1 * (i as f64) * (j as f64 + 1.0).sin()));
    }
    c.d = Table::new(0.0, 0.05, n, dv).unwrap();
    c.beta = Profile::Table(Table::new(0.0, 0.1, 1, vec![5.0, 4.0, 3.0, 2.0]).unwrap());
    assert_eq!(compare(c, 5_000).0, 0.0);
    // 33 states: the structured (Horner) update of the prior; Controller's products of 33
    // rows use fused multiply-adds there, so rounding differs.
    let (d, _) = compare(config(11, 1, f64::INFINITY), 3_000);
    assert!(d <= 1e-12, "n = 33: relative difference {d:.3e}");
}

/// β(t) and the finite-time observer's b(t) as tables on one grid (`Controller::step` locates
/// t once for both): the numbers of the embedded loop, whose lookups are separate; linear and
/// cubic Hermite, with a bound small enough to clip the estimate.
#[test]
fn shared_grid_lookup_is_the_separate_ones() {
    for hermite in [false, true] {
        let mut c = config(3, 1, f64::INFINITY);
        let tab = |v: Vec<f64>, slope: f64| {
            let n = v.len();
            let t = Table::new(0.0, 0.05, 1, v).unwrap();
            if hermite {
                t.with_slopes(vec![slope; n]).unwrap()
            } else {
                t
            }
        };
        c.beta = Profile::Table(tab((0..11).map(|i| 5.0 - 0.3 * i as f64).collect(), -6.0));
        c.beta_fallback = None;
        let b = tab((0..11).map(|i| 1e-3 * (1.0 + i as f64)).collect(), 0.02);
        if let Injection::FiniteTime { bound, .. } = &mut c.observer.injection {
            *bound = Profile::Table(b);
        }
        assert_eq!(compare(c, 5_000).0, 0.0, "hermite {hermite}");
    }
}

#[test]
fn other_estimators_are_refused_by_name() {
    let mut c = config(3, 1, f64::INFINITY);
    c.observer.injection = Injection::UnitVector {
        gains: vec![Profile::Constant(1.0)],
    };
    c.observer.filter_order = 1;
    let e = Controller::new(c).unwrap().embedded::<f64>().unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("finite_time") && msg.contains("unit_vector"),
        "{msg}"
    );
    assert!(matches!(e, Error::Value { .. }), "{e:?}");
}

#[test]
fn validate_names_the_field() {
    let ctrl = Controller::new(config(3, 1, f64::INFINITY)).unwrap();
    let owned = ctrl.embedded::<f64>().unwrap();
    let good = owned.tables();
    assert_eq!(good.validate(), Ok(()));
    assert_eq!(good.state_len(), embedded::state_len(9, 1, 6, 3));
    assert_eq!(good.state_len(), 9 * (12 + 2 * 3) + 10 + 3 * 6);
    let short = &owned.gca[..owned.gca.len() - 1];
    let mut t = good;
    t.plant.gca = short;
    assert_eq!(
        t.validate(),
        Err(StepError::Length {
            name: "plant.gca",
            expected: 9,
            got: 8
        })
    );
    let mut t = good;
    t.dt = -1.0;
    assert!(matches!(
        t.validate(),
        Err(StepError::Invalid { name: "dt", .. })
    ));
    let mut nan = owned.phi_delta.clone();
    nan[4] = f64::NAN;
    let mut t = good;
    t.observer.phi_delta = &nan;
    assert!(matches!(
        t.validate(),
        Err(StepError::NotFinite {
            name: "observer.phi_delta",
            index: 4,
            ..
        })
    ));
    let mut t = good;
    t.observer.windows = &owned.windows[1..2];
    assert!(matches!(
        t.validate(),
        Err(StepError::Length {
            name: "observer.window_blocks",
            ..
        })
    ));
    // A state buffer too short, and a state made for other tables.
    let y = [0.0; 6];
    let mut small = vec![0.0; good.state_len() - 1];
    assert!(matches!(
        embedded::State::new(&good, &mut small, &y, None),
        Err(StepError::Length { name: "state", .. })
    ));
    let other = Controller::new(config(4, 1, f64::INFINITY)).unwrap();
    let other = other.embedded::<f64>().unwrap();
    let mut buf = other.state_buffer();
    let mut st = embedded::State::new(&other.tables(), &mut buf, &[0.0; 8], None).unwrap();
    assert!(matches!(
        good.step(&mut st, 0, &y, &mut [0.0]),
        Err(StepError::Length { name: "state", .. })
    ));
    // Into the crate's error: the same kinds as Controller's.
    let e: oism_core::Error = StepError::Length {
        name: "y",
        expected: 6,
        got: 5,
    }
    .into();
    assert!(matches!(e, Error::Shape { .. }), "{e:?}");
}

#[test]
fn divergence_is_reported_with_step_and_quantity() {
    let mut c = config(3, 1, f64::INFINITY);
    c.divergence_limit = 1.0;
    let ctrl = Controller::new(c).unwrap();
    let owned = ctrl.embedded::<f64>().unwrap();
    let tab = owned.tables();
    let mut buf = owned.state_buffer();
    let mut y = vec![0.0; 6];
    let mut st = embedded::State::new(&tab, &mut buf, &y, None).unwrap();
    let mut cs = State::new(&ctrl, &y, None).unwrap();
    let mut u = [0.0];
    y[0] = 50.0;
    let e = tab.step(&mut st, 3, &y, &mut u).unwrap_err();
    let ce = ctrl.step(&mut cs, 3, &y, &mut u).unwrap_err();
    let StepError::Divergence {
        step, quantity, t, ..
    } = e
    else {
        panic!("{e:?}")
    };
    assert_eq!((step, quantity), (3, "x_hat"));
    assert!((t - 3e-4).abs() < 1e-15);
    assert_eq!(oism_core::Error::from(e), ce);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// Wrong lengths and non-finite entries of y are refused by name, and leave the state as
    /// it was (the next good step gives what it would have given).
    #[test]
    fn bad_input_is_refused_and_changes_nothing(
        len in 0usize..12,
        bad in 0usize..6,
        kind in 0usize..3,
        ulen in 0usize..3,
    ) {
        let ctrl = Controller::new(config(3, 1, f64::INFINITY)).unwrap();
        let owned = ctrl.embedded::<f32>().unwrap();
        let tab = owned.tables();
        let (mut b1, mut b2) = (owned.state_buffer(), owned.state_buffer());
        let y0 = [0.1f32, -0.2, 0.3, 0.0, 0.05, 0.4];
        let mut a = embedded::State::new(&tab, &mut b1, &y0, None).unwrap();
        let mut b = embedded::State::new(&tab, &mut b2, &y0, None).unwrap();
        let mut u = [0.0f32; 1];
        tab.step(&mut a, 0, &y0, &mut u).unwrap();
        tab.step(&mut b, 0, &y0, &mut u).unwrap();
        let mut y = vec![0.25f32; len];
        let r = if len == 6 && ulen == 1 {
            y[bad] = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY][kind];
            tab.step(&mut a, 1, &y, &mut u)
        } else {
            tab.step(&mut a, 1, &y, &mut vec![0.0; ulen])
        };
        match r {
            Err(StepError::Length { name: "y", expected: 6, got }) => prop_assert_eq!(got, len),
            Err(StepError::Length { name: "u_out", expected: 1, got }) => {
                prop_assert_eq!(len, 6);
                prop_assert_eq!(got, ulen);
            }
            Err(StepError::NotFinite { name: "y", index, .. }) => prop_assert_eq!(index, bad),
            other => prop_assert!(false, "unexpected {:?}", other),
        }
        let (mut ua, mut ub) = ([0.0f32], [0.0f32]);
        tab.step(&mut a, 1, &y0, &mut ua).unwrap();
        tab.step(&mut b, 1, &y0, &mut ub).unwrap();
        prop_assert_eq!(ua, ub);
        prop_assert_eq!(a.x_hat(), b.x_hat());
    }
}

/// Tables written by hand (as a firmware image holds them) run without `Controller`.
#[test]
fn hand_written_tables_run() {
    static X_OFF: [usize; 2] = [0, 2];
    static Y_OFF: [usize; 2] = [0, 1];
    // x' = [0 1; 0 0] x + [0; 1] u, y = x1 + x2: C B = 1, G = 1.
    let t: Tables<'static, f32> = Tables {
        n: 2,
        m: 1,
        p: 1,
        dt: 1e-3,
        horizon: 1.0,
        schedule: embedded::TableView {
            t0: 0.0,
            h: 1.0,
            rows: 1,
            width: 3,
            values: &[1.0, 1.0, 0.0],
            slopes: &[],
        },
        d: embedded::TableView {
            t0: 0.0,
            h: 1.0,
            rows: 1,
            width: 2,
            values: &[0.0, 0.0],
            slopes: &[],
        },
        beta: embedded::ProfileView::Constant(0.5),
        beta_fallback: None,
        switching: embedded::SwitchingLaw::BoundaryLayer { width: 1.0 },
        divergence_limit: 1e6,
        plant: embedded::PlantTables {
            x_offsets: &X_OFF,
            y_offsets: &Y_OFF,
            a_blocks: &[0.0, 1.0, 0.0, 0.0],
            c_blocks: &[1.0, 1.0],
            b: &[0.0, 1.0],
            g: &[1.0],
            gc: &[1.0, 1.0],
            gca: &[0.0, 1.0],
            cb: &[1.0],
            atb: &[1.0, -1.0],
        },
        observer: embedded::ObserverTables {
            l_gain: &[0.0, 0.0],
            hold: &[0.0, 0.0],
            taylor: 3,
            e_delta: &[],
            gamma: &[],
            phi_delta: &[],
            windows: &[],
            window_blocks: &[],
            bound: embedded::ProfileView::Constant(1.0),
        },
    };
    assert_eq!(t.validate(), Ok(()));
    let mut buf = [0.0f32; embedded::state_len(2, 1, 1, 0)];
    let mut st = embedded::State::new(&t, &mut buf, &[0.5], None).unwrap();
    let mut u = [0.0f32];
    for k in 0..100 {
        t.step(&mut st, k, &[0.5], &mut u).unwrap();
        assert!(u[0].is_finite());
    }
    assert_eq!(st.steps(), 100);
}

/// A number beyond the scalar's range is refused by the conversion, by name.
#[test]
fn an_f64_beyond_the_f32_range_is_refused() {
    let mut c = config(3, 1, f64::INFINITY);
    c.schedule.values[3] = 1e39;
    let ctrl = Controller::new(c).unwrap();
    assert!(ctrl.embedded::<f64>().is_ok());
    let e = ctrl.embedded::<f32>().unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("schedule") && msg.contains("range"), "{msg}");
}
