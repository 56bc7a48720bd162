//! Ray casting: integrate the emission/absorption equation (volume render) or
//! the line integral (projection) along each pixel's ray through the bricks.
//!
//! Each ray visits the bricks front to back through the kd-tree; inside a
//! brick it steps cell by cell, each cell plane's crossing computed directly
//! from the global lattice (never accumulated), so a ray crosses the same
//! cells whatever bricks the cells were cut into. Every cell crossing
//! `[t0, t1]` gets `samples_per_cell` samples at `t0 + (k + 1/2) dt`,
//! `dt = (t1 - t0)/n`; each sample is the trilinear interpolation of the
//! cell's 8 vertex values and updates, front to back,
//! `C_c += T_c j_c ds`, `T_c *= max(1 - a_c ds, 0)` — the front-to-back form of
//! `v <- j ds + (1 - a ds) v` — with `a_c = A` (grey opacity) or `a_c = j_c`
//! (yt's per-channel default). `ds` is the path length between samples in
//! code length, or in units of the slab depth (yt's convention).
//!
//! Threads (rayon) work over image rows; each ray is computed by one thread
//! in a fixed order, so the image is bit-identical for any thread count.
//!
//! The modules, one concept each:
//! - `walk`: the brick-and-cell walk every integrator plugs into (the
//!   kd-tree's bricks front to back, the cells of each), the cell
//!   crossings' geometry, and the order rays are taken in (tiles);
//! - `simd`: which instruction set the kernels run with, chosen once;
//! - `emission`: the single-field emission/absorption kernel (its AVX2
//!   and AVX-512 forms beside it), and `vr_packets` its 8-ray packets;
//! - `multi`: multivariate transfer functions and gradient lighting;
//! - `project`: projections (line integrals, maxima and minima), with
//!   `slabs` the slab walk of the exact projection (its AVX-512 form
//!   beside it) and `packets` its plane-parallel packets.
//!
//! This module holds the options and the public entry points.

use crate::camera::{Lens, PixelRect};
use crate::image::PartialImage;
use crate::transfer::TfLookup;
use crate::volume::Volume;
use std::sync::atomic::AtomicUsize;

mod emission;
mod multi;
mod packets;
mod preint;
mod project;
mod simd;
mod slabs;
#[cfg(target_arch = "x86_64")]
mod vr_packets;
mod walk;

pub use emission::render_counted;
pub use multi::{render_multi, Light};
pub use project::{project_cells_walk, project_with, Walk};
pub use simd::{check_simd_env, kernel_name, projection_kernel_name, Simd, SimdChoice};
pub use walk::count_crossings;

/// Unit of the path length `ds` in the opacity update.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathUnit {
    /// Code length (physical: emission and absorption per unit length).
    Code,
    /// Fractions of the slab depth, as yt measures `dt`.
    Depth,
}

/// Why pre-integration is refused where it does not apply (the CLI says so
/// before anything is read, the library when a frame is asked for).
pub const PREINTEGRATE_SCOPE: &str = "--preintegrate works with a colour transfer function (--tf layers, gaussian, step, sample, colormap, table) without --light for now";

/// Options of the volume render integrator.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    pub samples_per_cell: usize,
    pub path_unit: PathUnit,
    /// Which sampling kernel runs: a [`SimdChoice`] resolved on this CPU
    /// (default: the widest it has; the kernels differ by rounding only).
    pub simd: Simd,
    /// Plane-parallel views with the AVX-512 kernel: 8 rays at a time
    /// through each brick (`raycast/vr_packets.rs`; the same image to the
    /// bit). False: ray by ray.
    pub packets: bool,
    /// Skip bricks and cells whose vertex values all lie outside the
    /// transfer function's support (exact: such samples change nothing).
    pub skip_empty: bool,
    /// Stop a ray once every channel's transmittance is below
    /// `eps / max(1, largest colour value)` (`None`: never). What a stopped
    /// ray leaves out is at most `eps` per channel while each sample's
    /// `j = e ds` stays below 1.
    pub early_termination: Option<f64>,
    /// Pre-integrated segments for a colour transfer function
    /// ([`preint`]): the table's mean over the values each segment spans
    /// instead of its value at one point.
    pub preintegrate: bool,
}

impl RenderOptions {
    /// The default threshold of early termination: what it leaves out is at
    /// most 1e-7 per channel, well inside both the 1e-4 promised and yt's
    /// agreement of 1e-6 (see [`RenderOptions::early_termination`]).
    pub const DEFAULT_TERMINATION: f64 = 1e-7;

    /// Samples per cell and path unit, with empty-space skipping, early
    /// termination and the 8-ray packets on, and the widest kernel this CPU
    /// has (their defaults).
    pub fn new(samples_per_cell: usize, path_unit: PathUnit) -> Self {
        RenderOptions {
            samples_per_cell,
            path_unit,
            simd: Simd::detect(),
            packets: true,
            skip_empty: true,
            early_termination: Some(Self::DEFAULT_TERMINATION),
            preintegrate: false,
        }
    }
}

/// What one render's kernel did, counted per row (so it costs nothing per
/// sample) and returned by the render ([`render_counted`],
/// [`render_shaded`], [`render_multi`]): that render's alone.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct KernelCounts {
    /// Cell crossings prepared for sampling (a ray that stops may leave up
    /// to 7 of its last batch unused).
    pub sampled: u64,
    /// Cell crossings skipped as empty.
    pub skipped_cells: u64,
    /// Ray-brick visits skipped as empty (their crossings are not counted).
    pub skipped_bricks: u64,
    /// Rays stopped early.
    pub stopped: u64,
    /// Image rows rendered by a SIMD kernel.
    pub simd_rows: u64,
    /// Image rows rendered by the portable kernel.
    pub portable_rows: u64,
}

impl std::ops::AddAssign for KernelCounts {
    fn add_assign(&mut self, o: KernelCounts) {
        self.sampled += o.sampled;
        self.skipped_cells += o.skipped_cells;
        self.skipped_bricks += o.skipped_bricks;
        self.stopped += o.stopped;
        self.simd_rows += o.simd_rows;
        self.portable_rows += o.portable_rows;
    }
}

impl std::ops::Add for KernelCounts {
    type Output = KernelCounts;
    fn add(mut self, o: KernelCounts) -> KernelCounts {
        self += o;
        self
    }
}

/// Render the volume's bricks into a partial image over `rect`.
pub fn render(
    volume: &Volume,
    lens: &dyn Lens,
    tf: &TfLookup,
    opt: &RenderOptions,
    rect: PixelRect,
) -> crate::error::Result<PartialImage> {
    Ok(render_counted(volume, lens, tf, opt, rect, None, None)?.0)
}

/// [`render`] with annotation lines composited at their depth
/// ([`crate::annotate`]).
pub fn render_annotated(
    volume: &Volume,
    lens: &dyn Lens,
    tf: &TfLookup,
    opt: &RenderOptions,
    rect: PixelRect,
    lines: Option<&crate::annotate::LineSet>,
) -> crate::error::Result<PartialImage> {
    Ok(render_counted(volume, lens, tf, opt, rect, lines, None)?.0)
}

/// What the ray caster shades with: one field through a colour transfer
/// function's lookup, or the fields of a multivariate function.
pub enum Shading<'a> {
    Color { volume: &'a Volume, tf: &'a TfLookup },
    Multi { fields: Vec<&'a Volume>, tf: &'a crate::transfer::multi::MultiVariate, light: Option<Light> },
}

impl Shading<'_> {
    /// The volume whose kd-tree the rays walk (every field shares it).
    pub fn volume(&self) -> &Volume {
        match self {
            Shading::Color { volume, .. } => volume,
            Shading::Multi { fields, .. } => fields[0],
        }
    }
    /// One absorption for all channels?
    pub fn grey(&self) -> bool {
        match self {
            Shading::Color { tf, .. } => tf.grey,
            Shading::Multi { tf, .. } => tf.grey_opacity,
        }
    }
}

/// Render with either kind of [`Shading`]: the image and what the kernel
/// did; the image rows are added to `progress` as they are done (for a
/// progress display).
pub fn render_shaded(
    sh: &Shading,
    lens: &dyn Lens,
    opt: &RenderOptions,
    rect: PixelRect,
    lines: Option<&crate::annotate::LineSet>,
    progress: Option<&AtomicUsize>,
) -> crate::error::Result<(PartialImage, KernelCounts)> {
    match sh {
        Shading::Color { volume, tf } => render_counted(volume, lens, tf, opt, rect, lines, progress),
        Shading::Multi { fields, tf, light } => {
            render_multi(fields, lens, tf, light.as_ref(), opt, rect, lines, progress)
        }
    }
}

/// What a projection takes along each ray.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ProjectMethod {
    /// The line integral `sum f w dl` and `sum w dl`.
    #[default]
    Integrate,
    /// The largest value on the ray (yt's `mip`): `(max f, 1)`, `(0, 0)` for a ray that meets no data.
    Max,
    /// The smallest value on the ray.
    Min,
}

/// How projections sample the field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ProjectOptions {
    pub method: ProjectMethod,
    /// `Some(n)`: the trilinear interpolant of the vertex values at `n`
    /// samples per cell crossing (midpoint rule, the volume needs
    /// vertices); `None`: the exact integral of the piecewise-constant cells.
    pub interpolate: Option<usize>,
    /// The instructions the exact projection runs with (default: the
    /// widest this CPU has; they differ by rounding only).
    pub simd: Simd,
}

/// Integrate the cells, with the widest instructions this CPU has.
impl Default for ProjectOptions {
    fn default() -> Self {
        ProjectOptions { method: ProjectMethod::Integrate, interpolate: None, simd: Simd::detect() }
    }
}

/// Line integrals over `rect`: per pixel `(sum f w dl, sum w dl)` (`w = 1` without a weight).
pub fn project(field: &Volume, weight: Option<&Volume>, lens: &dyn Lens, rect: PixelRect) -> Vec<[f64; 2]> {
    project_with(field, weight, lens, rect, ProjectOptions::default())
}
