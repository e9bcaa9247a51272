"""How far the default rehearsal's metrics moved from a stored record, by unit: the largest change
of every length (``_mm`` keys: the tracking errors, margins, balance; ``_m``), time (``_s``),
torque and force, and every count or text that differs (issue 16: lengths within 1e-6 m, counts
may differ where an active set flips).

    python bench/metrics_diff.py OLD.json [NEW.json] [--tol-m 1e-6]   (NEW: tests/data/default_metrics.json)

Exits 1 when a length moved by more than ``--tol-m`` or a number became or stopped being NaN.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _leaves(tree: object, where: str = "") -> dict[str, object]:
    if isinstance(tree, dict):
        return {k: v for key, sub in tree.items() for k, v in _leaves(sub, f"{where}.{key}").items()}
    if isinstance(tree, list):
        return {k: v for i, sub in enumerate(tree) for k, v in _leaves(sub, f"{where}[{i}]").items()}
    return {where: tree}


def _unit(path: str) -> str:
    parts = path.split(".")
    for part in reversed(parts):
        name = part.split("[")[0]
        for suffix in ("_mm", "_m", "_ms", "_s", "_Nm", "_N"):
            if name.endswith(suffix):
                return suffix[1:]
    return "other"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path, nargs="?", default=REPO / "tests" / "data" / "default_metrics.json")
    parser.add_argument("--tol-m", type=float, default=1e-6, help="largest change of a length [m] (default 1e-6)")
    args = parser.parse_args()
    old, new = _leaves(json.loads(args.old.read_text())), _leaves(json.loads(args.new.read_text()))
    worst: dict[str, tuple[float, str]] = {}
    other: list[str] = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if isinstance(a, float) and isinstance(b, float) and math.isnan(a) != math.isnan(b):
            other.append(f"{key}: {a!r} -> {b!r} (NaN)")
        elif isinstance(a, float) and isinstance(b, float):
            unit = _unit(key)
            change = 0.0 if math.isnan(a) else abs(a - b)
            if change > worst.get(unit, (-1.0, ""))[0]:
                worst[unit] = (change, key)
        elif a != b:
            other.append(f"{key}: {a!r} -> {b!r}")
    for unit, (change, key) in sorted(worst.items()):
        print(f"largest change of a value in {unit}: {change:.3g} ({key})")
    print(f"{len(other)} counts or texts differ" + (":" if other else "."))
    for line in other:
        print(f"  {line}")
    length_m = max(worst.get("mm", (0.0, ""))[0] * 1e-3, worst.get("m", (0.0, ""))[0])
    nan = any(line.endswith("(NaN)") for line in other)
    print(f"lengths within {args.tol_m:g} m: {'yes' if length_m <= args.tol_m else 'NO'} "
          f"(largest {length_m:.3g} m){'; a NaN appeared or went' if nan else ''}")
    sys.exit(0 if length_m <= args.tol_m and not nan else 1)


if __name__ == "__main__":
    main()
