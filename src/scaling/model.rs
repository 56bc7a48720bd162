//! The cost model (docs/tuning.md, "The cost model"): the bytes and
//! rounds of the binary-swap composite, the image buffers per rank, and the
//! [`Model`] calibrated on measured runs that predicts a [`Case`]'s phase
//! times and memory.

use super::fit::{fit_proportional, least_squares, least_squares_nonneg, rel_weights};
use super::records::{tiles_of, Run};
use super::{BUILD, LOAD, RENDER, WRITE};
use crate::error::{Error, Result};
use std::collections::BTreeMap;

/// Bytes of one partial-image pixel: 3 float32 colours + 3 float32
/// transmittances ([`crate::image::Pixel`]).
pub const PIXEL_BYTES: f64 = std::mem::size_of::<crate::image::Pixel>() as f64;

/// Bytes per pixel rank 0 holds for the whole image of an untiled render:
/// the gathered partial image (24), its RGBA float copy (16) and the
/// writers' buffers (16 + 3), as the pipeline accounts `img_MB`.
pub const FULL_IMAGE_BYTES_PER_PIXEL: f64 = PIXEL_BYTES + 16.0 + 16.0 + 3.0;

/// Pixel bytes a rank sends in binary swap: N b (1 - 1/P).
pub fn swap_bytes(ranks: usize, pixels: f64) -> f64 {
    PIXEL_BYTES * pixels * (1.0 - 1.0 / ranks as f64)
}

/// Binary-swap rounds of an image: log2 P per tile.
pub fn rounds(ranks: usize, tiles: usize) -> f64 {
    (ranks as f64).log2() * tiles as f64
}

/// Bytes rank 0 receives in the final gather: N b (1 - 1/P) untiled; none
/// when tiled (tiles are written without a gather).
pub fn gather_bytes(ranks: usize, pixels: f64, tiled: bool) -> f64 {
    if tiled {
        0.0
    } else {
        swap_bytes(ranks, pixels)
    }
}

/// Image buffers of (rank 0, any other rank), bytes. Untiled: rank 0 holds
/// its band N b / P and the whole image (N x 59 B); another rank its
/// render footprint (about N P^(-2/3) pixels, a 1/P box of a cube seen
/// from outside) and half as much received in a swap round. Tiled (T^2 the
/// tile's pixels): every rank two tiles' partial images plus its bands of
/// all tiles (N b / P); rank 0 also a PNG strip and the one it receives
/// (2 x 3 W T).
pub fn image_bytes(ranks: usize, image: (usize, usize), tile: usize) -> (f64, f64) {
    let (w, h) = (image.0 as f64, image.1 as f64);
    let n = w * h;
    let p = ranks as f64;
    if tiles_of(image, tile) > 1 {
        let t2 = (tile as f64).min(w) * (tile as f64).min(h);
        // Tiles in flight (up to 3 rendered ahead or rendering, one
        // compositing with its parts: `budget::image_bytes`).
        let other = 5.0 * PIXEL_BYTES * t2 + PIXEL_BYTES * n / p;
        (other + 6.0 * w * (tile as f64).min(h), other)
    } else {
        let rank0 = PIXEL_BYTES * n / p + FULL_IMAGE_BYTES_PER_PIXEL * n;
        let other = 1.5 * PIXEL_BYTES * n * p.powf(-2.0 / 3.0);
        (rank0, other)
    }
}

/// One configuration to predict.
#[derive(Clone, Debug)]
pub struct Case {
    pub ranks: usize,
    pub threads: usize,
    pub image: (usize, usize),
    pub tile_size: usize,
    /// Bytes of field data read, summed over ranks.
    pub data_bytes: f64,
}

impl Case {
    pub(super) fn of(run: &Run) -> Case {
        Case {
            ranks: run.ranks(),
            threads: run.threads(),
            image: run.image(),
            tile_size: run.tile_size(),
            data_bytes: run.bytes_read(),
        }
    }
    pub(super) fn pixels(&self) -> f64 {
        self.image.0 as f64 * self.image.1 as f64
    }
    pub(super) fn tiles(&self) -> usize {
        tiles_of(self.image, self.tile_size)
    }
}

/// The model's times (s) and memory (bytes) for one [`Case`].
#[derive(Clone, Debug)]
pub struct Prediction {
    pub load: f64,
    pub build: f64,
    pub render: f64,
    pub composite: f64,
    pub write: f64,
    pub other: f64,
    pub total: f64,
    /// Peak RSS of rank 0 and of another rank (`None` uncalibrated).
    pub mem_rank0: Option<f64>,
    pub mem_other: Option<f64>,
}

/// The fitted constants (docs/tuning.md, "The cost model").
#[derive(Clone, Debug)]
pub struct Model {
    pub dataset: String,
    pub command: String,
    /// Render: pixels per core-second (render = N / (P T rate)).
    pub rate: f64,
    /// Composite: seconds per binary-swap round.
    pub alpha: f64,
    /// Composite: seconds per byte a rank sends in the swap.
    pub beta: f64,
    /// Gather: seconds per byte rank 0 receives (1 / beta').
    pub gamma: f64,
    /// How the composite constants were obtained.
    pub composite_fit: String,
    /// Read + build: seconds per byte of data per rank.
    pub build: f64,
    /// Write: seconds per pixel.
    pub write: f64,
    /// Write: fixed seconds (0 unless the runs have two image sizes or more).
    pub write_fixed: f64,
    /// Load (metadata, open): seconds, the mean of the runs.
    pub load: f64,
    /// Untimed rest of the wall time: seconds, the mean of the runs.
    pub other: f64,
    /// Memory: fixed bytes per rank and the factor on data bytes per rank.
    pub memory: Option<(f64, f64)>,
    pub memory_fit: String,
    /// Reference data: bytes read summed over ranks, and bricks, of the
    /// calibration run with the fewest ranks.
    pub data_bytes: f64,
    pub bricks: f64,
    /// Threads per rank of most calibration runs.
    pub threads: usize,
    pub runs: usize,
}

impl Model {
    /// Fit the model to `runs` (one dataset and command). `alpha`: fix the
    /// composite latency instead of fitting it.
    pub fn calibrate(runs: &[Run], alpha: Option<f64>) -> Result<Model> {
        let Some(first) = runs.first() else {
            return Err(Error::Message("no calibration runs".into()));
        };
        // Render: t = N / (P T) / rate.
        let rr: Vec<&Run> = runs.iter().filter(|r| r.phase(RENDER) > 0.0).collect();
        let x: Vec<f64> = rr.iter().map(|r| r.pixels() / r.cores() as f64).collect();
        let y: Vec<f64> = rr.iter().map(|r| r.phase(RENDER)).collect();
        let inv_rate = fit_proportional(&x, &y)
            .filter(|c| *c > 0.0)
            .ok_or_else(|| Error::Message("the calibration runs have no render times to fit".into()))?;
        // Composite, from runs of 2 ranks or more.
        let multi: Vec<&Run> = runs.iter().filter(|r| r.ranks() >= 2).collect();
        if multi.is_empty() {
            return Err(Error::Message(
                "scaling predict needs a calibration run of 2 ranks or more: the composite is fitted from those".into(),
            ));
        }
        let feats = |r: &Run| {
            let n = r.pixels();
            let tiled = r.tiles() > 1;
            (rounds(r.ranks(), r.tiles()), swap_bytes(r.ranks(), n), gather_bytes(r.ranks(), n, tiled))
        };
        let yc: Vec<f64> = multi.iter().map(|r| r.composite_path()).collect();
        let wc = rel_weights(&yc);
        let any_tiled = multi.iter().any(|r| r.tiles() > 1);
        let any_untiled = multi.iter().any(|r| r.tiles() == 1);
        let (a, b, g, how) = match alpha {
            Some(a) => {
                let y2: Vec<f64> = multi.iter().zip(&yc).map(|(r, t)| t - a * feats(r).0).collect();
                let sep = any_tiled && any_untiled;
                let rows: Vec<Vec<f64>> = multi
                    .iter()
                    .map(|r| {
                        let f = feats(r);
                        if sep {
                            vec![f.1, f.2]
                        } else {
                            vec![f.1 + f.2]
                        }
                    })
                    .collect();
                let c = least_squares_nonneg(&rows, &y2, &wc).unwrap_or(vec![0.0; rows[0].len()]);
                if sep {
                    (a, c[0], c[1], "alpha fixed by --alpha; beta, gamma fitted".to_string())
                } else {
                    (a, c[0], c[0], "alpha fixed by --alpha; beta fitted, gamma = beta (not separable)".to_string())
                }
            }
            None => {
                let three = (any_tiled && any_untiled)
                    .then(|| {
                        let rows: Vec<Vec<f64>> = multi
                            .iter()
                            .map(|r| {
                                let f = feats(r);
                                vec![f.0, f.1, f.2]
                            })
                            .collect();
                        least_squares_nonneg(&rows, &yc, &wc)
                    })
                    .flatten();
                if let Some(c) = three {
                    (c[0], c[1], c[2], "alpha, beta, gamma fitted (tiled and untiled runs)".to_string())
                } else {
                    let rows: Vec<Vec<f64>> = multi
                        .iter()
                        .map(|r| {
                            let f = feats(r);
                            vec![f.0, f.1 + f.2]
                        })
                        .collect();
                    match least_squares_nonneg(&rows, &yc, &wc) {
                        Some(c) => (
                            c[0],
                            c[1],
                            c[1],
                            "alpha, beta fitted; gamma = beta (the gather's bytes are proportional to the swap's \
                             in these runs)"
                                .to_string(),
                        ),
                        None => {
                            // alpha and beta are not separable (one
                            // configuration): alpha from the run that
                            // sends the fewest bytes (latency-bound), beta
                            // from what the others leave.
                            let k = (0..multi.len())
                                .min_by(|&i, &j| {
                                    let (fi, fj) = (feats(multi[i]), feats(multi[j]));
                                    (fi.1 + fi.2).total_cmp(&(fj.1 + fj.2))
                                })
                                .unwrap();
                            let a = yc[k] / feats(multi[k]).0.max(1e-12);
                            let rest: Vec<usize> = (0..multi.len()).filter(|&i| i != k).collect();
                            let b = if rest.is_empty() {
                                0.0
                            } else {
                                let rows: Vec<Vec<f64>> = rest
                                    .iter()
                                    .map(|&i| {
                                        let f = feats(multi[i]);
                                        vec![f.1 + f.2]
                                    })
                                    .collect();
                                let y2: Vec<f64> = rest.iter().map(|&i| yc[i] - a * feats(multi[i]).0).collect();
                                let w2: Vec<f64> = rest.iter().map(|&i| wc[i]).collect();
                                least_squares_nonneg(&rows, &y2, &w2).map(|c| c[0]).unwrap_or(0.0)
                            };
                            (
                                a,
                                b,
                                b,
                                "alpha and beta not separable (one composite configuration): alpha from the \
                                 smallest run, beta from the rest (0 if none), gamma = beta; calibrate with two \
                                 image sizes at 2+ ranks, or give --alpha"
                                    .to_string(),
                            )
                        }
                    }
                }
            }
        };
        let how = if alpha.is_none() && !how.starts_with("alpha and beta not separable") {
            let zero: Vec<&str> =
                [("alpha", a), ("beta", b)].iter().filter(|(_, v)| *v == 0.0).map(|(n, _)| *n).collect();
            if zero.is_empty() {
                how
            } else {
                format!(
                    "{how}; {} came out negative and is fixed at 0 (noisy runs: repeat them, or add a larger image)",
                    zero.join(" and ")
                )
            }
        } else {
            how
        };
        // Read + build: t = c_b D / P.
        let xb: Vec<f64> = runs.iter().map(|r| r.bytes_read() / r.ranks() as f64).collect();
        let yb: Vec<f64> = runs.iter().map(|r| r.phase(BUILD)).collect();
        let build = if xb.iter().any(|&v| v > 0.0) && yb.iter().any(|&v| v > 0.0) {
            let idx: Vec<usize> = (0..runs.len()).filter(|&i| yb[i] > 0.0).collect();
            fit_proportional(
                &idx.iter().map(|&i| xb[i]).collect::<Vec<_>>(),
                &idx.iter().map(|&i| yb[i]).collect::<Vec<_>>(),
            )
            .unwrap_or(0.0)
            .max(0.0)
        } else {
            0.0
        };
        // Write: t = w0 + c_w N (w0: the encoder's and the file's fixed
        // cost; only with two image sizes or more).
        let wr: Vec<&Run> = runs.iter().filter(|r| r.phase(WRITE) > 0.0).collect();
        let yw: Vec<f64> = wr.iter().map(|r| r.phase(WRITE)).collect();
        let rows: Vec<Vec<f64>> = wr.iter().map(|r| vec![1.0, r.pixels()]).collect();
        let (write_fixed, write) = match least_squares_nonneg(&rows, &yw, &rel_weights(&yw)) {
            Some(c) => (c[0], c[1]),
            None => {
                (0.0, fit_proportional(&wr.iter().map(|r| r.pixels()).collect::<Vec<_>>(), &yw).unwrap_or(0.0).max(0.0))
            }
        };
        let nr = runs.len() as f64;
        let load = runs.iter().map(|r| r.phase(LOAD)).sum::<f64>() / nr;
        let other = runs
            .iter()
            .map(|r| {
                r.total() - (r.phase(LOAD) + r.phase(BUILD) + r.phase(RENDER) + r.composite_path() + r.phase(WRITE))
            })
            .sum::<f64>()
            / nr;
        // Reference data: the run with the fewest ranks.
        let refr = runs.iter().min_by_key(|r| (r.ranks(), r.threads())).unwrap();
        // Threads: the most common.
        let mut tc: BTreeMap<usize, usize> = BTreeMap::new();
        for r in runs {
            *tc.entry(r.threads()).or_default() += 1;
        }
        let threads = tc.iter().max_by_key(|(t, c)| (**c, std::cmp::Reverse(**t))).map(|(t, _)| *t).unwrap_or(1);
        // Memory of rank 0: RSS - image = M0 + k D / P, from the MPI runs
        // when there are some (MPI's libraries and shared-memory segments
        // are part of a rank's fixed memory at any larger P).
        let mut mr: Vec<&Run> = runs.iter().filter(|r| r.rss_rank0() > 0.0).collect();
        if mr.iter().any(|r| r.first().mpi) {
            mr.retain(|r| r.first().mpi);
        }
        let (memory, memory_fit) = if mr.is_empty() {
            (None, "no peak_rss_bytes in the records: memory not calibrated".to_string())
        } else {
            let xm: Vec<f64> = mr.iter().map(|r| r.bytes_read() / r.ranks() as f64).collect();
            let ym: Vec<f64> =
                mr.iter().map(|r| r.rss_rank0() - image_bytes(r.ranks(), r.image(), r.tile_size()).0).collect();
            let rows: Vec<Vec<f64>> = xm.iter().map(|&v| vec![1.0, v]).collect();
            let spread = xm.iter().cloned().fold(0.0, f64::max) > 1.01 * xm.iter().cloned().fold(f64::MAX, f64::min);
            let fitted = spread
                .then(|| least_squares(&rows, &ym, &rel_weights(&ym)))
                .flatten()
                .filter(|c| c[0] >= 0.0 && (0.5..=4.0).contains(&c[1]));
            match fitted {
                Some(c) => (Some((c[0], c[1])), "M0 and k fitted (rank 0's peak RSS less its image buffers)".into()),
                None => {
                    let r0 = mr.iter().min_by_key(|r| (r.ranks(), r.image().0 * r.image().1)).unwrap();
                    let m0 = r0.rss_rank0()
                        - image_bytes(r0.ranks(), r0.image(), r0.tile_size()).0
                        - r0.bytes_read() / r0.ranks() as f64;
                    (
                        Some((m0.max(0.0), 1.0)),
                        format!(
                            "k = 1 assumed; M0 from the {}-rank{} run's rank-0 RSS less its image and data{}",
                            r0.ranks(),
                            if r0.first().mpi { " MPI" } else { "" },
                            if spread { " (a fit of k fell outside 0.5-4)" } else { "" }
                        ),
                    )
                }
            }
        };
        Ok(Model {
            dataset: first.dataset().to_string(),
            command: first.command().to_string(),
            rate: 1.0 / inv_rate,
            alpha: a,
            beta: b,
            gamma: g,
            composite_fit: how,
            build,
            write,
            write_fixed,
            load,
            other,
            memory,
            memory_fit,
            data_bytes: refr.bytes_read(),
            bricks: refr.bricks(),
            threads,
            runs: runs.len(),
        })
    }

    /// The model's times and memory for `c`.
    pub fn predict(&self, c: &Case) -> Prediction {
        let n = c.pixels();
        // Ranks beyond one per brick hold no data: they neither build nor
        // render (the data's share and the render work stop shrinking).
        let bricks = if self.data_bytes > 0.0 && self.bricks > 0.0 {
            self.bricks * c.data_bytes / self.data_bytes
        } else {
            f64::INFINITY
        };
        let p = (c.ranks as f64).min(bricks.max(1.0));
        let tiles = c.tiles();
        let render = n / (p * c.threads as f64 * self.rate);
        let composite = if c.ranks > 1 {
            self.alpha * rounds(c.ranks, tiles)
                + self.beta * swap_bytes(c.ranks, n)
                + self.gamma * gather_bytes(c.ranks, n, tiles > 1)
        } else {
            0.0
        };
        let build = self.build * c.data_bytes / p;
        let write = self.write_fixed + self.write * n;
        let total = self.load + build + render + composite + write + self.other;
        let (i0, i1) = image_bytes(c.ranks, c.image, c.tile_size);
        let mem = self.memory.map(|(m0, k)| m0 + k * c.data_bytes / p);
        Prediction {
            load: self.load,
            build,
            render,
            composite,
            write,
            other: self.other,
            total,
            mem_rank0: mem.map(|m| m + i0),
            mem_other: if c.ranks > 1 { mem.map(|m| m + i1) } else { None },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::records::Record;
    use super::super::{COMPOSITE, TOTAL};
    use super::*;

    /// A run of `ranks` x `threads` on `image`, every rank's phases the
    /// model's own times (constants below), `data` bytes read in all.
    fn run(ranks: usize, threads: usize, image: (usize, usize), data: f64) -> Run {
        let (rate, alpha, beta, gamma, c_b, w0, c_w, load) = (2e7, 1e-3, 2e-9, 5e-9, 3e-9, 0.02, 4e-8, 0.25);
        let n = image.0 as f64 * image.1 as f64;
        let tiles = tiles_of(image, 2048);
        let mut phases = [0.0; 6];
        phases[LOAD] = load;
        phases[BUILD] = c_b * data / ranks as f64;
        phases[RENDER] = n / (ranks * threads) as f64 / rate;
        phases[COMPOSITE] = if ranks > 1 {
            alpha * rounds(ranks, tiles) + beta * swap_bytes(ranks, n) + gamma * gather_bytes(ranks, n, tiles > 1)
        } else {
            0.0
        };
        phases[WRITE] = w0 + c_w * n;
        phases[TOTAL] = phases[..TOTAL].iter().sum();
        let recs = (0..ranks)
            .map(|rank| Record {
                line: rank + 1,
                command: "render".into(),
                dataset: "sim".into(),
                rank,
                ranks,
                threads,
                image,
                tile_size: 2048,
                phases,
                bytes_sent: 0.0,
                bytes_read: data / ranks as f64,
                peak_rss: 0.0,
                bricks: 64.0 / ranks as f64,
                mpi: ranks > 1,
                node_cores: None,
                ranks_per_node: None,
                nodes: None,
            })
            .collect();
        Run { file: "m.jsonl".into(), recs }
    }

    #[test]
    fn runs_that_follow_the_model_give_back_its_constants() {
        let d = 1e9;
        // Tiled and untiled runs at 2+ ranks, two image sizes or more.
        let runs = [
            run(1, 2, (1024, 1024), d),
            run(2, 1, (1024, 1024), d),
            run(4, 2, (2048, 1536), d),
            run(8, 1, (4096, 4096), d),
            run(4, 4, (6144, 2048), d),
            run(16, 1, (1024, 768), d),
        ];
        assert!(runs.iter().any(|r| r.tiles() > 1) && runs.iter().any(|r| r.ranks() > 1 && r.tiles() == 1));
        let m = Model::calibrate(&runs, None).unwrap();
        let near = |got: f64, want: f64, what: &str| {
            assert!((got / want - 1.0).abs() < 1e-6, "{what}: {got:e}, not {want:e} ({m:?})");
        };
        near(m.rate, 2e7, "rate");
        near(m.alpha, 1e-3, "alpha");
        near(m.beta, 2e-9, "beta");
        near(m.gamma, 5e-9, "gamma");
        near(m.build, 3e-9, "c_b");
        near(m.write_fixed, 0.02, "w0");
        near(m.write, 4e-8, "c_w");
        near(m.load, 0.25, "load");
        assert!(m.other.abs() < 1e-12, "other {}", m.other);
        assert!(m.composite_fit.starts_with("alpha, beta, gamma fitted"), "{}", m.composite_fit);
        assert_eq!((m.data_bytes, m.bricks, m.threads, m.runs), (d, 64.0, 1, 6));
        assert!(m.memory.is_none());
        // It predicts the runs it was fitted to.
        for r in &runs {
            let p = m.predict(&Case::of(r));
            near(p.total, r.total(), "total");
            near(p.render, r.phase(RENDER), "render");
        }
    }
}
