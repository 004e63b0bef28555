"""Where the obstacles of paper_example_2.json and paper_example_3.json came from.

The paper (Kumar, Vanualailai & Prasad 2021) says only that Examples 2 and 3 have five "randomly
generated" obstacles with radii between 2 and 10 (Table 2), β_k = 0.001 in Example 2, and α = 0.1 with
β_k randomised between 3 and 10 in Example 3; start (110, 10), target (10, 100), chair as in Example 1.
This script draws such obstacles once from ``numpy.random.default_rng(seed)`` and writes the JSON files;
the JSON files are the source of truth, the script documents the numbers and can regenerate them.

Obstacles are placed in the band around the start-target segment so that some lie on the direct path,
never so close to the start or target that the chair (radius r_w ≈ 5.59) could not stand there, and
with room for the chair between any two of them (merged obstacles would make a concave trap that the
plain potential-field controller cannot leave). The seeds below were chosen with ``--search``, which
simulates each candidate with the planner in both modes and keeps the first seed where the chair arrives.

    python -m floorplans.generate_paper_examples            # rewrite the two JSON files from SEEDS
    python -m floorplans.generate_paper_examples --search   # look for seeds that the planner solves
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Literal

import numpy as np

PLANS_DIR = Path(__file__).resolve().parent / "plans"

START = (110.0, 10.0)
TARGET = (10.0, 100.0)
CHAIR = {"wheelbase": 5.0, "wheel_radius": 2.0, "eta": 3.0, "max_wheel_speed": 1.0}
PROTECTIVE_RADIUS = math.hypot(CHAIR["wheelbase"] / 2, CHAIR["eta"] + CHAIR["wheel_radius"])  # ≈ 5.59
OBSTACLE_COUNT = 5
RADIUS_RANGE = (2.0, 10.0)
# Extra room beyond the chair's protective radius around start/target and between obstacles.
MARGIN = 3.0
# Obstacle centres lie this far (in path fractions) along the start-target segment and sideways from it.
ALONG_RANGE = (0.15, 0.85)
SIDEWAYS_RANGE = (-25.0, 25.0)

# Seeds found with --search (see module docstring); changing them changes the shipped examples.
SEEDS = {2: 1, 3: 0}

# Start headings θ0 (rad) at which the examples are checked: the paper only says "randomly generated".
CHECK_HEADINGS = (0.0, math.pi / 2, math.pi, -math.pi / 2)


def draw_obstacles(seed: int, example: int) -> list[dict[str, float | str]]:
    """Five obstacles for Example 2 or 3, drawn from ``default_rng(seed)`` by rejection sampling."""
    rng = np.random.default_rng(seed)
    sx, sy = START
    tx, ty = TARGET
    length = math.hypot(tx - sx, ty - sy)
    along_x, along_y = (tx - sx) / length, (ty - sy) / length
    side_x, side_y = -along_y, along_x
    obstacles: list[dict[str, float | str]] = []
    while len(obstacles) < OBSTACLE_COUNT:
        radius = round(float(rng.uniform(*RADIUS_RANGE)), 2)
        along = float(rng.uniform(*ALONG_RANGE)) * length
        sideways = float(rng.uniform(*SIDEWAYS_RANGE))
        x = round(sx + along * along_x + sideways * side_x, 2)
        y = round(sy + along * along_y + sideways * side_y, 2)
        # Drawn for every candidate so that each example's β sequence does not depend on rejections.
        beta = 0.001 if example == 2 else round(float(rng.uniform(3.0, 10.0)), 3)
        if not _fits(x, y, radius, obstacles):
            continue
        obstacles.append({"x": x, "y": y, "radius": radius, "label": f"obstacle {len(obstacles) + 1}", "beta": beta})
    return obstacles


def _fits(x: float, y: float, radius: float, placed: list[dict[str, float | str]]) -> bool:
    for px, py in (START, TARGET):
        if math.hypot(x - px, y - py) < radius + PROTECTIVE_RADIUS + MARGIN:
            return False
    for other in placed:
        gap = math.hypot(x - float(other["x"]), y - float(other["y"])) - radius - float(other["radius"])
        if gap < 2 * PROTECTIVE_RADIUS + MARGIN:
            return False
    return True


def on_path_count(obstacles: list[dict[str, float | str]]) -> int:
    """How many obstacles the chair would hit if it drove the straight start-target segment."""
    sx, sy = START
    tx, ty = TARGET
    dx, dy = tx - sx, ty - sy
    count = 0
    for obstacle in obstacles:
        ox, oy, radius = float(obstacle["x"]), float(obstacle["y"]), float(obstacle["radius"])
        t = min(1.0, max(0.0, ((ox - sx) * dx + (oy - sy) * dy) / (dx * dx + dy * dy)))
        if math.hypot(sx + t * dx - ox, sy + t * dy - oy) < radius + PROTECTIVE_RADIUS:
            count += 1
    return count


def plan_dict(example: int, seed: int) -> dict[str, object]:
    obstacles = draw_obstacles(seed, example)
    if example == 2:
        name = f"Paper example 2 (Table 2): five random obstacles, seed {seed}, beta_k = 0.001"
        gains = {"alpha": 2.0, "beta": 0.001, "chi": 1.0}
    else:
        name = f"Paper example 3: five random obstacles, seed {seed}, alpha = 0.1, beta_k in [3, 10]"
        # Every obstacle carries its own β_k; the default only matters for obstacles added later.
        gains = {"alpha": 0.1, "beta": 3.0, "chi": 1.0}
    return {
        "name": name,
        "units": "paper",
        "obstacles": obstacles,
        "destinations": [
            {"name": "start", "x": START[0], "y": START[1]},
            {"name": "target", "x": TARGET[0], "y": TARGET[1]},
        ],
        # The paper's examples keep the paper's speeds (its units are not metres and seconds).
        "chair": {**CHAIR, "comfort": {"speed_shaping": False}},
        "gains": gains,
    }


def solved_by_planner(plan: dict[str, object]) -> tuple[bool, str]:
    """Whether the planner's chair arrives from start at every CHECK_HEADINGS in both modes."""
    from floorplans.loader import parse_plan
    from planner import ChairGeometry, Gains, Scene, simulate

    parsed = parse_plan(plan)
    assert parsed.chair is not None and parsed.gains is not None
    chair = ChairGeometry(**parsed.chair.model_dump(exclude={"comfort"}))
    gains = Gains(**parsed.gains.model_dump())
    scene = Scene.from_arrays(*parsed.obstacle_arrays(parsed.gains.beta))
    notes = []
    modes: tuple[tuple[Literal["paper", "sampled"], float], ...] = (("sampled", 0.05), ("paper", 0.01))
    for mode, dt in modes:
        for heading in CHECK_HEADINGS:
            result = simulate(scene, chair, gains, (*START, heading), TARGET, mode=mode, dt=dt, record=False)
            notes.append(f"{mode} θ0={heading:.2f}: {result.status.value} t={result.time_s:.1f}")
            if result.status.value != "arrived":
                return False, "; ".join(notes)
    return True, "; ".join(notes)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--search", action="store_true", help="try seeds 0, 1, ... with the planner")
    parser.add_argument("--max-seed", type=int, default=200)
    args = parser.parse_args(argv)
    for example in (2, 3):
        seed = SEEDS[example]
        if args.search:
            for candidate in range(args.max_seed):
                if on_path_count(draw_obstacles(candidate, example)) < 2:
                    continue  # the paper's point is avoiding obstacles that fall on the path
                ok, notes = solved_by_planner(plan_dict(example, candidate))
                print(f"example {example} seed {candidate}: {'ok' if ok else 'fails'}: {notes}", flush=True)
                if ok:
                    seed = candidate
                    break
            else:
                print(f"example {example}: no seed below {args.max_seed} works", file=sys.stderr)
                return 1
        path = PLANS_DIR / f"paper_example_{example}.json"
        path.write_text(format_plan(plan_dict(example, seed)), encoding="utf-8")
        blocking = on_path_count(draw_obstacles(seed, example))
        print(f"wrote {path} (seed {seed}, {blocking} obstacles on the direct path)")
    return 0


def format_plan(plan: dict[str, object]) -> str:
    """JSON with one obstacle or destination per line, so diffs of plans stay readable."""
    lines = ["{"]
    items = list(plan.items())
    for index, (key, value) in enumerate(items):
        comma = "," if index < len(items) - 1 else ""
        if isinstance(value, list):
            rows = [f"    {json.dumps(entry, ensure_ascii=False)}" for entry in value]
            inner = ",\n".join(rows)
            lines.append(f"  {json.dumps(key)}: [\n{inner}\n  ]{comma}")
        else:
            lines.append(f"  {json.dumps(key)}: {json.dumps(value, ensure_ascii=False)}{comma}")
    lines.append("}")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
