//! Transfer-function building blocks against yt's own tables.

use crate::common::*;
use brickcast::transfer::{parse_spec, ColorTransferFunction, Colormap};

fn tables(p: &serde_json::Value) -> Vec<Vec<f64>> {
    ["red", "green", "blue", "alpha"]
        .iter()
        .map(|k| p["transfer_function"]["tables"][k].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect())
        .collect()
}

#[test]
fn add_layers_reproduces_yt_tables() {
    for (name, grey, spec) in [
        ("u128_vr_rgba", false, "layers n=8 w=0.01 mi=-3.75 ma=-0.25 cmap=viridis"),
        (
            "u128_vrgrey_rgba",
            true,
            "layers n=8 w=0.01 mi=-3.0 ma=-0.25 cmap=viridis alpha=100/100/100/100/100/100/100/100",
        ),
        ("enzo_DD0018_vr_rgba", false, "layers n=6 w=0.02 mi=-1 ma=2.5 cmap=inferno"),
    ] {
        let Some(pp) = shared_path(&format!("reference/yt/{name}_params.json")) else { return };
        let p = read_json(&pp);
        let xb = p["transfer_function"]["x_bounds_log10"].as_array().unwrap();
        let bounds = (xb[0].as_f64().unwrap(), xb[1].as_f64().unwrap());
        let tf = parse_spec(spec, bounds, grey).unwrap();
        let yt = tables(&p);
        assert_eq!(tf.nbins, yt[0].len());
        for (c, theirs) in yt.iter().enumerate() {
            let peak = theirs.iter().cloned().fold(0.0, f64::max);
            for (i, (a, b)) in tf.tables[c].iter().zip(theirs).enumerate() {
                // matplotlib's own colour tables: colours and alpha to rounding.
                let tol = 1e-12 * peak.max(1.0);
                assert!((a - b).abs() <= tol, "{name}: table {c} bin {i}: {a} vs yt {b}");
            }
        }
    }
}

#[test]
fn building_blocks_follow_yt_semantics() {
    let mut tf = ColorTransferFunction::new((0.0, 1.0), 11, false).unwrap();
    tf.add_step(0.25, 0.55, [0.5, 0.25, 1.0, 2.0]);
    // Bins at 0.0, 0.1, ..., 1.0: 0.3, 0.4, 0.5 are inside [0.25, 0.55].
    assert_eq!(tf.tables[3], vec![0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    // Gaussians combine by max, not sum.
    tf.add_gaussian(0.4, 0.01, [1.0, 1.0, 1.0, 1.0]);
    assert_eq!(tf.tables[3][4], 2.0);
    assert_eq!(tf.tables[0][4], 1.0);
    // Lookup: strictly inside the bounds, linear in the bin; 0.0 is not a normal float.
    assert_eq!(tf.eval_table(3, 0.35), 2.0);
    assert_eq!(tf.eval_table(3, 1.0), 0.0);
    assert_eq!(tf.eval_table(3, 0.0), 0.0);
    let mid = 0.5 * (tf.tables[3][2] + tf.tables[3][3]);
    assert!((tf.eval_table(3, 0.25) - mid).abs() < 1e-12);
    // Emission is colour x alpha.
    let s = tf.eval(0.35);
    assert!((s.emission[2] - 2.0 * tf.eval_table(2, 0.35)).abs() < 1e-12);
    // map_to_colormap replaces the bins in range with the colormap, alpha = scale.
    let mut m = ColorTransferFunction::new((0.0, 1.0), 256, false).unwrap();
    m.map_to_colormap(0.5, 1.0, 3.0, &Colormap::by_name("gray").unwrap());
    assert_eq!(m.tables[3][127], 0.0);
    assert_eq!(m.tables[3][128], 3.0);
    assert!(m.tables[0][128] < 0.01 && m.tables[0][255] > 0.99);
    // Colormaps: every listed name resolves; reversed maps are reversed.
    for n in brickcast::transfer::colormap::names() {
        Colormap::by_name(n).unwrap();
    }
    let (v, vr) = (Colormap::by_name("viridis").unwrap(), Colormap::by_name("viridis_r").unwrap());
    assert_eq!(v.rgb(0.0), vr.rgb(1.0));
    let rdbu = Colormap::by_name("RdBu_r").unwrap();
    assert!(rdbu.rgb(0.0)[2] > rdbu.rgb(0.0)[0], "RdBu_r starts blue");
    let stern = Colormap::by_name("gist_stern").unwrap();
    assert!((stern.rgb(0.0547)[0] - 1.0).abs() < 0.02, "gist_stern's red peak");
    let nipy = Colormap::by_name("nipy_spectral").unwrap();
    assert_eq!(nipy.rgb(0.0), [0.0, 0.0, 0.0]);
    assert!((nipy.rgb(1.0)[0] - 0.8).abs() < 1e-9);
}

/// The kernel's table (a quadratic per bin in the position inside the bin,
/// found without a branch) is the tables' interpolation: emission =
/// colour x alpha, absorption = alpha, at values across bins, at bin
/// edges, and zero outside the bounds and (bounds around zero) at zero.
#[test]
fn kernel_rows_evaluate_the_tables() {
    for (spec, bounds, grey) in [
        ("layers n=8 w=0.01 mi=-3.75 ma=-0.25 cmap=viridis", (-4.5, 0.5), false),
        ("layers n=5 w=0.05 cmap=plasma alpha=1/5/10/20/40", (-2.0, 3.0), true),
        ("gaussian x=0.3 w=0.02 rgba=1/0.5/0.2/3; step lo=-0.5 hi=0.1 rgba=0.2/0.9/0.4/1.5", (-1.0, 1.0), false),
        ("nbins 64; colormap lo=10 hi=90 scale=2 cmap=inferno", (0.0, 100.0), false),
    ] {
        let tf = parse_spec(spec, bounds, grey).unwrap();
        let lk = tf.lookup();
        let (x0, x1) = bounds;
        let mut nonzero = 0;
        for i in 0..=2000 {
            let x = x0 - 0.1 * (x1 - x0) + 1.2 * (x1 - x0) * i as f64 / 2000.0;
            let got = lk.kernel_eval(x);
            if x <= x0 || x >= x1 || x == 0.0 && x0 < 0.0 && 0.0 < x1 {
                assert_eq!(got, [0.0; 4], "'{spec}' at {x} (outside or zero)");
                continue;
            }
            let e = tf.eval(x);
            let want = [e.emission[0], e.emission[1], e.emission[2], e.alpha];
            nonzero += usize::from(want.iter().any(|&v| v != 0.0));
            for c in 0..4 {
                let tol = 1e-12 * (1.0 + want[c].abs());
                assert!(
                    (got[c] - want[c]).abs() <= tol,
                    "'{spec}' at {x}, channel {c}: kernel {got:?}, tables {want:?}"
                );
            }
        }
        assert!(nonzero > 100, "'{spec}': only {nonzero} samples with emission or absorption");
    }
}
