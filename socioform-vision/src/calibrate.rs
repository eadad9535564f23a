//! The camera's pose from floor reference markers at known places: the corners of
//! every reference marker seen (four markers give sixteen points) against where
//! they lie on the floor, through OpenCV's `solvePnP` with the known intrinsics and
//! distortion.

use opencv::calib3d;
use opencv::core::{Mat, Point2d, Point3d, Vector};
use opencv::prelude::*;

use nalgebra::{Matrix3, Vector3};
use socioform_core::camera::{Camera, Intrinsics};
use socioform_core::geometry::rotate;
use socioform_core::Vec2;

use crate::detect::Raw;
use crate::layout::Reference;
use crate::CvError;

/// The result of a calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    pub camera: Camera,
    /// RMS distance between the corners seen and the corners the calibrated camera
    /// projects (pixels).
    pub reprojection_rms_px: f64,
    pub markers_used: usize,
}

/// The floor corners of a reference marker of side `size`, in the order OpenCV
/// reports corners.
pub fn reference_corners(r: &Reference, size: f64) -> [Vec2; 4] {
    let s = size / 2.0;
    [(-s, s), (s, s), (s, -s), (-s, -s)]
        .map(|(a, b)| r.position + rotate(Vec2::new(a, b), r.heading))
}

/// Solves the camera's pose. Needs at least four of `refs` among `raws` (each seen
/// once).
pub fn calibrate(
    width: u32,
    height: u32,
    intrinsics: Intrinsics,
    size: f64,
    refs: &[Reference],
    raws: &[Raw],
) -> Result<Calibration, CvError> {
    let mut object: Vector<Point3d> = Vector::new();
    let mut image: Vector<Point2d> = Vector::new();
    let mut used = 0;
    for r in refs {
        let seen: Vec<&Raw> = raws
            .iter()
            .filter(|w| u32::try_from(w.marker).ok() == Some(r.marker))
            .collect();
        if seen.len() != 1 {
            continue;
        }
        used += 1;
        for (p, &(u, v)) in reference_corners(r, size).iter().zip(&seen[0].corners) {
            object.push(Point3d::new(p.x, p.y, 0.0));
            image.push(Point2d::new(u, v));
        }
    }
    if used < 4 {
        return Err(CvError(format!(
            "calibration needs four reference markers in view; saw {used} of {}",
            refs.len()
        )));
    }
    let k = Mat::from_slice_2d(&intrinsics.matrix())?;
    let coeffs = [intrinsics.k1, intrinsics.k2, 0.0, 0.0];
    let dist = Mat::from_slice(&coeffs)?;
    let mut rvec = Mat::default();
    let mut tvec = Mat::default();
    let ok = calib3d::solve_pnp(
        &object,
        &image,
        &k,
        &dist,
        &mut rvec,
        &mut tvec,
        false,
        calib3d::SOLVEPNP_ITERATIVE,
    )?;
    if !ok {
        return Err(CvError("solvePnP found no pose".into()));
    }
    let mut rmat = Mat::default();
    calib3d::rodrigues(&rvec, &mut rmat, &mut Mat::default())?;
    let mut r = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            r[(i, j)] = *rmat.at_2d::<f64>(i as i32, j as i32)?;
        }
    }
    let t = Vector3::new(
        *tvec.at::<f64>(0)?,
        *tvec.at::<f64>(1)?,
        *tvec.at::<f64>(2)?,
    );
    let camera = Camera::from_extrinsics(width, height, intrinsics, r, t);
    let mut sq = 0.0;
    for (p, q) in object.iter().zip(image.iter()) {
        let (u, v) = camera
            .project(Vector3::new(p.x, p.y, p.z))
            .unwrap_or((f64::MAX, f64::MAX));
        sq += (u - q.x).powi(2) + (v - q.y).powi(2);
    }
    Ok(Calibration {
        camera,
        reprojection_rms_px: (sq / object.len() as f64).sqrt(),
        markers_used: used,
    })
}
