//! The protocol suite of `arch3d serve --stdio` (`tests/protocol/test_server.py`, Python with
//! jsonschema) run against this build's binary: every method checked against
//! `docs/protocol.schema.json`, progress and cancellation (within 1 s, nothing left), 1,000
//! malformed or hostile messages, and the server's overhead beside the CLI (within 5 %).

mod common;

#[test]
fn the_protocol_suite_passes_against_the_binary() {
    let Some(python) = common::python("the_protocol_suite_passes_against_the_binary") else {
        return;
    };
    let out = tempfile::tempdir().expect("temp dir");
    let run = std::process::Command::new(python)
        .arg(common::workspace().join("tests/protocol/test_server.py"))
        .arg("--arch3d")
        .arg(common::BIN)
        .arg("--out")
        .arg(out.path())
        .current_dir(common::workspace())
        .output()
        .expect("run the suite");
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    eprintln!("{stdout}{stderr}");
    assert!(run.status.success(), "the protocol suite failed");
    assert!(stdout.contains("4 passed, 0 failed"), "{stdout}");
}
