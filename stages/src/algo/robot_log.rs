//! MCAP robot logs: reading the messages of chosen topics out of a file's bytes, and writing channels of ROS 2
//! messages (CDR, see [`super::ros`]) into a new file. Pure: bytes in, bytes out.
//!
//! Reading goes through the summary section when the file has one: only the chunks whose message index lists a
//! wanted channel are decompressed, so one small topic of a large log costs its own chunks. A file without a
//! summary (or with a damaged one) is read front to back.

use mcap::{Compression, McapError, WriteOptions};
use std::collections::{BTreeMap, BTreeSet};

/// One message of a wanted topic.
#[derive(Clone, Debug, PartialEq)]
pub struct Message {
    pub topic: String,
    /// The schema's name (e.g. `sensor_msgs/msg/JointState`), empty when the channel has none.
    pub schema: String,
    /// The channel's message encoding (`cdr`, `json`, …).
    pub encoding: String,
    /// Log time (ns since the epoch).
    pub log_time: u64,
    /// Byte offset of the chunk that holds the message (none for messages outside chunks or read without an index).
    pub chunk_offset: Option<u64>,
    pub data: Vec<u8>,
}

impl Message {
    /// Where the message is, for error messages: its log time and, when known, its chunk's offset.
    pub fn place(&self) -> String {
        match self.chunk_offset {
            Some(at) => format!("message at log time {} ns (in the chunk at byte {at})", self.log_time),
            None => format!("message at log time {} ns", self.log_time),
        }
    }
}

/// Why a log does not read.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LogError {
    #[error("not an MCAP file: {0}")]
    NotMcap(String),
    #[error("the file is damaged or cut short: {0}")]
    Damaged(String),
    #[error("no topic `{missing}` in the log; it has: {}", if .present.is_empty() { "no topics".to_owned() } else { .present.join(", ") })]
    NoTopic { missing: String, present: Vec<String> },
}

fn classify(e: &McapError, bytes: &[u8]) -> LogError {
    match e {
        McapError::BadMagic => LogError::NotMcap("it does not start with the MCAP magic bytes".into()),
        other => LogError::Damaged(match locate_damage(bytes) {
            Some(at) => format!("{other}; {at}"),
            None => other.to_string(),
        }),
    }
}

/// The name of a top-level record's opcode, as the MCAP specification names it.
fn record_name(op: u8) -> &'static str {
    match op {
        0x01 => "header",
        0x02 => "footer",
        0x03 => "schema",
        0x04 => "channel",
        0x05 => "message",
        0x06 => "chunk",
        0x07 => "message index",
        0x08 => "chunk index",
        0x09 => "attachment",
        0x0A => "attachment index",
        0x0B => "statistics",
        0x0C => "metadata",
        0x0D => "metadata index",
        0x0E => "summary offset",
        0x0F => "data end",
        _ => "unknown",
    }
}

/// Walks the top-level records (opcode, 8-byte length, body) and says where the framing breaks: a record that
/// runs past the end of the file, or an end without footer and closing magic. `None` when the framing is whole
/// (the damage is then inside a record).
fn locate_damage(bytes: &[u8]) -> Option<String> {
    let mut at = 8usize;
    while at < bytes.len() {
        let Some(head) = bytes.get(at..at + 9) else {
            return Some(format!("the file ends inside the record header at byte {at}"));
        };
        let op = head[0];
        let len = u64::from_le_bytes(head[1..9].try_into().unwrap_or([0; 8]));
        let left = (bytes.len() - at - 9) as u64;
        if len > left {
            return Some(format!(
                "the {} record at byte {at} is {len} bytes long, but the file ends {left} bytes after its header",
                record_name(op)
            ));
        }
        at += 9 + len as usize;
        if op == 0x02 {
            return (bytes.get(at..) != Some(mcap::MAGIC))
                .then(|| format!("the footer ends at byte {at} without the closing magic bytes"));
        }
    }
    Some(format!("the file ends at byte {at} without a footer (cut short while recording?)"))
}

/// The messages of `topics` in the log, in log-time order per topic (file order among equal times); every
/// topic must be present.
pub fn read(bytes: &[u8], topics: &BTreeSet<String>) -> Result<Vec<Message>, LogError> {
    if bytes.len() < 8 || &bytes[..8] != mcap::MAGIC {
        return Err(LogError::NotMcap("it does not start with the MCAP magic bytes".into()));
    }
    let summary = mcap::Summary::read(bytes).ok().flatten().filter(|s| !s.chunk_indexes.is_empty());
    let mut out = Vec::new();
    let present: BTreeSet<String> = if let Some(summary) = &summary {
        let wanted: BTreeSet<u16> =
            summary.channels.values().filter(|c| topics.contains(&c.topic)).map(|c| c.id).collect();
        for index in &summary.chunk_indexes {
            if !index.message_index_offsets.keys().any(|id| wanted.contains(id)) {
                continue;
            }
            let at = index.chunk_start_offset;
            let in_chunk = |e: McapError| LogError::Damaged(format!("the chunk at byte {at}: {e}"));
            for m in summary.stream_chunk(bytes, index).map_err(in_chunk)? {
                let m = m.map_err(in_chunk)?;
                if wanted.contains(&m.channel.id) {
                    out.push(owned(&m, Some(at)));
                }
            }
        }
        summary.channels.values().map(|c| c.topic.clone()).collect()
    } else {
        let mut present = BTreeSet::new();
        for m in mcap::MessageStream::new(bytes).map_err(|e| classify(&e, bytes))? {
            let m = m.map_err(|e| classify(&e, bytes))?;
            present.insert(m.channel.topic.clone());
            if topics.contains(&m.channel.topic) {
                out.push(owned(&m, None));
            }
        }
        present
    };
    if let Some(missing) = topics.iter().find(|t| !present.contains(*t)) {
        return Err(LogError::NoTopic { missing: missing.clone(), present: present.into_iter().collect() });
    }
    out.sort_by(|a, b| a.topic.cmp(&b.topic).then(a.log_time.cmp(&b.log_time)));
    Ok(out)
}

fn owned(m: &mcap::Message<'_>, chunk_offset: Option<u64>) -> Message {
    Message {
        topic: m.channel.topic.clone(),
        schema: m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
        encoding: m.channel.message_encoding.clone(),
        log_time: m.log_time,
        chunk_offset,
        data: m.data.to_vec(),
    }
}

/// How chunks are compressed when writing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Chunks {
    #[default]
    Zstd,
    Lz4,
    Uncompressed,
}

/// A channel to write: its topic, ROS 2 type and messages as (log time in ns, CDR bytes).
pub struct Channel {
    pub topic: String,
    pub kind: super::ros::MessageType,
    pub messages: Vec<(u64, Vec<u8>)>,
}

/// An MCAP file of `channels` (messages interleaved by log time), with a summary and indexes, written by `library`.
pub fn write(channels: &[Channel], chunks: Chunks, library: &str) -> Result<Vec<u8>, String> {
    let compression = match chunks {
        Chunks::Zstd => Some(Compression::Zstd),
        Chunks::Lz4 => Some(Compression::Lz4),
        Chunks::Uncompressed => None,
    };
    let mut w = WriteOptions::new()
        .compression(compression)
        .profile("ros2")
        .library(library)
        .create(std::io::Cursor::new(Vec::new()))
        .map_err(|e| e.to_string())?;
    let mut ids = Vec::new();
    for c in channels {
        let schema = w.add_schema(c.kind.name(), "ros2msg", c.kind.schema().as_bytes()).map_err(|e| e.to_string())?;
        ids.push(w.add_channel(schema, &c.topic, "cdr", &BTreeMap::new()).map_err(|e| e.to_string())?);
    }
    // Interleave by log time (channel order among equal times), as a recorder would have written them.
    let mut order: Vec<(u64, usize, usize)> = channels
        .iter()
        .enumerate()
        .flat_map(|(c, ch)| ch.messages.iter().enumerate().map(move |(i, (t, _))| (*t, c, i)))
        .collect();
    order.sort_unstable();
    let mut sequence = vec![0u32; channels.len()];
    for (t, c, i) in order {
        sequence[c] += 1;
        let header =
            mcap::records::MessageHeader { channel_id: ids[c], sequence: sequence[c], log_time: t, publish_time: t };
        w.write_to_known_channel(&header, &channels[c].messages[i].1).map_err(|e| e.to_string())?;
    }
    w.finish().map_err(|e| e.to_string())?;
    Ok(w.into_inner().into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::ros::{self, Header, MessageType, Pose, PoseStamped};

    fn poses(n: u64, every_ns: u64) -> Vec<(u64, Vec<u8>)> {
        (0..n)
            .map(|i| {
                let t = i * every_ns;
                let m = PoseStamped {
                    header: Header { stamp: t.cast_signed(), frame_id: "world".into() },
                    pose: Pose { position: [i as f64, 0.5, 0.0], orientation: [1.0, 0.0, 0.0, 0.0] },
                };
                (t, ros::encode_pose_stamped(&m))
            })
            .collect()
    }

    fn log(chunks: Chunks) -> Vec<u8> {
        let a = Channel { topic: "/fast".into(), kind: MessageType::PoseStamped, messages: poses(300, 10_000_000) };
        let b = Channel { topic: "/slow".into(), kind: MessageType::PoseStamped, messages: poses(30, 100_000_000) };
        write(&[a, b], chunks, "lfd test").unwrap()
    }

    #[test]
    fn both_compressions_and_none_read_back_what_was_written() {
        for chunks in [Chunks::Zstd, Chunks::Lz4, Chunks::Uncompressed] {
            let bytes = log(chunks);
            let m = read(&bytes, &["/slow".to_owned()].into()).unwrap();
            assert_eq!(m.len(), 30, "{chunks:?}");
            assert_eq!(m[3].schema, "geometry_msgs/msg/PoseStamped");
            assert_eq!(m[3].encoding, "cdr");
            assert_eq!(m[3].log_time, 300_000_000);
            assert_eq!(ros::decode_pose_stamped(&m[3].data).unwrap().pose.position[0], 3.0);
            let both = read(&bytes, &["/slow".to_owned(), "/fast".to_owned()].into()).unwrap();
            assert_eq!(both.len(), 330);
        }
    }

    #[test]
    fn the_chunk_index_skips_chunks_without_a_wanted_topic() {
        // Topic /a fills the first chunks, /b the later ones (small chunks, uncompressed); damage the last chunk's
        // messages: /a still reads, because its chunks are all the reader opens, and /b fails.
        let mut w = WriteOptions::new()
            .compression(None)
            .chunk_size(Some(2048))
            .create(std::io::Cursor::new(Vec::new()))
            .unwrap();
        let schema = w.add_schema("geometry_msgs/msg/PoseStamped", "ros2msg", b"").unwrap();
        let a = w.add_channel(schema, "/a", "cdr", &BTreeMap::new()).unwrap();
        let b = w.add_channel(schema, "/b", "cdr", &BTreeMap::new()).unwrap();
        for (c, t0) in [(a, 0u64), (b, 1_000_000)] {
            for (i, (t, data)) in poses(100, 1000).into_iter().enumerate() {
                let h = mcap::records::MessageHeader {
                    channel_id: c,
                    sequence: i as u32,
                    log_time: t0 + t,
                    publish_time: 0,
                };
                w.write_to_known_channel(&h, &data).unwrap();
            }
        }
        w.finish().unwrap();
        let mut bytes = w.into_inner().into_inner();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert!(summary.chunk_indexes.len() > 4, "{} chunks", summary.chunk_indexes.len());
        let last = summary.chunk_indexes.last().unwrap();
        assert!(!last.message_index_offsets.contains_key(&a));
        // Overwrite the middle of the last chunk's records with 0xff: its messages no longer parse.
        let (start, len) = (last.chunk_start_offset as usize, last.chunk_length as usize);
        for x in &mut bytes[start + len / 2..start + len / 2 + 64] {
            *x = 0xff;
        }
        assert_eq!(read(&bytes, &["/a".to_owned()].into()).unwrap().len(), 100);
        assert!(matches!(read(&bytes, &["/b".to_owned()].into()), Err(LogError::Damaged(_))));
    }

    #[test]
    fn bad_files_say_what_is_wrong() {
        assert!(matches!(read(b"PK\x03\x04 not a log", &BTreeSet::new()), Err(LogError::NotMcap(_))));
        let bytes = log(Chunks::Zstd);
        let e = read(&bytes, &["/joint_states".to_owned()].into()).unwrap_err();
        assert_eq!(e.to_string(), "no topic `/joint_states` in the log; it has: /fast, /slow");
        // Cut short: no summary to use, and the stream ends inside a record.
        let e = read(&bytes[..bytes.len() / 2], &["/slow".to_owned()].into()).unwrap_err();
        assert!(matches!(e, LogError::Damaged(_)), "{e}");
    }
}
