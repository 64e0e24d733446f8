//! `tiltscand run`: the service.

use std::path::Path;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context;
use tiltscan_daemon::capture::drivers::{LmsScanner, PowerCubeHinge};
use tiltscan_daemon::capture::{CaptureOptions, Capturer, HingeDevice, ScannerDevice};
use tiltscan_daemon::config::{Config, LogFormat};
use tiltscan_daemon::service::{
    self, CaptureJob, Worker, bind_socket, capture_job, run_job, serve,
};
use tiltscan_daemon::store::{Corpus, CorpusLock};
use tiltscan_daemon::transport::can::AnyCanBus;
use tiltscan_protocol::corpus::CorpusInfo;
use tokio::sync::watch;
use tokio::time::Instant;
use tracing::{error, info, warn};

use super::{
    HingeSetup, Signals, baud_rate, connect_hinge, connect_scanner, park_hinge, runtime,
    service_boot_wait, variant,
};

/// Logs to stderr, human or JSON, at the level `RUST_LOG` names (default `info`). Colours only
/// on a terminal (and not with `NO_COLOR` set): the journal and log files get plain text, not
/// escape sequences.
pub fn init_logging(format: LogFormat, default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(colours(
            std::io::IsTerminal::is_terminal(&std::io::stderr()),
            std::env::var_os("NO_COLOR").as_deref(),
        ))
        .with_writer(std::io::stderr);
    // A second initialisation (never in the binary) would only be refused.
    let _ = match format {
        LogFormat::Human => builder.try_init(),
        LogFormat::Json => builder.json().try_init(),
    };
}

/// Whether human-readable logs are coloured: on a terminal, unless `NO_COLOR` is set to
/// anything but the empty string (no-color.org).
fn colours(terminal: bool, no_color: Option<&std::ffi::OsStr>) -> bool {
    terminal && no_color.is_none_or(|v| v.is_empty())
}

/// The exit status of a start-up error no restart can cure: a config that does not fit
/// itself, the corpus it names, the module or the scanner (sysexits' `EX_CONFIG`). The systemd
/// unit lists it in `RestartPreventExitStatus=`, so such a service stops once, with the error
/// in the journal, instead of resetting the hinge every few seconds forever, and, for a
/// scanner that does not take the configuration, writing its EEPROM at every start: a write
/// every 5 s would use up the EEPROM's write cycles in days.
pub const EXIT_CONFIG: u8 = 78;

/// Whether `e` is an error of the config rather than of the devices or the disk: see
/// [`EXIT_CONFIG`].
pub fn is_configuration_error(e: &anyhow::Error) -> bool {
    use tiltscan_daemon::capture::CaptureError;
    use tiltscan_daemon::config::ConfigError;
    use tiltscan_daemon::hinge::HingeError;
    use tiltscan_daemon::lms::LmsError;
    use tiltscan_daemon::store::StoreError;
    use tiltscan_daemon::transport::SerialError;
    e.chain().any(|cause| {
        matches!(
            cause.downcast_ref::<ConfigError>(),
            Some(ConfigError::Parse { .. } | ConfigError::Invalid { .. })
        ) || matches!(
            cause.downcast_ref::<StoreError>(),
            Some(StoreError::BadCorpus { .. })
        ) || matches!(
            cause.downcast_ref::<CaptureError>(),
            Some(
                CaptureError::OutOfLimits { .. }
                    | CaptureError::SweepTooFast { .. }
                    | CaptureError::Plan(_)
            )
        ) || matches!(
            cause.downcast_ref::<HingeError>(),
            Some(
                HingeError::LimitsBeyondModule { .. }
                    | HingeError::OutsideLimits { .. }
                    | HingeError::BadSetting(_)
            )
        ) || matches!(
            cause.downcast_ref::<LmsError>(),
            Some(
                LmsError::ConfigRejected { .. }
                    | LmsError::VariantRefused { .. }
                    | LmsError::BaudSwitchIgnored { .. }
                    | LmsError::InvalidConfig { .. }
                    | LmsError::PasswordRejected
                    | LmsError::Serial(SerialError::BaudRejected { .. })
            )
        ) || matches!(
            cause.downcast_ref::<SerialError>(),
            Some(SerialError::BaudRejected { .. })
        )
    })
}

/// Runs the service with the config at `path`; the socket is removed at exit, also when the
/// devices cannot be brought up or a signal stops the start-up.
pub fn run(path: &Path) -> anyhow::Result<ExitCode> {
    let config = Config::load(path)?;
    init_logging(config.service.log_format, "info");
    let baud = baud_rate(config.lms.baud).context("config [lms] baud")?;
    let variant = variant(&config.capture.variant)?;
    let settings = config.capture.settings()?;
    let rt = runtime()?;
    let code = rt.block_on(async {
        // Before anything that takes time or leaves something behind: from here on a SIGTERM
        // (systemd's stop) or Ctrl-C ends the service cleanly, also while it homes the hinge
        // or waits up to a minute for the scanner to boot.
        let mut signals = Signals::new()?;
        let epoch = Instant::now();
        // The socket first: a second daemon must fail before touching the devices.
        // Its errors name it.
        let listener = bind_socket(&config.service.socket).await?;
        let start = Start {
            path,
            config: &config,
            settings,
            baud,
            variant,
            epoch,
        };
        let code = start_and_serve(&start, listener, &mut signals).await;
        let _ = std::fs::remove_file(&config.service.socket);
        code
    });
    // Without waiting for a corpus open that a signal cut short and that still waits for the
    // disk: the store is crash-safe, and the next start recovers what it left.
    rt.shutdown_background();
    code
}

/// What the service is started with.
struct Start<'a> {
    path: &'a Path,
    config: &'a Config,
    settings: tiltscan_protocol::scene::CaptureSettings,
    baud: tiltscan_protocol::sick::BaudRate,
    variant: tiltscan_protocol::sick::Variant,
    epoch: Instant,
}

/// Serves the control socket at once (`status` says `starting` while the devices come up),
/// brings the devices up, opens the corpus and serves captures until a signal or a fatal
/// device error.
async fn start_and_serve(
    start: &Start<'_>,
    listener: tokio::net::UnixListener,
    signals: &mut Signals,
) -> anyhow::Result<ExitCode> {
    let (job, worker) = capture_job();
    // A client asking while the scanner boots (up to a minute) gets an answer, not a wait
    // for one that never comes.
    job.starting();
    let (shutdown_tx, shutdown) = watch::channel(false);
    let server = tokio::spawn(serve(
        listener,
        Arc::new(job.clone()) as Arc<dyn service::Control>,
        shutdown,
    ));
    let outcome = match bring_up(start, signals).await {
        Ok(Some((capturer, corpus))) => {
            job.ready();
            info!(
                socket = %start.config.service.socket.display(),
                corpus = %start.config.corpus.dir.display(),
                "tiltscand ready"
            );
            serve_until_signal(job, worker, capturer, corpus, signals).await
        }
        Ok(None) => Ok(ExitCode::SUCCESS),
        Err(e) => {
            // The clients asking meanwhile are told why, not that the service was stopped.
            job.failed_to_start(format!("{e:#}"));
            Err(e)
        }
    };
    shutdown_tx.send_replace(true);
    let _ = server.await;
    outcome
}

/// The devices brought up and the corpus opened; `None` when a signal came first (the hinge
/// parked if it was up).
async fn bring_up(
    start: &Start<'_>,
    signals: &mut Signals,
) -> anyhow::Result<Option<(Capturer<LmsScanner, PowerCubeHinge<AnyCanBus>>, Corpus)>> {
    let config = start.config;
    // The corpus's lock before the devices: a `tiltscand capture` writing into the same
    // directory must be found before the hinge moves. A new directory is created (and locked)
    // only once the devices are up.
    let lock = CorpusLock::acquire_if_present(&config.corpus.dir)?;
    let setup = HingeSetup {
        module_id: config.hinge.module_id,
        // Checked when the config was loaded.
        limits_deg: config.hinge.limits_deg().ok().flatten(),
        tolerance_deg: config.hinge.tolerance_deg,
    };
    // The hinge first: a homing run takes seconds, and the scanner's stream should not be
    // running (and dropping scans) meanwhile.
    let (mut hinge, _can) = tokio::select! {
        up = connect_hinge(&config.hinge.can, setup) => up?,
        name = signals.recv() => {
            info!(signal = name, "stopped while bringing the hinge up; exiting");
            return Ok(None);
        }
    };
    let connected = tokio::select! {
        up = connect_scanner(&config.lms.path, start.baud, start.variant, service_boot_wait()) => {
            up.map_err(Some)
        }
        name = signals.recv() => {
            info!(signal = name, "stopped while waiting for the scanner; parking the hinge and exiting");
            Err(None)
        }
    };
    let scanner = match connected {
        Ok(scanner) => scanner,
        Err(e) => {
            // The hinge is up: leave it parked, as any other exit does.
            park_hinge(&mut hinge, config.hinge.park_deg).await;
            return e.map_or(Ok(None), Err);
        }
    };
    let mut options = CaptureOptions::new(start.settings);
    options.park_rad = config.hinge.park_deg.to_radians();
    options.poll_interval = std::time::Duration::from_secs_f64(1.0 / config.capture.poll_hz);
    let mut capturer = Capturer::new(
        LmsScanner::spawn(scanner),
        PowerCubeHinge::new(hinge),
        options,
        start.epoch,
    );
    let checked = capturer
        .check()
        .map_err(anyhow::Error::new)
        .and_then(|_| Ok(config.check_hinge_limits(start.path, &capturer.hinge().info())?));
    let opened = match checked {
        Ok(()) => tokio::select! {
            opened = open_corpus(lock, config, capturer.corpus_info()) => opened.map(Some),
            name = signals.recv() => {
                info!(signal = name, "stopped while opening the corpus; parking the hinge and exiting");
                Ok(None)
            }
        },
        Err(e) => Err(e),
    };
    match opened {
        Ok(Some(corpus)) => Ok(Some((capturer, corpus))),
        other => {
            // The hinge is up: leave it parked (a park pitch outside its limits is refused
            // here, and stays where it is).
            match capturer.park().await {
                Ok(()) => info!(park_deg = config.hinge.park_deg, "hinge parked"),
                Err(park) => warn!(e = %park, "parking the hinge"),
            }
            other.map(|_| None)
        }
    }
}

/// Opens (or creates) the corpus and recovers the scenes a crash left unfinished, on one of
/// tokio's blocking threads: recovery reads every `.partial` scene and fsyncs, which on a slow
/// SD card takes long enough that `status` on the single-threaded runtime would time out.
async fn open_corpus(
    lock: Option<CorpusLock>,
    config: &Config,
    info: CorpusInfo,
) -> anyhow::Result<Corpus> {
    let dir = config.corpus.dir.clone();
    let options = config.store_options();
    let open = move || -> anyhow::Result<Corpus> {
        let corpus = match lock {
            Some(lock) => Corpus::open_locked(lock, &info, options)?,
            None => Corpus::open_or_create(&dir, &info, options)?,
        };
        for r in corpus.recover()? {
            service::log_recovered(&r, "a crash");
        }
        Ok(corpus)
    };
    tokio::task::spawn_blocking(open)
        .await
        .unwrap_or_else(|e| Err(anyhow::anyhow!("the thread opening the corpus failed: {e}")))
}

async fn serve_until_signal<S: ScannerDevice + 'static, H: HingeDevice + 'static>(
    job: CaptureJob,
    worker: Worker,
    mut capturer: Capturer<S, H>,
    corpus: Corpus,
    signals: &mut Signals,
) -> anyhow::Result<ExitCode> {
    let mut worker = tokio::spawn(async move { run_job(worker, &mut capturer, &corpus).await });
    tokio::select! {
        name = signals.recv() => {
            info!(signal = name, "finishing the scan in flight, then parking and exiting");
            job.shutdown();
            match (&mut worker).await {
                Ok(None) => Ok(ExitCode::SUCCESS),
                Ok(Some(e)) => Err(anyhow::Error::new(e)),
                Err(e) => Err(anyhow::anyhow!("capture task failed: {e}")),
            }
        }
        ended = &mut worker => match ended {
            // A fatal device error: exit non-zero so the supervisor restarts the daemon, which
            // re-initialises both devices.
            Ok(Some(e)) => {
                error!(%e, "a device failed for good; exiting");
                Err(anyhow::Error::new(e))
            }
            Ok(None) => Ok(ExitCode::SUCCESS),
            Err(e) => Err(anyhow::anyhow!("capture task failed: {e}")),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::{colours, is_configuration_error, service_boot_wait};

    #[test]
    fn errors_of_the_config_are_told_from_those_of_the_devices() {
        use tiltscan_daemon::capture::CaptureError;
        use tiltscan_daemon::store::StoreError;
        let bad_corpus = anyhow::Error::new(StoreError::BadCorpus {
            path: "/c/corpus.toml".into(),
            reason: "the corpus's scenes are a sweep over ...; capture into another directory"
                .into(),
        });
        assert!(is_configuration_error(&bad_corpus));
        let range = anyhow::Error::new(CaptureError::OutOfLimits {
            from: -30.0,
            to: 30.0,
            min: -20.0,
            max: 20.0,
        })
        .context("starting");
        assert!(is_configuration_error(&range));
        let too_fast = anyhow::Error::new(CaptureError::SweepTooFast {
            step: 1.0,
            velocity: 75.1,
            max_velocity: 57.3,
            interval_ms: 13.32,
            max_step: 0.76,
        });
        assert!(
            is_configuration_error(&too_fast),
            "the same at every restart"
        );
        let config = tiltscan_daemon::config::Config::parse("x", std::path::Path::new("a.toml"))
            .map_err(anyhow::Error::new)
            .unwrap_err();
        assert!(is_configuration_error(&config));
        // A scanner that does not take the configuration would get an EEPROM write at every
        // restart.
        use tiltscan_daemon::lms::LmsError;
        let refused = anyhow::Error::new(LmsError::ConfigRejected {
            detail: "its F7h reply says the write was not accepted".into(),
        })
        .context("scanner on /dev/lms291");
        assert!(is_configuration_error(&refused));
        let variant = anyhow::Error::new(LmsError::VariantRefused {
            angle: 180,
            resolution_centideg: 25,
        });
        assert!(is_configuration_error(&variant));
        // A unit stuck at its rate stays there at every restart (each homing the hinge): the
        // error says to configure that rate or power-cycle the unit.
        let stuck = anyhow::Error::new(LmsError::BaudSwitchIgnored {
            requested: 500_000,
            stays_at: 38_400,
        })
        .context("scanner on /dev/lms291");
        assert!(is_configuration_error(&stuck));
        // So is an adapter that cannot do the rate, when opening the port and when switching.
        use tiltscan_daemon::transport::SerialError;
        let rejected = || SerialError::BaudRejected {
            path: "/dev/lms291".into(),
            requested: 500_000,
            detail: "EINVAL".into(),
        };
        assert!(is_configuration_error(&anyhow::Error::new(rejected())));
        assert!(is_configuration_error(
            &anyhow::Error::new(LmsError::Serial(rejected())).context("scanner on /dev/lms291")
        ));
        // Devices and disks may come back: a restart is right for them.
        let io = anyhow::Error::new(std::io::Error::other("no such device"));
        assert!(!is_configuration_error(&io));
        let silent = anyhow::Error::new(LmsError::LostAfterBaudSwitch { requested: 500_000 });
        assert!(!is_configuration_error(&silent), "a scanner may come back");
        let missing = tiltscan_daemon::config::Config::load(std::path::Path::new("/nonexistent"))
            .map_err(anyhow::Error::new)
            .unwrap_err();
        assert!(
            !is_configuration_error(&missing),
            "a file not there yet may appear"
        );
    }

    #[test]
    fn the_service_waits_the_scanners_boot_time() {
        // The LMS answers up to 60 s after power-up (reference §3.2); `probe` and `capture`
        // wait only with --wait-boot.
        assert_eq!(service_boot_wait(), std::time::Duration::from_secs(60));
    }

    #[test]
    fn logs_are_coloured_only_on_a_terminal_without_no_color() {
        assert!(colours(true, None));
        assert!(
            colours(true, Some("".as_ref())),
            "an empty NO_COLOR is unset"
        );
        assert!(!colours(true, Some("1".as_ref())));
        assert!(!colours(false, None), "the journal, a pipe or a file");
    }
}
