//! What the fuzz targets (`fuzz/`) and the seed-corpus test check of a decoder on
//! any bytes: it never panics, and whatever it accepts passes the message's own
//! checks and survives an encode–decode round trip unchanged.

use crate::camera::{decode_frame, encode_frame};
use crate::codec::{decode, encode};
use crate::msg::{
    Adjacency, Clock, CmdBatch, Message, ObstaclePose, PoseBatch, Reference, RobotPose, RobotState,
    StepCmd, Truth, VcState,
};

/// The decoders by the name of their fuzz target.
pub const TARGETS: [&str; 12] = [
    "decode_robot_pose",
    "decode_obstacle_pose",
    "decode_vc_state",
    "decode_reference",
    "decode_robot_state",
    "decode_step_cmd",
    "decode_truth",
    "decode_clock",
    "decode_pose_batch",
    "decode_cmd_batch",
    "decode_adjacency",
    "decode_camera_frame",
];

/// Decodes `bytes` as `M` and checks what is accepted; panics on a broken law.
pub fn check_decode<M: Message + PartialEq + std::fmt::Debug>(bytes: &[u8]) {
    if let Ok(m) = decode::<M>(bytes) {
        if let Err(e) = m.check() {
            panic!("decode accepted a {} that fails its check: {e}", M::KIND);
        }
        let again = encode(&m);
        match decode::<M>(&again) {
            Ok(back) => assert_eq!(back, m, "{} changed in a round trip", M::KIND),
            Err(e) => panic!("a decoded {} does not decode again: {e}", M::KIND),
        }
    }
}

/// Decodes `bytes` as a camera frame (`<ns>/sim/camera`) and checks what is
/// accepted: its pixels are exactly `step × height` bytes, and it survives an
/// encode–decode round trip unchanged; panics on a broken law.
pub fn check_frame(bytes: &[u8]) {
    if let Ok(f) = decode_frame(bytes) {
        let h = &f.header;
        assert_eq!(
            f.data.len(),
            h.step as usize * h.height as usize,
            "decode accepted a frame whose pixels are not step × height bytes"
        );
        assert!(
            h.step >= h.width && h.width > 0 && h.height > 0 && h.stamp.is_finite(),
            "decode accepted a frame header that fails its checks: {h:?}"
        );
        match decode_frame(&encode_frame(&f)) {
            Ok(back) => assert_eq!(back, f, "a frame changed in a round trip"),
            Err(e) => panic!("a decoded frame does not decode again: {e}"),
        }
    }
}

/// Runs the check of the decoder a target names; `false` if no target has that name.
pub fn check_target(target: &str, bytes: &[u8]) -> bool {
    match target {
        "decode_robot_pose" => check_decode::<RobotPose>(bytes),
        "decode_obstacle_pose" => check_decode::<ObstaclePose>(bytes),
        "decode_vc_state" => check_decode::<VcState>(bytes),
        "decode_reference" => check_decode::<Reference>(bytes),
        "decode_robot_state" => check_decode::<RobotState>(bytes),
        "decode_step_cmd" => check_decode::<StepCmd>(bytes),
        "decode_truth" => check_decode::<Truth>(bytes),
        "decode_clock" => check_decode::<Clock>(bytes),
        "decode_pose_batch" => check_decode::<PoseBatch>(bytes),
        "decode_cmd_batch" => check_decode::<CmdBatch>(bytes),
        "decode_adjacency" => check_decode::<Adjacency>(bytes),
        "decode_camera_frame" => check_frame(bytes),
        _ => return false,
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Frame, FrameHeader, MONO8};
    use crate::SCHEMA;

    #[test]
    fn every_target_is_checked_and_accepted_inputs_go_through_the_checks() {
        for t in TARGETS {
            assert!(check_target(t, b"{}"), "{t} has no check");
        }
        assert!(!check_target("decode_nothing", b"{}"));
        // The accepting paths run (they panic on a broken law).
        let f = Frame {
            header: FrameHeader {
                schema: SCHEMA,
                stamp: 1.5,
                seq: 7,
                frame_id: "overhead".into(),
                width: 4,
                height: 2,
                encoding: MONO8.into(),
                step: 6,
            },
            data: (0..12).collect(),
        };
        let bytes = encode_frame(&f);
        assert_eq!(decode_frame(&bytes), Ok(f));
        check_frame(&bytes);
        let g = Adjacency {
            schema: SCHEMA,
            stamp: 2.0,
            ids: vec![1, 2],
            adjacency: vec![vec![0.0, 1.0], vec![0.5, 0.0]],
        };
        let bytes = encode(&g);
        assert_eq!(decode::<Adjacency>(&bytes), Ok(g));
        check_decode::<Adjacency>(&bytes);
    }
}
