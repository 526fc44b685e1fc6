//! FK against OpenSim 4.6 itself: its IK output reproduced through our FK, and
//! random configurations evaluated by OpenSim (tools/opensim_fk_reference.py).

mod common;

use odah::formats::{mot, osim};
use odah::skeleton::{cli, KinematicProgram};

#[test]
fn ik_output_reproduces_opensim_model_marker_locations() {
    let Some(dir) = common::rajagopal() else {
        return;
    };
    let model = osim::read_osim(&dir.join("opensim-4.6/subject_scaled_walk.osim")).unwrap();
    let prog = KinematicProgram::new(&model).unwrap();
    let motion = mot::read_mot(&dir.join("opensim-4.6/ik_walk_acc1e-08.mot")).unwrap();
    let locs =
        mot::read_mot(&dir.join("opensim-4.6/ik_walk_acc1e-08_ik_model_marker_locations.sto"))
            .unwrap();
    let (times, qs) = cli::motion_to_coordinates(&model, &motion).unwrap();
    assert_eq!(times.len(), locs.num_rows());
    let mut max_err = 0.0f64;
    let mut compared = 0usize;
    for (r, q) in qs.iter().enumerate() {
        let pose = prog.pose(q).unwrap();
        let row = locs.row(r);
        for (mi, mk) in model.markers.iter().enumerate() {
            let Some(cx) = locs.column(&format!("{}_tx", mk.name)) else {
                continue;
            };
            for k in 0..3 {
                let e = (pose.markers[mi][k] - row[cx + k]).abs();
                max_err = max_err.max(e);
            }
            compared += 1;
        }
    }
    println!(
        "IK output: {} frames, {compared} marker samples, max |FK - OpenSim| = {max_err:.3e} m",
        qs.len()
    );
    assert!(compared > 1000);
    assert!(max_err <= 1e-6, "max error {max_err:e} m");
}
