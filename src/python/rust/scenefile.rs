//! Scene files from Python: `read_scene` parses one exactly as `brickcast
//! render --scene` (or `movie --scene`) does and hands its settings over;
//! `dump_scene` writes the scene that CLI flags describe, checked as the
//! CLI checks them, as `--dump-scene` writes it (docs/scene.md).

use crate::errors::IntoPy;
use crate::view::PyView;
use brickcast::cli::scene_file;
use brickcast::raycast::PathUnit;
use brickcast::volume::Scaling;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// A keyframe as Python gives it: `(t, position, focus, up, fov)`.
pub type KeyframeTuple = (f64, [f64; 3], [f64; 3], [f64; 3], f64);

fn path_str(p: &Option<PathBuf>) -> Option<String> {
    p.as_ref().map(|p| p.display().to_string())
}

/// The settings of scene file `path` for `command` ("render" or
/// "movie"; `dataset` as the positional DATASET beside it), as a dict: `dataset`, `field`, `log` (True, False, None),
/// `bounds`, `tf` (the `--tf` text or None), `tf_file`, `grey_opacity`,
/// `no_ghost`, `brick_size`, `max_level`, `view` (a `View`), `stereo`,
/// `sub_samples`, `path_unit`, `light` ((dir, rgb) or None), `yt_light`,
/// `early_termination`, `domain`, `grids`, `line_alpha`, `sigma_clip`,
/// `png16`, `output`, `raw`, `exr`, and for a movie `movie` (`frames`,
/// `orbit`, `zoom`, `fps`, `mp4`, `keyframes`).
#[pyfunction]
#[pyo3(signature = (path, command="render", dataset=None))]
pub fn read_scene<'py>(
    py: Python<'py>,
    path: &str,
    command: &str,
    dataset: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    if command != "render" && command != "movie" {
        return Err(crate::errors::invalid(format!("read_scene: command '{command}' (render or movie)")));
    }
    let mut argv = vec!["brickcast".to_string(), command.to_string(), "--scene".to_string(), path.to_string()];
    argv.extend(dataset.map(str::to_string));
    let p = brickcast::cli::parse_settings(argv).py_err()?;
    let s = &p.settings;
    let d = PyDict::new(py);
    d.set_item("dataset", &s.data.dataset)?;
    d.set_item("field", &s.data.field)?;
    d.set_item("no_ghost", !s.data.ghost_zones)?;
    d.set_item("brick_size", s.data.brick_size)?;
    d.set_item("max_level", s.data.max_level)?;
    d.set_item("log", s.scaling.map(|x| x == Scaling::Log10))?;
    d.set_item("bounds", s.bounds)?;
    d.set_item("tf", &s.tf)?;
    d.set_item("tf_file", path_str(&s.tf_file))?;
    d.set_item("grey_opacity", s.grey_opacity)?;
    d.set_item("view", PyView { inner: s.camera.clone() })?;
    d.set_item("stereo", s.stereo.map(|st| format!("{:?}", st.mode).to_lowercase()))?;
    d.set_item("sub_samples", s.samples_per_cell)?;
    d.set_item("path_unit", if s.path_unit == PathUnit::Depth { "depth" } else { "code" })?;
    d.set_item("light", s.light.map(|l| (l.dir.to_array(), l.rgb)))?;
    d.set_item("yt_light", s.light.is_some_and(|l| l.yt))?;
    d.set_item("early_termination", s.early_termination)?;
    d.set_item("preintegrate", s.preintegrate)?;
    d.set_item("domain", s.annotations.domain)?;
    d.set_item("grids", s.annotations.grids)?;
    d.set_item("line_alpha", s.annotations.alpha)?;
    d.set_item("sigma_clip", s.sigma_clip)?;
    d.set_item("png16", s.png16)?;
    d.set_item("output", path_str(&s.output))?;
    d.set_item("raw", path_str(&s.raw))?;
    d.set_item("exr", path_str(&s.exr))?;
    if let Some(m) = &p.movie {
        let md = PyDict::new(py);
        md.set_item("frames", m.frames)?;
        md.set_item("orbit", m.orbit)?;
        md.set_item("zoom", m.zoom)?;
        md.set_item("fps", m.fps)?;
        md.set_item("mp4", path_str(&m.mp4))?;
        let keys: Vec<KeyframeTuple> = m
            .keyframes
            .iter()
            .map(|k| (k.t, k.position.to_array(), k.focus.to_array(), k.up.to_array(), k.fov))
            .collect();
        md.set_item("keyframes", keys)?;
        d.set_item("movie", md)?;
    }
    Ok(d)
}

/// Write to `path` the scene file of `brickcast COMMAND ARGS...` (the
/// CLI's flags, checked as the CLI checks them; `keyframes` for a movie:
/// `(t, position, focus, up, fov)` each), every setting written out, as
/// `--dump-scene` does: through a temporary file renamed into place, never
/// over the dataset.
#[pyfunction]
#[pyo3(signature = (path, command, args, keyframes=None))]
pub fn dump_scene(path: &str, command: &str, args: Vec<String>, keyframes: Option<Vec<KeyframeTuple>>) -> PyResult<()> {
    if command != "render" && command != "movie" {
        return Err(crate::errors::invalid(format!("dump_scene: command '{command}' (render or movie)")));
    }
    let mut argv = vec!["brickcast".to_string(), command.to_string()];
    argv.extend(args);
    let p = brickcast::cli::parse_settings(argv).py_err()?;
    let keyframes: Vec<brickcast::motion::Keyframe> = keyframes
        .unwrap_or_default()
        .into_iter()
        .map(|(t, p, f, u, fov)| brickcast::motion::Keyframe {
            t,
            position: glam::DVec3::from_array(p),
            focus: glam::DVec3::from_array(f),
            up: glam::DVec3::from_array(u),
            fov,
        })
        .collect();
    if !keyframes.is_empty() {
        brickcast::motion::check_path(&keyframes).py_err()?;
    }
    let cmd = brickcast::cli::command();
    let (name, sub) = p.matches.subcommand().expect("a subcommand was parsed");
    let text = scene_file::dump(sub, cmd.find_subcommand(name).expect("subcommand"), &keyframes);
    let mut inputs: Vec<PathBuf> = Vec::new();
    if p.settings.data.dataset != "demo" {
        inputs.push(brickcast::data::split_spec(&p.settings.data.dataset).0.into());
    }
    scene_file::write_scene(std::path::Path::new(path), &text, &inputs).py_err()
}
