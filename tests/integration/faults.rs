//! The rank-failure matrix (issue 10): one rank fails at each phase, at
//! P = 1, 2, 3 and 5, as rank 0, a middle rank and the last; ranks killed
//! by SIGKILL; SIGTERM and SIGINT to the launcher or the process, each
//! with the line it must print.
//!
//! Every case must show: the job ends (every process) within a bound; the
//! exit status is non-zero; the error line names the failing rank and the
//! phase; no output file is created; an output that existed before is
//! byte-identical; no temporary file is left behind.

use crate::common::*;
use std::path::Path;

// `write` is its start (no file exists yet); `commit` its end, when every
// temporary is complete on disk and not yet renamed.
const PHASES: [&str; 9] = ["open", "metadata", "read", "build", "render", "composite.0", "gather", "write", "commit"];
const OLD: &[u8] = b"an output from an earlier run, which a failed run must leave as it was";

struct Case<'a> {
    ranks: usize,
    phase: &'a str,
    rank: usize,
    tiled: bool,
}

/// Run one failing job in a fresh directory holding `old.png`; check every promise.
fn check_case(c: &Case) {
    let (dir, args) = writing_job(c.tiled);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut cmd = brickcast_cmd(c.ranks, &args);
    cmd.env("BRICKCAST_FAIL_AT", format!("{}:{}", c.phase, c.rank));
    let what = format!("P={} rank {} phase {} tiled {}", c.ranks, c.rank, c.phase, c.tiled);
    let run = run_bounded(cmd, 90.0);
    assert!(run.failed_cleanly(), "{what}: exit {:?}, must be a clean non-zero exit: {}", run.code, run.stderr);
    assert!(run.secs < 30.0, "{what}: the job took {} s to end", run.secs);
    let line = if c.ranks == 0 {
        format!("error (phase {}): injected failure", c.phase)
    } else {
        format!("error on rank {} of {} (phase {}): injected failure", c.rank, c.ranks, c.phase)
    };
    assert!(run.stderr.contains(&line), "{what}: expected '{line}' in: {}", run.stderr);
    assert_nothing_changed(dir.path(), &what);
}

/// The earlier `old.png` is byte-identical, nothing else is in `dir` (no
/// output, no temporary), and no process of the job is left.
fn assert_nothing_changed(dir: &Path, what: &str) {
    assert_eq!(std::fs::read(dir.join("old.png")).unwrap(), OLD, "{what}: the earlier output was changed");
    assert_eq!(listing(dir), vec!["old.png".to_string()], "{what}: new or temporary files left");
    let left = survivors(&dir.display().to_string(), 10.0);
    assert!(left.is_empty(), "{what}: processes still running: {left:?}");
}

#[test]
fn one_process_fails_cleanly_at_every_phase() {
    for phase in PHASES.iter().filter(|p| **p != "composite.0") {
        check_case(&Case { ranks: 0, phase, rank: 0, tiled: false });
    }
    check_case(&Case { ranks: 0, phase: "write", rank: 0, tiled: true });
    check_case(&Case { ranks: 0, phase: "commit", rank: 0, tiled: true });
}

fn matrix(ranks: usize, tiled: bool) {
    for phase in PHASES {
        // The first rank, a middle one and the last (P = 3 and 5 have a
        // middle rank that is neither).
        let mut ranks_failing = vec![0, ranks / 2, ranks - 1];
        ranks_failing.dedup();
        for rank in ranks_failing {
            check_case(&Case { ranks, phase, rank, tiled });
        }
    }
}

#[test]
fn a_failing_rank_ends_the_job_at_every_phase_p2() {
    matrix(2, false);
}

#[test]
fn a_failing_rank_ends_the_job_at_every_phase_p3_tiled() {
    matrix(3, true);
}

#[test]
fn a_failing_rank_ends_the_job_at_every_phase_p5() {
    matrix(5, false);
}

/// Start a job whose `rank` stalls at `phase`; returns the child, the stall
/// directory and the stalled process's pid once it has stalled.
fn start_stalled(
    dir: &Path,
    ranks: usize,
    phase: &str,
    rank: usize,
    args: &[&str],
) -> (std::process::Child, std::time::Instant, i32) {
    use std::os::unix::process::CommandExt;
    let mut cmd = brickcast_cmd(ranks, args);
    cmd.env("BRICKCAST_FAIL_AT", format!("{phase}:{rank}:stall"))
        .env("BRICKCAST_STALL_DIR", dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .process_group(0);
    let t = std::time::Instant::now();
    let child = cmd.spawn().unwrap();
    let flag = dir.join(format!("stalled-{rank}"));
    while !flag.exists() {
        assert!(t.elapsed().as_secs() < 60, "rank {rank} never reached {phase}");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(100));
    let pid: i32 = std::fs::read_to_string(&flag).unwrap().trim().parse().unwrap();
    std::fs::remove_file(&flag).unwrap();
    (child, t, pid)
}

/// Wait for the job, at most `limit_s` from `t`; its status and stderr.
fn wait_bounded(
    mut child: std::process::Child,
    t: std::time::Instant,
    limit_s: u64,
) -> (std::process::ExitStatus, String) {
    use std::io::Read;
    let mut err = child.stderr.take().expect("stderr piped");
    let reader = std::thread::spawn(move || {
        let mut s = Vec::new();
        let _ = err.read_to_end(&mut s);
        String::from_utf8_lossy(&s).to_string()
    });
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return (st, reader.join().unwrap());
        }
        if t.elapsed().as_secs() > limit_s {
            // SAFETY: signalling our own child's process group.
            unsafe { libc::kill(-(child.id() as i32), libc::SIGKILL) };
            panic!("the job did not end within {limit_s} s");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// A fresh directory holding `old.png`, and a render's arguments writing
/// `-o old.png --raw new.npy` there (tiled: 40x24 in tiles of 16).
fn writing_job(tiled: bool) -> (tempfile::TempDir, Vec<String>) {
    let dir = tempfile::tempdir().unwrap();
    let old = dir.path().join("old.png");
    std::fs::write(&old, OLD).unwrap();
    let raw = dir.path().join("new.npy");
    let (o, r) = (old.to_str().unwrap(), raw.to_str().unwrap());
    let mut args = vec!["render", "demo", "--threads", "1", "--max-level", "2", "-o", o, "--raw", r];
    args.extend(if tiled {
        ["--resolution", "40x24", "--tile-size", "16"]
    } else {
        ["--resolution", "32", "--tile-size", "2048"]
    });
    (dir, args.into_iter().map(String::from).collect())
}

/// No rank creates a file before every rank has entered the write phase: a
/// rank lost just before it (stalled, then killed, so no clean-up of its
/// own runs) leaves rank 0 holding nothing the job's end could miss. (CI
/// once found `.new.npy.partial-ID` left when rank 2 of 5 failed while rank
/// 0 was still writing.)
#[test]
fn a_rank_lost_before_the_write_leaves_no_file() {
    for (ranks, victim, tiled) in [(5usize, 2usize, false), (5, 4, false), (3, 2, true)] {
        let (dir, args) = writing_job(tiled);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (child, t, pid) = start_stalled(dir.path(), ranks, "write", victim, &args);
        // Time enough for rank 0 to write a 32-pixel image many times over.
        std::thread::sleep(std::time::Duration::from_millis(1500));
        let what = format!("P={ranks}, rank {victim} stalled at the write");
        assert_eq!(
            listing(dir.path()),
            vec!["old.png".to_string()],
            "{what}: a file was created before every rank was ready"
        );
        // SAFETY: killing the stalled rank this test started.
        assert_eq!(unsafe { libc::kill(pid, libc::SIGKILL) }, 0);
        let (st, _err) = wait_bounded(child, t, 60);
        assert!(!st.success(), "{what}: must exit non-zero");
        assert_nothing_changed(dir.path(), &what);
    }
}

#[test]
fn a_rank_killed_mid_render_ends_the_job() {
    for (ranks, victim) in [(2usize, 1usize), (3, 0), (3, 2)] {
        let dir = tempfile::tempdir().unwrap();
        let old = dir.path().join("old.png");
        std::fs::write(&old, OLD).unwrap();
        let o = old.to_str().unwrap().to_string();
        let args = ["render", "demo", "--threads", "1", "--resolution", "32", "--max-level", "2", "-o", &o];
        let (child, t, pid) = start_stalled(dir.path(), ranks, "render", victim, &args);
        // SAFETY: killing the stalled rank this test started.
        assert_eq!(unsafe { libc::kill(pid, libc::SIGKILL) }, 0);
        let (st, err) = wait_bounded(child, t, 60);
        assert!(!st.success(), "P={ranks}: a job that lost rank {victim} must fail");
        // The launcher names the rank and its signal; the ranks it then
        // stops say that nothing was written.
        assert!(
            err.contains(&format!("process rank {victim} with PID")) && err.contains("exited on signal 9 (Killed)"),
            "P={ranks}: the job's messages should name rank {victim} and signal 9: {err}"
        );
        assert!(err.contains("stopped by SIGTERM; no output written"), "P={ranks}: {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert_nothing_changed(dir.path(), &format!("P={ranks}, rank {victim} killed"));
    }
}

#[test]
fn sigterm_or_sigint_during_the_write_leaves_no_partial_output() {
    // The stall is at the commit, the end of the write phase: the temporary
    // files are complete on disk and not yet renamed, the worst moment to be
    // stopped.
    for (ranks, sig, tiled) in
        [(0usize, libc::SIGTERM, false), (0, libc::SIGINT, false), (2, libc::SIGTERM, false), (3, libc::SIGTERM, true)]
    {
        let (dir, args) = writing_job(tiled);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (child, t, _pid) = start_stalled(dir.path(), ranks, "commit", 0, &args);
        let names = listing(dir.path());
        assert!(names.iter().any(|n| n.contains(".partial-")), "the stall is meant to hold temporaries: {names:?}");
        // The launcher (mpirun) or the process itself, as a user's Ctrl-C or a scheduler would.
        // SAFETY: signalling our own child.
        assert_eq!(unsafe { libc::kill(child.id() as i32, sig) }, 0);
        let (st, err) = wait_bounded(child, t, 60);
        assert!(!st.success(), "P={ranks} signal {sig}: must exit non-zero");
        let name = if sig == libc::SIGTERM { "SIGTERM" } else { "SIGINT" };
        assert!(
            err.contains(&format!("brickcast: stopped by {name}; no output written")),
            "P={ranks}: the line for {name} is missing: {err}"
        );
        assert!(!err.contains("complete and in place") && !err.contains("panicked"), "{err}");
        assert_nothing_changed(dir.path(), &format!("P={ranks} signal {sig}"));
    }
}
