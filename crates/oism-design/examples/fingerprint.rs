//! Fingerprints of the loop's results, to show that an optimisation changed nothing (issue 14:
//! "the same figures before and after, or the change explained"):
//!
//! `cargo run --release -p oism-design --example fingerprint -- run [--big] > before.jsonl`
//! `cargo run --release -p oism-design --example fingerprint -- compare before.jsonl after.jsonl`
//!
//! `run` prints one JSON line per run: the output-feedback suite (32 cases, T = 2, dt = 1e-4,
//! output feedback and full state), the paper's example at dt = 1e-3, 1e-4, 1e-5 (T = 5) and the
//! random family at N = 8, 16 (T = 5, dt = 1e-4); each with a hash of the tuned gains (their
//! JSON), of every recorded number (bit patterns) and the summary itself. `--big` adds the
//! gains at N = 64 (tuning only). `compare` reports, per run, whether the hashes agree and the
//! largest relative difference over the summaries' numbers; it exits 1 if any run differs by
//! more than 1e-9 relative.
use nalgebra::DVector;
use oism_design::simulate::{SimOptions, Trajectory};
use oism_design::testing::{random_system, suite_case, suite_options, suite_pair};
use oism_design::{minmax_lq, simulate_with, Bound, ControllerSpec, Gamma, MinMaxOptions};
use serde_json::{json, Value};

/// FNV-1a, 64 bits: stable across platforms and runs (not for security).
struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= x as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn floats<'a>(&mut self, v: impl IntoIterator<Item = &'a f64>) {
        for x in v {
            self.bytes(&x.to_bits().to_le_bytes());
        }
    }
    fn hex(&self) -> String {
        format!("{:016x}", self.0)
    }
}

fn traj_hash(tr: &Trajectory) -> String {
    let mut h = Fnv::new();
    h.floats(&tr.t);
    for s in tr.series() {
        h.floats(&s.data);
    }
    h.bytes(format!("{:?}", tr.diverged).as_bytes());
    h.hex()
}

fn json_hash(v: &impl serde::Serialize) -> String {
    let mut h = Fnv::new();
    h.bytes(serde_json::to_string(v).unwrap().as_bytes());
    h.hex()
}

fn line(name: &str, gains: &str, tr: &Trajectory) {
    let v = json!({
        "run": name,
        "gains": gains,
        "trajectory": traj_hash(tr),
        "summary": serde_json::to_value(&tr.summary).unwrap(),
    });
    println!("{v}");
}

fn run(big: bool) {
    for i in 0..32 {
        let (case, des) = suite_case(i, 2.0);
        let (ctrl, gains) = ControllerSpec::new(Bound::Constant(case.q), case.mu, 1e-4)
            .from_design(&des)
            .unwrap();
        let g = json_hash(&gains);
        let opts = suite_options(&case, &des, 2.0, 0.0, 0.0).unwrap();
        let (of, fs) = suite_pair(&ctrl, &case, &opts).unwrap();
        line(&format!("suite/{i}/output"), &g, &of);
        line(&format!("suite/{i}/full_state"), &g, &fs);
    }
    let paper = (
        oism_design::examples::paper_system(),
        oism_design::examples::paper_x0(),
    );
    let family = |n: usize| {
        let (sys, _) = random_system(1, n, 4, 2, 1, None, -0.5);
        let x0 = DVector::from_fn(sys.n(), |i, _| ((i * 7) % 5) as f64 * 0.2 - 0.4);
        (sys, x0)
    };
    let runs = [
        ("paper/dt=1e-3", &paper, 1e-3, 1),
        ("paper/dt=1e-4", &paper, 1e-4, 1),
        ("paper/dt=1e-5", &paper, 1e-5, 10),
    ];
    let fam8 = family(8);
    let fam16 = family(16);
    let more = [
        ("family/N=8", &fam8, 1e-4, 10),
        ("family/N=16", &fam16, 1e-4, 10),
    ];
    for (name, (sys, x0), dt, every) in runs.into_iter().chain(more) {
        let des = minmax_lq(sys, x0, 5.0, &MinMaxOptions::default()).unwrap();
        let (ctrl, gains) = ControllerSpec::new(Bound::Constant(1.0), 2.0, dt)
            .from_design(&des)
            .unwrap();
        let opts = SimOptions {
            horizon: Some(5.0),
            record_every: every,
            costs: Some(oism_design::CostWeights::from_system(sys, Some(&des))),
            ..Default::default()
        };
        let tr = simulate_with(&ctrl, x0.as_slice(), &Gamma::sine(1.0, 1.0, 0.0), &opts).unwrap();
        line(name, &json_hash(&gains), &tr);
    }
    if big {
        let (sys, x0) = family(64);
        let des = minmax_lq(&sys, &x0, 5.0, &MinMaxOptions::default()).unwrap();
        let (_, gains) = ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-4)
            .from_design(&des)
            .unwrap();
        let v = json!({ "run": "family/N=64 (gains)", "gains": json_hash(&gains),
            "summary": serde_json::to_value(&gains).unwrap() });
        println!("{v}");
    }
}

/// Every number of a JSON value with its path.
fn numbers(v: &Value, path: String, out: &mut Vec<(String, f64)>) {
    match v {
        Value::Number(n) => out.push((path, n.as_f64().unwrap())),
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                numbers(x, format!("{path}[{i}]"), out);
            }
        }
        Value::Object(o) => {
            for (k, x) in o {
                numbers(x, format!("{path}.{k}"), out);
            }
        }
        _ => {}
    }
}

fn compare(a: &str, b: &str) -> bool {
    let read = |p: &str| -> Vec<Value> {
        std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    };
    let (ra, rb) = (read(a), read(b));
    let mut ok = ra.len() == rb.len();
    let mut worst = 0.0f64;
    for (x, y) in ra.iter().zip(&rb) {
        let same = |k: &str| x[k] == y[k];
        let (mut na, mut nb) = (Vec::new(), Vec::new());
        numbers(&x["summary"], String::new(), &mut na);
        numbers(&y["summary"], String::new(), &mut nb);
        let mut rel = if na.len() == nb.len() {
            0.0
        } else {
            f64::INFINITY
        };
        let mut at = String::new();
        for ((p, u), (_, v)) in na.iter().zip(&nb) {
            let d = (u - v).abs() / u.abs().max(v.abs()).max(1e-300);
            if d > rel {
                rel = d;
                at = p.clone();
            }
        }
        worst = worst.max(rel);
        ok &= rel <= 1e-9;
        println!(
            "{:<26} gains {:<5} trajectory {:<5} summary max rel {rel:.2e} {at}",
            x["run"].as_str().unwrap_or("?"),
            if same("gains") { "same" } else { "DIFF" },
            if same("trajectory") { "same" } else { "DIFF" },
        );
    }
    println!(
        "{} runs, worst relative difference {worst:.2e}: {}",
        ra.len(),
        if ok { "within 1e-9" } else { "BEYOND 1e-9" }
    );
    ok
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("run") => run(args.iter().any(|a| a == "--big")),
        Some("compare") if args.len() == 3 => {
            if !compare(&args[1], &args[2]) {
                std::process::exit(1);
            }
        }
        _ => {
            eprintln!("usage: fingerprint run [--big] | fingerprint compare A.jsonl B.jsonl");
            std::process::exit(2);
        }
    }
}
