"""Shared fixtures: the default campaign, its model and reference, and file helpers."""

from __future__ import annotations

import importlib.metadata
import shutil
from pathlib import Path

import pytest

from gravcomp.pipeline.campaign import Campaign, default_campaign_path, load_campaign
from gravcomp.pipeline.kinematics import ArmModel
from gravcomp.pipeline.reference import Reference, build_reference, campaign_model

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def campaign() -> Campaign:
    return load_campaign(default_campaign_path())


@pytest.fixture(scope="session")
def model(campaign: Campaign) -> ArmModel:
    return campaign_model(campaign)


@pytest.fixture(scope="session")
def reference(campaign: Campaign) -> Reference:
    return build_reference(campaign)


@pytest.fixture()
def campaign_copy(tmp_path: Path) -> Path:
    """A writable copy of the default campaign folder (campaign.toml, keyframes.csv, the URDF)."""
    src = default_campaign_path().parent
    dst = tmp_path / "examples" / "table2"
    shutil.copytree(src, dst)
    shutil.copytree(src.parents[1] / "urdf", tmp_path / "urdf")
    return dst / "campaign.toml"


def panda_urdf() -> Path:
    """The Panda URDF shipped by example-robot-data."""
    for f in importlib.metadata.files("example-robot-data") or []:
        if str(f).endswith("panda_description/urdf/panda.urdf"):
            return Path(f.locate()).resolve()
    raise FileNotFoundError("example-robot-data ships no panda.urdf")


def replace_in(path: Path, old: str, new: str) -> None:
    """Edit a text file in place; the old text must be there."""
    text = path.read_text()
    if old not in text:
        raise AssertionError(f"{old!r} not in {path}")
    path.write_text(text.replace(old, new, 1))
