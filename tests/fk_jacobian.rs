//! Analytic marker Jacobian (with the coupler chain rule) against central
//! finite differences of the FK itself.

mod common;

use odah::formats::osim;
use odah::skeleton::{KinematicProgram, Model};

/// Deterministic pseudo-random numbers in [0, 1) (no extra dependency).
fn lcg(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

fn check(model: &Model, configs: usize) -> f64 {
    let prog = KinematicProgram::new(model).unwrap();
    let dependents: Vec<usize> = model.couplers.iter().map(|c| c.dependent).collect();
    let mut seed = 7u64;
    let mut worst = 0.0f64;
    for _ in 0..configs {
        let q: Vec<f64> = model
            .coordinates
            .iter()
            .map(|c| {
                let lo = c.range[0].max(-1.5);
                let hi = c.range[1].min(1.5);
                lo + (hi - lo) * lcg(&mut seed)
            })
            .collect();
        let (pos, jac) = prog.marker_jacobian(&q).unwrap();
        let pose = prog.pose(&q).unwrap();
        for (a, b) in pos.iter().zip(&pose.markers) {
            assert_eq!(a, b, "jacobian positions must equal pose positions");
        }
        let h = 1e-6;
        for k in 0..q.len() {
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[k] += h;
            qm[k] -= h;
            let pp = prog.pose(&qp).unwrap().markers;
            let pm = prog.pose(&qm).unwrap().markers;
            for m in 0..pos.len() {
                for d in 0..3 {
                    let fd = if dependents.contains(&k) || model.coordinates[k].locked {
                        0.0 // overwritten by the coupler or the lock: no effect on FK
                    } else {
                        (pp[m][d] - pm[m][d]) / (2.0 * h)
                    };
                    worst = worst.max((jac[m][k][d] - fd).abs());
                }
            }
        }
    }
    worst
}

#[test]
fn jacobian_matches_finite_differences_all_joint_types() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/all_joints.osim");
    let m = osim::read_osim(&path).unwrap();
    let worst = check(&m, 20);
    println!("all_joints: max |analytic - central FD| = {worst:.3e}");
    assert!(worst < 1e-6, "{worst:e}");
}

#[test]
fn jacobian_matches_finite_differences_rajagopal() {
    let Some(dir) = common::rajagopal() else {
        return;
    };
    let m = osim::read_osim(&dir.join("opensim-4.6/subject_scaled_walk.osim")).unwrap();
    let worst = check(&m, 5);
    println!("rajagopal scaled: max |analytic - central FD| = {worst:.3e}");
    assert!(worst < 1e-6, "{worst:e}");
}
