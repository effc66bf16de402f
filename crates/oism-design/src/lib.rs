//! # oism-design
//!
//! The design half of oism (Bejarano, Poznyak & Fridman, ACC 2007): the model and its assumption
//! checks (docs/method.md §1), the finite-horizon Riccati equations and the min-max LQ weights λ* (§4), the
//! gain tuning of the OISM and the observer (§2–§3) and an exact plant simulator (§5).
//!
//! | module | what | paper / spec |
//! |---|---|---|
//! | [`model`] | plants, the stacked system, checks of A1, A4, A5 (invariant zeros) | §II, docs/method.md §1 |
//! | [`riccati`] | finite-horizon Riccati `P(t)`, `p(t)` for a weight λ | eq. (50) and the Riccati equations after it, docs/method.md §4 |
//! | [`structured`] | the Riccati sweep for large n̄: structured products, Taylor series, graded steps | docs/method.md §4 |
//! | [`minmax`] | λ* on the simplex with a certified bracket `D(λ) ≤ V* ≤ J(λ)` | eqs. (5), (51)–(53), docs/method.md §4 |
//! | [`tuning`] | L, κ, η, β(t), M_k(t), τ from the bounds q, μ and dt | eqs. (14), (24), (36), docs/method.md §2–§3 |
//! | [`simulate`](mod@simulate) | exact (matrix exponential, zero-order hold) plant simulator, γ signals | docs/method.md §5 |
//! | [`sweep`] | seeded Monte-Carlo scenarios within the A2/A3 bounds | |
//! | [`io`] | JSON save/load of a tuned controller | |
//! | [`export`] | a controller as firmware source: Rust / C static tables, f32, a flash budget | docs/embedded.md |
//! | [`interrupt`] | cancelling long work (Ctrl-C): a check polled by the long loops | |
//!
//! # Example
//!
//! The example of docs/method.md §6 (three third-order plants, m = 1, T = 5): the min-max design, the
//! controller with the default tuning, and a short output-feedback loop against γ(t) = sin t.
//!
//! ```
//! use oism_design::examples::{paper_system, paper_x0, PAPER_T};
//! use oism_design::{minmax_lq, simulate, Bound, ControllerSpec, Gamma, MinMaxOptions};
//!
//! # fn main() -> oism_design::Result<()> {
//! let sys = paper_system(); // A1, A4, A5 checked here
//! let x0 = paper_x0();
//! let des = minmax_lq(&sys, &x0, PAPER_T, &MinMaxOptions::default())?;
//! assert!((des.value - 2.5815).abs() < 1e-3); // V*; plants 2 and 3 are equalised at it
//! assert!(des.weights[0] < 1e-6 && (des.weights[1] - 0.431).abs() < 1e-3);
//! assert!(des.gap <= 1e-6 * des.value); // certified: D(λ*) ≤ V* ≤ J(λ*)
//!
//! // q = 1 ≥ |γ(t)| (A2), μ = 2 ≥ |x_a(0)| (A3), dt = 1e-3.
//! let (ctrl, gains) = ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-3).from_design(&des)?;
//! assert_eq!(gains.observability_index, 1);
//! let gamma = Gamma::sine(1.0, 1.0, 0.0);
//! // 0.5 s of output feedback (500 samples), recording every 10th.
//! let tr = simulate(&ctrl, x0.as_slice(), &gamma, 0.5, false, 10)?;
//! assert!(tr.diverged.is_none());
//! assert_eq!(tr.summary.steps, 500);
//! assert_eq!(tr.s.row(0), &[0.0]); // s(0) = 0: no reaching phase
//! assert!(tr.summary.max_abs_s <= 2.0 * tr.summary.max_beta_dt); // |s| = O(β dt)
//! # Ok(())
//! # }
//! ```
pub mod examples;
pub mod export;
pub mod interrupt;
pub mod io;
pub mod limits;
pub mod linalg;
pub mod minmax;
pub mod model;
pub mod riccati;
pub mod simulate;
pub mod structured;
pub mod sweep;
pub mod testing;
pub mod tuning;

pub use io::{load, save, SavedController};
pub use minmax::{minmax_lq, minmax_lq_with, MinMaxDesign, MinMaxOptions, RiccatiMethod};
pub use model::{KnownInput, MultiPlant, Plant};
pub use oism_core::{Error, Result};
pub use simulate::{
    simulate, simulate_with, Amplitude, CostWeights, Gamma, SimOptions, Summary, Trajectory,
};
pub use tuning::{Bound, ControllerSpec, Gains, InjectionKind};
