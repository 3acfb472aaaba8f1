//! The exported libc symbols. Each checks, without locking, whether the call
//! is about the fake device (its path, or one of its descriptors) and
//! forwards everything else to libc untouched.

use crate::config::Config;
use crate::device::{now_ns, Device};
use crate::real;
use libc::{
    c_char, c_int, c_long, c_uint, c_ulong, c_void, nfds_t, off_t, pollfd, size_t, ssize_t,
};
use std::cell::Cell;
use std::ffi::CStr;
use std::sync::atomic::{AtomicI32, Ordering};
use std::sync::{Mutex, MutexGuard, OnceLock};

thread_local! {
    /// Set while the shim works on this thread: nested hooks forward directly.
    static IN_SHIM: Cell<bool> = const { Cell::new(false) };
}

const MAX_FDS: usize = 64;
#[allow(clippy::declare_interior_mutable_const)]
const NO_FD: AtomicI32 = AtomicI32::new(-1);
/// Open fake descriptors (lock-free membership test).
static FAKE_FDS: [AtomicI32; MAX_FDS] = [NO_FD; MAX_FDS];

static CONFIG: OnceLock<Config> = OnceLock::new();
static DEVICE: Mutex<Option<Device>> = Mutex::new(None);

/// Marks the thread as inside the shim for the guard's lifetime.
struct Reentry;

impl Reentry {
    /// None when the thread is already inside the shim (or is being torn down).
    fn enter() -> Option<Reentry> {
        IN_SHIM
            .try_with(|f| if f.replace(true) { None } else { Some(Reentry) })
            .ok()
            .flatten()
    }
}

impl Drop for Reentry {
    fn drop(&mut self) {
        let _ = IN_SHIM.try_with(|f| f.set(false));
    }
}

fn config() -> &'static Config {
    CONFIG.get_or_init(Config::from_env)
}

fn is_fake(fd: c_int) -> bool {
    fd >= 0 && FAKE_FDS.iter().any(|s| s.load(Ordering::Acquire) == fd)
}

fn register(fd: c_int) -> bool {
    FAKE_FDS.iter().any(|s| {
        s.compare_exchange(-1, fd, Ordering::AcqRel, Ordering::Acquire)
            .is_ok()
    })
}

fn unregister(fd: c_int) {
    for s in &FAKE_FDS {
        let _ = s.compare_exchange(fd, -1, Ordering::AcqRel, Ordering::Acquire);
    }
}

fn device() -> MutexGuard<'static, Option<Device>> {
    let mut g = DEVICE.lock().unwrap_or_else(|p| p.into_inner());
    if g.is_none() {
        *g = Some(Device::new(config().clone()));
    }
    g
}

fn set_errno(e: c_int) {
    // SAFETY: errno is thread-local.
    unsafe { *libc::__errno_location() = e };
}

fn errno() -> c_int {
    // SAFETY: errno is thread-local.
    unsafe { *libc::__errno_location() }
}

/// Runs `f` on the device, `None` when it does not exist yet.
fn with_device<R>(f: impl FnOnce(&mut Device) -> R) -> R {
    let mut g = device();
    let dev = g.as_mut().expect("device() creates the device");
    f(dev)
}

fn sleep_until(deadline: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: absolute sleep on CLOCK_MONOTONIC; EINTR just returns early.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        );
    }
}

/// Is this path the fake device? (Only absolute paths: it lives in /dev.)
///
/// # Safety
/// `path` is NULL or a NUL-terminated string.
unsafe fn is_fake_path(path: *const c_char) -> bool {
    if path.is_null() {
        return false;
    }
    // SAFETY: caller's contract.
    let p = unsafe { CStr::from_ptr(path) };
    p.to_bytes() == config().path.as_bytes()
}

fn fake_open(flags: c_int) -> c_int {
    let name = c"fakev4l2";
    let mut mflags = 0;
    if flags & libc::O_CLOEXEC != 0 {
        mflags |= libc::MFD_CLOEXEC;
    }
    // SAFETY: memfd_create with a static name.
    let fd = unsafe { libc::memfd_create(name.as_ptr(), mflags) };
    if fd < 0 {
        return -1;
    }
    if flags & libc::O_NONBLOCK != 0 {
        // SAFETY: plain fcntl on our new descriptor.
        unsafe { libc::fcntl(fd, libc::F_SETFL, libc::O_NONBLOCK) };
    }
    match with_device(|d| d.open(fd, now_ns())) {
        Ok(_) if register(fd) => fd,
        Ok(_) => {
            with_device(|d| d.close(fd));
            // SAFETY: our descriptor.
            unsafe { (real::close())(fd) };
            set_errno(libc::EMFILE);
            -1
        }
        Err(e) => {
            // SAFETY: our descriptor.
            unsafe { (real::close())(fd) };
            set_errno(e);
            -1
        }
    }
}

/// Opens the fake device when `path` names it and the thread is not inside
/// the shim; `None` means "forward".
///
/// # Safety
/// `path` is NULL or a NUL-terminated string.
unsafe fn maybe_open(path: *const c_char, flags: c_int) -> Option<c_int> {
    let _g = Reentry::enter()?;
    // SAFETY: caller's contract.
    if unsafe { is_fake_path(path) } {
        Some(fake_open(flags))
    } else {
        None
    }
}

/// # Safety
/// As libc's `open`.
#[no_mangle]
pub unsafe extern "C" fn open(path: *const c_char, flags: c_int, mode: c_uint) -> c_int {
    // SAFETY: forwarded contract.
    unsafe { maybe_open(path, flags).unwrap_or_else(|| (real::open())(path, flags, mode)) }
}

/// # Safety
/// As libc's `open64`.
#[no_mangle]
pub unsafe extern "C" fn open64(path: *const c_char, flags: c_int, mode: c_uint) -> c_int {
    // SAFETY: forwarded contract.
    unsafe { maybe_open(path, flags).unwrap_or_else(|| (real::open64())(path, flags, mode)) }
}

/// # Safety
/// As glibc's `__open_2` (fortified `open` without a mode).
#[no_mangle]
pub unsafe extern "C" fn __open_2(path: *const c_char, flags: c_int) -> c_int {
    // SAFETY: forwarded contract.
    unsafe { maybe_open(path, flags).unwrap_or_else(|| (real::open_2())(path, flags)) }
}

/// # Safety
/// As glibc's `__open64_2`.
#[no_mangle]
pub unsafe extern "C" fn __open64_2(path: *const c_char, flags: c_int) -> c_int {
    // SAFETY: forwarded contract.
    unsafe { maybe_open(path, flags).unwrap_or_else(|| (real::open64_2())(path, flags)) }
}

/// # Safety
/// As libc's `openat`.
#[no_mangle]
pub unsafe extern "C" fn openat(
    dirfd: c_int,
    path: *const c_char,
    flags: c_int,
    mode: c_uint,
) -> c_int {
    // SAFETY: forwarded contract (the fake path is absolute, so dirfd is irrelevant).
    unsafe { maybe_open(path, flags).unwrap_or_else(|| (real::openat())(dirfd, path, flags, mode)) }
}

/// # Safety
/// As libc's `openat64`.
#[no_mangle]
pub unsafe extern "C" fn openat64(
    dirfd: c_int,
    path: *const c_char,
    flags: c_int,
    mode: c_uint,
) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        maybe_open(path, flags).unwrap_or_else(|| (real::openat64())(dirfd, path, flags, mode))
    }
}

/// # Safety
/// As libc's `close`.
#[no_mangle]
pub unsafe extern "C" fn close(fd: c_int) -> c_int {
    if is_fake(fd) {
        if let Some(_g) = Reentry::enter() {
            unregister(fd);
            with_device(|d| d.close(fd));
        }
    }
    // SAFETY: forwarded contract.
    unsafe { (real::close())(fd) }
}

/// A fake ioctl, or `None` to forward.
fn maybe_ioctl(fd: c_int, req: c_ulong, arg: *mut c_void) -> Option<c_int> {
    if !is_fake(fd) {
        return None;
    }
    let _g = Reentry::enter()?;
    let req = req as u32;
    let blocking = req == crate::abi::VIDIOC_DQBUF && {
        // SAFETY: F_GETFL on our descriptor.
        let fl = unsafe { libc::fcntl(fd, libc::F_GETFL) };
        fl >= 0 && fl & libc::O_NONBLOCK == 0
    };
    loop {
        let now = now_ns();
        // SAFETY: arg points to the request's struct (the caller's contract).
        let r = with_device(|d| unsafe { d.ioctl(fd, req, arg, now) });
        match r {
            Ok(v) => return Some(v),
            Err(libc::EAGAIN) if blocking => {
                let next = with_device(|d| d.poll_state(fd, libc::POLLIN, now_ns()).1);
                sleep_until(next.unwrap_or(now + 10_000_000).min(now + 100_000_000));
            }
            Err(e) => {
                set_errno(e);
                return Some(-1);
            }
        }
    }
}

/// # Safety
/// As libc's `ioctl`.
#[no_mangle]
pub unsafe extern "C" fn ioctl(fd: c_int, req: c_ulong, arg: *mut c_void) -> c_int {
    // SAFETY: forwarded contract.
    maybe_ioctl(fd, req, arg).unwrap_or_else(|| unsafe { (real::ioctl())(fd, req, arg) })
}

/// `syscall(2)`: the `v4l` crate issues its ioctls as `syscall(SYS_ioctl, ..)`.
/// Only that number on a fake descriptor is answered here.
///
/// # Safety
/// As libc's `syscall`. Declared with six fixed arguments, which on the
/// x86_64 and aarch64 Linux ABIs sit in the same registers as the variadic ones.
#[no_mangle]
pub unsafe extern "C" fn syscall(
    n: c_long,
    a1: c_long,
    a2: c_long,
    a3: c_long,
    a4: c_long,
    a5: c_long,
    a6: c_long,
) -> c_long {
    if n == libc::SYS_ioctl {
        if let Some(r) = maybe_ioctl(a1 as c_int, a2 as c_ulong, a3 as *mut c_void) {
            return c_long::from(r);
        }
    }
    // SAFETY: forwarded contract.
    unsafe { (real::syscall())(n, a1, a2, a3, a4, a5, a6) }
}

fn maybe_mmap(len: size_t, fd: c_int, off: off_t) -> Option<Result<(), c_int>> {
    if !is_fake(fd) {
        return None;
    }
    let _g = Reentry::enter()?;
    Some(with_device(|d| d.mmap_check(fd, len, off, now_ns())).map(|_| ()))
}

/// # Safety
/// As libc's `mmap`.
#[no_mangle]
pub unsafe extern "C" fn mmap(
    addr: *mut c_void,
    len: size_t,
    prot: c_int,
    flags: c_int,
    fd: c_int,
    off: off_t,
) -> *mut c_void {
    if let Some(Err(e)) = maybe_mmap(len, fd, off) {
        set_errno(e);
        return libc::MAP_FAILED;
    }
    // SAFETY: forwarded contract; a fake descriptor is a memfd holding the buffers.
    unsafe { (real::mmap())(addr, len, prot, flags, fd, off) }
}

/// # Safety
/// As libc's `mmap64`.
#[no_mangle]
pub unsafe extern "C" fn mmap64(
    addr: *mut c_void,
    len: size_t,
    prot: c_int,
    flags: c_int,
    fd: c_int,
    off: off_t,
) -> *mut c_void {
    if let Some(Err(e)) = maybe_mmap(len, fd, off) {
        set_errno(e);
        return libc::MAP_FAILED;
    }
    // SAFETY: forwarded contract.
    unsafe { (real::mmap64())(addr, len, prot, flags, fd, off) }
}

/// # Safety
/// As libc's `read`. The fake device has no read() I/O (it advertises
/// streaming only), so reads of it fail with EINVAL as the kernel's would.
#[no_mangle]
pub unsafe extern "C" fn read(fd: c_int, buf: *mut c_void, n: size_t) -> ssize_t {
    if is_fake(fd) {
        if let Some(_g) = Reentry::enter() {
            set_errno(libc::EINVAL);
            return -1;
        }
    }
    // SAFETY: forwarded contract.
    unsafe { (real::read())(fd, buf, n) }
}

/// # Safety
/// As libc's `poll`. Fake descriptors are answered by the device model,
/// the others by the real poll (in slices, when both are mixed).
#[no_mangle]
pub unsafe extern "C" fn poll(fds: *mut pollfd, nfds: nfds_t, timeout: c_int) -> c_int {
    if fds.is_null() || nfds == 0 {
        // SAFETY: forwarded contract.
        return unsafe { (real::poll())(fds, nfds, timeout) };
    }
    // SAFETY: the caller passes nfds entries.
    let set = unsafe { std::slice::from_raw_parts_mut(fds, nfds as usize) };
    if !set.iter().any(|p| is_fake(p.fd)) {
        // SAFETY: forwarded contract.
        return unsafe { (real::poll())(fds, nfds, timeout) };
    }
    let Some(_g) = Reentry::enter() else {
        // SAFETY: forwarded contract.
        return unsafe { (real::poll())(fds, nfds, timeout) };
    };
    let start = now_ns();
    let deadline = (timeout >= 0).then(|| start + timeout as u64 * 1_000_000);
    loop {
        let now = now_ns();
        let mut ready = 0;
        let mut next_event: Option<u64> = None;
        let mut others = false;
        for p in set.iter_mut() {
            if is_fake(p.fd) {
                let (rev, next) = with_device(|d| d.poll_state(p.fd, p.events, now));
                p.revents = rev;
                if rev != 0 {
                    ready += 1;
                }
                if let Some(n) = next {
                    next_event = Some(next_event.map_or(n, |m: u64| m.min(n)));
                }
            } else {
                p.revents = 0;
                others |= p.fd >= 0;
            }
        }
        let expired = deadline.is_some_and(|d| now >= d);
        // How long the real poll of the other descriptors may wait.
        let wait_ns = if ready > 0 || expired {
            0
        } else {
            let until = [next_event, deadline, Some(now + 50_000_000)]
                .into_iter()
                .flatten()
                .min()
                .unwrap_or(now);
            until.saturating_sub(now)
        };
        if others {
            // Hide the fake descriptors from the kernel (negative fds are ignored).
            let fake: Vec<bool> = set.iter().map(|p| is_fake(p.fd)).collect();
            for (p, &f) in set.iter_mut().zip(&fake) {
                if f {
                    p.fd = !p.fd;
                }
            }
            let ms = wait_ns.div_ceil(1_000_000).min(i32::MAX as u64) as c_int;
            // SAFETY: the caller's array.
            let r = unsafe { (real::poll())(fds, nfds, ms) };
            let err = errno();
            for (p, &f) in set.iter_mut().zip(&fake) {
                if f {
                    p.fd = !p.fd;
                }
            }
            if r < 0 {
                set_errno(err);
                return r;
            }
            ready += r;
            // The kernel cleared the hidden entries' revents; recompute them.
            if r > 0 {
                let now = now_ns();
                for p in set.iter_mut() {
                    if is_fake(p.fd) {
                        p.revents = with_device(|d| d.poll_state(p.fd, p.events, now)).0;
                    }
                }
                return set.iter().filter(|p| p.revents != 0).count() as c_int;
            }
        } else if wait_ns > 0 {
            sleep_until(now + wait_ns);
        }
        if ready > 0 || expired {
            return ready;
        }
    }
}
