//! The thesis's two corpora as world files (fixtures/worlds/corpus_one, corpus_two).
//!
//! `cargo run -p tiltscan-sim --example corpora -- list fixtures/worlds/corpus_two` prints every
//! scene's objects: class, build and stance, distance, bearing, heading, how many rays of a
//! coarse ½° fan hit it and how much of it the other objects hide.
//!
//! `cargo run -p tiltscan-sim --example corpora -- generate fixtures/worlds` rewrites both
//! corpora from the seeded layouts below; the same code always writes the same files. To
//! extend a corpus, change its plan (`corpus_one_plan`, `corpus_two_plan`) and regenerate: each
//! scene draws from its own seeded stream, so a new scene leaves the others unchanged.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use tiltscan_protocol::scene::Calibration;
use tiltscan_sim::world::{ObjectId, Point3, Ray, Scene, ShapeParams, Vector3, World};

/// Rays of the coarse fan that must hit every object: ≈ 180 points in a real sweep at 0.25° ×
/// 0.33°, enough for spin images at 0.2 m support and above the segmenter's 150.
const MIN_RAYS: usize = 60;
/// Generation keeps bounding boxes this far apart (the tests ask for 0.15 m).
const GAP: f64 = 0.3;
/// An object placed behind another must lose between these fractions of its rays.
const OCCLUDED: (f64, f64) = (0.15, 0.6);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Class {
    Box,
    Balloon,
    Human,
    Chair,
    Swivel,
}

impl Class {
    fn label(self) -> &'static str {
        match self {
            Class::Box => "box",
            Class::Balloon => "balloon",
            Class::Human => "human",
            Class::Chair => "chair",
            Class::Swivel => "swivel_chair",
        }
    }

    /// Distances (m) of the base centre from the robot: balloons near enough to be hit by
    /// [`MIN_RAYS`], people far enough for the upward sweep to reach their heads.
    fn range(self) -> (f64, f64) {
        match self {
            Class::Box => (1.2, 5.0),
            Class::Balloon => (1.2, 3.1),
            Class::Human => (2.5, 4.8),
            Class::Chair | Class::Swivel => (1.5, 4.6),
        }
    }
}

const BUILDS: [&str; 4] = ["slim", "average", "broad", "child"];
/// Corpus two's "four different persons in slightly varied stances": the everyday standing
/// postures ([`tiltscan_sim::world::Stance::EVERYDAY`]), each person taking all four.
const STANCES: [&str; 4] = ["standing", "at_ease", "hands_in_front", "small_step"];

/// One scene to generate: its objects' classes, and which of them are to stand partly hidden
/// behind the object before them. (Humans take builds and stances in corpus order.)
struct Plan {
    classes: Vec<Class>,
    behind: Vec<bool>,
}

/// Corpus one: 31 objects (18 boxes, 13 balloons) in 12 scenes of 5, 4, 3 × 4, 2 × 4, 1 × 2;
/// scene 1 is the thesis's figure 4.1, three boxes and two balloons.
fn corpus_one_plan() -> Vec<Plan> {
    use Class::{Balloon as L, Box as B};
    let scenes: [&[Class]; 12] = [
        &[B, B, B, L, L],
        &[B, L, B, L],
        &[B, B, L],
        &[L, B, L],
        &[B, L, B],
        &[B, B, B],
        &[B, L],
        &[L, B],
        &[B, B],
        &[L, L],
        &[B],
        &[L],
    ];
    // Six objects placed behind another (a box behind a box, balloons behind boxes, ...).
    let behind: [&[usize]; 12] = [
        &[1, 4],
        &[1],
        &[2],
        &[],
        &[1],
        &[2],
        &[1],
        &[],
        &[],
        &[],
        &[],
        &[],
    ];
    scenes.iter().zip(behind).map(|(c, b)| plan(c, b)).collect()
}

/// Corpus two: 82 objects in 39 scenes of 4 × 2, 3 × 5, 2 × 27, 1 × 5. Classes are dealt from
/// the cycle balloon, box, human, chair, swivel chair (16 of each) plus two more boxes, so that
/// a scene holds different classes; every third scene of two or more has one object hidden.
fn corpus_two_plan() -> Vec<Plan> {
    use Class::*;
    let mut sizes = vec![4, 4];
    sizes.extend([3; 5]);
    sizes.extend([2; 27]);
    sizes.extend([1; 5]);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
    // Fisher-Yates, so that big and small scenes mix.
    for i in (1..sizes.len()).rev() {
        sizes.swap(i, rng.random_range(0..=i));
    }
    let cycle = [Balloon, Box, Human, Chair, Swivel];
    let mut deck: Vec<Class> = (0..80).map(|i| cycle[i % 5]).collect();
    deck.extend([Box, Box]);
    let mut next = 0;
    let mut multi = 0;
    sizes
        .iter()
        .map(|&n| {
            let classes = &deck[next..next + n];
            next += n;
            let hide: Vec<usize> = if n >= 2 {
                multi += 1;
                if multi % 3 == 0 { vec![n - 1] } else { vec![] }
            } else {
                vec![]
            };
            plan(classes, &hide)
        })
        .collect()
}

fn plan(classes: &[Class], behind: &[usize]) -> Plan {
    Plan {
        classes: classes.to_vec(),
        behind: (0..classes.len()).map(|i| behind.contains(&i)).collect(),
    }
}

/// The coarse fan the tests also cast: pitch −30°…30° and beams 40°…140°, ½° apart (a 1° fan,
/// 7 cm apart at 4 m, samples a chair's round legs too unevenly).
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

/// Rays of the fan that hit each object, by id.
fn hits(scene: &Scene, rays: &[Ray]) -> BTreeMap<ObjectId, usize> {
    let mut count = BTreeMap::new();
    for r in rays {
        if let Some(h) = scene.cast(r) {
            *count.entry(h.object).or_insert(0) += 1;
        }
    }
    count
}

/// Rays that would hit the object if it stood alone: those meeting any of its primitives.
fn hits_alone(scene: &Scene, id: ObjectId, rays: &[Ray]) -> usize {
    let own: Vec<_> = scene
        .primitives()
        .iter()
        .filter(|p| p.object == id)
        .collect();
    rays.iter()
        .filter(|r| {
            own.iter()
                .any(|p| p.shape.intersect(r, 0.0, f64::INFINITY).is_some())
        })
        .count()
}

/// What the list prints and the generator checks, per object of a scene.
struct Seen {
    id: ObjectId,
    rays: usize,
    hidden: f64,
}

fn seen(world: &World, scene: &Scene, rays: &[Ray]) -> anyhow::Result<Vec<Seen>> {
    let all = hits(scene, rays);
    let first = scene.objects().len() - world.spec().objects.len();
    (0..world.spec().objects.len())
        .map(|i| {
            let id = ObjectId(u32::try_from(first + i)?);
            let got = all.get(&id).copied().unwrap_or(0);
            let alone = hits_alone(scene, id, rays);
            let hidden = if alone == 0 {
                1.0
            } else {
                1.0 - got as f64 / alone as f64
            };
            Ok(Seen {
                id,
                rays: got,
                hidden,
            })
        })
        .collect()
}

/// One drawn object, before it is written out.
struct Draw {
    class: Class,
    x: f64,
    y: f64,
    z: f64,
    yaw: f64,
    shape: String,
    note: String,
}

fn round(v: f64, step: f64) -> f64 {
    (v / step).round() * step
}

/// Draws a candidate layout for a plan: the room, then each object at a free spot or, when
/// planned, behind the object before it.
fn draw(
    plan: &Plan,
    humans: &mut usize,
    rng: &mut Xoshiro256PlusPlus,
) -> (f64, f64, f64, Vec<Draw>) {
    let back = round(rng.random_range(5.6..6.8), 0.05);
    let left = round(rng.random_range(3.8..4.6), 0.05);
    let right = -round(rng.random_range(3.8..4.6), 0.05);
    let mut out: Vec<Draw> = Vec::new();
    let mut polar: Vec<(f64, f64)> = Vec::new();
    for (k, &class) in plan.classes.iter().enumerate() {
        let (lo, hi) = class.range();
        let (d, bearing) = if plan.behind[k] && k > 0 {
            let (d0, b0) = polar[k - 1];
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let lo = lo.max(d0 + 0.7);
            let hi = hi.max(lo + 0.01).min(d0 + 1.8);
            (
                rng.random_range(lo..hi),
                b0 + side * rng.random_range(2.0..6.0),
            )
        } else {
            (rng.random_range(lo..hi), rng.random_range(-38.0f64..38.0))
        };
        polar.push((d, bearing));
        let x = round(d * bearing.to_radians().cos(), 0.01);
        let y = round(d * bearing.to_radians().sin(), 0.01);
        let mut z = 0.0;
        let mut yaw = round(rng.random_range(-180.0..180.0), 1.0);
        let (shape, note) = match class {
            Class::Box => {
                // 30×60×60 cm: standing on a 30×60 face, or lying on a 60×60 face.
                let size = match rng.random_range(0..3) {
                    0 => "[0.3, 0.6, 0.6]",
                    1 => "[0.6, 0.3, 0.6]",
                    _ => "[0.6, 0.6, 0.3]",
                };
                (format!("box = {{ size = {size} }}"), String::new())
            }
            Class::Balloon => {
                let r = round(rng.random_range(0.14..0.16), 0.005);
                yaw = 0.0;
                if rng.random_bool(0.5) {
                    z = round(rng.random_range(0.3..1.0), 0.05);
                    (
                        format!("sphere = {{ radius = {r:.3}, tether = true }}"),
                        format!("floating at {z:.2} m"),
                    )
                } else {
                    (
                        format!("sphere = {{ radius = {r:.3} }}"),
                        "on the floor".into(),
                    )
                }
            }
            Class::Human => {
                // Person p of four, in the j-th of its stances (all different).
                let (p, j) = (*humans % 4, *humans / 4);
                *humans += 1;
                let (b, s) = (BUILDS[p], STANCES[(j + p) % 4]);
                // People mostly face the robot, give or take.
                yaw = round(180.0 + rng.random_range(-100.0..100.0), 1.0);
                (
                    format!("human = {{ build = \"{b}\", stance = \"{s}\" }}"),
                    format!("{b}, {s}"),
                )
            }
            Class::Chair => ("chair = {}".into(), String::new()),
            Class::Swivel => {
                let tilt = round(rng.random_range(4.0..18.0), 1.0);
                let base = round(rng.random_range(0.0..72.0), 1.0);
                (
                    format!("swivel_chair = {{ back_tilt = {tilt:.1}, base_yaw = {base:.1} }}"),
                    format!("backrest {tilt}°, base {base}°"),
                )
            }
        };
        out.push(Draw {
            class,
            x,
            y,
            z,
            yaw,
            shape,
            note,
        });
    }
    (back, left, right, out)
}

fn toml_text(
    corpus: &str,
    number: usize,
    total: usize,
    room: (f64, f64, f64),
    objects: &[Draw],
    plan: &Plan,
) -> String {
    let (back, left, right) = room;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# Thesis corpus {corpus}, scene {number} of {total}: written by\n\
         # `cargo run -p tiltscan-sim --example corpora -- generate fixtures/worlds`; see README.md.\n\
         # Only human joint angles vary with the seed (\u{b1}6\u{b0}); everything else is as written."
    );
    let _ = writeln!(
        t,
        "name = \"corpus {corpus} scene {number:02}\"\nseed = {number}\n"
    );
    for (name, from, to) in [
        ("back", [back, right], [back, left]),
        ("left", [-1.0, left], [back, left]),
        ("right", [-1.0, right], [back, right]),
    ] {
        let _ = writeln!(
            t,
            "[[wall]]\nname = \"{name}\"\nfrom = [{:.2}, {:.2}]\nto = [{:.2}, {:.2}]\nheight = 2.5\n",
            from[0], from[1], to[0], to[1]
        );
    }
    let mut seen: BTreeMap<&str, usize> = BTreeMap::new();
    for (k, o) in objects.iter().enumerate() {
        let n = seen.entry(o.class.label()).or_insert(0);
        *n += 1;
        let mut comment = o.note.clone();
        if plan.behind[k] {
            if !comment.is_empty() {
                comment.push_str("; ");
            }
            comment.push_str("partly hidden behind the object before it");
        }
        if !comment.is_empty() {
            let _ = writeln!(t, "# {comment}");
        }
        let _ = writeln!(
            t,
            "[[object]]\nname = \"{}-{n}\"\nclass = \"{}\"\nat = [{:.2}, {:.2}]",
            o.class.label(),
            o.class.label(),
            o.x,
            o.y
        );
        if o.z > 0.0 {
            let _ = writeln!(t, "z = {:.2}", o.z);
        }
        let _ = writeln!(t, "yaw = {:.1}", o.yaw);
        if o.class == Class::Human {
            let _ = writeln!(
                t,
                "vary = true\njitter = {{ position = 0.0, yaw = 0.0, scale = 0.0, pose = 6.0 }}"
            );
        }
        let _ = writeln!(t, "{}\n", o.shape);
    }
    t.trim_end().to_string() + "\n"
}

/// How far up (degrees) the sweep must reach for the top of these bounds, seen from the
/// mirror at pitch 0 over the bounds' nearest point: higher than any part of the object.
fn sweep_angle(lo: [f64; 3], hi: [f64; 3]) -> f64 {
    let mirror = Calibration::default().sensor_origin(0.0)[2];
    let near = 0f64.clamp(lo[0], hi[0]).hypot(0f64.clamp(lo[1], hi[1]));
    (hi[2] - mirror).atan2(near).to_degrees()
}

/// Whether a candidate scene is usable: every object 1–5 m away, wholly inside ±45° of the
/// x axis and below the sweep's upper edge (+30°, less 1° for the limbs' jitter), clear of the walls and of each other, hit by enough rays, and hidden as planned.
fn acceptable(
    world: &World,
    plan: &Plan,
    room: (f64, f64, f64),
    rays: &[Ray],
) -> anyhow::Result<bool> {
    let (back, left, right) = room;
    let scene = world.scene();
    if !scene.crowded_pairs(GAP).is_empty() {
        return Ok(false);
    }
    for o in scene
        .objects()
        .iter()
        .filter(|o| o.class != "floor" && o.class != "wall")
    {
        let d = o.pose.x.hypot(o.pose.y);
        let Some([lo, hi]) = o.bounds else {
            bail!("{} has no bounds", o.name)
        };
        let corners = [
            [lo[0], lo[1]],
            [lo[0], hi[1]],
            [hi[0], lo[1]],
            [hi[0], hi[1]],
        ];
        let in_field = corners
            .iter()
            .all(|c| c[1].atan2(c[0]).to_degrees().abs() <= 45.0);
        let in_room =
            lo[0] > 0.5 && hi[0] < back - GAP && hi[1] < left - GAP && lo[1] > right + GAP;
        if !(1.0..=5.0).contains(&d) || !in_field || !in_room || sweep_angle(lo, hi) > 29.0 {
            return Ok(false);
        }
    }
    for (k, s) in seen(world, &scene, rays)?.iter().enumerate() {
        let wanted = if plan.behind[k] {
            (OCCLUDED.0..=OCCLUDED.1).contains(&s.hidden)
        } else {
            s.hidden < OCCLUDED.0
        };
        if s.rays < MIN_RAYS || !wanted {
            return Ok(false);
        }
    }
    Ok(true)
}

fn generate(root: &Path) -> anyhow::Result<()> {
    let rays = fan();
    for (corpus, dir, plans, salt) in [
        ("one", "corpus_one", corpus_one_plan(), 1u64),
        ("two", "corpus_two", corpus_two_plan(), 2u64),
    ] {
        let dir = root.join(dir);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let mut humans = 0;
        for (i, plan) in plans.iter().enumerate() {
            let number = i + 1;
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(salt * 1000 + number as u64);
            let mut attempt = 0;
            let text = loop {
                attempt += 1;
                if attempt > 20_000 {
                    bail!("corpus {corpus} scene {number}: no layout found");
                }
                let mut h = humans;
                let (back, left, right, objects) = draw(plan, &mut h, &mut rng);
                let room = (back, left, right);
                let text = toml_text(corpus, number, plans.len(), room, &objects, plan);
                let world = World::from_toml(&text, "generated")?;
                if acceptable(&world, plan, room, &rays)? {
                    humans = h;
                    break text;
                }
            };
            let path = dir.join(format!("scene{number:02}.toml"));
            std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
            println!("{} ({attempt} draws)", path.display());
        }
    }
    Ok(())
}

/// A build's or stance's name as the world file spells it.
fn snake(v: &impl serde::Serialize) -> anyhow::Result<String> {
    Ok(toml::Value::try_from(v)?
        .as_str()
        .unwrap_or_default()
        .to_string())
}

fn list(dir: &Path) -> anyhow::Result<()> {
    let rays = fan();
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    let mut classes: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for path in &files {
        let world = World::load(path)?;
        let scene = world.scene();
        println!("{}", path.file_name().unwrap_or_default().to_string_lossy());
        for s in seen(&world, &scene, &rays)? {
            let Some(o) = scene.object(s.id) else {
                bail!("{}: missing object", path.display())
            };
            let what = match &o.params {
                ShapeParams::Human(h) => format!("{}, {}", snake(&h.build)?, snake(&h.stance)?),
                ShapeParams::Box { size } => {
                    format!("{:.1}×{:.1}×{:.1} m", size[0], size[1], size[2])
                }
                ShapeParams::Sphere { radius, tether } => {
                    format!(
                        "r {radius:.3} m{}",
                        if *tether { ", on a string" } else { "" }
                    )
                }
                _ => String::new(),
            };
            println!(
                "  {:<16} {:<13} {:<24} {:4.2} m {:+5.1}° yaw {:+6.1}°  {:4} rays  {:3.0}% hidden",
                o.name,
                o.class,
                what,
                o.pose.x.hypot(o.pose.y),
                o.pose.y.atan2(o.pose.x).to_degrees(),
                o.pose.yaw,
                s.rays,
                100.0 * s.hidden.max(0.0)
            );
            let e = classes.entry(o.class.clone()).or_insert((0, usize::MAX));
            e.0 += 1;
            e.1 = e.1.min(s.rays);
        }
    }
    println!("{} scenes", files.len());
    for (class, (n, min)) in classes {
        println!("  {class:<13} {n:3} objects, fewest rays {min}");
    }
    Ok(())
}

fn run() -> anyhow::Result<ExitCode> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args
        .iter()
        .map(String::as_str)
        .collect::<Vec<_>>()
        .as_slice()
    {
        ["generate", root] => generate(Path::new(root))?,
        ["list", dirs @ ..] if !dirs.is_empty() => {
            for d in dirs {
                list(Path::new(d))?;
            }
        }
        _ => {
            eprintln!("usage: corpora generate ROOT | corpora list DIR...");
            return Ok(ExitCode::from(2));
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
