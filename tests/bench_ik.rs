//! `odah bench ik` logic on the walking fixture: it solves every frame and
//! reports odah's angles against OpenSim's converged IK.

mod common;

#[test]
fn bench_ik_reports_agreement_with_opensim_reference() {
    let Some(dir) = common::rajagopal() else { return };
    let r = odah::commands::bench_ik::run(
        &dir.join("IK/ik_setup_walk.xml"),
        &dir.join("opensim-4.6/subject_scaled_walk.osim"),
        &dir.join("ExpData/motion_capture_walk.trc"),
        Some(&dir.join("opensim-4.6/ik_walk_acc1e-08.mot")),
        1e-5,
    )
    .unwrap();
    assert_eq!(r.frames, 238);
    assert!(r.odah_s > 0.0 && r.odah_frames_per_s > 0.0);
    let (col, d) = r.max_diff_vs_reference.clone().expect("reference compared");
    // Degrees: within 0.2° everywhere (pro_sup sits on its limit, OpenSim 0.13° short of it).
    assert!(d < 0.2, "max difference {d} in {col}");
    assert!(
        (r.odah_total_rmse_m - 9.2945e-3).abs() < 1e-5,
        "total RMSE {}",
        r.odah_total_rmse_m
    );
    assert!(r.table().contains("frames/s"));
}
