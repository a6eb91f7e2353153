//! Recording from the bus as it flies. The recorder reads its own subscriber queues (iceoryx2's
//! safe overflow: a publisher never waits for a subscriber). It empties them often into a
//! backlog in memory (a copy of each sample: cheap), and encodes from the backlog in between
//! (JSON and zstd: the expensive part). A backlog past [`BACKLOG_LIMIT`] drops its oldest
//! samples, counted, as does a queue that overflowed before it was emptied (a sequence gap): a
//! recorder that falls behind loses samples, never the stack's time.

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

/// Samples of one topic waiting to be encoded, at most, for `voliro record`: 10 s at 1 kHz.
pub const BACKLOG_LIMIT: usize = 10_000;
/// The same for `voliro sim --log`: a lockstep flight runs several times faster than real
/// time, faster than the encoder on a loaded machine, and its recording must be whole; the
/// backlog is written out after the flight. 10 minutes at 1 kHz (about 2.5 kB a cycle).
pub const SIM_BACKLOG_LIMIT: usize = 600_000;

/// Messages encoded from one topic's backlog before the queues are emptied again.
const ENCODE_BATCH: usize = 64;

trait Tap {
    /// Empties the subscriber queue into the backlog.
    fn take(&mut self) -> Result<(), BusError>;
    /// Encodes up to `max` messages of the backlog; returns how many.
    fn encode(&mut self, file: &mut McapFile, max: usize) -> Result<usize, WriteError>;
    fn backlog(&self) -> usize;
    fn set_backlog_limit(&mut self, limit: usize);
    fn count(&self) -> TopicCount;
}

struct TypedTap<T: Recordable> {
    topic: &'static str,
    subscriber: Subscriber<T>,
    backlog: std::collections::VecDeque<T>,
    messages: u64,
    /// Samples dropped from a full backlog.
    backlog_dropped: u64,
    backlog_limit: usize,
}

impl<T: Recordable> Tap for TypedTap<T> {
    fn take(&mut self) -> Result<(), BusError> {
        let backlog = &mut self.backlog;
        let dropped = &mut self.backlog_dropped;
        let limit = self.backlog_limit;
        self.subscriber.receive_each(|m| {
            if backlog.len() >= limit {
                backlog.pop_front();
                *dropped += 1;
            }
            backlog.push_back(*m);
        })?;
        Ok(())
    }

    fn encode(&mut self, file: &mut McapFile, max: usize) -> Result<usize, WriteError> {
        let n = self.backlog.len().min(max);
        for m in self.backlog.drain(..n) {
            file.write_bus(self.topic, &m)?;
        }
        self.messages += n as u64;
        Ok(n)
    }

    fn backlog(&self) -> usize {
        self.backlog.len()
    }

    fn set_backlog_limit(&mut self, limit: usize) {
        self.backlog_limit = limit.max(1);
    }

    fn count(&self) -> TopicCount {
        TopicCount {
            topic: self.topic.to_string(),
            messages: self.messages,
            dropped: self.subscriber.lost() + self.subscriber.rejected() + self.backlog_dropped,
        }
    }
}

fn tap<T: Recordable + 'static>(topic: Topic<T>, bus: &Bus) -> Result<Box<dyn Tap>, BusError> {
    Ok(Box::new(TypedTap {
        topic: topic.name,
        subscriber: bus.subscriber(topic, QUEUE_DEPTH.min(topic.qos.subscriber_max_buffer_size))?,
        backlog: Default::default(),
        messages: 0,
        backlog_dropped: 0,
        backlog_limit: BACKLOG_LIMIT,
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

    /// Empties the queues into the backlog, then encodes a batch of each topic's backlog; hands
    /// the open chunk to the OS when it is due. Returns the backlog left. Call it often: every
    /// few ms.
    pub fn step(&mut self) -> anyhow::Result<usize> {
        for tap in &mut self.taps {
            tap.take()?;
        }
        for tap in &mut self.taps {
            tap.encode(&mut self.file, ENCODE_BATCH)?;
        }
        self.file.flush_if_due()?;
        Ok(self.taps.iter().map(|t| t.backlog()).sum())
    }

    /// Steps until the queues and the backlog are empty.
    pub fn drain(&mut self) -> anyhow::Result<()> {
        while self.step()? > 0 {}
        Ok(())
    }

    /// Each topic's backlog limit (default [`BACKLOG_LIMIT`]).
    pub fn set_backlog_limit(&mut self, limit: usize) {
        self.taps
            .iter_mut()
            .for_each(|t| t.set_backlog_limit(limit));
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

/// The file `voliro sim --log` records into.
pub const FLIGHT_MCAP: &str = "flight.mcap";

/// `voliro sim --log DIR`'s recording into `DIR/flight.mcap`: a recorder on a thread and a
/// node of its own, so that encoding never delays the flight's own recorder (the CSVs).
pub struct SimRecording {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: std::thread::JoinHandle<anyhow::Result<RecordingSummary>>,
}

/// Starts the recording of every recordable topic, with the config the flight runs with
/// attached, once its subscribers exist; none without `--log`.
pub fn for_sim(
    args: &ServiceArgs,
    options: &crate::sim::SimOptions,
    config_dir: &Path,
) -> anyhow::Result<Option<SimRecording>> {
    use std::sync::atomic::{AtomicBool, Ordering};
    let Some(dir) = &options.log_dir else {
        return Ok(None);
    };
    let mut metadata = BTreeMap::new();
    metadata.insert("scenario".into(), options.scenario.clone());
    if let Some(seed) = options.seed {
        metadata.insert("seed".into(), seed.to_string());
    }
    let path = dir.join(FLIGHT_MCAP);
    let (args, config_dir) = (args.clone(), config_dir.to_path_buf());
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let stopping = stop.clone();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), String>>();
    let thread = std::thread::Builder::new()
        .name("mcap-recorder".into())
        .spawn(move || {
            let opened = Bus::open("voliro-mcap", &args).map_err(anyhow::Error::from).and_then(
                |bus| {
                    let recorder = LiveRecorder::open(
                        &bus,
                        &super::RECORDABLE_TOPICS,
                        &path,
                        Some(&config_dir),
                        metadata,
                    )?;
                    Ok((bus, recorder))
                },
            );
            let (_bus, mut recorder) = match opened {
                Ok(mut opened) => {
                    opened.1.set_backlog_limit(SIM_BACKLOG_LIMIT);
                    let _ = ready_tx.send(Ok(()));
                    opened
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(format!("{e:#}")));
                    return Err(e);
                }
            };
            while !stopping.load(Ordering::Relaxed) {
                if recorder.step()? == 0 {
                    std::thread::sleep(std::time::Duration::from_millis(2));
                }
            }
            let summary = recorder.finish()?;
            for t in summary.topics.iter().filter(|t| t.dropped > 0) {
                tracing::warn!(topic = %t.topic, dropped = t.dropped, recorded = t.messages, file = %summary.path, "the MCAP recorder fell behind and dropped samples");
            }
            Ok(summary)
        })?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(Some(SimRecording { stop, thread })),
        Ok(Err(e)) => anyhow::bail!("cannot record flight.mcap: {e}"),
        Err(_) => anyhow::bail!("the MCAP recorder's thread ended at start"),
    }
}

impl SimRecording {
    /// Records what the queues still hold (call after the flight), closes the file.
    pub fn finish(self) -> anyhow::Result<RecordingSummary> {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.thread
            .join()
            .map_err(|_| anyhow::anyhow!("the MCAP recorder's thread panicked"))?
    }
}
