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
//!
//! The TOML form of `--tf-file` is read in `multi/file.rs`, yt's Planck
//! function and `--tf planck` in `multi/planck.rs`, and `--tf projection`
//! in `multi/projection.rs`: each builds a [`MultiVariate`].

mod file;
mod planck;
mod projection;

pub use planck::{planck_raw_tables, PlanckSpec, Scattering, PLANCK_BINS};
pub use projection::ProjectionSpec;

use crate::error::{Error, Result};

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
}
