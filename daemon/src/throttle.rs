//! Warnings about events that come in floods (CAN error frames, failed accepts): the first at
//! once, then at most one a period, each with the number of events since the last.

use std::time::Duration;

use tokio::time::Instant;

/// Counts events and says when one is worth a warning: the first, then at most one every
/// `EVERY_MS` milliseconds.
#[derive(Debug, Default)]
pub struct Throttle<const EVERY_MS: u64> {
    /// Events not warned about yet.
    pub since_warning: u64,
    /// When the last warning was due.
    pub warned_at: Option<Instant>,
}

impl<const EVERY_MS: u64> Throttle<EVERY_MS> {
    /// The least time between two warnings.
    pub const EVERY: Duration = Duration::from_millis(EVERY_MS);

    /// Counts an event at `now`. When a warning is due, returns the count to give in it (this
    /// event included) and starts counting again.
    pub fn count(&mut self, now: Instant) -> Option<u64> {
        self.since_warning += 1;
        let due = self
            .warned_at
            .is_none_or(|t| now.saturating_duration_since(t) >= Self::EVERY);
        if !due {
            return None;
        }
        let events = self.since_warning;
        self.since_warning = 0;
        self.warned_at = Some(now);
        Some(events)
    }
}
