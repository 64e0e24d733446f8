//! The two drivers as the engine's devices.
//!
//! - [`LmsScanner`] runs the [`LmsDriver`] in a task of its own and hands its scans over a
//!   channel: the driver's `next_scan` may be in the middle of re-initialising the scanner, which
//!   must never be cancelled by the engine's polling clock, while a channel receive can be.
//! - [`PowerCubeHinge`] wraps the [`hinge::Hinge`] driver: it remembers the move in progress so
//!   each reading can be judged by the driver's robust "finished" rule, and turns a retryable
//!   driver error into a recovery (reset, and re-home if needed) reported as [`DeviceFault::Recovered`].

use std::time::Duration;

use tiltscan_protocol::scene::{self, RangeUnit, ScanField, ScannerInfo};
use tiltscan_protocol::sick::Units;
use tokio::sync::{mpsc, oneshot};
use tracing::{debug, warn};

use super::device::{DeviceFault, HingeDevice, HingeReading, Scan, ScannerDevice, ScannerEvent};
use crate::hinge::{self, HingeError, Progress, RampMove};
use crate::lms::{self, LmsDriver, LmsError, ScanEvent};
use crate::transport::{CanBus, SerialLink};

/// Scans buffered between the scanner task and the engine (about 13 s at 0.25°); when the
/// engine does not read (between scenes), older scans are dropped rather than queued.
const SCAN_BUFFER: usize = 256;

enum Command {
    Start(oneshot::Sender<Result<(), DeviceFault>>),
    Stop(oneshot::Sender<Result<(), DeviceFault>>),
}

fn lms_fault(e: &LmsError) -> DeviceFault {
    // The driver has already retried and re-initialised where that could help; what reaches
    // the engine needs a person.
    DeviceFault::Fatal(e.to_string())
}

/// The scanner behind its driver task.
#[derive(Debug)]
pub struct LmsScanner {
    info: ScannerInfo,
    scan_interval: Duration,
    commands: mpsc::Sender<Command>,
    events: mpsc::Receiver<Result<ScannerEvent, DeviceFault>>,
}

impl std::fmt::Debug for Command {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Start(_) => "Start",
            Self::Stop(_) => "Stop",
        })
    }
}

/// The scene header's description of a connected scanner.
pub fn scanner_info<L: SerialLink>(driver: &LmsDriver<L>) -> ScannerInfo {
    let info = driver.info();
    let config = driver.config();
    let field = lms::scan_field(info.variant, None).unwrap_or(ScanField {
        first_centideg: 0,
        step_centideg: info.variant.resolution.centidegrees(),
        count: 0,
    });
    ScannerInfo {
        type_string: info.type_string.clone(),
        field,
        units: range_unit(config.units),
        measuring_mode: config.measuring_mode.code(),
        baud: info.baud.bits_per_second(),
        interlaced: config.interlaced,
        mirror_turn_ns: u64::try_from(lms::MIRROR_PERIOD.as_nanos()).unwrap_or(13_320_000),
    }
}

/// The time between complete scans as they reach the host at the driver's line rate. In
/// interlaced mode every mirror turn sends a partial scan, and a complete scan is the field's
/// turns of them.
pub fn delivered_scan_interval<L: SerialLink>(driver: &LmsDriver<L>) -> Duration {
    let info = driver.info();
    let config = driver.config();
    let one = lms::expected_scan_interval(info.variant, config.interlaced, info.baud);
    if config.interlaced {
        let turns = lms::scan_field(info.variant, None).map_or(1, |f| f.turns());
        one * u32::from(turns)
    } else {
        one
    }
}

fn range_unit(units: Units) -> RangeUnit {
    match units {
        Units::Millimetres => RangeUnit::Millimetre,
        // The driver refuses to run with reserved unit codes; centimetres is the LMS default.
        _ => RangeUnit::Centimetre,
    }
}

impl LmsScanner {
    /// Moves a connected driver into its own task.
    pub fn spawn<L: SerialLink + 'static>(driver: LmsDriver<L>) -> Self {
        let info = scanner_info(&driver);
        let scan_interval = delivered_scan_interval(&driver);
        let (commands, command_rx) = mpsc::channel(4);
        let (event_tx, events) = mpsc::channel(SCAN_BUFFER);
        tokio::spawn(scanner_task(driver, command_rx, event_tx));
        Self {
            info,
            scan_interval,
            commands,
            events,
        }
    }

    async fn command(
        &mut self,
        make: fn(oneshot::Sender<Result<(), DeviceFault>>) -> Command,
    ) -> Result<(), DeviceFault> {
        let (tx, rx) = oneshot::channel();
        let gone = || DeviceFault::Fatal("the scanner's driver task has ended".into());
        self.commands.send(make(tx)).await.map_err(|_| gone())?;
        rx.await.map_err(|_| gone())?
    }
}

async fn scanner_task<L: SerialLink>(
    mut driver: LmsDriver<L>,
    mut commands: mpsc::Receiver<Command>,
    events: mpsc::Sender<Result<ScannerEvent, DeviceFault>>,
) {
    let mut streaming = false;
    loop {
        // Commands are taken between scans only, so `next_scan` (which may be re-initialising
        // the scanner) always runs to completion.
        let command = if streaming {
            match commands.try_recv() {
                Ok(c) => Some(c),
                Err(mpsc::error::TryRecvError::Empty) => None,
                Err(mpsc::error::TryRecvError::Disconnected) => break,
            }
        } else {
            match commands.recv().await {
                Some(c) => Some(c),
                None => break,
            }
        };
        match command {
            Some(Command::Start(reply)) => {
                let r = if streaming {
                    Ok(())
                } else {
                    driver.start_streaming().await.map_err(|e| lms_fault(&e))
                };
                streaming = r.is_ok();
                let _ = reply.send(r);
                continue;
            }
            Some(Command::Stop(reply)) => {
                streaming = false;
                let _ = reply.send(driver.stop().await.map_err(|e| lms_fault(&e)));
                continue;
            }
            None => {}
        }
        let event = match driver.next_scan().await {
            Ok(ScanEvent::Scan(s)) => Ok(ScannerEvent::Scan(Scan {
                received: s.received_at,
                acquired: s.acquired_at,
                field: s.field,
                units: range_unit(s.units),
                partial: s.partial.map(|p| p.number()),
                status: s.status.0,
                counters: s.real_time.map(|r| [r.scan, r.telegram]),
                ranges: s.values,
            })),
            Ok(ScanEvent::Reinitialised { cause, .. }) => {
                warn!(%cause, "scanner re-initialised");
                Ok(ScannerEvent::Reinitialised {
                    reason: match cause {
                        lms::ReinitCause::PowerOn => "the scanner sent its power-on string".into(),
                        lms::ReinitCause::Silence => "the scanner fell silent".into(),
                        lms::ReinitCause::ErrorStatus(status) => format!(
                            "the scanner's scan reported an error (status byte {:02X}h); reset it",
                            status.0
                        ),
                    },
                })
            }
            Err(e) => {
                streaming = false;
                Err(lms_fault(&e))
            }
        };
        match events.try_send(event) {
            Ok(()) => {}
            Err(mpsc::error::TrySendError::Full(_)) => debug!("scan dropped: nobody is reading"),
            Err(mpsc::error::TrySendError::Closed(_)) => break,
        }
    }
    // Leave the scanner quiet for whoever opens it next.
    if streaming && let Err(e) = driver.stop().await {
        debug!(%e, "stopping the scanner at exit");
    }
}

impl ScannerDevice for LmsScanner {
    fn info(&self) -> ScannerInfo {
        self.info.clone()
    }

    fn scan_interval(&self) -> Duration {
        self.scan_interval
    }

    fn discard_queued(&mut self) {
        let mut dropped = 0usize;
        while let Ok(event) = self.events.try_recv() {
            dropped += 1;
            match event {
                Ok(ScannerEvent::Scan(_)) => {}
                Ok(ScannerEvent::Reinitialised { reason }) => {
                    debug!(%reason, "dropping a re-initialisation from between scenes");
                }
                Err(e) => debug!(%e, "dropping a scanner fault from between scenes"),
            }
        }
        if dropped > 0 {
            debug!(dropped, "events from between scenes dropped");
        }
    }

    async fn start_streaming(&mut self) -> Result<(), DeviceFault> {
        self.command(Command::Start).await
    }

    async fn next_event(&mut self) -> Result<ScannerEvent, DeviceFault> {
        self.events.recv().await.unwrap_or_else(|| {
            Err(DeviceFault::Fatal(
                "the scanner's driver task has ended".into(),
            ))
        })
    }

    async fn stop_streaming(&mut self) -> Result<(), DeviceFault> {
        self.command(Command::Stop).await?;
        // Scans queued before the stop belong to no scene.
        while self.events.try_recv().is_ok() {}
        Ok(())
    }
}

/// The PowerCube hinge as the engine's device.
#[derive(Debug)]
pub struct PowerCubeHinge<B> {
    hinge: hinge::Hinge<B>,
    module_id: u8,
    moving: Option<RampMove>,
    ramp: (f32, f32),
    current_velocity: f32,
}

impl<B: CanBus> PowerCubeHinge<B> {
    /// Wraps a connected driver whose moves use `ramp_velocity` and `ramp_acceleration`, or
    /// the module's maximum velocity and acceleration where those are lower (the module caps
    /// its ramps at them, and the engine's time budgets must know).
    pub fn new(hinge: hinge::Hinge<B>) -> Self {
        let cfg = hinge.config();
        let info = hinge.info();
        let cap = |wanted: f32, max: f32| if max > 0.0 { wanted.min(max) } else { wanted };
        let ramp = (
            cap(cfg.ramp_velocity, info.max_velocity),
            cap(cfg.ramp_acceleration, info.max_acceleration),
        );
        let module_id = cfg.module.get();
        Self {
            hinge,
            module_id,
            moving: None,
            ramp,
            current_velocity: ramp.0,
        }
    }

    /// The driver.
    pub fn driver(&self) -> &hinge::Hinge<B> {
        &self.hinge
    }

    /// A driver error as the engine sees it: retryable ones are recovered here (reset, and
    /// re-home if the module lost its home), so the engine can simply move again. A fatal one
    /// with a move of ours perhaps still running halts the module first: the capture ends here,
    /// and nobody would be watching the rest of that move (a sweep is one long ramp).
    async fn fault(&mut self, e: HingeError) -> DeviceFault {
        let was_moving = self.moving.take().is_some();
        if !e.is_retryable() {
            if was_moving {
                self.halt_after(&e).await;
            }
            return DeviceFault::Fatal(e.to_string());
        }
        warn!(%e, "hinge fault; resetting the module");
        match self.hinge.recover().await {
            Ok(()) => {
                // The recovery re-applied the driver's ramp settings, which are the last ones
                // `set_ramp` took (a sweep's velocity, say): later moves start from those.
                self.current_velocity = self.hinge.config().ramp_velocity;
                DeviceFault::Recovered(e.to_string())
            }
            Err(again) => {
                if was_moving {
                    self.halt_after(&again).await;
                }
                DeviceFault::Fatal(format!("{e}; recovery failed: {again}"))
            }
        }
    }

    /// Best effort: a module that does not answer cannot be halted from here either.
    async fn halt_after(&mut self, cause: &HingeError) {
        match self.hinge.halt().await {
            Ok(()) => warn!(%cause, "hinge halted: the capture cannot go on"),
            // Often the same error (a bus that is gone): said once.
            Err(e) if e.to_string() == cause.to_string() => {
                warn!(%cause, "the hinge could not be halted either");
            }
            Err(e) => warn!(%cause, %e, "the hinge could not be halted"),
        }
    }
}

impl<B: CanBus> HingeDevice for PowerCubeHinge<B> {
    fn info(&self) -> scene::HingeInfo {
        let i = self.hinge.info();
        scene::HingeInfo {
            module_id: self.module_id,
            description: format!(
                "PowerCube firmware 0x{:04X}, serial {}",
                i.firmware, i.serial
            ),
            min_rad: f64::from(i.limits.min),
            max_rad: f64::from(i.limits.max),
        }
    }

    async fn move_to(&mut self, target: f64, velocity: Option<f64>) -> Result<(), DeviceFault> {
        #[allow(clippy::cast_possible_truncation)] // the module works in f32
        let want = velocity.map_or(self.ramp.0, |v| v as f32);
        if want != self.current_velocity {
            if let Err(e) = self.hinge.set_ramp(want, self.ramp.1).await {
                return Err(self.fault(e).await);
            }
            self.current_velocity = want;
        }
        #[allow(clippy::cast_possible_truncation)]
        match self.hinge.start_ramp(target as f32).await {
            Ok((mv, _)) => {
                self.moving = Some(mv);
                Ok(())
            }
            Err(e) => Err(self.fault(e).await),
        }
    }

    async fn poll(&mut self) -> Result<HingeReading, DeviceFault> {
        let sample = match self.hinge.sample().await {
            Ok(s) => s,
            Err(e) => return Err(self.fault(e).await),
        };
        let settled = match self.moving {
            Some(mv) => match self.hinge.progress(&mv, &sample).await {
                Ok(Progress::Finished) => {
                    self.moving = None;
                    true
                }
                Ok(Progress::Moving) => false,
                Err(e) => return Err(self.fault(e).await),
            },
            None => !sample
                .state
                .contains(tiltscan_protocol::powercube::ShortState::MOTION),
        };
        Ok(HingeReading {
            at: sample.at,
            position_rad: f64::from(sample.position),
            settled,
        })
    }

    fn ramp_limits(&self) -> (f64, f64) {
        (f64::from(self.ramp.0), f64::from(self.ramp.1))
    }

    fn max_velocity(&self) -> f64 {
        // The module's maximum velocity in force (0x4F), read at start-up; 0 if it was not.
        let max = f64::from(self.hinge.info().max_velocity);
        if max > 0.0 { max } else { f64::INFINITY }
    }

    async fn halt(&mut self) -> Result<(), DeviceFault> {
        self.moving = None;
        self.hinge
            .halt()
            .await
            .map_err(|e| DeviceFault::Fatal(e.to_string()))
    }
}
