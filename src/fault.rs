//! The phase a process is in, and test-only fault injection at phase
//! boundaries.
//!
//! The pipeline calls [`enter`] when it starts a phase (open, metadata, read,
//! build, render, composite round r, gather, write, commit). The binary names that
//! phase in its error line (`error on rank R of P (phase PHASE): ...`), so a
//! user learns where a job died without a log level.
//!
//! `BRICKCAST_FAIL_AT=PHASE:RANK[:MODE]` makes rank `RANK` fail when it
//! enters `PHASE` (`composite.R` is round R of the compositing, counted from
//! 0; `composite` matches any round). `MODE` is `error` (the default: an
//! ordinary error, as a failing read would raise) or `stall` (the rank stops
//! making progress: it writes its pid to `$BRICKCAST_STALL_DIR/stalled-RANK`
//! and sleeps, so a test can kill it or signal the launcher). The variable
//! is read once; it is meant for the failure tests, and does nothing unless
//! set.

use crate::error::{Error, Result};
use std::cell::RefCell;
use std::sync::OnceLock;

thread_local! {
    /// The phase of the render running on this thread: each render context
    /// (the thread that calls the library) has its own.
    static PHASE: RefCell<String> = const { RefCell::new(String::new()) };
}

#[derive(Debug, Clone, PartialEq, Eq)]
struct Injection {
    phase: String,
    rank: usize,
    stall: bool,
}

fn parse(spec: &str) -> Option<Injection> {
    let mut it = spec.split(':');
    let phase = it.next()?.trim().to_string();
    let rank = it.next()?.trim().parse().ok()?;
    let stall = match it.next().map(str::trim) {
        None | Some("error") => false,
        Some("stall") => true,
        Some(_) => return None,
    };
    if phase.is_empty() || it.next().is_some() {
        return None;
    }
    Some(Injection { phase, rank, stall })
}

fn injection() -> Option<&'static Injection> {
    static INJ: OnceLock<Option<Injection>> = OnceLock::new();
    INJ.get_or_init(|| {
        let spec = std::env::var("BRICKCAST_FAIL_AT").ok()?;
        let inj = parse(&spec);
        if inj.is_none() {
            eprintln!("warning: BRICKCAST_FAIL_AT='{spec}' is not PHASE:RANK[:error|stall]; ignored");
        }
        inj
    })
    .as_ref()
}

/// The phase this thread entered last (empty before the first).
pub fn current() -> String {
    PHASE.with(|p| p.borrow().clone())
}

/// Enter `phase` on `rank`; fails (or stalls) here when the injection names
/// this phase and rank.
pub fn enter(phase: &str, rank: usize) -> Result<()> {
    PHASE.with(|p| {
        let mut p = p.borrow_mut();
        p.clear();
        p.push_str(phase);
    });
    let Some(inj) = injection() else { return Ok(()) };
    let matches = inj.phase == phase || (inj.phase == "composite" && phase.starts_with("composite."));
    if !matches || inj.rank != rank {
        return Ok(());
    }
    if inj.stall {
        if let Some(dir) = std::env::var_os("BRICKCAST_STALL_DIR") {
            let p = std::path::Path::new(&dir).join(format!("stalled-{rank}"));
            let _ = std::fs::write(&p, std::process::id().to_string());
        }
        // Long enough for any test to act; bounded so a forgotten process ends.
        std::thread::sleep(std::time::Duration::from_secs(120));
    }
    Err(Error::Message(format!("injected failure (BRICKCAST_FAIL_AT) at phase {phase} on rank {rank}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_phase_rank_and_mode() {
        assert_eq!(parse("read:1"), Some(Injection { phase: "read".into(), rank: 1, stall: false }));
        assert_eq!(parse("composite.2:0:stall"), Some(Injection { phase: "composite.2".into(), rank: 0, stall: true }));
        assert_eq!(parse("read"), None);
        assert_eq!(parse("read:x"), None);
        assert_eq!(parse("read:1:explode"), None);
        assert_eq!(parse(":1"), None);
    }
}
