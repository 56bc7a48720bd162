//! Pre-integrated segments (issue 27, part 4; `--preintegrate`): exact for
//! data linear along the ray whatever the samples per cell, thin layers on
//! DD0018 within 2% of a converged render at 5 samples per cell (point
//! sampling: 14%), and the same image for any thread count.

use crate::common::*;
use brickcast::settings::RenderSettings;
use brickcast::volume::Scaling;
use glam::DVec3;

fn peak_error(a: &[f32], b: &[f32]) -> f64 {
    let mut peak = [0.0f64; 3];
    for px in b.chunks(4) {
        for c in 0..3 {
            peak[c] = peak[c].max(px[c] as f64);
        }
    }
    let mut worst = 0.0f64;
    for (pa, pb) in a.chunks(4).zip(b.chunks(4)) {
        for c in 0..3 {
            worst = worst.max((pa[c] as f64 - pb[c] as f64).abs() / peak[c].max(1e-300));
        }
    }
    worst
}

fn with(s: &RenderSettings, spc: usize, pre: bool) -> Vec<f32> {
    let mut s = s.clone();
    s.samples_per_cell = spc;
    s.preintegrate = pre;
    render(&s).data
}

#[test]
fn a_thin_layer_on_a_linear_field_is_exact_at_one_sample_per_cell() {
    // f = z on 16^3 cells: along z the interpolant is linear, so a segment's
    // mean is the layer's exact integral over it, however long the segment.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("ramp.h5");
    uniform_file(&p, 16, &|_, _, z| z);
    let mut s = render_settings(p.to_str().unwrap(), camera(DVec3::Z, DVec3::Y, (0.8, 0.8), 1.0, 12, 10));
    s.scaling = Some(Scaling::Linear);
    s.bounds = Some((0.0, 1.0));
    // Colour 1 and alpha 0.01 of exp(-(v - 0.5)^2 / w), w = 2e-4 (a sixth
    // of a cell): the emission, colour times alpha, is 0.01 exp(-2 (v -
    // 0.5)^2 / w), of integral I = 0.01 sqrt(pi w / 2), absorbed by the
    // channel's own emission.
    s.tf = Some("nbins 1024; gaussian x=0.5 w=0.0002 rgba=1/1/1/0.01".into());
    let i = 0.01 * (std::f64::consts::PI * 2e-4 / 2.0).sqrt();
    let want = 1.0 - (-i).exp();
    let one = with(&s, 1, true);
    let many = with(&s, 64, true);
    for px in one.chunks(4) {
        assert!((px[0] as f64 / want - 1.0).abs() < 2e-3, "pre-integrated, 1 sample per cell: {} vs {want}", px[0]);
    }
    assert!(peak_error(&one, &many) < 1e-4, "1 and 64 samples per cell: {}", peak_error(&one, &many));
    // Point sampling at one sample per cell misses or hits the layer.
    let sampled = with(&s, 1, false);
    let off = sampled.chunks(4).map(|px| (px[0] as f64 / want - 1.0).abs()).fold(0.0, f64::max);
    assert!(off > 0.2, "point sampling is off by {off} only: the test shows nothing");
}

#[test]
fn thin_layers_on_dd0018_within_two_percent_at_five_samples_per_cell() {
    let Some(dd) = shared_path("data/enzo_tiny_cosmology_DD0018/DD0018/DD0018") else {
        return note_skip("preintegration::thin_layers_on_dd0018 (DD0018)");
    };
    let mut s = render_settings(
        dd.to_str().unwrap(),
        camera(DVec3::new(1.0, 1.0, 1.0).normalize(), DVec3::Z, (1.0, 1.0), 2.0, 96, 96),
    );
    s.data.field = Some("Density".into());
    s.tf = Some("layers n=6 w=0.002".into());
    let reference = with(&s, 200, false);
    let sampled = peak_error(&with(&s, 5, false), &reference);
    let pre = peak_error(&with(&s, 5, true), &reference);
    // Measured at 96^2: point sampling 9-14%, pre-integrated 1.4%.
    assert!(sampled > 0.05, "point sampling within {sampled}: the test shows nothing");
    assert!(pre < 0.02, "pre-integrated at 5 samples per cell: {pre} of the peak (point sampling: {sampled})");
    // The same bits on 1 and 2 threads (each ray is its own).
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| with(&s, 5, true));
    let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap().install(|| with(&s, 5, true));
    assert!(one.iter().zip(&two).all(|(a, b)| a.to_bits() == b.to_bits()), "1 and 2 threads differ");
}

#[test]
fn preintegrate_is_refused_where_it_does_not_apply() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.npy");
    for extra in [vec!["--light"], vec!["--tf", "planck T=temperature rho=density"]] {
        let mut args = vec!["render", "demo", "--resolution", "16", "--preintegrate", "--raw", out.to_str().unwrap()];
        args.extend(extra.iter().copied());
        let o = output_bounded(brickcast_cmd(0, &args), 60.0);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains("--preintegrate works with a colour transfer function"), "{err}");
        assert!(!out.exists());
    }
}
