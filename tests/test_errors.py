"""The one error tree: what each kind is, and that the same bad input gets the same error."""

from __future__ import annotations

import numpy as np
import pytest

from augv.core import errors
from augv.core.config import NavConfig
from augv.core.costmap import CostMapParams, build_cost_map
from augv.core.grid import Grid
from augv.core.planner import plan
from augv.core.protocols.can import CanCodec, CanEncodeError


def test_the_tree_and_its_exit_codes() -> None:
    assert issubclass(errors.ConfigError, errors.AugvError) and errors.ConfigError.exit_code == 2
    assert issubclass(errors.DecodeError, errors.InputError) and errors.InputError.exit_code == 2
    for device in (errors.DeviceGone, errors.DeviceTimeout, errors.DeviceRefused):
        assert issubclass(device, errors.DeviceError) and device.exit_code == 1
    # a value the bus does not allow is a sender's error, not a user's bad input (exit 2)
    assert issubclass(CanEncodeError, errors.EncodeError)
    assert not issubclass(CanEncodeError, errors.InputError)
    kinds = {e.kind for e in (errors.DeviceGone, errors.DeviceTimeout, errors.DeviceRefused)}
    assert kinds == {"device_gone", "timeouts", "device_errors"}
    refused = errors.DeviceRefused("sWN LMDscandatacfg", 5, "invalid data")
    assert (refused.step, refused.code) == ("sWN LMDscandatacfg", 5)
    assert str(refused) == "sWN LMDscandatacfg: invalid data (code 5)"


def test_cost_map_and_planner_refuse_the_same_bad_costs_alike() -> None:
    grid = Grid.from_config(NavConfig().grid)
    bad = np.zeros(grid.shape, np.int32)  # a cost of 0 is below every allowed cost
    with pytest.raises(errors.InputError, match=">= 1"):
        build_cost_map(CostMapParams.from_config(NavConfig()), grid, base=bad)
    with pytest.raises(errors.InputError, match=r">= 1|below 1|< 1"):
        plan(bad, goal=(74, 37), start=(0, 37))
    with pytest.raises(errors.InputError, match="shape"):
        build_cost_map(CostMapParams.from_config(NavConfig()), grid, obstacles=np.zeros((3, 3)))


def test_an_out_of_range_signal_is_an_encode_error_at_the_sender() -> None:
    codec = CanCodec()
    with pytest.raises(CanEncodeError, match="Speed"):
        codec.encode(
            "NAV_Command",
            {"Heading": 0.0, "Speed": 1e6, "Mode": "DRIVE", "StopReason": "NONE"},
            counter=0,
            data_id=0x1200,
        )
