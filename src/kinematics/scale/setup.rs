//! The ScaleTool setup file: GenericModelMaker, ModelScaler, MarkerPlacer.

use crate::formats::setup_xml::{child, read_text, set_objects, SetupDoc};
use crate::kinematics::ik::setup::{parse_task_set, TaskSet};
use crate::Result;
use std::path::{Path, PathBuf};

/// A `Measurement`: marker pairs whose experimental/model distance ratio,
/// averaged over the pairs, scales the listed bodies along the listed axes.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// Name (for reports).
    pub name: String,
    /// apply=false measurements are skipped.
    pub apply: bool,
    /// Marker pairs.
    pub pairs: Vec<(String, String)>,
    /// (body, axes 0..3) scaled by the measurement.
    pub bodies: Vec<(String, Vec<usize>)>,
}

/// A manual `Scale`.
#[derive(Debug, Clone, PartialEq)]
pub struct ManualScale {
    /// Body (`segment`).
    pub segment: String,
    /// x, y, z factors.
    pub scales: [f64; 3],
    /// apply=false entries are skipped.
    pub apply: bool,
}

/// The ModelScaler section.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelScalerSpec {
    /// `apply`.
    pub apply: bool,
    /// `scaling_order`: `manualScale` and/or `measurements`, in order.
    pub order: Vec<String>,
    /// `MeasurementSet`.
    pub measurements: Vec<Measurement>,
    /// `ScaleSet` (manual factors).
    pub manual: Vec<ManualScale>,
    /// `marker_file` (static trial for measurements).
    pub marker_file: Option<PathBuf>,
    /// `time_range`.
    pub time_range: Option<[f64; 2]>,
    /// `preserve_mass_distribution`.
    pub preserve_mass_distribution: bool,
    /// `output_model_file`.
    pub output_model_file: Option<PathBuf>,
    /// `output_scale_file`.
    pub output_scale_file: Option<PathBuf>,
}

impl ModelScalerSpec {
    /// Whether scaling reads the static trial: "measurements" in the order
    /// and at least one measurement applied, as OpenSim's ModelScaler
    /// decides (Pose2Sim's setups keep "measurements" with every
    /// measurement off and no marker file).
    pub fn needs_static_trial(&self) -> bool {
        self.order.iter().any(|o| o == "measurements") && self.measurements.iter().any(|m| m.apply)
    }
}

/// The MarkerPlacer section.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerPlacerSpec {
    /// `apply`.
    pub apply: bool,
    /// Task set of the static-pose IK.
    pub tasks: TaskSet,
    /// `marker_file` (static trial).
    pub marker_file: Option<PathBuf>,
    /// `time_range` over which the static markers are averaged.
    pub time_range: Option<[f64; 2]>,
    /// `output_motion_file` (the static pose).
    pub output_motion_file: Option<PathBuf>,
    /// `output_model_file` (the final scaled model).
    pub output_model_file: Option<PathBuf>,
    /// `max_marker_movement` (< 0: unchecked).
    pub max_marker_movement: f64,
}

/// A whole ScaleTool setup, paths resolved against the setup file's folder.
#[derive(Debug, Clone, PartialEq)]
pub struct ScaleSetup {
    /// The setup file.
    pub path: PathBuf,
    /// Tool name.
    pub name: String,
    /// Subject mass (kg; ≤ 0: masses are not rescaled to a total).
    pub mass: f64,
    /// GenericModelMaker `model_file`.
    pub model_file: Option<PathBuf>,
    /// GenericModelMaker `marker_set_file`.
    pub marker_set_file: Option<PathBuf>,
    /// ModelScaler.
    pub scaler: Option<ModelScalerSpec>,
    /// MarkerPlacer.
    pub placer: Option<MarkerPlacerSpec>,
}

impl ScaleSetup {
    /// Reads a setup file.
    pub fn read(path: &Path) -> Result<ScaleSetup> {
        let text = read_text(path)?;
        ScaleSetup::parse(&text, path)
    }

    /// Parses setup text; `path` names the file in errors and anchors relative paths.
    pub fn parse(text: &str, path: &Path) -> Result<ScaleSetup> {
        let d = SetupDoc::parse(text, path)?;
        let t = d.tool("ScaleTool")?;
        let gmm = child(t, "GenericModelMaker");
        let scaler = match child(t, "ModelScaler") {
            None => None,
            Some(ms) => {
                let order = child(ms, "scaling_order")
                    .map(|n| d.text(n))
                    .unwrap_or_default()
                    .split_whitespace()
                    .map(str::to_string)
                    .collect::<Vec<_>>();
                for o in &order {
                    if o != "manualScale" && o != "measurements" {
                        let n = child(ms, "scaling_order").unwrap_or(ms);
                        return Err(d.err(n, format!("'{o}': expected manualScale or measurements")));
                    }
                }
                let mut measurements = Vec::new();
                if let Some(set) = child(ms, "MeasurementSet") {
                    for m in set_objects(set) {
                        let name = m.attribute("name").unwrap_or("").to_string();
                        let mut pairs = Vec::new();
                        if let Some(ps) = child(m, "MarkerPairSet") {
                            for p in set_objects(ps) {
                                let mk = child(p, "markers").ok_or_else(|| d.err(p, "MarkerPair has no <markers>"))?;
                                let names: Vec<String> = d.text(mk).split_whitespace().map(str::to_string).collect();
                                if names.len() != 2 {
                                    return Err(d.err(mk, format!("expected two marker names, found {}", names.len())));
                                }
                                pairs.push((names[0].clone(), names[1].clone()));
                            }
                        }
                        let mut bodies = Vec::new();
                        if let Some(bs) = child(m, "BodyScaleSet") {
                            for b in set_objects(bs) {
                                let body = b.attribute("name").ok_or_else(|| d.err(b, "BodyScale has no name"))?;
                                let an = child(b, "axes").ok_or_else(|| d.err(b, "BodyScale has no <axes>"))?;
                                let mut axes = Vec::new();
                                for a in d.text(an).split_whitespace() {
                                    axes.push(match a.to_ascii_uppercase().as_str() {
                                        "X" => 0,
                                        "Y" => 1,
                                        "Z" => 2,
                                        _ => return Err(d.err(an, format!("axis '{a}': expected X, Y or Z"))),
                                    });
                                }
                                bodies.push((body.to_string(), axes));
                            }
                        }
                        measurements.push(Measurement {
                            name,
                            apply: d.opt_bool(m, "apply")?.unwrap_or(true),
                            pairs,
                            bodies,
                        });
                    }
                }
                let mut manual = Vec::new();
                if let Some(set) = child(ms, "ScaleSet") {
                    for s in set_objects(set) {
                        let sc = child(s, "scales").ok_or_else(|| d.err(s, "Scale has no <scales>"))?;
                        let v = d.numbers(sc)?;
                        if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
                            return Err(d.err(sc, "expected three finite scale factors"));
                        }
                        let seg = child(s, "segment").ok_or_else(|| d.err(s, "Scale has no <segment>"))?;
                        manual.push(ManualScale {
                            segment: d.text(seg),
                            scales: [v[0], v[1], v[2]],
                            apply: d.opt_bool(s, "apply")?.unwrap_or(true),
                        });
                    }
                }
                Some(ModelScalerSpec {
                    apply: d.opt_bool(ms, "apply")?.unwrap_or(true),
                    order,
                    measurements,
                    manual,
                    marker_file: d.opt_file(ms, "marker_file"),
                    time_range: d.time_range(ms)?,
                    preserve_mass_distribution: d.opt_bool(ms, "preserve_mass_distribution")?.unwrap_or(false),
                    output_model_file: d.opt_file(ms, "output_model_file"),
                    output_scale_file: d.opt_file(ms, "output_scale_file"),
                })
            }
        };
        let placer = match child(t, "MarkerPlacer") {
            None => None,
            Some(mp) => Some(MarkerPlacerSpec {
                apply: d.opt_bool(mp, "apply")?.unwrap_or(true),
                tasks: match child(mp, "IKTaskSet") {
                    Some(s) => parse_task_set(&d, s)?,
                    None => TaskSet::default(),
                },
                marker_file: d.opt_file(mp, "marker_file"),
                time_range: d.time_range(mp)?,
                output_motion_file: d.opt_file(mp, "output_motion_file"),
                output_model_file: d.opt_file(mp, "output_model_file"),
                max_marker_movement: d.opt_number(mp, "max_marker_movement")?.unwrap_or(-1.0),
            }),
        };
        Ok(ScaleSetup {
            path: path.to_path_buf(),
            name: t.attribute("name").unwrap_or("scale").to_string(),
            mass: d.opt_number(t, "mass")?.unwrap_or(-1.0),
            model_file: gmm.and_then(|g| d.opt_file(g, "model_file")),
            marker_set_file: gmm.and_then(|g| d.opt_file(g, "marker_set_file")),
            scaler,
            placer,
        })
    }
}
