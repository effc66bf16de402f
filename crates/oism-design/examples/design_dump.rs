//! Dumps the min-max design of N random plants (the `design_scaling` family) to a text file,
//! every number in full precision, to compare two builds: `cargo run --release -p oism-design
//! --example design_dump -- N out.txt [auto|dense|structured|mixed]`, then `design_dump diff a b`
//! (`mixed`: structured, N plants of sizes 2, 3, 4, 5, … and m = 2, the any-size kernels).
use nalgebra::{DMatrix, DVector};
use oism_design::testing::random_system;
use oism_design::{minmax_lq_with, KnownInput, MinMaxOptions, MultiPlant, Plant, RiccatiMethod};
use std::fmt::Write;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args[0] == "diff" {
        return diff(&args[1], &args[2]);
    }
    let nplants: usize = args[0].parse().unwrap();
    let method = match args.get(2).map(|s| s.as_str()) {
        Some("dense") => RiccatiMethod::Dense,
        Some("structured" | "mixed") => RiccatiMethod::Structured,
        _ => RiccatiMethod::Auto,
    };
    let sys = if args.get(2).map(|s| s.as_str()) == Some("mixed") {
        mixed(nplants)
    } else {
        random_system(1, nplants, 4, 2, 1, None, -0.5).0
    };
    let x0 = DVector::from_fn(sys.n(), |i, _| ((i * 7) % 5) as f64 * 0.2 - 0.4);
    let t = std::time::Instant::now();
    let des = minmax_lq_with(&sys, &x0, 5.0, &MinMaxOptions::default(), method).unwrap();
    eprintln!(
        "N = {nplants}: design {:?}, {} solves, value {:.15e}, gap {:e}",
        t.elapsed(),
        des.iterations,
        des.value,
        des.gap
    );
    let mut s = String::new();
    let mut line = |name: &str, v: &[f64]| {
        write!(s, "{name}").unwrap();
        for x in v {
            write!(s, " {x:e}").unwrap();
        }
        s.push('\n');
    };
    line("value", &[des.value]);
    line("lower_bound", &[des.lower_bound]);
    line("gap", &[des.gap]);
    line("weights", &des.weights);
    line("costs", &des.costs);
    line("riccati_residual", &[des.riccati_residual]);
    line("schedule_values", &des.schedule.values);
    line("schedule_slopes", &des.schedule.slopes);
    std::fs::write(&args[1], s).unwrap();
}

/// Plants of sizes 2, 3, 4, 5, 2, … with two inputs (R not diagonal).
fn mixed(nplants: usize) -> MultiPlant {
    let mut rng = oism_design::simulate::SplitMix64::new(99);
    loop {
        let plants: Option<Vec<Plant>> = (0..nplants)
            .map(|i| {
                let n = 2 + i % 4;
                let a = DMatrix::from_fn(n, n, |i, j| {
                    rng.normal() / (n as f64).sqrt() - if i == j { 0.5 } else { 0.0 }
                });
                let b = DMatrix::from_fn(n, 2, |_, _| rng.normal());
                let c = DMatrix::from_fn(2, n, |_, _| rng.normal());
                Plant::new(a, b, c, None, None, KnownInput::Zero).ok()
            })
            .collect();
        let r = DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
        if let Some(s) = plants.and_then(|p| MultiPlant::new(p, r).ok()) {
            return s;
        }
    }
}

/// Largest differences per line: absolute, and relative to the line's largest |entry|.
fn diff(a: &str, b: &str) {
    let (a, b) = (
        std::fs::read_to_string(a).unwrap(),
        std::fs::read_to_string(b).unwrap(),
    );
    for (la, lb) in a.lines().zip(b.lines()) {
        let mut ia = la.split_whitespace();
        let mut ib = lb.split_whitespace();
        let name = ia.next().unwrap();
        ib.next();
        let va: Vec<f64> = ia.map(|v| v.parse().unwrap()).collect();
        let vb: Vec<f64> = ib.map(|v| v.parse().unwrap()).collect();
        if va.len() != vb.len() {
            println!("{name}: lengths {} vs {}", va.len(), vb.len());
            continue;
        }
        let scale = va.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let (mut worst, mut at, mut rel_each) = (0.0f64, 0, 0.0f64);
        for (i, (x, y)) in va.iter().zip(&vb).enumerate() {
            let d = (x - y).abs();
            if d > worst {
                worst = d;
                at = i;
            }
            if x.abs() > 1e-6 * scale {
                rel_each = rel_each.max(d / x.abs());
            }
        }
        println!(
            "{name}: {} numbers, max |diff| {worst:.3e} (at {at}), relative to the line's max {:.3e}, entrywise (entries > 1e-6 max) {rel_each:.3e}",
            va.len(),
            worst / scale.max(f64::MIN_POSITIVE)
        );
    }
}
