//! `--tf projection`: each named field's line integral in its channel, as
//! an emission-only [`MultiVariate`] of identity tables.

use super::{FieldRef, FieldTable, MultiVariate};
use crate::error::{Error, Result};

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
