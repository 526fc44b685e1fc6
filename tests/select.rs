//! `odah select` on the walking fixture: the trial passes the method's limits,
//! fails a tightened per-marker limit with that marker and its frames named,
//! and a bad limits file is a clear error.

mod common;

use odah::kinematics::metrics::{MarkerLimit, SelectionCriteria};
use odah::kinematics::select;

#[test]
fn selection_table_and_decisions() {
    let Some(dir) = common::rajagopal() else { return };
    let out = std::env::temp_dir().join(format!("odah-select-{}", std::process::id()));
    let model = dir.join("opensim-4.6/subject_scaled_walk.osim");
    let setup = dir.join("IK/ik_setup_walk.xml");
    let trc = vec![dir.join("ExpData/motion_capture_walk.trc")];
    let sel = select::run(&model, Some(&setup), &trc, &out, SelectionCriteria::default(), None).unwrap();
    assert_eq!(sel.kept(), 1);
    assert!((sel.trials[0].decision.total_rmse - 9.2945e-3).abs() < 1e-5);
    assert_eq!(sel.trials[0].device, None, "solved on the f64 CPU path");
    assert!(out.join("selection.tsv").exists() && out.join("selection.json").exists());
    // A 5 mm limit on the knee markers rejects the trial and names them.
    let tight = SelectionCriteria {
        limits: vec![MarkerLimit {
            pattern: "Knee".into(),
            limit: 0.005,
        }],
        ..Default::default()
    };
    let sel = select::run(&model, Some(&setup), &trc, &out, tight, None).unwrap();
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
    // The same table as Markdown, CSV and JSON reports, rows for rows.
    for ext in ["md", "csv", "json"] {
        sel.write_report(&out.join(format!("report.{ext}"))).unwrap();
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let tsv_rows = table.lines().take_while(|l| !l.starts_with("kept ")).count();
    assert_eq!(md.lines().filter(|l| l.starts_with("| ")).count(), tsv_rows, "{md}");
    assert!(md.contains("no [1]") && md.contains("[1] "), "{md}");
    let csv = std::fs::read_to_string(out.join("report.csv")).unwrap();
    // The limits row's label holds a comma, so it is quoted.
    assert!(csv.contains("\"(limit, cm)\","), "{csv}");
    let widths: Vec<usize> = csv
        .replace("\"(limit, cm)\"", "limit")
        .lines()
        .map(|l| l.split(',').count())
        .collect();
    assert_eq!(widths.len(), tsv_rows);
    assert!(widths.iter().all(|&w| w == widths[0]), "{csv}");
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(json["trials"][0]["decision"]["passed"], false);
    assert!(sel
        .write_report(&out.join("report.txt"))
        .unwrap_err()
        .to_string()
        .contains(".md, .csv or .json"));
    // Bad limits.
    let bad = out.join("bad.json");
    std::fs::write(&bad, r#"{"total_limit": -1}"#).unwrap();
    assert!(select::read_criteria(&bad)
        .unwrap_err()
        .to_string()
        .contains("bad.json"));
    std::fs::write(&bad, r#"{"limts": []}"#).unwrap();
    assert!(select::read_criteria(&bad).unwrap_err().to_string().contains("limts"));
    // A bad second trial leaves no folder and none of the first trial's
    // files; two trials of one name are refused before any IK.
    let fresh = out.join("fresh");
    let broken = out.join("broken.trc");
    std::fs::write(&broken, "PathFileType\t4\n").unwrap();
    let two = vec![trc[0].clone(), broken];
    let e = select::run(&model, Some(&setup), &two, &fresh, SelectionCriteria::default(), None).unwrap_err();
    assert!(e.to_string().contains("broken.trc"), "{e}");
    assert!(!fresh.exists(), "a failed selection left {}", fresh.display());
    let twice = vec![trc[0].clone(), trc[0].clone()];
    let e = select::run(&model, Some(&setup), &twice, &fresh, SelectionCriteria::default(), None).unwrap_err();
    assert!(e.to_string().contains("both trial 'motion_capture_walk'"), "{e}");
    let _ = std::fs::remove_dir_all(&out);
}

/// Whatever the study's setup asks for (a results folder elsewhere, marker
/// locations), a selection writes its trials' motions and errors, and only
/// those, into its own folder; a failed run leaves an existing folder as it
/// was, even an empty one. With a device, each row names it.
#[test]
fn selection_writes_only_inside_its_folder() {
    let Some(dir) = common::rajagopal() else { return };
    let root = std::env::temp_dir().join(format!("odah-select-inside-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let elsewhere = root.join("elsewhere");
    let setup_text = std::fs::read_to_string(dir.join("IK/ik_setup_walk.xml"))
        .unwrap()
        .replace(
            "./results_walk</results_directory>",
            &format!("{}</results_directory>", elsewhere.display()),
        )
        .replace(
            "./results_walk/ik_output_walk.mot",
            &elsewhere.join("walk.mot").display().to_string(),
        )
        .replace("<report_marker_locations>false", "<report_marker_locations>true");
    assert!(setup_text.contains("<report_marker_locations>true"));
    let setup = root.join("ik_setup.xml");
    std::fs::write(&setup, setup_text).unwrap();
    let model = dir.join("opensim-4.6/subject_scaled_walk.osim");
    let trc = vec![dir.join("ExpData/motion_capture_walk.trc")];
    let out = root.join("sel");
    let gpu = odah::gpu::ContextOptions::default();
    let sel = select::run(
        &model,
        Some(&setup),
        &trc,
        &out,
        SelectionCriteria::default(),
        Some(&gpu),
    )
    .unwrap();
    let mut files: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(
        files,
        [
            "motion_capture_walk.mot",
            "motion_capture_walk_ik_marker_errors.sto",
            "selection.json",
            "selection.tsv"
        ]
    );
    assert!(!elsewhere.exists(), "the setup's results folder was written");
    let device = sel.trials[0].device.as_deref().expect("the device is named");
    assert!(!device.is_empty());
    let json = std::fs::read_to_string(out.join("selection.json")).unwrap();
    assert!(json.contains(&format!("\"device\": \"{device}\"")), "{json}");
    // An existing empty folder survives a run that fails.
    let empty = root.join("empty");
    std::fs::create_dir(&empty).unwrap();
    let broken = root.join("broken.trc");
    std::fs::write(&broken, "PathFileType\t4\n").unwrap();
    assert!(select::run(
        &model,
        Some(&setup),
        &[broken],
        &empty,
        SelectionCriteria::default(),
        None
    )
    .is_err());
    assert!(empty.is_dir(), "a failed run removed the folder it was given");
    let _ = std::fs::remove_dir_all(&root);
}
