#!/usr/bin/env python3
"""Mutation score per module from mutmut's result files (make mutation).

    scripts/mutation_report.py [--out results/mutation]

Reads mutants/**/*.py.meta, subtracts the equivalent mutants listed in
tests/mutation/equivalent.txt (name, tab, one-line reason), and writes score.json and
score.md: per module the killed, surviving, untested and equivalent counts, the raw score
killed / checked and the score killed / (checked - equivalent - out of scope). Surviving mutants
not listed as equivalent are listed by name with their diff line, to be killed by a test or recorded
as equivalent. Stale entries of the equivalent list (no such mutant, or one a test now kills) are
reported too.

tests/mutation/out-of-scope.txt (a name pattern with * wildcards, tab, reason) names code that carries
no formula -- solver controls, MPI exchanges that only `mpirun` tests reach (mutmut runs the tests
in-process), names of fields -- whose surviving mutants are counted apart, per pattern, and never as
killed.
"""
from __future__ import annotations

import argparse
import fnmatch
import json
import platform
import subprocess
import sys
from collections import Counter
from pathlib import Path

from mutmut.stats import status_by_exit_code

ROOT = Path(__file__).resolve().parents[1]


def read_equivalent(path: Path) -> dict[str, str]:
    out = {}
    for line in path.read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        name, _, reason = line.partition("\t")
        if not reason.strip():
            sys.exit(f"{path}: {name}: an equivalent mutant needs a one-line reason after a tab")
        out[name.strip()] = reason.strip()
    return out


def statuses() -> dict[str, str]:
    found = {}
    for meta in sorted((ROOT / "mutants").rglob("*.py.meta")):
        for name, code in json.loads(meta.read_text())["exit_code_by_key"].items():
            found[name] = status_by_exit_code[code]
    return found


def diff_line(name: str) -> str:
    proc = subprocess.run([str(Path(sys.executable).parent / "mutmut"), "show", name], cwd=ROOT,
                          capture_output=True, text=True)
    plus = [ln[1:].strip() for ln in proc.stdout.splitlines() if ln.startswith("+") and not ln.startswith("+++")]
    return plus[0] if plus else "?"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "mutation")
    args = ap.parse_args()
    status = statuses()
    if not status:
        sys.exit("no mutmut results under mutants/: run make mutation first")
    equivalent = read_equivalent(ROOT / "tests" / "mutation" / "equivalent.txt")
    scope_file = ROOT / "tests" / "mutation" / "out-of-scope.txt"
    out_of_scope = read_equivalent(scope_file) if scope_file.exists() else {}
    rows, open_mutants, scoped, killed_equivalent = {}, [], Counter(), []
    for name, st in sorted(status.items()):
        module = name.rsplit(".", 1)[0]
        c = rows.setdefault(module, Counter())
        c["mutants"] += 1
        if st == "not checked":
            c["not checked"] += 1
        elif st in ("killed", "timeout", "segfault", "caught by type check"):      # a crash fails the tests too
            c["killed"] += 1
            if name in equivalent:
                killed_equivalent.append(name)
        elif name in equivalent:
            c["equivalent"] += 1
        elif pattern := next((p for p in out_of_scope if fnmatch.fnmatchcase(name, p)), None):
            c["out of scope"] += 1
            scoped[pattern] += 1
        else:
            c["survived" if st == "survived" else "no tests" if st == "no tests" else "other"] += 1
            open_mutants.append(name)
    stale = sorted([n for n in equivalent if n not in status] + killed_equivalent)
    table = {}
    for module, c in rows.items():
        checked = c["mutants"] - c["not checked"]
        denom = checked - c["equivalent"] - c["out of scope"]
        table[module] = {**{k: int(v) for k, v in c.items()},
                         "raw": round(c["killed"] / checked, 4) if checked else None,
                         "score": round(c["killed"] / denom, 4) if denom else None}
    args.out.mkdir(parents=True, exist_ok=True)
    report = {"machine": {"node": platform.node(), "python": platform.python_version()},
              "modules": table, "open": {n: diff_line(n) for n in open_mutants}, "stale_equivalent": stale,
              "out_of_scope": {p: {"surviving": scoped[p], "reason": out_of_scope[p]} for p in out_of_scope}}
    (args.out / "score.json").write_text(json.dumps(report, indent=1, ensure_ascii=False))
    cols = ["mutants", "killed", "survived", "no tests", "equivalent", "out of scope", "not checked", "raw",
            "score"]
    lines = ["| module | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for module, c in table.items():
        lines.append(f"| {module} | " + " | ".join(str(c.get(k, 0)) for k in cols) + " |")
    lines += ["", f"open mutants (neither killed nor equivalent): {len(open_mutants)}"]
    lines += [f"- `{n}`: `{d}`" for n, d in report["open"].items()]
    if out_of_scope:
        lines += ["", "surviving mutants out of scope (no formula; tests/mutation/out-of-scope.txt):"]
        lines += [f"- `{p}`: {scoped[p]} ({out_of_scope[p]})" for p in out_of_scope]
    if stale:
        lines += ["", "stale entries of tests/mutation/equivalent.txt: " + ", ".join(stale)]
    (args.out / "score.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[:len(table) + 3]))
    print(f"wrote {args.out / 'score.md'} and score.json")


if __name__ == "__main__":
    main()
