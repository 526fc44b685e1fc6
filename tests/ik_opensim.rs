//! IK on the Rajagopal walking trial against OpenSim 4.6's converged solution
//! (accuracy 1e-8) with OpenSim's own scaled model.

mod common;

use odah::formats::{mot, osim, trc};
use odah::kinematics::forward::motion_to_coordinates;
use odah::kinematics::ik::{self, FrameProblem, IkModel, IkSetup, IkTasks};
use odah::skeleton::model::MotionType;
use odah::solve::NormalSource;

fn tmpdir(tag: &str) -> common::Scratch {
    common::Scratch::new(&format!("ik-{tag}"))
}

#[test]
fn walking_ik_matches_opensim_1e8() {
    let Some(d) = common::rajagopal() else { return };
    let os = d.join("opensim-4.6");
    let tmp = tmpdir("walk");
    let out = tmp.join("ik.mot");
    let errs = tmp.join("ik_errors.sto");
    let opts = ik::IkConfig {
        model: Some(os.join("subject_scaled_walk.osim")),
        output_motion: Some(out.clone()),
        errors_file: Some(errs.clone()),
        locations_file: Some(tmp.join("loc.sto")),
        ..Default::default()
    };
    let setup = d.join("IK/ik_setup_walk.xml");
    let rep = ik::run(Some(&setup), &opts).unwrap();
    println!(
        "odah CPU IK: {} frames, {} markers, {:.3} s, {:.1} frames/s, {:.1} proposals/frame, {} unconverged; total RMSE {:.4} mm",
        rep.frames,
        rep.markers,
        rep.solve_seconds,
        rep.frames_per_second,
        rep.mean_iterations,
        rep.unconverged_frames,
        rep.total_rmse * 1e3
    );
    assert_eq!(rep.frames, 238);
    assert_eq!(rep.markers, 39);
    assert_eq!(rep.unconverged_frames, 0);

    let model = osim::read_osim(&os.join("subject_scaled_walk.osim")).unwrap();
    let ours = mot::read_mot(&out).unwrap();
    let theirs = mot::read_mot(&os.join("ik_walk_acc1e-08.mot")).unwrap();
    assert_eq!(ours.labels, theirs.labels, "same columns in the same order");
    assert_eq!(ours.in_degrees(), Some(true));
    let (t_o, q_o) = motion_to_coordinates(&model, &ours).unwrap();
    let (t_t, q_t) = motion_to_coordinates(&model, &theirs).unwrap();
    assert_eq!(t_o.len(), t_t.len());
    for (a, b) in t_o.iter().zip(&t_t) {
        assert!((a - b).abs() < 1e-9);
    }

    // Objective of both solutions under odah's problem: odah's must never be
    // higher (it may only differ where the markers barely constrain a
    // coordinate and the objective is flat).
    let ikm = IkModel::new(model.clone()).unwrap();
    let s = IkSetup::read(&setup).unwrap();
    let data = trc::read_trc(&d.join("ExpData/motion_capture_walk.trc")).unwrap();
    let tasks = IkTasks::resolve(&ikm, &s.tasks, &data.markers).unwrap();
    let cols = tasks.trc_columns(&data);
    let frames = ik::frames_in_range(&data, s.time_range);
    let mut worse = 0;
    let mut max_rel = 0.0f64;
    for (i, &f) in frames.iter().enumerate() {
        let tg = tasks.targets(&data, &cols, f, data.to_metres().unwrap());
        let mut p = FrameProblem {
            ik: &ikm,
            tasks: &tasks,
            targets: &tg,
        };
        let co = p.cost(&ikm.parameters(&q_o[i])).unwrap();
        let ct = p.cost(&ikm.parameters(&q_t[i])).unwrap();
        max_rel = max_rel.max((co - ct) / ct);
        if co > ct * (1.0 + 1e-9) {
            worse += 1;
        }
    }
    println!("objective: odah − OpenSim relative, max over frames {max_rel:.3e}; frames where odah is higher: {worse}");
    // OpenSim at the setup's own accuracy (1e-5) is not converged: its
    // objective is higher than odah's in every frame.
    let loose = mot::read_mot(&os.join("ik_walk_acc1e-05.mot")).unwrap();
    let (_, q_l) = motion_to_coordinates(&model, &loose).unwrap();
    let (mut excess, mut above, mut dmax) = (0.0f64, 0, 0.0f64);
    for (i, &f) in frames.iter().enumerate() {
        let tg = tasks.targets(&data, &cols, f, data.to_metres().unwrap());
        let mut p = FrameProblem {
            ik: &ikm,
            tasks: &tasks,
            targets: &tg,
        };
        let co = p.cost(&ikm.parameters(&q_o[i])).unwrap();
        let cl = p.cost(&ikm.parameters(&q_l[i])).unwrap();
        excess = excess.max((cl - co) / co);
        above += usize::from(cl > co);
        for (c, coord) in model.coordinates.iter().enumerate() {
            if coord.motion_type != MotionType::Translational {
                dmax = dmax.max((q_l[i][c] - q_o[i][c]).abs().to_degrees());
            }
        }
    }
    println!(
        "OpenSim at 1e-5: objective above odah's in {above}/{} frames (by up to {:.2e} relative); max angle difference {dmax:.3}°",
        frames.len(),
        excess
    );
    assert!(above * 10 >= frames.len() * 9);

    println!(
        "{:<22} {:>12} {:>12}   (deg, or mm for translations)",
        "coordinate", "max |Δ|", "RMS Δ"
    );
    let mut worst_rms = 0.0f64;
    let mut table_ok = true;
    for (c, coord) in model.coordinates.iter().enumerate() {
        let scale = match coord.motion_type {
            MotionType::Translational => 1e3,
            _ => 180.0 / std::f64::consts::PI,
        };
        let d: Vec<f64> = q_o.iter().zip(&q_t).map(|(a, b)| (a[c] - b[c]) * scale).collect();
        let max = d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let rms = (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt();
        let argmax = d
            .iter()
            .enumerate()
            .fold(0, |b, (i, v)| if v.abs() > d[b].abs() { i } else { b });
        println!("{:<22} {:>12.6} {:>12.6}  (worst frame {argmax})", coord.name, max, rms);
        // OpenSim's interior-point optimiser stops short of an active bound
        // (the .mot holds 8 decimals of degrees, hence 1e-7 rad)
        // (pro_sup at 89.87° for a 90° limit); odah reaches it, with an
        // objective no higher (asserted above). Elsewhere odah must agree
        // far tighter than the 0.1° RMS / 0.5° max.
        let at_bound = coord.clamped
            && q_o.iter().zip(&d).all(|(q, dv)| {
                dv.abs() < 0.02 || (q[c] - coord.range[0]).abs() < 1e-7 || (q[c] - coord.range[1]).abs() < 1e-7
            });
        let ok = match coord.motion_type {
            MotionType::Translational => max < 0.01,
            _ if at_bound => rms < 0.5 && max < 0.5,
            _ => rms < 0.01 && max < 0.05,
        };
        if !ok {
            println!("  ^ out of tolerance");
        }
        table_ok &= ok;
        if coord.motion_type != MotionType::Translational {
            worst_rms = worst_rms.max(rms);
        }
    }
    println!("worst angle RMS difference {worst_rms:.6}°");
    assert_eq!(worse, 0, "odah's objective is higher than OpenSim's in {worse} frames");
    assert!(table_ok);

    // Marker errors per frame against OpenSim's .sto.
    let eo = mot::read_mot(&errs).unwrap();
    let et = mot::read_mot(&os.join("ik_walk_acc1e-08_ik_marker_errors.sto")).unwrap();
    assert_eq!(eo.labels, et.labels);
    let mut dmax = [0.0f64; 3];
    let (mut so, mut stt) = (0.0, 0.0);
    for r in 0..et.num_rows() {
        for (k, m) in dmax.iter_mut().enumerate() {
            *m = m.max((eo.row(r)[k + 1] - et.row(r)[k + 1]).abs());
        }
        so += eo.row(r)[2];
        stt += et.row(r)[2];
    }
    let n = et.num_rows() as f64;
    println!(
        "marker errors vs OpenSim: max |Δ total_squared| {:.3e} m², |Δ RMS| {:.3e} m, |Δ max| {:.3e} m; mean RMS odah {:.5} mm, OpenSim {:.5} mm",
        dmax[0],
        dmax[1],
        dmax[2],
        so / n * 1e3,
        stt / n * 1e3
    );
    assert!(dmax[1] < 1e-4 && dmax[2] < 1e-3, "{dmax:?}");
    assert!(so / n <= stt / n + 1e-7);

    // The method's total RMSE (eq. 2) of OpenSim's solution, from its model
    // marker locations, against odah's.
    let loc = mot::read_mot(&os.join("ik_walk_acc1e-08_ik_model_marker_locations.sto")).unwrap();
    let to_m = data.to_metres().unwrap();
    let res: Vec<Vec<[f64; 3]>> = frames
        .iter()
        .enumerate()
        .map(|(i, &f)| {
            let tg = tasks.targets(&data, &cols, f, to_m);
            tasks
                .markers
                .iter()
                .enumerate()
                .map(|(k, t)| {
                    let c = loc.column(&format!("{}_tx", t.name)).unwrap();
                    let row = loc.row(i);
                    [row[c] - tg[k][0], row[c + 1] - tg[k][1], row[c + 2] - tg[k][2]]
                })
                .collect()
        })
        .collect();
    let os_total = odah::kinematics::metrics::total_rmse(&odah::kinematics::metrics::marker_rmse(&res));
    println!(
        "total RMSE (eq. 2): odah {:.5} mm, OpenSim {:.5} mm",
        rep.total_rmse * 1e3,
        os_total * 1e3
    );
    assert!((rep.total_rmse - os_total).abs() < 1e-4);
}

#[test]
fn output_file_layout_matches_opensim() {
    let Some(d) = common::rajagopal() else { return };
    let os = d.join("opensim-4.6");
    let tmp = tmpdir("layout");
    let setup = d.join("IK/ik_setup_walk.xml");
    // Two frames suffice for the layout.
    let text = std::fs::read_to_string(&setup)
        .unwrap()
        .replace("<time_range> 0 2.3700</time_range>", "<time_range> 0 0.01</time_range>");
    let setup2 = tmp.join("ik_setup.xml");
    std::fs::write(&setup2, text.replace("../ExpData", d.join("ExpData").to_str().unwrap())).unwrap();
    let out = tmp.join("o.mot");
    let errs = tmp.join("e.sto");
    ik::run(
        Some(&setup2),
        &ik::IkConfig {
            model: Some(os.join("subject_scaled_walk.osim")),
            output_motion: Some(out.clone()),
            errors_file: Some(errs.clone()),
            ..Default::default()
        },
    )
    .unwrap();
    let ours = std::fs::read_to_string(&out).unwrap();
    let theirs = std::fs::read_to_string(os.join("ik_walk_acc1e-08.mot")).unwrap();
    let ol: Vec<&str> = ours.lines().collect();
    let tl: Vec<&str> = theirs.lines().collect();
    for i in 0..11 {
        if i == 2 {
            assert_eq!(ol[i], "nRows=2");
        } else {
            assert_eq!(ol[i], tl[i], "header line {}", i + 1);
        }
    }
    // Same field widths: the same count of characters per field.
    let wo: Vec<usize> = ol[11].split('\t').map(str::len).collect();
    let wt: Vec<usize> = tl[11].split('\t').map(str::len).collect();
    assert_eq!(wo, wt);
    let eo = std::fs::read_to_string(&errs).unwrap();
    let et = std::fs::read_to_string(os.join("ik_walk_acc1e-08_ik_marker_errors.sto")).unwrap();
    for (i, (a, b)) in eo.lines().zip(et.lines()).take(7).enumerate() {
        if i != 2 {
            assert_eq!(a, b);
        }
    }
}

#[test]
fn bad_setup_is_an_error_naming_the_file() {
    let tmp = tmpdir("bad");
    let p = tmp.join("bad.xml");
    std::fs::write(
        &p,
        "<OpenSimDocument><InverseKinematicsTool><accuracy>fast</accuracy></InverseKinematicsTool></OpenSimDocument>",
    )
    .unwrap();
    let e = ik::run(Some(&p), &ik::IkConfig::default()).unwrap_err().to_string();
    assert!(e.contains("bad.xml"), "{e}");
    let e = ik::run(Some(&tmp.join("missing.xml")), &ik::IkConfig::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.xml"), "{e}");
    let e = ik::run(None, &ik::IkConfig::default()).unwrap_err().to_string();
    assert!(e.contains("model"), "{e}");
}

/// A `from_file` coordinate task with a huge weight pins its coordinate to
/// the coordinate file's values, frame by frame (OpenSim's 1e-8 angles of
/// the left humerus rotation, offset by 5° so the pull is visible).
#[test]
fn from_file_coordinate_task_follows_the_file() {
    let Some(d) = common::rajagopal() else { return };
    let os = d.join("opensim-4.6");
    let tmp = tmpdir("fromfile");
    let model = osim::read_osim(&os.join("subject_scaled_walk.osim")).unwrap();
    let mut st = mot::read_mot(&os.join("ik_walk_acc1e-08.mot")).unwrap();
    let col = st.column("arm_rot_l").unwrap();
    let nl = st.labels.len();
    for r in 0..st.num_rows() {
        st.data[r * nl + col] += 5.0;
    }
    let cfile = tmp.join("coords.mot");
    mot::write_mot(&st, &cfile).unwrap();
    let text = std::fs::read_to_string(d.join("IK/ik_setup_walk.xml"))
        .unwrap()
        .replace("../ExpData", d.join("ExpData").to_str().unwrap())
        .replace("<coordinate_file>Unassigned</coordinate_file>", &format!("<coordinate_file>{}</coordinate_file>", cfile.display()))
        .replace("<time_range> 0 2.3700</time_range>", "<time_range> 0 0.19</time_range>")
        .replace(
            "<objects>",
            "<objects><IKCoordinateTask name=\"arm_rot_l\"><apply>true</apply><weight>1e8</weight><value_type>from_file</value_type></IKCoordinateTask>",
        );
    let setup = tmp.join("ik_from_file.xml");
    std::fs::write(&setup, text).unwrap();
    let out = tmp.join("o.mot");
    ik::run(
        Some(&setup),
        &ik::IkConfig {
            model: Some(os.join("subject_scaled_walk.osim")),
            output_motion: Some(out.clone()),
            errors_file: Some(tmp.join("e.sto")),
            ..Default::default()
        },
    )
    .unwrap();
    let (_, q) = motion_to_coordinates(&model, &mot::read_mot(&out).unwrap()).unwrap();
    let (_, qf) = motion_to_coordinates(&model, &st).unwrap();
    let c = model.coordinate_index("arm_rot_l").unwrap();
    assert_eq!(q.len(), 20);
    for (i, qi) in q.iter().enumerate() {
        let dd = (qi[c] - qf[i][c]).to_degrees();
        assert!(dd.abs() < 0.01, "frame {i}: {dd}° from the file's value");
    }
    // Without a coordinate file the task is an error naming the task.
    let e = IkTasks::resolve(
        &IkModel::new(model).unwrap(),
        &IkSetup::read(&setup).unwrap().tasks,
        &["R.ASIS".to_string()],
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("arm_rot_l") && e.contains("coordinate_file"), "{e}");
}
