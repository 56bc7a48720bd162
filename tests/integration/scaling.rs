//! `brickcast scaling report` and `brickcast scaling predict`: the CSV's
//! values and the cost model's constants from synthetic metrics with known
//! numbers, real metrics of a 2-rank run, and bad inputs.

use crate::common::*;
use brickcast::scaling::{self, Case, Model, PIXEL_BYTES};
use std::path::Path;

/// The numbers a synthetic run is made of (one phase vector per rank).
struct Rank {
    phases: [f64; 6],
    sent: f64,
    read: f64,
    rss: f64,
    bricks: f64,
}

#[allow(clippy::too_many_arguments)]
fn record(
    dataset: &str,
    rank: usize,
    ranks: usize,
    threads: usize,
    image: (usize, usize),
    tile: usize,
    r: &Rank,
) -> String {
    let names = ["load", "read+build", "render", "composite", "write", "total"];
    let phases: serde_json::Map<String, serde_json::Value> =
        names.iter().zip(r.phases).map(|(n, v)| (n.to_string(), serde_json::json!(v))).collect();
    serde_json::json!({
        "command": "render",
        "rank": rank,
        "ranks": ranks,
        "threads": threads,
        "dataset": dataset,
        "git_revision": "synthetic",
        "mpi": "MPI 3.1, Open MPI v4.1.4 (synthetic)",
        "image": [image.0, image.1],
        "tile_size": tile,
        "frames": 1,
        "phases_s": phases,
        "bytes_read": r.read,
        "os_bytes_read": r.read,
        "amplification": 1.0,
        "bytes_sent": r.sent,
        "peak_rss_bytes": r.rss,
        "bricks": r.bricks,
        "cells": 0,
    })
    .to_string()
}

#[allow(clippy::too_many_arguments)]
fn write_run(
    path: &Path,
    dataset: &str,
    ranks: usize,
    threads: usize,
    image: (usize, usize),
    tile: usize,
    rs: &[Rank],
) {
    let mut text = String::new();
    for (i, r) in rs.iter().enumerate() {
        text += &record(dataset, i, ranks, threads, image, tile, r);
        text.push('\n');
    }
    std::fs::write(path, text).unwrap();
}

/// A run whose every rank has the same phases (so max = the value).
fn uniform_run(path: &Path, dataset: &str, ranks: usize, threads: usize, image: (usize, usize), total: f64) {
    let rs: Vec<Rank> = (0..ranks)
        .map(|_| Rank {
            phases: [0.1, 0.2 * total, 0.5 * total, 0.1 * total, 0.05, total],
            sent: 1000.0,
            read: 4096.0,
            rss: 2e7,
            bricks: 64.0 / ranks as f64,
        })
        .collect();
    write_run(path, dataset, ranks, threads, image, 2048, &rs);
}

/// The model's constants that synthetic calibration runs are made from.
struct Truth {
    rate: f64,
    alpha: f64,
    beta: f64,
    gamma: f64,
    c_b: f64,
    c_w: f64,
    load: f64,
    other: f64,
    m0: f64,
    k: f64,
    data: f64,
    bricks: f64,
}

const TRUTH: Truth = Truth {
    rate: 2.5e6,
    alpha: 2.0e-4,
    beta: 1.25e-9,
    gamma: 3.0e-9,
    c_b: 4.0e-9,
    c_w: 5.0e-8,
    load: 0.03,
    other: 0.002,
    m0: 5.0e7,
    k: 1.3,
    data: 67108864.0,
    bricks: 4096.0,
};

/// A run made exactly by the model (written by hand here, not by the crate).
fn model_run(path: &Path, t: &Truth, ranks: usize, threads: usize, image: (usize, usize), tile: usize) {
    let (w, h) = (image.0 as f64, image.1 as f64);
    let n = w * h;
    let p = ranks as f64;
    let tiled = n > (tile * tile) as f64;
    let tiles = if tiled { (image.0.div_ceil(tile) * image.1.div_ceil(tile)) as f64 } else { 1.0 };
    let render = n / (p * threads as f64 * t.rate);
    let bytes = 24.0 * n * (1.0 - 1.0 / p);
    let comp = if ranks > 1 {
        t.alpha * p.log2() * tiles + t.beta * bytes + if tiled { 0.0 } else { t.gamma * bytes }
    } else {
        0.0
    };
    let build = t.c_b * t.data / p;
    let write = t.c_w * n;
    let total = t.load + build + render + comp + write + t.other;
    // Image buffers of rank 0 (docs/tuning.md).
    let img0 = if tiled {
        let t2 = (tile as f64).min(w) * (tile as f64).min(h);
        5.0 * 24.0 * t2 + 24.0 * n / p + 6.0 * w * (tile as f64).min(h)
    } else {
        24.0 * n / p + 59.0 * n
    };
    let rs: Vec<Rank> = (0..ranks)
        .map(|r| Rank {
            phases: [t.load, build, render, comp, write, total],
            sent: bytes,
            read: t.data / p,
            rss: if r == 0 { t.m0 + t.k * t.data / p + img0 } else { t.m0 + t.k * t.data / p },
            bricks: t.bricks / p,
        })
        .collect();
    write_run(path, "synthetic.h5", ranks, threads, image, tile, &rs);
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1e-300)
}

fn csv_rows(path: &Path) -> Vec<std::collections::BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let head: Vec<String> = lines.next().unwrap().split(',').map(str::to_string).collect();
    lines
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            assert_eq!(v.len(), head.len(), "{l}");
            head.iter().cloned().zip(v.iter().map(|s| s.to_string())).collect()
        })
        .collect()
}

fn scaling(args: &[&str]) -> std::process::Output {
    let mut c = std::process::Command::new(brickcast_exe());
    c.arg("scaling").args(args);
    output_bounded(c, 120.0)
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// A PNG that decodes, has the plot's size and more than a few colours.
fn nontrivial_png(p: &Path) {
    let len = std::fs::metadata(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())).len();
    assert!(len > 4000, "{}: only {len} bytes", p.display());
    let img = image::open(p).unwrap().to_rgb8();
    assert!(img.width() >= 480 && img.height() >= 400, "{}: {:?}", p.display(), img.dimensions());
    let colours: std::collections::BTreeSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
    assert!(colours.len() > 8, "{}: {} colours", p.display(), colours.len());
}

#[test]
fn report_csv_holds_max_over_ranks_sums_and_speedups() {
    let d = tempfile::tempdir().unwrap();
    let f = |n: &str| d.path().join(n);
    // P = 1, 2, 4 of one image; the P = 2 run's ranks differ.
    uniform_run(&f("p1.jsonl"), "demo", 1, 1, (128, 128), 6.0);
    write_run(
        &f("p2.jsonl"),
        "demo",
        2,
        1,
        (128, 128),
        2048,
        &[
            Rank { phases: [0.1, 1.0, 2.0, 0.5, 0.2, 3.9], sent: 100.0, read: 10.0, rss: 1000.0, bricks: 30.0 },
            Rank { phases: [0.2, 1.2, 1.5, 1.1, 0.1, 4.0], sent: 300.0, read: 20.0, rss: 2000.0, bricks: 34.0 },
        ],
    );
    uniform_run(&f("p4.jsonl"), "demo", 4, 1, (128, 128), 2.0);
    let out = f("report");
    let o = scaling(&["report", &s(&f("p1.jsonl")), &s(&f("p2.jsonl")), &s(&f("p4.jsonl")), "-o", &s(&out)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = csv_rows(&out.join("scaling.csv"));
    assert_eq!(rows.len(), 3);
    let ranks: Vec<&str> = rows.iter().map(|r| r["ranks"].as_str()).collect();
    assert_eq!(ranks, ["1", "2", "4"]);
    let r2 = &rows[1];
    for (k, v) in [
        ("threads", "1"),
        ("cores", "2"),
        ("image", "128x128"),
        ("pixels", "16384"),
        ("tiles", "1"),
        ("load_s", "0.2"),
        ("read_build_s", "1.2"),
        ("render_s", "2"),
        ("composite_s", "1.1"),
        ("write_s", "0.2"),
        ("total_s", "4"),
        ("peak_rss_bytes", "2000"),
        ("rank0_rss_bytes", "1000"),
        ("bytes_sent", "400"),
        ("bytes_read", "30"),
        ("bricks", "64"),
        ("speedup", "1.500000"),
        ("efficiency", "0.750000"),
        ("weak_efficiency", ""),
    ] {
        assert_eq!(r2[k], v, "column {k}");
    }
    // The critical path: rank 1 ends last (1.5 + 1.1), 0.6 after the slowest render.
    assert!(close(r2["composite_path_s"].parse().unwrap(), 0.6, 1e-12), "{}", r2["composite_path_s"]);
    assert_eq!(rows[2]["speedup"], "3.000000");
    assert_eq!(rows[2]["efficiency"], "0.750000");
    assert_eq!(rows[0]["composite_path_s"], rows[0]["composite_s"], "one rank: the phase itself");
    nontrivial_png(&out.join("phases.png"));
    nontrivial_png(&out.join("speedup.png"));
    // No ranks x threads sweep: no heat map, and the summary says so.
    assert!(!out.join("hybrid.png").exists());
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("hybrid.png not written"), "{md}");
    assert!(md.contains("| 2 | demo | 128x128 | 2 | 1 | 2 |"), "{md}");
    assert!(md.contains("4 cores: speed-up 3.00 over 1 core(s), parallel efficiency 0.75"), "{md}");
    assert!(md.contains("4 rank(s) x 1 thread(s) (4 cores)"), "best configuration: {md}");
    // Nothing but the outputs in the directory (no temporaries left).
    assert_eq!(listing(&out), ["phases.png", "scaling.csv", "speedup.png", "summary.md"]);
    // A directory of the same files gives the same CSV; a rerun replaces the outputs.
    let o = scaling(&["report", &s(d.path()), "-o", &s(&out)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(csv_rows(&out.join("scaling.csv")).len(), 3);
}

#[test]
fn report_draws_the_hybrid_heat_map_and_labels_weak_scaling() {
    let d = tempfile::tempdir().unwrap();
    let f = |n: &str| d.path().join(n);
    // A ranks x threads sweep of one image, 5 of 6 cells (4 x 2 missing).
    for (p, t, total) in [(1, 1, 8.0), (1, 2, 4.4), (2, 1, 4.2), (2, 2, 2.5), (4, 1, 2.3)] {
        uniform_run(&f(&format!("h{p}x{t}.jsonl")), "demo", p, t, (512, 512), total);
    }
    // Weak scaling: pixels proportional to cores.
    for (p, img, total) in [(1, (256, 256), 1.0), (2, (512, 256), 1.1), (4, (512, 512), 1.25)] {
        uniform_run(&f(&format!("w{p}.jsonl")), "weak.h5", p, 1, img, total);
    }
    // Two runs concatenated in one file count as two runs.
    let cat = std::fs::read_to_string(f("h1x1.jsonl")).unwrap() + &std::fs::read_to_string(f("h2x2.jsonl")).unwrap();
    std::fs::create_dir(f("more")).unwrap();
    std::fs::write(f("more/cat.jsonl"), cat).unwrap();
    let out = f("out");
    let o = scaling(&["report", &s(d.path()), "-o", &s(&out)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    nontrivial_png(&out.join("hybrid.png"));
    nontrivial_png(&out.join("speedup.png"));
    let rows = csv_rows(&out.join("scaling.csv"));
    assert_eq!(rows.len(), 10, "8 files, one holding two runs");
    let weak: Vec<&str> =
        rows.iter().filter(|r| r["dataset"] == "weak.h5").map(|r| r["weak_efficiency"].as_str()).collect();
    assert_eq!(weak, ["1.000000", "0.909091", "0.800000"]);
    assert!(rows.iter().filter(|r| r["dataset"] == "demo").all(|r| r["weak_efficiency"].is_empty()));
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("## Weak scaling"), "{md}");
    assert!(md.contains("weak.h5 weak, 65536 pixels/core: 1 -> 4 cores, efficiency 0.80"), "{md}");
    assert!(md.contains("hybrid.png: total time over ranks x threads"), "{md}");
    assert!(md.contains("demo 512x512: 4 rank(s) x 1 thread(s) (4 cores), 2.30 s"), "{md}");
    assert!(md.contains("use the fastest repeat"), "{md}");
}

#[test]
fn predict_recovers_the_constants_of_synthetic_runs() {
    let d = tempfile::tempdir().unwrap();
    let t = &TRUTH;
    // Untiled images at P = 1..8, and tiled ones (tile 512) at P = 2, 4:
    // alpha, beta and gamma are then separable.
    for (i, (p, th, img, tile)) in [
        (1, 2, (256, 256), 2048),
        (2, 1, (256, 256), 2048),
        (2, 2, (512, 512), 2048),
        (4, 1, (512, 384), 2048),
        (8, 1, (1024, 1024), 2048),
        (2, 1, (1024, 1024), 512),
        (4, 2, (1536, 1024), 512),
    ]
    .into_iter()
    .enumerate()
    {
        model_run(&d.path().join(format!("c{i}.jsonl")), t, p, th, img, tile);
    }
    let (runs, files) = scaling::load_runs(&[d.path().to_path_buf()]).unwrap();
    assert_eq!((runs.len(), files.len()), (7, 7));
    let m = Model::calibrate(&runs, None).unwrap();
    for (name, got, want) in [
        ("rate", m.rate, t.rate),
        ("alpha", m.alpha, t.alpha),
        ("beta", m.beta, t.beta),
        ("gamma", m.gamma, t.gamma),
        ("c_b", m.build, t.c_b),
        ("c_w", m.write, t.c_w),
        ("w0 + c_w N at 1024^2", m.write_fixed + m.write * 1048576.0, t.c_w * 1048576.0),
        ("load", m.load, t.load),
        ("other", m.other, t.other),
        ("M0", m.memory.unwrap().0, t.m0),
        ("k", m.memory.unwrap().1, t.k),
        ("data", m.data_bytes, t.data),
        ("bricks", m.bricks, t.bricks),
    ] {
        assert!(close(got, want, 1e-6), "{name}: fitted {got}, made with {want}");
    }
    assert!(m.composite_fit.contains("alpha, beta, gamma fitted"), "{}", m.composite_fit);
    // The equations, by hand: 64 ranks x 4 threads, 2048^2 (one tile) and 16384^2 (64 tiles).
    let n: f64 = 2048.0 * 2048.0;
    let pr = m.predict(&Case { ranks: 64, threads: 4, image: (2048, 2048), tile_size: 2048, data_bytes: t.data });
    let bytes = PIXEL_BYTES * n * (1.0 - 1.0 / 64.0);
    assert!(close(pr.render, n / (256.0 * t.rate), 1e-6));
    assert!(close(pr.composite, t.alpha * 6.0 + (t.beta + t.gamma) * bytes, 1e-6), "{}", pr.composite);
    assert!(close(pr.build, t.c_b * t.data / 64.0, 1e-6));
    assert!(close(pr.mem_rank0.unwrap(), t.m0 + t.k * t.data / 64.0 + 24.0 * n / 64.0 + 59.0 * n, 1e-6));
    let n: f64 = 16384.0 * 16384.0;
    let pr = m.predict(&Case { ranks: 4096, threads: 1, image: (16384, 16384), tile_size: 2048, data_bytes: t.data });
    let bytes = PIXEL_BYTES * n * (1.0 - 1.0 / 4096.0);
    assert!(close(pr.composite, t.alpha * 12.0 * 64.0 + t.beta * bytes, 1e-6), "tiled: no gather");
    // 4096 ranks, 4096 bricks: one each.
    assert!(close(pr.render, n / (4096.0 * t.rate), 1e-6));
    let img0 = 5.0 * 24.0 * 2048.0 * 2048.0 + 24.0 * n / 4096.0 + 6.0 * 16384.0 * 2048.0;
    assert!(close(pr.mem_rank0.unwrap(), t.m0 + t.k * t.data / 4096.0 + img0, 1e-6));
    assert_eq!(PIXEL_BYTES, 24.0, "f32 RGB + 3 f32 transmittances (src/image.rs)");

    // The command prints the same constants and a 0% check on every run.
    let o = scaling(&[
        "predict",
        "--calibrate",
        &s(d.path()),
        "--ranks",
        "1,8,64,512,4096",
        "--resolution",
        "2048,16384",
        "--threads",
        "4",
        "--bricks",
        "8192",
    ]);
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{}{}", out, String::from_utf8_lossy(&o.stderr));
    let constant = |name: &str| -> f64 {
        let l = out
            .lines()
            .find(|l| l.trim_start().starts_with(&format!("{name} ")))
            .unwrap_or_else(|| panic!("{name}: {out}"));
        l.split('=').nth(1).unwrap().split_whitespace().next().unwrap().parse().unwrap()
    };
    for (name, want) in
        [("rate", t.rate), ("alpha", t.alpha), ("beta", t.beta), ("gamma", t.gamma), ("c_b", t.c_b), ("c_w", t.c_w)]
    {
        assert!(close(constant(name), want, 1e-6), "{name}: {out}");
    }
    let check: Vec<&str> = out
        .lines()
        .skip_while(|l| !l.starts_with("check:"))
        .skip(2)
        .take_while(|l| !l.starts_with("largest"))
        .collect();
    assert_eq!(check.len(), 7, "{out}");
    for l in &check {
        let errs: Vec<&str> = l.split_whitespace().filter(|w| w.ends_with('%')).collect();
        // render, read+build, (composite: none measured at P = 1), total, RSS.
        assert!(errs.len() >= 4, "{l}");
        assert!(errs.iter().all(|e| *e == "+0.0%" || *e == "-0.0%"), "{l}");
    }
    let table: Vec<&str> = out.lines().skip_while(|l| !l.starts_with("prediction:")).skip(2).take(10).collect();
    assert_eq!(table.len(), 10, "{out}");
    assert!(table[0].split_whitespace().take(4).eq(["1", "4", "4", "2048x2048"]), "{}", table[0]);
    assert!(table[9].split_whitespace().take(5).eq(["4096", "4", "16384", "16384x16384", "64"]), "{}", table[9]);
    assert!(out.contains("data D = 134.2 MB in 8192 bricks"), "--bricks 8192 doubles the data: {out}");
}

#[test]
fn predict_fixes_alpha_when_one_composite_configuration_cannot_separate_it() {
    let d = tempfile::tempdir().unwrap();
    let t = Truth { gamma: TRUTH.beta, ..TRUTH };
    model_run(&d.path().join("a.jsonl"), &t, 1, 1, (256, 256), 2048);
    model_run(&d.path().join("b.jsonl"), &t, 2, 1, (256, 256), 2048);
    let (runs, _) = scaling::load_runs(&[d.path().to_path_buf()]).unwrap();
    let m = Model::calibrate(&runs, None).unwrap();
    assert!(m.composite_fit.contains("not separable"), "{}", m.composite_fit);
    // All of the one run's composite in alpha, none in beta.
    let comp = t.alpha + 2.0 * t.beta * 24.0 * 65536.0 * 0.5;
    assert!(close(m.alpha, comp, 1e-9) && m.beta == 0.0, "{} {}", m.alpha, m.beta);
    // --alpha: beta from what is left (= the truth), gamma = beta.
    let m = Model::calibrate(&runs, Some(t.alpha)).unwrap();
    assert!(close(m.beta, t.beta, 1e-6) && close(m.gamma, t.beta, 1e-6), "{} {}", m.beta, m.gamma);
    // Untiled runs at two images: alpha and beta (= gamma) fitted.
    model_run(&d.path().join("c.jsonl"), &t, 4, 1, (1024, 512), 2048);
    let (runs, _) = scaling::load_runs(&[d.path().to_path_buf()]).unwrap();
    let m = Model::calibrate(&runs, None).unwrap();
    assert!(close(m.alpha, t.alpha, 1e-6) && close(m.beta, t.beta, 1e-6) && m.gamma == m.beta, "{m:?}");
    // Only one rank: nothing to fit the composite from.
    let one = tempfile::tempdir().unwrap();
    model_run(&one.path().join("a.jsonl"), &t, 1, 1, (256, 256), 2048);
    let o = scaling(&["predict", "--calibrate", &s(one.path())]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("2 ranks or more"));
}

#[test]
fn report_and_predict_read_real_metrics_of_a_two_rank_run() {
    let d = tempfile::tempdir().unwrap();
    let f = |n: &str| s(&d.path().join(n));
    let runs = [(2, "m2.jsonl", "a2.png", "128"), (0, "m1.jsonl", "a1.png", "128"), (2, "m2b.jsonl", "b2.png", "256")];
    for (ranks, m, png, res) in runs {
        let run = run_bounded(
            brickcast_cmd(
                ranks,
                &["render", "demo", "--resolution", res, "--threads", "1", "-q", "-o", &f(png), "--metrics", &f(m)],
            ),
            180.0,
        );
        assert_eq!(run.code, Some(0), "{}", run.stderr);
    }
    let out = d.path().join("report");
    let o = scaling(&["report", &f("m1.jsonl"), &f("m2.jsonl"), &f("m2b.jsonl"), "-o", &s(&out)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = csv_rows(&out.join("scaling.csv"));
    assert_eq!(rows.len(), 3);
    let r2 = rows.iter().find(|r| r["ranks"] == "2" && r["image"] == "128x128").unwrap();
    let recs: Vec<serde_json::Value> =
        std::fs::read_to_string(f("m2.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let max = |k: &str| recs.iter().map(|r| r["phases_s"][k].as_f64().unwrap()).fold(0.0, f64::max);
    assert_eq!(r2["total_s"].parse::<f64>().unwrap(), max("total"));
    assert_eq!(r2["render_s"].parse::<f64>().unwrap(), max("render"));
    let sent: u64 = recs.iter().map(|r| r["bytes_sent"].as_u64().unwrap()).sum();
    assert_eq!(r2["bytes_sent"], sent.to_string());
    assert!(sent > 0, "binary swap sends pixels");
    nontrivial_png(&out.join("phases.png"));
    nontrivial_png(&out.join("speedup.png"));
    let o = scaling(&["predict", "--calibrate", &f("m1.jsonl"), &f("m2.jsonl"), &f("m2b.jsonl"), "--ranks", "1,8,64"]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{text}{}", String::from_utf8_lossy(&o.stderr));
    assert!(text.contains("rate  = ") && text.contains("check:") && text.contains("prediction:"), "{text}");
    // The model at P <= 2 against the measurements: printed, within reason
    // for a 2-core machine shared with others (not asserted tightly).
    eprintln!("{text}");
}

#[test]
fn bad_inputs_are_refused_naming_the_file_and_line() {
    let d = tempfile::tempdir().unwrap();
    let f = |n: &str| d.path().join(n);
    uniform_run(&f("good.jsonl"), "demo", 2, 1, (64, 64), 1.0);
    let good = std::fs::read_to_string(f("good.jsonl")).unwrap();
    let fails = |args: &[&str], want: &[&str]| {
        let o = scaling(args);
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
        for w in want {
            assert!(err.contains(w), "{args:?}: expected '{w}' in: {err}");
        }
    };
    // A malformed line: the file and its line number.
    std::fs::write(f("bad.jsonl"), format!("{good}{{\"rank\": 0, \"ranks\": \n")).unwrap();
    let bad = s(&f("bad.jsonl"));
    fails(&["report", &bad, "-o", &s(&f("o1"))], &[&format!("{bad}:3:"), "malformed JSON"]);
    assert!(!f("o1").exists(), "nothing created on a bad input");
    fails(&["predict", "--calibrate", &bad], &[&format!("{bad}:3:")]);
    // A record without a field the report needs.
    let no_threads = good.lines().next().unwrap().replace("\"threads\":1,", "");
    std::fs::write(f("nothreads.jsonl"), format!("\n{no_threads}\n")).unwrap();
    fails(&["report", &s(&f("nothreads.jsonl")), "-o", &s(&f("o2"))], &["nothreads.jsonl:2:", "no field 'threads'"]);
    // Not UTF-8.
    std::fs::write(f("bin.jsonl"), b"\xff\xfe\x00\n").unwrap();
    fails(&["report", &s(&f("bin.jsonl")), "-o", &s(&f("o3"))], &["bin.jsonl:1:"]);
    // A run missing a rank's record.
    std::fs::write(f("half.jsonl"), good.lines().next().unwrap()).unwrap();
    fails(&["report", &s(&f("half.jsonl")), "-o", &s(&f("o4"))], &["half.jsonl:1-1:", "incomplete run"]);
    // Unreadable and absent inputs.
    fails(&["report", &s(&f("absent.jsonl")), "-o", &s(&f("o5"))], &["absent.jsonl", "cannot read"]);
    // An empty result set.
    std::fs::create_dir(f("empty")).unwrap();
    std::fs::write(f("empty/blank.jsonl"), "\n\n").unwrap();
    fails(&["report", &s(&f("empty")), "-o", &s(&f("o6"))], &["no metrics records"]);
    // -o an existing regular file: refused, the file unchanged.
    std::fs::write(f("taken.txt"), "keep").unwrap();
    fails(&["report", &s(&f("good.jsonl")), "-o", &s(&f("taken.txt"))], &["taken.txt", "not a directory"]);
    assert_eq!(std::fs::read_to_string(f("taken.txt")).unwrap(), "keep");
    // An output that is an input: refused, the input unchanged, no temporaries left.
    std::fs::create_dir(f("dir")).unwrap();
    std::fs::write(f("dir/scaling.csv"), &good).unwrap();
    fails(&["report", &s(&f("dir/scaling.csv")), "-o", &s(&f("dir"))], &["scaling.csv", "would replace an input file"]);
    assert_eq!(std::fs::read_to_string(f("dir/scaling.csv")).unwrap(), good);
    assert_eq!(listing(&f("dir")), ["scaling.csv"]);
    // Bad predict flags.
    fails(&["predict", "--calibrate", &s(&f("good.jsonl")), "--ranks", "1,0"], &["--ranks '1,0'"]);
    fails(&["predict", "--calibrate", &s(&f("good.jsonl")), "--resolution", "2048,x"], &["--resolution"]);
    // Negative numbers reach the checks that name their flag.
    fails(&["predict", "--calibrate", &s(&f("good.jsonl")), "--ranks", "-1"], &["--ranks '-1'"]);
    fails(&["predict", "--calibrate", &s(&f("good.jsonl")), "--alpha", "-1"], &["--alpha -1"]);
    fails(&["predict", "--calibrate", &s(&f("good.jsonl")), "--alpha", "nan"], &["--alpha NaN"]);
    for flag in ["--threads", "--tile-size", "--bricks"] {
        let o = scaling(&["predict", "--calibrate", &s(&f("good.jsonl")), flag, "-2"]);
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(!o.status.success() && err.contains(&format!("'{flag} <")), "{flag} -2: {err}");
    }
    // Runs of two datasets need --dataset.
    uniform_run(&f("other.jsonl"), "other.h5", 2, 1, (64, 64), 1.0);
    fails(&["predict", "--calibrate", &s(&f("good.jsonl")), &s(&f("other.jsonl"))], &["several datasets", "--dataset"]);
    let o = scaling(&["predict", "--calibrate", &s(&f("good.jsonl")), &s(&f("other.jsonl")), "--dataset", "other.h5"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn image_buffer_model_matches_the_documented_bounds() {
    // Untiled 128^2 at P = 2: rank 0 its band and the whole image (59 B a pixel).
    let n = 128.0 * 128.0;
    let (r0, r1) = scaling::image_bytes(2, (128, 128), 2048);
    assert_eq!(r0, 24.0 * n / 2.0 + 59.0 * n);
    assert!(close(r1, 1.5 * 24.0 * n * 2f64.powf(-2.0 / 3.0), 1e-12));
    // Tiled 16384^2 at P = 64, tile 2048: 5 tiles in flight (503 MB) + its
    // share (101 MB), as brickcast's own estimate.
    let (_, r1) = scaling::image_bytes(64, (16384, 16384), 2048);
    assert!((600e6..610e6).contains(&r1), "{r1}");
    let est = brickcast::budget::image_bytes(16384, 16384, 2048, 64, false) as f64;
    assert!((r1 - est).abs() <= 1e-3 * est, "model {r1} against the budget's {est}");
    assert_eq!(scaling::tiles_of((4096, 2048), 2048), 2);
    assert_eq!(scaling::tiles_of((2048, 2048), 2048), 1);
}

/// `brickcast scaling ARGS` bounded in time, with its address space capped
/// at 4 GiB (so a reader that grows without end fails fast instead of
/// taking the shared machine's memory).
fn scaling_bounded(args: &[&str]) -> Bounded {
    use std::os::unix::process::CommandExt;
    let mut c = std::process::Command::new(brickcast_exe());
    c.arg("scaling").args(args);
    // SAFETY: setrlimit is async-signal-safe; nothing else runs in the child.
    unsafe {
        c.pre_exec(|| {
            let r = libc::rlimit { rlim_cur: 4 << 30, rlim_max: 4 << 30 };
            libc::setrlimit(libc::RLIMIT_AS, &r);
            Ok(())
        });
    }
    run_bounded(c, 60.0)
}

#[test]
fn report_refuses_devices_fifos_and_files_over_256_mib() {
    let d = tempfile::tempdir().unwrap();
    let f = |n: &str| d.path().join(n);
    let one_line = |b: &Bounded, want: &[&str]| {
        assert_eq!(b.code, Some(1), "exit {:?}: {}", b.code, b.stderr);
        assert_eq!(b.stderr.trim_end().lines().count(), 1, "one line: {}", b.stderr);
        for w in want {
            assert!(b.stderr.contains(w), "expected '{w}' in: {}", b.stderr);
        }
        assert!(b.max_rss < 1024 << 20, "peak RSS {} MB", b.max_rss >> 20);
        eprintln!("refused in {:.2} s, max RSS {} MB: {}", b.secs, b.max_rss >> 20, b.stderr.trim_end());
    };
    // A device that never ends.
    let b = scaling_bounded(&["report", "/dev/zero", "-o", &s(&f("o1"))]);
    one_line(&b, &["/dev/zero", "not a regular file"]);
    // A file over the cap (sparse: no disk used).
    let big = f("big.jsonl");
    std::fs::File::create(&big).unwrap().set_len((256 << 20) + 1).unwrap();
    let b = scaling_bounded(&["report", &s(&big), "-o", &s(&f("o2"))]);
    one_line(&b, &["big.jsonl", "256 MiB"]);
    // A FIFO named *.jsonl in a directory: refused, not read (which blocks).
    std::fs::create_dir(f("dir")).unwrap();
    uniform_run(&f("dir/good.jsonl"), "demo", 1, 1, (64, 64), 1.0);
    let fifo = std::ffi::CString::new(s(&f("dir/pipe.jsonl"))).unwrap();
    // SAFETY: a valid C string.
    assert_eq!(unsafe { libc::mkfifo(fifo.as_ptr(), 0o600) }, 0);
    let b = scaling_bounded(&["report", &s(&f("dir")), "-o", &s(&f("o3"))]);
    one_line(&b, &["pipe.jsonl", "not a regular file"]);
}

/// Add the node's fields to every record of a metrics file.
fn with_node(path: &Path, node_cores: usize, ranks_per_node: usize) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut out = String::new();
    for l in text.lines() {
        let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
        v["node_cores"] = serde_json::json!(node_cores);
        v["ranks_per_node"] = serde_json::json!(ranks_per_node);
        out += &v.to_string();
        out.push('\n');
    }
    std::fs::write(path, out).unwrap();
}

#[test]
fn oversubscribed_runs_are_marked_and_left_out_of_speedups() {
    let d = tempfile::tempdir().unwrap();
    let f = |n: &str| d.path().join(n);
    // A 2-core node: 1 and 2 ranks fit, 4 ranks (and 2 x 2 threads) do not.
    for (p, t, total) in [(1, 1, 6.0), (2, 1, 3.2), (4, 1, 4.7), (2, 2, 4.0)] {
        let n = f(&format!("p{p}x{t}.jsonl"));
        uniform_run(&n, "demo", p, t, (128, 128), total);
        with_node(&n, 2, p);
    }
    // Old records, without the fields: kept, the node unknown.
    uniform_run(&f("old1.jsonl"), "old.h5", 1, 1, (64, 64), 4.0);
    uniform_run(&f("old2.jsonl"), "old.h5", 2, 1, (64, 64), 2.5);
    let out = f("report");
    let o = scaling(&["report", &s(d.path()), "-o", &s(&out)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = csv_rows(&out.join("scaling.csv"));
    let row = |ds: &str, p: &str, t: &str| {
        rows.iter().find(|r| r["dataset"] == ds && r["ranks"] == p && r["threads"] == t).unwrap().clone()
    };
    let r4 = row("demo", "4", "1");
    assert_eq!((r4["node_cores"].as_str(), r4["oversubscribed"].as_str()), ("2", "yes"));
    assert_eq!((r4["speedup"].as_str(), r4["efficiency"].as_str()), ("", ""), "left out");
    assert_eq!(row("demo", "2", "2")["oversubscribed"], "yes");
    let r2 = row("demo", "2", "1");
    assert_eq!(r2["oversubscribed"], "no");
    assert_eq!((r2["speedup"].as_str(), r2["efficiency"].as_str()), ("1.875000", "0.937500"));
    let old = row("old.h5", "2", "1");
    assert_eq!((old["node_cores"].as_str(), old["oversubscribed"].as_str()), ("", "unknown"));
    assert_eq!(old["speedup"], "1.600000", "old records still count");
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("| demo | 128x128 | 4 | 1 | 4 (oversubscribed) | 2 |"), "{md}");
    assert!(md.contains("| demo | 128x128 | 2 | 1 | 2 | 2 |"), "{md}");
    assert!(md.contains("| old.h5 | 64x64 | 2 | 1 | 2 | ? |"), "{md}");
    assert!(md.contains("2 cores: speed-up 1.88 over 1 core(s), parallel efficiency 0.94"), "{md}");
    assert!(!md.contains("4 cores: speed-up"), "{md}");
    assert!(md.contains("2 oversubscribed run(s) left out"), "{md}");
    assert!(md.contains("old.h5 64x64 (strong scaling): 2 cores: speed-up 1.60"), "{md}");
    nontrivial_png(&out.join("speedup.png"));
    nontrivial_png(&out.join("phases.png"));
    // The cost model is not fitted to oversubscribed runs.
    let o = scaling(&["predict", "--calibrate", &s(&f("p1x1.jsonl")), &s(&f("p4x1.jsonl"))]);
    let text = String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
    assert!(text.contains("oversubscribed"), "{text}");
}
