//! The C ABI over [`crate::Client`], declared in `clients/c/layoutd_client.h`
//! (hand-written; `tests/c_abi.rs` compiles a C file calling every function
//! with the header's types, links it against the cdylib and compares the
//! exported symbols with the header's declarations).
//!
//! Conventions: every function returns a `layoutd_result` code (0 = OK)
//! and writes its results through out-pointers; on an error
//! `layoutd_last_error()` gives the message of the calling thread's last
//! failure. Null pointers are refused with `LAYOUTD_ERR_INVALID_ARGUMENT`,
//! never dereferenced; a panic inside is caught at the boundary and becomes
//! `LAYOUTD_ERR_PANIC`. Timeouts are milliseconds, negative = forever (as
//! poll(2)). Messages are the structs of `clients/c/layoutd_ipc.h`, copied
//! into the caller's memory.

use std::cell::RefCell;
use std::ffi::{c_char, c_int, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use std::time::Duration;

use crate::{
    AlignedPose, AlignmentStatus, Client, ConnectError, ControlError, LabelsHeader,
    LabelsSubscriber, Layout, LidarSample, ReceiveError, ScanHeader, ScanSubscriber,
    SubscribeError, Subscriber,
};

/// Success.
pub const LAYOUTD_OK: c_int = 0;
/// A null pointer or an argument that is not valid (not UTF-8, ...).
pub const LAYOUTD_ERR_INVALID_ARGUMENT: c_int = 1;
/// The layoutd config (or the iceoryx2 config it names) is unreadable or invalid.
pub const LAYOUTD_ERR_CONFIG: c_int = 2;
/// No publisher (no layoutd) under the root at the iceoryx2 root path.
pub const LAYOUTD_ERR_NO_SERVICE: c_int = 3;
/// A publisher is attached but nothing arrived within the timeout.
pub const LAYOUTD_ERR_NO_MESSAGES: c_int = 4;
/// Another user's iceoryx2 files (iceoryx2 grants access to the owner only).
pub const LAYOUTD_ERR_PERMISSION: c_int = 5;
/// The services speak another schema version.
pub const LAYOUTD_ERR_SCHEMA_MISMATCH: c_int = 6;
/// The caller's buffer was too small: the message was cut to it.
pub const LAYOUTD_ERR_TRUNCATED: c_int = 7;
/// The daemon answered that the command failed, or did not answer in time.
pub const LAYOUTD_ERR_REFUSED: c_int = 8;
/// A signal interrupted the wait.
pub const LAYOUTD_ERR_INTERRUPTED: c_int = 9;
/// Any other iceoryx2 failure.
pub const LAYOUTD_ERR_IPC: c_int = 10;
/// A bug: a panic was caught at the boundary.
pub const LAYOUTD_ERR_PANIC: c_int = 11;

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

/// A failure: its code and message.
struct Failure(c_int, String);

fn set_last_error(text: &str) {
    // An interior NUL cannot come from our messages; replace it anyway.
    let c = CString::new(text.replace('\0', "?")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

/// Runs `f`, catching panics, recording the failure's message.
fn guard(f: impl FnOnce() -> Result<c_int, Failure>) -> c_int {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(code)) => code,
        Ok(Err(Failure(code, text))) => {
            set_last_error(&text);
            code
        }
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown".to_string());
            set_last_error(&format!("layoutd-client panicked (a bug): {what}"));
            LAYOUTD_ERR_PANIC
        }
    }
}

fn null(what: &str) -> Failure {
    Failure(
        LAYOUTD_ERR_INVALID_ARGUMENT,
        format!("{what} is a null pointer"),
    )
}

/// A timeout in ms, negative: forever.
fn timeout(ms: i32) -> Duration {
    if ms < 0 {
        Duration::MAX
    } else {
        Duration::from_millis(ms as u64)
    }
}

fn connect_failure(e: ConnectError) -> Failure {
    let code = match &e {
        ConnectError::Config { .. } => LAYOUTD_ERR_CONFIG,
        ConnectError::PermissionDenied(_) => LAYOUTD_ERR_PERMISSION,
        ConnectError::SchemaMismatch(_) => LAYOUTD_ERR_SCHEMA_MISMATCH,
        ConnectError::Ipc {
            source: crate::IpcError::Config { .. },
            ..
        } => LAYOUTD_ERR_CONFIG,
        ConnectError::Ipc { .. } => LAYOUTD_ERR_IPC,
    };
    Failure(code, e.to_string())
}

fn subscribe_failure(e: SubscribeError) -> Failure {
    let code = match &e {
        SubscribeError::PermissionDenied(_) => LAYOUTD_ERR_PERMISSION,
        SubscribeError::SchemaMismatch(_) => LAYOUTD_ERR_SCHEMA_MISMATCH,
        SubscribeError::Ipc(_) => LAYOUTD_ERR_IPC,
    };
    Failure(code, e.to_string())
}

fn receive_failure(e: ReceiveError) -> Failure {
    let code = match &e {
        ReceiveError::NoService(_) => LAYOUTD_ERR_NO_SERVICE,
        ReceiveError::NoMessagesYet(_) => LAYOUTD_ERR_NO_MESSAGES,
        ReceiveError::PermissionDenied(_) => LAYOUTD_ERR_PERMISSION,
        ReceiveError::Interrupted => LAYOUTD_ERR_INTERRUPTED,
        ReceiveError::Ipc(_) => LAYOUTD_ERR_IPC,
    };
    Failure(code, e.to_string())
}

fn control_failure(e: ControlError) -> Failure {
    let code = match &e {
        ControlError::NoService(_) => LAYOUTD_ERR_NO_SERVICE,
        ControlError::NoAnswer { .. } | ControlError::Refused { .. } => LAYOUTD_ERR_REFUSED,
        ControlError::PermissionDenied(_) => LAYOUTD_ERR_PERMISSION,
        ControlError::SchemaMismatch(_) => LAYOUTD_ERR_SCHEMA_MISMATCH,
        ControlError::Interrupted => LAYOUTD_ERR_INTERRUPTED,
        ControlError::Ipc(_) => LAYOUTD_ERR_IPC,
    };
    Failure(code, e.to_string())
}

/// The opaque client of the C ABI.
pub struct LayoutdClient {
    client: Client,
    /// The root as C text, for `layoutd_client_root`.
    root: CString,
}

/// The message of the calling thread's last failure ("" when none); valid
/// until the next failing call on this thread.
#[no_mangle]
pub extern "C" fn layoutd_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// The schema version this library speaks (`LAYOUTD_SCHEMA_VERSION` of
/// the header it was built with).
#[no_mangle]
pub extern "C" fn layoutd_schema_version() -> u32 {
    crate::SCHEMA_VERSION
}

/// Connects with the layoutd config at `config_path` (NULL: found as
/// layoutd finds it). `*out` is set on success only.
///
/// # Safety
/// `config_path` is NULL or a NUL-terminated string; `out` is NULL or
/// points to writable memory for a pointer.
#[no_mangle]
pub unsafe extern "C" fn layoutd_client_connect(
    config_path: *const c_char,
    out: *mut *mut LayoutdClient,
) -> c_int {
    guard(|| {
        if out.is_null() {
            return Err(null("out"));
        }
        let path = if config_path.is_null() {
            None
        } else {
            // SAFETY: non-null, NUL-terminated by the contract.
            let s = unsafe { CStr::from_ptr(config_path) };
            Some(s.to_str().map_err(|_| {
                Failure(
                    LAYOUTD_ERR_INVALID_ARGUMENT,
                    "config_path is not UTF-8".into(),
                )
            })?)
        };
        let client = Client::connect(path.map(Path::new)).map_err(connect_failure)?;
        // Roots are ASCII letters, digits and "_-./" (the config checks it).
        let root = CString::new(client.root()).unwrap_or_default();
        // SAFETY: `out` is non-null and writable by the contract.
        unsafe { *out = Box::into_raw(Box::new(LayoutdClient { client, root })) };
        Ok(LAYOUTD_OK)
    })
}

/// Frees a client (NULL: nothing). Its subscribers stay usable.
///
/// # Safety
/// `client` is NULL or a pointer from [`layoutd_client_connect`] not yet freed.
#[no_mangle]
pub unsafe extern "C" fn layoutd_client_free(client: *mut LayoutdClient) {
    if client.is_null() {
        return;
    }
    let _ = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: from Box::into_raw, freed once by the contract.
        drop(unsafe { Box::from_raw(client) });
    }));
}

/// The service root the client connected to (valid while the client
/// lives; "" for NULL).
///
/// # Safety
/// `client` is NULL or a live client.
#[no_mangle]
pub unsafe extern "C" fn layoutd_client_root(client: *const LayoutdClient) -> *const c_char {
    // SAFETY: NULL or a live client by the contract.
    match unsafe { client.as_ref() } {
        Some(c) => c.root.as_ptr(),
        None => c"".as_ptr(),
    }
}

/// Status (`*out`, may be NULL) over the control service.
///
/// # Safety
/// `client` is a live client; `out` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn layoutd_client_status(
    client: *mut LayoutdClient,
    timeout_ms: i32,
    out: *mut AlignmentStatus,
) -> c_int {
    guard(|| {
        // SAFETY: NULL or a live client by the contract.
        let c = unsafe { client.as_ref() }.ok_or_else(|| null("client"))?;
        let s = c
            .client
            .status(timeout(timeout_ms))
            .map_err(control_failure)?;
        if !out.is_null() {
            // SAFETY: non-null, writable by the contract.
            unsafe { out.write(s) };
        }
        Ok(LAYOUTD_OK)
    })
}

/// Asks the daemon to re-align; its status after the request in `*out`
/// (may be NULL).
///
/// # Safety
/// As [`layoutd_client_status`].
#[no_mangle]
pub unsafe extern "C" fn layoutd_client_realign(
    client: *mut LayoutdClient,
    timeout_ms: i32,
    out: *mut AlignmentStatus,
) -> c_int {
    guard(|| {
        // SAFETY: NULL or a live client by the contract.
        let c = unsafe { client.as_ref() }.ok_or_else(|| null("client"))?;
        let r = c
            .client
            .realign(timeout(timeout_ms))
            .map_err(control_failure)?;
        if !out.is_null() {
            // SAFETY: non-null, writable by the contract.
            unsafe { out.write(r.status) };
        }
        Ok(LAYOUTD_OK)
    })
}

/// The fixed-size topics: open, wait for a publisher, receive, free.
macro_rules! struct_topic {
    ($handle:ident, $msg:ty, $open:ident, $wait:ident, $receive:ident, $free:ident, $sub:ident, $what:literal) => {
        #[doc = concat!("The opaque ", $what, " subscriber of the C ABI.")]
        pub struct $handle(Subscriber<$msg>);

        #[doc = concat!("Opens a ", $what, " subscriber; `*out` is set on success only.")]
        ///
        /// # Safety
        /// `client` is a live client; `out` is NULL or writable.
        #[no_mangle]
        pub unsafe extern "C" fn $open(
            client: *mut LayoutdClient,
            out: *mut *mut $handle,
        ) -> c_int {
            guard(|| {
                // SAFETY: NULL or a live client by the contract.
                let c = unsafe { client.as_ref() }.ok_or_else(|| null("client"))?;
                if out.is_null() {
                    return Err(null("out"));
                }
                let s = c.client.$sub().map_err(subscribe_failure)?;
                // SAFETY: non-null, writable by the contract.
                unsafe { *out = Box::into_raw(Box::new($handle(s))) };
                Ok(LAYOUTD_OK)
            })
        }

        /// Waits until a publisher is attached (or a message is queued).
        ///
        /// # Safety
        /// `sub` is a live subscriber.
        #[no_mangle]
        pub unsafe extern "C" fn $wait(sub: *mut $handle, timeout_ms: i32) -> c_int {
            guard(|| {
                // SAFETY: NULL or a live subscriber by the contract.
                let s = unsafe { sub.as_ref() }.ok_or_else(|| null("subscriber"))?;
                s.0.wait_for_publisher(timeout(timeout_ms))
                    .map_err(receive_failure)?;
                Ok(LAYOUTD_OK)
            })
        }

        /// Receives the next message into `*out`, waiting up to `timeout_ms`.
        ///
        /// # Safety
        /// `sub` is a live subscriber; `out` is NULL or writable.
        #[no_mangle]
        pub unsafe extern "C" fn $receive(
            sub: *mut $handle,
            timeout_ms: i32,
            out: *mut $msg,
        ) -> c_int {
            guard(|| {
                // SAFETY: NULL or a live subscriber by the contract.
                let s = unsafe { sub.as_ref() }.ok_or_else(|| null("subscriber"))?;
                if out.is_null() {
                    return Err(null("out"));
                }
                s.0.receive_with(timeout(timeout_ms), |m| {
                    // SAFETY: non-null and writable by the contract; the
                    // sample's memory does not overlap the caller's.
                    unsafe { core::ptr::copy_nonoverlapping(m, out, 1) }
                })
                .map_err(receive_failure)?;
                Ok(LAYOUTD_OK)
            })
        }

        /// Frees a subscriber (NULL: nothing).
        ///
        /// # Safety
        /// `sub` is NULL or a subscriber not yet freed.
        #[no_mangle]
        pub unsafe extern "C" fn $free(sub: *mut $handle) {
            if sub.is_null() {
                return;
            }
            let _ = catch_unwind(AssertUnwindSafe(|| {
                // SAFETY: from Box::into_raw, freed once by the contract.
                drop(unsafe { Box::from_raw(sub) });
            }));
        }
    };
}

struct_topic!(
    LayoutdPoseSubscriber,
    AlignedPose,
    layoutd_pose_subscriber_open,
    layoutd_pose_wait_for_publisher,
    layoutd_pose_receive,
    layoutd_pose_subscriber_free,
    pose_subscriber,
    "pose"
);
struct_topic!(
    LayoutdLayoutSubscriber,
    Layout,
    layoutd_layout_subscriber_open,
    layoutd_layout_wait_for_publisher,
    layoutd_layout_receive,
    layoutd_layout_subscriber_free,
    layout_subscriber,
    "layout"
);
struct_topic!(
    LayoutdAlignmentSubscriber,
    AlignmentStatus,
    layoutd_alignment_subscriber_open,
    layoutd_alignment_wait_for_publisher,
    layoutd_alignment_receive,
    layoutd_alignment_subscriber_free,
    alignment_subscriber,
    "alignment status"
);

/// The header + slice topics: open, wait for a publisher, receive into the
/// caller's buffer (cut to `capacity` elements: `LAYOUTD_ERR_TRUNCATED`,
/// `*count` the full number), free.
macro_rules! slice_topic {
    ($handle:ident, $sub_ty:ty, $header:ty, $elem:ty, $open:ident, $wait:ident, $receive:ident, $free:ident, $sub:ident, $what:literal) => {
        #[doc = concat!("The opaque ", $what, " subscriber of the C ABI.")]
        pub struct $handle($sub_ty);

        #[doc = concat!("Opens a ", $what, " subscriber; `*out` is set on success only.")]
        ///
        /// # Safety
        /// `client` is a live client; `out` is NULL or writable.
        #[no_mangle]
        pub unsafe extern "C" fn $open(
            client: *mut LayoutdClient,
            out: *mut *mut $handle,
        ) -> c_int {
            guard(|| {
                // SAFETY: NULL or a live client by the contract.
                let c = unsafe { client.as_ref() }.ok_or_else(|| null("client"))?;
                if out.is_null() {
                    return Err(null("out"));
                }
                let s = c.client.$sub().map_err(subscribe_failure)?;
                // SAFETY: non-null, writable by the contract.
                unsafe { *out = Box::into_raw(Box::new($handle(s))) };
                Ok(LAYOUTD_OK)
            })
        }

        /// Waits until a publisher is attached (or a message is queued).
        ///
        /// # Safety
        /// `sub` is a live subscriber.
        #[no_mangle]
        pub unsafe extern "C" fn $wait(sub: *mut $handle, timeout_ms: i32) -> c_int {
            guard(|| {
                // SAFETY: NULL or a live subscriber by the contract.
                let s = unsafe { sub.as_ref() }.ok_or_else(|| null("subscriber"))?;
                s.0.wait_for_publisher(timeout(timeout_ms))
                    .map_err(receive_failure)?;
                Ok(LAYOUTD_OK)
            })
        }

        /// Receives the next message: the header into `*header`, up to
        /// `capacity` elements into `items` (NULL when `capacity` is 0),
        /// the number published into `*count`.
        ///
        /// # Safety
        /// `sub` is a live subscriber; `header` and `count` are NULL or
        /// writable; `items` is NULL or writable for `capacity` elements.
        #[no_mangle]
        pub unsafe extern "C" fn $receive(
            sub: *mut $handle,
            timeout_ms: i32,
            header: *mut $header,
            items: *mut $elem,
            capacity: usize,
            count: *mut usize,
        ) -> c_int {
            guard(|| {
                // SAFETY: NULL or a live subscriber by the contract.
                let s = unsafe { sub.as_ref() }.ok_or_else(|| null("subscriber"))?;
                if header.is_null() {
                    return Err(null("header"));
                }
                if count.is_null() {
                    return Err(null("count"));
                }
                if items.is_null() && capacity > 0 {
                    return Err(null("items (with a capacity above 0)"));
                }
                let (n, copied) =
                    s.0.receive_with(timeout(timeout_ms), |h, e| {
                        let copied = e.len().min(capacity);
                        // SAFETY: header is non-null and writable; items is
                        // writable for `capacity >= copied` elements (or
                        // copied is 0); the sample's memory does not overlap
                        // the caller's.
                        unsafe {
                            header.write(*h);
                            if copied > 0 {
                                core::ptr::copy_nonoverlapping(e.as_ptr(), items, copied);
                            }
                        }
                        (e.len(), copied)
                    })
                    .map_err(receive_failure)?;
                // SAFETY: non-null, writable by the contract.
                unsafe { count.write(n) };
                if copied < n {
                    return Err(Failure(
                        LAYOUTD_ERR_TRUNCATED,
                        format!(
                            "{} has {n} elements, the buffer {capacity}: cut to {copied}",
                            s.0.service_name()
                        ),
                    ));
                }
                Ok(LAYOUTD_OK)
            })
        }

        /// Frees a subscriber (NULL: nothing).
        ///
        /// # Safety
        /// `sub` is NULL or a subscriber not yet freed.
        #[no_mangle]
        pub unsafe extern "C" fn $free(sub: *mut $handle) {
            if sub.is_null() {
                return;
            }
            let _ = catch_unwind(AssertUnwindSafe(|| {
                // SAFETY: from Box::into_raw, freed once by the contract.
                drop(unsafe { Box::from_raw(sub) });
            }));
        }
    };
}

slice_topic!(
    LayoutdScanSubscriber,
    ScanSubscriber,
    ScanHeader,
    LidarSample,
    layoutd_scan_subscriber_open,
    layoutd_scan_wait_for_publisher,
    layoutd_scan_receive,
    layoutd_scan_subscriber_free,
    scan_subscriber,
    "scan"
);
slice_topic!(
    LayoutdLabelsSubscriber,
    LabelsSubscriber,
    LabelsHeader,
    u8,
    layoutd_labels_subscriber_open,
    layoutd_labels_wait_for_publisher,
    layoutd_labels_receive,
    layoutd_labels_subscriber_free,
    labels_subscriber,
    "labels"
);
