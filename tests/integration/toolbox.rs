//! The scientific toolbox (issue 8): multivariate and Planck transfer
//! functions against yt 4.4.3's references in `../shared/reference/yt-seed/`,
//! closed forms on synthetic fields, and the same images for any P.

use crate::common::*;
use brickcast::transfer::multi::{MultiVariate, PlanckSpec};
use std::path::Path;

const ENZO: &str = "data/enzo_tiny_cosmology_DD0018/DD0018/DD0018";

fn seed(name: &str) -> Option<(Vec<usize>, Vec<f64>, serde_json::Value)> {
    let npy = shared_path(&format!("reference/yt-seed/{name}.npy"))?;
    let params = read_json(&shared_path(&format!("reference/yt-seed/{name}_params.json"))?);
    let (shape, v) = read_npy(&npy);
    Some((shape, v, params))
}

/// yt's old `Camera` view of the seed's plane references, as flags: the
/// normal reversed, width W N/(N-1) (yt's pixel spacing), 5 samples per
/// crossing, `dt` per slab depth, no ghost zones (CONVENTIONS.md).
fn old_camera_args(n: usize) -> Vec<String> {
    [
        "--normal=-1,-1,-1",
        "--north",
        "0,0,1",
        "--center",
        "0.5,0.5,0.5",
        "--width",
        &format!("{:.17}", n as f64 / (n - 1) as f64),
        "--depth",
        "1",
        "--resolution",
        &n.to_string(),
        "--no-ghost",
        "--samples-per-cell",
        "5",
        "--path-unit",
        "depth",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// Render with the CLI on `ranks` and return the raw RGBA (rows, cols, 4).
pub(crate) fn render_raw(args: &[String], ranks: usize) -> (Vec<usize>, Vec<f64>) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o.npy");
    let mut a: Vec<String> = args.to_vec();
    a.extend(["--raw".to_string(), out.display().to_string(), "-q".to_string()]);
    let refs: Vec<&str> = a.iter().map(String::as_str).collect();
    let run = run_bounded(brickcast_cmd(ranks, &refs), 300.0);
    assert_eq!(run.code, Some(0), "brickcast {}: {}", a.join(" "), run.stderr);
    read_npy(&out)
}

/// yt's old-camera array `O` (nx, ny, 4) in the standard view: S[r, c] = O[c, r].
pub(crate) fn old_standard(shape: &[usize], v: &[f64]) -> Vec<f64> {
    let (nx, ny) = (shape[0], shape[1]);
    let mut out = vec![0.0; nx * ny * 4];
    for r in 0..ny {
        for c in 0..nx {
            for k in 0..4 {
                out[(r * nx + c) * 4 + k] = v[(c * ny + r) * 4 + k];
            }
        }
    }
    out
}

/// The multivariate TOML of a seed params file, tables as their values.
fn toml_of(p: &serde_json::Value) -> String {
    let tf = &p["transfer_function"];
    let fields: Vec<String> = p["fields"]
        .as_array()
        .unwrap()
        .iter()
        .zip(p["log_fields"].as_array().unwrap())
        .map(|(f, l)| format!("{{ field = \"{}\", log = {} }}", f[1].as_str().unwrap(), l.as_bool().unwrap()))
        .collect();
    let mut s = format!(
        "grey_opacity = {}\nfields = [{}]\nchannels = {}\n",
        tf["grey_opacity"].as_bool().unwrap(),
        fields.join(", "),
        tf["field_table_ids_channel_to_table"]
    );
    for t in tf["tables"].as_array().unwrap() {
        let y: Vec<String> = t["y"].as_array().unwrap().iter().map(|v| format!("{:?}", v.as_f64().unwrap())).collect();
        s += &format!(
            "[[table]]\nfield = {}\nbounds = [{:?}, {:?}]\nnbins = {}\nweight_field = {}\nweight_table = {}\ny = [{}]\n",
            t["field_id"],
            t["x_bounds"][0].as_f64().unwrap(),
            t["x_bounds"][1].as_f64().unwrap(),
            t["nbins"],
            t["weight_field_id"],
            t["weight_table_id"],
            y.join(", ")
        );
    }
    s
}

fn assert_close(name: &str, got: &[f64], want: &[f64], channels: &[usize], tol: f64) {
    let errs = max_rel_to_peak(got, want, 4);
    eprintln!("{name}: max error per channel relative to its peak {errs:?}");
    for &c in channels {
        assert!(errs[c] < tol, "{name}: channel {c} differs by {:.3e} of its peak (tolerance {tol:e})", errs[c]);
    }
    let peak = want.iter().fold(0.0f64, |m, &x| m.max(x));
    assert!(peak > 1e-3, "{name}: the reference is empty?");
}

#[test]
fn multivariate_matches_yt() {
    let name = "enzo_DD0018_multivariate_rgba";
    let Some((shape, v, p)) = seed(name) else { return };
    let Some(data) = shared_path(ENZO) else { return };
    let dir = tempfile::tempdir().unwrap();
    let tf = dir.path().join("mv.toml");
    std::fs::write(&tf, toml_of(&p)).unwrap();
    let mut args = vec!["render".to_string(), data.display().to_string()];
    args.extend(old_camera_args(shape[0]));
    args.extend(["--tf-file".to_string(), tf.display().to_string()]);
    let (gs, got) = render_raw(&args, 0);
    assert_eq!(gs, vec![shape[1], shape[0], 4]);
    // Measured: 6.7e-8 to 1.1e-7 of each channel's peak (float32 copies).
    assert_close(name, &got, &old_standard(&shape, &v), &[0, 1, 2, 3], 5e-7);

    // The same tables from yt's construction calls, with the file's `ops`.
    let ops = r#"
        grey_opacity = true
        fields = [{ field = "Density", log = true }, { field = "Temperature", log = true }, { field = "Density", log = false }]
        channels = [1, 2, 3, 0, 0, 0]
        [[table]]
        field = 0
        bounds = [-1.5, 3.5]
        nbins = 128
        ops = "gaussian x=1.2 w=0.5 h=20; step lo=2.2 hi=3.4 h=50"
        [[table]]
        field = 1
        bounds = [3.0, 7.5]
        nbins = 64
        ops = "line x0=3.0 y0=0.0 x1=7.5 y1=1.0"
        weight_table = 0
        [[table]]
        field = 0
        bounds = [-1.5, 3.5]
        nbins = 256
        ops = "gaussian x=0.5 w=0.2 h=0.002"
        weight_field = 2
        weight_table = 0
        [[table]]
        field = 1
        bounds = [3.0, 7.5]
        nbins = 256
        ops = "gaussian x=4.5 w=0.3 h=1.0"
        weight_table = 2
    "#;
    let mv = MultiVariate::from_toml(ops).unwrap();
    let want = MultiVariate::from_toml(&toml_of(&p)).unwrap();
    for (i, (a, b)) in mv.tables.iter().zip(&want.tables).enumerate() {
        let err = a.y.iter().zip(&b.y).map(|(x, y)| (x - y).abs() / y.abs().max(1e-300)).fold(0.0, f64::max);
        assert!(err < 1e-13, "table {i}: the ops differ from yt's values by {err:e} (relative)");
        assert_eq!((a.field, a.weight_field, a.weight_table), (b.field, b.weight_field, b.weight_table));
    }
    assert_eq!(mv.channels, want.channels);
}

#[test]
fn planck_matches_yt_in_its_compatible_mode_and_scatters_by_default() {
    let name = "enzo_DD0018_planck_rgba";
    let Some((shape, v, p)) = seed(name) else { return };
    let Some(data) = shared_path(ENZO) else { return };
    // The tables: rebuilt from the filters in the code, against yt's.
    let spec = "planck T=Temperature rho=Density T_bounds=2,7.2 rho_bounds=-2,3.1 filters=R/V/B anorm=1e6";
    let mv = PlanckSpec::parse(spec).unwrap().unwrap().build((2.0, 7.2), (-2.0, 3.1)).unwrap();
    let tf = &p["transfer_function"];
    for (i, t) in tf["tables"].as_array().unwrap().iter().enumerate() {
        let y: Vec<f64> = t["y"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let err = mv.tables[i].y.iter().zip(&y).map(|(a, b)| (a - b).abs() / b.abs().max(1e-300)).fold(0.0, f64::max);
        assert!(err < 1e-12, "Planck table {i} differs from yt's by {err:e} (relative)");
        assert_eq!(mv.tables[i].field as i64, t["field_id"].as_i64().unwrap());
        assert_eq!(mv.tables[i].weight_field.map_or(-1, |w| w as i64), t["weight_field_id"].as_i64().unwrap());
    }
    let raw = &tf["emission_tables_before_normalisation"]["by_filter"];
    let filters = [
        brickcast::transfer::johnson::by_name("R").unwrap(),
        brickcast::transfer::johnson::by_name("V").unwrap(),
        brickcast::transfer::johnson::by_name("B").unwrap(),
    ];
    let ours = brickcast::transfer::multi::planck_raw_tables((2.0, 7.2), filters);
    for (c, f) in ["R", "V", "B"].iter().enumerate() {
        let want: Vec<f64> = raw[f].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let err = ours[c].iter().zip(&want).map(|(a, b)| (a - b).abs() / b.abs()).fold(0.0, f64::max);
        assert!(err < 1e-12, "filter {f}: unnormalised table differs from yt's by {err:e}");
    }
    // yt 4.4.3 never reads the scattering: scattering=none reproduces it.
    let mut args = vec!["render".to_string(), data.display().to_string()];
    args.extend(old_camera_args(shape[0]));
    let want = old_standard(&shape, &v);
    let mut yt = args.clone();
    yt.extend(["--tf".to_string(), format!("{spec} scattering=none")]);
    let (_, got) = render_raw(&yt, 0);
    // Measured: 2.2e-8 to 3.6e-8 of each channel's peak.
    assert_close(name, &got, &want, &[0, 1, 2, 3], 5e-7);
    // The sound default attenuates every channel, blue most (lambda^-4),
    // here with an anorm that leaves the gas translucent (at yt's 1e6 the
    // first sample is opaque in every channel).
    args.extend(["--tf".to_string(), spec.replace("anorm=1e6", "anorm=3")]);
    let (_, lit) = render_raw(&args, 0);
    let sum = |img: &[f64], c: usize| img.iter().skip(c).step_by(4).sum::<f64>();
    let ratio: Vec<f64> = (0..3).map(|c| sum(&lit, c) / sum(&got, c)).collect();
    eprintln!("scattered / unscattered per channel: {ratio:?}");
    assert!(ratio.iter().all(|&r| r < 0.999), "scattering must attenuate every channel: {ratio:?}");
    assert!(ratio[2] < ratio[1] && ratio[1] < ratio[0], "blue must be attenuated most: {ratio:?}");
}

/// A field's value at (x, y, z).
type FieldFn<'a> = dyn Fn(f64, f64, f64) -> f64 + 'a;

/// A one-grid file of `n`^3 cells on the unit cube holding several fields.
fn fields_file(path: &Path, n: usize, fields: &[(&str, &FieldFn<'_>)]) {
    brickcast::data::h5util::disable_file_locking();
    let f = hdf5::File::create(path).unwrap();
    let s = |v: &str| v.parse::<hdf5::types::VarLenUnicode>().unwrap();
    let a =
        |k: &str, v: &str| f.new_attr::<hdf5::types::VarLenUnicode>().create(k).unwrap().write_scalar(&s(v)).unwrap();
    a("format", "ytpeer-grids-v1");
    a("array_order", "zyx");
    a("field_name", fields[0].0);
    a("field_names", &fields.iter().map(|x| x.0).collect::<Vec<_>>().join(","));
    f.new_attr::<f64>().shape(3).create("domain_left_edge").unwrap().write(&[0.0; 3]).unwrap();
    f.new_attr::<f64>().shape(3).create("domain_right_edge").unwrap().write(&[1.0; 3]).unwrap();
    f.new_attr::<i64>().shape(3).create("domain_dimensions").unwrap().write(&[n as i64; 3]).unwrap();
    f.new_attr::<i64>().create("refine_by").unwrap().write_scalar(&2i64).unwrap();
    f.new_attr::<i64>().create("num_grids").unwrap().write_scalar(&1i64).unwrap();
    let g = f.create_group("grids").unwrap().create_group("grid_0000").unwrap();
    g.new_attr::<i64>().create("level").unwrap().write_scalar(&0i64).unwrap();
    g.new_attr::<f64>().shape(3).create("left_edge").unwrap().write(&[0.0; 3]).unwrap();
    g.new_attr::<f64>().shape(3).create("right_edge").unwrap().write(&[1.0; 3]).unwrap();
    g.new_attr::<i64>().shape(3).create("dimensions").unwrap().write(&[n as i64; 3]).unwrap();
    for (name, fun) in fields {
        let vals = sample_grid([0.0; 3], [1.0; 3], [n; 3], *fun);
        let arr = ndarray::Array3::from_shape_vec((n, n, n), vals).unwrap();
        g.new_dataset_builder().with_data(&arr).create(*name).unwrap();
    }
}

/// The filter-weighted black body `integral B_nu(T) S(nu) dnu / sum S`,
/// computed here from the filter curves in yt's params file (not from
/// brickcast's copy), with Simpson-free plain trapezoids over nu.
fn filtered_black_body(p: &serde_json::Value, filter: &str, t: f64) -> f64 {
    let f = &p["transfer_function"]["johnson_filters_all"][filter];
    let wl: Vec<f64> = f["wavelength_angstrom"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    let tr: Vec<f64> = f["transmission"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    let (c, h, k) = (2.99792458e10f64, 6.62606957e-27f64, 1.3806488e-16f64);
    let b = |nu: f64| 2.0 * h * nu.powi(3) / (c * c) / ((h * nu / (k * t)).exp() - 1.0);
    let mut sum = 0.0;
    for i in (1..wl.len()).rev() {
        // Increasing frequency = decreasing wavelength.
        let (n0, n1) = (c / (wl[i] * 1e-8), c / (wl[i - 1] * 1e-8));
        sum += (n1 - n0) * (b(n0) * tr[i] + b(n1) * tr[i - 1]) / 2.0;
    }
    sum / tr.iter().sum::<f64>()
}

#[test]
fn planck_slab_gives_the_filtered_black_body_and_extinction_its_closed_form() {
    let Some((_, _, p)) = seed("enzo_DD0018_planck_rgba") else { return };
    let dir = tempfile::tempdir().unwrap();
    let n = 8;
    // log10 T = 4.6 is a bin centre of T_bounds (3, 6.4): no interpolation.
    let t = 10f64.powf(4.6);
    let slab = |rho: f64| {
        let file = dir.path().join(format!("slab{rho}.h5"));
        fields_file(&file, n, &[("temperature", &|_, _, _| t), ("density", &|_, _, _| rho)]);
        file
    };
    let (thin, thick) = (slab(1e-7), slab(0.5));
    let base = |file: &Path, extra: &str| -> Vec<String> {
        let mut a: Vec<String> = [
            "render",
            file.to_str().unwrap(),
            "--normal",
            "0,0,1",
            "--north",
            "0,1,0",
            "--width",
            "0.5",
            "--depth",
            "1",
            "--resolution",
            "4",
            "--samples-per-cell",
            "4",
            "--path-unit",
            "code",
            "--tf",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        a.push(format!("planck T=temperature rho=density T_bounds=3,6.4 rho_bounds=0,1 {extra}"));
        a
    };
    // Optically thin without scattering: the channels' ratios are those of
    // the filtered black body (the tables are normalised per bin by the
    // brightest channel, which keeps ratios).
    let (_, img) = render_raw(&base(&thin, "scattering=none"), 0);
    let want: Vec<f64> = ["R", "V", "B"].iter().map(|f| filtered_black_body(&p, f, t)).collect();
    let px = &img[..4];
    for (c, w) in want.iter().enumerate() {
        let got = px[c] / px[2];
        let expect = w / want[2];
        eprintln!("channel {c}: {got} vs {expect}");
        assert!((got / expect - 1.0).abs() < 2e-5, "channel {c}: ratio {got} to blue, the black body says {expect}");
    }
    // With scattering (anorm large enough to matter): along z every sample
    // has ds = 1/(n 4) and the same j_c = E_c ds, a_c = (E_c + S_c) ds, so
    // C_c = j_c (1 - (1 - a_c)^N) / a_c with N = 4 n samples.
    let (anorm, rho) = (20.0, 0.5);
    let (_, img) = render_raw(&base(&thick, &format!("anorm={anorm}")), 0);
    let mv = PlanckSpec::parse(&format!("planck T_bounds=3,6.4 rho_bounds=0,1 anorm={anorm}"))
        .unwrap()
        .unwrap()
        .build((3.0, 6.4), (0.0, 1.0))
        .unwrap();
    let ds = 1.0 / (4 * n) as f64;
    for (c, &got) in img.iter().enumerate().take(3) {
        let e = mv.tables[c].eval(4.6).unwrap() * rho;
        let s = mv.tables[3 + c].eval(rho).unwrap() * rho;
        let (j, a) = (e * ds, (e + s) * ds);
        let expect = j * (1.0 - (1.0 - a).powi(4 * n as i32)) / a;
        eprintln!("extinction channel {c}: {got} vs {expect} (optical depth {})", e + s);
        assert!((got / expect - 1.0).abs() < 1e-5, "channel {c}: {got}, the closed form says {expect}");
    }
}

#[test]
fn a_weight_field_that_is_zero_on_half_the_domain_zeroes_only_that_half() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("half.h5");
    let n = 16;
    fields_file(
        &file,
        n,
        &[
            ("a", &|x, y, _| 1.0 + 0.5 * (6.0 * x).sin() * (4.0 * y).cos()),
            ("w", &|x, _, _| if x < 0.5 { 0.0 } else { 1.0 }),
        ],
    );
    let tf = |weight: bool| {
        format!(
            "fields = [{{ field = \"a\" }}, {{ field = \"w\" }}]\nchannels = [0, 0, 0, 0, 0, 0]\n[[table]]\nfield = 0\nbounds = [0.0, 2.0]\nnbins = 64\nops = \"line x0=0 y0=0.2 x1=2 y1=2\"\n{}",
            if weight { "weight_field = 1\n" } else { "" }
        )
    };
    let mut imgs = Vec::new();
    for weight in [true, false] {
        let t = dir.path().join(format!("tf{weight}.toml"));
        std::fs::write(&t, tf(weight)).unwrap();
        // Looking along -z with y up, the image's right is +x.
        let args: Vec<String> = [
            "render",
            file.to_str().unwrap(),
            "--normal=0,0,-1",
            "--north",
            "0,1,0",
            "--width",
            "1",
            "--resolution",
            "32",
            "--tf-file",
            t.to_str().unwrap(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        imgs.push(render_raw(&args, 0).1);
    }
    // Pixel column c is at x = (c + 1/2)/32; the weight's vertex values
    // blend over one cell (1/16) each side of x = 1/2.
    let (mut zero, mut same) = (0, 0);
    for r in 0..32 {
        for c in 0..32 {
            let x = (c as f64 + 0.5) / 32.0;
            for ch in 0..3 {
                let i = (r * 32 + c) * 4 + ch;
                if x < 0.5 - 1.0 / 16.0 {
                    assert_eq!(imgs[0][i], 0.0, "pixel ({r}, {c}) at x = {x}: the weight is 0 there");
                    zero += 1;
                } else if x > 0.5 + 1.0 / 16.0 {
                    assert_eq!(imgs[0][i], imgs[1][i], "pixel ({r}, {c}) at x = {x}: the weight is 1 there");
                    assert!(imgs[1][i] > 0.0);
                    same += 1;
                }
            }
        }
    }
    assert!(zero > 1000 && same > 1000, "{zero} zero and {same} unchanged samples");
}

#[test]
fn planck_and_multivariate_renders_are_the_same_for_any_rank_count() {
    let dir = tempfile::tempdir().unwrap();
    let t = dir.path().join("mv.toml");
    std::fs::write(
        &t,
        "grey_opacity = true\nfields = [{ field = \"density\", log = true }, { field = \"temperature\", log = true }]\nchannels = [0, 1, 1, 2, 0, 0]\n[[table]]\nfield = 0\nbounds = [-4.0, 2.0]\nops = \"gaussian x=-1 w=0.5 h=2\"\n[[table]]\nfield = 1\nbounds = [2.0, 8.0]\nops = \"line x0=2 y0=0 x1=8 y1=1\"\nweight_table = 0\n[[table]]\nfield = 0\nbounds = [-4.0, 2.0]\nops = \"step lo=-4 hi=2 h=3\"\n",
    )
    .unwrap();
    for tf in [
        vec!["--tf-file".to_string(), t.display().to_string()],
        vec!["--tf".to_string(), "planck T=temperature rho=density anorm=1e3".to_string()],
    ] {
        let mut args: Vec<String> = ["render", "demo", "--resolution", "48"].iter().map(|s| s.to_string()).collect();
        args.extend(tf.clone());
        // Without early termination the distribution changes rounding only.
        let full: Vec<String> = args.iter().cloned().chain(["--no-early-termination".to_string()]).collect();
        let (_, one) = render_raw(&full, 0);
        let peak = one.iter().fold(0.0f64, |m, &x| m.max(x));
        assert!(peak > 1e-4, "{tf:?}: an empty image");
        for p in [2, 3] {
            let (_, many) = render_raw(&full, p);
            let errs = max_rel_to_peak(&many, &one, 4);
            eprintln!("{tf:?} P={p}: {errs:?}");
            assert!(errs.iter().all(|&e| e < 1e-6), "{tf:?}: P={p} differs from one process by {errs:?}");
        }
        // With it (the default) each rank stops its own rays: what P ranks
        // leave out is at most P x 1e-7 per channel (plus float32 storage).
        for p in [0, 2, 3] {
            let (_, d) = render_raw(&args, p);
            let worst = d.iter().zip(&one).map(|(x, y)| (x - y).abs() - f32::EPSILON as f64 * x.abs().max(y.abs()));
            let worst = worst.fold(0.0f64, f64::max);
            eprintln!("{tf:?} P={p} with early termination: max |d| beyond float32 rounding {worst:e}");
            assert!(worst <= p.max(1) as f64 * 1e-7, "{tf:?}: P={p} with termination leaves out {worst:e}");
        }
    }
}

/// yt's four `sample_colormap` calls of `amr3_samplecmap_rgba`, as `--tf`.
const SAMPLECMAP: &str = "nbins 200; sample v=-3.2 w=0.02 alpha=0.05 cmap=plasma; sample v=-2.3 w=0.01 cmap=viridis; \
    sample v=-1.4 w=0.005 alpha=0.4 cmap=inferno col_lo=-3.0 col_hi=0.0; sample v=-0.6 w=0.02 alpha=1.0 cmap=cmyt.arbre";

#[test]
fn sample_colormap_matches_yt() {
    let name = "amr3_samplecmap_rgba";
    let Some((shape, v, p)) = seed(name) else { return };
    let Some(data) = shared_path("reference/data/amr3.h5") else { return };
    // The tables: matplotlib's LUT entry, no interpolation, then a Gaussian.
    let tf = brickcast::transfer::parse_spec(SAMPLECMAP, (-4.5, 0.5), false).unwrap();
    let by_name = &p["transfer_function"]["tables_by_name"];
    for (c, k) in ["red", "green", "blue", "alpha"].iter().enumerate() {
        let want: Vec<f64> = by_name[k].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let err = tf.tables[c].iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err < 1e-14, "table {k} differs from yt's by {err:e}");
    }
    let mut args = vec!["render".to_string(), data.display().to_string()];
    args.extend(old_camera_args(shape[0]));
    args.extend(["--log", "--bounds=-4.5,0.5", "--tf", SAMPLECMAP].iter().map(|s| s.to_string()));
    let (_, got) = render_raw(&args, 0);
    // Measured: 2.5e-7 to 4.0e-7 of each channel's peak (float32 copies).
    assert_close(name, &got, &old_standard(&shape, &v), &[0, 1, 2], 1e-6);
}

fn check_lit_seed(name: &str, extra: &[&str], tol: f64) {
    let Some((shape, v, p)) = seed(name) else { return };
    let Some(data) = shared_path("reference/data/amr3.h5") else { return };
    let dir = tempfile::tempdir().unwrap();
    let tf = dir.path().join("tf.json");
    std::fs::write(&tf, serde_json::to_string(&p["transfer_function"]).unwrap()).unwrap();
    let mut args = vec!["render".to_string(), data.display().to_string()];
    args.extend(old_camera_args(shape[0]));
    args.extend([
        "--log".to_string(),
        "--tf".to_string(),
        format!("table file={}", tf.display()),
        "--yt-light".to_string(),
    ]);
    args.extend(extra.iter().map(|s| s.to_string()));
    let (_, got) = render_raw(&args, 0);
    // R, G, B: yt leaves a grey lit image's alpha at 0 (ours is 1 - T).
    assert_close(name, &got, &old_standard(&shape, &v), &[0, 1, 2], tol);
}

#[test]
fn lighting_matches_yt_in_its_compatible_mode() {
    // Measured: 5.4e-8 to 8.9e-8 of each channel's peak.
    check_lit_seed("amr3_light_rgba", &["--light-dir", "0.6,0.3,-0.7", "--light-rgb", "1,0.6,0.3"], 5e-7);
    // Grey, yt's default light (1, 1, 1): measured 5.8e-7 to 7.3e-7.
    check_lit_seed("amr3_lightgrey_rgba", &["--grey-opacity"], 2e-6);
}

/// A Gaussian blob at the centre of a uniform 32^3 grid, or the same field
/// in two grid patches (x < 1/2 and x > 1/2) at the same level.
fn blob_file(path: &Path, split: bool) {
    let f = |x: f64, y: f64, z: f64| 1e-3 + (-((x - 0.5).powi(2) + (y - 0.5).powi(2) + (z - 0.5).powi(2)) / 0.02).exp();
    let n = 32;
    if !split {
        return uniform_file(path, n, &f);
    }
    let half = |lo: f64| {
        (
            0i64,
            [lo, 0.0, 0.0],
            [lo + 0.5, 1.0, 1.0],
            [n / 2, n, n],
            sample_grid([lo, 0.0, 0.0], [lo + 0.5, 1.0, 1.0], [n / 2, n, n], &f),
        )
    };
    write_grid_file(path, [n as i64; 3], &[half(0.0), half(0.5)]);
}

fn lit_args(file: &Path, extra: &[&str]) -> Vec<String> {
    // Width 0.97: no pixel's ray runs exactly along a cell face, where the
    // trilinear gradient's normal component steps (left and right rays
    // would then fall into cells on different sides of their faces).
    let mut a: Vec<String> = [
        "render",
        file.to_str().unwrap(),
        "--normal=0,0,-1",
        "--north",
        "0,1,0",
        "--width",
        "0.97",
        "--resolution",
        "48",
        "--linear",
        "--bounds",
        "0,1.2",
        "--tf",
        "layers n=6 w=0.004 cmap=gray alpha=1/1/1/1/1/1",
        "--light",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

#[test]
fn the_light_brightens_the_side_of_a_blob_it_comes_from() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("blob.h5");
    blob_file(&file, false);
    // Light from the right (0, 0, 1 in the camera frame up/viewer/right),
    // then from the left. Image column c is at x = 0.015 + 0.97 (c + 1/2)/48.
    let side = |img: &[f64]| {
        let (mut l, mut r) = (0.0, 0.0);
        for row in 0..48 {
            for c in 0..48 {
                let v: f64 = img[(row * 48 + c) * 4..(row * 48 + c) * 4 + 3].iter().sum();
                if c < 24 {
                    l += v
                } else {
                    r += v
                }
            }
        }
        (l, r)
    };
    let (_, right) = render_raw(&lit_args(&file, &["--light-dir", "0,0,1"]), 0);
    let (_, left) = render_raw(&lit_args(&file, &["--light-dir=0,0,-1"]), 0);
    let (rl, rr) = side(&right);
    let (ll, lr) = side(&left);
    eprintln!("light from the right: left {rl}, right {rr}; from the left: left {ll}, right {lr}");
    assert!(rr > 1.1 * rl, "lit from the right, the right half must be brighter: {rl} vs {rr}");
    assert!(ll > 1.1 * lr, "lit from the left, the left half must be brighter: {ll} vs {lr}");
    // Mirror symmetry of the blob: one is the other flipped left-right.
    for row in 0..48 {
        for c in 0..48 {
            for ch in 0..3 {
                let a = right[(row * 48 + c) * 4 + ch];
                let b = left[(row * 48 + 47 - c) * 4 + ch];
                assert!((a - b).abs() <= 1e-5 * a.abs().max(1e-3), "({row}, {c}) ch {ch}: {a} vs mirrored {b}");
            }
        }
    }
    // A light of strength 0 is no light: the unlit image (1e-6 of the peak).
    let (_, dark) = render_raw(&lit_args(&file, &["--light-rgb", "0,0,0"]), 0);
    let mut unlit_args = lit_args(&file, &[]);
    unlit_args.retain(|a| a != "--light");
    let (_, unlit) = render_raw(&unlit_args, 0);
    let errs = max_rel_to_peak(&dark, &unlit, 4);
    assert!(errs.iter().all(|&e| e < 1e-6), "a zero light changed the image: {errs:?}");
    // And the lit image is not the unlit one.
    let errs = max_rel_to_peak(&right, &unlit, 4);
    assert!(errs[0] > 1e-2, "the light had no visible effect: {errs:?}");
}

#[test]
fn lit_images_have_no_seam_at_grid_faces_and_are_the_same_for_any_rank_count() {
    let dir = tempfile::tempdir().unwrap();
    let (one, two) = (dir.path().join("one.h5"), dir.path().join("two.h5"));
    blob_file(&one, false);
    blob_file(&two, true);
    let (_, a) = render_raw(&lit_args(&one, &[]), 0);
    let (_, b) = render_raw(&lit_args(&two, &[]), 0);
    // Ghost zones: the same vertex values, so the same gradient on both
    // sides of the face between the two grids.
    let errs = max_rel_to_peak(&b, &a, 4);
    eprintln!("two grids vs one, ghost zones: {errs:?}");
    assert!(errs.iter().all(|&e| e < 1e-6), "a seam at the grid face: {errs:?}");
    // Without ghost zones each grid extrapolates its own faces: the seam
    // shows (so the comparison above can fail).
    let (_, an) = render_raw(&lit_args(&one, &["--no-ghost"]), 0);
    let (_, bn) = render_raw(&lit_args(&two, &["--no-ghost"]), 0);
    let errs = max_rel_to_peak(&bn, &an, 4);
    assert!(errs[0] > 1e-4, "--no-ghost should show the grid face: {errs:?}");
    // Lit renders for P = 3, plane-parallel and perspective (the light moves with the camera).
    for extra in [vec![], vec!["--lens", "perspective", "--position", "0.5,0.5,2.2", "--fov", "30"]] {
        let args = lit_args(&two, &extra);
        let (_, p1) = render_raw(&args, 0);
        let (_, p3) = render_raw(&args, 3);
        let errs = max_rel_to_peak(&p3, &p1, 4);
        assert!(errs.iter().all(|&e| e < 1e-6), "{extra:?}: P = 3 differs by {errs:?}");
    }
}

fn csv_bins(p: &Path) -> Vec<(f64, f64, f64)> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            (v[0], v[1], v[2])
        })
        .collect()
}

#[test]
fn the_helper_histograms_the_finest_data_once_for_any_rank_count() {
    let Some(u) = shared_path("reference/data/u128.h5") else { return };
    let Some(enzo) = shared_path(ENZO) else { return };
    let dir = tempfile::tempdir().unwrap();
    // u128, counted: every one of the 128^3 cells, in range.
    let csv = dir.path().join("u.csv");
    let png = dir.path().join("u.png");
    let out = output_bounded(
        brickcast_cmd(
            0,
            &[
                "tf",
                u.to_str().unwrap(),
                "--weight",
                "count",
                "--csv",
                csv.to_str().unwrap(),
                "-o",
                png.to_str().unwrap(),
            ],
        ),
        300.0,
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bins = csv_bins(&csv);
    assert_eq!(bins.len(), 128);
    assert_eq!(bins.iter().map(|b| b.2).sum::<f64>(), 128f64.powi(3));
    assert!(stdout.contains("0e0 below, 0e0 above, 0e0 without a value"), "{stdout}");
    assert!(stdout.contains("recommended: --log --bounds"), "{stdout}");
    // The plot: a 900 x 540 PNG with the histogram's grey bars and the four curves.
    let img = image::open(&png).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (900, 540));
    let has = |c: [u8; 3]| img.pixels().any(|p| p.0 == c);
    for (c, what) in [([190, 190, 190], "bars"), ([220, 30, 30], "R"), ([20, 160, 40], "G"), ([30, 60, 220], "B")] {
        assert!(has(c), "the plot has no {what}");
    }
    // Enzo, by volume: the finest cells tile the unit domain once, so the
    // weights sum to 1; P = 1 and 3 give the same bins.
    let mut runs = Vec::new();
    for p in [0, 3] {
        let csv = dir.path().join(format!("e{p}.csv"));
        let run = run_bounded(
            brickcast_cmd(
                p,
                &["tf", enzo.to_str().unwrap(), "--field", "Density", "--csv", csv.to_str().unwrap(), "-q"],
            ),
            120.0,
        );
        assert_eq!(run.code, Some(0), "{}", run.stderr);
        runs.push(csv_bins(&csv));
    }
    let total: f64 = runs[0].iter().map(|b| b.2).sum();
    assert!((total - 1.0).abs() < 1e-12, "the finest cells' volumes sum to {total}");
    for (a, b) in runs[0].iter().zip(&runs[1]) {
        assert!((a.2 - b.2).abs() <= 1e-14, "P = 3 bin {a:?} vs {b:?}");
        assert_eq!((a.0, a.1), (b.0, b.1));
    }
}

#[test]
fn render_tf_plot_is_written_beside_an_unchanged_render() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, plot) = (dir.path().join("a.npy"), dir.path().join("b.npy"), dir.path().join("tf.png"));
    let base = ["render", "demo", "--resolution", "32", "-q"];
    let r1 = run_bounded(brickcast_cmd(0, &[&base[..], &["--raw", a.to_str().unwrap()]].concat()), 120.0);
    let r2 = run_bounded(
        brickcast_cmd(0, &[&base[..], &["--raw", b.to_str().unwrap(), "--tf-plot", plot.to_str().unwrap()]].concat()),
        120.0,
    );
    assert_eq!((r1.code, r2.code), (Some(0), Some(0)), "{} {}", r1.stderr, r2.stderr);
    assert!(std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(), "--tf-plot changed the render");
    assert_eq!(image::open(&plot).unwrap().to_rgb8().dimensions(), (900, 540));
}

/// A projection's raw image (rows, cols) with the CLI.
fn project_raw(args: &[&str], ranks: usize) -> (Vec<usize>, Vec<f64>) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("p.npy");
    let mut a: Vec<&str> = vec!["project"];
    a.extend_from_slice(args);
    a.extend(["--raw", out.to_str().unwrap(), "-q"]);
    let run = run_bounded(brickcast_cmd(ranks, &a), 120.0);
    assert_eq!(run.code, Some(0), "brickcast {}: {}", a.join(" "), run.stderr);
    read_npy(&out)
}

#[test]
fn max_and_min_projections_are_the_extremes_along_each_ray() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("f.h5");
    let n = 16;
    // Values exact in float32: whole numbers from a hash of the cell.
    let val = |i: usize, j: usize, k: usize| ((i * 7 + j * 13 + k * 29 + i * j * k) % 97) as f64 + 1.0;
    let mut v = Vec::new();
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                v.push(val(i, j, k));
            }
        }
    }
    write_grid_file(&file, [n as i64; 3], &[(0, [0.0; 3], [1.0; 3], [n; 3], v)]);
    let f = file.to_str().unwrap();
    // Along -z with y up: column c is x cell c, row r is y cell n-1-r;
    // one ray per cell column.
    let view = ["--normal=0,0,-1", "--north", "0,1,0", "--width", "1", "--resolution", "16"];
    for (method, pick) in [("max", true), ("min", false)] {
        let args: Vec<&str> = [&[f][..], &view[..], &["--method", method]].concat();
        let (shape, img) = project_raw(&args, 0);
        assert_eq!(shape, vec![n, n]);
        for r in 0..n {
            for c in 0..n {
                let col = (0..n).map(|k| val(c, n - 1 - r, k));
                let want = if pick { col.fold(f64::MIN, f64::max) } else { col.fold(f64::MAX, f64::min) };
                assert_eq!(img[r * n + c], want, "{method} at ({r}, {c})");
            }
        }
        let (_, p3) = project_raw(&args, 3);
        assert_eq!(p3, img, "{method}: P = 3 differs");
    }
}

#[test]
fn interpolated_projections_integrate_the_trilinear_field() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("lin.h5");
    let n = 16;
    // A linear field: its vertex means are exact inside the domain, and the
    // trilinear interpolant is the field itself.
    let (a, b, c) = (2.0, 3.0, -1.5);
    uniform_file(&file, n, &|x, _, z| a + b * x + c * z);
    let f = file.to_str().unwrap();
    // 24 columns over the middle half in x (rays off the cell centres) and
    // depth 0.5 in z about the middle: no domain face is sampled.
    let view = [
        "--normal=0,0,-1",
        "--north",
        "0,1,0",
        "--center",
        "0.5,0.5,0.5",
        "--width",
        "0.5",
        "--depth",
        "0.5",
        "--resolution",
        "24",
    ];
    let (_, interp) = project_raw(&[&[f][..], &view[..], &["--interpolate"]].concat(), 0);
    let (_, cells) = project_raw(&[&[f][..], &view[..]].concat(), 0);
    let mut cell_err = 0.0f64;
    for r in 0..24 {
        for col in 0..24 {
            let x = 0.25 + 0.5 * (col as f64 + 0.5) / 24.0;
            // The integral over z in [0.25, 0.75] of a + b x + c z.
            let want = 0.5 * (a + b * x) + c * (0.75f64.powi(2) - 0.25f64.powi(2)) / 2.0;
            let got = interp[r * 24 + col];
            assert!((got - want).abs() < 2e-6 * want.abs(), "({r}, {col}): {got} vs {want}");
            cell_err = cell_err.max((cells[r * 24 + col] - want).abs());
        }
    }
    // The piecewise-constant cells miss the slope within a cell.
    assert!(cell_err > 0.01, "the cell integral should differ from the interpolated one: {cell_err}");
}

#[test]
fn exr_png_text_and_the_metadata_sidecar_record_the_run_and_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let args = [
        "render",
        "demo",
        "--resolution",
        "40x32",
        "--lens",
        "perspective",
        "--fov",
        "40",
        "-o",
        &p("a.png"),
        "--raw",
        &p("a.npy"),
        "--exr",
        &p("a.exr"),
        "--metadata",
        &p("a.json"),
        "-q",
    ];
    let run = run_bounded(brickcast_cmd(2, &args), 120.0);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    // EXR: float RGBA equal to the raw array, bit for bit.
    let (shape, raw) = read_npy(Path::new(&p("a.npy")));
    assert_eq!(shape, vec![32, 40, 4]);
    let exr = exr::prelude::read_first_rgba_layer_from_file(
        p("a.exr"),
        |res, _| vec![[0f32; 4]; res.width() * res.height()],
        |px: &mut Vec<[f32; 4]>, pos, (r, g, b, a): (f32, f32, f32, f32)| px[pos.y() * 40 + pos.x()] = [r, g, b, a],
    )
    .unwrap();
    let got: Vec<f64> = exr.layer_data.channel_data.pixels.iter().flatten().map(|&v| v as f64).collect();
    assert_eq!(got, raw, "the EXR differs from --raw");
    // The sidecar and the PNG's text chunk hold the same record.
    let side: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("a.json")).unwrap()).unwrap();
    let text = brickcast::output::metadata::read_png_text(Path::new(&p("a.png"))).unwrap();
    let chunk = text.iter().find(|(k, _)| k == "brickcast").expect("a brickcast tEXt chunk");
    let png_rec: serde_json::Value = serde_json::from_str(&chunk.1).unwrap();
    assert!(text.iter().any(|(k, v)| k == "Software" && v.starts_with("brickcast ")));
    for rec in [&side, &png_rec] {
        assert_eq!(rec["ranks"], 2);
        assert_eq!(rec["dataset"], "demo");
        assert_eq!(rec["field"], "density");
        assert_eq!(rec["command"], "render");
        assert!(rec["threads_per_rank"].as_u64().unwrap() >= 1);
        assert!(rec["git_revision"].as_str().unwrap().len() >= 7);
        assert!(rec["timings_s"]["render"].as_f64().unwrap() > 0.0);
        assert!(rec["scene"].as_str().unwrap().contains("lens = \"perspective\""));
    }
    assert_eq!(side["scene"], png_rec["scene"]);
    // The PNG still decodes.
    assert_eq!(image::open(p("a.png")).unwrap().to_rgb8().dimensions(), (40, 32));
    // --scene SIDECAR.json reproduces the render (new outputs given).
    let again = [
        "render",
        "--scene",
        &p("a.json"),
        "-o",
        &p("b.png"),
        "--raw",
        &p("b.npy"),
        "--exr",
        &p("b.exr"),
        "--metadata",
        &p("b.json"),
        "-q",
    ];
    let run = run_bounded(brickcast_cmd(0, &again), 120.0);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let (_, b) = read_npy(Path::new(&p("b.npy")));
    let errs = max_rel_to_peak(&b, &raw, 4);
    assert!(errs.iter().all(|&e| e < 1e-6), "the sidecar's scene rendered differently: {errs:?}");
}

#[test]
fn a_fits_projection_reads_back_as_the_raw_array_with_its_header() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let args = [
        "project",
        "demo",
        "--resolution",
        "24x16",
        "--method",
        "max",
        "--raw",
        &p("a.npy"),
        "--fits",
        &p("a.fits"),
        "-q",
    ];
    let run = run_bounded(brickcast_cmd(0, &args), 120.0);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let (shape, raw) = read_npy(Path::new(&p("a.npy")));
    assert_eq!(shape, vec![16, 24]);
    let mut f = fitsio::FitsFile::open(p("a.fits")).unwrap();
    let hdu = f.primary_hdu().unwrap();
    let data: Vec<f64> = hdu.read_image(&mut f).unwrap();
    assert_eq!(data.len(), 16 * 24);
    // FITS row 1 is the bottom: the raw array's last row.
    for r in 0..16 {
        for c in 0..24 {
            assert_eq!(data[(15 - r) * 24 + c] as f32 as f64, raw[r * 24 + c], "({r}, {c})");
        }
    }
    let mut key = |k: &str| -> String { hdu.read_key::<String>(&mut f, k).unwrap() };
    assert_eq!(key("FIELD"), "density");
    assert_eq!(key("METHOD"), "max");
    assert_eq!(key("ORIGIN"), "brickcast");
    let mut num = |k: &str| -> f64 { hdu.read_key::<f64>(&mut f, k).unwrap() };
    let n = 1.0 / 3f64.sqrt();
    for (k, v) in [("NORMALX", n), ("NORMALY", n), ("NORMALZ", n)] {
        let got = num(k);
        assert!((got - v).abs() < 1e-12, "{k} = {got}");
    }
    assert!(num("WIDTHX") > 0.0 && num("DEPTH") > 0.0 && num("CDELT1") > 0.0);
}

#[test]
fn the_projection_transfer_function_integrates_each_channel_s_field() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let view = ["--resolution", "32", "--normal", "1,0.6,0.3", "--samples-per-cell", "5"];
    // Render with R = density, B = temperature; project each with the
    // trilinear interpolant at the same samples.
    let (rp, pp, r3p) = (p("r.npy"), p("p.npy"), p("r3.npy"));
    let r =
        [&["render", "demo", "--tf", "projection R=density B=temperature", "--raw", &rp, "-q"][..], &view[..]].concat();
    let run = run_bounded(brickcast_cmd(0, &r), 120.0);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let (_, rgba) = read_npy(Path::new(&rp));
    for (ch, field) in [(0, "density"), (2, "temperature")] {
        let pr = [&["project", "demo", "--field", field, "--interpolate", "--raw", &pp, "-q"][..], &view[..]].concat();
        let run = run_bounded(brickcast_cmd(0, &pr), 120.0);
        assert_eq!(run.code, Some(0), "{}", run.stderr);
        let (_, proj) = read_npy(Path::new(&pp));
        let got: Vec<f64> = rgba.iter().skip(ch).step_by(4).copied().collect();
        let errs = max_rel_to_peak(&got, &proj, 1);
        eprintln!("channel {ch} ({field}) vs its projection: {errs:?}");
        assert!(errs[0] < 1e-6, "channel {ch}: {errs:?}");
        assert!(proj.iter().any(|&v| v > 0.0));
    }
    // The unnamed channel stays dark.
    assert!(rgba.iter().skip(1).step_by(4).all(|&g| g == 0.0));
    // Under MPI the channels add over ranks (no absorption): P = 3 equals P = 1.
    let run = run_bounded(brickcast_cmd(3, &[&r[..4], &["--raw", &r3p], &r[6..]].concat()), 120.0);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let (_, r3) = read_npy(Path::new(&r3p));
    let errs = max_rel_to_peak(&r3, &rgba, 4);
    assert!(errs.iter().all(|&e| e < 1e-6), "P = 3: {errs:?}");
}

#[test]
fn a_projection_colorbar_shows_the_colormap_on_the_png_only() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let (w, h) = (320usize, 240usize);
    for (png, raw, bar) in [("a.png", "a.npy", false), ("b.png", "b.npy", true)] {
        let mut args = vec!["project", "demo", "--resolution", "320x240", "--cmap", "viridis"];
        let (pp, rp) = (p(png), p(raw));
        args.extend(["-o", pp.as_str(), "--raw", rp.as_str(), "-q"]);
        if bar {
            args.push("--colorbar");
        }
        let run = run_bounded(
            brickcast_cmd(
                0,
                &args.iter().map(|s| s.to_string()).collect::<Vec<_>>().iter().map(String::as_str).collect::<Vec<_>>(),
            ),
            120.0,
        );
        assert_eq!(run.code, Some(0), "{}", run.stderr);
    }
    assert!(std::fs::read(p("a.npy")).unwrap() == std::fs::read(p("b.npy")).unwrap(), "--colorbar changed --raw");
    let a = image::open(p("a.png")).unwrap().to_rgb8();
    let b = image::open(p("b.png")).unwrap().to_rgb8();
    // The bar: w/40 = 8 px wide, left of 9 label characters, 60% of the height.
    let x1 = w - 6 - 9 * 8;
    let x0 = x1 - w / 40;
    let (bar_h, y0) = (h * 6 / 10, (h - h * 6 / 10) / 2);
    let mut changed = 0;
    for (x, y, pa) in a.enumerate_pixels() {
        if pa != b.get_pixel(x, y) {
            changed += 1;
            let (x, y) = (x as usize, y as usize);
            assert!(x + 1 >= x0 || (y + 14 >= y0 && y < y0), "({x}, {y}) changed outside the bar and its title");
        }
    }
    assert!(changed > 500, "the colorbar is drawn: {changed} pixels");
    // Its column is the colormap, bottom to top.
    let cmap = brickcast::transfer::Colormap::by_name("viridis").unwrap();
    for k in [0.1, 0.5, 0.9] {
        let y = y0 + ((1.0 - k) * bar_h as f64) as usize;
        let t = 1.0 - (y - y0) as f64 / bar_h as f64 - 0.5 / bar_h as f64;
        let want = cmap.rgb(t);
        let got = b.get_pixel(((x0 + x1) / 2) as u32, y as u32).0;
        for c in 0..3 {
            assert!((got[c] as f64 / 255.0 - want[c]).abs() <= 1.5 / 255.0, "t = {t}: {got:?} vs {want:?}");
        }
    }
}

#[test]
fn colormap_operations_place_colours_on_a_linear_or_log_scale() {
    use brickcast::transfer::{parse_spec, Colormap};
    let cmap = Colormap::by_name("viridis").unwrap();
    // A linearly rendered field over [1, 100]: v = 10 is 9/99 of the way
    // linearly, and half way in decades.
    let at_peak = |spec: &str| {
        let tf = parse_spec(spec, (1.0, 100.0), false).unwrap();
        let i = tf.x().iter().position(|&x| (x - 10.0).abs() < 1e-9).expect("a bin at 10");
        [tf.tables[0][i], tf.tables[1][i], tf.tables[2][i]]
    };
    let lin = at_peak("nbins 100; sample v=10 w=0.5 cmap=viridis");
    let log = at_peak("nbins 100; sample v=10 w=0.5 cmap=viridis cscale=log");
    assert_eq!(lin, cmap.rgb(9.0 / 99.0));
    assert_eq!(log, cmap.rgb(0.5));
    // Layers: the colours of n layers step evenly in decades.
    let tf =
        parse_spec("nbins 1000; layers n=3 mi=1.5 ma=60 w=1 cmap=viridis cscale=log alpha=1/1/1", (1.0, 100.0), false)
            .unwrap();
    for v in [1.5f64, (1.5f64 + 60.0) / 2.0, 60.0] {
        let i = tf.x().iter().enumerate().min_by(|a, b| (a.1 - v).abs().total_cmp(&(b.1 - v).abs())).unwrap().0;
        let want = cmap.rgb(v.log10() / 2.0);
        assert!(
            (0..3).all(|c| (tf.tables[c][i] - want[c]).abs() < 0.02),
            "layer at {v}: {:?} vs {want:?}",
            [tf.tables[0][i], tf.tables[1][i], tf.tables[2][i]]
        );
    }
    // A log colour scale needs positive colour bounds.
    let e = parse_spec("sample v=0.5 w=0.1 cscale=log", (-1.0, 1.0), false).unwrap_err().to_string();
    assert!(e.contains("cscale=log in 'sample v=0.5 w=0.1 cscale=log' needs a colour range of positive values"), "{e}");
}

#[test]
fn projection_modes_and_multivariate_functions_come_from_scene_files_and_tf_too() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    // A projection scene ([project] method/interpolate) equals its flags.
    let scene = format!(
        "[data]\ndataset = \"demo\"\n[camera]\nresolution = [40, 30]\nnormal = [1.0, 0.5, 0.2]\n[project]\nmethod = \"max\"\ninterpolate = true\n[output]\nraw = \"{}\"\n",
        p("s.npy")
    );
    std::fs::write(p("p.toml"), scene).unwrap();
    let (sp, cp) = (p("p.toml"), p("c.npy"));
    let run = run_bounded(brickcast_cmd(0, &["project", "--scene", &sp, "-q"]), 120.0);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let flags = [
        "project",
        "demo",
        "--resolution",
        "40x30",
        "--normal",
        "1,0.5,0.2",
        "--method",
        "max",
        "--interpolate",
        "--raw",
        &cp,
        "-q",
    ];
    let run = run_bounded(brickcast_cmd(0, &flags), 120.0);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    assert!(
        std::fs::read(p("s.npy")).unwrap() == std::fs::read(&cp).unwrap(),
        "the scene's projection differs from the flags'"
    );
    // A multivariate function by --tf-file, by --tf "multivariate file=", and
    // from a render scene's tf_file: the same bits, and the closed form. On
    // a constant 8^3 grid viewed along z, emission = absorption = 3 (a
    // constant table) in every channel, each ray takes 8 x 5 samples of
    // ds = 1/40: v = 1 - (1 - 3/40)^40 in R, G and B.
    let u = p("const.h5");
    uniform_file(std::path::Path::new(&u), 8, &|_, _, _| 2.0);
    let mv = p("mv.toml");
    std::fs::write(&mv, "fields = [{ field = \"density\", log = true }]\n[[table]]\nfield = 0\nbounds = [-4.0, 2.0]\nnbins = 2\ny = [3.0, 3.0]\n").unwrap();
    let view = ["--normal", "0,0,1", "--north", "0,1,0", "--center", "0.5,0.5,0.5", "--width", "1", "--depth", "2"];
    let raw = |args: &[&str], out: &str| {
        let run = run_bounded(
            brickcast_cmd(0, &[&["render", &u, "--resolution", "8", "-q", "--raw", out][..], &view, args].concat()),
            120.0,
        );
        assert_eq!(run.code, Some(0), "{}", run.stderr);
        std::fs::read(out).unwrap()
    };
    let a = raw(&["--tf-file", &mv], &p("a.npy"));
    let b = raw(&["--tf", &format!("multivariate file={mv}")], &p("b.npy"));
    std::fs::write(p("r.toml"), format!("[render]\ntf_file = \"{mv}\"\n")).unwrap();
    let rs = p("r.toml");
    let c = raw(&["--scene", &rs], &p("c2.npy"));
    assert!(a == b && a == c, "the three ways to give a multivariate function differ");
    let (shape, v) = read_npy(std::path::Path::new(&p("a.npy")));
    assert_eq!(shape, [8, 8, 4]);
    let want = 1.0 - (1.0 - 3.0f64 / 40.0).powi(40);
    for (i, x) in v.iter().enumerate().filter(|(i, _)| i % 4 < 3) {
        assert!((x - want).abs() <= 1e-6, "value {i}: {x}, the closed form {want}");
    }
}

#[test]
fn projections_record_their_metadata_and_round_trip_through_the_sidecar() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let (png, raw, side, raw2) = (p("a.png"), p("a.npy"), p("a.json"), p("b.npy"));
    let args = [
        "project",
        "demo",
        "--resolution",
        "30x20",
        "--method",
        "max",
        "--tile-size",
        "16",
        "-o",
        &png,
        "--raw",
        &raw,
        "--metadata",
        &side,
        "-q",
    ];
    let run = run_bounded(brickcast_cmd(0, &args), 120.0);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let rec: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&side).unwrap()).unwrap();
    assert_eq!(rec["command"], "project");
    assert!(rec["scene"].as_str().unwrap().contains("method = \"max\""), "{rec}");
    let text = brickcast::output::metadata::read_png_text(Path::new(&png)).unwrap();
    assert!(text.iter().any(|(k, v)| k == "brickcast" && v.contains("\"command\":\"project\"")));
    // Tiled (16^2 tiles) PNG with its text chunk still decodes whole.
    assert_eq!(image::open(&png).unwrap().to_rgb8().dimensions(), (30, 20));
    let again = ["project", "--scene", &side, "-o", &p("b.png"), "--raw", &raw2, "--metadata", &p("b.json"), "-q"];
    let run = run_bounded(brickcast_cmd(0, &again), 120.0);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    assert!(std::fs::read(&raw).unwrap() == std::fs::read(&raw2).unwrap(), "the sidecar's projection differs");
    // The sidecar read as a scene is an input: no output may replace it.
    let before = std::fs::read(&side).unwrap();
    let clash = ["project", "--scene", &side, "--raw", &p("c.npy"), "--metadata", &side, "-q"];
    let run = run_bounded(brickcast_cmd(0, &clash), 120.0);
    assert!(run.failed_cleanly(), "{}", run.stderr);
    assert!(std::fs::read(&side).unwrap() == before, "the scene file was replaced");
}

#[test]
fn a_field_list_feeds_the_transfer_functions_of_several_fields() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let raw = |args: &[&str], out: &str| {
        let run = run_bounded(
            brickcast_cmd(0, &[&["render", "demo", "--resolution", "24", "-q", "--raw", out][..], args].concat()),
            120.0,
        );
        assert_eq!(run.code, Some(0), "{}", run.stderr);
        std::fs::read(out).unwrap()
    };
    let a = raw(&["--tf", "planck", "--field", "temperature,density"], &p("a.npy"));
    let b = raw(&["--tf", "planck T=temperature rho=density"], &p("b.npy"));
    assert!(a == b, "--field T,RHO must name the Planck fields");
    let c = raw(&["--tf", "projection", "--field", "density,temperature"], &p("c.npy"));
    let d = raw(&["--tf", "projection R=density G=temperature"], &p("d.npy"));
    assert!(c == d, "--field A,B must fill R and G");
    // Where one field is meant, a list is refused with the reason.
    let run =
        run_bounded(brickcast_cmd(0, &["project", "demo", "--field", "density,temperature", "-o", &p("x.png")]), 60.0);
    assert!(run.failed_cleanly(), "{}", run.stderr);
    assert!(run.stderr.contains("--field density,temperature: a projection takes one field"), "{}", run.stderr);
    let run =
        run_bounded(brickcast_cmd(0, &["render", "demo", "--field", "density,temperature", "-o", &p("y.png")]), 60.0);
    assert!(run.stderr.contains("this transfer function takes one field"), "{}", run.stderr);
    let run = run_bounded(
        brickcast_cmd(0, &["render", "demo", "--field", "density,nosuch", "--tf", "planck", "-o", &p("z.png")]),
        60.0,
    );
    assert!(run.failed_cleanly() && run.stderr.contains("nosuch"), "{}", run.stderr);
}
