//! What the fuzz targets (`fuzz/`) and the seed-corpus test check of a decoder on
//! any bytes: it never panics, and whatever it accepts passes the message's own
//! checks and survives an encode–decode round trip unchanged.

use crate::codec::{decode, encode};
use crate::msg::{
    Clock, CmdBatch, Message, ObstaclePose, PoseBatch, Reference, RobotPose, RobotState, StepCmd,
    Truth, VcState,
};

/// The decoders by the name of their fuzz target.
pub const TARGETS: [&str; 10] = [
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
        _ => return false,
    }
    true
}
