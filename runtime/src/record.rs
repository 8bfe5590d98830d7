//! MCAP recording and replay of every topic.
//!
//! [`Recorder`] is a [`MessageSink`]: attached to an executor it writes every published message into
//! an MCAP file, one channel per topic, the message being the raw little-endian bytes of its
//! `#[repr(C)]` [`Stamped`] layout (schema name = [`Payload::SCHEMA`], schema and message encoding
//! [`ENCODING`]). Chunks end only at cycle boundaries, every `flush_every` cycles, and each flush
//! reaches the OS, so a crash leaves a file readable up to the last complete chunk.
//!
//! [`Replayer`] iterates a recording back in file order, checking every chunk against its CRC, and
//! stops at the first damaged record, so a truncated file yields every message of its complete
//! chunks (and, since chunks are uncompressed and the `mcap` reader streams them record by record,
//! the whole messages of the cut chunk as well), and a corrupt chunk is reported as corruption
//! ([`Replayer::corruption`], [`find_corrupt_chunk`]: which chunk, which topics) rather than
//! replayed as if its bytes had been recorded.
//!
//! Extra channels ([`Recorder::add_extra_channel`], e.g. Foxglove's JSON schemas written by the
//! command line) can sit next to the raw ones, so a run opens in Foxglove; the raw channels stay the
//! bit-exact record and [`Replayer::digest`] reads only them. Run configuration goes into MCAP
//! metadata records ([`Recorder::write_metadata`], read back with [`read_metadata`]).
//!
//! The recorder allocates (the `mcap` writer buffers chunks and keeps per-channel statistics); it is
//! an I/O sink outside the stages' zero-allocation contract.

use crate::executor::{Digest, MessageSink, SinkError};
use crate::message::{Payload, SizeMismatch, Stamped};
use crate::stage::Cycle;
use crate::topics::TopicInfo;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;
use std::sync::Arc;

/// Schema and message encoding of the raw channels.
pub const ENCODING: &str = "sang-repr-c-le";
/// MCAP profile written into the header.
pub const PROFILE: &str = "sang";

/// Recording or replay failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// File I/O.
    #[error("recording {path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// The MCAP library reported an error (a damaged or truncated record when reading).
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
    /// A topic index the recorder was not built with.
    #[error("topic index {0} unknown to the recorder")]
    UnknownTopic(usize),
    /// A recorded topic missing from the topic table it is read against.
    #[error("recorded topic `{0}` is not in the topic table")]
    UnexpectedTopic(String),
    /// A recorded message does not decode as the requested type.
    #[error("topic `{topic}`: schema `{found}` where `{expected}` was expected")]
    SchemaMismatch {
        /// Topic.
        topic: String,
        /// Schema in the file.
        found: String,
        /// Schema of the requested type.
        expected: &'static str,
    },
    /// A recorded message has the wrong size for its type.
    #[error("topic `{topic}`: {source}")]
    Size {
        /// Topic.
        topic: String,
        /// Cause.
        source: SizeMismatch,
    },
}

/// A channel added with [`Recorder::add_extra_channel`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExtraChannel(u16);

/// Writes published messages into an MCAP file.
pub struct Recorder<W: Write + Seek> {
    writer: mcap::Writer<W>,
    topics: &'static [TopicInfo],
    channels: Vec<u16>,
    flush_every: u64,
    current_cycle: Option<u64>,
    cycles_in_chunk: u64,
    sequence: u32,
    messages: u64,
    last_error: Option<String>,
}

impl<W: Write + Seek> core::fmt::Debug for Recorder<W> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Recorder")
            .field("messages", &self.messages)
            .field("flush_every", &self.flush_every)
            .field("last_error", &self.last_error)
            .finish_non_exhaustive()
    }
}

impl Recorder<BufWriter<File>> {
    /// Creates (truncates) `path` and records `topics` into it, flushing a chunk every `flush_every`
    /// cycles (at least 1).
    pub fn create(
        path: impl AsRef<Path>,
        topics: &'static [TopicInfo],
        flush_every: u64,
    ) -> Result<Self, RecordError> {
        let path = path.as_ref();
        let file = File::create(path)
            .map_err(|source| RecordError::Io { path: path.display().to_string(), source })?;
        Self::new(BufWriter::new(file), topics, flush_every)
    }
}

impl<W: Write + Seek> Recorder<W> {
    /// Records `topics` into `w` (see [`Recorder::create`]).
    pub fn new(w: W, topics: &'static [TopicInfo], flush_every: u64) -> Result<Self, RecordError> {
        let mut writer = mcap::WriteOptions::new()
            .profile(PROFILE)
            .compression(None)
            // Chunks end where we flush (cycle boundaries), not at a size.
            .chunk_size(None)
            .create(w)?;
        let mut channels = Vec::with_capacity(topics.len());
        for t in topics {
            let layout = format!(
                "{}: repr(C), little-endian, {} bytes: Header (32 bytes) + payload",
                t.schema, t.size
            );
            let schema = writer.add_schema(t.schema, ENCODING, layout.as_bytes())?;
            let mut meta = BTreeMap::new();
            meta.insert("size".to_owned(), t.size.to_string());
            channels.push(writer.add_channel(schema, t.name, ENCODING, &meta)?);
        }
        Ok(Self {
            writer,
            topics,
            channels,
            flush_every: flush_every.max(1),
            current_cycle: None,
            cycles_in_chunk: 0,
            sequence: 0,
            messages: 0,
            last_error: None,
        })
    }

    /// Writes one message of topic index `topic` (into the recorder's topic table) for `cycle`.
    pub fn write(&mut self, topic: usize, cycle: Cycle, bytes: &[u8]) -> Result<(), RecordError> {
        let channel_id = *self.channels.get(topic).ok_or(RecordError::UnknownTopic(topic))?;
        if self.current_cycle != Some(cycle.k) {
            if self.current_cycle.is_some() {
                self.cycles_in_chunk += 1;
            }
            if self.cycles_in_chunk >= self.flush_every {
                self.writer.flush()?;
                self.cycles_in_chunk = 0;
            }
            self.current_cycle = Some(cycle.k);
        }
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: cycle.t_ns,
            publish_time: cycle.t_ns,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write_to_known_channel(&header, bytes)?;
        self.messages += 1;
        Ok(())
    }

    /// Adds a channel outside the raw topic table (another schema and message encoding, e.g.
    /// `jsonschema` / `json` for Foxglove), written with [`Recorder::write_extra`].
    pub fn add_extra_channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_encoding: &str,
        schema: &[u8],
        message_encoding: &str,
    ) -> Result<ExtraChannel, RecordError> {
        let schema_id = self.writer.add_schema(schema_name, schema_encoding, schema)?;
        let id = self.writer.add_channel(schema_id, topic, message_encoding, &BTreeMap::new())?;
        Ok(ExtraChannel(id))
    }

    /// Writes one message on an extra channel at time `t_ns`. Call it between the raw messages of
    /// the cycle it belongs to, so chunks still end at cycle boundaries.
    pub fn write_extra(&mut self, channel: ExtraChannel, t_ns: u64, bytes: &[u8]) -> Result<(), RecordError> {
        let header = mcap::records::MessageHeader {
            channel_id: channel.0,
            sequence: self.sequence,
            log_time: t_ns,
            publish_time: t_ns,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write_to_known_channel(&header, bytes)?;
        Ok(())
    }

    /// Writes a metadata record `name` (e.g. the run's configuration).
    pub fn write_metadata(
        &mut self,
        name: &str,
        values: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        self.writer.write_metadata(&mcap::records::Metadata { name: name.to_owned(), metadata: values })?;
        Ok(())
    }

    /// Writes a typed message (see [`Recorder::write`]).
    pub fn write_message<T: Payload>(
        &mut self,
        topic: usize,
        cycle: Cycle,
        msg: &Stamped<T>,
    ) -> Result<(), RecordError> {
        self.write(topic, cycle, msg.as_bytes())
    }

    /// Ends the current chunk and pushes it to the OS.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.writer.flush()?;
        self.cycles_in_chunk = 0;
        Ok(())
    }

    /// Messages written.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// The last error met while used as a [`MessageSink`].
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    /// Writes the summary and footer and returns the underlying writer.
    pub fn finish(mut self) -> Result<W, RecordError> {
        self.writer.finish()?;
        Ok(self.writer.into_inner())
    }
}

impl<W: Write + Seek> MessageSink for Recorder<W> {
    fn on_message(&mut self, topic: &TopicInfo, cycle: Cycle, bytes: &[u8]) -> Result<(), SinkError> {
        let Some(i) = self.topics.iter().position(|t| t.name == topic.name) else {
            self.last_error = Some(format!("topic {} not recorded", topic.name));
            return Err(SinkError("topic not in the recorder's table"));
        };
        self.write(i, cycle, bytes).map_err(|e| {
            self.last_error = Some(e.to_string());
            SinkError("mcap write failed")
        })
    }
}

/// One message read back from a recording.
#[derive(Debug, Clone)]
pub struct RecordedMessage {
    channel: Arc<mcap::Channel<'static>>,
    /// Sequence number in the recording.
    pub sequence: u32,
    /// Log time, ns (the cycle's time).
    pub log_time: u64,
    /// Raw bytes.
    pub data: Cow<'static, [u8]>,
}

impl RecordedMessage {
    /// Topic name.
    pub fn topic(&self) -> &str {
        &self.channel.topic
    }
    /// Whether the message is on a raw channel (a [`Stamped`] layout, [`ENCODING`]), not an extra one.
    pub fn is_raw(&self) -> bool {
        self.channel.message_encoding == ENCODING
    }
    /// Schema name (empty when the channel has none).
    pub fn schema(&self) -> &str {
        self.channel.schema.as_ref().map_or("", |s| s.name.as_str())
    }
    /// Decodes the message as `Stamped<T>`, checking the schema name and size.
    pub fn decode<T: Payload>(&self) -> Result<Stamped<T>, RecordError> {
        if self.schema() != T::SCHEMA {
            return Err(RecordError::SchemaMismatch {
                topic: self.topic().to_owned(),
                found: self.schema().to_owned(),
                expected: T::SCHEMA,
            });
        }
        Stamped::from_bytes(&self.data)
            .map_err(|source| RecordError::Size { topic: self.topic().to_owned(), source })
    }
}

/// Reads a recording's messages in file order.
pub struct Replayer<'a> {
    stream: Option<mcap::MessageStream<'a>>,
    error: Option<RecordError>,
}

impl core::fmt::Debug for Replayer<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Replayer").field("error", &self.error).finish_non_exhaustive()
    }
}

impl<'a> Replayer<'a> {
    /// Reads the MCAP bytes `buf` (e.g. from [`read_file`]), checking chunk CRCs.
    pub fn new(buf: &'a [u8]) -> Result<Self, RecordError> {
        let options = mcap::read::Options::ValidateChunkCrcs.into();
        Ok(Self { stream: Some(mcap::MessageStream::new_with_options(buf, options)?), error: None })
    }

    /// Whether iteration stopped at a chunk whose bytes fail its CRC (corruption, as opposed to a
    /// file that merely ends early).
    pub fn corruption(&self) -> bool {
        matches!(self.error, Some(RecordError::Mcap(mcap::McapError::BadChunkCrc { .. })))
    }

    /// Why iteration stopped early, if it did (a truncated or damaged file): the messages yielded
    /// before are everything in the complete chunks.
    pub fn error(&self) -> Option<&RecordError> {
        self.error.as_ref()
    }

    /// Folds every raw message into a [`Digest`] exactly as the executor does when it publishes, given
    /// the executor's topic table (extra channels are skipped). Check [`Replayer::error`] afterwards to
    /// know whether the whole file was read.
    pub fn digest(&mut self, topics: &[TopicInfo]) -> Result<Digest, RecordError> {
        let mut d = Digest::default();
        for m in self.by_ref().filter(RecordedMessage::is_raw) {
            let i = topics
                .iter()
                .position(|t| t.name == m.topic())
                .ok_or_else(|| RecordError::UnexpectedTopic(m.topic().to_owned()))?;
            d.add(i as u16, &m.data);
        }
        Ok(d)
    }
}

impl Iterator for Replayer<'_> {
    type Item = RecordedMessage;

    /// The next message; `None` at the end or at the first damaged record (see [`Replayer::error`]).
    fn next(&mut self) -> Option<RecordedMessage> {
        let stream = self.stream.as_mut()?;
        match stream.next() {
            Some(Ok(m)) => Some(RecordedMessage {
                channel: m.channel,
                sequence: m.sequence,
                log_time: m.log_time,
                data: m.data,
            }),
            Some(Err(e)) => {
                self.error = Some(RecordError::Mcap(e));
                self.stream = None;
                None
            }
            None => {
                self.stream = None;
                None
            }
        }
    }
}

/// A metadata record: its name and key-value pairs.
pub type MetadataRecord = (String, BTreeMap<String, String>);

/// The metadata records of an MCAP buffer, in file order, read record by record from the start (so
/// a truncated file still gives the metadata written before the cut; a damaged record ends the scan).
pub fn read_metadata(buf: &[u8]) -> Result<Vec<MetadataRecord>, RecordError> {
    let mut out = Vec::new();
    for r in mcap::read::LinearReader::new(buf)? {
        match r {
            Ok(mcap::records::Record::Metadata(m)) => out.push((m.name, m.metadata)),
            Ok(_) => {}
            Err(_) => break,
        }
    }
    Ok(out)
}

/// A chunk whose bytes do not match their CRC.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CorruptChunk {
    /// Chunk number in file order, from 0.
    pub index: usize,
    /// Messages in the chunks before it (all intact): what a reader may trust. The `mcap` reader
    /// checks a chunk's CRC only after yielding its messages, so a reader stops after these.
    pub messages_before: usize,
    /// Topics of the messages the chunk's records name (as far as they still parse).
    pub topics: Vec<String>,
}

impl core::fmt::Display for CorruptChunk {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "chunk {} fails its CRC", self.index)?;
        if !self.topics.is_empty() {
            write!(f, "; it holds {}", self.topics.join(", "))?;
        }
        Ok(())
    }
}

/// The first chunk of `buf` whose bytes fail the CRC the writer stored, with the topics its
/// messages belong to. `None` when every complete chunk checks out. Reads records one by one, so a
/// truncated tail just ends the scan. The mcap reader reports a bad CRC but not where or what the
/// chunk held: this walks the chunk records itself for that.
pub fn find_corrupt_chunk(buf: &[u8]) -> Option<CorruptChunk> {
    use mcap::records::Record;
    let mut topics_by_channel: BTreeMap<u16, String> = BTreeMap::new();
    let mut index = 0;
    let mut messages_before = 0;
    for record in mcap::read::LinearReader::new(buf).ok()? {
        let Ok(record) = record else { break };
        match record {
            Record::Channel(c) => {
                topics_by_channel.insert(c.id, c.topic);
            }
            Record::Chunk { header, data } => {
                let mut inner = Vec::new();
                for r in mcap::read::LinearReader::sans_magic(&data) {
                    match r {
                        Ok(Record::Channel(c)) => {
                            topics_by_channel.insert(c.id, c.topic);
                        }
                        Ok(Record::Message { header, .. }) => inner.push(header.channel_id),
                        Ok(_) => {}
                        Err(_) => break,
                    }
                }
                // The recorder writes uncompressed chunks; a CRC of 0 means none was stored.
                let corrupt = header.compression.is_empty()
                    && header.uncompressed_crc != 0
                    && crc32fast::hash(&data) != header.uncompressed_crc;
                if corrupt {
                    let mut topics: Vec<String> =
                        inner.iter().filter_map(|id| topics_by_channel.get(id).cloned()).collect();
                    topics.sort();
                    topics.dedup();
                    return Some(CorruptChunk { index, messages_before, topics });
                }
                index += 1;
                messages_before += inner.len();
            }
            _ => {}
        }
    }
    None
}

/// Reads a whole file into memory.
pub fn read_file(path: impl AsRef<Path>) -> Result<Vec<u8>, RecordError> {
    let path = path.as_ref();
    std::fs::read(path).map_err(|source| RecordError::Io { path: path.display().to_string(), source })
}
