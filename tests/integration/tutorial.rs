//! The seed's volume-rendering tutorial (../shared/reference/seed-tutorial:
//! `add_layers(10, 0.01, colormap='RdBu_r')` through yt's old `Camera`) on
//! Enzo DD0018, against yt 4.4.3's own image of it in `tests/reference/`
//! (made by `jobs/yt-tutorial-reference.py`), rendered by the CLI with
//! brickcast's own `RdBu_r` (issue 27). Before the exact colormaps it
//! differed from yt's by 7.8e-3 of a channel's peak.

use crate::common::*;
use crate::toolbox::{old_standard, render_raw};

const REFERENCE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/reference/tutorial_DD0018");
const SPEC: &str = "layers n=10 w=0.01 cmap=RdBu_r";

fn vec3(v: &serde_json::Value) -> [f64; 3] {
    let a = v.as_array().unwrap();
    [0, 1, 2].map(|k| a[k].as_f64().unwrap())
}

fn nums(v: &serde_json::Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

#[test]
fn seed_tutorial_rdbu_r_matches_yt() {
    let p = read_json(std::path::Path::new(&format!("{REFERENCE}.json")));
    let (shape, v) = read_npy(std::path::Path::new(&format!("{REFERENCE}.npy")));
    let Some(data) = shared_path(p["dataset"].as_str().unwrap()) else { return };

    // yt's tables from its bounds (log10 of the density in g/cm^3): the
    // colours are matplotlib's, so they agree to rounding.
    let tfp = &p["transfer_function"];
    let xb = nums(&tfp["x_bounds"]);
    let tf = brickcast::transfer::parse_spec(SPEC, (xb[0], xb[1]), false).unwrap();
    for (c, k) in ["red", "green", "blue", "alpha"].iter().enumerate() {
        let want = nums(&tfp["tables"][k]);
        let err = tf.tables[c].iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err <= 1e-12, "table {k} differs from yt's by {err:e}");
    }

    // The render: the field in code units, so its log10 bounds are those of
    // the code-unit extrema (yt's less log10 of the density unit).
    let ext = nums(&p["extrema_code_density"]);
    let cam = &p["camera"];
    let (n, normal, north) = (shape[0], vec3(&cam["normal_unit"]), vec3(&cam["unit_vectors_east_north_normal"][1]));
    let w = nums(&cam["width_code_length"]);
    let c = vec3(&cam["center_code_length"]);
    let f = |x: [f64; 3]| format!("{:.17},{:.17},{:.17}", x[0], x[1], x[2]);
    let mut args: Vec<String> = vec!["render".into(), data.display().to_string()];
    args.extend([
        "--field".into(),
        "Density".into(),
        "--log".into(),
        format!("--bounds={:.17},{:.17}", ext[0].log10(), ext[1].log10()),
        "--tf".into(),
        SPEC.into(),
        // yt's old Camera: the eye on the +normal side (the normal
        // reversed), pixel spacing W/(N-1), depth W, 5 samples per cell
        // crossing with dt per slab depth, no ghost zones (CONVENTIONS.md).
        format!("--normal={}", f(normal.map(|x| -x))),
        format!("--north={}", f(north)),
        format!("--center={}", f(c)),
        "--width".into(),
        format!("{:.17}", w[0] * n as f64 / (n - 1) as f64),
        "--depth".into(),
        format!("{:.17}", w[2]),
        "--resolution".into(),
        n.to_string(),
        "--no-ghost".into(),
        "--samples-per-cell".into(),
        p["camera"]["sub_samples"].to_string(),
        "--path-unit".into(),
        "depth".into(),
    ]);
    let (_, got) = render_raw(&args, 0);
    let want = old_standard(&shape, &v);
    let errs = max_rel_to_peak(&got, &want, 4);
    eprintln!("seed tutorial (RdBu_r, DD0018): max |difference| per channel relative to its peak {errs:?}");
    assert!(want.iter().step_by(4).fold(0.0f64, |m, &x| m.max(x)) > 1e-3, "the reference's red is dark");
    for (ch, e) in errs.iter().enumerate() {
        assert!(*e <= 1e-5, "channel {ch} differs from yt's by {e:.3e} of its peak (tolerance 1e-5)");
    }
}
