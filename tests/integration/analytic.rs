//! Known answers: a uniform emitting/absorbing slab (closed form of the
//! discrete update), constant fields (uniform images, exact chord lengths).

use crate::common::*;
use brickcast::comm::SingleComm;
use brickcast::commands;
use glam::DVec3;

const RHO: f64 = 10.0; // log10 = 1

fn slab(grey: bool, samples: usize) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("slab.h5");
    uniform_file(&p, 16, &|_, _, _| RHO);
    let mut s = render_settings(p.to_str().unwrap(), camera(DVec3::Z, DVec3::Y, (0.8, 0.8), 1.0, 24, 20));
    let (r, g, b, a) = (0.2, 0.5, 0.9, 3.0);
    s.tf = Some(format!("step lo=-10 hi=10 rgba={r}/{g}/{b}/{a}"));
    s.bounds = Some((0.0, 2.0));
    s.grey_opacity = grey;
    s.samples_per_cell = samples;
    let img = render(&s);
    // 16 cells along z, `samples` samples each, ds = (1/16)/samples.
    let n = 16 * samples;
    let ds = 1.0 / n as f64;
    let expect: [f64; 4] = if grey {
        let t = (1.0 - a * ds).powi(n as i32);
        [r * (1.0 - t), g * (1.0 - t), b * (1.0 - t), 1.0 - t]
    } else {
        let c = |x: f64| 1.0 - (1.0 - x * a * ds).powi(n as i32);
        [c(r), c(g), c(b), 1.0]
    };
    for row in 0..img.height {
        for col in 0..img.width {
            let px = img.pixel(row, col);
            for ch in 0..4 {
                let e = (px[ch] as f64 - expect[ch]).abs();
                assert!(
                    e < 2e-6 * expect[ch].abs().max(1e-3),
                    "pixel ({row},{col}) ch {ch}: {} vs closed form {}",
                    px[ch],
                    expect[ch]
                );
            }
        }
    }
}

#[test]
fn uniform_slab_grey_matches_closed_form() {
    slab(true, 5);
    slab(true, 3);
}

#[test]
fn uniform_slab_per_channel_matches_closed_form() {
    slab(false, 5);
    slab(false, 1);
}

#[test]
fn constant_field_gives_uniform_image() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c.h5");
    // (On an AMR hierarchy rays through finer cells take more samples, so the
    // first-order update differs at O(j ds); the projection test below covers
    // the AMR constant exactly.)
    uniform_file(&p, 16, &|_, _, _| RHO);
    let mut s = render_settings(p.to_str().unwrap(), camera(DVec3::Z, DVec3::Y, (0.9, 0.7), 1.0, 40, 30));
    s.tf = Some("gaussian x=1 w=0.5 rgba=1/0.5/0.25/2".into());
    s.bounds = Some((0.0, 2.0));
    let img = render(&s);
    let first = img.pixel(0, 0);
    assert!(first[0] > 0.0);
    for row in 0..img.height {
        for col in 0..img.width {
            let px = img.pixel(row, col);
            for ch in 0..3 {
                let rel = ((px[ch] - first[ch]) / first[ch]).abs();
                assert!(rel < 1e-6, "pixel ({row},{col}) ch {ch}: {} vs {}", px[ch], first[ch]);
            }
        }
    }
}

/// Length of the chord of the ray `o + t d`, t in [0, len], through the unit cube.
fn chord(o: DVec3, d: DVec3, len: f64) -> f64 {
    let (mut t0, mut t1) = (0.0f64, len);
    for a in 0..3 {
        if d[a] == 0.0 {
            if o[a] < 0.0 || o[a] > 1.0 {
                return 0.0;
            }
            continue;
        }
        let (x, y) = ((0.0 - o[a]) / d[a], (1.0 - o[a]) / d[a]);
        t0 = t0.max(x.min(y));
        t1 = t1.min(x.max(y));
    }
    (t1 - t0).max(0.0)
}

#[test]
fn projection_of_constant_is_value_times_chord() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c.h5");
    nested_file(&p, 8, &|_, _, _| 2.5);
    let n = DVec3::new(1.0, 2.0, 3.0);
    let cam = camera(n, DVec3::Z, (1.6, 1.4), 1.9, 37, 29);
    let s = project_settings(p.to_str().unwrap(), cam.clone());
    let img = commands::project(&SingleComm, &s).unwrap().image.unwrap();
    let lens = cam.resolve(&brickcast::data::open(p.to_str().unwrap()).unwrap().hierarchy).unwrap();
    use brickcast::camera::Lens;
    let mut nonzero = 0;
    for row in 0..29 {
        for col in 0..37 {
            let ray = lens.ray(row, col);
            let expect = 2.5 * chord(ray.origin, ray.dir, ray.t_max);
            let got = img.data[row * 37 + col];
            assert!((got - expect).abs() <= 1e-9 * expect.max(1.0), "({row},{col}): {got} vs {expect}");
            if expect > 0.0 {
                nonzero += 1;
            }
        }
    }
    assert!(nonzero > 500, "the view must cross the cube");
    // Weighted by itself, a constant projects to the constant.
    let mut sw = s.clone();
    sw.weight = Some("density".into());
    let img = commands::project(&SingleComm, &sw).unwrap().image.unwrap();
    for v in img.data.iter().filter(|v| **v != 0.0) {
        assert!((v - 2.5).abs() < 1e-12, "weighted projection {v}");
    }
}

#[test]
fn default_view_takes_in_the_whole_domain() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c.h5");
    uniform_file(&p, 8, &|_, _, _| 2.5);
    let mut cam = camera(DVec3::ONE, DVec3::Z, (1.0, 1.0), 1.0, 101, 101);
    (cam.center, cam.width, cam.depth) = (None, None, None);
    let s = project_settings(p.to_str().unwrap(), cam);
    let img = commands::project(&SingleComm, &s).unwrap().image.unwrap();
    // The centre ray runs along the body diagonal, end to end.
    let centre = img.data[50 * 101 + 50];
    assert!((centre - 2.5 * 3f64.sqrt()).abs() < 1e-9, "centre pixel {centre}");
    // The cube's silhouette fits inside the frame: the border is empty.
    for k in 0..101 {
        for v in [img.data[k], img.data[100 * 101 + k], img.data[k * 101], img.data[k * 101 + 100]] {
            assert_eq!(v, 0.0, "the border of the default view must be empty");
        }
    }
}
