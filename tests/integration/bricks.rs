//! Brick contents are locked by checksums (issue 12): every change to the
//! read and build path must leave every vertex of every shared dataset bit
//! for bit as it was, in both ghost modes and both scalings, for any thread
//! count. The checksums were taken from the build before the read-once and
//! fast-path rewrite (whose images were compared byte for byte).

use crate::common::*;
use brickcast::kdtree::{self, KdTree};
use brickcast::volume::{CellCache, Contents, Scaling, Volume, VolumeOptions};

fn fnv(h: &mut u64, bytes: &[u8]) {
    for b in bytes {
        *h ^= *b as u64;
        *h = h.wrapping_mul(0x100000001b3);
    }
}

/// FNV-1a over the vertex values of every brick, in brick order.
fn checksum(spec: &str, ghost: bool, scaling: Scaling) -> (u64, usize) {
    checksum_by(spec, ghost, scaling, false)
}

/// [`checksum`], built either at the defaults or, `pieces`, from
/// prefetched boxes held in thin z-pieces (4 planes) that are dropped stage
/// by stage (`Volume::build_releasing`).
fn checksum_by(spec: &str, ghost: bool, scaling: Scaling, pieces: bool) -> (u64, usize) {
    let ds = brickcast::data::open(spec).unwrap();
    let field = ds.hierarchy.fields[0].clone();
    let tree = KdTree::build(&ds.hierarchy, kdtree::domain_fine(&ds.hierarchy), 32);
    let opts = VolumeOptions {
        field,
        scaling,
        ghost_zones: ghost,
        contents: Contents { vertices: true, cells: true, stats: true },
    };
    let vol = if pieces {
        let cache = CellCache::for_tree_in_pieces(&ds, &opts.field, &tree, 1, 4);
        let n = cache.pieces();
        let v = Volume::build_releasing(&cache, tree, opts).unwrap();
        if spec.ends_with("u128.h5") {
            // One 128^3 grid, bricks of 32 planes: cut at 32, 64 and 96.
            assert_eq!(n, 4, "{spec}: {n} pieces");
        }
        v
    } else {
        Volume::build(&ds, tree, opts).unwrap()
    };
    let mut h = 0xcbf29ce484222325u64;
    let mut n = 0;
    for d in &vol.data {
        fnv(&mut h, bytemuck::cast_slice(&d.verts));
        fnv(&mut h, bytemuck::cast_slice(&d.cells));
        n += d.verts.len();
    }
    (h, n)
}

/// (dataset, ghost, log10) -> checksum, recorded with this test on commit
/// aa580e7 (before the read-once and build rewrite).
const EXPECTED: &[(&str, bool, bool, u64)] = &[
    ("demo", true, false, 0x94a2b1065f06acff),
    ("demo", true, true, 0x99ed8637a2887540),
    ("demo", false, false, 0x54c513e7fa186958),
    ("demo", false, true, 0xc219fd74a83ede7f),
    ("reference/data/u128.h5", true, false, 0x268c8eae4c87b89b),
    ("reference/data/u128.h5", true, true, 0x7cb51a4a3826ad4a),
    ("reference/data/u128.h5", false, false, 0xad5d4505c6b24235),
    ("reference/data/u128.h5", false, true, 0x66b0e91459fbe000),
    ("reference/data/amr3.h5", true, false, 0x2a9e75d4b8725ae4),
    ("reference/data/amr3.h5", true, true, 0xd40bec640b731b19),
    ("reference/data/amr3.h5", false, false, 0xf287a8643f1ce5d8),
    ("reference/data/amr3.h5", false, true, 0x3becbb4eb8cddb37),
    ("data/enzo_tiny_cosmology_DD0018/DD0018/DD0018", true, false, 0x17dabc909363057f),
    ("data/enzo_tiny_cosmology_DD0018/DD0018/DD0018", true, true, 0x41ec4c84b9653ee4),
    ("data/enzo_tiny_cosmology_DD0018/DD0018/DD0018", false, false, 0x54eb99f2ba1b6603),
    ("data/enzo_tiny_cosmology_DD0018/DD0018/DD0018", false, true, 0x158837a1fb27cd67),
    ("data/enzo_collapse3spheres_amr/DD0003/DD0003", true, false, 0x373f20a8f47c25ab),
    ("data/enzo_collapse3spheres_amr/DD0003/DD0003", true, true, 0x48468f247bd2e5fb),
    ("data/enzo_collapse3spheres_amr/DD0003/DD0003", false, false, 0x8426b7a0c582a37c),
    ("data/enzo_collapse3spheres_amr/DD0003/DD0003", false, true, 0x455080847ac6d702),
    ("data/athenapp_blast3d_amr_mb16/Blast.out2.00001.athdf", true, false, 0x7b7157bc2fe061b5),
    ("data/athenapp_blast3d_amr_mb16/Blast.out2.00001.athdf", true, true, 0x93a9180c272c1765),
    ("data/athenapp_blast3d_amr_mb16/Blast.out2.00001.athdf", false, false, 0x13a5abd8ce8dcac5),
    ("data/athenapp_blast3d_amr_mb16/Blast.out2.00001.athdf", false, true, 0xbe3ba3d3ae2af195),
    ("data/athenapp_blast3d_amr_mb8/Blast.out2.00001.athdf", true, false, 0xef2d8a17054aba05),
    ("data/athenapp_blast3d_amr_mb8/Blast.out2.00001.athdf", true, true, 0x6ac72e0232535f25),
    ("data/athenapp_blast3d_amr_mb8/Blast.out2.00001.athdf", false, false, 0x943b2319dcee01b5),
    ("data/athenapp_blast3d_amr_mb8/Blast.out2.00001.athdf", false, true, 0x26eb6926af90dbe5),
    ("data/flashx_sedov3d_amr/sedov3d_hdf5_plt_cnt_0001", true, false, 0x2f643887e7c11635),
    ("data/flashx_sedov3d_amr/sedov3d_hdf5_plt_cnt_0001", true, true, 0xf3d728f905f8a2c5),
    ("data/flashx_sedov3d_amr/sedov3d_hdf5_plt_cnt_0001", false, false, 0x16cba7b42dd2a8e5),
    ("data/flashx_sedov3d_amr/sedov3d_hdf5_plt_cnt_0001", false, true, 0xc120ae37157ea045),
    ("data/chombo_explosion3d_amr/explosion.000010.3d.hdf5", true, false, 0x77f0b8e7079c9683),
    ("data/chombo_explosion3d_amr/explosion.000010.3d.hdf5", true, true, 0xa1f5b491b6079d9e),
    ("data/chombo_explosion3d_amr/explosion.000010.3d.hdf5", false, false, 0xeb70f8d7c1ac11fc),
    ("data/chombo_explosion3d_amr/explosion.000010.3d.hdf5", false, true, 0xb19b9d01a6db37a6),
];

#[test]
fn bricks_are_bit_identical_to_the_recorded_checksums_for_any_thread_count() {
    let mut got = Vec::new();
    for rel in ["demo"].into_iter().chain(RENDERABLE_3D) {
        let spec = if rel == "demo" {
            "demo".to_string()
        } else {
            match shared_path(rel) {
                Some(p) => p.display().to_string(),
                None => continue,
            }
        };
        for ghost in [true, false] {
            for log in [false, true] {
                let scaling = if log { Scaling::Log10 } else { Scaling::Linear };
                let sums: Vec<(u64, usize)> = [1usize, 2, 3]
                    .iter()
                    .map(|&t| {
                        let pool = rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap();
                        pool.install(|| checksum(&spec, ghost, scaling))
                    })
                    .collect();
                assert!(
                    sums.iter().all(|s| *s == sums[0]),
                    "{rel} ghost {ghost} log {log}: thread counts differ: {sums:?}"
                );
                got.push((rel, ghost, log, sums[0].0));
            }
        }
    }
    let text: Vec<String> = got.iter().map(|(r, g, l, h)| format!("    (\"{r}\", {g}, {l}, 0x{h:016x}),")).collect();
    eprintln!("checksums:\n{}", text.join("\n"));
    for (rel, ghost, log, want) in EXPECTED {
        let have = got.iter().find(|g| g.0 == *rel && g.1 == *ghost && g.2 == *log).map(|g| g.3);
        if let Some(have) = have {
            assert_eq!(have, *want, "{rel} ghost {ghost} log {log}: the bricks changed");
        }
    }
    assert!(got.len() < 4 || EXPECTED.len() == got.len(), "every dataset has a recorded checksum");
}

#[test]
fn bricks_built_from_released_pieces_equal_the_recorded_checksums() {
    // The slab-streamed build (pieces of 4 planes, dropped after their
    // stage) must give the same bits as holding every prefetched box whole.
    let mut n = 0;
    for (rel, ghost, log, want) in EXPECTED {
        let spec = if *rel == "demo" {
            "demo".to_string()
        } else {
            match shared_path(rel) {
                Some(p) => p.display().to_string(),
                None => continue,
            }
        };
        let scaling = if *log { Scaling::Log10 } else { Scaling::Linear };
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let (have, _) = pool.install(|| checksum_by(&spec, *ghost, scaling, true));
        assert_eq!(have, *want, "{rel} ghost {ghost} log {log}: bricks from pieces differ");
        n += 1;
    }
    assert!(n >= 4, "only {n} datasets checked");
}
