//! Progress of long runs (movie frames, image tiles) on rank 0: a progress
//! bar (`indicatif`) when stderr is a terminal, a log line every 2 s and at
//! the end otherwise, nothing with `--quiet` (or on other ranks): the
//! caller says whether to show it.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    log: bool,
    what: &'static str,
    suffix: String,
    total: u64,
    last: Instant,
}

impl Progress {
    /// Progress over `total` steps called `what` (e.g. "frame"); `show` is
    /// false on ranks other than the reporting one and under `--quiet`.
    pub fn new(total: u64, what: &'static str, suffix: String, show: bool) -> Progress {
        let on = show && total > 1;
        let bar = (on && std::io::stderr().is_terminal()).then(|| {
            let b = indicatif::ProgressBar::new(total);
            b.set_style(
                indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                    .progress_chars("=> "),
            );
            b.set_message(format!("{what}s{suffix}"));
            b
        });
        Progress { log: on && bar.is_none(), bar, what, suffix, total, last: Instant::now() }
    }

    /// Step `done` (1-based) finished.
    pub fn done(&mut self, done: u64) {
        if let Some(b) = &self.bar {
            b.set_position(done);
            if done == self.total {
                b.finish();
            }
        } else if self.log && (self.last.elapsed() > Duration::from_secs(2) || done == self.total) {
            if self.what == "row" {
                tracing::info!("rendered {done} of {} rows", self.total);
            } else {
                tracing::info!("{} {done} of {} written{}", self.what, self.total, self.suffix);
            }
            self.last = Instant::now();
        }
    }
}

/// Run `f` (a render of `rows` image rows, which adds the rows it has done
/// to the counter it is given) and, on the reporting rank, show its
/// progress if it takes longer than a second: a bar on a terminal, a log
/// line every 2 s otherwise.
pub fn rows<T: Send>(show: bool, rows: usize, f: impl FnOnce(&std::sync::atomic::AtomicUsize) -> T + Send) -> T {
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let rendered = AtomicUsize::new(0);
    if !show || rows < 2 {
        return f(&rendered);
    }
    let done = AtomicBool::new(false);
    std::thread::scope(|sc| {
        sc.spawn(|| {
            let t0 = Instant::now();
            let mut p: Option<Progress> = None;
            while !done.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(100));
                if t0.elapsed() < Duration::from_secs(1) {
                    continue;
                }
                let n = rendered.load(Ordering::Relaxed).min(rows);
                let bar = p.get_or_insert_with(|| Progress::new(rows as u64, "row", " rendered".into(), true));
                if n < rows {
                    bar.done(n as u64);
                }
            }
            if let Some(mut bar) = p {
                bar.done(rows as u64);
            }
        });
        let r = f(&rendered);
        done.store(true, Ordering::Relaxed);
        r
    })
}
