//! Shared helpers of the integration tests: where the shared data is, how a
//! test skips (loudly) when it is absent, npy reading and image comparison.

use brickcast::comm::SingleComm;
use brickcast::image::RgbaImage;
use brickcast::pipeline::{self, CameraSettings, DataSettings, RenderSettings};
use brickcast::raycast::PathUnit;
use brickcast::volume::Scaling;
use glam::DVec3;
use std::path::PathBuf;

/// `../shared` beside the checkout (or `$BRICKCAST_SHARED`).
pub fn shared() -> PathBuf {
    std::env::var_os("BRICKCAST_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared"))
}

/// A path under the shared folder, or `None` after printing why the test is skipped.
pub fn shared_path(rel: &str) -> Option<PathBuf> {
    let p = shared().join(rel);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("SKIPPED: {} is absent (set BRICKCAST_SHARED to the shared folder)", p.display());
        None
    }
}

#[macro_export]
macro_rules! require {
    ($rel:expr) => {
        match $crate::common::shared_path($rel) {
            Some(p) => p,
            None => return,
        }
    };
}

pub fn read_npy(p: &std::path::Path) -> (Vec<usize>, Vec<f64>) {
    let a: ndarray::ArrayD<f32> = ndarray_npy::read_npy(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    (a.shape().to_vec(), a.iter().map(|&x| x as f64).collect())
}

pub fn read_json(p: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

pub fn data_settings(dataset: &str) -> DataSettings {
    DataSettings {
        dataset: dataset.to_string(),
        field: None,
        max_level: None,
        ghost_zones: true,
        brick_size: 32,
        format: None,
    }
}

pub fn camera(normal: DVec3, north: DVec3, width: (f64, f64), depth: f64, nx: usize, ny: usize) -> CameraSettings {
    CameraSettings {
        center: Some(DVec3::splat(0.5)),
        normal,
        north,
        width: Some(width),
        depth: Some(depth),
        resolution: (nx, ny),
    }
}

pub fn project_settings(dataset: &str, cam: CameraSettings) -> brickcast::pipeline::ProjectSettings {
    brickcast::pipeline::ProjectSettings {
        data: data_settings(dataset),
        camera: cam,
        weight: None,
        output: None,
        raw: None,
        cmap: "viridis".into(),
    }
}

pub fn render_settings(dataset: &str, cam: CameraSettings) -> RenderSettings {
    RenderSettings {
        data: data_settings(dataset),
        camera: cam,
        scaling: Some(Scaling::Log10),
        bounds: None,
        tf: None,
        grey_opacity: false,
        samples_per_cell: 5,
        path_unit: PathUnit::Code,
        output: None,
        raw: None,
        sigma_clip: None,
        png16: false,
        composite: brickcast::composite::Strategy::BinarySwap,
        tile_size: 2048,
    }
}

pub fn render(s: &RenderSettings) -> RgbaImage {
    pipeline::render(&SingleComm, s).expect("render").image.expect("rank 0 image")
}

/// Per-channel comparison: the largest |a - b| relative to the channel's
/// largest value in `b`, over all pixels.
pub fn max_rel_to_peak(a: &[f64], b: &[f64], channels: usize) -> Vec<f64> {
    (0..channels)
        .map(|c| {
            let peak = b.iter().skip(c).step_by(channels).fold(0.0f64, |m, &v| m.max(v.abs()));
            let err = a.iter().zip(b).skip(c).step_by(channels).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
            if peak > 0.0 {
                err / peak
            } else {
                err
            }
        })
        .collect()
}

/// Write a `ytpeer-grids-v1` file: grids as (level, left, right, dims, values x-fastest).
pub fn write_grid_file(
    path: &std::path::Path,
    root_dims: [i64; 3],
    grids: &[(i64, [f64; 3], [f64; 3], [usize; 3], Vec<f64>)],
) {
    brickcast::data::h5util::disable_file_locking();
    let f = hdf5::File::create(path).unwrap();
    let s = |v: &str| v.parse::<hdf5::types::VarLenUnicode>().unwrap();
    f.new_attr::<hdf5::types::VarLenUnicode>().create("format").unwrap().write_scalar(&s("ytpeer-grids-v1")).unwrap();
    f.new_attr::<hdf5::types::VarLenUnicode>().create("array_order").unwrap().write_scalar(&s("zyx")).unwrap();
    f.new_attr::<hdf5::types::VarLenUnicode>().create("field_name").unwrap().write_scalar(&s("density")).unwrap();
    f.new_attr::<f64>().shape(3).create("domain_left_edge").unwrap().write(&[0.0, 0.0, 0.0]).unwrap();
    f.new_attr::<f64>().shape(3).create("domain_right_edge").unwrap().write(&[1.0, 1.0, 1.0]).unwrap();
    f.new_attr::<i64>().shape(3).create("domain_dimensions").unwrap().write(&root_dims).unwrap();
    f.new_attr::<i64>().create("refine_by").unwrap().write_scalar(&2i64).unwrap();
    f.new_attr::<i64>().create("num_grids").unwrap().write_scalar(&(grids.len() as i64)).unwrap();
    let g = f.create_group("grids").unwrap();
    for (i, (level, le, re, dims, vals)) in grids.iter().enumerate() {
        let gg = g.create_group(&format!("grid_{i:04}")).unwrap();
        gg.new_attr::<i64>().create("level").unwrap().write_scalar(level).unwrap();
        gg.new_attr::<f64>().shape(3).create("left_edge").unwrap().write(le).unwrap();
        gg.new_attr::<f64>().shape(3).create("right_edge").unwrap().write(re).unwrap();
        gg.new_attr::<i64>().shape(3).create("dimensions").unwrap().write(&dims.map(|d| d as i64)).unwrap();
        let arr = ndarray::Array3::from_shape_vec((dims[2], dims[1], dims[0]), vals.clone()).unwrap();
        gg.new_dataset_builder().with_data(&arr).create("density").unwrap();
    }
}

/// Sample `f` at the cell centres of a grid (x fastest).
pub fn sample_grid(le: [f64; 3], re: [f64; 3], dims: [usize; 3], f: &dyn Fn(f64, f64, f64) -> f64) -> Vec<f64> {
    let mut v = Vec::with_capacity(dims[0] * dims[1] * dims[2]);
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let c = |a: usize, n: usize| le[a] + (n as f64 + 0.5) * (re[a] - le[a]) / dims[a] as f64;
                v.push(f(c(0, i), c(1, j), c(2, k)));
            }
        }
    }
    v
}

/// A uniform grid file of `n^3` cells of `f` on the unit cube.
pub fn uniform_file(path: &std::path::Path, n: usize, f: &dyn Fn(f64, f64, f64) -> f64) {
    let v = sample_grid([0.0; 3], [1.0; 3], [n; 3], f);
    write_grid_file(path, [n as i64; 3], &[(0, [0.0; 3], [1.0; 3], [n; 3], v)]);
}

/// A properly nested 3-level hierarchy of `f`: level 0 `n^3` on the unit cube,
/// level 1 on [1/4, 3/4]^3, level 2 on [3/8, 5/8]^3 (each `n^3` cells).
pub fn nested_file(path: &std::path::Path, n: usize, f: &dyn Fn(f64, f64, f64) -> f64) {
    let mut grids = Vec::new();
    for (l, lo, hi) in [(0, 0.0, 1.0), (1, 0.25, 0.75), (2, 0.375, 0.625)] {
        let m = if l == 0 { n } else { n };
        grids.push((l as i64, [lo; 3], [hi; 3], [m; 3], sample_grid([lo; 3], [hi; 3], [m; 3], f)));
    }
    write_grid_file(path, [n as i64; 3], &grids);
}
