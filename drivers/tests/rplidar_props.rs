//! Property tests of the RPLIDAR decoders: arbitrary byte streams never
//! panic and never yield an angle outside [0, 2pi) or a NaN; the output is
//! identical whatever the chunking; valid streams with random garbage spliced
//! in still decode, and never into a sample that was not sent.
//!
//! `LAYOUTD_LONG=1` runs 100x more cases (the long run that stands in for
//! cargo-fuzz where nightly is unavailable).

use layoutd_drivers::rplidar::decode::{decoder_for, Event, Node};
use layoutd_drivers::rplidar::protocol::{ans, DescriptorHunter, Request};
use layoutd_drivers::rplidar::revolution::RevolutionAssembler;
use layoutd_rplidar_emulator::encode::{encode_standard_node, seal_capsule};
use proptest::prelude::*;

const TYPES: [u8; 4] = [
    ans::MEASUREMENT,
    ans::CAPSULED,
    ans::CAPSULED_ULTRA,
    ans::DENSE_CAPSULED,
];

fn cases() -> u32 {
    if std::env::var_os("LAYOUTD_LONG").is_some() {
        25_600
    } else {
        256
    }
}

fn decode(ty: u8, us: f64, data: &[u8], chunks: &[usize]) -> Vec<Event> {
    let mut d = decoder_for(ty, us).expect("decoder");
    let mut out = Vec::new();
    let mut pos = 0;
    let mut i = 0;
    while pos < data.len() {
        let n = chunks
            .get(i)
            .copied()
            .unwrap_or(data.len())
            .max(1)
            .min(data.len() - pos);
        d.push(&data[pos..pos + n], &mut out);
        pos += n;
        i += 1;
    }
    out
}

fn check_nodes(evs: &[Event]) -> Result<(), TestCaseError> {
    for e in evs {
        if let Event::Node(n) = e {
            let a = n.angle_ccw_rad();
            prop_assert!(
                a.is_finite() && (0.0..std::f32::consts::TAU).contains(&a),
                "angle {a}"
            );
            prop_assert!((n.angle_q6 as i64) < 360 * 64);
            prop_assert!(n.range_m().is_finite() && n.range_m() >= 0.0);
        }
    }
    Ok(())
}

/// A stream biased towards capsule and node framing so the decoders' deep
/// paths are reached, not only the sync hunt.
fn framed_stream() -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(
        prop_oneof![
            prop::collection::vec(any::<u8>(), 0..40),
            (
                any::<u16>(),
                any::<bool>(),
                prop::collection::vec(any::<u8>(), 130)
            )
                .prop_map(|(a, s, body)| {
                    let mut c = vec![0u8; 2];
                    let w = (a % 23040) | if s { 0x8000 } else { 0 };
                    c.extend_from_slice(&w.to_le_bytes());
                    c.extend_from_slice(&body[..128]);
                    seal_capsule(&mut c);
                    c
                }),
            (
                any::<u16>(),
                any::<bool>(),
                prop::collection::vec(any::<u8>(), 80)
            )
                .prop_map(|(a, s, body)| {
                    let mut c = vec![0u8; 2];
                    let w = a | if s { 0x8000 } else { 0 };
                    c.extend_from_slice(&w.to_le_bytes());
                    c.extend_from_slice(&body);
                    seal_capsule(&mut c);
                    c
                }),
            (any::<u16>(), any::<u16>(), any::<u8>(), any::<bool>())
                .prop_map(|(a, d, q, s)| encode_standard_node(a % 23040, d, q, s).to_vec()),
        ],
        0..40,
    )
    .prop_map(|v| v.concat())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases()))]

    #[test]
    fn arbitrary_bytes_never_panic_or_leave_range(
        data in prop::collection::vec(any::<u8>(), 0..2000),
        ty in prop::sample::select(TYPES.to_vec()),
        us in prop_oneof![Just(0.0f64), Just(62.5f64), Just(f64::NAN), 0.0f64..1000.0],
    ) {
        let evs = decode(ty, us, &data, &[]);
        check_nodes(&evs)?;
        let mut asm = RevolutionAssembler::new();
        for e in &evs {
            if let Some(r) = asm.push(e) {
                prop_assert!(r.nodes.len() <= 8192);
            }
        }
    }

    #[test]
    fn framed_streams_never_panic_and_chunking_is_irrelevant(
        data in framed_stream(),
        ty in prop::sample::select(TYPES.to_vec()),
        chunks in prop::collection::vec(1usize..300, 0..64),
    ) {
        let whole = decode(ty, 62.5, &data, &[]);
        check_nodes(&whole)?;
        let chunked = decode(ty, 62.5, &data, &chunks);
        prop_assert_eq!(&whole, &chunked);
        let bytewise = decode(ty, 62.5, &data, &vec![1; data.len()]);
        prop_assert_eq!(&whole, &bytewise);
    }

    #[test]
    fn descriptor_hunter_and_request_decoder_never_panic(
        data in prop::collection::vec(any::<u8>(), 0..500),
    ) {
        let mut h = DescriptorHunter::new();
        let mut pos = 0;
        while pos < data.len() {
            let (n, _) = h.feed(&data[pos..]);
            prop_assert!(n > 0);
            pos += n;
        }
        let mut pos = 0;
        while pos < data.len() {
            match Request::decode(&data[pos..]) {
                Ok(Some((_, n))) => pos += n,
                Ok(None) => break,
                Err((_, n)) => pos += n.max(1),
            }
        }
    }

    /// Valid ultra capsules with garbage spliced between them: every decoded
    /// sample is one that was sent (same distance), none is invented.
    #[test]
    fn garbage_between_capsules_yields_only_sent_samples(
        garbage in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..20), 30),
        majors in prop::collection::vec(1u32..4000, 30),
    ) {
        let mut data = Vec::new();
        for (i, g) in garbage.iter().enumerate() {
            let mut c = vec![0u8; 132];
            let start = ((i as u32 * 1382) % 23040) as u16 | if i == 0 { 0x8000 } else { 0 };
            c[2..4].copy_from_slice(&start.to_le_bytes());
            for j in 0..32 {
                // Predicts 0: all three samples of a cabin at the major's distance,
                // except sample 2, which predicts from the next major.
                c[4 + 4 * j..8 + 4 * j].copy_from_slice(&majors[i].to_le_bytes());
            }
            seal_capsule(&mut c);
            data.extend_from_slice(&c);
            data.extend_from_slice(g);
        }
        let evs = decode(ans::CAPSULED_ULTRA, 62.5, &data, &[]);
        check_nodes(&evs)?;
        let sent: std::collections::HashSet<u32> = majors
            .iter()
            .map(|&m| layoutd_drivers::rplidar::decode::varbitscale_decode(m).0 * 4)
            .collect();
        let nodes: Vec<Node> = evs.iter().filter_map(|e| if let Event::Node(n) = e { Some(*n) } else { None }).collect();
        for n in &nodes {
            prop_assert!(sent.contains(&n.dist_q2), "invented distance {}", n.dist_q2);
        }
    }
}
