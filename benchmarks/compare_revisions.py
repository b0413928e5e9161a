"""Side-by-side speed of two checkouts: one of the table benchmarks, run alternately, as ratios.

Runs ``benchmarks/<script>`` of each checkout in a fresh interpreter (the checkout first on
``sys.path``), alternating old and new ``--rounds`` times so that a busy machine slows both
alike, reads the tables they print (``| name | N | value | ... |``) and prints, for every row,
the best value of each checkout and the ratio new / old (> 1: new is faster for a rate).

Usage::

    python benchmarks/compare_revisions.py --old ../wt-orig --new . \\
        --script bench_env.py --rounds 3 -- --seconds 0.5 --repeats 2
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

ROW = re.compile(r"^\|\s*([^|]+?)\s*\|\s*(\d+)\s*\|\s*([\d,.]+)\s*\|")


def run_once(checkout: Path, script: str, args: list[str]) -> dict[tuple[str, int], float]:
    """The rows ``(name, N) -> value`` of one run of ``checkout/benchmarks/script``."""
    env = {**os.environ, "PYTHONPATH": str(checkout.resolve())}
    out = subprocess.run([sys.executable, str(checkout / "benchmarks" / script), *args],
                         cwd=checkout, env=env, capture_output=True, text=True, check=True).stdout
    rows = {}
    for line in out.splitlines():
        m = ROW.match(line)
        if m:
            rows[(m.group(1), int(m.group(2)))] = float(m.group(3).replace(",", ""))
    return rows


def main(argv: list[str] | None = None) -> int:
    """Print the side-by-side table; returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, type=Path, help="checkout of the reference")
    ap.add_argument("--new", default=Path("."), type=Path, help="checkout to compare")
    ap.add_argument("--script", default="bench_env.py", help="a table benchmark in benchmarks/")
    ap.add_argument("--rounds", type=int, default=3, help="alternating runs of each")
    ap.add_argument("rest", nargs="*", help="arguments of the script (after --)")
    a = ap.parse_args(argv)
    best: dict[str, dict[tuple[str, int], float]] = {"old": {}, "new": {}}
    for _ in range(a.rounds):
        for tag, path in (("old", a.old), ("new", a.new)):
            for key, v in run_once(path, a.script, a.rest).items():
                best[tag][key] = max(best[tag].get(key, 0.0), v)
    print(f"{a.script}: best of {a.rounds} alternating runs; old = {a.old}, new = {a.new}")
    print()
    print(f"| {'row':<42} | {'N':>3} | {'old':>12} | {'new':>12} | {'new/old':>7} |")
    print(f"|{'-' * 44}|{'-' * 5}|{'-' * 14}|{'-' * 14}|{'-' * 9}|")
    for key in best["old"]:
        if key in best["new"]:
            o, n = best["old"][key], best["new"][key]
            print(f"| {key[0]:<42} | {key[1]:>3} | {o:>12,.0f} | {n:>12,.0f} | {n / o:>7.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
