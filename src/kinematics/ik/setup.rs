//! The InverseKinematicsTool setup file, and the `IKTaskSet` it shares with
//! the ScaleTool's MarkerPlacer.

use crate::formats::setup_xml::{child, read_text, set_objects, SetupDoc, N};
use crate::Result;
use std::path::{Path, PathBuf};

/// One `IKMarkerTask`.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerTaskSpec {
    /// Marker name (model and TRC).
    pub name: String,
    /// Whether the task takes part (OpenSim drops tasks with apply=false).
    pub apply: bool,
    /// Weight of the squared distance.
    pub weight: f64,
}

/// Where an `IKCoordinateTask` takes its target value from.
#[derive(Debug, Clone, PartialEq)]
pub enum CoordinateValue {
    /// The coordinate's default value in the model.
    Default,
    /// A fixed value (rad or m, as the model stores it).
    Manual(f64),
    /// The tool's `coordinate_file`, per frame ([`crate::kinematics::ik::CoordinateSeries`]).
    FromFile,
}

/// One `IKCoordinateTask`.
#[derive(Debug, Clone, PartialEq)]
pub struct CoordinateTaskSpec {
    /// Coordinate name.
    pub name: String,
    /// Whether the task takes part.
    pub apply: bool,
    /// Weight of the squared deviation.
    pub weight: f64,
    /// The target.
    pub value: CoordinateValue,
}

/// An `IKTaskSet`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TaskSet {
    /// Marker tasks in file order.
    pub markers: Vec<MarkerTaskSpec>,
    /// Coordinate tasks in file order.
    pub coordinates: Vec<CoordinateTaskSpec>,
}

/// Reads an `<IKTaskSet>` element (both tools use the same layout).
pub(crate) fn parse_task_set(d: &SetupDoc, set: N) -> Result<TaskSet> {
    let mut ts = TaskSet::default();
    for t in set_objects(set) {
        let name = t
            .attribute("name")
            .ok_or_else(|| d.err(t, "task has no name attribute"))?
            .to_string();
        let apply = d.opt_bool(t, "apply")?.unwrap_or(true);
        let weight = d.opt_number(t, "weight")?.unwrap_or(1.0);
        if weight.is_nan() || weight < 0.0 || !weight.is_finite() {
            return Err(d.err(t, format!("weight {weight} must be finite and not negative")));
        }
        match t.tag_name().name() {
            "IKMarkerTask" => ts.markers.push(MarkerTaskSpec { name, apply, weight }),
            "IKCoordinateTask" => {
                let kind = child(t, "value_type").map(|n| d.text(n)).unwrap_or_default();
                let value = match kind.as_str() {
                    "" | "default_value" => CoordinateValue::Default,
                    "manual_value" => CoordinateValue::Manual(d.opt_number(t, "value")?.unwrap_or(0.0)),
                    "from_file" => CoordinateValue::FromFile,
                    other => {
                        return Err(d.err(
                            t,
                            format!("value_type '{other}': expected default_value, manual_value or from_file"),
                        ))
                    }
                };
                ts.coordinates.push(CoordinateTaskSpec {
                    name,
                    apply,
                    weight,
                    value,
                })
            }
            other => return Err(d.err(t, format!("unknown task type <{other}>"))),
        }
    }
    Ok(ts)
}

/// What an InverseKinematicsTool setup file says, paths resolved against
/// the setup file's folder as OpenSim resolves them.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSetup {
    /// The setup file.
    pub path: PathBuf,
    /// Tool name (OpenSim names the marker-error file after it).
    pub name: String,
    /// `model_file`.
    pub model_file: Option<PathBuf>,
    /// `marker_file`.
    pub marker_file: Option<PathBuf>,
    /// `coordinate_file` (for `from_file` coordinate tasks).
    pub coordinate_file: Option<PathBuf>,
    /// `time_range` (None: the whole trial).
    pub time_range: Option<[f64; 2]>,
    /// `accuracy` (OpenSim's convergence setting; odah always converges
    /// at least this tightly).
    pub accuracy: f64,
    /// `constraint_weight`, as read. Constraints (couplers, locks) are hard
    /// whatever it says, as in OpenSim 4.6's InverseKinematicsTool: the tool
    /// hands its solver Infinity in place of the setup's weight (the
    /// `shared_ptr` constructor of InverseKinematicsSolver), so OpenSim's
    /// own example setups with a weight of 20 solve with exact constraints.
    pub constraint_weight: f64,
    /// `IKTaskSet`.
    pub tasks: TaskSet,
    /// `output_motion_file`.
    pub output_motion_file: Option<PathBuf>,
    /// `results_directory`.
    pub results_directory: PathBuf,
    /// `report_errors`.
    pub report_errors: bool,
    /// `report_marker_locations`.
    pub report_marker_locations: bool,
}

impl IkSetup {
    /// Reads a setup file.
    pub fn read(path: &Path) -> Result<IkSetup> {
        let text = read_text(path)?;
        IkSetup::parse(&text, path)
    }

    /// Parses setup text; `path` names the file in errors and anchors relative paths.
    pub fn parse(text: &str, path: &Path) -> Result<IkSetup> {
        let d = SetupDoc::parse(text, path)?;
        let t = d.tool("InverseKinematicsTool")?;
        let tasks = match child(t, "IKTaskSet") {
            Some(s) => parse_task_set(&d, s)?,
            None => return Err(d.err(t, "no <IKTaskSet>: IK needs marker tasks")),
        };
        let accuracy = d.opt_number(t, "accuracy")?.unwrap_or(1e-5);
        if accuracy.is_nan() || accuracy <= 0.0 {
            let n = child(t, "accuracy").unwrap_or(t);
            return Err(d.err(n, format!("accuracy {accuracy} must be positive")));
        }
        let constraint_weight = d.opt_number(t, "constraint_weight")?.unwrap_or(f64::INFINITY);
        if constraint_weight.is_nan() || constraint_weight < 0.0 {
            let n = child(t, "constraint_weight").unwrap_or(t);
            return Err(d.err(
                n,
                format!("constraint_weight {constraint_weight}: expected a weight ≥ 0 or Inf"),
            ));
        }
        let results_directory = d.opt_file(t, "results_directory").unwrap_or_else(|| d.dir());
        Ok(IkSetup {
            path: path.to_path_buf(),
            name: t.attribute("name").unwrap_or("ik").to_string(),
            model_file: d.opt_file(t, "model_file"),
            marker_file: d.opt_file(t, "marker_file"),
            coordinate_file: d.opt_file(t, "coordinate_file"),
            time_range: d.time_range(t)?,
            accuracy,
            constraint_weight,
            tasks,
            output_motion_file: d.opt_file(t, "output_motion_file"),
            results_directory,
            report_errors: d.opt_bool(t, "report_errors")?.unwrap_or(true),
            report_marker_locations: d.opt_bool(t, "report_marker_locations")?.unwrap_or(false),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_tasks_and_resolves_paths() {
        let x = r#"<OpenSimDocument Version="30000"><InverseKinematicsTool name="w">
            <model_file>../m.osim</model_file><marker_file>t.trc</marker_file>
            <accuracy>1e-6</accuracy><constraint_weight>Inf</constraint_weight>
            <time_range> 0 1.5</time_range>
            <IKTaskSet><objects>
              <IKMarkerTask name="A"><apply>true</apply><weight>5</weight></IKMarkerTask>
              <IKMarkerTask name="B"><apply>false</apply><weight>1</weight></IKMarkerTask>
              <IKCoordinateTask name="c"><weight>2</weight><value_type>manual_value</value_type><value>0.5</value></IKCoordinateTask>
            </objects></IKTaskSet>
            <output_motion_file>out/x.mot</output_motion_file></InverseKinematicsTool></OpenSimDocument>"#;
        let s = IkSetup::parse(x, Path::new("/a/b/setup.xml")).unwrap();
        assert_eq!(s.model_file.as_deref(), Some(Path::new("/a/b/../m.osim")));
        assert_eq!(s.time_range, Some([0.0, 1.5]));
        assert_eq!(s.tasks.markers.len(), 2);
        assert!(!s.tasks.markers[1].apply);
        assert_eq!(s.tasks.coordinates[0].value, CoordinateValue::Manual(0.5));
        assert_eq!(s.accuracy, 1e-6);
    }

    /// OpenSim's example setups (Gait2392's walking IK) give a finite weight;
    /// OpenSim 4.6's tool runs them with exact constraints, and so does odah.
    #[test]
    fn a_finite_constraint_weight_is_read_and_a_meaningless_one_refused() {
        let x = |w: &str| {
            format!(
                "<OpenSimDocument><InverseKinematicsTool><constraint_weight>{w}</constraint_weight>\
                 <IKTaskSet><objects><IKMarkerTask name=\"A\"><weight>1</weight></IKMarkerTask>\
                 </objects></IKTaskSet></InverseKinematicsTool></OpenSimDocument>"
            )
        };
        let s = IkSetup::parse(&x("20"), Path::new("s.xml")).unwrap();
        assert_eq!(s.constraint_weight, 20.0);
        assert_eq!(
            IkSetup::parse(&x("Inf"), Path::new("s.xml")).unwrap().constraint_weight,
            f64::INFINITY
        );
        for bad in ["-1", "NaN"] {
            let e = IkSetup::parse(&x(bad), Path::new("s.xml")).unwrap_err().to_string();
            assert!(e.contains("constraint_weight") && e.contains("s.xml"), "{e}");
        }
    }

    #[test]
    fn errors_name_file_line_and_element() {
        let x = "<OpenSimDocument>\n<InverseKinematicsTool>\n<IKTaskSet><objects>\n<IKMarkerTask name=\"A\"><weight>heavy</weight></IKMarkerTask>\n</objects></IKTaskSet></InverseKinematicsTool></OpenSimDocument>";
        let e = IkSetup::parse(x, Path::new("s.xml")).unwrap_err().to_string();
        assert!(
            e.contains("s.xml") && e.contains("line 4") && e.contains("weight"),
            "{e}"
        );
        let e = IkSetup::parse("<ScaleTool/>", Path::new("s.xml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("InverseKinematicsTool"), "{e}");
        let e = IkSetup::parse("<a", Path::new("s.xml")).unwrap_err().to_string();
        assert!(e.contains("XML"), "{e}");
    }
}
