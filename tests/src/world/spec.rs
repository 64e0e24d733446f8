//! The world file: its serde structs, loading and validation.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::build::{Build, Stance};

/// Why a world file could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WorldError {
    /// The file could not be read.
    #[error("{path}: cannot read world file: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// The file is not valid TOML or does not match the format (the message names line,
    /// column and key).
    #[error("{origin}: {source}")]
    Parse {
        /// The file name, or a description of where the text came from.
        origin: String,
        /// The parser's error, with its location.
        source: Box<toml::de::Error>,
    },
    /// A value is out of its allowed range, or names clash.
    #[error("{origin}: {field}: {reason}")]
    Invalid {
        /// The file name, or a description of where the text came from.
        origin: String,
        /// The offending field, e.g. `object[2] "chair-1".chair.seat_height`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
}

fn yes() -> bool {
    true
}

/// The whole file. See the module documentation for the format.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldSpec {
    /// A human-readable name for the scene.
    #[serde(default)]
    pub name: Option<String>,
    /// The seed used when none is given to [`World::instantiate`](super::World::instantiate).
    #[serde(default)]
    pub seed: u64,
    /// Whether the plane z = 0 is there.
    #[serde(default = "yes")]
    pub floor: bool,
    /// The jitter applied to objects marked `vary = true` that give none of their own.
    #[serde(default)]
    pub variation: Variation,
    /// Vertical rectangular walls.
    #[serde(default, rename = "wall")]
    pub walls: Vec<WallSpec>,
    /// The objects.
    #[serde(default, rename = "object")]
    pub objects: Vec<ObjectSpec>,
}

/// How far a varied object may stray from its written values: each is the half-width of a
/// uniform distribution centred on the written value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Variation {
    /// Position offset along x and along y, metres.
    pub position: f64,
    /// Yaw offset, degrees.
    pub yaw: f64,
    /// Relative change of each dimension (0.05 = ±5 %), below 0.5.
    pub scale: f64,
    /// Joint angle offset of humans and tilt and base angle of swivel chairs, degrees.
    pub pose: f64,
}

impl Default for Variation {
    fn default() -> Self {
        Self {
            position: 0.1,
            yaw: 15.0,
            scale: 0.05,
            pose: 8.0,
        }
    }
}

/// A vertical rectangle standing on the floor between two floor points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallSpec {
    /// Instance name; `wall-N` when absent.
    #[serde(default)]
    pub name: Option<String>,
    /// One end on the floor, `[x, y]` in metres.
    pub from: [f64; 2],
    /// The other end.
    pub to: [f64; 2],
    /// Height above the floor, metres.
    pub height: f64,
}

/// One object: where it stands, and exactly one shape table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// Instance name; `CLASS-N` when absent.
    #[serde(default)]
    pub name: Option<String>,
    /// Class label; the shape's name (`box`, `sphere`, `human`, ...) when absent.
    #[serde(default)]
    pub class: Option<String>,
    /// Position of the object's base on the floor, `[x, y]` in metres.
    pub at: [f64; 2],
    /// Height of the object's lowest point above the floor, metres.
    #[serde(default)]
    pub z: f64,
    /// Heading in degrees, counter-clockwise seen from above; 0 faces +x.
    #[serde(default)]
    pub yaw: f64,
    /// Whether each instantiation jitters this object.
    #[serde(default)]
    pub vary: bool,
    /// This object's own jitter, replacing the world's `[variation]`.
    #[serde(default)]
    pub jitter: Option<Variation>,
    /// An oriented box.
    #[serde(default, rename = "box")]
    pub cuboid: Option<BoxSpec>,
    /// A ball, e.g. a balloon.
    #[serde(default)]
    pub sphere: Option<SphereSpec>,
    /// An upright cylinder.
    #[serde(default)]
    pub cylinder: Option<CylinderSpec>,
    /// A person.
    #[serde(default)]
    pub human: Option<HumanSpec>,
    /// A four-legged chair.
    #[serde(default)]
    pub chair: Option<ChairSpec>,
    /// An office chair on a five-armed base.
    #[serde(default)]
    pub swivel_chair: Option<SwivelChairSpec>,
}

/// An oriented box.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    /// Length (along the heading), width and height, metres.
    pub size: [f64; 3],
}

/// A ball.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SphereSpec {
    /// Radius, metres.
    pub radius: f64,
    /// A 4 mm string from the ball's bottom down to the floor (needs `z > 0`).
    #[serde(default)]
    pub tether: bool,
}

/// An upright cylinder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CylinderSpec {
    /// Radius, metres.
    pub radius: f64,
    /// Height, metres.
    pub height: f64,
}

/// A build, or `random` for one drawn per instantiation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BuildChoice {
    /// See [`Build::Slim`].
    Slim,
    /// See [`Build::Average`].
    Average,
    /// See [`Build::Broad`].
    Broad,
    /// See [`Build::Child`].
    Child,
    /// Drawn uniformly from the four.
    Random,
}

impl BuildChoice {
    pub(crate) fn fixed(self) -> Option<Build> {
        match self {
            BuildChoice::Slim => Some(Build::Slim),
            BuildChoice::Average => Some(Build::Average),
            BuildChoice::Broad => Some(Build::Broad),
            BuildChoice::Child => Some(Build::Child),
            BuildChoice::Random => None,
        }
    }
}

/// A stance, or `random` for one drawn per instantiation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StanceChoice {
    /// See [`Stance::Standing`].
    Standing,
    /// See [`Stance::AtEase`].
    AtEase,
    /// See [`Stance::HandsInFront`].
    HandsInFront,
    /// See [`Stance::SmallStep`].
    SmallStep,
    /// See [`Stance::ArmsRaised`].
    ArmsRaised,
    /// See [`Stance::ArmOut`].
    ArmOut,
    /// See [`Stance::Walking`].
    Walking,
    /// See [`Stance::Reaching`].
    Reaching,
    /// Drawn uniformly from all eight ([`Stance::ALL`]).
    Random,
}

impl StanceChoice {
    pub(crate) fn fixed(self) -> Option<Stance> {
        match self {
            StanceChoice::Standing => Some(Stance::Standing),
            StanceChoice::AtEase => Some(Stance::AtEase),
            StanceChoice::HandsInFront => Some(Stance::HandsInFront),
            StanceChoice::SmallStep => Some(Stance::SmallStep),
            StanceChoice::ArmsRaised => Some(Stance::ArmsRaised),
            StanceChoice::ArmOut => Some(Stance::ArmOut),
            StanceChoice::Walking => Some(Stance::Walking),
            StanceChoice::Reaching => Some(Stance::Reaching),
            StanceChoice::Random => None,
        }
    }
}

/// A person.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HumanSpec {
    /// Body build.
    pub build: BuildChoice,
    /// Posture.
    #[serde(default = "standing")]
    pub stance: StanceChoice,
    /// Standing height in metres, replacing the build's.
    #[serde(default)]
    pub height: Option<f64>,
}

fn standing() -> StanceChoice {
    StanceChoice::Standing
}

/// A four-legged chair; all lengths in metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChairSpec {
    /// Height of the seat's top surface.
    pub seat_height: f64,
    /// Seat extent across the chair.
    pub seat_width: f64,
    /// Seat extent front to back.
    pub seat_depth: f64,
    /// Backrest top above the seat.
    pub back_height: f64,
}

impl Default for ChairSpec {
    fn default() -> Self {
        Self {
            seat_height: 0.45,
            seat_width: 0.42,
            seat_depth: 0.42,
            back_height: 0.45,
        }
    }
}

/// An office chair; all lengths in metres, angles in degrees.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SwivelChairSpec {
    /// Height of the seat's top surface.
    pub seat_height: f64,
    /// Seat extent across the chair.
    pub seat_width: f64,
    /// Seat extent front to back.
    pub seat_depth: f64,
    /// Backrest top above the seat.
    pub back_height: f64,
    /// Distance from the column to each caster.
    pub base_radius: f64,
    /// Angle of the first base arm from the chair's heading (the base turns freely).
    pub base_yaw: f64,
    /// Backward lean of the backrest.
    pub back_tilt: f64,
}

impl Default for SwivelChairSpec {
    fn default() -> Self {
        Self {
            seat_height: 0.47,
            seat_width: 0.48,
            seat_depth: 0.46,
            back_height: 0.55,
            base_radius: 0.32,
            base_yaw: 0.0,
            back_tilt: 10.0,
        }
    }
}

/// The one shape table an object carries.
#[derive(Debug, Clone, Copy)]
pub(crate) enum ShapeRef<'a> {
    Cuboid(&'a BoxSpec),
    Sphere(&'a SphereSpec),
    Cylinder(&'a CylinderSpec),
    Human(&'a HumanSpec),
    Chair(&'a ChairSpec),
    SwivelChair(&'a SwivelChairSpec),
}

impl ShapeRef<'_> {
    /// The default class label.
    pub(crate) fn kind(&self) -> &'static str {
        match self {
            ShapeRef::Cuboid(_) => "box",
            ShapeRef::Sphere(_) => "sphere",
            ShapeRef::Cylinder(_) => "cylinder",
            ShapeRef::Human(_) => "human",
            ShapeRef::Chair(_) => "chair",
            ShapeRef::SwivelChair(_) => "swivel_chair",
        }
    }
}

impl ObjectSpec {
    /// Every shape table present.
    fn shapes(&self) -> Vec<ShapeRef<'_>> {
        let mut v = Vec::new();
        v.extend(self.cuboid.as_ref().map(ShapeRef::Cuboid));
        v.extend(self.sphere.as_ref().map(ShapeRef::Sphere));
        v.extend(self.cylinder.as_ref().map(ShapeRef::Cylinder));
        v.extend(self.human.as_ref().map(ShapeRef::Human));
        v.extend(self.chair.as_ref().map(ShapeRef::Chair));
        v.extend(self.swivel_chair.as_ref().map(ShapeRef::SwivelChair));
        v
    }

    /// The class label: the given one, or the shape's name.
    pub fn class(&self) -> &str {
        match (&self.class, self.shape()) {
            (Some(c), _) => c,
            (None, Some(s)) => s.kind(),
            (None, None) => "object",
        }
    }

    /// The shape table; only valid after [`WorldSpec::validate`].
    pub(crate) fn shape(&self) -> Option<ShapeRef<'_>> {
        self.shapes().first().copied()
    }
}

/// Builds errors that name the text's origin and the offending field.
struct Checker<'a> {
    origin: &'a str,
}

impl Checker<'_> {
    fn fail(&self, field: &str, reason: impl Into<String>) -> WorldError {
        WorldError::Invalid {
            origin: self.origin.to_owned(),
            field: field.to_owned(),
            reason: reason.into(),
        }
    }

    fn finite(&self, field: &str, v: f64) -> Result<f64, WorldError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.fail(field, format!("must be a finite number, got {v}")))
        }
    }

    fn positive(&self, field: &str, v: f64) -> Result<(), WorldError> {
        if self.finite(field, v)? > 0.0 {
            Ok(())
        } else {
            Err(self.fail(field, format!("must be greater than 0, got {v}")))
        }
    }

    fn within(&self, field: &str, v: f64, lo: f64, hi: f64) -> Result<(), WorldError> {
        if (lo..=hi).contains(&self.finite(field, v)?) {
            Ok(())
        } else {
            Err(self.fail(field, format!("must lie in {lo}..={hi}, got {v}")))
        }
    }

    fn variation(&self, field: &str, v: &Variation) -> Result<(), WorldError> {
        self.within(&format!("{field}.position"), v.position, 0.0, 10.0)?;
        self.within(&format!("{field}.yaw"), v.yaw, 0.0, 180.0)?;
        // Below one half, no dimension can shrink to nothing or flip.
        self.within(&format!("{field}.scale"), v.scale, 0.0, 0.49)?;
        self.within(&format!("{field}.pose"), v.pose, 0.0, 45.0)
    }
}

impl WorldSpec {
    /// Checks every value the parser cannot: ranges, finiteness, exactly one shape per object,
    /// unique names. `origin` names the file in errors.
    pub fn validate(&self, origin: &str) -> Result<(), WorldError> {
        let c = Checker { origin };
        c.variation("variation", &self.variation)?;
        let mut names = HashSet::new();
        if self.floor {
            names.insert("floor".to_owned());
        }
        for (i, w) in self.walls.iter().enumerate() {
            let f = format!("wall[{i}]");
            for (k, v) in w.from.iter().chain(&w.to).enumerate() {
                c.finite(&format!("{f}.{}", if k < 2 { "from" } else { "to" }), *v)?;
            }
            c.positive(&format!("{f}.height"), w.height)?;
            if w.from == w.to {
                return Err(c.fail(&f, "`from` and `to` are the same point"));
            }
            let name = wall_name(w, i);
            if !names.insert(name.clone()) {
                return Err(c.fail(&f, format!("name {name:?} is used twice")));
            }
        }
        let object_names = self.object_names();
        for (i, o) in self.objects.iter().enumerate() {
            let shapes = o.shapes();
            let label = o
                .name
                .as_deref()
                .map_or(String::new(), |n| format!(" {n:?}"));
            let f = format!("object[{i}]{label}");
            let [shape] = shapes.as_slice() else {
                return Err(c.fail(
                    &f,
                    format!(
                        "needs exactly one shape table (box, sphere, cylinder, human, chair, \
                         swivel_chair), found {}",
                        shapes.len()
                    ),
                ));
            };
            c.finite(&format!("{f}.at"), o.at[0])?;
            c.finite(&format!("{f}.at"), o.at[1])?;
            c.within(&format!("{f}.z"), o.z, 0.0, 100.0)?;
            c.finite(&format!("{f}.yaw"), o.yaw)?;
            if let Some(j) = &o.jitter {
                c.variation(&format!("{f}.jitter"), j)?;
            }
            if o.class().trim().is_empty() {
                return Err(c.fail(&format!("{f}.class"), "must not be empty"));
            }
            let name = &object_names[i];
            if !names.insert(name.clone()) {
                return Err(c.fail(&f, format!("name {name:?} is used twice")));
            }
            match shape {
                ShapeRef::Cuboid(b) => {
                    for v in b.size {
                        c.positive(&format!("{f}.box.size"), v)?;
                    }
                }
                ShapeRef::Sphere(s) => {
                    c.positive(&format!("{f}.sphere.radius"), s.radius)?;
                    if s.tether && o.z <= 0.0 {
                        return Err(c.fail(
                            &format!("{f}.sphere.tether"),
                            "a tethered ball must float: give the object a z above 0",
                        ));
                    }
                }
                ShapeRef::Cylinder(s) => {
                    c.positive(&format!("{f}.cylinder.radius"), s.radius)?;
                    c.positive(&format!("{f}.cylinder.height"), s.height)?;
                }
                ShapeRef::Human(h) => {
                    if let Some(height) = h.height {
                        c.within(&format!("{f}.human.height"), height, 0.8, 2.3)?;
                    }
                }
                ShapeRef::Chair(s) => {
                    let g = format!("{f}.chair");
                    c.within(&format!("{g}.seat_height"), s.seat_height, 0.2, 1.2)?;
                    c.within(&format!("{g}.seat_width"), s.seat_width, 0.2, 1.2)?;
                    c.within(&format!("{g}.seat_depth"), s.seat_depth, 0.2, 1.2)?;
                    c.within(&format!("{g}.back_height"), s.back_height, 0.1, 1.2)?;
                }
                ShapeRef::SwivelChair(s) => {
                    let g = format!("{f}.swivel_chair");
                    c.within(&format!("{g}.seat_height"), s.seat_height, 0.3, 1.2)?;
                    c.within(&format!("{g}.seat_width"), s.seat_width, 0.2, 1.2)?;
                    c.within(&format!("{g}.seat_depth"), s.seat_depth, 0.2, 1.2)?;
                    c.within(&format!("{g}.back_height"), s.back_height, 0.2, 1.2)?;
                    c.within(&format!("{g}.base_radius"), s.base_radius, 0.15, 0.6)?;
                    c.finite(&format!("{g}.base_yaw"), s.base_yaw)?;
                    c.within(&format!("{g}.back_tilt"), s.back_tilt, -10.0, 40.0)?;
                }
            }
        }
        Ok(())
    }
}

impl WorldSpec {
    /// Every object's instance name: the given one, or `CLASS-N` numbering each class from 1.
    pub fn object_names(&self) -> Vec<String> {
        let mut per_class = std::collections::HashMap::new();
        self.objects
            .iter()
            .map(|o| {
                let n = per_class.entry(o.class()).or_insert(0usize);
                *n += 1;
                o.name
                    .clone()
                    .unwrap_or_else(|| format!("{}-{n}", o.class()))
            })
            .collect()
    }
}

/// The name of wall `i`.
pub(crate) fn wall_name(w: &WallSpec, i: usize) -> String {
    w.name.clone().unwrap_or_else(|| format!("wall-{}", i + 1))
}

/// Parses and validates a world from TOML text; `origin` names it in errors.
pub(crate) fn parse(text: &str, origin: &str) -> Result<WorldSpec, WorldError> {
    let spec: WorldSpec = toml::from_str(text).map_err(|e| WorldError::Parse {
        origin: origin.to_owned(),
        source: Box::new(e),
    })?;
    spec.validate(origin)?;
    Ok(spec)
}

/// Reads, parses and validates a world file.
pub(crate) fn load(path: &Path) -> Result<WorldSpec, WorldError> {
    let text = std::fs::read_to_string(path).map_err(|source| WorldError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse(&text, &path.display().to_string())
}
