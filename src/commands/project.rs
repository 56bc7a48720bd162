//! `brickcast project`: an off-axis projection of one field (optionally
//! weighted), written as a colour-mapped PNG, a float32 `.npy` and a
//! float64 FITS image.

use super::metrics::{metrics_outputs, write_metrics};
use super::render::absorb_prepare;
use super::{absorb, input_files, open_dataset, warn_if_empty, Outputs};
use crate::amr::Dataset;
use crate::camera::Lens;
use crate::comm::Comm;
use crate::error::{Error, Result};
use crate::frame::{FrameOptions, FramePixels, ProjectRequest};
use crate::image::ScalarImage;
use crate::output;
use crate::output::plan::Kind;
use crate::raycast::{self, ProjectMethod};
use crate::scene::{PrepareOptions, Scene};
use crate::settings::ProjectSettings;
use crate::telemetry::Telemetry;
use crate::transfer::Colormap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// What a projection produced (rank 0 holds the image of an untiled one).
pub struct ProjectOutcome {
    pub image: Option<ScalarImage>,
    pub telemetry: Telemetry,
}

/// Off-axis projection: `sum f dl` or `sum f w dl / sum w dl` per pixel.
pub fn project(comm: &dyn Comm, s: &ProjectSettings) -> Result<ProjectOutcome> {
    let mut tel = Telemetry::default();
    let t_all = std::time::Instant::now();
    let me = comm.rank();
    s.data.one_field("a projection")?;
    let (ds, field) = open_dataset(comm, &s.data, &mut tel)?;
    let weight = s.weight.as_deref().map(|w| ds.hierarchy.resolve_field(w)).transpose()?;
    let cam = s.camera.resolve(&ds.hierarchy)?;
    let list: Vec<(&'static str, PathBuf, Kind)> = [
        ("-o", &s.output, Kind::Png),
        ("--raw", &s.raw, Kind::Npy),
        ("--fits", &s.fits, Kind::Fits),
        ("--metadata", &s.metadata.sidecar, Kind::Json),
    ]
    .into_iter()
    .filter_map(|(f, p, k)| p.clone().map(|p| (f, p, k)))
    .collect();
    let inputs = input_files(&ds, &s.data, &[]);
    let mut outputs = Outputs::of(comm, &list, &inputs)?;
    let metrics = metrics_outputs(comm, &s.data, &inputs, &list.iter().map(|o| o.1.clone()).collect::<Vec<_>>())?;
    let (nx, ny) = cam.resolution();
    let tile = s.tile_size.max(1);
    let tiled = nx * ny > tile * tile;
    if tiled && s.output.is_none() && s.raw.is_none() && s.fits.is_none() {
        return Err(Error::invalid(format!(
            "a projection of more than --tile-size^2 pixels ({nx}x{ny}) is written as it is made: give -o OUT.png, --raw OUT.npy and/or --fits OUT.fits"
        )));
    }
    if tiled && s.colorbar {
        return Err(Error::invalid(format!(
            "--colorbar draws on images of up to --tile-size^2 pixels ({nx}x{ny} is larger): raise --tile-size"
        )));
    }
    // Tiled: rank 0 holds one tile's sums and one strip of the PNG at a time.
    let (bx, by) = if tiled { (tile.min(nx), tile.min(ny)) } else { (nx, ny) };
    let req = ProjectRequest { field: field.clone(), weight: weight.clone(), options: s.options };
    let ds = Arc::new(ds);
    let opts = PrepareOptions {
        purpose: "this projection".into(),
        image_bytes: Some(Arc::new(move |_| crate::budget::projection_image_bytes(bx, by, me == 0))),
        ..PrepareOptions::from(&s.data)
    };
    let check = |_: &crate::decompose::Decomposition| -> Result<()> {
        if s.options.method != ProjectMethod::Integrate && weight.is_some() {
            return Err(Error::invalid("--weight weights the line integral: not with --method max or min"));
        }
        Ok(())
    };
    let scene = Scene::prepare_checked(ds.clone(), &req.fields(), comm, opts, &check)?;
    absorb_prepare(&mut tel, &scene);
    let bad =
        scene.extrema(&field)?.nonfinite + weight.as_ref().map_or(Ok(0), |w| scene.extrema(w).map(|e| e.nonfinite))?;
    if me == 0 && bad > 0 {
        tracing::warn!(
            "{} non-finite cell values (NaN, infinite or beyond float32) in '{field}'{}: those cells are left out of the line integrals",
            bad as f64,
            weight.as_ref().map(|w| format!(" or '{w}'")).unwrap_or_default()
        );
    }
    // A tiled projection keeps its values beside the outputs.
    let spill_dir =
        [&s.output, &s.fits, &s.raw].into_iter().flatten().next().map(|beside| {
            beside.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new(".")).to_path_buf()
        });
    let fo = FrameOptions { tile_size: tile, progress: !s.data.quiet, spill_dir, ..FrameOptions::default() };
    let frame = scene.project(&cam, &req, &fo)?;
    absorb(&mut tel, &frame.telemetry);
    let tel_so_far = tel.clone();
    let image = match frame.pixels {
        FramePixels::Values(image) => {
            tel.time("write", || -> Result<()> {
                outputs.begin(comm)?;
                if let Some(img) = &image {
                    if let Some(p) = &s.output {
                        let title = s.colorbar.then(|| projection_title(&field, weight.as_deref(), s.options));
                        output::write_scalar_png_file_bar(
                            outputs.tmp("-o"),
                            p,
                            img,
                            &Colormap::by_name(&s.cmap)?,
                            title.as_deref(),
                        )?;
                    }
                    if let Some(p) = &s.raw {
                        output::write_scalar_npy_file(outputs.tmp("--raw"), p, img)?;
                    }
                    if let Some(p) = &s.fits {
                        let h = fits_header(s, &ds, &field, weight.as_deref())?;
                        crate::output::metadata::write_fits_file(outputs.tmp("--fits"), p, img, &h)?;
                    }
                }
                outputs.write_metadata(comm, &s.metadata, &s.data.dataset, &field, &tel_so_far, &["-o"])?;
                outputs.commit(comm)
            })?;
            image
        }
        FramePixels::Store(store) => {
            tel.time("write", || -> Result<()> {
                outputs.begin(comm)?;
                if let Some(st) = &store {
                    let read_rows = |r0: usize, n: usize| st.read_rows(nx, r0, n);
                    if let Some(p) = &s.raw {
                        output::write_scalar_npy_streamed(outputs.tmp("--raw"), p, nx, ny, tile, &read_rows)?;
                    }
                    if let Some(p) = &s.output {
                        let cmap = Colormap::by_name(&s.cmap)?;
                        output::write_scalar_png_streamed(
                            outputs.tmp("-o"),
                            p,
                            nx,
                            ny,
                            tile,
                            &read_rows,
                            st.min_positive,
                            st.max,
                            &cmap,
                        )?;
                    }
                    if let Some(p) = &s.fits {
                        let h = fits_header(s, &ds, &field, weight.as_deref())?;
                        crate::output::metadata::write_fits_streamed(
                            outputs.tmp("--fits"),
                            p,
                            nx,
                            ny,
                            tile,
                            &read_rows,
                            &h,
                        )?;
                    }
                }
                drop(store);
                outputs.write_metadata(comm, &s.metadata, &s.data.dataset, &field, &tel_so_far, &["-o"])?;
                outputs.commit(comm)
            })?;
            None
        }
        _ => unreachable!("a projection holds values"),
    };
    tel.bytes_read = ds.source.bytes_read();
    tel.os_bytes_read = crate::telemetry::os_bytes_read();
    tel.phases.push(("total", t_all.elapsed().as_secs_f64()));
    write_metrics(comm, metrics, "project", &s.data, (nx, ny), tile, &tel)?;
    if let Some(img) = &image {
        warn_if_empty("the projection", &img.data, 1);
    }
    Ok(ProjectOutcome { image, telemetry: tel })
}

/// The FITS header of a projection.
fn fits_header(
    s: &ProjectSettings,
    ds: &Dataset,
    field: &str,
    weight: Option<&str>,
) -> Result<crate::output::metadata::FitsHeaderOwned> {
    let plane = s.camera.resolve_plane(&ds.hierarchy)?;
    let po = s.options;
    let method = match po.method {
        ProjectMethod::Integrate if po.interpolate.is_some() => "integrate (trilinear)",
        ProjectMethod::Integrate => "integrate",
        ProjectMethod::Max => "max",
        ProjectMethod::Min => "min",
    };
    let units = match (weight, po.method) {
        (None, ProjectMethod::Integrate) => "code units x code_length",
        _ => "code units",
    };
    Ok(crate::output::metadata::FitsHeaderOwned {
        field: field.to_string(),
        weight: weight.map(str::to_string),
        method: method.to_string(),
        units: units.to_string(),
        center: plane.center.to_array(),
        normal: plane.normal.to_array(),
        north: plane.up.to_array(),
        width: plane.width,
        depth: plane.depth,
        dataset: s.data.dataset.clone(),
    })
}

/// What a projection's pixels hold, with units (code units: the frontends
/// record no unit system brickcast converts).
fn projection_title(field: &str, weight: Option<&str>, po: raycast::ProjectOptions) -> String {
    match (po.method, weight) {
        (ProjectMethod::Integrate, None) => format!("int {field} dl (code units x length)"),
        (ProjectMethod::Integrate, Some(w)) => format!("{field}, {w}-weighted (code units)"),
        (ProjectMethod::Max, _) => format!("max {field} (code units)"),
        (ProjectMethod::Min, _) => format!("min {field} (code units)"),
    }
}
