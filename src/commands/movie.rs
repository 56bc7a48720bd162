//! `brickcast movie`: frames of one prepared scene along an orbit, a zoom
//! or a keyframed path (the data read and the bricks built once), written
//! as numbered PNG and `.npy` files and encoded into an MP4 with ffmpeg.
//! `--frame-groups G` splits the ranks into G groups that each render
//! every G-th frame.

use super::render::{absorb_prepare, ineffective_settings, report_scene, PngStyle, RenderOutcome};
use super::{absorb, input_files, open_dataset, warn_if_empty, Outputs};
use crate::camera::Lens;
use crate::comm::Comm;
use crate::error::{Error, Result};
use crate::frame::FrameOptions;
use crate::image::RgbaImage;
use crate::output;
use crate::output::plan::Kind;
use crate::scene::{PrepareOptions, Scene};
use crate::settings::ffmpeg_limit;
use crate::settings::{frame_path, movie_cameras, IoMode, MovieSettings, RenderSettings};
use crate::telemetry::Telemetry;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Render a movie: load, decompose and build the bricks once, then render,
/// composite and write every frame (`-o`/`--raw` are frame patterns such as
/// `DIR/frame_%04d.png`), and make an MP4 with `ffmpeg` when it is on the
/// PATH (else print the command that would).
pub fn movie(world: &dyn Comm, s: &RenderSettings, m: &MovieSettings) -> Result<RenderOutcome> {
    let comm = world;
    let mut tel = Telemetry::default();
    let t_all = std::time::Instant::now();
    let me = comm.rank();
    if s.stereo.is_some() {
        return Err(Error::invalid("--stereo is not available for movies yet: render the eyes as two movies"));
    }
    if s.tf_plot.is_some() {
        return Err(Error::invalid(
            "--tf-plot is for single renders: plot a movie's transfer function with brickcast tf",
        ));
    }
    if s.data.metrics.is_some() {
        return Err(Error::invalid("--metrics is for render and project (a movie's table is printed per run)"));
    }
    if s.exr.is_some() || s.metadata.sidecar.is_some() {
        return Err(Error::invalid(
            "--exr and --metadata are for single renders (a movie's frames carry their metadata in PNG text chunks)",
        ));
    }
    if m.frame_groups > 1 && s.data.io == IoMode::Collective {
        return Err(Error::invalid(
            "--io collective needs the MPI world, and --frame-groups splits it: use one of them",
        ));
    }
    let (ds, field) = open_dataset(comm, &s.data, &mut tel)?;
    let cams = movie_cameras(s, m, &ds.hierarchy)?;
    if me == 0 {
        for w in ineffective_settings(s) {
            tracing::warn!("{w}");
        }
        if !m.keyframes.is_empty() && (s.camera.position.is_some() || s.camera.fov.is_some()) {
            tracing::warn!(
                "--position and --fov have no effect beside [[movie.keyframe]] paths (the keyframes set them)"
            );
        }
    }
    let frames: Vec<usize> = match m.only_frame {
        Some(i) if i >= cams.len() => {
            return Err(Error::invalid(format!("--frame {i}: the movie has frames 0 to {}", cams.len() - 1)))
        }
        Some(i) => vec![i],
        None => (0..cams.len()).collect(),
    };
    let (nx, ny) = cams[0].resolution();
    let tile = s.tile_size.max(1);
    if nx * ny > tile * tile {
        return Err(Error::invalid(format!(
            "movies render frames of up to --tile-size^2 pixels ({nx}x{ny} is larger): raise --tile-size"
        )));
    }
    // Frame groups: the ranks split into G groups of consecutive ranks;
    // each holds the whole decomposition over its ranks and renders every
    // G-th frame.
    let g_count = m.frame_groups.max(1);
    if g_count > world.size() {
        return Err(Error::invalid(format!(
            "--frame-groups {g_count}: more groups than the {} rank(s) of this job",
            world.size()
        )));
    }
    let my_group = world.rank() * g_count / world.size();
    let members: Vec<usize> = (0..world.size()).filter(|r| r * g_count / world.size() == my_group).collect();
    let sub;
    let comm: &dyn Comm = if g_count == 1 {
        world
    } else {
        sub = crate::comm::SubComm::new(world, members)?;
        &sub
    };
    let frames: Vec<usize> =
        frames.into_iter().enumerate().filter(|(k, _)| k % g_count == my_group).map(|x| x.1).collect();
    // Every frame's outputs and the MP4 are validated before any data is
    // read: the patterns first, then (the frames' directory made if
    // missing, and removed again if validation fails) the first frame's
    // files in full and every frame's name against the inputs.
    let mut tf_files: Vec<PathBuf> = s.tf.as_deref().map(crate::transfer::spec_files).unwrap_or_default();
    tf_files.extend(s.tf_file.iter().cloned());
    let inputs = input_files(&ds, &s.data, &tf_files);
    let frame_list = |i: usize| -> Result<Vec<(&'static str, PathBuf, Kind)>> {
        let mut l = Vec::new();
        if let Some(p) = &s.output {
            l.push(("-o", frame_path(p, i)?, Kind::Png));
        }
        if let Some(p) = &s.raw {
            l.push(("--raw", frame_path(p, i)?, Kind::Npy));
        }
        Ok(l)
    };
    frame_list(0)?;
    let mp4 = match (&s.output, m.no_mp4 || m.only_frame.is_some()) {
        (Some(p), false) => Some(match &m.mp4 {
            Some(x) => x.clone(),
            None => {
                let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                let stem = name.split('%').next().unwrap_or("movie").trim_end_matches(['_', '-', '.']).to_string();
                p.with_file_name(format!("{}.mp4", if stem.is_empty() { "movie" } else { &stem }))
            }
        }),
        _ => None,
    };
    {
        let first = frame_list(frames.first().copied().unwrap_or(0))?;
        let mut list: Vec<(&'static str, &Path, Kind)> = first.iter().map(|(f, p, k)| (*f, p.as_path(), *k)).collect();
        if let Some(x) = &mp4 {
            list.push(("--mp4", x.as_path(), Kind::Mp4));
        }
        crate::output::plan::OutputPlan::new(&list, &inputs, std::process::id() as u64)?.discard();
        // Every frame against the inputs: one canonical directory per
        // pattern, names compared by path (linear in the frames); a frame
        // file that exists already (a symlink, a hard link, a read-only
        // file) is checked in full, as the first frame's were.
        let canon_inputs: std::collections::HashSet<PathBuf> =
            inputs.iter().filter_map(|p| std::fs::canonicalize(p).ok()).collect();
        for (flag, kind, p) in [("-o", Kind::Png, &s.output), ("--raw", Kind::Npy, &s.raw)] {
            let Some(p) = p else { continue };
            let dir = p.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
            let Ok(cdir) = std::fs::canonicalize(dir) else { continue };
            for &i in &frames {
                let f = frame_path(p, i)?;
                if canon_inputs.contains(&cdir.join(f.file_name().unwrap_or_default())) {
                    return Err(Error::invalid(format!(
                        "{}: frame {i} would replace an input of this run",
                        f.display()
                    )));
                }
                if std::fs::symlink_metadata(&f).is_ok() {
                    crate::output::plan::OutputPlan::new(
                        &[(flag, f.as_path(), kind)],
                        &inputs,
                        std::process::id() as u64,
                    )
                    .map_err(|e| Error::invalid(format!("frame {i}: {e}")))?
                    .discard();
                }
            }
        }
    }
    // One exposure for every frame (the default; not for one --frame).
    let one_exposure = s.output.is_some() && !m.frame_exposure && m.only_frame.is_none();
    if one_exposure && comm.rank() == 0 {
        if let Some(p) = &s.output {
            Held::check_space(&frame_path(p, frames.first().copied().unwrap_or(0))?, frames.len(), nx, ny)?;
        }
    }
    let tf = s.transfer_function(&field)?;
    let reqs = s.field_requests(&tf, &field);
    let rank0 = comm.rank() == 0;
    let opts = PrepareOptions {
        purpose: "this movie".into(),
        image_bytes: Some(Arc::new(move |p| crate::budget::image_bytes(nx, ny, tile, p, rank0))),
        ..PrepareOptions::from(&s.data)
    };
    // Every frame must have one compositing order: checked before any read.
    let check = |dec: &crate::decompose::Decomposition| -> Result<()> {
        for &i in &frames {
            crate::frame::rank_order(dec, &cams[i], s.path_unit)?;
        }
        Ok(())
    };
    let scene = Scene::prepare_checked(Arc::new(ds), &reqs, comm, opts, &check)?;
    absorb_prepare(&mut tel, &scene);
    let resolved = scene.resolve(&tf, s.light)?;
    report_scene(&scene, &resolved, s, &tf)?;
    let fo = s.frame_options();
    // The lines' display scale: measured on the first frame, kept for all.
    let mut line_scale = None;
    let mut first = None;
    let group = if g_count > 1 { format!(" (frame group {my_group})") } else { String::new() };
    let mut progress = crate::progress::Progress::new(frames.len() as u64, "frame", group, comm.rank() == 0);
    let total = frames.len();
    let incomplete = |done: usize| {
        crate::output::plan::temps::set_incomplete(Some(format!(
            "the movie is incomplete: {done} of {total} frame(s) written{}",
            if mp4.is_some() { ", no MP4" } else { "" }
        )))
    };
    incomplete(0);
    // One exposure for the whole movie: the frames are rendered first, each
    // kept on disk beside its PNG (rank 0 of its group), and the PNGs are
    // written once every frame's own exposure is known.
    let mut held: Vec<Held> = Vec::new();
    for (k, &i) in frames.iter().enumerate() {
        let list: Vec<_> = frame_list(i)?.into_iter().filter(|o| !(one_exposure && o.0 == "-o")).collect();
        let mut outputs = Outputs::of(comm, &list, &inputs)?;
        let o = FrameOptions { line_scale, progress: k == 0 && fo.progress, ..fo.clone() };
        let frame = scene.render_resolved(&resolved, &cams[i], &o)?;
        absorb(&mut tel, &frame.telemetry);
        line_scale = frame.line_scale;
        let imgs: Vec<&RgbaImage> = frame.image().into_iter().collect();
        tel.time("write", || -> Result<()> {
            outputs.begin(comm)?;
            if let Some(img) = imgs.first() {
                if let Some(p) = &s.output {
                    let dest = frame_path(p, i)?;
                    let style = PngStyle::of(s, &frame);
                    if one_exposure {
                        held.push(Held::keep(i, dest, style, img)?);
                    } else {
                        write_frame_png(s, comm, &style, outputs.tmp("-o"), &dest, img, i, &field)?;
                    }
                }
                if let Some(p) = &s.raw {
                    output::write_rgba_npy_file(outputs.tmp("--raw"), &frame_path(p, i)?, img)?;
                }
            }
            outputs.commit(comm)
        })?;
        progress.done(k as u64 + 1);
        if !one_exposure {
            incomplete(k + 1);
        }
        if let Some(img) = imgs.first() {
            warn_if_empty(&format!("frame {i}"), &img.data, 4);
        }
        if first.is_none() {
            first = frame.into_image();
        }
    }
    if one_exposure {
        // The largest of the frames' own exposures, per channel, over every
        // frame group: the same for any P and grouping.
        let mut k = [0.0f64; 3];
        for h in &held {
            k.iter_mut().zip(h.scales).for_each(|(a, b)| *a = a.max(b));
        }
        world.allreduce(&mut k, crate::comm::ReduceOp::Max)?;
        if me == 0 && !s.data.quiet {
            tracing::info!("one exposure for the movie's {total} frames: {:e}", k[0].max(k[1]).max(k[2]));
        }
        let mut held = held.into_iter();
        for (k_done, &i) in frames.iter().enumerate() {
            let list: Vec<_> = frame_list(i)?.into_iter().filter(|o| o.0 == "-o").collect();
            let mut outputs = Outputs::of(comm, &list, &inputs)?;
            tel.time("write", || -> Result<()> {
                outputs.begin(comm)?;
                if comm.rank() == 0 {
                    let h = held.next().expect("a held frame for each of the group's frames");
                    debug_assert_eq!(h.frame, i);
                    let img = h.take(nx, ny)?;
                    let style = h.style.with_scales(k);
                    write_frame_png(s, comm, &style, outputs.tmp("-o"), &h.dest, &img, i, &field)?;
                }
                outputs.commit(comm)
            })?;
            incomplete(k_done + 1);
        }
    }
    world.barrier()?;
    if let (Some(mp4), Some(pattern), 0) = (&mp4, &s.output, me) {
        // Without ffmpeg the command is printed instead.
        let _made = crate::output::mp4::make_mp4(
            pattern,
            mp4,
            m.fps,
            &inputs,
            m.mp4_timeout.unwrap_or_else(|| ffmpeg_limit(total)),
            !s.data.quiet,
        )?;
    }
    crate::output::plan::temps::set_incomplete(None);
    tel.bytes_read = scene.dataset().source.bytes_read();
    tel.os_bytes_read = crate::telemetry::os_bytes_read();
    tel.phases.push(("total", t_all.elapsed().as_secs_f64()));
    Ok(RenderOutcome { image: first, telemetry: tel, tf: resolved.color.clone() })
}

/// Write frame `i`'s PNG (`tmp`, for `dest`) in `style`, with the run's
/// record in its text chunks.
#[allow(clippy::too_many_arguments)]
fn write_frame_png(
    s: &RenderSettings,
    comm: &dyn Comm,
    style: &PngStyle,
    tmp: &Path,
    dest: &Path,
    img: &RgbaImage,
    i: usize,
    field: &str,
) -> Result<()> {
    style.write(tmp, dest, img)?;
    let mut rec = crate::output::metadata::record(
        &s.metadata,
        &s.data.dataset,
        field,
        comm.size(),
        rayon::current_num_threads(),
        &[],
        std::slice::from_ref(&dest.to_path_buf()),
    );
    rec["frame"] = serde_json::json!(i);
    crate::output::metadata::emit(&rec, &[tmp], None)
}

/// A rendered frame kept on disk until the movie's exposure is known: its
/// float32 RGBA in a temporary file beside its PNG (removed by a failure or
/// a signal like every temporary), with its own exposure and PNG style.
struct Held {
    frame: usize,
    dest: PathBuf,
    file: PathBuf,
    style: PngStyle,
    scales: [f64; 3],
}

impl Held {
    fn spill_name(dest: &Path) -> PathBuf {
        let name = dest.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        dest.with_file_name(format!(".{name}.frame-{}", std::process::id()))
    }

    fn keep(frame: usize, dest: PathBuf, style: PngStyle, img: &RgbaImage) -> Result<Held> {
        use std::io::Write;
        let file = Self::spill_name(&dest);
        let io = |e: std::io::Error| Error::Io { path: file.clone(), message: e.to_string() };
        let mut f = std::io::BufWriter::new(crate::output::plan::temps::create(&file).map_err(io)?);
        f.write_all(bytemuck::cast_slice(&img.data)).map_err(io)?;
        f.into_inner().map_err(|e| io(e.into_error()))?.sync_data().map_err(io)?;
        let scales = style.scales(img);
        Ok(Held { frame, dest, file, style, scales })
    }

    /// The frame back, its file removed.
    fn take(&self, width: usize, height: usize) -> Result<RgbaImage> {
        let io = |e: std::io::Error| Error::Io { path: self.file.clone(), message: e.to_string() };
        let bytes = std::fs::read(&self.file).map_err(io)?;
        if bytes.len() != width * height * 16 {
            return Err(Error::Io { path: self.file.clone(), message: "a held frame changed size".into() });
        }
        let data: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes);
        let _ = std::fs::remove_file(&self.file);
        crate::output::plan::temps::unregister(&self.file);
        Ok(RgbaImage { width, height, data })
    }

    /// Refuse, before anything is read, a movie whose held frames would not
    /// fit on the frames' file system.
    fn check_space(first: &Path, frames: usize, nx: usize, ny: usize) -> Result<()> {
        let dir = first.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let need = (frames * nx * ny * 16) as u64;
        let Ok(c) = std::ffi::CString::new(dir.as_os_str().as_encoded_bytes()) else { return Ok(()) };
        // SAFETY: statvfs fills the zeroed struct from a valid C path.
        let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
        if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
            return Ok(());
        }
        let free = st.f_bavail as u64 * st.f_frsize as u64;
        if need > free {
            return Err(Error::invalid(format!(
                "{}: one exposure for the movie keeps its {frames} rendered frames beside the PNGs until all are done ({:.2} GB), and only {:.2} GB are free there: free space, or give --frame-exposure",
                dir.display(),
                need as f64 / 1e9,
                free as f64 / 1e9
            )));
        }
        Ok(())
    }
}
