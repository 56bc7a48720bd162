//! Movie settings: frame count, orbit, zoom and keyframes, their checks,
//! the frame-number pattern, and the camera of every frame.

use super::{CameraSettings, LensKind, RenderSettings};
use crate::amr::Hierarchy;
use crate::camera::Camera;
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// A movie: frames of one scene from one build (see [`movie`]).
#[derive(Clone, Debug, Default)]
pub struct MovieSettings {
    /// Number of frames (>= 1).
    pub frames: usize,
    /// Orbit about the up axis through the focus: frame `i` of `N` is
    /// turned by `orbit * i / N` degrees (`360` loops without a repeated
    /// frame).
    pub orbit: Option<f64>,
    /// Zoom: frame `i` is zoomed by `zoom^(i/(N-1))` (first 1, last `zoom`).
    pub zoom: Option<f64>,
    /// A keyframed path, sampled at `N` equal steps from the first
    /// keyframe's time to the last.
    pub keyframes: Vec<crate::motion::Keyframe>,
    /// Render only this frame (the same image the whole movie gives it).
    pub only_frame: Option<usize>,
    /// Frames per second of the MP4.
    pub fps: f64,
    /// Where to write the MP4 (default: the frame pattern without its
    /// number, `.mp4`); `None` with `no_mp4` writes none.
    pub mp4: Option<PathBuf>,
    pub no_mp4: bool,
    /// Split the ranks into this many groups (sub-communicators); each
    /// holds the whole decomposition over its ranks and renders every
    /// G-th frame (1: all ranks render every frame together).
    pub frame_groups: usize,
    /// Longest ffmpeg may take for the MP4 (`None`: 60 s + 1 s a frame).
    pub mp4_timeout: Option<std::time::Duration>,
    /// Each frame's PNG by its own exposure (display scale). The default,
    /// false, gives every frame one exposure: the largest of the frames'
    /// own, found once all are rendered, so a movie does not flicker.
    pub frame_exposure: bool,
}

/// The largest `--orbit`, degrees (a million: 2,778 turns).
const MAX_ORBIT: f64 = 1e6;

/// Widest frame number a movie pattern may ask for (`%012d`).
const MAX_FRAME_WIDTH: usize = 12;

/// Longest ffmpeg may take to encode a movie's MP4: 60 s plus 1 s a frame.
pub fn ffmpeg_limit(frames: usize) -> std::time::Duration {
    std::time::Duration::from_secs(60 + frames as u64)
}

impl MovieSettings {
    /// The checks of the movie's own values (frames, zoom, orbit, fps),
    /// which need no dataset: the CLI makes them before anything is opened.
    pub fn check(&self) -> Result<()> {
        if self.frames == 0 || self.frames > 1_000_000 {
            return Err(Error::invalid(format!("--frames {}: must be from 1 to 1000000", self.frames)));
        }
        if let Some(z) = self.zoom {
            if !(z > 0.0 && z.is_finite()) {
                return Err(Error::invalid(format!("--zoom {z}: must be a finite positive factor")));
            }
        }
        if let Some(o) = self.orbit {
            if !(o.is_finite() && o.abs() <= MAX_ORBIT) {
                return Err(Error::invalid(format!(
                    "--orbit {o:e}: must be a finite angle of at most {MAX_ORBIT:e} degrees either way"
                )));
            }
        }
        if !(self.fps > 0.0 && self.fps <= 1000.0) {
            return Err(Error::invalid(format!("--fps {}: must be in (0, 1000]", self.fps)));
        }
        Ok(())
    }
}

/// `PATTERN` with its `%d` / `%0Nd` replaced by `i`.
pub fn frame_path(pattern: &Path, i: usize) -> Result<PathBuf> {
    if pattern.parent().is_some_and(|d| d.to_string_lossy().contains('%')) {
        return Err(Error::invalid(format!(
            "{}: the frame number pattern belongs in the file name, not the directory",
            pattern.display()
        )));
    }
    let s = pattern.to_string_lossy();
    let at = s.find('%').ok_or_else(|| {
        Error::invalid(format!("{}: a movie's output needs a frame number pattern such as frame_%04d.png", s))
    })?;
    let rest = &s[at + 1..];
    let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
    if !rest[digits.len()..].starts_with('d') || s[at + 1 + digits.len() + 1..].contains('%') {
        return Err(Error::invalid(format!("{s}: the frame number pattern must be one %d or %0Nd")));
    }
    let width_digits = digits.trim_start_matches('0');
    let width: usize = match width_digits.parse::<usize>() {
        Ok(w) if w <= MAX_FRAME_WIDTH => w,
        Err(_) if width_digits.is_empty() => 0,
        _ => {
            return Err(Error::invalid(format!(
                "{}: the frame number's width {width_digits} is too large (at most {MAX_FRAME_WIDTH} digits)",
                crate::error::echo(&s)
            )))
        }
    };
    let num = if digits.starts_with('0') { format!("{i:0width$}") } else { format!("{i:width$}") };
    Ok(PathBuf::from(format!("{}{}{}", &s[..at], num, &s[at + 1 + digits.len() + 1..])))
}

/// The view a camera starts from, for motion.
fn initial_view(cam: &Camera, c: &CameraSettings, h: &Hierarchy) -> crate::motion::View {
    use crate::motion::View;
    match cam {
        Camera::PlaneParallel(p) => View {
            position: p.center - p.depth * p.normal,
            forward: p.normal,
            up: p.up,
            focus: p.center,
            fov: 0.0,
            width: p.width.0,
        },
        Camera::Central(k) => {
            let centre = c.center.unwrap_or(0.5 * (h.domain_left + h.domain_right));
            let focus = match (c.position, c.lens) {
                (Some(_), _) => centre,
                (None, LensKind::Perspective) => k.eye + (centre - k.eye).dot(k.forward) * k.forward,
                (None, _) => k.eye,
            };
            View { position: k.eye, forward: k.forward, up: k.up, focus, fov: k.fov.to_degrees(), width: 0.0 }
        }
    }
}

/// The camera settings of `view` for a camera like `c`.
fn view_settings(view: &crate::motion::View, c: &CameraSettings, base: &Camera) -> CameraSettings {
    match base {
        Camera::PlaneParallel(p) => {
            let aspect = p.width.0 / p.width.1;
            CameraSettings {
                center: Some(view.focus),
                normal: view.forward,
                north: view.up,
                width: Some((view.width, view.width / aspect)),
                depth: Some(p.depth),
                ..c.clone()
            }
        }
        Camera::Central(_) => CameraSettings {
            position: Some(view.position),
            center: Some(view.position + view.forward),
            north: view.up,
            fov: Some(view.fov),
            ..c.clone()
        },
    }
}

/// The camera of every frame of movie `m` of scene `s`.
pub fn movie_cameras(s: &RenderSettings, m: &MovieSettings, h: &Hierarchy) -> Result<Vec<Camera>> {
    movie_views(&s.camera, m, h)
}

/// [`movie_cameras`] from the first frame's camera settings alone (the
/// Python module's `Scene.movie`).
pub fn movie_views(camera: &CameraSettings, m: &MovieSettings, h: &Hierarchy) -> Result<Vec<Camera>> {
    m.check()?;
    let base = camera.resolve(h)?;
    let v0 = initial_view(&base, camera, h);
    let n = m.frames;
    if !m.keyframes.is_empty() {
        crate::motion::check_path(&m.keyframes)?;
        if let Camera::Central(c) = &base {
            for k in &m.keyframes {
                if c.kind.check_fov(k.fov).is_err() {
                    let range = if c.kind == LensKind::Fisheye { "(0, 360]" } else { "(0, 180)" };
                    return Err(Error::invalid(format!(
                        "keyframe at t = {}: fov {} must lie in {range} degrees",
                        k.t, k.fov
                    )));
                }
            }
        }
    }
    (0..n)
        .map(|i| {
            let u = if n > 1 { i as f64 / (n - 1) as f64 } else { 0.0 };
            let mut v = if m.keyframes.is_empty() {
                v0
            } else {
                let (t0, t1) = (m.keyframes[0].t, m.keyframes[m.keyframes.len() - 1].t);
                let mut w = crate::motion::path(&m.keyframes, t0 + (t1 - t0) * u)?;
                w.width = v0.width;
                w
            };
            if let Some(z) = m.zoom {
                v = v.zoom(z.powf(u));
            }
            if let Some(o) = m.orbit {
                v = v.orbit(o / n as f64 * i as f64, None);
            }
            view_settings(&v, camera, &base).resolve(h)
        })
        .collect()
}
