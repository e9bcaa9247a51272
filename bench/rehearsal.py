"""Benchmark: the three-controller rehearsal of Table 2 (MPC, PID, reactive), as ``gravcomp
rehearse`` runs it with its comparison outputs, and each controller's step time p50/p99.

Target (issue 5): all three in ≤ 40 s.

    python bench/rehearsal.py
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from gravcomp.cli import main as gravcomp


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        code = gravcomp(["rehearse", "-o", tmp, "--controllers", "mpc,pid,reactive"])
        wall = time.perf_counter() - start
        table = json.loads((Path(tmp) / "comparison.json").read_text())
    for name, m in table.items():
        st = m["step_time_ms"]
        print(f"{name:9s} loop {m['wall_time_s']:5.1f} s, step p50 {st['p50']:.3f} ms, p99 {st['p99']:.3f} ms, "
              f"max {st['max']:.3f} ms")
    print(f"three-controller rehearsal with every output: {wall:.1f} s, exit {code}; target <= 40 s: "
          f"{'met' if wall <= 40 else 'NOT met'}")


if __name__ == "__main__":
    main()
