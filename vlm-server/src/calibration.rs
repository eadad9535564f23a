//! The calibration file: the camera (the scenario's `[camera]` keys) and, to find
//! the camera's pose from the floor, reference markers at known places.
//!
//! ```toml
//! [camera]                 # the keys of a scenario's [camera]; intrinsics from a
//! width = 1280             # camera calibration (e.g. OpenCV's calibrateCamera)
//! height = 720
//! fx = 910.0
//! fy = 910.0
//! cx = 640.0
//! cy = 360.0
//! k1 = -0.08
//! k2 = 0.01
//! position = [3.5, 0.8]    # a first guess of the pose; the references replace it
//! height_m = 3.0
//! marker_size_m = 0.16
//! marker_height_m = 0.56
//!
//! reference_size_m = 0.16  # the side of the floor reference markers (default: marker_size_m)
//! [[reference]]            # at least four, flat on the floor
//! marker = 45
//! position = [0.0, 0.0]
//! heading_deg = 0.0        # the direction of the marker image's columns
//! ```

use std::path::Path;

use anyhow::{bail, Context};
use serde::Deserialize;
use socioform_core::geometry::Vec2;
use socioform_core::scenario::{CameraEntry, CameraSpec, MARKER_IDS};
use socioform_vision::layout::Reference;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    camera: Option<CameraEntry>,
    #[serde(default)]
    reference_size_m: Option<f64>,
    #[serde(default)]
    reference: Vec<ReferenceEntry>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ReferenceEntry {
    marker: u32,
    position: [f64; 2],
    #[serde(default)]
    heading_deg: f64,
}

/// A checked calibration file.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub spec: CameraSpec,
    pub references: Vec<Reference>,
    pub reference_size: f64,
}

/// Parses and checks calibration text; `origin` names it in errors.
pub fn parse(text: &str, origin: &str) -> anyhow::Result<Calibration> {
    let f: File = toml::from_str(text).map_err(|e| {
        anyhow::anyhow!(
            "{origin}: {}",
            socioform_core::error::plain_types(e.message().trim())
        )
    })?;
    let spec = f
        .camera
        .unwrap_or_default()
        .check()
        .map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
    let reference_size = f.reference_size_m.unwrap_or(spec.marker_size);
    if !(reference_size.is_finite() && (0.01..=2.0).contains(&reference_size)) {
        bail!(
            "{origin}: key `reference_size_m` = {reference_size}: expected a size in [0.01, 2] m"
        );
    }
    let mut references = Vec::new();
    for (k, r) in f.reference.iter().enumerate() {
        if r.marker >= MARKER_IDS {
            bail!(
                "{origin}: key `reference[{k}].marker` = {}: expected a DICT_4X4_50 marker id in [0, 49]",
                r.marker
            );
        }
        if references.iter().any(|q: &Reference| q.marker == r.marker) {
            bail!(
                "{origin}: key `reference[{k}].marker`: marker {} appears twice",
                r.marker
            );
        }
        if !(r.position.iter().all(|v| v.is_finite() && v.abs() < 1e6) && r.heading_deg.is_finite())
        {
            bail!("{origin}: key `reference[{k}]`: position and heading must be finite");
        }
        references.push(Reference {
            marker: r.marker,
            position: Vec2::new(r.position[0], r.position[1]),
            heading: r.heading_deg.to_radians(),
        });
    }
    if !references.is_empty() && references.len() < 4 {
        bail!(
            "{origin}: key `reference`: {} reference markers; calibration needs at least four",
            references.len()
        );
    }
    Ok(Calibration {
        spec,
        references,
        reference_size,
    })
}

/// Reads a calibration file.
pub fn load(path: &Path) -> anyhow::Result<Calibration> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read calibration {}", path.display()))?;
    parse(&text, &path.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_with_four_references_is_read() {
        let c = parse(
            "[camera]\nheight_m = 3.0\n\n[[reference]]\nmarker = 40\nposition = [0, 0]\n\
             [[reference]]\nmarker = 41\nposition = [1, 0]\n[[reference]]\nmarker = 42\nposition = [1, 1]\n\
             [[reference]]\nmarker = 43\nposition = [0, 1]\nheading_deg = 90\n",
            "c.toml",
        )
        .expect("parses");
        assert_eq!(c.references.len(), 4);
        assert_eq!(c.spec.camera.centre.z, 3.0);
        assert!((c.references[3].heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn bad_files_name_the_key() {
        for (text, key) in [
            ("[camera]\nwidth = 0\n", "camera.width"),
            (
                "[[reference]]\nmarker = 60\nposition = [0, 0]\n",
                "reference[0].marker",
            ),
            (
                "[[reference]]\nmarker = 1\nposition = [0, 0]\n",
                "calibration needs at least four",
            ),
            ("colour = 1\n", "colour"),
        ] {
            let e = parse(text, "c.toml").expect_err(text).to_string();
            assert!(e.contains(key) && e.starts_with("c.toml"), "{e}");
        }
    }
}
