//! The transfer-function helper (`brickcast tf`, `render --tf-plot`): the
//! finest data's extrema and histogram, distributed over ranks (each rank
//! histograms the cells of its own bricks, which cover the finest data once;
//! the bins are summed over ranks), recommended bounds, and a plot of the
//! transfer function over the histogram (plotters).

use crate::error::{Error, Result};
use crate::transfer::ColorTransferFunction;
use crate::volume::{Scaling, Volume};
use std::path::Path;

/// How cells are counted in the histogram.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Weight {
    /// Each cell by its volume (code length^3).
    Volume,
    /// Each cell once.
    Count,
}

impl std::str::FromStr for Weight {
    type Err = Error;
    fn from_str(s: &str) -> Result<Weight> {
        match s {
            "volume" => Ok(Weight::Volume),
            "count" => Ok(Weight::Count),
            _ => Err(Error::invalid(format!("--weight '{s}': expected volume or count"))),
        }
    }
}

/// A histogram of (scaled) cell values over `[lo, hi]` (the last bin
/// closed), with what fell outside.
#[derive(Clone, Debug, PartialEq)]
pub struct Histogram {
    pub lo: f64,
    pub hi: f64,
    pub scaling: Scaling,
    pub weight: Weight,
    pub bins: Vec<f64>,
    /// Weight below `lo`, above `hi`, and of cells with no value (non-finite,
    /// or <= 0 under log scaling).
    pub below: f64,
    pub above: f64,
    pub invalid: f64,
}

impl Histogram {
    pub fn total(&self) -> f64 {
        self.bins.iter().sum::<f64>() + self.below + self.above + self.invalid
    }

    /// The bins and the outside weights as one vector (for a sum over ranks).
    pub fn to_vec(&self) -> Vec<f64> {
        let mut v = self.bins.clone();
        v.extend([self.below, self.above, self.invalid]);
        v
    }

    pub fn set_from_vec(&mut self, v: &[f64]) {
        let n = self.bins.len();
        self.bins.copy_from_slice(&v[..n]);
        (self.below, self.above, self.invalid) = (v[n], v[n + 1], v[n + 2]);
    }

    /// The value below which a fraction `q` of the in-range weight lies
    /// (linear within a bin).
    pub fn quantile(&self, q: f64) -> f64 {
        let total: f64 = self.bins.iter().sum();
        let w = (self.hi - self.lo) / self.bins.len() as f64;
        let mut acc = 0.0;
        for (i, &b) in self.bins.iter().enumerate() {
            if b > 0.0 && acc + b >= q * total {
                return self.lo + w * (i as f64 + (q * total - acc) / b);
            }
            acc += b;
        }
        self.hi
    }
}

/// This rank's extrema of the cells of `vol` as stored (min, max, smallest
/// positive), ignoring non-finite values: the histogram's own view, so the
/// default bounds hold every value exactly.
pub fn cell_extrema(vol: &Volume) -> (f64, f64, f64) {
    let (mut lo, mut hi, mut pos) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY);
    for d in &vol.data {
        for &c in &d.cells {
            let c = c as f64;
            if c.is_finite() {
                lo = lo.min(c);
                hi = hi.max(c);
                if c > 0.0 {
                    pos = pos.min(c);
                }
            }
        }
    }
    (lo, hi, pos)
}

/// This rank's histogram of the cells of `vol` (built with cells) in
/// `bins` bins over `[lo, hi]` of the scaled values.
pub fn histogram(vol: &Volume, scaling: Scaling, lo: f64, hi: f64, bins: usize, weight: Weight) -> Histogram {
    let mut h = Histogram { lo, hi, scaling, weight, bins: vec![0.0; bins], below: 0.0, above: 0.0, invalid: 0.0 };
    let tree = &vol.tree;
    let inv = bins as f64 / (hi - lo);
    for (b, data) in tree.bricks.iter().zip(&vol.data) {
        let f = tree.fine_per_cell[b.level as usize] as f64;
        let w = match weight {
            Weight::Volume => (0..3).map(|a| f * tree.lattice.fine_width[a]).product::<f64>(),
            Weight::Count => 1.0,
        };
        for &c in &data.cells {
            let c = c as f64;
            let x = match scaling {
                Scaling::Log10 if c > 0.0 => c.log10(),
                Scaling::Log10 => f64::NAN,
                Scaling::Linear => c,
            };
            if !x.is_finite() {
                h.invalid += w;
            } else if x < lo {
                h.below += w;
            } else if x > hi {
                h.above += w;
            } else {
                let i = (((x - lo) * inv) as usize).min(bins - 1);
                h.bins[i] += w;
            }
        }
    }
    h
}

/// This rank's histogram of the finest data from a vertex volume: each
/// brick cell's value is the mean of its 8 vertices (scaled values, as the
/// rays sample them), counted once per finest cell it covers. The weights
/// are whole numbers, so the sum over ranks is exact in any order and the
/// histogram is the same for any P (the bricks cover the finest data once).
/// With `log`, of the means' log10 (a mean <= 0 has no value).
pub fn vertex_histogram(vol: &Volume, lo: f64, hi: f64, bins: usize, log: bool) -> Histogram {
    use rayon::prelude::*;
    let tree = &vol.tree;
    let inv = bins as f64 / (hi - lo);
    let empty = || vec![0.0f64; bins + 2];
    let counts = tree
        .bricks
        .par_iter()
        .zip(&vol.data)
        .fold(empty, |mut acc, (b, d)| {
            let f = tree.fine_per_cell[b.level as usize] as f64;
            let w = f * f * f;
            let (nx, ny, nz) = (b.cells.extent(0) as usize, b.cells.extent(1) as usize, b.cells.extent(2) as usize);
            let (sx, sy) = (nx + 1, (nx + 1) * (ny + 1));
            if d.verts.len() < sy * (nz + 1) {
                return acc;
            }
            for k in 0..nz {
                for j in 0..ny {
                    for i in 0..nx {
                        let o = i + sx * j + sy * k;
                        let m = [o, o + 1, o + sx, o + sx + 1, o + sy, o + sy + 1, o + sy + sx, o + sy + sx + 1]
                            .iter()
                            .map(|&q| d.verts[q] as f64)
                            .sum::<f64>()
                            / 8.0;
                        let m = if !log {
                            m
                        } else if m > 0.0 {
                            m.log10()
                        } else {
                            f64::NAN
                        };
                        if !m.is_finite() {
                            acc[bins + 1] += w;
                        } else if m < lo || m > hi {
                            acc[bins] += w;
                        } else {
                            acc[(((m - lo) * inv) as usize).min(bins - 1)] += w;
                        }
                    }
                }
            }
            acc
        })
        .reduce(empty, |mut a, b| {
            a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
            a
        });
    Histogram {
        lo,
        hi,
        scaling: if log { Scaling::Log10 } else { vol.options.scaling },
        weight: Weight::Count,
        bins: counts[..bins].to_vec(),
        below: 0.0,
        above: counts[bins],
        invalid: counts[bins + 1],
    }
}

/// A regular font for plots' text (the transfer-function plot, the scaling
/// report): DejaVu Sans (Debian's fonts-dejavu-core, which the set-up
/// installs), read once. Without it the plots have no text.
pub(crate) fn font() -> bool {
    static ONCE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ONCE.get_or_init(|| {
        for p in [
            "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/TTF/DejaVuSans.ttf",
            "/usr/share/fonts/dejavu/DejaVuSans.ttf",
        ] {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        tracing::warn!("no DejaVuSans.ttf found (Debian: fonts-dejavu-core): plots have no text");
        false
    })
}

/// Plot `tf`'s R, G, B (emission = table x alpha, normalised to its
/// maximum) and alpha against the value, over the histogram (bars, share of
/// the weight, log scale), into the PNG file `tmp`.
pub fn plot(tmp: &Path, hist: &Histogram, tf: &ColorTransferFunction, title: &str) -> Result<()> {
    use plotters::prelude::*;
    let io = |e: String| Error::Io { path: tmp.to_path_buf(), message: format!("transfer-function plot: {e}") };
    let text = font();
    let (pw, ph) = (900u32, 540u32);
    let mut buf = vec![255u8; (pw * ph * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (pw, ph)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| io(e.to_string()))?;
        let (x0, x1) = (hist.lo, hist.hi);
        let total: f64 = hist.bins.iter().sum::<f64>().max(f64::MIN_POSITIVE);
        let shares: Vec<f64> = hist.bins.iter().map(|b| b / total).collect();
        let smax = shares.iter().cloned().fold(0.0f64, f64::max).max(1e-12);
        let smin = shares.iter().cloned().filter(|&s| s > 0.0).fold(smax, f64::min).max(smax * 1e-6);
        let mut chart = ChartBuilder::on(&root);
        chart.margin(12);
        if text {
            chart
                .caption(title, ("sans-serif", 20))
                .x_label_area_size(40)
                .y_label_area_size(64)
                .right_y_label_area_size(56);
        }
        let mut chart = chart
            .build_cartesian_2d(x0..x1, (smin * 0.5..smax * 2.0).log_scale())
            .map_err(|e| io(e.to_string()))?
            .set_secondary_coord(x0..x1, 0.0..1.05f64);
        if text {
            let xdesc = match hist.scaling {
                Scaling::Log10 => "log10 value",
                Scaling::Linear => "value",
            };
            let ydesc = match hist.weight {
                Weight::Volume => "share of the volume",
                Weight::Count => "share of the cells",
            };
            chart
                .configure_mesh()
                .x_desc(xdesc)
                .y_desc(ydesc)
                .y_label_formatter(&|y| format!("{y:.0e}"))
                .draw()
                .map_err(|e| io(e.to_string()))?;
            chart
                .configure_secondary_axes()
                .y_desc("transfer function (each curve / its max)")
                .draw()
                .map_err(|e| io(e.to_string()))?;
        }
        let w = (x1 - x0) / shares.len() as f64;
        chart
            .draw_series(shares.iter().enumerate().filter(|(_, &s)| s > 0.0).map(|(i, &s)| {
                let a = x0 + w * i as f64;
                Rectangle::new([(a, smin * 0.5), (a + w, s)], RGBColor(190, 190, 190).filled())
            }))
            .map_err(|e| io(e.to_string()))?;
        let xs = tf.x();
        let a = &tf.tables[3];
        let curves: [(Vec<f64>, RGBColor, &str); 4] = [
            ((0..tf.nbins).map(|i| tf.tables[0][i] * a[i]).collect(), RGBColor(220, 30, 30), "R"),
            ((0..tf.nbins).map(|i| tf.tables[1][i] * a[i]).collect(), RGBColor(20, 160, 40), "G"),
            ((0..tf.nbins).map(|i| tf.tables[2][i] * a[i]).collect(), RGBColor(30, 60, 220), "B"),
            (a.clone(), RGBColor(0, 0, 0), "alpha"),
        ];
        for (ys, color, name) in curves {
            let m = ys.iter().cloned().fold(0.0f64, f64::max);
            let scale = if m > 0.0 { 1.0 / m } else { 0.0 };
            let s = chart
                .draw_secondary_series(LineSeries::new(
                    xs.iter().zip(&ys).map(|(&x, &y)| (x, y * scale)),
                    color.stroke_width(2),
                ))
                .map_err(|e| io(e.to_string()))?;
            if text {
                s.label(name).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
            }
        }
        if text {
            chart
                .configure_series_labels()
                .border_style(BLACK)
                .background_style(WHITE.mix(0.8))
                .draw()
                .map_err(|e| io(e.to_string()))?;
        }
        root.present().map_err(|e| io(e.to_string()))?;
    }
    image::save_buffer_with_format(tmp, &buf, pw, ph, image::ExtendedColorType::Rgb8, image::ImageFormat::Png)
        .map_err(|e| io(e.to_string()))
}
