//! `oism_design::export` from Rust: a saved controller document to Rust and C text, the header
//! (what the file records and what it does not), the sizes, the budget and the refusals.
use oism_design::export::{export, DesignNotes, ExportOptions, Precision};
use oism_design::testing::{paper_design, paper_x0};
use oism_design::{Bound, ControllerSpec, CostWeights, SavedController};

fn saved() -> String {
    let des = paper_design().unwrap();
    let (ctrl, gains) = ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-3)
        .from_design(&des)
        .unwrap();
    let costs = CostWeights::from_system(&des.system, Some(&des));
    SavedController::new(
        &ctrl,
        Some(costs),
        Some(paper_x0().as_slice().to_vec()),
        Some(1.0),
        Some(&gains),
    )
    .to_json()
    .unwrap()
}

#[test]
fn a_saved_document_exports_with_its_design_and_sizes() {
    let (ctrl, notes) = DesignNotes::from_json(&saved()).unwrap();
    assert!(notes.lambda.is_none() && notes.mu.is_none() && notes.x0.is_some());
    let ex = export(&ctrl, &notes, &ExportOptions::default()).unwrap();
    let design = ex.header.iter().find(|l| l.starts_with("design:")).unwrap();
    assert!(design.contains("lambda* = not recorded"), "{design}");
    assert!(design.contains("mu = not recorded") && design.contains("q = 1"));
    assert!(design.contains("dt = 0.001") && design.contains("T = 5"));
    assert_eq!(
        ex.total_bytes,
        ex.sizes.iter().map(|s| s.bytes).sum::<usize>()
    );
    assert!(ex
        .rust
        .contains("pub static CONTROLLER: oism_core::embedded::Tables<'static, f64>"));
    assert!(ex.c_source.contains("const OismTables OISM_CONTROLLER = {"));
    assert!(ex.c_header.contains(&format!(
        "(OISM_STATE_HEADER_BYTES / sizeof(oism_real) + {})",
        ex.state_len
    )));
    // f32 halves every scalar table.
    let f = export(
        &ctrl,
        &notes,
        &ExportOptions {
            precision: Precision::F32,
            max_bytes: None,
        },
    )
    .unwrap();
    for (a, b) in ex.sizes.iter().zip(&f.sizes) {
        if !a.name.ends_with("offsets") && a.name != "observer.windows" {
            assert_eq!(a.bytes, 2 * b.bytes, "{}", a.name);
        }
    }
    // A budget: the time tables shrink, the rest is kept.
    let budget = ex.total_bytes * 3 / 4;
    let small = export(
        &ctrl,
        &notes,
        &ExportOptions {
            precision: Precision::F64,
            max_bytes: Some(budget),
        },
    )
    .unwrap();
    assert!(small.total_bytes <= budget);
    let c = small.coarsening.as_ref().unwrap();
    let acc = c.accuracy.as_ref().unwrap();
    assert!(acc.coarse_error.is_finite() && acc.max_du.is_finite() && !acc.diverged);
    assert!(small.report().contains("accuracy of the coarse tables"));
    for (a, b) in ex.sizes.iter().zip(&small.sizes) {
        if !a.coarsenable {
            assert_eq!(a, b);
        }
    }
    let e = export(
        &ctrl,
        &notes,
        &ExportOptions {
            precision: Precision::F64,
            max_bytes: Some(100),
        },
    )
    .unwrap_err();
    assert!(
        matches!(e, oism_core::Error::Value { ref name, .. } if name == "max_bytes"),
        "{e}"
    );
}
