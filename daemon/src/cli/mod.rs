//! The subcommands that talk to devices (`probe`, `capture` and `run`) or to the service
//! (`ctl`).

pub mod capture;
pub mod ctl;
pub mod probe;
pub mod run;

use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use tiltscan_daemon::config::parse_variant;
use tiltscan_daemon::hinge::{self, Hinge, HingeConfig, Limits};
use tiltscan_daemon::lms::{LmsConfig, LmsDriver};
use tiltscan_daemon::transport::SerialPortLink;
use tiltscan_daemon::transport::can::{AnyCanBus, CanUrl};
use tiltscan_protocol::powercube::ModuleId;
use tiltscan_protocol::sick::{BaudRate, Resolution, ScanAngle, Variant};

/// The scanner's rate: one the LMS2xx has, or a clear error.
pub fn baud_rate(bps: u32) -> anyhow::Result<BaudRate> {
    BaudRate::from_bits_per_second(bps)
        .with_context(|| format!("{bps} baud: the LMS2xx runs at 9600, 19200, 38400 or 500000"))
}

/// `ANGLE:RESOLUTION` as the scanner's variant.
pub fn variant(text: &str) -> anyhow::Result<Variant> {
    let field = parse_variant(text)?;
    let angle = if field.first_centideg == 0 {
        ScanAngle::Deg180
    } else {
        ScanAngle::Deg100
    };
    let resolution = match field.step_centideg {
        25 => Resolution::Deg0_25,
        50 => Resolution::Deg0_5,
        _ => Resolution::Deg1,
    };
    Ok(Variant { angle, resolution })
}

/// Opens the scanner's port and runs baud detection, switching and the init sequence; while the
/// scanner does not answer, tries again for up to `wait` (it needs up to 60 s after power-up).
pub async fn connect_scanner(
    path: &Path,
    baud: BaudRate,
    variant: Variant,
    wait: Duration,
) -> anyhow::Result<LmsDriver<SerialPortLink>> {
    let name = path.to_string_lossy();
    let link = SerialPortLink::open(&name, baud.bits_per_second())?;
    let config = LmsConfig {
        baud,
        variant,
        connect_wait: wait,
        ..LmsConfig::default()
    };
    LmsDriver::connect(link, config).await.map_err(|e| {
        let context = scanner_context(&name, wait, &e);
        anyhow::Error::new(e).context(context)
    })
}

/// What a failed connection to the scanner on `name` is prefixed with: the wait only when it
/// ran out, i.e. on an error the driver keeps retrying (no answer, a timeout, lost after the
/// rate switch). Any other error (a stuck rate, a refusal) comes at once, however long the
/// wait.
fn scanner_context(name: &str, wait: Duration, e: &tiltscan_daemon::lms::LmsError) -> String {
    if wait.is_zero() || !e.is_retryable() {
        format!("scanner on {name}")
    } else {
        format!(
            "scanner on {name}, after waiting {} s for it",
            wait.as_secs()
        )
    }
}

/// How long `run` waits for a scanner that does not answer yet: its boot time. The service
/// starts with the robot, and a scanner powered up at the same moment answers only after up
/// to 60 s (reference §3.2); failing at once would make systemd restart the daemon (and home
/// the hinge again) every few seconds until it does.
pub fn service_boot_wait() -> Duration {
    LmsConfig::default().power_on_wait
}

/// Which hinge module, and the soft limits to set on it (degrees, checked: finite, min < max;
/// `None` keeps the module's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HingeSetup {
    /// The module's CAN id.
    pub module_id: u8,
    /// The soft limits to set, degrees.
    pub limits_deg: Option<(f64, f64)>,
    /// How far from its target the hinge may come to rest, degrees (checked).
    pub tolerance_deg: f64,
}

/// Opens the CAN bus (finding an slcan adapter's bit rate when the URL gives none) and brings
/// the hinge module up (reset, config check, home, limits). Returns the hinge and the bus's
/// URL with its rate.
pub async fn connect_hinge(
    url: &str,
    setup: HingeSetup,
) -> anyhow::Result<(Hinge<AnyCanBus>, CanUrl)> {
    let url: CanUrl = url.parse()?;
    let module_id = setup.module_id;
    let id =
        ModuleId::new(module_id).map_err(|e| anyhow::anyhow!("--module-id {module_id}: {e}"))?;
    #[allow(clippy::cast_possible_truncation)] // the module works in f32
    let limits = setup.limits_deg.map(|(min, max)| Limits {
        min: min.to_radians() as f32,
        max: max.to_radians() as f32,
    });
    // The driver's errors name the module and the bus already.
    let (bus, found) = hinge::open_bus(&url, id).await?;
    let hinge = Hinge::connect(
        bus,
        HingeConfig {
            limits,
            tolerance: hinge::tolerance_rad(setup.tolerance_deg),
            ..HingeConfig::new(id)
        },
    )
    .await?;
    Ok((hinge, found))
}

/// Moves the hinge to its park pitch and waits for it there; a failure is logged (the command
/// is exiting anyway).
pub async fn park_hinge(hinge: &mut Hinge<AnyCanBus>, park_deg: f64) {
    #[allow(clippy::cast_possible_truncation)] // the module works in f32
    match hinge.move_to(park_deg.to_radians() as f32).await {
        Ok(_) => tracing::info!(park_deg, "hinge parked"),
        Err(e) => tracing::warn!(%e, park_deg, "parking the hinge"),
    }
}

/// SIGTERM and SIGINT, watched from the moment this is made: until then either kills the
/// process (exit 143 or 130) without parking the hinge or removing the control socket.
pub struct Signals {
    term: tokio::signal::unix::Signal,
    int: tokio::signal::unix::Signal,
}

impl Signals {
    /// Starts watching both signals (inside the runtime).
    pub fn new() -> anyhow::Result<Self> {
        use tokio::signal::unix::{SignalKind, signal};
        Ok(Self {
            term: signal(SignalKind::terminate()).context("cannot watch SIGTERM")?,
            int: signal(SignalKind::interrupt()).context("cannot watch SIGINT")?,
        })
    }

    /// Resolves once SIGTERM or SIGINT arrives (one already arrived is not lost), with its
    /// name.
    pub async fn recv(&mut self) -> &'static str {
        tokio::select! {
            _ = self.term.recv() => "SIGTERM",
            _ = self.int.recv() => "SIGINT",
        }
    }
}

/// The runtime of both drivers' tasks and the engine: one thread.
///
/// The work is a few hundred small wake-ups a second (serial chunks, CAN replies, the poll
/// clock) and each costs far more as a cross-thread hand-off than its processing: on two
/// worker threads plus the main thread the daemon used twice the CPU. Nothing needs a second
/// thread: the serial reader threads time-stamp bytes as they arrive, so a scan's time does
/// not depend on when its task runs.
pub fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}

#[cfg(test)]
mod tests {
    use super::*;
    use tiltscan_daemon::lms::LmsError;

    #[test]
    fn only_an_error_the_wait_ran_out_on_says_it_waited() {
        let wait = Duration::from_secs(60);
        let silent = LmsError::NoAnswerAtAnyBaud {
            port: "/dev/pts/1".into(),
            tried: vec![9600],
        };
        assert_eq!(
            scanner_context("/dev/pts/1", wait, &silent),
            "scanner on /dev/pts/1, after waiting 60 s for it"
        );
        // A unit stuck at its rate says so after a few seconds, not after the wait.
        let stuck = LmsError::BaudSwitchIgnored {
            requested: 500_000,
            stays_at: 38_400,
        };
        assert_eq!(
            scanner_context("/dev/pts/1", wait, &stuck),
            "scanner on /dev/pts/1"
        );
        assert_eq!(
            scanner_context("/dev/pts/1", Duration::ZERO, &silent),
            "scanner on /dev/pts/1"
        );
    }
}
