//! Skinning against smplx's own output, and the GPU passes against the f64 reference.

mod common;

use odah::body::{lbs, BodyModel, PoseParams};
use odah::formats::npy;

fn load_npy(path: &std::path::Path) -> npy::Array {
    npy::read_npy(&std::fs::read(path).unwrap(), "x").unwrap()
}

fn smpl_fixture(test: &str) -> Option<(BodyModel, PoseParams, npy::Array, npy::Array)> {
    let dir = common::fixtures(test)?.join("body");
    let model = BodyModel::load_npz(&dir.join("smpl_synthetic.npz")).unwrap();
    let params: PoseParams =
        serde_json::from_slice(&std::fs::read(dir.join("smpl_params.json")).unwrap()).unwrap();
    Some((
        model,
        params,
        load_npy(&dir.join("smpl_verts_f64.npy")),
        load_npy(&dir.join("smpl_joints_f64.npy")),
    ))
}

#[test]
fn cpu_reference_matches_smplx() {
    let Some((model, params, verts, joints)) = smpl_fixture("cpu_reference_matches_smplx") else {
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
