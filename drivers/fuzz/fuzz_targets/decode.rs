//! Fuzz target for the RPLIDAR decoders: any byte stream, in any chunking,
//! through every measurement decoder, the revolution assembler, the
//! descriptor hunter and the request parser. Checks what the property tests
//! check: no panic, angles in [0, 2pi), no NaN, chunking-independent output.
//!
//! `cargo +nightly fuzz run decode` from drivers/fuzz.
#![no_main]

use layoutd_drivers::rplidar::decode::{decoder_for, Event};
use layoutd_drivers::rplidar::revolution::RevolutionAssembler;
use layoutd_drivers::rplidar::protocol::{DescriptorHunter, Request};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if data.is_empty() {
        return;
    }
    // First byte picks the format and the chunk size.
    let (ctl, data) = (data[0], &data[1..]);
    let ty = [0x81u8, 0x82, 0x84, 0x85][(ctl & 3) as usize];
    let chunk = 1 + (ctl >> 2) as usize * 7;
    let us = [0.0, 62.5, 250.0, f64::NAN][((ctl >> 4) & 3) as usize];

    let mut whole = Vec::new();
    decoder_for(ty, us).expect("decoder").push(data, &mut whole);
    let mut chunked = Vec::new();
    let mut d = decoder_for(ty, us).expect("decoder");
    for c in data.chunks(chunk) {
        d.push(c, &mut chunked);
    }
    assert_eq!(whole, chunked, "chunking changed the output");
    let mut asm = RevolutionAssembler::new();
    for e in &whole {
        if let Event::Node(n) = e {
            let a = n.angle_ccw_rad();
            assert!(
                a.is_finite() && (0.0..std::f32::consts::TAU).contains(&a),
                "angle {a}"
            );
            assert!(n.range_m().is_finite());
        }
        if let Some(r) = asm.push(e) {
            assert!(r.nodes.len() <= 8192);
        }
    }

    let mut h = DescriptorHunter::new();
    let mut pos = 0;
    while pos < data.len() {
        let (n, _) = h.feed(&data[pos..]);
        assert!(n > 0);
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
});
