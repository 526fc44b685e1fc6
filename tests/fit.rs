//! Stage 2: every Jacobian against finite differences, the device pass
//! against the f64 CPU reference, and the fit end to end on a synthetic
//! skater.

mod common;

use odah::fit::layout::Resolved;
use odah::fit::shape::ShapeProblem;
use odah::fit::solver::{fit_frames, CpuNormals, DataNormals};
use odah::fit::stage::synthetic_trial;
use odah::fit::{self, gpu::GpuNormals, FitSettings, ShapeOptions, SkeletonFrames, TrialProblem};
use odah::solve::NormalSource;
use std::sync::OnceLock;

struct Setup {
    body: odah::body::BodyModel,
    model: odah::skeleton::model::Model,
    subject: fit::SubjectFit,
    tp: TrialProblem,
}

/// One synthetic skater fitted once for all tests (the shape fit is the slow part).
fn setup() -> &'static Setup {
    static S: OnceLock<Setup> = OnceLock::new();
    S.get_or_init(|| {
        let (model, _, qs) = synthetic_trial(96, 240.0).unwrap();
        let body = odah::body::default_body(&Default::default());
        let stand = SkeletonFrames::new(&model, &[model.default_coordinates()]).unwrap();
        let subject = fit::fit_subject(&body, &model, &stand, 0, &ShapeOptions::default()).unwrap();
        let sk = SkeletonFrames::new(&model, &qs).unwrap();
        let tp = TrialProblem::new(&body, &subject, &sk).unwrap();
        Setup {
            body,
            model,
            subject,
            tp,
        }
    })
}

/// The pose fit on the CPU (f64) from the first guess.
fn cpu_fit(tp: &TrialProblem, st: &FitSettings) -> Vec<odah::fit::FrameFit> {
    fit_frames(
        &mut CpuNormals { data: &tp.data },
        &tp.data.cols,
        tp.root,
        tp.x0.clone(),
        st,
        &mut |_, _| {},
    )
    .unwrap()
}

/// A point away from the first guess, so no derivative is evaluated at a
/// special configuration.
fn perturbed(x: &[f64], k: usize) -> Vec<f64> {
    x.iter()
        .enumerate()
        .map(|(i, v)| v + 0.05 * (((i * 7919 + k * 104729) % 97) as f64 / 97.0 - 0.5))
        .collect()
}

#[test]
fn pose_jacobian_matches_central_differences() {
    let s = setup();
    let d = &s.tp.data;
    let n = d.cols.len();
    for f in [0, 40, 95] {
        let x = perturbed(&s.tp.x0[f], f);
        let (_, jac) = d.residuals(f, &x, true);
        let m = jac.len() / n;
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for c in 0..n {
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[c] += h;
            xm[c] -= h;
            let (rp, _) = d.residuals(f, &xp, false);
            let (rm, _) = d.residuals(f, &xm, false);
            for r in 0..m {
                let fd = (rp[r] - rm[r]) / (2.0 * h);
                worst = worst.max((fd - jac[r * n + c]).abs());
            }
        }
        assert!(
            worst < 1e-7,
            "frame {f}: analytic vs central difference off by {worst:e}"
        );
    }
}

#[test]
fn shape_jacobian_matches_central_differences() {
    let s = setup();
    let res = Resolved::new(&s.body, s.subject.layout.clone()).unwrap();
    let stand = SkeletonFrames::new(&s.model, &[s.model.default_coordinates()]).unwrap();
    let targets = stand.targets(&s.subject.layout, 0).unwrap();
    let weights = res.weights();
    let cols = s.tp.data.cols.clone();
    let vol = fit::shape::VolumeTerm {
        target: 0.07,
        weight: 0.02,
        faces: s.body.faces.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
    };
    let mut prob = ShapeProblem::new(&s.body, &res, cols.clone(), targets, weights, 0.003, 0.002, Some(vol));
    // The stature term too (crown to soles of the shaped rest mesh).
    prob.stature = Some(fit::shape::StatureTerm {
        target: 1.8,
        weight: 1.0,
        verts: (0..s.body.num_verts).collect(),
    });
    let mut x = cols.pack(&s.subject.static_theta, s.subject.static_t);
    x.extend(s.subject.betas.iter().map(|b| b + 0.1));
    let x = perturbed(&x, 3);
    let nt = x.len();
    let (_, jac) = prob.residuals(&x, true);
    let m = jac.len() / nt;
    let h = 1e-6;
    let mut worst: f64 = 0.0;
    for c in 0..nt {
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[c] += h;
        xm[c] -= h;
        let (rp, _) = prob.residuals(&xp, false);
        let (rm, _) = prob.residuals(&xm, false);
        for r in 0..m {
            let fd = (rp[r] - rm[r]) / (2.0 * h);
            worst = worst.max((fd - jac[r * nt + c]).abs());
        }
    }
    assert!(
        worst < 1e-7,
        "shape fit: analytic vs central difference off by {worst:e}"
    );
    // The normal equations are those of the residuals.
    let mut p = prob;
    let ne = p.normal_equations(&x).unwrap();
    let c = p.cost(&x).unwrap();
    assert!((ne.cost - c).abs() <= 1e-12 * c.max(1.0));
}

#[test]
fn device_normal_equations_match_f64_and_repeat_bit_for_bit() {
    let s = setup();
    let ctx = common::gpu();
    let d = &s.tp.data;
    let frames: Vec<usize> = (0..d.targets.len()).collect();
    let xs: Vec<Vec<f64>> = frames.iter().map(|&f| perturbed(&s.tp.x0[f], f)).collect();
    let cpu = CpuNormals { data: d }.evaluate(&frames, &xs).unwrap();
    let mut g = GpuNormals::new(&ctx, d, false).unwrap();
    let a = g.evaluate(&frames, &xs).unwrap();
    let b = g.evaluate(&frames, &xs).unwrap();
    assert_eq!(a, b, "two device evaluations differ");
    for (f, (c, g)) in cpu.iter().zip(&a).enumerate() {
        let scale = c.jtj.iter().map(|v| v.abs()).fold(0.0, f64::max);
        let dj = c.jtj.iter().zip(&g.jtj).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
        let gs = c.jtr.iter().map(|v| v.abs()).fold(0.0, f64::max);
        let dr = c.jtr.iter().zip(&g.jtr).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
        assert!(dj <= 1e-5 * scale, "frame {f}: JᵀJ off by {dj:e} (of {scale:e})");
        assert!(dr <= 1e-4 * gs.max(1e-6), "frame {f}: Jᵀr off by {dr:e} (of {gs:e})");
        assert!(
            (c.cost - g.cost).abs() <= 1e-5 * c.cost,
            "frame {f}: cost {} vs {}",
            c.cost,
            g.cost
        );
    }
    assert_eq!(ctx.validation_errors(), 0);
}

/// A marker lifted off the skin rides on its surface point: posed, it is the
/// posed vertex plus the template's normal scaled by the lift and turned by
/// the vertex's joint, at exactly the lift's length, in any pose and shape
/// (vertices skinned to one joint, which LBS turns rigidly).
#[test]
fn lifted_markers_ride_their_surface_point_along_the_normal() {
    use odah::fit::layout::{Layout, MarkerCorr};
    use odah::fit::points::{joint_frames, posed_points};
    let s = setup();
    let body = &s.body;
    let nj = body.num_joints;
    let rigid: Vec<(usize, usize)> = (0..body.num_verts)
        .filter_map(|v| {
            let w = &body.weights[v * nj..(v + 1) * nj];
            w.iter().position(|&x| x == 1.0).map(|j| (v, j))
        })
        .step_by(997)
        .take(12)
        .collect();
    assert!(rigid.len() >= 6, "too few rigidly skinned vertices");
    let lift = 0.012;
    let marker = |v: usize, d: f64| MarkerCorr {
        name: format!("v{v}_{d}"),
        triangle: [v as u32; 3],
        barycentric: [1.0, 0.0, 0.0],
        weight: 1.0,
        distance_from_skin: d,
    };
    let layout = Layout {
        body_vertices: body.num_verts,
        markers: rigid
            .iter()
            .flat_map(|&(v, _)| [marker(v, 0.0), marker(v, lift)])
            .collect(),
        joints: vec![],
        retarget: vec![],
    };
    let res = Resolved::new(body, layout).unwrap();
    let normals = odah::body::lbs::vertex_normals(&body.v_template, &body.faces);
    let mut rng = common::Rng(11);
    for betas in [vec![0.0; body.num_betas], vec![1.5; body.num_betas]] {
        let shaped = odah::body::lbs::Shaped::new(body, &betas);
        let pts = res.subject_points(&shaped);
        let theta: Vec<glam::DVec3> = (0..nj)
            .map(|_| glam::DVec3::new(rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6)))
            .collect();
        let fr = joint_frames(&res.tree, &shaped.joints, &theta);
        let (p, _) = posed_points(&res.tree, &fr, &pts, glam::DVec3::new(0.3, -0.2, 5.0), None);
        for (k, &(v, j)) in rigid.iter().enumerate() {
            let n = glam::DVec3::from_slice(&normals[3 * v..3 * v + 3]).normalize();
            let want = fr.rot[j] * n * lift;
            let got = p[2 * k + 1] - p[2 * k];
            assert!(
                (got - want).length() < 1e-12,
                "vertex {v}: lift {got:?}, expected {want:?} (|{}| m)",
                got.length()
            );
        }
    }
}

/// Lifts are measured along the surface normal and kept within 0..max: a
/// target above the skin gives its height, one under the skin 0, one far out
/// the maximum.
#[test]
fn measured_lifts_are_the_height_above_the_skin_within_bounds() {
    use odah::fit::layout::{measure_lifts, MarkerCorr, MAX_MEASURED_LIFT};
    let body = &setup().body;
    let verts = &body.v_template;
    let normals = odah::body::lbs::vertex_normals(verts, &body.faces);
    let tri = &body.faces[3 * 1234..3 * 1234 + 3];
    let bc = [0.2, 0.3, 0.5];
    let at = |a: &[f64]| -> glam::DVec3 {
        tri.iter()
            .zip(bc)
            .map(|(&v, b)| glam::DVec3::from_slice(&a[3 * v as usize..3 * v as usize + 3]) * b)
            .sum()
    };
    let (p, n) = (at(verts), at(&normals).normalize());
    let mut markers: Vec<MarkerCorr> = (0..3)
        .map(|i| MarkerCorr {
            name: format!("m{i}"),
            triangle: [tri[0], tri[1], tri[2]],
            barycentric: bc,
            weight: 1.0,
            distance_from_skin: 0.5,
        })
        .collect();
    let targets = [p + n * 0.007, p - n * 0.005, p + n * 0.08];
    measure_lifts(&mut markers, &targets, verts, &body.faces, MAX_MEASURED_LIFT);
    assert!(
        (markers[0].distance_from_skin - 0.007).abs() < 1e-12,
        "{:?}",
        markers[0]
    );
    assert_eq!(markers[1].distance_from_skin, 0.0);
    assert_eq!(markers[2].distance_from_skin, MAX_MEASURED_LIFT);
    // The automatic layout of the shared skater measured its lifts.
    let lifts: Vec<f64> = setup()
        .subject
        .layout
        .markers
        .iter()
        .map(|m| m.distance_from_skin)
        .collect();
    assert!(lifts.iter().all(|d| (0.0..=MAX_MEASURED_LIFT).contains(d)), "{lifts:?}");
    assert!(lifts.iter().any(|&d| d > 0.002), "no marker was lifted: {lifts:?}");
}

#[test]
fn pose_fit_lowers_the_error_of_every_frame_and_device_agrees() {
    let s = setup();
    let tp = &s.tp;
    let nm = tp.num_markers;
    let st = FitSettings {
        iterations: 6,
        ..Default::default()
    };
    let d0 = tp.distances(&tp.x0);
    let fits = cpu_fit(tp, &st);
    let xs: Vec<Vec<f64>> = fits.iter().map(|f| f.x.clone()).collect();
    let d1 = tp.distances(&xs);
    let m0 = fit::mean(&fit::mean_per_point(&d0)[..nm]);
    let m1 = fit::mean(&fit::mean_per_point(&d1)[..nm]);
    assert!(m1 < 0.7 * m0, "eq. 3 {m0} → {m1}: the fit barely moved");
    // No frame diverges: every marker within 6 cm, every frame better than its start.
    for (f, (a, b)) in d0.iter().zip(&d1).enumerate() {
        let worst = b[..nm].iter().cloned().fold(0.0, f64::max);
        assert!(worst < 0.06, "frame {f}: a marker is {worst} m off");
        assert!(fit::mean(&b[..nm]) < fit::mean(&a[..nm]), "frame {f} got worse");
    }
    // The issue's ≤ 5 mm (3.8 mm here, 18 mm at the first guess; 6 mm with
    // the markers on the skin instead of at their measured lifts).
    eprintln!("eq. 3 markers {m0} m at the first guess, {m1} m fitted");
    assert!(m1 < 0.005, "mean marker error {m1} m");
    let ctx = common::gpu();
    let mut g = GpuNormals::new(&ctx, &tp.data, false).unwrap();
    let gf = fit_frames(&mut g, &tp.data.cols, tp.root, tp.x0.clone(), &st, &mut |_, _| {}).unwrap();
    let gx: Vec<Vec<f64>> = gf.iter().map(|f| f.x.clone()).collect();
    let mg = fit::mean(&fit::mean_per_point(&tp.distances(&gx))[..nm]);
    assert!((mg - m1).abs() < 2e-4, "device fit {mg} vs CPU {m1}");
}

/// The warm start pays: at one iteration, chunks that start from the frame
/// before them end closer than the whole trial stepped from the first
/// guesses (4.1 against 5.4 mm on 480 frames), and every frame still ends
/// no worse than its first guess.
#[test]
fn warm_started_chunks_beat_the_first_guess_alone() {
    let s = setup();
    let tp = &s.tp;
    let nm = tp.num_markers;
    let run = |chunk| {
        let st = FitSettings {
            iterations: 1,
            chunk,
            ..Default::default()
        };
        let xs: Vec<Vec<f64>> = cpu_fit(tp, &st).into_iter().map(|f| f.x).collect();
        tp.distances(&xs)
    };
    let (whole, chunked) = (run(0), run(16));
    let m = |d: &[Vec<f64>]| fit::mean(&fit::mean_per_point(d)[..nm]);
    eprintln!(
        "one iteration: whole trial {} m, chunks of 16 {} m",
        m(&whole),
        m(&chunked)
    );
    assert!(
        m(&chunked) < 0.9 * m(&whole),
        "warm start {} vs {}",
        m(&chunked),
        m(&whole)
    );
    let d0 = tp.distances(&tp.x0);
    for (f, (a, b)) in d0.iter().zip(&chunked).enumerate() {
        assert!(fit::mean(&b[..nm]) < fit::mean(&a[..nm]), "frame {f} got worse");
    }
}

#[test]
fn odah_fit_writes_its_outputs_and_names_a_bad_file() {
    let s = setup();
    let dir = common::Scratch::new("fit");
    let osim = dir.join("skater.osim");
    odah::formats::osim::write_osim(&s.model, &osim).unwrap();
    let (_, times, qs) = synthetic_trial(24, 240.0).unwrap();
    let mot = dir.join("T1.mot");
    odah::kinematics::ik::output::write_coordinates(
        &mot,
        &s.model,
        times.iter().copied().zip(qs.iter().map(|q| q.as_slice())),
    )
    .unwrap();
    let out = dir.join("fit");
    let args = odah::fit::stage::FitConfig {
        model: osim.clone(),
        motions: vec![mot.clone()],
        static_trc: None,
        body: "default".into(),
        layout: None,
        out: out.clone(),
        cpu: true,
        settings: FitSettings::default(),
        mesh: false,
        stature: None,
        distance_from_skin: None,
        ik_setup: None,
        joint_offsets: true,
        ctx: Default::default(),
    };
    let r = odah::fit::stage::run(&args).unwrap();
    assert_eq!(r.trials[0].poses.len(), 24);
    for f in ["T1.npz", "fit.json", "layout.json", "spatial_errors.csv"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let csv = std::fs::read_to_string(out.join("spatial_errors.csv")).unwrap();
    assert!(csv.starts_with("point,kind,T1,mean") && csv.contains("R_FLE,marker,"));
    // The layout it wrote is accepted back.
    let back = odah::fit::layout::Layout::load(&out.join("layout.json"), &s.body).unwrap();
    assert_eq!(back.markers.len(), s.model.markers.len());
    // A lift in millimetres by mistake is refused, naming the marker.
    let mut mm = back.clone();
    mm.markers[0].distance_from_skin = 9.5;
    let bad_layout = dir.join("layout_mm.json");
    mm.save(&bad_layout).unwrap();
    let e = odah::fit::layout::Layout::load(&bad_layout, &s.body)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("layout_mm.json") && e.contains(&mm.markers[0].name) && e.contains("distance_from_skin"),
        "{e}"
    );
    // The parameters load back as a pose batch (odah body pose/render --params).
    let p = odah::body::pose::load_params(&out.join("T1.npz"), &s.body).unwrap();
    assert_eq!(p.poses.len(), 24);
    assert_eq!(p.betas, r.betas);
    let bad = odah::fit::stage::FitConfig {
        motions: vec![dir.join("missing.mot")],
        ..args.clone()
    };
    let e = odah::fit::stage::run(&bad).unwrap_err().to_string();
    assert!(e.contains("missing.mot"), "{e}");

    // The joint correspondences' offsets are calibrated on the standing
    // frame: there the body's joints (plus offsets) meet OpenSim's, and the
    // offsets are what they were apart.
    let fit_json = |d: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("fit.json")).unwrap()).unwrap()
    };
    let joints: Vec<String> = r.trials[0].joint_error_m.iter().map(|j| j.0.clone()).collect();
    let j = fit_json(&out);
    let static_of = |v: &serde_json::Value, name: &str| -> f64 {
        let row = v["static_errors_m"]
            .as_array()
            .unwrap()
            .iter()
            .rev()
            .find(|x| x[0] == name);
        row.unwrap()[1].as_f64().unwrap()
    };
    let offsets: Vec<f64> = j["joint_offsets_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x[1].as_f64().unwrap())
        .collect();
    assert_eq!(offsets.len(), joints.len());
    assert!(offsets.iter().any(|&o| o > 0.003), "{offsets:?}");
    for n in &joints {
        assert!(
            static_of(&j, n) < 1e-3,
            "{n}: {} m at the standing frame",
            static_of(&j, n)
        );
    }
    let plain = dir.join("fit_plain");
    odah::fit::stage::run(&odah::fit::stage::FitConfig {
        out: plain.clone(),
        motions: vec![mot.clone()],
        joint_offsets: false,
        ..args.clone()
    })
    .unwrap();
    let j0 = fit_json(&plain);
    assert!(j0["joint_offsets_m"].as_array().unwrap().iter().all(|x| x[1] == 0.0));
    let worst = joints.iter().map(|n| static_of(&j0, n)).fold(0.0, f64::max);
    assert!(worst > 0.003, "without offsets the joints meet to {worst} m");

    // An IK task set that does not apply a marker, or weighs it 0, makes it
    // no skin marker: no weight in the fit, out of eq. 3's rows and means,
    // reported apart.
    let names: Vec<String> = s.model.markers.iter().map(|m| m.name.clone()).collect();
    let task = |n: &str, apply: bool, w: f64| {
        format!("<IKMarkerTask name=\"{n}\"><apply>{apply}</apply><weight>{w}</weight></IKMarkerTask>")
    };
    let mut tasks: Vec<String> = names.iter().skip(2).map(|n| task(n, true, 1.0)).collect();
    tasks.push(task(&names[0], false, 1.0));
    tasks.push(task(&names[1], true, 0.0));
    let setup = dir.join("ik_setup.xml");
    std::fs::write(
        &setup,
        format!(
            "<OpenSimDocument Version=\"40000\"><InverseKinematicsTool name=\"ik\"><IKTaskSet><objects>{}\
             </objects></IKTaskSet></InverseKinematicsTool></OpenSimDocument>",
            tasks.join("")
        ),
    )
    .unwrap();
    let skin_dir = dir.join("fit_skin");
    let rs = odah::fit::stage::run(&odah::fit::stage::FitConfig {
        out: skin_dir.clone(),
        motions: vec![mot.clone()],
        ik_setup: Some(setup),
        ..args.clone()
    })
    .unwrap();
    let t = &rs.trials[0];
    let unused: Vec<&str> = t.unused_marker_error_m.iter().map(|m| m.0.as_str()).collect();
    assert_eq!(unused, [names[0].as_str(), names[1].as_str()]);
    assert_eq!(t.marker_error_m.len(), names.len() - 2);
    assert!(t.marker_error_m.iter().all(|m| m.0 != names[0] && m.0 != names[1]));
    let mean = t.marker_error_m.iter().map(|m| m.1).sum::<f64>() / t.marker_error_m.len() as f64;
    assert!((t.mean_marker_error_m - mean).abs() < 1e-15);
    let lay = odah::fit::layout::Layout::load(&skin_dir.join("layout.json"), &s.body).unwrap();
    for m in &lay.markers {
        assert_eq!(m.weight == 0.0, m.name == names[0] || m.name == names[1], "{}", m.name);
    }
    let csv = std::fs::read_to_string(skin_dir.join("spatial_errors.csv")).unwrap();
    assert!(csv.contains(&format!("{},unused marker,", names[0])), "{csv}");
}

/// The generator's extremes: skaters at ±3 SD of stature (and BMI 20 / 26)
/// in its deepest crouch with both arms swinging. The shape fit must make
/// the body as tall as the skater (β then reaches ±3 to ±5 on the stature,
/// trunk and leg directions), and every frame of the pose fit must converge
/// to a bounded error, the trial's eq. 3 within the 5 mm (3.8 and
/// 3.5 mm measured).
#[test]
fn extreme_skaters_and_shapes_converge() {
    use odah::synth::anthro::Sex;
    use odah::synth::model::{skater_model, Anthropometry, SkateGeometry};
    use odah::synth::motion::{generate, ArmCondition, SpeedClass, Technique, TrialSpec};
    let body = &setup().body;
    let skate = SkateGeometry::default();
    for (sex, stature, bmi) in [(Sex::Male, 1.97, 26.0), (Sex::Female, 1.58, 20.0)] {
        let a = Anthropometry {
            sex,
            stature,
            mass: bmi * stature * stature,
        };
        let model = skater_model(&a, &skate).unwrap();
        let spec = TrialSpec {
            technique: Technique::for_class(SpeedClass::Fast),
            arms: ArmCondition::BothArms,
            swing_right: false,
            duration: 0.5,
            rate: 240.0,
            phase: 0.3,
            start_x: 10.0,
        };
        let mo = generate(&model, &skate, &spec).unwrap();
        let stand = SkeletonFrames::new(&model, &[model.default_coordinates()]).unwrap();
        let subject = fit::fit_subject(body, &model, &stand, 0, &ShapeOptions::default()).unwrap();
        let stature_beta = subject.betas[0];
        // The fitted body is as tall as the skater (crown to soles, skates
        // left out), however the shape directions share it out.
        let shaped = odah::body::lbs::Shaped::new(body, &subject.betas);
        let labels = body.part_labels.as_ref().unwrap();
        let ys: Vec<f64> = (0..body.num_verts)
            .filter(|&v| labels[v] != 6)
            .map(|v| shaped.verts[3 * v + 1])
            .collect();
        let height = ys.iter().cloned().fold(f64::MIN, f64::max) - ys.iter().cloned().fold(f64::MAX, f64::min);
        eprintln!(
            "{stature} m skater: body {height:.3} m, β {:?}",
            subject
                .betas
                .iter()
                .map(|b| (b * 100.0).round() / 100.0)
                .collect::<Vec<_>>()
        );
        // The fit aims at the stature estimated from C7 (no head markers); the
        // estimate is within 5 % of the truth.
        let aim = fit::estimate_stature(&stand, 0).unwrap();
        eprintln!("  estimated stature {aim:.3} m");
        assert!(
            (aim / stature - 1.0).abs() < 0.05,
            "{stature} m skater: estimated {aim} m"
        );
        assert!(
            (height - aim).abs() < 0.03,
            "{stature} m skater: fitted body {height} m tall, aimed at {aim} m"
        );
        let static_mean = fit::mean(&subject.static_errors);
        assert!(static_mean < 0.012, "{stature} m: standing-frame error {static_mean}");
        let sk = SkeletonFrames::new(&model, &mo.q).unwrap();
        let tp = TrialProblem::new(body, &subject, &sk).unwrap();
        let st = FitSettings::default();
        let fits = cpu_fit(&tp, &st);
        let xs: Vec<Vec<f64>> = fits.iter().map(|f| f.x.clone()).collect();
        let d = tp.distances(&xs);
        let nm = tp.num_markers;
        for (f, r) in d.iter().enumerate() {
            let worst = r[..nm].iter().cloned().fold(0.0, f64::max);
            assert!(
                worst < 0.06 && fits[f].cost.is_finite(),
                "{stature} m, frame {f}: marker {worst} m off"
            );
        }
        let m = fit::mean(&fit::mean_per_point(&d)[..nm]);
        eprintln!(
            "{stature} m, BMI {bmi}: β_stature {stature_beta:.2}, eq. 3 {:.1} mm",
            m * 1e3
        );
        assert!(m < 0.005, "{stature} m: eq. 3 {m}");
    }
}

/// Render arguments for set-up `setup` of the fit in `fit` at `width`×`height`,
/// PNG frames, 4× MSAA, seed 1, nothing else; tests change what they need.
fn render_args(
    fit: &std::path::Path,
    setup: u8,
    width: u32,
    height: u32,
    out: &std::path::Path,
) -> odah::render::video::RenderConfig {
    odah::render::video::RenderConfig {
        fit: fit.to_path_buf(),
        setup,
        config: odah::render::camera_setups::CameraConfig {
            width,
            height,
            ..Default::default()
        },
        trial: None,
        rig: None,
        frames: None,
        msaa: 4,
        seed: 1,
        features: Default::default(),
        texture: None,
        png: true,
        mp4: false,
        ffmpeg: "ffmpeg".into(),
        two_view: None,
        seg: false,
        depth: false,
        depth16: false,
        bbox: false,
        flow: false,
        capture: Default::default(),
        out: out.to_path_buf(),
        ctx: Default::default(),
    }
}

/// Writes the synthetic skater and `frames` of its fastest trial to `dir`
/// and fits them on the CPU: the `odah fit` folder later stages read.
fn fitted_trial(dir: &std::path::Path, frames: usize, iterations: usize) -> std::path::PathBuf {
    let s = setup();
    std::fs::remove_dir_all(dir).ok();
    std::fs::create_dir_all(dir).unwrap();
    let osim = dir.join("skater.osim");
    odah::formats::osim::write_osim(&s.model, &osim).unwrap();
    let (_, times, qs) = synthetic_trial(frames, 240.0).unwrap();
    let mot = dir.join("T1_fast_both_arms.mot");
    let rows = times.iter().copied().zip(qs.iter().map(|q| q.as_slice()));
    odah::kinematics::ik::output::write_coordinates(&mot, &s.model, rows).unwrap();
    let fit_dir = dir.join("fit");
    odah::fit::stage::run(&odah::fit::stage::FitConfig {
        model: osim,
        motions: vec![mot],
        static_trc: None,
        body: "default".into(),
        layout: None,
        out: fit_dir.clone(),
        cpu: true,
        settings: FitSettings {
            iterations,
            ..Default::default()
        },
        mesh: false,
        stature: None,
        distance_from_skin: None,
        ik_setup: None,
        joint_offsets: true,
        ctx: Default::default(),
    })
    .unwrap();
    fit_dir
}

/// Stage 3's cameras on a fitted trial: every set-up yields a video with
/// calibration and labels, and the Pose2Sim calibration (Rodrigues vector,
/// translation, K) is in Pose2Sim's Z-up world: its cameras stand 1 m high
/// on Z, it reprojects the 3D labels turned into that world onto the 2D
/// labels (Pose2Sim's zup2yup turns that world back into OpenSim's).
#[test]
fn cameras_write_calibrations_that_reproject_the_labels() {
    let dir = common::Scratch::new("cameras");
    let fit_dir = fitted_trial(&dir, 480, 4);
    let out = dir.join("cams");
    let r = odah::render::labels::run(&odah::render::labels::CamerasConfig {
        fit: fit_dir,
        setups: vec![1, 2, 3, 4],
        config: Default::default(),
        out: out.clone(),
    })
    .unwrap();
    for (setup, n) in &r.videos {
        assert!(*n >= 1, "set-up {setup}: no video");
    }
    let table = std::fs::read_to_string(out.join("pixel_errors.tsv")).unwrap();
    assert!(table.contains("both-arm movement"), "{table}");
    // Every cell is a small positive pixel error (the body's markers are a
    // few millimetres off the skeleton's, 2.7 mm per pixel at the lane).
    for (_, _, e) in &r.cells {
        assert!(e.count > 0 && e.mean() > 0.1 && e.mean() < 6.0, "{e:?}");
    }
    // Reproject with the calibration file.
    let rig = out.join("T1_fast_both_arms/setup2/rig00");
    let rig = if rig.is_dir() {
        rig
    } else {
        std::fs::read_dir(out.join("T1_fast_both_arms/setup2"))
            .unwrap()
            .next()
            .unwrap()
            .unwrap()
            .path()
    };
    let toml = std::fs::read_to_string(rig.join("calibration.toml")).unwrap();
    // Read as Pose2Sim reads it (toml.load): sections by name, in order.
    let cal: toml::Table = toml.parse().unwrap();
    let labels: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rig.join("labels.json")).unwrap()).unwrap();
    let nums = |key: &str, cam: usize| -> Vec<f64> {
        let v = &cal[labels["cameras"][cam].as_str().unwrap()][key];
        let flat = |x: &toml::Value| x.as_float().unwrap();
        match v.as_array().unwrap().first() {
            Some(toml::Value::Array(_)) => v
                .as_array()
                .unwrap()
                .iter()
                .flat_map(|row| row.as_array().unwrap().iter().map(flat))
                .collect(),
            _ => v.as_array().unwrap().iter().map(flat).collect(),
        }
    };
    let arrays = odah::formats::npy::read_npz(&rig.join("labels.npz")).unwrap();
    let get = |n: &str| &arrays.iter().find(|(k, _)| k == n).unwrap().1;
    let (p2, p3) = (get("opensim_markers_2d"), get("opensim_markers_3d"));
    let (nf, nm) = (p3.shape[0], p3.shape[1]);
    for cam in 0..2 {
        let k = nums("matrix", cam);
        let rv = nums("rotation", cam);
        let t = nums("translation", cam);
        let rm = odah::body::lbs::rodrigues([rv[0], rv[1], rv[2]]);
        let tv = glam::DVec3::new(t[0], t[1], t[2]);
        let centre = -(rm.transpose() * tv);
        assert!(
            (centre.z - 1.0).abs() < 1e-9,
            "camera {cam} at {centre}: not 1 m high on Z"
        );
        let mut worst: f64 = 0.0;
        for f in (0..nf).step_by(7) {
            for m in 0..nm {
                let x = glam::DVec3::new(
                    p3.data[(f * nm + m) * 3],
                    p3.data[(f * nm + m) * 3 + 1],
                    p3.data[(f * nm + m) * 3 + 2],
                );
                // The label in Pose2Sim's world; its zup2yup, (X, Y, Z) →
                // (Y, Z, X), gives x back.
                let xz = glam::DVec3::new(x.z, x.x, x.y);
                let c = rm * xz + tv;
                let (u, v) = (k[0] * c.x / c.z + k[2], k[4] * c.y / c.z + k[5]);
                let i = ((cam * nf + f) * nm + m) * 2;
                worst = worst.max((u - p2.data[i]).abs()).max((v - p2.data[i + 1]).abs());
            }
        }
        assert!(
            worst < 1e-3,
            "camera {cam}: calibration reprojects {worst} px off the labels"
        );
    }
}

/// Stage 3's render of a fitted trial: PNG frames per camera of a rig, the
/// rink drawn (ice and padding colours present, not just the clear colour),
/// and identical bytes on a second run.
#[test]
fn render_draws_the_rink_and_repeats_bit_for_bit() {
    let dir = common::Scratch::new("render");
    let fit_dir = fitted_trial(&dir, 240, 3);
    const W: u32 = 320;
    let render_as = |out: &std::path::Path, seed: u64, features: odah::render::Features| {
        odah::render::video::run(&odah::render::video::RenderConfig {
            frames: Some((0, 240)),
            seed,
            features,
            seg: true,
            depth: true,
            ctx: odah::gpu::ContextOptions {
                validation: std::env::var("ODAH_REQUIRE_VALIDATION").is_ok_and(|v| v == "1"),
                ..Default::default()
            },
            ..render_args(&fit_dir, 3, W, 180, out)
        })
        .unwrap()
    };
    let render = |out: &std::path::Path| render_as(out, 1, odah::render::Features::ALL);
    let (a, b) = (dir.join("a"), dir.join("b"));
    let ra = render(&a);
    render(&b);
    // Another skater (seed) without the paint, in the same hall and light:
    // the look is paint only, so every label, mask, depth and visibility
    // file is the same; the frames are not.
    let unpainted = dir.join("c");
    use odah::render::Features;
    let unpaint = Features::FACE.0 | Features::SUIT.0 | Features::RELIEF.0;
    // A seed whose suit has another main colour, so that the paint shows
    // on every suit pixel.
    let design = |seed| odah::render::Appearance::draw(seed, "T1_fast_both_arms").design;
    let seed = (2..).find(|&s| design(s) != design(1)).unwrap();
    render_as(&unpainted, seed, Features(Features::ALL.0 & !unpaint));
    let (mut same, mut frames_differ) = (0, 0);
    for p in common::files_under(&a) {
        let q = unpainted.join(p.strip_prefix(&a).unwrap());
        let (x, y) = (std::fs::read(&p).unwrap(), std::fs::read(&q).unwrap());
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        if name == "labels.json" {
            let mut jx: serde_json::Value = serde_json::from_slice(&x).unwrap();
            let mut jy: serde_json::Value = serde_json::from_slice(&y).unwrap();
            assert_ne!(
                jx["appearance"], jy["appearance"],
                "{name}: the appearance is not recorded"
            );
            assert_eq!(
                jx["appearance"]["look"].as_array().unwrap().len(),
                Features::NAMES.len()
            );
            // What tools/detector_check.py reads: the suit's name and the
            // joint centres it pairs with the detector's landmarks.
            assert!(jx["appearance"]["skater"]["design_name"].is_string());
            let joints: Vec<String> = serde_json::from_value(jx["opensim_joints"].clone()).unwrap();
            for j in [
                "ground_pelvis",
                "hip_l",
                "hip_r",
                "knee_l",
                "knee_r",
                "ankle_l",
                "ankle_r",
                "acromial_l",
                "acromial_r",
                "elbow_l",
                "elbow_r",
                "radius_hand_l",
                "radius_hand_r",
            ] {
                assert!(
                    joints.iter().any(|n| n == j),
                    "labels.json has no joint {j}: {joints:?}"
                );
            }
            jx.as_object_mut().unwrap().remove("appearance");
            jy.as_object_mut().unwrap().remove("appearance");
            assert_eq!(jx, jy, "{} changes with the appearance", p.display());
            same += 1;
        } else if name.ends_with(".png") && !name.ends_with("_seg.png") {
            frames_differ += (x != y) as usize;
        } else {
            assert!(x == y, "{} changes with the appearance", p.display());
            same += 1;
        }
    }
    assert!(same > 2 * ra.images, "only {same} label, mask and depth files compared");
    assert_eq!(frames_differ, ra.images, "some frames look the same for another skater");
    assert!(ra.videos >= 1 && ra.images >= 2, "{ra:?}");
    let pngs: Vec<std::path::PathBuf> = common::files_under(&a)
        .into_iter()
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    let frames_png: Vec<&std::path::PathBuf> = pngs
        .iter()
        .filter(|p| !p.to_string_lossy().ends_with("_seg.png"))
        .collect();
    assert_eq!(frames_png.len(), ra.images);
    assert_eq!(pngs.len(), 2 * ra.images, "a mask per frame");
    for p in &pngs {
        let q = b.join(p.strip_prefix(&a).unwrap());
        assert_eq!(
            std::fs::read(p).unwrap(),
            std::fs::read(&q).unwrap(),
            "{} differs between runs",
            p.display()
        );
    }
    // The side view shows the ice below and the hall's stands above,
    // not the clear colour.
    let side = *frames_png.iter().find(|p| p.parent().unwrap().ends_with("L")).unwrap();
    let img = image::open(side).unwrap().to_rgb8();
    let near = |c: [u8; 3], r: [u8; 3]| c.iter().zip(r).all(|(a, b)| (*a as i32 - b as i32).abs() < 12);
    let clear = [231, 234, 237];
    let total = (img.width() * img.height()) as usize;
    let cleared = img.pixels().filter(|p| near(p.0, clear)).count();
    assert!(
        cleared < total / 20,
        "{cleared} of {total} pixels show the clear colour"
    );
    // Seat rows and spectators: the top third holds several colours that
    // each cover 0.5 % of it or more (the sky of a rink without its hall
    // is one colour).
    let mut top = std::collections::HashMap::<[u8; 3], usize>::new();
    for p in img.rows().take(img.height() as usize / 3).flatten() {
        *top.entry(p.0).or_default() += 1;
    }
    let n_top = top.values().sum::<usize>();
    let common = top.values().filter(|&&n| n * 200 >= n_top).count();
    assert!(
        common >= 4,
        "{common} colours cover 0.5 % of the top third each: no stands"
    );
    // Visibility from the depth buffer, as anatomy says: the left view sees
    // the left leg's and arm's lateral markers (epicondyle, malleolus,
    // elbow), loses their medial twins behind the limb itself, and loses the
    // right side's lateral ones behind the body. (Drawing the far side of the
    // body, as a wrong front-face winding does, sees nearly all of them.)
    let rig = side.parent().unwrap().parent().unwrap();
    let vis = odah::formats::npy::read_npz(&rig.join("visibility.npz")).unwrap();
    let names: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rig.join("labels.json")).unwrap()).unwrap();
    let cams: Vec<String> = serde_json::from_value(names["cameras"].clone()).unwrap();
    let markers: Vec<String> = serde_json::from_value(names["opensim_markers"].clone()).unwrap();
    let m = &vis.iter().find(|(k, _)| k == "opensim_markers_visible").unwrap().1;
    let (nf, nm) = (m.shape[1], m.shape[2]);
    let c = cams.iter().position(|n| n == "L").unwrap();
    let seen = |name: &str| {
        let k = markers
            .iter()
            .position(|n| n == name)
            .unwrap_or_else(|| panic!("no marker {name}"));
        (0..nf).map(|f| m.data[(c * nf + f) * nm + k]).sum::<f64>() / nf as f64
    };
    for (name, lo, hi) in [
        ("L_FLE", 0.9, 1.0),
        ("L_FAL", 0.9, 1.0),
        ("LLEL", 0.9, 1.0),
        ("L_FME", 0.0, 0.2),
        ("LMEL", 0.0, 0.2),
        ("R_FLE", 0.0, 0.1),
        ("R_FAL", 0.0, 0.1),
        ("RLEL", 0.0, 0.1),
    ] {
        let s = seen(name);
        assert!(
            (lo..=hi).contains(&s),
            "the left view sees {name} in {s:.2} of the frames, not {lo}–{hi}"
        );
    }
    // Depth (EXR, metres): at the pixel of every visible body marker the
    // drawn surface is the marker's own depth (it lies on the surface).
    let png = side.file_name().unwrap().to_string_lossy().to_string();
    let exr = side.with_file_name(png.replace(".png", "_depth.exr"));
    let img = exr::prelude::read_first_flat_layer_from_file(&exr).unwrap();
    let ch = &img.layer_data.channel_data.list[0];
    assert_eq!(ch.name.to_string(), "Y");
    let z: Vec<f32> = ch.sample_data.values_as_f32().collect();
    assert!(
        z.iter().filter(|v| v.is_finite()).count() > z.len() / 2,
        "depth mostly empty"
    );
    let frame: usize = png.trim_end_matches(".png").parse().unwrap();
    let cams_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rig.join("cameras.json")).unwrap()).unwrap();
    let k = &cams_json["cameras"][c];
    let fx = k["K"][0][0].as_f64().unwrap();
    let (cx, cy) = (k["K"][0][2].as_f64().unwrap(), k["K"][1][2].as_f64().unwrap());
    let r: Vec<Vec<f64>> = serde_json::from_value(k["R"].clone()).unwrap();
    let t: Vec<f64> = serde_json::from_value(k["t"].clone()).unwrap();
    let labels = odah::formats::npy::read_npz(&rig.join("labels.npz")).unwrap();
    let get = |n: &str| &labels.iter().find(|(k, _)| k == n).unwrap().1;
    let (b3, frames) = (get("body_markers_3d"), get("frames"));
    let bvis = &vis.iter().find(|(k, _)| k == "body_markers_visible").unwrap().1;
    let fi = frames.data.iter().position(|&x| x as usize == frame).unwrap();
    let nb = b3.shape[1];
    let (mut checked, mut visible) = (0, 0);
    for q in 0..nb {
        if bvis.data[(c * nf + fi) * nb + q] == 0.0 {
            continue;
        }
        visible += 1;
        let p: Vec<f64> = (0..3).map(|a| b3.data[(fi * nb + q) * 3 + a]).collect();
        let pc: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|j| r[i][j] * p[j]).sum::<f64>() + t[i])
            .collect();
        let (u, v) = (fx * pc[0] / pc[2] + cx, fx * pc[1] / pc[2] + cy);
        let zs = z[v as usize * W as usize + u as usize] as f64;
        // Nothing is drawn in front of a visible marker; most lie on the
        // surface drawn at their pixel (at the silhouette the pixel may show
        // what is behind).
        assert!(
            zs > pc[2] - 0.03,
            "visible body marker {q} behind the surface: {zs} m vs {} m",
            pc[2]
        );
        if (zs - pc[2]).abs() < 0.03 {
            checked += 1;
        }
    }
    // About half the body faces a side view; at 320 px the skater is small,
    // so many visible markers sit at the silhouette.
    eprintln!("{visible} of {nb} body markers visible, {checked} of them on the drawn surface");
    assert!(visible > nb / 4, "only {visible} of {nb} body markers visible");
    assert!(
        checked * 2 >= visible,
        "only {checked} of {visible} visible body markers on the surface"
    );
    // The part mask of the same frame labels head, torso and legs, and its
    // body pixels are where the paint shows: where the frame differs from
    // the unpainted skater's, up to the edges MSAA blends (and, below the
    // skater's knees, its reflection in the ice).
    let mask = image::open(side.with_file_name(png.replace(".png", "_seg.png")))
        .unwrap()
        .to_luma8();
    let mut hist = [0usize; 8];
    for p in mask.pixels() {
        hist[p.0[0].min(7) as usize] += 1;
    }
    for (part, name) in [(1, "head"), (2, "torso"), (5, "legs")] {
        assert!(hist[part] > 0, "no {name} in the mask: {hist:?}");
    }
    let rgb = image::open(side).unwrap().to_rgb8();
    let bare = image::open(unpainted.join(side.strip_prefix(&a).unwrap()))
        .unwrap()
        .to_rgb8();
    // Boots and blades look the same painted or not: the suit, skin and
    // gloves (mask 1–5) must show the paint.
    let body: Vec<bool> = mask.pixels().map(|p| p.0[0] > 0).collect();
    let suited: Vec<bool> = mask.pixels().map(|p| (1..=5).contains(&p.0[0])).collect();
    let painted: Vec<bool> = rgb.pixels().zip(bare.pixels()).map(|(x, y)| x != y).collect();
    let n_body = body.iter().filter(|&&b| b).count();
    let n_suited = suited.iter().filter(|&&b| b).count();
    let on = suited.iter().zip(&painted).filter(|(&b, &p)| b && p).count();
    let w = rgb.width() as usize;
    let rows: Vec<usize> = (0..body.len()).filter(|&k| body[k]).map(|k| k / w).collect();
    let knees = rows.iter().min().unwrap() + (rows.iter().max().unwrap() - rows.iter().min().unwrap()) * 3 / 4;
    let off = (0..body.len())
        .filter(|&k| !body[k] && painted[k] && k / w < knees)
        .count();
    assert!(
        on * 20 > n_suited * 19,
        "the paint shows on {on} of {n_suited} suit, skin and glove pixels"
    );
    assert!(
        off * 4 < n_body,
        "the paint shows on {off} pixels off the mask ({n_body} on it)"
    );
}

/// With ffmpeg installed, each camera's video is one MP4 at the capture
/// rate, and a second run writes the same bytes.
#[test]
fn mp4_videos_repeat_bit_for_bit_when_ffmpeg_is_installed() {
    if !odah::render::video::ffmpeg_available() {
        println!("skipped: ffmpeg not installed");
        return;
    }
    let dir = common::Scratch::new("mp4");
    let fit_dir = fitted_trial(&dir, 120, 2);
    let render = |out: &std::path::Path| {
        odah::render::video::run(&odah::render::video::RenderConfig {
            png: false,
            mp4: true,
            two_view: Some(out.join("two_view")),
            ..render_args(&fit_dir, 1, 320, 180, out)
        })
        .unwrap()
    };
    let (a, b) = (dir.join("a"), dir.join("b"));
    render(&a);
    render(&b);
    let rig = std::fs::read_dir(a.join("T1_fast_both_arms/setup1"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let mp4 = rig.join("L.mp4");
    let bytes = std::fs::read(&mp4).unwrap();
    assert!(bytes.len() > 1000 && &bytes[4..8] == b"ftyp", "not an MP4");
    let other = b.join(mp4.strip_prefix(&a).unwrap());
    assert_eq!(bytes, std::fs::read(other).unwrap(), "MP4 bytes differ between runs");
    // An MP4-only render has no per-frame files, so no camera folders.
    assert!(
        !rig.join("L").exists(),
        "empty camera folder {}",
        rig.join("L").display()
    );
    // png and mp4 together: both, the PNGs the MP4's frames.
    let c = dir.join("c");
    odah::render::video::run(&odah::render::video::RenderConfig {
        mp4: true,
        ..render_args(&fit_dir, 1, 320, 180, &c)
    })
    .unwrap();
    let rig_c = c.join(rig.strip_prefix(&a).unwrap());
    assert!(rig_c.join("L.mp4").is_file(), "png,mp4 wrote no MP4");
    assert!(
        std::fs::read_dir(rig_c.join("L"))
            .is_ok_and(|d| d.flatten().any(|e| e.path().extension().is_some_and(|x| x == "png"))),
        "png,mp4 wrote no PNG"
    );
    // The two-view export, read as the network's testing scripts read it
    // (testing_scripts 0-2 of Lin et al. 2024): `<data_dir>/ODAH/video/*/*_front.mp4`;
    // subject = the folder, action = the name up to its first `_`; the side
    // view by name; the cameras beside the video; the truth by action.
    let odah_root = a.join("two_view").join(odah::render::video::TWO_VIEW_DATASET);
    let mut fronts = Vec::new();
    for s in std::fs::read_dir(odah_root.join("video")).unwrap().flatten() {
        for v in std::fs::read_dir(s.path()).unwrap().flatten() {
            if v.file_name().to_string_lossy().ends_with("_front.mp4") {
                fronts.push(v.path());
            }
        }
    }
    assert!(!fronts.is_empty(), "no front views");
    let mut actions = std::collections::BTreeSet::new();
    for clip in &fronts {
        let subject = clip
            .parent()
            .unwrap()
            .file_name()
            .unwrap()
            .to_string_lossy()
            .into_owned();
        let name = clip.file_name().unwrap().to_string_lossy().into_owned();
        let action = name.split('_').next().unwrap().to_string();
        assert!(actions.insert(action.clone()), "two clips read as action {action}");
        let side = clip.to_string_lossy().replace("_front.mp4", "_side.mp4");
        assert!(std::path::Path::new(&side).is_file(), "no {side}");
        let info = clip
            .parent()
            .unwrap()
            .join(format!("{subject}_{action}_camera_info.npy"));
        let head = std::fs::read(&info).unwrap_or_else(|e| panic!("{}: {e}", info.display()));
        assert!(head.starts_with(b"\x93NUMPY") && head.windows(19).any(|w| w == b"front_camera_matrix"));
        let gt = odah_root.join(format!("ik_groundtruth_sync_final/{subject}/ik_{action}_radians.mot"));
        // read_mot of 2_combine_mot_scale_point.py: a tab-separated line
        // starting `time`, then rows to the end, no blank line after them.
        let text = std::fs::read_to_string(&gt).unwrap_or_else(|e| panic!("{}: {e}", gt.display()));
        let lines: Vec<&str> = text.lines().collect();
        let h = lines
            .iter()
            .position(|l| l.starts_with("time\t"))
            .expect("a `time` header");
        assert!(lines[h + 1..]
            .iter()
            .all(|l| l.split('\t').count() == lines[h].split('\t').count()));
    }
    // Every rig of set-up 1 (two cameras) is one clip of its own.
    let rigs = std::fs::read_dir(a.join("T1_fast_both_arms/setup1")).unwrap().count();
    assert_eq!(actions.len(), rigs, "{actions:?}");
    let folder = rig.file_name().unwrap().to_string_lossy().into_owned();
    let action = odah::render::video::two_view_action("T1_fast_both_arms", 1, &folder);
    assert!(!action.contains('_'), "{action}");
    // Each clip's truth for the network's evaluation: radians at 60 fps,
    // one row per frame of the 60 fps videos, time from the clip's start.
    let gt = odah_root.join(format!("ik_groundtruth_sync_final/fit/ik_{action}_radians.mot"));
    let st = odah::formats::mot::read_mot(&gt).unwrap();
    assert_eq!(st.in_degrees(), Some(false));
    let t = st.column("time").unwrap();
    assert_eq!(st.row(0)[t], 0.0);
    assert!((st.row(1)[t] - 1.0 / 60.0).abs() < 1e-9);
    // The labels' angles at the clip's first frame, in radians.
    let labels = odah::formats::npy::read_npz(&rig.join("labels.npz")).unwrap();
    let q = &labels.iter().find(|(n, _)| n == "coordinates").unwrap().1;
    let k = st.column("hip_flexion_r").unwrap();
    let model = odah::render::labels::FittedSubject::load(&fit_dir).unwrap().model;
    let ki = model
        .coordinates
        .iter()
        .position(|c| c.name == "hip_flexion_r")
        .unwrap();
    assert!(
        (st.row(0)[k] - q.data[ki]).abs() < 1e-9,
        "{} vs {}",
        st.row(0)[k],
        q.data[ki]
    );
}

/// An ffmpeg that fails part-way (here a stand-in that writes a stub output
/// and quits after reading a little) ends the render with an error naming
/// the video, leaves no MP4 or `.part` behind, and leaves no ffmpeg running.
/// Runs whether or not ffmpeg is installed. An ffmpeg that does not run at
/// all is refused before anything is rendered.
#[test]
fn a_failing_ffmpeg_is_an_error_and_leaves_no_video() {
    let dir = common::Scratch::new("mp4-fail");
    let fit_dir = fitted_trial(&dir.join("fit"), 48, 1);
    let fake = dir.join("ffmpeg");
    std::fs::write(
        &fake,
        "#!/bin/sh\n[ \"$1\" = -version ] && exit 0\nfor last; do :; done\necho partial > \"$last\"\nhead -c 100 >/dev/null\nexit 1\n",
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let out = dir.join("out");
    let err = odah::render::video::run(&odah::render::video::RenderConfig {
        msaa: 1,
        mp4: true,
        ffmpeg: fake,
        ..render_args(&fit_dir, 1, 160, 90, &out)
    })
    .unwrap_err()
    .to_string();
    assert!(err.contains("ffmpeg") && err.contains(".mp4"), "{err}");
    let mut left = Vec::new();
    let mut todo = vec![out];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                todo.push(p);
            } else if p.to_string_lossy().contains(".mp4") {
                left.push(p);
            }
        }
    }
    assert!(left.is_empty(), "left behind: {left:?}");
    let none = dir.join("out-none");
    let err = odah::render::video::run(&odah::render::video::RenderConfig {
        msaa: 1,
        mp4: true,
        ffmpeg: dir.join("no-such-ffmpeg"),
        ..render_args(&fit_dir, 1, 160, 90, &none)
    })
    .unwrap_err()
    .to_string();
    assert!(err.contains("needs ffmpeg") && err.contains("no-such-ffmpeg"), "{err}");
    assert!(!none.exists(), "an output folder was made");
}

/// Real mocap through stage 2: OpenSim's Rajagopal walking trial (its own
/// scaled model, IK and setup). The setup does not apply the biceps markers,
/// so they are no skin markers: reported apart, out of eq. 3. Over the 39
/// applied markers the fit meets the synthetic skaters' level: eq. 3 within
/// 5 mm for the markers and 10 mm for the joint centres (3.9 and 2.7 mm
/// measured; before, 5.8 and 12.0 mm).
#[test]
fn rajagopal_walk_fits_its_applied_markers_within_5_mm() {
    let Some(fx) = common::fixtures() else { return };
    let r = fx.join("opensim/rajagopal");
    let dir = common::Scratch::new("fit-rajagopal");
    let out = odah::fit::stage::run(&odah::fit::stage::FitConfig {
        model: r.join("opensim-4.6/subject_scaled_walk.osim"),
        motions: vec![r.join("opensim-4.6/ik_walk_acc1e-08.mot")],
        static_trc: Some(r.join("ExpData/static_walk_1.trc")),
        body: "default".into(),
        layout: None,
        out: dir.join("fit"),
        cpu: true,
        settings: FitSettings::default(),
        mesh: false,
        stature: None,
        distance_from_skin: None,
        ik_setup: Some(r.join("IK/ik_setup_walk.xml")),
        joint_offsets: true,
        ctx: Default::default(),
    })
    .unwrap();
    let t = &out.trials[0];
    let unused: Vec<&str> = t.unused_marker_error_m.iter().map(|m| m.0.as_str()).collect();
    assert_eq!(unused, ["R.Biceps", "L.Biceps"]);
    assert_eq!(t.marker_error_m.len(), 39);
    println!(
        "Rajagopal walk, 238 frames: eq. 3 markers {:.2} mm, joints {:.2} mm, worst marker frame {:.1} mm",
        t.mean_marker_error_m * 1e3,
        t.mean_joint_error_m * 1e3,
        t.max_marker_error_m * 1e3
    );
    assert!(t.mean_marker_error_m < 0.005, "{}", t.mean_marker_error_m);
    assert!(t.mean_joint_error_m < 0.010, "{}", t.mean_joint_error_m);
}

/// Tracking cameras (`[cameras] tracking`): one rig per set-up follows the
/// skater through the whole trial (at least 64 frames at 60 fps), and every
/// file that states a camera states the one of its frame: cameras.json's
/// per-frame K, R, t reproject the 3D labels onto the 2D labels, labels.npz
/// holds the same cameras, each frame's Pose2Sim calibration reprojects its
/// frame, and the baseline's reader triangulates the labels back through
/// the per-frame views (through the first frame's, it would miss by metres).
#[test]
fn tracking_cameras_follow_the_skater_and_every_file_agrees_per_frame() {
    let dir = common::Scratch::new("tracking");
    let fit_dir = fitted_trial(&dir, 480, 2);
    let out = dir.join("cams");
    let config = odah::render::camera_setups::CameraConfig {
        tracking: Some(Default::default()),
        ..Default::default()
    };
    let r = odah::render::labels::run(&odah::render::labels::CamerasConfig {
        fit: fit_dir.clone(),
        setups: vec![1, 2, 3, 4],
        config: config.clone(),
        out: out.clone(),
    })
    .unwrap();
    for (setup, lens) in &r.clip_frames {
        assert_eq!(lens.len(), 1, "set-up {setup}: one tracking rig");
        assert!(lens[0].div_ceil(4) >= 64, "set-up {setup}: {} frames", lens[0]);
    }
    let json = |p: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    for setup in 1..=4 {
        let rig = out.join(format!("T1_fast_both_arms/setup{setup}/track00"));
        assert!(
            !rig.join("calibration.toml").exists(),
            "a per-clip calibration for moving cameras"
        );
        let cj = json(&rig.join("cameras.json"));
        let [a, b] = [0, 1].map(|i| cj["frames"][i].as_u64().unwrap() as usize);
        let arrays = odah::formats::npy::read_npz(&rig.join("labels.npz")).unwrap();
        let get = |n: &str| &arrays.iter().find(|(k, _)| k == n).unwrap().1;
        let (p2, p3) = (get("opensim_markers_2d"), get("opensim_markers_3d"));
        let (ck, cr, ct) = (get("camera_K"), get("camera_R"), get("camera_t"));
        let (nf, nm) = (p3.shape[0], p3.shape[1]);
        assert_eq!(nf, b - a);
        let cams = cj["cameras"].as_array().unwrap();
        for (ci, cam) in cams.iter().enumerate() {
            assert_eq!(cam["motion"], "tracking");
            assert!(cam.get("K").is_none(), "one K for a moving camera");
            let m = |key: &str, f: usize, i: usize, j: usize| cam[key][f][i][j].as_f64().unwrap();
            // serde_json's parser may round the last bit.
            let same = |x: f64, y: f64| (x - y).abs() <= 1e-12 * x.abs().max(1.0);
            let mut worst: f64 = 0.0;
            for f in 0..nf {
                for i in 0..3 {
                    assert!(same(
                        ct.data[(ci * nf + f) * 3 + i],
                        cam["t_per_frame"][f][i].as_f64().unwrap()
                    ));
                    for j in 0..3 {
                        assert!(same(
                            ck.data[((ci * nf + f) * 3 + i) * 3 + j],
                            m("K_per_frame", f, i, j)
                        ));
                        assert!(same(
                            cr.data[((ci * nf + f) * 3 + i) * 3 + j],
                            m("R_per_frame", f, i, j)
                        ));
                    }
                }
                for mk in 0..nm {
                    let x: Vec<f64> = (0..3).map(|k| p3.data[(f * nm + mk) * 3 + k]).collect();
                    let c: Vec<f64> = (0..3)
                        .map(|i| {
                            (0..3).map(|j| m("R_per_frame", f, i, j) * x[j]).sum::<f64>()
                                + cam["t_per_frame"][f][i].as_f64().unwrap()
                        })
                        .collect();
                    let u = m("K_per_frame", f, 0, 0) * c[0] / c[2] + m("K_per_frame", f, 0, 2);
                    let v = m("K_per_frame", f, 1, 1) * c[1] / c[2] + m("K_per_frame", f, 1, 2);
                    let i = ((ci * nf + f) * nm + mk) * 2;
                    worst = worst.max((u - p2.data[i]).abs()).max((v - p2.data[i + 1]).abs());
                }
            }
            assert!(
                worst < 0.5,
                "set-up {setup} camera {ci}: labels {worst} px off their frame's camera"
            );
            // The side cameras turned with the skater (the front one looks
            // along the skater's path).
            let z = |f: usize| {
                glam::DVec3::new(
                    m("R_per_frame", f, 2, 0),
                    m("R_per_frame", f, 2, 1),
                    m("R_per_frame", f, 2, 2),
                )
            };
            let turn = z(0).angle_between(z(nf - 1)).to_degrees();
            assert!(
                cam["name"] == "F" || turn > 10.0,
                "set-up {setup} camera {ci} turned {turn}°"
            );
        }
        // Each frame's Pose2Sim calibration (Z-up world) reprojects that frame.
        for f in (0..nf).step_by(37) {
            let cal: toml::Table = std::fs::read_to_string(rig.join(format!("calibration/{:05}.toml", a + f)))
                .unwrap()
                .parse()
                .unwrap();
            for (ci, cam) in cams.iter().enumerate() {
                let s = &cal[cam["name"].as_str().unwrap()];
                let fl = |v: &toml::Value| v.as_float().unwrap();
                let arr = |k: &str| s[k].as_array().unwrap().clone();
                let k: Vec<f64> = arr("matrix")
                    .iter()
                    .flat_map(|r| r.as_array().unwrap().iter().map(fl).collect::<Vec<_>>())
                    .collect();
                let rv: Vec<f64> = arr("rotation").iter().map(fl).collect();
                let t: Vec<f64> = arr("translation").iter().map(fl).collect();
                let rm = odah::body::lbs::rodrigues([rv[0], rv[1], rv[2]]);
                let tv = glam::DVec3::new(t[0], t[1], t[2]);
                for mk in (0..nm).step_by(5) {
                    let x = glam::DVec3::new(
                        p3.data[(f * nm + mk) * 3],
                        p3.data[(f * nm + mk) * 3 + 1],
                        p3.data[(f * nm + mk) * 3 + 2],
                    );
                    let c = rm * glam::DVec3::new(x.z, x.x, x.y) + tv;
                    let (u, v) = (k[0] * c.x / c.z + k[2], k[4] * c.y / c.z + k[5]);
                    let i = ((ci * nf + f) * nm + mk) * 2;
                    let e = (u - p2.data[i]).abs().max((v - p2.data[i + 1]).abs());
                    assert!(
                        e < 1e-3,
                        "set-up {setup} frame {} camera {ci}: Pose2Sim calibration {e} px off",
                        a + f
                    );
                }
            }
        }
        // The baseline's reader gives each frame its own views.
        let rl = odah::evaluation::baseline::load_rig(&rig).unwrap();
        let mut worst: f64 = 0.0;
        for f in (0..nf).step_by(11) {
            for mk in 0..nm {
                let vs: Vec<_> = rl.views.iter().map(|v| &v[f]).collect();
                let obs: Vec<[f64; 2]> = rl.points.iter().map(|c| c[f][mk]).collect();
                let x = odah::evaluation::baseline::triangulate(&vs, &obs).unwrap();
                let want = glam::DVec3::new(
                    p3.data[(f * nm + mk) * 3],
                    p3.data[(f * nm + mk) * 3 + 1],
                    p3.data[(f * nm + mk) * 3 + 2],
                );
                worst = worst.max((x - want).length());
            }
        }
        assert!(worst < 2e-3, "set-up {setup}: triangulated {worst} m off");
    }
    // The same trial and settings give the same files.
    let again = dir.join("again");
    odah::render::labels::run(&odah::render::labels::CamerasConfig {
        fit: fit_dir,
        setups: vec![2],
        config,
        out: again.clone(),
    })
    .unwrap();
    for p in common::files_under(&again.join("T1_fast_both_arms")) {
        let q = out.join(p.strip_prefix(&again).unwrap());
        assert_eq!(
            std::fs::read(&p).unwrap(),
            std::fs::read(&q).unwrap(),
            "{}",
            p.display()
        );
    }
}

/// A tracking rig's render: the scene drawn for each frame's own camera
/// (the rink moves behind the skater), the skater held at its place (the
/// mask's centre stays put while a static camera's would cross a third of
/// the image), the same bytes on a second run, and the two-view export's
/// cameras per video frame under their own keys (no per-clip camera for
/// the published scripts to misuse), equal to cameras.json's.
#[test]
fn tracking_render_holds_the_skater_and_writes_cameras_per_frame() {
    let dir = common::Scratch::new("tracking-render");
    let fit_dir = fitted_trial(&dir, 96, 2);
    // A stand-in encoder: the two-view export needs one to run, not its video.
    let fake = dir.join("ffmpeg");
    std::fs::write(
        &fake,
        "#!/bin/sh\n[ \"$1\" = -version ] && exit 0\nfor last; do :; done\ncat >/dev/null\necho stand-in > \"$last\"\n",
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let (w, h) = (320u32, 180u32);
    let render = |out: &std::path::Path| {
        let mut args = render_args(&fit_dir, 1, w, h, out);
        args.config.tracking = Some(Default::default());
        odah::render::video::run(&odah::render::video::RenderConfig {
            frames: Some((0, 48)),
            msaa: 1,
            seg: true,
            ffmpeg: fake.clone(),
            two_view: Some(out.join("two_view")),
            ..args
        })
        .unwrap()
    };
    let (a, b) = (dir.join("a"), dir.join("b"));
    let r = render(&a);
    assert_eq!((r.videos, r.images), (1, 96));
    render(&b);
    for p in common::files_under(&a) {
        let q = b.join(p.strip_prefix(&a).unwrap());
        assert_eq!(
            std::fs::read(&p).unwrap(),
            std::fs::read(&q).unwrap(),
            "{}",
            p.display()
        );
    }
    let rig = a.join("T1_fast_both_arms/setup1/track00");
    let (mut centres, mut moved) = (Vec::new(), 0.0);
    let mut first: Option<(image::GrayImage, image::RgbImage)> = None;
    for f in (0..48).step_by(47) {
        let mask = image::open(rig.join(format!("L/{f:05}_seg.png"))).unwrap().to_luma8();
        let rgb = image::open(rig.join(format!("L/{f:05}.png"))).unwrap().to_rgb8();
        let body: Vec<(f64, f64)> = mask
            .enumerate_pixels()
            .filter(|(_, _, p)| p.0[0] > 0)
            .map(|(x, y, _)| (x as f64, y as f64))
            .collect();
        assert!(body.len() > 200, "frame {f}: {} skater pixels", body.len());
        let n = body.len() as f64;
        centres.push((
            body.iter().map(|p| p.0).sum::<f64>() / n,
            body.iter().map(|p| p.1).sum::<f64>() / n,
        ));
        if let Some((m0, c0)) = &first {
            // The rink where neither frame shows the skater.
            let (mut differ, mut all) = (0, 0);
            for (x, y, p) in rgb.enumerate_pixels() {
                if mask.get_pixel(x, y).0[0] == 0 && m0.get_pixel(x, y).0[0] == 0 {
                    all += 1;
                    differ += (p != c0.get_pixel(x, y)) as usize;
                }
            }
            moved = differ as f64 / all as f64;
        }
        first = Some((mask, rgb));
    }
    assert!(moved > 0.2, "the rink behind the skater barely changed: {moved}");
    // 47 frames at 240 fps is 2.6 m of the straight: a static camera 5 m
    // away would see the skater cross half its image.
    let (c0, c1) = (centres[0], centres[1]);
    assert!(
        (c0.0 - c1.0).abs() < 0.05 * w as f64 && (c0.1 - c1.1).abs() < 0.05 * h as f64,
        "the skater moved from {c0:?} to {c1:?}"
    );
    assert!((c0.0 / w as f64 - 0.5).abs() < 0.1, "skater at {c0:?}");
    // The two-view export: per-frame cameras at the 60 fps frames.
    let cams: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rig.join("cameras.json")).unwrap()).unwrap();
    let vdir = a.join("two_view/ODAH/video/fit");
    let info = std::fs::read_dir(&vdir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.to_string_lossy().ends_with("_camera_info.npy"))
        .expect("camera_info.npy");
    assert!(
        info.to_string_lossy().contains("-setup1-track00_"),
        "{}",
        info.display()
    );
    let bytes = std::fs::read(&info).unwrap();
    let hl = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let outer = common::pickle::ndarray(&common::pickle::load(&bytes[10 + hl..]));
    let d = common::pickle::dict_of_arrays(&outer.objects[0]);
    let get = |k: &str| d.iter().find(|(n, _)| n == k).map(|(_, a)| a);
    assert!(get("front_camera_matrix").is_none() && get("side_camera_rot_trans").is_none());
    let frames = get("frames").expect("frames");
    assert_eq!(frames.data, (0..48).step_by(4).map(|f| f as f64).collect::<Vec<_>>());
    for (view, ci) in [("front", 0), ("side", 1)] {
        let k = get(&format!("{view}_camera_matrix_per_frame")).unwrap();
        let rt = get(&format!("{view}_camera_rot_trans_per_frame")).unwrap();
        assert_eq!((k.shape.clone(), rt.shape.clone()), (vec![12, 3, 3], vec![12, 3, 4]));
        let cam = &cams["cameras"][ci];
        for (i, &f) in frames.data.iter().enumerate() {
            let f = f as usize;
            for r in 0..3 {
                let near = |x: f64, y: &serde_json::Value| (x - y.as_f64().unwrap()).abs() < 1e-12;
                assert!(near(rt.data[(i * 3 + r) * 4 + 3], &cam["t_per_frame"][f][r]));
                for c in 0..3 {
                    assert!(near(k.data[(i * 3 + r) * 3 + c], &cam["K_per_frame"][f][r][c]));
                    assert!(near(rt.data[(i * 3 + r) * 4 + c], &cam["R_per_frame"][f][r][c]));
                }
            }
        }
    }
}

/// `depth16` is the EXR's depth in whole millimetres (0 where nothing is
/// drawn or beyond 65.535 m), and `bbox`'s box around every skinned vertex
/// holds the skater's mask, which reaches its edges: the raster and the
/// projection agree on where the body is.
#[test]
fn depth16_is_the_depth_in_millimetres_and_boxes_hold_the_mask() {
    let dir = common::Scratch::new("depth16-bbox");
    let fit_dir = fitted_trial(&dir, 240, 2);
    let (w, h) = (320u32, 180u32);
    let out = dir.join("out");
    odah::render::video::run(&odah::render::video::RenderConfig {
        frames: Some((0, 240)),
        msaa: 1,
        seg: true,
        depth: true,
        depth16: true,
        bbox: true,
        ..render_args(&fit_dir, 1, w, h, &out)
    })
    .unwrap();
    let rig = std::fs::read_dir(out.join("T1_fast_both_arms/setup1"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let labels = odah::formats::npy::read_npz(&rig.join("labels.npz")).unwrap();
    let frames: Vec<usize> = labels
        .iter()
        .find(|(k, _)| k == "frames")
        .unwrap()
        .1
        .data
        .iter()
        .map(|&f| f as usize)
        .collect();
    let boxes = odah::formats::npy::read_npz(&rig.join("bboxes.npz")).unwrap();
    let b = &boxes.iter().find(|(k, _)| k == "body_bbox").unwrap().1;
    assert_eq!(b.shape, [2, frames.len(), 4]);
    let (mut compared, mut far) = (0usize, 0usize);
    for (ci, cam) in ["L", "R"].iter().enumerate() {
        for (fi, f) in frames.iter().enumerate().step_by(9) {
            let d16 = image::open(rig.join(format!("{cam}/{f:05}_depth16.png"))).unwrap();
            let image::DynamicImage::ImageLuma16(d16) = d16 else {
                panic!("depth16 is not a 16-bit grey PNG")
            };
            let exr =
                exr::prelude::read_first_flat_layer_from_file(rig.join(format!("{cam}/{f:05}_depth.exr"))).unwrap();
            let z: Vec<f32> = exr.layer_data.channel_data.list[0]
                .sample_data
                .values_as_f32()
                .collect();
            for (p, &zm) in d16.pixels().zip(&z) {
                let mm = p.0[0];
                if zm.is_finite() && (zm as f64 * 1000.0).round() < 65535.5 {
                    assert_eq!(mm as f64, (zm as f64 * 1000.0).round(), "{mm} mm against {zm} m");
                    compared += 1;
                } else {
                    assert_eq!(mm, 0, "{zm} m written as {mm}");
                    far += 1;
                }
            }
            let mask = image::open(rig.join(format!("{cam}/{f:05}_seg.png")))
                .unwrap()
                .to_luma8();
            let bb: Vec<f64> = (0..4).map(|k| b.data[(ci * frames.len() + fi) * 4 + k]).collect();
            let mut ext = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
            for (x, y, p) in mask.enumerate_pixels() {
                if p.0[0] > 0 {
                    // Pixel centres (x + 0.5) are what the raster covers.
                    let (u, v) = (x as f64 + 0.5, y as f64 + 0.5);
                    assert!(
                        u >= bb[0] - 1e-3 && u <= bb[2] + 1e-3 && v >= bb[1] - 1e-3 && v <= bb[3] + 1e-3,
                        "{cam} frame {f}: skater pixel ({u}, {v}) outside its box {bb:?}"
                    );
                    ext = [ext[0].min(u), ext[1].min(v), ext[2].max(u), ext[3].max(v)];
                }
            }
            assert!(ext[0].is_finite(), "{cam} frame {f}: no skater pixel");
            // Inside the image the mask reaches the box's left, top and
            // right edges (a sliver thinner than a pixel may fall between
            // pixel centres); the bottom may lie lower than the mask, where
            // the ice hides a blade's edge dug into it.
            for (k, size) in [(0, w), (1, h), (2, w)] {
                if bb[k] > 1.0 && bb[k] < size as f64 - 1.0 {
                    assert!(
                        (ext[k] - bb[k]).abs() < 1.5,
                        "{cam} frame {f}: box edge {k} at {} px, mask at {}",
                        bb[k],
                        ext[k]
                    );
                }
            }
        }
    }
    assert!(
        compared > 0 && far > 0,
        "{compared} pixels compared, {far} empty or far"
    );
}

/// The render job's first trial rebuilt from the library's parts: the
/// fitted subject, the trial's geometry, camera L of set-up 1's rig `index`
/// at `w`×`h`, and a skinner with the subject's shape.
struct Rebuilt {
    fs: odah::render::labels::FittedSubject,
    tg: odah::render::labels::TrialGeometry,
    cam: odah::render::Camera,
    ctx: odah::gpu::Context,
    skinner: odah::body::lbs_gpu::Skinner,
    subj: odah::body::lbs_gpu::Subject,
}

fn rebuilt(fit_dir: &std::path::Path, w: u32, h: u32, index: usize) -> Rebuilt {
    let fs = odah::render::labels::FittedSubject::load(fit_dir).unwrap();
    let cfg = odah::render::camera_setups::CameraConfig {
        width: w,
        height: h,
        ..Default::default()
    };
    let trial = &fs.subject.trials[0];
    let tg =
        odah::render::labels::TrialGeometry::new(&fs.model, trial, &fs.res, &fs.shaped, &fs.marker_pts, &cfg).unwrap();
    let rigs = odah::render::camera_setups::trial_rigs(&cfg, 1, tg.x_range, tg.lane, &tg.pelvis, &tg.corners).unwrap();
    let cam = rigs.iter().find(|r| r.index == index).unwrap().cameras[0]
        .camera
        .clone();
    let ctx = odah::gpu::Context::new(&Default::default()).unwrap();
    let skinner = odah::body::lbs_gpu::Skinner::new(&ctx, &fs.body, Default::default()).unwrap();
    let subj = skinner.subject(&ctx, &fs.subject.betas).unwrap();
    Rebuilt {
        fs,
        tg,
        cam,
        ctx,
        skinner,
        subj,
    }
}

/// Motion blur: a frame with the shutter open is the mean, in linear light,
/// of its instants drawn one by one (here rebuilt from the library's
/// parts, averaged and encoded in f64 by the test); the bytes repeat.
/// Vignetting and noise change the frames and nothing else: labels,
/// depth and visibility are those of the clean render.
#[test]
fn motion_blur_is_the_mean_of_its_instants_and_effects_leave_the_labels() {
    use odah::render::{capture::Capture, Features};
    let dir = common::Scratch::new("blur");
    let fit_dir = fitted_trial(&dir, 96, 1);
    let (w, h) = (160u32, 90u32);
    let render = |out: &std::path::Path, capture: Capture| {
        odah::render::video::run(&odah::render::video::RenderConfig {
            msaa: 1,
            depth: true,
            capture,
            ..render_args(&fit_dir, 1, w, h, out)
        })
        .unwrap()
    };
    let blur = Capture {
        shutter_s: 1.0 / 240.0,
        blur_samples: 3,
        ..Default::default()
    };
    let (a, b, clean, dev) = (dir.join("a"), dir.join("b"), dir.join("clean"), dir.join("dev"));
    render(&a, blur.clone());
    render(&b, blur.clone());
    render(&clean, Capture::default());
    render(
        &dev,
        Capture {
            vignetting: 0.5,
            noise: 0.02,
            ..Default::default()
        },
    );
    for p in common::files_under(&a) {
        let q = b.join(p.strip_prefix(&a).unwrap());
        assert_eq!(
            std::fs::read(&p).unwrap(),
            std::fs::read(&q).unwrap(),
            "{}",
            p.display()
        );
    }
    // Effects change the frames only.
    let (mut frames_differ, mut same) = (0, 0);
    for p in common::files_under(&clean) {
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        let q = dev.join(p.strip_prefix(&clean).unwrap());
        let (x, y) = (std::fs::read(&p).unwrap(), std::fs::read(&q).unwrap());
        if name.ends_with(".png") {
            frames_differ += (x != y) as usize;
        } else if name == "labels.json" {
            let strip = |v: &[u8]| {
                let mut j: serde_json::Value = serde_json::from_slice(v).unwrap();
                j["appearance"]["capture"] = serde_json::Value::Null;
                j
            };
            assert_eq!(strip(&x), strip(&y), "{}", p.display());
        } else {
            assert_eq!(x, y, "{} changed with the capture effects", p.display());
            same += 1;
        }
    }
    assert!(
        frames_differ > 0 && same > 0,
        "{frames_differ} frames differ, {same} files the same"
    );

    // One frame rebuilt from its instants.
    let rig_dir = std::fs::read_dir(a.join("T1_fast_both_arms/setup1"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .min()
        .unwrap();
    let index: usize = rig_dir.file_name().unwrap().to_string_lossy()[3..].parse().unwrap();
    let f = std::fs::read_dir(rig_dir.join("L"))
        .unwrap()
        .flatten()
        .filter_map(|e| {
            e.file_name()
                .to_string_lossy()
                .strip_suffix(".png")
                .and_then(|s| s.parse::<usize>().ok())
        })
        .min()
        .unwrap()
        + 2;
    let Rebuilt {
        fs,
        tg,
        cam,
        ctx,
        skinner,
        subj,
    } = rebuilt(&fit_dir, w, h, index);
    let (trial, cam) = (&fs.subject.trials[0], &cam);
    let mesh = odah::render::BodyMesh::painted(&ctx, &fs.body, None).unwrap();
    let renderer = odah::render::BodyRenderer::new(&ctx, w, h, 1).unwrap();
    let mut r = odah::render::rink::track(tg.x_range[0], tg.x_range[1], tg.lane);
    r.append(&odah::render::rink::arena(tg.x_range[0], tg.x_range[1], tg.lane));
    let scene = odah::render::SceneMesh::new(&ctx, &r.positions, &r.normals, &r.parts, &r.faces).unwrap();
    let look = odah::render::Look {
        appearance: odah::render::Appearance::draw(1, &trial.trial),
        features: Features::ALL,
    };
    let bg = renderer.background(&ctx, &scene, cam, look).unwrap();
    // 1/240 s at 240 fps is one frame: three instants a third of a frame apart.
    let (poses, transl): (Vec<_>, Vec<_>) = [-1.0 / 3.0, 0.0, 1.0 / 3.0]
        .iter()
        .map(|o| odah::render::capture::pose_at(&trial.poses, &trial.transl, f as f64 + o))
        .unzip();
    let params = odah::body::PoseParams {
        betas: fs.subject.betas.clone(),
        poses,
        transl,
    };
    let posed = skinner.pose(&ctx, &subj, &params, false).unwrap();
    let shadow = odah::render::ShadowBox::around(&tg.corners[f]);
    let decode = |c: u8| {
        let c = c as f64 / 255.0;
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    };
    let encode = |l: f64| {
        let c = if l <= 0.0031308 {
            12.92 * l
        } else {
            1.055 * l.powf(1.0 / 2.4) - 0.055
        };
        (255.0 * c.clamp(0.0, 1.0)).round()
    };
    let mut sum = vec![0.0f64; (w * h * 3) as usize];
    for k in 0..3 {
        let (rgba, _) = renderer
            .render_on(&ctx, &bg, &mesh, &posed, k, cam, look, shadow, false)
            .unwrap();
        for (s, p) in sum.chunks_exact_mut(3).zip(rgba.chunks_exact(4)) {
            for c in 0..3 {
                s[c] += decode(p[c]);
            }
        }
    }
    let got = image::open(rig_dir.join(format!("L/{f:05}.png"))).unwrap().to_rgb8();
    let unblurred = image::open(
        clean
            .join(rig_dir.strip_prefix(&a).unwrap())
            .join(format!("L/{f:05}.png")),
    )
    .unwrap()
    .to_rgb8();
    let (mut off, mut worst, mut blurred) = (0usize, 0.0f64, 0usize);
    for (i, (p, q)) in got.pixels().zip(unblurred.pixels()).enumerate() {
        for c in 0..3 {
            let want = encode(sum[i * 3 + c] / 3.0);
            let d = (p.0[c] as f64 - want).abs();
            worst = worst.max(d);
            off += (d > 0.0) as usize;
        }
        blurred += (p != q) as usize;
    }
    // f32 sums against f64 ones: a level apart where a mean sits on a
    // rounding boundary.
    assert!(
        worst <= 1.0 && off * 1000 < sum.len(),
        "{off} channels off, worst {worst} levels"
    );
    assert!(blurred > 20, "the blur changed only {blurred} pixels");
}

/// Forward optical flow, checked two ways. At the pixels of the skater's
/// visible vertices it is the vertices' own projected motion to the next
/// frame (the skinned mesh, skinned again here and projected in f64). And
/// frame t + 1 sampled where the flow points reproduces frame t on the
/// skater's pixels the occlusion mask keeps, far better than frame t + 1
/// sampled in place: the photometric errors are printed.
#[test]
fn flow_is_the_vertices_motion_and_warps_the_next_frame_onto_this_one() {
    let dir = common::Scratch::new("flow");
    let fit_dir = fitted_trial(&dir, 96, 1);
    let (w, h) = (480u32, 270u32);
    let out = dir.join("out");
    odah::render::video::run(&odah::render::video::RenderConfig {
        msaa: 1,
        depth: true,
        seg: true,
        flow: true,
        ..render_args(&fit_dir, 1, w, h, &out)
    })
    .unwrap();
    let rig_dir = std::fs::read_dir(out.join("T1_fast_both_arms/setup1"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .min()
        .unwrap();
    let index: usize = rig_dir.file_name().unwrap().to_string_lossy()[3..].parse().unwrap();
    let frames: Vec<usize> = std::fs::read_dir(rig_dir.join("L"))
        .unwrap()
        .flatten()
        .filter_map(|e| {
            e.file_name()
                .to_string_lossy()
                .strip_suffix("_flow.exr")
                .and_then(|s| s.parse().ok())
        })
        .collect();
    let f = *frames.iter().min().unwrap() + 3;
    let read_exr = |p: std::path::PathBuf| -> Vec<Vec<f32>> {
        let img = exr::prelude::read_all_flat_layers_from_file(&p).unwrap();
        let layer = &img.layer_data[0];
        let mut chans: Vec<(String, Vec<f32>)> = layer
            .channel_data
            .list
            .iter()
            .map(|c| (c.name.to_string(), c.sample_data.values_as_f32().collect()))
            .collect();
        chans.sort_by(|a, b| b.0.cmp(&a.0));
        chans.into_iter().map(|c| c.1).collect()
    };
    let flow = read_exr(rig_dir.join(format!("L/{f:05}_flow.exr")));
    assert_eq!(flow.len(), 2, "two channels");
    let (fu, fv) = (&flow[0], &flow[1]); // R, G (sorted descending: R before G)
    let depth = &read_exr(rig_dir.join(format!("L/{f:05}_depth.exr")))[0];
    // The skinned vertices at f and f + 1, projected in f64.
    let Rebuilt {
        fs,
        tg: _,
        cam,
        ctx,
        skinner,
        subj,
    } = rebuilt(&fit_dir, w, h, index);
    let (trial, cam) = (&fs.subject.trials[0], &cam);
    let params = odah::body::PoseParams {
        betas: fs.subject.betas.clone(),
        poses: trial.poses[f..f + 2].to_vec(),
        transl: trial.transl[f..f + 2].to_vec(),
    };
    let posed = skinner.pose(&ctx, &subj, &params, false).unwrap();
    let nv = fs.body.num_verts;
    let verts = posed.read_verts(&ctx, nv).unwrap();
    let at = |k: usize, i: usize| {
        glam::DVec3::new(
            verts[(k * nv + i) * 3] as f64,
            verts[(k * nv + i) * 3 + 1] as f64,
            verts[(k * nv + i) * 3 + 2] as f64,
        )
    };
    let (mut checked, mut worst, mut moved) = (0usize, 0.0f64, 0.0f64);
    for i in 0..nv {
        let (Some((u0, v0, z0)), Some((u1, v1, _))) = (cam.project(at(0, i)), cam.project(at(1, i))) else {
            continue;
        };
        let (x, y) = (u0.floor(), v0.floor());
        if x < 1.0 || y < 1.0 || x >= w as f64 - 1.0 || y >= h as f64 - 1.0 {
            continue;
        }
        let p = y as usize * w as usize + x as usize;
        // A vertex on the drawn surface: its pixel shows it.
        if (depth[p] as f64 - z0).abs() > 0.005 {
            continue;
        }
        // The flow at the pixel centre, against the vertex's motion moved
        // by the flow's change across the half pixel between them.
        let want = (u1 - u0, v1 - v0);
        let got = (fu[p] as f64, fv[p] as f64);
        let err = ((got.0 - want.0).powi(2) + (got.1 - want.1).powi(2)).sqrt();
        worst = worst.max(err);
        moved = moved.max((want.0.powi(2) + want.1.powi(2)).sqrt());
        checked += 1;
    }
    eprintln!("flow at {checked} visible vertices: worst {worst:.4} px (motion up to {moved:.2} px)");
    assert!(checked > 200, "only {checked} visible vertices");
    assert!(moved > 2.0, "the skater barely moved: {moved} px");
    assert!(worst < 0.1 + 0.05 * moved, "flow {worst} px off the vertices' motion");
    // Warp frame t + 1 back onto frame t.
    let img = |k: usize| image::open(rig_dir.join(format!("L/{k:05}.png"))).unwrap().to_rgb8();
    let (i0, i1) = (img(f), img(f + 1));
    let mask = image::open(rig_dir.join(format!("L/{f:05}_seg.png")))
        .unwrap()
        .to_luma8();
    let occ = image::open(rig_dir.join(format!("L/{f:05}_flowocc.png")))
        .unwrap()
        .to_luma8();
    let sample = |x: f64, y: f64| -> [f64; 3] {
        let (x, y) = (x - 0.5, y - 0.5);
        let (x0, y0) = (x.floor().max(0.0), y.floor().max(0.0));
        let (ax, ay) = (x - x0, y - y0);
        let px = |xx: f64, yy: f64| i1.get_pixel((xx as u32).min(w - 1), (yy as u32).min(h - 1)).0;
        std::array::from_fn(|c| {
            (1.0 - ax) * (1.0 - ay) * px(x0, y0)[c] as f64
                + ax * (1.0 - ay) * px(x0 + 1.0, y0)[c] as f64
                + (1.0 - ax) * ay * px(x0, y0 + 1.0)[c] as f64
                + ax * ay * px(x0 + 1.0, y0 + 1.0)[c] as f64
        })
    };
    let (mut warped, mut still, mut n, mut hidden) = (0.0, 0.0, 0usize, 0usize);
    for (x, y, m) in mask.enumerate_pixels() {
        if m.0[0] == 0 {
            continue;
        }
        if occ.get_pixel(x, y).0[0] != 0 {
            hidden += 1;
            continue;
        }
        let p = (y * w + x) as usize;
        let (cx, cy) = (x as f64 + 0.5, y as f64 + 0.5);
        let t = i0.get_pixel(x, y).0;
        let a = sample(cx + fu[p] as f64, cy + fv[p] as f64);
        let b = sample(cx, cy);
        for c in 0..3 {
            warped += (a[c] - t[c] as f64).abs();
            still += (b[c] - t[c] as f64).abs();
        }
        n += 3;
    }
    let (warped, still) = (warped / n as f64, still / n as f64);
    eprintln!(
        "frame {} warped onto frame {f} over {} unoccluded skater pixels ({hidden} occluded): \
         {warped:.2} levels mean absolute error, {still:.2} unwarped",
        f + 1,
        n / 3
    );
    assert!(n > 300 * 3, "only {} skater pixels", n / 3);
    assert!(
        warped < 0.5 * still && warped < 8.0,
        "warped {warped}, unwarped {still}"
    );
}
