//! Agreement with yt 4.4.3's references in `../shared/reference/yt/`, after
//! mapping yt's index order, pixel spacing (W/(N-1)) and occlusion order as
//! `CONVENTIONS.md` states. Projections are exact integrals: 1e-5 relative.
//! Volume renders follow yt's model with `--no-ghost`, depth-normalised path
//! lengths and the stored tables; see docs/validation.md for the tolerances.

use crate::common::*;
use brickcast::comm::SingleComm;
use brickcast::commands;
use brickcast::raycast::PathUnit;
use brickcast::transfer::ColorTransferFunction;
use glam::DVec3;

/// yt -> standard-convention mappings (CONVENTIONS.md section 3).
#[derive(Clone, Copy, Debug)]
pub enum Mapping {
    Offaxis,
    Scene,
    SceneMirror,
    Old,
}

/// Map a yt array of shape (nx, ny[, ch]) to S[row][col][ch] of shape (ny, nx, ch).
pub fn to_standard(shape: &[usize], v: &[f64], m: Mapping) -> Vec<f64> {
    let (nx, ny) = (shape[0], shape[1]);
    let ch = if shape.len() > 2 { shape[2] } else { 1 };
    let mut out = vec![0.0; nx * ny * ch];
    for r in 0..ny {
        for c in 0..nx {
            let (i, j) = match m {
                Mapping::Offaxis => (nx - 1 - c, ny - 1 - r),
                Mapping::Scene | Mapping::Old => (c, r),
                Mapping::SceneMirror => (nx - 1 - c, r),
            };
            for k in 0..ch {
                out[(r * nx + c) * ch + k] = v[(i * ny + j) * ch + k];
            }
        }
    }
    out
}

struct Ref {
    shape: Vec<usize>,
    std: Vec<f64>,
    params: serde_json::Value,
}

fn load_ref(name: &str, m: Mapping) -> Option<Ref> {
    let npy = shared_path(&format!("reference/yt/{name}.npy"))?;
    let params = read_json(&shared_path(&format!("reference/yt/{name}_params.json"))?);
    let (shape, v) = read_npy(&npy);
    Some(Ref { std: to_standard(&shape, &v, m), shape, params })
}

/// The standard camera hitting yt's pixel centres: width W N/(N-1), depth W.
fn yt_camera(p: &serde_json::Value, nx: usize, ny: usize, reverse: bool) -> brickcast::settings::CameraSettings {
    let v = |k: &str| {
        let a = p[k].as_array().unwrap();
        DVec3::new(a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap())
    };
    // Scalar width W means (W, W, W) (projections store a scalar plus a depth).
    let (wx, wy, wz) = match &p["width_code_length"] {
        serde_json::Value::Array(w) => (w[0].as_f64().unwrap(), w[1].as_f64().unwrap(), w[2].as_f64().unwrap()),
        w => {
            let w = w.as_f64().unwrap();
            (w, w, p["depth_code_length"].as_f64().unwrap_or(w))
        }
    };
    let n = v("normal_vector");
    let mut c = camera(
        if reverse { -n } else { n },
        v("north_vector"),
        (wx * nx as f64 / (nx - 1) as f64, wy * ny as f64 / (ny - 1) as f64),
        wz,
        nx,
        ny,
    );
    c.center = Some(v("center_code_length"));
    c
}

fn check_projection(name: &str, data: &str) {
    let Some(r) = load_ref(name, Mapping::Offaxis) else { return };
    let Some(ds) = shared_path(data) else { return };
    let (nx, ny) = (r.shape[0], r.shape[1]);
    let s = project_settings(ds.to_str().unwrap(), yt_camera(&r.params, nx, ny, false));
    let img = commands::project(&SingleComm, &s).unwrap().image.unwrap();
    let peak = r.std.iter().fold(0.0f64, |m, v| m.max(*v));
    let mut worst = 0.0f64;
    for (o, y) in img.data.iter().zip(&r.std) {
        // Relative error, floored at 1e-6 of the peak for pixels near zero.
        worst = worst.max((o - y).abs() / y.abs().max(1e-6 * peak));
    }
    eprintln!("{name}: max relative error {worst:.3e}");
    assert!(worst < 1e-6, "{name}: projection differs from yt by {worst:.3e} (relative)");
}

#[test]
fn projection_u128_matches_yt() {
    check_projection("u128_proj", "reference/data/u128.h5");
}

#[test]
fn projection_amr3_matches_yt() {
    check_projection("amr3_proj", "reference/data/amr3.h5");
}

#[test]
fn projection_amr3_nonsquare_w06_matches_yt() {
    check_projection("amr3_proj_w06_64x48", "reference/data/amr3.h5");
}

/// Render with yt's model and compare; returns the per-channel error relative
/// to each channel's peak.
fn check_render(name: &str, data: &str, m: Mapping, samples: usize, grey: bool, tol: f64) {
    let Some(r) = load_ref(name, m) else { return };
    let Some(ds) = shared_path(data) else { return };
    let (nx, ny) = (r.shape[0], r.shape[1]);
    let reverse = matches!(m, Mapping::SceneMirror | Mapping::Old);
    let mut s = render_settings(ds.to_str().unwrap(), yt_camera(&r.params, nx, ny, reverse));
    s.data.ghost_zones = false;
    s.samples_per_cell = samples;
    s.path_unit = PathUnit::Depth;
    s.grey_opacity = grey;
    let tf = ColorTransferFunction::from_json(&r.params, grey).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let tfp = dir.path().join("tf.json");
    std::fs::write(&tfp, serde_json::to_string(&r.params["transfer_function"]).unwrap()).unwrap();
    s.tf = Some(format!("table file={}", tfp.display()));
    assert_eq!(tf.nbins, 256);
    let img = render(&s);
    let errs = max_rel_to_peak(&img.data.iter().map(|&x| x as f64).collect::<Vec<_>>(), &r.std, 4);
    eprintln!("{name}: max error per channel relative to the channel peak {errs:?}");
    for (c, e) in errs.iter().enumerate() {
        assert!(*e < tol, "{name}: channel {c} differs from yt by {e:.3e} of its peak (tolerance {tol:e})");
    }
}

#[test]
fn render_u128_vr_matches_yt() {
    check_render("u128_vr_rgba", "reference/data/u128.h5", Mapping::Scene, 10, false, 1e-6);
}

#[test]
fn render_amr3_vr_matches_yt() {
    check_render("amr3_vr_rgba", "reference/data/amr3.h5", Mapping::Scene, 10, false, 1e-6);
}

#[test]
fn render_u128_old_api_matches_yt() {
    check_render("u128_old_rgba", "reference/data/u128.h5", Mapping::Old, 5, false, 1e-6);
}

#[test]
fn render_amr3_old_api_matches_yt() {
    check_render("amr3_old_rgba", "reference/data/amr3.h5", Mapping::Old, 5, false, 1e-6);
}

#[test]
fn render_u128_grey_matches_yt_mirrored() {
    check_render("u128_vrgrey_rgba", "reference/data/u128.h5", Mapping::SceneMirror, 10, true, 2e-6);
}

#[test]
fn render_amr3_grey_matches_yt_mirrored() {
    check_render("amr3_vrgrey_rgba", "reference/data/amr3.h5", Mapping::SceneMirror, 10, true, 2e-6);
}

#[test]
fn render_amr3_grey_old_api_matches_yt() {
    check_render("amr3_oldgrey_rgba", "reference/data/amr3.h5", Mapping::Old, 5, true, 2e-6);
}

#[test]
fn render_amr3_grey_nonsquare_w06_matches_yt() {
    check_render("amr3_vrgrey_w06_64x48_rgba", "reference/data/amr3.h5", Mapping::SceneMirror, 10, true, 2e-6);
    check_render("amr3_oldgrey_w06_64x48_rgba", "reference/data/amr3.h5", Mapping::Old, 5, true, 2e-6);
}

const ENZO: &str = "data/enzo_tiny_cosmology_DD0018/DD0018/DD0018";

#[test]
fn projection_enzo_dd0018_matches_yt() {
    check_projection("enzo_DD0018_proj", ENZO);
}

#[test]
fn render_enzo_dd0018_matches_yt() {
    check_render("enzo_DD0018_vr_rgba", ENZO, Mapping::Scene, 10, false, 1e-6);
}

/// `ds.proj('Density', 2)` + FRB: z columns of the finest data, pixel-area
/// averages. Level-4 cells are half a pixel wide, so a 512^2 projection
/// averaged 2x2 is exact (CONVENTIONS.md section 7).
#[test]
fn on_axis_projection_frb_enzo_matches_yt() {
    let Some(npy) = shared_path("reference/yt/enzo_DD0018_projz_frb.npy") else { return };
    let Some(ds) = shared_path(ENZO) else { return };
    let (shape, f) = read_npy(&npy);
    let n = shape[0];
    // S = F[::-1, :]: standard view with normal (0,0,-1), north (0,1,0).
    let s = project_settings(ds.to_str().unwrap(), camera(DVec3::NEG_Z, DVec3::Y, (1.0, 1.0), 1.0, 2 * n, 2 * n));
    let img = commands::project(&SingleComm, &s).unwrap().image.unwrap();
    let mut worst = 0.0f64;
    for r in 0..n {
        for c in 0..n {
            let q = |dr: usize, dc: usize| img.data[(2 * r + dr) * 2 * n + 2 * c + dc];
            let ours = 0.25 * (q(0, 0) + q(0, 1) + q(1, 0) + q(1, 1));
            let yt = f[(n - 1 - r) * n + c];
            worst = worst.max((ours - yt).abs() / yt.abs().max(1e-30));
        }
    }
    eprintln!("enzo_DD0018_projz_frb: max relative error {worst:.3e}");
    assert!(worst < 1e-6, "on-axis projection differs from yt's FRB by {worst:.3e}");
}
