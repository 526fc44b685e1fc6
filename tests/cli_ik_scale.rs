//! `odah scale` and `odah ik` end to end through the binary: the whole
//! pipeline from the generic model, and bad input as a clean failure.

mod common;

use std::process::Command;

fn odah(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_odah")).args(args).output().unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr),
    )
}

#[test]
fn generic_model_to_joint_angles() {
    let Some(d) = common::rajagopal() else { return };
    let tmp = common::Scratch::new("cli-ik");
    let p = |n: &str| tmp.join(n).to_str().unwrap().to_string();
    let s = |n: &str| d.join(n).to_str().unwrap().to_string();
    let (ok, out) = odah(&[
        "scale",
        "--setup",
        &s("Scale/scale_setup_walk_scaleOnly.xml"),
        "--out",
        &p("s1.osim"),
        "--scale-file",
        &p("sf.xml"),
        "--static-pose",
        &p("static1.mot"),
    ]);
    assert!(ok, "{out}");
    assert!(out.contains("pelvis: 1.24463 1.00167 1.19736"), "{out}");
    let (ok, out) = odah(&[
        "scale",
        "--setup",
        &s("Scale/scale_setup_walk.xml"),
        "--model",
        &p("s1.osim"),
        "--out",
        &p("s2.osim"),
        "--static-pose",
        &p("static2.mot"),
    ]);
    assert!(ok, "{out}");
    let (ok, out) = odah(&[
        "ik",
        "--setup",
        &s("IK/ik_setup_walk.xml"),
        "--model",
        &p("s2.osim"),
        "--out",
        &p("results/new/walk.mot"),
        "--errors",
        &p("walk_errors.sto"),
        "--report",
        &p("walk.json"),
    ]);
    assert!(ok, "{out}");
    println!("{out}");
    let st = odah::formats::mot::read_mot(&tmp.join("results/new/walk.mot")).unwrap();
    assert_eq!(st.num_rows(), 238);
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(tmp.join("walk.json")).unwrap()).unwrap();
    // odah's own scaled model fits the trial at least as well as OpenSim's
    // (9.29 mm total RMSE), because its static pose is converged.
    assert!(r["total_rmse"].as_f64().unwrap() < 0.0095, "{r}");
}

#[test]
fn bad_input_fails_cleanly() {
    let (ok, out) = odah(&["ik", "--setup", "/nonexistent/ik.xml"]);
    assert!(
        !ok && out.contains("/nonexistent/ik.xml") && !out.contains("panicked"),
        "{out}"
    );
    let (ok, out) = odah(&["scale", "--setup", "/nonexistent/s.xml"]);
    assert!(
        !ok && out.contains("/nonexistent/s.xml") && !out.contains("panicked"),
        "{out}"
    );
    let (ok, out) = odah(&["ik"]);
    assert!(!ok && out.contains("model") && !out.contains("panicked"), "{out}");
}
