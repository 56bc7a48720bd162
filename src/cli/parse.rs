//! Numbers and vectors read from flag text, refused with a message that
//! names the flag and quotes the value as given (cut short).

use crate::error::{Error, Result};
use glam::DVec3;

/// `X,Y,Z`: three finite numbers.
pub(super) fn parse_vec(name: &str, s: &str) -> Result<DVec3> {
    let e = crate::error::echo(s);
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| Error::invalid(format!("--{name} '{e}': expected X,Y,Z")))?;
    if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
        return Err(Error::invalid(format!("--{name} '{e}': expected three finite numbers X,Y,Z")));
    }
    Ok(DVec3::new(v[0], v[1], v[2]))
}

/// `A` or `A,B` (`single` allows the one-number form, meaning `A,A`), finite.
pub(super) fn parse_pair(name: &str, s: &str, single: bool) -> Result<(f64, f64)> {
    let e = crate::error::echo(s);
    let form = if single { "W or W,H" } else { "LO,HI" };
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| Error::invalid(format!("--{name} '{e}': expected {form} (numbers)")))?;
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        return Err(Error::invalid(format!("--{name} '{e}': {x} is not a finite number")));
    }
    match v.as_slice() {
        [a] if single => Ok((*a, *a)),
        [a, b] => Ok((*a, *b)),
        _ => Err(Error::invalid(format!("--{name} '{e}': expected {form}"))),
    }
}

/// A flag's value must be a finite number.
pub(super) fn finite(flag: &str, v: f64) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Error::invalid(format!("--{flag} {v}: must be a finite number")))
    }
}
