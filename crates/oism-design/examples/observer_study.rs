//! The tables of docs/observer.md, from the output-feedback suite (release only):
//!
//! `cargo run --release -p oism-design --example observer_study -- variants [cases] [dt]`
//! `cargo run --release -p oism-design --example observer_study -- noise [cases]`
//! `cargo run --release -p oism-design --example observer_study -- cases [count] [dt]`
//!
//! Every figure is over the whole run [0, T] (T = 2) of `testing::suite_case(i, 2.0)`: the
//! min-max design from the true x(0), γ random within q.
use oism_design::simulate::Trajectory;
use oism_design::testing::{suite_case, suite_options, suite_pair};
use oism_design::tuning::{Bound, ControllerSpec, InjectionKind};

const T: f64 = 2.0;

fn spec(name: &str, q: f64, mu: f64, dt: f64, noise: f64) -> ControllerSpec {
    let mut s = match name {
        "paper" => ControllerSpec::paper(Bound::Constant(q), mu, dt),
        _ => ControllerSpec::new(Bound::Constant(q), mu, dt),
    };
    match name {
        "differentiator" => s.injection = InjectionKind::Differentiator,
        "unit_vector" => s.injection = InjectionKind::UnitVector,
        _ => {}
    }
    s.noise = noise;
    s
}

/// Per run: x̂(0) error / prior, peak |x − x̂| / max|x|, time to stay within 1 % of max|x|,
/// max|s|/(β dt), min sliding margin, worst/V*, worst/full state, t_c.
struct M {
    e0: f64,
    peak: f64,
    t1: f64,
    s_ratio: f64,
    margin: f64,
    cost: f64,
    vs_fs: f64,
    t_c: f64,
    failed: bool,
}

fn t_within(tr: &Trajectory, frac: f64) -> f64 {
    let n = tr.x.width;
    let maxx = (0..tr.t.len())
        .map(|k| tr.x.row(k).iter().map(|v| v * v).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    let mut from = f64::INFINITY;
    for k in 0..tr.t.len() {
        let e: f64 = (0..n)
            .map(|j| (tr.x.row(k)[j] - tr.x_hat.row(k)[j]).powi(2))
            .sum::<f64>()
            .sqrt();
        if e > frac * maxx {
            from = f64::INFINITY;
        } else if from.is_infinite() {
            from = tr.t[k];
        }
    }
    from
}

fn measure(i: usize, name: &str, dt: f64, noise: f64, plant_error: f64) -> Option<M> {
    let (case, des) = suite_case(i, T);
    let sp = spec(name, case.q, case.mu, dt, noise);
    let (ctrl, gains) = match sp.from_design(&des) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("case {i} {name}: {e}");
            return None;
        }
    };
    let opts = suite_options(&case, &des, T, noise, plant_error).ok()?;
    let (of, fs) = suite_pair(&ctrl, &case, &opts).ok()?;
    let s = &of.summary;
    let bad = |x: f64| if x.is_finite() { x } else { f64::INFINITY };
    let (w, wf) = match (s.worst_cost, fs.summary.worst_cost) {
        (Some(w), Some(f)) => (w, f),
        _ => (f64::INFINITY, 1.0),
    };
    let peak = (0..of.t.len())
        .map(|k| {
            (0..of.x.width)
                .map(|j| (of.x.row(k)[j] - of.x_hat.row(k)[j]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max);
    Some(M {
        e0: s.initial_error / s.prior_error,
        peak: peak / s.max_state,
        t1: t_within(&of, 0.01),
        s_ratio: s.max_abs_s / s.max_beta_dt,
        margin: s.min_sliding_margin,
        cost: bad(w / des.value),
        vs_fs: bad(w / wf),
        t_c: gains.t_c,
        failed: of.diverged.is_some() || s.failed_checks().count() > 0,
    })
}

fn med(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn row(label: &str, ms: &[M]) {
    let col = |f: &dyn Fn(&M) -> f64| -> (f64, f64) {
        let mut v: Vec<f64> = ms.iter().map(f).collect();
        let mx = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (med(&mut v), mx)
    };
    let (e0m, e0x) = col(&|m| m.e0);
    let (pm, px) = col(&|m| m.peak);
    let (tm, tx) = col(&|m| m.t1);
    let (sm, sx) = col(&|m| m.s_ratio);
    let (cm, cx) = col(&|m| m.cost);
    let (fm, fx) = col(&|m| m.vs_fs);
    let neg = ms.iter().filter(|m| m.margin < 0.0).count();
    let met = ms
        .iter()
        .filter(|m| {
            m.e0 <= 1.0
                && m.t1
                    <= m.t_c
                        .max(1e-300)
                        .max(if m.t_c == 0.0 { 0.05 * T } else { 0.0 })
                && m.s_ratio <= 5.0
                && m.margin >= 0.0
                && m.cost <= 1.02
                && m.vs_fs <= 1.02
        })
        .count();
    let fails = ms.iter().filter(|m| m.failed).count();
    println!(
        "| {label} | {} | {e0m:.2} / {e0x:.2} | {pm:.2} / {px:.3} | {} / {} | {sm:.2} / {sx:.2} | {neg} | {cm:.4} / {cx:.4} | {fm:.4} / {fx:.4} | {met} | {fails} |",
        ms.len(),
        fmt_t(tm),
        fmt_t(tx),
    );
}

fn fmt_t(t: f64) -> String {
    if t.is_finite() {
        format!("{t:.3}")
    } else {
        "never".into()
    }
}

fn header() {
    println!("| variant | runs | x̂(0) err / prior (median / max) | peak \\|x − x̂\\| / max\\|x\\| | t(1 %) s | max\\|s\\| / (β dt) | runs with β < \\|γ\\| + \\|GCA e\\| | worst / V* | worst / full state | all four targets | runs failing own checks |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let what = args.get(1).map_or("variants", |s| s.as_str());
    let count: usize = args.get(2).map_or(32, |s| s.parse().unwrap());
    let dt: f64 = args.get(3).map_or(1e-4, |s| s.parse().unwrap());
    match what {
        "variants" => {
            println!("suite of {count} systems, dt = {dt:e}, T = {T}");
            header();
            for name in ["auto", "differentiator", "unit_vector", "paper"] {
                let ms: Vec<M> = (0..count)
                    .filter_map(|i| measure(i, name, dt, 0.0, 0.0))
                    .collect();
                row(name, &ms);
            }
        }
        "noise" => {
            println!("suite of {count} systems, dt = {dt:e}, T = 2; the controller designed for the noise σ");
            header();
            for name in ["auto", "paper"] {
                for (sigma, err) in [
                    (1e-9, 0.0),
                    (1e-7, 0.0),
                    (1e-5, 0.0),
                    (1e-3, 0.0),
                    (0.0, 1e-4),
                ] {
                    let ms: Vec<M> = (0..count)
                        .filter_map(|i| measure(i, name, dt, sigma, err))
                        .collect();
                    let label = if err > 0.0 {
                        format!("{name}, plant error {err:e}")
                    } else {
                        format!("{name}, σ = {sigma:e}")
                    };
                    row(&label, &ms);
                }
            }
        }
        "cases" => {
            println!("| case | l | N | m | n̄ | p̄ | t_c | x̂(0) err / prior | t(1 %) | max\\|s\\|/(β dt) | worst / V* | worst / full state |");
            println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
            for i in 0..count {
                let (case, _) = suite_case(i, T);
                let s = &case.system;
                let noise: f64 = std::env::var("NOISE").map_or(0.0, |v| v.parse().unwrap());
                let perr: f64 = std::env::var("PLANT_ERROR").map_or(0.0, |v| v.parse().unwrap());
                if let Some(m) = measure(i, "auto", dt, noise, perr) {
                    println!(
                        "| {i} | {} | {} | {} | {} | {} | {:.3} | {:.3} | {} | {:.2} | {:.5} | {:.5} |",
                        s.observability_index,
                        s.n_plants(),
                        s.m(),
                        s.n(),
                        s.p(),
                        m.t_c,
                        m.e0,
                        fmt_t(m.t1),
                        m.s_ratio,
                        m.cost,
                        m.vs_fs
                    );
                }
            }
        }
        other => eprintln!("unknown study {other:?}: variants | noise | cases"),
    }
}
