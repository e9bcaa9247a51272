"""Benchmark: Clarabel on the default campaign's plan QP, as shipped and against its own bound.

The QP is :func:`gravcomp.pipeline.plan.plan_problem` (the target hard, the first round's rows: what
the check solves on the default campaign, its one round). It is solved

- as shipped (``plan._solve``'s first try: no equilibration, no iterative refinement),
- with iterative refinement (Clarabel's default, the plan's solver before issue 16),
- at 1e-11 tolerances (the reference: as close to the exact optimum as Clarabel gets),

and each solution is split along the plan's three directions: the balance's ``xb1 + xb5`` and
``xb3`` (the cost is strictly convex there) and ``xb1 − xb5``, which the cost hardly sees where the
margin target does not bind (the plan module's docstring): how far each setting is from the
reference there, how far the shipped one is from the refined, and the objectives' gap.

    python bench/plan_solver.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import scipy.sparse as sp

from gravcomp.pipeline.campaign import default_campaign_path, load_campaign
from gravcomp.pipeline.collision import boundaries
from gravcomp.pipeline.plan import plan_problem
from gravcomp.pipeline.qp import Problem
from gravcomp.pipeline.reference import build_reference

TIGHT_TOL = 1e-11
"""The reference solve's gap and feasibility tolerances [-]."""

TIGHT_KTRATIO = 1e-8
"""The reference solve's KKT-ratio tolerance (Clarabel's default is 1e-6) [-]."""


def _solve(problem: Problem, **settings: float | bool) -> tuple[np.ndarray, float, int, str, float]:
    import clarabel

    s = clarabel.DefaultSettings()
    s.verbose = False
    s.equilibrate_enable = False
    for key, value in settings.items():
        setattr(s, key, value)
    P = sp.triu(sp.csc_matrix(problem.P), format="csc")
    start = time.perf_counter()
    solver = clarabel.DefaultSolver(P, problem.q, sp.csc_matrix(problem.G), problem.h,
                                    [clarabel.NonnegativeConeT(problem.G.shape[0])], s)
    sol = solver.solve()
    return np.asarray(sol.x), time.perf_counter() - start, int(sol.iterations), str(sol.status), float(sol.obj_val)


def _parts(x: np.ndarray, nk: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(xb1 + xb5, xb3, xb1 − xb5) at the control points [m]."""
    xb1, xb3, xb5 = x[:3 * nk].reshape(3, nk)
    return xb1 + xb5, xb3, xb1 - xb5


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    campaign = load_campaign(default_campaign_path())
    ref = build_reference(campaign)
    b = boundaries(ref.position[:, :, 2], ref.velocity[:, :, 2], campaign.rig)
    problem = plan_problem(ref.position[:, :, 0], np.column_stack([b.f31, b.f53]), campaign.rig, campaign.plan,
                           campaign.controller.clearance_m, supervisor=campaign.supervisor)
    nk = problem.n // 3
    print(f"plan QP: {problem.n} variables, {problem.G.shape[0]} rows")
    tight = dict(tol_gap_abs=TIGHT_TOL, tol_gap_rel=TIGHT_TOL, tol_feas=TIGHT_TOL, tol_ktratio=TIGHT_KTRATIO)
    cases = {"shipped (no refinement)": dict(iterative_refinement_enable=False),
             "with refinement": {}, f"tolerances {TIGHT_TOL:g}": tight}
    out = {}
    for name, settings in cases.items():
        runs = [_solve(problem, **settings) for _ in range(args.repeats)]
        x, _, iterations, status, objective = runs[-1]
        out[name] = (x, objective)
        print(f"  {name:26s} median {statistics.median(r[1] for r in runs):.2f} s, {iterations} iterations, {status}")
    x_ref, obj_ref = out[f"tolerances {TIGHT_TOL:g}"]
    parts_ref = _parts(x_ref, nk)
    for name in list(cases)[:2]:
        x, objective = out[name]
        gaps = [np.abs(a - b).max() for a, b in zip(_parts(x, nk), parts_ref, strict=True)]
        print(f"  {name:26s} from the reference: xb1 + xb5 {gaps[0]:.1e} m, xb3 {gaps[1]:.1e} m, xb1 − xb5 "
              f"{gaps[2]:.1e} m; objective {objective - obj_ref:+.1e} m²")
    shipped, refined = (_parts(out[name][0], nk) for name in list(cases)[:2])
    gaps = [np.abs(a - b).max() for a, b in zip(shipped, refined, strict=True)]
    print(f"  shipped from refined: xb1 + xb5 {gaps[0]:.1e} m, xb3 {gaps[1]:.1e} m, xb1 − xb5 {gaps[2]:.1e} m")


if __name__ == "__main__":
    main()
