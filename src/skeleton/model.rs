//! An OpenSim model reduced to what kinematics needs, plus the inertial
//! properties and names that must survive a read → write round trip.
//!
//! Index conventions (used by [`crate::skeleton::fk`]): body 0 is ground; joint
//! `j` connects `parent_body` to `child_body`; coordinates are numbered in the
//! order OpenSim lists them (joint order, then the joint's own order), which is
//! also the column order of OpenSim's .mot files.

use super::functions::Function;

/// A rigid body (or ground, index 0). Mass properties are kept because the
/// model writer must reproduce them, even though FK does not use them.
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    /// Component name.
    pub name: String,
    /// kg (0 for ground).
    pub mass: f64,
    /// Mass centre in the body frame (m).
    pub mass_center: [f64; 3],
    /// `[Ixx Iyy Izz Ixy Ixz Iyz]` about the mass centre (kg m²).
    pub inertia: [f64; 6],
}

/// A frame fixed on a body: either the body itself (identity offset) or a
/// `PhysicalOffsetFrame`. Kept separately from the body so the writer can
/// restore the offset-frame names the model's sockets refer to.
#[derive(Debug, Clone, PartialEq)]
pub struct FixedFrame {
    /// The offset frame's name, or `None` when the socket names the body.
    pub offset_name: Option<String>,
    /// The body the frame is fixed on.
    pub body: usize,
    /// Offset of the frame origin in the body frame (m).
    pub translation: [f64; 3],
    /// Body-fixed X-Y-Z Euler angles of the frame in the body frame (rad).
    pub orientation: [f64; 3],
}

/// The joint types odah can evaluate. Every type reduces to OpenSim's
/// six-axis CustomJoint form (see [`crate::skeleton::fk`]).
#[derive(Debug, Clone, PartialEq)]
pub enum JointKind {
    /// `CustomJoint` with its spatial transform.
    Custom(Box<[TransformAxis; 6]>),
    /// `PinJoint`: rotation about the common z axis.
    Pin,
    /// `SliderJoint`: translation along the common x axis.
    Slider,
    /// `UniversalJoint`: rotation about x, then about the new y.
    Universal,
    /// `BallJoint`: body-fixed X-Y-Z Euler angles (OpenSim uses Euler angles).
    Ball,
    /// `GimbalJoint`: body-fixed X-Y-Z.
    Gimbal,
    /// `FreeJoint`: body-fixed X-Y-Z rotation, then translation in the parent.
    Free,
    /// `WeldJoint`: no motion.
    Weld,
}

impl JointKind {
    /// The XML element name.
    pub fn type_name(&self) -> &'static str {
        match self {
            JointKind::Custom(_) => "CustomJoint",
            JointKind::Pin => "PinJoint",
            JointKind::Slider => "SliderJoint",
            JointKind::Universal => "UniversalJoint",
            JointKind::Ball => "BallJoint",
            JointKind::Gimbal => "GimbalJoint",
            JointKind::Free => "FreeJoint",
            JointKind::Weld => "WeldJoint",
        }
    }

    /// How many coordinates the type owns (CustomJoint: as many as its axes name).
    pub fn fixed_coordinate_count(&self) -> Option<usize> {
        Some(match self {
            JointKind::Custom(_) => return None,
            JointKind::Pin | JointKind::Slider => 1,
            JointKind::Universal => 2,
            JointKind::Ball | JointKind::Gimbal => 3,
            JointKind::Free => 6,
            JointKind::Weld => 0,
        })
    }
}

/// One of the six axes of a CustomJoint's `SpatialTransform`
/// (rotation1..3, translation1..3).
#[derive(Debug, Clone, PartialEq)]
pub struct TransformAxis {
    /// Coordinate names driving the axis (0 or 1 supported).
    pub coordinates: Vec<String>,
    /// The axis as written (normalised when evaluated, as Simbody does).
    pub axis: [f64; 3],
    /// Displacement along / angle about the axis as a function of the coordinate.
    pub function: Function,
}

/// A joint between two frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// Component name.
    pub name: String,
    /// Type and spatial transform.
    pub kind: JointKind,
    /// Parent frame F (fixed on the parent body).
    pub parent: FixedFrame,
    /// Child frame M (fixed on the child body).
    pub child: FixedFrame,
    /// Indices into [`Model::coordinates`] of the coordinates this joint owns.
    pub coordinates: Vec<usize>,
}

/// Rotational, translational, or coupled (neither a pure angle nor a pure
/// length): decides whether .mot columns are converted from degrees.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionType {
    /// An angle (rad); .mot files with inDegrees=yes store it in degrees.
    Rotational,
    /// A length (m).
    Translational,
    /// Drives functions of mixed kind; OpenSim never converts it from degrees.
    Coupled,
}

/// A generalized coordinate.
#[derive(Debug, Clone, PartialEq)]
pub struct Coordinate {
    /// Component name (.mot column label).
    pub name: String,
    /// Index of the owning joint.
    pub joint: usize,
    /// Derived the way OpenSim derives it.
    pub motion_type: MotionType,
    /// Default value (rad or m).
    pub default_value: f64,
    /// `[min, max]`.
    pub range: [f64; 2],
    /// Whether OpenSim clamps the value to `range`.
    pub clamped: bool,
    /// Whether the coordinate is locked at its value.
    pub locked: bool,
    /// `default_speed_value` (kept for the writer).
    pub default_speed: f64,
}

/// `CoordinateCouplerConstraint`: `dependent = scale_factor * function(independent)`.
#[derive(Debug, Clone, PartialEq)]
pub struct CouplerConstraint {
    /// Component name.
    pub name: String,
    /// The independent coordinate (index).
    pub independent: usize,
    /// The dependent coordinate (index).
    pub dependent: usize,
    /// The coupling function.
    pub function: Function,
    /// Multiplies the function value.
    pub scale_factor: f64,
    /// `isEnforced`; a disabled coupler is not applied by FK.
    pub enforced: bool,
}

/// A model marker.
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    /// Component name (TRC label).
    pub name: String,
    /// The frame the marker is fixed in.
    pub frame: FixedFrame,
    /// Location in that frame (m).
    pub location: [f64; 3],
    /// `fixed` flag used by marker placement.
    pub fixed: bool,
}

/// An element the reader skipped because it does not affect kinematics.
#[derive(Debug, Clone, PartialEq)]
pub struct Skipped {
    /// Element (type) name, e.g. `Millard2012EquilibriumMuscle`.
    pub kind: String,
    /// How many were skipped.
    pub count: usize,
}

/// A whole model.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// `<Model name=...>`.
    pub name: String,
    /// `Version` attribute of `<OpenSimDocument>` (e.g. 40000, 30000).
    pub document_version: u32,
    /// `gravity` (m/s²), kept for the writer.
    pub gravity: [f64; 3],
    /// Body 0 is ground.
    pub bodies: Vec<Body>,
    /// Joints in file order.
    pub joints: Vec<Joint>,
    /// Coordinates in OpenSim order.
    pub coordinates: Vec<Coordinate>,
    /// Coordinate couplers.
    pub couplers: Vec<CouplerConstraint>,
    /// Markers.
    pub markers: Vec<Marker>,
    /// Element kinds skipped as kinematically irrelevant (for `model info`).
    pub skipped: Vec<Skipped>,
}

impl Model {
    /// Index of a body by name (ground included).
    pub fn body_index(&self, name: &str) -> Option<usize> {
        self.bodies.iter().position(|b| b.name == name)
    }

    /// Index of a coordinate by name.
    pub fn coordinate_index(&self, name: &str) -> Option<usize> {
        self.coordinates.iter().position(|c| c.name == name)
    }

    /// Default values of all coordinates, with couplers applied — the pose
    /// OpenSim's `initSystem` would assemble for the defaults.
    pub fn default_coordinates(&self) -> Vec<f64> {
        let mut q: Vec<f64> = self.coordinates.iter().map(|c| c.default_value).collect();
        self.apply_couplers(&mut q);
        q
    }

    /// Sets every dependent coordinate from its independent one. Couplers are
    /// applied in file order, repeated so chains (a dependent that drives
    /// another coupler) settle regardless of order.
    pub fn apply_couplers(&self, q: &mut [f64]) {
        for _ in 0..self.couplers.len().max(1) {
            for c in self.couplers.iter().filter(|c| c.enforced) {
                q[c.dependent] = c.scale_factor * c.function.value(q[c.independent]);
            }
        }
    }
}
