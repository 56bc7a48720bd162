//! The library API: a scene prepared once serves any transfer function,
//! lens and light with no read and no rebuild; only a new field (or
//! scaling) builds, and only its bricks; two scenes render side by side in
//! one process; the CLI's render is a client of the same API; and the
//! example program in docs/examples runs.

use crate::common::*;
use brickcast::comm::SingleComm;
use brickcast::scene::{FieldRequest, FrameOptions, PrepareOptions, ProjectRequest, Scene};
use brickcast::settings::{CameraSettings, LensKind, LightSettings};
use brickcast::telemetry::os_bytes_read;
use brickcast::transfer::TransferFunction;
use brickcast::volume::Scaling;
use brickcast::Dataset;
use glam::DVec3;
use std::sync::Arc;

const ENZO: &str = "data/enzo_tiny_cosmology_DD0018/DD0018/DD0018";

/// Run this test alone in a fresh process of the test binary (so that
/// `/proc/self/io` counts only its own reads), unless it is that process.
/// Returns true in the parent, which then has nothing left to do.
fn in_child(name: &str) -> bool {
    if std::env::var_os("BRICKCAST_LIBRARY_CHILD").is_some() {
        return false;
    }
    let mut c = std::process::Command::new(std::env::current_exe().unwrap());
    c.args([name, "--exact", "--nocapture", "--test-threads=1"]).env("BRICKCAST_LIBRARY_CHILD", "1");
    let out = output_bounded(c, 300.0);
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{name} failed in its own process:\n{text}");
    assert!(text.contains("1 passed"), "{name} did not run in its own process:\n{text}");
    true
}

fn rgba_bits(f: &brickcast::frame::Frame) -> Vec<u32> {
    f.rgba().expect("rank 0 holds the image").iter().map(|x| x.to_bits()).collect()
}

#[test]
fn a_second_render_reads_nothing_and_only_a_new_field_builds() {
    if in_child("library::a_second_render_reads_nothing_and_only_a_new_field_builds") {
        return;
    }
    let Some(path) = shared_path(ENZO) else {
        note_skip("library: the Enzo dataset is missing");
        return;
    };
    let ds = Arc::new(Dataset::open(path.to_str().unwrap()).unwrap());
    let comm = SingleComm;
    let os0 = os_bytes_read();
    let mut scene = Scene::prepare(ds.clone(), &["Density"], &comm, PrepareOptions::default()).unwrap();
    let prepared = os_bytes_read() - os0;
    let ours = scene.telemetry().bytes_read;
    assert!(ours > 100_000, "the preparation read {ours} bytes of field data");
    assert!(prepared >= ours, "the OS delivered {prepared} bytes for {ours} read");
    assert_eq!(scene.telemetry().builds, 1);
    let plane = CameraSettings { resolution: (96, 96), ..Default::default() }.resolve(&ds.hierarchy).unwrap();
    let persp = CameraSettings { lens: LensKind::Perspective, resolution: (96, 96), ..Default::default() }
        .resolve(&ds.hierarchy)
        .unwrap();
    let opts = FrameOptions::default();
    let first = scene.render(&plane, &TransferFunction::default(), &opts).unwrap();
    // Another transfer function, other bounds, another lens, a light and
    // grey opacity: nothing read, nothing built.
    let e = scene.extrema("Density").unwrap();
    let (lo, hi) = e.range(Scaling::Log10);
    let tf = TransferFunction::Color {
        field: None,
        scaling: None,
        spec: Some("layers n=4 w=0.01 cmap=viridis".into()),
        bounds: Some((lo + 0.3 * (hi - lo), hi)),
        grey_opacity: true,
    };
    let lit = FrameOptions {
        light: Some(LightSettings { dir: DVec3::new(1.0, 1.0, 1.0), rgb: [1.0; 3], yt: false }),
        ..opts.clone()
    };
    let os1 = os_bytes_read();
    let second = scene.render(&persp, &tf, &lit).unwrap();
    let os = os_bytes_read() - os1;
    assert_eq!(second.telemetry.bytes_read, 0, "the second render read field data");
    // /proc/self/io itself is read twice (a few hundred bytes each).
    assert!(os < 8192, "the OS delivered {os} bytes during the second render");
    assert!(second.telemetry.phases.iter().all(|p| p.0 != "read+build"), "{:?}", second.telemetry.phases);
    assert_eq!(scene.telemetry().builds, 1, "a new transfer function rebuilt the bricks");
    assert_eq!(scene.telemetry().bytes_read, ours);
    assert_ne!(rgba_bits(&first), rgba_bits(&second), "the second render is the first again");
    let t = second.transmittance().unwrap();
    assert!(t.iter().all(|&x| (0.0..=1.0).contains(&x)) && t.iter().any(|&x| x < 0.99), "grey transmittance");
    // The same field in the other scaling builds again, from a new read of
    // that field alone.
    scene.add_fields(&[FieldRequest::scaled("Density", Scaling::Linear)]).unwrap();
    assert_eq!(scene.telemetry().builds, 2);
    let again = scene.telemetry().bytes_read - ours;
    assert!(again > 0 && again <= ours, "the linear density read {again} bytes (the log10 one {ours})");
    // Asking again for what the scene holds builds nothing.
    scene.add_fields(&[FieldRequest::scaled("Density", Scaling::Linear), FieldRequest::new("Density")]).unwrap();
    assert_eq!(scene.telemetry().builds, 2);
    // A projection of the cells: built once, then projected from any view.
    let req = ProjectRequest::new("Density");
    scene.add_fields(&req.fields()).unwrap();
    assert_eq!(scene.telemetry().builds, 3);
    let before = scene.telemetry().bytes_read;
    let p1 = scene.project(&plane, &req, &opts).unwrap();
    let p2 = scene.project(&persp, &req, &opts).unwrap();
    assert_eq!(scene.telemetry().bytes_read, before);
    assert_eq!(p1.telemetry.bytes_read + p2.telemetry.bytes_read, 0);
    assert!(p1.values().unwrap().data.iter().any(|&v| v > 0.0));
    assert_eq!(scene.telemetry().builds, 3);
}

#[test]
fn the_cli_render_is_the_library_render() {
    // `brickcast render` (commands::render) against Scene::render of the
    // same settings: the same bits.
    let cam = camera(DVec3::new(1.0, 0.3, 0.2), DVec3::Z, (1.0, 1.0), 1.0, 80, 64);
    let mut s = render_settings("demo", cam.clone());
    s.tf = Some("layers n=5 w=0.003 cmap=plasma".into());
    let cli = render(&s);
    let ds = Arc::new(Dataset::open("demo").unwrap());
    let comm = SingleComm;
    let opts = PrepareOptions::from(&s.data);
    let scene = Scene::prepare(ds.clone(), &[FieldRequest::new("density")], &comm, opts).unwrap();
    let tf = s.transfer_function("density").unwrap();
    let f = scene.render(&cam.resolve(&ds.hierarchy).unwrap(), &tf, &s.frame_options()).unwrap();
    let lib = f.image().unwrap();
    assert_eq!((lib.width, lib.height), (cli.width, cli.height));
    assert!(lib.data.iter().any(|&v| v > 0.0), "an empty image compares nothing");
    assert!(lib.data.iter().zip(&cli.data).all(|(a, b)| a.to_bits() == b.to_bits()), "library != CLI");
}

#[test]
fn two_scenes_render_side_by_side_as_they_do_alone() {
    // Two scenes in one process (different field, transfer function, lens
    // and view), rendered at the same time from two threads: each render's
    // image and its own kernel counts equal its solo render's, bit for bit
    // and count for count. Process-wide state on the render path shows in
    // one or the other: counters shared between the renders (the old
    // KERNEL_COUNTS, reset by a render and read back at its end) mix the
    // two scenes' counts though every image is right.
    use brickcast::raycast::KernelCounts;
    use std::time::Instant;
    type Renders = Vec<(Vec<u32>, KernelCounts, (Instant, Instant))>;
    const RENDERS: usize = 6;
    let job = |which: usize, start: Option<&std::sync::Barrier>| -> Renders {
        let ds = Arc::new(Dataset::open("demo").unwrap());
        let comm = SingleComm;
        let (field, tf, lens, normal) = if which == 0 {
            ("density", TransferFunction::default(), LensKind::PlaneParallel, DVec3::new(0.3, 1.0, 0.5))
        } else {
            let tf = TransferFunction::color("layers n=3 w=0.01 cmap=magma");
            ("temperature", tf, LensKind::Perspective, DVec3::new(1.0, -0.4, 0.2))
        };
        let scene = Scene::prepare(ds.clone(), &[field], &comm, PrepareOptions::default()).unwrap();
        let cam =
            CameraSettings { lens, resolution: (72, 60), normal, ..Default::default() }.resolve(&ds.hierarchy).unwrap();
        // Both threads start rendering together, once both are prepared.
        if let Some(b) = start {
            b.wait();
        }
        (0..RENDERS)
            .map(|_| {
                let t0 = Instant::now();
                let f = scene.render(&cam, &tf, &FrameOptions::default()).unwrap();
                (rgba_bits(&f), f.telemetry.kernel, (t0, Instant::now()))
            })
            .collect()
    };
    let solo = [job(0, None), job(1, None)];
    assert_ne!(solo[0][0].0, solo[1][0].0, "the two scenes render the same image");
    assert_ne!(solo[0][0].1, solo[1][0].1, "the two scenes' counts cannot tell them apart");
    for (w, s) in solo.iter().enumerate() {
        assert!(s[0].1.sampled > 0, "scene {w} sampled nothing: {:?}", s[0].1);
        for r in s {
            assert!(r.0 == s[0].0 && r.1 == s[0].1, "scene {w}'s solo renders differ from each other");
        }
    }
    // A comparison of renders that never ran at the same time says
    // nothing: on a loaded machine one thread may run alone, so try again.
    for attempt in 1..=5 {
        let start = std::sync::Barrier::new(2);
        let both: Vec<Renders> = std::thread::scope(|sc| {
            let (job, start) = (&job, &start);
            let hs: Vec<_> = (0..2).map(|w| sc.spawn(move || job(w, Some(start)))).collect();
            hs.into_iter().map(|h| h.join().unwrap()).collect()
        });
        for (w, renders) in both.iter().enumerate() {
            for (i, r) in renders.iter().enumerate() {
                assert!(
                    r.0 == solo[w][0].0,
                    "scene {w}, render {i}, beside scene {}: the image differs from its solo render",
                    1 - w
                );
                assert_eq!(
                    r.1,
                    solo[w][0].1,
                    "scene {w}, render {i}, beside scene {}: the kernel counts differ from its solo render's",
                    1 - w
                );
            }
        }
        let overlapped = both[0].iter().any(|a| both[1].iter().any(|b| a.2 .0 < b.2 .1 && b.2 .0 < a.2 .1));
        if overlapped {
            return;
        }
        eprintln!("attempt {attempt}: the two threads' renders did not overlap; again");
    }
    panic!("in 5 attempts the two threads never rendered at the same time: nothing was compared side by side");
}

#[test]
fn only_rank_0_holds_an_untiled_frame() {
    // Frame::on_this_rank, which a front end asks to hand rank 0 the image
    // and the other ranks None: at two ranks (threads), an untiled render
    // or projection is on rank 0 only; a tiled one on no rank (bands, or a
    // file on rank 0).
    let ds = Arc::new(Dataset::open("demo").unwrap());
    let cam = CameraSettings { resolution: (40, 32), ..Default::default() }.resolve(&ds.hierarchy).unwrap();
    let req = ProjectRequest::new("density");
    let held = |f: &brickcast::frame::Frame| (f.on_this_rank(), f.image().is_some() || f.values().is_some());
    let per_rank = brickcast::comm::LocalComm::run(2, |comm| {
        let mut fields = vec![FieldRequest::new("density")];
        fields.extend(req.fields());
        let scene = Scene::prepare(ds.clone(), &fields, comm, PrepareOptions::default()).unwrap();
        let untiled = FrameOptions::default();
        let tiled = FrameOptions { tile_size: 16, ..FrameOptions::default() };
        let tf = TransferFunction::default();
        [
            held(&scene.render(&cam, &tf, &untiled).unwrap()),
            held(&scene.render(&cam, &tf, &tiled).unwrap()),
            held(&scene.project(&cam, &req, &untiled).unwrap()),
            held(&scene.project(&cam, &req, &tiled).unwrap()),
        ]
    });
    let what = ["an untiled render", "a tiled render", "an untiled projection", "a tiled projection"];
    for (i, w) in what.iter().enumerate() {
        let on_0 = i % 2 == 0;
        assert_eq!(per_rank[0][i], (on_0, on_0), "{w} on rank 0: (on_this_rank, holds pixels)");
        assert_eq!(per_rank[1][i], (false, false), "{w} on rank 1: (on_this_rank, holds pixels)");
    }
    // One process is rank 0.
    let scene = Scene::prepare(ds.clone(), &["density"], &SingleComm, PrepareOptions::default()).unwrap();
    assert!(scene.render(&cam, &TransferFunction::default(), &FrameOptions::default()).unwrap().on_this_rank());
}

#[test]
fn the_library_example_runs_and_reads_nothing_after_preparing() {
    // The example of docs/examples/library.rs, built by `cargo test`.
    let exe = std::env::current_exe().unwrap();
    let example = exe.parent().unwrap().parent().unwrap().join("examples").join("library");
    assert!(example.is_file(), "{} was not built (cargo test builds the examples)", example.display());
    let dir = tempfile::tempdir().unwrap();
    let mut c = std::process::Command::new(&example);
    c.arg(dir.path());
    let out = output_bounded(c, 120.0);
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    let reads: Vec<&str> = text.lines().filter(|l| l.contains(": read ")).collect();
    assert_eq!(reads.len(), 6, "{text}");
    for l in &reads {
        assert!(l.contains("read 0 bytes (dataset)"), "{l}");
    }
    assert!(text.contains("builds: 1"), "{text}");
    let mut images = Vec::new();
    for lens in ["plane", "perspective"] {
        for tf in ["default", "layers", "colormap"] {
            let p = dir.path().join(format!("library-{lens}-{tf}.png"));
            let img = image::open(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display())).to_rgb8();
            assert_eq!(img.dimensions(), (256, 256));
            assert!(img.pixels().any(|p| p.0 != [0, 0, 0]), "{} is black", p.display());
            images.push(img.into_raw());
        }
    }
    for i in 0..images.len() {
        for j in 0..i {
            assert_ne!(images[i], images[j], "two of the six images are the same");
        }
    }
}
