//! `tiltscand ctl`: asks a running service for a capture, its status or a stop, over its control
//! socket, so that a robot needs no `socat` and a script gets an exit code.

use std::io::{BufRead, BufReader, ErrorKind, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, bail};
use serde_json::{Value, json};
use tiltscan_daemon::config::Config;
use tiltscan_protocol::{out, outln};

/// The socket of the example config and the systemd unit.
pub const DEFAULT_SOCKET: &str = "/run/tiltscand/control.sock";

/// How long an answer may take: the service answers between two scans, within milliseconds.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(10);

/// How often `capture --wait` asks for the status.
const POLL: Duration = Duration::from_millis(500);

/// Arguments of `ctl`.
#[derive(clap::Args, Debug)]
pub struct CtlArgs {
    /// The control socket [default: the one `--config` names, else /run/tiltscand/control.sock].
    #[arg(long, value_name = "PATH", conflicts_with = "config")]
    pub socket: Option<PathBuf>,
    /// The service's config file, to find its socket (`[service] socket`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print the service's answers as they come, one JSON object per line.
    #[arg(long)]
    pub json: bool,
    /// What to ask.
    #[command(subcommand)]
    pub request: CtlRequest,
}

/// A request to the service.
#[derive(clap::Subcommand, Debug)]
pub enum CtlRequest {
    /// What the service is doing, and how the last scene ended.
    Status,
    /// Capture N scenes (default 1). Returns once the service has accepted them, or with
    /// `--wait` once they are done (exit 1 if the capture failed or the service exited
    /// meanwhile, saying why; Ctrl-C leaves it running).
    Capture {
        /// Scenes to capture.
        #[arg(default_value_t = 1)]
        scenes: u32,
        /// Wait until the capture is done, printing each scene as it is closed.
        #[arg(long)]
        wait: bool,
    },
    /// Stop the capture in progress after the scan in flight; the scene is closed as
    /// interrupted and the hinge parked.
    Stop,
}

/// The socket `args` name.
fn socket_path(args: &CtlArgs) -> anyhow::Result<PathBuf> {
    if let Some(path) = &args.socket {
        return Ok(path.clone());
    }
    if let Some(path) = &args.config {
        return Ok(Config::load(path)?.service.socket);
    }
    Ok(PathBuf::from(DEFAULT_SOCKET))
}

/// A connection to the service.
struct Connection {
    path: PathBuf,
    read: BufReader<UnixStream>,
    write: UnixStream,
}

impl Connection {
    fn open(path: &Path) -> anyhow::Result<Self> {
        let stream = UnixStream::connect(path).map_err(|e| {
            let hint = match e.kind() {
                ErrorKind::NotFound => {
                    "no such socket: is tiltscand running, with this socket in its config? \
                     (`systemctl status tiltscand`)"
                }
                ErrorKind::PermissionDenied => {
                    "permission denied: the socket is mode 0600, so run this as the service's \
                     user (e.g. `sudo -u tiltscan tiltscand ctl ...`) or as root"
                }
                ErrorKind::ConnectionRefused => {
                    "nobody is listening: the socket was left by a daemon that is gone; start \
                     the service"
                }
                _ => "",
            };
            if hint.is_empty() {
                anyhow::anyhow!("control socket {}: {e}", path.display())
            } else {
                anyhow::anyhow!("control socket {}: {hint}", path.display())
            }
        })?;
        let io = |e| anyhow::anyhow!("control socket {}: {e}", path.display());
        stream.set_read_timeout(Some(ANSWER_TIMEOUT)).map_err(io)?;
        let read = BufReader::new(stream.try_clone().map_err(io)?);
        Ok(Self {
            path: path.to_path_buf(),
            read,
            write: stream,
        })
    }

    /// Sends `request` and returns the answer, with the raw line. A service that hangs up
    /// (it exited, or closed the connection) is a [`Closed`] error.
    fn ask(&mut self, request: &Value) -> anyhow::Result<(Value, String)> {
        let name = || format!("control socket {}", self.path.display());
        let mut line = String::new();
        let exchanged = match writeln!(self.write, "{request}") {
            Ok(()) => self.read.read_line(&mut line),
            // A service that exited has left its last line (why) in the socket: read it.
            Err(e) if hung_up(&e) => match self.read.read_line(&mut line) {
                Ok(n) if n > 0 => Ok(n),
                _ => Err(e),
            },
            Err(e) => Err(e),
        };
        match exchanged {
            Ok(0) => {
                return Err(Closed {
                    path: self.path.clone(),
                }
                .into());
            }
            Ok(_) => {}
            Err(e) if hung_up(&e) => {
                return Err(Closed {
                    path: self.path.clone(),
                }
                .into());
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                bail!(
                    "{}: the service did not answer in {} s (is it still starting, or hung? \
                     see its log, e.g. `journalctl -u tiltscand`)",
                    name(),
                    ANSWER_TIMEOUT.as_secs()
                );
            }
            Err(e) => return Err(e).with_context(name),
        }
        let answer: Value = serde_json::from_str(line.trim_end())
            .with_context(|| format!("{}: not a JSON answer: {:?}", name(), line.trim_end()))?;
        Ok((answer, line.trim_end().to_owned()))
    }
}

/// The service hung up before answering: it closed the connection or exited.
#[derive(Debug, thiserror::Error)]
#[error("control socket {}: the service closed the connection", path.display())]
struct Closed {
    path: PathBuf,
}

/// Whether `e` says the other end is gone (EPIPE, ECONNRESET, an end of stream mid-line).
fn hung_up(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        ErrorKind::BrokenPipe | ErrorKind::ConnectionReset | ErrorKind::UnexpectedEof
    )
}

/// The answer's error, when it is not `ok`.
fn refused(answer: &Value) -> Option<String> {
    if answer["ok"].as_bool() == Some(true) {
        return None;
    }
    let error = answer["error"].as_str().unwrap_or("no reason given");
    Some(if let Some(why) = error.strip_prefix("exiting: ") {
        format!("the service exited: {why}")
    } else if error == "starting" {
        "the service is still starting (bringing up the hinge and the scanner, which needs up \
         to 60 s after power-up); try again once `tiltscand ctl status` says idle"
            .to_owned()
    } else if error == "busy" {
        format!(
            "the service is busy: {}",
            state_line(&answer["status"]).unwrap_or_else(|| "a capture is running".into())
        )
    } else {
        format!("the service refused: {error}")
    })
}

/// `capturing (scene 7: 41 of 182 scans, pitch -16.50°)`, or the state alone.
fn state_line(status: &Value) -> Option<String> {
    let state = status["state"].as_str()?;
    Some(match status["scene"].as_u64() {
        Some(scene) => {
            let mut s = format!(
                "{state} (scene {scene}: {} of {} scans",
                status["scans"].as_u64().unwrap_or(0),
                status["expected"].as_u64().unwrap_or(0)
            );
            if let Some(p) = status["pitch_deg"].as_f64() {
                s.push_str(&format!(", pitch {p:+.2}°"));
            }
            s.push(')');
            s
        }
        None => state.to_owned(),
    })
}

/// The status as text, one field a line.
fn status_text(status: &Value) -> String {
    let mut out = String::new();
    let line = |out: &mut String, key: &str, value: String| {
        out.push_str(&format!("{key:<11}{value}\n"));
    };
    line(
        &mut out,
        "state",
        state_line(status).unwrap_or_else(|| "unknown".into()),
    );
    if let (Some(done), Some(asked)) = (status["completed"].as_u64(), status["requested"].as_u64())
        && asked > 0
    {
        let interrupted = status["interrupted"].as_u64().unwrap_or(0);
        let complete = done.saturating_sub(interrupted);
        let mut job = format!("{complete} of {asked} scenes complete");
        if interrupted > 0 {
            job.push_str(&format!(", {interrupted} interrupted"));
        }
        line(&mut out, "job", job);
    }
    if let Some(scene) = status["last_scene"].as_str() {
        let outcome = status["last_outcome"].as_str().unwrap_or("?");
        line(&mut out, "last scene", format!("{scene}: {outcome}"));
    }
    let words = |key: &str| -> Vec<String> {
        status[key]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|w| w.as_str().map(str::to_owned))
            .collect()
    };
    let now = words("scanner_conditions");
    if !now.is_empty() {
        line(&mut out, "scanner", format!("now: {}", now.join(", ")));
    }
    for warning in words("scanner_warnings") {
        line(&mut out, "scanner", format!("last scene: {warning}"));
    }
    let count = |key: &str| status[key].as_u64().unwrap_or(0);
    let (missing, wide) = (count("last_missing_scans"), count("last_wide_brackets"));
    if missing > 0 || wide > 0 {
        line(
            &mut out,
            "scans",
            format!(
                "last scene: {missing} missing, {wide} with hinge readings too far apart for a \
                 precise pitch"
            ),
        );
    }
    if let Some(error) = status["last_error"].as_str() {
        line(&mut out, "last error", error.to_owned());
    }
    out
}

/// Whether a status is of a capture still going on.
fn busy(status: &Value) -> bool {
    matches!(status["state"].as_str(), Some("capturing" | "stopping"))
}

/// Runs `ctl`.
pub fn run(args: &CtlArgs) -> anyhow::Result<ExitCode> {
    let path = socket_path(args)?;
    let mut conn = Connection::open(&path)?;
    let request = match args.request {
        CtlRequest::Status => json!({"cmd": "status"}),
        CtlRequest::Capture { scenes, .. } => json!({"cmd": "capture", "scenes": scenes}),
        CtlRequest::Stop => json!({"cmd": "stop"}),
    };
    let (answer, raw) = conn.ask(&request)?;
    if args.json {
        outln!("{raw}");
    }
    if let Some(why) = refused(&answer) {
        bail!("{why}");
    }
    match args.request {
        CtlRequest::Status => {
            if !args.json {
                out!("{}", status_text(&answer["status"]));
            }
            Ok(ExitCode::SUCCESS)
        }
        CtlRequest::Stop => {
            if !args.json {
                outln!(
                    "{}",
                    if answer["stopping"].as_bool() == Some(true) {
                        "stopping after the scan in flight"
                    } else {
                        "no capture was running"
                    }
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        CtlRequest::Capture { scenes, wait } => {
            if !args.json {
                outln!(
                    "accepted {scenes} scene{}",
                    if scenes == 1 { "" } else { "s" }
                );
            }
            if !wait {
                return Ok(ExitCode::SUCCESS);
            }
            wait_for(&mut conn, args.json)
        }
    }
}

/// Polls the status until the capture is over; prints each scene as it is closed.
fn wait_for(conn: &mut Connection, json: bool) -> anyhow::Result<ExitCode> {
    let status_request = json!({"cmd": "status"});
    let mut reported = 0;
    let mut last_seen = None;
    loop {
        let (answer, raw) = match conn.ask(&status_request) {
            Ok(asked) => asked,
            Err(e) if e.is::<Closed>() => {
                let seen = last_seen
                    .map(|s| format!("; last seen {s}"))
                    .unwrap_or_default();
                bail!(
                    "the service closed the connection during the capture: it exited (stopped, \
                     or a device failed){seen}; see its log for why, e.g. `journalctl -u \
                     tiltscand`, and `tiltscand ctl status` once it is back"
                );
            }
            Err(e) => return Err(e),
        };
        // The service's last line when it exits: why, and its status at the end.
        let exiting = answer["error"]
            .as_str()
            .and_then(|e| e.strip_prefix("exiting: "))
            .map(str::to_owned);
        if exiting.is_none()
            && let Some(why) = refused(&answer)
        {
            bail!("{why}");
        }
        let status = &answer["status"];
        last_seen = state_line(status);
        let done = status["completed"].as_u64().unwrap_or(0);
        if done > reported && !json {
            let scene = status["last_scene"].as_str().unwrap_or("?");
            let outcome = status["last_outcome"].as_str().unwrap_or("?");
            outln!("{scene}: {outcome}");
            for warning in status["scanner_warnings"].as_array().into_iter().flatten() {
                if let Some(w) = warning.as_str() {
                    outln!("  scanner: {w}");
                }
            }
        }
        reported = reported.max(done);
        // A stop that came after the job had ended (every scene asked for closed complete,
        // none failed or interrupted) did not cut the capture short: that is the answer below,
        // not the exit.
        let finished = !busy(status)
            && status["last_error"].is_null()
            && status["interrupted"].as_u64() == Some(0)
            && status["requested"].as_u64().is_some_and(|n| done >= n);
        if let Some(why) = exiting.filter(|_| !finished) {
            bail!(
                "the service exited during the capture: {why}; see its log, e.g. `journalctl -u \
                 tiltscand`"
            );
        }
        if !busy(status) {
            if json {
                outln!("{raw}");
            }
            if let Some(error) = status["last_error"].as_str() {
                bail!("the capture failed: {error}");
            }
            if status["state"].as_str() == Some("failed") {
                bail!("the service failed");
            }
            return Ok(ExitCode::SUCCESS);
        }
        std::thread::sleep(POLL);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_reads_as_text() {
        let status = json!({
            "state": "capturing", "requested": 2, "completed": 1, "interrupted": 0, "scene": 7,
            "scans": 41, "expected": 182, "pitch_deg": -16.5, "last_scene": "/c/scenes/000006.scan",
            "last_outcome": "complete",
            "scanner_conditions": ["front screen polluted"],
            "scanner_warnings": ["front screen polluted in 31 of 182 scans"],
            "last_missing_scans": 3, "last_wide_brackets": 0,
            "last_error": null
        });
        assert_eq!(
            status_text(&status),
            "state      capturing (scene 7: 41 of 182 scans, pitch -16.50°)\n\
             job        1 of 2 scenes complete\n\
             last scene /c/scenes/000006.scan: complete\n\
             scanner    now: front screen polluted\n\
             scanner    last scene: front screen polluted in 31 of 182 scans\n\
             scans      last scene: 3 missing, 0 with hinge readings too far apart for a \
             precise pitch\n"
        );
        assert!(busy(&status));
        let idle = json!({"state": "idle", "requested": 0, "completed": 0, "scene": null,
            "last_error": "hinge module 11: E-stop"});
        assert_eq!(
            status_text(&idle),
            "state      idle\nlast error hinge module 11: E-stop\n"
        );
        assert!(!busy(&idle));
        // After a `stop`: the scene closed was interrupted, not done.
        let stopped = json!({"state": "idle", "requested": 3, "completed": 1, "interrupted": 1,
            "last_scene": "/c/scenes/000007.scan", "last_outcome": "stopped by request"});
        assert_eq!(
            status_text(&stopped),
            "state      idle\n\
             job        0 of 3 scenes complete, 1 interrupted\n\
             last scene /c/scenes/000007.scan: stopped by request\n"
        );
    }

    #[test]
    fn refusals_say_why() {
        assert_eq!(refused(&json!({"ok": true, "accepted": 1})), None);
        assert_eq!(
            refused(&json!({"ok": false, "error": "busy",
                "status": {"state": "capturing", "scene": 3, "scans": 5, "expected": 10}}))
            .unwrap(),
            "the service is busy: capturing (scene 3: 5 of 10 scans)"
        );
        assert_eq!(
            refused(&json!({"ok": false, "error": "bad request: scenes must be 1..=10000"}))
                .unwrap(),
            "the service refused: bad request: scenes must be 1..=10000"
        );
    }

    /// A connection whose service answers its first request with `answer` and then hangs up
    /// (after reading the next request, when `second` is set), on a thread to join.
    fn answering_once(
        answer: &'static str,
        second: bool,
    ) -> (Connection, std::thread::JoinHandle<()>) {
        let (conn, service) = pair();
        let answering = std::thread::spawn(move || {
            let mut read = BufReader::new(service.try_clone().unwrap());
            let mut write = service;
            let mut line = String::new();
            read.read_line(&mut line).unwrap();
            writeln!(write, "{answer}").unwrap();
            if second {
                line.clear();
                read.read_line(&mut line).unwrap();
            }
        });
        (conn, answering)
    }

    fn pair() -> (Connection, UnixStream) {
        let (client, service) = UnixStream::pair().unwrap();
        let conn = Connection {
            path: PathBuf::from("/run/t/control.sock"),
            read: BufReader::new(client.try_clone().unwrap()),
            write: client,
        };
        (conn, service)
    }

    #[test]
    fn a_service_gone_mid_capture_is_said_so_with_where_to_look() {
        // Gone before the poll: the request meets a closed socket (EPIPE).
        let (mut conn, service) = pair();
        drop(service);
        let err = wait_for(&mut conn, true).unwrap_err().to_string();
        assert!(
            err.starts_with("the service closed the connection during the capture")
                && err.contains("journalctl -u tiltscand"),
            "{err}"
        );
        assert!(!err.contains("os error"), "{err}");
        // Gone after one answer, while the next is awaited (end of stream): the last status
        // seen is named.
        let (mut conn, answering) = answering_once(
            r#"{"ok":true,"status":{"state":"capturing","scene":3,"scans":5,"expected":18}}"#,
            true,
        );
        let err = wait_for(&mut conn, true).unwrap_err().to_string();
        answering.join().unwrap();
        assert!(
            err.starts_with("the service closed the connection during the capture")
                && err.contains("last seen capturing (scene 3: 5 of 18 scans)")
                && err.contains("journalctl -u tiltscand"),
            "{err}"
        );
    }

    #[test]
    fn a_service_exiting_mid_capture_says_why_in_its_last_line() {
        // The last line, as the service sends it at exit, then the hang-up.
        let (mut conn, answering) = answering_once(
            r#"{"ok":false,"error":"exiting: hinge module 11: E-stop","status":{"state":"failed","completed":1,"last_scene":"/c/scenes/000004.scan","last_outcome":"hinge module 11: E-stop","last_error":"hinge module 11: E-stop"}}"#,
            false,
        );
        let err = wait_for(&mut conn, true).unwrap_err().to_string();
        answering.join().unwrap();
        assert_eq!(
            err,
            "the service exited during the capture: hinge module 11: E-stop; see its log, e.g. \
             `journalctl -u tiltscand`"
        );
        assert_eq!(
            refused(&json!({"ok": false, "error": "exiting: the service was stopped"})).unwrap(),
            "the service exited: the service was stopped"
        );
        // Stopped after the job had ended, before the next poll: the capture is done.
        let (mut conn, answering) = answering_once(
            r#"{"ok":false,"error":"exiting: the service was stopped","status":{"state":"idle","requested":2,"completed":2,"interrupted":0,"last_scene":"/c/scenes/000005.scan","last_outcome":"complete","last_error":null}}"#,
            false,
        );
        let code = wait_for(&mut conn, true).unwrap();
        answering.join().unwrap();
        assert_eq!(code, ExitCode::SUCCESS);
        // The stop closed the last scene as interrupted: the exit did cut it short.
        let (mut conn, answering) = answering_once(
            r#"{"ok":false,"error":"exiting: the service was stopped","status":{"state":"idle","requested":1,"completed":1,"interrupted":1,"last_scene":"/c/scenes/000003.scan","last_outcome":"stopped by request","last_error":null}}"#,
            false,
        );
        let err = wait_for(&mut conn, true).unwrap_err().to_string();
        answering.join().unwrap();
        assert!(
            err.starts_with("the service exited during the capture: the service was stopped"),
            "{err}"
        );
    }

    #[test]
    fn a_starting_service_is_said_to_be_starting() {
        let why = refused(&json!({"ok": false, "error": "starting",
            "status": {"state": "starting"}}))
        .unwrap();
        assert!(why.starts_with("the service is still starting"), "{why}");
    }
}
