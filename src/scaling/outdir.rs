//! The report's output directory: each file written to a temporary beside
//! its destination (registered for clean-up on failure or a signal), all
//! renamed into place together, and none allowed to replace an input.

use super::records::io_err;
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

pub(super) struct OutDir {
    dir: PathBuf,
    /// (destination, temporary)
    pub(super) files: Vec<(PathBuf, PathBuf)>,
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
    pub(super) fn check(dir: &Path) -> Result<()> {
        match std::fs::metadata(dir) {
            Ok(m) if m.is_dir() => Ok(()),
            Ok(_) => Err(Error::invalid(format!(
                "-o {}: exists and is not a directory (scaling report writes a directory of files)",
                dir.display()
            ))),
            Err(_) => Ok(()),
        }
    }

    pub(super) fn create(dir: &Path, inputs: &[PathBuf]) -> Result<OutDir> {
        Self::check(dir)?;
        let created = !dir.exists();
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, format!("cannot create the output directory: {e}")))?;
        let inputs =
            inputs.iter().map(|p| (std::fs::canonicalize(p).unwrap_or_else(|_| p.clone()), identity(p))).collect();
        Ok(OutDir { dir: dir.to_path_buf(), files: Vec::new(), inputs, created })
    }

    /// The temporary file for `name` in the directory (registered for
    /// clean-up on failure or a signal).
    pub(super) fn tmp(&mut self, name: &str) -> Result<PathBuf> {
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

    pub(super) fn commit(&self) -> Result<()> {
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

    pub(super) fn discard(&self) {
        for (_, tmp) in &self.files {
            let _ = std::fs::remove_file(tmp);
            crate::output::plan::temps::unregister(tmp);
        }
        if self.created {
            let _ = std::fs::remove_dir(&self.dir);
        }
    }
}
