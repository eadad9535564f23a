//! A lab in client/router mode with access control: `socioform-router` enforces
//! the rules `socioform_net::acl` writes, and every process is a client holding
//! its own identity.

use std::path::PathBuf;
use std::process::Child;

use socioform_net::acl::LabAcl;

use crate::{binary, free_port, log, scratch, workspace};

/// The router and the processes started so far; everything is killed on drop.
pub struct AclLab {
    pub acl: LabAcl,
    pub dir: PathBuf,
    pub out: PathBuf,
    pub scenario: PathBuf,
    pub namespace: String,
    pub port: u16,
    pub children: Vec<(String, Child)>,
}

impl AclLab {
    /// Writes the access control for `scenario` and starts the router.
    pub fn start_router(name: &str, tag: &str) -> AclLab {
        let s = crate::scenario(name);
        let scenario = workspace()
            .join("deploy/scenarios")
            .join(format!("{name}.toml"));
        let out = scratch(tag);
        let dir = out.join("acl");
        let namespace = format!("test-{tag}-{}", std::process::id());
        let ids: Vec<u32> = s.robots.iter().map(|r| r.id).collect();
        let acl = LabAcl::new(&namespace, &ids, true).unwrap_or_else(|e| panic!("acl: {e:#}"));
        acl.write(&namespace, &dir)
            .unwrap_or_else(|e| panic!("write acl: {e:#}"));
        let port = free_port();
        let router = std::process::Command::new(binary("socioform-router"))
            .arg("--config")
            .arg(dir.join("router.json5"))
            .args([
                "--listen",
                &format!("tcp/127.0.0.1:{port}"),
                "--namespace",
                &namespace,
            ])
            .stdout(log(&out, "router"))
            .stderr(log(&out, "router.err"))
            .spawn()
            .unwrap_or_else(|e| panic!("start socioform-router: {e}"));
        AclLab {
            acl,
            dir,
            out,
            scenario,
            namespace,
            port,
            children: vec![("router".into(), router)],
        }
    }

    /// The Zenoh flags of a client holding `user`'s identity.
    pub fn client_args(&self, user: &str) -> Vec<String> {
        vec![
            "--config".into(),
            self.dir
                .join("clients")
                .join(format!("{user}.json5"))
                .display()
                .to_string(),
            "--connect".into(),
            format!("tcp/127.0.0.1:{}", self.port),
            "--namespace".into(),
            self.namespace.clone(),
        ]
    }

    /// Starts `program` as `user` with `extra` arguments before the Zenoh flags.
    pub fn spawn(&mut self, name: &str, program: &str, user: &str, extra: &[&str]) {
        let child = std::process::Command::new(binary(program))
            .arg("--scenario")
            .arg(&self.scenario)
            .args(extra)
            .args(self.client_args(user))
            .stdout(log(&self.out, name))
            .stderr(log(&self.out, &format!("{name}.err")))
            .spawn()
            .unwrap_or_else(|e| panic!("start {program}: {e}"));
        self.children.push((name.to_string(), child));
    }

    /// Starts sim-world (its outputs in `out`) with extra flags.
    pub fn spawn_sim(&mut self, extra: &[&str]) {
        let out = self.out.display().to_string();
        let mut args = vec!["run", "--live", "--no-plot", "--out", out.as_str()];
        args.extend_from_slice(extra);
        let child = std::process::Command::new(binary("sim-world"))
            .args(&args[..2])
            .arg("--scenario")
            .arg(&self.scenario)
            .args(&args[2..])
            .args(self.client_args("sim-world"))
            .stdout(log(&self.out, "sim-world"))
            .stderr(log(&self.out, "sim-world.err"))
            .spawn()
            .unwrap_or_else(|e| panic!("start sim-world: {e}"));
        self.children.push(("sim-world".into(), child));
    }

    /// A client session of the test holding `user`'s identity, or none (`None`):
    /// `Err` if Zenoh refuses to open it.
    pub async fn session(&self, user: Option<&str>) -> Result<zenoh::Session, String> {
        let mut settings = vec![(
            "connect/endpoints",
            format!("[\"tcp/127.0.0.1:{}\"]", self.port),
        )];
        if let Some(user) = user {
            let i = self
                .acl
                .identity(user)
                .unwrap_or_else(|| panic!("no identity {user}"));
            settings.push(("transport/auth/usrpwd/user", format!("{:?}", i.user)));
            settings.push((
                "transport/auth/usrpwd/password",
                format!("{:?}", i.password),
            ));
        }
        let c = crate::zenoh_config("client", &settings);
        zenoh::open(c).await.map_err(|e| e.to_string())
    }

    /// The child named `name`.
    pub fn child(&mut self, name: &str) -> &mut Child {
        &mut self
            .children
            .iter_mut()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no {name}"))
            .1
    }
}

impl Drop for AclLab {
    fn drop(&mut self) {
        for (_, c) in self.children.iter_mut().rev() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
