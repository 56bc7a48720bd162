"""brickcast against yt 4.4.3 on the yt harness's scenes: times and agreement.

Run it through bench/compare_yt.sh (which finds or makes the yt venv); this
file is the Python half and runs under the venv's python:

  python bench/compare_yt.py [--datasets u128,u256,amr3] [--threads 1,2]
      [--resolution 512] [--big-proj 2048] [--reps 3] [--out target/compare-yt]
      [--bin target/release/brickcast] [--harness ../shared/reference/yt-harness]

For every (dataset, threads) it starts one yt process (OMP_NUM_THREADS=T and
num_threads=T, as the harness's render.py is run) that loads the data once
and runs the harness's own scene code (render.py: do_projection, do_vr with
the "vr" configuration) through the harness's timing (render.py: run_series:
one cold call, then warm calls, median of --reps quiet ones, up to
--extra-tries replacements for calls disturbed by other load). Then it runs
brickcast --reps times per scene (1 process, --threads T, no MPI) with
--metrics and --raw, and compares the arrays:

* volume render ("vr"): yt's Scene.render() V (Nx, Ny, 4) -> S = V.swapaxes(0, 1)
  (mapping "scene", same normal: exact for grey_opacity=False), against
  `brickcast render --no-ghost --path-unit depth --samples-per-cell 10
  --tf "table file=<ref>_vr_rgba_params.json"`;
* projection ("proj"): yt.off_axis_projection P (Nx, Ny) -> S = P[::-1, ::-1].T
  (mapping "offaxis"), against `brickcast project`;

both with width W N/(N-1) (yt spaces pixels by W/(N-1)) and depth W, as
tests/integration/yt_reference.rs does. Agreement = max |brickcast - S| over
the image / max |S|, per channel; PASS when every channel is below --tol.

The internal mode `yt-worker` is the yt process (not meant to be run by hand).
"""

import argparse
import datetime
import hashlib
import json
import os
import platform
import resource
import shlex
import shutil
import statistics
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)


def busy_cpu_s():
    """System-wide busy CPU seconds (all cores), as render.py counts them."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    user, nice, system, idle, iowait, irq, softirq, steal = v[:8]
    return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")


# ---------------------------------------------------------------------------
# yt worker: one process per (dataset, threads), run with OMP_NUM_THREADS=T
# ---------------------------------------------------------------------------


def yt_projection(ds, args, comm, res, pc, R):
    """render.py's do_projection, call for call (its own copy cannot run below
    257^2: it records the value of pixel [256, 256]), timed by its run_series."""
    import yt

    field = ("stream", pc.FIELD_NAME)
    center = ds.arr(pc.CENTER, "code_length")
    width = ds.quan(pc.WIDTH_UNITARY, "unitary")
    kw = dict(weight=None, north_vector=np.array(pc.NORTH), num_threads=args.threads, method="integrate",
              no_ghost=False, interpolated=False, depth=None)

    def call():
        return yt.off_axis_projection(ds, center, np.array(pc.NORMAL), width, res, field, **kw)

    img, timing = R.run_series(comm, call, args)
    return np.asarray(img.d, dtype=np.float64), timing


def yt_worker(a):
    sys.path.insert(0, a.harness)
    import peer_common as pc  # noqa: E402  (the harness's scene definitions)
    import render as R  # noqa: E402  (the harness's scene code and timing)
    import yt

    yt.set_log_level(40)
    ns = argparse.Namespace(dataset=a.dataset, threads=a.threads, repeats=a.reps, extra_tries=a.extra_tries,
                            max_other_frac=a.max_other_frac, probe_overhead=False)
    comm = R.Comm(False)
    t0 = time.perf_counter()
    ds = pc.load_into_yt(a.path)  # HDF5 read + yt stream load + index, as render.py times it
    load_s = time.perf_counter() - t0
    out = {"dataset": a.dataset, "threads": a.threads, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
           "yt_version": yt.__version__, "numpy_version": np.__version__, "load_s": load_s, "scenes": {}}
    os.makedirs(a.arrays, exist_ok=True)
    # render.py's order: projection(s) first, then the volume render
    for res in [int(r) for r in a.proj_res.split(",") if r]:
        arr, tim = yt_projection(ds, ns, comm, res, pc, R)
        key = f"proj_{res}"
        path = os.path.join(a.arrays, f"yt_{a.dataset}_{key}_t{a.threads}.npy")
        np.save(path, arr)
        out["scenes"][key] = {"timing": tim, "array": path, "shape": list(arr.shape)}
    if a.vr_res > 0:
        res = (a.vr_res, a.vr_res)
        pc.RESOLUTION = res
        arr, params, tim, _sc = R.do_vr(ds, ns, comm, "vr", resolution=res)
        key = f"vr_{a.vr_res}"
        path = os.path.join(a.arrays, f"yt_{a.dataset}_{key}_t{a.threads}.npy")
        np.save(path, arr)
        cam = params["camera"]
        out["scenes"][key] = {"timing": tim, "array": path, "shape": list(arr.shape),
                              "tf_tables": params["transfer_function"]["tables"],
                              "tf_x_bounds": params["transfer_function"]["x_bounds_log10"],
                              "grey_opacity": params["grey_opacity"], "no_ghost": params["no_ghost"],
                              "n_samples": params["n_samples_per_cell_crossing"], "lens": params["lens"],
                              "camera": {"focus": cam["focus"], "width_code_length": cam["width_code_length"],
                                         "unit_vectors_east_north_normal": cam["unit_vectors_east_north_normal"]}}
    with open(a.json, "w") as f:
        json.dump(out, f, indent=1)


# ---------------------------------------------------------------------------
# yt -> standard convention (CONVENTIONS.md section 3, tests/integration/yt_reference.rs)
# ---------------------------------------------------------------------------


def yt_to_standard(arr, mapping):
    """S[row, col(, ch)] from a yt array of shape (Nx, Ny(, ch))."""
    if mapping == "offaxis":  # S[r, c] = P[Nx-1-c, Ny-1-r]
        return arr[::-1, ::-1].T
    if mapping == "scene":  # S[r, c] = V[c, r]
        return arr.swapaxes(0, 1)
    raise ValueError(mapping)


def agreement(ours, ref):
    """Per channel: max |ours - ref| / max |ref| (yt_reference.rs: max_rel_to_peak)."""
    if ref.ndim == 2:
        ref, ours = ref[..., None], ours[..., None]
    errs = []
    for c in range(ref.shape[-1]):
        peak = float(np.abs(ref[..., c]).max())
        err = float(np.abs(ours[..., c].astype(np.float64) - ref[..., c]).max())
        errs.append(err / peak if peak > 0 else err)
    return errs


def floored_relative(ours, ref):
    """The projection tests' measure: max |o - y| / max(|y|, 1e-6 peak)."""
    peak = float(np.abs(ref).max())
    return float((np.abs(ours.astype(np.float64) - ref) / np.maximum(np.abs(ref), 1e-6 * peak)).max())


# ---------------------------------------------------------------------------
# orchestration
# ---------------------------------------------------------------------------


def fmt_vec(v):
    return ",".join(repr(float(x)) for x in v)


def wait_quiet(a):
    """The harness's wait_quiet.py: until 2 windows of 3 s have other load < 10%, at most --quiet-wait s."""
    if a.quiet_wait > 0:
        subprocess.run([sys.executable, os.path.join(a.harness, "wait_quiet.py"), "--max-wait", str(a.quiet_wait)], check=True)


def run_brickcast(cmd, metrics, reps, log):
    """Run `cmd` reps times, one at a time. Returns per-run wall, render phase, totals."""
    runs = []
    for _ in range(reps):
        if os.path.exists(metrics):
            os.remove(metrics)
        ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        b0 = busy_cpu_s()
        t0 = time.perf_counter()
        p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**os.environ, "NO_COLOR": "1"})
        wall = time.perf_counter() - t0
        b1 = busy_cpu_s()
        ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
        log.write("$ " + shlex.join(cmd) + "\n" + p.stdout + f"# rc={p.returncode} wall={wall:.4f}s\n")
        log.flush()
        if p.returncode != 0:
            raise RuntimeError(f"brickcast failed (rc={p.returncode}): {shlex.join(cmd)}\n{p.stdout[-2000:]}")
        with open(metrics) as f:
            rec = json.loads(f.readline())
        other = max(b1 - b0 - cpu, 0.0)
        runs.append({"wall_s": wall, "cpu_s": cpu, "phases_s": rec["phases_s"], "other_frac": round(other / (wall * (os.cpu_count() or 1)), 3),
                     "record": rec})
    return runs


def machine_info():
    cpu = "?"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    mem = "?"
    try:
        with open("/proc/meminfo") as f:
            mem = f"{int(f.readline().split()[1]) / 2**20:.1f} GiB"
    except OSError:
        pass
    return {"host": platform.node(), "cpu": cpu, "cores": os.cpu_count(), "memory": mem,
            "kernel": platform.release(), "python": platform.python_version()}


def git_rev():
    def g(*args):
        return subprocess.run(["git", "-C", REPO, *args], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True).stdout.strip()

    rev = g("rev-parse", "--short=12", "HEAD") or "unknown"
    return rev + ("-dirty" if g("status", "--porcelain", "--untracked-files=no") else "")


def file_sha(path, n=16):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:n]


def ensure_data(a, notes):
    """Path of each dataset's HDF5 file; u256 is generated with gen_data.py when the shared folder lacks it."""
    paths = {}
    shared_data = os.path.join(a.shared, "reference", "data")
    gen_dir = os.path.join(a.out, "data")
    for name in a.datasets:
        p = os.path.join(shared_data, f"{name}.h5")
        if not os.path.exists(p):
            p = os.path.join(gen_dir, f"{name}.h5")
        man = os.path.join(gen_dir, "DATA_MANIFEST.json")
        if not os.path.exists(p):
            gen = os.path.join(a.harness, "gen_data.py")
            print(f"== {name}.h5 is not in {shared_data}: generating it with {gen} into {gen_dir}", flush=True)
            subprocess.run([sys.executable, gen, "--data-dir", gen_dir, "--manifest", man], check=True)
        if p.startswith(gen_dir + os.sep) and not os.path.exists(man):
            notes.append(f"{p} has no {man} beside it: not checked against the shared hashes")
        elif p.startswith(gen_dir + os.sep) and not any(n.startswith("gen_data.py") for n in notes):
            # the generator is deterministic: its u128/amr3 must match the shared files' hashes
            shared_man = json.load(open(os.path.join(a.shared, "reference", "DATA_MANIFEST.json")))["files"]
            ours = json.load(open(man))
            for k in ("u128", "amr3"):
                want = [g["sha256_f64le"] for g in shared_man.get(f"data/{k}.h5", {}).get("grids", [])]
                got = [g["sha256_f64le"] for g in ours.get(k, {}).get("grids", [])]
                ok = bool(want) and want == got
                notes.append(f"gen_data.py's {k} grids {'match' if ok else 'DO NOT match'} the shared DATA_MANIFEST.json hashes "
                             f"(so the generated {name}.h5 in {os.path.relpath(gen_dir, REPO)} comes from the same generator as the shared files)")
        if not os.path.exists(p):
            raise SystemExit(f"{name}.h5 not found and not generated")
        paths[name] = os.path.abspath(p)
    return paths


def tf_file_for(a, name):
    d = os.path.join(a.shared, "reference", "yt")
    p = os.path.join(d, f"{name}_vr_rgba_params.json")
    return p if os.path.exists(p) else os.path.join(d, "u128_vr_rgba_params.json")


def orchestrate(a):
    a.datasets = [d for d in a.datasets.split(",") if d]
    a.threads = [int(t) for t in a.threads.split(",") if t]
    a.out = os.path.abspath(a.out)
    a.bin = os.path.abspath(a.bin)
    if not os.access(a.bin, os.X_OK):
        raise SystemExit(f"brickcast binary {a.bin} is missing (build it with cargo build --release)")
    # run a copy, so that a rebuild during the run cannot mix two binaries
    os.makedirs(a.out, exist_ok=True)
    a.bin_orig, a.bin = a.bin, os.path.join(a.out, "brickcast")
    shutil.copy2(a.bin_orig, a.bin)
    sys.path.insert(0, a.harness)
    import peer_common as pc

    arrays = os.path.join(a.out, "arrays")
    os.makedirs(arrays, exist_ok=True)
    log = open(os.path.join(a.out, "brickcast.log"), "w")
    notes = []
    paths = ensure_data(a, notes)
    started = datetime.datetime.now(datetime.timezone.utc)
    rev_start = git_rev()
    rows = []
    yt_info = {}
    bc_rev = None
    center, normal, north, W = pc.CENTER, pc.NORMAL, pc.NORTH, pc.WIDTH_UNITARY  # the harness's view, unitary = code_length on [0,1]^3
    for name in a.datasets:
        h5 = paths[name]
        proj_res = [a.resolution] + ([a.big_proj] if name == "u128" and a.big_proj and a.big_proj != a.resolution else [])
        tfp = tf_file_for(a, name)
        tf_ref = json.load(open(tfp))["transfer_function"]
        for T in a.threads:
            wj = os.path.join(a.out, f"yt_{name}_t{T}.json")
            cmd = [sys.executable, os.path.abspath(__file__), "yt-worker", "--harness", a.harness, "--dataset", name,
                   "--path", h5, "--threads", str(T), "--reps", str(a.reps), "--extra-tries", str(a.extra_tries),
                   "--max-other-frac", str(a.max_other_frac), "--vr-res", str(a.resolution),
                   "--proj-res", ",".join(map(str, proj_res)), "--arrays", arrays, "--json", wj]
            wait_quiet(a)
            print(f"== yt {name} threads={T}: load, proj {proj_res}, vr {a.resolution}", flush=True)
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, env={**os.environ, "OMP_NUM_THREADS": str(T)})
            print(f"   yt done in {time.perf_counter() - t0:.1f} s", flush=True)
            yw = json.load(open(wj))
            yt_info = {"yt_version": yw["yt_version"], "numpy_version": yw["numpy_version"]}
            scenes = [("vr", a.resolution)] + [("proj", r) for r in proj_res]
            wait_quiet(a)
            for kind, res in scenes:
                ys = yw["scenes"][f"{kind}_{res}"]
                wh = W * res / (res - 1)  # yt spaces pixels by W/(N-1): standard width W N/(N-1), depth W
                tag = f"{name}_{kind}_{res}_t{T}"
                raw = os.path.join(arrays, f"bc_{tag}.npy")
                met = os.path.join(a.out, f"bc_{tag}.jsonl")
                cam = ["--center", fmt_vec(center), "--normal", fmt_vec(normal), "--north", fmt_vec(north),
                       "--width", f"{wh!r},{wh!r}", "--depth", repr(float(W)), "--resolution", f"{res}x{res}"]
                if kind == "vr":
                    # the scene the yt worker rendered must be the one we render
                    note = check_vr_scene(ys, tf_ref, W, center, normal)
                    if note:
                        notes.append(f"{tag}: {note}")
                    cmd = [a.bin, "render", h5, *cam, "--log", "--no-ghost", "--path-unit", "depth", "--samples-per-cell", str(ys["n_samples"]),
                           "--tf", f"table file={tfp}"]
                    mapping = "scene"
                else:
                    cmd = [a.bin, "project", h5, *cam, "--method", "integrate"]
                    mapping = "offaxis"
                cmd += ["--threads", str(T), "--raw", raw, "--metrics", met, "-q"]
                print(f"== brickcast {kind} {name} {res}^2 threads={T} x{a.reps}", flush=True)
                runs = run_brickcast(cmd, met, a.reps, log)
                bc_rev = runs[-1]["record"].get("git_revision", bc_rev)
                ours = np.load(raw)
                ref = yt_to_standard(np.load(ys["array"]), mapping)
                if ours.shape != ref.shape:
                    errs, frel = [float("inf")], float("inf")
                    notes.append(f"{tag}: shape {ours.shape} (brickcast) vs {ref.shape} (yt, mapped)")
                else:
                    errs = agreement(ours, ref)
                    frel = floored_relative(ours, ref) if kind == "proj" else None
                yt_t = ys["timing"]
                rows.append({
                    "dataset": name, "kind": kind, "resolution": res, "threads": T,
                    "yt_load_s": yw["load_s"], "yt_cold_s": yt_t["cold"]["wall_s"], "yt_warm_median_s": yt_t["warm_median_wall_s"],
                    "yt_warm_calls_s": [c["wall_s"] for c in yt_t["warm_calls"]], "yt_quiet": yt_t["quiet"],
                    "yt_max_other_frac": max([c["other_frac"] for c in [yt_t["cold"], *yt_t["warm_calls"]]]),
                    "bc_render_s": statistics.median(r["phases_s"]["render"] for r in runs),
                    "bc_wall_s": statistics.median(r["wall_s"] for r in runs),
                    "bc_total_phase_s": statistics.median(r["phases_s"]["total"] for r in runs),
                    "bc_runs": [{k: r[k] for k in ("wall_s", "cpu_s", "phases_s", "other_frac")} for r in runs],
                    "bc_max_other_frac": max(r["other_frac"] for r in runs),
                    "bc_samples": runs[-1]["record"].get("samples"), "bc_command": shlex.join(cmd),
                    "agreement_per_channel": errs, "floored_relative": frel,
                    "pass": all(e < a.tol for e in errs),
                })
                r = rows[-1]
                print(f"   yt {r['yt_warm_median_s']:.3f} s, brickcast render {r['bc_render_s']:.3f} s / wall {r['bc_wall_s']:.3f} s, "
                      f"max|d|/peak {max(errs):.2e} {'PASS' if r['pass'] else 'FAIL'}", flush=True)
    finished = datetime.datetime.now(datetime.timezone.utc)
    rev_end = git_rev()
    if rev_end != rev_start:
        notes.append(f"the repository moved from {rev_start} to {rev_end} during the run (the binary was copied at the start)")
    if bc_rev and rev_start.split("-")[0][:12] != bc_rev.split("-")[0][:12]:
        notes.append(f"the binary reports git {bc_rev}, the repository was at {rev_start}: rebuild to measure the checkout")
    meta = {
        "started_utc": started.strftime("%Y-%m-%d %H:%M:%S"), "finished_utc": finished.strftime("%H:%M:%S"),
        "machine": machine_info(), "git_revision": rev_start, "brickcast_binary": a.bin_orig,
        "brickcast_binary_sha256_16": file_sha(a.bin), "brickcast_binary_mtime": datetime.datetime.fromtimestamp(os.path.getmtime(a.bin)).strftime("%Y-%m-%d %H:%M:%S"),
        "brickcast_git_revision": bc_rev, **yt_info, "harness": os.path.abspath(a.harness), "datasets": paths,
        "command": a.command, "reps": a.reps, "extra_tries": a.extra_tries, "tol": a.tol, "loadavg_at_end": open("/proc/loadavg").read().split()[:3],
    }
    md = markdown(meta, rows, notes, a)
    print()
    print(md)
    with open(os.path.join(a.out, "compare_yt.md"), "w") as f:
        f.write(md)
    with open(os.path.join(a.out, "compare_yt.json"), "w") as f:
        json.dump({"meta": meta, "rows": rows, "notes": notes}, f, indent=1)
    print(f"wrote {os.path.join(a.out, 'compare_yt.md')} and compare_yt.json")
    return 0 if all(r["pass"] for r in rows) else 1


def check_vr_scene(ys, tf_ref, W, center, normal):
    """Differences between the yt worker's scene and what we pass to brickcast, as a note ('' if none)."""
    bad = []
    for k in ("red", "green", "blue", "alpha", "x"):
        d = float(np.abs(np.array(ys["tf_tables"][k]) - np.array(tf_ref["tables"][k])).max())
        if d > 0:
            bad.append(f"TF table {k} differs from the reference params file by {d:.3e}")
    if list(ys["tf_x_bounds"]) != list(tf_ref["x_bounds_log10"]):
        bad.append(f"TF bounds {ys['tf_x_bounds']} vs {tf_ref['x_bounds_log10']}")
    if ys["grey_opacity"] or not ys["no_ghost"] or ys["lens"] != "PlaneParallelLens":
        bad.append(f"scene is grey={ys['grey_opacity']} no_ghost={ys['no_ghost']} lens={ys['lens']}")
    if not np.allclose(ys["camera"]["width_code_length"], [W, W, W], rtol=0, atol=1e-12) or not np.allclose(ys["camera"]["focus"], center, rtol=0, atol=1e-12):
        bad.append(f"camera width {ys['camera']['width_code_length']} focus {ys['camera']['focus']}")
    n = np.array(normal) / np.linalg.norm(normal)
    if not np.allclose(ys["camera"]["unit_vectors_east_north_normal"][2], n, atol=1e-12):
        bad.append(f"normal {ys['camera']['unit_vectors_east_north_normal'][2]}")
    return "; ".join(bad)


def g3(x):
    return f"{x:.3g}" if x >= 0.01 else f"{x:.2g}"


def markdown(meta, rows, notes, a):
    m = meta["machine"]
    L = ["# brickcast vs yt 4.4.3: the yt harness's scenes", ""]
    L.append(f"* date: {meta['started_utc']} to {meta['finished_utc']} UTC")
    L.append(f"* machine: {m['host']}, {m['cpu']}, {m['cores']} cores, {m['memory']}, Linux {m['kernel']} "
             f"(shared: the `other` columns give the CPU used by other processes during the timed calls, as a fraction of the machine)")
    L.append(f"* git: {meta['git_revision']} (binary `{os.path.relpath(meta['brickcast_binary'], REPO)}`, run as a copy in the output folder, reports {meta['brickcast_git_revision']}, "
             f"sha256 {meta['brickcast_binary_sha256_16']}, built {meta['brickcast_binary_mtime']})")
    L.append(f"* yt {meta.get('yt_version')} (numpy {meta.get('numpy_version')}), harness `{meta['harness']}`")
    L.append(f"* command: `{meta['command']}`")
    L.append("")
    L.append("| dataset | kind | pixels | threads | yt load s | yt cold s | yt warm median s | yt other | bc render phase s | bc wall s | bc other "
             "| render ratio: yt warm / bc render | e2e ratio: yt load + call / bc wall | max abs diff / peak | agreement |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        e2e_yt = r["yt_load_s"] + (r["yt_warm_median_s"] if r["kind"] == "proj" else r["yt_cold_s"])
        errs = r["agreement_per_channel"]
        err = ("R,G,B,A " + ", ".join(f"{e:.1e}" for e in errs)) if len(errs) == 4 else f"{errs[0]:.1e}"
        L.append(f"| {r['dataset']} | {r['kind']} | {r['resolution']}² | {r['threads']} | {g3(r['yt_load_s'])} | {g3(r['yt_cold_s'])} "
                 f"| **{g3(r['yt_warm_median_s'])}**{'' if r['yt_quiet'] else ' (busy)'} | {r['yt_max_other_frac']:.2f} "
                 f"| **{g3(r['bc_render_s'])}** | {g3(r['bc_wall_s'])} | {r['bc_max_other_frac']:.2f} "
                 f"| **{r['yt_warm_median_s'] / r['bc_render_s']:.1f}x** | {e2e_yt / r['bc_wall_s']:.1f}x{'' if r['kind'] == 'proj' else ' *'} "
                 f"| {err} | {'PASS' if r['pass'] else 'FAIL'} |")
    L.append("")
    L.append("Definitions:")
    L.append(f"* yt times are the harness's (`render.py: run_series`): `time.perf_counter()` around `Scene.render()` or "
             f"`yt.off_axis_projection(...)` alone, data loaded and `ds.index` built; cold = the first call (for vr it also builds the "
             f"kd-tree bricks), warm median = median of {a.reps} further calls (the quiet ones: a call during which other processes used more than "
             f"{a.max_other_frac:.0%} of the machine is replaced, up to {a.extra_tries} times; `(busy)` = not enough quiet calls; "
             f"before each yt process and each brickcast block the run waited up to {a.quiet_wait:g} s for a quiet machine, harness's wait_quiet.py). "
             f"yt load = HDF5 read + `yt.load_uniform_grid`/`load_amr_grids` + index (`peer_common.load_into_yt`). "
             f"Threads: `OMP_NUM_THREADS=T` and `num_threads=T`, as the harness runs render.py.")
    L.append(f"* brickcast: 1 process, no MPI, `--threads T`, median of {a.reps} runs; render phase = `phases_s.render` from `--metrics` "
             f"(the ray casting, after read+build); wall = the whole process (start, read, bricks, render, write of `--raw`), timed around it.")
    L.append("* render ratio = yt warm median / brickcast render phase (for proj: yt's projection call, which re-reads the grids each call, "
             "vs our projection's render phase).")
    L.append("* e2e ratio = (yt load + yt call) / brickcast whole-process wall; the call is the warm median for proj, and for vr "
             "(marked *) the cold call, which includes building yt's bricks, so both sides start from the file.")
    L.append(f"* agreement = max over pixels |brickcast - yt| / max |yt|, per channel, yt's array mapped to ours as "
             f"tests/integration/yt_reference.rs does (vr: `V.swapaxes(0, 1)`; proj: `P[::-1, ::-1].T`), brickcast's `--raw` float32 "
             f"vs yt's float64; PASS if every channel < {a.tol:g}.")
    L.append("* scenes (the harness's): centre (0.5, 0.5, 0.5), normal (1, 1, 1), north (0, 0, 1), width = depth = 1, plane-parallel; vr: "
             "log10 density, `ColorTransferFunction((-4.5, 0.5), 256, grey_opacity=False)` + 8 viridis layers, 10 samples per cell, no ghost zones "
             "(brickcast: `--no-ghost --path-unit depth --samples-per-cell 10 --tf \"table file=<ref>_vr_rgba_params.json\"`); "
             "proj: `off_axis_projection(..., method='integrate')` of density. brickcast's width is W N/(N-1) (yt spaces pixels by W/(N-1)), depth W.")
    frels = [f"{r['dataset']} {r['resolution']}² t{r['threads']}: {r['floored_relative']:.1e}" for r in rows if r["floored_relative"] is not None]
    if frels:
        L.append("* projections, per-pixel relative error floored at 1e-6 of the peak (the measure of the projection tests): " + "; ".join(frels))
    if notes:
        L.append("")
        L.append("Notes:")
        L += [f"* {n}" for n in notes]
    fails = [r for r in rows if not r["pass"]]
    L.append("")
    L.append(f"{len(rows) - len(fails)} of {len(rows)} rows PASS." + ("" if not fails else " FAIL: " + ", ".join(f"{r['dataset']} {r['kind']} {r['resolution']}² t{r['threads']}" for r in fails)))
    L.append("")
    return "\n".join(L)


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "yt-worker":
        ap = argparse.ArgumentParser(prog="compare_yt.py yt-worker")
        ap.add_argument("--harness", required=True)
        ap.add_argument("--dataset", required=True)
        ap.add_argument("--path", required=True)
        ap.add_argument("--threads", type=int, required=True)
        ap.add_argument("--reps", type=int, default=3)
        ap.add_argument("--extra-tries", type=int, default=2)
        ap.add_argument("--max-other-frac", type=float, default=0.05)
        ap.add_argument("--vr-res", type=int, default=512)
        ap.add_argument("--proj-res", default="512")
        ap.add_argument("--arrays", required=True)
        ap.add_argument("--json", required=True)
        yt_worker(ap.parse_args(sys.argv[2:]))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--datasets", default="u128,u256,amr3")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--resolution", type=int, default=512, help="image side of the volume renders and projections")
    ap.add_argument("--big-proj", type=int, default=2048, help="extra u128 projection at this side (0: none)")
    ap.add_argument("--reps", type=int, default=3, help="yt warm calls (median) and brickcast runs (median)")
    ap.add_argument("--extra-tries", type=int, default=2, help="extra yt warm calls allowed to replace calls disturbed by other load")
    ap.add_argument("--max-other-frac", type=float, default=0.05, help="a yt call is quiet if other processes used <= this fraction of the machine")
    ap.add_argument("--quiet-wait", type=float, default=60,
                    help="before each yt process and each brickcast block wait up to this many seconds for a quiet machine (0: never)")
    ap.add_argument("--tol", type=float, default=1e-6, help="PASS if max |diff| / peak < tol in every channel")
    ap.add_argument("--out", default=os.path.join(REPO, "target", "compare-yt"))
    ap.add_argument("--bin", default=os.path.join(REPO, "target", "release", "brickcast"))
    ap.add_argument("--shared", default=os.path.join(REPO, "..", "shared"))
    ap.add_argument("--harness", default=None, help="default SHARED/reference/yt-harness")
    ap.add_argument("--command", default=shlex.join(sys.argv), help=argparse.SUPPRESS)
    a = ap.parse_args()
    a.shared = os.path.abspath(a.shared)
    a.harness = os.path.abspath(a.harness or os.path.join(a.shared, "reference", "yt-harness"))
    if a.resolution < 2 or a.reps < 1:
        ap.error("--resolution must be >= 2 and --reps >= 1")
    return orchestrate(a)


if __name__ == "__main__":
    sys.exit(main())
