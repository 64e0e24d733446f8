//! When each scan was measured, by the scanner's own clock rather than by its arrival.
//!
//! The LMS measures on a fixed schedule: a complete scan every `turns × 13.32 ms` (one mirror
//! turn per 1° raster), an interlaced partial scan every turn, and when the line is too slow it
//! skips whole scans. Arrival times only bound that schedule from above: a USB adapter, a busy
//! host or a pty served by a process that fell behind real time delivers scans late, sometimes
//! several back to back. Stamping each scan by its arrival then squeezes bunched scans
//! together, and a sweep gives them (nearly) the same pitch.
//!
//! [`ScanClock`] counts scans instead. Each scan gets an index on the scanner's schedule — from
//! the scan counter of the real-time indices when the scanner sends them (modulo 256, the wrap
//! resolved by the arrival times), else from the arrival time rounded to whole scan periods, at
//! least one more than the previous scan — and its time is `anchor + index × period`. The
//! anchor is the earliest arrival consistent with the sequence: the minimum of
//! `arrival estimate − index × period` over the last [`ScanClock::window`], so one on-time
//! scan in the window is enough for every bunched one to be timed exactly. Keeping it to a
//! window lets it follow a mirror period a little off the nominal one.
//!
//! A stamp is never later than the scan's own arrival estimate (that estimate takes part in
//! the minimum). A scan arriving more than half a period before its index allows means the
//! scans before it were all late, or the count went wrong (a counter that counts something
//! else, a wrap misjudged after a long silence); the minimum moves the anchor to it, which
//! re-anchors the schedule. Without the counter, the onset of a bunch cannot be told from
//! lost scans: the bunched scans are placed as they arrive, and the first on-time scan after
//! them puts the schedule right. The driver resets the clock whenever the stream restarts
//! (start, re-initialisation).

use std::collections::VecDeque;
use std::time::Duration;

use tokio::time::Instant;

/// How far back the anchor looks by default.
pub const DEFAULT_WINDOW: Duration = Duration::from_secs(2);

/// Scan times from the scanner's schedule, anchored to the earliest consistent arrival.
#[derive(Debug, Clone)]
pub struct ScanClock {
    window: Duration,
    state: Option<State>,
    reanchors: u64,
}

#[derive(Debug, Clone)]
struct State {
    /// Offsets below are nanoseconds from here (signed: estimates may come before it).
    origin: Instant,
    period_ns: i128,
    /// The last scan's index on the schedule.
    index: i128,
    counter: Option<u8>,
    /// (estimate, `estimate − index × period`) of the scans in the window, oldest first.
    candidates: VecDeque<(i128, i128)>,
    anchor: i128,
}

impl Default for ScanClock {
    fn default() -> Self {
        Self::new(DEFAULT_WINDOW)
    }
}

impl ScanClock {
    /// A clock whose anchor looks back `window`.
    #[must_use]
    pub fn new(window: Duration) -> Self {
        Self {
            window,
            state: None,
            reanchors: 0,
        }
    }

    /// How far back the anchor looks.
    #[must_use]
    pub fn window(&self) -> Duration {
        self.window
    }

    /// Forgets the schedule: the next scan starts a new one (the stream restarted).
    pub fn reset(&mut self) {
        self.state = None;
    }

    /// Scans that arrived more than half a period before the schedule allowed, each of which
    /// moved the anchor earlier: the scans before them were all late, or the count went wrong.
    #[must_use]
    pub fn reanchors(&self) -> u64 {
        self.reanchors
    }

    /// The time of a scan whose arrival says it was measured at `estimate` at the latest (its
    /// last byte's arrival minus its line time), with scans `period` apart and the scanner's
    /// scan counter when it sends one.
    pub fn stamp(&mut self, estimate: Instant, period: Duration, counter: Option<u8>) -> Instant {
        let period_ns = i128::try_from(period.as_nanos())
            .unwrap_or(i128::MAX)
            .max(1);
        let Some(s) = self.state.as_mut().filter(|s| s.period_ns == period_ns) else {
            self.state = Some(State {
                origin: estimate,
                period_ns,
                index: 0,
                counter,
                candidates: VecDeque::from([(0, 0)]),
                anchor: 0,
            });
            return estimate;
        };
        let e = signed_ns(estimate, s.origin);
        // Where the arrival alone puts the scan on the schedule (late arrivals put it late).
        let by_arrival = div_round(e - s.anchor, period_ns) - s.index;
        let step = match (counter, s.counter) {
            (Some(c), Some(prev)) => {
                let d = i128::from(c.wrapping_sub(prev));
                // The counter's step modulo 256, plus the whole wraps the arrival suggests.
                let wraps = div_round(by_arrival - d, 256).max(i128::from(d == 0));
                d + 256 * wraps
            }
            _ => by_arrival.max(1),
        };
        s.index += step;
        s.counter = counter;
        let candidate = e - s.index * period_ns;
        if candidate < s.anchor - period_ns / 2 {
            self.reanchors += 1;
            tracing::debug!(
                early_ms = ((s.anchor - candidate) as f64) * 1e-6,
                "scan arrived before its place on the schedule: re-anchored"
            );
        }
        let window = i128::try_from(self.window.as_nanos()).unwrap_or(i128::MAX);
        while s.candidates.front().is_some_and(|&(t, _)| t < e - window) {
            s.candidates.pop_front();
        }
        s.candidates.push_back((e, candidate));
        s.anchor = s
            .candidates
            .iter()
            .map(|&(_, a)| a)
            .min()
            .unwrap_or(candidate);
        offset(s.origin, s.anchor + s.index * period_ns).unwrap_or(estimate)
    }
}

fn signed_ns(t: Instant, origin: Instant) -> i128 {
    if t >= origin {
        i128::try_from((t - origin).as_nanos()).unwrap_or(i128::MAX)
    } else {
        -i128::try_from((origin - t).as_nanos()).unwrap_or(i128::MAX)
    }
}

fn offset(origin: Instant, ns: i128) -> Option<Instant> {
    let d = Duration::from_nanos(u64::try_from(ns.unsigned_abs()).ok()?);
    if ns >= 0 {
        origin.checked_add(d)
    } else {
        origin.checked_sub(d)
    }
}

/// `a / b` rounded to the nearest integer (halves away from zero); `b > 0`.
fn div_round(a: i128, b: i128) -> i128 {
    if a >= 0 {
        (a + b / 2) / b
    } else {
        -((-a + b / 2) / b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const P: Duration = Duration::from_micros(13_320);

    fn at(t0: Instant, us: u64) -> Instant {
        t0 + Duration::from_micros(us)
    }

    #[test]
    fn steady_arrivals_are_their_own_times() {
        let t0 = Instant::now();
        let mut c = ScanClock::default();
        for k in 0..50u64 {
            let e = at(t0, 13_320 * k + 700);
            assert_eq!(c.stamp(e, P, None), e);
        }
        assert_eq!(c.reanchors(), 0);
    }

    #[test]
    fn bunched_scans_keep_their_places_on_the_schedule() {
        let t0 = Instant::now();
        // Scans 10..=20 held back and delivered together just after scan 20 was measured.
        let truth = |k: u64| at(t0, 13_320 * k);
        let arrival = |k: u64| {
            if (10..=20).contains(&k) {
                truth(20) + Duration::from_micros(500 + 100 * (k - 10))
            } else {
                truth(k) + Duration::from_micros(300)
            }
        };
        let mut c = ScanClock::default();
        for k in 0..40u64 {
            let s = c.stamp(arrival(k), P, Some(k as u8));
            assert_eq!(s, truth(k) + Duration::from_micros(300), "scan {k}");
        }
        // Without the counter the onset of the bunch cannot be told from lost scans; the
        // stamps still rise and never run later than the arrivals, and the first on-time scan
        // puts the schedule right again.
        let mut c = ScanClock::default();
        let mut prev = None;
        for k in 0..40u64 {
            let s = c.stamp(arrival(k), P, None);
            assert!(s <= arrival(k));
            if let Some(p) = prev {
                assert!(s > p, "scan {k}");
            }
            if !(10..=20).contains(&k) {
                assert_eq!(s, truth(k) + Duration::from_micros(300), "scan {k}");
            }
            prev = Some(s);
        }
    }

    #[test]
    fn the_counter_counts_skipped_and_lost_scans_and_wraps() {
        let t0 = Instant::now();
        let mut c = ScanClock::default();
        // Every fifth scan sent (a slow line), now and then one lost, 1200 scans: four wraps.
        let mut k = 0u64;
        while k < 1200 {
            let e = at(t0, 13_320 * 4 * k + 190_000);
            let s = c.stamp(e, P * 4, Some((k % 256) as u8));
            assert_eq!(s, e, "scan {k}");
            k += if k.is_multiple_of(35) { 10 } else { 5 };
        }
        assert_eq!(c.reanchors(), 0);
    }

    #[test]
    fn a_wrap_across_a_long_silence_is_resolved_by_the_arrival() {
        let t0 = Instant::now();
        let mut c = ScanClock::default();
        for k in [0u64, 1, 2, 300, 301, 302] {
            let e = at(t0, 13_320 * k + 1000);
            assert_eq!(c.stamp(e, P, Some((k % 256) as u8)), e, "scan {k}");
        }
    }

    #[test]
    fn a_counter_that_runs_fast_re_anchors_instead_of_running_ahead() {
        let t0 = Instant::now();
        let mut c = ScanClock::default();
        // A counter stepping 4 per scan (counting mirror turns, say) against scans 4 turns apart
        // would put each scan three periods too late; the arrivals win.
        for k in 0..20u64 {
            let e = at(t0, 13_320 * k + 500);
            let s = c.stamp(e, P, Some((4 * k % 256) as u8));
            assert!(s <= e, "scan {k}");
            if k > 0 {
                assert_eq!(s, e, "scan {k}");
            }
        }
        assert_eq!(c.reanchors(), 19);
    }

    #[test]
    fn the_anchor_follows_a_period_off_the_nominal_one() {
        let t0 = Instant::now();
        let mut c = ScanClock::new(Duration::from_secs(1));
        // The mirror 0.1 % slow: 13.3333 ms against the nominal 13.32 ms.
        for k in 0..2000u64 {
            let e = at(t0, 13_333 * k + 400);
            let s = c.stamp(e, P, Some((k % 256) as u8));
            let lag = e - s;
            // At most a window's worth of drift (1 ms in 1 s).
            assert!(lag <= Duration::from_micros(1_000), "scan {k}: {lag:?}");
        }
    }

    #[test]
    fn a_new_period_starts_a_new_schedule() {
        let t0 = Instant::now();
        let mut c = ScanClock::default();
        c.stamp(at(t0, 0), P, None);
        c.stamp(at(t0, 13_320), P, None);
        let e = at(t0, 20_000);
        assert_eq!(c.stamp(e, P * 4, None), e);
        c.reset();
        let e = at(t0, 21_000);
        assert_eq!(c.stamp(e, P * 4, None), e);
    }

    proptest! {
        /// Scans measured on schedule, each delayed by up to 100 ms (in order, as a serial line
        /// delivers them), some lost: every stamp lies between the true time and the true time
        /// plus the smallest delay in the window.
        #[test]
        fn stamps_bracket_the_truth(
            delays in proptest::collection::vec((0u64..100_000, 0u8..20), 50..400),
        ) {
            let t0 = Instant::now();
            let window = Duration::from_secs(1);
            let mut c = ScanClock::new(window);
            let mut last_arrival = t0;
            let mut prev: Option<(Instant, Duration)> = None;
            let mut seen: Vec<(Instant, Duration)> = Vec::new();
            for (k, &(delay_us, lost)) in delays.iter().enumerate() {
                if lost == 0 {
                    continue;
                }
                let truth = t0 + P * 4 * k as u32;
                let arrival = (truth + Duration::from_micros(delay_us)).max(last_arrival);
                last_arrival = arrival;
                let s = c.stamp(arrival, P * 4, Some((k % 256) as u8));
                seen.push((arrival, arrival - truth));
                let best = seen
                    .iter()
                    .filter(|(a, _)| *a + window >= arrival)
                    .map(|&(_, d)| d)
                    .min()
                    .unwrap();
                prop_assert!(s >= truth, "scan {}: before the truth", k);
                prop_assert!(s <= truth + best, "scan {}: {:?} late, best delay {:?}", k, s - truth, best);
                prop_assert!(s <= arrival);
                // The stamps rise unless every scan in the window was late by more than a period
                // (the anchor then drops by more than one).
                if let Some((p, prev_best)) = prev
                    && prev_best < best + P * 4
                {
                    prop_assert!(s > p, "scan {}", k);
                }
                prev = Some((s, best));
            }
        }
    }
}
