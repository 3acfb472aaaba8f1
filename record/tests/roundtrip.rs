//! The writer and the reader on real files: what is written reads back bit
//! for bit; a file cut anywhere (a SIGKILL or a full disk at any byte) reads
//! without error up to its last complete chunk, a prefix of what was
//! written, and `repair` makes it a complete file with the same messages;
//! a file that is not MCAP is named as such.

use std::collections::BTreeMap;
use std::path::PathBuf;

use layoutd_ipc::{
    AlignedPose, AlignmentStatus, FrameHeader, LidarSample, ScanHeader, FOURCC_GREY, SCHEMA_VERSION,
};
use layoutd_record::{
    repair, End, Message, ReadError, RecordingReader, SessionWriter, WriterOptions,
};
use rand::{Rng, SeedableRng};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("layoutd-record-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

/// A session of `n` keyframes: scan, frame, pose, status each, seeded.
fn session(n: u64) -> Vec<Message> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut out = Vec::new();
    for k in 0..n {
        let stamp = 1_000_000_000 + k * 100_000_000;
        let samples: Vec<LidarSample> = (0..360)
            .map(|i| LidarSample {
                angle_rad: (i as f32).to_radians(),
                range_m: rng.random_range(0.5..6.0),
                offset_ns: i * 1000,
                quality: rng.random(),
                flags: 0,
                _reserved: 0,
            })
            .collect();
        out.push(Message::Scan {
            header: ScanHeader {
                schema_version: SCHEMA_VERSION,
                sequence: k,
                stamp_start_ns: stamp - 50_000_000,
                stamp_end_ns: stamp + 50_000_000,
                sample_count: samples.len() as u32,
                ..Default::default()
            },
            samples,
        });
        let pixels: Vec<u8> = (0..64 * 48).map(|_| rng.random()).collect();
        out.push(Message::Frame {
            header: FrameHeader {
                schema_version: SCHEMA_VERSION,
                sequence: k,
                stamp_ns: stamp,
                width: 64,
                height: 48,
                stride: 64,
                fourcc: FOURCC_GREY,
                payload_len: pixels.len() as u64,
                ..Default::default()
            },
            pixels,
        });
        out.push(Message::Pose(AlignedPose {
            schema_version: SCHEMA_VERSION,
            keyframe_id: k,
            stamp_ns: stamp,
            lidar_pose: [rng.random(), rng.random(), rng.random()],
            mono_to_unix_ns: 1_700_000_000_000_000_000,
            ..Default::default()
        }));
        out.push(Message::Alignment(AlignmentStatus {
            schema_version: SCHEMA_VERSION,
            keyframe_id: k,
            stamp_ns: stamp,
            d: rng.random(),
            sigma3_height: f64::NAN,
            ..Default::default()
        }));
    }
    out
}

fn write(path: &std::path::Path, msgs: &[Message], chunk_size: u64) {
    let mut w = SessionWriter::create(
        path,
        WriterOptions {
            chunk_size,
            ..WriterOptions::default()
        },
    )
    .expect("create");
    w.metadata(
        "layoutd.config",
        BTreeMap::from([("text".to_string(), "[ipc]\nroot = \"x\"\n".to_string())]),
    )
    .expect("metadata");
    for m in msgs {
        w.write_raw(m, m.stamp_ns() + 1_700_000_000_000_000_000)
            .expect("write");
    }
    w.finish().expect("finish");
}

fn read_all(path: &std::path::Path) -> (Vec<Vec<u8>>, End) {
    let mut r = RecordingReader::open(path).expect("open");
    let mut out = Vec::new();
    while let Some(m) = r.next_message().expect("a cut file reads without error") {
        out.push(m.message.to_bytes());
    }
    (out, r.end().clone())
}

#[test]
fn a_session_reads_back_bit_for_bit() {
    let d = dir("roundtrip");
    let msgs = session(20);
    let path = d.join("s.mcap");
    write(&path, &msgs, 16 << 10);
    let (back, end) = read_all(&path);
    assert_eq!(end, End::Complete);
    let want: Vec<Vec<u8>> = msgs.iter().map(Message::to_bytes).collect();
    assert_eq!(back, want);
    let r = RecordingReader::open(&path).expect("open");
    let mut r = r;
    while r.next_message().expect("read").is_some() {}
    assert_eq!(
        r.metadata_named("layoutd.config")
            .and_then(|m| m.get("text"))
            .map(String::as_str),
        Some("[ipc]\nroot = \"x\"\n")
    );
    assert_eq!(r.counts().get("/layoutd/scan"), Some(&20));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_file_cut_anywhere_reads_to_its_last_complete_chunk_and_repairs() {
    let d = dir("cut");
    let msgs = session(12);
    let want: Vec<Vec<u8>> = msgs.iter().map(Message::to_bytes).collect();
    let full = d.join("full.mcap");
    // Small chunks: many chunk boundaries to cut between and inside.
    write(&full, &msgs, 8 << 10);
    let bytes = std::fs::read(&full).expect("read");
    let mut best = 0;
    let mut cuts = 0;
    let step = (bytes.len() / 97).max(1);
    let mut at = 8;
    while at < bytes.len() {
        let cut = d.join("cut.mcap");
        std::fs::write(&cut, &bytes[..at]).expect("write cut");
        let (got, end) = read_all(&cut);
        assert!(
            matches!(end, End::Truncated { .. }),
            "cut at {at} of {}: {end:?}",
            bytes.len()
        );
        assert!(got.len() <= want.len());
        assert_eq!(
            got[..],
            want[..got.len()],
            "cut at {at}: a prefix of what was written"
        );
        // Everything but the last chunk's worth is there.
        if at > bytes.len() / 2 {
            assert!(
                got.len() >= want.len() / 3,
                "cut at {at}: only {} messages",
                got.len()
            );
        }
        let fixed = d.join("fixed.mcap");
        let report = repair(&cut, &fixed).expect("repair");
        assert_eq!(report.messages as usize, got.len());
        let (again, end) = read_all(&fixed);
        assert_eq!(end, End::Complete, "the repaired file is complete");
        assert_eq!(again, got);
        best = best.max(got.len());
        cuts += 1;
        at += step;
    }
    assert!(cuts > 50);
    assert!(best > want.len() / 2);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_file_that_is_not_mcap_is_named() {
    let d = dir("notmcap");
    let p = d.join("x.mcap");
    std::fs::write(&p, b"scan,x,y\n1,2,3\n").expect("write");
    match RecordingReader::open(&p) {
        Err(e @ ReadError::NotMcap { .. }) => {
            let s = e.to_string();
            assert!(
                s.contains("x.mcap") && s.contains("not an MCAP file"),
                "{s}"
            );
        }
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("read as MCAP"),
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_split_session_is_parts_that_are_recordings_of_their_own() {
    let d = dir("split");
    let msgs = session(20);
    let path = d.join("s.mcap");
    let mut w = SessionWriter::create(
        &path,
        WriterOptions {
            chunk_size: 16 << 10,
            split_size: Some(64 << 10),
            ..WriterOptions::default()
        },
    )
    .expect("create");
    w.metadata(
        "layoutd.config",
        BTreeMap::from([("text".to_string(), "x".to_string())]),
    )
    .expect("metadata");
    for m in &msgs {
        w.write_raw(m, m.stamp_ns()).expect("write");
    }
    let parts = w.finish().expect("finish");
    assert!(parts.len() >= 2, "{parts:?}");
    assert_eq!(parts[0], path);
    assert_eq!(parts[1], d.join("s.1.mcap"));
    let mut all = Vec::new();
    for p in &parts {
        let mut r = RecordingReader::open(p).expect("open part");
        while let Some(m) = r.next_message().expect("read part") {
            all.push(m.message.to_bytes());
        }
        assert_eq!(r.end(), &End::Complete, "{}", p.display());
        assert!(
            r.metadata_named("layoutd.config").is_some(),
            "{}",
            p.display()
        );
    }
    let want: Vec<Vec<u8>> = msgs.iter().map(Message::to_bytes).collect();
    assert_eq!(all, want, "the parts hold the session in order");
    let _ = std::fs::remove_dir_all(&d);
}
