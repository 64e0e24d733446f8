//! `tiltscan-demo` as a user meets it: its command line and its outputs.

use std::process::Command;

fn demo(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_tiltscan-demo"))
        .args(args)
        .output()
        .unwrap()
}

/// A file given as `--out` is refused at once, said plainly (it was "File exists (os error
/// 17)"), and a negative seed by its flag, not as an unknown argument.
#[test]
fn demo_refuses_a_file_as_out_and_a_negative_seed_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    let afile = tmp.path().join("afile.txt");
    std::fs::write(&afile, "").unwrap();
    let o = demo(&["--out".as_ref(), afile.as_os_str()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert_eq!(
        err.trim_end(),
        format!(
            "tiltscan-demo: --out: {}: is a file, not a folder",
            afile.display()
        )
    );
    let o = demo(&["--seed".as_ref(), "-1".as_ref()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("invalid value '-1' for '--seed <SEED>': cannot be negative"),
        "{err}"
    );
}

/// `--corpus` with `--worlds` is refused (it captured the worlds and learned the corpus's K),
/// and `--worlds` alone learns as many classes as its objects have: three scenes of corpus one
/// (boxes and balloons) give K = 2, where the default corpus two made it 5. With stdout and
/// stderr both closed (`| head` done reading) the demo still runs to its end, exit 0, and
/// writes its report (a closed stdout was a panic, exit 101, at the first line), titled by the
/// worlds' folder.
#[test]
fn demo_takes_its_classes_from_the_worlds_and_refuses_them_with_a_corpus() {
    let _cores = crate::real_time_blocking();
    let tmp = tempfile::tempdir().unwrap();
    let worlds = tmp.path().join("worlds");
    std::fs::create_dir_all(&worlds).unwrap();
    for scene in 1..=3 {
        let world = crate::learn::corpus_one(scene);
        std::fs::copy(&world, worlds.join(world.file_name().unwrap())).unwrap();
    }
    let out = tmp.path().join("out");
    let o = demo(&[
        "--out".as_ref(),
        out.as_os_str(),
        "--corpus".as_ref(),
        "one".as_ref(),
        "--worlds".as_ref(),
        worlds.as_os_str(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("the argument '--corpus <CORPUS>' cannot be used with '--worlds <WORLDS>'"),
        "{err}"
    );
    assert!(!out.exists());

    let closed = || {
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        writer
    };
    let o = Command::new(env!("CARGO_BIN_EXE_tiltscan-demo"))
        .arg("--out")
        .arg(&out)
        .arg("--worlds")
        .arg(&worlds)
        .stdout(closed())
        .stderr(closed())
        .status()
        .unwrap();
    assert_eq!(o.code(), Some(0));
    assert!(out.join("report/report.html").is_file());
    let run: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("run/run.json")).unwrap()).unwrap();
    assert_eq!(run["classes"], 2);
    // Named by what it captured, not by its folder, `corpus` in every demo.
    assert_eq!(run["corpus"], "worlds");
    let info = std::fs::read_to_string(out.join("corpus/corpus.toml")).unwrap();
    assert!(info.contains("name = \"worlds\""), "{info}");
    let page = std::fs::read_to_string(out.join("report/report.html")).unwrap();
    assert!(page.contains("tiltscan report — worlds"));
}
