//! Lenses (issue 7): yt 4.4.3's old camera family reproduced in the
//! yt-compatible mode (`--yt-lens`) from `../shared/reference/yt-seed/`,
//! rays and images; and the sound lenses against closed forms.

use crate::common::*;
use brickcast::camera::{Camera, Lens};
use brickcast::settings::{CameraSettings, LensKind};
use glam::DVec3;
use std::path::Path;

const AMR3: &str = "reference/data/amr3.h5";

fn seed(name: &str) -> Option<(Vec<usize>, Vec<f64>, serde_json::Value)> {
    let npy = shared_path(&format!("reference/yt-seed/{name}.npy"))?;
    let params = read_json(&shared_path(&format!("reference/yt-seed/{name}_params.json"))?);
    let (shape, v) = read_npy(&npy);
    Some((shape, v, params))
}

fn read_npy64(p: &Path) -> (Vec<usize>, Vec<f64>) {
    let a: ndarray::ArrayD<f64> = ndarray_npy::read_npy(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    (a.shape().to_vec(), a.iter().copied().collect())
}

fn vec3(p: &serde_json::Value, k: &str) -> DVec3 {
    let a = p[k].as_array().unwrap_or_else(|| panic!("no {k}"));
    DVec3::new(a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap())
}

fn csv(v: DVec3) -> String {
    format!("{:.17},{:.17},{:.17}", v.x, v.y, v.z)
}

/// Index (into yt's array, without the channel) of the standard pixel
/// (r, c): `old_perspective`, `old_fisheye` and `old_spherical` are
/// `S = O.swapaxes(0, 1)[:, ::-1]`; each half of `old_stereospherical`
/// (`half` 0 left, 1 right) is `S = H.swapaxes(0, 1)[::-1, ::-1]`.
fn yt_index(shape: &[usize], r: usize, c: usize, half: Option<usize>) -> usize {
    let nx = shape[0];
    match half {
        None => (nx - 1 - c) * shape[1] + r,
        Some(h) => {
            let ny = shape[1] / 2;
            (nx - 1 - c) * shape[1] + h * ny + (ny - 1 - r)
        }
    }
}

/// The standard image (rows, cols, 4) of a yt array.
fn yt_standard(shape: &[usize], v: &[f64], half: Option<usize>) -> (usize, usize, Vec<f64>) {
    let nx = shape[0];
    let ny = if half.is_some() { shape[1] / 2 } else { shape[1] };
    let mut out = vec![0.0; nx * ny * 4];
    for r in 0..ny {
        for c in 0..nx {
            let i = yt_index(shape, r, c, half);
            out[(r * nx + c) * 4..(r * nx + c) * 4 + 4].copy_from_slice(&v[i * 4..i * 4 + 4]);
        }
    }
    (ny, nx, out)
}

/// The CLI arguments that reproduce a yt-seed lens reference (also given
/// in docs/validation.md).
fn lens_args(name: &str, p: &serde_json::Value) -> Vec<String> {
    let s = |x: &str| x.to_string();
    match name {
        "amr3_perspective_rgba" => {
            let w = p["width_code_length"].as_array().unwrap();
            vec![
                s("--lens"),
                s("perspective"),
                s("--position"),
                csv(vec3(p, "center_code_length")),
                s("--normal"),
                csv(vec3(p, "normal_vector")),
                s("--north"),
                csv(vec3(p, "north_vector")),
                s("--width"),
                format!("{},{}", w[0], w[1]),
                s("--depth"),
                format!("{}", w[2]),
                s("--resolution"),
                s("96"),
            ]
        }
        "amr3_fisheye_rgba" => {
            let rows = p["rotation_matrix_rows"].as_array().unwrap();
            let row = |i: usize| {
                let a = rows[i].as_array().unwrap();
                DVec3::new(a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap())
            };
            vec![
                s("--lens"),
                s("fisheye"),
                s("--position"),
                csv(vec3(p, "center_code_length")),
                s("--normal"),
                csv(row(2)),
                s("--north"),
                csv(row(1)),
                s("--fov"),
                format!("{}", p["fov_deg"]),
                s("--depth"),
                format!("{}", p["radius_code_length"]),
                s("--resolution"),
                s("96"),
            ]
        }
        _ => {
            // Spherical and stereo-spherical: yt's resolution (Nx, Ny).
            let mut a = vec![
                s("--lens"),
                s("spherical"),
                s("--position"),
                csv(vec3(p, "center_code_length")),
                s("--normal"),
                csv(vec3(p, "normal_vector")),
                s("--north"),
                csv(vec3(p, "north_vector")),
                s("--depth"),
                format!("{}", p["ray_length_code_length"]),
                s("--resolution"),
                s("96x48"),
            ];
            if let Some(d) = p["disparity_code_length"].as_f64() {
                a.extend([s("--stereo"), s("pair"), s("--eye-separation"), format!("{}", 2.0 * d)]);
            }
            a
        }
    }
}

/// yt's model (CONVENTIONS.md, yt-seed README): no ghost zones, 5 samples
/// per crossing, `dt` per ray length, log10, the stored table.
fn yt_model_args(dir: &Path, p: &serde_json::Value) -> Vec<String> {
    let tf = dir.join("tf.json");
    std::fs::write(&tf, serde_json::to_string(&p["transfer_function"]).unwrap()).unwrap();
    [
        "--yt-lens",
        "--no-ghost",
        "--samples-per-cell",
        "5",
        "--path-unit",
        "depth",
        "--log",
        "--tf",
        &format!("table file={}", tf.display()),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn run_cli(args: &[String], ranks: usize) {
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let run = run_bounded(brickcast_cmd(ranks, &a), 300.0);
    assert_eq!(run.code, Some(0), "brickcast {}: {}", args.join(" "), run.stderr);
}

/// Render a yt-seed lens reference with the CLI and compare R, G, B.
fn check_seed(name: &str, tol: f64) {
    let Some((shape, v, p)) = seed(name) else { return };
    let Some(data) = shared_path(AMR3) else { return };
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("out.npy");
    let mut args = vec!["render".to_string(), data.display().to_string()];
    args.extend(lens_args(name, &p));
    args.extend(yt_model_args(dir.path(), &p));
    args.extend(["--raw".to_string(), raw.display().to_string()]);
    run_cli(&args, 0);
    let halves: Vec<(Option<usize>, std::path::PathBuf)> = if p["disparity_code_length"].is_number() {
        vec![(Some(0), dir.path().join("out_left.npy")), (Some(1), dir.path().join("out_right.npy"))]
    } else {
        vec![(None, raw)]
    };
    for (half, path) in halves {
        let (rows, cols, want) = yt_standard(&shape, &v, half);
        let (gs, got) = read_npy(&path);
        assert_eq!(gs, vec![rows, cols, 4], "{name}: image shape");
        let errs = max_rel_to_peak(&got, &want, 4);
        eprintln!("{name} {half:?}: max error per channel relative to its peak {errs:?}");
        for (c, e) in errs.iter().take(3).enumerate() {
            assert!(
                *e < tol,
                "{name} {half:?}: channel {c} differs from yt by {e:.3e} of its peak (tolerance {tol:e})"
            );
        }
        // The image is not empty where yt's is not.
        let peak = want.iter().fold(0.0f64, |m, &x| m.max(x));
        assert!(peak > 1e-3, "{name}: yt's image is empty?");
    }
}

#[test]
fn perspective_eye_inside_matches_yt() {
    check_seed("amr3_perspective_rgba", 5e-7);
}

#[test]
fn fisheye_160_matches_yt() {
    check_seed("amr3_fisheye_rgba", 5e-7);
}

#[test]
fn spherical_matches_yt() {
    check_seed("amr3_spherical_rgba", 5e-7);
}

#[test]
fn stereo_spherical_matches_yt() {
    check_seed("amr3_stereospherical_rgba", 5e-7);
}

/// Settings equal to the CLI arguments of [`lens_args`] + `--yt-lens`.
fn seed_camera(name: &str, p: &serde_json::Value, eye_offset: f64) -> CameraSettings {
    let args = lens_args(name, p);
    let get = |k: &str| args.iter().position(|a| a == k).map(|i| args[i + 1].clone());
    let v = |k: &str| {
        let s = get(k).unwrap();
        let x: Vec<f64> = s.split(',').map(|t| t.parse().unwrap()).collect();
        DVec3::new(x[0], x[1], x[2])
    };
    let lens = match get("--lens").unwrap().as_str() {
        "perspective" => LensKind::Perspective,
        "fisheye" => LensKind::Fisheye,
        _ => LensKind::Spherical,
    };
    let res = get("--resolution").unwrap();
    let resolution = match res.split_once('x') {
        Some((a, b)) => (a.parse().unwrap(), b.parse().unwrap()),
        None => (res.parse().unwrap(), res.parse().unwrap()),
    };
    let width = get("--width").map(|w| {
        let x: Vec<f64> = w.split(',').map(|t| t.parse().unwrap()).collect();
        (x[0], x[1])
    });
    CameraSettings {
        lens,
        position: Some(v("--position")),
        normal: v("--normal"),
        north: v("--north"),
        fov: get("--fov").map(|f| f.parse().unwrap()),
        depth: get("--depth").map(|f| f.parse().unwrap()),
        width,
        resolution,
        yt_lens: true,
        eye_offset,
        ..Default::default()
    }
}

/// Our rays (origin, and `dir * length`) against yt's `*_rays.npy`.
fn check_rays(name: &str) {
    let Some((_, _, p)) = seed(name) else { return };
    let Some(rays) = shared_path(&format!("reference/yt-seed/{name}_rays.npy")) else { return };
    let Some(data) = shared_path(AMR3) else { return };
    let ds = brickcast::data::open(data.to_str().unwrap()).unwrap();
    let (shape, v) = read_npy64(&rays);
    let d = p["disparity_code_length"].as_f64();
    // yt's left image has offset +d: our left eye, at -separation/2.
    let eyes: Vec<(Option<usize>, f64)> = match d {
        Some(d) => vec![(Some(0), -d), (Some(1), d)],
        None => vec![(None, 0.0)],
    };
    let mut worst = 0.0f64;
    let mut n = 0;
    for (half, off) in eyes {
        let cam: Camera = seed_camera(name, &p, off).resolve(&ds.hierarchy).unwrap();
        let (nx, ny) = cam.resolution();
        for r in 0..ny {
            for c in 0..nx {
                let ray = cam.ray(r, c);
                let o = ray.origin + ray.t_min * ray.dir;
                let w = ray.dir * (ray.t_max - ray.t_min);
                let i = yt_index(&shape, r, c, half) * 6;
                let yo = DVec3::new(v[i], v[i + 1], v[i + 2]);
                let yv = DVec3::new(v[i + 3], v[i + 4], v[i + 5]);
                worst = worst.max((o - yo).length()).max((w - yv).length());
                n += 1;
            }
        }
    }
    eprintln!("{name}: {n} rays, largest difference from yt's {worst:e} code length");
    assert!(n > 4000, "{name}: only {n} rays compared");
    assert!(worst < 1e-9, "{name}: rays differ from yt's by {worst:e}");
}

#[test]
fn lens_rays_match_yt() {
    for name in ["amr3_perspective_rgba", "amr3_fisheye_rgba", "amr3_spherical_rgba", "amr3_stereospherical_rgba"] {
        check_rays(name);
    }
}

/// yt's `StereoPairCamera(cam, 0.1).split()`: two plane-parallel old
/// Cameras, tilted normals `0.5 W2 n +- 0.5 s W0 u` and north = the
/// original east. Reproduced with the plane-parallel lens from each
/// params file's own normal (reversed: the old Camera's eye is on the
/// +normal side) and north; mapping `old`, `S[r, c] = O[c, r]`.
#[test]
fn stereo_pair_split_matches_yt() {
    for eye in ["left", "right"] {
        let name = format!("amr3_stereopair_{eye}_rgba");
        let Some((shape, v, p)) = seed(&name) else { return };
        let Some(data) = shared_path(AMR3) else { return };
        let dir = tempfile::tempdir().unwrap();
        let raw = dir.path().join("out.npy");
        let (nx, ny) = (shape[0], shape[1]);
        let w = p["width_code_length"].as_array().unwrap()[0].as_f64().unwrap();
        let tf = dir.path().join("tf.json");
        std::fs::write(&tf, serde_json::to_string(&p["transfer_function"]).unwrap()).unwrap();
        let args: Vec<String> = [
            "render",
            data.to_str().unwrap(),
            "--center",
            &csv(vec3(&p, "center_code_length")),
            "--normal",
            &csv(-vec3(&p, "normal_vector")),
            "--north",
            &csv(vec3(&p, "north_vector")),
            "--width",
            &format!("{:.17},{:.17}", w * nx as f64 / (nx - 1) as f64, w * ny as f64 / (ny - 1) as f64),
            "--depth",
            &format!("{w}"),
            "--resolution",
            &format!("{nx}x{ny}"),
            "--no-ghost",
            "--samples-per-cell",
            "5",
            "--path-unit",
            "depth",
            "--log",
            "--grey-opacity",
            "--tf",
            &format!("table file={}", tf.display()),
            "--raw",
            raw.to_str().unwrap(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        run_cli(&args, 0);
        let mut want = vec![0.0; nx * ny * 4];
        for r in 0..ny {
            for c in 0..nx {
                let i = (c * ny + r) * 4;
                want[(r * nx + c) * 4..(r * nx + c) * 4 + 4].copy_from_slice(&v[i..i + 4]);
            }
        }
        let (got_shape, got) = read_npy(&raw);
        let errs = assert_same_image(&format!("{name} against yt"), &got_shape, &got, &[ny, nx, 4], &want, 2e-6);
        eprintln!("{name}: max error per channel relative to its peak {errs:?}");
    }
}

// ---- Closed forms for the sound lenses ----

/// A 64^3 unit-cube dataset holding a Gaussian blob of width `sigma` at `p`.
fn blob_file(dir: &Path, p: DVec3, sigma: f64) -> std::path::PathBuf {
    let path = dir.join(format!("blob_{:.3}_{:.3}_{:.3}.h5", p.x, p.y, p.z));
    uniform_file(&path, 64, &|x, y, z| (-((DVec3::new(x, y, z) - p).length_squared()) / (sigma * sigma)).exp());
    path
}

/// Projection (sum f dl along each ray) through `cam`: (width, height, values).
fn project(path: &Path, cam: CameraSettings) -> (usize, usize, Vec<f64>) {
    let s = project_settings(path.to_str().unwrap(), cam);
    let img = brickcast::commands::project(&brickcast::comm::SingleComm, &s).unwrap().image.unwrap();
    (img.width, img.height, img.data)
}

/// Intensity-weighted centroid (col, row) of the pixels above 5% of the peak.
fn centroid(w: usize, h: usize, v: &[f64]) -> (f64, f64) {
    let peak = v.iter().fold(0.0f64, |m, &x| m.max(x));
    assert!(peak > 0.0, "empty image");
    let (mut sx, mut sy, mut sw) = (0.0, 0.0, 0.0);
    for r in 0..h {
        for c in 0..w {
            let x = v[r * w + c];
            if x > 0.05 * peak {
                sx += x * c as f64;
                sy += x * r as f64;
                sw += x;
            }
        }
    }
    (sx / sw, sy / sw)
}

/// The view basis (forward, up, right) as docs/cameras.md states it.
fn frame(forward: DVec3, north: DVec3) -> (DVec3, DVec3, DVec3) {
    let f = forward.normalize();
    let u = (north - north.dot(f) * f).normalize();
    (f, u, f.cross(u))
}

fn central(lens: LensKind, eye: DVec3, center: DVec3, fov: f64, nx: usize, ny: usize) -> CameraSettings {
    CameraSettings {
        lens,
        position: Some(eye),
        center: Some(center),
        north: DVec3::Z,
        fov: Some(fov),
        resolution: (nx, ny),
        ..Default::default()
    }
}

#[test]
fn perspective_puts_points_where_the_pinhole_formula_says() {
    let dir = tempfile::tempdir().unwrap();
    let (eye, look) = (DVec3::new(0.5, -0.9, 0.6), DVec3::new(0.5, 0.5, 0.5));
    let (fov, nx, ny) = (50.0f64, 96, 64);
    for p in [DVec3::new(0.3, 0.55, 0.65), DVec3::new(0.7, 0.35, 0.4), DVec3::new(0.5, 0.5, 0.5)] {
        let (w, h, v) =
            project(&blob_file(dir.path(), p, 0.03), central(LensKind::Perspective, eye, look, fov, nx, ny));
        let (f, u, r) = frame(look - eye, DVec3::Z);
        let d = p - eye;
        let t = (fov.to_radians() / 2.0).tan();
        let (x, y) = (d.dot(r) / d.dot(f), d.dot(u) / d.dot(f));
        let col = (x / t + 1.0) * nx as f64 / 2.0 - 0.5;
        let row = (1.0 - y / (t * ny as f64 / nx as f64)) * ny as f64 / 2.0 - 0.5;
        let (cc, cr) = centroid(w, h, &v);
        eprintln!("perspective: point {p:?} predicted ({col:.2}, {row:.2}), imaged at ({cc:.2}, {cr:.2})");
        assert!(
            (cc - col).abs() < 0.25 && (cr - row).abs() < 0.25,
            "{p:?}: at ({cc}, {cr}), pinhole says ({col}, {row})"
        );
    }
}

#[test]
fn fisheye_radius_is_proportional_to_the_angle() {
    let dir = tempfile::tempdir().unwrap();
    let (eye, look) = (DVec3::new(0.5, 0.5, 0.1), DVec3::new(0.5, 0.5, 0.9));
    let (fov, n) = (200.0f64, 96);
    // North +y: the view is along +z.
    for p in [DVec3::new(0.8, 0.5, 0.2), DVec3::new(0.35, 0.7, 0.5), DVec3::new(0.5, 0.2, 0.12)] {
        let mut cam = central(LensKind::Fisheye, eye, look, fov, n, n);
        cam.north = DVec3::Y;
        let (w, h, v) = project(&blob_file(dir.path(), p, 0.03), cam);
        let (f, u, r) = frame(look - eye, DVec3::Y);
        let d = (p - eye).normalize();
        let theta = d.dot(f).clamp(-1.0, 1.0).acos();
        let phi = d.dot(u).atan2(d.dot(r));
        let rho = theta / (fov.to_radians() / 2.0);
        let col = (rho * phi.cos() + 1.0) * n as f64 / 2.0 - 0.5;
        let row = (1.0 - rho * phi.sin()) * n as f64 / 2.0 - 0.5;
        let (cc, cr) = centroid(w, h, &v);
        eprintln!(
            "fisheye: point {p:?} at {:.1} deg predicted ({col:.2}, {row:.2}), imaged at ({cc:.2}, {cr:.2})",
            theta.to_degrees()
        );
        assert!(
            (cc - col).abs() < 0.25 && (cr - row).abs() < 0.25,
            "{p:?}: at ({cc}, {cr}), r = f theta says ({col}, {row})"
        );
    }
}

#[test]
fn spherical_maps_longitude_to_columns_and_latitude_to_rows() {
    let dir = tempfile::tempdir().unwrap();
    let (eye, look) = (DVec3::new(0.45, 0.5, 0.5), DVec3::new(1.0, 0.5, 0.5));
    let (nx, ny) = (128, 64);
    for p in [DVec3::new(0.8, 0.5, 0.5), DVec3::new(0.45, 0.85, 0.7), DVec3::new(0.2, 0.3, 0.35)] {
        let (w, h, v) = project(&blob_file(dir.path(), p, 0.03), central(LensKind::Spherical, eye, look, 60.0, nx, ny));
        assert_eq!((w, h), (nx, ny));
        let (f, u, r) = frame(look - eye, DVec3::Z);
        let d = (p - eye).normalize();
        let psi = d.dot(r).atan2(d.dot(f));
        let lat = d.dot(u).asin();
        let col = (psi + std::f64::consts::PI) * nx as f64 / (2.0 * std::f64::consts::PI) - 0.5;
        let row = (std::f64::consts::FRAC_PI_2 - lat) * ny as f64 / std::f64::consts::PI - 0.5;
        let (cc, cr) = centroid(w, h, &v);
        eprintln!("spherical: point {p:?} predicted ({col:.2}, {row:.2}), imaged at ({cc:.2}, {cr:.2})");
        assert!(
            (cc - col).abs() < 0.25 && (cr - row).abs() < 0.25,
            "{p:?}: at ({cc}, {cr}), lon/lat say ({col}, {row})"
        );
    }
}

#[test]
fn spherical_view_from_the_centre_of_a_spherical_field_is_uniform_along_rows() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sphere.h5");
    let c = DVec3::splat(0.5);
    uniform_file(&path, 96, &|x, y, z| (-(DVec3::new(x, y, z) - c).length_squared() / 0.02).exp());
    let cam = central(LensKind::Spherical, c, DVec3::new(1.0, 0.5, 0.5), 60.0, 64, 32);
    let (w, h, v) = project(&path, cam);
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let mut worst = 0.0f64;
    for r in 0..h {
        let row = &v[r * w..(r + 1) * w];
        let (lo, hi) = row.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, &x| (a.0.min(x), a.1.max(x)));
        worst = worst.max((hi - lo) / mean);
    }
    // The integral of the Gaussian from its centre: sqrt(pi * 0.02) / 2.
    let exact = (std::f64::consts::PI * 0.02).sqrt() / 2.0;
    eprintln!("spherical from the centre: mean {mean:.6} (exact {exact:.6}), largest spread along a row {worst:.2e}");
    assert!(worst < 2e-3, "rows vary by {worst:e} of the mean");
    assert!((mean / exact - 1.0).abs() < 3e-3, "mean {mean} vs the exact integral {exact}");
}

#[test]
fn far_perspective_with_a_tiny_fov_equals_plane_parallel() {
    let Some(data) = shared_path(AMR3) else { return };
    let n = DVec3::new(0.3, 0.5, 0.8).normalize();
    let (w, dist) = (0.8, 2000.0);
    let plane = CameraSettings {
        center: Some(DVec3::splat(0.5)),
        normal: n,
        width: Some((w, w)),
        depth: Some(2.0),
        resolution: (64, 64),
        ..Default::default()
    };
    let fov = 2.0 * (w / 2.0 / dist).atan().to_degrees();
    let persp = CameraSettings {
        lens: LensKind::Perspective,
        position: Some(DVec3::splat(0.5) - dist * n),
        fov: Some(fov),
        ..plane.clone()
    };
    let mut s = render_settings(data.to_str().unwrap(), plane);
    s.grey_opacity = true;
    let a = render(&s);
    s.camera = persp;
    let b = render(&s);
    let (sa, sb) = (vec![a.height, a.width, 4], vec![b.height, b.width, 4]);
    let (a, b): (Vec<f64>, Vec<f64>) =
        (a.data.iter().map(|&x| x as f64).collect(), b.data.iter().map(|&x| x as f64).collect());
    // Rays differ in direction by up to w/(2 dist) = 2e-4 rad.
    let errs = assert_same_image("a far perspective against plane-parallel", &sb, &b, &sa, &a, 2e-3);
    eprintln!("perspective from {dist} away, fov {fov:.2e} deg, vs plane-parallel: {errs:?}");
}

#[test]
fn stereo_pair_disparity_is_separation_over_depth() {
    let dir = tempfile::tempdir().unwrap();
    let p = DVec3::new(0.55, 0.5, 0.45);
    let data = blob_file(dir.path(), p, 0.03);
    let (z, sep, fov, n) = (0.6f64, 0.04f64, 40.0f64, 128usize);
    let eye = p - DVec3::new(z, 0.0, 0.0);
    let raw = dir.path().join("st.npy");
    let args: Vec<String> = [
        "render",
        data.to_str().unwrap(),
        "--lens",
        "perspective",
        "--position",
        &csv(eye),
        "--center",
        &csv(p),
        "--fov",
        &fov.to_string(),
        "--resolution",
        &n.to_string(),
        "--stereo",
        "pair",
        "--eye-separation",
        &sep.to_string(),
        "--linear",
        "--bounds",
        "0.05,1",
        "--tf",
        "gaussian x=1 w=0.5 rgba=1/1/1/1",
        "--raw",
        raw.to_str().unwrap(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    run_cli(&args, 0);
    let red = |path: &Path| {
        let (_, v) = read_npy(path);
        centroid(n, n, &v.chunks(4).map(|px| px[0]).collect::<Vec<_>>())
    };
    let (l, r) = (red(&dir.path().join("st_left.npy")), red(&dir.path().join("st_right.npy")));
    assert!(!dir.path().join("st.npy").exists(), "a pair writes only the two eyes");
    // Parallel eyes sep apart: a point at depth z shifts by sep/z in tan
    // units between them, left eye seeing it further right.
    let t = (fov.to_radians() / 2.0).tan();
    let want = sep / z / t * n as f64 / 2.0;
    eprintln!("stereo: left {l:?}, right {r:?}, disparity {:.3} px, predicted {want:.3}", l.0 - r.0);
    assert!(((l.0 - r.0) - want).abs() < 0.1, "disparity {} px, sep/z predicts {want}", l.0 - r.0);
    assert!((l.1 - r.1).abs() < 0.05, "no vertical disparity: {} vs {}", l.1, r.1);
    assert!((0.5 * (l.0 + r.0) - (n as f64 / 2.0 - 0.5)).abs() < 0.1, "the pair is centred on the point");
}

fn mpi_raw(ranks: usize, args: &[&str], dir: &Path) -> Vec<f64> {
    let out = dir.join(format!("p{ranks}.npy"));
    let mut a: Vec<&str> = args.to_vec();
    let o = out.to_str().unwrap().to_string();
    a.extend(["--raw", &o]);
    if ranks == 1 {
        let run = run_bounded(brickcast_cmd(0, &a), 300.0);
        assert_eq!(run.code, Some(0), "{}", run.stderr);
    } else {
        let o = crate::distributed::mpirun(ranks, &a);
        assert!(o.status.success(), "mpirun -np {ranks}: {}", String::from_utf8_lossy(&o.stderr));
    }
    read_npy(&out).1
}

fn check_ranks(what: &str, args: &[&str], ranks: &[usize]) {
    let dir = tempfile::tempdir().unwrap();
    let one = mpi_raw(1, args, dir.path());
    let peak = one.iter().fold(0.0f64, |m, &x| m.max(x));
    assert!(peak > 1e-3, "{what}: empty image");
    for &p in ranks {
        let many = mpi_raw(p, args, dir.path());
        let err = one.iter().zip(&many).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        eprintln!("{what}: P={p} differs from one process by {err:e} (peak {peak:e})");
        assert!(err <= 1e-6 * peak, "{what}: P={p} differs from one process by {err:e}");
    }
}

#[test]
fn perspective_eye_inside_is_the_same_for_any_rank_count() {
    let Some(data) = shared_path(AMR3) else { return };
    let d = data.to_str().unwrap();
    // Grey opacity: the result depends on the order of ranks along each ray.
    let args = [
        "render",
        d,
        "--lens",
        "perspective",
        "--position",
        "0.3,0.35,0.4",
        "--center",
        "0.7,0.6,0.55",
        "--fov",
        "70",
        "--resolution",
        "64",
        "--grey-opacity",
    ];
    check_ranks("perspective, eye inside", &args, &[2, 3]);
}

#[test]
fn fisheye_is_the_same_for_one_and_three_ranks() {
    let Some(data) = shared_path(AMR3) else { return };
    let d = data.to_str().unwrap();
    let args = [
        "render",
        d,
        "--lens",
        "fisheye",
        "--position",
        "0.45,0.5,0.55",
        "--center",
        "0.9,0.6,0.5",
        "--fov",
        "220",
        "--resolution",
        "64",
        "--grey-opacity",
    ];
    check_ranks("fisheye", &args, &[3]);
}

#[test]
fn settings_without_effect_are_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    let o = dir.path().join("o.png");
    let n = dir.path().join("o.npy");
    for (args, want) in [
        (
            vec!["--lens", "spherical", "--fov", "90", "-o", o.to_str().unwrap()],
            "--fov has no effect on the spherical lens",
        ),
        (
            vec!["--lens", "fisheye", "--width", "0.5", "-o", o.to_str().unwrap()],
            "--width has no effect on the fisheye",
        ),
        (vec!["--line-width", "3", "-o", o.to_str().unwrap()], "--line-width and --line-alpha have no effect"),
        (vec!["--colorbar", "--raw", n.to_str().unwrap()], "--colorbar is drawn on the PNG only"),
    ] {
        let mut a = vec!["render", "demo", "--resolution", "24"];
        a.extend(args);
        let r = run_bounded(brickcast_cmd(0, &a), 60.0);
        assert_eq!(r.code, Some(0), "{}", r.stderr);
        assert!(r.stderr.contains(want), "{a:?}: no warning '{want}': {}", r.stderr);
    }
    // And none where everything counts.
    let r = run_bounded(
        brickcast_cmd(
            0,
            &[
                "render",
                "demo",
                "--resolution",
                "24",
                "--lens",
                "perspective",
                "--fov",
                "50",
                "-o",
                o.to_str().unwrap(),
            ],
        ),
        60.0,
    );
    assert!(!r.stderr.contains("no effect"), "{}", r.stderr);
}
