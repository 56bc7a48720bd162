//! One type for every transfer function a render takes: a colour transfer
//! function of one field (from `--tf` text, or made by the caller), a
//! multivariate one (`--tf-file`), Planck emission and the projection TF.
//! The `--tf` text is parsed once, into a [`TransferFunction`]; what needs
//! the data (default bounds, Planck's ranges) is resolved against a
//! prepared scene at render time ([`crate::scene::Scene::render`]).

use super::multi::{FieldRef, MultiVariate, PlanckSpec, ProjectionSpec};
use super::{ColorTransferFunction, Colormap};
use crate::error::{Error, Result};
use crate::volume::Scaling;
use std::path::{Path, PathBuf};

/// A transfer function, as given.
#[derive(Clone, Debug, PartialEq)]
pub enum TransferFunction {
    /// One field through a colour transfer function made from `spec` (the
    /// `--tf` text; `None`: [`default_tf`]) over `bounds` (`None`: the
    /// field's range in its scaling).
    Color {
        /// `None`: the scene's first field.
        field: Option<String>,
        /// `None`: log10 when the field is positive over two decades.
        scaling: Option<Scaling>,
        spec: Option<String>,
        bounds: Option<(f64, f64)>,
        grey_opacity: bool,
    },
    /// A colour transfer function the caller made (its bounds are its own).
    Table { field: Option<String>, scaling: Option<Scaling>, tf: ColorTransferFunction },
    /// Several fields through yt's `MultiVariateTransferFunction`.
    MultiVariate(MultiVariate),
    /// Planck emission of temperature and density; `None` bounds come from
    /// the data.
    Planck(PlanckSpec),
    /// Each named field's line integral in its channel.
    Projection(ProjectionSpec),
}

impl Default for TransferFunction {
    /// The default layers on the scene's first field.
    fn default() -> Self {
        TransferFunction::Color { field: None, scaling: None, spec: None, bounds: None, grey_opacity: false }
    }
}

impl TransferFunction {
    /// `--tf` text on `field` (`None`: the scene's first field).
    pub fn color(spec: &str) -> TransferFunction {
        TransferFunction::Color {
            field: None,
            scaling: None,
            spec: Some(spec.to_string()),
            bounds: None,
            grey_opacity: false,
        }
    }

    /// Parse what a render was given, once: `--tf` text (`tf`), a
    /// `--tf-file` (`file`), and the `--field` list (`fields`: the first is
    /// the render's field; planck takes temperature then density,
    /// projection up to three fields).
    pub fn parse(
        tf: Option<&str>,
        file: Option<&Path>,
        fields: &[String],
        scaling: Option<Scaling>,
        bounds: Option<(f64, f64)>,
        grey_opacity: bool,
    ) -> Result<TransferFunction> {
        // `--tf "multivariate file=F.toml"` is `--tf-file F.toml`.
        let from_tf = tf.and_then(|t| t.trim().strip_prefix("multivariate")).map(|r| {
            r.trim().strip_prefix("file=").map(PathBuf::from).ok_or_else(|| {
                Error::invalid(format!("--tf '{}': expected 'multivariate file=FILE.toml'", tf.unwrap_or("")))
            })
        });
        let tf_file = match from_tf {
            Some(f) => Some(f?),
            None => file.map(Path::to_path_buf),
        };
        let list = || fields.join(",");
        if let Some(f) = &tf_file {
            let mut mv = MultiVariate::from_toml_file(f)?;
            // --grey-opacity on the command line turns it on for a file too.
            mv.grey_opacity |= grey_opacity;
            return Ok(TransferFunction::MultiVariate(mv));
        }
        if let Some(p) = tf.and_then(PlanckSpec::parse) {
            let mut p = p?;
            // `--field T,RHO` names the Planck fields unless the spec does.
            if fields.len() == 2 && !p.fields_named {
                (p.temperature, p.density) = (fields[0].clone(), fields[1].clone());
            } else if fields.len() > 1 {
                return Err(Error::invalid(format!(
                    "--field {}: --tf planck takes two fields, temperature then density (or T= and rho= in the spec)",
                    list()
                )));
            }
            return Ok(TransferFunction::Planck(p));
        }
        if let Some(p) = tf.and_then(ProjectionSpec::parse) {
            let mut p = p?;
            // `--field A[,B[,C]]` fills R, G, B when the spec names no channel.
            if p.channels.iter().all(|c| c.is_none()) {
                if fields.len() > 3 {
                    return Err(Error::invalid("--tf projection: at most three fields (R, G, B) in --field"));
                }
                for (c, f) in fields.iter().enumerate() {
                    p.channels[c] = Some(f.clone());
                }
            }
            return Ok(TransferFunction::Projection(p));
        }
        if fields.len() > 1 {
            return Err(Error::invalid(format!(
                "--field {}: this transfer function takes one field (a list is for --tf planck and --tf projection)",
                list()
            )));
        }
        Ok(TransferFunction::Color {
            field: fields.first().cloned(),
            scaling,
            spec: tf.map(str::to_string),
            bounds,
            grey_opacity,
        })
    }

    /// Whether this is a transfer function of one field through a colour
    /// table (the kinds `--tf-plot` and `--colorbar` can show).
    pub fn is_single_field(&self) -> bool {
        matches!(self, TransferFunction::Color { .. } | TransferFunction::Table { .. })
    }

    /// The fields it takes and their scalings (`None`: the default
    /// scaling), with `first` standing for "the scene's first field".
    pub fn fields(&self, first: &str) -> Vec<(String, Option<Scaling>)> {
        let refs = |v: Vec<FieldRef>| {
            v.into_iter()
                .map(|f| (f.name, Some(if f.log { Scaling::Log10 } else { Scaling::Linear })))
                .collect::<Vec<_>>()
        };
        match self {
            TransferFunction::Color { field, scaling, .. } | TransferFunction::Table { field, scaling, .. } => {
                vec![(field.clone().unwrap_or_else(|| first.to_string()), *scaling)]
            }
            TransferFunction::MultiVariate(mv) => refs(mv.fields.clone()),
            TransferFunction::Planck(p) => refs(p.fields()),
            TransferFunction::Projection(p) => refs(p.fields()),
        }
    }

    /// The files it reads (tables named in the `--tf` text).
    pub fn files(&self) -> Vec<PathBuf> {
        match self {
            TransferFunction::Color { spec: Some(s), .. } => super::spec_files(s),
            _ => Vec::new(),
        }
    }

    /// Whether it is the default layers over the data's own range (no
    /// `--tf`, no `--bounds`): those are placed by the data's bulk.
    pub fn wants_bulk(&self) -> bool {
        matches!(self, TransferFunction::Color { spec: None, bounds: None, .. })
    }

    /// The single-field colour transfer function over `bounds` (the default
    /// layers over `layers`, when given).
    pub(crate) fn color_table(
        &self,
        bounds: (f64, f64),
        layers: Option<(f64, f64)>,
    ) -> Result<Option<ColorTransferFunction>> {
        match self {
            TransferFunction::Color { spec: Some(s), grey_opacity, .. } => {
                Ok(Some(super::parse_spec(s, bounds, *grey_opacity)?))
            }
            TransferFunction::Color { spec: None, grey_opacity, .. } => {
                Ok(Some(default_tf(bounds, *grey_opacity, layers)?))
            }
            TransferFunction::Table { tf, .. } => Ok(Some(tf.clone())),
            _ => Ok(None),
        }
    }
}

/// Default transfer function over `bounds`: 8 Gaussian layers through
/// `inferno`, placed (and coloured) over `layers` when given (the bulk of
/// the data: [`crate::scene::Scene::bulk_range`]) and over the bounds
/// otherwise; widths scaled to that range. Their alphas rise from 0.01 to
/// 1 (`logspace(-2, 0)`; yt's `add_layers` default starts at 0.001, which
/// leaves the low values that fill most of the volume unseen beside the
/// densest ones), or are all 1 with grey opacity.
pub fn default_tf(bounds: (f64, f64), grey: bool, layers: Option<(f64, f64)>) -> Result<ColorTransferFunction> {
    let mut tf = ColorTransferFunction::new(bounds, 256, grey)?;
    // The layers' range, inside the bounds; a degenerate one falls back to
    // the bounds.
    let span = layers
        .map(|(a, b)| (a.max(bounds.0), b.min(bounds.1)))
        .filter(|(a, b)| a.is_finite() && b.is_finite() && b - a > 1e-6 * (bounds.1 - bounds.0))
        .unwrap_or(bounds);
    let range = span.1 - span.0;
    let n = 8;
    let w = (range / n as f64 * 0.2).powi(2);
    let alpha = (!grey).then(|| super::logspace(-2.0, 0.0, n));
    tf.add_layers(n, Some(w), None, None, alpha, &Colormap::by_name("inferno")?, Some(span))?;
    Ok(tf)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn colour_text_is_one_field_with_its_settings() {
        let tf = TransferFunction::parse(Some("layers n=3"), None, &names(&["Density"]), None, Some((1.0, 2.0)), true)
            .unwrap();
        assert_eq!(
            tf,
            TransferFunction::Color {
                field: Some("Density".into()),
                scaling: None,
                spec: Some("layers n=3".into()),
                bounds: Some((1.0, 2.0)),
                grey_opacity: true
            }
        );
        assert!(tf.is_single_field());
        assert_eq!(tf.fields("x"), vec![("Density".to_string(), None)]);
        assert_eq!(TransferFunction::default().fields("rho"), vec![("rho".to_string(), None)]);
    }

    #[test]
    fn a_field_list_is_refused_for_one_field_kinds() {
        let e = TransferFunction::parse(None, None, &names(&["a", "b"]), None, None, false).unwrap_err();
        assert!(e.to_string().contains("--field a,b"), "{e}");
    }

    #[test]
    fn planck_takes_its_fields_from_the_list_in_order() {
        let tf = TransferFunction::parse(Some("planck"), None, &names(&["T", "rho"]), None, None, false).unwrap();
        let TransferFunction::Planck(p) = &tf else { panic!("{tf:?}") };
        assert_eq!((p.temperature.as_str(), p.density.as_str()), ("T", "rho"));
        assert_eq!(
            tf.fields("x"),
            vec![("T".to_string(), Some(Scaling::Log10)), ("rho".to_string(), Some(Scaling::Linear))]
        );
        assert!(!tf.is_single_field());
        let e = TransferFunction::parse(Some("planck"), None, &names(&["a", "b", "c"]), None, None, false);
        assert!(e.is_err());
    }

    #[test]
    fn projection_fills_its_channels_from_the_list() {
        let tf = TransferFunction::parse(Some("projection"), None, &names(&["a", "b"]), None, None, false).unwrap();
        let TransferFunction::Projection(p) = &tf else { panic!("{tf:?}") };
        assert_eq!(p.channels, [Some("a".to_string()), Some("b".to_string()), None]);
        assert!(TransferFunction::parse(Some("projection"), None, &names(&["a", "b", "c", "d"]), None, None, false)
            .is_err());
    }

    #[test]
    fn multivariate_text_needs_a_file() {
        let e = TransferFunction::parse(Some("multivariate"), None, &[], None, None, false).unwrap_err();
        assert!(e.to_string().contains("multivariate file=FILE.toml"), "{e}");
    }

    #[test]
    fn default_layers_are_eight_inferno_gaussians_over_the_bounds() {
        let tf = default_tf((0.0, 8.0), false, None).unwrap();
        let table = TransferFunction::default().color_table((0.0, 8.0), None).unwrap().unwrap();
        assert_eq!(tf, table);
        assert_eq!(tf.x_bounds, (0.0, 8.0));
        assert!(TransferFunction::default().wants_bulk());
    }

    #[test]
    fn default_layers_lie_in_the_bulk_when_given() {
        // The bulk [1, 3] of the range [0, 8]: no emission outside it beyond
        // the Gaussians' tails, the table's bounds still the range.
        let tf = default_tf((0.0, 8.0), false, Some((1.0, 3.0))).unwrap();
        assert_eq!(tf.x_bounds, (0.0, 8.0));
        let lk = tf.lookup();
        let at = |x: f64| lk.kernel_eval(x).iter().map(|v| v.abs()).fold(0.0f64, f64::max);
        let peak = (0..=800).map(|i| at(i as f64 / 100.0)).fold(0.0, f64::max);
        assert!(peak > 0.0);
        for i in 0..=800 {
            let x = i as f64 / 100.0;
            if !(0.8..=3.2).contains(&x) {
                assert!(at(x) < 1e-6 * peak, "emission at {x}: {} of the peak", at(x) / peak);
            }
        }
        // A bulk outside the bounds or empty falls back to the bounds.
        assert_eq!(
            default_tf((0.0, 8.0), false, Some((9.0, 9.5))).unwrap(),
            default_tf((0.0, 8.0), false, None).unwrap()
        );
    }
}
