//! The embedded step never allocates: a counting global allocator watches it (its own test
//! binary, as the counter is process-wide).
use oism_core::embedded;
use oism_core::Controller;
use stats_alloc::{Region, StatsAlloc, INSTRUMENTED_SYSTEM};
use std::alloc::System;

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

mod common;
use common::{config, fill};

#[test]
fn the_embedded_step_does_not_allocate() {
    let ctrl = Controller::new(config(3, 1, 1e-9)).unwrap();
    let owned = ctrl.embedded::<f32>().unwrap();
    let tab = owned.tables();
    let mut buf = owned.state_buffer();
    let mut y = vec![0.0; ctrl.p()];
    let mut y32 = vec![0.0f32; ctrl.p()];
    let mut u = [0.0f32; 1];
    fill(0, &mut y);
    y32.iter_mut().zip(&y).for_each(|(a, b)| *a = *b as f32);
    let mut st = embedded::State::new(&tab, &mut buf, &y32, None).unwrap();
    let steps = 20_000;
    let mut k0 = 0;
    let mut seen = vec![];
    for _attempt in 0..3 {
        let region = Region::new(GLOBAL);
        for k in k0..k0 + steps {
            fill(k, &mut y);
            y32.iter_mut().zip(&y).for_each(|(a, b)| *a = *b as f32);
            tab.step(&mut st, k, &y32, &mut u).unwrap();
        }
        let stats = region.change();
        let n = stats.allocations + stats.reallocations;
        if n == 0 {
            assert!(u[0].is_finite());
            return;
        }
        assert!(n < steps / 100, "step allocates: {stats:?}");
        seen.push(stats);
        k0 += steps;
    }
    panic!("allocations in every attempt: {seen:?}");
}
