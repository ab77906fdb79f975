"""Whether two evaluations of the same checkpoints on the same trial seeds are the same run:
every record equal but for the wall clock's fields, every trace equal array for array.

usage: python scripts/same_evaluation.py A_DIR B_DIR
A_DIR and B_DIR each hold results.json and traces/ (as `vfil evaluate` writes them). Exits 1
and names the first differences when they are not the same.
"""

import json
import sys
from pathlib import Path

import numpy as np
from paired_table import key

WALL_CLOCK = {"real_time_factor"}  # the only record field that times the machine


def records(root: Path) -> dict[tuple, dict]:
    rows = json.loads((root / "results.json").read_text())
    return {key(r): {k: v for k, v in r.items() if k not in WALL_CLOCK} for r in rows}


def main() -> int:
    a, b = Path(sys.argv[1]), Path(sys.argv[2])
    ra, rb = records(a), records(b)
    problems = [f"trial {k} in one evaluation only" for k in sorted(set(ra) ^ set(rb), key=str)]
    problems += [
        f"{k}: {f} {ra[k].get(f)!r} against {rb[k].get(f)!r}"
        for k in sorted(set(ra) & set(rb), key=str)
        for f in sorted(set(ra[k]) | set(rb[k]))
        if ra[k].get(f) != rb[k].get(f)
    ]
    ta = {p.name: p for p in (a / "traces").glob("*.npz")}
    tb = {p.name: p for p in (b / "traces").glob("*.npz")}
    problems += [f"trace {n} in one evaluation only" for n in sorted(set(ta) ^ set(tb))]
    for name in sorted(set(ta) & set(tb)):
        with np.load(ta[name]) as x, np.load(tb[name]) as y:
            for k in sorted(set(x.files) | set(y.files)):
                if k not in x.files or k not in y.files:
                    problems.append(f"trace {name}: array {k} in one only")
                elif not np.array_equal(x[k], y[k], equal_nan=x[k].dtype.kind == "f"):
                    problems.append(f"trace {name}: array {k} differs")
    print(f"{len(ra)} and {len(rb)} records, {len(ta)} and {len(tb)} traces")
    for p in problems[:20]:
        print("  " + p)
    print("the same run" if not problems else f"{len(problems)} differences")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
