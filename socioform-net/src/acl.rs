//! Access control for a lab in client/router mode: one Zenoh user per process
//! (user/password authentication, `transport/auth/usrpwd`), and a router
//! configuration whose `access_control` lets each identity put only on its own
//! keys:
//!
//! | identity | may put on |
//! |---|---|
//! | `agent-<i>` | `<ns>/robot/<i>/**`, its token `<ns>/alive/agent/<i>` |
//! | `virtual-center` | `<ns>/vc/**` |
//! | `vlm-server` | `<ns>/vlm/**` |
//! | `sim-world` | `<ns>/sim/**`, and `<ns>/vlm/**` only when it is the localization (truth) |
//! | `observer` | nothing (tools: read only) |
//!
//! Every identity may subscribe to and receive all of `<ns>/**`, and the beats of
//! `<ns>/@link/*` (a verbatim chunk, which `**` does not match), which only the
//! router puts: no client may put a beat nor declare the watch's token, so no
//! client can make another cut its link (`crate::link_watch`; a client judges its
//! link to the router only). Everything else is
//! denied (`default_permission: deny`), so a session without credentials can do
//! nothing. The router enforces it on ingress: a put of another identity never
//! leaves the router, so sim-world hears robot i's commands only from agent i.
//! The router is the only place that enforces: the processes must be clients of
//! it (no peer links around it), which their configurations say.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde_json::{json, Value};

/// One identity of the lab: its user name, password, and what it may put.
#[derive(Debug, Clone)]
pub struct Identity {
    pub user: String,
    pub password: String,
    /// Key expressions it may put on.
    pub puts: Vec<String>,
    /// Liveliness token keys it may declare.
    pub tokens: Vec<String>,
}

/// A lab's access control: the identities and the router's configuration.
#[derive(Debug, Clone)]
pub struct LabAcl {
    pub identities: Vec<Identity>,
}

/// A password of 24 hexadecimal digits from the system's random source.
pub fn random_password() -> anyhow::Result<String> {
    use std::io::Read;
    let mut b = [0u8; 12];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut b))
        .context("read /dev/urandom")?;
    Ok(b.iter().fold(String::new(), |mut s, x| {
        let _ = write!(s, "{x:02x}");
        s
    }))
}

impl LabAcl {
    /// The identities of a lab under namespace `ns` with these robot ids; with
    /// `sim_localizes`, sim-world publishes the poses (localization = truth).
    pub fn new(ns: &str, robots: &[u32], sim_localizes: bool) -> anyhow::Result<LabAcl> {
        let mut identities = Vec::new();
        let mut add =
            |user: String, puts: Vec<String>, tokens: Vec<String>| -> anyhow::Result<()> {
                identities.push(Identity {
                    user,
                    password: random_password()?,
                    puts,
                    tokens,
                });
                Ok(())
            };
        for &id in robots {
            add(
                format!("agent-{id}"),
                vec![format!("{ns}/robot/{id}/**")],
                vec![format!("{ns}/alive/agent/{id}")],
            )?;
        }
        add(
            "virtual-center".into(),
            vec![format!("{ns}/vc/**")],
            vec![format!("{ns}/alive/virtual-center/**")],
        )?;
        add(
            "vlm-server".into(),
            vec![format!("{ns}/vlm/**")],
            vec![format!("{ns}/alive/vlm-server/**")],
        )?;
        let mut sim = vec![format!("{ns}/sim/**")];
        if sim_localizes {
            sim.push(format!("{ns}/vlm/**"));
        }
        add(
            "sim-world".into(),
            sim,
            vec![format!("{ns}/alive/sim-world/**")],
        )?;
        add("observer".into(), vec![], vec![])?;
        Ok(LabAcl { identities })
    }

    pub fn identity(&self, user: &str) -> Option<&Identity> {
        self.identities.iter().find(|i| i.user == user)
    }

    /// The user/password dictionary of the router: `user:password` per line.
    pub fn dictionary(&self) -> String {
        self.identities
            .iter()
            .map(|i| format!("{}:{}\n", i.user, i.password))
            .collect()
    }

    /// The router's `access_control` section.
    pub fn access_control(&self, ns: &str) -> Value {
        let users: Vec<&str> = self.identities.iter().map(|i| i.user.as_str()).collect();
        let mut rules = vec![
            json!({
                "id": "read",
                "permission": "allow",
                "flows": ["ingress", "egress"],
                "messages": ["declare_subscriber", "declare_liveliness_subscriber",
                             "liveliness_query", "query", "reply"],
                "key_exprs": [format!("{ns}/**"), format!("{ns}/@link/*")],
            }),
            json!({
                "id": "deliver",
                "permission": "allow",
                "flows": ["egress"],
                "messages": ["put", "delete", "liveliness_token"],
                "key_exprs": [format!("{ns}/**"), format!("{ns}/@link/*")],
            }),
        ];
        let mut subjects = vec![json!({ "id": "everyone", "usernames": users })];
        let mut policies = vec![json!({ "rules": ["read", "deliver"], "subjects": ["everyone"] })];
        for i in &self.identities {
            let mut own = Vec::new();
            if !i.puts.is_empty() {
                rules.push(json!({
                    "id": format!("put-{}", i.user),
                    "permission": "allow",
                    "flows": ["ingress"],
                    "messages": ["put", "delete"],
                    "key_exprs": i.puts,
                }));
                own.push(format!("put-{}", i.user));
            }
            if !i.tokens.is_empty() {
                rules.push(json!({
                    "id": format!("token-{}", i.user),
                    "permission": "allow",
                    "flows": ["ingress"],
                    "messages": ["liveliness_token"],
                    "key_exprs": i.tokens,
                }));
                own.push(format!("token-{}", i.user));
            }
            if !own.is_empty() {
                subjects.push(json!({ "id": i.user, "usernames": [i.user] }));
                policies.push(json!({ "rules": own, "subjects": [i.user] }));
            }
        }
        json!({
            "enabled": true,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        })
    }

    /// The router's whole configuration (JSON, which JSON5 reads), with the
    /// dictionary at `dictionary`.
    pub fn router_config(&self, ns: &str, dictionary: &Path) -> Value {
        json!({
            "mode": "router",
            "scouting": { "multicast": { "enabled": false } },
            "transport": {
                "link": { "tx": { "lease": crate::args::LEASE_MS, "keep_alive": 4 } },
                "unicast": { "open_timeout": crate::args::OPEN_TIMEOUT_MS },
                "auth": { "usrpwd": { "dictionary_file": dictionary.display().to_string() } },
            },
            "access_control": self.access_control(ns),
        })
    }

    /// A client's configuration for one identity: client mode, the lease and the
    /// open timeout, its user and password.
    pub fn client_config(&self, user: &str) -> Option<Value> {
        let i = self.identity(user)?;
        Some(json!({
            "mode": "client",
            "scouting": { "multicast": { "enabled": false } },
            "transport": {
                "link": { "tx": { "lease": crate::args::LEASE_MS, "keep_alive": 4 } },
                "unicast": { "open_timeout": crate::args::OPEN_TIMEOUT_MS },
                "auth": { "usrpwd": { "user": i.user, "password": i.password } },
            },
        }))
    }

    /// Writes `router.json5`, `users.txt` and `clients/<user>.json5` under `dir`.
    pub fn write(&self, ns: &str, dir: &Path) -> anyhow::Result<()> {
        let clients = dir.join("clients");
        std::fs::create_dir_all(&clients)
            .with_context(|| format!("create {}", clients.display()))?;
        for (path, text) in self.files(ns, dir)? {
            write_private(&path, &text)?;
        }
        Ok(())
    }

    /// The files [`LabAcl::write`] writes into `dir`, each path with its text.
    fn files(&self, ns: &str, dir: &Path) -> anyhow::Result<Vec<(PathBuf, String)>> {
        let dict = dir.join("users.txt");
        // As given: a relative `dir` gives a path relative to where the router runs.
        let router = serde_json::to_string_pretty(&self.router_config(ns, &dict))? + "\n";
        let mut files = vec![
            (dict, self.dictionary()),
            (dir.join("router.json5"), router),
        ];
        for i in &self.identities {
            if let Some(c) = self.client_config(&i.user) {
                let text = serde_json::to_string_pretty(&c)? + "\n";
                files.push((dir.join("clients").join(format!("{}.json5", i.user)), text));
            }
        }
        Ok(files)
    }
}

/// Writes a file only its owner can read (it holds passwords).
fn write_private(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| format!("write {}", path.display()))?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600))
            .with_context(|| format!("chmod {}", path.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_identity_may_put_only_on_its_own_keys() {
        let acl = LabAcl::new("lab", &[1, 2], false).expect("acl");
        assert_eq!(
            acl.identity("agent-1").map(|i| i.puts.clone()),
            Some(vec!["lab/robot/1/**".to_string()])
        );
        assert!(acl.identity("observer").is_some_and(|i| i.puts.is_empty()));
        let sim = acl.identity("sim-world").expect("sim-world");
        assert_eq!(sim.puts, vec!["lab/sim/**".to_string()]);
        let truth = LabAcl::new("lab", &[1], true).expect("acl");
        assert!(truth
            .identity("sim-world")
            .is_some_and(|i| i.puts.contains(&"lab/vlm/**".to_string())));
        let ac = acl.access_control("lab");
        assert_eq!(ac["default_permission"], "deny");
        // The config is one Zenoh accepts.
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &ac.to_string())
            .expect("zenoh takes the access_control section");
        let a = acl.identity("agent-1").expect("agent-1");
        assert_ne!(
            a.password,
            acl.identity("agent-2").expect("agent-2").password
        );
        assert!(acl
            .dictionary()
            .contains(&format!("agent-1:{}\n", a.password)));
    }

    /// `deploy/acl/paper-fig10/` is what `socioform-acl` writes today for the paper
    /// scenario (with the example's passwords): a rule changed here without
    /// regenerating it would leave the example a lab that does not work.
    #[test]
    fn the_shipped_example_is_what_socioform_acl_writes_today() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let read = |p: &Path| {
            std::fs::read_to_string(root.join(p))
                .unwrap_or_else(|e| panic!("read {}: {e}", p.display()))
        };
        let dir = Path::new("deploy/acl/paper-fig10");
        let scenario = Path::new("deploy/scenarios/paper-fig10.toml");
        let s = socioform_core::scenario::Scenario::from_toml_str(
            &read(scenario),
            &scenario.display().to_string(),
        )
        .expect("the paper scenario");
        let ids: Vec<u32> = s.robots.iter().map(|r| r.id).collect();
        let mut acl = LabAcl::new("socioform", &ids, true).expect("acl");
        let dictionary = read(&dir.join("users.txt"));
        let passwords: std::collections::HashMap<&str, &str> = dictionary
            .lines()
            .filter_map(|l| l.split_once(':'))
            .collect();
        for i in &mut acl.identities {
            i.password = passwords
                .get(i.user.as_str())
                .unwrap_or_else(|| panic!("{} is not in the example's users.txt", i.user))
                .to_string();
        }
        let regenerate = "regenerate it: socioform-acl --scenario \
                          deploy/scenarios/paper-fig10.toml --out deploy/acl/paper-fig10";
        let files = acl.files("socioform", dir).expect("files");
        for (path, text) in &files {
            assert_eq!(&read(path), text, "{}; {regenerate}", path.display());
        }
        // And no other client.
        let mut clients: Vec<PathBuf> = std::fs::read_dir(root.join(dir).join("clients"))
            .expect("clients/")
            .map(|e| dir.join("clients").join(e.expect("entry").file_name()))
            .collect();
        clients.sort();
        let mut wanted: Vec<PathBuf> = files
            .into_iter()
            .map(|(p, _)| p)
            .filter(|p| p.starts_with(dir.join("clients")))
            .collect();
        wanted.sort();
        assert_eq!(clients, wanted, "clients/; {regenerate}");
    }
}
