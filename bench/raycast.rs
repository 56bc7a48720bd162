//! Ray-caster throughput in samples per second per core on the u128
//! reference scene (512^2, 10 samples per cell crossing, yt's `vr` transfer
//! function, no ghost zones, depth-normalised path lengths: the yt peer's
//! settings). Runs the same render on 1 thread and on all threads (the
//! sequential twin), and prints the figures with the machine and revision.
//!
//! `cargo bench --bench raycast` (needs ../shared/reference).

use brickcast::camera::{Lens, PixelRect};
use brickcast::kdtree::{self, KdTree};
use brickcast::raycast::{self, PathUnit, RenderOptions};
use brickcast::settings::CameraSettings;
use brickcast::transfer::ColorTransferFunction;
use brickcast::volume::{Contents, Scaling, Volume, VolumeOptions};
use glam::DVec3;
use std::time::Instant;

fn main() {
    let shared =
        std::env::var("BRICKCAST_SHARED").unwrap_or_else(|_| format!("{}/../shared", env!("CARGO_MANIFEST_DIR")));
    // BENCH_DATA: another dataset (the projection figures; the render's
    // transfer function is u128's).
    let data = std::env::var("BENCH_DATA").unwrap_or_else(|_| format!("{shared}/reference/data/u128.h5"));
    let params = format!("{shared}/reference/yt/u128_vr_rgba_params.json");
    if !std::path::Path::new(&data).exists() {
        eprintln!("SKIPPED: {data} not found");
        return;
    }
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&params).unwrap()).unwrap();
    let tf = ColorTransferFunction::from_json(&v, false).unwrap();
    let ds = brickcast::data::open(&data).unwrap();
    // BENCH_PROJ_ONLY: the projection figures alone.
    if std::env::var("BENCH_PROJ_ONLY").is_ok() {
        let pool1 = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        project_bench(&ds, &pool1);
        return;
    }
    let n = 512;
    let cam = yt_view(&ds, n);
    // BENCH_BRICK: the render's largest brick edge (default: the CLI's).
    let brick: i64 =
        std::env::var("BENCH_BRICK").ok().and_then(|v| v.parse().ok()).unwrap_or(brickcast::budget::BRICK_SIZE);
    let tree = KdTree::build(&ds.hierarchy, kdtree::domain_fine(&ds.hierarchy), brick);
    let t = Instant::now();
    let vol = Volume::build(
        &ds,
        tree,
        VolumeOptions {
            field: "density".into(),
            scaling: Scaling::Log10,
            ghost_zones: false,
            contents: Contents { vertices: true, cells: false, stats: false },
        },
    )
    .unwrap();
    let build_s = t.elapsed().as_secs_f64();
    let rect = PixelRect::full(n, n);
    let ns: usize = std::env::var("BENCH_NS").ok().and_then(|v| v.parse().ok()).unwrap_or(10);
    let t = Instant::now();
    let pool1 = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let samples = pool1.install(|| raycast::count_crossings(&vol, &cam, rect)) * ns as u64;
    let march_s = t.elapsed().as_secs_f64();
    let lookup = tf.lookup();
    let opts = RenderOptions {
        simd: raycast::SimdChoice::from_env().unwrap().resolve(),
        // BENCH_RENDER_PACKETS=0: ray by ray (the packets' side-by-side).
        packets: std::env::var("BENCH_RENDER_PACKETS").map(|v| v != "0").unwrap_or(true),
        ..RenderOptions::new(ns, PathUnit::Depth)
    };
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let rev = std::process::Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    println!("brickcast raycast bench: u128 512^2, bricks of {brick}, {ns} samples/crossing, {samples} samples, git {rev}, {cores} cores, {} kernel{}, brick build {build_s:.3} s, traversal alone (1 thread) {march_s:.3} s", raycast::kernel_name(&opts), if opts.packets { "" } else { " (ray by ray)" });
    let mut per_core = Vec::new();
    let only1 = std::env::var("BENCH_ONE").is_ok();
    for threads in [1, cores] {
        if only1 && threads > 1 {
            break;
        }
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let mut best = f64::INFINITY;
        let mut best_cpu = f64::INFINITY;
        for _ in 0..if only1 { 1 } else { 3 } {
            let (t, c) = (Instant::now(), cpu_seconds());
            let img = pool.install(|| raycast::render(&vol, &cam as &dyn Lens, &lookup, &opts, rect).unwrap());
            best = best.min(t.elapsed().as_secs_f64());
            best_cpu = best_cpu.min(cpu_seconds() - c);
            std::hint::black_box(img);
        }
        let rate = samples as f64 / best;
        per_core.push(rate / threads as f64);
        // CPU time is what a busy machine disturbs least: cycles per sample
        // at the nominal clock.
        let ghz = nominal_ghz();
        println!(
            "threads {threads}: {best:.3} s wall, {best_cpu:.3} s CPU, {:.1} M samples/s, {:.1} M samples/s per core (wall), {:.1} per CPU-second, {:.2} cycles/sample at {ghz:.2} GHz",
            rate / 1e6,
            rate / 1e6 / threads as f64,
            samples as f64 / best_cpu / 1e6,
            best_cpu * ghz * 1e9 / samples as f64
        );
    }
    // The same view through a perspective lens (eye 1.5 from the centre,
    // fov taking in the same width): time per sample, one thread, against
    // the plane-parallel figure above (issue 7: perspective should cost
    // about what plane-parallel costs for the same samples).
    let pcam = CameraSettings {
        lens: brickcast::settings::LensKind::Perspective,
        center: Some(DVec3::splat(0.5)),
        position: Some(DVec3::splat(0.5) - 1.5 * DVec3::ONE.normalize()),
        fov: Some(2.0 * (0.5f64 / 1.5).atan().to_degrees()),
        resolution: (n, n),
        ..Default::default()
    }
    .resolve(&ds.hierarchy)
    .unwrap();
    let psamples = pool1.install(|| raycast::count_crossings(&vol, &pcam, rect)) * ns as u64;
    let popts = RenderOptions { path_unit: PathUnit::Code, ..opts.clone() };
    let mut pbest = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        let img = pool1.install(|| raycast::render(&vol, &pcam as &dyn Lens, &lookup, &popts, rect).unwrap());
        pbest = pbest.min(t.elapsed().as_secs_f64());
        std::hint::black_box(img);
    }
    let prate = psamples as f64 / pbest;
    println!(
        "perspective, same view (eye 1.5 away), 1 thread: {psamples} samples, {pbest:.3} s, {:.1} M samples/s per core: {:.2}x the plane-parallel rate",
        prate / 1e6,
        prate / per_core[0]
    );
    println!("yt 4.4.3 on this machine class: ~46 M samples/s per core (../shared/reference/yt-harness/TIMINGS.md); ratio (1 thread) {:.1}x", per_core[0] / 46e6);
    // BENCH_RENDER_ONLY: skip the projection figures.
    if std::env::var("BENCH_RENDER_ONLY").is_err() {
        project_bench(&ds, &pool1);
    }
}

/// The exact projection of density (the compare_yt scene at
/// `BENCH_PROJ_N`², default 2048, 1 thread): the cell-by-cell walk, the
/// slab walk and the brick-by-brick packets of rays, run side by side, in
/// cycles per cell crossing.
fn project_bench(ds: &brickcast::amr::Dataset, pool1: &rayon::ThreadPool) {
    use brickcast::raycast::Walk;
    let simd = raycast::SimdChoice::from_env().unwrap().resolve();
    let n: usize = std::env::var("BENCH_PROJ_N").ok().and_then(|v| v.parse().ok()).unwrap_or(2048);
    if n == 0 {
        return;
    }
    let cam = yt_view(ds, n);
    let brick: i64 = std::env::var("BENCH_PROJ_BRICK")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(brickcast::budget::PROJECT_BRICK_SIZE);
    let tree = KdTree::build(&ds.hierarchy, kdtree::domain_fine(&ds.hierarchy), brick);
    let vol = Volume::build(
        ds,
        tree,
        VolumeOptions {
            field: "density".into(),
            scaling: Scaling::Linear,
            ghost_zones: false,
            contents: Contents { vertices: false, cells: true, stats: true },
        },
    )
    .unwrap();
    let rect = PixelRect::full(n, n);
    let crossings = pool1.install(|| raycast::count_crossings(&vol, &cam, rect));
    let ghz = nominal_ghz();
    let mut cpu = Vec::new();
    let mut imgs = Vec::new();
    let walks = match std::env::var("BENCH_PROJ_WALK").as_deref() {
        Ok("slabs") => vec![Walk::Slabs],
        Ok("packets") => vec![Walk::Packets],
        _ => vec![Walk::Cells, Walk::Slabs, Walk::Packets],
    };
    for &walk in &walks {
        let mut best = f64::INFINITY;
        let mut img = Vec::new();
        for _ in 0..3 {
            let c = cpu_seconds();
            img = pool1.install(|| raycast::project_cells_walk(&vol, None, &cam, rect, walk, simd));
            best = best.min(cpu_seconds() - c);
        }
        println!(
            "projection {n}^2, bricks of {brick}, 1 thread, {walk:?} walk: {best:.3} s CPU, {crossings} crossings, {:.2} cycles/crossing at {ghz:.2} GHz",
            best * ghz * 1e9 / crossings as f64
        );
        cpu.push(best);
        imgs.push(img);
    }
    // The default walk on all cores: wall time against one thread's, and
    // the image bit for bit.
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    if cores > 1 {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(cores).build().unwrap();
        let walk = *walks.last().unwrap();
        let wall = |pool: &rayon::ThreadPool| {
            let mut best = f64::INFINITY;
            let mut img = Vec::new();
            for _ in 0..3 {
                let t = Instant::now();
                img = pool.install(|| raycast::project_cells_walk(&vol, None, &cam, rect, walk, simd));
                best = best.min(t.elapsed().as_secs_f64());
            }
            (best, img)
        };
        let ((w1, i1), (wn, i_n)) = (wall(pool1), wall(&pool));
        println!(
            "projection {n}^2, {walk:?} walk: 1 thread {w1:.3} s wall, {cores} threads {wn:.3} s wall ({:.2}x); images bit-identical: {}",
            w1 / wn,
            i1 == i_n
        );
    }
    if imgs.len() < 2 {
        return;
    }
    let peak = imgs[0].iter().map(|p| p[0].abs()).fold(0.0, f64::max);
    for (k, walk) in walks.iter().enumerate().skip(1) {
        let diff = imgs[0].iter().zip(&imgs[k]).map(|(a, b)| (a[0] - b[0]).abs()).fold(0.0, f64::max);
        println!(
            "projection: {walk:?} walk {:.2}x the cell walk's speed; max |difference| / peak {:.1e}",
            cpu[0] / cpu[k],
            diff / peak
        );
    }
}

/// The yt harness's view at `n`^2: centre 0.5, normal (1, 1, 1), north z,
/// width and depth 1 (yt spaces pixels by W/(N-1): our width is W N/(N-1)).
fn yt_view(ds: &brickcast::amr::Dataset, n: usize) -> brickcast::camera::Camera {
    let w = n as f64 / (n - 1) as f64;
    CameraSettings {
        center: Some(DVec3::splat(0.5)),
        normal: DVec3::ONE,
        north: DVec3::Z,
        width: Some((w, w)),
        depth: Some(1.0),
        resolution: (n, n),
        ..Default::default()
    }
    .resolve(&ds.hierarchy)
    .unwrap()
}

/// User + system CPU seconds of this process (all threads).
fn cpu_seconds() -> f64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(u.ru_utime) + tv(u.ru_stime)
}

/// The CPU's clock from /proc/cpuinfo (GHz; 0 when unknown).
fn nominal_ghz() -> f64 {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines().find_map(|l| {
                l.strip_prefix("cpu MHz")
                    .and_then(|v| v.trim_start_matches([' ', '\t', ':']).trim().parse::<f64>().ok())
            })
        })
        .unwrap_or(0.0)
        / 1000.0
}
