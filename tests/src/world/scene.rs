//! A world instantiated with a seed: objects with resolved poses and parameters, their
//! primitives, and the ray caster over them.

use nalgebra::{Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use super::build::{Build, Chair, Human, ShapeParams, Stance, SwivelChair};
use super::bvh::Bvh;
use super::shape::{Aabb, Ray, Shape, rotation};
use super::spec::{ObjectSpec, ShapeRef, Variation, WorldSpec, wall_name};

/// Index of an object in [`Scene::objects`]: the floor (if any) first, then the walls, then the
/// file's objects in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct ObjectId(pub u32);

/// Where an object stands: its base point on the floor plan, the height of its lowest point and
/// its heading (degrees, counter-clockwise from +x seen from above).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Metres forward of the robot.
    pub x: f64,
    /// Metres to the robot's left.
    pub y: f64,
    /// Height of the lowest point, metres.
    pub z: f64,
    /// Heading, degrees.
    pub yaw: f64,
}

/// One object of a scene, as ground truth: what it is and where, after jitter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneObject {
    /// Its index in the scene.
    pub id: ObjectId,
    /// Instance name, unique in the scene.
    pub name: String,
    /// Class label (`floor`, `wall`, `box`, `human`, ... or the file's own).
    pub class: String,
    /// Resolved pose.
    pub pose: Pose,
    /// Resolved shape and dimensions.
    pub params: ShapeParams,
    /// World-frame bounds `[min, max]`; absent for the unbounded floor.
    pub bounds: Option<[[f64; 3]; 2]>,
}

/// The ground truth of a scene, to store beside a simulated capture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// The world's name, if it has one.
    pub world: Option<String>,
    /// The seed it was instantiated with.
    pub seed: u64,
    /// Every object, floor and walls included, in id order.
    pub objects: Vec<SceneObject>,
}

/// A primitive and the object it belongs to.
#[derive(Debug, Clone, PartialEq)]
pub struct Primitive {
    /// The geometry, in world coordinates.
    pub shape: Shape,
    /// Its object.
    pub object: ObjectId,
}

/// The nearest surface along a ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit<'s> {
    /// Distance from the ray's origin, metres.
    pub distance: f64,
    /// The point hit.
    pub point: Point3<f64>,
    /// Unit surface normal there (outward for solids, facing the ray for the floor and walls).
    pub normal: Vector3<f64>,
    /// The object hit.
    pub object: ObjectId,
    /// Its class label.
    pub class: &'s str,
    /// Index of the primitive hit in [`Scene::primitives`].
    pub primitive: usize,
}

/// An instantiated world, ready for ray casting.
#[derive(Debug, Clone)]
pub struct Scene {
    truth: Truth,
    prims: Vec<Primitive>,
    /// Primitives with no bounds (planes), tested against every ray.
    unbounded: Vec<u32>,
    bvh: Bvh,
}

impl Scene {
    /// Every object, floor and walls included; `objects()[id.0]` has id `id`.
    pub fn objects(&self) -> &[SceneObject] {
        &self.truth.objects
    }

    /// Every primitive, in world coordinates, with its object.
    pub fn primitives(&self) -> &[Primitive] {
        &self.prims
    }

    /// The object with this id, if there is one.
    pub fn object(&self, id: ObjectId) -> Option<&SceneObject> {
        self.truth.objects.get(id.0 as usize)
    }

    /// The ground truth: seed and objects.
    pub fn truth(&self) -> &Truth {
        &self.truth
    }

    /// The seed this scene was instantiated with.
    pub fn seed(&self) -> u64 {
        self.truth.seed
    }

    /// Pairs of objects, floor and walls aside, whose bounding boxes come closer than `gap`
    /// metres: jitter can push varied objects into each other, which would merge their
    /// segments, so a corpus can reject such seeds. Bounding boxes overstate turned objects, so
    /// this errs towards reporting.
    pub fn crowded_pairs(&self, gap: f64) -> Vec<(ObjectId, ObjectId)> {
        let placed: Vec<(ObjectId, [[f64; 3]; 2])> = self
            .truth
            .objects
            .iter()
            .filter(|o| !matches!(o.params, ShapeParams::Floor | ShapeParams::Wall { .. }))
            .filter_map(|o| o.bounds.map(|b| (o.id, b)))
            .collect();
        let mut pairs = Vec::new();
        for (i, (a, [al, ah])) in placed.iter().enumerate() {
            for (b, [bl, bh]) in &placed[i + 1..] {
                let apart = (0..3).any(|k| ah[k] + gap <= bl[k] || bh[k] + gap <= al[k]);
                if !apart {
                    pairs.push((*a, *b));
                }
            }
        }
        pairs
    }

    /// The nearest hit along the ray at a distance above 0.
    pub fn cast(&self, ray: &Ray) -> Option<Hit<'_>> {
        self.cast_within(ray, 0.0, f64::INFINITY)
    }

    /// The nearest hit at a distance in `(t_min, t_max]`, e.g. `t_max` the scanner's range.
    pub fn cast_within(&self, ray: &Ray, t_min: f64, t_max: f64) -> Option<Hit<'_>> {
        let mut best: Option<(f64, Vector3<f64>, u32)> = None;
        let mut limit = t_max;
        // Surfaces of one object may coincide (parts of a union that touch or overlap), so two
        // primitives can be hit at exactly the same distance. The tie goes to the higher index,
        // as in the brute-force order, so that the answer does not depend on the tree's order.
        let mut test = |i: u32, limit: f64| -> f64 {
            match self.prims[i as usize].shape.intersect(ray, t_min, limit) {
                Some((t, n)) => {
                    if !matches!(best, Some((bt, _, bi)) if bt == t && bi > i) {
                        best = Some((t, n, i));
                    }
                    t
                }
                None => limit,
            }
        };
        for &i in &self.unbounded {
            limit = test(i, limit);
        }
        self.bvh.traverse(ray, t_min, limit, test);
        best.map(|(t, n, i)| self.hit(ray, t, n, i as usize))
    }

    /// The nearest hit found by testing every primitive, without the hierarchy: the reference
    /// that [`Scene::cast_within`] must agree with.
    pub fn cast_brute_force(&self, ray: &Ray, t_min: f64, t_max: f64) -> Option<Hit<'_>> {
        let mut best: Option<(f64, Vector3<f64>, usize)> = None;
        let mut limit = t_max;
        for (i, p) in self.prims.iter().enumerate() {
            if let Some((t, n)) = p.shape.intersect(ray, t_min, limit) {
                limit = t;
                best = Some((t, n, i));
            }
        }
        best.map(|(t, n, i)| self.hit(ray, t, n, i))
    }

    /// Casts `count` parallel-origin sub-rays fanned evenly across `±half_angle` (radians) about
    /// `ray`, turning about `axis` (e.g. the scan plane's normal), and returns each one's hit in
    /// fan order: the raw material for a beam with a footprint (mixed pixels at depth edges).
    /// `count` 1 casts `ray` itself.
    pub fn cast_fan(
        &self,
        ray: &Ray,
        axis: &Vector3<f64>,
        half_angle: f64,
        count: usize,
        t_max: f64,
    ) -> Vec<Option<Hit<'_>>> {
        let axis = nalgebra::Unit::new_normalize(*axis);
        (0..count)
            .map(|k| {
                let a = if count == 1 {
                    0.0
                } else {
                    -half_angle + 2.0 * half_angle * k as f64 / (count - 1) as f64
                };
                let dir = nalgebra::Rotation3::from_axis_angle(&axis, a) * ray.dir();
                self.cast_within(&Ray::new(ray.origin(), dir), 0.0, t_max)
            })
            .collect()
    }

    fn hit(&self, ray: &Ray, t: f64, normal: Vector3<f64>, i: usize) -> Hit<'_> {
        let object = self.prims[i].object;
        Hit {
            distance: t,
            point: ray.at(t),
            normal,
            object,
            class: &self.truth.objects[object.0 as usize].class,
            primitive: i,
        }
    }

    /// Builds the scene from resolved objects, each with its body-frame primitives.
    fn assemble(world: Option<String>, seed: u64, objects: Vec<(SceneObject, Vec<Shape>)>) -> Self {
        let mut prims = Vec::new();
        let mut truth = Vec::with_capacity(objects.len());
        for (mut obj, body) in objects {
            let rot = rotation(obj.pose.yaw.to_radians(), 0.0, 0.0);
            let shift = Vector3::new(obj.pose.x, obj.pose.y, obj.pose.z);
            let mut bounds: Option<Aabb> = None;
            let mut unbounded = false;
            for s in body {
                let s = s.transformed(&rot, &shift);
                match (s.aabb(), bounds) {
                    (Some(b), Some(acc)) => bounds = Some(acc.union(&b)),
                    (Some(b), None) => bounds = Some(b),
                    (None, _) => unbounded = true,
                }
                prims.push(Primitive {
                    shape: s,
                    object: obj.id,
                });
            }
            obj.bounds = bounds
                .filter(|_| !unbounded)
                .map(|b| [b.min.coords.into(), b.max.coords.into()]);
            truth.push(obj);
        }
        let mut unbounded = Vec::new();
        let mut boxes = Vec::new();
        for (i, p) in prims.iter().enumerate() {
            match p.shape.aabb() {
                Some(b) => boxes.push((i as u32, b)),
                None => unbounded.push(i as u32),
            }
        }
        Scene {
            truth: Truth {
                world,
                seed,
                objects: truth,
            },
            bvh: Bvh::build(&boxes),
            prims,
            unbounded,
        }
    }
}

/// A uniform draw in `±half`, or exactly 0 when `half` is 0 (so unvaried values stay exact).
fn jitter(rng: &mut Xoshiro256PlusPlus, half: f64) -> f64 {
    if half > 0.0 {
        rng.random_range(-half..=half)
    } else {
        0.0
    }
}

/// One generator per object, from the seed and the object's index, so that editing one object
/// of a file leaves the draws of the others unchanged.
fn object_rng(seed: u64, index: usize) -> Xoshiro256PlusPlus {
    // SplitMix64's finaliser spreads (seed, index) over the whole state space.
    let mut z = seed
        ^ (index as u64)
            .wrapping_add(1)
            .wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    Xoshiro256PlusPlus::seed_from_u64(z ^ (z >> 31))
}

/// Resolves one object of the file, jittered by `v` (none when `None`).
fn resolve(
    o: &ObjectSpec,
    shape: ShapeRef<'_>,
    v: Option<&Variation>,
    rng: &mut Xoshiro256PlusPlus,
) -> (Pose, ShapeParams) {
    let none = Variation {
        position: 0.0,
        yaw: 0.0,
        scale: 0.0,
        pose: 0.0,
    };
    let v = v.unwrap_or(&none);
    let pose = Pose {
        x: o.at[0] + jitter(rng, v.position),
        y: o.at[1] + jitter(rng, v.position),
        z: o.z,
        yaw: o.yaw + jitter(rng, v.yaw),
    };
    let mut scaled = |x: f64| x * (1.0 + jitter(rng, v.scale));
    let params = match shape {
        ShapeRef::Cuboid(b) => ShapeParams::Box {
            size: b.size.map(&mut scaled),
        },
        ShapeRef::Sphere(s) => ShapeParams::Sphere {
            radius: scaled(s.radius),
            tether: s.tether,
        },
        ShapeRef::Cylinder(c) => ShapeParams::Cylinder {
            radius: scaled(c.radius),
            height: scaled(c.height),
        },
        ShapeRef::Chair(c) => ShapeParams::Chair(Chair {
            seat_height: scaled(c.seat_height),
            seat_width: scaled(c.seat_width),
            seat_depth: scaled(c.seat_depth),
            back_height: scaled(c.back_height),
        }),
        ShapeRef::SwivelChair(c) => {
            let mut chair = SwivelChair {
                seat_height: scaled(c.seat_height),
                seat_width: scaled(c.seat_width),
                seat_depth: scaled(c.seat_depth),
                back_height: scaled(c.back_height),
                base_radius: scaled(c.base_radius),
                base_yaw: c.base_yaw,
                back_tilt: c.back_tilt,
            };
            if v.pose > 0.0 {
                // The base turns freely under the seat: any angle is as likely as another.
                chair.base_yaw = rng.random_range(0.0..72.0);
                chair.back_tilt += jitter(rng, v.pose);
            }
            ShapeParams::SwivelChair(chair)
        }
        ShapeRef::Human(h) => {
            let build = h
                .build
                .fixed()
                .unwrap_or_else(|| Build::ALL[rng.random_range(0..Build::ALL.len())]);
            let stance = h
                .stance
                .fixed()
                .unwrap_or_else(|| Stance::ALL[rng.random_range(0..Stance::ALL.len())]);
            let (height, girth) = build.dimensions();
            let height = h.height.unwrap_or(height);
            let mut human = Human {
                build,
                stance,
                height: height * (1.0 + jitter(rng, v.scale)),
                girth: girth * (1.0 + jitter(rng, v.scale)),
                joints: stance.joints(),
            };
            for a in human.joints.angles_mut() {
                *a += jitter(rng, v.pose);
            }
            ShapeParams::Human(human)
        }
    };
    (pose, params)
}

/// Turns a validated file into a scene for `seed`.
pub(crate) fn instantiate(spec: &WorldSpec, seed: u64) -> Scene {
    let mut objects: Vec<(SceneObject, Vec<Shape>)> = Vec::new();
    let mut add = |name: String, class: &str, pose: Pose, params: ShapeParams| {
        let body = params.primitives(pose.z);
        let id = ObjectId(objects.len() as u32);
        objects.push((
            SceneObject {
                id,
                name,
                class: class.to_owned(),
                pose,
                params,
                bounds: None,
            },
            body,
        ));
    };
    let origin = Pose {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        yaw: 0.0,
    };
    if spec.floor {
        add("floor".to_owned(), "floor", origin, ShapeParams::Floor);
    }
    for (i, w) in spec.walls.iter().enumerate() {
        let (dx, dy) = (w.to[0] - w.from[0], w.to[1] - w.from[1]);
        let pose = Pose {
            x: (w.from[0] + w.to[0]) / 2.0,
            y: (w.from[1] + w.to[1]) / 2.0,
            z: 0.0,
            yaw: dy.atan2(dx).to_degrees(),
        };
        let params = ShapeParams::Wall {
            length: dx.hypot(dy),
            height: w.height,
        };
        add(wall_name(w, i), "wall", pose, params);
    }
    let names = spec.object_names();
    for (i, (o, name)) in spec.objects.iter().zip(names).enumerate() {
        // Validation guarantees exactly one shape; an object without one is skipped rather
        // than trusted.
        let Some(shape) = o.shape() else { continue };
        let variation = o.vary.then(|| o.jitter.as_ref().unwrap_or(&spec.variation));
        let mut rng = object_rng(seed, i);
        let (pose, params) = resolve(o, shape, variation, &mut rng);
        add(name, o.class(), pose, params);
    }
    Scene::assemble(spec.name.clone(), seed, objects)
}
