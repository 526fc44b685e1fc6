//! The synthetic skaters: model, motion, markers and the study round trip
//! through stage 1 (scale → clean → IK → selection).

mod common;

use odah::formats::{mot, osim};
use odah::skeleton::KinematicProgram;
use odah::synth::markers::ArtefactConfig;
use odah::synth::model::{skater_model, Anthropometry, SkateGeometry, MARKERS};
use odah::synth::motion::{generate, included_knee, trunk_angle, ArmCondition, SpeedClass, Technique, TrialSpec};
use odah::synth::study::{write_study, StudyConfig};
use std::path::{Path, PathBuf};

/// A scratch folder (removed when the test passes) and a path inside it that
/// does not exist yet, for writers that must create their folder themselves.
fn tmp(name: &str) -> (common::Scratch, PathBuf) {
    let s = common::Scratch::new(&format!("synth-{name}"));
    let d = s.join("out");
    (s, d)
}

#[test]
fn skater_model_round_trips_and_stands_on_its_blades() {
    let skate = SkateGeometry::default();
    let m = skater_model(&Anthropometry::default(), &skate).unwrap();
    let (_scratch, dir) = tmp("model");
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("skater.osim");
    osim::write_osim(&m, &p).unwrap();
    let back = osim::read_osim(&p).unwrap();
    assert_eq!(back.coordinates.len(), 39);
    assert_eq!(back.markers.len(), MARKERS.len());
    for c in [
        "knee_angle_r_beta",
        "pro_sup_l",
        "wrist_dev_r",
        "subtalar_angle_l",
        "mtp_angle_r",
        "lumbar_rotation",
    ] {
        assert!(back.coordinate_index(c).is_some(), "{c} missing");
    }
    assert_eq!(back.couplers.len(), 2, "the knee beta couplers");
    let pose = KinematicProgram::new(&back)
        .unwrap()
        .pose(&back.default_coordinates())
        .unwrap();
    let pose0 = KinematicProgram::new(&m)
        .unwrap()
        .pose(&m.default_coordinates())
        .unwrap();
    for (a, b) in pose.markers.iter().zip(&pose0.markers) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() < 1e-12, "written model moves a marker");
        }
    }
    for side in ["skate_r", "skate_l"] {
        let b = back.body_index(side).unwrap();
        for e in skate.blade_ends() {
            let y = pose.bodies[b].apply(e)[1];
            assert!(y.abs() < 1e-9, "{side} blade end at {y} m, expected on the ice");
        }
    }
    // Landmarks where a person's are: C7 above the ASISs, shoulders wider
    // than the pelvis, metatarsal markers on the boot above the blade.
    let at = |n: &str| pose.markers[MARKERS.iter().position(|m| *m == n).unwrap()];
    assert!(at("C7")[1] > 1.45 && at("C7")[1] < 1.7, "C7 at {:?}", at("C7"));
    assert!(at("R_SAE")[2] - at("L_SAE")[2] > at("R_IAS")[2] - at("L_IAS")[2]);
    assert!(at("R_FM2")[1] > 0.07 && at("R_FM2")[1] < 0.15);
    // Taller and heavier means longer segments and more mass.
    let tall = skater_model(
        &Anthropometry {
            stature: 1.95,
            mass: 90.0,
            ..Default::default()
        },
        &skate,
    )
    .unwrap();
    let mass = |m: &odah::skeleton::model::Model| m.bodies.iter().map(|b| b.mass).sum::<f64>();
    assert!((mass(&tall) - (90.0 + 2.0 * skate.mass)).abs() < 1e-9);
    assert!(tall.coordinates[4].default_value > m.coordinates[4].default_value);
    assert!(skater_model(
        &Anthropometry {
            stature: 3.0,
            ..Default::default()
        },
        &skate
    )
    .is_err());
}

/// Every speed class on a smallish and a tall skater: the glide posture is
/// in the published ranges, contact blades are on the ice, swinging ones
/// above it, and nothing jumps between frames.
#[test]
fn motion_is_skating_with_blades_on_the_ice() {
    let skate = SkateGeometry::default();
    for a in [
        Anthropometry {
            stature: 1.62,
            mass: 56.0,
            sex: odah::synth::anthro::Sex::Female,
        },
        Anthropometry {
            stature: 1.95,
            mass: 92.0,
            ..Default::default()
        },
    ] {
        let m = skater_model(&a, &skate).unwrap();
        let prog = KinematicProgram::new(&m).unwrap();
        let skates = [m.body_index("skate_r").unwrap(), m.body_index("skate_l").unwrap()];
        let knee = m.coordinate_index("knee_angle_r").unwrap();
        for (i, c) in SpeedClass::ALL.into_iter().enumerate() {
            let spec = TrialSpec {
                technique: Technique::for_class(c),
                arms: [ArmCondition::Locked, ArmCondition::OneArm, ArmCondition::BothArms][i % 3],
                swing_right: i % 2 == 0,
                duration: 2.2,
                rate: 400.0,
                phase: 0.1 * i as f64,
                start_x: 0.0,
            };
            let mo = generate(&m, &skate, &spec).unwrap();
            let glide: Vec<usize> = (0..mo.q.len())
                .filter(|&f| mo.phase[f][0] < 0.8 * spec.technique.glide)
                .collect();
            let mean = |v: Vec<f64>| v.iter().sum::<f64>() / v.len() as f64;
            let k = mean(glide.iter().map(|&f| included_knee(mo.q[f][knee])).collect());
            let t = mean(
                glide
                    .iter()
                    .map(|&f| trunk_angle(&m, &prog.pose(&mo.q[f]).unwrap()).unwrap())
                    .collect(),
            );
            assert!((100.0..=115.0).contains(&k), "{c:?}: glide knee {k:.1}°");
            // Through the whole glide, touch-down included, the knee stays
            // near the published band: the landing leg neither straightens
            // to reach the ice nor bends back once it carries the skater
            // (the generator's landing knee went to 128° before the pelvis
            // height was held), and the pelvis stays low.
            for (f, q) in mo.q.iter().enumerate() {
                if mo.phase[f][0] < spec.technique.glide {
                    let k = included_knee(q[knee]);
                    assert!((97.0..=118.0).contains(&k), "{c:?} frame {f}: glide knee {k:.1}°");
                }
            }
            let ty = m.coordinate_index("pelvis_ty").unwrap();
            let (lo, hi) = mo.q.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), q| {
                (lo.min(q[ty]), hi.max(q[ty]))
            });
            assert!(hi - lo < 0.02, "{c:?}: pelvis height varies {:.1} mm", (hi - lo) * 1e3);
            assert!((15.0..=25.0).contains(&t), "{c:?}: trunk {t:.1}° above horizontal");
            for (f, q) in mo.q.iter().enumerate() {
                let p = prog.pose(q).unwrap();
                for (s, &body) in skates.iter().enumerate() {
                    for e in skate.blade_ends() {
                        let y = p.bodies[body].apply(e)[1];
                        if mo.contact[f][s] {
                            assert!(y.abs() < 1e-4, "{c:?} frame {f}: contact blade at {:.2} mm", y * 1e3);
                        } else {
                            assert!(
                                y > -1e-3,
                                "{c:?} frame {f}: swinging blade {:.2} mm in the ice",
                                y * 1e3
                            );
                        }
                    }
                }
                assert!(mo.contact[f][0] || mo.contact[f][1], "frame {f}: no blade on the ice");
            }
            // Forward speed as asked; steps between frames bounded: at 400 Hz
            // a jump would show as a step that a higher rate does not shrink;
            // 0.04 rad per 2.5 ms is 920 °/s, near the fastest human joint
            // speeds (sprinting), well above a skater's.
            let tx = m.coordinate_index("pelvis_tx").unwrap();
            let v = (mo.q.last().unwrap()[tx] - mo.q[0][tx]) / spec.duration;
            assert!((v - spec.technique.speed).abs() < 0.05, "speed {v}");
            for i in 0..m.coordinates.len() {
                let (f, step) =
                    mo.q.windows(2)
                        .map(|w| (w[1][i] - w[0][i]).abs())
                        .enumerate()
                        .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
                assert!(
                    step < 0.04,
                    "{c:?}: {} steps {step:.3} in one frame ({f}, phase {:?})",
                    m.coordinates[i].name,
                    mo.phase[f]
                );
                let c = &m.coordinates[i];
                if c.clamped {
                    for q in &mo.q {
                        assert!(
                            q[i] >= c.range[0] && q[i] <= c.range[1],
                            "{} = {:.3} outside its range {:?}",
                            c.name,
                            q[i],
                            c.range
                        );
                    }
                }
            }
        }
    }
}

fn rms_by_column(a: &mot::Storage, b: &mot::Storage, skip_rows: usize) -> Vec<(String, f64)> {
    let mut out = vec![];
    for (j, name) in a.labels.iter().enumerate().skip(1) {
        let k = b.column(name).unwrap_or_else(|| panic!("{name} missing"));
        let mut s = 0.0;
        let mut n = 0;
        // Match rows by time.
        for r in 0..a.num_rows() {
            let t = a.row(r)[0];
            let Some(rb) = (0..b.num_rows()).find(|&rb| (b.row(rb)[0] - t).abs() < 1e-6) else {
                continue;
            };
            if r < skip_rows {
                continue;
            }
            let d = a.row(r)[j] - b.row(rb)[k];
            s += d * d;
            n += 1;
        }
        out.push((name.clone(), (s / n.max(1) as f64).sqrt()));
    }
    out
}

/// A study written to a fresh folder, every skater's model scaled.
fn scaled_study(name: &str, cfg: &StudyConfig) -> (common::Scratch, PathBuf, odah::synth::study::Study) {
    let (scratch, dir) = tmp(name);
    let study = write_study(cfg, &dir).unwrap();
    for s in &study.skaters {
        odah::kinematics::scale::run(&dir.join(&s.scale_setup), &Default::default()).unwrap();
    }
    (scratch, dir, study)
}

#[test]
fn round_trip_synth_scale_ik_recovers_the_truth() {
    let cfg = StudyConfig {
        skaters: 2,
        trials: 3,
        rate: 100.0,
        length: 16.0,
        bad_trials: 0,
        artefacts: ArtefactConfig::none(),
        ..Default::default()
    };
    let (_scratch, dir, study) = scaled_study("roundtrip", &cfg);
    let mut worst = (String::new(), 0.0);
    for t in &study.trials {
        let out = dir.join(format!("{}_ik.mot", t.id));
        let model = dir.join(&t.skater).join(format!("{}_scaled.osim", t.skater));
        let opts = odah::kinematics::ik::IkConfig {
            model: Some(model),
            marker_file: Some(dir.join(&t.trc)),
            output_motion: Some(out.clone()),
            ..Default::default()
        };
        odah::kinematics::ik::run(Some(&dir.join("ik_setup.xml")), &opts).unwrap();
        let ik = mot::read_mot(&out).unwrap();
        let truth = mot::read_mot(&dir.join(&t.truth_motion)).unwrap();
        for (name, rms) in rms_by_column(&ik, &truth, 0) {
            // Angles in degrees; translations in metres (limit 0.5 mm).
            let limit = if name.ends_with("_tx") || name.ends_with("_ty") || name.ends_with("_tz") {
                5e-4
            } else {
                0.5
            };
            assert!(rms <= limit, "{} {name}: RMS {rms:.4} > {limit}", t.id);
            if !name.starts_with("pelvis_t") && rms > worst.1 {
                worst = (format!("{} {name}", t.id), rms);
            }
        }
    }
    eprintln!("round trip: worst coordinate RMS {:.4}° ({})", worst.1, worst.0);
}

#[test]
fn selection_rejects_the_bad_trials_and_keeps_the_rest() {
    let cfg = StudyConfig {
        skaters: 2,
        trials: 8,
        rate: 100.0,
        length: 24.0,
        bad_trials: 3,
        seed: 7,
        ..Default::default()
    };
    let (_scratch, dir, study) = scaled_study("select", &cfg);
    let mut totals = vec![];
    for s in &study.skaters {
        let mut trcs = vec![];
        for t in study.trials.iter().filter(|t| t.skater == s.id) {
            let raw = odah::formats::trc::read_trc(&dir.join(&t.trc)).unwrap();
            let (clean, _) = odah::kinematics::clean::clean_trial(&raw, &Default::default()).unwrap();
            let p = dir.join(format!("{}_clean.trc", t.id));
            odah::formats::trc::write_trc(&clean, &p).unwrap();
            trcs.push(p);
        }
        let model = dir.join(&s.id).join(format!("{}_scaled.osim", s.id));
        let sel = odah::kinematics::select::run(
            &model,
            Some(&dir.join("ik_setup.xml")),
            &trcs,
            &dir.join("sel").join(&s.id),
            Default::default(),
            None,
        )
        .unwrap();
        // The device path decides every trial the same way, at the same RMSE.
        let on_device = odah::kinematics::select::run(
            &model,
            Some(&dir.join("ik_setup.xml")),
            &trcs,
            &dir.join("sel_gpu").join(&s.id),
            Default::default(),
            Some(&odah::gpu::ContextOptions::default()),
        )
        .unwrap();
        assert_eq!(sel.trials.len(), on_device.trials.len());
        let truth = study.trials.iter().filter(|t| t.skater == s.id);
        for ((a, b), t) in sel.trials.iter().zip(&on_device.trials).zip(truth) {
            assert_eq!(
                a.decision.passed,
                b.decision.passed,
                "{}: CPU and device disagree",
                a.trial.display()
            );
            // A deliberately bad trial can be ill-posed (swapped pelvis
            // labels leave two poses equally good over a section): the
            // paths' rounding may settle in either, so only the decision
            // must agree there (18.13 against 18.70 mm seen).
            let d = (a.decision.total_rmse - b.decision.total_rmse).abs();
            assert!(
                t.bad || d < 5e-5,
                "{}: total RMSE CPU {} device {}",
                a.trial.display(),
                a.decision.total_rmse,
                b.decision.total_rmse
            );
        }
        for (row, t) in sel.trials.iter().zip(study.trials.iter().filter(|t| t.skater == s.id)) {
            assert_eq!(
                row.decision.passed,
                !t.bad,
                "{} (bad: {}, {:?}): total {:.2} cm, violations {:?}",
                t.id,
                t.bad,
                t.artefacts.defect_detail,
                row.decision.total_rmse * 100.0,
                row.decision
                    .violations
                    .iter()
                    .map(|v| (&v.marker, v.rmse))
                    .collect::<Vec<_>>()
            );
            if row.decision.passed {
                totals.push(row.decision.total_rmse);
            }
        }
    }
    let mean = totals.iter().sum::<f64>() / totals.len() as f64;
    eprintln!(
        "kept trials' total RMSE (cm): {:?}, mean {:.3}",
        totals.iter().map(|t| t * 100.0).collect::<Vec<_>>(),
        mean * 100.0
    );
    // The method's kept trials: 0.85–1.51 cm, 1.092 cm over all.
    assert!(
        (0.009..=0.0125).contains(&mean),
        "mean total RMSE {mean} m, the method reports 1.092 cm"
    );
    for t in totals {
        assert!(
            (0.0085..=0.015).contains(&t),
            "kept trial total RMSE {t} m, the method's 0.85–1.51 cm"
        );
    }
}

/// IK straight on raw trials (ragged starts, gaps, spikes, soft-tissue
/// artefact; not cleaned): both paths stay on the skater. Before the solve
/// began at the best-observed frame, a cold start on a first frame that saw a
/// few markers carried a wrong pose (an arm flipped) through three of these
/// six trials on the CPU path: total RMSE 38–70 mm against 9–10 on the device.
#[test]
fn ik_on_raw_trials_starts_where_the_markers_are() {
    let cfg = StudyConfig {
        skaters: 1,
        trials: 6,
        bad_trials: 2,
        seed: 7,
        ..Default::default()
    };
    let (_scratch, dir, study) = scaled_study("raw-ik", &cfg);
    let mut late_anchors = 0;
    for t in &study.trials {
        let model = dir.join(&t.skater).join(format!("{}_scaled.osim", t.skater));
        let run = |gpu: bool| {
            let opts = odah::kinematics::ik::IkConfig {
                model: Some(model.clone()),
                marker_file: Some(dir.join(&t.trc)),
                output_motion: Some(dir.join(format!("{}_{gpu}.mot", t.id))),
                errors_file: Some(dir.join(format!("{}_{gpu}.sto", t.id))),
                gpu: gpu.then(odah::gpu::ContextOptions::default),
                ..Default::default()
            };
            odah::kinematics::ik::run(Some(&dir.join("ik_setup.xml")), &opts).unwrap()
        };
        let (cpu, dev) = (run(false), run(true));
        let trc = odah::formats::trc::read_trc(&dir.join(&t.trc)).unwrap();
        let first_full = (0..trc.num_frames())
            .position(|f| (0..trc.markers.len()).all(|c| trc.position(f, c).iter().all(|v| v.is_finite())));
        late_anchors += usize::from(first_full != Some(0));
        eprintln!(
            "{} (bad: {}): total RMSE CPU {:.2} mm, device {:.2} mm",
            t.id,
            t.bad,
            cpu.total_rmse * 1e3,
            dev.total_rmse * 1e3
        );
        assert!(
            (cpu.total_rmse - dev.total_rmse).abs() < 1e-4,
            "{}: CPU {} m, device {} m",
            t.id,
            cpu.total_rmse,
            dev.total_rmse
        );
        if !t.bad {
            assert!(
                cpu.total_rmse < 0.015,
                "{}: raw-trial total RMSE {} m",
                t.id,
                cpu.total_rmse
            );
        }
    }
    // The property is only tested if trials start with markers missing.
    assert!(late_anchors >= 3, "{late_anchors} trials start without every marker");
}

fn tree_bytes(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    common::files_under(dir)
        .into_iter()
        .map(|p| (p.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&p).unwrap()))
        .collect()
}

#[test]
fn same_seed_same_files_other_seed_other_files() {
    let cfg = StudyConfig {
        skaters: 2,
        trials: 3,
        rate: 60.0,
        length: 8.0,
        bad_trials: 1,
        ..Default::default()
    };
    let ((_sa, a), (_sb, b), (_sc, c)) = (tmp("det-a"), tmp("det-b"), tmp("det-c"));
    write_study(&cfg, &a).unwrap();
    write_study(&cfg, &b).unwrap();
    write_study(&StudyConfig { seed: 2, ..cfg.clone() }, &c).unwrap();
    let (ta, tb, tc) = (tree_bytes(&a), tree_bytes(&b), tree_bytes(&c));
    assert!(ta.len() > 10);
    assert_eq!(ta, tb, "same seed must give identical files");
    assert_ne!(ta, tc);
    // A second run into a non-empty folder refuses instead of overwriting.
    assert!(write_study(&cfg, &a).is_err());
}

#[test]
fn lock_arms_puts_the_hands_behind_the_back() {
    let (_scratch, dir) = tmp("lock");
    let cfg = StudyConfig {
        skaters: 1,
        trials: 1,
        rate: 50.0,
        length: 8.0,
        bad_trials: 0,
        artefacts: ArtefactConfig::none(),
        ..Default::default()
    };
    let study = write_study(&cfg, &dir).unwrap();
    let t = &study.trials[0];
    let model_path = dir.join(&study.skaters[0].truth_model);
    let out = dir.join("locked.mot");
    let trc = dir.join("locked.trc");
    let n = odah::synth::augment::lock_arms(&model_path, &dir.join(&t.truth_motion), &out, Some(&trc)).unwrap();
    let m = osim::read_osim(&model_path).unwrap();
    let series = odah::kinematics::ik::CoordinateSeries::read(&out, &m).unwrap();
    let before = odah::kinematics::ik::CoordinateSeries::read(&dir.join(&t.truth_motion), &m).unwrap();
    assert_eq!(series.q.len(), n);
    let prog = KinematicProgram::new(&m).unwrap();
    let (torso, hands) = (
        m.body_index("torso").unwrap(),
        [m.body_index("hand_r").unwrap(), m.body_index("hand_l").unwrap()],
    );
    let knee = m.coordinate_index("knee_angle_l").unwrap();
    for (q, q0) in series.q.iter().zip(&before.q) {
        assert!((q[knee] - q0[knee]).abs() < 1e-9, "legs must not change");
        let p = prog.pose(q).unwrap();
        for h in hands {
            let w = p.bodies[torso].inverse().apply(p.bodies[h].p);
            assert!(
                w[0] < -0.1 && w[1] < 0.25 && w[2].abs() < 0.12,
                "wrist at {w:?} in the torso frame, expected on the lower back"
            );
        }
    }
    assert_eq!(odah::formats::trc::read_trc(&trc).unwrap().num_frames(), n);
}

#[test]
fn bad_study_config_is_refused_with_a_reason() {
    let (_scratch, dir) = tmp("bad");
    let e = write_study(
        &StudyConfig {
            trials: 2,
            bad_trials: 3,
            ..Default::default()
        },
        &dir,
    )
    .unwrap_err();
    assert!(e.to_string().contains("bad trials"), "{e}");
    assert!(!dir.exists(), "nothing may be left behind");
}
