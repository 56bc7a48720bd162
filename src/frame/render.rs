//! Volume renders of a prepared scene: the rank's bricks sampled along a
//! lens's rays, composited over the ranks in visibility order, gathered to
//! rank 0 (or, tiled, left in bands), with annotation lines drawn in the
//! ray.

use super::tiles::{self, Schedule};
use super::{Frame, FrameOptions, FramePixels};
use crate::amr::Hierarchy;
use crate::annotate::{LineSet, Segment};
use crate::camera::{Camera, Lens, PixelRect};
use crate::comm::{Comm, ReduceOp};
use crate::composite;
use crate::decompose::Decomposition;
use crate::error::{Error, Result};
use crate::fault;
use crate::image::{PartialImage, Pixel, RgbaImage};
use crate::kdtree::KdTree;
use crate::raycast::{self, KernelCounts, PathUnit, Shading};
use crate::scene::{Resolved, Scene};
use crate::telemetry::Telemetry;
use crate::transfer::TransferFunction;
use crate::volume::Volume;
use glam::DVec3;

const PIXEL_BYTES: u64 = std::mem::size_of::<Pixel>() as u64;

impl Scene<'_> {
    /// Render the scene through `cam` with `tf`: no read, no build.
    /// Collective over the scene's communicator. Rank 0's frame holds the
    /// image ([`FramePixels::Image`]); an image of more than
    /// `opts.tile_size^2` pixels stays distributed ([`FramePixels::Bands`]).
    pub fn render(&self, cam: &Camera, tf: &TransferFunction, opts: &FrameOptions) -> Result<Frame> {
        let r = self.resolve(tf, opts.light)?;
        self.render_resolved(&r, cam, opts)
    }

    /// [`Scene::render`] with a transfer function already resolved (a
    /// movie resolves it once for all its frames).
    pub fn render_resolved(&self, r: &Resolved, cam: &Camera, opts: &FrameOptions) -> Result<Frame> {
        let comm = self.comm();
        let before = (self.dataset().source.bytes_read(), crate::telemetry::os_bytes_read());
        let mut tel = Telemetry::default();
        let (nx, ny) = cam.resolution();
        let tile = opts.tile_size.max(1);
        let tiled = nx * ny > tile * tile;
        if opts.preintegrate && r.multivariate().is_some() {
            return Err(Error::invalid(crate::raycast::PREINTEGRATE_SCOPE));
        }
        if tiled && opts.annotations.any() {
            return Err(Error::invalid(format!(
                "--draw-domain/--draw-grids/--draw-axes render images of up to --tile-size^2 pixels ({nx}x{ny} is larger): raise --tile-size"
            )));
        }
        let order = rank_order(self.decomposition(), cam, opts.path_unit)?;
        let sh = r.shading(cam);
        let vol = r.volume();
        let mut stats = composite::Stats::default();
        let pass = Pass { comm, sh: &sh, cam, order: &order, opts };
        let (pixels, line_scale) = if tiled {
            (FramePixels::Bands(pass.tiled(&mut tel, &mut stats)?), None)
        } else {
            let (segments, line_scale) = pass.annotation_lines(self.hierarchy(), &mut tel, &mut stats)?;
            let region = Some(line_region(self.hierarchy(), vol));
            (FramePixels::Image(pass.untiled(&segments, region, &mut tel, &mut stats)?), line_scale)
        };
        // A stop asked for during the frame left rows undone.
        crate::interrupt::check()?;
        tel.frames = 1;
        tel.bricks = vol.tree.bricks.len();
        tel.cells = vol.tree.num_cells();
        tel.bytes_sent = stats.bytes_sent;
        tel.peak_image_bytes = tel.peak_image_bytes.max(stats.peak_pixels as u64 * PIXEL_BYTES);
        tel.bytes_read = self.dataset().source.bytes_read() - before.0;
        tel.os_bytes_read = crate::telemetry::os_bytes_read().saturating_sub(before.1);
        tel.samples = tel.kernel.sampled * opts.samples_per_cell as u64;
        Ok(Frame {
            width: nx,
            height: ny,
            grey: sh.grey(),
            pixels,
            telemetry: tel,
            color_tf: r.color.clone(),
            field: r.field.clone(),
            scaling: r.scaling,
            line_scale,
        })
    }
}

/// The front-to-back order of the ranks for `cam`'s rays: along the common
/// direction of a plane-parallel camera, or as seen from a central lens's
/// eye. An omni-directional stereo eye starts its rays on a circle of
/// radius |offset| around the eye, so no split plane between ranks may
/// cross that circle (else no one order holds for every ray).
pub(crate) fn rank_order(dec: &Decomposition, cam: &Camera, unit: PathUnit) -> Result<Vec<usize>> {
    if let Camera::Central(c) = cam {
        if unit == PathUnit::Depth && c.compat == crate::camera::Compat::Sound {
            return Err(Error::invalid(
                "--path-unit depth measures paths in units of a ray's length: a central lens has one only with --yt-lens (use --path-unit code)",
            ));
        }
        let d = dec.distance_to_splits(c.eye);
        if c.ods != 0.0 && d <= c.ods.abs() {
            return Err(Error::invalid(format!(
                "the stereo eyes (separation {}) straddle a boundary between ranks {d:e} from --position: no one compositing order holds; use fewer ranks or move the eye",
                2.0 * c.ods.abs()
            )));
        }
    }
    Ok(match (cam.common_direction(), cam.eye()) {
        (Some(d), _) => dec.visibility_order(d),
        (None, Some(e)) => dec.visibility_order_from(e),
        (None, None) => return Err(Error::invalid("a lens with neither a common direction nor an eye")),
    })
}

/// What every pass over one frame shares: the ranks, the shading, the
/// camera, the ranks' visibility order and the frame's options.
struct Pass<'a> {
    comm: &'a dyn Comm,
    sh: &'a Shading<'a>,
    cam: &'a Camera,
    order: &'a [usize],
    opts: &'a FrameOptions,
}

impl Pass<'_> {
    /// The wire form of this frame's partial images: grey opacity's pixels
    /// may travel with one transmittance.
    fn wire(&self) -> composite::Wire {
        composite::Wire { grey: self.sh.grey(), ..Default::default() }
    }

    /// Composite this rank's `part` of the pixels `rect` over the ranks, in
    /// visibility order: the rows this rank ends with, and their pixels.
    fn composite(
        &self,
        part: PartialImage,
        rect: PixelRect,
        stats: &mut composite::Stats,
    ) -> Result<(std::ops::Range<usize>, PartialImage)> {
        composite::composite_with(self.comm, part, rect, self.order, self.opts.composite, self.wire(), stats)
    }

    /// The annotation lines of this rank and the display scale they are
    /// drawn at. The lines must show at full brightness over gas of any
    /// brightness, so the frame is first rendered without them; its display
    /// scale (`sigma_clip` or the maximum, as the PNG uses) becomes the
    /// lines' radiance, unless `opts.line_scale` gives it. `None` without
    /// annotations.
    fn annotation_lines(
        &self,
        h: &Hierarchy,
        tel: &mut Telemetry,
        stats: &mut composite::Stats,
    ) -> Result<(Vec<Segment>, Option<f64>)> {
        let opts = self.opts;
        if !opts.annotations.any() {
            return Ok((Vec::new(), None));
        }
        let k = match opts.line_scale {
            Some(k) => k,
            None => {
                let gas = self.untiled(&[], None, tel, stats)?;
                let mut k = [gas.as_ref().map(|g| crate::output::display_scale(g, opts.sigma_clip)).unwrap_or(0.0)];
                self.comm.allreduce(&mut k, ReduceOp::Max)?;
                if k[0] > 0.0 && k[0].is_finite() {
                    k[0]
                } else {
                    1.0
                }
            }
        };
        let mut segs = crate::annotate::segments(h, &opts.annotations);
        for sg in &mut segs {
            sg.rgb = sg.rgb.map(|c| c * k);
        }
        Ok((segs, Some(k)))
    }

    /// Render one frame of at most `tile_size`^2 pixels: the rank's bricks,
    /// composited in visibility order, gathered to rank 0 (the others get
    /// `None`).
    fn untiled(
        &self,
        segments: &[Segment],
        region: Option<(DVec3, DVec3, [bool; 3])>,
        tel: &mut Telemetry,
        stats: &mut composite::Stats,
    ) -> Result<Option<RgbaImage>> {
        let (comm, sh, cam, opts) = (self.comm, self.sh, self.cam, self.opts);
        let me = comm.rank();
        let (nx, ny) = cam.resolution();
        let full = PixelRect::full(nx, ny);
        let (lo_b, hi_b) = region_bounds(&sh.volume().tree);
        let ro = opts.render_options();
        let mut rect = cam.footprint(lo_b, hi_b);
        if !segments.is_empty() {
            // A line on the region's edge covers pixels up to half its width
            // (+ the filter's half pixel) beyond the region's footprint.
            let g = (opts.annotations.width / 2.0).ceil() as usize + 2;
            rect = PixelRect {
                x0: rect.x0.saturating_sub(g),
                y0: rect.y0.saturating_sub(g),
                w: rect.w + 2 * g,
                h: rect.h + 2 * g,
            }
            .intersect(&full);
        }
        let lines = (!segments.is_empty()).then(|| {
            LineSet::new(segments.to_vec(), cam, rect, opts.annotations.width, opts.annotations.alpha, region)
        });
        let show = me == 0 && opts.progress;
        let tiles = [full];
        let schedule = Schedule { tiles: &tiles, ahead: 0, pool: None, progress: false, rank: me };
        let integrate = |t: PixelRect| -> Result<(PartialImage, KernelCounts)> {
            let r = rect.intersect(&t);
            crate::progress::rows(show, r.h, |rows| raycast::render_shaded(sh, cam, &ro, r, lines.as_ref(), Some(rows)))
        };
        let mut out = None;
        tiles::run(
            &schedule,
            &integrate,
            |_, (part, counts), tel| {
                tel.kernel += counts;
                tel.peak_image_bytes = tel.peak_image_bytes.max(part.pixels.len() as u64 * PIXEL_BYTES);
                let img = tel.time("composite", || -> Result<_> {
                    let (_rows, piece) = self.composite(part, full, stats)?;
                    fault::enter("gather", me)?;
                    composite::gather_to_root(comm, &piece, full, self.wire(), stats)
                })?;
                if let Some(p) = img {
                    // The gathered image, its RGBA copy and the writers' buffers.
                    tel.peak_image_bytes =
                        tel.peak_image_bytes.max(nx as u64 * ny as u64 * (PIXEL_BYTES + 16 + 16 + 3));
                    out = Some(RgbaImage::from_partial(&p, nx, ny, sh.grey()));
                }
                Ok(())
            },
            tel,
        )?;
        Ok(out)
    }

    /// Render an image of more than `tile_size`^2 pixels tile by tile: each
    /// tile is composited over the ranks as soon as it is rendered, and this
    /// rank keeps its bands of each (no rank holds the image).
    fn tiled(&self, tel: &mut Telemetry, stats: &mut composite::Stats) -> Result<Vec<PartialImage>> {
        let (sh, cam, opts) = (self.sh, self.cam, self.opts);
        let me = self.comm.rank();
        let (nx, ny) = cam.resolution();
        let tile = opts.tile_size.max(1);
        let (lo_b, hi_b) = region_bounds(&sh.volume().tree);
        let rect = cam.footprint(lo_b, hi_b);
        let ro = opts.render_options();
        let tiles = tiles::tile_rects(nx, ny, tile);
        /// Tiles rendered ahead of the compositing.
        const AHEAD: usize = 2;
        let schedule = Schedule {
            tiles: &tiles,
            ahead: AHEAD,
            pool: opts.pool.as_deref(),
            progress: me == 0 && opts.progress,
            rank: me,
        };
        let integrate = |t: PixelRect| -> Result<(PartialImage, KernelCounts)> {
            raycast::render_shaded(sh, cam, &ro, rect.intersect(&t), None, None)
        };
        let mut pieces = Vec::new();
        let mut owned = 0u64;
        tiles::run(
            &schedule,
            &integrate,
            |i, (part, counts), tel| {
                tel.kernel += counts;
                let trect = tiles[i];
                let mut tstats = composite::Stats::default();
                let composited = tel.time("composite", || self.composite(part, trect, &mut tstats));
                let (rows, piece) = composited?;
                // This rank owns every pixel of its rows of the tile, drawn or
                // not, so the written image has no holes (tiled == untiled).
                let band = PixelRect { x0: trect.x0, y0: rows.start, w: trect.w, h: rows.len() };
                let piece = if band.is_empty() { piece } else { piece.crop(band) };
                stats.bytes_sent += tstats.bytes_sent;
                owned += piece.pixels.len() as u64 * PIXEL_BYTES;
                // Tiles in flight: up to AHEAD rendered and waiting, one being
                // rendered, besides the one compositing (in tstats).
                let ahead = (AHEAD as u64 + 1) * (tile * tile) as u64 * PIXEL_BYTES;
                tel.peak_image_bytes =
                    tel.peak_image_bytes.max(tstats.peak_pixels as u64 * PIXEL_BYTES + owned + ahead);
                pieces.push(piece);
                Ok(())
            },
            tel,
        )?;
        fault::enter("gather", me)?;
        Ok(pieces)
    }
}

/// The box whose line events this rank composites: its region, half-open,
/// closed on the domain's upper faces (and open towards infinity on the
/// domain's faces, so that lines just outside the domain are drawn once).
fn line_region(h: &Hierarchy, vol: &Volume) -> (DVec3, DVec3, [bool; 3]) {
    let (lo, hi) = region_bounds(&vol.tree);
    let ext = h.domain_right - h.domain_left;
    let at = |x: f64, y: f64, ax: usize| (x - y).abs() <= 1e-12 * ext[ax].abs().max(1e-300);
    let lo =
        DVec3::from_array(
            [0, 1, 2].map(|ax| if at(lo[ax], h.domain_left[ax], ax) { f64::NEG_INFINITY } else { lo[ax] }),
        );
    let hi =
        DVec3::from_array([0, 1, 2].map(|ax| if at(hi[ax], h.domain_right[ax], ax) { f64::INFINITY } else { hi[ax] }));
    (lo, hi, [0, 1, 2].map(|ax| hi[ax] == f64::INFINITY))
}

/// The corners of a rank's region.
pub(crate) fn region_bounds(tree: &KdTree) -> (DVec3, DVec3) {
    let l = &tree.lattice;
    let r = &tree.region;
    (
        DVec3::new(l.plane(0, r.lo[0]), l.plane(1, r.lo[1]), l.plane(2, r.lo[2])),
        DVec3::new(l.plane(0, r.hi[0]), l.plane(1, r.hi[1]), l.plane(2, r.hi[2])),
    )
}
