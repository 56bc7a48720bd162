//! What a set of runs shows: strong-scaling series (one dataset and image
//! over core counts), weak-scaling series (pixels per core constant), the
//! ranks x threads sweep, speed-ups and efficiencies, and the notes on
//! oversubscribed and repeated runs.

use super::format::short;
use super::records::Run;
use std::collections::{BTreeMap, BTreeSet};

/// A speed-up or weak-scaling series: per core count, the fastest run.
#[derive(Clone, Debug)]
pub struct Series {
    pub label: String,
    /// (cores, total s, index into the sorted runs), by cores.
    pub points: Vec<(usize, f64, usize)>,
}

impl Series {
    pub(super) fn reference(&self) -> (usize, f64) {
        (self.points[0].0, self.points[0].1)
    }
}

/// A ranks x threads sweep of one image: total time per cell.
#[derive(Clone, Debug)]
pub struct Hybrid {
    pub label: String,
    pub ranks: Vec<usize>,
    pub threads: Vec<usize>,
    /// `cells[i][j]`: ranks[i] x threads[j], the fastest total.
    pub cells: Vec<Vec<Option<f64>>>,
    /// `over[i][j]`: that configuration oversubscribed its nodes.
    pub over: Vec<Vec<bool>>,
}

/// What the report found.
#[derive(Clone, Debug)]
pub struct Analysis {
    /// Runs in report order (command, dataset, pixels, cores, ranks, threads).
    pub runs: Vec<Run>,
    pub strong: Vec<Series>,
    pub weak: Vec<Series>,
    pub hybrid: Option<Hybrid>,
    pub notes: Vec<String>,
    /// Per run: speed-up and efficiency against the fewest-core run of its
    /// strong series; `None` for oversubscribed runs (left out).
    pub speedup: Vec<Option<(f64, f64)>>,
    /// Per run: T_ref / T in its weak-scaling series.
    pub weak_efficiency: Vec<Option<f64>>,
}

/// Per core count the fastest run among `idx`.
fn best_per_cores(runs: &[Run], idx: &[usize]) -> Vec<(usize, f64, usize)> {
    let mut by: BTreeMap<usize, (f64, usize)> = BTreeMap::new();
    for &i in idx {
        let (c, t) = (runs[i].cores(), runs[i].total());
        let e = by.entry(c).or_insert((t, i));
        if t < e.0 {
            *e = (t, i);
        }
    }
    by.into_iter().map(|(c, (t, i))| (c, t, i)).collect()
}

/// Sort `runs` into report order and find their strong- and weak-scaling
/// series, the ranks x threads sweep, speed-ups, efficiencies and notes.
pub fn analyse(mut runs: Vec<Run>) -> Analysis {
    runs.sort_by(|a, b| {
        (
            a.command(),
            a.dataset(),
            a.pixels() as u128,
            a.image(),
            a.cores(),
            a.ranks(),
            a.threads(),
            &a.file,
            a.first_line(),
        )
            .cmp(&(
                b.command(),
                b.dataset(),
                b.pixels() as u128,
                b.image(),
                b.cores(),
                b.ranks(),
                b.threads(),
                &b.file,
                b.first_line(),
            ))
    });
    let mut notes = Vec::new();
    let label = |r: &Run| {
        let cmd =
            if r.command() == "render" || r.command().is_empty() { String::new() } else { format!("{} ", r.command()) };
        format!("{cmd}{} {}", short(r.dataset()), r.image_text())
    };
    // Strong scaling: same command, dataset and image.
    let mut groups: BTreeMap<(String, String, (usize, usize)), Vec<usize>> = BTreeMap::new();
    for (i, r) in runs.iter().enumerate() {
        groups.entry((r.command().into(), r.dataset().into(), r.image())).or_default().push(i);
    }
    let mut strong = Vec::new();
    let mut speedup = vec![None; runs.len()];
    // Oversubscribed runs are shown but not counted.
    let counted = |idx: &[usize]| -> Vec<usize> { idx.iter().copied().filter(|&i| !runs[i].excluded()).collect() };
    for idx in groups.values() {
        let kept = counted(idx);
        if kept.is_empty() {
            continue;
        }
        let pts = best_per_cores(&runs, &kept);
        let (c0, t0) = (pts[0].0, pts[0].1);
        for &i in &kept {
            let s = t0 / runs[i].total();
            speedup[i] = Some((s, s * c0 as f64 / runs[i].cores() as f64));
        }
        strong.push(Series { label: label(&runs[idx[0]]), points: pts });
    }
    // Weak scaling: same command and dataset, pixels per core constant
    // (within 2%) over two images or more.
    let mut weak = Vec::new();
    let mut weak_eff = vec![None; runs.len()];
    let mut by_ds: BTreeMap<(String, String), Vec<usize>> = BTreeMap::new();
    for (i, r) in runs.iter().enumerate() {
        by_ds.entry((r.command().into(), r.dataset().into())).or_default().push(i);
    }
    for idx in by_ds.values() {
        let ratio = |i: usize| runs[i].pixels() / runs[i].cores() as f64;
        let mut sorted = counted(idx);
        sorted.sort_by(|&a, &b| ratio(a).total_cmp(&ratio(b)));
        let mut k = 0;
        while k < sorted.len() {
            let r0 = ratio(sorted[k]);
            let mut e = k;
            while e < sorted.len() && ratio(sorted[e]) <= r0 * 1.02 {
                e += 1;
            }
            let class = &sorted[k..e];
            let images: BTreeSet<(usize, usize)> = class.iter().map(|&i| runs[i].image()).collect();
            let cores: BTreeSet<usize> = class.iter().map(|&i| runs[i].cores()).collect();
            if images.len() >= 2 && cores.len() >= 2 {
                let pts = best_per_cores(&runs, class);
                let t0 = pts[0].1;
                for &i in class {
                    weak_eff[i] = Some(t0 / runs[i].total());
                }
                let r = &runs[class[0]];
                weak.push(Series { label: format!("{} weak, {:.0} pixels/core", short(r.dataset()), r0), points: pts });
            }
            k = e;
        }
    }
    // Hybrid: one image swept over ranks and threads.
    let mut hybrid: Option<Hybrid> = None;
    let mut candidates = 0;
    for idx in groups.values() {
        let ranks: BTreeSet<usize> = idx.iter().map(|&i| runs[i].ranks()).collect();
        let threads: BTreeSet<usize> = idx.iter().map(|&i| runs[i].threads()).collect();
        if ranks.len() < 2 || threads.len() < 2 {
            continue;
        }
        candidates += 1;
        let ranks: Vec<usize> = ranks.into_iter().collect();
        let threads: Vec<usize> = threads.into_iter().collect();
        let mut cells = vec![vec![None; threads.len()]; ranks.len()];
        let mut over = vec![vec![false; threads.len()]; ranks.len()];
        for &i in idx {
            let a = ranks.iter().position(|&p| p == runs[i].ranks()).unwrap();
            let b = threads.iter().position(|&t| t == runs[i].threads()).unwrap();
            over[a][b] |= runs[i].excluded();
            let t = runs[i].total();
            let c: &mut Option<f64> = &mut cells[a][b];
            if c.is_none_or(|v| t < v) {
                *c = Some(t);
            }
        }
        let filled = cells.iter().flatten().filter(|c| c.is_some()).count();
        let better = match &hybrid {
            None => true,
            Some(h) => filled > h.cells.iter().flatten().filter(|c| c.is_some()).count(),
        };
        if better {
            hybrid = Some(Hybrid { label: label(&runs[idx[0]]), ranks, threads, cells, over });
        }
    }
    match &hybrid {
        None => notes.push(
            "hybrid.png not written: no image was run at two or more rank counts and two or more thread counts \
             (an Nmpi x Nthreads sweep)"
                .to_string(),
        ),
        Some(h) if candidates > 1 => {
            notes.push(format!("hybrid.png shows {} ({} sweeps found; the fullest is shown)", h.label, candidates))
        }
        Some(_) => {}
    }
    let over: Vec<String> =
        runs.iter().enumerate().filter(|(_, r)| r.excluded()).map(|(i, _)| format!("#{}", i + 1)).collect();
    if !over.is_empty() {
        notes.push(format!(
            "{} oversubscribed run(s) left out of the speed-ups, efficiencies, plots' series and fits \
             (ranks per node x threads above the node's cores): {}",
            over.len(),
            over.join(", ")
        ));
    }
    if runs.iter().any(|r| r.oversubscribed().is_none()) {
        notes.push(
            "some records do not give the node's cores (written before `node_cores`): whether those runs \
             oversubscribed their nodes is unknown, and they are counted"
                .to_string(),
        );
    }
    let configs: BTreeSet<_> = runs.iter().map(Run::config).collect();
    if configs.len() < runs.len() {
        notes.push(format!(
            "{} runs in {} configurations: speed-ups, plots and the best configuration use the fastest repeat",
            runs.len(),
            configs.len()
        ));
    }
    Analysis { runs, strong, weak, hybrid, notes, speedup, weak_efficiency: weak_eff }
}
