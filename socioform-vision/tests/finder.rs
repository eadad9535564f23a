//! The finder's windows find what a whole-frame search finds, and what a window
//! cannot see (a marker coming into view, a copy held up elsewhere, a marker gone)
//! is found by the whole-frame search that follows.

use socioform_core::scenario::{CameraEntry, CameraSpec};
use socioform_core::Vec2;
use socioform_vision::bench::scene;
use socioform_vision::detect::{Detector, Raw};
use socioform_vision::render::{Renderer, Thing};
use socioform_vision::roi::{Finder, FinderParams, Scan};

fn robot(marker: u32, x: f64, y: f64, heading: f64) -> Thing {
    Thing::standing_robot(marker, Vec2::new(x, y), heading)
}

fn ids(raws: &[Raw]) -> Vec<i32> {
    let mut v: Vec<i32> = raws.iter().map(|r| r.marker).collect();
    v.sort_unstable();
    v
}

fn all(_: i32) -> bool {
    true
}

fn worst_corner_gap(a: &[Raw], b: &[Raw]) -> f64 {
    let mut worst = 0.0f64;
    for r in a {
        let s = b
            .iter()
            .find(|s| s.marker == r.marker)
            .unwrap_or_else(|| panic!("marker {} missing", r.marker));
        for k in 0..4 {
            let d = ((r.corners[k].0 - s.corners[k].0).powi(2)
                + (r.corners[k].1 - s.corners[k].1).powi(2))
            .sqrt();
            worst = worst.max(d);
        }
    }
    worst
}

fn spec_at(w: u32, h: u32) -> CameraSpec {
    let spec = CameraEntry::default().check().expect("camera");
    CameraSpec {
        camera: spec.camera.resized(w, h),
        ..spec
    }
}

#[test]
fn windows_find_the_markers_a_whole_frame_search_finds() {
    let spec = spec_at(1280, 720);
    let cam = spec.camera;
    let mut renderer = Renderer::new(spec, 11).expect("renderer");
    let mut whole = Detector::new(true).expect("detector");
    let mut finder = Finder::new(FinderParams::default()).expect("finder");
    let mut windowed = 0;
    for f in 0..25 {
        let t = f64::from(f) * 0.1;
        let px = renderer.render(&scene(t));
        let (found, scan) = finder
            .find(t, &px, cam.width, cam.height, all)
            .expect("find");
        let reference = whole.raw(&px, cam.width, cam.height).expect("detect");
        assert_eq!(ids(&found), ids(&reference), "frame {f} ({scan:?})");
        let gap = worst_corner_gap(&found, &reference);
        assert!(gap < 0.05, "frame {f} ({scan:?}): corners {gap} px apart");
        match scan {
            Scan::Full => assert!(f % 10 == 0, "frame {f} searched whole"),
            Scan::Windows(n) => {
                windowed += 1;
                assert!(n >= 1 && n <= found.len(), "{n} windows");
            }
        }
    }
    assert_eq!(windowed, 22, "frames searched in windows");
    assert_eq!(finder.counts.full_scans, 3);
    assert_eq!(finder.counts.lost, 0);
}

#[test]
fn small_markers_are_found_in_enlarged_windows_at_the_same_place() {
    // 640×480 over the same area: markers about 11 pixels across.
    let spec = spec_at(640, 480);
    let cam = spec.camera;
    let mut renderer = Renderer::new(spec, 12).expect("renderer");
    let mut finder = Finder::new(FinderParams::default()).expect("finder");
    let things = [robot(1, 1.0, 0.5, 0.3), robot(2, 4.0, 1.5, -2.0)];
    let truth = |m: i32| {
        let th = &things[(m - 1) as usize];
        cam.project_at(th.position, spec.marker_height)
            .expect("in view")
    };
    let mut windowed = 0;
    for f in 0..10 {
        let t = f64::from(f) * 0.1;
        let px = renderer.render(&things);
        let (found, scan) = finder
            .find(t, &px, cam.width, cam.height, all)
            .expect("find");
        if matches!(scan, Scan::Windows(_)) {
            windowed += 1;
            assert_eq!(ids(&found), vec![1, 2], "frame {f}");
        }
        for r in &found {
            let (u, v) = truth(r.marker);
            let cu = r.corners.iter().map(|c| c.0).sum::<f64>() / 4.0;
            let cv = r.corners.iter().map(|c| c.1).sum::<f64>() / 4.0;
            let d = ((cu - u).powi(2) + (cv - v).powi(2)).sqrt();
            assert!(
                d < 0.5,
                "frame {f} ({scan:?}): marker {} {d} px off",
                r.marker
            );
        }
    }
    assert_eq!(windowed, 9);
}

#[test]
fn what_a_window_cannot_see_is_found_by_the_next_whole_frame_search() {
    let spec = spec_at(1280, 720);
    let cam = spec.camera;
    let mut renderer = Renderer::new(spec, 13).expect("renderer");
    let params = FinderParams::default();
    let mut finder = Finder::new(params).expect("finder");
    let mut find = |t: f64, things: &[Thing]| {
        let px = renderer.render(things);
        finder
            .find(t, &px, cam.width, cam.height, all)
            .expect("find")
    };
    let one = [robot(1, 1.0, 0.5, 0.0)];
    assert_eq!(find(0.0, &one).1, Scan::Full);
    assert_eq!(find(0.1, &one).1, Scan::Windows(1));
    // A second marker comes into view: the windows do not see it...
    let two = [robot(1, 1.0, 0.5, 0.0), robot(2, 5.0, 1.5, 1.0)];
    let (found, scan) = find(0.2, &two);
    assert_eq!((ids(&found), scan), (vec![1], Scan::Windows(1)));
    // ...the whole-frame search a second after the last one does.
    let mut t = 0.3;
    let mut seen_at = None;
    while t < 1.05 {
        let (found, scan) = find(t, &two);
        if ids(&found) == vec![1, 2] {
            seen_at = Some((t, scan));
            break;
        }
        t += 0.1;
    }
    let (t_seen, scan) = seen_at.expect("marker 2 found");
    assert_eq!(scan, Scan::Full);
    assert!(
        t_seen <= params.full_scan_every_s + 1e-9,
        "found at {t_seen}"
    );
    // A copy of marker 2 held up elsewhere: found by the next whole-frame search,
    // so the checks after the finder see the duplicate.
    let copied = [
        robot(1, 1.0, 0.5, 0.0),
        robot(2, 5.0, 1.5, 1.0),
        robot(2, 3.0, 2.0, 0.0),
    ];
    let mut t = t_seen + 0.1;
    let mut copies = 0;
    while t < t_seen + 1.05 {
        let (found, _) = find(t, &copied);
        copies = found.iter().filter(|r| r.marker == 2).count();
        if copies == 2 {
            break;
        }
        t += 0.1;
    }
    assert_eq!(copies, 2, "the copy was never found");
    // A marker that leaves: its window loses it and the next frame is searched whole.
    let (found, scan) = find(t + 0.1, &one);
    assert!(matches!(scan, Scan::Windows(_)), "{scan:?}");
    assert_eq!(ids(&found), vec![1]);
    assert_eq!(find(t + 0.2, &one).1, Scan::Full);
    // A gap in the stamps, or a stamp going back: searched whole.
    assert!(matches!(find(t + 0.3, &one).1, Scan::Windows(_)));
    assert_eq!(find(t + 1.0, &one).1, Scan::Full);
    assert!(matches!(find(t + 1.1, &one).1, Scan::Windows(_)));
    assert_eq!(find(t + 0.5, &one).1, Scan::Full);
}

#[test]
fn every_frame_is_searched_whole_when_asked() {
    let spec = spec_at(640, 480);
    let cam = spec.camera;
    let mut renderer = Renderer::new(spec, 14).expect("renderer");
    let mut finder = Finder::new(FinderParams {
        full_scan_every_s: 0.0,
        ..FinderParams::default()
    })
    .expect("finder");
    let one = [robot(1, 1.0, 0.5, 0.0)];
    for f in 0..4 {
        let px = renderer.render(&one);
        let (_, scan) = finder
            .find(f64::from(f) * 0.1, &px, cam.width, cam.height, all)
            .expect("find");
        assert_eq!(scan, Scan::Full);
    }
}

/// 24 robots over the image at 24 headings, `side_px` pixels across at the centre.
fn grid_under(w: u32, h: u32, side_px: f64) -> (CameraSpec, Vec<Thing>) {
    let entry = CameraEntry {
        width: w,
        height: h,
        position: [0.0, 0.0],
        // The default lens: fx = w / 2 (90°), markers 0.16 m at 0.56 m.
        height_m: 0.56 + (f64::from(w) / 2.0) * 0.16 / side_px,
        ..CameraEntry::default()
    };
    let spec = entry.check().expect("camera");
    let half_w = (entry.height_m - 0.56) * 0.8;
    let half_h = half_w * f64::from(h) / f64::from(w);
    let mut things = Vec::new();
    for i in 0..8 {
        for j in 0..3 {
            let x = -half_w + (f64::from(i) + 0.5) * 2.0 * half_w / 8.0;
            let y = -half_h + (f64::from(j) + 0.5) * 2.0 * half_h / 3.0;
            let k = things.len() as u32;
            things.push(robot(k + 1, x, y, f64::from(k) * 0.13));
        }
    }
    (spec, things)
}

#[test]
fn a_whole_frame_search_finds_small_markers_in_wide_images_too() {
    // OpenCV's smallest candidate is a rate of the image's larger side; socioform's
    // is a number of pixels, so a marker that is found in a 1280-pixel-wide image is
    // found in a 2400-pixel-wide one as well.
    for (w, h) in [(1280, 720), (1664, 560), (2400, 816), (1200, 1200)] {
        let (spec, things) = grid_under(w, h, 16.0);
        for t in &things {
            assert!(
                socioform_vision::render::marker_visible(&spec, t, 4.0),
                "{w}×{h}: marker {:?} out of view",
                t.marker
            );
        }
        let mut renderer = Renderer::new(spec, 5).expect("renderer");
        let px = renderer.render(&things);
        let mut whole = Detector::new(true).expect("detector");
        let raws = whole.raw(&px, w, h).expect("detect");
        let want: Vec<i32> = (1..=24).collect();
        assert_eq!(ids(&raws), want, "{w}×{h}: whole-frame detect_markers");
        let mut finder = Finder::new(FinderParams::default()).expect("finder");
        let (found, scan) = finder.find(0.0, &px, w, h, all).expect("find");
        assert_eq!(scan, Scan::Full);
        assert_eq!(ids(&found), want, "{w}×{h}: the finder's first frame");
    }
}

#[test]
fn a_marker_walking_square_to_the_image_is_found_in_nearly_every_frame() {
    // The crossing's camera (1200 × 1200 from 6 m): markers about 17 pixels across,
    // walking along the image's columns with their sides square to it, as the
    // crossing's robots do. Such a marker fails to decode in some frames at one
    // scale and not at the other: the window that lost it tries both.
    let entry = CameraEntry {
        width: 1200,
        height: 1200,
        position: [5.0, 5.0],
        height_m: 6.0,
        ..CameraEntry::default()
    };
    let spec = entry.check().expect("camera");
    let (mut frames, mut found_in) = (0, 0);
    for marker in [1, 4, 5] {
        let mut renderer = Renderer::new(spec, 9).expect("renderer");
        let mut finder = Finder::new(FinderParams::default()).expect("finder");
        for k in 0..300 {
            let t = f64::from(k) * 0.1;
            let heading = std::f64::consts::FRAC_PI_2 + 0.02 * (0.3 * t).sin();
            let thing = Thing {
                velocity: Vec2::new(0.0, 0.1),
                ..robot(marker, 5.0, 0.8 + 0.03 * f64::from(k), heading)
            };
            assert!(socioform_vision::render::marker_visible(&spec, &thing, 3.0));
            let px = renderer.render(&[thing]);
            let (found, _) = finder.find(t, &px, 1200, 1200, all).expect("find");
            frames += 1;
            if found.iter().any(|r| r.marker == marker as i32) {
                found_in += 1;
            }
        }
    }
    let rate = f64::from(found_in) / f64::from(frames);
    // 892 of 900 here; 846 when a lost marker's window was tried at one scale.
    assert!(rate >= 0.98, "found in {found_in} of {frames} frames");
}
