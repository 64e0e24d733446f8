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
