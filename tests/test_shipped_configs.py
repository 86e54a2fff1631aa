"""Every shipped config and scene recipe loads with its kind's validator."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from vscli.config import config_kind, load_config

REPO = Path(__file__).resolve().parents[1]


def _kind(path: Path) -> str:
    if path.parent.name == "datasets":
        return "scene"
    data = yaml.safe_load(path.read_text())
    if "grid" in data or "zip" in data or "base" in data:
        return "sweep"
    if path.name.startswith("paper_exp1"):
        return "estimate"
    return "simulate"


SHIPPED = sorted((REPO / "configs").glob("*.yaml")) + sorted((REPO / "datasets").glob("*.yaml"))


def test_configs_are_shipped() -> None:
    names = {p.name for p in SHIPPED}
    assert {"paper_exp1.yaml", "paper_exp2.yaml", "sweep_ekf.yaml"} <= names


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_shipped_config_validates(path: Path) -> None:
    kind = _kind(path)
    if kind == "sweep":
        from vscli.batch import load_sweep

        load_sweep(path)
    else:
        load_config(config_kind(kind), path)


def test_scene_recipe_renders_its_first_frame() -> None:
    from vscli.scene import synthesise

    cfg = load_config(config_kind("scene"), REPO / "datasets" / "conveyor.yaml", ["duration_s=0.2"])
    seq = synthesise(cfg)
    frame = seq.frame(0)
    assert frame.rgb.shape == (480, 640, 3)
    assert frame.depth_m is not None and float(frame.rgb.std()) > 5.0
