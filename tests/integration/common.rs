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
    DataSettings { dataset: dataset.to_string(), field: None, max_level: None, ghost_zones: true, brick_size: 32 }
}

pub fn camera(normal: DVec3, north: DVec3, width: (f64, f64), depth: f64, nx: usize, ny: usize) -> CameraSettings {
    CameraSettings { center: Some(DVec3::splat(0.5)), normal, north, width: Some(width), depth: Some(depth), resolution: (nx, ny) }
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
            if peak > 0.0 { err / peak } else { err }
        })
        .collect()
}
