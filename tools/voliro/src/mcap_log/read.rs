//! Reading a recording back: every message of every channel, the attached config, and where
//! the file ends if it was cut (a recorder killed before it closed the file).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use anyhow::Context;
use mcap::records::Record;
use voliro_interfaces::Topic;

use super::{channel_topic, cycle_rank, Recordable};

/// One recorded message: its channel, its log time and its JSON bytes.
#[derive(Debug, Clone)]
pub struct RecordedMessage {
    pub topic: String,
    pub log_time_ns: u64,
    pub data: Vec<u8>,
}

/// A whole recording, in file order.
#[derive(Debug, Default)]
pub struct Recording {
    pub messages: Vec<RecordedMessage>,
    /// Attachments by name (`config/<file>.toml`).
    pub attachments: BTreeMap<String, Vec<u8>>,
    pub metadata: BTreeMap<String, String>,
    /// The file was cut (no footer, or a chunk cut short): why reading stopped. Every message
    /// before the cut is here.
    pub truncated: Option<String>,
}

impl Recording {
    /// Reads `path`, the messages up to a cut if it has one.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let bytes =
            std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
        Self::parse(&bytes).with_context(|| format!("{} is not an MCAP file", path.display()))
    }

    pub fn parse(bytes: &[u8]) -> anyhow::Result<Self> {
        let records = mcap::read::ChunkFlattener::new_with_options(
            bytes,
            mcap::read::Options::IgnoreEndMagic.into(),
        )?;
        let mut recording = Recording::default();
        let mut topics: HashMap<u16, String> = HashMap::new();
        let mut saw_footer = false;
        for record in records {
            let record = match record {
                Ok(r) => r,
                Err(e) => {
                    recording.truncated = Some(e.to_string());
                    break;
                }
            };
            match record {
                Record::Channel(channel) => {
                    topics.insert(channel.id, channel.topic);
                }
                Record::Message { header, data } => {
                    let topic = topics.get(&header.channel_id).with_context(|| {
                        format!("a message of the unknown channel {}", header.channel_id)
                    })?;
                    recording.messages.push(RecordedMessage {
                        topic: topic.clone(),
                        log_time_ns: header.log_time,
                        data: data.into_owned(),
                    });
                }
                Record::Attachment { header, data, .. } => {
                    recording.attachments.insert(header.name, data.into_owned());
                }
                Record::Metadata(m) if m.name == "voliro" => recording.metadata = m.metadata,
                Record::Footer(_) => saw_footer = true,
                _ => {}
            }
        }
        if !saw_footer && recording.truncated.is_none() {
            recording.truncated = Some("the file ends without its footer".into());
        }
        Ok(recording)
    }

    /// Every message of `topic`, decoded, in file order (which is arrival order per topic).
    pub fn decode<T: Recordable>(&self, topic: Topic<T>) -> anyhow::Result<Vec<T>> {
        let channel = channel_topic(topic.name);
        self.messages
            .iter()
            .filter(|m| m.topic == channel)
            .enumerate()
            .map(|(i, m)| {
                let value: serde_json::Value = serde_json::from_slice(&m.data)
                    .with_context(|| format!("{channel} message {i} is not JSON"))?;
                T::from_json(&value)
                    .map_err(|e| anyhow::anyhow!("{channel} message {i} ({}): {e}", T::SCHEMA_NAME))
            })
            .collect()
    }

    /// How many messages each channel holds.
    pub fn counts(&self) -> BTreeMap<String, usize> {
        let mut counts = BTreeMap::new();
        for m in &self.messages {
            *counts.entry(m.topic.clone()).or_insert(0) += 1;
        }
        counts
    }

    /// An attached config file (`estimator.toml`, ...), if the recording has it.
    pub fn config_file(&self, name: &str) -> Option<&[u8]> {
        self.attachments
            .get(&format!("config/{name}"))
            .map(Vec::as_slice)
    }

    /// The bus messages in the order a flight published them: by cycle, and within a cycle
    /// by the chain's order, each topic in its recorded order.
    pub fn in_cycle_order(&self) -> anyhow::Result<Vec<(&RecordedMessage, u64)>> {
        let mut out = Vec::new();
        for (index, m) in self.messages.iter().enumerate() {
            let Some(bus_topic) = m.topic.strip_prefix('/') else {
                continue;
            };
            if cycle_rank(bus_topic) >= super::RECORDABLE_TOPICS.len() {
                continue;
            }
            let value: serde_json::Value = serde_json::from_slice(&m.data)?;
            let cycle = value["header"]["cycle_stamp_ns"]
                .as_u64()
                .with_context(|| format!("{} message without a header", m.topic))?;
            out.push((m, cycle, cycle_rank(bus_topic), index));
        }
        out.sort_by_key(|&(_, cycle, rank, index)| (cycle, rank, index));
        Ok(out.into_iter().map(|(m, cycle, _, _)| (m, cycle)).collect())
    }
}
