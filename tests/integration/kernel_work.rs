//! The kernel's saved work: empty-space skipping (exact: the same image to
//! the bit, with the skipped cells and bricks accounted for) and early ray
//! termination (within its stated bound, `eps` per channel), on one process
//! and under `mpirun`, and the `--termination` values it refuses. The kernel
//! counts come from `--metrics` and must agree with the render log's
//! `rank R: kernel sampled ...` lines.

use crate::common::*;

const AMR3: &str = "reference/data/amr3.h5";
const ENZO: &str = "data/enzo_tiny_cosmology_DD0018/DD0018/DD0018";

/// One rank's kernel counts (a `--metrics` record).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
struct Counts {
    samples: u64,
    crossings: u64,
    cells_skipped: u64,
    bricks_skipped: u64,
    rays_stopped: u64,
}

impl Counts {
    fn sum(recs: &[Counts]) -> Counts {
        recs.iter().fold(Counts::default(), |a, c| Counts {
            samples: a.samples + c.samples,
            crossings: a.crossings + c.crossings,
            cells_skipped: a.cells_skipped + c.cells_skipped,
            bricks_skipped: a.bricks_skipped + c.bricks_skipped,
            rays_stopped: a.rays_stopped + c.rays_stopped,
        })
    }
}

/// What a render produced: the `--raw` file's bytes and values, and the
/// kernel counts of every rank.
struct Run {
    bytes: Vec<u8>,
    shape: Vec<usize>,
    raw: Vec<f64>,
    ranks: Vec<Counts>,
}

impl Run {
    fn total(&self) -> Counts {
        Counts::sum(&self.ranks)
    }
}

/// `brickcast render DATASET ARGS --raw --metrics` on `ranks` (0: one
/// process). Checks the run succeeded, one metrics record per rank, and
/// each rank's log line says the record's numbers (the counts themselves
/// are checked against a closed form by
/// `kernel_counts_equal_the_crossings_of_an_axis_view`).
fn render(ranks: usize, dataset: &str, args: &[&str]) -> Run {
    let dir = tempfile::tempdir().unwrap();
    let (raw, png, jsonl) = (dir.path().join("o.npy"), dir.path().join("o.png"), dir.path().join("m.jsonl"));
    let (raws, pngs, jsonls) = (raw.display().to_string(), png.display().to_string(), jsonl.display().to_string());
    let mut a = vec!["render", dataset];
    a.extend_from_slice(args);
    a.extend(["--threads", "1", "--raw", raws.as_str(), "-o", pngs.as_str(), "--metrics", jsonls.as_str()]);
    let run = run_bounded(brickcast_cmd(ranks, &a), 300.0);
    assert_eq!(run.code, Some(0), "-np {ranks} {a:?}: {}", run.stderr);
    let recs: Vec<serde_json::Value> =
        std::fs::read_to_string(&jsonl).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(recs.len(), ranks.max(1), "one metrics record per rank: {recs:?}");
    let n = |r: &serde_json::Value, k: &str| r[k].as_u64().unwrap_or_else(|| panic!("record without {k}: {r}"));
    let counts: Vec<Counts> = recs
        .iter()
        .enumerate()
        .map(|(i, r)| {
            assert_eq!(n(r, "rank"), i as u64);
            let c = Counts {
                samples: n(r, "samples"),
                crossings: n(r, "crossings_sampled"),
                cells_skipped: n(r, "cells_skipped"),
                bricks_skipped: n(r, "bricks_skipped"),
                rays_stopped: n(r, "rays_stopped"),
            };
            let line = format!(
                "rank {i}: kernel sampled {} cell crossings ({} samples); skipped as empty {} cell crossings and {} brick visits; {} rays stopped early",
                c.crossings, c.samples, c.cells_skipped, c.bricks_skipped, c.rays_stopped
            );
            assert!(run.stderr.contains(&line), "the log should say '{line}' as the metrics do: {}", run.stderr);
            c
        })
        .collect();
    let (shape, vals) = read_npy(&raw);
    Run { bytes: std::fs::read(&raw).unwrap(), shape, raw: vals, ranks: counts }
}

/// Per channel (R, G, B, A) the largest |a - b| over the pixels.
fn max_diff(a: &Run, b: &Run) -> [f64; 4] {
    assert_eq!(a.shape, b.shape);
    let mut d = [0.0f64; 4];
    for (i, (x, y)) in a.raw.iter().zip(&b.raw).enumerate() {
        d[i % 4] = d[i % 4].max((x - y).abs());
    }
    d
}

/// Whether every pixel of `a` is within `eps` of `reference` in every
/// channel, allowing the float32 rounding of the stored values (two
/// half-ulps of the value); the first pixel that is not, otherwise.
fn within(a: &Run, reference: &Run, eps: f64) -> Result<(), String> {
    for (i, (x, y)) in a.raw.iter().zip(&reference.raw).enumerate() {
        let slack = f32::EPSILON as f64 * y.abs().max(x.abs());
        if (x - y).abs() > eps + slack {
            return Err(format!("value {i} (channel {}): {x} vs {y}, |d| = {:e} > {eps:e}", i % 4, (x - y).abs()));
        }
    }
    Ok(())
}

fn pixels(r: &Run) -> u64 {
    (r.shape[0] * r.shape[1]) as u64
}

/// A thick render without termination (`full`), with `--termination 1e-4`
/// (`loose`) and with the default (1e-7): no ray stopped without it, most
/// rays stopped with either, crossings saved, and each within its bound of
/// the full render (1e-4 changing something).
fn termination_within_its_bounds(name: &str, full: &Run, loose: &Run, default: &Run) {
    let (f, l, d) = (full.total(), loose.total(), default.total());
    let n = pixels(full);
    assert_eq!(f.rays_stopped, 0, "{name}: --no-early-termination stopped rays: {f:?}");
    assert!(l.rays_stopped >= n * 9 / 10, "{name}: most rays should go opaque: {} of {n} stopped", l.rays_stopped);
    assert!(
        l.crossings * 10 < f.crossings * 7,
        "{name}: termination should save crossings: {} of {}",
        l.crossings,
        f.crossings
    );
    within(loose, full, 1e-4).unwrap_or_else(|e| panic!("{name}: --termination 1e-4 against the full render: {e}"));
    assert!(max_diff(loose, full).iter().any(|&x| x > 0.0), "{name}: --termination 1e-4 changed nothing");
    assert!(d.rays_stopped >= n * 9 / 10 && d.crossings < f.crossings, "{name}: default threshold: {d:?} vs {f:?}");
    within(default, full, 1e-7).unwrap_or_else(|e| panic!("{name}: default termination, its own bound 1e-7: {e}"));
}

/// Skipping on (`with`) against off (`without`), both without early
/// termination: the same image to the bit, something skipped, nothing
/// skipped when off, and the crossings accounted for: every cell skipped
/// inside a brick is a crossing the full run sampled; the crossings of a
/// skipped brick are not counted anywhere, so the full run sampled at least
/// one more per skipped brick visit (a visit is a positive length of the
/// ray inside the brick). Returns the counts (with, without).
fn skipping_is_exact(name: &str, dataset: &str, args: &[&str]) -> (Counts, Counts) {
    let on = render(0, dataset, &[args, &["--no-early-termination"]].concat());
    let off = render(0, dataset, &[args, &["--no-early-termination", "--no-skip-empty"]].concat());
    let (w, wo) = (on.total(), off.total());
    println!(
        "{name}: skipping: {} crossings sampled + {} cells skipped ({} brick visits skipped) vs {} crossings without: {:.1}% of the crossings saved",
        w.crossings,
        w.cells_skipped,
        w.bricks_skipped,
        wo.crossings,
        100.0 * (1.0 - w.crossings as f64 / wo.crossings as f64)
    );
    assert!(
        on.bytes == off.bytes,
        "{name}: skipping changed the image (max |d| per channel {:?})",
        max_diff(&on, &off)
    );
    assert!(w.cells_skipped + w.bricks_skipped > 0, "{name}: nothing was skipped: {w:?}");
    assert_eq!((wo.cells_skipped, wo.bricks_skipped), (0, 0), "{name}: --no-skip-empty skipped: {wo:?}");
    assert_eq!((w.rays_stopped, wo.rays_stopped), (0, 0), "{name}: --no-early-termination stopped rays");
    assert!(w.crossings > 0, "{name}: the support holds data, something must be sampled: {w:?}");
    if w.bricks_skipped == 0 {
        assert_eq!(w.crossings + w.cells_skipped, wo.crossings, "{name}: with {w:?}, without {wo:?}");
    } else {
        assert!(
            w.crossings + w.cells_skipped + w.bricks_skipped <= wo.crossings,
            "{name}: skipped bricks hide at least one crossing per visit: with {w:?}, without {wo:?}"
        );
    }
    (w, wo)
}

#[test]
fn skipping_empty_space_is_bit_identical_and_its_counts_add_up() {
    let Some(amr3) = shared_path(AMR3) else { return };
    let amr3 = amr3.display().to_string();
    let Some(enzo) = shared_path(ENZO) else { return };
    let enzo = enzo.display().to_string();
    let view = ["--resolution", "128", "--log"];
    // amr3 (log10 in [-4.0, 0.0]), support [-3.5, 0.1]: only cells are
    // skipped (every brick holds values inside), so the identity is exact.
    let tf = "step lo=-3.5 hi=0.1 rgba=1/0.6/0.3/1";
    let (w, _) = skipping_is_exact("amr3 cells", &amr3, &[&view[..], &["--bounds", "-4,0.1", "--tf", tf]].concat());
    assert!(w.cells_skipped > 0 && w.bricks_skipped == 0, "amr3 [-3.5, 0.1]: cells, not bricks: {w:?}");
    // amr3, support [-1.5, 0.1]: the outer bricks go whole.
    let tf = "step lo=-1.5 hi=0.1 rgba=1/0.6/0.3/1";
    let (w, _) = skipping_is_exact("amr3 bricks", &amr3, &[&view[..], &["--bounds", "-4,0.1", "--tf", tf]].concat());
    assert!(w.cells_skipped > 0 && w.bricks_skipped > 0, "amr3 [-1.5, 0.1]: {w:?}");
    // Enzo DD0018 (log10 in [-1.9, 3.0]), only the densest values.
    let tf = "step lo=0.5 hi=3.1 rgba=1/0.6/0.3/1";
    let (w, _) = skipping_is_exact("enzo", &enzo, &[&view[..], &["--bounds", "-2,3.1", "--tf", tf]].concat());
    assert!(w.bricks_skipped > 0, "enzo [0.5, 3.1]: {w:?}");
    // The demo (log10 in [-3.7, 2.1]), the galaxy's core.
    let tf = "step lo=0 hi=2.2 rgba=1/0.6/0.3/1";
    let (w, _) = skipping_is_exact("demo", "demo", &[&view[..], &["--tf", tf]].concat());
    assert!(w.bricks_skipped > 0, "demo [0, 2.2]: {w:?}");
    // With early termination on (an opaque grey core, so rays do stop),
    // skipping still leaves the image bit-identical: a ray stops after the
    // same sampled crossing either way.
    let thick =
        [&view[..], &["--bounds", "-4,0.1", "--grey-opacity", "--tf", "step lo=-1.5 hi=0.1 rgba=4/2/1/100"]].concat();
    let on = render(0, &amr3, &thick);
    let off = render(0, &amr3, &[&thick[..], &["--no-skip-empty"]].concat());
    let (w, wo) = (on.total(), off.total());
    assert!(w.rays_stopped > 0 && w.rays_stopped == wo.rays_stopped, "the same rays stop: with {w:?}, without {wo:?}");
    assert!(w.cells_skipped > 0 && w.bricks_skipped > 0, "{w:?}");
    assert!(on.bytes == off.bytes, "skipping changed a terminated render (max |d| {:?})", max_diff(&on, &off));
}

/// amr3 through its middle (every ray crosses at least 0.6 of the cube),
/// grey opacity 100 per code length over the whole range: every ray goes
/// opaque. The colour peaks at 4, so the kernel stops at T < eps/4 and what
/// it leaves out is below eps in R too (stopping at T < eps would leave up
/// to 4 eps out in R). A ds <= 100 x 0.0156 sqrt(3) / 5 < 1, as the bound needs.
const THICK: [&str; 12] = [
    "--resolution",
    "128",
    "--width",
    "0.6",
    "--log",
    "--bounds",
    "-4,0.1",
    "--grey-opacity",
    "--tf",
    "step lo=-4 hi=0.1 rgba=4/2/1/100",
    "--samples-per-cell",
    "5",
];

#[test]
fn early_termination_of_a_thick_grey_render_stays_within_eps() {
    let Some(amr3) = shared_path(AMR3) else { return };
    let amr3 = amr3.display().to_string();
    let full = render(0, &amr3, &[&THICK[..], &["--no-early-termination"]].concat());
    let loose = render(0, &amr3, &[&THICK[..], &["--termination", "1e-4"]].concat());
    let default = render(0, &amr3, &THICK);
    let (f, l, d) = (full.total(), loose.total(), default.total());
    let n = pixels(&full);
    let saved = |c: &Counts| 100.0 * (1.0 - c.crossings as f64 / f.crossings as f64);
    println!(
        "amr3 thick grey {n} px: {} crossings without termination; --termination 1e-4: {} ({:.1}% saved, {} rays stopped, max |d| {:?}); default 1e-7: {} ({:.1}% saved, {} rays stopped, max |d| {:?})",
        f.crossings,
        l.crossings,
        saved(&l),
        l.rays_stopped,
        max_diff(&loose, &full),
        d.crossings,
        saved(&d),
        d.rays_stopped,
        max_diff(&default, &full)
    );
    // Nothing is empty here: the counts differ by termination alone.
    assert_eq!((l.cells_skipped, l.bricks_skipped, f.cells_skipped, f.bricks_skipped), (0, 0, 0, 0));
    termination_within_its_bounds("amr3 thick grey", &full, &loose, &default);
}

#[test]
fn under_mpi_termination_stays_within_2_eps_and_skipping_is_bit_identical() {
    let Some(amr3) = shared_path(AMR3) else { return };
    let amr3 = amr3.display().to_string();
    let Some(enzo) = shared_path(ENZO) else { return };
    let enzo = enzo.display().to_string();
    // Termination is per rank: each rank stops its own part of a ray, so
    // the composited image is within 2 eps of the single-rank full render
    // (and composites round as any distributed image does).
    let full = render(0, &amr3, &[&THICK[..], &["--no-early-termination"]].concat());
    let p3 = render(3, &amr3, &[&THICK[..], &["--termination", "1e-4"]].concat());
    let (f, t) = (full.total(), p3.total());
    println!(
        "amr3 thick grey, 3 ranks, --termination 1e-4: {} crossings (per rank {:?}) vs {} on one rank without termination, {} rays stopped over the ranks, max |d| {:?}",
        t.crossings,
        p3.ranks.iter().map(|c| c.crossings).collect::<Vec<_>>(),
        f.crossings,
        t.rays_stopped,
        max_diff(&p3, &full)
    );
    within(&p3, &full, 2e-4).unwrap_or_else(|e| panic!("-np 3 --termination 1e-4 against one rank's full render: {e}"));
    assert!(t.rays_stopped > 0 && t.crossings < f.crossings, "the ranks should stop rays: {:?}", p3.ranks);
    // Skipping on 3 ranks: the same image to the bit as without, on every
    // rank's counts the skipped cells are crossings the full run sampled.
    let view = ["--resolution", "128", "--log", "--bounds", "-2,3.1", "--tf", "step lo=0.5 hi=3.1 rgba=1/0.6/0.3/1"];
    let on = render(3, &enzo, &[&view[..], &["--no-early-termination"]].concat());
    let off = render(3, &enzo, &[&view[..], &["--no-early-termination", "--no-skip-empty"]].concat());
    let (w, wo) = (on.total(), off.total());
    println!(
        "enzo, 3 ranks, skipping: {} crossings + {} cells skipped ({} brick visits) vs {} without",
        w.crossings, w.cells_skipped, w.bricks_skipped, wo.crossings
    );
    assert!(on.bytes == off.bytes, "-np 3: skipping changed the image (max |d| {:?})", max_diff(&on, &off));
    assert!(on.ranks.iter().all(|c| c.cells_skipped + c.bricks_skipped > 0), "every rank skips: {:?}", on.ranks);
    assert!(off.ranks.iter().all(|c| c.cells_skipped + c.bricks_skipped == 0), "{:?}", off.ranks);
    assert!(w.crossings + w.cells_skipped + w.bricks_skipped <= wo.crossings, "with {w:?}, without {wo:?}");
    assert!(w.crossings > 0);
}

#[test]
fn a_default_render_stops_no_ray_and_is_unchanged_by_termination() {
    let Some(amr3) = shared_path(AMR3) else { return };
    let amr3 = amr3.display().to_string();
    let Some(enzo) = shared_path(ENZO) else { return };
    let enzo = enzo.display().to_string();
    for (name, ds) in [("demo", "demo"), ("amr3", amr3.as_str()), ("enzo", enzo.as_str())] {
        let on = render(0, ds, &["--resolution", "128"]);
        let off = render(0, ds, &["--resolution", "128", "--no-early-termination"]);
        let (t, f) = (on.total(), off.total());
        println!(
            "{name} default render: {} crossings with early termination, {} without ({:.1}% saved), {} rays stopped",
            t.crossings,
            f.crossings,
            100.0 * (1.0 - t.crossings as f64 / f.crossings as f64),
            t.rays_stopped
        );
        // The default TF is 8 inferno layers with yt's per-channel
        // absorption: no channel goes near opaque.
        assert_eq!(t.rays_stopped, 0, "{name}: a default render should stop no ray: {t:?}");
        assert_eq!(t.crossings, f.crossings, "{name}");
        assert!(on.bytes == off.bytes, "{name}: termination changed the image (max |d| {:?})", max_diff(&on, &off));
    }
}

/// A multivariate function (`--tf-file`) in a temporary directory.
fn mv_file(dir: &tempfile::TempDir, name: &str, toml: &str) -> String {
    let p = dir.path().join(name);
    std::fs::write(&p, toml).unwrap();
    p.display().to_string()
}

#[test]
fn multivariate_skipping_is_bit_identical_and_its_counts_add_up() {
    let Some(amr3) = shared_path(AMR3) else { return };
    let amr3 = amr3.display().to_string();
    let Some(enzo) = shared_path(ENZO) else { return };
    let enzo = enzo.display().to_string();
    let dir = tempfile::tempdir().unwrap();
    let view = ["--resolution", "128"];
    // amr3 (log10 in [-4.0, 0.0]): R and A read table 0 (log density in
    // [-1.5, 0.1]); G and B table 1, a Gaussian of log density weighted by
    // the linear density and by table 0. Every table is 0 below -1.5, so
    // the outer bricks go whole and cells inside the rest.
    let amr = mv_file(
        &dir,
        "amr3.toml",
        "fields = [{ field = \"density\", log = true }, { field = \"density\", log = false }]\n\
         channels = [0, 1, 1, 0, 0, 0]\n\
         [[table]]\nfield = 0\nbounds = [-4.0, 0.1]\nops = \"step lo=-1.5 hi=0.1 h=3\"\n\
         [[table]]\nfield = 0\nbounds = [-4.0, 0.1]\nops = \"gaussian x=-0.5 w=0.2 h=20\"\nweight_field = 1\nweight_table = 0\n",
    );
    let (w, _) = skipping_is_exact("amr3 multivariate", &amr3, &[&view[..], &["--tf-file", &amr]].concat());
    assert!(w.cells_skipped > 0 && w.bricks_skipped > 0, "amr3 multivariate [-1.5, 0.1]: {w:?}");
    // The same with grey opacity (A absorbs for all) and a light.
    let grey = std::fs::read_to_string(&amr).unwrap().replacen("fields", "grey_opacity = true\nfields", 1);
    let grey = mv_file(&dir, "grey.toml", &grey);
    let lit = [&view[..], &["--tf-file", &grey, "--light", "--light-dir", "1,1,1"]].concat();
    let (w, _) = skipping_is_exact("amr3 multivariate grey lit", &amr3, &lit);
    assert!(w.cells_skipped > 0 && w.bricks_skipped > 0, "amr3 grey lit: {w:?}");
    // Enzo DD0018: R and B read log density in [0.5, 3.1], G log
    // temperature weighted by that table: only the dense gas emits.
    let enz = mv_file(
        &dir,
        "enzo.toml",
        "fields = [{ field = \"Density\", log = true }, { field = \"Temperature\", log = true }]\n\
         channels = [0, 1, 0, 0, 0, 0]\n\
         [[table]]\nfield = 0\nbounds = [-2.0, 3.1]\nops = \"step lo=0.5 hi=3.1 h=1\"\n\
         [[table]]\nfield = 1\nbounds = [2.0, 7.2]\nops = \"step lo=3 hi=7.2 h=0.5\"\nweight_table = 0\n",
    );
    let (w, _) = skipping_is_exact("enzo multivariate", &enzo, &[&view[..], &["--tf-file", &enz]].concat());
    assert!(w.bricks_skipped > 0, "enzo multivariate [0.5, 3.1]: {w:?}");
}

#[test]
fn multivariate_termination_stays_within_eps_and_never_stops_grey_rays() {
    let Some(amr3) = shared_path(AMR3) else { return };
    let amr3 = amr3.display().to_string();
    let dir = tempfile::tempdir().unwrap();
    // THICK's view with a multivariate function: every channel emits and
    // absorbs 100 per code length over the whole range (per-channel
    // absorption: what a stopped ray leaves out is at most T per channel).
    let thick = "fields = [{ field = \"density\", log = true }]\n\
                 [[table]]\nfield = 0\nbounds = [-4.0, 0.1]\nops = \"step lo=-4 hi=0.1 h=100\"\n";
    let mv = mv_file(&dir, "thick.toml", thick);
    let view = [&THICK[..4], &["--tf-file", &mv, "--samples-per-cell", "5"]].concat();
    let full = render(0, &amr3, &[&view[..], &["--no-early-termination"]].concat());
    let loose = render(0, &amr3, &[&view[..], &["--termination", "1e-4"]].concat());
    let default = render(0, &amr3, &view);
    let (f, l, d) = (full.total(), loose.total(), default.total());
    let n = pixels(&full);
    println!(
        "amr3 thick multivariate {n} px: {} crossings without termination; 1e-4: {} ({} rays stopped, max |d| {:?}); default: {} ({} stopped, max |d| {:?})",
        f.crossings,
        l.crossings,
        l.rays_stopped,
        max_diff(&loose, &full),
        d.crossings,
        d.rays_stopped,
        max_diff(&default, &full)
    );
    termination_within_its_bounds("amr3 thick multivariate", &full, &loose, &default);
    // Grey opacity takes emission and absorption from independent tables
    // (no bound on what a ray behind an opaque point gathers): no ray stops,
    // though the same rays go opaque.
    let grey = mv_file(&dir, "grey.toml", &format!("grey_opacity = true\n{thick}"));
    let g = render(0, &amr3, &[&THICK[..4], &["--tf-file", &grey, "--samples-per-cell", "5"]].concat());
    assert_eq!(g.total().rays_stopped, 0, "a grey multivariate render stopped rays: {:?}", g.total());
    assert_eq!(g.total().crossings, f.crossings, "the grey render samples every crossing");
}

/// A bad `--termination` fails alone: one line naming the flag, a clean
/// non-zero exit, nothing written.
fn refused(args: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let (png, raw) = (dir.path().join("o.png").display().to_string(), dir.path().join("o.npy").display().to_string());
    let mut a = vec!["render", "demo", "--resolution", "16"];
    a.extend_from_slice(args);
    a.extend(["-o", png.as_str(), "--raw", raw.as_str()]);
    let run = run_bounded(brickcast_cmd(0, &a), 60.0);
    assert!(run.failed_cleanly(), "{args:?}: exit {:?}: {}", run.code, run.stderr);
    let lines: Vec<&str> = run.stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{args:?}: one line, got {lines:?}");
    assert!(lines[0].starts_with("error") && lines[0].contains("--termination"), "{args:?}: {}", lines[0]);
    assert!(listing(dir.path()).is_empty(), "{args:?}: wrote {:?}", listing(dir.path()));
}

#[test]
fn termination_outside_0_1_is_refused_by_name() {
    for v in ["0", "1", "nan", "NaN", "inf", "2", "0.0"] {
        refused(&["--termination", v]);
    }
    refused(&["--termination=-1"]);
    refused(&["--termination=-1e-7"]);
}

/// `--termination -1` as two words: clap takes `-1` for a flag unless the
/// argument allows negative numbers, and the message would not name
/// `--termination`.
#[test]
fn a_negative_termination_is_refused_by_name() {
    refused(&["--termination", "-1"]);
    refused(&["--termination", "-0.5"]);
}

/// The kernel's counts against an independent count: a uniform N^3 grid
/// viewed along z by R x R parallel rays that all cross the whole domain,
/// with nothing skipped or stopped, crosses exactly R^2 N cells and takes
/// that many times --samples-per-cell samples, on one rank or three.
#[test]
fn kernel_counts_equal_the_crossings_of_an_axis_view() {
    let dir = tempfile::tempdir().unwrap();
    for (n, res, spc, ranks) in [(8usize, 16usize, 5u64, 0usize), (12, 20, 3, 0), (8, 16, 7, 3)] {
        let f = dir.path().join(format!("u{n}.h5"));
        uniform_file(&f, n, &|x, y, z| 1.0 + x + 2.0 * y + 3.0 * z);
        let (r, spcs) = (res.to_string(), spc.to_string());
        let args = [
            "--normal",
            "0,0,1",
            "--north",
            "0,1,0",
            "--center",
            "0.5,0.5,0.5",
            "--width",
            "1",
            "--depth",
            "2",
            "--resolution",
            r.as_str(),
            "--samples-per-cell",
            spcs.as_str(),
            "--no-skip-empty",
            "--no-early-termination",
        ];
        let run = render(ranks, f.to_str().unwrap(), &args);
        let t = run.total();
        let expect = (res * res * n) as u64;
        assert_eq!(t.crossings, expect, "{n}^3 at {res}^2 on {ranks} rank(s): {t:?}");
        assert_eq!(t.samples, spc * expect, "{n}^3 at {res}^2, {spc} samples per cell: {t:?}");
        assert_eq!((t.cells_skipped, t.bricks_skipped, t.rays_stopped), (0, 0, 0), "{t:?}");
    }
}
