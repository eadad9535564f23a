//! What `mesh-peer` (`src/bin/mesh-peer.rs`) says on stdout, a line each, read
//! back by the tests that run it (`tests/mesh.rs`, `tests/link_watch.rs`).

/// One line of `mesh-peer`'s stdout.
#[derive(Debug, Clone, PartialEq)]
pub enum Line {
    /// `ready <zid>`: its session is open, under this Zenoh id.
    Ready(String),
    /// `heard <index> <wall clock>`: a message of process `from`, put at `sent`
    /// (seconds since the epoch).
    Heard { from: usize, sent: f64 },
    /// `links <zid>,<zid>,…`: the peers it now holds a link to.
    Links(Vec<String>),
}

impl Line {
    /// The line `line` says, or `None` if it is none of the above.
    pub fn parse(line: &str) -> Option<Line> {
        if let Some(zid) = line.strip_prefix("ready ") {
            return Some(Line::Ready(zid.to_string()));
        }
        if let Some(heard) = line.strip_prefix("heard ") {
            let (from, sent) = heard.split_once(' ')?;
            return Some(Line::Heard {
                from: from.parse().ok()?,
                sent: sent.parse().ok()?,
            });
        }
        let zids = line.strip_prefix("links ")?;
        Some(Line::Links(
            zids.split(',')
                .filter(|z| !z.is_empty())
                .map(String::from)
                .collect(),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_line_reads_back_and_others_are_none() {
        assert_eq!(Line::parse("ready 1a2b"), Some(Line::Ready("1a2b".into())));
        assert_eq!(
            Line::parse("heard 3 1798156104.25"),
            Some(Line::Heard {
                from: 3,
                sent: 1798156104.25
            })
        );
        assert_eq!(
            Line::parse("links a,b"),
            Some(Line::Links(vec!["a".into(), "b".into()]))
        );
        assert_eq!(Line::parse("links "), Some(Line::Links(vec![])));
        for bad in ["heard x 1", "heard 1", "heard 1 y", "hello", ""] {
            assert_eq!(Line::parse(bad), None, "{bad:?}");
        }
    }
}
