//! Load (issue 10): 50 back-to-back renders of the demo with 1-3 ranks,
//! varying views and tile sizes, in one process (as a library user or the
//! Python front end would) and through the CLI under mpirun. Memory must
//! not grow and no file descriptor may leak.
//!
//! Long: `#[ignore]`d in CI; run with
//! `cargo test --release --test integration -- --ignored soak --nocapture`
//! (figures in docs/validation.md).

use crate::common::*;
use brickcast::comm::LocalComm;
use brickcast::commands;
use glam::DVec3;

fn status_kb(key: &str) -> f64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap();
    s.lines().find_map(|l| l.strip_prefix(key)).unwrap().split_whitespace().next().unwrap().parse().unwrap()
}

fn open_fds() -> usize {
    std::fs::read_dir("/proc/self/fd").unwrap().count()
}

#[test]
#[ignore]
fn soak_fifty_renders_in_one_process() {
    let dir = tempfile::tempdir().unwrap();
    let mut rss = Vec::new();
    let fds0 = open_fds();
    for i in 0..50usize {
        let normal = DVec3::new(1.0, 0.1 * i as f64, 0.5 - 0.02 * i as f64);
        let mut s = render_settings("demo", camera(normal, DVec3::Z, (0.8, 0.8), 0.8, 96 + i, 80));
        s.scaling = None;
        s.data.max_level = Some(2);
        s.tile_size = [2048, 40, 64][i % 3];
        s.output = Some(dir.path().join("soak.png"));
        s.raw = Some(dir.path().join("soak.npy"));
        let p = 1 + i % 3;
        let ok = LocalComm::run(p, |c| commands::render(c, &s).is_ok());
        assert!(ok.iter().all(|&x| x), "render {i} failed");
        rss.push(status_kb("VmRSS:"));
    }
    let fds1 = open_fds();
    let first = rss[..10].iter().cloned().fold(0.0, f64::max);
    let last = rss[40..].iter().cloned().fold(0.0, f64::max);
    eprintln!(
        "in-process soak: RSS first 10 max {first} kB, last 10 max {last} kB, peak {} kB; fds {fds0} -> {fds1}",
        status_kb("VmHWM:")
    );
    assert!(last <= first * 1.15 + 4096.0, "memory grows over the runs: {rss:?}");
    assert_eq!(fds0, fds1, "file descriptors leak");
    assert_eq!(listing(dir.path()), vec!["soak.npy".to_string(), "soak.png".to_string()]);
}

#[test]
#[ignore]
fn soak_fifty_cli_runs_under_mpirun() {
    let dir = tempfile::tempdir().unwrap();
    let prefix = dir.path().join("m").display().to_string();
    let out = dir.path().join("soak.png").display().to_string();
    let mut peaks = Vec::new();
    for i in 0..50usize {
        let ranks = 1 + i % 3;
        let normal = format!("1,{:.2},{:.2}", 0.1 * i as f64, 0.5 - 0.02 * i as f64);
        let res = format!("{}x96", 100 + i);
        let tile = ["2048", "48", "64"][i % 3];
        let args = [
            prefix.as_str(),
            "--",
            env!("CARGO_BIN_EXE_brickcast"),
            "render",
            "demo",
            "--threads",
            "1",
            "--max-level",
            "2",
            "--normal",
            &normal,
            "--resolution",
            &res,
            "--tile-size",
            tile,
            "-o",
            &out,
        ];
        let run = run_bounded(mpi_cmd(ranks, env!("CARGO_BIN_EXE_brickcast-measure"), &args), 120.0);
        assert_eq!(run.code, Some(0), "run {i}: {}", run.stderr);
        let peak = (0..ranks)
            .map(|r| {
                let t = std::fs::read_to_string(format!("{prefix}.{r}")).unwrap();
                t.lines().find_map(|l| l.strip_prefix("maxrss_kb ")).unwrap().trim().parse::<f64>().unwrap()
            })
            .fold(0.0, f64::max);
        peaks.push((ranks, peak));
    }
    for ranks in 1..=3 {
        let v: Vec<f64> = peaks.iter().filter(|p| p.0 == ranks).map(|p| p.1).collect();
        let (lo, hi) = (v.iter().cloned().fold(f64::MAX, f64::min), v.iter().cloned().fold(0.0, f64::max));
        eprintln!("CLI soak, {ranks} rank(s): peak RSS per rank {lo}..{hi} kB over {} runs", v.len());
        assert!(hi <= lo * 1.15 + 4096.0, "{ranks} ranks: peak memory varies beyond the image-size change: {v:?}");
    }
    assert!(survivors(&dir.path().display().to_string(), 10.0).is_empty());
}
