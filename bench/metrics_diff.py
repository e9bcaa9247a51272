"""How far the default rehearsal's metrics moved from a stored record, by unit: the largest change
of every length (``_mm`` keys: the tracking errors, margins, balance; ``_m``), time (``_s``),
torque and force, and every count or text that differs (issue 16: lengths within 1e-6 m, counts
may differ where an active set flips).

    python bench/metrics_diff.py OLD.json [NEW.json]   (NEW: tests/data/default_metrics.json)
"""

from __future__ import annotations

import argparse
import json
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
    args = parser.parse_args()
    old, new = _leaves(json.loads(args.old.read_text())), _leaves(json.loads(args.new.read_text()))
    worst: dict[str, tuple[float, str]] = {}
    other: list[str] = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if isinstance(a, float) and isinstance(b, float):
            unit = _unit(key)
            change = abs(a - b)
            if change > worst.get(unit, (-1.0, ""))[0]:
                worst[unit] = (change, key)
        elif a != b:
            other.append(f"{key}: {a!r} -> {b!r}")
    for unit, (change, key) in sorted(worst.items()):
        print(f"largest change of a value in {unit}: {change:.3g} ({key})")
    print(f"{len(other)} counts or texts differ" + (":" if other else "."))
    for line in other:
        print(f"  {line}")


if __name__ == "__main__":
    main()
