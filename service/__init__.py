"""wheelchair-nav service: floor plans, chairs and trips over REST, driven by the LbCS planner."""

__version__ = "0.1.0"
