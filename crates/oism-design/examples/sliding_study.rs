//! The table of docs/sliding.md (release only): the paper's discontinuous u1 against the
//! boundary layer, on P1 and on the output-feedback suite.
//!
//! `cargo run --release -p oism-design --example sliding_study -- [cases] [dt]`
//!
//! P1: the min-max design of the paper's example from its x(0), T = 5, γ = sin t, the default
//! controller (q = 1, μ = 1.5) at dt, output feedback. The suite: `testing::suite_case(i, 2.0)`
//! for i < cases (default 30), T = 2, γ random within q, output feedback, as in
//! tests/output_feedback.rs. Per law: ½∫u0'Ru0, ½∫u'Ru (u = u0 + u1), the total variation of u1
//! per second, max|s| / (max β·dt), the worst cost / V* (u0 only, the design's functional) and
//! with the applied u.
use oism_core::Switching;
use oism_design::simulate::{simulate_with, Gamma, SimOptions, Summary};
use oism_design::testing::{suite_case, suite_options};
use oism_design::tuning::{Bound, ControllerSpec};
use oism_design::{examples, minmax_lq, CostWeights, MinMaxDesign};

fn laws() -> Vec<(&'static str, Switching)> {
    vec![
        ("unit (paper)", Switching::Unit),
        ("layer, φ = β dt", Switching::BoundaryLayer { width: 1.0 }),
        ("layer, φ = 2 β dt", Switching::BoundaryLayer { width: 2.0 }),
    ]
}

fn run(
    des: &MinMaxDesign,
    spec: &ControllerSpec,
    gamma: &Gamma,
    opts: &SimOptions,
) -> Option<Summary> {
    let (ctrl, _) = spec.from_design(des).ok()?;
    let tr = simulate_with(&ctrl, des.x0.as_slice(), gamma, opts).ok()?;
    tr.diverged.is_none().then_some(tr.summary)
}

fn ratio(s: &Summary) -> f64 {
    s.max_abs_s / s.max_beta_dt
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let cases: usize = args.first().map_or(30, |a| a.parse().unwrap());
    let dt: f64 = args.get(1).map_or(1e-4, |a| a.parse().unwrap());

    println!("P1 (T = 5, γ = sin t, output feedback, dt = {dt:e}):\n");
    println!("| u1 | ½∫u0'Ru0 | ½∫u'Ru | TV(u1)/s | max\\|s\\|/(β dt) | worst/V* | worst/V*, applied u | failed checks |");
    println!("|---|---|---|---|---|---|---|---|");
    let sys = examples::paper_system();
    let des = minmax_lq(
        &sys,
        &examples::paper_x0(),
        examples::PAPER_T,
        &Default::default(),
    )
    .unwrap();
    let opts = SimOptions {
        costs: Some(CostWeights::from_system(&sys, Some(&des))),
        record_every: 1 << 30,
        ..Default::default()
    };
    for (name, law) in laws() {
        let mut spec = ControllerSpec::new(Bound::Constant(1.0), 1.5, dt);
        spec.switching = law;
        let s = run(&des, &spec, &Gamma::sine(1.0, 1.0, 0.0), &opts).expect("P1 runs");
        println!(
            "| {name} | {:.4} | {:.4} | {:.3e} | {:.3} | {:.5} | {:.4} | {} |",
            s.effort_u0.unwrap(),
            s.effort_u.unwrap(),
            s.u1_variation_rate,
            ratio(&s),
            s.worst_cost.unwrap() / des.value,
            s.worst_applied_cost.unwrap() / des.value,
            s.failed_checks().count()
        );
    }

    println!("\nOutput-feedback suite ({cases} cases, T = 2, dt = {dt:e}), over the cases:\n");
    println!("| u1 | ½∫u'Ru / ½∫u0'Ru0, median (max) | TV(u1)/s, median | max\\|s\\|/(β dt), max | \\|worst/V* − 1\\|, max | worst/V*, applied u, median (max) | runs failing a check |");
    println!("|---|---|---|---|---|---|---|");
    let suite: Vec<_> = (0..cases).map(|i| suite_case(i, 2.0)).collect();
    for (name, law) in laws() {
        let (mut eff, mut tv, mut sr, mut cost, mut app) = (vec![], vec![], 0.0f64, 0.0f64, vec![]);
        let mut failed = 0;
        for (case, des) in &suite {
            let mut spec = ControllerSpec::new(Bound::Constant(case.q), case.mu, dt);
            spec.switching = law;
            let opts = SimOptions {
                record_every: 1 << 30,
                ..suite_options(case, des, 2.0, 0.0, 0.0).unwrap()
            };
            let Some(s) = run(des, &spec, &case.gamma, &opts) else {
                failed += 1;
                continue;
            };
            eff.push(s.effort_u.unwrap() / s.effort_u0.unwrap());
            tv.push(s.u1_variation_rate);
            sr = sr.max(ratio(&s));
            cost = cost.max((s.worst_cost.unwrap() / des.value - 1.0).abs());
            app.push(s.worst_applied_cost.unwrap() / des.value);
            if s.failed_checks().count() > 0 {
                failed += 1;
            }
        }
        let med = |v: &mut Vec<f64>| {
            v.sort_by(|a, b| a.total_cmp(b));
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
        };
        let mx = |v: &[f64]| v.iter().copied().fold(f64::NAN, f64::max);
        let (me, xe) = (med(&mut eff), mx(&eff));
        let (ma, xa) = (med(&mut app), mx(&app));
        println!(
            "| {name} | {me:.2} ({xe:.1}) | {:.3e} | {sr:.3} | {cost:.2e} | {ma:.3} ({xa:.2}) | {failed} |",
            med(&mut tv)
        );
    }
}
