//! `layoutctl record --out F.mcap`: records the daemon's and the drivers'
//! services into an MCAP file (`layoutd_record`), beside their Foxglove
//! views; `layoutctl record --repair F.mcap` makes a cut recording complete.
//!
//! Two threads: the receiver sleeps in one WaitSet on every selected
//! subscriber, copies each sample out of shared memory at once (so the
//! publishers' buffers are freed; a publisher never waits for a subscriber
//! anyway, iceoryx2 drops a slow subscriber's oldest sample) and hands it
//! to the writer thread over a bounded queue. The writer encodes (JPEG,
//! protobuf) and writes. Nothing waits on the writer: when its queue is
//! full the message is dropped and counted. Samples lost in shared memory
//! (the subscriber's buffer overflowed) show as gaps in the scans' and
//! frames' sequence numbers and the poses' keyframe ids, and are counted
//! too. The counts are printed at the end and written into the file's
//! `layoutd.summary` metadata.
//!
//! `--frames keyframes` (the default) keeps the last few frames and writes
//! the one nearest a pose's stamp when the pose arrives: the frames the
//! daemon paired with its keyframes. `all` writes every frame, `none` none.
//!
//! SIGINT/SIGTERM (iceoryx2's termination handling, through the WaitSet)
//! end the receiver; the writer drains its queue and finishes the file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::time::{Duration, Instant};

use anyhow::Context;
use iceoryx2::prelude::CallbackProgression;
use iceoryx2::waitset::WaitSetRunResult;
use layoutd_ipc::transport::{Ipc, IpcOptions, SignalHandlingMode};
use layoutd_ipc::{monotonic_now_ns, Topic, SCHEMA_VERSION};
use layoutd_record::foxglove::{FoxgloveEncoder, FoxgloveOptions, Intrinsics};
use layoutd_record::live::{FrameHold, Subscriptions};
use layoutd_record::{meta, Message, SessionWriter, WriterOptions};

use super::{diagnose, GlobalArgs, Target};

/// Which frames to record.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FramesMode {
    /// No frames.
    None,
    /// The frames nearest each keyframe's pose.
    Keyframes,
    /// Every frame.
    All,
}

/// Arguments of `layoutctl record`.
#[derive(Debug, Clone, clap::Args)]
pub struct RecordArgs {
    /// The MCAP file to write (with --repair: the repaired file, default
    /// F.repaired.mcap).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Topics to record, comma-separated (scan, frame, pose, layout,
    /// alignment, labels; default all).
    #[arg(long, value_delimiter = ',', value_parser = parse_topic)]
    pub topics: Option<Vec<Topic>>,
    /// Which frames to record.
    #[arg(long, value_enum, default_value_t = FramesMode::Keyframes)]
    pub frames: FramesMode,
    /// Start a new part (F.1.mcap, F.2.mcap, ...) beyond this many bytes.
    #[arg(long)]
    pub split_size: Option<u64>,
    /// Stop after this many seconds.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Width of the Foxglove JPEG images, px (0: the frames' own size).
    #[arg(long, default_value_t = 640)]
    pub image_width: u32,
    /// JPEG quality of the Foxglove images, 1-100.
    #[arg(long, default_value_t = 80)]
    pub jpeg_quality: u8,
    /// Raw layoutd channels only (no Foxglove channels).
    #[arg(long)]
    pub raw_only: bool,
    /// Close a chunk at the latest after this many seconds (what a SIGKILL
    /// can lose).
    #[arg(long, default_value_t = 1.0)]
    pub flush_interval: f64,
    /// Messages the writer may have waiting before the receiver drops.
    #[arg(long, default_value_t = 256)]
    pub queue: usize,
    /// Rewrite the readable part of a cut recording (SIGKILL, full disk) as
    /// a complete file, then exit.
    #[arg(long, value_name = "F", conflicts_with_all = ["topics", "duration", "split_size"])]
    pub repair: Option<PathBuf>,
}

fn parse_topic(s: &str) -> Result<Topic, String> {
    Topic::parse(s).ok_or_else(|| {
        let all: Vec<&str> = Topic::ALL.iter().map(|t| t.as_str()).collect();
        format!("unknown topic {s:?}; one of {}", all.join(", "))
    })
}

/// Runs `layoutctl record`.
pub fn run(global: &GlobalArgs, args: &RecordArgs) -> anyhow::Result<ExitCode> {
    if let Some(input) = &args.repair {
        return repair(input, args.out.as_deref());
    }
    let Some(out) = args.out.clone() else {
        anyhow::bail!("record: --out F.mcap is required (or --repair F)");
    };
    let target = global.target()?;
    let (config_path, config_source) = global.config_file();
    let (config, config_text) = match &config_path {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading the config {}", p.display()))?;
            let cfg = layoutd_config::load_file(p).map_err(|e| anyhow::anyhow!("{e}"))?;
            (cfg, Some(text))
        }
        None => (layoutd_config::Config::default(), None),
    };
    let duration = match args.duration {
        Some(d) if d.is_finite() && d > 0.0 => Some(Duration::from_secs_f64(d)),
        Some(d) => anyhow::bail!("--duration must be a positive number of seconds, got {d}"),
        None => None,
    };
    if !(args.flush_interval.is_finite() && args.flush_interval > 0.0) {
        anyhow::bail!(
            "--flush-interval must be a positive number of seconds, got {}",
            args.flush_interval
        );
    }
    if args.split_size == Some(0) {
        anyhow::bail!("--split-size must be a positive number of bytes");
    }
    let topics: Vec<Topic> = args.topics.clone().unwrap_or_else(|| Topic::ALL.to_vec());

    let mut writer = SessionWriter::create(
        &out,
        WriterOptions {
            flush_interval: Duration::from_secs_f64(args.flush_interval),
            split_size: args.split_size,
            profile: String::new(),
            ..WriterOptions::default()
        },
    )?;
    let own_offset = layoutd_ipc::mono_to_unix_ns();
    writer.metadata(
        meta::VERSIONS,
        BTreeMap::from([
            ("layoutd".into(), env!("CARGO_PKG_VERSION").into()),
            ("schema".into(), SCHEMA_VERSION.to_string()),
            ("recorder".into(), "layoutctl record".into()),
            ("root".into(), target.root.clone()),
            (
                "topics".into(),
                topics
                    .iter()
                    .map(|t| t.as_str())
                    .collect::<Vec<_>>()
                    .join(","),
            ),
            ("frames".into(), format!("{:?}", args.frames).to_lowercase()),
            (
                "command".into(),
                std::env::args().collect::<Vec<_>>().join(" "),
            ),
        ]),
    )?;
    let mut cfg_meta = BTreeMap::from([("source".to_string(), config_source.clone())]);
    if let (Some(p), Some(t)) = (&config_path, &config_text) {
        cfg_meta.insert("path".into(), p.display().to_string());
        cfg_meta.insert("text".into(), t.clone());
    }
    writer.metadata(meta::CONFIG, cfg_meta)?;
    writer.metadata(
        meta::CLOCK,
        BTreeMap::from([
            ("mono_to_unix_ns".into(), own_offset.to_string()),
            ("source".into(), "recorder".into()),
        ]),
    )?;
    let state_path = config.daemon.state_dir.join("state.json");
    match std::fs::read_to_string(&state_path) {
        Ok(json) => writer.metadata(
            meta::STATE,
            BTreeMap::from([
                ("path".into(), state_path.display().to_string()),
                ("json".into(), json),
            ]),
        )?,
        Err(e) => tracing::info!(
            "no state file recorded ({}: {e}): the daemon starts without a prior",
            state_path.display()
        ),
    }

    let i = config.daemon.intrinsics;
    let encoder = (!args.raw_only).then(|| {
        FoxgloveEncoder::new(FoxgloveOptions {
            image_width: (args.image_width > 0).then_some(args.image_width),
            jpeg_quality: args.jpeg_quality,
            intrinsics: Some(Intrinsics {
                fx: i.fx,
                fy: i.fy,
                cx: i.cx,
                cy: i.cy,
                skew: i.skew,
                width: i.width,
                height: i.height,
            }),
        })
    });

    let (tx, rx) = sync_channel::<ToWriter>(args.queue.max(1));
    let frames_mode = args.frames;
    let writer_thread = std::thread::Builder::new()
        .name("record-writer".into())
        .spawn(move || write_loop(writer, encoder, frames_mode, own_offset, rx))
        .context("starting the writer thread")?;
    let received = receive_loop(&target, &topics, args.frames, duration, &tx, &out);
    if let Ok(c) = &received {
        // Blocking: the writer drains its queue first.
        let _ = tx.send(ToWriter::Summary(c.summary()));
    }
    drop(tx);
    let written = writer_thread
        .join()
        .map_err(|_| anyhow::anyhow!("the writer thread panicked"))?;
    let mut counts = received?;
    let (parts, written_counts) = written?;
    counts.written = written_counts;
    counts.print(&parts);
    Ok(ExitCode::SUCCESS)
}

fn repair(input: &Path, out: Option<&Path>) -> anyhow::Result<ExitCode> {
    let out = out.map(Path::to_path_buf).unwrap_or_else(|| {
        let stem = input
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        input.with_file_name(format!("{stem}.repaired.mcap"))
    });
    let report = layoutd_record::repair(input, &out)?;
    match &report.input_end {
        layoutd_record::End::Truncated {
            at_byte,
            file_len,
            reason,
        } => eprintln!(
            "layoutctl: {}: cut after byte {at_byte} of {file_len} ({reason}); the chunks before it kept",
            input.display()
        ),
        _ => eprintln!("layoutctl: {}: was complete", input.display()),
    }
    println!("{}: {} messages recovered", out.display(), report.messages);
    for (t, n) in &report.counts {
        println!("  {t}: {n}");
    }
    Ok(ExitCode::SUCCESS)
}

/// What the receiver hands the writer.
enum ToWriter {
    /// A message (boxed: the queue holds pointers, not the largest message).
    Message(Box<Incoming>),
    /// The receiver's counts at the end (the `layoutd.summary` metadata).
    Summary(BTreeMap<String, String>),
}

/// A message copied out of shared memory, with when it arrived.
struct Incoming {
    message: Message,
    received_ns: u64,
}

/// What the receiver counted.
#[derive(Debug, Default)]
struct Counts {
    received: BTreeMap<&'static str, u64>,
    /// Dropped because the writer's queue was full.
    queue_drops: BTreeMap<&'static str, u64>,
    /// Missing sequence numbers / keyframe ids (lost in shared memory).
    gaps: BTreeMap<&'static str, u64>,
    written: BTreeMap<String, u64>,
}

impl Counts {
    fn summary(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        for (t, n) in &self.received {
            m.insert(format!("{t}.received"), n.to_string());
        }
        for (t, n) in &self.queue_drops {
            m.insert(format!("{t}.dropped_writer_behind"), n.to_string());
        }
        for (t, n) in &self.gaps {
            m.insert(format!("{t}.missed_gaps"), n.to_string());
        }
        m
    }

    fn print(&self, parts: &[PathBuf]) {
        let names: Vec<String> = parts.iter().map(|p| p.display().to_string()).collect();
        println!("recorded {}", names.join(", "));
        for (t, n) in &self.received {
            println!(
                "  {t}: {n} received, {} dropped (writer behind), {} missed (gaps)",
                self.queue_drops.get(t).copied().unwrap_or(0),
                self.gaps.get(t).copied().unwrap_or(0)
            );
        }
        let total: u64 = self.written.values().sum();
        println!(
            "  {total} messages written on {} channels",
            self.written.len()
        );
    }
}

/// Tracks gaps in a counter that should advance by one.
#[derive(Default)]
struct Gaps {
    last: BTreeMap<&'static str, u64>,
}

impl Gaps {
    fn see(&mut self, topic: &'static str, n: u64) -> u64 {
        let gap = match self.last.get(topic) {
            Some(&l) if n > l + 1 => n - l - 1,
            _ => 0,
        };
        self.last.insert(topic, n);
        gap
    }
}

fn receive_loop(
    target: &Target,
    topics: &[Topic],
    frames: FramesMode,
    duration: Option<Duration>,
    tx: &SyncSender<ToWriter>,
    out: &Path,
) -> anyhow::Result<Counts> {
    let options = IpcOptions::new("layoutctl-record")
        .iceoryx2_config(target.iceoryx2_config.as_deref())
        .signal_handling(SignalHandlingMode::HandleTerminationRequests);
    let ipc =
        Ipc::open_with(&target.root, &options).map_err(|e| diagnose::open_error(target, e))?;
    let subs = Subscriptions::open(&ipc, topics, frames != FramesMode::None)?;
    let waitset = ipc.waitset()?;
    let listeners = subs.listeners();
    let mut guards = Vec::new();
    for l in &listeners {
        guards.push(
            waitset
                .attach_notification(*l)
                .map_err(|e| anyhow::anyhow!("cannot attach a listener to the WaitSet: {e:?}"))?,
        );
    }
    eprintln!(
        "layoutctl: recording {} under {} into {} (Ctrl-C to stop)",
        topics
            .iter()
            .map(|t| t.as_str())
            .collect::<Vec<_>>()
            .join(","),
        target.root,
        out.display()
    );
    let mut counts = Counts::default();
    let mut gaps = Gaps::default();
    let started = Instant::now();
    let send = |counts: &mut Counts, message: Message| {
        let topic = message.topic().as_str();
        *counts.received.entry(topic).or_insert(0) += 1;
        let incoming = Incoming {
            message,
            received_ns: monotonic_now_ns(),
        };
        match tx.try_send(ToWriter::Message(Box::new(incoming))) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) => {
                *counts.queue_drops.entry(topic).or_insert(0) += 1;
                true
            }
            Err(TrySendError::Disconnected(_)) => false,
        }
    };
    let mut drain = |counts: &mut Counts| -> anyhow::Result<bool> {
        Ok(subs.drain(|message| {
            let seen = match &message {
                Message::Scan { header, .. } => Some(("scan", header.sequence)),
                Message::Frame { header, .. } => Some(("frame", header.sequence)),
                Message::Pose(p) => Some(("pose", p.keyframe_id)),
                _ => None,
            };
            if let Some((topic, n)) = seen {
                *counts.gaps.entry(topic).or_insert(0) += gaps.see(topic, n);
            }
            send(counts, message)
        })?)
    };
    loop {
        let timeout = match duration {
            Some(d) => {
                let left = d.saturating_sub(started.elapsed());
                if left.is_zero() {
                    break;
                }
                left.min(Duration::from_millis(200))
            }
            None => Duration::from_millis(200),
        };
        let r = waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
            .map_err(|e| anyhow::anyhow!("waiting for messages: {e:?}"))?;
        if matches!(
            r,
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
        ) {
            break;
        }
        if !drain(&mut counts)? {
            // The writer stopped (an error it reports when joined).
            break;
        }
    }
    // What arrived before the signal is in the file too.
    let _ = drain(&mut counts)?;
    drop(guards);
    Ok(counts)
}
type WriteResult = anyhow::Result<(Vec<PathBuf>, BTreeMap<String, u64>)>;

fn write_loop(
    mut w: SessionWriter,
    encoder: Option<FoxgloveEncoder>,
    frames: FramesMode,
    own_offset: i64,
    rx: Receiver<ToWriter>,
) -> WriteResult {
    let mut offset = own_offset;
    let mut daemon_offset_seen = false;
    let mut held: FrameHold<Incoming> = FrameHold::default();
    let mut encode_errors = 0u64;
    let unix = |stamp: u64, offset: i64| stamp.saturating_add_signed(offset);
    let mut write_one =
        |w: &mut SessionWriter, inc: &Incoming, offset: i64| -> anyhow::Result<()> {
            let stamp = match inc.message.stamp_ns() {
                0 => inc.received_ns,
                s => s,
            };
            let log_time = unix(stamp, offset);
            w.write_raw(&inc.message, log_time)?;
            if let Some(enc) = &encoder {
                match enc.encode(&inc.message, log_time) {
                    Ok(out) => {
                        for e in out {
                            w.write(e.topic, &e.schema, e.encoding, &e.data, log_time, stamp)?;
                        }
                    }
                    Err(e) => {
                        encode_errors += 1;
                        if encode_errors <= 3 {
                            tracing::warn!("not shown in Foxglove: {e}");
                        }
                    }
                }
            }
            Ok(())
        };
    loop {
        let inc = match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(ToWriter::Message(i)) => *i,
            Ok(ToWriter::Summary(map)) => {
                w.metadata(meta::SUMMARY, map)?;
                continue;
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                w.tick()?;
                continue;
            }
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
        };
        if let Some(o) = inc.message.mono_to_unix_ns() {
            if !daemon_offset_seen {
                daemon_offset_seen = true;
                w.metadata(
                    meta::CLOCK,
                    BTreeMap::from([
                        ("mono_to_unix_ns".into(), o.to_string()),
                        ("source".into(), "daemon".into()),
                    ]),
                )?;
            }
            offset = o;
        }
        match (&inc.message, frames) {
            (Message::Frame { .. }, FramesMode::Keyframes) => {
                held.push(inc.message.stamp_ns(), inc);
            }
            (Message::Pose(p), FramesMode::Keyframes) => {
                if let Some(f) = held.pick(p.stamp_ns) {
                    write_one(&mut w, f, offset)?;
                }
                write_one(&mut w, &inc, offset)?;
            }
            _ => write_one(&mut w, &inc, offset)?,
        }
        w.tick()?;
    }
    let counts = w.counts().clone();
    let parts = w.finish()?;
    Ok((parts, counts))
}
