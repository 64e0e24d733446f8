//! The simulated world: scenes of floor, walls and objects described in TOML, instantiated with
//! a seed, and exact ray casting against them.
//!
//! # Frames and units
//! Metres and degrees. The robot frame: x forward, y left, z up, origin on the floor below the
//! hinge axis. Every object has a body frame — origin on the floor under its centre, x along
//! its heading, z up — and its pose places that frame: `at = [x, y]`, `z` (the height of its
//! lowest point, 0 = standing on the floor) and `yaw` (counter-clockwise seen from above,
//! 0 = heading along +x). Chairs and humans face their heading; a box's `size` is
//! `[length along the heading, width, height]`.
//!
//! # The world file
//! ```toml
//! name = "two boxes and a balloon"   # optional
//! seed = 1          # default seed for World::scene(); World::instantiate(seed) takes any
//! floor = true      # the plane z = 0 (default true), class "floor"
//!
//! [variation]       # jitter for objects with `vary = true`: half-widths of uniform draws
//! position = 0.1    # m, added to x and to y
//! yaw = 15.0        # degrees
//! scale = 0.05      # relative, on each dimension (below 0.49)
//! pose = 8.0        # degrees, on human joint angles and swivel-chair tilt; also spins the
//!                   # swivel chair's base to a random angle
//!
//! [[wall]]          # class "wall": a vertical rectangle standing on the floor
//! name = "back"     # optional, default "wall-N"
//! from = [5.0, -3.0]
//! to = [5.0, 3.0]
//! height = 2.5
//!
//! [[object]]
//! name = "box-a"    # optional, default "CLASS-N", unique in the world
//! class = "box"     # optional, default the shape's name
//! at = [2.5, 0.4]
//! yaw = 30.0        # optional, default 0
//! z = 0.0           # optional, default 0
//! vary = true       # optional, default false
//! jitter = { position = 0.3, yaw = 90.0, scale = 0.0, pose = 0.0 }  # optional, replaces [variation]
//! box = { size = [0.3, 0.6, 0.6] }
//! ```
//! Each object has exactly one shape table:
//! - `box = { size = [l, w, h] }`
//! - `sphere = { radius = r, tether = false }`; `tether = true` adds a 4 mm string from the ball
//!   down to the floor and needs `z > 0`
//! - `cylinder = { radius = r, height = h }`, upright
//! - `human = { build = "slim" | "average" | "broad" | "child" | "random", stance = "standing" |
//!   "at_ease" | "hands_in_front" | "small_step" | "arms_raised" | "arm_out" | "walking" |
//!   "reaching" | "random", height = 1.7 }` (`stance` and `height` optional; the first four are
//!   everyday standing postures, [`Stance::EVERYDAY`]): head, neck, torso and pelvis as ellipsoids and capsules, arms and legs
//!   as two capsules each, feet as boxes — 14 primitives
//! - `chair = { seat_height = 0.45, seat_width = 0.42, seat_depth = 0.42, back_height = 0.45 }`
//!   (all optional): seat, four legs, two back posts, backrest
//! - `swivel_chair = { seat_height = 0.47, seat_width = 0.48, seat_depth = 0.46, back_height =
//!   0.55, base_radius = 0.32, base_yaw = 0.0, back_tilt = 10.0 }` (all optional): five-armed base
//!   with casters, hub, column, seat, back bar, tilted backrest
//!
//! Unknown keys, a missing or second shape table, a non-finite or out-of-range value and a
//! duplicate name are errors naming the file and the field.
//!
//! # Instantiation
//! [`World::instantiate`] turns the file into a [`Scene`] for a seed: every `vary` object draws
//! its jitter (and a `random` build or stance) from its own xoshiro256++ stream, derived from
//! the seed and its index in the file, so one file stands for many scenes and each seed always
//! gives the same one. Objects without `vary` are exactly as written for every seed.
//!
//! # Ray casting
//! [`Scene::cast`] finds the nearest surface over the floor, the walls and every primitive of
//! every object, exactly in f64, through a bounding volume hierarchy;
//! [`Scene::cast_brute_force`] is the same without it. [`Scene::truth`] is the serialisable
//! ground truth.

mod build;
mod bvh;
mod scene;
mod shape;
mod spec;

use std::path::Path;

pub use build::{Arm, Build, Chair, Human, Joints, Leg, ShapeParams, Stance, SwivelChair};
pub use nalgebra::{Point3, Vector3};
pub use scene::{Hit, ObjectId, Pose, Primitive, Scene, SceneObject, Truth};
pub use shape::{Aabb, Ray, Shape, rotation};
pub use spec::{
    BoxSpec, BuildChoice, ChairSpec, CylinderSpec, HumanSpec, ObjectSpec, SphereSpec, StanceChoice,
    SwivelChairSpec, Variation, WallSpec, WorldError, WorldSpec,
};

/// A validated world file: one scene description, many possible scenes.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    spec: WorldSpec,
}

impl World {
    /// Reads and validates a world file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, WorldError> {
        spec::load(path.as_ref()).map(|spec| World { spec })
    }

    /// Parses and validates world TOML; `origin` names the text in errors (e.g. a file name).
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, WorldError> {
        spec::parse(text, origin).map(|spec| World { spec })
    }

    /// Validates a description built in code.
    pub fn from_spec(spec: WorldSpec) -> Result<Self, WorldError> {
        spec.validate("world")?;
        Ok(World { spec })
    }

    /// The description.
    pub fn spec(&self) -> &WorldSpec {
        &self.spec
    }

    /// The scene for `seed`.
    pub fn instantiate(&self, seed: u64) -> Scene {
        scene::instantiate(&self.spec, seed)
    }

    /// The scene for the file's own seed.
    pub fn scene(&self) -> Scene {
        self.instantiate(self.spec.seed)
    }
}
