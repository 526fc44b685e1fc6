//! `odah select` on the walking fixture: the trial passes the method's limits,
//! fails a tightened per-marker limit with that marker and its frames named,
//! and a bad limits file is a clear error.

mod common;

use odah::commands::select;
use odah::metrics::{MarkerLimit, SelectionCriteria};

#[test]
fn selection_table_and_decisions() {
    let Some(dir) = common::rajagopal() else { return };
    let out = std::env::temp_dir().join(format!("odah-select-{}", std::process::id()));
    let model = dir.join("opensim-4.6/subject_scaled_walk.osim");
    let setup = dir.join("IK/ik_setup_walk.xml");
    let trc = vec![dir.join("ExpData/motion_capture_walk.trc")];
    let sel = select::run(&model, Some(&setup), &trc, &out, SelectionCriteria::default()).unwrap();
    assert_eq!(sel.kept(), 1);
    assert!((sel.trials[0].decision.total_rmse - 9.2945e-3).abs() < 1e-5);
    assert!(out.join("selection.tsv").exists() && out.join("selection.json").exists());
    // A 5 mm limit on the knee markers rejects the trial and names them.
    let tight = SelectionCriteria {
        limits: vec![MarkerLimit {
            pattern: "Knee".into(),
            limit: 0.005,
        }],
        ..Default::default()
    };
    let sel = select::run(&model, Some(&setup), &trc, &out, tight).unwrap();
    let d = &sel.trials[0].decision;
    assert!(!d.passed);
    let names: Vec<&str> = d.violations.iter().map(|v| v.marker.as_str()).collect();
    assert!(
        names.iter().all(|n| n.contains("Knee")) && !names.is_empty(),
        "{names:?}"
    );
    assert!(d.violations.iter().all(|v| !v.frames.is_empty() && v.rmse > 0.005));
    let table = sel.table();
    assert!(
        table.contains("no [1]") && table.contains("Knee") && table.contains("frames"),
        "{table}"
    );
    // Bad limits.
    let bad = out.join("bad.json");
    std::fs::write(&bad, r#"{"total_limit": -1}"#).unwrap();
    assert!(select::read_criteria(&bad)
        .unwrap_err()
        .to_string()
        .contains("bad.json"));
    std::fs::write(&bad, r#"{"limts": []}"#).unwrap();
    assert!(select::read_criteria(&bad).unwrap_err().to_string().contains("limts"));
    let _ = std::fs::remove_dir_all(&out);
}
