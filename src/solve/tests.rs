use super::*;

/// Rosenbrock as residuals (10(y−x²), 1−x): minimum 0 at (1, 1).
struct Rosen;
impl NormalSource for Rosen {
    fn n_params(&self) -> usize {
        2
    }
    fn cost(&mut self, x: &[f64]) -> Result<f64> {
        Ok((10.0 * (x[1] - x[0] * x[0])).powi(2) + (1.0 - x[0]).powi(2))
    }
    fn normal_equations(&mut self, x: &[f64]) -> Result<NormalEquations> {
        let r = [10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]];
        let j = [-20.0 * x[0], 10.0, -1.0, 0.0];
        let mut ne = NormalEquations::from_residuals(&r, &j, 2);
        ne.symmetrize();
        Ok(ne)
    }
}

#[test]
fn rosenbrock_converges_and_cost_never_rises() {
    let b = Bounds::unbounded(2);
    let s = LmSettings::default();
    let mut p = Rosen;
    let c0 = p.cost(&[-1.2, 1.0]).unwrap();
    let mut st = LmState::new(vec![-1.2, 1.0], c0, &b, &s);
    let mut last = c0;
    while let Some(c) = st.propose(&p.normal_equations(&st.x.clone()).unwrap(), &b) {
        let cc = p.cost(&c).unwrap();
        st.update(c, cc);
        assert!(st.cost <= last);
        last = st.cost;
    }
    assert_eq!(st.status, Status::Converged);
    assert!(
        (st.x[0] - 1.0).abs() < 1e-9 && (st.x[1] - 1.0).abs() < 1e-9,
        "{:?}",
        st.x
    );
}

/// With `max_step`, no proposal moves a parameter further (the first
/// undamped steps from (-1.2, 1) are longer), and the solve still ends
/// at the minimum.
#[test]
fn max_step_bounds_every_proposal() {
    let b = Bounds::unbounded(2);
    let s = LmSettings {
        max_step: 0.05,
        ..Default::default()
    };
    let mut p = Rosen;
    let start = vec![-1.2, 1.0];
    let c0 = p.cost(&start).unwrap();
    let free = LmState::new(start.clone(), c0, &b, &LmSettings::default())
        .propose(&p.normal_equations(&start).unwrap(), &b)
        .unwrap();
    assert!(free.iter().zip(&start).any(|(a, b)| (a - b).abs() > 0.05));
    let mut st = LmState::new(start, c0, &b, &s);
    while let Some(c) = st.propose(&p.normal_equations(&st.x.clone()).unwrap(), &b) {
        assert!(
            c.iter().zip(&st.x).all(|(a, b)| (a - b).abs() <= 0.05 + 1e-15),
            "{c:?} from {:?}",
            st.x
        );
        let cc = p.cost(&c).unwrap();
        st.update(c, cc);
    }
    assert_eq!(st.status, Status::Converged);
    assert!(
        (st.x[0] - 1.0).abs() < 1e-6 && (st.x[1] - 1.0).abs() < 1e-6,
        "{:?}",
        st.x
    );
}

/// A lower bound active at the minimum: Rosenbrock with x ≥ 1.5 ends on
/// the bound, at (1.5, 2.25), from a start below the unconstrained
/// minimum's valley.
#[test]
fn lower_bound_is_active_at_the_constrained_minimum() {
    let b = Bounds {
        lo: vec![1.5, f64::NEG_INFINITY],
        hi: vec![f64::INFINITY, f64::INFINITY],
    };
    let r = solve(&mut Rosen, vec![2.0, 1.0], &b, &LmSettings::default()).unwrap();
    assert!(
        (r.x[0] - 1.5).abs() < 1e-12 && (r.x[1] - 2.25).abs() < 1e-6,
        "{:?}",
        r.x
    );
}

#[test]
fn bound_is_active_at_the_constrained_minimum() {
    // Minimum of Rosenbrock with x ≤ 0.5 lies on the bound: x = 0.5, y = 0.25.
    let b = Bounds {
        lo: vec![f64::NEG_INFINITY; 2],
        hi: vec![0.5, f64::INFINITY],
    };
    let r = solve(&mut Rosen, vec![-1.2, 1.0], &b, &LmSettings::default()).unwrap();
    assert!(
        (r.x[0] - 0.5).abs() < 1e-12 && (r.x[1] - 0.25).abs() < 1e-9,
        "{:?}",
        r.x
    );
}

#[test]
fn cholesky_solves_and_rejects_indefinite() {
    let mut a = vec![4.0, 2.0, 2.0, 3.0];
    let mut b = vec![2.0, 1.0];
    assert!(cholesky_solve(&mut a, &mut b, 2));
    assert!((b[0] - 0.5).abs() < 1e-15 && b[1].abs() < 1e-15);
    let mut a = vec![1.0, 2.0, 2.0, 1.0];
    assert!(!cholesky_solve(&mut a, &mut [1.0, 1.0], 2));
}

#[test]
fn bad_start_is_an_error_not_a_panic() {
    let b = Bounds::unbounded(2);
    assert!(solve(&mut Rosen, vec![f64::NAN, 0.0], &b, &LmSettings::default()).is_err());
    assert!(solve(&mut Rosen, vec![0.0], &b, &LmSettings::default()).is_err());
    // Either bound of the wrong length alone is an error naming the counts.
    for (lo, hi, counts) in [(1, 2, "1/2"), (2, 1, "2/1"), (2, 3, "2/3")] {
        let b = Bounds {
            lo: vec![f64::NEG_INFINITY; lo],
            hi: vec![f64::INFINITY; hi],
        };
        let e = solve(&mut Rosen, vec![0.0, 0.0], &b, &LmSettings::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("2 start values and {counts} bounds for 2 parameters")),
            "{e}"
        );
    }
}

/// A state at `x` with the default settings and no bounds' effect on it.
fn state(x: &[f64], cost: f64, settings: &LmSettings) -> LmState {
    LmState::new(x.to_vec(), cost, &Bounds::unbounded(x.len()), settings)
}

fn equations(jtj: [f64; 4], jtr: [f64; 2]) -> NormalEquations {
    NormalEquations {
        n: 2,
        jtj: jtj.to_vec(),
        jtr: jtr.to_vec(),
        cost: 10.0,
    }
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs().max(1e-300)
}

/// The step solves (JᵀJ + λ·diag JᵀJ) d = −Jᵀr, worked by hand for a
/// coupled 2×2 system: det = 2.002·8.008 − 1.
#[test]
fn a_proposal_solves_the_damped_normal_equations() {
    let ne = equations([2.0, 1.0, 1.0, 8.0], [1.0, -2.0]);
    let mut st = state(&[0.5, -0.25], 10.0, &LmSettings::default());
    let c = st.propose(&ne, &Bounds::unbounded(2)).unwrap();
    let det = 2.002 * 8.008 - 1.0;
    assert!(close(c[0] - 0.5, -10.008 / det, 1e-14), "{c:?}");
    assert!(close(c[1] + 0.25, 5.004 / det, 1e-14), "{c:?}");
    assert_eq!((st.iterations, st.status), (1, Status::Running));
}

/// For linear residuals the model is the cost, so the predicted decrease
/// of the projected step is the true one.
#[test]
fn the_predicted_decrease_is_exact_for_linear_residuals() {
    let a = [[1.0, 2.0], [-0.5, 3.0], [2.0, -1.0]];
    let y = [1.0, -2.0, 0.5];
    let residuals = |x: &[f64]| -> Vec<f64> { (0..3).map(|i| a[i][0] * x[0] + a[i][1] * x[1] - y[i]).collect() };
    let cost = |x: &[f64]| residuals(x).iter().map(|r| r * r).sum::<f64>();
    let jac: Vec<f64> = a.iter().flatten().copied().collect();
    for hi in [f64::INFINITY, 0.1] {
        let b = Bounds {
            lo: vec![f64::NEG_INFINITY; 2],
            hi: vec![hi, f64::INFINITY],
        };
        let x = [0.0, 0.0];
        let mut ne = NormalEquations::from_residuals(&residuals(&x), &jac, 2);
        ne.symmetrize();
        let mut st = LmState::new(x.to_vec(), cost(&x), &b, &LmSettings::default());
        let c = st.propose(&ne, &b).unwrap();
        if hi.is_finite() {
            assert_eq!(c[0], hi, "the step (0.49, -0.27) is clipped");
        }
        let actual = cost(&x) - cost(&c);
        assert!(
            actual > 0.0 && close(st.predicted, actual, 1e-12),
            "{} vs {actual}",
            st.predicted
        );
    }
}

/// A parameter on a bound that the descent direction −Jᵀr pushes out of
/// the box is held, and the others solve the reduced system (not the full
/// one, clipped afterwards); one that the direction pulls inwards is free.
#[test]
fn parameters_pushed_out_of_the_box_are_held() {
    let jtj = [2.0, 1.0, 1.0, 8.0];
    let s = LmSettings::default();
    let at = |lo: f64, hi: f64| Bounds {
        lo: vec![lo, f64::NEG_INFINITY],
        hi: vec![hi, f64::INFINITY],
    };
    let held = 2.0 / 8.008;
    // On the lower bound, pushed below it; on the upper one, pushed above.
    for (b, g0) in [(at(0.0, 1.0), 1.0), (at(-1.0, 0.0), -1.0)] {
        let mut st = LmState::new(vec![0.0, 0.0], 10.0, &b, &s);
        let c = st.propose(&equations(jtj, [g0, -2.0]), &b).unwrap();
        assert_eq!(c[0], 0.0, "bounds {b:?}");
        assert!(close(c[1], held, 1e-14), "bounds {b:?}: {c:?}");
    }
    // On the lower bound, pulled inwards: the full system.
    let b = at(0.0, 1.0);
    let mut st = LmState::new(vec![0.0, 0.0], 10.0, &b, &s);
    let c = st.propose(&equations(jtj, [-1.0, -2.0]), &b).unwrap();
    let det = 2.002 * 8.008 - 1.0;
    assert!(
        close(c[0], 6.008 / det, 1e-14) && close(c[1], 3.004 / det, 1e-14),
        "{c:?}"
    );
    // On either bound with no gradient along it: free, so the coupling
    // moves it inwards (the full system, not the reduced one).
    for (b, g1) in [(at(0.0, 1.0), 2.0), (at(-1.0, 0.0), -2.0)] {
        let mut st = LmState::new(vec![0.0, 0.0], 10.0, &b, &s);
        let c = st.propose(&equations(jtj, [0.0, g1]), &b).unwrap();
        assert!(
            close(c[0], g1 / det, 1e-14) && close(c[1], -2.002 * g1 / det, 1e-14),
            "bounds {b:?}: {c:?}"
        );
    }
    // Every parameter held: converged, whatever the gradient.
    let b = Bounds {
        lo: vec![0.0, 0.0],
        hi: vec![1.0, 1.0],
    };
    let mut st = LmState::new(vec![0.0, 0.0], 10.0, &b, &s);
    assert!(st.propose(&equations(jtj, [5.0, 5.0]), &b).is_none());
    assert_eq!((st.status, st.iterations), (Status::Converged, 0));
}

/// The gradient rule is inclusive: |Jᵀr|∞ at the tolerance has converged.
#[test]
fn the_gradient_tolerance_is_inclusive() {
    let s = LmSettings {
        gradient_tolerance: 0.5,
        ..Default::default()
    };
    let jtj = [2.0, 1.0, 1.0, 8.0];
    let mut st = state(&[0.0, 0.0], 10.0, &s);
    assert!(st
        .propose(&equations(jtj, [0.5, -0.5]), &Bounds::unbounded(2))
        .is_none());
    assert_eq!(st.status, Status::Converged);
    let mut st = state(&[0.0, 0.0], 10.0, &s);
    assert!(st
        .propose(&equations(jtj, [0.25, -0.5000001]), &Bounds::unbounded(2))
        .is_some());
}

/// A step longer than `max_step` doubles the damping's growth each try:
/// λ = 1e-3·2, ·4, ·8, ·16, ·32 until 10/(1 + λ) ≤ 1, on the sixth try.
#[test]
fn a_step_too_long_is_damped_harder_until_it_fits() {
    let ne = equations([1.0, 0.0, 0.0, 1.0], [-10.0, 0.0]);
    let s = LmSettings {
        max_step: 1.0,
        ..Default::default()
    };
    let mut st = state(&[0.0, 0.0], 10.0, &s);
    let c = st.propose(&ne, &Bounds::unbounded(2)).unwrap();
    let lambda = 1e-3 * 32768.0;
    assert_eq!((st.iterations, st.lambda, st.nu), (6, lambda, 64.0));
    assert!(close(c[0], 10.0 / (1.0 + lambda), 1e-15) && c[1] == 0.0, "{c:?}");
    // With five proposals allowed, it gives up.
    let mut st = state(&[0.0, 0.0], 10.0, &LmSettings { max_iterations: 5, ..s });
    assert!(st.propose(&ne, &Bounds::unbounded(2)).is_none());
    assert_eq!((st.status, st.iterations), (Status::MaxIterations, 5));
    assert!(
        st.propose(&ne, &Bounds::unbounded(2)).is_none(),
        "an ended solve proposes nothing"
    );
}

/// The step limit is inclusive: a step exactly `max_step` long is taken
/// as it is, not damped again.
#[test]
fn a_step_exactly_max_step_long_is_taken() {
    let ne = equations([2.0, 1.0, 1.0, 8.0], [1.0, -2.0]);
    let free = state(&[0.0, 0.0], 10.0, &LmSettings::default())
        .propose(&ne, &Bounds::unbounded(2))
        .unwrap();
    let s = LmSettings {
        max_step: free[0].abs().max(free[1].abs()),
        ..Default::default()
    };
    let mut st = state(&[0.0, 0.0], 10.0, &s);
    assert_eq!(st.propose(&ne, &Bounds::unbounded(2)).unwrap(), free);
    assert_eq!((st.iterations, st.lambda), (1, 1e-3));
}

/// A diagonal entry without curvature is damped by λ·1e-9·max diag, and a
/// system that is not positive definite is retried with more damping:
/// −1 + λ·4e-9 > 0 first at λ = 1e-3·2⁴⁵, the tenth try.
#[test]
fn a_system_without_curvature_is_damped_until_positive_definite() {
    let lambda = 1e-3 * 2f64.powi(45);
    // Either parameter may be the one without curvature (the largest
    // diagonal entry is found wherever it is).
    for (k, jtj, jtr) in [
        (1, [4.0, 0.0, 0.0, -1.0], [0.0, 1.0]),
        (0, [-1.0, 0.0, 0.0, 4.0], [1.0, 0.0]),
    ] {
        let ne = equations(jtj, jtr);
        let mut st = state(&[0.0, 0.0], 10.0, &LmSettings::default());
        let c = st.propose(&ne, &Bounds::unbounded(2)).unwrap();
        assert_eq!((st.iterations, st.lambda), (10, lambda));
        assert!(close(c[k], -1.0 / (-1.0 + lambda * (1e-9 * 4.0)), 1e-14), "{c:?}");
        assert_eq!(c[1 - k], 0.0);
    }
}

/// Nielsen's rule: an accepted step scales λ by max(1/3, 1 − (2ρ − 1)³)
/// with ρ the actual over the predicted decrease (1 when none was
/// predicted), never below 1e-12; a rejected one by ν, which doubles.
#[test]
fn the_damping_follows_the_gain_ratio() {
    let s = LmSettings::default();
    for (predicted, factor) in [
        (2.0, 1.0),
        (1.0, 1.0 / 3.0),
        (4.0, 1.125),
        (0.0, 1.0 / 3.0),
        (-1.0, 1.0 / 3.0),
    ] {
        let mut st = state(&[0.0], 4.0, &s);
        st.predicted = predicted;
        st.nu = 8.0;
        assert!(st.update(vec![1.0], 3.0));
        assert_eq!((st.x.as_slice(), st.cost, st.accepted), ([1.0].as_slice(), 3.0, 1));
        assert!(
            close(st.lambda, 1e-3 * factor, 1e-15),
            "predicted {predicted}: λ {}",
            st.lambda
        );
        assert_eq!((st.nu, st.status), (2.0, Status::Running));
    }
    let mut st = state(
        &[0.0],
        4.0,
        &LmSettings {
            initial_lambda: 1e-12,
            ..s.clone()
        },
    );
    st.predicted = 1.0;
    st.update(vec![1.0], 3.0);
    assert_eq!(st.lambda, 1e-12);
    // Rejected: an equal cost, then a NaN one.
    let mut st = state(&[0.0], 4.0, &s);
    assert!(!st.update(vec![1.0], 4.0));
    assert_eq!((st.lambda, st.nu), (2e-3, 4.0));
    assert!(!st.update(vec![1.0], f64::NAN));
    assert_eq!((st.lambda, st.nu), (8e-3, 8.0));
    assert_eq!((st.x.as_slice(), st.cost, st.accepted), ([0.0].as_slice(), 4.0, 0));
    assert_eq!(st.status, Status::Running);
}

/// The step and cost rules are inclusive, on acceptance and rejection; a
/// damping beyond 1e30 ends the solve.
#[test]
fn the_stopping_rules_are_inclusive() {
    let s = LmSettings {
        step_tolerance: 0.5,
        cost_tolerance: 0.25,
        ..Default::default()
    };
    let run_from = |x: f64, cand: f64, cand_cost: f64, settings: &LmSettings| {
        let mut st = state(&[x], 4.0, settings);
        st.predicted = 1.0;
        st.update(vec![cand], cand_cost);
        st.status
    };
    let run = |step: f64, cand_cost: f64, settings: &LmSettings| run_from(0.0, step, cand_cost, settings);
    assert_eq!(run(0.5, 2.0, &s), Status::Converged, "a step at the tolerance");
    assert_eq!(run(-0.5, 2.0, &s), Status::Converged, "a step back at the tolerance");
    assert_eq!(run(0.6, 2.0, &s), Status::Running);
    assert_eq!(run(0.6, 3.0, &s), Status::Converged, "a decrease of 1/4 of the cost");
    assert_eq!(run(0.6, 2.9, &s), Status::Running);
    assert_eq!(run(0.5, 5.0, &s), Status::Converged, "a rejected step at the tolerance");
    assert_eq!(run(-0.6, 5.0, &s), Status::Running);
    let huge = LmSettings {
        initial_lambda: 1e30,
        ..s.clone()
    };
    assert_eq!(run(0.6, 5.0, &huge), Status::Converged, "λ = 2e30");
    let big = LmSettings {
        initial_lambda: 4e29,
        ..s.clone()
    };
    assert_eq!(run(0.6, 5.0, &big), Status::Running, "λ = 8e29");
    let limit = LmSettings {
        initial_lambda: 5e29,
        ..s.clone()
    };
    assert_eq!(run(0.6, 5.0, &limit), Status::Running, "λ = 1e30 exactly");
    // The step is the distance moved, wherever the parameter stands.
    let from = |x: f64, cand: f64, cand_cost: f64| run_from(x, cand, cand_cost, &s);
    assert_eq!(from(10.0, 10.5, 2.0), Status::Converged, "accepted, 0.5 from 10");
    assert_eq!(from(-10.0, -10.5, 5.0), Status::Converged, "rejected, 0.5 from -10");
    assert_eq!(from(10.0, 10.75, 2.0), Status::Running);
}

#[test]
fn normal_equations_are_the_products_of_the_rows() {
    let j = [1.0, 0.0, 2.0, 0.0, -1.0, 3.0, 0.5, 0.0, 0.0];
    let r = [1.0, -2.0, 4.0];
    let mut ne = NormalEquations::from_residuals(&r, &j, 3);
    ne.symmetrize();
    for a in 0..3 {
        for b in 0..3 {
            let want: f64 = (0..3).map(|i| j[i * 3 + a] * j[i * 3 + b]).sum();
            assert_eq!(ne.jtj[a * 3 + b], want, "JᵀJ[{a}][{b}]");
        }
        let want: f64 = (0..3).map(|i| j[i * 3 + a] * r[i]).sum();
        assert_eq!(ne.jtr[a], want, "Jᵀr[{a}]");
    }
    assert_eq!(ne.cost, 21.0);
    let mut sparse = NormalEquations::zeros(3);
    sparse.add_sparse_row(&[0, 2], &j[0..3], r[0]);
    sparse.add_sparse_row(&[1, 2], &j[3..6], r[1]);
    sparse.add_sparse_row(&[0], &j[6..9], r[2]);
    sparse.symmetrize();
    assert_eq!(sparse, ne);
}

#[test]
fn bounds_clip_into_the_box_and_keep_nan() {
    let b = Bounds {
        lo: vec![-1.0, -1.0, -1.0, -1.0],
        hi: vec![1.0, 1.0, 1.0, 1.0],
    };
    let mut x = [-2.0, 0.5, 3.0, f64::NAN];
    b.project(&mut x);
    assert_eq!(&x[..3], &[-1.0, 0.5, 1.0]);
    assert!(x[3].is_nan(), "a NaN clipped to a bound would look like a real step");
    let mut x = [f64::MAX, f64::NAN];
    Bounds::unbounded(2).project(&mut x);
    assert_eq!(x[0], f64::MAX);
    assert!(x[1].is_nan());
}

#[test]
fn a_solve_ends_after_max_iterations_with_the_best_point() {
    let s = LmSettings {
        max_iterations: 3,
        ..Default::default()
    };
    let start = vec![-1.2, 1.0];
    let r = solve(&mut Rosen, start.clone(), &Bounds::unbounded(2), &s).unwrap();
    assert_eq!((r.status, r.iterations), (Status::MaxIterations, 3));
    assert!(r.accepted >= 1 && r.cost < Rosen.cost(&start).unwrap());
    assert_eq!(r.cost, Rosen.cost(&r.x).unwrap());
}

#[test]
fn cholesky_solves_three_by_three_and_rejects_a_zero_pivot() {
    // A = LLᵀ with L = [[2,0,0],[1,3,0],[-1,2,1]]; x = (1, -1, 2).
    let mut a = vec![4.0, 2.0, -2.0, 2.0, 10.0, 5.0, -2.0, 5.0, 6.0];
    let x = [1.0, -1.0, 2.0];
    let mut b: Vec<f64> = (0..3).map(|i| (0..3).map(|k| a[i * 3 + k] * x[k]).sum()).collect();
    assert!(cholesky_solve(&mut a, &mut b, 3));
    for k in 0..3 {
        assert!((b[k] - x[k]).abs() < 1e-14, "{b:?}");
    }
    assert!(
        !cholesky_solve(&mut [1.0, 1.0, 1.0, 1.0], &mut [1.0, 1.0], 2),
        "a zero pivot"
    );
    assert!(!cholesky_solve(&mut [f64::NAN, 0.0, 0.0, 1.0], &mut [1.0, 1.0], 2));
}
