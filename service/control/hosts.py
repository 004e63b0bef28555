"""Starting the control plane where CONTROL_PLANE says: in a process of its own, or on a thread of this one."""

from __future__ import annotations

import sys

from service.control.client import ControlPlane
from service.control.local import GIL_SWITCH_INTERVAL_S
from service.control.process import ControlPlaneProcess
from service.control.wiring import start_local_control_plane
from service.settings import ControlPlaneMode, Settings


async def start_control_plane(settings: Settings) -> ControlPlane:
    """The control plane as CONTROL_PLANE says — in a process of its own (the default) or on a thread of this
    one — started and ready; ``shutdown()`` stops it and everything made here."""
    if settings.control_plane == ControlPlaneMode.PROCESS:
        process = ControlPlaneProcess(settings)
        await process.start()
        # A thread holding the GIL keeps it for up to the switch interval (5 ms by default): a request
        # waiting behind a /live rebuild (pure Python, ~20 ms at 100 chairs) then waits at every step.
        sys.setswitchinterval(min(sys.getswitchinterval(), GIL_SWITCH_INTERVAL_S))
        return process
    return await start_local_control_plane(settings)
