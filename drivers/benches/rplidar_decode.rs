//! Decoding throughput of the RPLIDAR formats (samples per second on one
//! core), on streams the emulator's device model generates from the polygon
//! room: 2 s of scanning in each format, decoded and assembled into
//! revolutions. `cargo bench -p layoutd-drivers --bench rplidar_decode`.

use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use layoutd_drivers::rplidar::decode::{decoder_for, Event};
use layoutd_drivers::rplidar::protocol::Request;
use layoutd_drivers::rplidar::revolution::RevolutionAssembler;
use layoutd_rplidar_emulator::{DeviceConfig, DeviceModel, EmulatorCounters, PolygonRoom};

/// (name, mode id, answer type, us per sample)
const FORMATS: [(&str, u8, u8, f64); 4] = [
    ("standard_0x81", 0, 0x81, 250.0),
    ("express_0x82", 1, 0x82, 125.0),
    ("ultra_0x84", 3, 0x84, 62.5),
    ("dense_0x85", 5, 0x85, 62.5),
];

fn stream(mode: u8, answer_type: u8) -> Vec<u8> {
    let counters = Arc::new(EmulatorCounters::default());
    let mut m = DeviceModel::new(
        DeviceConfig::a3_with_dense(),
        Box::new(PolygonRoom::l_shaped()),
        counters,
    );
    let t0 = Instant::now();
    let mut out = Vec::new();
    m.on_input(
        &Request::SetMotorPwm(660).encode().expect("pwm"),
        t0,
        &mut out,
    );
    let req = if answer_type == 0x81 {
        Request::Scan
    } else {
        Request::ExpressScan {
            mode,
            flags: 0,
            param: 0,
        }
    };
    out.clear();
    m.on_input(&req.encode().expect("scan"), t0, &mut out);
    out.clear();
    // Generate in 10 ms steps, as the device streams.
    for k in 1..=200u64 {
        m.poll(t0 + Duration::from_millis(10 * k), &mut out);
    }
    out
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("rplidar_decode");
    for (name, mode, ty, us) in FORMATS {
        let data = stream(mode, ty);
        let samples = {
            let mut d = decoder_for(ty, us).expect("decoder");
            let mut ev = Vec::new();
            d.push(&data, &mut ev);
            ev.iter().filter(|e| matches!(e, Event::Node(_))).count() as u64
        };
        assert!(samples > 0);
        g.throughput(Throughput::Elements(samples));
        g.bench_with_input(BenchmarkId::new("samples", name), &data, |b, data| {
            let mut ev = Vec::with_capacity(samples as usize + 64);
            b.iter(|| {
                let mut d = decoder_for(ty, us).expect("decoder");
                let mut asm = RevolutionAssembler::new();
                ev.clear();
                let mut revs = 0;
                // 4 KiB reads, as the session does.
                for chunk in data.chunks(4096) {
                    d.push(chunk, &mut ev);
                    for e in ev.drain(..) {
                        if asm.push(&e).is_some() {
                            revs += 1;
                        }
                    }
                }
                criterion::black_box(revs)
            });
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(Duration::from_secs(3)).warm_up_time(Duration::from_secs(1));
    targets = bench
}
criterion_main!(benches);
