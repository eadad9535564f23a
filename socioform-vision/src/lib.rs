//! socioform's vision: what the overhead camera sees and how markers are found in it.
//!
//! - [`dictionary`]: the bit patterns of OpenCV's DICT_4X4_50, read from OpenCV itself.
//! - [`render`]: real pixels of a scene through [`socioform_core::camera::Camera`]:
//!   a textured floor, robot bodies, obstacle tops, markers drawn in perspective,
//!   antialiased (supersampled), with motion blur over the exposure and sensor noise.
//! - [`detect`]: the pipeline of `vlm-server`: `aruco::detect_markers` (OpenCV 4.6),
//!   corners undistorted and carried to the plane of the markers, checks that drop
//!   what cannot be a marker of this lab (unknown, duplicated, cut by the border, of
//!   the wrong size), floor poses.
//! - [`roi`]: where to search: the whole frame now and then, in between only
//!   windows around each marker's predicted place (enlarged when markers are small).
//! - [`track`]: a constant-velocity filter per marker: position, heading, velocity,
//!   quality.
//! - [`calibrate`]: the camera's pose from floor reference markers at known positions
//!   (OpenCV's `solvePnP`).
//! - [`bench`]: `vlm-server bench`, the pipeline on rendered frames of a known scene.
//! - [`layout`]: which marker is which robot or obstacle, from a scenario.
//!
//! The camera math itself is pure and lives in `socioform-core::camera`.

pub mod bench;
pub mod calibrate;
pub mod detect;
pub mod dictionary;
pub mod layout;
pub mod render;
pub mod roi;
pub mod track;

/// An OpenCV error, said in one line.
#[derive(Debug, thiserror::Error)]
#[error("OpenCV: {0}")]
pub struct CvError(pub String);

impl From<opencv::Error> for CvError {
    fn from(e: opencv::Error) -> Self {
        CvError(e.to_string())
    }
}
