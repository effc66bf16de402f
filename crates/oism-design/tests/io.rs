//! Controller documents (issue 13): bounded regular-file reads, the checksum, the costs
//! checked against the plants at load, version-1 documents still read.
use oism_core::Error;
use oism_design::io::{self, MAX_FILE_BYTES};
use oism_design::tuning::{Bound, ControllerSpec};
use oism_design::{testing, CostWeights, SavedController};
use serde_json::Value;
use std::path::PathBuf;

fn saved() -> SavedController {
    let sys = testing::paper_example();
    let spec = ControllerSpec::new(Bound::Constant(1.0), 1.5, 1e-3);
    let sched = testing::lqr_schedule(&sys).unwrap();
    let d = testing::d_table(&sys, 1.0, 10).unwrap();
    let (ctrl, gains) = spec.build(&sys, sched, d, 1.0).unwrap();
    let mut costs = CostWeights::from_system(&sys, None);
    costs.designed = Some(vec![1.0; sys.plants.len()]);
    costs.designed_value = Some(1.0);
    SavedController::new(
        &ctrl,
        Some(costs),
        Some(testing::paper_x0().as_slice().to_vec()),
        Some(1.0),
        Some(&gains),
    )
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("oism-io-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn value_name(r: Result<SavedController, Error>) -> String {
    match r {
        Err(Error::Value { name, message }) => format!("{name}: {message}"),
        Err(Error::Shape { name, .. }) => format!("{name}: shape"),
        Err(e) => panic!("unexpected error {e:?}"),
        Ok(_) => panic!("loaded"),
    }
}

#[test]
fn special_files_are_refused_before_they_are_read() {
    for p in ["/dev/zero", "/dev/urandom"] {
        let e = value_name(io::load(p));
        assert!(
            e.starts_with("path: cannot read") && e.contains("not a regular file (a device)"),
            "{e}"
        );
    }
    let e = value_name(io::load(std::env::temp_dir()));
    assert!(e.contains("directory"), "{e}");
    let fifo = tmp("fifo.json");
    let _ = std::fs::remove_file(&fifo);
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    if made.map(|s| s.success()).unwrap_or(false) {
        // A plain open would block here forever (no writer).
        let e = value_name(io::load(&fifo));
        assert!(e.contains("not a regular file (a FIFO)"), "{e}");
    }
    // A sparse file over the cap: refused by its size, without reading it.
    let big = tmp("big.json");
    std::fs::File::create(&big)
        .unwrap()
        .set_len(MAX_FILE_BYTES + 1)
        .unwrap();
    let e = value_name(io::load(&big));
    assert!(
        e.contains("over the") && e.contains("MAX_FILE_BYTES"),
        "{e}"
    );
    std::fs::remove_file(&big).ok();
}

#[test]
fn saved_documents_carry_a_checksum_that_is_checked() {
    let s = saved();
    let text = s.to_json().unwrap();
    let doc: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(doc["version"], 2);
    let sum = doc["checksum"].as_str().unwrap();
    assert!(sum.starts_with("fnv1a64:") && sum.len() == 8 + 16, "{sum}");
    assert_eq!(io::checksum(&doc), sum);
    // Re-formatted (compact, keys in another order): same content, still loads.
    assert!(SavedController::from_json(&serde_json::to_string(&doc).unwrap()).is_ok());
    // Any one value changed: refused, named `checksum`, with the path when read from a file.
    let changed = text.replacen("\"dt\": 0.001", "\"dt\": 0.002", 1);
    assert_ne!(changed, text);
    assert!(value_name(SavedController::from_json(&changed)).starts_with("checksum: mismatch"));
    let p = tmp("changed.json");
    std::fs::write(&p, &changed).unwrap();
    let e = value_name(io::load(&p));
    assert!(
        e.starts_with("checksum: mismatch") && e.contains(&p.display().to_string()),
        "{e}"
    );
    // A version-2 document without its checksum is refused; a version-1 one loads unchecked.
    let mut d = doc.clone();
    d.as_object_mut().unwrap().remove("checksum");
    assert!(
        value_name(SavedController::from_json(&d.to_string())).starts_with("checksum: is missing")
    );
    d["version"] = 1.into();
    assert!(SavedController::from_json(&d.to_string()).is_ok());
    d["version"] = 3.into();
    assert!(value_name(SavedController::from_json(&d.to_string())).starts_with("version"));
    // One flipped digit anywhere in a number of the file: caught.
    let bytes = text.as_bytes();
    let mut caught = 0;
    for (i, &b) in bytes
        .iter()
        .enumerate()
        .filter(|(_, b)| b.is_ascii_digit())
        .step_by(97)
    {
        let mut t = bytes.to_vec();
        t[i] = if b == b'9' { b'8' } else { b + 1 };
        let t = String::from_utf8(t).unwrap();
        match SavedController::from_json(&t) {
            // Only a digit past a double's precision (the same f64) may load: same content.
            Ok(_) => assert_eq!(
                serde_json::from_str::<Value>(&t).unwrap(),
                doc,
                "a changed digit at byte {i} loaded"
            ),
            Err(_) => caught += 1,
        }
    }
    assert!(caught > 10);
}

#[test]
fn costs_that_disagree_with_the_plants_are_refused_at_load() {
    let text = saved().to_json().unwrap();
    let base: Value = serde_json::from_str(&text).unwrap();
    type Change = Box<dyn Fn(&mut Value)>;
    let cases: Vec<(&str, Change)> = vec![
        (
            "costs.g[0]",
            Box::new(|d| d["costs"]["g"][0] = serde_json::json!([[1.0]])),
        ),
        (
            "costs.q[1]",
            Box::new(|d| d["costs"]["q"][1] = serde_json::json!([[1.0, 0.0], [0.0, 1.0]])),
        ),
        (
            "costs.q",
            Box::new(|d| {
                d["costs"]["q"].as_array_mut().unwrap().pop();
            }),
        ),
        (
            "costs.r",
            Box::new(|d| d["costs"]["r"] = serde_json::json!([[1.0, 0.0], [0.0, 1.0]])),
        ),
        (
            "costs.designed",
            Box::new(|d| {
                d["costs"]["designed"].as_array_mut().unwrap().pop();
            }),
        ),
    ];
    for (field, change) in cases {
        let mut d = base.clone();
        change(&mut d);
        io::seal(&mut d); // a consistent checksum: the field check itself refuses it
        let e = value_name(SavedController::from_json(&d.to_string()));
        assert!(e.starts_with(&format!("{field}:")), "{field}: {e}");
    }
}

#[test]
fn saves_are_atomic_and_round_trip() {
    let s = saved();
    let p = tmp("saved.json");
    io::save(&p, &s).unwrap();
    let back = io::load(&p).unwrap();
    assert_eq!(back.controller, s.controller);
    let dir = p.parent().unwrap();
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty());
    let e = io::save(dir, &s).unwrap_err().to_string();
    assert!(e.contains("cannot write"), "{e}");
}
