//! `tiltscand probe`: find both devices and say what they are and how they are.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use serde_json::json;

use super::{HingeSetup, baud_rate, connect_hinge, connect_scanner, runtime, variant};

/// What to probe.
#[derive(Debug, clap::Args)]
pub struct ProbeArgs {
    /// The scanner's serial device.
    #[arg(long, value_name = "PATH")]
    pub lms: PathBuf,
    /// The hinge's CAN bus: `socketcan:IFACE` or `slcan:DEVICE[@BITRATE]`.
    #[arg(long, value_name = "URL")]
    pub can: String,
    /// The hinge's CAN module id.
    #[arg(long, value_name = "N", default_value_t = tiltscan_daemon::config::DEFAULT_MODULE_ID)]
    pub module_id: u8,
    /// The rate to leave the scanner at (it is found at whatever rate it is at).
    #[arg(long, value_name = "BAUD", default_value_t = 500_000)]
    pub baud: u32,
    /// The scanner variant to set, ANGLE:RESOLUTION.
    #[arg(long, value_name = "A:R", default_value = "100:0.25")]
    pub variant: String,
    /// While the scanner does not answer, keep trying for up to this many seconds (it needs up
    /// to 60 s after power-up); 0 fails at once; at most 3600.
    #[arg(long, value_name = "SECONDS", default_value_t = 0,
          value_parser = clap::value_parser!(u64).range(0..=3600))]
    pub wait_boot: u64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Runs `probe`.
pub fn run(args: &ProbeArgs) -> anyhow::Result<ExitCode> {
    let baud = baud_rate(args.baud)?;
    let variant = variant(&args.variant)?;
    runtime()?.block_on(async {
        let wait = std::time::Duration::from_secs(args.wait_boot);
        let scanner = connect_scanner(&args.lms, baud, variant, wait).await?;
        let (mut hinge, can) = connect_hinge(
            &args.can,
            HingeSetup {
                module_id: args.module_id,
                limits_deg: None,
                tolerance_deg: tiltscan_daemon::hinge::DEFAULT_TOLERANCE_DEG,
            },
        )
        .await?;
        let state = hinge.state().await?;
        let position = hinge.position().await?;
        let s = scanner.info();
        let h = hinge.info().clone();
        let software = String::from_utf8_lossy(&s.status.software_version)
            .trim_end_matches('\0')
            .trim()
            .to_owned();
        let conditions: Vec<String> = s
            .status_byte
            .conditions()
            .iter()
            .map(ToString::to_string)
            .collect();
        let units = format!("{:?}", s.config.units);
        let mode = format!("{:?}", s.config.measuring_mode);
        let mode_code = s.config.measuring_mode.code();
        let out = std::io::stdout();
        let mut out = out.lock();
        if args.json {
            let v = json!({
                "scanner": {
                    "port": args.lms,
                    "type": s.type_string,
                    "found_at_baud": s.found_at.bits_per_second(),
                    "baud": s.baud.bits_per_second(),
                    "variant": {
                        "angle_deg": s.variant.angle.degrees(),
                        "resolution_centideg": s.variant.resolution.centidegrees(),
                    },
                    "units": units,
                    "measuring_mode": mode,
                    "software": software,
                    "device_status": s.status.device_status,
                    "status_byte": s.status_byte.0,
                    "conditions": conditions,
                    "ok": s.status.device_status == 0 && conditions.is_empty(),
                },
                "hinge": {
                    "bus": can.to_string(),
                    "module_id": args.module_id,
                    "firmware": h.firmware,
                    "serial": h.serial,
                    "state": state.to_string(),
                    "position_deg": f64::from(position).to_degrees(),
                    "min_deg": f64::from(h.limits.min).to_degrees(),
                    "max_deg": f64::from(h.limits.max).to_degrees(),
                    "max_velocity_deg_s": f64::from(h.max_velocity).to_degrees(),
                    "max_acceleration_deg_s2": f64::from(h.max_acceleration).to_degrees(),
                    "config": h.config.to_string(),
                    "repaired": h.repaired.to_string(),
                },
            });
            writeln!(out, "{v}")?;
        } else {
            writeln!(out, "scanner  {}", args.lms.display())?;
            writeln!(out, "  type      {}", s.type_string)?;
            writeln!(
                out,
                "  baud      {} (found at {})",
                s.baud.bits_per_second(),
                s.found_at.bits_per_second()
            )?;
            writeln!(
                out,
                "  variant   {}° at {}°",
                s.variant.angle.degrees(),
                f64::from(s.variant.resolution.centidegrees()) / 100.0
            )?;
            writeln!(out, "  units     {units}, {}", mode_text(mode_code))?;
            writeln!(
                out,
                "  status    {} (software {software})",
                match (s.status.device_status, conditions.is_empty()) {
                    (0, true) => "ok".to_owned(),
                    (0, false) => format!(
                        "{} (status byte {:02X}h)",
                        conditions.join(", "),
                        s.status_byte.0
                    ),
                    (d, _) => format!("DEFECTIVE, device status {d}"),
                }
            )?;
            writeln!(out, "hinge    module {} on {can}", args.module_id)?;
            writeln!(out, "  firmware  0x{:04X}, serial {}", h.firmware, h.serial)?;
            writeln!(out, "  state     {state}")?;
            writeln!(out, "  position  {:.3}°", f64::from(position).to_degrees())?;
            writeln!(
                out,
                "  limits    {:.2}° .. {:.2}°, max {:.1}°/s, {:.1}°/s²",
                f64::from(h.limits.min).to_degrees(),
                f64::from(h.limits.max).to_degrees(),
                f64::from(h.max_velocity).to_degrees(),
                f64::from(h.max_acceleration).to_degrees()
            )?;
            writeln!(
                out,
                "  config    {}",
                config_text(
                    &h.config.to_string(),
                    h.repaired.bits() != 0,
                    &h.repaired.to_string()
                )
            )?;
        }
        Ok(ExitCode::SUCCESS)
    })
}

/// The measuring mode as the README and the telegram listing name it: `measuring mode 00h`.
fn mode_text(code: u8) -> String {
    format!("measuring mode {code:02X}h")
}

/// The hinge's config word, and what was repaired at start-up only when something was.
fn config_text(config: &str, any_repaired: bool, repaired: &str) -> String {
    if any_repaired {
        format!("{config} (repaired: {repaired})")
    } else {
        config.to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::{config_text, mode_text};

    #[test]
    fn the_probe_names_the_mode_by_its_code_and_repairs_only_when_made() {
        assert_eq!(mode_text(0), "measuring mode 00h");
        assert_eq!(mode_text(0x3F), "measuring mode 3Fh");
        assert_eq!(config_text("0x0", false, "0x0"), "0x0");
        assert_eq!(config_text("0x1000", true, "0x8"), "0x1000 (repaired: 0x8)");
    }
}
