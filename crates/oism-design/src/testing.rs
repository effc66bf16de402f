//! Ready-made systems for tests, examples and studies: the docs/method.md §6 example, random well-posed
//! systems, and a stand-in gain schedule (the infinite-horizon LQR of the stacked plant) for when
//! no min-max design is at hand.
use crate::model::{KnownInput, MultiPlant, Plant};
use crate::simulate::SplitMix64;
use crate::tuning::care;
use nalgebra::{DMatrix, DVector};
use oism_core::{Result, Table};

/// The min-max design of the docs/method.md §6 example, with the default options.
pub fn paper_design() -> Result<crate::MinMaxDesign> {
    crate::minmax_lq(
        &crate::examples::paper_system(),
        &crate::examples::paper_x0(),
        crate::examples::PAPER_T,
        &Default::default(),
    )
}

/// The gain table of the design's own Riccati problem at λ* solved on `steps` uniform steps
/// (the reference an interpolated schedule is compared against).
pub fn schedule_at(des: &crate::MinMaxDesign, steps: usize) -> Result<Table> {
    let sys = &des.system;
    let lam = &des.weights;
    Ok(crate::riccati::solve_lq(
        &sys.a,
        &sys.b,
        &sys.weighted_q(lam),
        &sys.r,
        des.horizon,
        &sys.weighted_g(lam),
        crate::minmax::grid_input(sys, des.horizon, steps)?,
        Some(steps),
    )?
    .gain_table())
}

/// The example of docs/method.md §6 (see [`crate::examples::paper_system`]).
pub fn paper_example() -> MultiPlant {
    crate::examples::paper_system()
}

/// The §6 initial state `[1 0 0 | 0.5 0.5 0 | −1 0.5 0]`.
pub fn paper_x0() -> DVector<f64> {
    crate::examples::paper_x0()
}

/// The §6 horizon T = 5.
pub const PAPER_HORIZON: f64 = crate::examples::PAPER_T;

/// The stacked d(t) as a table (one row if constant; else on a grid of `grid` intervals over
/// [0, horizon]).
pub fn d_table(sys: &MultiPlant, horizon: f64, grid: usize) -> Result<Table> {
    if !sys.d_is_time_varying() {
        return Table::constant(sys.d_at(0.0)?.as_slice());
    }
    let h = horizon / grid as f64;
    let mut v = Vec::with_capacity((grid + 1) * sys.n());
    for i in 0..=grid {
        v.extend_from_slice(sys.d_at(i as f64 * h)?.as_slice());
    }
    Table::new(0.0, h, sys.n(), v)
}

/// A constant stand-in schedule: the infinite-horizon LQR of the stacked plant with
/// `Q = blkdiag(Q_a)/N`, `K = R⁻¹B'X`, and the steady feed-forward `k = R⁻¹B'p`,
/// `p = −((A − S X)')⁻¹ X d(0)`. (The min-max design replaces it.)
pub fn lqr_schedule(sys: &MultiPlant) -> Result<Table> {
    let (n, m) = (sys.n(), sys.m());
    let lam = vec![1.0 / sys.n_plants() as f64; sys.n_plants()];
    let q = sys.weighted_q(&lam);
    let x = care(&sys.a, &sys.b, &q, &sys.r)?;
    let rinv = sys.r.clone().try_inverse().expect("R is PD");
    let k = &rinv * sys.b.transpose() * &x;
    let acl = &sys.a - &sys.b * &k;
    let d = sys.d_at(0.0)?;
    let p = -(acl
        .transpose()
        .try_inverse()
        .ok_or_else(|| oism_core::Error::design("closed loop singular"))?)
        * (&x * d);
    let kk = &rinv * sys.b.transpose() * p;
    let mut row = Vec::with_capacity(m * (n + 1));
    for i in 0..m {
        row.extend(k.row(i).iter().copied());
    }
    row.extend(kk.iter().copied());
    Table::constant(&row)
}

/// A random well-posed l = 2 case for the observer studies (N = 2, n = 5, p = 2, m = 1), from
/// [`random_system`] with `shift = −0.5`, keeping only systems whose stand-in LQR gain
/// ([`lqr_schedule`]) has norm ≤ 20 (common-input stacks are often nearly uncontrollable, and
/// a huge gain makes "error relative to max |x|" meaningless). Returns the system, its seed and
/// the schedule.
pub fn random_l2_case(seed: u64) -> (MultiPlant, u64, Table) {
    let mut s = seed;
    loop {
        let (sys, used) = random_system(s, 2, 5, 2, 1, Some(2), -0.5);
        if let Ok(t) = lqr_schedule(&sys) {
            let k = &t.values[..sys.n()];
            if k.iter().map(|v| v * v).sum::<f64>().sqrt() <= 20.0 {
                return (sys, used, t);
            }
        }
        s = used + 1;
    }
}

/// Plants of sizes `(n_a, p_a)` with A ~ N(0, 1/n_a) + shift·I, B, C ~ N(0, 1), R = I; None if
/// a plant or the stack is refused (A1, A4, A5).
fn random_plants(
    rng: &mut SplitMix64,
    sizes: &[(usize, usize)],
    m: usize,
    shift: f64,
) -> Option<MultiPlant> {
    let mut plants = vec![];
    for &(n, p) in sizes {
        let a = DMatrix::from_fn(n, n, |_, _| rng.normal() / (n as f64).sqrt())
            + DMatrix::identity(n, n) * shift;
        let b = DMatrix::from_fn(n, m, |_, _| rng.normal());
        let c = DMatrix::from_fn(p, n, |_, _| rng.normal());
        plants.push(Plant::new(a, b, c, None, None, KnownInput::Zero).ok()?);
    }
    MultiPlant::new(plants, DMatrix::identity(m, m)).ok()
}

/// A random well-posed system (A1, A4, A5 hold) with N plants of size n, p outputs, m inputs and
/// observability index `l` if given: entries of A ~ N(0, 1/n) shifted by `shift`·I, of B and C
/// ~ N(0, 1). Tries seeds `seed, seed+1, …` and returns the first that fits, with its seed.
pub fn random_system(
    seed: u64,
    n_plants: usize,
    n: usize,
    p: usize,
    m: usize,
    l: Option<usize>,
    shift: f64,
) -> (MultiPlant, u64) {
    for s in seed.. {
        let mut rng = SplitMix64::new(s);
        if let Some(sys) = random_plants(&mut rng, &vec![(n, p); n_plants], m, shift) {
            let sv = crate::linalg::singular_values(&sys.h);
            let ok_cond = sv[sv.len() - 1] > 1e-3 * sv[0];
            if ok_cond && l.is_none_or(|l| sys.observability_index == l) {
                return (sys, s);
            }
        }
    }
    unreachable!()
}

/// One case of the output-feedback suite: a random well-posed system, its min-max design from
/// a random x(0) in the A3 ball, and a random γ within q.
#[derive(Clone, Debug)]
pub struct SuiteCase {
    /// Case index (the seed of its draws).
    pub index: usize,
    /// The seed that produced the system.
    pub seed: u64,
    /// The system.
    pub system: MultiPlant,
    /// The true (and nominal) x(0), with `|x_a(0)| ≤ mu` per plant.
    pub x0: DVector<f64>,
    /// μ of A3.
    pub mu: f64,
    /// q of A2 (constant).
    pub q: f64,
    /// γ with `|γ(t)| ≤ q`.
    pub gamma: crate::simulate::Gamma,
}

/// Sizes for a target observability index: `p_a`, `n_a` per plant with
/// `p̄ + (l−1)(p̄−m) < n̄ ≤ p̄ + l(p̄−m)` (each level after the first adds at most p̄ − m rows,
/// since `C Ã = (I − C B G) C A`), so that a generic system has index l exactly.
fn suite_sizes(
    rng: &mut SplitMix64,
    np: usize,
    m: usize,
    l: usize,
) -> Option<(Vec<usize>, Vec<usize>)> {
    for _ in 0..200 {
        let pa: Vec<usize> = (0..np).map(|_| 1 + (rng.next_u64() % 2) as usize).collect();
        let p: usize = pa.iter().sum();
        if p <= m {
            continue;
        }
        let lo = p + (l - 1) * (p - m) + 1;
        let hi = p + l * (p - m);
        let n = lo + (rng.next_u64() as usize) % (hi - lo + 1);
        // Split n over the plants with p_a ≤ n_a ≤ 6.
        let base: usize = pa.iter().sum();
        if n < base || n > 6 * np {
            continue;
        }
        let mut na = pa.clone();
        let mut left = n - base;
        let mut guard = 0;
        while left > 0 && guard < 1000 {
            let i = (rng.next_u64() as usize) % np;
            if na[i] < 6 {
                na[i] += 1;
                left -= 1;
            }
            guard += 1;
        }
        if left == 0 {
            return Some((na, pa));
        }
    }
    None
}

/// Case `index` of the seeded output-feedback suite: l = 1 + index mod 4, m = 1 + (index / 4)
/// mod 2, N = 2 + index mod 3, mixed n_a ≤ 6 and p_a ∈ {1, 2}; A ~ N(0, 1/n_a) − 0.3 I,
/// B, C ~ N(0, 1). A candidate is kept when A1, A4 and A5 hold, l is the target, H is not
/// near rank deficient (σ_min/σ_max > 1e-4), and its min-max design over `horizon` succeeds with
/// `max_t ‖K(t)‖ ≤ 30`. x(0): per plant a random direction of norm in [0.3, 1]·μ, μ = 1.5;
/// γ: smooth random within q = 1.
pub fn suite_case(index: usize, horizon: f64) -> (SuiteCase, crate::MinMaxDesign) {
    let l = 1 + index % 4;
    let m = 1 + (index / 4) % 2;
    let np = 2 + index % 3;
    let (mu, q) = (1.5, 1.0);
    let mut seed = 1_000_003u64.wrapping_mul(index as u64 + 1);
    loop {
        seed += 1;
        let mut rng = SplitMix64::new(seed);
        let Some((na, pa)) = suite_sizes(&mut rng, np, m, l) else {
            continue;
        };
        let sizes: Vec<(usize, usize)> = na.iter().copied().zip(pa.iter().copied()).collect();
        let Some(sys) = random_plants(&mut rng, &sizes, m, -0.3) else {
            continue;
        };
        if sys.observability_index != l {
            continue;
        }
        let sv = crate::linalg::singular_values(&sys.h);
        if sv[sv.len() - 1] <= 1e-4 * sv[0] {
            continue;
        }
        let mut x0 = DVector::zeros(sys.n());
        for (a, &n) in na.iter().enumerate() {
            let o: usize = na[..a].iter().sum();
            let dir = DVector::from_fn(n, |_, _| rng.normal());
            let r = mu * (0.3 + 0.7 * rng.uniform());
            x0.rows_mut(o, n).copy_from(&(dir.normalize() * r));
        }
        let Ok(des) = crate::minmax_lq(&sys, &x0, horizon, &Default::default()) else {
            continue;
        };
        let (nn, mm) = (sys.n(), sys.m());
        let kmax = (0..des.schedule.rows())
            .map(|i| {
                let r = des.schedule.row(i);
                r[..mm * nn].iter().map(|v| v * v).sum::<f64>().sqrt()
            })
            .fold(0.0, f64::max);
        if kmax.is_nan() || kmax > 30.0 {
            continue;
        }
        let amp = q / (m as f64).sqrt();
        let gamma = crate::simulate::Gamma::Random {
            amplitude: crate::simulate::Amplitude::Scalar(amp),
            seed,
            interval: 0.2,
            smooth: true,
        };
        return (
            SuiteCase {
                index,
                seed,
                system: sys,
                x0,
                mu,
                q,
                gamma,
            },
            des,
        );
    }
}

/// The stacked plant with every entry of A and B off by `rel` relative (signs fixed: every third
/// entry down, the others up), for model-error studies (`SimOptions::true_plant`).
pub fn perturbed_plant(sys: &MultiPlant, rel: f64) -> Result<oism_core::StackedPlant> {
    let mut blocks = crate::tuning::plant_blocks(sys);
    let mut k = 0usize;
    for b in &mut blocks {
        for v in b.a.iter_mut().chain(b.b.iter_mut()) {
            k += 1;
            *v *= 1.0 + rel * if k.is_multiple_of(3) { -1.0 } else { 1.0 };
        }
    }
    oism_core::StackedPlant::new(blocks)
}

/// The simulation options of a suite run: the horizon, the design's costs and promise (q, μ,
/// its x(0)), output noise `noise` (seeded by the case), and a plant off by `plant_error`.
pub fn suite_options(
    case: &SuiteCase,
    des: &crate::MinMaxDesign,
    horizon: f64,
    noise: f64,
    plant_error: f64,
) -> Result<crate::simulate::SimOptions> {
    Ok(crate::simulate::SimOptions {
        horizon: Some(horizon),
        costs: Some(crate::CostWeights::from_system(&case.system, Some(des))),
        noise,
        noise_seed: 7 + case.index as u64,
        promise: Some(crate::simulate::Promise {
            q: Some(case.q),
            mu: Some(case.mu),
            x0: Some(des.x0.as_slice().to_vec()),
        }),
        true_plant: if plant_error > 0.0 {
            Some(perturbed_plant(&case.system, plant_error)?)
        } else {
            None
        },
        ..Default::default()
    })
}

/// The output-feedback run of a suite case and the full-state run of the same controller (the
/// latter recording only its last sample).
pub fn suite_pair(
    ctrl: &oism_core::Controller,
    case: &SuiteCase,
    opts: &crate::simulate::SimOptions,
) -> Result<(crate::simulate::Trajectory, crate::simulate::Trajectory)> {
    let of = crate::simulate::simulate_with(ctrl, case.x0.as_slice(), &case.gamma, opts)?;
    let fs = crate::simulate::simulate_with(
        ctrl,
        case.x0.as_slice(),
        &case.gamma,
        &crate::simulate::SimOptions {
            full_state: true,
            record_every: 1 << 30,
            ..opts.clone()
        },
    )?;
    Ok((of, fs))
}
