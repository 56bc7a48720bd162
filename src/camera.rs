//! Cameras and lenses: which ray each pixel casts.
//!
//! The standard convention (docs/conventions.md): a viewer looks along the
//! unit `normal`; `up` is `north` made orthogonal to it and `right = normal x up`.
//! Image row 0 is the top (+up), columns increase along `right`. Pixel
//! (row, col) of an `nx x ny` image of extent `width = (wh, wv)` is centred at
//! `center + right (-wh/2 + (col + 1/2) wh/nx) + up (wv/2 - (row + 1/2) wv/ny)`.
//! Rays run along `+normal` through the slab `|(x - center).normal| <= depth/2`.
//!
//! A [`Lens`] only generates rays; sampling and compositing do not know which
//! lens made them. Besides [`PlaneParallel`] there are the central lenses of
//! [`Central`] (every ray starts at one eye point, or near it for the
//! omni-directional stereo eyes):
//! * **perspective** (pinhole): horizontal field of view `fov`; the ray of
//!   pixel (row, col) goes through `forward + x right + y up` with
//!   `x = (2 (col + 1/2)/nx - 1) tan(fov/2)`, `y = (1 - 2 (row + 1/2)/ny)
//!   tan(fov/2) ny/nx`, clipped to `[near, far]` measured along `forward`;
//! * **fisheye** (equidistant, dome master): the disc inscribed in a square
//!   image, `x = 2 (col + 1/2)/n - 1`, `y = 1 - 2 (row + 1/2)/n`,
//!   `rho = hypot(x, y)`, angle from `forward` `theta = rho fov/2`, azimuth
//!   `atan2(y, x)` from `right` towards `up`; pixels with `rho > 1` cast no
//!   ray;
//! * **spherical** (equirectangular, all sky, 2:1): longitude
//!   `psi = -pi + 2 pi (col + 1/2)/nx` from `forward` towards `right`,
//!   latitude `phi = pi/2 - pi (row + 1/2)/ny`; the image centre looks along
//!   `forward`, row 0 is the north pole (`up`).
//!
//! Each also has a yt-compatible form ([`Compat::Yt`]) that builds yt
//! 4.4.3's rays exactly (`../shared/reference/yt-seed/README.md`): rays that
//! end at yt's image plane or at its ray length, yt's pixel grids, and yt's
//! zero-length corner rays of the fisheye.

use crate::error::{Error, Result};
use glam::DVec3;

/// One ray: points `origin + t dir` for `t` in `[t_min, t_max]`, `dir` unit length.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub origin: DVec3,
    pub dir: DVec3,
    pub t_min: f64,
    pub t_max: f64,
}

/// A rectangle of pixels: columns `x0..x0+w`, rows `y0..y0+h`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct PixelRect {
    pub x0: usize,
    pub y0: usize,
    pub w: usize,
    pub h: usize,
}

impl PixelRect {
    pub fn full(nx: usize, ny: usize) -> Self {
        PixelRect { x0: 0, y0: 0, w: nx, h: ny }
    }
    pub fn is_empty(&self) -> bool {
        self.w == 0 || self.h == 0
    }
    pub fn area(&self) -> usize {
        self.w * self.h
    }
    pub fn intersect(&self, o: &PixelRect) -> PixelRect {
        let x0 = self.x0.max(o.x0);
        let y0 = self.y0.max(o.y0);
        let x1 = (self.x0 + self.w).min(o.x0 + o.w);
        let y1 = (self.y0 + self.h).min(o.y0 + o.h);
        if x1 <= x0 || y1 <= y0 {
            PixelRect { x0, y0, w: 0, h: 0 }
        } else {
            PixelRect { x0, y0, w: x1 - x0, h: y1 - y0 }
        }
    }
}

/// The 8 corners of the box `[lo, hi]`, corner `k` taking `hi` on the axes
/// of the bits of `k` (x = 1, y = 2, z = 4).
pub fn box_corners(lo: DVec3, hi: DVec3) -> [DVec3; 8] {
    std::array::from_fn(|k| {
        DVec3::new(
            if k & 1 == 0 { lo.x } else { hi.x },
            if k & 2 == 0 { lo.y } else { hi.y },
            if k & 4 == 0 { lo.z } else { hi.z },
        )
    })
}

/// Ray generation for an image.
pub trait Lens: Sync {
    /// (columns, rows).
    fn resolution(&self) -> (usize, usize);
    /// The ray of pixel (row, col).
    fn ray(&self, row: usize, col: usize) -> Ray;
    /// Pixels whose rays may cross the axis-aligned box `[lo, hi]` (conservative).
    fn footprint(&self, lo: DVec3, hi: DVec3) -> PixelRect;
    /// A direction along which all rays travel, if there is one (orders
    /// ranks: front to back along it).
    fn common_direction(&self) -> Option<DVec3>;
    /// The point every ray starts from, if there is one (orders ranks:
    /// front to back as seen from it, valid for every ray from it).
    fn eye(&self) -> Option<DVec3> {
        None
    }
    /// The width of a pixel at distance `t` along a ray (code length), for
    /// lines drawn a given number of pixels wide.
    fn pixel_size(&self, t: f64) -> f64;
}

/// The plane-parallel (orthographic) camera.
#[derive(Clone, Debug)]
pub struct PlaneParallel {
    pub center: DVec3,
    pub normal: DVec3,
    pub up: DVec3,
    pub right: DVec3,
    /// Image extent (horizontal, vertical), code length.
    pub width: (f64, f64),
    /// Slab depth along the normal, code length.
    pub depth: f64,
    pub nx: usize,
    pub ny: usize,
}

impl PlaneParallel {
    pub fn new(
        center: DVec3,
        normal: DVec3,
        north: DVec3,
        width: (f64, f64),
        depth: f64,
        nx: usize,
        ny: usize,
    ) -> Result<Self> {
        let (n, up, right) = basis(normal, north)?;
        if !(width.0 > 0.0 && width.1 > 0.0 && width.0.is_finite() && width.1.is_finite()) {
            return Err(Error::invalid(format!("width {width:?} must be positive")));
        }
        if !(depth > 0.0 && depth.is_finite()) {
            return Err(Error::invalid(format!("depth {depth} must be positive")));
        }
        if nx == 0 || ny == 0 {
            return Err(Error::invalid(format!("resolution {nx}x{ny} must be at least 1x1")));
        }
        if !center.is_finite() {
            return Err(Error::invalid("center must be finite"));
        }
        Ok(PlaneParallel { center, normal: n, up, right, width, depth, nx, ny })
    }

    /// The centre of pixel (row, col) on the plane through `center`.
    pub fn pixel_center(&self, row: usize, col: usize) -> DVec3 {
        let x = -self.width.0 / 2.0 + (col as f64 + 0.5) * self.width.0 / self.nx as f64;
        let y = self.width.1 / 2.0 - (row as f64 + 0.5) * self.width.1 / self.ny as f64;
        self.center + x * self.right + y * self.up
    }
}

impl Lens for PlaneParallel {
    fn resolution(&self) -> (usize, usize) {
        (self.nx, self.ny)
    }

    fn ray(&self, row: usize, col: usize) -> Ray {
        let p = self.pixel_center(row, col);
        Ray { origin: p - 0.5 * self.depth * self.normal, dir: self.normal, t_min: 0.0, t_max: self.depth }
    }

    fn footprint(&self, lo: DVec3, hi: DVec3) -> PixelRect {
        let (mut xmin, mut xmax, mut ymin, mut ymax) =
            (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for corner in box_corners(lo, hi) {
            let c = corner - self.center;
            let (x, y) = (c.dot(self.right), c.dot(self.up));
            xmin = xmin.min(x);
            xmax = xmax.max(x);
            ymin = ymin.min(y);
            ymax = ymax.max(y);
        }
        // Column c is centred at -wh/2 + (c + 1/2) wh/nx; one pixel of margin.
        let col = |x: f64| (x + self.width.0 / 2.0) * self.nx as f64 / self.width.0 - 0.5;
        let row = |y: f64| (self.width.1 / 2.0 - y) * self.ny as f64 / self.width.1 - 0.5;
        let c0 = (col(xmin).floor() - 1.0).max(0.0);
        let c1 = (col(xmax).ceil() + 1.0).min(self.nx as f64 - 1.0);
        let r0 = (row(ymax).floor() - 1.0).max(0.0);
        let r1 = (row(ymin).ceil() + 1.0).min(self.ny as f64 - 1.0);
        if c1 < c0 || r1 < r0 {
            return PixelRect { x0: 0, y0: 0, w: 0, h: 0 };
        }
        PixelRect { x0: c0 as usize, y0: r0 as usize, w: (c1 - c0) as usize + 1, h: (r1 - r0) as usize + 1 }
    }

    fn common_direction(&self) -> Option<DVec3> {
        Some(self.normal)
    }

    fn pixel_size(&self, _t: f64) -> f64 {
        self.width.0 / self.nx as f64
    }
}

/// Which lens a camera uses: the plane-parallel camera ([`PlaneParallel`])
/// or one of the central lenses ([`Central`]). Each lens's defaults and
/// checks are here: its name, default field of view and the fovs it can
/// make, the image shapes it makes, and the flags that belong to it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LensKind {
    #[default]
    PlaneParallel,
    Perspective,
    Fisheye,
    Spherical,
}

/// Which lens flags a camera was given (for [`LensKind::check_flags`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LensFlags {
    pub position: bool,
    pub fov: bool,
    pub near: bool,
    pub far: bool,
    pub yt_lens: bool,
    /// Stereo eyes (a non-zero eye offset).
    pub stereo: bool,
}

impl LensKind {
    /// Every lens, in the order `--lens` lists them.
    pub const ALL: [LensKind; 4] =
        [LensKind::PlaneParallel, LensKind::Perspective, LensKind::Fisheye, LensKind::Spherical];

    /// The lens's name (`--lens NAME`, scene files).
    pub fn name(self) -> &'static str {
        match self {
            LensKind::PlaneParallel => "plane-parallel",
            LensKind::Perspective => "perspective",
            LensKind::Fisheye => "fisheye",
            LensKind::Spherical => "spherical",
        }
    }

    /// Whether every ray starts at one eye ([`Central`]).
    pub fn is_central(self) -> bool {
        self != LensKind::PlaneParallel
    }

    /// The field of view (degrees) without `--fov`: perspective 60
    /// (horizontal), fisheye 180 (the disc); the spherical lens always
    /// covers the sphere, and keeps 60 only as the fov a movie's views
    /// start from. The plane-parallel camera has none.
    pub fn default_fov(self) -> Option<f64> {
        match self {
            LensKind::PlaneParallel => None,
            LensKind::Perspective | LensKind::Spherical => Some(60.0),
            LensKind::Fisheye => Some(180.0),
        }
    }

    /// A field of view (degrees) the lens can make: perspective (0, 180),
    /// fisheye (0, 360] (the spherical and plane-parallel lenses take any).
    pub fn check_fov(self, fov_deg: f64) -> Result<()> {
        match self {
            LensKind::Perspective if !(fov_deg > 0.0 && fov_deg < 180.0) => {
                Err(Error::invalid(format!("--fov {fov_deg}: a perspective fov must lie in (0, 180) degrees")))
            }
            LensKind::Fisheye if !(fov_deg > 0.0 && fov_deg <= 360.0) => {
                Err(Error::invalid(format!("--fov {fov_deg}: a fisheye fov must lie in (0, 360] degrees")))
            }
            _ => Ok(()),
        }
    }

    /// The image (columns, rows) the lens makes of `--resolution nx x ny`:
    /// the fisheye's is square, and the spherical lens makes N x N/2 of one
    /// number N (2:1, unless with yt's rays, which take the shape given).
    pub fn image_size(self, (nx, ny): (usize, usize), yt_lens: bool) -> Result<(usize, usize)> {
        match self {
            LensKind::Fisheye if nx != ny => {
                Err(Error::invalid(format!("--lens fisheye makes a square image: --resolution {nx}x{ny}")))
            }
            LensKind::Spherical if nx == ny && !yt_lens => Ok((nx, (nx / 2).max(1))),
            _ => Ok((nx, ny)),
        }
    }

    /// Refuse the flags that do not belong to this lens: the plane-parallel
    /// camera has no eye, fov, clipping distances, yt lens or stereo
    /// (each central lens takes them; the fisheye refuses stereo in
    /// [`Central::set_eye_offset`]).
    pub fn check_flags(self, f: LensFlags) -> Result<()> {
        if self != LensKind::PlaneParallel {
            return Ok(());
        }
        if f.position || f.fov || f.near || f.far {
            return Err(Error::invalid(
                "--position, --fov, --near and --far belong to --lens perspective, fisheye or spherical",
            ));
        }
        if f.yt_lens {
            return Err(Error::invalid("--yt-lens belongs to --lens perspective, fisheye or spherical"));
        }
        if f.stereo {
            return Err(Error::invalid(
                "--stereo needs --lens perspective or spherical (yt's plane-parallel pair: see docs/cameras.md)",
            ));
        }
        Ok(())
    }
}

/// Sound rays (the default) or yt 4.4.3's rays.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Compat {
    Sound,
    /// yt's rays: `length` is yt's ray length (`W2` for the perspective
    /// image plane distance, `radius` for the fisheye, `W0` for the
    /// spherical camera), and `width` the perspective image plane's
    /// (W0, W1).
    Yt {
        length: f64,
        width: (f64, f64),
    },
}

/// Why a [`Central`] never has the plane-parallel kind.
const PLANE_IS_NOT_CENTRAL: &str = "Central::new refuses LensKind::PlaneParallel";

/// A lens whose rays start at one eye point (see the module doc).
#[derive(Clone, Debug)]
pub struct Central {
    /// A central lens (never [`LensKind::PlaneParallel`]: see [`Central::new`]).
    pub kind: LensKind,
    pub eye: DVec3,
    pub forward: DVec3,
    pub up: DVec3,
    pub right: DVec3,
    /// Field of view, radians: horizontal for perspective, of the disc's
    /// diameter for fisheye (unused for spherical).
    pub fov: f64,
    /// Clipping distances along `forward` (perspective) or along the ray.
    pub near: f64,
    pub far: f64,
    pub nx: usize,
    pub ny: usize,
    pub compat: Compat,
    /// Omni-directional stereo: each ray's eye is offset by `ods` times the
    /// unit tangent of its longitude (`-sin psi forward + cos psi right`):
    /// negative for the left eye, positive for the right (0: mono). With
    /// [`Compat::Yt`], yt's offset `ods (sin psi, cos psi, 0)` in world
    /// axes instead (yt's `s d`, `s = +1` for its left image).
    pub ods: f64,
}

/// The view basis of a forward and a north vector: (forward, up, right).
pub fn basis(forward: DVec3, north: DVec3) -> Result<(DVec3, DVec3, DVec3)> {
    if !(forward.length() > 0.0 && forward.is_finite()) {
        return Err(Error::invalid("the view direction must be a non-zero finite vector"));
    }
    let f = forward.normalize();
    let np = north - north.dot(f) * f;
    if !north.is_finite() || np.length() <= 1e-9 * north.length().max(1e-300) {
        return Err(Error::invalid(format!(
            "north vector {:?} is parallel to the view direction {:?}: choose another --north",
            north.to_array(),
            forward.to_array()
        )));
    }
    let up = np.normalize();
    Ok((f, up, f.cross(up).normalize()))
}

impl Central {
    /// A central lens; `fov_deg` in degrees (perspective: (0, 180);
    /// fisheye: (0, 360]). `kind` must be a central one (not
    /// [`LensKind::PlaneParallel`]: that is [`PlaneParallel::new`]).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        kind: LensKind,
        eye: DVec3,
        forward: DVec3,
        north: DVec3,
        fov_deg: f64,
        near: f64,
        far: f64,
        nx: usize,
        ny: usize,
    ) -> Result<Self> {
        if !kind.is_central() {
            return Err(Error::invalid("a plane-parallel camera is not a central lens: see PlaneParallel::new"));
        }
        let (forward, up, right) = basis(forward, north)?;
        if !eye.is_finite() {
            return Err(Error::invalid("the eye position must be finite"));
        }
        kind.check_fov(fov_deg)?;
        if !(near >= 0.0 && far > near) || near.is_nan() {
            return Err(Error::invalid(format!("--near {near} and --far {far}: need 0 <= near < far")));
        }
        if nx == 0 || ny == 0 {
            return Err(Error::invalid(format!("resolution {nx}x{ny} must be at least 1x1")));
        }
        Ok(Central {
            kind,
            eye,
            forward,
            up,
            right,
            fov: fov_deg.to_radians(),
            near,
            far,
            nx,
            ny,
            compat: Compat::Sound,
            ods: 0.0,
        })
    }

    /// The unit direction of pixel (row, col), or `None` (no ray).
    pub fn direction(&self, row: usize, col: usize) -> Option<DVec3> {
        let (f, u, r) = (self.forward, self.up, self.right);
        let (nx, ny) = (self.nx as f64, self.ny as f64);
        let (rf, cf) = (row as f64, col as f64);
        match (self.kind, self.compat) {
            (LensKind::Perspective, Compat::Sound) => {
                let t = (self.fov / 2.0).tan();
                let x = (2.0 * (cf + 0.5) / nx - 1.0) * t;
                let y = (1.0 - 2.0 * (rf + 0.5) / ny) * t * ny / nx;
                Some((f + x * r + y * u).normalize())
            }
            (LensKind::Perspective, Compat::Yt { length, width }) => {
                let a = |k: f64, n: f64| if n > 1.0 { k / (n - 1.0) } else { 0.5 };
                let v = width.0 * (a(cf, nx) - 0.5) * r + width.1 * (0.5 - a(rf, ny)) * u + length * f;
                Some(v.normalize())
            }
            (LensKind::Fisheye, c) => {
                let n = self.nx as f64;
                let (x, y) = match c {
                    Compat::Sound => (2.0 * (cf + 0.5) / n - 1.0, 1.0 - 2.0 * (rf + 0.5) / n),
                    Compat::Yt { .. } => (2.0 * (cf + 1.0) / n - 1.0, 1.0 - 2.0 * (rf + 1.0) / n),
                };
                let rho = x.hypot(y);
                let limit = if matches!(c, Compat::Yt { .. }) { 1.01 } else { 1.0 };
                if rho > limit {
                    return None;
                }
                let theta = rho * self.fov / 2.0;
                let (ex, ey) = if rho > 0.0 { (x / rho, y / rho) } else { (0.0, 0.0) };
                Some((theta.sin() * (ex * r + ey * u) + theta.cos() * f).normalize())
            }
            (LensKind::Spherical, c) => {
                let (psi, phi) = self.angles(row, col, c);
                Some(phi.cos() * psi.cos() * f + phi.cos() * psi.sin() * r + phi.sin() * u)
            }
            (LensKind::PlaneParallel, _) => unreachable!("{PLANE_IS_NOT_CENTRAL}"),
        }
    }

    /// Longitude and latitude of pixel (row, col) of the spherical lens.
    fn angles(&self, row: usize, col: usize, c: Compat) -> (f64, f64) {
        use std::f64::consts::PI;
        let (nx, ny) = (self.nx as f64, self.ny as f64);
        match c {
            Compat::Sound => (-PI + 2.0 * PI * (col as f64 + 0.5) / nx, PI / 2.0 - PI * (row as f64 + 0.5) / ny),
            Compat::Yt { .. } => {
                (-PI + 2.0 * PI * (col as f64 + 1.0) / (nx + 1.0), PI / 2.0 - PI * (row as f64 + 1.0) / (ny + 1.0))
            }
        }
    }

    /// Move the eye for one stereo eye, `offset` along `right` (negative:
    /// the left eye): the perspective eye shifts (parallel axes), the
    /// spherical lens makes omni-directional stereo ([`Central::ods`]; with
    /// yt's rays, yt's sign); the fisheye has no stereo.
    pub fn set_eye_offset(&mut self, offset: f64) -> Result<()> {
        match (self.kind, self.compat) {
            (LensKind::Perspective, _) => self.eye += offset * self.right,
            // yt's left image has the offset +d (its s = +1).
            (LensKind::Spherical, Compat::Yt { .. }) => self.ods = -offset,
            (LensKind::Spherical, Compat::Sound) => self.ods = offset,
            (LensKind::Fisheye, _) if offset != 0.0 => {
                return Err(Error::invalid("--stereo needs --lens perspective or spherical, not fisheye"))
            }
            (LensKind::Fisheye, _) => {}
            (LensKind::PlaneParallel, _) => unreachable!("{PLANE_IS_NOT_CENTRAL}"),
        }
        Ok(())
    }

    /// The origin of pixel (row, col)'s ray: the eye, or for
    /// omni-directional stereo the eye offset along its longitude's tangent.
    pub fn origin(&self, row: usize, col: usize) -> DVec3 {
        if self.ods == 0.0 || self.kind != LensKind::Spherical {
            return self.eye;
        }
        let (psi, _) = self.angles(row, col, self.compat);
        match self.compat {
            Compat::Sound => self.eye + self.ods * (-psi.sin() * self.forward + psi.cos() * self.right),
            // yt's offset `s d (-sin lam, cos lam, 0)` is in world axes, not
            // rotated with the camera; its lam is -psi in our columns.
            Compat::Yt { .. } => self.eye + self.ods * DVec3::new(psi.sin(), psi.cos(), 0.0),
        }
    }
}

impl Lens for Central {
    fn resolution(&self) -> (usize, usize) {
        (self.nx, self.ny)
    }

    fn ray(&self, row: usize, col: usize) -> Ray {
        let origin = self.origin(row, col);
        let Some(dir) = self.direction(row, col) else {
            return match self.compat {
                // yt's zero-length ray (v = 0): it samples the eye's cell 5
                // times with dt = 0.2. A ray of length 1e-12 with the path
                // in units of its length does the same.
                Compat::Yt { .. } => Ray { origin, dir: self.forward, t_min: 0.0, t_max: 1e-12 },
                Compat::Sound => Ray { origin, dir: self.forward, t_min: 0.0, t_max: 0.0 },
            };
        };
        match (self.kind, self.compat) {
            (LensKind::Perspective, Compat::Sound) => {
                let c = dir.dot(self.forward);
                Ray { origin, dir, t_min: self.near / c, t_max: self.far / c }
            }
            (LensKind::Perspective, Compat::Yt { length, width }) => {
                let (nx, ny) = (self.nx as f64, self.ny as f64);
                let a = |k: usize, n: f64| if n > 1.0 { k as f64 / (n - 1.0) } else { 0.5 };
                let v = width.0 * (a(col, nx) - 0.5) * self.right
                    + width.1 * (0.5 - a(row, ny)) * self.up
                    + length * self.forward;
                Ray { origin, dir, t_min: 0.0, t_max: v.length() }
            }
            (_, Compat::Yt { length, .. }) => Ray { origin, dir, t_min: 0.0, t_max: length },
            (_, Compat::Sound) => Ray { origin, dir, t_min: self.near, t_max: self.far },
        }
    }

    fn footprint(&self, lo: DVec3, hi: DVec3) -> PixelRect {
        let full = PixelRect::full(self.nx, self.ny);
        if self.kind != LensKind::Perspective || self.ods != 0.0 {
            return full;
        }
        // Pinhole projection of the box's corners, when all lie in front of
        // the eye (else the box may cover any pixel).
        let (mut xmin, mut xmax, mut ymin, mut ymax) =
            (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for corner in box_corners(lo, hi) {
            let c = corner - self.eye;
            let z = c.dot(self.forward);
            if z <= 1e-12 * (hi - lo).length().max(1e-300) {
                return full;
            }
            let (x, y) = (c.dot(self.right) / z, c.dot(self.up) / z);
            xmin = xmin.min(x);
            xmax = xmax.max(x);
            ymin = ymin.min(y);
            ymax = ymax.max(y);
        }
        // Inverse of the pixel rules above (both modes: the yt grid is
        // within half a pixel of the sound one for the same extent), with
        // two pixels of margin.
        let (nx, ny) = (self.nx as f64, self.ny as f64);
        let (tx, ty) = match self.compat {
            Compat::Sound => {
                let t = (self.fov / 2.0).tan();
                (t, t * ny / nx)
            }
            Compat::Yt { length, width } => (width.0 / 2.0 / length, width.1 / 2.0 / length),
        };
        let col = |x: f64| (x / tx + 1.0) * nx / 2.0 - 0.5;
        let row = |y: f64| (1.0 - y / ty) * ny / 2.0 - 0.5;
        let c0 = (col(xmin).floor() - 2.0).max(0.0);
        let c1 = (col(xmax).ceil() + 2.0).min(nx - 1.0);
        let r0 = (row(ymax).floor() - 2.0).max(0.0);
        let r1 = (row(ymin).ceil() + 2.0).min(ny - 1.0);
        if c1 < c0 || r1 < r0 {
            return PixelRect { x0: 0, y0: 0, w: 0, h: 0 };
        }
        PixelRect { x0: c0 as usize, y0: r0 as usize, w: (c1 - c0) as usize + 1, h: (r1 - r0) as usize + 1 }
    }

    fn common_direction(&self) -> Option<DVec3> {
        None
    }

    fn eye(&self) -> Option<DVec3> {
        Some(self.eye)
    }

    fn pixel_size(&self, t: f64) -> f64 {
        let n = self.nx as f64;
        t.max(0.0)
            * match (self.kind, self.compat) {
                (LensKind::Perspective, Compat::Sound) => 2.0 * (self.fov / 2.0).tan() / n,
                (LensKind::Perspective, Compat::Yt { length, width }) => width.0 / length / (n - 1.0).max(1.0),
                (LensKind::Fisheye, _) => self.fov / n,
                (LensKind::Spherical, _) => 2.0 * std::f64::consts::PI / n,
                (LensKind::PlaneParallel, _) => unreachable!("{PLANE_IS_NOT_CENTRAL}"),
            }
    }
}

/// Any of the lenses, as one value (what scenes and the pipeline hold).
#[derive(Clone, Debug)]
pub enum Camera {
    PlaneParallel(PlaneParallel),
    Central(Central),
}

impl Lens for Camera {
    fn resolution(&self) -> (usize, usize) {
        match self {
            Camera::PlaneParallel(c) => c.resolution(),
            Camera::Central(c) => c.resolution(),
        }
    }
    fn ray(&self, row: usize, col: usize) -> Ray {
        match self {
            Camera::PlaneParallel(c) => c.ray(row, col),
            Camera::Central(c) => c.ray(row, col),
        }
    }
    fn footprint(&self, lo: DVec3, hi: DVec3) -> PixelRect {
        match self {
            Camera::PlaneParallel(c) => c.footprint(lo, hi),
            Camera::Central(c) => c.footprint(lo, hi),
        }
    }
    fn common_direction(&self) -> Option<DVec3> {
        match self {
            Camera::PlaneParallel(c) => c.common_direction(),
            Camera::Central(c) => c.common_direction(),
        }
    }
    fn eye(&self) -> Option<DVec3> {
        match self {
            Camera::PlaneParallel(c) => c.eye(),
            Camera::Central(c) => c.eye(),
        }
    }
    fn pixel_size(&self, t: f64) -> f64 {
        match self {
            Camera::PlaneParallel(c) => c.pixel_size(t),
            Camera::Central(c) => c.pixel_size(t),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_lens_has_its_name_and_default_fov() {
        let names: Vec<&str> = LensKind::ALL.iter().map(|k| k.name()).collect();
        assert_eq!(names, ["plane-parallel", "perspective", "fisheye", "spherical"]);
        assert_eq!(LensKind::default(), LensKind::PlaneParallel);
        assert_eq!(LensKind::PlaneParallel.default_fov(), None);
        assert_eq!(LensKind::Perspective.default_fov(), Some(60.0));
        assert_eq!(LensKind::Fisheye.default_fov(), Some(180.0));
        assert_eq!(LensKind::Spherical.default_fov(), Some(60.0));
        let central: Vec<bool> = LensKind::ALL.iter().map(|k| k.is_central()).collect();
        assert_eq!(central, [false, true, true, true]);
    }

    #[test]
    fn fovs_are_checked_at_the_edges_of_each_lens_range() {
        let ok = |k: LensKind, f: f64| k.check_fov(f).is_ok();
        let p = LensKind::Perspective;
        assert!(ok(p, 1e-9) && ok(p, 179.999));
        assert!(!ok(p, 0.0) && !ok(p, 180.0) && !ok(p, -1.0) && !ok(p, f64::NAN));
        assert_eq!(
            p.check_fov(180.0).unwrap_err().to_string(),
            "invalid setting: --fov 180: a perspective fov must lie in (0, 180) degrees"
        );
        let f = LensKind::Fisheye;
        assert!(ok(f, 1e-9) && ok(f, 180.0) && ok(f, 360.0));
        assert!(!ok(f, 0.0) && !ok(f, 360.001) && !ok(f, f64::NAN));
        assert_eq!(
            f.check_fov(361.0).unwrap_err().to_string(),
            "invalid setting: --fov 361: a fisheye fov must lie in (0, 360] degrees"
        );
        // The spherical lens covers the sphere whatever the fov (render warns).
        assert!(ok(LensKind::Spherical, 400.0) && ok(LensKind::PlaneParallel, 400.0));
    }

    #[test]
    fn fisheye_images_are_square_and_spherical_ones_two_to_one() {
        let f = LensKind::Fisheye;
        assert_eq!(f.image_size((64, 64), false).unwrap(), (64, 64));
        assert_eq!(
            f.image_size((64, 32), false).unwrap_err().to_string(),
            "invalid setting: --lens fisheye makes a square image: --resolution 64x32"
        );
        let s = LensKind::Spherical;
        assert_eq!(s.image_size((64, 64), false).unwrap(), (64, 32));
        assert_eq!(s.image_size((1, 1), false).unwrap(), (1, 1));
        assert_eq!(s.image_size((64, 48), false).unwrap(), (64, 48));
        // yt's rays take the shape given.
        assert_eq!(s.image_size((64, 64), true).unwrap(), (64, 64));
        assert_eq!(LensKind::Perspective.image_size((64, 32), false).unwrap(), (64, 32));
        assert_eq!(LensKind::PlaneParallel.image_size((64, 64), false).unwrap(), (64, 64));
    }

    #[test]
    fn central_flags_belong_to_central_lenses() {
        let all = LensFlags { position: true, fov: true, near: true, far: true, yt_lens: true, stereo: true };
        for k in [LensKind::Perspective, LensKind::Fisheye, LensKind::Spherical] {
            assert!(k.check_flags(all).is_ok(), "{k:?}");
        }
        let pp = |f: LensFlags| LensKind::PlaneParallel.check_flags(f).map_err(|e| e.to_string());
        assert_eq!(pp(LensFlags::default()), Ok(()));
        let central =
            "invalid setting: --position, --fov, --near and --far belong to --lens perspective, fisheye or spherical";
        for f in [
            LensFlags { position: true, ..Default::default() },
            LensFlags { fov: true, ..Default::default() },
            LensFlags { near: true, ..Default::default() },
            LensFlags { far: true, ..Default::default() },
        ] {
            assert_eq!(pp(f).unwrap_err(), central);
        }
        assert_eq!(
            pp(LensFlags { yt_lens: true, ..Default::default() }).unwrap_err(),
            "invalid setting: --yt-lens belongs to --lens perspective, fisheye or spherical"
        );
        assert_eq!(
            pp(LensFlags { stereo: true, ..Default::default() }).unwrap_err(),
            "invalid setting: --stereo needs --lens perspective or spherical (yt's plane-parallel pair: see docs/cameras.md)"
        );
    }

    #[test]
    fn stereo_eyes_move_by_lens() {
        let lens =
            |k: LensKind| Central::new(k, DVec3::ZERO, DVec3::X, DVec3::Z, 90.0, 0.0, f64::INFINITY, 8, 8).unwrap();
        let mut p = lens(LensKind::Perspective);
        p.set_eye_offset(-0.25).unwrap();
        // right = forward x up = x x z = -y.
        assert_eq!((p.eye, p.ods), (DVec3::new(0.0, 0.25, 0.0), 0.0));
        let mut s = lens(LensKind::Spherical);
        s.set_eye_offset(0.25).unwrap();
        assert_eq!((s.eye, s.ods), (DVec3::ZERO, 0.25));
        let mut y = lens(LensKind::Spherical);
        y.compat = Compat::Yt { length: 1.0, width: (1.0, 1.0) };
        y.set_eye_offset(0.25).unwrap();
        assert_eq!(y.ods, -0.25);
        let mut f = lens(LensKind::Fisheye);
        assert!(f.set_eye_offset(0.0).is_ok());
        assert_eq!(
            f.set_eye_offset(0.25).unwrap_err().to_string(),
            "invalid setting: --stereo needs --lens perspective or spherical, not fisheye"
        );
        let plane = Central::new(LensKind::PlaneParallel, DVec3::ZERO, DVec3::X, DVec3::Z, 90.0, 0.0, 1.0, 8, 8);
        assert!(plane.is_err());
    }
}
