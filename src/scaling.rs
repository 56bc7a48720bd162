//! Scaling studies from `--metrics` records: `brickcast scaling report`
//! (a CSV of runs, plots of phases, speed-up and the ranks x threads sweep,
//! a markdown summary) and `brickcast scaling predict` (a cost model
//! calibrated on measured runs, extrapolated to other rank counts and image
//! sizes). The model is stated in docs/tuning.md.
//!
//! A *run* is one job: one record per rank, ranks 0..P-1, as `--metrics`
//! writes them. A file holds one run, or several one after another (files
//! concatenated): a new run starts where the configuration changes, a rank
//! repeats, or the previous run has all its ranks. Runs of the same
//! configuration (command, dataset, image, ranks, threads) are repeats; the
//! plots and speed-ups use the fastest of them.

use crate::cli::{ScalingAction, ScalingArgs, ScalingPredictArgs, ScalingReportArgs};
use crate::error::{Error, Result};
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Bytes of one partial-image pixel: 3 float32 colours + 3 float32
/// transmittances ([`crate::image::Pixel`]).
pub const PIXEL_BYTES: f64 = std::mem::size_of::<crate::image::Pixel>() as f64;

/// Bytes per pixel rank 0 holds for the whole image of an untiled render:
/// the gathered partial image (24), its RGBA float copy (16) and the
/// writers' buffers (16 + 3), as the pipeline accounts `img_MB`.
pub const FULL_IMAGE_BYTES_PER_PIXEL: f64 = PIXEL_BYTES + 16.0 + 16.0 + 3.0;

const PHASES: [&str; 6] = crate::telemetry::Telemetry::PHASES;
const LOAD: usize = 0;
const BUILD: usize = 1;
const RENDER: usize = 2;
const COMPOSITE: usize = 3;
const WRITE: usize = 4;
const TOTAL: usize = 5;

// ---------------------------------------------------------------------------
// Records and runs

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
    fn first(&self) -> &Record {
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
    fn image_text(&self) -> String {
        let (w, h) = self.image();
        format!("{w}x{h}")
    }
    fn config(&self) -> (String, String, (usize, usize), usize, usize) {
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

fn io_err(path: &Path, message: impl Into<String>) -> Error {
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

// ---------------------------------------------------------------------------
// Least squares

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Weighted least squares: the `c` minimising sum_i w_i^2 (X_i c - y_i)^2
/// (columns scaled to unit norm, modified Gram-Schmidt with
/// re-orthogonalisation); `None` when the columns are (nearly) dependent or
/// there are fewer rows than columns.
pub fn least_squares(x: &[Vec<f64>], y: &[f64], w: &[f64]) -> Option<Vec<f64>> {
    let m = y.len();
    let n = x.first()?.len();
    if m < n || n == 0 {
        return None;
    }
    let mut q: Vec<Vec<f64>> = (0..n).map(|j| (0..m).map(|i| w[i] * x[i][j]).collect()).collect();
    let mut b: Vec<f64> = (0..m).map(|i| w[i] * y[i]).collect();
    let scale: Vec<f64> = q.iter().map(|c| dot(c, c).sqrt()).collect();
    if scale.iter().any(|&s| !(s > 0.0 && s.is_finite())) {
        return None;
    }
    for (c, s) in q.iter_mut().zip(&scale) {
        c.iter_mut().for_each(|v| *v /= s);
    }
    let mut r = vec![vec![0.0; n]; n];
    for j in 0..n {
        for _ in 0..2 {
            for k in 0..j {
                let d = dot(&q[k], &q[j]);
                r[k][j] += d;
                let qk = q[k].clone();
                q[j].iter_mut().zip(&qk).for_each(|(v, u)| *v -= d * u);
            }
        }
        let nj = dot(&q[j], &q[j]).sqrt();
        if nj < 1e-9 {
            return None;
        }
        r[j][j] = nj;
        q[j].iter_mut().for_each(|v| *v /= nj);
    }
    let mut qb = vec![0.0; n];
    for j in 0..n {
        let d = dot(&q[j], &b);
        qb[j] = d;
        b.iter_mut().zip(&q[j]).for_each(|(v, u)| *v -= d * u);
    }
    let mut c = vec![0.0; n];
    for j in (0..n).rev() {
        let s: f64 = ((j + 1)..n).map(|k| r[j][k] * c[k]).sum();
        c[j] = (qb[j] - s) / r[j][j];
    }
    Some(c.iter().zip(&scale).map(|(v, s)| v / s).collect())
}

/// [`least_squares`] with non-negative coefficients: a column whose
/// coefficient comes out negative is fixed at 0 and the rest refitted.
/// `None` when the columns left are dependent.
fn least_squares_nonneg(x: &[Vec<f64>], y: &[f64], w: &[f64]) -> Option<Vec<f64>> {
    let n = x.first()?.len();
    let mut active: Vec<usize> = (0..n).collect();
    loop {
        if active.is_empty() {
            return Some(vec![0.0; n]);
        }
        let xa: Vec<Vec<f64>> = x.iter().map(|row| active.iter().map(|&j| row[j]).collect()).collect();
        let c = least_squares(&xa, y, w)?;
        match c.iter().enumerate().filter(|(_, v)| **v < 0.0).min_by(|a, b| a.1.total_cmp(b.1)) {
            Some((k, _)) => {
                active.remove(k);
            }
            None => {
                let mut full = vec![0.0; n];
                for (k, &j) in active.iter().enumerate() {
                    full[j] = c[k];
                }
                return Some(full);
            }
        }
    }
}

/// Relative weights: 1/y (each run's error counts as a fraction of itself).
fn rel_weights(y: &[f64]) -> Vec<f64> {
    y.iter().map(|&v| 1.0 / v.max(1e-12)).collect()
}

/// The one-coefficient fit y = c x in relative terms.
fn fit_proportional(x: &[f64], y: &[f64]) -> Option<f64> {
    let rows: Vec<Vec<f64>> = x.iter().map(|&v| vec![v]).collect();
    least_squares(&rows, y, &rel_weights(y)).map(|c| c[0])
}

// ---------------------------------------------------------------------------
// The cost model

/// Pixel bytes a rank sends in binary swap: N b (1 - 1/P).
pub fn swap_bytes(ranks: usize, pixels: f64) -> f64 {
    PIXEL_BYTES * pixels * (1.0 - 1.0 / ranks as f64)
}

/// Binary-swap rounds of an image: log2 P per tile.
pub fn rounds(ranks: usize, tiles: usize) -> f64 {
    (ranks as f64).log2() * tiles as f64
}

/// Bytes rank 0 receives in the final gather: N b (1 - 1/P) untiled; none
/// when tiled (tiles are written without a gather).
pub fn gather_bytes(ranks: usize, pixels: f64, tiled: bool) -> f64 {
    if tiled {
        0.0
    } else {
        swap_bytes(ranks, pixels)
    }
}

/// Image buffers of (rank 0, any other rank), bytes. Untiled: rank 0 holds
/// its band N b / P and the whole image (N x 59 B); another rank its
/// render footprint (about N P^(-2/3) pixels, a 1/P box of a cube seen
/// from outside) and half as much received in a swap round. Tiled (T^2 the
/// tile's pixels): every rank two tiles' partial images plus its bands of
/// all tiles (N b / P); rank 0 also a PNG strip and the one it receives
/// (2 x 3 W T).
pub fn image_bytes(ranks: usize, image: (usize, usize), tile: usize) -> (f64, f64) {
    let (w, h) = (image.0 as f64, image.1 as f64);
    let n = w * h;
    let p = ranks as f64;
    if tiles_of(image, tile) > 1 {
        let t2 = (tile as f64).min(w) * (tile as f64).min(h);
        // Tiles in flight (up to 3 rendered ahead or rendering, one
        // compositing with its parts: `budget::image_bytes`).
        let other = 5.0 * PIXEL_BYTES * t2 + PIXEL_BYTES * n / p;
        (other + 6.0 * w * (tile as f64).min(h), other)
    } else {
        let rank0 = PIXEL_BYTES * n / p + FULL_IMAGE_BYTES_PER_PIXEL * n;
        let other = 1.5 * PIXEL_BYTES * n * p.powf(-2.0 / 3.0);
        (rank0, other)
    }
}

/// One configuration to predict.
#[derive(Clone, Debug)]
pub struct Case {
    pub ranks: usize,
    pub threads: usize,
    pub image: (usize, usize),
    pub tile_size: usize,
    /// Bytes of field data read, summed over ranks.
    pub data_bytes: f64,
}

impl Case {
    fn of(run: &Run) -> Case {
        Case {
            ranks: run.ranks(),
            threads: run.threads(),
            image: run.image(),
            tile_size: run.tile_size(),
            data_bytes: run.bytes_read(),
        }
    }
    fn pixels(&self) -> f64 {
        self.image.0 as f64 * self.image.1 as f64
    }
    fn tiles(&self) -> usize {
        tiles_of(self.image, self.tile_size)
    }
}

/// The model's times (s) and memory (bytes) for one [`Case`].
#[derive(Clone, Debug)]
pub struct Prediction {
    pub load: f64,
    pub build: f64,
    pub render: f64,
    pub composite: f64,
    pub write: f64,
    pub other: f64,
    pub total: f64,
    /// Peak RSS of rank 0 and of another rank (`None` uncalibrated).
    pub mem_rank0: Option<f64>,
    pub mem_other: Option<f64>,
}

/// The fitted constants (docs/tuning.md, "The cost model").
#[derive(Clone, Debug)]
pub struct Model {
    pub dataset: String,
    pub command: String,
    /// Render: pixels per core-second (render = N / (P T rate)).
    pub rate: f64,
    /// Composite: seconds per binary-swap round.
    pub alpha: f64,
    /// Composite: seconds per byte a rank sends in the swap.
    pub beta: f64,
    /// Gather: seconds per byte rank 0 receives (1 / beta').
    pub gamma: f64,
    /// How the composite constants were obtained.
    pub composite_fit: String,
    /// Read + build: seconds per byte of data per rank.
    pub build: f64,
    /// Write: seconds per pixel.
    pub write: f64,
    /// Write: fixed seconds (0 unless the runs have two image sizes or more).
    pub write_fixed: f64,
    /// Load (metadata, open): seconds, the mean of the runs.
    pub load: f64,
    /// Untimed rest of the wall time: seconds, the mean of the runs.
    pub other: f64,
    /// Memory: fixed bytes per rank and the factor on data bytes per rank.
    pub memory: Option<(f64, f64)>,
    pub memory_fit: String,
    /// Reference data: bytes read summed over ranks, and bricks, of the
    /// calibration run with the fewest ranks.
    pub data_bytes: f64,
    pub bricks: f64,
    /// Threads per rank of most calibration runs.
    pub threads: usize,
    pub runs: usize,
}

impl Model {
    /// Fit the model to `runs` (one dataset and command). `alpha`: fix the
    /// composite latency instead of fitting it.
    pub fn calibrate(runs: &[Run], alpha: Option<f64>) -> Result<Model> {
        let Some(first) = runs.first() else {
            return Err(Error::Message("no calibration runs".into()));
        };
        // Render: t = N / (P T) / rate.
        let rr: Vec<&Run> = runs.iter().filter(|r| r.phase(RENDER) > 0.0).collect();
        let x: Vec<f64> = rr.iter().map(|r| r.pixels() / r.cores() as f64).collect();
        let y: Vec<f64> = rr.iter().map(|r| r.phase(RENDER)).collect();
        let inv_rate = fit_proportional(&x, &y)
            .filter(|c| *c > 0.0)
            .ok_or_else(|| Error::Message("the calibration runs have no render times to fit".into()))?;
        // Composite, from runs of 2 ranks or more.
        let multi: Vec<&Run> = runs.iter().filter(|r| r.ranks() >= 2).collect();
        if multi.is_empty() {
            return Err(Error::Message(
                "scaling predict needs a calibration run of 2 ranks or more: the composite is fitted from those".into(),
            ));
        }
        let feats = |r: &Run| {
            let n = r.pixels();
            let tiled = r.tiles() > 1;
            (rounds(r.ranks(), r.tiles()), swap_bytes(r.ranks(), n), gather_bytes(r.ranks(), n, tiled))
        };
        let yc: Vec<f64> = multi.iter().map(|r| r.composite_path()).collect();
        let wc = rel_weights(&yc);
        let any_tiled = multi.iter().any(|r| r.tiles() > 1);
        let any_untiled = multi.iter().any(|r| r.tiles() == 1);
        let (a, b, g, how) = match alpha {
            Some(a) => {
                let y2: Vec<f64> = multi.iter().zip(&yc).map(|(r, t)| t - a * feats(r).0).collect();
                let sep = any_tiled && any_untiled;
                let rows: Vec<Vec<f64>> = multi
                    .iter()
                    .map(|r| {
                        let f = feats(r);
                        if sep {
                            vec![f.1, f.2]
                        } else {
                            vec![f.1 + f.2]
                        }
                    })
                    .collect();
                let c = least_squares_nonneg(&rows, &y2, &wc).unwrap_or(vec![0.0; rows[0].len()]);
                if sep {
                    (a, c[0], c[1], "alpha fixed by --alpha; beta, gamma fitted".to_string())
                } else {
                    (a, c[0], c[0], "alpha fixed by --alpha; beta fitted, gamma = beta (not separable)".to_string())
                }
            }
            None => {
                let three = (any_tiled && any_untiled)
                    .then(|| {
                        let rows: Vec<Vec<f64>> = multi
                            .iter()
                            .map(|r| {
                                let f = feats(r);
                                vec![f.0, f.1, f.2]
                            })
                            .collect();
                        least_squares_nonneg(&rows, &yc, &wc)
                    })
                    .flatten();
                if let Some(c) = three {
                    (c[0], c[1], c[2], "alpha, beta, gamma fitted (tiled and untiled runs)".to_string())
                } else {
                    let rows: Vec<Vec<f64>> = multi
                        .iter()
                        .map(|r| {
                            let f = feats(r);
                            vec![f.0, f.1 + f.2]
                        })
                        .collect();
                    match least_squares_nonneg(&rows, &yc, &wc) {
                        Some(c) => (
                            c[0],
                            c[1],
                            c[1],
                            "alpha, beta fitted; gamma = beta (the gather's bytes are proportional to the swap's \
                             in these runs)"
                                .to_string(),
                        ),
                        None => {
                            // alpha and beta are not separable (one
                            // configuration): alpha from the run that
                            // sends the fewest bytes (latency-bound), beta
                            // from what the others leave.
                            let k = (0..multi.len())
                                .min_by(|&i, &j| {
                                    let (fi, fj) = (feats(multi[i]), feats(multi[j]));
                                    (fi.1 + fi.2).total_cmp(&(fj.1 + fj.2))
                                })
                                .unwrap();
                            let a = yc[k] / feats(multi[k]).0.max(1e-12);
                            let rest: Vec<usize> = (0..multi.len()).filter(|&i| i != k).collect();
                            let b = if rest.is_empty() {
                                0.0
                            } else {
                                let rows: Vec<Vec<f64>> = rest
                                    .iter()
                                    .map(|&i| {
                                        let f = feats(multi[i]);
                                        vec![f.1 + f.2]
                                    })
                                    .collect();
                                let y2: Vec<f64> = rest.iter().map(|&i| yc[i] - a * feats(multi[i]).0).collect();
                                let w2: Vec<f64> = rest.iter().map(|&i| wc[i]).collect();
                                least_squares_nonneg(&rows, &y2, &w2).map(|c| c[0]).unwrap_or(0.0)
                            };
                            (
                                a,
                                b,
                                b,
                                "alpha and beta not separable (one composite configuration): alpha from the \
                                 smallest run, beta from the rest (0 if none), gamma = beta; calibrate with two \
                                 image sizes at 2+ ranks, or give --alpha"
                                    .to_string(),
                            )
                        }
                    }
                }
            }
        };
        let how = if alpha.is_none() && !how.starts_with("alpha and beta not separable") {
            let zero: Vec<&str> =
                [("alpha", a), ("beta", b)].iter().filter(|(_, v)| *v == 0.0).map(|(n, _)| *n).collect();
            if zero.is_empty() {
                how
            } else {
                format!(
                    "{how}; {} came out negative and is fixed at 0 (noisy runs: repeat them, or add a larger image)",
                    zero.join(" and ")
                )
            }
        } else {
            how
        };
        // Read + build: t = c_b D / P.
        let xb: Vec<f64> = runs.iter().map(|r| r.bytes_read() / r.ranks() as f64).collect();
        let yb: Vec<f64> = runs.iter().map(|r| r.phase(BUILD)).collect();
        let build = if xb.iter().any(|&v| v > 0.0) && yb.iter().any(|&v| v > 0.0) {
            let idx: Vec<usize> = (0..runs.len()).filter(|&i| yb[i] > 0.0).collect();
            fit_proportional(
                &idx.iter().map(|&i| xb[i]).collect::<Vec<_>>(),
                &idx.iter().map(|&i| yb[i]).collect::<Vec<_>>(),
            )
            .unwrap_or(0.0)
            .max(0.0)
        } else {
            0.0
        };
        // Write: t = w0 + c_w N (w0: the encoder's and the file's fixed
        // cost; only with two image sizes or more).
        let wr: Vec<&Run> = runs.iter().filter(|r| r.phase(WRITE) > 0.0).collect();
        let yw: Vec<f64> = wr.iter().map(|r| r.phase(WRITE)).collect();
        let rows: Vec<Vec<f64>> = wr.iter().map(|r| vec![1.0, r.pixels()]).collect();
        let (write_fixed, write) = match least_squares_nonneg(&rows, &yw, &rel_weights(&yw)) {
            Some(c) => (c[0], c[1]),
            None => {
                (0.0, fit_proportional(&wr.iter().map(|r| r.pixels()).collect::<Vec<_>>(), &yw).unwrap_or(0.0).max(0.0))
            }
        };
        let nr = runs.len() as f64;
        let load = runs.iter().map(|r| r.phase(LOAD)).sum::<f64>() / nr;
        let other = runs
            .iter()
            .map(|r| {
                r.total() - (r.phase(LOAD) + r.phase(BUILD) + r.phase(RENDER) + r.composite_path() + r.phase(WRITE))
            })
            .sum::<f64>()
            / nr;
        // Reference data: the run with the fewest ranks.
        let refr = runs.iter().min_by_key(|r| (r.ranks(), r.threads())).unwrap();
        // Threads: the most common.
        let mut tc: BTreeMap<usize, usize> = BTreeMap::new();
        for r in runs {
            *tc.entry(r.threads()).or_default() += 1;
        }
        let threads = tc.iter().max_by_key(|(t, c)| (**c, std::cmp::Reverse(**t))).map(|(t, _)| *t).unwrap_or(1);
        // Memory of rank 0: RSS - image = M0 + k D / P, from the MPI runs
        // when there are some (MPI's libraries and shared-memory segments
        // are part of a rank's fixed memory at any larger P).
        let mut mr: Vec<&Run> = runs.iter().filter(|r| r.rss_rank0() > 0.0).collect();
        if mr.iter().any(|r| r.first().mpi) {
            mr.retain(|r| r.first().mpi);
        }
        let (memory, memory_fit) = if mr.is_empty() {
            (None, "no peak_rss_bytes in the records: memory not calibrated".to_string())
        } else {
            let xm: Vec<f64> = mr.iter().map(|r| r.bytes_read() / r.ranks() as f64).collect();
            let ym: Vec<f64> =
                mr.iter().map(|r| r.rss_rank0() - image_bytes(r.ranks(), r.image(), r.tile_size()).0).collect();
            let rows: Vec<Vec<f64>> = xm.iter().map(|&v| vec![1.0, v]).collect();
            let spread = xm.iter().cloned().fold(0.0, f64::max) > 1.01 * xm.iter().cloned().fold(f64::MAX, f64::min);
            let fitted = spread
                .then(|| least_squares(&rows, &ym, &rel_weights(&ym)))
                .flatten()
                .filter(|c| c[0] >= 0.0 && (0.5..=4.0).contains(&c[1]));
            match fitted {
                Some(c) => (Some((c[0], c[1])), "M0 and k fitted (rank 0's peak RSS less its image buffers)".into()),
                None => {
                    let r0 = mr.iter().min_by_key(|r| (r.ranks(), r.image().0 * r.image().1)).unwrap();
                    let m0 = r0.rss_rank0()
                        - image_bytes(r0.ranks(), r0.image(), r0.tile_size()).0
                        - r0.bytes_read() / r0.ranks() as f64;
                    (
                        Some((m0.max(0.0), 1.0)),
                        format!(
                            "k = 1 assumed; M0 from the {}-rank{} run's rank-0 RSS less its image and data{}",
                            r0.ranks(),
                            if r0.first().mpi { " MPI" } else { "" },
                            if spread { " (a fit of k fell outside 0.5-4)" } else { "" }
                        ),
                    )
                }
            }
        };
        Ok(Model {
            dataset: first.dataset().to_string(),
            command: first.command().to_string(),
            rate: 1.0 / inv_rate,
            alpha: a,
            beta: b,
            gamma: g,
            composite_fit: how,
            build,
            write,
            write_fixed,
            load,
            other,
            memory,
            memory_fit,
            data_bytes: refr.bytes_read(),
            bricks: refr.bricks(),
            threads,
            runs: runs.len(),
        })
    }

    /// The model's times and memory for `c`.
    pub fn predict(&self, c: &Case) -> Prediction {
        let n = c.pixels();
        // Ranks beyond one per brick hold no data: they neither build nor
        // render (the data's share and the render work stop shrinking).
        let bricks = if self.data_bytes > 0.0 && self.bricks > 0.0 {
            self.bricks * c.data_bytes / self.data_bytes
        } else {
            f64::INFINITY
        };
        let p = (c.ranks as f64).min(bricks.max(1.0));
        let tiles = c.tiles();
        let render = n / (p * c.threads as f64 * self.rate);
        let composite = if c.ranks > 1 {
            self.alpha * rounds(c.ranks, tiles)
                + self.beta * swap_bytes(c.ranks, n)
                + self.gamma * gather_bytes(c.ranks, n, tiles > 1)
        } else {
            0.0
        };
        let build = self.build * c.data_bytes / p;
        let write = self.write_fixed + self.write * n;
        let total = self.load + build + render + composite + write + self.other;
        let (i0, i1) = image_bytes(c.ranks, c.image, c.tile_size);
        let mem = self.memory.map(|(m0, k)| m0 + k * c.data_bytes / p);
        Prediction {
            load: self.load,
            build,
            render,
            composite,
            write,
            other: self.other,
            total,
            mem_rank0: mem.map(|m| m + i0),
            mem_other: if c.ranks > 1 { mem.map(|m| m + i1) } else { None },
        }
    }
}

// ---------------------------------------------------------------------------
// Formatting

/// Seconds with about 3 significant digits.
fn secs(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if x >= 100.0 {
        format!("{x:.0}")
    } else if x >= 1.0 {
        format!("{x:.2}")
    } else if x >= 0.001 {
        format!("{x:.4}")
    } else {
        format!("{x:.2e}")
    }
}

fn mb(x: f64) -> String {
    format!("{:.1}", x / 1e6)
}

fn rel(model: f64, measured: f64) -> String {
    if measured > 0.0 {
        format!("{:+.1}%", 100.0 * (model / measured - 1.0))
    } else {
        "-".into()
    }
}

/// A short name for a dataset: its last path component.
fn short(ds: &str) -> String {
    let base = ds.rsplit('/').find(|s| !s.is_empty()).unwrap_or(ds);
    if base.is_empty() {
        "?".into()
    } else {
        base.to_string()
    }
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

// ---------------------------------------------------------------------------
// Outputs: temporaries beside the destination, renamed into place together.

struct OutDir {
    dir: PathBuf,
    /// (destination, temporary)
    files: Vec<(PathBuf, PathBuf)>,
    inputs: Vec<(PathBuf, Option<(u64, u64)>)>,
    /// The directory was made by this run (removed again on failure if empty).
    created: bool,
}

fn identity(p: &Path) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(p).ok().map(|m| (m.dev(), m.ino()))
}

impl OutDir {
    /// Validate `-o DIR` (an existing directory, or a new one) against the
    /// inputs; nothing is created yet.
    fn check(dir: &Path) -> Result<()> {
        match std::fs::metadata(dir) {
            Ok(m) if m.is_dir() => Ok(()),
            Ok(_) => Err(Error::invalid(format!(
                "-o {}: exists and is not a directory (scaling report writes a directory of files)",
                dir.display()
            ))),
            Err(_) => Ok(()),
        }
    }

    fn create(dir: &Path, inputs: &[PathBuf]) -> Result<OutDir> {
        Self::check(dir)?;
        let created = !dir.exists();
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, format!("cannot create the output directory: {e}")))?;
        let inputs =
            inputs.iter().map(|p| (std::fs::canonicalize(p).unwrap_or_else(|_| p.clone()), identity(p))).collect();
        Ok(OutDir { dir: dir.to_path_buf(), files: Vec::new(), inputs, created })
    }

    /// The temporary file for `name` in the directory (registered for
    /// clean-up on failure or a signal).
    fn tmp(&mut self, name: &str) -> Result<PathBuf> {
        let dest = self.dir.join(name);
        let canon = std::fs::canonicalize(&self.dir).map(|d| d.join(name)).unwrap_or_else(|_| dest.clone());
        let id = identity(&dest);
        for (p, pid) in &self.inputs {
            if *p == canon || (id.is_some() && id == *pid) {
                return Err(Error::invalid(format!(
                    "-o {}: {} would replace an input file ({}); choose another directory",
                    self.dir.display(),
                    name,
                    p.display()
                )));
            }
        }
        if let Ok(m) = std::fs::symlink_metadata(&dest) {
            if !m.is_file() {
                return Err(io_err(&dest, "exists and is not a regular file"));
            }
        }
        let tmp = self.dir.join(format!(".{name}.partial-{}", std::process::id()));
        crate::output::plan::temps::register(&tmp);
        self.files.push((dest, tmp.clone()));
        Ok(tmp)
    }

    fn commit(&self) -> Result<()> {
        crate::output::plan::temps::while_locked(|list| {
            for (dest, tmp) in &self.files {
                std::fs::rename(tmp, dest)
                    .map_err(|e| io_err(dest, format!("cannot move the finished file into place: {e}")))?;
                list.retain(|x| x != tmp);
            }
            crate::output::plan::temps::mark_committed();
            Ok(())
        })
    }

    fn discard(&self) {
        for (_, tmp) in &self.files {
            let _ = std::fs::remove_file(tmp);
            crate::output::plan::temps::unregister(tmp);
        }
        if self.created {
            let _ = std::fs::remove_dir(&self.dir);
        }
    }
}

// ---------------------------------------------------------------------------
// Report

/// A speed-up or weak-scaling series: per core count, the fastest run.
#[derive(Clone, Debug)]
pub struct Series {
    pub label: String,
    /// (cores, total s, index into the sorted runs), by cores.
    pub points: Vec<(usize, f64, usize)>,
}

impl Series {
    fn reference(&self) -> (usize, f64) {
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

// ---------------------------------------------------------------------------
// Plots

/// The plots' font (DejaVu Sans, registered once for all plots).
fn font() -> bool {
    crate::tfhelper::font()
}

fn save_png(tmp: &Path, buf: &[u8], w: u32, h: u32) -> Result<()> {
    image::save_buffer_with_format(tmp, buf, w, h, image::ExtendedColorType::Rgb8, image::ImageFormat::Png)
        .map_err(|e| io_err(tmp, format!("plot: {e}")))
}

/// The last index of `n` segments (plotters' integer ranges include their end).
fn last(n: usize) -> i32 {
    (n as i32 - 1).max(0)
}

/// An axis tick: no trailing zeros.
fn tick(v: f64) -> String {
    let t = if v >= 10.0 {
        format!("{v:.0}")
    } else if v >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    };
    if t.contains('.') {
        t.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        t
    }
}

const SERIES_COLORS: [(u8, u8, u8); 8] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
];

fn plot_phases(tmp: &Path, a: &Analysis) -> Result<()> {
    use plotters::prelude::*;
    let err = |e: String| io_err(tmp, format!("phases plot: {e}"));
    let text = font();
    let n = a.runs.len();
    let (pw, ph) = ((160 + 64 * n).clamp(720, 4000) as u32, 560u32);
    let mut buf = vec![255u8; (pw * ph * 3) as usize];
    let stacks: Vec<[f64; 5]> = a
        .runs
        .iter()
        .map(|r| [r.phase(LOAD), r.phase(BUILD), r.phase(RENDER), r.composite_path(), r.phase(WRITE)])
        .collect();
    let ymax =
        stacks.iter().zip(&a.runs).map(|(s, r)| s.iter().sum::<f64>().max(r.total())).fold(0.0, f64::max).max(1e-9)
            * 1.25;
    let labels: Vec<String> = a
        .runs
        .iter()
        .map(|r| {
            let (w, h) = r.image();
            let img = if w == h { w.to_string() } else { format!("{w}x{h}") };
            let mark = if r.excluded() { " (oversub.)" } else { "" };
            format!("{}x{} {img}{mark}", r.ranks(), r.threads())
        })
        .collect();
    let names = ["load", "read+build", "render", "composite (critical path)", "write"];
    let colors = [
        RGBColor(160, 160, 160),
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
    ];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (pw, ph)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let mut chart = ChartBuilder::on(&root);
        chart.margin(14);
        if text {
            chart
                .caption("Phase times per run (slowest rank; oversub. = cores oversubscribed)", ("sans-serif", 20))
                .x_label_area_size(44)
                .y_label_area_size(64);
        }
        let mut chart =
            chart.build_cartesian_2d((0..last(n)).into_segmented(), 0.0..ymax).map_err(|e| err(e.to_string()))?;
        if text {
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(n + 1)
                .x_label_formatter(&|v| match v {
                    SegmentValue::CenterOf(i) => labels.get(*i as usize).cloned().unwrap_or_default(),
                    _ => String::new(),
                })
                .x_desc("run: ranks x threads, image")
                .y_desc("seconds")
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        for (k, name) in names.iter().enumerate() {
            let c = colors[k];
            let s = chart
                .draw_series(stacks.iter().enumerate().map(|(i, st)| {
                    let lo: f64 = st[..k].iter().sum();
                    let mut r = Rectangle::new(
                        [(SegmentValue::Exact(i as i32), lo), (SegmentValue::Exact(i as i32 + 1), lo + st[k])],
                        c.filled(),
                    );
                    r.set_margin(0, 0, 8, 8);
                    r
                }))
                .map_err(|e| err(e.to_string()))?;
            if text {
                s.label(*name).legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], c.filled()));
            }
        }
        let s = chart
            .draw_series(a.runs.iter().enumerate().map(|(i, r)| {
                PathElement::new(
                    vec![(SegmentValue::Exact(i as i32), r.total()), (SegmentValue::Exact(i as i32 + 1), r.total())],
                    BLACK.stroke_width(2),
                )
            }))
            .map_err(|e| err(e.to_string()))?;
        if text {
            s.label("total (wall)").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], BLACK.stroke_width(2)));
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .border_style(BLACK)
                .background_style(WHITE.mix(0.85))
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    save_png(tmp, &buf, pw, ph)
}

fn plot_speedup(tmp: &Path, a: &Analysis) -> Result<()> {
    use plotters::prelude::*;
    let err = |e: String| io_err(tmp, format!("speed-up plot: {e}"));
    let text = font();
    let (pw, ph) = (1200u32, 540u32);
    let mut buf = vec![255u8; (pw * ph * 3) as usize];
    // Strong series with several core counts (or all, when none has).
    let mut strong: Vec<&Series> = a.strong.iter().filter(|s| s.points.len() >= 2).collect();
    if strong.is_empty() {
        strong = a.strong.iter().collect();
    }
    let all_cores: Vec<f64> =
        strong.iter().copied().chain(a.weak.iter()).flat_map(|s| s.points.iter().map(|p| p.0 as f64)).collect();
    let cmin = all_cores.iter().cloned().fold(f64::MAX, f64::min);
    let cmax = all_cores.iter().cloned().fold(0.0, f64::max);
    let (x0, x1) = (cmin / 1.5, (cmax * 1.5).max(cmin * 3.0));
    let sp = |s: &Series| -> Vec<(f64, f64)> {
        let t0 = s.reference().1;
        s.points.iter().map(|p| (p.0 as f64, (t0 / p.1).max(1e-9))).collect()
    };
    let eff = |s: &Series, weak: bool| -> Vec<(f64, f64)> {
        let (c0, t0) = s.reference();
        s.points.iter().map(|p| (p.0 as f64, if weak { t0 / p.1 } else { t0 / p.1 * c0 as f64 / p.0 as f64 })).collect()
    };
    let mut ys: Vec<f64> = strong.iter().flat_map(|s| sp(s).into_iter().map(|p| p.1)).collect();
    for s in &strong {
        let c0 = s.reference().0 as f64;
        ys.push(x1 / c0);
        ys.push(x0 / c0);
    }
    let ymin = ys.iter().cloned().fold(f64::MAX, f64::min).max(1e-6);
    let ymax = ys.iter().cloned().fold(0.0, f64::max).max(ymin * 2.0);
    let emax = strong
        .iter()
        .flat_map(|s| eff(s, false))
        .chain(a.weak.iter().flat_map(|s| eff(s, true)))
        .map(|p| p.1)
        .fold(1.0, f64::max)
        * 1.1;
    {
        let root = BitMapBackend::with_buffer(&mut buf, (pw, ph)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let (left, right) = root.split_horizontally(pw / 2);
        // Speed-up, log-log, with the ideal (cores / cores_ref).
        let mut cb = ChartBuilder::on(&left);
        cb.margin(14);
        if text {
            cb.caption("Strong scaling: speed-up", ("sans-serif", 20)).x_label_area_size(40).y_label_area_size(56);
        }
        let mut chart = cb
            .build_cartesian_2d((x0..x1).log_scale(), (ymin / 1.3..ymax * 1.3).log_scale())
            .map_err(|e| err(e.to_string()))?;
        if text {
            chart
                .configure_mesh()
                .x_desc("cores (ranks x threads)")
                .y_desc("speed-up T_ref / T")
                .x_label_formatter(&|x| tick(*x))
                .y_label_formatter(&|y| tick(*y))
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        for (k, s) in strong.iter().enumerate() {
            let (r, g, b) = SERIES_COLORS[k % SERIES_COLORS.len()];
            let c = RGBColor(r, g, b);
            let c0 = s.reference().0 as f64;
            let ideal = chart
                .draw_series(DashedLineSeries::new(vec![(c0, 1.0), (x1, x1 / c0)], 6, 4, c.mix(0.6).stroke_width(1)))
                .map_err(|e| err(e.to_string()))?;
            if text && k == 0 {
                ideal
                    .label("ideal (cores / cores_ref), dashed")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.mix(0.6).stroke_width(1)));
            }
            let series = chart
                .draw_series(LineSeries::new(sp(s), c.stroke_width(2)).point_size(4))
                .map_err(|e| err(e.to_string()))?;
            if text {
                series
                    .label(s.label.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
            }
        }
        // Oversubscribed runs: grey crosses, not joined (left out of the series).
        let over: Vec<(f64, f64)> = a
            .runs
            .iter()
            .filter(|r| r.excluded())
            .filter_map(|r| {
                let s = strong.iter().find(|s| {
                    a.runs[s.points[0].2].config().0 == r.command()
                        && a.runs[s.points[0].2].dataset() == r.dataset()
                        && a.runs[s.points[0].2].image() == r.image()
                })?;
                Some((r.cores() as f64, (s.reference().1 / r.total()).max(1e-9)))
            })
            .filter(|p| p.0 > x0 && p.0 < x1 && p.1 > ymin / 1.3 && p.1 < ymax * 1.3)
            .collect();
        if !over.is_empty() {
            let grey = RGBColor(128, 128, 128);
            let series = chart
                .draw_series(over.iter().map(|&p| Cross::new(p, 6, grey.stroke_width(2))))
                .map_err(|e| err(e.to_string()))?;
            if text {
                series
                    .label("oversubscribed (left out)")
                    .legend(move |(x, y)| Cross::new((x + 8, y), 5, grey.stroke_width(2)));
            }
        }
        if text {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .border_style(BLACK)
                .background_style(WHITE.mix(0.85))
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        // Efficiency, with the ideal 1; weak series dashed.
        let mut cb = ChartBuilder::on(&right);
        cb.margin(14);
        if text {
            cb.caption("Parallel efficiency", ("sans-serif", 20)).x_label_area_size(40).y_label_area_size(56);
        }
        let mut chart = cb.build_cartesian_2d((x0..x1).log_scale(), 0.0..emax).map_err(|e| err(e.to_string()))?;
        if text {
            chart
                .configure_mesh()
                .x_desc("cores (ranks x threads)")
                .y_desc("efficiency (strong: S cores_ref / cores; weak: T_ref / T)")
                .x_label_formatter(&|x| tick(*x))
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        let ideal = chart
            .draw_series(DashedLineSeries::new(vec![(x0, 1.0), (x1, 1.0)], 6, 4, BLACK.stroke_width(1)))
            .map_err(|e| err(e.to_string()))?;
        if text {
            ideal.label("ideal").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(1)));
        }
        for (k, s) in strong.iter().enumerate() {
            let (r, g, b) = SERIES_COLORS[k % SERIES_COLORS.len()];
            let c = RGBColor(r, g, b);
            let series = chart
                .draw_series(LineSeries::new(eff(s, false), c.stroke_width(2)).point_size(4))
                .map_err(|e| err(e.to_string()))?;
            if text {
                series
                    .label(s.label.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
            }
        }
        for (k, s) in a.weak.iter().enumerate() {
            let (r, g, b) = SERIES_COLORS[(strong.len() + k) % SERIES_COLORS.len()];
            let c = RGBColor(r, g, b);
            let pts = eff(s, true);
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled()))).map_err(|e| err(e.to_string()))?;
            let series = chart
                .draw_series(DashedLineSeries::new(pts, 8, 4, c.stroke_width(2)))
                .map_err(|e| err(e.to_string()))?;
            if text {
                series
                    .label(s.label.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
            }
        }
        if text {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerLeft)
                .border_style(BLACK)
                .background_style(WHITE.mix(0.85))
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    save_png(tmp, &buf, pw, ph)
}

fn plot_hybrid(tmp: &Path, h: &Hybrid) -> Result<()> {
    use plotters::prelude::*;
    use plotters::style::text_anchor::{HPos, Pos, VPos};
    let err = |e: String| io_err(tmp, format!("hybrid plot: {e}"));
    let text = font();
    let (nr, nt) = (h.ranks.len(), h.threads.len());
    let (pw, ph) = ((220 + 110 * nt).clamp(640, 2400) as u32, (180 + 70 * nr).clamp(480, 2000) as u32);
    let mut buf = vec![255u8; (pw * ph * 3) as usize];
    let vals: Vec<f64> = h.cells.iter().flatten().flatten().cloned().collect();
    let (lo, hi) = (vals.iter().cloned().fold(f64::MAX, f64::min), vals.iter().cloned().fold(0.0, f64::max));
    let best = lo;
    let shade = |t: f64| {
        let u = if hi > lo { (t.ln() - lo.ln()) / (hi.ln() - lo.ln()) } else { 0.0 };
        // Fast is bright (yellow), slow dark (purple).
        let c = colorous::VIRIDIS.eval_continuous(1.0 - u);
        RGBColor(c.r, c.g, c.b)
    };
    {
        let root = BitMapBackend::with_buffer(&mut buf, (pw, ph)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let mut cb = ChartBuilder::on(&root);
        cb.margin(14);
        if text {
            let note = if h.over.iter().flatten().any(|&o| o) { ", * oversubscribed" } else { "" };
            cb.caption(format!("Total time, s: {} (ranks x threads{note})", h.label), ("sans-serif", 20))
                .x_label_area_size(44)
                .y_label_area_size(64);
        }
        let mut chart = cb
            .build_cartesian_2d((0..last(nt)).into_segmented(), (0..last(nr)).into_segmented())
            .map_err(|e| err(e.to_string()))?;
        if text {
            chart
                .configure_mesh()
                .disable_mesh()
                .x_labels(nt + 1)
                .y_labels(nr + 1)
                .x_label_formatter(&|v| match v {
                    SegmentValue::CenterOf(i) => h.threads.get(*i as usize).map(|t| t.to_string()).unwrap_or_default(),
                    _ => String::new(),
                })
                .y_label_formatter(&|v| match v {
                    SegmentValue::CenterOf(i) => h.ranks.get(*i as usize).map(|t| t.to_string()).unwrap_or_default(),
                    _ => String::new(),
                })
                .x_desc("threads per rank")
                .y_desc("MPI ranks")
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        let mut cells = Vec::new();
        for (i, row) in h.cells.iter().enumerate() {
            for (j, c) in row.iter().enumerate() {
                cells.push((i as i32, j as i32, *c));
            }
        }
        chart
            .draw_series(cells.iter().map(|&(i, j, c)| {
                let color = c.map(shade).unwrap_or(RGBColor(235, 235, 235));
                let mut r = Rectangle::new(
                    [
                        (SegmentValue::Exact(j), SegmentValue::Exact(i)),
                        (SegmentValue::Exact(j + 1), SegmentValue::Exact(i + 1)),
                    ],
                    color.filled(),
                );
                r.set_margin(1, 1, 1, 1);
                r
            }))
            .map_err(|e| err(e.to_string()))?;
        // The fastest cell, outlined.
        chart
            .draw_series(cells.iter().filter(|c| c.2 == Some(best)).map(|&(i, j, _)| {
                let mut r = Rectangle::new(
                    [
                        (SegmentValue::Exact(j), SegmentValue::Exact(i)),
                        (SegmentValue::Exact(j + 1), SegmentValue::Exact(i + 1)),
                    ],
                    RED.stroke_width(3),
                );
                r.set_margin(3, 3, 3, 3);
                r
            }))
            .map_err(|e| err(e.to_string()))?;
        if text {
            chart
                .draw_series(cells.iter().map(|&(i, j, c)| {
                    let (label, dark) = match c {
                        Some(t) => {
                            let col = shade(t);
                            let lum = 0.299 * col.0 as f64 + 0.587 * col.1 as f64 + 0.114 * col.2 as f64;
                            let mark = if h.over[i as usize][j as usize] { " *" } else { "" };
                            (format!("{}{mark}", secs(t)), lum > 140.0)
                        }
                        None => ("-".to_string(), true),
                    };
                    let color = if dark { BLACK } else { WHITE };
                    Text::new(
                        label,
                        (SegmentValue::CenterOf(j), SegmentValue::CenterOf(i)),
                        ("sans-serif", 16).into_font().color(&color).pos(Pos::new(HPos::Center, VPos::Center)),
                    )
                }))
                .map_err(|e| err(e.to_string()))?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    save_png(tmp, &buf, pw, ph)
}

// ---------------------------------------------------------------------------
// Predict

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
pub fn predict_text(a: &ScalingPredictArgs) -> Result<String> {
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
    match m.memory {
        Some((m0, k)) => {
            let _ = writeln!(s, "  M0    = {:.10e} bytes fixed per rank, k = {:.10e} x data per rank", m0, k);
        }
        None => {}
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

/// `brickcast scaling ...`.
pub fn run(args: &ScalingArgs) -> Result<()> {
    match &args.action {
        ScalingAction::Report(a) => run_report(a),
        ScalingAction::Predict(a) => {
            print!("{}", predict_text(a)?);
            Ok(())
        }
    }
}

fn run_report(a: &ScalingReportArgs) -> Result<()> {
    let (an, written) = report(&a.results, &a.output)?;
    {
        for n in &an.notes {
            eprintln!("note: {n}");
        }
        eprintln!("{} run(s)", an.runs.len());
        for p in written {
            eprintln!("wrote {}", p.display());
        }
    }
    Ok(())
}
