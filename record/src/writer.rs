//! The recorder's MCAP writer.
//!
//! Chunked (zstd), with message and chunk indexes and a summary when the
//! file is finished. Log times are Unix nanoseconds: the message's
//! CLOCK_MONOTONIC stamp plus the monotonic-to-Unix offset
//! (docs/design.md §4.1), which the caller takes from the daemon's latest
//! pose or status; the publish time keeps the raw monotonic stamp.
//!
//! **Crash safety.** The mcap crate writes a chunk's bytes to the file as it
//! fills and patches the chunk's header when it closes it; a chunk cut by a
//! SIGKILL or a full disk fails its length or CRC and the reader
//! ([`crate::reader`]) stops before it, keeping every earlier chunk. So that
//! little is lost, a chunk is closed when it reaches `chunk_size` and at the
//! latest `flush_interval` after it was started ([`SessionWriter::tick`]).
//!
//! **Splitting.** With `split_size`, a file that has reached it is finished
//! and the next part opened (`rec.mcap`, `rec.1.mcap`, `rec.2.mcap`, ...);
//! every part carries the metadata records, so each is a recording of its own.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, McapError, WriteOptions, Writer};
use thiserror::Error;

use crate::raw::{raw_schema, raw_topic, Message};

/// Writer failures.
#[derive(Debug, Error)]
pub enum WriteError {
    /// The file cannot be created.
    #[error("{}: cannot create: {source}", path.display())]
    Create {
        /// File.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Writing failed (a full disk: the chunks closed so far stay readable).
    #[error("{}: writing failed after {bytes} bytes: {source} (the chunks written so far stay readable; `layoutctl record --repair` makes the file complete)", path.display())]
    Write {
        /// File.
        path: PathBuf,
        /// Bytes of the file written before.
        bytes: u64,
        /// Why.
        source: McapError,
    },
}

/// How to write.
#[derive(Debug, Clone, PartialEq)]
pub struct WriterOptions {
    /// Close a chunk at this many uncompressed bytes.
    pub chunk_size: u64,
    /// Close a chunk at the latest this long after it started.
    pub flush_interval: Duration,
    /// zstd (true) or no compression.
    pub compress: bool,
    /// Finish the file and open the next part beyond this many bytes.
    pub split_size: Option<u64>,
    /// The MCAP profile field.
    pub profile: String,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            chunk_size: 4 << 20,
            flush_interval: Duration::from_secs(1),
            compress: true,
            split_size: None,
            profile: String::new(),
        }
    }
}

/// A schema for a channel: name, encoding, data.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SchemaDef {
    /// Schema name (e.g. `foxglove.PointCloud`).
    pub name: String,
    /// Schema encoding (`protobuf`, `jsonschema`, ...).
    pub encoding: String,
    /// Schema data.
    pub data: Cow<'static, [u8]>,
}

/// Counts per topic of what was written.
pub type Counts = BTreeMap<String, u64>;

struct Part {
    path: PathBuf,
    writer: Writer<Counting>,
    len: Arc<AtomicU64>,
    channels: HashMap<String, u16>,
    schemas: HashMap<String, u16>,
    chunk_started: Option<Instant>,
}

/// Writes one session (possibly split into parts).
pub struct SessionWriter {
    base: PathBuf,
    options: WriterOptions,
    part: Option<Part>,
    parts: Vec<PathBuf>,
    metadata: Vec<Metadata>,
    sequences: HashMap<String, u32>,
    counts: Counts,
    scratch: Vec<u8>,
}

fn part_path(base: &Path, n: usize) -> PathBuf {
    if n == 0 {
        return base.to_path_buf();
    }
    let stem = base
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = base
        .extension()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "mcap".into());
    base.with_file_name(format!("{stem}.{n}.{ext}"))
}

impl SessionWriter {
    /// Creates `path` (the first part).
    pub fn create(path: &Path, options: WriterOptions) -> Result<Self, WriteError> {
        let mut w = Self {
            base: path.to_path_buf(),
            options,
            part: None,
            parts: Vec::new(),
            metadata: Vec::new(),
            sequences: HashMap::new(),
            counts: Counts::new(),
            scratch: Vec::new(),
        };
        w.open_part()?;
        Ok(w)
    }

    fn open_part(&mut self) -> Result<(), WriteError> {
        let path = part_path(&self.base, self.parts.len());
        let file = File::create(&path).map_err(|source| WriteError::Create {
            path: path.clone(),
            source,
        })?;
        let opts = WriteOptions::new()
            .compression(self.options.compress.then_some(Compression::Zstd))
            .chunk_size(Some(self.options.chunk_size))
            .profile(self.options.profile.clone())
            .library(format!("layoutd-record {}", env!("CARGO_PKG_VERSION")));
        let len = Arc::new(AtomicU64::new(0));
        let writer = opts
            .create(Counting {
                inner: BufWriter::with_capacity(1 << 20, file),
                pos: 0,
                len: Arc::clone(&len),
            })
            .map_err(|source| WriteError::Write {
                path: path.clone(),
                bytes: 0,
                source,
            })?;
        self.parts.push(path.clone());
        let mut part = Part {
            path,
            writer,
            len,
            channels: HashMap::new(),
            schemas: HashMap::new(),
            chunk_started: None,
        };
        for m in &self.metadata {
            part.writer
                .write_metadata(m)
                .map_err(|source| WriteError::Write {
                    path: part.path.clone(),
                    bytes: 0,
                    source,
                })?;
        }
        self.part = Some(part);
        Ok(())
    }

    /// The parts written so far (the current one last).
    pub fn parts(&self) -> &[PathBuf] {
        &self.parts
    }

    /// Messages written per topic.
    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    fn err(part: &mut Part, source: McapError) -> WriteError {
        let bytes = part.writer_position();
        WriteError::Write {
            path: part.path.clone(),
            bytes,
            source,
        }
    }

    /// Adds a metadata record (to this part and every later one).
    pub fn metadata(
        &mut self,
        name: &str,
        map: BTreeMap<String, String>,
    ) -> Result<(), WriteError> {
        let m = Metadata {
            name: name.to_string(),
            metadata: map,
        };
        if let Some(part) = self.part.as_mut() {
            part.writer
                .write_metadata(&m)
                .map_err(|e| Self::err(part, e))?;
            part.chunk_started = None;
        }
        self.metadata.push(m);
        Ok(())
    }

    /// Writes a raw layoutd message on `/layoutd/<topic>` with log time
    /// `log_time_ns` (Unix ns) and the raw stamp as publish time.
    pub fn write_raw(&mut self, msg: &Message, log_time_ns: u64) -> Result<(), WriteError> {
        let topic = msg.topic();
        let name = raw_topic(topic);
        let mut data = std::mem::take(&mut self.scratch);
        data.clear();
        msg.encode(&mut data);
        let (sname, senc, sdata) = raw_schema(topic);
        let schema = SchemaDef {
            name: sname,
            encoding: senc.to_string(),
            data: Cow::Owned(sdata.into_bytes()),
        };
        let r = self.write(
            &name,
            &schema,
            crate::raw::RAW_ENCODING,
            &data,
            log_time_ns,
            msg.stamp_ns(),
        );
        self.scratch = data;
        r
    }

    /// Writes a message on `topic` (the channel and its schema are created
    /// at the first message).
    pub fn write(
        &mut self,
        topic: &str,
        schema: &SchemaDef,
        message_encoding: &str,
        data: &[u8],
        log_time_ns: u64,
        publish_time_ns: u64,
    ) -> Result<(), WriteError> {
        self.maybe_split()?;
        let Some(part) = self.part.as_mut() else {
            return Ok(());
        };
        let channel_id = match part.channels.get(topic) {
            Some(id) => *id,
            None => {
                let schema_id = match part.schemas.get(&schema.name) {
                    Some(id) => *id,
                    None if schema.name.is_empty() => 0,
                    None => {
                        let id = part
                            .writer
                            .add_schema(&schema.name, &schema.encoding, &schema.data)
                            .map_err(|e| Self::err(part, e))?;
                        part.schemas.insert(schema.name.clone(), id);
                        id
                    }
                };
                let id = part
                    .writer
                    .add_channel(schema_id, topic, message_encoding, &BTreeMap::new())
                    .map_err(|e| Self::err(part, e))?;
                part.channels.insert(topic.to_string(), id);
                id
            }
        };
        let seq = self.sequences.entry(topic.to_string()).or_insert(0);
        let header = MessageHeader {
            channel_id,
            sequence: *seq,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        *seq = seq.wrapping_add(1);
        part.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| Self::err(part, e))?;
        if part.chunk_started.is_none() {
            part.chunk_started = Some(Instant::now());
        }
        *self.counts.entry(topic.to_string()).or_insert(0) += 1;
        Ok(())
    }

    /// Closes the open chunk when it is older than the flush interval (call
    /// it now and then, also when nothing arrives).
    pub fn tick(&mut self) -> Result<(), WriteError> {
        let interval = self.options.flush_interval;
        if let Some(part) = self.part.as_mut() {
            if part.chunk_started.is_some_and(|t| t.elapsed() >= interval) {
                part.writer.flush().map_err(|e| Self::err(part, e))?;
                part.chunk_started = None;
            }
        }
        Ok(())
    }

    fn maybe_split(&mut self) -> Result<(), WriteError> {
        let Some(limit) = self.options.split_size else {
            return Ok(());
        };
        let full = self
            .part
            .as_mut()
            .is_some_and(|p| p.writer_position() >= limit);
        if full {
            self.finish_part()?;
            self.open_part()?;
        }
        Ok(())
    }

    fn finish_part(&mut self) -> Result<(), WriteError> {
        if let Some(mut part) = self.part.take() {
            part.writer.finish().map_err(|e| Self::err(&mut part, e))?;
            let mut inner = part.writer.into_inner();
            inner.flush().map_err(|e| Self::err_io(&part.path, e))?;
            if let Ok(f) = inner.inner.into_inner() {
                // The data on disk before the recorder says it is done.
                let _ = f.sync_all();
            }
        }
        Ok(())
    }

    fn err_io(path: &Path, e: std::io::Error) -> WriteError {
        WriteError::Write {
            path: path.to_path_buf(),
            bytes: 0,
            source: McapError::Io(e),
        }
    }

    /// Finishes the last part (summary, footer); returns the parts.
    pub fn finish(mut self) -> Result<Vec<PathBuf>, WriteError> {
        self.finish_part()?;
        Ok(self.parts)
    }
}

impl Part {
    fn writer_position(&mut self) -> u64 {
        self.len.load(Ordering::Relaxed)
    }
}

/// The file under the MCAP writer, counting how long it is (the mcap writer
/// does not say): for splitting and for the error's byte count.
struct Counting {
    inner: BufWriter<File>,
    pos: u64,
    len: Arc<AtomicU64>,
}

impl Write for Counting {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.pos += n as u64;
        self.len.fetch_max(self.pos, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl Seek for Counting {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        self.pos = self.inner.seek(to)?;
        Ok(self.pos)
    }
}
