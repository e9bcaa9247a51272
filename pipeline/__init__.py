"""gravcomp pipeline: keyframes → timed motion → suspension-interface reference → feasibility.

Modules, one concept each:

- :mod:`pipeline.errors` — our exception types (bad input, library failures);
- :mod:`pipeline.campaign` — the campaign TOML, loaded into frozen dataclasses;
- :mod:`pipeline.keyframes` — the keyframe CSV, converted to SI by its column names;
- :mod:`pipeline.kinematics` — Pinocchio model of the arm under the rig, interface FK and Jacobians;
- :mod:`pipeline.timing` — keyframes to a motion sampled at the rig period (quintic or toppra);
- :mod:`pipeline.reference` — the rig reference ``x_P`` and feed-forward ``u_P``, CSV in and out;
- :mod:`pipeline.files` — atomic writes and hashes.
"""
