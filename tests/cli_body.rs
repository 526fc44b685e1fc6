//! `odah body ...` end to end: bad input gives a clear error, a non-zero exit
//! and no output file; good input writes what smplx would.

mod common;

use odah::body::{lbs, BodyModel, DefaultBodyOptions, PoseParams};
use odah::formats::npy;
use std::path::{Path, PathBuf};
use std::process::Command;

fn odah(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_odah")).args(args).output().unwrap();
    (o.status.success(), String::from_utf8_lossy(&o.stderr).into_owned())
}

fn small_body(dir: &Path, test: &str) -> (BodyModel, PathBuf) {
    let m = odah::body::default_body(&DefaultBodyOptions {
        target_vertices: 3500,
        ..Default::default()
    });
    let p = dir.join(format!("small-{test}.npz"));
    m.save_npz(&p).unwrap();
    (m, p)
}

fn params_json(m: &BodyModel, frames: usize) -> String {
    let p = PoseParams {
        betas: vec![0.5; m.num_betas],
        poses: (0..frames)
            .map(|f| {
                (0..m.num_joints)
                    .map(|j| [0.1 * f as f64, 0.05 * j as f64, -0.2])
                    .collect()
            })
            .collect(),
        transl: (0..frames).map(|f| [f as f64, 0.0, 0.5]).collect(),
    };
    serde_json::to_string(&p).unwrap()
}

/// `odah body render --model MODEL --params PARAMS --out OUT` and `extra`.
fn body_render<'a>(model: &'a Path, params: &'a Path, out: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "body",
        "render",
        "--model",
        model.to_str().unwrap(),
        "--params",
        params.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    args
}

fn assert_fails_cleanly(args: &[&str], out: &Path, expect: &str) {
    let (ok, err) = odah(args);
    assert!(!ok, "odah {args:?} succeeded on bad input");
    assert!(
        err.contains(expect),
        "error for {args:?} does not mention {expect:?}: {err}"
    );
    assert!(!err.contains("panicked"), "odah panicked: {err}");
    assert!(!out.exists(), "{} was left behind", out.display());
    let dir = out.parent().unwrap();
    let stem = format!(".{}.tmp", out.file_name().unwrap().to_string_lossy());
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(&stem))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

#[test]
fn pose_writes_what_the_reference_computes() {
    let dir = common::Scratch::new("cli-body-good");
    let (m, model) = small_body(&dir, "good");
    let pj = dir.join("good.json");
    std::fs::write(&pj, params_json(&m, 3)).unwrap();
    let out = dir.join("good.npy");
    let jo = dir.join("good_joints.npy");
    let (ok, err) = odah(&[
        "body",
        "pose",
        "--model",
        model.to_str().unwrap(),
        "--params",
        pj.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--joints-out",
        jo.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let v = npy::read_npy(&std::fs::read(&out).unwrap(), "v").unwrap();
    assert_eq!(v.shape, vec![3, m.num_verts, 3]);
    assert_eq!(v.dtype, npy::DType::F32);
    let p: PoseParams = serde_json::from_str(&params_json(&m, 3)).unwrap();
    let (cv, cj) = lbs::pose_batch(&m, &p, true);
    let dv = v.data.iter().zip(&cv).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(dv < 1e-5, "vertices differ from the f64 reference by {dv}");
    let j = npy::read_npy(&std::fs::read(&jo).unwrap(), "j").unwrap();
    let dj = j.data.iter().zip(&cj).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(dj < 1e-5, "joints differ from the f64 reference by {dj}");
}

#[test]
fn bad_params_fail_cleanly() {
    let dir = common::Scratch::new("cli-body-params");
    let (m, model) = small_body(&dir, "params");
    let model = model.to_str().unwrap().to_string();
    let out = dir.join("bad.npy");
    let case = |name: &str, json: String, expect: &str| {
        let pj = dir.join(name);
        std::fs::write(&pj, json).unwrap();
        assert_fails_cleanly(
            &[
                "body",
                "pose",
                "--model",
                &model,
                "--params",
                pj.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
            &out,
            expect,
        );
    };
    let good: serde_json::Value = serde_json::from_str(&params_json(&m, 2)).unwrap();
    let mut short = good.clone();
    short["poses"][1].as_array_mut().unwrap().pop();
    case("short.json", short.to_string(), "poses[1]");
    let mut betas = good.clone();
    betas["betas"] = serde_json::json!(vec![0.0; m.num_betas + 3]);
    case("betas.json", betas.to_string(), "betas");
    let mut transl = good.clone();
    transl["transl"].as_array_mut().unwrap().pop();
    case("transl.json", transl.to_string(), "transl");
    let nan = params_json(&m, 2).replacen("0.5", "NaN", 1);
    case("nan.json", nan, "nan.json");
    // An overflowing literal (JSON has no inf) must not turn into inf silently.
    let inf_text = params_json(&m, 2).replacen("0.5", "1e999", 1);
    case("inf.json", inf_text, "inf.json");
}

#[test]
fn bad_models_fail_cleanly() {
    let dir = common::Scratch::new("cli-body-models");
    let (m, model) = small_body(&dir, "models");
    let pj = dir.join("ok.json");
    std::fs::write(&pj, params_json(&m, 1)).unwrap();
    let out = dir.join("badmodel.npy");
    let run = |model: &Path, expect: &str| {
        assert_fails_cleanly(
            &[
                "body",
                "pose",
                "--model",
                model.to_str().unwrap(),
                "--params",
                pj.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
            &out,
            expect,
        )
    };
    // Truncated archive.
    let bytes = std::fs::read(&model).unwrap();
    let trunc = dir.join("trunc.npz");
    std::fs::write(&trunc, &bytes[..bytes.len() / 2]).unwrap();
    run(&trunc, "trunc.npz");
    // Wrong shape: weights with one joint too few.
    let mut bad = m.clone();
    bad.weights.truncate(m.num_verts * (m.num_joints - 1));
    let arrays = [
        (
            "v_template",
            npy::Array::new(vec![m.num_verts, 3], m.v_template.clone(), npy::DType::F64),
        ),
        (
            "f",
            npy::Array::new(
                vec![m.faces.len() / 3, 3],
                m.faces.iter().map(|&x| x as f64).collect(),
                npy::DType::U32,
            ),
        ),
        (
            "shapedirs",
            npy::Array::new(vec![m.num_verts, 3, m.num_betas], m.shapedirs.clone(), npy::DType::F64),
        ),
        (
            "J_regressor",
            npy::Array::new(vec![m.num_joints, m.num_verts], m.j_regressor.clone(), npy::DType::F64),
        ),
        (
            "weights",
            npy::Array::new(
                vec![m.num_verts, m.num_joints - 1],
                bad.weights.clone(),
                npy::DType::F64,
            ),
        ),
        (
            "kintree_table",
            npy::Array::new(vec![2, m.num_joints], vec![0.0; 2 * m.num_joints], npy::DType::U32),
        ),
    ];
    let shaped = dir.join("shape.npz");
    npy::write_npz(&shaped, &arrays.iter().map(|(n, a)| (*n, a)).collect::<Vec<_>>()).unwrap();
    run(&shaped, "'weights' has shape");
    // Missing array.
    let missing = dir.join("missing.npz");
    npy::write_npz(&missing, &arrays[..4].iter().map(|(n, a)| (*n, a)).collect::<Vec<_>>()).unwrap();
    run(&missing, "'weights' is missing");
}

/// Both layouts of the pass without correctives (frame-major, lavapipe's
/// default, with 8 and with 4 fetching lanes; vertex-major, a GPU's) against
/// the f64 reference in extreme poses. 70 frames: frame-major takes frames in
/// workgroups of 64, so the second one is mostly past the end.
#[test]
fn default_body_on_the_gpu_matches_the_reference_in_extreme_poses() {
    let m = odah::body::default_body(&Default::default());
    assert!(m.max_influences() <= 4);
    let ctx = common::gpu();
    let mut rng = common::Rng(3);
    let frames = 70;
    let p = PoseParams {
        betas: (0..m.num_betas).map(|_| rng.uniform(-5.0, 5.0)).collect(),
        poses: (0..frames)
            .map(|_| {
                (0..m.num_joints)
                    .map(|_| [0; 3].map(|_| rng.uniform(-std::f64::consts::PI, std::f64::consts::PI)))
                    .collect()
            })
            .collect(),
        transl: (0..frames).map(|_| [0; 3].map(|_| rng.uniform(-2.0, 2.0))).collect(),
    };
    let (cv, _) = lbs::pose_batch(&m, &p, true);
    for (frame_major, lanes) in [(None, None), (Some(true), Some(4)), (Some(false), None)] {
        let opts = odah::body::lbs_gpu::SkinOptions {
            frame_major,
            feature_lanes: lanes,
            ..Default::default()
        };
        let skinner = odah::body::lbs_gpu::Skinner::new(&ctx, &m, opts).unwrap();
        assert_eq!(
            skinner.frame_major,
            frame_major.unwrap_or(true),
            "lavapipe's default is frame-major"
        );
        let s = skinner.subject(&ctx, &p.betas).unwrap();
        let gv = skinner
            .pose(&ctx, &s, &p, false)
            .unwrap()
            .read_verts(&ctx, m.num_verts)
            .unwrap();
        let d = gv
            .iter()
            .zip(&cv)
            .map(|(&a, &b)| (a as f64 - b).abs())
            .fold(0.0, |x: f64, y| if y.is_nan() { f64::INFINITY } else { x.max(y) });
        assert!(
            d < 1e-5,
            "frame-major {frame_major:?}, {lanes:?} lanes: max vertex error {d}"
        );
        // Deterministic within a layout (the layouts sum the influences in
        // different orders, so they may differ in the last bit).
        let again = skinner
            .pose(&ctx, &s, &p, false)
            .unwrap()
            .read_verts(&ctx, m.num_verts)
            .unwrap();
        assert!(gv == again, "frame-major {frame_major:?}: two runs differ");
    }
    common::assert_clean(&ctx);
}

/// Axis-angles far beyond 2π (1e3 to 1e6 rad) pose as the f64 reference
/// does, and 1e30 rad gives finite vertices: the host wraps the angle in f64
/// before the f32 pass (in f32, 1e4 rad alone is off by ~1e-3 rad).
/// The vertices are written a batch at a time (they may not fit in memory):
/// over several batches the file is the reference's, value for value, and
/// its header the whole array's.
#[test]
fn pose_streams_many_frames_exactly() {
    let dir = common::Scratch::new("cli-body-stream");
    let (m, model) = small_body(&dir, "stream");
    let frames = 150;
    let pj = dir.join("stream.json");
    std::fs::write(&pj, params_json(&m, frames)).unwrap();
    let (out, jo) = (dir.join("stream.npy"), dir.join("stream_joints.npy"));
    let (ok, err) = odah(&[
        "body",
        "pose",
        "--cpu",
        "--model",
        model.to_str().unwrap(),
        "--params",
        pj.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--joints-out",
        jo.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let p: PoseParams = serde_json::from_str(&params_json(&m, frames)).unwrap();
    let (cv, cj) = lbs::pose_batch(&m, &p, true);
    let v = npy::read_npy(&std::fs::read(&out).unwrap(), "v").unwrap();
    assert_eq!(v.shape, vec![frames, m.num_verts, 3]);
    let want: Vec<f64> = cv.iter().map(|&x| x as f32 as f64).collect();
    assert!(v.data == want, "streamed vertices differ from the reference");
    let j = npy::read_npy(&std::fs::read(&jo).unwrap(), "j").unwrap();
    assert_eq!(j.shape, vec![frames, m.num_joints, 3]);
    assert!(j.data == cj.iter().map(|&x| x as f32 as f64).collect::<Vec<_>>());
}

#[test]
fn huge_rotation_angles_pose_like_the_reference() {
    let m = odah::body::default_body(&DefaultBodyOptions {
        target_vertices: 3500,
        ..Default::default()
    });
    let ctx = common::gpu();
    let skinner = odah::body::lbs_gpu::Skinner::new(&ctx, &m, Default::default()).unwrap();
    let mut rng = common::Rng(5);
    let pose = |scale: f64, rng: &mut common::Rng| -> Vec<[f64; 3]> {
        (0..m.num_joints)
            .map(|_| [0; 3].map(|_| scale * rng.uniform(0.5, 1.0)))
            .collect()
    };
    let mut p = PoseParams {
        betas: vec![0.0; m.num_betas],
        poses: [1e3, 1e4, 1e5, 1e6].iter().map(|&s| pose(s, &mut rng)).collect(),
        transl: vec![[0.0; 3]; 4],
    };
    let s = skinner.subject(&ctx, &p.betas).unwrap();
    let gv = skinner
        .pose(&ctx, &s, &p, false)
        .unwrap()
        .read_verts(&ctx, m.num_verts)
        .unwrap();
    let (cv, _) = lbs::pose_batch(&m, &p, true);
    let d = gv
        .iter()
        .zip(&cv)
        .map(|(&a, &b)| (a as f64 - b).abs())
        .fold(0.0, f64::max);
    assert!(d < 1e-5, "max vertex error {d}");
    p.poses = vec![pose(1e30, &mut rng)];
    p.transl.truncate(1);
    let gv = skinner
        .pose(&ctx, &s, &p, false)
        .unwrap()
        .read_verts(&ctx, m.num_verts)
        .unwrap();
    assert!(gv.iter().all(|x| x.is_finite()), "1e30 rad gave non-finite vertices");
    common::assert_clean(&ctx);
}

/// A failing second output leaves nothing: not the first output, and not a
/// replacement of an existing file at its path.
#[test]
fn pose_with_an_unwritable_joints_out_keeps_the_old_output() {
    let dir = common::Scratch::new("cli-body-both-or-none");
    let (body, m) = small_body(&dir, "both-or-none");
    let params = dir.join("p.json");
    std::fs::write(&params, params_json(&body, 1)).unwrap();
    let out = dir.join("verts.npy");
    std::fs::write(&out, "precious").unwrap();
    let joints = dir.join("missing-folder").join("j.npy");
    let (ok, err) = odah(&[
        "body",
        "pose",
        "--model",
        m.to_str().unwrap(),
        "--params",
        params.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--joints-out",
        joints.to_str().unwrap(),
        "--cpu",
    ]);
    assert!(!ok && err.contains("j.npy"), "{err}");
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "precious");
    let left: Vec<_> = std::fs::read_dir(&*dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left.len(), 3, "temporary files left: {left:?}");
}

#[test]
fn export_round_trips() {
    let dir = common::Scratch::new("cli-body-export");
    let out = dir.join("export.npz");
    let (ok, err) = odah(&["body", "export", "--out", out.to_str().unwrap(), "--verts", "4000"]);
    assert!(ok, "{err}");
    let m = BodyModel::load_npz(&out).unwrap();
    let direct = odah::body::default_body(&DefaultBodyOptions {
        target_vertices: 4000,
        ..Default::default()
    });
    assert_eq!(m, direct);
    assert!(m.uv.is_some(), "the export carries the built-in atlas");
    // The OBJ holds the same mesh and atlas, 1-based, v/vt per corner.
    let obj = dir.join("export.obj");
    let (ok, err) = odah(&[
        "body",
        "export",
        "--format",
        "obj",
        "--out",
        obj.to_str().unwrap(),
        "--verts",
        "4000",
    ]);
    assert!(ok, "{err}");
    let text = std::fs::read_to_string(&obj).unwrap();
    let rows = |tag: &str| -> Vec<Vec<&str>> {
        text.lines()
            .filter_map(|l| l.strip_prefix(tag))
            .map(|r| r.split_whitespace().collect())
            .collect()
    };
    let (v, vt, f) = (rows("v "), rows("vt "), rows("f "));
    let uv = m.uv.as_ref().unwrap();
    assert_eq!(
        (v.len(), vt.len(), f.len()),
        (m.num_verts, uv.coords.len() / 2, m.faces.len() / 3)
    );
    for (i, row) in v.iter().enumerate() {
        let p: Vec<f64> = row.iter().map(|x| x.parse().unwrap()).collect();
        assert_eq!(p, m.v_template[3 * i..3 * i + 3]);
    }
    for (i, row) in f.iter().enumerate() {
        for (k, corner) in row.iter().enumerate() {
            let (a, b) = corner.split_once('/').unwrap();
            assert_eq!(a.parse::<u32>().unwrap(), m.faces[3 * i + k] + 1);
            assert_eq!(b.parse::<u32>().unwrap(), uv.faces[3 * i + k] + 1);
        }
    }
    let t: Vec<f64> = vt[5].iter().map(|x| x.parse().unwrap()).collect();
    assert_eq!(t, uv.coords[10..12]);
}

/// A GPU node whose container cannot see the vendor's driver falls back to
/// lavapipe; `--require-gpu` (or ODAH_REQUIRE_GPU) makes that an error that
/// says what to fix, before any output is written.
#[test]
fn require_gpu_refuses_a_software_driver_before_writing() {
    let bin = env!("CARGO_BIN_EXE_odah");
    let plain = Command::new(bin).arg("devices").output().unwrap();
    assert!(plain.status.success(), "{}", String::from_utf8_lossy(&plain.stderr));
    let listing = String::from_utf8_lossy(&plain.stdout).into_owned();
    let picked = listing.lines().find(|l| l.starts_with('*')).expect("a device marked *");
    let software = picked.contains("(cpu,");
    let strict = Command::new(bin).args(["devices", "--require-gpu"]).output().unwrap();
    let by_env = Command::new(bin)
        .arg("devices")
        .env("ODAH_REQUIRE_GPU", "true")
        .output()
        .unwrap();
    for (how, o) in [("--require-gpu", &strict), ("ODAH_REQUIRE_GPU", &by_env)] {
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.success(), !software, "{how} on {picked}: {err}");
        if software {
            for want in ["software (CPU) Vulkan driver", "NVIDIA_DRIVER_CAPABILITIES", "--nv"] {
                assert!(err.contains(want), "{how}: error lacks {want:?}: {err}");
            }
            assert!(
                String::from_utf8_lossy(&o.stdout).contains("(cpu,"),
                "{how}: list not shown"
            );
        }
    }
    let dir = common::Scratch::new("cli-body-require-gpu");
    let (m, model) = small_body(&dir, "gpu");
    let pj = dir.join("gpu.json");
    std::fs::write(&pj, params_json(&m, 2)).unwrap();
    let out = dir.join("gpu.npy");
    let args = ["body", "pose", "--require-gpu", "--model", model.to_str().unwrap()];
    let args = [
        &args[..],
        &["--params", pj.to_str().unwrap(), "--out", out.to_str().unwrap()],
    ]
    .concat();
    if software {
        assert_fails_cleanly(&args, &out, "--require-gpu");
        // A whole study fails before its folder exists, not after stage 1.
        let data = dir.join("study");
        let (ok, err) = odah(&["demo", "--require-gpu", "--out", data.to_str().unwrap()]);
        assert!(!ok && err.contains("software (CPU) Vulkan driver"), "{err}");
        assert!(!data.exists(), "{} was made", data.display());
    } else {
        let (ok, err) = odah(&args);
        assert!(ok, "{err}");
    }
}

/// `odah body render --texture`: a body with `vt`/`ft` is painted from the
/// image (another picture than the procedural paint, the same one twice);
/// a body without them, or a file that is no image, is refused with the
/// remedy and no PNG is left.
#[test]
fn body_render_paints_a_users_texture_or_says_what_is_missing() {
    let dir = common::Scratch::new("cli-body-texture");
    let (mut m, _) = small_body(&dir, "texture");
    // Without the built-in atlas: a body that brings no coordinates.
    let plain_model = dir.join("no-uv.npz");
    BodyModel { uv: None, ..m.clone() }.save_npz(&plain_model).unwrap();
    let surf = odah::render::appearance::surface_coords(&m).unwrap();
    // A front projection of the rest surface, one island per triangle side.
    let mut coords = Vec::new();
    for f in m.faces.chunks_exact(3) {
        for &v in f {
            let s = &surf[3 * v as usize..3 * v as usize + 3];
            coords.push(0.5 + 0.4 * s[0] as f64 + if s[2] > 0.0 { 0.0 } else { 0.05 });
            coords.push(0.5 + 0.4 * s[1] as f64);
        }
    }
    m.uv = Some(odah::body::UvMap {
        coords,
        faces: (0..m.faces.len() as u32).collect(),
    });
    let model = dir.join("textured.npz");
    m.save_npz(&model).unwrap();
    let params = dir.join("p.json");
    std::fs::write(&params, params_json(&m, 1)).unwrap();
    // Horizontal stripes of red and white.
    let tex = dir.join("stripes.png");
    let img = image::RgbImage::from_fn(64, 64, |_, y| {
        if (y / 8) % 2 == 0 {
            image::Rgb([200, 20, 20])
        } else {
            image::Rgb([240, 240, 240])
        }
    });
    img.save(&tex).unwrap();
    let render = |model: &Path, texture: Option<&Path>, out: &Path| {
        let mut extra = vec!["--width", "160", "--height", "240", "--view", "front"];
        if let Some(t) = texture {
            extra.extend(["--texture", t.to_str().unwrap()]);
        }
        odah(&body_render(model, &params, out, &extra))
    };
    let (a, b, c) = (dir.join("a.png"), dir.join("b.png"), dir.join("c.png"));
    let (ok, err) = render(&model, Some(&tex), &a);
    if !ok && err.contains("geometryShader") {
        eprintln!("skipped: {err}");
        return;
    }
    assert!(ok, "{err}");
    assert!(render(&model, Some(&tex), &b).0);
    assert!(render(&model, None, &c).0);
    let (a, b, c) = (
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        std::fs::read(&c).unwrap(),
    );
    assert!(a == b, "two renders of the texture differ");
    assert!(a != c, "the texture painted nothing");
    // The stripes are there: many strongly red pixels, which no suit of the
    // default design has (its suit is blue).
    let png = image::load_from_memory(&a).unwrap().to_rgb8();
    let red = png.pixels().filter(|p| p[0] > 100 && p[1] < 40 && p[2] < 40).count();
    assert!(red > 100, "{red} red pixels");
    let missing = dir.join("refused.png");
    assert_fails_cleanly(
        &body_render(&plain_model, &params, &missing, &["--texture", tex.to_str().unwrap()]),
        &missing,
        "store 'vt' [T,2] and 'ft' [F,3]",
    );
    let not_image = dir.join("notes.png");
    std::fs::write(&not_image, "a text file").unwrap();
    assert_fails_cleanly(
        &body_render(&model, &params, &missing, &["--texture", not_image.to_str().unwrap()]),
        &missing,
        "notes.png",
    );
}

/// `odah body render --rink`: the body stands in the rink where its
/// parameters put it (ice under it, its shadow there), the camera turned by
/// `--yaw`; the same frame twice is the same bytes.
#[test]
fn body_render_in_the_rink_turns_the_camera_by_the_yaw() {
    let dir = common::Scratch::new("cli-body-rink");
    let (m, model) = small_body(&dir, "rink");
    let params = dir.join("p.json");
    let p = PoseParams {
        betas: vec![0.0; m.num_betas],
        poses: vec![vec![[0.0; 3]; m.num_joints]],
        transl: vec![[30.0, 1.03, 2.0]],
    };
    std::fs::write(&params, serde_json::to_string(&p).unwrap()).unwrap();
    let render = |name: &str, view: &str, extra: &[&str]| {
        let out = dir.join(name);
        let mut args = vec!["--width", "320", "--height", "180", "--view", view];
        args.extend_from_slice(extra);
        let (ok, err) = odah(&body_render(&model, &params, &out, &args));
        assert!(ok, "{err}");
        image::open(&out).unwrap().to_rgb8()
    };
    let still = render("still.png", "front", &[]);
    let rink = render("rink.png", "front", &["--rink"]);
    let again = render("again.png", "front", &["--rink"]);
    assert!(rink == again, "two renders in the rink differ");
    // The bottom rows: the clear colour without the rink, ice with it.
    let bottom = |im: &image::RgbImage| (0..320).map(|x| *im.get_pixel(x, 178)).collect::<Vec<_>>();
    assert!(
        bottom(&still).windows(2).all(|w| w[0] == w[1]),
        "the still has a background"
    );
    assert_ne!(bottom(&still), bottom(&rink), "no ice under the body");
    // A half turn puts the front camera behind the body: the back view.
    let back = render("back.png", "back", &["--rink"]);
    let turned = render("turned.png", "front", &["--rink", "--yaw", "180"]);
    let differ = back.pixels().zip(turned.pixels()).filter(|(a, b)| a != b).count();
    assert!(
        differ * 100 < 320 * 180,
        "{differ} pixels differ between --view back and --yaw 180"
    );
    assert_ne!(rink, turned);
    let (ok, err) = odah(&[
        "body",
        "render",
        "--params",
        params.to_str().unwrap(),
        "--yaw",
        "nan",
        "--out",
        dir.join("x.png").to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("not a finite number"), "{err}");
}
