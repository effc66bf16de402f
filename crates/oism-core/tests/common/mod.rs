//! The controllers and output sequences shared by the embedded tests (`mod common;`).
#![allow(dead_code)]
use nalgebra::DMatrix;
use oism_core::finite_time::Window;
use oism_core::{
    ControllerConfig, Coordinates, Injection, ObserverConfig, PlantBlocks, Profile, Switching,
    Table,
};

/// `copies` third-order plants (n̄ = 3·copies, p̄ = 2·copies, m = 1 or 2).
pub fn plants(copies: usize, m: usize) -> Vec<PlantBlocks> {
    let c = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.2]);
    let base = [[-1.0, -2.0, -2.0], [0.4, -0.3, -1.0], [-0.5, 0.2, -0.6]];
    (0..copies)
        .map(|i| {
            let a = base[i % 3];
            let f = 1.0 + 0.05 * (i / 3) as f64;
            let b = [1.0, 1.5, 0.8][i % 3] * f;
            PlantBlocks {
                a: DMatrix::from_row_slice(
                    3,
                    3,
                    &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, a[0] * f, a[1], a[2] / f],
                ),
                b: if m == 1 {
                    DMatrix::from_row_slice(3, 1, &[0.0, 0.0, b])
                } else {
                    DMatrix::from_row_slice(3, 2, &[0.0, 0.0, 0.0, 0.3, b, 0.1])
                },
                c: c.clone(),
            }
        })
        .collect()
}

pub fn window(window: usize, spacing: usize, floor: f64, tol: f64) -> Window {
    Window {
        window,
        spacing,
        floor,
        residual_tol: tol,
        error_bound: 1e-6,
    }
}

pub fn config(copies: usize, m: usize, tol: f64) -> ControllerConfig {
    let pl = plants(copies, m);
    let n: usize = 3 * copies;
    let p = 2 * copies;
    let rows = 51;
    let mut sched = Vec::with_capacity(rows * m * (n + 1));
    for i in 0..rows {
        for r in 0..m {
            for j in 0..n {
                sched.push(0.1 * (j as f64 + 1.0 + r as f64) * (1.0 + 0.01 * i as f64));
            }
        }
        for r in 0..m {
            sched.push(0.05 * (r as f64 + 1.0));
        }
    }
    let mut d = vec![0.0; n];
    for a in 0..copies {
        d[3 * a + 2] = 0.2;
    }
    ControllerConfig {
        plants: pl,
        dt: 1e-4,
        horizon: 1.0,
        schedule: Table::new(0.0, 0.02, m * (n + 1), sched.clone())
            .unwrap()
            .with_slopes(sched.iter().map(|v| 0.5 * v).collect())
            .unwrap(),
        d: Table::constant(&d).unwrap(),
        beta: Profile::Exp {
            c0: 1.3,
            c1: 5.0,
            rate: 0.5,
        },
        beta_fallback: Some(Profile::Constant(8.0)),
        observer: ObserverConfig {
            l_gain: DMatrix::from_fn(n, p, |i, j| if i == j { 1.0 } else { 0.0 }),
            tau: 3e-3,
            filter_order: 0,
            injection: Injection::FiniteTime {
                windows: vec![
                    window(0, 1, 1e-3, tol),
                    window(40, 2, 0.0, tol),
                    window(400, 4, 0.0, tol),
                ],
                bound: Profile::Exp {
                    c0: 50.0,
                    c1: 50.0,
                    rate: 1.0,
                },
            },
            coordinates: Coordinates::SlidingCompensated,
            lag_compensation: false,
        },
        switching: Switching::Unit,
        divergence_limit: 1e12,
    }
}

/// A synthetic output sequence (the comparison needs the same y for both loops, not a plant).
pub fn fill(k: usize, y: &mut [f64]) {
    let t = k as f64 * 1e-4;
    for (i, v) in y.iter_mut().enumerate() {
        *v = 0.3 * (t * (i as f64 + 1.0)).sin() + 0.01 * (37.0 * t + i as f64).cos();
    }
}
