//! The control socket: the JSON line protocol against a recording double, the socket file's
//! handling, and the whole service (socket, job worker, engine on device doubles) in real time
//! with a second client while a capture runs.

use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::Value;
use tiltscan_daemon::service::{
    ACCEPT_BACKOFF, AcceptFailures, Busy, Control, IDLE_TIMEOUT, MAX_CLIENTS, MAX_REQUEST_LEN,
    MAX_SKIPPED_LEN, State, Status, WRITE_TIMEOUT, bind_socket, capture_job, handle_line, run_job,
    serve, serve_client,
};
use tiltscan_protocol::scene::{ScanField, SceneOutcome, Strategy};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::UnixStream;
use tokio::net::unix::{OwnedReadHalf, OwnedWriteHalf};
use tokio::sync::watch;

use crate::capture::{
    Faults, capturer, corpus, corpus_failing_first_fsync, estop_at_the_120th_poll, read, rig,
    settings,
};

#[derive(Default)]
struct Recorder {
    busy: bool,
    calls: Mutex<Vec<String>>,
}

impl Control for Recorder {
    fn capture(&self, scenes: u32) -> Result<(), Busy> {
        self.calls.lock().unwrap().push(format!("capture {scenes}"));
        if self.busy {
            Err(Busy(Box::new(Status {
                state: State::Capturing,
                ..Status::default()
            })))
        } else {
            Ok(())
        }
    }
    fn status(&self) -> Status {
        self.calls.lock().unwrap().push("status".into());
        Status::default()
    }
    fn stop(&self) -> bool {
        self.calls.lock().unwrap().push("stop".into());
        self.busy
    }
}

fn answer(line: &str, control: &dyn Control) -> Value {
    let text = handle_line(line.as_bytes(), control);
    assert!(!text.contains('\n'));
    serde_json::from_str(&text).unwrap()
}

#[test]
fn requests_are_answered_by_one_json_line() {
    let r = Recorder::default();
    let a = answer(r#"{"cmd":"capture","scenes":3}"#, &r);
    assert_eq!(a["ok"], true);
    assert_eq!(a["accepted"], 3);
    assert_eq!(answer(r#"{"cmd":"capture"}"#, &r)["accepted"], 1);
    let s = answer(r#"{"cmd":"status"}"#, &r);
    assert_eq!(s["status"]["state"], "idle");
    assert_eq!(answer(r#"{"cmd":"stop"}"#, &r)["stopping"], false);
    assert_eq!(
        *r.calls.lock().unwrap(),
        ["capture 3", "capture 1", "status", "stop"]
    );
    let busy = Recorder {
        busy: true,
        ..Recorder::default()
    };
    let b = answer(r#"{"cmd":"capture","scenes":1}"#, &busy);
    assert_eq!(b["ok"], false);
    assert_eq!(b["error"], "busy");
    assert_eq!(b["status"]["state"], "capturing");
}

#[test]
fn malformed_requests_get_an_error_and_touch_nothing() {
    let r = Recorder::default();
    for bad in [
        "",
        "{",
        "not json",
        "[1,2]",
        r#"{"cmd":"dance"}"#,
        r#"{"cmd":"capture","scenes":-1}"#,
        r#"{"cmd":"capture","scenes":0}"#,
        r#"{"cmd":"capture","scenes":1,"extra":true}"#,
        r#"{"scenes":1}"#,
        "\u{0}\u{ff}",
    ] {
        let a = answer(bad, &r);
        assert_eq!(a["ok"], false, "{bad:?}");
        assert!(
            a["error"].as_str().unwrap().starts_with("bad request"),
            "{bad:?}: {a}"
        );
    }
    assert!(r.calls.lock().unwrap().is_empty());
}

#[tokio::test]
async fn the_socket_is_owner_only_and_a_stale_one_is_replaced() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run/control.sock");
    let first = bind_socket(&path).await.unwrap();
    let mode = std::fs::metadata(&path).unwrap().permissions().mode();
    assert_eq!(mode & 0o777, 0o600);
    // A live daemon on the path: refused, naming the path.
    let err = bind_socket(&path).await.unwrap_err().to_string();
    assert!(
        err.starts_with(&format!(
            "control socket {}: another tiltscand is listening there",
            path.display()
        )),
        "{err}"
    );
    assert_eq!(err.matches(path.to_str().unwrap()).count(), 1, "{err}");
    // The daemon died without removing its socket: taken over.
    drop(first);
    assert!(std::fs::metadata(&path).unwrap().file_type().is_socket());
    let _second = bind_socket(&path).await.unwrap();
    // Not a socket: left alone.
    let file = dir.path().join("plain");
    std::fs::write(&file, "keep me").unwrap();
    let err = bind_socket(&file).await.unwrap_err().to_string();
    assert_eq!(
        err,
        format!(
            "control socket {}: exists and is not a socket; remove it or choose another \
             [service] socket",
            file.display()
        )
    );
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep me");
}

struct Client {
    lines: tokio::io::Lines<BufReader<OwnedReadHalf>>,
    write: OwnedWriteHalf,
}

impl Client {
    async fn connect(path: &Path) -> Self {
        let (r, w) = UnixStream::connect(path).await.unwrap().into_split();
        Self {
            lines: BufReader::new(r).lines(),
            write: w,
        }
    }

    async fn ask(&mut self, line: &str) -> Value {
        self.write.write_all(line.as_bytes()).await.unwrap();
        self.write.write_all(b"\n").await.unwrap();
        let text = tokio::time::timeout(Duration::from_secs(10), self.lines.next_line())
            .await
            .unwrap()
            .unwrap()
            .unwrap();
        serde_json::from_str(&text).unwrap()
    }

    async fn wait_idle(&mut self) -> Value {
        for _ in 0..600 {
            let s = self.ask(r#"{"cmd":"status"}"#).await;
            if s["status"]["state"] == "idle" {
                return s;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        panic!("the service never went idle");
    }
}

/// Serves the control socket at `socket` for a [`Recorder`]: the recorder, the sender that shuts
/// the server down, and the server's task.
async fn serve_recorder(
    socket: &Path,
) -> (
    Arc<Recorder>,
    watch::Sender<bool>,
    tokio::task::JoinHandle<()>,
) {
    let recorder = Arc::new(Recorder::default());
    let (shutdown_tx, shutdown) = watch::channel(false);
    let listener = bind_socket(socket).await.unwrap();
    let server = tokio::spawn(serve(
        listener,
        Arc::clone(&recorder) as Arc<dyn Control>,
        shutdown,
    ));
    (recorder, shutdown_tx, server)
}

#[tokio::test]
async fn an_over_long_line_is_skipped_a_buffer_at_a_time_and_a_runaway_one_cut_off() {
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("control.sock");
    let (recorder, shutdown_tx, server) = serve_recorder(&socket).await;
    let limit = format!("bad request: longer than {MAX_REQUEST_LEN} bytes");

    // Far over the limit but with a newline: an error, and the connection goes on.
    let mut a = Client::connect(&socket).await;
    let long = format!(r#"{{"cmd":"status","pad":"{}"}}"#, "x".repeat(100_000));
    assert_eq!(a.ask(&long).await["error"], limit.as_str());
    assert_eq!(a.ask(r#"{"cmd":"status"}"#).await["ok"], true);

    // Still no newline past MAX_SKIPPED_LEN: the service stops reading, answers and hangs up
    // instead of reading (and, before, keeping) whatever the client sends.
    let mut b = Client::connect(&socket).await;
    b.write
        .write_all(&vec![b'{'; MAX_SKIPPED_LEN + 1])
        .await
        .unwrap();
    let text = tokio::time::timeout(Duration::from_secs(10), b.lines.next_line())
        .await
        .expect("an answer before the newline that never comes")
        .unwrap()
        .unwrap();
    let answer: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(answer["ok"], false);
    assert_eq!(
        answer["error"],
        format!("{limit}; no end of line within {MAX_SKIPPED_LEN} bytes, closing the connection")
            .as_str()
    );
    assert!(b.lines.next_line().await.unwrap().is_none(), "hung up");

    // The other client is still served, and neither over-long line reached the control.
    assert_eq!(a.ask(r#"{"cmd":"stop"}"#).await["stopping"], false);
    assert_eq!(*recorder.calls.lock().unwrap(), ["status", "stop"]);
    shutdown_tx.send_replace(true);
    server.await.unwrap();
}

#[tokio::test]
async fn a_client_past_the_limit_is_told_so_and_hung_up_on_and_a_freed_place_is_taken() {
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("control.sock");
    let (_recorder, shutdown_tx, server) = serve_recorder(&socket).await;
    // As many clients as allowed, each answered (so each has been accepted).
    let mut clients = Vec::new();
    for _ in 0..MAX_CLIENTS {
        let mut c = Client::connect(&socket).await;
        assert_eq!(c.ask(r#"{"cmd":"status"}"#).await["ok"], true);
        clients.push(c);
    }
    // One more: an error line without asking, then the end of the stream.
    let mut extra = Client::connect(&socket).await;
    let line = tokio::time::timeout(Duration::from_secs(10), extra.lines.next_line())
        .await
        .expect("an answer to a client past the limit")
        .unwrap()
        .expect("a line before the hang-up");
    let refusal: Value = serde_json::from_str(&line).unwrap();
    assert_eq!(refusal["ok"], false);
    assert_eq!(
        refusal["error"],
        format!("too many control clients: {MAX_CLIENTS} are connected; close some and try again")
            .as_str()
    );
    assert!(extra.lines.next_line().await.unwrap().is_none(), "hung up");
    // Those connected are still served.
    assert_eq!(clients[0].ask(r#"{"cmd":"status"}"#).await["ok"], true);
    // One leaves: its place is free once the service has seen it go.
    drop(clients.pop());
    let mut served = false;
    for _ in 0..200 {
        let mut c = Client::connect(&socket).await;
        c.write
            .write_all(b"{\"cmd\":\"status\"}\n")
            .await
            .unwrap_or(());
        let line = tokio::time::timeout(Duration::from_secs(10), c.lines.next_line())
            .await
            .unwrap()
            .unwrap_or(None)
            .unwrap_or_default();
        if line.contains(r#""ok":true"#) {
            served = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(served, "the place a client left was never given to another");
    drop(clients);
    shutdown_tx.send_replace(true);
    server.await.unwrap();
}

/// A client end and the task serving the other end with [`serve_client`], on a socket pair.
fn serve_pair() -> (
    Arc<Recorder>,
    Client,
    tokio::task::JoinHandle<std::io::Result<()>>,
) {
    let recorder = Arc::new(Recorder::default());
    let (ours, theirs) = UnixStream::pair().unwrap();
    let control = Arc::clone(&recorder);
    let served = tokio::spawn(async move { serve_client(theirs, control.as_ref()).await });
    let (r, w) = ours.into_split();
    let client = Client {
        lines: BufReader::new(r).lines(),
        write: w,
    };
    (recorder, client, served)
}

#[tokio::test(start_paused = true)]
async fn a_silent_client_is_told_and_hung_up_on_after_the_idle_timeout() {
    let (recorder, mut client, served) = serve_pair();
    // Requests a little less than the timeout apart keep the connection, each one anew.
    let start = tokio::time::Instant::now();
    for _ in 0..3 {
        assert_eq!(client.ask(r#"{"cmd":"status"}"#).await["ok"], true);
        tokio::time::sleep(IDLE_TIMEOUT - Duration::from_secs(1)).await;
    }
    assert_eq!(client.ask(r#"{"cmd":"status"}"#).await["ok"], true);
    let last = tokio::time::Instant::now();
    assert!(last - start >= 3 * (IDLE_TIMEOUT - Duration::from_secs(1)));
    // A line that never ends is hung up on IDLE_TIMEOUT after the last answer: the timeout is
    // on the whole of a request, not restarted by each part of it.
    client.write.write_all(br#"{"cmd":"#).await.unwrap();
    tokio::time::sleep(IDLE_TIMEOUT - Duration::from_secs(1)).await;
    client.write.write_all(br#""sta"#).await.unwrap();
    let text = client
        .lines
        .next_line()
        .await
        .unwrap()
        .expect("a line before the hang-up");
    let answer: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(answer["ok"], false);
    assert_eq!(
        answer["error"],
        format!(
            "no request for {} s; closing the connection",
            IDLE_TIMEOUT.as_secs()
        )
        .as_str()
    );
    assert_eq!(tokio::time::Instant::now() - last, IDLE_TIMEOUT);
    assert!(client.lines.next_line().await.unwrap().is_none(), "hung up");
    served.await.unwrap().unwrap();
    assert_eq!(recorder.calls.lock().unwrap().len(), 4);
}

#[tokio::test(start_paused = true)]
async fn a_client_that_never_reads_its_answers_is_hung_up_on() {
    let (recorder, client, served) = serve_pair();
    let Client { lines, mut write } = client;
    // Requests, and no reading: the answers fill the socket's buffers and the service's write
    // waits. (The sender stops when the service stops reading or hangs up.)
    let sender = tokio::spawn(async move {
        let request = b"{\"cmd\":\"status\"}\n".repeat(1000);
        while write.write_all(&request).await.is_ok() {}
    });
    let start = tokio::time::Instant::now();
    let error = served.await.unwrap().expect_err("hung up with an error");
    assert_eq!(error.kind(), std::io::ErrorKind::TimedOut);
    assert_eq!(
        error.to_string(),
        format!(
            "the client left an answer unread for {} s; hung up on it",
            WRITE_TIMEOUT.as_secs()
        )
    );
    assert_eq!(tokio::time::Instant::now() - start, WRITE_TIMEOUT);
    assert!(
        recorder.calls.lock().unwrap().len() > 100,
        "answers were written until full"
    );
    drop(lines);
    sender.await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_service_captures_on_request_and_answers_a_second_client() {
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("control.sock");
    let rig = rig(Faults::default());
    // 21 pitches at 1°: long enough (about 4 s) for a second client to find it busy.
    let s = settings(Strategy::StepAndScan, -10.0, 10.0, 1.0);
    let mut capturer = capturer(&rig, ScanField::variant(100, 100).unwrap(), s);
    let corpus_dir = dir.path().join("corpus");
    let corpus = corpus(&corpus_dir, &capturer);
    let (job, worker) = capture_job();
    let worker = tokio::spawn(async move { run_job(worker, &mut capturer, &corpus).await });
    let (shutdown_tx, shutdown) = watch::channel(false);
    let listener = bind_socket(&socket).await.unwrap();
    let server = tokio::spawn(serve(listener, Arc::new(job.clone()), shutdown));

    let mut a = Client::connect(&socket).await;
    let mut b = Client::connect(&socket).await;
    assert_eq!(
        a.ask(r#"{"cmd":"capture","scenes":2}"#).await["accepted"],
        2
    );
    let busy = b.ask(r#"{"cmd":"capture","scenes":1}"#).await;
    assert_eq!(busy["error"], "busy");
    assert_eq!(busy["status"]["state"], "capturing");
    assert_eq!(busy["status"]["requested"], 2);
    // Garbage from the second client neither crashes the service nor ends its connection.
    assert!(
        b.ask("{\"cmd\":").await["error"]
            .as_str()
            .unwrap()
            .starts_with("bad request")
    );
    assert_eq!(
        b.ask(r#"{"cmd":"status"}"#).await["status"]["state"],
        "capturing"
    );
    // A stop from the second client ends the first client's job after the scan in flight,
    // once the first scene has a scan (waited for: after a fixed pause, a loaded machine could
    // still be travelling to the first pitch, and the scene would be stopped empty).
    let mut polls = 0;
    while b.ask(r#"{"cmd":"status"}"#).await["status"]["scans"].as_u64() == Some(0) {
        polls += 1;
        assert!(polls < 600, "no scan in 30 s");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(b.ask(r#"{"cmd":"stop"}"#).await["stopping"], true);
    let idle = a.wait_idle().await;
    assert_eq!(idle["status"]["completed"], 1);
    assert_eq!(
        idle["status"]["interrupted"], 1,
        "the stopped scene is not complete"
    );
    assert_eq!(idle["status"]["last_outcome"], "stopped by request");
    // Nothing being captured: no scene, scan count or pitch left over from the last one.
    assert_eq!(idle["status"]["scene"], Value::Null);
    assert_eq!(idle["status"]["scans"], 0);
    assert_eq!(idle["status"]["pitch_deg"], Value::Null);
    // The service takes the next job.
    assert_eq!(
        a.ask(r#"{"cmd":"capture","scenes":1}"#).await["accepted"],
        1
    );
    let idle = a.wait_idle().await;
    assert_eq!(idle["status"]["completed"], 1);
    assert_eq!(idle["status"]["interrupted"], 0, "a new job counts afresh");
    assert_eq!(idle["status"]["last_outcome"], "complete");
    let last = idle["status"]["last_scene"].as_str().unwrap().to_owned();

    job.shutdown();
    assert!(worker.await.unwrap().is_none());
    shutdown_tx.send_replace(true);
    server.await.unwrap();

    let first = read(&corpus_dir.join("scenes/000000.scan"));
    assert!(matches!(
        first.footer.unwrap().outcome,
        SceneOutcome::Interrupted { .. }
    ));
    assert!(!first.scans.is_empty());
    let second = read(Path::new(&last));
    assert!(second.is_complete());
    assert_eq!(second.scans.len(), 21);
    assert_eq!(second.header.scene, 1);
    // Parked after the job.
    assert_eq!(rig.lock().unwrap().ramp.to, 0.0);
}

#[test]
fn failed_accepts_are_warned_about_every_ten_seconds_with_a_count() {
    let mut f = AcceptFailures::default();
    let e = std::io::Error::from_raw_os_error(24); // EMFILE
    let t0 = tokio::time::Instant::now();
    assert!(f.failed(&e, t0));
    // At the backoff's pace, ten seconds of failures are one warning, then the next says 100.
    let mut warned = 0;
    for i in 1..100u32 {
        warned += u32::from(f.failed(&e, t0 + ACCEPT_BACKOFF * i));
    }
    assert_eq!((warned, f.since_warning), (0, 99));
    assert!(f.failed(&e, t0 + ACCEPT_BACKOFF * 100));
    assert_eq!(f.since_warning, 0);
}

/// Waits (in virtual time) until `job`'s status satisfies `done`.
async fn until(job: &impl Control, done: impl Fn(&Status) -> bool) -> Status {
    tokio::time::timeout(Duration::from_secs(60), async {
        loop {
            let s = job.status();
            if done(&s) {
                return s;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await
    .unwrap_or_else(|_| panic!("still {:?} after 60 s", job.status()))
}

#[tokio::test(start_paused = true)]
async fn a_stop_before_the_capture_begins_ends_that_capture_not_the_service() {
    // Whichever the worker sees first, the job or the stop: eight rounds, so that a worker
    // that ended on the stop would be caught.
    for _ in 0..8 {
        let dir = tempfile::tempdir().unwrap();
        let rig = rig(Faults::default());
        let s = settings(Strategy::StepAndScan, -2.0, 2.0, 1.0);
        let mut capturer = capturer(&rig, ScanField::variant(100, 100).unwrap(), s);
        let corpus = corpus(&dir.path().join("corpus"), &capturer);
        let (job, worker) = capture_job();
        // Accepted, then stopped before the worker has looked at its queue.
        job.capture(1).unwrap();
        assert!(job.stop());
        let worker = tokio::spawn(async move { run_job(worker, &mut capturer, &corpus).await });
        until(&job, |s| s.state == State::Idle).await;
        assert!(!worker.is_finished(), "the service ended on a stop");
        // It takes the next capture and completes it.
        job.capture(1).unwrap();
        let s = until(&job, |s| s.state == State::Idle && s.completed == 1).await;
        assert_eq!(s.last_outcome.as_deref(), Some("complete"));
        job.shutdown();
        assert!(worker.await.unwrap().is_none());
    }
}

/// A shutdown (SIGTERM) that cuts a job short leaves the status `stopping`, not `idle`: a
/// `ctl capture --wait` polling between the job's end and the service's last line would
/// otherwise take the stopped capture for a finished one and exit 0. A job that ended before
/// the shutdown is `idle`.
#[tokio::test(start_paused = true)]
async fn a_job_cut_short_by_a_shutdown_is_never_reported_idle() {
    let rig = rig(Faults::default());
    // Shut down while a scene is being captured, or once the job is done.
    for mid_scene in [true, false] {
        let dir = tempfile::tempdir().unwrap();
        let s = settings(Strategy::StepAndScan, -2.0, 2.0, 1.0);
        let mut capturer = capturer(&rig, ScanField::variant(100, 100).unwrap(), s);
        let corpus = corpus(&dir.path().join("corpus"), &capturer);
        let (job, worker) = capture_job();
        let worker = tokio::spawn(async move { run_job(worker, &mut capturer, &corpus).await });
        job.capture(1).unwrap();
        if mid_scene {
            until(&job, |s| s.scans > 0).await;
        } else {
            until(&job, |s| s.state == State::Idle && s.completed == 1).await;
        }
        job.shutdown();
        assert!(worker.await.unwrap().is_none());
        let status = job.status();
        let expected = if mid_scene {
            (1, 1, State::Stopping)
        } else {
            (1, 0, State::Idle)
        };
        assert_eq!(
            (status.completed, status.interrupted, status.state),
            expected,
            "{status:?}"
        );
    }
}

/// `tiltscand ctl` without a service: a missing socket and one left by a daemon that is gone
/// each get a line saying what to check, and exit 1.
#[test]
fn ctl_names_a_missing_socket_and_one_nobody_listens_on() {
    let tmp = tempfile::tempdir().unwrap();
    let ctl = |socket: &Path| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_tiltscand"))
            .args(["ctl", "--socket"])
            .arg(socket)
            .arg("status")
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1));
        String::from_utf8(out.stderr).unwrap()
    };
    let missing = tmp.path().join("missing.sock");
    let err = ctl(&missing);
    assert!(
        err.starts_with(&format!(
            "tiltscand: control socket {}: no such socket",
            missing.display()
        )),
        "{err}"
    );
    let stale = tmp.path().join("stale.sock");
    drop(std::os::unix::net::UnixListener::bind(&stale).unwrap());
    let err = ctl(&stale);
    assert!(err.contains("nobody is listening"), "{err}");
}

#[tokio::test(start_paused = true)]
async fn a_scene_the_card_failed_is_closed_before_the_next_job_not_left_until_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let rig = rig(Faults::default());
    let s = settings(Strategy::ContinuousSweep, -3.0, 3.0, 0.33);
    let mut capturer = capturer(&rig, ScanField::variant(100, 100).unwrap(), s);
    let corpus = corpus_failing_first_fsync(
        &dir.path().join("corpus"),
        &capturer,
        "No space left on device",
    );
    let scenes = dir.path().join("corpus/scenes");
    let names = || {
        let mut n: Vec<String> = std::fs::read_dir(&scenes)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        n.sort();
        n
    };
    let (job, worker) = capture_job();
    let worker = tokio::spawn(async move { run_job(worker, &mut capturer, &corpus).await });
    job.capture(1).unwrap();
    let failed = until(&job, |s| s.state == State::Idle).await;
    let error = failed.last_error.unwrap_or_default();
    assert!(error.contains("No space left on device"), "{error}");
    assert_eq!(failed.completed, 0);
    assert_eq!(names(), ["000000.scan.partial"]);
    // The next job first closes what the failed one wrote, then captures its own scene.
    job.capture(1).unwrap();
    let s = until(&job, |s| s.state == State::Idle && s.completed == 1).await;
    assert_eq!(s.last_outcome.as_deref(), Some("complete"));
    assert_eq!(s.last_error, None);
    assert_eq!(names(), ["000000.scan", "000001.scan"]);
    let kept = read(&scenes.join("000000.scan"));
    assert!(kept.scans.len() >= 4, "{} scans kept", kept.scans.len());
    assert!(matches!(
        kept.footer.map(|f| f.outcome),
        Some(SceneOutcome::Interrupted { .. })
    ));
    assert!(read(&scenes.join("000001.scan")).is_complete());
    job.shutdown();
    assert!(worker.await.unwrap().is_none());
}

#[tokio::test(start_paused = true)]
async fn a_device_failure_reports_the_scene_it_closed_as_the_last_one() {
    let dir = tempfile::tempdir().unwrap();
    let mut capturer = estop_at_the_120th_poll();
    let corpus = corpus(&dir.path().join("corpus"), &capturer);
    let (job, worker) = capture_job();
    let worker = tokio::spawn(async move { run_job(worker, &mut capturer, &corpus).await });
    job.capture(2).unwrap();
    let fatal = worker.await.unwrap();
    assert!(fatal.is_some_and(|e| e.to_string().contains("E-stop")));
    let s = job.status();
    assert_eq!(s.state, State::Failed);
    assert_eq!((s.completed, s.interrupted), (1, 1));
    assert_eq!(
        s.last_scene,
        Some(dir.path().join("corpus/scenes/000000.scan"))
    );
    let outcome = s.last_outcome.unwrap_or_default();
    assert!(outcome.contains("E-stop"), "{outcome}");
    assert!(s.last_error.is_some_and(|e| e.contains("E-stop")));
}

#[test]
fn a_starting_service_answers_status_and_refuses_captures_until_its_devices_are_up() {
    let (job, _worker) = capture_job();
    job.starting();
    let status = answer(r#"{"cmd":"status"}"#, &job);
    assert_eq!(status["status"]["state"], "starting", "{status}");
    let refused = answer(r#"{"cmd":"capture","scenes":1}"#, &job);
    assert_eq!(refused["ok"], false, "{refused}");
    assert_eq!(refused["error"], "starting", "{refused}");
    assert_eq!(answer(r#"{"cmd":"stop"}"#, &job)["stopping"], false);
    job.ready();
    assert_eq!(
        answer(r#"{"cmd":"status"}"#, &job)["status"]["state"],
        "idle"
    );
    assert_eq!(
        answer(r#"{"cmd":"capture","scenes":1}"#, &job)["accepted"],
        1
    );
}

#[tokio::test]
async fn an_exiting_service_tells_its_clients_why_in_a_last_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("control.sock");
    let listener = bind_socket(&path).await.unwrap();
    let (job, _worker) = capture_job();
    let (shutdown_tx, shutdown) = watch::channel(false);
    let server = tokio::spawn(serve(listener, Arc::new(job.clone()), shutdown));
    let mut client = Client::connect(&path).await;
    assert_eq!(
        client.ask(r#"{"cmd":"status"}"#).await["status"]["state"],
        "idle"
    );
    shutdown_tx.send_replace(true);
    let last = client.lines.next_line().await.unwrap().unwrap();
    let last: Value = serde_json::from_str(&last).unwrap();
    assert_eq!(last["ok"], false, "{last}");
    assert_eq!(last["error"], "exiting: the service was stopped", "{last}");
    assert_eq!(last["status"]["state"], "idle", "{last}");
    assert!(
        client.lines.next_line().await.unwrap().is_none(),
        "then hung up"
    );
    server.await.unwrap();
    // A failed service says its fatal error.
    let failed = tiltscan_daemon::service::exiting(Status {
        state: State::Failed,
        last_error: Some("hinge module 11: E-stop".into()),
        ..Status::default()
    });
    assert!(
        failed.starts_with(r#"{"ok":false,"error":"exiting: hinge module 11: E-stop""#),
        "{failed}"
    );
    // So does one whose start-up failed (no scanner, a refused setting).
    let (job, _worker) = capture_job();
    job.starting();
    job.failed_to_start("scanner on /dev/ttyUSB0: no answer".into());
    let last = tiltscan_daemon::service::exiting(job.status());
    assert!(
        last.starts_with(
            r#"{"ok":false,"error":"exiting: scanner on /dev/ttyUSB0: no answer","status":{"state":"failed""#
        ),
        "{last}"
    );
}
