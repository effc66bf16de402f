//! The recording of `simulate_with`: one row-major buffer for every series (a row holds t, x,
//! x̂, y, u, u0, u1, s, u0(x), γ), rows counted up front, shrunk when a run stops early; and the
//! cost sum `simulate_embedded` shares with it (its weights checked the same way).
use oism_core::Error;
use oism_design::simulate::{simulate_embedded, simulate_with, Gamma, SimOptions, Trajectory};
use oism_design::tuning::{Bound, ControllerSpec};
use oism_design::{minmax_lq, testing, CostWeights, MinMaxOptions};

fn paper(dt: f64) -> (oism_core::Controller, oism_design::MinMaxDesign) {
    let sys = testing::paper_example();
    let x0 = testing::paper_x0();
    let des = minmax_lq(&sys, &x0, 1.0, &MinMaxOptions::default()).unwrap();
    let ctrl = ControllerSpec::new(Bound::Constant(1.0), 1.5, dt)
        .from_design(&des)
        .unwrap()
        .0;
    (ctrl, des)
}

/// Every series is a view on one row-major buffer: the blocks side by side in each row (t, x,
/// x̂, y, u, u0, u1, s, u0(x), γ), row i of a block at `i * stride + start`; `row`, indexing,
/// iteration and `to_matrix` read the same numbers in row order.
fn check_layout(tr: &mut Trajectory) {
    let rows = tr.t.len();
    let stride = tr.t.stride();
    assert_eq!((tr.t.start(), tr.t.rows()), (0, rows));
    assert_eq!(tr.t.first(), (rows > 0).then_some(&0.0));
    let mut at = 1;
    let mut blocks = vec![(0, 1, tr.t.to_vec())];
    for s in tr.series() {
        assert_eq!(
            (s.data.start(), s.data.stride(), s.rows()),
            (at, stride, rows)
        );
        let by_rows: Vec<f64> = (0..rows).flat_map(|i| s.row(i).to_vec()).collect();
        let by_iter: Vec<f64> = s.data.iter().copied().collect();
        let by_index: Vec<f64> = (0..s.data.len()).map(|k| s.data[k]).collect();
        assert_eq!(s.data.iter().len(), rows * s.width);
        assert_eq!(by_iter, by_rows);
        assert_eq!(by_index, by_rows);
        assert_eq!(
            s.to_matrix(),
            nalgebra::DMatrix::from_row_slice(rows, s.width, &by_rows)
        );
        assert_eq!(s.data.last(), by_rows.last());
        blocks.push((at, s.width, by_rows));
        at += s.width;
    }
    assert_eq!(stride, at);
    let buf = tr.into_buffer();
    assert_eq!(buf.len(), rows * stride);
    for (start, w, v) in blocks {
        let got: Vec<f64> = buf
            .chunks(stride)
            .flat_map(|r| r[start..start + w].to_vec())
            .collect();
        assert_eq!(got, v);
    }
    assert!(tr.t.is_empty() && tr.x.data.is_empty() && tr.x.data.iter().next().is_none());
}

#[test]
fn every_series_is_a_view_on_one_buffer() {
    let (ctrl, _) = paper(1e-3);
    for every in [1, 3, 7, 1000, 1 << 30] {
        let mut tr = simulate_with(
            &ctrl,
            testing::paper_x0().as_slice(),
            &Gamma::sine(1.0, 1.0, 0.0),
            &SimOptions {
                horizon: Some(1.0),
                record_every: every,
                ..Default::default()
            },
        )
        .unwrap();
        // j = 0, every `every`-th sample and the last (1000 samples after j = 0).
        let steps = 1000;
        let rows = steps / every + 1 + usize::from(steps % every != 0);
        assert_eq!(tr.t.len(), rows, "record_every = {every}");
        assert_eq!(*tr.t.last().unwrap(), 1.0);
        assert_eq!(tr.t[0], 0.0);
        if every == 1 {
            assert!(tr.t.iter().enumerate().all(|(j, t)| *t == j as f64 * 1e-3));
        }
        // A clone shares the buffer; taking it out of the clone copies, the original keeps it.
        let mut clone = tr.clone();
        check_layout(&mut clone);
        assert_eq!(tr.t.len(), rows);
        check_layout(&mut tr);
    }
}

#[test]
fn a_diverged_run_is_packed_to_its_rows() {
    let sys = testing::paper_example();
    let mut zero = testing::lqr_schedule(&sys).unwrap();
    zero.values.iter_mut().for_each(|v| *v = 0.0);
    let mut spec = ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-3);
    spec.divergence_limit = Some(1e3);
    let (ctrl, _) = spec
        .build(&sys, zero, testing::d_table(&sys, 50.0, 10).unwrap(), 50.0)
        .unwrap();
    let mut tr = simulate_with(
        &ctrl,
        testing::paper_x0().as_slice(),
        &Gamma::Zero,
        &SimOptions {
            horizon: Some(50.0),
            record_every: 10,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(matches!(tr.diverged, Some(Error::Divergence { .. })));
    let rows = tr.t.len();
    assert!(rows > 1 && rows < 5001, "{rows}");
    // The rows recorded are the samples 0, 10, 20, … up to the divergence, all finite.
    assert!(tr
        .t
        .iter()
        .enumerate()
        .all(|(i, t)| *t == (10 * i) as f64 * 1e-3));
    assert!(tr
        .series()
        .iter()
        .all(|s| s.data.iter().all(|v| v.is_finite())));
    check_layout(&mut tr);
}

#[test]
fn the_embedded_loop_checks_its_cost_weights() {
    let (ctrl, des) = paper(1e-3);
    let tables = ctrl.embedded::<f64>().unwrap();
    let mut w = CostWeights::from_system(&des.system, Some(&des));
    w.q[1] = nalgebra::DMatrix::identity(2, 2);
    let r = simulate_embedded(
        &ctrl,
        &tables.tables(),
        testing::paper_x0().as_slice(),
        &Gamma::Zero,
        0.1,
        Some(&w),
        false,
        |_, _, _| {},
    );
    assert!(
        matches!(&r, Err(Error::Shape { name, .. }) if name == "costs.q[1]"),
        "{:?}",
        r.err()
    );
}

/// `Controller::lq_control_rows` (u0 at the true state of recorded rows) is `lq_control` bit
/// for bit, row by row: Hermite, linear and constant schedules, one input and more, t inside,
/// on and beyond the grid.
#[test]
fn u0_rows_are_lq_control_bit_for_bit() {
    use oism_core::{Controller, Table};
    use oism_design::simulate::SplitMix64;
    let mut ctrls = vec![paper(1e-3).0];
    for i in 0..6 {
        let (case, des) = testing::suite_case(i, 1.0);
        let spec = ControllerSpec::new(Bound::Constant(case.q), case.mu, 1e-3);
        ctrls.push(spec.from_design(&des).unwrap().0);
    }
    assert!(
        ctrls.iter().any(|c| c.m() > 1),
        "a case with two inputs or more"
    );
    let variants: Vec<Controller> = ctrls
        .iter()
        .flat_map(|c| {
            let mut lin = c.config().clone();
            lin.schedule.slopes.clear();
            let mut one = c.config().clone();
            one.schedule = Table::constant(c.config().schedule.row(0)).unwrap();
            [
                c.clone(),
                Controller::new(lin).unwrap(),
                Controller::new(one).unwrap(),
            ]
        })
        .collect();
    let mut rng = SplitMix64::new(7);
    for c in &variants {
        let (n, m) = (c.n(), c.m());
        let horizon = c.config().horizon;
        // A row: t, x, two numbers of other fields, the output, one more.
        let (x_at, out_at) = (1, 1 + n + 2);
        let stride = out_at + m + 1;
        let rows = 50;
        let mut buf: Vec<f64> = (0..rows * stride).map(|_| rng.normal()).collect();
        for (i, r) in buf.chunks_exact_mut(stride).enumerate() {
            r[0] = match i {
                0 => 0.0,
                1 => -0.1,
                2 => horizon,
                3 => horizon + 0.3,
                4 => c.config().schedule.h * 3.0,
                _ => rng.uniform() * horizon,
            };
        }
        let mut want = buf.clone();
        for r in want.chunks_exact_mut(stride) {
            let mut out = vec![0.0; m];
            c.lq_control(
                r[0],
                &r[x_at..x_at + n],
                &mut vec![0.0; m * (n + 1)],
                &mut out,
            );
            r[out_at..out_at + m].copy_from_slice(&out);
        }
        c.lq_control_rows(&mut buf, stride, 0, x_at, out_at);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&buf),
            bits(&want),
            "n̄ = {n}, m = {m}, hermite = {}",
            c.config().schedule.is_hermite()
        );
    }
}
