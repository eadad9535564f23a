//! The recording writer: `recording.mcap`, one channel per key, JSON payloads with
//! their JSON Schema, written in chunks that close at least every
//! [`FLUSH_EVERY`] of wall time, so a writer killed mid-run leaves a file that is
//! readable up to its last closed chunk.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::topic::Group;
use crate::{schema, RecordError};

/// A chunk is closed (and the file flushed) at least this often, in wall time.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);
/// A chunk is also closed once it holds this many bytes.
pub const CHUNK_BYTES: u64 = 1 << 20;
/// The most distinct keys a recording gives a channel ([`RecordingWriter::write_key`]):
/// four per robot for a thousand robots and room to spare, well under MCAP's
/// 65 535 channel ids.
pub const MAX_KEYS: usize = 16_384;
/// Chunks are compressed with zstd at this level, in the thread that writes (no
/// compression workers to compete with the lab's processes for the cores): the
/// JSON of a run, its scene above all, shrinks several times over at little cost.
pub const COMPRESSION_LEVEL: u32 = 1;
/// The MCAP profile written in the header: no ROS profile, JSON messages.
pub const PROFILE: &str = "";
/// The name of the metadata record that describes the run.
pub const RUN_METADATA: &str = "socioform.run";

/// Something that also receives every channel and message written (the live view).
pub trait Tee: Send {
    /// A new channel: its topic, schema name and JSON Schema (text).
    fn channel(&mut self, topic: &str, schema_name: &str, schema: &str);
    /// One message on a channel announced before.
    fn message(&mut self, topic: &str, log_time_ns: u64, data: &[u8]);
}

/// Writes one recording.
pub struct RecordingWriter {
    mcap: Option<mcap::Writer<BufWriter<File>>>,
    path: PathBuf,
    namespace: String,
    schemas: HashMap<String, u16>,
    /// topic → (channel id, last sequence, schema name, schema text)
    channels: HashMap<String, (u16, u32, String, String)>,
    last_flush: Instant,
    written: u64,
    refused: u64,
    tee: Option<Box<dyn Tee>>,
}

impl std::fmt::Debug for RecordingWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("path", &self.path)
            .field("written", &self.written)
            .finish()
    }
}

impl RecordingWriter {
    /// Creates `path` for the keys under `namespace`, with `run` written as the
    /// `socioform.run` metadata record (the scenario, the mode, ...).
    pub fn create(
        path: &Path,
        namespace: &str,
        run: &BTreeMap<String, String>,
    ) -> Result<RecordingWriter, RecordError> {
        let io = |e: std::io::Error| RecordError::Io(path.display().to_string(), e);
        let file = File::create(path).map_err(io)?;
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(COMPRESSION_LEVEL)
            .compression_threads(0)
            .chunk_size(Some(CHUNK_BYTES))
            .profile(PROFILE)
            .library(concat!("socioform-record ", env!("CARGO_PKG_VERSION")));
        let mcap_err = |e: mcap::McapError| RecordError::Mcap(path.display().to_string(), e);
        let mut mcap = opts.create(BufWriter::new(file)).map_err(mcap_err)?;
        mcap.write_metadata(&mcap::records::Metadata {
            name: RUN_METADATA.into(),
            metadata: run.clone(),
        })
        .map_err(mcap_err)?;
        mcap.flush().map_err(mcap_err)?;
        Ok(RecordingWriter {
            mcap: Some(mcap),
            path: path.to_path_buf(),
            namespace: namespace.to_string(),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            last_flush: Instant::now(),
            written: 0,
            refused: 0,
            tee: None,
        })
    }

    /// Sends every channel and message also to `tee` (channels already written are announced now).
    pub fn set_tee(&mut self, mut tee: Box<dyn Tee>) {
        for (topic, (_, _, name, schema)) in &self.channels {
            tee.channel(topic, name, schema);
        }
        self.tee = Some(tee);
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The namespace of the recorded keys.
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// Messages written so far.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Payloads refused so far (not a recorded key, or not decoding as its message).
    pub fn refused(&self) -> u64 {
        self.refused
    }

    fn err(&self, e: mcap::McapError) -> RecordError {
        RecordError::Mcap(self.path.display().to_string(), e)
    }

    /// The channel of `topic`, added on first use with the JSON Schema `schema`
    /// builds: only then, since a recording writes thousands of messages a second
    /// on channels it already has.
    fn channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema: impl FnOnce() -> Value,
    ) -> Result<u16, RecordError> {
        if let Some(c) = self.channels.get(topic) {
            return Ok(c.0);
        }
        let text = schema().to_string();
        let mcap = self.mcap.as_mut().ok_or(RecordError::Finished)?;
        let schema_id = match self.schemas.get(schema_name) {
            Some(&id) => id,
            None => {
                let id = mcap
                    .add_schema(schema_name, "jsonschema", text.as_bytes())
                    .map_err(|e| RecordError::Mcap(self.path.display().to_string(), e))?;
                self.schemas.insert(schema_name.to_string(), id);
                id
            }
        };
        let id = mcap
            .add_channel(schema_id, topic, "json", &BTreeMap::new())
            .map_err(|e| RecordError::Mcap(self.path.display().to_string(), e))?;
        self.channels.insert(
            topic.to_string(),
            (id, 0, schema_name.to_string(), text.clone()),
        );
        if let Some(t) = self.tee.as_mut() {
            t.channel(topic, schema_name, &text);
        }
        Ok(id)
    }

    fn write_raw(
        &mut self,
        topic: &str,
        id: u16,
        log_time: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let seq = {
            let e = self.channels.get_mut(topic).ok_or(RecordError::Finished)?;
            e.1 = e.1.wrapping_add(1);
            e.1
        };
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: seq,
            log_time,
            publish_time: log_time,
        };
        let mcap = self.mcap.as_mut().ok_or(RecordError::Finished)?;
        mcap.write_to_known_channel(&header, data)
            .map_err(|e| RecordError::Mcap(self.path.display().to_string(), e))?;
        self.written += 1;
        if let Some(t) = self.tee.as_mut() {
            t.message(topic, log_time, data);
        }
        self.flush_if_due()
    }

    /// Records `payload` as heard on `key`, if the key is one of the SPEC §4 JSON key
    /// groups under this recording's namespace and the payload decodes as its
    /// message. The message's stamp is its log time. Returns whether it was written.
    pub fn write_key(&mut self, key: &str, payload: &[u8]) -> Result<bool, RecordError> {
        let Some(group) = Group::of(&self.namespace, key) else {
            self.refused += 1;
            return Ok(false);
        };
        let Ok(stamp) = group.check(payload) else {
            self.refused += 1;
            return Ok(false);
        };
        // Keys come from the network: past MAX_KEYS distinct ones (a put on ever new
        // ids), a new key is refused, not given a channel (MCAP's channel ids are
        // 16 bits, and each channel is kept until the recording is finished).
        if self.channels.len() >= MAX_KEYS && !self.channels.contains_key(key) {
            self.refused += 1;
            return Ok(false);
        }
        let id = self.channel(key, group.schema_name(), || schema::of_group(group))?;
        self.write_raw(key, id, crate::stamp_ns(stamp), payload)?;
        Ok(true)
    }

    /// Records a message on `key` (see [`RecordingWriter::write_key`]).
    pub fn write_message<M: socioform_wire::Message>(
        &mut self,
        key: &str,
        m: &M,
    ) -> Result<bool, RecordError> {
        self.write_key(key, &socioform_wire::encode(m))
    }

    /// Writes one scene update on [`crate::scene_topic`].
    pub fn write_scene(&mut self, scene: &crate::scene::Scene) -> Result<(), RecordError> {
        let topic = crate::scene_topic(&self.namespace);
        let id = self.channel(&topic, "foxglove.SceneUpdate", schema::scene_update)?;
        let data = crate::scene::scene_update_json(scene);
        self.write_raw(&topic, id, crate::stamp_ns(scene.stamp), data.as_bytes())
    }

    /// Writes a compressed camera frame (png or jpeg bytes) as `foxglove.CompressedImage` on `topic`.
    pub fn write_compressed_image(
        &mut self,
        topic: &str,
        stamp: f64,
        frame_id: &str,
        format: crate::image::ImageFormat,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let id = self.channel(topic, "foxglove.CompressedImage", schema::compressed_image)?;
        let m = crate::image::compressed_image(stamp, frame_id, format, data).to_string();
        self.write_raw(topic, id, crate::stamp_ns(stamp), m.as_bytes())
    }

    /// Writes an 8-bit grey frame as `foxglove.RawImage` on `topic`. `pixels` holds
    /// `height` rows of `width` bytes.
    pub fn write_raw_image_mono8(
        &mut self,
        topic: &str,
        stamp: f64,
        frame_id: &str,
        width: u32,
        height: u32,
        pixels: &[u8],
    ) -> Result<(), RecordError> {
        if pixels.len() as u64 != u64::from(width) * u64::from(height) {
            return Err(RecordError::BadImage {
                width,
                height,
                len: pixels.len(),
            });
        }
        let id = self.channel(topic, "foxglove.RawImage", schema::raw_image)?;
        let m = crate::image::raw_image_mono8(stamp, frame_id, width, height, pixels).to_string();
        self.write_raw(topic, id, crate::stamp_ns(stamp), m.as_bytes())
    }

    /// Closes the open chunk and flushes the file if [`FLUSH_EVERY`] has passed.
    pub fn flush_if_due(&mut self) -> Result<(), RecordError> {
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.flush()?;
        }
        Ok(())
    }

    /// Closes the open chunk and flushes the file.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.last_flush = Instant::now();
        let mcap = self.mcap.as_mut().ok_or(RecordError::Finished)?;
        let r = mcap.flush();
        r.map_err(|e| self.err(e))
    }

    /// Writes the summary and footer, flushes and syncs the file.
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.finish_inner()
    }

    /// [`RecordingWriter::finish`] in place: later writes fail with [`RecordError::Finished`].
    pub fn close(&mut self) -> Result<(), RecordError> {
        self.finish_inner()
    }

    /// True once finished.
    pub fn is_finished(&self) -> bool {
        self.mcap.is_none()
    }

    fn finish_inner(&mut self) -> Result<(), RecordError> {
        let Some(mut mcap) = self.mcap.take() else {
            return Ok(());
        };
        let path = self.path.display().to_string();
        mcap.finish()
            .map_err(|e| RecordError::Mcap(path.clone(), e))?;
        let buf = mcap.into_inner();
        let file = buf
            .into_inner()
            .map_err(|e| RecordError::Io(path.clone(), e.into_error()))?;
        file.sync_all().map_err(|e| RecordError::Io(path, e))
    }
}

impl Drop for RecordingWriter {
    fn drop(&mut self) {
        if let Err(e) = self.finish_inner() {
            eprintln!("error: finishing the recording: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use socioform_wire::{Keys, Truth, SCHEMA};

    fn truth(t: f64, id: u32) -> Truth {
        Truth {
            schema: SCHEMA,
            stamp: t,
            id,
            x: t * 0.1 + 1.0 / 3.0,
            y: -2.5,
            theta: 0.25,
            vx: 0.1,
            vy: 0.0,
        }
    }

    fn scratch(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("socioform-record-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).expect("scratch dir");
        d.join("r.mcap")
    }

    #[test]
    fn a_finished_recording_reads_back_every_payload_exactly() {
        let path = scratch("whole");
        let keys = Keys::new("lab").expect("ns");
        let run = BTreeMap::from([("scenario".to_string(), "x = 1".to_string())]);
        let mut w = RecordingWriter::create(&path, "lab", &run).expect("create");
        let mut sent = Vec::new();
        for k in 0..50 {
            for id in 1..=3 {
                let m = truth(k as f64 * 0.1, id);
                assert!(w.write_message(&keys.sim_truth(id), &m).expect("write"));
                sent.push((keys.sim_truth(id), socioform_wire::encode(&m)));
            }
        }
        // Not a recorded key, and a payload that does not decode: refused, not written.
        assert!(!w.write_key("lab/sim/camera", b"\x00\x01").expect("write"));
        assert!(!w
            .write_key(&keys.sim_truth(1), b"{\"schema\":1}")
            .expect("write"));
        assert_eq!(w.refused(), 2);
        w.finish().expect("finish");
        let r = crate::read(&path).expect("read");
        assert!(r.complete);
        assert!(r.cut.is_none());
        assert_eq!(
            r.run().and_then(|m| m.get("scenario")).map(String::as_str),
            Some("x = 1")
        );
        let got: Vec<(String, Vec<u8>)> = r
            .messages
            .iter()
            .map(|m| (m.topic.clone(), m.data.clone()))
            .collect();
        assert_eq!(got, sent);
        assert!(r
            .messages
            .iter()
            .all(|m| m.schema_name == "socioform.Truth"));
        assert_eq!(r.messages[3].log_time, 100_000_000);
    }

    /// Puts on ever new ids (any u32 names a robot on the wire) stop getting
    /// channels at MAX_KEYS; the keys already recorded are still written.
    #[test]
    fn keys_past_the_most_a_recording_holds_are_refused() {
        let path = scratch("many-keys");
        let keys = Keys::new("lab").expect("ns");
        let mut w = RecordingWriter::create(&path, "lab", &BTreeMap::new()).expect("create");
        for id in 1..=MAX_KEYS as u32 {
            assert!(w
                .write_message(&keys.sim_truth(id), &truth(0.0, id))
                .expect("write"));
        }
        let past = MAX_KEYS as u32 + 1;
        assert!(!w
            .write_message(&keys.sim_truth(past), &truth(0.1, past))
            .expect("write"));
        assert_eq!(w.refused(), 1);
        assert!(w
            .write_message(&keys.sim_truth(7), &truth(0.1, 7))
            .expect("write"));
        w.finish().expect("finish");
        assert_eq!(
            crate::read(&path).expect("read").messages.len(),
            MAX_KEYS + 1
        );
    }

    #[test]
    fn chunks_are_compressed() {
        let path = scratch("compressed");
        let keys = Keys::new("lab").expect("ns");
        let mut w = RecordingWriter::create(&path, "lab", &BTreeMap::new()).expect("create");
        let mut payload_bytes = 0;
        for k in 0..2000u32 {
            let id = 1 + k % 4;
            let m = truth(f64::from(k) * 0.1, id);
            payload_bytes += socioform_wire::encode(&m).len();
            w.write_message(&keys.sim_truth(id), &m).expect("write");
        }
        w.finish().expect("finish");
        let size = std::fs::metadata(&path).expect("meta").len() as usize;
        assert!(
            size * 3 < payload_bytes,
            "{size} bytes on disk for {payload_bytes} bytes of payloads"
        );
        assert_eq!(crate::read(&path).expect("read").messages.len(), 2000);
    }

    #[test]
    fn a_recording_cut_anywhere_reads_up_to_its_last_flushed_chunk() {
        let path = scratch("cut");
        let keys = Keys::new("lab").expect("ns");
        let mut w = RecordingWriter::create(&path, "lab", &BTreeMap::new()).expect("create");
        let mut flushed_len = Vec::new();
        for k in 0..40 {
            w.write_message(&keys.sim_truth(1), &truth(k as f64, 1))
                .expect("write");
            if k % 10 == 9 {
                w.flush().expect("flush");
                flushed_len.push((std::fs::metadata(&path).expect("meta").len(), k + 1));
            }
        }
        let bytes = std::fs::read(&path).expect("read");
        drop(w);
        // Every cut at or after a flushed length reads at least the messages flushed by then.
        for &(len, n) in &flushed_len {
            for extra in [0usize, 1, 9, 37] {
                let end = (len as usize + extra).min(bytes.len());
                let r = crate::reader::read_bytes(&bytes[..end]).expect("read cut");
                assert!(!r.complete);
                assert!(
                    r.messages.len() >= n,
                    "cut at {end}: {} < {n}",
                    r.messages.len()
                );
                let ts: Vec<u64> = r.messages.iter().map(|m| m.log_time).collect();
                let want: Vec<u64> = (0..r.messages.len() as u64)
                    .map(|k| k * 1_000_000_000)
                    .collect();
                assert_eq!(ts, want);
            }
        }
        // A cut inside the last chunk loses only that chunk.
        let (last_len, last_n) = flushed_len[flushed_len.len() - 2];
        let r = crate::reader::read_bytes(&bytes[..last_len as usize + 20]).expect("read cut");
        assert_eq!(r.messages.len(), last_n);
    }
}
