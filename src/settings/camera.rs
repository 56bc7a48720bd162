//! Camera settings: the lens chosen and its parameters as given (`None`
//! means "from the dataset"), resolved against a hierarchy into a
//! [`Camera`]. The lens formulas themselves live in [`crate::camera`].

use crate::amr::Hierarchy;
use crate::camera::{Camera, LensFlags, LensKind, PlaneParallel};
use crate::error::{Error, Result};
use glam::DVec3;

/// Camera settings; `None` means "from the dataset" (see [`CameraSettings::resolve`]).
#[derive(Clone, Debug)]
pub struct CameraSettings {
    pub center: Option<DVec3>,
    pub normal: DVec3,
    pub north: DVec3,
    pub width: Option<(f64, f64)>,
    pub depth: Option<f64>,
    pub resolution: (usize, usize),
    pub lens: LensKind,
    /// The eye of a central lens (default: see [`CameraSettings::resolve`]).
    pub position: Option<DVec3>,
    /// Field of view in degrees (perspective: horizontal, default 60;
    /// fisheye: of the disc, default 180).
    pub fov: Option<f64>,
    /// Clipping distances of a central lens (default 0 and unbounded).
    pub near: Option<f64>,
    pub far: Option<f64>,
    /// yt 4.4.3's rays for the central lenses (`--yt-lens`): the ray
    /// length is `depth` (perspective: W2, the image plane's distance, with
    /// `width` its extent; fisheye: the radius; spherical: W0), the view
    /// direction is `normal`.
    pub yt_lens: bool,
    /// A stereo eye: the eye moved by this much along `right` (perspective)
    /// or the omni-directional stereo offset (spherical); negative = left.
    pub eye_offset: f64,
}

impl Default for CameraSettings {
    fn default() -> Self {
        CameraSettings {
            center: None,
            normal: DVec3::new(1.0, 1.0, 1.0),
            north: DVec3::new(0.0, 0.0, 1.0),
            width: None,
            depth: None,
            resolution: (512, 512),
            lens: LensKind::PlaneParallel,
            position: None,
            fov: None,
            near: None,
            far: None,
            yt_lens: false,
            eye_offset: 0.0,
        }
    }
}

impl CameraSettings {
    /// The camera these settings describe for the dataset `h`.
    ///
    /// Plane-parallel: see [`CameraSettings::resolve_plane`]. Central
    /// lenses: the eye is `position`; without it, the perspective eye sits
    /// on the -normal side of the centre at the distance where the default
    /// width fills the fov, and the fisheye and spherical eyes at the
    /// centre. They look at `center` (default: the domain centre) when a
    /// position is given, else along `normal`.
    pub fn resolve(&self, h: &Hierarchy) -> Result<Camera> {
        use crate::camera::{Central, Compat};
        let kind = self.lens;
        kind.check_flags(LensFlags {
            position: self.position.is_some(),
            fov: self.fov.is_some(),
            near: self.near.is_some(),
            far: self.far.is_some(),
            yt_lens: self.yt_lens,
            stereo: self.eye_offset != 0.0,
        })?;
        // The lens without a field of view is the plane-parallel camera.
        let Some(default_fov) = kind.default_fov() else {
            return Ok(Camera::PlaneParallel(self.resolve_plane(h)?));
        };
        let (nx, ny) = kind.image_size(self.resolution, self.yt_lens)?;
        let fov = self.fov.unwrap_or(default_fov);
        kind.check_fov(fov)?;
        let center = self.center.unwrap_or(0.5 * (h.domain_left + h.domain_right));
        let (eye, forward) = match self.position {
            Some(p) if self.yt_lens => (p, self.normal),
            Some(p) => {
                let d = center - p;
                // A NaN position (from a library caller) is refused here too.
                if !(d.length() > 1e-12 * (h.domain_right - h.domain_left).length()) {
                    return Err(Error::invalid(format!(
                        "--position {:?} is at the focus --center {:?}: the eye needs a direction to look in",
                        p.to_array(),
                        center.to_array()
                    )));
                }
                (p, d)
            }
            None if kind == LensKind::Perspective && !self.yt_lens => {
                let plane = self.resolve_plane(h)?;
                let dist = 0.5 * plane.width.0 / (fov.to_radians() / 2.0).tan();
                (plane.center - dist * plane.normal, plane.normal)
            }
            None => (center, self.normal),
        };
        let near = self.near.unwrap_or(0.0);
        let far = self.far.unwrap_or(f64::INFINITY);
        let mut c = Central::new(kind, eye, forward, self.north, fov, near, far, nx, ny)?;
        if self.yt_lens {
            let length = self.depth.filter(|d| *d > 0.0 && d.is_finite()).ok_or_else(|| {
                Error::invalid("--yt-lens needs --depth: yt's ray length (W2, the fisheye radius or W0)")
            })?;
            let width = self.width.unwrap_or((1.0, 1.0));
            c.compat = Compat::Yt { length, width };
        }
        c.set_eye_offset(self.eye_offset)?;
        Ok(Camera::Central(c))
    }

    /// The plane-parallel view. Defaults: the centre of the domain (or the
    /// dataset's focus), a width and height that take in the whole domain
    /// from this direction (its projection onto the image plane, widened
    /// to square pixels), and a depth that takes in the whole domain from
    /// *any* direction ([`orbit_safe_depth`]), so that turning the view
    /// (an orbit movie) never crops it.
    pub fn resolve_plane(&self, h: &Hierarchy) -> Result<PlaneParallel> {
        let (nx, ny) = self.resolution;
        if let (Some((fc, fw)), None, None) = (h.focus, self.center, self.width) {
            let aspect = nx.max(1) as f64 / ny.max(1) as f64;
            return PlaneParallel::new(
                fc,
                self.normal,
                self.north,
                (fw, fw / aspect),
                self.depth.unwrap_or_else(|| orbit_safe_depth(h, fc)),
                nx,
                ny,
            );
        }
        let center = self.center.unwrap_or(0.5 * (h.domain_left + h.domain_right));
        // The basis of this view (also validates normal and north).
        let probe = PlaneParallel::new(center, self.normal, self.north, (1.0, 1.0), 1.0, nx.max(1), ny.max(1))?;
        let half = 0.5 * (h.domain_right - h.domain_left);
        let reach = |v: DVec3| half.x * v.x.abs() + half.y * v.y.abs() + half.z * v.z.abs();
        let (wh, wv) = (2.0 * reach(probe.right), 2.0 * reach(probe.up));
        let aspect = nx.max(1) as f64 / ny.max(1) as f64;
        // A small margin so the silhouette does not touch the frame.
        let w = 1.04 * wh.max(wv * aspect);
        let width = self.width.unwrap_or((w, w / aspect));
        let depth = self.depth.unwrap_or_else(|| orbit_safe_depth(h, center));
        PlaneParallel::new(center, self.normal, self.north, width, depth, nx, ny)
    }
}

/// The default slab depth about `center`: twice the distance to the
/// domain's farthest corner, so the slab holds the whole domain whatever
/// the view direction.
pub fn orbit_safe_depth(h: &Hierarchy, center: DVec3) -> f64 {
    let (lo, hi) = (h.domain_left, h.domain_right);
    let far = DVec3::new(
        (center.x - lo.x).abs().max((hi.x - center.x).abs()),
        (center.y - lo.y).abs().max((hi.y - center.y).abs()),
        (center.z - lo.z).abs().max((hi.z - center.z).abs()),
    );
    2.0 * far.length()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Lens;

    /// The unit cube, one grid.
    fn cube() -> Hierarchy {
        let grids = vec![("root".to_string(), 0, DVec3::ZERO, DVec3::ONE, [8; 3])];
        Hierarchy::new("cube", DVec3::ZERO, DVec3::ONE, [8; 3], vec![2], grids, vec!["density".into()]).unwrap()
    }

    /// Looking along +x at the unit cube, z up: the default width is the
    /// cube's face widened by 4%, 1.04.
    fn along_x(lens: LensKind) -> CameraSettings {
        CameraSettings { normal: DVec3::X, north: DVec3::Z, resolution: (64, 64), lens, ..Default::default() }
    }

    fn central(s: &CameraSettings) -> crate::camera::Central {
        match s.resolve(&cube()).unwrap() {
            Camera::Central(c) => c,
            Camera::PlaneParallel(_) => panic!("{:?} made a plane-parallel camera", s.lens),
        }
    }

    fn close(a: DVec3, b: DVec3) -> bool {
        (a - b).length() < 1e-12
    }

    #[test]
    fn the_default_plane_parallel_view_takes_in_the_domain() {
        let Camera::PlaneParallel(p) = along_x(LensKind::PlaneParallel).resolve(&cube()).unwrap() else {
            panic!("not plane-parallel")
        };
        assert_eq!(p.center, DVec3::splat(0.5));
        assert!((p.width.0 - 1.04).abs() < 1e-12 && (p.width.1 - 1.04).abs() < 1e-12, "{:?}", p.width);
        // The depth takes in the cube from any direction: its diagonal.
        assert!((p.depth - 3f64.sqrt()).abs() < 1e-12, "{}", p.depth);
        let s = CameraSettings { fov: Some(30.0), ..along_x(LensKind::PlaneParallel) };
        assert_eq!(
            s.resolve(&cube()).unwrap_err().to_string(),
            "invalid setting: --position, --fov, --near and --far belong to --lens perspective, fisheye or spherical"
        );
    }

    /// An orbit's views (any normal, a given width, an off-centre centre)
    /// all keep every corner of the domain inside the default slab, and
    /// the depth does not change as the view turns.
    #[test]
    fn the_default_depth_never_crops_the_domain_in_an_orbit() {
        let h = cube();
        for center in [None, Some(DVec3::new(0.2, 0.7, 0.4))] {
            let mut depths = Vec::new();
            for k in 0..36 {
                let a = (k as f64 * 10.0).to_radians();
                let normal = DVec3::new(a.cos(), a.sin(), 0.3 * (2.0 * a).sin());
                for width in [None, Some((0.3, 0.3))] {
                    let s = CameraSettings { normal, north: DVec3::Z, center, width, ..Default::default() };
                    let p = s.resolve_plane(&h).unwrap();
                    depths.push(p.depth);
                    for i in 0..8 {
                        let corner = DVec3::new((i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64);
                        let d = (corner - p.center).dot(p.normal).abs();
                        assert!(
                            d <= 0.5 * p.depth + 1e-12,
                            "normal {normal}: corner {corner} at {d} outside depth {}",
                            p.depth
                        );
                    }
                }
            }
            assert!(depths.iter().all(|&d| d == depths[0]), "the depth changes with the view: {depths:?}");
        }
    }

    #[test]
    fn the_default_perspective_eye_puts_the_default_width_in_the_fov() {
        for fov in [None, Some(90.0), Some(30.0)] {
            let c = central(&CameraSettings { fov, ..along_x(LensKind::Perspective) });
            let deg = fov.unwrap_or(60.0);
            assert!((c.fov - deg.to_radians()).abs() < 1e-15);
            // 0.5 width / tan(fov/2) back from the centre, along -normal.
            let dist = 0.5 * 1.04 / (deg.to_radians() / 2.0).tan();
            assert!(close(c.eye, DVec3::new(0.5 - dist, 0.5, 0.5)), "fov {deg}: eye {:?}", c.eye);
            assert!(close(c.forward, DVec3::X));
            // The outer edge of the image (column -1/2) meets the focal plane at -width/2.
            let t = (c.fov / 2.0).tan();
            assert!((dist * t - 0.52).abs() < 1e-12);
            assert_eq!(c.resolution(), (64, 64));
        }
        // 90 degrees: the eye is half a width back.
        let c = central(&CameraSettings { fov: Some(90.0), ..along_x(LensKind::Perspective) });
        assert!(close(c.eye, DVec3::new(0.5 - 0.52, 0.5, 0.5)), "{:?}", c.eye);
    }

    #[test]
    fn fisheye_and_spherical_eyes_sit_at_the_centre() {
        let f = central(&along_x(LensKind::Fisheye));
        assert_eq!((f.eye, f.forward, f.resolution()), (DVec3::splat(0.5), DVec3::X, (64, 64)));
        assert!((f.fov - std::f64::consts::PI).abs() < 1e-15);
        let s = central(&along_x(LensKind::Spherical));
        assert_eq!((s.eye, s.resolution()), (DVec3::splat(0.5), (64, 32)));
        let bad = CameraSettings { resolution: (64, 32), ..along_x(LensKind::Fisheye) };
        assert_eq!(
            bad.resolve(&cube()).unwrap_err().to_string(),
            "invalid setting: --lens fisheye makes a square image: --resolution 64x32"
        );
        // A position looks at the centre.
        let p = central(&CameraSettings { position: Some(DVec3::new(0.5, 3.0, 0.5)), ..along_x(LensKind::Fisheye) });
        assert!(close(p.forward, -DVec3::Y), "{:?}", p.forward);
    }

    #[test]
    fn a_stereo_eye_moves_along_right() {
        let c = central(&CameraSettings { fov: Some(90.0), eye_offset: 0.1, ..along_x(LensKind::Perspective) });
        // right = x cross z = -y.
        assert!(close(c.eye, DVec3::new(0.5 - 0.52, 0.4, 0.5)), "{:?}", c.eye);
        let s = central(&CameraSettings { eye_offset: -0.1, ..along_x(LensKind::Spherical) });
        assert_eq!(s.ods, -0.1);
    }
}
