//! The capture engine: one sweep of the hinge becomes one scene file.
//!
//! The engine owns neither device's protocol: it asks the scanner for scans and the hinge for
//! moves and readings, polls the hinge on its own clock (≥ 150 Hz) while the scan stream runs,
//! and writes every scan through [`crate::store`] the moment its pitch is known, so a kill at
//! any instant loses at most the scan in flight. Nothing it does waits for the disk: the store
//! fsyncs on a thread of the scene's own, and the engine begins and closes scenes (which fsync
//! there and then) on tokio's blocking threads, so a slow card never stalls the runtime that
//! reads the scanner and polls the hinge.

use std::collections::{BTreeMap, VecDeque};
use std::io;
use std::path::{Path, PathBuf};
use std::time::Duration;

use tiltscan_protocol::scene::{
    Calibration, CaptureSettings, PitchSample, ScanRecord, SceneHeader, SceneOutcome, Strategy,
};
use tiltscan_protocol::sick::{Condition, StatusByte};
use tokio::sync::watch;
use tokio::time::{Instant, MissedTickBehavior};
use tracing::{debug, info, warn};

use super::device::{DeviceFault, HingeDevice, HingeReading, Scan, ScannerDevice, ScannerEvent};
use super::plan::{self, NotYet, PlanError};
use crate::store::{self, Corpus, SceneFile, StoreError};

/// How a capture is run.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureOptions {
    /// The pitch range and step, and the strategy.
    pub settings: CaptureSettings,
    /// The rig geometry written into each header.
    pub calibration: Calibration,
    /// Hinge polling period (5 ms = 200 Hz; the reference asks for ≥ 150 Hz).
    pub poll_interval: Duration,
    /// A continuous-sweep scan whose bracketing hinge readings are further apart than this is
    /// counted and logged as poorly timed (its samples are saved all the same).
    pub max_bracket: Duration,
    /// Where the hinge rests between scenes, radians.
    pub park_rad: f64,
    /// How many times a move is retried after the hinge driver recovered the module.
    pub move_retries: u32,
    /// How long to wait for a scan before the scene is given up (the scanner driver
    /// re-initialises a silent scanner well before this).
    pub scan_timeout: Duration,
    /// Free-form notes copied into each header.
    pub notes: BTreeMap<String, String>,
    /// The program name and version written into each header.
    pub software: String,
}

impl CaptureOptions {
    /// The thesis rig's defaults for `settings`: 200 Hz polling, 20 ms
    /// brackets, park at 0°, two retries, 10 s scan timeout.
    pub fn new(settings: CaptureSettings) -> Self {
        Self {
            settings,
            calibration: Calibration::default(),
            poll_interval: Duration::from_millis(5),
            max_bracket: Duration::from_millis(20),
            park_rad: 0.0,
            move_retries: 2,
            scan_timeout: Duration::from_secs(10),
            notes: BTreeMap::new(),
            software: concat!("tiltscand ", env!("CARGO_PKG_VERSION")).to_owned(),
        }
    }
}

/// Why a capture could not go on.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CaptureError {
    /// The capture settings cannot be planned.
    #[error("capture settings: {0}")]
    Plan(#[from] PlanError),
    /// The pitch range lies outside the hinge's soft limits.
    #[error(
        "pitch range {from:.2}°..{to:.2}° is outside the hinge's limits {min:.2}°..{max:.2}°; \
         narrow --pitch-from/--pitch-to or widen the module's soft limits"
    )]
    OutOfLimits {
        /// Range start, degrees.
        from: f64,
        /// Range end, degrees.
        to: f64,
        /// Lower limit, degrees.
        min: f64,
        /// Upper limit, degrees.
        max: f64,
    },
    /// A continuous sweep's step needs the hinge faster than it goes: it would sweep at its
    /// maximum velocity instead, with the scans closer together than the step asked for.
    #[error(
        "pitch step {step:.2}° sweeps the hinge at {velocity:.1}°/s (a scan every \
         {interval_ms:.2} ms), beyond its maximum velocity {max_velocity:.1}°/s; the largest \
         step it can sweep at this scan rate is {max_step:.2}°: lower --pitch-step \
         (capture.pitch_step_deg) to at most that, or use step-and-scan"
    )]
    SweepTooFast {
        /// The step asked for, degrees.
        step: f64,
        /// The sweep velocity it needs, degrees per second.
        velocity: f64,
        /// The hinge's maximum velocity, degrees per second.
        max_velocity: f64,
        /// The time between scans, milliseconds.
        interval_ms: f64,
        /// The largest step the hinge can sweep at this scan rate, degrees (rounded down to
        /// a hundredth).
        max_step: f64,
    },
    /// The scanner failed for good; the scene in flight was closed.
    #[error("scanner: {0}")]
    Scanner(DeviceFault),
    /// The hinge failed for good (E-stop, power fault); the scene in flight was closed.
    #[error("{}", about_hinge(&.0.to_string()))]
    Hinge(DeviceFault),
    /// The hinge did not come to rest at its park pitch in the time the move should take; it
    /// was halted where it was.
    #[error(
        "hinge did not come to rest at its park pitch {target:.2}° within {waited:.1?} (at \
         {position:.2}° when halted); check the module's ramp velocity and for a blocked hinge"
    )]
    ParkTimeout {
        /// The park pitch, degrees.
        target: f64,
        /// Where the hinge was when halted, degrees.
        position: f64,
        /// How long the park waited.
        waited: Duration,
    },
    /// A stop was requested before the scene began.
    #[error("stopped before the scene began")]
    Stopped,
    /// The corpus could not be written; the scene in flight is left as `.partial`, for
    /// recovery to close as interrupted at the next start.
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// What one scene came to.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneReport {
    /// The closed scene file.
    pub path: PathBuf,
    /// Scans written.
    pub scans: u32,
    /// Complete or why not.
    pub outcome: SceneOutcome,
    /// Continuous-sweep scans whose hinge bracket exceeded [`CaptureOptions::max_bracket`].
    pub wide_brackets: u32,
    /// Scans the scanner did not deliver (CRC errors, a busy host), counted from the gaps
    /// between consecutive acquisition times of a continuous sweep.
    pub missing_scans: u32,
    /// From the scene's start to its close: starting the stream (setting up a scanner that was
    /// power-cycled, too), the moves and the scans.
    pub duration: Duration,
    /// Time spent moving to the start pitch, the part of the duration no strategy can save.
    pub travel: Duration,
    /// Abnormal conditions the scanner's status bytes reported (a polluted front screen, a
    /// warning or error level, implausible values), each with the number of scans it was on,
    /// in [`Condition`] order. The scans are kept: each record holds its status byte.
    pub scanner_conditions: Vec<(Condition, u32)>,
}

impl SceneReport {
    /// [`SceneReport::scanner_conditions`] in words, one per condition, e.g. `front screen
    /// polluted in 120 of 182 scans`.
    pub fn scanner_warnings(&self) -> Vec<String> {
        self.scanner_conditions
            .iter()
            .map(|(c, n)| format!("{c} in {n} of {} scans", self.scans))
            .collect()
    }
}

/// Progress, reported after each scan written.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// The scene's number.
    pub scene: u64,
    /// Scans written so far.
    pub scans: u32,
    /// Scans the plan expects.
    pub expected: u32,
    /// The last scan's pitch, radians.
    pub pitch_rad: f64,
    /// The last scan's status byte (see [`StatusByte::conditions`]).
    pub status: u8,
}

/// Drives a scanner and a hinge through sweeps.
#[derive(Debug)]
pub struct Capturer<S, H> {
    scanner: S,
    hinge: H,
    options: CaptureOptions,
    epoch: Instant,
    /// The scene the last [`Capturer::capture_scene`] closed as interrupted before returning
    /// a device's failure.
    failed_scene: Option<SceneReport>,
}

/// How the body of a sweep ended, before the scene is closed.
enum Ending {
    Done,
    Interrupted(String),
    Failed(CaptureError, String),
    /// The scene could not be written: it is not closed.
    Unwritten(StoreError),
}

impl<S: ScannerDevice, H: HingeDevice> Capturer<S, H> {
    /// An engine over initialised devices. Monotonic timestamps in the files count from
    /// `epoch` (pass the same instant for every scene of a corpus).
    pub fn new(scanner: S, hinge: H, options: CaptureOptions, epoch: Instant) -> Self {
        Self {
            scanner,
            hinge,
            options,
            epoch,
            failed_scene: None,
        }
    }

    /// The scene the last [`capture_scene`](Self::capture_scene) closed as interrupted before
    /// it returned a device's failure (the report it would have returned); `None` after a
    /// capture that returned its report, or whose failure left no closed scene.
    pub fn failed_scene(&self) -> Option<&SceneReport> {
        self.failed_scene.as_ref()
    }

    /// The options.
    pub fn options(&self) -> &CaptureOptions {
        &self.options
    }

    /// What a corpus captured by this capturer records: the software, both devices, the
    /// capture settings and the calibration.
    pub fn corpus_info(&self) -> tiltscan_protocol::corpus::CorpusInfo {
        tiltscan_protocol::corpus::CorpusInfo::new(
            self.options.software.clone(),
            self.scanner.info(),
            self.hinge.info(),
            self.options.settings,
            self.options.calibration,
        )
    }

    /// Replaces the capture settings (between scenes).
    pub fn set_settings(&mut self, settings: CaptureSettings) {
        self.options.settings = settings;
    }

    /// The devices, to hand back to their owner.
    pub fn into_devices(self) -> (S, H) {
        (self.scanner, self.hinge)
    }

    /// The scanner.
    pub fn scanner(&self) -> &S {
        &self.scanner
    }

    /// The hinge.
    pub fn hinge(&self) -> &H {
        &self.hinge
    }

    fn ns(&self, t: Instant) -> u64 {
        u64::try_from(t.saturating_duration_since(self.epoch).as_nanos()).unwrap_or(u64::MAX)
    }

    /// The number of scans the current settings plan for ([`plan::expected_scans`]): a
    /// continuous sweep may get one more.
    pub fn expected_scans(&self) -> Result<u32, PlanError> {
        let s = &self.options.settings;
        let pitches = plan::step_pitches(s.pitch_from_rad, s.pitch_to_rad, s.pitch_step_rad)?;
        Ok(plan::expected_scans(s.strategy, pitches.len()))
    }

    /// The time between the scans a sweep is paced by, nanoseconds. Paced by the scans as
    /// they arrive, not by the mirror: at a low line rate the LMS sends only every n-th scan,
    /// and a sweep at the mirror's pace would be n times sparser than the step asked for.
    fn sweep_interval_ns(&self) -> u64 {
        let info = self.scanner.info();
        u64::try_from(self.scanner.scan_interval().as_nanos())
            .unwrap_or(u64::MAX)
            .max(plan::scan_period_ns(&info.field, info.mirror_turn_ns))
    }

    /// Checks the settings against the plan rules, the hinge's limits and, for a continuous
    /// sweep, the hinge's maximum velocity.
    pub fn check(&self) -> Result<Vec<f64>, CaptureError> {
        let s = &self.options.settings;
        let pitches = plan::step_pitches(s.pitch_from_rad, s.pitch_to_rad, s.pitch_step_rad)?;
        if s.strategy == Strategy::ContinuousSweep {
            let interval_ns = self.sweep_interval_ns();
            let velocity = plan::sweep_velocity(s.pitch_step_rad, interval_ns);
            let max = self.hinge.max_velocity();
            // A hair over, from rounding, is no refusal.
            if velocity > max * (1.0 + 1e-9) {
                let interval_s = interval_ns as f64 * 1e-9;
                return Err(CaptureError::SweepTooFast {
                    step: s.pitch_step_rad.to_degrees(),
                    velocity: velocity.to_degrees(),
                    max_velocity: max.to_degrees(),
                    interval_ms: interval_s * 1e3,
                    max_step: ((max * interval_s).to_degrees() * 100.0).floor() / 100.0,
                });
            }
        }
        let h = self.hinge.info();
        let (lo, hi) = (
            s.pitch_from_rad.min(s.pitch_to_rad),
            s.pitch_from_rad.max(s.pitch_to_rad),
        );
        if lo < h.min_rad || hi > h.max_rad {
            return Err(CaptureError::OutOfLimits {
                from: s.pitch_from_rad.to_degrees(),
                to: s.pitch_to_rad.to_degrees(),
                min: h.min_rad.to_degrees(),
                max: h.max_rad.to_degrees(),
            });
        }
        Ok(pitches)
    }

    /// Captures one scene into `corpus`. A stop request (`stop` turning true) finishes the scan
    /// in flight and closes the scene as interrupted. A fatal device error closes the scene
    /// as interrupted and is returned; the scans before it stay valid.
    pub async fn capture_scene(
        &mut self,
        corpus: &Corpus,
        stop: &mut watch::Receiver<bool>,
        progress: &mut (dyn FnMut(Progress) + Send),
    ) -> Result<SceneReport, CaptureError> {
        self.failed_scene = None;
        let pitches = self.check()?;
        if *stop.borrow() {
            return Err(CaptureError::Stopped);
        }
        let started = Instant::now();
        let mut header = SceneHeader {
            // Numbered below, off the runtime thread: numbering reads the whole scenes/ folder.
            scene: 0,
            started_wall_ns: store::now_wall_ns(),
            started_monotonic_ns: self.ns(started),
            scanner: self.scanner.info(),
            hinge: self.hinge.info(),
            capture: self.options.settings,
            calibration: self.options.calibration,
            software: self.options.software.clone(),
            notes: self.options.notes.clone(),
        };
        let begin = corpus.clone();
        let (number, mut file) = off_runtime(corpus.root(), move || {
            header.scene = begin.next_scene_number()?;
            Ok((header.scene, begin.begin_scene(&header)?))
        })
        .await?;
        info!(scene = number, path = %file.path().display(), strategy = ?self.options.settings.strategy, "scene started");
        let mut run = Run {
            number,
            expected: plan::expected_scans(self.options.settings.strategy, pitches.len()),
            wide: 0,
            missing: 0,
            travel: Duration::ZERO,
            status: StatusWatch::default(),
        };
        self.scanner.discard_queued();
        let ending = match self.scanner.start_streaming().await {
            Err(DeviceFault::Fatal(e)) => Ending::Failed(
                CaptureError::Scanner(DeviceFault::Fatal(e.clone())),
                format!("scanner: {e}"),
            ),
            _ => match self.options.settings.strategy {
                Strategy::StepAndScan => {
                    self.step_and_scan(&pitches, &mut file, &mut run, stop, progress)
                        .await
                }
                Strategy::ContinuousSweep => self.sweep(&mut file, &mut run, stop, progress).await,
            },
        };
        let scans = file.scans();
        let (outcome, error) = match ending {
            Ending::Done => (SceneOutcome::Complete, None),
            Ending::Interrupted(reason) => (SceneOutcome::Interrupted { reason }, None),
            Ending::Failed(e, reason) => (SceneOutcome::Interrupted { reason }, Some(e)),
            Ending::Unwritten(e) => {
                warn!(scene = number, scans, path = %file.path().display(), %e, "cannot write the scene; left as .partial");
                return Err(CaptureError::Store(e));
            }
        };
        let partial = file.path().to_path_buf();
        let closing = outcome.clone();
        let path = match off_runtime(&partial, move || file.close(closing)).await {
            Ok(path) => path,
            // The device's failure decides what the service does next (a fatal one ends it
            // for systemd to restart); the store's comes second and is only logged.
            Err(store) => {
                if let Some(device) = error {
                    warn!(scene = number, path = %partial.display(), %store, "cannot close the scene after a device failure; left as .partial");
                    return Err(device);
                }
                return Err(CaptureError::Store(store));
            }
        };
        let report = SceneReport {
            path,
            scans,
            outcome,
            wide_brackets: run.wide,
            missing_scans: run.missing,
            duration: started.elapsed(),
            travel: run.travel,
            scanner_conditions: run.status.counts.into_iter().collect(),
        };
        for warning in report.scanner_warnings() {
            warn!(scene = number, %warning, "the scanner reported an abnormal status during the scene");
        }
        match &report.outcome {
            SceneOutcome::Complete => {
                info!(
                    scene = number,
                    scans,
                    seconds = report.duration.as_secs_f64(),
                    "scene complete"
                );
            }
            SceneOutcome::Interrupted { reason } => {
                warn!(scene = number, scans, %reason, "scene closed as interrupted");
            }
        }
        match error {
            Some(e) => {
                self.failed_scene = Some(report);
                Err(e)
            }
            None => Ok(report),
        }
    }

    /// Moves the hinge to its park pitch and waits until it is still; moves again after a
    /// recovered hinge fault (the driver reset the module and the move was lost), up to
    /// [`CaptureOptions::move_retries`] times, as a capture's moves do. A hinge still moving
    /// after the travel time plus a margin is halted and the park is an error
    /// ([`CaptureError::ParkTimeout`]): whoever calls this (at shutdown, between scenes) must
    /// not go on believing the hinge at rest.
    pub async fn park(&mut self) -> Result<(), CaptureError> {
        let target = self.options.park_rad;
        let started = Instant::now();
        let mut retries = self.options.move_retries;
        let mut retry = |e: DeviceFault| match e {
            DeviceFault::Recovered(reason) if retries > 0 => {
                retries -= 1;
                warn!(%reason, "hinge fault while parking; moving again");
                Ok(())
            }
            e => Err(CaptureError::Hinge(e)),
        };
        'attempt: loop {
            let deadline = Instant::now() + self.move_budget(target).await;
            if let Err(e) = self.hinge.move_to(target, None).await {
                retry(e)?;
                continue 'attempt;
            }
            loop {
                let r = match self.hinge.poll().await {
                    Ok(r) => r,
                    Err(e) => {
                        retry(e)?;
                        continue 'attempt;
                    }
                };
                if r.settled {
                    return Ok(());
                }
                if Instant::now() >= deadline {
                    if let Err(e) = self.hinge.halt().await {
                        warn!(%e, "halting the hinge after a park that did not finish");
                    }
                    return Err(CaptureError::ParkTimeout {
                        target: target.to_degrees(),
                        position: r.position_rad.to_degrees(),
                        waited: started.elapsed(),
                    });
                }
                tokio::time::sleep(self.options.poll_interval).await;
            }
        }
    }

    /// Stops the scanner's stream (at shutdown).
    pub async fn stop_streaming(&mut self) -> Result<(), CaptureError> {
        self.scanner
            .stop_streaming()
            .await
            .map_err(CaptureError::Scanner)
    }

    /// How long a move to `target` may take before it counts as stuck: twice the ramp time from
    /// the current position, plus two seconds.
    async fn move_budget(&mut self, target: f64) -> Duration {
        let (v, a) = self.hinge.ramp_limits();
        let from = match self.hinge.poll().await {
            Ok(r) => r.position_rad,
            Err(_) => self.options.park_rad,
        };
        plan::move_budget(target - from, v, a)
    }

    /// Moves to `target` (at `velocity` or the ramp velocity) and polls until the move is
    /// finished; retries after a recovered hinge fault.
    async fn move_and_wait(
        &mut self,
        target: f64,
        stop: &mut watch::Receiver<bool>,
    ) -> Result<HingeReading, Ending> {
        let mut retries = self.options.move_retries;
        'attempt: loop {
            let deadline = Instant::now() + self.move_budget(target).await;
            if let Err(e) = self.hinge.move_to(target, None).await {
                match self.hinge_fault(e, &mut retries) {
                    Ok(()) => continue 'attempt,
                    Err(end) => return Err(end),
                }
            }
            let mut tick = poll_clock(self.options.poll_interval);
            loop {
                tokio::select! {
                    _ = tick.tick() => {}
                    true = stop_requested(stop) => return Err(Ending::Interrupted("stopped by request".into())),
                }
                match self.hinge.poll().await {
                    Ok(r) if r.settled => return Ok(r),
                    Ok(_) => {}
                    Err(e) => match self.hinge_fault(e, &mut retries) {
                        Ok(()) => continue 'attempt,
                        Err(end) => return Err(end),
                    },
                }
                if Instant::now() >= deadline {
                    return Err(Ending::Interrupted(format!(
                        "hinge did not reach {:.2}° in time",
                        target.to_degrees()
                    )));
                }
            }
        }
    }

    /// Decides what a hinge fault means for the move in progress: retry (the driver recovered
    /// the module and retries remain) or end the scene.
    fn hinge_fault(&self, e: DeviceFault, retries: &mut u32) -> Result<(), Ending> {
        match e {
            DeviceFault::Recovered(reason) if *retries > 0 => {
                *retries -= 1;
                warn!(%reason, "hinge fault during a move; moving again");
                Ok(())
            }
            DeviceFault::Recovered(reason) => {
                Err(Ending::Interrupted(format!("hinge kept failing: {reason}")))
            }
            fatal @ DeviceFault::Fatal(_) => {
                let reason = about_hinge(&fatal.to_string());
                Err(Ending::Failed(CaptureError::Hinge(fatal), reason))
            }
        }
    }

    fn scanner_fatal(e: DeviceFault) -> Ending {
        let reason = format!("scanner: {e}");
        Ending::Failed(CaptureError::Scanner(e), reason)
    }

    fn record(
        &self,
        scan: Scan,
        sequence: u32,
        pitch_rad: f64,
        samples: Vec<PitchSample>,
    ) -> ScanRecord {
        let now = Instant::now();
        let age =
            u64::try_from(now.saturating_duration_since(scan.received).as_nanos()).unwrap_or(0);
        ScanRecord {
            sequence,
            received_monotonic_ns: self.ns(scan.received),
            acquired_monotonic_ns: self.ns(scan.acquired),
            wall_ns: store::now_wall_ns().saturating_sub(age),
            pitch_rad,
            pitch_samples: samples,
            field: scan.field,
            units: scan.units,
            partial: scan.partial,
            status: scan.status,
            scanner_counters: scan.counters,
            ranges: scan.ranges,
        }
    }

    /// When the scan's oldest mirror turn began.
    fn window_start(&self, scan: &Scan) -> Instant {
        let turns = u32::from(scan.field.turns());
        let turn = Duration::from_nanos(self.scanner.info().mirror_turn_ns);
        scan.acquired
            .checked_sub(turn * turns)
            .unwrap_or(scan.acquired)
    }

    async fn step_and_scan(
        &mut self,
        pitches: &[f64],
        file: &mut SceneFile,
        run: &mut Run,
        stop: &mut watch::Receiver<bool>,
        progress: &mut (dyn FnMut(Progress) + Send),
    ) -> Ending {
        for (k, &target) in pitches.iter().enumerate() {
            let t0 = Instant::now();
            let settled = match self.move_and_wait(target, stop).await {
                Ok(r) => r,
                Err(end) => return end,
            };
            if k == 0 {
                run.travel = t0.elapsed();
            }
            // The next scan whose every mirror turn began after the hinge was still.
            let timeout = self.options.scan_timeout;
            let mut deadline = Instant::now() + timeout;
            let scan = loop {
                let event = tokio::select! {
                    ev = self.scanner.next_event() => ev,
                    _ = tokio::time::sleep_until(deadline) => {
                        return Ending::Interrupted(format!(
                            "no scan from the scanner within {:.1} s at pitch {:.2}°",
                            timeout.as_secs_f64(), target.to_degrees()));
                    }
                };
                deadline = Instant::now() + timeout;
                match event {
                    Ok(ScannerEvent::Scan(s)) if self.window_start(&s) >= settled.at => break s,
                    Ok(ScannerEvent::Scan(_)) => {}
                    Ok(ScannerEvent::Reinitialised { reason }) => {
                        // Step-and-scan loses nothing: the pitch simply waits for a scan from
                        // the re-initialised scanner.
                        warn!(%reason, "scanner re-initialised; waiting for its next scan");
                        if let Err(e) = self.scanner.start_streaming().await
                            && matches!(e, DeviceFault::Fatal(_))
                        {
                            return Self::scanner_fatal(e);
                        }
                    }
                    Err(e @ DeviceFault::Fatal(_)) => return Self::scanner_fatal(e),
                    Err(e) => warn!(%e, "scanner fault; waiting for its next scan"),
                }
            };
            let sample = PitchSample {
                monotonic_ns: self.ns(settled.at),
                pitch_rad: settled.position_rad,
            };
            let sequence = file.scans();
            let rec = self.record(scan, sequence, settled.position_rad, vec![sample]);
            if let Err(e) = file.append(&rec) {
                return Ending::Unwritten(e);
            }
            run.status.observe(run.number, rec.status);
            progress(Progress {
                scene: run.number,
                scans: file.scans(),
                expected: run.expected,
                pitch_rad: settled.position_rad,
                status: rec.status,
            });
            if *stop.borrow() {
                return Ending::Interrupted("stopped by request".into());
            }
        }
        Ending::Done
    }

    async fn sweep(
        &mut self,
        file: &mut SceneFile,
        run: &mut Run,
        stop: &mut watch::Receiver<bool>,
        progress: &mut (dyn FnMut(Progress) + Send),
    ) -> Ending {
        let s = self.options.settings;
        // Within the hinge's maximum velocity: checked before the scene began.
        let interval_ns = self.sweep_interval_ns();
        let velocity = plan::sweep_velocity(s.pitch_step_rad, interval_ns);
        let acceleration = self.hinge.ramp_limits().1;
        let limits = self.hinge.info();
        let (start, end) = plan::sweep_span(
            s.pitch_from_rad,
            s.pitch_to_rad,
            velocity,
            acceleration,
            limits.min_rad,
            limits.max_rad,
        );
        // Scans are kept while their pitch lies in the capture range (a hair's tolerance for
        // rounding); the run-up and run-out outside it are not part of the scene.
        let sign = if s.pitch_to_rad >= s.pitch_from_rad {
            1.0
        } else {
            -1.0
        };
        let eps = 1e-6;
        let t0 = Instant::now();
        let at_start = match self.move_and_wait(start, stop).await {
            Ok(r) => r,
            Err(end) => return end,
        };
        run.travel = t0.elapsed();
        let sweep_time = plan::travel_time_s(end - start, velocity, acceleration);
        let deadline = Instant::now() + Duration::from_secs_f64(2.0 * sweep_time + 2.0);
        if let Err(e) = self.hinge.move_to(end, Some(velocity)).await {
            return hinge_ending(e, "at the sweep's start");
        }
        let began = Instant::now();
        let max_bracket = u64::try_from(self.options.max_bracket.as_nanos()).unwrap_or(u64::MAX);
        // The reading at rest brackets the first scans, taken before the first poll.
        let mut samples = vec![PitchSample {
            monotonic_ns: self.ns(at_start.at),
            pitch_rad: at_start.position_rad,
        }];
        let mut pending: VecDeque<Scan> = VecDeque::new();
        let mut arrived_at: Option<Instant> = None;
        let mut last_acquired: Option<Instant> = None;
        let mut stopping = false;
        let mut tick = poll_clock(self.options.poll_interval);
        loop {
            tokio::select! {
                biased;
                _ = tick.tick() => {
                    match self.hinge.poll().await {
                        Ok(r) => {
                            samples.push(PitchSample { monotonic_ns: self.ns(r.at), pitch_rad: r.position_rad });
                            if arrived_at.is_none() && r.settled {
                                arrived_at = Some(r.at);
                            }
                        }
                        Err(e) => return hinge_ending(e, "mid-sweep"),
                    }
                }
                ev = self.scanner.next_event() => match ev {
                    Ok(ScannerEvent::Scan(scan)) => {
                        if self.window_start(&scan) >= began {
                            pending.push_back(scan);
                        }
                    }
                    Ok(ScannerEvent::Reinitialised { reason }) => {
                        return Ending::Interrupted(format!(
                            "scanner re-initialised mid-sweep ({reason}); scans are missing"));
                    }
                    Err(e @ DeviceFault::Fatal(_)) => return Self::scanner_fatal(e),
                    Err(e) => {
                        return Ending::Interrupted(format!("scanner fault mid-sweep: {e}"));
                    }
                },
                true = stop_requested(stop), if !stopping => {
                    stopping = true;
                }
            }
            // Write every pending scan whose pitch the readings now bracket.
            while let Some(scan) = pending.front() {
                let at = self.ns(scan.acquired);
                if arrived_at.is_some_and(|t| scan.acquired > t) {
                    // Acquired after the hinge stopped at the end: the sweep is over.
                    return Ending::Done;
                }
                let window = self.ns(self.window_start(scan));
                match plan::interpolate(&samples, window, at) {
                    Err(NotYet::Later) => break,
                    Err(NotYet::Before) => {
                        pending.pop_front();
                    }
                    Ok(ip) if sign * (ip.pitch_rad - s.pitch_from_rad) < -eps => {
                        // Still in the run-up.
                        pending.pop_front();
                    }
                    Ok(ip) if sign * (ip.pitch_rad - s.pitch_to_rad) > eps => {
                        // Past the end of the range: the scene is whole.
                        return Ending::Done;
                    }
                    Ok(ip) => {
                        if ip.bracket_ns > max_bracket {
                            run.wide += 1;
                            debug!(
                                bracket_ms = ip.bracket_ns as f64 * 1e-6,
                                "hinge readings too far apart for this scan"
                            );
                        }
                        if let Some(prev) = last_acquired {
                            let gap =
                                scan.acquired.saturating_duration_since(prev).as_nanos() as f64;
                            let lost = (gap / interval_ns as f64).round() - 1.0;
                            if lost >= 1.0 {
                                run.missing += lost as u32;
                                debug!(lost, "scans missing from the stream");
                            }
                        }
                        last_acquired = Some(scan.acquired);
                        let Some(scan) = pending.pop_front() else {
                            break;
                        };
                        let rec = self.record(scan, file.scans(), ip.pitch_rad, ip.samples);
                        if let Err(e) = file.append(&rec) {
                            return Ending::Unwritten(e);
                        }
                        run.status.observe(run.number, rec.status);
                        progress(Progress {
                            scene: run.number,
                            scans: file.scans(),
                            // A sweep may get one more than expected.
                            expected: run.expected.max(file.scans()),
                            pitch_rad: rec.pitch_rad,
                            status: rec.status,
                        });
                        if stopping {
                            return Ending::Interrupted("stopped by request".into());
                        }
                        prune(&mut samples, window);
                    }
                }
            }
            if Instant::now() >= deadline {
                return Ending::Interrupted(format!(
                    "the sweep to {:.2}° did not finish in time",
                    s.pitch_to_rad.to_degrees()
                ));
            }
        }
    }
}

/// Runs a store operation that waits for the disk on one of tokio's blocking threads.
async fn off_runtime<T: Send + 'static>(
    path: &Path,
    op: impl FnOnce() -> Result<T, StoreError> + Send + 'static,
) -> Result<T, StoreError> {
    tokio::task::spawn_blocking(op).await.unwrap_or_else(|e| {
        Err(StoreError::Io {
            path: path.to_path_buf(),
            source: io::Error::other(format!("the thread writing it failed: {e}")),
        })
    })
}

/// `hinge: MESSAGE`, unless the message names the hinge first already (the driver's say
/// `hinge module 11 on ...: ...` or `hinge: /dev/canable: ...`): no `hinge: hinge: ...`.
fn about_hinge(message: &str) -> String {
    if message.starts_with("hinge") {
        message.to_owned()
    } else {
        format!("hinge: {message}")
    }
}

/// A hinge fault that ends a sweep: a recovered module lost its velocity move, so the scene
/// is interrupted; a fatal one fails the capture.
fn hinge_ending(e: DeviceFault, when: &str) -> Ending {
    match e {
        DeviceFault::Recovered(reason) => {
            Ending::Interrupted(format!("hinge fault {when}: {reason}"))
        }
        fatal => {
            let reason = format!("hinge {when}: {fatal}");
            Ending::Failed(CaptureError::Hinge(fatal), reason)
        }
    }
}

struct Run {
    number: u64,
    expected: u32,
    wide: u32,
    missing: u32,
    travel: Duration,
    status: StatusWatch,
}

/// The scanner's status over a scene: abnormal conditions logged when they change (so a
/// polluted window is one warning a scene, not one a scan), and counted for the report.
#[derive(Debug, Default)]
struct StatusWatch {
    last: Vec<Condition>,
    counts: BTreeMap<Condition, u32>,
}

impl StatusWatch {
    fn observe(&mut self, scene: u64, status: u8) {
        let now = StatusByte(status).conditions();
        for c in &now {
            *self.counts.entry(*c).or_default() += 1;
        }
        if now != self.last {
            if now.is_empty() {
                info!(
                    scene,
                    status = format!("{status:02X}h"),
                    "the scanner's status is normal again"
                );
            } else {
                let conditions: Vec<String> = now.iter().map(ToString::to_string).collect();
                warn!(
                    scene,
                    status = format!("{status:02X}h"),
                    conditions = conditions.join(", "),
                    "the scanner reports an abnormal status"
                );
            }
            self.last = now;
        }
    }
}

/// Drops readings no later scan can need: all but the last one at or before `window_ns`.
fn prune(samples: &mut Vec<PitchSample>, window_ns: u64) {
    let keep_from = samples
        .partition_point(|s| s.monotonic_ns <= window_ns)
        .saturating_sub(1);
    samples.drain(..keep_from);
}

/// Resolves once a stop is requested (true), or never-true when the sender is gone (false).
/// Keeps the watch's read guard inside, so callers' futures stay `Send`.
pub(crate) async fn stop_requested(stop: &mut watch::Receiver<bool>) -> bool {
    stop.wait_for(|s| *s).await.is_ok()
}

fn poll_clock(period: Duration) -> tokio::time::Interval {
    let mut tick = tokio::time::interval(period);
    // A slow reply delays the next poll instead of triggering a burst of catch-up polls.
    tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
    tick
}
