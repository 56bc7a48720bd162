//! `brickcast render`: one image (or a stereo pair) of a dataset, written
//! as PNG, `.npy` and EXR, with the transfer function's plot and the run's
//! metadata.

use super::metrics::{metrics_outputs, write_metrics};
use super::{absorb, input_files, open_dataset, warn_if_empty, Outputs};
use crate::camera::{Camera, Lens};
use crate::comm::Comm;
use crate::error::{Error, Result};
use crate::frame::{Frame, FrameOptions, FramePixels};
use crate::image::RgbaImage;
use crate::output;
use crate::output::plan::Kind;
use crate::raycast;
use crate::scene::{FieldRequest, HistogramRequest, PrepareOptions, Resolved, Scene, Values};
use crate::settings::{CameraSettings, LensKind, RenderSettings, Stereo, StereoMode};
use crate::telemetry::Telemetry;
use crate::transfer::{ColorTransferFunction, TransferFunction};
use crate::volume::Scaling;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// What a render produced (rank 0 holds the image).
pub struct RenderOutcome {
    pub image: Option<RgbaImage>,
    pub telemetry: Telemetry,
    /// The single-field transfer function (`None` for multivariate ones).
    pub tf: Option<ColorTransferFunction>,
}

impl RenderSettings {
    /// Whether the PNG takes an exposure per channel: a projection transfer
    /// function (`--tf projection`) integrates a different field in each
    /// channel, in its own units, so one exposure for all three would leave
    /// the fainter ones black.
    pub fn per_channel_exposure(&self) -> bool {
        self.tf_file.is_none()
            && self.tf.as_deref().is_some_and(|t| crate::transfer::multi::ProjectionSpec::parse(t).is_some())
    }

    /// The frame options these settings ask for.
    pub fn frame_options(&self) -> FrameOptions {
        FrameOptions {
            samples_per_cell: self.samples_per_cell,
            path_unit: self.path_unit,
            skip_empty: self.skip_empty,
            early_termination: self.early_termination,
            preintegrate: self.preintegrate,
            simd: self.simd,
            light: self.light,
            annotations: self.annotations.clone(),
            sigma_clip: self.sigma_clip,
            line_scale: None,
            composite: self.composite,
            tile_size: self.tile_size,
            progress: !self.data.quiet,
            pool: None,
            spill_dir: None,
        }
    }

    /// The transfer function these settings give (parsed once), with
    /// `field` as the render's field. Refuses `--tf-plot` and `--colorbar`
    /// with a transfer function of several fields.
    pub fn transfer_function(&self, field: &str) -> Result<TransferFunction> {
        let fields = self.data.field_list();
        let tf = TransferFunction::parse(
            self.tf.as_deref(),
            self.tf_file.as_deref(),
            &fields,
            self.scaling,
            self.bounds,
            self.grey_opacity,
        )?;
        let tf = match tf {
            TransferFunction::Color { scaling, spec, bounds, grey_opacity, .. } => {
                TransferFunction::Color { field: Some(field.to_string()), scaling, spec, bounds, grey_opacity }
            }
            other => other,
        };
        if self.preintegrate && (!tf.is_single_field() || self.light.is_some()) {
            return Err(Error::invalid(crate::raycast::PREINTEGRATE_SCOPE));
        }
        if !tf.is_single_field() && self.tf_plot.is_some() {
            return Err(Error::invalid(
                "--tf-plot plots a single-field transfer function: not with --tf-file, --tf planck or --tf projection",
            ));
        }
        if !tf.is_single_field() && self.annotations.colorbar {
            return Err(Error::invalid(
                "--colorbar shows a single-field transfer function: not with --tf-file, --tf planck or --tf projection",
            ));
        }
        Ok(tf)
    }

    /// The scene fields of `tf`, with the `--tf-plot` histogram on the first.
    pub(super) fn field_requests(&self, tf: &TransferFunction, field: &str) -> Vec<FieldRequest> {
        tf.fields(field)
            .into_iter()
            .enumerate()
            .map(|(i, (name, scaling))| FieldRequest {
                name,
                scaling,
                values: Values::Vertices,
                histogram: (i == 0 && self.tf_plot.is_some() && tf.is_single_field())
                    .then_some(HistogramRequest { bounds: self.bounds, bins: 128 }),
            })
            .collect()
    }
}

/// Warnings for settings that have no effect (rank 0 logs them once).
pub fn ineffective_settings(s: &RenderSettings) -> Vec<String> {
    let mut w = Vec::new();
    let c = &s.camera;
    if c.lens == LensKind::Spherical && c.fov.is_some() {
        w.push("--fov has no effect on the spherical lens (it always covers the full sphere)".to_string());
    }
    if c.lens != LensKind::Perspective && c.lens != LensKind::PlaneParallel && c.width.is_some() && !c.yt_lens {
        w.push("--width has no effect on the fisheye and spherical lenses".to_string());
    }
    let a = &s.annotations;
    if !a.any() && (a.width != 1.5 || a.alpha != 1.0) {
        w.push(
            "--line-width and --line-alpha have no effect without --draw-domain, --draw-grids or --draw-axes".into(),
        );
    }
    if a.colorbar && s.output.is_none() {
        w.push("--colorbar is drawn on the PNG only: give -o OUT.png (--raw keeps the rendered values)".into());
    }
    w
}

/// The files a render writes, with the flag that names each: `-o` and
/// `--raw`, or for a stereo pair each with `_left` and `_right` added to
/// the file stem.
pub fn render_outputs(s: &RenderSettings) -> Vec<(&'static str, PathBuf, Kind)> {
    let mut list: Vec<(&'static str, PathBuf, Kind)> = Vec::new();
    let eye_path = |p: &Path, eye: &str| -> PathBuf {
        let stem = p.file_stem().map(|x| x.to_string_lossy().into_owned()).unwrap_or_default();
        let ext = p.extension().map(|x| format!(".{}", x.to_string_lossy())).unwrap_or_default();
        p.with_file_name(format!("{stem}_{eye}{ext}"))
    };
    let pair = matches!(s.stereo, Some(Stereo { mode: StereoMode::Pair, .. }));
    for (flag, path, kind) in [("-o", &s.output, Kind::Png), ("--raw", &s.raw, Kind::Npy), ("--exr", &s.exr, Kind::Exr)]
    {
        if let Some(p) = path {
            if pair {
                let (l, r) = match flag {
                    "-o" => ("-o (left eye)", "-o (right eye)"),
                    "--raw" => ("--raw (left eye)", "--raw (right eye)"),
                    _ => ("--exr (left eye)", "--exr (right eye)"),
                };
                list.push((l, eye_path(p, "left"), kind));
                list.push((r, eye_path(p, "right"), kind));
            } else {
                list.push((flag, p.clone(), kind));
            }
        }
    }
    if let Some(p) = &s.tf_plot {
        list.push(("--tf-plot", p.clone(), Kind::Png));
    }
    if let Some(p) = &s.metadata.sidecar {
        list.push(("--metadata", p.clone(), Kind::Json));
    }
    list
}

/// The eyes of a render: one camera, or a stereo pair's two.
fn eyes(s: &RenderSettings, cam: &Camera, h: &crate::amr::Hierarchy) -> Result<Vec<Camera>> {
    match s.stereo {
        None => Ok(vec![cam.clone()]),
        Some(st) => {
            let sep = match st.separation {
                Some(d) => d,
                None => s.camera.resolve_plane(h)?.width.0 / 200.0,
            };
            if !(sep > 0.0 && sep.is_finite()) {
                return Err(Error::invalid(format!("--eye-separation {sep}: must be a finite positive length")));
            }
            [-0.5 * sep, 0.5 * sep]
                .iter()
                .map(|&o| CameraSettings { eye_offset: o, ..s.camera.clone() }.resolve(h))
                .collect()
        }
    }
}

/// Log what a scene's transfer function is (rank 0), and warn about
/// non-finite cells and `--log` on a field with values <= 0.
pub(super) fn report_scene(scene: &Scene, r: &Resolved, s: &RenderSettings, tf: &TransferFunction) -> Result<()> {
    if scene.comm().rank() != 0 {
        return Ok(());
    }
    match tf {
        TransferFunction::Color { .. } | TransferFunction::Table { .. } => {
            let field = &r.field;
            let ext = scene.extrema(field)?;
            if let Some(bounds) = r.color.as_ref().map(|c| c.x_bounds).filter(|_| tf.wants_bulk()) {
                if let Some((a, b)) = scene.known_bulk(field, r.scaling, bounds) {
                    tracing::info!(
                        "default transfer function: 8 inferno layers over [{a:.6}, {b:.6}]{}, where 99.8% of the volume of '{field}' lies; the table spans [{:.6}, {:.6}]",
                        if r.scaling == Scaling::Log10 { " (log10)" } else { "" },
                        bounds.0,
                        bounds.1
                    );
                }
            }
            if ext.nonfinite > 0 {
                tracing::warn!(
                    "field '{field}' holds {} non-finite cell values (NaN or infinite): they are rendered as empty",
                    ext.nonfinite as f64
                );
            }
            if s.scaling == Some(Scaling::Log10) && ext.min <= 0.0 {
                tracing::warn!(
                    "--log on field '{field}' whose minimum is {:e}: its cells <= 0 have no logarithm and render as empty",
                    ext.min
                );
            }
        }
        _ => {
            if let Some(mv) = r.multivariate() {
                tracing::info!(
                    "multivariate transfer function: {} field(s) [{}], {} table(s), {}",
                    mv.fields.len(),
                    mv.fields
                        .iter()
                        .map(|f| if f.log { format!("log10 {}", f.name) } else { f.name.clone() })
                        .collect::<Vec<_>>()
                        .join(", "),
                    mv.tables.len(),
                    if mv.emission_only {
                        "emission only"
                    } else if mv.grey_opacity {
                        "grey opacity"
                    } else if mv.extinction {
                        "per-channel, with extinction"
                    } else {
                        "per-channel"
                    }
                );
            }
        }
    }
    Ok(())
}

/// What the PNG writer needs of a render's settings and its (first)
/// frame: the display scale (the lines', when lines are drawn; else
/// `--sigma-clip` or the maximum), the bit depth, and the colorbar when
/// one is asked for.
pub(super) struct PngStyle {
    line_scale: Option<f64>,
    sigma_clip: Option<f64>,
    png16: bool,
    display: output::Display,
    /// An exposure per channel (a projection transfer function).
    per_channel: bool,
    /// The colorbar's transfer function and title.
    colorbar: Option<(ColorTransferFunction, String)>,
    /// Exposures given (a movie's), instead of the image's own.
    fixed: Option<[f64; 3]>,
}

impl PngStyle {
    pub(super) fn of(s: &RenderSettings, frame: &Frame) -> PngStyle {
        let colorbar = frame.color_tf.as_ref().filter(|_| s.annotations.colorbar).map(|tf| {
            let field = &frame.field;
            let title = match frame.scaling {
                Scaling::Log10 => format!("log10 {field} (code units)"),
                Scaling::Linear => format!("{field} (code units)"),
            };
            (tf.clone(), title)
        });
        PngStyle {
            line_scale: frame.line_scale,
            sigma_clip: s.sigma_clip,
            png16: s.png16,
            display: s.display,
            per_channel: s.per_channel_exposure(),
            colorbar,
            fixed: None,
        }
    }

    /// The exposures (display scales) `write` gives `img`, per channel.
    pub(super) fn scales(&self, img: &RgbaImage) -> [f64; 3] {
        if let Some(k) = self.fixed {
            return k;
        }
        match (self.line_scale, &self.colorbar) {
            (Some(k), _) => [k; 3],
            (None, Some(_)) => [output::display_scale(img, self.sigma_clip); 3],
            (None, None) => output::display_scales(img, self.sigma_clip, self.per_channel),
        }
    }

    /// This style with the exposures `k` (the per-channel largest of the
    /// frames' own [`PngStyle::scales`], so one value three times unless
    /// this style takes one per channel). The lines' scale, when lines are
    /// drawn, stays: it is the same for every frame already.
    pub(super) fn with_scales(mut self, k: [f64; 3]) -> PngStyle {
        if self.line_scale.is_none() {
            self.fixed = Some(k);
        }
        self
    }

    /// Write the PNG of `img` (`tmp`, named `dest` in messages), with the
    /// colorbar overlay when asked.
    pub(super) fn write(&self, tmp: &Path, dest: &Path, img: &RgbaImage) -> Result<()> {
        let Some((tf, title)) = &self.colorbar else {
            return output::write_png_file_scales(tmp, dest, img, self.scales(img), self.png16, self.display);
        };
        let k = self.scales(img)[0];
        let k = if k > 0.0 && k.is_finite() { k } else { 1.0 };
        let mut shown = img.clone();
        crate::overlay::colorbar(&mut shown, tf, title, k);
        output::write_png_file_scaled(tmp, dest, &shown, k, self.png16, self.display)
    }
}

/// Volume render: open, check the outputs, prepare the scene, render each
/// eye, write.
pub fn render(comm: &dyn Comm, s: &RenderSettings) -> Result<RenderOutcome> {
    let mut tel = Telemetry::default();
    let t_all = std::time::Instant::now();
    let me = comm.rank();
    let (ds, field) = open_dataset(comm, &s.data, &mut tel)?;
    let cam = s.camera.resolve(&ds.hierarchy)?;
    if me == 0 {
        for w in ineffective_settings(s) {
            tracing::warn!("{w}");
        }
    }
    let eyes = eyes(s, &cam, &ds.hierarchy)?;
    let (nx, ny) = cam.resolution();
    let tile = s.tile_size.max(1);
    if (s.annotations.any() || s.annotations.colorbar) && nx * ny > tile * tile {
        return Err(Error::invalid(format!(
            "--draw-domain/--draw-grids/--draw-axes/--colorbar render images of up to --tile-size^2 pixels ({nx}x{ny} is larger): raise --tile-size"
        )));
    }
    if s.exr.is_some() && nx * ny > tile * tile {
        return Err(Error::invalid(format!(
            "--exr writes images of up to --tile-size^2 pixels ({nx}x{ny} is larger): raise --tile-size or use --raw"
        )));
    }
    if s.stereo.is_some() && nx * ny > tile * tile {
        return Err(Error::invalid(format!(
            "--stereo renders images of up to --tile-size^2 pixels ({nx}x{ny} is larger): raise --tile-size"
        )));
    }
    let list = render_outputs(s);
    let mut tf_files: Vec<PathBuf> = s.tf.as_deref().map(crate::transfer::spec_files).unwrap_or_default();
    tf_files.extend(s.tf_file.iter().cloned());
    let inputs = input_files(&ds, &s.data, &tf_files);
    let mut outputs = Outputs::of(comm, &list, &inputs)?;
    let metrics = metrics_outputs(comm, &s.data, &inputs, &list.iter().map(|o| o.1.clone()).collect::<Vec<_>>())?;
    let tf = s.transfer_function(&field)?;
    let reqs = s.field_requests(&tf, &field);
    let ds = Arc::new(ds);
    let opts = PrepareOptions {
        purpose: "this render".into(),
        image_bytes: Some(Arc::new(move |p| crate::budget::image_bytes(nx, ny, tile, p, me == 0))),
        ..PrepareOptions::from(&s.data)
    };
    // Every eye must have one compositing order: checked before any read.
    let check = |dec: &crate::decompose::Decomposition| -> Result<()> {
        for c in &eyes {
            crate::frame::rank_order(dec, c, s.path_unit)?;
        }
        Ok(())
    };
    let scene = Scene::prepare_checked(ds.clone(), &reqs, comm, opts, &check)?;
    absorb_prepare(&mut tel, &scene);
    let resolved = scene.resolve(&tf, s.light)?;
    report_scene(&scene, &resolved, s, &tf)?;
    let fo = s.frame_options();
    if me == 0 {
        tracing::debug!("sampling kernel: {}", raycast::kernel_name(&fo.render_options()));
    }
    let image = if nx * ny <= tile * tile {
        let first = scene.render_resolved(&resolved, &eyes[0], &fo)?;
        absorb(&mut tel, &first.telemetry);
        let mut frames = vec![first];
        for eye in &eyes[1..] {
            let o = FrameOptions { line_scale: frames[0].line_scale, progress: false, ..fo.clone() };
            let f = scene.render_resolved(&resolved, eye, &o)?;
            absorb(&mut tel, &f.telemetry);
            frames.push(f);
        }
        // The PNGs' scale and colorbar are the first eye's.
        let style = PngStyle::of(s, &frames[0]);
        // What is written: the image, each eye's, or the eyes side by side
        // or one above the other.
        let mut imgs: Vec<RgbaImage> = frames.into_iter().filter_map(Frame::into_image).collect();
        let written: Vec<(&'static str, &'static str, RgbaImage)> = match s.stereo.map(|st| st.mode) {
            _ if imgs.is_empty() => Vec::new(),
            None => vec![("-o", "--raw", imgs.remove(0))],
            Some(StereoMode::Pair) => {
                let right = imgs.pop().unwrap();
                let left = imgs.pop().unwrap();
                vec![("-o (left eye)", "--raw (left eye)", left), ("-o (right eye)", "--raw (right eye)", right)]
            }
            Some(mode) => vec![("-o", "--raw", RgbaImage::joined(&imgs[0], &imgs[1], mode == StereoMode::SideBySide))],
        };
        let tel_so_far = tel.clone();
        tel.time("write", || -> Result<()> {
            outputs.begin(comm)?;
            let mut pngs = Vec::new();
            for (png_flag, raw_flag, img) in &written {
                if let Some(p) = &s.output {
                    style.write(outputs.tmp(png_flag), p, img)?;
                    pngs.push(*png_flag);
                }
                if let Some(p) = &s.raw {
                    output::write_rgba_npy_file(outputs.tmp(raw_flag), p, img)?;
                }
                if let Some(p) = &s.exr {
                    let flag = raw_flag.replacen("--raw", "--exr", 1);
                    let flag = render_outputs(s).into_iter().find(|o| o.0 == flag).map(|o| o.0).unwrap_or("--exr");
                    crate::output::metadata::write_exr_file(outputs.tmp(flag), p, img)?;
                }
            }
            write_tf_plot(comm, &scene, &resolved, &outputs, s)?;
            outputs.write_metadata(comm, &s.metadata, &s.data.dataset, &field, &tel_so_far, &pngs)?;
            outputs.commit(comm)
        })?;
        written.into_iter().next().map(|w| w.2)
    } else {
        let frame = scene.render_resolved(&resolved, &cam, &fo)?;
        absorb(&mut tel, &frame.telemetry);
        let FramePixels::Bands(pieces) = &frame.pixels else { unreachable!("a tiled render keeps bands") };
        let share = output::distributed::Share { pieces, width: nx, height: ny, grey: frame.grey };
        if me == 0 && s.output.is_some() {
            // Rank 0's PNG strip and the strip it receives.
            tel.peak_image_bytes += (nx * tile * if s.png16 { 6 } else { 3 } * 2) as u64;
        }
        let tel_so_far = tel.clone();
        tel.time("write", || -> Result<()> {
            outputs.begin(comm)?;
            if let Some(p) = &s.output {
                let scales = share.display_scales(comm, s.sigma_clip, s.per_channel_exposure())?;
                output::distributed::write_png(comm, outputs.tmp("-o"), p, &share, scales, s.png16, s.display, tile)?;
            }
            if let Some(p) = &s.raw {
                output::distributed::write_rgba_npy(comm, outputs.tmp("--raw"), p, &share)?;
            }
            write_tf_plot(comm, &scene, &resolved, &outputs, s)?;
            outputs.write_metadata(comm, &s.metadata, &s.data.dataset, &field, &tel_so_far, &["-o"])?;
            outputs.commit(comm)
        })?;
        None
    };
    tel.bytes_read = ds.source.bytes_read();
    tel.os_bytes_read = crate::telemetry::os_bytes_read();
    tel.phases.push(("total", t_all.elapsed().as_secs_f64()));
    tracing::info!(
        "rank {}: kernel sampled {} cell crossings ({} samples); skipped as empty {} cell crossings and {} brick visits; {} rays stopped early",
        comm.rank(),
        tel.kernel.sampled,
        tel.samples,
        tel.kernel.skipped_cells,
        tel.kernel.skipped_bricks,
        tel.kernel.stopped
    );
    write_metrics(comm, metrics, "render", &s.data, (nx, ny), tile, &tel)?;
    if let Some(img) = &image {
        warn_if_empty("the image", &img.data, 4);
    }
    Ok(RenderOutcome { image, telemetry: tel, tf: resolved.color.clone() })
}

/// The preparation's phases and counts in a run's telemetry.
pub(super) fn absorb_prepare(tel: &mut Telemetry, scene: &Scene) {
    let p = scene.telemetry();
    for (name, s) in &p.phases {
        match tel.phases.iter_mut().find(|x| x.0 == *name) {
            Some(x) => x.1 += s,
            None => tel.phases.push((name, *s)),
        }
    }
    tel.builds += p.builds;
    tel.bricks = p.bricks;
    tel.cells = p.cells;
}

/// Write the `--tf-plot` of a render (rank 0).
fn write_tf_plot(comm: &dyn Comm, scene: &Scene, r: &Resolved, outputs: &Outputs, s: &RenderSettings) -> Result<()> {
    if s.tf_plot.is_none() || comm.rank() != 0 {
        return Ok(());
    }
    let hist = scene.bricks_of(&r.field, r.scaling, Values::Vertices)?.histogram.as_ref();
    if let (Some(h), Some(tf)) = (hist, &r.color) {
        crate::tfhelper::plot(outputs.tmp("--tf-plot"), h, tf, &r.field)?;
    }
    Ok(())
}
