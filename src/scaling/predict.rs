//! `brickcast scaling predict`: the flags checked, the cost model fitted
//! to the calibration runs of one dataset, checked against them, and
//! evaluated at the rank counts and images asked for, as text.

use super::format::{mb, rel, secs, short};
use super::model::{Case, Model, PIXEL_BYTES};
use super::records::{load_runs, Run};
use super::{PredictOptions, BUILD, RENDER};
use crate::error::{Error, Result};
use std::collections::BTreeSet;
use std::fmt::Write as _;

/// A comma-separated list of positive integers (`--ranks`).
fn parse_list(flag: &str, s: &str, max: usize) -> Result<Vec<usize>> {
    let v: Vec<usize> = s
        .split(',')
        .map(|x| x.trim().parse::<usize>().ok().filter(|&n| n >= 1 && n <= max))
        .collect::<Option<_>>()
        .ok_or_else(|| {
            Error::invalid(format!("--{flag} '{s}': expected a comma-separated list of integers from 1 to {max}"))
        })?;
    Ok(v)
}

/// `N` or `WxH`, comma-separated (`--resolution`).
fn parse_resolutions(s: &str) -> Result<Vec<(usize, usize)>> {
    let max = crate::budget::MAX_IMAGE_SIDE;
    let bad =
        || Error::invalid(format!("--resolution '{s}': expected N or WxH, comma-separated, each side from 1 to {max}"));
    s.split(',')
        .map(|x| {
            let x = x.trim();
            let side = |t: &str| t.trim().parse::<usize>().ok().filter(|&n| n >= 1 && n <= max);
            let pair = match x.split_once(['x', 'X']) {
                Some((a, b)) => side(a).zip(side(b)),
                None => side(x).map(|n| (n, n)),
            };
            pair.ok_or_else(bad)
        })
        .collect()
}

/// The calibration runs of one dataset and command.
fn calibration_runs(runs: Vec<Run>, dataset: Option<&str>) -> Result<Vec<Run>> {
    let names: BTreeSet<(String, String)> =
        runs.iter().map(|r| (r.command().to_string(), r.dataset().to_string())).collect();
    let chosen: Vec<Run> = match dataset {
        Some(d) => runs.into_iter().filter(|r| r.dataset() == d || short(r.dataset()) == d).collect(),
        None => runs,
    };
    let left: BTreeSet<(String, String)> =
        chosen.iter().map(|r| (r.command().to_string(), r.dataset().to_string())).collect();
    let list =
        |s: &BTreeSet<(String, String)>| s.iter().map(|(c, d)| format!("{c} {d}")).collect::<Vec<_>>().join(", ");
    if left.is_empty() {
        return Err(Error::invalid(format!(
            "--dataset {}: no calibration run of it (the runs are of: {})",
            dataset.unwrap_or(""),
            list(&names)
        )));
    }
    if left.len() > 1 {
        return Err(Error::invalid(format!(
            "the calibration runs are of several datasets or commands ({}): choose one with --dataset",
            list(&left)
        )));
    }
    Ok(chosen)
}

/// `brickcast scaling predict`: the fitted constants, the check against
/// the calibration runs and the predictions, as text.
pub fn predict_text(a: &PredictOptions) -> Result<String> {
    let ranks = parse_list("ranks", &a.ranks, 1 << 24)?;
    let resolutions = parse_resolutions(&a.resolution)?;
    if let Some(t) = a.threads {
        if !(1..=crate::budget::MAX_THREADS).contains(&t) {
            return Err(Error::invalid(format!("--threads {t}: must be from 1 to {}", crate::budget::MAX_THREADS)));
        }
    }
    if !(1..=crate::budget::MAX_IMAGE_SIDE).contains(&a.tile_size) {
        return Err(Error::invalid(format!(
            "--tile-size {}: must be from 1 to {}",
            a.tile_size,
            crate::budget::MAX_IMAGE_SIDE
        )));
    }
    if let Some(al) = a.alpha {
        if !(al >= 0.0 && al.is_finite()) {
            return Err(Error::invalid(format!("--alpha {al}: must be a finite number of seconds >= 0")));
        }
    }
    if a.bricks == Some(0) {
        return Err(Error::invalid("--bricks 0: must be at least 1"));
    }
    let (runs, files) = load_runs(&a.calibrate)?;
    let runs = calibration_runs(runs, a.dataset.as_deref())?;
    // Oversubscribed runs measure contention for cores, not the model's
    // costs: the fit leaves them out.
    let (over, mut runs): (Vec<Run>, Vec<Run>) = runs.into_iter().partition(Run::excluded);
    if runs.is_empty() {
        return Err(Error::invalid(format!(
            "all {} calibration run(s) oversubscribed their nodes (ranks per node x threads above node_cores): \
             nothing to fit",
            over.len()
        )));
    }
    runs.sort_by_key(|r| (r.ranks(), r.threads(), r.pixels() as u128));
    let m = Model::calibrate(&runs, a.alpha).map_err(|e| {
        if over.is_empty() {
            e
        } else {
            Error::invalid(format!(
                "{e} ({} oversubscribed run(s) were left out of the fit: ranks per node x threads above the node's cores)",
                over.len()
            ))
        }
    })?;
    let threads = a.threads.unwrap_or(m.threads);
    let data = match a.bricks {
        Some(b) => {
            if m.bricks <= 0.0 {
                return Err(Error::invalid(
                    "--bricks: the calibration records have no brick counts to scale the data by",
                ));
            }
            m.data_bytes * b as f64 / m.bricks
        }
        None => m.data_bytes,
    };
    let bricks = a.bricks.map(|b| b as f64).unwrap_or(m.bricks);
    let mut s = String::new();
    let ps: BTreeSet<usize> = runs.iter().map(Run::ranks).collect();
    let ts: BTreeSet<usize> = runs.iter().map(Run::threads).collect();
    let ims: BTreeSet<String> = runs.iter().map(Run::image_text).collect();
    let join = |v: &BTreeSet<usize>| v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(",");
    let _ = writeln!(
        s,
        "calibration: {} run(s) of {} `{}` from {} file(s): ranks {}, threads {}, images {}",
        runs.len(),
        if m.command.is_empty() { "?" } else { &m.command },
        m.dataset,
        files.len(),
        join(&ps),
        join(&ts),
        ims.into_iter().collect::<Vec<_>>().join(",")
    );
    if !over.is_empty() {
        let list: Vec<String> =
            over.iter().map(|r| format!("{}x{} {}", r.ranks(), r.threads(), r.image_text())).collect();
        let _ = writeln!(
            s,
            "left out of the fit: {} oversubscribed run(s) (ranks per node x threads above the node's cores): {}",
            over.len(),
            list.join(", ")
        );
    }
    let _ = writeln!(s, "pixel bytes b = {PIXEL_BYTES} (f32 RGB + 3 f32 transmittances, image::Pixel)\n");
    s.push_str("fitted constants (docs/tuning.md):\n");
    let _ = writeln!(s, "  rate  = {:.10e} pixels per core-second   render = N / (P T rate)", m.rate);
    let _ = writeln!(s, "  alpha = {:.10e} s per binary-swap round   (rounds = log2 P x tiles)", m.alpha);
    let bw = |x: f64| if x > 0.0 { format!("{:.3} GB/s", 1e-9 / x) } else { "-".into() };
    let _ =
        writeln!(s, "  beta  = {:.10e} s per byte sent in the swap, N b (1 - 1/P) per rank ({})", m.beta, bw(m.beta));
    let _ = writeln!(
        s,
        "  gamma = {:.10e} s per byte gathered to rank 0, N b (1 - 1/P) untiled (beta' = {})",
        m.gamma,
        bw(m.gamma)
    );
    let _ = writeln!(s, "          [{}]", m.composite_fit);
    let _ = writeln!(
        s,
        "  c_b   = {:.10e} s per byte of data per rank   read+build = c_b D / P ({})",
        m.build,
        if m.build > 0.0 { format!("{:.1} MB/s per rank", 1e-6 / m.build) } else { "-".into() }
    );
    let _ = writeln!(s, "  c_w   = {:.10e} s per pixel   write = w0 + c_w N", m.write);
    let _ = writeln!(s, "  w0    = {:.10e} s (0 unless the runs have two image sizes or more)", m.write_fixed);
    let _ = writeln!(s, "  load  = {:.10e} s, other = {:.10e} s (means of the runs)", m.load, m.other);
    if let Some((m0, k)) = m.memory {
        let _ = writeln!(s, "  M0    = {:.10e} bytes fixed per rank, k = {:.10e} x data per rank", m0, k);
    }
    let _ = writeln!(s, "          [{}]", m.memory_fit);
    let _ = writeln!(
        s,
        "  data  D = {} MB read over all ranks in {} bricks (the fewest-rank run)",
        mb(m.data_bytes),
        m.bricks
    );
    s.push_str("\ncheck: the model against each calibration run (model, measured, model/measured - 1)\n");
    let _ = writeln!(
        s,
        "{:>6} {:>7} {:>11}  {:>26}  {:>26}  {:>26}  {:>26}  {:>26}",
        "ranks", "threads", "image", "render s", "read+build s", "composite s", "total s", "rank-0 RSS MB"
    );
    let cell = |mo: f64, me: f64, f: &dyn Fn(f64) -> String| format!("{:>9} {:>9} {:>6}", f(mo), f(me), rel(mo, me));
    let mut worst: f64 = 0.0;
    for r in &runs {
        let p = m.predict(&Case::of(r));
        worst = worst.max((p.total / r.total() - 1.0).abs());
        let _ = writeln!(
            s,
            "{:>6} {:>7} {:>11}  {:>26}  {:>26}  {:>26}  {:>26}  {:>26}",
            r.ranks(),
            r.threads(),
            r.image_text(),
            cell(p.render, r.phase(RENDER), &secs),
            cell(p.build, r.phase(BUILD), &secs),
            cell(p.composite, r.composite_path(), &secs),
            cell(p.total, r.total(), &secs),
            match p.mem_rank0 {
                Some(mm) => cell(mm, r.rss_rank0(), &mb),
                None => "-".into(),
            }
        );
    }
    let _ = writeln!(s, "largest relative error of the total: {:.1}%", 100.0 * worst);
    let _ = writeln!(
        s,
        "\nprediction: {threads} thread(s) per rank, tile size {}, data D = {} MB in {} bricks{}",
        a.tile_size,
        mb(data),
        bricks,
        if a.bricks.is_some() { " (--bricks: data scaled by bricks)" } else { "" }
    );
    let _ = writeln!(
        s,
        "{:>7} {:>7} {:>8} {:>13} {:>6} {:>11} {:>9} {:>10} {:>9} {:>9} {:>9} {:>9} {:>10} {:>10}",
        "ranks",
        "threads",
        "cores",
        "image",
        "tiles",
        "bricks/rank",
        "load",
        "read+build",
        "render",
        "composite",
        "write",
        "total",
        "rank0_MB",
        "other_MB"
    );
    let mut notes: Vec<String> = Vec::new();
    for &res in &resolutions {
        let mut best: Option<(usize, f64)> = None;
        for &p in &ranks {
            let c = Case { ranks: p, threads, image: res, tile_size: a.tile_size, data_bytes: data };
            let pr = m.predict(&c);
            if best.is_none_or(|b| pr.total < b.1) {
                best = Some((p, pr.total));
            }
            let bpr = bricks / p as f64;
            if bpr < 1.0 && bricks > 0.0 {
                let n = format!("{p} ranks have fewer than one brick each ({bricks} bricks): ranks sit idle");
                if !notes.contains(&n) {
                    notes.push(n);
                }
            }
            let _ = writeln!(
                s,
                "{:>7} {:>7} {:>8} {:>13} {:>6} {:>11} {:>9} {:>10} {:>9} {:>9} {:>9} {:>9} {:>10} {:>10}",
                p,
                threads,
                p * threads,
                format!("{}x{}", res.0, res.1),
                c.tiles(),
                if bpr >= 10.0 { format!("{bpr:.0}") } else { format!("{bpr:.2}") },
                secs(pr.load),
                secs(pr.build),
                secs(pr.render),
                secs(pr.composite),
                secs(pr.write),
                secs(pr.total),
                pr.mem_rank0.map(mb).unwrap_or("-".into()),
                pr.mem_other.map(mb).unwrap_or("-".into()),
            );
        }
        if let Some((p, t)) = best {
            notes.push(format!("{}x{}: fastest at {p} ranks x {threads} thread(s), {} s", res.0, res.1, secs(t)));
        }
    }
    let maxp = ranks.iter().max().copied().unwrap_or(1);
    let maxcal = ps.iter().max().copied().unwrap_or(1);
    if maxp > 8 * maxcal {
        notes.push(format!(
            "calibrated at up to {maxcal} ranks, predicted to {maxp}: network latency and bandwidth at scale are \
             not in these runs (measure alpha and beta on the target machine, or give --alpha)"
        ));
    }
    s.push('\n');
    for n in notes {
        let _ = writeln!(s, "note: {n}");
    }
    Ok(s)
}
