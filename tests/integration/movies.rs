//! Movies (issue 7): frames from one build, orbits that close exactly,
//! single frames equal to the movie's, the MP4 through ffmpeg.

use crate::common::*;
use std::path::Path;

/// A column of rank 0's row of the per-rank table in a run's log.
fn column(log: &str, name: &str) -> f64 {
    let mut lines = log.lines().skip_while(|l| !l.starts_with("rank "));
    let head: Vec<&str> = lines.next().expect("a telemetry table").split_whitespace().collect();
    let row: Vec<&str> = lines.next().expect("rank 0's row").split_whitespace().collect();
    let i = head.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name} in {head:?}"));
    row[i].parse().unwrap()
}

fn run(args: &[&str]) -> String {
    let r = run_bounded(brickcast_cmd(0, args), 300.0);
    assert_eq!(r.code, Some(0), "brickcast {}: {}", args.join(" "), r.stderr);
    r.stderr
}

fn movie(dir: &Path, extra: &[&str]) -> String {
    let pat = dir.join("f_%02d.npy");
    let mut a = vec!["movie", "demo", "--resolution", "48", "--no-mp4", "--raw", pat.to_str().unwrap()];
    a.extend_from_slice(extra);
    run(&a)
}

#[test]
fn a_full_orbit_comes_back_to_the_first_frame_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    // Frames at 0, 90, 180, 270 and 360 degrees.
    movie(dir.path(), &["--frames", "5", "--orbit", "450"]);
    let f = |i: usize| std::fs::read(dir.path().join(format!("f_{i:02}.npy"))).unwrap();
    assert_eq!(f(4), f(0), "360 degrees is the first frame");
    for i in 1..4 {
        assert_ne!(f(i), f(0), "frame {i} turned");
    }
    // A plane-parallel orbit of 180 degrees views from the other side: the
    // image of a thin non-grey galaxy is the mirror image, close to it.
    let (_, a) = read_npy(&dir.path().join("f_00.npy"));
    let (_, b) = read_npy(&dir.path().join("f_02.npy"));
    let n = 48;
    let mirrored: Vec<f64> = (0..n * n * 4)
        .map(|k| {
            let (px, ch) = (k / 4, k % 4);
            let (r, c) = (px / n, px % n);
            b[(r * n + (n - 1 - c)) * 4 + ch]
        })
        .collect();
    let errs = max_rel_to_peak(&mirrored, &a, 4);
    assert!(errs[..3].iter().all(|e| *e < 1e-5), "half an orbit mirrors a non-grey image: {errs:?}");
}

#[test]
fn a_movie_equals_its_frames_rendered_one_at_a_time_and_builds_once() {
    let dir = tempfile::tempdir().unwrap();
    let log = movie(dir.path(), &["--frames", "4", "--orbit", "90", "--zoom", "2"]);
    assert_eq!(column(&log, "builds"), 1.0, "one build for the movie: {log}");
    assert_eq!(column(&log, "frames"), 4.0);
    for i in [0usize, 2, 3] {
        let one = tempfile::tempdir().unwrap();
        let log1 = movie(one.path(), &["--frames", "4", "--orbit", "90", "--zoom", "2", "--frame", &i.to_string()]);
        assert_eq!(column(&log1, "frames"), 1.0);
        let a = std::fs::read(dir.path().join(format!("f_{i:02}.npy"))).unwrap();
        let b = std::fs::read(one.path().join(format!("f_{i:02}.npy"))).unwrap();
        assert_eq!(a, b, "frame {i} alone differs from the movie's");
        assert_eq!(listing(one.path()), vec![format!("f_{i:02}.npy")], "only frame {i} written");
    }
    // The movie reads the field once: what one frame alone reads, by the
    // sources' count and the OS's. The demo is made in memory (it reads
    // nothing), so this is a file of 48^3 float64 values (884,736 bytes).
    let file = dir.path().join("u48.h5");
    uniform_file(&file, 48, &|x, y, z| 1.0 + x * y + z);
    let pat = dir.path().join("g_%d.npy");
    let args = ["movie", file.to_str().unwrap(), "--resolution", "32", "--no-mp4", "--frames", "6", "--orbit", "360"];
    let mut a = args.to_vec();
    a.extend(["--raw", pat.to_str().unwrap()]);
    let log6 = run(&a);
    let mut b = args.to_vec();
    b.extend(["--raw", pat.to_str().unwrap(), "--frame", "5"]);
    let log1 = run(&b);
    let (r6, r1) = (column(&log6, "MB_read"), column(&log1, "MB_read"));
    assert!((r1 - 0.8847).abs() < 0.002, "one frame reads the field's 0.885 MB: {r1} MB");
    assert_eq!(r6, r1, "6 frames read {r6} MB, one frame {r1} MB");
    let (o6, o1) = (column(&log6, "OS_MB"), column(&log1, "OS_MB"));
    assert!(o1 >= r1 && o6 >= r6, "the OS saw fewer bytes than the field's: {o6} and {o1} MB, {r6} MB");
    assert!(o6 <= o1 * 1.05 + 0.05, "OS bytes: 6 frames {o6} MB, one frame {o1} MB");
}

#[test]
fn a_movie_on_two_ranks_equals_one_rank() {
    let dir = tempfile::tempdir().unwrap();
    movie(dir.path(), &["--frames", "3", "--orbit", "120", "--grey-opacity", "--lens", "perspective"]);
    let pat = dir.path().join("m_%02d.npy");
    let o = crate::distributed::mpirun(
        2,
        &[
            "movie",
            "demo",
            "--resolution",
            "48",
            "--no-mp4",
            "--raw",
            pat.to_str().unwrap(),
            "--frames",
            "3",
            "--orbit",
            "120",
            "--grey-opacity",
            "--lens",
            "perspective",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for i in 0..3 {
        let (sa, a) = read_npy(&dir.path().join(format!("f_{i:02}.npy")));
        let (sb, b) = read_npy(&dir.path().join(format!("m_{i:02}.npy")));
        assert_same_image(&format!("frame {i}: 2 ranks against 1"), &sb, &b, &sa, &a, 1e-6);
    }
}

fn ffmpeg_on_path() -> bool {
    std::env::var_os("PATH").map(|p| std::env::split_paths(&p).any(|d| d.join("ffmpeg").is_file())).unwrap_or(false)
}

#[test]
fn a_movie_makes_an_mp4_with_ffmpeg_or_says_how() {
    let dir = tempfile::tempdir().unwrap();
    let pat = dir.path().join("frame_%04d.png");
    let log =
        run(&["movie", "demo", "--resolution", "64", "--frames", "4", "--orbit", "40", "-o", pat.to_str().unwrap()]);
    let mp4 = dir.path().join("frame.mp4");
    if ffmpeg_on_path() {
        let bytes = std::fs::read(&mp4).unwrap_or_else(|e| panic!("no MP4 ({e}): {log}"));
        assert!(bytes.len() > 1000, "MP4 of {} bytes", bytes.len());
        assert_eq!(&bytes[4..8], b"ftyp", "an MP4 starts with its ftyp box");
        let names = listing(dir.path());
        assert_eq!(names.len(), 5, "4 frames and the MP4, no temporary: {names:?}");
        // ffprobe (installed with ffmpeg) counts the frames.
        let mut probe = std::process::Command::new("ffprobe");
        probe
            .args(["-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries", "stream=nb_read_frames"])
            .args(["-of", "csv=p=0"])
            .arg(&mp4);
        if let Some(o) = ffmpeg_on_path().then(|| output_bounded(probe, 120.0)) {
            let n = String::from_utf8_lossy(&o.stdout).trim().to_string();
            assert_eq!(n, "4", "frames in the MP4");
        }
    } else {
        assert!(!mp4.exists());
        assert!(log.contains("ffmpeg is not on the PATH; to make the MP4: ffmpeg"), "{log}");
        assert!(log.contains(&pat.display().to_string()), "the printed command names the frames: {log}");
    }
}

#[test]
fn bad_movie_flags_fail_before_any_frame() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("out.png");
    let r = run_bounded(brickcast_cmd(0, &["movie", "demo", "--frames", "3", "-o", p.to_str().unwrap()]), 60.0);
    assert_eq!(r.code, Some(1));
    assert!(r.stderr.contains("needs a frame number pattern such as frame_%04d.png"), "{}", r.stderr);
    let q = dir.path().join("f_%03d.png");
    for (flags, msg) in [
        (vec!["--frames", "0"], "--frames 0: must be from 1"),
        (vec!["--zoom", "0"], "--zoom 0: must be a finite positive factor"),
        (vec!["--frames", "3", "--frame", "3"], "--frame 3: the movie has frames 0 to 2"),
    ] {
        let mut a = vec!["movie", "demo", "-o", q.to_str().unwrap()];
        a.extend(flags);
        let r = run_bounded(brickcast_cmd(0, &a), 60.0);
        assert_eq!(r.code, Some(2), "{a:?}: a flag refused on its own is a usage error");
        assert!(r.stderr.contains(msg), "{a:?}: {}", r.stderr);
    }
    assert!(listing(dir.path()).is_empty(), "nothing written: {:?}", listing(dir.path()));
}

#[test]
fn frame_groups_on_four_ranks_equal_one_rank() {
    let dir = tempfile::tempdir().unwrap();
    let flags = ["--frames", "5", "--orbit", "300", "--grey-opacity", "--lens", "perspective"];
    movie(dir.path(), &flags);
    let pat = dir.path().join("g_%02d.npy");
    let mut a =
        vec!["movie", "demo", "--resolution", "48", "--no-mp4", "--raw", pat.to_str().unwrap(), "--frame-groups", "2"];
    a.extend(flags);
    let o = crate::distributed::mpirun(4, &a);
    let log = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "{log}");
    assert!(log.contains("(frame group 1)"), "the second group reports its frames: {log}");
    for i in 0..5 {
        let (sx, x) = read_npy(&dir.path().join(format!("f_{i:02}.npy")));
        let (sy, y) = read_npy(&dir.path().join(format!("g_{i:02}.npy")));
        assert_same_image(&format!("frame {i}: frame groups against one rank"), &sy, &y, &sx, &x, 1e-6);
    }
    // Each rank built its bricks once; every frame was rendered once.
    let mut lines = log.lines().skip_while(|l| !l.starts_with("rank "));
    let head: Vec<&str> = lines.next().unwrap().split_whitespace().collect();
    let (bi, fi) =
        (head.iter().position(|h| *h == "builds").unwrap(), head.iter().position(|h| *h == "frames").unwrap());
    let rows: Vec<Vec<String>> = lines.take(4).map(|l| l.split_whitespace().map(str::to_string).collect()).collect();
    assert!(rows.iter().all(|r| r[bi] == "1"), "one build per rank: {log}");
    let frames: u32 = rows.iter().map(|r| r[fi].parse::<u32>().unwrap()).sum();
    assert_eq!(frames, 2 * 5, "each frame rendered by the 2 ranks of one group: {log}");
    // More groups than ranks is refused.
    let r =
        run_bounded(brickcast_cmd(0, &["movie", "demo", "--frame-groups", "2", "--raw", pat.to_str().unwrap()]), 60.0);
    assert_eq!(r.code, Some(1));
    assert!(r.stderr.contains("--frame-groups 2: more groups than the 1 rank(s) of this job"), "{}", r.stderr);
}

#[test]
fn progress_is_logged_when_not_a_terminal_and_quiet_says_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let pat = dir.path().join("f_%02d.npy");
    let log =
        run(&["movie", "demo", "--resolution", "24", "--no-mp4", "--frames", "3", "--raw", pat.to_str().unwrap()]);
    assert!(log.contains("frame 3 of 3 written"), "{log}");
    let pat = dir.path().join("q_%02d.npy");
    let r = run_bounded(
        brickcast_cmd(
            0,
            &[
                "movie",
                "demo",
                "--resolution",
                "24",
                "--no-mp4",
                "--frames",
                "3",
                "--raw",
                pat.to_str().unwrap(),
                "--quiet",
            ],
        ),
        120.0,
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert_eq!(r.stderr.trim(), "", "--quiet prints nothing on success");
    assert_eq!(listing(dir.path()).iter().filter(|n| n.starts_with("q_")).count(), 3);
}

#[test]
fn a_movie_that_fails_validation_leaves_no_directory_and_checks_its_mp4_first() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let no_pattern = d.join("fresh/deeper/frame.png");
    let r = run_bounded(brickcast_cmd(0, &["movie", "demo", "-o", no_pattern.to_str().unwrap()]), 60.0);
    assert_eq!(r.code, Some(1));
    assert!(r.stderr.contains("needs a frame number pattern"), "{}", r.stderr);
    let in_dir = d.join("p_%d/frame.png");
    let r = run_bounded(brickcast_cmd(0, &["movie", "demo", "-o", in_dir.to_str().unwrap()]), 60.0);
    assert_eq!(r.code, Some(1));
    assert!(r.stderr.contains("belongs in the file name, not the directory"), "{}", r.stderr);
    // An MP4 that cannot be written is refused before any frame.
    let pat = d.join("f_%d.png");
    let r = run_bounded(
        brickcast_cmd(
            0,
            &[
                "movie",
                "demo",
                "--frames",
                "2",
                "--resolution",
                "16",
                "-o",
                pat.to_str().unwrap(),
                "--mp4",
                d.to_str().unwrap(),
            ],
        ),
        60.0,
    );
    assert_eq!(r.code, Some(1));
    assert!(r.stderr.contains("--mp4") && r.stderr.contains("not a regular file"), "{}", r.stderr);
    assert!(listing(d).is_empty(), "nothing left: {:?}", listing(d));
}
