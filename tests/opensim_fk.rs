//! FK against OpenSim 4.6 itself: its IK output reproduced through our FK, and
//! random configurations evaluated by OpenSim (tools/opensim_fk_reference.py).

mod common;

use odah::formats::{mot, osim};
use odah::kinematics::forward;
use odah::skeleton::KinematicProgram;

#[test]
fn ik_output_reproduces_opensim_model_marker_locations() {
    let Some(dir) = common::rajagopal() else {
        return;
    };
    let model = osim::read_osim(&dir.join("opensim-4.6/subject_scaled_walk.osim")).unwrap();
    let prog = KinematicProgram::new(&model).unwrap();
    let motion = mot::read_mot(&dir.join("opensim-4.6/ik_walk_acc1e-08.mot")).unwrap();
    let locs = mot::read_mot(&dir.join("opensim-4.6/ik_walk_acc1e-08_ik_model_marker_locations.sto")).unwrap();
    let (times, qs) = forward::motion_to_coordinates(&model, &motion).unwrap();
    assert_eq!(times.len(), locs.num_rows());
    let mut max_err = 0.0f64;
    let mut compared = 0usize;
    for (r, q) in qs.iter().enumerate() {
        let pose = prog.pose(q).unwrap();
        let row = locs.row(r);
        for (mi, mk) in model.markers.iter().enumerate() {
            let Some(cx) = locs.column(&format!("{}_tx", mk.name)) else {
                continue;
            };
            for k in 0..3 {
                let e = (pose.markers[mi][k] - row[cx + k]).abs();
                max_err = max_err.max(e);
            }
            compared += 1;
        }
    }
    println!(
        "IK output: {} frames, {compared} marker samples, max |FK - OpenSim| = {max_err:.3e} m",
        qs.len()
    );
    assert!(compared > 1000);
    assert!(max_err <= 1e-6, "max error {max_err:e} m");
}

/// Compares FK with one reference file written by tools/opensim_fk_reference.py;
/// returns (configurations, max marker error, max body-origin error, max joint-centre error).
fn compare_with_reference(model_path: &std::path::Path, reference: &str) -> (usize, f64, f64, f64) {
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data")
            .join(reference),
    )
    .unwrap();
    let r: serde_json::Value = serde_json::from_str(&text).unwrap();
    let model = osim::read_osim(model_path).unwrap();
    let prog = KinematicProgram::new(&model).unwrap();
    let names = |k: &str| -> Vec<String> {
        r[k].as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string())
            .collect()
    };
    let coord_idx: Vec<usize> = names("coordinates")
        .iter()
        .map(|n| model.coordinate_index(n).unwrap_or_else(|| panic!("coordinate {n}")))
        .collect();
    assert_eq!(coord_idx.len(), model.coordinates.len());
    let body_idx: Vec<usize> = names("bodies").iter().map(|n| model.body_index(n).unwrap()).collect();
    let marker_idx: Vec<usize> = names("markers")
        .iter()
        .map(|n| model.markers.iter().position(|m| &m.name == n).unwrap())
        .collect();
    let joint_idx: Vec<usize> = names("joints")
        .iter()
        .map(|n| model.joints.iter().position(|j| &j.name == n).unwrap())
        .collect();
    assert_eq!(marker_idx.len(), model.markers.len());
    let v3 = |v: &serde_json::Value| -> [f64; 3] {
        let a = v.as_array().unwrap();
        [a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap()]
    };
    let dist =
        |a: [f64; 3], b: [f64; 3]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
    let (mut em, mut eb, mut ej) = (0.0f64, 0.0f64, 0.0f64);
    let configs = r["configs"].as_array().unwrap();
    for cfg in configs {
        let mut q = vec![0.0; model.coordinates.len()];
        for (k, v) in cfg["q"].as_array().unwrap().iter().enumerate() {
            q[coord_idx[k]] = v.as_f64().unwrap();
        }
        let pose = prog.pose(&q).unwrap();
        // Our couplers must reproduce the dependent values OpenSim computed.
        for (a, b) in pose.q.iter().zip(&q) {
            assert!((a - b).abs() <= 1e-12, "coupled coordinate {a} vs OpenSim {b}");
        }
        for (k, p) in cfg["bodies"].as_array().unwrap().iter().enumerate() {
            eb = eb.max(dist(pose.bodies[body_idx[k]].p, v3(p)));
        }
        for (k, p) in cfg["markers"].as_array().unwrap().iter().enumerate() {
            em = em.max(dist(pose.markers[marker_idx[k]], v3(p)));
        }
        if let Some(js) = cfg.get("joints").and_then(|j| j.as_array()) {
            for (k, p) in js.iter().enumerate() {
                ej = ej.max(dist(pose.joint_centres[joint_idx[k]], v3(p)));
            }
        }
    }
    println!("{reference}: {} configurations, max marker error {em:.3e} m, max body-origin error {eb:.3e} m, max joint-centre error {ej:.3e} m", configs.len());
    (configs.len(), em, eb, ej)
}

#[test]
fn random_configurations_match_opensim_all_joint_types() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/all_joints.osim");
    let (n, em, eb, ej) = compare_with_reference(&path, "opensim_fk_all_joints.json");
    assert!(n >= 100);
    assert!(em <= 1e-9 && eb <= 1e-9 && ej <= 1e-9, "{em:e} {eb:e} {ej:e}");
}

#[test]
fn random_configurations_match_opensim_rajagopal_generic() {
    let Some(dir) = common::rajagopal() else {
        return;
    };
    let (n, em, eb, _) =
        compare_with_reference(&dir.join("generic_unscaled.osim"), "opensim_fk_rajagopal_generic.json");
    assert!(n >= 100);
    assert!(em <= 1e-9 && eb <= 1e-9, "{em:e} {eb:e}");
}

#[test]
fn random_configurations_match_opensim_rajagopal_scaled() {
    let Some(dir) = common::rajagopal() else {
        return;
    };
    let (n, em, eb, _) = compare_with_reference(
        &dir.join("opensim-4.6/subject_scaled_walk.osim"),
        "opensim_fk_rajagopal_scaled.json",
    );
    assert!(n >= 100);
    assert!(em <= 1e-9 && eb <= 1e-9, "{em:e} {eb:e}");
}

#[test]
fn random_configurations_match_opensim_v3_layout() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/v3_model.osim");
    let (n, em, eb, ej) = compare_with_reference(&path, "opensim_fk_v3_model.json");
    assert!(n >= 100);
    assert!(em <= 1e-9 && eb <= 1e-9 && ej <= 1e-9, "{em:e} {eb:e} {ej:e}");
}

#[test]
fn random_configurations_match_opensim_pose2sim_model() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/pose2sim/Model_Pose2Sim_simple.osim");
    let (n, em, eb, ej) = compare_with_reference(&path, "opensim_fk_pose2sim_simple.json");
    assert!(n >= 100);
    assert!(em <= 1e-9 && eb <= 1e-9 && ej <= 1e-9, "{em:e} {eb:e} {ej:e}");
}
