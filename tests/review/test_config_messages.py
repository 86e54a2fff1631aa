"""Config errors keep the names they quote (case) and say "expected" once."""

from __future__ import annotations

import pytest

from vscli.config import load_config
from vscli.errors import ConfigError
from vscli.estimation.config import EstimateConfig
from vscli.simulation import SimulationConfig


def test_a_validator_message_starting_with_expected_is_not_doubled() -> None:
    with pytest.raises(ConfigError) as info:
        load_config(EstimateConfig, None, ["gamma=[1,2]"])
    message = str(info.value)
    assert "gamma: expected a positive variance" in message and "expected expected" not in message


def test_a_validator_message_keeps_the_case_of_the_keys_it_names() -> None:
    with pytest.raises(ConfigError) as info:
        load_config(SimulationConfig, None, ["controller.gain.e_L=0.1"])
    assert "e_L < e_H" in str(info.value), str(info.value)


def test_pydantic_messages_read_in_plain_words() -> None:
    with pytest.raises(ConfigError, match=r"controller\.t_f: expected a value greater than 0, got -1$"):
        load_config(SimulationConfig, None, ["controller.t_f=-1"])
