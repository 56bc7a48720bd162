//! Chombo plotfiles: `/level_N` groups with `boxes` (cell index boxes of
//! level N, ghosts not included), `data:datatype=0` (all boxes
//! concatenated; per box component-major, each component over the box grown
//! by `outputGhost`, i fastest) and `data:offsets=0`. Root attributes give
//! the component names; `prob_domain` and `dx` of level 0 the domain. The
//! ghost layer is stripped on reading. One box component is read (one
//! contiguous hyperslab) the first time any part of it is needed.

use super::h5util;
use crate::amr::{ByteCounter, Cells, Dataset, FieldSource, GridMeta, Hierarchy, IBox, Request};
use crate::error::{Error, Result};
use glam::DVec3;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

#[derive(hdf5::H5Type, Clone, Copy, Debug)]
#[repr(C)]
struct Box3 {
    lo_i: i32,
    lo_j: i32,
    lo_k: i32,
    hi_i: i32,
    hi_j: i32,
    hi_k: i32,
}

/// Chombo's IntVect as HDF5 writes it.
#[derive(hdf5::H5Type, Clone, Copy, Debug)]
#[repr(C)]
struct IntVect3 {
    intvecti: i32,
    intvectj: i32,
    intvectk: i32,
}

/// At most this many boxes a level and components (a damaged count is
/// refused before anything sized by it is allocated).
const MAX_BOXES: usize = 1 << 24;
const MAX_COMPONENTS: i64 = 1 << 16;

/// Check that a compound datatype is what `T` reads: exactly the members
/// `names`, each an integer of at most 8 bytes, inside the compound's size
/// and not overlapping. HDF5 converts a compound member by member at the
/// offsets and sizes the file states, without checking them against the
/// compound's size: a damaged type made `H5Aread` read (and write) out of
/// bounds. Returns what is wrong.
fn check_int_compound(dt: hdf5::Result<hdf5::Datatype>, names: &[&str]) -> std::result::Result<(), String> {
    use hdf5::types::TypeDescriptor;
    let want = names.join(", ");
    let dt = dt.map_err(|e| format!("unreadable datatype ({e})"))?;
    // The raw layout first: the descriptor would itself be built from it.
    let size = dt.size();
    let d = dt.to_descriptor().map_err(|e| format!("datatype is not a compound of integers {want} ({e})"))?;
    let TypeDescriptor::Compound(c) = d else {
        return Err(format!("datatype is {d}, expected a compound of integers {want}"));
    };
    let got: Vec<&str> = c.fields.iter().map(|f| f.name.as_str()).collect();
    if c.fields.len() != names.len() || names.iter().any(|n| !got.contains(n)) {
        return Err(format!("compound members are [{}], expected [{want}]", got.join(", ")));
    }
    if c.size != size || size > 1024 {
        return Err(format!("compound size {size} bytes is implausible for {} members", names.len()));
    }
    let mut spans = Vec::new();
    for f in &c.fields {
        let fsize = match &f.ty {
            TypeDescriptor::Integer(s) => *s as usize,
            TypeDescriptor::Unsigned(s) => *s as usize,
            t => return Err(format!("member '{}' is {t}, expected an integer", f.name)),
        };
        if f.offset.checked_add(fsize).is_none_or(|end| end > size) {
            return Err(format!(
                "member '{}' at byte {} ({fsize} bytes) lies outside the compound's {size} bytes",
                f.name, f.offset
            ));
        }
        spans.push((f.offset, f.offset + fsize, f.name.as_str()));
    }
    spans.sort();
    for w in spans.windows(2) {
        if w[1].0 < w[0].1 {
            return Err(format!("members '{}' and '{}' overlap", w[0].2, w[1].2));
        }
    }
    Ok(())
}

const BOX_MEMBERS: [&str; 6] = ["lo_i", "lo_j", "lo_k", "hi_i", "hi_j", "hi_k"];
const INTVECT_MEMBERS: [&str; 3] = ["intvecti", "intvectj", "intvectk"];

pub fn is_chombo(file: &hdf5::File) -> bool {
    file.group("level_0").is_ok() && file.attr("num_components").is_ok()
}

struct BoxInfo {
    level: usize,
    offset: u64,
    ghost: [i64; 3],
    cells: IBox,
}

/// Interior (ghost-free) values of a component, by (grid id, component index).
type InteriorCache = HashMap<(usize, usize), Arc<Vec<f64>>>;

struct ChomboSource {
    path: PathBuf,
    file: Mutex<hdf5::File>,
    comps: Vec<String>,
    boxes: Vec<BoxInfo>,
    cache: Mutex<InteriorCache>,
    bytes: ByteCounter,
}

impl ChomboSource {
    /// The component index of `field`, the box's ghosted extent, values per
    /// component and the first value's index in `data:datatype=0`.
    fn layout(&self, grid: &GridMeta, field: &str) -> Option<(usize, [i64; 3], u64, u64)> {
        let c = self.comps.iter().position(|n| n == field)?;
        let b = &self.boxes[grid.key];
        let n = [0, 1, 2].map(|a| b.cells.extent(a) + 2 * b.ghost[a]);
        let per = (n[0] * n[1] * n[2]) as u64;
        Some((c, n, per, b.offset + c as u64 * per))
    }

    /// Strip the ghost layer of one raw (ghosted) component, cache and return it.
    fn keep_interior(&self, grid: &GridMeta, c: usize, n: [i64; 3], raw: &[f64]) -> Arc<Vec<f64>> {
        let g = self.boxes[grid.key].ghost;
        let d = grid.dims();
        let mut out = Vec::with_capacity(d[0] * d[1] * d[2]);
        for k in 0..d[2] as i64 {
            for j in 0..d[1] as i64 {
                let row = ((k + g[2]) * n[1] + (j + g[1])) * n[0] + g[0];
                out.extend_from_slice(&raw[row as usize..row as usize + d[0]]);
            }
        }
        let out = Arc::new(out);
        self.cache.lock().unwrap().insert((grid.id, c), out.clone());
        out
    }

    /// Interior values of one component of one box, x fastest.
    fn component(&self, grid: &GridMeta, field: &str) -> Result<Arc<Vec<f64>>> {
        let err = |m: String| Error::read(&self.path, &grid.name, field, m);
        let (c, n, per, start) = self.layout(grid, field).ok_or_else(|| err("no such component".into()))?;
        if let Some(v) = self.cache.lock().unwrap().get(&(grid.id, c)) {
            return Ok(v.clone());
        }
        let b = &self.boxes[grid.key];
        let raw: Vec<f64> = {
            let f = self.file.lock().unwrap();
            let ds = f.dataset(&format!("level_{}/data:datatype=0", b.level)).map_err(|e| err(e.to_string()))?;
            if (ds.size() as u64) < start + per {
                return Err(err(format!(
                    "data:datatype=0 of level {} is too short ({} values, need {})",
                    b.level,
                    ds.size(),
                    start + per
                )));
            }
            use ndarray::s;
            let a: ndarray::Array1<f64> =
                ds.read_slice_1d(s![start as usize..(start + per) as usize]).map_err(|e| err(e.to_string()))?;
            self.bytes.add(per * 8);
            a.to_vec()
        };
        Ok(self.keep_interior(grid, c, n, &raw))
    }
}

impl FieldSource for ChomboSource {
    fn read_box_cells(&self, grid: &GridMeta, field: &str, cells: &IBox) -> Result<Cells> {
        let all = self.component(grid, field)?;
        let d = grid.dims();
        let mut out = Vec::with_capacity(cells.volume() as usize);
        for k in cells.lo[2]..cells.hi[2] {
            for j in cells.lo[1]..cells.hi[1] {
                let (lj, lk) = ((j - grid.cells.lo[1]) as usize, (k - grid.cells.lo[2]) as usize);
                let r0 = (lk * d[1] + lj) * d[0];
                let (a, b) = ((cells.lo[0] - grid.cells.lo[0]) as usize, (cells.hi[0] - grid.cells.lo[0]) as usize);
                out.extend_from_slice(&all[r0 + a..r0 + b]);
            }
        }
        Ok(Cells::F64(out))
    }
    fn bytes_read(&self) -> u64 {
        self.bytes.get()
    }
    fn files(&self) -> Vec<PathBuf> {
        vec![self.path.clone()]
    }
    /// The whole ghosted component (one contiguous range), as
    /// [`ChomboSource::component`] reads it.
    fn request(&self, grid: &GridMeta, field: &str, _cells: &IBox) -> Option<Request> {
        let (_, _, per, start) = self.layout(grid, field)?;
        Some(Request {
            file: self.path.clone(),
            dataset: format!("level_{}/data:datatype=0", self.boxes[grid.key].level),
            start: vec![start],
            count: vec![per],
            grid: grid.id,
            box_: grid.cells,
            grid_name: grid.name.clone(),
        })
    }
    fn deliver(&self, grid: &GridMeta, field: &str, _r: &Request, v: Cells) {
        if let Some((c, n, _, _)) = self.layout(grid, field) {
            self.bytes.add(v.bytes());
            self.keep_interior(grid, c, n, &v.into_f64());
        }
    }
}

pub fn open(path: &Path) -> Result<Dataset> {
    let file = h5util::open(path)?;
    let ferr = |m: String| Error::Format { path: path.to_path_buf(), message: m };
    if let Ok(g) = file.group("Chombo_global") {
        if let Some(d) = h5util::i64_attr(&g, "SpaceDim").and_then(|v| v.first().copied()) {
            if d != 3 {
                return Err(ferr(format!("{d}D Chombo data is not supported (brickcast renders 3D volumes)")));
            }
        }
    }
    let ncomp = h5util::i64_attr(&file, "num_components")
        .and_then(|v| v.first().copied())
        .ok_or_else(|| ferr("num_components missing".into()))?;
    if !(1..=MAX_COMPONENTS).contains(&ncomp) {
        return Err(ferr(format!("num_components {ncomp} is outside 1..={MAX_COMPONENTS}")));
    }
    let comps: Vec<String> = (0..ncomp)
        .map(|i| {
            h5util::string_attr(&file, &format!("component_{i}")).ok_or_else(|| ferr(format!("component_{i} missing")))
        })
        .collect::<Result<_>>()?;
    let nlev = h5util::i64_attr(&file, "num_levels").and_then(|v| v.first().copied()).unwrap_or(1);
    if !(1..=30).contains(&nlev) {
        return Err(ferr(format!("num_levels {nlev} is outside 1..=30")));
    }
    let l0 = file.group("level_0").map_err(|_| ferr("level_0 missing".into()))?;
    let dom_attr = l0.attr("prob_domain").map_err(|e| ferr(format!("level_0 attribute 'prob_domain': {e}")))?;
    check_int_compound(dom_attr.dtype(), &BOX_MEMBERS)
        .map_err(|m| ferr(format!("level_0 attribute 'prob_domain': {m} (damaged file?)")))?;
    if dom_attr.size() != 1 {
        return Err(ferr(format!("level_0 attribute 'prob_domain' holds {} boxes, expected 1", dom_attr.size())));
    }
    let dom: Box3 =
        dom_attr.read_scalar::<Box3>().map_err(|e| ferr(format!("level_0 attribute 'prob_domain': {e}")))?;
    drop(dom_attr);
    let dx0 = h5util::f64_attr(&l0, "dx")
        .and_then(|v| v.first().copied())
        .ok_or_else(|| ferr("level_0 dx missing".into()))?;
    let root = [0, 1, 2].map(|a| {
        let (lo, hi) = ([dom.lo_i, dom.lo_j, dom.lo_k][a] as i64, [dom.hi_i, dom.hi_j, dom.hi_k][a] as i64);
        hi - lo + 1
    });
    if root.iter().any(|&n| n < 1) || !(dx0.is_finite() && dx0 > 0.0) {
        return Err(ferr(format!("level_0 'prob_domain' {dom:?} with dx {dx0} is an empty domain")));
    }
    let dl = DVec3::new(dom.lo_i as f64, dom.lo_j as f64, dom.lo_k as f64) * dx0;
    let dr = dl + DVec3::new(root[0] as f64, root[1] as f64, root[2] as f64) * dx0;
    let mut ratios = Vec::new();
    let mut grids = Vec::new();
    let mut infos = Vec::new();
    for l in 0..nlev as usize {
        let g = file.group(&format!("level_{l}")).map_err(|_| ferr(format!("level_{l} missing")))?;
        let r = h5util::i64_attr(&g, "ref_ratio").and_then(|v| v.first().copied()).unwrap_or(2);
        ratios.push(r);
        let bds = g.dataset("boxes").map_err(|e| ferr(format!("level_{l}/boxes: {e}")))?;
        check_int_compound(bds.dtype(), &BOX_MEMBERS)
            .map_err(|m| ferr(format!("level_{l}/boxes: {m} (damaged file?)")))?;
        let nbox = bds.size();
        if nbox > MAX_BOXES || bds.ndim() != 1 {
            return Err(ferr(format!("level_{l}/boxes has shape {:?}: at most {MAX_BOXES} boxes", bds.shape())));
        }
        let boxes: Vec<Box3> = bds.read_raw::<Box3>().map_err(|e| ferr(format!("level_{l}/boxes: {e}")))?;
        let ods = g.dataset("data:offsets=0").map_err(|e| ferr(format!("level_{l}/data:offsets=0: {e}")))?;
        if ods.size() < nbox || ods.size() > nbox + 1 {
            return Err(ferr(format!("level_{l}: {} offsets (data:offsets=0) for {nbox} boxes", ods.size())));
        }
        let offsets: Vec<i64> = ods.read_raw::<i64>().map_err(|e| ferr(format!("level_{l}/data:offsets=0: {e}")))?;
        let ghost = match g.group("data_attributes").ok().and_then(|a| a.attr("outputGhost").ok()) {
            None => [0; 3],
            Some(a) => {
                let compound =
                    matches!(a.dtype().and_then(|t| t.to_descriptor()), Ok(hdf5::types::TypeDescriptor::Compound(_)));
                let v = if compound {
                    check_int_compound(a.dtype(), &INTVECT_MEMBERS).map_err(|m| {
                        ferr(format!("level_{l}/data_attributes attribute 'outputGhost': {m} (damaged file?)"))
                    })?;
                    a.read_scalar::<IntVect3>().ok().map(|v| [v.intvecti as i64, v.intvectj as i64, v.intvectk as i64])
                } else if a.size() == 3 {
                    a.read_raw::<i32>().ok().map(|v| [v[0] as i64, v[1] as i64, v[2] as i64])
                } else {
                    None
                };
                v.unwrap_or([0; 3])
            }
        };
        if ghost.iter().any(|g| !(0..=64).contains(g)) {
            return Err(ferr(format!("level_{l}: outputGhost {ghost:?} is outside 0..=64")));
        }
        for (i, b) in boxes.iter().enumerate() {
            let gerr =
                |m: String| Error::Grid { path: path.to_path_buf(), grid: format!("level_{l} box {i}"), message: m };
            let cells = IBox::new(
                [b.lo_i as i64, b.lo_j as i64, b.lo_k as i64],
                [b.hi_i as i64 + 1, b.hi_j as i64 + 1, b.hi_k as i64 + 1],
            );
            if cells.is_empty() {
                return Err(gerr(format!(
                    "its upper corner {:?} lies below its lower corner {:?} (damaged boxes?)",
                    [b.hi_i, b.hi_j, b.hi_k],
                    cells.lo
                )));
            }
            // Values the box needs: its ghosted cells times the components
            // (i64, checked: a damaged box must not wrap around).
            let expect = [0, 1, 2]
                .iter()
                .try_fold(ncomp, |acc, &a| acc.checked_mul(cells.extent(a) + 2 * ghost[a]))
                .ok_or_else(|| gerr(format!("box {:?}..{:?} is too large to be stored", cells.lo, cells.hi)))?;
            if offsets[i] < 0 {
                return Err(gerr(format!("its offset {} in data:offsets=0 is negative", offsets[i])));
            }
            if i + 1 < offsets.len() {
                if offsets[i + 1] < offsets[i] {
                    return Err(gerr(format!(
                        "data:offsets=0 runs backwards: offset {} of the next box is below this box's {}",
                        offsets[i + 1],
                        offsets[i]
                    )));
                }
                let held = offsets[i + 1] - offsets[i];
                if held != expect {
                    return Err(gerr(format!(
                        "holds {held} values (data:offsets=0), but its box {:?}..{:?} with {ncomp} components and ghost {ghost:?} needs {expect}",
                        cells.lo, cells.hi
                    )));
                }
            }
            grids.push((format!("level_{l}/box{i}"), l as u32, cells));
            infos.push(BoxInfo { level: l, offset: offsets[i] as u64, ghost, cells });
        }
    }
    let mut fields = comps.clone();
    fields.sort_by_key(|f| (f != "density", f.clone()));
    let mut h = Hierarchy::from_cells(path.display().to_string(), dl, dr, root, ratios, grids, fields)?;
    h.notes.push(("format".into(), "Chombo HDF5 plotfile (boxes with ghost layer stripped)".into()));
    if let Some(t) = h5util::f64_attr(&file, "time") {
        h.notes.push(("time".into(), format!("{}", t[0])));
    }
    drop(l0);
    let source = ChomboSource {
        path: path.to_path_buf(),
        file: Mutex::new(file),
        comps,
        boxes: infos,
        cache: Mutex::new(HashMap::new()),
        bytes: ByteCounter::default(),
    };
    Ok(Dataset { hierarchy: h, source: Box::new(source) })
}
