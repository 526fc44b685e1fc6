//! Rigging of the generated surface: part labels, smooth skinning weights and
//! the joint regressor.

use super::sdf::{Field, FEET_PART};
use super::skeleton::*;
use glam::{DMat4, DVec3, DVec4};

/// Per-vertex rig data of the body surface.
pub(crate) struct BodyRig {
    pub part: Vec<u8>,
    /// Per vertex, up to 4 (bone, weight) pairs summing to 1.
    pub bone_weights: Vec<Vec<(usize, f64)>>,
}

/// Width over which a bone's influence fades, by bone (metres at 1.75 m).
fn blend_width(b: usize) -> f64 {
    let bn = BONES[b];
    match bn.joint {
        PELVIS | SPINE1 | SPINE2 | SPINE3 => 0.10,
        L_WRIST | R_WRIST | L_HAND | R_HAND => 0.05,
        NECK | HEAD => 0.05,
        _ => 0.07,
    }
}

/// +1 for the subject's left limbs, −1 for the right, 0 on the midline.
fn joint_side(j: usize) -> i32 {
    match j {
        L_HIP | L_KNEE | L_ANKLE | L_FOOT | L_COLLAR | L_SHOULDER | L_ELBOW | L_WRIST | L_HAND => 1,
        R_HIP | R_KNEE | R_ANKLE | R_FOOT | R_COLLAR | R_SHOULDER | R_ELBOW | R_WRIST | R_HAND => -1,
        _ => 0,
    }
}

fn falloff(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    1.0 - x * x * (3.0 - 2.0 * x)
}

/// Joints whose segment is separated from its parent's by a plane.
const GATED: [usize; 7] = [L_HIP, R_HIP, L_KNEE, R_KNEE, SPINE1, L_ELBOW, R_ELBOW];

/// The normal of the plane that separates joint `j`'s segment from its
/// parent's: j's own bone where it has one, else (a branching joint like
/// spine3) the parent's bone that ends at j.
fn plane_normal(sk: &Skeleton, j: usize) -> DVec3 {
    let own: Vec<&Bone> = BONES.iter().filter(|b| b.joint == j).collect();
    let (a, e) = match own.as_slice() {
        [b] => (b.start, b.end),
        _ => match BONES.iter().find(|b| b.end == j) {
            Some(b) => (b.start, b.end),
            None => return DVec3::ZERO,
        },
    };
    (sk.points[e] - sk.points[a]).normalize_or_zero()
}

/// 0 well on the parent's side of the plane through joint `j`, 1 well on
/// j's side, smooth across ±¾ of the joint's blend width (narrower makes the skin jump across an edge of the default mesh).
fn joint_gate(sk: &Skeleton, j: usize, v: DVec3) -> f64 {
    let half = 0.75 * blend_width(BONES.iter().position(|b| b.joint == j).unwrap_or(0)) * sk.scale;
    let s = (v - sk.points[j]).dot(plane_normal(sk, j));
    let g = smoothstep((s + half) / (2.0 * half));
    // A limb joint on a midline parent (the hips on the pelvis) claims only
    // its own side: below the hips the crotch stays on the pelvis instead of
    // splitting between the legs.
    match joint_side(j) {
        0 => g,
        side => {
            let h = 0.04 * sk.scale;
            g * smoothstep((side as f64 * v.x + h) / (2.0 * h))
        }
    }
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Labels every vertex by its nearest primitive and weights it over the bones
/// of that primitive's joint, its parent, its children and its siblings
/// on the same side: a bone's weight fades smoothly with the
/// distance from the vertex to the bone's flesh (its primitives) beyond the
/// nearest bone's. Restricting to neighbouring joints keeps the inner thigh off
/// the other leg and the chest off the upper arm. Foot vertices (inside the
/// boot) are bound 1.0 to the ankle, like the skate.
///
/// Across a joint, blending is also limited to a band about the plane
/// through the joint normal to the child bone (±half the blend width): flesh
/// well above the hip stays on the pelvis however near the thigh's flesh it
/// is. Bony landmarks near joints — the anterior superior iliac spines and
/// iliac crests above the hip, the tibial tuberosity below the knee — then
/// move rigidly with their own segment, as markers on a skeleton do; with
/// distance-only blending the deep hip flexion of skating carried the iliac
/// markers 30–40 mm off the pelvis.
pub(crate) fn rig_body(field: &Field, verts: &[DVec3], sk: &Skeleton) -> BodyRig {
    let scale = sk.scale;
    let mut part = Vec::with_capacity(verts.len());
    let mut bone_weights = Vec::with_capacity(verts.len());
    let mut prims_of: Vec<Vec<usize>> = vec![Vec::new(); BONES.len()];
    for (i, p) in field.prims.iter().enumerate() {
        prims_of[p.bone].push(i);
    }
    for &v in verts {
        let home = field.nearest(v);
        let hp = field.prims[home];
        part.push(hp.part);
        if hp.part == FEET_PART {
            bone_weights.push(vec![(hp.bone, 1.0)]);
            continue;
        }
        let hj = BONES[hp.bone].joint;
        let mut cand: Vec<(usize, f64)> = Vec::new();
        for (bi, b) in BONES.iter().enumerate() {
            let sibling = DEFAULT_PARENTS[hj] == DEFAULT_PARENTS[b.joint] && joint_side(hj) * joint_side(b.joint) >= 0;
            let near = b.joint == hj
                || sibling
                || DEFAULT_PARENTS[hj] == Some(b.joint)
                || DEFAULT_PARENTS[b.joint] == Some(hj);
            if !near || prims_of[bi].is_empty() {
                continue;
            }
            let d = prims_of[bi]
                .iter()
                .map(|&pi| field.prims[pi].shape.eval(v).max(0.0))
                .fold(f64::INFINITY, f64::min);
            cand.push((bi, d));
        }
        let dmin = cand.iter().map(|c| c.1).fold(f64::INFINITY, f64::min);
        let wh = blend_width(hp.bone);
        // Across the hips, knees, elbows and the lower spine, the child's
        // weight is scaled by the joint's gate g and the parent's by 1 − g,
        // the same g whichever segment the vertex is nearest, and only
        // between segments that both reach the vertex (so weights stay
        // continuous across the boundary between home segments). Shoulder
        // girdle and neck keep distance-only blending: their segments meet
        // at angles no single plane separates.
        let fall: Vec<(usize, f64)> = cand
            .iter()
            .map(|&(bi, d)| (bi, falloff((d - dmin) / (0.5 * (wh + blend_width(bi)) * scale))))
            .collect();
        let reaching: Vec<usize> = fall.iter().filter(|c| c.1 > 1e-4).map(|c| BONES[c.0].joint).collect();
        let mut w: Vec<(usize, f64)> = fall
            .iter()
            .map(|&(bi, f)| {
                let mut wt = f;
                let bj = BONES[bi].joint;
                if GATED.contains(&bj) && DEFAULT_PARENTS[bj].is_some_and(|p| reaching.contains(&p)) {
                    wt *= joint_gate(sk, bj, v);
                }
                let mut seen: Vec<usize> = Vec::new();
                for &cj in &reaching {
                    if GATED.contains(&cj) && DEFAULT_PARENTS[cj] == Some(bj) && !seen.contains(&cj) {
                        seen.push(cj);
                        wt *= 1.0 - joint_gate(sk, cj, v);
                    }
                }
                (bi, wt)
            })
            .collect();
        if !w.iter().any(|c| c.1 > 1e-4) {
            w = fall;
        }
        w.retain(|c| c.1 > 1e-4);
        // At most four joints: merge by joint, keep the strongest four.
        w.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        let mut joints: Vec<usize> = Vec::new();
        w.retain(|&(bi, _)| {
            let j = BONES[bi].joint;
            if joints.contains(&j) {
                true
            } else if joints.len() < 4 {
                joints.push(j);
                true
            } else {
                false
            }
        });
        let sum: f64 = w.iter().map(|c| c.1).sum();
        for c in &mut w {
            c.1 /= sum;
        }
        bone_weights.push(w);
    }
    BodyRig { part, bone_weights }
}

/// Joint weights `[V,J]` from per-vertex bone weights.
pub(crate) fn joint_weights(bone_weights: &[Vec<(usize, f64)>]) -> Vec<f64> {
    let mut w = vec![0.0; bone_weights.len() * 24];
    for (v, bw) in bone_weights.iter().enumerate() {
        for &(b, x) in bw {
            w[v * 24 + BONES[b].joint] += x;
        }
    }
    w
}

/// Non-negative weights summing to one whose weighted mean of `pts` is exactly
/// `target`, as close to uniform as possible (least squares on an active set).
fn ring_weights(pts: &[DVec3], target: DVec3) -> Option<Vec<f64>> {
    let mut active: Vec<usize> = (0..pts.len()).collect();
    while active.len() >= 4 {
        let n = active.len() as f64;
        let w0 = 1.0 / n;
        let mut m = DMat4::ZERO;
        let mut r = DVec4::new(target.x, target.y, target.z, 1.0);
        for &i in &active {
            let a = pts[i].extend(1.0);
            m += DMat4::from_cols(a * a.x, a * a.y, a * a.z, a * a.w);
            r -= a * w0;
        }
        if m.determinant().abs() < 1e-30 {
            return None;
        }
        let lam = m.inverse() * r;
        let mut worst = (0.0, usize::MAX);
        let mut w = vec![0.0; pts.len()];
        for (k, &i) in active.iter().enumerate() {
            let wi = w0 + pts[i].extend(1.0).dot(lam);
            w[i] = wi;
            if wi < worst.0 {
                worst = (wi, k);
            }
        }
        if worst.1 == usize::MAX {
            return Some(w);
        }
        active.remove(worst.1);
    }
    None
}

/// Rows of the joint regressor `[24,V]`: each joint is an exact convex
/// combination of a ring of surface vertices around it (a thin slab across the
/// segment, within a radius of the joint), so regressed joints sit where the
/// skeleton puts them and follow the surface when shape directions move it.
pub(crate) fn regressor(sk: &Skeleton, verts: &[DVec3], nbody: usize) -> Vec<f64> {
    let s = sk.scale;
    let mut jr = vec![0.0; 24 * verts.len()];
    for j in 0..24 {
        let (axis, radius) = match j {
            PELVIS => (DVec3::Y, 0.2),
            SPINE1 | SPINE2 | SPINE3 => (DVec3::Y, 0.22),
            L_HIP | R_HIP => (DVec3::Y, 0.13),
            L_KNEE | R_KNEE => (DVec3::Y, 0.09),
            L_ANKLE | R_ANKLE => (DVec3::Y, 0.08),
            L_FOOT | R_FOOT => (DVec3::Z, 0.07),
            NECK => (DVec3::Y, 0.085),
            HEAD => (DVec3::Y, 0.13),
            L_COLLAR | R_COLLAR => (DVec3::X, 0.12),
            L_SHOULDER | R_SHOULDER => (DVec3::X, 0.09),
            L_ELBOW | R_ELBOW => (DVec3::X, 0.07),
            _ => (DVec3::X, 0.06),
        };
        let c = sk.points[j];
        let mut slab = 0.012 * s;
        let mut rad = radius * s;
        let mut done = false;
        for _ in 0..6 {
            let idx: Vec<usize> = (0..nbody)
                .filter(|&i| {
                    let d = verts[i] - c;
                    let along = d.dot(axis);
                    along.abs() < slab && (d - axis * along).length() < rad
                })
                .collect();
            // Relative to the joint, for a well-conditioned solve.
            let pts: Vec<DVec3> = idx.iter().map(|&i| verts[i] - c).collect();
            if let Some(w) = ring_weights(&pts, DVec3::ZERO) {
                for (k, &i) in idx.iter().enumerate() {
                    jr[j * verts.len() + i] = w[k];
                }
                done = true;
                break;
            }
            slab *= 1.5;
            rad *= 1.2;
        }
        assert!(done, "no vertex ring encloses joint {}", DEFAULT_JOINT_NAMES[j]);
    }
    jr
}
