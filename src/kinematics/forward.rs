//! The logic of `odah model info` and `odah fk`, kept in the library so the
//! binary only parses arguments and prints.

use crate::formats::{mot, osim, trc};
use crate::skeleton::fk::KinematicProgram;
use crate::skeleton::model::{JointKind, Model, MotionType};
use crate::{Error, Result};
use std::fmt::Write as _;
use std::path::Path;

/// Text description of a model: bodies, joints, coordinates, markers,
/// constraints and the element kinds that were skipped as kinematically
/// irrelevant (so a user sees what odah ignored).
pub fn model_info(path: &Path) -> Result<String> {
    let m = osim::read_osim(path)?;
    // Building the program checks that the model is a tree FK can evaluate.
    KinematicProgram::new(&m)?;
    Ok(describe(&m))
}

/// [`model_info`] for an already-read model.
pub fn describe(m: &Model) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "model '{}' (OpenSimDocument Version {})", m.name, m.document_version);
    let _ = writeln!(o, "bodies: {} (+ ground '{}')", m.bodies.len() - 1, m.bodies[0].name);
    for b in &m.bodies[1..] {
        let _ = writeln!(
            o,
            "  {:<20} mass {:.6} kg, mass centre [{:.6}, {:.6}, {:.6}]",
            b.name, b.mass, b.mass_center[0], b.mass_center[1], b.mass_center[2]
        );
    }
    let _ = writeln!(o, "joints: {}", m.joints.len());
    for j in &m.joints {
        let extra = match &j.kind {
            JointKind::Custom(axes) => {
                let fns: Vec<&str> = axes.iter().map(|a| a.function.type_name()).collect();
                format!(" [{}]", fns.join(", "))
            }
            _ => String::new(),
        };
        let _ = writeln!(
            o,
            "  {:<20} {:<15} parent {:<12} child {:<12}{extra}",
            j.name,
            j.kind.type_name(),
            m.bodies[j.parent.body].name,
            m.bodies[j.child.body].name
        );
    }
    let _ = writeln!(o, "coordinates: {}", m.coordinates.len());
    for c in &m.coordinates {
        let mt = match c.motion_type {
            MotionType::Rotational => "rotational",
            MotionType::Translational => "translational",
            MotionType::Coupled => "coupled",
        };
        let mut flags = Vec::new();
        if c.locked {
            flags.push("locked");
        }
        if c.clamped {
            flags.push("clamped");
        }
        let _ = writeln!(
            o,
            "  {:<20} {:<13} range [{}, {}] default {}{}  (joint {})",
            c.name,
            mt,
            c.range[0],
            c.range[1],
            c.default_value,
            if flags.is_empty() {
                String::new()
            } else {
                format!(" {}", flags.join(" "))
            },
            m.joints[c.joint].name
        );
    }
    let _ = writeln!(o, "constraints: {}", m.couplers.len());
    for c in &m.couplers {
        let _ = writeln!(
            o,
            "  {:<20} CoordinateCouplerConstraint {} = {} * {}({}){}",
            c.name,
            m.coordinates[c.dependent].name,
            c.scale_factor,
            c.function.type_name(),
            m.coordinates[c.independent].name,
            if c.enforced { "" } else { " (not enforced)" }
        );
    }
    let _ = writeln!(o, "markers: {}", m.markers.len());
    for mk in &m.markers {
        let _ = writeln!(
            o,
            "  {:<20} on {:<12} [{:.6}, {:.6}, {:.6}]{}",
            mk.name,
            m.bodies[mk.frame.body].name,
            mk.location[0],
            mk.location[1],
            mk.location[2],
            if mk.fixed { " fixed" } else { "" }
        );
    }
    if m.skipped.is_empty() {
        let _ = writeln!(o, "skipped (no effect on kinematics): none");
    } else {
        let _ = writeln!(o, "skipped (no effect on kinematics):");
        for s in &m.skipped {
            let _ = writeln!(o, "  {} x{}", s.kind, s.count);
        }
    }
    o
}

/// Converts a motion table to coordinate vectors (rad / m), one per row:
/// columns are matched by coordinate name; coordinates without a column keep
/// their default value; with `inDegrees=yes` only Rotational coordinates are
/// converted (OpenSim leaves Coupled ones, e.g. knee_angle_r_beta, in radians).
pub fn motion_to_coordinates(m: &Model, st: &mot::Storage) -> Result<(Vec<f64>, Vec<Vec<f64>>)> {
    let tcol = st
        .column("time")
        .ok_or_else(|| Error::Invalid("motion has no 'time' column".into()))?;
    let deg = st.in_degrees_checked().map_err(Error::Invalid)?.unwrap_or(false);
    let cols: Vec<Option<usize>> = m.coordinates.iter().map(|c| st.column(&c.name)).collect();
    if cols.iter().all(|c| c.is_none()) {
        return Err(Error::Invalid(
            "motion has no column named after any model coordinate".into(),
        ));
    }
    let defaults: Vec<f64> = m.coordinates.iter().map(|c| c.default_value).collect();
    let mut times = Vec::with_capacity(st.num_rows());
    let mut qs = Vec::with_capacity(st.num_rows());
    for r in 0..st.num_rows() {
        let row = st.row(r);
        // A NaN coordinate would reach every marker and joint of the frame;
        // a motion has no missing values (unlike marker data).
        let used = std::iter::once(tcol).chain(cols.iter().flatten().copied());
        if let Some(k) = used.into_iter().find(|&k| !row[k].is_finite()) {
            return Err(Error::Invalid(format!(
                "data row {} (time {}): '{}' is {}; expected a finite number",
                r + 1,
                row[tcol],
                st.labels[k],
                row[k]
            )));
        }
        if let Some(&prev) = times.last() {
            if row[tcol] <= prev {
                return Err(Error::Invalid(format!(
                    "data row {}: time {} does not follow {prev}; times must increase strictly",
                    r + 1,
                    row[tcol]
                )));
            }
        }
        times.push(row[tcol]);
        let q: Vec<f64> = cols
            .iter()
            .enumerate()
            .map(|(i, c)| match c {
                Some(k) => {
                    let v = row[*k];
                    if deg && m.coordinates[i].motion_type == MotionType::Rotational {
                        v.to_radians()
                    } else {
                        v
                    }
                }
                None => defaults[i],
            })
            .collect();
        qs.push(q);
    }
    Ok((times, qs))
}

fn rate(times: &[f64]) -> f64 {
    if times.len() >= 2 {
        let dt = (times[times.len() - 1] - times[0]) / (times.len() - 1) as f64;
        if dt > 0.0 && dt.is_finite() {
            return 1.0 / dt;
        }
    }
    100.0
}

/// `odah fk`: evaluates the model at every row of the motion and writes the
/// model markers (and optionally the joint centres) in ground as .trc files in
/// metres.
pub fn fk(model: &Path, motion: &Path, out: &Path, joints_out: Option<&Path>) -> Result<()> {
    let m = osim::read_osim(model)?;
    let prog = KinematicProgram::new(&m)?;
    let st = mot::read_mot(motion)?;
    let (times, qs) = motion_to_coordinates(&m, &st).map_err(|e| Error::format(motion, e.to_string()))?;
    let hz = rate(&times);
    let fname = |p: &Path| {
        p.file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let mut markers = trc::Trc::new(m.markers.iter().map(|k| k.name.clone()).collect(), hz, "m", &fname(out));
    let mut joints =
        joints_out.map(|p| trc::Trc::new(m.joints.iter().map(|j| j.name.clone()).collect(), hz, "m", &fname(p)));
    for (t, q) in times.iter().zip(&qs) {
        let pose = prog.pose(q)?;
        markers.push_frame(*t, &pose.markers)?;
        if let Some(j) = joints.as_mut() {
            j.push_frame(*t, &pose.joint_centres)?;
        }
    }
    trc::write_trc(&markers, out)?;
    if let (Some(j), Some(p)) = (joints, joints_out) {
        trc::write_trc(&j, p)?;
    }
    Ok(())
}
