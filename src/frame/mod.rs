//! Frames: what [`crate::scene::Scene::render`] and
//! [`crate::scene::Scene::project`] make of a prepared scene, and the one
//! frame executor both go through ([`tiles`]): the image, untiled or tile
//! by tile, integrated on this rank's footprint, combined over the ranks
//! (composited in visibility order, or summed), and either gathered to
//! rank 0 or left distributed in bands.

mod project;
mod render;
mod tiles;

pub use project::ProjectRequest;
pub(crate) use render::rank_order;

use crate::annotate::Annotations;
use crate::composite::Strategy;
use crate::image::{PartialImage, RgbaImage, ScalarImage};
use crate::raycast::{PathUnit, RenderOptions};
use crate::settings::LightSettings;
use crate::telemetry::Telemetry;
use crate::transfer::ColorTransferFunction;
use crate::volume::Scaling;
use std::path::PathBuf;
use std::sync::Arc;

/// How a frame is sampled, composited and laid out.
#[derive(Clone, Debug)]
pub struct FrameOptions {
    /// Samples per cell crossed (yt's `sub_samples`).
    pub samples_per_cell: usize,
    pub path_unit: PathUnit,
    /// Skip bricks and cells the transfer function gives nothing in.
    pub skip_empty: bool,
    /// Stop a ray once its transmittance is below this (`None`: never).
    pub early_termination: Option<f64>,
    /// Pre-integrated segments (a colour transfer function without light).
    pub preintegrate: bool,
    /// The sampling kernel's instructions, resolved once by the caller
    /// (default: the widest this CPU has).
    pub simd: crate::raycast::Simd,
    /// Gradient lighting.
    pub light: Option<LightSettings>,
    /// Lines drawn into the volume (domain box, grids, axes).
    pub annotations: Annotations,
    /// The display scale's clip (the lines are drawn at that brightness):
    /// `None` is the image's maximum.
    pub sigma_clip: Option<f64>,
    /// Draw the lines at this display scale instead of measuring the frame
    /// (a movie's later frames, a stereo pair's second eye).
    pub line_scale: Option<f64>,
    pub composite: Strategy,
    /// Images of more than `tile_size^2` pixels are made tile by tile and
    /// left distributed ([`FramePixels::Bands`], [`FramePixels::Store`]).
    pub tile_size: usize,
    /// Show a progress bar on rank 0.
    pub progress: bool,
    /// The thread pool of a tiled render's renderer, which runs ahead of
    /// the compositing on its own thread (`None`: rayon's global pool).
    /// Untiled frames run in the caller's current pool.
    pub pool: Option<Arc<rayon::ThreadPool>>,
    /// Where a tiled projection keeps its values (`None`: the system's
    /// temporary directory).
    pub spill_dir: Option<PathBuf>,
}

impl Default for FrameOptions {
    fn default() -> Self {
        FrameOptions {
            samples_per_cell: 5,
            path_unit: PathUnit::Code,
            skip_empty: true,
            early_termination: Some(RenderOptions::DEFAULT_TERMINATION),
            preintegrate: false,
            simd: crate::raycast::Simd::detect(),
            light: None,
            annotations: Annotations::default(),
            sigma_clip: None,
            line_scale: None,
            composite: Strategy::BinarySwap,
            tile_size: 2048,
            progress: false,
            pool: None,
            spill_dir: None,
        }
    }
}

impl FrameOptions {
    /// The sampling kernel's options.
    pub(crate) fn render_options(&self) -> RenderOptions {
        RenderOptions {
            skip_empty: self.skip_empty,
            early_termination: self.early_termination,
            simd: self.simd,
            preintegrate: self.preintegrate,
            ..RenderOptions::new(self.samples_per_cell, self.path_unit)
        }
    }
}

/// A frame's pixels: on rank 0, or distributed over the ranks.
pub enum FramePixels {
    /// The whole image on rank 0 (`None` on the other ranks).
    Image(Option<RgbaImage>),
    /// This rank's bands of a tiled image: no rank holds it whole.
    Bands(Vec<PartialImage>),
    /// A projection's values on rank 0.
    Values(Option<ScalarImage>),
    /// A tiled projection: rank 0's float64 rows on disk.
    Store(Option<ValueStore>),
}

/// A tiled projection's values, row by row, in a temporary file on rank 0
/// (removed when dropped).
pub struct ValueStore {
    pub(crate) file: std::fs::File,
    pub(crate) path: PathBuf,
    /// The smallest positive and the largest finite value.
    pub min_positive: f64,
    pub max: f64,
}

impl ValueStore {
    /// Rows `r0 .. r0 + n` of a `width`-wide image.
    pub fn read_rows(&self, width: usize, r0: usize, n: usize) -> crate::Result<Vec<f64>> {
        use std::os::unix::fs::FileExt;
        let mut b = vec![0u8; 8 * width * n];
        self.file
            .read_exact_at(&mut b, 8 * (r0 * width) as u64)
            .map_err(|e| crate::Error::Io { path: self.path.clone(), message: e.to_string() })?;
        Ok(bytemuck::pod_collect_to_vec(&b))
    }
}

impl Drop for ValueStore {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
        crate::output::plan::temps::unregister(&self.path);
    }
}

/// One rendered or projected image of a scene.
pub struct Frame {
    pub width: usize,
    pub height: usize,
    /// Grey opacity: alpha is `1 - t`; else alpha is 1 (yt's).
    pub grey: bool,
    pub pixels: FramePixels,
    /// This frame's phases, bytes read (0: a prepared scene reads nothing
    /// again), bytes sent and kernel counts.
    pub telemetry: Telemetry,
    /// The single-field colour transfer function it was rendered with.
    pub color_tf: Option<ColorTransferFunction>,
    /// The (first) field and its scaling.
    pub field: String,
    pub scaling: Scaling,
    /// The display scale its lines were drawn at (`None`: no lines).
    pub line_scale: Option<f64>,
}

impl Frame {
    /// The float RGBA image, `[height][width][4]` (rank 0 of an untiled render).
    pub fn rgba(&self) -> Option<&[f32]> {
        self.image().map(|i| i.data.as_slice())
    }

    /// The image (rank 0 of an untiled render).
    pub fn image(&self) -> Option<&RgbaImage> {
        match &self.pixels {
            FramePixels::Image(i) => i.as_ref(),
            _ => None,
        }
    }

    /// The image, taken out of the frame.
    pub fn into_image(self) -> Option<RgbaImage> {
        match self.pixels {
            FramePixels::Image(i) => i,
            _ => None,
        }
    }

    /// Per pixel, the light that passes through the volume (`1 - alpha`
    /// of grey opacity; per-channel renders keep alpha 1, so 0 there).
    pub fn transmittance(&self) -> Option<Vec<f32>> {
        self.rgba().map(|d| d.chunks_exact(4).map(|p| 1.0 - p[3]).collect())
    }

    /// A projection's values, `[height][width]` (rank 0 of an untiled projection).
    pub fn values(&self) -> Option<&ScalarImage> {
        match &self.pixels {
            FramePixels::Values(v) => v.as_ref(),
            _ => None,
        }
    }

    pub fn into_values(self) -> Option<ScalarImage> {
        match self.pixels {
            FramePixels::Values(v) => v,
            _ => None,
        }
    }

    /// Whether this rank holds the whole frame in memory: true on rank 0
    /// of an untiled render or projection (then [`Frame::image`] or
    /// [`Frame::values`] gives it), false on the other ranks, and false on
    /// every rank for a tiled frame, whose pixels stay distributed
    /// ([`FramePixels::Bands`]) or on rank 0's disk ([`FramePixels::Store`]).
    ///
    /// It is for a front end that hands the image to its caller on rank 0
    /// and `None` on the others (the Python module, where every rank runs
    /// the same script): it asks this instead of matching on the pixels.
    /// The test `library::only_rank_0_holds_an_untiled_frame` covers each
    /// case at two ranks.
    pub fn on_this_rank(&self) -> bool {
        matches!(&self.pixels, FramePixels::Image(Some(_)) | FramePixels::Values(Some(_)))
    }
}
