//! The C header and the Python ctypes module mirror the Rust message types:
//! same type names, sizes, alignments and field offsets (and field sizes).

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::process::Command;

use iceoryx2::prelude::ZeroCopySend;
use layoutd_ipc::*;

const CLIENTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../clients");

/// One layout fact: "Type.field offset size" or "Type sizeof alignof name".
type Facts = BTreeSet<String>;

macro_rules! describe {
    ($facts:expr, $value:expr, $t:ident { $($f:ident),* $(,)? }) => {{
        let v: $t = $value;
        // SAFETY: only reads the static type-name string.
        let name = unsafe { <$t as ZeroCopySend>::type_name() };
        $facts.push((
            stringify!($t),
            format!("{} {} {} {}", stringify!($t), size_of::<$t>(), align_of::<$t>(), name),
            vec![$((stringify!($f), format!("{}.{} {} {}", stringify!($t), stringify!($f),
                core::mem::offset_of!($t, $f), size_of_val(&v.$f)))),*],
        ));
    }};
}

/// (type, "Type size align name", [(field, "Type.field offset size")]).
type Described = Vec<(&'static str, String, Vec<(&'static str, String)>)>;

fn rust_types() -> Described {
    let mut d: Described = Vec::new();
    describe!(
        d,
        ScanHeader::default(),
        ScanHeader {
            schema_version,
            device_id,
            sequence,
            stamp_start_ns,
            stamp_end_ns,
            sample_count,
            scan_mode,
            lost_samples,
            _reserved
        }
    );
    describe!(
        d,
        LidarSample::default(),
        LidarSample {
            angle_rad,
            range_m,
            offset_ns,
            quality,
            flags,
            _reserved
        }
    );
    describe!(
        d,
        FrameHeader::default(),
        FrameHeader {
            schema_version,
            device_id,
            sequence,
            stamp_ns,
            width,
            height,
            stride,
            fourcc,
            dropped_frames,
            payload_len
        }
    );
    describe!(
        d,
        AlignedPose::default(),
        AlignedPose {
            schema_version,
            alignment_state,
            keyframe_id,
            stamp_ns,
            epoch,
            lidar_pose,
            lidar_covariance,
            camera_position,
            camera_orientation,
            camera_valid,
            localization,
            mono_to_unix_ns,
            map_id
        }
    );
    describe!(d, Wall::default(), Wall { id, support, a, b });
    describe!(
        d,
        Layout::default(),
        Layout {
            schema_version,
            wall_count,
            keyframe_id,
            stamp_ns,
            epoch,
            corner_count,
            region_count,
            map_id,
            localization,
            _reserved,
            walls,
            corners,
            region
        }
    );
    describe!(
        d,
        AlignmentStatus::default(),
        AlignmentStatus {
            schema_version,
            state,
            keyframe_id,
            stamp_ns,
            epoch,
            keyframes_since_change,
            dropped_keyframes,
            d,
            phi,
            o,
            r_g,
            support,
            confidence,
            live_hypotheses,
            handedness,
            stale_sensors,
            has_hypothesis,
            sigma3_rotation,
            sigma3_position,
            sigma3_height,
            mono_to_unix_ns,
            reason,
            localization,
            map_id,
            layouts_skipped,
            labels_skipped
        }
    );
    describe!(
        d,
        LabelsHeader::default(),
        LabelsHeader {
            schema_version,
            _reserved,
            keyframe_id,
            stamp_ns,
            epoch,
            width,
            height
        }
    );
    describe!(
        d,
        ControlRequest::default(),
        ControlRequest {
            schema_version,
            command,
            request_id
        }
    );
    describe!(
        d,
        ControlResponse::new(0, 0, AlignmentStatus::default(), ""),
        ControlResponse {
            schema_version,
            result,
            request_id,
            status,
            message_len,
            _reserved,
            message
        }
    );
    d
}

fn rust_facts(d: &Described) -> Facts {
    let mut f = Facts::new();
    for (_, t, fields) in d {
        f.insert(t.clone());
        f.extend(fields.iter().map(|(_, s)| s.clone()));
    }
    f
}

fn scratch_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("layoutd-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn lines(out: std::process::Output, what: &str) -> Facts {
    assert!(
        out.status.success(),
        "{what} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(str::to_string)
        .collect()
}

fn assert_same(rust: &Facts, other: &Facts, what: &str) {
    let missing: Vec<_> = rust.difference(other).collect();
    let extra: Vec<_> = other.difference(rust).collect();
    assert!(
        missing.is_empty() && extra.is_empty(),
        "{what} differs from Rust:\n  Rust only: {missing:#?}\n  {what} only: {extra:#?}"
    );
}

#[test]
fn c_header_matches_rust_layouts() {
    let d = rust_types();
    let mut c = String::from(
        "#include <stdalign.h>\n#include <stddef.h>\n#include <stdio.h>\n#include \"layoutd_ipc.h\"\n\
         #define F(T, f) printf(\"%s.%s %zu %zu\\n\", #T, #f, offsetof(layoutd_##T, f), sizeof(((layoutd_##T*)0)->f))\n\
         int main(void) {\n",
    );
    for (t, _, fields) in &d {
        let upper: String = t.chars().enumerate().fold(String::new(), |mut s, (i, ch)| {
            if ch.is_uppercase() && i > 0 {
                s.push('_');
            }
            s.push(ch.to_ascii_uppercase());
            s
        });
        c.push_str(&format!(
            "printf(\"%s %zu %zu %s\\n\", \"{t}\", sizeof(layoutd_{t}), alignof(layoutd_{t}), LAYOUTD_{upper}_TYPE_NAME);\n"
        ));
        for (f, _) in fields {
            c.push_str(&format!("F({t}, {f});\n"));
        }
    }
    c.push_str("return 0;\n}\n");
    let dir = scratch_dir("c-layout");
    let src = dir.join("layout.c");
    let exe = dir.join("layout");
    std::fs::write(&src, c).expect("write C source");
    let status = Command::new("cc")
        .args([
            "-std=c11",
            "-Wall",
            "-Werror",
            "-I",
            &format!("{CLIENTS}/c"),
        ])
        .arg(&src)
        .arg("-o")
        .arg(&exe)
        .status()
        .expect("cc runs");
    assert!(status.success(), "the C header does not compile");
    let out = Command::new(&exe).output().expect("run the C program");
    assert_same(&rust_facts(&d), &lines(out, "C header"), "C header");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn python_module_matches_rust_layouts() {
    let d = rust_types();
    let script = format!(
        "import ctypes, sys\nsys.path.insert(0, {path:?})\nimport schema as m\n\
         for cls in m.ALL_TYPES:\n\
         \x20   n = cls.__name__\n\
         \x20   print(f'{{n}} {{ctypes.sizeof(cls)}} {{ctypes.alignment(cls)}} {{cls.type_name()}}')\n\
         \x20   for f, t in cls._fields_:\n\
         \x20       print(f'{{n}}.{{f}} {{getattr(cls, f).offset}} {{ctypes.sizeof(t)}}')\n",
        path = format!("{CLIENTS}/python/src/layoutd")
    );
    let out = Command::new("python3")
        .args(["-c", &script])
        .output()
        .expect("python3 runs");
    assert_same(
        &rust_facts(&d),
        &lines(out, "Python module"),
        "Python module",
    );
}
