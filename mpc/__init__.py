"""gravcomp MPC: the state-extended model, its QP, the controller, the plant and the rehearsal.

Never imports :mod:`cli`.
"""
