//! Hostile and careless input through the CLI: a dataset's own files, a
//! study's setup files and a merge never make odah touch anything outside
//! the dataset; sizes from input are bounded before they are allocated;
//! nothing non-finite is written with exit 0; messages stay short and exact.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_odah");

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("odah-hostile-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn odah(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().expect("run odah")
}

fn ok(args: &[&str]) -> Output {
    let o = odah(args);
    assert!(
        o.status.success(),
        "odah {args:?} failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// Fails with a message containing every one of `want`; returns stderr.
fn refused(args: &[&str], want: &[&str]) -> String {
    let o = odah(args);
    let e = String::from_utf8_lossy(&o.stderr).into_owned();
    // 1: odah's error; 2: the argument parser's.
    assert!(
        matches!(o.status.code(), Some(1 | 2)),
        "odah {args:?}: expected a clean failure, got {:?}:\n{e}",
        o.status
    );
    for w in want {
        assert!(e.contains(w), "odah {args:?}: message lacks '{w}':\n{e}");
    }
    e
}

/// `odah pipeline CONFIG --out OUT --dry-run` refused with `want`.
fn dry_run(config: &str, out: &str, want: &[&str]) -> String {
    refused(&["pipeline", config, "--out", out, "--dry-run"], want)
}

/// Every file under `dir` with a hash of its bytes (a lock file's holder
/// aside): what a test compares to prove nothing there was touched.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, u64> {
    fn walk(d: &Path, out: &mut BTreeMap<PathBuf, u64>) {
        for e in std::fs::read_dir(d).unwrap().flatten() {
            let p = e.path();
            if e.file_type().unwrap().is_dir() {
                walk(&p, out);
            } else if e.file_name() != "lock" {
                let mut h = std::collections::hash_map::DefaultHasher::new();
                std::hash::Hash::hash(&std::fs::read(&p).unwrap_or_default(), &mut h);
                out.insert(p.clone(), std::hash::Hasher::finish(&h));
            }
        }
    }
    let mut m = BTreeMap::new();
    walk(dir, &mut m);
    m
}

/// A folder of files no odah command may touch.
fn victim(root: &Path) -> PathBuf {
    let v = root.join("victim");
    std::fs::create_dir_all(v.join("inner")).unwrap();
    std::fs::write(v.join("precious.txt"), "keep me").unwrap();
    std::fs::write(v.join("inner/model.osim"), "<OpenSimDocument/>").unwrap();
    v
}

fn synth(study: &Path) {
    ok(&[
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
}

/// A study read from `study/` with no rendering: stages 1 and 2 and the report.
fn config(root: &Path, extra: &str) -> PathBuf {
    let c = root.join("study.toml");
    std::fs::write(&c, format!("[study]\ndir = \"study\"\n[stage3]\nsetups = []\n{extra}")).unwrap();
    c
}

fn edit_json(p: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
}

#[test]
fn paths_read_back_from_a_dataset_never_leave_it() {
    let root = tmp("plan");
    let v = victim(&root);
    let before = snapshot(&v);
    synth(&root.join("study"));
    let cfg = config(&root, "");
    let (c, out) = (cfg.to_str().unwrap(), root.join("ds"));
    let o = out.to_str().unwrap();
    ok(&["pipeline", c, "--out", o]);
    let plan = out.join(".odah/plan.json");
    let good = std::fs::read(&plan).unwrap();
    let job = |v: &mut serde_json::Value| -> usize {
        let jobs = v["jobs"].as_array().unwrap();
        jobs.iter().position(|j| j["id"] == "select-P1").unwrap()
    };
    // An owned folder outside the dataset, absolute or through `..`, and a
    // job id that would put its marker outside: refused before any job runs
    // (the select job is redone because its marker is gone).
    std::fs::remove_file(out.join(".odah/jobs/select-P1.json")).unwrap();
    let attacks: [(&str, serde_json::Value); 3] = [
        ("owns", serde_json::json!([v.to_str().unwrap()])),
        ("owns", serde_json::json!(["stage1/../../victim"])),
        ("id", serde_json::json!("../../victim/x")),
    ];
    for (field, value) in attacks {
        std::fs::write(&plan, &good).unwrap();
        edit_json(&plan, |p| {
            let j = job(p);
            p["jobs"][j][field] = value.clone();
        });
        refused(
            &["pipeline", c, "--out", o],
            &["plan.json", "leaves the dataset"].map(|s| if field == "id" { "is not a plain name" } else { s }),
        );
        assert_eq!(snapshot(&v), before, "{field} = {value}: the victim folder changed");
    }
    // A marker that lists a file outside the dataset is no marker odah wrote.
    std::fs::write(&plan, &good).unwrap();
    let marker = out.join(".odah/jobs/fit-P1.json");
    edit_json(&marker, |m| m["files"][0]["path"] = "../victim/precious.txt".into());
    refused(
        &["pipeline", c, "--out", o],
        &["fit-P1.json", "not a path inside the dataset"],
    );
    std::fs::remove_file(&marker).unwrap();
    // A folder on the way to what a job owns that links outside: the job's
    // clean-up would remove the victim's folder through it.
    let stage2 = out.join("stage2");
    std::fs::remove_dir_all(&stage2).unwrap();
    std::fs::create_dir_all(v.join("P1")).unwrap();
    std::os::unix::fs::symlink(&v, &stage2).unwrap();
    let before_link = snapshot(&v);
    refused(&["pipeline", c, "--out", o], &["is a symbolic link"]);
    assert_eq!(snapshot(&v), before_link, "a linked folder let the job write outside");
    assert!(v.join("P1").is_dir());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn the_pipeline_writes_only_inside_its_dataset_whatever_a_setup_says() {
    let root = tmp("setups");
    let v = victim(&root);
    let study = root.join("study");
    synth(&study);
    // The scale setup names outputs over the study's own generic model and
    // in the victim folder; the IK setup sends its reports there too.
    let setup = study.join("P1/P1_scale_setup.xml");
    let text = std::fs::read_to_string(&setup).unwrap();
    let text = text
        .replace(
            "<preserve_mass_distribution>",
            "<output_model_file>../generic_skater.osim</output_model_file>\n<output_scale_file>VICTIM/scale.xml</output_scale_file>\n<preserve_mass_distribution>",
        )
        .replace(
            "</MarkerPlacer>",
            "<output_model_file>VICTIM/inner/model.osim</output_model_file>\n<output_motion_file>VICTIM/static.mot</output_motion_file>\n</MarkerPlacer>",
        )
        .replace("VICTIM", v.to_str().unwrap());
    std::fs::write(&setup, text).unwrap();
    let ik = study.join("ik_setup.xml");
    let text = std::fs::read_to_string(&ik).unwrap().replace(
        "<IKTaskSet>",
        &format!(
            "<results_directory>{}</results_directory>\n<report_marker_locations>true</report_marker_locations>\n<report_errors>true</report_errors>\n<IKTaskSet>",
            v.display()
        ),
    );
    std::fs::write(&ik, text).unwrap();
    let (study_before, victim_before) = (snapshot(&study), snapshot(&v));
    // With stage 4's baseline, whose IK also reads the study's IK setup.
    let cfg = config(
        &root,
        "[baseline]\nsetups = [1]\nnoise_px = [0.0]\n[cameras]\nwidth = 64\nheight = 36\n",
    );
    let out = root.join("ds");
    ok(&["pipeline", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(snapshot(&study), study_before, "the pipeline wrote into its study");
    assert_eq!(snapshot(&v), victim_before, "the pipeline wrote where a setup said");
    assert!(out.join("stage1/P1/model/P1_scaled.osim").is_file());
    assert!(out.join("stage4/baseline/P1/setup1/noise0px").is_dir());
    // A dataset inside the study folder is refused before anything is made.
    let inside = study.join("ds");
    refused(
        &["pipeline", cfg.to_str().unwrap(), "--out", inside.to_str().unwrap()],
        &["overlap", "never writes into a study"],
    );
    assert!(!inside.exists());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn merge_takes_the_lock_first_and_refuses_a_shard_or_another_plan() {
    let root = tmp("merge");
    synth(&root.join("study"));
    let cfg = config(&root, "");
    let c = cfg.to_str().unwrap();
    let (s1, s2) = (root.join("s1"), root.join("s2"));
    ok(&["pipeline", c, "--out", s1.to_str().unwrap(), "--shard", "1/2"]);
    ok(&["pipeline", c, "--out", s2.to_str().unwrap(), "--shard", "2/2"]);
    let (a, b) = (s1.to_str().unwrap(), s2.to_str().unwrap());
    // Into one of its own shards.
    let shard_before = snapshot(&s1);
    refused(&["merge", a, b, "--out", a], &["is the shard"]);
    assert_eq!(snapshot(&s1), shard_before);
    // Into a folder a live run holds: refused before a file is copied.
    let live = root.join("live");
    std::fs::create_dir_all(live.join(".odah")).unwrap();
    let lock = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(live.join(".odah/lock"))
        .unwrap();
    lock.lock().unwrap();
    refused(
        &["merge", a, b, "--out", live.to_str().unwrap()],
        &["being written by another odah run"],
    );
    let names: Vec<_> = std::fs::read_dir(&live)
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(
        names,
        vec![std::ffi::OsString::from(".odah")],
        "merge copied into a locked dataset"
    );
    drop(lock);
    // Into a complete dataset of the same configuration but another plan.
    let other = root.join("other");
    ok(&["merge", a, b, "--out", other.to_str().unwrap()]);
    let plan = other.join(".odah/plan.json");
    edit_json(&plan, |p| p["video"] = "mp4".into());
    let other_before = snapshot(&other);
    refused(&["merge", a, b, "--out", other.to_str().unwrap()], &["another plan"]);
    assert_eq!(snapshot(&other), other_before);
    // A refused merge into a new folder leaves no folder behind.
    let fresh = root.join("fresh");
    refused(&["merge", a, "--out", fresh.to_str().unwrap()], &["missing"]);
    assert!(!fresh.exists());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn sizes_from_input_are_bounded_before_allocation() {
    let root = tmp("sizes");
    // A narrow .trc whose header declares 30,000 markers, then short rows:
    // each would be padded to 90,000 missing values (about 14 GB here).
    let n = 30_000;
    let names: Vec<String> = (0..n).map(|i| format!("M{i}\t\t")).collect();
    let xyz: Vec<String> = (0..n).map(|i| format!("X{i}\tY{i}\tZ{i}")).collect();
    let mut trc = format!(
        "PathFileType\t4\t(X/Y/Z)\tw.trc\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\n100\t100\t20000\t{n}\tmm\nFrame#\tTime\t{}\n\t\t{}\n\n",
        names.join("\t"),
        xyz.join("\t")
    );
    for i in 0..20_000 {
        trc.push_str(&format!("{}\t{}\n", i + 1, i as f64 / 100.0));
    }
    let wide = root.join("wide.trc");
    std::fs::write(&wide, trc).unwrap();
    refused(
        &[
            "clean",
            "--trc",
            wide.to_str().unwrap(),
            "--out",
            root.join("c.trc").to_str().unwrap(),
        ],
        &["wide.trc", "more values than the file"],
    );
    assert!(!root.join("c.trc").exists());
    // A synthetic study whose trials would hold billions of frames.
    refused(
        &["synth", "--length", "1e9", "--out", root.join("big").to_str().unwrap()],
        &["length", "frames per trial"],
    );
    refused(
        &["synth", "--rate", "1e9", "--out", root.join("big").to_str().unwrap()],
        &["rate", "frames per trial"],
    );
    assert!(!root.join("big").exists());
    refused(&["bench", "lbs", "--frames", "100000000"], &["--frames", "8192"]);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn eval_does_not_follow_linked_folders() {
    let root = tmp("eval");
    let (pred, truth) = (root.join("pred"), root.join("truth"));
    std::fs::create_dir_all(&pred).unwrap();
    std::fs::create_dir_all(&truth).unwrap();
    let mot =
        "Coordinates\nversion=1\nnRows=2\nnColumns=2\ninDegrees=yes\nendheader\ntime\tknee_angle_r\n0\t10\n0.1\t20\n";
    std::fs::write(pred.join("T01.mot"), mot).unwrap();
    std::fs::write(truth.join("T01.mot"), mot).unwrap();
    // A link to the folder itself, and three that point at each other's parents.
    std::os::unix::fs::symlink(".", pred.join("loop")).unwrap();
    for n in ["a", "b", "c"] {
        std::os::unix::fs::symlink("..", pred.join(n)).unwrap();
    }
    let out = root.join("eval");
    ok(&[
        "eval",
        "--pred",
        pred.to_str().unwrap(),
        "--truth",
        truth.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let trials = std::fs::read_to_string(out.join("mae_trials.csv")).unwrap();
    assert_eq!(trials.lines().count(), 2, "one header and one scored trial:\n{trials}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn nothing_non_finite_is_written_with_exit_0() {
    let root = tmp("nan");
    // Body pose: values that overflow the mesh.
    let j = 24;
    let pose = |betas: f64, angle: f64, transl: f64| {
        let mut poses = vec![[0.0; 3]; j];
        poses[1] = [angle, angle, angle];
        serde_json::json!({"betas": [betas], "poses": [poses], "transl": [[transl, 0.0, 0.0]]}).to_string()
    };
    for (what, p) in [
        ("betas[0]", pose(1e308, 0.0, 0.0)),
        ("poses[0][1]", pose(0.0, 1e200, 0.0)),
        ("transl[0]", pose(0.0, 0.0, 1e308)),
    ] {
        let params = root.join("p.json");
        std::fs::write(&params, p).unwrap();
        let out = root.join("v.npy");
        refused(
            &[
                "body",
                "pose",
                "--params",
                params.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--cpu",
            ],
            &[what, "within"],
        );
        assert!(!out.exists());
    }
    // Scale: a static trial with no data at all.
    let study = root.join("study");
    synth(&study);
    let stat = study.join("P1/P1_static.trc");
    let text = std::fs::read_to_string(&stat).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let nan_rows: Vec<String> = lines[6..]
        .iter()
        .map(|l| {
            let f: Vec<&str> = l.split('\t').collect();
            let mut r = vec![f[0].to_string(), f[1].to_string()];
            r.extend(f[2..].iter().map(|_| "NaN".to_string()));
            r.join("\t")
        })
        .collect();
    let header = lines[..6].join("\n");
    let setup = study.join("P1/P1_scale_setup.xml");
    let model = root.join("scaled.osim");
    for (name, body) in [("all-NaN", nan_rows.join("\n")), ("empty", String::new())] {
        std::fs::write(&stat, format!("{header}\n{body}\n")).unwrap();
        let e = refused(
            &[
                "scale",
                "--setup",
                setup.to_str().unwrap(),
                "--out",
                model.to_str().unwrap(),
            ],
            &["P1_static.trc"],
        );
        assert!(e.contains("nothing to scale"), "{name}: {e}");
        assert!(!model.exists(), "{name}: a model was written");
    }
    std::fs::write(&stat, &text).unwrap();
    // IK: a trial with one frame whose markers are all missing.
    let trial = study.join("P1/T01_normal_locked.trc");
    let text = std::fs::read_to_string(&trial).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let row: Vec<String> = lines[10].split('\t').map(str::to_string).collect();
    lines[10] = [row[0].clone(), row[1].clone()]
        .into_iter()
        .chain(row[2..].iter().map(|_| String::new()))
        .collect::<Vec<_>>()
        .join("\t");
    std::fs::write(&trial, lines.join("\n") + "\n").unwrap();
    // The frame keeps its neighbour's pose; the report lists it and its
    // means leave it out (they were NaN, and null in the JSON).
    let (mot, report) = (root.join("ik.mot"), root.join("ik.json"));
    let o = ok(&[
        "ik",
        "--setup",
        study.join("ik_setup.xml").to_str().unwrap(),
        "--model",
        study.join("generic_skater.osim").to_str().unwrap(),
        "--trc",
        trial.to_str().unwrap(),
        "--out",
        mot.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("1 frame (at ") && e.contains("has no data for any marker"),
        "{e}"
    );
    assert!(!e.contains("NaN mm"), "{e}");
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(r["frames_without_data"].as_array().map(Vec::len), Some(1), "{r}");
    assert!(r["mean_marker_error_rms"].as_f64().is_some_and(f64::is_finite), "{r}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn messages_stay_short_and_name_the_field() {
    let root = tmp("messages");
    // A 2 MB line of TOML: the message quotes a few words of it, not all.
    let cfg = root.join("long.toml");
    std::fs::write(&cfg, format!("[study]\ndir = \"{}\n", "x".repeat(2_000_000))).unwrap();
    let e = dry_run(
        cfg.to_str().unwrap(),
        root.join("a").to_str().unwrap(),
        &["long.toml", "line 2"],
    );
    assert!(e.len() < 1_000, "message of {} bytes", e.len());
    std::fs::write(&cfg, format!("[study]\ndir = \"{}\"\n", "x".repeat(2_000_000))).unwrap();
    let e = dry_run(
        cfg.to_str().unwrap(),
        root.join("a").to_str().unwrap(),
        &["long.toml", "[study] dir"],
    );
    assert!(e.len() < 1_000, "message of {} bytes", e.len());
    // Image sizes past what a device holds name the field, not an allocation.
    synth(&root.join("study"));
    for (extra, want) in [
        ("[cameras]\nwidth = 4000000000\n", "[cameras]"),
        ("[cameras]\nwidth = 16000\nheight = 16000\n", "samples"),
        ("[cameras]\nheight_m = nan\n", "height_m"),
    ] {
        let c = config(&root, extra);
        dry_run(c.to_str().unwrap(), root.join("b").to_str().unwrap(), &[want]);
    }
    // A trial named like a report of its folder.
    let study = root.join("study");
    std::fs::copy(study.join("P1/T01_normal_locked.trc"), study.join("P1/systematic.trc")).unwrap();
    let c = config(&root, "");
    dry_run(
        c.to_str().unwrap(),
        root.join("c").to_str().unwrap(),
        &["systematic.trc", "rename the trial"],
    );
    std::fs::remove_file(study.join("P1/systematic.trc")).unwrap();
    // A subject whose name the two-view scripts would rewrite: they find
    // the second view by replacing `view0` in the whole path.
    let p1 = study.join("P1");
    let odd = study.join("Pview0");
    std::fs::create_dir_all(&odd).unwrap();
    for e in std::fs::read_dir(&p1).unwrap().flatten() {
        let n = e.file_name().to_string_lossy().replace("P1_", "Pview0_");
        if e.file_type().unwrap().is_file() {
            std::fs::copy(e.path(), odd.join(n)).unwrap();
        }
    }
    let c = config(&root, "two_view = true\n");
    dry_run(
        c.to_str().unwrap(),
        root.join("d").to_str().unwrap(),
        &["'Pview0' contains view0", "rename its folder"],
    );
    let _ = std::fs::remove_dir_all(&root);
}
