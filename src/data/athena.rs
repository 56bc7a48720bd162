//! Athena++ `.athdf` outputs: leaf MeshBlocks only (no overlap), each of
//! `MeshBlockSize` cells, placed exactly by `Levels` and `LogicalLocations`
//! (`lo = location * block size` on the block's level lattice). Field data
//! lives in the datasets named by `DatasetNames` (`prim`, `hydro`, ...), of
//! shape `[variable, block, k, j, i]`, variables listed in `VariableNames`
//! and counted per dataset in `NumVariables`. Only uniform Cartesian meshes.

use super::h5util;
use crate::amr::{ByteCounter, Cells, Dataset, Delivered, FieldSource, GridMeta, Hierarchy, IBox, Request};
use crate::error::{Error, Result};
use glam::DVec3;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Is this file an Athena++ output?
pub fn is_athena(file: &hdf5::File) -> bool {
    file.attr("VariableNames").is_ok() && file.attr("MeshBlockSize").is_ok() && file.dataset("LogicalLocations").is_ok()
}

fn string_list(loc: &hdf5::Location, name: &str) -> Option<Vec<String>> {
    let a = loc.attr(name).ok()?;
    if let Ok(v) = a.read_raw::<hdf5::types::FixedAscii<256>>() {
        return Some(v.iter().map(|s| s.as_str().trim_end_matches('\0').trim().to_string()).collect());
    }
    if let Ok(v) = a.read_raw::<hdf5::types::VarLenUnicode>() {
        return Some(v.iter().map(|s| s.as_str().to_string()).collect());
    }
    None
}

struct AthenaSource {
    path: PathBuf,
    file: Mutex<hdf5::File>,
    /// field -> (dataset name, index of the variable in it)
    vars: Vec<(String, String, usize)>,
    /// block index of each grid
    blocks: Vec<usize>,
    bytes: ByteCounter,
    delivered: Delivered,
}

impl FieldSource for AthenaSource {
    fn read_box_cells(&self, grid: &GridMeta, field: &str, cells: &IBox) -> Result<Cells> {
        if let Some(v) = self.delivered.take(grid.id, field, cells) {
            return Ok(v);
        }
        let err = |m: String| Error::read(&self.path, &grid.name, field, m);
        let (_, dname, vi) = self.vars.iter().find(|v| v.0 == field).ok_or_else(|| err("no such variable".into()))?;
        let f = self.file.lock().unwrap();
        let ds = f.dataset(dname).map_err(|e| err(format!("no dataset {dname}: {e}")))?;
        let local = cells.local_to(&grid.cells);
        let shape = ds.shape();
        let d = grid.dims();
        if shape.len() != 5
            || shape[2] != d[2]
            || shape[3] != d[1]
            || shape[4] != d[0]
            || self.blocks[grid.key] >= shape[1]
            || *vi >= shape[0]
        {
            return Err(err(format!(
                "dataset {dname} has shape {shape:?}, expected [vars, blocks, {}, {}, {}]",
                d[2], d[1], d[0]
            )));
        }
        let v = h5util::read_box_lead_zyx_cells(&ds, &[*vi, self.blocks[grid.key]], &local)
            .map_err(|e| err(format!("read failed: {e}")))?;
        Ok(self.bytes.counted(v, ds.dtype().map(|t| t.size()).unwrap_or(4)))
    }
    fn bytes_read(&self) -> u64 {
        self.bytes.get()
    }
    fn files(&self) -> Vec<PathBuf> {
        vec![self.path.clone()]
    }
    fn request(&self, grid: &GridMeta, field: &str, cells: &IBox) -> Option<Request> {
        let (_, dname, vi) = self.vars.iter().find(|v| v.0 == field)?;
        let lead = [*vi as u64, self.blocks[grid.key] as u64];
        Some(crate::amr::zyx_request(&self.path, dname.clone(), &lead, grid, cells))
    }
    fn deliver(&self, _grid: &GridMeta, field: &str, r: &Request, v: Cells) {
        self.delivered.deliver(field, r, v, &self.bytes);
    }
}

pub fn open(path: &Path) -> Result<Dataset> {
    let file = h5util::open(path)?;
    let ferr = |m: String| Error::Format { path: path.to_path_buf(), message: m };
    if let Some(c) = h5util::string_attr(&file, "Coordinates") {
        if c != "cartesian" {
            return Err(ferr(format!("{c} coordinates are not supported (only cartesian)")));
        }
    }
    let mbs = h5util::i64_attr(&file, "MeshBlockSize")
        .filter(|v| v.len() == 3)
        .ok_or_else(|| ferr("bad MeshBlockSize".into()))?;
    let root = h5util::i64_attr(&file, "RootGridSize")
        .filter(|v| v.len() == 3)
        .ok_or_else(|| ferr("bad RootGridSize".into()))?;
    if mbs[2] == 1 || root[2] == 1 {
        return Err(ferr("2D Athena++ data is not supported (brickcast renders 3D volumes)".into()));
    }
    let mut dl = DVec3::ZERO;
    let mut dr = DVec3::ONE;
    for (a, n) in ["RootGridX1", "RootGridX2", "RootGridX3"].iter().enumerate() {
        let v = h5util::f64_attr(&file, n).filter(|v| v.len() == 3).ok_or_else(|| ferr(format!("bad {n}")))?;
        if (v[2] - 1.0).abs() > 1e-12 {
            return Err(ferr(format!("{n}: non-uniform mesh (ratio {}) is not supported", v[2])));
        }
        dl[a] = v[0];
        dr[a] = v[1];
    }
    let names = string_list(&file, "VariableNames").ok_or_else(|| ferr("bad VariableNames".into()))?;
    let dsets = string_list(&file, "DatasetNames").ok_or_else(|| ferr("bad DatasetNames".into()))?;
    let nvars = h5util::i64_attr(&file, "NumVariables").ok_or_else(|| ferr("bad NumVariables".into()))?;
    if nvars.len() != dsets.len() || nvars.iter().sum::<i64>() as usize != names.len() {
        return Err(ferr("NumVariables, DatasetNames and VariableNames disagree".into()));
    }
    let mut vars = Vec::new();
    let mut k = 0;
    for (d, &n) in dsets.iter().zip(&nvars) {
        for i in 0..n as usize {
            vars.push((names[k].clone(), d.clone(), i));
            k += 1;
        }
    }
    let levels: Vec<i64> =
        file.dataset("Levels").and_then(|d| d.read_raw::<i64>()).map_err(|e| ferr(format!("Levels: {e}")))?;
    let locs: Vec<i64> = file
        .dataset("LogicalLocations")
        .and_then(|d| d.read_raw::<i64>())
        .map_err(|e| ferr(format!("LogicalLocations: {e}")))?;
    if locs.len() != 3 * levels.len() {
        return Err(ferr("LogicalLocations does not match Levels".into()));
    }
    // Cross-checks of the header against the blocks.
    if let Some(n) = h5util::i64_attr(&file, "NumMeshBlocks").and_then(|v| v.first().copied()) {
        if n != levels.len() as i64 {
            return Err(ferr(format!("NumMeshBlocks says {n}, but Levels lists {} blocks", levels.len())));
        }
    }
    if root.iter().zip(&mbs).any(|(r, m)| *m < 1 || *r < 1 || r % m != 0) {
        return Err(ferr(format!("RootGridSize {root:?} is not a multiple of MeshBlockSize {mbs:?}")));
    }
    if let (Some(maxl), Some(&top)) =
        (h5util::i64_attr(&file, "MaxLevel").and_then(|v| v.first().copied()), levels.iter().max())
    {
        if maxl < 0 || top > maxl {
            return Err(ferr(format!("MaxLevel {maxl} but a block is at level {top}")));
        }
    }
    // Leaf blocks tile the root grid exactly: their cells, coarsened to
    // level 0, add up to the root grid's.
    let block_cells = (mbs[0] * mbs[1] * mbs[2]) as f64;
    let tiled: f64 = levels.iter().map(|&l| block_cells / 8f64.powi(l.clamp(0, 60) as i32)).sum();
    let want = (root[0] * root[1] * root[2]) as f64;
    if (tiled - want).abs() > 1e-9 * want {
        return Err(ferr(format!(
            "the {} MeshBlocks cover {tiled} root cells, but RootGridSize {root:?} has {want}",
            levels.len()
        )));
    }
    let mut grids = Vec::with_capacity(levels.len());
    for (b, &l) in levels.iter().enumerate() {
        if l < 0 {
            return Err(ferr(format!("block {b}: negative level")));
        }
        let lo = [0, 1, 2].map(|a| locs[3 * b + a] * mbs[a]);
        let hi = [0, 1, 2].map(|a| lo[a] + mbs[a]);
        grids.push((format!("MeshBlock{b}"), l as u32, IBox::new(lo, hi)));
    }
    let mut fields: Vec<String> = vars.iter().map(|v| v.0.clone()).collect();
    fields.sort_by_key(|f| (f != "rho", f.clone()));
    let mut h =
        Hierarchy::from_cells(path.display().to_string(), dl, dr, [root[0], root[1], root[2]], vec![2], grids, fields)?;
    h.notes.push(("format".into(), "Athena++ athdf (leaf MeshBlocks)".into()));
    for a in ["Time", "NumCycles", "MaxLevel"] {
        if let Some(v) = h5util::f64_attr(&file, a) {
            h.notes.push((a.into(), format!("{}", v[0])));
        }
    }
    h.notes.push(("units".into(), "code units (Athena++ files record none)".into()));
    let n = levels.len();
    let source = AthenaSource {
        path: path.to_path_buf(),
        file: Mutex::new(file),
        vars,
        blocks: (0..n).collect(),
        bytes: ByteCounter::default(),
        delivered: Default::default(),
    };
    Ok(Dataset { hierarchy: h, source: Box::new(source) })
}
