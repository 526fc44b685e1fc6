//! OpenSim `.osim` model files (XML), 4.x layout and the older 3.x layout.
//!
//! The reader keeps what kinematics needs (bodies, joints, coordinates,
//! couplers, markers) and skips what cannot move a marker (forces, muscles,
//! controllers, geometry, wrap objects, probes, contact geometry), counting the
//! skipped kinds so `odah model info` can list them. Anything that *would*
//! change kinematics but is not understood (an unknown joint, function or
//! constraint type, a reversed joint, a multi-coordinate transform axis) is an
//! error naming the element, its XML path and line — never a silent guess.
//!
//! The writer produces the 4.x layout (`Version="40000"`), one
//! `PhysicalOffsetFrame` per non-trivial joint frame, with numbers in
//! shortest round-trip form so read → write → read is exact. It writes the
//! kinematic model only (bodies with mass properties, joints, coordinates,
//! couplers, markers): forces, muscles, geometry and wrap objects are not
//! carried over. OpenSim 4.6 loads its output and computes identical FK
//! (`tools/opensim_fk_reference.py --check-written`).

use crate::skeleton::functions::{Function, GcvSpline, Spline};
use crate::skeleton::model::*;
use crate::{Error, Result};
use roxmltree::Document;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// Reads an .osim file.
pub fn read_osim(path: &Path) -> Result<Model> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_osim(&text, path)
}

/// Parses .osim text; `path` is only used in messages.
pub fn parse_osim(text: &str, path: &Path) -> Result<Model> {
    let doc = Document::parse_with_options(
        text,
        roxmltree::ParsingOptions {
            allow_dtd: false,
            nodes_limit: 20_000_000,
            ..Default::default()
        },
    )
    .map_err(|e| Error::format(path, format!("not well-formed XML: {e}")))?;
    let r = Reader {
        doc: &doc,
        path,
        skipped: BTreeMap::new(),
    };
    r.read()
}

struct Reader<'a, 'i> {
    doc: &'a Document<'i>,
    path: &'a Path,
    skipped: BTreeMap<String, usize>,
}

// The node helpers are shared with the setup-file readers.
use crate::formats::setup_xml::{child, children, set_objects, xml_path, N};

impl<'a, 'i> Reader<'a, 'i> {
    fn err(&self, n: N, msg: impl std::fmt::Display) -> Error {
        let pos = self.doc.text_pos_at(n.range().start);
        Error::format(self.path, format!("line {}: {}: {msg}", pos.row, xml_path(n)))
    }

    fn skip(&mut self, kind: &str) {
        *self.skipped.entry(kind.to_string()).or_default() += 1;
    }

    fn text(&self, n: N) -> String {
        n.text().unwrap_or("").trim().to_string()
    }

    fn numbers(&self, n: N) -> Result<Vec<f64>> {
        let t = n.text().unwrap_or("");
        t.split(|c: char| c.is_whitespace() || c == ',')
            .filter(|s| !s.is_empty())
            .map(|s| parse_f64(s).ok_or_else(|| self.err(n, format!("expected numbers, found '{}'", s))))
            .collect()
    }

    fn number(&self, n: N) -> Result<f64> {
        let v = self.numbers(n)?;
        if v.len() != 1 {
            return Err(self.err(n, format!("expected one number, found {}", v.len())));
        }
        Ok(v[0])
    }

    fn vecn<const K: usize>(&self, n: N) -> Result<[f64; K]> {
        let v = self.numbers(n)?;
        v.as_slice()
            .try_into()
            .map_err(|_| self.err(n, format!("expected {K} numbers, found {}", v.len())))
    }

    fn opt_num(&self, n: N, tag: &str, default: f64) -> Result<f64> {
        child(n, tag).map_or(Ok(default), |c| self.number(c))
    }

    /// Vectors are geometry (locations, orientations, axes, inertias): a NaN
    /// or infinity there would reach every marker and joint downstream.
    fn opt_vec<const K: usize>(&self, n: N, tag: &str, default: [f64; K]) -> Result<[f64; K]> {
        let Some(c) = child(n, tag) else { return Ok(default) };
        let v = self.vecn(c)?;
        if v.iter().any(|x| !x.is_finite()) {
            return Err(self.err(c, format!("expected {K} finite numbers, found {v:?}")));
        }
        Ok(v)
    }

    fn opt_bool(&self, n: N, tag: &str, default: bool) -> Result<bool> {
        match child(n, tag) {
            None => Ok(default),
            Some(c) => match self.text(c).to_ascii_lowercase().as_str() {
                "true" | "1" => Ok(true),
                "false" | "0" => Ok(false),
                other => Err(self.err(c, format!("expected true or false, found '{other}'"))),
            },
        }
    }

    fn name(&self, n: N) -> Result<String> {
        match n.attribute("name") {
            Some(s) if !s.is_empty() => Ok(s.to_string()),
            _ => Err(self.err(n, "element has no name attribute")),
        }
    }

    fn read(mut self) -> Result<Model> {
        let root = self.doc.root_element();
        if root.tag_name().name() != "OpenSimDocument" {
            return Err(self.err(
                root,
                format!(
                    "root element is <{}>; expected <OpenSimDocument>",
                    root.tag_name().name()
                ),
            ));
        }
        let version: u32 = match root.attribute("Version") {
            Some(v) => v
                .trim()
                .parse()
                .map_err(|_| self.err(root, format!("Version '{v}' is not an integer")))?,
            None => return Err(self.err(root, "missing Version attribute")),
        };
        let model = child(root, "Model").ok_or_else(|| self.err(root, "no <Model> element"))?;
        let name = model.attribute("name").unwrap_or("").to_string();
        let gravity = self.opt_vec(model, "gravity", [0.0, -9.80665, 0.0])?;
        let mut m = if version >= 40000 {
            self.read_v4(model)?
        } else {
            self.read_v3(model)?
        };
        m.name = name;
        m.document_version = version;
        m.gravity = gravity;
        m.skipped = self
            .skipped
            .into_iter()
            .map(|(kind, count)| Skipped { kind, count })
            .collect();
        Ok(m)
    }

    fn read_body(&self, b: N) -> Result<Body> {
        Ok(Body {
            name: self.name(b)?,
            mass: {
                let m = self.opt_num(b, "mass", 0.0)?;
                if !(m.is_finite() && m >= 0.0) {
                    let at = child(b, "mass").unwrap_or(b);
                    return Err(self.err(at, format!("mass {m}: expected a finite number of kg, 0 or more")));
                }
                m
            },
            mass_center: self.opt_vec(b, "mass_center", [0.0; 3])?,
            inertia: self.opt_vec(b, "inertia", [0.0; 6])?,
        })
    }

    fn skip_model_children(&mut self, model: N, handled: &[&str]) {
        for c in children(model) {
            let tag = c.tag_name().name();
            if handled.contains(&tag) {
                continue;
            }
            if tag.ends_with("Set") {
                for o in set_objects(c) {
                    self.skip(o.tag_name().name());
                }
            } else if !matches!(
                tag,
                "defaults"
                    | "credits"
                    | "publications"
                    | "length_units"
                    | "force_units"
                    | "assembly_accuracy"
                    | "gravity"
                    | "ground"
                    | "Ground"
                    | "validationLog"
                    | "use_visualizer"
                    | "ModelVisualPreferences"
                    | "FrameGeometry"
                    | "attached_geometry"
            ) {
                self.skip(tag);
            }
        }
    }

    // ---------------------------------------------------------------- 4.x

    fn read_v4(&mut self, model: N) -> Result<Model> {
        let ground_name = child(model, "Ground")
            .and_then(|g| g.attribute("name"))
            .unwrap_or("ground")
            .to_string();
        let mut bodies = vec![Body {
            name: ground_name.clone(),
            mass: 0.0,
            mass_center: [0.0; 3],
            inertia: [0.0; 6],
        }];
        // Frame table: absolute component path -> (body, offset frame).
        let mut frames: BTreeMap<String, FixedFrame> = BTreeMap::new();
        frames.insert(format!("/{ground_name}"), body_frame(0));
        if let Some(bs) = child(model, "BodySet") {
            for b in set_objects(bs) {
                if b.tag_name().name() != "Body" {
                    return Err(self.err(
                        b,
                        format!("unsupported body type <{}>; expected <Body>", b.tag_name().name()),
                    ));
                }
                let body = self.read_body(b)?;
                let bi = bodies.len();
                if frames
                    .insert(format!("/bodyset/{}", body.name), body_frame(bi))
                    .is_some()
                {
                    return Err(self.err(b, format!("duplicate body name '{}'", body.name)));
                }
                bodies.push(body);
                for wrap in child(b, "WrapObjectSet").map(set_objects).unwrap_or_default() {
                    self.skip(wrap.tag_name().name());
                }
                if let Some(comps) = child(b, "components") {
                    let base = format!("/bodyset/{}", bodies[bi].name);
                    self.collect_component_frames(comps, &base, &mut frames)?;
                }
            }
        }
        if let Some(comps) = child(model, "components") {
            self.collect_component_frames(comps, "", &mut frames)?;
        }
        // Joint-owned offset frames first, so sockets can refer to them.
        let jointset: Vec<N> = child(model, "JointSet").map(set_objects).unwrap_or_default();
        for j in &jointset {
            let jname = self.name(*j)?;
            if let Some(fr) = child(*j, "frames") {
                for f in children(fr) {
                    self.add_offset_frame(f, &format!("/jointset/{jname}"), &mut frames)?;
                }
            }
        }
        let mut joints = Vec::new();
        let mut coords = Vec::new();
        for j in &jointset {
            self.read_joint_v4(*j, &frames, &mut joints, &mut coords)?;
        }
        let mut m = self.with_constraints(model, bodies, joints, coords)?;
        if let Some(ms) = child(model, "MarkerSet") {
            for mk in set_objects(ms) {
                if mk.tag_name().name() != "Marker" {
                    return Err(self.err(mk, "expected <Marker>"));
                }
                let name = self.name(mk)?;
                let sock = child(mk, "socket_parent_frame")
                    .map(|s| self.text(s))
                    .ok_or_else(|| self.err(mk, "marker has no <socket_parent_frame>"))?;
                let frame = self.resolve(mk, &format!("/markerset/{name}"), &sock, &frames)?;
                m.markers.push(Marker {
                    name,
                    frame,
                    location: self.opt_vec(mk, "location", [0.0; 3])?,
                    fixed: self.opt_bool(mk, "fixed", false)?,
                });
            }
        }
        self.skip_model_children(
            model,
            &["BodySet", "JointSet", "ConstraintSet", "MarkerSet", "components"],
        );
        Ok(m)
    }

    fn collect_component_frames(
        &mut self,
        comps: N,
        base: &str,
        frames: &mut BTreeMap<String, FixedFrame>,
    ) -> Result<()> {
        for c in children(comps) {
            let tag = c.tag_name().name();
            if tag == "PhysicalOffsetFrame" {
                self.add_offset_frame(c, base, frames)?;
            } else if tag.ends_with("Joint") || tag.ends_with("Constraint") || tag == "Body" {
                // A joint, body or constraint outside its Set still moves things.
                return Err(self.err(
                    c,
                    format!("<{tag}> inside <components> is not supported (it affects kinematics); move it to its Set"),
                ));
            } else {
                self.skip(tag);
            }
        }
        Ok(())
    }

    fn add_offset_frame(&mut self, f: N, owner: &str, frames: &mut BTreeMap<String, FixedFrame>) -> Result<()> {
        if f.tag_name().name() != "PhysicalOffsetFrame" {
            return Err(self.err(
                f,
                format!(
                    "unsupported frame type <{}>; expected <PhysicalOffsetFrame>",
                    f.tag_name().name()
                ),
            ));
        }
        let name = self.name(f)?;
        let my_path = format!("{owner}/{name}");
        let sock = child(f, "socket_parent")
            .map(|s| self.text(s))
            .ok_or_else(|| self.err(f, "offset frame has no <socket_parent>"))?;
        let parent = self.resolve(f, &my_path, &sock, frames)?;
        if parent.offset_name.is_some() {
            return Err(self.err(
                f,
                "offset frame attached to another offset frame is not supported; attach it to a body",
            ));
        }
        frames.insert(
            my_path,
            FixedFrame {
                offset_name: Some(name),
                body: parent.body,
                translation: self.opt_vec(f, "translation", [0.0; 3])?,
                orientation: self.opt_vec(f, "orientation", [0.0; 3])?,
            },
        );
        Ok(())
    }

    /// Resolves a socket path relative to the owning component's path.
    fn resolve(
        &self,
        at: N,
        owner_path: &str,
        socket: &str,
        frames: &BTreeMap<String, FixedFrame>,
    ) -> Result<FixedFrame> {
        let abs = normalize_path(owner_path, socket);
        if let Some(f) = abs.as_ref().and_then(|p| frames.get(p)) {
            return Ok(f.clone());
        }
        // OpenSim also accepts a bare name found next to the owner.
        Err(self.err(
            at,
            format!("socket path '{socket}' does not name a body, ground or offset frame of this model"),
        ))
    }

    fn read_coordinate(&self, c: N, joint: usize) -> Result<Coordinate> {
        if c.tag_name().name() != "Coordinate" {
            return Err(self.err(c, "expected <Coordinate>"));
        }
        let mt = match child(c, "motion_type").map(|m| self.text(m).to_ascii_lowercase()) {
            Some(s) if s == "rotational" => Some(MotionType::Rotational),
            Some(s) if s == "translational" => Some(MotionType::Translational),
            Some(s) if s == "coupled" => Some(MotionType::Coupled),
            Some(s) => {
                return Err(self.err(
                    c,
                    format!("motion_type '{s}'; expected rotational, translational or coupled"),
                ))
            }
            None => None,
        };
        Ok(Coordinate {
            name: self.name(c)?,
            joint,
            motion_type: mt.unwrap_or(MotionType::Rotational),
            default_value: self.opt_num(c, "default_value", 0.0)?,
            default_speed: self.opt_num(c, "default_speed_value", 0.0)?,
            range: self.opt_vec(c, "range", [-1e8, 1e8])?,
            clamped: self.opt_bool(c, "clamped", false)?,
            locked: self.opt_bool(c, "locked", false)?,
        })
    }

    fn joint_kind(&self, j: N, coord_names: &[String]) -> Result<JointKind> {
        Ok(match j.tag_name().name() {
            "CustomJoint" => {
                let st = child(j, "SpatialTransform")
                    .ok_or_else(|| self.err(j, "CustomJoint has no <SpatialTransform>"))?;
                JointKind::Custom(Box::new(self.spatial_transform(st, coord_names)?))
            }
            "PinJoint" => JointKind::Pin,
            "SliderJoint" => JointKind::Slider,
            "UniversalJoint" => JointKind::Universal,
            "BallJoint" => JointKind::Ball,
            "GimbalJoint" => JointKind::Gimbal,
            "FreeJoint" => JointKind::Free,
            "WeldJoint" => JointKind::Weld,
            other => {
                return Err(self.err(
                    j,
                    format!(
                        "unsupported joint type <{other}>; odah supports CustomJoint, PinJoint, SliderJoint, UniversalJoint, BallJoint, GimbalJoint, FreeJoint, WeldJoint"
                    ),
                ))
            }
        })
    }

    fn spatial_transform(&self, st: N, coord_names: &[String]) -> Result<[TransformAxis; 6]> {
        const NAMES: [&str; 6] = [
            "rotation1",
            "rotation2",
            "rotation3",
            "translation1",
            "translation2",
            "translation3",
        ];
        let defaults = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let mut axes: Vec<TransformAxis> = Vec::with_capacity(6);
        for (i, nm) in NAMES.iter().enumerate() {
            let node = children(st).find(|c| c.tag_name().name() == "TransformAxis" && c.attribute("name") == Some(nm));
            let ax = match node {
                None => TransformAxis {
                    coordinates: vec![],
                    axis: defaults[i % 3],
                    function: Function::Constant(0.0),
                },
                Some(n) => {
                    let coordinates: Vec<String> = child(n, "coordinates")
                        .map(|c| self.text(c).split_whitespace().map(str::to_string).collect())
                        .unwrap_or_default();
                    if coordinates.len() > 1 {
                        return Err(self.err(
                            n,
                            format!(
                                "transform axis driven by {} coordinates; only one is supported",
                                coordinates.len()
                            ),
                        ));
                    }
                    for c in &coordinates {
                        if !coord_names.contains(c) {
                            return Err(self.err(n, format!("coordinate '{c}' is not one of the joint's coordinates")));
                        }
                    }
                    let axis = self.opt_vec(n, "axis", defaults[i % 3])?;
                    let fnode = children(n).find(|c| !matches!(c.tag_name().name(), "coordinates" | "axis"));
                    let function = match fnode {
                        Some(f) => self.function(f)?,
                        None if coordinates.len() == 1 => Function::Linear {
                            slope: 1.0,
                            intercept: 0.0,
                        },
                        None => Function::Constant(0.0),
                    };
                    if coordinates.is_empty() && !function.is_constant() {
                        return Err(self.err(
                            n,
                            format!(
                                "{} on an axis without coordinate; only constant functions can be evaluated without one",
                                function.type_name()
                            ),
                        ));
                    }
                    TransformAxis {
                        coordinates,
                        axis,
                        function,
                    }
                }
            };
            axes.push(ax);
        }
        for start in [0usize, 3] {
            for (a, b) in [(0, 1), (0, 2), (1, 2)] {
                let (u, v) = (axes[start + a].axis, axes[start + b].axis);
                let c = [
                    u[1] * v[2] - u[2] * v[1],
                    u[2] * v[0] - u[0] * v[2],
                    u[0] * v[1] - u[1] * v[0],
                ];
                if (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt() < 1e-5 {
                    return Err(self.err(
                        st,
                        format!(
                            "axes {} and {} are collinear (OpenSim refuses to load such a CustomJoint)",
                            NAMES[start + a],
                            NAMES[start + b]
                        ),
                    ));
                }
            }
        }
        let arr: [TransformAxis; 6] = axes
            .try_into()
            .map_err(|_| self.err(st, "expected six transform axes"))?;
        Ok(arr)
    }

    fn function(&self, f: N) -> Result<Function> {
        self.function_at(f, 0)
    }

    /// `depth` bounds the nesting of MultiplierFunction / `<function>`
    /// wrappers so a hostile file cannot overflow the stack.
    fn function_at(&self, f: N, depth: usize) -> Result<Function> {
        if depth > 16 {
            return Err(self.err(f, "functions nested more than 16 deep"));
        }
        let tag = f.tag_name().name();
        let xy = || -> Result<(Vec<f64>, Vec<f64>)> {
            let x = child(f, "x").map_or(Ok(vec![]), |n| self.numbers(n))?;
            let y = child(f, "y").map_or(Ok(vec![]), |n| self.numbers(n))?;
            Ok((x, y))
        };
        let wrap = |r: std::result::Result<Function, String>| r.map_err(|e| self.err(f, e));
        match tag {
            // 3.x wraps the function of a TransformAxis in <function>.
            "function" => {
                let inner = children(f)
                    .next()
                    .ok_or_else(|| self.err(f, "empty <function>"))?;
                self.function_at(inner, depth + 1)
            }
            "Constant" => Ok(Function::Constant(self.opt_num(f, "value", 0.0)?)),
            "LinearFunction" => {
                let c = child(f, "coefficients").map_or(Ok(vec![1.0, 0.0]), |n| self.numbers(n))?;
                if c.len() != 2 {
                    return Err(self.err(f, format!("expected 2 coefficients, found {}", c.len())));
                }
                Ok(Function::Linear {
                    slope: c[0],
                    intercept: c[1],
                })
            }
            // OpenSim 4.6 registers NaturalCubicSpline as an alias of SimmSpline.
            "SimmSpline" | "NaturalCubicSpline" => {
                let (x, y) = xy()?;
                wrap(Spline::simm(x, y).map(Function::SimmSpline))
            }
            "PiecewiseLinearFunction" => {
                let (x, y) = xy()?;
                wrap(Spline::linear(x, y).map(Function::PiecewiseLinear))
            }
            "PiecewiseConstantFunction" => {
                let (x, y) = xy()?;
                if x.len() != y.len() || x.is_empty() || x.windows(2).any(|w| w[1] <= w[0]) {
                    return Err(self.err(
                        f,
                        "expected as many x as y values (at least one), x strictly increasing",
                    ));
                }
                Ok(Function::PiecewiseConstant { x, y })
            }
            "GCVSpline" => {
                let (x, y) = xy()?;
                let half = child(f, "half_order").map_or(Ok(3.0), |n| self.number(n))?;
                let ev = self.opt_num(f, "error_variance", 0.0)?;
                if ev != 0.0 {
                    return Err(self.err(
                        f,
                        format!("GCVSpline with error_variance {ev} (a smoothing fit) is not supported; only 0 (interpolation)"),
                    ));
                }
                if half.fract() != 0.0 || !(1.0..=4.0).contains(&half) {
                    return Err(self.err(f, format!("half_order {half}; expected 1..4")));
                }
                let degree = 2 * half as usize - 1;
                wrap(GcvSpline::new(degree, x, y).map(Function::GcvSpline))
            }
            "MultiplierFunction" => {
                let scale = self.opt_num(f, "scale", 1.0)?;
                let holder = child(f, "function")
                    .ok_or_else(|| self.err(f, "MultiplierFunction has no <function>"))?;
                let inner = children(holder)
                    .next()
                    .ok_or_else(|| self.err(holder, "empty <function>"))?;
                Ok(Function::Multiplier {
                    scale,
                    inner: Box::new(self.function_at(inner, depth + 1)?),
                })
            }
            "PolynomialFunction" => {
                let c = child(f, "coefficients").map_or(Ok(vec![]), |n| self.numbers(n))?;
                if c.is_empty() {
                    return Err(self.err(f, "PolynomialFunction without coefficients"));
                }
                Ok(Function::Polynomial(c))
            }
            other => Err(self.err(
                f,
                format!("unsupported function type <{other}>; odah supports Constant, LinearFunction, SimmSpline, NaturalCubicSpline, GCVSpline, PiecewiseLinearFunction, PiecewiseConstantFunction, MultiplierFunction, PolynomialFunction"),
            )),
        }
    }

    /// Validates the joint's coordinates, derives their motion types and
    /// appends both. `joint.coordinates` is filled here.
    fn finish_joint(
        &self,
        j: N,
        mut joint: Joint,
        mut new_coords: Vec<Coordinate>,
        model: (&mut Vec<Joint>, &mut Vec<Coordinate>),
        explicit_motion: bool,
    ) -> Result<()> {
        let (joints, coords) = model;
        let kind = &joint.kind;
        if let Some(n) = kind.fixed_coordinate_count() {
            if new_coords.len() != n {
                return Err(self.err(
                    j,
                    format!("{} needs {n} coordinates, found {}", kind.type_name(), new_coords.len()),
                ));
            }
        }
        for (i, c) in new_coords.iter_mut().enumerate() {
            if explicit_motion {
                continue;
            }
            c.motion_type = match kind {
                JointKind::Slider => MotionType::Translational,
                JointKind::Free if i >= 3 => MotionType::Translational,
                JointKind::Custom(axes) => {
                    // OpenSim 4.6, as observed: the first axis naming the
                    // coordinate decides; a LinearFunction there (any slope: a
                    // mirrored hip with slope -1 is Rotational) gives the
                    // axis' kind, any other function gives Coupled.
                    match axes.iter().enumerate().find(|(_, a)| a.coordinates.contains(&c.name)) {
                        Some((k, a)) if matches!(a.function, Function::Linear { .. }) => {
                            if k < 3 {
                                MotionType::Rotational
                            } else {
                                MotionType::Translational
                            }
                        }
                        _ => MotionType::Coupled,
                    }
                }
                _ => MotionType::Rotational,
            };
        }
        let first = coords.len();
        for c in &new_coords {
            if coords.iter().any(|o: &Coordinate| o.name == c.name) {
                return Err(self.err(j, format!("duplicate coordinate name '{}'", c.name)));
            }
        }
        coords.extend(new_coords);
        joint.coordinates = (first..coords.len()).collect();
        joints.push(joint);
        Ok(())
    }

    fn read_joint_v4(
        &mut self,
        j: N,
        frames: &BTreeMap<String, FixedFrame>,
        joints: &mut Vec<Joint>,
        coords: &mut Vec<Coordinate>,
    ) -> Result<()> {
        let name = self.name(j)?;
        if self.opt_bool(j, "reverse", false)? {
            return Err(self.err(j, "reversed joints are not supported"));
        }
        let jpath = format!("/jointset/{name}");
        let sock = |tag: &str| -> Result<String> {
            child(j, tag)
                .map(|s| self.text(s))
                .ok_or_else(|| self.err(j, format!("joint has no <{tag}>")))
        };
        let parent = self.resolve(j, &jpath, &sock("socket_parent_frame")?, frames)?;
        let child_f = self.resolve(j, &jpath, &sock("socket_child_frame")?, frames)?;
        let ji = joints.len();
        let mut new_coords = Vec::new();
        if let Some(cs) = child(j, "coordinates") {
            for c in children(cs) {
                new_coords.push(self.read_coordinate(c, ji)?);
            }
        }
        let names: Vec<String> = new_coords.iter().map(|c| c.name.clone()).collect();
        let kind = self.joint_kind(j, &names)?;
        let joint = Joint {
            name,
            kind,
            parent,
            child: child_f,
            coordinates: vec![],
        };
        self.finish_joint(j, joint, new_coords, (joints, coords), false)
    }

    /// The model from its kinematic parts, with the ConstraintSet read in
    /// (both layouts store constraints the same way).
    fn with_constraints(
        &mut self,
        model: N,
        bodies: Vec<Body>,
        joints: Vec<Joint>,
        coords: Vec<Coordinate>,
    ) -> Result<Model> {
        let mut m = Model {
            name: String::new(),
            document_version: 0,
            gravity: [0.0; 3],
            bodies,
            joints,
            coordinates: coords,
            couplers: vec![],
            markers: vec![],
            skipped: vec![],
        };
        if let Some(cs) = child(model, "ConstraintSet") {
            for c in set_objects(cs) {
                self.read_constraint(c, &mut m)?;
            }
        }
        Ok(m)
    }

    fn read_constraint(&mut self, c: N, m: &mut Model) -> Result<()> {
        let tag = c.tag_name().name();
        let enforced = match child(c, "isDisabled") {
            Some(_) => !self.opt_bool(c, "isDisabled", false)?,
            None => self.opt_bool(c, "isEnforced", true)?,
        };
        if tag != "CoordinateCouplerConstraint" {
            if !enforced {
                self.skip(&format!("{tag} (not enforced)"));
                return Ok(());
            }
            return Err(self.err(
                c,
                format!("unsupported constraint type <{tag}> (it changes kinematics); odah supports CoordinateCouplerConstraint"),
            ));
        }
        let name = self.name(c)?;
        let fholder =
            child(c, "coupled_coordinates_function").ok_or_else(|| self.err(c, "no <coupled_coordinates_function>"))?;
        let fnode = children(fholder)
            .next()
            .ok_or_else(|| self.err(fholder, "empty <coupled_coordinates_function>"))?;
        let function = self.function(fnode)?;
        let ind: Vec<String> = child(c, "independent_coordinate_names")
            .map(|n| self.text(n).split_whitespace().map(str::to_string).collect())
            .unwrap_or_default();
        if ind.len() != 1 {
            return Err(self.err(
                c,
                format!(
                    "{} independent coordinates; only couplers with exactly one are supported",
                    ind.len()
                ),
            ));
        }
        let dep = child(c, "dependent_coordinate_name")
            .map(|n| self.text(n))
            .unwrap_or_default();
        let find = |n: &str| {
            m.coordinate_index(n)
                .ok_or_else(|| self.err(c, format!("unknown coordinate '{n}'")))
        };
        let coupler = CouplerConstraint {
            name,
            independent: find(&ind[0])?,
            dependent: find(&dep)?,
            function,
            scale_factor: self.opt_num(c, "scale_factor", 1.0)?,
            enforced,
        };
        if coupler.independent == coupler.dependent {
            return Err(self.err(c, "a coordinate cannot be coupled to itself"));
        }
        m.couplers.push(coupler);
        Ok(())
    }

    // ---------------------------------------------------------------- 3.x

    fn read_v3(&mut self, model: N) -> Result<Model> {
        let bs = child(model, "BodySet").ok_or_else(|| self.err(model, "no <BodySet>"))?;
        let body_nodes = set_objects(bs);
        let mut bodies = Vec::new();
        for b in &body_nodes {
            bodies.push(self.read_body(*b)?);
        }
        // Ground is the body without a joint (named "ground" by convention).
        let gi = body_nodes
            .iter()
            .position(|b| child(*b, "Joint").map(|j| children(j).next().is_none()).unwrap_or(true))
            .ok_or_else(|| self.err(bs, "no ground body (a body without joint)"))?;
        // Put ground first, keep the others in order.
        let mut order: Vec<usize> = vec![gi];
        order.extend((0..bodies.len()).filter(|&i| i != gi));
        let index_of =
            |name: &str, bodies: &[Body]| -> Option<usize> { order.iter().position(|&i| bodies[i].name == name) };
        let mut joints = Vec::new();
        let mut coords = Vec::new();
        for (new_i, &old_i) in order.iter().enumerate().skip(1) {
            let b = body_nodes[old_i];
            let jholder = child(b, "Joint").ok_or_else(|| self.err(b, "body has no <Joint>"))?;
            let j = match children(jholder).next() {
                Some(j) => j,
                None => return Err(self.err(b, "body has an empty <Joint>")),
            };
            let name = self.name(j)?;
            if self.opt_bool(j, "reverse", false)? {
                return Err(self.err(j, "reversed joints are not supported"));
            }
            let pname = child(j, "parent_body")
                .map(|n| self.text(n))
                .ok_or_else(|| self.err(j, "joint has no <parent_body>"))?;
            let pi =
                index_of(&pname, &bodies).ok_or_else(|| self.err(j, format!("parent body '{pname}' not found")))?;
            let parent = FixedFrame {
                offset_name: None,
                body: pi,
                translation: self.opt_vec(j, "location_in_parent", [0.0; 3])?,
                orientation: self.opt_vec(j, "orientation_in_parent", [0.0; 3])?,
            };
            let child_f = FixedFrame {
                offset_name: None,
                body: new_i,
                translation: self.opt_vec(j, "location", [0.0; 3])?,
                orientation: self.opt_vec(j, "orientation", [0.0; 3])?,
            };
            let ji = joints.len();
            let mut new_coords = Vec::new();
            let mut explicit = false;
            if let Some(cs) = child(j, "CoordinateSet") {
                for c in set_objects(cs) {
                    explicit |= child(c, "motion_type").is_some();
                    new_coords.push(self.read_coordinate(c, ji)?);
                }
            }
            let names: Vec<String> = new_coords.iter().map(|c| c.name.clone()).collect();
            let kind = self.joint_kind(j, &names)?;
            let joint = Joint {
                name,
                kind,
                parent,
                child: child_f,
                coordinates: vec![],
            };
            self.finish_joint(j, joint, new_coords, (&mut joints, &mut coords), explicit)?;
            for wrap in child(b, "WrapObjectSet").map(set_objects).unwrap_or_default() {
                self.skip(wrap.tag_name().name());
            }
        }
        let bodies: Vec<Body> = order.iter().map(|&i| bodies[i].clone()).collect();
        let mut m = self.with_constraints(model, bodies, joints, coords)?;
        if let Some(ms) = child(model, "MarkerSet") {
            for mk in set_objects(ms) {
                let name = self.name(mk)?;
                let bname = child(mk, "body")
                    .map(|n| self.text(n))
                    .ok_or_else(|| self.err(mk, "marker has no <body>"))?;
                let bi = m
                    .body_index(&bname)
                    .ok_or_else(|| self.err(mk, format!("marker body '{bname}' not found")))?;
                m.markers.push(Marker {
                    name,
                    frame: body_frame(bi),
                    location: self.opt_vec(mk, "location", [0.0; 3])?,
                    fixed: self.opt_bool(mk, "fixed", false)?,
                });
            }
        }
        self.skip_model_children(model, &["BodySet", "ConstraintSet", "MarkerSet"]);
        Ok(m)
    }
}

fn body_frame(b: usize) -> FixedFrame {
    FixedFrame {
        offset_name: None,
        body: b,
        translation: [0.0; 3],
        orientation: [0.0; 3],
    }
}

/// Absolute path of `socket` seen from the component at `owner` (OpenSim
/// ComponentPath rules: leading `/` is absolute, `..` goes up, anything else
/// is relative to the owner).
fn normalize_path(owner: &str, socket: &str) -> Option<String> {
    let mut parts: Vec<&str> = if socket.starts_with('/') {
        vec![]
    } else {
        owner.split('/').filter(|s| !s.is_empty()).collect()
    };
    for seg in socket.split('/').filter(|s| !s.is_empty()) {
        match seg {
            "." => {}
            ".." => {
                parts.pop()?;
            }
            s => parts.push(s),
        }
    }
    Some(format!("/{}", parts.join("/")))
}

/// Parses a number as OpenSim writes it (also `Inf`, `-Inf`, `NaN`).
pub(crate) fn parse_f64(s: &str) -> Option<f64> {
    match s {
        "Inf" | "inf" | "+Inf" | "Infinity" => Some(f64::INFINITY),
        "-Inf" | "-inf" | "-Infinity" => Some(f64::NEG_INFINITY),
        _ => s.parse().ok(),
    }
}

/// Formats a number so it parses back to the same f64, in the shortest form,
/// as OpenSim 4.6 writes numbers (`1`, `-0`, `0.01`, `3.141592653589793`;
/// exponent form only for very large or small magnitudes).
pub(crate) fn fmt_f64(v: f64) -> String {
    if v.is_nan() {
        "NaN".into()
    } else if v == f64::INFINITY {
        "Inf".into()
    } else if v == f64::NEG_INFINITY {
        "-Inf".into()
    } else if v == 0.0 || (1e-5..1e16).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

fn fmt_vec(v: &[f64]) -> String {
    v.iter().map(|x| fmt_f64(*x)).collect::<Vec<_>>().join(" ")
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Writes a model as OpenSim 4.x XML (atomically).
pub fn write_osim(model: &Model, path: &Path) -> Result<()> {
    let text = osim_string(model)?;
    super::atomic_write(path, |w| std::io::Write::write_all(w, text.as_bytes()))
}

fn write_function(out: &mut String, f: &Function, name: Option<&str>, ind: usize) {
    let pad = "\t".repeat(ind);
    let tag = f.type_name();
    let attr = name.map(|n| format!(" name=\"{n}\"")).unwrap_or_default();
    let _ = writeln!(out, "{pad}<{tag}{attr}>");
    let p1 = "\t".repeat(ind + 1);
    match f {
        Function::Constant(v) => {
            let _ = writeln!(out, "{p1}<value>{}</value>", fmt_f64(*v));
        }
        Function::Linear { slope, intercept } => {
            let _ = writeln!(
                out,
                "{p1}<coefficients>{}</coefficients>",
                fmt_vec(&[*slope, *intercept])
            );
        }
        Function::SimmSpline(s) | Function::PiecewiseLinear(s) => {
            let _ = writeln!(out, "{p1}<x>{}</x>", fmt_vec(&s.x));
            let _ = writeln!(out, "{p1}<y>{}</y>", fmt_vec(&s.y));
        }
        Function::PiecewiseConstant { x, y } => {
            let _ = writeln!(out, "{p1}<x>{}</x>", fmt_vec(x));
            let _ = writeln!(out, "{p1}<y>{}</y>", fmt_vec(y));
        }
        Function::GcvSpline(g) => {
            let _ = writeln!(out, "{p1}<half_order>{}</half_order>", g.half_order);
            let _ = writeln!(out, "{p1}<error_variance>0</error_variance>");
            let _ = writeln!(out, "{p1}<x>{}</x>", fmt_vec(&g.x));
            let _ = writeln!(out, "{p1}<y>{}</y>", fmt_vec(&g.y));
        }
        Function::Multiplier { scale, inner } => {
            let _ = writeln!(out, "{p1}<function>");
            write_function(out, inner, Some("function"), ind + 2);
            let _ = writeln!(out, "{p1}</function>");
            let _ = writeln!(out, "{p1}<scale>{}</scale>", fmt_f64(*scale));
        }
        Function::Polynomial(c) => {
            let _ = writeln!(out, "{p1}<coefficients>{}</coefficients>", fmt_vec(c));
        }
    }
    let _ = writeln!(out, "{pad}</{tag}>");
}

fn frame_path(model: &Model, f: &FixedFrame) -> String {
    if f.body == 0 {
        format!("/{}", model.bodies[0].name)
    } else {
        format!("/bodyset/{}", model.bodies[f.body].name)
    }
}

/// The XML text of [`write_osim`].
pub fn osim_string(model: &Model) -> Result<String> {
    let mut o = String::new();
    o.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n<OpenSimDocument Version=\"40000\">\n");
    let _ = writeln!(o, "\t<Model name=\"{}\">", esc(&model.name));
    let _ = writeln!(o, "\t\t<gravity>{}</gravity>", fmt_vec(&model.gravity));
    let _ = writeln!(o, "\t\t<Ground name=\"{}\" />", esc(&model.bodies[0].name));
    o.push_str("\t\t<BodySet name=\"bodyset\">\n\t\t\t<objects>\n");
    for b in &model.bodies[1..] {
        let _ = writeln!(o, "\t\t\t\t<Body name=\"{}\">", esc(&b.name));
        let _ = writeln!(o, "\t\t\t\t\t<mass>{}</mass>", fmt_f64(b.mass));
        let _ = writeln!(o, "\t\t\t\t\t<mass_center>{}</mass_center>", fmt_vec(&b.mass_center));
        let _ = writeln!(o, "\t\t\t\t\t<inertia>{}</inertia>", fmt_vec(&b.inertia));
        o.push_str("\t\t\t\t</Body>\n");
    }
    o.push_str("\t\t\t</objects>\n\t\t\t<groups />\n\t\t</BodySet>\n");
    o.push_str("\t\t<JointSet name=\"jointset\">\n\t\t\t<objects>\n");
    for j in &model.joints {
        let tag = j.kind.type_name();
        let _ = writeln!(o, "\t\t\t\t<{tag} name=\"{}\">", esc(&j.name));
        // Frames: offset frames are written whenever the frame is not the body itself.
        let mut frames = String::new();
        let mut socket = |f: &FixedFrame, default_name: String| -> String {
            let trivial = f.offset_name.is_none() && f.translation == [0.0; 3] && f.orientation == [0.0; 3];
            if trivial {
                return frame_path(model, f);
            }
            let name = f.offset_name.clone().unwrap_or(default_name);
            let _ = writeln!(frames, "\t\t\t\t\t\t<PhysicalOffsetFrame name=\"{}\">", esc(&name));
            let _ = writeln!(
                frames,
                "\t\t\t\t\t\t\t<socket_parent>{}</socket_parent>",
                esc(&frame_path(model, f))
            );
            let _ = writeln!(
                frames,
                "\t\t\t\t\t\t\t<translation>{}</translation>",
                fmt_vec(&f.translation)
            );
            let _ = writeln!(
                frames,
                "\t\t\t\t\t\t\t<orientation>{}</orientation>",
                fmt_vec(&f.orientation)
            );
            frames.push_str("\t\t\t\t\t\t</PhysicalOffsetFrame>\n");
            name
        };
        let pname = model.bodies[j.parent.body].name.clone();
        let cname = model.bodies[j.child.body].name.clone();
        let mut ps = socket(&j.parent, format!("{pname}_offset"));
        let mut cs = socket(&j.child, format!("{cname}_offset"));
        if ps == cs {
            // Both offset frames got the same name (parent and child on bodies
            // of the same name cannot happen, but user-named frames can clash).
            return Err(Error::Invalid(format!(
                "joint '{}': parent and child frames are both named '{ps}'",
                j.name
            )));
        }
        ps = esc(&ps);
        cs = esc(&cs);
        let _ = writeln!(o, "\t\t\t\t\t<socket_parent_frame>{ps}</socket_parent_frame>");
        let _ = writeln!(o, "\t\t\t\t\t<socket_child_frame>{cs}</socket_child_frame>");
        o.push_str("\t\t\t\t\t<coordinates>\n");
        for &ci in &j.coordinates {
            let c = &model.coordinates[ci];
            let _ = writeln!(o, "\t\t\t\t\t\t<Coordinate name=\"{}\">", esc(&c.name));
            let _ = writeln!(
                o,
                "\t\t\t\t\t\t\t<default_value>{}</default_value>",
                fmt_f64(c.default_value)
            );
            let _ = writeln!(
                o,
                "\t\t\t\t\t\t\t<default_speed_value>{}</default_speed_value>",
                fmt_f64(c.default_speed)
            );
            let _ = writeln!(o, "\t\t\t\t\t\t\t<range>{}</range>", fmt_vec(&c.range));
            let _ = writeln!(o, "\t\t\t\t\t\t\t<clamped>{}</clamped>", c.clamped);
            let _ = writeln!(o, "\t\t\t\t\t\t\t<locked>{}</locked>", c.locked);
            o.push_str("\t\t\t\t\t\t</Coordinate>\n");
        }
        o.push_str("\t\t\t\t\t</coordinates>\n");
        if !frames.is_empty() {
            o.push_str("\t\t\t\t\t<frames>\n");
            o.push_str(&frames);
            o.push_str("\t\t\t\t\t</frames>\n");
        }
        if let JointKind::Custom(axes) = &j.kind {
            o.push_str("\t\t\t\t\t<SpatialTransform>\n");
            let names = [
                "rotation1",
                "rotation2",
                "rotation3",
                "translation1",
                "translation2",
                "translation3",
            ];
            for (ax, nm) in axes.iter().zip(names) {
                let _ = writeln!(o, "\t\t\t\t\t\t<TransformAxis name=\"{nm}\">");
                let _ = writeln!(
                    o,
                    "\t\t\t\t\t\t\t<coordinates>{}</coordinates>",
                    esc(&ax.coordinates.join(" "))
                );
                let _ = writeln!(o, "\t\t\t\t\t\t\t<axis>{}</axis>", fmt_vec(&ax.axis));
                write_function(&mut o, &ax.function, Some("function"), 7);
                o.push_str("\t\t\t\t\t\t</TransformAxis>\n");
            }
            o.push_str("\t\t\t\t\t</SpatialTransform>\n");
        }
        let _ = writeln!(o, "\t\t\t\t</{tag}>");
    }
    o.push_str("\t\t\t</objects>\n\t\t\t<groups />\n\t\t</JointSet>\n");
    o.push_str("\t\t<ConstraintSet name=\"constraintset\">\n\t\t\t<objects>\n");
    for c in &model.couplers {
        let _ = writeln!(o, "\t\t\t\t<CoordinateCouplerConstraint name=\"{}\">", esc(&c.name));
        let _ = writeln!(o, "\t\t\t\t\t<isEnforced>{}</isEnforced>", c.enforced);
        o.push_str("\t\t\t\t\t<coupled_coordinates_function>\n");
        write_function(&mut o, &c.function, None, 6);
        o.push_str("\t\t\t\t\t</coupled_coordinates_function>\n");
        let _ = writeln!(
            o,
            "\t\t\t\t\t<independent_coordinate_names>{}</independent_coordinate_names>",
            esc(&model.coordinates[c.independent].name)
        );
        let _ = writeln!(
            o,
            "\t\t\t\t\t<dependent_coordinate_name>{}</dependent_coordinate_name>",
            esc(&model.coordinates[c.dependent].name)
        );
        let _ = writeln!(o, "\t\t\t\t\t<scale_factor>{}</scale_factor>", fmt_f64(c.scale_factor));
        o.push_str("\t\t\t\t</CoordinateCouplerConstraint>\n");
    }
    o.push_str("\t\t\t</objects>\n\t\t\t<groups />\n\t\t</ConstraintSet>\n");
    o.push_str("\t\t<MarkerSet name=\"markerset\">\n\t\t\t<objects>\n");
    for m in &model.markers {
        if m.frame.offset_name.is_some() || m.frame.translation != [0.0; 3] || m.frame.orientation != [0.0; 3] {
            return Err(Error::Invalid(format!(
                "marker '{}' is attached to an offset frame; the writer only writes markers on bodies",
                m.name
            )));
        }
        let _ = writeln!(o, "\t\t\t\t<Marker name=\"{}\">", esc(&m.name));
        let _ = writeln!(
            o,
            "\t\t\t\t\t<socket_parent_frame>{}</socket_parent_frame>",
            esc(&frame_path(model, &m.frame))
        );
        let _ = writeln!(o, "\t\t\t\t\t<location>{}</location>", fmt_vec(&m.location));
        let _ = writeln!(o, "\t\t\t\t\t<fixed>{}</fixed>", m.fixed);
        o.push_str("\t\t\t\t</Marker>\n");
    }
    o.push_str("\t\t\t</objects>\n\t\t\t<groups />\n\t\t</MarkerSet>\n");
    o.push_str("\t</Model>\n</OpenSimDocument>\n");
    Ok(o)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_shortest_and_exact() {
        for v in [
            1.0,
            -0.0,
            0.01,
            std::f64::consts::PI,
            1e-300,
            6.02e23,
            -123456.789,
            1e-5,
            9.9e-6,
        ] {
            assert_eq!(parse_f64(&fmt_f64(v)).unwrap().to_bits(), v.to_bits(), "{v}");
        }
        assert_eq!(fmt_f64(1.0), "1");
        assert_eq!(fmt_f64(-0.0), "-0");
        assert_eq!(fmt_f64(1e-300), "1e-300");
    }

    #[test]
    fn socket_paths_resolve_like_opensim() {
        assert_eq!(
            normalize_path("/jointset/hip_r", "pelvis_offset").as_deref(),
            Some("/jointset/hip_r/pelvis_offset")
        );
        assert_eq!(
            normalize_path("/jointset/hip_r", "/bodyset/pelvis").as_deref(),
            Some("/bodyset/pelvis")
        );
        assert_eq!(
            normalize_path("/markerset/C7", "../../bodyset/torso").as_deref(),
            Some("/bodyset/torso")
        );
        assert_eq!(normalize_path("/a", "../../x"), None);
    }

    #[test]
    fn kinematic_elements_are_never_skipped_silently() {
        let base = |inner: &str| {
            format!(
                "<OpenSimDocument Version=\"40000\"><Model name=\"m\"><BodySet><objects><Body name=\"b\"/></objects></BodySet>\n<ConstraintSet><objects>\n{inner}</objects></ConstraintSet></Model></OpenSimDocument>"
            )
        };
        let e = parse_osim(&base("<WeldConstraint name=\"w\"/>"), Path::new("c.osim"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("WeldConstraint") && e.contains("line 3"), "{e}");
        // Disabled, it cannot move anything: skipped and listed.
        let m = parse_osim(
            &base("<WeldConstraint name=\"w\"><isEnforced>false</isEnforced></WeldConstraint>"),
            Path::new("c.osim"),
        )
        .unwrap();
        assert_eq!(m.skipped[0].kind, "WeldConstraint (not enforced)");
        let comp = "<OpenSimDocument Version=\"40000\"><Model name=\"m\"><components><PinJoint name=\"p\"/></components></Model></OpenSimDocument>";
        assert!(parse_osim(comp, Path::new("c.osim")).is_err());
        let f = "<OpenSimDocument Version=\"40000\"><Model name=\"m\"><ForceSet><objects><Thelen2003Muscle name=\"a\"/><Thelen2003Muscle name=\"b\"/></objects></ForceSet></Model></OpenSimDocument>";
        let m = parse_osim(f, Path::new("c.osim")).unwrap();
        assert_eq!(
            (m.skipped[0].kind.as_str(), m.skipped[0].count),
            ("Thelen2003Muscle", 2)
        );
    }

    #[test]
    fn errors_name_line_and_element() {
        let xml = "<OpenSimDocument Version=\"40000\"><Model name=\"m\">\n<JointSet><objects>\n<HingeJoint name=\"h\"/>\n</objects></JointSet></Model></OpenSimDocument>";
        let e = parse_osim(xml, Path::new("x.osim")).unwrap_err().to_string();
        assert!(e.contains("line 3"), "{e}");
        assert!(e.contains("HingeJoint"), "{e}");
        assert!(e.contains("x.osim"), "{e}");
    }

    /// A NaN marker location or a negative or NaN mass is refused at its
    /// element, not carried into every frame (or a scaled model) downstream.
    #[test]
    fn non_finite_geometry_and_bad_masses_are_refused() {
        let model = |mass: &str, loc: &str| {
            format!(
                "<OpenSimDocument Version=\"40000\"><Model name=\"m\">\n<BodySet><objects>\n\
                 <Body name=\"b\"><mass>{mass}</mass></Body>\n</objects></BodySet>\n<MarkerSet><objects>\n\
                 <Marker name=\"k\"><socket_parent_frame>/bodyset/b</socket_parent_frame>\
                 <location>{loc}</location></Marker>\n</objects></MarkerSet></Model></OpenSimDocument>"
            )
        };
        parse_osim(&model("2", "0 0.1 0"), Path::new("x.osim")).unwrap();
        for (mass, loc, want) in [
            ("2", "0 NaN 0", "line 6"),
            ("2", "0 inf 0", "expected 3 finite numbers"),
            ("NaN", "0 0 0", "mass NaN"),
            ("-5", "0 0 0", "mass -5: expected a finite number of kg"),
        ] {
            let e = parse_osim(&model(mass, loc), Path::new("x.osim"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(want) && e.contains("x.osim"), "{e}");
        }
    }
}
