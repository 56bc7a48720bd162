//! Defaults that show the data (issue 27, part 3), each measured on the
//! shared DD0018: the default layers lie in the bulk of the volume, a movie
//! has one exposure, and Planck's default opacity leaves a readable image.

use crate::common::*;
use std::path::Path;

fn dd0018() -> Option<String> {
    shared_path("data/enzo_tiny_cosmology_DD0018/DD0018/DD0018").map(|p| p.display().to_string())
}

/// Its stdout and stderr.
fn run_ok(ranks: usize, args: &[&str]) -> String {
    let out = output_bounded(brickcast_cmd(ranks, args), 240.0);
    let text = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "brickcast {args:?} failed: {text}");
    text
}

/// The rays that stopped early (their light absorbed) over all pixels.
fn stopped_fraction(log: &str, pixels: usize) -> f64 {
    let line = log.lines().find(|l| l.contains("rays stopped early")).expect("the kernel's line");
    let words: Vec<&str> = line.split_whitespace().collect();
    let i = words.iter().position(|w| *w == "rays").unwrap();
    words[i - 1].parse::<f64>().unwrap() / pixels as f64
}

/// The two numbers of the first `[A, B]` after `key` in `text`.
fn pair_after(text: &str, key: &str) -> (f64, f64) {
    let at = text.find(key).unwrap_or_else(|| panic!("'{key}' not in: {text}")) + key.len();
    let rest = &text[at..];
    let (a, b) = (rest.find('[').unwrap() + 1, rest.find(']').unwrap());
    let v: Vec<f64> = rest[a..b].split(',').map(|x| x.trim().parse().unwrap()).collect();
    (v[0], v[1])
}

/// A 16-bit PNG's pixels as [0, 1] RGB.
fn png16(path: &Path) -> Vec<[f64; 3]> {
    image::open(path).unwrap().into_rgb16().pixels().map(|p| p.0.map(|v| v as f64 / 65535.0)).collect()
}

/// Fraction of a PNG's pixels that are not black (any channel above 1/255).
fn lit_fraction(path: &Path) -> f64 {
    let px = png16(path);
    px.iter().filter(|p| p.iter().any(|&v| v > 1.0 / 255.0)).count() as f64 / px.len() as f64
}

#[test]
fn default_layers_lie_in_the_bulk_of_the_volume_and_show_it() {
    let Some(dd) = dd0018() else { return note_skip("defaults::default_layers (DD0018)") };
    let dir = tempfile::tempdir().unwrap();
    // `brickcast tf` reports where 99.8% of the volume lies.
    let tf = run_ok(0, &["tf", &dd, "--field", "Density"]);
    let (q0, q1) = pair_after(&tf, "99.8% of the volume lies in");
    let (full0, full1) = pair_after(&tf, "over ");
    let mut lines = Vec::new();
    for ranks in [0usize, 3] {
        let png = dir.path().join(format!("d{ranks}.png"));
        let err = run_ok(
            ranks,
            &["render", &dd, "--field", "Density", "--resolution", "128", "--png16", "-o", png.to_str().unwrap()],
        );
        let line =
            err.lines().find(|l| l.contains("default transfer function")).expect("the default TF's line").to_string();
        let (a, b) = pair_after(&line, "layers over ");
        // The layers span the bulk (vertex means of the bricks' cells, so
        // within 0.15 decades of the cells' own quantiles), not the range:
        // before, they were spread over [full0, full1], 4.9 decades, and
        // half of them lay where 0.2% of the volume is.
        assert!((a - q0).abs() < 0.15 && (b - q1).abs() < 0.15, "layers over [{a}, {b}], bulk [{q0}, {q1}]");
        assert!((b - a) < 0.6 * (full1 - full0), "layers over [{a}, {b}] of the range [{full0}, {full1}]");
        // The picture shows the volume: over half the pixels lit (measured
        // 0.57 at 256^2).
        let lit = lit_fraction(&png);
        assert!(lit > 0.5, "P={ranks}: only {lit} of the pixels are lit");
        lines.push(line[line.find("default transfer function").unwrap()..].to_string());
    }
    // The same layers for any P: the histogram's weights are whole numbers.
    assert_eq!(lines[0], lines[1]);
}

/// Per frame, the exposure the 16-bit PNG shows: the raw `rgb * alpha` over
/// the PNG's value, where the brightest channel lies below the display's knee.
fn implied_exposures(dir: &Path, frames: usize) -> Vec<f64> {
    (0..frames)
        .map(|i| {
            let (shape, raw) = read_npy(&dir.join(format!("f_{i:02}.npy")));
            assert_eq!(shape[2], 4);
            let png = png16(&dir.join(format!("f_{i:02}.png")));
            let mut ratios: Vec<f64> = Vec::new();
            for (k, p) in png.iter().enumerate() {
                let (c, m) = (0..3).map(|c| (c, p[c])).fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
                if m > 0.05 && m < 0.75 {
                    ratios.push(raw[4 * k + c] * raw[4 * k + 3] / m);
                }
            }
            assert!(ratios.len() > 50, "frame {i}: too few pixels to measure ({})", ratios.len());
            ratios.sort_by(|a, b| a.total_cmp(b));
            ratios[ratios.len() / 2]
        })
        .collect()
}

#[test]
fn a_movie_has_one_exposure_from_all_its_frames_for_any_p() {
    let Some(dd) = dd0018() else { return note_skip("defaults::a_movie_has_one_exposure (DD0018)") };
    let root = tempfile::tempdir().unwrap();
    let n = 6;
    let mut runs = Vec::new();
    for (name, ranks, extra) in
        [("one", 0usize, vec![]), ("own", 0, vec!["--frame-exposure"]), ("groups", 2, vec!["--frame-groups", "2"])]
    {
        let d = root.path().join(name);
        std::fs::create_dir(&d).unwrap();
        let (o, r) = (d.join("f_%02d.png"), d.join("f_%02d.npy"));
        let nf = n.to_string();
        let mut args = vec!["movie", &dd, "--field", "Density", "--resolution", "64", "--frames", &nf, "--zoom", "3"];
        args.extend(["--png16", "--no-mp4", "-o", o.to_str().unwrap(), "--raw", r.to_str().unwrap()]);
        args.extend(extra);
        run_ok(ranks, &args);
        // Only the frames: no held frame left behind.
        let names = listing(&d);
        assert_eq!(names.len(), 2 * n, "{name}: {names:?}");
        runs.push(implied_exposures(&d, n));
    }
    let spread = |k: &[f64]| k.iter().cloned().fold(0.0, f64::max) / k.iter().cloned().fold(f64::INFINITY, f64::min);
    // Each frame's own exposure drifts (measured 1.6x over the zoom)...
    assert!(spread(&runs[1]) > 1.3, "per-frame exposures {:?}", runs[1]);
    for (name, k) in [("one", &runs[0]), ("frame groups", &runs[2])] {
        // ...the movie's is one, the largest of the frames' own.
        assert!(spread(k) < 1.002, "{name}: exposures {k:?}");
        let most = runs[1].iter().cloned().fold(0.0, f64::max);
        assert!((k[0] / most - 1.0).abs() < 2e-3, "{name}: {} against the largest frame's {most}", k[0]);
    }
}

#[test]
fn planck_at_defaults_is_readable_on_dd0018() {
    let Some(dd) = dd0018() else { return note_skip("defaults::planck_at_defaults (DD0018)") };
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("p.png");
    let raw = dir.path().join("p.npy");
    let err = run_ok(
        0,
        &[
            "render",
            &dd,
            "--resolution",
            "96",
            "--png16",
            "--tf",
            "planck T=Temperature rho=Density",
            "-o",
            png.to_str().unwrap(),
            "--raw",
            raw.to_str().unwrap(),
        ],
    );
    assert!(err.contains("planck: anorm="), "{err}");
    // yt's anorm=1e6 made code densities opaque within a cell: an opaque
    // cube face, where most rays stopped at the first cells they met
    // (measured 60% of all pixels at 256^2). Now the gas is seen through:
    // no ray is stopped, and over half the pixels are lit.
    let auto = stopped_fraction(&err, 96 * 96);
    assert!(auto < 0.02, "{auto} of the rays stopped: opaque");
    assert!(lit_fraction(&png) > 0.5, "lit {}", lit_fraction(&png));
    // A given anorm still rules (and yt's is opaque).
    let opaque = dir.path().join("q.npy");
    let log = run_ok(
        0,
        &[
            "render",
            &dd,
            "--resolution",
            "96",
            "--tf",
            "planck T=Temperature rho=Density anorm=1e6",
            "--raw",
            opaque.to_str().unwrap(),
        ],
    );
    let yt = stopped_fraction(&log, 96 * 96);
    assert!(yt > 0.4, "anorm=1e6: only {yt} of the rays stopped");
}
