"""A stored floor plan as the planner's value objects: the one place that maps the format onto planner
types, so the CLI, the service, the tests and the benchmarks build the same Scene (walls included)."""

from __future__ import annotations

from collections.abc import Sequence

import planner
from floorplans.model import Comfort, FloorPlan
from planner.approach import can_park


def plan_gains(plan: FloorPlan) -> planner.Gains:
    """The plan's default gains, or the planner's defaults when it carries none."""
    if plan.gains is None:
        return planner.Gains()
    return planner.Gains(alpha=plan.gains.alpha, beta=plan.gains.beta, chi=plan.gains.chi)


def plan_chair(plan: FloorPlan) -> planner.ChairGeometry | None:
    """The plan's default chair, or None when it carries none."""
    if plan.chair is None:
        return None
    return planner.ChairGeometry(wheelbase=plan.chair.wheelbase, wheel_radius=plan.chair.wheel_radius,
                                 eta=plan.chair.eta, max_wheel_speed=plan.chair.max_wheel_speed,
                                 comfort=comfort_limits(plan.chair.comfort))


def comfort_limits(comfort: Comfort) -> planner.ComfortLimits | None:
    """The planner's comfort limits for a chair's `comfort` block, None when speed shaping is off."""
    if not comfort.speed_shaping:
        return None
    values = comfort.model_dump()
    values.pop("speed_shaping")
    return planner.ComfortLimits(**values)


def plan_scene(plan: FloorPlan, gains: planner.Gains) -> planner.Scene:
    """Disks and walls of ``plan``, labelled by name or field path; obstacles without their own β get
    the gains' default β."""
    x, y, radius, beta = plan.obstacle_arrays(gains.beta)
    labels = tuple(obstacle.label or f"obstacles[{index}]" for index, obstacle in enumerate(plan.obstacles))
    wall_labels = tuple(wall.label or f"walls[{index}]" for index, wall in enumerate(plan.walls))
    return planner.Scene.from_arrays(x, y, radius, beta, labels=labels, walls=plan.wall_array(gains.beta),
                                     wall_labels=wall_labels)


def reachability_warnings(plan: FloorPlan) -> list[str]:
    """Destinations the plan's default chair cannot reach from the rest of the floor, each with the router's
    reason: a place a trip or a routine to would always fail. A warning, not an error — a plan may be stored
    before its doors are drawn — listed on the plan resource. None for a plan without a default chair."""
    chair = plan_chair(plan)
    if chair is None:
        return []
    scene = plan_scene(plan, plan_gains(plan))
    router = planner.Router(scene, chair.protective_radius)
    places = [(destination.name, x, y) for destination in plan.destinations for x, y, _ in destination.spot_poses()]
    warnings: dict[str, str] = {}
    for index, why in router.unreachable([(x, y) for _, x, y in places]):
        name = places[index][0]
        warnings.setdefault(name, f"destination {name!r} cannot be reached by the plan's chair (r_w "
                                  f"{chair.protective_radius:.2f} m) from the rest of the floor: {why}")
    return list(warnings.values())


def parking_problems(plan: FloorPlan, chairs: Sequence[planner.ChairGeometry]) -> list[tuple[str, str]]:
    """(field path, message) for every spot with a heading that one of `chairs` could not end on facing that
    heading: a chair drives forwards and turns in place, so a spot too close in front of a wall, or at the
    end of a pocket it would have to turn round in, can only be reached by reversing (planner.approach)."""
    sizes = list(dict.fromkeys(chairs))  # each geometry once
    if not sizes:
        return []
    scene = plan_scene(plan, plan_gains(plan))
    problems = []
    for index, destination in enumerate(plan.destinations):
        for k, spot in enumerate(destination.spots or []):
            if spot.theta is None:
                continue
            for chair in sizes:
                if not can_park(scene, chair, (spot.x, spot.y), spot.theta):
                    problems.append((f"destinations[{index}].spots[{k}]",
                                     f"spot {k} ({spot.x:g}, {spot.y:g}) of {destination.name!r}: a chair "
                                     f"(r_w {chair.protective_radius:.2f} m) cannot come in and end on it facing "
                                     f"{spot.theta:g} rad; there is no room to turn onto that heading there "
                                     f"(chairs drive forwards and turn in place): move the spot into the room or "
                                     f"turn its heading"))
                    break
    return problems
