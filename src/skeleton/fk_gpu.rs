//! Batched forward kinematics of an OpenSim model on the device
//! (glsl/skeleton_fk.comp): every body's ground transform, every marker and
//! every joint centre for F frames of coordinates at once.
//!
//! The pass interprets the [`KinematicProgram`] the f64 path evaluates
//! (`skeleton::fk`), flattened here into a table: locks, slot functions
//! (couplers in dependency order, then every axis whose function is neither
//! Constant nor LinearFunction), joint ops in topological order, markers, and
//! every function as per-interval polynomial pieces computed in f64 from the
//! very coefficients the CPU evaluates (SIMM and natural cubic splines,
//! piecewise linear/constant, GCV splines expanded from their natural form,
//! polynomials as one knot). Multiplier and coupler scale factors are folded
//! into the coefficients, so the device evaluates one kind of function and
//! has no recursion; the joint ops see only `a·q + b` axes. Axes whose
//! function is the constant 0 are left out: they are exact identities, so no
//! bit of the result changes.
//!
//! Locked and coupled coordinates, and the non-linear axes, get a slot in the
//! `derived` output (what a Jacobian pass needs to chain couplers); every
//! other coordinate is read from the input as given. Layout choices were
//! measured on lavapipe: see the comment at the top of the shader.
//!
//! One invocation evaluates four consecutive frames, so that each program entry
//! it fetches serves four frames, and per-frame scalars (coordinates, slots)
//! are stored per group of four as one vec4. The outputs stay on the device in
//! an [`FkBatch`] (storage buffers a later pass binds directly, e.g. the IK
//! residuals) and are read back only on request.

use crate::gpu::shaders::{rw, tex, PassDecl};
use crate::gpu::{Bind, Buffer, ComputePipeline, Context, TexelView, Timer};
use crate::skeleton::fk::{AxisKind, KinematicProgram, Transform};
use crate::skeleton::functions::Function;
use crate::{Error, Result};
use ash::vk;

/// The interface of the pass, checked against the SPIR-V by a test.
pub mod decls {
    use super::*;
    /// glsl/skeleton_fk.comp
    pub const SKELETON_FK: PassDecl = PassDecl {
        shader: "skeleton_fk.comp",
        bindings: &[tex(0), tex(1), tex(2), rw(3), rw(4), rw(5), rw(6), rw(7), rw(8)],
        push_constant_size: 4,
        local_size_x: 8,
    };
    /// Every pass of this module.
    pub const ALL: [PassDecl; 1] = [SKELETON_FK];
}

/// Entries per joint op: header, X_PF (3 rows), X_MC (3 rows), 6 axes of two
/// entries, markers.
const OP_SLOTS: usize = 20;
/// Coordinates (and derived slots) a source can name: 29 bits of an axis's
/// packed word (flag, derived bit, index).
const MAX_COORDINATES: usize = 0x1FFF_FFFF;

/// The shader's `K`: consecutive frames one invocation evaluates, so that each
/// program entry it fetches serves K frames, and whose per-frame scalars
/// (coordinates, derived slots) share one vec4.
const GROUP: usize = 4;

/// Where value `i` of frame `f` lies in a grouped `[F/4, stride]` vec4 array.
fn grouped(f: usize, i: usize, stride: usize) -> usize {
    ((f / GROUP) * stride + i) * GROUP + f % GROUP
}

/// Register slots the shader keeps for parent bodies (`S0`–`S2`).
const PARENT_SLOTS: usize = 3;

/// Where each joint op (given as (parent body, child body) in program order)
/// finds its parent's transform, and which slot its child goes to: the
/// shader's `from` (0 ground, 1 the last body produced, 2 + s slot s, 15 the
/// output buffer) and `keep` (0 none, 1 + s slot s). A body that a later op
/// names as its parent, other than right after it, takes a slot that is free
/// from its creation to its last such use (a slot read and refilled by the same
/// op is free for it: the read comes first); with none free it is read back
/// from memory, which is always correct and only slower.
fn parent_sources(ops: &[(usize, usize)]) -> Vec<(u32, u32)> {
    let mut out: Vec<(u32, u32)> = vec![(15, 0); ops.len()];
    let mut last_use: Vec<Option<usize>> = Vec::new();
    for (j, &(parent, _)) in ops.iter().enumerate() {
        if parent == 0 {
            out[j].0 = 0;
        } else if j > 0 && ops[j - 1].1 == parent {
            out[j].0 = 1;
        } else {
            if last_use.len() <= parent {
                last_use.resize(parent + 1, None);
            }
            last_use[parent] = Some(j);
        }
    }
    let mut free_at = [0usize; PARENT_SLOTS];
    for (i, &(_, child)) in ops.iter().enumerate() {
        let Some(end) = last_use.get(child).copied().flatten() else {
            continue;
        };
        let Some(slot) = (0..PARENT_SLOTS).find(|&s| free_at[s] <= i) else {
            continue;
        };
        free_at[slot] = end;
        out[i].1 = 1 + slot as u32;
        for j in i + 1..=end {
            if ops[j].0 == child && out[j].0 == 15 {
                out[j].0 = 2 + slot as u32;
            }
        }
    }
    out
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Push {
    num_frames: u32,
}

/// One coordinate function as the device evaluates it: every kind as
/// polynomial pieces between knots, so that the shader has one evaluation path
/// (lavapipe runs every path of a shader, taken or not).
///
/// Knots `x`, and `x.len() + 1` pieces of `degree + 1` coefficients each
/// (lowest first) in `t − origin`: piece 0 for `t ≤ x₀` (origin `x₀`), piece
/// `k + 1` on `[x_k, x_k+1]` (origin `x_k`), the last for `t ≥ x_{n−1}` (origin
/// `x_{n−1}`). Constant, LinearFunction and PolynomialFunction are one knot at
/// 0 with the same polynomial on both sides, evaluated by Horner's rule from
/// the highest coefficient as OpenSim does (for finite arguments OpenSim's
/// Horner from 0 gives the same bits).
#[derive(Debug, Clone, PartialEq)]
pub struct FlatFunction {
    /// Knots, strictly increasing.
    pub x: Vec<f64>,
    /// Polynomial degree of every piece.
    pub degree: usize,
    /// `(x.len() + 1) * (degree + 1)` coefficients.
    pub coefficients: Vec<f64>,
    /// Per knot: exactly on it, take the piece to its right. On an inner knot
    /// a continuous function takes the left piece (either gives the knot's
    /// value); a piecewise constant one takes the interval SIMM's binary search
    /// finds there, as OpenSim does, which may be either.
    pub right_at_knot: Vec<bool>,
    /// A NaN argument gives NaN even where the pieces would not propagate it:
    /// OpenSim's PiecewiseConstantFunction, and PolynomialFunction, whose
    /// Horner's rule starts from 0 (`0·NaN`). Constant ignores its argument.
    pub nan_gives_nan: bool,
}

/// Per knot: whether SIMM's binary search, exactly on that inner knot, takes
/// the interval to its right.
fn simm_right_at_knots(x: &[f64]) -> Vec<bool> {
    let n = x.len();
    (0..n)
        .map(|j| j > 0 && j + 1 < n && crate::skeleton::functions::simm_interval(x, x[j]) == j)
        .collect()
}

/// `(a, b, reads its argument)` when `scale · f` is `a·t + b`: Constant (which
/// never reads its argument, so a NaN coordinate still gives the value) and
/// LinearFunction, under any multipliers. The joint ops evaluate these inline.
fn linear_form(f: &Function, scale: f64) -> Option<(f64, f64, bool)> {
    match f {
        Function::Constant(v) => Some((0.0, scale * v, false)),
        Function::Linear { slope, intercept } => Some((scale * slope, scale * intercept, true)),
        Function::Multiplier { scale: s, inner } => linear_form(inner, scale * s),
        _ => None,
    }
}

fn binomial(n: usize, k: usize) -> f64 {
    (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
}

impl FlatFunction {
    /// `scale · f` in the device's form. Multipliers nest by multiplying their
    /// scales; every other kind is linear in its coefficients.
    pub fn new(f: &Function, scale: f64) -> Result<FlatFunction> {
        // One knot at 0, the same polynomial (lowest coefficient first) on both sides.
        let polynomial = |lowest_first: Vec<f64>, nan_gives_nan: bool| {
            let c = if lowest_first.is_empty() {
                vec![0.0]
            } else {
                lowest_first
            };
            FlatFunction {
                x: vec![0.0],
                degree: c.len() - 1,
                coefficients: [c.clone(), c].concat(),
                right_at_knot: vec![false],
                nan_gives_nan,
            }
        };
        let pieces = |x: &Vec<f64>, degree: usize, coefficients: Vec<f64>| FlatFunction {
            x: x.clone(),
            degree,
            coefficients,
            right_at_knot: vec![false; x.len()],
            nan_gives_nan: false,
        };
        Ok(match f {
            Function::Constant(v) => polynomial(vec![scale * v], false),
            Function::Linear { slope, intercept } => polynomial(vec![scale * intercept, scale * slope], false),
            Function::Polynomial(c) => polynomial(c.iter().rev().map(|a| scale * a).collect(), !c.is_empty()),
            Function::Multiplier { scale: s, inner } => FlatFunction::new(inner, scale * s)?,
            Function::SimmSpline(s) | Function::PiecewiseLinear(s) => {
                let (b, c, d) = s.coefficients();
                let (x, y) = (&s.x, &s.y);
                let n = x.len();
                let degree = if matches!(f, Function::SimmSpline(_)) { 3 } else { 1 };
                let mut coefficients = Vec::with_capacity((n + 1) * (degree + 1));
                let mut push = |cs: [f64; 4]| coefficients.extend(cs[..=degree].iter().map(|v| scale * v));
                // Outside the knots OpenSim extrapolates linearly with the end slopes.
                push([y[0], b[0], 0.0, 0.0]);
                for k in 0..n - 1 {
                    push([y[k], b[k], c[k], d[k]]);
                }
                push([y[n - 1], b[n - 1], 0.0, 0.0]);
                // On a knot the value is the same either side; the derivative (the
                // Jacobian pass's) is the side SIMM's search takes, as on the CPU.
                FlatFunction {
                    right_at_knot: simm_right_at_knots(x),
                    ..pieces(x, degree, coefficients)
                }
            }
            Function::PiecewiseConstant { x, y } => {
                if x.is_empty() || x.len() != y.len() {
                    return Err(Error::Invalid(format!(
                        "PiecewiseConstantFunction with {} x and {} y values cannot be evaluated on the device",
                        x.len(),
                        y.len()
                    )));
                }
                let n = x.len();
                let mut coefficients = vec![scale * y[0]];
                coefficients.extend(y[..n - 1].iter().map(|v| scale * v));
                coefficients.push(scale * y[n - 1]);
                FlatFunction {
                    right_at_knot: simm_right_at_knots(x),
                    nan_gives_nan: true,
                    ..pieces(x, 0, coefficients)
                }
            }
            Function::GcvSpline(g) => {
                // s(u) = Σ_j a_j u^j + Σ_i w_i |u − u_i|^p, u = (t − centre)/scale. Between
                // two knots (and beyond the ends) each |u − u_i|^p is ±(u − u_i)^p with a
                // fixed sign, so s is a polynomial of degree p there: expand it about the
                // piece's origin u_o and convert to powers of dx = t − x_o = σ·(u − u_o).
                let (centre, sigma, poly, w) = g.natural_form();
                let x = &g.x;
                let n = x.len();
                let p = 2 * g.half_order - 1;
                let u: Vec<f64> = x.iter().map(|v| (v - centre) / sigma).collect();
                let mut coefficients = Vec::with_capacity((n + 1) * (p + 1));
                for piece in 0..=n {
                    let (origin, left_of) = match piece {
                        0 => (0, 0),
                        k if k == n => (n - 1, n),
                        k => (k - 1, k),
                    };
                    // Knots i < left_of lie left of the piece (sign +), the others right (sign −).
                    let uo = u[origin];
                    let mut e = vec![0.0; p + 1];
                    for (k, a) in poly.iter().enumerate() {
                        for (j, ej) in e.iter_mut().enumerate().take(k + 1) {
                            *ej += a * binomial(k, j) * uo.powi((k - j) as i32);
                        }
                    }
                    for (i, wi) in w.iter().enumerate() {
                        let sign = if i < left_of { 1.0 } else { -1.0 };
                        for (j, ej) in e.iter_mut().enumerate() {
                            *ej += sign * wi * binomial(p, j) * (uo - u[i]).powi((p - j) as i32);
                        }
                    }
                    coefficients.extend(e.iter().enumerate().map(|(j, ej)| scale * ej / sigma.powi(j as i32)));
                }
                pieces(x, p, coefficients)
            }
        })
    }

    /// The value at `t`, computed in f64 exactly the way the shader computes it
    /// in f32 (so the flattening can be tested without a device), except at
    /// t = ±∞: there the shader's zero padding above the function's degree
    /// gives 0·∞ = NaN.
    pub fn value(&self, t: f64) -> f64 {
        let (x, n, d) = (&self.x, self.x.len(), self.degree);
        let (piece, origin) = if t <= x[0] {
            (0, x[0])
        } else if t >= x[n - 1] {
            (n, x[n - 1])
        } else {
            // Inner knots below t, or on t where the knot says right.
            let k = (1..n - 1)
                .filter(|&i| t > x[i] || (self.right_at_knot[i] && t == x[i]))
                .count();
            (k + 1, x[k])
        };
        if self.nan_gives_nan && t.is_nan() {
            return t;
        }
        let cs = &self.coefficients[piece * (d + 1)..(piece + 1) * (d + 1)];
        let dx = t - origin;
        cs[..d].iter().rev().fold(cs[d], |v, a| v * dx + a)
    }
}

/// The program in the layout glsl/skeleton_fk.comp reads (its header comment).
#[derive(Debug, Clone)]
pub struct FlatProgram {
    /// The program texel buffer, `uvec4` entries (floats as their bits).
    pub entries: Vec<[u32; 4]>,
    /// Spline knots and piece coefficients (the texel buffer), f32.
    pub pieces: Vec<f32>,
    /// Specialisation constants: coordinates (≥ 1), bodies, joints, marker slots,
    /// locks, slot functions, functions, derived slots (≥ 1), whether the pass
    /// writes the Jacobian data (0 here; [`SkeletonFk::with_jacobian`] sets
    /// it), and the most inner knots and the highest degree of any function
    /// (the shader unrolls its knot search and Horner's rule to them).
    pub spec: [u32; 11],
    /// The coordinate each of the first derived slots holds (locked or coupled
    /// coordinates).
    pub derived: Vec<usize>,
    /// Derived slots in all: `derived`, then one per axis whose function is
    /// neither constant nor linear (its value, evaluated once per frame before
    /// the joint ops, which then see only linear axes).
    pub n_slots: usize,
    /// Per joint op, the index in [`JointOp::axes`](crate::skeleton::fk::JointOp)
    /// of each axis slot the pass evaluates (constant-zero axes are left out,
    /// and rotations come before translations, so slots and axes differ): how a
    /// Jacobian pass finds an axis's output.
    pub axis_slots: Vec<Vec<usize>>,
    /// Each model marker's output slot: the pass stores markers by body, two
    /// at a time, each body's padded to an even count (spec\[3\] slots a frame).
    pub marker_slots: Vec<u32>,
}

fn transform_rows(t: &Transform) -> [[u32; 4]; 3] {
    let row = |r: usize| {
        [
            (t.r[r][0] as f32).to_bits(),
            (t.r[r][1] as f32).to_bits(),
            (t.r[r][2] as f32).to_bits(),
            (t.p[r] as f32).to_bits(),
        ]
    };
    [row(0), row(1), row(2)]
}

fn bits3(v: [f64; 3]) -> [u32; 3] {
    [
        (v[0] as f32).to_bits(),
        (v[1] as f32).to_bits(),
        (v[2] as f32).to_bits(),
    ]
}

impl FlatProgram {
    /// Flattens `prog`. Fails, naming the limit, when the model does not fit
    /// the shader's packed indices.
    pub fn new(prog: &KinematicProgram) -> Result<FlatProgram> {
        if prog.n_coordinates > MAX_COORDINATES {
            return Err(Error::Invalid(format!(
                "{} coordinates; the GPU FK pass holds at most {MAX_COORDINATES}",
                prog.n_coordinates
            )));
        }
        let mut funcs: Vec<FlatFunction> = Vec::new();
        let mut add = |f: &Function, scale: f64| -> Result<u32> {
            funcs.push(FlatFunction::new(f, scale)?);
            Ok((funcs.len() - 1) as u32)
        };
        // Markers grouped by body (stable, so each body's keep model order): the
        // pass writes a body's markers right after computing its transform, two
        // at a time, so each body's list is padded to an even length. Entry i
        // of the list is output slot i.
        let mut marker_list: Vec<Option<usize>> = Vec::with_capacity(prog.markers.len() + prog.n_bodies);
        let mut ranges = vec![[0u32; 4]; prog.n_bodies.max(1)];
        for (body, r) in ranges.iter_mut().enumerate() {
            let first = marker_list.len();
            marker_list.extend((0..prog.markers.len()).filter(|&m| prog.markers[m].0 == body).map(Some));
            if (marker_list.len() - first) % 2 == 1 {
                marker_list.push(None);
            }
            *r = [first as u32, (marker_list.len() - first) as u32, 0, 0];
        }
        let mut marker_slots = vec![0u32; prog.markers.len()];
        for (slot, m) in marker_list.iter().enumerate() {
            if let Some(m) = m {
                marker_slots[*m] = slot as u32;
            }
        }
        let range = |body: usize| ranges[body];
        // Locked and coupled coordinates get a derived slot; the others are read
        // from the input as given.
        let mut derived: Vec<usize> = Vec::new();
        let mut slot_of: Vec<Option<u32>> = vec![None; prog.n_coordinates];
        for c in prog
            .locked
            .iter()
            .map(|l| l.0)
            .chain(prog.couplers.iter().map(|c| c.dependent))
        {
            if slot_of[c].is_none() {
                slot_of[c] = Some(derived.len() as u32);
                derived.push(c);
            }
        }
        let source = |c: usize| slot_of[c].map_or((c as u32) << 1, |s| (s << 1) | 1);
        let mut entries: Vec<[u32; 4]> = vec![range(0)];
        let mut axis_slots = Vec::with_capacity(prog.joints.len());
        for &(c, v) in &prog.locked {
            entries.push([slot_of[c].unwrap_or(0), (v as f32).to_bits(), 0, 0]);
        }
        for cp in &prog.couplers {
            let fi = add(&cp.function, cp.scale)?;
            let slot = slot_of[cp.dependent].unwrap_or(0);
            // A coupled independent coordinate was produced by an earlier coupler
            // (dependency order), a locked one by the locks: both read their slot.
            entries.push([source(cp.independent), slot, fi, 0]);
        }
        // The joint ops see linear axes only: an axis with any other function
        // gets a slot of its own, filled by the slot loop after the couplers.
        let mut n_slots = derived.len();
        let mut ops: Vec<[u32; 4]> = Vec::with_capacity(OP_SLOTS * prog.joints.len());
        let pairs: Vec<(usize, usize)> = prog.joints.iter().map(|o| (o.parent_body, o.child_body)).collect();
        for (op, (from, keep)) in prog.joints.iter().zip(parent_sources(&pairs)) {
            if op.axes.len() > 6 {
                return Err(Error::Invalid(format!(
                    "joint {} has {} mobilizer axes; at most 6",
                    op.joint,
                    op.axes.len()
                )));
            }
            // An axis whose function is Constant 0 is an exact identity (R(0, â)
            // has entries exactly 0 and 1; 0·â adds exact zeros), whatever the
            // coordinate, even NaN (a Constant never reads it): skipping it
            // changes no bit. CustomJoints have many. (A zero polynomial does
            // read it: 0·NaN is NaN, so it stays.)
            // Rotations keep their order; translations, which commute, follow them.
            let kept = |kind: AxisKind| {
                (0..op.axes.len()).filter(move |&i| {
                    op.axes[i].kind == kind && linear_form(&op.axes[i].function, 1.0) != Some((0.0, 0.0, false))
                })
            };
            let mut order: Vec<usize> = kept(AxisKind::Rotation).collect();
            let n_rot = order.len();
            order.extend(kept(AxisKind::Translation));
            ops.push([
                op.parent_body as u32,
                op.child_body as u32,
                (n_rot | (order.len() - n_rot) << 4) as u32 | from << 8 | keep << 12,
                op.joint as u32,
            ]);
            ops.extend(transform_rows(&op.parent_offset));
            ops.extend(transform_rows(&op.child_offset_inv));
            for a in 0..6 {
                let Some(ax) = order.get(a).map(|&i| &op.axes[i]) else {
                    ops.extend([[0; 4]; 2]);
                    continue;
                };
                // (source word, a, b): the value is a·q[source] + b.
                let (src, a, b) = match (linear_form(&ax.function, 1.0), ax.coordinate) {
                    (Some((a, b, true)), Some(q)) => (2 | (source(q) << 2), a, b),
                    (Some((_, b, _)), _) => (0, 0.0, b),
                    (None, Some(q)) => {
                        let fi = add(&ax.function, 1.0)?;
                        if n_slots >= MAX_COORDINATES {
                            return Err(Error::Invalid(format!(
                                "{} coordinates and coordinate functions; the GPU FK pass holds at most \
                                 {MAX_COORDINATES}",
                                n_slots + 1
                            )));
                        }
                        entries.push([source(q), n_slots as u32, fi, 0]);
                        n_slots += 1;
                        (2 | (((n_slots as u32 - 1) << 1 | 1) << 2), 1.0, 0.0)
                    }
                    // No coordinate: the function's value at 0, once.
                    (None, None) => (0, 0.0, FlatFunction::new(&ax.function, 1.0)?.value(0.0)),
                };
                let [x, y, z] = bits3(ax.axis);
                ops.push([x, y, z, src]);
                ops.push([(a as f32).to_bits(), (b as f32).to_bits(), 0, 0]);
            }
            ops.push(range(op.child_body));
            axis_slots.push(order);
        }
        let n_slot_fns = entries.len() - 1 - prog.locked.len();
        entries.extend(ops);
        for m in &marker_list {
            let [x, y, z] = m.map_or([0; 3], |m| bits3(prog.markers[m].1));
            entries.push([x, y, z, m.map_or(u32::MAX, |m| m as u32)]);
        }
        // Every piece padded to the model's highest degree (the shader's MAXD).
        let max_deg = funcs.iter().map(|f| f.degree).max().unwrap_or(0);
        let max_inner = funcs.iter().map(|f| f.x.len().saturating_sub(2)).max().unwrap_or(0);
        let mut pieces: Vec<f32> = Vec::new();
        let mut headers = Vec::with_capacity(funcs.len());
        for f in &funcs {
            headers.push([
                f.x.len() as u32,
                f.degree as u32,
                pieces.len() as u32,
                f.nan_gives_nan as u32 | ((f.degree == 0) as u32) << 1,
            ]);
            pieces.extend(f.x.iter().map(|&v| v as f32));
            pieces.extend(f.right_at_knot.iter().map(|&r| r as u32 as f32));
            for piece in f.coefficients.chunks_exact(f.degree + 1) {
                pieces.extend(piece.iter().map(|&v| v as f32));
                pieces.extend(std::iter::repeat_n(0.0, max_deg - f.degree));
            }
        }
        entries.extend(headers);
        if pieces.is_empty() {
            pieces.push(0.0);
        }
        debug_assert_eq!(
            entries.len(),
            1 + prog.locked.len() + n_slot_fns + OP_SLOTS * prog.joints.len() + marker_list.len() + funcs.len()
        );
        Ok(FlatProgram {
            entries,
            pieces,
            spec: [
                prog.n_coordinates.max(1) as u32,
                prog.n_bodies as u32,
                prog.joints.len() as u32,
                marker_list.len() as u32,
                prog.locked.len() as u32,
                n_slot_fns as u32,
                funcs.len() as u32,
                n_slots.max(1) as u32,
                0,
                max_inner as u32,
                max_deg as u32,
            ],
            derived,
            n_slots,
            axis_slots,
            marker_slots,
        })
    }
}

/// A model's FK program resident on the device, with its pipeline.
pub struct SkeletonFk {
    pipeline: ComputePipeline,
    pieces_view: TexelView,
    /// Held for the view above (declared after it: fields drop in order).
    _pieces: Buffer,
    program_view: TexelView,
    /// Held for the view above.
    _program: Buffer,
    n_coordinates: usize,
    stride: usize,
    derived: Vec<usize>,
    /// Derived slots per frame ([`FlatProgram::n_slots`], ≥ 1): the stride of `derived`.
    n_slots: usize,
    n_bodies: usize,
    n_joints: usize,
    n_markers: usize,
    /// Marker slots per frame in [`FkBatch::markers`] (even, ≥ 2).
    n_marker_slots: usize,
    marker_slots: Vec<u32>,
    max_frames: usize,
    jacobian: bool,
    axis_slots: Vec<Vec<usize>>,
}

/// A batch's outputs on the host ([`FkBatch::read_into`]), reusable across reads.
#[derive(Debug, Clone, Default)]
pub struct FkOutputs {
    /// `[F × bodies]` ground transforms, three rows `[R | p]` each (ground first).
    pub bodies: Vec<[[f32; 4]; 3]>,
    /// `[F × markers]` positions in ground, model marker order.
    pub markers: Vec<[f32; 3]>,
    /// `[F × joints]` joint centres in ground, model joint order.
    pub centres: Vec<[f32; 3]>,
    /// The device's vec4 points before their w is dropped.
    points: Vec<[f32; 4]>,
    /// The device's marker slots before they are put in model order.
    slots: Vec<[f32; 3]>,
}

/// `count` vec4 points of `buf` as xyz into `out`, through `scratch`.
fn read_points(
    ctx: &Context,
    buf: &Buffer,
    count: usize,
    scratch: &mut Vec<[f32; 4]>,
    out: &mut Vec<[f32; 3]>,
) -> Result<()> {
    buf.read_into(ctx, count, scratch)?;
    out.clear();
    out.extend(scratch.iter().map(|p| [p[0], p[1], p[2]]));
    Ok(())
}

/// [`read_points`] into fresh vectors.
fn read_points_once(ctx: &Context, buf: &Buffer, count: usize) -> Result<Vec<[f32; 3]>> {
    let (mut scratch, mut out) = (Vec::new(), Vec::new());
    read_points(ctx, buf, count, &mut scratch, &mut out)?;
    Ok(out)
}

/// One batch of frames on the device: the coordinates it was given and the
/// outputs of the pass, which stay there until read back. A later pass (IK)
/// can write `coordinates`, bind `markers` and `derived`, and record
/// [`SkeletonFk::record`] in its own command buffer.
pub struct FkBatch<'a> {
    fk: &'a SkeletonFk,
    set: vk::DescriptorSet,
    /// The view of `coordinates` the pass reads; before the buffer (fields drop in order).
    _coordinates_view: TexelView,
    /// Frames evaluated (at most the capacity: [`FkBatch::set_frames`]).
    num_frames: usize,
    capacity: usize,
    /// Input: per group of four frames, one vec4 per coordinate (the four
    /// frames' values), `[⌈F/4⌉, C]` (C ≥ 1: a model without coordinates has a
    /// padding column); [`FkBatch::write_coordinates`] writes that layout.
    pub coordinates: Buffer,
    /// `[F, bodies, 3]` vec4 rows `[R | p]` of every body's ground transform (ground first).
    pub bodies: Buffer,
    /// `[F, marker slots]` xyz positions in ground (f32, no padding), in slot
    /// order ([`SkeletonFk::marker_slot`]); the read functions return model order.
    pub markers: Buffer,
    /// `[F, joints]` vec4 joint centres in ground (w = 1), model joint order.
    pub centres: Buffer,
    /// Per group of four frames, one vec4 per derived slot, `[⌈F/4⌉, slots]`:
    /// the values the pass used for the locked and coupled coordinates
    /// ([`SkeletonFk::derived_coordinates`] says which, as in
    /// [`crate::skeleton::Pose::q`]; every other coordinate is the input's),
    /// then the non-linear axes' values. [`FkBatch::read_derived`] unpacks it.
    pub derived: Buffer,
    /// With [`SkeletonFk::with_jacobian`]: `[F, joints, 6]` vec4 per axis slot
    /// ([`FlatProgram::axis_slots`]) of each op in program order: the axis
    /// in ground and d(axis value)/d(the free coordinate that drives it,
    /// through any couplers). A 16-byte placeholder otherwise.
    pub axes: Buffer,
    /// With [`SkeletonFk::with_jacobian`]: laid out as `derived`, each slot's
    /// derivative along its coupler chain (0 for locked ones). A placeholder
    /// otherwise.
    pub derived_d: Buffer,
    /// GPU milliseconds of the last [`SkeletonFk::run`] with `profile`.
    pub timings: Vec<(String, f64)>,
    timer: Option<Timer>,
}

impl Drop for FkBatch<'_> {
    fn drop(&mut self) {
        self.fk.pipeline.free(&[self.set]);
    }
}

impl SkeletonFk {
    /// Flattens and uploads `prog` and builds the pass, specialised to the
    /// model's sizes so the per-frame arrays have their exact length.
    pub fn new(ctx: &Context, prog: &KinematicProgram) -> Result<SkeletonFk> {
        SkeletonFk::build(ctx, prog, false)
    }

    /// As [`SkeletonFk::new`], and the pass also writes each axis's ground
    /// direction and derivative ([`FkBatch::axes`], [`FkBatch::derived_d`]),
    /// from which a later pass assembles marker Jacobians (IK). A separate
    /// pipeline, so plain FK never pays for those stores.
    pub fn with_jacobian(ctx: &Context, prog: &KinematicProgram) -> Result<SkeletonFk> {
        SkeletonFk::build(ctx, prog, true)
    }

    fn build(ctx: &Context, prog: &KinematicProgram, jacobian: bool) -> Result<SkeletonFk> {
        if !ctx.int64 {
            return Err(Error::Gpu(format!(
                "{} has no shaderInt64, which the GPU FK pass needs; use the CPU path or another device",
                ctx.device_name()
            )));
        }
        let mut flat = FlatProgram::new(prog)?;
        flat.spec[8] = jacobian as u32;
        let limits = &ctx.properties.limits;
        let program = Buffer::from_slice(ctx, "fk_program", &flat.entries)?;
        let program_view = TexelView::new(ctx, &program, vk::Format::R32G32B32A32_UINT)?;
        let pieces = Buffer::from_slice(ctx, "fk_pieces", &flat.pieces)?;
        let pieces_view = TexelView::new(ctx, &pieces, vk::Format::R32_SFLOAT)?;
        let stride = flat.spec[0] as usize;
        let (nb, nj, nm) = (prog.n_bodies, prog.joints.len(), prog.markers.len());
        let nms = (flat.spec[3] as usize).max(2);
        // A batch's coordinates are one texel view (a texel per coordinate and
        // group of four frames), each output one storage binding.
        let by_texels = limits.max_texel_buffer_elements as usize / stride * GROUP;
        let nd = flat.spec[7] as usize;
        let axes_per_frame = if jacobian { 96 * nj } else { 0 };
        let bytes_per_frame = (48 * nb)
            .max(12 * nms)
            .max(16 * nj)
            .max(4 * stride)
            .max(4 * nd)
            .max(axes_per_frame);
        let by_storage = limits.max_storage_buffer_range as usize / bytes_per_frame;
        // Whole groups of four frames: the grouped buffers are rounded up to them.
        let max_frames = (by_texels.min(by_storage) / GROUP * GROUP).max(GROUP);
        let texels = limits.max_texel_buffer_elements as usize;
        if flat.pieces.len() > texels || flat.entries.len() > texels {
            return Err(Error::Gpu(format!(
                "the model's program ({} entries, {} spline coefficients) exceeds the device's texel buffers \
                 ({texels} elements)",
                flat.entries.len(),
                flat.pieces.len()
            )));
        }
        Ok(SkeletonFk {
            pipeline: ComputePipeline::specialized(ctx, decls::SKELETON_FK, &flat.spec)?,
            pieces_view,
            _pieces: pieces,
            program_view,
            _program: program,
            n_coordinates: prog.n_coordinates,
            stride,
            derived: flat.derived.clone(),
            n_slots: nd,
            n_bodies: nb,
            n_joints: nj,
            n_markers: nm,
            n_marker_slots: nms,
            marker_slots: flat.marker_slots,
            max_frames,
            jacobian,
            axis_slots: flat.axis_slots,
        })
    }

    /// Frames one batch can hold on this device (texel-view and storage-binding
    /// sizes); longer
    /// motions are evaluated in several batches.
    pub fn max_frames_per_batch(&self) -> usize {
        self.max_frames
    }

    /// Bodies including ground, as in [`crate::skeleton::Pose::bodies`].
    pub fn num_bodies(&self) -> usize {
        self.n_bodies
    }

    /// Markers per frame.
    pub fn num_markers(&self) -> usize {
        self.n_markers
    }

    /// Marker slots per frame in [`FkBatch::markers`]: its frame stride.
    pub fn num_marker_slots(&self) -> usize {
        self.n_marker_slots
    }

    /// Where model marker `m` is within a frame of [`FkBatch::markers`].
    pub fn marker_slot(&self, m: usize) -> usize {
        self.marker_slots[m] as usize
    }

    /// Joint centres per frame.
    pub fn num_joints(&self) -> usize {
        self.n_joints
    }

    /// The coordinate held by each slot of [`FkBatch::derived`]: the locked
    /// coordinates and the couplers' dependent ones.
    pub fn derived_coordinates(&self) -> &[usize] {
        &self.derived
    }

    /// [`FlatProgram::axis_slots`]: where each joint op's axes are in [`FkBatch::axes`].
    pub fn axis_slots(&self) -> &[Vec<usize>] {
        &self.axis_slots
    }

    /// Coordinates per frame the batch expects.
    pub fn num_coordinates(&self) -> usize {
        self.n_coordinates
    }

    /// Allocates a batch of `frames` frames (inputs, outputs, the input's view
    /// and the descriptor set), reusable for any number of runs.
    pub fn batch(&self, ctx: &Context, frames: usize) -> Result<FkBatch<'_>> {
        if frames == 0 {
            return Err(Error::Invalid("no frames to evaluate".into()));
        }
        if frames > self.max_frames {
            return Err(Error::Invalid(format!(
                "{frames} frames exceed one FK batch ({} on this device); split the motion",
                self.max_frames
            )));
        }
        let f = frames as u64;
        // Coordinates and slots are stored per group of four frames.
        let fg = frames.div_ceil(GROUP) as u64 * GROUP as u64;
        // An IK solve rewrites the coordinates every iteration: host-visible
        // memory spares a staging copy and its submit each time.
        let coordinates = if self.jacobian {
            Buffer::new(
                ctx,
                "fk_coordinates",
                fg * self.stride as u64 * 4,
                vk::BufferUsageFlags::STORAGE_BUFFER,
                gpu_allocator::MemoryLocation::CpuToGpu,
            )?
        } else {
            Buffer::storage(ctx, "fk_coordinates", fg * self.stride as u64 * 4)?
        };
        let bodies = Buffer::storage(ctx, "fk_bodies", f * self.n_bodies as u64 * 48)?;
        let markers = Buffer::storage(ctx, "fk_markers", f * self.n_marker_slots as u64 * 12)?;
        let centres = Buffer::storage(ctx, "fk_centres", f * self.n_joints.max(1) as u64 * 16)?;
        let derived = Buffer::storage(ctx, "fk_derived", fg * self.n_slots as u64 * 4)?;
        let (axes_bytes, dd_bytes) = if self.jacobian {
            (f * self.n_joints.max(1) as u64 * 96, fg * self.n_slots as u64 * 4)
        } else {
            (16, 16)
        };
        let axes = Buffer::storage(ctx, "fk_axes", axes_bytes)?;
        let derived_d = Buffer::storage(ctx, "fk_derived_d", dd_bytes)?;
        let coordinates_view = TexelView::new(ctx, &coordinates, vk::Format::R32G32B32A32_SFLOAT)?;
        let set = self.pipeline.bind_items(&[
            Bind::Texel(&self.program_view),
            Bind::Texel(&self.pieces_view),
            Bind::Texel(&coordinates_view),
            Bind::Whole(&bodies),
            Bind::Whole(&markers),
            Bind::Whole(&centres),
            Bind::Whole(&derived),
            Bind::Whole(&axes),
            Bind::Whole(&derived_d),
        ])?;
        Ok(FkBatch {
            fk: self,
            set,
            _coordinates_view: coordinates_view,
            num_frames: frames,
            capacity: frames,
            coordinates,
            bodies,
            markers,
            centres,
            derived,
            axes,
            derived_d,
            timings: Vec::new(),
            timer: None,
        })
    }

    /// Records the pass for `batch` into `cb`. The caller orders it against
    /// other passes with [`crate::gpu::compute_barrier`].
    pub fn record(&self, cb: vk::CommandBuffer, batch: &FkBatch) {
        let push = Push {
            num_frames: batch.num_frames as u32,
        };
        let invocations = (batch.num_frames as u32).div_ceil(GROUP as u32);
        let groups = [self.pipeline.groups_for(invocations), 1, 1];
        self.pipeline.dispatch(cb, batch.set, &push, groups);
    }

    /// Runs the pass on `batch` in one submit and waits; with `profile`,
    /// `batch.timings` gets its GPU time.
    pub fn run(&self, ctx: &Context, batch: &mut FkBatch, profile: bool) -> Result<()> {
        if !profile {
            batch.timings.clear();
            return ctx.submit_and_wait(|cb| self.record(cb, batch));
        }
        // The batch keeps its query pool: repeated runs (benchmarks, IK) reuse it.
        let mut timer = match batch.timer.take() {
            Some(t) => t,
            None => Timer::new(ctx, 2)?,
        };
        let r = ctx.submit_and_wait(|cb| {
            timer.begin(cb);
            self.record(cb, batch);
            timer.mark(cb, "skeleton_fk");
        });
        let timings = r.and_then(|_| timer.results());
        batch.timer = Some(timer);
        batch.timings = timings?;
        Ok(())
    }

    /// Uploads `frames` (one coordinate vector per frame) into a new batch and
    /// runs the pass: the one-call form of [`SkeletonFk::batch`],
    /// [`FkBatch::write_coordinates`] and [`SkeletonFk::run`].
    pub fn evaluate(&self, ctx: &Context, frames: &[Vec<f64>], profile: bool) -> Result<FkBatch<'_>> {
        let mut batch = self.batch(ctx, frames.len())?;
        batch.write_coordinates(ctx, frames)?;
        self.run(ctx, &mut batch, profile)?;
        Ok(batch)
    }
}

impl FkBatch<'_> {
    /// Frames the batch evaluates.
    pub fn num_frames(&self) -> usize {
        self.num_frames
    }

    /// Evaluates the first `n` frames from now on (1 ≤ `n` ≤ the frames the
    /// batch was allocated for), so that a solver can drop frames that are
    /// done without reallocating.
    pub fn set_frames(&mut self, n: usize) -> Result<()> {
        if n == 0 || n > self.capacity {
            return Err(Error::Invalid(format!(
                "{n} frames for an FK batch of {}",
                self.capacity
            )));
        }
        self.num_frames = n;
        Ok(())
    }

    /// The axis outputs of [`SkeletonFk::with_jacobian`], `[F × joints × 6]`
    /// (ground direction, derivative); empty for a plain FK pass.
    pub fn read_axes(&self, ctx: &Context) -> Result<Vec<[f32; 4]>> {
        if !self.fk.jacobian {
            return Ok(Vec::new());
        }
        self.axes.read(ctx, self.num_frames * self.fk.n_joints * 6)
    }

    /// Converts `frames` to f32 and writes them as the batch's input. Every
    /// frame must have the model's coordinate count, and there must be as many
    /// frames as the batch holds.
    pub fn write_coordinates(&self, ctx: &Context, frames: &[Vec<f64>]) -> Result<()> {
        if frames.len() != self.num_frames {
            return Err(Error::Invalid(format!(
                "{} frames given for a batch of {}",
                frames.len(),
                self.num_frames
            )));
        }
        let (c, stride) = (self.fk.n_coordinates, self.fk.stride);
        let mut q = vec![0f32; frames.len().div_ceil(GROUP) * GROUP * stride];
        for (i, fr) in frames.iter().enumerate() {
            if fr.len() != c {
                return Err(Error::Invalid(format!(
                    "frame {i} has {} coordinate values; the model has {c}",
                    fr.len()
                )));
            }
            for (k, v) in fr.iter().enumerate() {
                q[grouped(i, k, stride)] = *v as f32;
            }
        }
        self.coordinates.write(ctx, &q)
    }

    /// Marker positions in ground, `[F × markers]`, frame-major.
    pub fn read_markers(&self, ctx: &Context) -> Result<Vec<[f32; 3]>> {
        let (mut slots, mut out) = (Vec::new(), Vec::new());
        self.read_markers_into(ctx, &mut slots, &mut out)?;
        Ok(out)
    }

    /// The slots of every frame into `slots`, then in model order into `out`.
    fn read_markers_into(&self, ctx: &Context, slots: &mut Vec<[f32; 3]>, out: &mut Vec<[f32; 3]>) -> Result<()> {
        let (f, nms) = (self.num_frames, self.fk.n_marker_slots);
        self.markers.read_into(ctx, f * nms, slots)?;
        out.clear();
        out.extend(
            slots
                .chunks_exact(nms)
                .flat_map(|frame| self.fk.marker_slots.iter().map(|&s| frame[s as usize])),
        );
        Ok(())
    }

    /// Joint centres in ground, `[F × joints]`, frame-major, model joint order.
    pub fn read_centres(&self, ctx: &Context) -> Result<Vec<[f32; 3]>> {
        read_points_once(ctx, &self.centres, self.num_frames * self.fk.n_joints)
    }

    /// Bodies, markers and joint centres at once into `out`, whose vectors
    /// keep their allocations from one read to the next: what a caller that
    /// reads every batch should use ([`Buffer::read_into`] says why).
    pub fn read_into(&self, ctx: &Context, out: &mut FkOutputs) -> Result<()> {
        let f = self.num_frames;
        self.bodies.read_into(ctx, f * self.fk.n_bodies, &mut out.bodies)?;
        self.read_markers_into(ctx, &mut out.slots, &mut out.markers)?;
        read_points(
            ctx,
            &self.centres,
            f * self.fk.n_joints,
            &mut out.points,
            &mut out.centres,
        )
    }

    /// The locked and coupled coordinates' values, one vector per frame in the
    /// order of [`SkeletonFk::derived_coordinates`].
    pub fn read_derived(&self, ctx: &Context) -> Result<Vec<Vec<f32>>> {
        let (nd, stride) = (self.fk.derived.len(), self.fk.n_slots);
        let q: Vec<f32> = self
            .derived
            .read(ctx, self.num_frames.div_ceil(GROUP) * GROUP * stride)?;
        Ok((0..self.num_frames)
            .map(|f| (0..nd).map(|s| q[grouped(f, s, stride)]).collect())
            .collect())
    }

    /// Body ground transforms, `[F × bodies]` of three rows `[R | p]`.
    pub fn read_bodies(&self, ctx: &Context) -> Result<Vec<[[f32; 4]; 3]>> {
        self.bodies.read(ctx, self.num_frames * self.fk.n_bodies)
    }

    /// The raw bytes of every output (bodies, markers, centres, derived values), for
    /// determinism checks.
    pub fn read_raw(&self, ctx: &Context) -> Result<Vec<u8>> {
        let f = self.num_frames;
        let mut out: Vec<u8> = self.bodies.read(ctx, f * self.fk.n_bodies * 48)?;
        out.extend(self.markers.read::<u8>(ctx, f * self.fk.n_marker_slots * 12)?);
        out.extend(self.centres.read::<u8>(ctx, f * self.fk.n_joints * 16)?);
        for v in self.read_derived(ctx)? {
            out.extend(v.iter().flat_map(|x| x.to_le_bytes()));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::functions::{GcvSpline, Spline};

    #[test]
    fn shader_interfaces_match_rust_declarations() {
        for d in decls::ALL {
            crate::gpu::shaders::check(&d).unwrap();
        }
    }

    #[test]
    fn push_constant_struct_has_declared_size() {
        assert_eq!(
            std::mem::size_of::<Push>() as u32,
            decls::SKELETON_FK.push_constant_size
        );
    }

    #[test]
    fn a_wrong_declaration_is_caught() {
        // The bodies output declared read-only: the shader writes it.
        const BODIES_READ_ONLY: &[crate::gpu::shaders::BindingDecl] =
            &[tex(0), tex(1), tex(2), crate::gpu::shaders::ro(3), rw(4), rw(5), rw(6)];
        let mut d = decls::SKELETON_FK;
        d.bindings = BODIES_READ_ONLY;
        assert!(crate::gpu::shaders::check(&d).is_err());
        let mut d = decls::SKELETON_FK;
        d.push_constant_size = 8;
        assert!(crate::gpu::shaders::check(&d).is_err());
    }

    fn functions() -> Vec<Function> {
        let x = vec![-1.0, -0.4, 0.1, 0.3, 0.9, 1.6, 2.0];
        let y = vec![0.2, -0.3, 0.5, 0.55, 0.1, 0.4, -0.2];
        vec![
            Function::Constant(0.7),
            Function::Linear {
                slope: -1.3,
                intercept: 0.2,
            },
            Function::Polynomial(vec![0.5, -1.0, 2.0, 0.25]),
            Function::Polynomial(vec![0.6]),
            Function::Polynomial(vec![]),
            Function::Multiplier {
                scale: 3.0,
                inner: Box::new(Function::Constant(-0.2)),
            },
            Function::SimmSpline(Spline::simm(x.clone(), y.clone()).unwrap()),
            Function::SimmSpline(Spline::simm(x[..2].to_vec(), y[..2].to_vec()).unwrap()),
            Function::SimmSpline(Spline::simm(x[..3].to_vec(), y[..3].to_vec()).unwrap()),
            Function::PiecewiseLinear(Spline::linear(x.clone(), y.clone()).unwrap()),
            Function::PiecewiseConstant {
                x: x.clone(),
                y: y.clone(),
            },
            Function::PiecewiseConstant {
                x: vec![0.5],
                y: vec![1.5],
            },
            Function::GcvSpline(GcvSpline::new(5, x.clone(), y.clone()).unwrap()),
            Function::GcvSpline(GcvSpline::new(3, x.clone(), y.clone()).unwrap()),
            Function::GcvSpline(
                GcvSpline::new(7, [x.clone(), vec![2.4]].concat(), [y.clone(), vec![0.3]].concat()).unwrap(),
            ),
            Function::Multiplier {
                scale: 1.7,
                inner: Box::new(Function::Multiplier {
                    scale: -0.4,
                    inner: Box::new(Function::SimmSpline(Spline::simm(x.clone(), y.clone()).unwrap())),
                }),
            },
        ]
    }

    #[test]
    fn parents_come_from_the_last_body_slots_or_memory() {
        // ground → 1 → 2, 1 → 3 (1 waits in a slot), 3 → 4, ground → 5, 1 → 6.
        let ops = [(0, 1), (1, 2), (1, 3), (3, 4), (0, 5), (1, 6)];
        assert_eq!(
            parent_sources(&ops),
            vec![(0, 1), (1, 0), (2, 0), (1, 0), (0, 0), (2, 0)]
        );
        // More waiting bodies than slots: the last falls back to memory.
        let ops = [(0, 1), (1, 2), (2, 3), (3, 4), (0, 5), (4, 6), (3, 7), (2, 8), (1, 9)];
        let got = parent_sources(&ops);
        let kept: Vec<u32> = got.iter().map(|g| g.1).collect();
        assert_eq!(kept, vec![1, 2, 3, 0, 0, 0, 0, 0, 0]);
        let from: Vec<u32> = got.iter().map(|g| g.0).collect();
        assert_eq!(from, vec![0, 1, 1, 1, 0, 15, 4, 3, 2]);
    }

    #[test]
    fn flattened_functions_equal_the_cpu_functions() {
        for f in functions() {
            for scale in [1.0, -2.5] {
                let flat = FlatFunction::new(&f, scale).unwrap();
                let mut t = -2.0;
                while t <= 3.0 {
                    let (a, b) = (flat.value(t), scale * f.value(t));
                    assert!(
                        (a - b).abs() <= 1e-9 * (1.0 + b.abs()),
                        "{} at {t}: {a} vs {b}",
                        f.type_name()
                    );
                    t += 0.0137;
                }
                // Exactly on every knot (left piece here, maybe the right one in
                // OpenSim: the same value).
                for &t in &flat.x {
                    let (a, b) = (flat.value(t), scale * f.value(t));
                    assert!((a - b).abs() <= 1e-9 * (1.0 + b.abs()), "{} at knot {t}", f.type_name());
                }
                // A NaN argument (missing data) gives NaN exactly where OpenSim does.
                let (a, b) = (flat.value(f64::NAN), scale * f.value(f64::NAN));
                assert_eq!(a.is_nan(), b.is_nan(), "{} at NaN: {a} vs {b}", f.type_name());
                if !b.is_nan() {
                    assert!((a - b).abs() <= 1e-12 * (1.0 + b.abs()), "{} at NaN", f.type_name());
                }
            }
        }
    }

    #[test]
    fn flattened_piecewise_constant_takes_opensims_value_at_knots() {
        let f = Function::PiecewiseConstant {
            x: vec![-1.0, -0.6, -0.2, 0.1, 0.5, 0.8, 1.0],
            y: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0],
        };
        let flat = FlatFunction::new(&f, 1.0).unwrap();
        for t in [-1.0, -0.6, -0.2, 0.1, 0.5, 0.8, 1.0, -3.0, 3.0] {
            assert_eq!(flat.value(t), f.value(t), "at {t}");
        }
    }

    #[test]
    fn empty_piecewise_constant_is_an_error() {
        let f = Function::PiecewiseConstant { x: vec![], y: vec![] };
        assert!(FlatFunction::new(&f, 1.0).is_err());
    }
}
