//! The TOML configuration of `tiltscand run`.
//!
//! Every table refuses unknown keys, so a misspelt key is one error naming it and its line
//! rather than a setting silently left at its default. See `daemon/examples/tiltscand.toml`.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use tiltscan_protocol::scene::{CaptureSettings, HingeInfo, ScanField, Strategy};
use tiltscan_protocol::sick::BaudRate;

use crate::capture::plan::{self, PlanError};
use crate::store::StoreOptions;
use crate::transport::CanUrl;

/// The whole configuration file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The scanner.
    pub lms: LmsConfig,
    /// The hinge.
    pub hinge: HingeConfig,
    /// What a capture does.
    #[serde(default)]
    pub capture: CaptureConfig,
    /// Where scenes go.
    pub corpus: CorpusConfig,
    /// The service itself.
    pub service: ServiceConfig,
}

/// `[lms]`: the scanner's serial line.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LmsConfig {
    /// The serial device, e.g. `/dev/lms291`.
    pub path: PathBuf,
    /// The line rate to run at (the scanner is found at whatever rate it is at, then switched):
    /// 9600, 19200, 38400 or 500000, checked at load.
    #[serde(default = "default_baud")]
    pub baud: u32,
}

fn default_baud() -> u32 {
    500_000
}

/// `[hinge]`: the PowerCube module on its CAN bus.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HingeConfig {
    /// The bus, `socketcan:can0` or `slcan:/dev/canable[@500k]`.
    pub can: String,
    /// The module's CAN id (1..=31).
    #[serde(default = "default_module_id")]
    pub module_id: u8,
    /// Where the hinge rests between scenes, degrees: a finite number, within the module's
    /// soft limits (checked once the module is up, [`Config::check_hinge_limits`]).
    #[serde(default)]
    pub park_deg: f64,
    /// The lowest pitch the hinge may ever be sent to, degrees; with `max_deg`, the soft
    /// limits the daemon sets on the module at start-up, within the module's own (it only
    /// narrows them). Both or neither; left out, the module's limits stay as they are.
    #[serde(default)]
    pub min_deg: Option<f64>,
    /// The highest pitch the hinge may ever be sent to, degrees (see `min_deg`).
    #[serde(default)]
    pub max_deg: Option<f64>,
    /// How far from its target the hinge may come to rest with the move still done, degrees
    /// (default [`crate::hinge::DEFAULT_TOLERANCE_DEG`], at most
    /// [`crate::hinge::MAX_TOLERANCE_DEG`]); farther off, the capture fails with the position.
    #[serde(default = "default_tolerance_deg")]
    pub tolerance_deg: f64,
}

fn default_tolerance_deg() -> f64 {
    crate::hinge::DEFAULT_TOLERANCE_DEG
}

impl HingeConfig {
    /// The soft limits asked for, degrees, once checked (both given, finite, min < max).
    pub fn limits_deg(&self) -> Result<Option<(f64, f64)>, (&'static str, String)> {
        match (self.min_deg, self.max_deg) {
            (None, None) => Ok(None),
            (Some(_), None) => Err((
                "hinge.max_deg",
                "missing: give both hinge.min_deg and hinge.max_deg, or neither".into(),
            )),
            (None, Some(_)) => Err((
                "hinge.min_deg",
                "missing: give both hinge.min_deg and hinge.max_deg, or neither".into(),
            )),
            (Some(min), Some(max)) => check_limits_deg(min, max)
                .map(Some)
                .map_err(|m| ("hinge.min_deg", m)),
        }
    }
}

/// Checks soft limits given in degrees: finite, `min < max`.
pub fn check_limits_deg(min: f64, max: f64) -> Result<(f64, f64), String> {
    if !(min.is_finite() && max.is_finite()) {
        return Err(format!(
            "{min}°..{max}°: the limits must be finite numbers of degrees"
        ));
    }
    if min >= max {
        return Err(format!(
            "{min}°..{max}°: the lower limit must be below the upper one"
        ));
    }
    Ok((min, max))
}

/// Checks that a capture range and a park pitch lie within soft limits, all in degrees; the
/// error names which one does not.
pub fn check_within_limits(
    (min, max): (f64, f64),
    from: f64,
    to: f64,
    park: f64,
) -> Result<(), (&'static str, String)> {
    let inside = |p: f64| p >= min && p <= max;
    if !(inside(from) && inside(to)) {
        return Err((
            "capture",
            format!(
                "pitch range {from}°..{to}° is outside the hinge limits asked for, \
                 {min}°..{max}°"
            ),
        ));
    }
    if !inside(park) {
        return Err((
            "hinge.park_deg",
            format!("park pitch {park}° is outside the hinge limits asked for, {min}°..{max}°"),
        ));
    }
    Ok(())
}

/// The module id the daemon assumes when none is given: 11, the tilt module of the common
/// PowerCube pan-tilt wrist (Player's `AMTEC_MODULE_TILT`), and the simulator's default.
pub const DEFAULT_MODULE_ID: u8 = 11;

fn default_module_id() -> u8 {
    DEFAULT_MODULE_ID
}

/// The capture strategy, as written in the config and on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StrategyName {
    /// Step-and-scan.
    Step,
    /// Continuous sweep.
    Sweep,
}

impl From<StrategyName> for Strategy {
    fn from(s: StrategyName) -> Self {
        match s {
            StrategyName::Step => Strategy::StepAndScan,
            StrategyName::Sweep => Strategy::ContinuousSweep,
        }
    }
}

/// `[capture]`: the sweep. Keys left out keep the thesis rig's values.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CaptureConfig {
    /// `step` or `sweep`.
    pub strategy: StrategyName,
    /// First pitch, degrees.
    pub pitch_from_deg: f64,
    /// Last pitch, degrees.
    pub pitch_to_deg: f64,
    /// Pitch between scans, degrees.
    pub pitch_step_deg: f64,
    /// The scanner variant, `ANGLE:RESOLUTION` (`100:0.25`, `100:0.5`, `100:1`, `180:0.5`,
    /// `180:1`).
    pub variant: String,
    /// Hinge polling rate during a sweep, Hz (at least 150).
    pub poll_hz: f64,
}

impl Default for CaptureConfig {
    /// The thesis rig: continuous sweep over −30°..+30° at 0.33°, 100°/0.25°, 200 Hz polling.
    fn default() -> Self {
        Self {
            strategy: StrategyName::Sweep,
            pitch_from_deg: -30.0,
            pitch_to_deg: 30.0,
            pitch_step_deg: 0.33,
            variant: "100:0.25".into(),
            poll_hz: 200.0,
        }
    }
}

impl CaptureConfig {
    /// The settings as stored in scene headers, checked by the planner.
    pub fn settings(&self) -> Result<CaptureSettings, PlanError> {
        let settings = CaptureSettings {
            strategy: self.strategy.into(),
            pitch_from_rad: self.pitch_from_deg.to_radians(),
            pitch_to_rad: self.pitch_to_deg.to_radians(),
            pitch_step_rad: self.pitch_step_deg.to_radians(),
        };
        plan::step_pitches(
            settings.pitch_from_rad,
            settings.pitch_to_rad,
            settings.pitch_step_rad,
        )?;
        Ok(settings)
    }
}

/// A variant string that is not one the LMS2xx has.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("variant {0:?} is not one the LMS2xx has: use 100:0.25, 100:0.5, 100:1, 180:0.5 or 180:1")]
pub struct BadVariant(pub String);

/// Parses `ANGLE:RESOLUTION` (degrees) into the variant's field.
pub fn parse_variant(text: &str) -> Result<ScanField, BadVariant> {
    let bad = || BadVariant(text.to_owned());
    let (angle, res) = text.split_once(':').ok_or_else(bad)?;
    let angle: u16 = angle.trim().parse().map_err(|_| bad())?;
    let centideg = match res.trim() {
        "0.25" => 25,
        "0.5" | "0.50" => 50,
        "1" | "1.0" | "1.00" => 100,
        _ => return Err(bad()),
    };
    ScanField::variant(angle, centideg).ok_or_else(bad)
}

/// `[corpus]`: the output directory.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CorpusConfig {
    /// The corpus directory (created if missing).
    pub dir: PathBuf,
    /// Fsync a scene file after this many scans (0: only at close).
    #[serde(default = "default_sync")]
    pub sync_every_scans: u32,
}

fn default_sync() -> u32 {
    StoreOptions::default().sync_every_scans
}

/// How the service logs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogFormat {
    /// Lines for people (journalctl, a terminal).
    #[default]
    Human,
    /// One JSON object per line, for log collectors.
    Json,
}

/// `[service]`: the control socket and logging.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServiceConfig {
    /// The control socket's path.
    pub socket: PathBuf,
    /// `human` or `json`.
    #[serde(default)]
    pub log_format: LogFormat,
}

/// A configuration file that cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("cannot read config {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file is not valid TOML or has an unknown or ill-typed key (the message names the
    /// key, line and column).
    #[error("config {}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message, with line and column.
        message: String,
    },
    /// A value parses but makes no sense.
    #[error("config {}: {field}: {message}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The offending key, e.g. `capture.variant`.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
}

impl Config {
    /// Reads and checks a config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and checks config text; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            message: one_line(&e),
        })?;
        let invalid = |field, message: String| ConfigError::Invalid {
            path: path.to_path_buf(),
            field,
            message,
        };
        config
            .capture
            .settings()
            .map_err(|e| invalid("capture", e.to_string()))?;
        parse_variant(&config.capture.variant)
            .map_err(|e| invalid("capture.variant", e.to_string()))?;
        if BaudRate::from_bits_per_second(config.lms.baud).is_none() {
            return Err(invalid(
                "lms.baud",
                format!(
                    "{} baud: the LMS2xx runs at 9600, 19200, 38400 or 500000",
                    config.lms.baud
                ),
            ));
        }
        if !(config.capture.poll_hz >= 150.0 && config.capture.poll_hz <= 2000.0) {
            return Err(invalid(
                "capture.poll_hz",
                format!(
                    "{} Hz: the hinge must be polled at 150..2000 Hz to time-stamp scans",
                    config.capture.poll_hz
                ),
            ));
        }
        config
            .hinge
            .can
            .parse::<CanUrl>()
            .map_err(|e| invalid("hinge.can", e.to_string()))?;
        // Like the capture range: a number here, the module's limits once it is up.
        if !config.hinge.park_deg.is_finite() {
            return Err(invalid(
                "hinge.park_deg",
                format!(
                    "{} must be a finite number of degrees",
                    config.hinge.park_deg
                ),
            ));
        }
        if let Some(limits) = config
            .hinge
            .limits_deg()
            .map_err(|(field, message)| invalid(field, message))?
        {
            check_within_limits(
                limits,
                config.capture.pitch_from_deg,
                config.capture.pitch_to_deg,
                config.hinge.park_deg,
            )
            .map_err(|(field, message)| invalid(field, message))?;
        }
        crate::hinge::check_tolerance_deg(config.hinge.tolerance_deg)
            .map_err(|m| invalid("hinge.tolerance_deg", m))?;
        if !(1..=31).contains(&config.hinge.module_id) {
            return Err(invalid(
                "hinge.module_id",
                format!(
                    "{} is not a PowerCube module id (1..=31)",
                    config.hinge.module_id
                ),
            ));
        }
        Ok(config)
    }

    /// Checks the keys that depend on the module against its soft limits, once it is up:
    /// `hinge.park_deg` must lie within them. `path` names the config file in the error.
    pub fn check_hinge_limits(&self, path: &Path, hinge: &HingeInfo) -> Result<(), ConfigError> {
        let park = self.hinge.park_deg;
        let (min, max) = (hinge.min_rad.to_degrees(), hinge.max_rad.to_degrees());
        if !(park >= min && park <= max) {
            return Err(ConfigError::Invalid {
                path: path.to_path_buf(),
                field: "hinge.park_deg",
                message: format!(
                    "{park}° is outside the hinge's limits {min:.2}°..{max:.2}°; park within \
                     them or widen the module's soft limits"
                ),
            });
        }
        Ok(())
    }

    /// The store options.
    pub fn store_options(&self) -> StoreOptions {
        StoreOptions {
            sync_every_scans: self.corpus.sync_every_scans,
        }
    }
}

/// The toml error as one line: `line 3, column 1: unknown field `x`, expected ...`.
fn one_line(e: &toml::de::Error) -> String {
    let message = e.message().replace('\n', " ");
    match e.span() {
        Some(_) => {
            // toml's Display puts "TOML parse error at line L, column C" first; keep that.
            let full = e.to_string();
            let location = full.lines().next().unwrap_or_default();
            let location = location.trim_start_matches("TOML parse error at ");
            format!("{location}: {message}")
        }
        None => message,
    }
}
