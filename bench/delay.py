"""A rig later than the model: the MPC on a window of the default campaign for plant delays of 1 to
4 periods against the model's one; the delay it learns, its tracking of the arm, its margins.

    python bench/delay.py [--window 0:40] [--delays 1,1.25,1.5,1.64,2,3,4]

Per delay (in periods of T): the extra delay learnt at the end [periods]; the tracking error's
maximum over the window and after its first half [mm]; the least true margin [mm]; steps whose
margin rows were dropped; the protective stop, if any. The rig starts at rest on the window's
first sample (the default window starts the campaign, at rest).
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from gravcomp.mpc.rehearsal import make_controller, rehearse_controller
from gravcomp.mpc.sweep import window
from gravcomp.mpc.workflow import check_any
from gravcomp.pipeline.campaign import default_campaign_path, load_campaign
from gravcomp.pipeline.reference import build_reference


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", default="0:40", metavar="START_S:END_S")
    parser.add_argument("--delays", default="1,1.25,1.5,1.64,2,3,4", help="plant delays [periods of T]")
    args = parser.parse_args()
    start_s, end_s = (float(v) for v in args.window.split(":"))
    campaign = load_campaign(default_campaign_path())
    reference = window(build_reference(campaign), start_s, end_s)
    T = campaign.rig.period_s
    half = 0.5 * (end_s - start_s)
    print(f"window {start_s:g}:{end_s:g} s, model delay {campaign.rig.delay_s / T:g} T")
    print(f"{'delay T':>8} {'learnt +T':>9} {'track max mm':>12} {f'after {half:g} s mm':>16} {'min margin mm':>13} "
          f"{'dropped':>7}  stop")
    for periods in (float(d) for d in args.delays.split(",")):
        camp = dataclasses.replace(campaign, plant=dataclasses.replace(campaign.plant, delay_s=periods * T))
        check = check_any(camp, reference)
        controller = make_controller("mpc", camp, reference, check)
        run = rehearse_controller("mpc", controller, camp, reference, check)
        log = run.log
        C = log.controlled
        err = np.maximum(np.abs(log.error_x[:C]).max(axis=1), np.abs(log.error_z[:C]).max(axis=1))
        late = log.t_s[:C] >= half
        stop = run.metrics.protective_stop
        learnt = controller.response.extra_periods if controller.response is not None else 0.0
        print(f"{periods:>8.2f} {learnt:>9.2f} {1e3 * err.max():>12.3f} {1e3 * err[late].max():>16.4f} "
              f"{1e3 * log.margins.min():>13.1f} {int(log.margins_dropped[:C].sum()):>7}  "
              f"{'' if stop is None else f'{stop.t_s:.2f} s: {stop.reason}'}", flush=True)


if __name__ == "__main__":
    main()
