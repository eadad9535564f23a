//! Signals to the lab's processes, and checks of the output directory a stopped
//! run leaves.

use std::path::Path;

/// Sends the signal `name` ("INT", "TERM", "KILL", "STOP", "CONT") to process `pid`.
pub fn signal(pid: u32, name: &str) {
    let status = std::process::Command::new("kill")
        .arg(format!("-{name}"))
        .arg(pid.to_string())
        .status()
        .unwrap_or_else(|e| panic!("run kill: {e}"));
    assert!(status.success(), "kill -{name} {pid}: {status}");
}

/// Waits for `child` (named `name` in the message) to exit, at most `limit`;
/// its exit status.
pub fn wait_exit(
    child: &mut std::process::Child,
    name: &str,
    limit: std::time::Duration,
) -> std::process::ExitStatus {
    let start = std::time::Instant::now();
    loop {
        if let Some(s) = child.try_wait().expect("try_wait") {
            return s;
        }
        assert!(
            start.elapsed() < limit,
            "{name} did not exit within {limit:?}"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// The rows of a trajectories.csv: (t, id, x, y, θ). Panics on any line that is not
/// a whole row (a torn write), naming it.
pub fn whole_rows(path: &Path) -> Vec<(f64, u32, f64, f64, f64)> {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    assert!(
        text.is_empty() || text.ends_with('\n'),
        "{} ends in the middle of a line: {:?}",
        path.display(),
        text.lines().last()
    );
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("t,id,x,y,theta"),
        "header of {}",
        path.display()
    );
    lines
        .enumerate()
        .map(|(n, line)| {
            let f: Vec<&str> = line.split(',').collect();
            let row = (|| {
                if f.len() != 5 {
                    return None;
                }
                Some((
                    f[0].parse().ok()?,
                    f[1].parse().ok()?,
                    f[2].parse().ok()?,
                    f[3].parse().ok()?,
                    f[4].parse().ok()?,
                ))
            })();
            row.unwrap_or_else(|| {
                panic!(
                    "line {} of {} is not a row: {line:?}",
                    n + 2,
                    path.display()
                )
            })
        })
        .collect()
}
