//! Enzo outputs (packed AMR): the text parameter file `DDNNNN/DDNNNN`, the
//! text hierarchy `DDNNNN.hierarchy` (grid edges, dimensions with ghost
//! zones, `GridStartIndex`/`GridEndIndex` of the active zones, the
//! `BaryonFileName` holding each grid) and the HDF5 `.cpuNNNN` files with one
//! group `/GridNNNNNNNN` per grid and one dataset `(nz, ny, nx)` of active
//! zones per field.
//!
//! Levels follow from each grid's cell width against the root grid's.
//! Overlapping levels: the kd-tree lets the finest grid win. Opening reads
//! the two text files and the dataset names of one grid; field data is read
//! per box of a grid (hyperslab).

use super::h5util;
use crate::amr::{ByteCounter, Cells, Dataset, FieldSource, GridMeta, Hierarchy, IBox};
use crate::error::{Error, Result};
use glam::DVec3;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Does `path` look like an Enzo parameter file?
pub fn is_enzo(path: &Path) -> bool {
    let h = PathBuf::from(format!("{}.hierarchy", path.display()));
    let h5 = PathBuf::from(format!("{}.hierarchy.hdf5", path.display()));
    if !h.exists() && !h5.exists() {
        return false;
    }
    std::fs::read_to_string(path).map(|t| t.contains("TopGridDimensions")).unwrap_or(false)
}

fn params(text: &str) -> HashMap<String, String> {
    let mut m = HashMap::new();
    for line in text.lines() {
        if let Some((k, v)) = line.split_once('=') {
            m.insert(k.trim().to_string(), v.trim().to_string());
        }
    }
    m
}

fn nums<T: std::str::FromStr>(s: &str) -> Option<Vec<T>> {
    s.split_whitespace().map(|x| x.parse::<T>().ok()).collect()
}

struct EnzoGrid {
    id: u64,
    file: PathBuf,
    le: DVec3,
    re: DVec3,
    active: [i64; 3],
}

struct EnzoSource {
    path: PathBuf,
    grids: Vec<(u64, PathBuf)>,
    files: Mutex<HashMap<PathBuf, hdf5::File>>,
    bytes: ByteCounter,
    delivered: crate::amr::Delivered,
}

impl FieldSource for EnzoSource {
    fn read_box_cells(&self, grid: &GridMeta, field: &str, cells: &IBox) -> Result<Cells> {
        if let Some(v) = self.delivered.take(grid.id, field, cells) {
            return Ok(v);
        }
        let (gid, file) = &self.grids[grid.key];
        let err = |m: String| Error::read(file, &grid.name, field, m);
        let mut files = self.files.lock().unwrap();
        if !files.contains_key(file) {
            if !file.exists() {
                return Err(err(format!("the hierarchy {} names this file, which is missing", self.path.display())));
            }
            let f = h5util::open(file).map_err(|e| err(format!("cannot open: {e}")))?;
            files.insert(file.clone(), f);
        }
        let f = &files[file];
        let dpath = format!("/Grid{gid:08}/{field}");
        let ds = f.dataset(&dpath).map_err(|_| err(format!("no dataset {dpath}")))?;
        let d = grid.dims();
        let shape = ds.shape();
        if shape != [d[2], d[1], d[0]] {
            return Err(err(format!(
                "dataset {dpath} has shape {shape:?}, the hierarchy says ({}, {}, {})",
                d[2], d[1], d[0]
            )));
        }
        let local = cells.local_to(&grid.cells);
        let v = h5util::read_box_zyx_cells(&ds, &local).map_err(|e| err(format!("read failed: {e}")))?;
        Ok(self.bytes.counted(v, ds.dtype().map(|t| t.size()).unwrap_or(4)))
    }
    fn bytes_read(&self) -> u64 {
        self.bytes.get()
    }
    fn request(&self, grid: &GridMeta, field: &str, cells: &IBox) -> Option<crate::amr::Request> {
        let (gid, file) = &self.grids[grid.key];
        Some(crate::amr::zyx_request(file, format!("/Grid{gid:08}/{field}"), &[], grid, cells))
    }
    fn deliver(&self, _grid: &GridMeta, field: &str, r: &crate::amr::Request, v: Cells) {
        self.delivered.deliver(field, r, v, &self.bytes);
    }
    fn files(&self) -> Vec<PathBuf> {
        let mut v = vec![
            self.path.clone(),
            PathBuf::from(format!("{}.hierarchy", self.path.display())),
            PathBuf::from(format!("{}.hierarchy.hdf5", self.path.display())),
            PathBuf::from(format!("{}.boundary", self.path.display())),
            PathBuf::from(format!("{}.boundary.hdf", self.path.display())),
        ];
        for (_, f) in &self.grids {
            if !v.contains(f) {
                v.push(f.clone());
            }
        }
        v
    }
}

/// Open an Enzo output from its parameter file.
pub fn open(path: &Path) -> Result<Dataset> {
    let ferr = |m: String| Error::Format { path: path.to_path_buf(), message: m };
    let bytes = std::fs::read(path).map_err(|e| ferr(format!("cannot read: {e}")))?;
    let text = String::from_utf8(bytes)
        .map_err(|_| ferr("not an Enzo parameter file (it is not text; an Enzo output is opened by its parameter file, e.g. DD0018/DD0018)".into()))?;
    let p = params(&text);
    let get = |k: &str| p.get(k).ok_or_else(|| ferr(format!("parameter {k} missing")));
    let rank: i64 = get("TopGridRank")?.parse().map_err(|_| ferr("bad TopGridRank".into()))?;
    if rank != 3 {
        return Err(ferr(format!("{rank}D Enzo data is not supported (brickcast renders 3D volumes)")));
    }
    let root: Vec<i64> = nums(get("TopGridDimensions")?)
        .filter(|v: &Vec<i64>| v.len() == 3)
        .ok_or_else(|| ferr("bad TopGridDimensions".into()))?;
    let dl: Vec<f64> = nums(get("DomainLeftEdge")?)
        .filter(|v: &Vec<f64>| v.len() == 3)
        .ok_or_else(|| ferr("bad DomainLeftEdge".into()))?;
    let dr: Vec<f64> = nums(get("DomainRightEdge")?)
        .filter(|v: &Vec<f64>| v.len() == 3)
        .ok_or_else(|| ferr("bad DomainRightEdge".into()))?;
    let refine: i64 = p.get("RefineBy").and_then(|v| v.parse().ok()).unwrap_or(2);
    let (dl, dr) = (DVec3::new(dl[0], dl[1], dl[2]), DVec3::new(dr[0], dr[1], dr[2]));
    let hpath = PathBuf::from(format!("{}.hierarchy", path.display()));
    let h5path = PathBuf::from(format!("{}.hierarchy.hdf5", path.display()));
    // The text hierarchy, or else one rebuilt from `.hierarchy.hdf5`.
    let htext = if hpath.exists() {
        std::fs::read_to_string(&hpath).map_err(|e| Error::Format { path: hpath.clone(), message: e.to_string() })?
    } else {
        hierarchy_text_from_hdf5(&h5path)?
    };
    let herr = |g: &str, m: String| Error::Grid { path: hpath.clone(), grid: g.to_string(), message: m };
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut egrids: Vec<EnzoGrid> = Vec::new();
    let mut cur: Option<(u64, HashMap<String, String>)> = None;
    // Grids described, and grids the `Pointer:` lines link to: a file cut
    // short describes fewer grids than it links to.
    let mut described: std::collections::HashSet<u64> = std::collections::HashSet::new();
    let mut linked: Vec<u64> = Vec::new();
    // Per grid: its NextGridThisLevel and NextGridNextLevel records (every
    // grid's record ends with both).
    let mut pointers: HashMap<u64, [bool; 2]> = HashMap::new();
    let finish = |cur: &mut Option<(u64, HashMap<String, String>)>, out: &mut Vec<EnzoGrid>| -> Result<()> {
        if let Some((id, kv)) = cur.take() {
            let name = format!("Grid{id:08}");
            let v3 = |k: &str| -> Result<Vec<f64>> {
                kv.get(k)
                    .and_then(|v| nums(v))
                    .filter(|v: &Vec<f64>| v.len() == 3 && v.iter().all(|x| x.is_finite()))
                    .ok_or_else(|| herr(&name, format!("{k} missing or not three finite numbers")))
            };
            let (s, e) = (v3("GridStartIndex")?, v3("GridEndIndex")?);
            let (le, re) = (v3("GridLeftEdge")?, v3("GridRightEdge")?);
            let active = [0, 1, 2].map(|a| (e[a] - s[a]) as i64 + 1);
            if active.iter().any(|&n| n < 1) {
                return Err(herr(&name, "GridEndIndex < GridStartIndex".into()));
            }
            // The active zones lie inside the grid's dimensions (with its
            // ghost zones): a damaged index must not declare a grid larger
            // than its stored data, nor one of implausible size.
            if s.iter().any(|&v| v < 0.0) {
                return Err(herr(&name, format!("GridStartIndex {s:?} is negative")));
            }
            if let Some(dim) = kv.get("GridDimension").and_then(|v| nums::<f64>(v)).filter(|v| v.len() == 3) {
                if (0..3).any(|a| e[a] >= dim[a]) {
                    return Err(herr(
                        &name,
                        format!(
                            "GridEndIndex {e:?} lies beyond its GridDimension {dim:?} ({active:?} active zones declared)"
                        ),
                    ));
                }
            }
            let cells = active.iter().fold(1u64, |n, &v| n.saturating_mul(v as u64));
            if cells > crate::amr::MAX_GRID_CELLS {
                return Err(herr(
                    &name,
                    format!(
                        "GridStartIndex {s:?} and GridEndIndex {e:?} make {active:?} = {cells} active zones, above the {} a grid can plausibly hold",
                        crate::amr::MAX_GRID_CELLS
                    ),
                ));
            }
            if kv.get("NumberOfBaryonFields").map(|v| v.trim() == "0").unwrap_or(true) {
                return Ok(()); // a grid without fields (particles only) holds nothing to render
            }
            let bf = kv.get("BaryonFileName").ok_or_else(|| herr(&name, "BaryonFileName missing".into()))?;
            // Relative to where the run started: use the basename beside the parameter file.
            let base = Path::new(bf).file_name().ok_or_else(|| herr(&name, format!("bad BaryonFileName {bf}")))?;
            out.push(EnzoGrid {
                id,
                file: dir.join(base),
                le: DVec3::new(le[0], le[1], le[2]),
                re: DVec3::new(re[0], re[1], re[2]),
                active,
            });
        }
        Ok(())
    };
    for line in htext.lines() {
        let line = line.trim();
        if let Some(rest) = line.strip_prefix("Grid = ") {
            finish(&mut cur, &mut egrids)?;
            let id = rest.trim().parse::<u64>().map_err(|_| herr(rest, "bad grid number".into()))?;
            described.insert(id);
            cur = Some((id, HashMap::new()));
        } else if let Some(rest) = line.strip_prefix("Pointer: Grid[") {
            let target = line.split_once('=').and_then(|(_, v)| v.trim().parse::<u64>().ok());
            let owner = rest.split(']').next().and_then(|g| g.parse::<u64>().ok());
            if let (Some(n), Some(g)) = (target, owner) {
                if n > 0 {
                    linked.push(n);
                }
                let slot = pointers.entry(g).or_default();
                if rest.contains("->NextGridThisLevel") {
                    slot[0] = true;
                } else if rest.contains("->NextGridNextLevel") {
                    slot[1] = true;
                }
            }
        } else if let (Some((_, kv)), Some((k, v))) = (cur.as_mut(), line.split_once('=')) {
            kv.insert(k.trim().to_string(), v.trim().to_string());
        }
    }
    finish(&mut cur, &mut egrids)?;
    if !pointers.is_empty() {
        if let Some(g) = described.iter().filter(|g| pointers.get(g) != Some(&[true, true])).min() {
            return Err(Error::Format {
                path: hpath.clone(),
                message: format!(
                    "the hierarchy ends early: it describes {} grids but the record of grid {g} is incomplete (truncated file?)",
                    described.len()
                ),
            });
        }
    }
    if let Some(missing) = linked.iter().filter(|n| !described.contains(n)).min() {
        return Err(Error::Format {
            path: hpath.clone(),
            message: format!(
                "the hierarchy ends early: it describes {} grids but links to grid {missing} (truncated file?)",
                described.len()
            ),
        });
    }
    if egrids.is_empty() {
        return Err(Error::Format { path: hpath.clone(), message: "no grids in the hierarchy".into() });
    }
    // Levels from cell widths: dx_root / dx = refine^level.
    let root_dx = (dr.x - dl.x) / root[0] as f64;
    let mut grids = Vec::with_capacity(egrids.len());
    for g in &egrids {
        let name = format!("Grid{:08}", g.id);
        let dx = (g.re.x - g.le.x) / g.active[0] as f64;
        let lf = (root_dx / dx).ln() / (refine as f64).ln();
        let level = lf.round();
        if (lf - level).abs() > 1e-3 || level < 0.0 {
            return Err(herr(
                &name,
                format!("cell width {dx} is not the root width {root_dx} over a power of {refine}"),
            ));
        }
        grids.push((name, level as u32, g.le, g.re, g.active.map(|n| n as usize)));
    }
    // The root grids tile the domain: a domain or root size that disagrees
    // with the grids would relabel every level.
    let root_cells: u64 =
        grids.iter().filter(|g| g.1 == 0).map(|g| g.4.iter().map(|&n| n as u64).product::<u64>()).sum();
    let want: u64 = root.iter().map(|&n| n.max(0) as u64).product();
    if root_cells != want {
        return Err(ferr(format!(
            "the level-0 grids hold {root_cells} cells but TopGridDimensions {root:?} over the domain {:?}..{:?} makes {want}",
            dl.to_array(),
            dr.to_array()
        )));
    }
    // Field names: the 3D datasets of the first grid with fields.
    let first = &egrids[0];
    if !first.file.exists() {
        return Err(herr(&format!("Grid{:08}", first.id), format!("data file {} is missing", first.file.display())));
    }
    let f0 = h5util::open(&first.file)?;
    let g0 = f0
        .group(&format!("Grid{:08}", first.id))
        .map_err(|_| herr(&format!("Grid{:08}", first.id), format!("no group in {}", first.file.display())))?;
    let mut fields: Vec<String> = g0
        .member_names()
        .unwrap_or_default()
        .into_iter()
        .filter(|n| g0.dataset(n).map(|d| d.ndim() == 3).unwrap_or(false))
        .collect();
    fields.sort_by_key(|f| (f != "Density", f.clone()));
    drop(g0);
    drop(f0);
    let mut h =
        Hierarchy::new(path.display().to_string(), dl, dr, [root[0], root[1], root[2]], vec![refine], grids, fields)?;
    h.notes.push(("format".into(), "Enzo packed AMR (text hierarchy + HDF5 .cpu files)".into()));
    let periodic = p.get("LeftFaceBoundaryCondition").map(|v| v.split_whitespace().all(|x| x == "3")).unwrap_or(false);
    h.notes.push(("periodic".into(), periodic.to_string()));
    let mut keys: Vec<&String> = p
        .keys()
        .filter(|k| {
            !k.contains('[')
                && (k.ends_with("Units")
                    || k.starts_with("Cosmology")
                    || *k == "InitialTime"
                    || *k == "ComovingCoordinates")
        })
        .collect();
    keys.sort();
    for k in keys {
        h.notes.push((k.clone(), p[k].clone()));
    }
    let source = EnzoSource {
        path: path.to_path_buf(),
        grids: egrids.iter().map(|g| (g.id, g.file.clone())).collect(),
        files: Mutex::new(HashMap::new()),
        bytes: ByteCounter::default(),
        delivered: Default::default(),
    };
    Ok(Dataset { hierarchy: h, source: Box::new(source) })
}

/// The grids of `DDNNNN.hierarchy.hdf5` (`/Level<L>/Grid<N>` groups with
/// `GridLeftEdge`, `GridRightEdge`, `GridStartIndex`, `GridEndIndex`
/// datasets and a `BaryonFileName` attribute) as text-hierarchy blocks.
fn hierarchy_text_from_hdf5(path: &Path) -> Result<String> {
    let f = h5util::open(path)?;
    let ferr = |m: String| Error::Format { path: path.to_path_buf(), message: m };
    let mut out = String::new();
    let mut levels: Vec<String> =
        f.member_names().map_err(|e| ferr(e.to_string()))?.into_iter().filter(|n| n.starts_with("Level")).collect();
    levels.sort_by_key(|l| l[5..].parse::<u32>().unwrap_or(u32::MAX));
    for l in levels {
        let Ok(lg) = f.group(&l) else { continue };
        for g in lg.member_names().unwrap_or_default() {
            let Some(id) = g.strip_prefix("Grid").and_then(|n| n.parse::<u64>().ok()) else { continue };
            let Ok(gg) = lg.group(&g) else { continue };
            let v = |k: &str| -> Result<String> {
                let d: Vec<f64> =
                    gg.dataset(k).and_then(|d| d.read_raw::<f64>()).map_err(|e| ferr(format!("{l}/{g}/{k}: {e}")))?;
                Ok(d.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(" "))
            };
            let bf = h5util::string_attr(&gg, "BaryonFileName")
                .ok_or_else(|| ferr(format!("{l}/{g}: BaryonFileName missing")))?;
            out.push_str(&format!(
                "Grid = {id}\nGridStartIndex = {}\nGridEndIndex = {}\nGridLeftEdge = {}\nGridRightEdge = {}\nNumberOfBaryonFields = 1\nBaryonFileName = {bf}\n\n",
                v("GridStartIndex")?,
                v("GridEndIndex")?,
                v("GridLeftEdge")?,
                v("GridRightEdge")?
            ));
        }
    }
    Ok(out)
}
