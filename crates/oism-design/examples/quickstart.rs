//! The README's Rust example: `cargo run --release -p oism-design --example quickstart`
//! (`main` is public so that tests/quickstart.rs can run it).
use oism_design::examples::{paper_system, paper_x0, PAPER_T};
use oism_design::{minmax_lq, simulate, Bound, ControllerSpec, Gamma, MinMaxOptions};

/// Designs, tunes and simulates the paper's example.
pub fn main() -> oism_design::Result<()> {
    let sys = paper_system(); // A1, A4, A5 checked
    let des = minmax_lq(&sys, &paper_x0(), PAPER_T, &MinMaxOptions::default())?;
    // A2: |γ(t)| ≤ q = 1; A3: |x_a(0)| ≤ μ = 2; dt = 1e-4
    let (ctrl, _gains) = ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-4).from_design(&des)?;
    let gamma = Gamma::sine(1.0, 1.0, 0.0); // γ(t) = sin t
    let tr = simulate(&ctrl, paper_x0().as_slice(), &gamma, PAPER_T, false, 100)?;
    println!("λ* = {:?}, V* = {:.4}", des.weights, des.value);
    println!(
        "|x − x̂| after t_c: {:.1e}, max |s|: {:.1e}",
        tr.summary.converged_error, tr.summary.max_abs_s
    );
    Ok(())
}
