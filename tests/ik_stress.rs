//! IK under abuse: random start poses, markers dropped at random, a
//! gimbal-lock pose, 10× marker noise. IK must never return NaN, the
//! objective must never increase across accepted steps, clamped coordinates
//! must stay in range, and the analytic normal equations must match the
//! residual Jacobian and finite differences of the cost.

mod common;

use common::Rng;
use odah::formats::{osim, trc};
use odah::kinematics::ik::{FrameProblem, IkModel, IkSetup, IkTasks};
use odah::solve::{LmSettings, LmState, NormalSource, Status};

struct Fixture {
    ik: IkModel,
    tasks: IkTasks,
    frames: Vec<Vec<[f64; 3]>>,
}

fn fixture() -> Option<Fixture> {
    let d = common::rajagopal()?;
    let model = osim::read_osim(&d.join("opensim-4.6/subject_scaled_walk.osim")).unwrap();
    let ik = IkModel::new(model).unwrap();
    let s = IkSetup::read(&d.join("IK/ik_setup_walk.xml")).unwrap();
    let data = trc::read_trc(&d.join("ExpData/motion_capture_walk.trc")).unwrap();
    let tasks = IkTasks::resolve(&ik, &s.tasks, &data.markers).unwrap();
    let cols = tasks.trc_columns(&data);
    let frames = (0..data.num_frames())
        .map(|f| tasks.targets(&data, &cols, f, data.to_metres().unwrap()))
        .collect();
    Some(Fixture { ik, tasks, frames })
}

/// Runs the solver step by step, checking every invariant on the way.
fn checked_solve(fx: &Fixture, targets: &[[f64; 3]], x0: Vec<f64>, label: &str) -> (Vec<f64>, f64, Status) {
    let mut p = FrameProblem {
        ik: &fx.ik,
        tasks: &fx.tasks,
        targets,
    };
    let b = &fx.ik.bounds;
    let settings = LmSettings {
        initial_lambda: odah::kinematics::ik::COLD_START_LAMBDA,
        ..Default::default()
    };
    let mut x0 = x0;
    b.project(&mut x0);
    let c0 = p.cost(&x0).unwrap();
    let mut st = LmState::new(x0, c0, b, &settings);
    let mut last = c0;
    loop {
        let ne = p.normal_equations(&st.x.clone()).unwrap();
        let Some(cand) = st.propose(&ne, b) else { break };
        for (k, v) in cand.iter().enumerate() {
            assert!(v.is_finite(), "{label}: NaN proposal");
            assert!(*v >= b.lo[k] && *v <= b.hi[k], "{label}: proposal outside the bounds");
        }
        let c = p.cost(&cand).unwrap();
        st.update(cand, c);
        assert!(st.cost <= last, "{label}: objective rose from {last} to {}", st.cost);
        assert!(st.cost.is_finite());
        last = st.cost;
    }
    let q = fx.ik.coordinates(&st.x);
    for (i, c) in fx.ik.model.coordinates.iter().enumerate() {
        assert!(q[i].is_finite(), "{label}: {} is NaN", c.name);
        if c.clamped && !c.locked {
            assert!(
                q[i] >= c.range[0] - 1e-12 && q[i] <= c.range[1] + 1e-12,
                "{label}: {} out of range",
                c.name
            );
        }
    }
    (st.x, st.cost, st.status)
}

fn random_pose(fx: &Fixture, rng: &mut Rng) -> Vec<f64> {
    let b = &fx.ik.bounds;
    (0..fx.ik.free.len())
        .map(|k| {
            let (lo, hi) = (b.lo[k].max(-3.0), b.hi[k].min(3.0));
            rng.uniform(lo, hi)
        })
        .collect()
}

#[test]
fn random_starts_and_dropped_markers() {
    let Some(fx) = fixture() else { return };
    let mut rng = Rng(7);
    for trial in 0..12 {
        let f = (trial * 19) % fx.frames.len();
        let mut tg = fx.frames[f].clone();
        if trial % 2 == 1 {
            for t in tg.iter_mut() {
                if rng.uniform(0.0, 1.0) < 0.3 {
                    *t = [f64::NAN; 3];
                }
            }
        }
        let x0 = random_pose(&fx, &mut rng);
        let (_, cost, status) = checked_solve(&fx, &tg, x0, &format!("trial {trial}"));
        assert_ne!(status, Status::Running);
        assert!(cost.is_finite());
    }
    // Every marker missing: nothing to fit, the start is returned unchanged.
    let tg = vec![[f64::NAN; 3]; fx.tasks.markers.len()];
    let x0 = fx.ik.parameters(&fx.ik.model.default_coordinates());
    let (x, cost, _) = checked_solve(&fx, &tg, x0.clone(), "no markers");
    assert_eq!(cost, 0.0);
    assert_eq!(x, x0);
}

#[test]
fn gimbal_lock_pose_and_heavy_noise() {
    let Some(fx) = fixture() else { return };
    let m = &fx.ik.model;
    let mut q = m.default_coordinates();
    let set = |q: &mut Vec<f64>, n: &str, v: f64| q[m.coordinate_index(n).unwrap()] = v;
    set(&mut q, "pelvis_ty", 0.95);
    set(&mut q, "hip_flexion_r", 89.9f64.to_radians());
    set(&mut q, "hip_adduction_r", 25.0f64.to_radians());
    set(&mut q, "knee_angle_r", 60.0f64.to_radians());
    m.apply_couplers(&mut q);
    let pose = fx.ik.prog.pose(&q).unwrap();
    let exact: Vec<[f64; 3]> = fx.tasks.markers.iter().map(|t| pose.markers[t.model_marker]).collect();
    // Exact markers from a pose near gimbal lock: IK recovers them.
    let mut start = q.clone();
    set(&mut start, "hip_flexion_r", 70.0f64.to_radians());
    set(&mut start, "hip_adduction_r", 0.0);
    let (x, cost, _) = checked_solve(&fx, &exact, fx.ik.parameters(&start), "gimbal");
    assert!(cost < 1e-16, "gimbal: residual objective {cost}");
    let qs = fx.ik.coordinates(&x);
    let pr = fx.ik.prog.pose(&qs).unwrap();
    for t in &fx.tasks.markers {
        let (a, b) = (pr.markers[t.model_marker], pose.markers[t.model_marker]);
        assert!((a[0] - b[0]).abs() + (a[1] - b[1]).abs() + (a[2] - b[2]).abs() < 1e-7);
    }
    // 10× the trial's marker RMS (~2 cm) as uniform noise on real data.
    let mut rng = Rng(11);
    for f in [0usize, 100, 200] {
        let tg: Vec<[f64; 3]> = fx.frames[f]
            .iter()
            .map(|p| p.map(|v| v + rng.uniform(-0.2, 0.2)))
            .collect();
        let x0 = fx.ik.parameters(&m.default_coordinates());
        checked_solve(&fx, &tg, x0, &format!("noise frame {f}"));
    }
}

#[test]
fn normal_equations_match_jacobian_and_finite_differences() {
    let Some(fx) = fixture() else { return };
    let mut rng = Rng(3);
    let tg = fx.frames[50].clone();
    let mut p = FrameProblem {
        ik: &fx.ik,
        tasks: &fx.tasks,
        targets: &tg,
    };
    let mut x = random_pose(&fx, &mut rng);
    fx.ik.bounds.project(&mut x);
    let ne = p.normal_equations(&x).unwrap();
    let (r, j) = p.residuals_and_jacobian(&x).unwrap();
    let n = x.len();
    let mut from_j = odah::solve::NormalEquations::from_residuals(&r, &j, n);
    from_j.symmetrize();
    assert!((ne.cost - p.cost(&x).unwrap()).abs() < 1e-12 * ne.cost.max(1.0));
    assert!((ne.cost - from_j.cost).abs() < 1e-12 * ne.cost.max(1.0));
    for k in 0..n {
        assert!((ne.jtr[k] - from_j.jtr[k]).abs() < 1e-10);
        for l in 0..n {
            assert!((ne.jtj[k * n + l] - from_j.jtj[k * n + l]).abs() < 1e-10);
        }
        // d(cost)/dx_k = 2 (Jᵀr)_k, by central differences.
        let h = 1e-6;
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[k] += h;
        xm[k] -= h;
        let fd = (p.cost(&xp).unwrap() - p.cost(&xm).unwrap()) / (2.0 * h);
        assert!(
            (fd - 2.0 * ne.jtr[k]).abs() < 1e-5 * (1.0 + fd.abs()),
            "parameter {k}: finite difference {fd}, analytic {}",
            2.0 * ne.jtr[k]
        );
    }
}

#[test]
fn coordinate_task_pulls_its_coordinate() {
    let Some(fx) = fixture() else { return };
    let d = common::rajagopal().unwrap();
    let mut s = IkSetup::read(&d.join("IK/ik_setup_walk.xml")).unwrap();
    s.tasks
        .coordinates
        .push(odah::kinematics::ik::setup::CoordinateTaskSpec {
            name: "lumbar_rotation".into(),
            apply: true,
            weight: 1e6,
            value: odah::kinematics::ik::CoordinateValue::Manual(0.3),
        });
    let names: Vec<String> = fx.tasks.markers.iter().map(|t| t.name.clone()).collect();
    let tasks = IkTasks::resolve(&fx.ik, &s.tasks, &names).unwrap();
    assert_eq!(tasks.coordinates.len(), 1);
    let (free, _, _) =
        odah::kinematics::ik::solve_cold(&fx.ik, &fx.tasks, &fx.frames[0], &LmSettings::default()).unwrap();
    let (pulled, _, _) =
        odah::kinematics::ik::solve_frame(&fx.ik, &tasks, &fx.frames[0], free.x.clone(), &LmSettings::default())
            .unwrap();
    let c = fx.ik.model.coordinate_index("lumbar_rotation").unwrap();
    let k = fx.ik.free.iter().position(|&i| i == c).unwrap();
    assert!(
        (pulled.x[k] - 0.3).abs() < (free.x[k] - 0.3).abs() * 0.05,
        "{} vs {}",
        pulled.x[k],
        free.x[k]
    );
}
