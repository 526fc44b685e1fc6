//! Polygonisation of the body field (naive surface nets on a regular grid, then
//! tangential relaxation and projection back onto the zero set) and the mesh
//! checks the built-in body must pass: closed, two-manifold, outward-facing.

use super::sdf::Field;
use glam::DVec3;
use std::collections::HashMap;

/// A triangle mesh being assembled.
#[derive(Debug, Clone, Default)]
pub(crate) struct Mesh {
    pub verts: Vec<DVec3>,
    pub tris: Vec<[u32; 3]>,
}

impl Mesh {
    /// Appends `other`, renumbering its indices.
    pub fn append(&mut self, other: &Mesh) {
        let base = self.verts.len() as u32;
        self.verts.extend_from_slice(&other.verts);
        self.tris
            .extend(other.tris.iter().map(|t| [t[0] + base, t[1] + base, t[2] + base]));
    }
}

/// A field, optionally cut flat by the half-space `y >= floor` (boot soles).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Solid<'a> {
    pub field: &'a Field,
    pub floor: Option<f64>,
}

impl Solid<'_> {
    pub fn eval(&self, p: DVec3) -> f64 {
        let d = self.field.eval(p);
        match self.floor {
            Some(f) => d.max(f - p.y),
            None => d,
        }
    }

    pub fn grad(&self, p: DVec3, eps: f64) -> DVec3 {
        let e = [
            DVec3::new(eps, 0.0, 0.0),
            DVec3::new(0.0, eps, 0.0),
            DVec3::new(0.0, 0.0, eps),
        ];
        DVec3::new(
            self.eval(p + e[0]) - self.eval(p - e[0]),
            self.eval(p + e[1]) - self.eval(p - e[1]),
            self.eval(p + e[2]) - self.eval(p - e[2]),
        ) / (2.0 * eps)
    }
}

/// Samples the solid on a grid of spacing `h` whose origin is shifted by
/// `shift` cells (a fraction), and extracts a closed surface-nets mesh. Returns
/// the mesh with vertices at the mean of their cell's edge crossings.
pub(crate) fn surface_nets(solid: Solid, h: f64, shift: DVec3) -> Mesh {
    let (mut lo, hi) = solid.field.bbox();
    if let Some(f) = solid.floor {
        lo.y = lo.y.max(f);
    }
    let origin = lo - DVec3::splat(2.0 * h) + shift * h;
    let n = ((hi - origin) / h).ceil().as_uvec3() + glam::UVec3::splat(3);
    let (nx, ny, nz) = (n.x as usize, n.y as usize, n.z as usize);
    let idx = |i: usize, j: usize, k: usize| (k * ny + j) * nx + i;
    let pos = |i: usize, j: usize, k: usize| origin + DVec3::new(i as f64, j as f64, k as f64) * h;

    // Values, evaluated block by block with far primitives culled.
    let mut val = vec![1.0f64; nx * ny * nz];
    const B: usize = 8;
    let band = 4.0 * h + 0.08;
    let block_r = (B as f64) * h * 0.5 * 3f64.sqrt();
    let mut active: Vec<u16> = Vec::new();
    for bk in (0..nz).step_by(B) {
        for bj in (0..ny).step_by(B) {
            for bi in (0..nx).step_by(B) {
                let c = pos(bi, bj, bk) + DVec3::splat((B as f64 - 1.0) * 0.5 * h);
                active.clear();
                for (pi, pr) in solid.field.prims.iter().enumerate() {
                    if (c - pr.centre).length() - pr.radius - block_r < band {
                        active.push(pi as u16);
                    }
                }
                if active.is_empty() {
                    continue;
                }
                for k in bk..(bk + B).min(nz) {
                    for j in bj..(bj + B).min(ny) {
                        for i in bi..(bi + B).min(nx) {
                            let p = pos(i, j, k);
                            let mut d = solid.field.eval_subset(p, &active);
                            if let Some(f) = solid.floor {
                                d = d.max(f - p.y);
                            }
                            val[idx(i, j, k)] = d;
                        }
                    }
                }
            }
        }
    }

    // One vertex per cell that the surface crosses.
    const CORNERS: [[usize; 3]; 8] = [
        [0, 0, 0],
        [1, 0, 0],
        [0, 1, 0],
        [1, 1, 0],
        [0, 0, 1],
        [1, 0, 1],
        [0, 1, 1],
        [1, 1, 1],
    ];
    const EDGES: [[usize; 2]; 12] = [
        [0, 1],
        [2, 3],
        [4, 5],
        [6, 7],
        [0, 2],
        [1, 3],
        [4, 6],
        [5, 7],
        [0, 4],
        [1, 5],
        [2, 6],
        [3, 7],
    ];
    let cidx = |i: usize, j: usize, k: usize| (k * (ny - 1) + j) * (nx - 1) + i;
    let mut cell_vert = vec![u32::MAX; (nx - 1) * (ny - 1) * (nz - 1)];
    let mut mesh = Mesh::default();
    for k in 0..nz - 1 {
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                let mut v = [0.0; 8];
                let mut inside = 0;
                for (c, o) in CORNERS.iter().enumerate() {
                    v[c] = val[idx(i + o[0], j + o[1], k + o[2])];
                    if v[c] < 0.0 {
                        inside += 1;
                    }
                }
                if inside == 0 || inside == 8 {
                    continue;
                }
                let mut sum = DVec3::ZERO;
                let mut cnt = 0.0;
                for e in EDGES {
                    let (a, b) = (v[e[0]], v[e[1]]);
                    if (a < 0.0) != (b < 0.0) {
                        let t = a / (a - b);
                        let pa = DVec3::new(
                            CORNERS[e[0]][0] as f64,
                            CORNERS[e[0]][1] as f64,
                            CORNERS[e[0]][2] as f64,
                        );
                        let pb = DVec3::new(
                            CORNERS[e[1]][0] as f64,
                            CORNERS[e[1]][1] as f64,
                            CORNERS[e[1]][2] as f64,
                        );
                        sum += pa + (pb - pa) * t;
                        cnt += 1.0;
                    }
                }
                cell_vert[cidx(i, j, k)] = mesh.verts.len() as u32;
                mesh.verts.push(pos(i, j, k) + sum / cnt * h);
            }
        }
    }

    // One quad per grid edge with a sign change, from the four cells around it,
    // wound so its normal points from inside to outside.
    for k in 1..nz - 1 {
        for j in 1..ny - 1 {
            for i in 1..nx - 1 {
                let here = val[idx(i, j, k)] < 0.0;
                for axis in 0..3 {
                    let (i2, j2, k2) = match axis {
                        0 => (i + 1, j, k),
                        1 => (i, j + 1, k),
                        _ => (i, j, k + 1),
                    };
                    if i2 >= nx || j2 >= ny || k2 >= nz {
                        continue;
                    }
                    let there = val[idx(i2, j2, k2)] < 0.0;
                    if here == there {
                        continue;
                    }
                    // The two other axes in right-handed order (axis, b, c).
                    let cell = |db: usize, dc: usize| -> u32 {
                        let (mut ci, mut cj, mut ck) = (i, j, k);
                        match axis {
                            0 => {
                                cj = cj + db - 1;
                                ck = ck + dc - 1;
                            }
                            1 => {
                                ck = ck + db - 1;
                                ci = ci + dc - 1;
                            }
                            _ => {
                                ci = ci + db - 1;
                                cj = cj + dc - 1;
                            }
                        }
                        cell_vert[cidx(ci, cj, ck)]
                    };
                    let mut q = [cell(0, 0), cell(1, 0), cell(1, 1), cell(0, 1)];
                    if !here {
                        q.reverse();
                    }
                    let p = |x: u32| mesh.verts[x as usize];
                    if (p(q[0]) - p(q[2])).length_squared() <= (p(q[1]) - p(q[3])).length_squared() {
                        mesh.tris.push([q[0], q[1], q[2]]);
                        mesh.tris.push([q[0], q[2], q[3]]);
                    } else {
                        mesh.tris.push([q[0], q[1], q[3]]);
                        mesh.tris.push([q[1], q[2], q[3]]);
                    }
                }
            }
        }
    }
    mesh
}

/// Evens out triangle sizes by tangential Laplacian smoothing and pulls every
/// vertex back onto the zero set, so the mesh follows the designed surface
/// instead of the grid's staircase. Steps are capped at a fraction of a cell,
/// which keeps triangles from folding over.
pub(crate) fn relax(mesh: &mut Mesh, solid: Solid, h: f64, iters: usize) {
    let nv = mesh.verts.len();
    let mut nbr: Vec<Vec<u32>> = vec![Vec::new(); nv];
    for t in &mesh.tris {
        for e in 0..3 {
            let (a, b) = (t[e], t[(e + 1) % 3]);
            if !nbr[a as usize].contains(&b) {
                nbr[a as usize].push(b);
            }
            if !nbr[b as usize].contains(&a) {
                nbr[b as usize].push(a);
            }
        }
    }
    let eps = h * 0.05;
    let project = |mut p: DVec3| {
        for _ in 0..3 {
            let d = solid.eval(p);
            let g = solid.grad(p, eps);
            let g2 = g.length_squared();
            if g2 < 1e-12 {
                break;
            }
            let step = g * (d / g2);
            let len = step.length();
            p -= if len > 0.5 * h { step * (0.5 * h / len) } else { step };
            if d.abs() < 1e-7 {
                break;
            }
        }
        p
    };
    let mut next = mesh.verts.clone();
    for it in 0..=iters {
        if it < iters {
            for (i, n) in nbr.iter().enumerate() {
                let p = mesh.verts[i];
                let avg = n.iter().map(|&j| mesh.verts[j as usize]).sum::<DVec3>() / n.len() as f64;
                let g = solid.grad(p, eps).normalize_or_zero();
                let mut d = avg - p;
                d -= g * g.dot(d);
                let len = d.length();
                let cap = 0.3 * h;
                next[i] = p + if len > cap { d * (cap / len) } else { d } * 0.6;
            }
        } else {
            next.copy_from_slice(&mesh.verts);
        }
        for p in &mut next {
            *p = project(*p);
        }
        std::mem::swap(&mut mesh.verts, &mut next);
    }
}

/// Checks that the triangles form closed two-manifold surfaces: every
/// undirected edge used by exactly two triangles in opposite directions, and the
/// triangles around each vertex forming a single fan. Returns the first problem.
pub(crate) fn check_closed_manifold(tris: &[[u32; 3]], nverts: usize) -> Result<(), String> {
    let mut directed: HashMap<(u32, u32), u32> = HashMap::with_capacity(tris.len() * 3);
    for (ti, t) in tris.iter().enumerate() {
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            return Err(format!("triangle {ti} is degenerate: {t:?}"));
        }
        for e in 0..3 {
            let key = (t[e], t[(e + 1) % 3]);
            if directed.insert(key, ti as u32).is_some() {
                return Err(format!("directed edge {key:?} used twice"));
            }
        }
    }
    for &(a, b) in directed.keys() {
        if !directed.contains_key(&(b, a)) {
            return Err(format!("edge ({a},{b}) has no opposite (open boundary)"));
        }
    }
    // Vertex fans: follow next-edge around each vertex and count cycles.
    let mut out: Vec<Vec<(u32, u32)>> = vec![Vec::new(); nverts];
    for t in tris {
        for e in 0..3 {
            // Around vertex t[e]: the triangle maps neighbour t[e+1] to t[e+2].
            out[t[e] as usize].push((t[(e + 1) % 3], t[(e + 2) % 3]));
        }
    }
    for (v, fan) in out.iter().enumerate() {
        if fan.is_empty() {
            return Err(format!("vertex {v} is used by no triangle"));
        }
        let next: HashMap<u32, u32> = fan.iter().copied().collect();
        let start = fan[0].0;
        let mut cur = start;
        let mut steps = 0;
        loop {
            cur = next[&cur];
            steps += 1;
            if cur == start {
                break;
            }
            if steps > fan.len() {
                return Err(format!("vertex {v}: fan is broken"));
            }
        }
        if steps != fan.len() {
            return Err(format!("vertex {v} joins {} triangles in more than one fan", fan.len()));
        }
    }
    Ok(())
}

/// Signed volume enclosed by the triangles (positive for outward-facing,
/// counter-clockwise-from-outside winding).
pub(crate) fn signed_volume(verts: &[DVec3], tris: &[[u32; 3]]) -> f64 {
    tris.iter()
        .map(|t| {
            let (a, b, c) = (verts[t[0] as usize], verts[t[1] as usize], verts[t[2] as usize]);
            a.dot(b.cross(c)) / 6.0
        })
        .sum()
}

/// Number of connected components (by shared vertices).
#[cfg(test)]
pub(crate) fn components(tris: &[[u32; 3]], nverts: usize) -> usize {
    let mut parent: Vec<u32> = (0..nverts as u32).collect();
    fn find(p: &mut [u32], mut x: u32) -> u32 {
        while p[x as usize] != x {
            p[x as usize] = p[p[x as usize] as usize];
            x = p[x as usize];
        }
        x
    }
    for t in tris {
        let a = find(&mut parent, t[0]);
        for &o in &t[1..] {
            let b = find(&mut parent, o);
            if a != b {
                parent[b as usize] = a;
            }
        }
    }
    (0..nverts as u32).filter(|&v| find(&mut parent, v) == v).count()
}
