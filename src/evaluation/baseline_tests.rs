//! The baseline estimator by hand: P = K [R | t], the rig files as written,
//! which rig a frame is triangulated from, what a view does not see, and the
//! noise's scale and determinism.

use super::*;
use crate::formats::npy::{write_npz, Array, DType};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("odah-baseline-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const K: [[f64; 3]; 3] = [[1000.0, 0.0, 960.0], [0.0, 1000.0, 540.0], [0.0, 0.0, 1.0]];
const ID: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
/// Looks along world +x from x = -5: x_cam = -z, y_cam = y, z_cam = x + 5.
const SIDE: [[f64; 3]; 3] = [[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]];

/// Two views 90° apart, 5 m from the origin.
fn views() -> Vec<View> {
    vec![
        View::new(K, ID, [0.0, 0.0, 5.0], [1920.0, 1080.0]),
        View::new(K, SIDE, [0.0, 0.0, 5.0], [1920.0, 1080.0]),
    ]
}

fn project(v: &View, x: [f64; 3]) -> [f64; 2] {
    let h: [f64; 3] = std::array::from_fn(|r| (0..3).map(|k| v.p[r][k] * x[k]).sum::<f64>() + v.p[r][3]);
    [h[0] / h[2], h[1] / h[2]]
}

#[test]
fn a_view_is_k_times_r_and_t_and_projects_as_the_camera_does() {
    let k = [[2.0, 0.0, 3.0], [0.0, 5.0, 7.0], [0.0, 0.0, 1.0]];
    let r = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
    let v = View::new(k, r, [1.0, 2.0, 3.0], [10.0, 20.0]);
    assert_eq!(
        v.p,
        [[0.0, -2.0, 3.0, 11.0], [5.0, 0.0, 7.0, 31.0], [0.0, 0.0, 1.0, 3.0]]
    );
    assert_eq!(v.size, [10.0, 20.0]);
    let c = crate::render::Camera {
        width: 640,
        height: 480,
        fx: 800.0,
        fy: 750.0,
        cx: 300.0,
        cy: 250.0,
        r: SIDE,
        t: [0.1, -0.2, 4.0],
    };
    let v = View::from_camera(&c);
    assert_eq!(v.size, [640.0, 480.0]);
    let x = [0.3, 0.4, -0.5];
    let (u, w, _) = c.project(glam::DVec3::from(x)).unwrap();
    let got = project(&v, x);
    assert!(
        (got[0] - u).abs() < 1e-9 && (got[1] - w).abs() < 1e-9,
        "{got:?} vs ({u}, {w})"
    );
}

#[test]
fn triangulation_needs_two_distinct_views() {
    let vs = views();
    let x = [0.1, -0.2, 0.3];
    let obs = [project(&vs[0], x), project(&vs[1], x)];
    let got = triangulate(&[&vs[0], &vs[1]], &obs).unwrap();
    assert!((got - DVec3::from(x)).length() < 1e-12, "{got}");
    assert!(triangulate(&[&vs[0]], &obs[..1]).is_none(), "one view");
    assert!(
        triangulate(&[&vs[0], &vs[0]], &[obs[0], obs[0]]).is_none(),
        "the same view twice"
    );
    assert!(
        triangulate(&[&vs[0], &vs[1]], &[obs[0], [f64::NAN, 1.0]]).is_none(),
        "a NaN"
    );
}

/// Visibility of camera × frame × marker, C order: irregular, so that a
/// transposed or mis-strided index reads other values.
const VISIBLE: [u8; 12] = [1, 0, 0, 1, 1, 1, 0, 1, 0, 0, 1, 0];

/// A view 5 m from the origin, turned by `deg` about the vertical.
fn turned(deg: f64) -> View {
    let (s, c) = deg.to_radians().sin_cos();
    View::new(
        K,
        [[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]],
        [0.0, 0.0, 5.0],
        [1920.0, 1080.0],
    )
}

/// Exact views give the point back for narrow baselines (two cameras along
/// the straight) as for wide ones, and from more than two views.
#[test]
fn triangulation_is_exact_from_narrow_wide_and_many_views() {
    let x = [0.1, -0.2, 0.3];
    for deg in [2.0, 5.0, 10.0, 30.0, 45.0, 90.0, 135.0] {
        let vs = [turned(0.0), turned(deg)];
        let obs = [project(&vs[0], x), project(&vs[1], x)];
        let got = triangulate(&[&vs[0], &vs[1]], &obs).unwrap_or_else(|| panic!("{deg}°: no point"));
        assert!((got - DVec3::from(x)).length() < 1e-9, "{deg}°: {got}");
    }
    let vs = [turned(0.0), turned(40.0), turned(80.0), turned(-30.0)];
    let obs: Vec<[f64; 2]> = vs.iter().map(|v| project(v, x)).collect();
    for n in [3, 4] {
        let refs: Vec<&View> = vs[..n].iter().collect();
        let got = triangulate(&refs, &obs[..n]).unwrap_or_else(|| panic!("{n} views: no point"));
        assert!((got - DVec3::from(x)).length() < 1e-12, "{n} views: {got}");
    }
}

/// A camera of a test rig: R, t and frame rate (K and the image size are
/// the tests' own).
type Cam = ([[f64; 3]; 3], [f64; 3], f64);

/// Writes a rig folder as the pipeline does: cameras.json, labels.json and
/// labels.npz, its 2D points `pts` laid out [camera, frame, marker, uv]
/// (as many markers as `pts` holds, which a broken rig makes differ from
/// `markers`).
fn write_rig_files(dir: &Path, cams: &[Cam], markers: &[&str], pts: Vec<f64>, frames: &[f64], times: &[f64]) {
    std::fs::create_dir_all(dir).unwrap();
    let json: Vec<serde_json::Value> = cams
        .iter()
        .map(|(r, t, fps)| serde_json::json!({"K": K, "R": r, "t": t, "width": 1920, "height": 1080, "fps": fps}))
        .collect();
    let write = |name: &str, v: serde_json::Value| std::fs::write(dir.join(name), v.to_string()).unwrap();
    write("cameras.json", serde_json::json!({ "cameras": json }));
    write("labels.json", serde_json::json!({ "opensim_markers": markers }));
    let n = times.len();
    let per_frame = pts.len() / (cams.len() * n * 2);
    let pts = Array::new(vec![cams.len(), n, per_frame, 2], pts, DType::F64);
    let frames = Array::new(vec![n], frames.to_vec(), DType::I64);
    let times = Array::new(vec![n], times.to_vec(), DType::F64);
    write_npz(
        &dir.join("labels.npz"),
        &[("opensim_markers_2d", &pts), ("frames", &frames), ("times", &times)],
    )
    .unwrap();
}

/// Writes a rig folder: two cameras, three frames, two markers; every 2D
/// value encodes its camera, frame, marker and axis.
fn write_rig(dir: &Path, markers: &[&str], visibility: Option<(&str, Vec<usize>)>) {
    let cams = [(ID, [0.0, 0.0, 5.0], 30.0), (SIDE, [0.5, 0.25, 4.0], 240.0)];
    let code = |c: usize, f: usize, m: usize, k: usize| (c * 1000 + f * 100 + m * 10 + k) as f64;
    let mut pts = Vec::new();
    for c in 0..2 {
        for f in 0..3 {
            for m in 0..2 {
                pts.extend([code(c, f, m, 0), code(c, f, m, 1)]);
            }
        }
    }
    write_rig_files(dir, &cams, markers, pts, &[5.0, 6.0, 7.0], &[0.05, 0.06, 0.07]);
    if let Some((name, shape)) = visibility {
        let n = shape.iter().product::<usize>();
        let data = (0..n).map(|i| VISIBLE[i % VISIBLE.len()] as f64).collect();
        let a = Array::new(shape, data, DType::U8);
        write_npz(&dir.join("visibility.npz"), &[(name, &a)]).unwrap();
    }
}

#[test]
fn a_rig_folder_reads_back_as_written() {
    let d = scratch("rig");
    write_rig(&d, &["M0", "M1"], None);
    let r = load_rig(&d).unwrap();
    assert_eq!(r.views.len(), 2);
    assert_eq!(
        r.views[1][2].p,
        View::new(K, SIDE, [0.5, 0.25, 4.0], [1920.0, 1080.0]).p
    );
    assert_eq!(r.views[0][0].size, [1920.0, 1080.0]);
    assert_eq!(r.views[0].len(), 3, "a static camera's view at every frame");
    assert_eq!(r.fps, 240.0, "the rate of the cameras (the last one read)");
    assert_eq!(r.frames, [5, 6, 7]);
    assert_eq!(r.times, [0.05, 0.06, 0.07]);
    assert_eq!(r.markers, ["M0", "M1"]);
    for c in 0..2 {
        for f in 0..3 {
            for m in 0..2 {
                let want = [0, 1].map(|k| (c * 1000 + f * 100 + m * 10 + k) as f64);
                assert_eq!(r.points[c][f][m], want, "camera {c} frame {f} marker {m}");
            }
        }
    }
    assert!(r.visible.is_none());
    write_rig(&d, &["M0", "M1"], Some(("opensim_markers_visible", vec![2, 3, 2])));
    let r = load_rig(&d).unwrap();
    let vis = r.visible.unwrap();
    assert_eq!(vis.len(), 2);
    assert!(vis.iter().all(|c| c.len() == 3 && c.iter().all(|f| f.len() == 2)));
    for (c, camera) in vis.iter().enumerate() {
        for (f, frame) in camera.iter().enumerate() {
            for (m, &seen) in frame.iter().enumerate() {
                let i = (c * 3 + f) * 2 + m;
                assert_eq!(seen, VISIBLE[i] == 1, "camera {c} frame {f} marker {m}");
            }
        }
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_broken_rig_folder_is_an_error_naming_the_file_and_array() {
    let d = scratch("broken");
    let expect = |want: &str, file: &str| {
        let e = load_rig(&d).unwrap_err().to_string();
        assert!(e.contains(want) && e.contains(file), "{e}");
    };
    write_rig(&d, &["M0", "M1", "M2"], None);
    expect(
        "opensim_markers_2d has shape [2, 3, 2, 2]; cameras.json and labels.json say [2, 3, 3, 2]",
        "labels.npz",
    );
    write_rig(&d, &["M0", "M1"], Some(("opensim_markers_visible", vec![2, 3, 1])));
    expect(
        "opensim_markers_visible has shape [2, 3, 1]; expected [2, 3, 2]",
        "visibility.npz",
    );
    write_rig(&d, &["M0", "M1"], Some(("other", vec![2, 3, 2])));
    expect("no array 'opensim_markers_visible'", "visibility.npz");
    std::fs::remove_file(d.join("visibility.npz")).unwrap();
    let times = Array::new(vec![1], vec![0.0], DType::F64);
    write_npz(&d.join("labels.npz"), &[("times", &times)]).unwrap();
    expect("no array 'opensim_markers_2d'", "labels.npz");
    std::fs::write(d.join("labels.json"), "{}").unwrap();
    expect("no \"opensim_markers\" list", "labels.json");
    let cams = |c: serde_json::Value| std::fs::write(d.join("cameras.json"), c.to_string()).unwrap();
    cams(
        serde_json::json!({"cameras": [{"K": K, "R": ID, "t": [0, 0, 5], "width": 10, "height": 10, "fps": 1},
                                        {"K": [[1, 0, "x"], [0, 1, 0], [0, 0, 1]], "R": ID, "t": [0, 0, 5]}]}),
    );
    expect("camera 1 K: expected a number", "cameras.json");
    cams(serde_json::json!({"cameras": [{"K": K, "R": ID, "t": [0, 5], "width": 10, "height": 10, "fps": 1}]}));
    expect("camera 0 t: expected a number", "cameras.json");
    cams(serde_json::json!({"cameras": [{"K": K, "R": ID, "t": [0, 0, 5], "height": 10, "fps": 1}]}));
    expect("camera 0 width: expected a number", "cameras.json");
    cams(serde_json::json!({"rigs": []}));
    expect("no \"cameras\" list", "cameras.json");
    std::fs::write(d.join("cameras.json"), "{").unwrap();
    expect("cameras.json", "cameras.json");
    std::fs::remove_dir_all(&d).ok();
}

/// Rig A sees frames 0–3 of two markers at one place, rig B frames 1–4 and 6
/// at another, so each triangulated frame shows which rig it came from.
fn two_rigs() -> (Vec<RigLabels>, impl Fn(usize, usize, usize) -> [f64; 3]) {
    let at = |rig: usize, f: usize, m: usize| {
        if rig == 0 {
            [0.1 * m as f64, 0.05 * f as f64, 0.02]
        } else {
            [0.1 * m as f64 + 0.3, 0.05 * f as f64, -0.1]
        }
    };
    let rig = |ri: usize, frames: Vec<usize>| {
        let vs = views();
        let n = frames.len();
        let points = vs
            .iter()
            .map(|v| {
                frames
                    .iter()
                    .map(|&f| (0..2).map(|m| project(v, at(ri, f, m))).collect())
                    .collect()
            })
            .collect();
        RigLabels {
            times: frames.iter().map(|&f| f as f64 / 100.0).collect(),
            frames,
            views: vs.iter().map(|v| vec![v.clone(); n]).collect(),
            fps: 100.0,
            markers: vec!["M0".into(), "M1".into()],
            points,
            visible: None,
        }
    };
    let mut a = rig(0, vec![0, 1, 2, 3]);
    let mut b = rig(1, vec![1, 2, 3, 4, 6]);
    // Frame 1: B's camera 0 does not see M1 (the depth buffer), so A, which
    // sees all four points, is used. Frame 2: a tie, the first rig. Frame 3:
    // M0 leaves A's camera 1 image, so B. Frame 6: B's camera 0 does not see
    // M1, which then has one view: no position.
    let mut vis = vec![vec![vec![true; 2]; 5]; 2];
    vis[0][0][1] = false;
    vis[0][4][1] = false;
    b.visible = Some(vis);
    a.points[1][3][0] = [1921.0, 500.0];
    (vec![a, b], at)
}

#[test]
fn each_frame_is_triangulated_from_the_rig_that_sees_most() {
    let (rigs, at) = two_rigs();
    let det = Detections {
        noise_px: 0.0,
        drop: 0.0,
        seed: 7,
    };
    let trc = triangulate_trial(&rigs, &det, &[1], "T01.trc").unwrap();
    assert_eq!(trc.markers, ["M0", "M1"]);
    assert_eq!(trc.units, "mm");
    assert_eq!(trc.data_rate, 100.0);
    assert_eq!(trc.times, [0.0, 0.01, 0.02, 0.03, 0.04, 0.06]);
    let from = [0, 0, 0, 1, 1, 1];
    for (i, &f) in [0, 1, 2, 3, 4, 6].iter().enumerate() {
        for m in 0..2 {
            let got = trc.position(i, m);
            if f == 6 && m == 1 {
                assert!(got.iter().all(|x| x.is_nan()), "frame 6 M1 has one view: {got:?}");
                continue;
            }
            let want = at(from[i], f, m).map(|x| x * 1e3);
            let err = (0..3).map(|k| (got[k] - want[k]).abs()).fold(0.0, f64::max);
            assert!(
                err < 1e-6,
                "frame {f} marker {m}: {got:?}, want rig {}'s {want:?}",
                from[i]
            );
        }
    }
    // Every detection dropped: the frames remain, with no positions.
    let all_dropped = Detections { drop: 1.0, ..det };
    let trc = triangulate_trial(&rigs, &all_dropped, &[1], "T01.trc").unwrap();
    assert_eq!(trc.num_frames(), 6);
    assert!(trc.data.iter().all(|x| x.is_nan()));
}

#[test]
fn detection_noise_has_its_scale_and_is_the_seeds() {
    let (rigs, at) = two_rigs();
    let run = |noise_px: f64, seed: u64, stream: &[u64]| {
        triangulate_trial(
            &rigs,
            &Detections {
                noise_px,
                drop: 0.0,
                seed,
            },
            stream,
            "T01.trc",
        )
        .unwrap()
    };
    let rms = |trc: &Trc| {
        let (mut s, mut n) = (0.0, 0);
        for (i, &f) in [0usize, 1, 2].iter().enumerate() {
            for m in 0..2 {
                let (got, want) = (trc.position(i, m), at(0, f, m));
                s += (0..3).map(|k| (got[k] - want[k] * 1e3).powi(2)).sum::<f64>();
                n += 1;
            }
        }
        (s / n as f64).sqrt()
    };
    let (one, two) = (run(1.0, 7, &[1]), run(2.0, 7, &[1]));
    assert_eq!(one, run(1.0, 7, &[1]), "same seed, same detections");
    assert_ne!(one, run(1.0, 8, &[1]), "another seed");
    assert_ne!(one, run(1.0, 7, &[2]), "another stream");
    // 1 px at 5 m with a 1000 px lens is 5 mm; the same draws at twice the
    // standard deviation give twice the error.
    let (e1, e2) = (rms(&one), rms(&two));
    assert!(e1 > 0.1 && e1 < 30.0, "{e1} mm");
    assert!((e2 / e1 - 2.0).abs() < 0.01, "{e1} mm and {e2} mm");
}

/// The noise is drawn per point in camera, frame, marker order (three
/// draws each: u, v, kept), added to the labels, and triangulated: the
/// same draws made here by hand give the same millimetres.
#[test]
fn detections_are_the_labels_plus_the_seeds_draws_in_order() {
    let (rigs, _) = two_rigs();
    let a = &rigs[..1];
    let det = Detections {
        noise_px: 1.5,
        drop: 0.25,
        seed: 11,
    };
    let trc = triangulate_trial(a, &det, &[3, 4], "T01.trc").unwrap();
    let mut rng = Rng::new(11, &[3, 4]);
    let r = &a[0];
    let mut obs = vec![vec![vec![None; 2]; 4]; 2];
    for (c, cam) in obs.iter_mut().enumerate() {
        for (f, frame) in cam.iter_mut().enumerate() {
            for (m, o) in frame.iter_mut().enumerate() {
                let (du, dv) = (rng.normal(0.0, 1.0) * 1.5, rng.normal(0.0, 1.0) * 1.5);
                let kept = rng.unit() >= 0.25;
                let x = r.points[c][f][m];
                let inside = (0.0..=1920.0).contains(&x[0]) && (0.0..=1080.0).contains(&x[1]);
                *o = (kept && inside).then_some([x[0] + du, x[1] + dv]);
            }
        }
    }
    let (mut seen, mut lost) = (0, 0);
    for (f, (cam0, cam1)) in obs[0].iter().zip(&obs[1]).enumerate() {
        for (m, pair) in cam0.iter().zip(cam1).enumerate() {
            let got = trc.position(f, m);
            match pair {
                (&Some(o0), &Some(o1)) => {
                    let want = triangulate(&[&r.views[0][f], &r.views[1][f]], &[o0, o1]).unwrap() * 1e3;
                    let err = (0..3).map(|k| (got[k] - want[k]).abs()).fold(0.0, f64::max);
                    assert!(err < 1e-9, "frame {f} marker {m}: {got:?} vs {want}");
                    seen += 1;
                }
                _ => {
                    assert!(got.iter().all(|v| v.is_nan()), "frame {f} marker {m}: {got:?}");
                    lost += 1;
                }
            }
        }
    }
    assert!(
        seen >= 2 && lost >= 1,
        "{seen} triangulated, {lost} lost: the case tests both"
    );
}

/// One trial through the baseline as the pipeline runs it: its rig's exact
/// labels triangulate to the model's own markers, IK on them leaves no
/// marker error, and the three files land in `out` — none where the
/// study's setup points.
#[test]
fn a_trial_runs_through_triangulation_and_ik_into_its_folder() {
    use crate::synth::model::{skater_model, Anthropometry, SkateGeometry};
    let d = scratch("run_trial");
    let model = skater_model(&Anthropometry::default(), &SkateGeometry::default()).unwrap();
    let model_path = d.join("model.osim");
    crate::formats::osim::write_osim(&model, &model_path).unwrap();
    let prog = crate::skeleton::fk::KinematicProgram::new(&model).unwrap();
    let markers = prog.pose(&model.default_coordinates()).unwrap().markers;
    let names: Vec<&str> = model.markers.iter().map(|m| m.name.as_str()).collect();
    // Two views 90° apart, 5 m away, 1 m up: the skater fills 400 px of each.
    let views = [
        View::new(K, ID, [0.0, -1.0, 5.0], [1920.0, 1080.0]),
        View::new(K, SIDE, [0.0, -1.0, 5.0], [1920.0, 1080.0]),
    ];
    let mut pts = Vec::new();
    for v in &views {
        for _frame in 0..2 {
            for m in &markers {
                let uv = project(v, *m);
                assert!(
                    (0.0..1920.0).contains(&uv[0]) && (0.0..1080.0).contains(&uv[1]),
                    "{uv:?}"
                );
                pts.extend(uv);
            }
        }
    }
    let cams = [(ID, [0.0, -1.0, 5.0], 100.0), (SIDE, [0.0, -1.0, 5.0], 100.0)];
    let rig = d.join("labels/T01/setup2/rig0");
    write_rig_files(&rig, &cams, &names, pts, &[0.0, 1.0], &[0.0, 0.01]);
    // The study's setup, pointing its outputs elsewhere.
    let setup = d.join("setup");
    std::fs::create_dir_all(&setup).unwrap();
    let xml = crate::synth::study::ik_setup_xml().replace(
        "<accuracy>",
        "<results_directory>results</results_directory><output_motion_file>named.mot</output_motion_file>\
         <report_errors>true</report_errors><report_marker_locations>true</report_marker_locations><accuracy>",
    );
    std::fs::write(setup.join("ik.xml"), xml).unwrap();
    let det = Detections {
        noise_px: 0.0,
        drop: 0.0,
        seed: 1,
    };
    let (labels, out) = (d.join("labels"), d.join("out"));
    let mot = run_trial(&labels, "T01", 2, &model_path, Some(&setup.join("ik.xml")), &det, &out).unwrap();
    assert_eq!(mot, Some(out.join("T01.mot")));
    let list = |dir: &Path| {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };
    assert_eq!(list(&out), ["T01.mot", "T01.trc", "T01_ik_marker_errors.sto"]);
    assert_eq!(list(&setup), ["ik.xml"], "nothing where the setup points");
    let trc = crate::formats::trc::read_trc(&out.join("T01.trc")).unwrap();
    assert_eq!(
        (trc.markers.len(), trc.num_frames(), trc.units.as_str()),
        (names.len(), 2, "mm")
    );
    assert!(trc.markers.iter().zip(&names).all(|(a, b)| a == b));
    for f in 0..2 {
        for (m, want) in markers.iter().enumerate() {
            let got = trc.position(f, m);
            assert!(
                (0..3).all(|k| (got[k] - want[k] * 1e3).abs() < 1e-6),
                "{}: {got:?}",
                names[m]
            );
        }
    }
    let errors = crate::formats::mot::read_mot(&out.join("T01_ik_marker_errors.sto")).unwrap();
    let rms = errors.column("marker_error_RMS").unwrap();
    assert_eq!(errors.num_rows(), 2);
    assert!((0..2).all(|r| errors.row(r)[rms] < 1e-6), "{:?}", errors.data);
    assert_eq!(crate::formats::mot::read_mot(&mot.unwrap()).unwrap().num_rows(), 2);
    // A set-up no rig of which sees the trial: nothing, not even the folder.
    let none = run_trial(&labels, "T01", 3, &model_path, None, &det, &d.join("out3")).unwrap();
    assert!(none.is_none() && !d.join("out3").exists());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn trials_without_rigs_frames_or_a_common_marker_list_are_errors() {
    let (mut rigs, _) = two_rigs();
    let det = Detections {
        noise_px: 0.0,
        drop: 0.0,
        seed: 1,
    };
    let e = triangulate_trial(&[], &det, &[1], "T01.trc").unwrap_err().to_string();
    assert!(e.contains("T01.trc: no rig sees the trial"), "{e}");
    rigs[1].markers.pop();
    let e = triangulate_trial(&rigs, &det, &[1], "T01.trc").unwrap_err().to_string();
    assert!(e.contains("rigs disagree on the marker list (1 vs 2 markers)"), "{e}");
    let mut empty = rigs.swap_remove(0);
    empty.frames.clear();
    empty.times.clear();
    empty.points = vec![vec![]; 2];
    let e = triangulate_trial(&[empty], &det, &[1], "T01.trc")
        .unwrap_err()
        .to_string();
    assert!(e.contains("no frame of the trial is seen"), "{e}");
}

#[test]
fn rig_folders_are_the_sorted_rig_folders_of_the_setup() {
    let d = scratch("rigdirs");
    let s = d.join("T01/setup2");
    for sub in ["rig1", "rig0", "cams"] {
        std::fs::create_dir_all(s.join(sub)).unwrap();
    }
    std::fs::write(s.join("rig9.txt"), "").unwrap();
    assert_eq!(rig_dirs(&d, "T01", 2).unwrap(), [s.join("rig0"), s.join("rig1")]);
    assert!(rig_dirs(&d, "T01", 3).unwrap().is_empty());
    assert!(rig_dirs(&d, "T02", 2).unwrap().is_empty());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn stream_ids_are_fnv1a() {
    // The published FNV-1a 64-bit test vectors.
    assert_eq!(stream_id(""), 0xcbf29ce484222325);
    assert_eq!(stream_id("a"), 0xaf63dc4c8601ec8c);
    assert_eq!(stream_id("foobar"), 0x85944171f73967e8);
}
