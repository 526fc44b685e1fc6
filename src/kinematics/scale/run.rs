//! The logic of `odah scale`: run a ScaleTool setup end to end.

use super::setup::ScaleSetup;
use super::{compute_scale_factors, place_markers, read_marker_set, scale_model, update_marker_set, write_scale_set};
use crate::formats::{osim, trc};
use crate::kinematics::ik::output;
use crate::{Error, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Overrides of what the setup file says.
#[derive(Debug, Clone, Default)]
pub struct ScaleConfig {
    /// Generic model instead of GenericModelMaker's `model_file`.
    pub model: Option<PathBuf>,
    /// Static trial instead of the ModelScaler's and MarkerPlacer's `marker_file`.
    pub static_trial: Option<PathBuf>,
    /// Final scaled model instead of the setup's output model file.
    pub out: Option<PathBuf>,
    /// Scale factor file instead of `output_scale_file`.
    pub scale_file: Option<PathBuf>,
    /// Static pose motion instead of the MarkerPlacer's `output_motion_file`.
    pub static_motion: Option<PathBuf>,
    /// Write only the outputs named here, none that the setup names: the
    /// pipeline writes only inside its dataset, whatever a study's setup
    /// file says (an `output_model_file` naming the study's own generic
    /// model would overwrite it).
    pub only_these_outputs: bool,
}

/// What a run did.
#[derive(Debug, Clone, Serialize)]
pub struct ScaleReport {
    /// (body, x y z factors) in model order, ground first.
    pub factors: Vec<(String, [f64; 3])>,
    /// (measurement, factor or null when no marker pair was usable).
    pub measurements: Vec<(String, Option<f64>)>,
    /// Total mass of the scaled model (kg).
    pub total_mass: f64,
    /// Static pose marker RMS error before placement (m), when markers were placed.
    pub static_rms: Option<f64>,
    /// Static pose max marker error before placement (m).
    pub static_max: Option<f64>,
    /// (marker, distance moved in m) for the placed markers.
    pub moved: Vec<(String, f64)>,
    /// Files written.
    pub written: Vec<PathBuf>,
}

impl ScaleReport {
    /// One line for a pipeline job: how many bodies were scaled and by how
    /// much, the mass and the static pose's fit.
    pub fn headline(&self) -> String {
        let scaled: Vec<[f64; 3]> = self
            .factors
            .iter()
            .map(|(_, f)| *f)
            .filter(|f| *f != [1.0; 3])
            .collect();
        let (lo, hi) = scaled
            .iter()
            .flatten()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
                (lo.min(x), hi.max(x))
            });
        let mut s = if scaled.is_empty() {
            "no body scaled".to_string()
        } else {
            format!("{} bodies scaled by {lo:.3}–{hi:.3}", scaled.len())
        };
        s.push_str(&format!(", {:.1} kg", self.total_mass));
        if let Some(r) = self.static_rms {
            s.push_str(&format!(", static marker RMS {:.2} mm", r * 1e3));
        }
        s
    }

    /// A few lines for the terminal.
    pub fn summary(&self) -> String {
        let mut s = String::from("scale factors:");
        for (b, f) in self.factors.iter().filter(|(_, f)| *f != [1.0; 3]) {
            s.push_str(&format!("\n  {b}: {:.5} {:.5} {:.5}", f[0], f[1], f[2]));
        }
        // OpenSim warns and goes on here too ("measurement not used to scale").
        for (m, _) in self.measurements.iter().filter(|(_, f)| f.is_none()) {
            s.push_str(&format!(
                "\nwarning: measurement '{m}' not used: none of its marker pairs is in both the model and \
                 the static trial (with data), so its axes keep their factors"
            ));
        }
        s.push_str(&format!("\ntotal mass {:.3} kg", self.total_mass));
        if let (Some(r), Some(m)) = (self.static_rms, self.static_max) {
            s.push_str(&format!(
                "\nstatic pose: marker RMS {:.2} mm, max {:.2} mm; {} markers placed",
                r * 1e3,
                m * 1e3,
                self.moved.len()
            ));
        }
        for p in &self.written {
            s.push_str(&format!("\nwrote {}", p.display()));
        }
        s
    }
}

/// Reads a static trial and refuses one without a single finite coordinate
/// (no rows, or every value missing): scaling and placement would then do
/// nothing, and the generic model would be written as if scaled.
fn read_static(p: &Path) -> Result<trc::Trc> {
    let t = trc::read_trc(p)?;
    if t.num_frames() == 0 {
        return Err(Error::format(
            p,
            "the static trial has no frames: nothing to scale or place markers by",
        ));
    }
    if !t.data.iter().any(|v| v.is_finite()) {
        return Err(Error::format(
            p,
            format!(
                "every marker of the static trial is missing in all its {} frames: nothing to scale or place markers by",
                t.num_frames()
            ),
        ));
    }
    Ok(t)
}

fn pick(o: &Option<PathBuf>, s: Option<&PathBuf>) -> Option<PathBuf> {
    o.clone().or_else(|| s.cloned())
}

/// An output: the option's path, else the setup's unless only the options'
/// are to be written.
fn output(opts: &ScaleConfig, o: Option<&PathBuf>, s: Option<&PathBuf>) -> Option<PathBuf> {
    o.cloned().or_else(|| s.filter(|_| !opts.only_these_outputs).cloned())
}

/// Runs the ScaleTool steps of `setup` (module documentation of
/// [`crate::kinematics::scale`]); paths in the setup resolve against its folder.
pub fn run(setup: &Path, opts: &ScaleConfig) -> Result<ScaleReport> {
    let s = ScaleSetup::read(setup)?;
    let model_path = pick(&opts.model, s.model_file.as_ref()).ok_or_else(|| {
        Error::Invalid(format!(
            "{}: no generic model: give --model or GenericModelMaker's <model_file>",
            setup.display()
        ))
    })?;
    let mut model = osim::read_osim(&model_path)?;
    if let Some(ms) = &s.marker_set_file {
        let markers = read_marker_set(ms, &model)?;
        update_marker_set(&mut model, markers);
    }
    let mut written = Vec::new();
    let mut factors = vec![[1.0; 3]; model.bodies.len()];
    let mut measurements = vec![];
    if let Some(sc) = s.scaler.as_ref().filter(|sc| sc.apply) {
        let needs_trial = sc.needs_static_trial();
        let trial = match pick(&opts.static_trial, sc.marker_file.as_ref()) {
            Some(p) if needs_trial => Some(read_static(&p)?),
            None if needs_trial => {
                return Err(Error::Invalid(format!(
                    "{}: measurement scaling needs ModelScaler's <marker_file> (or --static)",
                    setup.display()
                )))
            }
            _ => None,
        };
        let f = compute_scale_factors(&model, sc, trial.as_ref())?;
        factors = f.bodies;
        measurements = f.measurements;
        model = scale_model(&model, &factors, sc.preserve_mass_distribution, s.mass)?;
        if let Some(p) = output(opts, opts.scale_file.as_ref(), sc.output_scale_file.as_ref()) {
            crate::formats::ensure_parent(&p)?;
            write_scale_set(&p, &model, &factors)?;
            written.push(p);
        }
        let placing = s.placer.as_ref().is_some_and(|p| p.apply);
        let out = if placing { None } else { opts.out.as_ref() };
        if let Some(p) = output(opts, out, sc.output_model_file.as_ref()) {
            crate::formats::ensure_parent(&p)?;
            osim::write_osim(&model, &p)?;
            written.push(p);
        }
    }
    let (mut static_rms, mut static_max, mut moved) = (None, None, vec![]);
    if let Some(mp) = s.placer.as_ref().filter(|p| p.apply) {
        let tp = pick(&opts.static_trial, mp.marker_file.as_ref()).ok_or_else(|| {
            Error::Invalid(format!(
                "{}: marker placement needs MarkerPlacer's <marker_file> (or --static)",
                setup.display()
            ))
        })?;
        let trial = read_static(&tp)?;
        // Name the files the placement read (its errors are about their markers and times).
        let pl =
            place_markers(&model, &mp.tasks, &trial, mp.time_range, mp.max_marker_movement).map_err(|e| match e {
                Error::Invalid(m) => Error::Invalid(format!(
                    "marker placement of {} with {} (setup {}): {m}",
                    model_path.display(),
                    tp.display(),
                    setup.display()
                )),
                e => e,
            })?;
        static_rms = Some(pl.errors.rms);
        static_max = Some(pl.errors.max);
        moved = pl.moved;
        model = pl.model;
        if let Some(p) = output(opts, opts.static_motion.as_ref(), mp.output_motion_file.as_ref()) {
            let t = trial
                .times
                .get(super::frame_range(&trial, mp.time_range).0)
                .copied()
                .unwrap_or(0.0);
            crate::formats::ensure_parent(&p)?;
            output::write_coordinates(&p, &model, std::iter::once((t, pl.q.as_slice())))?;
            written.push(p);
        }
        if let Some(p) = output(opts, opts.out.as_ref(), mp.output_model_file.as_ref()) {
            crate::formats::ensure_parent(&p)?;
            osim::write_osim(&model, &p)?;
            written.push(p);
        }
    } else if s.scaler.as_ref().is_none_or(|sc| !sc.apply) {
        if let Some(p) = &opts.out {
            crate::formats::ensure_parent(p)?;
            osim::write_osim(&model, p)?;
            written.push(p.clone());
        }
    }
    Ok(ScaleReport {
        factors: model.bodies.iter().map(|b| b.name.clone()).zip(factors).collect(),
        measurements,
        total_mass: model.bodies.iter().map(|b| b.mass).sum(),
        static_rms,
        static_max,
        moved,
        written,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A measurement without a usable pair is named in the summary (OpenSim
    /// warns likewise) instead of silently leaving its axes at 1.
    #[test]
    fn an_unused_measurement_is_named_in_the_summary() {
        let r = ScaleReport {
            factors: vec![("pelvis".into(), [1.2, 1.0, 1.0])],
            measurements: vec![("PelvisX".into(), None), ("PelvisY".into(), Some(1.0))],
            total_mass: 70.0,
            static_rms: None,
            static_max: None,
            moved: vec![],
            written: vec![],
        };
        let s = r.summary();
        assert!(
            s.contains("measurement 'PelvisX' not used") && !s.contains("'PelvisY' not used"),
            "{s}"
        );
    }
}
