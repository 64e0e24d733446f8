//! A simulated Amtec/Schunk PowerCube rotary module, the tilt hinge of the robot.
//!
//! The module ([`model::Module`]) answers the PowerCube CAN protocol as the reference describes
//! it (`shared/reference/powercube-can-protocol.md`): trapezoidal FRAMP moves and FVEL velocity
//! moves computed in closed form from the moment they were commanded, soft limits
//! (BEYOND_SOFT), reset/home/halt, the full state word and the short state byte (bit 0 = not OK:
//! error, halted or *not homed*), the config hazards DISABLE_ACK, SYNC_MOTION and
//! WATCHDOG_ENABLE, and injected faults ([`faults`]).
//!
//! [`SimModule`] shares one module between the bus task ([`SimModule::spawn`], over any
//! [`CanBus`]) and the scanner simulator, which asks it for the pitch of each mirror turn
//! through [`PitchSource`].
//!
//! Simplifications, each chosen so a lenient driver still fails: motion commands while not
//! homed, in error, halted or homing are acknowledged but ignored; parameters the model does not
//! simulate (servo gains, tick-based values) get no reply; homing runs to position 0 at the
//! homing velocity and takes at least `home_min_time`.

pub mod faults;
pub mod model;
pub mod profile;

use std::sync::{Arc, Mutex, MutexGuard};

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use tiltscan_daemon::transport::{CanBus, CanBusError};
use tiltscan_protocol::can::CanFrame;
use tiltscan_protocol::powercube::{self, HostMessage, ModuleId, State};
use tokio::task::JoinHandle;
use tokio::time::Instant;

pub use faults::{CommFault, Direction, HingeFaults, StateTrigger, Window};
pub use model::{Injection, Module, ModuleParams};

use crate::pitch::PitchSource;

/// Counters of what the module saw, for tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Traffic {
    /// Requests addressed to this module that reached it.
    pub requests: u64,
    /// Replies sent.
    pub replies: u64,
    /// Frames lost by the `lost` fault, either way.
    pub lost: u64,
    /// Requests left unanswered by the `no-reply` fault.
    pub unanswered: u64,
}

#[derive(Debug)]
struct Shared {
    module: Module,
    traffic: Traffic,
}

/// A simulated module shared between its bus task, the scanner simulator and the test.
#[derive(Debug, Clone)]
pub struct SimModule {
    shared: Arc<Mutex<Shared>>,
    id: ModuleId,
    start: Instant,
}

impl SimModule {
    /// A module powered up now.
    pub fn new(params: ModuleParams) -> Self {
        let start = Instant::now();
        let id = params.id;
        Self {
            shared: Arc::new(Mutex::new(Shared {
                module: Module::new(params, start),
                traffic: Traffic::default(),
            })),
            id,
            start,
        }
    }

    fn lock(&self) -> MutexGuard<'_, Shared> {
        // A panic elsewhere cannot leave the model half-updated in a way worth refusing.
        self.shared.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The module's bus address.
    pub fn id(&self) -> ModuleId {
        self.id
    }

    /// When it powered up.
    pub fn start(&self) -> Instant {
        self.start
    }

    /// The actual position at `t`, rad. A moment still in the future is answered from the
    /// motion as commanded so far: processing events up to it now would start segments ahead
    /// of commands that have yet to arrive.
    pub fn position(&self, t: Instant) -> f64 {
        let mut shared = self.lock();
        shared.module.advance(t.min(Instant::now()));
        shared.module.planned_position(t)
    }

    /// The full state word at `t` (not before the last request it handled).
    pub fn state(&self, t: Instant) -> State {
        self.lock().module.state_at(t)
    }

    /// The ramp velocity and acceleration FRAMP moves use now, rad/s and rad/s².
    pub fn ramp(&self) -> (f32, f32) {
        self.lock().module.ramp()
    }

    /// The soft limits in force, rad.
    pub fn limits(&self) -> (f32, f32) {
        self.lock().module.limits()
    }

    /// Injects a state fault now.
    pub fn inject(&self, injection: Injection) {
        self.lock().module.inject(Instant::now(), injection);
    }

    /// Schedules a state fault.
    pub fn schedule(&self, at: Instant, injection: Injection) {
        self.lock().module.schedule(at, injection);
    }

    /// Restores the motor voltage after an E-stop.
    pub fn restore_voltage(&self) {
        self.lock().module.restore_voltage(Instant::now());
    }

    /// What the module has seen so far.
    pub fn traffic(&self) -> Traffic {
        self.lock().traffic
    }

    /// Runs the module on `bus` until the bus closes: answers requests after the module's
    /// reply latency, with `faults` applied; random faults draw from a generator seeded with
    /// `seed`.
    pub fn spawn<B: CanBus + 'static>(
        &self,
        bus: B,
        faults: HingeFaults,
        seed: u64,
    ) -> JoinHandle<Result<(), CanBusError>> {
        {
            let mut shared = self.lock();
            for (at, injection) in faults.timed(self.start) {
                shared.module.schedule(at, injection);
            }
        }
        tokio::spawn(run_module(self.clone(), bus, faults, seed))
    }
}

impl PitchSource for SimModule {
    fn pitch_at(&self, t: Instant) -> f64 {
        self.position(t)
    }
}

/// The module's bus loop: see [`SimModule::spawn`].
pub async fn run_module<B: CanBus>(
    sim: SimModule,
    mut bus: B,
    faults: HingeFaults,
    seed: u64,
) -> Result<(), CanBusError> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    // Replies waiting for their send time, in time order (equal times keep their order).
    let mut outbox: Vec<(Instant, CanFrame)> = Vec::new();
    loop {
        let due = outbox.first().map(|(t, _)| *t);
        tokio::select! {
            rx = bus.recv() => {
                let rx = match rx {
                    Ok(rx) => rx,
                    Err(CanBusError::Closed(_)) => return Ok(()),
                    Err(e) => return Err(e),
                };
                if let Some((at, frame)) = receive(&sim, &faults, &mut rng, &rx.frame) {
                    let slot = outbox.partition_point(|(t, _)| *t <= at);
                    outbox.insert(slot, (at, frame));
                }
            }
            () = sleep_until_opt(due) => {
                let now = Instant::now();
                while outbox.first().is_some_and(|(t, _)| *t <= now) {
                    let (_, frame) = outbox.remove(0);
                    bus.send(&frame).await?;
                }
            }
        }
    }
}

async fn sleep_until_opt(t: Option<Instant>) {
    match t {
        Some(t) => tokio::time::sleep_until(t).await,
        None => std::future::pending().await,
    }
}

/// Handles one frame from the bus; the reply to send and when, if any.
fn receive(
    sim: &SimModule,
    faults: &HingeFaults,
    rng: &mut Xoshiro256PlusPlus,
    frame: &CanFrame,
) -> Option<(Instant, CanFrame)> {
    // Frames of other protocols, other modules' replies and malformed frames are not for us;
    // a real module ignores them too.
    let message = powercube::decode_host_frame(frame).ok()?;
    let now = Instant::now();
    let elapsed = now.saturating_duration_since(sim.start);
    let mut shared = sim.lock();
    let addressed = matches!(message, HostMessage::ToModule { module, .. } if module == sim.id);
    let next = shared.traffic.requests + 1;
    let lost = |dir: Direction, rng: &mut Xoshiro256PlusPlus, request: u64| {
        faults.comm.iter().any(|f| match *f {
            CommFault::Lost {
                probability,
                direction,
                window,
            } => {
                (direction == dir || direction == Direction::Both)
                    && window.holds(elapsed, request)
                    && rng.random::<f64>() < probability
            }
            _ => false,
        })
    };
    if lost(Direction::ToModule, rng, next) {
        shared.traffic.lost += 1;
        return None;
    }
    let request = if addressed {
        shared.traffic.requests = next;
        for (trigger, injection) in &faults.state {
            if *trigger == StateTrigger::Request(next) {
                shared.module.inject(now, *injection);
            }
        }
        next
    } else {
        shared.traffic.requests
    };
    let reply = shared.module.handle(now, &message)?;
    if faults
        .comm
        .iter()
        .any(|f| matches!(f, CommFault::NoReply(w) if w.holds(elapsed, request)))
    {
        shared.traffic.unanswered += 1;
        return None;
    }
    if lost(Direction::FromModule, rng, request) {
        shared.traffic.lost += 1;
        return None;
    }
    let late = faults
        .comm
        .iter()
        .filter_map(|f| match *f {
            CommFault::Late { delay, window } if window.holds(elapsed, request) => Some(delay),
            _ => None,
        })
        .sum::<std::time::Duration>();
    let frame = powercube::encode_reply(sim.id, &reply).ok()?;
    shared.traffic.replies += 1;
    Some((now + shared.module.reply_latency() + late, frame))
}
