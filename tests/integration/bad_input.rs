//! The bad-input matrix (issue 10): every bad input found by trying the CLI
//! as a new user would. Each must give a clear one-line error naming what is
//! wrong, a clean non-zero exit (not a panic's 101 or an abort's 134) on
//! every rank, no hang, no output written and no input changed.

use crate::common::*;
use std::path::{Path, PathBuf};

struct Fixture {
    dir: tempfile::TempDir,
    /// A small uniform grid-patch file.
    u: PathBuf,
    /// A writable copy of Enzo DD0018 (when the shared data is there).
    enzo: Option<PathBuf>,
}

impl Fixture {
    fn new() -> Fixture {
        let dir = tempfile::tempdir().unwrap();
        let u = dir.path().join("u.h5");
        uniform_file(&u, 8, &|x, y, z| 1.0 + x + 2.0 * y + 3.0 * z);
        let enzo = shared_path("data/enzo_tiny_cosmology_DD0018/DD0018").map(|src| {
            let to = dir.path().join("DD0018");
            copy_dir(&src, &to);
            to.join("DD0018")
        });
        Fixture { dir, u, enzo }
    }
    fn p(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }
    fn s(&self, name: &str) -> String {
        self.p(name).display().to_string()
    }
}

/// Bytes of every file under `dir` (recursively), by path.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() && !p.is_symlink() {
                stack.push(p);
            } else if p.is_file() {
                out.push((p.clone(), std::fs::read(&p).unwrap()));
            } else {
                out.push((p, Vec::new()));
            }
        }
    }
    out.sort();
    out
}

/// Run a bad input on `ranks` (0: one process, no mpirun) and check every promise.
fn refused(fx: &Fixture, ranks: usize, args: &[&str], env: &[(&str, &str)], needle: &str) {
    let before = snapshot(fx.dir.path());
    let mut cmd = brickcast_cmd(ranks, args);
    for (k, v) in env {
        cmd.env(k, v);
    }
    let what = format!("-np {ranks} {args:?}");
    let run = run_bounded(cmd, 60.0);
    assert!(run.failed_cleanly(), "{what}: exit {:?}: {}", run.code, run.stderr);
    assert!(!run.stderr.contains("panicked"), "{what} panicked: {}", run.stderr);
    assert!(run.stderr.contains(needle), "{what}: the message should say '{needle}', got: {}", run.stderr);
    let errors: Vec<&str> = run.stderr.lines().filter(|l| l.starts_with("error")).collect();
    assert!(!errors.is_empty(), "{what}: no error line: {}", run.stderr);
    for e in &errors {
        assert!(e.contains(needle), "{what}: an error line without the reason: {e}");
    }
    // One line, also under MPI: a bad input is every rank's, rank 0 reports
    // it and the others are stopped without a second message.
    assert_eq!(errors.len(), 1, "{what}: one error line, got {errors:?}");
    if ranks > 1 {
        assert!(errors[0].starts_with(&format!("error on rank 0 of {ranks}")), "{what}: {errors:?}");
        assert!(!run.stderr.contains("stopped by SIGTERM"), "{what}: {}", run.stderr);
    }
    assert!(snapshot(fx.dir.path()) == before, "{what}: a file was created, changed or removed");
}

fn r(fx: &Fixture, args: &[&str], needle: &str) {
    refused(fx, 0, args, &[], needle)
}

#[test]
fn outputs_never_replace_inputs_or_each_other() {
    let fx = Fixture::new();
    let u = fx.u.display().to_string();
    std::fs::write(fx.p("old.png"), b"earlier output").unwrap();
    // Row 1: an input as the output, by name, by --raw, by hard link; under MPI too.
    r(&fx, &["render", &u, "-o", &u], "output path is an input file");
    r(&fx, &["render", &u, "--raw", &u], "output path is an input file");
    r(&fx, &["project", &u, "-o", &u], "output path is an input file");
    std::fs::hard_link(&fx.u, fx.p("alias.png")).unwrap();
    r(&fx, &["render", &u, "-o", &fx.s("alias.png")], "output path is an input file");
    let dotted = format!("{}/./u.h5", fx.dir.path().display());
    r(&fx, &["render", &u, "-o", &dotted], "output path is an input file");
    refused(&fx, 2, &["render", &u, "-o", &u], &[], "output path is an input file");
    if let Some(e) = &fx.enzo {
        let es = e.display().to_string();
        for f in ["DD0018", "DD0018.cpu0001", "DD0018.hierarchy"] {
            let out = e.parent().unwrap().join(f).display().to_string();
            r(&fx, &["render", &es, "-o", &out], "output path is an input file");
            r(&fx, &["render", &es, "--raw", &out], "output path is an input file");
        }
        let out = e.parent().unwrap().join("DD0018.cpu0000").display().to_string();
        refused(&fx, 2, &["render", &es, "-o", &out], &[], "output path is an input file");
    }
    // A transfer-function table is an input too.
    let table = fx.p("tf.json");
    std::fs::write(
        &table,
        r#"{"x_bounds": [0, 1], "tables": {"red": [0, 1], "green": [0, 1], "blue": [0, 1], "alpha": [0, 1]}}"#,
    )
    .unwrap();
    let spec = format!("table file={}", table.display());
    r(&fx, &["render", &u, "--tf", &spec, "--raw", &table.display().to_string()], "output path is an input file");
    // Row 2: the same file twice.
    r(&fx, &["render", &u, "-o", &fx.s("same.png"), "--raw", &fx.s("same.png")], "is also the output of -o");
    // Row 3: a bad second output is found before anything is written.
    r(&fx, &["render", &u, "-o", &fx.s("old.png"), "--raw", &fx.s("nosuchdir/r.npy")], "does not exist");
    // Row 15: the format follows the name.
    r(&fx, &["render", &u, "-o", &fx.s("out.jpg")], "must end in .png");
    r(&fx, &["render", &u, "--raw", &fx.s("out.png")], "must end in .npy");
    std::fs::create_dir(fx.p("adir.png")).unwrap();
    r(&fx, &["render", &u, "-o", &fx.s("adir.png")], "exists and is not a regular file");
}

#[test]
fn absurd_sizes_are_refused_before_allocation() {
    let fx = Fixture::new();
    let u = fx.u.display().to_string();
    let o = fx.s("o.png");
    // Row 5.
    r(&fx, &["render", &u, "-o", &o, "--resolution", "100000x100000"], "above the limit");
    r(&fx, &["render", &u, "-o", &o, "--resolution", "100000x100000"], "ranks");
    refused(&fx, 2, &["render", &u, "-o", &o, "--resolution", "100000x100000"], &[], "above the limit");
    r(&fx, &["render", &u, "-o", &o, "--resolution", "1000000000"], "at most 1048576");
    let lim = [("BRICKCAST_MEMORY_LIMIT", "2G")];
    refused(&fx, 0, &["render", &u, "-o", &o, "--resolution", "20000x20000"], &lim, "above the limit of 2.15 GB");
    refused(&fx, 0, &["render", &u, "-o", &o, "--resolution", "20000x20000"], &lim, "ranks, or a smaller --resolution");
    // Untiled, rank 0 holds a projection's image (tiled, it holds one tile).
    let untiled = ["project", &u, "-o", &o, "--resolution", "20000x20000", "--tile-size", "20000"];
    refused(&fx, 0, &untiled, &lim, "above the limit of 2.15 GB");
    // Rows 6 and 7.
    r(&fx, &["render", &u, "-o", &o, "--tf", "nbins 1000000000"], "from 2 to 1048576");
    refused(&fx, 2, &["render", &u, "-o", &o, "--tf", "nbins 1000000000"], &[], "from 2 to 1048576");
    r(
        &fx,
        &["render", &u, "-o", &o, "--samples-per-cell", "1000000000"],
        "--samples-per-cell 1000000000: must be from 1 to 1000",
    );
    r(
        &fx,
        &["render", &u, "-o", &o, "--tf", "layers n=1000000000"],
        "n=1000000000 in 'layers n=1000000000' must be a whole number from 1 to 4096",
    );
    // Row 4: declarations that do not match the data, found from metadata.
    let huge = fx.p("huge.h5");
    write_grid_file(&huge, [4, 4, 4], &[(0, [0.0; 3], [1.0; 3], [4, 4, 4], vec![1.0; 64])]);
    {
        let f = hdf5::File::open_rw(&huge).unwrap();
        let g = f.group("grids/grid_0000").unwrap();
        g.attr("dimensions").unwrap().write(&[100000i64, 100000, 100000]).unwrap();
        f.attr("domain_dimensions").unwrap().write(&[100000i64, 100000, 100000]).unwrap();
    }
    r(&fx, &["render", &huge.display().to_string(), "-o", &o], "has shape [4, 4, 4], but dimensions declare");
    let nods = fx.p("nodataset.h5");
    write_grid_file(&nods, [4, 4, 4], &[(0, [0.0; 3], [1.0; 3], [4, 4, 4], vec![1.0; 64])]);
    {
        let f = hdf5::File::open_rw(&nods).unwrap();
        f.unlink("grids/grid_0000/density").unwrap();
    }
    r(&fx, &["info", &nods.display().to_string()], "grid grid_0000: no dataset 'density'");
    // A real 100000^3 dataset (chunked, never written: a tiny file).
    let sparse = fx.p("sparse.h5");
    {
        brickcast::data::h5util::disable_file_locking();
        let f = hdf5::File::create(&sparse).unwrap();
        f.new_dataset::<f32>().chunk((64, 64, 64)).shape((100000, 100000, 100000)).create("big").unwrap();
    }
    assert!(std::fs::metadata(&sparse).unwrap().len() < 1 << 20);
    let spec = format!("{}:/big", sparse.display());
    // 10^15 cells in one grid: beyond what a grid can plausibly hold (2^40).
    r(&fx, &["render", &spec, "-o", &o], "above the 1099511627776 a grid can plausibly hold");
    // 10^12 cells: plausible, refused by the memory estimate.
    let real = fx.p("real.h5");
    {
        let f = hdf5::File::create(&real).unwrap();
        f.new_dataset::<f32>().chunk((64, 64, 64)).shape((10000, 10000, 10000)).create("big").unwrap();
    }
    let spec = format!("{}:/big", real.display());
    r(&fx, &["render", &spec, "-o", &o], "above the limit");
    r(&fx, &["project", &spec, "-o", &o], "above the limit");
}

#[test]
fn numeric_flags_reject_nonsense() {
    let fx = Fixture::new();
    let u = fx.u.display().to_string();
    let o = fx.s("o.png");
    let cases: &[(&[&str], &str)] = &[
        (&["--width", "inf"], "--width 'inf': inf is not a finite number"),
        (&["--width", "nan"], "is not a finite number"),
        (&["--width=-1"], "--width -1,-1: must be positive"),
        (&["--width", "0,1"], "must be positive"),
        (&["--depth", "0"], "--depth 0: must be a finite positive length"),
        (&["--depth", "inf"], "must be a finite positive length"),
        (&["--center", "nan,0,0"], "--center 'nan,0,0': expected three finite numbers"),
        (&["--normal", "0,0,0"], "--normal 0,0,0: must be a non-zero finite vector"),
        (&["--north", "0,0,0"], "--north 0,0,0: must be a non-zero finite vector"),
        (&["--north", "1,1,1"], "is parallel to --normal"),
        (&["--bounds=-inf,0"], "--bounds '-inf,0': -inf is not a finite number"),
        (&["--bounds=-4"], "--bounds '-4': expected LO,HI"),
        (&["--bounds=2,1"], "LO must be below HI"),
        (&["--linear", "--bounds=-1e308,1e308"], "HI - LO overflows"),
        (&["--sigma-clip", "nan"], "--sigma-clip NaN: must be a finite positive number"),
        (&["--sigma-clip=-1"], "must be a finite positive number"),
        (&["--samples-per-cell", "0"], "--samples-per-cell 0: must be from 1 to 1000"),
        (&["--tile-size", "0"], "--tile-size 0: must be from 1"),
        (&["--threads", "0"], "--threads 0: must be from 1"),
        (&["--brick-size", "0"], "--brick-size 0: must be from 1 to 1024"),
        (&["--resolution", "0x5"], "must be at least 1x1"),
        (&["--format", "nosuch"], "unknown format 'nosuch'"),
        (&["--io", "bogus"], "--io 'bogus': expected independent or collective"),
        (&["--tf", "planck T_bounds=1,7"], "at log10 T = 1 no filter receives any black-body light"),
        (&["--tf", "planck filters=R/V/X"], "filters=R/V/X: expected three of U, B, V, R, I"),
        (&["--tf", "projection Q=density"], "--tf projection: unknown key 'Q' (R, G, B)"),
        (&["--light", "--light-dir", "0,0,0"], "--light-dir 0,0,0: must be a non-zero vector"),
    ];
    for (extra, needle) in cases {
        r(&fx, &[&["render", &u, "-o", &o][..], extra].concat(), needle);
    }
    refused(&fx, 2, &["render", &u, "-o", &o, "--north", "0,0,0"], &[], "must be a non-zero finite vector");
    // The kernel switch is checked like a flag, not taken as `auto`.
    let needle = "BRICKCAST_SIMD 'avx3': expected auto, portable, avx2, avx512 or neon (or unset)";
    refused(&fx, 0, &["render", &u, "-o", &o], &[("BRICKCAST_SIMD", "avx3")], needle);
    refused(&fx, 2, &["render", &u, "-o", &o], &[("BRICKCAST_SIMD", "avx3")], needle);
    refused(&fx, 0, &["project", &u, "-o", &o], &[("BRICKCAST_SIMD", "AVX2")], "BRICKCAST_SIMD 'AVX2'");
    // A path this CPU lacks is refused, never quietly replaced.
    refused(
        &fx,
        0,
        &["render", &u, "-o", &o],
        &[("BRICKCAST_SIMD", "neon")],
        "BRICKCAST_SIMD 'neon': brickcast has no NEON kernels yet",
    );
    let avx512 = cfg!(target_arch = "x86_64") && brickcast::raycast::SimdChoice::Avx512.available().is_ok();
    if !avx512 {
        refused(
            &fx,
            2,
            &["render", &u, "-o", &o],
            &[("BRICKCAST_SIMD", "avx512")],
            "BRICKCAST_SIMD 'avx512': this CPU lacks",
        );
    }
    // Collective reads need HDF5 hyperslabs and the whole MPI world.
    let needle = "--io collective: dataset 'demo' is not read through HDF5 hyperslabs; use --io independent";
    r(&fx, &["render", "demo", "-o", &o, "--io", "collective"], needle);
    let frames = fx.s("f_%03d.png");
    let args = ["movie", &u, "--frames", "2", "--frame-groups", "2", "--io", "collective", "-o", &frames, "--no-mp4"];
    refused(&fx, 2, &args, &[], "--io collective needs the MPI world, and --frame-groups splits it");
}

/// A command line or scene file the parser refuses, before MPI starts: the
/// same one line (`error: ...`) and exit status 2 in one process and under
/// MPI, where rank 0 alone prints it and every rank stops; nothing written.
fn refused_by_the_parser(fx: &Fixture, args: &[&str], needle: &str) {
    let before = snapshot(fx.dir.path());
    let mut lines = Vec::new();
    for ranks in [0, 2, 3] {
        let what = format!("-np {ranks} {args:?}");
        let run = run_bounded(brickcast_cmd(ranks, args), 60.0);
        assert_eq!(run.code, Some(2), "{what}: exit {:?}: {}", run.code, run.stderr);
        assert!(!run.stderr.contains("panicked"), "{what} panicked: {}", run.stderr);
        assert!(!run.stderr.contains("stopped by SIGTERM"), "{what}: {}", run.stderr);
        let errors: Vec<&str> = run.stderr.lines().filter(|l| l.starts_with("error")).collect();
        assert_eq!(errors.len(), 1, "{what}: one error line, also under MPI; got {errors:?}");
        assert!(errors[0].contains(needle), "{what}: the message should say '{needle}', got: {}", errors[0]);
        lines.push(errors[0].to_string());
    }
    assert!(lines.iter().all(|l| *l == lines[0]), "{args:?}: the line differs under MPI: {lines:?}");
    assert!(snapshot(fx.dir.path()) == before, "{args:?}: a file was created, changed or removed");
}

#[test]
fn errors_the_parser_finds_print_once_under_mpi() {
    // A bad --io value is a flag value clap refuses (with the settings'
    // message), found on every rank before MPI starts: rank 0 alone says so.
    let fx = Fixture::new();
    let scene = fx.p("bad.toml");
    std::fs::write(&scene, "[camera]\nbogus = 1\n").unwrap();
    let (u, o, sc) = (fx.u.display().to_string(), fx.s("o.png"), scene.display().to_string());
    let cases: &[(&[&str], &str)] = &[
        (&["--io", "bogus"], "error: invalid setting: --io 'bogus': expected independent or collective"),
        (&["--lens", "bogus"], "error: invalid value 'bogus' for '--lens <LENS>'"),
        (&["--no-such-flag"], "error: unexpected argument '--no-such-flag' found"),
        (&["--scene", &sc], "line 2: unknown key 'camera.bogus'"),
    ];
    for (extra, needle) in cases {
        refused_by_the_parser(&fx, &[&["render", &u, "-o", &o][..], extra].concat(), needle);
    }
}

#[test]
fn transfer_function_specs_name_the_bad_key() {
    let fx = Fixture::new();
    let u = fx.u.display().to_string();
    let o = fx.s("o.png");
    let cases: &[(&str, &str)] = &[
        (
            "gaussian x=NaN w=0.1 rgba=1/1/1/1",
            "--tf: x=NaN in 'gaussian x=NaN w=0.1 rgba=1/1/1/1' must be a finite number",
        ),
        ("gaussian x=0.5 w=-1 rgba=1/1/1/1", "--tf: w=-1 in 'gaussian x=0.5 w=-1 rgba=1/1/1/1' must be positive"),
        ("gaussian x=0.5 w=0.1 rgba=1/1/inf/1", "must be a finite number"),
        ("gaussian x=0.5 w=0.1 rgba=1/1/1/-2", "must not be negative"),
        ("layers n=4 n=5 bogus=3", "--tf: key 'n' given twice in 'layers n=4 n=5 bogus=3'"),
        ("layers n=4 bogus=3", "--tf: unknown key 'bogus' for layers"),
        ("layers n=2.5", "must be a whole number from 1 to 4096"),
        ("layers n=4 alpha=1/2", "alpha has 2 values for n=4"),
        ("step lo=1 hi=0 rgba=1/1/1/1", "--tf: lo=1 must be below hi=0"),
        ("nbins 16; nbins 32; layers n=2", "nbins given twice"),
        ("blob x=1", "unknown operation 'blob'"),
        ("layers n=4 cmap=nocolour", "unknown colormap"),
    ];
    for (spec, needle) in cases {
        r(&fx, &["render", &u, "-o", &o, "--tf", spec], needle);
    }
    let table = fx.p("big.json");
    std::fs::write(
        &table,
        r#"{"x_bounds": [0, 1], "tables": {"red": [0, 1e308], "green": [0, 1], "blue": [0, 1], "alpha": [0, -1e308]}}"#,
    )
    .unwrap();
    r(&fx, &["render", &u, "-o", &o, "--tf", &format!("table file={}", table.display())], "beyond the supported range");
    // Row 16: the transfer function is checked before the dataset is even opened.
    r(&fx, &["render", &fx.s("missing.h5"), "-o", &o, "--tf", "layers n=4 bogus=1"], "unknown key 'bogus'");
}

#[test]
fn bad_files_and_declarations_name_the_file_and_grid() {
    let fx = Fixture::new();
    let o = fx.s("o.png");
    let grid = || vec![(0i64, [0.0; 3], [1.0; 3], [4usize, 4, 4], vec![1.0; 64])];
    // Row 13: edges with two values or a string, num_grids, a grid outside the domain.
    let two = fx.p("two.h5");
    write_grid_file(&two, [4, 4, 4], &grid());
    {
        let f = hdf5::File::open_rw(&two).unwrap();
        f.delete_attr("domain_left_edge").unwrap();
        f.new_attr::<f64>().shape(2).create("domain_left_edge").unwrap().write(&[0.0, 0.0]).unwrap();
    }
    r(
        &fx,
        &["render", &two.display().to_string(), "-o", &o],
        "attribute domain_left_edge must hold three finite numbers",
    );
    let s = fx.p("string.h5");
    write_grid_file(&s, [4, 4, 4], &grid());
    {
        let f = hdf5::File::open_rw(&s).unwrap();
        let g = f.group("grids/grid_0000").unwrap();
        g.delete_attr("left_edge").unwrap();
        let v: hdf5::types::VarLenUnicode = "0 0 0".parse().unwrap();
        g.new_attr::<hdf5::types::VarLenUnicode>().create("left_edge").unwrap().write_scalar(&v).unwrap();
    }
    r(
        &fx,
        &["render", &s.display().to_string(), "-o", &o],
        "grid grid_0000: attribute left_edge missing or not three finite numbers",
    );
    let n = fx.p("numgrids.h5");
    write_grid_file(&n, [4, 4, 4], &grid());
    {
        let f = hdf5::File::open_rw(&n).unwrap();
        f.attr("num_grids").unwrap().write_scalar(&3i64).unwrap();
    }
    r(&fx, &["render", &n.display().to_string(), "-o", &o], "num_grids says 3 grids, but /grids holds 1");
    let out = fx.p("outside.h5");
    let mut gs = grid();
    gs.push((1, [0.75, 0.75, 0.75], [1.25, 1.25, 1.25], [4, 4, 4], vec![2.0; 64]));
    write_grid_file(&out, [4, 4, 4], &gs);
    r(
        &fx,
        &["render", &out.display().to_string(), "-o", &o],
        "grid grid_0001: edges [0.75, 0.75, 0.75]..[1.25, 1.25, 1.25] lie outside the domain",
    );
    // Row 10: data near the float64 limit give no usable linear range.
    let ext = fx.p("extreme.h5");
    uniform_file(&ext, 4, &|x, _, _| if x < 0.5 { -1.7e308 } else { 1.7e308 });
    r(&fx, &["render", &ext.display().to_string(), "--linear", "-o", &o], "overflows");
    // Row 15: a directory, a symlink loop, a non-text Enzo parameter file.
    r(&fx, &["render", &fx.dir.path().display().to_string(), "-o", &o], "is a directory");
    std::os::unix::fs::symlink(fx.p("loop1"), fx.p("loop2")).unwrap();
    std::os::unix::fs::symlink(fx.p("loop2"), fx.p("loop1")).unwrap();
    r(&fx, &["render", &fx.s("loop1"), "-o", &o], "Too many levels of symbolic links");
    r(&fx, &["render", &fx.u.display().to_string(), "--format", "enzo", "-o", &o], "not an Enzo parameter file");
    let Some(e) = &fx.enzo else { return };
    let es = e.display().to_string();
    let h = e.parent().unwrap().join("DD0018.hierarchy");
    let text = std::fs::read_to_string(&h).unwrap();
    // Row 8: the text hierarchy cut halfway.
    std::fs::write(&h, &text[..text.len() / 2]).unwrap();
    r(&fx, &["render", &es, "-o", &o], "the hierarchy ends early: it describes");
    refused(&fx, 2, &["render", &es, "-o", &o], &[], "the hierarchy ends early");
    // Row 13 for Enzo: a grid moved outside the domain.
    let moved = text.replacen("GridLeftEdge      = 0 0.25 0.90625", "GridLeftEdge      = 0 0.25 1.90625", 1).replacen(
        "GridRightEdge     = 0.0625 0.28125 1 ",
        "GridRightEdge     = 0.0625 0.28125 2 ",
        1,
    );
    assert_ne!(moved, text);
    std::fs::write(&h, &moved).unwrap();
    r(&fx, &["render", &es, "-o", &o], "lie outside the domain");
    std::fs::write(&h, &text).unwrap();
    // Row 16: outputs are checked before any data is read: a missing .cpu
    // file is not reached when the output directory is wrong.
    std::fs::remove_file(e.parent().unwrap().join("DD0018.cpu0001")).unwrap();
    r(&fx, &["render", &es, "-o", &fx.s("nosuchdir/x.png")], "does not exist");
}

#[test]
fn dataset_names_may_hold_colons() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("c.h5");
    {
        brickcast::data::h5util::disable_file_locking();
        let h = hdf5::File::create(&f).unwrap();
        let a = ndarray::Array3::<f64>::from_shape_fn((4, 4, 4), |(k, j, i)| 1.0 + (i + 2 * j + 3 * k) as f64);
        h.new_dataset_builder().with_data(&a).create("a:b").unwrap();
    }
    let spec = format!("{}:/a:b", f.display());
    let out = dir.path().join("c.npy");
    let run =
        run_bounded(brickcast_cmd(0, &["render", &spec, "--raw", out.to_str().unwrap(), "--resolution", "8"]), 60.0);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let (shape, v) = read_npy(&out);
    assert_eq!(shape, vec![8, 8, 4]);
    assert!(v.iter().any(|&x| x > 0.0));
}

#[test]
fn non_finite_data_is_empty_in_renders_and_left_out_of_projections() {
    let dir = tempfile::tempdir().unwrap();
    // Half the cube NaN, a plane of infinities; the rest a smooth positive field.
    let f = dir.path().join("nan.h5");
    let field = |x: f64, y: f64, z: f64| {
        if x < 0.5 {
            f64::NAN
        } else if z > 0.9 {
            f64::INFINITY
        } else {
            1.0 + y + z
        }
    };
    uniform_file(&f, 16, &field);
    let raw = dir.path().join("r.npy");
    let args = [
        "render",
        f.to_str().unwrap(),
        "--raw",
        raw.to_str().unwrap(),
        "--resolution",
        "24",
        "--normal",
        "0,0,1",
        "--north",
        "0,1,0",
        "--linear",
    ];
    let run = run_bounded(brickcast_cmd(0, &args), 60.0);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    assert!(
        run.stderr.contains("non-finite cell values (NaN or infinite): they are rendered as empty"),
        "{}",
        run.stderr
    );
    let (shape, img) = read_npy(&raw);
    assert!(img.iter().all(|v| v.is_finite()), "no NaN reaches the image");
    // Looking down z with x to the right: the NaN half (x < 0.5) is dark,
    // the finite half is lit.
    let (h, w) = (shape[0], shape[1]);
    let px = |r: usize, c: usize, ch: usize| img[(r * w + c) * 4 + ch];
    let left: f64 = (0..h).map(|r| px(r, w / 4, 0) + px(r, w / 4, 1) + px(r, w / 4, 2)).sum();
    let right: f64 = (0..h).map(|r| px(r, 3 * w / 4, 0) + px(r, 3 * w / 4, 1) + px(r, 3 * w / 4, 2)).sum();
    let (dark, lit) = if left == 0.0 { (left, right) } else { (right, left) };
    assert!(lit > 0.0 && dark == 0.0, "NaN cells must render as empty: left {left}, right {right}");
    // Projections: NaN and infinite cells contribute nothing; an all-NaN field projects to zero.
    let all = dir.path().join("allnan.h5");
    uniform_file(&all, 8, &|_, _, _| f64::NAN);
    let praw = dir.path().join("p.npy");
    let run = run_bounded(
        brickcast_cmd(0, &["project", all.to_str().unwrap(), "--raw", praw.to_str().unwrap(), "--resolution", "16"]),
        60.0,
    );
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    assert!(run.stderr.contains("512 non-finite cell values"), "{}", run.stderr);
    assert!(read_npy(&praw).1.iter().all(|&v| v == 0.0), "all-NaN projects to zero");
    let run = run_bounded(
        brickcast_cmd(
            0,
            &[
                "project",
                f.to_str().unwrap(),
                "--raw",
                praw.to_str().unwrap(),
                "--resolution",
                "16",
                "--normal",
                "0,0,1",
                "--north",
                "0,1,0",
            ],
        ),
        60.0,
    );
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let (pshape, p) = read_npy(&praw);
    assert!(p.iter().all(|v| v.is_finite()));
    // Right half: the integral over z < 0.9 of 1 + y + z only (the infinite slab is left out).
    let pw = pshape[1];
    let (a, b) = (p[8 * pw + 3], p[8 * pw + 12]);
    let (nan_side, lit) = if a == 0.0 { (a, b) } else { (b, a) };
    let y = 8.5 / 16.0;
    let want: f64 = (0..16).map(|k| (k as f64 + 0.5) / 16.0).filter(|z| *z < 0.9).map(|z| (1.0 + y + z) / 16.0).sum();
    assert!((lit - want).abs() < 0.1 * want, "projection {lit}, expected about {want}");
    assert_eq!(nan_side, 0.0, "the NaN half projects to zero");
}

#[test]
fn non_regular_files_odd_output_names_and_runaway_flags_are_refused_early() {
    let fx = Fixture::new();
    let u = fx.u.display().to_string();
    let o = fx.s("o.png");
    // FIFOs and devices would block or read forever.
    let fifo = fx.p("fifo.h5");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo on a path in the test's own directory.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    r(&fx, &["info", &fifo.display().to_string()], "not a regular file (a FIFO, socket or device)");
    let spec = format!("table file={}", fifo.display());
    r(&fx, &["render", &u, "-o", &o, "--tf", &spec], "transfer-function table: not a regular file");
    r(
        &fx,
        &["render", &u, "-o", &o, "--tf", "table file=/dev/zero"],
        "/dev/zero: transfer-function table: not a regular file",
    );
    // Thread counts are bounded before any pool is built.
    r(&fx, &["render", &u, "-o", &o, "--threads", "100000"], "--threads 100000: must be from 1 to 4096");
    r(&fx, &["render", &u, "-o", &o, "--threads", "4294967295"], "must be from 1 to 4096");
    // Output names the file system refuses are found before any data is read.
    std::fs::create_dir(fx.p("outd")).unwrap();
    r(&fx, &["render", &u, "-o", &format!("{}/x.png/", fx.s("outd"))], "names a directory (trailing '/')");
    let long = fx.p(&format!("{}.png", "a".repeat(300))).display().to_string();
    r(&fx, &["render", &u, "-o", &long], "cannot write beside it: File name too long");
    if std::path::Path::new("/sys/kernel").is_dir() {
        r(&fx, &["render", &u, "-o", "/sys/kernel/x.png"], "cannot write beside it");
    }
    // Negative table values (emission or absorption) are refused like negative rgba.
    let neg = fx.p("neg.json");
    std::fs::write(
        &neg,
        r#"{"x_bounds": [0, 10], "tables": {"red": [0, 1], "green": [0, 1], "blue": [0, 1], "alpha": [0, -5]}}"#,
    )
    .unwrap();
    r(
        &fx,
        &["render", &u, "-o", &o, "--tf", &format!("table file={}", neg.display())],
        "table 'alpha' holds -5e0: emission and absorption must not be negative",
    );
    // Levels beyond any real hierarchy (2^32 + 2 used to wrap to 2).
    let deep = fx.p("deep.h5");
    write_grid_file(&deep, [4, 4, 4], &[(0, [0.0; 3], [1.0; 3], [4, 4, 4], vec![1.0; 64])]);
    {
        let f = hdf5::File::open_rw(&deep).unwrap();
        f.group("grids/grid_0000").unwrap().attr("level").unwrap().write_scalar(&4294967298i64).unwrap();
    }
    r(&fx, &["render", &deep.display().to_string(), "-o", &o], "grid grid_0000: level 4294967298 is outside 0..=30");
    let Some(e) = &fx.enzo else { return };
    let es = e.display().to_string();
    let (pf, h) = (e.clone(), e.parent().unwrap().join("DD0018.hierarchy"));
    let (ptext, htext) = (std::fs::read_to_string(&pf).unwrap(), std::fs::read_to_string(&h).unwrap());
    // A NaN grid edge, and a domain that the root grids do not tile.
    std::fs::write(&h, htext.replacen("GridLeftEdge      = 0 0 0 ", "GridLeftEdge      = nan 0 0 ", 1)).unwrap();
    r(&fx, &["render", &es, "-o", &o], "GridLeftEdge missing or not three finite numbers");
    std::fs::write(&h, &htext).unwrap();
    let domain = ptext.lines().find(|l| l.starts_with("DomainRightEdge")).unwrap().to_string();
    std::fs::write(&pf, ptext.replacen(&domain, "DomainRightEdge        = 2 2 2", 1)).unwrap();
    r(&fx, &["render", &es, "-o", &o], "the level-0 grids hold");
    std::fs::write(&pf, &ptext).unwrap();
}

#[test]
fn projections_count_values_beyond_float32_as_left_out() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("big.h5");
    uniform_file(&f, 8, &|x, _, _| if x < 0.5 { 1e39 } else { 1.0 });
    let raw = dir.path().join("p.npy");
    let run = run_bounded(
        brickcast_cmd(0, &["project", f.to_str().unwrap(), "--raw", raw.to_str().unwrap(), "--resolution", "8"]),
        60.0,
    );
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    assert!(run.stderr.contains("256 non-finite cell values (NaN, infinite or beyond float32)"), "{}", run.stderr);
}

#[test]
fn headers_that_contradict_their_blocks_are_refused() {
    let fx = Fixture::new();
    let o = fx.s("o.png");
    let u = fx.u.display().to_string();
    // Overrides that do not fit the input.
    r(&fx, &["render", &fx.s("missing.h5"), "--format", "demo", "-o", &o], "--format demo takes the dataset 'demo'");
    let one = format!("{u}:/grids/grid_0000/density");
    r(&fx, &["render", &one, "--format", "grids", "-o", &o], "only --format plain reads FILE:/dataset");
    // A grid-patch file of another version.
    let v9 = fx.p("v9.h5");
    write_grid_file(&v9, [4, 4, 4], &[(0, [0.0; 3], [1.0; 3], [4, 4, 4], vec![1.0; 64])]);
    {
        let f = hdf5::File::open_rw(&v9).unwrap();
        f.delete_attr("format").unwrap();
        let t: hdf5::types::VarLenUnicode = "ytpeer-grids-v9".parse().unwrap();
        f.new_attr::<hdf5::types::VarLenUnicode>().create("format").unwrap().write_scalar(&t).unwrap();
    }
    r(&fx, &["render", &v9.display().to_string(), "-o", &o], "format 'ytpeer-grids-v9' is not supported");
    let set = |src: &std::path::Path, name: &str, attr: &str, v: &[i64]| -> String {
        let dst = fx.p(name);
        std::fs::copy(src, &dst).unwrap();
        let mut p = std::fs::metadata(&dst).unwrap().permissions();
        #[allow(clippy::permissions_set_readonly_false)]
        p.set_readonly(false);
        std::fs::set_permissions(&dst, p).unwrap();
        let f = hdf5::File::open_rw(&dst).unwrap();
        let shape = f.attr(attr).unwrap().shape();
        f.delete_attr(attr).unwrap();
        f.new_attr::<i64>().shape(shape).create(attr).unwrap().write_raw(v).unwrap();
        dst.display().to_string()
    };
    if let Some(a) = shared_path("data/athenapp_blast3d_amr_mb16/Blast.out2.00000.athdf") {
        let x = set(&a, "a1.athdf", "RootGridSize", &[50, 64, 64]);
        r(&fx, &["info", &x, "--no-extrema"], "is not a multiple of MeshBlockSize");
        let x = set(&a, "a2.athdf", "RootGridSize", &[128, 64, 64]);
        r(&fx, &["info", &x, "--no-extrema"], "MeshBlocks cover");
        let x = set(&a, "a3.athdf", "NumMeshBlocks", &[5000]);
        r(&fx, &["info", &x, "--no-extrema"], "NumMeshBlocks says 5000");
        let x = set(&a, "a4.athdf", "MaxLevel", &[-3]);
        r(&fx, &["info", &x, "--no-extrema"], "MaxLevel -3");
    }
    if let Some(c) = shared_path("data/chombo_explosion3d_amr/explosion.000000.3d.hdf5") {
        let x = set(&c, "c0.hdf5", "num_levels", &[0]);
        r(&fx, &["info", &x, "--no-extrema"], "num_levels 0 is outside 1..=30");
    }
}

#[test]
fn log_scaling_of_a_signed_field_warns() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("signed.h5");
    uniform_file(&f, 8, &|x, _, _| x - 0.5);
    let out = dir.path().join("s.npy");
    let args =
        ["render", f.to_str().unwrap(), "--log", "--bounds=-3,0", "--raw", out.to_str().unwrap(), "--resolution", "8"];
    let run = run_bounded(brickcast_cmd(0, &args), 60.0);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    assert!(run.stderr.contains("--log on field 'density' whose minimum is -4.375e-1"), "{}", run.stderr);
    let run = run_bounded(
        brickcast_cmd(
            0,
            &["render", f.to_str().unwrap(), "--linear", "--raw", out.to_str().unwrap(), "--resolution", "8"],
        ),
        60.0,
    );
    assert!(!run.stderr.contains("--log on field"), "{}", run.stderr);
}
