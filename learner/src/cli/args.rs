//! What the subcommands share: negative numbers reach each flag's own check (`--alpha -1` is
//! refused by the range of `--alpha`, not as an unknown argument `-1`), counts and seeds say so
//! when given a negative number, `--crop-box`'s six comma-separated numbers, [`plural`], and [`on_corpus`].

use std::any::TypeId;
use std::path::Path;
use std::str::FromStr;

use clap::Command;
use tiltscan_learner::sweep::Shard;

/// `cmd` and all its subcommands with every flag that takes a value letting a negative number
/// through to the flag's parser and checks ([`clap::Arg::allow_negative_numbers`]), whose
/// message names the flag and its range; clap's own default is "unexpected argument '-1'". The
/// counts and seeds (`usize`, `u64`) are parsed by [`whole`]; `--shard` takes `-1/8` to its
/// own parser too.
pub fn negative_numbers_reach_their_flag(cmd: Command) -> Command {
    cmd.mut_args(|arg| {
        if !arg.get_action().takes_values() {
            return arg;
        }
        let kind = arg.get_value_parser().type_id();
        let arg = arg.allow_negative_numbers(true);
        if kind == TypeId::of::<usize>() {
            arg.value_parser(whole::<usize>)
        } else if kind == TypeId::of::<u64>() {
            arg.value_parser(whole::<u64>)
        } else if kind == TypeId::of::<Shard>() {
            arg.allow_hyphen_values(true)
        } else {
            arg
        }
    })
    .mut_subcommands(negative_numbers_reach_their_flag)
}

/// `error` of `what` (`run on`, `prepare`) the corpus `corpus`, said so unless its message
/// begins with the corpus's path already (`run on C: C: not a corpus folder` said it twice).
pub fn on_corpus(what: &str, corpus: &Path, error: impl Into<anyhow::Error>) -> anyhow::Error {
    let error = error.into();
    let name = corpus.display().to_string();
    if error.to_string().starts_with(&name) {
        error
    } else {
        error.context(format!("{what} {name}"))
    }
}

/// `n` and the noun for it: `1 chunk`, `2 chunks`.
pub fn plural(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

/// A count or a seed: a whole number, 0 or more (the flag's own check may then ask for more).
pub fn whole<T: FromStr>(text: &str) -> Result<T, String> {
    let t = text.trim();
    t.parse().map_err(|_| {
        if t.starts_with('-') && t.parse::<f64>().is_ok() {
            "cannot be negative: give a whole number, 0 or more".to_owned()
        } else if !t.is_empty() && t.bytes().all(|b| b.is_ascii_digit()) {
            "is too large".to_owned()
        } else {
            "not a whole number (0, 1, 2, ...)".to_owned()
        }
    })
}

/// `--crop-box xmin,ymin,zmin,xmax,ymax,zmax`, in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CropBox {
    /// `xmin,ymin,zmin`.
    pub min: [f64; 3],
    /// `xmax,ymax,zmax`.
    pub max: [f64; 3],
}

/// Parses [`CropBox`]: six numbers separated by commas (spaces around them allowed).
pub fn crop_box(text: &str) -> Result<CropBox, String> {
    let fields: Vec<&str> = text.split(',').map(str::trim).collect();
    if fields.len() != 6 {
        return Err(format!(
            "give six numbers xmin,ymin,zmin,xmax,ymax,zmax separated by commas (e.g. \
             -1,-1,0,1,1,2), not {}",
            fields.len()
        ));
    }
    let mut v = [0.0; 6];
    for (k, (f, slot)) in fields.iter().zip(&mut v).enumerate() {
        *slot = f.parse().map_err(|_| {
            let name = ["xmin", "ymin", "zmin", "xmax", "ymax", "zmax"][k];
            format!("{name} {f:?} is not a number")
        })?;
    }
    Ok(CropBox {
        min: [v[0], v[1], v[2]],
        max: [v[3], v[4], v[5]],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_say_they_cannot_be_negative() {
        assert_eq!(whole::<usize>("12"), Ok(12));
        assert_eq!(
            whole::<usize>("-1").unwrap_err(),
            "cannot be negative: give a whole number, 0 or more"
        );
        assert_eq!(
            whole::<usize>("1.5").unwrap_err(),
            "not a whole number (0, 1, 2, ...)"
        );
        assert_eq!(
            whole::<u64>("99999999999999999999999").unwrap_err(),
            "is too large"
        );
    }

    #[test]
    fn a_crop_box_is_six_numbers_separated_by_commas() {
        assert_eq!(
            crop_box("-1,-1,-2, 1,1,-1"),
            Ok(CropBox {
                min: [-1.0, -1.0, -2.0],
                max: [1.0, 1.0, -1.0]
            })
        );
        let e = crop_box("0").unwrap_err();
        assert!(
            e.starts_with("give six numbers") && e.ends_with("not 1"),
            "{e}"
        );
        assert_eq!(
            crop_box("0,0,x,1,1,1").unwrap_err(),
            "zmin \"x\" is not a number"
        );
    }
}
