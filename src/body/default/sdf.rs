//! Signed distance fields of the body's soft-tissue volumes: tapered capsules,
//! ellipsoids and rounded boxes per segment, unioned with a polynomial smooth
//! minimum so shoulders, hips and the neck blend like flesh instead of meeting
//! at creases. Negative inside, positive outside, metres.

use super::skeleton::*;
use glam::DVec3;

/// One volume primitive.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Shape {
    /// Capsule from `a` (radius `ra`) to `b` (radius `rb`), a cone with spherical caps.
    RoundCone { a: DVec3, b: DVec3, ra: f64, rb: f64 },
    /// Axis-aligned ellipsoid.
    Ellipsoid { c: DVec3, r: DVec3 },
    /// Axis-aligned box with half extents `half`, rounded by `round`.
    RoundBox { c: DVec3, half: DVec3, round: f64 },
}

/// What a primitive is part of: the bone that moves it and the part label.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Prim {
    pub shape: Shape,
    /// Smooth-min radius used when this primitive joins the union built so far.
    pub k: f64,
    pub bone: usize,
    pub part: u8,
    /// Bounding sphere, for culling far-away primitives.
    pub centre: DVec3,
    pub radius: f64,
}

pub(crate) const HEAD_PART: u8 = 0;
pub(crate) const TORSO_PART: u8 = 1;
pub(crate) const ARMS_PART: u8 = 2;
pub(crate) const HANDS_PART: u8 = 3;
pub(crate) const LEGS_PART: u8 = 4;
pub(crate) const FEET_PART: u8 = 5;
pub(crate) const SKATES_PART: u8 = 6;

fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

impl Shape {
    /// Signed distance (exact for cones and boxes, a close bound for ellipsoids).
    pub fn eval(&self, p: DVec3) -> f64 {
        match *self {
            Shape::RoundCone { a, b, ra, rb } => {
                // Inigo Quilez's exact round-cone distance.
                let ba = b - a;
                let l2 = ba.length_squared();
                let rr = ra - rb;
                let a2 = l2 - rr * rr;
                let il2 = 1.0 / l2;
                let pa = p - a;
                let y = pa.dot(ba);
                let z = y - l2;
                let x2 = (pa * l2 - ba * y).length_squared();
                let y2 = y * y * l2;
                let z2 = z * z * l2;
                let k = sign(rr) * rr * rr * x2;
                if sign(z) * a2 * z2 > k {
                    (x2 + z2).sqrt() * il2 - rb
                } else if sign(y) * a2 * y2 < k {
                    (x2 + y2).sqrt() * il2 - ra
                } else {
                    ((x2 * a2 * il2).sqrt() + y * rr) * il2 - ra
                }
            }
            Shape::Ellipsoid { c, r } => {
                let q = p - c;
                let k0 = (q / r).length();
                let k1 = (q / (r * r)).length();
                if k1 < 1e-12 {
                    -r.min_element()
                } else {
                    k0 * (k0 - 1.0) / k1
                }
            }
            Shape::RoundBox { c, half, round } => {
                let q = (p - c).abs() - half;
                q.max(DVec3::ZERO).length() + q.max_element().min(0.0) - round
            }
        }
    }

    fn bounds(&self) -> (DVec3, f64) {
        match *self {
            Shape::RoundCone { a, b, ra, rb } => {
                let c = (a + b) * 0.5;
                (c, (b - a).length() * 0.5 + ra.max(rb))
            }
            Shape::Ellipsoid { c, r } => (c, r.max_element()),
            Shape::RoundBox { c, half, round } => (c, half.length() + round),
        }
    }

    fn mirrored(&self) -> Shape {
        let m = |v: DVec3| DVec3::new(-v.x, v.y, v.z);
        match *self {
            Shape::RoundCone { a, b, ra, rb } => Shape::RoundCone {
                a: m(a),
                b: m(b),
                ra,
                rb,
            },
            Shape::Ellipsoid { c, r } => Shape::Ellipsoid { c: m(c), r },
            Shape::RoundBox { c, half, round } => Shape::RoundBox { c: m(c), half, round },
        }
    }
}

/// Polynomial smooth minimum (Quilez): equals `min` when the two distances
/// differ by more than `k`, otherwise rounds the junction with radius ≈ `k`.
pub(crate) fn smin(a: f64, b: f64, k: f64) -> f64 {
    if k <= 0.0 {
        return a.min(b);
    }
    let h = (k - (a - b).abs()).max(0.0) / k;
    a.min(b) - h * h * k * 0.25
}

/// A union of primitives with per-primitive blend radii.
#[derive(Debug, Clone)]
pub(crate) struct Field {
    pub prims: Vec<Prim>,
}

impl Field {
    fn push(&mut self, shape: Shape, k: f64, bone: usize, part: u8) {
        let (centre, radius) = shape.bounds();
        self.prims.push(Prim {
            shape,
            k,
            bone,
            part,
            centre,
            radius,
        });
    }

    /// Adds a left-side primitive and its mirror image on the right, moved by the
    /// mirrored bone.
    fn push_pair(&mut self, shape: Shape, k: f64, bones: (usize, usize), part: u8) {
        self.push(shape, k, bones.0, part);
        self.push(shape.mirrored(), k, bones.1, part);
    }

    /// Field value using only the primitives listed in `active`.
    pub fn eval_subset(&self, p: DVec3, active: &[u16]) -> f64 {
        let mut d = f64::INFINITY;
        for &i in active {
            let pr = &self.prims[i as usize];
            let di = pr.shape.eval(p);
            d = if d.is_infinite() { di } else { smin(d, di, pr.k) };
        }
        d
    }

    /// Field value at `p` (all primitives).
    pub fn eval(&self, p: DVec3) -> f64 {
        let mut d = f64::INFINITY;
        for pr in &self.prims {
            let di = pr.shape.eval(p);
            d = if d.is_infinite() { di } else { smin(d, di, pr.k) };
        }
        d
    }

    /// Index of the primitive nearest to `p` (its own distance, not the blend).
    pub fn nearest(&self, p: DVec3) -> usize {
        let mut best = (f64::INFINITY, 0);
        for (i, pr) in self.prims.iter().enumerate() {
            let d = pr.shape.eval(p);
            if d < best.0 {
                best = (d, i);
            }
        }
        best.1
    }

    /// Axis-aligned bounds of all primitives.
    pub fn bbox(&self) -> (DVec3, DVec3) {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for pr in &self.prims {
            lo = lo.min(pr.centre - DVec3::splat(pr.radius));
            hi = hi.max(pr.centre + DVec3::splat(pr.radius));
        }
        (lo, hi)
    }
}

/// The body in a skin suit. Dimensions are for the 1.75 m reference body and
/// scale with the skeleton; radii follow ANSUR II mean circumferences (e.g. neck
/// ~38 cm, upper arm ~31 cm, wrist ~17 cm, thigh ~60 cm, calf ~38 cm, ankle
/// ~23 cm) and breadths (hip ~35 cm, chest ~32 cm, head 15.5 × 19.5 cm).
pub(crate) fn body_field(sk: &Skeleton) -> Field {
    let k = Sizes {
        s: sk.scale,
        p: &sk.points,
    };
    let mut f = Field { prims: Vec::new() };
    torso(&k, &mut f);
    neck_and_head(&k, &mut f);
    arms(&k, &mut f);
    legs(&k, &mut f);
    f
}

/// The skeleton's joints and its scale from the reference body, with the
/// shapes' constructors in reference-body metres.
struct Sizes<'a> {
    s: f64,
    p: &'a [DVec3],
}

impl Sizes<'_> {
    /// A point in reference-body metres, scaled.
    fn v(&self, x: f64, y: f64, z: f64) -> DVec3 {
        DVec3::new(x, y, z) * self.s
    }

    fn cone(&self, a: DVec3, b: DVec3, ra: f64, rb: f64) -> Shape {
        Shape::RoundCone {
            a,
            b,
            ra: ra * self.s,
            rb: rb * self.s,
        }
    }

    fn ell(&self, c: DVec3, r: DVec3) -> Shape {
        Shape::Ellipsoid { c, r: r * self.s }
    }

    fn rbox(&self, c: DVec3, half: DVec3, round: f64) -> Shape {
        Shape::RoundBox {
            c,
            half: half * self.s,
            round: round * self.s,
        }
    }
}

/// Pelvis, waist, rib cage, upper chest and the shoulder girdle.
fn torso(k: &Sizes, f: &mut Field) {
    let (s, p) = (k.s, k.p);
    let b_pelvis = bone(PELVIS, SPINE1);
    let b_sp1 = bone(SPINE1, SPINE2);
    let b_sp2 = bone(SPINE2, SPINE3);
    let b_sp3 = bone(SPINE3, NECK);
    let b_sh = (bone(L_COLLAR, L_SHOULDER), bone(R_COLLAR, R_SHOULDER));

    // Torso: pelvis, waist, rib cage, upper chest. Order matters little; each
    // joins what is there with its own blend radius.
    f.push(
        k.ell(k.v(0.0, -0.035, -0.01), DVec3::new(0.150, 0.115, 0.105)),
        0.0,
        b_pelvis,
        TORSO_PART,
    );
    f.push(
        k.ell(k.v(0.0, 0.13, -0.005), DVec3::new(0.132, 0.15, 0.098)),
        0.06 * s,
        b_sp1,
        TORSO_PART,
    );
    f.push(
        k.ell(k.v(0.0, 0.285, 0.0), DVec3::new(0.155, 0.165, 0.112)),
        0.05 * s,
        b_sp2,
        TORSO_PART,
    );
    f.push(
        k.ell(k.v(0.0, 0.39, -0.01), DVec3::new(0.15, 0.09, 0.095)),
        0.04 * s,
        b_sp3,
        TORSO_PART,
    );
    // Trapezius / shoulder girdle from the neck base out over the collar
    // joints: the inner half moves with spine3, the outer with the collars, so
    // every junction is between a joint and its parent or child.
    let girdle_mid = k.v(0.10, 0.455, -0.028);
    f.push_pair(
        k.cone(k.v(0.03, 0.455, -0.03), girdle_mid, 0.055, 0.053),
        0.05 * s,
        (bone(SPINE3, L_COLLAR), bone(SPINE3, R_COLLAR)),
        TORSO_PART,
    );
    f.push_pair(
        k.cone(girdle_mid, p[L_SHOULDER] + k.v(-0.01, 0.005, 0.0), 0.053, 0.05),
        0.05 * s,
        b_sh,
        TORSO_PART,
    );
}

/// Neck, skull, jaw, nose and ears.
fn neck_and_head(k: &Sizes, f: &mut Field) {
    let (s, p) = (k.s, k.p);
    let b_neck = bone(NECK, HEAD);
    let b_head = bone(HEAD, HEAD_TOP);

    // Neck and head.
    f.push(
        k.cone(
            p[NECK] + k.v(0.0, -0.06, 0.0),
            p[HEAD] + k.v(0.0, 0.01, 0.0),
            0.058,
            0.054,
        ),
        0.03 * s,
        b_neck,
        HEAD_PART,
    );
    f.push(
        k.ell(k.v(0.0, 0.69, -0.008), DVec3::new(0.078, 0.112, 0.097)),
        0.03 * s,
        b_head,
        HEAD_PART,
    );
    // Jaw and chin.
    f.push(
        k.ell(k.v(0.0, 0.625, 0.03), DVec3::new(0.06, 0.055, 0.065)),
        0.03 * s,
        b_head,
        HEAD_PART,
    );
    // Nose and ears: small hints, enough to tell front from back in pictures.
    f.push(
        k.ell(k.v(0.0, 0.668, 0.094), DVec3::new(0.014, 0.022, 0.018)),
        0.012 * s,
        b_head,
        HEAD_PART,
    );
    f.push_pair(
        k.ell(k.v(0.076, 0.675, -0.01), DVec3::new(0.012, 0.028, 0.018)),
        0.012 * s,
        (b_head, b_head),
        HEAD_PART,
    );
}

/// Shoulders, arms and hands.
fn arms(k: &Sizes, f: &mut Field) {
    let (s, p) = (k.s, k.p);
    let b_sh = (bone(L_COLLAR, L_SHOULDER), bone(R_COLLAR, R_SHOULDER));
    let b_upper = (bone(L_SHOULDER, L_ELBOW), bone(R_SHOULDER, R_ELBOW));
    let b_fore = (bone(L_ELBOW, L_WRIST), bone(R_ELBOW, R_WRIST));
    let b_palm = (bone(L_WRIST, L_HAND), bone(R_WRIST, R_HAND));
    let b_fing = (bone(L_HAND, L_FINGERTIP), bone(R_HAND, R_FINGERTIP));

    // Arms (palms down, thumbs forward as in SMPL's T-pose).
    f.push_pair(
        k.ell(p[L_SHOULDER] + k.v(0.0, 0.005, 0.0), DVec3::new(0.065, 0.058, 0.058)),
        0.035 * s,
        b_sh,
        ARMS_PART,
    );
    f.push_pair(
        k.cone(p[L_SHOULDER], p[L_ELBOW], 0.05, 0.036),
        0.03 * s,
        b_upper,
        ARMS_PART,
    );
    f.push_pair(
        k.cone(p[L_ELBOW] + k.v(0.01, 0.0, 0.0), p[L_WRIST], 0.04, 0.027),
        0.03 * s,
        b_fore,
        ARMS_PART,
    );
    f.push_pair(
        k.rbox(
            p[L_WRIST] + k.v(0.048, 0.0, 0.004),
            DVec3::new(0.035, 0.004, 0.028),
            0.012,
        ),
        0.025 * s,
        b_palm,
        HANDS_PART,
    );
    f.push_pair(
        k.rbox(
            p[L_HAND] + k.v(0.045, -0.004, 0.001),
            DVec3::new(0.04, 0.002, 0.028),
            0.009,
        ),
        0.02 * s,
        b_fing,
        HANDS_PART,
    );
    f.push_pair(
        k.cone(
            p[L_WRIST] + k.v(0.025, -0.004, 0.028),
            p[L_WRIST] + k.v(0.085, -0.01, 0.062),
            0.014,
            0.0095,
        ),
        0.015 * s,
        b_palm,
        HANDS_PART,
    );
}

/// Thighs, knees, shanks and feet.
fn legs(k: &Sizes, f: &mut Field) {
    let (s, p) = (k.s, k.p);
    let b_thigh = (bone(L_HIP, L_KNEE), bone(R_HIP, R_KNEE));
    let b_shank = (bone(L_KNEE, L_ANKLE), bone(R_KNEE, R_ANKLE));
    let b_foot = (bone(L_ANKLE, L_FOOT), bone(R_ANKLE, R_FOOT));

    // Legs.
    f.push_pair(
        k.cone(p[L_HIP] + k.v(-0.005, 0.03, -0.005), p[L_KNEE], 0.088, 0.052),
        0.05 * s,
        b_thigh,
        LEGS_PART,
    );
    f.push_pair(
        k.ell(p[L_KNEE] + k.v(0.0, 0.01, 0.008), DVec3::new(0.05, 0.06, 0.05)),
        0.03 * s,
        b_shank,
        LEGS_PART,
    );
    f.push_pair(
        k.cone(p[L_KNEE], p[L_ANKLE] + k.v(0.0, 0.01, 0.0), 0.047, 0.033),
        0.02 * s,
        b_shank,
        LEGS_PART,
    );
    f.push_pair(
        k.ell(p[L_KNEE] + k.v(0.003, -0.14, -0.022), DVec3::new(0.048, 0.12, 0.052)),
        0.04 * s,
        b_shank,
        LEGS_PART,
    );
    // Foot: heel, instep and toes (hidden in the boot, but present and closed).
    f.push_pair(
        k.ell(p[L_ANKLE] + k.v(0.0, -0.02, -0.015), DVec3::new(0.035, 0.05, 0.05)),
        0.02 * s,
        b_foot,
        FEET_PART,
    );
    f.push_pair(
        k.cone(
            p[L_ANKLE] + k.v(0.0, -0.045, -0.03),
            p[L_TOE] + k.v(0.0, 0.0, -0.02),
            0.035,
            0.02,
        ),
        0.03 * s,
        b_foot,
        FEET_PART,
    );
    f.push_pair(
        k.ell(p[L_FOOT] + k.v(0.0, 0.0, -0.02), DVec3::new(0.045, 0.028, 0.06)),
        0.03 * s,
        b_foot,
        FEET_PART,
    );
}

/// One long-track boot around the left (`side` = 1) or right (`side` = −1)
/// foot: a low-cut shell slightly larger than the foot with a flat sole.
pub(crate) fn boot_field(sk: &Skeleton, side: f64) -> (Field, f64) {
    let s = sk.scale;
    let a = sk.points[if side > 0.0 { L_ANKLE } else { R_ANKLE }];
    let toe = sk.points[if side > 0.0 { L_TOE } else { R_TOE }];
    let bone_i = if side > 0.0 {
        bone(L_ANKLE, L_FOOT)
    } else {
        bone(R_ANKLE, R_FOOT)
    };
    let v = |x: f64, y: f64, z: f64| DVec3::new(x * side, y, z) * s;
    let mut f = Field { prims: Vec::new() };
    f.push(
        Shape::RoundCone {
            a: a + v(0.0, -0.04, -0.045),
            b: toe + v(0.0, 0.0, -0.005),
            ra: 0.05 * s,
            rb: 0.033 * s,
        },
        0.0,
        bone_i,
        SKATES_PART,
    );
    f.push(
        Shape::RoundCone {
            a: a + v(0.0, -0.03, -0.02),
            b: a + v(0.0, 0.055, -0.015),
            ra: 0.052 * s,
            rb: 0.046 * s,
        },
        0.03 * s,
        bone_i,
        SKATES_PART,
    );
    // The sole plane: the boot is cut flat 1 cm below the bare sole.
    (f, sk.sole_y() - 0.01 * s)
}
