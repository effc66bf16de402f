//! Runs the README's Rust example (`examples/quickstart.rs`, shown verbatim in README.md;
//! tests/test_docs.py checks the text is the same).
#[path = "../examples/quickstart.rs"]
mod quickstart;

#[test]
fn readme_example_runs() {
    quickstart::main().expect("the README's Rust example");
}
