//! The keyframe frame buffers, recycled between the ingest thread (which
//! copies a keyframe's frame out of shared memory) and the engine thread
//! (which hands the buffer back once the keyframe is processed).
//!
//! Why: a 1920x1080 gray frame is 2 MB. Allocated per keyframe and freed on
//! another thread, glibc keeps the freed blocks and the resident size climbs
//! to the most frames ever in flight at once, a high-water mark that rises
//! whenever the engine falls briefly behind (the soak saw it as a slow RSS
//! staircase of one frame a step). With a fixed set of buffers, allocated and
//! touched when the first frame arrives, the frame memory is what it will
//! always be from the start, and no keyframe allocates.

use crossbeam_channel::{bounded, Receiver, Sender};

/// A bounded pool of byte buffers, shared by cloning.
#[derive(Debug, Clone)]
pub struct FramePool {
    tx: Sender<Vec<u8>>,
    rx: Receiver<Vec<u8>>,
    capacity: usize,
}

impl FramePool {
    /// A pool of at most `capacity` buffers (at least one).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        let (tx, rx) = bounded(capacity);
        Self { tx, rx, capacity }
    }

    /// The most buffers it holds.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Fills the pool with buffers of `len` bytes, written once so their
    /// pages are resident now rather than in the first keyframes that use
    /// them.
    pub fn prefill(&self, len: usize) {
        while !self.tx.is_full() {
            // Not zeros: a zeroed allocation of this size is mapped lazily
            // and stays untouched; a written one is resident.
            let v = vec![0x80u8; len];
            if self.tx.try_send(v).is_err() {
                break;
            }
        }
    }

    /// An empty buffer with room for `len` bytes: a recycled one when there
    /// is one large enough, else a new one (a smaller one, from before a
    /// frame size change, is dropped).
    pub fn take(&self, len: usize) -> Vec<u8> {
        while let Ok(mut v) = self.rx.try_recv() {
            if v.capacity() >= len {
                v.clear();
                return v;
            }
        }
        Vec::with_capacity(len)
    }

    /// Hands a buffer back; dropped when the pool is full.
    pub fn give(&self, v: Vec<u8>) {
        let _ = self.tx.try_send(v);
    }

    /// Buffers waiting to be taken.
    pub fn available(&self) -> usize {
        self.rx.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_go_round_without_new_allocations() {
        let pool = FramePool::new(3);
        pool.prefill(1000);
        assert_eq!(pool.available(), 3);
        let a = pool.take(1000);
        let pa = a.as_ptr();
        assert!(a.is_empty() && a.capacity() >= 1000);
        pool.give(a);
        // The same three buffers come back round, never a fourth.
        let mut seen = Vec::new();
        for _ in 0..9 {
            let v = pool.take(1000);
            seen.push(v.as_ptr());
            pool.give(v);
        }
        seen.sort();
        seen.dedup();
        assert_eq!(seen.len(), 3);
        assert!(seen.contains(&pa));
        // Full: a fourth buffer handed in is dropped, not kept.
        pool.give(vec![0; 1000]);
        assert_eq!(pool.available(), 3);
        // Too small for a larger frame: dropped and replaced.
        let big = pool.take(5000);
        assert!(big.capacity() >= 5000);
        assert_eq!(pool.available(), 0);
    }
}
