//! Stage 1 IK on the device (src/ik/gpu.rs: the FK pass's Jacobian outputs
//! and glsl/ik_normals.comp) against the f64 CPU path: the normal equations
//! at random configurations, and whole trials solved both ways.

mod common;

use odah::formats::{osim, trc::Trc};
use odah::kinematics::ik::gpu::{solve_trial_device, DeviceIk};
use odah::kinematics::ik::{self, FrameProblem, IkModel, IkSetup, IkTasks, MarkerTask};
use odah::skeleton::model::{FixedFrame, Marker, Model, MotionType};
use odah::solve::{LmSettings, NormalSource};
use std::path::Path;

fn data(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name)
}

/// Coordinates uniform within every range (locked ones at their default).
fn random_q(model: &Model, rng: &mut common::Rng) -> Vec<f64> {
    model
        .coordinates
        .iter()
        .map(|c| {
            if c.locked {
                c.default_value
            } else {
                let (lo, hi) = (c.range[0].min(c.range[1]), c.range[0].max(c.range[1]));
                rng.uniform(lo, hi)
            }
        })
        .collect()
}

/// Every marker a task with a weight in [0.5, 2).
fn all_marker_tasks(model: &Model, rng: &mut common::Rng) -> IkTasks {
    IkTasks {
        markers: (0..model.markers.len())
            .map(|m| MarkerTask {
                name: model.markers[m].name.clone(),
                model_marker: m,
                weight: rng.uniform(0.5, 2.0),
            })
            .collect(),
        coordinates: vec![],
    }
}

/// Largest |device − f64| over JᵀJ (each entry relative to √(J_ii J_jj)), Jᵀr
/// (relative to each entry's bound) and cost (relative), over `n` random frames whose
/// targets lie 0–3 cm from the model markers, with one in seven missing.
fn worst_relative_error(model: Model, n: usize, seed: u64) -> (f64, f64, f64) {
    let mut rng = common::Rng(seed);
    let ik = IkModel::new(model).unwrap();
    let tasks = all_marker_tasks(&ik.model, &mut rng);
    let ctx = common::gpu();
    let dev = DeviceIk::new(&ctx, &ik, &tasks, true).unwrap();
    let mut batch = dev.batch(n).unwrap();
    let mut qs = Vec::new();
    let mut targets = Vec::new();
    for f in 0..n {
        let q = random_q(&ik.model, &mut rng);
        let pose = ik.prog.pose(&q).unwrap();
        let t: Vec<[f64; 3]> = tasks
            .markers
            .iter()
            .enumerate()
            .map(|(k, t)| {
                if (k + f) % 7 == 3 {
                    return [f64::NAN; 3];
                }
                let p = pose.markers[t.model_marker];
                [
                    p[0] + rng.uniform(-0.03, 0.03),
                    p[1] + rng.uniform(-0.03, 0.03),
                    p[2] + rng.uniform(-0.03, 0.03),
                ]
            })
            .collect();
        qs.push(pose.q);
        targets.push(t);
    }
    let tg: Vec<&[[f64; 3]]> = targets.iter().map(|t| t.as_slice()).collect();
    let got = dev.evaluate(&mut batch, &qs, &tg).unwrap();
    let (mut ejtj, mut ejtr, mut ecost) = (0.0f64, 0.0f64, 0.0f64);
    for (f, eq) in got.iter().enumerate() {
        let mut p = FrameProblem {
            ik: &ik,
            tasks: &tasks,
            targets: &targets[f],
        };
        let want = p.normal_equations(&ik.parameters(&qs[f])).unwrap();
        // Each JᵀJ entry against √(J_ii J_jj), its own scale: distal columns
        // (toes, wrists) are orders of magnitude below the pelvis's.
        let n = want.n;
        for i in 0..n {
            for j in 0..n {
                let scale = (want.jtj[i * n + i] * want.jtj[j * n + j]).sqrt();
                if scale > 0.0 {
                    ejtj = ejtj.max((eq.jtj[i * n + j] - want.jtj[i * n + j]).abs() / scale);
                } else {
                    assert_eq!(eq.jtj[i * n + j], 0.0, "frame {f}: ({i}, {j}) should be 0");
                }
            }
        }
        // Each Jᵀr entry against its Cauchy–Schwarz bound ‖J_i‖‖r‖: the
        // entries themselves are sums with cancellation.
        for i in 0..want.n {
            let bound = (want.jtj[i * want.n + i] * want.cost).sqrt().max(1e-300);
            ejtr = ejtr.max((eq.jtr[i] - want.jtr[i]).abs() / bound);
        }
        ecost = ecost.max((eq.cost - want.cost).abs() / want.cost);
        assert!(
            eq.jtj.iter().chain(&eq.jtr).all(|v| v.is_finite()),
            "frame {f}: non-finite"
        );
    }
    assert_eq!(dev.stats().evaluations, 1);
    assert_eq!(dev.stats().frames, n);
    common::assert_clean(&ctx);
    (ejtj, ejtr, ecost)
}

fn check_normals(name: &str, model: Model, n: usize, seed: u64) {
    let (a, b, c) = worst_relative_error(model, n, seed);
    println!("{name}: {n} frames, max relative |device − f64|: JᵀJ {a:.2e}, Jᵀr {b:.2e}, cost {c:.2e}");
    // f32 on the device: a few hundred ulps of the largest entry at most.
    assert!(a < 1e-4 && b < 1e-4 && c < 1e-4, "{name}: {a:e} {b:e} {c:e}");
}

/// The all-joints model (every joint type, couplers, a lock, splines) with
/// markers on every body, so each joint's axes enter some marker's Jacobian.
fn all_joints_with_markers() -> Model {
    let mut model = osim::read_osim(&data("all_joints.osim")).unwrap();
    let bodies: Vec<String> = model.bodies.iter().map(|b| b.name.clone()).collect();
    for (i, b) in bodies.iter().enumerate().skip(1) {
        for k in 0..2 {
            model.markers.push(Marker {
                name: format!("m_{b}_{k}"),
                frame: FixedFrame {
                    offset_name: None,
                    body: i,
                    translation: [0.0; 3],
                    orientation: [0.0; 3],
                },
                location: [0.05 + 0.1 * k as f64, -0.2 + 0.07 * i as f64, 0.03 - 0.05 * k as f64],
                fixed: false,
            });
        }
    }
    model
}

#[test]
fn device_normal_equations_equal_f64_on_every_joint_type() {
    check_normals("all_joints", all_joints_with_markers(), 67, 11);
}

/// Far from the origin (the free joint's translation at 70–90 m, as on a
/// rink), with a marker fixed on ground: the root shift must keep f32 exact
/// without moving the ground marker (f32 spacing at 80 m is 8 µm).
#[test]
fn device_normal_equations_hold_at_rink_scale_with_a_ground_marker() {
    let mut model = all_joints_with_markers();
    assert!(model.markers.iter().any(|m| m.frame.body == 0), "a marker on ground");
    let c = model.coordinate_index("ft_x").unwrap();
    model.coordinates[c].range = [70.0, 90.0];
    check_normals("all_joints at 80 m", model, 40, 14);
}

#[test]
fn device_normal_equations_equal_f64_on_the_skater_model() {
    use odah::synth::model::{skater_model, Anthropometry, SkateGeometry};
    let m = skater_model(&Anthropometry::default(), &SkateGeometry::default()).unwrap();
    check_normals("skater", m, 40, 12);
}

#[test]
fn device_normal_equations_equal_f64_on_rajagopal() {
    let Some(d) = common::rajagopal() else { return };
    let m = osim::read_osim(&d.join("opensim-4.6/subject_scaled_walk.osim")).unwrap();
    check_normals("rajagopal scaled", m, 64, 13);
}

/// A smooth synthetic trial of the skater model: every free coordinate
/// swinging within a third of its range, markers with 2 mm noise and a few
/// gaps, at 100 Hz.
fn skater_trial(frames: usize) -> (IkModel, Trc, Vec<Vec<f64>>) {
    use odah::synth::model::{skater_model, Anthropometry, SkateGeometry};
    let model = skater_model(&Anthropometry::default(), &SkateGeometry::default()).unwrap();
    let ik = IkModel::new(model).unwrap();
    let mut rng = common::Rng(21);
    let names: Vec<String> = ik.model.markers.iter().map(|m| m.name.clone()).collect();
    let mut trc = Trc::new(names, 100.0, "m", "synthetic.trc");
    let q0 = ik.model.default_coordinates();
    let phase: Vec<f64> = q0.iter().map(|_| rng.uniform(0.0, std::f64::consts::TAU)).collect();
    let mut truth = Vec::new();
    for f in 0..frames {
        let t = f as f64 / 100.0;
        let mut q = q0.clone();
        for &c in &ik.free {
            let co = &ik.model.coordinates[c];
            let (lo, hi) = (co.range[0].min(co.range[1]), co.range[0].max(co.range[1]));
            let amp = if co.motion_type == MotionType::Translational {
                0.3
            } else {
                (hi - lo) / 6.0
            };
            let mid = (q0[c].clamp(lo, hi) + (lo + hi) / 2.0) / 2.0;
            q[c] = (mid + amp * (2.0 * t + phase[c]).sin()).clamp(lo, hi);
        }
        let pose = ik.prog.pose(&q).unwrap();
        let pos: Vec<[f64; 3]> = pose
            .markers
            .iter()
            .enumerate()
            .map(|(m, p)| {
                if (m * 7 + f) % 53 == 0 {
                    [f64::NAN; 3]
                } else {
                    [
                        p[0] + rng.uniform(-0.002, 0.002),
                        p[1] + rng.uniform(-0.002, 0.002),
                        p[2] + rng.uniform(-0.002, 0.002),
                    ]
                }
            })
            .collect();
        trc.push_frame(t, &pos).unwrap();
        truth.push(pose.q);
    }
    (ik, trc, truth)
}

/// Max |device − CPU| over rotational coordinates (deg) and translations (mm),
/// the largest relative excess of the device's objective over the CPU's, and
/// the RMS difference over every rotational coordinate and frame (deg).
fn compare_solutions(ik: &IkModel, a: &ik::TrialSolution, b: &ik::TrialSolution) -> (f64, f64, f64, f64) {
    let (mut deg, mut mm, mut excess) = (0.0f64, 0.0f64, 0.0f64);
    let (mut sq, mut count) = (0.0f64, 0usize);
    for (fa, fb) in a.frames.iter().zip(&b.frames) {
        for (c, co) in ik.model.coordinates.iter().enumerate() {
            let d = (fa.q[c] - fb.q[c]).abs();
            if co.motion_type == MotionType::Translational {
                mm = mm.max(d * 1e3);
            } else {
                deg = deg.max(d.to_degrees());
                sq += d.to_degrees().powi(2);
                count += 1;
            }
        }
        excess = excess.max((fa.cost - fb.cost) / fb.cost);
        assert!(fa.q.iter().all(|v| v.is_finite()));
    }
    (deg, mm, excess, (sq / count.max(1) as f64).sqrt())
}

#[test]
fn device_ik_solves_a_trial_as_the_cpu_does() {
    let (ik, trc, _) = skater_trial(120);
    let mut rng = common::Rng(5);
    let mut tasks = all_marker_tasks(&ik.model, &mut rng);
    for t in &mut tasks.markers {
        t.weight = 1.0;
    }
    let frames: Vec<usize> = (0..trc.num_frames()).collect();
    let settings = LmSettings::default();
    let cpu = ik::solve_trial(&ik, &tasks, &trc, &frames, None, &settings).unwrap();
    let ctx = common::gpu();
    let dev = DeviceIk::new(&ctx, &ik, &tasks, false).unwrap();
    let gpu = solve_trial_device(&dev, &ik, &tasks, &trc, &frames, None, &settings, 16).unwrap();
    let (deg, mm, excess, rms) = compare_solutions(&ik, &gpu, &cpu);
    let st = dev.stats();
    println!(
        "skater trial, {} frames: max |device − CPU| {deg:.2e}° (RMS {rms:.2e}°) / {mm:.2e} mm; objective at most \
         {excess:.2e} above the CPU's; {} submits, {:.1} evaluations per frame",
        frames.len(),
        st.evaluations,
        st.frames as f64 / frames.len() as f64
    );
    assert_eq!(gpu.frames.len(), cpu.frames.len());
    // f32 decides the coordinates the markers barely constrain (this trial
    // swings pro_sup and the wrists through their whole range): there the
    // two may differ by tenths of a degree at an objective within 1e-5.
    assert!(deg < 0.5 && mm < 0.1, "{deg}° {mm} mm");
    assert!(rms < 0.05, "RMS {rms}°");
    assert!(excess < 1e-5, "{excess}");
    // Clamped coordinates stay in range.
    for f in &gpu.frames {
        for (c, co) in ik.model.coordinates.iter().enumerate() {
            if co.clamped && !co.locked {
                let (lo, hi) = (co.range[0].min(co.range[1]), co.range[0].max(co.range[1]));
                assert!(f.q[c] >= lo - 1e-12 && f.q[c] <= hi + 1e-12, "{} out of range", co.name);
            }
        }
    }
    // Same input, same device: same bits (Debug prints every f64 exactly and
    // NaN, the missing markers' residuals, as itself).
    let again = solve_trial_device(&dev, &ik, &tasks, &trc, &frames, None, &settings, 16).unwrap();
    assert_eq!(format!("{again:?}"), format!("{gpu:?}"), "two device solves differ");
    common::assert_clean(&ctx);
}

#[test]
fn device_ik_on_the_walking_trial_matches_the_cpu_path() {
    let Some(d) = common::rajagopal() else { return };
    let os = d.join("opensim-4.6");
    let model = osim::read_osim(&os.join("subject_scaled_walk.osim")).unwrap();
    let ik = IkModel::new(model).unwrap();
    let s = IkSetup::read(&d.join("IK/ik_setup_walk.xml")).unwrap();
    let data = odah::formats::trc::read_trc(&d.join("ExpData/motion_capture_walk.trc")).unwrap();
    let tasks = IkTasks::resolve(&ik, &s.tasks, &data.markers).unwrap();
    let frames = ik::frames_in_range(&data, s.time_range);
    let settings = LmSettings::default();
    let cpu = ik::solve_trial(&ik, &tasks, &data, &frames, None, &settings).unwrap();
    let ctx = common::gpu();
    let dev = DeviceIk::new(&ctx, &ik, &tasks, false).unwrap();
    let gpu = solve_trial_device(
        &dev,
        &ik,
        &tasks,
        &data,
        &frames,
        None,
        &settings,
        odah::kinematics::ik::gpu::DEFAULT_CHUNK,
    )
    .unwrap();
    let (deg, mm, excess, rms) = compare_solutions(&ik, &gpu, &cpu);
    println!(
        "walking trial, {} frames: max |device − CPU| {deg:.3e}° (RMS {rms:.2e}°) / {mm:.3e} mm; objective at most \
         {excess:.2e} above the CPU's",
        frames.len()
    );
    assert!(deg < 0.1, "{deg}°");
    assert!(mm < 0.1, "{mm} mm");
    assert!(excess < 1e-5, "{excess}");
    common::assert_clean(&ctx);
}

#[test]
fn device_ik_rejects_a_mismatched_task_set() {
    let (ik, trc, _) = skater_trial(4);
    let mut rng = common::Rng(1);
    let tasks = all_marker_tasks(&ik.model, &mut rng);
    let ctx = common::gpu();
    let dev = DeviceIk::new(&ctx, &ik, &tasks, false).unwrap();
    let mut fewer = tasks.clone();
    fewer.markers.pop();
    // Reused across trials only for the same model and marker tasks.
    assert!(dev.serves(&ik, &tasks));
    assert!(!dev.serves(&ik, &fewer));
    let mut reweighed = tasks.clone();
    reweighed.markers[0].weight *= 2.0;
    assert!(!dev.serves(&ik, &reweighed));
    let mut other = ik.clone();
    other.prog.markers[0].1[0] += 0.01;
    assert!(!dev.serves(&other, &tasks));
    let frames = [0, 1, 2];
    let e = solve_trial_device(&dev, &ik, &fewer, &trc, &frames, None, &LmSettings::default(), 8)
        .err()
        .unwrap();
    assert!(e.to_string().contains("another model or task set"), "{e}");
    let e = solve_trial_device(&dev, &ik, &tasks, &trc, &[0, 9], None, &LmSettings::default(), 8)
        .err()
        .unwrap();
    assert!(e.to_string().contains("beyond"), "{e}");
    let mut batch = dev.batch(2).unwrap();
    let q = ik.model.default_coordinates();
    let t = vec![[0.0; 3]; tasks.markers.len()];
    assert!(dev
        .evaluate(&mut batch, &[q.clone(), q.clone(), q], &[&t, &t, &t])
        .is_err());
    common::assert_clean(&ctx);
}

/// The device path under abuse, as tests/ik_stress.rs does it for the CPU:
/// random start poses, a third of the markers dropped at random, a
/// gimbal-lock pose (hip flexion at 89° with adduction), and 2 cm marker
/// noise (10× the trial's), all frames stepped in lock step on the device.
/// No NaN, no proposal outside the bounds, the objective never rises across
/// accepted steps, every frame ends below its start in f64, and a frame with
/// no marker at all stays where it started.
#[test]
fn device_ik_under_abuse_never_diverges() {
    use odah::solve::LmState;
    let (ik, _, truth) = skater_trial(8);
    let mut rng = common::Rng(77);
    let mut tasks = all_marker_tasks(&ik.model, &mut rng);
    for t in &mut tasks.markers {
        t.weight = 1.0;
    }
    let ctx = common::gpu();
    let dev = DeviceIk::new(&ctx, &ik, &tasks, false).unwrap();
    let n = 24;
    let mut batch = dev.batch(n).unwrap();
    let hip = ik.model.coordinate_index("hip_flexion_r").unwrap();
    let add = ik.model.coordinate_index("hip_adduction_r").unwrap();
    let b = &ik.bounds;
    let mut starts = Vec::new();
    let mut targets = Vec::new();
    for f in 0..n {
        let mut q = truth[f % truth.len()].clone();
        if f % 3 == 0 {
            q[hip] = 89f64.to_radians();
            q[add] = 25f64.to_radians();
        }
        let pose = ik.prog.pose(&q).unwrap();
        let drop = if f == n - 1 { 1.0 } else { 0.33 };
        targets.push(
            tasks
                .markers
                .iter()
                .map(|t| {
                    if rng.uniform(0.0, 1.0) < drop {
                        return [f64::NAN; 3];
                    }
                    let p = pose.markers[t.model_marker];
                    [0, 1, 2].map(|k| p[k] + rng.uniform(-0.02, 0.02))
                })
                .collect::<Vec<_>>(),
        );
        let mut x: Vec<f64> = (0..ik.free.len())
            .map(|k| {
                let (lo, hi) = (b.lo[k].max(-3.0), b.hi[k].min(3.0));
                rng.uniform(lo, hi)
            })
            .collect();
        b.project(&mut x);
        starts.push(x);
    }
    let tg: Vec<&[[f64; 3]]> = targets.iter().map(|t| t.as_slice()).collect();
    let settings = odah::kinematics::ik::gpu::device_settings(&LmSettings {
        initial_lambda: ik::COLD_START_LAMBDA,
        ..Default::default()
    });
    let mut eval = |xs: &[Vec<f64>]| {
        let qs: Vec<Vec<f64>> = xs.iter().map(|x| ik.coordinates(x)).collect();
        dev.evaluate(&mut batch, &qs, &tg).unwrap()
    };
    let first = eval(&starts);
    let mut states: Vec<LmState> = starts
        .iter()
        .zip(&first)
        .map(|(x, eq)| LmState::new(x.clone(), eq.cost, b, &settings))
        .collect();
    let mut eqs = first;
    let mut last: Vec<f64> = states.iter().map(|s| s.cost).collect();
    for _round in 0..1000 {
        let cands: Vec<Option<Vec<f64>>> = states.iter_mut().zip(&eqs).map(|(s, e)| s.propose(e, b)).collect();
        if cands.iter().all(|c| c.is_none()) {
            break;
        }
        // Frames that ended are evaluated at their solution (their result unused).
        let xs: Vec<Vec<f64>> = cands
            .iter()
            .zip(&states)
            .map(|(c, s)| c.clone().unwrap_or_else(|| s.x.clone()))
            .collect();
        for x in &xs {
            for (k, v) in x.iter().enumerate() {
                assert!(v.is_finite(), "NaN proposal");
                assert!(*v >= b.lo[k] && *v <= b.hi[k], "proposal outside the bounds");
            }
        }
        let got = eval(&xs);
        for (f, ((c, eq), st)) in cands.into_iter().zip(got).zip(&mut states).enumerate() {
            let Some(c) = c else { continue };
            assert!(
                eq.cost.is_finite() && eq.jtr.iter().all(|v| v.is_finite()),
                "frame {f}: NaN"
            );
            if st.update(c, eq.cost) {
                eqs[f] = eq;
            }
            assert!(
                st.cost <= last[f],
                "frame {f}: objective rose from {} to {}",
                last[f],
                st.cost
            );
            last[f] = st.cost;
        }
    }
    for (f, st) in states.iter().enumerate() {
        let p = FrameProblem {
            ik: &ik,
            tasks: &tasks,
            targets: &targets[f],
        };
        let mut p = p;
        let (c0, c1) = (p.cost(&starts[f]).unwrap(), p.cost(&st.x).unwrap());
        if f == n - 1 {
            // No marker at all: nothing to fit, the start comes back unchanged.
            assert_eq!(st.x, starts[f], "frame {f} moved without markers");
            assert_eq!((c0, c1), (0.0, 0.0));
        } else {
            assert!(c1 < c0, "frame {f}: ended at {c1} from {c0}");
        }
        assert_ne!(st.status, odah::solve::Status::Running);
    }
    common::assert_clean(&ctx);
}
