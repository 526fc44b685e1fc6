//! Skinning against smplx's own output, and the GPU passes against the f64 reference.

mod common;

use odah::body::{lbs, BodyModel, PoseParams};
use odah::formats::npy;

fn load_npy(path: &std::path::Path) -> npy::Array {
    npy::read_npy(&std::fs::read(path).unwrap(), "x").unwrap()
}

fn smpl_fixture() -> Option<(BodyModel, PoseParams, npy::Array, npy::Array)> {
    let dir = common::fixtures()?.join("body");
    let model = BodyModel::load_npz(&dir.join("smpl_synthetic.npz")).unwrap();
    let params: PoseParams = serde_json::from_slice(&std::fs::read(dir.join("smpl_params.json")).unwrap()).unwrap();
    Some((
        model,
        params,
        load_npy(&dir.join("smpl_verts_f64.npy")),
        load_npy(&dir.join("smpl_joints_f64.npy")),
    ))
}

#[test]
fn cpu_reference_matches_smplx() {
    let Some((model, params, verts, joints)) = smpl_fixture() else {
        return;
    };
    assert_eq!(model.num_verts, 6890);
    assert!(model.posedirs.is_some());
    params.validate(&model, "smpl_params.json").unwrap();
    let (v, j) = lbs::pose_batch(&model, &params, true);
    let dv = v
        .iter()
        .zip(&verts.data)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let dj = j
        .iter()
        .zip(&joints.data)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    // smplx shifts the Rodrigues angle by 1e-8 per component: ≤ 2.1e-8 m by its README.
    assert!(dv < 1e-7, "max vertex difference to smplx {dv}");
    assert!(dj < 1e-7, "max joint difference to smplx {dj}");
    // Without correctives the result must differ (the fixture's posedirs are not zero).
    let (v0, _) = lbs::pose_batch(&model, &params, false);
    let d0 = v0
        .iter()
        .zip(&verts.data)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(d0 > 1e-4, "correctives had no effect ({d0})");
}

fn random_params(model: &BodyModel, frames: usize, seed: u64, extreme: bool) -> PoseParams {
    let mut rng = common::Rng(seed);
    let amax = if extreme { std::f64::consts::PI } else { 0.6 };
    let bmax = if extreme { 5.0 } else { 2.0 };
    PoseParams {
        betas: (0..model.num_betas).map(|_| rng.uniform(-bmax, bmax)).collect(),
        poses: (0..frames)
            .map(|_| {
                (0..model.num_joints)
                    .map(|_| [0; 3].map(|_| rng.uniform(-amax, amax)))
                    .collect()
            })
            .collect(),
        transl: (0..frames).map(|_| [0; 3].map(|_| rng.uniform(-1.0, 1.0))).collect(),
    }
}

fn max_abs_diff(a: &[f32], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 - y).abs())
        .fold(0.0, |m, d| if d.is_nan() { f64::INFINITY } else { m.max(d) })
}

/// 1,000 random poses (angles up to ±π per axis component, β up to ±5) in
/// batches of subjects: the device result equals the f64 reference to 1e-5 m.
#[test]
fn gpu_skinning_matches_f64_reference() {
    let Some((model, ..)) = smpl_fixture() else {
        return;
    };
    let ctx = common::gpu();
    // The default work per invocation (on lavapipe with correctives: 256
    // frames in tiles of 32, 3 vertices, 8 feature lanes), whose 199-frame
    // batch ends in half a pair of frames; a GPU's (16 frames in one tile of
    // 16, 1 vertex), whose 201-frame batch ends in a short run; 3 vertices
    // with runs of 20 frames, so the last invocation's third slot is past the
    // end (6,890 = 3 × 2,297 − 1) and the tile is cut short, with the features
    // of a step fetched by 4 lanes in two fetches (a 4-lane subgroup's path);
    // and 2 vertices with every feature fetched on its own (1 lane). The
    // third reads the normals pass's vertices one float a texel, the path of
    // devices without RGB32F texel buffers.
    let configs = [
        (None, None, None, None),
        (Some(16), Some(1), None, None),
        (Some(20), Some(3), Some(4), Some(false)),
        (None, Some(2), Some(1), None),
    ];
    let skinners = configs.map(|(fpi, vpi, lanes, rgb_texels)| {
        let opts = odah::body::lbs_gpu::SkinOptions {
            frames_per_invocation: fpi,
            verts_per_invocation: vpi,
            feature_lanes: lanes,
            rgb_texels,
            ..Default::default()
        };
        odah::body::lbs_gpu::Skinner::new(&ctx, &model, opts).unwrap()
    });
    assert_eq!(skinners[0].k, model.max_influences());
    let mut worst_v: f64 = 0.0;
    let mut worst_j: f64 = 0.0;
    let mut worst_n: f64 = 0.0;
    let mut total = 0;
    for (s, (frames, extreme)) in [(199, false), (201, false), (300, true), (300, true)]
        .into_iter()
        .enumerate()
    {
        let params = random_params(&model, frames, 100 + s as u64, extreme);
        let skinner = &skinners[s];
        let subject = skinner.subject(&ctx, &params.betas).unwrap();
        let posed = skinner.pose(&ctx, &subject, &params, false).unwrap();
        let gv = posed.read_verts(&ctx, model.num_verts).unwrap();
        let gj = posed.read_joints(&ctx, model.num_joints).unwrap();
        let gn = posed.read_normals(&ctx, model.num_verts).unwrap().unwrap();
        assert!(gv.iter().all(|x| x.is_finite()), "NaN/inf in GPU vertices");
        let (cv, cj) = lbs::pose_batch(&model, &params, true);
        worst_v = worst_v.max(max_abs_diff(&gv, &cv));
        worst_j = worst_j.max(max_abs_diff(&gj, &cj));
        // Normals on the first frames and the last ones (the f64 normals are per
        // mesh): the pass takes frames in groups, and odd batch lengths leave the
        // last group short.
        let vn = model.num_verts * 3;
        for f in (0..6).chain(frames - 3..frames) {
            let cn = lbs::vertex_normals(&cv[f * vn..(f + 1) * vn], &model.faces);
            for (g, c) in gn[f * vn..(f + 1) * vn].chunks(3).zip(cn.chunks(3)) {
                let dot = g[0] as f64 * c[0] + g[1] as f64 * c[1] + g[2] as f64 * c[2];
                worst_n = worst_n.max(1.0 - dot);
            }
        }
        total += frames;
    }
    common::assert_clean(&ctx);
    eprintln!("{total} poses: max vertex error {worst_v:.3e} m, joint {worst_j:.3e} m, normal 1-cos {worst_n:.3e}");
    assert_eq!(total, 1000);
    assert!(worst_v < 1e-5, "max vertex error {worst_v}");
    assert!(worst_j < 1e-5, "max joint error {worst_j}");
    assert!(worst_n < 1e-3, "normals deviate: 1-cos = {worst_n}");
}

#[test]
fn gpu_skinning_is_deterministic() {
    let Some((model, ..)) = smpl_fixture() else {
        return;
    };
    let ctx = common::gpu();
    let skinner = odah::body::lbs_gpu::Skinner::new(&ctx, &model, Default::default()).unwrap();
    let params = random_params(&model, 64, 7, true);
    let run = || {
        let s = skinner.subject(&ctx, &params.betas).unwrap();
        let p = skinner.pose(&ctx, &s, &params, false).unwrap();
        (
            p.read_verts(&ctx, model.num_verts).unwrap(),
            p.read_normals(&ctx, model.num_verts).unwrap().unwrap(),
        )
    };
    let (a, an) = run();
    let (b, bn) = run();
    assert!(
        bytemuck::cast_slice::<f32, u8>(&a) == bytemuck::cast_slice::<f32, u8>(&b),
        "vertices differ between runs"
    );
    assert!(
        bytemuck::cast_slice::<f32, u8>(&an) == bytemuck::cast_slice::<f32, u8>(&bn),
        "normals differ between runs"
    );
    common::assert_clean(&ctx);
}

/// Reduced K: the error is real (the fixture has up to 8 influences) but bounded.
#[test]
fn reduced_k_error_is_reported_and_bounded() {
    let Some((model, ..)) = smpl_fixture() else {
        return;
    };
    assert!(model.max_influences() > 4);
    let ctx = common::gpu();
    let opts = odah::body::lbs_gpu::SkinOptions {
        k: Some(4),
        ..Default::default()
    };
    let skinner = odah::body::lbs_gpu::Skinner::new(&ctx, &model, opts).unwrap();
    assert_eq!(skinner.k, 4);
    let params = random_params(&model, 16, 9, false);
    let s = skinner.subject(&ctx, &params.betas).unwrap();
    let gv = skinner
        .pose(&ctx, &s, &params, false)
        .unwrap()
        .read_verts(&ctx, model.num_verts)
        .unwrap();
    let (cv, _) = lbs::pose_batch(&model, &params, true);
    let err = max_abs_diff(&gv, &cv);
    eprintln!("K=4 max vertex error against exact weights: {err:.3e} m");
    assert!(err > 1e-5 && err < 0.05, "K=4 error {err}");
}

/// A skinner without correctives in the layout asked for (checked taken).
fn skinner_without_correctives(
    ctx: &odah::gpu::Context,
    model: &BodyModel,
    frame_major: bool,
) -> odah::body::lbs_gpu::Skinner {
    let opts = odah::body::lbs_gpu::SkinOptions {
        correctives: false,
        frame_major: Some(frame_major),
        ..Default::default()
    };
    let skinner = odah::body::lbs_gpu::Skinner::new(ctx, model, opts).unwrap();
    assert_eq!(skinner.frame_major, frame_major);
    skinner
}

/// Two subjects posed in one submit without correctives, each against the
/// f64 reference to 1e-5 m.
fn two_subjects_match_f64(
    ctx: &odah::gpu::Context,
    model: &BodyModel,
    skinner: &odah::body::lbs_gpu::Skinner,
    a: &PoseParams,
    b: &PoseParams,
) {
    let sa = skinner.subject(ctx, &a.betas).unwrap();
    let sb = skinner.subject(ctx, &b.betas).unwrap();
    let both = skinner.pose_many(ctx, &[(&sa, a), (&sb, b)], false).unwrap();
    for (batch, p) in both.iter().zip([a, b]) {
        let (cv, _) = lbs::pose_batch(model, p, false);
        let err = max_abs_diff(&batch.read_verts(ctx, model.num_verts).unwrap(), &cv);
        assert!(err < 1e-5, "max vertex error {err}");
    }
}

/// The frame-major layout without correctives on the SMPL fixture (K = 8, 82
/// joint sets, 27 of them under 8 vertices, so chunks end inside a step of
/// the fetching lanes) against the f64 reference, for several subjects in one
/// submit and 130 frames (a third workgroup of frames, nearly empty).
#[test]
fn frame_major_skinning_without_correctives_matches_f64_reference() {
    let Some((model, ..)) = smpl_fixture() else { return };
    let ctx = common::gpu();
    let skinner = skinner_without_correctives(&ctx, &model, true);
    let a = random_params(&model, 130, 31, true);
    let b = random_params(&model, 5, 32, false);
    two_subjects_match_f64(&ctx, &model, &skinner, &a, &b);
    // With correctives the layout is refused, not silently dropped.
    let refused = odah::body::lbs_gpu::Skinner::new(
        &ctx,
        &model,
        odah::body::lbs_gpu::SkinOptions {
            frame_major: Some(true),
            ..Default::default()
        },
    );
    assert!(refused.is_err_and(|e| e.to_string().contains("without pose correctives")));
    common::assert_clean(&ctx);
}

/// The vertex-major layout without correctives (the pass's own branch,
/// weights and rows read once for all of an invocation's frames) against
/// the f64 reference, two subjects in one submit, the rest pose and
/// near-zero rotations among the frames.
#[test]
fn vertex_major_skinning_without_correctives_matches_f64_reference() {
    let Some((model, ..)) = smpl_fixture() else { return };
    let ctx = common::gpu();
    let skinner = skinner_without_correctives(&ctx, &model, false);
    let mut a = random_params(&model, 70, 41, true);
    // The rest pose and rotations below 1e-4 rad: the shaders' series branch.
    a.poses[0].iter_mut().for_each(|r| *r = [0.0; 3]);
    a.poses[1].iter_mut().for_each(|r| *r = [3e-5, -2e-5, 1e-5]);
    let b = random_params(&model, 3, 42, false);
    two_subjects_match_f64(&ctx, &model, &skinner, &a, &b);
    common::assert_clean(&ctx);
}

/// Several subjects in one submit give the same bytes as each posed alone.
#[test]
fn subjects_batched_in_one_submit_match_separate_batches() {
    let Some((model, ..)) = smpl_fixture() else { return };
    let ctx = common::gpu();
    let skinner = odah::body::lbs_gpu::Skinner::new(&ctx, &model, Default::default()).unwrap();
    let a = random_params(&model, 40, 21, false);
    let b = random_params(&model, 90, 22, true);
    let sa = skinner.subject(&ctx, &a.betas).unwrap();
    let sb = skinner.subject(&ctx, &b.betas).unwrap();
    let both = skinner.pose_many(&ctx, &[(&sa, &a), (&sb, &b)], false).unwrap();
    for (batch, (s, p)) in both.iter().zip([(&sa, &a), (&sb, &b)]) {
        let alone = skinner.pose(&ctx, s, p, false).unwrap();
        assert_eq!(
            batch.read_verts(&ctx, model.num_verts).unwrap(),
            alone.read_verts(&ctx, model.num_verts).unwrap()
        );
        assert_eq!(
            batch.read_normals(&ctx, model.num_verts).unwrap(),
            alone.read_normals(&ctx, model.num_verts).unwrap()
        );
        let (cv, _) = lbs::pose_batch(&model, p, true);
        assert!(max_abs_diff(&batch.read_verts(&ctx, model.num_verts).unwrap(), &cv) < 1e-5);
    }
    common::assert_clean(&ctx);
}

/// Work per invocation outside what the pass holds is a clear error, not a
/// pipeline that silently skins fewer vertices or reads lanes that are not there.
#[test]
fn work_per_invocation_out_of_range_is_an_error() {
    let Some((model, ..)) = smpl_fixture() else {
        return;
    };
    let ctx = common::gpu();
    let refusal = |opts, what: String| match odah::body::lbs_gpu::Skinner::new(&ctx, &model, opts) {
        Ok(_) => panic!("{what} accepted"),
        Err(e) => e.to_string(),
    };
    for vpi in [0, odah::body::lbs_gpu::MAX_VERTS_PER_INVOCATION + 1] {
        let opts = odah::body::lbs_gpu::SkinOptions {
            verts_per_invocation: Some(vpi),
            ..Default::default()
        };
        let msg = refusal(opts, format!("{vpi} vertices per invocation"));
        assert!(msg.contains("vertices per skinning invocation"), "{msg}");
    }
    for lanes in [0, 3, 16] {
        let opts = odah::body::lbs_gpu::SkinOptions {
            feature_lanes: Some(lanes),
            ..Default::default()
        };
        let msg = refusal(opts, format!("{lanes} feature lanes"));
        assert!(msg.contains("feature lanes"), "{msg}");
    }
}

/// Both bandwidth baselines copy every word (checked inside), also where
/// their workgroups need two rows (more than 65,535 of them), and the figure
/// the skinning pass is measured against is the faster one.
#[test]
fn copy_kernels_copy_every_word_in_two_rows() {
    let ctx = common::gpu();
    let bytes = (65_535 * 64 + 64 * 3) * 16;
    let c = odah::bench::lbs::copy_bandwidths(&ctx, bytes, 1).unwrap();
    let texel = c.texel_gb_per_s.expect("lavapipe runs the texel copy (shaderInt64)");
    for gb_per_s in [c.storage_gb_per_s, texel] {
        assert!(gb_per_s.is_finite() && gb_per_s > 0.0, "{c:?}");
    }
    assert_eq!(c.best_gb_per_s, c.storage_gb_per_s.max(texel), "{c:?}");
    common::assert_clean(&ctx);
}

/// Two joints, four vertices, one shape direction and one pose corrective:
/// small enough to pose by hand (see `lbs_f64_poses_a_two_joint_body_by_hand`).
fn two_joint_body() -> BodyModel {
    let (v, j, s) = (4, 2, 1);
    let mut shapedirs = vec![0.0; v * 3 * s];
    shapedirs[2 * 3] = 1.0; // v2.x moves by β
    shapedirs[3 + 1] = 0.5; // v1.y moves by β/2
    let mut posedirs = vec![0.0; v * 3 * 9];
    posedirs[(3 * 3 + 2) * 9 + 1] = 1.0; // v3.z += (R₁ − I)[0][1]
    BodyModel {
        num_verts: v,
        num_joints: j,
        num_betas: s,
        v_template: vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 2.0, 0.0, 0.0, 2.0, 1.0, 0.0],
        faces: vec![0, 1, 3, 1, 2, 3],
        shapedirs,
        posedirs: Some(posedirs),
        // Joint 0 at v0, joint 1 at v1.
        j_regressor: vec![1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
        weights: vec![1.0, 0.0, 0.5, 0.5, 0.0, 1.0, 0.0, 1.0],
        parents: vec![None, Some(0)],
        part_labels: None,
        joint_names: Some(vec!["pelvis".into(), "spine".into()]),
        uv: None,
    }
}

fn close(got: &[f64], want: &[f64], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (i, (a, b)) in got.iter().zip(want).enumerate() {
        assert!((a - b).abs() < 1e-12, "{what}[{i}]: {a} vs {b}\n{got:?}");
    }
}

/// β = 2 puts v1 at (1, 1, 0) (joint 1) and v2 at (4, 0, 0). The root turns
/// 90° about x, joint 1 90° about z, and t = (0, 0, 10). Worked by hand:
/// v2 turns about joint 1 to (2, 4, 0), v1 (half-weighted) to (1, 1, 0),
/// v3 to (1, 2, −1) with its corrective (R₁ − I)[0][1] = −1 on z, and the
/// root maps (x, y, z) to (x, −z, y). A second frame only moves.
#[test]
fn lbs_f64_poses_a_two_joint_body_by_hand() {
    use std::f64::consts::FRAC_PI_2;
    let m = two_joint_body();
    let params = PoseParams {
        betas: vec![2.0],
        poses: vec![vec![[FRAC_PI_2, 0.0, 0.0], [0.0, 0.0, FRAC_PI_2]], vec![[0.0; 3]; 2]],
        transl: vec![[0.0, 0.0, 10.0], [1.0, 2.0, 3.0]],
    };
    params.validate(&m, "by hand").unwrap();
    let (v, j) = lbs::pose_batch(&m, &params, true);
    #[rustfmt::skip]
    let want_v = [
        0.0, 0.0, 10.0,  1.0, 0.0, 11.0,  2.0, 0.0, 14.0,  1.0, 1.0, 12.0,
        1.0, 2.0, 3.0,   2.0, 3.0, 3.0,   5.0, 2.0, 3.0,   3.0, 3.0, 3.0,
    ];
    close(&v, &want_v, "vertices");
    close(
        &j,
        &[0.0, 0.0, 10.0, 1.0, 0.0, 11.0, 1.0, 2.0, 3.0, 2.0, 3.0, 3.0],
        "joints",
    );
    // Without correctives v3 stays at z = 0 before the root turn.
    let (v0, _) = lbs::pose_batch(&m, &params, false);
    close(&v0[9..12], &[1.0, 0.0, 12.0], "v3 without correctives");
    // A model without posedirs skins the same as correctives off.
    let plain = BodyModel {
        posedirs: None,
        ..m.clone()
    };
    assert_eq!(lbs::pose_batch(&plain, &params, true).0, v0);
    // Steps 1–2 on their own.
    let shaped = lbs::Shaped::new(&m, &[2.0]);
    close(
        &shaped.verts,
        &[0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 4.0, 0.0, 0.0, 2.0, 1.0, 0.0],
        "v_shaped",
    );
    assert_eq!(shaped.joints, [glam::DVec3::ZERO, glam::DVec3::new(1.0, 1.0, 0.0)]);
    // Fewer betas than the model has are padded with zeros.
    let none = PoseParams {
        betas: vec![],
        ..params.clone()
    };
    assert_eq!(none.betas_padded(&m), [0.0]);
    assert_eq!(
        lbs::pose_batch(&m, &none, true).0,
        lbs::pose_batch(
            &m,
            &PoseParams {
                betas: vec![0.0],
                ..params
            },
            true
        )
        .0
    );
}

/// Rodrigues' formula against sin θ/θ and 2 sin²(θ/2)/θ², which stay exact
/// where 1 − cos θ cancels: on both sides of the switch to the series and
/// at large angles.
#[test]
fn lbs_f64_rodrigues_is_exact_on_both_sides_of_the_series() {
    for th in [0.0, 1e-9, 3e-7, 9.9e-7, 1.01e-6, 1e-3, 0.5, 3.0, 7.0] {
        let dir = glam::DVec3::new(0.48, -0.6, 0.64); // unit
        let r = dir * th;
        let got = lbs::rodrigues(r.to_array());
        let (a, b) = if th == 0.0 {
            (1.0, 0.5)
        } else {
            (th.sin() / th, 2.0 * (th / 2.0).sin().powi(2) / (th * th))
        };
        let k = glam::DMat3::from_cols(
            glam::DVec3::new(0.0, r.z, -r.y),
            glam::DVec3::new(-r.z, 0.0, r.x),
            glam::DVec3::new(r.y, -r.x, 0.0),
        );
        // The antisymmetric part is sin θ/θ · K, to the last bits of θ's
        // size; the symmetric part, 1 + 2 sin²(θ/2)/θ² · K², to those of 1
        // (there 1 − cos θ cancels, and the series' second term is below f64).
        let (anti, sym) = ((got - got.transpose()) * 0.5, (got + got.transpose()) * 0.5);
        let (want_anti, want_sym) = (k * a, glam::DMat3::IDENTITY + k * k * b);
        for c in 0..3 {
            for row in 0..3 {
                let (g, w) = (anti.col(c)[row], want_anti.col(c)[row]);
                assert!(
                    (g - w).abs() <= 4.0 * f64::EPSILON * th,
                    "θ = {th}: sin θ/θ part [{row}][{c}] {g} vs {w}"
                );
                let (g, w) = (sym.col(c)[row], want_sym.col(c)[row]);
                assert!(
                    (g - w).abs() <= 4.0 * f64::EPSILON,
                    "θ = {th}: cos part [{row}][{c}] {g} vs {w}"
                );
            }
        }
        // A rotation: orthonormal with determinant 1.
        let e = (got * got.transpose() - glam::DMat3::IDENTITY).to_cols_array();
        assert!(
            e.iter().all(|x| x.abs() < 4e-15) && (got.determinant() - 1.0).abs() < 4e-15,
            "θ = {th}"
        );
    }
    // About an axis in the x–y plane the x–y entry is the series' second
    // term alone, b·rx·ry (K has no z component to add to it), so there it
    // is exact to its own last bits, not to those of 1.
    for th in [1e-9, 3e-7, 9.9e-7] {
        let s = th / 2f64.sqrt();
        let got = lbs::rodrigues([s, s, 0.0]);
        let want = 2.0 * (th / 2.0).sin().powi(2) / (th * th) * s * s;
        let (xy, yx) = (got.col(1)[0], got.col(0)[1]);
        for g in [xy, yx] {
            assert!(
                (g - want).abs() <= 1e-14 * want,
                "θ = {th}: (1 − cos θ)/θ² term {g} vs {want}"
            );
        }
    }
}

/// Normals are the area-weighted mean of the faces' normals; a vertex in no
/// face gets +Y rather than NaN.
#[test]
fn lbs_f64_vertex_normals_weigh_faces_by_area() {
    #[rustfmt::skip]
    let verts = [
        0.0, 0.0, 0.0,  2.0, 0.0, 0.0,  0.0, 2.0, 0.0,  // face A in z = 0, area 2
        0.0, 0.0, 1.0,  1.0, 0.0, 0.0,                  // face B in y = 0, area 1/2
        5.0, 5.0, 5.0,                                  // in no face
    ];
    let n = lbs::vertex_normals(&verts, &[0, 1, 2, 0, 3, 4]);
    let s = 17f64.sqrt();
    close(&n[0..3], &[0.0, 1.0 / s, 4.0 / s], "shared vertex");
    close(&n[3..6], &[0.0, 0.0, 1.0], "A");
    close(&n[9..12], &[0.0, 1.0, 0.0], "B");
    close(&n[15..18], &[0.0, 1.0, 0.0], "unused");
}

/// Every check of the parameters, with its limits inclusive, names the
/// array, index and (when the model names its joints) the joint.
#[test]
fn lbs_f64_parameters_are_checked_against_the_model() {
    let m = two_joint_body();
    let ok = PoseParams {
        betas: vec![lbs::MAX_BETA],
        poses: vec![vec![[lbs::MAX_ANGLE_RAD, 0.0, -lbs::MAX_ANGLE_RAD], [0.0; 3]]],
        transl: vec![[lbs::MAX_TRANSL_M, -lbs::MAX_TRANSL_M, 0.0]],
    };
    ok.validate(&m, "p.json").unwrap();
    let err = |p: PoseParams| p.validate(&m, "p.json").unwrap_err().to_string();
    let e = err(PoseParams {
        betas: vec![0.0, 0.0],
        ..ok.clone()
    });
    assert!(
        e.contains("p.json") && e.contains("'betas' has 2 values, the model has only 1"),
        "{e}"
    );
    let e = err(PoseParams {
        transl: vec![],
        ..ok.clone()
    });
    assert!(e.contains("'poses' has 1 frames but 'transl' has 0"), "{e}");
    let e = err(PoseParams {
        poses: vec![vec![[0.0; 3]]],
        ..ok.clone()
    });
    assert!(e.contains("'poses[0]' has 1 joints, expected 2"), "{e}");
    let e = err(PoseParams {
        betas: vec![lbs::MAX_BETA * (1.0 + f64::EPSILON)],
        ..ok.clone()
    });
    assert!(e.contains("'betas[0]'") && e.contains(lbs::BETA_RANGE), "{e}");
    let e = err(PoseParams {
        betas: vec![-f64::NAN],
        ..ok.clone()
    });
    assert!(e.contains("'betas[0]' is NaN"), "{e}");
    let mut p = ok.clone();
    p.poses[0][1][2] = -lbs::MAX_ANGLE_RAD * 1.01;
    let e = err(p);
    assert!(
        e.contains("'poses[0][1]' (joint spine)") && e.contains(lbs::ANGLE_RANGE),
        "{e}"
    );
    let mut p = ok.clone();
    p.poses[0][0][1] = f64::INFINITY;
    assert!(err(p).contains("'poses[0][0]' (joint pelvis)"));
    let mut p = ok.clone();
    p.transl[0][2] = lbs::MAX_TRANSL_M * 1.000001;
    let e = err(p);
    assert!(e.contains("'transl[0]'") && e.contains(lbs::TRANSL_RANGE), "{e}");
    assert!(lbs::beta_ok(-lbs::MAX_BETA) && !lbs::beta_ok(f64::INFINITY));
    assert!(lbs::angle_ok(-lbs::MAX_ANGLE_RAD) && !lbs::angle_ok(f64::NAN));
    assert!(lbs::transl_ok(-lbs::MAX_TRANSL_M) && !lbs::transl_ok(-f64::INFINITY));
}
