//! The pose path's thread priority (docs/design.md §2.4): the ingest and
//! engine threads carry every keyframe from the scan to the pose, and a
//! CPU-bound process beside the daemon (a navigation stack) would otherwise
//! share the cores with them evenly and delay poses by tens of
//! milliseconds. Under `SCHED_FIFO` they preempt every normal process; the
//! kernel's real-time throttling (`sched_rt_runtime_us`, 95 % by default)
//! still leaves the rest of the system a share, and the watchdog restarts a
//! daemon whose engine stops making progress.
//!
//! The priority comes from the unit (`CPUSchedulingPolicy=fifo`, inherited
//! by every thread) or from `daemon.scheduling.pose_priority`, which the
//! threads set on themselves. A new thread inherits its creator's policy,
//! so the front end's helper thread runs at the engine thread's priority.

use std::fmt;

/// A thread's scheduling, as the kernel reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheduling {
    /// `SCHED_FIFO` at this priority.
    Fifo(i32),
    /// `SCHED_RR` at this priority.
    RoundRobin(i32),
    /// `SCHED_OTHER` (or `SCHED_BATCH`/`SCHED_IDLE`) at this nice value.
    Normal {
        /// The kernel's policy number.
        policy: i32,
        /// Nice value.
        nice: i32,
    },
}

impl Scheduling {
    /// The calling thread's scheduling.
    pub fn current() -> Self {
        // SAFETY: both calls only read the calling thread's attributes;
        // `param` is a valid, writable sched_param.
        let (policy, prio) = unsafe {
            let policy = libc::sched_getscheduler(0);
            let mut param = libc::sched_param { sched_priority: 0 };
            libc::sched_getparam(0, &mut param);
            (policy, param.sched_priority)
        };
        match policy {
            libc::SCHED_FIFO => Self::Fifo(prio),
            libc::SCHED_RR => Self::RoundRobin(prio),
            policy => Self::Normal {
                policy,
                // SAFETY: reads the calling thread's nice value (on Linux,
                // PRIO_PROCESS with 0 is the calling thread).
                nice: unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) },
            },
        }
    }

    /// Real-time (`SCHED_FIFO` or `SCHED_RR`).
    pub fn is_realtime(&self) -> bool {
        !matches!(self, Self::Normal { .. })
    }
}

impl fmt::Display for Scheduling {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Fifo(p) => write!(f, "SCHED_FIFO priority {p}"),
            Self::RoundRobin(p) => write!(f, "SCHED_RR priority {p}"),
            Self::Normal { policy, nice } => {
                let name = match *policy {
                    libc::SCHED_OTHER => "SCHED_OTHER",
                    libc::SCHED_BATCH => "SCHED_BATCH",
                    libc::SCHED_IDLE => "SCHED_IDLE",
                    _ => "policy",
                };
                write!(f, "{name} nice {nice}")
            }
        }
    }
}

/// Gives the calling thread `SCHED_FIFO` at `priority` (1..=99).
pub fn set_fifo(priority: u32) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: priority.min(99) as i32,
    };
    // SAFETY: on Linux pid 0 is the calling thread; `param` is valid.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// The soft `RLIMIT_RTPRIO`: the highest real-time priority an
/// unprivileged process may take (`LimitRTPRIO=` in a unit).
fn rtprio_limit() -> Option<u64> {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: writes into `r`, a valid rlimit.
    (unsafe { libc::getrlimit(libc::RLIMIT_RTPRIO, &mut r) } == 0).then_some(r.rlim_cur)
}

/// Applies `daemon.scheduling.pose_priority` to the calling thread, one of
/// the pose path's (`thread` names it in the log), and says what it runs
/// at: 0 keeps what the process was started with. Never fails: a refusal
/// is logged with its reason and what would allow it.
pub fn pose_thread(thread: &str, pose_priority: u32) -> Scheduling {
    let before = Scheduling::current();
    if pose_priority > 0 && before != Scheduling::Fifo(pose_priority as i32) {
        match set_fifo(pose_priority) {
            Ok(()) => {}
            Err(e) => {
                let limit = rtprio_limit().map_or("unknown".to_string(), |l| l.to_string());
                tracing::warn!(
                    thread,
                    priority = pose_priority,
                    running = %before,
                    "cannot give the {thread} thread SCHED_FIFO priority {pose_priority}: {e} \
                     (needs CAP_SYS_NICE, or RLIMIT_RTPRIO >= {pose_priority}, now {limit}: \
                     LimitRTPRIO= in the unit; a unit with RestrictRealtime=yes refuses it, \
                     use CPUSchedulingPolicy=fifo there); it runs at {before}, and CPU-bound \
                     processes beside layoutd can delay poses"
                );
                return before;
            }
        }
    }
    let now = Scheduling::current();
    if now.is_realtime() {
        tracing::info!(thread, running = %now, "pose path thread runs at {now}");
    } else {
        tracing::info!(
            thread,
            running = %now,
            "pose path thread runs at {now}: CPU-bound processes beside layoutd share the \
             cores with it (set daemon.scheduling.pose_priority, or CPUSchedulingPolicy=fifo \
             in the unit)"
        );
    }
    now
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_current_scheduling_reads_back() {
        let s = Scheduling::current();
        // Whatever the test runs at, it is described, and a normal thread
        // has no real-time priority.
        assert!(!s.to_string().is_empty());
        if let Scheduling::Normal { policy, .. } = s {
            assert_ne!(policy, libc::SCHED_FIFO);
        }
    }

    /// A thread that raises itself to SCHED_FIFO reads it back; where the
    /// test may not (not root, no RLIMIT_RTPRIO), the refusal is the
    /// kernel's EPERM and the thread keeps its scheduling.
    #[test]
    fn pose_thread_takes_fifo_or_says_why_not() {
        std::thread::spawn(|| {
            let before = Scheduling::current();
            let got = pose_thread("test", 1);
            match set_fifo(1) {
                Ok(()) => assert_eq!(got, Scheduling::Fifo(1)),
                Err(e) => {
                    assert_eq!(e.raw_os_error(), Some(libc::EPERM), "{e}");
                    assert_eq!(got, before);
                }
            }
        })
        .join()
        .expect("thread");
    }
}
