//! `arch3d guide`, `robot` and the simulator's robot commands through the binary: a case
//! guided on the simulated robot and over a pseudo-terminal to the firmware simulator, a few
//! trials, and plans refused for their reach.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{arch3d, BIN};
use serde_json::Value;

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).expect("read")).expect("json")
}

/// `guide --plan … --scan … --ct-surface … --landmarks …` for the case in `case`, then `rest`.
fn guide_case(case: &Path, rest: &[&str]) -> common::Run {
    let f = |name: &str| case.join(name).to_str().expect("utf-8 path").to_string();
    let mut args = vec![
        "guide".to_string(),
        "--plan".into(),
        f("plan.json"),
        "--scan".into(),
        f("scan.stl"),
        "--ct-surface".into(),
        f("ct.stl"),
        "--landmarks".into(),
        f("landmarks.json"),
    ];
    args.extend(rest.iter().map(|a| a.to_string()));
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    arch3d(&refs)
}

fn number(v: &Value, path: &[&str]) -> f64 {
    let mut v = v;
    for k in path {
        v = &v[*k];
    }
    v.as_f64()
        .unwrap_or_else(|| panic!("{path:?} is not a number: {v}"))
}

/// A lower-arch case: its plan passes `plan check` against the scan (CT registered from the
/// landmarks) and is guided on the calibrated simulated robot to within 0.15 mm at entry and
/// apex and 0.3° of the plan (the trials' worst over 100 is half that), with every command,
/// reading and cue in the report's log.
#[test]
fn a_planned_implant_is_guided_on_the_simulated_robot() {
    let dir = tempfile::tempdir().expect("temp dir");
    let case = dir.path().join("case");
    let r = arch3d(&[
        "sim",
        "guide-case",
        "--jaw",
        "lower",
        "--seed",
        "4",
        "-o",
        s(&case),
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let f = |name: &str| case.join(name);
    let r = arch3d(&[
        "plan",
        "check",
        s(&f("plan.json")),
        "--scan",
        s(&f("scan.stl")),
        "--ct-surface",
        s(&f("ct.stl")),
        "--landmarks",
        s(&f("landmarks.json")),
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        r.stdout.contains("misses the entry by 0.000 mm"),
        "{}",
        r.stdout
    );
    let report = dir.path().join("guide.json");
    let r = guide_case(&case, &["--robot", "sim", "--report", s(&report)]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let doc = json(&report);
    assert_eq!(doc["format"], "arch3d-guide-report/1");
    let g = &doc["guided"][0];
    for (key, limit) in [("entry_mm", 0.15), ("apex_mm", 0.15), ("angle_deg", 0.3)] {
        let v = number(g, &["truth_deviations", key]);
        assert!(v < limit, "{key} {v}");
    }
    let log = g["log"].as_array().expect("log");
    let kinds = |k: &str| log.iter().filter(|e| e["kind"] == k).count();
    assert!(
        kinds("command") >= 1 && kinds("reading") > 10 && kinds("cue") == 3,
        "{}",
        log.len()
    );
}

/// The serial path end to end: the nominal robot, tips measured on a simulated robot, its
/// calibration, and the same robot's controller simulated on a pty, guided over the line.
#[test]
fn a_planned_implant_is_guided_over_the_serial_line() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let case = d.join("case");
    let r = arch3d(&[
        "sim",
        "guide-case",
        "--jaw",
        "lower",
        "--seed",
        "6",
        "-o",
        s(&case),
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let (nominal, tips, calibrated) = (
        d.join("nominal.json"),
        d.join("tips.json"),
        d.join("cal.json"),
    );
    assert_eq!(arch3d(&["robot", "nominal", "-o", s(&nominal)]).code, 0);
    assert_eq!(
        arch3d(&["sim", "robot-tips", "--seed", "3", "-o", s(&tips)]).code,
        0
    );
    let r = arch3d(&[
        "robot",
        "calibrate",
        s(&nominal),
        s(&tips),
        "-o",
        s(&calibrated),
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    // Tips measured with 10 µm of noise per axis: 17 µm RMS of 3-D residual is the noise.
    let after: f64 = r
        .stdout
        .split("RMS before, ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|t| t.parse().ok())
        .expect("the RMS after");
    assert!(after < 0.025, "{}", r.stdout);
    let link = d.join("link.txt");
    let mut firmware = Command::new(BIN)
        .args([
            "sim",
            "robot-firmware",
            "--seed",
            "3",
            "--link",
            s(&link),
            "--seconds",
            "60",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("firmware");
    // The firmware writes the path atomically; wait for it.
    let started = Instant::now();
    let port = loop {
        let text = std::fs::read_to_string(&link).unwrap_or_default();
        if !text.trim().is_empty() || started.elapsed() > Duration::from_secs(20) {
            break text.trim().to_string();
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(!port.is_empty(), "the firmware wrote no serial line's path");
    let report = d.join("guide.json");
    let robot = format!("serial:{port}");
    let r = guide_case(
        &case,
        &[
            "--robot",
            &robot,
            "--robot-file",
            s(&calibrated),
            "--report",
            s(&report),
        ],
    );
    let _ = firmware.kill();
    let _ = firmware.wait();
    assert_eq!(r.code, 0, "{}", r.stderr);
    let g = &json(&report)["guided"][0];
    assert!(number(g, &["model_deviations", "entry_mm"]) < 0.1, "{g}");
    assert_eq!(json(&report)["robot"], robot.as_str());
}

/// Trials: two plans on simulated arches, both jaws, within the bounds on the means;
/// the report holds both and their summary.
#[test]
fn trials_report_their_deviations() {
    let dir = tempfile::tempdir().expect("temp dir");
    let report = dir.path().join("trials.json");
    let r = arch3d(&[
        "guide",
        "--robot",
        "sim",
        "--trials",
        "2",
        "--seed",
        "5",
        "--report",
        s(&report),
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let doc = json(&report);
    assert_eq!(doc["trials"].as_array().map(Vec::len), Some(2));
    assert!(number(&doc, &["summary", "entry_mm", "mean"]) < 0.3);
    assert!(number(&doc, &["summary", "apex_mm", "mean"]) < 0.35);
    assert!(number(&doc, &["summary", "angle_deg", "mean"]) < 0.5);
    assert!(number(&doc, &["summary", "ct_registration_mm", "max"]) < 0.1);
}

/// A plan tilted 40° from its site's axis is beyond the robot's roll and crank: `plan check
/// --scan` and `guide` refuse it naming the reach and the distances; trials on a serial robot,
/// and a plan without its scan, are usage errors.
#[test]
fn unreachable_plans_and_bad_requests_are_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let case = dir.path().join("case");
    assert_eq!(
        arch3d(&["sim", "guide-case", "--seed", "2", "-o", s(&case)]).code,
        0
    );
    let f = |name: &str| case.join(name);
    let mut plan = json(&f("plan.json"));
    let im = &mut plan["implants"][0];
    let p = |v: &Value| [0, 1, 2].map(|k| v[k].as_f64().expect("coordinate"));
    let (e, a) = (p(&im["entry_mm"]), p(&im["apex_mm"]));
    let d = [a[0] - e[0], a[1] - e[1], a[2] - e[2]];
    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    // Tilt the axis by 40° about an axis across it, keeping its length.
    let across = {
        let c = [d[1], -d[0], 0.0];
        let n = (c[0] * c[0] + c[1] * c[1]).sqrt();
        [c[0] / n, c[1] / n, 0.0]
    };
    let (sn, cs) = 40f64.to_radians().sin_cos();
    let u = [d[0] / len, d[1] / len, d[2] / len];
    let cross = [
        across[1] * u[2] - across[2] * u[1],
        across[2] * u[0] - across[0] * u[2],
        across[0] * u[1] - across[1] * u[0],
    ];
    let tilted: Vec<f64> = (0..3)
        .map(|k| e[k] + len * (u[k] * cs + cross[k] * sn))
        .collect();
    im["apex_mm"] = serde_json::json!(tilted);
    let bad = dir.path().join("tilted.json");
    std::fs::write(&bad, plan.to_string()).expect("write");
    let r = arch3d(&[
        "plan",
        "check",
        s(&bad),
        "--scan",
        s(&f("scan.stl")),
        "--ct-surface",
        s(&f("ct.stl")),
        "--landmarks",
        s(&f("landmarks.json")),
    ]);
    assert_eq!(r.code, 3, "{}", r.stderr);
    assert!(
        r.stderr.contains("out of the robot's reach") && r.stderr.contains("tilted.json"),
        "{}",
        r.stderr
    );
    let report = dir.path().join("guide.json");
    let r = arch3d(&[
        "guide",
        "--plan",
        s(&bad),
        "--scan",
        s(&f("scan.stl")),
        "--ct-surface",
        s(&f("ct.stl")),
        "--robot",
        "sim",
        "--report",
        s(&report),
    ]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(
        r.stderr.contains("plan refused") && r.stderr.contains("misses the entry by"),
        "{}",
        r.stderr
    );
    assert!(!report.exists());
    let r = arch3d(&[
        "guide",
        "--trials",
        "2",
        "--robot",
        "serial:/dev/null",
        "--report",
        s(&report),
    ]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    let r = arch3d(&[
        "guide",
        "--plan",
        s(&f("plan.json")),
        "--report",
        s(&report),
    ]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("--scan and --ct-surface"), "{}", r.stderr);
}
