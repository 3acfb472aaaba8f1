//! Typed publishers and subscribers, each paired with the event service of
//! the same name: a publisher announces every sample, a subscriber sleeps in
//! a WaitSet until an announcement (or a deadline) arrives. iceoryx2's
//! publish-subscribe has no wake-up of its own.
//!
//! Ports of `ipc::Service` are not `Send`: keep each publisher/subscriber on
//! the thread that created it, or build the [`crate::transport::Ipc`] over
//! `ipc_threadsafe::Service` when a port must move between threads.

use core::fmt::Debug;
use core::mem::MaybeUninit;
use core::time::Duration;
use std::time::Instant;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use iceoryx2::waitset::WaitSetRunResult;

use super::error::IpcError;
use super::settings::{
    EVENT_PUBLISHER_CONNECTED, EVENT_PUBLISHER_DEAD, EVENT_PUBLISHER_DISCONNECTED, EVENT_SAMPLE,
};

/// Why a wait returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitOutcome {
    /// Samples are waiting, or an announcement arrived (a sample, or a
    /// publisher that connected, left or died; `receive` tells which).
    Ready,
    /// The timeout passed without any announcement.
    TimedOut,
    /// SIGINT arrived (or a signal interrupted the wait).
    Interrupted,
    /// SIGTERM arrived (only with iceoryx2's signal handling enabled).
    TerminationRequested,
}

/// Announcements consumed from a subscriber's listener.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Announcements {
    /// Sample announcements (coalesced: one may stand for several samples).
    pub samples: u64,
    /// Publishers that appeared.
    pub publishers_connected: u64,
    /// Publishers that left cleanly.
    pub publishers_disconnected: u64,
    /// Publishers found dead (their process crashed and was cleaned up).
    pub publishers_dead: u64,
}

/// The publisher side's wake-up: a notifier on the paired event service.
#[derive(Debug)]
pub(crate) struct Announcer<S: Service> {
    pub(crate) notifier: Notifier<S>,
}

impl<S: Service> Announcer<S> {
    fn announce(&self, service: &str) -> Result<(), IpcError> {
        self.notifier
            .notify_with_custom_event_id(EventId::new(EVENT_SAMPLE))
            .map(|_| ())
            .map_err(|e| IpcError::Send {
                service: service.to_string(),
                reason: format!("sample sent but the wake-up notification failed ({e:?})"),
            })
    }
}

/// The subscriber side's wake-up: a listener and a WaitSet to sleep in.
#[derive(Debug)]
pub(crate) struct Wakeup<S: Service> {
    pub(crate) listener: Listener<S>,
    pub(crate) waitset: WaitSet<S>,
}

impl<S: Service> Wakeup<S>
where
    Listener<S>: SynchronousMultiplexing,
{
    /// Sleeps in the WaitSet until the listener is signalled or `timeout`.
    pub(crate) fn wait(&self, timeout: Duration) -> Result<WaitOutcome, IpcError> {
        let guard = self
            .waitset
            .attach_notification(&self.listener)
            .map_err(|e| IpcError::Wait {
                reason: format!("cannot attach the listener ({e:?})"),
            })?;
        let mut woke = false;
        let result = self
            .waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&guard) {
                        woke = true;
                    }
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map_err(|e| IpcError::Wait {
                reason: format!("{e:?}"),
            })?;
        drop(guard);
        Ok(match result {
            WaitSetRunResult::Interrupt => WaitOutcome::Interrupted,
            WaitSetRunResult::TerminationRequest => WaitOutcome::TerminationRequested,
            _ if woke => WaitOutcome::Ready,
            _ => WaitOutcome::TimedOut,
        })
    }
}

impl<S: Service> Wakeup<S> {
    pub(crate) fn take(&self) -> Result<Announcements, IpcError> {
        let mut a = Announcements::default();
        self.listener
            .try_wait(|ev| {
                let n = ev.count;
                match ev.id.as_value() {
                    EVENT_SAMPLE => a.samples += n,
                    EVENT_PUBLISHER_CONNECTED => a.publishers_connected += n,
                    EVENT_PUBLISHER_DISCONNECTED => a.publishers_disconnected += n,
                    EVENT_PUBLISHER_DEAD => a.publishers_dead += n,
                    _ => {}
                }
            })
            .map_err(|e| IpcError::Wait {
                reason: format!("listener: {e:?}"),
            })?;
        Ok(a)
    }
}

macro_rules! subscriber_common {
    () => {
        /// The service name.
        pub fn service_name(&self) -> &str {
            &self.service
        }

        /// The listener to attach to the caller's own WaitSet (e.g. with
        /// `attach_deadline` to detect a stale sensor). After a wake-up call
        /// [`Self::take_announcements`] (else the WaitSet wakes again at once)
        /// and drain [`Self::receive`] until it returns `None`.
        pub fn listener(&self) -> &Listener<S> {
            &self.wakeup.listener
        }

        /// Consumes the pending announcements of the listener.
        pub fn take_announcements(&self) -> Result<Announcements, IpcError> {
            self.wakeup.take()
        }

        /// True when samples are queued.
        pub fn has_samples(&self) -> Result<bool, IpcError> {
            self.subscriber
                .has_samples()
                .map_err(|e| IpcError::Receive {
                    service: self.service.clone(),
                    reason: format!("{e:?}"),
                })
        }

        /// Sleeps (in a WaitSet, no polling) until a sample is queued or an
        /// announcement arrives, or `timeout` passes. Consumes the
        /// announcements.
        pub fn wait(&self, timeout: Duration) -> Result<WaitOutcome, IpcError> {
            if self.has_samples()? {
                self.wakeup.take()?;
                return Ok(WaitOutcome::Ready);
            }
            let outcome = self.wakeup.wait(timeout)?;
            self.wakeup.take()?;
            Ok(outcome)
        }
    };
}

macro_rules! receive_timeout {
    ($sample:ty) => {
        /// Receives the next sample, sleeping until one arrives or `timeout`
        /// passes (`Ok(None)`). A signal gives [`IpcError::Interrupted`].
        pub fn receive_timeout(&self, timeout: Duration) -> Result<Option<$sample>, IpcError> {
            let deadline = Instant::now() + timeout;
            loop {
                if let Some(s) = self.receive()? {
                    return Ok(Some(s));
                }
                let left = deadline.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    return Ok(None);
                }
                match self.wait(left)? {
                    WaitOutcome::Ready => {}
                    WaitOutcome::TimedOut => {}
                    WaitOutcome::Interrupted | WaitOutcome::TerminationRequested => {
                        return Err(IpcError::Interrupted)
                    }
                }
            }
        }
    };
}

// ---------------------------------------------------------------- fixed-size

/// Publisher of a fixed-size message `P` (pose, layout, alignment status).
#[derive(Debug)]
pub struct StructPublisher<S: Service, P: Debug + ZeroCopySend + 'static> {
    pub(crate) service: String,
    pub(crate) publisher: Publisher<S, P, ()>,
    pub(crate) announcer: Announcer<S>,
}

impl<S: Service, P: Debug + ZeroCopySend + Copy + 'static> StructPublisher<S, P> {
    /// The service name.
    pub fn service_name(&self) -> &str {
        &self.service
    }

    /// Copies `value` into shared memory, publishes it and wakes the
    /// subscribers. Never blocks: a full subscriber queue drops its oldest.
    /// Returns the number of subscribers that got it.
    pub fn publish(&self, value: &P) -> Result<usize, IpcError> {
        let sample = self.publisher.loan_uninit().map_err(|e| IpcError::Loan {
            service: self.service.clone(),
            reason: format!("{e:?}"),
        })?;
        let sample = sample.write_payload(*value);
        self.send(sample)
    }

    /// Loans a sample initialised with `P::default()` to fill in place (for
    /// large messages such as [`crate::Layout`]); publish it with [`Self::send`].
    pub fn loan_default(&self) -> Result<SampleMut<S, P, ()>, IpcError>
    where
        P: Default,
    {
        self.publisher.loan().map_err(|e| IpcError::Loan {
            service: self.service.clone(),
            reason: format!("{e:?}"),
        })
    }

    /// Publishes a loaned sample and wakes the subscribers.
    pub fn send(&self, sample: SampleMut<S, P, ()>) -> Result<usize, IpcError> {
        let n = sample.send().map_err(|e| IpcError::Send {
            service: self.service.clone(),
            reason: format!("{e:?}"),
        })?;
        self.announcer.announce(&self.service)?;
        Ok(n)
    }
}

/// Subscriber of a fixed-size message `P`.
#[derive(Debug)]
pub struct StructSubscriber<S: Service, P: Debug + ZeroCopySend + 'static> {
    pub(crate) service: String,
    pub(crate) subscriber: Subscriber<S, P, ()>,
    pub(crate) wakeup: Wakeup<S>,
}

impl<S: Service, P: Debug + ZeroCopySend + 'static> StructSubscriber<S, P>
where
    Listener<S>: SynchronousMultiplexing,
{
    subscriber_common!();
    receive_timeout!(Sample<S, P, ()>);

    /// Takes the oldest queued sample without waiting.
    pub fn receive(&self) -> Result<Option<Sample<S, P, ()>>, IpcError> {
        self.subscriber.receive().map_err(|e| IpcError::Receive {
            service: self.service.clone(),
            reason: format!("{e:?}"),
        })
    }
}

// --------------------------------------------------------------------- slices

/// Publisher of a header `H` plus a slice of `E` (scan, frame, labels),
/// written in place in shared memory (zero-copy: nothing is copied after the
/// producer writes it).
#[derive(Debug)]
pub struct SlicePublisher<
    S: Service,
    H: Debug + ZeroCopySend + Default + 'static,
    E: Debug + ZeroCopySend + 'static,
> {
    pub(crate) service: String,
    pub(crate) publisher: Publisher<S, [E], H>,
    pub(crate) announcer: Announcer<S>,
    pub(crate) max_len: usize,
}

/// A loaned, not yet initialised slice sample.
pub struct SliceLoan<
    'p,
    S: Service,
    H: Debug + ZeroCopySend + Default + 'static,
    E: Debug + ZeroCopySend + 'static,
> {
    publisher: &'p SlicePublisher<S, H, E>,
    sample: SampleMutUninit<S, [MaybeUninit<E>], H>,
}

/// An initialised slice sample, ready to send.
pub struct SliceSample<
    'p,
    S: Service,
    H: Debug + ZeroCopySend + Default + 'static,
    E: Debug + ZeroCopySend + 'static,
> {
    publisher: &'p SlicePublisher<S, H, E>,
    sample: SampleMut<S, [E], H>,
}

impl<
        S: Service,
        H: Debug + ZeroCopySend + Default + 'static,
        E: Debug + ZeroCopySend + 'static,
    > SlicePublisher<S, H, E>
{
    /// The service name.
    pub fn service_name(&self) -> &str {
        &self.service
    }

    /// The largest slice this publisher can loan (fixed at creation: static
    /// allocation).
    pub fn max_len(&self) -> usize {
        self.max_len
    }

    /// Loans `len` elements of shared memory plus a default header. Write the
    /// payload in place, then send.
    pub fn loan(&self, len: usize) -> Result<SliceLoan<'_, S, H, E>, IpcError> {
        if len > self.max_len {
            return Err(IpcError::TooLarge {
                service: self.service.clone(),
                requested: len,
                max: self.max_len,
            });
        }
        let sample = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(|e| IpcError::Loan {
                service: self.service.clone(),
                reason: format!("{e:?}"),
            })?;
        Ok(SliceLoan {
            publisher: self,
            sample,
        })
    }

    /// Copies `header` and `payload` into a loan and sends it.
    pub fn publish_copy(&self, header: &H, payload: &[E]) -> Result<usize, IpcError>
    where
        H: Copy,
        E: Copy,
    {
        let mut loan = self.loan(payload.len())?;
        *loan.header_mut() = *header;
        loan.write_from_slice(payload).send()
    }
}

impl<
        'p,
        S: Service,
        H: Debug + ZeroCopySend + Default + 'static,
        E: Debug + ZeroCopySend + 'static,
    > SliceLoan<'p, S, H, E>
{
    /// The user header, to fill in.
    pub fn header_mut(&mut self) -> &mut H {
        self.sample.user_header_mut()
    }

    /// The uninitialised payload, to write in place.
    pub fn payload_mut(&mut self) -> &mut [MaybeUninit<E>] {
        self.sample.payload_mut()
    }

    /// Fills the payload from `f(index)`.
    pub fn write_from_fn(self, f: impl FnMut(usize) -> E) -> SliceSample<'p, S, H, E> {
        SliceSample {
            publisher: self.publisher,
            sample: self.sample.write_from_fn(f),
        }
    }

    /// Copies the payload from `src` (its length must equal the loan's).
    pub fn write_from_slice(self, src: &[E]) -> SliceSample<'p, S, H, E>
    where
        E: Copy,
    {
        SliceSample {
            publisher: self.publisher,
            sample: self.sample.write_from_slice(src),
        }
    }

    /// Declares the payload initialised.
    ///
    /// # Safety
    /// Every element of [`Self::payload_mut`] must have been written (the
    /// chunk's memory is shared memory, zero-filled at creation or holding an
    /// earlier message, so a partial write exposes stale data, never garbage
    /// from elsewhere; still, readers must not rely on unwritten elements).
    pub unsafe fn assume_init(self) -> SliceSample<'p, S, H, E> {
        // SAFETY: forwarded to the caller.
        SliceSample {
            publisher: self.publisher,
            sample: unsafe { self.sample.assume_init() },
        }
    }
}

impl<
        S: Service,
        H: Debug + ZeroCopySend + Default + 'static,
        E: Debug + ZeroCopySend + 'static,
    > SliceSample<'_, S, H, E>
{
    /// The user header.
    pub fn header_mut(&mut self) -> &mut H {
        self.sample.user_header_mut()
    }

    /// The payload.
    pub fn payload_mut(&mut self) -> &mut [E] {
        self.sample.payload_mut()
    }

    /// Publishes the sample and wakes the subscribers. Never blocks: a full
    /// subscriber queue drops its oldest sample. Returns the number of
    /// subscribers that got it.
    pub fn send(self) -> Result<usize, IpcError> {
        let p = self.publisher;
        let n = self.sample.send().map_err(|e| IpcError::Send {
            service: p.service.clone(),
            reason: format!("{e:?}"),
        })?;
        p.announcer.announce(&p.service)?;
        Ok(n)
    }
}

/// Subscriber of a header `H` plus a slice of `E`; samples are read in place.
#[derive(Debug)]
pub struct SliceSubscriber<
    S: Service,
    H: Debug + ZeroCopySend + 'static,
    E: Debug + ZeroCopySend + 'static,
> {
    pub(crate) service: String,
    pub(crate) subscriber: Subscriber<S, [E], H>,
    pub(crate) wakeup: Wakeup<S>,
}

impl<S: Service, H: Debug + ZeroCopySend + 'static, E: Debug + ZeroCopySend + 'static>
    SliceSubscriber<S, H, E>
where
    Listener<S>: SynchronousMultiplexing,
{
    subscriber_common!();
    receive_timeout!(Sample<S, [E], H>);

    /// Takes the oldest queued sample without waiting.
    pub fn receive(&self) -> Result<Option<Sample<S, [E], H>>, IpcError> {
        self.subscriber.receive().map_err(|e| IpcError::Receive {
            service: self.service.clone(),
            reason: format!("{e:?}"),
        })
    }
}

impl<
        S: Service,
        H: Debug + ZeroCopySend + Default + 'static,
        E: Debug + ZeroCopySend + 'static,
    > Debug for SliceLoan<'_, S, H, E>
{
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SliceLoan")
            .field("service", &self.publisher.service)
            .field("len", &self.sample.payload().len())
            .finish()
    }
}

impl<
        S: Service,
        H: Debug + ZeroCopySend + Default + 'static,
        E: Debug + ZeroCopySend + 'static,
    > Debug for SliceSample<'_, S, H, E>
{
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SliceSample")
            .field("service", &self.publisher.service)
            .field("len", &self.sample.payload().len())
            .finish()
    }
}
