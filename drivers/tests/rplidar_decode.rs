//! The capsule and standard-node decoders against byte streams built with the
//! emulator's encoders: the doc's golden vectors (§2.1-2.3), resync, gaps,
//! restarts, revolution boundaries (docs/design.md §3.3-3.4).

use layoutd_drivers::rplidar::decode::{
    capsule_checksum, varbitscale_decode, CapsuleDecoder, CapsuleKind, Decoder, Event, Node,
    StandardDecoder, CAPSULE_QUALITY,
};
use layoutd_drivers::rplidar::revolution::{Revolution, RevolutionAssembler};
use layoutd_rplidar_emulator::encode::{encode_standard_node, seal_capsule, varbitscale_encode};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|h| u8::from_str_radix(h, 16).unwrap())
        .collect()
}

fn nodes(evs: &[Event]) -> Vec<Node> {
    evs.iter()
        .filter_map(|e| match e {
            Event::Node(n) => Some(*n),
            _ => None,
        })
        .collect()
}

fn standard_stream(n: usize, garbage_every: usize) -> Vec<u8> {
    let mut s = Vec::new();
    for i in 0..n {
        let a = ((i * 320) % 23040) as u16;
        s.extend(encode_standard_node(a, 4000 + i as u16, 10, a < 320));
        if garbage_every > 0 && i % garbage_every == garbage_every - 1 {
            s.extend_from_slice(&[0x13, 0x37, 0x01][..1 + i % 3]);
        }
    }
    s
}

#[test]
fn standard_resync_and_chunking() {
    let s = standard_stream(300, 0);
    let mut d = StandardDecoder::new();
    let mut out = Vec::new();
    d.push(&s, &mut out);
    // 300 nodes; the last two wait for the lock window only at stream start.
    assert_eq!(nodes(&out).len(), 300);
    let g = standard_stream(300, 20);
    let mut whole = Vec::new();
    StandardDecoder::new().push(&g, &mut whole);
    let got = nodes(&whole);
    assert!(got.len() >= 300 - 15 * 3, "{}", got.len());
    for n in &got {
        assert_eq!(n.angle_q6 % 320, 0);
    }
    for chunk in [1, 3, 7, 64] {
        let mut out = Vec::new();
        let mut d = StandardDecoder::new();
        for c in g.chunks(chunk) {
            d.push(c, &mut out);
        }
        assert_eq!(out, whole);
    }
}

/// The doc's legacy capsule pair (§2.2).
#[test]
fn express_vector() {
    let mut a = hex("AF 54 00 99 48 13 40 1F 08");
    for _ in 0..15 {
        a.extend(hex("D3 07 01 00 0F"));
    }
    assert_eq!(a.len(), 84);
    assert_eq!(capsule_checksum(&a), 0x4F);
    let mut b = hex("A9 55 40 19");
    b.extend([0u8; 80]);
    // A third capsule confirms B (decoding A needs B's start angle, and
    // B is trusted once C follows it with the same angle step).
    let mut c = vec![0u8; 84];
    c[2..4].copy_from_slice(&(102u16 * 64).to_le_bytes());
    seal_capsule(&mut c);
    let mut d = CapsuleDecoder::new(CapsuleKind::Express, 0.0);
    let mut out = Vec::new();
    d.push(&a, &mut out);
    assert_eq!(out, vec![Event::Restart]);
    out.clear();
    d.push(&b, &mut out);
    assert!(out.is_empty());
    d.push(&c, &mut out);
    let n = nodes(&out);
    assert_eq!(n.len(), 32);
    assert_eq!((n[0].dist_mm(), n[0].angle_cw_deg()), (1234.0, 99.0));
    assert_eq!((n[1].dist_mm(), n[1].angle_cw_deg()), (2000.0, 100.03125));
    assert_eq!((n[2].dist_mm(), n[2].angle_cw_deg()), (500.0, 92.1875));
    assert_eq!((n[3].dist_mm(), n[3].angle_cw_deg()), (0.0, 98.09375));
    assert_eq!(n[3].quality, 0);
    assert_eq!(n[0].quality, CAPSULE_QUALITY);
    // dtheta is unsigned (SDK rule): 63 subtracts 7.875 deg.
    assert_eq!(n[2].angle_cw_deg(), 100.0 + 2.0 / 32.0 - 63.0 / 8.0);
    // Checksum reject.
    let mut bad = a.clone();
    bad[40] ^= 0x10;
    let mut d = CapsuleDecoder::new(CapsuleKind::Express, 0.0);
    let mut out = Vec::new();
    d.push(&bad, &mut out);
    assert!(out.is_empty());
    assert_eq!(d.stats().checksum_failures, 1);
}

fn ultra_a() -> Vec<u8> {
    let mut a = hex("A6 53 80 59 E8 53 40 FF");
    for _ in 0..31 {
        a.extend(hex("E8 03 00 00"));
    }
    a
}

fn ultra_b() -> Vec<u8> {
    let mut b = hex("A4 53 00 01 58 F2 1F 80");
    b.extend([0u8; 124]);
    b
}

#[test]
fn varbitscale_table() {
    let t = [
        (0, 0, 0),
        (511, 511, 0),
        (512, 512, 1),
        (1279, 2046, 1),
        (1280, 2048, 2),
        (1791, 4092, 2),
        (1792, 4096, 3),
        (3327, 16376, 3),
        (3328, 16384, 4),
        (4095, 28656, 4),
    ];
    for (s, mm, l) in t {
        assert_eq!(varbitscale_decode(s), (mm, l), "s={s}");
        assert_eq!(varbitscale_encode(mm), (s, l), "mm={mm}");
    }
}

/// The doc's ultra capsule pair (§2.3).
#[test]
fn ultra_vector() {
    let a = ultra_a();
    let b = ultra_b();
    assert_eq!(a.len(), 132);
    assert_eq!(capsule_checksum(&a), 0x36);
    assert_eq!(capsule_checksum(&b), 0x34);
    let c = ultra_capsule(10 * 64, false, 0);
    let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
    let mut out = Vec::new();
    d.push(&a, &mut out);
    d.push(&b, &mut out);
    d.push(&c, &mut out);
    let n = nodes(&out);
    assert_eq!(n.len(), 96);
    assert_eq!((n[0].dist_mm(), n[0].angle_cw_deg()), (1488.0, 350.890625));
    assert_eq!((n[1].dist_mm(), n[1].angle_cw_deg()), (1498.0, 350.953125));
    assert_eq!((n[2].dist_mm(), n[2].angle_cw_deg()), (1482.0, 351.015625));
    assert_eq!((n[3].dist_mm(), n[3].angle_cw_deg()), (1488.0, 351.078125));
    assert_eq!(
        (n[30].dist_mm(), n[30].angle_cw_deg()),
        (1488.0, 352.765625)
    );
    assert_eq!(
        (n[31].dist_mm(), n[31].angle_cw_deg()),
        (1488.0, 352.828125)
    );
    assert_eq!(
        (n[32].dist_mm(), n[32].angle_cw_deg()),
        (1488.0, 352.890625)
    );
    assert_eq!(n[94].angle_cw_deg(), 356.765625);
    assert_eq!((n[95].dist_mm(), n[95].angle_cw_deg()), (688.0, 357.890625));
    let syncs: Vec<usize> = (0..96).filter(|&i| n[i].sync).collect();
    assert_eq!(syncs, vec![31]);
    // A flipped bit fails the checksum: 0x37 against 0x36.
    let mut bad = a.clone();
    bad[50] ^= 0x01;
    assert_eq!(capsule_checksum(&bad), 0x37);
}

#[test]
fn every_single_bit_flip_is_rejected() {
    let a = ultra_a();
    for byte in 2..132 {
        for bit in 0..8 {
            let mut bad = a.clone();
            bad[byte] ^= 1 << bit;
            assert_ne!(capsule_checksum(&bad), 0x36, "byte {byte} bit {bit}");
        }
    }
}

fn seal(mut c: Vec<u8>) -> Vec<u8> {
    seal_capsule(&mut c);
    c
}

fn ultra_capsule(start_q6: u16, restart: bool, major: u32) -> Vec<u8> {
    let mut c = vec![0u8; 132];
    let w = start_q6 | if restart { 0x8000 } else { 0 };
    c[2..4].copy_from_slice(&w.to_le_bytes());
    for j in 0..32 {
        c[4 + 4 * j..8 + 4 * j].copy_from_slice(&major.to_le_bytes());
    }
    seal(c)
}

#[test]
fn capsule_gap_is_not_interpolated() {
    // Capsules 0..10, 1382 q6 apart; capsule 5 corrupted.
    let mut s = Vec::new();
    for i in 0..10u16 {
        let mut c = ultra_capsule((i * 1382) % 23040, i == 0, 1000);
        if i == 5 {
            c[77] ^= 0x20;
        }
        s.extend(c);
    }
    let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
    let mut out = Vec::new();
    d.push(&s, &mut out);
    // Decoded: 0, 1, 2 (each confirmed by the two after it), 6, 7. Lost:
    // 5 (corrupt), 4 (needs 5's start angle), 3 (4 is unconfirmed), and
    // 8, 9 wait for successors.
    assert_eq!(nodes(&out).len(), 96 * 5);
    assert_eq!(d.stats().checksum_failures, 1);
    assert!(out.contains(&Event::Gap { lost: 96 }));
    // A capsule that vanished whole (no bytes skipped) doubles the angle
    // step: caught by the plausibility check.
    let mut s = Vec::new();
    for i in 0..10u16 {
        if i != 5 {
            s.extend(ultra_capsule((i * 1382) % 23040, i == 0, 1000));
        }
    }
    let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
    let mut out = Vec::new();
    d.push(&s, &mut out);
    assert_eq!(nodes(&out).len(), 96 * 5);
    assert_eq!(d.stats().implausible, 2);
}

#[test]
fn capsule_resync_inside_rejected_bytes() {
    // A false sync right before a real capsule: the real one must be found.
    let mut s = vec![0xA3, 0x5C, 0x11];
    for i in 0..4u16 {
        s.extend(ultra_capsule(i * 1382, i == 0, 700));
    }
    let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
    let mut out = Vec::new();
    d.push(&s, &mut out);
    assert_eq!(nodes(&out).len(), 96 * 2);
    assert!(d.stats().checksum_failures >= 1);
}

#[test]
fn restart_flag_resets_chain() {
    let mut s = Vec::new();
    for i in 0..6u16 {
        s.extend(ultra_capsule(i * 1382, i == 0 || i == 3, 700));
    }
    let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
    let mut out = Vec::new();
    d.push(&s, &mut out);
    // 0 decoded, 1 and 2 dropped at the restart, 3 decoded, 4 and 5 wait.
    assert_eq!(nodes(&out).len(), 96 * 2);
    assert_eq!(out.iter().filter(|e| **e == Event::Restart).count(), 2);
}

/// Start angles that land exactly on 0 deg must still give one sync per
/// revolution (the SDK's test misses them), and a revolution boundary
/// lost in a gap still starts a revolution.
#[test]
fn one_sync_per_revolution_even_at_exact_zero() {
    let starts: Vec<u16> = (0..=101u64)
        .map(|p| ((p * 13824 + 5) / 10 % 23040) as u16)
        .collect();
    assert!(starts.contains(&0));
    let mut s = Vec::new();
    for (i, &a) in starts.iter().enumerate() {
        s.extend(ultra_capsule(a, i == 0, 900));
    }
    let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
    let mut out = Vec::new();
    d.push(&s, &mut out);
    let n = nodes(&out);
    // 100 capsules decoded = 9600 samples = 6 revolutions of 1600.
    assert_eq!(n.len(), 9600);
    let syncs: Vec<usize> = (0..n.len()).filter(|&i| n[i].sync).collect();
    assert_eq!(syncs, vec![1599, 3199, 4799, 6399, 7999, 9599]);
    // Lose the capsules around the third boundary (47..=50).
    let mut s = Vec::new();
    for (i, &a) in starts.iter().enumerate() {
        let mut c = ultra_capsule(a, i == 0, 900);
        if (48..=50).contains(&i) {
            c[20] ^= 1;
        }
        s.extend(c);
    }
    let mut out = Vec::new();
    let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
    d.push(&s, &mut out);
    let mut asm = RevolutionAssembler::new();
    let revs: Vec<Revolution> = out.iter().filter_map(|e| asm.push(e)).collect();
    assert_eq!(revs.len(), 5, "the boundary in the gap still splits");
    assert!(
        revs.iter().all(|r| r.span() <= 1601),
        "{:?}",
        revs.iter().map(|r| r.span()).collect::<Vec<_>>()
    );
}

#[test]
fn express_wraparound() {
    let mk = |start_q6: u16, restart: bool| {
        let mut c = vec![0u8; 84];
        let w = start_q6 | if restart { 0x8000 } else { 0 };
        c[2..4].copy_from_slice(&w.to_le_bytes());
        seal(c)
    };
    let mut d = CapsuleDecoder::new(CapsuleKind::Express, 0.0);
    let mut out = Vec::new();
    d.push(&mk(359 * 64, true), &mut out);
    d.push(&mk(64, false), &mut out);
    d.push(&mk(3 * 64, false), &mut out);
    let n = nodes(&out);
    assert_eq!(n.len(), 32);
    // Delta = 2 deg: sample 16 sits at 360 = 0 deg.
    assert_eq!(n[15].angle_cw_deg(), 359.0 + 15.0 / 16.0);
    assert!(n[15].sync);
    assert_eq!(n[16].angle_cw_deg(), 0.0);
    assert_eq!(n.iter().filter(|x| x.sync).count(), 1);
}

#[test]
fn dense_spacing_and_edge_sync() {
    let mk = |start_q6: u16, restart: bool| {
        let mut c = vec![0u8; 84];
        let w = start_q6 | if restart { 0x8000 } else { 0 };
        c[2..4].copy_from_slice(&w.to_le_bytes());
        for k in 0..40 {
            c[4 + 2 * k..6 + 2 * k].copy_from_slice(&(1000u16 + k as u16).to_le_bytes());
        }
        seal(c)
    };
    // 40 samples over 4 deg: 0.1 deg apart.
    let mut d = CapsuleDecoder::new(CapsuleKind::Dense, 0.0);
    let mut out = Vec::new();
    d.push(&mk(356 * 64, true), &mut out);
    d.push(&mk(0, false), &mut out);
    d.push(&mk(4 * 64, false), &mut out);
    d.push(&mk(8 * 64, false), &mut out);
    let n = nodes(&out);
    assert_eq!(n.len(), 80);
    assert_eq!(n[0].dist_mm(), 1000.0);
    assert_eq!(n[39].dist_mm(), 1039.0);
    // Truncation to q6 may lose up to 1/64 deg.
    assert!(
        (n[10].angle_cw_deg() - 357.0).abs() <= 1.0 / 64.0,
        "{:?}",
        &n[..12]
    );
    let syncs: Vec<usize> = (0..80).filter(|&i| n[i].sync).collect();
    assert_eq!(syncs.len(), 1, "{syncs:?}");
    // The guard: 40 samples at 100 Hz with 25 us/sample sweep 36 deg; a
    // 50 deg step drops the earlier capsule. us_per_sample = 0 disables it.
    for (us, want) in [(25.0, 0), (0.0, 40)] {
        let mut d = CapsuleDecoder::new(CapsuleKind::Dense, us);
        let mut out = Vec::new();
        d.push(&mk(0, true), &mut out);
        d.push(&mk(50 * 64, false), &mut out);
        d.push(&mk(100 * 64, false), &mut out);
        assert_eq!(nodes(&out).len(), want);
    }
}

/// The doc's first standard node (§2.1), encoded.
#[test]
fn standard_encoding() {
    assert_eq!(
        encode_standard_node(5760, 4000, 15, true).to_vec(),
        hex("3D 01 2D A0 0F")
    );
}

/// An ultra capsule whose cabins carry distances that identify it, so that a
/// capsule decoded against the wrong successor cannot pass for a right one.
fn tagged_ultra(p: u64) -> Vec<u8> {
    let start = ((p * 1382) % 23040) as u16;
    let mut c = vec![0u8; 132];
    c[2..4].copy_from_slice(&(start | if p == 0 { 0x8000 } else { 0 }).to_le_bytes());
    for j in 0..32u64 {
        let major = varbitscale_encode((600 + 37 * ((p * 32 + j) % 97)) as u32).0;
        c[4 + 4 * j as usize..8 + 4 * j as usize].copy_from_slice(&major.to_le_bytes());
    }
    seal_capsule(&mut c);
    c
}

/// Positions (nodes and gaps counted) of the node events.
fn positioned(evs: &[Event]) -> Vec<(u64, Node)> {
    let mut pos = 0u64;
    let mut v = Vec::new();
    for e in evs {
        match e {
            Event::Node(n) => {
                v.push((pos, *n));
                pos += 1;
            }
            Event::Gap { lost } => pos += *lost as u64,
            Event::Restart => {}
        }
    }
    v
}

/// Capsules lost whole (seeded, 10 % and runs of several): every decoded
/// sample is the device's, at its own sample index, and every broken pair
/// is counted.
#[test]
fn vanished_capsules_never_give_wrong_samples() {
    let n = 3000u64;
    let mut full = Vec::new();
    for p in 0..n {
        full.extend(tagged_ultra(p));
    }
    let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
    let mut evs = Vec::new();
    d.push(&full, &mut evs);
    let reference: Vec<Node> = positioned(&evs)
        .into_iter()
        .enumerate()
        .map(|(i, (pos, n))| {
            assert_eq!(pos, i as u64);
            n
        })
        .collect();
    for seed in 0..4u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut s = Vec::new();
        let mut kept = 0u64;
        let mut last_sent = 0u64;
        let mut p = 0u64;
        while p < n {
            if p > 0 && rng.random_bool(0.1) {
                // A lost run of 1 (mostly) to 6 capsules.
                p += if rng.random_bool(0.2) {
                    rng.random_range(1..=6)
                } else {
                    1
                };
                continue;
            }
            s.extend(tagged_ultra(p));
            kept += 1;
            last_sent = p;
            p += 1;
        }
        let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
        let mut out = Vec::new();
        for chunk in s.chunks(1000) {
            d.push(chunk, &mut out);
        }
        let got = positioned(&out);
        // The sync flag may move to the first sample after a gap that held
        // the revolution boundary; angle, range and quality are the device's.
        let key = |n: &Node| (n.angle_q6, n.dist_q2, n.quality);
        let all: std::collections::HashSet<_> = reference.iter().map(key).collect();
        for (pos, node) in &got {
            assert!(
                all.contains(&key(node)),
                "seed {seed}: sample at {pos} is none of the device's: {node:?}"
            );
        }
        // Positions: a loss before the angular step is known (the first
        // three capsules) cannot be counted, so the count may start off by a
        // constant; from then on every sample sits at its own index.
        let (p0, n0) = got.iter().find(|(p, _)| *p >= 960).expect("samples");
        let off = (p0.saturating_sub(2000)..p0 + 2000)
            .find(|&q| reference.get(q as usize).map(key) == Some(key(n0)))
            .expect("found") as i64
            - *p0 as i64;
        for (pos, node) in got.iter().filter(|(p, _)| p >= p0) {
            assert_eq!(
                reference.get((*pos as i64 + off) as usize).map(key),
                Some(key(node)),
                "seed {seed}: sample {pos} is not at its own index"
            );
        }
        let st = d.stats();
        assert!(st.continuity_breaks > 0);
        // Every capsule lost between two received ones is counted (a few at
        // the start, before the step is known, may not be).
        let lost = last_sent + 1 - kept;
        assert!(
            st.vanished_packets <= lost && st.vanished_packets + 3 >= lost,
            "seed {seed}: {} vanished counted of {lost}",
            st.vanished_packets
        );
        eprintln!(
            "seed {seed}: {kept} of {n} capsules sent, {} samples decoded ({:.1} % of the sent), \
             {} discarded pairs, {} vanished counted",
            got.len(),
            100.0 * got.len() as f64 / (kept * 96) as f64,
            st.continuity_breaks,
            st.vanished_packets
        );
    }
}

/// The packet marks place every received capsule at its own sample index
/// once the angular step is known, whatever was lost before it.
#[test]
fn marks_count_lost_capsules() {
    use layoutd_drivers::rplidar::decode::PacketMark;
    let sent: Vec<u64> = (0..200u64).filter(|p| p % 7 != 3 && p % 11 != 5).collect();
    let mut s = Vec::new();
    for &p in &sent {
        s.extend(tagged_ultra(p));
    }
    let mut d = CapsuleDecoder::new(CapsuleKind::Ultra, 62.5);
    let mut out = Vec::new();
    d.push(&s, &mut out);
    let mut marks: Vec<PacketMark> = Vec::new();
    d.take_marks(&mut marks);
    assert_eq!(marks.len(), sent.len());
    // After the first few capsules (the step is learnt from the first
    // agreeing pair), one epoch and exact indices relative to it.
    let settled = &marks[4..];
    let base = settled[0].first_sample as i64 - sent[4] as i64 * 96;
    for (m, &p) in settled.iter().zip(&sent[4..]) {
        assert_eq!(m.epoch, settled[0].epoch, "capsule {p}");
        assert_eq!(m.first_sample as i64 - base, p as i64 * 96, "capsule {p}");
    }
}
