"""Scene config sizes are validated where they are read: one line, not a traceback from the renderer."""

from __future__ import annotations

import pytest

from vscli.config import load_config
from vscli.errors import ConfigError
from vscli.scene.config import SceneConfig


@pytest.mark.parametrize("size", ["[0,0]", "[-4,3]", "[4,0]"])
def test_background_size_must_be_positive(size: str) -> None:
    with pytest.raises(ConfigError, match=r"background\.size_m") as info:
        load_config(SceneConfig, None, [f"background.size_m={size}"])
    assert "\n" not in str(info.value)


def test_default_background_size_loads() -> None:
    assert load_config(SceneConfig, None, []).background.size_m == (4.0, 3.0)
