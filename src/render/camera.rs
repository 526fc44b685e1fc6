//! Pinhole cameras as the dataset writes them: intrinsics K from the focal
//! length and sensor width (Blender's convention, 36 mm), extrinsics
//! world → camera [R | t] in the OpenCV frame (x right, y down, z forward), no
//! distortion. The same numbers drive the rasteriser and the label projection.

use glam::{DMat3, DVec3};

/// One camera.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Camera {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length in pixels (square pixels).
    pub fx: f64,
    /// Focal length in pixels along y.
    pub fy: f64,
    /// Principal point x in pixels.
    pub cx: f64,
    /// Principal point y in pixels.
    pub cy: f64,
    /// Rotation world → camera, row-major (rows are the camera axes in world).
    pub r: [[f64; 3]; 3],
    /// Translation world → camera: x_cam = R x_world + t.
    pub t: [f64; 3],
}

impl Camera {
    /// A camera at `eye` looking at `target`, world `up` (Y), with a lens of
    /// `focal_mm` on a sensor `sensor_mm` wide fitted to the image width.
    pub fn look_at(
        eye: DVec3,
        target: DVec3,
        up: DVec3,
        focal_mm: f64,
        sensor_mm: f64,
        width: u32,
        height: u32,
    ) -> Camera {
        let z = (target - eye).normalize();
        let x = z.cross(up).normalize();
        let y = z.cross(x);
        let r = [x.to_array(), y.to_array(), z.to_array()];
        let rm = DMat3::from_cols(x, y, z).transpose();
        let t = -(rm * eye);
        let fx = focal_mm / sensor_mm * width as f64;
        Camera {
            width,
            height,
            fx,
            fy: fx,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
            r,
            t: t.to_array(),
        }
    }

    fn rot(&self) -> DMat3 {
        DMat3::from_cols(self.r[0].into(), self.r[1].into(), self.r[2].into()).transpose()
    }

    /// The camera centre in world coordinates.
    pub fn centre(&self) -> DVec3 {
        -(self.rot().transpose() * DVec3::from(self.t))
    }

    /// Pixel coordinates (u right, v down; pixel centres at +0.5) and depth of a
    /// world point, or `None` behind the camera.
    pub fn project(&self, p: DVec3) -> Option<(f64, f64, f64)> {
        let c = self.rot() * p + DVec3::from(self.t);
        (c.z > 0.0).then(|| (self.fx * c.x / c.z + self.cx, self.fy * c.y / c.z + self.cy, c.z))
    }

    /// The f32 matrix the raster passes use: positions relative to the camera
    /// centre (so f32 keeps precision anywhere on the rink) → clip space, with
    /// reversed Z (depth = near / z: 1 at the near plane, → 0 far away; clear to
    /// 0 and test GREATER) and Vulkan's y-down NDC, which matches the image's v.
    /// Column-major, as GLSL reads a mat4.
    pub fn view_proj_relative(&self, near: f64) -> [f32; 16] {
        let (w, h) = (self.width as f64, self.height as f64);
        // P maps camera coords (x, y, z) to clip (x', y', near, z).
        let p = [
            [2.0 * self.fx / w, 0.0, 2.0 * self.cx / w - 1.0, 0.0],
            [0.0, 2.0 * self.fy / h, 2.0 * self.cy / h - 1.0, 0.0],
            [0.0, 0.0, 0.0, near],
            [0.0, 0.0, 1.0, 0.0],
        ];
        // Relative to the centre, x_cam = R x_rel.
        let mut m = [[0.0f64; 4]; 4];
        for (i, row) in m.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate().take(3) {
                *v = (0..3).map(|k| p[i][k] * self.r[k][j]).sum();
            }
            row[3] = p[i][3];
        }
        let mut out = [0f32; 16];
        for col in 0..4 {
            for row in 0..4 {
                out[col * 4 + row] = m[row][col] as f32;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_projects_the_target_to_the_centre_and_keeps_y_down() {
        let c = Camera::look_at(
            DVec3::new(0.0, 1.0, 10.0),
            DVec3::new(0.0, 1.0, 0.0),
            DVec3::Y,
            35.0,
            36.0,
            1920,
            1080,
        );
        let (u, v, z) = c.project(DVec3::new(0.0, 1.0, 0.0)).unwrap();
        assert!((u - 960.0).abs() < 1e-9 && (v - 540.0).abs() < 1e-9 && (z - 10.0).abs() < 1e-12);
        // A point above the target appears higher in the image (smaller v).
        let (_, v_up, _) = c.project(DVec3::new(0.0, 2.0, 0.0)).unwrap();
        assert!(v_up < v);
        // Looking along −Z, world +X is to the camera's right.
        let (u_r, _, _) = c.project(DVec3::new(1.0, 1.0, 0.0)).unwrap();
        assert!(u_r > u);
        assert!((c.centre() - DVec3::new(0.0, 1.0, 10.0)).length() < 1e-12);
        // fx: 35 mm on a 36 mm sensor across 1920 px.
        assert!((c.fx - 35.0 / 36.0 * 1920.0).abs() < 1e-9);
    }

    /// A rotated camera with an off-centre principal point and fy ≠ fx,
    /// worked by hand: x_cam = R p + t, u = fx x/z + cx, v = fy y/z + cy.
    #[test]
    fn project_is_the_pinhole_model_worked_by_hand() {
        let c = Camera {
            width: 640,
            height: 480,
            fx: 1000.0,
            fy: 1100.0,
            cx: 300.5,
            cy: 200.25,
            // Rows are the camera axes in world: x_cam = −Z, y_cam = Y, z_cam = X.
            r: [[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]],
            t: [0.5, -0.2, 3.0],
        };
        // x_cam = (−3 + 0.5, 2 − 0.2, 1 + 3) = (−2.5, 1.8, 4).
        let (u, v, z) = c.project(DVec3::new(1.0, 2.0, 3.0)).unwrap();
        assert!((u - (1000.0 * -2.5 / 4.0 + 300.5)).abs() < 1e-12, "{u}");
        assert!((v - (1100.0 * 1.8 / 4.0 + 200.25)).abs() < 1e-12, "{v}");
        assert!((z - 4.0).abs() < 1e-12);
        assert!((c.centre() - DVec3::new(-3.0, 0.2, 0.5)).length() < 1e-12);
        // Depth is world x + 3: zero or negative is behind the camera.
        assert!(c.project(DVec3::new(-3.0, 0.0, 0.0)).is_none());
        assert!(c.project(DVec3::new(-3.5, 0.0, 0.0)).is_none());
        assert!(c.project(DVec3::new(-2.9, 0.0, 0.0)).is_some());
        check_clip(&c);
    }

    /// A look-at camera fits the lens to the image width and centres the
    /// principal point, for any sensor and image size.
    #[test]
    fn look_at_fits_the_lens_to_the_width() {
        let c = Camera::look_at(DVec3::new(1.0, 2.0, 3.0), DVec3::ZERO, DVec3::Y, 50.0, 24.0, 800, 600);
        assert!((c.fx - 50.0 / 24.0 * 800.0).abs() < 1e-9 && c.fy == c.fx);
        assert_eq!((c.cx, c.cy), (400.0, 300.0));
        let rows = c.r.map(DVec3::from);
        for (i, a) in rows.iter().enumerate() {
            assert!((a.length() - 1.0).abs() < 1e-12);
            for b in &rows[i + 1..] {
                assert!(a.dot(*b).abs() < 1e-12, "rows not orthogonal");
            }
        }
        assert!(rows[0].cross(rows[1]).dot(rows[2]) > 0.999, "right-handed");
        assert!((c.centre() - DVec3::new(1.0, 2.0, 3.0)).length() < 1e-12);
    }

    /// Also with the principal point off the centre (and fy ≠ fx), where a
    /// swapped or dropped cx / cy in the clip matrix shows.
    #[test]
    fn clip_matrix_agrees_with_project() {
        let centred = Camera::look_at(
            DVec3::new(3.0, 1.0, 8.0),
            DVec3::new(0.5, 0.9, 0.0),
            DVec3::Y,
            120.0,
            36.0,
            640,
            480,
        );
        let off = Camera {
            cx: 200.5,
            cy: 310.25,
            fy: centred.fx * 1.02,
            ..centred.clone()
        };
        for c in [centred, off] {
            check_clip(&c);
        }
    }

    fn check_clip(c: &Camera) {
        let m = c.view_proj_relative(0.05);
        let o = c.centre();
        for p in [DVec3::new(0.2, 1.3, 0.1), DVec3::new(-0.4, 0.2, 0.3)] {
            let rel = p - o;
            let clip: Vec<f64> = (0..4)
                .map(|row| {
                    (0..4)
                        .map(|col| m[col * 4 + row] as f64 * [rel.x, rel.y, rel.z, 1.0][col])
                        .sum()
                })
                .collect();
            let (u, v, z) = c.project(p).unwrap();
            let ndc_x = clip[0] / clip[3];
            let ndc_y = clip[1] / clip[3];
            assert!(((ndc_x + 1.0) * c.width as f64 / 2.0 - u).abs() < 1e-3);
            assert!(((ndc_y + 1.0) * c.height as f64 / 2.0 - v).abs() < 1e-3);
            assert!((clip[2] / clip[3] - 0.05 / z).abs() < 1e-6);
        }
    }
}
