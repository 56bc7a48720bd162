//! Orientation: blobs on +x (largest), +y (middle), +z (smallest) of the
//! centre must land where the documented convention puts them: looking along
//! `normal` with `north` up, columns increase along right = normal x up and
//! row 0 is the top.

use crate::common::*;
use brickcast::comm::SingleComm;
use brickcast::commands;
use glam::DVec3;

fn blobs(x: f64, y: f64, z: f64) -> f64 {
    let g = |cx: f64, cy: f64, cz: f64, s: f64| {
        (-((x - cx).powi(2) + (y - cy).powi(2) + (z - cz).powi(2)) / (2.0 * s * s)).exp()
    };
    1e-3 + g(0.8, 0.5, 0.5, 0.07) + g(0.5, 0.8, 0.5, 0.045) + g(0.5, 0.5, 0.8, 0.025)
}

/// Brightest pixel near an expected (row, col).
fn peak_near(img: &[f64], n: usize, row: usize, col: usize) -> (usize, usize, f64) {
    let mut best = (0, 0, f64::NEG_INFINITY);
    for r in row.saturating_sub(6)..(row + 7).min(n) {
        for c in col.saturating_sub(6)..(col + 7).min(n) {
            let v = img[r * n + c];
            if v > best.2 {
                best = (r, c, v);
            }
        }
    }
    best
}

#[test]
fn asymmetric_scene_lands_where_the_convention_says() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.h5");
    uniform_file(&p, 64, &blobs);
    let n = 60;
    // (normal, north, expected (row, col) of the +x, +y, +z blobs), worked by
    // hand: pixel col = (x_right + 0.5) * n, row = (0.5 - y_up) * n.
    let cases = [
        // Looking down -z with y up: right = (-z) x y = +x.
        (DVec3::NEG_Z, DVec3::Y, [(30, 48), (12, 30), (30, 30)]),
        // Looking along +x with z up: right = x x z = -y.
        (DVec3::X, DVec3::Z, [(30, 30), (30, 12), (12, 30)]),
        // Looking along -y with z up: right = (-y) x z = -x.
        (DVec3::NEG_Y, DVec3::Z, [(30, 12), (30, 30), (12, 30)]),
    ];
    for (normal, north, expect) in cases {
        let cam = camera(normal, north, (1.0, 1.0), 1.0, n, n);
        let s = project_settings(p.to_str().unwrap(), cam);
        let img = commands::project(&SingleComm, &s).unwrap().image.unwrap().data;
        let mut heights = Vec::new();
        for (k, (r, c)) in expect.iter().enumerate() {
            if (*r, *c) == (30, 30) {
                continue; // along the line of sight
            }
            let (pr, pc, v) = peak_near(&img, n, *r, *c);
            assert!(
                pr.abs_diff(*r) <= 1 && pc.abs_diff(*c) <= 1,
                "normal {normal:?}: blob {k} at ({pr},{pc}), expected ({r},{c})"
            );
            heights.push((k, v));
        }
        // Sizes differ: the projected peak grows with the blob's sigma.
        heights.sort_by(|a, b| b.1.partial_cmp(&a.1).unwrap());
        assert!(heights.windows(2).all(|w| w[0].0 < w[1].0), "normal {normal:?}: peak order {heights:?}");
    }
}
