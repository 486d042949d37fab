#!/usr/bin/env python3
"""Says, claim by claim, whether a Table II run shows what CROSS-GAiT is for (the closed-loop
targets of docs/evaluation.md): from an `eval scenarios` folder's results.csv and unseen.md.

  1. CROSS-GAiT's success rate is at least every other method's in every scenario (the oracle
     aside), and strictly above both ProNav-like and AMCO-like in at least three of the four;
  2. its mean cumulative joint effort (over successful trials) is below both baselines' wherever
     all three succeed at least once, and within 15 % of the oracle's wherever both succeed;
  3. on the unseen terrains, its mean hip splay on mulch lies between hard ground's and sand's, and
     on rocks it is wider than on hard ground.

    scripts/check_table_ii.py SCENARIOS_FOLDER [--strict]

Prints one line per check ("holds" / "does NOT hold") and a summary; with --strict, exits 1 when
any check does not hold (2 for a folder without results).
"""
import argparse
import csv
import os
import statistics
import sys

OURS = "cross_gait"
BASELINES = ("pronav", "amco")
ORACLE = "oracle"
LABEL = {"pronav": "ProNav-like", "amco": "AMCO-like", "no_vision": "w/o vision",
         "no_proprio": "w/o proprioception", "fixed": "fixed built-in gait", "oracle": "terrain oracle",
         "cross_gait": "CROSS-GAiT"}


def trials_by_scenario_and_method(results_csv):
    """results.csv's rows grouped by (scenario, method); demo_report.py reads them this way too."""
    by = {}
    with open(results_csv, encoding="utf-8") as f:
        for r in csv.DictReader(f):
            by.setdefault((int(r["scenario"]), r["method"]), []).append(r)
    return by


def load(folder):
    path = os.path.join(folder, "results.csv")
    if not os.path.exists(path):
        sys.exit(f"check_table_ii: {path} does not exist: run crossgait eval scenarios --out {folder} first")
    by = trials_by_scenario_and_method(path)
    if not by:
        sys.exit(f"check_table_ii: {path} holds no trial")
    return by


def rate(rows):
    """Success rate in % of a list of trials."""
    return 100.0 * sum(r["success"] == "1" for r in rows) / len(rows)


def mean_effort(rows):
    e = [float(r["cumulative_joint_effort"]) for r in rows if r["success"] == "1"]
    return statistics.mean(e) if e else None


def unseen_splays(folder):
    """CROSS-GAiT's mean hip splay per terrain from unseen.md's table (None if absent)."""
    path = os.path.join(folder, "unseen.md")
    if not os.path.exists(path):
        return None
    splay = {}
    for line in open(path, encoding="utf-8"):
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 6 and cells[0] == "CROSS-GAiT":
            try:
                splay[cells[1]] = float(cells[5])
            except ValueError:
                pass
    return splay


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder")
    ap.add_argument("--strict", action="store_true")
    a = ap.parse_args()
    by = load(a.folder)
    scenarios = sorted({s for s, _ in by})
    methods = sorted({m for _, m in by})
    checks = []  # (holds, text)

    def check(ok, text):
        checks.append((ok, text))
        print(("holds          " if ok else "does NOT hold  ") + text)

    if OURS not in methods:
        sys.exit("check_table_ii: results.csv has no CROSS-GAiT trial (method cross_gait)")
    strictly_above = 0
    for s in scenarios:
        ours = by.get((s, OURS))
        if not ours:
            check(False, f"scenario {s}: CROSS-GAiT was not evaluated")
            continue
        r = rate(ours)
        for m in methods:
            if m in (OURS, ORACLE) or (s, m) not in by:
                continue
            theirs = rate(by[(s, m)])
            check(r >= theirs, f"scenario {s}: success CROSS-GAiT {r:.0f} % >= {LABEL.get(m, m)} {theirs:.0f} %")
        if all((s, b) in by for b in BASELINES) and all(r > rate(by[(s, b)]) for b in BASELINES):
            strictly_above += 1
    check(strictly_above >= 3, f"success strictly above both ProNav-like and AMCO-like in {strictly_above} "
                               f"of {len(scenarios)} scenarios (needs 3)")
    for s in scenarios:
        ours = mean_effort(by.get((s, OURS), []))
        if ours is None:
            continue
        base = {b: mean_effort(by.get((s, b), [])) for b in BASELINES}
        if all(v is not None for v in base.values()):
            for b, v in base.items():
                check(ours < v, f"scenario {s}: effort CROSS-GAiT {ours:.0f} < {LABEL[b]} {v:.0f} N m s")
        oracle = mean_effort(by.get((s, ORACLE), []))
        if oracle is not None:
            check(ours <= 1.15 * oracle, f"scenario {s}: effort CROSS-GAiT {ours:.0f} within 15 % of the oracle's "
                                         f"{oracle:.0f} N m s ({100 * (ours / oracle - 1):+.0f} %)")
    splay = unseen_splays(a.folder)
    if splay is None:
        check(False, "unseen terrains: unseen.md is missing")
    else:
        h, m, sa, ro = (splay.get(k) for k in ("hard", "mulch", "sand", "rocks"))
        if None in (h, m, sa):
            check(False, "unseen terrains: CROSS-GAiT walked no hard ground, mulch or sand")
        else:
            check(min(h, sa) <= m <= max(h, sa), f"unseen: mulch splay {m:.3f} m between hard {h:.3f} and sand {sa:.3f}")
        if None in (h, ro):
            check(False, "unseen terrains: CROSS-GAiT walked no hard ground or rocks")
        else:
            check(ro > h, f"unseen: rocks splay {ro:.3f} m wider than hard {h:.3f}")
    failed = sum(not ok for ok, _ in checks)
    print(f"{len(checks) - failed} of {len(checks)} checks hold")
    if a.strict and failed:
        sys.exit(1)


if __name__ == "__main__":
    main()
