//! The `--metrics` records (one JSON object a line, one a rank per run)
//! read, checked and grouped into runs: a file's records split where the
//! configuration changes, a rank repeats or a run has all its ranks (see
//! the module `scaling`). Every refusal names the file and the line.

use super::{COMPOSITE, PHASES, RENDER, TOTAL};
use crate::error::{Error, Result};
use serde_json::Value;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// One rank's `--metrics` record (the fields this module uses).
#[derive(Clone, Debug)]
pub struct Record {
    /// Line of the file it came from (1-based).
    pub line: usize,
    pub command: String,
    pub dataset: String,
    pub rank: usize,
    pub ranks: usize,
    pub threads: usize,
    pub image: (usize, usize),
    pub tile_size: usize,
    /// Seconds, in [`crate::telemetry::Telemetry::PHASES`] order.
    pub phases: [f64; 6],
    pub bytes_sent: f64,
    pub bytes_read: f64,
    pub peak_rss: f64,
    pub bricks: f64,
    /// Run under MPI (the record's `mpi` is not "single process ...";
    /// without the field: when there are several ranks).
    pub mpi: bool,
    /// The cores of the rank's node (`node_cores`; records written before
    /// the field: unknown).
    pub node_cores: Option<usize>,
    /// Ranks sharing the rank's node (`ranks_per_node`), if known.
    pub ranks_per_node: Option<usize>,
    /// Nodes of the job (`nodes`, from Slurm), if known.
    pub nodes: Option<usize>,
}

type RunKey = (String, String, usize, usize, (usize, usize), usize);

impl Record {
    fn key(&self) -> RunKey {
        (self.command.clone(), self.dataset.clone(), self.ranks, self.threads, self.image, self.tile_size)
    }
}

/// Parse one JSON line into a record, or say what is wrong with it.
fn parse_record(text: &str, line: usize) -> std::result::Result<Record, String> {
    let v: Value = serde_json::from_str(text).map_err(|e| format!("malformed JSON ({e})"))?;
    let o = v.as_object().ok_or_else(|| "not a JSON object".to_string())?;
    let int = |k: &str| -> std::result::Result<u64, String> {
        o.get(k)
            .ok_or_else(|| format!("no field '{k}'"))?
            .as_u64()
            .ok_or_else(|| format!("field '{k}' is not a non-negative integer"))
    };
    let num = |x: &Value, k: &str| -> std::result::Result<f64, String> {
        x.as_f64()
            .filter(|v| v.is_finite() && *v >= 0.0)
            .ok_or_else(|| format!("field '{k}' is not a non-negative finite number"))
    };
    let opt = |k: &str| -> std::result::Result<f64, String> {
        match o.get(k) {
            None | Some(Value::Null) => Ok(0.0),
            Some(x) => num(x, k),
        }
    };
    let text_field = |k: &str| -> std::result::Result<String, String> {
        match o.get(k) {
            None | Some(Value::Null) => Ok(String::new()),
            Some(Value::String(s)) => Ok(s.clone()),
            Some(_) => Err(format!("field '{k}' is not a string")),
        }
    };
    const MAX_RANKS: u64 = 1 << 24;
    // Optional positive counts (absent or null: unknown).
    let count = |k: &str, max: u64| -> std::result::Result<Option<usize>, String> {
        match o.get(k) {
            None | Some(Value::Null) => Ok(None),
            Some(x) => match x.as_u64() {
                Some(n) if n >= 1 && n <= max => Ok(Some(n as usize)),
                _ => Err(format!("field '{k}' is not an integer from 1 to {max}")),
            },
        }
    };
    let ranks = int("ranks")?;
    if ranks == 0 || ranks > MAX_RANKS {
        return Err(format!("field 'ranks' is {ranks}: must be from 1 to {MAX_RANKS}"));
    }
    let rank = int("rank")?;
    if rank >= ranks {
        return Err(format!("field 'rank' is {rank}, not below 'ranks' ({ranks})"));
    }
    let threads = int("threads")?;
    if threads == 0 || threads > crate::budget::MAX_THREADS as u64 {
        return Err(format!("field 'threads' is {threads}: must be from 1 to {}", crate::budget::MAX_THREADS));
    }
    let image = match o.get("image") {
        Some(Value::Array(a)) if a.len() == 2 => match (a[0].as_u64(), a[1].as_u64()) {
            (Some(w), Some(h)) if w > 0 && h > 0 && w <= 1 << 24 && h <= 1 << 24 => (w as usize, h as usize),
            _ => return Err("field 'image' is not [width, height] in positive pixels".into()),
        },
        _ => return Err("field 'image' is missing or not [width, height]".into()),
    };
    let tile_size = match o.get("tile_size") {
        None | Some(Value::Null) => 2048,
        Some(x) => x.as_u64().filter(|&t| t > 0).ok_or("field 'tile_size' is not a positive integer")? as usize,
    };
    let ph = o.get("phases_s").and_then(Value::as_object).ok_or("no object 'phases_s'")?;
    let mut phases = [0.0; 6];
    for (i, name) in PHASES.iter().enumerate() {
        match ph.get(*name) {
            Some(x) => phases[i] = num(x, &format!("phases_s.{name}"))?,
            None if i == TOTAL => return Err("no field 'phases_s.total'".into()),
            None => {}
        }
    }
    if phases[TOTAL] <= 0.0 {
        return Err("field 'phases_s.total' is 0: not a timed run".into());
    }
    Ok(Record {
        line,
        command: text_field("command")?,
        dataset: text_field("dataset")?,
        rank: rank as usize,
        ranks: ranks as usize,
        threads: threads as usize,
        image,
        tile_size,
        phases,
        bytes_sent: opt("bytes_sent")?,
        bytes_read: opt("bytes_read")?,
        peak_rss: opt("peak_rss_bytes")?,
        bricks: opt("bricks")?,
        mpi: match o.get("mpi") {
            Some(Value::String(m)) => !m.starts_with("single process"),
            _ => ranks > 1,
        },
        node_cores: count("node_cores", 1 << 20)?,
        ranks_per_node: count("ranks_per_node", MAX_RANKS)?,
        nodes: count("nodes", MAX_RANKS)?,
    })
}

/// One job: a record per rank, sorted by rank.
#[derive(Clone, Debug)]
pub struct Run {
    pub file: PathBuf,
    pub recs: Vec<Record>,
}

impl Run {
    pub(super) fn first(&self) -> &Record {
        &self.recs[0]
    }
    pub fn command(&self) -> &str {
        &self.first().command
    }
    pub fn dataset(&self) -> &str {
        &self.first().dataset
    }
    pub fn ranks(&self) -> usize {
        self.first().ranks
    }
    pub fn threads(&self) -> usize {
        self.first().threads
    }
    pub fn cores(&self) -> usize {
        self.ranks() * self.threads()
    }
    /// The fewest cores of the run's nodes, if its records say.
    pub fn node_cores(&self) -> Option<usize> {
        self.recs.iter().filter_map(|r| r.node_cores).min()
    }
    /// The most ranks on one node: `ranks_per_node`, else the ranks over
    /// Slurm's node count, else 1 for a one-rank run; unknown otherwise.
    pub fn ranks_per_node(&self) -> Option<usize> {
        self.recs
            .iter()
            .filter_map(|r| {
                r.ranks_per_node.or_else(|| r.nodes.map(|n| r.ranks.div_ceil(n))).or((r.ranks == 1).then_some(1))
            })
            .max()
    }
    /// Ranks per node x threads above the node's cores: the cores were
    /// shared, so the run measures contention, not scaling. `None` when
    /// the records do not say (written before `node_cores`).
    pub fn oversubscribed(&self) -> Option<bool> {
        Some(self.ranks_per_node()? * self.threads() > self.node_cores()?)
    }
    /// Left out of speed-ups, efficiencies and fits.
    pub fn excluded(&self) -> bool {
        self.oversubscribed() == Some(true)
    }
    pub fn image(&self) -> (usize, usize) {
        self.first().image
    }
    pub fn pixels(&self) -> f64 {
        let (w, h) = self.image();
        w as f64 * h as f64
    }
    pub fn tile_size(&self) -> usize {
        self.first().tile_size
    }
    pub fn tiles(&self) -> usize {
        tiles_of(self.image(), self.tile_size())
    }
    pub fn first_line(&self) -> usize {
        self.recs.iter().map(|r| r.line).min().unwrap_or(0)
    }
    /// Phase `i` ([`crate::telemetry::Telemetry::PHASES`] order), max over ranks.
    pub fn phase(&self, i: usize) -> f64 {
        self.recs.iter().map(|r| r.phases[i]).fold(0.0, f64::max)
    }
    /// The job's wall time: the largest rank total.
    pub fn total(&self) -> f64 {
        self.phase(TOTAL)
    }
    /// The composite on the critical path: max over ranks of render +
    /// composite, less the slowest render (a rank's composite phase also
    /// holds its wait for the slowest renderer).
    pub fn composite_path(&self) -> f64 {
        let last = self
            .recs
            .iter()
            .max_by(|a, b| {
                (a.phases[RENDER] + a.phases[COMPOSITE]).total_cmp(&(b.phases[RENDER] + b.phases[COMPOSITE]))
            })
            .unwrap();
        let slowest = self.phase(RENDER);
        if last.phases[RENDER] == slowest {
            // The slowest renderer finished last: its own composite (exact).
            last.phases[COMPOSITE]
        } else {
            (last.phases[RENDER] + last.phases[COMPOSITE] - slowest).max(0.0)
        }
    }
    pub fn rss_max(&self) -> f64 {
        self.recs.iter().map(|r| r.peak_rss).fold(0.0, f64::max)
    }
    pub fn rss_rank0(&self) -> f64 {
        self.first().peak_rss
    }
    /// Largest peak RSS of ranks other than 0.
    pub fn rss_others(&self) -> Option<f64> {
        (self.recs.len() > 1).then(|| self.recs[1..].iter().map(|r| r.peak_rss).fold(0.0, f64::max))
    }
    pub fn bytes_sent(&self) -> f64 {
        self.recs.iter().map(|r| r.bytes_sent).sum()
    }
    pub fn bytes_read(&self) -> f64 {
        self.recs.iter().map(|r| r.bytes_read).sum()
    }
    pub fn bricks(&self) -> f64 {
        self.recs.iter().map(|r| r.bricks).sum()
    }
    pub(super) fn image_text(&self) -> String {
        let (w, h) = self.image();
        format!("{w}x{h}")
    }
    pub(super) fn config(&self) -> (String, String, (usize, usize), usize, usize) {
        (self.command().to_string(), self.dataset().to_string(), self.image(), self.ranks(), self.threads())
    }
}

/// Tiles of an image: 1 when it fits in one `tile`^2 tile (the pipeline's
/// rule: tiled when w h > tile^2), else ceil(w/tile) ceil(h/tile).
pub fn tiles_of(image: (usize, usize), tile: usize) -> usize {
    let (w, h) = image;
    let t = tile.max(1);
    if (w as u128) * (h as u128) > (t as u128) * (t as u128) {
        w.div_ceil(t) * h.div_ceil(t)
    } else {
        1
    }
}

pub(super) fn io_err(path: &Path, message: impl Into<String>) -> Error {
    Error::Io { path: path.to_path_buf(), message: message.into() }
}

/// The `.jsonl` files under `dir`, recursively, sorted.
fn jsonl_files(dir: &Path, out: &mut Vec<PathBuf>, depth: usize) -> Result<()> {
    if depth > 32 {
        return Ok(());
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| io_err(dir, format!("cannot read the directory: {e}")))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            jsonl_files(&p, out, depth + 1)?;
        } else if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("jsonl")) {
            regular_file(&p)?;
            out.push(p);
        }
    }
    Ok(())
}

/// The largest metrics file read (256 MiB: a million-rank run's records
/// are about 1 KB each), as scenes (16 MiB) and transfer-function files
/// (64 MiB) are capped.
pub const MAX_METRICS_BYTES: u64 = 256 << 20;

/// A metrics input must be a regular file (a device or FIFO never ends or
/// blocks) no larger than [`MAX_METRICS_BYTES`].
fn regular_file(p: &Path) -> Result<std::fs::Metadata> {
    let m = std::fs::metadata(p).map_err(|e| io_err(p, format!("cannot read: {e}")))?;
    if !m.is_file() {
        return Err(io_err(
            p,
            "not a regular file (a device, FIFO or socket): give --metrics .jsonl files or directories of them",
        ));
    }
    if m.len() > MAX_METRICS_BYTES {
        return Err(io_err(
            p,
            format!(
                "{} bytes, above the 256 MiB limit of a metrics file (split the records into several files)",
                m.len()
            ),
        ));
    }
    Ok(m)
}

/// Read a metrics file (checked by [`regular_file`]), never more than the
/// cap even if it grows while being read.
fn read_capped(p: &Path) -> Result<Vec<u8>> {
    use std::io::Read;
    let m = regular_file(p)?;
    let f = std::fs::File::open(p).map_err(|e| io_err(p, format!("cannot read: {e}")))?;
    let mut bytes = Vec::with_capacity(m.len() as usize);
    f.take(MAX_METRICS_BYTES + 1).read_to_end(&mut bytes).map_err(|e| io_err(p, format!("cannot read: {e}")))?;
    if bytes.len() as u64 > MAX_METRICS_BYTES {
        return Err(io_err(p, "grew above the 256 MiB limit of a metrics file while being read"));
    }
    Ok(bytes)
}

/// Split a file's records into runs (see the module's documentation).
fn runs_of_file(path: &Path, recs: Vec<Record>) -> Result<Vec<Run>> {
    fn close(path: &Path, cur: &mut Vec<Record>, runs: &mut Vec<Run>) -> Result<()> {
        if cur.is_empty() {
            return Ok(());
        }
        let mut recs = std::mem::take(cur);
        recs.sort_by_key(|r| r.rank);
        let p = recs[0].ranks;
        if recs.len() != p {
            let (a, b) = (recs.iter().map(|r| r.line).min().unwrap(), recs.iter().map(|r| r.line).max().unwrap());
            let have: Vec<String> = recs.iter().map(|r| r.rank.to_string()).collect();
            return Err(Error::Message(format!(
                "{}:{a}-{b}: a run of {p} ranks with records of {} only (ranks {}): incomplete run",
                path.display(),
                recs.len(),
                have.join(",")
            )));
        }
        runs.push(Run { file: path.to_path_buf(), recs });
        Ok(())
    }
    let mut runs = Vec::new();
    let mut cur: Vec<Record> = Vec::new();
    for r in recs {
        let new_run = cur
            .first()
            .is_some_and(|f| f.key() != r.key() || cur.len() == f.ranks || cur.iter().any(|c| c.rank == r.rank));
        if new_run {
            close(path, &mut cur, &mut runs)?;
        }
        cur.push(r);
    }
    close(path, &mut cur, &mut runs)?;
    Ok(runs)
}

/// Read `inputs` (files, or directories searched for `*.jsonl`) into runs.
/// Also returns the files read. Refuses, naming the file (and line), an
/// unreadable file, a malformed line, an incomplete run and an empty set.
pub fn load_runs(inputs: &[PathBuf]) -> Result<(Vec<Run>, Vec<PathBuf>)> {
    let mut files: Vec<PathBuf> = Vec::new();
    for p in inputs {
        let m = std::fs::metadata(p).map_err(|e| io_err(p, format!("cannot read: {e}")))?;
        if m.is_dir() {
            jsonl_files(p, &mut files, 0)?;
        } else {
            regular_file(p)?;
            files.push(p.clone());
        }
    }
    // The same file named twice (or found twice) is read once.
    let mut seen = BTreeSet::new();
    files.retain(|f| seen.insert(std::fs::canonicalize(f).unwrap_or_else(|_| f.clone())));
    let mut runs = Vec::new();
    for f in &files {
        let bytes = read_capped(f)?;
        let mut recs = Vec::new();
        for (i, raw) in bytes.split(|&b| b == b'\n').enumerate() {
            let line = i + 1;
            let bad = |m: String| Error::Message(format!("{}:{line}: {m}", f.display()));
            let text = std::str::from_utf8(raw).map_err(|_| bad("not UTF-8 text".into()))?;
            let text = text.trim();
            if text.is_empty() {
                continue;
            }
            recs.push(parse_record(text, line).map_err(bad)?);
        }
        runs.extend(runs_of_file(f, recs)?);
    }
    if runs.is_empty() {
        let names: Vec<String> = inputs.iter().map(|p| p.display().to_string()).collect();
        return Err(Error::Message(format!(
            "no metrics records in {} (give --metrics .jsonl files or directories of them)",
            names.join(", ")
        )));
    }
    Ok((runs, files))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// A good record of rank `rank` of `ranks`, with `edit` applied.
    fn line(rank: usize, ranks: usize, edit: impl FnOnce(&mut serde_json::Map<String, Value>)) -> String {
        let mut v = json!({
            "command": "render",
            "dataset": "/data/sim/plt0100",
            "rank": rank,
            "ranks": ranks,
            "threads": 4,
            "image": [640, 480],
            "tile_size": 256,
            "mpi": "MPI 3.1, Open MPI v4.1.4",
            "phases_s": {"load": 0.5, "read+build": 1.5, "render": 2.0, "composite": 0.25, "write": 0.125, "total": 4.5},
            "bytes_sent": 1000,
            "bytes_read": 2.5e6,
            "peak_rss_bytes": 3e8,
            "bricks": 12,
            "node_cores": 16,
            "ranks_per_node": 2,
            "nodes": null,
            "git_revision": "ignored",
        });
        edit(v.as_object_mut().unwrap());
        v.to_string()
    }

    fn good(rank: usize, ranks: usize) -> String {
        line(rank, ranks, |_| {})
    }

    #[test]
    fn a_good_record_gives_every_field() {
        let r = parse_record(&good(1, 2), 7).unwrap();
        assert_eq!((r.line, r.command.as_str(), r.dataset.as_str()), (7, "render", "/data/sim/plt0100"));
        assert_eq!((r.rank, r.ranks, r.threads, r.image, r.tile_size), (1, 2, 4, (640, 480), 256));
        assert_eq!(r.phases, [0.5, 1.5, 2.0, 0.25, 0.125, 4.5]);
        assert_eq!((r.bytes_sent, r.bytes_read, r.peak_rss, r.bricks), (1000.0, 2.5e6, 3e8, 12.0));
        assert!(r.mpi);
        assert_eq!((r.node_cores, r.ranks_per_node, r.nodes), (Some(16), Some(2), None));
    }

    #[test]
    fn optional_fields_take_their_defaults() {
        let text = line(0, 1, |o| {
            for k in ["command", "dataset", "tile_size", "mpi", "bytes_sent", "bytes_read", "node_cores"] {
                o.remove(k);
            }
            o.insert("peak_rss_bytes".into(), Value::Null);
            o.insert("phases_s".into(), json!({"render": 1.0, "total": 2.0}));
        });
        let r = parse_record(&text, 1).unwrap();
        assert_eq!((r.command.as_str(), r.dataset.as_str(), r.tile_size), ("", "", 2048));
        assert_eq!(r.phases, [0.0, 0.0, 1.0, 0.0, 0.0, 2.0]);
        assert_eq!((r.bytes_sent, r.bytes_read, r.peak_rss), (0.0, 0.0, 0.0));
        // Without `mpi`: MPI when there are several ranks.
        assert!(!r.mpi);
        assert!(parse_record(&line(0, 2, |o| drop(o.remove("mpi"))), 1).unwrap().mpi);
        assert!(!parse_record(&line(0, 1, |o| drop(o.insert("mpi".into(), json!("single process")))), 1).unwrap().mpi);
        assert_eq!(r.node_cores, None);
    }

    #[test]
    fn bad_records_are_refused_with_the_reason() {
        let set = |k: &'static str, v: Value| move |o: &mut serde_json::Map<String, Value>| drop(o.insert(k.into(), v));
        let cases: Vec<(String, &str)> = vec![
            ("{\"rank\": 0,".into(), "malformed JSON"),
            ("[1, 2]".into(), "not a JSON object"),
            (line(0, 1, |o| drop(o.remove("threads"))), "no field 'threads'"),
            (line(0, 1, set("threads", json!(0))), "field 'threads' is 0"),
            (line(0, 1, set("threads", json!(-2))), "field 'threads' is not a non-negative integer"),
            (line(0, 1, set("ranks", json!(0))), "field 'ranks' is 0"),
            (line(2, 2, |_| {}), "field 'rank' is 2, not below 'ranks' (2)"),
            (line(0, 1, set("image", json!([640]))), "field 'image' is missing or not [width, height]"),
            (line(0, 1, set("image", json!([0, 480]))), "field 'image' is not [width, height] in positive pixels"),
            (line(0, 1, set("tile_size", json!(0))), "field 'tile_size' is not a positive integer"),
            (line(0, 1, set("phases_s", json!(3))), "no object 'phases_s'"),
            (line(0, 1, set("phases_s", json!({"render": 1.0}))), "no field 'phases_s.total'"),
            (line(0, 1, set("phases_s", json!({"total": 0.0}))), "not a timed run"),
            (
                line(0, 1, set("phases_s", json!({"render": -1.0, "total": 1.0}))),
                "'phases_s.render' is not a non-negative",
            ),
            (line(0, 1, set("bytes_read", json!("many"))), "field 'bytes_read' is not a non-negative finite number"),
            (line(0, 1, set("dataset", json!(5))), "field 'dataset' is not a string"),
            (line(0, 1, set("node_cores", json!(0))), "field 'node_cores' is not an integer from 1 to"),
        ];
        for (text, want) in cases {
            match parse_record(&text, 1) {
                Ok(r) => panic!("accepted {text}: {r:?}"),
                Err(e) => assert!(e.contains(want), "{text}: '{e}' does not say '{want}'"),
            }
        }
    }

    #[test]
    fn a_file_splits_into_runs_where_they_end() {
        let recs = |lines: &[String]| -> Vec<Record> {
            lines.iter().enumerate().map(|(i, l)| parse_record(l, i + 1).unwrap()).collect()
        };
        let path = Path::new("m.jsonl");
        // Two 2-rank runs back to back (ranks out of order), then a 1-rank one.
        let lines = [good(1, 2), good(0, 2), good(0, 2), good(1, 2), good(0, 1)];
        let runs = runs_of_file(path, recs(&lines)).unwrap();
        let shape: Vec<(usize, Vec<usize>, usize)> =
            runs.iter().map(|r| (r.ranks(), r.recs.iter().map(|x| x.rank).collect(), r.first_line())).collect();
        assert_eq!(shape, vec![(2, vec![0, 1], 1), (2, vec![0, 1], 3), (1, vec![0], 5)]);
        // A rank that repeats before the run is complete: incomplete run.
        let lines = [good(0, 3), good(1, 3), good(1, 3), good(2, 3)];
        let e = runs_of_file(path, recs(&lines)).unwrap_err().to_string();
        assert!(e.contains("m.jsonl:1-2: a run of 3 ranks with records of 2 only (ranks 0,1)"), "{e}");
    }
}
