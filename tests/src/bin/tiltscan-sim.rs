//! `tiltscan-sim`: serves the simulated robot to other processes on pseudo-terminals.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use tiltscan_daemon::transport::InProcessBus;
use tiltscan_protocol::errln;
use tiltscan_protocol::powercube::ModuleId;
use tiltscan_protocol::sick::BaudRate;
use tiltscan_sim::fault::{Device, FaultSpec, Trigger};
use tiltscan_sim::lms291::pty::serve_lms_pty;
use tiltscan_sim::lms291::{Fault as LmsFault, Lms291Config};
use tiltscan_sim::pitch::PitchSource;
use tiltscan_sim::powercube::{HingeFaults, ModuleParams, SimModule};
use tiltscan_sim::slcan_adapter::{AdapterSettings, SlcanAdapter};
use tiltscan_sim::world::{Scene, World};
use tokio::time::{Duration, Instant};

/// Simulated LMS291 scanner and PowerCube hinge, served on pseudo-terminals.
#[derive(Parser, Debug)]
#[command(name = "tiltscan-sim", version)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Serves the robot until SIGINT or SIGTERM.
    ///
    /// Prints one JSON line, `{"can":"/dev/pts/M","can_protocol":"slcan","lms":"/dev/pts/N"}`,
    /// then runs in real time. The hinge sits behind a simulated slcan USB-CAN
    /// adapter at 500 kbit/s: open it as `slcan:/dev/pts/M@500k`. The LMS291 measures the
    /// world at the simulated hinge's pitch of each mirror turn.
    #[command(after_help = FAULT_HELP)]
    Serve(ServeArgs),
}

const FAULT_HELP: &str = "\
Fault specs (--fault, repeatable): DEVICE:KIND[=VALUE][@TRIGGER][,KEY=VALUE]...
  TRIGGER is t=DURATION (after start), req=N (the N-th request) or scan=N (the N-th scan).
  hinge:no-reply[@T][,for=LEN]    requests are acted on but not answered
  hinge:late=DUR[@T][,for=LEN]    replies DUR late
  hinge:lost=P[@T][,for=LEN][,dir=to-module|from-module|both]   frames lost with probability P
  hinge:error@T                   ERROR mid-move (reset clears it)
  hinge:estop@T[,for=DUR]         E-stop: motor voltage off (for DUR, default until exit)
  hinge:tow@T                     following error (reset clears it)
  LEN after @t= is a duration, after @req= a request count (default 1); no trigger: from start.
  lms:crc=F  lms:drop=F  lms:garbage=BYTES[,every=DUR]  lms:stall[=DUR]
  lms:power-cycle[=OFF]  lms:stuck-baud=BAUD  lms:status=HEX[,for=DUR]   each [@t=DUR|@scan=N]
  lms:status=90 ends every reply with status byte 90h (front screen polluted) from then on;
  lms:status=13@scan=20,for=2s sends 13h (error) for 2 s, through resets.
Examples: hinge:estop@t=2.5s  hinge:lost=0.05  hinge:late=30ms@req=20,for=5
          lms:power-cycle@scan=40  lms:crc=0.01  lms:status=90@scan=100";

/// `--lms-baud`: one of the rates the LMS2xx runs at.
fn lms_baud(text: &str) -> Result<BaudRate, String> {
    let rates = "the LMS291 runs at 9600, 19200, 38400 or 500000 baud";
    let bps: u32 = text
        .trim()
        .parse()
        .map_err(|_| format!("not a baud rate: {rates}"))?;
    BaudRate::from_bits_per_second(bps).ok_or_else(|| rates.to_owned())
}

#[derive(clap::Args, Debug)]
struct ServeArgs {
    /// The world file (TOML) to scan.
    #[arg(long)]
    world: PathBuf,
    /// The rate the scanner is at when the simulation starts: 9600 is a unit just powered up
    /// (it sends its power-on string); another rate is a unit an earlier session left there.
    #[arg(
        long,
        default_value = "9600",
        allow_negative_numbers = true,
        value_parser = lms_baud
    )]
    lms_baud: BaudRate,
    /// The hinge's CAN module id (1..=31).
    #[arg(
        long,
        default_value_t = 11,
        allow_negative_numbers = true,
        value_parser = clap::value_parser!(u8).range(1..=31)
    )]
    module_id: u8,
    /// A fault to inject; see below.
    #[arg(long = "fault", value_name = "SPEC")]
    faults: Vec<FaultSpec>,
    /// Where to write ground truth: world.toml, objects.json, hinge.csv, and at exit
    /// scans.jsonl (every scan sent, with the object and distance behind each value).
    #[arg(long, value_name = "DIR")]
    truth: Option<PathBuf>,
    /// Seeds the scene's variation and every random fault (default: the world file's seed).
    #[arg(
        long,
        allow_negative_numbers = true,
        value_parser = tiltscan_sim::whole_number::<u64>
    )]
    seed: Option<u64>,
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            errln!(
                "tiltscan-sim: {}",
                tiltscan_protocol::error_line(e.as_ref())
            );
            ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    let Cmd::Serve(args) = cli.command;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    runtime.block_on(serve(args))
}

async fn serve(args: ServeArgs) -> anyhow::Result<ExitCode> {
    let world = World::load(&args.world)?;
    let seed = args.seed.unwrap_or(world.spec().seed);
    let scene = Arc::new(world.instantiate(seed));
    let id = ModuleId::new(args.module_id).context("--module-id")?;
    let left_at_baud = (args.lms_baud != BaudRate::B9600).then_some(args.lms_baud);
    let hinge_faults = HingeFaults::from_specs(&args.faults)?;
    let lms_faults = args
        .faults
        .iter()
        .filter(|s| s.device == Device::Lms)
        .map(lms_fault)
        .collect::<anyhow::Result<Vec<_>>>()?;

    let bus = InProcessBus::new();
    let hinge = SimModule::new(ModuleParams {
        id,
        ..Default::default()
    });
    let module_task = hinge.spawn(bus.node("powercube"), hinge_faults, seed);
    let adapter = SlcanAdapter::spawn(bus.node("slcan-adapter"), AdapterSettings::default())?;
    let pitch: Arc<dyn PitchSource> = Arc::new(hinge.clone());
    let lms = serve_lms_pty(
        Arc::clone(&scene),
        pitch,
        Lms291Config {
            seed,
            faults: lms_faults,
            left_at_baud,
            ..Default::default()
        },
    )?;

    let truth = match &args.truth {
        Some(dir) => Some(Truth::create(dir, &args.world, &scene)?),
        None => None,
    };

    // Listen before saying where the ports are: a client may signal as soon as it has read it.
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("cannot listen for SIGTERM")?;
    let mut int = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())
        .context("cannot listen for SIGINT")?;
    let hello = serde_json::json!({
        "lms": lms.path,
        "can": adapter.path(),
        "can_protocol": "slcan",
    });
    let mut stdout = std::io::stdout().lock();
    writeln!(stdout, "{hello}").context("cannot write to stdout")?;
    stdout.flush().context("cannot write to stdout")?;
    drop(stdout);

    let mut tick = tokio::time::interval(Duration::from_millis(10));
    let mut truth = truth;
    let mut module_task = module_task;
    let outcome: anyhow::Result<()> = loop {
        tokio::select! {
            _ = int.recv() => break Ok(()),
            _ = term.recv() => break Ok(()),
            ended = &mut module_task => {
                break match ended {
                    Ok(Ok(())) => Err(anyhow::anyhow!("the simulated hinge's bus closed")),
                    Ok(Err(e)) => Err(e).context("the simulated hinge stopped"),
                    Err(e) => Err(e).context("the simulated hinge's task failed"),
                };
            }
            _ = tick.tick() => {
                if let Some(t) = truth.as_mut() {
                    t.log_hinge(&hinge, Instant::now())?;
                }
            }
        }
    };
    module_task.abort();
    if let Some(t) = truth.as_mut() {
        t.finish(&lms.device.truth.scans())?;
    }
    outcome.map(|()| ExitCode::SUCCESS)
}

/// A scanner fault in the shared grammar, handed to the LMS291 simulator's own parser: the
/// value after `=` is each kind's main parameter, the options its others.
fn lms_fault(spec: &FaultSpec) -> anyhow::Result<LmsFault> {
    let main_key = match spec.kind.as_str() {
        "crc" | "drop" => "fraction",
        "garbage" => "bytes",
        "stall" => "for",
        "power-cycle" => "off",
        "stuck-baud" => "baud",
        "status" => "byte",
        _ => bail!(
            "--fault {}: the LMS291 has no fault {:?} (known: crc, drop, garbage, stall, \
             power-cycle, stuck-baud, status)",
            spec.text,
            spec.kind
        ),
    };
    let mut params: Vec<String> = spec
        .value
        .iter()
        .map(|v| format!("{main_key}={v}"))
        .collect();
    params.extend(spec.options.iter().map(|(k, v)| format!("{k}={v}")));
    let trigger = match spec.trigger {
        None => String::new(),
        Some(Trigger::At(d)) => format!("@t={}ms", d.as_secs_f64() * 1e3),
        Some(Trigger::Scan(n)) => format!("@scans={n}"),
        Some(Trigger::Request(_)) => {
            bail!(
                "--fault {}: the LMS291 counts scans (@scan=N), not requests",
                spec.text
            )
        }
    };
    format!("{}:{}{trigger}", spec.kind, params.join(","))
        .parse::<LmsFault>()
        .with_context(|| format!("--fault {}", spec.text))
}

/// The ground-truth directory of one run.
struct Truth {
    hinge_csv: std::io::BufWriter<fs::File>,
    path: PathBuf,
    start: Instant,
    last_flush: Instant,
}

impl Truth {
    fn create(dir: &Path, world: &Path, scene: &Scene) -> anyhow::Result<Self> {
        fs::create_dir_all(dir)
            .with_context(|| format!("cannot create --truth {}", dir.display()))?;
        fs::copy(world, dir.join("world.toml"))
            .with_context(|| format!("cannot copy {} into {}", world.display(), dir.display()))?;
        let objects = serde_json::to_string_pretty(scene.truth())?;
        let objects_path = dir.join("objects.json");
        fs::write(&objects_path, objects)
            .with_context(|| format!("cannot write {}", objects_path.display()))?;
        let path = dir.join("hinge.csv");
        let file =
            fs::File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut hinge_csv = std::io::BufWriter::new(file);
        writeln!(hinge_csv, "t_s,position_rad,state")
            .with_context(|| format!("cannot write {}", path.display()))?;
        let now = Instant::now();
        Ok(Self {
            hinge_csv,
            path,
            start: now,
            last_flush: now,
        })
    }

    fn log_hinge(&mut self, hinge: &SimModule, now: Instant) -> anyhow::Result<()> {
        let t = now.saturating_duration_since(self.start).as_secs_f64();
        writeln!(
            self.hinge_csv,
            "{t:.6},{:.7},0x{:08x}",
            hinge.position(now),
            hinge.state(now).bits()
        )
        .with_context(|| format!("cannot write {}", self.path.display()))?;
        if now.saturating_duration_since(self.last_flush) >= Duration::from_secs(1) {
            self.last_flush = now;
            self.hinge_csv
                .flush()
                .with_context(|| format!("cannot write {}", self.path.display()))?;
        }
        Ok(())
    }

    fn finish(&mut self, scans: &[tiltscan_sim::lms291::ScanTruth]) -> anyhow::Result<()> {
        self.hinge_csv
            .flush()
            .with_context(|| format!("cannot write {}", self.path.display()))?;
        let path = self.path.with_file_name("scans.jsonl");
        let file =
            fs::File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut out = std::io::BufWriter::new(file);
        for scan in scans {
            serde_json::to_writer(&mut out, scan)?;
            writeln!(out).with_context(|| format!("cannot write {}", path.display()))?;
        }
        out.flush()
            .with_context(|| format!("cannot write {}", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `--lms-baud` takes the LMS's four rates and names them for anything else (it said
    /// `1200 is not in 0..=4294967295` before the run began, or named them only later).
    #[test]
    fn lms_baud_takes_the_four_rates_and_names_them_otherwise() {
        for rate in BaudRate::ALL {
            assert_eq!(lms_baud(&rate.bits_per_second().to_string()), Ok(rate));
        }
        let rates = "the LMS291 runs at 9600, 19200, 38400 or 500000 baud";
        assert_eq!(lms_baud("1200"), Err(rates.to_owned()));
        assert_eq!(lms_baud("-5"), Err(format!("not a baud rate: {rates}")));
        assert_eq!(lms_baud("fast"), Err(format!("not a baud rate: {rates}")));
    }
}
