//! `--metrics FILE.jsonl`: one JSON record per rank of a render or
//! projection (phases, bytes read by us and by the OS, bytes sent, peak
//! memory, kernel counts, the node's shape), gathered to rank 0.

use super::Outputs;
use crate::comm::Comm;
use crate::error::{Error, Result};
use crate::output::plan::Kind;
use crate::settings::DataSettings;
use crate::telemetry::Telemetry;
use std::path::PathBuf;

/// `--metrics`: validated with the other outputs, before any data is read.
pub(super) fn metrics_outputs(
    comm: &dyn Comm,
    d: &DataSettings,
    inputs: &[PathBuf],
    others: &[PathBuf],
) -> Result<Option<Outputs>> {
    match &d.metrics {
        None => Ok(None),
        Some(p) => {
            if others.iter().any(|o| o == p) {
                return Err(Error::invalid(format!("--metrics {}: the same file as another output", p.display())));
            }
            Ok(Some(Outputs::of(comm, &[("--metrics", p.clone(), Kind::Jsonl)], inputs)?))
        }
    }
}

/// This process's peak resident memory (`getrusage`, bytes).
pub fn peak_rss_bytes() -> u64 {
    // SAFETY: getrusage fills the struct it is given.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return 0;
    }
    u.ru_maxrss.max(0) as u64 * 1024
}

/// The cores the job may use on this node: the CPUs of this process's
/// cgroup cpuset (what Slurm's task/cgroup grants), else the online CPUs.
/// Not `available_parallelism`: that follows this rank's CPU affinity,
/// which mpirun narrows to one core per rank.
fn node_cores() -> usize {
    let cpuset = || -> Option<usize> {
        let text = std::fs::read_to_string("/proc/self/cgroup").ok()?;
        let rel = text.lines().find_map(|l| l.strip_prefix("0::"))?;
        let v = std::fs::read_to_string(format!("/sys/fs/cgroup{}/cpuset.cpus.effective", rel.trim())).ok()?;
        let mut n = 0usize;
        for part in v.trim().split(',').filter(|p| !p.is_empty()) {
            n += match part.split_once('-') {
                Some((a, b)) => b.trim().parse::<usize>().ok()?.checked_sub(a.trim().parse::<usize>().ok()?)? + 1,
                None => part.trim().parse::<usize>().map(|_| 1).ok()?,
            };
        }
        (n > 0).then_some(n)
    };
    // SAFETY: sysconf has no preconditions.
    let online = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    cpuset().or((online > 0).then_some(online as usize)).unwrap_or(0)
}

/// This process's node: its cores ([`node_cores`]), the ranks sharing it (the
/// launcher's local size; else the ranks over Slurm's node count; 1 for a
/// single process) and the job's nodes (Slurm's), 0 where unknown.
fn node_shape(ranks: usize) -> (usize, usize, usize) {
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.trim().parse::<usize>().ok()).filter(|&n| n > 0);
    let cores = node_cores();
    let nodes = env("SLURM_NNODES").or_else(|| env("SLURM_JOB_NUM_NODES")).unwrap_or(0);
    let per_node = ["OMPI_COMM_WORLD_LOCAL_SIZE", "MPI_LOCALNRANKS", "SLURM_NTASKS_PER_NODE"]
        .iter()
        .find_map(|k| env(k))
        .or_else(|| (nodes > 0).then(|| ranks.div_ceil(nodes)))
        .or_else(|| (ranks == 1).then_some(1))
        .unwrap_or(0);
    (cores, per_node, nodes)
}

/// A gathered count, or null when 0 (unknown).
fn known(x: f64) -> serde_json::Value {
    if x >= 1.0 {
        serde_json::json!(x as u64)
    } else {
        serde_json::Value::Null
    }
}

/// Write one JSON record per rank (gathered to rank 0) into `--metrics`.
pub(super) fn write_metrics(
    comm: &dyn Comm,
    out: Option<Outputs>,
    command: &str,
    d: &DataSettings,
    image: (usize, usize),
    tile: usize,
    tel: &Telemetry,
) -> Result<()> {
    let Some(mut out) = out else { return Ok(()) };
    out.begin(comm)?;
    let mut v = tel.to_vec();
    v.extend([peak_rss_bytes() as f64, rayon::current_num_threads() as f64]);
    v.extend([
        tel.samples as f64,
        tel.kernel.sampled as f64,
        tel.kernel.skipped_cells as f64,
        tel.kernel.skipped_bricks as f64,
        tel.kernel.stopped as f64,
    ]);
    v.push(tel.wait_s);
    // This rank's node: its cores, the ranks sharing it and the job's nodes
    // (0: unknown), so that `scaling report` can tell oversubscribed runs.
    let (cores, per_node, nodes) = node_shape(comm.size());
    v.extend([cores as f64, per_node as f64, nodes as f64]);
    let rows = comm.gather(bytemuck::cast_slice(&v))?;
    if let Some(rows) = rows {
        let mpi = comm.describe();
        let mut text = String::new();
        for (r, row) in rows.iter().enumerate() {
            let x: Vec<f64> = bytemuck::pod_collect_to_vec(row);
            let phases: serde_json::Map<String, serde_json::Value> =
                Telemetry::PHASES.iter().enumerate().map(|(i, p)| (p.to_string(), serde_json::json!(x[i]))).collect();
            let (ours, os) = (x[6], x[11]);
            let rec = serde_json::json!({
                "command": command,
                "rank": r,
                "ranks": comm.size(),
                "threads": x[15] as u64,
                "dataset": d.dataset,
                "git_revision": env!("BRICKCAST_GIT_REV"),
                "mpi": mpi,
                "image": [image.0, image.1],
                "tile_size": tile,
                "frames": x[13] as u64,
                "phases_s": phases,
                "bytes_read": ours as u64,
                "os_bytes_read": os as u64,
                "amplification": if ours > 0.0 { os / ours } else { 0.0 },
                "bytes_sent": x[9] as u64,
                "peak_rss_bytes": x[14] as u64,
                "bricks": x[7] as u64,
                "cells": x[8] as u64,
                "samples": x[16] as u64,
                "crossings_sampled": x[17] as u64,
                "cells_skipped": x[18] as u64,
                "bricks_skipped": x[19] as u64,
                "rays_stopped": x[20] as u64,
                "wait_s": x[21],
                "node_cores": known(x[22]),
                "ranks_per_node": known(x[23]),
                "nodes": known(x[24]),
            });
            text += &rec.to_string();
            text.push('\n');
        }
        let t = out.tmp("--metrics");
        std::fs::write(t, text).map_err(|e| Error::Io { path: t.to_path_buf(), message: e.to_string() })?;
    }
    out.commit(comm)
}
