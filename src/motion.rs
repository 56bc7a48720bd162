//! Camera motion: the seed's "move the camera, zoom, make a series of
//! renderings", as pure functions on a [`View`], and keyframed paths.
//!
//! A view is an eye `position`, a unit view direction `forward`, a unit
//! `up` perpendicular to it, the `focus` the view turns about, a field of
//! view (central lenses) and a width (plane-parallel). What each operation
//! keeps fixed:
//!
//! | operation | moves | keeps |
//! |---|---|---|
//! | `orbit(deg, axis)` | the eye on a circle about `axis` (default `up`) through the focus; forward and up turn with it | focus, distance to it, fov, width |
//! | `zoom(f)` | the eye towards the focus, to `1/f` of its distance (a dolly); with the eye at the focus, the fov to `1/f` (a zoom lens); the width to `1/f` | focus, direction, up |
//! | `pan(dx, dy)` | eye and focus together, `dx` along right, `dy` along up | direction, up, distance |
//! | `yaw(deg)` | forward about up, through the eye (turn the head left for > 0) | eye, up |
//! | `pitch(deg)` | forward and up about right, through the eye (look up for > 0) | eye, right |
//! | `roll(deg)` | up about forward (counter-clockwise on screen for > 0) | eye, forward |
//! | `move_to(p, steps, linear/exponential)` | the eye to `p` in `steps` views: equal steps, or the distance to the focus changing by equal factors | direction, up, focus |
//!
//! Angles are in degrees and reduced modulo 360 before any trigonometry, so
//! a full turn is exactly the identity (a 360-degree orbit comes back to
//! the first frame bit for bit).
//!
//! Keyframe paths ([`path`]): Catmull-Rom splines through the keyframes'
//! positions and focuses (uniform parameter, end tangents from the
//! neighbouring segment), orientation by spherical interpolation (slerp)
//! of the keyframes' rotations, fov linearly, all over each keyframe
//! interval's local time.

use crate::error::{Error, Result};
use glam::{DMat3, DQuat, DVec3};

/// A camera's pose (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    pub position: DVec3,
    pub forward: DVec3,
    pub up: DVec3,
    pub focus: DVec3,
    pub fov: f64,
    pub width: f64,
}

/// Rotation by `deg` degrees about unit `axis`: exactly the identity for
/// multiples of 360.
fn rotation(axis: DVec3, deg: f64) -> Option<DQuat> {
    let d = deg.rem_euclid(360.0);
    if d == 0.0 {
        return None;
    }
    Some(DQuat::from_axis_angle(axis.normalize(), d.to_radians()))
}

fn rotate(q: Option<DQuat>, v: DVec3) -> DVec3 {
    match q {
        Some(q) => q * v,
        None => v,
    }
}

/// How [`View::move_to`] spaces its steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Spacing {
    Linear,
    Exponential,
}

impl View {
    pub fn right(&self) -> DVec3 {
        self.forward.cross(self.up).normalize()
    }

    pub fn orbit(&self, deg: f64, axis: Option<DVec3>) -> View {
        let q = rotation(axis.unwrap_or(self.up), deg);
        View {
            position: self.focus + rotate(q, self.position - self.focus),
            forward: rotate(q, self.forward),
            up: rotate(q, self.up),
            ..*self
        }
    }

    pub fn zoom(&self, f: f64) -> View {
        let d = self.position - self.focus;
        let at_focus = d.length() <= 1e-12 * (1.0 + self.focus.length());
        View {
            position: if at_focus { self.position } else { self.focus + d / f },
            fov: if at_focus { self.fov / f } else { self.fov },
            width: self.width / f,
            ..*self
        }
    }

    pub fn pan(&self, dx: f64, dy: f64) -> View {
        let s = dx * self.right() + dy * self.up;
        View { position: self.position + s, focus: self.focus + s, ..*self }
    }

    pub fn yaw(&self, deg: f64) -> View {
        View { forward: rotate(rotation(self.up, deg), self.forward), ..*self }
    }

    pub fn pitch(&self, deg: f64) -> View {
        let q = rotation(-self.right(), -deg);
        View { forward: rotate(q, self.forward), up: rotate(q, self.up), ..*self }
    }

    pub fn roll(&self, deg: f64) -> View {
        View { up: rotate(rotation(-self.forward, deg), self.up), ..*self }
    }

    /// `steps` views from this one (the first) to the eye at `target` (the
    /// last).
    pub fn move_to(&self, target: DVec3, steps: usize, spacing: Spacing) -> Vec<View> {
        let n = steps.max(1);
        (0..n)
            .map(|i| {
                let t = if n == 1 { 1.0 } else { i as f64 / (n - 1) as f64 };
                let p = match spacing {
                    Spacing::Linear => self.position.lerp(target, t),
                    Spacing::Exponential => {
                        // Equal factors in the distance to the focus, the
                        // direction to it interpolated linearly.
                        let (a, b) = (self.position - self.focus, target - self.focus);
                        let (la, lb) = (a.length(), b.length());
                        if la > 0.0 && lb > 0.0 {
                            let dir = a.normalize().lerp(b.normalize(), t).normalize();
                            self.focus + dir * la * (lb / la).powf(t)
                        } else {
                            self.position.lerp(target, t)
                        }
                    }
                };
                if i == n - 1 {
                    View { position: target, ..*self }
                } else {
                    View { position: p, ..*self }
                }
            })
            .collect()
    }

    /// The rotation taking (x, y, z) to (right, up, -forward).
    fn orientation(&self) -> DQuat {
        DQuat::from_mat3(&DMat3::from_cols(self.right(), self.up, -self.forward)).normalize()
    }
}

/// A keyframe of a camera path: at time `t`, the eye, what it looks at,
/// up and fov.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keyframe {
    pub t: f64,
    pub position: DVec3,
    pub focus: DVec3,
    pub up: DVec3,
    pub fov: f64,
}

impl Keyframe {
    fn view(&self) -> Result<View> {
        let f = self.focus - self.position;
        // Not `== 0.0`: a NaN length (a NaN position or focus) must be refused too.
        if !(f.length() > 0.0) {
            return Err(Error::invalid(format!("keyframe at t = {}: position equals focus", self.t)));
        }
        let f = f.normalize();
        let u = self.up - self.up.dot(f) * f;
        // Not `<=`: a NaN up vector must be refused too.
        if !(u.length() > 1e-9 * self.up.length()) {
            return Err(Error::invalid(format!("keyframe at t = {}: up is parallel to the view", self.t)));
        }
        Ok(View {
            position: self.position,
            forward: f,
            up: u.normalize(),
            focus: self.focus,
            fov: self.fov,
            width: 0.0,
        })
    }
}

/// Check a path: at least two keyframes, times strictly increasing and
/// finite, every keyframe a valid view.
pub fn check_path(keys: &[Keyframe]) -> Result<()> {
    if keys.len() < 2 {
        return Err(Error::invalid("a camera path needs at least two keyframes"));
    }
    for w in keys.windows(2) {
        // NaN times fail `is_finite`, so `<=` needs no NaN care here.
        if w[1].t <= w[0].t || !w[0].t.is_finite() || !w[1].t.is_finite() {
            return Err(Error::invalid(format!("keyframe times must increase: {} then {}", w[0].t, w[1].t)));
        }
    }
    for k in keys {
        k.view()?;
        if !(k.fov > 0.0 && k.fov.is_finite()) {
            return Err(Error::invalid(format!("keyframe at t = {}: fov {} must be positive", k.t, k.fov)));
        }
    }
    Ok(())
}

fn catmull_rom(p0: DVec3, p1: DVec3, p2: DVec3, p3: DVec3, s: f64) -> DVec3 {
    let (s2, s3) = (s * s, s * s * s);
    0.5 * ((2.0 * p1)
        + (-p0 + p2) * s
        + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * s2
        + (-p0 + 3.0 * p1 - 3.0 * p2 + p3) * s3)
}

/// The view at time `t` on the path through `keys` (checked with
/// [`check_path`]; `t` is clamped to the keyframes' span). At a
/// keyframe's time the view is exactly that keyframe's.
pub fn path(keys: &[Keyframe], t: f64) -> Result<View> {
    check_path(keys)?;
    let n = keys.len();
    let t = t.clamp(keys[0].t, keys[n - 1].t);
    let i = keys.windows(2).position(|w| t < w[1].t).unwrap_or(n - 2);
    let (a, b) = (&keys[i], &keys[i + 1]);
    let s = (t - a.t) / (b.t - a.t);
    if s == 0.0 {
        return a.view();
    }
    if t == keys[n - 1].t {
        return keys[n - 1].view();
    }
    // End tangents: reflect the missing neighbour.
    let prev =
        |k: usize, f: fn(&Keyframe) -> DVec3| if k == 0 { 2.0 * f(&keys[0]) - f(&keys[1]) } else { f(&keys[k - 1]) };
    let next = |k: usize, f: fn(&Keyframe) -> DVec3| {
        if k + 1 >= n {
            2.0 * f(&keys[n - 1]) - f(&keys[n - 2])
        } else {
            f(&keys[k + 1])
        }
    };
    let pos = |k: &Keyframe| k.position;
    let foc = |k: &Keyframe| k.focus;
    let position = catmull_rom(prev(i, pos), a.position, b.position, next(i + 1, pos), s);
    let focus = catmull_rom(prev(i, foc), a.focus, b.focus, next(i + 1, foc), s);
    let (va, vb) = (a.view()?, b.view()?);
    let q = va.orientation().slerp(vb.orientation(), s);
    let (up, back) = (q * DVec3::Y, q * DVec3::Z);
    Ok(View { position, forward: -back, up, focus, fov: a.fov + (b.fov - a.fov) * s, width: 0.0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v() -> View {
        View {
            position: DVec3::new(0.5, -1.0, 0.5),
            forward: DVec3::Y,
            up: DVec3::Z,
            focus: DVec3::splat(0.5),
            fov: 60.0,
            width: 1.0,
        }
    }

    #[test]
    fn full_turns_are_exactly_the_identity() {
        assert_eq!(v().orbit(360.0, None), v());
        assert_eq!(v().orbit(720.0, Some(DVec3::X)), v());
        let mut w = v();
        for _ in 0..4 {
            w = w.orbit(90.0, None);
        }
        assert!((w.position - v().position).length() < 1e-12);
    }

    #[test]
    fn orbit_keeps_the_focus_and_the_distance() {
        let w = v().orbit(90.0, None);
        assert!((w.position - DVec3::new(2.0, 0.5, 0.5)).length() < 1e-12, "{w:?}");
        assert!((w.forward - DVec3::new(-1.0, 0.0, 0.0)).length() < 1e-12);
        assert_eq!(w.up, DVec3::Z);
        assert!(((w.position - w.focus).length() - 1.5).abs() < 1e-12);
    }

    #[test]
    fn zoom_yaw_pitch_roll_pan_keep_what_they_say() {
        let z = v().zoom(3.0);
        assert!((z.position - DVec3::new(0.5, 0.0, 0.5)).length() < 1e-12);
        assert_eq!((z.forward, z.up, z.focus, z.fov), (v().forward, v().up, v().focus, 60.0));
        assert!((z.width - 1.0 / 3.0).abs() < 1e-15);
        let y = v().yaw(90.0);
        assert_eq!(y.position, v().position);
        assert!((y.forward - DVec3::new(-1.0, 0.0, 0.0)).length() < 1e-12, "yaw left: {:?}", y.forward);
        let p = v().pitch(90.0);
        assert!((p.forward - DVec3::Z).length() < 1e-12, "pitch up: {:?}", p.forward);
        assert!((p.up - DVec3::new(0.0, -1.0, 0.0)).length() < 1e-12);
        let r = v().roll(90.0);
        assert!((r.up - DVec3::new(-1.0, 0.0, 0.0)).length() < 1e-12, "roll ccw: {:?}", r.up);
        let pa = v().pan(0.1, 0.2);
        assert!((pa.position - DVec3::new(0.6, -1.0, 0.7)).length() < 1e-12);
        assert!((pa.focus - DVec3::new(0.6, 0.5, 0.7)).length() < 1e-12);
    }

    #[test]
    fn move_to_spaces_steps_linearly_or_by_equal_factors() {
        let target = DVec3::new(0.5, 0.4, 0.5);
        let lin = v().move_to(target, 3, Spacing::Linear);
        assert!((lin[1].position - DVec3::new(0.5, -0.3, 0.5)).length() < 1e-12);
        assert_eq!(lin[2].position, target);
        let ex = v().move_to(target, 3, Spacing::Exponential);
        let d: Vec<f64> = ex.iter().map(|w| (w.position - w.focus).length()).collect();
        assert!((d[1] / d[0] - d[2] / d[1]).abs() < 1e-12, "{d:?}");
    }

    #[test]
    fn zoom_at_the_focus_narrows_the_fov() {
        let at = View { position: v().focus, ..v() };
        let z = at.zoom(2.0);
        assert_eq!((z.position, z.fov, z.width), (at.position, 30.0, 0.5));
    }

    #[test]
    fn exponential_steps_scale_the_distance_by_equal_factors() {
        // From distance 1.5 to 0.375 in 3 views: 1.5, 0.75, 0.375.
        let target = DVec3::new(0.5, 0.125, 0.5);
        let ex = v().move_to(target, 3, Spacing::Exponential);
        assert!((ex[1].position - DVec3::new(0.5, -0.25, 0.5)).length() < 1e-12, "{:?}", ex[1].position);
        assert_eq!(ex[2].position, target);
        assert_eq!(v().move_to(target, 0, Spacing::Linear).len(), 1);
    }

    #[test]
    fn catmull_rom_is_linear_on_evenly_spaced_points_and_smooth_otherwise() {
        let x = |v: f64| DVec3::new(v, 0.0, 0.0);
        assert_eq!(catmull_rom(x(0.0), x(1.0), x(2.0), x(3.0), 0.25), x(1.25));
        // 1, 1, 2, 2: 1 + (s + 3 s^2 - 2 s^3) / 2 (a smoothstep from 1 to 2).
        assert_eq!(catmull_rom(x(1.0), x(1.0), x(2.0), x(2.0), 0.25), x(1.203125));
        assert_eq!(catmull_rom(x(1.0), x(1.0), x(2.0), x(2.0), 1.0), x(2.0));
    }

    #[test]
    fn paths_with_nan_or_degenerate_keyframes_are_refused() {
        let k = Keyframe {
            t: 0.0,
            position: DVec3::new(0.5, -1.0, 0.5),
            focus: DVec3::splat(0.5),
            up: DVec3::Z,
            fov: 40.0,
        };
        let later = Keyframe { t: 1.0, ..k };
        assert!(check_path(&[k, later]).is_ok());
        let nan = f64::NAN;
        let (times, focus, up, fov) = ("times must increase", "position equals focus", "up is parallel", "fov");
        for (what, bad, why) in [
            ("equal times", Keyframe { t: 0.0, ..k }, times),
            ("NaN time", Keyframe { t: nan, ..k }, times),
            ("infinite time", Keyframe { t: f64::INFINITY, ..k }, times),
            ("position at the focus", Keyframe { position: k.focus, ..later }, focus),
            ("NaN focus", Keyframe { focus: DVec3::new(nan, 0.5, 0.5), ..later }, focus),
            ("up along the view", Keyframe { up: DVec3::Y, ..later }, up),
            ("NaN up", Keyframe { up: DVec3::new(0.0, 0.0, nan), ..later }, up),
            ("zero fov", Keyframe { fov: 0.0, ..later }, fov),
            ("NaN fov", Keyframe { fov: nan, ..later }, fov),
        ] {
            let e = check_path(&[k, bad]).err().map(|e| e.to_string());
            assert!(e.as_deref().is_some_and(|e| e.contains(why)), "{what}: {e:?}, expected '{why}'");
        }
    }

    #[test]
    fn paths_pass_through_their_keyframes_and_turn_smoothly() {
        let k = |t: f64, p: DVec3| Keyframe { t, position: p, focus: DVec3::splat(0.5), up: DVec3::Z, fov: 40.0 + t };
        let keys =
            [k(0.0, DVec3::new(0.5, -1.0, 0.5)), k(1.0, DVec3::new(2.0, 0.5, 0.5)), k(2.0, DVec3::new(0.5, 2.0, 0.5))];
        for key in &keys {
            let w = path(&keys, key.t).unwrap();
            assert!((w.position - key.position).length() < 1e-12);
            assert!((w.fov - key.fov).abs() < 1e-12);
        }
        let mid = path(&keys, 0.5).unwrap();
        assert!((mid.fov - 40.5).abs() < 1e-12);
        assert!((mid.forward.length() - 1.0).abs() < 1e-12 && mid.forward.dot(mid.up).abs() < 1e-12);
        // Halfway between forward +y and -x: the slerp bisects.
        let want = DVec3::new(-1.0, 1.0, 0.0).normalize();
        assert!((mid.forward - want).length() < 1e-9, "{:?}", mid.forward);
        assert!(check_path(&keys[..1]).is_err());
        assert!(check_path(&[keys[1], keys[0]]).is_err());
    }
}
