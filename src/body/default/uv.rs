//! The built-in body's texture layout: a box projection per body part and
//! side, packed into one square atlas at one texel density, so a texture
//! painted for it (in any tool that reads the exported `vt`/`ft`) lands on
//! the body undistorted to within the projection's slant.
//!
//! The surface comes from an implicit function, so there is no natural
//! parametrisation to reuse. Each triangle goes to the chart of its part,
//! the side of the body it lies on (x ≥ 0 or not, so left and right limbs
//! never share texels) and the axis its rest normal is closest to; within a
//! chart it is projected along that axis, seen from outside (not mirrored).
//! Charts of a part's front, back and sides meet at seams, which `ft`
//! expresses: a vertex on a seam has a coordinate in each chart.

use crate::body::UvMap;
use glam::DVec3;
use std::collections::BTreeMap;

/// Space between charts, metres of the body's surface (a few texels of a
/// 1024² texture), so that filtering and mip levels do not bleed.
const GAP_M: f64 = 0.012;

/// The atlas of a mesh: rest vertices `[V*3]`, triangles, a part per vertex.
pub fn atlas(verts: &[f64], faces: &[u32], parts: &[u8]) -> UvMap {
    layout(verts, faces, parts).0
}

/// The atlas, the chart of every triangle and each chart's rectangle in
/// texture coordinates (u0, v0, u1, v1).
fn layout(verts: &[f64], faces: &[u32], parts: &[u8]) -> (UvMap, Vec<usize>, Vec<[f64; 4]>) {
    let p = |i: u32| DVec3::from_slice(&verts[3 * i as usize..3 * i as usize + 3]);
    // Chart of every triangle: (part, side, axis 0..6 as +x −x +y −y +z −z).
    let mut charts: BTreeMap<(u8, bool, u8), Vec<usize>> = BTreeMap::new();
    for (t, f) in faces.chunks_exact(3).enumerate() {
        let (a, b, c) = (p(f[0]), p(f[1]), p(f[2]));
        let n = (b - a).cross(c - a);
        let k = (0..3).max_by(|&i, &j| n[i].abs().total_cmp(&n[j].abs())).unwrap_or(2);
        let axis = (2 * k + usize::from(n[k] < 0.0)) as u8;
        let left = (a + b + c).x >= 0.0;
        charts.entry((parts[f[0] as usize], left, axis)).or_default().push(t);
    }
    // Each chart's projection (right, up as seen from outside along its
    // axis) and its bounds.
    let project = |axis: u8, q: DVec3| -> (f64, f64) {
        match axis {
            0 => (-q.z, q.y),
            1 => (q.z, q.y),
            2 => (q.x, -q.z),
            3 => (q.x, q.z),
            4 => (q.x, q.y),
            _ => (-q.x, q.y),
        }
    };
    struct Chart {
        tris: Vec<usize>,
        axis: u8,
        lo: (f64, f64),
        size: (f64, f64),
    }
    let mut list: Vec<Chart> = charts
        .into_iter()
        .map(|((_, _, axis), tris)| {
            let (mut lo, mut hi) = ((f64::MAX, f64::MAX), (f64::MIN, f64::MIN));
            for &t in &tris {
                for &v in &faces[3 * t..3 * t + 3] {
                    let (u, w) = project(axis, p(v));
                    lo = (lo.0.min(u), lo.1.min(w));
                    hi = (hi.0.max(u), hi.1.max(w));
                }
            }
            Chart {
                tris,
                axis,
                lo,
                size: (hi.0 - lo.0, hi.1 - lo.1),
            }
        })
        .collect();
    // Shelves, tallest charts first, in a square grown until all fit.
    list.sort_by(|a, b| b.size.1.total_cmp(&a.size.1).then(b.size.0.total_cmp(&a.size.0)));
    let area: f64 = list.iter().map(|c| (c.size.0 + GAP_M) * (c.size.1 + GAP_M)).sum();
    let mut side = area.sqrt();
    let origins = loop {
        let mut at = Vec::with_capacity(list.len());
        let (mut x, mut y, mut shelf) = (GAP_M, GAP_M, 0.0f64);
        let mut fits = true;
        for c in &list {
            if x + c.size.0 + GAP_M > side {
                x = GAP_M;
                y += shelf + GAP_M;
                shelf = 0.0;
            }
            if x + c.size.0 + GAP_M > side || y + c.size.1 + GAP_M > side {
                fits = false;
                break;
            }
            at.push((x, y));
            x += c.size.0 + GAP_M;
            shelf = shelf.max(c.size.1);
        }
        if fits {
            break at;
        }
        side *= 1.05;
    };
    // One coordinate per (vertex, chart); v counts up from the bottom row.
    let mut coords = Vec::new();
    let mut ft = vec![0u32; faces.len()];
    let mut chart_of = vec![0usize; faces.len() / 3];
    let mut rects = Vec::with_capacity(list.len());
    for (ci, (c, &(ox, oy))) in list.iter().zip(&origins).enumerate() {
        rects.push([ox / side, oy / side, (ox + c.size.0) / side, (oy + c.size.1) / side]);
        let mut index: BTreeMap<u32, u32> = BTreeMap::new();
        for &t in &c.tris {
            chart_of[t] = ci;
            for k in 0..3 {
                let v = faces[3 * t + k];
                let id = *index.entry(v).or_insert_with(|| {
                    let (u, w) = project(c.axis, p(v));
                    coords.push((ox + u - c.lo.0) / side);
                    coords.push((oy + w - c.lo.1) / side);
                    (coords.len() / 2 - 1) as u32
                });
                ft[3 * t + k] = id;
            }
        }
    }
    (UvMap { coords, faces: ft }, chart_of, rects)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Charts lie inside the image and apart; every triangle lies in its
    /// chart, turns the same way as seen from outside (nothing mirrored),
    /// and keeps at least 1/√3 of its area at the atlas's one density (a
    /// projection along the axis nearest its normal).
    #[test]
    fn the_built_in_atlas_is_packed_inside_the_image_without_overlaps() {
        let m = crate::body::default_body(&crate::body::DefaultBodyOptions {
            target_vertices: 4000,
            ..Default::default()
        });
        let (uv, chart_of, rects) = layout(&m.v_template, &m.faces, m.part_labels.as_ref().unwrap());
        assert_eq!(Some(&uv), m.uv.as_ref(), "the built-in body carries this atlas");
        assert!(rects.len() >= 40, "{} charts", rects.len());
        for (i, a) in rects.iter().enumerate() {
            assert!(a[0] > 0.0 && a[1] > 0.0 && a[2] < 1.0 && a[3] < 1.0, "chart {i}: {a:?}");
            for b in &rects[i + 1..] {
                assert!(
                    a[2] < b[0] || b[2] < a[0] || a[3] < b[1] || b[3] < a[1],
                    "{a:?} and {b:?} overlap"
                );
            }
        }
        let p = |i: u32| DVec3::from_slice(&m.v_template[3 * i as usize..3 * i as usize + 3]);
        let q = |i: u32| (uv.coords[2 * i as usize], uv.coords[2 * i as usize + 1]);
        let mut density = Vec::new();
        for ((f, t), &c) in m.faces.chunks_exact(3).zip(uv.faces.chunks_exact(3)).zip(&chart_of) {
            let r = rects[c];
            for &k in t {
                let (u, v) = q(k);
                assert!(u >= r[0] - 1e-12 && u <= r[2] + 1e-12 && v >= r[1] - 1e-12 && v <= r[3] + 1e-12);
            }
            let (a, b, d) = (q(t[0]), q(t[1]), q(t[2]));
            let signed = 0.5 * ((b.0 - a.0) * (d.1 - a.1) - (b.1 - a.1) * (d.0 - a.0));
            let area3 = 0.5 * (p(f[1]) - p(f[0])).cross(p(f[2]) - p(f[0])).length();
            if area3 > 1e-10 {
                assert!(signed >= 0.0, "a triangle is mirrored in the atlas");
                density.push(signed / area3);
            }
        }
        let hi = density.iter().cloned().fold(0.0, f64::max);
        let lo = density.iter().cloned().fold(f64::MAX, f64::min);
        // Atlas area per surface area is 1/side² × cos(normal, axis).
        assert!(lo >= hi / 3f64.sqrt() * (1.0 - 1e-9), "density {lo} to {hi}");
    }
}
