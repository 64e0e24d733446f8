//! Capturing a corpus from world files with the daemon's own drivers and capture engine,
//! in-process and in virtual time.
//!
//! Each world file becomes one scene: a fresh simulated LMS291 (at power-on, 9600 Bd) and
//! PowerCube are set up for it, the daemon's [`LmsDriver`] finds the scanner's rate and switches
//! it to 500000 Bd, the [`Hinge`] driver resets and homes the module, and the [`Capturer`]
//! sweeps and writes the scene through the crash-safe [`Corpus`] store — the code paths of
//! `tiltscand capture`, with only the serial line and the CAN bus simulated. Beside
//! `scenes/NNNNNN.scan` it writes `truth/NNNNNN.json` (the object every value hit, matched to
//! the scene file's scans by their raw values, which the simulated noise makes unique).
//!
//! Run it on a tokio runtime whose clock is paused (`start_paused(true)`): timers then fire as
//! soon as every task waits, so a 12-second sweep costs only the CPU time of simulating it.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tiltscan_daemon::capture::drivers::{LmsScanner, PowerCubeHinge};
use tiltscan_daemon::capture::{
    CaptureError, CaptureOptions, Capturer, HingeDevice, Progress, ScannerDevice, SceneReport,
};
use tiltscan_daemon::hinge::{Hinge, HingeConfig, HingeError};
use tiltscan_daemon::lms::{LmsConfig, LmsDriver, LmsError};
use tiltscan_daemon::store::{Corpus, StoreError, StoreOptions};
use tiltscan_daemon::transport::InProcessBus;
use tiltscan_protocol::corpus::{CorpusInfo, TRUTH_DIR};
use tiltscan_protocol::powercube::ModuleId;
use tiltscan_protocol::scene::{CaptureSettings, SceneError, Strategy, read_scene};
use tiltscan_protocol::truth::{
    BACKGROUND_CLASSES, ScanLabels, SceneTruth, TruthError, TruthObject, truth_file_name,
};
use tokio::sync::watch;
use tokio::time::Instant;

use crate::line::SimLine;
use crate::lms291::{Lms291Config, Lms291Handle};
use crate::powercube::{HingeFaults, ModuleParams, SimModule};
use crate::world::{World, WorldError};

/// How to capture.
#[derive(Debug, Clone, PartialEq)]
pub struct SimCaptureOptions {
    /// Step-and-scan or continuous sweep.
    pub strategy: Strategy,
    /// First pitch, degrees.
    pub pitch_from_deg: f64,
    /// Last pitch, degrees.
    pub pitch_to_deg: f64,
    /// Pitch step between scans, degrees.
    pub pitch_step_deg: f64,
    /// Seeds the scanner's noise; scene `i` uses `seed + i`.
    pub seed: u64,
    /// The corpus's description in `corpus.toml`.
    pub description: String,
    /// The corpus's name in `corpus.toml` (the title of its reports); empty for none.
    pub name: String,
}

impl Default for SimCaptureOptions {
    /// The thesis rig: a continuous sweep from −30° to +30° in 0.33° steps.
    fn default() -> Self {
        Self {
            strategy: Strategy::ContinuousSweep,
            pitch_from_deg: -30.0,
            pitch_to_deg: 30.0,
            pitch_step_deg: 0.33,
            seed: 1,
            description: "simulated capture".to_owned(),
            name: String::new(),
        }
    }
}

/// One captured scene.
#[derive(Debug, Clone)]
pub struct CapturedScene {
    /// The world file it shows.
    pub world: PathBuf,
    /// What the capture engine reported (the scene file's path, scans, virtual duration).
    pub report: SceneReport,
    /// The truth file written beside it.
    pub truth: PathBuf,
}

/// Why a simulated capture failed, naming the world file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimCaptureError {
    /// The world file could not be loaded.
    #[error("{}: {source}", path.display())]
    World {
        /// The world file.
        path: PathBuf,
        /// Why.
        source: WorldError,
    },
    /// The scanner driver failed.
    #[error("{}: scanner: {source}", path.display())]
    Scanner {
        /// The world file.
        path: PathBuf,
        /// Why.
        source: LmsError,
    },
    /// The hinge driver failed.
    #[error("{}: hinge: {source}", path.display())]
    Hinge {
        /// The world file.
        path: PathBuf,
        /// Why.
        source: HingeError,
    },
    /// The capture engine failed.
    #[error("{}: capture: {source}", path.display())]
    Capture {
        /// The world file.
        path: PathBuf,
        /// Why.
        source: CaptureError,
    },
    /// The corpus store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The captured scene could not be read back.
    #[error("{}: {source}", path.display())]
    ReadBack {
        /// The scene file.
        path: PathBuf,
        /// Why.
        source: SceneError,
    },
    /// A scan in the file was not among those the simulated scanner sent.
    #[error("{}: scan {sequence} is not in the simulator's truth log", path.display())]
    Unmatched {
        /// The scene file.
        path: PathBuf,
        /// The scan.
        sequence: u32,
    },
    /// The truth file could not be written.
    #[error(transparent)]
    Truth(#[from] TruthError),
    /// The truth folder could not be created.
    #[error("{}: {source}", path.display())]
    Io {
        /// The folder.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// The id the simulated module answers to.
const MODULE_ID: u8 = 11;

/// Captures one scene per world file into the corpus at `corpus_dir` (created if absent;
/// appended to if it exists), writing each scene's truth. `progress` is called once per scan.
pub async fn capture_worlds(
    worlds: &[PathBuf],
    corpus_dir: &Path,
    options: &SimCaptureOptions,
    progress: &mut (dyn FnMut(&Path, Progress) + Send),
) -> Result<Vec<CapturedScene>, SimCaptureError> {
    let mut scenes = Vec::with_capacity(worlds.len());
    for (i, world) in worlds.iter().enumerate() {
        let seed = options.seed.wrapping_add(i as u64);
        scenes.push(capture_world(world, corpus_dir, options, seed, progress).await?);
    }
    Ok(scenes)
}

async fn capture_world(
    world_path: &Path,
    corpus_dir: &Path,
    options: &SimCaptureOptions,
    seed: u64,
    progress: &mut (dyn FnMut(&Path, Progress) + Send),
) -> Result<CapturedScene, SimCaptureError> {
    let path = world_path.to_path_buf();
    let world = World::load(world_path).map_err(|source| SimCaptureError::World {
        path: path.clone(),
        source,
    })?;
    let scene = Arc::new(world.scene());

    // The module id is a constant the simulated module and the driver share.
    let id = ModuleId::new(MODULE_ID).map_err(|e| SimCaptureError::Io {
        path: path.clone(),
        source: std::io::Error::other(e.to_string()),
    })?;
    let bus = InProcessBus::new();
    let module = SimModule::new(ModuleParams {
        id,
        ..Default::default()
    });
    module.spawn(bus.node("powercube"), HingeFaults::none(), seed);
    let (host, device) = SimLine::pair(9600, 9600, seed);
    let lms = Lms291Handle::spawn(
        device,
        Arc::clone(&scene),
        Arc::new(module.clone()),
        Lms291Config {
            seed,
            ..Lms291Config::default()
        },
    );

    let hinge = Hinge::connect(bus.node("daemon"), HingeConfig::new(id))
        .await
        .map_err(|source| SimCaptureError::Hinge {
            path: path.clone(),
            source,
        })?;
    let driver = LmsDriver::connect(host, LmsConfig::default())
        .await
        .map_err(|source| SimCaptureError::Scanner {
            path: path.clone(),
            source,
        })?;
    let settings = CaptureSettings {
        strategy: options.strategy,
        pitch_from_rad: options.pitch_from_deg.to_radians(),
        pitch_to_rad: options.pitch_to_deg.to_radians(),
        pitch_step_rad: options.pitch_step_deg.to_radians(),
    };
    let mut capture_options = CaptureOptions::new(settings);
    capture_options.notes.insert(
        "world".to_owned(),
        world.spec().name.clone().unwrap_or_default(),
    );
    capture_options
        .notes
        .insert("world_file".to_owned(), world_path.display().to_string());
    let mut capturer = Capturer::new(
        LmsScanner::spawn(driver),
        PowerCubeHinge::new(hinge),
        capture_options,
        Instant::now(),
    );
    let mut info = CorpusInfo::new(
        concat!("tiltscan-sim ", env!("CARGO_PKG_VERSION")),
        capturer.scanner().info(),
        capturer.hinge().info(),
        settings,
        capturer.options().calibration,
    );
    info.description.clone_from(&options.description);
    info.name.clone_from(&options.name);
    let corpus = Corpus::open_or_create(corpus_dir, &info, StoreOptions::default())?;
    let (_stop_tx, mut stop) = watch::channel(false);
    let report = capturer
        .capture_scene(&corpus, &mut stop, &mut |p: Progress| {
            progress(world_path, p)
        })
        .await
        .map_err(|source| SimCaptureError::Capture {
            path: path.clone(),
            source,
        })?;
    capturer
        .stop_streaming()
        .await
        .map_err(|source| SimCaptureError::Capture {
            path: path.clone(),
            source,
        })?;

    let truth_path = write_truth(
        &world,
        world_path,
        &scene_number(&report.path),
        &report,
        &lms,
    )?;
    Ok(CapturedScene {
        world: path,
        report,
        truth: truth_path,
    })
}

/// The `NNNNNN` of `scenes/NNNNNN.scan`.
fn scene_number(path: &Path) -> Option<u64> {
    path.file_stem()?.to_str()?.parse().ok()
}

fn write_truth(
    world: &World,
    world_path: &Path,
    number: &Option<u64>,
    report: &SceneReport,
    lms: &Lms291Handle,
) -> Result<PathBuf, SimCaptureError> {
    let scene_path = &report.path;
    let read_back = |source| SimCaptureError::ReadBack {
        path: scene_path.clone(),
        source,
    };
    let file = std::fs::File::open(scene_path).map_err(|e| {
        read_back(SceneError::Io {
            offset: 0,
            source: e,
        })
    })?;
    let scene = read_scene(std::io::BufReader::new(file)).map_err(read_back)?;
    let instance = world.scene();
    let objects = instance
        .objects()
        .iter()
        .map(|o| TruthObject {
            name: o.name.clone(),
            class: o.class.clone(),
            background: BACKGROUND_CLASSES.contains(&o.class.as_str()),
        })
        .collect();
    let mut truth = SceneTruth::new(
        world.spec().name.clone().unwrap_or_default(),
        Some(world_path.display().to_string()),
        instance.seed(),
        objects,
    );
    let log = lms.truth.scans();
    for record in &scene.scans {
        let sent = log.iter().rev().find(|s| s.values == record.ranges).ok_or(
            SimCaptureError::Unmatched {
                path: scene_path.clone(),
                sequence: record.sequence,
            },
        )?;
        truth.scans.push(ScanLabels {
            sequence: record.sequence,
            objects: sent.beams.iter().map(|b| b.object.map(|o| o.0)).collect(),
        });
    }
    let dir = scene_path
        .parent()
        .and_then(Path::parent)
        .map(|root| root.join(TRUTH_DIR))
        .ok_or_else(|| SimCaptureError::Io {
            path: scene_path.clone(),
            source: std::io::Error::other("scene file outside a corpus"),
        })?;
    std::fs::create_dir_all(&dir).map_err(|source| SimCaptureError::Io {
        path: dir.clone(),
        source,
    })?;
    let name = match number {
        Some(n) => truth_file_name(*n),
        None => format!("{}.json", scene_path.display()),
    };
    let path = dir.join(name);
    truth.write(&path)?;
    Ok(path)
}
