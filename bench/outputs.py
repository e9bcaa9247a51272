"""Wall time of writing a whole default rehearsal's outputs (check/, each controller's log.csv,
report.md and figures, the comparison, report.html), with every long time series drawn as its
min/max envelope and every x–z path at its arc-length samples (``pipeline/envelope.py``) and, in the
same run, with every sample drawn.

    python bench/outputs.py [--repeat 3] [--controllers mpc,pid,reactive,spread]

The rehearsal is run once; the medians of ``--repeat`` writes are printed.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

from gravcomp.mpc.workflow import rehearse
from gravcomp.pipeline import envelope
from gravcomp.pipeline.campaign import default_campaign_path, load_campaign


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--controllers", default="mpc,pid,reactive,spread")
    args = parser.parse_args()
    campaign = load_campaign(default_campaign_path())
    result = rehearse(campaign, args.controllers.split(","))

    def write() -> float:
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            result.write(out)
            return time.perf_counter() - start

    enveloped = [write() for _ in range(args.repeat)]
    bins, path_bins = envelope.ENVELOPE_BINS, envelope.PATH_BINS
    # every series and path shorter than twice these: drawn whole
    envelope.ENVELOPE_BINS = envelope.PATH_BINS = len(result.reference.t_s)
    try:
        every = [write() for _ in range(args.repeat)]
    finally:
        envelope.ENVELOPE_BINS, envelope.PATH_BINS = bins, path_bins
    a, b = statistics.median(enveloped), statistics.median(every)
    print(f"outputs of {args.controllers} ({len(result.reference.t_s)} samples): enveloped {a:.2f} s, every sample "
          f"{b:.2f} s (median of {args.repeat}); {b / a:.2f}x")


if __name__ == "__main__":
    main()
