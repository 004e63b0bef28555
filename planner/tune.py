"""Choosing the gains: sweep α, β, χ and the route look-ahead over a seeded set of trips on a
floor and take the fastest setting that keeps every trip safe and comfortable.

The paper leaves the choice of gains open (its future work). Here a setting qualifies only if every trip
arrives, keeps clearance and keeps every comfort limit on every tick; among those, the shortest median
trip time wins (ties: the shorter p90). If none qualifies, the choice is the setting under which every trip
arrives with clearance kept and the comfort limits were overridden on the fewest ticks (then the fastest),
and the result says so. Routes do not depend on the gains, so each trip is routed once.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from planner.following import route_keep_clear
from planner.model import ChairGeometry, ComfortLimits, Gains, Scene
from planner.routing import NoRoute, Router
from planner.simulation import DEFAULT_DT, SimulationResult, Status, simulate


@dataclass(frozen=True)
class Setting:
    alpha: float
    beta: float
    chi: float
    lookahead: float


@dataclass(frozen=True)
class SettingResult:
    setting: Setting
    arrived: int
    trips: int
    min_clearance: float  # m, over every trip
    comfort_kept: int  # trips that kept every comfort limit on every tick
    median_time_s: float
    p90_time_s: float
    overridden_ticks: int = 0  # over every trip: ticks where a safety check or hard cap overrode the limits

    @property
    def qualifies(self) -> bool:
        return self.arrived == self.trips and self.comfort_kept == self.trips and self.min_clearance > 0.0


@dataclass(frozen=True)
class TuneResult:
    results: tuple[SettingResult, ...]
    choice: SettingResult | None  # None: no setting has every trip arrive with clearance kept
    trips: tuple[tuple[tuple[float, float, float], tuple[float, float]], ...]
    unroutable: int  # sampled trips left out because no route exists
    fallback: bool  # True: none kept every comfort limit either; the choice overrode them least


def sample_trips(places: Sequence[tuple[float, float, float]], count: int, seed: int
                 ) -> list[tuple[tuple[float, float, float], tuple[float, float]]]:
    """`count` ordered pairs of distinct places (x, y, θ), drawn with `seed`: start pose and goal point."""
    pairs = [(a, b) for a, b in itertools.permutations(range(len(places)), 2)]
    rng = np.random.default_rng(seed)
    chosen = rng.permutation(len(pairs))[: min(count, len(pairs))]
    return [(places[pairs[i][0]], places[pairs[i][1]][:2]) for i in chosen]


def tune(scene_for: Callable[[float], Scene], chair: ChairGeometry,
         trips: Sequence[tuple[tuple[float, float, float], tuple[float, float]]], alphas: Sequence[float],
         betas: Sequence[float], chis: Sequence[float], lookaheads: Sequence[float], *, dt: float = DEFAULT_DT,
         workers: int = 2) -> TuneResult:
    """Every combination of the given values over `trips` (start pose, goal), routed, in sampled mode with
    the chair's comfort limits (the defaults if it has none). `scene_for(β)` is the floor with β as the
    default of every obstacle that has none of its own."""
    limits = chair.comfort or ComfortLimits()
    scenes = {beta: scene_for(beta) for beta in betas}
    router = Router(scenes[betas[0]], chair.protective_radius)
    routed = []
    unroutable = 0
    for start, goal in trips:
        try:
            routed.append((start, goal, router.route(start[:2], goal, keep_clear=route_keep_clear(limits)).waypoints))
        except NoRoute:
            unroutable += 1
    settings = [Setting(a, b, c, look) for a, b, c, look in itertools.product(alphas, betas, chis, lookaheads)]

    def run(setting: Setting) -> SettingResult:
        comfort = dataclasses.replace(limits, lookahead=setting.lookahead)
        shaped = dataclasses.replace(chair, comfort=comfort)
        gains = Gains(setting.alpha, setting.beta, setting.chi)
        outcomes: list[SimulationResult] = [
            simulate(scenes[setting.beta], shaped, gains, start, goal, waypoints=points, dt=dt, record=False)
            for start, goal, points in routed]
        times = np.array([r.time_s for r in outcomes if r.status is Status.ARRIVED])
        return SettingResult(
            setting, sum(r.status is Status.ARRIVED for r in outcomes), len(outcomes),
            min((r.min_clearance for r in outcomes), default=math.inf),
            sum(r.comfort is not None and r.comfort.within(comfort) for r in outcomes),
            float(np.median(times)) if times.size else math.inf,
            float(np.percentile(times, 90)) if times.size else math.inf,
            sum(r.comfort.overridden_ticks for r in outcomes if r.comfort is not None))

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:  # the kernels release the GIL
        results = tuple(pool.map(run, settings))
    qualified = [r for r in results if r.qualifies]
    fallback = not qualified
    if fallback:
        # No setting keeps every limit on every trip: among those where every trip arrives with clearance kept,
        # the one the safety checks and hard caps overrode least, then the fastest.
        safe = [r for r in results if r.arrived == r.trips and r.min_clearance > 0.0]
        choice = min(safe, key=lambda r: (r.overridden_ticks, r.median_time_s, r.p90_time_s)) if safe else None
    else:
        choice = min(qualified, key=lambda r: (r.median_time_s, r.p90_time_s))
    return TuneResult(results, choice, tuple((s, g) for s, g, _ in routed), unroutable, fallback)
