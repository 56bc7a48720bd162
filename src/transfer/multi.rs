//! Transfer functions of several fields: yt's `MultiVariateTransferFunction`
//! (field tables, weight fields, weight tables, channel links) and
//! `PlanckTransferFunction` built on it.
//!
//! A [`MultiVariate`] names its fields ([`FieldRef`]: a field and whether it
//! is log10'd; the same field may appear twice), and holds 1D tables, each a
//! function of one of them. Per sample, with the fields' values `dvs`:
//!
//! 1. table i: `v_i = 0` unless `x0 < dvs[field_i] < x1` and the value is a
//!    normal float (yt's lookup rule, [`FieldTable::eval`]); in range, `v_i`
//!    is the table's value times `dvs[weight_field_i]` if it has a weight
//!    field (no check: a NaN weight makes the sample NaN, as in yt);
//! 2. then, in table order and in place, `v_i *= v[weight_table_i]` (the
//!    current value, so weights chain);
//! 3. channel c (R, G, B, A, and 4, 5) reads `v[channels[c]]` (yt's
//!    `link_channels`; unlinked channels read table 0).
//!
//! Compositing: grey opacity absorbs with channel 3; otherwise each of R, G,
//! B absorbs with its own emission and, when [`MultiVariate::extinction`]
//! is set, also with channel 3 + c (the Planck function's scattering,
//! which yt 4.4.3 never reads).

use super::johnson;
use crate::error::{Error, Result};
use std::path::Path;

/// One field of a multivariate transfer function.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldRef {
    pub name: String,
    /// log10 of the vertex values (a value <= 0 becomes NaN).
    pub log: bool,
}

/// yt's single-channel `TransferFunction` plus its place in a
/// [`MultiVariate`] (`add_field_table(table, field_id, weight_field_id,
/// weight_table_id)`).
#[derive(Clone, Debug, PartialEq)]
pub struct FieldTable {
    pub x_bounds: (f64, f64),
    pub y: Vec<f64>,
    pub field: usize,
    pub weight_field: Option<usize>,
    pub weight_table: Option<usize>,
}

impl FieldTable {
    /// A zero table of `nbins` on `x = linspace(x0, x1, nbins)`.
    pub fn new(x_bounds: (f64, f64), nbins: usize, field: usize) -> Result<Self> {
        if !(x_bounds.1 > x_bounds.0) || !x_bounds.0.is_finite() || !x_bounds.1.is_finite() {
            return Err(Error::invalid(format!("field table bounds {x_bounds:?} must be finite with lo < hi")));
        }
        if !(2..=crate::budget::MAX_TF_BINS).contains(&nbins) {
            return Err(Error::invalid(format!(
                "field table nbins {nbins}: must be from 2 to {}",
                crate::budget::MAX_TF_BINS
            )));
        }
        Ok(FieldTable { x_bounds, y: vec![0.0; nbins], field, weight_field: None, weight_table: None })
    }

    pub fn nbins(&self) -> usize {
        self.y.len()
    }

    /// The bin centres `linspace(x0, x1, nbins)`.
    pub fn x(&self) -> Vec<f64> {
        let (a, b) = self.x_bounds;
        let n = self.nbins();
        (0..n).map(|i| a + (b - a) * i as f64 / (n - 1) as f64).collect()
    }

    /// `add_gaussian(location, width, height)`: `y = max(y, h exp(-(x - l)^2 / w))`, clipped at 0.
    pub fn add_gaussian(&mut self, location: f64, width: f64, height: f64) {
        let xs = self.x();
        for (y, x) in self.y.iter_mut().zip(xs) {
            *y = y.max(height * (-((x - location).powi(2)) / width).exp()).max(0.0);
        }
    }

    /// `add_step(start, stop, value)`: `y = max(y, value)` where `start <= x <= stop`.
    pub fn add_step(&mut self, start: f64, stop: f64, value: f64) {
        let xs = self.x();
        for (y, x) in self.y.iter_mut().zip(xs) {
            let v = if x >= start && x <= stop { value } else { 0.0 };
            *y = y.max(v).max(0.0);
        }
    }

    /// `add_line((x0, y0), (x1, y1))`: the line between the points, 0 outside, `y = max(y, line)`.
    pub fn add_line(&mut self, start: (f64, f64), stop: (f64, f64)) {
        let slope = (stop.1 - start.1) / (stop.0 - start.0);
        let xs = self.x();
        for (y, x) in self.y.iter_mut().zip(xs) {
            let v = if x >= start.0 && x <= stop.0 { slope * (x - start.0) + start.1 } else { 0.0 };
            *y = y.max(v);
        }
    }

    /// The open interval of values whose lookup can be non-zero, `None`
    /// when every lookup gives 0. Outside it [`FieldTable::eval`] gives
    /// `None` or exactly 0: between two zero bin values the interpolant is
    /// `0 + f * 0`. Padded by 1e-9 of the bounds for the rounding of the
    /// bin index and of the sampled values (what empty-space skipping
    /// compares cells' value ranges with).
    pub fn live(&self) -> Option<(f64, f64)> {
        let first = self.y.iter().position(|&y| y != 0.0)?;
        let last = self.y.iter().rposition(|&y| y != 0.0)?;
        let (x0, x1) = self.x_bounds;
        let xs = self.x();
        let lo = if first == 0 { x0 } else { xs[first - 1] };
        let hi = xs.get(last + 1).copied().unwrap_or(x1);
        let pad = 1e-9 * (x0.abs().max(x1.abs()) + (x1 - x0));
        Some((lo - pad, hi + pad))
    }

    /// The table at `x` with yt's rule (as [`super::ColorTransferFunction::eval_table`]):
    /// `None` unless `x0 < x < x1` and `x` is a normal float.
    #[inline]
    pub fn eval(&self, x: f64) -> Option<f64> {
        let (x0, x1) = self.x_bounds;
        if !(x0 < x && x < x1 && x.is_normal()) {
            return None;
        }
        let n = self.y.len();
        let dbin = (x1 - x0) / (n - 1) as f64;
        let idbin = 1.0 / dbin;
        let b = (((x - x0) * idbin) as i64).clamp(0, n as i64 - 2) as usize;
        let t = &self.y;
        Some(t[b] + (x - (x0 + b as f64 * dbin)) * ((t[b + 1] - t[b]) * idbin))
    }
}

/// yt's `MultiVariateTransferFunction`.
#[derive(Clone, Debug, PartialEq)]
pub struct MultiVariate {
    pub fields: Vec<FieldRef>,
    pub tables: Vec<FieldTable>,
    /// Table of each channel: R, G, B, A, 4, 5.
    pub channels: [usize; 6],
    pub grey_opacity: bool,
    /// Not grey: channel 3 + c also absorbs channel c (Planck scattering).
    pub extinction: bool,
    /// Emission only, no absorption (the projection transfer function):
    /// each channel integrates its value along the ray; values may be
    /// negative.
    pub emission_only: bool,
}

/// How a Planck function's scattering acts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scattering {
    /// Channel c is attenuated by `anorm lambda_c^-4 / max lambda^-4 * density`
    /// as well as by its own emission (the default).
    Extinction,
    /// No effect: yt 4.4.3 builds the tables but never reads them.
    None,
}

impl MultiVariate {
    /// Check the indices and the values of every table.
    pub fn validate(&self) -> Result<()> {
        let nf = self.fields.len();
        let nt = self.tables.len();
        if nf == 0 || nt == 0 {
            return Err(Error::invalid("multivariate transfer function: needs at least one field and one table"));
        }
        for (i, t) in self.tables.iter().enumerate() {
            if t.field >= nf {
                return Err(Error::invalid(format!("table {i}: field {} of {nf} fields (0 to {})", t.field, nf - 1)));
            }
            if let Some(w) = t.weight_field {
                if w >= nf {
                    return Err(Error::invalid(format!("table {i}: weight_field {w} of {nf} fields")));
                }
            }
            if let Some(w) = t.weight_table {
                if w >= nt {
                    return Err(Error::invalid(format!("table {i}: weight_table {w} of {nt} tables")));
                }
            }
            if let Some(v) = t.y.iter().find(|v| !v.is_finite() || (**v < 0.0 && !self.emission_only) || v.abs() > 1e30)
            {
                return Err(Error::invalid(format!(
                    "table {i}: holds {v:e}; values must be finite, not negative and at most 1e30"
                )));
            }
        }
        if let Some(c) = self.channels.iter().find(|&&c| c >= nt) {
            return Err(Error::invalid(format!("a channel is linked to table {c} of {nt}")));
        }
        Ok(())
    }

    /// The six channel values at a sample whose fields have values `dvs`;
    /// `v` is scratch space of the tables' length.
    #[inline]
    pub fn eval(&self, dvs: &[f64], v: &mut [f64], out: &mut [f64; 6]) {
        for (i, t) in self.tables.iter().enumerate() {
            v[i] = match t.eval(dvs[t.field]) {
                None => 0.0,
                Some(y) => match t.weight_field {
                    Some(w) => y * dvs[w],
                    None => y,
                },
            };
        }
        for (i, t) in self.tables.iter().enumerate() {
            if let Some(w) = t.weight_table {
                v[i] *= v[w];
            }
        }
        for c in 0..6 {
            out[c] = v[self.channels[c]];
        }
    }

    /// A colour transfer function as yt reads it: tables R, G, B, A on
    /// `field`, R, G and B weighted by table A, channels (0, 1, 2, 3, 0, 0).
    pub fn from_color(tf: &super::ColorTransferFunction, field: &str, log: bool) -> MultiVariate {
        let tables = (0..4)
            .map(|c| FieldTable {
                x_bounds: tf.x_bounds,
                y: tf.tables[c].clone(),
                field: 0,
                weight_field: None,
                weight_table: (c < 3).then_some(3),
            })
            .collect();
        MultiVariate {
            fields: vec![FieldRef { name: field.to_string(), log }],
            tables,
            channels: [0, 1, 2, 3, 0, 0],
            grey_opacity: tf.grey_opacity,
            extinction: false,
            emission_only: false,
        }
    }

    /// The distinct fields' names, in first-use order.
    pub fn field_names(&self) -> Vec<String> {
        let mut v: Vec<String> = Vec::new();
        for f in &self.fields {
            if !v.contains(&f.name) {
                v.push(f.name.clone());
            }
        }
        v
    }

    /// yt's `PlanckTransferFunction(T_bounds, rho_bounds, red, green, blue,
    /// anorm)` over the fields temperature (log10) and density (linear):
    /// tables 0-2 the black body of 10^x K through the filters, each bin
    /// divided by its brightest channel, weighted by density; tables 3-5
    /// the scattering `anorm Lchar_c^-4 / max Lchar^-4` on `rho_bounds`,
    /// weighted by density.
    pub fn planck(
        temperature: &str,
        density: &str,
        t_bounds: (f64, f64),
        rho_bounds: (f64, f64),
        filters: [&str; 3],
        anorm: f64,
        scattering: Scattering,
    ) -> Result<MultiVariate> {
        let f: Vec<&johnson::Filter> = filters
            .iter()
            .map(|n| {
                johnson::by_name(n)
                    .ok_or_else(|| Error::invalid(format!("--tf planck: unknown filter '{n}' (U, B, V, R, I)")))
            })
            .collect::<Result<_>>()?;
        if !(anorm >= 0.0 && anorm.is_finite()) {
            return Err(Error::invalid(format!("--tf planck: anorm={anorm} must be a finite number >= 0")));
        }
        let raw = planck_raw_tables(t_bounds, [f[0], f[1], f[2]]);
        let mut tables = Vec::new();
        for (c, r) in raw.iter().enumerate() {
            let mut t = FieldTable::new(t_bounds, PLANCK_BINS, 0)?;
            for i in 0..PLANCK_BINS {
                let m = raw[0][i].max(raw[1][i]).max(raw[2][i]);
                if !(m > 0.0 && m.is_finite()) {
                    let x = t.x()[i];
                    return Err(Error::invalid(format!(
                        "--tf planck: at log10 T = {x} no filter receives any black-body light in double precision: raise T_bounds above about 1.4"
                    )));
                }
                t.y[i] = r[i] / m;
            }
            t.weight_field = Some(1);
            let _ = c;
            tables.push(t);
        }
        let inv4: Vec<f64> = f.iter().map(|f| f.lchar.powi(-4)).collect();
        let m = inv4.iter().cloned().fold(0.0f64, f64::max);
        for w in &inv4 {
            let mut t = FieldTable::new(rho_bounds, PLANCK_BINS, 1)?;
            t.y.iter_mut().for_each(|y| *y = w / m * anorm);
            t.weight_field = Some(1);
            tables.push(t);
        }
        let mv = MultiVariate {
            fields: vec![
                FieldRef { name: temperature.to_string(), log: true },
                FieldRef { name: density.to_string(), log: false },
            ],
            tables,
            channels: [0, 1, 2, 3, 4, 5],
            grey_opacity: false,
            extinction: scattering == Scattering::Extinction,
            emission_only: false,
        };
        mv.validate()?;
        Ok(mv)
    }

    /// Read a multivariate transfer function from a TOML file
    /// (docs/transfer-functions.md):
    ///
    /// ```toml
    /// grey_opacity = true
    /// fields = [{ field = "Density", log = true }, { field = "Temperature", log = true }]
    /// channels = [1, 2, 3, 0, 0, 0]     # table per channel R, G, B, A, 4, 5
    /// [[table]]
    /// field = 0
    /// bounds = [-1.5, 3.5]
    /// nbins = 128
    /// ops = "gaussian x=1.2 w=0.5 h=20; step lo=2.2 hi=3.4 h=50; line x0=.. y0=.. x1=.. y1=.."
    /// # or y = [...] (nbins values)
    /// weight_field = 2                  # optional
    /// weight_table = 0                  # optional
    /// ```
    pub fn from_toml_file(path: &Path) -> Result<MultiVariate> {
        let bad = |m: String| Error::Io { path: path.to_path_buf(), message: m };
        let meta = std::fs::metadata(path).map_err(|e| bad(format!("cannot read: {e}")))?;
        if !meta.is_file() || meta.len() > 64 << 20 {
            return Err(bad("not a regular file of at most 64 MiB".into()));
        }
        let text = std::fs::read_to_string(path).map_err(|e| bad(format!("cannot read: {e}")))?;
        Self::from_toml(&text).map_err(|e| bad(e.to_string()))
    }

    /// [`MultiVariate::from_toml_file`] from text.
    pub fn from_toml(text: &str) -> Result<MultiVariate> {
        let doc: toml::Table =
            text.parse().map_err(|e: toml::de::Error| Error::invalid(format!("not TOML: {}", e.message())))?;
        let bad = |m: String| Error::invalid(m);
        for k in doc.keys() {
            if !["grey_opacity", "fields", "channels", "table"].contains(&k.as_str()) {
                return Err(bad(format!("unknown key '{k}' (grey_opacity, fields, channels, [[table]])")));
            }
        }
        let grey_opacity = match doc.get("grey_opacity") {
            None => false,
            Some(v) => v.as_bool().ok_or_else(|| bad("grey_opacity must be true or false".into()))?,
        };
        let fields_v = doc.get("fields").and_then(|v| v.as_array()).ok_or_else(|| {
            bad("'fields' must list the fields: fields = [{ field = \"Density\", log = true }, ...]".into())
        })?;
        let mut fields = Vec::new();
        for (i, f) in fields_v.iter().enumerate() {
            let t = f
                .as_table()
                .ok_or_else(|| bad(format!("fields[{i}] must be {{ field = \"NAME\", log = true|false }}")))?;
            for k in t.keys() {
                if !["field", "log"].contains(&k.as_str()) {
                    return Err(bad(format!("fields[{i}]: unknown key '{k}' (field, log)")));
                }
            }
            let name = t
                .get("field")
                .and_then(|v| v.as_str())
                .ok_or_else(|| bad(format!("fields[{i}] needs field = \"NAME\"")))?;
            let log = match t.get("log") {
                None => false,
                Some(v) => v.as_bool().ok_or_else(|| bad(format!("fields[{i}]: log must be true or false")))?,
            };
            fields.push(FieldRef { name: name.to_string(), log });
        }
        let tables_v = doc.get("table").and_then(|v| v.as_array()).ok_or_else(|| bad("no [[table]]".into()))?;
        let mut tables = Vec::new();
        for (i, tv) in tables_v.iter().enumerate() {
            let t = tv.as_table().ok_or_else(|| bad(format!("table {i} must be a table")))?;
            let what = |m: &str| bad(format!("table {i}: {m}"));
            for k in t.keys() {
                if !["field", "bounds", "nbins", "ops", "y", "weight_field", "weight_table"].contains(&k.as_str()) {
                    return Err(what(&format!(
                        "unknown key '{k}' (field, bounds, nbins, ops, y, weight_field, weight_table)"
                    )));
                }
            }
            let index = |k: &str| -> Result<Option<usize>> {
                match t.get(k) {
                    None => Ok(None),
                    Some(v) => match v.as_integer() {
                        Some(n) if n >= 0 => Ok(Some(n as usize)),
                        Some(-1) => Ok(None),
                        _ => Err(what(&format!("{k} must be an index (0, 1, ..; -1 for none)"))),
                    },
                }
            };
            if t.contains_key("y") && t.contains_key("ops") {
                return Err(what("has both y (the table's values) and ops (operations that make them): give one"));
            }
            let field = index("field")?.ok_or_else(|| what("needs field = INDEX into fields"))?;
            let num = |v: &toml::Value| v.as_float().or_else(|| v.as_integer().map(|n| n as f64));
            let b = t
                .get("bounds")
                .and_then(|v| v.as_array())
                .filter(|a| a.len() == 2)
                .and_then(|a| Some((num(&a[0])?, num(&a[1])?)))
                .ok_or_else(|| what("needs bounds = [LO, HI]"))?;
            let y: Option<Vec<f64>> = match t.get("y") {
                None => None,
                Some(v) => Some(
                    v.as_array()
                        .ok_or_else(|| what("y must be a list of numbers"))?
                        .iter()
                        .map(|x| num(x).ok_or_else(|| what("y must be a list of numbers")))
                        .collect::<Result<_>>()?,
                ),
            };
            let nbins = match (t.get("nbins"), &y) {
                (Some(v), _) => {
                    v.as_integer().filter(|&n| n >= 2).ok_or_else(|| what("nbins must be a whole number >= 2"))?
                        as usize
                }
                (None, Some(y)) => y.len(),
                (None, None) => 256,
            };
            let mut ft = FieldTable::new(b, nbins, field).map_err(|e| what(&e.to_string()))?;
            if let Some(y) = y {
                if y.len() != nbins {
                    return Err(what(&format!("y has {} values for nbins = {nbins}", y.len())));
                }
                ft.y = y;
            }
            if let Some(ops) = t.get("ops") {
                let ops = ops.as_str().ok_or_else(|| what("ops must be a string"))?;
                apply_ops(&mut ft, ops).map_err(|e| what(&e.to_string()))?;
            }
            ft.weight_field = index("weight_field")?;
            ft.weight_table = index("weight_table")?;
            tables.push(ft);
        }
        let channels = match doc.get("channels") {
            None => [0; 6],
            Some(v) => {
                let a = v
                    .as_array()
                    .filter(|a| a.len() == 6)
                    .ok_or_else(|| bad("channels must list 6 table indices (R, G, B, A, 4, 5)".into()))?;
                let mut c = [0usize; 6];
                for (k, x) in a.iter().enumerate() {
                    c[k] = x
                        .as_integer()
                        .filter(|&n| n >= 0)
                        .ok_or_else(|| bad("channels must be table indices".into()))?
                        as usize;
                }
                c
            }
        };
        let mv = MultiVariate { fields, tables, channels, grey_opacity, extinction: false, emission_only: false };
        mv.validate()?;
        Ok(mv)
    }
}

/// `--tf "planck T=FIELD rho=FIELD [T_bounds=LO,HI] [rho_bounds=LO,HI]
/// [filters=R/V/B] [anorm=1e6] [scattering=extinction|none]"`.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanckSpec {
    pub temperature: String,
    pub density: String,
    /// log10 K; `None`: the data's range.
    pub t_bounds: Option<(f64, f64)>,
    /// Density (linear); `None`: the data's range.
    pub rho_bounds: Option<(f64, f64)>,
    pub filters: [String; 3],
    pub anorm: f64,
    pub scattering: Scattering,
    /// The spec names its fields (`T=` or `rho=`), so `--field` does not.
    pub fields_named: bool,
}

impl PlanckSpec {
    /// `None` if `spec` is not a Planck specification.
    pub fn parse(spec: &str) -> Option<Result<PlanckSpec>> {
        let rest = spec.trim().strip_prefix("planck")?;
        if !(rest.is_empty() || rest.starts_with(char::is_whitespace)) {
            return None;
        }
        Some(Self::parse_keys(rest))
    }

    fn parse_keys(rest: &str) -> Result<PlanckSpec> {
        let bad = |m: String| Error::invalid(format!("--tf planck: {m}"));
        let mut p = PlanckSpec {
            temperature: "Temperature".into(),
            density: "Density".into(),
            t_bounds: None,
            rho_bounds: None,
            filters: ["R".into(), "V".into(), "B".into()],
            anorm: 1e6,
            scattering: Scattering::Extinction,
            fields_named: false,
        };
        let pair = |k: &str, v: &str| -> Result<(f64, f64)> {
            let xs: Vec<f64> = v
                .split(',')
                .map(|x| x.trim().parse::<f64>())
                .collect::<std::result::Result<_, _>>()
                .map_err(|_| bad(format!("{k}={v}: expected LO,HI")))?;
            match xs[..] {
                [a, b] if a.is_finite() && b.is_finite() && b > a => Ok((a, b)),
                _ => Err(bad(format!("{k}={v}: expected finite LO,HI with LO < HI"))),
            }
        };
        let mut seen = Vec::new();
        for w in rest.split_whitespace() {
            let (k, v) = w.split_once('=').ok_or_else(|| bad(format!("expected key=value, got '{w}'")))?;
            if seen.contains(&k) {
                return Err(bad(format!("key '{k}' given twice")));
            }
            seen.push(k);
            match k {
                "T" => (p.temperature, p.fields_named) = (v.to_string(), true),
                "rho" => (p.density, p.fields_named) = (v.to_string(), true),
                "T_bounds" => p.t_bounds = Some(pair(k, v)?),
                "rho_bounds" => p.rho_bounds = Some(pair(k, v)?),
                "filters" => {
                    let f: Vec<&str> = v.split('/').collect();
                    if f.len() != 3 || f.iter().any(|n| johnson::by_name(n).is_none()) {
                        return Err(bad(format!("filters={v}: expected three of U, B, V, R, I as R/V/B")));
                    }
                    p.filters = [f[0].into(), f[1].into(), f[2].into()];
                }
                "anorm" => {
                    p.anorm = v
                        .parse()
                        .ok()
                        .filter(|a: &f64| a.is_finite() && *a >= 0.0)
                        .ok_or_else(|| bad(format!("anorm={v}: expected a finite number >= 0")))?
                }
                "scattering" => {
                    p.scattering = match v {
                        "extinction" => Scattering::Extinction,
                        "none" => Scattering::None,
                        _ => return Err(bad(format!("scattering={v}: expected extinction or none (yt 4.4.3)"))),
                    }
                }
                _ => {
                    return Err(bad(format!(
                        "unknown key '{k}' (T, rho, T_bounds, rho_bounds, filters, anorm, scattering)"
                    )))
                }
            }
        }
        // Given bounds are checked now, before any data is read.
        if let Some(tb) = p.t_bounds {
            p.build(tb, p.rho_bounds.unwrap_or((0.0, 1.0)))?;
        }
        Ok(p)
    }

    /// The fields: temperature (log10), density (linear).
    pub fn fields(&self) -> Vec<FieldRef> {
        vec![
            FieldRef { name: self.temperature.clone(), log: true },
            FieldRef { name: self.density.clone(), log: false },
        ]
    }

    /// The transfer function with these bounds.
    pub fn build(&self, t_bounds: (f64, f64), rho_bounds: (f64, f64)) -> Result<MultiVariate> {
        let f = [self.filters[0].as_str(), self.filters[1].as_str(), self.filters[2].as_str()];
        MultiVariate::planck(&self.temperature, &self.density, t_bounds, rho_bounds, f, self.anorm, self.scattering)
    }
}

/// `--tf "projection R=FIELD [G=FIELD] [B=FIELD]"`: emission = the field's
/// (linear) value in each named channel, no absorption, so channel c is the
/// line integral of its field (as `brickcast project --interpolate`).
#[derive(Clone, Debug, PartialEq)]
pub struct ProjectionSpec {
    /// The field of R, G and B (`None`: that channel stays 0).
    pub channels: [Option<String>; 3],
}

impl ProjectionSpec {
    /// `None` if `spec` is not a projection specification.
    pub fn parse(spec: &str) -> Option<Result<ProjectionSpec>> {
        let rest = spec.trim().strip_prefix("projection")?;
        if !(rest.is_empty() || rest.starts_with(char::is_whitespace)) {
            return None;
        }
        let bad = |m: String| Error::invalid(format!("--tf projection: {m}"));
        let mut channels: [Option<String>; 3] = [None, None, None];
        for w in rest.split_whitespace() {
            let r = match w.split_once('=') {
                Some((k, v)) if !v.is_empty() => {
                    let c = match k {
                        "R" | "r" => 0,
                        "G" | "g" => 1,
                        "B" | "b" => 2,
                        _ => return Some(Err(bad(format!("unknown key '{k}' (R, G, B)")))),
                    };
                    if channels[c].is_some() {
                        return Some(Err(bad(format!("channel {k} given twice"))));
                    }
                    channels[c] = Some(v.to_string());
                    Ok(())
                }
                _ => Err(bad(format!("expected R=FIELD, G=FIELD or B=FIELD, got '{w}'"))),
            };
            if let Err(e) = r {
                return Some(Err(e));
            }
        }
        // No channel named: they come from `--field A[,B[,C]]`.
        Some(Ok(ProjectionSpec { channels }))
    }

    /// The distinct fields, linear, in channel order.
    pub fn fields(&self) -> Vec<FieldRef> {
        let mut v: Vec<FieldRef> = Vec::new();
        for f in self.channels.iter().flatten() {
            if !v.iter().any(|x| &x.name == f) {
                v.push(FieldRef { name: f.clone(), log: false });
            }
        }
        v
    }

    /// The function, with each field's range (min, max): identity tables
    /// (two bins from a hair below the minimum to a hair above the maximum,
    /// so every value is inside and maps to itself), and a zero table for
    /// unnamed channels.
    pub fn build(&self, ranges: &[(f64, f64)]) -> Result<MultiVariate> {
        if self.channels.iter().all(|c| c.is_none()) {
            return Err(Error::invalid(
                "--tf projection: name at least one channel: R=FIELD [G=FIELD] [B=FIELD], or give --field A[,B[,C]]",
            ));
        }
        let fields = self.fields();
        let mut tables = Vec::new();
        let mut channels = [0usize; 6];
        for (c, name) in self.channels.iter().enumerate() {
            channels[c] = match name {
                Some(n) => {
                    let f = fields.iter().position(|x| &x.name == n).unwrap();
                    let (lo, hi) = ranges[f];
                    let e = 1e-9 * (hi - lo).abs().max(lo.abs().max(hi.abs())).max(1e-300);
                    let (a, b) = (lo - e, hi + e);
                    let mut t = FieldTable::new((a, b), 2, f)?;
                    t.y = vec![a, b];
                    tables.push(t);
                    tables.len() - 1
                }
                None => {
                    tables.push(FieldTable::new((0.0, 1.0), 2, 0)?);
                    tables.len() - 1
                }
            };
        }
        let mv = MultiVariate { fields, tables, channels, grey_opacity: false, extinction: false, emission_only: true };
        mv.validate()?;
        Ok(mv)
    }
}

/// Bins of every Planck emission table (yt ignores its `nbins` argument).
pub const PLANCK_BINS: usize = 256;

/// The unnormalised Planck tables: per filter and per bin of
/// `linspace(T0, T1, 256)` (log10 K), `trapezoid_nu(B_nu(T) S(nu)) / sum(S)`
/// with `nu = c / lambda` in increasing order (cgs: c = 2.99792458e10,
/// h = 6.62606957e-27, k = 1.3806488e-16, yt's constants).
pub fn planck_raw_tables(t_bounds: (f64, f64), filters: [&johnson::Filter; 3]) -> [Vec<f64>; 3] {
    const C: f64 = 2.99792458e10;
    const H: f64 = 6.62606957e-27;
    const K: f64 = 1.3806488e-16;
    let (a, b) = t_bounds;
    let n = PLANCK_BINS;
    std::array::from_fn(|c| {
        let f = filters[c];
        // Increasing frequency: the wavelengths reversed.
        let nu: Vec<f64> = f.wavelength_angstrom.iter().rev().map(|l| C / (l * 1e-8)).collect();
        let s: Vec<f64> = f.transmission.iter().rev().copied().collect();
        let norm: f64 = f.transmission.iter().sum();
        (0..n)
            .map(|i| {
                let t = 10f64.powf(a + (b - a) * i as f64 / (n - 1) as f64);
                let y: Vec<f64> = nu
                    .iter()
                    .zip(&s)
                    .map(|(&nu, &s)| (2.0 * H * nu.powi(3) / (C * C)) / ((H * nu / (K * t)).exp() - 1.0) * s)
                    .collect();
                let mut integral = 0.0;
                for k in 0..nu.len() - 1 {
                    integral += (nu[k + 1] - nu[k]) * (y[k] + y[k + 1]) / 2.0;
                }
                integral / norm
            })
            .collect()
    })
}

/// Apply `gaussian x= w= h=`, `step lo= hi= h=` and `line x0= y0= x1= y1=`
/// operations (`;`-separated) to a single-channel table.
fn apply_ops(t: &mut FieldTable, ops: &str) -> Result<()> {
    for op in ops.split(';').map(str::trim).filter(|s| !s.is_empty()) {
        let mut w = op.split_whitespace();
        let name = w.next().unwrap_or("");
        let allowed: &[&str] = match name {
            "gaussian" => &["x", "w", "h"],
            "step" => &["lo", "hi", "h"],
            "line" => &["x0", "y0", "x1", "y1"],
            _ => return Err(Error::invalid(format!("unknown operation '{name}' in '{op}' (gaussian, step, line)"))),
        };
        let mut kv = std::collections::HashMap::new();
        for p in w {
            let (k, v) =
                p.split_once('=').ok_or_else(|| Error::invalid(format!("expected key=value, got '{p}' in '{op}'")))?;
            if !allowed.contains(&k) {
                return Err(Error::invalid(format!("unknown key '{k}' in '{op}' (keys: {})", allowed.join(", "))));
            }
            let x: f64 = v
                .parse()
                .ok()
                .filter(|x: &f64| x.is_finite())
                .ok_or_else(|| Error::invalid(format!("{k}={v} in '{op}' is not a finite number")))?;
            kv.insert(k, x);
        }
        let need = |k: &str| kv.get(k).copied().ok_or_else(|| Error::invalid(format!("'{op}' needs {k}=")));
        match name {
            "gaussian" => {
                let w = need("w")?;
                if !(w > 0.0) {
                    return Err(Error::invalid(format!("w={w} in '{op}' must be positive")));
                }
                t.add_gaussian(need("x")?, w, need("h")?)
            }
            "step" => t.add_step(need("lo")?, need("hi")?, need("h")?),
            _ => {
                let (x0, x1) = (need("x0")?, need("x1")?);
                if !(x1 > x0) {
                    return Err(Error::invalid(format!("x0={x0} must be below x1={x1} in '{op}'")));
                }
                t.add_line((x0, need("y0")?), (x1, need("y1")?))
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_chain_in_table_order_and_out_of_range_skips_the_weight() {
        let mut t0 = FieldTable::new((0.0, 10.0), 11, 0).unwrap();
        t0.y.iter_mut().for_each(|y| *y = 2.0);
        let mut t1 = t0.clone();
        t1.weight_table = Some(0);
        t1.weight_field = Some(1);
        let mut t2 = t0.clone();
        t2.weight_table = Some(1);
        let mv = MultiVariate {
            fields: vec![FieldRef { name: "a".into(), log: false }, FieldRef { name: "b".into(), log: false }],
            tables: vec![t0, t1, t2],
            channels: [0, 1, 2, 0, 0, 0],
            grey_opacity: false,
            extinction: false,
            emission_only: false,
        };
        mv.validate().unwrap();
        let mut v = vec![0.0; 3];
        let mut out = [0.0; 6];
        mv.eval(&[5.0, 3.0], &mut v, &mut out);
        // t1 = 2 * 3 (weight field) * 2 (t0); t2 = 2 * t1 (already weighted).
        assert_eq!(&out[..3], &[2.0, 12.0, 24.0]);
        // Out of range: 0 and the NaN weight is not looked at.
        mv.eval(&[10.0, f64::NAN], &mut v, &mut out);
        assert_eq!(&out[..3], &[0.0, 0.0, 0.0]);
        // In range: the NaN weight propagates (yt's rule).
        mv.eval(&[5.0, f64::NAN], &mut v, &mut out);
        assert!(out[1].is_nan());
    }

    #[test]
    fn planck_tables_are_colour_not_brightness() {
        let mv = MultiVariate::planck("T", "rho", (3.0, 7.0), (0.0, 1.0), ["R", "V", "B"], 1e6, Scattering::Extinction)
            .unwrap();
        for i in 0..PLANCK_BINS {
            let m = (0..3).map(|c| mv.tables[c].y[i]).fold(0.0f64, f64::max);
            assert!((m - 1.0).abs() < 1e-15);
        }
        // Hot is blue, cool is red.
        assert!(mv.tables[2].y[255] == 1.0 && mv.tables[0].y[0] == 1.0);
        // Scattering: lambda^-4, B strongest, normalised to anorm.
        assert_eq!(mv.tables[5].y[0], 1e6);
        assert!((mv.tables[3].y[0] / 1e6 - (4200.0f64 / 6950.0).powi(4)).abs() < 1e-12);
        assert!(
            MultiVariate::planck("T", "rho", (1.0, 7.0), (0.0, 1.0), ["R", "V", "B"], 1.0, Scattering::None).is_err()
        );
    }

    #[test]
    fn toml_tables_follow_yt_ops() {
        let mv = MultiVariate::from_toml(
            r#"
            grey_opacity = true
            fields = [{ field = "Density", log = true }]
            channels = [0, 0, 0, 0, 0, 0]
            [[table]]
            field = 0
            bounds = [0.0, 4.0]
            nbins = 5
            ops = "line x0=1 y0=0 x1=3 y1=1; step lo=3 hi=4 h=0.25"
            "#,
        )
        .unwrap();
        assert_eq!(mv.tables[0].y, vec![0.0, 0.0, 0.5, 1.0, 0.25]);
        for bad in [
            "fields = [{ field = \"a\" }]\n[[table]]\nfield = 1\nbounds = [0, 1]",
            "fields = [{ field = \"a\" }]\n[[table]]\nfield = 0\nbounds = [1, 0]",
            "fields = [{ field = \"a\" }]\nchannels = [0, 0, 0, 0, 0, 3]\n[[table]]\nfield = 0\nbounds = [0, 1]",
            "fields = [{ field = \"a\" }]\n[[table]]\nfield = 0\nbounds = [0, 1]\nops = \"cube x=1\"",
            "fields = [{ field = \"a\" }]\nbogus = 1\n[[table]]\nfield = 0\nbounds = [0, 1]",
        ] {
            assert!(MultiVariate::from_toml(bad).is_err(), "{bad}");
        }
    }
}
