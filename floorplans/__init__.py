"""Floor plans: obstacles, walls, named destinations and chair/gains defaults, as validated JSON.

from floorplans import load_plan
plan = load_plan("care_home")              # a shipped sample, or a path to a .json file
x, y, radius, beta = plan.obstacle_arrays(default_beta=plan.gains.beta)
walls = plan.wall_array(default_beta=plan.gains.beta)   # (n, 6): x1, y1, x2, y2, thickness, beta
goal = plan.destination("Dining room")     # case-insensitive
"""

from floorplans.errors import FloorPlanError, Issue
from floorplans.loader import PLANS_DIR, load_plan, parse_plan, sample_plan_names, sample_plan_path
from floorplans.model import Chair, Destination, FloorPlan, Gains, Obstacle, Spot, Wall

__all__ = [
    "PLANS_DIR",
    "Chair",
    "Destination",
    "FloorPlan",
    "FloorPlanError",
    "Gains",
    "Issue",
    "Obstacle",
    "Spot",
    "Wall",
    "load_plan",
    "parse_plan",
    "sample_plan_names",
    "sample_plan_path",
]
