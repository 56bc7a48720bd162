//! `brickcast movie`: a render's arguments plus the motion, the frames and
//! the MP4, checked into the render's and the movie's settings.

use super::parse::finite;
use super::render::RenderArgs;
use crate::error::{Error, Result};
use crate::settings::RenderSettings;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct MovieArgs {
    #[command(flatten)]
    pub render: RenderArgs,
    /// Number of frames.
    #[arg(long, default_value_t = 36)]
    pub frames: usize,
    /// Orbit about the up axis through the focus: frame i of N turned by DEG*i/N
    /// degrees (360 loops).
    #[arg(long, allow_hyphen_values = true)]
    pub orbit: Option<f64>,
    /// Zoom by F over the movie (frame i by F^(i/(N-1))): the eye moves towards the
    /// focus (plane-parallel: the width shrinks).
    #[arg(long, allow_negative_numbers = true)]
    pub zoom: Option<f64>,
    /// Render only frame I (the image the whole movie gives it).
    #[arg(long)]
    pub frame: Option<usize>,
    /// Frames per second of the MP4.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// The MP4 to write (default: the frame pattern without its number, .mp4).
    #[arg(long)]
    pub mp4: Option<PathBuf>,
    /// Write frames only, no MP4.
    #[arg(long, conflicts_with = "mp4")]
    pub no_mp4: bool,
    /// Split the ranks into G groups, each holding the whole decomposition over
    /// its ranks and rendering every G-th frame (throughput at scale).
    #[arg(long, default_value_t = 1)]
    pub frame_groups: usize,
    /// Longest ffmpeg may take for the MP4, seconds (default 60 + 1 a
    /// frame); it is stopped after that and the run fails.
    #[arg(long)]
    pub mp4_timeout: Option<f64>,
    /// Each frame's PNG by its own exposure. By default every frame has one
    /// exposure, the largest of the frames' own (--sigma-clip or
    /// --display-max, per channel for a projection transfer function), so a
    /// zoom or an orbit does not flicker; the rendered frames wait on disk
    /// beside the PNGs (16 bytes a pixel) until all are done.
    #[arg(long)]
    pub frame_exposure: bool,
}

impl MovieArgs {
    pub fn settings(&self) -> Result<(RenderSettings, crate::settings::MovieSettings)> {
        let r = self.render.settings()?;
        if self.frame_groups == 0 {
            return Err(Error::invalid("--frame-groups 0: must be at least 1"));
        }
        if let Some(i) = self.frame.filter(|&i| i >= self.frames) {
            return Err(Error::invalid(format!(
                "--frame {i}: the movie has frames 0 to {}",
                self.frames.saturating_sub(1)
            )));
        }
        let m = crate::settings::MovieSettings {
            frames: self.frames,
            orbit: self.orbit.map(|d| finite("orbit", d)).transpose()?,
            zoom: self.zoom.map(|d| finite("zoom", d)).transpose()?,
            keyframes: Vec::new(),
            only_frame: self.frame,
            fps: finite("fps", self.fps)?,
            mp4: self.mp4.clone(),
            no_mp4: self.no_mp4,
            frame_groups: self.frame_groups,
            mp4_timeout: match self.mp4_timeout {
                Some(t) if t > 0.0 && t <= 1e6 => Some(std::time::Duration::from_secs_f64(t)),
                Some(t) => return Err(Error::invalid(format!("--mp4-timeout {t}: must be in (0, 1e6] seconds"))),
                None => None,
            },
            frame_exposure: self.frame_exposure,
        };
        m.check()?;
        Ok((r, m))
    }
}
