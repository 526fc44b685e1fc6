//! The built-in default body: a procedurally generated person in a skin suit on
//! long-track speed skates, in the SMPL layout (24 joints, SMPL's kinematic tree
//! and T-pose conventions), so odah runs end to end without a licensed SMPL-X
//! file and with skates that a licensed body lacks.
//!
//! Generation: the body is a signed distance field of tapered capsules,
//! ellipsoids and rounded boxes per segment, blended with a smooth minimum,
//! polygonised by surface nets on a grid whose spacing is chosen to meet the
//! vertex target, then relaxed onto the exact surface. Skates are separate
//! closed meshes bound rigidly to the ankles. Rigging (weights, regressor,
//! shape directions) is derived from the same segment description.

mod mesh;
mod rig;
mod sdf;
mod shape;
mod skate;
mod skeleton;
mod uv;

#[cfg(test)]
mod tests;

pub use shape::DEFAULT_SHAPE_NAMES;
pub use skeleton::{DEFAULT_JOINT_NAMES, DEFAULT_PARENTS};

use super::BodyModel;
use glam::DVec3;
use mesh::{check_closed_manifold, relax, surface_nets, Mesh, Solid};
use sdf::SKATES_PART;
use skeleton::{bone, Skeleton, L_ANKLE, L_FOOT, R_ANKLE, R_FOOT};

/// The coarsest default body: below about 3,500 vertices the wrists are too few
/// grid cells across for a ring of vertices to enclose the hand joints.
pub const MIN_VERTICES: usize = 3500;

/// Options of the built-in body. Kept small on purpose: body shape variation
/// belongs in the shape coefficients, not in regenerating the mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct DefaultBodyOptions {
    /// Wanted number of vertices, skates included; the result lands within a
    /// few percent. Values below [`MIN_VERTICES`] are raised to it, under which hands and
    /// feet can no longer be resolved as closed surfaces.
    pub target_vertices: usize,
    /// Stature of the rest body in metres (soles to crown, skates excluded);
    /// every dimension scales with it. The shape direction `stature` changes
    /// it further per subject.
    pub stature_m: f64,
}

impl Default for DefaultBodyOptions {
    fn default() -> Self {
        DefaultBodyOptions {
            target_vertices: 10_000,
            stature_m: 1.75,
        }
    }
}

/// Grid origin shifts tried in turn when a polygonisation is not a clean
/// two-manifold (a sheet thinner than a cell); deterministic, so identical
/// options give identical meshes.
const SHIFTS: [[f64; 3]; 6] = [
    [0.0, 0.0, 0.0],
    [0.31, 0.17, 0.43],
    [0.57, 0.71, 0.13],
    [0.13, 0.47, 0.79],
    [0.83, 0.29, 0.61],
    [0.41, 0.91, 0.37],
];

/// A closed two-manifold polygonisation of `solid` at spacing `h`, relaxed onto
/// the surface (or the last attempt if no shift gives one).
fn polygonise(solid: Solid, h: f64) -> Mesh {
    let mut last = Mesh::default();
    for sh in SHIFTS {
        let mut m = surface_nets(solid, h, DVec3::from_array(sh));
        if check_closed_manifold(&m.tris, m.verts.len()).is_ok() {
            relax(&mut m, solid, h, 3);
            return m;
        }
        last = m;
    }
    relax(&mut last, solid, h, 3);
    last
}

/// Builds the built-in body. Deterministic: the same options give bit-identical
/// arrays. About 10k vertices take well under a second in a release build.
pub fn default_body(opts: &DefaultBodyOptions) -> BodyModel {
    let sk = Skeleton::new(opts.stature_m);
    let body = sdf::body_field(&sk);
    let boots = [sdf::boot_field(&sk, 1.0), sdf::boot_field(&sk, -1.0)];
    let hardware = [skate::skate_hardware(&sk, 1.0), skate::skate_hardware(&sk, -1.0)];
    let hw_verts: usize = hardware.iter().flatten().map(|m| m.verts.len()).sum();
    let target = opts.target_vertices.max(MIN_VERTICES);
    let body_solid = Solid {
        field: &body,
        floor: None,
    };
    let boot_solids: Vec<Solid> = boots
        .iter()
        .map(|(f, floor)| Solid {
            field: f,
            floor: Some(*floor),
        })
        .collect();
    // Boots are sampled a little finer than the body: they are small and seen
    // close to the ice.
    const BOOT_H: f64 = 0.8;
    let count = |h: f64| -> usize {
        let mut n = hw_verts;
        n += surface_nets(body_solid, h, DVec3::ZERO).verts.len();
        for b in &boot_solids {
            n += surface_nets(*b, h * BOOT_H, DVec3::ZERO).verts.len();
        }
        n
    };
    // Vertex count goes as area / h²: a few secant-like steps on h.
    let mut h = sk.scale * (2.3 / target as f64).sqrt();
    for _ in 0..4 {
        let n = count(h);
        let ratio = n as f64 / target as f64;
        if (ratio - 1.0).abs() < 0.02 {
            break;
        }
        h *= ratio.sqrt();
    }

    let body_mesh = polygonise(body_solid, h);
    let nbody = body_mesh.verts.len();
    let rigged = rig::rig_body(&body, &body_mesh.verts, &sk);
    let mut all = body_mesh;
    let mut part = rigged.part;
    let mut bone_w = rigged.bone_weights;
    for (side, boot) in boot_solids.iter().enumerate() {
        let ankle_bone = if side == 0 {
            bone(L_ANKLE, L_FOOT)
        } else {
            bone(R_ANKLE, R_FOOT)
        };
        let mut pieces = vec![polygonise(*boot, h * BOOT_H)];
        pieces.extend(hardware[side].iter().cloned());
        for m in &pieces {
            all.append(m);
            part.extend(std::iter::repeat_n(SKATES_PART, m.verts.len()));
            bone_w.extend(std::iter::repeat_n(vec![(ankle_bone, 1.0)], m.verts.len()));
        }
    }
    let nv = all.verts.len();
    let weights = rig::joint_weights(&bone_w);
    let j_regressor = rig::regressor(&sk, &all.verts, nbody);
    let dirs = shape::shape_dirs(&sk);
    let ns = dirs.len();
    let mut shapedirs = vec![0.0; nv * 3 * ns];
    for (v, (&p, bw)) in all.verts.iter().zip(&bone_w).enumerate() {
        for (si, sd) in dirs.iter().enumerate() {
            let mut d = DVec3::ZERO;
            for &(b, w) in bw {
                d += sd.bone_map(&sk, b, p) * w;
            }
            for c in 0..3 {
                shapedirs[(v * 3 + c) * ns + si] = d[c];
            }
        }
    }
    let faces: Vec<u32> = all.tris.iter().flatten().copied().collect();
    let v_template: Vec<f64> = all.verts.iter().flat_map(|p| p.to_array()).collect();
    let uv = uv::atlas(&v_template, &faces, &part);
    BodyModel {
        num_verts: nv,
        num_joints: 24,
        num_betas: ns,
        v_template,
        faces,
        shapedirs,
        posedirs: None,
        j_regressor,
        weights,
        parents: DEFAULT_PARENTS.to_vec(),
        part_labels: Some(part),
        joint_names: Some(DEFAULT_JOINT_NAMES.iter().map(|n| n.to_string()).collect()),
        uv: Some(uv),
    }
}
