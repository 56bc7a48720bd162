//! Lenses (issue 7): yt 4.4.3's old camera family reproduced in the
//! yt-compatible mode (`--yt-lens`) from `../shared/reference/yt-seed/`,
//! rays and images; and the sound lenses against closed forms.

use crate::common::*;
use brickcast::camera::{Camera, Lens};
use brickcast::pipeline::{CameraSettings, LensKind};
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
            assert!(*e < tol, "{name} {half:?}: channel {c} differs from yt by {e:.3e} of its peak (tolerance {tol:e})");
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
        let (_, got) = read_npy(&raw);
        let errs = max_rel_to_peak(&got, &want, 4);
        eprintln!("{name}: max error per channel relative to its peak {errs:?}");
        for (c, e) in errs.iter().enumerate() {
            assert!(*e < 2e-6, "{name}: channel {c} differs from yt by {e:.3e} of its peak");
        }
    }
}
