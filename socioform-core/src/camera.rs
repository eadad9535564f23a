//! The overhead camera as pure math: a pinhole camera with radial distortion, posed
//! above the floor, that projects world points to pixels and turns pixels back into
//! points of a horizontal plane at a given height (the markers sit on the robots'
//! heads, not on the floor). No I/O; the renderer and the detector both use it.
//!
//! Frames: world x, y on the floor, z up (metres). Camera: x to the image's right,
//! y down the image, z along the optical axis (OpenCV's convention), so a world point
//! X maps to `x_c = R (X − C)` with `R` the world→camera rotation and `C` the
//! camera's centre. Pixels: `u = fx·x_d + cx`, `v = fy·y_d + cy`, with
//! `(x_d, y_d) = (x, y)·(1 + k1 r² + k2 r⁴)` the distorted normalised coordinates of
//! `(x, y) = (x_c/z_c, y_c/z_c)`, `r² = x² + y²` (OpenCV's k1, k2).

use nalgebra::{Matrix3, Vector3};

use crate::geometry::Vec2;

/// Pinhole intrinsics and radial distortion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub k1: f64,
    pub k2: f64,
}

impl Intrinsics {
    /// Distorts normalised coordinates.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let f = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        (x * f, y * f)
    }

    /// Removes the distortion from distorted normalised coordinates: Newton's
    /// method on the radius (the distortion is radial), exact to ~1e-15 wherever the
    /// model is monotonic, which covers the image of every camera this accepts.
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        let rd = (xd * xd + yd * yd).sqrt();
        if (self.k1 == 0.0 && self.k2 == 0.0) || rd < 1e-15 {
            return (xd, yd);
        }
        let mut r = rd;
        for _ in 0..30 {
            let r2 = r * r;
            let g = r * (1.0 + self.k1 * r2 + self.k2 * r2 * r2) - rd;
            let dg = 1.0 + 3.0 * self.k1 * r2 + 5.0 * self.k2 * r2 * r2;
            if dg.abs() < 1e-12 {
                break;
            }
            let step = g / dg;
            r -= step;
            if step.abs() < 1e-16 {
                break;
            }
        }
        let s = r / rd;
        (xd * s, yd * s)
    }

    /// The 3×3 camera matrix K (row-major), as OpenCV takes it.
    pub fn matrix(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }
}

/// A camera: image size, intrinsics and pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub intrinsics: Intrinsics,
    /// World → camera rotation.
    pub rotation: Matrix3<f64>,
    /// The camera's centre in the world (m).
    pub centre: Vector3<f64>,
}

impl Camera {
    /// A camera `height_m` above the floor point `over`, looking straight down, its
    /// image's right along the world direction `yaw` (0: world x to the right and
    /// world y up the image).
    pub fn overhead(
        width: u32,
        height: u32,
        intrinsics: Intrinsics,
        over: Vec2,
        height_m: f64,
        yaw: f64,
    ) -> Camera {
        let (s, c) = yaw.sin_cos();
        // Rows: the camera's x, y and z axes in world coordinates.
        let rotation = Matrix3::new(c, s, 0.0, s, -c, 0.0, 0.0, 0.0, -1.0);
        Camera {
            width,
            height,
            intrinsics,
            rotation,
            centre: Vector3::new(over.x, over.y, height_m),
        }
    }

    /// A camera from OpenCV's extrinsics: `x_c = R X + t`.
    pub fn from_extrinsics(
        width: u32,
        height: u32,
        intrinsics: Intrinsics,
        rotation: Matrix3<f64>,
        t: Vector3<f64>,
    ) -> Camera {
        Camera {
            width,
            height,
            intrinsics,
            rotation,
            centre: -(rotation.transpose() * t),
        }
    }

    /// OpenCV's translation `t = −R C`.
    pub fn translation(&self) -> Vector3<f64> {
        -(self.rotation * self.centre)
    }

    /// The same camera with another image size, the intrinsics scaled to keep the
    /// same field of view. Call it on the camera the intrinsics were found for:
    /// scaling there and back is not the identity when the aspect changes (the
    /// focal length follows the smaller of the two scales), so a camera scaled
    /// from a scaled one drifts.
    pub fn resized(&self, width: u32, height: u32) -> Camera {
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        let i = self.intrinsics;
        let s = sx.min(sy);
        Camera {
            width,
            height,
            intrinsics: Intrinsics {
                fx: i.fx * s,
                fy: i.fy * s,
                cx: i.cx * sx,
                cy: i.cy * sy,
                ..i
            },
            ..*self
        }
    }

    /// The pixel of a world point, or `None` if it is not in front of the camera.
    /// The pixel may lie outside the image.
    pub fn project(&self, p: Vector3<f64>) -> Option<(f64, f64)> {
        let c = self.rotation * (p - self.centre);
        if c.z <= 1e-9 {
            return None;
        }
        let (xd, yd) = self.intrinsics.distort(c.x / c.z, c.y / c.z);
        let i = &self.intrinsics;
        Some((i.fx * xd + i.cx, i.fy * yd + i.cy))
    }

    /// The pixel of the point `p` of the plane at height `h`.
    pub fn project_at(&self, p: Vec2, h: f64) -> Option<(f64, f64)> {
        self.project(Vector3::new(p.x, p.y, h))
    }

    /// The undistorted normalised coordinates of a pixel.
    pub fn normalised(&self, u: f64, v: f64) -> (f64, f64) {
        let i = &self.intrinsics;
        i.undistort((u - i.cx) / i.fx, (v - i.cy) / i.fy)
    }

    /// The direction (world frame, not unit) of the ray through a pixel.
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        let (x, y) = self.normalised(u, v);
        self.rotation.transpose() * Vector3::new(x, y, 1.0)
    }

    /// Where the ray of direction `d` (world) from the camera meets the plane at
    /// height `h`, or `None` if it does not (parallel, or behind the camera).
    pub fn meet_plane(&self, d: Vector3<f64>, h: f64) -> Option<Vec2> {
        if d.z.abs() < 1e-12 {
            return None;
        }
        let s = (h - self.centre.z) / d.z;
        if s <= 0.0 {
            return None;
        }
        let p = self.centre + d * s;
        Some(Vec2::new(p.x, p.y))
    }

    /// The point of the plane at height `h` seen at pixel (u, v).
    pub fn unproject_to_plane(&self, u: f64, v: f64, h: f64) -> Option<Vec2> {
        self.meet_plane(self.ray(u, v), h)
    }

    /// The pixel of the point `p` of the plane at height `h` if the image shows
    /// that point there, `margin` pixels in from every edge: the pixel is inside
    /// and leads back to `p`. Far enough out, a barrel distortion's radius turns
    /// back and folds points from beyond the image's edge into it, where the image
    /// shows a nearer point of the plane.
    pub fn seen_at(&self, p: Vec2, h: f64, margin: f64) -> Option<(f64, f64)> {
        /// How far from `p` its pixel may lead back (m): the inverse is exact to
        /// ~1e-15 where the model is monotonic.
        const ROUND_TRIP_M: f64 = 1e-4;
        let (u, v) = self.project_at(p, h)?;
        let back = self.unproject_to_plane(u, v, h)?;
        (self.inside(u, v, margin) && (back - p).norm() <= ROUND_TRIP_M).then_some((u, v))
    }

    /// True if the pixel is inside the image, `margin` pixels from every edge.
    pub fn inside(&self, u: f64, v: f64, margin: f64) -> bool {
        u >= margin
            && v >= margin
            && u <= f64::from(self.width) - margin
            && v <= f64::from(self.height) - margin
    }

    /// About how many pixels one metre spans on the plane at height `h` at the
    /// image's centre.
    pub fn pixels_per_metre(&self, h: f64) -> f64 {
        let (u, v) = (self.intrinsics.cx, self.intrinsics.cy);
        match (
            self.unproject_to_plane(u, v, h),
            self.unproject_to_plane(u + 1.0, v, h),
        ) {
            (Some(a), Some(b)) if (a - b).norm() > 0.0 => 1.0 / (a - b).norm(),
            _ => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn intrinsics(k1: f64, k2: f64) -> Intrinsics {
        Intrinsics {
            fx: 640.0,
            fy: 640.0,
            cx: 640.0,
            cy: 360.0,
            k1,
            k2,
        }
    }

    #[test]
    fn straight_down_the_image_shows_x_right_and_y_up() {
        let cam = Camera::overhead(
            1280,
            720,
            intrinsics(0.0, 0.0),
            Vec2::new(3.5, 0.8),
            5.0,
            0.0,
        );
        let (u0, v0) = cam.project_at(Vec2::new(3.5, 0.8), 0.0).expect("in front");
        assert!((u0 - 640.0).abs() < 1e-9 && (v0 - 360.0).abs() < 1e-9);
        let (u1, v1) = cam.project_at(Vec2::new(4.5, 1.8), 0.0).expect("in front");
        assert!((u1 - (640.0 + 128.0)).abs() < 1e-9, "{u1}");
        assert!((v1 - (360.0 - 128.0)).abs() < 1e-9, "{v1}");
        // Closer to the camera, the same offset spans more pixels.
        let (u2, _) = cam.project_at(Vec2::new(4.5, 0.8), 2.5).expect("in front");
        assert!((u2 - (640.0 + 256.0)).abs() < 1e-9, "{u2}");
        assert!((cam.pixels_per_metre(0.0) - 128.0).abs() < 1e-6);
        assert!(cam.project(Vector3::new(3.5, 0.8, 6.0)).is_none());
    }

    #[test]
    fn opencv_extrinsics_give_the_same_camera() {
        let cam = Camera::overhead(
            640,
            480,
            intrinsics(-0.1, 0.01),
            Vec2::new(1.0, 2.0),
            4.0,
            0.3,
        );
        let back =
            Camera::from_extrinsics(640, 480, cam.intrinsics, cam.rotation, cam.translation());
        assert!((back.centre - cam.centre).norm() < 1e-12);
    }

    // The distortions below are the range a 90° camera's image stays monotonic in
    // (stronger ones fold the corners over; the scenario check refuses them).
    proptest! {
        #[test]
        fn distortion_round_trips(
            x in -0.9f64..0.9, y in -0.6f64..0.6,
            k1 in -0.25f64..0.1, k2 in -0.02f64..0.05,
        ) {
            let i = intrinsics(k1, k2);
            let (xd, yd) = i.distort(x, y);
            let (bx, by) = i.undistort(xd, yd);
            prop_assert!((bx - x).abs() < 1e-9 && (by - y).abs() < 1e-9, "{bx} {by}");
        }

        #[test]
        fn project_then_unproject_is_the_identity_on_any_plane(
            px in -1.0f64..8.0, py in -1.0f64..2.6, h in 0.0f64..1.0,
            ox in 2.0f64..5.0, oy in 0.0f64..1.5, height in 3.0f64..8.0,
            yaw in -3.2f64..3.2, k1 in -0.08f64..0.05, k2 in -0.005f64..0.01,
        ) {
            let cam = Camera::overhead(1280, 720, intrinsics(k1, k2), Vec2::new(ox, oy), height, yaw);
            let p = Vec2::new(px, py);
            let (u, v) = cam.project_at(p, h).expect("below the camera");
            // Only within the image (where the distortion model is meant to hold).
            prop_assume!(cam.inside(u, v, 0.0));
            let back = cam.unproject_to_plane(u, v, h).expect("meets the plane");
            prop_assert!((back - p).norm() < 1e-7, "{back:?} vs {p:?}");
        }

        #[test]
        fn unproject_then_project_is_the_identity_on_pixels(
            u in 0.0f64..1280.0, v in 0.0f64..720.0, h in 0.0f64..1.0,
            k1 in -0.08f64..0.05, yaw in -3.2f64..3.2,
        ) {
            let cam = Camera::overhead(1280, 720, intrinsics(k1, 0.0), Vec2::new(3.5, 0.8), 5.0, yaw);
            let p = cam.unproject_to_plane(u, v, h).expect("meets the plane");
            let (bu, bv) = cam.project_at(p, h).expect("in front");
            prop_assert!((bu - u).abs() < 1e-6 && (bv - v).abs() < 1e-6, "{bu} {bv}");
        }
    }
}
