//! What the fuzz targets (`fuzz/`) and the seed-corpus test check of a decoder on
//! any bytes: it never panics, and whatever it accepts passes the message's own
//! checks and survives an encode–decode round trip unchanged.

use crate::camera::{decode_frame, encode_frame, MAX_SIDE, MONO8};
use crate::codec::{decode, encode};
use crate::msg::{
    Adjacency, Clock, CmdBatch, Message, ObstaclePose, PoseBatch, Reference, RobotPose, RobotState,
    StepCmd, Truth, VcState,
};
use crate::SCHEMA;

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
/// Whether `bytes` was accepted.
pub fn check_decode<M: Message + PartialEq + std::fmt::Debug>(bytes: &[u8]) -> bool {
    let decoded = decode::<M>(bytes);
    if let Ok(m) = &decoded {
        if let Err(e) = m.check() {
            panic!("decode accepted a {} that fails its check: {e}", M::KIND);
        }
        let again = encode(m);
        match decode::<M>(&again) {
            Ok(back) => assert_eq!(&back, m, "{} changed in a round trip", M::KIND),
            Err(e) => panic!("a decoded {} does not decode again: {e}", M::KIND),
        }
    }
    decoded.is_ok()
}

/// Decodes `bytes` as a camera frame (`<ns>/sim/camera`) and checks what is
/// accepted: its pixels are exactly `step × height` bytes, and it survives an
/// encode–decode round trip unchanged; panics on a broken law. Whether `bytes` was
/// accepted.
pub fn check_frame(bytes: &[u8]) -> bool {
    let decoded = decode_frame(bytes);
    if let Ok(f) = &decoded {
        let h = &f.header;
        assert_eq!(
            f.data.len(),
            h.step as usize * h.height as usize,
            "decode accepted a frame whose pixels are not step × height bytes"
        );
        let side = 1..=MAX_SIDE;
        assert!(
            h.schema == SCHEMA
                && h.encoding == MONO8
                && h.stamp.is_finite()
                && side.contains(&h.width)
                && side.contains(&h.height)
                && (h.width..=4 * MAX_SIDE).contains(&h.step),
            "decode accepted a frame header that fails its checks: {h:?}"
        );
        match decode_frame(&encode_frame(f)) {
            Ok(back) => assert_eq!(&back, f, "a frame changed in a round trip"),
            Err(e) => panic!("a decoded frame does not decode again: {e}"),
        }
    }
    decoded.is_ok()
}

/// Runs the check of the decoder a target names: whether it accepted `bytes`, or
/// `None` if no target has that name.
pub fn check_target(target: &str, bytes: &[u8]) -> Option<bool> {
    Some(match target {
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
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Frame, FrameHeader};

    #[test]
    fn every_target_is_checked_and_accepted_inputs_go_through_the_checks() {
        for t in TARGETS {
            assert_eq!(check_target(t, b"{}"), Some(false), "{t}");
        }
        assert_eq!(check_target("decode_nothing", b"{}"), None);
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
        assert!(check_frame(&bytes));
        assert_eq!(check_target("decode_camera_frame", &bytes), Some(true));
        let g = Adjacency {
            schema: SCHEMA,
            stamp: 2.0,
            ids: vec![1, 2],
            adjacency: vec![vec![0.0, 1.0], vec![0.5, 0.0]],
        };
        let bytes = encode(&g);
        assert_eq!(decode::<Adjacency>(&bytes), Ok(g));
        assert!(check_decode::<Adjacency>(&bytes));
        assert_eq!(check_target("decode_adjacency", &bytes), Some(true));
    }
}
