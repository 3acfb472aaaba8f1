//! The fake device's state machine: formats, buffers, the frame clock, faults.
//!
//! Buffers live in a memfd that is the application's file descriptor for the
//! device, so the application's `mmap` of it is a real shared mapping and the
//! shim writes frames through its own mapping of the same memory, as a kernel
//! driver's DMA would.

use crate::abi::{self, fourcc_str, sys, PIX_GREY, PIX_MJPG, PIX_YUYV};
use crate::config::{Config, Pacing};
use crate::frames;
use libc::{c_int, c_void};
use std::collections::VecDeque;

const PAGE: usize = 4096;
const BUF_TYPE_CAPTURE: u32 = sys::v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_CAPTURE;
const MEMORY_MMAP: u32 = sys::v4l2_memory_V4L2_MEMORY_MMAP;

/// Writes a message to stderr without going through any hooked function.
pub fn say(cfg: &Config, msg: &str) {
    if cfg.quiet {
        return;
    }
    let line = format!("fakev4l2: {msg}\n");
    // SAFETY: writing an owned buffer to fd 2.
    unsafe {
        libc::write(2, line.as_ptr().cast(), line.len());
    }
}

/// CLOCK_MONOTONIC in ns.
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid out pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[derive(Clone, Copy, PartialEq)]
enum BufState {
    Idle,
    Queued { since_ns: u64 },
    Done,
}

#[derive(Clone, Copy)]
struct Buf {
    state: BufState,
    bytesused: u32,
    sequence: u32,
    stamp_ns: u64,
}

/// The buffers of the descriptor that owns the queue.
struct Queue {
    owner: c_int,
    bufs: Vec<Buf>,
    buf_len: usize,
    view: *mut u8,
    view_len: usize,
    queued: VecDeque<usize>,
    done: VecDeque<usize>,
    streaming: bool,
    session_seq: u32,
}

impl Drop for Queue {
    fn drop(&mut self) {
        if !self.view.is_null() {
            // SAFETY: our own mapping of view_len bytes.
            unsafe { libc::munmap(self.view.cast(), self.view_len) };
        }
    }
}

struct OpenFd {
    fd: c_int,
    generation: u64,
}

enum Tick {
    Produced,
    Skipped,
    Unplugged,
}

/// Result of an operation: a return value or an errno.
pub type Res = Result<c_int, c_int>;

/// The device.
pub struct Device {
    pub cfg: Config,
    generation: u64,
    present: bool,
    gone_at_ns: u64,
    fourcc: u32,
    fps: u32,
    frames: Option<(frames::Layout, Vec<Vec<u8>>)>,
    queue: Option<Queue>,
    fds: Vec<OpenFd>,
    t0_ns: Option<u64>,
    period_ns: u64,
    next_tick: u64,
    produced_total: u64,
    produced_gen: u64,
    stall_until: Option<u64>,
    stall_done: bool,
    unplugged_once: bool,
}

// SAFETY: the raw view pointer is only used under the device mutex.
unsafe impl Send for Device {}

fn write_str(dst: &mut [u8], s: &str) {
    let n = s.len().min(dst.len() - 1);
    dst[..n].copy_from_slice(&s.as_bytes()[..n]);
    dst[n..].fill(0);
}

impl Device {
    pub fn new(cfg: Config) -> Device {
        for w in &cfg.warnings {
            say(&cfg, w);
        }
        let fourcc = cfg.formats[0];
        let fps = cfg.fps[0];
        Device {
            cfg,
            generation: 0,
            present: true,
            gone_at_ns: 0,
            fourcc,
            fps,
            frames: None,
            queue: None,
            fds: Vec::new(),
            t0_ns: None,
            period_ns: 0,
            next_tick: 0,
            produced_total: 0,
            produced_gen: 0,
            stall_until: None,
            stall_done: false,
            unplugged_once: false,
        }
    }

    fn refresh(&mut self, now: u64) {
        if !self.present {
            if let Some(r) = self.cfg.replug_ns {
                if now >= self.gone_at_ns + r {
                    self.present = true;
                    self.generation += 1;
                    self.fourcc = self.cfg.formats[0];
                    self.fps = self.cfg.fps[0];
                    say(&self.cfg, &format!("{} is back", self.cfg.path));
                }
            }
        }
    }

    /// A new descriptor for the device path.
    pub fn open(&mut self, fd: c_int, now: u64) -> Res {
        self.refresh(now);
        if !self.present {
            return Err(libc::ENOENT);
        }
        self.fds.push(OpenFd {
            fd,
            generation: self.generation,
        });
        Ok(fd)
    }

    /// Whether this (non-negative) descriptor must be refused (stale or unplugged).
    pub fn open_check(&mut self, fd: c_int, now: u64) -> Res {
        self.refresh(now);
        match self.fds.iter().find(|o| o.fd == fd) {
            Some(o) if o.generation == self.generation && self.present => Ok(0),
            _ => Err(libc::ENODEV),
        }
    }

    /// The descriptor is being closed.
    pub fn close(&mut self, fd: c_int) {
        self.fds.retain(|o| o.fd != fd);
        if self.queue.as_ref().is_some_and(|q| q.owner == fd) {
            self.queue = None;
        }
    }

    fn bytesperline(&self, fourcc: u32) -> u32 {
        match fourcc {
            PIX_GREY => self.cfg.width + self.cfg.pad,
            PIX_YUYV => self.cfg.width * 2 + self.cfg.pad,
            _ => 0,
        }
    }

    fn sizeimage(&self, fourcc: u32) -> u32 {
        match fourcc {
            PIX_MJPG => self.cfg.width * self.cfg.height * 2,
            f => self.bytesperline(f) * self.cfg.height,
        }
    }

    fn layout(&self) -> frames::Layout {
        frames::Layout {
            fourcc: self.fourcc,
            width: self.cfg.width,
            height: self.cfg.height,
            bytesperline: self.bytesperline(self.fourcc),
        }
    }

    fn ensure_frames(&mut self) -> Res {
        let l = self.layout();
        if self.frames.as_ref().is_some_and(|(fl, _)| *fl == l) {
            return Ok(0);
        }
        match frames::build(&self.cfg.source, l) {
            Ok(f) => {
                self.frames = Some((l, f));
                Ok(0)
            }
            Err(e) => {
                say(&self.cfg, &format!("cannot prepare frames: {e}"));
                Err(libc::EIO)
            }
        }
    }

    fn fill_pix(&self, pix: &mut sys::v4l2_pix_format, fourcc: u32) {
        pix.width = self.cfg.width;
        pix.height = self.cfg.height;
        pix.pixelformat = fourcc;
        pix.field = sys::v4l2_field_V4L2_FIELD_NONE;
        pix.bytesperline = self.bytesperline(fourcc);
        pix.sizeimage = self.sizeimage(fourcc);
        pix.colorspace = sys::v4l2_colorspace_V4L2_COLORSPACE_SRGB;
        pix.priv_ = 0;
        pix.flags = 0;
        pix.__bindgen_anon_1.ycbcr_enc = 0;
        pix.quantization = 0;
        pix.xfer_func = 0;
    }

    /// The format `S_FMT`/`TRY_FMT` would set for a request, or an errno.
    fn adjust(&self, want: u32) -> Result<u32, c_int> {
        let served = self.cfg.formats.contains(&want) && !self.cfg.refuse.contains(&want);
        if served {
            return Ok(want);
        }
        if self.cfg.refuse_einval {
            return Err(libc::EINVAL);
        }
        // As kernel drivers do: an unsupported request gets the current format.
        Ok(self.fourcc)
    }

    fn queue_for(&mut self, fd: c_int) -> Result<&mut Queue, c_int> {
        match self.queue.as_mut() {
            Some(q) if q.owner == fd => Ok(q),
            Some(_) => Err(libc::EBUSY),
            None => Err(libc::EINVAL),
        }
    }

    fn unplug(&mut self, t: u64) {
        self.present = false;
        self.gone_at_ns = t;
        self.unplugged_once = true;
        self.queue = None;
        self.produced_gen = 0;
        let back = match self.cfg.replug_ns {
            Some(r) => format!("back in {} ms", r / 1_000_000),
            None => "for good".into(),
        };
        say(
            &self.cfg,
            &format!(
                "{} unplugged after {} frames, {back}",
                self.cfg.path, self.produced_total
            ),
        );
    }

    fn on_tick(&mut self, t: u64, tick: u64) -> Tick {
        if let Some(n) = self.cfg.unplug_after {
            if !self.unplugged_once && self.produced_gen >= n {
                self.unplug(t);
                return Tick::Unplugged;
            }
        }
        if let Some(n) = self.cfg.stall_after {
            if !self.stall_done && self.produced_total >= n {
                self.stall_done = true;
                self.stall_until = Some(t + self.cfg.stall_ns);
                say(
                    &self.cfg,
                    &format!("stalling for {} ms", self.cfg.stall_ns / 1_000_000),
                );
            }
        }
        if self.stall_until.is_some_and(|u| t < u) {
            return Tick::Skipped;
        }
        let drop_every = self.cfg.drop_every;
        let Some(q) = self.queue.as_mut() else {
            return Tick::Skipped;
        };
        let seq = q.session_seq;
        q.session_seq = q.session_seq.wrapping_add(1);
        if drop_every.is_some_and(|k| (u64::from(seq) + 1) % k == 0) {
            return Tick::Skipped;
        }
        let Some(&i) = q.queued.front() else {
            return Tick::Skipped;
        };
        if !matches!(q.bufs[i].state, BufState::Queued { since_ns } if since_ns <= t) {
            return Tick::Skipped;
        }
        q.queued.pop_front();
        let Some((_, frames)) = self.frames.as_ref() else {
            return Tick::Skipped;
        };
        let data = &frames[(tick % frames.len() as u64) as usize];
        let n = data.len().min(q.buf_len);
        // SAFETY: buffer i lies inside our mapping of bufs.len() * buf_len bytes.
        unsafe { std::ptr::copy_nonoverlapping(data.as_ptr(), q.view.add(i * q.buf_len), n) };
        q.bufs[i] = Buf {
            state: BufState::Done,
            bytesused: n as u32,
            sequence: seq,
            stamp_ns: t,
        };
        q.done.push_back(i);
        self.produced_total += 1;
        self.produced_gen += 1;
        Tick::Produced
    }

    /// Runs the frame clock up to `now`.
    pub fn advance(&mut self, now: u64) {
        self.refresh(now);
        if !self.present || !self.queue.as_ref().is_some_and(|q| q.streaming) {
            return;
        }
        match self.cfg.pacing {
            Pacing::Realtime => {
                let Some(t0) = self.t0_ns else { return };
                if now < t0 {
                    return;
                }
                let now_tick = (now - t0) / self.period_ns;
                while self.next_tick <= now_tick {
                    let tick = self.next_tick;
                    self.next_tick += 1;
                    if let Tick::Unplugged = self.on_tick(t0 + tick * self.period_ns, tick) {
                        return;
                    }
                }
            }
            Pacing::Asap => loop {
                let Some(q) = self.queue.as_ref() else { return };
                if !q.done.is_empty()
                    || q.queued.is_empty()
                    || self.stall_until.is_some_and(|u| now < u)
                {
                    return;
                }
                let tick = self.next_tick;
                self.next_tick += 1;
                if let Tick::Unplugged = self.on_tick(now, tick) {
                    return;
                }
            },
        }
    }

    /// Poll readiness of `fd` for `events` after running the clock to `now`,
    /// and when nothing is ready, the time something may change.
    pub fn poll_state(&mut self, fd: c_int, events: i16, now: u64) -> (i16, Option<u64>) {
        self.advance(now);
        let err = libc::POLLERR | libc::POLLHUP | libc::POLLPRI;
        if self.open_check(fd, now).is_err() {
            return (err, None);
        }
        let q = match self.queue.as_ref() {
            Some(q) if q.owner == fd && q.streaming => q,
            _ => return (libc::POLLERR, None),
        };
        if !q.done.is_empty() {
            return ((libc::POLLIN | libc::POLLRDNORM) & events, None);
        }
        if q.queued.is_empty() {
            return (libc::POLLERR, None);
        }
        let next = match self.cfg.pacing {
            Pacing::Realtime => self.t0_ns.map(|t0| t0 + self.next_tick * self.period_ns),
            Pacing::Asap => Some(now),
        };
        let next = match (next, self.stall_until) {
            (Some(n), Some(u)) if u > now => Some(n.max(u)),
            (n, _) => n,
        };
        (0, next)
    }

    /// One ioctl on a fake descriptor.
    ///
    /// # Safety
    /// `arg` must point to the struct the request names (as for the kernel).
    pub unsafe fn ioctl(&mut self, fd: c_int, req: u32, arg: *mut c_void, now: u64) -> Res {
        self.open_check(fd, now)?;
        if arg.is_null() {
            return Err(libc::EFAULT);
        }
        // SAFETY: the caller passes the struct matching `req` (as the kernel requires).
        unsafe {
            match req {
                abi::VIDIOC_QUERYCAP => self.querycap(&mut *arg.cast()),
                abi::VIDIOC_ENUM_FMT => self.enum_fmt(&mut *arg.cast()),
                abi::VIDIOC_G_FMT => self.g_fmt(&mut *arg.cast()),
                abi::VIDIOC_S_FMT => self.s_fmt(fd, &mut *arg.cast(), true),
                abi::VIDIOC_TRY_FMT => self.s_fmt(fd, &mut *arg.cast(), false),
                abi::VIDIOC_ENUM_FRAMESIZES => self.enum_framesizes(&mut *arg.cast()),
                abi::VIDIOC_ENUM_FRAMEINTERVALS => self.enum_frameintervals(&mut *arg.cast()),
                abi::VIDIOC_G_PARM => self.g_parm(&mut *arg.cast()),
                abi::VIDIOC_S_PARM => self.s_parm(&mut *arg.cast()),
                abi::VIDIOC_REQBUFS => self.reqbufs(fd, &mut *arg.cast()),
                abi::VIDIOC_QUERYBUF => self.querybuf(fd, &mut *arg.cast()),
                abi::VIDIOC_QBUF => self.qbuf(fd, &mut *arg.cast(), now),
                abi::VIDIOC_DQBUF => self.dqbuf(fd, &mut *arg.cast(), now),
                abi::VIDIOC_STREAMON => self.streamon(fd, *arg.cast::<c_int>() as u32, now),
                abi::VIDIOC_STREAMOFF => self.streamoff(fd, *arg.cast::<c_int>() as u32),
                _ => Err(libc::ENOTTY),
            }
        }
    }

    fn querycap(&self, c: &mut sys::v4l2_capability) -> Res {
        write_str(&mut c.driver, "fakev4l2");
        write_str(&mut c.card, "layoutd fake camera");
        write_str(&mut c.bus_info, "platform:fakev4l2");
        c.version = (6 << 16) | (1 << 8);
        let mut caps = 0;
        if self.cfg.cap_capture {
            caps |= sys::V4L2_CAP_VIDEO_CAPTURE;
        }
        if self.cfg.cap_streaming {
            caps |= sys::V4L2_CAP_STREAMING;
        }
        if self.cfg.cap_readwrite {
            caps |= sys::V4L2_CAP_READWRITE;
        }
        c.device_caps = caps;
        c.capabilities = caps | sys::V4L2_CAP_DEVICE_CAPS;
        c.reserved = [0; 3];
        Ok(0)
    }

    fn enum_fmt(&self, d: &mut sys::v4l2_fmtdesc) -> Res {
        if d.type_ != BUF_TYPE_CAPTURE {
            return Err(libc::EINVAL);
        }
        let Some(&f) = self.cfg.formats.get(d.index as usize) else {
            return Err(libc::EINVAL);
        };
        d.flags = if f == PIX_MJPG {
            sys::V4L2_FMT_FLAG_COMPRESSED
        } else {
            0
        };
        let name = match f {
            PIX_GREY => "8-bit Greyscale",
            PIX_YUYV => "YUYV 4:2:2",
            _ => "Motion-JPEG",
        };
        write_str(&mut d.description, name);
        d.pixelformat = f;
        d.mbus_code = 0;
        d.reserved = [0; 3];
        Ok(0)
    }

    fn g_fmt(&self, f: &mut sys::v4l2_format) -> Res {
        if f.type_ != BUF_TYPE_CAPTURE {
            return Err(libc::EINVAL);
        }
        // SAFETY: pix is the member for VIDEO_CAPTURE.
        unsafe { self.fill_pix(&mut f.fmt.pix, self.fourcc) };
        Ok(0)
    }

    fn s_fmt(&mut self, fd: c_int, f: &mut sys::v4l2_format, set: bool) -> Res {
        if f.type_ != BUF_TYPE_CAPTURE {
            return Err(libc::EINVAL);
        }
        // SAFETY: pix is the member for VIDEO_CAPTURE.
        let want = unsafe { f.fmt.pix.pixelformat };
        let got = self.adjust(want)?;
        if set {
            if let Some(q) = self.queue.as_ref() {
                if q.owner != fd || !q.bufs.is_empty() {
                    return Err(libc::EBUSY);
                }
            }
            if got != want {
                say(
                    &self.cfg,
                    &format!(
                        "S_FMT {} refused, keeping {}",
                        fourcc_str(want),
                        fourcc_str(got)
                    ),
                );
            }
            self.fourcc = got;
        }
        // SAFETY: as above.
        unsafe { self.fill_pix(&mut f.fmt.pix, got) };
        Ok(0)
    }

    fn enum_framesizes(&self, s: &mut sys::v4l2_frmsizeenum) -> Res {
        if s.index != 0 || !self.cfg.formats.contains(&s.pixel_format) {
            return Err(libc::EINVAL);
        }
        s.type_ = sys::v4l2_frmsizetypes_V4L2_FRMSIZE_TYPE_DISCRETE;
        s.__bindgen_anon_1.discrete = sys::v4l2_frmsize_discrete {
            width: self.cfg.width,
            height: self.cfg.height,
        };
        Ok(0)
    }

    fn enum_frameintervals(&self, s: &mut sys::v4l2_frmivalenum) -> Res {
        if !self.cfg.formats.contains(&s.pixel_format)
            || (s.width, s.height) != (self.cfg.width, self.cfg.height)
        {
            return Err(libc::EINVAL);
        }
        let Some(&fps) = self.cfg.fps.get(s.index as usize) else {
            return Err(libc::EINVAL);
        };
        s.type_ = sys::v4l2_frmivaltypes_V4L2_FRMIVAL_TYPE_DISCRETE;
        s.__bindgen_anon_1.discrete = sys::v4l2_fract {
            numerator: 1,
            denominator: fps,
        };
        Ok(0)
    }

    fn g_parm(&self, p: &mut sys::v4l2_streamparm) -> Res {
        if p.type_ != BUF_TYPE_CAPTURE {
            return Err(libc::EINVAL);
        }
        p.parm.capture = sys::v4l2_captureparm {
            capability: sys::V4L2_CAP_TIMEPERFRAME,
            capturemode: 0,
            timeperframe: sys::v4l2_fract {
                numerator: 1,
                denominator: self.fps,
            },
            extendedmode: 0,
            readbuffers: 0,
            reserved: [0; 4],
        };
        Ok(0)
    }

    fn s_parm(&mut self, p: &mut sys::v4l2_streamparm) -> Res {
        if p.type_ != BUF_TYPE_CAPTURE {
            return Err(libc::EINVAL);
        }
        if self.queue.as_ref().is_some_and(|q| q.streaming) {
            return Err(libc::EBUSY);
        }
        // SAFETY: capture is the member for VIDEO_CAPTURE.
        let tpf = unsafe { p.parm.capture.timeperframe };
        if tpf.numerator > 0 && tpf.denominator > 0 {
            let want = tpf.denominator as f64 / tpf.numerator as f64;
            if let Some(&best) = self.cfg.fps.iter().min_by(|a, b| {
                ((**a as f64) - want)
                    .abs()
                    .total_cmp(&((**b as f64) - want).abs())
            }) {
                self.fps = best;
            }
        }
        self.g_parm(p)
    }

    fn reqbufs(&mut self, fd: c_int, r: &mut sys::v4l2_requestbuffers) -> Res {
        if r.type_ != BUF_TYPE_CAPTURE || r.memory != MEMORY_MMAP {
            return Err(libc::EINVAL);
        }
        if let Some(q) = self.queue.as_ref() {
            if q.owner != fd && !q.bufs.is_empty() {
                return Err(libc::EBUSY);
            }
            if q.streaming {
                return Err(libc::EBUSY);
            }
        }
        self.queue = None;
        r.capabilities = sys::V4L2_BUF_CAP_SUPPORTS_MMAP;
        if r.count == 0 {
            return Ok(0);
        }
        self.ensure_frames()?;
        let largest = self
            .frames
            .as_ref()
            .map_or(0, |(_, f)| f.iter().map(Vec::len).max().unwrap_or(0));
        let buf_len = (self.sizeimage(self.fourcc) as usize)
            .max(largest)
            .div_ceil(PAGE)
            * PAGE;
        let count = r.count.min(self.cfg.max_buffers) as usize;
        let view_len = buf_len * count;
        // SAFETY: fd is our memfd; size it and map it for the shim's own writes.
        let view = unsafe {
            if libc::ftruncate(fd, view_len as libc::off_t) != 0 {
                return Err(libc::ENOMEM);
            }
            let p = (crate::real::mmap())(
                std::ptr::null_mut(),
                view_len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                fd,
                0,
            );
            if p == libc::MAP_FAILED {
                return Err(libc::ENOMEM);
            }
            p.cast::<u8>()
        };
        let idle = Buf {
            state: BufState::Idle,
            bytesused: 0,
            sequence: 0,
            stamp_ns: 0,
        };
        self.queue = Some(Queue {
            owner: fd,
            bufs: vec![idle; count],
            buf_len,
            view,
            view_len,
            queued: VecDeque::new(),
            done: VecDeque::new(),
            streaming: false,
            session_seq: 0,
        });
        r.count = count as u32;
        Ok(0)
    }

    fn describe(q: &Queue, i: usize, b: &mut sys::v4l2_buffer) {
        let buf = q.bufs[i];
        b.index = i as u32;
        b.type_ = BUF_TYPE_CAPTURE;
        b.memory = MEMORY_MMAP;
        b.length = q.buf_len as u32;
        b.m.offset = (i * q.buf_len) as u32;
        b.flags = sys::V4L2_BUF_FLAG_MAPPED
            | sys::V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC
            | sys::V4L2_BUF_FLAG_TSTAMP_SRC_SOE
            | match buf.state {
                BufState::Idle => 0,
                BufState::Queued { .. } => sys::V4L2_BUF_FLAG_QUEUED,
                BufState::Done => sys::V4L2_BUF_FLAG_DONE,
            };
        b.field = sys::v4l2_field_V4L2_FIELD_NONE;
        b.bytesused = buf.bytesused;
        b.sequence = buf.sequence;
        b.timestamp.tv_sec = (buf.stamp_ns / 1_000_000_000) as _;
        b.timestamp.tv_usec = ((buf.stamp_ns % 1_000_000_000) / 1000) as _;
    }

    fn querybuf(&mut self, fd: c_int, b: &mut sys::v4l2_buffer) -> Res {
        if b.type_ != BUF_TYPE_CAPTURE || b.memory != MEMORY_MMAP {
            return Err(libc::EINVAL);
        }
        let q = self.queue_for(fd)?;
        if b.index as usize >= q.bufs.len() {
            return Err(libc::EINVAL);
        }
        Self::describe(q, b.index as usize, b);
        Ok(0)
    }

    fn qbuf(&mut self, fd: c_int, b: &mut sys::v4l2_buffer, now: u64) -> Res {
        if b.type_ != BUF_TYPE_CAPTURE || b.memory != MEMORY_MMAP {
            return Err(libc::EINVAL);
        }
        let q = self.queue_for(fd)?;
        let i = b.index as usize;
        if i >= q.bufs.len() || q.bufs[i].state != BufState::Idle {
            return Err(libc::EINVAL);
        }
        q.bufs[i].state = BufState::Queued { since_ns: now };
        q.bufs[i].bytesused = 0;
        q.queued.push_back(i);
        Self::describe(q, i, b);
        Ok(0)
    }

    fn dqbuf(&mut self, fd: c_int, b: &mut sys::v4l2_buffer, now: u64) -> Res {
        if b.type_ != BUF_TYPE_CAPTURE || b.memory != MEMORY_MMAP {
            return Err(libc::EINVAL);
        }
        self.advance(now);
        // The clock may have unplugged the device.
        self.open_check(fd, now)?;
        let q = self.queue_for(fd)?;
        if !q.streaming {
            return Err(libc::EINVAL);
        }
        let Some(i) = q.done.pop_front() else {
            return Err(libc::EAGAIN);
        };
        q.bufs[i].state = BufState::Idle;
        Self::describe(q, i, b);
        b.flags &= !sys::V4L2_BUF_FLAG_DONE;
        Ok(0)
    }

    fn streamon(&mut self, fd: c_int, typ: u32, now: u64) -> Res {
        if typ != BUF_TYPE_CAPTURE {
            return Err(libc::EINVAL);
        }
        self.ensure_frames()?;
        let period = 1_000_000_000 / u64::from(self.fps.max(1));
        let q = self.queue_for(fd)?;
        if q.bufs.is_empty() {
            return Err(libc::EINVAL);
        }
        if q.streaming {
            return Ok(0);
        }
        q.streaming = true;
        q.session_seq = 0;
        match self.t0_ns {
            Some(t0) if self.period_ns == period => {
                // Keep the frame clock: the next frame is the next period boundary.
                self.next_tick = self
                    .next_tick
                    .max((now.saturating_sub(t0)).div_ceil(period));
            }
            _ => {
                self.t0_ns = Some(now);
                self.period_ns = period;
                self.next_tick = 0;
            }
        }
        Ok(0)
    }

    fn streamoff(&mut self, fd: c_int, typ: u32) -> Res {
        if typ != BUF_TYPE_CAPTURE {
            return Err(libc::EINVAL);
        }
        let q = self.queue_for(fd)?;
        q.streaming = false;
        q.queued.clear();
        q.done.clear();
        for b in &mut q.bufs {
            b.state = BufState::Idle;
        }
        Ok(0)
    }

    /// Checks an `mmap` of a fake descriptor: a whole buffer at its offset.
    pub fn mmap_check(&mut self, fd: c_int, len: usize, offset: i64, now: u64) -> Res {
        self.open_check(fd, now)?;
        let q = self.queue_for(fd)?;
        let off = usize::try_from(offset).map_err(|_| libc::EINVAL)?;
        if off % q.buf_len != 0 || off / q.buf_len >= q.bufs.len() || len == 0 || len > q.buf_len {
            return Err(libc::EINVAL);
        }
        Ok(0)
    }
}
