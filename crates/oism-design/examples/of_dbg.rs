use oism_design::simulate::{simulate_with, SimOptions, Gamma, Amplitude};
use oism_design::tuning::{Bound, ControllerSpec};
use oism_design::{testing, CostWeights};
fn main() {
    let i: usize = std::env::args().nth(1).unwrap().parse().unwrap();
    let (case, des) = testing::suite_case(i, 2.0);
    println!("costs {:?} value {} gap {} resid {} iters {} rows {}", des.costs, des.value, des.gap, des.riccati_residual, des.iterations, des.schedule.rows());
    for dt in [1e-4, 1e-5] {
        let mut spec = ControllerSpec::new(Bound::Constant(case.q), case.mu, dt);
        if let Ok(b) = std::env::var("BETA") { spec.beta = Some(oism_core::Profile::Constant(b.parse().unwrap())); }
        let (ctrl, g) = spec.from_design(&des).unwrap();
        println!("beta max {} b0 {} gca {} t_c {} windows {:?}", ctrl.config().beta.max(), g.b.eval(0.0), g.gca_norm, g.t_c, g.windows.iter().map(|w| (w.window, w.points, w.predicted_error)).collect::<Vec<_>>());
        for gam in [Gamma::Constant(Amplitude::Scalar(0.0)), case.gamma.clone()] {
            let opts = SimOptions { horizon: Some(2.0), costs: Some(CostWeights::from_system(&case.system, Some(&des))), full_state: true, ..Default::default() };
            let tr = simulate_with(&ctrl, case.x0.as_slice(), &gam, &opts).unwrap();
            println!("dt {dt} fs costs {:?} max|s|/bdt {}", tr.summary.costs, tr.summary.max_abs_s / tr.summary.max_beta_dt);
        }
    }
    println!("eig A: {:?}", case.system.a.complex_eigenvalues());
}
