//! A transfer function resolved against a prepared scene: its bounds and
//! ranges taken from the data where none were given, its tables made, and
//! the bricks of each field it samples found. This is what the sampling
//! kernels get ([`crate::raycast::Shading`]).

use super::{Scene, Values};
use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::raycast;
use crate::settings::LightSettings;
use crate::transfer::multi::MultiVariate;
use crate::transfer::{ColorTransferFunction, TfLookup, TransferFunction};
use crate::volume::{Scaling, Volume};

/// A transfer function ready to sample a scene's bricks.
pub struct Resolved<'s> {
    vols: Vec<&'s Volume>,
    tf: Tables,
    /// The single-field colour transfer function (`--tf-plot`, `--colorbar`).
    pub color: Option<ColorTransferFunction>,
    /// The first field's name and scaling.
    pub field: String,
    pub scaling: Scaling,
    light: Option<LightSettings>,
}

enum Tables {
    Color(TfLookup),
    Multi(MultiVariate),
}

impl Resolved<'_> {
    /// How `cam`'s rays are shaded (the light moves with the camera).
    pub fn shading(&self, cam: &Camera) -> raycast::Shading<'_> {
        let light = self.light.map(|l| l.for_camera(cam));
        match &self.tf {
            Tables::Color(lookup) => raycast::Shading::Color { volume: self.vols[0], tf: lookup },
            Tables::Multi(mv) => raycast::Shading::Multi { fields: self.vols.clone(), tf: mv, light },
        }
    }

    /// The multivariate transfer function it samples (`None`: a colour
    /// table without light).
    pub fn multivariate(&self) -> Option<&MultiVariate> {
        match &self.tf {
            Tables::Multi(mv) => Some(mv),
            Tables::Color(_) => None,
        }
    }

    /// The bricks of the first field.
    pub fn volume(&self) -> &Volume {
        self.vols[0]
    }
}

impl Scene<'_> {
    /// Resolve `tf` (with `light`, if any) against this scene's data.
    pub fn resolve(&self, tf: &TransferFunction, light: Option<LightSettings>) -> Result<Resolved<'_>> {
        let first = self.bricks.first().map(|b| b.name.clone()).unwrap_or_default();
        if tf.is_single_field() {
            let (field, scaling) = tf.fields(&first).remove(0);
            let field = self.hierarchy().resolve_field(&field)?;
            let ext = self.extrema(&field)?;
            let scaling = scaling.unwrap_or(ext.default_scaling());
            let bounds = match tf {
                TransferFunction::Color { bounds: Some(b), .. } => *b,
                TransferFunction::Table { tf, .. } => tf.x_bounds,
                _ => ext.range(scaling),
            };
            if !(bounds.1 > bounds.0) || !bounds.0.is_finite() || !bounds.1.is_finite() {
                return Err(Error::invalid(format!(
                    "field '{field}' has no usable range {bounds:?} for the transfer function: give --bounds LO,HI"
                )));
            }
            if !(bounds.1 - bounds.0).is_finite() {
                return Err(Error::invalid(format!(
                    "field '{field}': the range {bounds:?} overflows (HI - LO is not a finite number): give narrower --bounds LO,HI"
                )));
            }
            let vol = &self.bricks_of(&field, scaling, Values::Vertices)?.volume;
            // The default layers lie in the bulk of the data.
            let layers = if tf.wants_bulk() { Some(self.bulk_range(&field, scaling, bounds)?) } else { None };
            let ctf = tf.color_table(bounds, layers)?.expect("a single-field transfer function");
            let tables = if light.is_some() {
                // Lighting runs in the multivariate sampler: a colour transfer
                // function is its four tables on one field (yt's own reading).
                Tables::Multi(MultiVariate::from_color(&ctf, &field, scaling == Scaling::Log10))
            } else {
                Tables::Color(ctf.lookup())
            };
            return Ok(Resolved { vols: vec![vol], tf: tables, color: Some(ctf), field, scaling, light });
        }
        let mv = match tf {
            TransferFunction::MultiVariate(mv) => mv.clone(),
            TransferFunction::Planck(p) => {
                let t = self.extrema(&p.temperature)?;
                let rho = self.extrema(&p.density)?;
                // Default bounds: the data's range (temperature in log10 K),
                // widened by a hair because the lookup is strict inside.
                let widen = |a: f64, b: f64| {
                    let e = 1e-9 * (b - a).abs().max(1e-300);
                    (a - e, b + e)
                };
                let (t_lo, t_hi) = t.range(Scaling::Log10);
                if p.t_bounds.is_none() && !t_lo.is_finite() {
                    return Err(Error::invalid(format!(
                        "--tf planck: the temperature field '{}' has no positive finite value, so it has no log10 T range; give T_bounds=LO,HI (log10 K)",
                        self.hierarchy().resolve_field(&p.temperature)?
                    )));
                }
                if p.rho_bounds.is_none() && !(rho.min.is_finite() && rho.max.is_finite()) {
                    return Err(Error::invalid(format!(
                        "--tf planck: the density field '{}' has no finite value; give rho_bounds=LO,HI",
                        self.hierarchy().resolve_field(&p.density)?
                    )));
                }
                let tb = p.t_bounds.unwrap_or_else(|| {
                    let (a, b) = widen(t_lo, t_hi);
                    (a.max(1.5), b)
                });
                let rb = p.rho_bounds.unwrap_or_else(|| widen(rho.min, rho.max));
                let mut p = p.clone();
                if p.anorm.is_none() {
                    // From the data: optical depth 1 at the typical density
                    // across the domain.
                    let h = self.hierarchy();
                    let length = (h.domain_right - h.domain_left).max_element();
                    let typical = self.typical_positive(&p.density)?.unwrap_or(f64::NAN);
                    let a = crate::transfer::multi::PlanckSpec::auto_anorm(typical, length);
                    if self.comm().rank() == 0 {
                        tracing::info!(
                            "planck: anorm={a:e} (auto: optical depth 1 across the domain's {length} at the typical '{}' of {typical:e}, its volume median)",
                            p.density
                        );
                    }
                    p.anorm = Some(a);
                }
                p.build(tb, rb)?
            }
            TransferFunction::Projection(p) => {
                // Each field's range over every rank: the identity tables' bounds.
                let mut ranges = Vec::new();
                for f in p.fields() {
                    let e = self.extrema(&f.name)?;
                    if !(e.min.is_finite() && e.max.is_finite()) {
                        return Err(Error::invalid(format!(
                            "--tf projection: field '{}' has no finite values ({:?})",
                            self.hierarchy().resolve_field(&f.name)?,
                            (e.min, e.max)
                        )));
                    }
                    ranges.push((e.min, e.max));
                }
                p.build(&ranges)?
            }
            TransferFunction::Color { .. } | TransferFunction::Table { .. } => unreachable!("single-field"),
        };
        let mut vols = Vec::with_capacity(mv.fields.len());
        for f in &mv.fields {
            let scaling = if f.log { Scaling::Log10 } else { Scaling::Linear };
            vols.push(&self.bricks_of(&f.name, scaling, Values::Vertices)?.volume);
        }
        let field = self.hierarchy().resolve_field(&mv.fields[0].name)?;
        let scaling = if mv.fields[0].log { Scaling::Log10 } else { Scaling::Linear };
        Ok(Resolved { vols, tf: Tables::Multi(mv), color: None, field, scaling, light })
    }
}
