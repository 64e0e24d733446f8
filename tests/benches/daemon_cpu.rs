//! CPU use of the real `tiltscand` while it streams 0.25° scans at 500000 baud.
//!
//! Starts `tiltscan-sim serve` and a release build of `tiltscand` against it, with the thesis
//! defaults (100° at 0.25°: 18.8 scans/s of 812 bytes), in two scenarios:
//! - **streaming**: `tiltscand run`, after one short capture (−1°..1°), idles with the scanner
//!   still streaming (the service stops the stream only at shutdown) and the hinge unpolled;
//! - **sweeping**: `tiltscand capture` sweeping −30°..30° scene after scene, the hinge polled at
//!   200 Hz, scenes written to a temporary corpus (the window starts once the first scene has
//!   begun; the scanner streams from then on, also between scenes).
//!
//! Reads both processes' CPU time (utime + stime of `/proc/PID/stat`, every thread) at the
//! start and the end of a window; CPU time over wall time is the share of one core. Also
//! prints the daemon's threads. The target is at most 2 % of one core for the daemon.
//!
//! `cargo bench -p tiltscan-sim --bench daemon_cpu [-- --seconds 30 --runs 3]`
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Args {
    seconds: u64,
    runs: usize,
}

fn args() -> Args {
    let mut a = Args {
        seconds: 30,
        runs: 3,
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        match arg.as_str() {
            "--seconds" => a.seconds = it.next().unwrap().parse().unwrap(),
            "--runs" => a.runs = it.next().unwrap().parse().unwrap(),
            // cargo bench passes --bench; anything else is a filter this bench does not use.
            _ => {}
        }
    }
    a
}

fn tiltscand() -> PathBuf {
    let status = Command::new(env!("CARGO"))
        .args([
            "build",
            "--release",
            "-p",
            "tiltscan-daemon",
            "--bin",
            "tiltscand",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .unwrap();
    assert!(status.success(), "building tiltscand failed");
    Path::new(env!("CARGO_BIN_EXE_tiltscan-sim")).with_file_name("tiltscand")
}

fn clock_ticks_per_second() -> f64 {
    Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or(100.0)
}

/// (name, utime + stime in ticks) from a `stat` file; the name may hold spaces and parentheses.
fn stat(path: &Path) -> Option<(String, u64)> {
    let text = std::fs::read_to_string(path).ok()?;
    let open = text.find('(')?;
    let close = text.rfind(')')?;
    let name = text[open + 1..close].to_string();
    let rest: Vec<&str> = text[close + 1..].split_whitespace().collect();
    // Fields 14 and 15 of stat(5); `rest` starts at field 3.
    let utime: u64 = rest.get(11)?.parse().ok()?;
    let stime: u64 = rest.get(12)?.parse().ok()?;
    Some((name, utime + stime))
}

/// CPU ticks of the whole process (live and exited threads) and of each live thread.
fn sample(pid: u32) -> (u64, BTreeMap<u32, (String, u64)>) {
    let total = stat(Path::new(&format!("/proc/{pid}/stat"))).unwrap().1;
    let mut threads = BTreeMap::new();
    for entry in std::fs::read_dir(format!("/proc/{pid}/task")).unwrap() {
        let entry = entry.unwrap();
        let Ok(tid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        if let Some(s) = stat(&entry.path().join("stat")) {
            threads.insert(tid, s);
        }
    }
    (total, threads)
}

fn load() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .unwrap_or_default()
        .split_whitespace()
        .take(3)
        .collect::<Vec<_>>()
        .join(" ")
}

struct KillOnDrop(Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// What the daemon does during the window.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Scenario {
    /// `tiltscand run`, idle after one short capture: the scanner keeps streaming (it is only
    /// stopped at shutdown), the hinge is not polled. The streaming load alone.
    Streaming,
    /// `tiltscand capture`: continuous sweeps, the hinge polled at 200 Hz, scenes written.
    Sweeping,
}

impl Scenario {
    fn name(self) -> &'static str {
        match self {
            Self::Streaming => "streaming (service idle)",
            Self::Sweeping => "sweeping (capture)",
        }
    }
}

struct Measurement {
    daemon: f64,
    sim: f64,
    threads: Vec<(String, f64)>,
    scans: u64,
    load: String,
}

fn run_once(daemon_bin: &Path, scenario: Scenario, seconds: u64, hz: f64) -> Measurement {
    let world =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/worlds/two_boxes_balloon.toml");
    let mut sim = KillOnDrop(
        Command::new(env!("CARGO_BIN_EXE_tiltscan-sim"))
            .arg("serve")
            .arg("--world")
            .arg(&world)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let mut line = String::new();
    BufReader::new(sim.0.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let hello: serde_json::Value = serde_json::from_str(&line).unwrap();
    let lms = hello["lms"].as_str().unwrap().to_string();
    let can_path = hello["can"].as_str().unwrap().to_string();
    let can = format!("slcan:{can_path}@500k");
    let dir = tempfile::tempdir().unwrap();
    let corpus = dir.path().join("corpus");
    let mut daemon = match scenario {
        Scenario::Sweeping => {
            let mut daemon = KillOnDrop(
                Command::new(daemon_bin)
                    .args(["capture", "--lms", &lms, "--can", &can, "--scenes", "20"])
                    .arg("--out")
                    .arg(&corpus)
                    .stdout(Stdio::null())
                    .spawn()
                    .unwrap(),
            );
            // Streaming starts with the first scene.
            wait_for(&mut daemon, || {
                std::fs::read_dir(corpus.join("scenes")).is_ok_and(|mut d| d.next().is_some())
            });
            daemon
        }
        Scenario::Streaming => {
            let socket = dir.path().join("control.sock");
            let config = dir.path().join("tiltscand.toml");
            std::fs::write(
                &config,
                format!(
                    "[lms]\npath = \"{lms}\"\n[hinge]\ncan = \"{can}\"\n\
                     [capture]\npitch_from_deg = -1.0\npitch_to_deg = 1.0\n\
                     [corpus]\ndir = \"{}\"\n[service]\nsocket = \"{}\"\n",
                    corpus.display(),
                    socket.display()
                ),
            )
            .unwrap();
            let mut daemon = KillOnDrop(
                Command::new(daemon_bin)
                    .args(["run", "--config"])
                    .arg(&config)
                    .env("RUST_LOG", "warn")
                    .spawn()
                    .unwrap(),
            );
            wait_for(&mut daemon, || UnixStream::connect(&socket).is_ok());
            let stream = UnixStream::connect(&socket).unwrap();
            let mut answers = BufReader::new(stream.try_clone().unwrap());
            let mut ask = |line: &str| {
                (&stream).write_all(format!("{line}\n").as_bytes()).unwrap();
                let mut answer = String::new();
                answers.read_line(&mut answer).unwrap();
                serde_json::from_str::<serde_json::Value>(&answer).unwrap()
            };
            // The socket answers while the devices come up (`starting`).
            wait_for(&mut daemon, || {
                ask(r#"{"cmd":"status"}"#)["status"]["state"] != "starting"
            });
            assert_eq!(ask(r#"{"cmd":"capture","scenes":1}"#)["ok"], true);
            wait_for(&mut daemon, || {
                let s = ask(r#"{"cmd":"status"}"#);
                s["status"]["state"] == "idle" && s["status"]["completed"] == 1
            });
            daemon
        }
    };
    std::thread::sleep(Duration::from_secs(1));
    let (pid, sim_pid) = (daemon.0.id(), sim.0.id());
    let (d0, t0) = sample(pid);
    let s0 = stat(Path::new(&format!("/proc/{sim_pid}/stat"))).unwrap().1;
    let w0 = Instant::now();
    std::thread::sleep(Duration::from_secs(seconds));
    let (d1, t1) = sample(pid);
    let s1 = stat(Path::new(&format!("/proc/{sim_pid}/stat"))).unwrap().1;
    let wall = w0.elapsed().as_secs_f64();
    assert!(
        daemon.0.try_wait().unwrap().is_none(),
        "tiltscand exited during the window"
    );
    let share = |ticks: u64| ticks as f64 / hz / wall * 100.0;
    let reader = |path: &str| format!("rx {}", path.trim_start_matches("/dev/"));
    let (lms_rx, can_rx) = (reader(&lms), reader(&can_path));
    let mut threads: BTreeMap<String, u64> = BTreeMap::new();
    for (tid, (name, ticks)) in &t1 {
        let before = t0.get(tid).map_or(0, |t| t.1);
        let label = if *name == lms_rx {
            "scanner reader".to_string()
        } else if *name == can_rx {
            "CAN reader".to_string()
        } else if name.starts_with("tokio-r") {
            "tokio workers".to_string()
        } else if *tid == pid {
            "main".to_string()
        } else {
            name.clone()
        };
        *threads.entry(label).or_default() += ticks - before;
    }
    drop(daemon);
    drop(sim);
    // Scans written in the window, for the rate actually streamed.
    let scans = std::fs::read_dir(corpus.join("scenes"))
        .unwrap()
        .filter_map(|e| {
            let f = std::fs::File::open(e.unwrap().path()).ok()?;
            Some(tiltscan_protocol::scene::read_scene(f).ok()?.scans.len() as u64)
        })
        .sum();
    Measurement {
        daemon: share(d1 - d0),
        sim: share(s1 - s0),
        threads: threads.into_iter().map(|(k, v)| (k, share(v))).collect(),
        scans,
        load: load(),
    }
}

/// Polls `done` every 50 ms for up to 60 s while the daemon runs.
fn wait_for(daemon: &mut KillOnDrop, mut done: impl FnMut() -> bool) {
    let started = Instant::now();
    while !done() {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "tiltscand not ready after 60 s"
        );
        assert!(daemon.0.try_wait().unwrap().is_none(), "tiltscand exited");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let a = args();
    let daemon = tiltscand();
    let hz = clock_ticks_per_second();
    println!(
        "tiltscand at 500000 baud, 100°/0.25° (18.8 scans/s of 812 bytes); {} s windows; load before: {}",
        a.seconds,
        load()
    );
    println!(
        "{:<26}  {:>4}  {:>10}  {:>8}  {:>11}  {:>16}  threads (% of one core)",
        "scenario", "run", "daemon (%)", "sim (%)", "scans (run)", "load after"
    );
    let mut summary = Vec::new();
    for scenario in [Scenario::Streaming, Scenario::Sweeping] {
        let mut daemon_shares = Vec::new();
        let mut sim_shares = Vec::new();
        for run in 1..=a.runs {
            let m = run_once(&daemon, scenario, a.seconds, hz);
            let threads: Vec<String> = m
                .threads
                .iter()
                .map(|(k, v)| format!("{k} {v:.2}"))
                .collect();
            println!(
                "{:<26}  {run:>4}  {:>10.2}  {:>8.1}  {:>11}  {:>16}  {}",
                scenario.name(),
                m.daemon,
                m.sim,
                m.scans,
                m.load,
                threads.join(", ")
            );
            daemon_shares.push(m.daemon);
            sim_shares.push(m.sim);
        }
        summary.push((scenario, median(daemon_shares), median(sim_shares)));
    }
    for (scenario, d, s) in summary {
        println!(
            "median, {}: daemon {d:.2} % of one core (target ≤ 2 %), simulator {s:.1} %",
            scenario.name()
        );
    }
}
