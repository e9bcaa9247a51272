"""Exception types of gravcomp.

Every failure a user can cause or meet is one of these, so the CLI can print one line and exit 2
(bad input) without a traceback. Library failures are wrapped in our own types that carry the
library's data (toppra's return code, Clarabel's status).
"""

from __future__ import annotations

from pathlib import Path


class GravcompError(Exception):
    """Base class of every error gravcomp raises on purpose."""


class InputError(GravcompError):
    """Bad input: a file, a row, a column or a key is not what was expected.

    Attributes:
        source: the file concerned (or a description such as ``"command line"``).
        where: the row, column or key inside it, or ``""``.
        expected: what was expected there, and what was found.
    """

    def __init__(self, source: str | Path, where: str, expected: str) -> None:
        self.source = str(source)
        self.where = where
        self.expected = expected
        location = f"{self.source}: {where}" if where else self.source
        super().__init__(f"{location}: {expected}")

    def __reduce__(self) -> tuple[type, tuple[str, str, str]]:
        """Picklable with its fields (it crosses from a sweep's worker processes)."""
        return (type(self), (self.source, self.where, self.expected))


class RetimingError(GravcompError):
    """toppra could not parameterise the path (it returned no trajectory).

    Attributes:
        return_code: toppra's ``ParameterizationReturnCode`` as a string.
        gridpoints: the number of gridpoints the problem was posed on.
    """

    def __init__(self, return_code: str, gridpoints: int, detail: str = "") -> None:
        self.return_code = return_code
        self.gridpoints = gridpoints
        msg = f"toppra found no time parameterisation (return code {return_code}, {gridpoints} gridpoints)"
        super().__init__(f"{msg}: {detail}" if detail else msg)


class SolverError(GravcompError):
    """A QP solver did not reach a solution.

    Attributes:
        solver: the solver's name (``"clarabel"``).
        status: its status, as a string (e.g. ``"PrimalInfeasible"``, ``"MaxIterations"``).
        iterations: iterations taken.
    """

    def __init__(self, solver: str, status: str, iterations: int, detail: str = "") -> None:
        self.solver = solver
        self.status = status
        self.iterations = iterations
        msg = f"{solver} returned {status} after {iterations} iterations"
        super().__init__(f"{msg}: {detail}" if detail else msg)


class OutputError(GravcompError):
    """An output could not be written (a full disk, a destination that is not a regular file,
    a value that is not finite); nothing of the output was written.

    Attributes:
        path: the output concerned. reason: what went wrong.
    """

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived: the command stops, every temporary file is removed, earlier
    outputs are left as they were.

    Attributes:
        signum: the signal's number.
    """

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f"signal {signum}")
