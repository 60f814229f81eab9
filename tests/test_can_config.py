"""The [can] and [sim_vcu] configuration sections, and the example in docs/can.md."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

from augv.core.config import load_section
from augv.core.errors import ConfigError
from augv.world.vcu import VcuConfig
from drivers.can_bus import CanConfig

DOC = Path(__file__).resolve().parent.parent / "docs" / "can.md"


def test_the_documented_example_is_the_defaults() -> None:
    block = re.search(r"```toml\n(.*?)```", DOC.read_text(), re.S)
    assert block is not None, "docs/can.md has no toml example"
    tables = tomllib.loads(block.group(1))
    assert set(tables) == {"can", "sim_vcu"}
    assert load_section(CanConfig, tables["can"], "doc [can]") == CanConfig()
    assert load_section(VcuConfig, tables["sim_vcu"], "doc [sim_vcu]") == VcuConfig()


@pytest.mark.parametrize(
    ("cls", "table", "needles"),
    [
        (CanConfig, {"interface": "pcan"}, ["'interface'", "'pcan'", "'socketcan'"]),
        (CanConfig, {"command_data_id": 0x10000}, ["'command_data_id'", "from 0 to 65535"]),
        (CanConfig, {"state_data_id": 0x1200}, ["data IDs must differ"]),
        (CanConfig, {"backoff_initial_s": 2.0, "backoff_cap_s": 1.0}, ["'backoff_cap_s'", ">="]),
        (CanConfig, {"chanel": "can0"}, ["unknown key 'chanel'", "channel"]),
        (VcuConfig, {"command_timeout_ms": 0}, ["'command_timeout_ms'", "from 20.0"]),
        (VcuConfig, {"drive_mode": "auto"}, ["'drive_mode'", "'AUTO', 'MANUAL'"]),
    ],
)
def test_bad_values_are_named(cls: type, table: dict[str, object], needles: list[str]) -> None:
    with pytest.raises(ConfigError) as exc:
        load_section(cls, table, "augv.toml [x]")
    for needle in needles:
        assert needle in str(exc.value)


def test_data_ids_that_collide_under_the_crc_are_refused() -> None:
    from augv.core.config import load_section
    from augv.core.errors import ConfigError
    from drivers.can_bus import CanConfig

    with pytest.raises(ConfigError, match="collide under the CRC"):
        load_section(CanConfig, {"command_data_id": 0x1200, "status_data_id": 0x0F01}, "t [can]")
