//! Recording from the bus as it flies. The recorder reads its own subscriber queues (deep ones,
//! iceoryx2's safe overflow): a publisher never waits for it, and when it falls behind the
//! oldest samples are overwritten, which its subscribers count from the sequence gaps.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;
use voliro_interfaces::Topic;
use voliro_runtime::prelude::*;

use super::writer::{McapFile, WriteError};
use super::Recordable;

/// Samples a topic's queue holds between two drains: the most the stream QoS allows, several
/// seconds of flight at 1 kHz (status topics allow fewer, and are slower).
pub const QUEUE_DEPTH: usize = 4096;

/// What one topic's recording held and missed.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct TopicCount {
    pub topic: String,
    pub messages: u64,
    /// Samples the recorder missed (its queue overflowed) or refused (non-finite).
    pub dropped: u64,
}

/// The end of a recording: per topic, what it holds and what it dropped.
#[derive(Debug, Clone, Serialize)]
pub struct RecordingSummary {
    pub path: String,
    pub topics: Vec<TopicCount>,
}

impl RecordingSummary {
    pub fn dropped(&self) -> u64 {
        self.topics.iter().map(|t| t.dropped).sum()
    }
}

trait Tap {
    fn drain(&mut self, file: &mut McapFile) -> Result<(), anyhow::Error>;
    fn count(&self) -> TopicCount;
}

struct TypedTap<T: Recordable> {
    topic: &'static str,
    subscriber: Subscriber<T>,
    messages: u64,
}

impl<T: Recordable> Tap for TypedTap<T> {
    fn drain(&mut self, file: &mut McapFile) -> Result<(), anyhow::Error> {
        let mut failed: Option<WriteError> = None;
        let mut written = 0;
        let topic = self.topic;
        self.subscriber.receive_each(|m| {
            if failed.is_none() {
                match file.write_bus(topic, m) {
                    Ok(()) => written += 1,
                    Err(e) => failed = Some(e),
                }
            }
        })?;
        self.messages += written;
        match failed {
            Some(e) => Err(e.into()),
            None => Ok(()),
        }
    }

    fn count(&self) -> TopicCount {
        TopicCount {
            topic: self.topic.to_string(),
            messages: self.messages,
            dropped: self.subscriber.lost() + self.subscriber.rejected(),
        }
    }
}

fn tap<T: Recordable + 'static>(topic: Topic<T>, bus: &Bus) -> Result<Box<dyn Tap>, BusError> {
    Ok(Box::new(TypedTap {
        topic: topic.name,
        subscriber: bus.subscriber(topic, QUEUE_DEPTH.min(topic.qos.subscriber_max_buffer_size))?,
        messages: 0,
    }))
}

/// Records bus topics into an MCAP file. Subscribe (create it) before the stack publishes,
/// drain it often, finish it at the end.
pub struct LiveRecorder {
    path: String,
    file: McapFile,
    taps: Vec<Box<dyn Tap>>,
}

impl LiveRecorder {
    /// Subscribes to `topics` (names below the namespace, see
    /// [`super::RECORDABLE_TOPICS`]) and creates `path`, attaching every `*.toml` of
    /// `config_dir` (the config the flight runs with: `voliro replay` re-runs a process with
    /// it).
    pub fn open(
        bus: &Bus,
        topics: &[&str],
        path: &Path,
        config_dir: Option<&Path>,
        metadata: BTreeMap<String, String>,
    ) -> anyhow::Result<Self> {
        let mut taps = Vec::new();
        for name in topics {
            let made = crate::with_recordable_type!(*name, tap(bus))
                .ok_or_else(|| anyhow::anyhow!("`{name}` is not a recordable topic"))?;
            taps.push(made?);
        }
        let mut attachments = Vec::new();
        if let Some(dir) = config_dir {
            attachments = config_attachments(dir)?;
        }
        let mut metadata = metadata;
        metadata.insert("namespace".into(), bus.namespace().to_string());
        metadata.insert(
            "interface_version".into(),
            voliro_interfaces::INTERFACE_VERSION.to_string(),
        );
        let file = McapFile::create(path, &attachments, metadata)?;
        Ok(Self {
            path: path.display().to_string(),
            file,
            taps,
        })
    }

    /// Writes everything the queues hold; hands the open chunk to the OS when it is due.
    pub fn drain(&mut self) -> anyhow::Result<()> {
        for tap in &mut self.taps {
            tap.drain(&mut self.file)?;
        }
        self.file.flush_if_due()?;
        Ok(())
    }

    /// What each topic holds and dropped so far.
    pub fn counts(&self) -> Vec<TopicCount> {
        self.taps.iter().map(|t| t.count()).collect()
    }

    /// Drains the queues a last time and closes the file (summary and footer).
    pub fn finish(mut self) -> anyhow::Result<RecordingSummary> {
        self.drain()?;
        let topics = self.counts();
        self.file.finish()?;
        Ok(RecordingSummary {
            path: self.path,
            topics,
        })
    }
}

/// Every `*.toml` of `dir` as `config/<name>` (scenarios under `config/scenarios/`).
fn config_attachments(dir: &Path) -> anyhow::Result<Vec<(String, Vec<u8>)>> {
    let mut out = Vec::new();
    for sub in ["", "scenarios"] {
        let folder = dir.join(sub);
        let Ok(entries) = std::fs::read_dir(&folder) else {
            continue;
        };
        let mut paths: Vec<_> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        paths.sort();
        for path in paths {
            let name = path.file_name().expect("a file").to_string_lossy();
            let key = if sub.is_empty() {
                format!("config/{name}")
            } else {
                format!("config/{sub}/{name}")
            };
            let data =
                std::fs::read(&path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            out.push((key, data));
        }
    }
    Ok(out)
}

/// `voliro sim --log DIR`: a recorder of every recordable topic into `DIR/flight.mcap`, with
/// the config the flight runs with attached; none without `--log`.
pub fn for_sim(
    bus: &Bus,
    options: &crate::sim::SimOptions,
    config_dir: &Path,
) -> anyhow::Result<Option<LiveRecorder>> {
    let Some(dir) = &options.log_dir else {
        return Ok(None);
    };
    let mut metadata = BTreeMap::new();
    metadata.insert("scenario".into(), options.scenario.clone());
    if let Some(seed) = options.seed {
        metadata.insert("seed".into(), seed.to_string());
    }
    let path = dir.join(FLIGHT_MCAP);
    LiveRecorder::open(
        bus,
        &super::RECORDABLE_TOPICS,
        &path,
        Some(config_dir),
        metadata,
    )
    .map(Some)
}

/// The file `voliro sim --log` records into.
pub const FLIGHT_MCAP: &str = "flight.mcap";

/// Closes a `voliro sim` recording; samples it dropped are reported (the CSVs come from the
/// flight's own recorder, which has its own checks).
pub fn finish_for_sim(recorder: LiveRecorder) -> anyhow::Result<RecordingSummary> {
    let summary = recorder.finish()?;
    for t in summary.topics.iter().filter(|t| t.dropped > 0) {
        tracing::warn!(topic = %t.topic, dropped = t.dropped, recorded = t.messages, file = %summary.path, "the MCAP recorder fell behind and dropped samples");
    }
    Ok(summary)
}
