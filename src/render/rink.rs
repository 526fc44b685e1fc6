//! The long-track rink, as one static mesh for the body pass: the ice, the
//! lane lines of the 400 m double track with its curves, the coloured lane
//! markings and the boards with their padding; with [`arena`], the indoor
//! oval's hall around it (stands, walls, the ceiling and its light rigs).
//!
//! Dimensions (ISU Special Regulations, rule 253): 400 m double track of two
//! 4 m lanes, inner curve radius 26 m, straights 111.98 m, a 4 m warm-up lane
//! inside; boards 1.2 m high with crash padding at least 2 m outside the
//! outer lane.
//!
//! Frame: OpenSim ground, x along the straight, y up, z to the skater's
//! right; the skater's lane is centred on `lane_z`.

/// Part labels of the rink (glsl/body.frag's SCENE colours).
pub const ICE: u32 = 7;
/// White lane lines.
pub const WHITE: u32 = 8;
/// Blue marking blocks.
pub const BLUE: u32 = 9;
/// Red marking blocks.
pub const RED: u32 = 10;
/// Board faces.
pub const BOARD: u32 = 11;
/// Crash padding.
pub const PADDING: u32 = 12;
/// The stands' tiers (seats and spectators, painted in glsl/body.frag).
pub const STANDS: u32 = 13;
/// The hall's walls.
pub const WALL: u32 = 14;
/// The ceiling.
pub const CEILING: u32 = 15;
/// The ceiling's light rigs (drawn emissive).
pub const LIGHT: u32 = 16;

/// Lane width (m).
pub const LANE_M: f64 = 4.0;
/// Straight length (m).
pub const STRAIGHT_M: f64 = 111.98;

/// Positions, normals, parts and triangles of a scene mesh.
#[derive(Debug, Clone, Default)]
pub struct Mesh {
    /// `[N*3]`.
    pub positions: Vec<f32>,
    /// `[N*3]`.
    pub normals: Vec<f32>,
    /// `[N]`.
    pub parts: Vec<u32>,
    /// Triangles, wound as the body pass culls: seen from the side the
    /// normal points to (checked by rendering in tests/render_body.rs).
    pub faces: Vec<u32>,
}

impl Mesh {
    /// A rectangle with corners `a`, `a+u`, `a+u+v`, `a+v`, facing `u × v`.
    fn quad(&mut self, a: [f64; 3], u: [f64; 3], v: [f64; 3], part: u32) {
        let corners = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
            .map(|(du, dv)| [0, 1, 2].map(|k| a[k] + du * u[k] + dv * v[k]));
        self.push_quad(corners, cross(u, v), part);
    }

    /// A quadrilateral through corners `c` in order (two triangles, both
    /// windings), facing (c1 − c0) × (c3 − c0): for pieces between two
    /// loops, which are not parallelograms in the curves.
    fn quad4(&mut self, c: [[f64; 3]; 4], part: u32) {
        self.push_quad(c, cross(sub(c[1], c[0]), sub(c[3], c[0])), part);
    }

    /// Corners `c` with the normal `n` (normalised here) and both windings:
    /// the rink is seen from either side of its walls.
    fn push_quad(&mut self, c: [[f64; 3]; 4], n: [f64; 3], part: u32) {
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let base = self.parts.len() as u32;
        for p in c {
            self.positions.extend(p.map(|x| x as f32));
            self.normals.extend(n.map(|x| (x / l) as f32));
            self.parts.push(part);
        }
        self.faces.extend([base, base + 2, base + 1, base, base + 3, base + 2]);
        self.faces.extend([base, base + 1, base + 2, base, base + 2, base + 3]);
    }
}

/// Points of the oval at radius `r` from the curves' centre line: front
/// straight (x from `xs` to `xe` at z = zc + r), east curve, back straight,
/// west curve, counter-clockwise seen from above, closed (the first point
/// again at the end).
fn oval_loop(xs: f64, xe: f64, zc: f64, r: f64, segments: usize) -> Vec<[f64; 2]> {
    let mut pts: Vec<[f64; 2]> = Vec::new();
    for i in 0..=segments {
        let phi = std::f64::consts::PI * i as f64 / segments as f64;
        pts.push([xe + r * phi.sin(), zc + r * phi.cos()]);
    }
    for i in 0..=segments {
        let phi = std::f64::consts::PI * i as f64 / segments as f64;
        pts.push([xs - r * phi.sin(), zc - r * phi.cos()]);
    }
    pts.push(pts[0]);
    pts
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(u: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ]
}

/// Inner radius of the skaters' inner lane in the curves (m).
pub const CURVE_RADIUS_M: f64 = 26.0;

/// The 400 m double track around the skater's path: the straight the path
/// lies on (x in `[x0, x1]`, centred on it), the two curves and the back
/// straight; the skater's lane (centred on `lane_z`) is the inner one, the
/// outer lane to its right (+z), the warm-up lane and the infield to its
/// left. Lane lines, the coloured blocks every 10 m, boards with padding
/// around the outside and a low barrier around the infield.
pub fn track(x0: f64, x1: f64, lane_z: f64) -> Mesh {
    let mut m = Mesh::default();
    let mid = 0.5 * (x0 + x1);
    let (xs, xe) = (mid - 0.5 * STRAIGHT_M, mid + 0.5 * STRAIGHT_M);
    let r_in = CURVE_RADIUS_M;
    // The curves' centre line: the inner lane's inner edge is r_in from it.
    let zc = lane_z - 0.5 * LANE_M - r_in;
    let r_board = r_in + 2.0 * LANE_M + 3.0;
    let r_infield = r_in - LANE_M - 2.0;
    // Ice over the whole oval.
    let pad = 5.0;
    m.quad(
        [xs - r_board - pad, 0.0, zc + r_board + pad],
        [xe - xs + 2.0 * (r_board + pad), 0.0, 0.0],
        [0.0, 0.0, -2.0 * (r_board + pad)],
        ICE,
    );
    let y = 0.002;
    // A flat band of half-width w along the oval at radius r, or a wall of
    // height h standing on it.
    let segments = 48;
    // Walls face the track: inwards for the boards, outwards for the infield.
    let oval = |m: &mut Mesh, r: f64, w: f64, h: f64, lift: f64, part: u32, inward: bool| {
        let pts = oval_loop(xs, xe, zc, r, segments);
        for win in pts.windows(2) {
            let (p, q) = (win[0], win[1]);
            let t = [q[0] - p[0], 0.0, q[1] - p[1]];
            if t[0].abs() + t[2].abs() < 1e-9 {
                continue;
            }
            if h > 0.0 && inward {
                m.quad([q[0], lift, q[1]], [-t[0], 0.0, -t[2]], [0.0, h, 0.0], part);
            } else if h > 0.0 {
                m.quad([p[0], lift, p[1]], t, [0.0, h, 0.0], part);
            } else {
                // Outward normal of a counter-clockwise loop seen from above.
                let l = (t[0] * t[0] + t[2] * t[2]).sqrt();
                let n = [t[2] / l * w, 0.0, -t[0] / l * w];
                let a = [p[0] - n[0], lift, p[1] - n[2]];
                m.quad(a, t, [2.0 * n[0], 0.0, 2.0 * n[2]], part);
            }
        }
    };
    // Lane lines (5 cm): the warm-up lane's inner edge and every lane edge.
    for k in [-1.0, 0.0, 1.0, 2.0] {
        oval(&mut m, r_in + k * LANE_M, 0.025, 0.0, y, WHITE, false);
    }
    // Blocks every 10 m along the outer lane's outer edge on the straights,
    // alternating blue and red.
    let zo = zc + r_in + 2.0 * LANE_M;
    let mut k = 0;
    let mut x = (xs / 10.0).ceil() * 10.0;
    while x < xe {
        let part = if k % 2 == 0 { BLUE } else { RED };
        m.quad([x - 0.25, 2.0 * y, zo + 0.1], [0.5, 0.0, 0.0], [0.0, 0.0, -0.2], part);
        m.quad(
            [x - 0.25, 2.0 * y, 2.0 * zc - zo + 0.1],
            [0.5, 0.0, 0.0],
            [0.0, 0.0, -0.2],
            part,
        );
        x += 10.0;
        k += 1;
    }
    // Boards 1.2 m high around the outside, padding 0.4 m in front of them;
    // the infield's low barrier.
    oval(&mut m, r_board, 0.0, 1.2, 0.0, BOARD, true);
    oval(&mut m, r_board - 0.4, 0.0, 0.9, 0.0, PADDING, true);
    oval(&mut m, r_board - 0.2, 0.2, 0.0, 0.9, PADDING, false);
    oval(&mut m, r_infield, 0.0, 0.6, 0.0, BOARD, false);
    m
}

/// The hall of an indoor 400 m oval around [`track`]'s rink (same
/// arguments): a 3 m concourse behind the boards, stands rising from 1 m to
/// 13 m over 24 m, the wall up to a ceiling 22 m above the ice, and the
/// ceiling's light rigs, rows of 6 × 0.8 m lamps every 8 m over the track.
/// Only colour comes from it (glsl/body.frag paints seats, spectators and
/// the advertising on the boards); it stands behind everything a camera
/// on the ice looks at, so no label or mask changes with it.
pub fn arena(x0: f64, x1: f64, lane_z: f64) -> Mesh {
    let mut m = Mesh::default();
    let mid = 0.5 * (x0 + x1);
    let (xs, xe) = (mid - 0.5 * STRAIGHT_M, mid + 0.5 * STRAIGHT_M);
    let zc = lane_z - 0.5 * LANE_M - CURVE_RADIUS_M;
    let r_board = CURVE_RADIUS_M + 2.0 * LANE_M + 3.0;
    let (r0, r1, y0, y1, roof) = (r_board + 3.0, r_board + 27.0, 1.0, 13.0, 22.0);
    let segments = 48;
    let inner = oval_loop(xs, xe, zc, r0, segments);
    let outer = oval_loop(xs, xe, zc, r1, segments);
    for (a, b) in inner.windows(2).zip(outer.windows(2)) {
        let (p, q, po) = (a[0], a[1], b[0]);
        let t = [q[0] - p[0], 0.0, q[1] - p[1]];
        if t[0].abs() + t[2].abs() < 1e-9 {
            continue;
        }
        // The stands' front wall, then the tiers from its top outwards and
        // up (the quad spans the segment and the slope: facing the track).
        m.quad([q[0], 0.0, q[1]], [-t[0], 0.0, -t[2]], [0.0, y0, 0.0], WALL);
        let qo = b[1];
        m.quad4(
            [
                [p[0], y0, p[1]],
                [po[0], y1, po[1]],
                [qo[0], y1, qo[1]],
                [q[0], y0, q[1]],
            ],
            STANDS,
        );
        // The back wall up to the roof.
        let to = [b[1][0] - po[0], 0.0, b[1][1] - po[1]];
        m.quad(
            [b[1][0], y1, b[1][1]],
            [-to[0], 0.0, -to[2]],
            [0.0, roof - y1, 0.0],
            WALL,
        );
    }
    let (lo, hi) = ([xs - r1, zc - r1], [xe + r1, zc + r1]);
    m.quad(
        [lo[0], roof, lo[1]],
        [hi[0] - lo[0], 0.0, 0.0],
        [0.0, 0.0, hi[1] - lo[1]],
        CEILING,
    );
    // Light rigs: two rows over the straights' lanes, every 8 m.
    for zr in [zc + CURVE_RADIUS_M + LANE_M, zc - CURVE_RADIUS_M - LANE_M] {
        let mut x = xs;
        while x <= xe {
            m.quad([x - 3.0, roof - 0.5, zr - 0.4], [6.0, 0.0, 0.0], [0.0, 0.0, 0.8], LIGHT);
            x += 8.0;
        }
    }
    m
}

impl Mesh {
    /// Appends another mesh (its indices moved past this one's vertices).
    pub fn append(&mut self, other: &Mesh) {
        let base = self.parts.len() as u32;
        self.positions.extend_from_slice(&other.positions);
        self.normals.extend_from_slice(&other.normals);
        self.parts.extend_from_slice(&other.parts);
        self.faces.extend(other.faces.iter().map(|&i| i + base));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ice_faces_up_and_the_boards_face_the_lane() {
        let m = track(0.0, 40.0, 0.0);
        for (i, &p) in m.parts.iter().enumerate() {
            let n = &m.normals[3 * i..3 * i + 3];
            match p {
                ICE | WHITE | BLUE | RED => assert!(n[1] > 0.99, "part {p} normal {n:?}"),
                _ => {}
            }
        }
        // The board quad's normal points back towards the lane (−z).
        let b = m.parts.iter().position(|&p| p == BOARD).unwrap();
        assert!(m.normals[3 * b + 2] < -0.99);
        assert!(m.faces.iter().all(|&i| (i as usize) < m.parts.len()));
    }

    #[test]
    fn the_hall_faces_the_track_and_stands_behind_the_boards() {
        let (x0, x1, lane) = (0.0, 40.0, 0.0);
        let mut m = track(x0, x1, lane);
        let rink_verts = m.parts.len();
        let hall = arena(x0, x1, lane);
        m.append(&hall);
        assert!(m.faces.iter().all(|&i| (i as usize) < m.parts.len()));
        // Seen from the skater's lane on the front straight, every stand and
        // wall quad faces the skater or is seen edge-on (its normal points
        // back towards the lane), and lies outside the boards.
        let eye = [20.0, 1.0, lane];
        let r_board = CURVE_RADIUS_M + 2.0 * LANE_M + 3.0;
        let zc = lane - 0.5 * LANE_M - CURVE_RADIUS_M;
        let (mut facing, mut total) = (0, 0);
        for i in rink_verts..m.parts.len() {
            let p = &m.positions[3 * i..3 * i + 3];
            let n = &m.normals[3 * i..3 * i + 3];
            match m.parts[i] {
                STANDS | WALL => {
                    total += 1;
                    let to_eye: f64 = (0..3).map(|k| (eye[k] - p[k] as f64) * n[k] as f64).sum();
                    facing += (to_eye > 0.0) as usize;
                    // Outside the boards: beyond r_board from the oval's centre line.
                    let dz = (p[2] as f64 - zc).abs();
                    let on_straight =
                        (p[0] as f64) > 20.0 - 0.5 * STRAIGHT_M && (p[0] as f64) < 20.0 + 0.5 * STRAIGHT_M;
                    if on_straight {
                        assert!(dz > r_board + 2.9, "hall point {p:?} inside the boards");
                    }
                }
                CEILING | LIGHT => assert!(n[1].abs() > 0.99 && p[1] > 21.0, "{p:?} {n:?}"),
                other => panic!("the hall has part {other}"),
            }
        }
        assert!(
            facing * 10 > total * 9,
            "{facing} of {total} hall vertices face the lane"
        );
    }
}
