//! The live view: `--foxglove [ADDR]` serves every channel the recording gets
//! (the same topics, JSON Schemas and payloads, the scene included) over the
//! Foxglove WebSocket protocol, so the Foxglove app connects to a running lab.
//! It rides on the recording as a [`Tee`]: what is served is what is recorded.

use std::collections::HashMap;
use std::sync::Arc;

use anyhow::Context as _;
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use socioform_record::Tee;

/// The channels of one live view.
pub struct FoxgloveTee {
    ctx: Arc<Context>,
    channels: HashMap<String, Arc<RawChannel>>,
}

impl Tee for FoxgloveTee {
    fn channel(&mut self, topic: &str, schema_name: &str, schema: &str) {
        let built = ChannelBuilder::new(topic)
            .message_encoding("json")
            .schema(Schema::new(
                schema_name,
                "jsonschema",
                schema.as_bytes().to_vec(),
            ))
            .context(&self.ctx)
            .build_raw();
        match built {
            Ok(c) => {
                self.channels.insert(topic.to_string(), c);
            }
            Err(e) => tracing::warn!("live view: channel {topic}: {e}"),
        }
    }

    fn message(&mut self, topic: &str, log_time_ns: u64, data: &[u8]) {
        if let Some(c) = self.channels.get(topic) {
            c.log_with_meta(
                data,
                PartialMetadata {
                    log_time: Some(log_time_ns),
                },
            );
        }
    }
}

/// Parses `host:port`.
pub fn parse_addr(addr: &str) -> anyhow::Result<(String, u16)> {
    let (host, port) = addr
        .rsplit_once(':')
        .with_context(|| format!("--foxglove {addr}: expected HOST:PORT"))?;
    let port: u16 = port
        .parse()
        .with_context(|| format!("--foxglove {addr}: the port is not a number in 0..=65535"))?;
    anyhow::ensure!(!host.is_empty(), "--foxglove {addr}: the host is empty");
    Ok((host.trim_matches(['[', ']']).to_string(), port))
}

/// Starts the WebSocket server at `addr` (port 0: any free port) and returns the
/// tee that feeds it and the server's handle (it stops when the handle is dropped
/// or stopped).
pub async fn serve(addr: &str) -> anyhow::Result<(Box<dyn Tee>, foxglove::WebSocketServerHandle)> {
    let (host, port) = parse_addr(addr)?;
    let ctx = Context::new();
    let server = WebSocketServer::new()
        .name("socioform sim-world")
        .bind(host.clone(), port)
        .context(&ctx)
        .start()
        .await
        .with_context(|| format!("start the Foxglove live view on {addr}"))?;
    // One line on standard error that tools (and the tests) can read the port from.
    eprintln!("foxglove live view: ws://{host}:{}", server.port());
    Ok((
        Box::new(FoxgloveTee {
            ctx,
            channels: HashMap::new(),
        }),
        server,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_parse_or_are_refused() {
        assert_eq!(
            parse_addr("127.0.0.1:8765").ok(),
            Some(("127.0.0.1".into(), 8765))
        );
        assert_eq!(parse_addr("[::1]:0").ok(), Some(("::1".into(), 0)));
        assert!(parse_addr("localhost").is_err());
        assert!(parse_addr(":80").is_err());
        assert!(parse_addr("h:99999").is_err());
    }
}
