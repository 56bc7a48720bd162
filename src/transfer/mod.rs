//! Transfer functions: field value (scaled) -> emission and absorption.
//!
//! [`ColorTransferFunction`] follows yt's: four tables (R, G, B, A) of
//! `nbins` values on `x = linspace(x0, x1, nbins)`, built with `add_layers`,
//! `add_gaussian`, `add_step`, `sample_colormap` and `map_to_colormap`, and
//! looked up with yt's exact rule (see [`ColorTransferFunction::eval`]).
//!
//! The emission of channel c is `table_c(x) * table_A(x)`; the absorption is
//! `table_A(x)` with grey opacity, else each channel absorbs with its own
//! emission (yt's default). [`parse_spec`] reads the `--tf` mini-language.

pub mod colormap;
pub mod johnson;
pub mod multi;
pub mod spec;

use crate::error::{Error, Result};
pub use colormap::Colormap;
pub use spec::{default_tf, TransferFunction};

/// yt's `ColorTransferFunction`.
#[derive(Clone, Debug, PartialEq)]
pub struct ColorTransferFunction {
    pub x_bounds: (f64, f64),
    pub nbins: usize,
    /// Tables R, G, B, A.
    pub tables: [Vec<f64>; 4],
    pub grey_opacity: bool,
    /// How colormap operations place colours over their range (`cscale=`):
    /// linearly in the table's variable (yt), or by its log10.
    pub color_scale: ColorScale,
}

/// Where a colormap operation takes the colour of value `v` over `[a, b]`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ColorScale {
    /// `(v - a) / (b - a)` (yt's).
    #[default]
    Linear,
    /// `(log v - log a) / (log b - log a)`: colours spread evenly over
    /// decades of a field rendered linearly (needs `0 < a < b`; values <= 0
    /// take the first colour).
    Log,
}

impl ColorScale {
    pub fn rel(self, v: f64, a: f64, b: f64) -> f64 {
        match self {
            ColorScale::Linear => (v - a) / (b - a),
            ColorScale::Log if v > 0.0 => (v.log10() - a.log10()) / (b.log10() - a.log10()),
            ColorScale::Log => 0.0,
        }
    }
}

/// What one sample contributes: emission per colour channel and absorption.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sample {
    pub emission: [f64; 3],
    pub alpha: f64,
}

impl ColorTransferFunction {
    pub fn new(x_bounds: (f64, f64), nbins: usize, grey_opacity: bool) -> Result<Self> {
        if !(x_bounds.1 > x_bounds.0) || !x_bounds.0.is_finite() || !x_bounds.1.is_finite() {
            return Err(Error::invalid(format!("transfer function bounds {x_bounds:?} must be finite with lo < hi")));
        }
        if nbins < 2 {
            return Err(Error::invalid("transfer function needs at least 2 bins"));
        }
        Ok(ColorTransferFunction {
            x_bounds,
            nbins,
            tables: std::array::from_fn(|_| vec![0.0; nbins]),
            grey_opacity,
            color_scale: ColorScale::Linear,
        })
    }

    /// Read tables from JSON: `{"x_bounds": [lo, hi], "tables": {"red": [..],
    /// "green": [..], "blue": [..], "alpha": [..]}}`, optionally nested under
    /// `"transfer_function"` (the layout of yt's reference params files; the
    /// bounds may be named `x_bounds_log10`, and the named tables may sit in
    /// `"tables_by_name"` beside a list of field tables, as in
    /// `reference/yt-seed/`).
    pub fn from_json(v: &serde_json::Value, grey_opacity: bool) -> Result<Self> {
        let v = v.get("transfer_function").unwrap_or(v);
        let bad = |m: &str| Error::invalid(format!("transfer-function table: {m}"));
        let xb = v
            .get("x_bounds")
            .or_else(|| v.get("x_bounds_log10"))
            .and_then(|x| x.as_array())
            .ok_or_else(|| bad("missing x_bounds"))?;
        let xb: Vec<f64> = xb.iter().filter_map(|x| x.as_f64()).collect();
        if xb.len() != 2 {
            return Err(bad("x_bounds needs two numbers"));
        }
        let t = v
            .get("tables_by_name")
            .or_else(|| v.get("tables").filter(|t| t.is_object()))
            .ok_or_else(|| bad("missing tables"))?;
        let col = |k: &str| -> Result<Vec<f64>> {
            let a = t.get(k).and_then(|x| x.as_array()).ok_or_else(|| bad(&format!("missing table '{k}'")))?;
            a.iter().map(|x| x.as_f64().ok_or_else(|| bad(&format!("non-number in table '{k}'")))).collect()
        };
        let tables = [col("red")?, col("green")?, col("blue")?, col("alpha")?];
        let n = tables[0].len();
        if n < 2 || tables.iter().any(|t| t.len() != n) {
            return Err(bad("tables must have the same length, at least 2"));
        }
        let mut tf = ColorTransferFunction::new((xb[0], xb[1]), n, grey_opacity)?;
        tf.tables = tables;
        Ok(tf)
    }

    /// [`Self::from_json`] from a file.
    pub fn from_json_file(path: &std::path::Path, grey_opacity: bool) -> Result<Self> {
        // A regular file of sane size (not a FIFO, a device or /dev/zero).
        let io = |m: String| Error::Io { path: path.to_path_buf(), message: m };
        let meta = std::fs::metadata(path).map_err(|e| io(e.to_string()))?;
        if !meta.is_file() {
            return Err(io("transfer-function table: not a regular file".into()));
        }
        if meta.len() > 64 << 20 {
            return Err(io(format!("transfer-function table: {} bytes, above the 64 MiB limit", meta.len())));
        }
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::Io { path: path.to_path_buf(), message: e.to_string() })?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| Error::Io { path: path.to_path_buf(), message: format!("not JSON: {e}") })?;
        Self::from_json(&v, grey_opacity).map_err(|e| Error::Io { path: path.to_path_buf(), message: e.to_string() })
    }

    /// The bin centres `linspace(x0, x1, nbins)`.
    pub fn x(&self) -> Vec<f64> {
        let (a, b) = self.x_bounds;
        let n = self.nbins;
        (0..n).map(|i| a + (b - a) * i as f64 / (n - 1) as f64).collect()
    }

    /// `add_gaussian(location, width, height)`: each table becomes
    /// `max(table, h_c * exp(-(x - location)^2 / width))`.
    pub fn add_gaussian(&mut self, location: f64, width: f64, height: [f64; 4]) {
        let x = self.x();
        for (table, h) in self.tables.iter_mut().zip(height) {
            for (y, &xi) in table.iter_mut().zip(&x) {
                let v = h * (-((xi - location).powi(2)) / width).exp();
                *y = y.max(v).max(0.0);
            }
        }
    }

    /// `add_step(start, stop, value)`: `max(table, value_c)` where start <= x <= stop.
    pub fn add_step(&mut self, start: f64, stop: f64, value: [f64; 4]) {
        let x = self.x();
        for (table, val) in self.tables.iter_mut().zip(value) {
            for (y, &xi) in table.iter_mut().zip(&x) {
                let v = if xi >= start && xi <= stop { val } else { 0.0 };
                *y = y.max(v).max(0.0);
            }
        }
    }

    /// `sample_colormap(v, w, alpha, colormap, col_bounds)`: a Gaussian of the
    /// colormap's colour at `v` (relative to `col_bounds`, default the TF
    /// bounds) as matplotlib gives it (`cmap(rel)`: outside [0, 1] the
    /// under/over colour, NaN the bad one), of height `alpha`, or the
    /// colour's own alpha when `None` (yt's `alpha=None`).
    pub fn sample_colormap(
        &mut self,
        v: f64,
        w: f64,
        alpha: Option<f64>,
        cmap: &Colormap,
        col_bounds: Option<(f64, f64)>,
    ) {
        let (a, b) = col_bounds.unwrap_or(self.x_bounds);
        let c = cmap.rgba(self.color_scale.rel(v, a, b));
        self.add_gaussian(v, w, [c[0], c[1], c[2], alpha.unwrap_or(c[3])]);
    }

    /// `add_layers(N, w, mi, ma, alpha, colormap, col_bounds)` with yt's defaults:
    /// `mi`/`ma` a tenth of a layer inside the colour bounds (`col_bounds`,
    /// else the TF's), `w = max(0.001 (ma - mi) / N, 1 / nbins)`, alpha
    /// `logspace(-3, 0, N)` (ones with grey opacity), centres numpy's
    /// `mgrid[mi:ma:N*1j]`.
    #[allow(clippy::too_many_arguments)]
    pub fn add_layers(
        &mut self,
        n: usize,
        w: Option<f64>,
        mi: Option<f64>,
        ma: Option<f64>,
        alpha: Option<Vec<f64>>,
        cmap: &Colormap,
        col_bounds: Option<(f64, f64)>,
    ) -> Result<()> {
        if n == 0 {
            return Err(Error::invalid("add_layers needs at least one layer"));
        }
        // yt's defaults: a tenth of a layer inside the colour bounds (the
        // TF's without col_bounds), w = max(0.001 (ma - mi) / N, 1 / nbins).
        let (lo, hi) = col_bounds.unwrap_or(self.x_bounds);
        let dist = hi - lo;
        let mi = mi.unwrap_or(lo + dist / (10.0 * n as f64));
        let ma = ma.unwrap_or(hi - dist / (10.0 * n as f64));
        let w = w.unwrap_or_else(|| (0.001 * (ma - mi) / n as f64).max(1.0 / self.nbins as f64));
        let alpha = match alpha {
            Some(a) => {
                if a.len() != n {
                    return Err(Error::invalid(format!("add_layers: {} alpha values for {n} layers", a.len())));
                }
                a
            }
            None if self.grey_opacity => vec![1.0; n],
            None => logspace(-3.0, 0.0, n),
        };
        // numpy's mgrid[mi:ma:N*1j]: k * ((ma - mi) / (N - 1)) + mi.
        let step = if n == 1 { 1.0 } else { (ma - mi) / (n - 1) as f64 };
        for (k, a) in alpha.iter().enumerate() {
            let v = k as f64 * step + mi;
            self.sample_colormap(v, w, Some(*a), cmap, col_bounds);
        }
        Ok(())
    }

    /// `map_to_colormap(mi, ma, scale, colormap)`: replace the bins between
    /// `mi` and `ma` by the colormap at numpy's `linspace(0, 1, n)` (`k * (1 /
    /// (n - 1))`, the last exactly 1), alpha = `scale` x the colour's alpha.
    pub fn map_to_colormap(&mut self, mi: f64, ma: f64, scale: f64, cmap: &Colormap) {
        let (x0, x1) = self.x_bounds;
        let nb = self.nbins as f64;
        let rel0 = ((nb * (mi - x0) / (x1 - x0)) as i64).max(0) as usize;
        let rel1 = ((nb * (ma - x0) / (x1 - x0)) as i64).min(self.nbins as i64 - 1) as usize + 1;
        if rel1 <= rel0 {
            return;
        }
        let n = rel1 - rel0;
        let x = self.x();
        for (k, i) in (rel0..rel1).enumerate() {
            let t = match self.color_scale {
                ColorScale::Linear => {
                    if n == 1 {
                        0.0
                    } else if k == n - 1 {
                        1.0
                    } else {
                        k as f64 * (1.0 / (n - 1) as f64)
                    }
                }
                ColorScale::Log => self.color_scale.rel(x[i], x[rel0], x[rel1 - 1]),
            };
            let c = cmap.rgba(t);
            self.tables[0][i] = c[0];
            self.tables[1][i] = c[1];
            self.tables[2][i] = c[2];
            self.tables[3][i] = scale * c[3];
        }
    }

    /// One table at `x` with yt's rule: 0 unless `x0 < x < x1` strictly and `x`
    /// is a normal float; `bin = int((x - x0) / dbin)` with `dbin = (x1 - x0)/(nbins - 1)`,
    /// clipped to `[0, nbins - 2]`; linear within the bin.
    #[inline]
    pub fn eval_table(&self, c: usize, x: f64) -> f64 {
        let (x0, x1) = self.x_bounds;
        if !(x0 < x && x < x1 && x.is_normal()) {
            return 0.0;
        }
        let dbin = (x1 - x0) / (self.nbins - 1) as f64;
        let idbin = 1.0 / dbin;
        let b = (((x - x0) * idbin) as i64).clamp(0, self.nbins as i64 - 2) as usize;
        let t = &self.tables[c];
        t[b] + (x - (x0 + b as f64 * dbin)) * ((t[b + 1] - t[b]) * idbin)
    }

    /// Emission and absorption at `x`.
    pub fn eval(&self, x: f64) -> Sample {
        let a = self.eval_table(3, x);
        Sample { emission: [self.eval_table(0, x) * a, self.eval_table(1, x) * a, self.eval_table(2, x) * a], alpha: a }
    }

    /// A lookup table for the ray caster (see [`TfLookup`]).
    pub fn lookup(&self) -> TfLookup {
        let (x0, x1) = self.x_bounds;
        let dbin = (x1 - x0) / (self.nbins - 1) as f64;
        let idbin = 1.0 / dbin;
        // The kernel's rows (see [`KernelRow`]): row 0 and row nbins are
        // zero (values below and above the table), row b + 1 is bin b.
        let mut rows = vec![KernelRow([0.0; 12]); self.nbins + 1];
        let mut support: Option<(usize, usize)> = None;
        let mut max_rgb = 0.0f64;
        for b in 0..self.nbins - 1 {
            let y = |c: usize| self.tables[c][b];
            let s = |c: usize| self.tables[c][b + 1] - self.tables[c][b];
            let r = &mut rows[b + 1].0;
            for c in 0..3 {
                r[c] = y(c) * y(3);
                r[4 + c] = y(c) * s(3) + s(c) * y(3);
                r[8 + c] = s(c) * s(3);
            }
            r[3] = y(3);
            r[7] = s(3);
            if y(3) != 0.0 || self.tables[3][b + 1] != 0.0 {
                support = Some(support.map_or((b, b), |(lo, _)| (lo, b)));
            }
            for c in 0..3 {
                max_rgb = max_rgb.max(y(c).abs()).max(self.tables[c][b + 1].abs());
            }
        }
        // Values in the support's bins can have emission or absorption;
        // padded so that rounding in the interpolant never matters.
        let support = support.map(|(lo, hi)| {
            let pad = 1e-9 * (x0.abs().max(x1.abs()) + dbin);
            ((x0 + lo as f64 * dbin).max(x0) - pad, (x0 + (hi + 1) as f64 * dbin).min(x1) + pad)
        });
        TfLookup { x0, x1, idbin, nbins: self.nbins, grey: self.grey_opacity, rows, support, max_rgb }
    }
}

/// One transfer-function bin as the sampling kernel reads it: the emission
/// (R, G, B) and absorption lanes as quadratics `q0 + w q1 + w^2 q2` in the
/// position `w` in [0, 1) inside the bin (`emission = colour * alpha`, both
/// linear in the bin). 96 bytes, aligned to 32.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
pub struct KernelRow(pub [f64; 12]);

impl KernelRow {
    /// Emission (R, G, B) and absorption at position `w` in the bin.
    #[inline(always)]
    pub fn eval(&self, w: f64) -> [f64; 4] {
        let r = &self.0;
        std::array::from_fn(|c| (r[8 + c] * w + r[4 + c]) * w + r[c])
    }
}

/// The kernel's row and the position in it for bin coordinate
/// `x = v / dbin + 1 - x0 / dbin`: at or below `x0` (and NaN, and `zero`:
/// a zero or subnormal value where zero lies inside the table) row 0, at
/// or above `x1` row `top` (= nbins), both zero.
#[inline(always)]
pub(crate) fn kernel_bin(x: f64, zero: bool, top: f64) -> (f64, f64) {
    let x = if x > 1.0 && !zero { x } else { 0.0 };
    let x = if x < top { x } else { top };
    let f = x.floor();
    (f, x - f)
}

/// The tables laid out for the sampling kernel: per bin one row of
/// quadratics ([`KernelRow`]), found without a branch. Computes what
/// [`ColorTransferFunction::eval`] does, to rounding.
#[derive(Clone, Debug)]
pub struct TfLookup {
    pub(crate) x0: f64,
    pub(crate) x1: f64,
    pub(crate) idbin: f64,
    pub(crate) nbins: usize,
    pub grey: bool,
    /// The kernel's table: `nbins + 1` rows, zero at both ends.
    pub(crate) rows: Vec<KernelRow>,
    /// The values whose samples can emit or absorb (padded), `None` when
    /// the whole table is zero: a cell whose corner values all lie outside
    /// is skipped, which leaves the ray exactly as sampling it would.
    pub support: Option<(f64, f64)>,
    /// The largest colour-table value (bounds what a ray behind an almost
    /// opaque point can still gather, for early termination).
    pub max_rgb: f64,
}

impl TfLookup {
    /// Emission (R, G, B) and absorption at value `v` as the kernel finds
    /// them (its bin coordinate, clamp and row), zero outside the table
    /// and, where zero lies inside it, at zero and subnormal values (yt's
    /// `isnormal` test): for tests of the table against
    /// [`ColorTransferFunction::eval`].
    pub fn kernel_eval(&self, v: f64) -> [f64; 4] {
        let zero = self.x0 < 0.0 && 0.0 < self.x1 && v.abs() < f64::MIN_POSITIVE;
        let x = v * self.idbin + (1.0 - self.x0 * self.idbin);
        let (f, w) = kernel_bin(x, zero, self.nbins as f64);
        self.rows[f as usize].eval(w)
    }
}

/// numpy's `logspace(a, b, n)`: `10 ** linspace(a, b, n)`, whose points are
/// `k * ((b - a) / (n - 1)) + a` and the last exactly `b`.
pub(crate) fn logspace(a: f64, b: f64, n: usize) -> Vec<f64> {
    if n == 1 {
        return vec![10f64.powf(a)];
    }
    let step = (b - a) / (n - 1) as f64;
    (0..n).map(|k| 10f64.powf(if k == n - 1 { b } else { k as f64 * step + a })).collect()
}

/// Parse a `--tf` specification into a transfer function over `bounds`.
///
/// Operations are separated by `;`, each `NAME key=value ...`:
/// * `layers n=8 [w=0.01] [mi=..] [ma=..] [alpha=a1/a2/..] [cmap=NAME] [col_lo=.. col_hi=..]`
///   (any name of [`colormap::names`], default yt's `gist_stern`; quoted when it has spaces)
/// * `gaussian x=.. w=.. rgba=r/g/b/a`
/// * `step lo=.. hi=.. rgba=r/g/b/a`
/// * `colormap lo=.. hi=.. [scale=1] [cmap=..]` (yt's `map_to_colormap`)
/// * `sample v=.. w=.. [alpha=..] [cmap=..] [col_lo=.. col_hi=..]` (yt's `sample_colormap`)
/// * `table file=PATH.json`: tables and bounds from a file (see [`ColorTransferFunction::from_json`])
/// * `nbins N` may appear first (default 256).
pub fn parse_spec(spec: &str, bounds: (f64, f64), grey_opacity: bool) -> Result<ColorTransferFunction> {
    use crate::budget::{MAX_TF_BINS, MAX_TF_LAYERS};
    let mut nbins = 256;
    let ops: Vec<&str> = spec.split(';').map(str::trim).filter(|s| !s.is_empty()).collect();
    if ops.is_empty() {
        return Err(Error::invalid("empty --tf specification"));
    }
    let count = |op: &str, v: &str, lo: usize, hi: usize, what: &str| -> Result<usize> {
        let n: f64 = v.parse().map_err(|_| Error::invalid(format!("--tf: {what}={v} is not a number in '{op}'")))?;
        if !(n.fract() == 0.0 && n >= lo as f64 && n <= hi as f64) {
            return Err(Error::invalid(format!("--tf: {what}={v} in '{op}' must be a whole number from {lo} to {hi}")));
        }
        Ok(n as usize)
    };
    let mut seen_nbins = false;
    for op in &ops {
        if let Some(n) = op.strip_prefix("nbins") {
            if seen_nbins {
                return Err(Error::invalid(format!("--tf: nbins given twice ('{op}')")));
            }
            seen_nbins = true;
            let v = n.trim().trim_start_matches('=').trim();
            nbins = count(op, v, 2, MAX_TF_BINS, "nbins")?;
        }
    }
    let mut tf = ColorTransferFunction::new(bounds, nbins, grey_opacity)?;
    for op in ops {
        if let Some(rest) = op.strip_prefix("table") {
            let path = rest
                .trim()
                .strip_prefix("file=")
                .ok_or_else(|| Error::invalid(format!("--tf: expected 'table file=PATH', got '{op}'")))?;
            tf = ColorTransferFunction::from_json_file(std::path::Path::new(path), grey_opacity)?;
            continue;
        }
        let words = op_words(op)?;
        let mut words = words.iter().map(String::as_str);
        let name = words.next().unwrap_or("");
        if name.starts_with("nbins") {
            continue;
        }
        let allowed: &[&str] = match name {
            "layers" => &["n", "w", "mi", "ma", "alpha", "cmap", "col_lo", "col_hi", "cscale"],
            "gaussian" => &["x", "w", "rgba"],
            "step" => &["lo", "hi", "rgba"],
            "colormap" => &["lo", "hi", "scale", "cmap", "cscale"],
            "sample" => &["v", "w", "alpha", "cmap", "col_lo", "col_hi", "cscale"],
            _ => {
                return Err(Error::invalid(format!(
                    "--tf: unknown operation '{name}' (layers, gaussian, step, colormap, sample, table, nbins)"
                )))
            }
        };
        let mut kv = std::collections::HashMap::new();
        for w in words {
            let (k, v) = w
                .split_once('=')
                .ok_or_else(|| Error::invalid(format!("--tf: expected key=value, got '{w}' in '{op}'")))?;
            if !allowed.contains(&k) {
                return Err(Error::invalid(format!(
                    "--tf: unknown key '{k}' for {name} in '{op}' (keys: {})",
                    allowed.join(", ")
                )));
            }
            if kv.insert(k.to_string(), v.to_string()).is_some() {
                return Err(Error::invalid(format!("--tf: key '{k}' given twice in '{op}'")));
            }
        }
        let finite = |k: &str, v: &str| -> Result<f64> {
            let x = v.parse::<f64>().map_err(|_| Error::invalid(format!("--tf: {k}={v} is not a number in '{op}'")))?;
            if !x.is_finite() {
                return Err(Error::invalid(format!("--tf: {k}={v} in '{op}' must be a finite number")));
            }
            Ok(x)
        };
        let num = |k: &str| -> Result<Option<f64>> { kv.get(k).map(|v| finite(k, v)).transpose() };
        let need =
            |k: &str| -> Result<f64> { num(k)?.ok_or_else(|| Error::invalid(format!("--tf: '{op}' needs {k}="))) };
        let positive = |k: &str, x: Option<f64>| -> Result<Option<f64>> {
            match x {
                Some(v) if !(v > 0.0) => Err(Error::invalid(format!("--tf: {k}={v} in '{op}' must be positive"))),
                _ => Ok(x),
            }
        };
        let list = |k: &str| -> Result<Option<Vec<f64>>> {
            kv.get(k)
                .map(|v| {
                    v.split('/')
                        .map(|x| {
                            let y = finite(k, x)?;
                            if y < 0.0 {
                                return Err(Error::invalid(format!("--tf: {k}={v} in '{op}' must not be negative")));
                            }
                            Ok(y)
                        })
                        .collect()
                })
                .transpose()
        };
        let rgba = |k: &str| -> Result<[f64; 4]> {
            let v = list(k)?.ok_or_else(|| Error::invalid(format!("--tf: '{op}' needs {k}=r/g/b/a")))?;
            if v.len() != 4 {
                return Err(Error::invalid(format!("--tf: {k} needs 4 values in '{op}'")));
            }
            Ok([v[0], v[1], v[2], v[3]])
        };
        let ordered = |lo: f64, hi: f64| -> Result<()> {
            if !(hi > lo) {
                return Err(Error::invalid(format!("--tf: lo={lo} must be below hi={hi} in '{op}'")));
            }
            Ok(())
        };
        let cmap = Colormap::by_name(kv.get("cmap").map(String::as_str).unwrap_or("gist_stern")).map_err(|e| {
            Error::invalid(format!("--tf: cmap= in '{op}': {}", e.to_string().trim_start_matches("invalid setting: ")))
        })?;
        tf.color_scale = match kv.get("cscale").map(String::as_str) {
            None | Some("linear") => ColorScale::Linear,
            Some("log") => ColorScale::Log,
            Some(v) => return Err(Error::invalid(format!("--tf: cscale={v} in '{op}': expected linear or log"))),
        };
        if tf.color_scale == ColorScale::Log {
            let (a, b) = match (num("col_lo")?, num("col_hi")?, name) {
                (Some(a), Some(b), _) => (a, b),
                (_, _, "colormap") => (need("lo")?, need("hi")?),
                _ => tf.x_bounds,
            };
            if !(a > 0.0 && b > a) {
                return Err(Error::invalid(format!(
                    "--tf: cscale=log in '{op}' needs a colour range of positive values (it is {a}..{b}); give col_lo=/col_hi= or render linearly"
                )));
            }
        }
        match name {
            "layers" => {
                let n = count(
                    op,
                    kv.get("n").ok_or_else(|| Error::invalid(format!("--tf: '{op}' needs n=")))?,
                    1,
                    MAX_TF_LAYERS,
                    "n",
                )?;
                let col = match (num("col_lo")?, num("col_hi")?) {
                    (Some(a), Some(b)) => Some((a, b)),
                    _ => None,
                };
                let alpha = list("alpha")?;
                if let Some(a) = &alpha {
                    if a.len() != n {
                        return Err(Error::invalid(format!("--tf: alpha has {} values for n={n} in '{op}'", a.len())));
                    }
                }
                tf.add_layers(n, positive("w", num("w")?)?, num("mi")?, num("ma")?, alpha, &cmap, col)?;
            }
            "gaussian" => tf.add_gaussian(need("x")?, positive("w", Some(need("w")?))?.unwrap(), rgba("rgba")?),
            "step" => {
                let (lo, hi) = (need("lo")?, need("hi")?);
                ordered(lo, hi)?;
                tf.add_step(lo, hi, rgba("rgba")?)
            }
            "colormap" => {
                let (lo, hi) = (need("lo")?, need("hi")?);
                ordered(lo, hi)?;
                tf.map_to_colormap(lo, hi, num("scale")?.unwrap_or(1.0), &cmap)
            }
            "sample" => {
                let col = match (num("col_lo")?, num("col_hi")?) {
                    (Some(a), Some(b)) => {
                        ordered(a, b)?;
                        Some((a, b))
                    }
                    (None, None) => None,
                    _ => return Err(Error::invalid(format!("--tf: '{op}' needs both col_lo= and col_hi="))),
                };
                let alpha = match num("alpha")? {
                    Some(a) if a < 0.0 => {
                        return Err(Error::invalid(format!("--tf: alpha={a} in '{op}' must not be negative")))
                    }
                    // alpha omitted: the colour's own alpha (yt's alpha=None).
                    a => a,
                };
                tf.sample_colormap(need("v")?, positive("w", Some(need("w")?))?.unwrap(), alpha, &cmap, col)
            }
            _ => unreachable!(),
        }
    }
    tf.color_scale = ColorScale::Linear;
    for (c, t) in tf.tables.iter().enumerate() {
        let name = ["red", "green", "blue", "alpha"][c];
        if let Some(v) = t.iter().find(|v| !v.is_finite() || v.abs() > 1e30) {
            return Err(Error::invalid(format!(
                "transfer function: table '{name}' holds {v:e}, beyond the supported range of +-1e30"
            )));
        }
        if let Some(v) = t.iter().find(|v| **v < 0.0) {
            return Err(Error::invalid(format!(
                "transfer function: table '{name}' holds {v:e}: emission and absorption must not be negative"
            )));
        }
    }
    Ok(tf)
}

/// The words of one `--tf` operation: split at whitespace, except inside
/// `'...'` or `"..."` (the quotes dropped), so that a colormap name with
/// spaces can be given: `cmap='Rainbow + white'`.
fn op_words(op: &str) -> Result<Vec<String>> {
    let (mut words, mut word, mut open, mut quote) = (Vec::new(), String::new(), false, None);
    for ch in op.chars() {
        match quote {
            Some(q) if ch == q => quote = None,
            Some(_) => word.push(ch),
            None if ch == '\'' || ch == '"' => {
                quote = Some(ch);
                open = true;
            }
            None if ch.is_whitespace() => {
                if open {
                    words.push(std::mem::take(&mut word));
                    open = false;
                }
            }
            None => {
                word.push(ch);
                open = true;
            }
        }
    }
    if quote.is_some() {
        return Err(Error::invalid(format!("--tf: a quote is left open in '{op}'")));
    }
    if open {
        words.push(word);
    }
    Ok(words)
}

/// Whether a `--tf` specification asks for the colormap names
/// (`cmap=list` in one of its operations) instead of naming a colormap.
pub fn spec_lists_colormaps(spec: &str) -> bool {
    let list = format!("cmap={}", colormap::LIST);
    spec.split(';').any(|op| op_words(op).is_ok_and(|w| w.contains(&list)))
}

/// The files a `--tf` specification reads (`table file=PATH`).
pub fn spec_files(spec: &str) -> Vec<std::path::PathBuf> {
    spec.split(';')
        .filter_map(|op| {
            let op = op.trim();
            let rest = op.strip_prefix("table").or_else(|| op.strip_prefix("multivariate"))?;
            rest.trim().strip_prefix("file=").map(|p| p.trim().into())
        })
        .collect()
}
