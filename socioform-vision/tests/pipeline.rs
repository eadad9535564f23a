//! The pipeline on rendered pixels: poses of markers at head height, and the
//! camera's pose found from four floor reference markers.

use socioform_core::scenario::CameraEntry;
use socioform_core::Vec2;
use socioform_vision::calibrate::calibrate;
use socioform_vision::detect::{check, Detector};
use socioform_vision::layout::{Layout, Reference};
use socioform_vision::render::{Kind, Renderer, Thing};

fn robot(marker: u32, x: f64, y: f64, heading: f64) -> Thing {
    Thing {
        marker: Some(marker),
        position: Vec2::new(x, y),
        heading,
        velocity: Vec2::new(0.16, 0.0),
        kind: Kind::Robot { body_radius: 0.2 },
    }
}

#[test]
fn markers_on_heads_give_their_floor_poses_to_millimetres() {
    let spec = CameraEntry::default().check().expect("camera");
    let mut r = Renderer::new(spec, 3).expect("renderer");
    let things = [
        robot(1, 0.0, 0.0, 0.0),
        robot(2, 3.5, 0.8, 2.0),
        robot(3, 7.2, 2.0, -2.5),
        robot(4, 1.0, 2.3, 1.2),
    ];
    let px = r.render(&things);
    let mut d = Detector::new(true).expect("detector");
    let raws = d
        .raw(&px, spec.camera.width, spec.camera.height)
        .expect("detect");
    let layout = Layout::every_marker_a_robot();
    let out = check(
        &spec.camera,
        &layout,
        spec.marker_size,
        spec.marker_height,
        &raws,
    );
    assert!(out.dropped.is_empty(), "{:?}", out.dropped);
    assert_eq!(out.detections.len(), 4);
    for t in &things {
        let m = t.marker.expect("marker");
        let det = out
            .detections
            .iter()
            .find(|d| d.marker == m)
            .unwrap_or_else(|| panic!("marker {m} not found"));
        let err = (det.position - t.position).norm();
        let herr = socioform_core::geometry::wrap_angle(det.heading - t.heading).abs();
        assert!(err < 0.004, "marker {m}: {err} m off");
        assert!(
            herr.to_degrees() < 1.5,
            "marker {m}: {}° off",
            herr.to_degrees()
        );
        assert!(det.quality > 0.8, "quality {}", det.quality);
    }
}

#[test]
fn four_floor_markers_give_the_camera_pose() {
    let spec = CameraEntry::default().check().expect("camera");
    let refs: Vec<Reference> = [
        (40, 0.0, -0.5),
        (41, 7.0, -0.5),
        (42, 7.0, 2.1),
        (43, 0.0, 2.1),
    ]
    .iter()
    .map(|&(m, x, y)| Reference {
        marker: m,
        position: Vec2::new(x, y),
        heading: 0.3,
    })
    .collect();
    let things: Vec<Thing> = refs
        .iter()
        .map(|r| Thing {
            marker: Some(r.marker),
            position: r.position,
            heading: r.heading,
            velocity: Vec2::zeros(),
            kind: Kind::Reference,
        })
        .collect();
    let mut r = Renderer::new(spec, 5).expect("renderer");
    let px = r.render(&things);
    let mut d = Detector::new(true).expect("detector");
    let cam = spec.camera;
    let raws = d.raw(&px, cam.width, cam.height).expect("detect");
    let c = calibrate(
        cam.width,
        cam.height,
        cam.intrinsics,
        spec.marker_size,
        &refs,
        &raws,
    )
    .expect("calibrates");
    assert_eq!(c.markers_used, 4);
    assert!(c.reprojection_rms_px < 0.5, "{}", c.reprojection_rms_px);
    assert!(
        (c.camera.centre - cam.centre).norm() < 0.03,
        "{:?}",
        c.camera.centre
    );
    // What matters: pixels map to the same floor points at head height.
    for (u, v) in [(100.0, 100.0), (640.0, 360.0), (1200.0, 650.0)] {
        let a = cam.unproject_to_plane(u, v, spec.marker_height).expect("a");
        let b = c
            .camera
            .unproject_to_plane(u, v, spec.marker_height)
            .expect("b");
        assert!((a - b).norm() < 0.01, "{a:?} vs {b:?}");
    }
    // Three markers are not enough.
    assert!(calibrate(
        cam.width,
        cam.height,
        cam.intrinsics,
        spec.marker_size,
        &refs[..3],
        &raws
    )
    .is_err());
}
