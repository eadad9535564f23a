//! What every socioform binary does first: logging, and reading its scenario.

use std::path::Path;
use std::process::ExitCode;

use socioform_core::scenario::Scenario;

/// Logs with `tracing` to standard error, filtered by `RUST_LOG` (default `info`).
pub fn init_logging() {
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(colour(tty, |k| std::env::var_os(k)))
        .init();
}

/// Whether log lines carry colour escapes: never with `NO_COLOR` set (not empty),
/// always with `CLICOLOR_FORCE` set (not empty, not `0`: how `lab up` asks for them
/// in its children's piped output when it shows that output on a terminal), else
/// only on a terminal (not in a file or a pipe).
fn colour(tty: bool, var: impl Fn(&str) -> Option<std::ffi::OsString>) -> bool {
    if var("NO_COLOR").is_some_and(|v| !v.is_empty()) {
        false
    } else if var("CLICOLOR_FORCE").is_some_and(|v| !v.is_empty() && v != "0") {
        true
    } else {
        tty
    }
}

/// Writes `text` to standard output. A reader that has gone (`| head -1`) is not
/// an error, the rest is not wanted; any other failure is said on standard error.
pub fn print_out(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    if let Err(e) = out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            eprintln!("error: cannot write to standard output: {e}");
        }
    }
}

/// Reads and checks a scenario file. A file that cannot be read or is not a valid
/// scenario is reported in one line on standard error, and the binary exits with
/// code 2.
pub fn load_scenario(path: &Path) -> Result<Scenario, ExitCode> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        eprintln!("error: cannot read scenario {}: {e}", path.display());
        ExitCode::from(2)
    })?;
    Scenario::from_toml_str(&text, &path.display().to_string()).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })
}

/// Opens the Zenoh session the arguments describe, runs `f` on it until it
/// returns, and closes the session (bounded: `close` can hang on a lossy link).
/// `f` is handed the session, the keys, and `stop`'s future to end its run on.
/// A stop asked for while the session is still opening (a client waiting for its
/// router) ends it there with [`StoppedBeforeOpen`], which [`exit`] reports as a
/// clean stop.
pub async fn with_session<T, F, Fut>(
    zenoh: &crate::ZenohArgs,
    stop: &crate::shutdown::Shutdown,
    f: F,
) -> anyhow::Result<T>
where
    F: FnOnce(crate::Bus, socioform_wire::Keys, crate::shutdown::Stopped) -> Fut,
    Fut: std::future::Future<Output = anyhow::Result<T>>,
{
    let keys = zenoh.keys()?;
    let bus = tokio::select! {
        biased;
        _ = stop.wait() => return Err(StoppedBeforeOpen.into()),
        b = zenoh.open_bus() => b?,
    };
    let session = bus.session.clone();
    let out = f(bus, keys, stop.wait()).await;
    let _ = tokio::time::timeout(std::time::Duration::from_secs(2), session.close()).await;
    out
}

/// SIGINT or SIGTERM came before the Zenoh session opened: the process stops
/// having done nothing, which is not a failure.
#[derive(Debug)]
pub struct StoppedBeforeOpen;

impl std::fmt::Display for StoppedBeforeOpen {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("stopped (SIGINT or SIGTERM) before the Zenoh session opened")
    }
}

impl std::error::Error for StoppedBeforeOpen {}

/// The exit code of a binary's run: an error is printed on one line and exits 1;
/// a stop before the session opened is logged and exits 0.
pub fn exit(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.is::<StoppedBeforeOpen>() => {
            tracing::info!("{e}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::colour;
    use std::ffi::OsString;

    #[test]
    fn colour_follows_the_terminal_unless_told() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| {
                pairs
                    .iter()
                    .find(|(n, _)| *n == k)
                    .map(|(_, v)| OsString::from(v))
            }
        };
        assert!(colour(true, env(&[])));
        assert!(!colour(false, env(&[])));
        assert!(!colour(true, env(&[("NO_COLOR", "1")])));
        assert!(
            colour(true, env(&[("NO_COLOR", "")])),
            "an empty NO_COLOR is unset"
        );
        assert!(colour(false, env(&[("CLICOLOR_FORCE", "1")])));
        assert!(!colour(false, env(&[("CLICOLOR_FORCE", "0")])));
        assert!(!colour(false, env(&[("CLICOLOR_FORCE", "")])));
        assert!(!colour(
            true,
            env(&[("NO_COLOR", "1"), ("CLICOLOR_FORCE", "1")])
        ));
    }
}
