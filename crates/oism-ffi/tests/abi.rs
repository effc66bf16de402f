//! The C ABI against the Rust loop: the same u bit for bit, and every status code.
use oism_core::embedded::{OwnedTables, ProfileView, State, SwitchingLaw, TableView, Tables};
use oism_design::examples::{paper_system, paper_x0, PAPER_T};
use oism_design::simulate::PlantSim;
use oism_design::{minmax_lq, Bound, ControllerSpec, MinMaxOptions};
use oism_ffi::*;
use std::ptr::null;

fn table<T: Copy>(t: &TableView<'_, T>) -> OismTableT<T> {
    OismTableT {
        t0: t.t0,
        h: t.h,
        rows: t.rows,
        width: t.width,
        values: t.values.as_ptr(),
        values_len: t.values.len(),
        slopes: if t.slopes.is_empty() {
            null()
        } else {
            t.slopes.as_ptr()
        },
        slopes_len: t.slopes.len(),
    }
}

fn profile<T: Copy + Default>(p: Option<&ProfileView<'_, T>>) -> OismProfileT<T> {
    let z = T::default();
    let empty = OismTableT {
        t0: z,
        h: z,
        rows: 0,
        width: 0,
        values: null(),
        values_len: 0,
        slopes: null(),
        slopes_len: 0,
    };
    let mk = |kind, c0, c1, rate, table| OismProfileT {
        kind,
        c0,
        c1,
        rate,
        table,
    };
    match p {
        None => mk(OISM_PROFILE_NONE, z, z, z, empty),
        Some(ProfileView::Constant(c)) => mk(OISM_PROFILE_CONSTANT, *c, z, z, empty),
        Some(ProfileView::Exp { c0, c1, rate }) => mk(OISM_PROFILE_EXP, *c0, *c1, *rate, empty),
        Some(ProfileView::Table(t)) => mk(OISM_PROFILE_TABLE, z, z, z, table(t)),
    }
}

fn s<T>(v: &[T]) -> (*const T, usize) {
    (if v.is_empty() { null() } else { v.as_ptr() }, v.len())
}

/// The C struct over Rust tables (what `oism export --c` prints as static data).
fn c_tables<T: Copy + Default>(t: &Tables<'_, T>, windows: &[OismWindowT<T>]) -> OismTablesT<T> {
    let (pl, ob) = (&t.plant, &t.observer);
    let z = T::default();
    macro_rules! f {
        ($v:expr) => {
            s($v)
        };
    }
    let (a_blocks, a_blocks_len) = f!(pl.a_blocks);
    let (c_blocks, c_blocks_len) = f!(pl.c_blocks);
    let (b, b_len) = f!(pl.b);
    let (g, g_len) = f!(pl.g);
    let (gc, gc_len) = f!(pl.gc);
    let (gca, gca_len) = f!(pl.gca);
    let (cb, cb_len) = f!(pl.cb);
    let (atb, atb_len) = f!(pl.atb);
    let (l_gain, l_gain_len) = f!(ob.l_gain);
    let (hold, hold_len) = f!(ob.hold);
    let (e_delta, e_delta_len) = f!(ob.e_delta);
    let (gamma, gamma_len) = f!(ob.gamma);
    let (phi_delta, phi_delta_len) = f!(ob.phi_delta);
    let (window_blocks, window_blocks_len) = f!(ob.window_blocks);
    OismTablesT {
        n: t.n,
        m: t.m,
        p: t.p,
        dt: t.dt,
        horizon: t.horizon,
        schedule: table(&t.schedule),
        d: table(&t.d),
        beta: profile(Some(&t.beta)),
        beta_fallback: profile(t.beta_fallback.as_ref()),
        switching: match t.switching {
            SwitchingLaw::Unit => OismSwitchingT {
                kind: OISM_SWITCHING_UNIT,
                width: z,
            },
            SwitchingLaw::BoundaryLayer { width } => OismSwitchingT {
                kind: OISM_SWITCHING_BOUNDARY_LAYER,
                width,
            },
        },
        divergence_limit: t.divergence_limit,
        plant: OismPlantT {
            x_offsets: pl.x_offsets.as_ptr(),
            y_offsets: pl.y_offsets.as_ptr(),
            offsets_len: pl.x_offsets.len(),
            a_blocks,
            a_blocks_len,
            c_blocks,
            c_blocks_len,
            b,
            b_len,
            g,
            g_len,
            gc,
            gc_len,
            gca,
            gca_len,
            cb,
            cb_len,
            atb,
            atb_len,
        },
        observer: OismObserverT {
            l_gain,
            l_gain_len,
            hold,
            hold_len,
            taylor: ob.taylor,
            e_delta,
            e_delta_len,
            gamma,
            gamma_len,
            phi_delta,
            phi_delta_len,
            windows: windows.as_ptr(),
            windows_len: windows.len(),
            window_blocks,
            window_blocks_len,
            bound: profile(Some(&ob.bound)),
        },
    }
}

fn windows<T: Copy>(t: &Tables<'_, T>) -> Vec<OismWindowT<T>> {
    t.observer
        .windows
        .iter()
        .map(|w| OismWindowT {
            window: w.window,
            spacing: w.spacing,
            points: w.points,
            residual_tol: w.residual_tol,
            error_bound: w.error_bound,
        })
        .collect()
}

fn paper() -> oism_core::Controller {
    let des = minmax_lq(
        &paper_system(),
        &paper_x0(),
        PAPER_T,
        &MinMaxOptions::default(),
    )
    .unwrap();
    ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-3)
        .from_design(&des)
        .unwrap()
        .0
}

#[test]
fn c_abi_steps_as_the_rust_loop() {
    let ctrl = paper();
    let owned: OwnedTables<f64> = ctrl.embedded().unwrap();
    let t = owned.tables();
    let w = windows(&t);
    let c = c_tables(&t, &w);
    // SAFETY: `c` points into `owned` and `w`, alive for the whole test.
    let len = unsafe { oism_state_len(&c) };
    assert_eq!(len, OISM_STATE_HEADER_BYTES / 8 + t.state_len());
    let mut storage = vec![0.0f64; len];
    let mut buf = owned.state_buffer();
    let x0 = paper_x0();
    let mut sim = PlantSim::new(&ctrl, x0.as_slice()).unwrap();
    let mut y = vec![0.0; t.p];
    sim.output(&mut y);
    let mut st = State::new(&t, &mut buf, &y, None).unwrap();
    // SAFETY: storage has `len` scalars, y has p̄; x_tilde0 NULL.
    let r = unsafe { oism_init(&c, storage.as_mut_ptr(), len, y.as_ptr(), null()) };
    assert_eq!(r, OismStatus::OismOk);
    let (mut u, mut u_c) = (vec![0.0; t.m], vec![0.0; t.m]);
    let d = ctrl.config().d.values.clone();
    for k in 0..2000 {
        if k > 0 {
            sim.output(&mut y);
        }
        t.step(&mut st, k, &y, &mut u).unwrap();
        // SAFETY: as above; u_c has room for m.
        let r = unsafe {
            oism_step(
                &c,
                storage.as_mut_ptr(),
                len,
                k,
                y.as_ptr(),
                u_c.as_mut_ptr(),
            )
        };
        assert_eq!(r, OismStatus::OismOk, "sample {k}");
        assert_eq!(u, u_c, "sample {k}");
        sim.advance(&u, &d);
    }
    let mut dd = vec![0.0; t.n];
    // SAFETY: dd has room for n̄.
    let r = unsafe { oism_known_input(&c, 0.3, dd.as_mut_ptr()) };
    assert_eq!(r, OismStatus::OismOk);
    assert_eq!(dd, d);
}

#[test]
fn every_status_is_reachable_and_named() {
    let ctrl = paper();
    let owned: OwnedTables<f64> = ctrl.embedded().unwrap();
    let t = owned.tables();
    let w = windows(&t);
    let c = c_tables(&t, &w);
    // SAFETY: `c` points into live vectors of the stated lengths.
    let len = unsafe { oism_state_len(&c) };
    let y = vec![0.1; t.p];
    let mut u = vec![0.0; t.m];
    let mut storage = vec![0.0f64; len];
    let sp = storage.as_mut_ptr();
    // SAFETY: the pointers are into live vectors of the stated lengths, or NULL where the test
    // says so.
    unsafe {
        assert_eq!(oism_state_len(null()), 0);
        assert_eq!(
            oism_init(null(), sp, len, y.as_ptr(), null()),
            OismStatus::OismErrNull
        );
        assert_eq!(
            oism_init(&c, sp, len - 1, y.as_ptr(), null()),
            OismStatus::OismErrStorage
        );
        // Never started.
        assert_eq!(
            oism_step(&c, sp, len, 0, y.as_ptr(), u.as_mut_ptr()),
            OismStatus::OismErrState
        );
        let mut bad = c;
        bad.observer.l_gain_len -= 1;
        assert_eq!(oism_state_len(&bad), 0);
        assert_eq!(
            oism_init(&bad, sp, len, y.as_ptr(), null()),
            OismStatus::OismErrTables
        );
        let mut bad = c;
        bad.beta.kind = 7;
        assert_eq!(
            oism_init(&bad, sp, len, y.as_ptr(), null()),
            OismStatus::OismErrTables
        );
        let mut bad = c;
        bad.schedule.values = null();
        assert_eq!(
            oism_init(&bad, sp, len, y.as_ptr(), null()),
            OismStatus::OismErrNull
        );
        let nan = vec![f64::NAN; t.p];
        assert_eq!(
            oism_init(&c, sp, len, nan.as_ptr(), null()),
            OismStatus::OismErrNotFinite
        );
        assert_eq!(
            oism_init(&c, sp, len, y.as_ptr(), null()),
            OismStatus::OismOk
        );
        assert_eq!(
            oism_step(&c, sp, len, 0, nan.as_ptr(), u.as_mut_ptr()),
            OismStatus::OismErrNotFinite
        );
        // Other tables (a copy at another address) are refused.
        let copy = c;
        assert_eq!(
            oism_step(&copy, sp, len, 0, y.as_ptr(), u.as_mut_ptr()),
            OismStatus::OismErrState
        );
        // Moved storage is refused.
        let mut moved = storage.clone();
        assert_eq!(
            oism_step(&c, moved.as_mut_ptr(), len, 0, y.as_ptr(), u.as_mut_ptr()),
            OismStatus::OismErrState
        );
        assert_eq!(
            oism_step(&c, sp, len, 0, y.as_ptr(), u.as_mut_ptr()),
            OismStatus::OismOk
        );
        // A divergence: y far beyond the limit.
        let huge = vec![1e300; t.p];
        assert_eq!(
            oism_step(&c, sp, len, 1, huge.as_ptr(), u.as_mut_ptr()),
            OismStatus::OismErrDivergence
        );
        assert_eq!(
            oism_step(&c, sp, len, 2, y.as_ptr(), u.as_mut_ptr()),
            OismStatus::OismErrState
        );
        for code in 0..=6 {
            let name = std::ffi::CStr::from_ptr(oism_status_name(code))
                .to_str()
                .unwrap();
            assert!(name.starts_with("OISM_"), "{code}: {name}");
        }
    }
}

#[test]
fn f32_abi_runs() {
    let ctrl = paper();
    let owned: OwnedTables<f32> = ctrl.embedded().unwrap();
    let t = owned.tables();
    let w = windows(&t);
    let c = c_tables(&t, &w);
    // SAFETY: `c` points into live vectors; storage, y, u sized as the ABI requires.
    unsafe {
        let len = oism_state_len_f32(&c);
        assert_eq!(len, OISM_STATE_HEADER_BYTES / 4 + t.state_len());
        let mut storage = vec![0.0f32; len];
        let y = vec![0.1f32; t.p];
        let mut u = vec![0.0f32; t.m];
        assert_eq!(
            oism_init_f32(&c, storage.as_mut_ptr(), len, y.as_ptr(), null()),
            OismStatus::OismOk
        );
        for k in 0..100 {
            assert_eq!(
                oism_step_f32(&c, storage.as_mut_ptr(), len, k, y.as_ptr(), u.as_mut_ptr()),
                OismStatus::OismOk
            );
        }
        assert!(u.iter().all(|v| v.is_finite()));
    }
}
