//! Operational promises measured independently of brickcast's own counters
//! (issue 10): bytes read, against the data's size on disk and the kernel's
//! count of bytes delivered (`rchar`), and peak resident memory per rank
//! (`wait4` rusage), both taken by `brickcast-measure` around each rank.

use crate::common::*;
use std::path::Path;

/// One rank's measures: (peak RSS bytes, bytes delivered by read calls).
#[derive(Debug, Clone, Copy)]
struct Measured {
    rss: f64,
    rchar: f64,
}

/// Run brickcast on `ranks` (0: one process) wrapped by brickcast-measure;
/// returns the per-rank measures and the rank-0 log.
fn measured(dir: &Path, ranks: usize, args: &[&str]) -> (Vec<Measured>, String) {
    measured_env(dir, ranks, args, &[])
}

/// [`measured`] with environment variables set for brickcast.
fn measured_env(dir: &Path, ranks: usize, args: &[&str], env: &[(&str, &str)]) -> (Vec<Measured>, String) {
    let prefix = dir.join("m").display().to_string();
    let bin = env!("CARGO_BIN_EXE_brickcast");
    let mut wrapped = vec![prefix.as_str(), "--", bin];
    wrapped.extend_from_slice(args);
    let mut cmd = mpi_cmd(ranks, env!("CARGO_BIN_EXE_brickcast-measure"), &wrapped);
    for (k, v) in env {
        cmd.env(k, v);
    }
    let run = run_bounded(cmd, 300.0);
    assert_eq!(run.code, Some(0), "{args:?} on {ranks} ranks: {}", run.stderr);
    let n = ranks.max(1);
    let rows = (0..n)
        .map(|r| {
            let text = std::fs::read_to_string(format!("{prefix}.{r}")).expect("a report per rank");
            let get = |k: &str| -> f64 {
                text.lines().find_map(|l| l.strip_prefix(k).map(|v| v.trim().parse().unwrap())).unwrap()
            };
            assert_eq!(get("status"), 0.0);
            Measured { rss: get("maxrss_kb") * 1024.0, rchar: get("rchar") }
        })
        .collect();
    (rows, run.stderr)
}

/// Column `col` of the per-rank table in a log (header `rank  load_s ...`).
fn table_column(log: &str, col: &str) -> Vec<f64> {
    let mut lines = log.lines().skip_while(|l| !l.starts_with("rank "));
    let header: Vec<&str> = lines.next().expect("the per-rank table").split_whitespace().collect();
    let i = header.iter().position(|h| *h == col).unwrap();
    lines
        .take_while(|l| l.split_whitespace().next().map(|w| w.parse::<usize>().is_ok()).unwrap_or(false))
        .map(|l| l.split_whitespace().nth(i).unwrap().parse().unwrap())
        .collect()
}

/// Bytes of a dataset's elements, from its shape and type (the test's own reading).
fn dataset_bytes(file: &Path, name: &str) -> f64 {
    brickcast::data::h5util::disable_file_locking();
    let f = hdf5::File::open(file).unwrap();
    let ds = f.dataset(name).unwrap();
    (ds.size() * ds.dtype().unwrap().size()) as f64
}

#[test]
fn bytes_read_are_bounded_on_both_sides_by_independent_measures() {
    let Some(u) = shared_path("reference/data/u128.h5") else { return };
    let field = dataset_bytes(&u, "/grids/grid_0000/density");
    assert_eq!(field, 128f64.powi(3) * 8.0);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("u.png").display().to_string();
    let us = u.display().to_string();
    for ranks in [0usize, 2, 3] {
        let args = ["render", &us, "--resolution", "32", "--threads", "1", "--bounds=-4,0", "-o", &out];
        let (m, log) = measured(dir.path(), ranks, &args);
        let ours: Vec<f64> = table_column(&log, "MB_read").iter().map(|mb| mb * 1e6).collect();
        let p = ranks.max(1) as f64;
        assert_eq!(ours.len(), m.len());
        let total: f64 = ours.iter().sum();
        eprintln!(
            "P={p}: counter {ours:?}, OS rchar {:?}, field {field}",
            m.iter().map(|x| x.rchar).collect::<Vec<_>>()
        );
        if ranks == 0 {
            assert!(
                (total - field).abs() <= 0.001 * field,
                "one process reads the field exactly once: {total} vs {field}"
            );
        }
        // Nothing skipped; each rank a share (plus the ghost shell's chunk layer: 8 cells of 128 per face).
        assert!(total >= field * 0.999, "P={p}: {total} bytes read in all, the field is {field}");
        for (r, (&c, os)) in ours.iter().zip(&m).enumerate() {
            assert!(c >= 0.9 * field / p, "P={p} rank {r}: read {c}, below its share {}", field / p);
            assert!(c <= 1.35 * field / p, "P={p} rank {r}: read {c}, above 1.35 x its share {}", field / p);
            // The kernel delivered at least what the counter says was decoded.
            assert!(os.rchar >= 0.999 * c, "P={p} rank {r}: the OS delivered {} bytes, the counter says {c}", os.rchar);
            // Each byte read about once (was 128 x with HDF5's sieve buffer
            // refilled per small hyperslab row).
            assert!(os.rchar <= 1.1 * c + 0.25e6, "P={p} rank {r}: {} bytes delivered for {c}", os.rchar);
        }
    }
}

#[test]
fn peak_memory_of_tiled_renders_is_bounded_per_rank() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("big.png").display().to_string();
    let raw = dir.path().join("big.npy").display().to_string();
    let (w, tile) = (1536usize, 256usize);
    let res = format!("{w}x{w}");
    let common = ["render", "demo", "--max-level", "2", "--threads", "1", "--tile-size", "256"];
    let mut image_parts = Vec::new();
    for ranks in [2usize, 4] {
        let small = [&common[..], &["--resolution", "64", "-o", &out, "--raw", &raw]].concat();
        let (base, _) = measured(dir.path(), ranks, &small);
        let big = [&common[..], &["--resolution", &res, "-o", &out, "--raw", &raw]].concat();
        let (m, log) = measured(dir.path(), ranks, &big);
        let reported: Vec<f64> = table_column(&log, "img_MB").iter().map(|mb| mb * 1e6).collect();
        let share = (w * w * 24) as f64 / ranks as f64;
        let mut worst: f64 = 0.0;
        for r in 0..ranks {
            let part = m[r].rss - base[r].rss;
            let estimate = brickcast::budget::image_bytes(w, w, tile, ranks, r == 0) as f64;
            eprintln!(
                "P={ranks} rank {r}: peak RSS {:.1} MB (small image {:.1} MB): image part {:.1} MB; share {:.1} MB; estimate {:.1} MB; self-reported {:.1} MB",
                m[r].rss / 1e6,
                base[r].rss / 1e6,
                part / 1e6,
                share / 1e6,
                estimate / 1e6,
                reported[r] / 1e6
            );
            // It must hold its share (every pixel of it is written), and
            // no more than the budget's estimate, which counts the tile,
            // compositing, gather and writer buffers.
            assert!(part >= 0.6 * share, "P={ranks} rank {r}: image part {part} below its share {share}");
            assert!(part <= 1.2 * estimate + 4e6, "P={ranks} rank {r}: image part {part} over the estimate {estimate}");
            // The self-report counts the same buffers, within a factor.
            assert!(
                reported[r] >= 0.5 * part && reported[r] <= 2.0 * part + 4e6,
                "P={ranks} rank {r}: reported {} vs measured {part}",
                reported[r]
            );
            worst = worst.max(part);
        }
        image_parts.push(worst);
    }
    assert!(image_parts[1] < 0.75 * image_parts[0], "per-rank image memory must fall with P: {image_parts:?}");
}

/// Bytes of the rendered field over all grids, from the file's own dataset
/// shapes and types (an upper bound on what one process needs to read).
fn field_bytes_in_file(rel: &str, path: &Path) -> Option<f64> {
    brickcast::data::h5util::disable_file_locking();
    let bytes = |ds: &hdf5::Dataset| (ds.size() * ds.dtype().unwrap().size()) as f64;
    if rel.starts_with("reference/") {
        let f = hdf5::File::open(path).unwrap();
        let g = f.group("grids").unwrap();
        return Some(
            g.member_names().unwrap().iter().map(|n| bytes(&g.dataset(&format!("{n}/density")).unwrap())).sum(),
        );
    }
    if rel.contains("athena") {
        let f = hdf5::File::open(path).unwrap();
        let ds = f.dataset("prim").or_else(|_| f.dataset("hydro")).unwrap();
        return Some(bytes(&ds) / ds.shape()[0] as f64);
    }
    if rel.contains("flash") {
        return Some(bytes(&hdf5::File::open(path).unwrap().dataset("dens").unwrap()));
    }
    if rel.contains("enzo") {
        let dir = path.parent().unwrap();
        let mut total = 0.0;
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            if !e.file_name().to_string_lossy().contains(".cpu") {
                continue;
            }
            let f = hdf5::File::open(e.path()).unwrap();
            for g in f.member_names().unwrap() {
                if let Ok(ds) = f.dataset(&format!("{g}/Density")) {
                    total += bytes(&ds);
                }
            }
        }
        return Some(total);
    }
    None
}

#[test]
fn os_bytes_delivered_are_the_field_data_plus_stated_metadata() {
    check_os_bytes(&[0, 2, 3], &[], "independent");
}

#[test]
fn os_bytes_bound_holds_with_a_tiny_sieve_buffer_and_chunk_cache() {
    // The bound must not depend on HDF5's buffer defaults (or on ours: no
    // sieve buffer): a 256-byte sieve buffer and a one-slot 1 KiB chunk cache.
    check_os_bytes(
        &[0],
        &[("BRICKCAST_HDF5_SIEVE_BYTES", "256"), ("BRICKCAST_HDF5_CHUNK_CACHE", "1,1024")],
        "independent",
    );
}

#[test]
fn collective_reads_deliver_each_byte_about_once_and_change_no_image() {
    // MPI-IO aggregation moves reads between ranks (an aggregator reads for
    // the others), so the bound is on the sum over ranks; and every image
    // must be bit-identical to the independent one at the same P.
    check_os_bytes(&[1, 2, 3], &[], "collective");
}

fn check_os_bytes(rank_counts: &[usize], env: &[(&str, &str)], io: &str) {
    let sets = RENDERABLE_3D;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o.png").display().to_string();
    for rel in sets {
        let Some(path) = shared_path(rel) else { continue };
        let ps = path.display().to_string();
        let grids = brickcast::data::open(&ps).unwrap().hierarchy.grids.len() as f64;
        // The metadata allowance: 0.3 MB for the process's own start-up
        // reads and HDF5's superblock, heaps and B-trees, plus 4 KB per
        // dataset opened (object headers): one per grid for Enzo and grid
        // patches, one for the block-array formats (Athena++, FLASH, Chombo).
        let datasets = if rel.contains("enzo") || rel.starts_with("reference/") { grids } else { 1.0 };
        let allowance = 0.3e6 + 4096.0 * datasets;
        let mut one_rank = 0.0;
        for &ranks in rank_counts {
            let raw = dir.path().join(format!("{io}.npy")).display().to_string();
            let args = ["render", &ps, "--resolution", "32", "--threads", "1", "-o", &out, "--raw", &raw, "--io", io];
            let (m, log) = measured_env(dir.path(), ranks, &args, env);
            if io == "collective" {
                assert!(log.contains("collective read of '"), "{rel} P={ranks}: no collective read was made: {log}");
                let ind = dir.path().join("independent.npy").display().to_string();
                let args = ["render", &ps, "--resolution", "32", "--threads", "1", "--raw", &ind, "-q"];
                let run = run_bounded(mpi_cmd(ranks, env!("CARGO_BIN_EXE_brickcast"), &args), 120.0);
                assert_eq!(run.code, Some(0), "{}", run.stderr);
                assert!(
                    std::fs::read(&ind).unwrap() == std::fs::read(&raw).unwrap(),
                    "{rel} P={ranks}: collective reads changed the image"
                );
                let ours: Vec<f64> = table_column(&log, "MB_read").iter().map(|mb| mb * 1e6).collect();
                let total: f64 = ours.iter().sum();
                let os: f64 = m.iter().map(|x| x.rchar).sum();
                eprintln!("{rel} P={ranks} collective: field bytes {total}, OS {os} (allowance {allowance} per rank)");
                assert!(
                    os <= 1.1 * total + ranks as f64 * allowance,
                    "{rel} P={ranks}: collective reads delivered {os} bytes for {total} of field data"
                );
                // Nothing skipped: the ranks together took at least the
                // field bytes that one process needs.
                if let Some(field) = field_bytes_in_file(rel, &path) {
                    assert!(os >= 0.5 * field, "{rel} P={ranks}: only {os} bytes delivered of a {field}-byte field");
                }
                if ranks == 1 {
                    one_rank = total;
                }
                assert!(
                    total >= 0.999 * one_rank,
                    "{rel} P={ranks}: {total} field bytes in all, one rank needs {one_rank}"
                );
                continue;
            }
            let ours: Vec<f64> = table_column(&log, "MB_read").iter().map(|mb| mb * 1e6).collect();
            let os_logged: Vec<f64> = table_column(&log, "OS_MB").iter().map(|mb| mb * 1e6).collect();
            let total: f64 = ours.iter().sum();
            eprintln!(
                "{rel} P={} {env:?}: field bytes per rank {ours:?}, OS {:?} (allowance {allowance})",
                ranks.max(1),
                m.iter().map(|x| x.rchar).collect::<Vec<_>>()
            );
            if ranks == 0 {
                one_rank = total;
                if let Some(field) = field_bytes_in_file(rel, &path) {
                    assert!(total <= field * 1.0001 + 100.0, "{rel}: one process read {total} of a {field}-byte field");
                    assert!(total >= 0.5 * field, "{rel}: one process read only {total} of a {field}-byte field");
                }
            } else {
                assert!(total >= 0.999 * one_rank, "{rel} P={ranks}: {total} bytes in all, one rank reads {one_rank}");
            }
            for (r, x) in m.iter().enumerate() {
                assert!(
                    x.rchar >= 0.999 * ours[r],
                    "{rel} P={ranks} rank {r}: OS {} below the counter {}",
                    x.rchar,
                    ours[r]
                );
                assert!(
                    x.rchar <= 1.1 * ours[r] + allowance,
                    "{rel} P={ranks} rank {r}: the OS delivered {} bytes for {} of field data",
                    x.rchar,
                    ours[r]
                );
                // The run's own report of the OS count agrees with the wrapper's.
                assert!(
                    (os_logged[r] - x.rchar).abs() <= 0.02 * x.rchar + 0.1e6,
                    "{rel}: logged OS_MB {} vs {}",
                    os_logged[r],
                    x.rchar
                );
            }
        }
    }
}

#[test]
fn peak_memory_per_cell_is_at_most_twice_the_float32_field() {
    // Issue 12: peak RSS <= 2 x the field's float32 size + the image
    // buffers, over the process's own baseline (a tiny dataset, same image).
    let dir = tempfile::tempdir().unwrap();
    let big = dir.path().join("u256.h5");
    let tiny = dir.path().join("u8.h5");
    for (n, p) in [(256, &big), (8, &tiny)] {
        let run = run_bounded(
            brickcast_cmd_of(env!("CARGO_BIN_EXE_brickcast-gen"), &["uniform", &n.to_string(), p.to_str().unwrap()]),
            120.0,
        );
        assert_eq!(run.code, Some(0), "{}", run.stderr);
    }
    let field = 256f64.powi(3) * 4.0;
    let out = dir.path().join("o.png").display().to_string();
    for ranks in [0usize, 2] {
        let spec = |p: &Path| format!("{}:/density", p.display());
        let args = |s: &str| {
            vec![
                "render".to_string(),
                s.to_string(),
                "--resolution".into(),
                "256".into(),
                "--threads".into(),
                "1".into(),
                "-o".into(),
                out.clone(),
            ]
        };
        let a_big = args(&spec(&big));
        let a_tiny = args(&spec(&tiny));
        let (m, _) = measured(dir.path(), ranks, &a_big.iter().map(String::as_str).collect::<Vec<_>>());
        let (base, _) = measured(dir.path(), ranks, &a_tiny.iter().map(String::as_str).collect::<Vec<_>>());
        let p = ranks.max(1) as f64;
        for r in 0..m.len() {
            let image = brickcast::budget::image_bytes(256, 256, 2048, ranks.max(1), r == 0) as f64;
            let part = m[r].rss - base[r].rss;
            eprintln!(
                "P={p} rank {r}: peak RSS {:.1} MB, baseline {:.1} MB, field share {:.1} MB, image {:.1} MB",
                m[r].rss / 1e6,
                base[r].rss / 1e6,
                field / p / 1e6,
                image / 1e6
            );
            assert!(
                part <= 2.0 * field / p + image,
                "P={p} rank {r}: {part} bytes over the baseline for a {field}-byte field"
            );
            assert!(part >= 0.9 * field / p, "P={p} rank {r}: {part} bytes cannot hold its share of the field");
        }
    }
}

fn brickcast_cmd_of(prog: &str, args: &[&str]) -> std::process::Command {
    mpi_cmd(0, prog, args)
}

#[test]
fn tiled_distributed_projections_hold_no_image_and_equal_the_untiled_one() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    // Agreement: tiles of 32 at P = 1 and 3 against one untiled process,
    // for the integral and the maximum; the FITS file too.
    for method in ["integrate", "max"] {
        let base = ["project", "demo", "--resolution", "100x80", "--method", method, "-q"];
        let one = p(&format!("{method}-one.npy"));
        let run = run_bounded(brickcast_cmd(0, &[&base[..], &["--raw", &one]].concat()), 120.0);
        assert_eq!(run.code, Some(0), "{}", run.stderr);
        let (_, want) = read_npy(Path::new(&one));
        for ranks in [0, 3] {
            let (raw, fits) = (p(&format!("{method}-{ranks}.npy")), p(&format!("{method}-{ranks}.fits")));
            let png = p("t.png");
            let args = [&base[..], &["--tile-size", "32", "--raw", &raw, "--fits", &fits, "-o", &png]].concat();
            let run = run_bounded(brickcast_cmd(ranks, &args), 120.0);
            assert_eq!(run.code, Some(0), "{}", run.stderr);
            let (shape, got) = read_npy(Path::new(&raw));
            assert_eq!(shape, vec![80, 100]);
            let errs = max_rel_to_peak(&got, &want, 1);
            assert!(errs[0] < 1e-6, "{method} tiled on {ranks} ranks: {errs:?}");
            let mut f = fitsio::FitsFile::open(&fits).unwrap();
            let hdu = f.primary_hdu().unwrap();
            let data: Vec<f64> = hdu.read_image(&mut f).unwrap();
            for r in 0..80 {
                for c in 0..100 {
                    let (a, b) = (data[(79 - r) * 100 + c], want[r * 100 + c]);
                    assert!((a - b).abs() <= 1e-6 * b.abs().max(1e-30), "{method} FITS ({r}, {c}): {a} vs {b}");
                }
            }
        }
    }
    // Memory: a 2048^2 projection in tiles of 256 on 2 ranks keeps every
    // rank within 16 MB of a 256^2 projection's peak (rank 0 holds one tile
    // and one PNG strip); untiled, rank 0 holds the image (over 100 MB more).
    let (bp, bn) = (p("big.png"), p("big.npy"));
    let out = ["-o", bp.as_str(), "--raw", bn.as_str(), "--threads", "1"];
    let rss = |res: &str, tile: &str| -> Vec<f64> {
        let args = [&["project", "demo", "--resolution", res, "--tile-size", tile][..], &out[..]].concat();
        let (m, _) = measured(dir.path(), 2, &args);
        m.iter().map(|x| x.rss).collect()
    };
    let base = rss("256x256", "2048");
    let tiled = rss("2048x2048", "256");
    let whole = rss("2048x2048", "4096");
    eprintln!("peak RSS per rank: 256^2 {base:?}, 2048^2 tiled {tiled:?}, untiled {whole:?}");
    for r in 0..2 {
        assert!(tiled[r] <= base[r] + 16e6, "rank {r}: tiled peak {} vs a 256^2 run's {}", tiled[r], base[r]);
    }
    assert!(whole[0] >= base[0] + 100e6, "the untiled run should hold the image: {} vs {}", whole[0], base[0]);
    // The tiled PNG is the whole image.
    assert_eq!(image::open(p("big.png")).unwrap().to_rgb8().dimensions(), (2048, 2048));
}

#[test]
fn metrics_records_agree_with_the_operating_system() {
    let Some(u) = shared_path("reference/data/u128.h5") else { return };
    let dir = tempfile::tempdir().unwrap();
    let (png, jsonl) =
        (dir.path().join("o.png").display().to_string(), dir.path().join("m.jsonl").display().to_string());
    let us = u.display().to_string();
    let args = [
        "render",
        us.as_str(),
        "--resolution",
        "48",
        "--threads",
        "1",
        "-o",
        png.as_str(),
        "--metrics",
        jsonl.as_str(),
    ];
    let (m, log) = measured(dir.path(), 2, &args);
    let recs: Vec<serde_json::Value> =
        std::fs::read_to_string(&jsonl).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(recs.len(), 2, "one record per rank");
    let ours = table_column(&log, "MB_read");
    for (r, rec) in recs.iter().enumerate() {
        assert_eq!(rec["rank"], r);
        assert_eq!(rec["ranks"], 2);
        assert_eq!(rec["threads"], 1);
        assert_eq!(rec["image"], serde_json::json!([48, 48]));
        assert!(rec["mpi"].as_str().unwrap().contains("Open MPI") && !rec["mpi"].as_str().unwrap().contains('\0'));
        assert!(rec["git_revision"].as_str().unwrap().len() >= 7);
        assert!(rec["phases_s"]["total"].as_f64().unwrap() >= rec["phases_s"]["render"].as_f64().unwrap());
        // Our counter, as the table reports it; the OS's, as the wrapper measured it.
        let b = rec["bytes_read"].as_f64().unwrap();
        assert!((b / 1e6 - ours[r]).abs() < 1e-3, "rank {r}: {b} vs the table's {} MB", ours[r]);
        let os = rec["os_bytes_read"].as_f64().unwrap();
        assert!(
            os >= 0.999 * b && os <= m[r].rchar * 1.001 + 1.0,
            "rank {r}: OS bytes {os}, ours {b}, wrapper {}",
            m[r].rchar
        );
        assert!(os >= 0.98 * m[r].rchar - 0.1e6, "rank {r}: OS bytes {os} vs the wrapper's {}", m[r].rchar);
        // Peak RSS from getrusage, against the wrapper's wait4 rusage.
        let rss = rec["peak_rss_bytes"].as_f64().unwrap();
        assert!(rss <= m[r].rss * 1.001 && rss >= 0.9 * m[r].rss, "rank {r}: peak RSS {rss} vs {}", m[r].rss);
    }
    // A metrics file never replaces an output or an input.
    let run = run_bounded(brickcast_cmd(0, &["render", "demo", "-o", png.as_str(), "--metrics", png.as_str()]), 60.0);
    assert!(run.failed_cleanly() && run.stderr.contains("the same file as another output"), "{}", run.stderr);
    let run =
        run_bounded(brickcast_cmd(0, &["render", us.as_str(), "-o", png.as_str(), "--metrics", us.as_str()]), 60.0);
    assert!(run.failed_cleanly(), "{}", run.stderr);
    assert!(u.exists());
}
