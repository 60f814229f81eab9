"""How a fast simulated run is set up, shared by ``augv sim --fast``, the campaigns, the
benchmarks and the tests: the vehicle's configuration with a scenario's overrides and its
devices (:func:`configure`), and the recorder that writes a fast run's ``run.mcap``
(:func:`recorder_for_run`)."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

from augv.app.config import AugvConfig, load_config
from augv.app.recording.recorder import (
    SIMULATED_CLOCK,
    Attachment,
    McapSink,
    RecorderOptions,
    RunRecorder,
    run_metadata,
)
from augv.app.recording.truth import TruthFeed
from augv.core.errors import InputError
from augv.core.protocols.can import DEFAULT_DBC_PATH
from augv.world.fast import LMS2XX_MODE, Devices, FastRun
from augv.world.scenario import Scenario


def devices_for(scenario: Scenario, cfg: AugvConfig) -> Devices:
    """The device side of ``cfg`` with the scenario's simulated GPS and VCU."""
    lasers = {name: laser.device for name, laser in cfg.lasers.items()}
    return Devices(lasers=lasers, can=cfg.can, vcu=scenario.spec.sim_vcu, gps=scenario.spec.gps,
                   status_period_s=cfg.process.nav_status_period_s)


def configure(scenario: Scenario, config: str | None = None) -> tuple[AugvConfig, Devices]:
    """The vehicle's configuration with the scenario's overrides, and its devices."""
    base = load_config(config)
    cfg = base.with_nav(scenario.frame_config(base.nav))
    return cfg, devices_for(scenario, cfg)


def recorder_for_run(
    fr: FastRun, scenario: Scenario, cfg: AugvConfig, seed: int, path: Path
) -> RunRecorder:
    """A run recorder writing ``path`` for the fast run ``fr``: its configuration and route
    attached, the scenario and seed in the metadata, the world's truth beside the estimate."""
    devices = fr.recorded_devices()
    meta, files = run_metadata(
        command=shlex.join(sys.argv), cfg=cfg,
        route=Attachment("route/route.csv", "text/csv", scenario.route_csv().encode()),
        dbc_path=cfg.can.dbc or DEFAULT_DBC_PATH, scenario=scenario.name, seed=str(seed),
        clock=SIMULATED_CLOCK,
    )
    # the fast mode's LMS2xx is set to its measuring mode, not configured through its bytes;
    # simulated time never waits for the writer, so nothing may be dropped
    options = {d: {"measuring_mode": str(LMS2XX_MODE)} for d, f in devices.items()
               if f == "lms2xx"}
    try:
        sink = McapSink(path, metadata=meta, attachments=files)
    except OSError as exc:
        raise InputError(f"--out {path.parent}: cannot write {path.name}: {exc.strerror}") \
            from None
    return RunRecorder(cfg, devices, [sink], RecorderOptions(queue_items=1_000_000),
                       channel_metadata=options, truth=TruthFeed(fr.world, fr.nav_to_world))
