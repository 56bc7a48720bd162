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

use crate::camera::{Lens, PixelRect};
use crate::image::{PartialImage, Pixel};
use crate::kdtree::{BrickInfo, KdTree};
use crate::transfer::TfLookup;
use crate::volume::{BrickData, Volume};
use glam::DVec3;
use rayon::prelude::*;

mod packets;
#[cfg(target_arch = "x86_64")]
mod vr_packets;

/// Unit of the path length `ds` in the opacity update.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathUnit {
    /// Code length (physical: emission and absorption per unit length).
    Code,
    /// Fractions of the slab depth, as yt measures `dt`.
    Depth,
}

/// Options of the volume render integrator.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    pub samples_per_cell: usize,
    pub path_unit: PathUnit,
    /// Which sampling kernel may run: the widest this CPU has (default), at
    /// most AVX2, or the portable one (they differ by rounding only).
    pub simd: SimdChoice,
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
}

impl RenderOptions {
    /// The default threshold of early termination: what it leaves out is at
    /// most 1e-7 per channel, well inside both the 1e-4 promised and yt's
    /// agreement of 1e-6 (see [`RenderOptions::early_termination`]).
    pub const DEFAULT_TERMINATION: f64 = 1e-7;

    /// Samples per cell and path unit, with empty-space skipping and early
    /// termination on (their defaults).
    pub fn new(samples_per_cell: usize, path_unit: PathUnit) -> Self {
        RenderOptions {
            samples_per_cell,
            path_unit,
            simd: SimdChoice::Auto,
            packets: true,
            skip_empty: true,
            early_termination: Some(Self::DEFAULT_TERMINATION),
        }
    }
}

/// The instruction sets a render's sampling kernel may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum SimdChoice {
    /// The widest kernel this CPU has (AVX-512, else AVX2+FMA, else portable).
    #[default]
    Auto,
    /// At most AVX2+FMA (same bits as AVX-512: the same operations per lane).
    Avx2,
    /// The portable kernel (no fused multiply-adds).
    Portable,
}

/// Rows rendered by this process so far (all renders): what progress
/// reports watch.
pub static ROWS_RENDERED: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// What the sampling kernel did in this process so far (all renders):
/// cell crossings prepared for sampling (a ray that stops may leave up to 7
/// of its last batch unused), cell crossings skipped as empty, ray-brick
/// visits skipped as empty (their crossings are not counted), rays stopped
/// early. Counted per row, so they cost nothing per sample.
pub static KERNEL_COUNTS: [std::sync::atomic::AtomicU64; 4] = [const { std::sync::atomic::AtomicU64::new(0) }; 4];

/// [`KERNEL_COUNTS`] as numbers.
pub fn kernel_counts() -> [u64; 4] {
    KERNEL_COUNTS.each_ref().map(|c| c.load(std::sync::atomic::Ordering::Relaxed))
}

/// Render the volume's bricks into a partial image over `rect`.
pub fn render(
    volume: &Volume,
    lens: &dyn Lens,
    tf: &TfLookup,
    opt: &RenderOptions,
    rect: PixelRect,
) -> crate::error::Result<PartialImage> {
    render_counted(volume, lens, tf, opt, rect, None, None)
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
    render_counted(volume, lens, tf, opt, rect, None, lines)
}

/// What one render's kernel did (what the kernel tests assert; the
/// process-wide [`KERNEL_COUNTS`] also add other renders).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RenderStats {
    /// Rows rendered by a SIMD kernel and by the portable one.
    pub rows: [usize; 2],
    /// As [`KERNEL_COUNTS`], for this render alone.
    pub counts: [u64; 4],
}

/// [`render`], also reporting what its kernel did into `stats`.
pub fn render_counted(
    volume: &Volume,
    lens: &dyn Lens,
    tf: &TfLookup,
    opt: &RenderOptions,
    rect: PixelRect,
    stats: Option<&mut RenderStats>,
    lines: Option<&crate::annotate::LineSet>,
) -> crate::error::Result<PartialImage> {
    let mut img = PartialImage::try_clear(rect)?;
    let lines = lines.filter(|l| !l.segments.is_empty());
    if rect.is_empty() || (volume.tree.bricks.is_empty() && lines.is_none()) {
        return Ok(img);
    }
    let kernel = Kernel::new(volume, tf, opt);
    let simd = render_simd(opt.simd);
    let simd_rows = std::sync::atomic::AtomicUsize::new(0);
    let portable_rows = std::sync::atomic::AtomicUsize::new(0);
    let own_counts: [std::sync::atomic::AtomicU64; 4] = Default::default();
    #[cfg(target_arch = "x86_64")]
    let vr_plan = if simd == Simd::Avx512 && opt.packets && lines.is_none() {
        vr_packets::VrPlan::new(&RowJob { volume, lens, tf, opt, rect, k: &kernel, lines })
    } else {
        None
    };
    img.pixels.par_chunks_mut(rect.w * TILE_ROWS).enumerate().for_each(|(t, rows)| {
        let job = RowJob { volume, lens, tf, opt, rect, k: &kernel, lines };
        let mut counts = [0u64; 4];
        let mut bt = Batch::new(kernel.ns);
        let nrows = rows.len() / rect.w;
        match simd {
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2Fma | Simd::Avx512 => simd_rows.fetch_add(nrows, std::sync::atomic::Ordering::Relaxed),
            _ => portable_rows.fetch_add(nrows, std::sync::atomic::Ordering::Relaxed),
        };
        #[cfg(target_arch = "x86_64")]
        let packed = vr_plan.as_ref().map(|plan| {
            // SAFETY: a plan is made only for the AVX-512 kernel, after the
            // CPU check in `render_simd`.
            unsafe {
                if tf.grey {
                    vr_packets::tile::<true>(plan, &job, t, rows, &mut bt, &mut counts)
                } else {
                    vr_packets::tile::<false>(plan, &job, t, rows, &mut bt, &mut counts)
                }
            }
        });
        #[cfg(not(target_arch = "x86_64"))]
        let packed: Option<()> = None;
        if packed.is_none() {
            tile_segments(rows, rect.w, t, |r, c0, seg| {
                let (image_row, bt, counts) = (rect.y0 + r, &mut bt, &mut counts);
                match (simd, tf.grey) {
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: Avx2Fma only after the CPU check in `simd_level`.
                    (Simd::Avx2Fma, true) => unsafe { render_row_avx2::<true>(&job, image_row, c0, seg, bt, counts) },
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: as above.
                    (Simd::Avx2Fma, false) => unsafe { render_row_avx2::<false>(&job, image_row, c0, seg, bt, counts) },
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: Avx512 only after the CPU check in `render_simd`.
                    (Simd::Avx512, true) => unsafe { render_row_avx512::<true>(&job, image_row, c0, seg, bt, counts) },
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: as above.
                    (Simd::Avx512, false) => unsafe {
                        render_row_avx512::<false>(&job, image_row, c0, seg, bt, counts)
                    },
                    (_, true) => render_row::<0, true>(&job, image_row, c0, seg, bt, counts),
                    (_, false) => render_row::<0, false>(&job, image_row, c0, seg, bt, counts),
                }
            });
        }
        for ((a, o), n) in KERNEL_COUNTS.iter().zip(&own_counts).zip(counts) {
            a.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
            o.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
        }
        ROWS_RENDERED.fetch_add(nrows, std::sync::atomic::Ordering::Relaxed);
    });
    if let Some(st) = stats {
        *st = RenderStats {
            rows: [simd_rows.into_inner(), portable_rows.into_inner()],
            counts: own_counts.map(|c| c.into_inner()),
        };
    }
    Ok(img)
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Simd {
    Baseline,
    #[cfg(target_arch = "x86_64")]
    Avx2Fma,
    /// The render kernel only ([`render_simd`]).
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

/// The name of the sampling kernel [`render`] runs with `opt` on this CPU:
/// `"avx512"`, `"avx2+fma"` or `"portable"`.
pub fn kernel_name(opt: &RenderOptions) -> &'static str {
    match render_simd(opt.simd) {
        Simd::Baseline => "portable",
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => "avx512",
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2Fma => "avx2+fma",
    }
}

/// The render kernel for `choice` on this CPU: AVX-512 where the CPU has it
/// (and neither `choice` nor `BRICKCAST_SIMD=avx2|baseline` caps it).
fn render_simd(choice: SimdChoice) -> Simd {
    match (choice, simd_level()) {
        (SimdChoice::Portable, _) | (_, Simd::Baseline) => Simd::Baseline,
        #[cfg(target_arch = "x86_64")]
        (SimdChoice::Auto, Simd::Avx2Fma)
            if std::env::var("BRICKCAST_SIMD").map(|v| v != "avx2").unwrap_or(true)
                && is_x86_feature_detected!("avx512f") =>
        {
            Simd::Avx512
        }
        (_, level) => level,
    }
}

/// Checks `BRICKCAST_SIMD` (unset, empty or `auto`: the widest kernels this
/// CPU has; `avx2`: no AVX-512; `baseline`: the portable kernels), so a
/// misspelt value is refused rather than silently taken as `auto`.
pub fn check_simd_env() -> anyhow::Result<()> {
    match std::env::var("BRICKCAST_SIMD") {
        Err(std::env::VarError::NotPresent) => Ok(()),
        Ok(v) if matches!(v.as_str(), "" | "auto" | "avx2" | "baseline") => Ok(()),
        Ok(v) => anyhow::bail!("BRICKCAST_SIMD '{v}': expected auto, avx2 or baseline (or unset)"),
        Err(std::env::VarError::NotUnicode(v)) => {
            anyhow::bail!("BRICKCAST_SIMD {v:?}: expected auto, avx2 or baseline (or unset)")
        }
    }
}

/// The widest instruction set this CPU has that the kernel is compiled for
/// (checked at run time; `BRICKCAST_SIMD=baseline` forces the portable path).
fn simd_level() -> Simd {
    if std::env::var("BRICKCAST_SIMD").map(|v| v == "baseline").unwrap_or(false) {
        return Simd::Baseline;
    }
    #[cfg(target_arch = "x86_64")]
    if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
        return Simd::Avx2Fma;
    }
    Simd::Baseline
}

struct RowJob<'a> {
    volume: &'a Volume,
    lens: &'a dyn Lens,
    tf: &'a TfLookup,
    opt: &'a RenderOptions,
    rect: PixelRect,
    k: &'a Kernel,
    lines: Option<&'a crate::annotate::LineSet>,
}

/// How a brick's vertex values meet the transfer function's support.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Coverage {
    /// Every value lies outside: the brick is skipped.
    Empty,
    /// Every value lies inside: no per-cell test.
    Full,
    /// Cells are tested one by one (their 8 corners' range).
    Partial,
}

/// Per-render constants of the sampling kernel.
///
/// Per cell crossing the trilinear interpolant along the ray is a cubic in
/// the sample index; it is evaluated at 4 nodes (`0, h, 2h, 3h`,
/// `h = (n - 1)/3`) and every sample is the Lagrange combination of those 4
/// values (weights tabulated once per render), so the samples are
/// independent of each other. The cell walk only records crossings; a
/// batch of 8 is prepared together, one crossing per SIMD lane (no
/// branches, so the CPU overlaps the crossings' long dependency chains),
/// then composited in order. Per sample the bin
/// `floor(x)` of `x = (v - x0)/dbin + 1` (clamped to `[0, nbins]`, rows 0 and
/// `nbins` zero) and the position `w = x - floor(x)` select the emission and
/// absorption as quadratics in `w` ([`crate::transfer::KernelRow`]). The
/// samples of a crossing are composited in two interleaved chains of
/// transmittance products and gathered emission, joined at the end, so the
/// ray's own dependency chain is two operations per crossing.
pub(crate) struct Kernel {
    ns: usize,
    /// `1 / ns`.
    inv_ns: f64,
    /// `lag[i * ns4 + k]`: the weight of node `i` at sample `k`.
    lag: Vec<f64>,
    ns4: usize,
    nodes: [f64; 4],
    xs: f64,
    xoff: f64,
    top: f64,
    /// Per brick (empty-space skipping), or `None` when it is off.
    coverage: Option<Vec<Coverage>>,
    support: (f64, f64),
    /// A ray stops once every channel's transmittance is below this (0: never).
    t_stop: f64,
    /// Zero lies inside the table: zero and subnormal values must be
    /// excluded explicitly (yt's `isnormal` test).
    zero_inside: bool,
}

impl Kernel {
    fn new(volume: &Volume, tf: &TfLookup, opt: &RenderOptions) -> Kernel {
        let ns = opt.samples_per_cell.max(1);
        let ns4 = ns.div_ceil(4) * 4;
        let h = if ns >= 4 { (ns - 1) as f64 / 3.0 } else { 1.0 };
        let nodes = [0.0, h, 2.0 * h, 3.0 * h];
        let mut lag = vec![0.0; 4 * ns4];
        for i in 0..4 {
            for k in 0..ns4 {
                let mut l = 1.0;
                for j in 0..4 {
                    if j != i {
                        l *= (k as f64 - nodes[j]) / (nodes[i] - nodes[j]);
                    }
                }
                lag[i * ns4 + k] = l;
            }
        }
        let support = tf.support.unwrap_or((f64::INFINITY, f64::NEG_INFINITY));
        let coverage = opt.skip_empty.then(|| {
            volume
                .vertex_ranges()
                .iter()
                .map(|&(lo, hi, nan)| {
                    let (lo, hi) = (lo as f64, hi as f64);
                    if nan {
                        Coverage::Partial
                    } else if hi < support.0 || lo > support.1 {
                        Coverage::Empty
                    } else if lo >= support.0 && hi <= support.1 {
                        Coverage::Full
                    } else {
                        Coverage::Partial
                    }
                })
                .collect()
        });
        let t_stop = match opt.early_termination {
            Some(eps) if eps > 0.0 => eps / tf.max_rgb.max(1.0),
            _ => 0.0,
        };
        Kernel {
            ns,
            inv_ns: 1.0 / ns as f64,
            lag,
            ns4,
            nodes,
            xs: tf.idbin,
            xoff: 1.0 - tf.x0 * tf.idbin,
            top: tf.nbins as f64,
            coverage,
            support,
            t_stop,
            zero_inside: tf.x0 < 0.0 && 0.0 < tf.x1,
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn render_row_avx2<const GREY: bool>(
    job: &RowJob,
    image_row: usize,
    col0: usize,
    row: &mut [Pixel],
    bt: &mut Batch,
    counts: &mut [u64; 4],
) {
    render_row::<1, GREY>(job, image_row, col0, row, bt, counts)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn render_row_avx512<const GREY: bool>(
    job: &RowJob,
    image_row: usize,
    col0: usize,
    row: &mut [Pixel],
    bt: &mut Batch,
    counts: &mut [u64; 4],
) {
    render_row::<2, GREY>(job, image_row, col0, row, bt, counts)
}

/// The rows and columns of a ray-casting task's tiles ([`tile_segments`]).
const TILE_ROWS: usize = 16;
const TILE_COLS: usize = 32;

/// One task's rows of an image `w` pixels wide (task `t` of
/// `par_chunks_mut(w * TILE_ROWS)`), TILE_COLS columns at a time, so
/// neighbouring rays (which read the same cells) run close together and find
/// them in cache: `f(row within the image rectangle, first column, pixels)`.
#[inline(always)]
fn tile_segments<P>(rows: &mut [P], w: usize, t: usize, mut f: impl FnMut(usize, usize, &mut [P])) {
    for c0 in (0..w).step_by(TILE_COLS) {
        let c1 = (c0 + TILE_COLS).min(w);
        for rr in 0..rows.len() / w {
            f(t * TILE_ROWS + rr, c0, &mut rows[rr * w + c0..rr * w + c1]);
        }
    }
}

/// Crossings prepared ahead of their compositing: the bins and positions of
/// their samples, their path length per sample and where they start.
/// Preparing a batch is independent work (the CPU overlaps it); only the
/// compositing is a chain along the ray.
const BATCH: usize = 8;

struct Batch {
    /// `w[s * BATCH + j]`, `off[s * BATCH + j]`: sample `s` of crossing `j`.
    w: Vec<f64>,
    off: Vec<i32>,
    /// Per crossing `j` (lane `j` of each array): its corner values and
    /// the fractional coordinates of its first sample and their step
    /// ([`prepare_batch`]'s inputs), recorded by the cell walk and prepared
    /// together at the flush, one crossing per SIMD lane, so the walk's
    /// branches never wait on the preparation's long dependency chain.
    c: [[f32; BATCH]; 8],
    p: [[f64; BATCH]; 3],
    q: [[f64; BATCH]; 3],
    ds: [f64; BATCH],
    t0: [f64; BATCH],
    n: usize,
}

impl Batch {
    /// An empty batch for `ns` samples per crossing.
    fn new(ns: usize) -> Self {
        Batch {
            // (One sample over: the AVX-512 compositing reads 8 lanes from a
            // crossing's own, [`avx512_vr::composite_pair`].)
            w: vec![0.0; BATCH * (ns + 1)],
            off: vec![0; BATCH * ns],
            c: [[0.0; BATCH]; 8],
            p: [[0.0; BATCH]; 3],
            q: [[0.0; BATCH]; 3],
            ds: [0.0; BATCH],
            t0: [0.0; BATCH],
            n: 0,
        }
    }
}

/// One image row, ray by ray: walk the bricks front to back and their cells,
/// preparing crossings in batches and compositing each batch, until the ray
/// leaves the region or (early termination) is opaque.
#[inline(always)]
fn render_row<const L: u8, const GREY: bool>(
    job: &RowJob,
    image_row: usize,
    col0: usize,
    row: &mut [Pixel],
    bt: &mut Batch,
    counts: &mut [u64; 4],
) {
    let RowJob { volume, lens, tf, opt, rect, k, lines } = *job;
    let mut events: Vec<(f64, f64, [f64; 3])> = Vec::new();
    // (Counted in locals, not through `counts`: the walk's stores were
    // kept in memory.)
    let (mut sampled, mut skipped_cells, mut skipped_bricks) = (0u64, 0u64, 0u64);
    for (c, px) in row.iter_mut().enumerate() {
        let ray = lens.ray(image_row, rect.x0 + col0 + c);
        let inv_unit = match opt.path_unit {
            PathUnit::Code => 1.0,
            PathUnit::Depth => 1.0 / (ray.t_max - ray.t_min),
        };
        if let Some(l) = lines {
            l.events(lens, image_row, rect.x0 + col0 + c, &mut events);
        }
        let mut ev = 0;
        let mut acc = Acc::START;
        let inv_d = DVec3::ONE / ray.dir;
        let tree = &volume.tree;
        let mut go = true;
        bt.n = 0;
        tree.traverse_while(ray.origin, ray.dir, inv_d, ray.t_min, ray.t_max, |b, t0, t1| {
            let cov = k.coverage.as_ref().map_or(Coverage::Full, |c| c[b]);
            if cov == Coverage::Empty {
                skipped_bricks += 1;
                return true;
            }
            let info = &tree.bricks[b];
            let data = &volume.data[b];
            let geo = BrickGeometry::new(tree, info, ray.origin, ray.dir);
            march_while(tree, info, ray.origin, ray.dir, inv_d, t0, t1, |cell, ta, tb| {
                let base = cell[0] + geo.sx * cell[1] + geo.sy * cell[2];
                let corners = corners(data, &geo, base);
                if cov == Coverage::Partial {
                    let (lo, hi) = range8(&corners.map(f64::from));
                    if hi < k.support.0 || lo > k.support.1 {
                        skipped_cells += 1;
                        return true;
                    }
                }
                sampled += 1;
                let dt = (tb - ta) * k.inv_ns;
                let tm = ta + 0.5 * dt;
                // (Through i64: one conversion instruction, not usize's four.)
                let p = [0, 1, 2].map(|a| geo.a0[a] - cell[a] as i64 as f64 + tm * geo.bd[a]);
                let q = [0, 1, 2].map(|a| dt * geo.bd[a]);
                // (bt.n < BATCH here: a full batch is flushed at once; the
                // mask drops the bounds checks.)
                let j = bt.n & (BATCH - 1);
                for (m, &c) in corners.iter().enumerate() {
                    bt.c[m][j] = c;
                }
                for a in 0..3 {
                    bt.p[a][j] = p[a];
                    bt.q[a][j] = q[a];
                }
                bt.ds[j] = dt * inv_unit;
                bt.t0[j] = ta;
                bt.n += 1;
                if bt.n == BATCH {
                    go = flush::<L, GREY>(&mut acc, bt, k, tf, &events, &mut ev);
                }
                go
            });
            go
        });
        if go {
            go = flush::<L, GREY>(&mut acc, bt, k, tf, &events, &mut ev);
        }
        if !go {
            counts[3] += 1;
        }
        for e in &events[ev..] {
            acc.line(e.1, e.2, GREY);
        }
        *px = acc.pixel();
    }
    counts[0] += sampled;
    counts[1] += skipped_cells;
    counts[2] += skipped_bricks;
}

/// Prepare the batch's crossings, then composite them in order (annotation
/// lines go in at their depth); false once the ray is opaque (the rest is
/// dropped). `L`: the kernel (0 portable, 1 AVX2+FMA, 2 AVX-512), never
/// above what `render_simd` found on this CPU.
#[inline(always)]
fn flush<const L: u8, const GREY: bool>(
    acc: &mut Acc,
    bt: &mut Batch,
    k: &Kernel,
    tf: &TfLookup,
    events: &[(f64, f64, [f64; 3])],
    ev: &mut usize,
) -> bool {
    let n = bt.n;
    bt.n = 0;
    let mut lines = |acc: &mut Acc, t0: f64| {
        while *ev < events.len() && events[*ev].0 <= t0 {
            acc.line(events[*ev].1, events[*ev].2, GREY);
            *ev += 1;
        }
    };
    #[cfg(target_arch = "x86_64")]
    if L == 2 {
        // SAFETY: L is 2 only in the AVX-512 instance, which runs after the
        // CPU check in `render_simd`.
        unsafe {
            if k.zero_inside {
                avx512_vr::prepare_batch::<true>(bt, k)
            } else {
                avx512_vr::prepare_batch::<false>(bt, k)
            }
            for j in (0..n).step_by(2) {
                let pair = avx512_vr::composite_pair::<GREY>(bt, j, k, tf);
                for (h, jj) in [j, j + 1].into_iter().enumerate().take(n - j) {
                    lines(acc, bt.t0[jj]);
                    avx512_vr::join(acc, pair, h);
                    if !go_ray(acc, GREY, k.t_stop) {
                        return false;
                    }
                }
            }
        }
        return true;
    }
    #[cfg(target_arch = "x86_64")]
    if L == 1 {
        // SAFETY: L is 1 only in the AVX2+FMA instance, which runs after the
        // CPU check in `simd_level`.
        unsafe {
            if k.zero_inside {
                avx::prepare_batch::<true>(bt, k)
            } else {
                avx::prepare_batch::<false>(bt, k)
            }
        }
    }
    if L == 0 {
        if k.zero_inside {
            prepare_batch::<true>(bt, k);
        } else {
            prepare_batch::<false>(bt, k);
        }
    }
    for j in 0..n {
        lines(acc, bt.t0[j]);
        let (w, off) = (&bt.w[j..], &bt.off[j..]);
        #[cfg(target_arch = "x86_64")]
        if L == 1 {
            // SAFETY: as said.
            unsafe { avx::composite::<GREY>(acc, bt.ds[j], k, tf, w, off) };
        }
        if L == 0 {
            composite::<GREY>(acc, bt.ds[j], k, tf, w, off);
        }
        if !go_ray(acc, GREY, k.t_stop) {
            return false;
        }
    }
    true
}

/// Whether a ray still transmits more than `t_stop` in some channel.
#[inline(always)]
fn go_ray(acc: &Acc, grey: bool, t_stop: f64) -> bool {
    let n = if grey { 1 } else { 3 };
    !acc.t[..n].iter().all(|&t| t < t_stop)
}

/// The trilinear interpolant of corner values `c` (order 000, 100, 010,
/// 110, 001, 101, 011, 111) at fractional coordinates `(x, y, z)`.
#[inline(always)]
fn trilinear(c: &[f64; 8], x: f64, y: f64, z: f64) -> f64 {
    let c00 = c[0] + (c[1] - c[0]) * x;
    let c10 = c[2] + (c[3] - c[2]) * x;
    let c01 = c[4] + (c[5] - c[4]) * x;
    let c11 = c[6] + (c[7] - c[6]) * x;
    let c0 = c00 + (c10 - c00) * y;
    let c1 = c01 + (c11 - c01) * y;
    c0 + (c1 - c0) * z
}

/// A cell's 8 vertex values (order 000, 100, 010, 110, 001, 101, 011, 111).
#[inline(always)]
fn corners(data: &BrickData, g: &BrickGeometry, base: usize) -> [f32; 8] {
    let (sx, sy) = (g.sx, g.sy);
    // One check for the cell's far corner, not one per corner.
    let v = &data.verts[base..base + sy + sx + 2];
    // SAFETY: every index is below the slice's length, sy + sx + 2.
    unsafe { [0, 1, sx, sx + 1, sy, sy + 1, sy + sx, sy + sx + 1].map(|i| *v.get_unchecked(i)) }
}

#[inline(always)]
fn range8(c: &[f64; 8]) -> (f64, f64) {
    let mut lo = c[0];
    let mut hi = c[0];
    for &x in &c[1..] {
        lo = fmin(lo, x);
        hi = if x > hi { x } else { hi };
    }
    (lo, hi)
}

/// Prepare every lane of a batch (lanes past `bt.n` hold stale crossings,
/// computed and never used), one crossing per lane: the interpolant at the
/// 4 nodes, then per sample the position `w` in its bin and the offset of
/// the bin's row (in f64s) in the kernel table (portable; the AVX one, 4
/// lanes per register, in scalar form without fused multiply-adds).
/// `ZERO`: zero lies inside the table, so the values themselves are needed
/// (exactly 0 in a cell of zeros, yt's `isnormal`).
#[inline(always)]
fn prepare_batch<const ZERO: bool>(bt: &mut Batch, k: &Kernel) {
    const B: usize = BATCH;
    let c = bt.c.map(|cm| cm.map(f64::from));
    let (p, q) = (&bt.p, &bt.q);
    let mut v = [[0.0; B]; 4];
    for (vi, &u) in v.iter_mut().zip(&k.nodes) {
        for j in 0..B {
            let fx = fmadd(u, q[0][j], p[0][j]);
            let fy = fmadd(u, q[1][j], p[1][j]);
            let fz = fmadd(u, q[2][j], p[2][j]);
            let lerp = |a: f64, b: f64, f: f64| fmadd(b - a, f, a);
            let c00 = lerp(c[0][j], c[1][j], fx);
            let c10 = lerp(c[2][j], c[3][j], fx);
            let c01 = lerp(c[4][j], c[5][j], fx);
            let c11 = lerp(c[6][j], c[7][j], fx);
            let val = lerp(lerp(c00, c10, fy), lerp(c01, c11, fy), fz);
            // The bin coordinate x = v / dbin + 1 - x0 / dbin is linear in
            // v, so it is interpolated from the nodes' (the weights sum to
            // 1), unless the values themselves are needed.
            vi[j] = if ZERO { val } else { fmadd(val, k.xs, k.xoff) };
        }
    }
    for s in 0..k.ns {
        let l = [0, 1, 2, 3].map(|i| k.lag[i * k.ns4 + s]);
        let (w, off) = (&mut bt.w[s * B..(s + 1) * B], &mut bt.off[s * B..(s + 1) * B]);
        for j in 0..B {
            let mut x = fmadd(l[3], v[3][j], fmadd(l[2], v[2][j], fmadd(l[1], v[1][j], l[0] * v[0][j])));
            let zero = ZERO && x.abs() < f64::MIN_POSITIVE;
            if ZERO {
                x = fmadd(x, k.xs, k.xoff);
            }
            let (f, wf) = crate::transfer::kernel_bin(x, zero, k.top);
            w[j] = wf;
            // SAFETY: f is an integer in [0, nbins] (`kernel_bin`).
            off[j] = unsafe { (f * 12.0).to_int_unchecked::<i32>() };
        }
    }
}

/// `a b + c`, unfused (the portable kernel).
#[inline(always)]
fn fmadd(a: f64, b: f64, c: f64) -> f64 {
    a * b + c
}

/// Composite one prepared crossing (portable): two interleaved chains of
/// transmittance products `P` and gathered emission `S = sum P e`, joined,
/// then `C += T S ds`, `T *= P`.
#[inline(always)]
fn composite<const GREY: bool>(acc: &mut Acc, ds: f64, k: &Kernel, tf: &TfLookup, wbuf: &[f64], obuf: &[i32]) {
    let rows = tf.rows.as_ptr() as *const f64;
    let step = |pr: &mut [f64; 4], sm: &mut [f64; 4], s: usize| {
        // SAFETY: offsets are 12 x a row index in [0, nbins]
        // (`prepare_batch`), so they point at a whole row.
        let e = unsafe { &*(rows.add(obuf[s * BATCH] as usize) as *const crate::transfer::KernelRow) }
            .eval(wbuf[s * BATCH]);
        let mut m = [0.0; 4];
        for ch in 0..4 {
            let e = e[ch];
            sm[ch] += pr[ch] * e;
            m[ch] = pos(1.0 - e * ds);
        }
        if GREY {
            m = [m[3]; 4];
        }
        for ch in 0..4 {
            pr[ch] *= m[ch];
        }
    };
    let (nb, na) = (k.ns / 2, k.ns - k.ns / 2);
    let (mut pa, mut sa, mut pb, mut sb) = ([1.0; 4], [0.0; 4], [1.0; 4], [0.0; 4]);
    for s in 0..nb {
        step(&mut pa, &mut sa, s);
        step(&mut pb, &mut sb, na + s);
    }
    if na > nb {
        step(&mut pa, &mut sa, nb);
    }
    for ch in 0..4 {
        let sum = (sa[ch] + pa[ch] * sb[ch]) * ds;
        acc.c[ch] += acc.t[ch] * sum;
        acc.t[ch] *= pa[ch] * pb[ch];
    }
}

/// What the ray caster shades with: one field through a colour transfer
/// function's lookup, or the fields of a multivariate function.
pub enum Shading<'a> {
    Color { volume: &'a Volume, tf: &'a TfLookup },
    Multi { fields: Vec<&'a Volume>, tf: &'a crate::transfer::multi::MultiVariate, light: Option<Light> },
}

/// Gradient lighting (no shadows): emission is shaded by the angle between
/// the first field's gradient and the light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    /// Unit vector towards the light, world coordinates.
    pub dir: DVec3,
    /// Per-channel strength of the diffuse term.
    pub rgb: [f64; 3],
    /// yt 4.4.3's model (`--yt-light`): finite differences over 0.05 of a
    /// cell, emission `(1 - b) E (1 + dot L)` (quadratic in the table), grey
    /// absorption by the sum of the colour emissions. Else the sound one:
    /// the trilinear interpolant's exact gradient in physical units,
    /// emission `E ds (1 + dot L)` (clamped at 0), absorption unchanged.
    pub yt: bool,
}

impl Light {
    /// The unit direction of decreasing values (`-grad/|grad|`, 0 where the
    /// gradient vanishes) of the trilinear interpolant of corner values `c`
    /// (order 000, 100, 010, 110, 001, 101, 011, 111) at fractional
    /// coordinates `f`; `ih` are the inverse cell widths.
    #[inline]
    fn normal(&self, c: &[f64; 8], f: [f64; 3], ih: [f64; 3]) -> DVec3 {
        let tri = |x: f64, y: f64, z: f64| trilinear(c, x, y, z);
        let g = if self.yt {
            // yt's eval_gradient: steps of 0.05 in the cell's fractions; at
            // the lower edge the lower point is 0, not f - 0.05.
            let mut g = [0.0; 3];
            for a in 0..3 {
                let (lo, hi) = if f[a] >= 0.95 {
                    (f[a] - 0.05, f[a])
                } else if f[a] <= 0.05 {
                    (0.0, f[a] + 0.05)
                } else {
                    (f[a] - 0.05, f[a] + 0.05)
                };
                let (mut pl, mut ph) = (f, f);
                pl[a] = lo;
                ph[a] = hi;
                g[a] = (tri(ph[0], ph[1], ph[2]) - tri(pl[0], pl[1], pl[2])) / (hi - lo);
            }
            DVec3::from_array(g)
        } else {
            let [x, y, z] = f;
            let (dx, dy, dz) = (
                (1.0 - y) * (1.0 - z) * (c[1] - c[0])
                    + y * (1.0 - z) * (c[3] - c[2])
                    + (1.0 - y) * z * (c[5] - c[4])
                    + y * z * (c[7] - c[6]),
                (1.0 - x) * (1.0 - z) * (c[2] - c[0])
                    + x * (1.0 - z) * (c[3] - c[1])
                    + (1.0 - x) * z * (c[6] - c[4])
                    + x * z * (c[7] - c[5]),
                (1.0 - x) * (1.0 - y) * (c[4] - c[0])
                    + x * (1.0 - y) * (c[5] - c[1])
                    + (1.0 - x) * y * (c[6] - c[2])
                    + x * y * (c[7] - c[3]),
            );
            DVec3::new(dx * ih[0], dy * ih[1], dz * ih[2])
        };
        let n = g.length();
        if n > 0.0 && n.is_finite() {
            -g / n
        } else {
            DVec3::ZERO
        }
    }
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

/// Render with either kind of [`Shading`].
pub fn render_shaded(
    sh: &Shading,
    lens: &dyn Lens,
    opt: &RenderOptions,
    rect: PixelRect,
    lines: Option<&crate::annotate::LineSet>,
) -> crate::error::Result<PartialImage> {
    match sh {
        Shading::Color { volume, tf } => render_counted(volume, lens, tf, opt, rect, None, lines),
        Shading::Multi { fields, tf, light } => render_multi(fields, lens, tf, light.as_ref(), opt, rect, lines),
    }
}

/// One table a multivariate sample reads, as empty-space skipping tests it:
/// the table is 0 where its field's values miss its live interval, or
/// where its weight table's field misses that table's.
#[derive(Clone, Copy, Debug)]
struct TableTest {
    field: usize,
    live: Option<(f64, f64)>,
    weight: Option<(usize, Option<(f64, f64)>)>,
}

impl TableTest {
    /// The table is exactly 0 wherever field `f` lies in `range(f)`.
    fn dead(&self, range: &impl Fn(usize) -> (f64, f64)) -> bool {
        let miss = |f: usize, live: Option<(f64, f64)>| {
            let (lo, hi) = range(f);
            live.is_none_or(|(a, b)| hi <= a || lo >= b)
        };
        miss(self.field, self.live) || self.weight.is_some_and(|(f, l)| miss(f, l))
    }

    /// No cell inside these ranges can find the table dead.
    fn inside(&self, range: &impl Fn(usize) -> (f64, f64)) -> bool {
        let within = |f: usize, live: Option<(f64, f64)>| {
            let (lo, hi) = range(f);
            live.is_some_and(|(a, b)| lo > a && hi < b)
        };
        within(self.field, self.live) && self.weight.is_none_or(|(f, l)| within(f, l))
    }
}

/// Empty-space skipping and early termination of a multivariate render.
///
/// **Skipping** (exact): a sample whose read tables (R, G, B, plus A with
/// grey opacity or channels 3-5 with extinction) are all 0 changes
/// nothing, lit or not. A table is 0 where its field misses its
/// [`FieldTable::live`](crate::transfer::multi::FieldTable::live) interval
/// or its weight table's does; the samples of a cell lie in its 8 corners'
/// range (trilinear interpolation). Bricks where any field has a NaN or
/// infinite vertex value are never skipped (`0 * NaN` is NaN).
///
/// **Termination** (bounded): with per-channel absorption, non-negative
/// tables and weight fields, and each sample's `j = e ds` below 1, what the
/// rest of a ray adds to channel `c` is at most `T_c` (times the largest
/// shading factor `1 + |rgb|` of a sound-model light), so a ray stops once
/// every `T_c` is below `eps` over that factor. Grey opacity (emission and
/// absorption from independent tables: no bound), emission-only functions
/// and yt's light model never stop early.
struct MultiWork {
    coverage: Option<Vec<Coverage>>,
    tests: Vec<TableTest>,
    /// The fields the tests read.
    fields: Vec<usize>,
    t_stop: f64,
}

impl MultiWork {
    fn new(
        fields: &[&Volume],
        tf: &crate::transfer::multi::MultiVariate,
        light: Option<&Light>,
        opt: &RenderOptions,
    ) -> Self {
        let mut chans = vec![0, 1, 2];
        if tf.grey_opacity {
            chans.push(3);
        } else if tf.extinction {
            chans.extend([3, 4, 5]);
        }
        let mut tables: Vec<usize> = chans.iter().map(|&c| tf.channels[c]).collect();
        tables.sort_unstable();
        tables.dedup();
        let tests: Vec<TableTest> = tables
            .iter()
            .map(|&t| {
                let ft = &tf.tables[t];
                TableTest {
                    field: ft.field,
                    live: ft.live(),
                    weight: ft.weight_table.map(|w| (tf.tables[w].field, tf.tables[w].live())),
                }
            })
            .collect();
        let mut used: Vec<usize> =
            tests.iter().flat_map(|t| [Some(t.field), t.weight.map(|w| w.0)]).flatten().collect();
        used.sort_unstable();
        used.dedup();
        let ranges: Vec<&[(f32, f32, bool)]> = fields.iter().map(|f| f.vertex_ranges()).collect();
        let finite_tables = tf.tables.iter().all(|t| t.y.iter().all(|y| y.is_finite()));
        let coverage = (opt.skip_empty && finite_tables).then(|| {
            (0..fields[0].data.len())
                .map(|b| {
                    let finite = ranges.iter().all(|r| !r[b].2 && r[b].0.is_finite() && r[b].1.is_finite());
                    let range = |f: usize| (ranges[f][b].0 as f64, ranges[f][b].1 as f64);
                    if !finite || tests.iter().any(|t| t.inside(&range)) {
                        Coverage::Full
                    } else if tests.iter().all(|t| t.dead(&range)) {
                        Coverage::Empty
                    } else {
                        Coverage::Partial
                    }
                })
                .collect()
        });
        let non_negative = tf.tables.iter().all(|t| t.y.iter().all(|&y| y >= 0.0))
            && tf.tables.iter().filter_map(|t| t.weight_field).all(|w| ranges[w].iter().all(|r| !r.2 && r.0 >= 0.0));
        let bounded = !tf.emission_only && !tf.grey_opacity && non_negative && !light.is_some_and(|l| l.yt);
        let shade = light.map_or(1.0, |l| 1.0 + l.rgb.iter().fold(0.0f64, |m, c| m.max(c.abs())));
        let t_stop = match opt.early_termination {
            Some(eps) if eps > 0.0 && bounded => eps / shade,
            _ => 0.0,
        };
        MultiWork { coverage, tests, fields: used, t_stop }
    }
}

/// Crossings a multivariate ray records before compositing them (then, if
/// the ray is not yet opaque, the walk goes on).
const MULTI_CHUNK: usize = 16;

/// Render with a multivariate transfer function ([`crate::transfer::multi`]):
/// `fields[i]` holds the vertex values of the function's field `i`, all
/// built on one kd-tree. The traversal and the cell crossings are the
/// single-field path's; per crossing every field's interpolant is a cubic
/// along the ray, and every sample evaluates the tables. Empty-space
/// skipping and early termination as [`MultiWork`] states. Portable code
/// (no SIMD path): bit-identical for any thread count.
pub fn render_multi(
    fields: &[&Volume],
    lens: &dyn Lens,
    tf: &crate::transfer::multi::MultiVariate,
    light: Option<&Light>,
    opt: &RenderOptions,
    rect: PixelRect,
    lines: Option<&crate::annotate::LineSet>,
) -> crate::error::Result<PartialImage> {
    let mut img = PartialImage::try_clear(rect)?;
    let lines = lines.filter(|l| !l.segments.is_empty());
    let Some(first) = fields.first() else {
        return Err(crate::error::Error::invalid("a multivariate render needs at least one field"));
    };
    if fields.len() != tf.fields.len() || fields.iter().any(|f| f.data.len() != first.data.len()) {
        return Err(crate::error::Error::invalid("multivariate render: the fields' bricks differ"));
    }
    if rect.is_empty() || (first.tree.bricks.is_empty() && lines.is_none()) {
        return Ok(img);
    }
    let work = MultiWork::new(fields, tf, light, opt);
    let ns = opt.samples_per_cell.max(1);
    let inv_ns = 1.0 / ns as f64;
    let nf = fields.len();
    let grey = tf.grey_opacity;
    img.pixels.par_chunks_mut(rect.w).enumerate().for_each(|(r, row)| {
        let image_row = rect.y0 + r;
        let mut counts = [0u64; 4];
        let mut st = MultiRay {
            crossings: Vec::with_capacity(MULTI_CHUNK * nf),
            lit: Vec::new(),
            events: Vec::new(),
            ev: 0,
            dvs: vec![0.0; nf],
            d: vec![[0.0f64; 3]; nf],
            v: vec![0.0; tf.tables.len()],
            acc: Acc::START,
        };
        let mut cell_ranges = vec![(0.0, 0.0); nf];
        for (c, px) in row.iter_mut().enumerate() {
            let ray = lens.ray(image_row, rect.x0 + c);
            let inv_unit = match opt.path_unit {
                PathUnit::Code => 1.0,
                PathUnit::Depth => 1.0 / (ray.t_max - ray.t_min),
            };
            st.crossings.clear();
            st.lit.clear();
            st.events.clear();
            if let Some(l) = lines {
                l.events(lens, image_row, rect.x0 + c, &mut st.events);
            }
            st.ev = 0;
            st.acc = Acc::START;
            let mut go = true;
            let inv_d = DVec3::ONE / ray.dir;
            let tree = &first.tree;
            tree.traverse_while(ray.origin, ray.dir, inv_d, ray.t_min, ray.t_max, |b, t0, t1| {
                let cov = work.coverage.as_ref().map_or(Coverage::Full, |c| c[b]);
                if cov == Coverage::Empty {
                    counts[2] += 1;
                    return true;
                }
                let info = &tree.bricks[b];
                let geo = BrickGeometry::new(tree, info, ray.origin, ray.dir);
                march_while(tree, info, ray.origin, ray.dir, inv_d, t0, t1, |cell, ta, tb| {
                    if cov == Coverage::Partial {
                        let base = cell[0] + geo.sx * cell[1] + geo.sy * cell[2];
                        for &f in &work.fields {
                            cell_ranges[f] = range8(&corners(&fields[f].data[b], &geo, base).map(f64::from));
                        }
                        if work.tests.iter().all(|t| t.dead(&|f| cell_ranges[f])) {
                            counts[1] += 1;
                            return true;
                        }
                    }
                    for f in fields {
                        st.crossings.push(crossing(&f.data[b], &geo, cell, ta, tb, inv_ns, inv_unit));
                    }
                    if light.is_some() {
                        st.lit.push(cell_frame(&first.data[b], &geo, cell, ta, tb, inv_ns));
                    }
                    if st.crossings.len() == MULTI_CHUNK * nf {
                        go = st.composite(tf, light, ns, grey, work.t_stop, &mut counts[0]);
                    }
                    go
                });
                go
            });
            if go {
                go = st.composite(tf, light, ns, grey, work.t_stop, &mut counts[0]);
            }
            if !go {
                counts[3] += 1;
            }
            for ev in &st.events[st.ev..] {
                st.acc.line(ev.1, ev.2, grey);
            }
            *px = st.acc.pixel();
        }
        for (a, n) in KERNEL_COUNTS.iter().zip(counts) {
            a.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
        }
        ROWS_RENDERED.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    });
    Ok(img)
}

/// One multivariate ray's state: the crossings recorded and not yet
/// composited (every field's per crossing), the lit frames, the annotation
/// events and the accumulator.
struct MultiRay {
    crossings: Vec<Crossing>,
    /// Lit renders: per crossing, field 0's corners, the fractional
    /// coordinates of sample 0 and their step, and the inverse cell widths.
    lit: Vec<([f64; 8], [f64; 3], [f64; 3], [f64; 3])>,
    events: Vec<(f64, f64, [f64; 3])>,
    ev: usize,
    dvs: Vec<f64>,
    d: Vec<[f64; 3]>,
    v: Vec<f64>,
    acc: Acc,
}

impl MultiRay {
    /// Composite the recorded crossings in order (adding them to
    /// `sampled`) and clear them; false once every channel's transmittance
    /// is below `t_stop` (the rest is dropped).
    fn composite(
        &mut self,
        tf: &crate::transfer::multi::MultiVariate,
        light: Option<&Light>,
        ns: usize,
        grey: bool,
        t_stop: f64,
        sampled: &mut u64,
    ) -> bool {
        let nf = self.dvs.len();
        let mut e = [0.0f64; 6];
        let MultiRay { crossings, lit, events, ev, dvs, d, v, acc } = self;
        let mut go = true;
        for (gi, group) in crossings.chunks_exact(nf).enumerate() {
            let x0 = &group[0];
            while *ev < events.len() && events[*ev].0 <= x0.t0 {
                acc.line(events[*ev].1, events[*ev].2, grey);
                *ev += 1;
            }
            for (f, x) in group.iter().enumerate() {
                dvs[f] = x.a[0];
                d[f] = [x.a[1], x.a[2], x.a[3]];
            }
            let ds = x0.ds;
            *sampled += 1;
            for u in 0..ns {
                tf.eval(dvs, v, &mut e);
                for f in 0..nf {
                    dvs[f] += d[f][0];
                    d[f][0] += d[f][1];
                    d[f][1] += d[f][2];
                }
                if let Some(l) = light {
                    let (corners, p, q, ih) = &lit[gi];
                    let fr = [0, 1, 2].map(|a| p[a] + u as f64 * q[a]);
                    let dot = l.dir.dot(l.normal(corners, fr, *ih));
                    lit_sample(acc, &e, ds, dot, l, grey);
                    continue;
                }
                if tf.emission_only {
                    for ch in 0..3 {
                        acc.c[ch] += e[ch] * ds;
                    }
                    continue;
                }
                if grey {
                    let w = acc.t[0] * ds;
                    for ch in 0..3 {
                        acc.c[ch] += w * e[ch];
                    }
                    let a = pos(1.0 - e[3] * ds);
                    for ch in 0..4 {
                        acc.t[ch] *= a;
                    }
                } else {
                    for ch in 0..3 {
                        let j = e[ch] * ds;
                        // Extinction never amplifies: a negative density
                        // (extrapolated vertex values without ghost
                        // zones) gives no scattering, not gain.
                        let k = if tf.extinction { ((e[ch] + e[ch + 3].max(0.0)) * ds).max(0.0) } else { j };
                        acc.c[ch] += acc.t[ch] * j;
                        acc.t[ch] *= pos(1.0 - k);
                    }
                }
            }
            if !go_ray(acc, grey, t_stop) {
                go = false;
                break;
            }
        }
        crossings.clear();
        lit.clear();
        go
    }
}

/// One lit sample (see [`Light`]), front to back.
#[inline]
fn lit_sample(acc: &mut Acc, e: &[f64; 6], ds: f64, dot: f64, l: &Light, grey: bool) {
    let shade = |c: usize| 1.0 + dot * l.rgb[c];
    if l.yt {
        if grey {
            let b = pos(1.0 - ds * (e[0] + e[1] + e[2]));
            for c in 0..3 {
                acc.c[c] += acc.t[0] * (1.0 - b) * e[c] * shade(c);
            }
            for c in 0..4 {
                acc.t[c] *= b;
            }
        } else {
            for c in 0..3 {
                let b = pos(1.0 - ds * e[c]);
                acc.c[c] += acc.t[c] * (1.0 - b) * e[c] * shade(c);
                acc.t[c] *= b;
            }
        }
    } else if grey {
        let w = acc.t[0] * ds;
        for c in 0..3 {
            acc.c[c] += w * e[c] * pos(shade(c));
        }
        let a = pos(1.0 - e[3] * ds);
        for c in 0..4 {
            acc.t[c] *= a;
        }
    } else {
        for c in 0..3 {
            let j = e[c] * ds;
            acc.c[c] += acc.t[c] * j * pos(shade(c));
            acc.t[c] *= pos(1.0 - j);
        }
    }
}

/// Field 0's corner values of a cell, the fractional coordinates of the
/// crossing's first sample and their step per sample, and the inverse cell
/// widths (for lighting; the same sample positions as [`crossing`]).
#[inline]
fn cell_frame(
    data: &BrickData,
    g: &BrickGeometry,
    cell: [usize; 3],
    t0: f64,
    t1: f64,
    inv_ns: f64,
) -> ([f64; 8], [f64; 3], [f64; 3], [f64; 3]) {
    let base = cell[0] + g.sx * cell[1] + g.sy * cell[2];
    let v = &data.verts[base..base + g.sy + g.sx + 2];
    let (sx, sy) = (g.sx, g.sy);
    let c = [v[0], v[1], v[sx], v[sx + 1], v[sy], v[sy + 1], v[sy + sx], v[sy + sx + 1]].map(|x| x as f64);
    let dt = (t1 - t0) * inv_ns;
    let tm = t0 + 0.5 * dt;
    let p = [0, 1, 2].map(|a| g.a0[a] - cell[a] as f64 + tm * g.bd[a]);
    let q = [0, 1, 2].map(|a| dt * g.bd[a]);
    (c, p, q, g.ih)
}

/// Accumulated colour and transmittance in four lanes (R, G, B, and alpha
/// or unused), the layout the SIMD path keeps in one register.
#[derive(Clone, Copy)]
#[repr(C, align(32))]
pub(crate) struct Acc {
    c: [f64; 4],
    t: [f64; 4],
}

impl Acc {
    /// An annotation line of coverage `a` and colour `rgb` in front of what
    /// follows: `C += T a rgb`, `T *= 1 - a`.
    #[inline]
    fn line(&mut self, a: f64, rgb: [f64; 3], grey: bool) {
        for ch in 0..3 {
            let t = if grey { self.t[0] } else { self.t[ch] };
            self.c[ch] += t * a * rgb[ch];
        }
        for ch in 0..4 {
            self.t[ch] *= 1.0 - a;
        }
    }

    const START: Acc = Acc { c: [0.0; 4], t: [1.0; 4] };

    fn pixel(&self) -> Pixel {
        Pixel {
            c: [self.c[0] as f32, self.c[1] as f32, self.c[2] as f32],
            t: [self.t[0] as f32, self.t[1] as f32, self.t[2] as f32],
        }
    }
}

/// The interpolant of a register of crossings at the kernel's 4 nodes
/// (`c`: corner values, `p`: first-sample coordinates, `q`: their step),
/// as bin coordinates unless `ZERO`, with one vector width's intrinsics:
/// the AVX2 and AVX-512 preparations' common part.
#[cfg(target_arch = "x86_64")]
macro_rules! node_values {
    ($fmadd:ident, $sub:ident, $set1:ident, $c:expr, $p:expr, $q:expr, $k:expr, $xs:expr, $xoff:expr, $zero:expr) => {{
        let (c, p, q) = (&$c, &$p, &$q);
        let d = [$sub(c[1], c[0]), $sub(c[3], c[2]), $sub(c[5], c[4]), $sub(c[7], c[6])];
        $k.nodes.map(|u| {
            let u = $set1(u);
            let fx = $fmadd(u, q[0], p[0]);
            let fy = $fmadd(u, q[1], p[1]);
            let fz = $fmadd(u, q[2], p[2]);
            let c00 = $fmadd(d[0], fx, c[0]);
            let c10 = $fmadd(d[1], fx, c[2]);
            let c01 = $fmadd(d[2], fx, c[4]);
            let c11 = $fmadd(d[3], fx, c[6]);
            let c0 = $fmadd($sub(c10, c00), fy, c00);
            let c1 = $fmadd($sub(c11, c01), fy, c01);
            let val = $fmadd($sub(c1, c0), fz, c0);
            if $zero {
                val
            } else {
                $fmadd(val, $xs, $xoff)
            }
        })
    }};
}

/// AVX2 + FMA compositing: the four lanes of a transfer-function row and of
/// the accumulator live in one 256-bit register. The same arithmetic as the
/// portable path except that multiply-adds are fused (rounding only).
/// Macros, not closures: the intrinsics must inline into the AVX2
/// functions.
#[cfg(target_arch = "x86_64")]
mod avx {
    use super::{Acc, Batch, Kernel, BATCH};
    use crate::transfer::TfLookup;
    use std::arch::x86_64::*;

    /// The portable `prepare_batch` with 4 crossings per register.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(super) unsafe fn prepare_batch<const ZERO: bool>(bt: &mut Batch, k: &Kernel) {
        let (xs, xoff, top) = (_mm256_set1_pd(k.xs), _mm256_set1_pd(k.xoff), _mm256_set1_pd(k.top));
        let one = _mm256_set1_pd(1.0);
        let twelve = _mm256_set1_pd(12.0);
        let absmask = _mm256_castsi256_pd(_mm256_set1_epi64x(i64::MAX));
        let tiny = _mm256_set1_pd(f64::MIN_POSITIVE);
        let (w, off) = (bt.w.as_mut_ptr(), bt.off.as_mut_ptr());
        for o in (0..BATCH).step_by(4) {
            macro_rules! ld {
                ($a:expr) => {
                    _mm256_loadu_pd($a.as_ptr().add(o))
                };
            }
            let c = [0, 1, 2, 3, 4, 5, 6, 7].map(|m| _mm256_cvtps_pd(_mm_loadu_ps(bt.c[m].as_ptr().add(o))));
            let (p, q) = ([ld!(bt.p[0]), ld!(bt.p[1]), ld!(bt.p[2])], [ld!(bt.q[0]), ld!(bt.q[1]), ld!(bt.q[2])]);
            let v = node_values!(_mm256_fmadd_pd, _mm256_sub_pd, _mm256_set1_pd, c, p, q, k, xs, xoff, ZERO);
            for s in 0..k.ns {
                let l = |i: usize| _mm256_set1_pd(*k.lag.get_unchecked(i * k.ns4 + s));
                let mut x = _mm256_fmadd_pd(
                    l(3),
                    v[3],
                    _mm256_fmadd_pd(l(2), v[2], _mm256_fmadd_pd(l(1), v[1], _mm256_mul_pd(l(0), v[0]))),
                );
                let mut small = _mm256_setzero_pd();
                if ZERO {
                    small = _mm256_cmp_pd(_mm256_and_pd(x, absmask), tiny, _CMP_LT_OQ);
                    x = _mm256_fmadd_pd(x, xs, xoff);
                }
                // At or below x0 (and NaN): row 0; at or above x1: row nbins.
                x = _mm256_and_pd(_mm256_cmp_pd(x, one, _CMP_GT_OQ), x);
                x = _mm256_andnot_pd(small, _mm256_min_pd(x, top));
                let f = _mm256_floor_pd(x);
                let at = s * BATCH + o;
                _mm256_storeu_pd(w.add(at), _mm256_sub_pd(x, f));
                _mm_storeu_si128(off.add(at) as *mut __m128i, _mm256_cvttpd_epi32(_mm256_mul_pd(f, twelve)));
            }
        }
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(super) unsafe fn composite<const GREY: bool>(
        acc: &mut Acc,
        ds: f64,
        k: &Kernel,
        tf: &TfLookup,
        wbuf: &[f64],
        obuf: &[i32],
    ) {
        let rows = tf.rows.as_ptr() as *const f64;
        let dsv = _mm256_set1_pd(ds);
        let one = _mm256_set1_pd(1.0);
        let zero = _mm256_setzero_pd();
        macro_rules! step {
            ($pr:ident, $sm:ident, $s:expr) => {{
                let s: usize = $s;
                let w = _mm256_set1_pd(*wbuf.get_unchecked(s * BATCH));
                let r = rows.add(*obuf.get_unchecked(s * BATCH) as usize);
                let e = _mm256_fmadd_pd(
                    _mm256_fmadd_pd(_mm256_load_pd(r.add(8)), w, _mm256_load_pd(r.add(4))),
                    w,
                    _mm256_load_pd(r),
                );
                let mut m = _mm256_max_pd(_mm256_fnmadd_pd(e, dsv, one), zero);
                if GREY {
                    m = _mm256_permute4x64_pd(m, 0xFF);
                }
                $sm = _mm256_fmadd_pd($pr, e, $sm);
                $pr = _mm256_mul_pd($pr, m);
            }};
        }
        let (nb, na) = (k.ns / 2, k.ns - k.ns / 2);
        let (mut pa, mut sa, mut pb, mut sb) = (one, zero, one, zero);
        for s in 0..nb {
            step!(pa, sa, s);
            step!(pb, sb, na + s);
        }
        if na > nb {
            step!(pa, sa, nb);
        }
        let mut ct = _mm256_load_pd(acc.c.as_ptr());
        let mut tt = _mm256_load_pd(acc.t.as_ptr());
        ct = _mm256_fmadd_pd(tt, _mm256_mul_pd(_mm256_fmadd_pd(pa, sb, sa), dsv), ct);
        tt = _mm256_mul_pd(tt, _mm256_mul_pd(pa, pb));
        _mm256_store_pd(acc.c.as_mut_ptr(), ct);
        _mm256_store_pd(acc.t.as_mut_ptr(), tt);
    }
}

/// The AVX-512 kernel: the batch's 8 crossings in one register for the
/// preparation, and two crossings at a time in the compositing (crossing j
/// in the low 4 lanes, j + 1 in the high 4), with per lane the same
/// operations as [`avx`], so the same bits: half the instructions.
#[cfg(target_arch = "x86_64")]
mod avx512_vr {
    use super::{Acc, Batch, Kernel, BATCH};
    use crate::transfer::TfLookup;
    use std::arch::x86_64::*;

    /// [`super::avx::prepare_batch`] with the batch's 8 crossings in one
    /// register.
    #[target_feature(enable = "avx512f,avx2,fma")]
    #[inline]
    pub(super) unsafe fn prepare_batch<const ZERO: bool>(bt: &mut Batch, k: &Kernel) {
        let (xs, xoff, top) = (_mm512_set1_pd(k.xs), _mm512_set1_pd(k.xoff), _mm512_set1_pd(k.top));
        let one = _mm512_set1_pd(1.0);
        let twelve = _mm512_set1_pd(12.0);
        let tiny = _mm512_set1_pd(f64::MIN_POSITIVE);
        let (w, off) = (bt.w.as_mut_ptr(), bt.off.as_mut_ptr());
        let c = [0, 1, 2, 3, 4, 5, 6, 7].map(|m| _mm512_cvtps_pd(_mm256_loadu_ps(bt.c[m].as_ptr())));
        let ld = |a: &[f64; BATCH]| _mm512_loadu_pd(a.as_ptr());
        let (p, q) = ([ld(&bt.p[0]), ld(&bt.p[1]), ld(&bt.p[2])], [ld(&bt.q[0]), ld(&bt.q[1]), ld(&bt.q[2])]);
        let v = node_values!(_mm512_fmadd_pd, _mm512_sub_pd, _mm512_set1_pd, c, p, q, k, xs, xoff, ZERO);
        for s in 0..k.ns {
            let l = |i: usize| _mm512_set1_pd(*k.lag.get_unchecked(i * k.ns4 + s));
            let mut x = _mm512_fmadd_pd(
                l(3),
                v[3],
                _mm512_fmadd_pd(l(2), v[2], _mm512_fmadd_pd(l(1), v[1], _mm512_mul_pd(l(0), v[0]))),
            );
            let mut keep: __mmask8 = 0xFF;
            if ZERO {
                keep = _mm512_cmp_pd_mask(_mm512_abs_pd(x), tiny, _CMP_NLT_UQ);
                x = _mm512_fmadd_pd(x, xs, xoff);
            }
            // At or below x0 (and NaN): row 0; at or above x1: row nbins.
            x = _mm512_maskz_mov_pd(_mm512_cmp_pd_mask(x, one, _CMP_GT_OQ), x);
            x = _mm512_maskz_min_pd(keep, x, top);
            let f = _mm512_roundscale_pd::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(x);
            let at = s * BATCH;
            _mm512_storeu_pd(w.add(at), _mm512_sub_pd(x, f));
            _mm256_storeu_si256(off.add(at) as *mut __m256i, _mm512_cvttpd_epi32(_mm512_mul_pd(f, twelve)));
        }
    }

    /// Composite crossings `j` and `j + 1` of a prepared batch (`j + 1`
    /// may be a stale lane, computed and never joined): per half the two
    /// interleaved chains of [`super::avx::composite`], returned as
    /// (gathered emission x ds, transmittance) for [`join`].
    #[target_feature(enable = "avx512f,avx2,fma")]
    #[inline]
    pub(super) unsafe fn composite_pair<const GREY: bool>(
        bt: &Batch,
        j: usize,
        k: &Kernel,
        tf: &TfLookup,
    ) -> (__m512d, __m512d) {
        let rows = tf.rows.as_ptr() as *const f64;
        let (wbuf, obuf) = (bt.w.as_ptr().add(j), bt.off.as_ptr().add(j));
        let dsv = _mm512_insertf64x4::<1>(_mm512_set1_pd(bt.ds[j]), _mm256_set1_pd(bt.ds[j + 1]));
        let one = _mm512_set1_pd(1.0);
        let zero = _mm512_setzero_pd();
        let spread = _mm512_set_epi64(1, 1, 1, 1, 0, 0, 0, 0);
        macro_rules! step {
            ($pr:ident, $sm:ident, $s:expr) => {{
                let s: usize = $s;
                // Lanes 0 and 1 of the 8 read (the batch has a sample of
                // padding) are crossings j and j + 1.
                let w = _mm512_permutexvar_pd(spread, _mm512_loadu_pd(wbuf.add(s * BATCH)));
                let ra = rows.add(*obuf.add(s * BATCH) as usize);
                let rb = rows.add(*obuf.add(s * BATCH + 1) as usize);
                let row = |o: usize| {
                    _mm512_insertf64x4::<1>(
                        _mm512_castpd256_pd512(_mm256_load_pd(ra.add(o))),
                        _mm256_load_pd(rb.add(o)),
                    )
                };
                let e = _mm512_fmadd_pd(_mm512_fmadd_pd(row(8), w, row(4)), w, row(0));
                let mut m = _mm512_max_pd(_mm512_fnmadd_pd(e, dsv, one), zero);
                if GREY {
                    m = _mm512_permutex_pd::<0xFF>(m);
                }
                $sm = _mm512_fmadd_pd($pr, e, $sm);
                $pr = _mm512_mul_pd($pr, m);
            }};
        }
        let (nb, na) = (k.ns / 2, k.ns - k.ns / 2);
        let (mut pa, mut sa, mut pb, mut sb) = (one, zero, one, zero);
        for s in 0..nb {
            step!(pa, sa, s);
            step!(pb, sb, na + s);
        }
        if na > nb {
            step!(pa, sa, nb);
        }
        (_mm512_mul_pd(_mm512_fmadd_pd(pa, sb, sa), dsv), _mm512_mul_pd(pa, pb))
    }

    /// `C += T S`, `T *= P` with half `h` of a [`composite_pair`].
    #[target_feature(enable = "avx512f,avx2,fma")]
    #[inline]
    pub(super) unsafe fn join(acc: &mut Acc, (sum, prod): (__m512d, __m512d), h: usize) {
        let (sum, prod) = if h == 0 {
            (_mm512_castpd512_pd256(sum), _mm512_castpd512_pd256(prod))
        } else {
            (_mm512_extractf64x4_pd::<1>(sum), _mm512_extractf64x4_pd::<1>(prod))
        };
        let ct = _mm256_load_pd(acc.c.as_ptr());
        let tt = _mm256_load_pd(acc.t.as_ptr());
        _mm256_store_pd(acc.c.as_mut_ptr(), _mm256_fmadd_pd(tt, sum, ct));
        _mm256_store_pd(acc.t.as_mut_ptr(), _mm256_mul_pd(tt, prod));
    }
}

/// One cell crossing: the interpolated value at sample 0 and its first,
/// second and third forward differences (the interpolant is a cubic along
/// the ray); `ds` is the path length per sample.
#[derive(Clone, Copy)]
struct Crossing {
    a: [f64; 4],
    ds: f64,
    /// Where the crossing starts along the ray (orders line events).
    t0: f64,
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
}

impl Default for ProjectOptions {
    fn default() -> Self {
        ProjectOptions { method: ProjectMethod::Integrate, interpolate: None }
    }
}

/// Line integrals over `rect`: per pixel `(sum f w dl, sum w dl)` (`w = 1` without a weight).
pub fn project(field: &Volume, weight: Option<&Volume>, lens: &dyn Lens, rect: PixelRect) -> Vec<[f64; 2]> {
    project_with(field, weight, lens, rect, ProjectOptions::default())
}

/// [`project`] with a method and optional interpolation: per pixel
/// `(sum f w dl, sum w dl)`, or `(max f, 1)` / `(min f, 1)` (`(0, 0)` where
/// the ray meets no data), over the samples or the cells.
///
/// Non-finite values (NaN, infinities, values beyond float32) and their
/// weights are left out.
pub fn project_with(
    field: &Volume,
    weight: Option<&Volume>,
    lens: &dyn Lens,
    rect: PixelRect,
    po: ProjectOptions,
) -> Vec<[f64; 2]> {
    let mut out = vec![[0.0f64; 2]; rect.area()];
    if rect.is_empty() {
        return out;
    }
    if po.method == ProjectMethod::Integrate && po.interpolate.is_none() {
        project_cells(field, weight, lens, rect, &mut out);
        return out;
    }
    out.par_chunks_mut(rect.w).enumerate().for_each(|(r, row)| {
        for (c, px) in row.iter_mut().enumerate() {
            let ray = lens.ray(rect.y0 + r, rect.x0 + c);
            let inv_d = DVec3::ONE / ray.dir;
            let (mut num, mut den) = (0.0f64, 0.0f64);
            let mut ext: Option<f64> = None;
            let mut take = |f: f64, w: f64, dl: f64| {
                if !f.is_finite() || !w.is_finite() {
                    return;
                }
                match po.method {
                    ProjectMethod::Integrate => {
                        num += f * w * dl;
                        den += w * dl;
                    }
                    ProjectMethod::Max => ext = Some(ext.map_or(f, |e| e.max(f))),
                    ProjectMethod::Min => ext = Some(ext.map_or(f, |e| e.min(f))),
                }
            };
            field.tree.traverse(ray.origin, ray.dir, inv_d, ray.t_min, ray.t_max, |b, t0, t1| {
                let info = &field.tree.bricks[b];
                let fd = &field.data[b];
                let wd = weight.map(|w| &w.data[b]);
                let n = [0, 1, 2].map(|a| info.cells.extent(a) as usize);
                match po.interpolate {
                    None => march(&field.tree, info, ray.origin, ray.dir, inv_d, t0, t1, |cell, ta, tb| {
                        let i = cell[0] + n[0] * (cell[1] + n[1] * cell[2]);
                        let w = wd.map_or(1.0, |w| w.cells[i] as f64);
                        take(fd.cells[i] as f64, w, tb - ta);
                    }),
                    Some(ns) => {
                        let geo = BrickGeometry::new(&field.tree, info, ray.origin, ray.dir);
                        let inv_ns = 1.0 / ns as f64;
                        march(&field.tree, info, ray.origin, ray.dir, inv_d, t0, t1, |cell, ta, tb| {
                            let xf = crossing(fd, &geo, cell, ta, tb, inv_ns, 1.0);
                            let xw = wd.map(|w| crossing(w, &geo, cell, ta, tb, inv_ns, 1.0));
                            let (mut v, mut d1, mut d2, d3) = (xf.a[0], xf.a[1], xf.a[2], xf.a[3]);
                            let mut wv = xw.map(|x| x.a);
                            for _ in 0..ns {
                                let w = wv.map_or(1.0, |a| a[0]);
                                take(v, w, xf.ds);
                                v += d1;
                                d1 += d2;
                                d2 += d3;
                                if let Some(a) = wv.as_mut() {
                                    a[0] += a[1];
                                    a[1] += a[2];
                                    a[2] += a[3];
                                }
                            }
                        });
                    }
                }
            });
            *px = match po.method {
                ProjectMethod::Integrate => [num, den],
                _ => ext.map_or([0.0, 0.0], |e| [e, 1.0]),
            };
        }
    });
    out
}

/// The exact line integral of the cells (the default projection): per
/// crossing `f w dl` and `w dl`; a brick with no non-finite value (counted
/// when it was built) is summed without per-cell tests.
fn project_cells(field: &Volume, weight: Option<&Volume>, lens: &dyn Lens, rect: PixelRect, out: &mut [[f64; 2]]) {
    // Plane-parallel views go brick by brick (8 rays per AVX-512
    // instruction; without AVX-512 each ray through a brick by the cell
    // walk, still faster than walking the tree per ray); other lenses ray
    // by ray, by the slab walk with AVX-512 (8 slabs per instruction) and
    // else by the cell walk, the slab walk's scalar form being slower
    // (docs/performance.md).
    project_cells_by(field, weight, lens, rect, out, Walk::Packets, proj_simd())
}

/// How the exact projection walks a brick.
#[doc(hidden)]
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Walk {
    /// Cell by cell ([`march`]): the reference, and the path for bricks
    /// with non-finite values (and for weighted projections without
    /// AVX-512).
    Cells,
    /// Slab by slab along the dominant axis ([`slab_sum`]), branch-free,
    /// the pieces where the ray enters and leaves included.
    Slabs,
    /// Brick by brick for a plane-parallel view, 8 rays per AVX-512
    /// register through the slabs (the `packets` module); without AVX-512
    /// the rays through a brick one by one with the cell walk. Other lenses
    /// go ray by ray: the slab walk with AVX-512, else the cell walk.
    Packets,
}

/// The exact projection with a chosen walk, compiled for this CPU or
/// (`portable`) not (for the benchmark's side-by-side figure and the tests
/// that compare the walks).
#[doc(hidden)]
pub fn project_cells_walk(
    field: &Volume,
    weight: Option<&Volume>,
    lens: &dyn Lens,
    rect: PixelRect,
    walk: Walk,
    portable: bool,
) -> Vec<[f64; 2]> {
    let mut out = vec![[0.0f64; 2]; rect.area()];
    if !rect.is_empty() {
        let simd = if portable { ProjSimd::Baseline } else { proj_simd() };
        project_cells_by(field, weight, lens, rect, &mut out, walk, simd);
    }
    out
}

fn project_cells_by(
    field: &Volume,
    weight: Option<&Volume>,
    lens: &dyn Lens,
    rect: PixelRect,
    out: &mut [[f64; 2]],
    walk: Walk,
    simd: ProjSimd,
) {
    let lat = &field.tree.lattice;
    let widths = (field.tree.fine_per_cell.iter())
        .map(|&f| {
            let h = [0, 1, 2].map(|a| f as f64 * lat.fine_width[a]);
            (h, h.map(|x| 1.0 / x))
        })
        .collect();
    if walk == Walk::Packets {
        // Where rays go one by one: the slab walk with AVX-512, else cells.
        #[cfg(target_arch = "x86_64")]
        let single = if simd == ProjSimd::Avx512 { Walk::Slabs } else { Walk::Cells };
        #[cfg(not(target_arch = "x86_64"))]
        let single = Walk::Cells;
        let job = ProjRow { field, weight, lens, rect, walk: single, widths };
        if !packets::project(&job, out, simd) {
            project_cells_by(field, weight, lens, rect, out, single, simd);
        }
        return;
    }
    let job = ProjRow { field, weight, lens, rect, walk, widths };
    out.par_chunks_mut(rect.w * TILE_ROWS).enumerate().for_each(|(t, rows)| {
        tile_segments(rows, rect.w, t, |r, c0, seg| match simd {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `proj_simd` checked that the CPU has these instructions.
            ProjSimd::Avx512 => unsafe { project_row_avx512(&job, r, c0, seg) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            ProjSimd::Avx2 => unsafe { project_row_avx2(&job, r, c0, seg) },
            ProjSimd::Baseline => project_row::<0>(&job, r, c0, seg),
        })
    });
}

/// The instructions the exact projection is compiled for on this CPU
/// (`BRICKCAST_SIMD=avx2` leaves AVX-512 out, `baseline` both).
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum ProjSimd {
    Baseline,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

/// The instructions the exact projection runs with here: "avx512" (the
/// slab walk and the packets), "avx2" or "baseline" (both of those fall
/// back to the cell walk), so tests can say what they compared.
#[doc(hidden)]
pub fn projection_kernel_name() -> &'static str {
    match proj_simd() {
        ProjSimd::Baseline => "baseline",
        #[cfg(target_arch = "x86_64")]
        ProjSimd::Avx2 => "avx2",
        #[cfg(target_arch = "x86_64")]
        ProjSimd::Avx512 => "avx512",
    }
}

fn proj_simd() -> ProjSimd {
    match simd_level() {
        Simd::Baseline => ProjSimd::Baseline,
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2Fma => {
            let avx2_only = std::env::var("BRICKCAST_SIMD").map(|v| v == "avx2").unwrap_or(false);
            if !avx2_only && is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("avx512dq") {
                ProjSimd::Avx512
            } else {
                ProjSimd::Avx2
            }
        }
        // (`simd_level` never says AVX-512; `render_simd` does.)
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => ProjSimd::Avx512,
    }
}

struct ProjRow<'a> {
    field: &'a Volume,
    weight: Option<&'a Volume>,
    lens: &'a dyn Lens,
    rect: PixelRect,
    walk: Walk,
    /// Per level: cell widths and their inverses (code length).
    widths: Vec<([f64; 3], [f64; 3])>,
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
unsafe fn project_row_avx512(job: &ProjRow, r: usize, col0: usize, row: &mut [[f64; 2]]) {
    project_row::<2>(job, r, col0, row)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn project_row_avx2(job: &ProjRow, r: usize, col0: usize, row: &mut [[f64; 2]]) {
    project_row::<1>(job, r, col0, row)
}

/// One row of the exact projection; `L`: 0 portable, 1 AVX2, 2 AVX-512
/// (the full slabs 8 at a time).
#[inline(always)]
fn project_row<const L: u8>(job: &ProjRow, r: usize, col0: usize, row: &mut [[f64; 2]]) {
    let ProjRow { field, lens, rect, .. } = *job;
    let counted = job.counted();
    for (c, px) in row.iter_mut().enumerate() {
        let ray = lens.ray(rect.y0 + r, rect.x0 + col0 + c);
        let inv_d = DVec3::ONE / ray.dir;
        let (mut num, mut den) = (0.0f64, 0.0f64);
        for (b, t0, t1) in field.tree.bricks_along(ray.origin, ray.dir, inv_d, ray.t_min, ray.t_max) {
            let (bn, bd) = brick_sums::<L>(job, job.walk, counted, b, &ray, inv_d, t0, t1);
            num += bn;
            den += bd;
        }
        *px = [num, den];
    }
}

impl ProjRow<'_> {
    /// Whether every brick's non-finite values were counted when it was
    /// built (of the field and the weight).
    fn counted(&self) -> bool {
        self.field.options.contents.stats && self.weight.is_none_or(|w| w.options.contents.stats)
    }
}

/// One ray's `(sum f w dl, sum w dl)` over `[t0, t1]` in brick `b`, by
/// `walk` (`Cells` or `Slabs`); `counted`: [`ProjRow::counted`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn brick_sums<const L: u8>(
    job: &ProjRow,
    walk: Walk,
    counted: bool,
    b: usize,
    ray: &crate::camera::Ray,
    inv_d: DVec3,
    t0: f64,
    t1: f64,
) -> (f64, f64) {
    let tree = &job.field.tree;
    let info = &tree.bricks[b];
    let f = &job.field.data[b];
    let (n0, n1) = (info.cells.extent(0) as usize, info.cells.extent(1) as usize);
    let cells = &f.cells[..];
    // Brick-local sums: they stay in registers along the march.
    let (mut bn, mut bd) = (0.0f64, 0.0f64);
    match job.weight.map(|w| &w.data[b]) {
        None if counted && f.nonfinite == 0 => {
            let slabs = (walk == Walk::Slabs).then(|| brick_slabs(tree, info, ray, inv_d, &job.widths, t0, t1));
            match slabs.flatten() {
                Some(sl) => {
                    bn += slab_sum::<L>(&sl, cells);
                    bd += t1 - t0;
                }
                None => march(tree, info, ray.origin, ray.dir, inv_d, t0, t1, |cell, ta, tb| {
                    let dl = tb - ta;
                    bn += cells[cell[0] + n0 * (cell[1] + n1 * cell[2])] as f64 * dl;
                    bd += dl;
                }),
            }
        }
        None => march(tree, info, ray.origin, ray.dir, inv_d, t0, t1, |cell, ta, tb| {
            let v = cells[cell[0] + n0 * (cell[1] + n1 * cell[2])];
            if v.is_finite() {
                let dl = tb - ta;
                bn += v as f64 * dl;
                bd += dl;
            }
        }),
        Some(w) => {
            let wc = &w.cells[..];
            // The slab walk where neither brick has a non-finite
            // value (AVX-512 only: its lanes gather both fields).
            #[cfg(target_arch = "x86_64")]
            if L == 2
                && walk == Walk::Slabs
                && counted
                && f.nonfinite == 0
                && w.nonfinite == 0
                && wc.len() == cells.len()
                && cells.len() <= i32::MAX as usize
            {
                if let Some(sl) = brick_slabs(tree, info, ray, inv_d, &job.widths, t0, t1) {
                    // SAFETY: L = 2 only in the AVX-512 instance (`proj_simd`).
                    return unsafe { avx512::slab_lanes_weighted(&sl, cells, wc) };
                }
            }
            march(tree, info, ray.origin, ray.dir, inv_d, t0, t1, |cell, ta, tb| {
                let i = cell[0] + n0 * (cell[1] + n1 * cell[2]);
                let (v, wv) = (cells[i], wc[i]);
                if v.is_finite() && wv.is_finite() {
                    let wdl = wv as f64 * (tb - ta);
                    bn += v as f64 * wdl;
                    bd += wdl;
                }
            })
        }
    }
    (bn, bd)
}

/// One ray's path through one brick in slabs of its dominant axis `m` (the
/// axis it crosses fastest in cell units, so in one slab it crosses at most
/// one cell boundary of each other axis): a piece of a slab where it enters,
/// `count` full slabs, and a piece where it leaves.
struct Slabs {
    /// +1 or -1: the direction along `m`.
    kstep: i64,
    /// Coordinates on `m` (cell units) where the ray enters and leaves, and
    /// where the full slabs begin and end (`None`: the ray stays in one slab).
    z0: f64,
    z1: f64,
    full: Option<(f64, f64)>,
    count: i64,
    /// Path length per unit of `m`.
    dt: f64,
    /// The other axes' fractional coordinates at `m`-coordinate `z`:
    /// `o[a] + z * r[a]`, and their cell counts.
    o: [f64; 2],
    r: [f64; 2],
    /// `1 / r` (0 where `r` is 0).
    inv_r: [f64; 2],
    n: [i64; 3],
    /// Index strides of `m`, `u`, `v` in the brick's cells.
    stride: [i64; 3],
}

/// The slabs of a ray's `[t0, t1]` in brick `info` (`widths`: per level the
/// cell widths and their inverses).
#[inline(always)]
fn brick_slabs(
    tree: &KdTree,
    info: &BrickInfo,
    ray: &crate::camera::Ray,
    inv_d: DVec3,
    widths: &[([f64; 3], [f64; 3])],
    t0: f64,
    t1: f64,
) -> Option<Slabs> {
    let (h, ih) = widths[info.level as usize];
    let geo = BrickGeometry::with_widths(tree, info, ray.origin, ray.dir, ih);
    slabs(&geo, [0, 1, 2].map(|a| info.cells.extent(a)), t0, t1, inv_d, h)
}

/// The axis a ray with direction `b` (cell units) crosses fastest. Ties go
/// to z, then y: the other axes then include x, whose cells are adjacent in
/// memory.
#[inline(always)]
fn dominant_axis(b: [f64; 3]) -> usize {
    let (ax, ay, az) = (b[0].abs(), b[1].abs(), b[2].abs());
    if az >= ax && az >= ay {
        2
    } else if ay >= ax {
        1
    } else {
        0
    }
}

/// The slabs of `[t0, t1]` (None for a ray that does not move in cell units).
#[inline(always)]
fn slabs(g: &BrickGeometry, n: [i64; 3], t0: f64, t1: f64, inv_d: DVec3, h: [f64; 3]) -> Option<Slabs> {
    let b = g.bd;
    let m = dominant_axis(b);
    let (u, v) = ((m + 1) % 3, (m + 2) % 3);
    if b[m] == 0.0 || !b[m].is_finite() {
        return None;
    }
    let (z0, z1) = (g.a0[m] + t0 * b[m], g.a0[m] + t1 * b[m]);
    let nm = n[m] as f64;
    // Boundaries crossed: ze (entry of the first full slab) .. zx (exit of the last).
    let (ze, zx, kstep) = if b[m] > 0.0 {
        (z0.ceil().clamp(0.0, nm), z1.floor().clamp(0.0, nm), 1)
    } else {
        (z0.floor().clamp(0.0, nm), z1.ceil().clamp(0.0, nm), -1)
    };
    let count = ((zx - ze) * kstep as f64) as i64;
    // 1 / b[m] and 1 / r[a] from the ray's inverse direction and the cell
    // widths (b = d / h): no division per brick.
    let inv = inv_d[m] * h[m];
    let stride_of = |a: usize| [1, n[0], n[0] * n[1]][a];
    Some(Slabs {
        kstep,
        z0,
        z1,
        full: (count >= 0).then_some((ze, zx)),
        count: count.max(0),
        dt: inv.abs(),
        o: [u, v].map(|a| g.a0[a] - g.a0[m] * inv * b[a]),
        r: [u, v].map(|a| b[a] * inv),
        inv_r: [u, v].map(|a| if b[a] != 0.0 { b[m] * inv_d[a] * h[a] } else { 0.0 }),
        n: [n[m], n[u], n[v]],
        stride: [stride_of(m), stride_of(u), stride_of(v)],
    })
}

/// The cells at entry `xe` and exit `xx` on one of the other axes (moving
/// in direction `dir`; `ceil(x) - 1` on the side the ray leaves through, so
/// a boundary is never a crossing of zero length) and the fraction before
/// the boundary (1: none), `inv = 1 / (xx - xe)`. Coordinates are within a
/// rounding error of [0, n]: truncation is floor there, after the clamp.
#[inline(always)]
fn slab_side(dir: f64, top: i64, xe: f64, xx: f64, inv: f64) -> (i64, i64, f64) {
    #[inline(always)]
    fn below(x: f64) -> i64 {
        let f = x as i64;
        f - (f as f64 == x) as i64
    }
    let (ie, ix) = if dir > 0.0 {
        (xe as i64, below(xx))
    } else if dir < 0.0 {
        (below(xe), xx as i64)
    } else {
        (xe as i64, xe as i64)
    };
    let (ie, ix) = (ie.max(0).min(top), ix.max(0).min(top));
    let f = ((ie.max(ix) as f64 - xe) * inv).max(0.0).min(1.0);
    (ie, ix, if ie == ix { 1.0 } else { f })
}

/// The mean over a slab of `m`-cell `k` (see [`slab_sum`]).
#[inline(always)]
fn slab_mean(s: &Slabs, cells: &[f32], k: i64, (ie, ix, fx): (i64, i64, f64), (je, jx, fy): (i64, i64, f64)) -> f64 {
    let base = k * s.stride[0];
    let (su, sv) = (s.stride[1], s.stride[2]);
    let a = cells[(base + ie * su + je * sv) as usize] as f64;
    let x = cells[(base + ix * su + je * sv) as usize] as f64;
    let y = cells[(base + ie * su + jx * sv) as usize] as f64;
    let c = cells[(base + ix * su + jx * sv) as usize] as f64;
    a + (x - a) * (1.0 - fx) + (y - a) * (1.0 - fy) + ((c - x) - (y - a)) * (1.0 - fx.max(fy))
}

/// `sum f dl` over a piece of a slab from `m`-coordinate `za` to `zb`.
#[inline(always)]
fn slab_piece(s: &Slabs, cells: &[f32], za: f64, zb: f64) -> f64 {
    let len = (zb - za) * s.kstep as f64;
    if len <= 0.0 {
        return 0.0;
    }
    let k = ((0.5 * (za + zb)) as i64).max(0).min(s.n[0] - 1);
    let (xe, xx) = (s.o[0] + za * s.r[0], s.o[0] + zb * s.r[0]);
    let (ye, yx) = (s.o[1] + za * s.r[1], s.o[1] + zb * s.r[1]);
    let inv = |a: f64, b: f64| if a != b { 1.0 / (b - a) } else { 0.0 };
    let dx = s.r[0] * s.kstep as f64;
    let dy = s.r[1] * s.kstep as f64;
    let sx = slab_side(dx, s.n[1] - 1, xe, xx, inv(xe, xx));
    let sy = slab_side(dy, s.n[2] - 1, ye, yx, inv(ye, yx));
    slab_mean(s, cells, k, sx, sy) * len * s.dt
}

/// `sum f dl` of the cells along the ray's path through the brick.
///
/// In a slab (or a piece of one) the ray passes through the cells
/// `A = (i, j)`, then `X = (i', j)` or `Y = (i, j')`, then `C = (i', j')`
/// (any of them absent), where `i`, `i'` (`j`, `j'`) are the cells at the
/// entry and exit on the other two axes and `fx`, `fy` the fractions of the
/// slab before their boundary (1 if there is none). The value along the
/// slab is bilinear in the two step functions, so its mean is
/// `A + (X - A)(1 - fx) + (Y - A)(1 - fy) + ((C - X) - (Y - A))(1 - max(fx, fy))`
/// (exactly `A` where no boundary is crossed). Full slabs have constant
/// steps, so their loop has no division and no data-dependent branch.
#[inline(always)]
fn slab_sum<const L: u8>(s: &Slabs, cells: &[f32]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if L == 2 && cells.len() <= i32::MAX as usize {
        // SAFETY: L = 2 only in the AVX-512 instance (`proj_simd`).
        return unsafe { avx512::slab_lanes(s, cells) };
    }
    let Some((ze, zx)) = s.full else {
        return slab_piece(s, cells, s.z0, s.z1);
    };
    let dx = s.r[0] * s.kstep as f64;
    let dy = s.r[1] * s.kstep as f64;
    let ix = s.inv_r[0] * s.kstep as f64;
    let iy = s.inv_r[1] * s.kstep as f64;
    let (tx, ty) = (s.n[1] - 1, s.n[2] - 1);
    let mut total = 0.0;
    let half = if s.kstep > 0 { 0.0 } else { -1.0 };
    let mut z = ze;
    for _ in 0..s.count {
        // Slab k lies between z and z + kstep.
        let k = (z + half) as i64;
        let xe = s.o[0] + z * s.r[0];
        let ye = s.o[1] + z * s.r[1];
        let sx = slab_side(dx, tx, xe, xe + dx, ix);
        let sy = slab_side(dy, ty, ye, ye + dy, iy);
        total += slab_mean(s, cells, k, sx, sy);
        z += s.kstep as f64;
    }
    slab_piece(s, cells, s.z0, ze) + total * s.dt + slab_piece(s, cells, zx, s.z1)
}

/// [`slab_sum`] 8 slabs at a time, one per lane of a 512-bit register: the
/// entry piece, the full slabs and the exit piece are all lanes, each with
/// its entry coordinate `za` and its length `len` on the dominant axis (1
/// for a full slab), so a brick is a few iterations of one branch-free
/// loop. Per lane the integral is the slab formula in lengths,
/// `A len + (X - A)(len - lx) + (Y - A)(len - ly) + ((C - X) - (Y - A))(len - max(lx, ly))`
/// with `lx`, `ly` the lengths before the boundaries (no division); floor
/// and ceil stand for the scalar loop's truncation (equal after the clamp);
/// the 4 cells per lane are gathered, the lanes summed at the end.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::Slabs;
    use std::arch::x86_64::*;

    const FLOOR: i32 = _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC;
    const CEIL: i32 = _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC;

    /// One of the two other axes of a slab walk, broadcast: its rate per
    /// unit of the dominant axis, its step per unit of length travelled
    /// (`r * kstep`), that step's reciprocal (0 where it is 0), its top
    /// cell, and the side all rays move to (+1, -1 or 0).
    #[derive(Clone, Copy)]
    pub(super) struct Side {
        pub(super) r: __m512d,
        d: __m512d,
        inv: __m512d,
        top: __m512d,
        pub(super) dir: i8,
    }

    impl Side {
        #[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
        #[inline]
        pub(super) unsafe fn new(r: f64, ks: f64, inv_r: f64, cells: i64) -> Side {
            let d = r * ks;
            Side {
                r: _mm512_set1_pd(r),
                d: _mm512_set1_pd(d),
                inv: _mm512_set1_pd(inv_r * ks),
                top: _mm512_set1_pd((cells - 1) as f64),
                dir: (d > 0.0) as i8 - (d < 0.0) as i8,
            }
        }

        /// [`Side::cells_one_way`] for this side's direction.
        #[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
        #[inline]
        pub(super) unsafe fn cells(&self, xe: __m512d, len: __m512d) -> (__m512d, __m512d, __m512d) {
            match self.dir {
                1 => self.cells_one_way::<1>(xe, len),
                -1 => self.cells_one_way::<-1>(xe, len),
                _ => self.cells_one_way::<0>(xe, len),
            }
        }

        /// The entry and exit cells (clamped) of a piece starting at `xe`
        /// with length `len` on the dominant axis, every lane moving one
        /// way, `D`: +1, -1 or 0 (not moving); and the length before the
        /// boundary between them (`len` where the ray does not move). Where
        /// the entry and exit cells are the same that length is left as it
        /// comes: the slab formula's terms that use it are then exactly 0
        /// (`X = A`, `C = Y`).
        #[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
        #[inline]
        pub(super) unsafe fn cells_one_way<const D: i8>(
            &self,
            xe: __m512d,
            len: __m512d,
        ) -> (__m512d, __m512d, __m512d) {
            let one = _mm512_set1_pd(1.0);
            if D == 0 {
                let i = clamp(_mm512_roundscale_pd::<FLOOR>(xe), self.top);
                return (i, i, len);
            }
            let xx = _mm512_fmadd_pd(self.d, len, xe);
            let (ie, ix) = if D > 0 {
                (_mm512_roundscale_pd::<FLOOR>(xe), _mm512_sub_pd(_mm512_roundscale_pd::<CEIL>(xx), one))
            } else {
                (_mm512_sub_pd(_mm512_roundscale_pd::<CEIL>(xe), one), _mm512_roundscale_pd::<FLOOR>(xx))
            };
            let (ie, ix) = (clamp(ie, self.top), clamp(ix, self.top));
            // The boundary between them: the far side of the entry cell.
            let b = if D > 0 { ix } else { ie };
            let l = _mm512_mul_pd(_mm512_sub_pd(b, xe), self.inv);
            (ie, ix, _mm512_min_pd(_mm512_max_pd(l, _mm512_setzero_pd()), len))
        }
    }

    /// `x` clamped to `[0, top]`.
    #[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
    #[inline]
    pub(super) unsafe fn clamp(x: __m512d, top: __m512d) -> __m512d {
        _mm512_min_pd(_mm512_max_pd(x, _mm512_setzero_pd()), top)
    }

    /// The slab integral of the lanes `m` of one piece each: cell `k` on
    /// the dominant axis (strides `st`), entry and exit cells and lengths
    /// before the boundaries from [`Side::cells`], added to `acc` (and, for
    /// a weighted projection, `f w` to `acc` and `w` to `acc_w`).
    #[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn piece<const W: bool>(
        acc: (&mut __m512d, &mut __m512d),
        m: u8,
        st: [__m512d; 3],
        k: __m512d,
        (ie, ix, lx): (__m512d, __m512d, __m512d),
        (je, jx, ly): (__m512d, __m512d, __m512d),
        len: __m512d,
        (cells, weights): (&[f32], &[f32]),
    ) {
        // Cell indices (exact in f64): A, X = A + (i' - i) su,
        // Y = A + (j' - j) sv, C = X + (j' - j) sv.
        let ia = _mm512_fmadd_pd(k, st[0], _mm512_fmadd_pd(ie, st[1], _mm512_mul_pd(je, st[2])));
        let ddx = _mm512_mul_pd(_mm512_sub_pd(ix, ie), st[1]);
        let ddy = _mm512_mul_pd(_mm512_sub_pd(jx, je), st[2]);
        let ixx = _mm512_add_pd(ia, ddx);
        let (iy, ic) = (_mm512_add_pd(ia, ddy), _mm512_add_pd(ixx, ddy));
        let gather = |base: *const f32| {
            let g = |idx: __m512d| {
                let i = _mm512_cvttpd_epi32(_mm512_maskz_mov_pd(m, idx));
                _mm512_cvtps_pd(_mm256_i32gather_ps::<4>(base, i))
            };
            [g(ia), g(ixx), g(iy), g(ic)]
        };
        let w = if W { gather(weights.as_ptr()) } else { [_mm512_setzero_pd(); 4] };
        add_piece::<W>(acc, m, gather(cells.as_ptr()), w, len, lx, ly);
    }

    /// The slab formula in lengths for the lanes `m`, from the values of
    /// their cells A, X, Y, C (`f`, and `w` if weighted), added up.
    #[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
    #[inline]
    pub(super) unsafe fn add_piece<const W: bool>(
        (acc, acc_w): (&mut __m512d, &mut __m512d),
        m: u8,
        f: [__m512d; 4],
        w: [__m512d; 4],
        len: __m512d,
        lx: __m512d,
        ly: __m512d,
    ) {
        let integral = |[a, x, y, c]: [__m512d; 4]| {
            let xa = _mm512_sub_pd(x, a);
            let ya = _mm512_sub_pd(y, a);
            let cross = _mm512_sub_pd(_mm512_sub_pd(c, x), ya);
            let mut v = _mm512_mul_pd(a, len);
            v = _mm512_fmadd_pd(xa, _mm512_sub_pd(len, lx), v);
            v = _mm512_fmadd_pd(ya, _mm512_sub_pd(len, ly), v);
            _mm512_fmadd_pd(cross, _mm512_sub_pd(len, _mm512_max_pd(lx, ly)), v)
        };
        if W {
            let p = [0, 1, 2, 3].map(|i| _mm512_mul_pd(f[i], w[i]));
            *acc = _mm512_mask_add_pd(*acc, m, *acc, integral(p));
            *acc_w = _mm512_mask_add_pd(*acc_w, m, *acc_w, integral(w));
        } else {
            *acc = _mm512_mask_add_pd(*acc, m, *acc, integral(f));
        }
    }

    #[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
    #[inline]
    pub(super) unsafe fn slab_lanes(s: &Slabs, cells: &[f32]) -> f64 {
        slab_lanes_by::<false>(s, cells, &[]).0
    }

    /// `(sum f w dl, sum w dl)` over the brick (the weight's cells `w` on
    /// the same lattice; the products `f w` per cell are exact in f64).
    #[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
    #[inline]
    pub(super) unsafe fn slab_lanes_weighted(s: &Slabs, cells: &[f32], w: &[f32]) -> (f64, f64) {
        slab_lanes_by::<true>(s, cells, w)
    }

    #[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
    #[inline]
    unsafe fn slab_lanes_by<const W: bool>(s: &Slabs, cells: &[f32], weights: &[f32]) -> (f64, f64) {
        let ks = s.kstep as f64;
        let set = _mm512_set1_pd;
        let (zero, one) = (_mm512_setzero_pd(), set(1.0));
        // Lanes: 0 = the entry piece, 1..=count the full slabs, count + 1
        // the exit piece (one lane only when the ray stays in one slab).
        let (ze, zx, lanes, len0) = match s.full {
            Some((ze, zx)) => (ze, zx, s.count as usize + 2, (ze - s.z0) * ks),
            None => (s.z0, s.z1, 1, (s.z1 - s.z0) * ks),
        };
        let len_last = (s.z1 - zx) * ks;
        let lane = _mm512_set_pd(7.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0, 0.0);
        let (vks, vze, last) = (set(ks), set(ze), set(lanes as f64 - 1.0));
        let (first_za, first_len) = (set(s.z0), set(len0.max(0.0)));
        let (last_za, last_len) = (set(zx), set(len_last.max(0.0)));
        let top_m = set((s.n[0] - 1) as f64);
        let st = s.stride.map(|x| set(x as f64));
        let sx = Side::new(s.r[0], ks, s.inv_r[0], s.n[1]);
        let sy = Side::new(s.r[1], ks, s.inv_r[1], s.n[2]);
        let (ox, oy) = (set(s.o[0]), set(s.o[1]));
        let mut acc = zero;
        let mut acc_w = zero;
        let mut j = 0;
        while j < lanes {
            let rem = lanes - j;
            let m: u8 = if rem >= 8 { 0xff } else { (1u8 << rem) - 1 };
            let i = _mm512_add_pd(lane, set(j as f64));
            let mut za = _mm512_fmadd_pd(_mm512_sub_pd(i, one), vks, vze);
            let mut len = one;
            let is_first = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(i, zero);
            let is_last = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(i, last) & !is_first;
            za = _mm512_mask_blend_pd(is_first, za, first_za);
            len = _mm512_mask_blend_pd(is_first, len, first_len);
            za = _mm512_mask_blend_pd(is_last, za, last_za);
            len = _mm512_mask_blend_pd(is_last, len, last_len);
            // The lane's cell on the dominant axis: the one holding its midpoint.
            let k = clamp(_mm512_roundscale_pd::<FLOOR>(_mm512_fmadd_pd(_mm512_mul_pd(len, vks), set(0.5), za)), top_m);
            let cx = sx.cells(_mm512_fmadd_pd(za, sx.r, ox), len);
            let cy = sy.cells(_mm512_fmadd_pd(za, sy.r, oy), len);
            piece::<W>((&mut acc, &mut acc_w), m, st, k, cx, cy, len, (cells, weights));
            j += 8;
        }
        (_mm512_reduce_add_pd(acc) * s.dt, _mm512_reduce_add_pd(acc_w) * s.dt)
    }
}

/// Step through the cells of one brick for `t` in `[ta, tb]`, calling
/// `visit(local cell index, t0, t1)` for every crossing, front to back.
#[inline]
#[allow(clippy::too_many_arguments)]
fn march(
    tree: &KdTree,
    b: &BrickInfo,
    o: DVec3,
    d: DVec3,
    inv_d: DVec3,
    ta: f64,
    tb: f64,
    mut visit: impl FnMut([usize; 3], f64, f64),
) {
    march_while(tree, b, o, d, inv_d, ta, tb, |c, t0, t1| {
        visit(c, t0, t1);
        true
    })
}

/// [`march`] until `visit` returns false.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn march_while(
    tree: &KdTree,
    b: &BrickInfo,
    o: DVec3,
    d: DVec3,
    inv_d: DVec3,
    ta: f64,
    tb: f64,
    mut visit: impl FnMut([usize; 3], f64, f64) -> bool,
) {
    let f = tree.fine_per_cell[b.level as usize];
    let lat = &tree.lattice;
    let n = [0, 1, 2].map(|a| b.cells.extent(a));
    let plane = |a: usize, i: i64| lat.plane(a, (b.cells.lo[a] + i) * f);
    let (mut idx, mut t_next, step) = march_init(tree, b, o, d, inv_d, ta);
    let mut t = ta;
    loop {
        let t1 = fmin(fmin(t_next[0], t_next[1]), fmin(t_next[2], tb));
        if t1 > t && !visit([idx[0] as usize, idx[1] as usize, idx[2] as usize], t, t1) {
            return;
        }
        if t1 >= tb {
            break;
        }
        for a in 0..3 {
            if t_next[a] == t1 {
                idx[a] += step[a];
                if idx[a] < 0 || idx[a] >= n[a] {
                    return;
                }
                t_next[a] = if step[a] > 0 {
                    (plane(a, idx[a] + 1) - o[a]) * inv_d[a]
                } else {
                    (plane(a, idx[a]) - o[a]) * inv_d[a]
                };
            }
        }
        t = t1;
    }
}

/// Where a ray entering brick `b` at `ta` starts its cell walk: the cell
/// (clamped into the brick), the parameter of the next cell plane on each
/// axis (infinite on an axis it does not move along) and the step on each.
#[inline(always)]
fn march_init(
    tree: &KdTree,
    b: &BrickInfo,
    o: DVec3,
    d: DVec3,
    inv_d: DVec3,
    ta: f64,
) -> ([i64; 3], [f64; 3], [i64; 3]) {
    let f = tree.fine_per_cell[b.level as usize];
    let lat = &tree.lattice;
    let n = [0, 1, 2].map(|a| b.cells.extent(a));
    let plane = |a: usize, i: i64| lat.plane(a, (b.cells.lo[a] + i) * f);
    let mut idx = [0i64; 3];
    let mut t_next = [f64::INFINITY; 3];
    let mut step = [0i64; 3];
    for a in 0..3 {
        let h = f as f64 * lat.fine_width[a];
        let p = o[a] + ta * d[a];
        let mut i = ((p - plane(a, 0)) / h).floor() as i64;
        i = i.clamp(0, n[a] - 1);
        if d[a] > 0.0 {
            step[a] = 1;
            let mut tn = (plane(a, i + 1) - o[a]) * inv_d[a];
            while tn <= ta && i < n[a] - 1 {
                i += 1;
                tn = (plane(a, i + 1) - o[a]) * inv_d[a];
            }
            t_next[a] = tn;
        } else if d[a] < 0.0 {
            step[a] = -1;
            let mut tn = (plane(a, i) - o[a]) * inv_d[a];
            while tn <= ta && i > 0 {
                i -= 1;
                tn = (plane(a, i) - o[a]) * inv_d[a];
            }
            t_next[a] = tn;
        }
        idx[a] = i;
    }
    (idx, t_next, step)
}

/// What one ray needs of one brick: vertex strides and the linear map from
/// the ray parameter to fractional cell coordinates, `frac = a + t * bd`.
struct BrickGeometry {
    sx: usize,
    sy: usize,
    /// Inverse cell widths (code length).
    ih: [f64; 3],
    /// Lower corner of the brick's cell (0, 0, 0) mapped: (o - lo) / h.
    a0: [f64; 3],
    bd: [f64; 3],
}

impl BrickGeometry {
    /// [`BrickGeometry::new`] with the inverse cell widths of the brick's
    /// level given (the same values, computed once per image).
    #[inline(always)]
    fn with_widths(tree: &KdTree, b: &BrickInfo, o: DVec3, d: DVec3, ih: [f64; 3]) -> Self {
        let f = tree.fine_per_cell[b.level as usize];
        let lat = &tree.lattice;
        let mut a0 = [0.0; 3];
        let mut bd = [0.0; 3];
        for ax in 0..3 {
            a0[ax] = (o[ax] - lat.plane(ax, b.cells.lo[ax] * f)) * ih[ax];
            bd[ax] = d[ax] * ih[ax];
        }
        let nx = b.cells.extent(0) as usize + 1;
        let ny = b.cells.extent(1) as usize + 1;
        BrickGeometry { sx: nx, sy: nx * ny, ih, a0, bd }
    }

    #[inline(always)]
    fn new(tree: &KdTree, b: &BrickInfo, o: DVec3, d: DVec3) -> Self {
        let f = tree.fine_per_cell[b.level as usize] as f64;
        let ih = [0, 1, 2].map(|ax| 1.0 / (f * tree.lattice.fine_width[ax]));
        Self::with_widths(tree, b, o, d, ih)
    }
}

#[inline(always)]
fn crossing(
    data: &BrickData,
    g: &BrickGeometry,
    cell: [usize; 3],
    t0: f64,
    t1: f64,
    inv_ns: f64,
    inv_unit: f64,
) -> Crossing {
    let base = cell[0] + g.sx * cell[1] + g.sy * cell[2];
    let v = &data.verts[base..base + g.sy + g.sx + 2];
    let (sx, sy) = (g.sx, g.sy);
    let c000 = v[0] as f64;
    let c100 = v[1] as f64;
    let c010 = v[sx] as f64;
    let c110 = v[sx + 1] as f64;
    let c001 = v[sy] as f64;
    let c101 = v[sy + 1] as f64;
    let c011 = v[sy + sx] as f64;
    let c111 = v[sy + sx + 1] as f64;
    let dt = (t1 - t0) * inv_ns;
    // Fractional coordinates of sample u: p + q u, sample u at t0 + (u + 1/2) dt.
    let tm = t0 + 0.5 * dt;
    let p = [0, 1, 2].map(|a| g.a0[a] - cell[a] as f64 + tm * g.bd[a]);
    let q = [0, 1, 2].map(|a| dt * g.bd[a]);
    let tri = |u: f64| {
        let (fx, fy, fz) = (p[0] + u * q[0], p[1] + u * q[1], p[2] + u * q[2]);
        let c00 = c000 + (c100 - c000) * fx;
        let c10 = c010 + (c110 - c010) * fx;
        let c01 = c001 + (c101 - c001) * fx;
        let c11 = c011 + (c111 - c011) * fx;
        let c0 = c00 + (c10 - c00) * fy;
        let c1 = c01 + (c11 - c01) * fy;
        c0 + (c1 - c0) * fz
    };
    // Along the ray the interpolant is a cubic in u: its value at u = 0 and
    // forward differences from the values at u = 0..3.
    let (v0, v1, v2, v3) = (tri(0.0), tri(1.0), tri(2.0), tri(3.0));
    Crossing { a: [v0, v1 - v0, v2 - 2.0 * v1 + v0, v3 - 3.0 * v2 + 3.0 * v1 - v0], ds: dt * inv_unit, t0 }
}

/// Cell crossings per pixel over `rect` (for sample counts in benchmarks:
/// a render takes `samples_per_cell` samples per crossing).
pub fn count_crossings(volume: &Volume, lens: &dyn Lens, rect: PixelRect) -> u64 {
    (0..rect.h)
        .into_par_iter()
        .map(|r| {
            let mut n = 0u64;
            for c in 0..rect.w {
                let ray = lens.ray(rect.y0 + r, rect.x0 + c);
                let inv_d = DVec3::ONE / ray.dir;
                volume.tree.traverse(ray.origin, ray.dir, inv_d, ray.t_min, ray.t_max, |b, t0, t1| {
                    march(&volume.tree, &volume.tree.bricks[b], ray.origin, ray.dir, inv_d, t0, t1, |_, _, _| n += 1);
                });
            }
            n
        })
        .sum()
}

/// `max(x, 0)` without NaN handling (x is never NaN here).
#[inline(always)]
fn pos(x: f64) -> f64 {
    if x > 0.0 {
        x
    } else {
        0.0
    }
}

#[inline(always)]
fn fmin(a: f64, b: f64) -> f64 {
    if a < b {
        a
    } else {
        b
    }
}
