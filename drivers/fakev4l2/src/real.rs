//! The functions the shim hides: the next definitions after it in the lookup
//! order (libc's), found with `dlsym(RTLD_NEXT)` once and cached.

use libc::{c_char, c_int, c_long, c_ulong, c_void, nfds_t, off_t, pollfd, size_t, ssize_t};
use std::sync::atomic::{AtomicUsize, Ordering};

macro_rules! real_fn {
    ($name:ident, $sym:literal, $ty:ty) => {
        pub fn $name() -> $ty {
            static CACHE: AtomicUsize = AtomicUsize::new(0);
            let mut p = CACHE.load(Ordering::Acquire);
            if p == 0 {
                // SAFETY: dlsym with a NUL-terminated name; RTLD_NEXT skips this library.
                p = unsafe { libc::dlsym(libc::RTLD_NEXT, concat!($sym, "\0").as_ptr().cast()) }
                    as usize;
                if p == 0 {
                    // Without libc's definition nothing can work; this is a broken link.
                    let msg = concat!("fakev4l2: dlsym(RTLD_NEXT, ", $sym, ") failed\n");
                    // SAFETY: writing a static buffer to stderr.
                    unsafe {
                        libc::write(2, msg.as_ptr().cast(), msg.len());
                        libc::abort();
                    }
                }
                CACHE.store(p, Ordering::Release);
            }
            // SAFETY: p is the address of libc's function of this exact signature.
            unsafe { std::mem::transmute::<usize, $ty>(p) }
        }
    };
}

pub type OpenFn = unsafe extern "C" fn(*const c_char, c_int, ...) -> c_int;
pub type Open2Fn = unsafe extern "C" fn(*const c_char, c_int) -> c_int;
pub type OpenatFn = unsafe extern "C" fn(c_int, *const c_char, c_int, ...) -> c_int;
pub type CloseFn = unsafe extern "C" fn(c_int) -> c_int;
pub type IoctlFn = unsafe extern "C" fn(c_int, c_ulong, ...) -> c_int;
pub type SyscallFn = unsafe extern "C" fn(c_long, ...) -> c_long;
pub type MmapFn =
    unsafe extern "C" fn(*mut c_void, size_t, c_int, c_int, c_int, off_t) -> *mut c_void;
pub type PollFn = unsafe extern "C" fn(*mut pollfd, nfds_t, c_int) -> c_int;
pub type ReadFn = unsafe extern "C" fn(c_int, *mut c_void, size_t) -> ssize_t;

real_fn!(open, "open", OpenFn);
real_fn!(open64, "open64", OpenFn);
real_fn!(open_2, "__open_2", Open2Fn);
real_fn!(open64_2, "__open64_2", Open2Fn);
real_fn!(openat, "openat", OpenatFn);
real_fn!(openat64, "openat64", OpenatFn);
real_fn!(close, "close", CloseFn);
real_fn!(ioctl, "ioctl", IoctlFn);
real_fn!(syscall, "syscall", SyscallFn);
real_fn!(mmap, "mmap", MmapFn);
real_fn!(mmap64, "mmap64", MmapFn);
real_fn!(poll, "poll", PollFn);
real_fn!(read, "read", ReadFn);
