//! Vision in the loop: vlm-server as a real process over Zenoh, fed rendered and
//! broken frames; and the whole lab localized by vision.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Read;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use socioform_core::Vec2;
use socioform_tests::{
    assert_paper_acceptance, binary, free_port, lock, scenario, scratch, watch_token, workspace,
};
use socioform_vision::render::{Kind, Renderer, Thing};
use socioform_wire::camera::{encode_frame, Frame, FRAME_ENCODING};
use socioform_wire::{decode, ObstaclePose, PoseBatch, RobotPose};

fn robot(marker: u32, x: f64, y: f64, heading: f64) -> Thing {
    Thing::standing_robot(marker, Vec2::new(x, y), heading)
}

/// vlm-server, fed frames with markers missing, cut by the image's border,
/// duplicated, replaced by noise, and payloads that are not frames: it keeps
/// running, publishes poses only for markers that were wholly in the frame, and
/// counts and logs what it dropped.
#[tokio::test(flavor = "multi_thread")]
async fn vlm_server_survives_bad_frames_and_publishes_only_markers_it_saw() {
    let s = scenario("paper-fig10");
    let spec = s.camera;
    let cam = spec.camera;
    let (w, h) = (cam.width, cam.height);
    let port = free_port();
    let ns = format!("test-vision-{}", std::process::id());
    let out = scratch("vlm-bad-frames");

    // This test's session listens; vlm-server connects to it.
    let c = socioform_tests::zenoh_config(
        "peer",
        &[("listen/endpoints", format!("[\"tcp/127.0.0.1:{port}\"]"))],
    );
    let session = zenoh::open(c).await.expect("open session");

    let poses: Arc<Mutex<Vec<(u32, f64, bool)>>> = Arc::default();
    // What the callback found wrong: it runs on Zenoh's threads, where a panic
    // would not fail the test, so it is asserted empty at the end.
    let bad: Arc<Mutex<Vec<String>>> = Arc::default();
    let (p2, b2) = (poses.clone(), bad.clone());
    let _sub = session
        .declare_subscriber(format!("{ns}/vlm/**"))
        .callback(move |sample| {
            let bytes = sample.payload().to_bytes();
            let key = sample.key_expr().as_str().to_string();
            if key.ends_with("/vlm/poses") {
                match decode::<PoseBatch>(&bytes) {
                    Ok(b) => {
                        if let Some(p) = b
                            .robots
                            .iter()
                            .find(|p| !(p.quality >= 0.0 && p.quality <= 1.0))
                        {
                            lock(&b2).push(format!(
                                "{key}: robot {} of quality {} in a batch",
                                p.id, p.quality
                            ));
                        }
                    }
                    Err(e) => lock(&b2).push(format!("{key}: not a pose batch: {e}")),
                }
            } else if key.contains("/vlm/robot/") {
                match decode::<RobotPose>(&bytes) {
                    Ok(p) => {
                        if !(p.quality >= 0.0 && p.quality <= 1.0 && p.x.is_finite()) {
                            lock(&b2).push(format!("{key}: quality {}, x = {}", p.quality, p.x));
                        }
                        lock(&p2).push((p.id, p.stamp, true));
                    }
                    Err(e) => lock(&b2).push(format!("{key}: not a robot pose: {e}")),
                }
            } else {
                match decode::<ObstaclePose>(&bytes) {
                    Ok(p) => lock(&p2).push((p.id, p.stamp, false)),
                    Err(e) => lock(&b2).push(format!("{key}: not an obstacle pose: {e}")),
                }
            }
        })
        .await
        .expect("subscribe");
    let (_token, alive) = watch_token(&session, format!("{ns}/alive/vlm-server/0")).await;

    let mut child = std::process::Command::new(binary("vlm-server"))
        .arg("--scenario")
        .arg(workspace().join("deploy/scenarios/paper-fig10.toml"))
        .args(["--source", "zenoh", "--status-every", "1", "--debug-out"])
        .arg(out.join("debug"))
        .args([
            "--connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--listen",
            "tcp/127.0.0.1:0",
            "--no-multicast-scouting",
            "--namespace",
            &ns,
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(socioform_tests::log(&out, "vlm-server"))
        .spawn()
        .expect("start vlm-server");
    let wait_for = |what: &str, limit: Duration, f: &dyn Fn() -> bool| {
        let start = Instant::now();
        while !f() {
            assert!(
                start.elapsed() < limit,
                "{what} not within {limit:?}; see {}",
                out.display()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    wait_for("vlm-server's token", Duration::from_secs(60), &|| {
        *alive.lock().expect("lock")
    });

    let key = format!("{ns}/sim/camera");
    let send = |bytes: Vec<u8>| {
        let session = session.clone();
        let key = key.clone();
        async move {
            // Blocking congestion control, as sim-world's camera uses: with
            // Zenoh's default (drop) a burst of 0.9 MB frames can be dropped at
            // the sender, and the test would wait on frames that never left.
            session
                .put(&key, bytes)
                .encoding(zenoh::bytes::Encoding::from(FRAME_ENCODING))
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .await
                .expect("put frame");
        }
    };
    let mut renderer = Renderer::new(spec, 7).expect("renderer");
    let mut seq = 0u64;
    let mut frame = |stamp: f64, pixels: Vec<u8>| {
        seq += 1;
        encode_frame(&Frame::mono8(stamp, seq, "test", w, h, pixels))
    };
    // On the left edge of the image at head height: a marker centred there is cut.
    let edge = cam
        .unproject_to_plane(0.0, f64::from(h) / 2.0, spec.marker_height)
        .expect("edge");
    let obstacle = Thing {
        marker: Some(49),
        position: Vec2::new(2.0, 0.6),
        heading: 0.0,
        velocity: Vec2::zeros(),
        kind: Kind::Obstacle { radius: 0.15 },
    };
    // (stamp, things, the robot ids that must be published, the ids that may be).
    type Case = (f64, Vec<Thing>, Vec<u32>, Vec<u32>);
    let cases: Vec<Case> = vec![
        // R3 and R4 missing.
        (
            1.0,
            vec![robot(1, 1.0, 1.0, 0.2), robot(2, 2.5, 0.2, -1.0)],
            vec![1, 2],
            vec![1, 2],
        ),
        // R3 cut by the border.
        (
            2.0,
            vec![
                robot(1, 1.1, 1.0, 0.2),
                robot(3, edge.x, edge.y, 0.0),
                obstacle,
            ],
            vec![1],
            vec![1],
        ),
        // R2 twice.
        (
            3.0,
            vec![
                robot(2, 3.0, 1.0, 0.0),
                robot(2, 5.0, 0.3, 1.0),
                robot(4, 6.0, 1.2, 3.0),
            ],
            vec![4],
            vec![4],
        ),
    ];
    let robot_poses_at = |stamp: f64| -> BTreeSet<u32> {
        poses
            .lock()
            .expect("lock")
            .iter()
            .filter(|p| p.2 && (p.1 - stamp).abs() < 1e-9)
            .map(|p| p.0)
            .collect()
    };
    let mut allowed: BTreeMap<i64, Vec<u32>> = BTreeMap::new();
    for (stamp, things, must, may) in &cases {
        let px = renderer.render(things);
        send(frame(*stamp, px)).await;
        allowed.insert((stamp * 1e3) as i64, may.clone());
        wait_for(
            &format!("the poses of frame t = {stamp}"),
            Duration::from_secs(30),
            &|| must.iter().all(|id| robot_poses_at(*stamp).contains(id)),
        );
    }
    // Markers replaced by noise: random pixels where R2, R3, R4 would be.
    let mut rng = 0x1234_5678u64;
    let mut next = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    let mut px = renderer.render(&[robot(1, 1.2, 1.0, 0.2)]);
    for &(x, y) in &[(2.5, 0.5), (4.0, 1.0), (6.0, 0.5)] {
        let (u, v) = cam
            .project_at(Vec2::new(x, y), spec.marker_height)
            .expect("in view");
        for dy in -20i64..20 {
            for dx in -20i64..20 {
                let (xx, yy) = (u as i64 + dx, v as i64 + dy);
                px[(yy * i64::from(w) + xx) as usize] = (next() & 0xFF) as u8;
            }
        }
    }
    send(frame(4.0, px)).await;
    allowed.insert(4000, vec![1]);
    wait_for(
        "the pose of the noisy frame",
        Duration::from_secs(30),
        &|| robot_poses_at(4.0).contains(&1),
    );
    // A whole frame of noise.
    let noise: Vec<u8> = (0..w * h).map(|_| (next() & 0xFF) as u8).collect();
    send(frame(4.5, noise)).await;
    allowed.insert(4500, vec![]);

    // Payloads that are not frames.
    let good = frame(5.0, renderer.render(&[robot(1, 1.3, 1.0, 0.2)]));
    let mut bad_magic = good.clone();
    bad_magic[0] = b'X';
    let mut bad_header = good.clone();
    bad_header[9] = b'#';
    let mut huge_header = good.clone();
    huge_header[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
    let mut wrong_size = frame(5.0, vec![0u8; 100]);
    wrong_size.truncate(wrong_size.len() - 1);
    for bytes in [
        vec![],
        b"SFC".to_vec(),
        bad_magic,
        bad_header,
        huge_header,
        good[..good.len() / 2].to_vec(),
        wrong_size,
        br#"{"schema":1,"stamp":5.0,"id":1,"x":0,"y":0}"#.to_vec(),
    ] {
        send(bytes).await;
    }
    // Still alive: a good frame after them gets its pose.
    send(good).await;
    allowed.insert(5000, vec![1]);
    wait_for(
        "the pose after the bad payloads",
        Duration::from_secs(30),
        &|| robot_poses_at(5.0).contains(&1),
    );
    assert!(
        child.try_wait().expect("try_wait").is_none(),
        "vlm-server died"
    );

    for (id, stamp, is_robot) in poses.lock().expect("lock").iter() {
        let may = allowed
            .get(&((stamp * 1e3).round() as i64))
            .unwrap_or_else(|| panic!("a pose stamped {stamp}, at no frame"));
        if *is_robot {
            assert!(
                may.contains(id),
                "robot {id} published at t = {stamp}; only {may:?} were in view"
            );
        } else {
            assert!(
                (*stamp - 2.0).abs() < 1e-9 && *id == 1,
                "obstacle {id} at t = {stamp}"
            );
        }
    }

    let stopped = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(stopped.success());
    // It ends on SIGTERM within a deadline; one that hangs is killed and fails
    // the test rather than hanging it.
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(s) = child.try_wait().expect("try_wait") {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "vlm-server still runs 30 s after SIGTERM; see {}",
                out.display()
            );
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    assert!(status.success(), "vlm-server exited with {status}");
    // vlm-server has ended: it publishes nothing more.
    {
        let b = lock(&bad);
        assert!(
            b.is_empty(),
            "{} bad publications of vlm-server, the first: {:#?}",
            b.len(),
            &b[..b.len().min(5)]
        );
    }
    let mut summary = String::new();
    child
        .stdout
        .take()
        .expect("stdout")
        .read_to_string(&mut summary)
        .expect("read stdout");
    let summary: serde_json::Value = serde_json::from_str(summary.trim()).expect("summary JSON");
    println!("{summary}");
    let bad = &summary["bad_input"];
    for cause in [
        "too-short",
        "bad-magic",
        "malformed-header",
        "header-too-large",
        "length",
    ] {
        assert!(
            bad[format!("frame/{cause}")].as_u64().unwrap_or(0) >= 1,
            "no frame/{cause} in {summary}"
        );
    }
    let counts = &summary["counts"];
    assert!(
        counts["dropped/duplicate"].as_u64().unwrap_or(0) >= 2,
        "{summary}"
    );
    assert!(counts["frames"].as_u64().unwrap_or(0) >= 5, "{summary}");
    let log = std::fs::read_to_string(out.join("vlm-server.log")).expect("log");
    assert!(
        log.contains("dropped frame/bad-magic"),
        "the log does not say what was dropped"
    );
    let debug = std::fs::read_dir(out.join("debug"))
        .expect("debug frames")
        .count();
    assert!(debug >= 5, "{debug} debug frames");
    let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
}

/// Runs `lab up --localization vision --time-scale 2` on a shipped scenario to its
/// end, expects it to succeed and to have scored vision against the truth as a
/// camera that sees everyone does (poses within 1 cm and 2° RMS, at least 99 % of
/// the robots in view found, no false positive, nobody out of view); returns the
/// report.
fn lab_up_with_vision(file: &str, name: &str) -> serde_json::Value {
    let out = scratch(name);
    let status = std::process::Command::new(binary("lab"))
        .args(["up", "--localization", "vision", "--time-scale", "2"])
        .arg("--scenario")
        .arg(workspace().join("deploy/scenarios").join(file))
        .arg("--out")
        .arg(&out)
        .stdout(socioform_tests::log(&out, "lab-stdout"))
        .status()
        .expect("run lab");
    assert!(
        status.success(),
        "lab up failed: {status}; see {}",
        out.display()
    );
    let text = std::fs::read_to_string(out.join("report.json")).expect("report");
    let report: serde_json::Value = serde_json::from_str(&text).expect("json");
    assert_eq!(report["mode"], "live");
    assert_eq!(report["localization"], "vision");
    let v = &report["vision"];
    println!("vision: {v}");
    let f = |k: &str| {
        v[k].as_f64()
            .unwrap_or_else(|| panic!("no vision.{k}: {v}"))
    };
    assert!(f("frames") >= 500.0, "{v}");
    assert!(f("position_rms_m") <= 0.01, "{v}");
    assert!(f("heading_rms_deg") <= 2.0, "{v}");
    assert!(f("detection_rate") >= 0.99, "{v}");
    assert_eq!(f("false_positives"), 0.0, "{v}");
    assert_eq!(v["out_of_view"], serde_json::json!([]), "{v}");
    // The misses behind a detection rate under 1 are named, robot by robot.
    let missed = v["missed"].as_array().expect("vision.missed");
    assert_eq!(missed.is_empty(), f("detection_rate") == 1.0, "{v}");
    report
}

/// `lab up --localization vision`: the paper's run with poses from pixels meets the
/// paper acceptance, and its report scores vision against the truth.
#[test]
fn lab_up_with_vision_meets_the_paper_acceptance() {
    let report = lab_up_with_vision("paper-fig10.toml", "lab-vision");
    assert_paper_acceptance(&report);
}

/// `lab up --localization vision` on the crossing, under the scenario's own square
/// camera (1200 × 1200 from 6 m up): both formations are followed from pixels all
/// the way, pass each other without touching and reach their goals.
#[test]
fn lab_up_with_vision_follows_the_crossing_under_its_own_camera() {
    let report = lab_up_with_vision("crossing.toml", "lab-vision-crossing");
    let robots = report["robots"].as_array().expect("robots");
    assert_eq!(robots.len(), 6);
    for r in robots {
        assert_eq!(r["reached"], true, "{r}");
    }
    for g in report["groups"].as_array().expect("groups") {
        let rms = g["formation_rms_final_m"].as_f64().unwrap_or(f64::MAX);
        assert!(rms <= 0.05, "{}: final formation RMS {rms} m", g["name"]);
    }
    assert_eq!(
        report["body_overlaps"]["total"], 0,
        "{}",
        report["body_overlaps"]
    );
}
