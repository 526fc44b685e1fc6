//! Every OpenSim function type evaluated by odah against OpenSim 4.6's own
//! `calcValue` / `calcDerivative`, inside and outside the data range
//! (tests/data/opensim_functions.json, written by tools/opensim_fk_reference.py).

use odah::formats::osim;
use odah::skeleton::model::JointKind;

#[test]
fn functions_match_opensim() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let model = osim::read_osim(&dir.join("all_joints.osim")).unwrap();
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("opensim_functions.json")).unwrap()).unwrap();
    let mut worst: std::collections::BTreeMap<String, (f64, f64)> = Default::default();
    for f in r.as_array().unwrap() {
        let label = f["label"].as_str().unwrap();
        let func = if let Some(name) = label.strip_prefix("coupler/") {
            &model.couplers.iter().find(|c| c.name == name).unwrap().function
        } else {
            let (j, k) = label.split_once('/').unwrap();
            let joint = model.joints.iter().find(|x| x.name == j).unwrap();
            let JointKind::Custom(axes) = &joint.kind else {
                panic!("{j} is not custom")
            };
            &axes[k.parse::<usize>().unwrap()].function
        };
        let xs = f["x"].as_array().unwrap();
        let vs = f["value"].as_array().unwrap();
        let ds = f["derivative"].as_array().unwrap();
        let ty = f["type"].as_str().unwrap().to_string();
        let e = worst.entry(format!("{ty} ({label})")).or_default();
        for i in 0..xs.len() {
            let x = xs[i].as_f64().unwrap();
            let (v, d) = func.value_and_derivative(x);
            let (ov, od) = (vs[i].as_f64().unwrap(), ds[i].as_f64().unwrap());
            e.0 = e.0.max((v - ov).abs());
            e.1 = e.1.max((d - od).abs());
        }
    }
    let mut bad = Vec::new();
    for (k, (ev, ed)) in &worst {
        println!("{k}: max |value diff| {ev:.3e}, max |derivative diff| {ed:.3e}");
        // The GCV spline is solved in a different basis than GCVSPL's, so it
        // agrees to rounding of that solve (~1e-12), not to the last bit.
        let tol = if k.starts_with("GCVSpline") { 1e-10 } else { 1e-13 };
        if *ev > tol || *ed > tol {
            bad.push(k.clone());
        }
    }
    assert!(bad.is_empty(), "functions differing from OpenSim: {bad:?}");
}
