//! The output-feedback suite (issue 10): the default controller on ≥ 30 seeded random systems
//! (l = 1..4, N = 2–4, mixed n_a and p_a, m = 1 and 2, T = 2, x(0) random in the A3 ball, γ
//! random within q), judged over the whole run [0, T]:
//!
//! 1. never worse than the prior: |x(0) − x̂(0)| ≤ |x(0) − x̃(0)|, |x − x̂(t)| ≤ 2 b(t) for all t;
//! 2. converged in the designed time: |x − x̂| ≤ 1 % max|x| for t ≥ t_c, t_c ≤ 0.05 T;
//! 3. slides from t = 0: β(t) ≥ |γ(t)| + |GCA(x − x̂)| at every sample, max|s| ≤ 5 max β·dt;
//! 4. delivers the design: worst cost within 2 % of V* and of the full-state run.
//!
//! The table is printed (`cargo test -p oism-design --test output_feedback -- --nocapture`);
//! docs/observer.md quotes it. The dt = 1e-5 subset is in the release suite
//! (`cargo test --release -p oism-design --test output_feedback -- --ignored`).
use oism_design::simulate::{SimOptions, Summary};
use oism_design::testing::{suite_case, suite_options, suite_pair, SuiteCase};
use oism_design::tuning::{Bound, ControllerSpec};
use oism_design::MinMaxDesign;

const HORIZON: f64 = 2.0;

struct Row {
    case: SuiteCase,
    of: Summary,
    fs: Summary,
    value: f64,
    t_c: f64,
}

fn run(i: usize, dt: f64, noise: f64, plant_error: f64) -> Row {
    let (case, des): (SuiteCase, MinMaxDesign) = suite_case(i, HORIZON);
    let mut spec = ControllerSpec::new(Bound::Constant(case.q), case.mu, dt);
    spec.noise = noise;
    let (ctrl, gains) = spec
        .from_design(&des)
        .expect("the default controller builds");
    let opts = SimOptions {
        record_every: 1 << 30,
        ..suite_options(&case, &des, HORIZON, noise, plant_error)
            .expect("the perturbed plant is well posed")
    };
    let (of, fs) = suite_pair(&ctrl, &case, &opts).unwrap();
    assert!(
        of.diverged.is_none() && fs.diverged.is_none(),
        "case {i} diverged"
    );
    Row {
        case,
        of: of.summary,
        fs: fs.summary,
        value: des.value,
        t_c: gains.t_c,
    }
}

fn table(rows: &[Row], dt: f64) {
    eprintln!("output-feedback suite, dt = {dt:e}, T = {HORIZON}:");
    eprintln!(
        "case  l N m  n̄ p̄ | x̂(0)/prior max|e|/2b   t_c  e(t≥t_c)/max|x| max|s|/βdt β-margin | worst/V*  worst/fs"
    );
    for r in rows {
        let s = &r.case.system;
        eprintln!(
            "{:4} {:2} {} {} {:3} {:2} | {:10.3} {:9.3} {:6.4} {:15.2e} {:10.2} {:8.3} | {:8.5} {:8.5}",
            r.case.index,
            s.observability_index,
            s.n_plants(),
            s.m(),
            s.n(),
            s.p(),
            r.of.initial_error / r.of.prior_error,
            r.of.max_error_over_bound.unwrap_or(f64::NAN),
            r.t_c,
            r.of.converged_error / r.of.max_state,
            r.of.max_abs_s / r.of.max_beta_dt,
            r.of.min_sliding_margin,
            r.of.worst_cost.unwrap() / r.value,
            r.of.worst_cost.unwrap() / r.fs.worst_cost.unwrap(),
        );
    }
}

/// The four targets; returns the failures (case, what).
fn targets(rows: &[Row], cost: bool) -> Vec<String> {
    let mut bad = vec![];
    for r in rows {
        let (i, s) = (r.case.index, &r.of);
        let mut fail = |what: String| bad.push(format!("case {i}: {what}"));
        if s.initial_error > s.prior_error * (1.0 + 1e-12) {
            fail(format!(
                "|x − x̂(0)| = {} > prior {}",
                s.initial_error, s.prior_error
            ));
        }
        let eb = s.max_error_over_bound.unwrap_or(f64::INFINITY);
        if eb > 1.0 {
            fail(format!("|x − x̂| reached {eb:.3}·2b(t)"));
        }
        if r.t_c > 0.05 * HORIZON + 1e-12 {
            fail(format!("t_c = {} > 0.05 T", r.t_c));
        }
        let conv = s.converged_error / s.max_state;
        if conv > 0.01 {
            fail(format!("|x − x̂| / max|x| = {conv:.3e} after t_c"));
        }
        if s.min_sliding_margin < 0.0 {
            fail(format!(
                "β − |γ| − |GCA e| = {:.3e} < 0",
                s.min_sliding_margin
            ));
        }
        // max|s| ≤ 5 max β dt (plus the output noise's own part of s, when there is noise).
        let sliding = s.checks.iter().find(|c| c.name == "sliding_kept").unwrap();
        if sliding.passed != Some(true) {
            fail(format!(
                "max|s| = {:.2}·max β dt (allowed {:.2})",
                sliding.value.unwrap_or(f64::NAN),
                sliding.threshold.unwrap_or(f64::NAN)
            ));
        }
        if cost {
            let (w, f) = (s.worst_cost.unwrap(), r.fs.worst_cost.unwrap());
            if w > 1.02 * r.value || w > 1.02 * f {
                fail(format!(
                    "worst {w:.6} against V* {:.6} and full state {f:.6}",
                    r.value
                ));
            }
            if s.failed_checks().count() > 0 {
                let names: Vec<_> = s.failed_checks().map(|c| c.name.clone()).collect();
                fail(format!("the run's own checks failed: {names:?}"));
            }
        }
    }
    bad
}

fn suite(cases: usize, dt: f64) {
    let rows: Vec<Row> = (0..cases).map(|i| run(i, dt, 0.0, 0.0)).collect();
    table(&rows, dt);
    for l in 1..=4 {
        assert!(
            rows.iter().any(|r| r.case.system.observability_index == l),
            "the suite covers l = {l}"
        );
    }
    assert!(rows.iter().any(|r| r.case.system.m() == 2));
    let bad = targets(&rows, true);
    assert!(bad.is_empty(), "targets missed:\n{}", bad.join("\n"));
}

#[test]
fn default_controller_meets_the_four_targets_on_32_random_systems() {
    suite(32, 1e-4);
}

#[test]
#[ignore = "release suite: cargo test --release -p oism-design --test output_feedback -- --ignored"]
fn default_controller_meets_the_four_targets_at_dt_1e_5() {
    suite(8, 1e-5);
}

/// With output noise (the controller told its level) and with a plant off its model by 1e-4
/// relative, targets 1 and 3 still hold: never worse than the prior, sliding kept.
#[test]
fn noise_and_model_error_keep_the_prior_and_the_sliding_mode() {
    let mut rows = vec![];
    for (i, noise, err) in [
        (0, 1e-3, 0.0),
        (1, 1e-6, 0.0),
        (2, 1e-9, 0.0),
        (3, 1e-9, 0.0),
        (5, 0.0, 1e-4),
        (7, 0.0, 1e-4),
    ] {
        rows.push(run(i, 1e-4, noise, err));
    }
    table(&rows, 1e-4);
    let bad: Vec<String> = targets(&rows, false)
        .into_iter()
        // Convergence to 1 % is not promised under noise or model error beyond the design.
        .filter(|b| !b.contains("after t_c") && !b.contains("t_c ="))
        .collect();
    assert!(
        bad.is_empty(),
        "targets 1 and 3 missed:\n{}",
        bad.join("\n")
    );
}
