//! The PNG's display mapping (issue 27): hue-true by default, yt's
//! per-channel clip with `--clip-channels`.

use crate::common::*;
use brickcast::image::RgbaImage;
use brickcast::output::{write_png_file_scaled, Display};
use brickcast::transfer::Colormap;

/// HSV hue in degrees of an RGB colour.
fn hue(c: [f64; 3]) -> f64 {
    let [r, g, b] = c;
    (3f64.sqrt() * (g - b)).atan2(2.0 * r - g - b).to_degrees()
}

fn hue_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

/// A 16-bit PNG's pixels, as [0, 1] RGB.
fn png16(path: &std::path::Path) -> (usize, usize, Vec<[f64; 3]>) {
    let img = image::open(path).unwrap().into_rgb16();
    let (w, h) = img.dimensions();
    let px = img.pixels().map(|p| p.0.map(|v| v as f64 / 65535.0)).collect();
    (w as usize, h as usize, px)
}

#[test]
fn viridis_keeps_its_hue_in_the_png_above_the_exposure() {
    // Every viridis colour (256 columns) at 12 brightnesses from 0.3 to 20
    // times the exposure (rows): raw colours that are pure viridis.
    let cmap = Colormap::by_name("viridis").unwrap();
    let (w, h) = (256usize, 12usize);
    let gains: Vec<f64> = (0..h).map(|r| 0.3 * (20.0f64 / 0.3).powf(r as f64 / (h - 1) as f64)).collect();
    let mut data = Vec::with_capacity(w * h * 4);
    for g in &gains {
        for c in 0..w {
            let x = (c as f64 + 0.5) / w as f64;
            let rgba = cmap.rgba(x);
            data.extend([rgba[0] * g, rgba[1] * g, rgba[2] * g, 1.0].map(|v| v as f32));
        }
    }
    let img = RgbaImage { width: w, height: h, data };
    let dir = tempfile::tempdir().unwrap();
    let mut worst = [0.0f64; 2];
    for (k, display) in [Display::Hue, Display::Clip].into_iter().enumerate() {
        let p = dir.path().join(format!("{k}.png"));
        write_png_file_scaled(&p, &p, &img, 1.0, true, display).unwrap();
        let (pw, ph, px) = png16(&p);
        assert_eq!((pw, ph), (w, h));
        for r in 0..h {
            for c in 0..w {
                let want = cmap.rgba((c as f64 + 0.5) / w as f64);
                let got = px[r * w + c];
                assert!(got.iter().all(|v| (0.0..=1.0).contains(v)));
                worst[k] = worst[k].max(hue_diff(hue(got), hue([want[0], want[1], want[2]])));
                if display == Display::Hue {
                    // Brightness only compressed: never brighter than the
                    // colour, and the brightest channel below 1 unless
                    // the shoulder reached it.
                    let m = got.iter().cloned().fold(0.0, f64::max);
                    let raw = want.iter().take(3).cloned().fold(0.0, f64::max) * gains[r];
                    assert!(m <= raw.min(1.0) + 1e-4, "row {r} col {c}: {m} shown for {raw}");
                }
            }
        }
    }
    eprintln!("largest hue shift: hue-true {:.3} deg, per-channel clip {:.1} deg", worst[0], worst[1]);
    assert!(worst[0] < 1.0, "hue-true display shifted a viridis hue by {:.3} degrees", worst[0]);
    // The old mapping does shift it (what the default avoids).
    assert!(worst[1] > 10.0, "per-channel clip shifted hues by only {:.1} degrees", worst[1]);
}

#[test]
fn the_shoulder_is_continuous_monotone_and_below_one() {
    let k = brickcast::output::DISPLAY_KNEE;
    let f = |m: f64| Display::Hue.map([m, m * 0.5, 0.0]);
    // Below the knee: unchanged, bit for bit.
    for m in [0.0, 0.1, 0.5, k] {
        assert_eq!(f(m), [m, m * 0.5, 0.0]);
    }
    let mut last = 0.0;
    for i in 1..4000 {
        let m = i as f64 * 0.01;
        let v = f(m)[0];
        // (Non-decreasing up to the rounding of m * (f(m) / m).)
        assert!(v >= last - 1e-12 && v <= 1.0, "f({m}) = {v} after {last}");
        // The ratio of the channels (the hue) is kept.
        if m > 0.0 {
            assert!((f(m)[1] / v - 0.5).abs() < 1e-12);
        }
        last = v;
    }
    // Slope 1 at the knee: no kink.
    let e = 1e-6;
    assert!(((f(k + e)[0] - f(k)[0]) / e - 1.0).abs() < 1e-5);
    // NaN and negative channels show as 0, infinity as full.
    assert_eq!(Display::Hue.map([f64::NAN, -1.0, 0.5]), [0.0, 0.0, 0.5]);
    assert_eq!(Display::Hue.map([f64::INFINITY, 1.0, 0.0]), [1.0, 0.0, 0.0]);
    assert_eq!(Display::Clip.map([3.0, 0.5, -2.0]), [1.0, 0.5, 0.0]);
}

/// The CLI's PNG of a viridis render keeps the raw pixels' hues
/// (`--png16`, `--sigma-clip 0.5`: many pixels above the exposure);
/// `--clip-channels` is yt's per-channel clip.
#[test]
fn a_cli_render_keeps_the_raw_hues_and_clip_channels_does_not() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut worst = Vec::new();
    for (name, extra) in [("hue", None), ("clip", Some("--clip-channels"))] {
        let png = d.join(format!("{name}.png"));
        let raw = d.join(format!("{name}.npy"));
        let mut args = vec![
            "render",
            "demo",
            "--resolution",
            "96",
            "--tf",
            "layers n=6 cmap=viridis alpha=8/16/32/64/128/256",
            "--png16",
            // A low exposure: many pixels above it.
            "--sigma-clip",
            "0.5",
            "-q",
            "-o",
            png.to_str().unwrap(),
            "--raw",
            raw.to_str().unwrap(),
        ];
        args.extend(extra);
        let run = run_bounded(brickcast_cmd(0, &args), 120.0);
        assert_eq!(run.code, Some(0), "{}", run.stderr);
        let (_, _, px) = png16(&png);
        let (_, v) = read_npy(&raw);
        let mut w = 0.0f64;
        let mut above = 0;
        let scale = {
            // What the PNG shows as full brightness: some pixel reached the shoulder.
            px.iter().map(|p| p.iter().cloned().fold(0.0, f64::max)).fold(0.0, f64::max)
        };
        assert!(scale > 0.8, "{name}: nothing bright in the PNG");
        for (i, p) in px.iter().enumerate() {
            let a = v[i * 4 + 3];
            let rgb = [v[i * 4] * a, v[i * 4 + 1] * a, v[i * 4 + 2] * a];
            let m = p.iter().cloned().fold(0.0, f64::max);
            let chroma = m - p.iter().cloned().fold(1.0, f64::min);
            if chroma < 0.05 {
                continue; // grey pixels have no hue to keep
            }
            if m > 0.8 {
                above += 1;
            }
            w = w.max(hue_diff(hue(*p), hue(rgb)));
        }
        assert!(above > 20, "{name}: only {above} pixels reach the shoulder; the test needs bright ones");
        worst.push(w);
    }
    eprintln!("largest hue shift in the CLI's PNG: hue-true {:.3} deg, --clip-channels {:.1} deg", worst[0], worst[1]);
    assert!(worst[0] < 1.0, "the default PNG shifted a hue by {:.3} degrees", worst[0]);
    assert!(worst[1] > 5.0, "--clip-channels shifted hues by only {:.1} degrees", worst[1]);
}

/// A projection transfer function integrates a different field in each
/// channel: its PNG takes an exposure per channel, so density (red) shows
/// beside temperature (blue), whose integral is 1e5 times larger; tiled
/// and untiled renders show the same.
#[test]
fn a_projection_tf_png_shows_every_channel() {
    let Some(e) = shared_path("data/enzo_tiny_cosmology_DD0018/DD0018/DD0018") else { return };
    let dir = tempfile::tempdir().unwrap();
    let mut pngs = Vec::new();
    for tile in ["2048", "48"] {
        let png = dir.path().join(format!("p{tile}.png"));
        let raw = dir.path().join(format!("p{tile}.npy"));
        let args = [
            "render",
            e.to_str().unwrap(),
            "--tf",
            "projection R=Density B=Temperature",
            "--resolution",
            "128",
            "--png16",
            "--tile-size",
            tile,
            "-q",
            "-o",
            png.to_str().unwrap(),
            "--raw",
            raw.to_str().unwrap(),
        ];
        let run = run_bounded(brickcast_cmd(0, &args), 120.0);
        assert_eq!(run.code, Some(0), "{}", run.stderr);
        let (_, v) = read_npy(&raw);
        let peak = |c: usize| v.chunks_exact(4).map(|p| p[c]).fold(0.0f64, f64::max);
        assert!(peak(2) > 1e3 * peak(0), "the channels are not far apart in the raw image: {} {}", peak(0), peak(2));
        let (_, _, px) = png16(&png);
        let shown = |c: usize| px.iter().map(|p| p[c]).fold(0.0f64, f64::max);
        eprintln!("tile {tile}: brightest red {:.3}, blue {:.3}", shown(0), shown(2));
        assert!(shown(0) > 0.5 && shown(2) > 0.5, "a channel is dark: red {} blue {}", shown(0), shown(2));
        assert_eq!(px.iter().map(|p| p[1]).fold(0.0f64, f64::max), 0.0, "no field in green");
        pngs.push(px);
    }
    let worst =
        pngs[0].iter().zip(&pngs[1]).flat_map(|(a, b)| (0..3).map(move |c| (a[c] - b[c]).abs())).fold(0.0, f64::max);
    assert!(worst <= 2.0 / 65535.0, "tiled and untiled PNGs differ by {worst}");
}
