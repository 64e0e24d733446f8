//! `tiltscand run`: the capture service.
//!
//! Three layers, each testable alone:
//! - the control protocol: one JSON request per line in, one JSON answer per line out
//!   ([`handle_line`]), against anything implementing [`Control`];
//! - the socket: [`bind_socket`] (owner-only, stale files handled) and [`serve`], which never
//!   lets one client's bytes crash the service;
//! - the capture job ([`CaptureJob`], [`run_job`]): a worker owning the [`Capturer`] that runs
//!   requested scenes one after another and reports progress into a shared [`Status`].

use std::io;
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use serde::{Deserialize, Serialize};
use tiltscan_protocol::scene::SceneOutcome;
use tokio::io::{AsyncBufRead, AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{UnixListener, UnixStream};
use tokio::sync::{mpsc, watch};
use tracing::{error, info, warn};

use crate::capture::{CaptureError, Capturer, HingeDevice, ScannerDevice, SceneReport};
use crate::store::{Corpus, Recovered};

/// The longest request line accepted; longer lines are answered with an error and skipped,
/// read and dropped a buffer at a time so that they cost no memory.
pub const MAX_REQUEST_LEN: usize = 4096;

/// The longest over-long line skipped to its newline: a client still sending without one after
/// this many bytes is answered with an error and disconnected, so it cannot keep the service
/// (whose one thread also runs the capture) reading forever.
pub const MAX_SKIPPED_LEN: usize = 1 << 20;

/// The most scenes one request may ask for.
pub const MAX_SCENES: u32 = 10_000;

/// A request on the control socket.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(tag = "cmd", rename_all = "lowercase", deny_unknown_fields)]
pub enum Request {
    /// Capture this many scenes (default 1).
    Capture {
        /// How many.
        #[serde(default = "one")]
        scenes: u32,
    },
    /// Report what the service is doing.
    Status,
    /// Stop the capture in progress after the scan in flight.
    Stop,
}

fn one() -> u32 {
    1
}

/// What the service is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum State {
    /// Bringing the devices up (the scanner may take 60 s after power-up): `status` is
    /// answered, a capture is refused with `starting`.
    Starting,
    /// Waiting for a request.
    #[default]
    Idle,
    /// Capturing.
    Capturing,
    /// Finishing the scan in flight after a stop request or a signal.
    Stopping,
    /// A device failed for good; see `last_error`.
    Failed,
}

/// The service's state, as `status` reports it.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Status {
    /// What it is doing.
    pub state: State,
    /// Scenes requested by the current job.
    pub requested: u32,
    /// Scenes of the current job closed so far, complete or interrupted.
    pub completed: u32,
    /// Of those, the scenes closed as interrupted (a stop request, a signal, a device that
    /// kept failing); `completed - interrupted` scenes are complete.
    pub interrupted: u32,
    /// The scene being captured.
    pub scene: Option<u64>,
    /// Scans written to it so far (0 between scenes).
    pub scans: u32,
    /// Scans it is planned to have (0 between scenes).
    pub expected: u32,
    /// Its last scan's pitch, degrees (`None` between scenes).
    pub pitch_deg: Option<f64>,
    /// What the last scan's status byte reports beyond normal operation, while a scene is
    /// being captured (e.g. `front screen polluted`); empty when nothing, or between scenes.
    pub scanner_conditions: Vec<String>,
    /// The last scene closed: its file.
    pub last_scene: Option<PathBuf>,
    /// How the last scene ended: `complete` or the interruption's reason.
    pub last_outcome: Option<String>,
    /// What the scanner's status bytes reported during the last scene beyond normal operation,
    /// e.g. `front screen polluted in 120 of 182 scans`; empty when nothing.
    pub scanner_warnings: Vec<String>,
    /// Scans of the last scene the scanner did not deliver (CRC errors, a busy host), counted
    /// from the gaps between acquisition times of a continuous sweep.
    pub last_missing_scans: u32,
    /// Scans of the last scene whose hinge readings were too far apart for a precise pitch.
    pub last_wide_brackets: u32,
    /// The last error, if any.
    pub last_error: Option<String>,
}

impl Status {
    /// Counts a scene of the job closed, and reports it as the last one.
    fn closed(&mut self, report: SceneReport) {
        self.completed += 1;
        self.last_missing_scans = report.missing_scans;
        self.last_wide_brackets = report.wide_brackets;
        self.scanner_warnings = report.scanner_warnings();
        self.last_scene = Some(report.path);
        self.last_outcome = Some(match report.outcome {
            SceneOutcome::Complete => "complete".into(),
            SceneOutcome::Interrupted { reason } => {
                self.interrupted += 1;
                reason
            }
        });
    }
}

/// One answer line.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Response {
    /// Whether the request was carried out.
    pub ok: bool,
    /// Why not: `busy`, `starting` (devices not up yet), `bad request: ...`, `failed: ...`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The status, on `status` and `busy` answers.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub status: Option<Status>,
    /// Scenes accepted, on a `capture` answer.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub accepted: Option<u32>,
    /// Whether a capture was running to be stopped, on a `stop` answer.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stopping: Option<bool>,
}

impl Response {
    fn ok() -> Self {
        Self {
            ok: true,
            error: None,
            status: None,
            accepted: None,
            stopping: None,
        }
    }

    fn error(message: String) -> Self {
        Self {
            ok: false,
            error: Some(message),
            ..Self::ok()
        }
    }

    /// The answer as one JSON line, without its newline.
    fn line(&self) -> String {
        // A derive of plain data cannot fail to serialise; fall back to a fixed line regardless.
        serde_json::to_string(self)
            .unwrap_or_else(|_| r#"{"ok":false,"error":"internal"}"#.to_owned())
    }
}

/// A capture could not be started: another one is running.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("busy")]
pub struct Busy(pub Box<Status>);

/// What the control protocol acts on.
pub trait Control: Send + Sync {
    /// Starts capturing `scenes` scenes, unless a capture is running.
    fn capture(&self, scenes: u32) -> Result<(), Busy>;
    /// The current status.
    fn status(&self) -> Status;
    /// Asks the running capture to stop; whether one was running.
    fn stop(&self) -> bool;
}

/// Answers one request line (without its newline) with one JSON line (without newline).
pub fn handle_line(line: &[u8], control: &dyn Control) -> String {
    let response = match serde_json::from_slice::<Request>(line) {
        Err(e) => Response::error(format!(
            "bad request: {e}; expected {{\"cmd\":\"capture\",\"scenes\":N}}, \
             {{\"cmd\":\"status\"}} or {{\"cmd\":\"stop\"}}"
        )),
        Ok(Request::Capture { scenes }) if scenes == 0 || scenes > MAX_SCENES => {
            Response::error(format!("bad request: scenes must be 1..={MAX_SCENES}"))
        }
        Ok(Request::Capture { scenes }) => match control.capture(scenes) {
            Ok(()) => Response {
                accepted: Some(scenes),
                ..Response::ok()
            },
            Err(Busy(status)) => {
                let error = if status.state == State::Starting {
                    "starting"
                } else {
                    "busy"
                };
                Response {
                    status: Some(*status),
                    ..Response::error(error.into())
                }
            }
        },
        Ok(Request::Status) => Response {
            status: Some(control.status()),
            ..Response::ok()
        },
        Ok(Request::Stop) => Response {
            stopping: Some(control.stop()),
            ..Response::ok()
        },
    };
    response.line()
}

/// Binds the control socket at `path` with owner-only permissions. A socket file left by a
/// crashed daemon is removed; a live one (another daemon answering) or a non-socket file at
/// the path is an error. Every error begins `control socket PATH: `.
pub async fn bind_socket(path: &Path) -> io::Result<UnixListener> {
    bind_socket_at(path)
        .await
        .map_err(|e| io::Error::new(e.kind(), format!("control socket {}: {e}", path.display())))
}

async fn bind_socket_at(path: &Path) -> io::Result<UnixListener> {
    match std::fs::symlink_metadata(path) {
        Ok(meta) if meta.file_type().is_socket() => {
            if UnixStream::connect(path).await.is_ok() {
                return Err(io::Error::new(
                    io::ErrorKind::AddrInUse,
                    "another tiltscand is listening there; stop it or choose another [service] \
                     socket",
                ));
            }
            std::fs::remove_file(path)?;
        }
        Ok(_) => {
            return Err(io::Error::new(
                io::ErrorKind::AlreadyExists,
                "exists and is not a socket; remove it or choose another [service] socket",
            ));
        }
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(e),
    }
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let listener = UnixListener::bind(path)?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600))?;
    Ok(listener)
}

/// How long the accept loop pauses after a failed accept. Out of file descriptors (EMFILE),
/// `accept` fails at once for as long as the clients stay: without the pause the loop would
/// spin a core and write a warning for every turn.
pub const ACCEPT_BACKOFF: Duration = Duration::from_millis(100);

/// The most control clients served at once. Each holds a file descriptor; a script that leaks
/// connections would otherwise use up the daemon's, and the next scene file could not be
/// opened. A client past the limit gets one error line and is hung up on.
pub const MAX_CLIENTS: usize = 64;

/// How long the service, exiting, waits for its clients to take their last line
/// ([`exiting`]).
pub const FAREWELL_TIMEOUT: Duration = Duration::from_secs(1);

/// Accepts clients until `shutdown` turns true; each client is served by its own task, at most
/// [`MAX_CLIENTS`] at once. At the shutdown each connected client gets a last line saying the
/// service is exiting and why ([`exiting`]), within [`FAREWELL_TIMEOUT`].
pub async fn serve(
    listener: UnixListener,
    control: Arc<dyn Control>,
    mut shutdown: watch::Receiver<bool>,
) {
    let mut failures = AcceptFailures::default();
    // Clients refused for being past MAX_CLIENTS: a warning every ten seconds at most.
    let mut refused = crate::throttle::Throttle::<10_000>::default();
    let clients = Arc::new(tokio::sync::Semaphore::new(MAX_CLIENTS));
    let mut tasks = tokio::task::JoinSet::new();
    loop {
        tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, _)) => {
                    let Ok(permit) = Arc::clone(&clients).try_acquire_owned() else {
                        if let Some(refused) = refused.count(tokio::time::Instant::now()) {
                            warn!(
                                refused,
                                max = MAX_CLIENTS,
                                "control clients refused: as many as allowed are connected (a \
                                 script that does not close its connections?)"
                            );
                        }
                        // An empty socket buffer takes the line at once; if not, no matter.
                        let _ = stream.try_write(too_many_clients().as_bytes());
                        continue;
                    };
                    let control = Arc::clone(&control);
                    let until = shutdown.clone();
                    // Finished clients' results are dropped as they come, so the set stays
                    // as small as the clients connected.
                    while tasks.try_join_next().is_some() {}
                    tasks.spawn(async move {
                        if let Err(e) = serve_client_until(stream, control.as_ref(), until).await {
                            warn!(%e, "control client");
                        }
                        drop(permit);
                    });
                }
                Err(e) => {
                    failures.failed(&e, tokio::time::Instant::now());
                    tokio::time::sleep(ACCEPT_BACKOFF).await;
                }
            },
            changed = shutdown.changed() => {
                if changed.is_err() || *shutdown.borrow() {
                    let _ = tokio::time::timeout(FAREWELL_TIMEOUT, async {
                        while tasks.join_next().await.is_some() {}
                    })
                    .await;
                    return;
                }
            }
        }
    }
}

/// Failed accepts since the last warning, and when that was: a warning every ten seconds at
/// most.
pub type AcceptFailures = crate::throttle::Throttle<10_000>;

impl AcceptFailures {
    /// Counts a failure; warns at most every ten seconds, with the count.
    /// Returns whether it warned.
    pub fn failed(&mut self, e: &io::Error, now: tokio::time::Instant) -> bool {
        let Some(failures) = self.count(now) else {
            return false;
        };
        warn!(
            %e,
            failures,
            "accepting control clients (out of file descriptors? too many clients connected)"
        );
        true
    }
}

/// The line a client past [`MAX_CLIENTS`] gets.
fn too_many_clients() -> String {
    let mut line = Response::error(format!(
        "too many control clients: {MAX_CLIENTS} are connected; close some and try again"
    ))
    .line();
    line.push('\n');
    line
}

/// How long a client may stay silent between requests, or take over one request line, before
/// the service hangs up on it, with a line saying so. A script that leaks connections (or a
/// `socat` left open in a terminal) gives its place back within this time instead of holding
/// one of the [`MAX_CLIENTS`] for as long as the daemon runs. A client that polls the status
/// more often than this stays connected.
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(600);

/// How long an answer may wait for the client to read it. A client that sends requests but
/// never reads its answers fills the socket's buffer; past this the service hangs up on it
/// rather than keeping the task (and the place) blocked on the write.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(10);

/// Serves one client: a line in, a line out, until it hangs up, stays silent for
/// [`IDLE_TIMEOUT`], or leaves an answer unread for [`WRITE_TIMEOUT`] (an error of kind
/// [`io::ErrorKind::TimedOut`]).
pub async fn serve_client(stream: UnixStream, control: &dyn Control) -> io::Result<()> {
    let (_never, shutdown) = watch::channel(false);
    serve_client_until(stream, control, shutdown).await
}

/// The last line a client gets when the service exits: `exiting: ` and why (the fatal error
/// of a failed service, else that it was stopped), with the status.
pub fn exiting(status: Status) -> String {
    let why = match (&status.state, &status.last_error) {
        (State::Failed, Some(e)) => e.clone(),
        _ => "the service was stopped".to_owned(),
    };
    Response {
        status: Some(status),
        ..Response::error(format!("exiting: {why}"))
    }
    .line()
}

/// Resolves once `shutdown` is true (or its sender gone).
async fn shut_down(shutdown: &mut watch::Receiver<bool>) {
    while !*shutdown.borrow_and_update() {
        if shutdown.changed().await.is_err() {
            return;
        }
    }
}

/// [`serve_client`] until `shutdown` turns true: then, between requests, the client gets
/// the [`exiting`] line and is hung up on.
async fn serve_client_until(
    stream: UnixStream,
    control: &dyn Control,
    mut shutdown: watch::Receiver<bool>,
) -> io::Result<()> {
    let (read, mut write) = stream.into_split();
    let mut reader = BufReader::new(read);
    let mut line = Vec::new();
    loop {
        line.clear();
        let read = tokio::select! {
            read = tokio::time::timeout(IDLE_TIMEOUT, read_request(&mut reader, &mut line)) => read,
            () = shut_down(&mut shutdown) => {
                let mut last = exiting(control.status());
                last.push('\n');
                // Best effort, within the time serve gives all clients.
                let _ = write.write_all(last.as_bytes()).await;
                return Ok(());
            }
        };
        let (answer, hang_up) = match read {
            Err(_) => (idle(), true),
            Ok(read) => match read? {
                LineRead::End => return Ok(()),
                LineRead::Blank => continue,
                LineRead::Line => {
                    let text = line.strip_suffix(b"\n").unwrap_or(&line);
                    let text = text.strip_suffix(b"\r").unwrap_or(text);
                    (handle_line(text, control), false)
                }
                LineRead::TooLong(skipped) => match skipped {
                    Skipped::ToNewline => (too_long(""), false),
                    Skipped::ToEnd => (too_long(""), true),
                    Skipped::OverLimit => (
                        too_long(&format!(
                            "; no end of line within {MAX_SKIPPED_LEN} bytes, closing the \
                             connection"
                        )),
                        true,
                    ),
                },
            },
        };
        let written = tokio::time::timeout(WRITE_TIMEOUT, async {
            write.write_all(answer.as_bytes()).await?;
            write.write_all(b"\n").await
        })
        .await;
        match written {
            Ok(written) => written?,
            Err(_) => {
                return Err(io::Error::new(
                    io::ErrorKind::TimedOut,
                    format!(
                        "the client left an answer unread for {} s; hung up on it",
                        WRITE_TIMEOUT.as_secs()
                    ),
                ));
            }
        }
        if hang_up {
            return Ok(());
        }
    }
}

/// What one read of a request line found.
enum LineRead {
    /// The client hung up.
    End,
    /// A line of white space only, which gets no answer.
    Blank,
    /// A line within [`MAX_REQUEST_LEN`], in the buffer with its newline (if any).
    Line,
    /// A line over [`MAX_REQUEST_LEN`], and how the rest of it was skipped.
    TooLong(Skipped),
}

/// Reads one request line into `line` (cleared by the caller).
async fn read_request<R: AsyncBufRead + Unpin>(
    reader: &mut R,
    line: &mut Vec<u8>,
) -> io::Result<LineRead> {
    let n = (&mut *reader)
        .take(MAX_REQUEST_LEN as u64 + 1)
        .read_until(b'\n', line)
        .await?;
    if n == 0 {
        return Ok(LineRead::End);
    }
    if line.last() != Some(&b'\n') && n > MAX_REQUEST_LEN {
        return Ok(LineRead::TooLong(skip_line(reader, n).await?));
    }
    if line.iter().all(u8::is_ascii_whitespace) {
        return Ok(LineRead::Blank);
    }
    Ok(LineRead::Line)
}

/// The line a client silent for [`IDLE_TIMEOUT`] gets before the service hangs up.
fn idle() -> String {
    Response::error(format!(
        "no request for {} s; closing the connection",
        IDLE_TIMEOUT.as_secs()
    ))
    .line()
}

/// The answer to an over-long line.
fn too_long(more: &str) -> String {
    Response::error(format!(
        "bad request: longer than {MAX_REQUEST_LEN} bytes{more}"
    ))
    .line()
}

/// How the rest of an over-long line was skipped.
enum Skipped {
    /// Up to and with its newline: the next line can be read.
    ToNewline,
    /// The client stopped sending (end of file) before a newline.
    ToEnd,
    /// More than [`MAX_SKIPPED_LEN`] bytes without a newline.
    OverLimit,
}

/// Reads and drops the rest of a line of which `read` bytes are gone already, one buffer at a
/// time (never more memory than the reader's buffer), up to its newline, the end of the
/// stream or [`MAX_SKIPPED_LEN`] bytes of line in all.
async fn skip_line<R: AsyncBufRead + Unpin>(reader: &mut R, read: usize) -> io::Result<Skipped> {
    let mut total = read;
    loop {
        let buf = reader.fill_buf().await?;
        if buf.is_empty() {
            return Ok(Skipped::ToEnd);
        }
        let (used, found) = match buf.iter().position(|&b| b == b'\n') {
            Some(i) => (i + 1, true),
            None => (buf.len(), false),
        };
        reader.consume(used);
        if found {
            return Ok(Skipped::ToNewline);
        }
        total = total.saturating_add(used);
        if total > MAX_SKIPPED_LEN {
            return Ok(Skipped::OverLimit);
        }
    }
}

/// The [`Control`] of a real service: queues jobs for [`run_job`]'s worker and reads the
/// status it keeps.
#[derive(Debug, Clone)]
pub struct CaptureJob {
    status: Arc<Mutex<Status>>,
    jobs: mpsc::Sender<u32>,
    stop: Arc<watch::Sender<bool>>,
    shutting_down: Arc<AtomicBool>,
}

/// The worker's half of a [`CaptureJob`].
#[derive(Debug)]
pub struct Worker {
    status: Arc<Mutex<Status>>,
    jobs: mpsc::Receiver<u32>,
    stop: Arc<watch::Sender<bool>>,
    shutting_down: Arc<AtomicBool>,
}

/// A job queue and its worker half.
pub fn capture_job() -> (CaptureJob, Worker) {
    let status = Arc::new(Mutex::new(Status::default()));
    let (jobs_tx, jobs_rx) = mpsc::channel(1);
    let stop = Arc::new(watch::Sender::new(false));
    let shutting_down = Arc::new(AtomicBool::new(false));
    (
        CaptureJob {
            status: Arc::clone(&status),
            jobs: jobs_tx,
            stop: Arc::clone(&stop),
            shutting_down: Arc::clone(&shutting_down),
        },
        Worker {
            status,
            jobs: jobs_rx,
            stop,
            shutting_down,
        },
    )
}

fn lock(status: &Mutex<Status>) -> std::sync::MutexGuard<'_, Status> {
    // A panicked holder leaves plain data behind; the status is still worth reporting.
    status.lock().unwrap_or_else(PoisonError::into_inner)
}

impl Control for CaptureJob {
    fn capture(&self, scenes: u32) -> Result<(), Busy> {
        let mut status = lock(&self.status);
        if matches!(
            status.state,
            State::Starting | State::Capturing | State::Stopping
        ) {
            return Err(Busy(Box::new(status.clone())));
        }
        self.jobs
            .try_send(scenes)
            .map_err(|_| Busy(Box::new(status.clone())))?;
        status.state = State::Capturing;
        status.requested = scenes;
        status.completed = 0;
        status.interrupted = 0;
        status.last_error = None;
        Ok(())
    }

    fn status(&self) -> Status {
        lock(&self.status).clone()
    }

    fn stop(&self) -> bool {
        let mut status = lock(&self.status);
        if status.state != State::Capturing {
            return false;
        }
        status.state = State::Stopping;
        self.stop.send_replace(true);
        true
    }
}

impl CaptureJob {
    /// Marks the service as still bringing its devices up: `status` says `starting` and a
    /// capture is refused with `starting`, until [`ready`](Self::ready).
    pub fn starting(&self) {
        lock(&self.status).state = State::Starting;
    }

    /// Marks the start-up as failed for good (the devices did not come up, or a check refused
    /// the settings): the last line clients get says why ([`exiting`]).
    pub fn failed_to_start(&self, error: String) {
        let mut status = lock(&self.status);
        status.state = State::Failed;
        status.last_error = Some(error);
    }

    /// Marks the devices as up: from now on captures are taken.
    pub fn ready(&self) {
        let mut status = lock(&self.status);
        if status.state == State::Starting {
            status.state = State::Idle;
        }
    }

    /// Stops the capture in progress and makes the worker return (SIGTERM).
    pub fn shutdown(&self) {
        let mut status = lock(&self.status);
        if status.state == State::Capturing {
            status.state = State::Stopping;
        }
        self.shutting_down.store(true, Ordering::SeqCst);
        self.stop.send_replace(true);
    }
}

/// Logs what [`Corpus::recover`] did with a `.partial` scene; `left_by` says what left it.
pub fn log_recovered(r: &Recovered, left_by: &str) {
    match r {
        Recovered::Closed { path, scans } => {
            warn!(path = %path.display(), scans, left_by, "recovered a scene left unfinished; closed as interrupted");
        }
        Recovered::Removed { path } => {
            warn!(path = %path.display(), left_by, "removed a scene left unfinished whose header never reached the disk");
        }
        Recovered::SetAside { path, to, reason } => {
            warn!(
                path = %path.display(),
                to = %to.display(),
                %reason,
                left_by,
                "cannot read a scene left behind; kept under another name, its number is not reused"
            );
        }
    }
}

/// Closes, as interrupted, the scene an earlier job could not write (a full card, a failed
/// fsync), which would otherwise stay `.partial` until the service restarts. Safe between
/// jobs: the service holds the corpus's lock and has no scene open. Returns whether none is
/// left; a card still full fails again, and the next job tries again.
async fn close_unwritten(corpus: &Corpus) -> bool {
    let leftover = corpus.clone();
    match tokio::task::spawn_blocking(move || leftover.recover()).await {
        Ok(Ok(recovered)) => {
            for r in &recovered {
                log_recovered(r, "a failed write");
            }
            true
        }
        Ok(Err(e)) => {
            warn!(%e, "cannot close the scene an earlier job could not write; it stays .partial");
            false
        }
        Err(e) => {
            warn!(%e, "the thread closing an unwritten scene failed");
            false
        }
    }
}

/// Runs jobs until the [`CaptureJob`] is shut down, then parks the hinge and stops the
/// scanner's stream. Returns the devices' last fatal error, if a job ended with one.
pub async fn run_job<S: ScannerDevice, H: HingeDevice>(
    mut worker: Worker,
    capturer: &mut Capturer<S, H>,
    corpus: &Corpus,
) -> Option<CaptureError> {
    let mut stop = worker.stop.subscribe();
    let mut fatal = None;
    // Whether a scene could not be written (a full or failing card) and is still `.partial`.
    let mut unwritten = false;
    loop {
        let scenes = tokio::select! {
            job = worker.jobs.recv() => match job { Some(n) => n, None => break },
            _ = crate::capture::engine::stop_requested(&mut stop) => {
                if worker.shutting_down.load(Ordering::SeqCst) {
                    break;
                }
                // A `stop` of a capture accepted but not begun yet: it ends that capture, not
                // the service. Under the status lock, so no capture is accepted meanwhile.
                let mut s = lock(&worker.status);
                while worker.jobs.try_recv().is_ok() {}
                if s.state != State::Failed {
                    s.state = State::Idle;
                }
                worker.stop.send_replace(false);
                continue;
            }
        };
        info!(scenes, "capture requested");
        if unwritten {
            unwritten = !close_unwritten(corpus).await;
        }
        for _ in 0..scenes {
            let status = Arc::clone(&worker.status);
            let mut progress = move |p: crate::capture::Progress| {
                let mut s = lock(&status);
                s.scene = Some(p.scene);
                s.scans = p.scans;
                s.expected = p.expected;
                s.pitch_deg = Some(p.pitch_rad.to_degrees());
                s.scanner_conditions = tiltscan_protocol::sick::StatusByte(p.status)
                    .conditions()
                    .iter()
                    .map(ToString::to_string)
                    .collect();
            };
            let result = capturer
                .capture_scene(corpus, &mut stop, &mut progress)
                .await;
            let mut s = lock(&worker.status);
            // Between scenes nothing is being captured: no scan count or pitch of one, also
            // after a scene that failed.
            s.scene = None;
            s.scans = 0;
            s.expected = 0;
            s.pitch_deg = None;
            s.scanner_conditions.clear();
            match result {
                Ok(report) => {
                    if report.missing_scans > 0 || report.wide_brackets > 0 {
                        warn!(
                            scene = %report.path.display(),
                            missing_scans = report.missing_scans,
                            wide_brackets = report.wide_brackets,
                            "scans missing (not delivered by the scanner) or with hinge \
                             readings too far apart for a precise pitch"
                        );
                    }
                    s.closed(report);
                }
                Err(CaptureError::Stopped) => {}
                Err(e) => {
                    error!(%e, "capture failed");
                    // A device's failure closes the scene in flight as interrupted first.
                    if let Some(report) = capturer.failed_scene() {
                        s.closed(report.clone());
                    }
                    unwritten |= matches!(e, CaptureError::Store(_));
                    s.last_error = Some(e.to_string());
                    let is_fatal = matches!(e, CaptureError::Hinge(_) | CaptureError::Scanner(_));
                    if is_fatal {
                        s.state = State::Failed;
                        fatal = Some(e);
                    }
                    break;
                }
            }
            if *stop.borrow() {
                break;
            }
        }
        if let Err(e) = capturer.park().await {
            warn!(%e, "parking the hinge");
        }
        {
            let mut s = lock(&worker.status);
            let shutting_down = worker.shutting_down.load(Ordering::SeqCst);
            // A job a shutdown cut short stays `stopping` until the service's last line: were it
            // `idle` meanwhile, a client waiting for the job would take it for finished.
            let cut_short = s.interrupted > 0 || s.completed < s.requested;
            if s.state != State::Failed && !(shutting_down && cut_short) {
                s.state = State::Idle;
            }
            if fatal.is_some() || shutting_down {
                break;
            }
            // A stop request ends the job, not the service: re-arm for the next one. Under the
            // status lock, so a `stop` cannot slip in between.
            worker.stop.send_replace(false);
        }
    }
    if let Err(e) = capturer.stop_streaming().await {
        warn!(%e, "stopping the scanner's stream");
    }
    fatal
}
