//! Stage 4 scored by hand: frame matching, locked coordinates, the ±180° wrap,
//! the groups and every table as written, and how predictions pair with truths.

use super::*;

/// A prediction with a NaN angle is an error naming the file, row and
/// coordinate: skipping it left the coordinate looking locked, unscored,
/// with a mean error of 0.
#[test]
fn a_non_finite_prediction_is_an_error() {
    let dir = std::env::temp_dir().join(format!("odah-eval-nan-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mot = |name: &str, v: &str| {
        let p = dir.join(name);
        let text = format!("x\ninDegrees=yes\nendheader\ntime\thip_flexion_r\n0\t10\n0.01\t{v}\n0.02\t12\n");
        std::fs::write(&p, text).unwrap();
        p
    };
    let truth = mot("T01.mot", "11");
    let item = |pred: PathBuf| EvalItem {
        pred,
        truth: truth.clone(),
        setup: None,
        variant: String::new(),
        subject: "P1".into(),
        trial: "T01".into(),
    };
    let ok = evaluate(&[item(mot("ok.mot", "12"))]).unwrap();
    let g = ok.groups();
    assert!(
        g.iter().all(|g| (g.mean_over(0..1) - 1.0 / 3.0).abs() < 1e-9),
        "one frame off by 1° of three"
    );
    let e = evaluate(&[item(mot("nan.mot", "NaN"))]).unwrap_err().to_string();
    assert!(
        e.contains("nan.mot") && e.contains("data row 2: 'hip_flexion_r' is NaN"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// A fresh folder for one test.
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("odah-eval-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A .mot file with the given columns (`time` first) and rows.
fn write_mot_text(path: &Path, degrees: bool, labels: &[&str], rows: &[Vec<f64>]) {
    let mut text = format!(
        "{}\ninDegrees={}\nendheader\n",
        path.display(),
        if degrees { "yes" } else { "no" }
    );
    text += &labels.join("\t");
    text.push('\n');
    for r in rows {
        text += &r.iter().map(|v| v.to_string()).collect::<Vec<_>>().join("\t");
        text.push('\n');
    }
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).unwrap();
    }
    std::fs::write(path, text).unwrap();
}

fn item(pred: &Path, truth: &Path) -> EvalItem {
    EvalItem {
        pred: pred.to_path_buf(),
        truth: truth.to_path_buf(),
        setup: Some(1),
        variant: String::new(),
        subject: "P1".into(),
        trial: "T01_fast_both".into(),
    }
}

fn mae_of(r: &EvalReport, name: &str) -> f64 {
    let k = r
        .coordinates
        .iter()
        .position(|c| c == name)
        .unwrap_or_else(|| panic!("{name} not scored"));
    r.trials[0].per_coordinate[k].mae()
}

/// A prediction frame counts when a truth frame lies within a quarter of the
/// truth's smallest frame interval, inclusive; others are left out. The
/// times are binary fractions, so the boundaries are exact.
#[test]
fn frames_match_within_a_quarter_of_the_smallest_interval() {
    let d = scratch("match");
    let labels = ["time", "hip_flexion_r"];
    // Truth at 1, 1.25, 1.5, 1.75 and 2.5 s: the smallest interval is 0.25 s,
    // the tolerance 0.0625 s (from the differences, not from the times).
    let truth: Vec<Vec<f64>> = [(1.0, 0.0), (1.25, 10.0), (1.5, 20.0), (1.75, 30.0), (2.5, 40.0)]
        .iter()
        .map(|&(t, v)| vec![t, v])
        .collect();
    // 1.0625 → frame 0 (off by 1); 1.3125 → frame 1 (off by 2); 1.375 is
    // 0.125 from both neighbours (left out); 1.4375 → frame 2 (off by 4);
    // 1.8125 → frame 3 (off by 8); 2.0 is 0.25 from 1.75 (left out); 2.5 →
    // the last frame (off by 1); 3.0 is past it (left out).
    let pred: Vec<Vec<f64>> = [
        (1.0625, 1.0),
        (1.3125, 12.0),
        (1.375, 99.0),
        (1.4375, 16.0),
        (1.8125, 38.0),
        (2.0, 99.0),
        (2.5, 41.0),
        (3.0, 99.0),
    ]
    .iter()
    .map(|&(t, v)| vec![t, v])
    .collect();
    let (p, t) = (d.join("pred.mot"), d.join("truth.mot"));
    write_mot_text(&t, true, &labels, &truth);
    write_mot_text(&p, true, &labels, &pred);
    let r = evaluate(&[item(&p, &t)]).unwrap();
    assert_eq!(r.trials[0].frames, 5);
    let a = &r.trials[0].per_coordinate[0];
    assert_eq!(a.frames, 5);
    assert_eq!(a.sum_deg, 16.0);
    assert_eq!(a.mae(), 3.2);
    // The prediction's rows in any order match the same frames.
    let mut shuffled = pred.clone();
    shuffled.reverse();
    shuffled.swap(0, 3);
    write_mot_text(&p, true, &labels, &shuffled);
    let r = evaluate(&[item(&p, &t)]).unwrap();
    assert_eq!((r.trials[0].frames, r.trials[0].per_coordinate[0].sum_deg), (5, 16.0));

    // A truth of one frame has no interval: only (nearly) the same time counts.
    write_mot_text(&t, true, &labels, &[vec![0.5, 10.0]]);
    write_mot_text(&p, true, &labels, &[vec![0.5000005, 12.0], vec![0.6, 99.0]]);
    let r = evaluate(&[item(&p, &t)]).unwrap();
    assert_eq!(r.trials[0].frames, 1);
    assert_eq!(r.trials[0].per_coordinate[0].sum_deg, 2.0);
    write_mot_text(&p, true, &labels, &[vec![0.6, 12.0]]);
    let e = evaluate(&[item(&p, &t)]).unwrap_err().to_string();
    assert!(e.contains("pred.mot") && e.contains("no frame's time matches"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}

/// A coordinate is left out only when it is constant and equal in both
/// files; a constant prediction of a moving truth, or two different
/// constants, are errors that count.
#[test]
fn only_coordinates_locked_in_both_files_are_left_out() {
    let d = scratch("locked");
    let labels = [
        "time",
        "wrist_flex_r",
        "knee_angle_r",
        "ankle_angle_r",
        "lumbar_extension",
        "pelvis_tx",
        "knee_angle_r_beta",
        "elbow_flex_r",
        "pro_sup_r",
        "wrist_dev_r",
    ];
    // 0 and 1e-9 are 1e-9 apart exactly.
    let nano = |f: usize| (f % 2) as f64 * 1e-9;
    let truth: Vec<Vec<f64>> = (0..4)
        .map(|f| {
            vec![
                f as f64 * 0.01,
                5.0,
                5.0,
                5.0,
                5.0 + f as f64,
                1.0,
                2.0,
                0.0,
                nano(f),
                0.0,
            ]
        })
        .collect();
    let pred: Vec<Vec<f64>> = (0..4)
        .map(|f| {
            vec![
                f as f64 * 0.01,
                5.0,
                7.0,
                5.0 + (f % 2) as f64,
                5.0,
                9.0,
                9.0,
                nano(f),
                0.0,
                1e-9,
            ]
        })
        .collect();
    let (p, t) = (d.join("pred.mot"), d.join("truth.mot"));
    write_mot_text(&t, true, &labels, &truth);
    write_mot_text(&p, true, &labels, &pred);
    let r = evaluate(&[item(&p, &t)]).unwrap();
    assert!(mae_of(&r, "wrist_flex_r").is_nan(), "locked in both: not scored");
    assert_eq!(
        r.trials[0].per_coordinate[r.coordinates.iter().position(|c| c == "wrist_flex_r").unwrap()].frames,
        0
    );
    assert_eq!(mae_of(&r, "knee_angle_r"), 2.0, "two different constants");
    // The three tests of "locked" are strict: a range, or a difference, of
    // exactly 1e-9 is scored.
    for name in ["elbow_flex_r", "pro_sup_r", "wrist_dev_r"] {
        let k = r.coordinates.iter().position(|c| c == name).unwrap();
        assert_eq!(r.trials[0].per_coordinate[k].frames, 4, "{name}");
    }
    assert_eq!(
        mae_of(&r, "ankle_angle_r"),
        0.5,
        "a moving prediction of a constant truth"
    );
    assert_eq!(
        mae_of(&r, "lumbar_extension"),
        1.5,
        "a constant prediction of a moving truth"
    );
    // Translations and coupled coordinates are never scored.
    assert!(!r
        .coordinates
        .iter()
        .any(|c| c == "pelvis_tx" || c == "knee_angle_r_beta"));
    std::fs::remove_dir_all(&d).ok();
}

/// Differences are wrapped to ±180°: 190° is 170° the other way, 180° and
/// 540° are 180°, -350° is 10°. Radians are converted from either file.
#[test]
fn differences_wrap_to_half_a_turn_and_radians_are_converted() {
    let d = scratch("wrap");
    let labels = ["time", "pelvis_rotation"];
    let truth: Vec<Vec<f64>> = (0..5).map(|f| vec![f as f64 * 0.01, 10.0 * f as f64]).collect();
    let diffs = [190.0, 180.0, 540.0, -350.0, 2.0];
    let pred: Vec<Vec<f64>> = (0..5)
        .map(|f| vec![f as f64 * 0.01, 10.0 * f as f64 + diffs[f]])
        .collect();
    let (p, t) = (d.join("pred.mot"), d.join("truth.mot"));
    write_mot_text(&t, true, &labels, &truth);
    write_mot_text(&p, true, &labels, &pred);
    let r = evaluate(&[item(&p, &t)]).unwrap();
    let want = 170.0 + 180.0 + 180.0 + 10.0 + 2.0;
    assert!(
        (r.trials[0].per_coordinate[0].sum_deg - want).abs() < 1e-9,
        "{:?}",
        r.trials[0].per_coordinate[0]
    );
    // The same prediction in radians, the truth in degrees.
    let rad: Vec<Vec<f64>> = pred.iter().map(|r| vec![r[0], r[1].to_radians()]).collect();
    write_mot_text(&p, false, &labels, &rad);
    let r = evaluate(&[item(&p, &t)]).unwrap();
    assert!((r.trials[0].per_coordinate[0].sum_deg - want).abs() < 1e-9);
    // And the truth in radians too.
    let trad: Vec<Vec<f64>> = truth.iter().map(|r| vec![r[0], r[1].to_radians()]).collect();
    write_mot_text(&t, false, &labels, &trad);
    let r = evaluate(&[item(&p, &t)]).unwrap();
    assert!((r.trials[0].per_coordinate[0].sum_deg - want).abs() < 1e-9);
    std::fs::remove_dir_all(&d).ok();
}

/// What cannot be scored is an error naming the file and the reason.
#[test]
fn unscorable_files_are_errors_naming_them() {
    let d = scratch("errors");
    let (p, t) = (d.join("pred.mot"), d.join("truth.mot"));
    let rows = vec![vec![0.0, 1.0], vec![0.01, 2.0]];
    write_mot_text(&t, true, &["time", "hip_flexion_r"], &rows);
    let check = |want: &str, file: &str| {
        let e = evaluate(&[item(&p, &t)]).unwrap_err().to_string();
        assert!(e.contains(want) && e.contains(file), "{e}");
    };
    std::fs::write(&p, "x\nendheader\ntime\thip_flexion_r\n0\t1\n").unwrap();
    check("no inDegrees=yes/no", "pred.mot");
    write_mot_text(&p, true, &["t", "hip_flexion_r"], &rows);
    check("no 'time' column", "pred.mot");
    write_mot_text(&p, true, &["time", "knee_angle_l", "pelvis_tx"], &[vec![0.0, 1.0, 2.0]]);
    check("shares no rotational coordinate", "pred.mot");
    write_mot_text(&p, true, &["time", "hip_flexion_r"], &rows);
    write_mot_text(&t, true, &["t", "hip_flexion_r"], &rows);
    check("no 'time' column", "truth.mot");
    write_mot_text(&t, true, &["time", "hip_flexion_r"], &[]);
    check("has no rows", "truth.mot");
    write_mot_text(
        &t,
        false,
        &["time", "hip_flexion_r"],
        &[vec![0.0, f64::INFINITY], vec![0.01, 1.0]],
    );
    check("data row 1: 'hip_flexion_r' is inf", "truth.mot");
    let e = evaluate(&[]).unwrap_err().to_string();
    assert!(e.contains("nothing to evaluate"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}

/// Coordinates are reported lower body first, then upper, each in the order
/// first seen over the trials; a trial without a coordinate has no score for it.
#[test]
fn coordinates_are_ordered_lower_body_first_in_first_seen_order() {
    let d = scratch("order");
    let rows = |n: usize| -> Vec<Vec<f64>> {
        (0..3)
            .map(|f| {
                (0..=n)
                    .map(|c| if c == 0 { f as f64 * 0.01 } else { (f * c) as f64 })
                    .collect()
            })
            .collect()
    };
    let (p1, t1) = (d.join("p1.mot"), d.join("t1.mot"));
    let (p2, t2) = (d.join("p2.mot"), d.join("t2.mot"));
    let l1 = ["time", "arm_flex_r", "knee_angle_r", "elbow_flex_r"];
    let l2 = ["time", "lumbar_bending", "hip_adduction_l", "knee_angle_r"];
    write_mot_text(&t1, true, &l1, &rows(3));
    let mut pr = rows(3);
    pr[1][1] += 1.0;
    write_mot_text(&p1, true, &l1, &pr);
    write_mot_text(&t2, true, &l2, &rows(3));
    let mut pr = rows(3);
    pr[2][2] += 3.0;
    write_mot_text(&p2, true, &l2, &pr);
    let r = evaluate(&[item(&p1, &t1), item(&p2, &t2)]).unwrap();
    assert_eq!(
        r.coordinates,
        [
            "knee_angle_r",
            "hip_adduction_l",
            "arm_flex_r",
            "elbow_flex_r",
            "lumbar_bending"
        ]
    );
    assert_eq!(r.upper_body, [false, false, true, true, true]);
    let maes = |t: usize| r.trials[t].per_coordinate.iter().map(|a| a.mae()).collect::<Vec<_>>();
    let m1 = maes(0);
    assert_eq!((m1[0], m1[2], m1[3]), (0.0, 1.0 / 3.0, 0.0));
    assert!(
        m1[1].is_nan() && m1[4].is_nan(),
        "trial 1 has no hip_adduction_l or lumbar_bending: {m1:?}"
    );
    let m2 = maes(1);
    assert_eq!((m2[0], m2[1], m2[4]), (0.0, 1.0, 0.0));
    assert!(m2[2].is_nan() && m2[3].is_nan());
    assert!(scored("hip_flexion_r") && !scored("pelvis_ty") && !scored("pelvis_tz") && !scored("knee_angle_l_beta"));
    for (name, upper) in [
        ("lumbar_rotation", true),
        ("arm_rot_r", true),
        ("elbow_flex_l", true),
        ("pro_sup_r", true),
        ("wrist_dev_l", true),
        ("shoulder_elev", true),
        ("neck_flexion", true),
        ("thorax_tilt", true),
        ("pelvis_list", false),
        ("hip_rotation_r", false),
        ("subtalar_angle_l", false),
        ("mtp_angle_r", false),
    ] {
        assert_eq!(is_upper_body(name), upper, "{name}");
    }
    std::fs::remove_dir_all(&d).ok();
}

fn sums(v: &[(f64, usize)]) -> Vec<AbsSum> {
    v.iter().map(|&(sum_deg, frames)| AbsSum { sum_deg, frames }).collect()
}

fn trial(
    variant: &str,
    setup: Option<u8>,
    subject: &str,
    trial: &str,
    frames: usize,
    per: &[(f64, usize)],
) -> TrialScore {
    TrialScore {
        subject: subject.into(),
        trial: trial.into(),
        setup,
        variant: variant.into(),
        condition: crate::render::labels::arm_condition(trial).into(),
        frames,
        per_coordinate: sums(per),
    }
}

/// Five trials over two variants, three set-ups (one unknown) and three arm
/// conditions; one coordinate of one trial is locked (no frames).
fn report() -> EvalReport {
    EvalReport {
        coordinates: vec!["hip_flexion_r".into(), "knee_angle_r".into(), "arm_flex_r".into()],
        upper_body: vec![false, false, true],
        trials: vec![
            trial(
                "noise1",
                Some(2),
                "P1",
                "T01_fast_both",
                2,
                &[(2.0, 2), (2.0, 2), (2.0, 2)],
            ),
            trial("", Some(2), "P1", "T01_fast_both", 4, &[(4.0, 4), (8.0, 4), (2.0, 4)]),
            trial("", Some(2), "P2", "T02_slow_locked", 2, &[(1.0, 2), (0.0, 0), (3.0, 2)]),
            trial("", Some(1), "P1", "T01_fast_both", 1, &[(5.0, 1), (5.0, 1), (5.0, 1)]),
            trial("", None, "P3", "T09_warmup", 1, &[(3.0, 1), (3.0, 1), (3.0, 1)]),
        ],
    }
}

/// Groups are frame-weighted sums per (variant, set-up) in sorted order and
/// per condition in the method's order, with an `all` row each.
#[test]
fn groups_are_frame_weighted_per_variant_setup_and_condition() {
    let g = report().groups();
    let keys: Vec<(&str, Option<u8>, &str, usize)> = g
        .iter()
        .map(|g| (g.variant.as_str(), g.setup, g.condition.as_str(), g.trials))
        .collect();
    assert_eq!(
        keys,
        [
            ("", None, "other", 1),
            ("", None, "all", 1),
            ("", Some(1), "both-arm movement", 1),
            ("", Some(1), "all", 1),
            ("", Some(2), "no arm movement", 1),
            ("", Some(2), "both-arm movement", 1),
            ("", Some(2), "all", 2),
            ("noise1", Some(2), "both-arm movement", 1),
            ("noise1", Some(2), "all", 1),
        ]
    );
    let all2 = &g[6];
    let s: Vec<(f64, usize)> = all2.per_coordinate.iter().map(|a| (a.sum_deg, a.frames)).collect();
    assert_eq!(s, [(5.0, 6), (8.0, 4), (5.0, 6)]);
    assert!((all2.mean_over(0..3) - (5.0 / 6.0 + 2.0 + 5.0 / 6.0) / 3.0).abs() < 1e-12);
    // The locked coordinate is left out of the mean, not counted as 0.
    assert_eq!(g[4].mean_over(0..3), 1.0);
    assert_eq!(g[4].mean_over(0..2), 0.5);
    assert!(g[4].mean_over(1..2).is_nan());
}

/// The CSV, JSON and Markdown files as written, cell for cell.
#[test]
fn the_tables_are_written_cell_for_cell() {
    let d = scratch("tables");
    let r = report();
    r.write(&d.join("out")).unwrap();
    let read = |f: &str| std::fs::read_to_string(d.join("out").join(f)).unwrap();
    assert_eq!(
        read("mae_trials.csv"),
        "variant,setup,subject,trial,condition,frames,hip_flexion_r,knee_angle_r,arm_flex_r\n\
         noise1,2,P1,T01_fast_both,both-arm movement,2,1.000,1.000,1.000\n\
         ,2,P1,T01_fast_both,both-arm movement,4,1.000,2.000,0.500\n\
         ,2,P2,T02_slow_locked,no arm movement,2,0.500,,1.500\n\
         ,1,P1,T01_fast_both,both-arm movement,1,5.000,5.000,5.000\n\
         ,,P3,T09_warmup,other,1,3.000,3.000,3.000\n"
    );
    assert_eq!(
        read("mae_groups.csv"),
        "variant,setup,condition,trials,hip_flexion_r,knee_angle_r,arm_flex_r,mean\n\
         ,,other,1,3.000,3.000,3.000,3.000\n\
         ,,all,1,3.000,3.000,3.000,3.000\n\
         ,1,both-arm movement,1,5.000,5.000,5.000,5.000\n\
         ,1,all,1,5.000,5.000,5.000,5.000\n\
         ,2,no arm movement,1,0.500,,1.500,1.000\n\
         ,2,both-arm movement,1,1.000,2.000,0.500,1.167\n\
         ,2,all,2,0.833,2.000,0.833,1.222\n\
         noise1,2,both-arm movement,1,1.000,1.000,1.000,1.000\n\
         noise1,2,all,1,1.000,1.000,1.000,1.000\n"
    );
    let j: serde_json::Value = serde_json::from_str(&read("mae.json")).unwrap();
    assert_eq!(
        j["coordinates"],
        serde_json::json!(["hip_flexion_r", "knee_angle_r", "arm_flex_r"])
    );
    assert_eq!(j["trials"][2]["mae_deg"], serde_json::json!([0.5, null, 1.5]));
    assert_eq!(j["trials"][2]["subject"], "P2");
    assert_eq!(j["trials"][4]["setup"], serde_json::Value::Null);
    assert_eq!(j["groups"][6]["mae_deg"], serde_json::json!([0.833, 2.0, 0.833]));
    assert_eq!(j["groups"][6]["mean_deg"], serde_json::json!(1.222));
    assert_eq!(j["groups"][6]["trials"], 2);
    assert_eq!(j["groups"].as_array().unwrap().len(), 9);

    let n = |s: usize| format!("{s}: {}", crate::render::camera_setups::SETUP_NAMES[s - 1]);
    let (s1, s2) = (n(1), n(2));
    let want = format!(
        "Mean absolute error of the joint angles (eq. 5), degrees.\n\n\
         | set-up | MAE | noise1 |\n\
         |---|---|---|\n\
         | - | 3.00 | - |\n\
         | {s1} | 5.00 | - |\n\
         | {s2} | 1.22 | 1.00 |\n\
         \n### MAE, lower body (Table 5)\n\n\
         | set-up | condition | trials | hip_flexion_r | knee_angle_r | mean |\n\
         |---|---|---|---|---|---|\n\
         | - | other | 1 | 3.00 | 3.00 | 3.00 |\n\
         | - | all | 1 | 3.00 | 3.00 | 3.00 |\n\
         | {s1} | both-arm movement | 1 | 5.00 | 5.00 | 5.00 |\n\
         | {s1} | all | 1 | 5.00 | 5.00 | 5.00 |\n\
         | {s2} | no arm movement | 1 | 0.50 | - | 0.50 |\n\
         | {s2} | both-arm movement | 1 | 1.00 | 2.00 | 1.50 |\n\
         | {s2} | all | 2 | 0.83 | 2.00 | 1.42 |\n\
         \n### MAE, upper body (Table 6)\n\n\
         | set-up | condition | trials | arm_flex_r | mean |\n\
         |---|---|---|---|---|\n\
         | - | other | 1 | 3.00 | 3.00 |\n\
         | - | all | 1 | 3.00 | 3.00 |\n\
         | {s1} | both-arm movement | 1 | 5.00 | 5.00 |\n\
         | {s1} | all | 1 | 5.00 | 5.00 |\n\
         | {s2} | no arm movement | 1 | 1.50 | 1.50 |\n\
         | {s2} | both-arm movement | 1 | 0.50 | 0.50 |\n\
         | {s2} | all | 2 | 0.83 | 0.83 |\n\
         \n### MAE, lower body (Table 5), noise1\n\n\
         | set-up | condition | trials | hip_flexion_r | knee_angle_r | mean |\n\
         |---|---|---|---|---|---|\n\
         | {s2} | both-arm movement | 1 | 1.00 | 1.00 | 1.00 |\n\
         | {s2} | all | 1 | 1.00 | 1.00 | 1.00 |\n\
         \n### MAE, upper body (Table 6), noise1\n\n\
         | set-up | condition | trials | arm_flex_r | mean |\n\
         |---|---|---|---|---|\n\
         | {s2} | both-arm movement | 1 | 1.00 | 1.00 |\n\
         | {s2} | all | 1 | 1.00 | 1.00 |\n"
    );
    let md = read("mae.md");
    assert_eq!(md, want, "\n{md}");
    assert_eq!(r.markdown(), md);
    // A set-up beyond the method's four is named by its number; a report
    // without upper-body coordinates has no Table 6.
    let mut r7 = report();
    r7.trials.truncate(2);
    r7.trials[1].setup = Some(7);
    r7.coordinates.truncate(2);
    r7.upper_body.truncate(2);
    for t in &mut r7.trials {
        t.per_coordinate.truncate(2);
    }
    let md7 = r7.markdown();
    assert!(
        md7.contains("\n| 7 | 1.50 | - |\n") && md7.contains("| 7 | all | 1 | 1.00 | 2.00 | 1.50 |"),
        "{md7}"
    );
    assert!(!md7.contains("Table 6"), "{md7}");
    std::fs::remove_dir_all(&d).ok();
}

/// Predictions pair with truths by file name; among several truths of that
/// name the one whose folders appear in the prediction's path wins. A
/// `setupN` folder (or `-setupN-` in the name) gives the set-up, other
/// folders the variant; other files and linked folders are not entered.
#[test]
fn predictions_pair_with_truths_by_name_and_folders() {
    let d = scratch("pair");
    let rows = vec![vec![0.0, 1.0], vec![0.01, 2.0]];
    let mot = |rel: &str| {
        let p = d.join(rel);
        write_mot_text(&p, true, &["time", "hip_flexion_r"], &rows);
        p
    };
    let t_p1 = mot("truth/P1/T01_fast_both.mot");
    let t_p2 = mot("truth/P2/T01_fast_both.mot");
    let t_p1b = mot("truth/P1/T02_slow_locked.mot");
    mot("pred/noise1/setup3/P1/T01_fast_both.mot");
    mot("pred/setup2/P2/T01_fast_both.mot");
    mot("pred/setupX/setup2/P1/T02_slow_locked.mot");
    mot("pred/setup2/P1/T05.mot"); // no truth of that name: left out
    std::fs::write(d.join("pred/setup2/P1/notes.txt"), "not a motion").unwrap();
    std::fs::create_dir_all(d.join("pred/setup1/P1")).unwrap();
    std::os::unix::fs::symlink(&t_p1b, d.join("pred/setup1/P1/T02_slow_locked.mot")).unwrap();
    std::os::unix::fs::symlink(d.join("pred"), d.join("pred/setup2/loop")).unwrap();
    // Named like a truth, but not a .mot file, and a linked folder named .mot.
    std::fs::write(d.join("pred/setup2/P2/T01_fast_both.txt"), "not a motion").unwrap();
    std::fs::create_dir_all(d.join("pred/setup4/P2")).unwrap();
    std::os::unix::fs::symlink(d.join("truth/P2"), d.join("pred/setup4/P2/T01_fast_both.mot")).unwrap();
    let items = pair(&d.join("pred"), &d.join("truth")).unwrap();
    let got: Vec<(PathBuf, Option<u8>, &str, &str, &str)> = items
        .iter()
        .map(|i| {
            let rel = i.pred.strip_prefix(d.join("pred")).unwrap().to_path_buf();
            assert_eq!(i.trial, i.pred.file_stem().unwrap().to_str().unwrap());
            (
                rel,
                i.setup,
                i.variant.as_str(),
                i.subject.as_str(),
                i.truth.to_str().unwrap(),
            )
        })
        .collect();
    let (a, b, c) = (t_p1.to_str().unwrap(), t_p2.to_str().unwrap(), t_p1b.to_str().unwrap());
    assert_eq!(
        got,
        [
            (
                PathBuf::from("noise1/setup3/P1/T01_fast_both.mot"),
                Some(3),
                "noise1",
                "P1",
                a
            ),
            (PathBuf::from("setup1/P1/T02_slow_locked.mot"), Some(1), "", "P1", c),
            (PathBuf::from("setup2/P2/T01_fast_both.mot"), Some(2), "", "P2", b),
            (
                PathBuf::from("setupX/setup2/P1/T02_slow_locked.mot"),
                Some(2),
                "setupX",
                "P1",
                c
            ),
        ]
    );
    // One file against one file: the set-up from the two-view export's name,
    // the subject from the truth's folder.
    let p = mot("twoview/ik_T02_slow_locked-setup4-rig1_radians.mot");
    let items = pair(&p, &t_p1b).unwrap();
    assert_eq!(items.len(), 1);
    assert_eq!(
        (items[0].setup, items[0].subject.as_str(), items[0].variant.as_str()),
        (Some(4), "P1", "")
    );
    assert_eq!(items[0].trial, "ik_T02_slow_locked-setup4-rig1_radians");
    // A folder of predictions against one truth file pairs every file with it.
    let items = pair(&d.join("pred/setup2/P2"), &t_p2).unwrap();
    assert_eq!(items.len(), 1);
    assert_eq!((items[0].setup, items[0].subject.as_str()), (None, "P2"));
    // Missing paths and an empty truth are errors naming them.
    let e = pair(&d.join("nope"), &d.join("truth")).unwrap_err().to_string();
    assert!(e.contains("nope") && e.contains("no such file or folder"), "{e}");
    std::fs::create_dir_all(d.join("empty")).unwrap();
    let e = pair(&d.join("pred"), &d.join("empty")).unwrap_err().to_string();
    assert!(e.contains("empty") && e.contains("no .mot files"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}
