//! What `lab` prints: children's lines prefixed with their padded names, like
//! docker-compose, coloured on a terminal; its own lines prefixed `lab | `.
//! Everything printed also goes, without colour, to the log file.
//!
//! One thread does all the writing, so lines never interleave mid-line: the
//! supervisor and its relays only hand whole lines to a channel.

use std::fs::File;
use std::io::{self, Write};
use std::thread::JoinHandle;

use tokio::sync::mpsc;

use crate::supervisor::Line;

/// The prefix of `lab`'s own lines.
pub const LAB_PREFIX: &str = "lab | ";

/// ANSI colours for the children's prefixes, in start order (docker-compose's set).
const COLOURS: [&str; 10] = ["36", "33", "32", "35", "34", "96", "93", "92", "95", "94"];

/// Where a formatted line goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    Stdout,
    Stderr,
}

/// Turns [`Line`]s into text.
#[derive(Debug, Clone)]
pub struct Formatter {
    /// `name | `, padded to the longest name.
    prefixes: Vec<String>,
    colour: bool,
}

impl Formatter {
    pub fn new<S: AsRef<str>>(names: &[S], colour: bool) -> Formatter {
        let width = names
            .iter()
            .map(|n| n.as_ref().chars().count())
            .max()
            .unwrap_or(0);
        Formatter {
            prefixes: names
                .iter()
                .map(|n| format!("{:<width$} | ", n.as_ref()))
                .collect(),
            colour,
        }
    }

    /// The line for the terminal, the line for the log (no colour), and where
    /// the first goes. Both end with a newline.
    pub fn format(&self, line: &Line) -> (Target, String, String) {
        match line {
            Line::Lab(text) => {
                let plain = format!("{LAB_PREFIX}{text}\n");
                (Target::Stderr, plain.clone(), plain)
            }
            Line::Child { index, text, .. } => {
                let prefix = self.prefixes.get(*index).map_or("? | ", String::as_str);
                let plain = format!("{prefix}{}\n", strip_escapes(text));
                let shown = if self.colour {
                    let c = COLOURS[*index % COLOURS.len()];
                    format!("\x1b[{c}m{prefix}\x1b[0m{text}\n")
                } else {
                    plain.clone()
                };
                (Target::Stdout, shown, plain)
            }
        }
    }
}

/// `text` without terminal escape sequences (colours, cursor moves), for the
/// log and for a terminal-less standard output.
pub fn strip_escapes(text: &str) -> std::borrow::Cow<'_, str> {
    if !text.contains('\x1b') {
        return text.into();
    }
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        if c != '\x1b' {
            out.push(c);
            continue;
        }
        match chars.next() {
            // CSI: parameters and intermediates, then one final byte in @..~.
            Some('[') => {
                for c in chars.by_ref() {
                    if ('@'..='~').contains(&c) {
                        break;
                    }
                }
            }
            // OSC: up to BEL or ESC \.
            Some(']') => {
                while let Some(c) = chars.next() {
                    if c == '\x07' || (c == '\x1b' && chars.next_if_eq(&'\\').is_some()) {
                        break;
                    }
                }
            }
            // nF: intermediates (space../), then a final byte, e.g. ESC ( B.
            Some(c) if (' '..='/').contains(&c) => {
                while chars.next_if(|c| (' '..='/').contains(c)).is_some() {}
                chars.next();
            }
            // Any other two-character escape.
            _ => {}
        }
    }
    out.into()
}

/// Writes lines to the terminal and the log, ignoring a closed terminal.
pub struct Sink {
    pub log: Option<File>,
    stdout_ok: bool,
    stderr_ok: bool,
    log_ok: bool,
}

impl Sink {
    pub fn new(log: Option<File>) -> Sink {
        Sink {
            log,
            stdout_ok: true,
            stderr_ok: true,
            log_ok: true,
        }
    }

    /// `shown` goes to `target` in one write; `plain` goes to the log.
    pub fn write(&mut self, target: Target, shown: &str, plain: &str) {
        match target {
            Target::Stdout if self.stdout_ok => {
                let mut out = io::stdout().lock();
                self.stdout_ok = out
                    .write_all(shown.as_bytes())
                    .and_then(|()| out.flush())
                    .is_ok();
            }
            Target::Stderr if self.stderr_ok => {
                self.stderr_ok = io::stderr().lock().write_all(shown.as_bytes()).is_ok();
            }
            _ => {}
        }
        if let (Some(log), true) = (self.log.as_mut(), self.log_ok) {
            if let Err(e) = log.write_all(plain.as_bytes()) {
                self.log_ok = false;
                let _ = writeln!(io::stderr(), "{LAB_PREFIX}cannot write the log: {e}");
            }
        }
    }

    /// A line of `lab`'s own.
    pub fn lab(&mut self, text: &str) {
        let line = format!("{LAB_PREFIX}{text}\n");
        self.write(Target::Stderr, &line, &line);
    }

    /// A line of `lab`'s own for standard output (the result).
    pub fn result(&mut self, text: &str) {
        let line = format!("{LAB_PREFIX}{text}\n");
        self.write(Target::Stdout, &line, &line);
    }
}

/// Starts the writer thread. It ends when every sender of `lines` is gone and
/// hands the sink back.
pub fn spawn_writer(
    formatter: Formatter,
    mut sink: Sink,
    mut lines: mpsc::Receiver<Line>,
) -> io::Result<JoinHandle<Sink>> {
    std::thread::Builder::new()
        .name("lab-output".into())
        .spawn(move || {
            while let Some(line) = lines.blocking_recv() {
                let (target, shown, plain) = formatter.format(&line);
                sink.write(target, &shown, &plain);
            }
            sink
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::supervisor::Stream;

    fn child(index: usize, text: &str) -> Line {
        Line::Child {
            index,
            stream: Stream::Stdout,
            text: text.into(),
        }
    }

    #[test]
    fn names_are_padded_to_the_longest() {
        let f = Formatter::new(&["sim-world", "virtual-center", "agent-1"], false);
        assert_eq!(
            f.format(&child(0, "hello")),
            (
                Target::Stdout,
                "sim-world      | hello\n".to_string(),
                "sim-world      | hello\n".to_string()
            )
        );
        assert_eq!(f.format(&child(1, "x")).1, "virtual-center | x\n");
        assert_eq!(f.format(&child(2, "")).1, "agent-1        | \n");
    }

    #[test]
    fn colour_goes_to_the_terminal_only() {
        let f = Formatter::new(&["a", "bb"], true);
        let (target, shown, plain) = f.format(&child(1, "hi"));
        assert_eq!(target, Target::Stdout);
        assert_eq!(shown, "\x1b[33mbb | \x1b[0mhi\n");
        assert_eq!(plain, "bb | hi\n");
    }

    #[test]
    fn escape_codes_stay_out_of_the_log() {
        let coloured =
            "\x1b[2m2026-12-13T02:02:20Z\x1b[0m \x1b[32m INFO\x1b[0m \x1b]0;title\x07ready\x1b(B";
        assert_eq!(strip_escapes(coloured), "2026-12-13T02:02:20Z  INFO ready");
        assert_eq!(strip_escapes("plain – text"), "plain – text");
        assert_eq!(strip_escapes("cut \x1b["), "cut ");
        let f = Formatter::new(&["a"], false);
        assert_eq!(f.format(&child(0, "\x1b[31mred\x1b[0m")).1, "a | red\n");
    }

    #[test]
    fn lab_lines_go_to_stderr_with_their_own_prefix() {
        let f = Formatter::new(&["sim-world"], true);
        let (target, shown, plain) = f.format(&Line::Lab("stopping".into()));
        assert_eq!(target, Target::Stderr);
        assert_eq!(shown, "lab | stopping\n");
        assert_eq!(plain, shown);
    }
}
