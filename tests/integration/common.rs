//! Shared helpers of the integration tests: where the shared data is, how a
//! test skips (loudly) when it is absent, npy reading and image comparison.

use brickcast::comm::SingleComm;
use brickcast::commands;
use brickcast::image::RgbaImage;
use brickcast::raycast::PathUnit;
use brickcast::settings::{CameraSettings, DataSettings, RenderSettings};
use brickcast::volume::Scaling;
use glam::DVec3;
use std::path::PathBuf;

/// `../shared` beside the checkout (or `$BRICKCAST_SHARED`).
pub fn shared() -> PathBuf {
    std::env::var_os("BRICKCAST_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared"))
}

/// A path under the shared folder, or `None` after printing why the test is
/// skipped. Under `BRICKCAST_REQUIRE_SHARED=1` (set by `.ci/run`) a missing
/// file fails the test instead.
pub fn shared_path(rel: &str) -> Option<PathBuf> {
    let p = shared().join(rel);
    if p.exists() {
        Some(p)
    } else if require_shared() {
        panic!("{} is absent and BRICKCAST_REQUIRE_SHARED=1: the reference data must be there", p.display());
    } else {
        note_skip(&format!("{} is absent (set BRICKCAST_SHARED to the shared folder)", p.display()));
        None
    }
}

pub fn require_shared() -> bool {
    std::env::var("BRICKCAST_REQUIRE_SHARED").map(|v| v == "1").unwrap_or(false)
}

/// The brickcast binary under test: `$BRICKCAST_BIN` when set (to run a
/// test against an older build, e.g. to see it fail before a fix), else
/// the one cargo built.
pub fn brickcast_exe() -> String {
    std::env::var("BRICKCAST_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_brickcast").to_string())
}

/// A command running brickcast on `ranks` MPI ranks (0: directly, no mpirun).
pub fn brickcast_cmd(ranks: usize, args: &[&str]) -> std::process::Command {
    mpi_cmd(ranks, &brickcast_exe(), args)
}

/// `prog args` directly (`ranks` = 0) or under `mpirun -np ranks`.
pub fn mpi_cmd(ranks: usize, prog: &str, args: &[&str]) -> std::process::Command {
    use std::process::Command;
    if ranks == 0 {
        let mut c = Command::new(prog);
        c.args(args);
        return c;
    }
    let mut c = Command::new("mpirun");
    c.arg("-np").arg(ranks.to_string()).arg("--oversubscribe");
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } == 0 {
        c.arg("--allow-run-as-root");
    }
    c.args([
        "--mca",
        "btl",
        "self,vader,tcp",
        "--mca",
        "btl_tcp_if_include",
        "lo",
        "--mca",
        "oob_tcp_if_include",
        "lo",
    ]);
    c.arg(prog).args(args);
    c
}

/// What a bounded run produced.
pub struct Bounded {
    pub code: Option<i32>,
    pub stderr: String,
    /// Wall time of the run.
    pub secs: f64,
    /// The child's peak resident memory by its own `wait4` rusage, bytes:
    /// an upper bound, since Linux counts the test process's memory at the
    /// spawn in it too (up to a few hundred MB while other tests run), so
    /// limits on it are set at 1 GiB, against the 3-8 GB of the defects.
    pub max_rss: u64,
}

impl Bounded {
    pub fn failed_cleanly(&self) -> bool {
        matches!(self.code, Some(c) if c != 0 && c != 101 && c != 134)
    }
}

/// Run `c` with a time limit; a run that overstays is killed (its whole
/// process group) and the test fails: a hang is a defect. The child is
/// reaped with `wait4`, which gives its own peak RSS (not that of the
/// test's other children, as `RUSAGE_CHILDREN` would).
pub fn run_bounded(mut c: std::process::Command, limit_s: f64) -> Bounded {
    use std::io::Read;
    use std::os::unix::process::CommandExt;
    c.stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped()).process_group(0);
    let t = std::time::Instant::now();
    // The child is reaped by `wait4` below (for its own peak RSS), which
    // clippy cannot see; `child.wait()` is only for the killed one.
    #[allow(clippy::zombie_processes)]
    let mut child = c.spawn().expect("spawn (openmpi-bin is installed by jobs/test.sh)");
    let mut err = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = Vec::new();
        let _ = err.read_to_end(&mut s);
        String::from_utf8_lossy(&s).to_string()
    });
    let pid = child.id() as i32;
    loop {
        let mut status = 0i32;
        // SAFETY: zeroed rusage is a valid value; wait4 fills it and the status.
        let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: waiting for our own child, which `child` never reaps (we do).
        let r = unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut ru) };
        if r == pid {
            let code = if libc::WIFEXITED(status) { Some(libc::WEXITSTATUS(status)) } else { None };
            let stderr = reader.join().unwrap();
            let max_rss = ru.ru_maxrss.max(0) as u64 * 1024;
            return Bounded { code, stderr, secs: t.elapsed().as_secs_f64(), max_rss };
        }
        assert!(r == 0, "wait4: {}", std::io::Error::last_os_error());
        if t.elapsed().as_secs_f64() > limit_s {
            // SAFETY: signalling our own child's process group.
            unsafe { libc::kill(-pid, libc::SIGKILL) };
            let _ = child.wait();
            panic!("hung: still running after {limit_s} s: {:?}", c);
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// `c.output()` with a time limit: a run that overstays is killed (its
/// whole process group) and the test fails. Every process a test starts
/// goes through this or [`run_bounded`].
pub fn output_bounded(mut c: std::process::Command, limit_s: f64) -> std::process::Output {
    use std::io::Read;
    use std::os::unix::process::CommandExt;
    c.stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).process_group(0);
    let t = std::time::Instant::now();
    let mut child = c.spawn().unwrap_or_else(|e| panic!("spawn {c:?}: {e}"));
    let (out, err) = (child.stdout.take().unwrap(), child.stderr.take().unwrap());
    fn drain(mut r: impl Read + Send + 'static) -> std::thread::JoinHandle<Vec<u8>> {
        std::thread::spawn(move || {
            let mut s = Vec::new();
            let _ = r.read_to_end(&mut s);
            s
        })
    }
    let (ro, re) = (drain(out), drain(err));
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return std::process::Output { status, stdout: ro.join().unwrap(), stderr: re.join().unwrap() };
        }
        if t.elapsed().as_secs_f64() > limit_s {
            // SAFETY: signalling our own child's process group.
            unsafe { libc::kill(-(child.id() as i32), libc::SIGKILL) };
            let _ = child.wait();
            panic!("hung: still running after {limit_s} s: {c:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// Processes whose command line mentions `needle` (e.g. a test's private
/// directory), waiting up to `grace_s` for them to go.
pub fn survivors(needle: &str, grace_s: f64) -> Vec<String> {
    let t = std::time::Instant::now();
    loop {
        let mut found = Vec::new();
        for e in std::fs::read_dir("/proc").unwrap().flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if !name.bytes().all(|b| b.is_ascii_digit()) || name == std::process::id().to_string() {
                continue;
            }
            if let Ok(cmd) = std::fs::read(e.path().join("cmdline")) {
                let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
                if cmd.contains(needle) {
                    found.push(format!("{name}: {cmd}"));
                }
            }
        }
        if found.is_empty() || t.elapsed().as_secs_f64() > grace_s {
            return found;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

/// The names in `dir`, sorted.
pub fn listing(dir: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().flatten().map(|e| e.file_name().to_string_lossy().to_string()).collect();
    v.sort();
    v
}

#[macro_export]
macro_rules! require {
    ($rel:expr) => {
        match $crate::common::shared_path($rel) {
            Some(p) => p,
            None => return,
        }
    };
}

pub fn read_npy(p: &std::path::Path) -> (Vec<usize>, Vec<f64>) {
    let a: ndarray::ArrayD<f32> = ndarray_npy::read_npy(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    (a.shape().to_vec(), a.iter().map(|&x| x as f64).collect())
}

pub fn read_json(p: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

pub fn data_settings(dataset: &str) -> DataSettings {
    DataSettings {
        dataset: dataset.to_string(),
        field: None,
        max_level: None,
        ghost_zones: true,
        brick_size: 32,
        format: None,
        scene_file: None,
        io: Default::default(),
        metrics: None,
        quiet: false,
    }
}

pub fn camera(normal: DVec3, north: DVec3, width: (f64, f64), depth: f64, nx: usize, ny: usize) -> CameraSettings {
    CameraSettings {
        center: Some(DVec3::splat(0.5)),
        normal,
        north,
        width: Some(width),
        depth: Some(depth),
        resolution: (nx, ny),
        ..Default::default()
    }
}

pub fn project_settings(dataset: &str, cam: CameraSettings) -> brickcast::settings::ProjectSettings {
    brickcast::settings::ProjectSettings {
        data: data_settings(dataset),
        camera: cam,
        weight: None,
        output: None,
        raw: None,
        fits: None,
        metadata: Default::default(),
        colorbar: false,
        tile_size: 2048,
        cmap: "viridis".into(),
        options: brickcast::raycast::ProjectOptions { simd: simd(), ..Default::default() },
    }
}

/// The kernels `BRICKCAST_SIMD` asks for, read as the CLI reads it (the
/// library never does), so the variable steers the in-process renders and
/// projections as it steers the binary's.
pub fn simd() -> brickcast::raycast::Simd {
    brickcast::raycast::SimdChoice::from_env().expect("BRICKCAST_SIMD").resolve()
}

pub fn render_settings(dataset: &str, cam: CameraSettings) -> RenderSettings {
    RenderSettings {
        data: data_settings(dataset),
        camera: cam,
        stereo: None,
        annotations: Default::default(),
        scaling: Some(Scaling::Log10),
        bounds: None,
        tf: None,
        tf_file: None,
        light: None,
        grey_opacity: false,
        samples_per_cell: 5,
        path_unit: PathUnit::Code,
        skip_empty: true,
        early_termination: Some(brickcast::raycast::RenderOptions::DEFAULT_TERMINATION),
        preintegrate: false,
        simd: simd(),
        output: None,
        raw: None,
        tf_plot: None,
        exr: None,
        metadata: Default::default(),
        sigma_clip: None,
        png16: false,
        display: brickcast::output::Display::Hue,
        composite: brickcast::composite::Strategy::BinarySwap,
        tile_size: 2048,
    }
}

pub fn render(s: &RenderSettings) -> RgbaImage {
    commands::render(&SingleComm, s).expect("render").image.expect("rank 0 image")
}

/// Per-channel comparison: the largest |a - b| relative to the channel's
/// largest value in `b`, over all pixels.
pub fn max_rel_to_peak(a: &[f64], b: &[f64], channels: usize) -> Vec<f64> {
    record_hashes(a, b);
    (0..channels)
        .map(|c| {
            let peak = b.iter().skip(c).step_by(channels).fold(0.0f64, |m, &v| m.max(v.abs()));
            let err = a.iter().zip(b).skip(c).step_by(channels).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
            if peak > 0.0 {
                err / peak
            } else {
                err
            }
        })
        .collect()
}

thread_local! {
    static COMPARISONS: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// Under `BRICKCAST_IMAGE_HASHES=FILE`, append one line per comparison:
/// the test, the comparison's number within it, and CRC-32s of the bits of
/// both images. Two runs of the suite (before and after a refactor) are then
/// compared line by line for bit-identical images (`jobs/image-hashes.sh`).
fn record_hashes(a: &[f64], b: &[f64]) {
    let Some(p) = std::env::var_os("BRICKCAST_IMAGE_HASHES") else { return };
    let k = COMPARISONS.with(|c| {
        let k = c.get();
        c.set(k + 1);
        k
    });
    let crc = |v: &[f64]| {
        let mut h = crc32fast::Hasher::new();
        for x in v {
            h.update(&x.to_bits().to_le_bytes());
        }
        h.finalize()
    };
    use std::io::Write;
    let test = std::thread::current().name().unwrap_or("?").to_string();
    if let Ok(mut f) = std::fs::OpenOptions::new().create(true).append(true).open(p) {
        let _ = writeln!(f, "{test}#{k}\t{}\t{:08x}\t{:08x}", a.len(), crc(a), crc(b));
    }
}

/// One grid of a single-field file: (level, left, right, dims, values x-fastest).
pub type GridSpec = (i64, [f64; 3], [f64; 3], [usize; 3], Vec<f64>);

/// Write a `ytpeer-grids-v1` file of one field from its grids.
pub fn write_grid_file(path: &std::path::Path, root_dims: [i64; 3], grids: &[GridSpec]) {
    let grids: Vec<GridPatch> = grids
        .iter()
        .map(|(l, le, re, d, v)| GridPatch { level: *l, left: *le, right: *re, dims: *d, values: vec![v.clone()] })
        .collect();
    write_grids(path, ([0.0; 3], [1.0; 3]), root_dims, &["density"], &grids);
}

/// One grid of a [`write_grids`] file: its values of each field, x fastest.
pub struct GridPatch {
    pub level: i64,
    pub left: [f64; 3],
    pub right: [f64; 3],
    pub dims: [usize; 3],
    pub values: Vec<Vec<f64>>,
}

/// Write a `ytpeer-grids-v1` file of any domain with several fields (the
/// first is the default), refinement ratio 2.
pub fn write_grids(
    path: &std::path::Path,
    domain: ([f64; 3], [f64; 3]),
    root_dims: [i64; 3],
    fields: &[&str],
    grids: &[GridPatch],
) {
    brickcast::data::h5util::disable_file_locking();
    let f = hdf5::File::create(path).unwrap();
    let s = |v: &str| v.parse::<hdf5::types::VarLenUnicode>().unwrap();
    f.new_attr::<hdf5::types::VarLenUnicode>().create("format").unwrap().write_scalar(&s("ytpeer-grids-v1")).unwrap();
    f.new_attr::<hdf5::types::VarLenUnicode>().create("array_order").unwrap().write_scalar(&s("zyx")).unwrap();
    f.new_attr::<hdf5::types::VarLenUnicode>().create("field_name").unwrap().write_scalar(&s(fields[0])).unwrap();
    if fields.len() > 1 {
        f.new_attr::<hdf5::types::VarLenUnicode>()
            .create("field_names")
            .unwrap()
            .write_scalar(&s(&fields.join(",")))
            .unwrap();
    }
    f.new_attr::<f64>().shape(3).create("domain_left_edge").unwrap().write(&domain.0).unwrap();
    f.new_attr::<f64>().shape(3).create("domain_right_edge").unwrap().write(&domain.1).unwrap();
    f.new_attr::<i64>().shape(3).create("domain_dimensions").unwrap().write(&root_dims).unwrap();
    f.new_attr::<i64>().create("refine_by").unwrap().write_scalar(&2i64).unwrap();
    f.new_attr::<i64>().create("num_grids").unwrap().write_scalar(&(grids.len() as i64)).unwrap();
    let g = f.create_group("grids").unwrap();
    for (i, p) in grids.iter().enumerate() {
        let gg = g.create_group(&format!("grid_{i:04}")).unwrap();
        gg.new_attr::<i64>().create("level").unwrap().write_scalar(&p.level).unwrap();
        gg.new_attr::<f64>().shape(3).create("left_edge").unwrap().write(&p.left).unwrap();
        gg.new_attr::<f64>().shape(3).create("right_edge").unwrap().write(&p.right).unwrap();
        gg.new_attr::<i64>().shape(3).create("dimensions").unwrap().write(&p.dims.map(|d| d as i64)).unwrap();
        assert_eq!(p.values.len(), fields.len(), "one array per field");
        for (name, vals) in fields.iter().zip(&p.values) {
            let arr = ndarray::Array3::from_shape_vec((p.dims[2], p.dims[1], p.dims[0]), vals.clone()).unwrap();
            gg.new_dataset_builder().with_data(&arr).create(*name).unwrap();
        }
    }
}

/// Assert that `a` and `b` are images of one shape (`shape_a`, `shape_b`)
/// that agree to `tol` of `b`'s peak per channel, and that `b` is not dark
/// (a comparison of two empty images proves nothing). Returns the errors.
pub fn assert_same_image(what: &str, shape_a: &[usize], a: &[f64], shape_b: &[usize], b: &[f64], tol: f64) -> Vec<f64> {
    assert_eq!(shape_a, shape_b, "{what}: the images differ in shape");
    assert_eq!(a.len(), b.len(), "{what}: the images differ in length");
    assert!(!b.is_empty(), "{what}: empty images");
    let channels = *shape_b.last().unwrap_or(&1);
    let channels = if shape_b.len() == 3 { channels } else { 1 };
    let peak = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(peak > 0.0, "{what}: the reference image is all zero, so the comparison cannot fail");
    let errs = max_rel_to_peak(a, b, channels);
    assert!(errs.iter().all(|e| *e <= tol), "{what}: differ by {errs:?} of the peak (tolerance {tol:e})");
    errs
}

/// Note that this test left a check undone (a missing shared file, a CPU
/// without an instruction set): printed as `SKIPPED: ...` and appended to
/// `$BRICKCAST_SKIP_LOG`, which `jobs/test.sh` sums up in one line at the end.
pub fn note_skip(what: &str) {
    eprintln!("SKIPPED: {what}");
    if let Some(p) = std::env::var_os("BRICKCAST_SKIP_LOG") {
        use std::io::Write;
        let test = std::thread::current().name().unwrap_or("?").to_string();
        if let Ok(mut f) = std::fs::OpenOptions::new().create(true).append(true).open(p) {
            let _ = writeln!(f, "{test}\t{}", what.replace('\n', " "));
        }
    }
}

/// Sample `f` at the cell centres of a grid (x fastest).
pub fn sample_grid(le: [f64; 3], re: [f64; 3], dims: [usize; 3], f: &dyn Fn(f64, f64, f64) -> f64) -> Vec<f64> {
    let mut v = Vec::with_capacity(dims[0] * dims[1] * dims[2]);
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let c = |a: usize, n: usize| le[a] + (n as f64 + 0.5) * (re[a] - le[a]) / dims[a] as f64;
                v.push(f(c(0, i), c(1, j), c(2, k)));
            }
        }
    }
    v
}

/// A uniform grid file of `n^3` cells of `f` on the unit cube.
pub fn uniform_file(path: &std::path::Path, n: usize, f: &dyn Fn(f64, f64, f64) -> f64) {
    let v = sample_grid([0.0; 3], [1.0; 3], [n; 3], f);
    write_grid_file(path, [n as i64; 3], &[(0, [0.0; 3], [1.0; 3], [n; 3], v)]);
}

/// A properly nested 3-level hierarchy of `f`: level 0 `n^3` on the unit cube,
/// level 1 on [1/4, 3/4]^3, level 2 on [3/8, 5/8]^3 (each `n^3` cells).
pub fn nested_file(path: &std::path::Path, n: usize, f: &dyn Fn(f64, f64, f64) -> f64) {
    let mut grids = Vec::new();
    for (l, lo, hi) in [(0, 0.0, 1.0), (1, 0.25, 0.75), (2, 0.375, 0.625)] {
        grids.push((l as i64, [lo; 3], [hi; 3], [n; 3], sample_grid([lo; 3], [hi; 3], [n; 3], f)));
    }
    write_grid_file(path, [n as i64; 3], &grids);
}

/// Copy a flat directory (read-only shared files become writable copies).
pub fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        std::fs::copy(e.path(), &dst).unwrap();
        let mut perm = std::fs::metadata(&dst).unwrap().permissions();
        #[allow(clippy::permissions_set_readonly_false)]
        perm.set_readonly(false);
        std::fs::set_permissions(&dst, perm).unwrap();
    }
}

/// Every renderable 3D dataset of the shared data (constant-valued initial
/// outputs left out), relative to the shared folder.
pub const RENDERABLE_3D: [&str; 8] = [
    "reference/data/u128.h5",
    "reference/data/amr3.h5",
    "data/enzo_tiny_cosmology_DD0018/DD0018/DD0018",
    "data/enzo_collapse3spheres_amr/DD0003/DD0003",
    "data/athenapp_blast3d_amr_mb16/Blast.out2.00001.athdf",
    "data/athenapp_blast3d_amr_mb8/Blast.out2.00001.athdf",
    "data/flashx_sedov3d_amr/sedov3d_hdf5_plt_cnt_0001",
    "data/chombo_explosion3d_amr/explosion.000010.3d.hdf5",
];

/// The volume of `spec`'s `field` (its first field if None) on bricks of
/// at most `brick` cells a side.
pub fn brick_volume(
    spec: &str,
    field: Option<&str>,
    brick: i64,
    scaling: brickcast::volume::Scaling,
    ghost_zones: bool,
    contents: brickcast::volume::Contents,
) -> brickcast::volume::Volume {
    use brickcast::kdtree::{self, KdTree};
    let ds = brickcast::data::open(spec).unwrap();
    let field = field.map_or_else(|| ds.hierarchy.fields[0].clone(), str::to_string);
    let tree = KdTree::build(&ds.hierarchy, kdtree::domain_fine(&ds.hierarchy), brick);
    let opts = brickcast::volume::VolumeOptions { field, scaling, ghost_zones, contents };
    brickcast::volume::Volume::build(&ds, tree, opts).unwrap()
}

/// (normal, north, centre, width, depth): views that enter bricks through
/// every kind of face, run along an axis or in a lattice plane, and start
/// and end inside bricks (the walks' cases).
pub fn walk_views() -> Vec<(DVec3, DVec3, DVec3, f64, f64)> {
    let c = DVec3::splat(0.5);
    vec![
        // yt's off-axis view: all three axes equally fast.
        (DVec3::ONE, DVec3::Z, c, 1.0, 1.0),
        // Dominant x, both others moving, negative components.
        (DVec3::new(-1.0, 0.45, -0.3), DVec3::Z, c, 1.2, 1.5),
        // Along an axis: no crossing of the other two.
        (DVec3::Z, DVec3::Y, c, 1.0, 1.0),
        (DVec3::new(0.0, -1.0, 0.0), DVec3::Z, c, 1.0, 1.0),
        // In a lattice plane (one component zero) at 45 degrees.
        (DVec3::new(1.0, 1.0, 0.0), DVec3::Z, c, 1.0, 1.0),
        // Off centre, small: rays enter bricks through their side faces.
        (DVec3::new(0.3, -0.8, 0.5), DVec3::X, DVec3::new(0.37, 0.61, 0.45), 0.4, 1.7),
        // A thin slab: rays start and end inside bricks.
        (DVec3::new(0.2, 0.5, -0.9), DVec3::X, DVec3::new(0.52, 0.47, 0.5), 0.9, 0.13),
        // Narrow: pixels much smaller than cells (the projection packets'
        // 8 x 1 shape; the wider views take 4 x 2).
        (DVec3::new(0.6, 0.3, -0.74), DVec3::Z, DVec3::new(0.47, 0.52, 0.5), 0.06, 1.0),
    ]
}
