//! Feature-stage benchmark: RANSAC, clustering, normals and spin images on the real 3DTK
//! `scan000` (77,987 valid points), then the whole features pipeline on a seeded synthetic
//! corpus of one million points with its peak memory.
//!
//! `cargo bench -p tiltscan-learner --bench features [-- --export DIR] [--stages-only]`
//!
//! `-- --spin-only [--reps N]`: only type 1 spin images on scan000 (normals computed once,
//! untimed), N timed runs (default 3), with a checksum of the words: for A/B runs and
//! `valgrind --tool=callgrind --toggle-collect='*spin*words*'`.
//!
//! With `--export DIR` it also writes `DIR/scan000.pcd` (x y z, binary) and `DIR/normals.txt`
//! (our normals at r = 0.15 m, one `nx ny nz` line per point, `nan nan nan` for none) for
//! `benches/peers.py`, which runs PCL and Open3D on the same points.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use tiltscan_learner::background::{PlaneParams, remove_planes};
use tiltscan_learner::cloud::Cloud;
use tiltscan_learner::normals::{NormalParams, estimate};
use tiltscan_learner::segment::{SegmentParams, euclidean};
use tiltscan_learner::spin::{self, SpinKind, SpinParams};
use tiltscan_learner::{io, vocab};

/// CPU time of all threads of this process so far (Linux `schedstat`, nanoseconds): on a
/// shared machine wall time depends on the other jobs, CPU time much less.
fn cpu_time() -> Duration {
    let ns: u64 = std::fs::read_dir("/proc/self/task")
        .map(|tasks| {
            tasks
                .filter_map(|t| {
                    let text = std::fs::read_to_string(t.ok()?.path().join("schedstat")).ok()?;
                    text.split_whitespace().next()?.parse::<u64>().ok()
                })
                .sum()
        })
        .unwrap_or(0);
    Duration::from_nanos(ns)
}

/// Wall and CPU time of one measurement (each the median of its runs).
#[derive(Clone, Copy)]
struct Timing {
    wall: Duration,
    cpu: Duration,
}

/// The medians of `reps` timed runs of `f`.
fn time<T>(reps: usize, mut f: impl FnMut() -> T) -> (Timing, T) {
    let mut walls = Vec::with_capacity(reps);
    let mut cpus = Vec::with_capacity(reps);
    let mut last = None;
    for _ in 0..reps {
        let (t, c) = (Instant::now(), cpu_time());
        let out = f();
        walls.push(t.elapsed());
        cpus.push(cpu_time().saturating_sub(c));
        last = Some(out);
    }
    walls.sort();
    cpus.sort();
    (
        Timing {
            wall: walls[reps / 2],
            cpu: cpus[reps / 2],
        },
        last.unwrap(),
    )
}

fn row(stage: &str, points: usize, t: Timing, note: &str) {
    let (s, c) = (t.wall.as_secs_f64(), t.cpu.as_secs_f64());
    println!(
        "| {stage:<34} | {points:>9} | {:>10.1} | {:>12.0} | {:>10.1} | {:>12.0} | {note} |",
        s * 1e3,
        points as f64 / s,
        c * 1e3,
        points as f64 / c
    );
}

/// Peak resident set size of this process (Linux `VmHWM`), in MiB.
fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// One million points on 1,000 spheres (r = 0.3 m) and cubes (0.6 m), 1,000 points each (about
/// 3 cm apart, as an LMS291 at 0.25° sees them from 5–7 m), 1.5 m apart, 1 cm noise.
fn synthetic_corpus(seed: u64) -> Cloud {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut pts = Vec::with_capacity(1_000_000);
    for obj in 0..1000 {
        let c = [f64::from(obj % 40) * 1.5, f64::from(obj / 40) * 1.5, 0.5];
        for _ in 0..1_000 {
            let p = if obj % 2 == 0 {
                // Sphere of radius 0.3.
                let z: f64 = rng.random_range(-1.0..1.0);
                let t: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let r = (1.0 - z * z).sqrt();
                [0.3 * r * t.cos(), 0.3 * r * t.sin(), 0.3 * z]
            } else {
                // Surface of a 0.6 m cube.
                let face = rng.random_range(0..6usize);
                let (u, v): (f64, f64) = (rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3));
                let s = if face % 2 == 0 { 0.3 } else { -0.3 };
                match face / 2 {
                    0 => [s, u, v],
                    1 => [u, s, v],
                    _ => [u, v, s],
                }
            };
            pts.push([
                c[0] + p[0] + rng.random_range(-0.005..0.005),
                c[1] + p[1] + rng.random_range(-0.005..0.005),
                c[2] + p[2] + rng.random_range(-0.005..0.005),
            ]);
        }
    }
    Cloud::new(pts, [30.0, 18.0, 5.0]).unwrap()
}

fn export_for_peers(dir: &Path, cloud: &Cloud, normals: &[Option<[f64; 3]>]) {
    use pcd_rs::{DataKind, DynRecord, DynWriter, Field, Schema, ValueKind, WriterInit};
    std::fs::create_dir_all(dir).unwrap();
    let schema = Schema::from_iter([
        ("x", ValueKind::F32, 1),
        ("y", ValueKind::F32, 1),
        ("z", ValueKind::F32, 1),
    ]);
    let mut w: DynWriter<_> = WriterInit {
        width: cloud.len() as u64,
        height: 1,
        viewpoint: Default::default(),
        data_kind: DataKind::Binary,
        schema: Some(schema),
        version: None,
    }
    .create(dir.join("scan000.pcd"))
    .unwrap();
    for p in cloud.positions() {
        w.push(&DynRecord(
            p.iter().map(|&c| Field::F32(vec![c as f32])).collect(),
        ))
        .unwrap();
    }
    w.finish().unwrap();
    let text: String = normals
        .iter()
        .map(|n| match n {
            Some(n) => format!("{} {} {}\n", n[0], n[1], n[2]),
            None => "nan nan nan\n".to_string(),
        })
        .collect();
    std::fs::write(dir.join("normals.txt"), text).unwrap();
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let export = args
        .iter()
        .position(|a| a == "--export")
        .and_then(|i| args.get(i + 1))
        .map(PathBuf::from);
    // `--stages-only`: just the scan000 stages (for profiling).
    let stages_only = args.iter().any(|a| a == "--stages-only");
    if args.iter().any(|a| a == "--spin-only") {
        let reps = args
            .iter()
            .position(|a| a == "--reps")
            .and_then(|i| args.get(i + 1))
            .map_or(3, |r| r.parse().unwrap());
        spin_only(reps);
        return;
    }
    let threads = rayon::current_num_threads();
    println!("tiltscan-learn features benchmark, {threads} rayon threads, release build");
    println!();
    println!("| stage | points | median ms | points/s | CPU ms | points/CPU-s | notes |");
    println!("|---|---:|---:|---:|---:|---:|---|");
    if !stages_only {
        million_point_pipeline();
    }
    stages(export);
}

/// The million-point pipeline, first, so the peak RSS it prints is its own.
fn million_point_pipeline() {
    let (t, c) = (Instant::now(), cpu_time());
    let cloud = synthetic_corpus(1);
    let seg = euclidean(
        cloud.positions(),
        &SegmentParams::new(0.1, 100, 50_000).unwrap(),
    )
    .unwrap();
    let spin_params = SpinParams::new(SpinKind::Angles, 0.2, 3, 9).unwrap();
    let feats = spin::segment_words(
        &cloud,
        &seg.segments,
        &NormalParams::default(),
        &spin_params,
    )
    .unwrap();
    let corpus = vocab::build_corpus(9, &feats.words).unwrap();
    let pipeline = Timing {
        wall: t.elapsed(),
        cpu: cpu_time().saturating_sub(c),
    };
    let peak = peak_rss_mib();
    row(
        "features pipeline, synthetic 1M",
        cloud.len(),
        pipeline,
        &format!(
            "{} segments, {} words, {} distinct; peak RSS {}",
            seg.segments.len(),
            corpus.point_words.len(),
            corpus.vocabulary.len(),
            peak.map_or("n/a".to_string(), |m| format!("{m:.0} MiB")),
        ),
    );
}

fn scan000() -> Cloud {
    io::read(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/uos_3dtk_kurt3d/scan000.3d"))
        .unwrap()
        .cloud
}

/// Type 1 spin images alone on scan000, `reps` timed runs, and a checksum of the words.
fn spin_only(reps: usize) {
    use std::hash::{Hash, Hasher};
    let scan = scan000();
    let normals = estimate(&scan, &NormalParams::new(0.15).unwrap()).unwrap();
    let p = SpinParams::new(SpinKind::Counts, 0.2, 8, 9).unwrap();
    let (d, w) = time(reps, || {
        spin::words(scan.positions(), &normals.normals, &p).unwrap()
    });
    let mut h = std::collections::hash_map::DefaultHasher::new();
    w.hash(&mut h);
    println!(
        "spin images type 1, s = 0.2 m, 8 x 8: {:.1} ms wall, {:.1} ms CPU (medians of {reps}, \
         {} rayon threads), words checksum {:016x}",
        d.wall.as_secs_f64() * 1e3,
        d.cpu.as_secs_f64() * 1e3,
        rayon::current_num_threads(),
        h.finish()
    );
}

/// RANSAC, clustering, normals and spin images on scan000.
fn stages(export: Option<PathBuf>) {
    let scan = scan000();
    let n = scan.len();

    let (d, r) = time(5, || {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
        remove_planes(
            scan.positions(),
            &PlaneParams::new(1, 0.04, 1000).unwrap(),
            &mut rng,
        )
    });
    row(
        "RANSAC plane, 1000 iterations",
        n,
        d,
        &format!("{} inliers", r.planes[0].inliers),
    );
    let (d, s) = time(5, || {
        euclidean(
            scan.positions(),
            &SegmentParams::new(0.10, 1, usize::MAX).unwrap(),
        )
        .unwrap()
    });
    row(
        "single-linkage clustering, gap 0.10",
        n,
        d,
        &format!("{} clusters", s.segments.len()),
    );
    let (d, normals) = time(5, || {
        estimate(&scan, &NormalParams::new(0.15).unwrap()).unwrap()
    });
    row(
        "normals, r = 0.15 m, all neighbours",
        n,
        d,
        &format!("{} without normal", normals.too_few + normals.degenerate),
    );
    for (kind, name) in [(SpinKind::Counts, "type 1"), (SpinKind::Angles, "type 2")] {
        let p = SpinParams::new(kind, 0.2, 8, 9).unwrap();
        let (d, w) = time(3, || {
            spin::words(scan.positions(), &normals.normals, &p).unwrap()
        });
        let words = w.iter().filter(|w| w.is_some()).count();
        row(
            &format!("spin images {name}, s = 0.2 m, 8 x 8"),
            n,
            d,
            &format!("{words} words"),
        );
    }
    if let Some(dir) = export {
        export_for_peers(&dir, &scan, &normals.normals);
        println!();
        println!("wrote {}/scan000.pcd and normals.txt", dir.display());
    }
}
