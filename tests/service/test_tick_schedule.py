"""When a floor's next control tick starts (`service.control.floor.next_tick_at`)."""

from __future__ import annotations

import pytest

from service.control.floor import next_tick_at

PERIOD_S = 0.05


def test_a_late_tick_does_not_bring_the_next_one_sooner_for_a_base_that_keeps_its_command() -> None:
    # On time: the grid, either way.
    assert next_tick_at(10.0, 10.0, PERIOD_S, keeps_last_command=True) == pytest.approx(10.05)
    # 30 ms late: a simulated chair (each command held for its hold time) keeps to the grid; a bridged base,
    # whose speed steps when a command lands, gets its next one a full period after this one, not 20 ms after.
    assert next_tick_at(10.0, 10.03, PERIOD_S, keeps_last_command=False) == pytest.approx(10.05)
    assert next_tick_at(10.0, 10.03, PERIOD_S, keeps_last_command=True) == pytest.approx(10.08)
