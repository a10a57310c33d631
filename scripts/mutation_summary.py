"""Count mutmut's verdicts per package: reads ``mutmut results --all true`` on
stdin, keeps the mutants matching the globs given as arguments (all if none),
and prints killed / survived / equivalent and the score, then every survivor
not recorded as equivalent in scripts/mutation_equivalent.txt.

Score = detected / (checked - equivalent), detected = killed + timeout
(a mutant that hangs the tests is noticed too). "no tests" mutants count as
survivors: nothing in the fast selection reaches them.

With ``--pending`` (``--survivors``), prints instead the names of the
matching mutants that have no verdict yet (that survived), one a line:
mutation.sh runs those, since mutmut reruns every mutant named on its
command line.

Used by scripts/mutation.sh; see docs/testing.md.
"""
from __future__ import annotations

import fnmatch
import sys
from collections import Counter, defaultdict
from pathlib import Path

EQUIVALENT = Path(__file__).with_name("mutation_equivalent.txt")
DETECTED = {"killed", "timeout", "segfault", "caught by type check"}
UNCHECKED = {"not checked", "check was interrupted by user", "skipped"}


def read_equivalent(path: Path = EQUIVALENT) -> dict[str, str]:
    """``{mutant name: reason}`` from lines ``name  reason`` (lines starting with ``#`` are comments)."""
    out = {}
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        name, _, reason = line.partition(" ")
        if not reason.strip():
            sys.exit(f"{path}:{number}: {name}: expected the mutant's name and why it is equivalent")
        out[name] = reason.strip()
    return out


def read_results(lines) -> dict[str, str]:
    """``{mutant name: status}`` from mutmut's ``    name: status`` lines."""
    out = {}
    for line in lines:
        name, sep, status = line.strip().partition(": ")
        if sep and name.startswith("vrtorch."):
            out[name] = status.strip()
    return out


def package(name: str) -> str:
    return ".".join(name.split(".")[:2])


def summarise(results: dict[str, str], equivalent: dict[str, str], globs: list[str]) -> str:
    chosen = {k: v for k, v in results.items() if not globs or any(fnmatch.fnmatchcase(k, g) for g in globs)}
    counts: dict[str, Counter] = defaultdict(Counter)
    survivors, stale = [], []
    for name, status in sorted(chosen.items()):
        c = counts[package(name)]
        if status in UNCHECKED:
            c["unchecked"] += 1
        elif status in DETECTED:
            c["killed"] += 1
            if name in equivalent:
                stale.append(f"{name}: {status}, but listed as equivalent")
        elif name in equivalent:
            c["equivalent"] += 1
        else:
            c["survived"] += 1
            survivors.append(f"{name}: {status}")
    rows = [f"{'package':<20} {'mutants':>7} {'killed':>7} {'survived':>8} {'equivalent':>10} "
            f"{'unchecked':>9} {'score':>6}"]
    for pkg, c in sorted(counts.items()):
        judged = c["killed"] + c["survived"]
        score = f"{100 * c['killed'] / judged:.1f}%" if judged else "-"
        rows.append(f"{pkg:<20} {sum(c.values()):>7} {c['killed']:>7} {c['survived']:>8} "
                    f"{c['equivalent']:>10} {c['unchecked']:>9} {score:>6}")
    rows += ["", f"survivors ({len(survivors)}; `.venv/bin/mutmut show NAME` shows one):", *survivors]
    if stale:
        rows += ["", "stale entries in scripts/mutation_equivalent.txt:", *stale]
    return "\n".join(rows)


def pending(results: dict[str, str], globs: list[str], survivors: bool = False,
            equivalent: dict[str, str] | None = None) -> list[str]:
    """Names of the mutants matching ``globs`` that mutmut has not judged yet
    (``survivors``: those that survived and are not recorded as ``equivalent``,
    to retest after adding tests)."""
    def wanted(name, status):
        if survivors:
            return status not in DETECTED | UNCHECKED and name not in (equivalent or {})
        return status in UNCHECKED

    return [k for k, v in sorted(results.items())
            if wanted(k, v) and (not globs or any(fnmatch.fnmatchcase(k, g) for g in globs))]


if __name__ == "__main__":
    args = sys.argv[1:]
    if args[:1] in (["--pending"], ["--survivors"]):
        print("\n".join(pending(read_results(sys.stdin), args[1:], survivors=args[0] == "--survivors",
                                equivalent=read_equivalent())))
    else:
        print(summarise(read_results(sys.stdin), read_equivalent(), args))
