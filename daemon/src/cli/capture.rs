//! `tiltscand capture`: capture N scenes into a corpus directory and exit.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use tiltscan_daemon::capture::drivers::{LmsScanner, PowerCubeHinge};
use tiltscan_daemon::capture::{
    CaptureOptions, Capturer, HingeDevice, Progress, ScannerDevice, SceneReport,
};
use tiltscan_daemon::config::{
    CaptureConfig, DEFAULT_MODULE_ID, StrategyName, check_limits_deg, check_within_limits,
};
use tiltscan_daemon::hinge::{DEFAULT_TOLERANCE_DEG, check_tolerance_deg};
use tiltscan_daemon::store::{Corpus, CorpusLock, Recovered, StoreOptions};
use tiltscan_protocol::scene::SceneOutcome;
use tiltscan_protocol::{errln, outln};
use tokio::sync::watch;
use tokio::time::Instant;

use super::{
    HingeSetup, Signals, baud_rate, connect_hinge, connect_scanner, park_hinge, runtime, variant,
};

/// What to capture.
#[derive(Debug, clap::Args)]
pub struct CaptureArgs {
    /// The scanner's serial device.
    #[arg(long, value_name = "PATH")]
    pub lms: PathBuf,
    /// The scanner's line rate to run at (found at whatever rate it is, then switched).
    #[arg(long, value_name = "BAUD", default_value_t = 500_000)]
    pub baud: u32,
    /// The hinge's CAN bus: `socketcan:IFACE` or `slcan:DEVICE[@BITRATE]`.
    #[arg(long, value_name = "URL")]
    pub can: String,
    /// The hinge's CAN module id.
    #[arg(long, value_name = "N", default_value_t = DEFAULT_MODULE_ID)]
    pub module_id: u8,
    /// The corpus directory (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Complete scenes to capture.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub scenes: u32,
    /// `sweep` (continuous, pitch interpolated per scan) or `step` (exact pitch per scan).
    #[arg(long, value_enum, default_value = "sweep")]
    pub strategy: StrategyArg,
    /// First pitch, degrees.
    #[arg(long, value_name = "DEG", default_value_t = CaptureConfig::default().pitch_from_deg, allow_hyphen_values = true)]
    pub pitch_from: f64,
    /// Last pitch, degrees.
    #[arg(long, value_name = "DEG", default_value_t = CaptureConfig::default().pitch_to_deg, allow_hyphen_values = true)]
    pub pitch_to: f64,
    /// Pitch between scans, degrees. A sweep moves the hinge at step / scan period, which
    /// must be within its maximum velocity (a larger step is refused, naming the largest).
    #[arg(long, value_name = "DEG", default_value_t = CaptureConfig::default().pitch_step_deg, allow_hyphen_values = true)]
    pub pitch_step: f64,
    /// The scanner variant, ANGLE:RESOLUTION (100:0.25, 100:0.5, 100:1, 180:0.5, 180:1).
    #[arg(long, value_name = "A:R", default_value = "100:0.25")]
    pub variant: String,
    /// The lowest pitch the hinge may be sent to, degrees: with --hinge-max, the soft limits
    /// set on the module, within its own (default: the module's limits as they are).
    #[arg(
        long,
        value_name = "DEG",
        requires = "hinge_max",
        allow_hyphen_values = true
    )]
    pub hinge_min: Option<f64>,
    /// The highest pitch the hinge may be sent to, degrees (see --hinge-min).
    #[arg(
        long,
        value_name = "DEG",
        requires = "hinge_min",
        allow_hyphen_values = true
    )]
    pub hinge_max: Option<f64>,
    /// How far from its target the hinge may come to rest with a move still done, degrees
    /// (above 0, at most 2).
    #[arg(long, value_name = "DEG", default_value_t = DEFAULT_TOLERANCE_DEG,
          allow_hyphen_values = true)]
    pub hinge_tolerance: f64,
    /// While the scanner does not answer, keep trying for up to this many seconds (it needs up
    /// to 60 s after power-up); 0 fails at once; at most 3600.
    #[arg(long, value_name = "SECONDS", default_value_t = 0,
          value_parser = clap::value_parser!(u64).range(0..=3600))]
    pub wait_boot: u64,
}

/// The strategy names of the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StrategyArg {
    /// Continuous sweep.
    Sweep,
    /// Step-and-scan.
    Step,
}

/// Interrupted scenes (a scanner power cycle mid-sweep, a hinge fault the driver recovered
/// from) are kept, marked, and made up for, up to this many extra attempts.
const EXTRA_ATTEMPTS: u32 = 3;

/// Runs `capture`.
pub fn run(args: &CaptureArgs) -> anyhow::Result<ExitCode> {
    if args.scenes == 0 {
        bail!("--scenes 0: nothing to capture");
    }
    let baud = baud_rate(args.baud)?;
    let variant = variant(&args.variant)?;
    let capture = CaptureConfig {
        strategy: match args.strategy {
            StrategyArg::Sweep => StrategyName::Sweep,
            StrategyArg::Step => StrategyName::Step,
        },
        pitch_from_deg: args.pitch_from,
        pitch_to_deg: args.pitch_to,
        pitch_step_deg: args.pitch_step,
        variant: args.variant.clone(),
        ..CaptureConfig::default()
    };
    let settings = capture.settings().context("pitch range")?;
    // Refused before anything moves: a range beyond the limits asked for is a typo.
    let limits_deg = match (args.hinge_min, args.hinge_max) {
        (Some(min), Some(max)) => {
            let limits = check_limits_deg(min, max)
                .map_err(|m| anyhow::anyhow!("--hinge-min/--hinge-max: {m}"))?;
            let park = CaptureOptions::new(settings).park_rad.to_degrees();
            check_within_limits(limits, args.pitch_from, args.pitch_to, park)
                .map_err(|(_, m)| anyhow::anyhow!("{m}"))?;
            Some(limits)
        }
        _ => None,
    };
    let tolerance_deg = check_tolerance_deg(args.hinge_tolerance)
        .map_err(|m| anyhow::anyhow!("--hinge-tolerance: {m}"))?;
    // The corpus's lock before the devices: a service or another capture writing into the
    // same directory must be found before the hinge moves. A new directory is created (and
    // locked) only once the devices are up.
    let lock = CorpusLock::acquire_if_present(&args.out)?;
    runtime()?.block_on(async {
        let epoch = Instant::now();
        // Watched from here: a stop while the devices come up (the scanner may need a minute
        // after power-up) leaves the hinge parked, not wherever homing left it.
        let mut signals = Signals::new()?;
        let park_deg = CaptureOptions::new(settings).park_rad.to_degrees();
        let setup = HingeSetup {
            module_id: args.module_id,
            limits_deg,
            tolerance_deg,
        };
        // The hinge first: a homing run takes seconds, and the scanner's stream should not be
        // running (and dropping scans) meanwhile.
        let (mut hinge, can) = tokio::select! {
            up = connect_hinge(&args.can, setup) => up?,
            name = signals.recv() => bail!("{name} while bringing the hinge up: nothing captured"),
        };
        let wait = std::time::Duration::from_secs(args.wait_boot);
        let scanner = tokio::select! {
            up = connect_scanner(&args.lms, baud, variant, wait) => match up {
                Ok(scanner) => scanner,
                Err(e) => {
                    park_hinge(&mut hinge, park_deg).await;
                    return Err(e);
                }
            },
            name = signals.recv() => {
                park_hinge(&mut hinge, park_deg).await;
                bail!(
                    "{name} while waiting for the scanner: the hinge is parked at {park_deg:.1}°, \
                     nothing captured"
                );
            }
        };
        let (scanner, hinge) = (LmsScanner::spawn(scanner), PowerCubeHinge::new(hinge));
        let mut options = CaptureOptions::new(settings);
        options
            .notes
            .insert("lms".into(), args.lms.display().to_string());
        options.notes.insert("can".into(), can.to_string());
        let mut capturer = Capturer::new(scanner, hinge, options, epoch);
        let opened = capturer.check().map_err(anyhow::Error::new).and_then(|_| {
            let info = capturer.corpus_info();
            Ok(match lock {
                Some(lock) => Corpus::open_locked(lock, &info, StoreOptions::default())?,
                None => Corpus::open_or_create(&args.out, &info, StoreOptions::default())?,
            })
        });
        let corpus = match opened {
            Ok(corpus) => corpus,
            Err(e) => {
                // Refused once the hinge is homed (a step too fast for it, a corpus the
                // settings do not fit): parked before saying so.
                if let Err(park) = capturer.park().await {
                    errln!("tiltscand: warning: parking the hinge: {park}");
                }
                return Err(e);
            }
        };
        for r in corpus.recover()? {
            match r {
                Recovered::Closed { path, scans } => errln!(
                    "tiltscand: recovered {} ({scans} scans) left by an earlier crash, marked interrupted",
                    path.display()
                ),
                Recovered::Removed { path } => {
                    errln!(
                        "tiltscand: removed {} (its header torn by a crash)",
                        path.display()
                    );
                }
                Recovered::SetAside { path, to, reason } => errln!(
                    "tiltscand: warning: cannot read {}: {reason}; kept as {}, its scene number is not reused",
                    path.display(),
                    to.display()
                ),
            }
        }
        let (stop_tx, mut stop) = watch::channel(false);
        let signals = tokio::spawn(async move {
            let name = signals.recv().await;
            errln!("tiltscand: {name}: finishing the scan in flight");
            stop_tx.send_replace(true);
        });
        let result = capture_all(&mut capturer, &corpus, &mut stop, args.scenes).await;
        signals.abort();
        let parked = capturer.park().await;
        // The scenes are closed by now; a scanner that does not confirm the end of its stream
        // is worth a warning, not a failed capture.
        if let Err(e) = capturer.stop_streaming().await {
            errln!("tiltscand: warning: {e}");
        }
        let done = result?;
        parked?;
        if done < args.scenes {
            bail!(
                "captured {done} of {} complete scenes into {}",
                args.scenes,
                args.out.display()
            );
        }
        Ok(ExitCode::SUCCESS)
    })
}

/// Captures until `wanted` scenes are complete, a stop, or too many interruptions; returns the
/// complete scenes.
async fn capture_all<S: ScannerDevice, H: HingeDevice>(
    capturer: &mut Capturer<S, H>,
    corpus: &Corpus,
    stop: &mut watch::Receiver<bool>,
    wanted: u32,
) -> anyhow::Result<u32> {
    let tty = std::io::stderr().is_terminal();
    let mut complete = 0;
    let mut attempts = 0;
    while complete < wanted && attempts < wanted + EXTRA_ATTEMPTS && !*stop.borrow() {
        attempts += 1;
        let bar = if tty {
            let bar = ProgressBar::new(u64::from(capturer.expected_scans()?));
            bar.set_style(
                ProgressStyle::with_template(
                    "scene {prefix} [{bar:30}] {pos}/{len} scans  {msg}  {elapsed}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            bar
        } else {
            ProgressBar::hidden()
        };
        let progress_bar = bar.clone();
        let mut progress = move |p: Progress| {
            progress_bar.set_prefix(p.scene.to_string());
            progress_bar.set_length(u64::from(p.expected.max(p.scans)));
            progress_bar.set_position(u64::from(p.scans));
            progress_bar.set_message(format!("pitch {:+.2}°", p.pitch_rad.to_degrees()));
        };
        let report = capturer.capture_scene(corpus, stop, &mut progress).await;
        bar.finish_and_clear();
        let report = match report {
            Ok(report) => report,
            Err(e) => {
                // A device's failure closed the scene in flight first: say which, and why.
                if let Some(closed) = capturer.failed_scene()
                    && let SceneOutcome::Interrupted { reason } = &closed.outcome
                {
                    eprintln_interrupted(closed, reason);
                }
                return Err(e.into());
            }
        };
        match &report.outcome {
            SceneOutcome::Complete => {
                complete += 1;
                outln!(
                    "{}: {} in {:.2} s",
                    report.path.display(),
                    scans(report.scans),
                    report.duration.as_secs_f64()
                );
            }
            SceneOutcome::Interrupted { reason } => eprintln_interrupted(&report, reason),
        }
        if report.missing_scans > 0 {
            errln!(
                "tiltscand: {} missing from {} (not delivered by the scanner)",
                scans(report.missing_scans),
                report.path.display()
            );
        }
        for warning in report.scanner_warnings() {
            errln!(
                "tiltscand: the scanner reported {warning} of {}",
                report.path.display()
            );
        }
        if report.wide_brackets > 0 {
            errln!("tiltscand: {}", wide_brackets_line(&report));
        }
    }
    Ok(complete)
}

/// The stderr line for a scene closed as interrupted.
fn eprintln_interrupted(report: &SceneReport, reason: &str) {
    errln!(
        "tiltscand: {} interrupted after {}: {reason}",
        report.path.display(),
        scans(report.scans)
    );
}

/// `1 scan`, `N scans`.
fn scans(n: u32) -> String {
    if n == 1 {
        "1 scan".to_owned()
    } else {
        format!("{n} scans")
    }
}

/// The line for a scene's scans whose hinge readings were too far apart.
fn wide_brackets_line(report: &SceneReport) -> String {
    format!(
        "{} of {} had hinge readings too far apart for a precise pitch",
        scans(report.wide_brackets),
        report.path.display()
    )
}

#[cfg(test)]
mod tests {
    use super::{SceneReport, scans, wide_brackets_line};

    #[test]
    fn a_negative_step_is_a_value_for_the_range_check_not_an_unknown_flag() {
        use clap::Parser;
        #[derive(Parser)]
        struct Cli {
            #[command(flatten)]
            args: super::CaptureArgs,
        }
        let cli = Cli::try_parse_from([
            "capture",
            "--lms",
            "/dev/lms291",
            "--can",
            "socketcan:can0",
            "--out",
            "c",
            "--pitch-step",
            "-1",
        ])
        .map_err(|e| e.to_string())
        .unwrap();
        assert_eq!(cli.args.pitch_step, -1.0);
    }

    #[test]
    fn one_scan_is_a_scan() {
        assert_eq!(scans(1), "1 scan");
        assert_eq!(scans(0), "0 scans");
        assert_eq!(scans(182), "182 scans");
        let report = SceneReport {
            path: "c/scenes/000002.scan".into(),
            scans: 18,
            outcome: tiltscan_protocol::scene::SceneOutcome::Complete,
            wide_brackets: 1,
            missing_scans: 0,
            duration: std::time::Duration::from_secs(2),
            travel: std::time::Duration::ZERO,
            scanner_conditions: Vec::new(),
        };
        assert_eq!(
            wide_brackets_line(&report),
            "1 scan of c/scenes/000002.scan had hinge readings too far apart for a precise pitch"
        );
    }
}
