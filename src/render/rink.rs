//! The long-track rink around the straight, as one static mesh for the
//! body pass: the ice, the lane lines, the ISU track's coloured lane
//! markings and the boards with their padding.
//!
//! Dimensions (ISU Special Regulations, rule 253): 400 m double track of two
//! 4 m lanes, inner curve radius 26 m, straights 111.98 m, a 4 m warm-up lane
//! inside; boards 1.2 m high with crash padding at least 2 m outside the
//! outer lane. Only the straight the cameras see is modelled here; the
//! curves are beyond every camera's view of the set-ups along the straight.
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
        let n = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let base = self.parts.len() as u32;
        for (du, dv) in [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)] {
            for k in 0..3 {
                self.positions.push((a[k] + du * u[k] + dv * v[k]) as f32);
                self.normals.push((n[k] / l) as f32);
            }
            self.parts.push(part);
        }
        self.faces.extend([base, base + 2, base + 1, base, base + 3, base + 2]);
    }
}

/// The straight around x in `[x0, x1]` (the part the cameras see, with room
/// for the front camera's view), the skater's lane centred on `lane_z`.
pub fn straight(x0: f64, x1: f64, lane_z: f64) -> Mesh {
    let mut m = Mesh::default();
    let (xa, xb) = (x0 - 40.0, x1 + 40.0);
    let len = xb - xa;
    // Ice, from the infield to the boards: the skater's lane is the inner
    // one; the outer lane and then the boards lie to its right (+z).
    let (inner, outer) = (
        lane_z - 0.5 * LANE_M - LANE_M - 6.0,
        lane_z + 0.5 * LANE_M + LANE_M + 3.0,
    );
    m.quad([xa, 0.0, outer], [len, 0.0, 0.0], [0.0, 0.0, inner - outer], ICE);
    // Lane lines (5 cm) at the edges of both lanes and of the warm-up lane.
    let y = 0.002;
    for z in [-1.5, -0.5, 0.5, 1.5] {
        let zc = lane_z + z * LANE_M;
        m.quad([xa, y, zc + 0.025], [len, 0.0, 0.0], [0.0, 0.0, -0.05], WHITE);
    }
    // Lane markings: blocks every 10 m along the outer lane's edge, alternating
    // blue and red (the colours of the inner and outer lane's start).
    let mut k = 0;
    let mut x = (xa / 10.0).ceil() * 10.0;
    while x < xb {
        let part = if k % 2 == 0 { BLUE } else { RED };
        let zc = lane_z + 1.5 * LANE_M;
        m.quad([x - 0.25, 2.0 * y, zc + 0.1], [0.5, 0.0, 0.0], [0.0, 0.0, -0.2], part);
        x += 10.0;
        k += 1;
    }
    // Boards 1.2 m high beyond the outer lane, padding in front of them.
    let zb = outer;
    m.quad([xa, 0.0, zb], [0.0, 1.2, 0.0], [len, 0.0, 0.0], BOARD);
    m.quad([xa, 0.0, zb - 0.4], [0.0, 0.9, 0.0], [len, 0.0, 0.0], PADDING);
    m.quad([xa, 0.9, zb - 0.4], [0.0, 0.0, 0.4], [len, 0.0, 0.0], PADDING);
    // The infield's low barrier.
    m.quad([xa, 0.0, inner], [len, 0.0, 0.0], [0.0, 0.6, 0.0], BOARD);
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ice_faces_up_and_the_boards_face_the_lane() {
        let m = straight(0.0, 40.0, 0.0);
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
}
