//! `include/oism.h` is what cbindgen (pinned in Cargo.toml) generates from the crate now.
use std::path::Path;

#[test]
fn header_is_current() {
    let dir = env!("CARGO_MANIFEST_DIR");
    let config = cbindgen::Config::from_file(Path::new(dir).join("cbindgen.toml"))
        .expect("crates/oism-ffi/cbindgen.toml");
    let bindings = cbindgen::Builder::new()
        .with_crate(dir)
        .with_config(config)
        .generate()
        .expect("cbindgen cannot generate the header");
    let mut out = Vec::new();
    bindings.write(&mut out);
    let fresh = String::from_utf8(out).expect("utf-8");
    let path = Path::new(dir).join("include/oism.h");
    if std::env::var_os("OISM_REGENERATE_HEADER").is_some() {
        std::fs::write(&path, &fresh).expect("write include/oism.h");
    }
    let checked_in = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        checked_in == fresh,
        "crates/oism-ffi/include/oism.h is out of date with src/lib.rs: run \
         `OISM_REGENERATE_HEADER=1 cargo test -p oism-ffi --test header` to regenerate it"
    );
}
