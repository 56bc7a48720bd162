//! Resource guards: what a run will need, estimated from metadata before
//! anything large is allocated, against what the machine has.
//!
//! The memory limit per rank is `BRICKCAST_MEMORY_LIMIT` (bytes, or with a
//! `K`, `M`, `G` suffix) when set, else the least of the node's
//! `MemAvailable` and the cgroup's `memory.max`, divided by the ranks on the
//! node, and half of `ulimit -v` less 1 GiB (address space is not memory:
//! thread stacks and libraries reserve much of it). Estimates (bytes):
//! * volume: 16 per cell of the rank's region (the f64 cell cache, the f32
//!   vertices with their shell, transient memos) per field;
//! * image, untiled: 24 per pixel of the rank's partial image and 24 for the
//!   pieces received while compositing; rank 0 adds the gathered image (24),
//!   the RGBA copy (16), the raw copy (16) and the 8-bit PNG (3);
//! * image, tiled: 3 x 24 per tile pixel, the rank's share of the image
//!   (24 per pixel of at most ceil(h / P) rows of each tile row) and on rank 0 a PNG strip (6 per pixel of a row
//!   times the tile height).

use crate::amr::{Hierarchy, IBox};
use crate::error::{Error, Result};

/// Hard limits on flags whose cost grows with their value.
pub const MAX_SAMPLES_PER_CELL: usize = 1000;
pub const MAX_TF_BINS: usize = 1 << 20;
pub const MAX_TF_LAYERS: usize = 4096;
pub const MAX_IMAGE_SIDE: usize = 1 << 20;
pub const MAX_THREADS: usize = 4096;
pub const MAX_BRICK_SIZE: i64 = 1024;
/// The default largest brick edge (cells) of renders: bricks with their
/// vertices and ghost layer stay in a core's L2 cache.
pub const BRICK_SIZE: i64 = 32;
/// The default of exact projections: their bricks hold cells only, and
/// the per-brick cost of each ray (entering, setting up its slabs) is what
/// larger bricks save (docs/performance.md).
pub const PROJECT_BRICK_SIZE: i64 = 256;

/// Bytes per cell of a render's or projection's volume, per field.
pub const VOLUME_BYTES_PER_CELL: u64 = 16;
const PIXEL: u64 = 24;

/// Ranks sharing this node (from the launcher's environment).
pub fn local_ranks() -> usize {
    for var in ["OMPI_COMM_WORLD_LOCAL_SIZE", "MPI_LOCALNRANKS", "SLURM_NTASKS_PER_NODE"] {
        if let Some(n) = std::env::var(var).ok().and_then(|v| v.parse::<usize>().ok()).filter(|&n| n > 0) {
            return n;
        }
    }
    1
}

fn parse_bytes(s: &str) -> Option<u64> {
    let s = s.trim();
    let (num, mul) = match s.chars().last()? {
        'k' | 'K' => (&s[..s.len() - 1], 1u64 << 10),
        'm' | 'M' => (&s[..s.len() - 1], 1 << 20),
        'g' | 'G' => (&s[..s.len() - 1], 1 << 30),
        _ => (s, 1),
    };
    let v: f64 = num.trim().parse().ok()?;
    (v.is_finite() && v > 0.0).then_some((v * mul as f64) as u64)
}

/// The node's available memory (`MemAvailable`), if known.
pub fn mem_available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// The process's address-space limit (`ulimit -v`), if any.
fn rlimit_as() -> Option<u64> {
    let mut r = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit writes the struct it is given.
    let ok = unsafe { libc::getrlimit(libc::RLIMIT_AS, &mut r) } == 0;
    (ok && r.rlim_cur != libc::RLIM_INFINITY).then_some(r.rlim_cur)
}

/// The cgroup (v2) memory limit of this process, if any.
fn cgroup_limit() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    let rel = text.lines().find_map(|l| l.strip_prefix("0::"))?;
    let v = std::fs::read_to_string(format!("/sys/fs/cgroup{}/memory.max", rel.trim())).ok()?;
    v.trim().parse().ok()
}

/// The memory one rank may use (see the module doc): the least of the
/// node's available memory over the ranks on the node, the cgroup limit over
/// the same, and this process's address-space limit (less room for the
/// program itself).
pub fn memory_limit() -> u64 {
    if let Some(v) = std::env::var("BRICKCAST_MEMORY_LIMIT").ok().and_then(|v| parse_bytes(&v)) {
        return v;
    }
    let ranks = local_ranks().max(1) as u64;
    let mut limit = mem_available().unwrap_or(8 << 30) / ranks;
    if let Some(c) = cgroup_limit() {
        limit = limit.min(c / ranks);
    }
    if let Some(a) = rlimit_as() {
        limit = limit.min(a.saturating_sub(1 << 30) / 2);
    }
    limit
}

/// Cells of the hierarchy's grids inside `region` (on the finest level's
/// lattice, as the decomposition's boxes are), all levels.
pub fn cells_in_region(h: &Hierarchy, region: &IBox) -> u64 {
    // (volumes are at most 2^63; their sum saturates)
    let fmax = h.refinement(h.max_level());
    h.grids
        .iter()
        .map(|g| {
            let r = region.coarsened(fmax / h.refinement(g.level));
            g.cells.intersect(&r).volume().max(0) as u64
        })
        .fold(0u64, |a, b| a.saturating_add(b))
}

/// Image bytes one rank holds for an `nx x ny` image over `ranks` ranks.
pub fn image_bytes(nx: usize, ny: usize, tile: usize, ranks: usize, rank0: bool) -> u64 {
    let (nx, ny, tile) = (nx as u64, ny as u64, tile as u64);
    let px = nx * ny;
    if px <= tile * tile {
        PIXEL * 2 * px + if rank0 { (24 + 16 + 16 + 3) * px } else { 0 }
    } else {
        // A rank owns at most ceil(h / P) rows of each tile row.
        let p = ranks.max(1) as u64;
        let rows: u64 = (0..ny).step_by(tile as usize).map(|ty| tile.min(ny - ty).div_ceil(p)).sum();
        // Tiles: up to 3 rendered ahead or rendering (pipeline: no
        // lock-step), the one compositing and its received parts.
        5 * PIXEL * tile * tile + PIXEL * nx * rows + if rank0 { 6 * nx * tile } else { 0 }
    }
}

fn gb(b: u64) -> String {
    format!("{:.2} GB", b as f64 / 1e9)
}

/// Image bytes of a projection on one rank: its sums (16 per pixel of its
/// footprint, at most the image) and on rank 0 the image of sums, the result
/// and the writers' copies. They do not fall with the rank count.
pub fn projection_image_bytes(nx: usize, ny: usize, rank0: bool) -> u64 {
    let px = nx as u64 * ny as u64;
    16 * px + if rank0 { (16 + 8 + 4 + 3) * px } else { 0 }
}

/// Refuse a run whose estimate exceeds the limit, naming both and the way
/// out. `volume` is this rank's volume bytes at `ranks` ranks (it falls as
/// 1/P with more ranks), `image(p)` the image bytes one rank holds at `p`.
pub fn check(what: &str, volume: u64, image: &dyn Fn(usize) -> u64, ranks: usize) -> Result<()> {
    let limit = memory_limit();
    let at = |p: usize| ((volume as u128 * ranks as u128 / p as u128) as u64).saturating_add(image(p));
    let need = at(ranks);
    if need <= limit {
        return Ok(());
    }
    let or = if image(ranks) > volume { "a smaller --resolution" } else { "--max-level to render coarser levels" };
    // The estimate does not grow with P: bisect for the smallest P that fits.
    const MAX_RANKS: usize = 1_000_000;
    let advice = if at(MAX_RANKS) <= limit {
        let (mut no, mut yes) = (ranks, MAX_RANKS);
        while yes - no > 1 {
            let m = no + (yes - no) / 2;
            if at(m) <= limit {
                yes = m;
            } else {
                no = m;
            }
        }
        format!("at least {yes} ranks, or {or}")
    } else {
        or.to_string()
    };
    Err(Error::invalid(format!(
        "{what} needs about {} per rank ({} volume + {} image over {ranks} rank(s)), above the limit of {} per rank: use {advice}",
        gb(need),
        gb(volume),
        gb(image(ranks)),
        gb(limit)
    )))
}

/// Rayon threads for this rank: `requested` (`--threads`), else
/// `SLURM_CPUS_PER_TASK` or `OMP_NUM_THREADS` (a whole number from 1 to
/// [`MAX_THREADS`]), else the cores shared out among the node's
/// `ranks_per_node` ranks (at least one).
pub fn threads_per_rank(requested: Option<usize>, ranks_per_node: usize) -> usize {
    if let Some(n) = requested {
        return n;
    }
    for var in ["SLURM_CPUS_PER_TASK", "OMP_NUM_THREADS"] {
        if let Some(n) =
            std::env::var(var).ok().and_then(|v| v.parse::<usize>().ok()).filter(|&n| n > 0 && n <= MAX_THREADS)
        {
            return n;
        }
    }
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    (cores / ranks_per_node.max(1)).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_sizes() {
        assert_eq!(parse_bytes("100"), Some(100));
        assert_eq!(parse_bytes("2K"), Some(2048));
        assert_eq!(parse_bytes("1.5G"), Some(3 << 29));
        assert_eq!(parse_bytes("-1"), None);
        assert_eq!(parse_bytes("x"), None);
        assert_eq!(parse_bytes(" 3m "), Some(3 << 20));
        assert_eq!(parse_bytes("4 k"), Some(4096));
        for refused in ["0", "0K", "inf", "NaN", "", "G"] {
            assert_eq!(parse_bytes(refused), None, "{refused:?}");
        }
    }

    #[test]
    fn image_estimates_match_the_module_doc() {
        // Untiled 100 x 100: 2 x 24 per pixel, rank 0 adds 24 + 16 + 16 + 3.
        assert_eq!(image_bytes(100, 100, 2048, 4, false), 480_000);
        assert_eq!(image_bytes(100, 100, 2048, 4, true), 480_000 + 590_000);
        // Tiled 10 x 10 in 4 x 4 tiles over 3 ranks: tile rows of 4, 4, 2
        // rows give a rank at most 2 + 2 + 1 rows; 5 tiles of 24 x 16 bytes
        // ahead, 24 per pixel of those rows, and rank 0's 6 x 10 x 4 strip.
        assert_eq!(image_bytes(10, 10, 4, 3, false), 5 * 24 * 16 + 24 * 10 * 5);
        assert_eq!(image_bytes(10, 10, 4, 3, true), 5 * 24 * 16 + 24 * 10 * 5 + 240);
        assert_eq!(projection_image_bytes(10, 10, false), 1600);
        assert_eq!(projection_image_bytes(10, 10, true), 1600 + 3100);
    }

    #[test]
    fn region_cells_count_every_level_on_its_own_lattice() {
        use glam::DVec3;
        // Level 0: 4^3 on the unit cube; level 1: 4^3 on [0, 1/2]^3. The
        // region x < 1/2 (fine units 0..4 of 8) holds 2 x 4 x 4 root cells
        // and the whole refined grid.
        let grids = vec![
            ("root".to_string(), 0, DVec3::ZERO, DVec3::ONE, [4; 3]),
            ("fine".to_string(), 1, DVec3::ZERO, DVec3::splat(0.5), [4; 3]),
        ];
        let h = Hierarchy::new("t", DVec3::ZERO, DVec3::ONE, [4; 3], vec![2], grids, vec!["density".into()]).unwrap();
        assert_eq!(cells_in_region(&h, &IBox::new([0; 3], [4, 8, 8])), 32 + 64);
        assert_eq!(cells_in_region(&h, &IBox::new([4, 0, 0], [8, 8, 8])), 32);
        // Part of a root cell counts the whole cell (it is read whole).
        assert_eq!(cells_in_region(&h, &IBox::new([7, 7, 7], [8, 8, 8])), 1);
    }

    #[test]
    fn tiled_images_fall_with_ranks() {
        let one = image_bytes(20000, 20000, 2048, 1, true);
        let four = image_bytes(20000, 20000, 2048, 4, true);
        assert!(one > 9_600_000_000 && one < 11_000_000_000, "{one}");
        assert!(four < one / 3, "{four}");
    }
}
