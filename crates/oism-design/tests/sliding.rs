//! u1 and its effort (docs/sliding.md): the summary's effort and chattering figures, and the
//! boundary layer against the paper's discontinuous u1 on the paper's example.
use oism_core::{Controller, Profile, Switching};
use oism_design::simulate::{simulate_with, Gamma, SimOptions, Summary};
use oism_design::tuning::{Bound, ControllerSpec, DEFAULT_SWITCHING};
use oism_design::{CostWeights, MinMaxDesign, SavedController};

fn design() -> MinMaxDesign {
    oism_design::testing::paper_design().unwrap()
}

fn run(des: &MinMaxDesign, law: Switching, dt: f64) -> Summary {
    let mut spec = ControllerSpec::new(Bound::Constant(1.0), 1.5, dt);
    spec.switching = law;
    let (ctrl, _) = spec.from_design(des).unwrap();
    let o = SimOptions {
        costs: Some(CostWeights::from_system(&des.system, Some(des))),
        record_every: 1 << 30,
        ..Default::default()
    };
    let tr = simulate_with(&ctrl, des.x0.as_slice(), &Gamma::sine(1.0, 1.0, 0.0), &o).unwrap();
    assert!(tr.diverged.is_none());
    tr.summary
}

/// The effort figures add up: applied costs = costs − ½∫u0'Ru0 + ½∫u'Ru, and u1 ≡ 0 (β = 0,
/// γ = 0, full state) makes them equal with no variation.
#[test]
fn effort_is_reported_and_consistent() {
    let des = design();
    let s = run(&des, Switching::Unit, 1e-4);
    let (e0, e) = (s.effort_u0.unwrap(), s.effort_u.unwrap());
    // P1, γ = sin t, the paper's u1: the switching term costs ≈ 10× the design's energy.
    assert!(e0 > 0.1 && e > 5.0 * e0, "effort u0 {e0}, u {e}");
    for ((h, a), _) in s
        .costs
        .as_ref()
        .unwrap()
        .iter()
        .zip(s.applied_costs.as_ref().unwrap())
        .zip(0..)
    {
        assert!((a - (h - e0 + e)).abs() <= 1e-12 * a.abs());
    }
    assert!(s.worst_applied_cost.unwrap() >= s.worst_cost.unwrap());
    // Switching every sample: TV(u1)/s of the order of β/dt (dt = 1e-4).
    let beta = s.max_beta_dt / 1e-4;
    assert!(
        s.u1_variation_rate > 0.1 * beta / 1e-4,
        "TV {} vs β/dt {}",
        s.u1_variation_rate,
        beta / 1e-4
    );

    let (ctrl, _) = ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-3)
        .from_design(&des)
        .unwrap();
    let mut cfg = ctrl.config().clone();
    cfg.beta = Profile::Constant(0.0);
    cfg.beta_fallback = None;
    let o = SimOptions {
        costs: Some(CostWeights::from_system(&des.system, Some(&des))),
        full_state: true,
        record_every: 1 << 30,
        ..Default::default()
    };
    let z = simulate_with(
        &Controller::new(cfg).unwrap(),
        des.x0.as_slice(),
        &Gamma::Zero,
        &o,
    )
    .unwrap()
    .summary;
    assert_eq!(z.effort_u0, z.effort_u);
    assert_eq!(z.u1_variation_rate, 0.0);
    assert_eq!(z.costs, z.applied_costs);
}

/// The boundary layer φ = β dt keeps the sliding accuracy (max|s| ≤ β dt), the design's cost,
/// and cuts the chattering and the effort (measured on P1 at dt = 1e-4: TV(u1)/s 1.3e4 → 0.70,
/// ½∫u'Ru 6.58 → 3.24, max|s|/(β dt) 1.00 → 0.13, worst/V* 1.00015 both).
#[test]
fn boundary_layer_keeps_sliding_and_cuts_chattering() {
    let des = design();
    let dt = 1e-4;
    let unit = run(&des, Switching::Unit, dt);
    let layer = run(&des, Switching::BoundaryLayer { width: 1.0 }, dt);
    assert!(
        layer.max_abs_s <= layer.max_beta_dt,
        "max|s| {}",
        layer.max_abs_s
    );
    assert!(layer.failed_checks().count() == 0);
    assert!(
        layer.u1_variation_rate * 100.0 <= unit.u1_variation_rate,
        "TV {} vs {}",
        layer.u1_variation_rate,
        unit.u1_variation_rate
    );
    assert!(layer.effort_u.unwrap() < 0.75 * unit.effort_u.unwrap());
    let (wl, wu) = (
        layer.worst_cost_rel_error.unwrap(),
        unit.worst_cost_rel_error.unwrap(),
    );
    assert!(wl.abs() <= 0.02 && (wl - wu).abs() <= 1e-3, "{wl} vs {wu}");
}

/// The default is the boundary layer; the paper's spec keeps the unit vector; a controller file
/// without `switching` (written before it existed) loads with the paper's law; a width below
/// 0.5 is refused.
#[test]
fn switching_defaults_and_validation() {
    assert_eq!(DEFAULT_SWITCHING, Switching::BoundaryLayer { width: 1.0 });
    assert_eq!(
        ControllerSpec::paper(Bound::Constant(1.0), 1.5, 1e-4).switching,
        Switching::Unit
    );
    let des = design();
    let (ctrl, _) = ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-3)
        .from_design(&des)
        .unwrap();
    assert_eq!(ctrl.config().switching, DEFAULT_SWITCHING);
    let json = SavedController::new(&ctrl, None, None, None, None)
        .to_json()
        .unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert!(v["controller"]["switching"].is_object());
    v["controller"].as_object_mut().unwrap().remove("switching");
    // A document written before the option existed is a version-1 one (no checksum).
    v.as_object_mut().unwrap().remove("checksum");
    v["version"] = serde_json::json!(1);
    let old = SavedController::from_json(&v.to_string()).unwrap();
    assert_eq!(old.controller.switching, Switching::Unit);
    let mut bad = ctrl.config().clone();
    bad.switching = Switching::BoundaryLayer { width: 0.3 };
    assert!(matches!(
        Controller::new(bad),
        Err(oism_core::Error::Value { .. })
    ));
}
