//! `cargo bench -p oism-design --bench oism` (issue 5; figures and commands in BENCHMARKS.md).
//!
//! - `baseline/*`: machine calibration in the same run — 600 multiply-adds (the loop's arithmetic
//!   on docs/method.md §6) as an axpy and as dot products, and one 256×256 dense product.
//! - `loop/step_paper`: one closed-loop sample on docs/method.md §6 (controller step + exact plant + γ).
//! - `loop/controller_step_paper`: the bare `Controller::step` of the same loop, fed outputs
//!   recorded beforehand from one closed-loop horizon (cycled; the State restarts at the wrap).
//! - `loop/simulate_paper_T5_dt1e-5`: `simulate` over T = 5 at dt = 1e-5 (500 001 samples,
//!   recording every 100th).
//! - `design/paper_minmax_1e-9`: the min-max design of docs/method.md §6 to a certified 1e-9 gap, and the
//!   same with the other Riccati method (`.../dense`, `.../structured`) for the ratio.
//! - `scaling/step/N`, `scaling/design/N`: N ∈ {3, 8, 16, 32, 64} random well-posed plants
//!   (n = 4, p = 2, m = 1, `testing::random_system(1, N, 4, 2, 1, None, −0.5)`), plus the dense
//!   Riccati method where it is feasible (`scaling/design_dense/N`, N ≤ 16).
//!
//! `OISM_BENCH_N=3,8` restricts the scaling family; `OISM_BENCH_SKIP=design` skips groups whose
//! name contains the word.
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use nalgebra::{DMatrix, DVector};
use oism_core::{Controller, State};
use oism_design::simulate::PlantSim;
use oism_design::testing::random_system;
use oism_design::{
    examples, minmax_lq, minmax_lq_with, simulate, Bound, ControllerSpec, Gamma, MinMaxDesign,
    MinMaxOptions, MultiPlant, RiccatiMethod,
};
use std::hint::black_box;
use std::time::Duration;

fn skip(name: &str) -> bool {
    std::env::var("OISM_BENCH_SKIP")
        .map(|s| s.split(',').any(|w| !w.is_empty() && name.contains(w)))
        .unwrap_or(false)
}

fn family() -> Vec<usize> {
    std::env::var("OISM_BENCH_N")
        .ok()
        .map(|s| s.split(',').filter_map(|v| v.parse().ok()).collect())
        .unwrap_or_else(|| vec![3, 8, 16, 32, 64])
}

/// The scaling family's system and nominal x(0).
pub fn scaling_system(nplants: usize) -> (MultiPlant, DVector<f64>) {
    let (sys, _) = random_system(1, nplants, 4, 2, 1, None, -0.5);
    let x0 = DVector::from_fn(sys.n(), |i, _| ((i * 7) % 5) as f64 * 0.2 - 0.4);
    (sys, x0)
}

/// The controller of the documented defaults (q = 1, μ = 2, auto gains) at a sample time.
fn controller(des: &MinMaxDesign, dt: f64) -> Controller {
    ControllerSpec::new(Bound::Constant(1.0), 2.0, dt)
        .from_design(des)
        .expect("tuning")
        .0
}

/// One closed-loop sample: y = C x, the controller's step, γ, the exact plant update.
struct ClosedLoop<'a> {
    ctrl: &'a Controller,
    sim: PlantSim,
    st: State,
    x0: Vec<f64>,
    y: Vec<f64>,
    u: Vec<f64>,
    g: Vec<f64>,
    d: Vec<f64>,
    gamma: Gamma,
    k: usize,
    reset: usize,
}

impl<'a> ClosedLoop<'a> {
    fn new(ctrl: &'a Controller, x0: &[f64]) -> Self {
        let sim = PlantSim::new(ctrl, x0).unwrap();
        let mut y = vec![0.0; ctrl.p()];
        sim.output(&mut y);
        let st = State::new(ctrl, &y, None).unwrap();
        let reset = (ctrl.config().horizon / ctrl.dt()).round() as usize;
        ClosedLoop {
            ctrl,
            sim,
            st,
            x0: x0.to_vec(),
            y,
            u: vec![0.0; ctrl.m()],
            g: vec![0.0; ctrl.m()],
            d: ctrl.config().d.values[..ctrl.n()].to_vec(),
            gamma: Gamma::sine(1.0, 1.0, 0.0),
            k: 0,
            reset,
        }
    }
    #[inline]
    fn step(&mut self) {
        if self.k == self.reset {
            *self = ClosedLoop::new(self.ctrl, &self.x0.clone());
        }
        let t = self.k as f64 * self.ctrl.dt();
        self.sim.output(&mut self.y);
        self.ctrl
            .step(&mut self.st, self.k, &self.y, &mut self.u)
            .unwrap();
        self.gamma.eval(t, self.sim.x(), &mut self.g).unwrap();
        for i in 0..self.u.len() {
            self.g[i] += self.u[i];
        }
        self.sim.advance(&self.g, &self.d);
        self.k += 1;
    }
}

/// The controller's step alone, on the outputs of one recorded closed-loop horizon (a
/// realistic trajectory: the State restarts with the recording, so that each y meets the
/// state it was produced with).
struct BareStep<'a> {
    ctrl: &'a Controller,
    ys: Vec<f64>,
    st: State,
    u: Vec<f64>,
    k: usize,
}

impl<'a> BareStep<'a> {
    fn record(ctrl: &'a Controller, x0: &[f64]) -> Self {
        let mut cl = ClosedLoop::new(ctrl, x0);
        let (p, len) = (ctrl.p(), cl.reset);
        let mut ys = Vec::with_capacity(p * len);
        for _ in 0..len {
            cl.sim.output(&mut cl.y);
            ys.extend_from_slice(&cl.y);
            cl.step();
        }
        let st = State::new(ctrl, &ys[..p], None).unwrap();
        BareStep {
            ctrl,
            ys,
            st,
            u: vec![0.0; ctrl.m()],
            k: 0,
        }
    }
    #[inline]
    fn step(&mut self) {
        let p = self.ctrl.p();
        if self.k * p == self.ys.len() {
            self.st = State::new(self.ctrl, &self.ys[..p], None).unwrap();
            self.k = 0;
        }
        let y = &self.ys[self.k * p..(self.k + 1) * p];
        self.ctrl
            .step(&mut self.st, self.k, y, &mut self.u)
            .unwrap();
        black_box(&self.u);
        self.k += 1;
    }
}

fn baseline(c: &mut Criterion) {
    if skip("baseline") {
        return;
    }
    let mut g = c.benchmark_group("baseline");
    g.warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(2));
    // 600 multiply-adds, the loop's arithmetic on docs/method.md §6: as one 600-long axpy (independent,
    // vectorisable: the throughput floor) and as 6 dot products of 100 (serial chains: the
    // latency-bound form of a naive matrix-vector product).
    let a: Vec<f64> = (0..600).map(|i| (i as f64 * 0.37).sin()).collect();
    let b: Vec<f64> = (0..600).map(|i| (i as f64 * 0.11).cos()).collect();
    let mut y = vec![0.0f64; 600];
    g.bench_function("madd_600_axpy", |bch| {
        bch.iter(|| {
            let (a, x) = (black_box(&a), black_box(0.5f64));
            for (yi, ai) in y.iter_mut().zip(a) {
                *yi += ai * x;
            }
            black_box(&y);
        })
    });
    g.bench_function("madd_600_dot", |bch| {
        bch.iter(|| {
            let (a, b) = (black_box(&a), black_box(&b));
            let mut s = [0.0f64; 6];
            for k in 0..6 {
                for i in 0..100 {
                    s[k] += a[k * 100 + i] * b[k * 100 + i];
                }
            }
            black_box(s)
        })
    });
    let m = DMatrix::<f64>::from_fn(256, 256, |i, j| ((i * 7 + j * 3) % 11) as f64 / 11.0);
    g.sample_size(20);
    g.bench_function("dense_matmul_256", |bch| bch.iter(|| black_box(&m * &m)));
    g.finish();
}

fn paper(c: &mut Criterion) {
    let sys = examples::paper_system();
    let x0 = examples::paper_x0();
    let des = minmax_lq(&sys, &x0, examples::PAPER_T, &MinMaxOptions::default()).unwrap();
    if !skip("loop") {
        let mut g = c.benchmark_group("loop");
        g.warm_up_time(Duration::from_secs(1))
            .measurement_time(Duration::from_secs(3));
        let ctrl = controller(&des, 1e-5);
        let mut cl = ClosedLoop::new(&ctrl, x0.as_slice());
        g.bench_function("step_paper", |b| b.iter(|| cl.step()));
        let mut bare = BareStep::record(&ctrl, x0.as_slice());
        g.bench_function("controller_step_paper", |b| b.iter(|| bare.step()));
        g.sample_size(10);
        let gamma = Gamma::sine(1.0, 1.0, 0.0);
        g.bench_function("simulate_paper_T5_dt1e-5", |b| {
            b.iter(|| {
                let tr = simulate(&ctrl, x0.as_slice(), &gamma, 5.0, false, 100).unwrap();
                assert!(tr.diverged.is_none());
                black_box(tr.summary.steps)
            })
        });
        g.finish();
    }
    if !skip("design") {
        let mut g = c.benchmark_group("design");
        g.warm_up_time(Duration::from_secs(1))
            .measurement_time(Duration::from_secs(3))
            .sample_size(20);
        g.bench_function("paper_minmax_1e-9", |b| {
            b.iter(|| {
                black_box(
                    minmax_lq(&sys, &x0, examples::PAPER_T, &MinMaxOptions::default()).unwrap(),
                )
            })
        });
        g.bench_function("paper_minmax_1e-9/structured", |b| {
            b.iter(|| {
                black_box(
                    minmax_lq_with(
                        &sys,
                        &x0,
                        examples::PAPER_T,
                        &MinMaxOptions::default(),
                        RiccatiMethod::Structured,
                    )
                    .unwrap(),
                )
            })
        });
        g.finish();
    }
}

fn scaling(c: &mut Criterion) {
    for nplants in family() {
        let (sys, x0) = scaling_system(nplants);
        let des = minmax_lq(&sys, &x0, 5.0, &MinMaxOptions::default()).unwrap();
        if !skip("step") {
            let mut g = c.benchmark_group("scaling/step");
            g.warm_up_time(Duration::from_secs(1))
                .measurement_time(Duration::from_secs(2));
            let ctrl = controller(&des, 1e-4);
            let mut cl = ClosedLoop::new(&ctrl, x0.as_slice());
            g.bench_with_input(BenchmarkId::from_parameter(nplants), &nplants, |b, _| {
                b.iter(|| cl.step())
            });
            g.finish();
        }
        if !skip("design") {
            let mut g = c.benchmark_group("scaling/design");
            g.warm_up_time(Duration::from_millis(500))
                .measurement_time(Duration::from_secs(3))
                .sample_size(10);
            g.bench_with_input(BenchmarkId::from_parameter(nplants), &nplants, |b, _| {
                b.iter(|| black_box(minmax_lq(&sys, &x0, 5.0, &MinMaxOptions::default()).unwrap()))
            });
            g.finish();
            if nplants <= 16 {
                let mut g = c.benchmark_group("scaling/design_dense");
                g.warm_up_time(Duration::from_millis(500))
                    .measurement_time(Duration::from_secs(3))
                    .sample_size(10);
                g.bench_with_input(BenchmarkId::from_parameter(nplants), &nplants, |b, _| {
                    b.iter(|| {
                        black_box(
                            minmax_lq_with(
                                &sys,
                                &x0,
                                5.0,
                                &MinMaxOptions::default(),
                                RiccatiMethod::Dense,
                            )
                            .unwrap(),
                        )
                    })
                });
                g.finish();
            }
        }
    }
}

criterion_group!(benches, baseline, paper, scaling);
criterion_main!(benches);
