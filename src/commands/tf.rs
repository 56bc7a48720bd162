//! `brickcast tf`: the extrema and volume-weighted histogram of a field's
//! finest data (each rank histograms its own bricks' cells, the bins are
//! summed), the recommended scaling and bounds, and the transfer function
//! plotted over the histogram.

use super::render::absorb_prepare;
use super::{input_files, open_dataset, Outputs};
use crate::comm::{Comm, ReduceOp};
use crate::error::{Error, Result};
use crate::fault;
use crate::output::plan::Kind;
use crate::scene::{FieldRequest, PrepareOptions, Scene, Values};
use crate::settings::TfSettings;
use crate::telemetry::Telemetry;
use crate::transfer;
use crate::volume::Scaling;
use std::path::PathBuf;
use std::sync::Arc;

pub struct TfOutcome {
    /// Rank 0's histogram (summed over ranks).
    pub histogram: crate::tfhelper::Histogram,
    pub extrema: (f64, f64, f64),
    /// What rank 0 prints: extrema, recommended scaling and bounds.
    pub summary: String,
    pub telemetry: Telemetry,
}

/// Extrema and histogram of the finest data of a field, distributed: each
/// rank histograms the cells of its own bricks (the finest data, each cell
/// once), the bins are summed over ranks. Recommends a scaling and bounds
/// (the 0.1 and 99.9 % quantiles of the weight) and plots the transfer
/// function over the histogram.
pub fn tf_helper(comm: &dyn Comm, s: &TfSettings) -> Result<TfOutcome> {
    use crate::tfhelper::{histogram, Weight};
    let mut tel = Telemetry::default();
    let t_all = std::time::Instant::now();
    let me = comm.rank();
    s.data.one_field("brickcast tf")?;
    if s.data.metrics.is_some() {
        return Err(Error::invalid("--metrics is for render and project"));
    }
    let (ds, field) = open_dataset(comm, &s.data, &mut tel)?;
    let list: Vec<(&'static str, PathBuf, Kind)> = [("-o", &s.output, Kind::Png), ("--csv", &s.csv, Kind::Csv)]
        .into_iter()
        .filter_map(|(f, p, k)| p.clone().map(|p| (f, p, k)))
        .collect();
    let tf_files: Vec<PathBuf> = s.tf.as_deref().map(crate::transfer::spec_files).unwrap_or_default();
    let mut outputs = Outputs::of(comm, &list, &input_files(&ds, &s.data, &tf_files))?;
    let opts = PrepareOptions { purpose: "this histogram".into(), ..PrepareOptions::from(&s.data) };
    let scene = Scene::prepare(Arc::new(ds), &[FieldRequest::cells(&field)], comm, opts)?;
    absorb_prepare(&mut tel, &scene);
    let vol = &scene.bricks_of(&field, Scaling::Linear, Values::Cells)?.volume;
    let (lo, hi, min_pos) = crate::tfhelper::cell_extrema(vol);
    let mut ext = [lo, -hi, min_pos];
    comm.allreduce(&mut ext, ReduceOp::Min)?;
    let (lo, hi, min_pos) = (ext[0], -ext[1], ext[2]);
    if !(lo.is_finite() && hi.is_finite()) {
        return Err(Error::invalid(format!("field '{field}' has no finite values")));
    }
    let positive = lo > 0.0;
    let wide = positive && hi / lo >= 100.0;
    let scaling = s.scaling.unwrap_or(if wide { Scaling::Log10 } else { Scaling::Linear });
    let full = match scaling {
        Scaling::Log10 if min_pos.is_finite() => (min_pos.log10(), hi.log10()),
        Scaling::Log10 => return Err(Error::invalid(format!("--log on field '{field}', which has no positive value"))),
        Scaling::Linear => (lo, hi),
    };
    let full = if full.1 > full.0 { full } else { (full.0 - 0.5, full.1 + 0.5) };
    let (blo, bhi) = s.bounds.unwrap_or(full);
    fault::enter("render", me)?;
    let mut hist = tel.time("render", || histogram(vol, scaling, blo, bhi, s.bins, s.weight));
    let mut v = hist.to_vec();
    comm.allreduce(&mut v, ReduceOp::Sum)?;
    hist.set_from_vec(&v);
    // The quantiles describe the data, not the bounds: they come from a fine
    // histogram over the data's own range, so bounds far wider than the data
    // (or holding none of it) cannot blur or invent them.
    let mut fine = histogram(vol, scaling, full.0, full.1, QUANTILE_BINS, s.weight);
    let mut v = fine.to_vec();
    comm.allreduce(&mut v, ReduceOp::Sum)?;
    fine.set_from_vec(&v);
    let (q0, q1) = (fine.quantile(0.001), fine.quantile(0.999));
    let in_bounds: f64 = hist.bins.iter().sum();
    let flag = match scaling {
        Scaling::Log10 => "--log",
        Scaling::Linear => "--linear",
    };
    let what = match s.weight {
        Weight::Volume => "volume",
        Weight::Count => "cells",
    };
    let mut summary = String::new();
    summary += &format!(
        "field {field}: min {lo:e}, max {hi:e}, smallest positive {min_pos:e}
"
    );
    summary += &format!(
        "histogram: {} bins over [{blo}, {bhi}] ({}), weight {what}: {:e} in range, {:e} below, {:e} above, {:e} without a value
",
        s.bins,
        if scaling == Scaling::Log10 { "log10" } else { "linear" },
        hist.bins.iter().sum::<f64>(),
        hist.below,
        hist.above,
        hist.invalid
    );
    summary += &format!(
        "recommended: {flag} --bounds {:.6},{:.6} (the full range; 99.8% of the {what} lies in [{q0:.6}, {q1:.6}]){}
",
        full.0,
        full.1,
        if s.scaling.is_none() {
            if wide {
                " -- log10: the field is positive over two decades or more"
            } else if positive {
                " -- linear: the field spans less than two decades"
            } else {
                " -- linear: the field has values <= 0"
            }
        } else {
            ""
        }
    );
    if s.bounds.is_some() && in_bounds <= 0.0 {
        summary += &format!(
            "warning: no cell value lies in --bounds {blo},{bhi}; the data spans [{:.6}, {:.6}] ({})\n",
            full.0,
            full.1,
            if scaling == Scaling::Log10 { "log10" } else { "linear" }
        );
    }
    tel.time("write", || -> Result<()> {
        outputs.begin(comm)?;
        if me == 0 {
            if let Some(p) = &s.output {
                let tf = match &s.tf {
                    Some(spec) => transfer::parse_spec(spec, (blo, bhi), s.grey_opacity)?,
                    None => {
                        crate::transfer::default_tf((blo, bhi), s.grey_opacity, s.bounds.is_none().then_some((q0, q1)))?
                    }
                };
                let title = format!(
                    "{field} ({})",
                    p.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default()
                );
                crate::tfhelper::plot(outputs.tmp("-o"), &hist, &tf, &title)?;
            }
            if s.csv.is_some() {
                let w = (bhi - blo) / s.bins as f64;
                let mut text = String::from("lo,hi,weight\n");
                for (i, b) in hist.bins.iter().enumerate() {
                    text += &format!("{:.17e},{:.17e},{:.17e}\n", blo + w * i as f64, blo + w * (i + 1) as f64, b);
                }
                let tmp = outputs.tmp("--csv");
                std::fs::write(tmp, text).map_err(|e| Error::Io { path: tmp.to_path_buf(), message: e.to_string() })?;
            }
        }
        outputs.commit(comm)
    })?;
    tel.bricks = vol.tree.bricks.len();
    tel.cells = vol.tree.num_cells();
    tel.bytes_read = scene.dataset().source.bytes_read();
    tel.os_bytes_read = crate::telemetry::os_bytes_read();
    tel.phases.push(("total", t_all.elapsed().as_secs_f64()));
    Ok(TfOutcome { histogram: hist, extrema: (lo, hi, min_pos), summary, telemetry: tel })
}

/// Bins of the histogram over the data's own range that `tf`'s quantiles
/// come from (their resolution: 1/4096 of the range).
const QUANTILE_BINS: usize = 4096;
