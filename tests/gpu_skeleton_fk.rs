//! The GPU batch FK pass (glsl/skeleton_fk.comp) against the f64 path: markers,
//! joint centres and body transforms for ≥ 256 frames, under the validation layer.

mod common;

use odah::formats::{mot, osim};
use odah::kinematics::forward;
use odah::skeleton::fk_gpu::{FkOutputs, SkeletonFk};
use odah::skeleton::{KinematicProgram, Model};
use std::path::{Path, PathBuf};

const TOL_M: f64 = 1e-5;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name)
}

/// `n` frames uniform within every coordinate's range, rounded to f32 so that
/// the f64 path sees exactly the device's inputs.
fn random_frames(model: &Model, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = common::Rng(seed);
    (0..n)
        .map(|_| {
            model
                .coordinates
                .iter()
                .map(|c| {
                    let (lo, hi) = (c.range[0].min(c.range[1]), c.range[0].max(c.range[1]));
                    rng.uniform(lo, hi) as f32 as f64
                })
                .collect()
        })
        .collect()
}

#[derive(Debug, Default)]
struct Errors {
    markers: f64,
    centres: f64,
    origins: f64,
    rotations: f64,
    coordinates: f64,
}

fn compare(ctx: &odah::gpu::Context, model: &Model, frames: &[Vec<f64>]) -> Errors {
    let prog = KinematicProgram::new(model).unwrap();
    let fk = SkeletonFk::new(ctx, &prog).unwrap();
    let batch = fk.evaluate(ctx, frames, false).unwrap();
    let (markers, centres, bodies) = (
        batch.read_markers(ctx).unwrap(),
        batch.read_centres(ctx).unwrap(),
        batch.read_bodies(ctx).unwrap(),
    );
    let derived = batch.read_derived(ctx).unwrap();
    let slots = fk.derived_coordinates().to_vec();
    let mut expect_slots: Vec<usize> = prog.locked.iter().map(|l| l.0).collect();
    expect_slots.extend(prog.couplers.iter().map(|c| c.dependent));
    expect_slots.sort();
    expect_slots.dedup();
    let mut got_slots = slots.clone();
    got_slots.sort();
    assert_eq!(
        got_slots, expect_slots,
        "derived slots are the locked and coupled coordinates"
    );
    let (nm, nj, nb) = (fk.num_markers(), fk.num_joints(), fk.num_bodies());
    assert_eq!(
        (nm, nj, nb),
        (model.markers.len(), model.joints.len(), model.bodies.len())
    );
    let d3 = |a: [f32; 3], b: [f64; 3]| (0..3).map(|k| (a[k] as f64 - b[k]).abs()).fold(0.0, f64::max);
    let mut e = Errors::default();
    for (f, q) in frames.iter().enumerate() {
        let pose = prog.pose(q).unwrap();
        for (a, &c) in derived[f].iter().zip(&slots) {
            e.coordinates = e.coordinates.max((*a as f64 - pose.q[c]).abs());
        }
        for (m, p) in pose.markers.iter().enumerate() {
            e.markers = e.markers.max(d3(markers[f * nm + m], *p));
        }
        for (j, p) in pose.joint_centres.iter().enumerate() {
            e.centres = e.centres.max(d3(centres[f * nj + j], *p));
        }
        for (b, t) in pose.bodies.iter().enumerate() {
            let rows = bodies[f * nb + b];
            e.origins = e.origins.max(d3([rows[0][3], rows[1][3], rows[2][3]], t.p));
            for (row, tr) in rows.iter().zip(&t.r) {
                for (a, b) in row.iter().zip(tr) {
                    e.rotations = e.rotations.max((*a as f64 - b).abs());
                }
            }
        }
    }
    e
}

fn check(name: &str, model: &Model, frames: &[Vec<f64>]) {
    let ctx = common::gpu();
    let e = compare(&ctx, model, frames);
    println!(
        "{name}: {} frames (validation layer {}), max |GPU - f64|: {e:?}",
        frames.len(),
        if ctx.validation_enabled() { "on" } else { "off" }
    );
    assert!(e.markers <= TOL_M, "{name}: markers {:e} m", e.markers);
    assert!(e.centres <= TOL_M, "{name}: joint centres {:e} m", e.centres);
    assert!(e.origins <= TOL_M, "{name}: body origins {:e} m", e.origins);
    assert!(e.rotations <= 1e-5, "{name}: body rotations {:e}", e.rotations);
    // Locks and couplers applied on the device: the values FK used, as f64's Pose::q.
    assert!(
        e.coordinates <= 1e-5,
        "{name}: locked/coupled coordinates {:e}",
        e.coordinates
    );
    common::assert_clean(&ctx);
}

#[test]
fn all_joints_model_agrees_with_f64() {
    let model = osim::read_osim(&data("all_joints.osim")).unwrap();
    check("all_joints", &model, &random_frames(&model, 512, 1));
}

/// A comb of pin joints: a chain a1…a5 from ground, then a tooth c_i on each
/// of a1…a4, in that order, so four bodies wait for a later joint at once: the
/// shader's three register slots take three, the fourth is read back from
/// memory. Every path a parent can come by (ground, the last body, a slot,
/// memory) is taken. One more joint has 40-knot functions (a SIMM spline
/// and a piecewise constant one, evaluated on its knots too); q3 is locked
/// at 0.7.
fn comb_model() -> String {
    let body = |n: &str| {
        format!(
            r#"<Body name="{n}"><mass>1</mass><mass_center>0 0 0</mass_center><inertia>0.1 0.1 0.1 0 0 0</inertia></Body>"#
        )
    };
    let pin = |i: usize, parent: &str, child: &str| {
        let pframe = if parent == "ground" {
            "/ground".to_string()
        } else {
            format!("/bodyset/{parent}")
        };
        let o = 0.1 * i as f64;
        // q3 is locked away from 0: the device must use its locked value.
        let (default, locked) = if i == 3 { (0.7, true) } else { (0.0, false) };
        format!(
            r#"<PinJoint name="j{i}"><socket_parent_frame>p{i}</socket_parent_frame><socket_child_frame>c{i}</socket_child_frame>
<coordinates><Coordinate name="q{i}"><default_value>{default}</default_value><range>-2 2</range><clamped>false</clamped><locked>{locked}</locked></Coordinate></coordinates><frames>
<PhysicalOffsetFrame name="p{i}"><socket_parent>{pframe}</socket_parent><translation>0.02 0.3 {o}</translation><orientation>{o} 0.2 -0.1</orientation></PhysicalOffsetFrame>
<PhysicalOffsetFrame name="c{i}"><socket_parent>/bodyset/{child}</socket_parent><translation>-0.01 0.05 0.02</translation><orientation>0.3 -{o} 0.1</orientation></PhysicalOffsetFrame>
</frames></PinJoint>"#
        )
    };
    let joints = [
        ("ground", "a1"),
        ("a1", "a2"),
        ("a2", "a3"),
        ("a3", "a4"),
        ("a4", "a5"),
        ("a4", "c4"),
        ("a3", "c3"),
        ("a2", "c2"),
        ("a1", "c1"),
    ];
    let mut bodies: String = joints.iter().map(|(_, c)| body(c)).collect();
    let mut js: String = joints.iter().enumerate().map(|(i, (p, c))| pin(i, p, c)).collect();
    // A tooth on a5 whose functions have 40 knots: past the shader's 32
    // unrolled knots, so its loop for longer splines runs too.
    let xs: Vec<String> = (0..40).map(|i| format!("{:.3}", -1.9 + 0.1 * i as f64)).collect();
    let ys: Vec<String> = (0..40)
        .map(|i| format!("{:.3}", 0.3 * (0.7 * i as f64).sin()))
        .collect();
    let (xs, ys) = (xs.join(" "), ys.join(" "));
    bodies.push_str(&body("c5"));
    js.push_str(&format!(
        r#"<CustomJoint name="long"><socket_parent_frame>pl</socket_parent_frame><socket_child_frame>cl</socket_child_frame>
<coordinates><Coordinate name="ql"><default_value>0</default_value><range>-2 2</range><clamped>false</clamped><locked>false</locked></Coordinate></coordinates><frames>
<PhysicalOffsetFrame name="pl"><socket_parent>/bodyset/a5</socket_parent><translation>0.01 0.2 0.03</translation><orientation>0.2 0.1 0</orientation></PhysicalOffsetFrame>
<PhysicalOffsetFrame name="cl"><socket_parent>/bodyset/c5</socket_parent><translation>0 0.05 0</translation><orientation>0 0 0.1</orientation></PhysicalOffsetFrame>
</frames><SpatialTransform><TransformAxis name="rotation1"><coordinates>ql</coordinates><axis>0 0 1</axis><SimmSpline name="function"><x>{xs}</x><y>{ys}</y></SimmSpline></TransformAxis><TransformAxis name="rotation2"><coordinates></coordinates><axis>1 0 0</axis><Constant name="function"><value>0</value></Constant></TransformAxis><TransformAxis name="rotation3"><coordinates></coordinates><axis>0 1 0</axis><Constant name="function"><value>0</value></Constant></TransformAxis><TransformAxis name="translation1"><coordinates>ql</coordinates><axis>1 0 0</axis><PiecewiseConstantFunction name="function"><x>{xs}</x><y>{ys}</y></PiecewiseConstantFunction></TransformAxis><TransformAxis name="translation2"><coordinates></coordinates><axis>0 1 0</axis><Constant name="function"><value>0</value></Constant></TransformAxis><TransformAxis name="translation3"><coordinates></coordinates><axis>0 0 1</axis><Constant name="function"><value>0</value></Constant></TransformAxis></SpatialTransform></CustomJoint>"#
    ));
    let markers: String = joints
        .iter()
        .chain(&[("a5", "c5")])
        .map(|(_, c)| {
            format!(
                r#"<Marker name="m_{c}"><socket_parent_frame>/bodyset/{c}</socket_parent_frame><location>0.1 -0.2 0.05</location><fixed>false</fixed></Marker>"#
            )
        })
        .collect();
    format!(
        r#"<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000"><Model name="comb"><gravity>0 -9.80665 0</gravity><Ground name="ground"/>
<BodySet name="bodyset"><objects>{bodies}</objects><groups/></BodySet>
<JointSet name="jointset"><objects>{js}</objects><groups/></JointSet>
<MarkerSet name="markerset"><objects>{markers}</objects><groups/></MarkerSet>
</Model></OpenSimDocument>
"#
    )
}

#[test]
fn branching_tree_agrees_with_f64_with_parents_in_slots_and_memory() {
    let dir = common::Scratch::new("gpu_fk_comb");
    let path = dir.join("comb.osim");
    std::fs::write(&path, comb_model()).unwrap();
    let model = osim::read_osim(&path).unwrap();
    assert_eq!(model.joints.len(), 10);
    let q3 = model.coordinates.iter().find(|c| c.name == "q3").unwrap();
    assert!(q3.locked && q3.default_value == 0.7);
    let mut frames = random_frames(&model, 97, 4);
    // Exactly on knots of the 40-knot functions, beyond the unrolled 32 too.
    let ql = model.coordinates.iter().position(|c| c.name == "ql").unwrap();
    for (i, f) in frames.iter_mut().take(40).enumerate() {
        // The knot as the model file writes it, so f64 and f32 both sit on it.
        f[ql] = format!("{:.3}", -1.9 + 0.1 * i as f64).parse().unwrap();
    }
    check("comb", &model, &frames);
}

#[test]
fn v3_model_agrees_with_f64() {
    let model = osim::read_osim(&data("v3_model.osim")).unwrap();
    check("v3_model", &model, &random_frames(&model, 303, 2));
}

#[test]
fn rajagopal_generic_agrees_with_f64() {
    let Some(dir) = common::rajagopal() else {
        return;
    };
    let model = osim::read_osim(&dir.join("generic_unscaled.osim")).unwrap();
    check("rajagopal generic", &model, &random_frames(&model, 1024, 3));
}

#[test]
fn rajagopal_scaled_agrees_with_f64_at_random_and_ik_frames() {
    let Some(dir) = common::rajagopal() else {
        return;
    };
    let model = osim::read_osim(&dir.join("opensim-4.6/subject_scaled_walk.osim")).unwrap();
    check("rajagopal scaled, random", &model, &random_frames(&model, 1024, 4));
    let motion = mot::read_mot(&dir.join("opensim-4.6/ik_walk_acc1e-08.mot")).unwrap();
    let (_, qs) = forward::motion_to_coordinates(&model, &motion).unwrap();
    let qs: Vec<Vec<f64>> = qs
        .into_iter()
        .map(|q| q.into_iter().map(|v| v as f32 as f64).collect())
        .collect();
    assert!(qs.len() >= 100, "{} IK frames", qs.len());
    check("rajagopal scaled, IK walk", &model, &qs);
}

#[test]
fn the_pass_is_deterministic_and_batches_are_reusable() {
    let model = osim::read_osim(&data("all_joints.osim")).unwrap();
    let prog = KinematicProgram::new(&model).unwrap();
    let ctx = common::gpu();
    let fk = SkeletonFk::new(&ctx, &prog).unwrap();
    let a = random_frames(&model, 257, 5);
    let b = random_frames(&model, 257, 6);
    let first = fk.evaluate(&ctx, &a, false).unwrap().read_raw(&ctx).unwrap();
    let again = fk.evaluate(&ctx, &a, true).unwrap().read_raw(&ctx).unwrap();
    assert_eq!(first, again, "two runs on the same input differ");
    // One batch reused for other frames, then the first ones again.
    let mut batch = fk.batch(&ctx, a.len()).unwrap();
    batch.write_coordinates(&ctx, &b).unwrap();
    fk.run(&ctx, &mut batch, false).unwrap();
    let other = batch.read_raw(&ctx).unwrap();
    assert_ne!(first, other, "different frames gave the same outputs");
    batch.write_coordinates(&ctx, &a).unwrap();
    fk.run(&ctx, &mut batch, true).unwrap();
    assert_eq!(first, batch.read_raw(&ctx).unwrap());
    if ctx.timestamps {
        assert_eq!(batch.timings.len(), 1);
        assert!(batch.timings[0].1 > 0.0);
    }
    // Reading into kept vectors gives what the one-shot reads give, also when
    // a later read is shorter than the vectors' allocation.
    let mut out = FkOutputs::default();
    for n in [a.len(), 100] {
        batch.set_frames(n).unwrap();
        fk.run(&ctx, &mut batch, false).unwrap();
        batch.read_into(&ctx, &mut out).unwrap();
        assert_eq!(out.markers, batch.read_markers(&ctx).unwrap());
        assert_eq!(out.centres, batch.read_centres(&ctx).unwrap());
        assert_eq!(out.bodies, batch.read_bodies(&ctx).unwrap());
        assert_eq!(out.markers.len(), n * fk.num_markers());
    }
    common::assert_clean(&ctx);
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let model = osim::read_osim(&data("all_joints.osim")).unwrap();
    let prog = KinematicProgram::new(&model).unwrap();
    let ctx = common::gpu();
    let fk = SkeletonFk::new(&ctx, &prog).unwrap();
    let n = model.coordinates.len();
    assert!(fk.evaluate(&ctx, &[], false).is_err());
    let e = fk.evaluate(&ctx, &[vec![0.0; n + 1]], false).err().unwrap();
    assert!(e.to_string().contains("coordinate values"), "{e}");
    let batch = fk.batch(&ctx, 2).unwrap();
    assert!(batch.write_coordinates(&ctx, &[vec![0.0; n]]).is_err());
    assert!(fk.batch(&ctx, fk.max_frames_per_batch() + 1).is_err());
    common::assert_clean(&ctx);
}

#[test]
fn bench_fk_reports_time_and_error_side_by_side() {
    let opts = odah::gpu::ContextOptions::default();
    let model = data("all_joints.osim");
    let r = odah::bench::fk::run(&opts, Some(&model), 64, 2).unwrap();
    assert_eq!((r.frames, r.reps, r.model_source.as_str()), (64, 2, "given"));
    assert!(r.max_err_m <= TOL_M && r.max_err_m > 0.0, "max error {:e}", r.max_err_m);
    assert!(r.wall_ms > 0.0 && r.cpu_ms > 0.0 && r.wall_frames_per_s > 0.0);
    assert!(r.wall_ms >= r.dispatch_ms);
    let table = r.table();
    assert!(table.contains("CPU f64") && table.contains("GPU (wall)"), "{table}");
    // Bad input is an error with a message, not a panic.
    assert!(odah::bench::fk::run(&opts, Some(&model), 0, 1).is_err());
    let missing = odah::bench::fk::run(&opts, Some(Path::new("/nonexistent/model.osim")), 8, 1);
    assert!(missing.is_err());
}

#[test]
fn a_nan_coordinate_gives_nan_exactly_where_f64_does() {
    // Missing data arrives as NaN: each coordinate in turn is NaN in one frame.
    let model = osim::read_osim(&data("all_joints.osim")).unwrap();
    let prog = KinematicProgram::new(&model).unwrap();
    let ctx = common::gpu();
    let fk = SkeletonFk::new(&ctx, &prog).unwrap();
    let base = random_frames(&model, 1, 7).remove(0);
    let frames: Vec<Vec<f64>> = (0..model.coordinates.len())
        .map(|c| {
            let mut q = base.clone();
            q[c] = f64::NAN;
            q
        })
        .collect();
    let batch = fk.evaluate(&ctx, &frames, false).unwrap();
    let markers = batch.read_markers(&ctx).unwrap();
    let nm = fk.num_markers();
    let mut nan_markers = 0;
    for (f, q) in frames.iter().enumerate() {
        let pose = prog.pose(q).unwrap();
        for (m, p) in pose.markers.iter().enumerate() {
            let g = markers[f * nm + m];
            for k in 0..3 {
                assert_eq!(
                    (g[k] as f64).is_nan(),
                    p[k].is_nan(),
                    "coordinate {} NaN, marker {m}",
                    model.coordinates[f].name
                );
                if !p[k].is_nan() {
                    assert!((g[k] as f64 - p[k]).abs() <= TOL_M);
                }
            }
            nan_markers += p[0].is_nan() as usize;
        }
    }
    assert!(nan_markers > 0, "no NaN reached a marker");
    common::assert_clean(&ctx);
}
