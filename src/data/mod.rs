//! Data frontends: turn a dataset specification into a [`Dataset`]
//! (hierarchy + lazy field source). Only this folder imports `hdf5`.
//!
//! Specifications:
//! * `demo`: the embedded synthetic AMR galaxy ([`demo`]);
//! * `FILE.h5`: a `ytpeer-grids-v1` grid-patch file, or a file holding exactly
//!   one 3D dataset;
//! * `FILE.h5:/path/to/dataset`: one 3D dataset as a uniform grid;
//! * an Enzo parameter file (`DD0018/DD0018`), an Athena++ `.athdf`, a FLASH
//!   plotfile or checkpoint, a Chombo plotfile.
//!
//! Formats are detected by content, not by name ([`open`]); [`open_as`]
//! forces one (`--format`).

pub mod athena;
pub mod chombo;
pub mod collective;
pub mod demo;
pub mod enzo;
pub mod flash;
pub mod h5util;
pub mod plain;

use crate::amr::Dataset;
use crate::error::{Error, Result};
use std::path::Path;

/// Input formats (`--format` forces one instead of detecting by content).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Demo,
    Enzo,
    Athena,
    Flash,
    Chombo,
    Grids,
    Plain,
}

impl std::str::FromStr for Format {
    type Err = Error;
    fn from_str(s: &str) -> Result<Format> {
        Ok(match s {
            "demo" => Format::Demo,
            "enzo" => Format::Enzo,
            "athena" | "athena++" | "athdf" => Format::Athena,
            "flash" => Format::Flash,
            "chombo" => Format::Chombo,
            "grids" | "ytpeer" => Format::Grids,
            "plain" | "hdf5" => Format::Plain,
            _ => {
                return Err(Error::invalid(format!(
                    "unknown format '{s}' (demo, enzo, athena, flash, chombo, grids, plain)"
                )))
            }
        })
    }
}

/// Open a dataset as the given format, skipping detection.
pub fn open_as(spec: &str, format: Format) -> Result<Dataset> {
    if format == Format::Demo {
        if spec != "demo" {
            return Err(Error::invalid(format!("--format demo takes the dataset 'demo', not '{spec}'")));
        }
        return demo::open();
    }
    let (file, inner) = split_spec(spec);
    let path = Path::new(file);
    check_input(path)?;
    if inner.is_some() && format != Format::Plain {
        return Err(Error::invalid(format!(
            "'{spec}' names one dataset: only --format plain reads FILE:/dataset (or leave out --format)"
        )));
    }
    match format {
        Format::Enzo => enzo::open(path),
        Format::Athena => athena::open(path),
        Format::Flash => flash::open(path),
        Format::Chombo => chombo::open(path),
        Format::Grids => plain::open_grid_layout(path),
        Format::Plain => match inner {
            Some(ds) => plain::open_plain_dataset(path, ds),
            None => {
                let f = h5util::open(path)?;
                let sets = plain::datasets_3d(&f);
                drop(f);
                match sets.as_slice() {
                    [one] => plain::open_plain_dataset(path, one),
                    _ => Err(Error::Format {
                        path: path.to_path_buf(),
                        message: format!("name one 3D dataset as FILE:/path (found: {})", sets.join(", ")),
                    }),
                }
            }
        },
        Format::Demo => unreachable!(),
    }
}

/// The input file must be a readable regular file: say what it is otherwise.
fn check_input(path: &Path) -> Result<()> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_dir() => Err(Error::Format {
            path: path.to_path_buf(),
            message:
                "is a directory; give the dataset's file (an Enzo output by its parameter file, e.g. DD0018/DD0018)"
                    .into(),
        }),
        Ok(m) if !m.is_file() => Err(Error::Format {
            path: path.to_path_buf(),
            message: "not a regular file (a FIFO, socket or device)".into(),
        }),
        Ok(_) => Ok(()),
        Err(e) if std::fs::symlink_metadata(path).is_ok() => {
            Err(Error::Format { path: path.to_path_buf(), message: format!("cannot open: {e}") })
        }
        Err(_) => Err(Error::MissingFile { path: path.to_path_buf() }),
    }
}

/// Open a dataset from its specification (see the module doc).
pub fn open(spec: &str) -> Result<Dataset> {
    if spec == "demo" {
        return demo::open();
    }
    let (file, inner) = split_spec(spec);
    let path = Path::new(file);
    check_input(path)?;
    if let Some(ds) = inner {
        if ds.is_empty() || !ds.starts_with('/') {
            return Err(Error::invalid(format!("malformed dataset path '{spec}': expected FILE.h5:/path/to/dataset")));
        }
        return plain::open_plain_dataset(path, ds);
    }
    if enzo::is_enzo(path) {
        return enzo::open(path);
    }
    let f = h5util::open(path)?;
    if athena::is_athena(&f) {
        drop(f);
        return athena::open(path);
    }
    if flash::is_flash(&f) {
        drop(f);
        return flash::open(path);
    }
    if chombo::is_chombo(&f) {
        drop(f);
        return chombo::open(path);
    }
    if plain::is_grid_layout(&f) {
        drop(f);
        return plain::open_grid_layout(path);
    }
    let sets = plain::datasets_3d(&f);
    drop(f);
    match sets.as_slice() {
        [one] => plain::open_plain_dataset(path, one),
        [] => Err(Error::Format {
            path: path.to_path_buf(),
            message: "not a recognised AMR format and holds no 3D dataset".into(),
        }),
        many => Err(Error::Format {
            path: path.to_path_buf(),
            message: format!(
                "holds several 3D datasets; name one as {}:/path (found: {})",
                path.display(),
                many.join(", ")
            ),
        }),
    }
}

/// Split `FILE:/inner`: at the first ':' whose left part is an existing
/// file (so dataset names may hold ':'), else at the first ":/", else at a
/// trailing ':' (`FILE:` alone is malformed); otherwise no inner part.
pub fn split_spec(spec: &str) -> (&str, Option<&str>) {
    let cut = |pos: usize| (&spec[..pos], Some(&spec[pos + 1..]));
    for (pos, _) in spec.match_indices(':') {
        if Path::new(&spec[..pos]).is_file() {
            return cut(pos);
        }
    }
    if Path::new(spec).exists() {
        return (spec, None);
    }
    if let Some(pos) = spec.find(":/") {
        return cut(pos);
    }
    if let Some(pos) = spec.rfind(':') {
        return cut(pos);
    }
    (spec, None)
}
