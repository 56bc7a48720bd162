//! The TOML form of a multivariate transfer function (`--tf-file`,
//! docs/transfer-functions.md): fields, tables given as values or as yt's
//! operations, weights and channel links, each key checked by name.

use super::{FieldRef, FieldTable, MultiVariate};
use crate::error::{Error, Result};
use std::path::Path;

impl MultiVariate {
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
