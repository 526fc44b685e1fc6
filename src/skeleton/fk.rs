//! Exact f64 forward kinematics of an OpenSim model, as Simbody computes it.
//!
//! # Semantics (checked against OpenSim 4.6, see `tests/opensim_fk.rs`)
//!
//! For joint `j` with parent frame F (fixed on the parent body P) and child
//! frame M (fixed on the child body C):
//!
//! `X_GC = X_GP · X_PF · X_FM(q) · X_CM⁻¹`
//!
//! `X_PF` / `X_CM` are the `PhysicalOffsetFrame`s: translation, then rotation
//! `Rx(a)·Ry(b)·Rz(c)` (body-fixed X-Y-Z). `X_FM(q)` is Simbody's
//! `MobilizedBody::FunctionBased` transform, which every joint type reduces to:
//!
//! `R_FM = R(s₁, â₁) · R(s₂, â₂) · R(s₃, â₃)`, `p_FM = s₄ â₄ + s₅ â₅ + s₆ â₆`
//!
//! with `sᵢ = fᵢ(q)` and the axes `âᵢ` normalised and expressed in F: each
//! rotation is about its axis as rotated by the rotations before it
//! (body-fixed sequence), and the translation is expressed in F (it is *not*
//! rotated by `R_FM`). Pin = rotation about z; Slider = translation along x;
//! Universal = x then y; Ball, Gimbal = X, Y, Z; Free = X, Y, Z then
//! translations x, y, z in F; Weld = identity.
//!
//! Before that, locked coordinates are reset to their locked (default) value —
//! OpenSim's `Coordinate::setValue` leaves a locked coordinate unchanged — and
//! coordinate couplers are applied: `q_dep = scale · f(q_ind)`. Clamping is
//! *not* applied: OpenSim's `setValue` does not clamp either (observed).
//!
//! # The kinematic program (for a GPU mirror)
//!
//! [`KinematicProgram`] is the model flattened into plain arrays: couplers in
//! dependency order, then joints in topological order (a joint's parent body is
//! always produced by an earlier joint or is ground, body 0). Each
//! [`JointOp`] holds the parent body index, the constant `X_PF`, the constant
//! `X_MC = X_CM⁻¹`, and up to six [`AxisOp`]s (rotations first, in order,
//! then translations), each with a unit axis, an optional coordinate index
//! and its [`Function`] (kind + parameters; [`Function::type_name`]). A GPU
//! pass evaluates exactly: `q ← couplers(locks(q))`; for each op in order:
//! `R = Π R(fᵢ(q[cᵢ]), âᵢ)`, `p = Σ fⱼ(q[cⱼ]) âⱼ`,
//! `X_G[child] = X_G[parent] · X_PF · (R, p) · X_MC`; markers are
//! `X_G[body] · location`.

use super::functions::Function;
use super::model::{Joint, JointKind, Model};
use crate::{Error, Result};

/// A rigid transform: `x_parent = r · x_child + p`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    /// Rotation, row-major.
    pub r: [[f64; 3]; 3],
    /// Translation.
    pub p: [f64; 3],
}

impl Transform {
    /// No rotation, no translation.
    pub const IDENTITY: Transform = Transform {
        r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        p: [0.0; 3],
    };

    /// OpenSim's offset-frame convention: translation plus body-fixed X-Y-Z Euler
    /// angles.
    pub fn from_translation_xyz(translation: [f64; 3], xyz: [f64; 3]) -> Transform {
        let rx = axis_angle([1.0, 0.0, 0.0], xyz[0]);
        let ry = axis_angle([0.0, 1.0, 0.0], xyz[1]);
        let rz = axis_angle([0.0, 0.0, 1.0], xyz[2]);
        Transform {
            r: mat_mul(&mat_mul(&rx, &ry), &rz),
            p: translation,
        }
    }

    /// `self · other`.
    pub fn compose(&self, o: &Transform) -> Transform {
        Transform {
            r: mat_mul(&self.r, &o.r),
            p: add(mat_vec(&self.r, o.p), self.p),
        }
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Transform {
        let rt = transpose(&self.r);
        let p = mat_vec(&rt, self.p);
        Transform {
            r: rt,
            p: [-p[0], -p[1], -p[2]],
        }
    }

    /// Maps a point from the child frame to the parent frame.
    pub fn apply(&self, x: [f64; 3]) -> [f64; 3] {
        add(mat_vec(&self.r, x), self.p)
    }
}

/// Rotation by `angle` about the unit vector `a` (Rodrigues, as
/// SimTK::Rotation(angle, UnitVec3)).
pub fn axis_angle(a: [f64; 3], angle: f64) -> [[f64; 3]; 3] {
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    let [x, y, z] = a;
    [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]
}

fn mat_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    m
}

fn mat_vec(a: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [
        a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
        a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
        a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2],
    ]
}

fn transpose(a: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = a[j][i];
        }
    }
    m
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(a: [f64; 3]) -> Option<[f64; 3]> {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    (n > 0.0 && n.is_finite()).then(|| [a[0] / n, a[1] / n, a[2] / n])
}

/// Whether an axis rotates or translates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AxisKind {
    /// Rotation about the axis by `f(q)` rad.
    Rotation,
    /// Translation along the axis by `f(q)` m.
    Translation,
}

/// One mobilizer axis of a [`JointOp`].
#[derive(Debug, Clone, PartialEq)]
pub struct AxisOp {
    /// Rotation or translation.
    pub kind: AxisKind,
    /// Unit axis in F (rotations: as rotated by the previous rotations).
    pub axis: [f64; 3],
    /// The coordinate fed to the function (`None`: constant function).
    pub coordinate: Option<usize>,
    /// Angle / displacement as a function of the coordinate.
    pub function: Function,
}

/// One joint of the program. See the module documentation.
#[derive(Debug, Clone, PartialEq)]
pub struct JointOp {
    /// Index of the joint in [`Model::joints`].
    pub joint: usize,
    /// Parent body (already computed, or ground = 0).
    pub parent_body: usize,
    /// Child body produced by this op.
    pub child_body: usize,
    /// Constant parent offset `X_PF`.
    pub parent_offset: Transform,
    /// Constant `X_MC = X_CM⁻¹` (child body in M).
    pub child_offset_inv: Transform,
    /// Rotations first (in order), then translations.
    pub axes: Vec<AxisOp>,
}

/// A coupler in the program: `q[dependent] = scale · function(q[independent])`.
#[derive(Debug, Clone, PartialEq)]
pub struct CouplerOp {
    /// Independent coordinate index.
    pub independent: usize,
    /// Dependent coordinate index.
    pub dependent: usize,
    /// Scale factor.
    pub scale: f64,
    /// Coupling function.
    pub function: Function,
}

/// The flattened model (module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct KinematicProgram {
    /// Bodies including ground (index 0).
    pub n_bodies: usize,
    /// Number of coordinates.
    pub n_coordinates: usize,
    /// Couplers in dependency order.
    pub couplers: Vec<CouplerOp>,
    /// Joints in topological order.
    pub joints: Vec<JointOp>,
    /// Markers as (body, location in body frame).
    pub markers: Vec<(usize, [f64; 3])>,
    /// For each body, the op index that produces it (`None` for ground).
    pub body_op: Vec<Option<usize>>,
    /// Locked coordinates and the value they are locked at (their default):
    /// OpenSim ignores any other value set on a locked coordinate, so FK does too.
    pub locked: Vec<(usize, f64)>,
}

/// `jac[marker][coordinate]`: d(marker position in ground)/d(coordinate), m per
/// rad or m per m.
pub type MarkerJacobian = Vec<Vec<[f64; 3]>>;

/// (coordinate, kind, axis in ground, d(axis value)/d(coordinate)).
type AxisDerivative = (usize, AxisKind, [f64; 3], f64);

/// Result of one FK evaluation.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Pose {
    /// The coordinates used (couplers applied).
    pub q: Vec<f64>,
    /// Ground transform of every body (index 0 = ground = identity).
    pub bodies: Vec<Transform>,
    /// Marker positions in ground, in model marker order.
    pub markers: Vec<[f64; 3]>,
    /// Joint centre (origin of the child frame M) in ground, in model joint order.
    pub joint_centres: Vec<[f64; 3]>,
}

fn frame_transform(f: &super::model::FixedFrame) -> Transform {
    Transform::from_translation_xyz(f.translation, f.orientation)
}

fn identity() -> Function {
    Function::Linear {
        slope: 1.0,
        intercept: 0.0,
    }
}

fn joint_axes(model: &Model, j: &Joint) -> Result<Vec<AxisOp>> {
    let c = &j.coordinates;
    let rot = |axis: [f64; 3], i: usize| AxisOp {
        kind: AxisKind::Rotation,
        axis,
        coordinate: Some(c[i]),
        function: identity(),
    };
    let tr = |axis: [f64; 3], i: usize| AxisOp {
        kind: AxisKind::Translation,
        axis,
        coordinate: Some(c[i]),
        function: identity(),
    };
    let (x, y, z) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
    if let Some(n) = j.kind.fixed_coordinate_count() {
        if c.len() != n {
            return Err(Error::Invalid(format!(
                "joint '{}' ({}) has {} coordinates; expected {n}",
                j.name,
                j.kind.type_name(),
                c.len()
            )));
        }
    }
    Ok(match &j.kind {
        JointKind::Weld => vec![],
        JointKind::Pin => vec![rot(z, 0)],
        JointKind::Slider => vec![tr(x, 0)],
        JointKind::Universal => vec![rot(x, 0), rot(y, 1)],
        JointKind::Ball | JointKind::Gimbal => vec![rot(x, 0), rot(y, 1), rot(z, 2)],
        JointKind::Free => vec![rot(x, 0), rot(y, 1), rot(z, 2), tr(x, 3), tr(y, 4), tr(z, 5)],
        JointKind::Custom(axes) => {
            let mut out = Vec::with_capacity(6);
            for (i, ax) in axes.iter().enumerate() {
                let unit = normalize(ax.axis).ok_or_else(|| {
                    Error::Invalid(format!(
                        "joint '{}': transform axis {} is zero or not finite",
                        j.name,
                        i + 1
                    ))
                })?;
                let coordinate = match ax.coordinates.as_slice() {
                    [] => None,
                    [name] => Some(model.coordinate_index(name).ok_or_else(|| {
                        Error::Invalid(format!(
                            "joint '{}': transform axis names unknown coordinate '{name}'",
                            j.name
                        ))
                    })?),
                    _ => {
                        return Err(Error::Invalid(format!(
                            "joint '{}': transform axis driven by {} coordinates; only one is supported",
                            j.name,
                            ax.coordinates.len()
                        )))
                    }
                };
                if coordinate.is_none() && !ax.function.is_constant() {
                    return Err(Error::Invalid(format!(
                        "joint '{}': transform axis {} has no coordinate but a non-constant {}",
                        j.name,
                        i + 1,
                        ax.function.type_name()
                    )));
                }
                out.push(AxisOp {
                    kind: if i < 3 {
                        AxisKind::Rotation
                    } else {
                        AxisKind::Translation
                    },
                    axis: unit,
                    coordinate,
                    function: ax.function.clone(),
                });
            }
            out
        }
    })
}

impl KinematicProgram {
    /// Flattens a model. Fails when the joints do not form a tree rooted at
    /// ground (a body with two parent joints, a loop, an unreachable body) or a
    /// coupler chain is cyclic, because FK would then be ill-defined.
    pub fn new(model: &Model) -> Result<KinematicProgram> {
        let nb = model.bodies.len();
        let mut producer: Vec<Option<usize>> = vec![None; nb];
        for (ji, j) in model.joints.iter().enumerate() {
            if j.child.body == 0 {
                return Err(Error::Invalid(format!(
                    "joint '{}' has ground as its child; reversed joints are not supported",
                    j.name
                )));
            }
            if let Some(other) = producer[j.child.body] {
                return Err(Error::Invalid(format!(
                    "body '{}' is the child of two joints ('{}' and '{}'); closed loops are not supported",
                    model.bodies[j.child.body].name, model.joints[other].name, j.name
                )));
            }
            producer[j.child.body] = Some(ji);
        }
        // Topological order: repeatedly emit joints whose parent is known.
        let mut known = vec![false; nb];
        known[0] = true;
        let mut order = Vec::with_capacity(model.joints.len());
        let mut done = vec![false; model.joints.len()];
        loop {
            let mut progress = false;
            for (ji, j) in model.joints.iter().enumerate() {
                if !done[ji] && known[j.parent.body] {
                    done[ji] = true;
                    known[j.child.body] = true;
                    order.push(ji);
                    progress = true;
                }
            }
            if !progress {
                break;
            }
        }
        if let Some(ji) = done.iter().position(|d| !d) {
            return Err(Error::Invalid(format!(
                "joint '{}' is not connected to ground through other joints (kinematic loop or orphan chain)",
                model.joints[ji].name
            )));
        }
        if let Some(b) = (1..nb).find(|&b| !known[b]) {
            return Err(Error::Invalid(format!(
                "body '{}' has no joint connecting it to the model",
                model.bodies[b].name
            )));
        }
        let mut joints = Vec::with_capacity(order.len());
        let mut body_op = vec![None; nb];
        for &ji in &order {
            let j = &model.joints[ji];
            body_op[j.child.body] = Some(joints.len());
            joints.push(JointOp {
                joint: ji,
                parent_body: j.parent.body,
                child_body: j.child.body,
                parent_offset: frame_transform(&j.parent),
                child_offset_inv: frame_transform(&j.child).inverse(),
                axes: joint_axes(model, j)?,
            });
        }
        // Couplers in dependency order (a coupler whose independent coordinate is
        // another coupler's dependent comes after it).
        let active: Vec<_> = model.couplers.iter().filter(|c| c.enforced).collect();
        let mut placed = vec![false; active.len()];
        let mut couplers = Vec::with_capacity(active.len());
        while couplers.len() < active.len() {
            let mut progress = false;
            for (i, c) in active.iter().enumerate() {
                let waits = active
                    .iter()
                    .enumerate()
                    .any(|(k, o)| !placed[k] && k != i && o.dependent == c.independent);
                if !placed[i] && !waits {
                    placed[i] = true;
                    couplers.push(CouplerOp {
                        independent: c.independent,
                        dependent: c.dependent,
                        scale: c.scale_factor,
                        function: c.function.clone(),
                    });
                    progress = true;
                }
            }
            if !progress {
                return Err(Error::Invalid("coordinate coupler constraints form a cycle".into()));
            }
        }
        let markers = model
            .markers
            .iter()
            .map(|m| (m.frame.body, frame_transform(&m.frame).apply(m.location)))
            .collect();
        Ok(KinematicProgram {
            n_bodies: nb,
            n_coordinates: model.coordinates.len(),
            couplers,
            joints,
            markers,
            body_op,
            locked: model
                .coordinates
                .iter()
                .enumerate()
                .filter(|(_, c)| c.locked)
                .map(|(i, c)| (i, c.default_value))
                .collect(),
        })
    }

    /// Makes `q` what OpenSim would hold after setting it: locked coordinates
    /// back at their locked value, then every coupled coordinate from its
    /// independent one.
    pub fn apply_couplers(&self, q: &mut [f64]) {
        for &(i, v) in &self.locked {
            q[i] = v;
        }
        for c in &self.couplers {
            q[c.dependent] = c.scale * c.function.value(q[c.independent]);
        }
    }

    fn check_len(&self, q: &[f64]) -> Result<()> {
        if q.len() != self.n_coordinates {
            return Err(Error::Invalid(format!(
                "{} coordinate values given; the model has {}",
                q.len(),
                self.n_coordinates
            )));
        }
        Ok(())
    }

    /// `X_FM(q)` of one op and the M origin offset.
    fn mobilizer(&self, op: &JointOp, q: &[f64]) -> Transform {
        let mut x = Transform::IDENTITY;
        for ax in &op.axes {
            let s = ax.function.value(ax.coordinate.map_or(0.0, |c| q[c]));
            match ax.kind {
                AxisKind::Rotation => x.r = mat_mul(&x.r, &axis_angle(ax.axis, s)),
                AxisKind::Translation => x.p = add(x.p, [s * ax.axis[0], s * ax.axis[1], s * ax.axis[2]]),
            }
        }
        x
    }

    /// Forward kinematics at `q` (couplers applied to a copy of `q` first).
    pub fn pose(&self, q: &[f64]) -> Result<Pose> {
        let mut pose = Pose::default();
        self.pose_into(q, &mut pose)?;
        Ok(pose)
    }

    /// [`KinematicProgram::pose`] into `pose`, whose vectors are reused: a
    /// caller posing many frames (a benchmark, a batch) allocates nothing per
    /// frame once they have grown to the model's sizes.
    pub fn pose_into(&self, q: &[f64], pose: &mut Pose) -> Result<()> {
        self.check_len(q)?;
        pose.q.clear();
        pose.q.extend_from_slice(q);
        self.apply_couplers(&mut pose.q);
        pose.bodies.clear();
        pose.bodies.resize(self.n_bodies, Transform::IDENTITY);
        pose.joint_centres.clear();
        pose.joint_centres.resize(self.joints.len(), [0.0; 3]);
        let (q, bodies, centres) = (&pose.q, &mut pose.bodies, &mut pose.joint_centres);
        for op in &self.joints {
            let xgf = bodies[op.parent_body].compose(&op.parent_offset);
            let xgm = xgf.compose(&self.mobilizer(op, q));
            centres[op.joint] = xgm.p;
            bodies[op.child_body] = xgm.compose(&op.child_offset_inv);
        }
        pose.markers.clear();
        pose.markers
            .extend(self.markers.iter().map(|(b, loc)| bodies[*b].apply(*loc)));
        Ok(())
    }

    /// Marker positions and their total derivatives with respect to the
    /// coordinates: `jac[m][k]` is d(marker m)/d(q_k) (3-vector). Couplers are
    /// folded in by the chain rule, so dependent coordinates' columns are zero
    /// and independent ones carry `∂p/∂q_dep · scale · f'(q_ind)`; locked
    /// coordinates' columns are zero (their value is ignored).
    pub fn marker_jacobian(&self, q: &[f64]) -> Result<(Vec<[f64; 3]>, MarkerJacobian)> {
        let all: Vec<usize> = (0..self.markers.len()).collect();
        self.markers_jacobian(q, &all)
    }

    /// [`KinematicProgram::marker_jacobian`] for the markers `which` only (in
    /// that order), so that IK evaluates no marker without a task.
    pub fn markers_jacobian(&self, q: &[f64], which: &[usize]) -> Result<(Vec<[f64; 3]>, MarkerJacobian)> {
        self.check_len(q)?;
        if let Some(&m) = which.iter().find(|&&m| m >= self.markers.len()) {
            return Err(Error::Invalid(format!(
                "marker {m} requested; the model has {}",
                self.markers.len()
            )));
        }
        let mut q = q.to_vec();
        self.apply_couplers(&mut q);
        let n = self.n_coordinates;
        let mut bodies = vec![Transform::IDENTITY; self.n_bodies];
        // Per op: list of (coordinate, kind, world axis, df/dq) and the M origin.
        let mut axis_info: Vec<Vec<AxisDerivative>> = vec![Vec::new(); self.joints.len()];
        let mut m_origin = vec![[0.0; 3]; self.joints.len()];
        for (oi, op) in self.joints.iter().enumerate() {
            let xgf = bodies[op.parent_body].compose(&op.parent_offset);
            // Same arithmetic as `pose`, so positions agree to the last bit.
            let xgm = xgf.compose(&self.mobilizer(op, &q));
            let mut r = xgf.r;
            for ax in &op.axes {
                let x = ax.coordinate.map_or(0.0, |c| q[c]);
                let (s, ds) = ax.function.value_and_derivative(x);
                match ax.kind {
                    AxisKind::Rotation => {
                        if let Some(c) = ax.coordinate {
                            axis_info[oi].push((c, AxisKind::Rotation, mat_vec(&r, ax.axis), ds));
                        }
                        r = mat_mul(&r, &axis_angle(ax.axis, s));
                    }
                    AxisKind::Translation => {
                        if let Some(c) = ax.coordinate {
                            axis_info[oi].push((c, AxisKind::Translation, mat_vec(&xgf.r, ax.axis), ds));
                        }
                    }
                }
            }
            m_origin[oi] = xgm.p;
            bodies[op.child_body] = xgm.compose(&op.child_offset_inv);
        }
        let mut positions = Vec::with_capacity(which.len());
        let mut jac = Vec::with_capacity(which.len());
        for (b, loc) in which.iter().map(|&m| &self.markers[m]) {
            let p = bodies[*b].apply(*loc);
            let mut col = vec![[0.0; 3]; n];
            let mut body = *b;
            while let Some(oi) = self.body_op[body] {
                for &(c, kind, w, ds) in &axis_info[oi] {
                    let d = match kind {
                        AxisKind::Rotation => cross(w, sub(p, m_origin[oi])),
                        AxisKind::Translation => w,
                    };
                    for k in 0..3 {
                        col[c][k] += d[k] * ds;
                    }
                }
                body = self.joints[oi].parent_body;
            }
            for cp in self.couplers.iter().rev() {
                let (_, df) = cp.function.value_and_derivative(q[cp.independent]);
                let dep = col[cp.dependent];
                for k in 0..3 {
                    col[cp.independent][k] += dep[k] * cp.scale * df;
                }
                col[cp.dependent] = [0.0; 3];
            }
            for &(i, _) in &self.locked {
                col[i] = [0.0; 3];
            }
            positions.push(p);
            jac.push(col);
        }
        Ok((positions, jac))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_xyz_is_body_fixed() {
        let t = Transform::from_translation_xyz([0.0; 3], [0.3, -0.2, 0.5]);
        // Body-fixed XYZ = Rx * Ry * Rz: the z axis of the frame, mapped to the
        // parent, is Rx*Ry*ez.
        let ez = t.apply([0.0, 0.0, 1.0]);
        let expect = mat_vec(
            &mat_mul(&axis_angle([1.0, 0.0, 0.0], 0.3), &axis_angle([0.0, 1.0, 0.0], -0.2)),
            [0.0, 0.0, 1.0],
        );
        for k in 0..3 {
            assert!((ez[k] - expect[k]).abs() < 1e-15);
        }
    }

    #[test]
    fn inverse_composes_to_identity() {
        let t = Transform::from_translation_xyz([0.1, -0.4, 2.0], [1.3, -0.2, 0.5]);
        let i = t.compose(&t.inverse());
        for a in 0..3 {
            assert!(i.p[a].abs() < 1e-15);
            for b in 0..3 {
                let e = if a == b { 1.0 } else { 0.0 };
                assert!((i.r[a][b] - e).abs() < 1e-15);
            }
        }
    }

    fn all_joints() -> Model {
        let text = include_str!("../../tests/data/all_joints.osim");
        crate::formats::osim::parse_osim(text, std::path::Path::new("all_joints.osim")).unwrap()
    }

    fn joint(m: &Model, name: &str) -> usize {
        m.joints.iter().position(|j| j.name == name).unwrap()
    }

    fn custom_axes(m: &mut Model, j: usize) -> &mut [super::super::model::TransformAxis; 6] {
        match &mut m.joints[j].kind {
            JointKind::Custom(a) => a.as_mut(),
            k => panic!("{} is not a CustomJoint", k.type_name()),
        }
    }

    fn error(m: &Model) -> String {
        KinematicProgram::new(m).unwrap_err().to_string()
    }

    #[test]
    fn models_that_are_not_trees_rooted_at_ground_are_errors() {
        let base = all_joints();
        let (free, ball) = (joint(&base, "free"), joint(&base, "ball"));
        let mut m = base.clone();
        m.joints[free].child.body = 0;
        assert!(
            error(&m).contains("joint 'free' has ground as its child"),
            "{}",
            error(&m)
        );
        let mut m = base.clone();
        m.joints[ball].child.body = m.joints[free].child.body;
        let e = error(&m);
        assert!(
            e.contains("body 'b1' is the child of two joints ('free' and 'ball')"),
            "{e}"
        );
        // free hangs from b2, which ball hangs from b1: a loop nothing connects to ground.
        let mut m = base.clone();
        m.joints[free].parent.body = m.joints[ball].child.body;
        let e = error(&m);
        assert!(e.contains("joint 'free' is not connected to ground"), "{e}");
        let mut m = base.clone();
        m.bodies.push(m.bodies[1].clone());
        m.bodies.last_mut().unwrap().name = "b11".into();
        let e = error(&m);
        assert!(e.contains("body 'b11' has no joint connecting it to the model"), "{e}");
    }

    #[test]
    fn couplers_run_in_dependency_order_and_cycles_are_errors() {
        let base = all_joints();
        let c = |n: &str| base.coordinate_index(n).unwrap();
        // cc1 drives c4 from c3, cc2 drives c5 from c4: listed backwards,
        // cc1 must still come first.
        let p = KinematicProgram::new(&base).unwrap();
        let mut m = base.clone();
        m.couplers.reverse();
        let r = KinematicProgram::new(&m).unwrap();
        let deps = |p: &KinematicProgram| p.couplers.iter().map(|k| k.dependent).collect::<Vec<_>>();
        assert_eq!(deps(&p), [c("c4"), c("c5")]);
        assert_eq!(deps(&r), [c("c4"), c("c5")]);
        let mut q = vec![0.1; base.coordinates.len()];
        q[c("c3")] = 0.35;
        assert_eq!(p.pose(&q).unwrap(), r.pose(&q).unwrap());
        let mut qa = q.clone();
        p.apply_couplers(&mut qa);
        let c4 = 0.7 * base.couplers[0].function.value(0.35);
        assert_eq!(qa[c("c4")], c4);
        assert_eq!(qa[c("c5")], 1.3 * base.couplers[1].function.value(c4));
        // A coupler that is not enforced is not applied.
        let mut m = base.clone();
        m.couplers[1].enforced = false;
        let p1 = KinematicProgram::new(&m).unwrap();
        assert_eq!(deps(&p1), [c("c4")]);
        // c5 → c3 closes the chain into a cycle.
        let mut m = base.clone();
        let mut back = m.couplers[0].clone();
        (back.independent, back.dependent) = (c("c5"), c("c3"));
        m.couplers.push(back);
        assert!(
            error(&m).contains("coordinate coupler constraints form a cycle"),
            "{}",
            error(&m)
        );
    }

    #[test]
    fn joints_fk_cannot_evaluate_are_errors_naming_them() {
        let base = all_joints();
        let (pin, custom) = (joint(&base, "pin"), joint(&base, "custom1"));
        let mut m = base.clone();
        m.joints[pin].coordinates.push(0);
        assert!(
            error(&m).contains("joint 'pin' (PinJoint) has 2 coordinates; expected 1"),
            "{}",
            error(&m)
        );
        for bad in [[0.0; 3], [f64::NAN, 1.0, 0.0], [f64::INFINITY, 0.0, 0.0]] {
            let mut m = base.clone();
            custom_axes(&mut m, custom)[1].axis = bad;
            assert!(
                error(&m).contains("joint 'custom1': transform axis 2 is zero or not finite"),
                "{bad:?}: {}",
                error(&m)
            );
        }
        let mut m = base.clone();
        custom_axes(&mut m, custom)[0].coordinates = vec!["nope".into()];
        assert!(
            error(&m).contains("joint 'custom1': transform axis names unknown coordinate 'nope'"),
            "{}",
            error(&m)
        );
        let mut m = base.clone();
        custom_axes(&mut m, custom)[0].coordinates = vec!["c1".into(), "c2".into()];
        assert!(
            error(&m).contains("driven by 2 coordinates; only one is supported"),
            "{}",
            error(&m)
        );
        let mut m = base.clone();
        custom_axes(&mut m, custom)[0].coordinates.clear();
        assert!(
            error(&m).contains("joint 'custom1': transform axis 1 has no coordinate but a non-constant SimmSpline"),
            "{}",
            error(&m)
        );
        // Axes are normalised; the first three rotate, the last three translate.
        let mut m = base.clone();
        custom_axes(&mut m, custom)[3].axis = [3.0, 0.0, 4.0];
        let p = KinematicProgram::new(&m).unwrap();
        let op = p.joints.iter().find(|o| o.joint == custom).unwrap();
        let kinds: Vec<AxisKind> = op.axes.iter().map(|a| a.kind).collect();
        assert_eq!(kinds[..3], [AxisKind::Rotation; 3]);
        assert_eq!(kinds[3..], [AxisKind::Translation; 3]);
        assert_eq!(op.axes[3].axis, [0.6, 0.0, 0.8]);
        let n = op.axes[0].axis;
        assert!(
            (n[0] - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-15 && n[0] == n[1] && n[2] == 0.0,
            "{n:?}"
        );
    }

    #[test]
    fn wrong_lengths_and_marker_indices_are_errors() {
        let m = all_joints();
        let p = KinematicProgram::new(&m).unwrap();
        let n = m.coordinates.len();
        let e = p.pose(&vec![0.0; n - 1]).unwrap_err().to_string();
        assert!(
            e.contains(&format!("{} coordinate values given; the model has {n}", n - 1)),
            "{e}"
        );
        assert!(p.marker_jacobian(&vec![0.0; n + 1]).is_err());
        let k = p.markers.len();
        let q = m.default_coordinates();
        let last = p.markers_jacobian(&q, &[k - 1]).unwrap();
        assert_eq!(last.0.len(), 1);
        let e = p.markers_jacobian(&q, &[0, k]).unwrap_err().to_string();
        assert!(e.contains(&format!("marker {k} requested; the model has {k}")), "{e}");
        // Posing into a used pose gives what a fresh one does.
        let mut reused = p.pose(&vec![0.3; n]).unwrap();
        p.pose_into(&q, &mut reused).unwrap();
        assert_eq!(reused, p.pose(&q).unwrap());
        let (pos, jac) = p.marker_jacobian(&q).unwrap();
        assert_eq!(pos, reused.markers);
        assert_eq!((jac.len(), jac[0].len()), (k, n));
    }
}
