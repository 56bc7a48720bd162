//! TOML scene files (issue 7): flags -> --dump-scene -> --scene is bit for
//! bit the same image; flags beside --scene override it; bad files fail
//! naming the key and its line; keyframed movies from a scene.

use crate::common::*;
use std::path::Path;

fn ok(args: &[&str]) -> String {
    let r = run_bounded(brickcast_cmd(0, args), 300.0);
    assert_eq!(r.code, Some(0), "brickcast {}: {}", args.join(" "), r.stderr);
    r.stderr
}

fn fails(args: &[&str]) -> String {
    let r = run_bounded(brickcast_cmd(0, args), 120.0);
    assert!(matches!(r.code, Some(1) | Some(2)), "brickcast {} should fail: {}", args.join(" "), r.stderr);
    let lines: Vec<&str> = r.stderr.lines().filter(|l| l.contains("error")).collect();
    assert_eq!(lines.len(), 1, "one error line: {}", r.stderr);
    r.stderr
}

fn round_trip(dir: &Path, name: &str, flags: &[&str], outs: &[&str]) {
    let scene = dir.join(format!("{name}.toml"));
    let a = dir.join(format!("{name}_a.npy"));
    let b = dir.join(format!("{name}_b.npy"));
    let mut f: Vec<&str> = flags.to_vec();
    f.extend(["--dump-scene", scene.to_str().unwrap()]);
    let log = ok(&f);
    assert!(log.contains("wrote scene"), "{log}");
    let mut f: Vec<&str> = flags.to_vec();
    f.extend(["--raw", a.to_str().unwrap()]);
    ok(&f);
    ok(&[flags[0], "--scene", scene.to_str().unwrap(), "--raw", b.to_str().unwrap()]);
    for o in outs {
        let (x, y) =
            (dir.join(o.replace("NAME", &format!("{name}_a"))), dir.join(o.replace("NAME", &format!("{name}_b"))));
        let (x, y) = (std::fs::read(&x).unwrap(), std::fs::read(&y).unwrap());
        assert_eq!(x, y, "{name}: {o} differs between the flags and their scene");
    }
}

#[test]
fn flags_dump_scene_and_scene_give_the_same_image_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    round_trip(
        d,
        "persp",
        &[
            "render",
            "demo",
            "--lens",
            "perspective",
            "--fov",
            "45",
            "--resolution",
            "48x32",
            "--grey-opacity",
            "--position=-0.2,0.5,0.6",
        ],
        &["NAME.npy"],
    );
    round_trip(
        d,
        "fish",
        &[
            "render",
            "demo",
            "--lens",
            "fisheye",
            "--fov",
            "200",
            "--resolution",
            "40",
            "--near",
            "0.01",
            "--samples-per-cell",
            "3",
        ],
        &["NAME.npy"],
    );
    round_trip(
        d,
        "tf",
        &[
            "render",
            "demo",
            "--resolution",
            "40",
            "--normal=-1,0.3,0.2",
            "--north",
            "0,0,1",
            "--width",
            "0.6",
            "--linear",
            "--bounds",
            "0,50",
            "--tf",
            "gaussian x=20 w=30 rgba=1/0.5/0.2/1",
            "--no-ghost",
            "--max-level",
            "2",
        ],
        &["NAME.npy"],
    );
    round_trip(
        d,
        "stereo",
        &[
            "render",
            "demo",
            "--lens",
            "perspective",
            "--resolution",
            "32",
            "--stereo",
            "pair",
            "--eye-separation",
            "0.03",
        ],
        &["NAME_left.npy", "NAME_right.npy"],
    );
}

#[test]
fn flags_beside_a_scene_override_its_values() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s.toml");
    std::fs::write(
        &scene,
        "[data]\ndataset = \"demo\"\n\n[camera]\nlens = \"perspective\"\nfov = 45\nresolution = [40, 30]\nnormal = [1, 0.5, 0.2]\n\n[render]\ngrey-opacity = true\n",
    )
    .unwrap();
    let (a, b, c) = (dir.path().join("a.npy"), dir.path().join("b.npy"), dir.path().join("c.npy"));
    ok(&["render", "--scene", scene.to_str().unwrap(), "--fov", "30", "--raw", a.to_str().unwrap()]);
    ok(&[
        "render",
        "demo",
        "--lens",
        "perspective",
        "--fov",
        "30",
        "--resolution",
        "40x30",
        "--normal",
        "1,0.5,0.2",
        "--grey-opacity",
        "--raw",
        b.to_str().unwrap(),
    ]);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap(), "--fov 30 beside the scene wins");
    ok(&[
        "render",
        "demo",
        "--lens",
        "perspective",
        "--fov",
        "45",
        "--resolution",
        "40x30",
        "--normal",
        "1,0.5,0.2",
        "--grey-opacity",
        "--raw",
        c.to_str().unwrap(),
    ]);
    assert_ne!(std::fs::read(&a).unwrap(), std::fs::read(&c).unwrap(), "the fov made a difference");
}

#[test]
fn bad_scene_files_fail_naming_the_key_and_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.png");
    let head = "[data]\ndataset = \"demo\"\n\n[camera]\nlens = \"perspective\"\n";
    for (name, body, want) in [
        ("unknown", "fovv = 30\n", vec!["unknown key 'camera.fovv'", "line 6"]),
        (
            "misplaced",
            "samples_per_cell = 3\n",
            vec!["unknown key 'camera.samples_per_cell' (it belongs in [render])", "line 6"],
        ),
        ("type", "fov = \"wide\"\n", vec!["invalid value 'wide' for 'camera.fov (scene", "line 6)"]),
        ("array", "fov = [1, 2]\n", vec!["camera.fov (scene", "line 6)"]),
        ("bool", "fov = true\n", vec!["camera.fov: expected a value for --fov, found boolean", "line 6"]),
        (
            "negative",
            "fov = -5\n",
            vec!["camera.fov (scene", "line 6) -5: a perspective fov must lie in (0, 180) degrees"],
        ),
        ("zero", "fov = 0\n", vec!["camera.fov (scene", "0: a perspective fov must lie in (0, 180) degrees"]),
        (
            "focus",
            "position = [0.5, 0.5, 0.5]\ncenter = [0.5, 0.5, 0.5]\n",
            vec!["camera.position (scene", "line 6)", "is at the focus camera.center (scene", "line 7)"],
        ),
        ("table", "fov = 30\n[lights]\nkey = 1\n", vec!["unknown table [lights]"]),
        ("syntax", "fov = = 3\n", vec!["line 6"]),
    ] {
        let p = dir.path().join(format!("{name}.toml"));
        std::fs::write(&p, format!("{head}{body}")).unwrap();
        let log = fails(&["render", "--scene", p.to_str().unwrap(), "-o", out.to_str().unwrap()]);
        for w in want {
            assert!(log.contains(w), "{name}: '{w}' not in: {log}");
        }
        assert!(log.contains(p.to_str().unwrap()), "{name}: the file is named: {log}");
    }
    assert_eq!(listing(dir.path()).iter().filter(|n| n.ends_with(".png")).count(), 0, "nothing rendered");
}

#[test]
fn a_keyframed_fly_through_enters_the_volume() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("fly.toml");
    // From outside the domain, through the disk's edge, to inside it.
    std::fs::write(
        &scene,
        "[data]\ndataset = \"demo\"\n\n[camera]\nlens = \"perspective\"\nresolution = [40, 30]\n\n[render]\ngrey_opacity = true\n\n\
         [movie]\nframes = 5\n\n\
         [[movie.keyframe]]\nt = 0\nposition = [-0.6, 0.5, 0.7]\nfocus = [0.5, 0.5, 0.5]\nup = [0, 0, 1]\nfov = 60\n\n\
         [[movie.keyframe]]\nt = 1\nposition = [0.1, 0.45, 0.6]\nfocus = [0.5, 0.5, 0.5]\nfov = 70\n\n\
         [[movie.keyframe]]\nt = 2\nposition = [0.35, 0.5, 0.52]\nfocus = [0.6, 0.55, 0.5]\nfov = 80\n",
    )
    .unwrap();
    let pat = dir.path().join("fly_%02d.npy");
    let log = ok(&["movie", "--scene", scene.to_str().unwrap(), "--raw", pat.to_str().unwrap()]);
    assert!(log.contains("frame 5 of 5 written"), "{log}");
    // The first and last frames are the first and last keyframes' views.
    for (i, pos, focus, fov) in [(0, "-0.6,0.5,0.7", "0.5,0.5,0.5", "60"), (4, "0.35,0.5,0.52", "0.6,0.55,0.5", "80")] {
        let one = dir.path().join(format!("one_{i}.npy"));
        ok(&[
            "render",
            "demo",
            "--lens",
            "perspective",
            "--resolution",
            "40x30",
            "--grey-opacity",
            &format!("--position={pos}"),
            "--center",
            focus,
            "--north",
            "0,0,1",
            "--fov",
            fov,
            "--raw",
            one.to_str().unwrap(),
        ]);
        let (_, a) = read_npy(&dir.path().join(format!("fly_{i:02}.npy")));
        let (_, b) = read_npy(&one);
        let errs = max_rel_to_peak(&a, &b, 4);
        assert!(errs.iter().all(|e| *e < 1e-4), "frame {i} vs its keyframe's render: {errs:?}");
    }
    // The round trip keeps the keyframes.
    let dumped = dir.path().join("fly2.toml");
    ok(&["movie", "--scene", scene.to_str().unwrap(), "--dump-scene", dumped.to_str().unwrap()]);
    let text = std::fs::read_to_string(&dumped).unwrap();
    assert_eq!(text.matches("[[movie.keyframe]]").count(), 3, "{text}");
    let pat2 = dir.path().join("fly2_%02d.npy");
    ok(&["movie", "--scene", dumped.to_str().unwrap(), "--raw", pat2.to_str().unwrap()]);
    for i in 0..5 {
        let a = std::fs::read(dir.path().join(format!("fly_{i:02}.npy"))).unwrap();
        let b = std::fs::read(dir.path().join(format!("fly2_{i:02}.npy"))).unwrap();
        assert_eq!(a, b, "frame {i} of the dumped scene differs");
    }
}

#[test]
fn every_example_in_docs_scene_md_is_a_valid_scene() {
    use clap::CommandFactory;
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/scene.md")).unwrap();
    let cmd = brickcast::cli::Cli::command();
    let movie = cmd.find_subcommand("movie").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut n = 0;
    for (i, block) in doc.split("```toml\n").skip(1).enumerate() {
        let body = block.split("```").next().unwrap();
        let p = dir.path().join(format!("ex{i}.toml"));
        std::fs::write(&p, body).unwrap();
        let s = brickcast::cli::scene_file::SceneFile::load(&p, movie)
            .unwrap_or_else(|e| panic!("example {i}: {e}\n{body}"));
        assert!(!s.args.is_empty() || !s.keyframes.is_empty(), "example {i} says nothing");
        n += 1;
    }
    assert!(n >= 10, "only {n} examples");
}

#[test]
fn outputs_never_replace_the_scene_and_bad_settings_are_never_dumped() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = d.join("in.toml");
    let body = "[data]\ndataset = \"demo\"\n\n[camera]\nresolution = 16\n";
    std::fs::write(&scene, body).unwrap();
    let s = scene.to_str().unwrap();
    let log = fails(&["render", "--scene", s, "--dump-scene", s]);
    assert!(log.contains("--dump-scene") && log.contains("is an input file"), "{log}");
    // A scene whose name looks like the output.
    let png = d.join("scene.png");
    std::fs::write(&png, body).unwrap();
    let log = fails(&["render", "--scene", png.to_str().unwrap(), "-o", png.to_str().unwrap()]);
    assert!(log.contains("is an input file"), "{log}");
    assert_eq!(std::fs::read_to_string(&scene).unwrap(), body);
    assert_eq!(std::fs::read_to_string(&png).unwrap(), body);
    // Invalid settings are refused before anything is written.
    let bad = d.join("bad.toml");
    for flags in
        [vec!["--lens", "perspective", "--fov", "500"], vec!["--lens", "perspective", "--near", "2", "--far", "1"]]
    {
        let mut a = vec!["render", "demo", "--dump-scene", bad.to_str().unwrap()];
        a.extend(flags);
        let log = fails(&a);
        assert!(log.contains("--fov 500") || log.contains("need 0 <= near < far"), "{log}");
        assert!(!bad.exists(), "an invalid scene was written");
    }
    // A dump into a missing directory names the user's path, leaves nothing.
    let missing = d.join("no/such/s.toml");
    let log = fails(&["render", "demo", "--dump-scene", missing.to_str().unwrap()]);
    assert!(log.contains("directory") && log.contains("does not exist") && !log.contains("partial"), "{log}");
    assert_eq!(listing(d), vec!["in.toml".to_string(), "scene.png".to_string()]);
}

#[test]
fn a_png_that_cannot_be_written_in_full_fails_and_is_not_renamed_into_place() {
    // A 4 KiB file-size limit: the PNG's last buffered bytes fail to write.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("a.png");
    let bin = env!("CARGO_BIN_EXE_brickcast");
    let cmd = format!("trap '' XFSZ; ulimit -f 4; exec {bin} render demo -q --resolution 64 -o {}", out.display());
    let mut c = std::process::Command::new("bash");
    c.args(["-c", &cmd]);
    let r = run_bounded(c, 120.0);
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    assert!(r.stderr.contains("a.png") && r.stderr.contains("File too large"), "{}", r.stderr);
    assert!(listing(dir.path()).is_empty(), "no truncated PNG, no temporary: {:?}", listing(dir.path()));
}

#[test]
fn under_mpi_rank_0_alone_writes_the_scene_and_reports_bad_settings_once() {
    let dir = tempfile::tempdir().unwrap();
    let s = dir.path().join("s.toml");
    let o =
        crate::distributed::mpirun(2, &["render", "demo", "--resolution", "16", "--dump-scene", s.to_str().unwrap()]);
    let log = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "{log}");
    assert_eq!(log.matches("wrote scene").count(), 1, "{log}");
    assert_eq!(listing(dir.path()), vec!["s.toml".to_string()], "one scene, no temporary");
    let bad = dir.path().join("bad.toml");
    let o = crate::distributed::mpirun(
        2,
        &["render", "demo", "--lens", "perspective", "--fov", "500", "--dump-scene", bad.to_str().unwrap()],
    );
    let log = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(!o.status.success(), "{log}");
    assert_eq!(log.matches("a perspective fov must lie in (0, 180) degrees").count(), 1, "one report: {log}");
    assert!(!log.contains("stopped by"), "no second line from the aborted rank: {log}");
    assert!(!bad.exists());
}
