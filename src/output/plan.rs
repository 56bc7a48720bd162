//! Output safety: every output of a run is validated before any data is
//! read, written under a temporary name beside its destination, and renamed
//! into place only when *all* outputs of the run are complete.
//!
//! Rules (checked by [`OutputPlan::new`], before any heavy work):
//! * the name's extension names the format (`-o` `.png`, `--raw` `.npy`);
//!   anything else is refused rather than written as PNG under another name;
//! * no output may be an input file (the dataset, an Enzo hierarchy or
//!   `.cpu` file, a transfer-function table): compared by canonical path and,
//!   for existing files, by device and inode (so hard links count too);
//! * no two outputs may be the same file;
//! * an existing destination must be a regular file, and its directory must
//!   exist and be writable.
//!
//! Temporary names are `.NAME.partial-ID`, the same on every rank (`ID` is
//! rank 0's process id, broadcast), and are registered with [`temps`] on
//! every rank, so whichever rank fails removes them before the job is
//! aborted, and a signal handler removes them on SIGINT/SIGTERM/SIGHUP.

use crate::comm::{Comm, ReduceOp};
use crate::error::{Error, Result};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

/// An output format, chosen by the flag and checked against the extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Png,
    Npy,
    Mp4,
    Toml,
    Csv,
    Exr,
    Json,
    Fits,
    Jsonl,
}

impl Kind {
    fn extension(self) -> &'static str {
        match self {
            Kind::Png => "png",
            Kind::Npy => "npy",
            Kind::Mp4 => "mp4",
            Kind::Toml => "toml",
            Kind::Csv => "csv",
            Kind::Exr => "exr",
            Kind::Json => "json",
            Kind::Fits => "fits",
            Kind::Jsonl => "jsonl",
        }
    }
}

/// One output of a run.
#[derive(Clone, Debug)]
pub struct Target {
    /// The flag that named it (for messages).
    pub flag: &'static str,
    pub dest: PathBuf,
    pub tmp: PathBuf,
    pub kind: Kind,
}

/// The validated outputs of one run.
#[derive(Clone, Debug, Default)]
pub struct OutputPlan {
    pub targets: Vec<Target>,
}

/// `path` made absolute with its directory canonicalised (the file itself
/// need not exist; a symlink as the last component is resolved if it does).
fn normalised(path: &Path) -> Option<PathBuf> {
    if let Ok(p) = std::fs::canonicalize(path) {
        return Some(p);
    }
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    Some(std::fs::canonicalize(dir).ok()?.join(path.file_name()?))
}

fn identity(path: &Path) -> Option<(u64, u64)> {
    std::fs::metadata(path).ok().map(|m| (m.dev(), m.ino()))
}

fn dir_writable(dir: &Path) -> bool {
    use std::os::unix::ffi::OsStrExt;
    let Ok(c) = std::ffi::CString::new(dir.as_os_str().as_bytes()) else { return false };
    // SAFETY: a valid NUL-terminated path; access(2) only reads it.
    unsafe { libc::access(c.as_ptr(), libc::W_OK | libc::X_OK) == 0 }
}

/// Whether this user may write the file `path` (access(2), W_OK).
fn writable(path: &Path) -> bool {
    use std::os::unix::ffi::OsStrExt;
    let Ok(c) = std::ffi::CString::new(path.as_os_str().as_bytes()) else { return false };
    // SAFETY: a valid NUL-terminated path; access(2) only reads it.
    unsafe { libc::access(c.as_ptr(), libc::W_OK) == 0 }
}

/// The first existing component of `dir` that is not a directory (for
/// `-o afile/x.png`: `afile`).
fn first_non_directory(dir: &Path) -> Option<PathBuf> {
    dir.ancestors().filter(|a| !a.as_os_str().is_empty()).find(|a| a.exists() && !a.is_dir()).map(Path::to_path_buf)
}

impl OutputPlan {
    /// Validate `outputs` (flag, path, format) against each other and the
    /// run's `inputs`; `id` makes the temporary names (the same on every rank).
    pub fn new(outputs: &[(&'static str, &Path, Kind)], inputs: &[PathBuf], id: u64) -> Result<OutputPlan> {
        let bad = |flag: &str, p: &Path, m: String| Error::invalid(format!("{flag} {}: {m}", p.display()));
        let ins: Vec<(PathBuf, Option<(u64, u64)>)> =
            inputs.iter().filter(|p| p.exists()).filter_map(|p| Some((normalised(p)?, identity(p)))).collect();
        let mut targets: Vec<Target> = Vec::new();
        for &(flag, path, kind) in outputs {
            if path.as_os_str().to_string_lossy().ends_with('/') {
                return Err(bad(flag, path, "names a directory (trailing '/'), not a file".into()));
            }
            let name = path.file_name().ok_or_else(|| bad(flag, path, "not a file name".into()))?;
            let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
            if !dir.is_dir() {
                // brickcast never creates directories (docs/usage.md).
                let m = match first_non_directory(dir) {
                    Some(f) => format!("{} is a file, not a directory", f.display()),
                    None => format!(
                        "directory {} does not exist (create it first: mkdir -p {})",
                        dir.display(),
                        dir.display()
                    ),
                };
                return Err(bad(flag, path, m));
            }
            if !dir_writable(dir) {
                return Err(bad(flag, path, format!("directory {} is not writable", dir.display())));
            }
            if let Ok(m) = std::fs::metadata(path) {
                if !m.is_file() {
                    return Err(bad(flag, path, "exists and is not a regular file".into()));
                }
                // The file is replaced by a rename, which the directory's
                // permission allows: refuse a file its owner made read-only.
                if !writable(path) {
                    use std::os::unix::fs::PermissionsExt;
                    return Err(bad(
                        flag,
                        path,
                        format!(
                            "exists and is not writable by this user (mode {:04o}): refusing to replace it",
                            m.permissions().mode() & 0o7777
                        ),
                    ));
                }
            }
            let norm = normalised(path).ok_or_else(|| bad(flag, path, "cannot resolve the path".into()))?;
            let id_out = identity(path);
            for (inp, iid) in &ins {
                if *inp == norm || (id_out.is_some() && id_out == *iid) {
                    return Err(bad(flag, path, format!("output path is an input file ({})", inp.display())));
                }
            }
            for t in &targets {
                let same_id = id_out.is_some() && id_out == identity(&t.dest);
                if normalised(&t.dest).as_ref() == Some(&norm) || same_id {
                    return Err(bad(flag, path, format!("is also the output of {}: give two different files", t.flag)));
                }
            }
            let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase());
            if ext.as_deref() != Some(kind.extension()) {
                return Err(bad(
                    flag,
                    path,
                    format!(
                        "unsupported output name: {flag} writes {} files, so the name must end in .{}",
                        kind.extension().to_uppercase(),
                        kind.extension()
                    ),
                ));
            }
            let tmp = dir.join(format!(".{}.partial-{id}", name.to_string_lossy()));
            // Create (and remove) the temporary now: whatever the file system
            // will refuse (permissions, name length, read-only mounts) is
            // found before any data is read, not after the render.
            // Under the clean-up lock, so a signal cannot come between.
            let probe = temps::while_locked(|_| {
                let r = std::fs::OpenOptions::new().write(true).create(true).truncate(true).open(&tmp);
                if r.is_ok() {
                    let _ = std::fs::remove_file(&tmp);
                }
                r
            });
            if let Err(e) = probe {
                return Err(bad(flag, path, format!("cannot write beside it: {e}")));
            }
            targets.push(Target { flag, dest: path.to_path_buf(), tmp, kind });
        }
        Ok(OutputPlan { targets })
    }

    /// [`OutputPlan::new`] with the temporary-name id agreed over all ranks
    /// (rank 0's pid), and every temporary name registered for clean-up.
    pub fn agreed(comm: &dyn Comm, outputs: &[(&'static str, &Path, Kind)], inputs: &[PathBuf]) -> Result<OutputPlan> {
        let mut id = [if comm.rank() == 0 { std::process::id() as f64 } else { 0.0 }];
        comm.allreduce(&mut id, ReduceOp::Max)?;
        let plan = OutputPlan::new(outputs, inputs, id[0] as u64)?;
        for t in &plan.targets {
            temps::register(&t.tmp);
        }
        Ok(plan)
    }

    /// The temporary path of the output named by `flag`.
    pub fn tmp(&self, flag: &str) -> Option<&Path> {
        self.targets.iter().find(|t| t.flag == flag).map(|t| t.tmp.as_path())
    }

    /// Rename every temporary file into place (call on the writing rank once
    /// all outputs are complete).
    pub fn commit(&self) -> Result<()> {
        // Under the clean-up lock: a signal arriving now waits until every
        // output is in place (all or none, never some).
        temps::while_locked(|list| {
            for t in &self.targets {
                std::fs::rename(&t.tmp, &t.dest).map_err(|e| Error::Io {
                    path: t.dest.clone(),
                    message: format!("cannot move the finished file into place: {e}"),
                })?;
                list.retain(|x| x != &t.tmp);
            }
            temps::mark_committed();
            Ok(())
        })
    }

    /// Remove every temporary file (after a failure).
    pub fn discard(&self) {
        for t in &self.targets {
            let _ = std::fs::remove_file(&t.tmp);
            temps::unregister(&t.tmp);
        }
    }
}

/// The temporary files this process may have created, removed on failure
/// or on a termination signal.
pub mod temps {
    use std::path::{Path, PathBuf};
    use std::sync::Mutex;

    static TEMPS: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
    static COMMITTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

    /// Run `f` holding the registry (the signal handler waits for it).
    pub fn while_locked<T>(f: impl FnOnce(&mut Vec<PathBuf>) -> T) -> T {
        let mut g = TEMPS.lock().unwrap_or_else(|e| e.into_inner());
        f(&mut g)
    }

    /// The run's outputs are all in place.
    pub fn mark_committed() {
        COMMITTED.store(true, std::sync::atomic::Ordering::SeqCst);
    }

    pub fn committed() -> bool {
        COMMITTED.load(std::sync::atomic::Ordering::SeqCst)
    }

    static INCOMPLETE: Mutex<Option<String>> = Mutex::new(None);

    /// What a signal now would leave unfinished although some outputs are
    /// in place (a movie's later frames), or `None` once the run is whole.
    pub fn set_incomplete(note: Option<String>) {
        *INCOMPLETE.lock().unwrap_or_else(|e| e.into_inner()) = note;
    }

    static FAILING: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

    /// This process is reporting an error: a signal that follows (the
    /// launcher stopping the job) cleans up without a second message.
    pub fn mark_failing() {
        FAILING.store(true, std::sync::atomic::Ordering::SeqCst);
    }

    /// Create (or truncate) the temporary file `p`, readable and writable,
    /// registered and holding the registry's lock: a termination signal
    /// then either finds it and removes it, or ends the process before it
    /// exists, never in between.
    pub fn create(p: &Path) -> std::io::Result<std::fs::File> {
        let mut g = TEMPS.lock().unwrap_or_else(|e| e.into_inner());
        if !g.iter().any(|x| x == p) {
            g.push(p.to_path_buf());
        }
        std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(true).open(p)
    }

    pub fn register(p: &Path) {
        if let Ok(mut t) = TEMPS.lock() {
            t.push(p.to_path_buf());
        }
    }

    pub fn unregister(p: &Path) {
        if let Ok(mut t) = TEMPS.lock() {
            t.retain(|x| x != p);
        }
    }

    /// Remove every registered temporary file that exists.
    pub fn remove_all() {
        let list = match TEMPS.lock() {
            Ok(t) => t.clone(),
            Err(e) => e.into_inner().clone(),
        };
        for p in list {
            let _ = std::fs::remove_file(&p);
        }
    }

    /// On SIGINT, SIGTERM or SIGHUP: remove the temporary files, say so on
    /// one line, and exit with 128 + the signal number.
    pub fn install_signal_handlers() {
        use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
        let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP]) else { return };
        std::thread::spawn(move || {
            if let Some(sig) = signals.forever().next() {
                // Holding the lock: a commit in progress finishes first.
                let guard = TEMPS.lock().unwrap_or_else(|e| e.into_inner());
                for p in guard.iter() {
                    let _ = std::fs::remove_file(p);
                }
                let name = match sig {
                    SIGINT => "SIGINT",
                    SIGTERM => "SIGTERM",
                    _ => "SIGHUP",
                };
                let note = INCOMPLETE.lock().unwrap_or_else(|e| e.into_inner()).clone();
                let msg = if let Some(note) = note {
                    format!("brickcast: stopped by {name}; {note}\n")
                } else if committed() {
                    format!("brickcast: stopped by {name} after its outputs were complete and in place\n")
                } else {
                    format!("brickcast: stopped by {name}; no output written\n")
                };
                use std::io::Write;
                if !FAILING.load(std::sync::atomic::Ordering::SeqCst) {
                    let _ = std::io::stderr().write_all(msg.as_bytes());
                }
                // SAFETY: _exit ends the process at once, without running
                // atexit handlers that may wait for MPI.
                unsafe { libc::_exit(128 + sig) };
                #[allow(unreachable_code)]
                drop(guard);
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_inputs_duplicates_and_wrong_extensions() {
        let d = tempfile::tempdir().unwrap();
        let input = d.path().join("data.h5");
        std::fs::write(&input, b"x").unwrap();
        let png = d.path().join("a.png");
        let npy = d.path().join("a.npy");
        let ok =
            OutputPlan::new(&[("-o", &png, Kind::Png), ("--raw", &npy, Kind::Npy)], std::slice::from_ref(&input), 7)
                .unwrap();
        assert_eq!(ok.targets[0].tmp, d.path().join(".a.png.partial-7"));
        let e = OutputPlan::new(&[("-o", &input, Kind::Png)], std::slice::from_ref(&input), 1).unwrap_err().to_string();
        assert!(e.contains("output path is an input file"), "{e}");
        let e = OutputPlan::new(&[("-o", &d.path().join("x.jpg"), Kind::Png)], &[], 1).unwrap_err().to_string();
        assert!(e.contains("must end in .png"), "{e}");
        // Same file as input through a hard link with the right extension.
        let link = d.path().join("link.png");
        std::fs::hard_link(&input, &link).unwrap();
        let e = OutputPlan::new(&[("-o", &link, Kind::Png)], std::slice::from_ref(&input), 1).unwrap_err().to_string();
        assert!(e.contains("output path is an input file"), "{e}");
        let e =
            OutputPlan::new(&[("-o", &png, Kind::Png), ("--raw", &png, Kind::Npy)], &[], 1).unwrap_err().to_string();
        assert!(e.contains("is also the output of -o"), "{e}");
        let e = OutputPlan::new(&[("-o", &d.path().join("nodir/x.png"), Kind::Png)], &[], 1).unwrap_err().to_string();
        assert!(e.contains("does not exist"), "{e}");
    }
}
