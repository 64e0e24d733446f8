//! The command line as a user meets it: how `tiltscan-learn` words its errors.

use crate::learn;

/// A bad `--grid` or `--config` file is printed as the toml crate writes it, on several lines
/// (the quoted line with a caret under the mistake), after the file's name; the corpus is not
/// read first.
#[test]
fn toml_errors_keep_their_lines_after_the_file_name() {
    let tmp = tempfile::tempdir().unwrap();
    let grid = tmp.path().join("grid.toml");
    std::fs::write(&grid, "types = [2]\nsuport = [0.2]\n").unwrap();
    let config = tmp.path().join("run.toml");
    std::fs::write(&config, "[lda]\niterations = \"x\"\n").unwrap();
    let corpus = tmp.path().join("no-corpus");
    let out = tmp.path().join("out");
    for (args, file, quoted) in [
        (
            vec![
                "sweep".as_ref(),
                corpus.as_os_str(),
                "--grid".as_ref(),
                grid.as_os_str(),
            ],
            &grid,
            "suport = [0.2]",
        ),
        (
            vec![
                "run".as_ref(),
                corpus.as_os_str(),
                "--classes".as_ref(),
                "2".as_ref(),
                "--config".as_ref(),
                config.as_os_str(),
            ],
            &config,
            "iterations = \"x\"",
        ),
    ] {
        let mut args = args;
        args.extend(["--out".as_ref(), out.as_os_str()]);
        let o = learn(&args);
        assert!(!o.status.success());
        let err = String::from_utf8(o.stderr).unwrap();
        let lines: Vec<&str> = err.lines().collect();
        assert!(
            lines[0].starts_with(&format!("tiltscan-learn: {}: ", file.display()))
                && lines[0].contains("line 2"),
            "{err}"
        );
        let q = lines.iter().position(|l| l.ends_with(quoted));
        assert!(
            q.is_some_and(|q| lines.get(q + 1).is_some_and(|l| l.contains('^'))),
            "{err}"
        );
    }
}
