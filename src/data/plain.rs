//! Plain HDF5 inputs: the grid-patch layout `ytpeer-grids-v1` (uniform or AMR,
//! see docs/formats.md) and any single 3D dataset addressed as
//! `FILE.h5:/path/to/dataset`.
//!
//! Both store arrays as (nz, ny, nx) in C order (x fastest). Reads are
//! hyperslabs of one box of one grid; opening reads metadata only.

use super::h5util;
use crate::amr::{ByteCounter, Cells, Dataset, Delivered, FieldSource, GridMeta, Hierarchy, IBox, Request};
use crate::error::{Error, Result};
use glam::DVec3;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// (grid index, field) -> the path of its dataset inside the file.
type DatasetOf = Box<dyn Fn(usize, &str) -> String + Send + Sync>;

/// Field data of an HDF5 file: dataset paths per grid and field.
struct H5Source {
    path: PathBuf,
    file: Mutex<hdf5::File>,
    /// `locate(grid_index, field)` -> dataset path inside the file.
    dataset_of: DatasetOf,
    bytes: ByteCounter,
    delivered: Delivered,
}

impl FieldSource for H5Source {
    fn read_box_cells(&self, grid: &GridMeta, field: &str, cells: &IBox) -> Result<Cells> {
        if let Some(v) = self.delivered.take(grid.id, field, cells) {
            return Ok(v);
        }
        let local = cells.local_to(&grid.cells);
        let dpath = (self.dataset_of)(grid.key, field);
        let err = |m: String| Error::read(&self.path, &grid.name, field, m);
        let file = self.file.lock().unwrap();
        let ds = file.dataset(&dpath).map_err(|e| err(format!("no dataset {dpath}: {e}")))?;
        let shape = ds.shape();
        let d = grid.dims();
        if shape.len() != 3 || shape[0] != d[2] || shape[1] != d[1] || shape[2] != d[0] {
            return Err(err(format!(
                "dataset {dpath} has shape {shape:?}, expected (nz, ny, nx) = ({}, {}, {})",
                d[2], d[1], d[0]
            )));
        }
        let v = h5util::read_box_zyx_cells(&ds, &local).map_err(|e| err(format!("read of {dpath} failed: {e}")))?;
        Ok(self.bytes.counted(v, ds.dtype().map(|t| t.size()).unwrap_or(8)))
    }
    fn bytes_read(&self) -> u64 {
        self.bytes.get()
    }
    fn files(&self) -> Vec<PathBuf> {
        vec![self.path.clone()]
    }
    fn request(&self, grid: &GridMeta, field: &str, cells: &IBox) -> Option<Request> {
        Some(crate::amr::zyx_request(&self.path, (self.dataset_of)(grid.key, field), &[], grid, cells))
    }
    fn deliver(&self, _grid: &GridMeta, field: &str, r: &Request, v: Cells) {
        self.delivered.deliver(field, r, v, &self.bytes);
    }
}

fn vec3(v: Option<Vec<f64>>) -> Option<DVec3> {
    v.filter(|v| v.len() == 3).map(|v| DVec3::new(v[0], v[1], v[2]))
}

/// A contiguous dataset must store as many bytes as its shape declares (a
/// patched or truncated header is refused before anything is allocated).
fn check_storage(path: &Path, name: &str, ds: &hdf5::Dataset) -> Result<()> {
    let declared = (ds.size() as u128) * ds.dtype().map(|t| t.size()).unwrap_or(1) as u128;
    let chunked = ds.is_chunked();
    let stored = ds.storage_size() as u128;
    if !chunked && stored != 0 && stored != declared {
        return Err(Error::Format {
            path: path.to_path_buf(),
            message: format!(
                "dataset '{name}' declares {declared} bytes of data ({:?}) but stores {stored}",
                ds.shape()
            ),
        });
    }
    Ok(())
}

/// Is this file in the `ytpeer-grids-v1` layout?
pub fn is_grid_layout(file: &hdf5::File) -> bool {
    h5util::string_attr(file, "format").map(|s| s.starts_with("ytpeer-grids")).unwrap_or(false)
        || (file.group("grids").is_ok() && file.attr("num_grids").is_ok())
}

/// Open a `ytpeer-grids-v1` file (uniform or AMR grid patches).
pub fn open_grid_layout(path: &Path) -> Result<Dataset> {
    let file = h5util::open(path)?;
    let fmt_err = |m: String| Error::Format { path: path.to_path_buf(), message: m };
    if let Some(order) = h5util::string_attr(&file, "array_order") {
        if order != "zyx" {
            return Err(fmt_err(format!("array_order '{order}' is not supported (only 'zyx')")));
        }
    }
    if let Some(tag) = h5util::string_attr(&file, "format") {
        if tag.starts_with("ytpeer-grids") && tag != "ytpeer-grids-v1" {
            return Err(fmt_err(format!("format '{tag}' is not supported (only ytpeer-grids-v1)")));
        }
    }
    let field = h5util::string_attr(&file, "field_name").unwrap_or_else(|| "density".into());
    // Several fields per grid: `field_names = "a,b,..."` (the first is the
    // default field); else the one `field_name`.
    let fields: Vec<String> = match h5util::string_attr(&file, "field_names") {
        Some(list) => list.split(',').map(|f| f.trim().to_string()).filter(|f| !f.is_empty()).collect(),
        None => vec![field.clone()],
    };
    if fields.is_empty() {
        return Err(fmt_err("attribute field_names lists no field".into()));
    }
    // An edge attribute that is present must hold three numbers.
    let edge = |name: &str, default: DVec3| -> Result<DVec3> {
        if file.attr(name).is_err() {
            return Ok(default);
        }
        vec3(h5util::f64_attr(&file, name))
            .filter(|v| v.is_finite())
            .ok_or_else(|| fmt_err(format!("attribute {name} must hold three finite numbers")))
    };
    let dl = edge("domain_left_edge", DVec3::ZERO)?;
    let dr = edge("domain_right_edge", DVec3::ONE)?;
    let rdims = h5util::i64_attr(&file, "domain_dimensions")
        .filter(|v| v.len() == 3)
        .ok_or_else(|| fmt_err("missing attribute domain_dimensions".into()))?;
    let refine_by = h5util::i64_attr(&file, "refine_by").and_then(|v| v.first().copied()).unwrap_or(2);
    let grids_group = file.group("grids").map_err(|_| fmt_err("missing group /grids".into()))?;
    let mut names = grids_group.member_names().map_err(|e| fmt_err(e.to_string()))?;
    names.sort();
    if let Some(n) = h5util::i64_attr(&file, "num_grids").and_then(|v| v.first().copied()) {
        if n != names.len() as i64 {
            return Err(fmt_err(format!("num_grids says {n} grids, but /grids holds {}", names.len())));
        }
    }
    let mut grids = Vec::new();
    for n in &names {
        let g = grids_group.group(n).map_err(|e| fmt_err(format!("grid {n}: {e}")))?;
        let gerr = |m: &str| Error::Grid { path: path.to_path_buf(), grid: n.clone(), message: m.to_string() };
        let level = h5util::i64_attr(&g, "level")
            .and_then(|v| v.first().copied())
            .ok_or_else(|| gerr("missing attribute level"))?;
        let le = vec3(h5util::f64_attr(&g, "left_edge"))
            .filter(|v| v.is_finite())
            .ok_or_else(|| gerr("attribute left_edge missing or not three finite numbers"))?;
        let re = vec3(h5util::f64_attr(&g, "right_edge"))
            .filter(|v| v.is_finite())
            .ok_or_else(|| gerr("attribute right_edge missing or not three finite numbers"))?;
        let dims = h5util::i64_attr(&g, "dimensions")
            .filter(|v| v.len() == 3)
            .ok_or_else(|| gerr("attribute dimensions missing or not three integers"))?;
        if !(0..=30).contains(&level) {
            return Err(gerr(&format!("level {level} is outside 0..=30")));
        }
        if let Some(d) = dims.iter().find(|&&d| d < 1) {
            return Err(gerr(&format!("dimension {d} is not positive")));
        }
        // The field's dataset must exist with the declared shape: checked
        // from metadata here, so a bad declaration never reaches an allocation.
        for field in &fields {
            let ds = g.dataset(field).map_err(|_| gerr(&format!("no dataset '{field}' (field_name)")))?;
            check_storage(path, &format!("/grids/{n}/{field}"), &ds)?;
            let shape = ds.shape();
            if shape != [dims[2] as usize, dims[1] as usize, dims[0] as usize] {
                return Err(gerr(&format!(
                    "dataset '{field}' has shape {shape:?}, but dimensions declare (nz, ny, nx) = ({}, {}, {})",
                    dims[2], dims[1], dims[0]
                )));
            }
        }
        grids.push((n.clone(), level as u32, le, re, [dims[0] as usize, dims[1] as usize, dims[2] as usize]));
    }
    if grids.is_empty() {
        return Err(fmt_err("no grids in /grids".into()));
    }
    let mut h = Hierarchy::new(
        path.display().to_string(),
        dl,
        dr,
        [rdims[0], rdims[1], rdims[2]],
        vec![refine_by],
        grids,
        fields.clone(),
    )?;
    if let Some(u) = h5util::string_attr(&file, "field_units") {
        h.notes.push((format!("{} units", fields[0]), u));
    }
    if let Some(u) = h5util::string_attr(&file, "length_unit") {
        h.notes.push(("length unit".into(), format!("1 code_length = 1 {u}")));
    }
    h.notes.push(("format".into(), "ytpeer-grids-v1 (plain HDF5 grid patches)".into()));
    let gnames = names.clone();
    let source = H5Source {
        path: path.to_path_buf(),
        file: Mutex::new(file),
        dataset_of: Box::new(move |g, f| format!("/grids/{}/{}", gnames[g], f)),
        bytes: ByteCounter::default(),
        delivered: Default::default(),
    };
    Ok(Dataset { hierarchy: h, source: Box::new(source) })
}

/// List the 3D datasets of a file (for error messages and auto-selection).
pub fn datasets_3d(file: &hdf5::File) -> Vec<String> {
    // Bounded: files may link groups into cycles (Enzo's .hierarchy.hdf5
    // links each grid to its parent), so depth and count are capped.
    fn walk(g: &hdf5::Group, prefix: &str, depth: usize, seen: &mut usize, out: &mut Vec<String>) {
        if depth > 8 {
            return;
        }
        for n in g.member_names().unwrap_or_default() {
            *seen += 1;
            if *seen > 10_000 {
                return;
            }
            let p = format!("{prefix}/{n}");
            if let Ok(ds) = g.dataset(&n) {
                if ds.ndim() == 3 {
                    out.push(p);
                }
            } else if let Ok(sub) = g.group(&n) {
                walk(&sub, &p, depth + 1, seen, out);
            }
        }
    }
    let mut out = Vec::new();
    walk(file, "", 0, &mut 0, &mut out);
    out
}

/// Open one 3D dataset `(nz, ny, nx)` as a single uniform grid. The extent is
/// taken from `left_edge`/`right_edge` (or `domain_left_edge`/`domain_right_edge`)
/// attributes of the dataset or the file root, else the unit cube.
pub fn open_plain_dataset(path: &Path, dataset: &str) -> Result<Dataset> {
    let file = h5util::open(path)?;
    let ds = file.dataset(dataset).map_err(|_| Error::Format {
        path: path.to_path_buf(),
        message: format!("no dataset '{dataset}' (3D datasets in the file: {})", datasets_3d(&file).join(", ")),
    })?;
    let shape = ds.shape();
    if shape.len() != 3 {
        return Err(Error::Format {
            path: path.to_path_buf(),
            message: format!("dataset '{dataset}' has {} dimensions, a volume needs 3", shape.len()),
        });
    }
    if shape.contains(&0) {
        return Err(Error::Format { path: path.to_path_buf(), message: format!("dataset '{dataset}' is empty") });
    }
    check_storage(path, dataset, &ds)?;
    let edge = |names: [&str; 2]| -> Option<DVec3> {
        for n in names {
            if let Some(v) = vec3(h5util::f64_attr(&ds, n)) {
                return Some(v);
            }
            if let Some(v) = vec3(h5util::f64_attr(&file, n)) {
                return Some(v);
            }
        }
        None
    };
    let dl = edge(["left_edge", "domain_left_edge"]).unwrap_or(DVec3::ZERO);
    let dr = edge(["right_edge", "domain_right_edge"]).unwrap_or(DVec3::ONE);
    let field = dataset.rsplit('/').next().unwrap_or(dataset).to_string();
    let dims = [shape[2], shape[1], shape[0]];
    let h = Hierarchy::new(
        format!("{}:{}", path.display(), dataset),
        dl,
        dr,
        [dims[0] as i64, dims[1] as i64, dims[2] as i64],
        vec![2],
        vec![(dataset.to_string(), 0, dl, dr, dims)],
        vec![field.clone()],
    )?;
    let dname = dataset.to_string();
    let source = H5Source {
        path: path.to_path_buf(),
        file: Mutex::new(file),
        dataset_of: Box::new(move |_, _| dname.clone()),
        bytes: ByteCounter::default(),
        delivered: Default::default(),
    };
    Ok(Dataset { hierarchy: h, source: Box::new(source) })
}
