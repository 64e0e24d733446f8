//! A simulated robot for tiltscan: a world to scan, an LMS291-S05 and a PowerCube hinge that
//! answer like the real devices, served in-process or on pseudo-terminals.

pub mod capture;
pub mod fault;
pub mod line;
pub mod lms291;
pub mod pitch;
pub mod powercube;
pub mod slcan_adapter;
pub mod world;

/// A flag's count or seed, for the binaries' `value_parser`: a whole number, 0 or more, with
/// a message saying so for a negative one (the flag also has `allow_negative_numbers`, so that
/// `--seed -1` reaches here instead of "unexpected argument '-1'").
pub fn whole_number<T: std::str::FromStr>(text: &str) -> Result<T, String> {
    let t = text.trim();
    t.parse().map_err(|_| {
        if t.starts_with('-') && t.parse::<f64>().is_ok() {
            "cannot be negative: give a whole number, 0 or more".to_owned()
        } else {
            "not a whole number (0, 1, 2, ...), or too large".to_owned()
        }
    })
}
