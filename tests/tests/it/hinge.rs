//! The hinge driver against the simulated PowerCube: in-process under the paused clock, over a
//! real pty through the simulated slcan adapter, and an independent python-can client.

use std::process::Command;

use tiltscan_daemon::capture::drivers::PowerCubeHinge;
use tiltscan_daemon::capture::{DeviceFault, HingeDevice};
use tiltscan_daemon::hinge::{
    ConfigPolicy, Hinge, HingeConfig, HingeError, HingeSample, Limits, interpolate, open_bus,
    ramp_time, tolerance_rad,
};
use tiltscan_daemon::transport::can::{BusNode, SlcanBus};
use tiltscan_daemon::transport::{
    CanBus, CanBusError, CanRx, CanUrl, InProcessBus, SerialPortLink,
};
use tiltscan_protocol::can::CanFrame;
use tiltscan_protocol::powercube::{Config, ModuleId, ShortState, State};
use tiltscan_protocol::slcan::Bitrate;
use tiltscan_sim::fault::FaultSpec;
use tiltscan_sim::powercube::{HingeFaults, Injection, ModuleParams, SimModule};
use tiltscan_sim::slcan_adapter::{AdapterSettings, SlcanAdapter};
use tokio::time::{Duration, Instant};

fn id() -> ModuleId {
    ModuleId::new(11).unwrap()
}

fn faults(specs: &[&str]) -> HingeFaults {
    let specs: Vec<FaultSpec> = specs.iter().map(|s| s.parse().unwrap()).collect();
    HingeFaults::from_specs(&specs).unwrap()
}

/// A module on an in-process bus and the daemon's node on it.
fn rig(params: ModuleParams, faults: HingeFaults) -> (SimModule, BusNode) {
    let bus = InProcessBus::new();
    let sim = SimModule::new(params);
    sim.spawn(bus.node("powercube"), faults, 7);
    (sim, bus.node("daemon"))
}

fn cfg() -> HingeConfig {
    HingeConfig {
        limits: Some(Limits {
            min: -0.8,
            max: 1.2,
        }),
        ..HingeConfig::new(id())
    }
}

async fn connected(params: ModuleParams, f: HingeFaults) -> (SimModule, Hinge<BusNode>) {
    let (sim, node) = rig(params, f);
    let hinge = Hinge::connect(node, cfg()).await.unwrap();
    (sim, hinge)
}

#[tokio::test(start_paused = true)]
async fn connect_resets_homes_and_sets_limits() {
    let (sim, hinge) = connected(ModuleParams::default(), HingeFaults::none()).await;
    let info = hinge.info();
    assert_eq!(info.firmware, 0x3520);
    assert!(info.pos_state_dio);
    assert_eq!(
        info.limits,
        Limits {
            min: -0.8,
            max: 1.2
        }
    );
    assert_eq!(info.max_velocity, 1.0);
    assert_eq!(info.repaired, Config::empty());
    let now = Instant::now();
    assert!(sim.state(now).contains(State::HOME_OK | State::RAMP_END));
    assert_eq!(sim.position(now), 0.0);
}

/// A module that comes to rest a little off its targets (a loaded axis, a position loop with a
/// steady-state error): within the tolerance the move is done; beyond it the move fails once
/// the module is at rest, saying how far off and the tolerance, and a wider tolerance lets it
/// through.
#[tokio::test(start_paused = true)]
async fn a_move_that_comes_to_rest_off_target_is_done_within_the_tolerance_only() {
    let params = |settle_offset| ModuleParams {
        settle_offset,
        ..ModuleParams::default()
    };
    // 0.001 rad (0.057°) off: within the default 0.115°.
    let (_sim, mut hinge) = connected(params(0.001), HingeFaults::none()).await;
    let last = hinge.move_to(0.3).await.unwrap();
    assert!((last.position - 0.301).abs() < 1e-5, "{}", last.position);

    // 0.004 rad (0.229°) off: refused, at rest, with the numbers.
    let (_sim, mut hinge) = connected(params(0.004), HingeFaults::none()).await;
    let t0 = Instant::now();
    let e = hinge.move_to(0.3).await.unwrap_err();
    assert!(matches!(e, HingeError::OffTarget { .. }), "{e}");
    assert!(
        Instant::now() - t0 >= ramp_time(0.304, 0.5, 1.0),
        "failed before the end"
    );
    assert_eq!(
        e.to_string(),
        "hinge module 11: stopped at 0.3040 rad, 0.229° off the target 0.3000 rad (tolerance \
         0.115°); check for obstructions and the soft limits, and if it always comes to rest \
         about this close, raise the tolerance (hinge.tolerance_deg, --hinge-tolerance)"
    );

    // The same module with 0.3° allowed.
    let (_sim, node) = rig(params(0.004), HingeFaults::none());
    let wide = HingeConfig {
        tolerance: tolerance_rad(0.3),
        ..cfg()
    };
    let mut hinge = Hinge::connect(node, wide).await.unwrap();
    let last = hinge.move_to(0.3).await.unwrap();
    assert!((last.position - 0.304).abs() < 1e-5, "{}", last.position);
}

#[tokio::test(start_paused = true)]
async fn ramp_move_lands_and_takes_the_trapezoids_time() {
    let (sim, mut hinge) = connected(ModuleParams::default(), HingeFaults::none()).await;
    let mut samples = Vec::new();
    let t0 = Instant::now();
    let last = hinge.move_to_sampled(0.6, &mut samples).await.unwrap();
    let took = Instant::now() - t0;
    // 0.6 rad at 0.5 rad/s and 1 rad/s²: 0.6/0.5 + 0.5/1 = 1.7 s; finishing is seen at the
    // next poll (5 ms) after the end.
    let expected = ramp_time(0.6, 0.5, 1.0);
    assert!(expected.abs_diff(Duration::from_millis(1700)) < Duration::from_micros(1));
    assert!(
        took >= expected && took <= expected + Duration::from_millis(12),
        "{took:?}"
    );
    assert!((last.position - 0.6).abs() <= hinge.config().tolerance);
    assert!(
        !last
            .state
            .intersects(ShortState::MOTION | ShortState::NOT_OK)
    );
    assert_eq!(sim.position(Instant::now()), f64::from(0.6f32));
    // And back down, past zero.
    hinge.move_to(-0.5).await.unwrap();
    assert_eq!(sim.position(Instant::now()), f64::from(-0.5f32));
}

/// A ramp move started while the module still moves (the park after a fast continuous sweep,
/// which ends as soon as the scans pass the range, in the run-out) must first brake, going on
/// past where it was, then come back: it is given the time for that, not only the time from
/// rest, and is not taken for stuck.
#[tokio::test(start_paused = true)]
async fn a_move_started_while_still_moving_is_given_the_time_to_brake_and_come_back() {
    let (sim, mut hinge) = connected(ModuleParams::default(), HingeFaults::none()).await;
    // Sweep-like: at the module's 1 rad/s towards 1.1 rad, for 1 s (reaching 1 rad/s at 0.5).
    hinge.set_ramp(1.0, 1.0).await.unwrap();
    hinge.start_ramp(1.1).await.unwrap();
    tokio::time::sleep(Duration::from_secs(1)).await;
    assert!((sim.position(Instant::now()) - 0.5).abs() < 0.02);
    // Back at the configured ramp, to -0.5: braking takes 1 s and 0.5 rad past 0.5, then
    // 1.5 rad at 0.5 rad/s: 4.5 s in all, where a move of 1 rad from rest takes 2.5 s.
    hinge.set_ramp(0.5, 1.0).await.unwrap();
    let t0 = Instant::now();
    let last = hinge.move_to(-0.5).await.unwrap();
    let took = Instant::now() - t0;
    assert!(
        took >= Duration::from_millis(4400) && took <= Duration::from_millis(4700),
        "{took:?}"
    );
    assert!((last.position + 0.5).abs() <= hinge.config().tolerance);
}

#[tokio::test(start_paused = true)]
async fn polling_runs_above_150_hz_with_true_positions() {
    let (sim, mut hinge) = connected(ModuleParams::default(), HingeFaults::none()).await;
    let mut samples: Vec<HingeSample> = Vec::new();
    hinge.move_to_sampled(1.0, &mut samples).await.unwrap();
    let span = samples.last().unwrap().at - samples[0].at;
    let rate = (samples.len() - 1) as f64 / span.as_secs_f64();
    assert!(rate >= 150.0, "{rate} Hz");
    for s in &samples {
        // The module reads its encoder when the request arrives, half a round trip before
        // the sample's midpoint time stamp; tokio's timers round the 0.4 ms reply latency up
        // to 1 ms, so a sample is at most 0.5 rad/s × 0.5 ms off.
        let truth = sim.position(s.at);
        assert!(
            (f64::from(s.position) - truth).abs() < 2.6e-4,
            "{} vs {truth}",
            s.position
        );
    }
    // Interpolated between samples, the angle matches the true trajectory at any moment.
    for w in samples.windows(2) {
        let t = w[0].at + (w[1].at - w[0].at) / 3;
        let p = interpolate(&samples, t, Duration::from_millis(50)).unwrap();
        assert!(
            (p - sim.position(t)).abs() < 3e-4,
            "{p} vs {}",
            sim.position(t)
        );
    }
}

#[tokio::test(start_paused = true)]
async fn velocity_move_and_stop() {
    let (sim, mut hinge) = connected(ModuleParams::default(), HingeFaults::none()).await;
    let first = hinge.start_velocity(0.3).await.unwrap();
    assert!(first.state.contains(ShortState::MOTION));
    // 0.3 s to reach speed (0.045 rad), then 0.3 rad/s.
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let a = hinge.sample().await.unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let b = hinge.sample().await.unwrap();
    let v = f64::from(b.position - a.position) / (b.at - a.at).as_secs_f64();
    assert!((v - 0.3).abs() < 1e-3, "{v}");
    assert!(hinge.velocity().await.unwrap() > 0.29);
    let stopped = hinge.stop().await.unwrap();
    assert!(!stopped.state.contains(ShortState::MOTION));
    let now = Instant::now();
    assert!(!sim.state(now).contains(State::MOTION));
    assert!((sim.position(now) - f64::from(stopped.position)).abs() < 1e-6);
    assert!(
        hinge.start_velocity(5.0).await.unwrap_err().is_fatal(),
        "above the module's maximum"
    );
    let e = hinge.start_ramp(1.5).await.unwrap_err();
    assert!(matches!(e, HingeError::OutsideLimits { .. }), "{e}");
}

#[tokio::test(start_paused = true)]
async fn error_mid_move_is_recovered_by_reset() {
    let (sim, mut hinge) = connected(ModuleParams::default(), HingeFaults::none()).await;
    sim.schedule(
        Instant::now() + Duration::from_millis(700),
        Injection::Error,
    );
    let e = hinge.move_to(1.0).await.unwrap_err();
    assert!(matches!(e, HingeError::Fault { .. }), "{e}");
    assert!(e.is_retryable());
    let stopped_at = sim.position(Instant::now());
    assert!(stopped_at > 0.1 && stopped_at < 0.5, "{stopped_at}");
    hinge.recover().await.unwrap();
    assert!(sim.state(Instant::now()).contains(State::HOME_OK));
    hinge.move_to(1.0).await.unwrap();
    assert_eq!(sim.position(Instant::now()), 1.0);
}

#[tokio::test(start_paused = true)]
async fn following_error_is_retryable_and_says_what_to_check() {
    let (sim, mut hinge) = connected(ModuleParams::default(), HingeFaults::none()).await;
    sim.schedule(
        Instant::now() + Duration::from_millis(400),
        Injection::FollowingError,
    );
    let e = hinge.move_to(0.8).await.unwrap_err();
    assert!(matches!(e, HingeError::FollowingError { .. }), "{e}");
    assert!(
        e.is_retryable() && e.to_string().contains("acceleration"),
        "{e}"
    );
    hinge.recover().await.unwrap();
    hinge.move_to(0.8).await.unwrap();
}

#[tokio::test(start_paused = true)]
async fn estop_is_a_fatal_error() {
    // Connecting takes about 1.1 s (reset pause, homing); the E-stop comes during the move.
    let (sim, mut hinge) = connected(ModuleParams::default(), faults(&["hinge:estop@t=2s"])).await;
    let e = hinge.move_to(1.0).await.unwrap_err();
    assert!(matches!(e, HingeError::EStop { .. }), "{e}");
    assert!(e.is_fatal());
    assert!(e.to_string().contains("emergency stop"), "{e}");
    assert!(sim.state(Instant::now()).contains(State::POW_VOLT_ERR));
    // Recovery tries its resets, then gives up with the same diagnosis.
    let e = hinge.recover().await.unwrap_err();
    assert!(matches!(e, HingeError::EStop { .. }), "{e}");
    // Once the button is released, recovery works.
    sim.restore_voltage();
    hinge.recover().await.unwrap();
    hinge.move_to(1.0).await.unwrap();
}

#[tokio::test(start_paused = true)]
async fn lost_frames_and_late_replies_are_survived_by_retries() {
    let f = faults(&[
        "hinge:lost=0.05",
        // Later than the 20 ms timeout, twice in a row: the driver must retry and drop the
        // stale answers.
        "hinge:late=35ms@req=200,for=2",
        // Late but within the timeout: just slower.
        "hinge:late=8ms@req=300,for=20",
    ]);
    let (sim, mut hinge) = connected(ModuleParams::default(), f).await;
    let mut samples = Vec::new();
    hinge.move_to_sampled(1.0, &mut samples).await.unwrap();
    hinge.move_to_sampled(-0.5, &mut samples).await.unwrap();
    assert_eq!(sim.position(Instant::now()), f64::from(-0.5f32));
    let stats = hinge.stats();
    assert!(stats.timeouts >= 2, "{stats:?}");
    assert!(sim.traffic().lost > 5, "{:?}", sim.traffic());
    // No stale reply was taken for a fresh one: every sample is the true position, give or
    // take half a late round trip at full speed (0.5 rad/s × 4.5 ms); a reply 35 ms stale
    // would be 0.014 rad off.
    for s in &samples {
        let err = (f64::from(s.position) - sim.position(s.at)).abs();
        assert!(err < 2.5e-3, "{err} at {:?}", s.at);
    }
}

/// A bus whose every send waits `delay` before the frame goes out, as a SocketCAN send waits
/// for room in a full transmit queue (up to 100 ms, `TX_QUEUE_WAIT`).
struct SlowSend {
    node: BusNode,
    delay: Duration,
}

impl CanBus for SlowSend {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), CanBusError> {
        tokio::time::sleep(self.delay).await;
        self.node.send(frame).await
    }

    async fn recv(&mut self) -> Result<CanRx, CanBusError> {
        self.node.recv().await
    }

    fn name(&self) -> &str {
        self.node.name()
    }
}

#[tokio::test(start_paused = true)]
async fn a_send_that_waits_for_the_queue_does_not_eat_the_reply_timeout() {
    // Each frame waits 30 ms to leave, longer than the 20 ms reply timeout; the module answers
    // 0.4 ms after it arrives. The timeout runs from the frame's leaving, so every exchange
    // succeeds at its first try.
    let (sim, node) = rig(ModuleParams::default(), HingeFaults::none());
    let bus = SlowSend {
        node,
        delay: Duration::from_millis(30),
    };
    let mut hinge = Hinge::connect(bus, cfg()).await.unwrap();
    assert_eq!(hinge.stats().timeouts, 0, "{:?}", hinge.stats());
    let mut samples = Vec::new();
    hinge.move_to_sampled(0.3, &mut samples).await.unwrap();
    assert_eq!(hinge.stats().timeouts, 0, "{:?}", hinge.stats());
    // A sample is stamped when the module read it, not 15 ms earlier, when the request was
    // still waiting to leave: the true position at the stamp is the one read.
    for s in &samples {
        let err = (f64::from(s.position) - sim.position(s.at)).abs();
        assert!(err < 1e-3, "{err} at {:?}", s.at);
    }
}

#[tokio::test(start_paused = true)]
async fn no_reply_names_what_to_check() {
    let (_sim, node) = rig(ModuleParams::default(), HingeFaults::none());
    let wrong = HingeConfig::new(ModuleId::new(12).unwrap());
    let e = Hinge::connect(node, wrong).await.unwrap_err();
    assert!(matches!(e, HingeError::NoReply { tries: 4, .. }), "{e}");
    assert!(
        e.is_retryable() && e.to_string().contains("module id"),
        "{e}"
    );
}

#[tokio::test(start_paused = true)]
async fn config_hazards_are_repaired_or_refused() {
    let hazards = Config::SYNC_MOTION | Config::WATCHDOG_ENABLE | Config::DISABLE_ACK;
    let params = || ModuleParams {
        config: hazards | Config::BRAKE_PRESENT,
        ..Default::default()
    };
    let (sim, mut hinge) = connected(params(), HingeFaults::none()).await;
    assert_eq!(hinge.info().repaired, hazards);
    assert_eq!(hinge.info().config, Config::BRAKE_PRESENT);
    // SYNC_MOTION would have held the move back; the watchdog would have stopped the module.
    hinge.move_to(0.5).await.unwrap();
    tokio::time::sleep(Duration::from_secs(1)).await;
    assert!(!sim.state(Instant::now()).contains(State::ERROR));

    let (_sim, node) = rig(params(), HingeFaults::none());
    let refuse = HingeConfig {
        config_policy: ConfigPolicy::Refuse,
        ..cfg()
    };
    let e = Hinge::connect(node, refuse).await.unwrap_err();
    assert!(
        matches!(e, HingeError::ConfigHazard { .. }) && e.is_fatal(),
        "{e}"
    );
}

#[tokio::test(start_paused = true)]
async fn old_firmware_is_polled_with_two_reads() {
    let params = ModuleParams {
        firmware: 0x3510,
        ..Default::default()
    };
    let (sim, mut hinge) = connected(params, HingeFaults::none()).await;
    assert!(!hinge.info().pos_state_dio);
    let mut samples = Vec::new();
    hinge.move_to_sampled(0.3, &mut samples).await.unwrap();
    assert_eq!(sim.position(Instant::now()), f64::from(0.3f32));
    assert!(samples.len() > 100);
}

#[tokio::test(start_paused = true)]
async fn firmware_that_should_answer_the_combined_read_but_does_not_is_polled_with_two_reads() {
    // The version rule for 0x62 is m5api's alone: a module outside it is found by its first
    // sample, not by a timeout on every sample of every move.
    let params = ModuleParams {
        answers_pos_state_dio: Some(false),
        ..Default::default()
    };
    let (sim, mut hinge) = connected(params, HingeFaults::none()).await;
    let mut samples = Vec::new();
    hinge.move_to_sampled(0.3, &mut samples).await.unwrap();
    assert!(!hinge.info().pos_state_dio);
    assert_eq!(sim.position(Instant::now()), f64::from(0.3f32));
    assert!(samples.len() > 100);
    assert_eq!(
        hinge.stats().timeouts,
        4,
        "only the first sample's four tries"
    );
    // A module that answers it keeps it.
    let (_sim, mut hinge) = connected(ModuleParams::default(), HingeFaults::none()).await;
    hinge.move_to_sampled(0.1, &mut samples).await.unwrap();
    assert!(hinge.info().pos_state_dio);
    assert_eq!(hinge.stats().timeouts, 0);
}

#[tokio::test(start_paused = true)]
async fn module_that_never_homes_times_out() {
    let params = ModuleParams {
        home_min_time: Duration::from_secs(60),
        ..Default::default()
    };
    let (_sim, node) = rig(params, HingeFaults::none());
    let e = Hinge::connect(node, cfg()).await.unwrap_err();
    assert!(
        matches!(e, HingeError::HomingTimeout { .. }) && e.is_retryable(),
        "{e}"
    );
}

/// A module behind the simulated adapter on a real pty, in real time.
fn pty_rig(params: ModuleParams) -> (SimModule, SlcanAdapter) {
    pty_rig_at(params, AdapterSettings::default().bus_bitrate)
}

/// The same on a bus at `bitrate`.
fn pty_rig_at(params: ModuleParams, bitrate: Bitrate) -> (SimModule, SlcanAdapter) {
    let bus = InProcessBus::new();
    let sim = SimModule::new(params);
    sim.spawn(bus.node("powercube"), HingeFaults::none(), 1);
    let settings = AdapterSettings {
        bus_bitrate: bitrate,
        ..AdapterSettings::default()
    };
    let adapter = SlcanAdapter::spawn(bus.node("adapter"), settings).unwrap();
    (sim, adapter)
}

/// The next frame `node` receives, within 2 s.
async fn next_frame(node: &mut BusNode) -> CanFrame {
    tokio::time::timeout(Duration::from_secs(2), node.recv())
        .await
        .expect("a frame on the bus within 2 s")
        .unwrap()
        .frame
}

/// A daemon that died with the adapter's channel open (a crash, a `kill -9`, a power cut of the
/// computer but not the adapter) leaves a CANable holding its last command, which an empty line
/// runs again: the next session's set-up must not put that frame (a move, say) on the bus again
/// before it has connected and reset the module.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_new_session_on_a_canable_sends_nothing_the_last_one_sent() {
    let _real_time = crate::REAL_TIME.lock().await;
    let bus = InProcessBus::new();
    let mut listener = bus.node("listener");
    let adapter = SlcanAdapter::spawn(bus.node("adapter"), AdapterSettings::default()).unwrap();
    let last: CanFrame = "0EB#0B3C0000003F".parse().unwrap();
    let mut first = SlcanBus::open_path(adapter.path(), Bitrate::K500)
        .await
        .unwrap();
    first.send(&last).await.unwrap();
    assert_eq!(next_frame(&mut listener).await, last);
    // Gone without closing the channel.
    drop(first);
    let mut second = SlcanBus::open_path(adapter.path(), Bitrate::K500)
        .await
        .unwrap();
    let again = tokio::time::timeout(Duration::from_millis(300), listener.recv()).await;
    assert!(again.is_err(), "sent again at set-up: {again:?}");
    // The new session works.
    let next: CanFrame = "0EB#0A27".parse().unwrap();
    second.send(&next).await.unwrap();
    assert_eq!(next_frame(&mut listener).await, next);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_slcan_url_without_a_rate_finds_the_modules() {
    let _real_time = crate::REAL_TIME.lock().await;
    let (sim, adapter) = pty_rig_at(quick_homing(), Bitrate::M1);
    let url: CanUrl = format!("slcan:{}", adapter.path()).parse().unwrap();
    let (bus, found) = open_bus(&url, id()).await.unwrap();
    assert_eq!(found.to_string(), format!("slcan:{}@1M", adapter.path()));
    let cfg = HingeConfig {
        request_timeout: Duration::from_millis(100),
        ..cfg()
    };
    let mut hinge = Hinge::connect(bus, cfg).await.unwrap();
    hinge.move_to(0.1).await.unwrap();
    assert_eq!(sim.position(Instant::now()), f64::from(0.1f32));
    drop(hinge);
    // No module 12 at any rate: the error names the rates tried and how to give one.
    let e = open_bus(&url, ModuleId::new(12).unwrap())
        .await
        .unwrap_err();
    assert!(matches!(e, HingeError::NotFoundAtAnyRate { .. }), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains("250k, 500k, 1M, 125k") && msg.contains(&format!("{url}@RATE")),
        "{msg}"
    );
    // A rate given is the rate used, found or not.
    let fixed: CanUrl = format!("slcan:{}@500k", adapter.path()).parse().unwrap();
    let (bus, at) = open_bus(&fixed, id()).await.unwrap();
    assert_eq!(at, fixed);
    let e = Hinge::connect(bus, HingeConfig::new(id()))
        .await
        .unwrap_err();
    assert!(matches!(e, HingeError::NoReply { .. }), "{e}");
}

fn quick_homing() -> ModuleParams {
    ModuleParams {
        home_min_time: Duration::from_millis(200),
        ..Default::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn driver_over_slcan_on_a_pty() {
    let _real_time = crate::REAL_TIME.lock().await;
    let (sim, adapter) = pty_rig(quick_homing());
    let link = SerialPortLink::open(adapter.path(), 115_200).unwrap();
    let bus = SlcanBus::open(link, Bitrate::K500).await.unwrap();
    let cfg = HingeConfig {
        // A pty and two threads add latency a CAN controller would not.
        request_timeout: Duration::from_millis(100),
        ..cfg()
    };
    let mut hinge = Hinge::connect(bus, cfg).await.unwrap();
    let mut samples = Vec::new();
    hinge.move_to_sampled(0.25, &mut samples).await.unwrap();
    assert_eq!(sim.position(Instant::now()), f64::from(0.25f32));
    assert!(samples.len() > 50, "{}", samples.len());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slcan_at_the_wrong_bitrate_reaches_no_module() {
    let _real_time = crate::REAL_TIME.lock().await;
    let (_sim, adapter) = pty_rig(quick_homing());
    let link = SerialPortLink::open(adapter.path(), 115_200).unwrap();
    let bus = SlcanBus::open(link, Bitrate::K250).await.unwrap();
    let e = Hinge::connect(bus, HingeConfig::new(id()))
        .await
        .unwrap_err();
    assert!(matches!(e, HingeError::NoReply { .. }), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn python_can_reads_state_and_commands_a_ramp() {
    let _real_time = crate::REAL_TIME.lock().await;
    let probe = Command::new("python3")
        .args(["-c", "import can, serial"])
        .output()
        .expect("python3 must be installed for the independent-client test");
    assert!(
        probe.status.success(),
        "python-can is not importable ({}): pip install python-can pyserial",
        String::from_utf8_lossy(&probe.stderr).trim()
    );
    let (sim, adapter) = pty_rig(quick_homing());
    // The module must be homed to move; the python client does what a bench user would.
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/python/slcan_client.py");
    let path = adapter.path().to_string();
    let out = tokio::task::spawn_blocking(move || {
        Command::new("python3")
            .args([script, &path, "11", "0.3"])
            .output()
            .unwrap()
    })
    .await
    .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "client failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The client printed what it read before and after; check it against the module.
    let line = |key: &str| {
        stdout
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .unwrap_or_else(|| panic!("no {key} in\n{stdout}"))
            .trim()
            .to_string()
    };
    let before: f64 = line("position_before=").parse().unwrap();
    assert!((before - 0.05).abs() < 1e-6, "{before}");
    let state_before = u32::from_str_radix(line("state_before=0x").as_str(), 16).unwrap();
    assert!(!State::from_bits(state_before).contains(State::HOME_OK));
    let after: f64 = line("position_after=").parse().unwrap();
    assert!((after - 0.3).abs() < 1e-6, "{after}");
    assert_eq!(sim.position(Instant::now()), f64::from(0.3f32));
    assert!(
        sim.state(Instant::now())
            .contains(State::HOME_OK | State::RAMP_END)
    );
}

/// `tiltscan-sim serve` as another process: its JSON line, the hinge behind its slcan pty,
/// SIGTERM, and the ground truth it leaves.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_prints_its_ports_serves_the_hinge_and_stops_on_sigterm() {
    let _real_time = crate::REAL_TIME.lock().await;
    use std::io::BufRead;
    let truth = tempfile::tempdir().unwrap();
    let world = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/worlds/two_boxes_balloon.toml"
    );
    let child = Command::new(env!("CARGO_BIN_EXE_tiltscan-sim"))
        .args(["serve", "--world", world, "--module-id", "9", "--seed", "4"])
        .args(["--fault", "hinge:lost=0.02", "--truth"])
        .arg(truth.path())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // A failed assertion must not leave the simulator running.
    let mut child = KillOnDrop(Some(child));
    let mut first = String::new();
    std::io::BufReader::new(child.0.as_mut().unwrap().stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    let hello: serde_json::Value = serde_json::from_str(&first).unwrap();
    assert_eq!(hello["can_protocol"], "slcan");
    let can = hello["can"].as_str().unwrap().to_string();
    assert!(can.starts_with("/dev/pts/"), "{first}");
    let lms = hello["lms"].as_str().unwrap();
    assert!(lms.starts_with("/dev/pts/") && lms != can, "{first}");

    let url: CanUrl = format!("slcan:{can}@500k").parse().unwrap();
    let bus = tiltscan_daemon::transport::can::open(&url).await.unwrap();
    // With 2 % of the frames lost each way an exchange fails 4 % of the time, and the driver's
    // usual four tries all fail with a chance of 2.5e-6: over the ~250 exchanges of connecting,
    // homing and the move, about 6e-4 that one ends in `NoReply` and fails the test. Eight
    // tries make that about 2e-9.
    let cfg = HingeConfig {
        request_timeout: Duration::from_millis(100),
        retries: 7,
        ..HingeConfig::new(ModuleId::new(9).unwrap())
    };
    let mut hinge = Hinge::connect(bus, cfg).await.unwrap();
    hinge.move_to(0.2).await.unwrap();
    drop(hinge);

    let mut child = child.0.take().unwrap();
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success()
    );
    let status = tokio::task::spawn_blocking(move || child.wait().unwrap())
        .await
        .unwrap();
    assert!(status.success(), "{status:?}");

    let objects = std::fs::read_to_string(truth.path().join("objects.json")).unwrap();
    let objects: serde_json::Value = serde_json::from_str(&objects).unwrap();
    assert_eq!(objects["seed"], 4);
    assert!(truth.path().join("world.toml").exists());
    // Nobody asked the scanner to stream, so it sent no scans.
    let scans = std::fs::read_to_string(truth.path().join("scans.jsonl")).unwrap();
    assert_eq!(scans, "");
    let csv = std::fs::read_to_string(truth.path().join("hinge.csv")).unwrap();
    let tail: Vec<&str> = csv.lines().rev().take(3).collect();
    let last: Vec<&str> = tail[0].split(',').collect();
    let position: f64 = last[1].parse().unwrap();
    assert!(
        (position - 0.2).abs() < 1e-6,
        "last lines of hinge.csv: {tail:?}"
    );
}

struct KillOnDrop(Option<std::process::Child>);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

#[test]
fn serve_refuses_a_bad_fault_spec_in_one_line() {
    let _real_time = crate::real_time_blocking();
    let world = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/worlds/empty_room.toml"
    );
    let out = Command::new(env!("CARGO_BIN_EXE_tiltscan-sim"))
        .args(["serve", "--world", world, "--fault", "hinge:estop"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("hinge:estop") && err.contains("trigger"),
        "{err}"
    );
    let out = Command::new(env!("CARGO_BIN_EXE_tiltscan-sim"))
        .args(["serve", "--world", "/nonexistent/world.toml"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/nonexistent/world.toml") && err.lines().count() == 1,
        "{err}"
    );
}

#[tokio::test(start_paused = true)]
async fn reset_is_tried_again_when_the_module_does_not_answer() {
    // Requests 1–3 are the version, serial and config reads; the first reset's four tries
    // (requests 4–7) go unanswered, and the module starts in error.
    let f = faults(&["hinge:no-reply@req=4,for=4", "hinge:error@req=1"]);
    let (sim, node) = rig(ModuleParams::default(), f);
    let t0 = Instant::now();
    let hinge = Hinge::connect(node, cfg()).await.unwrap();
    assert_eq!(hinge.stats().timeouts, 4);
    assert_eq!(sim.traffic().unanswered, 4);
    // The pause between reset tries (1.5 s) was taken.
    assert!(Instant::now() - t0 >= Duration::from_millis(1500));
    assert!(sim.state(Instant::now()).contains(State::HOME_OK));
    assert!(!sim.state(Instant::now()).contains(State::ERROR));
}

#[tokio::test(start_paused = true)]
async fn soft_limit_stop_and_halt_are_recovered() {
    let (sim, mut hinge) = connected(ModuleParams::default(), HingeFaults::none()).await;
    // A velocity sweep nobody stops runs into the module's soft limit (set to 1.2 rad).
    hinge.start_velocity(0.8).await.unwrap();
    tokio::time::sleep(Duration::from_secs(3)).await;
    let e = loop {
        let s = hinge.sample().await.unwrap();
        if s.state.contains(ShortState::NOT_OK) {
            break hinge.stop().await.unwrap_err();
        }
    };
    assert!(
        matches!(
            e,
            HingeError::Fault {
                fault: tiltscan_protocol::powercube::Fault::BeyondSoftLimit,
                ..
            }
        ),
        "{e}"
    );
    assert!((sim.position(Instant::now()) - 1.2).abs() < 1e-6);
    hinge.recover().await.unwrap();
    hinge.move_to(0.4).await.unwrap();

    // Halt mid-move: the move fails as halted, recovery brings it back.
    let (mv, _) = hinge.start_ramp(-0.4).await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    hinge.halt().await.unwrap();
    let s = hinge.sample().await.unwrap();
    let e = hinge.progress(&mv, &s).await.unwrap_err();
    assert!(
        matches!(
            e,
            HingeError::Fault {
                fault: tiltscan_protocol::powercube::Fault::Halted,
                ..
            }
        ),
        "{e}"
    );
    hinge.recover().await.unwrap();
    hinge.move_to(-0.4).await.unwrap();
    assert_eq!(sim.position(Instant::now()), f64::from(-0.4f32));
}

/// The driver as the capture engine sees it, on a connected module.
async fn device(f: HingeFaults) -> (SimModule, PowerCubeHinge<BusNode>) {
    let (sim, hinge) = connected(ModuleParams::default(), f).await;
    (sim, PowerCubeHinge::new(hinge))
}

/// Polls at 200 Hz, as a sweep does, until a poll fails.
async fn poll_until_fault(h: &mut PowerCubeHinge<BusNode>) -> DeviceFault {
    loop {
        tokio::time::sleep(Duration::from_millis(5)).await;
        match h.poll().await {
            Ok(r) => assert!(!r.settled, "the move finished before the fault"),
            Err(f) => return f,
        }
    }
}

#[tokio::test(start_paused = true)]
async fn a_lost_exchange_mid_sweep_resets_without_homing_and_keeps_the_ramp_true() {
    // Four requests in a row go unanswered, about two seconds into a slow (sweep-speed) move.
    let (sim, mut h) = device(faults(&["hinge:no-reply@req=500,for=4"])).await;
    h.move_to(1.0, Some(0.1)).await.unwrap();
    let f = poll_until_fault(&mut h).await;
    assert!(matches!(f, DeviceFault::Recovered(_)), "{f}");
    // The reset stopped the module where it was, still homed: no homing run back to 0 (about
    // 10° of motion nobody asked for).
    let p = sim.position(Instant::now());
    assert!(p > 0.05 && p < 0.6, "{p}");
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert_eq!(sim.position(Instant::now()), p);
    assert!(sim.state(Instant::now()).contains(State::HOME_OK));
    // The recovery re-applied the sweep's ramp velocity; a move at the default one must set
    // it again rather than crawl at the sweep's.
    assert_eq!(sim.ramp().0, 0.1);
    h.move_to(0.0, None).await.unwrap();
    assert_eq!(sim.ramp().0, h.ramp_limits().0 as f32);
    assert_eq!(sim.ramp().0, 0.5);
}

#[tokio::test(start_paused = true)]
async fn a_fatal_fault_mid_move_halts_the_hinge() {
    // A target beyond the soft limits is refused while a move runs: the capture ends there,
    // and the move must not run on with nobody watching it.
    let (sim, mut h) = device(HingeFaults::none()).await;
    h.move_to(1.0, Some(0.1)).await.unwrap();
    tokio::time::sleep(Duration::from_secs(1)).await;
    let f = h.move_to(1.5, Some(0.1)).await.unwrap_err();
    assert!(matches!(f, DeviceFault::Fatal(_)), "{f}");
    let p = sim.position(Instant::now());
    assert!(p > 0.0 && p < 0.5, "{p}");
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert_eq!(sim.position(Instant::now()), p);
    assert!(sim.state(Instant::now()).contains(State::HALTED));
}

#[tokio::test(start_paused = true)]
async fn a_module_silent_through_its_recovery_is_halted_when_it_answers_again() {
    // Eight unanswered requests: the poll's four tries, then the recovery's first read. The
    // halt that follows is answered.
    let (sim, mut h) = device(faults(&["hinge:no-reply@req=500,for=8"])).await;
    h.move_to(1.0, Some(0.1)).await.unwrap();
    let f = poll_until_fault(&mut h).await;
    assert!(matches!(f, DeviceFault::Fatal(_)), "{f}");
    assert!(f.to_string().contains("recovery failed"), "{f}");
    let p = sim.position(Instant::now());
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert_eq!(sim.position(Instant::now()), p);
    assert!(p < 0.6, "{p}");
    assert!(sim.state(Instant::now()).contains(State::HALTED));
}

#[tokio::test(start_paused = true)]
async fn moves_are_planned_at_the_modules_maximum_where_it_is_below_the_ramp() {
    // A module whose maximum velocity (0.3 rad/s) is below the driver's ramp (0.5 rad/s): its
    // moves run at 0.3, and the engine's budgets must be made for that.
    let params = ModuleParams {
        max_vel: 0.3,
        max_acc: 0.8,
        ..ModuleParams::default()
    };
    let (_sim, hinge) = connected(params, HingeFaults::none()).await;
    let h = PowerCubeHinge::new(hinge);
    let (v, a) = h.ramp_limits();
    assert!((v - 0.3).abs() < 1e-6 && (a - 0.8).abs() < 1e-6, "{v} {a}");
}
