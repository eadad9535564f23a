//! Typed publishing and subscribing through the wire codec.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use anyhow::anyhow;
use socioform_wire::msg::Message;
use socioform_wire::{decode, encode};
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;
use zenoh::Session;

/// Counts of dropped messages by (kind, cause), shared by a process's subscribers.
#[derive(Debug, Clone, Default)]
pub struct Drops {
    counts: Arc<Mutex<BTreeMap<String, u64>>>,
}

impl Drops {
    /// Counts one drop and logs it (the first of each cause, then every 1000th).
    pub fn drop_one(&self, kind: &str, cause: &str, detail: &str) {
        let key = format!("{kind}/{cause}");
        let n = match self.counts.lock() {
            Ok(mut g) => {
                let e = g.entry(key.clone()).or_insert(0);
                *e += 1;
                *e
            }
            Err(_) => 0,
        };
        if n == 1 || n % 1000 == 0 {
            tracing::warn!(dropped = n, "dropped {key}: {detail}");
        }
    }

    pub fn total(&self) -> u64 {
        self.counts.lock().map(|g| g.values().sum()).unwrap_or(0)
    }

    pub fn snapshot(&self) -> BTreeMap<String, u64> {
        self.counts.lock().map(|g| g.clone()).unwrap_or_default()
    }
}

/// A session with the process's drop counters. Every message is published with
/// congestion control `Block`: a burst (a hundred robots' poses at once) waits for
/// room in the queue instead of being dropped; a link that stays blocked is a dead
/// link, which the lease (1 s) ends.
#[derive(Clone)]
pub struct Bus {
    pub session: Session,
    pub drops: Drops,
    /// How many links the session was configured to make at its start
    /// ([`crate::ZenohArgs::open_bus`]).
    links_to_make: usize,
    /// The session's link watch, which ends when the last clone of the bus goes.
    watch: Option<std::sync::Arc<crate::link_watch::Running>>,
}

impl Bus {
    pub fn new(session: Session) -> Bus {
        Bus {
            session,
            drops: Drops::default(),
            links_to_make: 0,
            watch: None,
        }
    }

    /// The same bus, holding the session's link watch
    /// ([`crate::link_watch::start`]) for as long as it or a clone of it lives.
    pub fn watching(mut self, watch: crate::link_watch::Running) -> Bus {
        self.watch = Some(std::sync::Arc::new(watch));
        self
    }

    /// The same bus, its session configured to make `n` links at its start.
    pub fn making_links(mut self, n: usize) -> Bus {
        self.links_to_make = n;
        self
    }

    /// Waits, up to `limit`, until the session is linked to at least as many
    /// peers and routers as it was configured to connect to (opening a peer's
    /// session waits 0.5 s for its links, then goes on without those not made
    /// yet); false if it is not by then.
    pub async fn wait_for_links(&self, limit: std::time::Duration) -> bool {
        let deadline = tokio::time::Instant::now() + limit;
        loop {
            let info = self.session.info();
            let linked = info.peers_zid().await.count() + info.routers_zid().await.count();
            if linked >= self.links_to_make {
                return true;
            }
            if tokio::time::Instant::now() >= deadline {
                return false;
            }
            tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        }
    }

    /// Publishes a message as JSON.
    pub async fn put<M: Message>(&self, key: &str, m: &M) -> anyhow::Result<()> {
        self.session
            .put(key, encode(m))
            .encoding(Encoding::APPLICATION_JSON)
            .congestion_control(CongestionControl::Block)
            .await
            .map_err(|e| anyhow!("put {key}: {e}"))
    }

    /// A publisher declared once for a key that is published often: cheaper per
    /// message than [`Bus::put`], which resolves the key each time.
    pub async fn publisher(&self, key: &str) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
        self.declare_publisher(key, false).await
    }

    /// A publisher whose messages leave at once, for the messages a robot or an
    /// agent waits for (a tick's pose batch, the commands that answer it). Zenoh
    /// otherwise holds a message in its batch while the same session goes on
    /// putting (the per-robot keys that follow a batch), for up to its batching
    /// time limit (1 ms), so the message waited for left with the last of them.
    pub async fn express_publisher(
        &self,
        key: &str,
    ) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
        self.declare_publisher(key, true).await
    }

    async fn declare_publisher(
        &self,
        key: &str,
        express: bool,
    ) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
        self.session
            .declare_publisher(key.to_string())
            .encoding(Encoding::APPLICATION_JSON)
            .congestion_control(CongestionControl::Block)
            .express(express)
            .await
            .map_err(|e| anyhow!("publisher {key}: {e}"))
    }

    /// Publishes a message through a declared publisher.
    pub async fn send<M: Message>(
        &self,
        publisher: &zenoh::pubsub::Publisher<'static>,
        m: &M,
    ) -> anyhow::Result<()> {
        self.send_now(publisher, m)
    }

    /// [`Bus::send`] for a thread that does not wait on the runtime (a
    /// subscriber's callback, as Zenoh's `z_pong` answers): the message enters
    /// Zenoh's queue before this returns. The two are the same put: a declared
    /// publisher's put resolves at once (Zenoh's future for it is `ready(wait())`).
    pub fn send_now<M: Message>(
        &self,
        publisher: &zenoh::pubsub::Publisher<'static>,
        m: &M,
    ) -> anyhow::Result<()> {
        use zenoh::Wait;
        publisher
            .put(encode(m))
            .wait()
            .map_err(|e| anyhow!("put {}: {e}", publisher.key_expr()))
    }

    /// Subscribes to `key` (may be a pattern): every payload that decodes is given
    /// to `f` with its key; every other one is counted as dropped.
    pub async fn subscribe<M, F>(
        &self,
        key: &str,
        f: F,
    ) -> anyhow::Result<zenoh::pubsub::Subscriber<()>>
    where
        M: Message + Send + 'static,
        F: Fn(&str, M) + Send + Sync + 'static,
    {
        let drops = self.drops.clone();
        self.session
            .declare_subscriber(key)
            .callback(move |sample| {
                if sample.kind() != zenoh::sample::SampleKind::Put {
                    return;
                }
                let bytes = sample.payload().to_bytes();
                match decode::<M>(&bytes) {
                    Ok(m) => f(sample.key_expr().as_str(), m),
                    Err(e) => drops.drop_one(
                        M::KIND,
                        e.cause(),
                        &format!("{} on {}", e, sample.key_expr()),
                    ),
                }
            })
            .await
            .map_err(|e| anyhow!("subscribe {key}: {e}"))
    }

    /// Declares the exact keys this process receives often (every robot's pose,
    /// say, heard through the pattern `<ns>/vlm/robot/*/pose`). Zenoh then routes
    /// each message on them by a route it worked out once, and hands it to this
    /// session's matching subscribers from a list kept with the key. On a key not
    /// declared, it matches each incoming message against every key it knows
    /// and every subscription of the session, which for an agent hosting a
    /// hundred robots was about a quarter of its time. Keep what this returns for
    /// as long as the keys are heard.
    pub async fn expect(
        &self,
        keys: impl IntoIterator<Item = String>,
    ) -> anyhow::Result<Vec<zenoh::key_expr::KeyExpr<'static>>> {
        let mut declared = Vec::new();
        for key in keys {
            declared.push(
                self.session
                    .declare_keyexpr(key.clone())
                    .await
                    .map_err(|e| anyhow!("declare key {key}: {e}"))?,
            );
        }
        Ok(declared)
    }

    /// The keys of the live liveliness tokens matching `key` (may be a pattern)
    /// that the session's router, or its peers, know of, and whether every one
    /// asked answered within `timeout`. A router knows every token of its
    /// clients; a peer answers only with its own tokens (peers do not forward
    /// for each other), so a peer this session has no link to is not asked.
    /// The session's own tokens are among the answers.
    pub async fn live_tokens(
        &self,
        key: &str,
        timeout: std::time::Duration,
    ) -> anyhow::Result<(Vec<String>, bool)> {
        let replies = self
            .session
            .liveliness()
            .get(key)
            .timeout(timeout)
            .await
            .map_err(|e| anyhow!("liveliness query {key}: {e}"))?;
        let (mut keys, mut complete) = (Vec::new(), true);
        while let Ok(reply) = replies.recv_async().await {
            match reply.result() {
                Ok(sample) => keys.push(sample.key_expr().as_str().to_string()),
                // The query's timeout ends it with an error reply.
                Err(_) => complete = false,
            }
        }
        Ok((keys, complete))
    }

    /// Declares this process's liveliness token `<ns>/alive/<role>/<id>`.
    pub async fn alive(&self, key: &str) -> anyhow::Result<zenoh::liveliness::LivelinessToken> {
        self.session
            .liveliness()
            .declare_token(key)
            .await
            .map_err(|e| anyhow!("liveliness token {key}: {e}"))
    }
}
