//! The output-feedback suite (scratch driver while building; see tests/output_feedback.rs).
use oism_design::simulate::{simulate_with, SimOptions};
use oism_design::tuning::{Bound, ControllerSpec, InjectionKind};
use oism_design::{testing, CostWeights};

fn sm_fb(tr: &oism_design::simulate::Trajectory) -> Option<f64> { tr.summary.fallback_time }
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let count: usize = args.get(1).map_or(32, |s| s.parse().unwrap());
    let dt: f64 = args.get(2).map_or(1e-4, |s| s.parse().unwrap());
    let variant = args.get(3).cloned().unwrap_or_else(|| "auto".into());
    let horizon = 2.0;
    println!("case l N m n p | e0/prior  max e/2b  t_c   e(t>=t_c)/max|x|  max|s|/bdt  minβmargin | worst/V*  worst/fs");
    for i in 0..count {
        let (case, des) = testing::suite_case(i, horizon);
        let sys = &case.system;
        let mut spec = ControllerSpec::new(Bound::Constant(case.q), case.mu, dt);
        let noise: f64 = std::env::var("NOISE").map_or(0.0, |v| v.parse().unwrap());
        spec.noise = noise;
        match variant.as_str() {
            "diff" => spec.injection = InjectionKind::Differentiator,
            "paper" => spec = ControllerSpec::paper(Bound::Constant(case.q), case.mu, dt),
            _ => {}
        }
        let (ctrl, gains) = match spec.from_design(&des) {
            Ok(v) => v,
            Err(e) => {
                println!("{i}: build failed: {e}");
                continue;
            }
        };
        let w = CostWeights::from_system(sys, Some(&des));
        let opts = SimOptions {
            horizon: Some(horizon),
            costs: Some(w.clone()),
            noise,
            noise_seed: 7,
            ..Default::default()
        };
        let tr = simulate_with(&ctrl, case.x0.as_slice(), &case.gamma, &opts).unwrap();
        let fs = simulate_with(
            &ctrl,
            case.x0.as_slice(),
            &case.gamma,
            &SimOptions {
                full_state: true,
                ..opts.clone()
            },
        )
        .unwrap();
        let n = sys.n();
        let gca = &sys.g * &sys.c * &sys.a;
        let beta = &ctrl.config().beta;
        let mut max_x = 0.0f64;
        for k in 0..tr.t.len() {
            max_x = max_x.max(tr.x.row(k).iter().map(|v| v * v).sum::<f64>().sqrt());
        }
        let t_c = gains.t_c.max(if gains.t_c == 0.0 { 0.05 * horizon } else { 0.0 });
        let (mut e_over_b, mut e_late, mut min_margin) = (0.0f64, 0.0f64, f64::INFINITY);
        let mut e0 = 0.0;
        for k in 0..tr.t.len() {
            let t = tr.t[k];
            let e = nalgebra::DVector::from_fn(n, |j, _| tr.x.row(k)[j] - tr.x_hat.row(k)[j]);
            let en = e.norm();
            if k == 0 {
                e0 = en;
            }
            e_over_b = e_over_b.max(en / (2.0 * gains.b.eval(t)));
            if t >= t_c - 1e-12 {
                e_late = e_late.max(en / max_x);
            }
            let g = tr.gamma.row(k).iter().map(|v| v * v).sum::<f64>().sqrt();
            let bu = tr.u1.row(k).iter().map(|v| v * v).sum::<f64>().sqrt();
            let margin = if k == 0 { beta.eval(t) } else { bu } - g - (&gca * &e).norm();
            if std::env::var("MARG").is_ok() && margin < 0.0 && k % 50 == 0 {
                println!("   t {t:.4} beta(u1) {bu:.3e} designed {:.3e} fallback {:.3e} gamma {g:.3e} gca_e {:.3e}", beta.eval(t), ctrl.config().beta_fallback.as_ref().map_or(0.0, |b| b.eval(t)), (&gca * &e).norm());
            }
            min_margin = min_margin.min(margin);
        }
        let prior = case.x0.norm();
        if std::env::var("WIN").is_ok() {
            println!("fallback {:?} failed {:?}", sm_fb(&tr), tr.summary.failed_checks().map(|c| c.detail.clone()).collect::<Vec<_>>());
            for w in &gains.windows {
                let k = w.window;
                let e: f64 = (0..n).map(|j| (tr.x.row(k)[j] - tr.x_hat.row(k)[j]).powi(2)).sum::<f64>().sqrt();
                println!("   eb {:.2e} rt {:.2e} rank {} window t {:.4} K {} S {} gain {:.2e} pred {:.2e} actual {:.2e} eff.sigma {:.2e} b {:.2e}", w.error_bound, w.residual_tol, w.rank, w.t, k, w.points, w.noise_gain, w.predicted_error, e, e / w.noise_gain, gains.b.eval(w.t));
            }
        }
        let sm = &tr.summary;
        let worst = sm.worst_cost.unwrap_or(f64::NAN);
        if std::env::var("DBG").is_ok() { println!("cond {:.2e} ngain {:.2e} pred {:.2e} K {} S {} taylor? t_c {}", gains.window_conditioning, gains.window_noise_gain, gains.predicted_error, gains.window, gains.window_points, gains.t_c); }
        let wfs = fs.summary.worst_cost.unwrap_or(f64::NAN);
        println!(
            "{i:3} {} {} {} {:2} {} | {:7.3} {:8.3} {:6.4} {:10.2e} {:8.2} {:9.3} | {:8.5} {:8.5}  {}",
            sys.observability_index,
            sys.n_plants(),
            sys.m(),
            n,
            sys.p(),
            e0 / prior,
            e_over_b,
            t_c,
            e_late,
            sm.max_abs_s / sm.max_beta_dt,
            min_margin,
            worst / des.value,
            worst / wfs,
            tr.diverged.as_ref().map_or(String::new(), |e| e.to_string())
        );
    }
}
