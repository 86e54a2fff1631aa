"""Fixtures of the reliability tests: a tiny synthesised sequence (written once per session)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from .helpers import TINY_SCENE


@pytest.fixture(scope="session")
def _tiny_sequence(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from vscli.config import load_config
    from vscli.scene.config import SceneConfig
    from vscli.scene.synth import synthesise_to

    root = tmp_path_factory.mktemp("tiny")
    synthesise_to(load_config(SceneConfig, data=TINY_SCENE), root / "seq")
    (root / "scene.yaml").write_text(yaml.safe_dump(TINY_SCENE))
    return root


@pytest.fixture
def tiny(tmp_path: Path, _tiny_sequence: Path) -> Path:
    """A fresh copy of a 2-frame 160x120 synthesised TUM sequence at ``tiny/seq`` (a ``dataset synth``
    run folder) and its scene config at ``tiny/scene.yaml``."""
    root = tmp_path / "tiny"
    shutil.copytree(_tiny_sequence, root, symlinks=True)
    return root


@pytest.fixture(scope="session")
def tiny_mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny sequence as one MCAP file (vscli's writer: LZ4 chunks with CRCs), read-only."""
    from vscli.config import load_config
    from vscli.scene.config import SceneConfig
    from vscli.scene.synth import synthesise_to

    root = tmp_path_factory.mktemp("tinymcap")
    synthesise_to(load_config(SceneConfig, data=TINY_SCENE), root / "seq", "mcap")
    return next((root / "seq").glob("*.mcap"))
