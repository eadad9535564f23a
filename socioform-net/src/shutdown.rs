//! SIGINT and SIGTERM, heard from the moment a process asks to hear them.
//!
//! The listeners are installed when [`listen`] is called, as each binary
//! starts (before anything that can wait), not when a future is first polled: a
//! signal that arrives while the Zenoh session is still opening (a client waiting
//! for its router, as the docker-compose lab's processes do) is kept and stops the
//! process as soon as it can. Without a listener, the signal's default action
//! would kill the process outright, or, for a container's first process, be
//! ignored until Docker's kill after its grace period.

use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use tokio::sync::watch;

/// Resolves once a stop has been asked for ([`Shutdown::wait`]).
pub type Stopped = Pin<Box<dyn Future<Output = ()> + Send + 'static>>;

/// A stop asked for by SIGINT or SIGTERM, since [`listen`] was called. Clones see
/// the same stop.
#[derive(Clone, Debug)]
pub struct Shutdown(watch::Receiver<bool>);

/// Installs the SIGINT and SIGTERM listeners now. Needs a Tokio runtime.
pub fn listen() -> Shutdown {
    let (tx, rx) = watch::channel(false);
    let os = os_signal();
    tokio::spawn(async move {
        os.await;
        let _ = tx.send(true);
    });
    Shutdown(rx)
}

/// A stop asked for by SIGINT or SIGTERM, for a process that runs without a
/// Tokio runtime (`sim-world run`, in one process): the flag is set by the first
/// signal, heard on a thread of its own whose listeners are installed before this
/// returns. A second signal ends the process at once (exit code 130), as a second
/// Ctrl-C does elsewhere: for a user who will not wait for the outputs.
pub fn flag() -> std::io::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let set = stop.clone();
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            rt.block_on(async move {
                let first = os_signal();
                let _ = ready_tx.send(());
                first.await;
                // Listening again before the flag is set: no second signal is missed.
                let second = os_signal();
                set.store(true, Ordering::SeqCst);
                second.await;
                eprintln!("a second signal: stopping at once, the outputs left as they are");
                std::process::exit(130);
            })
        })?;
    ready_rx
        .recv()
        .map_err(|_| std::io::Error::other("the signal thread ended before it listened"))?;
    Ok(stop)
}

impl Shutdown {
    /// Whether a stop has been asked for.
    pub fn requested(&self) -> bool {
        *self.0.borrow()
    }

    /// Resolves once a stop has been asked for (at once if it already has been).
    pub fn wait(&self) -> Stopped {
        let mut rx = self.0.clone();
        Box::pin(async move {
            // An error means the listening task is gone with its runtime: stop too.
            let _ = rx.wait_for(|&stop| stop).await;
        })
    }
}

/// The first SIGINT or SIGTERM, its listeners installed before this returns.
fn os_signal() -> Pin<Box<dyn Future<Output = ()> + Send>> {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        if let (Ok(mut i), Ok(mut t)) = (
            signal(SignalKind::interrupt()),
            signal(SignalKind::terminate()),
        ) {
            return Box::pin(async move {
                tokio::select! {
                    _ = i.recv() => {}
                    _ = t.recv() => {}
                }
            });
        }
    }
    Box::pin(async {
        let _ = tokio::signal::ctrl_c().await;
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[tokio::test(flavor = "multi_thread")]
    async fn a_signal_that_comes_before_anyone_waits_is_kept() {
        let stop = listen();
        assert!(!stop.requested());
        // Without a listener installed by `listen` itself, this SIGTERM would end
        // the test process.
        let status = std::process::Command::new("kill")
            .args(["-TERM", &std::process::id().to_string()])
            .status()
            .expect("run kill");
        assert!(status.success(), "kill: {status}");
        tokio::time::timeout(Duration::from_secs(10), stop.wait())
            .await
            .expect("the stop was not seen within 10 s");
        assert!(stop.requested());
        // A clone made after the stop sees it at once.
        tokio::time::timeout(Duration::from_secs(1), stop.clone().wait())
            .await
            .expect("a later clone does not see the stop");
    }

    /// Set in the child process of the test below.
    const FLAG_CHILD: &str = "SOCIOFORM_SHUTDOWN_FLAG_CHILD";

    /// The child's side: hears signals by [`flag`], says when it listens and when
    /// the first signal set the flag, then holds as a run writing its outputs
    /// would, for a minute: longer than the test waits for it to end.
    fn flag_child() {
        let stop = flag().expect("listen");
        println!("CHILD listening");
        let deadline = std::time::Instant::now() + Duration::from_secs(60);
        while !stop.load(Ordering::SeqCst) {
            assert!(std::time::Instant::now() < deadline, "no first signal");
            std::thread::sleep(Duration::from_millis(2));
        }
        println!("CHILD stopping");
        while std::time::Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    #[test]
    fn with_flag_the_first_signal_sets_it_and_a_second_ends_the_process_at_once() {
        if std::env::var_os(FLAG_CHILD).is_some() {
            flag_child();
            return;
        }
        use std::io::BufRead;
        let name = "shutdown::tests::with_flag_the_first_signal_sets_it_and_a_second_ends_the_process_at_once";
        /// Kills and reaps the child however the test ends.
        struct Reap(std::process::Child);
        impl Drop for Reap {
            fn drop(&mut self) {
                let _ = self.0.kill();
                let _ = self.0.wait();
            }
        }
        let child = std::process::Command::new(std::env::current_exe().expect("this test"))
            .args([name, "--exact", "--nocapture", "--test-threads", "1"])
            .env(FLAG_CHILD, "1")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("start the child");
        let mut child = Reap(child);
        let pid = child.0.id().to_string();
        let kill = |sig: &str| {
            let status = std::process::Command::new("kill")
                .args([sig, &pid])
                .status()
                .expect("run kill");
            assert!(status.success(), "kill {sig}: {status}");
        };
        // Each line the child prints, as it comes; its stdout closes when it ends.
        let (tx, lines) = std::sync::mpsc::channel();
        let stdout = child.0.stdout.take().expect("stdout");
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout)
                .lines()
                .map_while(Result::ok)
            {
                let _ = tx.send(line);
            }
        });
        // The test harness may start the line with the test's name.
        let wait_for = |what: &str| loop {
            match lines.recv_timeout(Duration::from_secs(30)) {
                Ok(l) if l.ends_with(what) => break,
                Ok(_) => {}
                Err(e) => panic!("the child did not print {what:?}: {e}"),
            }
        };
        wait_for("CHILD listening");
        kill("-INT");
        wait_for("CHILD stopping");
        kill("-TERM");
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        let status = loop {
            if let Some(s) = child.0.try_wait().expect("try_wait") {
                break s;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "the child still runs 30 s after the second signal"
            );
            std::thread::sleep(Duration::from_millis(5));
        };
        let mut err = String::new();
        use std::io::Read;
        let _ = child
            .0
            .stderr
            .take()
            .expect("stderr")
            .read_to_string(&mut err);
        assert_eq!(
            status.code(),
            Some(130),
            "the child ended with {status}: {err}"
        );
        assert!(
            err.contains("a second signal: stopping at once"),
            "the child did not say why it stopped: {err}"
        );
    }
}
