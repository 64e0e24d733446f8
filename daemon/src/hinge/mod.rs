//! The hinge driver: one PowerCube rotary module on a CAN bus.
//!
//! [`Hinge`] owns the bus and keeps one request outstanding at a time (the protocol has no
//! sequence numbers, §2.3 of the reference): every request has a timeout and bounded retries,
//! replies that arrive for an earlier request are dropped, and after a timeout the late answer
//! is given time to arrive and be thrown away before the retry.
//!
//! A capture task owns the `Hinge` and interleaves moves with polling:
//!
//! ```text
//! let mv = hinge.start_ramp(target).await?;        // FRAMP_ACK: one round trip
//! loop {
//!     tick.tick().await;                            // e.g. every 5 ms: 200 Hz
//!     let s = hinge.sample().await?;                // 0x62 (pos + state) or 0x3C + 0x27
//!     samples.push(s);
//!     if hinge.progress(&mv, &s).await? == Progress::Finished { break }
//! }
//! ```
//!
//! [`Hinge::move_to_sampled`] is exactly that loop. A continuous sweep is
//! [`Hinge::start_velocity`], [`Hinge::sample`] at the poll rate, then [`Hinge::stop`].
//! Errors carry whether they are retryable ([`HingeError::is_retryable`]); after a retryable
//! one, [`Hinge::recover`] resets, and re-homes only a module that lost its home.

mod detect;
mod error;

pub use detect::{SLCAN_RATES, open_bus};
pub use error::{HingeError, classify};

use tiltscan_protocol::powercube::{
    self, Config, ModuleCommand, ModuleId, Motion, MoveStatus, Param, Reply, Request, ShortState,
    State, Value,
};
use tiltscan_protocol::scene::PitchSample;
use tokio::time::{Duration, Instant, MissedTickBehavior};

use crate::transport::CanBus;

/// What to do with hazardous config flags (DISABLE_ACK, SYNC_MOTION, WATCHDOG_ENABLE).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ConfigPolicy {
    /// Clear them and check that the module took it.
    #[default]
    Repair,
    /// Stop with [`HingeError::ConfigHazard`].
    Refuse,
}

/// Soft limits, rad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Lower limit.
    pub min: f32,
    /// Upper limit.
    pub max: f32,
}

impl Limits {
    /// Whether `p` lies within the limits.
    pub fn contains(&self, p: f32) -> bool {
        (self.min..=self.max).contains(&p)
    }
}

/// Driver settings.
#[derive(Debug, Clone, PartialEq)]
pub struct HingeConfig {
    /// The module's bus address.
    pub module: ModuleId,
    /// How long to wait for one reply (peers use 6–100 ms).
    pub request_timeout: Duration,
    /// Extra tries after a timeout.
    pub retries: u32,
    /// Resets tried before giving up (PCCtrl: 3).
    pub reset_tries: u32,
    /// Pause between reset tries (PCCtrl: 1.5 s).
    pub reset_pause: Duration,
    /// Pause after a reset before talking again (the reference: 0.2–0.5 s).
    pub after_reset: Duration,
    /// Longest a homing run may take (PCCtrl: 15 s).
    pub home_timeout: Duration,
    /// State polling period while homing or stopping.
    pub state_poll: Duration,
    /// Hazardous config flags: repair or refuse.
    pub config_policy: ConfigPolicy,
    /// Soft limits to set, within the module's own (its configured defaults, 0x03/0x04;
    /// [`HingeError::LimitsBeyondModule`] otherwise); `None` keeps the module's.
    pub limits: Option<Limits>,
    /// Maximum velocity to set (rad/s); `None` keeps the module's.
    pub max_velocity: Option<f32>,
    /// Maximum acceleration to set (rad/s²); `None` keeps the module's.
    pub max_acceleration: Option<f32>,
    /// Ramp velocity for FRAMP moves, rad/s.
    pub ramp_velocity: f32,
    /// Ramp acceleration for FRAMP and FVEL, rad/s².
    pub ramp_acceleration: f32,
    /// How close to the target a finished move must be, rad ([`DEFAULT_TOLERANCE_DEG`] unless
    /// set): a module at rest farther off is [`HingeError::OffTarget`].
    pub tolerance: f32,
    /// Angle polling period during moves (5 ms = 200 Hz; ≥ 150 Hz gives two samples per scan).
    pub poll_period: Duration,
}

/// How far from its target, degrees, the hinge may come to rest with the move still counted as
/// done, unless configured (`hinge.tolerance_deg`, `--hinge-tolerance`): 0.115° (0.002 rad),
/// six times a PowerCube's ±0.02° repeatability, and a tenth of a 1° scan's beam spacing.
pub const DEFAULT_TOLERANCE_DEG: f64 = 0.115;

/// The widest tolerance the daemon accepts, degrees: past this a hinge that stops short is a
/// fault to look into, not a setting.
pub const MAX_TOLERANCE_DEG: f64 = 2.0;

/// A tolerance in degrees as the driver takes it, rad.
#[allow(clippy::cast_possible_truncation)] // the module works in f32
pub fn tolerance_rad(deg: f64) -> f32 {
    deg.to_radians() as f32
}

/// Checks a tolerance given in degrees: finite, above 0 and at most [`MAX_TOLERANCE_DEG`].
pub fn check_tolerance_deg(deg: f64) -> Result<f64, String> {
    if deg.is_finite() && deg > 0.0 && deg <= MAX_TOLERANCE_DEG {
        Ok(deg)
    } else {
        Err(format!(
            "{deg}°: the hinge's position tolerance must be above 0° and at most \
             {MAX_TOLERANCE_DEG}°"
        ))
    }
}

impl HingeConfig {
    /// Defaults for module `module`, conservative for a scanner's inertia.
    pub fn new(module: ModuleId) -> Self {
        Self {
            module,
            request_timeout: Duration::from_millis(20),
            retries: 3,
            reset_tries: 3,
            reset_pause: Duration::from_millis(1500),
            after_reset: Duration::from_millis(200),
            home_timeout: Duration::from_secs(15),
            state_poll: Duration::from_millis(20),
            config_policy: ConfigPolicy::Repair,
            limits: None,
            max_velocity: None,
            max_acceleration: None,
            ramp_velocity: 0.5,
            ramp_acceleration: 1.0,
            tolerance: tolerance_rad(DEFAULT_TOLERANCE_DEG),
            poll_period: Duration::from_millis(5),
        }
    }

    fn validate(&self) -> Result<(), HingeError> {
        let positive = |name: &str, v: f32| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(HingeError::BadSetting(format!(
                    "{name} must be > 0, got {v}"
                )))
            }
        };
        positive("ramp velocity", self.ramp_velocity)?;
        positive("ramp acceleration", self.ramp_acceleration)?;
        positive("tolerance", self.tolerance)?;
        if let Some(v) = self.max_velocity {
            positive("max velocity", v)?;
        }
        if let Some(a) = self.max_acceleration {
            positive("max acceleration", a)?;
        }
        if let Some(l) = self.limits
            && !(l.min.is_finite() && l.max.is_finite() && l.min < l.max)
        {
            return Err(HingeError::BadSetting(format!(
                "soft limits [{}, {}] must be finite with min < max",
                l.min, l.max
            )));
        }
        if self.request_timeout.is_zero() || self.poll_period.is_zero() {
            return Err(HingeError::BadSetting(
                "request timeout and poll period must be > 0".into(),
            ));
        }
        Ok(())
    }
}

/// What the driver learned about the module at start-up.
#[derive(Debug, Clone, PartialEq)]
pub struct HingeInfo {
    /// Firmware version (0x1D).
    pub firmware: u16,
    /// Serial number (0x1A).
    pub serial: u32,
    /// Whether the firmware answers the combined read 0x62.
    pub pos_state_dio: bool,
    /// The config word after any repair.
    pub config: Config,
    /// The hazardous flags found (and repaired) at start-up.
    pub repaired: Config,
    /// Soft limits in force.
    pub limits: Limits,
    /// Maximum velocity in force, rad/s.
    pub max_velocity: f32,
    /// Maximum acceleration in force, rad/s².
    pub max_acceleration: f32,
}

/// One angle reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HingeSample {
    /// Midpoint of request and reply on tokio's clock: the best estimate of when the module
    /// read its encoder.
    pub at: Instant,
    /// Actual position, rad.
    pub position: f32,
    /// Short state (from the 0x62 reply, a motion ack, or derived from the full state).
    pub state: ShortState,
}

impl HingeSample {
    /// As stored in a scene: nanoseconds since `epoch` (a capture's monotonic zero).
    pub fn pitch_sample(&self, epoch: Instant) -> PitchSample {
        PitchSample {
            monotonic_ns: u64::try_from(self.at.saturating_duration_since(epoch).as_nanos())
                .unwrap_or(u64::MAX),
            pitch_rad: f64::from(self.position),
        }
    }
}

/// The pitch at `t`, linearly interpolated between the samples around it (sorted by time);
/// `None` outside them or across a gap longer than `max_gap` (Overbot's rule: better no
/// angle than a guessed one).
pub fn interpolate(samples: &[HingeSample], t: Instant, max_gap: Duration) -> Option<f64> {
    let after = samples.partition_point(|s| s.at < t);
    let b = samples.get(after)?;
    if b.at == t {
        return Some(f64::from(b.position));
    }
    let a = samples.get(after.checked_sub(1)?)?;
    let span = b.at.duration_since(a.at);
    if span > max_gap || span.is_zero() {
        return None;
    }
    let w = t.duration_since(a.at).as_secs_f64() / span.as_secs_f64();
    Some(f64::from(a.position) + w * (f64::from(b.position) - f64::from(a.position)))
}

/// A ramp move in progress.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RampMove {
    /// Target, rad.
    pub target: f32,
    /// Where it started, rad.
    pub from: f32,
    /// When it was commanded.
    pub started: Instant,
    /// How long the trapezoid takes at the ramp settings.
    pub expected: Duration,
    /// When to give up.
    pub deadline: Instant,
}

/// Whether a move is done.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// Still moving.
    Moving,
    /// At rest on target (the reference's robust rule, §1.10).
    Finished,
}

/// Counters of the driver's traffic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HingeStats {
    /// Requests sent, retries included.
    pub requests: u64,
    /// Requests that timed out.
    pub timeouts: u64,
    /// Frames dropped: stale replies, other modules, other protocols.
    pub dropped: u64,
}

/// How long a ramp from rest over `distance` takes at `vmax` and `amax`.
pub fn ramp_time(distance: f32, vmax: f32, amax: f32) -> Duration {
    let (d, v, a) = (f64::from(distance.abs()), f64::from(vmax), f64::from(amax));
    let secs = if d * a >= v * v {
        d / v + v / a
    } else {
        2.0 * (d / a).sqrt()
    };
    Duration::try_from_secs_f64(secs).unwrap_or(Duration::MAX)
}

/// Right after a motion command the module may still report the previous rest; a stop away
/// from the target only counts once this has passed.
const START_GRACE: Duration = Duration::from_millis(50);

/// The PowerCube hinge on bus `B`.
#[derive(Debug)]
pub struct Hinge<B> {
    bus: B,
    cfg: HingeConfig,
    info: HingeInfo,
    stats: HingeStats,
    /// Whether the module has answered a combined read 0x62 since `connect`.
    pos_state_dio_answered: bool,
}

struct Exchange {
    reply: Reply,
    sent: Instant,
    received: Instant,
}

impl Exchange {
    fn midpoint(&self) -> Instant {
        self.sent + self.received.saturating_duration_since(self.sent) / 2
    }
}

impl<B: CanBus> Hinge<B> {
    /// Brings the module up: reads firmware and serial number, checks (and repairs) the config
    /// word, resets (up to `reset_tries`), homes if it is not homed, and applies the limits and
    /// ramp settings.
    pub async fn connect(bus: B, cfg: HingeConfig) -> Result<Self, HingeError> {
        cfg.validate()?;
        let mut hinge = Self {
            bus,
            cfg,
            info: HingeInfo {
                firmware: 0,
                serial: 0,
                pos_state_dio: false,
                config: Config::empty(),
                repaired: Config::empty(),
                limits: Limits { min: 0.0, max: 0.0 },
                max_velocity: 0.0,
                max_acceleration: 0.0,
            },
            stats: HingeStats::default(),
            pos_state_dio_answered: false,
        };
        hinge.info.firmware = match hinge.get(Param::DefVersion).await? {
            Value::U16(v) => v,
            _ => 0,
        };
        hinge.info.pos_state_dio = powercube::has_pos_state_dio(hinge.info.firmware);
        hinge.info.serial = hinge.get_u32(Param::DefSerialNo).await?;
        hinge.check_config().await?;
        let state = hinge.reset().await?;
        if !state.contains(State::HOME_OK) {
            hinge.home().await?;
        }
        hinge.apply_settings().await?;
        Ok(hinge)
    }

    /// What was learned at start-up.
    pub fn info(&self) -> &HingeInfo {
        &self.info
    }

    /// The settings.
    pub fn config(&self) -> &HingeConfig {
        &self.cfg
    }

    /// Traffic counters.
    pub fn stats(&self) -> HingeStats {
        self.stats
    }

    /// The bus back, e.g. to reconnect.
    pub fn into_bus(self) -> B {
        self.bus
    }

    fn module(&self) -> ModuleId {
        self.cfg.module
    }

    // -----------------------------------------------------------------------------------------
    // Requests

    async fn transact(&mut self, request: Request) -> Result<Exchange, HingeError> {
        let frame = powercube::encode_request(self.module(), &request)?;
        let mut tries = 0;
        loop {
            tries += 1;
            self.flush().await?;
            let before = Instant::now();
            self.bus.send(&frame).await?;
            // A send can wait (SocketCAN: up to TX_QUEUE_WAIT for room in a full transmit
            // queue): the reply's time starts, and the sample's time stamp is taken, from the
            // moment the frame has gone to the bus, not from when it was asked to.
            let sent = Instant::now();
            self.stats.requests += 1;
            if let Some((reply, received)) = self.await_reply(&request, before, sent).await? {
                return Ok(Exchange {
                    reply,
                    sent,
                    received,
                });
            }
            self.stats.timeouts += 1;
            if tries > self.cfg.retries {
                return Err(HingeError::NoReply {
                    bus: self.bus.name().to_string(),
                    module: self.module(),
                    request: describe(&request),
                    tries,
                });
            }
            // A late answer to this try would otherwise be taken for the next one's.
            self.drain_for(self.cfg.request_timeout).await?;
        }
    }

    /// The reply to `request`, sent between `before` and `sent`: one that arrived before
    /// `before` answers an earlier request.
    async fn await_reply(
        &mut self,
        request: &Request,
        before: Instant,
        sent: Instant,
    ) -> Result<Option<(Reply, Instant)>, HingeError> {
        let deadline = sent + self.cfg.request_timeout;
        loop {
            let rx = match tokio::time::timeout_at(deadline, self.bus.recv()).await {
                Err(_) => return Ok(None),
                Ok(rx) => rx?,
            };
            match powercube::decode_reply(&rx.frame) {
                Ok((module, reply))
                    if module == self.module() && rx.at >= before && reply.answers(request) =>
                {
                    return Ok(Some((reply, rx.at)));
                }
                _ => self.stats.dropped += 1,
            }
        }
    }

    /// Drops whatever is queued now.
    async fn flush(&mut self) -> Result<(), HingeError> {
        // A zero timeout still polls the receive once, so this takes exactly what is queued.
        while let Ok(rx) = tokio::time::timeout(Duration::ZERO, self.bus.recv()).await {
            rx?;
            self.stats.dropped += 1;
        }
        Ok(())
    }

    /// Drops everything that arrives within `d`.
    async fn drain_for(&mut self, d: Duration) -> Result<(), HingeError> {
        let until = Instant::now() + d;
        while let Ok(rx) = tokio::time::timeout_at(until, self.bus.recv()).await {
            rx?;
            self.stats.dropped += 1;
        }
        Ok(())
    }

    async fn get(&mut self, param: Param) -> Result<Value, HingeError> {
        match self.transact(Request::Get(param)).await?.reply {
            Reply::Param(_, v) => Ok(v),
            // `answers` only lets a Param reply of this parameter through.
            other => unreachable_reply(other),
        }
    }

    async fn get_f32(&mut self, param: Param) -> Result<f32, HingeError> {
        Ok(self.get(param).await?.as_f32().unwrap_or(f32::NAN))
    }

    async fn get_u32(&mut self, param: Param) -> Result<u32, HingeError> {
        Ok(self.get(param).await?.as_u32().unwrap_or(0))
    }

    async fn set(&mut self, param: Param, value: Value) -> Result<(), HingeError> {
        self.transact(Request::Set(param, value)).await.map(|_| ())
    }

    async fn command(&mut self, c: ModuleCommand) -> Result<(), HingeError> {
        self.transact(Request::Command(c)).await.map(|_| ())
    }

    // -----------------------------------------------------------------------------------------
    // Reading

    /// The full state word (0x27).
    pub async fn state(&mut self) -> Result<State, HingeError> {
        Ok(State::from_bits(self.get_u32(Param::ActState).await?))
    }

    /// The actual position (0x3C), rad.
    pub async fn position(&mut self) -> Result<f32, HingeError> {
        self.get_f32(Param::ActPos).await
    }

    /// The actual velocity (0x41), rad/s.
    pub async fn velocity(&mut self) -> Result<f32, HingeError> {
        self.get_f32(Param::ActVel).await
    }

    /// One time-stamped angle reading with the short state: one 0x62 round trip where the
    /// firmware has it, else 0x3C then 0x27. Only m5api documents which firmware has 0x62: a
    /// module that leaves the first one unanswered is read with 0x3C and 0x27 from then on,
    /// instead of timing out on every sample (found on the first sample, not at `connect`, so
    /// that a module that has it sees the same traffic either way).
    pub async fn sample(&mut self) -> Result<HingeSample, HingeError> {
        if self.info.pos_state_dio {
            match self.transact(Request::GetPosStateDio).await {
                Ok(ex) => {
                    self.pos_state_dio_answered = true;
                    let at = ex.midpoint();
                    let Reply::PosStateDio(psd) = ex.reply else {
                        return unreachable_reply(ex.reply);
                    };
                    return Ok(HingeSample {
                        at,
                        position: psd.position,
                        state: psd.state,
                    });
                }
                Err(HingeError::NoReply { .. }) if !self.pos_state_dio_answered => {
                    tracing::warn!(
                        module = %self.module(),
                        firmware = format!("{:#06x}", self.info.firmware),
                        "the module does not answer the combined read 0x62 its firmware \
                         should have; reading position and state separately"
                    );
                    self.info.pos_state_dio = false;
                }
                Err(e) => return Err(e),
            }
        }
        let ex = self.transact(Request::Get(Param::ActPos)).await?;
        let at = ex.midpoint();
        let Reply::Param(_, v) = ex.reply else {
            return unreachable_reply(ex.reply);
        };
        let state = self.state().await?;
        Ok(HingeSample {
            at,
            position: v.as_f32().unwrap_or(f32::NAN),
            state: ShortState::from(state),
        })
    }

    /// The error the module's state stands for, read in full when a short state says NOT_OK.
    async fn diagnose(&mut self) -> Result<State, HingeError> {
        let state = self.state().await?;
        if let Some(e) = classify(self.module(), state) {
            return Err(e);
        }
        if !state.contains(State::HOME_OK) {
            return Err(HingeError::NotHomed {
                module: self.module(),
                state,
            });
        }
        Ok(state)
    }

    // -----------------------------------------------------------------------------------------
    // Start-up and recovery

    async fn check_config(&mut self) -> Result<(), HingeError> {
        let config = Config::from_bits(self.get_u32(Param::ActConfig).await?);
        let hazards = config.hazards();
        if hazards != Config::empty() {
            if self.cfg.config_policy == ConfigPolicy::Refuse {
                return Err(HingeError::ConfigHazard {
                    module: self.module(),
                    hazards,
                });
            }
            let wanted = config.repaired();
            match self.set(Param::ActConfig, Value::U32(wanted.bits())).await {
                // A module with DISABLE_ACK may not acknowledge the write that clears it; the
                // read-back below tells.
                Ok(()) | Err(HingeError::NoReply { .. }) => {}
                Err(e) => return Err(e),
            }
            let found = Config::from_bits(self.get_u32(Param::ActConfig).await?);
            if found.hazards() != Config::empty() {
                return Err(HingeError::ConfigRepairFailed {
                    module: self.module(),
                    wanted,
                    found,
                });
            }
            self.info.repaired = hazards;
            self.info.config = found;
        } else {
            self.info.config = config;
        }
        Ok(())
    }

    /// Resets the module, up to `reset_tries` times, until it is out of error; returns the
    /// state. An E-stop or a power fault that survives the resets is fatal.
    pub async fn reset(&mut self) -> Result<State, HingeError> {
        let mut last = None;
        for attempt in 1..=self.cfg.reset_tries.max(1) {
            if attempt > 1 {
                tokio::time::sleep(self.cfg.reset_pause).await;
            }
            match self.command(ModuleCommand::Reset).await {
                Ok(()) => {}
                Err(e @ HingeError::NoReply { .. }) => {
                    last = Some(e);
                    continue;
                }
                Err(e) => return Err(e),
            }
            tokio::time::sleep(self.cfg.after_reset).await;
            let state = self.state().await?;
            match classify(self.module(), state) {
                None => return Ok(state),
                // Only a power cycle or a person fixes these: no point resetting again.
                Some(e @ (HingeError::PowerFault { .. } | HingeError::BeyondHardLimit { .. })) => {
                    return Err(e);
                }
                Some(e) => last = Some(e),
            }
        }
        Err(match last {
            Some(e @ (HingeError::EStop { .. } | HingeError::NoReply { .. })) => e,
            Some(HingeError::FollowingError { state, .. } | HingeError::Fault { state, .. }) => {
                HingeError::ResetFailed {
                    module: self.module(),
                    tries: self.cfg.reset_tries,
                    state,
                }
            }
            Some(e) => e,
            None => HingeError::BadSetting("reset_tries must be at least 1".into()),
        })
    }

    /// Homes the module and waits until HOME_OK, up to `home_timeout`.
    pub async fn home(&mut self) -> Result<(), HingeError> {
        let started = Instant::now();
        self.command(ModuleCommand::Home).await?;
        let mut seen_running = false;
        loop {
            tokio::time::sleep(self.cfg.state_poll).await;
            let state = self.state().await?;
            if let Some(e) = classify(self.module(), state) {
                return Err(e);
            }
            seen_running |= !state.contains(State::HOME_OK) || state.contains(State::MOTION);
            // A module might report the old HOME_OK for a moment after the command; trust it
            // only after homing was seen running, or once that moment has surely passed.
            let trusted = seen_running || started.elapsed() >= Duration::from_millis(500);
            if trusted && state.contains(State::HOME_OK) && !state.contains(State::MOTION) {
                return Ok(());
            }
            if started.elapsed() >= self.cfg.home_timeout {
                return Err(HingeError::HomingTimeout {
                    module: self.module(),
                    timeout: self.cfg.home_timeout,
                    state,
                });
            }
        }
    }

    async fn apply_settings(&mut self) -> Result<(), HingeError> {
        if let Some(l) = self.cfg.limits {
            // Within the module's own limits only: a typo in a config must not let the
            // scanner be driven into the robot.
            let module_min = self.get_f32(Param::DefMinPos).await?;
            let module_max = self.get_f32(Param::DefMaxPos).await?;
            if l.min < module_min || l.max > module_max {
                return Err(HingeError::LimitsBeyondModule {
                    module: self.module(),
                    min: l.min,
                    max: l.max,
                    module_min,
                    module_max,
                });
            }
            self.set(Param::ActMinPos, Value::F32(l.min)).await?;
            self.set(Param::ActMaxPos, Value::F32(l.max)).await?;
        }
        if let Some(v) = self.cfg.max_velocity {
            self.set(Param::ActMaxVel, Value::F32(v)).await?;
        }
        if let Some(a) = self.cfg.max_acceleration {
            self.set(Param::ActMaxAcc, Value::F32(a)).await?;
        }
        self.set(Param::ActRampVel, Value::F32(self.cfg.ramp_velocity))
            .await?;
        self.set(Param::ActRampAcc, Value::F32(self.cfg.ramp_acceleration))
            .await?;
        self.info.limits = Limits {
            min: self.get_f32(Param::ActMinPos).await?,
            max: self.get_f32(Param::ActMaxPos).await?,
        };
        self.info.max_velocity = self.get_f32(Param::ActMaxVel).await?;
        self.info.max_acceleration = self.get_f32(Param::ActMaxAcc).await?;
        Ok(())
    }

    /// Changes the ramp velocity and acceleration of later moves.
    pub async fn set_ramp(&mut self, velocity: f32, acceleration: f32) -> Result<(), HingeError> {
        let mut cfg = self.cfg.clone();
        cfg.ramp_velocity = velocity;
        cfg.ramp_acceleration = acceleration;
        cfg.validate()?;
        self.set(Param::ActRampVel, Value::F32(velocity)).await?;
        self.set(Param::ActRampAcc, Value::F32(acceleration))
            .await?;
        self.cfg = cfg;
        Ok(())
    }

    /// Recovers from a state a reset clears (ERROR, HALTED, BEYOND_SOFT, TOW_ERROR) or from a
    /// lost exchange: reset (which stops any motion), home only if the module lost its home
    /// (as PCCtrl's `Recover()` does: an unasked-for homing run is a large move of the scanner),
    /// and re-apply the settings. An E-stop, a power fault or the hard limit stay fatal.
    pub async fn recover(&mut self) -> Result<(), HingeError> {
        let state = self.state().await?;
        if let Some(e @ (HingeError::PowerFault { .. } | HingeError::BeyondHardLimit { .. })) =
            classify(self.module(), state)
        {
            return Err(e);
        }
        let state = self.reset().await?;
        if !state.contains(State::HOME_OK) {
            self.home().await?;
        }
        self.apply_settings().await
    }

    // -----------------------------------------------------------------------------------------
    // Motion

    /// Commands a ramp (FRAMP_ACK) to `target` and returns the move with the reading the
    /// acknowledgement carried. Poll [`Hinge::sample`] and [`Hinge::progress`] until finished.
    pub async fn start_ramp(&mut self, target: f32) -> Result<(RampMove, HingeSample), HingeError> {
        let l = self.info.limits;
        if !target.is_finite() || !l.contains(target) {
            return Err(HingeError::OutsideLimits {
                target,
                min: l.min,
                max: l.max,
            });
        }
        let sample = self.motion(Motion::FRamp { position: target }).await?;
        let vmax = self.cfg.ramp_velocity.min(self.info.max_velocity);
        let amax = self.cfg.ramp_acceleration.min(self.info.max_acceleration);
        let expected = if sample.state.contains(ShortState::MOTION) {
            // Still moving (the park after a fast sweep, which ends in its run-out): at worst
            // away from the target at the module's top speed, so it brakes first, going on
            // past where it is, then comes back.
            let v = self.info.max_velocity;
            let braking = Duration::try_from_secs_f64(f64::from(v / amax)).unwrap_or(Duration::MAX);
            let past = v * v / (2.0 * amax);
            braking.saturating_add(ramp_time(
                (target - sample.position).abs() + past,
                vmax,
                amax,
            ))
        } else {
            ramp_time(target - sample.position, vmax, amax)
        };
        // Generous: the module's own ramp may differ slightly, and replies take time.
        let allowance = expected.mul_f64(0.5) + Duration::from_millis(500);
        Ok((
            RampMove {
                target,
                from: sample.position,
                started: sample.at,
                expected,
                deadline: sample.at + expected + allowance,
            },
            sample,
        ))
    }

    async fn motion(&mut self, motion: Motion) -> Result<HingeSample, HingeError> {
        let ex = self
            .transact(Request::Move {
                motion,
                extended_ack: true,
            })
            .await?;
        let at = ex.midpoint();
        let Reply::MotionAckExtended(_, psd) = ex.reply else {
            return unreachable_reply(ex.reply);
        };
        let sample = HingeSample {
            at,
            position: psd.position,
            state: psd.state,
        };
        if sample.state.contains(ShortState::NOT_OK) {
            // It acknowledged but will not move: say why.
            self.diagnose().await?;
        }
        Ok(sample)
    }

    /// Where the move stands given a fresh sample, by the robust rule: finished when at rest
    /// (`!MOTION && RAMP_END`), not in error or halted, and within tolerance of the target.
    pub async fn progress(
        &mut self,
        mv: &RampMove,
        sample: &HingeSample,
    ) -> Result<Progress, HingeError> {
        match powercube::move_status_short(
            sample.state,
            sample.position,
            mv.target,
            self.cfg.tolerance,
        ) {
            MoveStatus::Finished => return Ok(Progress::Finished),
            MoveStatus::NotOk | MoveStatus::Faulted => {
                self.diagnose().await?;
            }
            MoveStatus::StoppedOffTarget { .. } if sample.at >= mv.started + START_GRACE => {
                return Err(HingeError::OffTarget {
                    module: self.module(),
                    target: mv.target,
                    position: sample.position,
                    tolerance: self.cfg.tolerance,
                });
            }
            MoveStatus::StoppedOffTarget { .. } | MoveStatus::Moving => {}
        }
        if sample.at > mv.deadline {
            return Err(HingeError::MoveTimeout {
                module: self.module(),
                target: mv.target,
                position: sample.position,
                timeout: mv.deadline.saturating_duration_since(mv.started),
            });
        }
        Ok(Progress::Moving)
    }

    /// Ramps to `target`, polling at `poll_period`, and appends every reading (the
    /// acknowledgement's first) to `samples`; returns the final one.
    pub async fn move_to_sampled(
        &mut self,
        target: f32,
        samples: &mut Vec<HingeSample>,
    ) -> Result<HingeSample, HingeError> {
        let (mv, first) = self.start_ramp(target).await?;
        samples.push(first);
        let mut tick = tokio::time::interval(self.cfg.poll_period);
        tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
        tick.tick().await;
        loop {
            tick.tick().await;
            let s = self.sample().await?;
            samples.push(s);
            if self.progress(&mv, &s).await? == Progress::Finished {
                return Ok(s);
            }
        }
    }

    /// Ramps to `target` and waits until finished.
    pub async fn move_to(&mut self, target: f32) -> Result<HingeSample, HingeError> {
        let mut samples = Vec::new();
        self.move_to_sampled(target, &mut samples).await
    }

    /// Starts a constant-velocity move (FVEL_ACK); the module keeps going until
    /// [`Hinge::stop`] or a soft limit (BEYOND_SOFT), so the caller polls and stops in time.
    pub async fn start_velocity(&mut self, velocity: f32) -> Result<HingeSample, HingeError> {
        let max = self.info.max_velocity;
        if !velocity.is_finite() || velocity.abs() > max {
            return Err(HingeError::TooFast { velocity, max });
        }
        self.motion(Motion::FVel { velocity }).await
    }

    /// Brings a velocity move to rest (FVEL 0) and waits until the module stands still.
    pub async fn stop(&mut self) -> Result<HingeSample, HingeError> {
        let first = self.motion(Motion::FVel { velocity: 0.0 }).await?;
        let amax = self.cfg.ramp_acceleration.min(self.info.max_acceleration);
        let braking = Duration::try_from_secs_f64(f64::from(self.info.max_velocity / amax))
            .unwrap_or(Duration::from_secs(10));
        let deadline = first.at + braking + Duration::from_millis(500);
        let mut s = first;
        loop {
            if !s.state.contains(ShortState::MOTION) {
                return Ok(s);
            }
            if s.at > deadline {
                return Err(HingeError::MoveTimeout {
                    module: self.module(),
                    target: s.position,
                    position: s.position,
                    timeout: deadline.saturating_duration_since(first.at),
                });
            }
            tokio::time::sleep(self.cfg.poll_period).await;
            s = self.sample().await?;
            if s.state.contains(ShortState::NOT_OK) {
                self.diagnose().await?;
            }
        }
    }

    /// Halts the module at once; it needs [`Hinge::recover`] (reset) afterwards.
    pub async fn halt(&mut self) -> Result<(), HingeError> {
        self.command(ModuleCommand::Halt).await
    }
}

fn describe(request: &Request) -> String {
    match request {
        Request::Command(c) => format!("{c:?}"),
        Request::Get(p) => format!("GET {p:?} (0x{:02X})", p.id()),
        Request::GetPosStateDio => "GET position+state (0x62)".to_string(),
        Request::Set(p, _) => format!("SET {p:?} (0x{:02X})", p.id()),
        Request::Move { motion, .. } => format!("{:?} move", motion.mode()),
    }
}

/// `Reply::answers` guarantees the reply's shape; this is the branch that cannot be taken,
/// kept as an error rather than a panic.
fn unreachable_reply<T>(reply: Reply) -> Result<T, HingeError> {
    Err(HingeError::UnexpectedReply(format!("{reply:?}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_time_by_hand() {
        assert_eq!(ramp_time(1.0, 0.5, 1.0), Duration::from_millis(2500));
        assert_eq!(ramp_time(-0.25, 1.0, 1.0), Duration::from_secs(1));
    }

    #[test]
    fn interpolation() {
        let t0 = Instant::now();
        let s = |ms: u64, p: f32| HingeSample {
            at: t0 + Duration::from_millis(ms),
            position: p,
            state: ShortState::empty(),
        };
        let samples = [s(0, 0.0), s(10, 0.1), s(20, 0.3), s(400, 0.4)];
        let gap = Duration::from_millis(200);
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        assert_eq!(interpolate(&samples, at(10), gap), Some(f64::from(0.1f32)));
        let mid = interpolate(&samples, at(15), gap).unwrap();
        assert!((mid - 0.2).abs() < 1e-6, "{mid}");
        assert_eq!(interpolate(&samples, at(100), gap), None);
        assert_eq!(interpolate(&samples, at(500), gap), None);
        assert_eq!(interpolate(&[], at(5), gap), None);
        let p = s(5, 1.0).pitch_sample(t0);
        assert_eq!(p.monotonic_ns, 5_000_000);
    }
}
