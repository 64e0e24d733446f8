//! The thesis's two corpora (fixtures/worlds/corpus_one, corpus_two): scene and class counts,
//! placement inside the scanner's field, separation, and that every object is seen by enough
//! rays of the shared sensor geometry, some of them only in part.

use std::collections::BTreeMap;
use std::path::PathBuf;

use tiltscan_protocol::scene::Calibration;
use tiltscan_sim::world::{ObjectId, Point3, Ray, Scene, ShapeParams, Stance, Vector3, World};

/// Rays of the ½° fan every object must catch (≈ 180 points at the real 0.25° × 0.33°, above
/// the segmenter's 150). A 1° fan (7 cm apart at 4 m) samples a chair's round 36 mm legs too
/// unevenly to count on.
const MIN_RAYS: usize = 60;
/// A segmenter with a 5–10 cm gap must be able to part any two objects.
const GAP: f64 = 0.15;
/// An object counts as partly hidden when the others take at least this share of its rays.
const PARTLY_HIDDEN: f64 = 0.15;

fn corpus_dir(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures/worlds")
        .join(name)
}

/// The scene files of a corpus, checked to be exactly `scene01.toml` … `sceneNN.toml`.
fn load(name: &str, scenes: usize) -> Vec<(String, World)> {
    let dir = corpus_dir(name);
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|f| f.ends_with(".toml"))
        .collect();
    files.sort();
    let expected: Vec<String> = (1..=scenes).map(|i| format!("scene{i:02}.toml")).collect();
    assert_eq!(files, expected, "{dir:?}");
    files
        .into_iter()
        .map(|f| {
            let w = World::load(dir.join(&f)).unwrap();
            (f, w)
        })
        .collect()
}

fn is_object(class: &str) -> bool {
    class != "floor" && class != "wall"
}

fn class_counts(worlds: &[(String, World)]) -> BTreeMap<String, usize> {
    let mut counts = BTreeMap::new();
    for (file, w) in worlds {
        for o in &w.spec().objects {
            // Every object names its class; none relies on the shape's default.
            let class = o
                .class
                .clone()
                .unwrap_or_else(|| panic!("{file}: an object without class"));
            *counts.entry(class).or_insert(0) += 1;
        }
    }
    counts
}

#[test]
fn corpus_one_is_twelve_scenes_of_31_boxes_and_balloons() {
    let worlds = load("corpus_one", 12);
    let counts = class_counts(&worlds);
    assert_eq!(
        counts,
        BTreeMap::from([("balloon".into(), 13), ("box".into(), 18)])
    );
    for (file, w) in &worlds {
        let s = w.scene();
        for o in s.objects().iter().filter(|o| is_object(&o.class)) {
            match (&o.class[..], &o.params) {
                ("box", ShapeParams::Box { size }) => {
                    let mut s = *size;
                    s.sort_by(f64::total_cmp);
                    assert_eq!(s, [0.3, 0.6, 0.6], "{file} {}", o.name);
                }
                ("balloon", ShapeParams::Sphere { radius, .. }) => {
                    assert!((0.14..=0.16).contains(radius), "{file} {}", o.name);
                }
                other => panic!("{file} {}: {other:?}", o.name),
            }
        }
    }
    // The thesis's sample scene (its figure 4.1): three boxes and two balloons.
    assert_eq!(
        class_counts(&worlds[..1]),
        BTreeMap::from([("balloon".into(), 2), ("box".into(), 3)])
    );
}

#[test]
fn corpus_two_is_39_scenes_of_82_objects_in_five_classes() {
    let worlds = load("corpus_two", 39);
    let counts = class_counts(&worlds);
    assert_eq!(
        counts,
        BTreeMap::from([
            ("balloon".into(), 16),
            ("box".into(), 18),
            ("chair".into(), 16),
            ("human".into(), 16),
            ("swivel_chair".into(), 16),
        ])
    );
    let mut per_build: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for (file, w) in &worlds {
        let n = w.spec().objects.len();
        assert!((1..=4).contains(&n), "{file}: {n} objects");
        for o in w.scene().objects().iter().filter(|o| is_object(&o.class)) {
            let shape_fits = match (&o.class[..], &o.params) {
                ("human", ShapeParams::Human(h)) => {
                    per_build
                        .entry(format!("{:?}", h.build))
                        .or_default()
                        .push(format!("{:?}", h.stance));
                    true
                }
                ("box", ShapeParams::Box { .. })
                | ("balloon", ShapeParams::Sphere { .. })
                | ("chair", ShapeParams::Chair(_))
                | ("swivel_chair", ShapeParams::SwivelChair(_)) => true,
                _ => false,
            };
            assert!(
                shape_fits,
                "{file} {}: {} as {:?}",
                o.name, o.class, o.params
            );
        }
    }
    // Four persons, each seen four times in four different stances, all of them everyday
    // standing postures ("slightly varied stances").
    assert_eq!(per_build.len(), 4, "{per_build:?}");
    let everyday: Vec<String> = Stance::EVERYDAY.iter().map(|s| format!("{s:?}")).collect();
    for stances in per_build.values() {
        for s in stances {
            assert!(everyday.contains(s), "{s} is not an everyday stance");
        }
    }
    for (build, mut stances) in per_build {
        assert_eq!(stances.len(), 4, "{build}");
        stances.sort();
        stances.dedup();
        assert_eq!(stances.len(), 4, "{build}: {stances:?}");
    }
}

/// Objects stand 1–5 m away, wholly within ±45° of the x axis and below the sweep's top, on
/// the floor, inside the walls and apart from each other, for the file's own seed and for
/// others (which move human limbs).
fn check_placement(worlds: &[(String, World)]) {
    let mirror = Calibration::default().sensor_origin(0.0)[2];
    for (file, w) in worlds {
        for seed in [w.spec().seed, 0, 1, 2, 3, 4, 5, 6, 7] {
            let s = w.instantiate(seed);
            for o in s.objects().iter().filter(|o| is_object(&o.class)) {
                let d = o.pose.x.hypot(o.pose.y);
                assert!((1.0..=5.0).contains(&d), "{file} {}: {d} m away", o.name);
                let [lo, hi] = o.bounds.unwrap();
                for (x, y) in [
                    (lo[0], lo[1]),
                    (lo[0], hi[1]),
                    (hi[0], lo[1]),
                    (hi[0], hi[1]),
                ] {
                    let bearing = y.atan2(x).to_degrees();
                    assert!(
                        bearing.abs() <= 45.0,
                        "{file} {}: a corner at {bearing}°",
                        o.name
                    );
                }
                assert!(lo[2].abs() < 1e-12, "{file} {} floats", o.name);
                // The upward sweep (+30°) reaches its top: the bounds' top seen from the mirror
                // over their nearest point, which overstates the angle.
                let near = 0f64.clamp(lo[0], hi[0]).hypot(0f64.clamp(lo[1], hi[1]));
                let up = (hi[2] - mirror).atan2(near).to_degrees();
                assert!(up <= 30.0, "{file} {}: its top is {up}° up", o.name);
                // Walls behind and beside, none within the gap (the rooms' walls run along
                // the axes, so their bounds are tight).
                let walls: Vec<_> = s.objects().iter().filter(|w| w.class == "wall").collect();
                assert!(
                    walls.iter().any(|w| w.bounds.unwrap()[0][0] > hi[0] + GAP),
                    "{file} {}: no wall behind it",
                    o.name
                );
                for wall in walls {
                    let [wl, wh] = wall.bounds.unwrap();
                    let apart = (0..2).any(|k| hi[k] + GAP <= wl[k] || wh[k] + GAP <= lo[k]);
                    assert!(apart, "{file} {} touches {}", o.name, wall.name);
                }
            }
            let crowded = s.crowded_pairs(GAP);
            assert!(crowded.is_empty(), "{file} seed {seed}: {crowded:?}");
        }
    }
}

#[test]
fn corpus_one_objects_are_placed_in_the_field_and_apart() {
    check_placement(&load("corpus_one", 12));
}

#[test]
fn corpus_two_objects_are_placed_in_the_field_and_apart() {
    check_placement(&load("corpus_two", 39));
}

/// The coarse fan: pitch −30°…30° and beams 40°…140° (the 100° field), ½° apart, from the
/// calibration the simulator and the learner share.
fn fan() -> Vec<Ray> {
    let cal = Calibration::default();
    let mut rays = Vec::new();
    for pitch in -60..=60 {
        for theta in 80..=280 {
            let (pitch, theta) = (f64::from(pitch) / 2.0, f64::from(theta) / 2.0);
            let r = cal.ray(pitch.to_radians(), theta.to_radians());
            rays.push(Ray::new(Point3::from(r.origin), Vector3::from(r.direction)));
        }
    }
    rays
}

fn hits(scene: &Scene, rays: &[Ray]) -> BTreeMap<ObjectId, usize> {
    let mut count = BTreeMap::new();
    for r in rays {
        if let Some(h) = scene.cast(r) {
            *count.entry(h.object).or_insert(0) += 1;
        }
    }
    count
}

/// Per object of each scene: class, rays that hit it, and rays that would hit it alone.
fn visibility(worlds: &[(String, World)]) -> Vec<(String, String, usize, usize)> {
    let rays = fan();
    let mut out = Vec::new();
    for (file, w) in worlds {
        let s = w.scene();
        let seen = hits(&s, &rays);
        for o in s.objects().iter().filter(|o| is_object(&o.class)) {
            // The object on its own: rays that meet any of its primitives.
            let own: Vec<_> = s.primitives().iter().filter(|p| p.object == o.id).collect();
            let full = rays
                .iter()
                .filter(|r| {
                    own.iter()
                        .any(|p| p.shape.intersect(r, 0.0, f64::INFINITY).is_some())
                })
                .count();
            let got = seen.get(&o.id).copied().unwrap_or(0);
            assert!(got <= full, "{file} {}: {got} of {full}", o.name);
            out.push((format!("{file} {}", o.name), o.class.clone(), got, full));
        }
    }
    out
}

/// Every object is hit by [`MIN_RAYS`] or more and at least `hidden` of them are partly hidden;
/// prints the fewest rays per class.
fn check_visibility(name: &str, scenes: usize, hidden: usize) {
    let vis = visibility(&load(name, scenes));
    let mut fewest: BTreeMap<&str, usize> = BTreeMap::new();
    for (what, class, got, _) in &vis {
        assert!(*got >= MIN_RAYS, "{what}: only {got} rays");
        let f = fewest.entry(class).or_insert(usize::MAX);
        *f = (*f).min(*got);
    }
    let partly: Vec<&str> = vis
        .iter()
        .filter(|(_, _, got, full)| (*got as f64) <= (1.0 - PARTLY_HIDDEN) * *full as f64)
        .map(|(what, ..)| what.as_str())
        .collect();
    println!("{name}: fewest rays per class {fewest:?}; partly hidden: {partly:?}");
    assert!(
        partly.len() >= hidden,
        "{name}: only {partly:?} partly hidden"
    );
}

#[test]
fn corpus_one_objects_are_all_seen_some_in_part() {
    check_visibility("corpus_one", 12, 6);
}

#[test]
fn corpus_two_objects_are_all_seen_some_in_part() {
    check_visibility("corpus_two", 39, 10);
}
