//! Hardware in the loop: the real `tiltscand` binary against `tiltscan-sim serve` over
//! pseudo-terminals, as it would run against the robot.
//!
//! Kept short in real time: 1° variants where 0.25° is not the point, a few degrees of pitch,
//! 500000 baud.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde_json::Value;
use tiltscan_daemon::capture::plan;
use tiltscan_daemon::store::{Corpus, Recovered, StoreOptions};
use tiltscan_protocol::corpus::CorpusInfo;
use tiltscan_protocol::scene::{Scene, SceneOutcome, Strategy, read_scene};
use tiltscan_protocol::sick::{MeasuringMode, Range, Units};
use tiltscan_sim::world::{Ray, World};

const WORLD: &str = "two_boxes_balloon.toml";
const MODULE: &str = "11";

fn world_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures/worlds")
        .join(WORLD)
}

/// The `tiltscand` binary, built (once per test run) next to this crate's own binaries.
fn tiltscand() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        // Built in the profile of this test binary (`cargo test --release` looks in release/).
        let sim = Path::new(env!("CARGO_BIN_EXE_tiltscan-sim"));
        let release = sim.parent().and_then(Path::file_name) == Some("release".as_ref());
        let status = Command::new(env!("CARGO"))
            .args(["build", "-p", "tiltscan-daemon", "--bin", "tiltscand"])
            .args(release.then_some("--release"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .status()
            .unwrap();
        assert!(status.success(), "building tiltscand failed");
        Path::new(env!("CARGO_BIN_EXE_tiltscan-sim")).with_file_name("tiltscand")
    })
}

/// A running `tiltscan-sim serve`, killed when dropped.
struct Sim {
    child: Child,
    lms: String,
    can: String,
}

impl Sim {
    fn start(seed: u64, extra: &[&str]) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_tiltscan-sim"))
            .arg("serve")
            .arg("--world")
            .arg(world_path())
            .args(["--seed", &seed.to_string(), "--module-id", MODULE])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let hello: Value =
            serde_json::from_str(&line).unwrap_or_else(|e| panic!("serve printed {line:?}: {e}"));
        let lms = hello["lms"].as_str().unwrap_or_else(|| {
            panic!("tiltscan-sim serve printed {line:?}: it serves no LMS291 in this build")
        });
        Self {
            lms: lms.to_owned(),
            child,
            can: format!("slcan:{}@500k", hello["can"].as_str().unwrap()),
        }
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn capture(sim: &Sim, out: &Path, args: &[&str]) -> Output {
    Command::new(tiltscand())
        .args(["capture", "--lms", &sim.lms, "--can", &sim.can])
        .args(["--module-id", MODULE, "--out"])
        .arg(out)
        .args(args)
        .output()
        .unwrap()
}

fn scenes(corpus: &Path) -> Vec<(PathBuf, Scene)> {
    let Ok(dir) = std::fs::read_dir(corpus.join("scenes")) else {
        return Vec::new();
    };
    let mut paths: Vec<PathBuf> = dir.map(|e| e.unwrap().path()).collect();
    paths.sort();
    paths
        .into_iter()
        .map(|p| {
            let s = read_scene(std::fs::File::open(&p).unwrap())
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            (p, s)
        })
        .collect()
}

fn complete(corpus: &Path) -> Vec<Scene> {
    scenes(corpus)
        .into_iter()
        .filter(|(_, s)| s.is_complete())
        .map(|(_, s)| s)
        .collect()
}

fn assert_ok(out: &Output) {
    assert!(
        out.status.success(),
        "tiltscand failed ({}): {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The measured ranges against the world's: the pitch of each mirror turn interpolated from the
/// saved hinge samples (a sweep) or the scan's exact pitch (step-and-scan), each beam cast into
/// the same world instance the simulator measures. Returns the fraction of echoes within 5 σ
/// (50 mm) of the truth and the median error (both beyond the pitch-timing slack).
fn compare_with_truth(scene: &Scene, seed: u64) -> (f64, f64) {
    let world = World::load(world_path()).unwrap().instantiate(seed);
    let h = &scene.header;
    let mode = MeasuringMode::from_code(h.scanner.measuring_mode);
    let units = match h.scanner.units {
        tiltscan_protocol::scene::RangeUnit::Millimetre => Units::Millimetres,
        tiltscan_protocol::scene::RangeUnit::Centimetre => Units::Centimetres,
    };
    let pitch_slack = match h.capture.strategy {
        Strategy::ContinuousSweep => 0.05_f64.to_radians(),
        Strategy::StepAndScan => 0.01_f64.to_radians(),
    };
    let mut errors = Vec::new();
    for scan in &scene.scans {
        for (i, &raw) in scan.ranges.iter().enumerate() {
            let i = u16::try_from(i).unwrap();
            let Ok(m) = mode.decode_value(raw) else {
                continue;
            };
            let Range::Distance(_) = m.range else {
                continue;
            };
            let Some(measured) = m.range.metres(units) else {
                continue;
            };
            let pitch = if h.capture.strategy == Strategy::ContinuousSweep {
                let t = scan.value_time_ns(i, h.scanner.mirror_turn_ns);
                plan::interpolate(&scan.pitch_samples, t, t)
                    .map_or(scan.pitch_rad, |ip| ip.pitch_rad)
            } else {
                scan.pitch_rad
            };
            // A range is right when it is within the noise of the truth at a pitch within the
            // timing uncertainty: at grazing incidence (the floor far ahead) a 0.05° pitch
            // error alone moves the range by centimetres.
            let truth: Vec<f64> = [-pitch_slack, 0.0, pitch_slack]
                .iter()
                .filter_map(|d| {
                    let r = h.calibration.ray(pitch + d, scan.field.angle_rad(i));
                    world
                        .cast(&Ray::new(r.origin.into(), r.direction.into()))
                        .map(|hit| hit.distance)
                })
                .collect();
            if truth.len() < 3 {
                continue;
            }
            let (lo, hi) = truth
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &t| {
                    (a.min(t), b.max(t))
                });
            errors.push((lo - measured).max(measured - hi).max(0.0));
        }
    }
    assert!(errors.len() > 100, "too few echoes: {}", errors.len());
    errors.sort_by(f64::total_cmp);
    let within = errors.iter().filter(|&&e| e < 0.05).count() as f64 / errors.len() as f64;
    (within, errors[errors.len() / 2])
}

fn check_scenes(corpus: &Path, seed: u64, n: usize, from: f64, to: f64, step: f64) {
    let done = complete(corpus);
    assert_eq!(done.len(), n, "complete scenes");
    let expected = plan::step_pitches(from.to_radians(), to.to_radians(), step.to_radians())
        .unwrap()
        .len();
    for scene in &done {
        let count = scene.scans.len();
        match scene.header.capture.strategy {
            Strategy::StepAndScan => assert_eq!(count, expected),
            // Evenly spaced at full speed across the range: one scan per step, give or take the
            // phase of the first, less any the pty lost on a busy machine.
            Strategy::ContinuousSweep => {
                assert!(
                    count + 6 >= expected && count <= expected + 1,
                    "{count} vs {expected}"
                )
            }
        }
        let pitches: Vec<f64> = scene
            .scans
            .iter()
            .map(|s| s.pitch_rad.to_degrees())
            .collect();
        let (first, last) = (pitches[0], pitches[count - 1]);
        let slack = 3.0 * step;
        assert!(
            first >= from - 0.01 && first < from + slack,
            "first pitch {first}"
        );
        assert!(last <= to + 0.01 && last > to - slack, "last pitch {last}");
        assert!(
            pitches.windows(2).all(|w| w[1] > w[0]),
            "pitches rise: {pitches:?}"
        );
        let (within, median) = compare_with_truth(scene, seed);
        assert!(within > 0.95, "only {within} of the echoes within 50 mm");
        assert!(median < 0.015, "median error {median} m");
    }
}

#[test]
fn three_scenes_with_each_strategy() {
    let _real_time = crate::real_time_blocking();
    let seed = 7;
    let sim = Sim::start(seed, &[]);
    let dir = tempfile::tempdir().unwrap();
    let sweep = dir.path().join("sweep");
    let out = capture(
        &sim,
        &sweep,
        &[
            "--scenes",
            "3",
            "--strategy",
            "sweep",
            "--pitch-from",
            "-4",
            "--pitch-to",
            "4",
        ],
    );
    assert_ok(&out);
    assert_eq!(String::from_utf8_lossy(&out.stdout).lines().count(), 3);
    check_scenes(&sweep, seed, 3, -4.0, 4.0, 0.33);
    let step = dir.path().join("step");
    let out = capture(
        &sim,
        &step,
        &[
            "--scenes",
            "3",
            "--strategy",
            "step",
            "--pitch-from",
            "-2",
            "--pitch-to",
            "2",
            "--pitch-step",
            "1",
            "--variant",
            "100:1",
        ],
    );
    assert_ok(&out);
    check_scenes(&step, seed, 3, -2.0, 2.0, 1.0);
}

#[test]
fn the_probe_finds_both_devices() {
    let _real_time = crate::real_time_blocking();
    let sim = Sim::start(1, &["--lms-baud", "19200"]);
    let out = Command::new(tiltscand())
        .args([
            "probe",
            "--json",
            "--lms",
            &sim.lms,
            "--can",
            &sim.can,
            "--module-id",
            MODULE,
        ])
        .output()
        .unwrap();
    assert_ok(&out);
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["scanner"]["type"].as_str().unwrap().starts_with("LMS291"));
    assert_eq!(v["scanner"]["found_at_baud"], 19_200);
    assert_eq!(v["scanner"]["baud"], 500_000);
    assert_eq!(v["scanner"]["variant"]["resolution_centideg"], 25);
    assert_eq!(v["hinge"]["module_id"], 11);
    assert!(v["hinge"]["state"].as_str().unwrap().contains("HOME_OK"));
    assert!(v["hinge"]["max_deg"].as_f64().unwrap() > 30.0);
    assert_eq!(v["scanner"]["status_byte"], 0x10);
    assert_eq!(v["scanner"]["conditions"], serde_json::json!([]));
    assert_eq!(v["scanner"]["ok"], true);
}

#[test]
fn the_probe_names_what_the_scanners_status_byte_reports() {
    let _real_time = crate::real_time_blocking();
    // A warning and a polluted front screen.
    let sim = Sim::start(2, &["--fault", "lms:status=92"]);
    let probe = |json: bool| {
        let out = Command::new(tiltscand())
            .arg("probe")
            .args(json.then_some("--json"))
            .args(["--lms", &sim.lms, "--can", &sim.can, "--module-id", MODULE])
            .output()
            .unwrap();
        assert_ok(&out);
        String::from_utf8(out.stdout).unwrap()
    };
    let text = probe(false);
    assert!(
        text.contains("status    error level warning, front screen polluted (status byte 92h)"),
        "{text}"
    );
    let v: Value = serde_json::from_str(&probe(true)).unwrap();
    assert_eq!(v["scanner"]["status_byte"], 0x92);
    assert_eq!(
        v["scanner"]["conditions"],
        serde_json::json!(["error level warning", "front screen polluted"])
    );
    assert_eq!(v["scanner"]["ok"], false);
}

#[test]
fn user_errors_are_one_line_and_fail() {
    let _real_time = crate::real_time_blocking();
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&[&str], &str); 4] = [
        (
            &[
                "probe",
                "--lms",
                "/dev/no-such-port",
                "--can",
                "slcan:/dev/no-such-can",
            ],
            "no-such",
        ),
        (
            &[
                "capture",
                "--lms",
                "/dev/null",
                "--can",
                "bogus:x",
                "--out",
                "x",
            ],
            "bogus:x",
        ),
        (
            &["run", "--config", "/nonexistent.toml"],
            "/nonexistent.toml",
        ),
        (
            &[
                "capture",
                "--lms",
                "/dev/null",
                "--can",
                "slcan:/dev/null",
                "--out",
                "x",
                "--hinge-tolerance",
                "5",
            ],
            "--hinge-tolerance: 5°: the hinge's position tolerance must be above 0° and at most 2°",
        ),
    ];
    for (args, needle) in cases {
        let out = Command::new(tiltscand())
            .args(args)
            .current_dir(dir.path())
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

#[test]
fn hinge_limits_asked_for_are_set_on_the_module_and_hold_every_move() {
    let _real_time = crate::real_time_blocking();
    let dir = tempfile::tempdir().unwrap();
    // A range beyond the limits asked for is refused before any device is opened.
    let out = Command::new(tiltscand())
        .args(["capture", "--lms", "/dev/null", "--can", "slcan:/dev/null"])
        .args(["--hinge-min", "-35", "--hinge-max", "35"])
        .args(["--pitch-from", "-91", "--pitch-to", "91", "--out"])
        .arg(dir.path().join("wide"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(
        err.contains("-91°..91°") && err.contains("-35°..35°"),
        "{err}"
    );
    assert!(!dir.path().join("wide").exists());

    let sim = Sim::start(3, &[]);
    // Limits beyond the module's own (±1.6 rad, ±91.67°) are refused: the daemon narrows them,
    // never widens them.
    let beyond = dir.path().join("beyond");
    let out = capture(
        &sim,
        &beyond,
        &[
            "--hinge-min",
            "-100",
            "--hinge-max",
            "20",
            "--pitch-from",
            "-2",
            "--pitch-to",
            "2",
        ],
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("reach beyond the module's own") && err.contains("-91.67°..91.67°"),
        "{err}"
    );
    assert!(!beyond.exists());

    // Within them, they are the limits the scenes record.
    let inside = dir.path().join("inside");
    let out = capture(
        &sim,
        &inside,
        &[
            "--hinge-min",
            "-20",
            "--hinge-max",
            "20",
            "--pitch-from",
            "-2",
            "--pitch-to",
            "2",
            "--strategy",
            "step",
            "--pitch-step",
            "1",
            "--variant",
            "100:1",
        ],
    );
    assert_ok(&out);
    let scenes = complete(&inside);
    assert_eq!(scenes.len(), 1);
    let h = &scenes[0].header.hinge;
    assert!((h.min_rad.to_degrees() + 20.0).abs() < 1e-4, "{h:?}");
    assert!((h.max_rad.to_degrees() - 20.0).abs() < 1e-4, "{h:?}");
}

/// `run` with a config that cannot work exits 78 (EX_CONFIG), which the systemd unit does not
/// restart on; a config file not there (yet) exits 1, which it does.
#[test]
fn run_exits_78_on_a_config_error_and_1_on_a_missing_file() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("tiltscand.toml");
    let example = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../daemon/examples/tiltscand.toml"),
    )
    .unwrap();
    let bad = example.replace("module_id = 11", "module_id = 40");
    assert_ne!(bad, example);
    std::fs::write(&config, bad).unwrap();
    let out = Command::new(tiltscand())
        .args(["run", "--config"])
        .arg(&config)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("hinge.module_id"), "{err}");
    let unit = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../daemon/examples/tiltscand.service"),
    )
    .unwrap();
    assert!(unit.contains("\nRestartPreventExitStatus=78\n"), "{unit}");
    let out = Command::new(tiltscand())
        .args(["run", "--config"])
        .arg(dir.path().join("not-there.toml"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
}

fn sweep_args() -> Vec<&'static str> {
    vec![
        "--scenes",
        "2",
        "--strategy",
        "sweep",
        "--pitch-from",
        "-3",
        "--pitch-to",
        "3",
        "--variant",
        "100:1",
    ]
}

fn fault_run(seed: u64, faults: &[&str], args: &[&str]) -> (Output, tempfile::TempDir) {
    let mut extra = Vec::new();
    for f in faults {
        extra.push("--fault");
        extra.push(*f);
    }
    let sim = Sim::start(seed, &extra);
    let dir = tempfile::tempdir().unwrap();
    let out = capture(&sim, &dir.path().join("c"), args);
    (out, dir)
}

/// Every file in the corpus reads back; the closed ones are complete or say why not.
fn all_valid(corpus: &Path) {
    for (p, s) in scenes(corpus) {
        assert!(
            p.extension().unwrap() == "scan",
            "{} left partial",
            p.display()
        );
        let f = s.footer.as_ref().unwrap();
        assert_eq!(f.scans as usize, s.scans.len(), "{}", p.display());
        if f.outcome == SceneOutcome::Complete {
            assert!(s.is_complete());
        }
    }
}

#[test]
fn scanner_garbage_and_crc_errors() {
    let _real_time = crate::real_time_blocking();
    let (out, dir) = fault_run(
        3,
        &["lms:garbage=40@t=2s,every=300ms", "lms:crc=0.01"],
        &sweep_args(),
    );
    assert_ok(&out);
    let c = dir.path().join("c");
    all_valid(&c);
    check_scenes(&c, 3, 2, -3.0, 3.0, 0.33);
}

#[test]
fn a_polluted_front_screen_is_named_for_each_scene_and_its_scans_are_kept() {
    let _real_time = crate::real_time_blocking();
    let (out, dir) = fault_run(11, &["lms:status=90"], &sweep_args());
    assert_ok(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // The warnings are logged too, as plain text: stderr is a pipe here, as under systemd.
    assert!(
        stderr.contains("the scanner reports an abnormal status"),
        "{stderr}"
    );
    assert!(
        !stderr.contains('\x1b'),
        "escape sequences in a log that is no terminal: {stderr:?}"
    );
    let c = dir.path().join("c");
    all_valid(&c);
    let all = scenes(&c);
    assert_eq!(all.len(), 2);
    for (path, scene) in all {
        assert!(
            scene.scans.iter().all(|s| s.status == 0x90),
            "{}",
            path.display()
        );
        let line = format!(
            "tiltscand: the scanner reported front screen polluted in {n} of {n} scans of {}",
            path.display(),
            n = scene.scans.len()
        );
        assert!(stderr.contains(&line), "{line:?} not in {stderr}");
    }
}

#[test]
fn scanner_power_cycle_mid_sweep() {
    let _real_time = crate::real_time_blocking();
    let (out, dir) = fault_run(4, &["lms:power-cycle@scan=200,off=300ms"], &sweep_args());
    assert_ok(&out);
    let c = dir.path().join("c");
    all_valid(&c);
    assert_eq!(complete(&c).len(), 2);
}

#[test]
fn scanner_at_an_unknown_baud_rate() {
    let _real_time = crate::real_time_blocking();
    let sim = Sim::start(5, &["--lms-baud", "38400"]);
    let dir = tempfile::tempdir().unwrap();
    let out = capture(&sim, &dir.path().join("c"), &sweep_args());
    assert_ok(&out);
    check_scenes(&dir.path().join("c"), 5, 2, -3.0, 3.0, 0.33);
}

#[test]
fn a_sweep_at_38400_baud_keeps_its_pitch_step() {
    // At 38,400 Bd the line carries one 1° scan in six (TL Table 10-17): the sweep must slow
    // down to match, or its scans come out six times the step apart.
    let _real_time = crate::real_time_blocking();
    let sim = Sim::start(6, &["--lms-baud", "38400"]);
    let dir = tempfile::tempdir().unwrap();
    let mut args = sweep_args();
    args.extend(["--baud", "38400"]);
    let out = capture(&sim, &dir.path().join("c"), &args);
    assert_ok(&out);
    check_scenes(&dir.path().join("c"), 6, 2, -3.0, 3.0, 0.33);
}

#[test]
fn hinge_error_mid_move_and_lost_frames() {
    let _real_time = crate::real_time_blocking();
    // Frames lost from 2 s on, once the hinge is connected (about 1.2 s: reset, homing), so
    // in the capture's moves and its park, where the daemon resets the module and moves again.
    // From the start, the ~60 exchanges of connecting were exposed too: four in a row lost
    // (4 % each, 2.5e-6 in a row) fail the connect and the capture, about 1.5e-4 a run.
    // (Losses while connecting are tested under the paused clock in hinge.rs.)
    let (out, dir) = fault_run(
        6,
        &["hinge:error@t=4s", "hinge:lost=0.02@t=2s"],
        &[
            "--scenes",
            "2",
            "--strategy",
            "step",
            "--pitch-from",
            "-2",
            "--pitch-to",
            "2",
            "--pitch-step",
            "0.5",
            "--variant",
            "100:1",
        ],
    );
    assert_ok(&out);
    let c = dir.path().join("c");
    all_valid(&c);
    assert_eq!(complete(&c).len(), 2);
}

#[test]
fn an_estop_stops_the_capture_with_a_clear_error() {
    let _real_time = crate::real_time_blocking();
    let (out, dir) = fault_run(8, &["hinge:estop@t=4s"], &sweep_args());
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("E-stop"), "{err}");
    all_valid(&dir.path().join("c"));
}

/// Runs `child` until `done()` holds or `limit` has passed (checking every 10 ms); returns its
/// exit status if it exited before that.
fn run_until(child: &mut Child, limit: Duration, done: impl Fn() -> bool) -> Option<ExitStatus> {
    let started = Instant::now();
    while started.elapsed() < limit && !done() {
        if let Some(s) = child.try_wait().unwrap() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    None
}

/// How many scene files `corpus` holds, and whether one of them is a `.partial` (a scene in
/// flight).
fn scene_files(corpus: &Path) -> (usize, bool) {
    let Ok(dir) = std::fs::read_dir(corpus.join("scenes")) else {
        return (0, false);
    };
    let names: Vec<PathBuf> = dir.filter_map(|e| e.ok().map(|e| e.path())).collect();
    let partial = names
        .iter()
        .any(|p| p.extension().is_some_and(|e| e == "partial"));
    (names.len(), partial)
}

#[test]
fn sigkill_at_random_moments_never_corrupts_the_corpus() {
    let _real_time = crate::real_time_blocking();
    let sim = Sim::start(9, &[]);
    let dir = tempfile::tempdir().unwrap();
    let corpus = dir.path().join("c");
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2024);
    let mut killed_mid_scene = 0;
    for round in 0..30 {
        let no_complete = complete(&corpus).is_empty();
        if round >= 20 && killed_mid_scene >= 5 && !no_complete {
            break;
        }
        let before = scene_files(&corpus).0;
        let mut child = Command::new(tiltscand())
            .args([
                "capture",
                "--lms",
                &sim.lms,
                "--can",
                &sim.can,
                "--module-id",
                MODULE,
            ])
            .arg("--out")
            .arg(&corpus)
            .args(sweep_args())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        // Twenty kills at a moment drawn from the whole run: while connecting (about 2 s:
        // homing, baud detection), in a scene, between scenes, while one is closed, or after
        // the capture has ended. How many of them hit a scene in flight, and whether a scene
        // is completed before one, depends on how long connecting takes, which on a loaded
        // machine is longer; so, only if the twenty left either short, more kills follow at a
        // moment drawn from the first 300 ms of a scene seen begun (its .partial file there),
        // the second scene while none is complete yet: a scene travels to its start and sweeps
        // for over a second, so these hit it.
        let exited = if round < 20 {
            let at = Duration::from_millis(rng.random_range(1500..5000));
            run_until(&mut child, at, || false)
        } else {
            let nth = before + 1 + usize::from(no_complete);
            let delay = Duration::from_millis(rng.random_range(0..300));
            // A safety net: connecting and the first scene take a few seconds.
            run_until(&mut child, Duration::from_secs(60), || {
                let (files, partial) = scene_files(&corpus);
                files >= nth && partial
            })
            .or_else(|| run_until(&mut child, delay, || false))
        };
        if exited.is_none() {
            child.kill().unwrap();
        }
        child.wait().unwrap();
        for (p, s) in scenes(&corpus) {
            if p.extension().unwrap() == "partial" {
                killed_mid_scene += 1;
                // Readable up to its last intact scan, and not complete.
                assert!(s.footer.is_none(), "round {round}: {}", p.display());
            } else {
                let f = s.footer.as_ref().unwrap();
                assert_eq!(
                    f.scans as usize,
                    s.scans.len(),
                    "round {round}: {}",
                    p.display()
                );
            }
        }
        // What the next start does: close or remove the partial scene.
        let Some((_, any)) = scenes(&corpus).into_iter().next() else {
            continue;
        };
        let info = CorpusInfo::new(
            "test",
            any.header.scanner.clone(),
            any.header.hinge.clone(),
            any.header.capture,
            any.header.calibration,
        );
        let store = Corpus::open_or_create(&corpus, &info, StoreOptions::default()).unwrap();
        for r in store.recover().unwrap() {
            if let Recovered::Closed { path, scans } = r {
                let s = read_scene(std::fs::File::open(&path).unwrap()).unwrap();
                assert_eq!(s.scans.len() as u32, scans);
                assert!(!s.is_complete());
            }
        }
        all_valid(&corpus);
    }
    assert!(
        killed_mid_scene >= 5,
        "only {killed_mid_scene} kills hit a scene in flight"
    );
    assert!(!complete(&corpus).is_empty());
}

struct Service {
    child: Child,
    socket: PathBuf,
}

impl Drop for Service {
    /// A test that ends (or fails) with the service still running stops it: a daemon left
    /// behind would hold the test's output pipe open.
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

impl Service {
    fn start(sim: &Sim, dir: &Path) -> Self {
        let service = Self::spawn(sim, dir, Stdio::null());
        let started = Instant::now();
        while UnixStream::connect(&service.socket).is_err() {
            assert!(
                started.elapsed() < Duration::from_secs(30),
                "no control socket"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        // The socket answers while the devices come up: ready once no longer `starting`.
        let mut client = Client::connect(&service.socket);
        loop {
            let s = client.ask(r#"{"cmd":"status"}"#);
            if s["status"]["state"] != "starting" {
                break;
            }
            assert!(
                started.elapsed() < Duration::from_secs(30),
                "still starting: {s}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        service
    }

    /// `tiltscand ctl --socket SOCKET ARGS...`.
    fn ctl(&self, args: &[&str]) -> Output {
        Command::new(tiltscand())
            .args(["ctl", "--socket"])
            .arg(&self.socket)
            .args(args)
            .output()
            .unwrap()
    }

    /// The service started on the simulator, its log (JSON lines) to `stderr`.
    fn spawn(sim: &Sim, dir: &Path, stderr: Stdio) -> Self {
        let socket = dir.join("control.sock");
        let config = format!(
            r#"
[lms]
path = "{lms}"
baud = 500000
[hinge]
can = "{can}"
module_id = {MODULE}
min_deg = -25.0
max_deg = 25.0
[capture]
strategy = "sweep"
pitch_from_deg = -3.0
pitch_to_deg = 3.0
pitch_step_deg = 0.33
variant = "100:1"
poll_hz = 200.0
[corpus]
dir = "{corpus}"
[service]
socket = "{socket}"
log_format = "json"
"#,
            lms = sim.lms,
            can = sim.can,
            corpus = dir.join("corpus").display(),
            socket = socket.display(),
        );
        let path = dir.join("tiltscand.toml");
        std::fs::write(&path, config).unwrap();
        let child = Command::new(tiltscand())
            .args(["run", "--config"])
            .arg(&path)
            .stderr(stderr)
            .spawn()
            .unwrap();
        Self { child, socket }
    }
}

/// SIGTERM while the service waits for a scanner that does not answer yet (booting): until
/// then the control socket answers, with `starting`; the stop parks the hinge (homed before
/// the scanner is looked for), removes the socket and exits 0, as `run --help` says.
#[test]
fn a_stop_while_the_service_waits_for_the_scanner_parks_and_exits_0() {
    let _real_time = crate::real_time_blocking();
    let sim = Sim::start(14, &["--fault", "lms:stall=60s"]);
    let dir = tempfile::tempdir().unwrap();
    let mut service = Service::spawn(&sim, dir.path(), Stdio::piped());
    let mut log = Log::follow(&mut service.child);
    log.until("waiting for it to boot");
    let ctl = |args: &[&str]| service.ctl(args);
    let status = ctl(&["status"]);
    let text = String::from_utf8_lossy(&status.stdout);
    assert!(
        status.status.success() && text.starts_with("state      starting\n"),
        "{text}{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let refused = ctl(&["capture", "1"]);
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success() && err.contains("the service is still starting"),
        "{err}"
    );
    sigterm(&service.child);
    log.until("hinge parked");
    let exit = service.child.wait().unwrap();
    assert!(exit.success(), "{exit}: {:#?}", log.seen);
    assert!(!service.socket.exists(), "socket removed at exit");
}

/// Sends SIGTERM to `child`, as systemd's stop does.
fn sigterm(child: &Child) {
    let kill = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
}

/// A service's log, line by line as it comes (read on a thread of its own).
struct Log {
    lines: std::sync::mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl Log {
    /// Follows the stderr of `child`, which must have been spawned with it piped.
    fn follow(child: &mut Child) -> Self {
        let (lines_tx, lines) = std::sync::mpsc::channel();
        let stderr = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                if lines_tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            lines,
            seen: Vec::new(),
        }
    }

    /// Reads lines until one contains `what` (30 s at most for each line).
    fn until(&mut self, what: &str) {
        loop {
            let line = self
                .lines
                .recv_timeout(Duration::from_secs(30))
                .unwrap_or_else(|e| panic!("no {what:?} in the log ({e}): {:#?}", self.seen));
            let found = line.contains(what);
            self.seen.push(line);
            if found {
                return;
            }
        }
    }
}

/// A service started on a corpus with a scene left `.partial` whose recovery waits for the
/// disk: a FIFO, which the recovery's read waits on for as long as the test holds its writing
/// end open, as it would on a slow or stalled card. Returns the service, its log, and the
/// writing end, once the recovery is waiting on it.
fn service_recovering_from_a_stalled_disk(sim: &Sim, dir: &Path) -> (Service, Log, std::fs::File) {
    let scenes = dir.join("corpus").join("scenes");
    std::fs::create_dir_all(&scenes).unwrap();
    let fifo = scenes.join("000001.scan.partial");
    let made = Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(made.success());
    let mut service = Service::spawn(sim, dir, Stdio::piped());
    let log = Log::follow(&mut service.child);
    // Opening a FIFO to write waits for its reader: the recovery.
    let (opened_tx, opened) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = opened_tx.send(std::fs::OpenOptions::new().write(true).open(&fifo));
    });
    let writer = opened
        .recv_timeout(Duration::from_secs(60))
        .unwrap_or_else(|e| {
            panic!(
                "the service never read the partial scene ({e}): {:#?}",
                log.seen
            )
        })
        .unwrap();
    (service, log, writer)
}

/// The recovery of scenes a crash left unfinished reads and fsyncs on a thread of its own: on
/// a card slow enough that it takes long, `status` still answers (`starting`) instead of
/// timing out, and the service is ready once the recovery is done.
#[test]
fn the_service_answers_while_its_recovery_waits_for_the_disk() {
    let _real_time = crate::real_time_blocking();
    let sim = Sim::start(16, &[]);
    let dir = tempfile::tempdir().unwrap();
    let (mut service, mut log, writer) = service_recovering_from_a_stalled_disk(&sim, dir.path());
    let status = service.ctl(&["status"]);
    let text = String::from_utf8_lossy(&status.stdout);
    assert!(
        status.status.success() && text.starts_with("state      starting\n"),
        "{text}{}",
        String::from_utf8_lossy(&status.stderr)
    );
    // The disk answers: an empty file, a scene whose header never reached it. (The FIFO is
    // replaced first, because the recovery opens the file again to judge the damage.)
    let fifo = dir.path().join("corpus/scenes/000001.scan.partial");
    let empty = dir.path().join("empty");
    std::fs::write(&empty, b"").unwrap();
    std::fs::rename(&empty, &fifo).unwrap();
    drop(writer);
    log.until("removed a scene left unfinished whose header never reached the disk");
    log.until("tiltscand ready");
    let status = service.ctl(&["status"]);
    let text = String::from_utf8_lossy(&status.stdout);
    assert!(
        status.status.success() && text.starts_with("state      idle\n"),
        "{text}"
    );
    sigterm(&service.child);
    let exit = service.child.wait().unwrap();
    assert!(exit.success(), "{exit}: {:#?}", log.seen);
}

/// SIGTERM while the recovery waits for the disk parks the hinge and exits 0 at once, without
/// waiting for the recovery (which the next start does again).
#[test]
fn a_stop_while_the_recovery_waits_for_the_disk_parks_and_exits_0() {
    let _real_time = crate::real_time_blocking();
    let sim = Sim::start(17, &[]);
    let dir = tempfile::tempdir().unwrap();
    let (mut service, mut log, _writer) = service_recovering_from_a_stalled_disk(&sim, dir.path());
    sigterm(&service.child);
    log.until("stopped while opening the corpus");
    log.until("hinge parked");
    let exit = service.child.wait().unwrap();
    assert!(exit.success(), "{exit}: {:#?}", log.seen);
    assert!(!service.socket.exists(), "socket removed at exit");
    assert!(
        dir.path()
            .join("corpus/scenes/000001.scan.partial")
            .exists(),
        "left for the next start to recover"
    );
}

/// `tiltscand capture` with a stderr nobody reads any more (`2>&1 | head`, a terminal gone
/// away) goes on capturing: what it has to say there (here, that it removed a scene a crash
/// left without a header) is dropped, not a panic that leaves the hinge where it is.
#[test]
fn a_capture_whose_stderr_is_closed_still_captures() {
    let _real_time = crate::real_time_blocking();
    let sim = Sim::start(18, &[]);
    let dir = tempfile::tempdir().unwrap();
    let corpus = dir.path().join("corpus");
    std::fs::create_dir_all(corpus.join("scenes")).unwrap();
    std::fs::write(corpus.join("scenes/000000.scan.partial"), b"").unwrap();
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = Command::new(tiltscand())
        .args(["capture", "--lms", &sim.lms, "--can", &sim.can])
        .args([
            "--module-id",
            MODULE,
            "--pitch-from",
            "-2",
            "--pitch-to",
            "2",
            "--out",
        ])
        .arg(&corpus)
        .stderr(writer)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let all = scenes(&corpus);
    assert_eq!(all.len(), 1);
    assert!(all[0].1.is_complete());
    assert!(
        !corpus.join("scenes/000000.scan.partial").exists(),
        "the torn scene removed"
    );
}

/// `tiltscand capture` stopped while it waits for the scanner to boot parks the hinge and
/// says so, instead of dying on the signal where homing left the hinge.
#[test]
fn a_capture_stopped_while_it_waits_for_the_scanner_parks_and_says_so() {
    let _real_time = crate::real_time_blocking();
    let sim = Sim::start(15, &["--fault", "lms:stall=60s"]);
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(tiltscand())
        .args(["capture", "--lms", &sim.lms, "--can", &sim.can])
        .args(["--module-id", MODULE, "--wait-boot", "60", "--out"])
        .arg(dir.path().join("corpus"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut seen = String::new();
    loop {
        let mut line = String::new();
        assert!(
            stderr.read_line(&mut line).unwrap() > 0,
            "ended before waiting: {seen}"
        );
        seen.push_str(&line);
        if line.contains("waiting for it to boot") {
            break;
        }
    }
    sigterm(&child);
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut rest).unwrap();
    let exit = child.wait().unwrap();
    assert_eq!(exit.code(), Some(1), "{exit}: {seen}{rest}");
    assert!(
        rest.contains(
            "tiltscand: SIGTERM while waiting for the scanner: the hinge is parked at 0.0°, \
             nothing captured"
        ),
        "{seen}{rest}"
    );
}

struct Client {
    read: BufReader<UnixStream>,
    write: UnixStream,
}

impl Client {
    fn connect(path: &Path) -> Self {
        let s = UnixStream::connect(path).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
        Self {
            read: BufReader::new(s.try_clone().unwrap()),
            write: s,
        }
    }

    fn ask(&mut self, line: &str) -> Value {
        self.write.write_all(line.as_bytes()).unwrap();
        self.write.write_all(b"\n").unwrap();
        let mut answer = String::new();
        self.read.read_line(&mut answer).unwrap();
        serde_json::from_str(&answer).unwrap_or_else(|e| panic!("{answer:?}: {e}"))
    }

    fn wait_idle(&mut self) -> Value {
        let started = Instant::now();
        loop {
            let s = self.ask(r#"{"cmd":"status"}"#);
            if s["status"]["state"] == "idle" {
                return s;
            }
            assert!(
                started.elapsed() < Duration::from_secs(60),
                "never idle: {s}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

#[test]
fn the_service_reports_the_scans_a_scene_is_missing() {
    let _real_time = crate::real_time_blocking();
    // One frame in five with a bad checksum: a scan so hit is dropped by the driver and missing
    // from the scene. Only a gap between two kept scans counts, and which frames fall inside
    // the ~19-scan sweep depends on timing: a scene has no gap with a chance of about
    // 0.8^17 ≈ 2 %, so up to four scenes are captured until one has (about 2e-7 that none does).
    let sim = Sim::start(13, &["--fault", "lms:crc=0.2"]);
    let dir = tempfile::tempdir().unwrap();
    let service = Service::start(&sim, dir.path());
    let mut a = Client::connect(&service.socket);
    let mut missing = 0;
    for _ in 0..4 {
        assert_eq!(a.ask(r#"{"cmd":"capture","scenes":1}"#)["accepted"], 1);
        let idle = a.wait_idle();
        missing = idle["status"]["last_missing_scans"].as_u64().unwrap();
        if missing > 0 {
            break;
        }
    }
    assert!(missing > 0, "four scenes without a gap in their scans");
    let out = Command::new(tiltscand())
        .args(["ctl", "--socket"])
        .arg(&service.socket)
        .arg("status")
        .output()
        .unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains(&format!("scans      last scene: {missing} missing, ")),
        "{text}"
    );
}

#[test]
fn the_service_shows_a_polluted_window_while_capturing_and_after() {
    let _real_time = crate::real_time_blocking();
    let sim = Sim::start(12, &["--fault", "lms:status=90"]);
    let dir = tempfile::tempdir().unwrap();
    let service = Service::start(&sim, dir.path());
    let mut a = Client::connect(&service.socket);
    assert_eq!(a.ask(r#"{"cmd":"capture","scenes":1}"#)["accepted"], 1);
    // While the scene is captured: what the last scan's status byte says.
    let started = Instant::now();
    let live = loop {
        let s = a.ask(r#"{"cmd":"status"}"#);
        if s["status"]["scans"].as_u64() > Some(0) && s["status"]["state"] == "capturing" {
            break s;
        }
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "never capturing: {s}"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(
        live["status"]["scanner_conditions"],
        serde_json::json!(["front screen polluted"]),
        "{live}"
    );
    // After it: the scene's summary, and nothing live.
    let idle = a.wait_idle();
    assert_eq!(idle["status"]["scanner_conditions"], serde_json::json!([]));
    let warnings = idle["status"]["scanner_warnings"].as_array().unwrap();
    assert_eq!(warnings.len(), 1, "{idle}");
    let warning = warnings[0].as_str().unwrap();
    assert!(
        warning.starts_with("front screen polluted in "),
        "{warning}"
    );
    let out = Command::new(tiltscand())
        .args(["ctl", "--socket"])
        .arg(&service.socket)
        .arg("status")
        .output()
        .unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains(&format!("scanner    last scene: {warning}\n")),
        "{text}"
    );
}

#[test]
fn the_service_over_its_control_socket() {
    let _real_time = crate::real_time_blocking();
    let sim = Sim::start(10, &[]);
    let dir = tempfile::tempdir().unwrap();
    let mut service = Service::start(&sim, dir.path());
    let mode = std::os::unix::fs::PermissionsExt::mode(
        &std::fs::metadata(&service.socket).unwrap().permissions(),
    );
    assert_eq!(mode & 0o777, 0o600);
    let mut a = Client::connect(&service.socket);
    let mut b = Client::connect(&service.socket);
    assert_eq!(a.ask(r#"{"cmd":"capture","scenes":2}"#)["accepted"], 2);
    assert_eq!(b.ask(r#"{"cmd":"capture","scenes":1}"#)["error"], "busy");
    assert!(
        b.ask("{not json").to_string().contains("bad request"),
        "malformed JSON gets an error line"
    );
    assert_eq!(b.ask(r#"{"cmd":"status"}"#)["status"]["state"], "capturing");
    // A one-off capture into the service's corpus is refused by the corpus's lock, naming the
    // service, before it opens the devices (their ports are the service's, too).
    let refused = Command::new(tiltscand())
        .args(["capture", "--lms", &sim.lms, "--can", &sim.can, "--out"])
        .arg(dir.path().join("corpus"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success(), "{stderr}");
    assert!(
        stderr.contains("corpus.lock") && stderr.contains(&format!("pid {}", service.child.id())),
        "{stderr}"
    );
    let idle = a.wait_idle();
    assert_eq!(idle["status"]["completed"], 2);
    assert_eq!(idle["status"]["last_outcome"], "complete");
    // The config's soft limits were set on the module: the scenes record them.
    for scene in complete(&dir.path().join("corpus")) {
        let h = &scene.header.hinge;
        assert!((h.min_rad.to_degrees() + 25.0).abs() < 1e-4, "{h:?}");
        assert!((h.max_rad.to_degrees() - 25.0).abs() < 1e-4, "{h:?}");
    }
    assert_eq!(
        idle["status"]["scanner_warnings"],
        serde_json::json!([]),
        "a healthy scanner"
    );
    // The same through `tiltscand ctl`: a capture waited for, the status as text (the socket
    // found through the config), a stop with nothing to stop as JSON.
    let ctl = |args: &[&str]| {
        let out = Command::new(tiltscand())
            .arg("ctl")
            .args(args)
            .output()
            .unwrap();
        let stdout = String::from_utf8(out.stdout).unwrap();
        assert!(
            out.status.success(),
            "ctl {args:?}: {stdout}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        stdout
    };
    let socket = service.socket.to_str().unwrap();
    let third = dir.path().join("corpus/scenes/000002.scan");
    let waited = ctl(&["--socket", socket, "capture", "1", "--wait"]);
    assert!(
        waited.starts_with("accepted 1 scene\n")
            && waited.contains(&format!("{}: complete\n", third.display())),
        "{waited}"
    );
    let config = dir.path().join("tiltscand.toml");
    let text = ctl(&["--config", config.to_str().unwrap(), "status"]);
    assert!(
        text.starts_with("state      idle\n")
            && text.contains("job        1 of 1 scenes complete\n")
            && text.contains(&format!("last scene {}: complete\n", third.display())),
        "{text}"
    );
    assert_eq!(
        ctl(&["--socket", socket, "--json", "stop"]),
        "{\"ok\":true,\"stopping\":false}\n"
    );
    // SIGTERM mid-capture: the scan in flight is finished, the scene closed, exit 0; a
    // `ctl capture --wait` waiting for it is told, with the scene it closed.
    let waiting = Command::new(tiltscand())
        .args(["ctl", "--socket", socket, "capture", "1", "--wait"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Once the scene has scans (waited for: a fixed pause could end before the sweep begins
    // on a loaded machine, or after the scene on an idle one, and test no capture in flight).
    let started = Instant::now();
    loop {
        let s = a.ask(r#"{"cmd":"status"}"#);
        if s["status"]["scans"].as_u64() > Some(0) {
            break;
        }
        assert!(started.elapsed() < Duration::from_secs(30), "no scan: {s}");
        std::thread::sleep(Duration::from_millis(20));
    }
    sigterm(&service.child);
    let exit = service.child.wait().unwrap();
    assert!(exit.success(), "{exit}");
    let waited = waiting.wait_with_output().unwrap();
    let (out, err) = (
        String::from_utf8_lossy(&waited.stdout),
        String::from_utf8_lossy(&waited.stderr),
    );
    let fourth = dir.path().join("corpus/scenes/000003.scan");
    assert!(!waited.status.success(), "{out}{err}");
    assert!(
        out.contains(&format!("{}: ", fourth.display())),
        "the scene closed at the stop: {out}{err}"
    );
    assert_eq!(
        err,
        "tiltscand: the service exited during the capture: the service was stopped; see its \
         log, e.g. `journalctl -u tiltscand`\n",
        "{out}"
    );
    let all = scenes(&dir.path().join("corpus"));
    assert_eq!(all.len(), 4);
    assert!(all[..3].iter().all(|(_, s)| s.is_complete()));
    let last = &all[3].1;
    assert!(last.footer.is_some(), "closed on SIGTERM");
    assert!(!service.socket.exists(), "socket removed at exit");
}
