//! `model_info` and `fk` command logic on the fixtures.

mod common;

use odah::formats::{mot, osim, trc};
use odah::kinematics::forward;
use std::path::Path;

#[test]
fn model_info_lists_everything() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/all_joints.osim");
    let s = forward::model_info(&path).unwrap();
    for want in [
        "bodies: 10",
        "joints: 10",
        "FreeJoint",
        "BallJoint",
        "GimbalJoint",
        "UniversalJoint",
        "SliderJoint",
        "PinJoint",
        "WeldJoint",
        "CustomJoint",
        "coordinates: 22",
        "locked",
        "constraints: 2",
        "c4 = 0.7 * SimmSpline(c3)",
        "markers: 11",
        "skipped",
    ] {
        assert!(s.contains(want), "missing '{want}' in:\n{s}");
    }
    let Some(dir) = common::rajagopal() else {
        return;
    };
    let s = forward::model_info(&dir.join("generic_unscaled.osim")).unwrap();
    assert!(s.contains("Millard2012EquilibriumMuscle x80"), "{s}");
    assert!(s.contains("knee_angle_r_beta    coupled"), "{s}");
    assert!(s.contains("walker_knee_r        CustomJoint     parent femur_r"), "{s}");
}

#[test]
fn fk_command_writes_markers_and_joint_centres() {
    let Some(dir) = common::rajagopal() else {
        return;
    };
    let tmp = common::Scratch::new("fkcli");
    let (out, jout) = (tmp.join("markers.trc"), tmp.join("joints.trc"));
    let d = dir.join("opensim-4.6");
    forward::fk(
        &d.join("subject_scaled_walk.osim"),
        &d.join("ik_walk_acc1e-08.mot"),
        &out,
        Some(&jout),
    )
    .unwrap();
    let t = trc::read_trc(&out).unwrap();
    let j = trc::read_trc(&jout).unwrap();
    assert_eq!((t.num_frames(), t.units.as_str()), (238, "m"));
    assert_eq!(j.markers.len(), 22);
    assert!((t.data_rate - 100.0).abs() < 1e-9);
    // Markers agree with OpenSim's own marker locations.
    let locs = mot::read_mot(&d.join("ik_walk_acc1e-08_ik_model_marker_locations.sto")).unwrap();
    // Every marker of every frame, as `odah fk` wrote them to the .trc.
    let mut max_err: f64 = 0.0;
    let mut compared = 0;
    for (m, name) in t.markers.iter().enumerate() {
        let Some(c) = locs.column(&format!("{name}_tx")) else {
            continue;
        };
        for f in 0..t.num_frames() {
            let p = t.position(f, m);
            for (k, v) in p.iter().enumerate() {
                max_err = max_err.max((v - locs.row(f)[c + k]).abs());
            }
            compared += 1;
        }
    }
    assert!(compared >= 238 * 30, "only {compared} marker samples compared");
    assert!(
        max_err <= 1e-6,
        "odah fk vs OpenSim's model marker locations: {max_err:e} m"
    );
    println!("odah fk: {compared} marker samples, max error {max_err:e} m");
    // Bad input: a motion without matching columns is a clear error.
    let bad = tmp.join("bad.mot");
    std::fs::write(&bad, "x\nendheader\ntime\tfoo\n0\t1\n").unwrap();
    let e = forward::fk(&d.join("subject_scaled_walk.osim"), &bad, &tmp.join("o.trc"), None).unwrap_err();
    assert!(e.to_string().contains("no column"), "{e}");
    assert!(!tmp.join("o.trc").exists());
    let _ = osim::read_osim(&d.join("subject_scaled_walk.osim")).unwrap();
}

/// A motion value that is not a number, an unknown angle unit and time going
/// backwards are errors naming the file, the row and the column; none leaves
/// an output behind.
#[test]
fn fk_refuses_non_finite_values_unknown_units_and_backward_time() {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/all_joints.osim");
    let m = osim::read_osim(&model).unwrap();
    let c = &m.coordinates[0].name;
    let tmp = common::Scratch::new("fkcli-bad");
    let out = tmp.join("o.trc");
    let n = std::cell::Cell::new(0);
    let motion = |header: &str, rows: &str| {
        n.set(n.get() + 1);
        let p = tmp.join(format!("m{}.mot", n.get()));
        std::fs::write(&p, format!("x\n{header}endheader\ntime\t{c}\n{rows}")).unwrap();
        p
    };
    let good = motion("inDegrees=yes\n", "0\t1\n0.01\t2\n");
    forward::fk(&model, &good, &out, None).unwrap();
    std::fs::remove_file(&out).unwrap();
    let cases = [
        (
            motion("", "0\t1\n0.01\tNaN\n"),
            format!("data row 2 (time 0.01): '{c}' is NaN"),
        ),
        (motion("", "0\tinf\n"), format!("data row 1 (time 0): '{c}' is inf")),
        (
            motion("inDegrees=maybe\n", "0\t1\n"),
            "inDegrees=maybe: expected yes or no".to_string(),
        ),
        (
            motion("", "0\t1\n0.02\t1\n0.01\t1\n"),
            "data row 3: time 0.01 does not follow 0.02".to_string(),
        ),
    ];
    for (p, want) in cases {
        let e = forward::fk(&model, &p, &out, None).unwrap_err().to_string();
        assert!(e.contains(&*p.to_string_lossy()) && e.contains(&want), "{e}");
        assert!(!out.exists());
    }
}
