//! Long-track speed skates as explicit closed meshes: a thin steel blade whose
//! toe curves up, the round tube along its top, and two cups (posts) that carry
//! the boot. Each piece is its own closed component, bound rigidly to the ankle.

use super::mesh::{signed_volume, Mesh};
use super::skeleton::*;
use glam::DVec3;

/// Closes the orientation question once for every generated solid: flip if the
/// enclosed volume came out negative.
fn orient_outward(m: &mut Mesh) {
    if signed_volume(&m.verts, &m.tris) < 0.0 {
        for t in &mut m.tris {
            t.swap(1, 2);
        }
    }
}

/// Extrudes a convex polygon given in the (z, y) plane between `x0` and `x1`.
fn extrude_zy(profile: &[(f64, f64)], x0: f64, x1: f64) -> Mesh {
    let n = profile.len() as u32;
    let mut m = Mesh::default();
    for &(z, y) in profile {
        m.verts.push(DVec3::new(x0, y, z));
        m.verts.push(DVec3::new(x1, y, z));
    }
    for i in 0..n {
        let j = (i + 1) % n;
        let (a0, a1, b0, b1) = (2 * i, 2 * i + 1, 2 * j, 2 * j + 1);
        m.tris.push([a0, b0, b1]);
        m.tris.push([a0, b1, a1]);
    }
    for i in 1..n - 1 {
        m.tris.push([0, 2 * (i + 1), 2 * i]);
        m.tris.push([1, 2 * i + 1, 2 * (i + 1) + 1]);
    }
    orient_outward(&mut m);
    m
}

/// A closed cylinder with `n` sides from `a` to `b`.
fn cylinder(a: DVec3, b: DVec3, r: f64, n: u32) -> Mesh {
    let axis = (b - a).normalize();
    let u = axis.any_orthonormal_vector();
    let w = axis.cross(u);
    let mut m = Mesh::default();
    for i in 0..n {
        let ang = std::f64::consts::TAU * i as f64 / n as f64;
        let off = (u * ang.cos() + w * ang.sin()) * r;
        m.verts.push(a + off);
        m.verts.push(b + off);
    }
    for i in 0..n {
        let j = (i + 1) % n;
        m.tris.push([2 * i, 2 * j, 2 * j + 1]);
        m.tris.push([2 * i, 2 * j + 1, 2 * i + 1]);
    }
    for i in 1..n - 1 {
        m.tris.push([0, 2 * (i + 1), 2 * i]);
        m.tris.push([1, 2 * i + 1, 2 * (i + 1) + 1]);
    }
    orient_outward(&mut m);
    m
}

/// Blade, tube and cups for one foot (`side` = 1 left, −1 right). The blade is
/// 45 cm long (adult long-track blades are 42–46 cm), 3.5 mm thick (real steel
/// is ~1.1 mm; thicker so it survives rasterisation), 2.6 cm tall, reaching
/// ~13 cm in front of the toe and ~3.5 cm behind the heel. Ice contact is 7 cm
/// below the bare sole.
pub(crate) fn skate_hardware(sk: &Skeleton, side: f64) -> Vec<Mesh> {
    let s = sk.scale;
    let ankle = sk.points[if side > 0.0 { L_ANKLE } else { R_ANKLE }];
    let ball = sk.points[if side > 0.0 { L_FOOT } else { R_FOOT }];
    let x = ankle.x + 0.006 * s * side;
    let boot_sole = sk.sole_y() - 0.01 * s;
    let y_ice = boot_sole - 0.07 * s;
    let height = 0.026 * s;
    let y_top = y_ice + height;
    let z0 = ankle.z - 0.095 * s;
    let z1 = z0 + 0.45 * s;
    let r_toe = height;
    let mut profile = vec![(z0, y_top), (z0, y_ice + 0.004 * s), (z0 + 0.004 * s, y_ice)];
    let steps = 8;
    for i in 0..=steps {
        let a = -std::f64::consts::FRAC_PI_2 + std::f64::consts::FRAC_PI_2 * i as f64 / steps as f64;
        profile.push((z1 - r_toe + r_toe * a.cos(), y_ice + r_toe + r_toe * a.sin()));
    }
    let half_t = 0.00175 * s;
    let blade = extrude_zy(&profile, x - half_t, x + half_t);
    let tube_r = 0.0075 * s;
    let tube = cylinder(
        DVec3::new(x, y_top - 0.002 * s, z0 + 0.008 * s),
        DVec3::new(x, y_top - 0.002 * s, z1 - r_toe - 0.01 * s),
        tube_r,
        12,
    );
    let heel_cup = cylinder(
        DVec3::new(x, y_top - 0.004 * s, ankle.z - 0.03 * s),
        DVec3::new(x, boot_sole + 0.008 * s, ankle.z - 0.03 * s),
        0.012 * s,
        12,
    );
    let front_cup = cylinder(
        DVec3::new(x, y_top - 0.004 * s, ball.z),
        DVec3::new(x, boot_sole + 0.008 * s, ball.z),
        0.011 * s,
        12,
    );
    vec![blade, tube, heel_cup, front_cup]
}
