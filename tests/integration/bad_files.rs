//! Damaged copies of the shared datasets (issue 23's probe): each is
//! refused with one clear error line naming the file and the grid, block or
//! attribute, before anything sized by the damaged value is allocated, with
//! exit code 1 (never a panic, an abort or a segfault), quickly and in
//! little memory.

use crate::common::*;
use crate::require;
use std::path::{Path, PathBuf};

/// A writable copy of a shared file in `dir`.
fn writable_copy(src: &Path, dir: &Path) -> PathBuf {
    let dst = dir.join(src.file_name().unwrap());
    std::fs::copy(src, &dst).unwrap();
    let mut p = std::fs::metadata(&dst).unwrap().permissions();
    #[allow(clippy::permissions_set_readonly_false)]
    p.set_readonly(false);
    std::fs::set_permissions(&dst, p).unwrap();
    dst
}

/// Render `spec` (bounded in time) and check it was refused cleanly: exit
/// 1, one error line holding every string of `want`, within `max_s`
/// seconds and `max_mb` MB of peak RSS. Returns the run.
fn refused(spec: &Path, want: &[&str], max_s: f64, max_mb: u64) -> Bounded {
    let out = spec.with_extension("probe.npy");
    let args =
        ["render", spec.to_str().unwrap(), "--resolution", "16", "--threads", "1", "--raw", out.to_str().unwrap()];
    let run = run_bounded(brickcast_cmd(0, &args), 120.0);
    let what = format!("{}", spec.display());
    assert_eq!(run.code, Some(1), "{what}: exit {:?} (want 1): {}", run.code, run.stderr);
    let lines: Vec<&str> = run.stderr.lines().filter(|l| l.starts_with("error")).collect();
    assert_eq!(lines.len(), 1, "{what}: want one error line: {}", run.stderr);
    for w in want {
        assert!(lines[0].contains(w), "{what}: expected '{w}' in: {}", lines[0]);
    }
    assert!(!run.stderr.contains("panicked"), "{what}: {}", run.stderr);
    assert!(run.secs < max_s, "{what}: refused after {:.2} s (limit {max_s} s)", run.secs);
    let mb = run.max_rss / (1 << 20);
    assert!(mb < max_mb, "{what}: peak RSS {mb} MB (limit {max_mb} MB)");
    eprintln!("{what}: refused in {:.2} s, max RSS {mb} MB, exit 1: {}", run.secs, lines[0]);
    run
}

// ---------------------------------------------------------------------------
// Enzo (defect 7)

/// Replace the values of `key` in the record of grid `grid` of an Enzo text hierarchy.
fn set_grid_key(text: &str, grid: u64, key: &str, value: &str) -> String {
    let mut cur = None;
    let mut out = String::new();
    let mut done = false;
    for line in text.lines() {
        if let Some(rest) = line.trim().strip_prefix("Grid = ") {
            cur = rest.trim().parse::<u64>().ok();
        }
        let is_key = line.split_once('=').is_some_and(|(k, _)| k.trim() == key);
        if cur == Some(grid) && is_key {
            out += &format!("{key} = {value}\n");
            done = true;
        } else {
            out += line;
            out.push('\n');
        }
    }
    assert!(done, "grid {grid} has no {key}");
    out
}

#[test]
fn enzo_grid_of_2_20_cells_a_side_is_refused_before_allocating() {
    let src = require!("data/enzo_tiny_cosmology_DD0018/DD0018");
    let htext = std::fs::read_to_string(src.join("DD0018.hierarchy")).unwrap();
    // Grid 3 is a level-1 grid. (a) GridEndIndex alone (start 3, edges
    // unchanged); (b) consistent: 2^20 cells over the whole domain (level
    // 15 of the 32^3 root, inside the domain); (c) the same over a
    // level-1-sized region (start, end and edges agreeing with each other).
    // Before the fix (a) named the parameter file, not the hierarchy, and
    // (b) gave a memory estimate of 18446744073.71 GB (saturated) naming
    // no grid.
    let cases: [(&str, &[(&str, &str)]); 4] = [
        ("end only", &[("GridEndIndex", "1048575 1048575 1048575")]),
        (
            "whole domain",
            &[
                ("GridStartIndex", "0 0 0"),
                ("GridEndIndex", "1048575 1048575 1048575"),
                ("GridLeftEdge", "0 0 0"),
                ("GridRightEdge", "1 1 1"),
            ],
        ),
        (
            "whole domain, GridDimension agreeing",
            &[
                ("GridDimension", "1048576 1048576 1048576"),
                ("GridStartIndex", "0 0 0"),
                ("GridEndIndex", "1048575 1048575 1048575"),
                ("GridLeftEdge", "0 0 0"),
                ("GridRightEdge", "1 1 1"),
            ],
        ),
        (
            "start 3, edges of 2^20 cells",
            &[
                ("GridStartIndex", "3 3 3"),
                ("GridEndIndex", "1048578 1048578 1048578"),
                ("GridLeftEdge", "0 0 0"),
                ("GridRightEdge", "0.5 0.5 0.5"),
            ],
        ),
    ];
    for (label, edits) in cases {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().join("DD0018");
        copy_dir(&src, &d);
        let mut t = htext.clone();
        for (k, v) in edits {
            t = set_grid_key(&t, 3, k, v);
        }
        std::fs::write(d.join("DD0018.hierarchy"), t).unwrap();
        eprintln!("case: {label}");
        refused(&d.join("DD0018"), &["DD0018.hierarchy", "Grid00000003"], 30.0, 1024);
    }
}

/// A level holding many small grids and one large one: the point-location
/// index stays within a bounded number of bin entries per grid (it made
/// the large grid's box of the small grids' mean size into 128^3 bins).
#[test]
fn grid_index_bins_stay_bounded_with_one_large_grid() {
    use brickcast::amr::{Hierarchy, IBox};
    use glam::DVec3;
    let mut grids = Vec::new();
    // Level 1 of a 512^3 root: 1024^3 cells; one 1024^3 grid and 1000 4^3 ones.
    grids.push(("root".to_string(), 0u32, IBox::new([0; 3], [512; 3])));
    grids.push(("big".to_string(), 1, IBox::new([0; 3], [1024; 3])));
    for i in 0..1000i64 {
        let lo = [(i % 10) * 8, ((i / 10) % 10) * 8, (i / 100) * 8];
        grids.push((format!("small{i}"), 1, IBox::new(lo, lo.map(|v| v + 4))));
    }
    let n = grids.len();
    let t = std::time::Instant::now();
    let h = Hierarchy::from_cells("synthetic", DVec3::ZERO, DVec3::ONE, [512; 3], vec![2], grids, vec!["d".into()])
        .unwrap();
    let secs = t.elapsed().as_secs_f64();
    let entries = h.index_entries();
    eprintln!("{n} grids: {entries} bin entries, built in {secs:.3} s");
    assert!(entries <= 64 * n as u64, "{entries} bin entries for {n} grids");
    // Point location still finds every grid.
    assert_eq!(h.grid_at(1, [900, 900, 900]), Some(1));
    assert!(matches!(h.grid_at(1, [9, 1, 1]), Some(1) | Some(3)));
    assert_eq!(h.grid_at(0, [511, 0, 0]), Some(0));
    let found = h.grids_in(1, &IBox::new([8, 0, 0], [12, 4, 4]));
    assert_eq!(found, vec![1, 3]);
}

// ---------------------------------------------------------------------------
// FLASH (defect 8)

const FLASH: &str = "data/flashx_sedov3d_amr/sedov3d_hdf5_plt_cnt_0001";

#[test]
fn flash_refine_level_2130706435_is_refused() {
    let src = require!(FLASH);
    let dir = tempfile::tempdir().unwrap();
    let copy = writable_copy(&src, dir.path());
    brickcast::data::h5util::disable_file_locking();
    {
        let f = hdf5::File::open_rw(&copy).unwrap();
        let d = f.dataset("refine level").unwrap();
        let dtype = d.dtype().unwrap();
        let mut v: Vec<i64> = d.read_raw().unwrap();
        let shape = d.shape();
        drop(d);
        v[5] = 2130706435;
        f.unlink("refine level").unwrap();
        if dtype.size() == 4 {
            let v: Vec<i32> = v.iter().map(|&x| x as i32).collect();
            f.new_dataset::<i32>().shape(shape).create("refine level").unwrap().write_raw(&v).unwrap();
        } else {
            f.new_dataset::<i64>().shape(shape).create("refine level").unwrap().write_raw(&v).unwrap();
        }
    }
    refused(&copy, &["sedov3d_hdf5_plt_cnt_0001", "block6", "refine level 2130706435"], 30.0, 1024);
}

/// A metadata dataset whose dataspace declares 2^60 elements (a damaged
/// size field; stored chunked, never written): `read_raw` overflowed the
/// capacity of its vector ("capacity overflow" panic) or aborted.
#[test]
fn flash_metadata_datasets_declaring_huge_sizes_are_refused() {
    let src = require!(FLASH);
    for name in ["refine level", "bounding box", "unknown names"] {
        let dir = tempfile::tempdir().unwrap();
        let copy = writable_copy(&src, dir.path());
        brickcast::data::h5util::disable_file_locking();
        {
            let f = hdf5::File::open_rw(&copy).unwrap();
            let Ok(d) = f.dataset(name) else { continue };
            let mut shape = d.shape();
            drop(d);
            shape[0] = 1 << 60;
            for s in shape.iter_mut().skip(1) {
                *s = (*s).max(1);
            }
            let chunk: Vec<usize> = shape.iter().enumerate().map(|(i, &s)| if i == 0 { 1024 } else { s }).collect();
            f.unlink(name).unwrap();
            if name == "unknown names" {
                f.new_dataset::<hdf5::types::FixedAscii<4>>().shape(shape).chunk(chunk).create(name).unwrap();
            } else if name == "bounding box" {
                f.new_dataset::<f64>().shape(shape).chunk(chunk).create(name).unwrap();
            } else {
                f.new_dataset::<i32>().shape(shape).chunk(chunk).create(name).unwrap();
            }
        }
        eprintln!("dataset: {name}");
        refused(&copy, &["sedov3d_hdf5_plt_cnt_0001", &format!("'{name}'")], 30.0, 1024);
    }
}

// ---------------------------------------------------------------------------
// Chombo (defects 9 and 17)

const CHOMBO: &str = "data/chombo_explosion3d_amr/explosion.000010.3d.hdf5";

/// Overwrite the 4 bytes at `at` (little-endian `v`).
fn poke_u32(bytes: &mut [u8], at: usize, v: u32) {
    bytes[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

/// Where a compound member `name` (NUL-padded to 8 bytes, version 1 of the
/// datatype message) starts, in every copy of the type in the file.
fn member_positions(bytes: &[u8], name: &[u8]) -> Vec<usize> {
    let mut pat = name.to_vec();
    pat.resize(8, 0);
    bytes.windows(8).enumerate().filter(|(_, w)| *w == pat.as_slice()).map(|(i, _)| i).collect()
}

#[test]
fn chombo_damaged_compound_types_are_refused_naming_the_attribute() {
    let src = require!(CHOMBO);
    let orig = std::fs::read(&src).unwrap();
    let hi_k = member_positions(&orig, b"hi_k");
    assert!(hi_k.len() >= 2, "the file's Box compounds: {hi_k:?}");
    // The first copy is level_0's prob_domain attribute (the others the
    // other levels' and the boxes datasets').
    let first = hi_k[0];
    // Version 1 member: name (8), offset (4), dimensionality (1) + 3
    // reserved, permutation (4), reserved (4), dimension sizes (16), then
    // the member's type: class+version (1), bits (3), size (4).
    let cases: [(&str, usize, u32); 3] = [
        ("hi_k's offset far beyond the compound", first + 8, 0x7fff_0000),
        ("hi_k's size 2^30 bytes", first + 40 + 4, 1 << 30),
        ("hi_k's offset past the end in every copy", usize::MAX, 0x0100_0000),
    ];
    for (label, at, v) in cases {
        let dir = tempfile::tempdir().unwrap();
        let copy = dir.path().join(src.file_name().unwrap());
        let mut b = orig.clone();
        if at == usize::MAX {
            for &p in &hi_k {
                poke_u32(&mut b, p + 8, v);
            }
        } else {
            poke_u32(&mut b, at, v);
        }
        assert_ne!(b, orig);
        std::fs::write(&copy, &b).unwrap();
        eprintln!("case: {label}");
        refused(&copy, &["explosion.000010.3d.hdf5", "prob_domain"], 30.0, 1024);
    }
}

#[derive(hdf5::H5Type, Clone, Copy, Debug)]
#[repr(C)]
struct Box3 {
    lo_i: i32,
    lo_j: i32,
    lo_k: i32,
    hi_i: i32,
    hi_j: i32,
    hi_k: i32,
}

/// A Chombo box whose upper corner lies below its lower one, or whose
/// offsets run backwards: the count of values is never stated negative
/// ("need -218700 values"), the level and box are named.
#[test]
fn chombo_inconsistent_boxes_and_offsets_name_the_level_and_box() {
    let src = require!(CHOMBO);
    for case in ["inverted box", "offsets backwards", "huge box"] {
        let dir = tempfile::tempdir().unwrap();
        let copy = writable_copy(&src, dir.path());
        brickcast::data::h5util::disable_file_locking();
        {
            let f = hdf5::File::open_rw(&copy).unwrap();
            let g = f.group("level_1").unwrap();
            match case {
                "offsets backwards" => {
                    let mut o: Vec<i64> = g.dataset("data:offsets=0").unwrap().read_raw().unwrap();
                    o[2] = o[1] - 218700;
                    let n = o.len();
                    g.unlink("data:offsets=0").unwrap();
                    g.new_dataset::<i64>().shape(n).create("data:offsets=0").unwrap().write_raw(&o).unwrap();
                }
                _ => {
                    let mut bx: Vec<Box3> = g.dataset("boxes").unwrap().read_raw().unwrap();
                    if case == "inverted box" {
                        bx[1].hi_i = bx[1].lo_i - 10;
                    } else {
                        bx[1].hi_i = i32::MAX;
                        bx[1].hi_j = i32::MAX;
                        bx[1].lo_i = i32::MIN;
                    }
                    let n = bx.len();
                    g.unlink("boxes").unwrap();
                    g.new_dataset::<Box3>().shape(n).create("boxes").unwrap().write_raw(&bx).unwrap();
                }
            }
        }
        eprintln!("case: {case}");
        let run = refused(&copy, &["explosion.000010.3d.hdf5", "level_1", "box 1"], 30.0, 1024);
        assert!(!run.stderr.contains("need -") && !run.stderr.contains("holds -"), "{case}: {}", run.stderr);
    }
}
