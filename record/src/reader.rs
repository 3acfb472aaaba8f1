//! Reading a recording front to back, also one that was cut.
//!
//! [`RecordingReader`] streams the file (nothing is loaded whole) with the
//! mcap crate's linear reader, which checks each chunk's CRC before handing
//! out its records: a chunk cut by a SIGKILL or a full disk (its header
//! still the writer's placeholder, its data short) yields nothing, and the
//! reader ends there with [`End::Truncated`], saying at which byte and why.
//! Everything before it (schemas, channels, messages, metadata) is read.
//! [`repair`] writes what could be read into a new, complete file.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use layoutd_ipc::Topic;
use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use thiserror::Error;

use crate::raw::{parse_raw_topic, Message, RawError};
use crate::writer::{SchemaDef, SessionWriter, WriteError, WriterOptions};

/// Reading failures.
#[derive(Debug, Error)]
pub enum ReadError {
    /// The file cannot be opened or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// File.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not an MCAP file at all (no magic at the start).
    #[error("{}: not an MCAP file: {reason}", path.display())]
    NotMcap {
        /// File.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A raw layoutd message does not decode.
    #[error("{}: message {index} on {topic}: {source}", path.display())]
    Raw {
        /// File.
        path: PathBuf,
        /// 0-based index of the message in the file.
        index: u64,
        /// Its topic.
        topic: String,
        /// Why.
        source: RawError,
    },
    /// Writing the repaired file failed.
    #[error(transparent)]
    Write(#[from] WriteError),
}

/// How the file ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum End {
    /// Not at the end yet.
    Reading,
    /// Complete: the footer and end magic were read.
    Complete,
    /// Cut (a SIGKILL, a full disk) or damaged: nothing from `at_byte` on
    /// could be read.
    Truncated {
        /// Bytes of the file before the first unreadable record (a chunk's
        /// worth of slack: the reader buffers).
        at_byte: u64,
        /// The file's length.
        file_len: u64,
        /// What the reader found.
        reason: String,
    },
}

/// One record, owned.
#[derive(Debug, Clone, PartialEq)]
pub enum Item {
    /// A schema.
    Schema {
        /// Id.
        id: u16,
        /// Schema.
        schema: SchemaDef,
    },
    /// A channel.
    Channel {
        /// Id.
        id: u16,
        /// Its schema's id (0: none).
        schema_id: u16,
        /// Topic.
        topic: String,
        /// Message encoding.
        encoding: String,
    },
    /// A message.
    Message {
        /// Channel id.
        channel_id: u16,
        /// Log time (Unix ns).
        log_time: u64,
        /// Publish time (the raw monotonic stamp for layoutd's channels).
        publish_time: u64,
        /// Data.
        data: Vec<u8>,
    },
    /// A metadata record.
    Metadata {
        /// Name.
        name: String,
        /// Its map.
        map: BTreeMap<String, String>,
    },
}

/// A raw layoutd message read back.
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    /// Log time (Unix ns).
    pub log_time: u64,
    /// The message.
    pub message: Message,
}

/// Streams a recording.
pub struct RecordingReader {
    path: PathBuf,
    file: File,
    file_len: u64,
    fed: u64,
    reader: LinearReader,
    end: End,
    channels: HashMap<u16, (String, Option<Topic>)>,
    schemas: HashMap<u16, SchemaDef>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    messages: u64,
    counts: BTreeMap<String, u64>,
}

impl RecordingReader {
    /// Opens a recording.
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let io = |source| ReadError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut file = File::open(path).map_err(io)?;
        let file_len = file.metadata().map_err(io)?.len();
        let mut magic = [0u8; 8];
        let n = file.read(&mut magic).map_err(io)?;
        if n < magic.len() || magic != *mcap::MAGIC {
            return Err(ReadError::NotMcap {
                path: path.to_path_buf(),
                reason: format!(
                    "the first {n} bytes are {:02x?}, an MCAP file starts with {:02x?}",
                    &magic[..n],
                    mcap::MAGIC
                ),
            });
        }
        let reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_skip_start_magic(true)
                .with_validate_chunk_crcs(true)
                .with_prevalidate_chunk_crcs(true),
        );
        Ok(Self {
            path: path.to_path_buf(),
            file,
            file_len,
            fed: 8,
            reader,
            end: End::Reading,
            channels: HashMap::new(),
            schemas: HashMap::new(),
            metadata: Vec::new(),
            messages: 0,
            counts: BTreeMap::new(),
        })
    }

    /// How the file ended (after reading to the end).
    pub fn end(&self) -> &End {
        &self.end
    }

    /// The metadata records read so far.
    pub fn metadata(&self) -> &[(String, BTreeMap<String, String>)] {
        &self.metadata
    }

    /// The first metadata record of this name read so far.
    pub fn metadata_named(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, m)| m)
    }

    /// Messages read so far per topic.
    pub fn counts(&self) -> &BTreeMap<String, u64> {
        &self.counts
    }

    /// The topic of a channel id.
    pub fn topic_of(&self, channel_id: u16) -> Option<&str> {
        self.channels.get(&channel_id).map(|(t, _)| t.as_str())
    }

    /// The next record of any kind; `None` at the end (see [`Self::end`]).
    pub fn next_item(&mut self) -> Result<Option<Item>, ReadError> {
        if self.end != End::Reading {
            return Ok(None);
        }
        loop {
            let Some(event) = self.reader.next_event() else {
                self.end = End::Complete;
                return Ok(None);
            };
            let event = match event {
                Ok(e) => e,
                Err(e) => {
                    self.end = End::Truncated {
                        at_byte: self.fed,
                        file_len: self.file_len,
                        reason: e.to_string(),
                    };
                    return Ok(None);
                }
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let buf = self.reader.insert(need);
                    let n = self.file.read(buf).map_err(|source| ReadError::Io {
                        path: self.path.clone(),
                        source,
                    })?;
                    self.fed += n as u64;
                    self.reader.notify_read(n);
                }
                LinearReadEvent::Record { opcode, data } => {
                    let record = match mcap::parse_record(opcode, data) {
                        Ok(r) => r,
                        Err(e) => {
                            self.end = End::Truncated {
                                at_byte: self.fed,
                                file_len: self.file_len,
                                reason: format!("record 0x{opcode:02x}: {e}"),
                            };
                            return Ok(None);
                        }
                    };
                    let item = match record {
                        Record::Schema { header, data } => {
                            let s = SchemaDef {
                                name: header.name.clone(),
                                encoding: header.encoding.clone(),
                                data: std::borrow::Cow::Owned(data.into_owned()),
                            };
                            self.schemas.insert(header.id, s.clone());
                            Item::Schema {
                                id: header.id,
                                schema: s,
                            }
                        }
                        Record::Channel(c) => {
                            self.channels
                                .insert(c.id, (c.topic.clone(), parse_raw_topic(&c.topic)));
                            Item::Channel {
                                id: c.id,
                                schema_id: c.schema_id,
                                topic: c.topic,
                                encoding: c.message_encoding,
                            }
                        }
                        Record::Message { header, data } => {
                            self.messages += 1;
                            if let Some((t, _)) = self.channels.get(&header.channel_id) {
                                *self.counts.entry(t.clone()).or_insert(0) += 1;
                            }
                            Item::Message {
                                channel_id: header.channel_id,
                                log_time: header.log_time,
                                publish_time: header.publish_time,
                                data: data.into_owned(),
                            }
                        }
                        Record::Metadata(m) => {
                            self.metadata.push((m.name.clone(), m.metadata.clone()));
                            Item::Metadata {
                                name: m.name,
                                map: m.metadata,
                            }
                        }
                        _ => continue,
                    };
                    return Ok(Some(item));
                }
            }
        }
    }

    /// The next raw layoutd message (the other channels are skipped), in
    /// file order (the order the recorder received them in).
    pub fn next_message(&mut self) -> Result<Option<Recorded>, ReadError> {
        while let Some(item) = self.next_item()? {
            let Item::Message {
                channel_id,
                log_time,
                data,
                ..
            } = item
            else {
                continue;
            };
            let Some((name, Some(topic))) = self.channels.get(&channel_id) else {
                continue;
            };
            let message = Message::decode(*topic, &data).map_err(|source| ReadError::Raw {
                path: self.path.clone(),
                index: self.messages - 1,
                topic: name.clone(),
                source,
            })?;
            return Ok(Some(Recorded { log_time, message }));
        }
        Ok(None)
    }

    /// The schema of an id read so far.
    pub fn schema(&self, id: u16) -> Option<&SchemaDef> {
        self.schemas.get(&id)
    }
}

impl Iterator for RecordingReader {
    type Item = Result<Recorded, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_message().transpose()
    }
}

/// What [`repair`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct RepairReport {
    /// Messages copied.
    pub messages: u64,
    /// Per topic.
    pub counts: BTreeMap<String, u64>,
    /// How the input ended.
    pub input_end: End,
}

/// Copies every readable record of `input` (a cut recording) into a new,
/// complete file `output` (with indexes and a summary).
pub fn repair(input: &Path, output: &Path) -> Result<RepairReport, ReadError> {
    let mut r = RecordingReader::open(input)?;
    let mut w = SessionWriter::create(output, WriterOptions::default())?;
    let mut channels: HashMap<u16, (String, SchemaDef, String)> = HashMap::new();
    let mut schemas: HashMap<u16, SchemaDef> = HashMap::new();
    let mut messages = 0;
    while let Some(item) = r.next_item()? {
        match item {
            Item::Schema { id, schema } => {
                schemas.insert(id, schema);
            }
            Item::Channel {
                id,
                schema_id,
                topic,
                encoding,
            } => {
                let s = schemas.get(&schema_id).cloned().unwrap_or(SchemaDef {
                    name: String::new(),
                    encoding: String::new(),
                    data: std::borrow::Cow::Borrowed(&[]),
                });
                channels.insert(id, (topic, s, encoding));
            }
            Item::Message {
                channel_id,
                log_time,
                publish_time,
                data,
            } => {
                if let Some((topic, schema, encoding)) = channels.get(&channel_id) {
                    w.write(topic, schema, encoding, &data, log_time, publish_time)?;
                    messages += 1;
                }
            }
            Item::Metadata { name, map } => w.metadata(&name, map)?,
        }
    }
    let counts = w.counts().clone();
    w.finish()?;
    Ok(RepairReport {
        messages,
        counts,
        input_end: r.end().clone(),
    })
}
