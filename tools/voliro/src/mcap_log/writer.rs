//! An MCAP file being written: channels with their JSON Schemas, JSON messages, small chunks
//! flushed often (a recorder killed with SIGKILL leaves every flushed chunk readable).

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::time::{Duration, Instant};

use serde_json::Value;

use super::json::schema_document;
use super::{channel_topic, Recordable};

/// Uncompressed bytes a chunk holds before it is compressed and written: small, so that little
/// is lost when the recorder dies, and still large enough for zstd to shrink JSON ~10×.
pub const CHUNK_SIZE_BYTES: u64 = 256 * 1024;
/// The longest a written message waits in an unfinished chunk (wall clock).
pub const FLUSH_PERIOD: Duration = Duration::from_millis(200);

#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("writing the MCAP file: {}", with_causes(.0))]
    Mcap(#[from] mcap::McapError),
    #[error("encoding a message as JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}

/// An error and what caused it, as one line: the mcap crate's I/O error says only that an
/// I/O error happened; the operating system's reason (a full disk) is its source.
fn with_causes(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut cause = error.source();
    while let Some(c) = cause {
        text.push_str(&format!(": {c}"));
        cause = c.source();
    }
    text
}

pub struct McapFile {
    writer: mcap::Writer<BufWriter<File>>,
    /// Channel id by channel topic.
    channels: HashMap<String, u16>,
    sequences: HashMap<u16, u32>,
    last_flush: Instant,
    /// The encoding buffer, reused.
    buffer: Vec<u8>,
    /// The stamp of the last static world → NED transform written.
    pub(super) last_static_transform_ns: Option<u64>,
}

impl McapFile {
    /// Creates `path`, with `attachments` (name, bytes: e.g. the config the flight ran with)
    /// and a `voliro` metadata record.
    pub fn create(
        path: &Path,
        attachments: &[(String, Vec<u8>)],
        metadata: BTreeMap<String, String>,
    ) -> Result<Self, WriteError> {
        let file = File::create(path).map_err(|source| WriteError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // The fastest level, on the recorder's own thread: a recorder takes as little CPU
            // from the stack as it can (JSON still shrinks ~3×).
            .compression_level(1)
            .compression_threads(0)
            .chunk_size(Some(CHUNK_SIZE_BYTES))
            .profile("")
            .library(format!("voliro {}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))?;
        writer.write_metadata(&mcap::records::Metadata {
            name: "voliro".into(),
            metadata,
        })?;
        for (name, data) in attachments {
            writer.attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: name.clone(),
                media_type: "application/toml".into(),
                data: Cow::Borrowed(data),
            })?;
        }
        let mut file = Self {
            writer,
            channels: HashMap::new(),
            sequences: HashMap::new(),
            last_flush: Instant::now(),
            buffer: Vec::with_capacity(4096),
            last_static_transform_ns: None,
        };
        file.flush()?;
        Ok(file)
    }

    /// The id of the channel `topic` with the schema `schema_name`, added on first use.
    pub fn channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema: impl FnOnce() -> Value,
    ) -> Result<u16, WriteError> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let schema_id = self.writer.add_schema(
            schema_name,
            "jsonschema",
            &serde_json::to_vec_pretty(&schema())?,
        )?;
        let id = self
            .writer
            .add_channel(schema_id, topic, "json", &BTreeMap::new())?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    /// Writes one JSON message on channel `id`.
    pub fn write_json(
        &mut self,
        id: u16,
        log_time_ns: u64,
        publish_time_ns: u64,
        message: &Value,
    ) -> Result<(), WriteError> {
        self.write_bytes(
            id,
            log_time_ns,
            publish_time_ns,
            &serde_json::to_vec(message)?,
        )
    }

    /// Writes one message's bytes on channel `id`.
    pub fn write_bytes(
        &mut self,
        id: u16,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), WriteError> {
        let sequence = self.sequences.entry(id).or_insert(0);
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: *sequence,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        *sequence = sequence.wrapping_add(1);
        self.writer.write_to_known_channel(&header, data)?;
        Ok(())
    }

    /// Writes a bus message of `bus_topic` (logged at its publication stamp), and what is
    /// derived from it.
    pub fn write_bus<T: Recordable>(
        &mut self,
        bus_topic: &str,
        message: &T,
    ) -> Result<(), WriteError> {
        let id = self.channel(&channel_topic(bus_topic), T::SCHEMA_NAME, || {
            schema_document::<T>(T::SCHEMA_NAME, T::DESCRIPTION)
        })?;
        let stamp_ns = message.header().stamp_ns;
        let mut bytes = std::mem::take(&mut self.buffer);
        bytes.clear();
        message.write_json(&mut bytes);
        let written = self.write_bytes(id, stamp_ns, stamp_ns, &bytes);
        self.buffer = bytes;
        written?;
        message.write_derived(self)
    }

    /// Writes the open chunk out if it has waited [`FLUSH_PERIOD`].
    pub fn flush_if_due(&mut self) -> Result<(), WriteError> {
        if self.last_flush.elapsed() >= FLUSH_PERIOD {
            self.flush()?;
        }
        Ok(())
    }

    /// Finishes the open chunk and hands it to the OS: from here on it survives the process.
    pub fn flush(&mut self) -> Result<(), WriteError> {
        self.writer.flush()?;
        self.last_flush = Instant::now();
        Ok(())
    }

    /// Writes the summary (indexes, statistics) and the footer.
    pub fn finish(mut self) -> Result<(), WriteError> {
        self.writer.finish()?;
        Ok(())
    }
}
