//! Per-topic rate limits (`bridge.topics.<name>.max_rate_hz`).

use std::time::{Duration, Instant};

/// Lets a message through when at least `1 / rate` has passed since the last
/// one let through; a rate of 0 lets every message through.
#[derive(Debug, Clone)]
pub struct RateLimiter {
    min_interval: Option<Duration>,
    last: Option<Instant>,
}

impl RateLimiter {
    /// A limiter of at most `max_rate_hz` messages per second (0: no limit).
    pub fn new(max_rate_hz: f64) -> Self {
        let min_interval = (max_rate_hz > 0.0 && max_rate_hz.is_finite())
            .then(|| Duration::from_secs_f64(1.0 / max_rate_hz));
        RateLimiter {
            min_interval,
            last: None,
        }
    }

    /// Whether a message at `now` goes out (and, if so, it counts as the last).
    pub fn admit(&mut self, now: Instant) -> bool {
        let ok = match (self.min_interval, self.last) {
            (None, _) | (_, None) => true,
            (Some(min), Some(last)) => now.saturating_duration_since(last) >= min,
        };
        if ok {
            self.last = Some(now);
        }
        ok
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits() {
        let t0 = Instant::now();
        let mut r = RateLimiter::new(10.0);
        assert!(r.admit(t0));
        assert!(!r.admit(t0 + Duration::from_millis(50)));
        assert!(r.admit(t0 + Duration::from_millis(100)));
        let mut free = RateLimiter::new(0.0);
        assert!(free.admit(t0) && free.admit(t0));
    }
}
