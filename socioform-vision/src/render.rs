//! The overhead camera's pixels of a scene, rendered through the camera model.
//!
//! Every pixel of a thing is sampled 3 × 3 times (antialiasing); each sample also
//! has its own instant within the exposure, so a moving marker is blurred along its
//! motion. A sample's ray is undistorted by a table of the lens's radial ratio
//! ([`Radial`], within a millionth of a pixel over the image) rather than by
//! Newton's method at every sample, which took 60 % of a frame's time. The floor is
//! a fixed texture (two octaves of value noise) computed once; sensor noise
//! (Gaussian, `noise` grey levels) is added to every pixel of every frame. Pixel
//! (x, y) covers [x − ½, x + ½] × [y − ½, y + ½], OpenCV's convention,
//! so corners found by OpenCV compare directly with [`marker_corners`].
//!
//! A robot is its body (a grey disc of the body radius at shoulder height, 0.12 m
//! below its head) and its marker on a white pad at head height; an obstacle is a
//! light disc of its radius at marker height with its marker in the middle; a
//! reference marker lies on the floor.

use nalgebra::Vector3;
use socioform_core::camera::{Camera, Intrinsics};
use socioform_core::geometry::rotate;
use socioform_core::scenario::CameraSpec;
use socioform_core::Vec2;

use crate::dictionary::{Dictionary, CELLS};
use crate::CvError;

/// Samples per pixel side.
const SS: usize = 3;
/// The white pad around a marker, as a multiple of its side.
pub const PAD: f64 = 1.4;
/// A robot's shoulders below its marker (m).
pub const SHOULDERS_BELOW_HEAD: f64 = 0.12;
const WHITE: f64 = 235.0;
const BLACK: f64 = 25.0;
const BODY: f64 = 150.0;
const OBSTACLE: f64 = 200.0;

/// What a thing of the scene is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// A robot with a body of this radius (m).
    Robot { body_radius: f64 },
    /// A round obstacle of this radius (m).
    Obstacle { radius: f64 },
    /// A marker lying on the floor (calibration).
    Reference,
}

/// One thing in view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thing {
    /// The marker it wears (DICT_4X4_50 id), if any.
    pub marker: Option<u32>,
    pub position: Vec2,
    /// The marker's forward direction (rad).
    pub heading: f64,
    /// World velocity (m/s), for the motion blur.
    pub velocity: Vec2,
    pub kind: Kind,
}

impl Thing {
    /// A robot of the paper's body (0.2 m radius) standing still at `position`,
    /// wearing `marker` facing `heading`.
    pub fn standing_robot(marker: u32, position: Vec2, heading: f64) -> Thing {
        Thing {
            marker: Some(marker),
            position,
            heading,
            velocity: Vec2::zeros(),
            kind: Kind::Robot { body_radius: 0.2 },
        }
    }

    /// Height of its marker above the floor (m).
    pub fn marker_height(&self, spec: &CameraSpec) -> f64 {
        match self.kind {
            Kind::Reference => 0.0,
            _ => spec.marker_height,
        }
    }
}

/// The four corners of a marker on the plane at its height, in the order OpenCV
/// reports them: the marker image's top-left, top-right, bottom-right,
/// bottom-left. The image's columns run along the thing's heading and its rows to
/// its right.
fn marker_points(spec: &CameraSpec, t: &Thing) -> [Vec2; 4] {
    let s = spec.marker_size / 2.0;
    [(-s, s), (s, s), (s, -s), (-s, -s)]
        .map(|(a, b)| t.position + rotate(Vec2::new(a, b), t.heading))
}

/// The four corners (pixels) of a marker as OpenCV reports them
/// ([`marker_points`]' order).
pub fn marker_corners(spec: &CameraSpec, t: &Thing) -> Option<[(f64, f64); 4]> {
    let h = t.marker_height(spec);
    let mut out = [(0.0, 0.0); 4];
    for (k, p) in marker_points(spec, t).into_iter().enumerate() {
        out[k] = spec.camera.project_at(p, h)?;
    }
    Some(out)
}

/// True if the whole marker (not its pad) is in the image, `margin` pixels in,
/// every corner seen where it is (`Camera::seen_at`: not a point beyond the
/// image's edge that the lens's distortion folds into it).
pub fn marker_visible(spec: &CameraSpec, t: &Thing, margin: f64) -> bool {
    let h = t.marker_height(spec);
    t.marker.is_some()
        && marker_points(spec, t)
            .iter()
            .all(|&p| spec.camera.seen_at(p, h, margin).is_some())
}

/// One flat shape at a height, as drawn.
#[derive(Debug, Clone, Copy)]
enum Shape {
    Disc { radius: f64, grey: f64 },
    Marker { id: usize, size: f64 },
}

#[derive(Debug, Clone, Copy)]
struct Layer {
    height: f64,
    centre: Vec2,
    velocity: Vec2,
    heading: f64,
    shape: Shape,
}

/// The lens's undistortion by table: the ratio r / r_d of the undistorted to the
/// distorted radius, a smooth function of q = r_d², sampled at [`Radial::SIZE`]
/// points over the image's q and interpolated linearly; beyond the table (outside
/// the image) the exact [`Intrinsics::undistort`].
#[derive(Debug, Clone)]
struct Radial {
    intrinsics: Intrinsics,
    inv_step: f64,
    ratio: Vec<f64>,
}

impl Radial {
    const SIZE: usize = 1 << 14;

    /// The table of a camera's lens over its image and 2 pixels around it.
    fn new(cam: &Camera) -> Radial {
        let i = cam.intrinsics;
        let (w, h) = (f64::from(cam.width), f64::from(cam.height));
        // q is largest at a corner of the (rectangular) pixel range.
        let q_max = [
            (-2.0, -2.0),
            (w + 2.0, -2.0),
            (-2.0, h + 2.0),
            (w + 2.0, h + 2.0),
        ]
        .iter()
        .map(|&(u, v): &(f64, f64)| {
            let (x, y) = ((u - i.cx) / i.fx, (v - i.cy) / i.fy);
            x * x + y * y
        })
        .fold(0.0, f64::max);
        let step = q_max / (Self::SIZE - 1) as f64;
        let ratio = (0..Self::SIZE)
            .map(|k| {
                let rd = (k as f64 * step).sqrt();
                if rd < 1e-12 {
                    1.0
                } else {
                    i.undistort(rd, 0.0).0 / rd
                }
            })
            .collect();
        Radial {
            intrinsics: i,
            inv_step: 1.0 / step,
            ratio,
        }
    }

    /// The undistorted normalised coordinates of pixel (u, v), as
    /// [`Camera::normalised`].
    fn normalised(&self, u: f64, v: f64) -> (f64, f64) {
        let i = &self.intrinsics;
        let (xd, yd) = ((u - i.cx) / i.fx, (v - i.cy) / i.fy);
        let f = (xd * xd + yd * yd) * self.inv_step;
        if f.is_nan() || f >= (Self::SIZE - 1) as f64 {
            return i.undistort(xd, yd);
        }
        let k = f as usize;
        let (a, b) = (self.ratio[k], self.ratio[k + 1]);
        let s = a + (b - a) * (f - k as f64);
        (xd * s, yd * s)
    }
}

/// Renders frames of one camera.
pub struct Renderer {
    pub spec: CameraSpec,
    /// Undistort every sample by Newton's method instead of the table (the
    /// reference the table is tested and benchmarked against).
    pub exact: bool,
    radial: Radial,
    dict: Dictionary,
    floor: Vec<u8>,
    noise: Vec<i16>,
    rng: u64,
}

fn hash(ix: i64, iy: i64, seed: u64) -> f64 {
    let mut z = (ix as u64)
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add((iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F))
        .wrapping_add(seed);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

fn value_noise(x: f64, y: f64, cell: f64, seed: u64) -> f64 {
    let (fx, fy) = (x / cell, y / cell);
    let (ix, iy) = (fx.floor() as i64, fy.floor() as i64);
    let (tx, ty) = (fx - fx.floor(), fy - fy.floor());
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let a = hash(ix, iy, seed) + (hash(ix + 1, iy, seed) - hash(ix, iy, seed)) * sx;
    let b = hash(ix, iy + 1, seed) + (hash(ix + 1, iy + 1, seed) - hash(ix, iy + 1, seed)) * sx;
    a + (b - a) * sy
}

/// The floor's grey level at a floor point: a concrete-like texture.
pub fn floor_grey(p: Vec2) -> f64 {
    80.0 + 45.0 * value_noise(p.x, p.y, 0.25, 1) + 25.0 * value_noise(p.x, p.y, 0.04, 2)
}

/// A standard normal sample (Box–Muller) from a SplitMix64 state.
fn gauss(state: &mut u64) -> f64 {
    let mut next = || {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    let u1 = next().max(1e-12);
    let u2 = next();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

impl Renderer {
    /// A renderer of `spec`'s camera; `seed` seeds the sensor noise.
    pub fn new(spec: CameraSpec, seed: u64) -> Result<Renderer, CvError> {
        let dict = Dictionary::load()?;
        let cam = spec.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let mut floor = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let g = cam
                    .unproject_to_plane(x as f64, y as f64, 0.0)
                    .map_or(0.0, floor_grey);
                floor[y * w + x] = g.round().clamp(0.0, 255.0) as u8;
            }
        }
        let mut rng = seed ^ 0x5EED;
        let noise = (0..(1 << 20) + w)
            .map(|_| (gauss(&mut rng) * spec.noise).round().clamp(-255.0, 255.0) as i16)
            .collect();
        Ok(Renderer {
            spec,
            exact: false,
            radial: Radial::new(&cam),
            dict,
            floor,
            noise,
            rng,
        })
    }

    pub fn camera(&self) -> &Camera {
        &self.spec.camera
    }

    fn layers(&self, things: &[Thing]) -> Vec<Layer> {
        let s = &self.spec;
        let mut out = Vec::new();
        for t in things {
            let h = t.marker_height(s);
            match t.kind {
                Kind::Robot { body_radius } => out.push(Layer {
                    height: (h - SHOULDERS_BELOW_HEAD).max(0.0),
                    centre: t.position,
                    velocity: t.velocity,
                    heading: t.heading,
                    shape: Shape::Disc {
                        radius: body_radius,
                        grey: BODY,
                    },
                }),
                Kind::Obstacle { radius } => out.push(Layer {
                    height: h,
                    centre: t.position,
                    velocity: t.velocity,
                    heading: t.heading,
                    shape: Shape::Disc {
                        radius,
                        grey: OBSTACLE,
                    },
                }),
                Kind::Reference => {}
            }
            if let Some(m) = t.marker {
                if (m as usize) < self.dict.cells.len() {
                    out.push(Layer {
                        height: h + 1e-6,
                        centre: t.position,
                        velocity: t.velocity,
                        heading: t.heading,
                        shape: Shape::Marker {
                            id: m as usize,
                            size: s.marker_size,
                        },
                    });
                }
            }
        }
        out.sort_by(|a, b| a.height.total_cmp(&b.height));
        out
    }

    fn shade(&self, shape: &Shape, local: Vec2) -> Option<f64> {
        match *shape {
            Shape::Disc { radius, grey } => (local.norm() <= radius).then_some(grey),
            Shape::Marker { id, size } => {
                let half = size / 2.0;
                if local.x.abs() <= half && local.y.abs() <= half {
                    let cell = size / CELLS as f64;
                    let col = (((local.x + half) / cell) as usize).min(CELLS - 1);
                    let row = (((half - local.y) / cell) as usize).min(CELLS - 1);
                    Some(if self.dict.cells[id][row][col] {
                        WHITE
                    } else {
                        BLACK
                    })
                } else if local.x.abs() <= half * PAD && local.y.abs() <= half * PAD {
                    Some(WHITE)
                } else {
                    None
                }
            }
        }
    }

    /// Renders the scene as mono8 pixels (`width × height`, rows top first).
    pub fn render(&mut self, things: &[Thing]) -> Vec<u8> {
        let cam = self.spec.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let mut img = self.floor.clone();
        let exposure = self.spec.exposure;
        let n = SS * SS;
        // Each sample's place in its pixel and its instant in the exposure,
        // decorrelated from its place.
        let samples: [(f64, f64, f64); SS * SS] = std::array::from_fn(|k| {
            let (i, j) = (k % SS, k / SS);
            (
                -0.5 + (i as f64 + 0.5) / SS as f64,
                -0.5 + (j as f64 + 0.5) / SS as f64,
                exposure * (((k * 5) % n) as f64 + 0.5) / n as f64 - exposure / 2.0,
            )
        });
        let to_world = cam.rotation.transpose();
        for layer in self.layers(things) {
            let reach = match layer.shape {
                Shape::Disc { radius, .. } => radius,
                Shape::Marker { size, .. } => size / 2.0 * PAD * std::f64::consts::SQRT_2,
            } + layer.velocity.norm() * exposure / 2.0;
            // The pixel box of the layer: the projections of its bounding square.
            let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
            let mut seen = false;
            for (a, b) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                let p = layer.centre + Vec2::new(a * reach, b * reach);
                if let Some((u, v)) = cam.project_at(p, layer.height) {
                    seen = true;
                    u0 = u0.min(u);
                    v0 = v0.min(v);
                    u1 = u1.max(u);
                    v1 = v1.max(v);
                }
            }
            if !seen || u1 < -1.0 || v1 < -1.0 || u0 > w as f64 || v0 > h as f64 {
                continue;
            }
            let x0 = (u0 - 1.0).floor().max(0.0) as usize;
            let y0 = (v0 - 1.0).floor().max(0.0) as usize;
            let x1 = ((u1 + 1.0).ceil() as usize).min(w - 1);
            let y1 = ((v1 + 1.0).ceil() as usize).min(h - 1);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let (mut sum, mut hits) = (0.0, 0usize);
                    for &(du, dv, tau) in &samples {
                        let (u, v) = (x as f64 + du, y as f64 + dv);
                        let (nx, ny) = if self.exact {
                            cam.normalised(u, v)
                        } else {
                            self.radial.normalised(u, v)
                        };
                        let Some(p) =
                            cam.meet_plane(to_world * Vector3::new(nx, ny, 1.0), layer.height)
                        else {
                            continue;
                        };
                        let local =
                            rotate(p - (layer.centre + layer.velocity * tau), -layer.heading);
                        if let Some(g) = self.shade(&layer.shape, local) {
                            sum += g;
                            hits += 1;
                        }
                    }
                    if hits > 0 {
                        let old = f64::from(img[y * w + x]);
                        let g = (sum + (n - hits) as f64 * old) / n as f64;
                        img[y * w + x] = g.round().clamp(0.0, 255.0) as u8;
                    }
                }
            }
        }
        if self.spec.noise > 0.0 {
            self.rng = self
                .rng
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            let span = self.noise.len() - w;
            for y in 0..h {
                let off = ((self.rng >> 20) as usize + y * 7919) % span;
                let row = &mut img[y * w..(y + 1) * w];
                for (px, nz) in row.iter_mut().zip(&self.noise[off..off + w]) {
                    *px = (i16::from(*px) + nz).clamp(0, 255) as u8;
                }
            }
        }
        img
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use socioform_core::scenario::CameraEntry;

    fn spec() -> CameraSpec {
        CameraEntry::default().check().expect("default camera")
    }

    #[test]
    fn a_marker_is_drawn_black_bordered_where_the_camera_model_puts_it() {
        let spec = CameraSpec {
            noise: 0.0,
            ..spec()
        };
        let mut r = Renderer::new(spec, 1).expect("renderer");
        let t = Thing::standing_robot(3, Vec2::new(2.0, 1.0), 0.4);
        let img = r.render(&[t]);
        let c = marker_corners(&spec, &t).expect("in front");
        let w = spec.camera.width as usize;
        let at = |u: f64, v: f64| img[v.round() as usize * w + u.round() as usize];
        // Just inside each corner: the black border. Outside it: the white pad.
        let (mu, mv) = (
            c.iter().map(|p| p.0).sum::<f64>() / 4.0,
            c.iter().map(|p| p.1).sum::<f64>() / 4.0,
        );
        for &(u, v) in &c {
            let inside = (u + (mu - u) * 0.08, v + (mv - v) * 0.08);
            let outside = (u - (mu - u) * 0.15, v - (mv - v) * 0.15);
            assert!(at(inside.0, inside.1) < 60, "{:?}", at(inside.0, inside.1));
            assert!(
                at(outside.0, outside.1) > 200,
                "{:?}",
                at(outside.0, outside.1)
            );
        }
        assert!(marker_visible(&spec, &t, 2.0));
        let away = Thing {
            position: Vec2::new(30.0, 1.0),
            ..t
        };
        assert!(!marker_visible(&spec, &away, 2.0));
        // 22 m east the lens's distortion folds the corners back into the image,
        // where the image shows nearer floor: not visible.
        let folded = Thing {
            position: Vec2::new(22.0, 0.8),
            ..t
        };
        let c = marker_corners(&spec, &folded).expect("in front");
        assert!(
            c.iter().all(|&(u, v)| spec.camera.inside(u, v, 2.0)),
            "{c:?}"
        );
        assert!(!marker_visible(&spec, &folded, 2.0));
    }

    #[test]
    fn the_lens_table_undistorts_every_pixel_as_newtons_method_does() {
        // The default lens and a strong barrel with k2, each at its corners too.
        for (k1, k2) in [(-0.05, 0.0), (-0.2, 0.03), (0.05, 0.0), (0.0, 0.0)] {
            let spec = CameraEntry {
                k1,
                k2,
                ..CameraEntry::default()
            }
            .check()
            .expect("camera");
            let cam = spec.camera;
            let radial = Radial::new(&cam);
            let mut worst = 0.0f64;
            // Every third of a pixel over the image and the table's 2 pixels around it.
            for j in -6..=(cam.height as i32 + 2) * 3 {
                for i in -6..=(cam.width as i32 + 2) * 3 {
                    let (u, v) = (f64::from(i) / 3.0, f64::from(j) / 3.0);
                    let (a, b) = radial.normalised(u, v);
                    let (c, d) = cam.normalised(u, v);
                    let (fx, fy) = (cam.intrinsics.fx, cam.intrinsics.fy);
                    worst = worst.max(((a - c) * fx).abs()).max(((b - d) * fy).abs());
                }
            }
            // Measured: 2.2e-8 px for the default lens, 8.2e-7 px for the strong one.
            let bound = if (k1, k2) == (-0.05, 0.0) { 1e-7 } else { 1e-6 };
            assert!(worst < bound, "k1 {k1} k2 {k2}: {worst} px");
        }
    }

    #[test]
    fn a_frame_rendered_by_the_lens_table_is_the_frame_rendered_exactly() {
        let spec = CameraSpec {
            noise: 0.0,
            ..spec()
        };
        let things: Vec<Thing> = (0..6)
            .map(|k| Thing {
                velocity: Vec2::new(0.16, -0.05 * f64::from(k)),
                ..Thing::standing_robot(
                    k,
                    Vec2::new(0.5 + 1.2 * f64::from(k), 0.3 + 0.2 * f64::from(k)),
                    0.7 * f64::from(k),
                )
            })
            .collect();
        let mut table = Renderer::new(spec, 1).expect("renderer");
        let mut exact = Renderer::new(spec, 1).expect("renderer");
        exact.exact = true;
        let (a, b) = (table.render(&things), exact.render(&things));
        let differ: Vec<(usize, u8, u8)> = a
            .iter()
            .zip(&b)
            .enumerate()
            .filter(|(_, (p, q))| p != q)
            .map(|(k, (p, q))| (k, *p, *q))
            .collect();
        // A grey level exactly between two integers may round either way; no more.
        assert!(
            differ.len() <= 3 && differ.iter().all(|&(_, p, q)| p.abs_diff(q) == 1),
            "{differ:?}"
        );
        let drawn = a.iter().zip(&table.floor).filter(|(p, f)| p != f).count();
        assert!(drawn > 6 * 2000, "{drawn} pixels drawn");
    }
}
