//! Volume renders of plane-parallel views 8 rays at a time (issue 9,
//! `src/raycast/vr_packets.rs`): each lane does what the ray-by-ray kernel
//! does for its ray, so the image must be the same to the bit. Checked on
//! real AMR data and a uniform grid, for views that enter bricks through
//! every kind of face, run along an axis or in a lattice plane, start and
//! end inside bricks, with bricks of 8 to 64 cells, ghost zones on and
//! off, grey and per-channel opacity, both path units, empty-space
//! skipping of cells and of bricks, and early termination.

use crate::common::*;
use brickcast::camera::{PixelRect, PlaneParallel};
use brickcast::raycast::{self, PathUnit, RenderOptions};
use brickcast::volume::{Contents, Scaling, Volume};

fn vertex_volume(path: &std::path::Path, brick: i64, ghost: bool) -> Volume {
    let contents = Contents { vertices: true, cells: false, stats: true };
    brick_volume(path.to_str().unwrap(), Some("density"), brick, Scaling::Log10, ghost, contents)
}

fn bits(p: &brickcast::image::Pixel) -> [u32; 6] {
    [p.c[0], p.c[1], p.c[2], p.t[0], p.t[1], p.t[2]].map(f32::to_bits)
}

/// Packets against ray by ray on `rel` for every view; returns the
/// packet renders' own kernel counts summed (cells and bricks skipped,
/// rays stopped), so the caller can check the features were exercised.
fn compare(rel: &str, bricks: &[i64], n: usize, range: (f64, f64), termination: Option<f64>) -> [u64; 3] {
    let Some(path) = shared_path(rel) else { return [1; 3] };
    if raycast::kernel_name(&RenderOptions { simd: simd(), ..RenderOptions::new(7, PathUnit::Code) }) != "avx512" {
        note_skip(&format!(
            "{rel}: the AVX-512 kernel does not run here (no AVX-512, or BRICKCAST_SIMD caps it): packets were not compared with ray by ray"
        ));
        return [1; 3];
    }
    let mut seen = [0u64; 3];
    let mut lit = 0;
    for &brick in bricks {
        for ghost in [false, true] {
            let vol = vertex_volume(&path, brick, ghost);
            for grey in [false, true] {
                let tf = brickcast::transfer::default_tf(range, grey, None).unwrap().lookup();
                for (k, &(normal, north, center, width, depth)) in walk_views().iter().enumerate() {
                    let unit = if k % 2 == 0 { PathUnit::Depth } else { PathUnit::Code };
                    let cam = PlaneParallel::new(center, normal, north, (width, width), depth, n, n + 3).unwrap();
                    let rect = PixelRect::full(n, n + 3);
                    let on = RenderOptions {
                        early_termination: termination.or(RenderOptions::new(7, unit).early_termination),
                        ..RenderOptions::new(7, unit)
                    };
                    let off = RenderOptions { packets: false, ..on.clone() };
                    let (a, st) = raycast::render_counted(&vol, &cam, &tf, &on, rect, None, None).unwrap();
                    let b = raycast::render(&vol, &cam, &tf, &off, rect).unwrap();
                    lit += b.pixels.iter().filter(|p| p.c.iter().any(|&c| c > 0.0)).count();
                    for (i, (pa, pb)) in a.pixels.iter().zip(&b.pixels).enumerate() {
                        assert_eq!(
                            bits(pa),
                            bits(pb),
                            "{rel} bricks {brick} ghost {ghost} grey {grey} view {k} pixel {i}: packets {pa:?}, ray by ray {pb:?}"
                        );
                    }
                    // The packets' own counts (this render's alone).
                    for (s, n) in seen.iter_mut().zip([st.skipped_cells, st.skipped_bricks, st.stopped]) {
                        *s += n;
                    }
                }
            }
        }
    }
    let all = bricks.len() * 4 * walk_views().len() * n * (n + 3);
    assert!(lit > all / 10, "{rel}: only {lit} of {all} pixels lit: this tests little");
    seen
}

#[test]
fn packets_equal_ray_by_ray_on_amr_data() {
    // A narrow table: many cells and whole bricks lie outside it.
    let seen = compare("reference/data/amr3.h5", &[8, 32], 61, (-1.5, 0.5), None);
    assert!(seen[0] > 0 && seen[1] > 0, "no cell or brick was skipped: {seen:?}");
}

#[test]
fn packets_equal_ray_by_ray_on_a_uniform_grid() {
    // A wide table on a dense grid, and a high termination threshold: many
    // rays stop early, in the middle of bricks and of batches.
    let seen = compare("reference/data/u128.h5", &[64], 45, (-4.5, 0.5), Some(0.6));
    assert!(seen[2] > 0, "no ray stopped early: {seen:?}");
}
