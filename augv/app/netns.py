"""The private network namespace (``unshare -n``) in which a process on a virtual CAN bus runs:
python-can's ``udp_multicast`` bus needs a multicast route, and only inside a namespace of its
own does the bus reach no other machine and no other test (DESIGN.md's rule, docs/simulation.md).
augv sim's real-time mode and the benchmarks of the real process enter one the same way."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

from augv.core.errors import AugvError

GROUP = "239.74.163.2"  # the administratively scoped IPv4 group of config/augv-sim.toml
NETNS_SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"


def run_inside(inner: list[str], out: Path, timeout_s: float, what: str) -> dict[str, Any]:
    """Run ``inner`` (arguments without shell quoting) in a new private network namespace with
    the loop-back multicast route, and return the JSON object it wrote to ``out``; an
    :class:`AugvError` naming ``what`` and the end of its standard error if it failed."""
    if shutil.which("unshare") is None:
        raise AugvError(f"{what} needs unshare (util-linux) for a private network")
    proc = subprocess.run(
        ["unshare", "-n", "sh", "-c", f"{NETNS_SETUP} && exec " + " ".join(inner)],
        capture_output=True, text=True, timeout=timeout_s, check=False)
    if proc.returncode != 0 or not out.exists():
        raise AugvError(f"{what} failed: {proc.stderr.strip()[-800:]}")
    return json.loads(out.read_text())  # type: ignore[no-any-return]
