"""The QP layer: known answers on every backend (one-shot dense and sparse, parametric), failures
as SolverError or found=False, the problem's validation."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
import scipy.sparse as sp

from gravcomp.pipeline.errors import GravcompError, SolverError
from gravcomp.pipeline.qp import SOLVERS, ParametricQP, Problem, Solution, solve_problem
from gravcomp.pipeline.qp.solution import NON_FINITE, finite

TOL = 1e-6
"""Clarabel's one-shot default tolerances leave ~1e-8 on these small problems; DAQP is exact."""

# min ½ xᵀ P x + qᵀ x = (x1 − 1)² + (x2 − 5/2)² − const: the unconstrained optimum is (1, 5/2)
P = np.diag([2.0, 2.0])
q = np.array([-2.0, -5.0])
# x1 + x2 ≤ 2 (active: the optimum is (1, 5/2) projected on x1 + x2 = 2), −x1 ≤ 1 (inactive)
G = np.array([[1.0, 1.0], [-1.0, 0.0]])
h = np.array([2.0, 1.0])
X = np.array([0.25, 1.75])   # (1, 5/2) − ¾ (1, 1)
Z = np.array([1.5, 0.0])     # P x + q + Gᵀ z = 0: 2·¼ − 2 + z₁ = 0
OBJ = 0.5 * X @ P @ X + q @ X  # −6.125
# with x1 = x2 too: on that line the optimum t = 7/4 breaks x1 + x2 ≤ 2, so x = (1, 1);
# P x + q + Gᵀ z + Aᵀ y = 0 gives z₁ = 3/2, y = −3/2
A_EQ = np.array([[1.0, -1.0]])
B_EQ = np.array([0.0])
X_EQ, Z_EQ, OBJ_EQ = np.array([1.0, 1.0]), np.array([1.5, 0.0]), -5.0


def _matrices(form: str):
    return (P, G, A_EQ) if form == "dense" else (sp.csc_matrix(P), sp.csc_matrix(G), sp.csc_matrix(A_EQ))


def _check(sol: Solution, x: np.ndarray, z: np.ndarray, objective: float) -> None:
    assert sol.found and sol.status == "Solved" and sol.iterations > 0 and sol.solve_time_s >= 0.0
    np.testing.assert_allclose(sol.x, x, atol=TOL)
    assert sol.z is not None
    np.testing.assert_allclose(sol.z, z, atol=TOL)
    assert sol.objective == pytest.approx(objective, abs=TOL)


@pytest.mark.parametrize("form", ["dense", "sparse"])
@pytest.mark.parametrize("solver", SOLVERS)
def test_one_shot_known_answer(solver: str, form: str) -> None:
    Pm, Gm, Am = _matrices(form)
    _check(solve_problem(Problem(P=Pm, q=q, G=Gm, h=h), solver), X, Z, OBJ)
    _check(solve_problem(Problem(P=Pm, q=q, G=Gm, h=h, A=Am, b=B_EQ), solver), X_EQ, Z_EQ, OBJ_EQ)


@pytest.mark.parametrize("form", ["dense", "sparse"])
@pytest.mark.parametrize("solver", SOLVERS)
def test_parametric_known_answer_and_update(solver: str, form: str) -> None:
    Pm, Gm, Am = _matrices(form)
    qp = ParametricQP(Pm, Gm, solver=solver)
    assert (qp.n, qp.m, qp.p) == (2, 2, 0)
    _check(qp.solve(q, h), X, Z, OBJ)
    # new vectors on the same matrices: x1 + x2 ≤ 3 takes ¼ (1, 1) off (1, 5/2), z₁ = 2·¼
    x2 = np.array([0.75, 2.25])
    _check(qp.solve(q, np.array([3.0, 1.0])), x2, np.array([0.5, 0.0]), 0.5 * x2 @ P @ x2 + q @ x2)
    _check(qp.solve(q, h), X, Z, OBJ)   # and back (DAQP warm-starts from the last active set)
    with_eq = ParametricQP(Pm, Gm, Am, solver=solver)
    _check(with_eq.solve(q, h, B_EQ), X_EQ, Z_EQ, OBJ_EQ)
    with pytest.raises(ValueError, match="b: missing"):
        with_eq.solve(q, h)


# x1 ≤ −1 and −x1 ≤ −1 (x1 ≥ 1): no x keeps both
G_BAD = np.array([[1.0, 0.0], [-1.0, 0.0]])
H_BAD = np.array([-1.0, -1.0])


@pytest.mark.parametrize("solver", SOLVERS)
def test_infeasible_raises_one_shot_and_is_not_found_parametric(solver: str) -> None:
    with pytest.raises(SolverError) as info:
        solve_problem(Problem(P=sp.csc_matrix(P), q=q, G=sp.csc_matrix(G_BAD), h=H_BAD), solver)
    assert isinstance(info.value, GravcompError)
    assert info.value.solver == solver and info.value.status == "PrimalInfeasible"
    assert f"{solver} returned PrimalInfeasible" in str(info.value)
    sol = ParametricQP(P, G_BAD, solver=solver).solve(q, H_BAD)
    assert not sol.found and sol.status == "PrimalInfeasible" and np.isnan(sol.objective)


def test_a_non_finite_solution_is_not_found() -> None:
    assert finite(np.array([0.0, np.nan]), True, "Solved") == (False, NON_FINITE)
    assert finite(np.array([0.0, np.inf]), False, "MaxIterations") == (False, "MaxIterations")
    assert finite(np.array([0.0, 1.0]), True, "Solved") == (True, "Solved")


def test_unknown_solver_and_options_daqp_lacks() -> None:
    problem = Problem(P=P, q=q, G=G, h=h)
    with pytest.raises(ValueError, match="unknown QP solver 'osqp'"):
        solve_problem(problem, "osqp")
    with pytest.raises(ValueError, match="unknown QP solver 'osqp'"):
        ParametricQP(P, G, solver="osqp")
    with pytest.raises(ValueError, match="DAQP has neither"):
        solve_problem(problem, "daqp", accept_almost=True)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"P": np.ones((2, 3)), "q": q}, r"P: expected a square \(n, n\) matrix, got shape \(2, 3\)"),
    ({"P": P, "q": np.zeros(3)}, r"q: expected shape \(2,\) to match P \(2, 2\), got \(3,\)"),
    ({"P": P, "q": q, "G": np.ones((2, 3)), "h": h}, r"G: expected shape \(m, 2\) to match P \(2, 2\), got \(2, 3\)"),
    ({"P": P, "q": q, "G": G, "h": np.zeros(3)}, r"h: expected shape \(2,\) to match G \(2, 2\), got \(3,\)"),
    ({"P": P, "q": q, "G": G}, r"h: missing while G is given \(shape \(2, 2\)\)"),
    ({"P": P, "q": q, "b": B_EQ}, r"A: missing while b is given \(shape \(1,\)\)"),
    ({"P": sp.csc_matrix(P), "q": q, "A": sp.csc_matrix(np.ones((1, 3))), "b": B_EQ},
     r"A: expected shape \(p, 2\) to match P \(2, 2\), got \(1, 3\)"),
])
def test_problem_validation_names_the_field_and_shapes(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Problem(**kwargs)


def test_problem_and_solution_are_frozen_and_parametric_checks_shapes() -> None:
    problem = Problem(P=P, q=[-2, -5], G=G, h=h)
    assert problem.q.dtype == float and (problem.n, problem.m, problem.p) == (2, 2, 0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(problem, "q", q)  # noqa: B010 (an assignment the type checker would refuse)
    with pytest.raises(ValueError, match=r"G: expected shape \(m, 2\)"):
        ParametricQP(P, np.ones((2, 3)), solver="clarabel")


def test_importing_the_layer_imports_no_solver() -> None:
    code = "import sys, gravcomp.pipeline.qp; print([m for m in ('clarabel', 'daqp', 'numba') if m in sys.modules])"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
