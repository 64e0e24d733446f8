//! The world model: loading, instantiation and ray casting against hand-computed answers,
//! property tests and a brute-force reference.

use std::path::PathBuf;

use proptest::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use tiltscan_sim::world::{Point3, Ray, Scene, Shape, ShapeParams, Vector3, World, WorldError};

fn worlds_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/worlds")
}

fn fixture(name: &str) -> World {
    World::load(worlds_dir().join(name)).unwrap()
}

fn scene(toml: &str) -> Scene {
    World::from_toml(toml, "test").unwrap().scene()
}

fn ray(o: [f64; 3], d: [f64; 3]) -> Ray {
    Ray::new(Point3::from(o), Vector3::from(d))
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1.0)
}

fn vclose(a: Vector3<f64>, b: Vector3<f64>) -> bool {
    (a - b).norm() <= 1e-12
}

const ONE_BOX: &str = r#"
floor = false
[[object]]
name = "b"
at = [3.0, 0.0]
box = { size = [0.4, 0.6, 0.6] }
"#;

fn box_at_yaw(yaw: f64) -> Scene {
    scene(&format!(
        "floor = false\n[[object]]\nat = [3.0, 0.0]\nyaw = {yaw}\nbox = {{ size = [0.4, 0.6, 0.6] }}\n"
    ))
}

#[test]
fn box_face_head_on() {
    let s = scene(ONE_BOX);
    let h = s.cast(&ray([0.0, 0.0, 0.3], [1.0, 0.0, 0.0])).unwrap();
    assert!(close(h.distance, 2.8), "{}", h.distance);
    assert!(vclose(h.normal, -Vector3::x()));
    assert_eq!(h.class, "box");
    assert_eq!(s.object(h.object).unwrap().name, "b");
    assert!(vclose(h.point.coords, Vector3::new(2.8, 0.0, 0.3)));
}

#[test]
fn box_face_at_an_angle() {
    // Turned 30°, the ray along +x meets the box's back-facing −x face at 3 − 0.2 / cos 30°.
    let a = 30f64.to_radians();
    let s = box_at_yaw(30.0);
    let h = s.cast(&ray([0.0, 0.0, 0.3], [1.0, 0.0, 0.0])).unwrap();
    assert!(close(h.distance, 3.0 - 0.2 / a.cos()), "{}", h.distance);
    assert!(vclose(h.normal, Vector3::new(-a.cos(), -a.sin(), 0.0)));
    // Turned 60°, the long +y face is the one seen, at 3 − 0.3 / sin 60°.
    let a = 60f64.to_radians();
    let s = box_at_yaw(60.0);
    let h = s.cast(&ray([0.0, 0.0, 0.3], [1.0, 0.0, 0.0])).unwrap();
    assert!(close(h.distance, 3.0 - 0.3 / a.sin()), "{}", h.distance);
    assert!(vclose(h.normal, Vector3::new(-a.sin(), a.cos(), 0.0)));
}

#[test]
fn sphere_off_centre() {
    let s =
        scene("floor = false\n[[object]]\nat = [2.0, 0.05]\nz = 1.0\nsphere = { radius = 0.15 }\n");
    // Centre at (2, 0.05, 1.15); the ray runs 0.05 to its side at the centre's height.
    let h = s.cast(&ray([0.0, 0.0, 1.15], [1.0, 0.0, 0.0])).unwrap();
    let chord = (0.15f64 * 0.15 - 0.05 * 0.05).sqrt();
    assert!(close(h.distance, 2.0 - chord));
    assert!(vclose(h.normal, Vector3::new(-chord, -0.05, 0.0) / 0.15));
    assert_eq!(h.class, "sphere");
}

#[test]
fn grazing_a_sphere_and_a_box_edge() {
    let s = scene("floor = false\n[[object]]\nat = [2.0, 0.15]\nsphere = { radius = 0.15 }\n");
    // Tangent to the ball at (2, 0, 0.15): one touching point, normal across the ray.
    let h = s.cast(&ray([0.0, 0.0, 0.15], [1.0, 0.0, 0.0])).unwrap();
    assert!(close(h.distance, 2.0));
    assert!(vclose(h.normal, -Vector3::y()));
    assert!(s.cast(&ray([0.0, -1e-9, 0.15], [1.0, 0.0, 0.0])).is_none());

    // A ray in the plane of the box's +y face touches its front edge.
    let s = scene(ONE_BOX);
    let h = s.cast(&ray([0.0, 0.3, 0.3], [1.0, 0.0, 0.0])).unwrap();
    assert!(close(h.distance, 2.8));
    assert!(
        s.cast(&ray([0.0, 0.3 + 1e-9, 0.3], [1.0, 0.0, 0.0]))
            .is_none()
    );
    // Over the top edge, then just under it.
    assert!(
        s.cast(&ray([0.0, 0.0, 0.6 + 1e-9], [1.0, 0.0, 0.0]))
            .is_none()
    );
    let h = s
        .cast(&ray([0.0, 0.0, 0.6 - 1e-9], [1.0, 0.0, 0.0]))
        .unwrap();
    assert!(close(h.distance, 2.8));
}

#[test]
fn nearer_object_occludes_farther() {
    let two = r#"
floor = false
[[object]]
name = "near"
at = [2.0, 0.0]
box = { size = [0.3, 0.6, 0.6] }
[[object]]
name = "far"
at = [4.0, 0.3]
box = { size = [0.3, 1.2, 0.6] }
"#;
    let s = scene(two);
    let name = |h: &tiltscan_sim::world::Hit<'_>| s.object(h.object).unwrap().name.clone();
    let h = s.cast(&ray([0.0, 0.0, 0.3], [1.0, 0.0, 0.0])).unwrap();
    assert_eq!(name(&h), "near");
    assert!(close(h.distance, 1.85));
    // Beside the near box the far one shows through.
    let h = s.cast(&ray([0.0, 0.5, 0.3], [1.0, 0.0, 0.0])).unwrap();
    assert_eq!(name(&h), "far");
    assert!(close(h.distance, 3.85));
    // Stopping short of the near box finds nothing.
    assert!(
        s.cast_within(&ray([0.0, 0.0, 0.3], [1.0, 0.0, 0.0]), 0.0, 1.8)
            .is_none()
    );
}

#[test]
fn rays_that_miss() {
    let s = fixture("two_boxes_balloon.toml").scene();
    // Up over the walls, and straight up.
    assert!(s.cast(&ray([0.0, 0.0, 0.5], [1.0, 0.0, 1.0])).is_none());
    assert!(s.cast(&ray([0.0, 0.0, 0.5], [0.0, 0.0, 1.0])).is_none());
    // Without a floor, downwards misses too.
    assert!(
        scene(ONE_BOX)
            .cast(&ray([0.0, 0.0, 0.5], [0.0, 0.0, -1.0]))
            .is_none()
    );
}

#[test]
fn rays_from_inside_leave_through_the_surface() {
    let s = scene(ONE_BOX);
    // From the box's centre, out through its +x face, with the outward normal.
    let h = s.cast(&ray([3.0, 0.0, 0.3], [1.0, 0.0, 0.0])).unwrap();
    assert!(close(h.distance, 0.2));
    assert!(vclose(h.normal, Vector3::x()));
    let s = scene("floor = false\n[[object]]\nat = [2.0, 0.0]\nsphere = { radius = 0.15 }\n");
    let h = s.cast(&ray([2.0, 0.0, 0.15], [0.0, 0.6, 0.8])).unwrap();
    assert!(close(h.distance, 0.15));
    assert!(vclose(h.normal, Vector3::new(0.0, 0.6, 0.8)));
}

#[test]
fn floor_and_walls_are_classes_too() {
    let s = fixture("empty_room.toml").scene();
    let down = 10f64.to_radians();
    let h = s
        .cast(&ray([0.0, 0.0, 0.5], [down.cos(), 0.0, -down.sin()]))
        .unwrap();
    assert_eq!(h.class, "floor");
    assert!(close(h.distance, 0.5 / down.sin()));
    assert!(vclose(h.normal, Vector3::z()));
    let h = s.cast(&ray([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])).unwrap();
    assert_eq!(h.class, "wall");
    assert_eq!(s.object(h.object).unwrap().name, "back");
    assert!(close(h.distance, 6.0));
    // The wall's normal faces the robot.
    assert!(vclose(h.normal, -Vector3::x()));
    let h = s.cast(&ray([0.0, 0.0, 1.0], [0.0, 1.0, 0.0])).unwrap();
    assert_eq!(s.object(h.object).unwrap().name, "left");
    assert!(close(h.distance, 4.0));
}

#[test]
fn a_fan_across_a_depth_edge_sees_both_depths() {
    let s = scene(&format!(
        "{ONE_BOX}\n[[wall]]\nfrom = [6.0, -3.0]\nto = [6.0, 3.0]\nheight = 2.0\n"
    ));
    // Aimed at the box's +y edge from 2.8 m: one sub-ray either side of it.
    let edge = Vector3::new(2.8, 0.3, 0.0);
    let r = Ray::new(Point3::new(0.0, 0.0, 0.3), edge);
    let hits = s.cast_fan(&r, &Vector3::z(), 0.1f64.to_radians(), 3, 80.0);
    assert_eq!(hits.len(), 3);
    let classes: Vec<&str> = hits.iter().map(|h| h.unwrap().class).collect();
    assert_eq!(classes, ["box", "box", "wall"]);
    let single = s.cast_fan(&r, &Vector3::z(), 0.1, 1, 80.0);
    assert_eq!(single[0], s.cast(&r));
}

#[test]
fn every_fixture_loads_and_is_plausible() {
    let mut count = 0;
    for entry in std::fs::read_dir(worlds_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        count += 1;
        let world = World::load(&path).unwrap();
        for seed in 0..32 {
            let s = world.instantiate(seed);
            let objects: Vec<_> = s
                .objects()
                .iter()
                .filter(|o| o.class != "floor" && o.class != "wall")
                .collect();
            for o in &objects {
                let d = o.pose.x.hypot(o.pose.y);
                assert!((1.0..=5.0).contains(&d), "{path:?} {}: {d} m away", o.name);
                // In front of the robot, inside the room, clear of the origin.
                let [lo, hi] = o.bounds.unwrap();
                assert!(lo[0] > 0.5 && hi[0] < 6.0 && lo[1] > -4.0 && hi[1] < 4.0);
                assert!(
                    lo[2].abs() < 1e-12,
                    "{path:?} {} floats at {}",
                    o.name,
                    lo[2]
                );
            }
            // No two objects touch, so that segmentation can tell them apart.
            let crowded = s.crowded_pairs(0.0);
            assert!(
                crowded.is_empty(),
                "{path:?} seed {seed}: {crowded:?} touch"
            );
        }
    }
    assert!(count >= 4, "only {count} worlds in {:?}", worlds_dir());
}

#[test]
fn crowded_pairs_finds_touching_objects_only() {
    let s = scene(
        "[[object]]\nat = [2.0, 0.0]\nbox = { size = [1, 1, 1] }\n\
         [[object]]\nat = [3.2, 0.0]\nbox = { size = [1, 1, 1] }\n\
         [[object]]\nat = [2.0, 0.9]\nbox = { size = [1, 1, 1] }\n",
    );
    // Boxes 1 and 2 are 0.2 m apart along x; box 3 overlaps box 1 by 0.1 m along y.
    let ids = |v: Vec<(tiltscan_sim::world::ObjectId, tiltscan_sim::world::ObjectId)>| {
        v.iter().map(|(a, b)| (a.0, b.0)).collect::<Vec<_>>()
    };
    assert_eq!(ids(s.crowded_pairs(0.0)), [(1, 3)]);
    assert_eq!(ids(s.crowded_pairs(0.25)), [(1, 2), (1, 3), (2, 3)]);
}

#[test]
fn human_and_chairs_has_one_of_each() {
    let s = fixture("human_and_chairs.toml").scene();
    let classes: Vec<&str> = s.objects().iter().map(|o| o.class.as_str()).collect();
    assert_eq!(
        classes,
        [
            "floor",
            "wall",
            "wall",
            "wall",
            "human",
            "chair",
            "swivel_chair"
        ]
    );
    // Looking straight at the person at chest height hits them.
    let h = s.cast(&ray([0.0, 0.0, 1.2], [1.0, 0.0, 0.0])).unwrap();
    assert_eq!(h.class, "human");
    assert!((2.9..3.3).contains(&h.distance), "{}", h.distance);
}

#[test]
fn instantiation_is_deterministic_per_seed_and_differs_across_seeds() {
    let w = fixture("busy_room.toml");
    let a = w.instantiate(42);
    let b = w.instantiate(42);
    assert_eq!(a.truth(), b.truth());
    assert_eq!(a.primitives(), b.primitives());
    let c = w.instantiate(43);
    for (x, y) in a.objects().iter().zip(c.objects()) {
        if x.class == "floor" || x.class == "wall" {
            assert_eq!(x, y);
        } else {
            assert_ne!(x.pose, y.pose, "{} did not vary", x.name);
            assert_ne!(x.params, y.params, "{} did not vary", x.name);
        }
    }
    // Unvaried objects are exactly as written whatever the seed.
    let s = scene(ONE_BOX);
    let t = World::from_toml(ONE_BOX, "t").unwrap().instantiate(99);
    assert_eq!(s.truth().objects, t.truth().objects);
}

#[test]
fn random_builds_and_stances_cover_all_choices() {
    let w = World::from_toml(
        "[[object]]\nat = [2.0, 0.0]\nvary = true\nhuman = { build = \"random\", stance = \"random\" }\n",
        "t",
    )
    .unwrap();
    let mut builds = std::collections::HashSet::new();
    let mut stances = std::collections::HashSet::new();
    for seed in 0..200 {
        let s = w.instantiate(seed);
        let ShapeParams::Human(h) = &s.objects()[1].params else {
            panic!("not a human")
        };
        builds.insert(format!("{:?}", h.build));
        stances.insert(format!("{:?}", h.stance));
    }
    assert_eq!(builds.len(), 4);
    assert_eq!(stances.len(), 8);
}

#[test]
fn truth_round_trips_through_json_and_toml() {
    let s = fixture("busy_room.toml").scene();
    let json = serde_json::to_string(s.truth()).unwrap();
    let back: tiltscan_sim::world::Truth = serde_json::from_str(&json).unwrap();
    assert_eq!(&back, s.truth());
    let text = toml::to_string(s.truth()).unwrap();
    let back: tiltscan_sim::world::Truth = toml::from_str(&text).unwrap();
    assert_eq!(&back, s.truth());
}

#[test]
fn bad_files_get_errors_naming_the_place() {
    let err = World::from_toml(
        "[[object]]\nat = [1.0, 0.0]\nbox = { size = [1, 1, 1] }\ncolour = 3\n",
        "f.toml",
    )
    .unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, WorldError::Parse { .. }));
    assert!(
        msg.contains("f.toml") && msg.contains("colour") && msg.contains("line 4"),
        "{msg}"
    );

    let err = World::from_toml(
        "[[object]]\nname = \"two\"\nat = [1.0, 0.0]\nbox = { size = [1, 1, 1] }\nsphere = { radius = 1 }\n",
        "f.toml",
    )
    .unwrap_err();
    assert!(err.to_string().contains("object[0] \"two\""), "{err}");
    assert!(err.to_string().contains("found 2"), "{err}");

    let err = World::from_toml(
        "[[object]]\nat = [1.0, 0.0]\nbox = { size = [1, -1, 1] }\n",
        "f.toml",
    )
    .unwrap_err();
    assert!(err.to_string().contains("object[0].box.size"), "{err}");

    let err = World::from_toml(
        "[[object]]\nat = [1.0, 0.0]\nbox = { size = [1, 1, 1] }\n[[object]]\nname = \"box-1\"\nat = [2.0, 0.0]\nbox = { size = [1, 1, 1] }\n",
        "f.toml",
    )
    .unwrap_err();
    assert!(err.to_string().contains("used twice"), "{err}");

    let err = World::from_toml(
        "[[object]]\nat = [1.0, 0.0]\nsphere = { radius = 0.1, tether = true }\n",
        "f.toml",
    )
    .unwrap_err();
    assert!(err.to_string().contains("tether"), "{err}");

    let err = World::load(worlds_dir().join("no-such-world.toml")).unwrap_err();
    assert!(matches!(err, WorldError::Io { .. }));
    assert!(err.to_string().contains("no-such-world.toml"));
}

/// A lower bound on the distance from `p` to the nearest surface of the scene (negative
/// inside a solid), from the primitives' own distance functions.
fn scene_distance(s: &Scene, p: &Point3<f64>) -> f64 {
    s.primitives()
        .iter()
        .map(|q| q.shape.signed_distance(p))
        .fold(f64::INFINITY, f64::min)
}

/// Sphere tracing: marches along the ray by the scene distance, which never oversteps a
/// surface, and returns the first distance below `until` at which a surface is within 1e-10 m
/// (independent of the intersection code). Steps of at least 10 µm cannot cross any solid
/// unnoticed: the thinnest part, a balloon's string, is 4 mm across.
fn marched_surface_before(s: &Scene, r: &Ray, until: f64) -> Option<f64> {
    let mut t = 0.0;
    for _ in 0..2_000_000 {
        if t >= until {
            return None;
        }
        let d = scene_distance(s, &r.at(t));
        if d <= 1e-10 {
            return Some(t);
        }
        t += d.max(1e-5);
    }
    panic!("sphere tracing stalled at t = {t}");
}

fn busy_room() -> &'static World {
    static W: std::sync::OnceLock<World> = std::sync::OnceLock::new();
    W.get_or_init(|| fixture("busy_room.toml"))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn hits_lie_on_surfaces_and_nothing_is_nearer(
        seed in 0u64..1000,
        ox in -0.5f64..0.5, oy in -0.5f64..0.5, oz in 0.2f64..1.6,
        az in -180f64..180.0, el in -60f64..60.0,
    ) {
        let s = busy_room().instantiate(seed);
        let o = Point3::new(ox, oy, oz);
        prop_assume!(scene_distance(&s, &o) > 1e-3);
        let (az, el) = (az.to_radians(), el.to_radians());
        let r = Ray::new(o, Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()));
        check_ray(&s, &r)?;
    }

    /// The same, aimed into a random object's bounds so that composites get most rays.
    #[test]
    fn aimed_hits_lie_on_surfaces_and_nothing_is_nearer(
        seed in 0u64..1000,
        ox in -0.5f64..0.5, oy in -0.5f64..0.5, oz in 0.2f64..1.6,
        pick in 4usize..14, u in 0f64..1.0, v in 0f64..1.0, w in 0f64..1.0,
    ) {
        let s = busy_room().instantiate(seed);
        let o = Point3::new(ox, oy, oz);
        prop_assume!(scene_distance(&s, &o) > 1e-3);
        let [lo, hi] = s.objects()[pick].bounds.unwrap();
        let target = Point3::new(
            lo[0] + u * (hi[0] - lo[0]),
            lo[1] + v * (hi[1] - lo[1]),
            lo[2] + w * (hi[2] - lo[2]),
        );
        check_ray(&s, &Ray::new(o, target - o))?;
    }
}

/// Checks one ray's hit against the brute-force caster, the primitives' distance functions
/// and sphere tracing.
fn check_ray(s: &Scene, r: &Ray) -> Result<(), TestCaseError> {
    let hit = s.cast(r);
    let brute = s.cast_brute_force(r, 0.0, f64::INFINITY);
    match hit {
        None => {
            prop_assert!(brute.is_none());
            prop_assert_eq!(marched_surface_before(s, r, 40.0), None);
        }
        Some(h) => {
            let b = brute.unwrap();
            prop_assert!(
                close(h.distance, b.distance),
                "{} vs {}",
                h.distance,
                b.distance
            );
            prop_assert_eq!(h.object, b.object);
            let tol = 1e-9 * h.distance.max(1.0);
            // On the primitive it names, on its object, and inside no other solid.
            let own = s.primitives()[h.primitive].shape.signed_distance(&h.point);
            prop_assert!(own.abs() <= tol, "off its primitive by {own}");
            prop_assert_eq!(s.primitives()[h.primitive].object, h.object);
            prop_assert!(scene_distance(s, &h.point) >= -tol);
            prop_assert!((h.point - r.at(h.distance)).norm() <= tol);
            prop_assert!((h.normal.norm() - 1.0).abs() < 1e-12);
            // The normal faces the ray, since the ray arrives from outside.
            prop_assert!(h.normal.dot(&r.dir()) <= 1e-12);
            // And it is the direction the surface's distance grows fastest (walls have no
            // inside, so their unsigned distance has no gradient on them). Measured by central
            // differences with a step of 1e-9 m: a step reaching past an edge of the surface
            // (a cylinder's cap, a cuboid's face) measures the distance of the edge, not of the
            // surface, and with 1e-6 m about one aimed ray in 1e5 landed that close to an
            // edge of the small primitives (a chair's glides): a failure in about one run in
            // 300. The distances are exact to about 1e-15 m here, so the gradient to 1e-6.
            let shape = &s.primitives()[h.primitive].shape;
            if !matches!(shape, Shape::Rect { .. }) {
                let e = 1e-9;
                let grad = Vector3::from_fn(|i, _| {
                    let mut step = Vector3::zeros();
                    step[i] = e;
                    (shape.signed_distance(&(h.point + step))
                        - shape.signed_distance(&(h.point - step)))
                        / (2.0 * e)
                });
                prop_assert!(
                    (grad.normalize() - h.normal).norm() < 1e-4,
                    "normal {:?} but gradient {:?}",
                    h.normal,
                    grad
                );
            }
            let before = marched_surface_before(s, r, h.distance - 1e-4);
            prop_assert_eq!(before, None, "a surface before the hit at {}", h.distance);
        }
    }
    Ok(())
}

#[test]
fn hierarchy_agrees_with_brute_force_on_seeded_rays() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
    for name in [
        "busy_room.toml",
        "human_and_chairs.toml",
        "two_boxes_balloon.toml",
    ] {
        let w = fixture(name);
        for seed in 0..3 {
            let s = w.instantiate(seed);
            for _ in 0..1000 {
                let o = Point3::new(
                    rng.random_range(-1.0..5.0),
                    rng.random_range(-3.0..3.0),
                    rng.random_range(0.05..2.0),
                );
                let d = Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                );
                if d.norm() < 1e-3 {
                    continue;
                }
                let r = Ray::new(o, d);
                let t_max = rng.random_range(0.5..20.0);
                let a = s.cast_within(&r, 0.0, t_max);
                let b = s.cast_brute_force(&r, 0.0, t_max);
                assert_eq!(
                    a.map(|h| h.primitive),
                    b.map(|h| h.primitive),
                    "{name} {seed} {r:?}"
                );
                if let (Some(a), Some(b)) = (a, b) {
                    assert_eq!(a.distance, b.distance);
                }
            }
        }
    }
}
