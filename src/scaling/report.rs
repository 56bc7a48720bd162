//! `brickcast scaling report`: the runs' CSV (one row a run) and markdown
//! summary, written with the plots into the output directory.

use super::analysis::{analyse, Analysis};
use super::format::{csv_field, mb, secs, short};
use super::outdir::OutDir;
use super::plot::{plot_hybrid, plot_phases, plot_speedup};
use super::records::{io_err, load_runs, Run};
use super::{BUILD, COMPOSITE, LOAD, RENDER, WRITE};
use crate::error::Result;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// "yes", "no" or "unknown" (records without `node_cores`).
fn over_text(r: &Run) -> &'static str {
    match r.oversubscribed() {
        Some(true) => "yes",
        Some(false) => "no",
        None => "unknown",
    }
}

fn csv_text(a: &Analysis) -> String {
    let mut s = String::from(
        "run,file,first_line,command,dataset,ranks,threads,cores,image,pixels,tile_size,tiles,load_s,read_build_s,\
         render_s,composite_s,composite_path_s,write_s,total_s,peak_rss_bytes,rank0_rss_bytes,bytes_sent,bytes_read,\
         bricks,speedup,efficiency,weak_efficiency,node_cores,ranks_per_node,oversubscribed\n",
    );
    for (i, r) in a.runs.iter().enumerate() {
        let (sp, eff) = match a.speedup[i] {
            Some((s, e)) => (format!("{s:.6}"), format!("{e:.6}")),
            None => (String::new(), String::new()),
        };
        let opt = |v: Option<usize>| v.map(|n| n.to_string()).unwrap_or_default();
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.0},{:.0},{:.0},{:.0},{:.0},{},{},{},{},{},{}",
            i + 1,
            csv_field(&r.file.display().to_string()),
            r.first_line(),
            csv_field(r.command()),
            csv_field(r.dataset()),
            r.ranks(),
            r.threads(),
            r.cores(),
            r.image_text(),
            r.pixels() as u128,
            r.tile_size(),
            r.tiles(),
            r.phase(LOAD),
            r.phase(BUILD),
            r.phase(RENDER),
            r.phase(COMPOSITE),
            r.composite_path(),
            r.phase(WRITE),
            r.total(),
            r.rss_max(),
            r.rss_rank0(),
            r.bytes_sent(),
            r.bytes_read(),
            r.bricks(),
            sp,
            eff,
            a.weak_efficiency[i].map(|e| format!("{e:.6}")).unwrap_or_default(),
            opt(r.node_cores()),
            opt(r.ranks_per_node()),
            over_text(r),
        );
    }
    s
}

fn summary_text(a: &Analysis, files: usize) -> String {
    let mut s = String::from("# Scaling summary\n\n");
    let _ = writeln!(
        s,
        "{} run(s) from {} file(s). Times are the slowest rank's (max over ranks); speed-up and efficiency are \
         against the fewest-core run of the same dataset and image (efficiency = speed-up x cores_ref / cores). \
         Oversubscribed runs (ranks per node x threads above the node's cores, marked) are left out of speed-ups \
         and efficiencies; \"?\" node cores: not recorded.\n",
        a.runs.len(),
        files
    );
    s.push_str(
        "| # | dataset | image | ranks | threads | cores | node cores | total s | read+build s | render s | composite s | speed-up | efficiency | peak RSS MB | MB sent |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for (i, r) in a.runs.iter().enumerate() {
        let (sp, eff) = match a.speedup[i] {
            Some((s, e)) => (format!("{s:.2}"), format!("{e:.2}")),
            None => ("left out".to_string(), "left out".to_string()),
        };
        let cores = if r.excluded() { format!("{} (oversubscribed)", r.cores()) } else { r.cores().to_string() };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            i + 1,
            short(r.dataset()),
            r.image_text(),
            r.ranks(),
            r.threads(),
            cores,
            r.node_cores().map_or_else(|| "?".to_string(), |c| c.to_string()),
            secs(r.total()),
            secs(r.phase(BUILD)),
            secs(r.phase(RENDER)),
            secs(r.composite_path()),
            sp,
            eff,
            mb(r.rss_max()),
            mb(r.bytes_sent())
        );
    }
    s.push_str("\n## Best configuration\n\n");
    for sr in &a.strong {
        let (_, t, i) = sr.points.iter().cloned().min_by(|x, y| x.1.total_cmp(&y.1)).unwrap();
        let r = &a.runs[i];
        let _ = writeln!(
            s,
            "* {}: {} rank(s) x {} thread(s) ({} cores), {} s",
            sr.label,
            r.ranks(),
            r.threads(),
            r.cores(),
            secs(t)
        );
    }
    s.push_str("\n## Efficiency at the largest core count\n\n");
    for sr in &a.strong {
        let (c0, t0) = sr.reference();
        let &(c, t, _) = sr.points.last().unwrap();
        if sr.points.len() < 2 {
            let _ = writeln!(s, "* {}: one core count only ({c}), no speed-up to report", sr.label);
            continue;
        }
        let sp = t0 / t;
        let _ = writeln!(
            s,
            "* {} (strong scaling): {c} cores: speed-up {:.2} over {c0} core(s), parallel efficiency {:.2}",
            sr.label,
            sp,
            sp * c0 as f64 / c as f64
        );
    }
    if !a.weak.is_empty() {
        s.push_str("\n## Weak scaling\n\nImage pixels proportional to cores; efficiency = T_ref / T_P.\n\n");
        for w in &a.weak {
            let (c0, t0) = w.reference();
            let &(c, t, _) = w.points.last().unwrap();
            let _ = writeln!(s, "* {}: {c0} -> {c} cores, efficiency {:.2}", w.label, t0 / t);
        }
    }
    s.push_str("\n## Files\n\n* scaling.csv: one row per run\n* phases.png: the phases of each run, stacked\n");
    s.push_str("* speedup.png: speed-up and parallel efficiency against cores, with the ideal\n");
    if a.hybrid.is_some() {
        s.push_str("* hybrid.png: total time over ranks x threads\n");
    }
    if !a.notes.is_empty() {
        s.push_str("\n## Notes\n\n");
        for n in &a.notes {
            let _ = writeln!(s, "* {n}");
        }
    }
    s
}

/// `brickcast scaling report`: write DIR/scaling.csv, phases.png,
/// speedup.png, hybrid.png (for a ranks x threads sweep) and summary.md.
/// Returns the analysis and the paths written.
pub fn report(inputs: &[PathBuf], dir: &Path) -> Result<(Analysis, Vec<PathBuf>)> {
    OutDir::check(dir)?;
    let (runs, files) = load_runs(inputs)?;
    let nfiles = files.len();
    let a = analyse(runs);
    let mut out = OutDir::create(dir, &files)?;
    let r = (|| -> Result<()> {
        let t = out.tmp("scaling.csv")?;
        std::fs::write(&t, csv_text(&a)).map_err(|e| io_err(&t, e.to_string()))?;
        let t = out.tmp("phases.png")?;
        plot_phases(&t, &a)?;
        let t = out.tmp("speedup.png")?;
        plot_speedup(&t, &a)?;
        if let Some(h) = &a.hybrid {
            let t = out.tmp("hybrid.png")?;
            plot_hybrid(&t, h)?;
        }
        let t = out.tmp("summary.md")?;
        std::fs::write(&t, summary_text(&a, nfiles)).map_err(|e| io_err(&t, e.to_string()))?;
        out.commit()
    })();
    if let Err(e) = r {
        out.discard();
        return Err(e);
    }
    let written = out.files.iter().map(|f| f.0.clone()).collect();
    Ok((a, written))
}
