//! Monte-Carlo robustness sweeps: many closed-loop runs over random scenarios inside the
//! assumptions' bounds (A2: |γ| ≤ q, A3: |x_a(0)| ≤ μ), in parallel with rayon.
//!
//! Each run's scenario depends only on `(seed, run_id)`, through a SplitMix64 stream seeded with
//! a hash of both, so a run's metrics are the same whatever the number of threads, the batch it
//! falls in, or the machine (Dask workers) that computes it, and [`run`] replays it exactly.
use crate::simulate::{
    simulate_with, Amplitude, CostWeights, Gamma, SimOptions, Sine, SplitMix64, Trajectory,
};
use oism_core::{Controller, Error, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How initial states are drawn.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum X0Dist {
    /// Each plant's `x_a(0)` uniform in the ball `|x_a(0)| ≤ mu` (the A3 bound).
    Ball {
        /// Radius μ > 0.
        mu: f64,
    },
}

/// How the matched uncertainty is drawn.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum GammaDist {
    /// `γ(t) = Σ_{j<k} a_j sin(ω_j t + φ_j)` with `Σ_j |a_j| = q` (so |γ| ≤ q, the A2 bound):
    /// the split of q over the k terms is uniform on the simplex, each `a_j` has a uniform
    /// random direction in R^m, `ω_j` is uniform in `[omega_min, omega_max]` (rad/s) and `φ_j`
    /// uniform in [0, 2π).
    RandomSines {
        /// Bound q ≥ 0.
        q: f64,
        /// Number of sines k ≥ 1.
        k: usize,
        /// Lowest frequency.
        omega_min: f64,
        /// Highest frequency.
        omega_max: f64,
    },
}

/// A sweep's scenario generator and run settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepSpec {
    /// Master seed.
    pub seed: u64,
    /// Initial states.
    pub x0: X0Dist,
    /// Uncertainty.
    pub gamma: GammaDist,
    /// Final time (None: the controller's horizon).
    pub horizon: Option<f64>,
    /// Start of the settled window of the estimation error (None: half the horizon).
    pub settle_time: Option<f64>,
}

impl SweepSpec {
    /// Checks the bounds.
    pub fn validate(&self) -> Result<()> {
        let X0Dist::Ball { mu } = self.x0;
        if !(mu.is_finite() && mu > 0.0) {
            return Err(Error::value(
                "x0.mu",
                format!("must be finite and > 0, got {mu}"),
            ));
        }
        let GammaDist::RandomSines {
            q,
            k,
            omega_min,
            omega_max,
        } = self.gamma;
        if !(q.is_finite() && q >= 0.0) {
            return Err(Error::value(
                "gamma.q",
                format!("must be finite and >= 0, got {q}"),
            ));
        }
        if k == 0 {
            return Err(Error::value("gamma.k", "must be >= 1"));
        }
        if !(omega_min.is_finite()
            && omega_max.is_finite()
            && 0.0 <= omega_min
            && omega_min <= omega_max)
        {
            return Err(Error::value(
                "gamma.omega",
                format!("need 0 <= omega_min <= omega_max, got [{omega_min}, {omega_max}]"),
            ));
        }
        if let Some(h) = self.horizon {
            if !(h.is_finite() && h > 0.0) {
                return Err(Error::value(
                    "T",
                    format!("must be finite and > 0, got {h}"),
                ));
            }
        }
        Ok(())
    }
}

/// The metrics of one run: one row of the sweep's table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunMetrics {
    /// Index of the run in the sweep.
    pub run_id: u64,
    /// The seed of its scenario (a hash of the sweep's seed and run_id).
    pub seed: u64,
    /// max |s| over the run.
    pub max_abs_s: f64,
    /// max |x − x̂| after the settling time.
    pub settled_error: f64,
    /// Achieved h_a.
    pub costs: Vec<f64>,
    /// max_a h_a.
    pub worst_cost: f64,
    /// True if the loop diverged (the other numbers then cover the run up to that point).
    pub diverged: bool,
}

/// The seed of run `run_id`.
pub fn run_seed(seed: u64, run_id: u64) -> u64 {
    SplitMix64::mix(seed ^ SplitMix64::mix(run_id.wrapping_add(0x632B_E59B_D9B4_E019)))
}

/// The scenario of one run: the true x(0) (stacked, plant sizes from `x_offsets`) and γ.
pub fn scenario(spec: &SweepSpec, x_offsets: &[usize], m: usize, run_id: u64) -> (Vec<f64>, Gamma) {
    let mut rng = SplitMix64::new(run_seed(spec.seed, run_id));
    let X0Dist::Ball { mu } = spec.x0;
    let mut x0 = vec![0.0; *x_offsets.last().unwrap_or(&0)];
    for w in x_offsets.windows(2) {
        let na = w[1] - w[0];
        let dir = unit(&mut rng, na);
        let radius = mu * rng.uniform().powf(1.0 / na as f64);
        for i in 0..na {
            x0[w[0] + i] = radius * dir[i];
        }
    }
    let GammaDist::RandomSines {
        q,
        k,
        omega_min,
        omega_max,
    } = spec.gamma;
    let split: Vec<f64> = (0..k).map(|_| -(1.0 - rng.uniform()).ln()).collect();
    let total: f64 = split.iter().sum();
    let sines = split
        .iter()
        .map(|e| {
            let dir = unit(&mut rng, m);
            let a = q * e / total;
            Sine {
                amplitude: Amplitude::Vector(dir.iter().map(|v| a * v).collect()),
                omega: omega_min + (omega_max - omega_min) * rng.uniform(),
                phase: std::f64::consts::TAU * rng.uniform(),
            }
        })
        .collect();
    (x0, Gamma::Sines(sines))
}

fn unit(rng: &mut SplitMix64, n: usize) -> Vec<f64> {
    loop {
        let v: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm > 1e-12 {
            return v.into_iter().map(|x| x / norm).collect();
        }
    }
}

/// One run's metrics only ([`SimOptions::metrics_only`], nothing recorded but the ends): the
/// same [`RunMetrics`] as [`run`], at the cost a sweep needs.
fn run_metrics(
    ctrl: &Controller,
    weights: &CostWeights,
    spec: &SweepSpec,
    run_id: u64,
) -> Result<RunMetrics> {
    let plant = ctrl.plant();
    let (x0, gamma) = scenario(spec, plant.x_offsets(), plant.m(), run_id);
    let opts = SimOptions {
        horizon: spec.horizon,
        record_every: usize::MAX,
        costs: Some(weights.clone()),
        settle_time: spec.settle_time,
        metrics_only: true,
        ..Default::default()
    };
    let traj = simulate_with(ctrl, &x0, &gamma, &opts)?;
    Ok(metrics_of(spec, run_id, &traj))
}

fn metrics_of(spec: &SweepSpec, run_id: u64, traj: &Trajectory) -> RunMetrics {
    let s = &traj.summary;
    RunMetrics {
        run_id,
        seed: run_seed(spec.seed, run_id),
        max_abs_s: s.max_abs_s,
        settled_error: s.settled_error,
        worst_cost: s.worst_cost.unwrap_or(f64::NAN),
        costs: s.costs.clone().unwrap_or_default(),
        diverged: traj.diverged.is_some(),
    }
}

/// One run, with its full trajectory (recorded every `record_every` samples).
pub fn run(
    ctrl: &Controller,
    weights: &CostWeights,
    spec: &SweepSpec,
    run_id: u64,
    record_every: usize,
) -> Result<(RunMetrics, Trajectory)> {
    run_with(ctrl, weights, spec, run_id, record_every, None)
}

/// [`run`] with what the controller was designed for (its q, μ, x0), so that the
/// trajectory's [`crate::simulate::Summary::checks`] hold the run against it (a sweep whose q
/// exceeds the controller's fails `gamma_within_q`). The metrics do not depend on it.
pub fn run_with(
    ctrl: &Controller,
    weights: &CostWeights,
    spec: &SweepSpec,
    run_id: u64,
    record_every: usize,
    promise: Option<crate::simulate::Promise>,
) -> Result<(RunMetrics, Trajectory)> {
    spec.validate()?;
    let plant = ctrl.plant();
    let (x0, gamma) = scenario(spec, plant.x_offsets(), plant.m(), run_id);
    let opts = SimOptions {
        horizon: spec.horizon,
        record_every,
        costs: Some(weights.clone()),
        settle_time: spec.settle_time,
        promise,
        ..Default::default()
    };
    let traj = simulate_with(ctrl, &x0, &gamma, &opts)?;
    Ok((metrics_of(spec, run_id, &traj), traj))
}

/// The metrics of the runs `run_ids`, in that order, computed in parallel on rayon's pool.
/// Nothing is recorded and no check is evaluated ([`SimOptions::metrics_only`]): the metrics
/// are those of [`run`].
pub fn sweep(
    ctrl: &Controller,
    weights: &CostWeights,
    spec: &SweepSpec,
    run_ids: &[u64],
) -> Result<Vec<RunMetrics>> {
    spec.validate()?;
    // The workers stop at their next poll once the calling thread's interrupt check says so.
    crate::interrupt::parallel(|w| {
        run_ids
            .par_iter()
            .map(|&id| w.run(|| run_metrics(ctrl, weights, spec, id)))
            .collect()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{examples, minmax_lq, Bound, ControllerSpec, MinMaxOptions};

    fn setup() -> (Controller, CostWeights, SweepSpec) {
        let sys = examples::paper_system();
        let des = minmax_lq(
            &sys,
            &examples::paper_x0(),
            examples::PAPER_T,
            &MinMaxOptions::default(),
        )
        .unwrap();
        let (ctrl, _) = ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-3)
            .from_design(&des)
            .unwrap();
        let w = CostWeights::from_system(&sys, Some(&des));
        let spec = SweepSpec {
            seed: 7,
            x0: X0Dist::Ball { mu: 2.0 },
            gamma: GammaDist::RandomSines {
                q: 1.0,
                k: 3,
                omega_min: 0.2,
                omega_max: 5.0,
            },
            horizon: Some(1.0),
            settle_time: None,
        };
        (ctrl, w, spec)
    }

    #[test]
    fn scenarios_respect_the_bounds() {
        let (_, _, spec) = setup();
        for id in 0..200 {
            let (x0, g) = scenario(&spec, &[0, 3, 6, 9], 1, id);
            for a in 0..3 {
                let r: f64 = x0[3 * a..3 * a + 3]
                    .iter()
                    .map(|v| v * v)
                    .sum::<f64>()
                    .sqrt();
                assert!(r <= 2.0 + 1e-12, "A3 broken: {r}");
            }
            assert!(g.bound(1).unwrap() <= 1.0 + 1e-12);
        }
        assert_ne!(
            scenario(&spec, &[0, 3], 1, 0).0,
            scenario(&spec, &[0, 3], 1, 1).0
        );
    }

    #[test]
    fn results_do_not_depend_on_threads_or_batching() {
        let (ctrl, w, spec) = setup();
        let ids: Vec<u64> = (0..6).collect();
        let all = sweep(&ctrl, &w, &spec, &ids).unwrap();
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let serial = one.install(|| sweep(&ctrl, &w, &spec, &ids)).unwrap();
        assert_eq!(all, serial);
        let tail = sweep(&ctrl, &w, &spec, &ids[3..]).unwrap();
        assert_eq!(&all[3..], &tail[..]);
        let (replayed, traj) = run(&ctrl, &w, &spec, 4, 1).unwrap();
        assert_eq!(replayed, all[4]);
        assert!(traj.t.len() > 100);
        assert!(all.iter().all(|m| !m.diverged && m.worst_cost.is_finite()));
    }
}
