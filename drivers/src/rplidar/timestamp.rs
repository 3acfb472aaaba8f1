//! Sample timestamps from the device's own timing.
//!
//! The host's read time is not when a sample was measured: bytes wait in the
//! device's UART, the USB adapter, the kernel and the reader's scheduling,
//! and a reader that was paused reads a burst of old packets at once. The
//! device, however, emits packets at a fixed rate (one sample every
//! `us_per_sample`), so the arrival time of packet `i` is
//!
//! ```text
//! arrival(i) = t0 + T * index(i) + L + delay(i),   delay(i) >= 0
//! ```
//!
//! with `index(i)` the sample index of the packet's first sample (lost
//! packets included, see `decode::PacketMark`), `T` the device's sample
//! period on the host clock, `L` the fixed latency from a packet's first
//! sample to the arrival of its last byte (the packet's own acquisition plus
//! its transfer at the line rate) and `delay(i)` everything else. The
//! smallest delays bound the acquisition time from above, so the line under
//! all points (the lower envelope) is the device's clock: a packet that
//! happened to arrive without delay pins `t0`, and bursts after stalls lie
//! above the line and change nothing.
//!
//! [`StampFilter`] keeps a sliding window of (index, arrival) points and fits
//! that line: the offset is the minimum of `arrival - T * index`, and, once
//! the window spans long enough, the slope `T` is the lower convex hull's
//! edge under the window's mean index (the line that is below every point and
//! closest to them on average), clamped near the mode's nominal period, so a
//! device clock that runs slightly off the host's is followed. Output stamps
//! are kept monotonic and evenly spaced: a correction of the line is applied
//! at most [`MAX_SLEW`] of the elapsed time at a time.
//!
//! The filter is reset on reconnect and mode change (a new session makes a
//! new filter) and when the decoder's sample count loses its relation to the
//! device (a new `PacketMark::epoch`).

use std::collections::VecDeque;

/// Longest window of points, seconds of device time.
pub const WINDOW_S: f64 = 10.0;
/// Window span from which the slope is fitted instead of taken as nominal.
pub const SLOPE_MIN_SPAN_S: f64 = 2.0;
/// The fitted period stays within this fraction of the nominal one.
pub const MAX_RATE_ERROR: f64 = 0.005;
/// Largest correction of the output stamps, as a fraction of the time
/// between two stamped indices (keeps stamps monotonic and evenly spaced).
pub const MAX_SLEW: f64 = 0.05;
/// Points kept at most (bounds the hull's cost).
const MAX_POINTS: usize = 4096;
/// A point this far above the line, and every point after it for
/// [`SLIP_WINDOW_NS`] of arrival time, means the sample count fell behind
/// the device (a loss longer than the decoder could count): reset.
pub const SLIP_NS: f64 = 30e6;
/// How long (host time) the count must look slipped before a reset: much
/// longer than the burst after a reader pause, which arrives within a few
/// milliseconds however long the pause was.
pub const SLIP_WINDOW_NS: f64 = 0.5e9;
/// A point this far *below* a line fitted over [`SLOPE_MIN_SPAN_S`] or more
/// arrived before its samples were measured: the count ran ahead of the
/// device; reset at once. (Younger lines are still coming down to the least
/// delay, so a point below them is just a new minimum.)
pub const AHEAD_NS: f64 = 10e6;

/// The lower-envelope timestamp filter (see the module docs).
#[derive(Debug, Clone)]
pub struct StampFilter {
    nominal_ns: f64,
    latency_ns: f64,
    points: VecDeque<(u64, u64)>,
    /// Fitted line: arrival = offset + slope * (index - base).
    base: u64,
    slope: f64,
    offset: f64,
    dirty: bool,
    /// Last stamp handed out: (index, ns).
    last: Option<(u64, f64)>,
    epoch: Option<u32>,
    resets: u64,
    /// No stamp since the last reset: the next one may jump forward (the
    /// count slipped; time really passed), though never back.
    fresh: bool,
    /// Arrival time of the first of the points that all lie more than
    /// [`SLIP_NS`] above the line.
    slipped_since: Option<u64>,
}

impl StampFilter {
    /// A filter for a device that measures one sample every
    /// `nominal_ns_per_sample` ns, whose packets arrive at least `latency_ns`
    /// after their first sample was measured.
    pub fn new(nominal_ns_per_sample: f64, latency_ns: f64) -> Self {
        let nominal = if nominal_ns_per_sample.is_finite() && nominal_ns_per_sample > 0.0 {
            nominal_ns_per_sample
        } else {
            1.0
        };
        Self {
            nominal_ns: nominal,
            latency_ns: if latency_ns.is_finite() {
                latency_ns.max(0.0)
            } else {
                0.0
            },
            points: VecDeque::new(),
            base: 0,
            slope: nominal,
            offset: 0.0,
            dirty: false,
            last: None,
            epoch: None,
            resets: 0,
            fresh: false,
            slipped_since: None,
        }
    }

    /// Times the filter was reset (epoch changes after the first).
    pub fn resets(&self) -> u64 {
        self.resets
    }

    /// The fitted sample period, ns (the nominal one until fitted).
    pub fn period_ns(&mut self) -> f64 {
        self.fit();
        self.slope
    }

    /// Forgets the points (not the last stamp: stamps stay monotonic).
    pub fn reset(&mut self) {
        self.points.clear();
        self.slope = self.nominal_ns;
        self.dirty = false;
        self.resets += 1;
        self.fresh = true;
        self.slipped_since = None;
    }

    /// Records that the packet whose first sample has index `first_sample`
    /// (of count epoch `epoch`) arrived at `arrival_ns`.
    pub fn observe(&mut self, first_sample: u64, epoch: u32, arrival_ns: u64) {
        if self.epoch != Some(epoch) {
            if self.epoch.is_some() {
                self.reset();
            }
            self.epoch = Some(epoch);
        }
        if let Some(&(last_idx, _)) = self.points.back() {
            if first_sample <= last_idx {
                // Not newer than the last point: the count went back (only a
                // new epoch does that); ignore rather than corrupt the fit.
                return;
            }
            // Is the count still the device's?
            self.fit();
            let line = self.offset + self.slope * (first_sample - self.base) as f64;
            let residual = arrival_ns as f64 - line;
            let mature =
                (first_sample - self.base) as f64 * self.nominal_ns >= SLOPE_MIN_SPAN_S * 1e9;
            if mature && residual < -AHEAD_NS {
                self.reset();
            } else if residual > SLIP_NS {
                let since = *self.slipped_since.get_or_insert(arrival_ns);
                if arrival_ns.saturating_sub(since) as f64 >= SLIP_WINDOW_NS {
                    self.reset();
                }
            } else {
                self.slipped_since = None;
            }
        }
        self.points.push_back((first_sample, arrival_ns));
        let span = (WINDOW_S * 1e9 / self.nominal_ns) as u64;
        while let (Some(&(front, _)), Some(&(back, _))) = (self.points.front(), self.points.back())
        {
            if back - front > span || self.points.len() > MAX_POINTS {
                self.points.pop_front();
            } else {
                break;
            }
        }
        self.dirty = true;
    }

    /// Whether any point was observed since the last reset.
    pub fn is_ready(&self) -> bool {
        !self.points.is_empty()
    }

    fn fit(&mut self) {
        if !self.dirty {
            return;
        }
        self.dirty = false;
        let Some(&(base, _)) = self.points.front() else {
            return;
        };
        self.base = base;
        let pts: Vec<(f64, f64)> = self
            .points
            .iter()
            .map(|&(i, t)| ((i - base) as f64, t as f64))
            .collect();
        let span_s = pts.last().map(|p| p.0).unwrap_or(0.0) * self.nominal_ns / 1e9;
        let mut slope = self.nominal_ns;
        if span_s >= SLOPE_MIN_SPAN_S && pts.len() >= 3 {
            if let Some(s) = hull_slope(&pts) {
                let lo = self.nominal_ns * (1.0 - MAX_RATE_ERROR);
                let hi = self.nominal_ns * (1.0 + MAX_RATE_ERROR);
                slope = s.clamp(lo, hi);
            }
        }
        // Offset: the line with this slope below every point, touching one.
        let offset = pts
            .iter()
            .map(|&(x, t)| t - slope * x)
            .fold(f64::INFINITY, f64::min);
        self.slope = slope;
        self.offset = offset;
    }

    /// The acquisition time (CLOCK_MONOTONIC ns) of sample `index`, or `None`
    /// before the first observation. Successive calls with rising indices
    /// give rising stamps.
    pub fn stamp(&mut self, index: u64) -> Option<u64> {
        if self.points.is_empty() {
            return None;
        }
        self.fit();
        let x = index as f64 - self.base as f64;
        let mut t = self.offset + self.slope * x - self.latency_ns;
        if let Some((li, lt)) = self.last {
            if index > li {
                let dt = (index - li) as f64 * self.slope;
                let lo = lt + dt * (1.0 - MAX_SLEW);
                let hi = if self.fresh {
                    f64::INFINITY
                } else {
                    lt + dt * (1.0 + MAX_SLEW)
                };
                t = t.clamp(lo, hi);
            } else {
                // Asked again for an earlier index: never before the last stamp
                // minus the nominal time between them.
                t = t.min(lt - (li - index) as f64 * self.slope);
            }
        }
        if index >= self.last.map(|l| l.0).unwrap_or(0) {
            self.last = Some((index, t));
            self.fresh = false;
        }
        Some(t.max(0.0) as u64)
    }
}

/// The slope of the lower convex hull's edge under the points' mean x: the
/// solution of "the line below all points with the least total distance to
/// them" (a linear programme whose optimum is a hull edge). Points must be
/// sorted by x.
fn hull_slope(pts: &[(f64, f64)]) -> Option<f64> {
    let mut hull: Vec<(f64, f64)> = Vec::with_capacity(64);
    for &p in pts {
        while hull.len() >= 2 {
            let a = hull[hull.len() - 2];
            let b = hull[hull.len() - 1];
            // Keep only left turns (lower hull): drop b if it is above a-p.
            let cross = (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0);
            if cross <= 0.0 {
                hull.pop();
            } else {
                break;
            }
        }
        hull.push(p);
    }
    if hull.len() < 2 {
        return None;
    }
    let mean_x = pts.iter().map(|p| p.0).sum::<f64>() / pts.len() as f64;
    let edge = hull
        .windows(2)
        .find(|w| w[0].0 <= mean_x && mean_x <= w[1].0)
        .or_else(|| hull.windows(2).last())?;
    let dx = edge[1].0 - edge[0].0;
    (dx > 0.0).then(|| (edge[1].1 - edge[0].1) / dx)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Ultra capsules at 62.5 us/sample: 96 samples = 6 ms a packet.
    const US: f64 = 62.5;
    const PER: u64 = 96;
    const LAT: f64 = 96.0 * 62.5e3 + 132.0 * 10.0 / 256_000.0 * 1e9;

    struct Sim {
        rng: ChaCha8Rng,
        /// True acquisition time of sample 0, ns.
        t0: f64,
        /// True period of the device clock on the host clock, ns.
        period: f64,
    }

    impl Sim {
        fn acq(&self, idx: u64) -> f64 {
            self.t0 + idx as f64 * self.period
        }
    }

    /// Feeds packets `0..n` (as the reader would see them: read in chunks,
    /// delayed by `delay(i)`, never before an earlier packet) and returns the
    /// stamp errors of each packet's first sample, stamped once its packet
    /// is known (as the session stamps a revolution when it completes).
    fn run(
        sim: &mut Sim,
        f: &mut StampFilter,
        packets: std::ops::Range<u64>,
        mut delay: impl FnMut(&mut ChaCha8Rng, u64, f64) -> f64,
    ) -> (Vec<f64>, Vec<u64>) {
        let mut errs = Vec::new();
        let mut stamps = Vec::new();
        let mut last_arrival = 0.0f64;
        for p in packets {
            let idx = p * PER;
            let ready = sim.acq(idx) + LAT;
            let d = delay(&mut sim.rng, p, ready);
            let arrival = (ready + d).max(last_arrival);
            last_arrival = arrival;
            f.observe(idx, 0, arrival as u64);
            let s = f.stamp(idx).expect("observed") as f64;
            errs.push(s - sim.acq(idx));
            stamps.push(s as u64);
        }
        (errs, stamps)
    }

    fn p99(errs: &[f64]) -> f64 {
        let mut a: Vec<f64> = errs.iter().map(|e| e.abs()).collect();
        a.sort_by(|x, y| x.total_cmp(y));
        a[((a.len() as f64 * 0.99) as usize).min(a.len() - 1)]
    }

    fn assert_monotonic_even(stamps: &[u64], period_ns: f64) {
        for w in stamps.windows(2) {
            assert!(w[1] > w[0], "not monotonic: {} then {}", w[0], w[1]);
            let dt = (w[1] - w[0]) as f64;
            assert!(
                (dt - period_ns).abs() <= period_ns * (MAX_SLEW + 0.01),
                "uneven: {dt} ns against {period_ns}"
            );
        }
    }

    fn sim(seed: u64, ppm: f64) -> Sim {
        Sim {
            rng: ChaCha8Rng::seed_from_u64(seed),
            t0: 5e9,
            period: US * 1e3 * (1.0 + ppm * 1e-6),
        }
    }

    /// Scheduling jitter (0-2 ms) plus load-like delays: 20 % of packets
    /// wait up to 40 ms more.
    fn loaded(rng: &mut ChaCha8Rng, _p: u64, _t: f64) -> f64 {
        let mut d = rng.random_range(0.0..2e6);
        if rng.random_bool(0.2) {
            d += rng.random_range(0.0..40e6);
        }
        d
    }

    #[test]
    fn steady_state_under_jitter_and_load() {
        for seed in 0..5 {
            let mut s = sim(seed, 150.0);
            let mut f = StampFilter::new(US * 1e3, LAT);
            // 30 s of packets; judge after the first second.
            let (errs, stamps) = run(&mut s, &mut f, 0..5000, loaded);
            let p = p99(&errs[167..]);
            eprintln!("steady, seed {seed}: stamp error p99 {:.3} ms", p / 1e6);
            assert!(p <= 5e6, "seed {seed}: p99 {:.2} ms", p / 1e6);
            assert_monotonic_even(&stamps[167..], PER as f64 * s.period);
            // Never ahead of the truth by more than the clock error allows.
            assert!(errs[167..].iter().all(|e| *e > -1e6), "seed {seed}");
        }
    }

    #[test]
    fn reader_pause_and_burst() {
        let mut s = sim(7, -80.0);
        let mut f = StampFilter::new(US * 1e3, LAT);
        let (_, _) = run(&mut s, &mut f, 0..1000, loaded);
        // The reader stops for 0.3 s at packet 1000: everything acquired in
        // the pause arrives at its end, in one burst.
        let pause_start = s.acq(1000 * PER) + LAT;
        let pause_end = pause_start + 0.3e9;
        let (errs, stamps) = run(&mut s, &mut f, 1000..3000, |rng, _p, ready| {
            if ready < pause_end {
                pause_end - ready + rng.random_range(0.0..1e6)
            } else {
                loaded(rng, 0, ready)
            }
        });
        let p = p99(&errs);
        eprintln!(
            "after a 0.3 s reader pause: stamp error p99 {:.3} ms",
            p / 1e6
        );
        assert!(p <= 5e6, "p99 {:.2} ms after the pause", p / 1e6);
        assert_monotonic_even(&stamps, PER as f64 * s.period);
    }

    #[test]
    fn reconnect_starts_a_new_filter() {
        let mut s = sim(3, 0.0);
        let mut f = StampFilter::new(US * 1e3, LAT);
        let _ = run(&mut s, &mut f, 0..500, loaded);
        // Reconnect: the session makes a new filter; the device's clock and
        // count start again 2.2 s later.
        s.t0 = s.acq(500 * PER) + 2.2e9;
        let mut f = StampFilter::new(US * 1e3, LAT);
        let (errs, stamps) = run(&mut s, &mut f, 0..2000, loaded);
        let p = p99(&errs[167..]);
        assert!(p <= 5e6, "p99 {:.2} ms after the reconnect", p / 1e6);
        assert_monotonic_even(&stamps[167..], PER as f64 * s.period);
    }

    #[test]
    fn epoch_change_resets_and_stays_monotonic() {
        let mut s = sim(11, 40.0);
        let mut f = StampFilter::new(US * 1e3, LAT);
        let (_, before) = run(&mut s, &mut f, 0..1000, loaded);
        // 50 packets lost at once; the decoder could not count them from the
        // angles and assumed one (a new epoch): its count is 49 packets short.
        let mut errs = Vec::new();
        let mut stamps = Vec::new();
        let mut last = 0.0f64;
        for p in 1050..3000u64 {
            let counted = (p - 49) * PER;
            let arrival = (s.acq(p * PER) + LAT + loaded(&mut s.rng, p, 0.0)).max(last);
            last = arrival;
            f.observe(counted, 1, arrival as u64);
            let st = f.stamp(counted).expect("observed");
            errs.push(st as f64 - s.acq(p * PER));
            stamps.push(st);
        }
        assert_eq!(f.resets(), 1);
        assert!(
            stamps[0] > *before.last().expect("stamps"),
            "monotonic across the reset"
        );
        let p = p99(&errs[167..]);
        assert!(p <= 5e6, "p99 {:.2} ms after the epoch change", p / 1e6);
        assert_monotonic_even(&stamps[167..], PER as f64 * s.period);
    }

    #[test]
    fn a_count_that_slipped_is_noticed() {
        let mut s = sim(5, 0.0);
        let mut f = StampFilter::new(US * 1e3, LAT);
        let _ = run(&mut s, &mut f, 0..1000, loaded);
        // 200 packets (1.2 s, more than a revolution) lost; the decoder's
        // count only advanced by one (same epoch: it could not tell).
        let mut errs = Vec::new();
        let mut last = 0.0f64;
        for p in 1200..3000u64 {
            let counted = (p - 199) * PER;
            let arrival = (s.acq(p * PER) + LAT + loaded(&mut s.rng, p, 0.0)).max(last);
            last = arrival;
            f.observe(counted, 0, arrival as u64);
            let st = f.stamp(counted).expect("observed");
            errs.push(st as f64 - s.acq(p * PER));
        }
        assert_eq!(f.resets(), 1);
        let p = p99(&errs[300..]);
        assert!(p <= 5e6, "p99 {:.2} ms after the slip", p / 1e6);
    }

    #[test]
    fn hull_slope_finds_the_lower_line() {
        let pts: Vec<(f64, f64)> = (0..100)
            .map(|i| {
                (
                    i as f64,
                    3.0 * i as f64 + if i % 7 == 0 { 0.0 } else { 5.0 },
                )
            })
            .collect();
        let s = hull_slope(&pts).expect("slope");
        assert!((s - 3.0).abs() < 0.1, "{s}");
        assert!(hull_slope(&pts[..1]).is_none());
    }
}
