//! Cleaning: synthetic skating-like trajectories with artefacts injected at
//! known frames (detection, filling, trimming, jitter), the real Rajagopal
//! walking trial (defaults change nothing that is not an artefact), and the
//! systematic-error correction recovering a known marker offset with the real
//! IK on OpenSim's scaled model.

mod common;

use odah::formats::{osim, trc, trc::Trc};
use odah::kinematics::clean::systematic::{correct_markers, correct_subject, SubjectTrial, SystematicConfig};
use odah::kinematics::clean::{clean_subject, clean_trial, CleanConfig};
use std::f64::consts::PI;

const RATE: f64 = 200.0;
const N: usize = 800;

/// Analytic marker path (m) of marker `m` at time `t`: forward skating at
/// 12 m/s with a lateral stroke at 1.3 Hz, a vertical bob at 2.6 Hz and a limb
/// swing, different per marker. Also returns a bound on |p⁗| (m/s⁴).
fn truth(m: usize, t: f64) -> ([f64; 3], f64) {
    let ph = 0.7 * m as f64;
    let (a1, f1) = (0.4, 1.3);
    let (a2, f2) = (0.05, 2.6);
    let (a3, f3) = (0.3, 1.3);
    let w = |f: f64| 2.0 * PI * f;
    let p = [
        12.0 * t + 0.1 * m as f64 + a3 * (w(f3) * t + ph).sin(),
        1.0 + 0.2 * m as f64 + a2 * (w(f2) * t + ph).sin(),
        a1 * (w(f1) * t + 2.0 * ph).sin(),
    ];
    let d4 = (a1 * w(f1).powi(4)).max(a2 * w(f2).powi(4)).max(a3 * w(f3).powi(4));
    (p, d4)
}

fn names(n: usize) -> Vec<String> {
    (0..n).map(|i| format!("M{i}")).collect()
}

/// A synthetic trial in mm.
fn synthetic(n_markers: usize) -> Trc {
    let mut t = Trc::new(names(n_markers), RATE, "mm", "synthetic.trc");
    for f in 0..N {
        let time = f as f64 / RATE;
        let pos: Vec<[f64; 3]> = (0..n_markers)
            .map(|m| {
                let p = truth(m, time).0;
                [p[0] * 1e3, p[1] * 1e3, p[2] * 1e3]
            })
            .collect();
        t.push_frame(time, &pos).unwrap();
    }
    t
}

fn set(t: &mut Trc, f: usize, m: usize, p: [f64; 3]) {
    let i = (f * t.markers.len() + m) * 3;
    t.data[i..i + 3].copy_from_slice(&p);
}

fn gauss(rng: &mut common::Rng) -> f64 {
    let u1 = rng.uniform(1e-12, 1.0);
    let u2 = rng.uniform(0.0, 1.0);
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

#[test]
fn clean_signal_is_left_alone() {
    let t = synthetic(3);
    let (out, rep) = clean_trial(&t, &CleanConfig::default()).unwrap();
    assert_eq!(rep.spikes_removed, 0, "no false positives on a clean signal");
    assert_eq!((rep.trimmed_start, rep.trimmed_end, rep.gaps_found), (0, 0, 0));
    assert!(out == t, "nothing changes");
    for m in &rep.markers {
        assert!(
            m.jitter < 1e-5,
            "{}: jitter {} m on a noiseless signal",
            m.name,
            m.jitter
        );
        assert!(!m.jittery);
    }
}

#[test]
fn injected_spikes_are_found_exactly_and_filled() {
    let mut t = synthetic(3);
    // (frame, marker, displacement in mm): isolated spikes of 8–40 mm in
    // various directions, two in the same marker 5 frames apart.
    let spikes = [
        (100, 0, [30.0, 0.0, 0.0]),
        (105, 0, [0.0, -12.0, 9.0]),
        (333, 1, [0.0, 0.0, 40.0]),
        (512, 2, [-8.0, 6.0, 0.0]),
        (700, 1, [15.0, 15.0, -15.0]),
    ];
    for &(f, m, d) in &spikes {
        let p = t.position(f, m);
        set(&mut t, f, m, [p[0] + d[0], p[1] + d[1], p[2] + d[2]]);
    }
    // A marker jump (ghost) of 1 m: the speed rule.
    let p = t.position(400, 2);
    set(&mut t, 400, 2, [p[0] + 1000.0, p[1], p[2]]);
    let (out, rep) = clean_trial(&t, &CleanConfig::default()).unwrap();
    for m in 0..3 {
        let mut want: Vec<usize> = spikes.iter().filter(|s| s.1 == m).map(|s| s.0).collect();
        want.sort_unstable();
        let r = &rep.markers[m];
        println!(
            "{}: acceleration spikes {:?} (threshold {:.0} m/s²), speed spikes {:?}",
            r.name, r.acceleration_spikes, r.acceleration_threshold, r.speed_spikes
        );
        assert_eq!(r.acceleration_spikes, want, "marker {m}");
        assert_eq!(r.speed_spikes, if m == 2 { vec![400] } else { vec![] });
        assert!(r.gaps.iter().all(|g| g.filled && g.frames == 1));
    }
    assert_eq!(rep.spikes_removed, spikes.len() + 1);
    // Filled from the spline: within 1 µm of the analytic path (a one-frame
    // gap on this signal: h⁴/384·|p⁗| ≈ 5e-8 m).
    let mut worst: f64 = 0.0;
    for &(f, m, _) in spikes.iter().chain([(400, 2, [0.0; 3])].iter()) {
        let p = out.position(f, m);
        let q = truth(m, f as f64 / RATE).0;
        for k in 0..3 {
            worst = worst.max((p[k] * 1e-3 - q[k]).abs());
        }
    }
    println!("largest error at the filled spike frames: {:.3e} m", worst);
    assert!(worst < 1e-6);
}

#[test]
fn gaps_are_filled_cubically_up_to_the_limit_and_longer_ones_stay_missing() {
    let mut t = synthetic(2);
    // max_gap_s 0.05 s at 200 Hz = 10 frames.
    let gaps = [(50usize, 1usize), (120, 4), (300, 10), (450, 11), (600, 30)];
    for &(s, l) in &gaps {
        for f in s..s + l {
            set(&mut t, f, 1, [f64::NAN; 3]);
        }
    }
    let (out, rep) = clean_trial(&t, &CleanConfig::default()).unwrap();
    let r = &rep.markers[1];
    let found: Vec<(usize, usize, bool)> = r.gaps.iter().map(|g| (g.start, g.frames, g.filled)).collect();
    assert_eq!(
        found,
        gaps.iter().map(|&(s, l)| (s, l, l <= 10)).collect::<Vec<_>>(),
        "every gap found with its extent; those up to 10 frames filled"
    );
    assert_eq!((rep.gaps_found, rep.gaps_filled, rep.gaps_left), (5, 3, 2));
    assert_eq!(r.filled_frames, 15);
    assert_eq!(r.missing_after, 41);
    assert_eq!(rep.spikes_removed, 0, "gap edges raise no spike");
    for &(s, l) in &gaps {
        let h = (l + 1) as f64 / RATE;
        let d4 = truth(1, 0.0).1;
        let bound = h.powi(4) / 384.0 * d4;
        let mut err: f64 = 0.0;
        for f in s..s + l {
            let p = out.position(f, 1);
            if l > 10 {
                assert!(p.iter().all(|v| v.is_nan()), "long gap at {s} stays missing");
                continue;
            }
            let q = truth(1, f as f64 / RATE).0;
            for k in 0..3 {
                err = err.max((p[k] * 1e-3 - q[k]).abs());
            }
        }
        if l <= 10 {
            println!("gap {l} frames: max error {err:.3e} m (h⁴/384·|p⁗| = {bound:.3e} m)");
            assert!(err <= 2.0 * bound + 1e-9, "gap {s}+{l}: {err} m > 2 × {bound} m");
        }
    }
    // Untouched markers and frames are bit-identical.
    for f in 0..N {
        assert_eq!(out.position(f, 0), t.position(f, 0));
    }
}

#[test]
fn trimming_is_exact_for_all_or_listed_markers() {
    let mut t = synthetic(3);
    for f in 0..7 {
        set(&mut t, f, 0, [f64::NAN; 3]);
    }
    for f in N - 3..N {
        set(&mut t, f, 1, [f64::NAN; 3]);
    }
    set(&mut t, 2, 2, [f64::NAN; 3]);
    let (out, rep) = clean_trial(&t, &CleanConfig::default()).unwrap();
    assert_eq!((rep.trimmed_start, rep.trimmed_end), (7, 3));
    assert_eq!((rep.frames_in, rep.frames_out, out.num_frames()), (N, N - 10, N - 10));
    assert_eq!(out.times, t.times[7..N - 3].to_vec());
    assert_eq!(out.frame_numbers, t.frame_numbers[7..N - 3].to_vec());
    assert_eq!(out.position(0, 1), t.position(7, 1));
    assert_eq!(
        rep.gaps_found, 0,
        "the one-frame gap of M2 was inside the trimmed start"
    );

    let cfg = CleanConfig {
        trim_markers: Some(vec!["M2".into()]),
        ..Default::default()
    };
    let (out, rep) = clean_trial(&t, &cfg).unwrap();
    assert_eq!((rep.trimmed_start, rep.trimmed_end, out.num_frames()), (0, 0, N));
    let g0 = &rep.markers[0].gaps;
    assert_eq!(g0.len(), 1);
    assert!(g0[0].at_edge && !g0[0].filled && g0[0].start == 0 && g0[0].frames == 7);
    assert!(rep.markers[2].gaps[0].filled);
    assert!(out.position(0, 0)[0].is_nan());
}

#[test]
fn jitter_is_measured_and_flagged() {
    let mut t = synthetic(3);
    let mut rng = common::Rng(7);
    let sig = [0.0, 0.5, 2.0]; // mm
    for f in 0..N {
        for (m, s) in sig.iter().enumerate() {
            let p = t.position(f, m);
            set(
                &mut t,
                f,
                m,
                [
                    p[0] + s * gauss(&mut rng),
                    p[1] + s * gauss(&mut rng),
                    p[2] + s * gauss(&mut rng),
                ],
            );
        }
    }
    let (_, rep) = clean_trial(&t, &CleanConfig::default()).unwrap();
    for (m, s) in sig.iter().enumerate() {
        let r = &rep.markers[m];
        println!(
            "{}: noise {s} mm → jitter {:.4} mm, threshold {:.0} m/s²",
            r.name,
            r.jitter * 1e3,
            r.acceleration_threshold
        );
        if *s > 0.0 {
            assert!((r.jitter * 1e3 / s - 1.0).abs() < 0.1, "estimate within 10 %");
        }
        assert!(
            r.speed_spikes.is_empty() && r.acceleration_spikes.is_empty(),
            "noise is not spikes"
        );
    }
    assert_eq!(rep.jittery_markers, vec!["M2".to_string()]);
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let cfg = CleanConfig::default();
    let empty = Trc::new(names(2), RATE, "mm", "e.trc");
    let e = clean_trial(&empty, &cfg).unwrap_err().to_string();
    assert!(e.contains("empty"), "{e}");

    let mut t = synthetic(2);
    for f in 0..N {
        set(&mut t, f, 1, [f64::NAN; 3]);
    }
    let e = clean_trial(&t, &cfg).unwrap_err().to_string();
    assert!(e.contains("'M1' has no sample"), "{e}");

    let t = synthetic(2);
    for bad in [
        CleanConfig {
            max_speed: 0.0,
            ..Default::default()
        },
        CleanConfig {
            min_spike_acceleration: f64::INFINITY,
            ..Default::default()
        },
        CleanConfig {
            max_gap_s: -0.1,
            ..Default::default()
        },
        CleanConfig {
            trim_markers: Some(vec![]),
            ..Default::default()
        },
    ] {
        let e = clean_trial(&t, &bad).unwrap_err().to_string();
        assert!(e.contains("clean config"), "{e}");
    }
    let e = clean_trial(
        &t,
        &CleanConfig {
            trim_markers: Some(vec!["NOPE".into()]),
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("'NOPE'"), "{e}");

    let mut r = synthetic(2);
    r.data_rate = 0.0;
    assert!(clean_trial(&r, &cfg).is_err());
    let mut u = synthetic(2);
    u.units = "furlongs".into();
    assert!(clean_trial(&u, &cfg).is_err());

    // Tiny trials: no panic, nothing to detect.
    for n in 1..5 {
        let mut s = Trc::new(names(1), RATE, "m", "s.trc");
        for f in 0..n {
            s.push_frame(f as f64 / RATE, &[[f as f64, 0.0, 0.0]]).unwrap();
        }
        let (o, rep) = clean_trial(&s, &cfg).unwrap();
        assert_eq!(o.num_frames(), n);
        assert!(rep.markers[0].jitter.is_nan() || n >= 5);
    }

    let dir = common::Scratch::new("clean-cfg");
    let p = dir.join("c.json");
    std::fs::write(&p, r#"{"max_sped": 3}"#).unwrap();
    let e = CleanConfig::read(&p).unwrap_err().to_string();
    assert!(e.contains("max_sped"), "{e}");
    std::fs::write(&p, r#"{"max_gap_s": 0.1}"#).unwrap();
    let c = CleanConfig::read(&p).unwrap();
    assert_eq!(c.max_gap_s, 0.1);
    assert_eq!(c.max_speed, CleanConfig::default().max_speed);
    std::fs::write(&p, r#"{"max_jitter": -1}"#).unwrap();
    let e = CleanConfig::read(&p).unwrap_err().to_string();
    assert!(e.contains("c.json") && e.contains("max_jitter"), "{e}");
}

#[test]
fn cli_writes_trial_and_report() {
    let dir = common::Scratch::new("clean-cli");
    let mut t = synthetic(2);
    set(&mut t, 0, 0, [f64::NAN; 3]);
    set(&mut t, 300, 1, [f64::NAN; 3]);
    let input = dir.join("in.trc");
    trc::write_trc(&t, &input).unwrap();
    let out = dir.join("sub/out.trc");
    let report = dir.join("report.json");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_odah"))
        .args(["clean", "--trc"])
        .arg(&input)
        .arg("--out")
        .arg(&out)
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("trimmed 1 at the start"), "{err}");
    let c = trc::read_trc(&out).unwrap();
    assert_eq!(c.num_frames(), N - 1);
    assert!(c.position(299, 1).iter().all(|v| v.is_finite()));
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(j["trial"]["trimmed_start"], 1);
    assert_eq!(j["trial"]["gaps_filled"], 1);
    assert_eq!(j["config"]["max_speed"], 30.0);

    let o = std::process::Command::new(env!("CARGO_BIN_EXE_odah"))
        .args(["clean", "--trc", "/nonexistent.trc", "--out"])
        .arg(dir.join("x.trc"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("nonexistent.trc"));
}

#[test]
fn walking_trial_defaults_change_nothing_but_artefacts() {
    let Some(d) = common::rajagopal() else { return };
    let t = trc::read_trc(&d.join("ExpData/motion_capture_walk.trc")).unwrap();
    let (out, rep) = clean_trial(&t, &CleanConfig::default()).unwrap();
    let max_jit = rep.markers.iter().map(|m| m.jitter).fold(0.0, f64::max);
    let med_thr = {
        let mut v: Vec<f64> = rep.markers.iter().map(|m| m.acceleration_threshold).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    println!(
        "walking trial: {} → {} frames, trimmed {}+{}, {} spikes, {} gaps, largest jitter {:.3} mm, \
         median acceleration threshold {:.0} m/s², jittery {:?}",
        rep.frames_in,
        rep.frames_out,
        rep.trimmed_start,
        rep.trimmed_end,
        rep.spikes_removed,
        rep.gaps_found,
        max_jit * 1e3,
        med_thr,
        rep.jittery_markers
    );
    for m in rep
        .markers
        .iter()
        .filter(|m| !m.speed_spikes.is_empty() || !m.acceleration_spikes.is_empty())
    {
        println!(
            "  {}: speed {:?} acceleration {:?}",
            m.name, m.speed_spikes, m.acceleration_spikes
        );
    }
    let to_m = 1e-3;
    let dt = 1.0 / t.data_rate;
    let (mut amax, mut at) = (0.0f64, String::new());
    for (m, name) in t.markers.iter().enumerate() {
        for f in 1..t.num_frames() - 1 {
            let (a, b, c) = (t.position(f - 1, m), t.position(f, m), t.position(f + 1, m));
            let acc = (0..3)
                .map(|k| ((a[k] - 2.0 * b[k] + c[k]) * to_m / (dt * dt)).powi(2))
                .sum::<f64>()
                .sqrt();
            if acc > amax {
                (amax, at) = (acc, format!("{name} frame {f}"));
            }
        }
    }
    println!("  largest |a| in the trial: {amax:.0} m/s² ({at}); threshold floor 400 m/s²");
    assert_eq!((rep.trimmed_start, rep.trimmed_end), (0, 0));
    assert_eq!(rep.spikes_removed, 0, "good data: no spike");
    assert_eq!(rep.gaps_found, 0);
    assert!(rep.jittery_markers.is_empty());
    assert!(out == t, "the cleaned trial is the input");

    // The same trial with 4 cm spikes injected (one where the toe's own
    // acceleration peaks): exactly those are found, and the fills land near
    // the recorded samples.
    let spikes = [
        ("R.Toe", 103usize),
        ("S2", 40),
        ("L.TH1", 150),
        ("R.Wrist", 200),
        ("R.Toe", 180),
    ];
    let mut sp = t.clone();
    for (k, &(name, f)) in spikes.iter().enumerate() {
        let m = t.markers.iter().position(|x| x == name).unwrap();
        let mut p = t.position(f, m);
        p[k % 3] += if k % 2 == 0 { 40.0 } else { -40.0 };
        set(&mut sp, f, m, p);
    }
    let (out, rep) = clean_trial(&sp, &CleanConfig::default()).unwrap();
    assert_eq!(rep.spikes_removed, spikes.len());
    let mut worst: f64 = 0.0;
    for &(name, f) in &spikes {
        let m = t.markers.iter().position(|x| x == name).unwrap();
        assert!(rep.markers[m].acceleration_spikes.contains(&f), "{name} {f}");
        let e = dist3(out.position(f, m), t.position(f, m));
        println!("  {name} frame {f}: fill {e:.2} mm from the recorded sample");
        worst = worst.max(e);
    }
    println!(
        "  injected 40 mm spikes: all {} found, none else; fills within {worst:.2} mm of the recording",
        spikes.len()
    );
    // One frame at 100 Hz is 1 cm of toe travel during push-off; the fill
    // error there is a few mm, elsewhere well under one.
    assert!(worst < 5.0);
}

fn half(t: &Trc, r: std::ops::Range<usize>) -> Trc {
    let nm = t.markers.len();
    let mut h = t.clone();
    h.times = t.times[r.clone()].to_vec();
    h.frame_numbers = t.frame_numbers[r.clone()].to_vec();
    h.data = t.data[r.start * nm * 3..r.end * nm * 3].to_vec();
    h
}

struct Walk {
    model: odah::skeleton::Model,
    tasks: odah::kinematics::ik::TaskSet,
    trc: Trc,
}

fn walk() -> Option<Walk> {
    let d = common::rajagopal()?;
    Some(Walk {
        model: osim::read_osim(&d.join("opensim-4.6/subject_scaled_walk.osim")).unwrap(),
        tasks: odah::kinematics::ik::IkSetup::read(&d.join("IK/ik_setup_walk.xml"))
            .unwrap()
            .tasks,
        trc: trc::read_trc(&d.join("ExpData/motion_capture_walk.trc")).unwrap(),
    })
}

fn halves(t: &Trc) -> Vec<Trc> {
    let n = t.num_frames();
    vec![half(t, 0..n / 2), half(t, n / 2..n)]
}

fn dist3(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

const DELTA: [f64; 3] = [0.015, -0.012, 0.02];

/// The walking motion (odah's IK of the real trial) replayed through the
/// scaled model: every marker agrees with the model by construction, plus
/// 1 mm of noise; then marker `name` is displaced by `delta` in its body frame
/// in every frame. The correction must move exactly that marker by `delta`.
#[test]
fn systematic_correction_recovers_an_offset_on_model_consistent_walking() {
    let Some(w) = walk() else { return };
    let settings = odah::solve::LmSettings::default();
    let sol =
        &odah::kinematics::clean::systematic::solve_trials(&w.model, std::slice::from_ref(&w.trc), &w.tasks, &settings)
            .unwrap()[0];
    let prog = odah::skeleton::KinematicProgram::new(&w.model).unwrap();
    let name = "R.TH2";
    let mi = w.model.markers.iter().position(|m| m.name == name).unwrap();
    let mk = &w.model.markers[mi];
    let mut data = w.trc.clone();
    let mut rng = common::Rng(11);
    for (f, fs) in sol.frames.iter().enumerate() {
        let pose = prog.pose(&fs.q).unwrap();
        for (c, label) in w.trc.markers.iter().enumerate() {
            let Some(j) = w.model.markers.iter().position(|m| &m.name == label) else {
                continue;
            };
            let mut p = pose.markers[j];
            if j == mi {
                let x = pose.bodies[mk.frame.body].compose(&odah::skeleton::Transform::from_translation_xyz(
                    mk.frame.translation,
                    mk.frame.orientation,
                ));
                p = x.apply([
                    mk.location[0] + DELTA[0],
                    mk.location[1] + DELTA[1],
                    mk.location[2] + DELTA[2],
                ]);
            }
            let noisy: Vec<f64> = p.iter().map(|v| (v + 1e-3 * gauss(&mut rng)) * 1e3).collect();
            set(&mut data, f, c, [noisy[0], noisy[1], noisy[2]]);
        }
    }
    let trials = halves(&data);
    let cfg = SystematicConfig::default();

    // One step from given IK solutions (the library's model + trials + IK
    // entry point): only the offset marker is consistent, and it moves by the
    // mean offset that IK left in it.
    let sols = odah::kinematics::clean::systematic::solve_trials(&w.model, &trials, &w.tasks, &settings).unwrap();
    let pairs: Vec<SubjectTrial> = trials
        .iter()
        .zip(&sols)
        .map(|(trc, solution)| SubjectTrial { trc, solution })
        .collect();
    let (stepped, step) = correct_markers(&w.model, &pairs, &cfg).unwrap();
    let consistent: Vec<&str> = step
        .offsets
        .iter()
        .filter(|o| o.consistent)
        .map(|o| o.name.as_str())
        .collect();
    assert_eq!(consistent, vec![name]);
    assert_eq!(step.moved.len(), 1);
    let o = step.offsets.iter().find(|o| o.name == name).unwrap();
    assert_eq!(o.samples, data.num_frames());
    assert_eq!(o.trials, 2);
    assert!(dist3(step.moved[0].moved, o.mean) < 1e-12);
    assert_eq!(
        stepped.markers[mi].location,
        [
            mk.location[0] + o.mean[0],
            mk.location[1] + o.mean[1],
            mk.location[2] + o.mean[2],
        ]
    );

    let t0 = std::time::Instant::now();
    let (fixed, rep) = correct_subject(&w.model, &trials, &w.tasks, &cfg, &settings).unwrap();
    let moved: Vec<&str> = rep.moved.iter().map(|m| m.name.as_str()).collect();
    let first = rep.offsets.iter().find(|o| o.name == name).unwrap();
    let others = rep
        .offsets
        .iter()
        .filter(|o| o.name != name)
        .map(|o| o.mean_norm)
        .fold(0.0, f64::max);
    let mv = &rep
        .moved
        .iter()
        .find(|m| m.name == name)
        .expect("offset marker moved")
        .moved;
    let err = dist3(*mv, DELTA);
    println!(
        "model-consistent walk, δ {:.1} mm on {name}: first IK step saw {:.1} mm (frame spread {:.1} mm); \
         largest other mean offset {:.2} mm; moved {moved:?} after {} IK solves per half in {:.1} s; \
         recovered {:?} m, error {:.3} mm",
        dist3(DELTA, [0.0; 3]) * 1e3,
        first.mean_norm * 1e3,
        first.frame_spread * 1e3,
        others * 1e3,
        rep.ik_iterations,
        t0.elapsed().as_secs_f64(),
        mv,
        err * 1e3
    );
    assert_eq!(moved, vec![name], "only the offset marker moves");
    assert!(err < 1e-3, "δ recovered within 1 mm");
    let back = dist3(
        fixed.markers[mi].location,
        [
            mk.location[0] + DELTA[0],
            mk.location[1] + DELTA[1],
            mk.location[2] + DELTA[2],
        ],
    );
    assert!(back < 1e-3);
    for (a, b) in fixed
        .markers
        .iter()
        .zip(&w.model.markers)
        .filter(|(a, _)| a.name != name)
    {
        assert_eq!(a.location, b.location, "{} untouched", a.name);
    }
}

/// On the real walking data, whose markers already sit up to 4 cm from the
/// model's (those consistent ones move at baseline), an injected offset adds
/// to what the correction does without it: the injected marker moves by δ
/// plus its own baseline correction, every other marker as at baseline.
#[test]
fn systematic_correction_on_real_walking_adds_the_injected_offset() {
    let Some(w) = walk() else { return };
    let settings = odah::solve::LmSettings::default();
    let trials = halves(&w.trc);
    let cfg = SystematicConfig::default();
    let name = "R.TH2";
    let t0 = std::time::Instant::now();
    let (_, base) = correct_subject(&w.model, &trials, &w.tasks, &cfg, &settings).unwrap();
    println!(
        "real walk, baseline ({:.1} s, {} IK solves per half, converged {}, refinements {:?} m): moved {:?}; \
         held (fixed) {:?}",
        t0.elapsed().as_secs_f64(),
        base.ik_iterations,
        base.converged,
        base.refinements,
        base.moved
            .iter()
            .map(|m| format!("{} {:.1} mm", m.name, m.distance * 1e3))
            .collect::<Vec<_>>(),
        base.held_fixed
    );
    for o in &base.offsets {
        println!(
            "  {:10} mean {:5.1} mm, frame spread {:5.1} mm, trial spread {:4.1} mm, consistent {}",
            o.name,
            o.mean_norm * 1e3,
            o.frame_spread * 1e3,
            o.trial_spread * 1e3,
            o.consistent
        );
    }
    assert!(
        base.moved.iter().all(|m| m.name != name),
        "{name} is not consistent at baseline"
    );

    // The injected marker's own baseline correction: the same machinery with
    // only it allowed to move and no threshold.
    let own = SystematicConfig {
        candidates: Some(vec![name.into()]),
        min_offset: 0.0,
        max_relative_spread: 1e9,
        ..Default::default()
    };
    let (_, own_base) = correct_subject(&w.model, &trials, &w.tasks, &own, &settings).unwrap();
    let b = own_base.moved[0].moved;

    let mut bad = w.model.clone();
    let i = bad.markers.iter().position(|m| m.name == name).unwrap();
    assert!(!bad.markers[i].fixed);
    for (l, d) in bad.markers[i].location.iter_mut().zip(DELTA) {
        *l -= d;
    }
    let only = SystematicConfig {
        candidates: Some(vec![name.into()]),
        ..Default::default()
    };
    let (_, one) = correct_subject(&bad, &trials, &w.tasks, &only, &settings).unwrap();
    let m1 = one
        .moved
        .iter()
        .find(|m| m.name == name)
        .expect("the offset marker moved")
        .moved;
    let want = [DELTA[0] + b[0], DELTA[1] + b[1], DELTA[2] + b[2]];
    let err = dist3(m1, want);
    println!(
        "  {name}: own baseline correction {:.1} mm; with δ it moves {:?} m, expected δ + own {:?}: error {:.2} mm",
        dist3(b, [0.0; 3]) * 1e3,
        m1,
        want,
        err * 1e3
    );
    assert!(err < 2e-3);

    let (_, rep) = correct_subject(&bad, &trials, &w.tasks, &cfg, &settings).unwrap();
    assert!(rep.moved.iter().any(|m| m.name == name));
    let mut worst: f64 = 0.0;
    for m in rep.moved.iter().filter(|m| m.name != name) {
        let bm = base
            .moved
            .iter()
            .find(|x| x.name == m.name)
            .map_or([0.0; 3], |x| x.moved);
        worst = worst.max(dist3(m.moved, bm));
    }
    println!(
        "  with δ, every other marker's move within {:.2} mm of its baseline move",
        worst * 1e3
    );
    assert!(worst < 1e-3);
    for m in &base.moved {
        assert!(
            rep.moved.iter().any(|r| r.name == m.name),
            "{} moved at baseline only",
            m.name
        );
    }
}

/// The subject pipeline: each trial cleaned (one with artefacts), then the
/// correction on the cleaned trials, as correct_subject does on the raw ones
/// (the artefacts are removed and the fills are within mm, so the moves agree).
#[test]
fn clean_subject_cleans_each_trial_then_corrects_the_model() {
    let Some(w) = walk() else { return };
    let settings = odah::solve::LmSettings::default();
    let mut trials = halves(&w.trc);
    let c = trials[1].markers.iter().position(|m| m == "L.TH3").unwrap();
    let p = trials[1].position(30, c);
    set(&mut trials[1], 30, c, [p[0], p[1] + 60.0, p[2]]);
    for f in 0..3 {
        set(&mut trials[0], f, c, [f64::NAN; 3]);
    }
    let cfg = SystematicConfig::default();
    let (cleaned, _, rep) =
        clean_subject(&w.model, &trials, &w.tasks, &CleanConfig::default(), &cfg, &settings).unwrap();
    assert_eq!(rep.trials.len(), 2);
    assert_eq!((rep.trials[0].trimmed_start, rep.trials[0].spikes_removed), (3, 0));
    assert_eq!(rep.trials[1].markers[c].acceleration_spikes, vec![30]);
    assert_eq!(cleaned[0].num_frames(), trials[0].num_frames() - 3);
    let (_, direct) = correct_subject(&w.model, &halves(&w.trc), &w.tasks, &cfg, &settings).unwrap();
    let names = |r: &odah::kinematics::clean::systematic::SystematicReport| -> Vec<String> {
        r.moved.iter().map(|m| m.name.clone()).collect()
    };
    assert_eq!(names(&rep.systematic), names(&direct));
    for (a, b) in rep.systematic.moved.iter().zip(&direct.moved) {
        assert!(
            dist3(a.moved, b.moved) < 1e-3,
            "{}: {:?} vs {:?}",
            a.name,
            a.moved,
            b.moved
        );
    }
    let json = serde_json::to_value(&rep).unwrap();
    assert!(json["systematic"]["moved"].as_array().is_some_and(|a| !a.is_empty()));
    assert!(clean_subject(&w.model, &[], &w.tasks, &CleanConfig::default(), &cfg, &settings).is_err());
}

#[test]
fn systematic_bad_input_is_an_error() {
    let Some(w) = walk() else { return };
    let cfg = SystematicConfig::default();
    let s = odah::solve::LmSettings::default();
    assert!(correct_subject(&w.model, &[], &w.tasks, &cfg, &s).is_err());
    let bad = SystematicConfig {
        max_iterations: 0,
        ..Default::default()
    };
    assert!(correct_subject(&w.model, &halves(&w.trc), &w.tasks, &bad, &s).is_err());
    let empty = Trc::new(w.trc.markers.clone(), 100.0, "mm", "e.trc");
    let e = correct_subject(&w.model, &[empty], &w.tasks, &cfg, &s)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no frames"), "{e}");
    let unknown = SystematicConfig {
        candidates: Some(vec!["NOPE".into()]),
        ..Default::default()
    };
    let e = correct_subject(&w.model, &halves(&w.trc), &w.tasks, &unknown, &s)
        .unwrap_err()
        .to_string();
    assert!(e.contains("'NOPE'"), "{e}");
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig {
        cases: 256,
        rng_seed: common::fuzz_seed(),
        ..Default::default()
    })]
    /// Any table (NaN, ±∞, huge or repeated values, 0–3 markers, 0–40
    /// frames, any rate) gives a cleaned trial or an error, never a panic,
    /// and never more frames or missing samples than it had.
    #[test]
    fn clean_trial_never_panics(
        nm in 0usize..4,
        nf in 0usize..40,
        rate in proptest::prop_oneof![proptest::prelude::Just(100.0), proptest::prelude::Just(0.0), 1e-3f64..1e6],
        vals in proptest::collection::vec(
            proptest::prop_oneof![
                -5e3f64..5e3,
                proptest::prelude::Just(f64::NAN),
                proptest::prelude::Just(f64::INFINITY),
                proptest::prelude::Just(1e300),
                proptest::prelude::Just(0.0),
            ],
            0..480,
        ),
    ) {
        let mut t = Trc::new(names(nm), rate, "mm", "p.trc");
        for f in 0..nf {
            let pos: Vec<[f64; 3]> = (0..nm)
                .map(|m| {
                    let i = (f * nm + m) * 3;
                    let g = |k: usize| vals.get(i + k).copied().unwrap_or(1.0);
                    [g(0), g(1), g(2)]
                })
                .collect();
            t.push_frame(f as f64 / rate.max(1e-3), &pos).unwrap();
        }
        if let Ok((out, rep)) = clean_trial(&t, &CleanConfig::default()) {
            proptest::prop_assert!(out.num_frames() <= t.num_frames());
            proptest::prop_assert_eq!(rep.frames_out, out.num_frames());
            for m in &rep.markers {
                proptest::prop_assert!(m.missing_after <= m.missing_frames + m.speed_spikes.len() + m.acceleration_spikes.len());
            }
        }
    }
}
