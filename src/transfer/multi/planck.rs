//! yt's `PlanckTransferFunction` as a [`MultiVariate`]: black-body
//! emission of a temperature field through three Johnson filters, weighted
//! by density, with lambda^-4 scattering; and its `--tf planck` spec.

use super::{FieldRef, FieldTable, MultiVariate};
use crate::error::{Error, Result};
use crate::transfer::johnson;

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
    /// The scattering's scale; `None` (`anorm=auto`, the default): from the
    /// data, [`PlanckSpec::auto_anorm`].
    pub anorm: Option<f64>,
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
            anorm: None,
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
                "anorm" if v == "auto" => p.anorm = None,
                "anorm" => {
                    p.anorm = Some(
                        v.parse()
                            .ok()
                            .filter(|a: &f64| a.is_finite() && *a >= 0.0)
                            .ok_or_else(|| bad(format!("anorm={v}: expected a finite number >= 0, or auto")))?,
                    )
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

    /// The transfer function with these bounds (`anorm=auto` as yt's 1e6,
    /// where no data chose it).
    pub fn build(&self, t_bounds: (f64, f64), rho_bounds: (f64, f64)) -> Result<MultiVariate> {
        let f = [self.filters[0].as_str(), self.filters[1].as_str(), self.filters[2].as_str()];
        let anorm = self.anorm.unwrap_or(YT_ANORM);
        MultiVariate::planck(&self.temperature, &self.density, t_bounds, rho_bounds, f, anorm, self.scattering)
    }

    /// `anorm=auto`: the scattering's optical depth is 1 for the bluest
    /// channel through gas of the typical density (`rho_typical`, the
    /// volume-weighted median) along `length` (the domain's largest width):
    /// `1 / (rho_typical * length)`. Denser gas is opaque, thinner gas
    /// clear, whatever the density's units (yt's 1e6 suits cgs densities of
    /// about 1e-24 g/cm^3 and makes code densities opaque within a cell).
    pub fn auto_anorm(rho_typical: f64, length: f64) -> f64 {
        let a = 1.0 / (rho_typical * length);
        if a.is_finite() && a > 0.0 {
            a
        } else {
            YT_ANORM
        }
    }
}

/// yt's default `anorm`.
pub const YT_ANORM: f64 = 1e6;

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

#[cfg(test)]
mod tests {
    use super::*;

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
}
