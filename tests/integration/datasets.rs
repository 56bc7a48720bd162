//! Real simulation outputs in `../shared/data`: structure against SOURCE.md,
//! finest-wins, distributed runs with rank-local reads, and bad inputs.

use crate::common::*;
use crate::distributed::mpirun;
use brickcast::amr::{Cells, Dataset, FieldSource, GridMeta, IBox};
use brickcast::kdtree::{self, KdTree};
use brickcast::volume::{Contents, Scaling, Volume, VolumeOptions};
use glam::DVec3;
use std::process::Command;

struct Expect {
    path: &'static str,
    grids_per_level: &'static [usize],
    root: [i64; 3],
    domain: ([f64; 3], [f64; 3]),
    fields: &'static [&'static str],
    density: &'static str,
    range: (f64, f64),
}

const DATASETS: &[Expect] = &[
    Expect {
        path: "data/enzo_tiny_cosmology_DD0018/DD0018/DD0018",
        grids_per_level: &[2, 63, 28, 15, 3],
        root: [32; 3],
        domain: ([0.0; 3], [1.0; 3]),
        fields: &[
            "Density",
            "Dark_Matter_Density",
            "Metal_Density",
            "Temperature",
            "TotalEnergy",
            "x-velocity",
            "y-velocity",
            "z-velocity",
        ],
        density: "Density",
        range: (0.0, 0.0), // checked against the file below
    },
    Expect {
        path: "data/enzo_collapse3spheres_amr/DD0000/DD0000",
        grids_per_level: &[1, 9, 31, 71],
        root: [16; 3],
        domain: ([0.0; 3], [1.0; 3]),
        fields: &["Density", "GasEnergy", "Temperature", "TotalEnergy", "x-velocity", "y-velocity", "z-velocity"],
        density: "Density",
        range: (1.0, 150.0), // background 1, spheres 100, 150, 60
    },
    Expect {
        path: "data/enzo_collapse3spheres_amr/DD0003/DD0003",
        grids_per_level: &[1, 13, 17, 27, 30],
        root: [16; 3],
        domain: ([0.0; 3], [1.0; 3]),
        fields: &["Density", "GasEnergy", "Temperature", "TotalEnergy", "x-velocity", "y-velocity", "z-velocity"],
        density: "Density",
        range: (0.0, 574.0),
    },
    Expect {
        path: "data/athenapp_blast3d_amr_mb16/Blast.out2.00001.athdf",
        grids_per_level: &[32, 224, 256],
        root: [64; 3],
        domain: ([-0.5; 3], [0.5; 3]),
        fields: &["rho", "press"],
        density: "rho",
        range: (0.324, 3.06),
    },
    Expect {
        path: "data/athenapp_blast3d_amr_mb16/Blast.out2.00000.athdf",
        grids_per_level: &[56, 56, 64],
        root: [64; 3],
        domain: ([-0.5; 3], [0.5; 3]),
        fields: &["rho", "press"],
        density: "rho",
        range: (1.0, 1.0),
    },
    Expect {
        path: "data/athenapp_blast3d_amr_mb8/Blast.out2.00001.athdf",
        grids_per_level: &[152, 424, 704],
        root: [48; 3],
        domain: ([-0.5; 3], [0.5; 3]),
        fields: &["rho", "press", "vel1", "vel2", "vel3"],
        density: "rho",
        range: (0.0, 0.0),
    },
    Expect {
        path: "data/flashx_sedov3d_amr/sedov3d_hdf5_plt_cnt_0001",
        grids_per_level: &[8, 64, 512, 512],
        root: [16; 3],
        domain: ([0.0; 3], [1.0; 3]),
        fields: &["dens", "pres", "temp", "velx", "vely", "velz"],
        density: "dens",
        range: (0.0129, 3.38),
    },
    Expect {
        path: "data/flashx_sedov3d_amr/sedov3d_hdf5_plt_cnt_0000",
        grids_per_level: &[8, 64, 64, 64],
        root: [16; 3],
        domain: ([0.0; 3], [1.0; 3]),
        fields: &["dens", "pres", "temp", "velx", "vely", "velz"],
        density: "dens",
        range: (1.0, 1.0),
    },
    Expect {
        path: "data/chombo_explosion3d_amr/explosion.000010.3d.hdf5",
        grids_per_level: &[8, 64, 187],
        root: [32; 3],
        domain: ([0.0; 3], [1.0; 3]),
        fields: &["density", "energy-density", "x-momentum", "y-momentum", "z-momentum"],
        density: "density",
        range: (0.577, 4.79),
    },
    Expect {
        path: "data/chombo_explosion3d_amr/explosion.000000.3d.hdf5",
        grids_per_level: &[8, 8, 64],
        root: [32; 3],
        domain: ([0.0; 3], [1.0; 3]),
        fields: &["density", "energy-density", "x-momentum", "y-momentum", "z-momentum"],
        density: "density",
        range: (1.4, 8.0),
    },
];

/// Min and max of a field over every stored value, read straight from the
/// file with `hdf5` (independent of the frontends).
fn raw_extrema(path: &std::path::Path, field: &str) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let mut take = |v: Vec<f64>| {
        for x in v {
            lo = lo.min(x);
            hi = hi.max(x);
        }
    };
    let name = path.to_string_lossy();
    if name.ends_with("DD0018") || name.contains("DD000") {
        let dir = path.parent().unwrap();
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.to_string_lossy().contains(".cpu") {
                let f = hdf5::File::open(&p).unwrap();
                for g in f.member_names().unwrap() {
                    if let Ok(ds) = f.dataset(&format!("{g}/{field}")) {
                        take(ds.read_raw::<f64>().unwrap());
                    }
                }
            }
        }
    } else {
        let f = hdf5::File::open(path).unwrap();
        if let Ok(ds) = f.dataset(field) {
            take(ds.read_raw::<f64>().unwrap()); // FLASH: includes parent blocks (restrictions)
        } else if f.dataset("Levels").is_ok() {
            let ds = f.dataset("hydro").or_else(|_| f.dataset("prim")).unwrap();
            let arr: ndarray::ArrayD<f64> = ds.read_dyn().unwrap();
            take(arr.index_axis(ndarray::Axis(0), 0).iter().copied().collect());
        }
    }
    (lo, hi)
}

#[test]
fn structure_matches_source_md() {
    for e in DATASETS {
        let Some(p) = shared_path(e.path) else { continue };
        let ds = brickcast::data::open(p.to_str().unwrap()).unwrap_or_else(|err| panic!("{}: {err}", e.path));
        let h = &ds.hierarchy;
        assert_eq!(h.grids_per_level(), e.grids_per_level, "{}: grids per level", e.path);
        assert_eq!(h.root_dims, e.root, "{}: root grid", e.path);
        assert_eq!((h.domain_left.to_array(), h.domain_right.to_array()), e.domain, "{}: domain", e.path);
        let mut got = h.fields.clone();
        let mut want: Vec<String> = e.fields.iter().map(|s| s.to_string()).collect();
        got.sort();
        want.sort();
        assert_eq!(got, want, "{}: fields", e.path);
        assert_eq!(h.fields[0], e.density, "{}: the density field comes first (the default)", e.path);
        let (lo, hi, _) = ds.field_extrema(e.density).unwrap();
        if e.range.1 > 0.0 {
            assert!((hi - e.range.1).abs() <= 5e-3 * e.range.1, "{}: max {hi} vs SOURCE.md {}", e.path, e.range.1);
        }
        if e.range.0 > 0.0 {
            assert!((lo - e.range.0).abs() <= 5e-3 * e.range.0, "{}: min {lo} vs SOURCE.md {}", e.path, e.range.0);
        }
        // The finest data lies within what the file holds, and for leaf-only
        // Athena++ it is exactly what the file holds.
        if !e.path.contains("chombo") {
            let (rlo, rhi) = raw_extrema(&p, e.density);
            assert!(lo >= rlo && hi <= rhi, "{}: finest extrema {lo}..{hi} outside the file's {rlo}..{rhi}", e.path);
            if e.path.contains("athena") {
                assert_eq!((lo, hi), (rlo, rhi), "{}: leaf-only data", e.path);
            }
        }
    }
}

/// A source that returns NaN for every covered cell (a cell a finer grid
/// overlaps): anything that lets a covered cell contribute turns NaN.
struct PoisonCovered {
    inner: Box<dyn FieldSource>,
    h: brickcast::amr::Hierarchy,
}

impl FieldSource for PoisonCovered {
    fn read_box_cells(&self, grid: &GridMeta, field: &str, cells: &IBox) -> brickcast::Result<Cells> {
        let mut v = self.inner.read_box(grid, field, cells)?;
        let l = grid.level;
        if l < self.h.max_level() {
            let r = self.h.ratio(l);
            let mut i = 0;
            for k in cells.lo[2]..cells.hi[2] {
                for j in cells.lo[1]..cells.hi[1] {
                    for x in cells.lo[0]..cells.hi[0] {
                        if self.h.grid_at(l + 1, [x * r, j * r, k * r]).is_some() {
                            v[i] = f64::NAN;
                        }
                        i += 1;
                    }
                }
            }
        }
        Ok(Cells::F64(v))
    }
    fn bytes_read(&self) -> u64 {
        self.inner.bytes_read()
    }
}

fn projection(ds: &Dataset, field: &str) -> Vec<[f64; 2]> {
    let cam = camera(DVec3::new(0.3, 1.0, 0.6), DVec3::Z, (1.2, 1.2), 1.2, 64, 64);
    let mut cam = cam;
    cam.center = Some(0.5 * (ds.hierarchy.domain_left + ds.hierarchy.domain_right));
    let lens = cam.resolve(&ds.hierarchy).unwrap();
    let tree = KdTree::build(&ds.hierarchy, kdtree::domain_fine(&ds.hierarchy), 32);
    let vol = Volume::build(
        ds,
        tree,
        VolumeOptions {
            field: field.into(),
            scaling: Scaling::Linear,
            ghost_zones: true,
            contents: Contents { vertices: true, cells: true, stats: true },
        },
    )
    .unwrap();
    assert!(vol.data.iter().all(|d| d.verts.iter().all(|v| v.is_finite())), "a covered cell reached a vertex value");
    brickcast::raycast::project(&vol, None, &lens, brickcast::camera::PixelRect::full(64, 64))
}

#[test]
fn finest_wins_covered_cells_never_contribute() {
    for (path, field) in [
        ("data/enzo_tiny_cosmology_DD0018/DD0018/DD0018", "Density"),
        ("data/flashx_sedov3d_amr/sedov3d_hdf5_plt_cnt_0001", "dens"),
        ("data/chombo_explosion3d_amr/explosion.000010.3d.hdf5", "density"),
    ] {
        let Some(p) = shared_path(path) else { continue };
        let plain = brickcast::data::open(p.to_str().unwrap()).unwrap();
        let reference = projection(&plain, field);
        let ds = brickcast::data::open(p.to_str().unwrap()).unwrap();
        let h = ds.hierarchy.clone();
        let poisoned = Dataset { hierarchy: ds.hierarchy, source: Box::new(PoisonCovered { inner: ds.source, h }) };
        let leaves_only = projection(&poisoned, field);
        assert!(reference.iter().any(|v| v[0] > 0.0));
        for (a, b) in reference.iter().zip(&leaves_only) {
            assert!(b[0].is_finite(), "{path}: a covered cell contributed to the projection");
            assert_eq!(a[0], b[0], "{path}: projection from the leaves differs");
        }
    }
}

/// Per-rank MB read, from the run table rank 0 prints.
fn mb_read(log: &str) -> Vec<f64> {
    log.lines()
        .filter(|l| l.split_whitespace().next().map(|w| w.parse::<usize>().is_ok()).unwrap_or(false))
        .filter_map(|l| l.split_whitespace().nth(7).and_then(|v| v.parse::<f64>().ok()))
        .collect()
}

#[test]
fn mpirun_enzo_and_athena_1_2_3_ranks_identical_with_rank_local_reads() {
    let dir = tempfile::tempdir().unwrap();
    for path in
        ["data/enzo_tiny_cosmology_DD0018/DD0018/DD0018", "data/athenapp_blast3d_amr_mb16/Blast.out2.00001.athdf"]
    {
        let Some(p) = shared_path(path) else { continue };
        let ps = p.to_str().unwrap();
        let mut reference: Option<Vec<f64>> = None;
        let mut single_mb = 0.0;
        for n in 1..=3 {
            let out = dir.path().join(format!("r{n}.npy"));
            let o = mpirun(n, &["render", ps, "--resolution", "96", "--threads", "1", "--raw", out.to_str().unwrap()]);
            let log = String::from_utf8_lossy(&o.stderr).to_string();
            assert!(o.status.success(), "{path} -np {n}: {log}");
            let img = read_npy(&out).1;
            let mb = mb_read(&log);
            assert_eq!(mb.len(), n, "{path}: one table row per rank: {log}");
            let total: f64 = mb.iter().sum();
            if n == 1 {
                single_mb = total;
            } else {
                eprintln!("{path}: -np {n} MB read per rank {mb:?} (one rank: {single_mb})");
                // Nothing skipped, little read twice (ghost shells between ranks).
                assert!(
                    total >= single_mb * 0.999,
                    "{path} -np {n}: {total} MB read in all, one rank reads {single_mb}"
                );
                assert!(
                    total <= single_mb * 1.35,
                    "{path} -np {n}: {total} MB read in all, one rank reads {single_mb}"
                );
                // Each rank a real share (the decomposition balances cost, not bytes).
                for m in &mb {
                    assert!(
                        *m >= single_mb / n as f64 * 0.25,
                        "{path} -np {n}: a rank read only {m} MB of {single_mb}"
                    );
                    assert!(
                        *m <= single_mb / n as f64 * 1.6 + 0.05,
                        "{path} -np {n}: a rank read {m} MB of {single_mb}"
                    );
                }
            }
            match &reference {
                None => reference = Some(img),
                Some(r) => {
                    let peak = r.iter().cloned().fold(0.0, f64::max);
                    let err = r.iter().zip(&img).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                    assert!(err <= 1e-6 * peak, "{path}: -np {n} differs from -np 1 by {err:e}");
                }
            }
        }
    }
}

fn brickcast(args: &[&str]) -> (bool, String) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_brickcast"));
    c.args(args);
    let o = output_bounded(c, 300.0);
    (o.status.success(), String::from_utf8_lossy(&o.stderr).to_string())
}

#[test]
fn bad_simulation_inputs_fail_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    let o = out.to_str().unwrap();
    if let Some(p) = shared_path("data/flash4_lasernanowire2d_real/nanowire_arrayhdf5_plt_cnt_0100") {
        let (ok, err) = brickcast(&["info", p.to_str().unwrap()]);
        assert!(!ok && err.contains("2D FLASH data is not supported"), "{err}");
    }
    if let Some(p) = shared_path("data/chombo_mushylayer2d_real/plt000100.2d.hdf5") {
        let (ok, err) = brickcast(&["render", p.to_str().unwrap(), "-o", o]);
        assert!(!ok && err.contains("2D Chombo data is not supported"), "{err}");
    }
    if let Some(p) = shared_path("data/athenapp_blast3d_amr_mb16/Blast.out2.00001.athdf") {
        let (ok, err) = brickcast(&["render", p.to_str().unwrap(), "--field", "Density", "-o", o]);
        assert!(!ok && err.contains("unknown field 'Density'") && err.contains("rho, press"), "{err}");
        // Truncated: the first half of the file.
        let bytes = std::fs::read(&p).unwrap();
        let t = dir.path().join("truncated.athdf");
        std::fs::write(&t, &bytes[..bytes.len() / 2]).unwrap();
        let (ok, err) = brickcast(&["render", t.to_str().unwrap(), "-o", o]);
        assert!(!ok && err.contains("truncated.athdf"), "{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    if let Some(p) = shared_path("data/enzo_tiny_cosmology_DD0018/DD0018/DD0018") {
        // A hierarchy that names a missing .cpu file.
        let d = dir.path().join("DD0018");
        copy_dir(p.parent().unwrap(), &d);
        std::fs::remove_file(d.join("DD0018.cpu0001")).unwrap();
        let (ok, err) = brickcast(&["render", d.join("DD0018").to_str().unwrap(), "--resolution", "32", "-o", o]);
        assert!(
            !ok && err.contains("DD0018.cpu0001") && err.contains("Grid0000000") && err.contains("missing"),
            "{err}"
        );
        // Inconsistent grid edges: grid 3's right edge no longer matches its cells.
        let d2 = dir.path().join("edges/DD0018");
        copy_dir(p.parent().unwrap(), &d2);
        let hpath = d2.join("DD0018.hierarchy");
        let text = std::fs::read_to_string(&hpath).unwrap();
        let bad = text.replacen("GridRightEdge     = 0.0625 0.28125 1", "GridRightEdge     = 0.0700 0.28125 1", 1);
        assert_ne!(bad, text);
        std::fs::write(&hpath, bad).unwrap();
        let (ok, err) = brickcast(&["info", d2.join("DD0018").to_str().unwrap()]);
        assert!(!ok && err.contains("Grid00000003"), "{err}");
    }
    assert!(!out.exists());
}

#[test]
fn enzo_hierarchy_hdf5_alone_gives_the_same_data() {
    let Some(p) = shared_path("data/enzo_tiny_cosmology_DD0018/DD0018/DD0018") else { return };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("DD0018");
    copy_dir(p.parent().unwrap(), &d);
    std::fs::remove_file(d.join("DD0018.hierarchy")).unwrap();
    let a = brickcast::data::open(p.to_str().unwrap()).unwrap();
    let b = brickcast::data::open(d.join("DD0018").to_str().unwrap()).unwrap();
    assert_eq!(a.hierarchy.grids_per_level(), b.hierarchy.grids_per_level());
    let (pa, pb) = (projection(&a, "Density"), projection(&b, "Density"));
    assert!(pa.iter().zip(&pb).all(|(x, y)| x[0] == y[0]), "text and HDF5 hierarchies differ");
}
