//! The camera group of `render`, `movie` and `project`: the view, the
//! image size and the lens, checked into [`CameraSettings`] as far as they
//! can be without the dataset (the rest when the camera is resolved).

use super::parse::{finite, parse_pair, parse_vec};
use crate::camera::LensKind;
use crate::error::{Error, Result};
use crate::settings::CameraSettings;
use clap::Args;

#[derive(Args, Debug, Clone)]
pub struct CameraArgs {
    /// Focus point X,Y,Z (default: domain centre).
    #[arg(long, allow_hyphen_values = true)]
    pub center: Option<String>,
    /// View direction X,Y,Z (from the eye into the scene).
    #[arg(long, default_value = "1,1,1", allow_hyphen_values = true)]
    pub normal: String,
    /// Up direction X,Y,Z.
    #[arg(long, default_value = "0,0,1", allow_hyphen_values = true)]
    pub north: String,
    /// Image width W, or W,H (code length; default: the domain's largest extent).
    #[arg(long)]
    pub width: Option<String>,
    /// Slab depth along the normal (default: twice the distance from the
    /// centre to the domain's farthest corner, which takes in the whole
    /// domain from any direction, so an orbit never crops it).
    #[arg(long)]
    pub depth: Option<f64>,
    /// N or WxH pixels (spherical: N gives N x N/2).
    #[arg(long, default_value = "512")]
    pub resolution: String,
    /// Lens: plane-parallel (orthographic), perspective (pinhole), fisheye
    /// (equidistant, dome master) or spherical (equirectangular all-sky).
    #[arg(long, value_enum, default_value_t = LensKind::PlaneParallel)]
    pub lens: LensKind,
    /// Eye X,Y,Z of a central lens; it looks at --center (default:
    /// perspective backs off along -normal until the default width fills
    /// the fov; fisheye and spherical sit at the centre, looking along
    /// --normal).
    #[arg(long, allow_hyphen_values = true)]
    pub position: Option<String>,
    /// Field of view in degrees: horizontal for perspective (default 60, <
    /// 180), of the disc for fisheye (default 180, up to 360).
    #[arg(long, allow_negative_numbers = true)]
    pub fov: Option<f64>,
    /// Near clipping distance of a central lens (along the view for
    /// perspective, along the ray otherwise; default 0).
    #[arg(long, allow_negative_numbers = true)]
    pub near: Option<f64>,
    /// Far clipping distance of a central lens (default: none).
    #[arg(long, allow_negative_numbers = true)]
    pub far: Option<f64>,
    /// yt 4.4.3's rays for the central lens (docs/cameras.md): --position
    /// is yt's center, --normal its view, --depth its ray length (W2, the
    /// fisheye radius or W0) and --width the perspective image plane.
    #[arg(long)]
    pub yt_lens: bool,
}

fn parse_resolution(s: &str) -> Result<(usize, usize)> {
    let e = crate::error::echo(s);
    let bad = || Error::invalid(format!("--resolution '{e}': expected N or WxH with positive integers"));
    let (w, h) = match s.split_once(['x', 'X']) {
        Some((a, b)) => (a.trim().parse::<usize>().map_err(|_| bad())?, b.trim().parse::<usize>().map_err(|_| bad())?),
        None => {
            let n = s.trim().parse::<usize>().map_err(|_| bad())?;
            (n, n)
        }
    };
    if w == 0 || h == 0 {
        return Err(Error::invalid(format!("--resolution '{e}': must be at least 1x1")));
    }
    let max = crate::budget::MAX_IMAGE_SIDE;
    if w > max || h > max {
        return Err(Error::invalid(format!("--resolution '{e}': each side must be at most {max} pixels")));
    }
    Ok((w, h))
}

impl CameraArgs {
    pub fn settings(&self) -> Result<CameraSettings> {
        let width = self.width.as_deref().map(|w| parse_pair("width", w, true)).transpose()?;
        if let Some((a, b)) = width {
            if !(a > 0.0 && b > 0.0) {
                return Err(Error::invalid(format!("--width {a},{b}: must be positive lengths")));
            }
        }
        if let Some(d) = self.depth {
            if !(d > 0.0 && d.is_finite()) {
                return Err(Error::invalid(format!("--depth {d}: must be a finite positive length")));
            }
        }
        let normal = parse_vec("normal", &self.normal)?;
        if !(normal.length() > 0.0 && normal.length().is_finite()) {
            return Err(Error::invalid(format!("--normal {}: must be a non-zero finite vector", self.normal)));
        }
        let north = parse_vec("north", &self.north)?;
        if !(north.length() > 0.0 && north.length().is_finite()) {
            return Err(Error::invalid(format!("--north {}: must be a non-zero finite vector", self.north)));
        }
        let np = north - north.dot(normal.normalize()) * normal.normalize();
        if np.length() <= 1e-9 * north.length() || north.length() == 0.0 {
            return Err(Error::invalid(format!(
                "--north {} is parallel to --normal {}: choose another north",
                self.north, self.normal
            )));
        }
        // What can be checked without the dataset, checked here (so a
        // dumped scene is a valid one); the rest when the camera is resolved.
        let fov = self.fov.map(|f| finite("fov", f)).transpose()?;
        if let Some(f) = fov {
            self.lens.check_fov(f)?;
        }
        let near = self.near.map(|f| finite("near", f)).transpose()?;
        let far = self.far.map(|f| finite("far", f)).transpose()?;
        if near.is_some_and(|n| n < 0.0) || matches!((near, far), (n, Some(f)) if f <= n.unwrap_or(0.0)) {
            return Err(Error::invalid(format!(
                "--near {} and --far {}: need 0 <= near < far",
                near.unwrap_or(0.0),
                far.map_or("none".to_string(), |f| f.to_string())
            )));
        }
        Ok(CameraSettings {
            center: self.center.as_deref().map(|c| parse_vec("center", c)).transpose()?,
            normal,
            north,
            width,
            depth: self.depth,
            resolution: parse_resolution(&self.resolution)?,
            lens: self.lens,
            position: self.position.as_deref().map(|c| parse_vec("position", c)).transpose()?,
            fov,
            near,
            far,
            yt_lens: self.yt_lens,
            eye_offset: 0.0,
        })
    }
}
