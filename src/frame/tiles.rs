//! The frame executor: one loop over an image's tiles (one tile for an
//! untiled image) for renders and projections alike. Each tile is
//! integrated on this rank's footprint (`integrate`, on the rayon pool) and
//! then combined over the ranks (`combine`, on the calling thread, where
//! MPI runs): composited in visibility order for renders, summed for
//! projections.

use crate::camera::PixelRect;
use crate::error::{Error, Result};
use crate::fault;
use crate::telemetry::Telemetry;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// The tiles of an `nx x ny` image, row by row (the last ones cut short).
pub(crate) fn tile_rects(nx: usize, ny: usize, tile: usize) -> Vec<PixelRect> {
    (0..ny)
        .step_by(tile)
        .flat_map(|ty| {
            (0..nx).step_by(tile).map(move |tx| PixelRect {
                x0: tx,
                y0: ty,
                w: tile.min(nx - tx),
                h: tile.min(ny - ty),
            })
        })
        .collect()
}

/// How the executor runs.
pub(super) struct Schedule<'a> {
    pub tiles: &'a [PixelRect],
    /// Tiles integrated ahead of the combining, on a helper thread (0: in
    /// lock-step on the calling thread).
    pub ahead: usize,
    /// The helper thread's pool (`None`: rayon's global pool).
    pub pool: Option<&'a rayon::ThreadPool>,
    /// A progress bar over the tiles (rank 0, more than one tile).
    pub progress: bool,
    pub rank: usize,
}

/// Run every tile of `s` through `integrate` and `combine`, in order.
///
/// In lock-step (`ahead == 0`) the phase "render" is `integrate`'s time.
/// Running ahead, a helper thread integrates the tiles in order, up to
/// `ahead` tiles ahead of the calling thread, which combines them as they
/// come (MPI stays on it; its waits sleep, see `comm::poll`). A rank that
/// waits for a slower peer on one tile spends the wait integrating the next
/// ones, so per-tile imbalance cancels over the tiles instead of adding up.
/// Then "render" is the helper's integrate time (overlapped), "composite"
/// the calling thread's combine work without its waits for peers, and
/// `wait_s` its waits for the helper and for peers.
pub(super) fn run<P: Send>(
    s: &Schedule,
    integrate: &(dyn Fn(PixelRect) -> Result<P> + Sync),
    mut combine: impl FnMut(usize, P, &mut Telemetry) -> Result<()>,
    tel: &mut Telemetry,
) -> Result<()> {
    let mut progress = crate::progress::Progress::new(s.tiles.len() as u64, "tile", String::new(), s.progress);
    if s.ahead == 0 {
        for (i, t) in s.tiles.iter().enumerate() {
            fault::enter("render", s.rank)?;
            let part = tel.time("render", || integrate(*t))?;
            combine(i, part, tel)?;
            progress.done(i as u64 + 1);
        }
        return Ok(());
    }
    let render_ns = AtomicU64::new(0);
    let timed = |t: PixelRect| {
        let t0 = std::time::Instant::now();
        let r = match s.pool {
            Some(p) => p.install(|| integrate(t)),
            None => integrate(t),
        };
        render_ns.fetch_add(t0.elapsed().as_nanos() as u64, Ordering::Relaxed);
        r
    };
    let (wait0, comp0) = (crate::comm::wait_seconds(), tel.get("composite"));
    let stop = AtomicBool::new(false);
    std::thread::scope(|sc| -> Result<()> {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Result<P>>(s.ahead);
        let (stop, timed, tiles) = (&stop, &timed, s.tiles);
        sc.spawn(move || {
            for t in tiles {
                if stop.load(Ordering::Relaxed) || tx.send(timed(*t)).is_err() {
                    break;
                }
            }
        });
        let mut each = || -> Result<()> {
            for i in 0..tiles.len() {
                fault::enter("render", s.rank)?;
                let t_wait = std::time::Instant::now();
                let part = rx.recv().map_err(|_| Error::invalid("the tile renderer stopped (a render panicked)"))??;
                tel.wait_s += t_wait.elapsed().as_secs_f64();
                combine(i, part, tel)?;
                progress.done(i as u64 + 1);
            }
            Ok(())
        };
        let r = each();
        // On an error the renderer stops after its current tile.
        stop.store(true, Ordering::Relaxed);
        drop(rx);
        r
    })?;
    let peer_wait = crate::comm::wait_seconds() - wait0;
    tel.wait_s += peer_wait;
    let render_s = render_ns.load(Ordering::Relaxed) as f64 * 1e-9;
    for ph in tel.phases.iter_mut() {
        match ph.0 {
            "render" => ph.1 += render_s,
            "composite" => ph.1 = comp0 + (ph.1 - comp0 - peer_wait).max(0.0),
            _ => {}
        }
    }
    if !tel.phases.iter().any(|p| p.0 == "render") {
        tel.phases.push(("render", render_s));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiles_cover_the_image_once_row_by_row() {
        for (nx, ny, t) in [(5, 3, 2), (4, 4, 4), (1, 1, 7), (9, 2, 3)] {
            let tiles = tile_rects(nx, ny, t);
            let mut seen = vec![0u8; nx * ny];
            for r in &tiles {
                assert!(r.w >= 1 && r.h >= 1 && r.w <= t && r.h <= t);
                for y in r.y0..r.y0 + r.h {
                    for x in r.x0..r.x0 + r.w {
                        seen[y * nx + x] += 1;
                    }
                }
            }
            assert!(seen.iter().all(|&c| c == 1), "{nx}x{ny} by {t}: {seen:?}");
            assert_eq!(tiles.len(), nx.div_ceil(t) * ny.div_ceil(t));
            // Row by row: y never decreases.
            assert!(tiles.windows(2).all(|w| w[0].y0 <= w[1].y0));
        }
    }

    #[test]
    fn both_schedules_combine_every_tile_once_in_order() {
        let tiles = tile_rects(7, 5, 2);
        for ahead in [0, 2] {
            let s = Schedule { tiles: &tiles, ahead, pool: None, progress: false, rank: 0 };
            let mut got = Vec::new();
            let mut tel = Telemetry::default();
            run(
                &s,
                &|r: PixelRect| Ok(r.x0 * 100 + r.y0),
                |i, p, _| {
                    got.push((i, p));
                    Ok(())
                },
                &mut tel,
            )
            .unwrap();
            let want: Vec<(usize, usize)> = tiles.iter().enumerate().map(|(i, r)| (i, r.x0 * 100 + r.y0)).collect();
            assert_eq!(got, want, "ahead {ahead}");
            assert!(tel.phases.iter().any(|p| p.0 == "render"));
        }
    }

    #[test]
    fn an_error_stops_the_loop_and_is_returned() {
        let tiles = tile_rects(4, 4, 1);
        for ahead in [0, 2] {
            let s = Schedule { tiles: &tiles, ahead, pool: None, progress: false, rank: 0 };
            let mut n = 0;
            let r = run(
                &s,
                &|r: PixelRect| if r.x0 == 2 && r.y0 == 1 { Err(Error::invalid("tile failed")) } else { Ok(()) },
                |_, _, _| {
                    n += 1;
                    Ok(())
                },
                &mut Telemetry::default(),
            );
            assert!(r.unwrap_err().to_string().contains("tile failed"));
            assert_eq!(n, 6, "ahead {ahead}: the tiles before the failing one are combined");
        }
    }
}
