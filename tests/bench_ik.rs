//! `odah bench ik` logic on the walking fixture: it solves every frame on the
//! CPU and on the device and reports both against OpenSim's converged IK.

mod common;

#[test]
fn bench_ik_reports_agreement_with_opensim_reference() {
    let Some(dir) = common::rajagopal() else { return };
    let r = odah::bench::ik::run(
        &odah::gpu::ContextOptions::default(),
        &dir.join("IK/ik_setup_walk.xml"),
        &dir.join("opensim-4.6/subject_scaled_walk.osim"),
        &dir.join("ExpData/motion_capture_walk.trc"),
        Some(&dir.join("opensim-4.6/ik_walk_acc1e-08.mot")),
        1e-6,
        odah::kinematics::ik::gpu::DEFAULT_CHUNK,
        1,
    )
    .unwrap();
    assert_eq!(r.frames, 238);
    assert!(r.cpu.seconds > 0.0 && r.cpu.frames_per_s > 0.0);
    let gpu = r.gpu.as_ref().expect("the device row");
    for row in [&r.cpu, gpu] {
        let (col, d) = row.max_diff_vs_reference.clone().expect("reference compared");
        // Degrees: within 0.2° everywhere (pro_sup sits on its limit, OpenSim 0.13° short of it).
        assert!(d < 0.2, "{}: max difference {d} in {col}", row.method);
        assert!(
            (row.total_rmse_m - 9.2945e-3).abs() < 1e-5,
            "{}: total RMSE {}",
            row.method,
            row.total_rmse_m
        );
    }
    let d = r.device.as_ref().unwrap();
    assert!(d.stats.evaluations > 0 && d.stats.frames >= r.frames);
    let table = r.table();
    assert!(
        table.contains("frames/s") && table.contains("odah device batch"),
        "{table}"
    );
    println!("{table}");
}
