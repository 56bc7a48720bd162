//! Small helpers over `hdf5` (hdf5-metno) shared by the file frontends:
//! string attributes in any of the encodings codes write, numeric vector
//! attributes, and hyperslab reads of one box of a 3D dataset.

use crate::amr::{Cells, IBox};
use crate::error::{Error, Result};
use hdf5::types::{FixedAscii, FixedUnicode, VarLenAscii, VarLenUnicode};
use std::path::Path;

/// brickcast only reads simulation outputs: HDF5's advisory file locks add
/// nothing for readers, fail on some parallel file systems, and make a
/// reader collide with a writer's handle that is still closing. Unless the
/// user set `HDF5_USE_FILE_LOCKING`, turn them off before the first open.
pub fn disable_file_locking() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if std::env::var_os("HDF5_USE_FILE_LOCKING").is_none() {
            std::env::set_var("HDF5_USE_FILE_LOCKING", "FALSE");
        }
    });
}

/// Open an HDF5 file with a clear error for missing or non-HDF5 files.
pub fn open(path: &Path) -> Result<hdf5::File> {
    disable_file_locking();
    if !path.exists() {
        return Err(Error::MissingFile { path: path.to_path_buf() });
    }
    // No sieve buffer: a hyperslab of partial rows of a contiguous dataset
    // is then read row by row, exactly, instead of refilling a buffer that
    // spans the gaps between rows (which multiplied the bytes read).
    // BRICKCAST_HDF5_SIEVE_BYTES and BRICKCAST_HDF5_CHUNK_CACHE=SLOTS,BYTES
    // override these (the tests check the read bounds with tiny ones).
    let env_num = |k: &str| std::env::var(k).ok().and_then(|v| v.trim().parse::<usize>().ok());
    let sieve = env_num("BRICKCAST_HDF5_SIEVE_BYTES").unwrap_or(0);
    let chunk_cache = std::env::var("BRICKCAST_HDF5_CHUNK_CACHE").ok().and_then(|v| {
        let (a, b) = v.split_once(',')?;
        Some((a.trim().parse::<usize>().ok()?, b.trim().parse::<usize>().ok()?))
    });
    hdf5::File::with_options()
        .with_fapl(|p| {
            p.sieve_buf_size(sieve);
            if let Some((slots, bytes)) = chunk_cache {
                p.chunk_cache(slots, bytes, 0.75);
            }
            p
        })
        .open(path)
        .map_err(|e| Error::Format { path: path.to_path_buf(), message: format!("cannot open as HDF5: {e}") })
}

/// Read a string attribute, whatever its string type (fixed or variable, ASCII or UTF-8).
pub fn string_attr(loc: &hdf5::Location, name: &str) -> Option<String> {
    let a = loc.attr(name).ok()?;
    if let Ok(s) = a.read_scalar::<FixedAscii<1024>>() {
        return Some(s.as_str().trim_end_matches('\0').trim().to_string());
    }
    if let Ok(s) = a.read_scalar::<VarLenUnicode>() {
        return Some(s.as_str().to_string());
    }
    if let Ok(s) = a.read_scalar::<VarLenAscii>() {
        return Some(s.as_str().to_string());
    }
    if let Ok(s) = a.read_scalar::<FixedUnicode<1024>>() {
        return Some(s.as_str().trim_end_matches('\0').trim().to_string());
    }
    // A one-element array of strings.
    if let Ok(v) = a.read_raw::<FixedAscii<1024>>() {
        return v.first().map(|s| s.as_str().trim_end_matches('\0').trim().to_string());
    }
    None
}

/// Read a numeric attribute as a vector of f64 (scalar -> one element).
pub fn f64_attr(loc: &hdf5::Location, name: &str) -> Option<Vec<f64>> {
    let a = loc.attr(name).ok()?;
    a.read_raw::<f64>().ok()
}

/// Read a numeric attribute as a vector of i64.
pub fn i64_attr(loc: &hdf5::Location, name: &str) -> Option<Vec<i64>> {
    let a = loc.attr(name).ok()?;
    a.read_raw::<i64>().ok()
}

fn is_f32(ds: &hdf5::Dataset) -> bool {
    matches!(
        ds.dtype().and_then(|t| t.to_descriptor()),
        Ok(hdf5::types::TypeDescriptor::Float(hdf5::types::FloatSize::U4))
    )
}

fn into_vec<T: Clone>(a: ndarray::Array3<T>) -> Vec<T> {
    if a.is_standard_layout() {
        a.into_raw_vec_and_offset().0
    } else {
        a.iter().cloned().collect()
    }
}

/// Read the box `cells` (grid-local indices, x fastest) of a 3D dataset stored
/// as (nz, ny, nx) in C order, in its stored precision (float32 stays float32).
pub fn read_box_zyx_cells(ds: &hdf5::Dataset, cells: &IBox) -> hdf5::Result<Cells> {
    use ndarray::s;
    let (x0, x1) = (cells.lo[0] as usize, cells.hi[0] as usize);
    let (y0, y1) = (cells.lo[1] as usize, cells.hi[1] as usize);
    let (z0, z1) = (cells.lo[2] as usize, cells.hi[2] as usize);
    Ok(if is_f32(ds) {
        Cells::F32(into_vec(ds.read_slice::<f32, _, ndarray::Ix3>(s![z0..z1, y0..y1, x0..x1])?))
    } else {
        Cells::F64(into_vec(ds.read_slice::<f64, _, ndarray::Ix3>(s![z0..z1, y0..y1, x0..x1])?))
    })
}

/// Read the box `cells` of a 4D or 5D dataset whose leading indices are fixed
/// (`lead`), trailing three (k, j, i), in its stored precision.
pub fn read_box_lead_zyx_cells(ds: &hdf5::Dataset, lead: &[usize], cells: &IBox) -> hdf5::Result<Cells> {
    use ndarray::s;
    let (x0, x1) = (cells.lo[0] as usize, cells.hi[0] as usize);
    let (y0, y1) = (cells.lo[1] as usize, cells.hi[1] as usize);
    let (z0, z1) = (cells.lo[2] as usize, cells.hi[2] as usize);
    let f32 = is_f32(ds);
    Ok(match (lead, f32) {
        ([a], true) => Cells::F32(into_vec(ds.read_slice(s![*a, z0..z1, y0..y1, x0..x1])?)),
        ([a], false) => Cells::F64(into_vec(ds.read_slice(s![*a, z0..z1, y0..y1, x0..x1])?)),
        ([a, b], true) => Cells::F32(into_vec(ds.read_slice(s![*a, *b, z0..z1, y0..y1, x0..x1])?)),
        ([a, b], false) => Cells::F64(into_vec(ds.read_slice(s![*a, *b, z0..z1, y0..y1, x0..x1])?)),
        _ => return Err(hdf5::Error::from("unsupported dataset rank")),
    })
}
