//! layoutd-fakev4l2: a userspace fake V4L2 capture device, loaded with
//! `LD_PRELOAD`, so the camera driver's real capture path (the `v4l` crate:
//! `open`, `ioctl` through `syscall(SYS_ioctl, ..)`, `mmap`, `poll`) runs on a
//! machine whose kernel has no V4L2 (CI).
//!
//! The shim hooks `open`, `open64`, `__open_2`, `__open64_2`, `openat`,
//! `openat64`, `close`, `ioctl`, `syscall` (only `SYS_ioctl` is looked at), `mmap`,
//! `mmap64`, `poll` and `read`. Everything that is not about the fake device is
//! forwarded unchanged to the next definition (libc) found with
//! `dlsym(RTLD_NEXT)`. `munmap` needs no hook: the buffers are real shared
//! mappings of a memfd (the fake device's file descriptor *is* that memfd), so
//! the kernel unmaps them, and mappings outlive an unplug exactly as a real
//! device's do. `select` is not hooked (the `v4l` crate does not use it).
//!
//! # Environment (read once, at the first hooked call)
//!
//! | variable | default | meaning |
//! |---|---|---|
//! | `LAYOUTD_FAKEV4L2_PATH` | `/dev/video42` | device path served (need not exist) |
//! | `LAYOUTD_FAKEV4L2_FORMATS` | `GREY,YUYV,MJPG` | formats enumerated, in order (first = default) |
//! | `LAYOUTD_FAKEV4L2_REFUSE` | none | formats that are enumerated but that `S_FMT` refuses |
//! | `LAYOUTD_FAKEV4L2_REFUSE_MODE` | `adjust` | `adjust`: `S_FMT` returns the current format instead (what most kernel drivers do); `einval`: it fails with EINVAL |
//! | `LAYOUTD_FAKEV4L2_WIDTH`, `_HEIGHT` | first image's size, else 640x480 | the (single, discrete) frame size |
//! | `LAYOUTD_FAKEV4L2_PAD` | 0 | extra bytes at the end of each row (`bytesperline`) of GREY and YUYV; filled with 0xA5 |
//! | `LAYOUTD_FAKEV4L2_FPS` | `30,15` | frame rates enumerated (first = default); `S_PARM` picks the nearest |
//! | `LAYOUTD_FAKEV4L2_SOURCE` | `pattern` | `pattern`, or a directory of frames (below) |
//! | `LAYOUTD_FAKEV4L2_PACING` | `realtime` | `realtime`: a frame every period on a fixed clock, lost when no buffer is queued (sequence gap), as a kernel driver; `asap`: the next frame as soon as a buffer is queued |
//! | `LAYOUTD_FAKEV4L2_MAX_BUFFERS` | 8 | upper bound of `REQBUFS` |
//! | `LAYOUTD_FAKEV4L2_DROP_EVERY` | none | every K-th frame is lost (its sequence number is skipped) |
//! | `LAYOUTD_FAKEV4L2_STALL_AFTER` | none | after N frames no frame comes for `STALL_MS` (poll times out; no sequence gap) |
//! | `LAYOUTD_FAKEV4L2_STALL_MS` | 1000 | stall length |
//! | `LAYOUTD_FAKEV4L2_UNPLUG_AFTER` | none | after N frames the device is unplugged: every call on its open descriptors fails with ENODEV, `poll` reports POLLERR/POLLHUP, and opening the path fails with ENOENT |
//! | `LAYOUTD_FAKEV4L2_REPLUG_MS` | never | the device reappears this long after the unplug (new descriptors work; old ones stay dead; format, rate and sequence restart from their defaults, the frame clock keeps running) |
//! | `LAYOUTD_FAKEV4L2_CAPS` | `capture,streaming` | advertised device capabilities (`capture`, `streaming`, `readwrite`), to test the capability check |
//! | `LAYOUTD_FAKEV4L2_QUIET` | unset | `1`: no messages on stderr |
//!
//! Frames: frame k of the frame clock (k counts periods since the first
//! `STREAMON`, across reopens and unplugs) shows source image `k mod n`, and
//! its timestamp is exactly `t0 + k * period` (CLOCK_MONOTONIC), so a consumer
//! can tell from two timestamps how many periods passed.
//! - `pattern` (n = 8): `Y(x, y, k) = (x + 2 y + 29 k) mod 256`;
//!   YUYV chroma `U = (y + 64) mod 256`, `V = (x + 128) mod 256` (x of the even pixel);
//!   MJPG is the Y image encoded as gray JPEG at quality 90.
//! - a directory: files sorted by the number in their name (`frame2` before
//!   `frame10`), by extension: `.grey`/`.gray`/`.y8` raw 8-bit gray of
//!   width x height, `.yuyv` raw YUYV, `.jpg`/`.jpeg` (served as they are for
//!   MJPG), `.png`. They are converted to the negotiated format: GREY from
//!   YUYV takes the Y bytes; from colour images, the luma of `image`'s
//!   `to_luma8`; YUYV from gray has U = V = 128, from colour BT.601 chroma;
//!   MJPG from anything but a JPEG file is encoded at quality 90.
//!
//! # Safety of an `LD_PRELOAD` Rust library
//!
//! The shim's own work (reading frame files, allocating, locking) calls hooked
//! functions again. A thread-local reentrancy flag makes every hook entered
//! while the shim is already working on that thread forward straight to libc,
//! and the descriptor table is a lock-free array, so a hook never waits for a
//! lock the same thread holds.
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

pub mod abi;
pub mod config;
mod device;
pub mod frames;
mod hooks;
mod real;
