//! `tiltscand`: the capture daemon.

use std::fs::File;
use std::io::{self, BufWriter, Read};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use tiltscan_daemon::decode::{self, DecodeError, DecodeOptions, Format};
use tiltscan_protocol::errln;

mod cli;

/// Capture daemon for a SICK LMS291 laser scanner tilted by an Amtec PowerCube hinge.
#[derive(Parser, Debug)]
#[command(
    name = "tiltscand",
    version,
    about,
    after_help = "Examples:\n  \
        tiltscand probe --lms /dev/lms291 --can slcan:/dev/canable@500k\n  \
        tiltscand capture --lms /dev/lms291 --can socketcan:can0 --out corpus --scenes 3\n  \
        tiltscand run --config /etc/tiltscand/tiltscand.toml\n  \
        tiltscand ctl --config /etc/tiltscand/tiltscand.toml capture 2 --wait\n\n\
        Every error is one line naming the cause and what to check; the exit code is then 1\n\
        (78 from `run` when its config cannot work: the systemd unit does not restart on it).\n\
        Logs go to stderr; RUST_LOG sets their level (e.g. RUST_LOG=debug)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Find the scanner's baud rate and print what it and the hinge are and how they are.
    Probe(cli::probe::ProbeArgs),
    /// Capture N scenes into a corpus directory and exit.
    Capture(cli::capture::CaptureArgs),
    /// Run the capture service: a control socket takes capture, status and stop requests.
    ///
    /// Exits 0 on SIGTERM or Ctrl-C (after parking the hinge), 78 (EX_CONFIG) when the config
    /// cannot work (a bad key or value, a range or park pitch outside the hinge limits, limits
    /// beyond the module's, a sweep step faster than the hinge can go, a corpus whose
    /// corpus.toml the settings do not fit, a scanner that
    /// refuses the configuration, variant or password or stays at another rate than `lms.baud`,
    /// a serial adapter that cannot do that rate), and 1 on any other error (a device
    /// not answering, the disk). A stop while the devices come up (the scanner may need 60 s
    /// after power-up) or the corpus's unfinished scenes are recovered also exits 0, parking
    /// the hinge if it is up; meanwhile the control socket answers `status` with the state
    /// `starting`.
    Run(RunArgs),
    /// Ask a running service for a capture, its status or a stop, over its control socket.
    Ctl(cli::ctl::CtlArgs),
    /// Decode a raw serial capture of LMS2xx telegrams: one line per frame, ACK/NAK byte,
    /// bad-CRC candidate or garbage run, with its byte offset.
    Decode(DecodeArgs),
}

#[derive(Args, Debug)]
struct RunArgs {
    /// The TOML config file (see daemon/examples/tiltscand.toml).
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
}

#[derive(Args, Debug)]
struct DecodeArgs {
    /// Input is hex text (whitespace anywhere is ignored) instead of raw bytes.
    #[arg(long)]
    hex: bool,
    /// Print one JSON object per line.
    #[arg(long)]
    json: bool,
    /// Capture file, or `-` for standard input.
    #[arg(default_value = "-")]
    input: PathBuf,
}

fn run() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Probe(args) => {
            cli::run::init_logging(tiltscan_daemon::config::LogFormat::Human, "warn");
            cli::probe::run(&args)
        }
        Command::Capture(args) => {
            cli::run::init_logging(tiltscan_daemon::config::LogFormat::Human, "warn");
            cli::capture::run(&args)
        }
        Command::Run(args) => match cli::run::run(&args.config) {
            // Said once, with a status the unit does not restart on: see EXIT_CONFIG.
            Err(e) if cli::run::is_configuration_error(&e) => {
                errln!("tiltscand: {}", tiltscan_protocol::error_line(e.as_ref()));
                Ok(ExitCode::from(cli::run::EXIT_CONFIG))
            }
            other => other,
        },
        Command::Ctl(args) => cli::ctl::run(&args),
        Command::Decode(args) => run_decode(&args),
    }
}

fn run_decode(args: &DecodeArgs) -> anyhow::Result<ExitCode> {
    let options = DecodeOptions {
        hex: args.hex,
        format: if args.json {
            Format::Json
        } else {
            Format::Text
        },
    };
    let is_stdin = args.input.as_os_str() == "-";
    let name = if is_stdin {
        "standard input".to_owned()
    } else {
        args.input.display().to_string()
    };
    let input: Box<dyn Read> = if is_stdin {
        Box::new(io::stdin().lock())
    } else {
        Box::new(File::open(&args.input).with_context(|| format!("cannot open {name}"))?)
    };
    let output = BufWriter::with_capacity(64 * 1024, io::stdout().lock());
    match decode::decode(input, output, options) {
        Ok(_) => Ok(ExitCode::SUCCESS),
        // A closed pipe (`tiltscand decode x | head`) is the reader's choice, not an error.
        Err(DecodeError::Io(e)) if e.kind() == io::ErrorKind::BrokenPipe => Ok(ExitCode::SUCCESS),
        Err(e) => Err(e).with_context(|| format!("decoding {name}")),
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(err) => {
            errln!("tiltscand: {}", tiltscan_protocol::error_line(err.as_ref()));
            ExitCode::FAILURE
        }
    }
}
