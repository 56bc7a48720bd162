//! Issue 23's probe findings, one test each (the defect's number in the
//! issue in the test's comment): wrong data, lost files, crashes, unclear
//! results. Each failed before its fix (docs/validation.md, "Probe
//! regressions").

use crate::common::*;
use brickcast::comm::SingleComm;
use brickcast::commands;
use brickcast::settings::CameraSettings;
use glam::DVec3;
use std::path::{Path, PathBuf};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_brickcast")
}

/// Run brickcast in `dir` (one process) with a time limit.
fn run_in(dir: &Path, args: &[&str], limit_s: f64) -> Bounded {
    let mut c = brickcast_cmd(0, args);
    c.current_dir(dir);
    run_bounded(c, limit_s)
}

fn ok_in(dir: &Path, args: &[&str]) -> Bounded {
    let r = run_in(dir, args, 120.0);
    assert_eq!(r.code, Some(0), "brickcast {}: {}", args.join(" "), r.stderr);
    r
}

/// The error lines of a run.
fn errors(r: &Bounded) -> Vec<String> {
    r.stderr.lines().filter(|l| l.starts_with("error")).map(str::to_string).collect()
}

/// A failed run: exit `code`, exactly one error line, containing `needle`.
fn refused_with(r: &Bounded, code: i32, needle: &str, what: &str) {
    assert_eq!(r.code, Some(code), "{what}: exit {:?}: {}", r.code, r.stderr);
    assert!(!r.stderr.contains("panicked"), "{what}: {}", r.stderr);
    let e = errors(r);
    assert_eq!(e.len(), 1, "{what}: one error line, got {e:?}");
    assert!(e[0].contains(needle), "{what}: the error should say '{needle}': {}", e[0]);
}

/// (name, bytes) of every file in `dir`, sorted.
fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter(|e| e.path().is_file())
        .map(|e| (e.file_name().to_string_lossy().to_string(), std::fs::read(e.path()).unwrap()))
        .collect();
    v.sort();
    v
}

fn pixels(p: &Path) -> Vec<u8> {
    image::open(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())).to_rgba8().into_raw()
}

// ---------------------------------------------------------------- wrong data

/// #1: `--max-level L` equals a render of the levels <= L alone, on every
/// shared AMR dataset. The test builds the truncated hierarchy itself: a
/// grid-patch file of the grids of levels <= L, each read from the full
/// dataset by the frontend, then renders both the same way.
#[test]
fn max_level_equals_the_levels_below_it_rendered_alone() {
    let dir = tempfile::tempdir().unwrap();
    let mut compared = 0;
    for rel in RENDERABLE_3D.iter().filter(|r| !r.ends_with("u128.h5")) {
        let Some(path) = shared_path(rel) else { continue };
        let spec = path.to_str().unwrap().to_string();
        let ds = brickcast::data::open(&spec).unwrap();
        let h = &ds.hierarchy;
        let field = h.fields[0].clone();
        for level in 0..h.max_level() {
            let grids: Vec<GridPatch> = h
                .grids
                .iter()
                .filter(|g| g.level <= level)
                .map(|g| GridPatch {
                    level: g.level as i64,
                    left: g.left_edge.to_array(),
                    right: g.right_edge.to_array(),
                    dims: g.dims(),
                    values: vec![ds.source.read_box(g, &field, &g.cells).unwrap()],
                })
                .collect();
            let file = dir.path().join(format!("trunc{compared}.h5"));
            let domain = (h.domain_left.to_array(), h.domain_right.to_array());
            write_grids(&file, domain, h.root_dims, &[field.as_str()], &grids);
            let cam = CameraSettings {
                normal: DVec3::new(1.0, 0.7, 0.4),
                north: DVec3::Z,
                resolution: (40, 36),
                ..Default::default()
            };
            // Bounds from the values themselves: a level can be constant.
            let (lo, hi) = grids
                .iter()
                .flat_map(|g| g.values[0].iter())
                .filter(|v| **v > 0.0)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v.log10()), b.max(v.log10())));
            let bounds = if hi > lo { (lo, hi) } else { (lo - 0.5, lo + 0.5) };
            let mut a = render_settings(&spec, cam.clone());
            a.data.max_level = Some(level);
            a.data.field = Some(field.clone());
            a.bounds = Some(bounds);
            let mut b = render_settings(file.to_str().unwrap(), cam.clone());
            b.data.field = Some(field.clone());
            b.bounds = Some(bounds);
            let ia = render(&a);
            let ib = render(&b);
            let to64 = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
            let what = format!("{rel} --max-level {level}");
            let shape = |i: &brickcast::image::RgbaImage| vec![i.height, i.width, 4];
            assert_same_image(&what, &shape(&ia), &to64(&ia.data), &shape(&ib), &to64(&ib.data), 1e-6);
            // And the levels above matter here, so the check can fail.
            let mut full = render_settings(&spec, cam);
            full.data.field = Some(field.clone());
            full.bounds = Some(bounds);
            let ifull = render(&full);
            assert_ne!(ifull.data, ia.data, "{what}: the finer levels change nothing, so this compares nothing");
            compared += 1;
        }
    }
    eprintln!("max_level: {compared} (dataset, level) pairs compared");
    if require_shared() {
        assert!(compared >= 15, "every AMR dataset's levels: only {compared} compared");
    }
}

/// #2: `tf`'s quantiles describe the data whatever the bounds: bounds far
/// wider than the data give the same quantiles as none, and bounds holding
/// no data say so.
#[test]
fn tf_quantiles_lie_in_the_data_whatever_the_bounds() {
    use brickcast::settings::TfSettings;
    let quantiles = |summary: &str| -> (f64, f64) {
        let at = summary.find("lies in [").expect("a quantile line") + "lies in [".len();
        let rest = &summary[at..];
        let end = rest.find(']').unwrap();
        let (a, b) = rest[..end].split_once(", ").unwrap();
        (a.parse().unwrap(), b.parse().unwrap())
    };
    let settings = |bounds: Option<(f64, f64)>| TfSettings {
        data: data_settings("demo"),
        scaling: None,
        bounds,
        tf: None,
        grey_opacity: false,
        bins: 128,
        weight: brickcast::tfhelper::Weight::Volume,
        output: None,
        csv: None,
    };
    let plain = commands::tf_helper(&SingleComm, &settings(None)).unwrap();
    let wide = commands::tf_helper(&SingleComm, &settings(Some((-1e20, 1e20)))).unwrap();
    let (lo, hi, pos) = plain.extrema;
    let (llo, lhi) = (pos.log10(), hi.log10());
    assert!(lo > 0.0 && lhi > llo);
    let (q0, q1) = quantiles(&plain.summary);
    let (w0, w1) = quantiles(&wide.summary);
    assert!(llo <= q0 && q0 < q1 && q1 <= lhi, "quantiles [{q0}, {q1}] outside the data [{llo}, {lhi}]");
    assert_eq!((w0, w1), (q0, q1), "wide bounds changed the quantiles: {}", wide.summary);
    // The 99.8 % range is narrower than the data's: the quantiles are not
    // the extrema restated.
    assert!(q1 < lhi - 0.1 * (lhi - llo), "q1 {q1}, data up to {lhi}");
    let none = commands::tf_helper(&SingleComm, &settings(Some((10.0, 20.0)))).unwrap();
    assert!(none.summary.contains("no cell value lies in --bounds 10,20"), "{}", none.summary);
    assert!(!none.summary.contains("[1, 1]") && !none.summary.contains("lies in [20"), "{}", none.summary);
}

// ---------------------------------------------------------------- lost files

/// #3 and #5: replaying a `--metadata` sidecar never writes the earlier
/// run's outputs; the README's round trip runs (render and project); a
/// TOML scene's outputs are dropped by `--no-scene-outputs`, and
/// `--dump-scene` beside a scene with outputs only dumps.
#[test]
fn scene_replays_write_only_the_outputs_they_name() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    let small = ["--resolution", "40"];
    ok_in(p, &[&["render", "demo", "-o", "a.png", "--exr", "a.exr", "--metadata", "a.json"][..], &small].concat());
    let before = files(p);
    // The README's round trip: the same image again.
    ok_in(p, &["render", "--scene", "a.json", "-o", "again.png"]);
    assert_eq!(pixels(&p.join("again.png")), pixels(&p.join("a.png")), "the replay is the same image");
    // Another view beside the sidecar: a.exr (never named) stays as it was.
    ok_in(p, &["render", "--scene", "a.json", "--normal", "1,0,0", "-o", "b.png", "--metadata", "b.json"]);
    let after = files(p);
    for (name, bytes) in &before {
        let now = after.iter().find(|(n, _)| n == name).unwrap_or_else(|| panic!("{name} went"));
        assert_eq!(&now.1, bytes, "{name} was rewritten by a replay that never named it");
    }
    let names: Vec<&str> = after.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["a.exr", "a.json", "a.png", "again.png", "b.json", "b.png"]);
    assert_ne!(pixels(&p.join("b.png")), pixels(&p.join("a.png")), "--normal beside the sidecar was applied");
    // The project round trip.
    ok_in(p, &["project", "demo", "--resolution", "40", "-o", "p.png", "--metadata", "p.json"]);
    ok_in(p, &["project", "--scene", "p.json", "-o", "pagain.png"]);
    assert_eq!(pixels(&p.join("pagain.png")), pixels(&p.join("p.png")));
    // A sidecar's message names the embedded scene's line as such.
    let bad = serde_json::json!({"scene": "[camera]\nnormal = [1, 1, 1]\nfovv = 3\n"}).to_string();
    std::fs::write(p.join("bad.json"), bad).unwrap();
    let r = run_in(p, &["render", "--scene", "bad.json", "-o", "x.png"], 30.0);
    assert!(r.stderr.contains("(its \"scene\" entry, line 3)"), "{}", r.stderr);
    // TOML scenes: outputs written by a run, dropped by --no-scene-outputs,
    // only dumped beside --dump-scene.
    ok_in(p, &[&["render", "demo", "-o", "s.png", "--raw", "s.npy", "--dump-scene", "s.toml"][..], &small].concat());
    let s_png = std::fs::read(p.join("s.png")).unwrap();
    let s_npy = std::fs::read(p.join("s.npy")).unwrap();
    let r = ok_in(p, &["render", "--scene", "s.toml", "--normal", "0,1,0", "--dump-scene", "t.toml"]);
    assert!(r.stderr.contains("wrote scene"), "{}", r.stderr);
    assert!(!r.stderr.contains("kernel sampled"), "--dump-scene alone rendered: {}", r.stderr);
    assert_eq!(std::fs::read(p.join("s.png")).unwrap(), s_png, "--dump-scene re-rendered over s.png");
    let t = std::fs::read_to_string(p.join("t.toml")).unwrap();
    assert!(t.contains("output = \"s.png\"") && t.contains("normal = [0.0, 1.0, 0.0]"), "{t}");
    ok_in(p, &["render", "--scene", "s.toml", "--normal", "0,1,0", "--no-scene-outputs", "-o", "c.png"]);
    assert_eq!(std::fs::read(p.join("s.png")).unwrap(), s_png, "--no-scene-outputs wrote s.png");
    assert_eq!(std::fs::read(p.join("s.npy")).unwrap(), s_npy, "--no-scene-outputs wrote s.npy");
    assert!(p.join("c.png").is_file());
    let r = run_in(p, &["render", "--scene", "s.toml", "--no-scene-outputs"], 30.0);
    refused_with(&r, 2, "nothing to write", "--no-scene-outputs and no output");
    // Without the flag, a TOML scene's own outputs are the run's.
    ok_in(p, &["render", "--scene", "s.toml", "--normal", "0,1,0"]);
    assert_ne!(std::fs::read(p.join("s.npy")).unwrap(), s_npy, "a scene's own outputs are written");
}

/// #4: a target the user may not write is refused, not replaced (run as
/// `nobody` when the tests run as root).
#[test]
fn a_read_only_target_is_refused() {
    use std::os::unix::fs::PermissionsExt;
    use std::os::unix::process::CommandExt;
    let d = tempfile::tempdir().unwrap();
    std::fs::set_permissions(d.path(), std::fs::Permissions::from_mode(0o777)).unwrap();
    let target = d.path().join("p.png");
    std::fs::write(&target, b"earlier work").unwrap();
    std::fs::set_permissions(&target, std::fs::Permissions::from_mode(0o444)).unwrap();
    // SAFETY: geteuid has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    let mut c = std::process::Command::new(bin());
    c.args(["render", "demo", "--resolution", "16", "-o", target.to_str().unwrap()]);
    if root {
        // SAFETY: chown of the test's own file.
        let cpath = std::ffi::CString::new(target.to_str().unwrap()).unwrap();
        assert_eq!(unsafe { libc::chown(cpath.as_ptr(), 65534, 65534) }, 0);
        c.uid(65534).gid(65534);
    }
    let r = run_bounded(c, 60.0);
    refused_with(&r, 1, "not writable by this user (mode 0444)", "read-only p.png");
    assert_eq!(std::fs::read(&target).unwrap(), b"earlier work");
    assert_eq!(std::fs::metadata(&target).unwrap().permissions().mode() & 0o777, 0o444);
    assert_eq!(listing(d.path()), ["p.png"], "no temporary left");
}

/// #6: a movie frame that is a symlink to the input is refused before any
/// frame is written or any data read.
#[test]
fn a_movie_frame_linked_to_the_input_is_refused_first() {
    let d = tempfile::tempdir().unwrap();
    let input = d.path().join("in.h5");
    uniform_file(&input, 8, &|x, y, z| 1.0 + x + y * z);
    let original = std::fs::read(&input).unwrap();
    std::os::unix::fs::symlink(&input, d.path().join("f_1.png")).unwrap();
    let pat = d.path().join("f_%d.png");
    let r = run_bounded(
        brickcast_cmd(
            0,
            &[
                "movie",
                input.to_str().unwrap(),
                "--frames",
                "3",
                "--resolution",
                "16",
                "--no-mp4",
                "-o",
                pat.to_str().unwrap(),
            ],
        ),
        60.0,
    );
    refused_with(&r, 1, "frame 1", "a frame linked to the input");
    assert!(r.stderr.contains("input"), "{}", r.stderr);
    assert!(!r.stderr.contains("kernel sampled"), "the data was read first: {}", r.stderr);
    assert_eq!(listing(d.path()), ["f_1.png", "in.h5"], "frame 0 was written");
    assert_eq!(std::fs::read(&input).unwrap(), original);
}

// ------------------------------------------------ crashes, hangs, memory

/// #10: `tf` refuses bounds whose width overflows, at once, as render does.
#[test]
fn tf_refuses_overflowing_bounds_at_once() {
    let d = tempfile::tempdir().unwrap();
    let r = run_in(d.path(), &["tf", "demo", "--bounds=-1e308,1e308"], 20.0);
    refused_with(&r, 2, "HI - LO overflows", "tf --bounds=-1e308,1e308");
    assert!(r.secs < 10.0, "took {} s", r.secs);
    // The message quotes the flag as given, not 309 digits.
    assert!(errors(&r)[0].len() < 200, "{}", errors(&r)[0]);
    // Wide but finite bounds work.
    ok_in(d.path(), &["tf", "demo", "--bounds=-1e300,1e300"]);
}

/// #11: a frame number too wide is refused with one line, also under MPI.
#[test]
fn a_frame_number_too_wide_is_refused_once() {
    let d = tempfile::tempdir().unwrap();
    let pat = d.path().join("w_%099999d.png");
    for ranks in [0, 2] {
        let r = run_bounded(
            brickcast_cmd(
                ranks,
                &["movie", "demo", "--frames", "2", "--resolution", "16", "--no-mp4", "-o", pat.to_str().unwrap()],
            ),
            120.0,
        );
        refused_with(&r, 1, "width 99999 is too large", &format!("{ranks} ranks"));
    }
    assert!(listing(d.path()).is_empty());
}

/// #13: a scene with a 10 MB line is refused before it is parsed: fast,
/// small, and with a short message.
#[test]
fn a_huge_scene_line_is_refused_before_parsing() {
    let d = tempfile::tempdir().unwrap();
    let line = |n: usize| format!("[camera]\nnormal = [{}]\n", vec!["1"; n].join(","));
    std::fs::write(d.path().join("big.toml"), line(5_000_000)).unwrap();
    std::fs::write(d.path().join("wide.toml"), line(100_000)).unwrap();
    // SAFETY: getrusage of the children that ended, into a zeroed struct.
    let before = unsafe {
        let mut u: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_CHILDREN, &mut u);
        u.ru_maxrss
    };
    let r = run_in(d.path(), &["render", "demo", "--scene", "big.toml", "-o", "x.png"], 30.0);
    refused_with(&r, 2, "not a regular file of at most 1 MiB", "a 10 MB scene");
    assert!(r.secs < 2.0, "took {} s", r.secs);
    let r = run_in(d.path(), &["render", "demo", "--scene", "wide.toml", "-o", "x.png"], 30.0);
    refused_with(&r, 2, "line 2: 200010 bytes long (at most 65536 a line)", "a 200 kB line");
    assert!(r.secs < 2.0, "took {} s", r.secs);
    assert!(errors(&r)[0].len() < 200, "the message echoes the value: {} characters", errors(&r)[0].len());
    // SAFETY: as above.
    let peak_kb = unsafe {
        let mut u: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_CHILDREN, &mut u);
        u.ru_maxrss
    };
    // The largest child so far (other tests' children included): the
    // refusal itself cannot have made it larger than 200 MB.
    assert!(peak_kb <= before.max(200 << 10), "a child grew to {peak_kb} KB");
    // A long value within the line limit is refused by the value cap, and
    // echoed cut.
    let long = vec!["1"; 40_000].join(",");
    std::fs::write(d.path().join("long.toml"), format!("[render]\ntf = \"{long}\"\n")).unwrap();
    let r = run_in(d.path(), &["render", "demo", "--scene", "long.toml", "-o", "x.png"], 30.0);
    assert!(matches!(r.code, Some(1) | Some(2)), "{}", r.stderr);
    assert!(errors(&r).iter().all(|e| e.len() < 400), "{:?}", errors(&r));
}

// ---------------------------------------------- unclear or misleading results

/// #14: a movie stopped by a signal says it is incomplete.
#[test]
fn a_stopped_movie_says_it_is_incomplete() {
    use std::os::unix::process::CommandExt;
    let d = tempfile::tempdir().unwrap();
    let pat = d.path().join("f_%03d.png");
    let mut c = std::process::Command::new(bin());
    c.args(["movie", "demo", "--frames", "400", "--resolution", "64", "--no-mp4", "-o", pat.to_str().unwrap()]);
    c.stderr(std::process::Stdio::piped()).stdout(std::process::Stdio::null()).process_group(0);
    let mut child = c.spawn().unwrap();
    let t = std::time::Instant::now();
    while !d.path().join("f_001.png").exists() {
        assert!(t.elapsed().as_secs() < 120, "no frame after 120 s");
        assert!(child.try_wait().unwrap().is_none(), "the movie ended early");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(128 + libc::SIGTERM), "{err}");
    let written = listing(d.path()).iter().filter(|n| n.ends_with(".png")).count();
    assert!((2..400).contains(&written), "{written} frames");
    assert!(err.contains("stopped by SIGTERM; the movie is incomplete:"), "{err}");
    assert!(err.contains("of 400 frame(s) written"), "{err}");
    assert!(!err.contains("complete and in place"), "{err}");
    assert!(!listing(d.path()).iter().any(|n| n.contains("partial")), "a temporary was left");
}

/// #15: an image that comes out empty is warned about.
#[test]
fn an_empty_image_is_warned_about() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    let nan = p.join("nan.h5");
    uniform_file(&nan, 8, &|_, _, _| f64::NAN);
    for (args, why) in [
        (vec!["render", "demo", "--resolution", "24", "--bounds", "10,20", "-o", "a.png"], "every pixel is zero"),
        (
            vec!["render", "demo", "--resolution", "24", "--lens", "perspective", "--fov", "1e-300", "-o", "b.png"],
            "every pixel is zero",
        ),
        (vec!["project", "demo", "--resolution", "24", "--bounds", "10,20", "-o", "c.png"], "the projection is empty"),
        (
            vec!["render", nan.to_str().unwrap(), "--linear", "--bounds", "0,1", "--resolution", "8", "-o", "d.png"],
            "is empty",
        ),
    ] {
        let r = run_in(p, &args, 60.0);
        if r.code == Some(0) {
            assert!(r.stderr.contains("is empty") && r.stderr.contains(why), "{args:?}: no warning: {}", r.stderr);
        } else {
            // Refused outright is as clear.
            assert_eq!(errors(&r).len(), 1, "{args:?}: {}", r.stderr);
        }
    }
    // A normal render is not warned about.
    let r = ok_in(p, &["render", "demo", "--resolution", "24", "-o", "ok.png"]);
    assert!(!r.stderr.contains("is empty"), "{}", r.stderr);
}

/// #16: one setting given twice in a scene, and `y` beside `ops` in a
/// multivariate table, are refused.
#[test]
fn conflicting_keys_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    std::fs::write(p.join("twice.toml"), "[render]\nsamples-per-cell = 3\nsamples_per_cell = 7\n").unwrap();
    let r = run_in(p, &["render", "demo", "--scene", "twice.toml", "-o", "x.png"], 30.0);
    refused_with(&r, 2, "are the same setting", "samples-per-cell twice");
    assert!(errors(&r)[0].contains("render.samples-per-cell") && errors(&r)[0].contains("render.samples_per_cell"));
    let tf = "fields = [{ field = \"density\", log = true }]\n[[table]]\nfield = 0\nbounds = [-4.0, 2.0]\nnbins = 4\ny = [0, 1, 1, 0]\nops = \"gaussian x=0 w=0.5 h=1\"\n";
    std::fs::write(p.join("mv.toml"), tf).unwrap();
    let r = run_in(p, &["render", "demo", "--tf-file", "mv.toml", "-o", "x.png"], 30.0);
    assert!(matches!(r.code, Some(1) | Some(2)), "{}", r.stderr);
    let e = errors(&r);
    assert_eq!(e.len(), 1, "{}", r.stderr);
    assert!(e[0].contains("table 0") && e[0].contains("both y") && e[0].contains("ops"), "{}", e[0]);
    assert!(!p.join("x.png").exists());
}

/// Write a two-field grid file: temperature `t` and density `rho`.
fn two_fields(path: &Path, t: f64, rho: f64) {
    let n = 8;
    let g = GridPatch {
        level: 0,
        left: [0.0; 3],
        right: [1.0; 3],
        dims: [n; 3],
        values: vec![vec![rho; n * n * n], vec![t; n * n * n]],
    };
    write_grids(path, ([0.0; 3], [1.0; 3]), [n as i64; 3], &["density", "temperature"], &[g]);
}

/// #17: messages name the real cause: Planck without a temperature range,
/// an output directory that is a file, an orbit too large.
#[test]
fn messages_name_the_cause() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    let cold = p.join("cold.h5");
    two_fields(&cold, -5.0, 1.0);
    let r =
        run_in(p, &["render", cold.to_str().unwrap(), "--tf", "planck T=temperature rho=density", "-o", "x.png"], 60.0);
    refused_with(&r, 1, "the temperature field 'temperature' has no positive finite value", "Planck T <= 0");
    assert!(!r.stderr.contains("NaN") && !r.stderr.contains("inf"), "{}", r.stderr);
    std::fs::write(p.join("afile"), b"x").unwrap();
    let r = run_in(p, &["render", "demo", "-o", "afile/x.png"], 30.0);
    refused_with(&r, 1, "afile is a file, not a directory", "-o afile/x.png");
    let r = run_in(p, &["movie", "demo", "--orbit", "1e308", "--no-mp4", "-o", "f_%d.png"], 30.0);
    refused_with(&r, 2, "--orbit 1e308", "--orbit 1e308");
    assert!(!r.stderr.contains("view direction"), "{}", r.stderr);
}

/// #18: one exit-code rule (2: the command line or scene refused; 1: the
/// run failed), values starting with '-' after '=', no output directory
/// ever created, and ffmpeg under a time limit.
#[test]
fn exit_codes_directories_and_ffmpeg_follow_one_rule() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    for (args, code, needle) in [
        (vec!["render", "demo", "--bogus", "-o", "x.png"], 2, "unexpected argument"),
        (vec!["render", "demo", "--samples-per-cell", "0", "-o", "x.png"], 2, "--samples-per-cell 0: must be from 1"),
        (vec!["render", "demo", "--bounds=2,1", "-o", "x.png"], 2, "LO must be below HI"),
        (vec!["render", "demo", "--scene", "nosuch.toml", "-o", "x.png"], 2, "nosuch.toml"),
        (vec!["render", "/nonexistent/file.h5", "-o", "x.png"], 1, "/nonexistent/file.h5"),
        (vec!["render", "demo", "--field", "nosuchfield", "-o", "x.png"], 1, "nosuchfield"),
    ] {
        let r = run_in(p, &args, 30.0);
        refused_with(&r, code, needle, &format!("{args:?}"));
    }
    // Negative numbers after a space reach the flag's own check.
    let r = run_in(p, &["render", "demo", "--width", "-1", "-o", "x.png"], 30.0);
    refused_with(&r, 2, "--width -1,-1: must be positive", "--width -1");
    let r = run_in(p, &["render", "demo", "--depth", "-1", "-o", "x.png"], 30.0);
    refused_with(&r, 2, "--depth -1: must be a finite positive length", "--depth -1");
    ok_in(p, &["render", "demo", "--resolution", "16", "--normal", "-1,0,0", "-o", "neg.png"]);
    ok_in(p, &["render", "demo", "--resolution", "16", "--normal=-1,0,0", "-o", "neg2.png"]);
    assert_eq!(pixels(&p.join("neg.png")), pixels(&p.join("neg2.png")));
    // Another value starting with '-': the tip names the flag and '=', not '-- VALUE'.
    let r = run_in(p, &["render", "demo", "--tf-file", "-x.toml", "-o", "x.png"], 30.0);
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(r.stderr.contains("--tf-file=-x.toml") && !r.stderr.contains("'-- -"), "{}", r.stderr);
    // No output's directory is created, for any flag.
    for args in [
        vec!["render", "demo", "-o", "nodir/x.png"],
        vec!["render", "demo", "-o", "x.png", "--exr", "nodir/x.exr"],
        vec!["movie", "demo", "--frames", "2", "-o", "nodir/deep/f_%d.png"],
        vec!["movie", "demo", "--frames", "2", "-o", "f_%d.png", "--mp4", "nodir/m.mp4"],
    ] {
        let r = run_in(p, &args, 30.0);
        refused_with(&r, 1, "mkdir -p nodir", &format!("{args:?}"));
        assert!(!p.join("nodir").exists(), "{args:?} made a directory");
    }
    // ffmpeg that never finishes is stopped at --mp4-timeout.
    let fake = p.join("bin");
    std::fs::create_dir(&fake).unwrap();
    std::fs::write(fake.join("ffmpeg"), "#!/bin/sh\nexec sleep 60\n").unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(fake.join("ffmpeg"), std::fs::Permissions::from_mode(0o755)).unwrap();
    let path = format!("{}:{}", fake.display(), std::env::var("PATH").unwrap_or_default());
    let mut c = brickcast_cmd(
        0,
        &["movie", "demo", "--frames", "2", "--resolution", "16", "--mp4-timeout", "1", "-o", "f_%d.png"],
    );
    c.current_dir(p).env("PATH", path);
    let r = run_bounded(c, 30.0);
    refused_with(&r, 1, "ffmpeg was still encoding after 1 s", "a stuck ffmpeg");
    assert!(r.secs < 20.0, "{} s", r.secs);
    assert!(!listing(p).iter().any(|n| n.ends_with(".mp4") || n.contains("partial")), "{:?}", listing(p));
}

/// The grid files these tests write go through the plain reader: check
/// the two-field writer once, so a wrong file cannot pass for a right one.
#[test]
fn the_test_grid_writer_round_trips() {
    let d = tempfile::tempdir().unwrap();
    let f: PathBuf = d.path().join("two.h5");
    two_fields(&f, 300.0, 2.5);
    let ds = brickcast::data::open(f.to_str().unwrap()).unwrap();
    assert_eq!(ds.hierarchy.fields, ["density", "temperature"]);
    let g = &ds.hierarchy.grids[0];
    assert!(ds.source.read_box(g, "temperature", &g.cells).unwrap().iter().all(|&v| v == 300.0));
    assert!(ds.source.read_box(g, "density", &g.cells).unwrap().iter().all(|&v| v == 2.5));
}
