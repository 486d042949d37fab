#!/usr/bin/env python3
"""Writes the demo's report (DEMO/report.md) from what the demo produced: the dataset, the
training curves, Table I (eval embeddings), Table II (eval scenarios), the unseen terrains and
the video. It states plainly whether the paper's orderings hold on this data, and by how much.

    scripts/demo_report.py DEMO_FOLDER [--timings FILE]
"""
import argparse
import csv
import datetime
import os
import platform
import statistics
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import check_table_ii  # noqa: E402  (beside this script)


def read(path):
    with open(path, encoding="utf-8") as f:
        return f.read()


def rel(path, base):
    return os.path.relpath(path, base)


def image(md, path, base, caption):
    if os.path.exists(path):
        md.append(f"![{caption}]({rel(path, base)})\n")
    else:
        md.append(f"*({caption}: not produced: {rel(path, base)} is missing)*\n")


def table_ii_ordering(results_csv):
    """The paper's Table II claim: CROSS-GAiT has the highest success rate and the shortest time
    to goal in every scenario. Returns Markdown lines saying, per comparison, whether it holds."""
    by = check_table_ii.trials_by_scenario_and_method(results_csv)
    scenarios = sorted({s for s, _ in by})
    rivals = ("pronav", "amco", "no_vision", "no_proprio", "fixed")
    lines = []
    for s in scenarios:
        ours = by.get((s, check_table_ii.OURS))
        if not ours:
            lines.append(f"- scenario {s}: CROSS-GAiT was not evaluated.")
            continue
        ours_rate = check_table_ii.rate(ours)
        ours_times = [float(r["time_to_goal"]) for r in ours if r["success"] == "1"]
        for key in rivals:
            name = check_table_ii.LABEL[key]
            theirs = by.get((s, key))
            if not theirs:
                continue
            rate = check_table_ii.rate(theirs)
            verdict = "holds" if ours_rate > rate else "tie (not shown)" if ours_rate == rate else "does NOT hold"
            text = (f"- scenario {s}, success rate, CROSS-GAiT {ours_rate:.0f} % vs {name} {rate:.0f} %: "
                    f"{verdict} ({ours_rate - rate:+.0f} points)")
            times = [float(r["time_to_goal"]) for r in theirs if r["success"] == "1"]
            if ours_times and times:
                a, b = statistics.mean(ours_times), statistics.mean(times)
                text += (f"; time to goal {a:.1f} s vs {b:.1f} s: "
                         f"{'holds' if a < b else 'does NOT hold'} ({a - b:+.1f} s)")
            lines.append(text)
    return lines


def table_i_ordering(results_csv):
    """The paper's Table I claim: CROSS-GAiT's embeddings classify terrains best (accuracy and F1)
    among the variants. The CSV has one row per method, masking and seed."""
    rows = list(csv.DictReader(open(results_csv, encoding="utf-8")))
    if not rows:
        return ["- no Table I rows"]
    cols = rows[0].keys()
    method_col = next((c for c in ("method", "model", "variant") if c in cols), None)
    mask_col = next((c for c in ("masking", "masked", "inference") if c in cols), None)
    acc_col = next((c for c in ("accuracy", "acc") if c in cols), None)
    if not method_col or not acc_col:
        return [f"- Table I results have unexpected columns {list(cols)}"]
    groups = {}
    for r in rows:
        groups.setdefault((r.get(mask_col, "") if mask_col else "", r[method_col]), []).append(float(r[acc_col]))
    lines = []
    for mask in sorted({m for m, _ in groups}):
        ours = groups.get((mask, "cross_gait"))
        if not ours:
            continue
        a = statistics.mean(ours)
        for (m2, method), accs in sorted(groups.items()):
            if m2 != mask or method == "cross_gait":
                continue
            b = statistics.mean(accs)
            lines.append(f"- Table I{' (' + mask + ')' if mask else ''}: accuracy CROSS-GAiT {a:.3f} vs {method} "
                         f"{b:.3f}: {'holds' if a > b else 'does NOT hold'} ({a - b:+.3f})")
    return lines


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("demo")
    p.add_argument("--timings", help="lines 'step seconds' written by the demo script")
    a = p.parse_args()
    d = os.path.abspath(a.demo)
    run = os.path.join(d, "run")
    md = ["# CROSS-GAiT demo report\n",
          f"Written {datetime.datetime.now().isoformat(timespec='seconds')} on {platform.node()} "
          f"({os.cpu_count()} cores). Everything here was produced by `scripts/demo.sh` from simulated data; "
          "the model is the `small` preset trained with the demo's shortened epochs, so the numbers show the "
          "pipeline working, not the paper's results.\n"]
    if a.timings and os.path.exists(a.timings):
        md.append("## Timings\n\nSeconds of wall time per step; a run that was resumed lists each start.\n\n"
                  "| step | seconds |\n|---|---|")
        total, starts = 0, 0
        for line in open(a.timings, encoding="utf-8"):
            line = line.rstrip("\n")
            if line.startswith("# started "):
                starts += 1
                md.append(f"| *(started {line[len('# started '):]})* | |")
                continue
            step, _, sec = line.rpartition(" ")
            if not step or not sec.isdigit():
                continue
            total += int(sec)
            md.append(f"| {step} | {sec} |")
        md.append(f"| **total** | **{total}** ({total / 3600:.2f} h{f', {starts} starts' if starts > 1 else ''}) |")
        md.append("")
    if os.path.exists(os.path.join(d, "dataset_info.txt")):
        # The summary and the labels; the per-recording list is in dataset_info.txt.
        lines = read(os.path.join(d, "dataset_info.txt")).rstrip().split("\n")
        keep, skipping = [], False
        for line in lines:
            if line.strip() == "recordings:":
                skipping = True
                keep.append(f"  recordings: {sum(1 for l in lines if '.bag' in l or '.mcap' in l)} "
                            "(listed in dataset_info.txt)")
                continue
            if skipping and line.startswith("    "):
                continue
            skipping = False
            keep.append(line)
        md += ["## Dataset\n", "```", "\n".join(keep), "```\n"]
    md.append("## Gait labels (the paper's Fig. 3)\n")
    labels = os.path.join(d, "labels")
    if os.path.isdir(labels):
        for f in sorted(os.listdir(labels)):
            if f.endswith(".png"):
                image(md, os.path.join(labels, f), d, f"gait cost {f[:-4]}")
    md.append("## Training\n")
    image(md, os.path.join(run, "plots", "training_curves.png"), d, "training curves")
    image(md, os.path.join(run, "mae", "reconstructions.png"), d, "MAE reconstructions (Fig. 4)")

    emb = os.path.join(run, "eval", "embeddings")
    md.append("## Table I: representation quality\n")
    if os.path.exists(os.path.join(emb, "table.md")):
        md.append(read(os.path.join(emb, "table.md")).split("\n", 1)[1].replace("\n## ", "\n### "))
        for f in sorted(os.listdir(emb)):
            if f.startswith("confusion") and f.endswith(".png"):
                image(md, os.path.join(emb, f), d, f[:-4])
    else:
        md.append("*(Table I was not produced)*\n")

    sc = os.path.join(run, "eval", "scenarios")
    md.append("## Table II: closed loop in the simulator\n")
    if os.path.exists(os.path.join(sc, "table.md")):
        md.append(read(os.path.join(sc, "table.md")).split("\n", 2)[2])
        for f in sorted(os.listdir(sc)):
            if f.startswith("gaits_scenario") and f.endswith(".png"):
                image(md, os.path.join(sc, f), d, f"gaits along {f[6:-4]} (Fig. 1, bottom)")
                over_time = os.path.join(sc, "gait_over_time_" + f[6:])
                image(md, over_time, d, f"CROSS-GAiT's gait over time in {f[6:-4]}")
        traj = os.path.join(sc, "trajectories")
        if os.path.isdir(traj):
            md.append("Trajectories (first seed): " + ", ".join(
                f"[{f[:-4]}]({rel(os.path.join(traj, f), d)})" for f in sorted(os.listdir(traj))) + "\n")
        videos = os.path.join(sc, "videos")
        if os.path.isdir(videos):
            for f in sorted(os.listdir(videos)):
                md.append(f"Video: [{f}]({rel(os.path.join(videos, f), d)})\n")
        md.append("## Unseen terrains\n")
        if os.path.exists(os.path.join(sc, "unseen.md")):
            md.append(read(os.path.join(sc, "unseen.md")).split("\n", 2)[2])
    else:
        md.append("*(Table II was not produced)*\n")

    md.append("## Does the paper's ordering hold on this data?\n")
    md.append("Computed from the result files above, never tuned to them.\n")
    verdicts = []
    if os.path.exists(os.path.join(emb, "results.csv")):
        verdicts += table_i_ordering(os.path.join(emb, "results.csv"))
    if os.path.exists(os.path.join(sc, "results.csv")):
        verdicts += table_ii_ordering(os.path.join(sc, "results.csv"))
    held = sum(": holds" in v.split(";")[0] for v in verdicts)
    ties = sum("tie (not shown)" in v for v in verdicts)
    md.append(f"**The paper's ordering holds in {held} of {len(verdicts)} comparisons; {ties} are ties (e.g. "
              "both methods failing every trial), which show nothing; the rest do not hold, by the margin "
              "given.** (Success rate first; time to goal where both succeeded at least once.) The demo's "
              "model is trained for minutes on simulated terrains; with its few trials this is a check of "
              "the pipeline, and scripts/full_run.sh (10 trials on held-out seeds) the measurement.\n")
    md += verdicts
    md.append("")
    if os.path.exists(os.path.join(sc, "results.csv")):
        md.append("## The closed-loop claims, one by one\n")
        md.append("`scripts/check_table_ii.py` on the Table II folder (docs/evaluation.md): CROSS-GAiT's "
                  "success against every method and both baselines, its effort against the baselines and "
                  "the oracle, its splay on the unseen terrains. With few trials a claim that holds may be "
                  "luck: read the Wilson intervals above.\n")
        checker = os.path.join(os.path.dirname(os.path.abspath(__file__)), "check_table_ii.py")
        claims = subprocess.run([sys.executable, checker, sc], capture_output=True, text=True)
        lines = (claims.stdout or claims.stderr).strip().splitlines()
        md += ["    " + line for line in lines]
        md.append("")
    out = os.path.join(d, "report.md")
    tmp = out + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write("\n".join(md) + "\n")
    os.replace(tmp, out)
    print(out)


if __name__ == "__main__":
    sys.exit(main())
