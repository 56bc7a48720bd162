//! Every colormap name yt 4.4.3 accepts, against matplotlib itself (issue
//! 27): the names are exactly `matplotlib.colormaps` after `import yt`, and
//! every map (each `_r` too) gives matplotlib's colours to 1e-12 at every
//! point that decides a lookup (0, 1, each bin edge k/N and the floats just
//! below and above it, the midpoints, values below 0 and above 1, NaN,
//! +-inf). matplotlib runs in the pinned venv `jobs/test.sh` makes
//! (`jobs/py-venv.sh`, `target/pyvenv`); `tests/tools/colormap_reference.py`
//! writes its colours.

use crate::common::*;
use brickcast::transfer::{colormap, Colormap};
use std::collections::BTreeSet;
use std::path::PathBuf;

/// The venv's python, or `None` after saying why the check is skipped
/// (under `BRICKCAST_REQUIRE_SHARED=1`, as in CI, a missing venv fails).
fn venv_python() -> Option<PathBuf> {
    let venv = std::env::var_os("BRICKCAST_PYVENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/pyvenv"));
    let py = venv.join("bin/python");
    if py.exists() {
        return Some(py);
    }
    let why = format!("{} is absent: `bash jobs/py-venv.sh` makes it (jobs/test.sh does)", py.display());
    if require_shared() {
        panic!("{why}, and BRICKCAST_REQUIRE_SHARED=1");
    }
    note_skip(&why);
    None
}

#[test]
fn every_colormap_matches_matplotlib() {
    let Some(py) = venv_python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/tools/colormap_reference.py");
    let mut c = std::process::Command::new(&py);
    c.arg(script).arg(dir.path());
    let out = output_bounded(c, 300.0);
    assert!(out.status.success(), "{script}: {}", String::from_utf8_lossy(&out.stderr));
    let meta = read_json(&dir.path().join("colormaps.json"));
    let rows: ndarray::Array2<f64> = ndarray_npy::read_npy(dir.path().join("colormaps.npy")).unwrap();

    // The names: the registry's, no more, no fewer.
    let maps = meta["maps"].as_array().unwrap();
    let registry: BTreeSet<&str> = maps.iter().map(|m| m["name"].as_str().unwrap()).collect();
    let ours: BTreeSet<&str> = colormap::names().collect();
    let missing: Vec<_> = registry.difference(&ours).collect();
    let extra: Vec<_> = ours.difference(&registry).collect();
    assert!(missing.is_empty() && extra.is_empty(), "names missing: {missing:?}; not in the registry: {extra:?}");
    assert!(registry.len() > 350, "{} names: the registry is not yt's?", registry.len());

    let (mut checked, mut differing, mut worst, mut failures) = (0usize, 0usize, 0.0f64, Vec::new());
    for m in maps {
        let name = m["name"].as_str().unwrap();
        let cmap = Colormap::by_name(name).unwrap();
        let n = m["n"].as_u64().unwrap() as usize;
        assert_eq!(cmap.len(), n, "{name}: N");
        let start = m["start"].as_u64().unwrap() as usize;
        for r in start..start + m["count"].as_u64().unwrap() as usize {
            let x = rows[[r, 0]];
            let got = cmap.rgba(x);
            let diffs = [0, 1, 2, 3].map(|k| (got[k] - rows[[r, k + 1]]).abs());
            checked += 1;
            worst = diffs.iter().fold(worst, |m, &d| m.max(d));
            if diffs.iter().any(|d| d.is_nan() || *d > 1e-12) {
                differing += 1;
                if failures.len() < 8 {
                    let want = [rows[[r, 1]], rows[[r, 2]], rows[[r, 3]], rows[[r, 4]]];
                    failures.push(format!("{name} at {x:e}: ours {got:?}, matplotlib {want:?}"));
                }
            }
        }
    }
    eprintln!("{} maps, {checked} points: max |difference| {worst:e}", maps.len());
    assert!(
        differing == 0,
        "{differing} of {checked} colours differ from matplotlib's by more than 1e-12 (or are NaN), e.g.\n{}",
        failures.join("\n")
    );
    assert_eq!(checked, rows.nrows());
}

#[test]
fn cmap_list_prints_every_name_and_exits_0() {
    let names: Vec<&str> = colormap::names().collect();
    for args in [
        &["project", "--cmap", "list"][..],
        &["render", "--tf", "layers n=4 cmap=list"],
        &["tf", "--tf", "nbins 64; sample v=0.5 w=0.01 cmap=list"],
    ] {
        let out = output_bounded(brickcast_cmd(0, args), 60.0);
        assert_eq!(out.status.code(), Some(0), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        let text = String::from_utf8(out.stdout).unwrap();
        assert_eq!(text.lines().collect::<Vec<_>>(), names, "{args:?}");
    }
}

#[test]
fn unknown_colormap_names_the_value_and_the_closest() {
    for (args, value, closest) in [
        (&["project", "demo", "--cmap", "YlOrRdd", "-o", "x.png"][..], "YlOrRdd", "YlOrRd"),
        (&["render", "demo", "--tf", "layers n=4 cmap=rdbu_r", "-o", "x.png"], "rdbu_r", "RdBu_r"),
    ] {
        let out = output_bounded(brickcast_cmd(0, args), 60.0);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8(out.stderr).unwrap();
        assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
        assert!(err.contains(&format!("unknown colormap '{value}' (closest: {closest}")), "{err}");
    }
}

#[test]
fn names_with_spaces_are_given_quoted_in_a_tf() {
    let tf = brickcast::transfer::parse_spec("layers n=3 w=0.01 cmap='Rainbow + white'", (0.0, 1.0), false).unwrap();
    let want = brickcast::transfer::parse_spec("layers n=3 w=0.01 cmap=idl39", (0.0, 1.0), false).unwrap();
    assert_eq!(tf.tables, want.tables, "'Rainbow + white' is yt's alias of idl39");
    let e = brickcast::transfer::parse_spec("layers n=3 cmap='Rainbow", (0.0, 1.0), false).unwrap_err();
    assert!(e.to_string().contains("quote is left open"), "{e}");
}
