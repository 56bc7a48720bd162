//! Property-based fuzzing of every parser (issue 10), with a fixed seed and
//! a bounded number of cases so CI stays fast. `BRICKCAST_FUZZ_CASES=N`
//! runs N cases per target instead (docs/validation.md records a long run).
//!
//! * `--tf` specifications and the vector/size flags, through the CLI's own
//!   settings conversion: never a panic; an accepted transfer function has
//!   finite tables.
//! * The Enzo parameter file and text hierarchy: lines dropped, duplicated,
//!   cut, or given random values; opening gives a clean error or a
//!   consistent hierarchy.
//! * HDF5 inputs (grid patches, Athena++, FLASH, Chombo): one numeric
//!   attribute of a small copy mutated (dimensions, edges, levels, ratios,
//!   block counts...); the binary exits cleanly (0 or 1, never a panic or an
//!   abort, never a hang) and an image it writes is finite.

use crate::common::*;
use brickcast::cli::{Cli, Command};
use clap::Parser;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

fn cases(default: u32) -> u32 {
    std::env::var("BRICKCAST_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn runner(default_cases: u32, seed: u8) -> TestRunner {
    let config = Config { cases: cases(default_cases), failure_persistence: None, ..Config::default() };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]))
}

fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|x| x.to_string()),
        (-5.0f64..5.0).prop_map(|x| format!("{x:.3}")),
        (0u64..2_000_000_000).prop_map(|n| n.to_string()),
        Just("NaN".to_string()),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("1e308".to_string()),
        Just("-0".to_string()),
        Just("".to_string()),
        "[a-z/]{0,4}",
    ]
}

fn tf_spec() -> impl Strategy<Value = String> {
    let key = prop_oneof![
        Just("n"),
        Just("w"),
        Just("x"),
        Just("rgba"),
        Just("alpha"),
        Just("mi"),
        Just("ma"),
        Just("lo"),
        Just("hi"),
        Just("cmap"),
        Just("col_lo"),
        Just("col_hi"),
        Just("scale"),
        Just("bogus"),
    ];
    let value = prop_oneof![
        number(),
        prop::collection::vec(number(), 1..6).prop_map(|v| v.join("/")),
        Just("viridis".to_string()),
    ];
    let name = prop_oneof![
        Just("layers"),
        Just("gaussian"),
        Just("step"),
        Just("colormap"),
        Just("nbins"),
        Just("blob"),
        Just("table"),
    ];
    let op = (name, prop::collection::vec((key, value), 0..5)).prop_map(|(n, kv)| {
        let kv: Vec<String> = kv.into_iter().map(|(k, v)| format!("{k}={v}")).collect();
        format!("{n} {}", kv.join(" "))
    });
    // Valid-looking operations (two in three), so that a stated share of
    // the specs is accepted and the checks of accepted ones run.
    let rgba = (0.0f64..1.0, 0.0f64..1.0, 0.0f64..1.0, 0.0f64..1.0)
        .prop_map(|(r, g, b, a)| format!("{r:.2}/{g:.2}/{b:.2}/{a:.2}"));
    let valid = prop_oneof![
        (1usize..8, 0.001f64..0.05, 0.01f64..1.0)
            .prop_map(|(n, w, a)| format!("layers n={n} w={w:.4} alpha={a:.2} cmap=inferno")),
        (-2.0f64..3.0, 0.05f64..1.0, rgba.clone()).prop_map(|(x, w, c)| format!("gaussian x={x:.3} w={w:.3} rgba={c}")),
        (-2.0f64..0.5, 0.1f64..2.5, rgba).prop_map(|(lo, d, c)| format!("step lo={lo:.3} hi={:.3} rgba={c}", lo + d)),
        (-2.0f64..0.0, 0.5f64..3.0).prop_map(|(lo, hi)| format!("colormap lo={lo:.3} hi={hi:.3} cmap=magma")),
        (2usize..1024).prop_map(|n| format!("nbins {n}")),
    ];
    let any_op = prop_oneof![2 => valid, 1 => op];
    prop::collection::vec(any_op, 1..4).prop_map(|ops| ops.join("; "))
}

/// The words of a `--tf` spec an error may name: its operations' names
/// and the keys given to them.
fn spec_words(spec: &str) -> Vec<String> {
    let mut w = Vec::new();
    for op in spec.split(';') {
        let mut it = op.split_whitespace();
        if let Some(n) = it.next() {
            w.push(n.to_string());
        }
        for kv in it {
            w.push(kv.split('=').next().unwrap_or(kv).to_string());
        }
    }
    w
}

/// The share of generated specs that parse, measured over the 512 cases
/// of seed 1: 0.332 (170; a spec with one random operation among its one
/// to three is usually refused). The floor is a little below it.
const TF_ACCEPTED_FLOOR: f64 = 0.28;

#[test]
fn tf_specs_never_panic_and_accepted_ones_are_finite() {
    let mut r = runner(512, 1);
    let outcomes = std::sync::Mutex::new([0usize; 2]);
    r.run(&(tf_spec(), any::<bool>()), |(spec, grey)| {
        let got = brickcast::transfer::parse_spec(&spec, (-2.0, 3.0), grey);
        outcomes.lock().unwrap()[got.is_err() as usize] += 1;
        match got {
            Ok(tf) => {
                let lk = tf.lookup();
                for i in 0..=40 {
                    let x = -2.5 + i as f64 * 0.15;
                    let v = lk.kernel_eval(x);
                    prop_assert!(v.iter().all(|x| x.is_finite()), "'{spec}' evaluates to {v:?}");
                    // Inside the bounds the kernel's rows are the tables'
                    // interpolation; outside they are zero.
                    if -2.0 < x && x < 3.0 {
                        let e = tf.eval(x);
                        let want = [e.emission[0], e.emission[1], e.emission[2], e.alpha];
                        for c in 0..4 {
                            let tol = 1e-12 * (1.0 + want[c].abs());
                            prop_assert!(
                                (v[c] - want[c]).abs() <= tol,
                                "'{spec}' at {x}: kernel {v:?}, table {want:?}"
                            );
                        }
                    } else {
                        prop_assert!(v == [0.0; 4], "'{spec}' at {x} (outside): {v:?}");
                    }
                }
            }
            Err(e) => {
                // The error names an operation or a key of the spec (the
                // item at fault), not merely "--tf": quoted ('layers ...',
                // 'w') or as key= (single letters such as "n" would
                // otherwise match any word of the message).
                let m = e.to_string();
                let words = spec_words(&spec);
                prop_assert!(
                    words.iter().any(|w| m.contains(&format!("'{w}")) || m.contains(&format!("{w}="))),
                    "'{spec}': the error names none of {words:?}: {m}"
                );
            }
        }
        Ok(())
    })
    .unwrap();
    let [ok, err] = *outcomes.lock().unwrap();
    let share = ok as f64 / (ok + err) as f64;
    eprintln!("--tf specs: {ok} accepted, {err} refused (share accepted {share:.3})");
    if cases(512) >= 256 {
        assert!(share >= TF_ACCEPTED_FLOOR, "only {share:.3} of the specs accepted (floor {TF_ACCEPTED_FLOOR})");
    }
}

#[test]
fn vector_and_size_flags_never_panic() {
    let flag = prop_oneof![
        Just("--normal"),
        Just("--north"),
        Just("--center"),
        Just("--width"),
        Just("--resolution"),
        Just("--bounds"),
        Just("--depth"),
        Just("--samples-per-cell"),
        Just("--tile-size"),
        Just("--sigma-clip"),
    ];
    let value = prop_oneof![
        prop::collection::vec(number(), 1..5).prop_map(|v| v.join(",")),
        (0u64..3_000_000, 0u64..3_000_000).prop_map(|(a, b)| format!("{a}x{b}")),
        number(),
    ];
    // Valid-looking values for each flag (half the pairs), so that a stated
    // share of the sets is accepted and the checks of accepted settings run.
    let unit = || -1.0f64..1.0;
    let vec3 = move || (unit(), unit(), unit()).prop_map(|(a, b, c)| format!("{a:.3},{b:.3},{c:.3}"));
    let valid = prop_oneof![
        vec3().prop_map(|v| ("--normal", v)),
        vec3().prop_map(|v| ("--north", v)),
        (0.0f64..1.0, 0.0f64..1.0, 0.0f64..1.0).prop_map(|(a, b, c)| ("--center", format!("{a:.3},{b:.3},{c:.3}"))),
        (0.01f64..2.0).prop_map(|w| ("--width", format!("{w:.3}"))),
        (1u64..1024, 1u64..1024).prop_map(|(a, b)| ("--resolution", format!("{a}x{b}"))),
        (1u64..1024).prop_map(|n| ("--resolution", n.to_string())),
        (-3.0f64..0.0, 0.1f64..3.0).prop_map(|(lo, w)| ("--bounds", format!("{lo:.3},{:.3}", lo + w))),
        (0.01f64..2.0).prop_map(|d| ("--depth", format!("{d:.3}"))),
        (1u64..64).prop_map(|n| ("--samples-per-cell", n.to_string())),
        (16u64..4096).prop_map(|n| ("--tile-size", n.to_string())),
        (0.5f64..8.0).prop_map(|x| ("--sigma-clip", format!("{x:.2}"))),
    ];
    let pair = prop_oneof![valid, (flag, value)];
    let mut r = runner(512, 2);
    let outcomes = std::sync::Mutex::new([0usize; 2]);
    r.run(&prop::collection::vec(pair, 1..4), |flags| {
        let mut argv = vec!["brickcast".to_string(), "render".into(), "demo".into(), "-o".into(), "x.png".into()];
        for (f, v) in &flags {
            argv.push(format!("{f}={v}"));
        }
        // Parsing and validation only (no render): both must return, never
        // panic; an error names one of the flags given.
        let names_a_flag = |m: &str| flags.iter().any(|(f, _)| m.contains(f));
        let settings = match Cli::try_parse_from(&argv) {
            Err(e) => Err(e.to_string()),
            Ok(cli) => match cli.command {
                Command::Render(a) => a.settings().map_err(|e| e.to_string()),
                _ => unreachable!("parsed as render"),
            },
        };
        outcomes.lock().unwrap()[settings.is_err() as usize] += 1;
        match settings {
            Err(m) => prop_assert!(names_a_flag(&m), "{flags:?}: the error names none of the flags: {m}"),
            Ok(s) => {
                prop_assert!(s.samples_per_cell >= 1 && s.tile_size >= 1);
                let (w, h) = s.camera.resolution;
                prop_assert!(w >= 1 && h >= 1 && w <= 1 << 20 && h <= 1 << 20);
                if let Some((a, b)) = s.camera.width {
                    prop_assert!(a.is_finite() && b.is_finite() && a > 0.0 && b > 0.0);
                }
                if let Some((lo, hi)) = s.bounds {
                    prop_assert!(lo.is_finite() && hi.is_finite() && hi > lo && (hi - lo).is_finite());
                }
                prop_assert!(s.camera.normal.is_finite() && s.camera.normal.length() > 0.0);
            }
        }
        Ok(())
    })
    .unwrap();
    let [ok, err] = *outcomes.lock().unwrap();
    let share = ok as f64 / (ok + err) as f64;
    eprintln!("vector and size flags: {ok} accepted, {err} refused (share accepted {share:.3})");
    if cases(512) >= 256 {
        assert!(
            share >= FLAGS_ACCEPTED_FLOOR,
            "only {share:.3} of the flag sets accepted (floor {FLAGS_ACCEPTED_FLOOR})"
        );
    }
}

/// The share of generated flag sets accepted, measured over the 512 cases
/// of seed 2: 0.285 (146; each set holds one to three flags, half of them
/// with valid-looking values). The floor is a little below.
const FLAGS_ACCEPTED_FLOOR: f64 = 0.24;

/// A line-level mutation of a text file.
#[derive(Debug, Clone)]
enum Edit {
    Drop(usize),
    Dup(usize),
    Cut(usize),
    Value(usize, String),
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    let e = prop_oneof![
        any::<usize>().prop_map(Edit::Drop),
        any::<usize>().prop_map(Edit::Dup),
        any::<usize>().prop_map(Edit::Cut),
        (any::<usize>(), prop::collection::vec(number(), 1..4)).prop_map(|(i, v)| Edit::Value(i, v.join(" "))),
    ];
    prop::collection::vec(e, 1..4)
}

fn apply(text: &str, edits: &[Edit]) -> String {
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    for e in edits {
        if lines.is_empty() {
            break;
        }
        match e {
            Edit::Drop(i) => {
                lines.remove(i % lines.len());
            }
            Edit::Dup(i) => {
                let l = lines[i % lines.len()].clone();
                lines.insert(i % lines.len(), l);
            }
            Edit::Cut(i) => lines.truncate(i % lines.len()),
            Edit::Value(i, v) => {
                let k = i % lines.len();
                if let Some((key, _)) = lines[k].split_once('=') {
                    lines[k] = format!("{key}= {v}");
                }
            }
        }
    }
    lines.join("\n") + "\n"
}

#[test]
fn enzo_text_files_fuzzed_give_a_clean_error_or_a_consistent_hierarchy() {
    let Some(src) = shared_path("data/enzo_tiny_cosmology_DD0018/DD0018") else { return };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("DD0018");
    copy_dir(&src, &d);
    let (param, hier) = (d.join("DD0018"), d.join("DD0018.hierarchy"));
    let (ptext, htext) = (std::fs::read_to_string(&param).unwrap(), std::fs::read_to_string(&hier).unwrap());
    let mut r = runner(48, 3);
    r.run(&(edits(), any::<bool>()), |(e, which)| {
        let (target, text, other, otext) =
            if which { (&param, &ptext, &hier, &htext) } else { (&hier, &htext, &param, &ptext) };
        std::fs::write(target, apply(text, &e)).unwrap();
        std::fs::write(other, otext).unwrap();
        let got = std::panic::catch_unwind(|| brickcast::data::open(param.to_str().unwrap()));
        prop_assert!(got.is_ok(), "opening panicked after {e:?}");
        if let Ok(ds) = got.unwrap() {
            let h = &ds.hierarchy;
            for g in &h.grids {
                prop_assert!(h.domain_cells(g.level).contains_box(&g.cells), "grid {} outside the domain", g.name);
            }
        }
        Ok(())
    })
    .unwrap();
}

/// A numeric attribute or small numeric dataset to mutate.
#[derive(Debug, Clone)]
struct Target {
    loc: String,
    name: String,
    float: bool,
    dataset: bool,
}

/// Numeric attributes of the root and first-level groups, and small numeric
/// datasets at the root (FLASH keeps its block metadata there).
fn numeric_attrs(file: &std::path::Path) -> Vec<Target> {
    use hdf5::types::TypeDescriptor;
    brickcast::data::h5util::disable_file_locking();
    let f = hdf5::File::open(file).unwrap();
    let mut out = Vec::new();
    let mut locs: Vec<String> = vec!["/".into()];
    for n in f.member_names().unwrap_or_default() {
        if let Ok(g) = f.group(&n) {
            locs.push(format!("/{n}"));
            // A few second-level groups too (grid patches, Chombo boxes).
            for m in g.member_names().unwrap_or_default().into_iter().take(3) {
                if g.group(&m).is_ok() {
                    locs.push(format!("/{n}/{m}"));
                }
            }
        }
    }
    for loc in locs.iter().take(12) {
        let g = f.group(loc).unwrap();
        for a in g.attr_names().unwrap_or_default() {
            let Ok(at) = g.attr(&a) else { continue };
            let float = match at.dtype().and_then(|t| t.to_descriptor()) {
                Ok(TypeDescriptor::Integer(_)) | Ok(TypeDescriptor::Unsigned(_)) => false,
                Ok(TypeDescriptor::Float(_)) => true,
                _ => continue,
            };
            // Only what `mutate` can change: at least one element.
            if at.size() == 0 {
                continue;
            }
            out.push(Target { loc: loc.clone(), name: a, float, dataset: false });
        }
    }
    for n in f.member_names().unwrap_or_default() {
        let Ok(ds) = f.dataset(&n) else { continue };
        if ds.size() == 0 || ds.size() > 100_000 || ds.ndim() > 3 {
            continue;
        }
        let float = match ds.dtype().and_then(|t| t.to_descriptor()) {
            Ok(TypeDescriptor::Integer(_)) | Ok(TypeDescriptor::Unsigned(_)) => false,
            Ok(TypeDescriptor::Float(_)) => true,
            _ => continue,
        };
        out.push(Target { loc: "/".into(), name: n, float, dataset: true });
    }
    out
}

/// Change element `elem % len` of `t` by `kind`; the value always changes
/// (a mutation that would leave it, e.g. 0 x 2, adds 1 instead; it is
/// checked by reading it back). Returns (element, old, new).
fn mutate(file: &std::path::Path, t: &Target, elem: usize, kind: u8) -> (usize, f64, f64) {
    let (loc, name, float) = (t.loc.as_str(), t.name.as_str(), t.float);
    let f = hdf5::File::open_rw(file).unwrap();
    let g = f.group(loc).unwrap();
    let (shape, mut v) = if t.dataset {
        let d = g.dataset(name).unwrap();
        (d.shape(), d.read_raw::<f64>().unwrap())
    } else {
        let a = g.attr(name).unwrap();
        (a.shape(), a.read_raw::<f64>().unwrap())
    };
    assert!(!v.is_empty(), "{}{}: numeric_attrs picked an empty target", t.loc, t.name);
    let i = elem % v.len();
    let old = v[i];
    v[i] = match kind % 7 {
        0 => 0.0,
        1 => -1.0,
        2 => v[i] * 2.0,
        3 => v[i] + 1.0,
        4 => 1e9,
        5 => {
            if float {
                f64::NAN
            } else {
                2147483647.0
            }
        }
        _ => v[i] * 0.5,
    };
    let same = |a: f64, b: f64| if float { a == b || (a.is_nan() && b.is_nan()) } else { a as i64 == b as i64 };
    if same(v[i], old) {
        v[i] = if same(old + 1.0, old) { -old } else { old + 1.0 };
    }
    if same(v[i], old) {
        v[i] = 1.0;
    }
    let new = v[i];
    let iv: Vec<i64> = v.iter().map(|&x| x as i64).collect();
    if t.dataset {
        g.unlink(name).unwrap();
        if float {
            g.new_dataset::<f64>().shape(shape).create(name).unwrap().write_raw(&v).unwrap();
        } else {
            g.new_dataset::<i64>().shape(shape).create(name).unwrap().write_raw(&iv).unwrap();
        }
    } else {
        g.delete_attr(name).unwrap();
        if float {
            g.new_attr::<f64>().shape(shape).create(name).unwrap().write_raw(&v).unwrap();
        } else {
            g.new_attr::<i64>().shape(shape).create(name).unwrap().write_raw(&iv).unwrap();
        }
    }
    let back: Vec<f64> = if t.dataset {
        g.dataset(name).unwrap().read_raw().unwrap()
    } else {
        g.attr(name).unwrap().read_raw().unwrap()
    };
    assert!(!same(back[i], old), "{loc}{name}[{i}]: still {old} after mutation {kind}");
    (i, old, new)
}

/// Fuzz one file's numeric attributes. At least `ok_floor` of the mutated
/// files render (most mutations touch values that do not matter or are
/// repaired, e.g. times and counters) and at least `named_floor` of the
/// refusals name the mutated attribute or a grid / block / box; every
/// refusal names the file. The floors are a little below the shares
/// measured with the default cases (stated at each call).
fn fuzz_hdf5(rel: &str, seed: u8, default_cases: u32, ok_floor: f64, named_floor: f64) {
    let Some(src) = shared_path(rel) else { return };
    let attrs = numeric_attrs(&src);
    assert!(!attrs.is_empty(), "{rel}: no numeric attributes to mutate");
    let dir = tempfile::tempdir().unwrap();
    let name = src.file_name().unwrap().to_string_lossy().to_string();
    let copy = dir.path().join(&name);
    let out = dir.path().join("fuzz.npy");
    let mut r = runner(default_cases, seed);
    // (rendered, refused, refusals naming the attribute or a grid)
    let outcomes = std::sync::Mutex::new([0usize; 3]);
    r.run(&(any::<usize>(), any::<usize>(), any::<u8>()), |(which, elem, kind)| {
        std::fs::copy(&src, &copy).unwrap();
        let mut p = std::fs::metadata(&copy).unwrap().permissions();
        #[allow(clippy::permissions_set_readonly_false)]
        p.set_readonly(false);
        std::fs::set_permissions(&copy, p).unwrap();
        let t = &attrs[which % attrs.len()];
        let before = std::fs::read(&copy).unwrap();
        let (i, old, new) = mutate(&copy, t, elem, kind);
        prop_assert!(std::fs::read(&copy).unwrap() != before, "{rel}: the mutation left the file unchanged");
        let (loc, attr) = (&t.loc, &t.name);
        let _ = std::fs::remove_file(&out);
        let args =
            ["render", copy.to_str().unwrap(), "--resolution", "16", "--threads", "1", "--raw", out.to_str().unwrap()];
        let mut cmd = brickcast_cmd(0, &args);
        cmd.env("BRICKCAST_MEMORY_LIMIT", "2G");
        let run = run_bounded(cmd, 120.0);
        let what = format!("{rel}: {loc}{attr}[{i}] {old} -> {new} (mutation {kind})");
        prop_assert!(matches!(run.code, Some(0) | Some(1)), "{what}: exit {:?}: {}", run.code, run.stderr);
        prop_assert!(!run.stderr.contains("panicked"), "{what}: {}", run.stderr);
        outcomes.lock().unwrap()[(run.code != Some(0)) as usize] += 1;
        if run.code == Some(0) {
            let (_, img) = read_npy(&out);
            prop_assert!(img.iter().all(|x| x.is_finite()), "{what}: non-finite pixels");
        } else {
            let line = run.stderr.lines().find(|l| l.starts_with("error"));
            prop_assert!(line.is_some(), "{what}: no error line: {}", run.stderr);
            let line = line.unwrap();
            prop_assert!(line.contains(&name), "{what}: the error does not name the file: {line}");
            let base = attr.rsplit('/').next().unwrap_or(attr);
            let named = line.contains(base)
                || ["grid ", "block", "box", "level_", "MeshBlock"].iter().any(|w| line.contains(w));
            if named {
                outcomes.lock().unwrap()[2] += 1;
            } else {
                eprintln!("{what}: refused without naming the attribute or a grid: {line}");
            }
        }
        Ok(())
    })
    .unwrap();
    let [ok, err, named] = *outcomes.lock().unwrap();
    let n = (ok + err) as f64;
    eprintln!(
        "{rel}: {} targets; {ok} mutated files rendered, {err} refused with a clean error, {named} of them naming the attribute or a grid",
        attrs.len()
    );
    assert_eq!(ok + err, cases(default_cases) as usize, "every case ran");
    if cases(default_cases) >= default_cases {
        assert!(ok as f64 / n >= ok_floor, "{rel}: only {ok} of {n} mutated files rendered (floor {ok_floor})");
        if err > 0 {
            let share = named as f64 / err as f64;
            assert!(
                share >= named_floor,
                "{rel}: {named} of {err} refusals name the attribute or a grid (floor {named_floor})"
            );
        }
    }
}

#[test]
fn grid_patch_attributes_fuzzed() {
    // Measured: 0 of 16 render (every numeric attribute of a grid file is a
    // level, edge, dimension or count that must agree), 16 of 16 refusals
    // name the attribute or grid.
    fuzz_hdf5("reference/data/amr3.h5", 4, 16, 0.0, 0.9);
}

#[test]
fn athena_attributes_fuzzed() {
    // Measured: 5 of 8 render, 3 of 3 refusals name the attribute or block.
    fuzz_hdf5("data/athenapp_blast3d_amr_mb8/Blast.out2.00001.athdf", 5, 8, 0.5, 0.9);
}

#[test]
fn flash_attributes_fuzzed() {
    // Measured: 8 of 12 render, 4 of 4 refusals name the dataset or block.
    fuzz_hdf5("data/flashx_sedov3d_amr/sedov3d_hdf5_plt_cnt_0001", 6, 12, 0.5, 0.9);
}

#[test]
fn chombo_attributes_fuzzed() {
    // Measured: 8 of 12 render, 4 of 4 refusals name the attribute or box.
    fuzz_hdf5("data/chombo_explosion3d_amr/explosion.000000.3d.hdf5", 7, 12, 0.5, 0.9);
}
