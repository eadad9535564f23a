//! Which SPEC §4 key group a key belongs to, and so which schema its channel has.

/// The key groups of SPEC §4 that carry JSON payloads, plus the simulation clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Group {
    /// `<ns>/vlm/robot/<id>/pose`
    RobotPose,
    /// `<ns>/vlm/obstacle/<id>/pose`
    ObstaclePose,
    /// `<ns>/vc/<group>/state`
    VcState,
    /// `<ns>/vc/<group>/ref/<id>`
    Reference,
    /// `<ns>/robot/<id>/state`
    RobotState,
    /// `<ns>/robot/<id>/cmd`
    StepCmd,
    /// `<ns>/sim/robot/<id>/truth`
    Truth,
    /// `<ns>/sim/clock`
    Clock,
}

impl Group {
    /// Every group.
    pub const ALL: [Group; 8] = [
        Group::RobotPose,
        Group::ObstaclePose,
        Group::VcState,
        Group::Reference,
        Group::RobotState,
        Group::StepCmd,
        Group::Truth,
        Group::Clock,
    ];

    /// The group of `key` under namespace `ns`, if it is one of the JSON key groups.
    pub fn of(ns: &str, key: &str) -> Option<Group> {
        let rest = key.strip_prefix(ns)?.strip_prefix('/')?;
        let c: Vec<&str> = rest.split('/').collect();
        let id = |s: &str| s.parse::<u32>().is_ok();
        let chunk = |s: &str| socioform_wire::keys::is_chunk(s);
        match c.as_slice() {
            ["vlm", "robot", i, "pose"] if id(i) => Some(Group::RobotPose),
            ["vlm", "obstacle", i, "pose"] if id(i) => Some(Group::ObstaclePose),
            ["vc", g, "state"] if chunk(g) => Some(Group::VcState),
            ["vc", g, "ref", i] if chunk(g) && id(i) => Some(Group::Reference),
            ["robot", i, "state"] if id(i) => Some(Group::RobotState),
            ["robot", i, "cmd"] if id(i) => Some(Group::StepCmd),
            ["sim", "robot", i, "truth"] if id(i) => Some(Group::Truth),
            ["sim", "clock"] => Some(Group::Clock),
            _ => None,
        }
    }

    /// The schema name of the group's channels (the message type's name).
    pub fn schema_name(self) -> &'static str {
        match self {
            Group::RobotPose => "socioform.RobotPose",
            Group::ObstaclePose => "socioform.ObstaclePose",
            Group::VcState => "socioform.VcState",
            Group::Reference => "socioform.Reference",
            Group::RobotState => "socioform.RobotState",
            Group::StepCmd => "socioform.StepCmd",
            Group::Truth => "socioform.Truth",
            Group::Clock => "socioform.Clock",
        }
    }

    /// Checks that `payload` decodes as this group's message (the wire codec's checks:
    /// size, shape, schema version, finite numbers) and returns its stamp.
    pub fn check(self, payload: &[u8]) -> Result<f64, socioform_wire::WireError> {
        use socioform_wire::{decode, Message};
        fn stamp<M: Message>(b: &[u8]) -> Result<f64, socioform_wire::WireError> {
            decode::<M>(b).map(|m| m.stamp())
        }
        match self {
            Group::RobotPose => stamp::<socioform_wire::RobotPose>(payload),
            Group::ObstaclePose => stamp::<socioform_wire::ObstaclePose>(payload),
            Group::VcState => stamp::<socioform_wire::VcState>(payload),
            Group::Reference => stamp::<socioform_wire::Reference>(payload),
            Group::RobotState => stamp::<socioform_wire::RobotState>(payload),
            Group::StepCmd => stamp::<socioform_wire::StepCmd>(payload),
            Group::Truth => stamp::<socioform_wire::Truth>(payload),
            Group::Clock => stamp::<socioform_wire::Clock>(payload),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use socioform_wire::Keys;

    #[test]
    fn every_spec_key_has_its_group() {
        let k = Keys::new("lab/a").expect("namespace");
        let ns = k.namespace();
        assert_eq!(Group::of(ns, &k.robot_pose(3)), Some(Group::RobotPose));
        assert_eq!(
            Group::of(ns, &k.obstacle_pose(1)),
            Some(Group::ObstaclePose)
        );
        assert_eq!(Group::of(ns, &k.vc_state("g")), Some(Group::VcState));
        assert_eq!(Group::of(ns, &k.vc_ref("g", 2)), Some(Group::Reference));
        assert_eq!(Group::of(ns, &k.robot_state(2)), Some(Group::RobotState));
        assert_eq!(Group::of(ns, &k.robot_cmd(2)), Some(Group::StepCmd));
        assert_eq!(Group::of(ns, &k.sim_truth(2)), Some(Group::Truth));
        assert_eq!(Group::of(ns, &k.sim_clock()), Some(Group::Clock));
        assert_eq!(Group::of(ns, &k.sim_camera()), None);
        assert_eq!(Group::of(ns, &k.alive("agent", "1")), None);
        assert_eq!(Group::of(ns, "lab/a/robot/x/cmd"), None);
        assert_eq!(Group::of(ns, "other/robot/1/cmd"), None);
    }
}
