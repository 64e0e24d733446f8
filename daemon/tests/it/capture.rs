//! Capture planning by hand-computed cases and invariants, and the engine against device
//! doubles under tokio's paused clock: a hinge with closed-form trapezoidal ramps and a scanner
//! that writes the true pitch at each scan's acquisition time into its first value, so every
//! pitch the engine assigns can be checked against the truth.

use std::io;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;

use proptest::prelude::*;
use tiltscan_daemon::capture::plan::{self, NotYet};
use tiltscan_daemon::capture::{
    CaptureError, CaptureOptions, Capturer, DeviceFault, HingeDevice, HingeReading, Progress, Scan,
    ScannerDevice, ScannerEvent,
};
use tiltscan_daemon::store::{Corpus, Recovered, StoreOptions};
use tiltscan_protocol::corpus::CorpusInfo;
use tiltscan_protocol::scene::{
    Calibration, CaptureSettings, HingeInfo, PitchSample, RangeUnit, ScanField, ScannerInfo, Scene,
    SceneOutcome, Strategy, read_scene,
};
use tokio::sync::watch;
use tokio::time::Instant;

// ---------------------------------------------------------------------------------------------
// Planning

pub(crate) fn deg(d: f64) -> f64 {
    d.to_radians()
}

#[test]
fn step_pitches_by_hand() {
    let p = plan::step_pitches(deg(-1.0), deg(1.0), deg(0.5)).unwrap();
    let d: Vec<f64> = p.iter().map(|r| r.to_degrees()).collect();
    assert_eq!(d.len(), 5);
    for (got, want) in d.iter().zip([-1.0, -0.5, 0.0, 0.5, 1.0]) {
        assert!((got - want).abs() < 1e-9, "{got} vs {want}");
    }
    // 0.99 / 0.33 is 2.9999999999999996 in floating point: still 4 pitches.
    assert_eq!(
        plan::step_pitches(0.0, deg(0.99), deg(0.33)).unwrap().len(),
        4
    );
    // Downward, and a range that is not a multiple of the step stops short of `to`.
    let down = plan::step_pitches(deg(1.0), deg(0.0), deg(0.3)).unwrap();
    assert_eq!(down.len(), 4);
    assert!((down[3].to_degrees() - 0.1).abs() < 1e-9);
    assert_eq!(plan::step_pitches(0.0, 0.0, deg(1.0)).unwrap().len(), 1);
    // The thesis rig: -30..30 at 0.33 is 182 steps of 0.33 (60.06 > 60), so 182 pitches.
    assert_eq!(
        plan::step_pitches(deg(-30.0), deg(30.0), deg(0.33))
            .unwrap()
            .len(),
        182
    );
    assert!(matches!(
        plan::step_pitches(0.0, 1.0, 0.0),
        Err(plan::PlanError::BadStep(_))
    ));
    assert!(matches!(
        plan::step_pitches(0.0, f64::NAN, 0.01),
        Err(plan::PlanError::BadRange { .. })
    ));
    assert!(matches!(
        plan::step_pitches(0.0, 100.0, 1e-6),
        Err(plan::PlanError::TooManyPitches { .. })
    ));
}

#[test]
fn sweep_velocity_of_the_thesis_rig() {
    let field = ScanField::variant(100, 25).unwrap();
    let period = plan::scan_period_ns(&field, plan::MIRROR_TURN_NS);
    assert_eq!(period, 53_280_000);
    let w = plan::sweep_velocity(deg(0.33), period).to_degrees();
    // 0.33 / 0.05328 = 6.1937 °/s.
    assert!((w - 6.193_693_7).abs() < 1e-6, "{w}");
    let one_deg = ScanField::variant(100, 100).unwrap();
    assert_eq!(
        plan::scan_period_ns(&one_deg, plan::MIRROR_TURN_NS),
        13_320_000
    );
}

#[test]
fn travel_time_and_physical_limit_by_hand() {
    // Trapezoid: 1 rad at 0.5 rad/s, 1 rad/s²: 0.5 s up and 0.5 s down (0.125 rad each), the
    // other 0.75 rad at full speed (1.5 s): 2.5 s.
    assert!((plan::travel_time_s(1.0, 0.5, 1.0) - 2.5).abs() < 1e-12);
    // Triangle: 0.25 rad at 1 rad/s, 1 rad/s²: 2·sqrt(0.25) = 1 s.
    assert!((plan::travel_time_s(-0.25, 1.0, 1.0) - 1.0).abs() < 1e-12);
    assert_eq!(plan::travel_time_s(0.0, 1.0, 1.0), 0.0);
    // A move's budget: twice the travel plus 2 s (2.5 s of travel: 7 s), capped, and never a
    // panic for a distance that is not a number or too long for a Duration.
    assert_eq!(plan::move_budget(1.0, 0.5, 1.0), Duration::from_secs(7));
    assert_eq!(plan::move_budget(1e300, 0.5, 1.0), plan::MAX_MOVE_BUDGET);
    assert_eq!(plan::move_budget(f64::NAN, 0.5, 1.0), plan::MAX_MOVE_BUDGET);
    assert_eq!(
        plan::move_budget(f64::INFINITY, 0.5, 1.0),
        plan::MAX_MOVE_BUDGET
    );
    // 182 scans at 53.28 ms = 9.69696 s, plus 2 s of travel.
    let limit = plan::physical_limit_s(182, 53_280_000, 2.0);
    assert!((limit - 11.696_96).abs() < 1e-9, "{limit}");
}

#[test]
fn sweep_span_puts_the_ramps_outside_the_range() {
    // 0.5 rad/s at 1 rad/s²: v²/2a = 0.125 rad, plus a quarter: 0.15625 rad each side.
    let (a, b) = plan::sweep_span(-0.5, 0.5, 0.5, 1.0, -1.0, 1.0);
    assert!((a + 0.65625).abs() < 1e-12 && (b - 0.65625).abs() < 1e-12);
    // Downward, and clamped to the limits.
    let (a, b) = plan::sweep_span(0.9, -0.5, 0.5, 1.0, -1.0, 1.0);
    assert_eq!(a, 1.0);
    assert!((b + 0.65625).abs() < 1e-12);
}

fn sample(t: u64, p: f64) -> PitchSample {
    PitchSample {
        monotonic_ns: t,
        pitch_rad: p,
    }
}

#[test]
fn interpolation_by_hand() {
    let s = [
        sample(100, 1.0),
        sample(200, 2.0),
        sample(300, 2.5),
        sample(400, 4.5),
    ];
    let ip = plan::interpolate(&s, 150, 350).unwrap();
    assert!((ip.pitch_rad - 3.5).abs() < 1e-12);
    assert_eq!(ip.bracket_ns, 100);
    // From the last reading at or before the window start (100) to the upper bracket (400).
    assert_eq!(ip.samples, s.to_vec());
    // Exactly on a reading: that reading, no bracket.
    let on = plan::interpolate(&s, 300, 300).unwrap();
    assert_eq!(on.pitch_rad, 2.5);
    assert_eq!(on.bracket_ns, 0);
    assert_eq!(on.samples, vec![s[2]]);
    assert_eq!(plan::interpolate(&s, 0, 401), Err(NotYet::Later));
    assert_eq!(plan::interpolate(&s, 0, 99), Err(NotYet::Before));
    assert_eq!(plan::interpolate(&[], 0, 5), Err(NotYet::Later));
}

proptest! {
    #[test]
    fn interpolated_pitch_lies_between_its_brackets(
        steps in proptest::collection::vec((1u64..10_000_000, -1.0f64..1.0), 2..50),
        frac in 0.0f64..1.0,
    ) {
        let mut t = 0;
        let mut samples = Vec::new();
        for (dt, p) in steps {
            t += dt;
            samples.push(sample(t, p));
        }
        let first = samples[0].monotonic_ns;
        let at = first + ((t - first) as f64 * frac) as u64;
        let ip = plan::interpolate(&samples, first, at).unwrap();
        let hi = samples.partition_point(|s| s.monotonic_ns < at);
        let lo = if samples[hi].monotonic_ns == at { hi } else { hi - 1 };
        let (a, b) = (samples[lo].pitch_rad, samples[hi].pitch_rad);
        prop_assert!(ip.pitch_rad >= a.min(b) - 1e-12 && ip.pitch_rad <= a.max(b) + 1e-12);
        prop_assert_eq!(ip.samples.first().copied(), Some(samples[0]));
        prop_assert_eq!(ip.samples.last().copied(), Some(samples[hi]));
    }

    #[test]
    fn step_plans_cover_the_range(from in -90.0f64..90.0, span in -60.0f64..60.0, step in 0.05f64..5.0) {
        let p = plan::step_pitches(deg(from), deg(from + span), deg(step)).unwrap();
        prop_assert!((p[0] - deg(from)).abs() < 1e-12);
        let last = *p.last().unwrap();
        // The last pitch is within one step of `to`, never beyond it (by more than rounding).
        prop_assert!((deg(from + span) - last).abs() < deg(step) * (1.0 + 1e-6));
        prop_assert!(span.abs() + 1e-9 >= (last - deg(from)).abs().to_degrees() - 1e-3 * step);
        for w in p.windows(2) {
            prop_assert!(((w[1] - w[0]).abs() - deg(step)).abs() < 1e-9);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Device doubles

/// A rest-to-rest trapezoidal move, in closed form.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Ramp {
    from: f64,
    pub(crate) to: f64,
    start: Instant,
    v: f64,
    a: f64,
}

impl Ramp {
    fn at_rest(p: f64) -> Self {
        Self {
            from: p,
            to: p,
            start: Instant::now(),
            v: 1.0,
            a: 1.0,
        }
    }

    fn duration(&self) -> f64 {
        plan::travel_time_s(self.to - self.from, self.v, self.a)
    }

    fn position(&self, t: Instant) -> f64 {
        let d = (self.to - self.from).abs();
        let sign = (self.to - self.from).signum();
        let t = t.saturating_duration_since(self.start).as_secs_f64();
        let total = self.duration();
        if t >= total {
            return self.to;
        }
        let (v, a) = (self.v, self.a);
        let t_acc = if d <= v * v / a { total / 2.0 } else { v / a };
        let v_peak = a * t_acc;
        let s = if t < t_acc {
            0.5 * a * t * t
        } else if t < total - t_acc {
            0.5 * a * t_acc * t_acc + v_peak * (t - t_acc)
        } else {
            let r = total - t;
            d - 0.5 * a * r * r
        };
        self.from + sign * s
    }
}

/// Faults the doubles inject.
#[derive(Debug, Default)]
pub(crate) struct Faults {
    /// The hinge's poll number `n` fails with this fault.
    pub(crate) hinge_poll: Option<(u32, DeviceFault)>,
    /// The scanner reports a re-initialisation instead of scan number `n`.
    pub(crate) scanner_reinit: Option<u32>,
}

#[derive(Debug)]
pub(crate) struct Rig {
    pub(crate) ramp: Ramp,
    polls: u32,
    /// Halt commands received.
    halts: u32,
    scans: u32,
    faults: Faults,
}

pub(crate) type Shared = Arc<Mutex<Rig>>;

const TRANSMIT: Duration = Duration::from_millis(17);
/// The double's hinge's maximum velocity, rad/s (85.9°/s).
const MAX_VELOCITY: f64 = 1.5;
const CAN_LATENCY: Duration = Duration::from_micros(400);

pub(crate) struct TestHinge {
    rig: Shared,
    a: f64,
    v: f64,
}

impl HingeDevice for TestHinge {
    fn info(&self) -> HingeInfo {
        HingeInfo {
            module_id: 12,
            description: "test double".into(),
            min_rad: deg(-90.0),
            max_rad: deg(90.0),
        }
    }

    async fn move_to(&mut self, target: f64, velocity: Option<f64>) -> Result<(), DeviceFault> {
        tokio::time::sleep(CAN_LATENCY).await;
        let mut rig = self.rig.lock().unwrap();
        let now = Instant::now();
        let here = rig.ramp.position(now);
        rig.ramp = Ramp {
            from: here,
            to: target,
            start: now,
            v: velocity.unwrap_or(self.v),
            a: self.a,
        };
        Ok(())
    }

    async fn poll(&mut self) -> Result<HingeReading, DeviceFault> {
        tokio::time::sleep(CAN_LATENCY / 2).await;
        let at = Instant::now();
        tokio::time::sleep(CAN_LATENCY / 2).await;
        let mut rig = self.rig.lock().unwrap();
        rig.polls += 1;
        if let Some((n, _)) = &rig.faults.hinge_poll
            && *n == rig.polls
        {
            let (_, fault) = rig.faults.hinge_poll.take().unwrap();
            if matches!(fault, DeviceFault::Recovered(_)) {
                // Reset and re-home, as the driver does: the move is lost, at rest at 0.
                rig.ramp = Ramp::at_rest(0.0);
            }
            return Err(fault);
        }
        let ramp = rig.ramp;
        Ok(HingeReading {
            at,
            position_rad: ramp.position(at),
            settled: at.saturating_duration_since(ramp.start).as_secs_f64() >= ramp.duration(),
        })
    }

    fn ramp_limits(&self) -> (f64, f64) {
        (self.v, self.a)
    }

    fn max_velocity(&self) -> f64 {
        MAX_VELOCITY
    }

    async fn halt(&mut self) -> Result<(), DeviceFault> {
        tokio::time::sleep(CAN_LATENCY).await;
        let mut rig = self.rig.lock().unwrap();
        let here = rig.ramp.position(Instant::now());
        rig.ramp = Ramp::at_rest(here);
        rig.halts += 1;
        Ok(())
    }
}

pub(crate) struct TestScanner {
    rig: Shared,
    field: ScanField,
    next: Instant,
}

impl TestScanner {
    fn period(&self) -> Duration {
        Duration::from_nanos(plan::scan_period_ns(&self.field, plan::MIRROR_TURN_NS))
    }
}

/// The true pitch in hundredths of a degree, offset to stay positive.
fn encode_pitch(rad: f64) -> u16 {
    (rad.to_degrees() * 100.0 + 30_000.0).round() as u16
}

fn decode_pitch(v: u16) -> f64 {
    ((f64::from(v) - 30_000.0) / 100.0).to_radians()
}

impl ScannerDevice for TestScanner {
    fn info(&self) -> ScannerInfo {
        ScannerInfo {
            type_string: "LMS291;S05 test double".into(),
            field: self.field,
            units: RangeUnit::Millimetre,
            measuring_mode: 0,
            baud: 500_000,
            interlaced: false,
            mirror_turn_ns: plan::MIRROR_TURN_NS,
        }
    }

    async fn start_streaming(&mut self) -> Result<(), DeviceFault> {
        let period = self.period();
        while self.next < Instant::now() {
            self.next += period;
        }
        Ok(())
    }

    async fn next_event(&mut self) -> Result<ScannerEvent, DeviceFault> {
        // Cancel-safe: nothing changes until the sleep has completed.
        tokio::time::sleep_until(self.next + TRANSMIT).await;
        let acquired = self.next;
        self.next += self.period();
        let mut rig = self.rig.lock().unwrap();
        rig.scans += 1;
        if rig.faults.scanner_reinit == Some(rig.scans) {
            rig.faults.scanner_reinit = None;
            drop(rig);
            // Re-initialising takes a while: a second of silence.
            self.next += Duration::from_secs(1);
            return Ok(ScannerEvent::Reinitialised {
                reason: "power-on string received".into(),
            });
        }
        let mut ranges = vec![1000u16; usize::from(self.field.count)];
        ranges[0] = encode_pitch(rig.ramp.position(acquired));
        Ok(ScannerEvent::Scan(Scan {
            received: acquired + TRANSMIT,
            acquired,
            field: self.field,
            units: RangeUnit::Millimetre,
            partial: None,
            status: 0,
            counters: None,
            ranges,
        }))
    }

    async fn stop_streaming(&mut self) -> Result<(), DeviceFault> {
        Ok(())
    }
}

pub(crate) fn rig(faults: Faults) -> Shared {
    Arc::new(Mutex::new(Rig {
        ramp: Ramp::at_rest(0.0),
        polls: 0,
        halts: 0,
        scans: 0,
        faults,
    }))
}

pub(crate) fn settings(strategy: Strategy, from: f64, to: f64, step: f64) -> CaptureSettings {
    CaptureSettings {
        strategy,
        pitch_from_rad: deg(from),
        pitch_to_rad: deg(to),
        pitch_step_rad: deg(step),
    }
}

pub(crate) fn capturer(
    rig: &Shared,
    field: ScanField,
    settings: CaptureSettings,
) -> Capturer<TestScanner, TestHinge> {
    let scanner = TestScanner {
        rig: Arc::clone(rig),
        field,
        next: Instant::now(),
    };
    let hinge = TestHinge {
        rig: Arc::clone(rig),
        v: 1.0,
        a: 4.0,
    };
    Capturer::new(
        scanner,
        hinge,
        CaptureOptions::new(settings),
        Instant::now(),
    )
}

pub(crate) fn corpus(dir: &Path, c: &Capturer<TestScanner, TestHinge>) -> Corpus {
    corpus_with(dir, c, StoreOptions::default())
}

pub(crate) fn corpus_with(
    dir: &Path,
    c: &Capturer<TestScanner, TestHinge>,
    options: StoreOptions,
) -> Corpus {
    let info = CorpusInfo::new(
        "test",
        c.scanner().info(),
        c.hinge().info(),
        c.options().settings,
        Calibration::default(),
    );
    Corpus::open_or_create(dir, &info, options).unwrap()
}

/// A corpus in `dir`, synced every 4 scans, on a card that fails the first fsync with `error`
/// (as a full one does) and then recovers.
pub(crate) fn corpus_failing_first_fsync(
    dir: &Path,
    c: &Capturer<TestScanner, TestHinge>,
    error: &'static str,
) -> Corpus {
    let syncs = AtomicU32::new(0);
    corpus_with(
        dir,
        c,
        StoreOptions {
            sync_every_scans: 4,
        },
    )
    .with_sync_hook(move |_| {
        if syncs.fetch_add(1, Ordering::SeqCst) == 0 {
            Err(io::Error::other(error))
        } else {
            Ok(())
        }
    })
}

pub(crate) fn read(path: &Path) -> Scene {
    read_scene(std::fs::File::open(path).unwrap()).unwrap()
}

fn no_progress() -> impl FnMut(Progress) + Send {
    |_| {}
}

// ---------------------------------------------------------------------------------------------
// Engine

#[tokio::test(start_paused = true)]
async fn step_and_scan_gives_each_scan_its_exact_pitch() {
    let dir = tempfile::tempdir().unwrap();
    let rig = rig(Faults::default());
    let s = settings(Strategy::StepAndScan, -1.0, 1.0, 0.5);
    let mut c = capturer(&rig, ScanField::variant(100, 25).unwrap(), s);
    let corpus = corpus(dir.path(), &c);
    let (_tx, mut stop) = watch::channel(false);
    let mut seen = Vec::new();
    let report = c
        .capture_scene(&corpus, &mut stop, &mut |p: Progress| seen.push(p.scans))
        .await
        .unwrap();
    assert_eq!(report.outcome, SceneOutcome::Complete);
    assert_eq!(report.scans, 5);
    assert_eq!(seen, vec![1, 2, 3, 4, 5]);
    let scene = read(&report.path);
    assert!(scene.is_complete());
    for (scan, want) in scene.scans.iter().zip([-1.0, -0.5, 0.0, 0.5, 1.0]) {
        assert!((scan.pitch_rad.to_degrees() - want).abs() < 1e-9);
        // The scanner saw the hinge at rest at that pitch for the whole scan.
        assert!((decode_pitch(scan.ranges[0]).to_degrees() - want).abs() < 0.006);
        assert_eq!(scan.pitch_samples.len(), 1);
        assert_eq!(scan.ranges.len(), 401);
    }
}

#[tokio::test(start_paused = true)]
async fn continuous_sweep_interpolates_the_true_pitch() {
    let dir = tempfile::tempdir().unwrap();
    let rig = rig(Faults::default());
    let s = settings(Strategy::ContinuousSweep, -3.0, 3.0, 0.33);
    let mut c = capturer(&rig, ScanField::variant(100, 100).unwrap(), s);
    let corpus = corpus(dir.path(), &c);
    let (_tx, mut stop) = watch::channel(false);
    let report = c
        .capture_scene(&corpus, &mut stop, &mut no_progress())
        .await
        .unwrap();
    assert_eq!(report.outcome, SceneOutcome::Complete);
    let scene = read(&report.path);
    assert!(scene.is_complete());
    // 6° at 0.33° per scan, at full speed all the way (the ramps lie outside the range).
    let n = scene.scans.len();
    assert!((18..=19).contains(&n), "{n} scans");
    for w in scene.scans.windows(2) {
        let d = (w[1].pitch_rad - w[0].pitch_rad).to_degrees();
        assert!((d - 0.33).abs() < 0.01, "spacing {d}°");
    }
    assert_eq!(report.wide_brackets, 0);
    let mut last = f64::NEG_INFINITY;
    for scan in &scene.scans {
        let truth = decode_pitch(scan.ranges[0]);
        assert!(
            (scan.pitch_rad - truth).abs().to_degrees() < 0.006,
            "pitch {} vs truth {}",
            scan.pitch_rad.to_degrees(),
            truth.to_degrees()
        );
        assert!(scan.pitch_rad >= last, "pitches go one way");
        last = scan.pitch_rad;
        let first = scan.pitch_samples.first().unwrap().monotonic_ns;
        let after = scan.pitch_samples.last().unwrap().monotonic_ns;
        assert!(first <= scan.acquired_monotonic_ns - plan::MIRROR_TURN_NS);
        assert!(after >= scan.acquired_monotonic_ns);
    }
    let first = scene.scans[0].pitch_rad.to_degrees();
    assert!((-3.0 - 1e-6..-2.67).contains(&first), "{first}");
    assert!(last.to_degrees() > 2.67 && last.to_degrees() < 3.0 + 1e-6);
}

#[tokio::test(start_paused = true)]
async fn a_recovered_hinge_fault_mid_move_is_retried() {
    let dir = tempfile::tempdir().unwrap();
    let rig = rig(Faults {
        hinge_poll: Some((40, DeviceFault::Recovered("hinge in ERROR".into()))),
        ..Faults::default()
    });
    let s = settings(Strategy::StepAndScan, -2.0, 2.0, 1.0);
    let mut c = capturer(&rig, ScanField::variant(100, 100).unwrap(), s);
    let corpus = corpus(dir.path(), &c);
    let (_tx, mut stop) = watch::channel(false);
    let report = c
        .capture_scene(&corpus, &mut stop, &mut no_progress())
        .await
        .unwrap();
    assert_eq!(report.outcome, SceneOutcome::Complete);
    assert!(
        rig.lock().unwrap().faults.hinge_poll.is_none(),
        "fault was injected"
    );
    let scene = read(&report.path);
    for (scan, want) in scene.scans.iter().zip([-2.0, -1.0, 0.0, 1.0, 2.0]) {
        assert!((decode_pitch(scan.ranges[0]).to_degrees() - want).abs() < 0.006);
    }
}

/// A sweep from -5° to 5° whose hinge reports an E-stop at its 120th poll, mid-sweep.
pub(crate) fn estop_at_the_120th_poll() -> Capturer<TestScanner, TestHinge> {
    let rig = rig(Faults {
        hinge_poll: Some((
            120,
            DeviceFault::Fatal("E-stop: motor voltage below minimum".into()),
        )),
        ..Faults::default()
    });
    let s = settings(Strategy::ContinuousSweep, -5.0, 5.0, 0.33);
    capturer(&rig, ScanField::variant(100, 100).unwrap(), s)
}

#[tokio::test(start_paused = true)]
async fn an_estop_ends_the_capture_with_the_scene_closed() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = estop_at_the_120th_poll();
    let corpus = corpus(dir.path(), &c);
    let (_tx, mut stop) = watch::channel(false);
    let err = c
        .capture_scene(&corpus, &mut stop, &mut no_progress())
        .await
        .unwrap_err();
    assert!(
        matches!(err, CaptureError::Hinge(DeviceFault::Fatal(_))),
        "{err}"
    );
    assert!(err.to_string().contains("E-stop"), "{err}");
    let files: Vec<_> = std::fs::read_dir(dir.path().join("scenes"))
        .unwrap()
        .collect();
    assert_eq!(files.len(), 1);
    let scene = read(&files[0].as_ref().unwrap().path());
    assert!(scene.footer.is_some(), "closed, not left partial");
    assert!(!scene.is_complete());
    assert!(matches!(
        scene.footer.unwrap().outcome,
        SceneOutcome::Interrupted { reason } if reason.contains("E-stop")
    ));
    // The engine says which scene the failure closed, for the service's status.
    let closed = c.failed_scene().unwrap();
    assert_eq!(closed.path, files[0].as_ref().unwrap().path());
    assert_eq!(closed.scans as usize, scene.scans.len());
    assert!(
        matches!(&closed.outcome, SceneOutcome::Interrupted { reason } if reason.contains("E-stop"))
    );
}

#[tokio::test(start_paused = true)]
async fn an_estop_stays_the_error_when_the_scene_cannot_be_closed_either() {
    // The E-stop is what makes the service exit for systemd to restart it; a card that fails
    // the close's fsync as well must not turn it into a store error the service goes on after.
    let dir = tempfile::tempdir().unwrap();
    let mut c = estop_at_the_120th_poll();
    let corpus = corpus_with(
        dir.path(),
        &c,
        StoreOptions {
            sync_every_scans: 0,
        },
    )
    .with_sync_hook(|_| Err(io::Error::other("I/O error from the card")));
    let (_tx, mut stop) = watch::channel(false);
    let err = c
        .capture_scene(&corpus, &mut stop, &mut no_progress())
        .await
        .unwrap_err();
    assert!(
        matches!(err, CaptureError::Hinge(DeviceFault::Fatal(_))),
        "{err}"
    );
    let names: Vec<String> = std::fs::read_dir(dir.path().join("scenes"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["000000.scan.partial"], "left for recovery");
}

#[tokio::test(start_paused = true)]
async fn a_scanner_power_cycle_mid_sweep_interrupts_the_scene() {
    let dir = tempfile::tempdir().unwrap();
    let rig = rig(Faults {
        scanner_reinit: Some(35),
        ..Faults::default()
    });
    let s = settings(Strategy::ContinuousSweep, -3.0, 3.0, 0.33);
    let mut c = capturer(&rig, ScanField::variant(100, 100).unwrap(), s);
    let corpus = corpus(dir.path(), &c);
    let (_tx, mut stop) = watch::channel(false);
    let report = c
        .capture_scene(&corpus, &mut stop, &mut no_progress())
        .await
        .unwrap();
    let SceneOutcome::Interrupted { reason } = &report.outcome else {
        panic!("{:?}", report.outcome)
    };
    assert!(reason.contains("re-initialised"), "{reason}");
    let scene = read(&report.path);
    assert_eq!(scene.scans.len() as u32, report.scans);
    assert!(report.scans > 0);
    // The next scene, after the scanner is back, is whole.
    let report = c
        .capture_scene(&corpus, &mut stop, &mut no_progress())
        .await
        .unwrap();
    assert_eq!(report.outcome, SceneOutcome::Complete);
    assert_eq!(read(&report.path).header.scene, 1);
}

#[tokio::test(start_paused = true)]
async fn a_scanner_power_cycle_during_step_and_scan_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let rig = rig(Faults {
        scanner_reinit: Some(60),
        ..Faults::default()
    });
    let s = settings(Strategy::StepAndScan, -2.0, 2.0, 0.5);
    let mut c = capturer(&rig, ScanField::variant(100, 100).unwrap(), s);
    let corpus = corpus(dir.path(), &c);
    let (_tx, mut stop) = watch::channel(false);
    let report = c
        .capture_scene(&corpus, &mut stop, &mut no_progress())
        .await
        .unwrap();
    assert!(
        rig.lock().unwrap().faults.scanner_reinit.is_none(),
        "fault was injected"
    );
    assert_eq!(report.outcome, SceneOutcome::Complete);
    assert_eq!(report.scans, 9);
}

#[tokio::test(start_paused = true)]
async fn a_stop_request_finishes_the_scan_in_flight_and_closes_the_scene() {
    let dir = tempfile::tempdir().unwrap();
    let rig = rig(Faults::default());
    let s = settings(Strategy::ContinuousSweep, -5.0, 5.0, 0.33);
    let mut c = capturer(&rig, ScanField::variant(100, 100).unwrap(), s);
    let corpus = corpus(dir.path(), &c);
    let (tx, mut stop) = watch::channel(false);
    let mut progress = move |p: Progress| {
        if p.scans == 7 {
            tx.send_replace(true);
        }
    };
    let report = c
        .capture_scene(&corpus, &mut stop, &mut progress)
        .await
        .unwrap();
    assert_eq!(
        report.outcome,
        SceneOutcome::Interrupted {
            reason: "stopped by request".into()
        }
    );
    assert_eq!(
        report.scans, 8,
        "the scan in flight is written, then the scene closed"
    );
    assert_eq!(read(&report.path).scans.len(), 8);
    // Parking brings the hinge to rest at 0.
    c.park().await.unwrap();
    let r = c.hinge().rig.lock().unwrap().ramp;
    assert_eq!(r.to, 0.0);
}

/// A park whose hinge driver recovers the module mid-move (a reset after four unanswered
/// requests: the move is lost) moves again, as a capture's moves do, instead of failing a
/// capture whose scenes are all done.
#[tokio::test(start_paused = true)]
async fn a_recovered_hinge_fault_while_parking_is_retried() {
    let rig = rig(Faults::default());
    let s = settings(Strategy::StepAndScan, -5.0, 5.0, 1.0);
    let c = capturer(&rig, ScanField::variant(100, 100).unwrap(), s);
    let mut options = c.options().clone();
    options.park_rad = deg(5.0);
    let (scanner, hinge) = c.into_devices();
    let mut c = Capturer::new(scanner, hinge, options, Instant::now());
    {
        let mut r = rig.lock().unwrap();
        r.ramp = Ramp::at_rest(deg(-10.0));
        // The fifth poll from now: the park's first (for its time budget), then mid-move.
        let n = r.polls + 5;
        r.faults.hinge_poll = Some((n, DeviceFault::Recovered("no answer".into())));
    }
    c.park().await.unwrap();
    let r = rig.lock().unwrap();
    assert!(r.faults.hinge_poll.is_none(), "fault was injected");
    assert_eq!(r.ramp.to, deg(5.0));
    assert_eq!(r.ramp.position(Instant::now()), deg(5.0));
}

#[tokio::test(start_paused = true)]
async fn parking_at_an_impossible_pitch_gives_up_instead_of_panicking() {
    for park in [f64::NAN, 1e300] {
        let rig = rig(Faults::default());
        let s = settings(Strategy::StepAndScan, -5.0, 5.0, 1.0);
        let mut c = capturer(&rig, ScanField::variant(100, 100).unwrap(), s);
        let mut options = c.options().clone();
        options.park_rad = park;
        let (scanner, hinge) = c.into_devices();
        c = Capturer::new(scanner, hinge, options, Instant::now());
        let t0 = Instant::now();
        let e = c.park().await.unwrap_err();
        assert!(matches!(e, CaptureError::ParkTimeout { .. }), "{park}: {e}");
        assert!(
            t0.elapsed() <= plan::MAX_MOVE_BUDGET + Duration::from_secs(1),
            "{park}"
        );
        // Still moving when it gave up: halted, not left running.
        assert_eq!(c.hinge().rig.lock().unwrap().halts, 1, "{park}");
    }
}

#[tokio::test(start_paused = true)]
async fn a_range_outside_the_hinge_limits_is_refused_before_any_file() {
    let dir = tempfile::tempdir().unwrap();
    let rig = rig(Faults::default());
    let s = settings(Strategy::StepAndScan, -10.0, 95.0, 1.0);
    let mut c = capturer(&rig, ScanField::variant(100, 100).unwrap(), s);
    let corpus = corpus(dir.path(), &c);
    let (_tx, mut stop) = watch::channel(false);
    let err = c
        .capture_scene(&corpus, &mut stop, &mut no_progress())
        .await
        .unwrap_err();
    assert!(
        err.to_string().contains("outside the hinge's limits"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_dir(dir.path().join("scenes"))
            .unwrap()
            .count(),
        0
    );
}

#[tokio::test(start_paused = true)]
async fn a_sweep_step_faster_than_the_hinge_goes_is_refused_naming_the_largest_it_can_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let rig = rig(Faults::default());
    // 1.5° per 13.32 ms is 112.6°/s; the hinge goes at most 85.9°/s, which sweeps
    // 85.9°/s × 13.32 ms = 1.1447° per scan.
    let s = settings(Strategy::ContinuousSweep, -3.0, 3.0, 1.5);
    let mut c = capturer(&rig, ScanField::variant(100, 100).unwrap(), s);
    let corpus = corpus(dir.path(), &c);
    let (_tx, mut stop) = watch::channel(false);
    let err = c
        .capture_scene(&corpus, &mut stop, &mut no_progress())
        .await
        .unwrap_err();
    assert!(matches!(err, CaptureError::SweepTooFast { .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.starts_with(
            "pitch step 1.50° sweeps the hinge at 112.6°/s (a scan every 13.32 ms), \
             beyond its maximum velocity 85.9°/s; the largest step it can sweep at this scan \
             rate is 1.14°: lower --pitch-step (capture.pitch_step_deg)"
        ),
        "{msg}"
    );
    assert_eq!(
        std::fs::read_dir(dir.path().join("scenes"))
            .unwrap()
            .count(),
        0
    );
    assert_eq!(
        c.hinge().rig.lock().unwrap().polls,
        0,
        "the hinge never moved"
    );
    // The largest step it names is swept; step-and-scan has no such limit; and at 0.25° a
    // scan takes four turns, so the same step is a quarter of the speed.
    let at = |strategy, step, res| {
        capturer(
            &rig,
            ScanField::variant(100, res).unwrap(),
            settings(strategy, -3.0, 3.0, step),
        )
        .check()
        .map(|_| ())
    };
    assert!(at(Strategy::ContinuousSweep, 1.14, 100).is_ok());
    assert!(at(Strategy::StepAndScan, 1.5, 100).is_ok());
    assert!(at(Strategy::ContinuousSweep, 1.5, 25).is_ok());
}

#[tokio::test(start_paused = true)]
async fn a_sweep_expects_the_scans_every_complete_sweep_gets() {
    let dir = tempfile::tempdir().unwrap();
    let rig = rig(Faults::default());
    let expected = |strategy, from, to, step| {
        capturer(
            &rig,
            ScanField::variant(100, 100).unwrap(),
            settings(strategy, from, to, step),
        )
        .expected_scans()
        .unwrap()
    };
    // Step-and-scan: one scan at each of the 19 pitches -3, -2.67, ..., 2.94.
    assert_eq!(expected(Strategy::StepAndScan, -3.0, 3.0, 0.33), 19);
    // A sweep: 6° / 0.33° = 18.2 steps hold 18 scans a step apart, 19 only when the first
    // lands within 0.06° of -3°; 60° / 1° hold 60, 61 only when one lands exactly on -30°.
    assert_eq!(expected(Strategy::ContinuousSweep, -3.0, 3.0, 0.33), 18);
    assert_eq!(expected(Strategy::ContinuousSweep, -30.0, 30.0, 1.0), 60);
    let s = settings(Strategy::ContinuousSweep, -3.0, 3.0, 0.33);
    let mut c = capturer(&rig, ScanField::variant(100, 100).unwrap(), s);
    let corpus = corpus(dir.path(), &c);
    let (_tx, mut stop) = watch::channel(false);
    let mut seen = Vec::new();
    let report = c
        .capture_scene(&corpus, &mut stop, &mut |p: Progress| {
            seen.push((p.scans, p.expected))
        })
        .await
        .unwrap();
    assert_eq!(report.outcome, SceneOutcome::Complete);
    // The progress ends at the scene's count, never beyond what it expects.
    assert!(seen.iter().all(|(n, e)| n <= e), "{seen:?}");
    assert_eq!(seen.last(), Some(&(report.scans, report.scans)), "{seen:?}");
}

/// A sweep's scans: every one written, in order, each at its true pitch.
fn assert_whole_sweep(scene: &Scene, scans: u32) {
    assert_eq!(scene.scans.len() as u32, scans);
    for (k, scan) in scene.scans.iter().enumerate() {
        assert_eq!(scan.sequence as usize, k);
        let truth = decode_pitch(scan.ranges[0]);
        assert!((scan.pitch_rad - truth).abs().to_degrees() < 0.006);
    }
    for w in scene.scans.windows(2) {
        let d = (w[1].pitch_rad - w[0].pitch_rad).to_degrees();
        assert!((d - 0.33).abs() < 0.01, "spacing {d}°");
    }
}

#[tokio::test(start_paused = true)]
async fn a_hanging_fsync_does_not_hold_up_the_capture() {
    let dir = tempfile::tempdir().unwrap();
    let rig = rig(Faults::default());
    let s = settings(Strategy::ContinuousSweep, -3.0, 3.0, 0.33);
    let mut c = capturer(&rig, ScanField::variant(100, 100).unwrap(), s);
    // The first fsync (after scan 4) hangs, as on a slow SD card, until the engine has written
    // eight more scans. The engine runs on one thread, as in the service: if the fsync ran on
    // it, those scans could never come (the wait below gives up after 20 s only so that such
    // a failure ends).
    let (entered_tx, entered_rx) = mpsc::channel::<()>();
    let (release_tx, release_rx) = mpsc::channel::<()>();
    let release_rx = Mutex::new(release_rx);
    let released = Arc::new(AtomicBool::new(false));
    let syncs = Arc::new(AtomicU32::new(0));
    let (hook_released, hook_syncs) = (Arc::clone(&released), Arc::clone(&syncs));
    let corpus = corpus_with(
        dir.path(),
        &c,
        StoreOptions {
            sync_every_scans: 4,
        },
    )
    .with_sync_hook(move |_| {
        if hook_syncs.fetch_add(1, Ordering::SeqCst) == 0 {
            entered_tx.send(()).unwrap();
            let r = release_rx
                .lock()
                .unwrap()
                .recv_timeout(Duration::from_secs(20));
            hook_released.store(r.is_ok(), Ordering::SeqCst);
        }
        Ok(())
    });
    let mut during = 0;
    let mut progress = move |p: Progress| {
        if p.scans == 4 {
            // The sync is under way: wait until it hangs.
            entered_rx.recv_timeout(Duration::from_secs(20)).unwrap();
        } else if p.scans > 4 && during < 8 {
            during += 1;
            if during == 8 {
                release_tx.send(()).unwrap();
            }
        }
    };
    let (_tx, mut stop) = watch::channel(false);
    let report = c
        .capture_scene(&corpus, &mut stop, &mut progress)
        .await
        .unwrap();
    assert!(
        released.load(Ordering::SeqCst),
        "the scans written while the fsync hung released it"
    );
    assert_eq!(report.outcome, SceneOutcome::Complete);
    assert!((18..=19).contains(&report.scans), "{} scans", report.scans);
    assert_eq!(report.missing_scans, 0);
    assert_eq!(report.wide_brackets, 0, "the hinge was polled meanwhile");
    // Synced again at the close, and nothing written meanwhile lost.
    assert!(syncs.load(Ordering::SeqCst) >= 2);
    let scene = read(&report.path);
    assert!(scene.is_complete());
    assert_whole_sweep(&scene, report.scans);
}

#[tokio::test(start_paused = true)]
async fn a_failed_fsync_fails_the_capture_and_leaves_the_scene_for_recovery() {
    let dir = tempfile::tempdir().unwrap();
    let rig = rig(Faults::default());
    let s = settings(Strategy::ContinuousSweep, -3.0, 3.0, 0.33);
    let mut c = capturer(&rig, ScanField::variant(100, 100).unwrap(), s);
    let corpus = corpus_failing_first_fsync(dir.path(), &c, "I/O error from the card");
    let (_tx, mut stop) = watch::channel(false);
    let err = c
        .capture_scene(&corpus, &mut stop, &mut no_progress())
        .await
        .unwrap_err();
    assert!(matches!(err, CaptureError::Store(_)), "{err}");
    let partial = dir.path().join("scenes/000000.scan.partial");
    let text = err.to_string();
    assert!(text.contains(&partial.display().to_string()), "{text}");
    assert!(text.contains("I/O error from the card"), "{text}");
    // Not closed: no footer, no `.scan` name, for recovery to close as interrupted.
    let names: Vec<_> = std::fs::read_dir(dir.path().join("scenes"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(names, ["000000.scan.partial"]);
    let left = read(&partial);
    assert!(left.footer.is_none());
    let kept = left.scans.len() as u32;
    assert!(kept >= 4, "{kept} scans");
    for (k, scan) in left.scans.iter().enumerate() {
        assert_eq!(scan.sequence as usize, k);
    }
    assert_eq!(
        corpus.recover().unwrap(),
        [Recovered::Closed {
            path: dir.path().join("scenes/000000.scan"),
            scans: kept
        }]
    );
}

#[test]
fn a_hinge_error_that_names_the_hinge_is_not_prefixed_again() {
    let fatal = |m: &str| CaptureError::Hinge(DeviceFault::Fatal(m.into())).to_string();
    assert_eq!(
        fatal("hinge: /dev/pts/0: the device was disconnected"),
        "hinge: /dev/pts/0: the device was disconnected"
    );
    assert_eq!(
        fatal("hinge module 11 on slcan:/dev/canable@500k: E-stop"),
        "hinge module 11 on slcan:/dev/canable@500k: E-stop"
    );
    assert_eq!(
        fatal("E-stop: motor voltage below minimum"),
        "hinge: E-stop: motor voltage below minimum"
    );
}
