"""gravcomp MPC: the state-extended model, its QP, the controller, the baselines, the plant and
the rehearsal (``command = controller.step(measurement)``, ``measurement = plant.step(command)``).

Never imports :mod:`gravcomp.cli`.
"""
