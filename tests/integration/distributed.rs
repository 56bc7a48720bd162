//! Distribution: the pure compositing schedule for many P, in-process fake
//! ranks against the single-process image, and real `mpirun` runs.

use crate::common::*;
use brickcast::comm::LocalComm;
use brickcast::commands;
use brickcast::composite::{band, Plan, Strategy};
use glam::DVec3;
use std::process::Command;

/// Simulate the radix-k plan symbolically: every position starts with the
/// sequence [p] on every row; "over" concatenates. At the end each row must
/// be owned by exactly one position and hold 0..P in order.
fn simulate(p: usize, height: usize) {
    let order: Vec<usize> = (0..p).rev().collect(); // any rank order
    let plan = Plan::new(order.clone(), height);
    assert_eq!(plan.factors.iter().product::<usize>(), p);
    // state[pos] = (rows held, per-row sequence of positions)
    let mut state: Vec<(std::ops::Range<usize>, Vec<Vec<usize>>)> =
        (0..p).map(|q| (0..height, vec![vec![q]; height])).collect();
    for r in 0..plan.factors.len() {
        let mut next = state.clone();
        for q in 0..p {
            let group = plan.group(q, r);
            let k = group.len();
            let d = plan.digit(q, r);
            assert_eq!(group[d], q);
            let piece = plan.piece(q, r);
            assert_eq!(state[q].0, piece);
            let mine = band(&piece, k, d);
            let mut rows = vec![Vec::new(); height];
            for &m in &group {
                assert_eq!(state[m].0, piece, "group members hold the same piece");
                for row in mine.clone() {
                    rows[row].extend(state[m].1[row].iter().copied());
                }
            }
            next[q] = (mine, rows);
        }
        state = next;
    }
    let mut owner = vec![usize::MAX; height];
    for (q, (rows, seqs)) in state.iter().enumerate() {
        assert_eq!(*rows, plan.final_rows(order[q]));
        for row in rows.clone() {
            assert_eq!(owner[row], usize::MAX, "P={p}: row {row} owned twice");
            owner[row] = q;
            assert_eq!(seqs[row], (0..p).collect::<Vec<_>>(), "P={p}: row {row} blended out of order");
        }
    }
    assert!(owner.iter().all(|&o| o != usize::MAX), "P={p}: a row has no owner");
}

#[test]
fn schedule_is_exact_for_every_rank_count() {
    for p in 1..=64 {
        simulate(p, 211);
    }
    for p in [96, 127, 1000] {
        simulate(p, 1013);
    }
    // Fewer rows than ranks: empty bands are fine, still one owner per row.
    simulate(12, 5);
}

fn local_render(p: usize, s: &brickcast::settings::RenderSettings) -> Vec<f32> {
    let out = LocalComm::run(p, |c| commands::render(c, s).unwrap().image);
    out.into_iter().next().unwrap().expect("rank 0 has the image").data
}

#[test]
fn fake_ranks_match_single_process() {
    let views = [DVec3::new(1.0, 1.0, 1.0), DVec3::new(-0.4, 0.9, -1.0), DVec3::new(0.0, 0.0, -1.0)];
    for (vi, n) in views.iter().enumerate() {
        for grey in [false, true] {
            let mut s =
                render_settings("demo", camera(*n, if vi == 2 { DVec3::Y } else { DVec3::Z }, (0.9, 0.9), 1.0, 64, 48));
            s.scaling = None;
            s.data.max_level = Some(2);
            s.grey_opacity = grey;
            if grey {
                s.tf = Some("layers n=6 cmap=viridis alpha=2/4/8/16/32/64".into());
            }
            let reference = local_render(1, &s);
            let peak = reference.iter().cloned().fold(0.0f32, f32::max);
            assert!(peak > 0.0);
            for p in 2..=9 {
                for strat in [Strategy::BinarySwap, Strategy::Tree] {
                    if strat == Strategy::Tree && p % 3 != 0 {
                        continue;
                    }
                    s.composite = strat;
                    let img = local_render(p, &s);
                    let err = img.iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
                    // Float rounding of regrouped "over" operations.
                    assert!(
                        err <= 1e-6 * peak,
                        "view {vi} grey {grey} P={p} {strat:?}: differs by {err:e} (peak {peak})"
                    );
                }
            }
        }
    }
}

#[test]
fn bytes_read_per_rank_are_about_a_share() {
    let Some(ds) = shared_path("reference/data/u128.h5") else { return };
    let data = 128usize.pow(3) as f64 * 8.0;
    let mut s = render_settings(ds.to_str().unwrap(), camera(DVec3::ONE, DVec3::Z, (1.0, 1.0), 1.0, 32, 32));
    s.bounds = Some((-4.0, 0.0));
    for p in [1usize, 2, 3, 4] {
        let bytes = LocalComm::run(p, |c| commands::render(c, &s).unwrap().telemetry.bytes_read as f64);
        let total: f64 = bytes.iter().sum();
        eprintln!("P={p}: bytes read per rank {bytes:?} (data {data})");
        // Nothing skipped; the one-cell ghost shell is read in chunks of 8
        // cells: at most one chunk layer per face between ranks (8/128 of the
        // grid per face here).
        assert!(total >= data, "P={p}: {total} bytes read in all, the field is {data}");
        assert!(total <= data * (1.0 + 0.13 * (p as f64 - 1.0)), "P={p}: {total} bytes read in all");
        for b in &bytes {
            assert!(*b >= 0.9 * data / p as f64, "P={p}: a rank read {b} bytes, below its share {}", data / p as f64);
            assert!(*b <= data / p as f64 * 1.35, "P={p}: a rank read {b} bytes, share {}", data / p as f64);
        }
    }
}

pub fn mpirun(n: usize, args: &[&str]) -> std::process::Output {
    let bin = env!("CARGO_BIN_EXE_brickcast");
    let mut c = Command::new("timeout");
    c.arg("300").arg("mpirun").arg("-np").arg(n.to_string()).arg("--oversubscribe");
    if unsafe { libc_geteuid() } == 0 {
        c.arg("--allow-run-as-root");
    }
    c.arg("--mca").arg("btl").arg("self,vader,tcp").arg("--mca").arg("btl_tcp_if_include").arg("lo");
    c.arg("--mca").arg("oob_tcp_if_include").arg("lo");
    c.arg(bin).args(args);
    c.output().expect("mpirun runs (openmpi-bin installed by jobs/test.sh)")
}

extern "C" {
    #[link_name = "geteuid"]
    fn libc_geteuid() -> u32;
}

#[test]
fn mpirun_1_to_5_ranks_match_single_process() {
    let dir = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_brickcast");
    let mut cases: Vec<(String, Vec<&str>)> = vec![("demo".into(), vec!["--resolution", "96x80"])];
    if let Some(a) = shared_path("reference/data/amr3.h5") {
        cases.push((
            a.to_str().unwrap().to_string(),
            vec!["--resolution", "80", "--grey-opacity", "--normal", "-1,0.5,0.3"],
        ));
    }
    for (ds, extra) in &cases {
        let single = dir.path().join("single.npy");
        let mut c = Command::new(bin);
        c.args(["render", ds, "--raw", single.to_str().unwrap(), "--threads", "1"]).args(extra);
        let st = output_bounded(c, 300.0);
        assert!(st.status.success(), "single: {}", String::from_utf8_lossy(&st.stderr));
        let (ref_shape, reference) = read_npy(&single);
        for n in 1..=5 {
            let out = dir.path().join(format!("mpi{n}.npy"));
            let o = mpirun(
                n,
                &[&["render", ds, "--raw", out.to_str().unwrap(), "--threads", "1"][..], &extra[..]].concat(),
            );
            assert!(o.status.success(), "mpirun -np {n}: {}", String::from_utf8_lossy(&o.stderr));
            let (shape, img) = read_npy(&out);
            assert_same_image(
                &format!("{ds}: -np {n} against one process"),
                &shape,
                &img,
                &ref_shape,
                &reference,
                1e-6,
            );
            if n > 1 {
                let log = String::from_utf8_lossy(&o.stderr);
                assert!(log.contains(&format!("{n} rank(s)")), "rank 0 logs the configuration: {log}");
            }
        }
    }
}

#[test]
fn failing_rank_aborts_the_whole_job() {
    // Four grids side by side in x; the last one's data has the right shape
    // but holds strings, which only a read finds out. Without ghost zones
    // only the rank that owns it reads it.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.h5");
    let mut grids = Vec::new();
    for i in 0..4 {
        let (lo, hi) = (i as f64 * 0.25, (i + 1) as f64 * 0.25);
        let dims = [8usize, 32, 32];
        grids.push((
            0i64,
            [lo, 0.0, 0.0],
            [hi, 1.0, 1.0],
            dims,
            sample_grid([lo, 0.0, 0.0], [hi, 1.0, 1.0], dims, &|x, _, _| 1.0 + x),
        ));
    }
    write_grid_file(&p, [32, 32, 32], &grids);
    {
        let f = hdf5::File::open_rw(&p).unwrap();
        f.unlink("grids/grid_0003/density").unwrap();
        let word: hdf5::types::FixedAscii<8> = hdf5::types::FixedAscii::from_ascii(b"dense").unwrap();
        let arr = ndarray::Array3::from_elem((32, 32, 8), word);
        f.group("grids/grid_0003").unwrap().new_dataset_builder().with_data(&arr).create("density").unwrap();
    }
    let out = dir.path().join("kept.png");
    std::fs::write(&out, b"an earlier image").unwrap();
    let t = std::time::Instant::now();
    let o =
        mpirun(2, &["render", p.to_str().unwrap(), "--no-ghost", "--resolution", "32", "-o", out.to_str().unwrap()]);
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "the job must fail: {log}");
    assert!(t.elapsed().as_secs() < 120, "the job must not hang");
    // The rank that owns the last grid (the far end in x) is rank 1.
    assert!(log.contains("error on rank 1 of 2 (phase read): "), "the message names the failing rank: {log}");
    assert!(log.contains("grid_0003"), "the message names the grid: {log}");
    assert_eq!(std::fs::read(&out).unwrap(), b"an earlier image", "the earlier output is left as it was");
    assert_eq!(listing(dir.path()), vec!["bad.h5".to_string(), "kept.png".to_string()], "no temporary left");
}

#[test]
fn tiled_rendering_with_parallel_writes_matches_untiled() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = render_settings("demo", camera(DVec3::new(0.2, 1.0, 0.5), DVec3::Z, (0.8, 0.7), 0.8, 150, 110));
    s.scaling = None;
    s.data.max_level = Some(2);
    let (raw1, png1) = (dir.path().join("one.npy"), dir.path().join("one.png"));
    s.raw = Some(raw1.clone());
    s.output = Some(png1.clone());
    commands::render(&brickcast::comm::SingleComm, &s).unwrap();
    // Tile 7: many tiles with no partial image from some rank (issue 10 row 9).
    for (p, tile) in [(1usize, 7usize), (3, 7), (1, 40), (3, 40), (4, 64)] {
        let (raw, png) = (dir.path().join(format!("t{p}.npy")), dir.path().join(format!("t{p}.png")));
        s.raw = Some(raw.clone());
        s.output = Some(png.clone());
        s.tile_size = tile;
        let peaks = LocalComm::run(p, |c| commands::render(c, &s).unwrap().telemetry.peak_image_bytes);
        let (a, b) = (read_npy(&raw1), read_npy(&raw));
        assert_eq!(a.0, b.0);
        let peak = a.1.iter().cloned().fold(0.0, f64::max);
        let err = a.1.iter().zip(&b.1).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        assert!(err <= 1e-6 * peak, "P={p} tile {tile}: raw differs by {err:e}");
        let (ia, ib) = (image::open(&png1).unwrap().to_rgb8(), image::open(&png).unwrap().to_rgb8());
        let worst = ia.as_raw().iter().zip(ib.as_raw()).map(|(x, y)| (*x as i32 - *y as i32).abs()).max().unwrap();
        assert!(worst <= 1, "P={p} tile {tile}: PNG differs by {worst} levels");
        // Alpha too: every pixel of the tiled image is owned and written by one rank.
        assert!(b.1.chunks(4).all(|px| px[3] == 1.0), "P={p} tile {tile}: non-grey alpha must be 1 everywhere");
        // No rank held more than the budget's estimate (tile buffers, its share, rank 0's strip).
        for (r, pk) in peaks.iter().enumerate() {
            let bound = brickcast::budget::image_bytes(150, 110, tile, p, r == 0);
            assert!(*pk <= bound, "P={p} rank {r}: peak image memory {pk} B over the estimate {bound} B");
        }
    }
}

#[test]
fn mpirun_tiled_parallel_write_matches_single() {
    let dir = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_brickcast");
    let single = dir.path().join("single.npy");
    let args = ["--resolution", "130x90", "--max-level", "2", "--threads", "1"];
    let mut c = Command::new(bin);
    c.args(["render", "demo", "--raw", single.to_str().unwrap()]).args(args);
    let st = output_bounded(c, 300.0);
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let tiled = dir.path().join("tiled.npy");
    let png = dir.path().join("tiled.png");
    let o = mpirun(
        3,
        &[
            &["render", "demo", "--tile-size", "48", "--raw", tiled.to_str().unwrap(), "-o", png.to_str().unwrap()][..],
            &args[..],
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ((sa, a), (sb, b)) = (read_npy(&single), read_npy(&tiled));
    assert_same_image("tiled -np 3 against one process", &sb, &b, &sa, &a, 1e-6);
    assert_eq!(image::open(&png).unwrap().width(), 130);
}

#[test]
fn distributed_projections_match_single_process() {
    let Some(amr3) = shared_path("reference/data/amr3.h5") else { return };
    let mut s =
        project_settings(amr3.to_str().unwrap(), camera(DVec3::new(1.0, 0.3, 0.5), DVec3::Z, (0.9, 0.8), 0.9, 70, 60));
    for weighted in [false, true] {
        s.weight = weighted.then(|| "density".to_string());
        let one = commands::project(&brickcast::comm::SingleComm, &s).unwrap().image.unwrap().data;
        for p in 2..=4 {
            let img = LocalComm::run(p, |c| commands::project(c, &s).unwrap().image)
                .into_iter()
                .next()
                .unwrap()
                .unwrap()
                .data;
            assert_eq!(one.len(), img.len(), "P={p} weighted {weighted}: the images differ in size");
            assert!(one.iter().any(|v| *v > 0.0), "weighted {weighted}: an empty projection compares nothing");
            for (a, b) in one.iter().zip(&img) {
                assert!((a - b).abs() <= 1e-12 * a.abs().max(1e-30), "P={p} weighted {weighted}: {a} vs {b}");
            }
        }
    }
}

/// Under real MPI, tiles with ranks whose images hold their bands (blended
/// in place, chunk by chunk) next to ranks whose images do not (received
/// whole): both sides speak one protocol, and P = 2 and 3 equal one rank.
/// (A mismatch of protocols aborted with MPI_ERR_TRUNCATE.)
#[test]
fn mpi_tiles_mixing_in_place_and_general_blends_match_one_rank() {
    let dir = tempfile::tempdir().unwrap();
    let one = dir.path().join("one.npy");
    let args = |raw: &std::path::Path| -> Vec<String> {
        // (2048^2 in tiles of 1024 is where the demo's footprints leave one
        // rank of a pair without its whole band.)
        [
            "render",
            "demo",
            "--resolution",
            "2048",
            "--tile-size",
            "1024",
            "--samples-per-cell",
            "1",
            "--threads",
            "1",
            "-q",
            "--raw",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([raw.display().to_string()])
        .collect()
    };
    let a1 = args(&one);
    let st = output_bounded(brickcast_cmd(0, &a1.iter().map(String::as_str).collect::<Vec<_>>()), 300.0);
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let (shape, a) = read_npy(&one);
    for p in [2usize, 3] {
        let raw = dir.path().join(format!("p{p}.npy"));
        let ap = args(&raw);
        let out = output_bounded(brickcast_cmd(p, &ap.iter().map(String::as_str).collect::<Vec<_>>()), 300.0);
        assert!(out.status.success(), "P={p}: {}", String::from_utf8_lossy(&out.stderr));
        let (s2, b) = read_npy(&raw);
        assert_same_image(&format!("P={p}: tiled raw against one rank"), &s2, &b, &shape, &a, 1e-6);
    }
}

/// A transport that counts the bytes it is handed to send: the count the
/// compositor's own statistics are checked against.
struct Counting<'a> {
    inner: &'a LocalComm,
    sent: std::cell::Cell<u64>,
}

impl brickcast::comm::Comm for Counting<'_> {
    fn rank(&self) -> usize {
        self.inner.rank()
    }
    fn size(&self) -> usize {
        self.inner.size()
    }
    fn send(&self, to: usize, tag: u32, data: &[u8]) -> brickcast::error::Result<()> {
        self.sent.set(self.sent.get() + data.len() as u64);
        self.inner.send(to, tag, data)
    }
    fn recv(&self, from: usize, tag: u32) -> brickcast::error::Result<Vec<u8>> {
        self.inner.recv(from, tag)
    }
    fn describe(&self) -> String {
        "counting in-process ranks".into()
    }
}

/// Rank `r` of `p` draws its own band of columns of an `n` x `n` image
/// (colours from its pixel index, never clear) and leaves the rest clear.
fn banded_partial(r: usize, p: usize, n: usize) -> brickcast::image::PartialImage {
    use brickcast::image::Pixel;
    let (c0, c1) = (r * n / p, (r + 1) * n / p);
    let pixels = (0..n * n)
        .map(|i| {
            if !(c0..c1).contains(&(i % n)) {
                return Pixel::CLEAR;
            }
            let h = ((i * 2654435761 + r * 97) % 1000) as f32 / 1000.0;
            Pixel { c: [h, 0.5 * h, 0.25], t: [0.9 - 0.5 * h, 0.7, 0.5 + 0.3 * h] }
        })
        .collect();
    brickcast::image::PartialImage { rect: brickcast::camera::PixelRect::full(n, n), pixels }
}

#[test]
fn run_length_encoding_sends_only_drawn_pixels_and_changes_no_bit() {
    use brickcast::comm::Comm;
    use brickcast::composite::{composite_with, Stats, Wire};
    let n = 64;
    let full = brickcast::camera::PixelRect::full(n, n);
    for p in 2..=5 {
        for strat in [Strategy::BinarySwap, Strategy::Tree] {
            let order: Vec<usize> = (0..p).rev().collect();
            let run = |rle: bool| {
                LocalComm::run(p, |c| {
                    let cc = Counting { inner: c, sent: std::cell::Cell::new(0) };
                    let mut st = Stats::default();
                    let img = banded_partial(cc.rank(), p, n);
                    let wire = Wire { rle, grey: false };
                    let (rows, piece) = composite_with(&cc, img, full, &order, strat, wire, &mut st).unwrap();
                    let bits: Vec<u32> = bytemuck::cast_slice(&piece.pixels).to_vec();
                    (rows, piece.rect, bits, st.bytes_sent, cc.sent.get())
                })
            };
            let (on, off) = (run(true), run(false));
            let what = format!("P = {p}, {strat:?}");
            for (r, (a, b)) in on.iter().zip(&off).enumerate() {
                assert_eq!((&a.0, &a.1), (&b.0, &b.1), "{what}: rank {r} owns other rows");
                assert!(a.2 == b.2, "{what}: rank {r}'s pixels differ with the encoding");
                assert_eq!(a.3, a.4, "{what}: rank {r}'s counted bytes are not the bytes it sent");
                assert_eq!(b.3, b.4, "{what}: rank {r}'s counted bytes (raw) are not the bytes it sent");
            }
            let (sum_on, sum_off): (u64, u64) = (on.iter().map(|x| x.4).sum(), off.iter().map(|x| x.4).sum());
            // Pairwise rounds (P = 2, 4 and the tree) skip the clear pixels;
            // radix-3 and -5 rounds send whole bands either way.
            if strat == Strategy::Tree || p == 2 || p == 4 {
                assert!(sum_on * 10 < sum_off * 8, "{what}: {sum_on} bytes encoded against {sum_off} raw");
            } else {
                assert_eq!(sum_on, sum_off, "{what}");
            }
        }
    }
    // Exactly: P = 2, binary swap. Each rank sends the 32 rows of the other
    // band: per row one run (its 32 drawn pixels and their 8-byte header),
    // after the 32-byte band header; raw, the 32 x 64 pixels.
    let order = [0usize, 1];
    let sent = |rle: bool| {
        LocalComm::run(2, |c| {
            let cc = Counting { inner: c, sent: std::cell::Cell::new(0) };
            let img = banded_partial(cc.rank(), 2, n);
            let wire = Wire { rle, grey: false };
            composite_with(&cc, img, full, &order, Strategy::BinarySwap, wire, &mut Stats::default()).unwrap();
            cc.sent.get()
        })
    };
    assert_eq!(sent(true), vec![32 + 32 * (8 + 24 * 32); 2]);
    assert_eq!(sent(false), vec![32 + 32 * 64 * 24; 2]);
}

#[test]
fn run_length_codes_round_trip_and_bad_ones_are_refused() {
    use brickcast::composite::{decode_runs, encode_runs};
    use brickcast::image::Pixel;
    let drawn = Pixel { c: [0.5, 0.25, 0.0], t: [0.5; 3] };
    // -0.0 is not clear: it is sent.
    let negzero = Pixel { c: [-0.0, 0.0, 0.0], t: [1.0; 3] };
    let mut rng = 12345u64;
    for case in 0..200 {
        let n = 1 + case * 7 % 500;
        let px: Vec<Pixel> = (0..n)
            .map(|_| {
                rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                match (rng >> 33) % (2 + case as u64 % 5) {
                    0 => drawn,
                    1 if case % 3 == 0 => negzero,
                    _ => Pixel::CLEAR,
                }
            })
            .collect();
        let mut enc = Vec::new();
        let clear = px.iter().filter(|p| bytemuck::bytes_of(*p) == bytemuck::bytes_of(&Pixel::CLEAR)).count();
        if !encode_runs(&px, &mut enc) {
            // Raw only when the runs would not be shorter, or when the
            // sample saw almost no clear pixel.
            continue;
        }
        assert!(enc.len() < n * 24, "case {case}: {} bytes for {n} pixels", enc.len());
        let least = (n - clear) * 24 + if clear < n { 8 } else { 0 };
        assert!(enc.len() >= least, "case {case}: {} bytes for {} drawn pixels", enc.len(), n - clear);
        // Decoded from an aligned buffer, as the receiver does.
        let mut buf = vec![Pixel::CLEAR; n];
        bytemuck::cast_slice_mut::<Pixel, u8>(&mut buf)[..enc.len()].copy_from_slice(&enc);
        let mut out = vec![Pixel::CLEAR; n];
        decode_runs(&bytemuck::cast_slice(&buf)[..enc.len()], n, |at, run| {
            out[at..at + run.len()].copy_from_slice(run)
        })
        .unwrap();
        assert!(bytemuck::cast_slice::<Pixel, u8>(&out) == bytemuck::cast_slice::<Pixel, u8>(&px), "case {case}");
    }
    // A chunk of clear pixels with one -0.0 pixel: a single run of one.
    let mut px = vec![Pixel::CLEAR; 100];
    px[40] = negzero;
    let mut enc = Vec::new();
    assert!(encode_runs(&px, &mut enc));
    assert_eq!(enc.len(), 8 + 24);
    assert_eq!(&enc[..8], &[40, 0, 0, 0, 1, 0, 0, 0]);
    // A dense chunk goes raw.
    assert!(!encode_runs(&vec![drawn; 100], &mut enc));
    // Bad encodings.
    let words = |w: &[u32]| -> Vec<u32> { w.to_vec() };
    let cases: [(Vec<u32>, usize, &str); 4] = [
        (words(&[3]), 10, "ends inside a run's header"),
        (words(&[11, 1]), 10, "skips past its pixels"),
        (words(&[8, 3, 0, 0, 0, 0, 0, 0]), 10, "runs past its pixels"),
        (words(&[2, 1, 0, 0]), 10, "ends inside a run"),
    ];
    for (w, n, needle) in cases {
        let b: &[u8] = bytemuck::cast_slice(&w);
        let e = decode_runs(b, n, |_, _| {}).unwrap_err().to_string();
        assert!(e.contains(needle), "{w:?}: {e}");
    }
}

#[test]
fn grey_chunks_travel_in_16_bytes_a_pixel_with_the_same_bits() {
    use brickcast::comm::Comm;
    use brickcast::composite::{composite_with, gather_to_root, Stats, Wire};
    let n = 64;
    let full = brickcast::camera::PixelRect::full(n, n);
    // Grey opacity: three equal transmittances. `odd`: one pixel of rank
    // 1's image with unequal ones.
    let grey_partial = |r: usize, p: usize, odd: bool| {
        let mut img = banded_partial(r, p, n);
        for px in img.pixels.iter_mut() {
            px.t = [px.t[0]; 3];
        }
        if odd && r == 1 {
            let i = (r * n / p) + 5 * n;
            img.pixels[i].t[2] *= 0.5;
        }
        img
    };
    let wires = [(false, false), (true, false), (false, true), (true, true)].map(|(rle, grey)| Wire { rle, grey });
    for p in 2..=5 {
        for strat in [Strategy::BinarySwap, Strategy::Tree] {
            let order: Vec<usize> = (0..p).collect();
            let runs: Vec<Vec<(Vec<u32>, u64, u64)>> = wires
                .iter()
                .map(|&wire| {
                    LocalComm::run(p, |c| {
                        let cc = Counting { inner: c, sent: std::cell::Cell::new(0) };
                        let mut st = Stats::default();
                        let img = grey_partial(cc.rank(), p, false);
                        let (_, piece) = composite_with(&cc, img, full, &order, strat, wire, &mut st).unwrap();
                        // And the gather of the pieces to rank 0 (its
                        // pixels appended to rank 0's piece).
                        let mut bits: Vec<u32> = bytemuck::cast_slice(&piece.pixels).to_vec();
                        if let Some(all) = gather_to_root(&cc, &piece, full, wire, &mut st).unwrap() {
                            bits.extend_from_slice(bytemuck::cast_slice(&all.pixels));
                        }
                        (bits, st.bytes_sent, cc.sent.get())
                    })
                })
                .collect();
            for (w, run) in wires.iter().zip(&runs) {
                for (r, x) in run.iter().enumerate() {
                    assert!(x.0 == runs[0][r].0, "P = {p}, {strat:?}, {w:?}: rank {r}'s pixels differ");
                    assert_eq!(x.1, x.2, "P = {p}, {strat:?}, {w:?}: rank {r}'s counted bytes are not those it sent");
                }
            }
            let total = |k: usize| runs[k].iter().map(|x| x.2).sum::<u64>();
            if strat == Strategy::Tree || p == 2 || p == 4 {
                // Grey: at most 2/3 of the bytes (plus headers); with the
                // runs, fewer still.
                assert!(total(2) * 3 <= total(0) * 2 + 3 * 32 * p as u64 * 4, "P = {p}, {strat:?}");
                assert!(total(3) < total(2) && total(3) < total(1), "P = {p}, {strat:?}");
            }
        }
    }
    // Exactly, P = 2, binary swap: 32 rows of 64 grey pixels; as runs, 32
    // runs of 32 pixels and their headers. With one pixel of unequal
    // transmittances, rank 1's chunk goes as 24-byte pixels (rank 0's
    // still grey), and the image is the same as with no grey wire.
    let order = [0usize, 1];
    let sent = |wire: Wire, odd: bool| {
        LocalComm::run(2, |c| {
            let cc = Counting { inner: c, sent: std::cell::Cell::new(0) };
            let img = grey_partial(cc.rank(), 2, odd);
            let (_, piece) =
                composite_with(&cc, img, full, &order, Strategy::BinarySwap, wire, &mut Stats::default()).unwrap();
            (cc.sent.get(), bytemuck::cast_slice::<_, u32>(&piece.pixels).to_vec())
        })
    };
    let g = Wire { rle: false, grey: true };
    let gr = Wire { rle: true, grey: true };
    let raw = Wire { rle: false, grey: false };
    assert_eq!(sent(g, false).iter().map(|x| x.0).collect::<Vec<_>>(), vec![32 + 32 * 64 * 16; 2]);
    assert_eq!(sent(gr, false).iter().map(|x| x.0).collect::<Vec<_>>(), vec![32 + 32 * (8 + 16 * 32); 2]);
    let (odd, plain) = (sent(g, true), sent(raw, true));
    assert_eq!(odd.iter().map(|x| x.0).collect::<Vec<_>>(), vec![32 + 32 * 64 * 16, 32 + 32 * 64 * 24]);
    assert!(odd[0].1 == plain[0].1 && odd[1].1 == plain[1].1, "the odd pixel's image differs");
    // With runs too: the odd chunk still goes as raw 24-byte pixels (24-byte
    // runs would be read as grey runs), the other as grey runs.
    let odd_runs = sent(gr, true);
    assert_eq!(odd_runs.iter().map(|x| x.0).collect::<Vec<_>>(), vec![32 + 32 * (8 + 16 * 32), 32 + 32 * 64 * 24]);
    assert!(odd_runs[0].1 == plain[0].1 && odd_runs[1].1 == plain[1].1, "the odd pixel's image differs (runs)");
}

/// Rank `r`'s image covers only its band of columns (a sub-rectangle, so
/// binary swap and the tree take their copy-then-blend paths), drawn in
/// stripes of 8 rows (alternating with the rank) and clear elsewhere.
fn cropped_partial(r: usize, p: usize, n: usize) -> brickcast::image::PartialImage {
    let band = banded_partial(r, p, n);
    let (c0, c1) = (r * n / p, (r + 1) * n / p);
    let rect = brickcast::camera::PixelRect { x0: c0, y0: 0, w: c1 - c0, h: n };
    let mut img = band.crop(rect);
    for (i, px) in img.pixels.iter_mut().enumerate() {
        if (i / rect.w / 8) % 2 != r % 2 {
            *px = brickcast::image::Pixel::CLEAR;
        }
    }
    img
}

#[test]
fn every_wire_gives_the_same_bits_on_sub_rectangles_and_odd_destinations() {
    use brickcast::comm::Comm;
    use brickcast::composite::{composite_with, gather_to_root, Stats, Wire};
    use brickcast::image::Pixel;
    let n = 48;
    let full = brickcast::camera::PixelRect::full(n, n);
    let wires = [(false, false), (true, false), (false, true), (true, true)].map(|(rle, grey)| Wire { rle, grey });
    let run =
        |p: usize, strat: Strategy, wire: Wire, image: &(dyn Fn(usize) -> brickcast::image::PartialImage + Sync)| {
            let order: Vec<usize> = (0..p).collect();
            LocalComm::run(p, |c| {
                let cc = Counting { inner: c, sent: std::cell::Cell::new(0) };
                let mut st = Stats::default();
                let (_, piece) = composite_with(&cc, image(cc.rank()), full, &order, strat, wire, &mut st).unwrap();
                let mut bits: Vec<u32> = bytemuck::cast_slice(&piece.pixels).to_vec();
                if let Some(all) = gather_to_root(&cc, &piece, full, wire, &mut st).unwrap() {
                    bits.extend_from_slice(bytemuck::cast_slice(&all.pixels));
                }
                (bits, st.bytes_sent, cc.sent.get())
            })
        };
    // Sub-rectangles: each rank's image is only its columns. Grey
    // transmittances so that every wire applies.
    let grey_cropped = |r: usize, p: usize| {
        let mut img = cropped_partial(r, p, n);
        for px in img.pixels.iter_mut() {
            px.t = [px.t[0]; 3];
        }
        img
    };
    for p in 2..=5 {
        for strat in [Strategy::BinarySwap, Strategy::Tree] {
            let image = |r: usize| grey_cropped(r, p);
            let base = run(p, strat, wires[0], &image);
            for &wire in &wires[1..] {
                let got = run(p, strat, wire, &image);
                for (r, (a, b)) in got.iter().zip(&base).enumerate() {
                    assert!(a.0 == b.0, "P = {p}, {strat:?}, {wire:?}: rank {r}'s pixels differ on sub-rectangles");
                    assert_eq!(a.1, a.2, "P = {p}, {strat:?}, {wire:?}: rank {r}'s counted bytes");
                }
                if p == 2 || p == 4 || strat == Strategy::Tree {
                    let (s, s0) = (got.iter().map(|x| x.2).sum::<u64>(), base.iter().map(|x| x.2).sum::<u64>());
                    assert!(s < s0, "P = {p}, {strat:?}, {wire:?}: {s} bytes against {s0} raw");
                }
            }
        }
    }
    // Odd destinations: the front rank's own pixels hold -0.0 colours and
    // non-finite transmittances where the peer's are clear; blending with
    // CLEAR changes them (+0.0, NaN), and the encodings must do the same.
    let odd = |r: usize| {
        let mut img = banded_partial(r, 2, n);
        if r == 0 {
            for (i, px) in img.pixels.iter_mut().enumerate() {
                match i % 7 {
                    0 => px.c = [-0.0, 0.25, -0.0],
                    1 => px.t = [f32::INFINITY, 0.5, 0.5],
                    2 => px.t = [f32::NAN, 0.5, 0.5],
                    _ if px.t == Pixel::CLEAR.t && px.c == Pixel::CLEAR.c => px.c = [-0.0; 3],
                    _ => {}
                }
            }
        }
        img
    };
    for strat in [Strategy::BinarySwap, Strategy::Tree] {
        let base = run(2, strat, wires[0], &odd);
        let with = run(2, strat, wires[1], &odd);
        for (r, (a, b)) in with.iter().zip(&base).enumerate() {
            assert!(a.0 == b.0, "{strat:?}: rank {r}'s pixels differ where the destination is odd");
        }
        assert!(with[1].2 < base[1].2, "{strat:?}: rank 1 should have sent runs");
    }
}
