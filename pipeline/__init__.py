"""gravcomp pipeline: keyframes → timed motion → suspension-interface reference → feasibility.

Modules, one concept each:

- :mod:`gravcomp.pipeline.errors` — our exception types (bad input, library failures);
- :mod:`gravcomp.pipeline.campaign` — the campaign TOML, loaded into frozen dataclasses;
- :mod:`gravcomp.pipeline.keyframes` — the keyframe CSV, converted to SI by its column names;
- :mod:`gravcomp.pipeline.kinematics` — Pinocchio model of the arm under the rig, interface FK and Jacobians;
- :mod:`gravcomp.pipeline.timing` — keyframes to a motion sampled at the rig period (quintic or toppra);
- :mod:`gravcomp.pipeline.reference` — the rig reference ``x_P`` and feed-forward ``u_P``, CSV in and out;
- :mod:`gravcomp.pipeline.collision` — the collision boundary f (with k) and the margins a1, a2, b1, b2;
- :mod:`gravcomp.pipeline.feasibility` — closed form per sample, balance, the offset-schedule QP;
- :mod:`gravcomp.pipeline.feasibility_report` — report.md, report.json and figures of ``gravcomp check``;
- :mod:`gravcomp.pipeline.placement` — the search of the arm's mount pose;
- :mod:`gravcomp.pipeline.qp` — the QP layer (problem, solution, Clarabel and DAQP backends), for the
  check, the plan and the controller;
- :mod:`gravcomp.pipeline.files` — atomic writes and hashes.
"""
