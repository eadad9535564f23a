//! Which programs `lab up` starts, in which order, with which flags.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use crate::cli::{Localization, UpArgs};
use crate::supervisor::ProcSpec;
use lab::port::mesh_endpoints;

pub const SIM_WORLD: &str = "sim-world";
pub const VIRTUAL_CENTER: &str = "virtual-center";
pub const AGENT: &str = "agent";
pub const VLM_SERVER: &str = "vlm-server";

/// The programs a run needs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Binaries {
    pub sim_world: PathBuf,
    pub virtual_center: PathBuf,
    pub agent: PathBuf,
    /// Only with `--localization vision`.
    pub vlm_server: Option<PathBuf>,
}

/// The directory `lab` itself is in, where cargo puts the other binaries too.
pub fn default_bin_dir() -> Result<PathBuf, String> {
    let exe = std::env::current_exe().map_err(|e| format!("cannot find lab's own path: {e}"))?;
    exe.parent()
        .map(Path::to_path_buf)
        .ok_or_else(|| format!("{} has no directory", exe.display()))
}

/// Finds the binaries in `dir`; an error lists every one that is missing.
pub fn find_binaries(dir: &Path, localization: Localization) -> Result<Binaries, String> {
    let path = |name: &str| dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    let mut wanted = vec![SIM_WORLD, VIRTUAL_CENTER, AGENT];
    if localization == Localization::Vision {
        wanted.push(VLM_SERVER);
    }
    let missing: Vec<String> = wanted
        .iter()
        .map(|n| path(n))
        .filter(|p| !p.is_file())
        .map(|p| p.display().to_string())
        .collect();
    if !missing.is_empty() {
        return Err(format!(
            "missing {}: {}; build them with `cargo build --workspace` (or \
             `cargo build --workspace --release` for target/release), or point --bin-dir at them",
            if missing.len() == 1 {
                "binary"
            } else {
                "binaries"
            },
            missing.join(", ")
        ));
    }
    Ok(Binaries {
        sim_world: path(SIM_WORLD),
        virtual_center: path(VIRTUAL_CENTER),
        agent: path(AGENT),
        vlm_server: (localization == Localization::Vision).then(|| path(VLM_SERVER)),
    })
}

/// A number as a flag value: `1` rather than `1.0` is fine for every parser.
fn num(x: f64) -> String {
    x.to_string()
}

/// How many processes a run of `robots` robots starts (the ports it needs), with
/// `per_agent` robots in each agent process.
pub fn process_count(localization: Localization, robots: usize, per_agent: u32) -> usize {
    2 + usize::from(localization == Localization::Vision)
        + robots.div_ceil(per_agent.max(1) as usize)
}

/// Agent processes per core that one `lab up` mesh of peers is known to carry
/// (every process links to every other). Measured with `hall-100.toml`
/// (`--localization truth --time-scale 4`, release builds of `a9634cc`): on 2 cores
/// 20, 25 and 34 agent processes (`--robots-per-agent` 5, 4, 3) kept the requested
/// 4×, 264 s simulated in 73 s, 100/100 goals, 0 overlaps, the run with 20 using
/// about half of the two cores; 50 (`2`) ran at 2.8×, the cores saturated; 100
/// never got going (sim-world started without 48 of them ready after its 60 s
/// wait, then ran at 0.08–0.09×). On 1 core (`taskset -c 0`), 12 (`9`) kept 4× using under two thirds
/// of it. 12 per core leaves room for vision and a busier machine.
pub const AGENTS_PER_CORE: usize = 12;

/// The fewest robots per agent process that keeps `robots` within the agent
/// processes `cores` carry in one mesh ([`AGENTS_PER_CORE`]; no core count known
/// counts as one core): 1 while one process per robot is within it.
pub fn fitting_robots_per_agent(robots: usize, cores: usize) -> u32 {
    let limit = AGENTS_PER_CORE * cores.max(1);
    u32::try_from(robots.div_ceil(limit).max(1)).unwrap_or(u32::MAX)
}

/// The robots per agent process of a run: the `--robots-per-agent` asked for, or
/// by default [`fitting_robots_per_agent`].
pub fn robots_per_agent(robots: usize, asked: Option<u32>, cores: usize) -> u32 {
    asked.map_or_else(|| fitting_robots_per_agent(robots, cores), |k| k.max(1))
}

/// A warning when a run would start more agent processes than `cores` carry in one
/// mesh ([`AGENTS_PER_CORE`]), naming the `--robots-per-agent` that brings their
/// count down to that; `None` when the count is within it.
pub fn crowded(robots: usize, per_agent: u32, cores_known: usize) -> Option<String> {
    let agents = robots.div_ceil(per_agent.max(1) as usize);
    if agents <= AGENTS_PER_CORE * cores_known.max(1) {
        return None;
    }
    let k = fitting_robots_per_agent(robots, cores_known) as usize;
    Some(format!(
        "{agents} agent processes on {}: a mesh of peers this large may \
         never get going here (each process links to every other); \
         --robots-per-agent {k} starts {} instead",
        cores(cores_known),
        robots.div_ceil(k)
    ))
}

/// `1 core`, `2 cores`.
pub fn cores(n: usize) -> String {
    if n == 1 {
        "1 core".to_string()
    } else {
        format!("{n} cores")
    }
}

/// Ids as `agent --ids` takes them, runs of consecutive ids as ranges: `1-4,7,9-10`.
fn id_list(ids: &[u32]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < ids.len() {
        let mut j = i;
        while j + 1 < ids.len() && ids[j + 1] == ids[j].wrapping_add(1) {
            j += 1;
        }
        parts.push(if j > i {
            format!("{}-{}", ids[i], ids[j])
        } else {
            ids[i].to_string()
        });
        i = j + 1;
    }
    parts.join(",")
}

/// The processes of a run, sim-world first (it is the main one: the run ends
/// with it) and vlm-server, with vision, last; the `i`-th listening on
/// `ports[i]` ([`mesh_endpoints`]; `ports` has [`process_count`] entries).
/// `per_agent` robots are hosted by each agent process ([`robots_per_agent`]).
pub fn processes(
    up: &UpArgs,
    bins: &Binaries,
    robot_ids: &[u32],
    per_agent: u32,
    ports: &[u16],
) -> Vec<ProcSpec> {
    let scenario = up.scenario.as_os_str();
    // What every process's Zenoh session shares: no multicast scouting, the
    // lab's namespace, and the user's `--cfg` settings.
    let lab_session = |args: &mut Vec<OsString>| {
        args.extend(
            [
                "--no-multicast-scouting",
                "--namespace",
                up.namespace.as_str(),
            ]
            .map(OsString::from),
        );
        for kv in &up.cfg {
            args.extend(["--cfg".into(), kv.into()]);
        }
    };
    // The `i`-th process started (its index in the specs).
    let zenoh_peer = |args: &mut Vec<OsString>, i: usize| {
        args.extend(mesh_endpoints(ports, i).into_iter().map(OsString::from));
        lab_session(args);
    };

    let mut sim: Vec<OsString> = vec!["run".into(), "--scenario".into(), scenario.into()];
    sim.extend(["--out".into(), up.out.as_os_str().into(), "--live".into()]);
    sim.extend(["--time-scale".into(), num(up.time_scale).into()]);
    if let Some(s) = up.pose_noise_m {
        sim.extend(["--pose-noise-m".into(), num(s).into()]);
    }
    if let Some(a) = &up.foxglove {
        sim.extend(["--foxglove".into(), a.into()]);
    }
    sim.extend(["--localization".into(), up.localization.as_str().into()]);
    if up.allow_unseen {
        sim.push("--allow-unseen".into());
    }
    if let Some(s) = up.wait_for_lab {
        sim.extend(["--wait-for-lab".into(), num(s).into()]);
    }
    if let Some(s) = up.answer_wait {
        sim.extend(["--answer-wait".into(), num(s).into()]);
    }
    zenoh_peer(&mut sim, 0);
    let mut specs = vec![ProcSpec::new(SIM_WORLD, &bins.sim_world, sim)];

    let mut vc: Vec<OsString> = vec!["--scenario".into(), scenario.into()];
    zenoh_peer(&mut vc, specs.len());
    specs.push(ProcSpec::new(VIRTUAL_CENTER, &bins.virtual_center, vc));

    // One process per robot (`agent-3`), or per `per_agent` robots
    // (`agent-1-10`, hosting robots 1 to 10).
    for hosted in robot_ids.chunks(per_agent.max(1) as usize) {
        let mut agent: Vec<OsString> = vec!["--scenario".into(), scenario.into()];
        let name = match hosted {
            [id] => {
                agent.extend(["--id".into(), id.to_string().into()]);
                format!("agent-{id}")
            }
            _ => {
                let ids = id_list(hosted);
                agent.extend(["--ids".into(), ids.clone().into()]);
                format!("agent-{ids}")
            }
        };
        zenoh_peer(&mut agent, specs.len());
        specs.push(ProcSpec::new(&name, &bins.agent, agent));
    }

    // vlm-server last: loading it with OpenCV's libraries takes about 0.3 s
    // before its session opens, and the processes started after one connect to
    // it ([`mesh_endpoints`]), so agents started after it would wait out their
    // session's 0.5 s for a link it was not yet listening for (Zenoh's "Scouting
    // delay elapsed" warning). Started last, it makes every link of its own to
    // processes already listening. No process's start waits on it; the clock
    // starts once every agent has a pose, which with vision needs vlm-server
    // whatever the order.
    if let Some(vlm_server) = &bins.vlm_server {
        let mut vlm: Vec<OsString> = vec![
            "--scenario".into(),
            scenario.into(),
            "--source".into(),
            "zenoh".into(),
        ];
        zenoh_peer(&mut vlm, specs.len());
        specs.push(ProcSpec::new(VLM_SERVER, vlm_server, vlm));
    }
    specs
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::{Cli, Command};
    use clap::Parser;

    fn up(extra: &[&str]) -> UpArgs {
        let mut args = vec!["lab", "up", "--scenario", "s.toml", "--out", "out/x"];
        args.extend_from_slice(extra);
        let Command::Up(up) = Cli::try_parse_from(args).expect("parses").command else {
            panic!("not up")
        };
        up
    }

    fn bins(vision: bool) -> Binaries {
        Binaries {
            sim_world: "/b/sim-world".into(),
            virtual_center: "/b/virtual-center".into(),
            agent: "/b/agent".into(),
            vlm_server: vision.then(|| "/b/vlm-server".into()),
        }
    }

    #[test]
    fn a_mesh_too_large_for_the_cores_is_warned_of_with_a_grouping_that_fits() {
        // 12 agent processes per core.
        assert_eq!(crowded(4, 1, 2), None);
        assert_eq!(crowded(24, 1, 2), None);
        assert_eq!(crowded(100, 5, 2), None);
        assert_eq!(
            crowded(100, 1, 2).as_deref(),
            Some(
                "100 agent processes on 2 cores: a mesh of peers this large may never get \
                 going here (each process links to every other); --robots-per-agent 5 \
                 starts 20 instead"
            )
        );
        // 60 robots, 2 per process: 30 processes; 3 per process, 20, is the fewest
        // robots per process that stays within 24.
        let w = crowded(60, 2, 2).expect("30 agent processes on 2 cores");
        assert!(w.starts_with("30 agent processes on 2 cores"), "{w}");
        assert!(w.ends_with("--robots-per-agent 3 starts 20 instead"), "{w}");
        // No core count known: one core.
        assert!(crowded(13, 1, 0).is_some());
        let w = crowded(13, 1, 1).expect("13 on 1 core");
        assert!(w.starts_with("13 agent processes on 1 core: "), "{w}");
        assert_eq!(crowded(12, 1, 0), None);
    }

    #[test]
    fn by_default_robots_are_grouped_only_beyond_what_the_cores_carry() {
        // One process per robot while that is at most 12 per core.
        assert_eq!(robots_per_agent(4, None, 2), 1);
        assert_eq!(robots_per_agent(24, None, 2), 1);
        assert_eq!(robots_per_agent(12, None, 0), 1);
        // Beyond, the fewest robots per process within it, and then no warning.
        assert_eq!(robots_per_agent(25, None, 2), 2);
        assert_eq!(robots_per_agent(100, None, 2), 5);
        assert_eq!(robots_per_agent(100, None, 8), 2);
        assert_eq!(robots_per_agent(13, None, 0), 2);
        for (robots, cores) in [(25, 2), (100, 2), (100, 8), (60, 2), (1000, 1), (13, 0)] {
            let k = robots_per_agent(robots, None, cores);
            assert_eq!(
                crowded(robots, k, cores),
                None,
                "{robots} robots, {cores} cores"
            );
            if k > 1 {
                assert!(
                    crowded(robots, k - 1, cores).is_some(),
                    "{robots} robots, {cores} cores: {k} is not the fewest"
                );
            }
        }
        // What is asked is what is started, crowded or not.
        assert_eq!(robots_per_agent(100, Some(1), 2), 1);
        assert_eq!(robots_per_agent(4, Some(2), 2), 2);
        assert_eq!(up(&[]).robots_per_agent, None);
        assert_eq!(up(&["--robots-per-agent", "1"]).robots_per_agent, Some(1));
        assert!(Cli::try_parse_from([
            "lab",
            "up",
            "--scenario",
            "s",
            "--out",
            "o",
            "--robots-per-agent",
            "0"
        ])
        .is_err());
    }

    #[test]
    fn robots_per_agent_groups_the_robots_into_agent_processes_in_order() {
        let up = up(&["--localization", "truth", "--robots-per-agent", "3"]);
        let ids = [1, 2, 3, 5, 7, 8, 9];
        assert_eq!(process_count(Localization::Truth, ids.len(), 3), 5);
        let ports: Vec<u16> = (7447..7452).collect();
        let specs = processes(&up, &bins(false), &ids, 3, &ports);
        let names: Vec<&str> = specs.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "sim-world",
                "virtual-center",
                "agent-1-3",
                "agent-5,7-8",
                "agent-9"
            ]
        );
        assert!(args(&specs[2]).starts_with("--scenario s.toml --ids 1-3 --connect"));
        assert!(args(&specs[3]).starts_with("--scenario s.toml --ids 5,7-8 --connect"));
        assert!(args(&specs[4]).starts_with("--scenario s.toml --id 9 --connect"));
        // The last agent process listens on the last port and connects to the others.
        assert!(
            args(&specs[4]).contains("--connect tcp/127.0.0.1:7450 --listen tcp/127.0.0.1:7451"),
            "{}",
            args(&specs[4])
        );
        assert_eq!(process_count(Localization::Vision, 100, 100), 4);
        assert_eq!(process_count(Localization::Truth, 4, 1), 6);
        assert_eq!(id_list(&[4, 5, 6, 10, 12, 13]), "4-6,10,12-13");
    }

    #[test]
    fn foxglove_is_passed_to_sim_world() {
        let specs = processes(
            &up(&["--foxglove", "0.0.0.0:9000", "--localization", "truth"]),
            &bins(false),
            &[1],
            1,
            &[7447, 7448, 7449],
        );
        assert!(
            args(&specs[0]).contains("--foxglove 0.0.0.0:9000"),
            "{}",
            args(&specs[0])
        );
        let specs = processes(
            &up(&["--foxglove", "--localization", "truth"]),
            &bins(false),
            &[1],
            1,
            &[7447, 7448, 7449],
        );
        assert!(args(&specs[0]).contains("--foxglove 127.0.0.1:8765"));
        let specs = processes(
            &up(&["--localization", "truth"]),
            &bins(false),
            &[1],
            1,
            &[7447, 7448, 7449],
        );
        assert!(!args(&specs[0]).contains("--foxglove"));
    }

    #[test]
    fn wait_for_lab_is_passed_to_sim_world_when_given() {
        // The value that follows the flag in sim-world's arguments, if it is there.
        let passed = |extra: &[&str]| passed_to_sim_world(extra, "--wait-for-lab");
        assert_eq!(passed(&["--wait-for-lab", "5"]).as_deref(), Some("5"));
        assert_eq!(passed(&["--wait-for-lab", "0.5"]).as_deref(), Some("0.5"));
        assert_eq!(passed(&["--wait-for-lab=-0"]).as_deref(), Some("0"));
        assert_eq!(passed(&[]), None);
    }

    #[test]
    fn answer_wait_is_passed_to_sim_world_when_given() {
        let passed = |extra: &[&str]| passed_to_sim_world(extra, "--answer-wait");
        assert_eq!(passed(&["--answer-wait", "0"]).as_deref(), Some("0"));
        assert_eq!(passed(&["--answer-wait", "0.25"]).as_deref(), Some("0.25"));
        assert_eq!(passed(&[]), None);
    }

    /// The value that follows `flag` in the sim-world arguments lab gives for
    /// `extra`, if it is there.
    fn passed_to_sim_world(extra: &[&str], flag: &str) -> Option<String> {
        let mut a = vec!["--localization", "truth"];
        a.extend_from_slice(extra);
        let spec = &processes(&up(&a), &bins(false), &[1], 1, &[7447, 7448, 7449])[0];
        let v: Vec<String> = spec
            .args
            .iter()
            .map(|a| a.to_string_lossy().into_owned())
            .collect();
        v.iter().position(|a| a == flag).map(|i| v[i + 1].clone())
    }

    fn args(spec: &ProcSpec) -> String {
        spec.args
            .iter()
            .map(|a| a.to_string_lossy().into_owned())
            .collect::<Vec<_>>()
            .join(" ")
    }

    #[test]
    fn truth_runs_sim_world_the_center_and_one_agent_per_robot() {
        let specs = processes(
            &up(&["--localization", "truth"]),
            &bins(false),
            &[1, 2, 7],
            1,
            &[7447, 7450, 7451, 7452, 7453],
        );
        let names: Vec<&str> = specs.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "sim-world",
                "virtual-center",
                "agent-1",
                "agent-2",
                "agent-7"
            ]
        );
        assert_eq!(specs[0].program, PathBuf::from("/b/sim-world"));
        assert_eq!(
            args(&specs[0]),
            "run --scenario s.toml --out out/x --live --time-scale 1 --localization truth \
             --listen tcp/127.0.0.1:7447 --cfg scouting/gossip/autoconnect:[] \
             --cfg connect/retry:{period_init_ms:50,period_max_ms:4000,period_increase_factor:2} \
             --no-multicast-scouting --namespace socioform"
        );
        assert_eq!(
            args(&specs[1]),
            "--scenario s.toml --connect tcp/127.0.0.1:7447 --listen tcp/127.0.0.1:7450 \
             --cfg scouting/gossip/autoconnect:[] \
             --cfg connect/retry:{period_init_ms:50,period_max_ms:4000,period_increase_factor:2} \
             --no-multicast-scouting --namespace socioform"
        );
        assert_eq!(specs[4].program, PathBuf::from("/b/agent"));
        assert_eq!(
            args(&specs[4]),
            "--scenario s.toml --id 7 --connect tcp/127.0.0.1:7447 --connect tcp/127.0.0.1:7450 \
             --connect tcp/127.0.0.1:7451 --connect tcp/127.0.0.1:7452 --listen tcp/127.0.0.1:7453 \
             --cfg scouting/gossip/autoconnect:[] \
             --cfg connect/retry:{period_init_ms:50,period_max_ms:4000,period_increase_factor:2} \
             --no-multicast-scouting --namespace socioform"
        );
    }

    #[test]
    fn vision_adds_the_vlm_server_and_options_reach_sim_world() {
        let up = up(&[
            "--localization",
            "vision",
            "--time-scale",
            "2.5",
            "--pose-noise-m",
            "0.01",
            "--namespace",
            "lab/a",
            "--cfg",
            "transport/link/tx/lease:2000",
        ]);
        let specs = processes(&up, &bins(true), &[1], 1, &[9000, 9001, 9002, 9003]);
        let names: Vec<&str> = specs.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            ["sim-world", "virtual-center", "agent-1", "vlm-server"]
        );
        assert_eq!(
            args(&specs[0]),
            "run --scenario s.toml --out out/x --live --time-scale 2.5 --pose-noise-m 0.01 \
             --localization vision --listen tcp/127.0.0.1:9000 \
             --cfg scouting/gossip/autoconnect:[] \
             --cfg connect/retry:{period_init_ms:50,period_max_ms:4000,period_increase_factor:2} \
             --no-multicast-scouting \
             --namespace lab/a --cfg transport/link/tx/lease:2000"
        );
        assert_eq!(
            args(&specs[2]),
            "--scenario s.toml --id 1 --connect tcp/127.0.0.1:9000 \
             --connect tcp/127.0.0.1:9001 --listen tcp/127.0.0.1:9002 \
             --cfg scouting/gossip/autoconnect:[] \
             --cfg connect/retry:{period_init_ms:50,period_max_ms:4000,period_increase_factor:2} \
             --no-multicast-scouting --namespace lab/a --cfg transport/link/tx/lease:2000"
        );
        // vlm-server, started last, connects to every other process.
        assert_eq!(
            args(&specs[3]),
            "--scenario s.toml --source zenoh --connect tcp/127.0.0.1:9000 \
             --connect tcp/127.0.0.1:9001 --connect tcp/127.0.0.1:9002 \
             --listen tcp/127.0.0.1:9003 \
             --cfg scouting/gossip/autoconnect:[] \
             --cfg connect/retry:{period_init_ms:50,period_max_ms:4000,period_increase_factor:2} \
             --no-multicast-scouting \
             --namespace lab/a --cfg transport/link/tx/lease:2000"
        );
    }

    #[test]
    fn missing_binaries_are_named_with_the_fix() {
        let dir = std::env::temp_dir().join(format!("lab-plan-empty-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let err = find_binaries(&dir, Localization::Vision).expect_err("nothing there");
        for name in ["sim-world", "virtual-center", "agent", "vlm-server"] {
            assert!(err.contains(&dir.join(name).display().to_string()), "{err}");
        }
        assert!(err.contains("cargo build --workspace"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
