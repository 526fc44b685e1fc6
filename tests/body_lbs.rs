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
    // and 2 vertices with every feature fetched on its own (1 lane).
    let configs = [
        (None, None, None),
        (Some(16), Some(1), None),
        (Some(20), Some(3), Some(4)),
        (None, Some(2), Some(1)),
    ];
    let skinners = configs.map(|(fpi, vpi, lanes)| {
        let opts = odah::body::lbs_gpu::SkinOptions {
            frames_per_invocation: fpi,
            verts_per_invocation: vpi,
            feature_lanes: lanes,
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

/// The frame-major layout without correctives on the SMPL fixture (K = 8, 82
/// joint sets, 27 of them under 8 vertices, so chunks end inside a step of
/// the fetching lanes) against the f64 reference, for several subjects in one
/// submit and 130 frames (a third workgroup of frames, nearly empty).
#[test]
fn frame_major_skinning_without_correctives_matches_f64_reference() {
    let Some((model, ..)) = smpl_fixture() else { return };
    let ctx = common::gpu();
    let opts = odah::body::lbs_gpu::SkinOptions {
        correctives: false,
        frame_major: Some(true),
        ..Default::default()
    };
    let skinner = odah::body::lbs_gpu::Skinner::new(&ctx, &model, opts).unwrap();
    assert!(skinner.frame_major);
    let a = random_params(&model, 130, 31, true);
    let b = random_params(&model, 5, 32, false);
    let sa = skinner.subject(&ctx, &a.betas).unwrap();
    let sb = skinner.subject(&ctx, &b.betas).unwrap();
    let both = skinner.pose_many(&ctx, &[(&sa, &a), (&sb, &b)], false).unwrap();
    for (batch, p) in both.iter().zip([&a, &b]) {
        let (cv, _) = lbs::pose_batch(&model, p, false);
        let err = max_abs_diff(&batch.read_verts(&ctx, model.num_verts).unwrap(), &cv);
        assert!(err < 1e-5, "max vertex error {err}");
    }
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
