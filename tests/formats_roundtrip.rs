//! read → write → read is lossless for .trc, .mot/.sto and .osim, on the real
//! fixtures and on odah's own all-joint-types model.

mod common;

use odah::formats::{mot, osim, trc};
use std::path::{Path, PathBuf};

#[test]
fn trc_round_trip_is_lossless() {
    let scratch = common::Scratch::new("rt-trc");
    let Some(dir) = common::rajagopal() else {
        return;
    };
    for f in ["motion_capture_walk.trc", "static_walk_1.trc", "static_walk_2.trc"] {
        let a = trc::read_trc(&dir.join("ExpData").join(f)).unwrap();
        assert!(a.num_frames() > 0 && !a.markers.is_empty());
        let out = scratch.join(f);
        trc::write_trc(&a, &out).unwrap();
        let b = trc::read_trc(&out).unwrap();
        assert_eq!(a, b, "{f}");
    }
    let w = trc::read_trc(&dir.join("ExpData/motion_capture_walk.trc")).unwrap();
    assert_eq!((w.num_frames(), w.markers.len(), w.units.as_str()), (238, 41, "mm"));
    assert_eq!(w.markers[0], "R.Shoulder");
    assert_eq!(w.position(0, 0), [-652.630, 1529.542, -94.520]);
}

#[test]
fn trc_with_missing_markers_round_trips() {
    let scratch = common::Scratch::new("rt-missing");
    let mut t = trc::Trc::new(vec!["A".into(), "B".into()], 60.0, "m", "x.trc");
    t.push_frame(0.0, &[[1.0, 2.0, 3.0], [f64::NAN; 3]]).unwrap();
    t.push_frame(1.0 / 60.0, &[[0.1, f64::NAN, 0.3], [4.0, 5.0, 6.0]])
        .unwrap();
    let out = scratch.join("missing.trc");
    trc::write_trc(&t, &out).unwrap();
    let back = trc::read_trc(&out).unwrap();
    assert_eq!(t, back);
    assert!(back.position(0, 1)[0].is_nan() && back.position(1, 0)[1].is_nan());
}

#[test]
fn mot_and_sto_round_trip_is_lossless() {
    let scratch = common::Scratch::new("rt-mot");
    let Some(dir) = common::rajagopal() else {
        return;
    };
    let d = dir.join("opensim-4.6");
    let mut n = 0;
    for e in std::fs::read_dir(&d).unwrap() {
        let p = e.unwrap().path();
        let ext = p.extension().and_then(|s| s.to_str()).unwrap_or("");
        if ext != "mot" && ext != "sto" {
            continue;
        }
        let a = mot::read_mot(&p).unwrap();
        let out = scratch.join(p.file_name().unwrap().to_str().unwrap());
        mot::write_mot(&a, &out).unwrap();
        let b = mot::read_mot(&out).unwrap();
        assert_eq!(a, b, "{}", p.display());
        n += 1;
    }
    assert!(n >= 5);
    let ik = mot::read_mot(&d.join("ik_walk_acc1e-08.mot")).unwrap();
    assert_eq!((ik.num_rows(), ik.labels.len()), (238, 40));
    assert_eq!(ik.in_degrees(), Some(true));
    assert_eq!(ik.version(), Some(1));
}

fn osim_round_trip(path: &Path) {
    let name = path.file_stem().unwrap().to_str().unwrap();
    let scratch = common::Scratch::new(&format!("rt-osim-{name}"));
    let a = osim::read_osim(path).unwrap();
    let out = scratch.join(format!("rt-{}", path.file_name().unwrap().to_str().unwrap()));
    osim::write_osim(&a, &out).unwrap();
    let b = osim::read_osim(&out).unwrap();
    assert_eq!(a.name, b.name);
    assert_eq!(a.gravity, b.gravity);
    assert_eq!(a.bodies, b.bodies);
    assert_eq!(a.joints, b.joints);
    assert_eq!(a.coordinates, b.coordinates);
    assert_eq!(a.couplers, b.couplers);
    assert_eq!(a.markers, b.markers);
    assert_eq!(b.document_version, 40000);
}

#[test]
fn osim_round_trip_gives_an_equal_model() {
    osim_round_trip(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/all_joints.osim"));
    let Some(dir) = common::rajagopal() else {
        return;
    };
    osim_round_trip(&dir.join("generic_unscaled.osim"));
    osim_round_trip(&dir.join("opensim-4.6/subject_scaled_walk.osim"));
}

#[test]
fn rajagopal_model_contents() {
    let Some(dir) = common::rajagopal() else {
        return;
    };
    let m = osim::read_osim(&dir.join("generic_unscaled.osim")).unwrap();
    assert_eq!(m.bodies.len(), 23); // 22 + ground
    assert_eq!(m.coordinates.len(), 39);
    assert_eq!(m.couplers.len(), 2);
    let kinds: Vec<&str> = m.joints.iter().map(|j| j.kind.type_name()).collect();
    assert_eq!(kinds.iter().filter(|k| **k == "CustomJoint").count(), 10);
    assert_eq!(kinds.iter().filter(|k| **k == "PinJoint").count(), 10);
    assert_eq!(kinds.iter().filter(|k| **k == "UniversalJoint").count(), 2);
    let locked: Vec<&str> = m
        .coordinates
        .iter()
        .filter(|c| c.locked)
        .map(|c| c.name.as_str())
        .collect();
    assert_eq!(locked.len(), 8, "{locked:?}");
    assert!(m.skipped.iter().any(|s| s.kind == "Millard2012EquilibriumMuscle"));
    let beta = &m.coordinates[m.coordinate_index("knee_angle_r_beta").unwrap()];
    assert_eq!(beta.motion_type, odah::skeleton::model::MotionType::Coupled);
}

/// With ODAH_WRITE_MODELS_TO=DIR, writes every test model through odah's .osim
/// writer into DIR, for `tools/opensim_fk_reference.py --check-written DIR`
/// (OpenSim 4.6 loads them and reproduces the reference FK).
#[test]
fn write_models_for_opensim_check() {
    let Some(dir) = std::env::var_os("ODAH_WRITE_MODELS_TO") else {
        return;
    };
    let dir = PathBuf::from(dir);
    std::fs::create_dir_all(&dir).unwrap();
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let mut todo = vec![
        ("all_joints", data.join("all_joints.osim")),
        ("v3_model", data.join("v3_model.osim")),
        ("pose2sim_simple", data.join("pose2sim/Model_Pose2Sim_simple.osim")),
    ];
    let t = trc::read_trc(&data.join("opensim_written.trc")).unwrap();
    trc::write_trc(&t, &dir.join("table.trc")).unwrap();
    let s = mot::read_mot(&data.join("opensim_written.sto")).unwrap();
    mot::write_mot(&s, &dir.join("table.sto")).unwrap();
    if let Some(r) = common::rajagopal() {
        let ik = mot::read_mot(&r.join("opensim-4.6/ik_walk_acc1e-08.mot")).unwrap();
        mot::write_mot(&ik, &dir.join("ik.mot")).unwrap();
        todo.push(("rajagopal_generic", r.join("generic_unscaled.osim")));
        todo.push(("rajagopal_scaled", r.join("opensim-4.6/subject_scaled_walk.osim")));
    }
    for (name, p) in todo {
        let m = osim::read_osim(&p).unwrap();
        osim::write_osim(&m, &dir.join(format!("{name}.osim"))).unwrap();
    }
}

#[test]
fn reads_what_opensim_4_6_writes() {
    let scratch = common::Scratch::new("rt-opensim");
    // Written by OpenSim 4.6's STOFileAdapter / TRCFileAdapter (tools: see README in tests/data).
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let s = mot::read_mot(&data.join("opensim_written.sto")).unwrap();
    assert_eq!(s.labels, ["time", "a", "b_tx", "c"]);
    assert_eq!(s.version(), Some(3));
    assert_eq!(s.row(2)[2], 2.0 * std::f64::consts::PI);
    assert_eq!(s.row(0)[3].to_bits(), (-0.0f64).to_bits());
    let t = trc::read_trc(&data.join("opensim_written.trc")).unwrap();
    assert_eq!(t.markers, ["M1", "M2"]);
    assert_eq!(t.position(2, 1), [4.0, 5.5, 6.25]);
    assert!(t.position(1, 1).iter().all(|v| v.is_nan()));
    assert_eq!(t.orig_data_start_frame, 0);
    // Our writer reproduces OpenSim's text for the same table, line for line
    // (OpenSim adds a trailing tab to TRC rows, which carries no data).
    let out = scratch.join("again.sto");
    mot::write_mot(&s, &out).unwrap();
    assert_eq!(
        std::fs::read_to_string(&out).unwrap(),
        std::fs::read_to_string(data.join("opensim_written.sto")).unwrap()
    );
    let out = scratch.join("again.trc");
    trc::write_trc(&t, &out).unwrap();
    let ours = std::fs::read_to_string(&out).unwrap();
    let theirs = std::fs::read_to_string(data.join("opensim_written.trc")).unwrap();
    let norm = |s: &str| {
        s.lines()
            .map(|l| l.trim_end_matches('\t').to_string())
            .collect::<Vec<_>>()
    };
    assert_eq!(norm(&ours), norm(&theirs));
}

/// The camera dictionary for the two-view network unpickles as a dict of
/// float64 arrays (and loads in numpy, where ODAH_PYTHON has it).
#[test]
fn npy_dict_loads_in_numpy() {
    let dir = common::Scratch::new("pickle");
    let path = dir.join("cam.npy");
    let k = vec![1867.0, 0.0, 960.0, 0.0, 1867.0, 540.0, 0.0, 0.0, 1.0];
    let rt: Vec<f64> = (0..12).map(|i| i as f64 * 0.25 - 1.0).collect();
    use odah::formats::npy::{Array, DType};
    let k = Array::new(vec![3, 3], k, DType::F64);
    let rt = Array::new(vec![3, 4], rt, DType::F64);
    odah::formats::pickle::write_npy_dict(&path, &[("front_camera_matrix", &k), ("front_camera_rot_trans", &rt)])
        .unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert!(bytes.starts_with(b"\x93NUMPY\x01\x00"));
    let hl = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    assert_eq!((10 + hl) % 64, 0, "header not aligned to 64 bytes");
    // What np.load(allow_pickle=True) unpickles: a 0-d object array whose
    // one element is the dict of float64 arrays.
    let outer = common::pickle::ndarray(&common::pickle::load(&bytes[10 + hl..]));
    assert_eq!(
        (outer.shape.len(), outer.descr.as_str(), outer.objects.len()),
        (0, "|O8", 1)
    );
    let d = common::pickle::dict_of_arrays(&outer.objects[0]);
    assert_eq!(d[0].0, "front_camera_matrix");
    assert_eq!((d[0].1.shape.clone(), d[0].1.descr.as_str()), (vec![3, 3], "<f8"));
    assert_eq!(d[0].1.data[2], 960.0);
    assert_eq!(
        (d[1].0.as_str(), d[1].1.shape.clone()),
        ("front_camera_rot_trans", vec![3, 4])
    );
    assert_eq!(d[1].1.data[11], 1.75);
    let Some(py) = std::env::var_os("ODAH_PYTHON") else {
        println!("skipped numpy check: set ODAH_PYTHON to a python with numpy");
        return;
    };
    let script = format!(
        "import numpy as np\nd = np.load(r'{}', allow_pickle=True).item()\n\
         print(sorted(d), d['front_camera_matrix'].shape, d['front_camera_rot_trans'].shape, \
         float(d['front_camera_matrix'][0, 2]), float(d['front_camera_rot_trans'][2, 3]))",
        path.display()
    );
    let out = std::process::Command::new(py).arg("-c").arg(script).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(
        text.trim(),
        "['front_camera_matrix', 'front_camera_rot_trans'] (3, 3) (3, 4) 960.0 1.75"
    );
}

/// One trial written in mm, cm and m reads back as the same positions in
/// metres: each unit's factor is applied, not only millimetres'.
#[test]
fn trc_units_mm_cm_m_read_as_the_same_metres() {
    use odah::formats::trc;
    let dir = common::Scratch::new("trc-units");
    let metres = [[0.1234, 1.05, -0.5], [2.0, 0.25, 0.0125]];
    let mut got = Vec::new();
    for (units, per_m) in [("mm", 1000.0), ("cm", 100.0), ("m", 1.0)] {
        let mut t = trc::Trc::new(vec!["A".into(), "B".into()], 100.0, units, "t.trc");
        for f in 0..3 {
            let row: Vec<[f64; 3]> = metres
                .iter()
                .map(|p| p.map(|v| (v + f as f64 * 0.01) * per_m))
                .collect();
            t.push_frame(f as f64 * 0.01, &row).unwrap();
        }
        let path = dir.join(format!("t_{units}.trc"));
        trc::write_trc(&t, &path).unwrap();
        let back = trc::read_trc(&path).unwrap();
        assert_eq!(back.units, units);
        let k = back.to_metres().unwrap();
        got.push(
            (0..3)
                .flat_map(|f| (0..2).map(move |m| (f, m)))
                .map(|(f, m)| back.position(f, m).map(|v| v * k))
                .collect::<Vec<_>>(),
        );
    }
    for (f, p) in got[0].iter().enumerate() {
        for other in &got[1..] {
            for a in 0..3 {
                assert!((p[a] - other[f][a]).abs() < 1e-12, "{p:?} against {:?}", other[f]);
            }
        }
    }
    assert!((got[1][0][0] - 0.1234).abs() < 1e-12);
}
