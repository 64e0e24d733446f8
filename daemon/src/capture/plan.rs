//! Pure capture planning: which pitches to visit, how fast to sweep, which pitch a scan gets,
//! and how long a sweep takes at the least. No devices, no clocks: everything is a function of
//! its arguments, so it is tested by hand-computed cases.

use std::time::Duration;

use tiltscan_protocol::scene::{PitchSample, ScanField, Strategy};

/// The LMS2xx mirror period: 75 Hz nominal, 13.32 ms measured.
pub const MIRROR_TURN_NS: u64 = 13_320_000;

/// A capture range or step that cannot be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// The pitch step is zero, negative or not a number.
    #[error("pitch step {0}° must be a positive number of degrees")]
    BadStep(f64),
    /// An end of the range is not a number.
    #[error("pitch range {from}° to {to}° must be finite numbers of degrees")]
    BadRange {
        /// The first pitch.
        from: f64,
        /// The last pitch.
        to: f64,
    },
    /// The range would need more scans than a scene may hold.
    #[error("pitch range {from}° to {to}° in steps of {step}° needs more than {MAX_PITCHES} scans")]
    TooManyPitches {
        /// The first pitch.
        from: f64,
        /// The last pitch.
        to: f64,
        /// The step.
        step: f64,
    },
}

/// The most pitches one plan may hold (a full turn at 0.01°).
pub const MAX_PITCHES: usize = 36_000;

/// The pitches of a step-and-scan sweep, in radians: `from`, `from ± step`, ... up to and
/// including `to` (within a thousandth of a step, so 0.33° steps over 0.99° give 4 pitches, not
/// 3 from rounding). The direction follows the sign of `to − from`; the step is its magnitude.
pub fn step_pitches(from_rad: f64, to_rad: f64, step_rad: f64) -> Result<Vec<f64>, PlanError> {
    let (from, to, step) = (
        from_rad.to_degrees(),
        to_rad.to_degrees(),
        step_rad.to_degrees(),
    );
    if !(step.is_finite() && step > 0.0) {
        return Err(PlanError::BadStep(step));
    }
    if !(from.is_finite() && to.is_finite()) {
        return Err(PlanError::BadRange { from, to });
    }
    let span = (to_rad - from_rad).abs();
    let intervals = (span / step_rad + 1e-3).floor();
    if intervals >= MAX_PITCHES as f64 {
        return Err(PlanError::TooManyPitches { from, to, step });
    }
    let sign = if to_rad >= from_rad { 1.0 } else { -1.0 };
    // Multiplying rather than accumulating keeps the last pitch free of summed rounding error.
    Ok((0..=intervals as usize)
        .map(|k| from_rad + sign * step_rad * k as f64)
        .collect())
}

/// The time between consecutive complete scans of a field: the scanner merges
/// [`ScanField::turns`] mirror turns into one telegram (4 × 13.32 ms at 0.25°).
pub fn scan_period_ns(field: &ScanField, mirror_turn_ns: u64) -> u64 {
    u64::from(field.turns()) * mirror_turn_ns
}

/// The hinge velocity of a continuous sweep, rad/s, so that consecutive scans are `step_rad`
/// apart: 0.33° per 53.28 ms is about 6.2°/s.
pub fn sweep_velocity(step_rad: f64, scan_period_ns: u64) -> f64 {
    step_rad / (scan_period_ns as f64 * 1e-9)
}

/// The number of scans a scene of `pitches` planned pitches ([`step_pitches`]) is expected to
/// hold. Step-and-scan takes one scan at each. A continuous sweep's scans fall a step apart
/// from wherever the first one lands, so a range of `n.f` steps holds `n` or `n + 1` of them
/// (`n + 1` only when the first lands within `0.f` steps of the range's start): `n`, one
/// fewer than the pitches, is the count every complete sweep reaches.
pub fn expected_scans(strategy: Strategy, pitches: usize) -> u32 {
    let n = match strategy {
        Strategy::StepAndScan => pitches,
        Strategy::ContinuousSweep => pitches.saturating_sub(1).max(1),
    };
    u32::try_from(n).unwrap_or(u32::MAX)
}

/// The time, in seconds, of a trapezoidal (or, when too short to reach `v_max`, triangular)
/// move of `distance` radians from rest to rest.
pub fn travel_time_s(distance_rad: f64, v_max: f64, a_max: f64) -> f64 {
    let d = distance_rad.abs();
    if d == 0.0 || v_max <= 0.0 || a_max <= 0.0 {
        return 0.0;
    }
    let d_ramp = v_max * v_max / a_max; // accelerate to v_max and back to rest
    if d <= d_ramp {
        2.0 * (d / a_max).sqrt()
    } else {
        2.0 * v_max / a_max + (d - d_ramp) / v_max
    }
}

/// The longest a single move may be given before it counts as stuck: well beyond a whole turn
/// at the driver's default ramp (2π rad at 0.5 rad/s, 1 rad/s² takes 13 s, a budget of 30 s).
pub const MAX_MOVE_BUDGET: Duration = Duration::from_secs(120);

/// How long a move of `distance_rad` may take before it counts as stuck: twice its ramp time
/// plus two seconds, at most [`MAX_MOVE_BUDGET`]. A distance that is not a number (a NaN
/// reading) or absurdly long gets the cap instead of a panic, and the cap keeps
/// `Instant + budget` from overflowing.
pub fn move_budget(distance_rad: f64, v_max: f64, a_max: f64) -> Duration {
    let secs = 2.0 * travel_time_s(distance_rad, v_max, a_max) + 2.0;
    Duration::try_from_secs_f64(secs).map_or(MAX_MOVE_BUDGET, |d| d.min(MAX_MOVE_BUDGET))
}

/// The least time a sweep can take, in seconds: the scanner delivers one scan per period, so
/// `scans` scans cannot arrive faster than `scans × period`, plus the hinge's travel to the start
/// of the sweep, which no strategy can overlap with scanning.
pub fn physical_limit_s(scans: usize, scan_period_ns: u64, hinge_travel_s: f64) -> f64 {
    scans as f64 * scan_period_ns as f64 * 1e-9 + hinge_travel_s
}

/// Where a continuous sweep starts and ends its hinge move so that it crosses the whole
/// capture range `from..to` at full sweep velocity: the ramp up and down (each
/// `v² / 2a`, plus a quarter for the module's own ramp shape) lie outside the range, so the scans
/// inside it are evenly spaced. Clamped to the hinge's limits `min..max` (where a ramp then
/// falls inside the range, its scans are simply closer together).
pub fn sweep_span(
    from_rad: f64,
    to_rad: f64,
    velocity: f64,
    acceleration: f64,
    min_rad: f64,
    max_rad: f64,
) -> (f64, f64) {
    let run_up = if acceleration > 0.0 {
        1.25 * velocity * velocity / (2.0 * acceleration)
    } else {
        0.0
    };
    let sign = if to_rad >= from_rad { 1.0 } else { -1.0 };
    (
        (from_rad - sign * run_up).clamp(min_rad, max_rad),
        (to_rad + sign * run_up).clamp(min_rad, max_rad),
    )
}

/// A scan's pitch interpolated from the hinge readings around its acquisition time.
#[derive(Debug, Clone, PartialEq)]
pub struct Interpolated {
    /// The pitch at the requested time, radians.
    pub pitch_rad: f64,
    /// The readings that cover the scan: the bracketing pair and every reading inside the scan's
    /// measurement window, in time order, so a reader can give each mirror turn its own pitch.
    pub samples: Vec<PitchSample>,
    /// The time between the two readings that bracket the acquisition time, nanoseconds.
    pub bracket_ns: u64,
}

/// Why a pitch cannot be interpolated (yet).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NotYet {
    /// The newest reading is older than the requested time: wait for the next one.
    Later,
    /// Every reading is newer than the requested time: the scan was taken before polling began.
    Before,
}

/// Linear interpolation of the pitch at `at_ns` between the readings that bracket it, keeping
/// the readings from the last one at or before `window_start_ns` up to the bracketing one after
/// `at_ns`. `samples` must be in time order (as polled).
pub fn interpolate(
    samples: &[PitchSample],
    window_start_ns: u64,
    at_ns: u64,
) -> Result<Interpolated, NotYet> {
    // The first reading at or after `at_ns`: the upper bracket.
    let hi = samples.partition_point(|s| s.monotonic_ns < at_ns);
    if hi == samples.len() {
        return Err(NotYet::Later);
    }
    let upper = samples[hi];
    let (pitch_rad, bracket_ns, lo) = if upper.monotonic_ns == at_ns {
        (upper.pitch_rad, 0, hi)
    } else if hi == 0 {
        return Err(NotYet::Before);
    } else {
        let lower = samples[hi - 1];
        let dt = (upper.monotonic_ns - lower.monotonic_ns) as f64;
        let f = (at_ns - lower.monotonic_ns) as f64 / dt;
        (
            lower.pitch_rad + f * (upper.pitch_rad - lower.pitch_rad),
            upper.monotonic_ns - lower.monotonic_ns,
            hi - 1,
        )
    };
    // The last reading at or before the window start, so the oldest turn is bracketed too.
    let first = samples[..=lo]
        .iter()
        .rposition(|s| s.monotonic_ns <= window_start_ns)
        .unwrap_or(0);
    Ok(Interpolated {
        pitch_rad,
        samples: samples[first..=hi].to_vec(),
        bracket_ns,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(t: u64, p: f64) -> PitchSample {
        PitchSample {
            monotonic_ns: t,
            pitch_rad: p,
        }
    }

    #[test]
    fn interpolation_keeps_window_samples() {
        let samples = [s(0, 0.0), s(10, 1.0), s(20, 2.0), s(30, 4.0), s(40, 5.0)];
        let got = interpolate(&samples, 12, 25).unwrap();
        assert!((got.pitch_rad - 3.0).abs() < 1e-12);
        assert_eq!(got.bracket_ns, 10);
        assert_eq!(got.samples, vec![s(10, 1.0), s(20, 2.0), s(30, 4.0)]);
        assert_eq!(interpolate(&samples, 0, 41), Err(NotYet::Later));
        assert_eq!(interpolate(&samples[1..], 0, 5), Err(NotYet::Before));
    }
}
