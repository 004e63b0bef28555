"""The control plane's one interface (``service.control.client.ControlPlane``): both hosts offer every member
with the interface's own signature, and the calls a control plane process accepts are the interface's
forwarded ones — a member added to the interface and not to a host fails here, not in production."""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

import pytest

from service.control.client import FORWARDED_CALLS, ControlPlane
from service.control.local import LocalControlPlane
from service.control.process import ControlPlaneProcess
from service.db import make_engine, make_session_factory

from .conftest import make_settings

HOSTS = [LocalControlPlane, ControlPlaneProcess]


def interface_methods() -> dict[str, Any]:
    return {name: member for name, member in vars(ControlPlane).items()
            if callable(member) and not name.startswith("_")}


@pytest.mark.parametrize("host", HOSTS, ids=lambda host: host.__name__)
def test_each_host_has_every_call_of_the_interface_with_its_signature(host: type) -> None:
    methods = interface_methods()
    assert {"submit", "emergency_stop_async", "owns", "start", "shutdown"} <= set(methods)
    for name, declared in methods.items():
        offered = getattr(host, name, None)
        assert offered is not None, f"{host.__name__} has no {name}"
        assert inspect.iscoroutinefunction(offered) == inspect.iscoroutinefunction(declared), (
            f"{host.__name__}.{name}: async on one side only")
        theirs = inspect.signature(offered).parameters
        ours = inspect.signature(declared).parameters
        assert [(p.name, p.kind, p.default) for p in theirs.values()] == \
            [(p.name, p.kind, p.default) for p in ours.values()], f"{host.__name__}.{name}{inspect.signature(offered)}"


def test_each_host_has_the_attributes_of_the_interface(tmp_path: Path) -> None:
    settings = make_settings(tmp_path / "api.db")
    engine = make_engine(settings)
    local = LocalControlPlane(settings, make_session_factory(engine), "test-owner")
    process = ControlPlaneProcess(settings)  # not started: no child yet
    try:
        for host in (local, process):
            for attribute in ("settings", "owner", "routers", "exits"):
                assert hasattr(host, attribute), f"{type(host).__name__} has no {attribute}"
            assert isinstance(host, ControlPlane)  # runtime_checkable: every member is there
    finally:
        local.store.close()
        engine.dispose()


def test_the_process_accepts_exactly_the_forwarded_calls_and_the_local_host_answers_each() -> None:
    forwarded = {name for name, member in interface_methods().items() if getattr(member, "__control_forwarded__",
                                                                                False)}
    assert forwarded == FORWARDED_CALLS
    assert {"submit", "halt_now", "cancel_trip", "emergency_stop", "metrics_text"} <= FORWARDED_CALLS
    # Answered on the service's side from what the control plane published, never across the pipe:
    assert not {"owns", "link_state", "writer_health", "start", "shutdown"} & FORWARDED_CALLS
    for name in FORWARDED_CALLS:  # the child calls them on its LocalControlPlane
        assert callable(getattr(LocalControlPlane, name))
