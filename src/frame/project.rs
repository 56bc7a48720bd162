//! Off-axis projections of a prepared scene: per pixel `sum f dl`, or
//! `sum f w dl / sum w dl`, or the extreme along the ray. Sums add over
//! the ranks in any order, so each rank sends only its footprint's sums
//! to rank 0. A tiled projection keeps its values in a file on rank 0, one
//! tile at a time, so no rank holds the image.

use super::tiles::{self, Schedule};
use super::{Frame, FrameOptions, FramePixels, ValueStore};
use crate::camera::{Camera, Lens, PixelRect};
use crate::comm::Comm;
use crate::error::{Error, Result};
use crate::fault;
use crate::image::ScalarImage;
use crate::raycast::{self, ProjectMethod, ProjectOptions};
use crate::scene::{Scene, Values};
use crate::telemetry::Telemetry;
use crate::volume::{Scaling, Volume};
use std::path::Path;

/// What a projection integrates.
#[derive(Clone, Debug, PartialEq)]
pub struct ProjectRequest {
    pub field: String,
    /// `sum f w dl / sum w dl` (integrations only).
    pub weight: Option<String>,
    /// Method (integrate, max, min) and interpolation.
    pub options: ProjectOptions,
}

impl ProjectRequest {
    /// The line integral of `field`.
    pub fn new(field: &str) -> ProjectRequest {
        ProjectRequest { field: field.to_string(), weight: None, options: ProjectOptions::default() }
    }

    /// The values its fields' bricks must hold: vertices when interpolated,
    /// else cells (exact per-cell integrals).
    pub fn values(&self) -> Values {
        if self.options.interpolate.is_some() {
            Values::Vertices
        } else {
            Values::Cells
        }
    }

    /// The scene fields it takes (linear).
    pub fn fields(&self) -> Vec<crate::scene::FieldRequest> {
        let mut v = vec![crate::scene::FieldRequest {
            values: self.values(),
            ..crate::scene::FieldRequest::scaled(&self.field, Scaling::Linear)
        }];
        if let Some(w) = &self.weight {
            v.push(crate::scene::FieldRequest {
                values: self.values(),
                ..crate::scene::FieldRequest::scaled(w, Scaling::Linear)
            });
        }
        v
    }
}

/// The tag of projection sums sent to rank 0.
const TAG_PROJECT: u32 = 0x510;

impl Scene<'_> {
    /// Project the scene through `cam`: no read, no build (the fields must
    /// be prepared as [`ProjectRequest::fields`] says). Collective. Rank
    /// 0's frame holds the values ([`FramePixels::Values`]); one of more
    /// than `opts.tile_size^2` pixels keeps them in a file on rank 0
    /// ([`FramePixels::Store`]).
    pub fn project(&self, cam: &Camera, req: &ProjectRequest, opts: &FrameOptions) -> Result<Frame> {
        let comm = self.comm();
        let po = req.options;
        if po.method != ProjectMethod::Integrate && req.weight.is_some() {
            return Err(Error::invalid("--weight weights the line integral: not with --method max or min"));
        }
        let before = (self.dataset().source.bytes_read(), crate::telemetry::os_bytes_read());
        let fv = &self.bricks_of(&req.field, Scaling::Linear, req.values())?.volume;
        let wv = match &req.weight {
            Some(w) => Some(&self.bricks_of(w, Scaling::Linear, req.values())?.volume),
            None => None,
        };
        let mut tel = Telemetry::default();
        let (nx, ny) = cam.resolution();
        let (lo_b, hi_b) = super::render::region_bounds(&fv.tree);
        let rect = cam.footprint(lo_b, hi_b);
        let tile = opts.tile_size.max(1);
        let integrand = Integrand { vols: (fv, wv), cam, rect, po, weighted: req.weight.is_some() };
        let pixels = if nx * ny > tile * tile {
            let dir = opts.spill_dir.clone().unwrap_or_else(std::env::temp_dir);
            FramePixels::Store(project_tiled(comm, &integrand, tile, &dir, opts, &mut tel)?)
        } else {
            FramePixels::Values(project_untiled(comm, &integrand, &mut tel)?)
        };
        // A stop asked for during the frame left rows undone.
        crate::interrupt::check()?;
        tel.frames = 1;
        tel.bricks = fv.tree.bricks.len();
        tel.cells = fv.tree.num_cells();
        tel.bytes_read = self.dataset().source.bytes_read() - before.0;
        tel.os_bytes_read = crate::telemetry::os_bytes_read().saturating_sub(before.1);
        let field = self.hierarchy().resolve_field(&req.field)?;
        Ok(Frame {
            width: nx,
            height: ny,
            grey: false,
            pixels,
            telemetry: tel,
            color_tf: None,
            field,
            scaling: Scaling::Linear,
            line_scale: None,
        })
    }
}

/// Fold one rank's `(a, n)` of a pixel into `acc`: sums add; extremes
/// take the extreme over the ranks that saw data (`n > 0`).
fn combine_projection(acc: &mut [f64], a: f64, n: f64, method: ProjectMethod) {
    match method {
        ProjectMethod::Integrate => {
            acc[0] += a;
            acc[1] += n;
        }
        m if n > 0.0 => {
            acc[0] = match (acc[1] > 0.0, m) {
                (false, _) => a,
                (true, ProjectMethod::Max) => acc[0].max(a),
                (true, _) => acc[0].min(a),
            };
            acc[1] = 1.0;
        }
        _ => {}
    }
}

/// The value of a projected pixel from its combined `(a, n)`.
fn projection_value(a: f64, n: f64, weighted: bool) -> f64 {
    if weighted {
        if n > 0.0 {
            a / n
        } else {
            0.0
        }
    } else {
        a
    }
}

/// What a projection integrates on this rank, tiled or not: the field's
/// (and weight's) volume, the camera, the rank's footprint on the image,
/// and the method.
#[derive(Clone, Copy)]
struct Integrand<'a> {
    vols: (&'a Volume, Option<&'a Volume>),
    cam: &'a Camera,
    /// This rank's footprint on the image.
    rect: PixelRect,
    po: ProjectOptions,
    /// `sum f w dl / sum w dl`.
    weighted: bool,
}

impl Integrand<'_> {
    /// This rank's `(a, n)` of each pixel of its footprint on the tile `t`.
    fn sums(&self, t: PixelRect) -> Result<Vec<[f64; 2]>> {
        Ok(raycast::project_with(self.vols.0, self.vols.1, self.cam, self.rect.intersect(&t), self.po))
    }
}

/// A projection of at most `tile_size`^2 pixels, on rank 0.
fn project_untiled(comm: &dyn Comm, p: &Integrand, tel: &mut Telemetry) -> Result<Option<ScalarImage>> {
    let Integrand { cam, rect, po, weighted, .. } = *p;
    let me = comm.rank();
    let (nx, ny) = cam.resolution();
    let full_rect = PixelRect::full(nx, ny);
    let tiles = [full_rect];
    let schedule = Schedule { tiles: &tiles, ahead: 0, pool: None, progress: false, rank: me };
    let mut out = None;
    tiles::run(
        &schedule,
        &|t| p.sums(t),
        |_, sums, tel| {
            fault::enter("gather", me)?;
            // Rank 0 starts from its own sums (no copy when they cover the
            // image); the others' footprints are added in place from the
            // received bytes, row by row.
            let full = tel.time("composite", || -> Result<Option<Vec<f64>>> {
                let add = |full: &mut [f64], x0: usize, y0: usize, w: usize, h: usize, v: &[f64]| {
                    for r in 0..h {
                        let dst = &mut full[2 * ((y0 + r) * nx + x0)..2 * ((y0 + r) * nx + x0 + w)];
                        let src = &v[2 * r * w..2 * (r + 1) * w];
                        if po.method == ProjectMethod::Integrate {
                            for (d, s) in dst.iter_mut().zip(src) {
                                *d += s;
                            }
                        } else {
                            for (d, s) in dst.chunks_exact_mut(2).zip(src.chunks_exact(2)) {
                                combine_projection(d, s[0], s[1], po.method);
                            }
                        }
                    }
                };
                let own = sums.as_flattened();
                if me == 0 {
                    let mut full = if rect == full_rect {
                        sums
                    } else {
                        let mut f = vec![0.0f64; 2 * nx * ny];
                        add(&mut f, rect.x0, rect.y0, rect.w, rect.h, own);
                        f.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
                    };
                    for r in 1..comm.size() {
                        let b = comm.recv(r, TAG_PROJECT)?;
                        let v: std::borrow::Cow<[f64]> = match bytemuck::try_cast_slice(&b) {
                            Ok(v) => std::borrow::Cow::Borrowed(v),
                            Err(_) => std::borrow::Cow::Owned(bytemuck::pod_collect_to_vec(&b)),
                        };
                        let (x0, y0, w, h) = (v[0] as usize, v[1] as usize, v[2] as usize, v[3] as usize);
                        add(full.as_flattened_mut(), x0, y0, w, h, &v[4..]);
                    }
                    Ok(Some(full.into_flattened()))
                } else {
                    let mut msg: Vec<f64> = Vec::with_capacity(4 + own.len());
                    msg.extend([rect.x0 as f64, rect.y0 as f64, rect.w as f64, rect.h as f64]);
                    msg.extend_from_slice(own);
                    comm.send(0, TAG_PROJECT, bytemuck::cast_slice(&msg))?;
                    Ok(None)
                }
            })?;
            if me != 0 {
                tel.bytes_sent = (8 * (4 + 2 * rect.area())) as u64;
            }
            out = full.map(|full| {
                let data = (0..nx * ny).map(|i| projection_value(full[2 * i], full[2 * i + 1], weighted)).collect();
                ScalarImage { width: nx, height: ny, data }
            });
            Ok(())
        },
        tel,
    )?;
    Ok(out)
}

/// A projection larger than `tile`^2: tile by tile, every rank projects
/// its footprint on the tile and rank 0 combines one tile at a time and
/// writes its rows into a store of float64 values (a file in `dir`).
fn project_tiled(
    comm: &dyn Comm,
    p: &Integrand,
    tile: usize,
    dir: &Path,
    opts: &FrameOptions,
    tel: &mut Telemetry,
) -> Result<Option<ValueStore>> {
    use std::os::unix::fs::FileExt;
    let Integrand { cam, rect, po, weighted, .. } = *p;
    let me = comm.rank();
    let (nx, ny) = cam.resolution();
    let io = |p: &Path, e: std::io::Error| Error::Io { path: p.to_path_buf(), message: e.to_string() };
    let mut store = if me == 0 {
        static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let p = dir.join(format!(".brickcast-projection-{}-{n}.f64.partial", std::process::id()));
        let file = crate::output::plan::temps::create(&p).map_err(|e| io(&p, e))?;
        Some(ValueStore { file, path: p, min_positive: f64::INFINITY, max: f64::NEG_INFINITY })
    } else {
        None
    };
    let tiles = tiles::tile_rects(nx, ny, tile);
    let schedule = Schedule { tiles: &tiles, ahead: 0, pool: None, progress: me == 0 && opts.progress, rank: me };
    let mut sent = 0u64;
    tiles::run(
        &schedule,
        &|t| p.sums(t),
        |k, sums, tel| {
            let trect = tiles[k];
            let r = rect.intersect(&trect);
            fault::enter("gather", me)?;
            let mut msg: Vec<f64> = vec![r.x0 as f64, r.y0 as f64, r.w as f64, r.h as f64];
            msg.extend(sums.iter().flatten());
            if me != 0 {
                sent += 8 * msg.len() as u64;
            }
            let parts = tel.time("composite", || -> Result<Option<Vec<Vec<u8>>>> {
                if comm.size() == 1 {
                    Ok(Some(vec![bytemuck::cast_slice(&msg).to_vec()]))
                } else {
                    comm.gather(bytemuck::cast_slice(&msg))
                }
            })?;
            if let (Some(parts), Some(st)) = (parts, store.as_mut()) {
                let (tw, th) = (trect.w, trect.h);
                let mut acc = vec![0.0f64; 2 * tw * th];
                for p in parts {
                    let v: Vec<f64> = bytemuck::pod_collect_to_vec(&p);
                    let (x0, y0, w, h) = (v[0] as usize, v[1] as usize, v[2] as usize, v[3] as usize);
                    for rr in 0..h {
                        for c in 0..w {
                            let i = (y0 + rr - trect.y0) * tw + (x0 + c - trect.x0);
                            let j = 4 + 2 * (rr * w + c);
                            combine_projection(&mut acc[2 * i..2 * i + 2], v[j], v[j + 1], po.method);
                        }
                    }
                }
                tel.peak_image_bytes = tel.peak_image_bytes.max(8 * acc.len() as u64);
                tel.time("write", || -> Result<()> {
                    for rr in 0..th {
                        let row: Vec<f64> = (0..tw)
                            .map(|c| {
                                let i = rr * tw + c;
                                let v = projection_value(acc[2 * i], acc[2 * i + 1], weighted);
                                if v > 0.0 && v.is_finite() {
                                    st.min_positive = st.min_positive.min(v);
                                    st.max = st.max.max(v);
                                }
                                v
                            })
                            .collect();
                        let px = ((trect.y0 + rr) * nx + trect.x0) as u64;
                        st.file.write_all_at(bytemuck::cast_slice(&row), 8 * px).map_err(|e| io(&st.path, e))?;
                    }
                    Ok(())
                })?;
            }
            Ok(())
        },
        tel,
    )?;
    tel.bytes_sent = sent;
    fault::enter("write", me)?;
    Ok(store)
}
