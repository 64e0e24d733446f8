//! The grid and config files in `learner/examples/`, which the READMEs and RESULTS.md tell a
//! user to pass as they are: each must read, and hold the runs its comment says.

use std::path::{Path, PathBuf};

use tiltscan_learner::run::{RunConfig, RunConfigFile};
use tiltscan_learner::sweep::Grid;

fn example(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join(rel)
}

/// `(file, feature settings, LDA runs, baseline runs)`, as each file's comment says.
const GRIDS: [(&str, usize, usize, usize); 5] = [
    ("grid.toml", 440, 21_560, 1_320),
    ("grids/region.toml", 10, 490, 30),
    ("grids/region2.toml", 5, 245, 15),
    ("grids/seeds.toml", 1, 5, 0),
    ("grids/stopseeds.toml", 3, 15, 0),
];

#[test]
fn every_example_grid_reads_and_holds_the_runs_its_comment_says() {
    for (file, sets, lda, baseline) in GRIDS {
        let grid = Grid::read(&example(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        grid.validate().unwrap_or_else(|e| panic!("{file}: {e}"));
        let feature_sets = grid.feature_sets().len();
        let linkage_runs = if grid.linkages { feature_sets * 3 } else { 0 };
        assert_eq!(
            (feature_sets, grid.lda_runs(), linkage_runs),
            (sets, lda, baseline),
            "{file}"
        );
    }
    // The thesis's grid as it stands, as its comment says.
    assert_eq!(Grid::read(&example("grid.toml")).unwrap(), Grid::thesis());
}

#[test]
fn every_example_grid_file_is_tested() {
    let dir = example("grids");
    let mut found: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| format!("grids/{}", e.unwrap().file_name().to_string_lossy()))
        .collect();
    found.sort();
    let mut listed: Vec<String> = GRIDS
        .iter()
        .map(|g| g.0.to_owned())
        .filter(|f| f.starts_with("grids/"))
        .collect();
    listed.sort();
    assert_eq!(
        found,
        listed,
        "a grid in {} without its row in GRIDS",
        dir.display()
    );
}

/// Applied as `sweep` applies its `--config` (over the thesis's settings with one chain), it
/// sets four chains and nothing else.
#[test]
fn the_four_chain_config_sets_four_chains_and_nothing_else() {
    let file = RunConfigFile::read(&example("chains4.toml")).unwrap();
    let sweep_base = || {
        let mut c = RunConfig::thesis(5).unwrap();
        c.lda.chains = 1;
        c
    };
    let mut config = sweep_base();
    config.apply(&file).unwrap();
    let mut expected = sweep_base();
    expected.lda.chains = 4;
    assert_eq!(config, expected);
}
