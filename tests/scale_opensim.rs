//! Scaling the Rajagopal walking subject from the generic model, both
//! ScaleTool steps, against OpenSim 4.6's outputs.

mod common;

use odah::formats::{mot, osim};
use odah::kinematics::scale;
use odah::skeleton::{KinematicProgram, Model};

fn tmpdir(tag: &str) -> common::Scratch {
    common::Scratch::new(&format!("scale-{tag}"))
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Max differences (m, or relative for masses) between two models: marker
/// locations in their bodies, and at the default pose body origins, joint
/// centres and markers in ground; body masses and mass centres.
fn compare(label: &str, ours: &Model, theirs: &Model) -> [f64; 6] {
    let mut names_o: Vec<&str> = ours.markers.iter().map(|m| m.name.as_str()).collect();
    let mut names_t: Vec<&str> = theirs.markers.iter().map(|m| m.name.as_str()).collect();
    names_o.sort();
    names_t.sort();
    assert_eq!(names_o, names_t, "{label}: same marker set");
    let po = KinematicProgram::new(ours)
        .unwrap()
        .pose(&ours.default_coordinates())
        .unwrap();
    let pt = KinematicProgram::new(theirs)
        .unwrap()
        .pose(&theirs.default_coordinates())
        .unwrap();
    let mut loc = (0.0f64, "");
    let mut mk_g = 0.0f64;
    let mut fixed = 0.0f64;
    for (i, m) in ours.markers.iter().enumerate() {
        let j = theirs.markers.iter().position(|x| x.name == m.name).unwrap();
        let t = &theirs.markers[j];
        assert_eq!(ours.bodies[m.frame.body].name, theirs.bodies[t.frame.body].name);
        let d = dist(m.location, t.location);
        assert_eq!(m.fixed, t.fixed, "{label}: {} fixed flag", m.name);
        if m.fixed {
            fixed = fixed.max(d);
        }
        if d > loc.0 {
            loc = (d, &m.name);
        }
        mk_g = mk_g.max(dist(po.markers[i], pt.markers[j]));
    }
    let mut body = 0.0f64;
    let mut com = 0.0f64;
    let mut mass = 0.0f64;
    for (b, bo) in ours.bodies.iter().enumerate() {
        let bt = theirs.body_index(&bo.name).unwrap();
        body = body.max(dist(po.bodies[b].p, pt.bodies[bt].p));
        com = com.max(dist(bo.mass_center, theirs.bodies[bt].mass_center));
        if theirs.bodies[bt].mass > 0.0 {
            mass = mass.max((bo.mass - theirs.bodies[bt].mass).abs() / theirs.bodies[bt].mass);
            // Inertia relative to the largest diagonal term.
            let it = theirs.bodies[bt].inertia;
            let scale = it[0].abs().max(it[1].abs()).max(it[2].abs());
            for (a, b) in bo.inertia.iter().zip(&it) {
                mass = mass.max((a - b).abs() / scale);
            }
        }
    }
    let mut joint = 0.0f64;
    for (j, jo) in ours.joints.iter().enumerate() {
        let jt = theirs.joints.iter().position(|x| x.name == jo.name).unwrap();
        joint = joint.max(dist(po.joint_centres[j], pt.joint_centres[jt]));
    }
    // Also away from the default pose, where the scaled translation
    // functions (knee splines in MultiplierFunctions) are not zero.
    let mut rng = common::Rng(5);
    let (ko, kt) = (
        KinematicProgram::new(ours).unwrap(),
        KinematicProgram::new(theirs).unwrap(),
    );
    for _ in 0..20 {
        let q: Vec<f64> = ours
            .coordinates
            .iter()
            .map(|c| rng.uniform(c.range[0].max(-2.0), c.range[1].min(2.0)))
            .collect();
        let qt: Vec<f64> = theirs
            .coordinates
            .iter()
            .map(|c| q[ours.coordinate_index(&c.name).unwrap()])
            .collect();
        let (a, b) = (ko.pose(&q).unwrap(), kt.pose(&qt).unwrap());
        for (bi, bo) in ours.bodies.iter().enumerate() {
            let bt = theirs.body_index(&bo.name).unwrap();
            body = body.max(dist(a.bodies[bi].p, b.bodies[bt].p));
        }
    }
    println!(
        "{label}: max marker location diff {:.3e} mm ({}; fixed markers {:.2e} mm), markers in ground {:.3e} mm, body origins {:.2e} mm, joint centres {:.2e} mm, mass centres {:.2e} mm, masses and inertias {:.2e} relative",
        loc.0 * 1e3,
        loc.1,
        fixed * 1e3,
        mk_g * 1e3,
        body * 1e3,
        joint * 1e3,
        com * 1e3,
        mass
    );
    [loc.0, mk_g, body.max(joint), com, mass, fixed]
}

/// Static pose against OpenSim's state file (`/jointset/J/C/value`, rad / m):
/// max difference over coordinates in degrees (rotations) and mm.
fn compare_static(label: &str, model: &Model, ours: &std::path::Path, theirs: &std::path::Path) -> (f64, f64) {
    let o = mot::read_mot(ours).unwrap();
    let t = mot::read_mot(theirs).unwrap();
    let (_, qo) = odah::kinematics::forward::motion_to_coordinates(model, &o).unwrap();
    let (mut ang, mut lin) = ((0.0f64, String::new()), 0.0f64);
    for (i, c) in model.coordinates.iter().enumerate() {
        let col = t
            .labels
            .iter()
            .position(|l| l.ends_with(&format!("/{}/value", c.name)))
            .unwrap();
        let d = qo[0][i] - t.row(0)[col];
        if c.motion_type == odah::skeleton::model::MotionType::Translational {
            lin = lin.max(d.abs() * 1e3);
        } else if d.abs().to_degrees() > ang.0 {
            ang = (d.abs().to_degrees(), c.name.clone());
        }
    }
    println!(
        "{label}: static pose vs OpenSim: max angle diff {:.4}° ({}), max translation diff {:.4} mm",
        ang.0, ang.1, lin
    );
    (ang.0, lin)
}

#[test]
fn two_step_scaling_matches_opensim() {
    let Some(d) = common::rajagopal() else { return };
    let os = d.join("opensim-4.6");
    let tmp = tmpdir("walk");
    let step1 = tmp.join("step1.osim");
    let t0 = std::time::Instant::now();
    let r1 = scale::run(
        &d.join("Scale/scale_setup_walk_scaleOnly.xml"),
        &scale::ScaleConfig {
            out: Some(step1.clone()),
            scale_file: Some(tmp.join("scaleSet.xml")),
            static_motion: Some(tmp.join("static1.mot")),
            ..Default::default()
        },
    )
    .unwrap();
    println!(
        "step 1 took {:.3} s; measurements {:?}",
        t0.elapsed().as_secs_f64(),
        r1.measurements
    );

    // Scale factors against OpenSim's scale set (6 significant digits).
    let theirs = scale::read_scale_set(&os.join("scaleSet_applied_walk.xml")).unwrap();
    let ours = scale::read_scale_set(&tmp.join("scaleSet.xml")).unwrap();
    let segs = |v: &[(String, [f64; 3])]| v.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
    assert_eq!(segs(&ours), segs(&theirs), "same entries in the same order");
    let mut worst = (0.0f64, String::new());
    for (seg, st) in &theirs {
        let Some((_, so)) = r1.factors.iter().find(|(n, _)| n == seg) else {
            assert_eq!(st, &[1.0; 3], "{seg}: offset frames are not scaled");
            continue;
        };
        for k in 0..3 {
            let rel = (so[k] - st[k]).abs() / st[k];
            if rel > worst.0 {
                worst = (rel, seg.clone());
            }
        }
        let written = &ours.iter().find(|(n, _)| n == seg).unwrap().1;
        assert_eq!(written, st, "{seg}: written scale set equals OpenSim's to its 6 digits");
    }
    println!("scale factors: max relative difference {:.2e} ({})", worst.0, worst.1);
    assert!(worst.0 < 1e-5, "{worst:?}");

    let m1 = osim::read_osim(&step1).unwrap();
    let t1 = osim::read_osim(&os.join("subject_scaled_walk_step1_scaleOnly.osim")).unwrap();
    let c1 = compare("step 1", &m1, &t1);
    assert!(c1[2] < 1e-6 && c1[3] < 1e-6, "bodies/joints/mass centres {c1:?}");
    assert!(c1[4] < 1e-6, "masses {c1:?}");
    let (a1, l1) = compare_static(
        "step 1",
        &m1,
        &tmp.join("static1.mot"),
        &os.join("scale_static_pose_walk_step1_scaleOnly.mot"),
    );

    // Step 2: marker placement only, on odah's step-1 model.
    let step2 = tmp.join("step2.osim");
    scale::run(
        &d.join("Scale/scale_setup_walk.xml"),
        &scale::ScaleConfig {
            model: Some(step1.clone()),
            out: Some(step2.clone()),
            static_motion: Some(tmp.join("static2.mot")),
            ..Default::default()
        },
    )
    .unwrap();
    // Moved markers differ because OpenSim's static pose is not converged
    // (see placement_at_opensims_pose_reproduces_its_markers); fixed ones are
    // only scaled and must agree.
    assert!(c1[5] < 1e-9, "fixed markers {c1:?}");
    let m2 = osim::read_osim(&step2).unwrap();
    let t2 = osim::read_osim(&os.join("subject_scaled_walk.osim")).unwrap();
    let c2 = compare("step 2", &m2, &t2);
    assert!(c2[2] < 1e-6 && c2[4] < 1e-6, "{c2:?}");
    assert!(c2[5] < 1e-9, "fixed markers {c2:?}");
    let (a2, l2) = compare_static(
        "step 2",
        &m2,
        &tmp.join("static2.mot"),
        &os.join("scale_static_pose_walk.mot"),
    );
    let _ = (a1, a2, l1, l2);
}

#[test]
fn bad_scale_setup_is_an_error_naming_the_file() {
    let tmp = tmpdir("bad");
    let p = tmp.join("bad_scale.xml");
    std::fs::write(
        &p,
        "<OpenSimDocument><ScaleTool><ModelScaler>\n<scaling_order>sideways</scaling_order></ModelScaler></ScaleTool></OpenSimDocument>",
    )
    .unwrap();
    let e = scale::run(&p, &scale::ScaleConfig::default()).unwrap_err().to_string();
    assert!(
        e.contains("bad_scale.xml") && e.contains("line 2") && e.contains("sideways"),
        "{e}"
    );
    std::fs::write(&p, "<OpenSimDocument><ScaleTool/></OpenSimDocument>").unwrap();
    let e = scale::run(&p, &scale::ScaleConfig::default()).unwrap_err().to_string();
    assert!(e.contains("model"), "{e}");
}

/// OpenSim's static pose from its state file (`/jointset/J/C/value`).
fn opensim_static(model: &Model, path: &std::path::Path) -> Vec<f64> {
    let t = mot::read_mot(path).unwrap();
    model
        .coordinates
        .iter()
        .map(|c| {
            let col = t
                .labels
                .iter()
                .position(|l| l.ends_with(&format!("/{}/value", c.name)))
                .unwrap();
            t.row(0)[col]
        })
        .collect()
}

/// Marker placement at OpenSim's own static pose must reproduce OpenSim's
/// placed markers (checks the frame averaging and the transform into the
/// marker's frame); odah's static pose must have an objective no higher
/// than OpenSim's. Returns (odah objective, OpenSim objective, OpenSim's
/// projected gradient).
fn check_placement(
    label: &str,
    before: &Model,
    mp: &odah::kinematics::scale::setup::MarkerPlacerSpec,
    os_pose: &std::path::Path,
    os_model: &std::path::Path,
) -> (f64, f64, f64) {
    use odah::solve::NormalSource;
    let trial = odah::formats::trc::read_trc(mp.marker_file.as_ref().unwrap()).unwrap();
    let sp = scale::static_problem(before, &mp.tasks, &trial, mp.time_range).unwrap();
    let q_os = opensim_static(&sp.ik.model, os_pose);
    let (placed, _) = sp.move_markers(&q_os, -1.0).unwrap();
    let theirs = osim::read_osim(os_model).unwrap();
    let c = compare(&format!("{label} placed at OpenSim's pose"), &placed, &theirs);
    assert!(c[0] < 1e-6, "{c:?}");

    let (q, _) = sp.solve().unwrap();
    let mut p = odah::kinematics::ik::FrameProblem {
        ik: &sp.ik,
        tasks: &sp.tasks,
        targets: &sp.targets,
    };
    let co = p.cost(&sp.ik.parameters(&q)).unwrap();
    let ct = p.cost(&sp.ik.parameters(&q_os)).unwrap();
    // Is OpenSim's pose a stationary point of the objective? The projected
    // gradient there says whether it stopped early.
    let x = sp.ik.parameters(&q_os);
    let ne = p.normal_equations(&x).unwrap();
    let b = &sp.ik.bounds;
    let gt = (0..x.len())
        .filter(|&i| !((x[i] <= b.lo[i] + 1e-9 && ne.jtr[i] > 0.0) || (x[i] >= b.hi[i] - 1e-9 && ne.jtr[i] < 0.0)))
        .map(|i| 2.0 * ne.jtr[i].abs())
        .fold(0.0, f64::max);
    println!(
        "{label} static objective: odah {co:.6}, OpenSim's pose {ct:.6}; projected gradient at OpenSim's pose {gt:.2e}"
    );
    assert!(co <= ct * (1.0 + 1e-9));
    (co, ct, gt)
}

/// Step 1's setup and its model scaled by odah, before marker placement.
fn step1_before_placement(d: &std::path::Path) -> (odah::kinematics::scale::setup::ScaleSetup, Model) {
    let s = odah::kinematics::scale::setup::ScaleSetup::read(&d.join("Scale/scale_setup_walk_scaleOnly.xml")).unwrap();
    let mut generic = osim::read_osim(s.model_file.as_ref().unwrap()).unwrap();
    let ms = scale::read_marker_set(s.marker_set_file.as_ref().unwrap(), &generic).unwrap();
    scale::update_marker_set(&mut generic, ms);
    let sc = s.scaler.as_ref().unwrap();
    let trial1 = odah::formats::trc::read_trc(sc.marker_file.as_ref().unwrap()).unwrap();
    let f = scale::compute_scale_factors(&generic, sc, Some(&trial1)).unwrap();
    let scaled = scale::scale_model(&generic, &f.bodies, sc.preserve_mass_distribution, s.mass).unwrap();
    (s, scaled)
}

#[test]
fn placement_at_opensims_pose_reproduces_its_markers() {
    use odah::kinematics::scale::setup::ScaleSetup;
    let Some(d) = common::rajagopal() else { return };
    let os = d.join("opensim-4.6");
    // Step 1: the scaled model before placement, rebuilt with odah.
    let (s, scaled) = step1_before_placement(&d);
    check_placement(
        "step 1",
        &scaled,
        s.placer.as_ref().unwrap(),
        &os.join("scale_static_pose_walk_step1_scaleOnly.mot"),
        &os.join("subject_scaled_walk_step1_scaleOnly.osim"),
    );
    // Step 2 on OpenSim's own step-1 model.
    let s2 = ScaleSetup::read(&d.join("Scale/scale_setup_walk.xml")).unwrap();
    let m1 = osim::read_osim(&os.join("subject_scaled_walk_step1_scaleOnly.osim")).unwrap();
    check_placement(
        "step 2",
        &m1,
        s2.placer.as_ref().unwrap(),
        &os.join("scale_static_pose_walk.mot"),
        &os.join("subject_scaled_walk.osim"),
    );
}

/// odah's marker placement against OpenSim's MarkerPlacer run to
/// convergence: OpenSim 4.6's own placer never sets its IK accuracy, so
/// its static pose stops at the assembler's default 1e-4 (objectives
/// 0.308 and 0.141 m², against 0.283 and 0.108 converged).
/// tools/opensim_converged_placement.py reruns OpenSim's placer step by step
/// with the accuracy at 1e-11. It checks that at the default accuracy it
/// reproduces OpenSim's own outputs to 1e-9 m, and writes the converged
/// pose, objective and placed markers to tests/data. odah must reach the
/// same objective and place every marker within 0.1 mm of OpenSim's (the
/// issue asks for 1 mm). The hundredths of a millimetre left come from
/// forearm rotation, which the static markers barely constrain.
#[test]
fn placement_matches_opensims_converged_placer() {
    use odah::kinematics::scale::setup::ScaleSetup;
    use odah::solve::NormalSource;
    let Some(d) = common::rajagopal() else { return };
    let os = d.join("opensim-4.6");
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/opensim_placement_converged.json");
    let reference: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    // Step 1's model before placement, rebuilt with odah; step 2 on OpenSim's step-1 model.
    let (s1, before1) = step1_before_placement(&d);
    let s2 = ScaleSetup::read(&d.join("Scale/scale_setup_walk.xml")).unwrap();
    let before2 = osim::read_osim(&os.join("subject_scaled_walk_step1_scaleOnly.osim")).unwrap();
    for (step, before, setup) in [("step1", &before1, &s1), ("step2", &before2, &s2)] {
        let r = &reference[step];
        let mp = setup.placer.as_ref().unwrap();
        let trial = odah::formats::trc::read_trc(mp.marker_file.as_ref().unwrap()).unwrap();
        let sp = scale::static_problem(before, &mp.tasks, &trial, mp.time_range).unwrap();
        let (q, _) = sp.solve().unwrap();
        let mut p = odah::kinematics::ik::FrameProblem {
            ik: &sp.ik,
            tasks: &sp.tasks,
            targets: &sp.targets,
        };
        let ours = p.cost(&sp.ik.parameters(&q)).unwrap();
        let theirs = r["objective"].as_f64().unwrap();
        let (placed, _) = sp.move_markers(&q, -1.0).unwrap();
        let mut worst = (0.0f64, String::new());
        let markers = r["markers"].as_object().unwrap();
        for (name, m) in markers {
            let ours_m = placed
                .markers
                .iter()
                .find(|x| &x.name == name)
                .unwrap_or_else(|| panic!("{step}: odah's placed model lacks {name}"));
            assert_eq!(
                placed.bodies[ours_m.frame.body].name,
                m["body"].as_str().unwrap(),
                "{step} {name}"
            );
            let loc: Vec<f64> = m["location"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            let dd = dist(ours_m.location, [loc[0], loc[1], loc[2]]);
            if dd > worst.0 {
                worst = (dd, name.clone());
            }
        }
        println!(
            "{step}: static objective odah {ours:.9} m², OpenSim converged {theirs:.9} m²; placed markers within {:.4} mm \
             of OpenSim's converged placer ({}, {} markers)",
            worst.0 * 1e3,
            worst.1,
            markers.len()
        );
        assert!(
            ours <= theirs * (1.0 + 1e-6),
            "{step}: objective {ours} above OpenSim's converged {theirs}"
        );
        assert!(
            worst.0 < 1e-4,
            "{step}: {} placed {:.3} mm from OpenSim's",
            worst.1,
            worst.0 * 1e3
        );
    }
}

/// A scale setup that names a body the model lacks (opensim-models'
/// Gait2392 example names patella bodies its model does not have) scales
/// as OpenSim's ModelScaler does: the name is passed over, every other
/// factor is the same.
#[test]
fn a_scale_setup_naming_a_missing_body_scales_the_rest_as_before() {
    let Some(d) = common::rajagopal() else { return };
    let tmp = tmpdir("missing-body");
    let text = std::fs::read_to_string(d.join("Scale/scale_setup_walk_scaleOnly.xml")).unwrap();
    let abs = |rel: &str| d.join("Scale").join(rel).to_str().unwrap().to_string();
    let text = text
        .replace("../generic_unscaled.osim", &abs("../generic_unscaled.osim"))
        .replace("markerset_walk_preScale.xml", &abs("markerset_walk_preScale.xml"))
        .replace("../ExpData/static_walk_1.trc", &abs("../ExpData/static_walk_1.trc"));
    let odd = text.replacen(
        "<BodyScale name=\"pelvis\">",
        "<BodyScale name=\"kneecap_r\"><axes> X Y Z </axes></BodyScale><BodyScale name=\"pelvis\">",
        1,
    );
    assert_ne!(odd, text);
    let mut factors = Vec::new();
    for (name, t) in [("plain", &text), ("odd", &odd)] {
        let setup = tmp.join(format!("{name}.xml"));
        std::fs::write(&setup, t).unwrap();
        let r = scale::run(
            &setup,
            &scale::ScaleConfig {
                out: Some(tmp.join(format!("{name}.osim"))),
                scale_file: Some(tmp.join(format!("{name}_scaleSet.xml"))),
                static_motion: Some(tmp.join(format!("{name}_static.mot"))),
                ..Default::default()
            },
        )
        .unwrap();
        factors.push(r.factors);
    }
    assert!(!factors[0].is_empty());
    assert_eq!(factors[0], factors[1]);
}
