//! The spec's example (§6), in the paper's form with our numbers.
use crate::model::{KnownInput, MultiPlant, Plant};
use nalgebra::{DMatrix, DVector};

/// The three plants of docs/method.md §6, R = 1, Q = G = I, d = [0; 0; 0.2].
pub fn paper_system() -> MultiPlant {
    let c = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.2]);
    let d = DVector::from_column_slice(&[0.0, 0.0, 0.2]);
    let mk = |last: [f64; 3], b: f64| {
        let a = DMatrix::from_row_slice(
            3,
            3,
            &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, last[0], last[1], last[2]],
        );
        Plant::new(
            a,
            DMatrix::from_column_slice(3, 1, &[0.0, 0.0, b]),
            c.clone(),
            None,
            None,
            KnownInput::Constant(d.clone()),
        )
        .expect("paper plant")
    };
    MultiPlant::new(
        vec![
            mk([-1.0, -2.0, -2.0], 1.0),
            mk([0.4, -0.3, -1.0], 1.5),
            mk([-0.5, 0.2, -0.6], 0.8),
        ],
        DMatrix::identity(1, 1),
    )
    .expect("paper system satisfies A1, A4, A5")
}

/// Nominal x(0) of docs/method.md §6.
pub fn paper_x0() -> DVector<f64> {
    DVector::from_column_slice(&[1.0, 0.0, 0.0, 0.5, 0.5, 0.0, -1.0, 0.5, 0.0])
}

/// Horizon T of docs/method.md §6.
pub const PAPER_T: f64 = 5.0;

/// A2 bound q of the example: |γ(t)| = |sin t| ≤ 1.
pub const PAPER_Q: f64 = 1.0;

/// A3 bound μ of the example: |x_a(0)| ≤ μ for every plant. The nominal x(0) has
/// max_a |x_a(0)| = |(−1, 0.5, 0)| ≈ 1.118; μ = 2 leaves room for the true x(0) to differ from
/// it (the robustness sweeps draw x_a(0) in the ball of radius μ). The README, `oism demo`,
/// `examples/paper.toml` and `oism.examples.paper()` use the same value.
pub const PAPER_MU: f64 = 2.0;

/// Sample time of the example's loop.
pub const PAPER_DT: f64 = 1e-4;
