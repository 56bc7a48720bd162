//! FLASH / Flash-X plotfiles and checkpoints (PARAMESH, file format 8-9):
//! every block of the oct-tree is stored (parents hold the restriction of
//! their children; the kd-tree lets the finest win). Per block: `refine
//! level` (1-based), `bounding box` [block][axis][min,max], and one dataset
//! per field `[block][k][j][i]` named in `unknown names`. Block cells are
//! placed on their level's lattice from the bounding boxes; the root grid is
//! the level-1 blocks' extent.

use super::h5util;
use crate::amr::{ByteCounter, Cells, Dataset, Delivered, FieldSource, GridMeta, Hierarchy, IBox, Request};
use crate::error::{Error, Result};
use glam::DVec3;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

pub fn is_flash(file: &hdf5::File) -> bool {
    file.dataset("bounding box").is_ok()
        && file.dataset("refine level").is_ok()
        && file.dataset("unknown names").is_ok()
}

struct FlashSource {
    path: PathBuf,
    file: Mutex<hdf5::File>,
    bytes: ByteCounter,
    delivered: Delivered,
}

impl FieldSource for FlashSource {
    fn read_box_cells(&self, grid: &GridMeta, field: &str, cells: &IBox) -> Result<Cells> {
        if let Some(v) = self.delivered.take(grid.id, field, cells) {
            return Ok(v);
        }
        let err = |m: String| Error::read(&self.path, &grid.name, field, m);
        let f = self.file.lock().unwrap();
        let ds = f.dataset(field).map_err(|_| err(format!("no dataset '{field}'")))?;
        let local = cells.local_to(&grid.cells);
        let d = grid.dims();
        let shape = ds.shape();
        if shape.len() != 4 || shape[1] != d[2] || shape[2] != d[1] || shape[3] != d[0] {
            return Err(err(format!(
                "dataset '{field}' has shape {shape:?}, expected [blocks, {}, {}, {}]",
                d[2], d[1], d[0]
            )));
        }
        let v =
            h5util::read_box_lead_zyx_cells(&ds, &[grid.key], &local).map_err(|e| err(format!("read failed: {e}")))?;
        Ok(self.bytes.counted(v, ds.dtype().map(|t| t.size()).unwrap_or(4)))
    }
    fn bytes_read(&self) -> u64 {
        self.bytes.get()
    }
    fn files(&self) -> Vec<PathBuf> {
        vec![self.path.clone()]
    }
    fn request(&self, grid: &GridMeta, field: &str, cells: &IBox) -> Option<Request> {
        Some(crate::amr::zyx_request(&self.path, field.to_string(), &[grid.key as u64], grid, cells))
    }
    fn deliver(&self, _grid: &GridMeta, field: &str, r: &Request, v: Cells) {
        self.delivered.deliver(field, r, v, &self.bytes);
    }
}

/// At most this many blocks, fields, cells a block side and levels (far
/// beyond any PARAMESH run): a damaged size is refused before anything
/// sized by it is allocated.
const MAX_BLOCKS: usize = 1 << 24;
const MAX_FIELDS: usize = 4096;
const MAX_BLOCK_SIDE: usize = 4096;
/// `refine level` is 1-based; level 60 is 2^59 times finer than the root.
const MAX_REFINE_LEVEL: i64 = 60;

pub fn open(path: &Path) -> Result<Dataset> {
    let file = h5util::open(path)?;
    let ferr = |m: String| Error::Format { path: path.to_path_buf(), message: m };
    // Sizes first, from the dataspaces (nothing is read yet): the datasets
    // the hierarchy comes from must agree with the first field's blocks.
    let shape_of = |name: &str| -> Result<Vec<usize>> {
        file.dataset(name).map(|d| d.shape()).map_err(|e| ferr(format!("dataset '{name}': {e}")))
    };
    let nshape = shape_of("unknown names")?;
    let nnames = nshape.iter().try_fold(1usize, |a, &n| a.checked_mul(n)).unwrap_or(usize::MAX);
    if nshape.is_empty() || nshape.len() > 2 || nnames == 0 || nnames > MAX_FIELDS {
        return Err(ferr(format!(
            "dataset 'unknown names' has shape {nshape:?}: expected [fields, 1] with 1 to {MAX_FIELDS} fields (damaged file?)"
        )));
    }
    let names: Vec<String> = file
        .dataset("unknown names")
        .and_then(|d| d.read_raw::<hdf5::types::FixedAscii<64>>())
        .map_err(|e| ferr(format!("dataset 'unknown names': {e}")))?
        .iter()
        .map(|s| s.as_str().trim().to_string())
        .collect();
    let first = names.first().ok_or_else(|| ferr("no fields".into()))?;
    let shape = shape_of(first).map_err(|_| ferr(format!("field '{first}' (named in 'unknown names') is missing")))?;
    if shape.len() != 4 {
        return Err(ferr(format!("field '{first}' has shape {shape:?}, expected [blocks, nzb, nyb, nxb]")));
    }
    let (nb, nzb, nyb, nxb) = (shape[0], shape[1], shape[2], shape[3]);
    if !(1..=MAX_BLOCKS).contains(&nb) || [nzb, nyb, nxb].iter().any(|n| !(1..=MAX_BLOCK_SIDE).contains(n)) {
        return Err(ferr(format!(
            "field '{first}' has shape {shape:?}: expected 1 to {MAX_BLOCKS} blocks of 1 to {MAX_BLOCK_SIDE} cells a side (damaged file?)"
        )));
    }
    if nzb == 1 {
        return Err(ferr("2D FLASH data is not supported (brickcast renders 3D volumes)".into()));
    }
    for (name, want) in [("refine level", vec![nb]), ("bounding box", vec![nb, 3, 2])] {
        let s = shape_of(name)?;
        if s != want {
            let what = if name == "bounding box" && s.len() == 3 && s[0] == nb && s[1] == 2 {
                " (2D data is not supported)"
            } else {
                ""
            };
            return Err(ferr(format!(
                "dataset '{name}' has shape {s:?}, expected {want:?} for the {nb} blocks of field '{first}'{what}"
            )));
        }
    }
    let levels: Vec<i64> = file
        .dataset("refine level")
        .and_then(|d| d.read_raw::<i64>())
        .map_err(|e| ferr(format!("dataset 'refine level': {e}")))?;
    let bbox: Vec<f64> = file
        .dataset("bounding box")
        .and_then(|d| d.read_raw::<f64>())
        .map_err(|e| ferr(format!("dataset 'bounding box': {e}")))?;
    if levels.len() != nb || bbox.len() != nb * 6 {
        return Err(ferr(format!(
            "'refine level' holds {} values and 'bounding box' {} for {nb} blocks",
            levels.len(),
            bbox.len()
        )));
    }
    if let Some(b) = levels.iter().position(|l| !(1..=MAX_REFINE_LEVEL).contains(l)) {
        return Err(Error::Grid {
            path: path.to_path_buf(),
            grid: format!("block{}", b + 1),
            message: format!("refine level {} is outside 1..={MAX_REFINE_LEVEL} (damaged 'refine level'?)", levels[b]),
        });
    }
    let bb = |b: usize, a: usize, m: usize| bbox[b * 6 + a * 2 + m];
    if let Some(b) = (0..nb)
        .find(|&b| (0..3).any(|a| !(bb(b, a, 0).is_finite() && bb(b, a, 1) > bb(b, a, 0) && bb(b, a, 1).is_finite())))
    {
        return Err(Error::Grid {
            path: path.to_path_buf(),
            grid: format!("block{}", b + 1),
            message: format!("bounding box {:?} is empty, inverted or not finite", &bbox[b * 6..b * 6 + 6]),
        });
    }
    let mut dl = DVec3::splat(f64::INFINITY);
    let mut dr = DVec3::splat(f64::NEG_INFINITY);
    let mut root_block = DVec3::ZERO;
    for (b, &level) in levels.iter().enumerate() {
        if level == 1 {
            for a in 0..3 {
                dl[a] = dl[a].min(bb(b, a, 0));
                dr[a] = dr[a].max(bb(b, a, 1));
                root_block[a] = bb(b, a, 1) - bb(b, a, 0);
            }
        }
    }
    if !dl.is_finite() {
        return Err(ferr("no level-1 blocks".into()));
    }
    // Every block is as wide as a root block over 2^(level - 1): its level
    // and its bounding box must agree (the refinement lattice).
    for (b, &level) in levels.iter().enumerate() {
        let f = (1u64 << (level - 1)) as f64;
        for a in 0..3 {
            let (w, want) = (bb(b, a, 1) - bb(b, a, 0), root_block[a] / f);
            if (w - want).abs() > 1e-6 * want {
                return Err(Error::Grid {
                    path: path.to_path_buf(),
                    grid: format!("block{}", b + 1),
                    message: format!(
                        "refine level {level} makes it {want} wide on axis {a} (a root block over 2^{}), its bounding box {w}",
                        level - 1
                    ),
                });
            }
        }
    }
    let nblk = [0, 1, 2].map(|a| ((dr[a] - dl[a]) / root_block[a]).round() as i64);
    if nblk.iter().any(|&n| !(1..=MAX_BLOCKS as i64).contains(&n)) {
        return Err(ferr(format!("the level-1 blocks span {nblk:?} root blocks (damaged bounding boxes?)")));
    }
    let root = [nblk[0] * nxb as i64, nblk[1] * nyb as i64, nblk[2] * nzb as i64];
    let dims = [nxb, nyb, nzb];
    let mut grids = Vec::with_capacity(nb);
    for (b, &level) in levels.iter().enumerate() {
        let le = DVec3::new(bb(b, 0, 0), bb(b, 1, 0), bb(b, 2, 0));
        let re = DVec3::new(bb(b, 0, 1), bb(b, 1, 1), bb(b, 2, 1));
        grids.push((format!("block{}", b + 1), (level - 1) as u32, le, re, dims));
    }
    let mut fields = names.clone();
    fields.sort_by_key(|f| (f != "dens", f.clone()));
    let mut h = Hierarchy::new(path.display().to_string(), dl, dr, root, vec![2], grids, fields)?;
    h.notes.push(("format".into(), "FLASH/Flash-X PARAMESH plotfile (all tree blocks)".into()));
    h.notes.push(("units".into(), "as written by the code (FLASH runs in CGS unless set otherwise)".into()));
    let source = FlashSource {
        path: path.to_path_buf(),
        file: Mutex::new(file),
        bytes: ByteCounter::default(),
        delivered: Default::default(),
    };
    Ok(Dataset { hierarchy: h, source: Box::new(source) })
}
