//! IK results in the files OpenSim's InverseKinematicsTool writes, laid out
//! line for line like OpenSim 4.6's (version-1 Storage header, `%16.8f`
//! numbers, tab separated), so tools that read OpenSim's output read odah's.

use super::TrialSolution;
use crate::formats::atomic_write;
use crate::skeleton::model::{Model, MotionType};
use crate::Result;
use std::io::Write;
use std::path::Path;

fn num(v: f64) -> String {
    format!("{v:16.8}")
}

fn header(
    w: &mut impl Write,
    name: &str,
    rows: usize,
    cols: usize,
    deg: bool,
    units_note: bool,
) -> std::io::Result<()> {
    writeln!(w, "{name}")?;
    writeln!(w, "version=1")?;
    writeln!(w, "nRows={rows}")?;
    writeln!(w, "nColumns={cols}")?;
    writeln!(w, "inDegrees={}", if deg { "yes" } else { "no" })?;
    if units_note {
        writeln!(w)?;
        writeln!(w, "Units are S.I. units (second, meters, Newtons, ...)")?;
        writeln!(
            w,
            "If the header above contains a line with 'inDegrees', this indicates whether rotational values are in degrees (yes) or radians (no)."
        )?;
        writeln!(w)?;
    }
    writeln!(w, "endheader")
}

/// Value as OpenSim's .mot stores it: Rotational coordinates in degrees,
/// Translational and Coupled ones as they are (OpenSim does not convert
/// Coupled coordinates such as knee_angle_r_beta).
pub fn coordinate_for_mot(model: &Model, i: usize, v: f64) -> f64 {
    match model.coordinates[i].motion_type {
        MotionType::Rotational => v.to_degrees(),
        _ => v,
    }
}

/// Writes the `Coordinates` .mot (all model coordinates, in model order).
pub fn write_motion(path: &Path, model: &Model, sol: &TrialSolution) -> Result<()> {
    write_coordinates(path, model, sol.frames.iter().map(|f| (f.time, f.q.as_slice())))
}

/// Writes coordinate rows `(time, q)` (rad / m, model order) as the
/// `Coordinates` .mot IK writes, for callers whose coordinates come from
/// elsewhere (a static pose, a generated motion).
pub fn write_coordinates<'a>(
    path: &Path,
    model: &Model,
    rows: impl ExactSizeIterator<Item = (f64, &'a [f64])>,
) -> Result<()> {
    atomic_write(path, |w| {
        header(w, "Coordinates", rows.len(), model.coordinates.len() + 1, true, true)?;
        let labels: Vec<&str> = std::iter::once("time")
            .chain(model.coordinates.iter().map(|c| c.name.as_str()))
            .collect();
        writeln!(w, "{}", labels.join("\t"))?;
        for (time, q) in rows {
            let row: Vec<String> = std::iter::once(num(time))
                .chain(q.iter().enumerate().map(|(i, v)| num(coordinate_for_mot(model, i, *v))))
                .collect();
            writeln!(w, "{}", row.join("\t"))?;
        }
        Ok(())
    })
}

/// Writes `_ik_marker_errors.sto`: total squared error, RMS and max marker
/// error per frame (m², m, m).
pub fn write_marker_errors(path: &Path, sol: &TrialSolution) -> Result<()> {
    atomic_write(path, |w| {
        header(w, "Model Marker Errors from IK", sol.frames.len(), 4, false, false)?;
        writeln!(w, "time\ttotal_squared_error\tmarker_error_RMS\tmarker_error_max")?;
        for f in &sol.frames {
            let e = &f.errors;
            writeln!(
                w,
                "{}\t{}\t{}\t{}",
                num(f.time),
                num(e.total_squared),
                num(e.rms),
                num(e.max)
            )?;
        }
        Ok(())
    })
}

/// Writes `_ik_model_marker_locations.sto`: model marker positions in ground
/// per frame, columns `<marker>_tx/_ty/_tz`.
pub fn write_marker_locations(path: &Path, sol: &TrialSolution) -> Result<()> {
    atomic_write(path, |w| {
        header(
            w,
            "Model Marker Locations from IK",
            sol.frames.len(),
            sol.markers.len() * 3 + 1,
            false,
            false,
        )?;
        let mut labels = vec!["time".to_string()];
        for m in &sol.markers {
            for a in ["tx", "ty", "tz"] {
                labels.push(format!("{m}_{a}"));
            }
        }
        writeln!(w, "{}", labels.join("\t"))?;
        for f in &sol.frames {
            let row: Vec<String> = std::iter::once(num(f.time))
                .chain(f.model_markers.iter().flatten().map(|v| num(*v)))
                .collect();
            writeln!(w, "{}", row.join("\t"))?;
        }
        Ok(())
    })
}
