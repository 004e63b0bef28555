"""Seeded floors the planner was not tuned to: corridors with alcoves, ring corridors, a dining room behind
one door, furnished rooms — for the liveness benchmark and the fleet's property tests.

Every floor is a validated `FloorPlan` (the care home's chair and gains) whose destinations are the places
chairs park: alcoves off a corridor or a ring, the hall's parking bays and the table places of a dining
room, free spots between furniture. The places are off the through-ways on the corridor, ring and dining
floors, so that any assignment of chairs to places can be driven (a chair can always wait in a free
alcove); in a furnished room some places may be enclosed by furniture, which a solo run finds out.

    python -m floorplans.generate_floors ring 7        # print the plan of ring floor, seed 7, as JSON
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
from collections.abc import Callable
from dataclasses import dataclass

from floorplans.generate_care_home import CHAIR, GAINS, PROTECTIVE_RADIUS, Disk, Segment, wall
from floorplans.loader import parse_plan
from floorplans.model import FloorPlan
from floorplans.planning import plan_chair, plan_gains, plan_scene
from planner.approach import can_park

NORTH, SOUTH, EAST, WEST = math.pi / 2, -math.pi / 2, 0.0, math.pi
WALL = 0.15  # wall thickness of every generated floor, m
ALCOVE = 1.6  # clear width and depth of an alcove, m: a chair's disk (1.06 m) and room to turn
ALCOVE_DOOR = 1.4  # its opening, m: the care home's room doors
SPACING = 2.0 * PROTECTIVE_RADIUS + 0.1  # least distance between two places, m
KINDS = ("corridor", "ring", "dining", "furnished")

Place = tuple[float, float, float | None]  # x, y (m), heading (rad) or None: where a chair parks


@dataclass(frozen=True)
class GeneratedFloor:
    """One generated floor: its kind, seed, the validated plan and the places chairs start from and go to."""

    kind: str
    seed: int
    plan: FloorPlan
    places: tuple[Place, ...]
    #: Places chairs start from in a rush (the dining floor's hall), or empty: any place.
    starts: tuple[Place, ...] = ()
    #: Places a rush goes to (the dining floor's tables), or empty: any place.
    goals: tuple[Place, ...] = ()


def _box(x0: float, y0: float, x1: float, y1: float, label: str,
         doors: dict[str, tuple[tuple[float, float], ...]] | None = None) -> list[Segment]:
    """Four walls round a rectangle (centre lines), with door openings per side (south, east, north, west),
    each (centre along the side from its first corner, clear width)."""
    doors = doors or {}
    return (wall(x0, y0, x1, y0, WALL, label, doors.get("south", ()))
            + wall(x1, y0, x1, y1, WALL, label, doors.get("east", ()))
            + wall(x0, y1, x1, y1, WALL, label, doors.get("north", ()))
            + wall(x0, y0, x0, y1, WALL, label, doors.get("west", ())))


def _alcove_positions(rng: random.Random, start: float, end: float, count: int) -> list[float]:
    """Centres of up to `count` alcoves along a wall from `start` to `end`, each with its side walls clear
    of the next one's."""
    pitch = ALCOVE + 2 * WALL + 0.3
    slots = [start + pitch / 2 + k * pitch for k in range(int((end - start) // pitch))]
    return sorted(rng.sample(slots, min(count, len(slots))))


def _alcoves(along: list[float], y_wall: float, outward: float, label: str) -> tuple[list[Segment], list[Place]]:
    """Alcoves off a horizontal wall at height `y_wall`, going `outward` (+1 north, −1 south): their side and
    back walls, and the place in each (facing out, the way a chair that drove in turns to leave)."""
    walls: list[Segment] = []
    places: list[Place] = []
    half = ALCOVE / 2 + WALL / 2
    depth = ALCOVE + WALL
    for x in along:
        walls += wall(x - half, y_wall, x - half, y_wall + outward * depth, WALL, label)
        walls += wall(x + half, y_wall, x + half, y_wall + outward * depth, WALL, label)
        walls += wall(x - half, y_wall + outward * depth, x + half, y_wall + outward * depth, WALL, label)
        places.append((x, y_wall + outward * (WALL / 2 + ALCOVE / 2), None))
    return walls, places


def corridor(seed: int) -> GeneratedFloor:
    """A corridor 10-16 m long and 1.5-2.2 m wide (two chairs pass where it is 2.2 m wide, not where it is
    1.5 m), alcoves off both sides, a bay at each end."""
    rng = random.Random(f"corridor {seed}")
    length, width = rng.uniform(10.0, 16.0), rng.uniform(1.5, 2.2)
    south, north = -WALL / 2, width + WALL / 2
    north_x = _alcove_positions(rng, 1.6, length - 1.6, rng.randint(2, 6))
    south_x = _alcove_positions(rng, 1.6, length - 1.6, rng.randint(2, 6))
    walls = _box(0.0, south, length, north, "corridor wall", {
        "north": tuple((x, ALCOVE_DOOR) for x in north_x), "south": tuple((x, ALCOVE_DOOR) for x in south_x)})
    north_walls, north_places = _alcoves(north_x, north, 1.0, "alcove wall")
    south_walls, south_places = _alcoves(south_x, south, -1.0, "alcove wall")
    ends = [(0.8, width / 2, None), (length - 0.8, width / 2, None)]
    places = [*ends, *north_places, *south_places]
    return _floor("corridor", seed, f"corridor {length:.1f} m x {width:.2f} m", walls + north_walls + south_walls,
                  [], places)


def ring(seed: int) -> GeneratedFloor:
    """A ring corridor 1.6-2.6 m wide round a solid block, alcoves off its outer wall."""
    rng = random.Random(f"ring {seed}")
    width = rng.uniform(1.6, 2.6)
    outer_w, outer_d = rng.uniform(10.0, 16.0), rng.uniform(7.0, 11.0)
    inner = width + WALL
    north_x = _alcove_positions(rng, 1.0, outer_w - 1.0, rng.randint(3, 6))
    south_x = _alcove_positions(rng, 1.0, outer_w - 1.0, rng.randint(3, 6))
    walls = _box(0.0, 0.0, outer_w, outer_d, "outer wall", {
        "north": tuple((x, ALCOVE_DOOR) for x in north_x), "south": tuple((x, ALCOVE_DOOR) for x in south_x)})
    walls += _box(inner, inner, outer_w - inner, outer_d - inner, "inner wall")
    north_walls, north_places = _alcoves(north_x, outer_d, 1.0, "alcove wall")
    south_walls, south_places = _alcoves(south_x, 0.0, -1.0, "alcove wall")
    return _floor("ring", seed, f"ring corridor {width:.2f} m wide round {outer_w:.1f} m x {outer_d:.1f} m",
                  walls + north_walls + south_walls, [], [*north_places, *south_places])


def dining(seed: int) -> GeneratedFloor:
    """A hall with parking bays along its walls and, through one door 1.4-1.8 m wide, a dining room with
    2-4 tables and a place facing each table on two or four sides: the noon rush goes from the bays to the
    tables."""
    rng = random.Random(f"dining {seed}")
    door = rng.uniform(1.4, 1.8)
    hall_w, depth = rng.uniform(5.0, 7.0), rng.uniform(7.0, 10.0)
    room_w = rng.uniform(7.0, 10.0)
    door_y = rng.uniform(door / 2 + 1.0, depth - door / 2 - 1.0)
    walls = _box(0.0, 0.0, hall_w + room_w, depth, "outer wall")
    walls += wall(hall_w, 0.0, hall_w, depth, WALL, "dining room wall", ((door_y, door),))
    # Bays: along the hall's west wall and its south and north walls, facing the wall (driven into).
    bays: list[Place] = []
    y = 0.9
    while y <= depth - 0.9:
        bays.append((0.9, y, WEST))
        y += SPACING + 0.15
    for x in (2.3 + k * (SPACING + 0.15) for k in range(int((hall_w - 3.5) // (SPACING + 0.15)) + 1)):
        if x <= hall_w - 1.5:
            bays += [(x, 0.9, SOUTH), (x, depth - 0.9, NORTH)]
    # Tables on a grid in the dining room, each a disk with places facing it north and south, and east and
    # west where its cell is wide enough.
    obstacles: list[Disk] = []
    tables: list[Place] = []
    columns = max(1, min(3, int(room_w // 3.2)))
    rows = max(1, min(3, int(depth // 4.0)))  # room for a place on either side of a table
    cells = [(c, r) for c in range(columns) for r in range(rows)]
    for c, r in rng.sample(cells, rng.randint(max(1, len(cells) - 1), len(cells))):
        cell_w, cell_d = room_w / columns, depth / rows
        tx = hall_w + (c + 0.5) * cell_w
        ty = (r + 0.5) * cell_d
        radius = rng.uniform(0.4, 0.55)
        obstacles.append(Disk(tx, ty, radius, "dining table"))
        gap = radius + PROTECTIVE_RADIUS + 0.2
        if cell_d >= 2 * gap + 2 * PROTECTIVE_RADIUS + 0.3:
            tables += [(tx, ty - gap, NORTH), (tx, ty + gap, SOUTH)]
        if cell_w >= 2 * gap + 2 * PROTECTIVE_RADIUS + 0.6 and rng.random() < 0.5:
            tables += [(tx - gap, ty, EAST), (tx + gap, ty, WEST)]
    return _floor("dining", seed, f"hall and dining room through one {door:.2f} m door", walls, obstacles,
                  [*bays, *tables], starts=bays, goals=tables)


def furnished(seed: int) -> GeneratedFloor:
    """A room 9-14 m x 7-10 m with 10-18 pieces of furniture (disks 0.25-0.7 m) strewn at random, and places
    between them."""
    rng = random.Random(f"furnished {seed}")
    w, d = rng.uniform(9.0, 14.0), rng.uniform(7.0, 10.0)
    walls = _box(0.0, 0.0, w, d, "outer wall")
    obstacles: list[Disk] = []
    for _ in range(400):
        if len(obstacles) >= rng.randint(10, 18):
            break
        radius = rng.uniform(0.25, 0.7)
        x, y = rng.uniform(radius + 0.1, w - radius - 0.1), rng.uniform(radius + 0.1, d - radius - 0.1)
        # Furniture apart from furniture by at least a narrow passage, or touching it (a suite).
        gaps = [math.hypot(x - o.x, y - o.y) - radius - o.radius for o in obstacles]
        if all(g >= 1.3 or g <= 0.0 for g in gaps) and all(g > -0.5 * radius for g in gaps):
            obstacles.append(Disk(x, y, radius, "furniture"))
    places: list[Place] = []
    clear = PROTECTIVE_RADIUS + 0.15
    for _ in range(2000):
        if len(places) >= 16:
            break
        x, y = rng.uniform(clear + WALL, w - clear - WALL), rng.uniform(clear + WALL, d - clear - WALL)
        if all(math.hypot(x - o.x, y - o.y) >= o.radius + clear for o in obstacles) and all(
                math.hypot(x - p[0], y - p[1]) >= SPACING + 0.4 for p in places):
            places.append((x, y, rng.choice([None, rng.uniform(-math.pi, math.pi)])))
    return _floor("furnished", seed, f"furnished room {w:.1f} m x {d:.1f} m", walls, obstacles, places)


GENERATORS: dict[str, Callable[[int], GeneratedFloor]] = {
    "corridor": corridor, "ring": ring, "dining": dining, "furnished": furnished}


def generate_floor(kind: str, seed: int) -> GeneratedFloor:
    """The floor of `kind` (one of KINDS) for `seed`; the same pair always gives the same floor."""
    if kind not in GENERATORS:
        raise ValueError(f"unknown floor kind {kind!r}; one of {', '.join(KINDS)}")
    return GENERATORS[kind](seed)


def _floor(kind: str, seed: int, name: str, walls: list[Segment], obstacles: list[Disk], places: list[Place],
           starts: list[Place] | None = None, goals: list[Place] | None = None) -> GeneratedFloor:
    """The floor as a validated plan, without the places a chair could not park on facing their heading (too
    close in front of a wall or in a pocket it would have to turn round in: planner.approach)."""
    floor = _plan_of(kind, seed, name, walls, obstacles, places, starts, goals)
    scene, chair = plan_scene(floor.plan, plan_gains(floor.plan)), plan_chair(floor.plan)
    assert chair is not None
    unparkable = {p for p in floor.places if not can_park(scene, chair, (p[0], p[1]), p[2])}
    if not unparkable:
        return floor

    def kept(subset: list[Place] | None) -> list[Place] | None:
        return None if subset is None else [p for p, r in zip(places, floor.places, strict=True)
                                            if r not in unparkable and p in subset]

    return _plan_of(kind, seed, name, walls, obstacles, kept(places) or [], kept(starts), kept(goals))


def _plan_of(kind: str, seed: int, name: str, walls: list[Segment], obstacles: list[Disk], places: list[Place],
             starts: list[Place] | None, goals: list[Place] | None) -> GeneratedFloor:
    def spot(place: Place) -> dict[str, object]:
        x, y, theta = place
        return {"x": round(x, 3), "y": round(y, 3), **({} if theta is None else {"theta": round(theta, 4)})}

    rounded = [(round(x, 3), round(y, 3), None if th is None else round(th, 4)) for x, y, th in places]
    plan = parse_plan({
        "name": f"{kind} {seed}: {name}", "units": "m",
        "obstacles": [disk.as_json() for disk in obstacles],
        "walls": [segment.as_json() for segment in walls],
        "destinations": [{"name": f"place {k + 1}", "x": x, "y": y, "spots": [spot((x, y, th))]}
                         for k, (x, y, th) in enumerate(rounded)],
        "chair": dict(CHAIR), "gains": dict(GAINS),
    }, source=f"{kind} {seed}")

    def pick(subset: list[Place] | None) -> tuple[Place, ...]:
        return tuple(rounded[places.index(p)] for p in subset) if subset else ()

    return GeneratedFloor(kind, seed, plan, tuple(rounded), pick(starts), pick(goals))


Trip = tuple[tuple[float, float, float], Place]  # a chair's start pose (x, y, θ) and the place it goes to


def trip_set(floor: GeneratedFloor, seed: int, chairs: tuple[int, int] = (6, 12)) -> list[Trip]:
    """Chairs sent at once on `floor`: between `chairs` of them (fewer where the floor has too few places),
    each from a place of its own to another place no other chair goes to. On the dining floor, the noon
    rush (bays to tables) or, for odd seeds, its return; elsewhere any place to any other, so chairs also
    swap places. At least two places stay free where chairs may swap, so any such assignment can be driven
    on the corridor and ring floors (a chair can always wait in a free alcove)."""
    rng = random.Random(f"trips {floor.kind} {floor.seed} {seed}")
    if floor.starts and floor.goals:
        froms, tos = (floor.starts, floor.goals) if seed % 2 == 0 else (floor.goals, floor.starts)
        count = min(rng.randint(*chairs), len(froms), len(tos))
        starts = rng.sample(list(froms), count)
        goals = rng.sample(list(tos), count)
    else:
        count = min(rng.randint(*chairs), len(floor.places) - 2)
        starts = rng.sample(list(floor.places), count)
        while True:
            goals = rng.sample(list(floor.places), count)
            if all(goal != start for start, goal in zip(starts, goals, strict=True)):
                break
    return [((x, y, rng.uniform(-math.pi, math.pi) if theta is None else theta), goal)
            for (x, y, theta), goal in zip(starts, goals, strict=True)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m floorplans.generate_floors", description=__doc__.split("\n")[0])
    parser.add_argument("kind", choices=KINDS)
    parser.add_argument("seed", type=int)
    args = parser.parse_args(argv)
    floor = generate_floor(args.kind, args.seed)
    json.dump(floor.plan.model_dump(mode="json", exclude_none=True), sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
