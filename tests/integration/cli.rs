//! The binary: bad inputs give a one-line error and a non-zero exit; good
//! inputs write their files.

use crate::common::*;
use std::process::Command;

fn run(args: &[&str]) -> (bool, String) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_brickcast"));
    c.args(args);
    let o = output_bounded(c, 120.0);
    (o.status.success(), String::from_utf8_lossy(&o.stderr).to_string())
}

fn fails_with(args: &[&str], needle: &str) {
    let (ok, err) = run(args);
    assert!(!ok, "{args:?} should fail");
    assert!(err.contains(needle), "{args:?}: message should mention '{needle}', got: {err}");
    assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
}

#[test]
fn bad_inputs_fail_with_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o.png");
    let o = out.to_str().unwrap();
    fails_with(&["render", "/nonexistent/file.h5", "-o", o], "/nonexistent/file.h5: no such file");
    fails_with(&["render", "demo", "--field", "pressure", "-o", o], "unknown field 'pressure'");
    fails_with(&["render", "demo", "--width", "0", "-o", o], "--width 0,0: must be positive");
    fails_with(&["render", "demo", "--normal", "0,0,1", "--north", "0,0,2", "-o", o], "parallel");
    fails_with(&["render", "demo", "--resolution", "0", "-o", o], "--resolution '0'");
    fails_with(&["render", "demo", "--resolution", "12xabc", "-o", o], "--resolution");
    fails_with(&["render", "demo", "--tf", "blob x=1", "-o", o], "unknown operation 'blob'");
    fails_with(&["render", "demo", "--tf", "layers n=4 cmap=nocolour", "-o", o], "unknown colormap");
    fails_with(&["render", "demo"], "nothing to write");
    let h5 = dir.path().join("u.h5");
    uniform_file(&h5, 4, &|_, _, _| 1.0);
    let bad_path = format!("{}:nodataset", h5.display());
    fails_with(&["render", &bad_path, "-o", o], "malformed dataset path");
    let missing_ds = format!("{}:/nothing/here", h5.display());
    fails_with(&["render", &missing_ds, "-o", o], "no dataset '/nothing/here'");
    let not_h5 = dir.path().join("x.h5");
    std::fs::write(&not_h5, b"not hdf5").unwrap();
    fails_with(&["info", not_h5.to_str().unwrap()], "cannot open as HDF5");
    assert!(!out.exists(), "no output after failures");
}

#[test]
fn render_project_and_info_work_on_amr3() {
    let Some(amr3) = shared_path("reference/data/amr3.h5") else { return };
    let a = amr3.to_str().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (ok, err) = run(&["info", a]);
    assert!(ok, "{err}");
    let mut c = Command::new(env!("CARGO_BIN_EXE_brickcast"));
    c.args(["info", a]);
    let o = output_bounded(c, 120.0);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("level 2: 1 grids, 262144 cells"), "{text}");
    assert!(text.contains("fields: density"), "{text}");
    let png = dir.path().join("r.png");
    let raw = dir.path().join("r.npy");
    let (ok, err) =
        run(&["render", a, "--resolution", "64x48", "-o", png.to_str().unwrap(), "--raw", raw.to_str().unwrap()]);
    assert!(ok, "{err}");
    let (shape, v) = read_npy(&raw);
    assert_eq!(shape, vec![48, 64, 4]);
    assert!(v.iter().any(|&x| x > 0.0));
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (64, 48));
    let praw = dir.path().join("p.npy");
    let (ok, err) = run(&[
        "project",
        a,
        "--resolution",
        "40",
        "--weight",
        "density",
        "--raw",
        praw.to_str().unwrap(),
        "-o",
        dir.path().join("p.png").to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert_eq!(read_npy(&praw).0, vec![40, 40]);
    // A plain dataset path works too.
    let h5 = dir.path().join("u.h5");
    uniform_file(&h5, 8, &|x, _, _| 1.0 + x);
    let spec = format!("{}:/grids/grid_0000/density", h5.display());
    let (ok, err) = run(&["render", &spec, "--resolution", "16", "--raw", raw.to_str().unwrap()]);
    assert!(ok, "{err}");
}
