"""The care home's geometry obeys the rules that make it usable with the plain LbCS controller.

Everything is computed from care_home.json: which disks are walls (label "wall"), where the doorways
are (facing ends of wall rows) and how wide they are.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from floorplans import FloorPlan, load_plan

REQUIRED_DESTINATIONS = [
    "entrance",
    "dining room",
    "lounge",
    "tea room",
    "washroom",
    "nurse station",
    "bedroom 1",
]
DOOR_MARGIN = 0.3  # a doorway is at least 2 r_w + 0.3 m wide
STANDING_MARGIN = 0.15  # destinations keep r_w + 0.15 m from every obstacle


@pytest.fixture(scope="module")
def plan() -> FloorPlan:
    return load_plan("care_home")


@pytest.fixture(scope="module")
def r_w(plan: FloorPlan) -> float:
    assert plan.chair is not None
    return plan.chair.protective_radius


def wall_arrays(plan: FloorPlan) -> tuple[np.ndarray, np.ndarray]:
    walls = [o for o in plan.obstacles if o.label == "wall"]
    centres = np.array([(o.x, o.y) for o in walls])
    radii = np.array([o.radius for o in walls])
    return centres, radii


def pairwise_gaps(centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Gap between the edges of every two disks (inf on the diagonal)."""
    distance = np.hypot(*(centres[:, None, :] - centres[None, :, :]).transpose(2, 0, 1))
    gaps = distance - radii[:, None] - radii[None, :]
    np.fill_diagonal(gaps, np.inf)
    return gaps


def doorways(plan: FloorPlan) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """(jamb a, jamb b, clear width) for every pair of wall-row ends facing each other across a gap.

    A disk is the end of a wall row towards another disk when every wall disk overlapping it lies
    behind it, i.e. on the far side from the other disk.
    """
    centres, radii = wall_arrays(plan)
    gaps = pairwise_gaps(centres, radii)
    overlapping = gaps < 0
    found = []
    for i, j in zip(*np.nonzero((gaps > 0) & (gaps < 3.5)), strict=True):
        if i > j:
            continue
        toward = centres[j] - centres[i]
        ends = all(
            np.all((centres[overlapping[a]] - centres[a]) @ direction < 0)
            for a, direction in ((i, toward), (j, -toward))
        )
        if ends:
            found.append((centres[i], centres[j], float(gaps[i, j])))
    return found


def test_care_home_is_a_real_home_in_metres(plan: FloorPlan, r_w: float) -> None:
    assert plan.units == "m"
    assert len(plan.obstacles) >= 40
    names = plan.destination_names
    for name in REQUIRED_DESTINATIONS:
        assert name in names
    assert sum(name.startswith("bedroom ") for name in names) >= 4
    labels = {o.label for o in plan.obstacles}
    for furniture in (
        "wall",
        "dining table 1",
        "armchair 1",
        "sofa",
        "bed 1",
        "toilet",
        "nurse station desk",
    ):
        assert furniture in labels
    assert all(o.label for o in plan.obstacles)  # every disk says what it is


def test_care_home_chair_is_a_real_powered_wheelchair(plan: FloorPlan, r_w: float) -> None:
    chair, gains = plan.chair, plan.gains
    assert chair is not None and gains is not None
    assert chair.wheelbase == pytest.approx(0.56) and chair.wheel_radius == pytest.approx(0.17)
    assert 0.25 <= chair.eta <= 0.30
    assert 0.50 <= r_w <= 0.55
    assert chair.max_wheel_speed * chair.wheel_radius == pytest.approx(1.0, abs=0.05)  # ~1 m/s at the rim
    assert 0.5 <= gains.alpha <= 2.0 and 0.005 <= gains.beta <= 0.05 and 0.5 <= gains.chi <= 2.0


def test_wall_rows_are_chains_of_overlapping_disks(plan: FloorPlan, r_w: float) -> None:
    centres, radii = wall_arrays(plan)
    gaps = pairwise_gaps(centres, radii)
    assert len(centres) > 100
    # Each wall disk's nearest neighbour is closer than a chair's width (they in fact overlap).
    assert gaps.min(axis=1).max() < 2 * r_w
    assert gaps.min(axis=1).max() < 0
    # A hole in a row would show up as two facing row ends: see the doorway test below.


def test_doorways_are_wide_enough_and_lead_to_destinations(plan: FloorPlan, r_w: float) -> None:
    found = doorways(plan)
    passable = [(a, b, width) for a, b, width in found if width >= 2 * r_w]
    # Store-room doors are deliberately too narrow for a chair; every other one is a proper doorway.
    assert all(width >= 2 * r_w + DOOR_MARGIN for _, _, width in passable)
    rooms = [d for d in plan.destinations if d.name.startswith("bedroom ") or d.name in ("washroom", "tea room")]
    for destination in [*rooms, plan.destination("entrance")]:
        near = [
            width
            for a, b, width in passable
            if math.hypot(destination.x - (a[0] + b[0]) / 2, destination.y - (a[1] + b[1]) / 2) < 2.0
        ]
        assert len(near) == 1, (destination.name, near)
    # ... and there is no passable opening (a hole in a wall row) that does not belong to one of them.
    assert len(passable) == len(rooms) + 1


def test_destinations_leave_room_for_the_chair(plan: FloorPlan, r_w: float) -> None:
    assert plan.clearance_problems(r_w + STANDING_MARGIN) == []


def test_straight_line_from_the_entrance_to_each_destination_is_clear(plan: FloorPlan, r_w: float) -> None:
    # The design rule that lets the plain potential-field controller reach every destination.
    entrance = plan.destination("entrance")
    x, y, radius, _ = plan.obstacle_arrays(default_beta=1.0)
    for destination in plan.destinations:
        if destination.name == "entrance":
            continue
        dx, dy = destination.x - entrance.x, destination.y - entrance.y
        t = np.clip(((x - entrance.x) * dx + (y - entrance.y) * dy) / (dx * dx + dy * dy), 0.0, 1.0)
        distance = np.hypot(entrance.x + t * dx - x, entrance.y + t * dy - y)
        clearance = distance - radius - r_w
        assert clearance.min() >= STANDING_MARGIN, (destination.name, plan.obstacles[int(clearance.argmin())])
