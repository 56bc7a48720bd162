//! Named colormaps, looked up as matplotlib does: `t` in [0, 1] picks one of
//! 256 entries (no interpolation between entries).
//!
//! viridis, plasma, inferno and `arbre` (cmyt's, yt's default family; also
//! `cmyt.arbre`) are matplotlib's and cmyt's own float tables
//! ([`super::luts`]): yt's exact colours. magma, cividis, turbo and the
//! ColorBrewer maps (RdBu, Spectral, ...) come from the `colorous` crate
//! (8-bit colours).
//! `gist_stern`, `nipy_spectral`, `gray`, `hot` and `jet` are matplotlib's
//! *segmented* maps: they are defined by a handful of breakpoints (matplotlib's
//! `_cm.py` segment data), which we evaluate piecewise-linearly here.

use crate::error::{Error, Result};

/// A colormap: RGB in [0, 1] for `t` in [0, 1].
#[derive(Clone)]
pub enum Colormap {
    Listed(&'static [[f64; 3]; 256], bool),
    Gradient(colorous::Gradient, bool),
    Segmented([&'static [(f64, f64, f64)]; 3]),
}

const GIST_STERN: [&[(f64, f64, f64)]; 3] = [
    &[(0.0, 0.0, 0.0), (0.0547, 1.0, 1.0), (0.250, 0.027, 0.250), (1.0, 1.0, 1.0)],
    &[(0.0, 0.0, 0.0), (1.0, 1.0, 1.0)],
    &[(0.0, 0.0, 0.0), (0.5, 1.0, 1.0), (0.735, 0.0, 0.0), (1.0, 1.0, 1.0)],
];

// nipy_spectral: 21 equally spaced breakpoints (matplotlib `_nipy_spectral_data`).
const NIPY_R: [f64; 21] = [
    0.0, 0.4667, 0.5333, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.7333, 0.9333, 1.0, 1.0, 1.0, 0.8667, 0.80,
    0.80,
];
const NIPY_G: [f64; 21] = [
    0.0, 0.0, 0.0, 0.0, 0.0, 0.4667, 0.6000, 0.6667, 0.6667, 0.6000, 0.7333, 0.8667, 1.0, 1.0, 0.9333, 0.8000, 0.6000,
    0.0, 0.0, 0.0, 0.80,
];
const NIPY_B: [f64; 21] = [
    0.0, 0.5333, 0.6000, 0.6667, 0.8667, 0.8667, 0.8667, 0.6667, 0.5333, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    0.0, 0.0, 0.80,
];

macro_rules! equal_segments {
    ($t:expr) => {{
        const S: [(f64, f64, f64); 21] = {
            let mut s = [(0.0, 0.0, 0.0); 21];
            let mut i = 0;
            while i < 21 {
                s[i] = (i as f64 * 0.05, $t[i], $t[i]);
                i += 1;
            }
            s
        };
        &S
    }};
}

const NIPY: [&[(f64, f64, f64)]; 3] = [equal_segments!(NIPY_R), equal_segments!(NIPY_G), equal_segments!(NIPY_B)];

const GRAY: [&[(f64, f64, f64)]; 3] =
    [&[(0.0, 0.0, 0.0), (1.0, 1.0, 1.0)], &[(0.0, 0.0, 0.0), (1.0, 1.0, 1.0)], &[(0.0, 0.0, 0.0), (1.0, 1.0, 1.0)]];

const HOT: [&[(f64, f64, f64)]; 3] = [
    &[(0.0, 0.0416, 0.0416), (0.365079, 1.0, 1.0), (1.0, 1.0, 1.0)],
    &[(0.0, 0.0, 0.0), (0.365079, 0.0, 0.0), (0.746032, 1.0, 1.0), (1.0, 1.0, 1.0)],
    &[(0.0, 0.0, 0.0), (0.746032, 0.0, 0.0), (1.0, 1.0, 1.0)],
];

const JET: [&[(f64, f64, f64)]; 3] = [
    &[(0.0, 0.0, 0.0), (0.35, 0.0, 0.0), (0.66, 1.0, 1.0), (0.89, 1.0, 1.0), (1.0, 0.5, 0.5)],
    &[(0.0, 0.0, 0.0), (0.125, 0.0, 0.0), (0.375, 1.0, 1.0), (0.64, 1.0, 1.0), (0.91, 0.0, 0.0), (1.0, 0.0, 0.0)],
    &[(0.0, 0.5, 0.5), (0.11, 1.0, 1.0), (0.34, 1.0, 1.0), (0.65, 0.0, 0.0), (1.0, 0.0, 0.0)],
];

/// Evaluate one channel of matplotlib segment data at `x` in [0, 1]:
/// rows (x, y_left, y_right); between rows, linear from y_right to y_left.
fn segment(data: &[(f64, f64, f64)], x: f64) -> f64 {
    if x <= data[0].0 {
        return data[0].2;
    }
    for w in data.windows(2) {
        let (a, b) = (w[0], w[1]);
        if x <= b.0 {
            let f = if b.0 > a.0 { (x - a.0) / (b.0 - a.0) } else { 0.0 };
            return a.2 + f * (b.1 - a.2);
        }
    }
    data[data.len() - 1].1
}

/// All names [`Colormap::by_name`] accepts (a `_r` suffix reverses any of them).
pub const NAMES: &[&str] = &[
    "viridis",
    "magma",
    "inferno",
    "plasma",
    "arbre",
    "cividis",
    "turbo",
    "RdBu",
    "Spectral",
    "RdYlBu",
    "gist_stern",
    "nipy_spectral",
    "gray",
    "hot",
    "jet",
];

impl Colormap {
    /// Look a colormap up by its matplotlib name (`RdBu_r` reverses `RdBu`).
    pub fn by_name(name: &str) -> Result<Colormap> {
        let (base, rev) = match name.strip_suffix("_r") {
            Some(b) => (b, true),
            None => (name, false),
        };
        let g = |g: colorous::Gradient| Ok(Colormap::Gradient(g, rev));
        let seg = |s: [&'static [(f64, f64, f64)]; 3]| -> Result<Colormap> {
            if rev {
                Err(Error::invalid(format!("colormap '{name}': reversing segmented maps is not supported")))
            } else {
                Ok(Colormap::Segmented(s))
            }
        };
        let listed = |t: &'static [[f64; 3]; 256]| Ok(Colormap::Listed(t, rev));
        match base {
            "viridis" => listed(&super::luts::VIRIDIS),
            "magma" => g(colorous::MAGMA),
            "inferno" => listed(&super::luts::INFERNO),
            "plasma" => listed(&super::luts::PLASMA),
            "arbre" | "cmyt.arbre" => listed(&super::luts::ARBRE),
            "cividis" => g(colorous::CIVIDIS),
            "turbo" => g(colorous::TURBO),
            // matplotlib's RdBu runs red -> blue; d3's (colorous) runs the same way.
            "RdBu" => g(colorous::RED_BLUE),
            "Spectral" => g(colorous::SPECTRAL),
            "RdYlBu" => g(colorous::RED_YELLOW_BLUE),
            "gist_stern" => seg(GIST_STERN),
            "nipy_spectral" => seg(NIPY),
            "gray" | "grey" => seg(GRAY),
            "hot" => seg(HOT),
            "jet" => seg(JET),
            _ => Err(Error::invalid(format!("unknown colormap '{name}' (known: {})", NAMES.join(", ")))),
        }
    }

    /// RGB at `t` (clipped to [0, 1]), matplotlib's 256-entry lookup.
    pub fn rgb(&self, t: f64) -> [f64; 3] {
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        let idx = ((t * 256.0) as usize).min(255);
        match self {
            Colormap::Listed(t, rev) => t[if *rev { 255 - idx } else { idx }],
            Colormap::Gradient(g, rev) => {
                let i = if *rev { 255 - idx } else { idx };
                let c = g.eval_rational(i, 256);
                [c.r as f64 / 255.0, c.g as f64 / 255.0, c.b as f64 / 255.0]
            }
            Colormap::Segmented(s) => {
                let x = idx as f64 / 255.0;
                [segment(s[0], x), segment(s[1], x), segment(s[2], x)]
            }
        }
    }
}
