"""example-robot-data's robots by name: ``[campaign] robot = "panda"`` instead of a URDF path.

example-robot-data (a dependency) installs its URDFs under ``share/example-robot-data/robots/<the
robot's folder>/{urdf,robots}/<name>.urdf``; its version 6 has no Python module to ask for them, so
the installed files are read from the package's record. A name is a URDF's file name without
``.urdf`` (``panda``, ``ur5_robot``, ``kinova``), that name less ``_robot`` (``ur5``), or
``<folder>/<name>`` where two folders hold the same name (``anymal_c_simple_description/anymal``).
"""

from __future__ import annotations

import functools
import importlib.metadata
from pathlib import Path

from gravcomp.pipeline.errors import InputError

PACKAGE = "example-robot-data"
"""The distribution the robots come from."""


@functools.cache
def robot_urdfs() -> dict[str, tuple[Path, ...]]:
    """Every name a robot may be given → the URDFs it names (module docstring)."""
    try:
        files = importlib.metadata.files(PACKAGE) or []
    except importlib.metadata.PackageNotFoundError:
        return {}
    names: dict[str, list[Path]] = {}
    for f in files:
        parts = f.parts
        if f.suffix != ".urdf" or "robots" not in parts[:-3]:
            continue
        path = Path(f.locate()).resolve()
        folder, stem = parts[-3], f.stem
        for name in {stem, stem.removesuffix("_robot"), f"{folder}/{stem}"}:
            names.setdefault(name, []).append(path)
    return {name: tuple(sorted(set(paths))) for name, paths in names.items()}


def robot_urdf(name: str, source: str | Path, key: str = "campaign.robot") -> Path:
    """The URDF of example-robot-data's robot ``name``.

    Raises:
        InputError: no robot or several robots have that name (``source``, ``key``; the message
            names the nearest or the choices).
    """
    import difflib

    known = robot_urdfs()
    paths = known.get(name, ())
    if len(paths) == 1:
        return paths[0]
    if len(paths) > 1:
        choices = sorted(n for n, p in known.items() if "/" in n and p[0] in paths)
        raise InputError(source, key, f"one robot, {name!r} names {len(paths)}: {', '.join(choices)}")
    if not known:
        raise InputError(source, key, f"a robot of {PACKAGE}, which is not installed (or give urdf = a path)")
    near = difflib.get_close_matches(name, [n for n in known if "/" not in n], n=3)
    hint = f"; did you mean {', '.join(near)}?" if near else ""
    raise InputError(source, key, f"a robot of {PACKAGE} (a URDF's name such as panda, ur5, kinova), got {name!r}"
                     + hint)
