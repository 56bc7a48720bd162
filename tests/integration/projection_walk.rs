//! The exact projection's slab walk (issue 9): per brick it integrates the
//! cells slab by slab along the ray's dominant axis (8 slabs per AVX-512
//! instruction where the CPU has it), where the reference walk steps cell
//! by cell; and its packets, which take plane-parallel views brick by
//! brick, 8 rays per instruction. All must give the same line integrals, to rounding, on real
//! AMR data, for views that enter bricks through every kind of face, that
//! run along an axis or in a lattice plane, and that end inside bricks.
//! And exact projections default to large bricks (cells only), which must
//! not change the image either.

use crate::common::*;
use brickcast::camera::{PixelRect, PlaneParallel};
use brickcast::raycast::{self, Walk};
use brickcast::volume::{Contents, Scaling, Volume};
use glam::DVec3;

fn cell_volume(spec: &str, brick: i64) -> Volume {
    let contents = Contents { vertices: false, cells: true, stats: true };
    brick_volume(spec, None, brick, Scaling::Linear, false, contents)
}

fn compare(spec: &str, brick: i64, n: usize) {
    if raycast::projection_kernel_name(simd()) != "avx512" {
        note_skip(&format!(
            "{spec}: the projection runs with {} here, where the slab walk and the packets are the cell walk: they were compared with themselves",
            raycast::projection_kernel_name(simd())
        ));
    }
    let vol = cell_volume(spec, brick);
    // The weight: the same field on the same bricks (a density-weighted
    // projection: sums of f w dl and w dl, not of f dl).
    let wvol = cell_volume(spec, brick);
    for (k, &(normal, north, center, width, depth)) in walk_views().iter().enumerate() {
        let cam = PlaneParallel::new(center, normal, north, (width, width), depth, n, n).unwrap();
        let rect = PixelRect::full(n, n);
        let cells = raycast::project_cells_walk(&vol, None, &cam, rect, Walk::Cells, simd());
        let peak = cells.iter().map(|p| p[0].abs()).fold(0.0, f64::max);
        let len = cells.iter().map(|p| p[1]).fold(0.0, f64::max);
        assert!(peak > 0.0 && len > 0.0, "{spec} view {k}: an empty projection tests nothing");
        let hit = cells.iter().filter(|p| p[1] > 0.0).count();
        assert!(hit > n * n / 10, "{spec} view {k}: only {hit} of {} rays meet the data", n * n);
        // Weighted (the AVX-512 slab lanes gather both fields; elsewhere
        // both walks are the cell walk).
        let wc = raycast::project_cells_walk(&vol, Some(&wvol), &cam, rect, Walk::Cells, simd());
        let (wpeak, wlen) = wc.iter().fold((0.0f64, 0.0f64), |m, p| (m.0.max(p[0].abs()), m.1.max(p[1].abs())));
        assert!(
            wpeak > 0.0 && wlen > 0.0 && wc.iter().zip(&cells).any(|(a, b)| a[0] != b[0]),
            "{spec} view {k}: the weight changes nothing"
        );
        for walk in [Walk::Slabs, Walk::Packets] {
            let ws = raycast::project_cells_walk(&vol, Some(&wvol), &cam, rect, walk, simd());
            for (i, (a, b)) in wc.iter().zip(&ws).enumerate() {
                assert!(
                    (a[0] - b[0]).abs() <= 1e-12 * wpeak && (a[1] - b[1]).abs() <= 1e-12 * wlen,
                    "{spec} brick {brick} view {k} pixel {i} (weighted): cell walk {a:?}, {walk:?} walk {b:?}"
                );
            }
        }
        for (walk, portable) in
            [(Walk::Slabs, false), (Walk::Slabs, true), (Walk::Packets, false), (Walk::Packets, true)]
        {
            let kernels = if portable { raycast::Simd::PORTABLE } else { simd() };
            let other = raycast::project_cells_walk(&vol, None, &cam, rect, walk, kernels);
            for (i, (a, b)) in cells.iter().zip(&other).enumerate() {
                let (dn, dd) = ((a[0] - b[0]).abs(), (a[1] - b[1]).abs());
                assert!(
                    dn <= 1e-12 * peak && dd <= 1e-12 * len,
                    "{spec} brick {brick} view {k} pixel {i} ({walk:?}, portable {portable}): cell walk {a:?}, other {b:?}"
                );
            }
        }
        // A rectangle off the corner (as a rank's footprint or a tile is):
        // the same sums as the full image's pixels there.
        let sub = PixelRect { x0: n / 5, y0: n / 3, w: n / 2 + 3, h: n / 2 - 1 };
        let part = raycast::project_cells_walk(&vol, None, &cam, sub, Walk::Packets, simd());
        for (i, p) in part.iter().enumerate() {
            let (r, c) = (sub.y0 + i / sub.w, sub.x0 + i % sub.w);
            let a = cells[r * n + c];
            assert!(
                (a[0] - p[0]).abs() <= 1e-12 * peak && (a[1] - p[1]).abs() <= 1e-12 * len,
                "{spec} brick {brick} view {k} pixel ({r}, {c}) of a sub-rectangle: {p:?}, full image {a:?}"
            );
        }
    }
}

/// Brick by brick, each pixel still adds its bricks in one order: the
/// sums are bit-identical on 1 and 3 threads (and the view is one where
/// many bricks overlap each pixel).
#[test]
fn packet_projection_is_bit_identical_for_any_thread_count() {
    let Some(p) = shared_path("reference/data/amr3.h5") else { return };
    let vol = cell_volume(p.to_str().unwrap(), 8);
    assert!(vol.tree.bricks.len() > 50, "{} bricks: too few to overlap", vol.tree.bricks.len());
    let n = 150;
    let cam =
        PlaneParallel::new(DVec3::splat(0.5), DVec3::new(0.7, -0.4, 1.0), DVec3::Z, (1.1, 1.1), 1.4, n, n).unwrap();
    let rect = PixelRect::full(n, n);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| raycast::project_cells_walk(&vol, None, &cam, rect, Walk::Packets, simd()))
    };
    let (one, three) = (run(1), run(3));
    assert!(one.iter().any(|p| p[1] > 0.0));
    assert!(one == three, "the projection depends on the thread count");
}

fn compare_shared(rel: &str, bricks: &[i64], n: usize) {
    let Some(p) = shared_path(rel) else { return };
    for &b in bricks {
        compare(p.to_str().unwrap(), b, n);
    }
}

#[test]
fn slab_walk_matches_cell_walk_on_amr_data() {
    // Small bricks (many faces, short slab runs) and the projection default.
    compare_shared("reference/data/amr3.h5", &[8, 256], 96);
}

#[test]
fn slab_walk_matches_cell_walk_on_a_uniform_grid() {
    compare_shared("reference/data/u128.h5", &[32, 256], 80);
}

/// `brickcast project` builds bricks of up to 256 cells unless told
/// otherwise (the log's brick count says which), and the image is the
/// one the render default's 32-cell bricks give, to rounding.
#[test]
fn projections_default_to_large_bricks_with_the_same_image() {
    let Some(p) = shared_path("reference/data/u128.h5") else { return };
    let dir = tempfile::tempdir().unwrap();
    let run = |extra: &[&str], name: &str| {
        let raw = dir.path().join(name);
        let mut args = vec![
            "project",
            p.to_str().unwrap(),
            "--normal",
            "1,0.6,0.3",
            "--resolution",
            "128x128",
            "--threads",
            "2",
            "--raw",
            raw.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let out = output_bounded(brickcast_cmd(0, &args), 300.0);
        let log = String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{log}");
        (read_npy(&raw).1, log)
    };
    let bricks = |log: &str| -> u64 {
        // The summary table: a header with "bricks", then rank 0's row.
        let lines: Vec<&str> = log.lines().collect();
        let h = lines.iter().position(|l| l.contains("bricks") && l.contains("rank")).expect("summary table");
        let col = lines[h].split_whitespace().position(|c| c == "bricks").unwrap();
        lines[h + 1].split_whitespace().nth(col).unwrap().parse().unwrap()
    };
    let (big, log_big) = run(&[], "big.npy");
    let (small, log_small) = run(&["--brick-size", "32"], "small.npy");
    // u128 is one 128^3 grid: one brick at the default, 4^3 at 32.
    assert_eq!(bricks(&log_big), 1, "{log_big}");
    assert_eq!(bricks(&log_small), 64, "{log_small}");
    let peak = small.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(peak > 0.0);
    let diff = big.iter().zip(&small).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    assert!(diff <= 1e-12 * peak, "brick size changed the projection by {diff} (peak {peak})");
}
