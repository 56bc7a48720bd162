//! Numbers and names as the report and the prediction print them.

/// Seconds with about 3 significant digits.
pub(super) fn secs(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if x >= 100.0 {
        format!("{x:.0}")
    } else if x >= 1.0 {
        format!("{x:.2}")
    } else if x >= 0.001 {
        format!("{x:.4}")
    } else {
        format!("{x:.2e}")
    }
}

pub(super) fn mb(x: f64) -> String {
    format!("{:.1}", x / 1e6)
}

pub(super) fn rel(model: f64, measured: f64) -> String {
    if measured > 0.0 {
        format!("{:+.1}%", 100.0 * (model / measured - 1.0))
    } else {
        "-".into()
    }
}

/// A short name for a dataset: its last path component.
pub(super) fn short(ds: &str) -> String {
    let base = ds.rsplit('/').find(|s| !s.is_empty()).unwrap_or(ds);
    if base.is_empty() {
        "?".into()
    } else {
        base.to_string()
    }
}

pub(super) fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}
