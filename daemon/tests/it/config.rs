//! The `tiltscand run` config: the shipped example parses, and every mistake is one error
//! naming the key and where it is.

use std::path::Path;

use tiltscan_daemon::config::{Config, ConfigError, LogFormat, StrategyName, parse_variant};
use tiltscan_daemon::hinge::DEFAULT_TOLERANCE_DEG;
use tiltscan_protocol::scene::{HingeInfo, ScanField};

fn example_path() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/tiltscand.toml")
}

fn example() -> String {
    std::fs::read_to_string(example_path()).unwrap()
}

#[test]
fn the_example_config_parses() {
    let c = Config::load(&example_path()).unwrap();
    assert_eq!(c.lms.path, Path::new("/dev/lms291"));
    assert_eq!(c.lms.baud, 500_000);
    assert_eq!(c.hinge.can, "slcan:/dev/canable@500k");
    assert_eq!(c.hinge.module_id, 11);
    assert_eq!(c.hinge.tolerance_deg, DEFAULT_TOLERANCE_DEG);
    assert_eq!(c.capture.strategy, StrategyName::Sweep);
    assert_eq!(c.capture.pitch_step_deg, 0.33);
    assert_eq!(
        parse_variant(&c.capture.variant).unwrap(),
        ScanField::variant(100, 25).unwrap()
    );
    assert_eq!(c.corpus.sync_every_scans, 16);
    assert_eq!(c.service.socket, Path::new("/run/tiltscand/control.sock"));
    assert_eq!(c.service.log_format, LogFormat::Human);
}

#[test]
fn a_capture_table_with_some_keys_keeps_the_defaults_for_the_rest() {
    let text = "[lms]\npath = \"/dev/lms291\"\n[hinge]\ncan = \"socketcan:can0\"\n\
                [capture]\npitch_from_deg = -1.0\npitch_to_deg = 1.0\n\
                [corpus]\ndir = \"c\"\n[service]\nsocket = \"s\"\n";
    let c = Config::parse(text, Path::new("x.toml")).unwrap();
    assert_eq!(
        (c.capture.pitch_from_deg, c.capture.pitch_to_deg),
        (-1.0, 1.0)
    );
    assert_eq!(c.capture.strategy, StrategyName::Sweep);
    assert_eq!(c.capture.pitch_step_deg, 0.33);
    assert_eq!(c.capture.variant, "100:0.25");
    assert_eq!(c.capture.poll_hz, 200.0);
    assert_eq!(c.hinge.tolerance_deg, DEFAULT_TOLERANCE_DEG);
}

#[test]
fn an_unknown_key_is_named_with_its_line() {
    let text = example().replace("module_id = 11", "modul_id = 11");
    let line = text
        .lines()
        .position(|l| l.starts_with("modul_id"))
        .unwrap()
        + 1;
    let err = Config::parse(&text, Path::new("my.toml")).unwrap_err();
    assert!(matches!(err, ConfigError::Parse { .. }));
    let msg = err.to_string();
    assert!(msg.contains("my.toml"), "{msg}");
    assert!(msg.contains("modul_id"), "{msg}");
    assert!(msg.contains(&format!("line {line}")), "{msg}");
    assert!(!msg.contains('\n'), "one line: {msg}");
}

#[test]
fn bad_values_name_their_key() {
    let cases = [
        (
            "variant = \"100:0.25\"",
            "variant = \"180:0.25\"",
            "capture.variant",
        ),
        ("poll_hz = 200.0", "poll_hz = 50.0", "capture.poll_hz"),
        ("baud = 500000", "baud = 57600", "lms.baud"),
        ("module_id = 11", "module_id = 40", "hinge.module_id"),
        (
            "can = \"slcan:/dev/canable@500k\"",
            "can = \"can0\"",
            "hinge.can",
        ),
        ("pitch_step_deg = 0.33", "pitch_step_deg = 0.0", "capture"),
        (
            "tolerance_deg = 0.115",
            "tolerance_deg = 0.0",
            "hinge.tolerance_deg",
        ),
        (
            "tolerance_deg = 0.115",
            "tolerance_deg = 2.5",
            "hinge.tolerance_deg",
        ),
        (
            "tolerance_deg = 0.115",
            "tolerance_deg = nan",
            "hinge.tolerance_deg",
        ),
    ];
    for (from, to, key) in cases {
        let text = example().replace(from, to);
        assert_ne!(text, example(), "{from}");
        let err = Config::parse(&text, Path::new("x.toml")).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains(&format!("{key}:")), "{key}: {msg}");
        // A config error (`run` exits 78 on it, the unit does not restart), naming the file.
        assert!(matches!(err, ConfigError::Invalid { .. }), "{key}: {msg}");
        assert!(msg.starts_with("config x.toml: "), "{key}: {msg}");
    }
    let text = example().replace("strategy = \"sweep\"", "strategy = \"nod\"");
    let msg = Config::parse(&text, Path::new("x.toml"))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("nod") && msg.contains("line"), "{msg}");
}

#[test]
fn a_park_pitch_that_is_not_a_number_is_refused_at_load() {
    for bad in ["nan", "inf", "-inf"] {
        let text = example().replace("park_deg = 0.0", &format!("park_deg = {bad}"));
        assert_ne!(text, example());
        let err = Config::parse(&text, Path::new("my.toml")).unwrap_err();
        assert!(matches!(err, ConfigError::Invalid { .. }), "{bad}: {err}");
        let msg = err.to_string();
        assert!(
            msg.contains("my.toml") && msg.contains("hinge.park_deg:"),
            "{msg}"
        );
    }
}

#[test]
fn hinge_limits_come_in_pairs_and_hold_the_capture_range_and_the_park_pitch() {
    let parse = |from: &str, to: &str| {
        let text = example().replace(from, to);
        assert_ne!(text, example(), "{from}");
        Config::parse(&text, Path::new("my.toml"))
    };
    let c = parse("max_deg = 35.0", "max_deg = 40.5").unwrap();
    assert_eq!(c.hinge.limits_deg().unwrap(), Some((-35.0, 40.5)));
    let neither = parse("min_deg = -35.0\nmax_deg = 35.0\n", "").unwrap();
    assert_eq!(neither.hinge.limits_deg().unwrap(), None);
    let cases = [
        ("max_deg = 35.0\n", "", "hinge.max_deg: missing"),
        ("min_deg = -35.0\n", "", "hinge.min_deg: missing"),
        ("max_deg = 35.0", "max_deg = -40.0", "hinge.min_deg:"),
        ("max_deg = 35.0", "max_deg = nan", "hinge.min_deg:"),
        ("max_deg = 35.0", "max_deg = 25.0", "capture: pitch range"),
        ("min_deg = -35.0", "min_deg = -29.9", "capture: pitch range"),
        (
            "park_deg = 0.0",
            "park_deg = -35.5",
            "hinge.park_deg: park pitch",
        ),
    ];
    for (from, to, wanted) in cases {
        let msg = parse(from, to).unwrap_err().to_string();
        assert!(
            msg.contains("my.toml") && msg.contains(wanted) && !msg.contains('\n'),
            "{to}: {msg}"
        );
    }
    // The edges are inside.
    parse("max_deg = 35.0", "max_deg = 30.0").unwrap();
}

#[test]
fn a_park_pitch_outside_the_modules_limits_is_refused_once_it_is_up() {
    let limits = HingeInfo {
        module_id: 11,
        description: "test".into(),
        min_rad: (-90.0f64).to_radians(),
        max_rad: 90.0f64.to_radians(),
    };
    let park = |deg: &str| {
        // No limits of its own asked for: the module's are the ones that count.
        let text = example()
            .replace("min_deg = -35.0\nmax_deg = 35.0\n", "")
            .replace("park_deg = 0.0", &format!("park_deg = {deg}"));
        Config::parse(&text, Path::new("my.toml"))
            .unwrap()
            .check_hinge_limits(Path::new("my.toml"), &limits)
    };
    park("0.0").unwrap();
    park("-90.0").unwrap();
    park("45.5").unwrap();
    for bad in ["90.5", "-120.0", "1e300"] {
        let msg = park(bad).unwrap_err().to_string();
        assert!(
            msg.contains("my.toml") && msg.contains("hinge.park_deg:") && msg.contains("limits"),
            "{bad}: {msg}"
        );
    }
}

#[test]
fn a_missing_file_says_which() {
    let err = Config::load(Path::new("/nonexistent/tiltscand.toml")).unwrap_err();
    assert!(
        err.to_string().contains("/nonexistent/tiltscand.toml"),
        "{err}"
    );
}

#[test]
fn variants() {
    assert_eq!(parse_variant("100:1").unwrap().count, 101);
    assert_eq!(parse_variant("180:0.5").unwrap().count, 361);
    assert_eq!(parse_variant("100:0.25").unwrap().count, 401);
    for bad in ["180:0.25", "90:1", "100", "100:0.3", ":1", "x:y"] {
        assert!(parse_variant(bad).is_err(), "{bad}");
    }
}
