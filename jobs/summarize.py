#!/usr/bin/env python3
"""Summarize a results directory of jobs/local or jobs/slurm runs as a
Markdown table: one row per configuration (repeats -r1..-rK pooled), with
the median over repeats of the launch's wall time (KIND-runs.tsv) and of the
slowest rank's phases (the --metrics JSONL), the largest rank's peak RSS and
the bytes all ranks sent. Standard library only.

    python3 jobs/summarize.py bench/results/slurm [--kind strong]
"""
import argparse, collections, csv, glob, json, os, re, statistics, sys

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("dir")
ap.add_argument("--kind", help="only this kind (smoke, strong, weak, hybrid)")
a = ap.parse_args()

walls = {}
for tsv in glob.glob(os.path.join(a.dir, "*-runs.tsv")):
    with open(tsv) as f:
        for row in csv.DictReader(f, delimiter="\t"):
            walls[row["name"]] = (float(row["wall_s"]), int(row["rc"]))

groups = collections.OrderedDict()
for path in sorted(glob.glob(os.path.join(a.dir, "*.jsonl"))):
    name = os.path.basename(path)[:-6]
    kind = name.split("-")[0]
    if a.kind and kind != a.kind:
        continue
    recs = [json.loads(l) for l in open(path) if l.strip()]
    if not recs:
        continue
    base = re.sub(r"-r\d+$", "", name)
    ph = lambda k: max(r["phases_s"].get(k, 0.0) for r in recs)
    groups.setdefault(base, []).append(dict(
        P=recs[0]["ranks"], T=recs[0]["threads"], img="x".join(map(str, recs[0]["image"])),
        wall=walls.get(name, (float("nan"), 0))[0], total=ph("total"), render=ph("render"),
        comp=ph("composite"), build=ph("read+build"), rss=max(r["peak_rss_bytes"] for r in recs) / 2**20,
        sent=sum(r["bytes_sent"] for r in recs) / 2**20, nrec=len(recs)))

def order(k):
    g = groups[k][0]
    return (k.split("-")[0], g["P"] * g["T"], g["P"], g["T"])

med = lambda xs: statistics.median(xs)
print("| run | P x T | image | n | wall_s | total_s | render_s | composite_s | read+build_s | peak RSS MiB | sent MiB |")
print("|---|---|---|---|---|---|---|---|---|---|---|")
for k in sorted(groups, key=order):
    rs = groups[k]
    g = rs[0]
    f = lambda key, fmt="%.2f": fmt % med([r[key] for r in rs])
    print(f"| {k} | {g['P']}x{g['T']} | {g['img']} | {len(rs)} | {f('wall')} | {f('total')} | {f('render')} | "
          f"{f('comp')} | {f('build')} | {f('rss', '%.0f')} | {f('sent', '%.1f')} |")
