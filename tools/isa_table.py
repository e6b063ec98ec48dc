#!/usr/bin/env python3
"""Compare two `measured:` logs of the test suite (tools/test_isa.sh): one markdown row per
comparison, with its difference uncapped and capped, the ratio, and the tolerance's margin."""
import math
import re
import sys

LINE = re.compile(r"^measured: (.*) diff (\S+) floor (\S+) tol (\S+)$")


def read(path):
    rows = {}
    try:
        with open(path) as f:
            for line in f:
                m = LINE.match(line.strip())
                if m:
                    # a name measured more than once keeps its worst
                    d, fl, t = (float(x) for x in m.group(2, 3, 4))
                    old = rows.get(m.group(1))
                    if old is None or d > old[0]:
                        rows[m.group(1)] = (d, fl, t)
    except FileNotFoundError:
        pass
    return rows


def fmt(x):
    return "–" if x is None or math.isnan(x) else f"{x:.2e}"


def main():
    a, b = read(sys.argv[1]), read(sys.argv[2])
    caps = sys.argv[3] if len(sys.argv) > 3 else "capped"
    print(f"| comparison | diff uncapped | diff capped ({caps}) | capped / uncapped | tol | worst diff / tol |")
    print("|---|---:|---:|---:|---:|---:|")
    changed = 0
    for name in sorted(set(a) | set(b)):
        da, db = a.get(name, (None,) * 3), b.get(name, (None,) * 3)
        ratio = None
        if da[0] is not None and db[0] is not None:
            if da[0] > 0:
                ratio = db[0] / da[0]
            elif db[0] == 0:
                ratio = 1.0
            if da[0] != db[0]:
                changed += 1
        tols = [t for t in (da[2], db[2]) if t is not None]
        tol = min(tols) if tols else None
        worst = max((d for d in (da[0], db[0]) if d is not None), default=None)
        margin = worst / tol if worst is not None and tol else None
        print(f"| {name.replace('|', chr(92) + '|')} | {fmt(da[0])} | {fmt(db[0])} | {fmt(ratio)} | {fmt(tol)} | {fmt(margin)} |")
    print(f"\n{changed} of {len(set(a) | set(b))} comparisons changed their measured difference.")


if __name__ == "__main__":
    main()
