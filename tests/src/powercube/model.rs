//! The module itself: parameters, latched state bits, the motion in progress, and the answer to
//! every request, as functions of tokio time. No I/O here; [`super::run_module`] puts it on a bus.

use std::collections::VecDeque;

use tiltscan_protocol::powercube::{
    Broadcast, Config, HostMessage, ModuleCommand, ModuleId, Motion, MotionMode, Param,
    PosStateDio, Reply, Request, ShortState, State, Value, has_pos_state_dio,
};
use tokio::time::{Duration, Instant};

use super::profile::{self, PhaseKind, Profile};

/// How long a module with WATCHDOG_ENABLE runs without a refresh broadcast before it stops
/// (KTH's driver refreshes every 40 ms).
pub const WATCHDOG_TIMEOUT: Duration = Duration::from_millis(100);
/// Past motion segments kept so the scanner simulator can ask for the pitch of a past moment.
const HISTORY: usize = 256;

/// The module's power-on settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ModuleParams {
    /// Bus address.
    pub id: ModuleId,
    /// Firmware version (parameter 0x1D); decides whether the combined read 0x62 is answered.
    pub firmware: u16,
    /// Serial number (0x1A).
    pub serial: u32,
    /// Soft limits (0x45/0x46), rad.
    pub min_pos: f32,
    /// Upper soft limit, rad.
    pub max_pos: f32,
    /// Maximum velocity (0x48), rad/s.
    pub max_vel: f32,
    /// Maximum acceleration (0x4A), rad/s².
    pub max_acc: f32,
    /// Ramp velocity (0x4F) until the host sets one, rad/s.
    pub ramp_vel: f32,
    /// Ramp acceleration (0x50) until the host sets one, rad/s².
    pub ramp_acc: f32,
    /// Homing velocity (0x0F), rad/s.
    pub home_vel: f32,
    /// The shortest a homing run takes (searching the index pulse), even when already at zero.
    pub home_min_time: Duration,
    /// Where the hinge rests at power-up, rad.
    pub power_on_position: f64,
    /// Config word at power-up (0x39).
    pub config: Config,
    /// Maximum following error (0x40), rad.
    pub max_following_error: f32,
    /// Time from a request's arrival to the module's reply.
    pub reply_latency: Duration,
    /// Whether the combined read 0x62 is answered: `None` as the firmware version says (the
    /// rule comes from m5api alone), `Some(false)` for a module whose firmware should answer it
    /// but does not.
    pub answers_pos_state_dio: Option<bool>,
    /// Where a ramp move comes to rest relative to its target, rad: 0 for a module that
    /// reaches its targets. A loaded axis whose position loop leaves a steady-state error
    /// stops this far off, and still reports RAMP_END.
    pub settle_offset: f32,
}

impl Default for ModuleParams {
    /// Module 11 (the tilt module of Player's PowerCube wrist), firmware with the 0x62 read.
    fn default() -> Self {
        Self {
            id: ModuleId::new(11).unwrap_or_else(|_| unreachable!("11 is a valid module id")),
            firmware: 0x3520,
            serial: 0x0001_2345,
            min_pos: -1.6,
            max_pos: 1.6,
            max_vel: 1.0,
            max_acc: 2.0,
            ramp_vel: 0.5,
            ramp_acc: 1.0,
            home_vel: 0.4,
            home_min_time: Duration::from_millis(800),
            power_on_position: 0.05,
            config: Config::empty(),
            max_following_error: 0.05,
            reply_latency: Duration::from_micros(400),
            answers_pos_state_dio: None,
            settle_offset: 0.0,
        }
    }
}

/// A state fault injected into the module.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Injection {
    /// ERROR mid-move: the module stops and refuses motion until Reset.
    Error,
    /// E-stop: the motor voltage drops (ERROR, POWERFAULT, POW_VOLT_ERR); Reset clears it only
    /// once the voltage is back, after `release` (never, if `None`).
    EStop {
        /// How long until the voltage returns.
        release: Option<Duration>,
    },
    /// Following error (ERROR, TOW_ERROR): the module stops; Reset clears it.
    FollowingError,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SegmentKind {
    Idle,
    Ramp,
    Velocity,
    Homing,
}

#[derive(Debug, Clone)]
struct Segment {
    start: Instant,
    profile: Profile,
    kind: SegmentKind,
}

impl Segment {
    fn secs(&self, t: Instant) -> f64 {
        t.saturating_duration_since(self.start).as_secs_f64()
    }
}

/// A simulated PowerCube rotary module.
#[derive(Debug)]
pub struct Module {
    params: ModuleParams,
    min_pos: f32,
    max_pos: f32,
    max_vel: f32,
    max_acc: f32,
    ramp_vel: f32,
    ramp_acc: f32,
    max_delta: f32,
    config: Config,
    /// The latched bits; MOTION, RAMP_* are derived from the segment.
    flags: State,
    segment: Segment,
    history: VecDeque<Segment>,
    now: Instant,
    scheduled: Vec<(Instant, Injection)>,
    /// While the motor voltage is off: when it returns (`None`: not by itself).
    voltage_off: Option<Option<Instant>>,
    watchdog_deadline: Option<Instant>,
    /// A motion held back under SYNC_MOTION until the START_MOVE broadcast.
    queued_motion: Option<Motion>,
    home_done: Option<Instant>,
}

impl Module {
    /// A module just powered up at `start`: at rest, not homed.
    pub fn new(params: ModuleParams, start: Instant) -> Self {
        let watchdog_deadline = params
            .config
            .contains(Config::WATCHDOG_ENABLE)
            .then(|| start + WATCHDOG_TIMEOUT);
        Self {
            min_pos: params.min_pos,
            max_pos: params.max_pos,
            max_vel: params.max_vel,
            max_acc: params.max_acc,
            ramp_vel: params.ramp_vel,
            ramp_acc: params.ramp_acc,
            max_delta: params.max_following_error,
            config: params.config,
            flags: State::empty(),
            segment: Segment {
                start,
                profile: Profile::rest(params.power_on_position),
                kind: SegmentKind::Idle,
            },
            history: VecDeque::new(),
            now: start,
            scheduled: Vec::new(),
            voltage_off: None,
            watchdog_deadline,
            queued_motion: None,
            home_done: None,
            params,
        }
    }

    /// The module's bus address.
    pub fn id(&self) -> ModuleId {
        self.params.id
    }

    /// The time to answer a request.
    pub fn reply_latency(&self) -> Duration {
        self.params.reply_latency
    }

    /// Schedules a state fault at `at`.
    pub fn schedule(&mut self, at: Instant, injection: Injection) {
        self.scheduled.push((at, injection));
        self.scheduled.sort_by_key(|(t, _)| *t);
    }

    /// Injects a state fault now.
    pub fn inject(&mut self, now: Instant, injection: Injection) {
        self.advance(now);
        self.apply(now, injection);
    }

    /// Restores the motor voltage after an E-stop (the button released); a Reset then clears it.
    pub fn restore_voltage(&mut self, now: Instant) {
        self.advance(now);
        self.voltage_off = None;
    }

    /// Processes every timed event up to `t`: scheduled faults, the end of homing, a soft-limit
    /// crossing, a watchdog expiry. Earlier times are ignored (time only moves forward).
    pub fn advance(&mut self, t: Instant) {
        while let Some((at, event)) = self.next_event().filter(|(at, _)| *at <= t) {
            self.now = self.now.max(at);
            match event {
                Event::Scheduled => {
                    let (_, injection) = self.scheduled.remove(0);
                    self.apply(at, injection);
                }
                Event::HomeDone => {
                    self.home_done = None;
                    self.flags |= State::HOME_OK;
                    self.stop(at);
                }
                Event::SoftLimit => {
                    self.flags |= State::ERROR | State::BEYOND_SOFT;
                    self.stop(at);
                }
                Event::Watchdog => {
                    self.watchdog_deadline = None;
                    self.flags |= State::ERROR | State::HALTED;
                    self.stop(at);
                }
                Event::VoltageBack => {
                    self.voltage_off = None;
                }
            }
        }
        self.now = self.now.max(t);
    }

    fn next_event(&self) -> Option<(Instant, Event)> {
        let seg = &self.segment;
        let limit = if seg.kind == SegmentKind::Homing {
            None
        } else {
            seg.profile
                .first_exit(f64::from(self.min_pos), f64::from(self.max_pos))
                .map(|s| seg.start + Duration::from_secs_f64(s))
        };
        [
            self.scheduled.first().map(|(t, _)| (*t, Event::Scheduled)),
            self.home_done.map(|t| (t, Event::HomeDone)),
            limit.map(|t| (t, Event::SoftLimit)),
            self.watchdog_deadline.map(|t| (t, Event::Watchdog)),
            self.voltage_off.flatten().map(|t| (t, Event::VoltageBack)),
        ]
        .into_iter()
        .flatten()
        .min_by_key(|(t, _)| *t)
    }

    fn apply(&mut self, at: Instant, injection: Injection) {
        match injection {
            Injection::Error => self.flags |= State::ERROR,
            Injection::FollowingError => self.flags |= State::ERROR | State::TOW_ERROR,
            Injection::EStop { release } => {
                self.flags |= State::ERROR | State::POWERFAULT | State::POW_VOLT_ERR;
                self.voltage_off = Some(release.map(|d| at + d));
            }
        }
        self.home_done = None;
        self.queued_motion = None;
        self.stop(at);
    }

    /// Starts a new motion segment at `at` from the current position and velocity.
    fn begin(&mut self, at: Instant, profile: Profile, kind: SegmentKind) {
        let old = std::mem::replace(
            &mut self.segment,
            Segment {
                start: at,
                profile,
                kind,
            },
        );
        self.history.push_back(old);
        if self.history.len() > HISTORY {
            self.history.pop_front();
        }
    }

    fn stop(&mut self, at: Instant) {
        let p = self.sample(at).position;
        self.begin(at, Profile::rest(p), SegmentKind::Idle);
    }

    fn sample(&self, t: Instant) -> profile::Sample {
        let seg = self
            .history
            .iter()
            .chain(std::iter::once(&self.segment))
            .filter(|s| s.start <= t)
            // Several segments can start at one instant (a stop, then a move): the last wins.
            .max_by_key(|s| s.start)
            .unwrap_or(&self.segment);
        seg.profile.at(seg.secs(t))
    }

    /// The actual position at `t` (rad): exact for any moment since power-up that is still in
    /// the history of the last few hundred motions.
    pub fn position_at(&mut self, t: Instant) -> f64 {
        self.advance(t);
        self.sample(t).position
    }

    /// The position at `t` by the motion known now, without processing events up to `t`: for
    /// a moment later than the last one processed, this is the current motion extrapolated.
    pub fn planned_position(&self, t: Instant) -> f64 {
        self.sample(t).position
    }

    /// The actual velocity at `t` (rad/s).
    pub fn velocity_at(&mut self, t: Instant) -> f64 {
        self.advance(t);
        self.sample(t).velocity
    }

    /// The full state word at `t` (not earlier than the last event processed).
    pub fn state_at(&mut self, t: Instant) -> State {
        self.advance(t);
        let s = self.segment.profile.at(self.segment.secs(t));
        let mut state = self.flags;
        let moving = s.phase.is_some() || s.velocity != 0.0;
        state.set(State::MOTION, moving);
        state.set(State::RAMP_END, !moving);
        if self.segment.kind == SegmentKind::Ramp {
            state.set(State::RAMP_ACC, s.phase == Some(PhaseKind::Accelerate));
            state.set(State::RAMP_STEADY, s.phase == Some(PhaseKind::Steady));
            state.set(State::RAMP_DEC, s.phase == Some(PhaseKind::Decelerate));
        }
        if self.segment.kind == SegmentKind::Homing {
            state.set(State::HOME_OK, false);
        }
        state
    }

    fn pos_state_dio(&mut self, t: Instant) -> PosStateDio {
        let state = self.state_at(t);
        PosStateDio {
            position: self.position_at(t) as f32,
            state: ShortState::from(state),
            dio: Default::default(),
        }
    }

    /// The ramp velocity and acceleration (0x4F/0x50) that FRAMP moves use now.
    pub fn ramp(&self) -> (f32, f32) {
        (self.ramp_vel, self.ramp_acc)
    }

    /// The soft limits (0x45/0x46) in force, rad.
    pub fn limits(&self) -> (f32, f32) {
        (self.min_pos, self.max_pos)
    }

    /// The config word now.
    pub fn config(&self) -> Config {
        self.config
    }

    /// Answers one frame from the host at `now`; `None` when the module stays silent (not for
    /// it, a broadcast, DISABLE_ACK, or something this firmware does not answer).
    pub fn handle(&mut self, now: Instant, message: &HostMessage) -> Option<Reply> {
        self.advance(now);
        let request = match *message {
            HostMessage::Broadcast(b) => {
                self.broadcast(now, b);
                return None;
            }
            HostMessage::ToModule { module, request } if module == self.params.id => request,
            HostMessage::ToModule { .. } => return None,
        };
        let reply = match request {
            Request::Get(param) => return self.get(now, param).map(|v| Reply::Param(param, v)),
            Request::GetPosStateDio => {
                return self
                    .params
                    .answers_pos_state_dio
                    .unwrap_or_else(|| has_pos_state_dio(self.params.firmware))
                    .then(|| Reply::PosStateDio(self.pos_state_dio(now)));
            }
            Request::Set(param, value) => {
                self.set(now, param, value).then_some(Reply::SetAck(param))
            }
            Request::Command(c) => self.command(now, c).then_some(Reply::Command(c)),
            Request::Move {
                motion,
                extended_ack,
            } => {
                if !self.motion(now, motion) {
                    return None;
                }
                Some(if extended_ack {
                    Reply::MotionAckExtended(motion.mode(), self.pos_state_dio(now))
                } else {
                    Reply::MotionAck(motion.mode())
                })
            }
        };
        // DISABLE_ACK silences acknowledgements; reads still carry their data (that is how a
        // driver can see the flag and clear it).
        if self.config.contains(Config::DISABLE_ACK) {
            None
        } else {
            reply
        }
    }

    fn broadcast(&mut self, now: Instant, b: Broadcast) {
        match b {
            Broadcast::Reset => {
                self.command(now, ModuleCommand::Reset);
            }
            Broadcast::Home => {
                self.command(now, ModuleCommand::Home);
            }
            Broadcast::Halt => {
                self.command(now, ModuleCommand::Halt);
            }
            Broadcast::WatchdogRefresh => {
                if self.config.contains(Config::WATCHDOG_ENABLE) && self.watchdog_deadline.is_some()
                {
                    self.watchdog_deadline = Some(now + WATCHDOG_TIMEOUT);
                }
            }
            Broadcast::StartMove => {
                if let Some(m) = self.queued_motion.take() {
                    self.execute(now, m);
                }
            }
            Broadcast::SetBaudrate(_) | Broadcast::SavePos => {}
        }
    }

    fn get(&mut self, now: Instant, param: Param) -> Option<Value> {
        let f = |v: f32| Some(Value::F32(v));
        match param {
            Param::DefVersion => Some(Value::U16(self.params.firmware)),
            Param::DefSerialNo => Some(Value::U32(self.params.serial)),
            Param::DefConfig => Some(Value::U32(self.params.config.bits())),
            Param::DefAddress => Some(Value::U8(self.params.id.get())),
            Param::DefMinPos => f(self.params.min_pos),
            Param::DefMaxPos => f(self.params.max_pos),
            Param::DefMaxVel => f(self.params.max_vel),
            Param::DefMaxAcc => f(self.params.max_acc),
            Param::DefHomeVel => f(self.params.home_vel),
            Param::DefMaxDeltaPos => f(self.params.max_following_error),
            Param::ActState => Some(Value::U32(self.state_at(now).bits())),
            Param::ActConfig => Some(Value::U32(self.config.bits())),
            Param::ActPos | Param::ActIPolPos => f(self.position_at(now) as f32),
            Param::ActVel | Param::ActIPolVel => f(self.velocity_at(now) as f32),
            Param::ActDeltaPos => f(0.0),
            Param::ActMaxDeltaPos => f(self.max_delta),
            Param::ActMinPos => f(self.min_pos),
            Param::ActMaxPos => f(self.max_pos),
            Param::ActMaxVel => f(self.max_vel),
            Param::ActMaxAcc => f(self.max_acc),
            Param::ActMotorSupply => f(if self.voltage_off.is_some() {
                0.0
            } else {
                24.0
            }),
            Param::ActLogicSupply => f(24.0),
            Param::ActDioData => Some(Value::U32(0)),
            Param::ActMoveMode => Some(Value::U8(match self.segment.kind {
                SegmentKind::Velocity => MotionMode::FVel.id(),
                _ => MotionMode::FRamp.id(),
            })),
            // Everything else (servo gains, tick-based values, currents ...) this simulation does
            // not model; it stays silent rather than invent a value.
            _ => None,
        }
    }

    fn set(&mut self, now: Instant, param: Param, value: Value) -> bool {
        let Some(v) = value.as_f32() else {
            if let (Param::ActConfig, Some(bits)) = (param, value.as_u32()) {
                let config = Config::from_bits(bits);
                let was = self.config.contains(Config::WATCHDOG_ENABLE);
                self.config = config;
                let is = config.contains(Config::WATCHDOG_ENABLE);
                if is && !was {
                    self.watchdog_deadline = Some(now + WATCHDOG_TIMEOUT);
                } else if !is {
                    self.watchdog_deadline = None;
                }
                if !config.contains(Config::SYNC_MOTION) {
                    self.queued_motion = None;
                }
                return true;
            }
            return false;
        };
        if !v.is_finite() {
            return false;
        }
        match param {
            Param::ActMinPos => self.min_pos = v,
            Param::ActMaxPos => self.max_pos = v,
            Param::ActMaxVel => self.max_vel = v.abs(),
            Param::ActMaxAcc => self.max_acc = v.abs(),
            Param::ActRampVel => self.ramp_vel = v.abs(),
            Param::ActRampAcc => self.ramp_acc = v.abs(),
            Param::ActMaxDeltaPos => self.max_delta = v.abs(),
            _ => return false,
        }
        true
    }

    fn command(&mut self, now: Instant, c: ModuleCommand) -> bool {
        match c {
            ModuleCommand::Reset => {
                self.stop(now);
                self.home_done = None;
                self.queued_motion = None;
                let mut clear = State::ERROR
                    | State::HALTED
                    | State::TOW_ERROR
                    | State::BEYOND_SOFT
                    | State::COMM_ERROR;
                if self.voltage_off.is_none() {
                    clear |= State::POW_VOLT_ERR | State::POWERFAULT;
                }
                // With the motor supply still off, the voltage error (and so ERROR) stays.
                self.flags = self.flags.without(clear);
                if self.voltage_off.is_some() {
                    self.flags |= State::ERROR;
                }
                if self.config.contains(Config::WATCHDOG_ENABLE) {
                    self.watchdog_deadline = Some(now + WATCHDOG_TIMEOUT);
                }
                true
            }
            ModuleCommand::Home => {
                if !self.flags.intersects(State::ERROR | State::HALTED) {
                    let s = self.sample(now);
                    let vel = f64::from(self.params.home_vel.abs());
                    let acc = f64::from(self.max_acc);
                    let run = profile::ramp(s.position, s.velocity, 0.0, vel, acc);
                    let took =
                        Duration::from_secs_f64(run.duration()).max(self.params.home_min_time);
                    self.flags.set(State::HOME_OK, false);
                    self.begin(now, run, SegmentKind::Homing);
                    self.home_done = Some(now + took);
                }
                true
            }
            ModuleCommand::Halt => {
                self.stop(now);
                self.home_done = None;
                self.flags |= State::HALTED;
                true
            }
            ModuleCommand::ToggleHome | ModuleCommand::RecalcPid | ModuleCommand::SaveParams => {
                false
            }
        }
    }

    /// Takes a motion command; `false` for modes this simulation does not run (no reply).
    fn motion(&mut self, now: Instant, motion: Motion) -> bool {
        if !matches!(motion, Motion::FRamp { .. } | Motion::FVel { .. }) {
            return false;
        }
        // A module in error, halted, homing or never homed acknowledges but does not move.
        let ready = self.flags.contains(State::HOME_OK)
            && !self.flags.intersects(State::ERROR | State::HALTED)
            && self.home_done.is_none();
        if !ready {
            return true;
        }
        if self.config.contains(Config::SYNC_MOTION) {
            self.queued_motion = Some(motion);
        } else {
            self.execute(now, motion);
        }
        true
    }

    fn execute(&mut self, now: Instant, motion: Motion) {
        let s = self.sample(now);
        let vmax = f64::from(self.ramp_vel.min(self.max_vel));
        let amax = f64::from(self.ramp_acc.min(self.max_acc));
        match motion {
            Motion::FRamp { position } => {
                let to = f64::from(position) + f64::from(self.params.settle_offset);
                let p = profile::ramp(s.position, s.velocity, to, vmax, amax);
                self.begin(now, p, SegmentKind::Ramp);
            }
            Motion::FVel { velocity } => {
                let cap = f64::from(self.max_vel);
                let v = f64::from(velocity).clamp(-cap, cap);
                let p = profile::velocity(s.position, s.velocity, v, amax);
                self.begin(now, p, SegmentKind::Velocity);
            }
            _ => {}
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Event {
    Scheduled,
    HomeDone,
    SoftLimit,
    Watchdog,
    VoltageBack,
}

#[cfg(test)]
mod tests {
    use super::*;
    use tiltscan_protocol::powercube::Motion;

    fn to(module: &Module, request: Request) -> HostMessage {
        HostMessage::ToModule {
            module: module.id(),
            request,
        }
    }

    fn homed(start: Instant) -> (Module, Instant) {
        let mut m = Module::new(ModuleParams::default(), start);
        let msg = to(&m, Request::Command(ModuleCommand::Home));
        assert_eq!(
            m.handle(start, &msg),
            Some(Reply::Command(ModuleCommand::Home))
        );
        assert!(!m.state_at(start).contains(State::HOME_OK));
        assert!(m.state_at(start).contains(State::MOTION));
        // From 0.05 rad at 0.4 rad/s and 2 rad/s²: a triangle of 2·sqrt(0.025) ≈ 0.316 s, but
        // homing takes at least 0.8 s.
        let done = start + Duration::from_millis(800);
        assert!(
            !m.state_at(done - Duration::from_millis(1))
                .contains(State::HOME_OK)
        );
        let s = m.state_at(done);
        assert!(s.contains(State::HOME_OK | State::RAMP_END), "{s:?}");
        assert_eq!(m.position_at(done), 0.0);
        (m, done)
    }

    #[test]
    fn powers_up_not_homed_and_refuses_motion() {
        let t0 = Instant::now();
        let mut m = Module::new(ModuleParams::default(), t0);
        let s = m.state_at(t0);
        assert!(!s.contains(State::HOME_OK));
        assert!(ShortState::from(s).contains(ShortState::NOT_OK));
        let mv = to(
            &m,
            Request::Move {
                motion: Motion::FRamp { position: 0.5 },
                extended_ack: true,
            },
        );
        let Some(Reply::MotionAckExtended(_, psd)) = m.handle(t0, &mv) else {
            panic!("no extended ack")
        };
        assert!(psd.state.contains(ShortState::NOT_OK));
        assert_eq!(m.position_at(t0 + Duration::from_secs(5)), 0.05);
    }

    #[test]
    fn ramp_move_follows_the_trapezoid() {
        let t0 = Instant::now();
        let (mut m, t) = homed(t0);
        // Defaults: ramp 0.5 rad/s, 1 rad/s² → 1 rad takes 2.5 s (see profile tests).
        let mv = to(
            &m,
            Request::Move {
                motion: Motion::FRamp { position: 1.0 },
                extended_ack: false,
            },
        );
        assert_eq!(m.handle(t, &mv), Some(Reply::MotionAck(MotionMode::FRamp)));
        let at = |s: f64| t + Duration::from_secs_f64(s);
        assert!(
            m.state_at(at(0.2))
                .contains(State::MOTION | State::RAMP_ACC)
        );
        assert!(m.state_at(at(1.0)).contains(State::RAMP_STEADY));
        assert!((m.position_at(at(1.0)) - 0.375).abs() < 1e-9);
        assert!(m.state_at(at(2.4)).contains(State::RAMP_DEC));
        let end = m.state_at(at(2.5));
        assert!(
            end.contains(State::RAMP_END) && !end.contains(State::MOTION),
            "{end:?}"
        );
        assert_eq!(m.position_at(at(3.0)), 1.0);
    }

    #[test]
    fn velocity_mode_runs_into_the_soft_limit() {
        let t0 = Instant::now();
        let (mut m, t) = homed(t0);
        let mv = to(
            &m,
            Request::Move {
                motion: Motion::FVel { velocity: 0.4 },
                extended_ack: true,
            },
        );
        assert!(matches!(
            m.handle(t, &mv),
            Some(Reply::MotionAckExtended(MotionMode::FVel, _))
        ));
        // 0.4 s to reach 0.4 rad/s (0.08 rad), then (1.6 − 0.08)/0.4 = 3.8 s to the limit.
        let hit = t + Duration::from_secs_f64(4.2);
        assert!(
            m.state_at(hit - Duration::from_millis(1))
                .contains(State::MOTION)
        );
        let s = m.state_at(hit + Duration::from_millis(1));
        assert!(s.contains(State::ERROR | State::BEYOND_SOFT), "{s:?}");
        assert!((m.position_at(hit + Duration::from_secs(1)) - 1.6).abs() < 1e-6);
        let reset = to(&m, Request::Command(ModuleCommand::Reset));
        m.handle(hit + Duration::from_secs(1), &reset);
        assert!(
            !m.state_at(hit + Duration::from_secs(1))
                .intersects(State::ERROR | State::BEYOND_SOFT)
        );
    }

    #[test]
    fn estop_needs_the_voltage_back_before_reset() {
        let t0 = Instant::now();
        let (mut m, t) = homed(t0);
        m.inject(
            t,
            Injection::EStop {
                release: Some(Duration::from_secs(2)),
            },
        );
        let reset = to(&m, Request::Command(ModuleCommand::Reset));
        m.handle(t + Duration::from_secs(1), &reset);
        let s = m.state_at(t + Duration::from_secs(1));
        assert!(s.contains(State::ERROR | State::POW_VOLT_ERR), "{s:?}");
        m.handle(t + Duration::from_secs(3), &reset);
        let s = m.state_at(t + Duration::from_secs(3));
        assert!(
            !s.intersects(State::ERROR | State::POW_VOLT_ERR | State::POWERFAULT),
            "{s:?}"
        );
    }

    #[test]
    fn sync_motion_waits_for_start_move_and_disable_ack_silences() {
        let t0 = Instant::now();
        let (mut m, t) = homed(t0);
        let set = to(
            &m,
            Request::Set(Param::ActConfig, Value::U32(Config::SYNC_MOTION.bits())),
        );
        assert_eq!(m.handle(t, &set), Some(Reply::SetAck(Param::ActConfig)));
        let mv = to(
            &m,
            Request::Move {
                motion: Motion::FRamp { position: 0.2 },
                extended_ack: false,
            },
        );
        m.handle(t, &mv);
        assert_eq!(m.position_at(t + Duration::from_secs(3)), 0.0);
        let later = t + Duration::from_secs(3);
        m.handle(later, &HostMessage::Broadcast(Broadcast::StartMove));
        assert_eq!(
            m.position_at(later + Duration::from_secs(3)),
            f64::from(0.2f32)
        );

        let set = to(
            &m,
            Request::Set(Param::ActConfig, Value::U32(Config::DISABLE_ACK.bits())),
        );
        assert_eq!(m.handle(later, &set), None);
        let get = to(&m, Request::Get(Param::ActConfig));
        assert_eq!(
            m.handle(later, &get),
            Some(Reply::Param(
                Param::ActConfig,
                Value::U32(Config::DISABLE_ACK.bits())
            ))
        );
    }

    #[test]
    fn watchdog_stops_the_module_without_refresh() {
        let t0 = Instant::now();
        let params = ModuleParams {
            config: Config::WATCHDOG_ENABLE,
            ..Default::default()
        };
        let mut m = Module::new(params, t0);
        m.handle(
            t0 + Duration::from_millis(90),
            &HostMessage::Broadcast(Broadcast::WatchdogRefresh),
        );
        assert!(
            !m.state_at(t0 + Duration::from_millis(150))
                .contains(State::ERROR)
        );
        assert!(
            m.state_at(t0 + Duration::from_millis(191))
                .contains(State::ERROR | State::HALTED)
        );
    }

    #[test]
    fn old_firmware_does_not_answer_the_combined_read() {
        let t0 = Instant::now();
        let mut m = Module::new(
            ModuleParams {
                firmware: 0x3510,
                ..Default::default()
            },
            t0,
        );
        assert_eq!(m.handle(t0, &to(&m, Request::GetPosStateDio)), None);
        let mut m = Module::new(ModuleParams::default(), t0);
        assert!(matches!(
            m.handle(t0, &to(&m, Request::GetPosStateDio)),
            Some(Reply::PosStateDio(_))
        ));
    }

    #[test]
    fn past_positions_come_from_the_history() {
        let t0 = Instant::now();
        let (mut m, t) = homed(t0);
        let mv = to(
            &m,
            Request::Move {
                motion: Motion::FRamp { position: 1.0 },
                extended_ack: false,
            },
        );
        m.handle(t, &mv);
        let later = t + Duration::from_secs(10);
        assert_eq!(m.position_at(later), 1.0);
        // Mid-homing and mid-ramp, asked after the fact.
        assert!((m.position_at(t + Duration::from_secs(1)) - 0.375).abs() < 1e-9);
        assert_eq!(m.position_at(t0), 0.05);
    }
}
