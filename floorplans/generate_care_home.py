"""How care_home.json is laid out, and the script that writes it.

care_home.json is the source of truth; this script records the design (walls as segments with door
openings, furniture as a few disks each) so that the plan can be changed and regenerated instead of
hand-editing hundreds of disks.

Why the layout looks like this: the planner is, for now, the paper's plain potential-field controller.
Such a controller slides around isolated convex obstacles but gets trapped behind walls and in the
concave cusps between overlapping wall disks. So the home follows the "household" model: the entrance
is in the middle of the south wall of one large shared day space, and every destination is reached
from the entrance by a nearly straight line that crosses no wall and passes furniture with room to
spare. Bedroom, washroom and tea-room doorways face the entrance and are wide enough for the line to
enter at its angle; each room's destination lies on the line from the entrance through its doorway.

    y = 20 ┌──────┬────────┬────────┬────────┬────────┬────────┬──────┐
           │linen │ bed 1  │ bed 2  │ bed 3  │ bed 4  │ bed 5  │sluice│
    y = 15 ├──  ──┴───  ───┴───  ───┴───  ───┴───  ───┴───  ───┴──  ──┤
           │ bedroom corridor (open to the day space, columns)         │
           │                                        lounge zone        │
           │ dining zone                                        ┌──────┤
           ├──────┐                                             │ tea  │
           │ wash │                                             │ room │
           │ room               day space         nurse station └──────┤
    y = 0  └──────┴───────────────────── entrance ─────────────────────┘
          x = 0                           x = 13                      x = 26

    python -m floorplans.generate_care_home           # rewrite plans/care_home.json and check it
    python -m floorplans.generate_care_home --check   # only report design problems
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass

from floorplans.generate_paper_examples import PLANS_DIR, format_plan
from floorplans.loader import parse_plan
from floorplans.model import FloorPlan

# A real powered wheelchair: 0.56 m between the drive wheels, 0.17 m wheels (≈ 13.4" tyres), centre
# point 0.28 m ahead of the axle. η = ς/2 makes the centre point equally agile forward and sideways.
CHAIR = {"wheelbase": 0.56, "wheel_radius": 0.17, "eta": 0.28, "max_wheel_speed": 5.9}  # 5.9 rad/s ≈ 1 m/s
PROTECTIVE_RADIUS = math.hypot(CHAIR["wheelbase"] / 2, CHAIR["eta"] + CHAIR["wheel_radius"])  # ≈ 0.53 m
# β small so furniture only bends the path within about half a metre; α/χ set the pace near the target.
GAINS = {"alpha": 1.0, "beta": 0.01, "chi": 1.0}

WALL_RADIUS = 0.2  # a 0.4 m thick wall
WALL_SPACING = 0.35  # neighbouring wall disks overlap by 0.05 m: no cusp deep enough to hold a chair
DOOR_WIDTH = 1.6  # clear opening between jamb disks; at least 2 r_w + 0.3 = 1.36 m
STAFF_DOOR_WIDTH = 0.9  # store rooms: narrower than the chair (2 r_w ≈ 1.06 m), so it cannot enter
DESTINATION_INSIDE = 1.0  # room destinations lie this far past the doorway along the entrance ray

ENTRANCE = (13.0, 1.5)
WIDTH, DEPTH, BEDROOM_WALL_Y = 26.0, 20.0, 15.0


@dataclass(frozen=True)
class Disk:
    x: float
    y: float
    radius: float
    label: str

    def as_json(self) -> dict[str, object]:
        return {
            "x": round(self.x, 3),
            "y": round(self.y, 3),
            "radius": round(self.radius, 3),
            "label": self.label,
        }


def wall(x0: float, y0: float, x1: float, y1: float, openings: tuple[tuple[float, float], ...] = ()) -> list[Disk]:
    """A straight wall from (x0, y0) to (x1, y1) as overlapping disks.

    ``openings`` are (centre, clear width) measured along the wall from (x0, y0); the jamb disks on
    either side are placed so that the gap between their edges is exactly the clear width.
    """
    length = math.hypot(x1 - x0, y1 - y0)
    ux, uy = (x1 - x0) / length, (y1 - y0) / length
    # Solid pieces of wall between openings, as [start, end] distances along the wall.
    pieces: list[tuple[float, float]] = []
    cursor = 0.0
    for centre, width in sorted(openings):
        half = width / 2 + WALL_RADIUS
        pieces.append((cursor, centre - half))
        cursor = centre + half
    pieces.append((cursor, length))
    disks: list[Disk] = []
    for start, end in pieces:
        count = max(1, math.ceil((end - start) / WALL_SPACING))
        for index in range(count + 1):
            s = start + (end - start) * index / count
            disks.append(Disk(x0 + s * ux, y0 + s * uy, WALL_RADIUS, "wall"))
    return disks


def toward(origin: tuple[float, float], through: tuple[float, float], beyond: float) -> tuple[float, float]:
    """The point ``beyond`` metres past ``through`` on the ray from ``origin`` through ``through``."""
    dx, dy = through[0] - origin[0], through[1] - origin[1]
    length = math.hypot(dx, dy)
    return through[0] + beyond * dx / length, through[1] + beyond * dy / length


def table_with_chairs(x: float, y: float, label: str, chair_angles_deg: tuple[float, ...]) -> list[Disk]:
    disks = [Disk(x, y, 0.55, label)]
    for angle in chair_angles_deg:
        rad = math.radians(angle)
        disks.append(Disk(x + 0.85 * math.cos(rad), y + 0.85 * math.sin(rad), 0.25, f"{label} chair"))
    return disks


def row(x0: float, y0: float, x1: float, y1: float, count: int, radius: float, label: str) -> list[Disk]:
    """A long piece of furniture (bed, sofa, counter) as ``count`` disks from (x0, y0) to (x1, y1)."""
    if count == 1:
        return [Disk(x0, y0, radius, label)]
    return [
        Disk(x0 + (x1 - x0) * i / (count - 1), y0 + (y1 - y0) * i / (count - 1), radius, label) for i in range(count)
    ]


# Bedrooms along the north: (west wall x, east wall x, door centre x). Doors sit on the side of each
# room nearer the entrance so the entrance ray meets the doorway at a shallower angle.
BEDROOMS = [(3.0, 7.0, 5.8), (7.0, 11.0, 9.8), (11.0, 15.0, 13.0), (15.0, 19.0, 16.2), (19.0, 23.0, 20.2)]
WASHROOM_DOOR = (4.0, 3.6)  # on the washroom's east wall x = 4
TEA_ROOM = (22.0, 5.0, 10.0)  # west wall x, south y, north y; opening centred on its west wall
TEA_ROOM_OPENING = 3.0


def build() -> dict[str, object]:
    obstacles: list[Disk] = []
    # Outer walls; the entrance is a 1.8 m opening in the middle of the south wall.
    obstacles += wall(0, 0, WIDTH, 0, openings=((ENTRANCE[0], 1.8),))
    obstacles += wall(WIDTH, 0, WIDTH, DEPTH)
    obstacles += wall(WIDTH, DEPTH, 0, DEPTH)
    obstacles += wall(0, DEPTH, 0, 0)

    # Bedroom front wall with five bedroom doors and two narrow staff doors (linen store, sluice).
    door_openings = tuple((door_x, DOOR_WIDTH) for _, _, door_x in BEDROOMS)
    staff_openings = ((1.5, STAFF_DOOR_WIDTH), (24.5, STAFF_DOOR_WIDTH))
    obstacles += wall(0, BEDROOM_WALL_Y, WIDTH, BEDROOM_WALL_Y, openings=door_openings + staff_openings)
    for x in (3.0, 7.0, 11.0, 15.0, 19.0, 23.0):
        obstacles += wall(x, BEDROOM_WALL_Y, x, DEPTH)

    destinations: list[tuple[str, tuple[float, float]]] = [("entrance", ENTRANCE)]

    # Bedrooms: bed against the side wall away from the door, wardrobe, bedside table, armchair.
    for number, (west, east, door_x) in enumerate(BEDROOMS, start=1):
        goal = toward(ENTRANCE, (door_x, BEDROOM_WALL_Y), DESTINATION_INSIDE)
        destinations.append((f"bedroom {number}", goal))
        door_on_east_side = door_x > (west + east) / 2
        bed_x = west + 0.75 if door_on_east_side or door_x == (west + east) / 2 else east - 0.75
        obstacles += row(bed_x, DEPTH - 0.75, bed_x, DEPTH - 1.85, 3, 0.45, f"bed {number}")
        side = 1.0 if bed_x < (west + east) / 2 else -1.0
        obstacles.append(Disk(bed_x + side * 0.85, DEPTH - 0.5, 0.25, f"bedside table {number}"))
        far_x = east - 0.55 if side > 0 else west + 0.55
        obstacles += row(far_x, DEPTH - 0.55, far_x, DEPTH - 1.35, 2, 0.3, f"wardrobe {number}")
        obstacles.append(Disk(bed_x + side * 0.9, DEPTH - 2.75, 0.4, f"armchair, bedroom {number}"))

    # Washroom in the south-west corner, its door facing the entrance.
    obstacles += wall(4.0, 0, 4.0, 7.0, openings=((WASHROOM_DOOR[1], DOOR_WIDTH),))
    obstacles += wall(0, 7.0, 4.0, 7.0)
    obstacles += [
        Disk(0.6, 6.0, 0.35, "toilet"),
        Disk(0.5, 4.6, 0.3, "basin"),
        Disk(0.7, 1.0, 0.45, "shower seat"),
        Disk(3.1, 6.3, 0.25, "laundry basket"),
    ]
    destinations.append(("washroom", toward(ENTRANCE, WASHROOM_DOOR, DESTINATION_INSIDE)))

    # Tea room: an alcove on the east wall with a wide opening toward the entrance.
    tea_west, tea_south, tea_north = TEA_ROOM
    tea_centre = (tea_south + tea_north) / 2
    obstacles += wall(tea_west, tea_south, tea_west, tea_north, openings=((tea_centre - tea_south, TEA_ROOM_OPENING),))
    obstacles += wall(tea_west, tea_south, WIDTH, tea_south)
    obstacles += wall(tea_west, tea_north, WIDTH, tea_north)
    obstacles += row(WIDTH - 0.55, tea_south + 0.9, WIDTH - 0.55, tea_north - 0.9, 4, 0.35, "tea counter")
    obstacles.append(Disk(24.0, tea_north - 0.9, 0.4, "tea table"))
    obstacles.append(Disk(24.2, tea_south + 0.75, 0.3, "tea trolley"))
    destinations.append(("tea room", toward(ENTRANCE, (tea_west, tea_centre), DESTINATION_INSIDE)))

    # Dining zone (west of the day space): the chair pulls up to dining table 1 facing the entrance.
    dining_goal = (7.6, 5.6)
    destinations.append(("dining room", dining_goal))
    obstacles += table_with_chairs(6.8, 6.75, "dining table 1", (90.0, 180.0, 0.0))
    obstacles += table_with_chairs(5.6, 10.4, "dining table 2", (0.0, 90.0, 180.0, 270.0))
    obstacles += table_with_chairs(3.3, 12.6, "dining table 3", (0.0, 180.0))
    obstacles += row(0.55, 8.0, 0.55, 12.5, 4, 0.3, "sideboard")

    # Nurse station south-east of the entrance: a desk the chair stops in front of.
    destinations.append(("nurse station", (18.6, 3.1)))
    obstacles += row(20.0, 2.4, 20.0, 4.2, 3, 0.4, "nurse station desk")
    obstacles.append(Disk(20.9, 3.3, 0.3, "nurse chair"))
    obstacles += row(25.5, 1.0, 25.5, 2.6, 3, 0.3, "medicine cabinet")
    obstacles.append(Disk(23.0, 3.8, 0.35, "aquarium"))
    obstacles.append(Disk(7.5, 0.75, 0.3, "display cabinet"))

    # Lounge zone in the north-east, beyond the tea room: armchairs around a coffee table, sofa, TV.
    destinations.append(("lounge", (19.9, 10.3)))
    obstacles.append(Disk(22.3, 12.2, 0.45, "coffee table"))
    obstacles += [
        Disk(21.1, 11.1, 0.4, "armchair 1"),
        Disk(23.5, 11.1, 0.4, "armchair 2"),
        Disk(23.7, 13.3, 0.4, "armchair 3"),
    ]
    obstacles += row(21.0, 13.7, 22.2, 13.9, 3, 0.4, "sofa")
    obstacles += row(25.55, 11.3, 25.55, 13.0, 3, 0.3, "tv unit")

    # Structural columns along the open bedroom corridor, between the entrance rays.
    for x in (8.3, 11.5, 14.5, 17.8):
        obstacles.append(Disk(x, 12.9, 0.2, "column"))
    obstacles.append(Disk(8.5, 6.86, 0.4, "planter"))
    obstacles.append(Disk(18.87, 6.94, 0.4, "planter"))

    return {
        "name": "Rosewood House, ground floor (one-storey care home household, 26 m x 20 m)",
        "units": "m",
        "obstacles": _without_duplicates([disk.as_json() for disk in obstacles]),
        "destinations": [{"name": name, "x": round(x, 3), "y": round(y, 3)} for name, (x, y) in destinations],
        "chair": dict(CHAIR),
        "gains": dict(GAINS),
    }


def _without_duplicates(disks: list[dict[str, object]]) -> list[dict[str, object]]:
    # Walls meeting at a corner both end on the same disk; one copy is enough (two would double β there).
    seen: set[tuple[object, object, object]] = set()
    unique = []
    for disk in disks:
        key = (disk["x"], disk["y"], disk["radius"])
        if key not in seen:
            seen.add(key)
            unique.append(disk)
    return unique


def design_problems(plan: FloorPlan, margin: float = 0.15) -> list[str]:
    """Where the plan breaks its own design rules: every destination, and the straight line to it
    from the entrance, keeps ``margin`` metres beyond the chair's protective radius from every disk."""
    entrance = plan.destination("entrance")
    problems = []
    for destination in plan.destinations:
        for obstacle in plan.obstacles:
            needed = obstacle.radius + PROTECTIVE_RADIUS + margin
            where = f"{obstacle.label} at ({obstacle.x}, {obstacle.y})"
            at_goal = math.hypot(destination.x - obstacle.x, destination.y - obstacle.y)
            if at_goal < needed:
                problems.append(f"{destination.name}: {where} is {at_goal:.2f} away, needs {needed:.2f}")
            if destination is entrance:
                continue
            on_path = _segment_distance(entrance.x, entrance.y, destination.x, destination.y, obstacle.x, obstacle.y)
            if on_path < needed:
                problems.append(
                    f"entrance -> {destination.name}: passes {where} {on_path:.2f} from its centre, needs {needed:.2f}"
                )
    return problems


def _segment_distance(ax: float, ay: float, bx: float, by: float, px: float, py: float) -> float:
    dx, dy = bx - ax, by - ay
    t = min(1.0, max(0.0, ((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy)))
    return math.hypot(ax + t * dx - px, ay + t * dy - py)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="report design problems, write nothing")
    args = parser.parse_args(argv)
    data = build()
    plan = parse_plan(data)
    problems = design_problems(plan)
    for problem in problems:
        print(problem)
    print(f"{len(plan.obstacles)} obstacles, {len(plan.destinations)} destinations, {len(problems)} design problems")
    if not args.check:
        path = PLANS_DIR / "care_home.json"
        path.write_text(format_plan(data), encoding="utf-8")
        print(f"wrote {path}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
