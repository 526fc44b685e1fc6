//! The whole job: `odah pipeline` killed and resumed gives the dataset an
//! uninterrupted run gives, shards merge to it byte for byte, and stage 4's
//! evaluation and baseline measure what they claim.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_odah");

/// One skater, two trials, set-ups 1 and 3 at 320×180 over 24 frames, the
/// baseline at 0 and 1 px: every stage, small enough for lavapipe in CI.
const CONFIG: &str = r#"
[study.synthetic]
skaters = 1
trials = 2
bad_trials = 0
length = 12.0

[stage3]
setups = [1, 3]
outputs = ["png"]
frames = [0, 24]

[cameras]
width = 320
height = 180

[baseline]
noise_px = [0.0, 1.0]
"#;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("odah-pipeline-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn odah(args: &[&str]) -> std::process::Output {
    let o = Command::new(BIN).args(args).output().expect("run odah");
    assert!(
        o.status.success(),
        "odah {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// Every file of a dataset except the run's own bookkeeping (logs/, .odah/).
fn dataset_files(dir: &Path) -> BTreeSet<String> {
    fn walk(base: &Path, d: &Path, out: &mut BTreeSet<String>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            let rel = p.strip_prefix(base).unwrap().to_string_lossy().into_owned();
            if rel == "logs" || rel == ".odah" {
                continue;
            }
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                out.insert(rel);
            }
        }
    }
    let mut s = BTreeSet::new();
    walk(dir, dir, &mut s);
    s
}

fn manifest_paths(dir: &Path) -> BTreeSet<String> {
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
    m["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["path"].as_str().unwrap().to_string())
        .chain(["manifest.json".to_string()])
        .collect()
}

/// Starts a run and SIGKILLs it as soon as `marker` (a job's finished
/// marker) appears, i.e. while the next job is writing. Returns whether it
/// was killed before finishing.
fn run_and_kill_after(config: &Path, out: &Path, marker: &str) -> bool {
    let mut child = Command::new(BIN)
        .args(["pipeline", config.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let m = out.join(".odah/jobs").join(format!("{marker}.json"));
    let t0 = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            assert!(status.success(), "the run failed before it could be killed");
            return false;
        }
        if m.exists() {
            child.kill().unwrap();
            child.wait().unwrap();
            return true;
        }
        assert!(t0.elapsed() < Duration::from_secs(600), "no {marker} after 10 minutes");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn killed_and_resumed_and_sharded_runs_give_the_uninterrupted_dataset() {
    let root = tmp("runs");
    let cfg = root.join("study.toml");
    std::fs::write(&cfg, CONFIG).unwrap();
    let c = cfg.to_str().unwrap();

    // Uninterrupted.
    let a = root.join("a");
    odah(&["pipeline", c, "--out", a.to_str().unwrap()]);
    odah(&["verify", a.to_str().unwrap()]);
    // verify vouches for the dataset only: a file it does not list, or an
    // entry that points outside it, fails.
    let refused = |want: &str| {
        let o = Command::new(BIN)
            .args(["verify", a.to_str().unwrap()])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(want), "{err}");
    };
    std::fs::write(a.join("stage1/extra.txt"), "x").unwrap();
    refused("not in manifest.json (not made by this run?): stage1/extra.txt");
    std::fs::remove_file(a.join("stage1/extra.txt")).unwrap();
    let manifest = std::fs::read_to_string(a.join("manifest.json")).unwrap();
    let mut m: serde_json::Value = serde_json::from_str(&manifest).unwrap();
    let first = m["files"][0].clone();
    let mut outside = first.clone();
    outside["path"] = "../study.toml".into();
    m["files"].as_array_mut().unwrap().push(outside);
    std::fs::write(a.join("manifest.json"), serde_json::to_string(&m).unwrap()).unwrap();
    refused("entry '../study.toml' is not a path inside the dataset");
    std::fs::write(a.join("manifest.json"), manifest).unwrap();
    odah(&["verify", a.to_str().unwrap()]);
    let files = dataset_files(&a);
    assert_eq!(files, manifest_paths(&a), "dataset files and manifest disagree");
    for must in [
        "report/report.md",
        "report/clips.csv",
        "report/clips.sqlite",
        "report/baseline_mae.png",
        "stage4/eval/mae.json",
        "stage2/P1/fit.json",
        "stage1/P1/ik/selection.tsv",
    ] {
        assert!(files.contains(must), "{must} missing from the dataset");
    }
    assert!(files
        .iter()
        .any(|f| f.starts_with("stage3/P1/video/") && f.contains("/setup3/rig") && f.ends_with(".png")));
    // The clip index: a row per camera of every labelled rig, the same in
    // CSV and SQLite, joined with the render where there is one.
    let rigs: Vec<&String> = files
        .iter()
        .filter(|f| f.contains("/labels/") && f.ends_with("/cameras.json"))
        .collect();
    let csv = std::fs::read_to_string(a.join("report/clips.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    // RFC 4180 fields: a quoted field may hold commas and doubled quotes.
    let fields = |l: &str| -> Vec<String> {
        let (mut out, mut cur, mut quoted) = (Vec::new(), String::new(), false);
        let mut chars = l.chars().peekable();
        while let Some(c) = chars.next() {
            match (c, quoted) {
                ('"', true) if chars.peek() == Some(&'"') => {
                    cur.push('"');
                    chars.next();
                }
                ('"', _) => quoted = !quoted,
                (',', false) => out.push(std::mem::take(&mut cur)),
                _ => cur.push(c),
            }
        }
        out.push(cur);
        out
    };
    let rows: Vec<Vec<String>> = lines.map(fields).collect();
    let col = |n: &str| {
        header
            .iter()
            .position(|h| *h == n)
            .unwrap_or_else(|| panic!("no column {n}"))
    };
    let cameras_of = |rig: &str| -> usize {
        let j: serde_json::Value = serde_json::from_slice(&std::fs::read(a.join(rig)).unwrap()).unwrap();
        j["cameras"].as_array().unwrap().len()
    };
    assert_eq!(
        rows.len(),
        rigs.iter().map(|r| cameras_of(r)).sum::<usize>(),
        "one row per camera and rig"
    );
    let db = rusqlite::Connection::open(a.join("report/clips.sqlite")).unwrap();
    let n: i64 = db.query_row("SELECT COUNT(*) FROM clips", [], |r| r.get(0)).unwrap();
    assert_eq!(n as usize, rows.len());
    for r in &rows {
        assert_eq!(r.len(), header.len(), "{r:?}");
        let labels = r[col("labels")].as_str();
        let cj: serde_json::Value =
            serde_json::from_slice(&std::fs::read(a.join(labels).join("cameras.json")).unwrap()).unwrap();
        let span = cj["frames"][1].as_u64().unwrap() - cj["frames"][0].as_u64().unwrap();
        assert_eq!(r[col("frames")], span.to_string(), "{labels}");
        assert_eq!(r[col("camera_kind")], "static");
        let h: f64 = r[col("skater_height_px_mean")].parse().unwrap();
        assert!(h > 5.0 && h < 180.0, "{labels}: skater {h} px tall at 320×180");
        let (setup, cam) = (&r[col("setup")], r[col("camera")].as_str());
        let (frames, vis, outfit): (i64, Option<f64>, Option<String>) = db
            .query_row(
                "SELECT frames, visible_share, outfit FROM clips WHERE labels = ?1 AND camera = ?2",
                [labels, cam],
                |q| Ok((q.get(0)?, q.get(1)?, q.get(2)?)),
            )
            .unwrap();
        assert_eq!(frames as u64, span);
        // Rendered rigs (set-ups 1 and 3 here) have the render's columns.
        let rendered = a
            .join(labels.replace("/labels/", "/video/"))
            .join("visibility.npz")
            .is_file();
        assert_eq!(vis.is_some() && outfit.is_some(), rendered, "{labels} set-up {setup}");
        assert_eq!(outfit.unwrap_or_default(), r[col("outfit")], "CSV and SQLite differ");
        if let Some(v) = vis {
            assert!(v > 0.0 && v <= 1.0, "{labels}: {v} of the markers seen");
        }
    }

    // Killed twice mid-run (while a render and while a baseline is writing), then resumed.
    let b = root.join("b");
    let bs = b.to_str().unwrap();
    let killed_render = run_and_kill_after(&cfg, &b, "labels-P1");
    let killed_baseline = run_and_kill_after(&cfg, &b, "render-P1-setup3");
    assert!(
        killed_render && killed_baseline,
        "the runs finished before they could be killed"
    );
    assert!(
        !b.join("manifest.json").exists(),
        "a killed run must not leave a manifest"
    );
    let resumed = odah(&["pipeline", c, "--out", bs]);
    let out = String::from_utf8_lossy(&resumed.stdout);
    // The resume redid only what had not finished.
    let done: usize = out
        .split(" already done")
        .next()
        .and_then(|s| s.rsplit(", ").next())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or_else(|| panic!("no summary in {out}"));
    assert!(done >= 7, "the resume redid finished jobs: {out}");
    assert_eq!(
        std::fs::read(a.join("manifest.json")).unwrap(),
        std::fs::read(b.join("manifest.json")).unwrap(),
        "killed + resumed run differs from the uninterrupted one"
    );
    assert_eq!(
        dataset_files(&b),
        files,
        "the resumed dataset has different files (left-overs?)"
    );
    odah(&["verify", bs]);

    // A second resume does nothing.
    let again = odah(&["pipeline", c, "--out", bs]);
    assert!(String::from_utf8_lossy(&again.stdout).starts_with("0 jobs run"));

    // Two shards, merged.
    let (s1, s2, m) = (root.join("s1"), root.join("s2"), root.join("m"));
    odah(&["pipeline", c, "--out", s1.to_str().unwrap(), "--shard", "1/2"]);
    odah(&["pipeline", c, "--out", s2.to_str().unwrap(), "--shard", "2/2"]);
    let s1_files = manifest_paths(&s1);
    let s2_files = manifest_paths(&s2);
    assert!(
        s1_files.iter().any(|f| f.contains("render-")) || s1_files != s2_files,
        "the shards did the same work"
    );
    odah(&[
        "merge",
        s1.to_str().unwrap(),
        s2.to_str().unwrap(),
        "--out",
        m.to_str().unwrap(),
    ]);
    assert_eq!(
        std::fs::read(a.join("manifest.json")).unwrap(),
        std::fs::read(m.join("manifest.json")).unwrap(),
        "merged shards differ from the unsharded run"
    );
    assert_eq!(dataset_files(&m), files);
    odah(&["verify", m.to_str().unwrap()]);

    // A changed file is caught.
    let victim = m.join("stage2/P1/fit.json");
    let mut bytes = std::fs::read(&victim).unwrap();
    bytes.push(b'\n');
    std::fs::write(&victim, bytes).unwrap();
    let v = Command::new(BIN)
        .args(["verify", m.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!v.status.success());
    assert!(String::from_utf8_lossy(&v.stderr).contains("stage2/P1/fit.json"));

    // Stage 4 on exact labels: triangulation and IK give back stage 1's angles.
    let mae: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("stage4/eval/mae.json")).unwrap()).unwrap();
    let groups = mae["groups"].as_array().unwrap();
    let mean = |setup: u64, variant: &str| {
        groups
            .iter()
            .find(|g| g["setup"] == setup && g["variant"] == variant && g["condition"] == "all")
            .and_then(|g| g["mean_deg"].as_f64())
            .unwrap()
    };
    for s in [1, 3] {
        assert!(
            mean(s, "noise 0 px") < 0.05,
            "set-up {s}: MAE {} at 0 px",
            mean(s, "noise 0 px")
        );
        assert!(mean(s, "noise 1 px") > 10.0 * mean(s, "noise 0 px").max(0.01));
    }
    // No ordering of the two set-ups is asserted: set-up 3's front camera
    // stands 60-100 m away and sees the skater a few pixels tall at this
    // test's 320x180, so which set-up wins at 1 px depends on the trials
    // (13.5 against 11.8 deg here on the generator of 2026-12-17; on the
    // full study at 1920x1080 set-up 3 wins, 2.29 against 2.54 deg).
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn resume_refuses_another_configuration_and_bad_configs_name_the_field() {
    let root = tmp("config");
    let cfg = root.join("a.toml");
    std::fs::write(&cfg, CONFIG.replace("setups = [1, 3]", "setups = [5]")).unwrap();
    let o = Command::new(BIN)
        .args([
            "pipeline",
            cfg.to_str().unwrap(),
            "--out",
            root.join("x").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("a.toml") && e.contains("[stage3] setups"), "{e}");

    std::fs::write(&cfg, CONFIG.replace("[stage3]", "[stage3]\nsetup = 1")).unwrap();
    let o = Command::new(BIN)
        .args([
            "pipeline",
            cfg.to_str().unwrap(),
            "--dry-run",
            "--out",
            root.join("x").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown field"));

    // What a job would refuse hours into the run, a dry run refuses now.
    for (change, want) in [
        (
            ("bad_trials = 0", "bad_trials = 9"),
            "[study.synthetic]: 9 bad trials asked for, but only 2",
        ),
        (("[stage3]", "[stage2]\nbody = \"no.npz\"\n[stage3]"), "[stage2] body: "),
    ] {
        std::fs::write(&cfg, CONFIG.replace(change.0, change.1)).unwrap();
        let o = Command::new(BIN)
            .args([
                "pipeline",
                cfg.to_str().unwrap(),
                "--dry-run",
                "--out",
                root.join("x").to_str().unwrap(),
            ])
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains("a.toml") && e.contains(want), "{e}");
    }

    // A dry run plans and writes nothing.
    std::fs::write(&cfg, CONFIG).unwrap();
    let o = odah(&[
        "pipeline",
        cfg.to_str().unwrap(),
        "--dry-run",
        "--out",
        root.join("y").to_str().unwrap(),
    ]);
    let plan = String::from_utf8_lossy(&o.stdout);
    assert!(plan.contains("stage 3: render") && plan.contains("total"), "{plan}");
    assert!(!root.join("y").exists());

    // A folder another live run is writing is refused (this test process
    // holds the lock as the other run would; a killed run's lock goes with
    // it, which the kill-and-resume test exercises).
    let busy = root.join("busy");
    std::fs::create_dir_all(busy.join(".odah")).unwrap();
    let held = std::fs::File::create(busy.join(".odah/lock")).unwrap();
    held.try_lock().unwrap();
    let o = Command::new(BIN)
        .args(["pipeline", cfg.to_str().unwrap(), "--out", busy.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("another odah run"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!busy.join("stage1").exists());
    drop(held);
    // A folder that is not an odah dataset is never written into (a run
    // clears the folders its jobs own).
    let foreign = root.join("mine");
    std::fs::create_dir_all(foreign.join("input")).unwrap();
    std::fs::write(foreign.join("input/precious.txt"), "keep").unwrap();
    let o = Command::new(BIN)
        .args(["pipeline", cfg.to_str().unwrap(), "--out", foreign.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("holds no odah dataset"));
    assert_eq!(
        std::fs::read_to_string(foreign.join("input/precious.txt")).unwrap(),
        "keep"
    );
    // A folder holding another configuration's run is refused.
    let out = root.join("z");
    std::fs::create_dir_all(out.join(".odah")).unwrap();
    std::fs::write(out.join(".odah/config.toml"), "something else").unwrap();
    let o = Command::new(BIN)
        .args(["pipeline", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("different configuration"));
    let _ = std::fs::remove_dir_all(&root);
}

fn write_mot(path: &Path, labels: &[&str], rows: &[Vec<f64>], degrees: bool) {
    let mut st = odah::formats::mot::Storage::new("t", labels.iter().map(|s| s.to_string()).collect(), degrees);
    for r in rows {
        st.push_row(r).unwrap();
    }
    odah::formats::mot::write_mot(&st, path).unwrap();
}

#[test]
fn eval_mae_matches_hand_computed_values() {
    let root = tmp("eval");
    let labels = [
        "time",
        "pelvis_tx",
        "hip_flexion_r",
        "pelvis_rotation",
        "knee_angle_r_beta",
        "wrist_flex_r",
        "arm_flex_l",
    ];
    // Truth: 5 frames at 100 Hz.
    let truth: Vec<Vec<f64>> = (0..5)
        .map(|f| vec![f as f64 * 0.01, 1.0, 10.0 * f as f64, 179.0, 3.0, 0.0, 20.0])
        .collect();
    // Prediction: frames 1..4 only; hip off by +2 and −4 alternately, the yaw
    // across ±180 (2° off), the wrist locked at the truth's value, arm off by 1.
    let pred: Vec<Vec<f64>> = (1..4)
        .map(|f| {
            let d = if f % 2 == 1 { 2.0 } else { -4.0 };
            vec![
                f as f64 * 0.01 + 1e-5,
                9.0,
                10.0 * f as f64 + d,
                -179.0,
                50.0,
                0.0,
                21.0,
            ]
        })
        .collect();
    let (tdir, pdir) = (root.join("truth/P1"), root.join("pred/setup2/P1"));
    std::fs::create_dir_all(&tdir).unwrap();
    std::fs::create_dir_all(&pdir).unwrap();
    write_mot(&tdir.join("T01_fast_both.mot"), &labels, &truth, true);
    // The prediction in radians: the unit must be honoured.
    let pred_rad: Vec<Vec<f64>> = pred
        .iter()
        .map(|r| {
            r.iter()
                .enumerate()
                .map(|(i, &v)| if i >= 2 { v.to_radians() } else { v })
                .collect()
        })
        .collect();
    write_mot(&pdir.join("T01_fast_both.mot"), &labels, &pred_rad, false);
    let items = odah::evaluation::pair(&root.join("pred"), &root.join("truth")).unwrap();
    assert_eq!(items.len(), 1);
    assert_eq!(items[0].setup, Some(2));
    assert_eq!(items[0].subject, "P1");
    let r = odah::evaluation::evaluate(&items).unwrap();
    assert_eq!(r.trials[0].frames, 3);
    assert_eq!(r.trials[0].condition, "both-arm movement");
    let get = |name: &str| {
        let k = r
            .coordinates
            .iter()
            .position(|c| c == name)
            .unwrap_or_else(|| panic!("{name} not scored"));
        r.trials[0].per_coordinate[k].mae()
    };
    assert!(
        (get("hip_flexion_r") - 8.0 / 3.0).abs() < 1e-9,
        "{}",
        get("hip_flexion_r")
    );
    assert!(
        (get("pelvis_rotation") - 2.0).abs() < 1e-9,
        "wrap-around: {}",
        get("pelvis_rotation")
    );
    assert!((get("arm_flex_l") - 1.0).abs() < 1e-9);
    assert!(get("wrist_flex_r").is_nan(), "a locked coordinate must not be scored");
    assert!(!r
        .coordinates
        .iter()
        .any(|c| c == "pelvis_tx" || c == "knee_angle_r_beta"));
    // Lower body columns first (Table 5), then upper (Table 6).
    let first_upper = r.upper_body.iter().position(|&u| u).unwrap();
    assert!(r.upper_body[first_upper..].iter().all(|&u| u));
    let md = r.markdown();
    assert!(md.contains("upper body (Table 6)") && md.contains("both-arm movement"));

    // The CLI writes the same tables.
    let out = root.join("scores");
    odah(&[
        "eval",
        "--pred",
        root.join("pred").to_str().unwrap(),
        "--truth",
        root.join("truth").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    for f in ["mae_trials.csv", "mae_groups.csv", "mae.json", "mae.md"] {
        assert!(out.join(f).exists(), "{f}");
    }
    // A prediction with no matching frame is an error naming it.
    write_mot(
        &pdir.join("T01_fast_both.mot"),
        &labels,
        &[vec![9.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]],
        true,
    );
    let e = odah::evaluation::evaluate(&odah::evaluation::pair(&root.join("pred"), &root.join("truth")).unwrap())
        .unwrap_err();
    assert!(e.to_string().contains("T01_fast_both.mot"), "{e}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn triangulation_is_exact_on_exact_views_and_degrades_with_noise() {
    use odah::evaluation::baseline::{triangulate, View};
    // Two cameras 5 m from the lane looking at it from 90° apart.
    let cam = |eye: [f64; 3], target: [f64; 3]| {
        let c = odah::render::Camera::look_at(
            glam::DVec3::from(eye),
            glam::DVec3::from(target),
            glam::DVec3::Y,
            35.0,
            36.0,
            1920,
            1080,
        );
        let v = View::from_camera(&c);
        (c, v)
    };
    let (c1, v1) = cam([0.0, 1.0, 5.0], [0.0, 0.8, 0.0]);
    let (c2, v2) = cam([5.0, 1.0, 0.0], [0.0, 0.8, 0.0]);
    let mut worst: f64 = 0.0;
    for k in 0..50 {
        let x = glam::DVec3::new(
            (k as f64 * 0.37).sin() * 0.8,
            0.2 + (k as f64 * 0.11) % 1.5,
            (k as f64 * 0.53).cos() * 0.5,
        );
        let o1 = c1.project(x).map(|(u, v, _)| [u, v]).unwrap();
        let o2 = c2.project(x).map(|(u, v, _)| [u, v]).unwrap();
        let y = triangulate(&[&v1, &v2], &[o1, o2]).unwrap();
        worst = worst.max((y - x).length());
        // One pixel off in one view moves the point by about a pixel's
        // footprint at 5 m (5 m / 1,867 px ≈ 2.7 mm), not more than a few.
        let y1 = triangulate(&[&v1, &v2], &[[o1[0] + 1.0, o1[1]], o2]).unwrap();
        let moved = (y1 - x).length();
        assert!(moved > 1e-4 && moved < 0.01, "1 px moved the point {moved} m");
    }
    assert!(worst < 1e-9, "exact views triangulate {worst} m off");
    // One view is not enough.
    assert!(triangulate(&[&v1], &[[960.0, 540.0]]).is_none());
}

#[test]
fn a_study_folder_with_a_broken_trial_fails_naming_it_and_writes_nothing() {
    let root = tmp("broken");
    let study = root.join("study");
    odah(&[
        "synth",
        "--skaters",
        "1",
        "--trials",
        "1",
        "--bad",
        "0",
        "--length",
        "6",
        "--out",
        study.to_str().unwrap(),
    ]);
    let trial = std::fs::read_dir(study.join("P1"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "trc") && !p.to_string_lossy().contains("static"))
        .unwrap();
    std::fs::write(&trial, "PathFileType\t4\t(X/Y/Z)\tx.trc\nnot a header\n").unwrap();
    let cfg = root.join("study.toml");
    std::fs::write(&cfg, "[study]\ndir = \"study\"\n[stage3]\nsetups = []\n").unwrap();
    let out = root.join("ds");
    let o = Command::new(BIN)
        .args(["pipeline", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains(&*trial.file_name().unwrap().to_string_lossy()), "{e}");
    assert!(!out.exists(), "a failed plan must not start a dataset");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn dropped_detections_lose_the_points_two_views_no_longer_see() {
    use odah::evaluation::baseline::{triangulate_trial, Detections, RigLabels, View};
    let cam = |eye: [f64; 3]| {
        odah::render::Camera::look_at(
            glam::DVec3::from(eye),
            glam::DVec3::new(0.0, 0.8, 0.0),
            glam::DVec3::Y,
            35.0,
            36.0,
            1920,
            1080,
        )
    };
    let cams = [cam([0.0, 1.0, 5.0]), cam([5.0, 1.0, 0.0])];
    let (nf, nm) = (40, 30);
    let truth: Vec<Vec<glam::DVec3>> = (0..nf)
        .map(|f| {
            (0..nm)
                .map(|m| glam::DVec3::new(0.01 * f as f64, 0.1 + 0.05 * m as f64, 0.02 * (m % 5) as f64))
                .collect()
        })
        .collect();
    let rig = RigLabels {
        views: cams.iter().map(|c| vec![View::from_camera(c); nf]).collect(),
        frames: (0..nf).collect(),
        times: (0..nf).map(|f| f as f64 / 240.0).collect(),
        fps: 240.0,
        markers: (0..nm).map(|m| format!("M{m}")).collect(),
        points: cams
            .iter()
            .map(|c| {
                truth
                    .iter()
                    .map(|fr| {
                        fr.iter()
                            .map(|&p| c.project(p).map(|(u, v, _)| [u, v]).unwrap())
                            .collect()
                    })
                    .collect()
            })
            .collect(),
        visible: None,
    };
    let run = |drop: f64, noise_px: f64| {
        triangulate_trial(
            std::slice::from_ref(&rig),
            &Detections {
                noise_px,
                drop,
                seed: 7,
            },
            &[1],
            "t.trc",
        )
        .unwrap()
    };
    // Nothing dropped, no noise: every marker, exact (mm).
    let exact = run(0.0, 0.0);
    assert_eq!(exact.num_frames(), nf);
    for (f, frame) in truth.iter().enumerate() {
        for (m, &x) in frame.iter().enumerate() {
            let p = exact.position(f, m);
            let t = x * 1e3;
            assert!(
                (glam::DVec3::from(p) - t).length() < 1e-6,
                "frame {f} marker {m}: {p:?} vs {t}"
            );
        }
    }
    // Half the detections dropped: a point needs both views, so about a
    // quarter survive, and those still triangulate exactly.
    let half = run(0.5, 0.0);
    let mut kept = 0;
    for (f, frame) in truth.iter().enumerate() {
        for (m, &x) in frame.iter().enumerate() {
            let p = half.position(f, m);
            if p[0].is_finite() {
                kept += 1;
                assert!((glam::DVec3::from(p) - x * 1e3).length() < 1e-6);
            }
        }
    }
    let share = kept as f64 / (nf * nm) as f64;
    assert!(
        (0.2..0.3).contains(&share),
        "{share} of the points survived a 50 % drop"
    );
    // A marker the depth buffer hides in one of the two views is lost.
    let mut hidden = rig.clone();
    hidden.visible = Some(
        (0..2)
            .map(|c| {
                (0..nf)
                    .map(|_| (0..nm).map(|m| !(c == 0 && m == 3)).collect())
                    .collect()
            })
            .collect(),
    );
    let occluded = triangulate_trial(
        &[hidden],
        &Detections {
            noise_px: 0.0,
            drop: 0.0,
            seed: 7,
        },
        &[1],
        "t.trc",
    )
    .unwrap();
    assert!((0..nf).all(|f| occluded.position(f, 3)[0].is_nan()));
    assert!((0..nf).all(|f| occluded.position(f, 4)[0].is_finite()));
    // The same seed repeats; noise moves points by millimetres, not more.
    let (n1, n2) = (run(0.0, 1.0), run(0.0, 1.0));
    assert_eq!(n1, n2);
    let err: f64 = (0..nm)
        .map(|m| (glam::DVec3::from(n1.position(3, m)) - truth[3][m] * 1e3).length())
        .sum::<f64>()
        / nm as f64;
    assert!(
        err > 0.1 && err < 10.0,
        "1 px noise moved points by {err} mm on average"
    );
}

/// The two-view export shares one folder between subjects and set-ups; a
/// redone render job clears exactly its own files there (and a killed
/// encoder's `.part`), and writes them again byte for byte.
#[test]
fn two_view_export_is_owned_per_job_and_redone_byte_for_byte() {
    if !odah::render::video::ffmpeg_available() {
        println!("skipped: ffmpeg not installed");
        return;
    }
    let root = tmp("two-view");
    let cfg = root.join("tv.toml");
    std::fs::write(
        &cfg,
        CONFIG
            .replace("skaters = 1", "skaters = 2")
            .replace("outputs = [\"png\"]", "outputs = [\"mp4\"]\ntwo_view = true")
            .replace("noise_px = [0.0, 1.0]", "enabled = false"),
    )
    .unwrap();
    let out = root.join("ds");
    let (c, o) = (cfg.to_str().unwrap(), out.to_str().unwrap());
    odah(&["pipeline", c, "--out", o]);
    let before = std::fs::read(out.join("manifest.json")).unwrap();
    let tv = dataset_files(&out)
        .into_iter()
        .filter(|f| f.starts_with("stage3/two_view/"))
        .collect::<Vec<_>>();
    assert!(tv
        .iter()
        .any(|f| f.starts_with("stage3/two_view/ODAH/video/P1/") && f.ends_with("_front.mp4")));
    assert!(tv
        .iter()
        .any(|f| f.starts_with("stage3/two_view/ODAH/video/P2/P2_") && f.ends_with("_camera_info.npy")));
    std::fs::remove_file(out.join(".odah/jobs/render-P1-setup1.json")).unwrap();
    let stray = tv
        .iter()
        .find(|f| f.starts_with("stage3/two_view/ODAH/video/P1/") && f.contains("-setup1-"))
        .unwrap();
    std::fs::write(out.join(format!("{stray}.part")), b"killed encoder").unwrap();
    let again = odah(&["pipeline", c, "--out", o]);
    assert!(String::from_utf8_lossy(&again.stdout).starts_with("1 jobs run"));
    assert_eq!(std::fs::read(out.join("manifest.json")).unwrap(), before);
    assert_eq!(
        dataset_files(&out)
            .into_iter()
            .filter(|f| f.starts_with("stage3/two_view/"))
            .collect::<Vec<_>>(),
        tv
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// `--dry-run` costs what a configuration asks for: motion blur draws
/// every instant of the exposure (9 by default), the optional outputs add
/// their measured time, and tracking cameras their own rate.
#[test]
fn dry_run_costs_the_outputs_the_effects_and_the_cameras() {
    let root = tmp("dry-run-costs");
    let base = "[study.synthetic]\nskaters = 6\ntrials = 52\nbad_trials = 6\n\n[stage3]\nsetups = [1, 2, 3, 4]\n";
    let render_seconds = |extra: &str| -> f64 {
        let cfg = root.join("c.toml");
        std::fs::write(&cfg, format!("{base}{extra}")).unwrap();
        let out = odah(&[
            "pipeline",
            cfg.to_str().unwrap(),
            "--out",
            root.join("x").to_str().unwrap(),
            "--dry-run",
        ]);
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        let line = text
            .lines()
            .find(|l| l.starts_with("stage 3: render"))
            .unwrap_or_else(|| panic!("no render line in {text}"));
        // The last field: [Nh][Nm]Ns.
        let t = line.split_whitespace().last().unwrap();
        let (mut secs, mut num) = (0.0, String::new());
        for c in t.chars() {
            match c {
                'h' => secs += num.parse::<f64>().unwrap() * 3600.0,
                'm' => secs += num.parse::<f64>().unwrap() * 60.0,
                's' => secs += num.parse::<f64>().unwrap(),
                _ => {
                    num.push(c);
                    continue;
                }
            }
            num.clear();
        }
        secs
    };
    let plain = render_seconds("outputs = [\"png\"]\n");
    let blurred = render_seconds("outputs = [\"png\"]\n\n[stage3.capture]\nshutter_s = 0.004\n");
    let flow = render_seconds("outputs = [\"png\", \"flow\"]\n");
    let tracking = render_seconds("outputs = [\"png\"]\n\n[cameras.tracking]\n");
    // Nine draws, and the linear-light average and encoding on top (about
    // one draw's time at this machine's rate).
    let r = blurred / plain;
    assert!((9.0..11.0).contains(&r), "blur: {blurred} s against {plain} s");
    assert!(flow > 1.5 * plain, "flow: {flow} s against {plain} s");
    // Tracking frames draw the rink and hall in every frame (3× here).
    assert!(tracking > 2.0 * plain, "tracking: {tracking} s against {plain} s");
    let _ = std::fs::remove_dir_all(&root);
}
