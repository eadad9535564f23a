//! Key expressions (SPEC §4), all under a namespace (default `socioform`).

/// The default namespace.
pub const DEFAULT_NAMESPACE: &str = "socioform";

/// True if `s` can stand as one chunk of a key expression: non-empty, and none of
/// `/ * $ ? # @` or white space.
pub fn is_chunk(s: &str) -> bool {
    !s.is_empty()
        && s.chars().all(|c| {
            c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.' | '+' | '~' | '=' | ',')
        })
}

/// The keys of one lab.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    ns: String,
}

impl Keys {
    /// Keys under `namespace`, which may have several chunks (`lab/a`).
    pub fn new(namespace: &str) -> Result<Keys, String> {
        if namespace.split('/').all(is_chunk) {
            Ok(Keys {
                ns: namespace.to_string(),
            })
        } else {
            Err(format!(
                "namespace \"{namespace}\" is not a key expression: use letters, digits, - _ . and / between parts"
            ))
        }
    }

    pub fn namespace(&self) -> &str {
        &self.ns
    }

    pub fn robot_pose(&self, id: u32) -> String {
        format!("{}/vlm/robot/{id}/pose", self.ns)
    }
    pub fn robot_pose_all(&self) -> String {
        format!("{}/vlm/robot/*/pose", self.ns)
    }
    pub fn obstacle_pose(&self, id: u32) -> String {
        format!("{}/vlm/obstacle/{id}/pose", self.ns)
    }
    pub fn obstacle_pose_all(&self) -> String {
        format!("{}/vlm/obstacle/*/pose", self.ns)
    }
    /// Every pose of one localization instant ([`crate::PoseBatch`]).
    pub fn pose_batch(&self) -> String {
        format!("{}/vlm/poses", self.ns)
    }
    pub fn vc_state(&self, group: &str) -> String {
        format!("{}/vc/{group}/state", self.ns)
    }
    pub fn vc_state_all(&self) -> String {
        format!("{}/vc/*/state", self.ns)
    }
    pub fn vc_ref(&self, group: &str, id: u32) -> String {
        format!("{}/vc/{group}/ref/{id}", self.ns)
    }
    pub fn vc_ref_all(&self) -> String {
        format!("{}/vc/*/ref/*", self.ns)
    }
    pub fn robot_state(&self, id: u32) -> String {
        format!("{}/robot/{id}/state", self.ns)
    }
    pub fn robot_state_all(&self) -> String {
        format!("{}/robot/*/state", self.ns)
    }
    pub fn robot_cmd(&self, id: u32) -> String {
        format!("{}/robot/{id}/cmd", self.ns)
    }
    pub fn robot_cmd_all(&self) -> String {
        format!("{}/robot/*/cmd", self.ns)
    }
    /// The commands of an agent process hosting several robots, `host` its lowest
    /// id ([`crate::CmdBatch`]).
    pub fn cmd_batch(&self, host: u32) -> String {
        format!("{}/agent/{host}/cmds", self.ns)
    }
    pub fn cmd_batch_all(&self) -> String {
        format!("{}/agent/*/cmds", self.ns)
    }
    pub fn sim_truth(&self, id: u32) -> String {
        format!("{}/sim/robot/{id}/truth", self.ns)
    }
    pub fn sim_truth_all(&self) -> String {
        format!("{}/sim/robot/*/truth", self.ns)
    }
    pub fn sim_camera(&self) -> String {
        format!("{}/sim/camera", self.ns)
    }
    pub fn sim_clock(&self) -> String {
        format!("{}/sim/clock", self.ns)
    }
    /// The communication graph, changed at run time ([`crate::Adjacency`]).
    pub fn config_adjacency(&self) -> String {
        format!("{}/config/adjacency", self.ns)
    }
    pub fn alive(&self, role: &str, id: &str) -> String {
        format!("{}/alive/{role}/{id}", self.ns)
    }
    pub fn alive_all(&self) -> String {
        format!("{}/alive/**", self.ns)
    }
    /// The beat every session of the lab puts under its own Zenoh id, by which a
    /// process linked to it knows the session still sends to it (socioform-net's
    /// link watch). `@link` is a verbatim chunk: no wildcard matches it, so a
    /// subscriber to `<ns>/**` (a recorder, a tool) never hears the beats.
    pub fn link(&self, zid: &str) -> String {
        format!("{}/@link/{zid}", self.ns)
    }
    pub fn link_all(&self) -> String {
        format!("{}/@link/*", self.ns)
    }

    /// The id in a key of the form `<ns>/<a>/<b>/<id>/...` at chunk `index` after
    /// the namespace (e.g. 2 for `robot/<id>/state`... counted from 0 after `<ns>/`).
    pub fn id_at(&self, key: &str, index: usize) -> Option<u32> {
        self.chunk_at(key, index)?.parse().ok()
    }

    /// The chunk at `index` after the namespace.
    pub fn chunk_at<'a>(&self, key: &'a str, index: usize) -> Option<&'a str> {
        key.strip_prefix(self.ns.as_str())?
            .strip_prefix('/')?
            .split('/')
            .nth(index)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_spec_section_4() {
        let k = Keys::new("socioform").expect("namespace");
        assert_eq!(k.robot_pose(3), "socioform/vlm/robot/3/pose");
        assert_eq!(k.obstacle_pose(1), "socioform/vlm/obstacle/1/pose");
        assert_eq!(k.vc_state("g"), "socioform/vc/g/state");
        assert_eq!(k.vc_ref("g", 2), "socioform/vc/g/ref/2");
        assert_eq!(k.robot_state(2), "socioform/robot/2/state");
        assert_eq!(k.robot_cmd(2), "socioform/robot/2/cmd");
        assert_eq!(k.sim_truth(2), "socioform/sim/robot/2/truth");
        assert_eq!(k.sim_camera(), "socioform/sim/camera");
        assert_eq!(k.alive("agent", "4"), "socioform/alive/agent/4");
        assert_eq!(k.link("1a2b"), "socioform/@link/1a2b");
        assert_eq!(k.config_adjacency(), "socioform/config/adjacency");
        assert_eq!(k.pose_batch(), "socioform/vlm/poses");
        assert_eq!(k.cmd_batch(5), "socioform/agent/5/cmds");
        assert_eq!(k.id_at("socioform/robot/12/cmd", 1), Some(12));
        assert_eq!(k.id_at("socioform/vlm/robot/7/pose", 2), Some(7));
        assert_eq!(k.id_at("other/robot/12/cmd", 1), None);
    }

    #[test]
    fn bad_namespaces_are_refused() {
        assert!(Keys::new("a/b").is_ok());
        assert!(Keys::new("a/*").is_err());
        assert!(Keys::new("").is_err());
        assert!(Keys::new("a b").is_err());
    }
}
