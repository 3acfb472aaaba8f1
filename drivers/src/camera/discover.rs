//! The video devices that exist, for the message shown when the configured
//! one does not.

use std::path::Path;

fn list(dir: &Path, keep: impl Fn(&str) -> bool) -> Vec<String> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<String> = rd
        .filter_map(|e| e.ok())
        .filter(|e| keep(&e.file_name().to_string_lossy()))
        .map(|e| {
            let p = e.path();
            match std::fs::read_link(&p) {
                Ok(target) => format!("{} -> {}", p.display(), target.display()),
                Err(_) => p.display().to_string(),
            }
        })
        .collect();
    v.sort();
    v
}

/// `/dev/video*` nodes and `/dev/v4l/by-id/*` names, one per entry.
pub fn video_devices() -> Vec<String> {
    let mut v = list(Path::new("/dev"), |n| {
        n.strip_prefix("video")
            .is_some_and(|rest| !rest.is_empty() && rest.bytes().all(|b| b.is_ascii_digit()))
    });
    v.extend(list(Path::new(crate::camera::V4L_BY_ID_DIR), |_| true));
    v
}

/// The list as one line for a log message.
pub fn describe_video_devices() -> String {
    let v = video_devices();
    if v.is_empty() {
        "none (no /dev/video* and no /dev/v4l/by-id/*: is the camera plugged in, and does this kernel have V4L2?)"
            .to_string()
    } else {
        v.join(", ")
    }
}
