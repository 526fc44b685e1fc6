//! `odah augment lock-arms`: the method's +10 motion files — a trial with
//! arm movement turned into one with both arms locked behind the back.

use super::motion::locked_arms;
use crate::formats::osim;
use crate::kinematics::ik::output::write_coordinates;
use crate::kinematics::ik::CoordinateSeries;
use crate::synth::markers::exact_markers;
use crate::synth::study::write_markers;
use crate::{Error, Result};
use std::path::Path;

/// The arm coordinates that the locked posture sets, per side.
const ARM: [&str; 5] = ["arm_flex", "arm_add", "arm_rot", "elbow_flex", "pro_sup"];

/// Replaces every arm coordinate of `motion` (a .mot on `model`) by the
/// arms-behind-the-back posture, writes the new motion to `out` and, when
/// `trc` is given, the model's exact markers for it. Returns the frame count.
pub fn lock_arms(model: &Path, motion: &Path, out: &Path, trc: Option<&Path>) -> Result<usize> {
    let m = osim::read_osim(model)?;
    let series = CoordinateSeries::read(motion, &m)?;
    if series.q.is_empty() {
        return Err(Error::format(
            motion,
            "no rows; expected a motion with at least one frame",
        ));
    }
    let posture = locked_arms(&m)?;
    let mut idx = vec![];
    for (s, side) in ["r", "l"].iter().enumerate() {
        for (k, base) in ARM.iter().enumerate() {
            let name = format!("{base}_{side}");
            let i = m.coordinate_index(&name).ok_or_else(|| {
                Error::format(
                    model,
                    format!("no coordinate '{name}'; expected a skater model (Rajagopal names)"),
                )
            })?;
            idx.push((i, posture[s][k]));
        }
    }
    let q: Vec<Vec<f64>> = series
        .q
        .iter()
        .map(|row| {
            let mut r = row.clone();
            for &(i, v) in &idx {
                r[i] = v;
            }
            r
        })
        .collect();
    write_coordinates(out, &m, series.times.iter().copied().zip(q.iter().map(Vec::as_slice)))?;
    if let Some(t) = trc {
        let n = series.times.len();
        let rate = if n > 1 {
            (n - 1) as f64 / (series.times[n - 1] - series.times[0])
        } else {
            1.0
        };
        write_markers(t, &series.times, &exact_markers(&m, &q)?, rate, true)?;
    }
    Ok(q.len())
}
