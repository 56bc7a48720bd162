//! A process-wide request to stop the frame being rendered: the Python
//! module sets it when Ctrl-C arrives during a render (its SIGINT reaches
//! Python only between calls). The ray loops look at it once per block of
//! rows and leave the remaining rows undone; the frame then ends with
//! [`Error::Interrupted`](crate::Error) instead of returning a partial
//! image. The CLI never sets it (its Ctrl-C ends the process).

use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Ask the frames being rendered to stop.
pub fn request() {
    REQUESTED.store(true, Ordering::SeqCst);
}

/// Whether a stop was asked for (and not yet cleared).
#[inline]
pub fn requested() -> bool {
    REQUESTED.load(Ordering::Relaxed)
}

/// Forget a request (before the next frame).
pub fn clear() {
    REQUESTED.store(false, Ordering::SeqCst);
}

/// `Err(Interrupted)` if a stop was asked for.
pub fn check() -> crate::Result<()> {
    if requested() {
        Err(crate::Error::Interrupted)
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn request_check_clear() {
        super::clear();
        assert!(super::check().is_ok());
        super::request();
        assert!(matches!(super::check(), Err(crate::Error::Interrupted)));
        super::clear();
        assert!(super::check().is_ok());
    }
}
