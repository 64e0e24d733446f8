//! The corpus store: closing, crash recovery, numbering.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;
use std::time::Duration;

use tiltscan_daemon::store::{
    Corpus, CorpusLock, NEXT_SCENE_FILE, Recovered, StoreError, StoreOptions,
};
use tiltscan_protocol::corpus::CorpusInfo;
use tiltscan_protocol::scene::{
    Calibration, CaptureSettings, HingeInfo, MAGIC, RangeUnit, ScanField, ScanRecord, ScannerInfo,
    SceneHeader, SceneOutcome, Strategy, Tail, read_scene,
};

fn scanner() -> ScannerInfo {
    ScannerInfo {
        type_string: "LMS291;S05".into(),
        field: ScanField::variant(100, 25).unwrap(),
        units: RangeUnit::Centimetre,
        measuring_mode: 0,
        baud: 500_000,
        interlaced: false,
        mirror_turn_ns: 13_320_000,
    }
}

fn hinge() -> HingeInfo {
    HingeInfo {
        module_id: 11,
        description: String::new(),
        min_rad: -1.0,
        max_rad: 1.0,
    }
}

fn capture() -> CaptureSettings {
    CaptureSettings {
        strategy: Strategy::StepAndScan,
        pitch_from_rad: -0.2,
        pitch_to_rad: 0.2,
        pitch_step_rad: 0.01,
    }
}

fn info() -> CorpusInfo {
    CorpusInfo::new(
        "test",
        scanner(),
        hinge(),
        capture(),
        Calibration::default(),
    )
}

fn header(scene: u64) -> SceneHeader {
    SceneHeader {
        scene,
        started_wall_ns: 1,
        started_monotonic_ns: 2,
        scanner: scanner(),
        hinge: hinge(),
        capture: capture(),
        calibration: Calibration::default(),
        software: "test".into(),
        notes: BTreeMap::new(),
    }
}

fn scan(seq: u32) -> ScanRecord {
    ScanRecord {
        sequence: seq,
        received_monotonic_ns: u64::from(seq) * 1000,
        acquired_monotonic_ns: u64::from(seq) * 1000,
        wall_ns: 0,
        pitch_rad: f64::from(seq) * 0.01,
        pitch_samples: vec![],
        field: ScanField::variant(100, 25).unwrap(),
        units: RangeUnit::Centimetre,
        partial: None,
        status: 0x10,
        scanner_counters: None,
        ranges: vec![seq as u16; 401],
    }
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<_> = fs::read_dir(dir.join("scenes"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    v.sort();
    v
}

#[test]
fn a_corpus_takes_only_captures_that_its_description_fits() {
    let tmp = tempfile::tempdir().unwrap();
    Corpus::open_or_create(tmp.path(), &info(), StoreOptions::default()).unwrap();
    // The same settings again, with another description: fine.
    let mut again = info();
    again.description = "second session".into();
    Corpus::open_or_create(tmp.path(), &again, StoreOptions::default()).unwrap();
    let mut finer = info();
    finer.scanner.field = ScanField::variant(100, 100).unwrap();
    let mut wider = info();
    wider.capture.pitch_to_rad = 0.5;
    let mut stepped = info();
    stepped.capture.strategy = match stepped.capture.strategy {
        Strategy::StepAndScan => Strategy::ContinuousSweep,
        Strategy::ContinuousSweep => Strategy::StepAndScan,
    };
    for (other, needle) in [(finer, "101 values 1.00° apart"), (wider, "28.65°")] {
        let err = Corpus::open_or_create(tmp.path(), &other, StoreOptions::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("corpus.toml"), "{err}");
        assert!(err.contains(needle), "{err}");
        assert!(err.contains("capture into another directory"), "{err}");
    }
    // In words, as the --strategy flag names them, not as the code does.
    let err = Corpus::open_or_create(tmp.path(), &stepped, StoreOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("the corpus's scenes are a sweep over ")
            || err.contains("the corpus's scenes are a step-and-scan over "),
        "{err}"
    );
    assert!(
        err.contains(", this capture's a sweep over ")
            || err.contains(", this capture's a step-and-scan over "),
        "{err}"
    );
    assert!(
        !err.contains("Sweep") && !err.contains("StepAndScan"),
        "{err}"
    );
}

#[test]
fn a_corpus_has_one_writer_until_it_and_its_open_scenes_are_gone() {
    let tmp = tempfile::tempdir().unwrap();
    let first = Corpus::open_or_create(tmp.path(), &info(), StoreOptions::default()).unwrap();
    let mut scene = first.begin_scene(&header(0)).unwrap();
    scene.append(&scan(0)).unwrap();
    let refused = |why: &str| {
        let err =
            Corpus::open_or_create(tmp.path(), &info(), StoreOptions::default()).expect_err(why);
        let StoreError::Locked { path, holder } = &err else {
            panic!("{why}: {err}");
        };
        assert_eq!(path, &tmp.path().join("corpus.lock"));
        assert_eq!(*holder, Some(std::process::id()), "{why}");
        let message = err.to_string();
        assert!(
            message.contains("corpus.lock")
                && message.contains(&format!("pid {}", std::process::id()))
                && message.contains("capture into another directory"),
            "{message}"
        );
    };
    refused("a second writer while the first is open");
    // Before the lock, a second writer's recovery would have closed the scene in flight.
    assert_eq!(names(tmp.path()), ["000000.scan.partial"]);
    drop(first);
    refused("a second writer while a scene of the first is open");
    scene.append(&scan(1)).unwrap();
    scene.close(SceneOutcome::Complete).unwrap();
    // Everything of the first writer gone: the lock is free again, and the file it leaves
    // behind does not hold it, nor name a process that no longer writes.
    assert!(tmp.path().join("corpus.lock").exists());
    assert_eq!(
        fs::read_to_string(tmp.path().join("corpus.lock")).unwrap(),
        ""
    );
    let lock = acquire_once_released(tmp.path());
    let second = Corpus::open_locked(lock, &info(), StoreOptions::default()).unwrap();
    assert_eq!(second.next_scene_number().unwrap(), 1);
    assert_eq!(second.recover().unwrap(), []);
}

/// The corpus lock just released by this process, taken again. A process another test thread
/// forked while it was held shares the lock's open file until it execs (close-on-exec closes it
/// only then), and with it the flock: for that moment it is still taken, so it is asked for
/// again (ten seconds at most).
fn acquire_once_released(root: &Path) -> CorpusLock {
    for _ in 0..200 {
        match CorpusLock::acquire(root) {
            Err(StoreError::Locked { .. }) => std::thread::sleep(Duration::from_millis(50)),
            taken => return taken.unwrap(),
        }
    }
    CorpusLock::acquire(root).unwrap()
}

#[test]
fn closed_scenes_get_their_final_name_only_when_complete() {
    let tmp = tempfile::tempdir().unwrap();
    let corpus = Corpus::open_or_create(tmp.path(), &info(), StoreOptions::default()).unwrap();
    assert!(tmp.path().join("corpus.toml").exists());
    assert_eq!(corpus.next_scene_number().unwrap(), 0);
    let mut scene = corpus.begin_scene(&header(0)).unwrap();
    for s in 0..20 {
        scene.append(&scan(s)).unwrap();
    }
    assert_eq!(names(tmp.path()), ["000000.scan.partial"]);
    let path = scene.close(SceneOutcome::Complete).unwrap();
    assert_eq!(names(tmp.path()), ["000000.scan"]);
    let s = read_scene(fs::File::open(path).unwrap()).unwrap();
    assert!(s.is_complete());
    assert_eq!(s.scans.len(), 20);
    assert_eq!(corpus.next_scene_number().unwrap(), 1);
    // A scene number is never reused.
    assert!(corpus.begin_scene(&header(0)).is_err());
}

/// A full disk: the pid cannot be written into the lock file, and the corpus still opens (so
/// that the service starts and can report what is wrong). /dev/full fails every write with
/// ENOSPC, as a full card does.
#[cfg(target_os = "linux")]
#[test]
fn a_lock_file_that_cannot_be_written_still_locks() {
    let tmp = tempfile::tempdir().unwrap();
    std::os::unix::fs::symlink("/dev/full", tmp.path().join("corpus.lock")).unwrap();
    let lock = CorpusLock::acquire(tmp.path()).unwrap();
    // Still the one writer.
    let again = CorpusLock::acquire(tmp.path()).unwrap_err();
    assert!(
        matches!(again, StoreError::Locked { holder: None, .. }),
        "{again}"
    );
    drop(lock);
}

#[test]
fn scene_numbers_are_not_given_again_after_scenes_are_moved_away() {
    let tmp = tempfile::tempdir().unwrap();
    let corpus = Corpus::open_or_create(tmp.path(), &info(), StoreOptions::default()).unwrap();
    for n in 0..3 {
        let scene = corpus.begin_scene(&header(n)).unwrap();
        scene.close(SceneOutcome::Complete).unwrap();
    }
    let next = tmp.path().join(NEXT_SCENE_FILE);
    assert_eq!(fs::read_to_string(&next).unwrap(), "3\n");
    // Offloaded to free the disk: the next scene is still 3, not 0.
    for n in 0..3 {
        fs::remove_file(tmp.path().join(format!("scenes/{n:06}.scan"))).unwrap();
    }
    assert_eq!(corpus.next_scene_number().unwrap(), 3);
    // A corpus written before the file existed: the scenes there count, as before.
    fs::remove_file(&next).unwrap();
    assert_eq!(corpus.next_scene_number().unwrap(), 0);
    corpus
        .begin_scene(&header(5))
        .unwrap()
        .close(SceneOutcome::Complete)
        .unwrap();
    assert_eq!(corpus.next_scene_number().unwrap(), 6);
    // Never lowered by an older number.
    corpus
        .begin_scene(&header(4))
        .unwrap()
        .close(SceneOutcome::Complete)
        .unwrap();
    assert_eq!(fs::read_to_string(&next).unwrap(), "6\n");
    // A file that is not a number is an error naming it, never a reason to reuse numbers.
    fs::write(&next, "six").unwrap();
    let e = corpus.next_scene_number().unwrap_err().to_string();
    assert!(
        e.contains(NEXT_SCENE_FILE) && e.contains("not a scene number"),
        "{e}"
    );
}

#[test]
fn recovery_closes_a_torn_partial_as_interrupted() {
    let tmp = tempfile::tempdir().unwrap();
    let corpus = Corpus::open_or_create(tmp.path(), &info(), StoreOptions::default()).unwrap();
    let mut scene = corpus.begin_scene(&header(3)).unwrap();
    for s in 0..5 {
        scene.append(&scan(s)).unwrap();
    }
    let partial = scene.path().to_path_buf();
    // The process dies here: no footer, and half a record at the end.
    drop(scene);
    let mut bytes = fs::read(&partial).unwrap();
    let whole = bytes.len();
    bytes.extend_from_slice(&[0x30, 0x03, 0, 0, 2, 9, 9]);
    fs::write(&partial, &bytes).unwrap();

    assert_eq!(corpus.next_scene_number().unwrap(), 4);
    let done = corpus.recover().unwrap();
    let closed = tmp.path().join("scenes/000003.scan");
    assert_eq!(
        done,
        [Recovered::Closed {
            path: closed.clone(),
            scans: 5
        }]
    );
    assert_eq!(names(tmp.path()), ["000003.scan"]);
    let s = read_scene(fs::File::open(&closed).unwrap()).unwrap();
    assert_eq!(s.scans, (0..5).map(scan).collect::<Vec<_>>());
    assert_eq!(s.tail, Tail::Clean);
    assert!(!s.is_complete());
    let reason = match s.footer.unwrap().outcome {
        SceneOutcome::Interrupted { reason } => reason,
        SceneOutcome::Complete => panic!("recovered scene claims to be complete"),
    };
    assert!(reason.contains(&format!("byte {whole}")), "{reason}");
    // Recovering again finds nothing to do.
    assert_eq!(corpus.recover().unwrap(), []);
}

#[test]
fn recovery_removes_a_partial_without_a_header() {
    let tmp = tempfile::tempdir().unwrap();
    let corpus = Corpus::open_or_create(tmp.path(), &info(), StoreOptions::default()).unwrap();
    let scene = corpus.begin_scene(&header(0)).unwrap();
    let partial = scene.path().to_path_buf();
    drop(scene);
    let bytes = fs::read(&partial).unwrap();
    fs::write(&partial, &bytes[..20]).unwrap();
    let done = corpus.recover().unwrap();
    assert_eq!(done, [Recovered::Removed { path: partial }]);
    assert!(names(tmp.path()).is_empty());
}

#[test]
fn recovery_removes_every_torn_header_a_crash_can_leave() {
    let tmp = tempfile::tempdir().unwrap();
    let corpus = Corpus::open_or_create(tmp.path(), &info(), StoreOptions::default()).unwrap();
    let scene = corpus.begin_scene(&header(0)).unwrap();
    let partial = scene.path().to_path_buf();
    drop(scene);
    let whole = fs::read(&partial).unwrap();
    fs::remove_file(&partial).unwrap();
    // Empty, part of the magic, the magic alone, the whole preamble, all but the header's
    // last byte.
    for len in [0, 3, 8, 12, whole.len() - 1] {
        fs::write(&partial, &whole[..len]).unwrap();
        let done = corpus.recover().unwrap();
        assert_eq!(
            done,
            [Recovered::Removed {
                path: partial.clone()
            }],
            "{len} bytes"
        );
        assert!(names(tmp.path()).is_empty(), "{len} bytes");
    }
}

/// A `.partial` of scene 4 holding `bytes`, beside a closed scene 2.
fn corpus_with_unreadable(tmp: &Path, bytes: &[u8]) -> (Corpus, std::path::PathBuf) {
    let corpus = Corpus::open_or_create(tmp, &info(), StoreOptions::default()).unwrap();
    corpus
        .begin_scene(&header(2))
        .unwrap()
        .close(SceneOutcome::Complete)
        .unwrap();
    let partial = tmp.join("scenes/000004.scan.partial");
    fs::write(&partial, bytes).unwrap();
    (corpus, partial)
}

#[test]
fn recovery_keeps_a_partial_of_a_newer_format_version_and_never_reuses_its_number() {
    let tmp = tempfile::tempdir().unwrap();
    // What a newer tiltscan (format 2.0) left, with scans after its header.
    let mut bytes = MAGIC.to_vec();
    bytes.extend_from_slice(&2u16.to_le_bytes());
    bytes.extend_from_slice(&0u16.to_le_bytes());
    bytes.extend_from_slice(&[7; 300]);
    let (corpus, partial) = corpus_with_unreadable(tmp.path(), &bytes);
    let done = corpus.recover().unwrap();
    let aside = tmp.path().join("scenes/000004.scan.partial.unreadable");
    match done.as_slice() {
        [Recovered::SetAside { path, to, reason }] => {
            assert_eq!((path, to), (&partial, &aside));
            assert!(reason.contains("version 2.0"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(fs::read(&aside).unwrap(), bytes, "kept byte for byte");
    assert_eq!(
        names(tmp.path()),
        ["000002.scan", "000004.scan.partial.unreadable"]
    );
    // Its number stays taken, also across a restart, and recovering again leaves it alone.
    assert_eq!(corpus.next_scene_number().unwrap(), 5);
    drop(corpus);
    let again = Corpus::open_or_create(tmp.path(), &info(), StoreOptions::default()).unwrap();
    assert_eq!(again.recover().unwrap(), []);
    assert_eq!(again.next_scene_number().unwrap(), 5);
}

#[test]
fn recovery_keeps_a_partial_that_is_not_a_scene_and_never_overwrites_an_earlier_one() {
    let tmp = tempfile::tempdir().unwrap();
    let (corpus, partial) = corpus_with_unreadable(tmp.path(), b"not a scene file at all");
    let first = corpus.recover().unwrap();
    assert!(
        matches!(&first[..], [Recovered::SetAside { reason, .. }] if reason.contains("magic")),
        "{first:?}"
    );
    // Another unreadable file of the same number (written by someone else) goes beside it.
    // A damaged header record (bad checksum) is not what a crash leaves either.
    let mut damaged = fs::read(tmp.path().join("scenes/000002.scan")).unwrap();
    damaged[20] ^= 0xFF;
    fs::write(&partial, &damaged).unwrap();
    let second = corpus.recover().unwrap();
    let aside2 = tmp.path().join("scenes/000004.scan.partial.unreadable.2");
    assert!(
        matches!(&second[..], [Recovered::SetAside { to, .. }] if *to == aside2),
        "{second:?}"
    );
    assert_eq!(
        fs::read(tmp.path().join("scenes/000004.scan.partial.unreadable")).unwrap(),
        b"not a scene file at all"
    );
    assert_eq!(fs::read(&aside2).unwrap(), damaged);
    assert_eq!(corpus.next_scene_number().unwrap(), 5);
}

/// Lost blocks where the header should be (what a power cut can leave on some file systems,
/// or other damage): recovery keeps them; only a header cut off is removed.
#[test]
fn recovery_keeps_a_partial_whose_first_blocks_hold_only_zeros() {
    let tmp = tempfile::tempdir().unwrap();
    let (corpus, partial) = corpus_with_unreadable(tmp.path(), b"");
    let closed = fs::read(tmp.path().join("scenes/000002.scan")).unwrap();
    // The whole file zeroed, a few zero bytes, the header record's block zeroed.
    let mut header_zeroed = closed.clone();
    header_zeroed[12..].fill(0);
    for (k, bytes) in [vec![0u8; closed.len()], vec![0u8; 3], header_zeroed]
        .into_iter()
        .enumerate()
    {
        fs::write(&partial, &bytes).unwrap();
        let done = corpus.recover().unwrap();
        let aside = tmp.path().join(match k {
            0 => "scenes/000004.scan.partial.unreadable".to_owned(),
            _ => format!("scenes/000004.scan.partial.unreadable.{}", k + 1),
        });
        assert!(
            matches!(&done[..], [Recovered::SetAside { to, .. }] if *to == aside),
            "{k}: {done:?}"
        );
        assert_eq!(fs::read(&aside).unwrap(), bytes, "{k}: kept byte for byte");
    }
    assert_eq!(corpus.next_scene_number().unwrap(), 5);
}

#[test]
fn an_existing_corpus_description_is_kept_and_checked() {
    let tmp = tempfile::tempdir().unwrap();
    Corpus::open_or_create(tmp.path(), &info(), StoreOptions::default()).unwrap();
    let before = fs::read_to_string(tmp.path().join("corpus.toml")).unwrap();
    let mut other = info();
    other.created_by = "someone else".into();
    Corpus::open_or_create(tmp.path(), &other, StoreOptions::default()).unwrap();
    assert_eq!(
        fs::read_to_string(tmp.path().join("corpus.toml")).unwrap(),
        before
    );
    fs::write(tmp.path().join("corpus.toml"), "format = 3").unwrap();
    let err = Corpus::open_or_create(tmp.path(), &info(), StoreOptions::default()).unwrap_err();
    assert!(err.to_string().contains("corpus.toml"), "{err}");
}

#[test]
fn a_failed_sync_is_reported_and_leaves_the_scene_partial_without_a_footer() {
    let tmp = tempfile::tempdir().unwrap();
    let options = StoreOptions {
        sync_every_scans: 2,
    };
    let corpus = Corpus::open_or_create(tmp.path(), &info(), options)
        .unwrap()
        .with_sync_hook(|_| Err(std::io::Error::other("I/O error from the card")));
    let mut scene = corpus.begin_scene(&header(0)).unwrap();
    // The second scan starts a sync, which fails away from the writer: the close reports it.
    scene.append(&scan(0)).unwrap();
    scene.append(&scan(1)).unwrap();
    let partial = scene.path().to_path_buf();
    let err = scene.close(SceneOutcome::Complete).unwrap_err().to_string();
    assert!(err.contains(&partial.display().to_string()), "{err}");
    assert!(err.contains("I/O error from the card"), "{err}");
    assert_eq!(names(tmp.path()), ["000000.scan.partial"]);
    let s = read_scene(fs::File::open(&partial).unwrap()).unwrap();
    assert_eq!(s.scans, [scan(0), scan(1)]);
    assert!(s.footer.is_none(), "never closed as complete");
}

/// `tiltscand capture --out out` with a scanner and a CAN adapter that do not exist.
fn capture_without_devices(out: &Path) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_tiltscand"))
        .args([
            "capture",
            "--lms",
            "/nonexistent/ttyLMS",
            "--can",
            "slcan:/nonexistent/ttyCAN",
        ])
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn a_capture_into_a_corpus_another_process_writes_is_refused_before_the_devices_are_opened() {
    let tmp = tempfile::tempdir().unwrap();
    let _held = CorpusLock::acquire(tmp.path()).unwrap();
    // Devices that do not exist: the lock must be what stops the capture, before them.
    let out = capture_without_devices(tmp.path());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("corpus.lock")
            && stderr.contains(&format!("pid {}", std::process::id()))
            && !stderr.contains("nonexistent"),
        "{stderr}"
    );
    assert!(!tmp.path().join("scenes").exists(), "nothing written");
}

#[test]
fn a_capture_whose_devices_fail_leaves_no_new_corpus_directory_behind() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("new-corpus");
    let run = capture_without_devices(&out);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        !run.status.success() && stderr.contains("/nonexistent/"),
        "{stderr}"
    );
    assert!(
        !out.exists(),
        "created {} for a capture that never started",
        out.display()
    );
}
