//! Per-frame cost of the camera driver's capture-to-publish path at
//! 1920x1080: loan an iceoryx2 slice, convert the V4L2 buffer into it in one
//! pass (GREY rows, YUYV luma, MJPG decode), send it to a connected
//! subscriber. Also the conversion kernels alone. Target: YUYV + publish
//! under 2 ms on one core.
//!
//! `cargo bench -p layoutd-drivers --bench capture`

use std::hint::black_box;
use std::mem::MaybeUninit;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use layoutd_drivers::camera::convert::{mjpg_to_gray, to_gray};
use layoutd_drivers::camera::{publish_frame, SourceFormat};
use layoutd_ipc::transport::{FrameGeometry, Ipc, IpcOptions};
use layoutd_ipc::FrameHeader;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const W: u32 = 1920;
const H: u32 = 1080;
const IMAGE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../shared/data/lidar-camera-dataset/noncluttered-scene/images/undist1.jpg"
);

/// A camera-like MJPG frame: the dataset's image if present (a real scene),
/// else a synthetic colour image, encoded at quality 85.
fn mjpg_frame() -> Vec<u8> {
    if let Ok(bytes) = std::fs::read(IMAGE) {
        return bytes;
    }
    eprintln!("dataset image not found; MJPG bench uses a synthetic scene");
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let img = image::RgbImage::from_fn(W, H, |x, y| {
        let n: u8 = rng.random_range(0..16);
        image::Rgb([
            ((x / 7) as u8).wrapping_add(n),
            ((y / 5) as u8).wrapping_add(n),
            ((x + y) / 9) as u8,
        ])
    });
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 85)
        .encode(img.as_raw(), W, H, image::ExtendedColorType::Rgb8)
        .expect("encode");
    out
}

fn bench(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let grey: Vec<u8> = (0..W * H).map(|_| rng.random()).collect();
    let yuyv: Vec<u8> = (0..W * H * 2).map(|_| rng.random()).collect();
    let mjpg = mjpg_frame();

    let mut g = c.benchmark_group("convert_1080p");
    g.throughput(Throughput::Elements(u64::from(W * H)));
    let mut dst = vec![MaybeUninit::<u8>::uninit(); (W * H) as usize];
    for (name, fmt, src, stride) in [
        ("grey", SourceFormat::Grey, &grey, W as usize),
        ("yuyv", SourceFormat::Yuyv, &yuyv, 2 * W as usize),
        ("mjpg", SourceFormat::Mjpg, &mjpg, 0),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| {
                to_gray(
                    fmt,
                    black_box(src),
                    stride,
                    W as usize,
                    H as usize,
                    &mut dst,
                )
                .expect("converts")
            })
        });
    }
    g.finish();
    // The dataset image is colour; make sure the decoder path used is luma only.
    mjpg_to_gray(&mjpg, W as usize, H as usize, &mut dst).expect("decodes");

    let root = format!("layoutd-bench-capture-{}", std::process::id());
    let ipc = Ipc::open_with(&root, &IpcOptions::new("capture-bench")).expect("ipc");
    let publisher = ipc
        .frame_publisher(FrameGeometry {
            width: W,
            height: H,
            bytes_per_pixel: 1,
        })
        .expect("publisher");
    // A connected subscriber (never reading: safe overflow recycles its queue),
    // so every send really delivers.
    let _subscriber = ipc.frame_subscriber().expect("subscriber");
    let mut g = c.benchmark_group("capture_to_publish_1080p");
    g.throughput(Throughput::Elements(u64::from(W * H)));
    for (name, fmt, src, stride) in [
        ("grey", SourceFormat::Grey, &grey, W as usize),
        ("yuyv", SourceFormat::Yuyv, &yuyv, 2 * W as usize),
        ("mjpg", SourceFormat::Mjpg, &mjpg, 0),
    ] {
        let mut seq = 0u64;
        g.bench_function(name, |b| {
            b.iter(|| {
                seq += 1;
                let header = FrameHeader {
                    sequence: seq,
                    ..Default::default()
                };
                publish_frame(&publisher, fmt, black_box(src), stride, W, H, header)
                    .expect("ipc")
                    .expect("converts")
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
