"""Speed shaping (beyond the paper): how fast the chair goes along the direction LbCS chooses.

The LbCS law (eq. 20) decides where to go; these kernels decide only the speed, as a positive factor on
its wheel speeds, so dL/dt keeps its sign (it is linear in the factor). The speed follows a jerk-limited
profile, the kind an online trajectory generator gives: each tick takes the largest acceleration within
the jerk and acceleration limits from which the chair can still brake, within the deceleration and jerk
limits and ending with zero acceleration (no jolt at the stop), to every speed limit ahead on its route
(a corner, a narrow stretch, the goal) by the time it gets there.

numba caches a compiled kernel by its own file's time stamp: kernels.py's cached functions (run,
sampled_tick) hold these compiled in, so after changing this file touch kernels.py (or delete the
__pycache__ *.nbi/*.nbc files) or they keep running the old code.

`zones` rows are (s_from, s_to, v_max): along the route, from arc length s_from (m) to s_to, the
chair's speed must not exceed v_max (m/s). The goal is the row (s_total, inf, 0).
"""

from __future__ import annotations

import math

import numpy as np

from planner.jit import FloatArray, kernel

Z_FROM, Z_TO, Z_SPEED = 0, 1, 2
N_ZONE_COLS = 3
NO_ZONES = np.empty((0, N_ZONE_COLS))

# Speeds within this of a limit meet it (m/s): the bisection's own resolution is about 1e-7.
_SLACK = 1e-6
# Ticks of travel at the current speed kept in hand before every limit: the sampled profile brakes a little
# later than the continuous one it is checked against.
LAG_TICKS = 2.0
# Bisection steps for the tick's acceleration: 2⁻²⁰ of the jerk step, far below anything felt.
_BISECTIONS = 20


@kernel
def braking_distance(v: float, a: float, v_end: float, decel: float, jerk: float) -> float:
    """Distance, m, in which a jerk-limited brake takes speed v (m/s) with acceleration a (m/s²) down to
    v_end with zero acceleration at the end, decelerating at most `decel` (m/s²) and changing the
    acceleration at most at `jerk` (m/s³). 0 when no braking is needed."""
    if v + (0.5 * a * a / jerk if a > 0.0 else 0.0) <= v_end:
        return 0.0  # speeding up, if at all, levels off at or below v_end
    if a < 0.0 and v - 0.5 * a * a / jerk <= v_end:
        # Easing the deceleration off from now takes the speed to v_end or below: the distance is to where
        # it passes v_end, v + a·t + jerk·t²/2 = v_end.
        t = (-a - math.sqrt(max(0.0, a * a - 2.0 * jerk * (v - v_end)))) / jerk
        return max(0.0, v * t + 0.5 * a * t * t + jerk * t * t * t / 6.0)
    # Three phases: the acceleration ramps from a to −p, holds −p for t2, ramps back to 0. The peak p of a
    # triangular profile (t2 = 0) is √(jerk·(v − v_end) + a²/2), more than −a here; above `decel` the
    # profile holds −decel instead (reached from above, or from below when a is past the limit).
    p = math.sqrt(jerk * (v - v_end) + 0.5 * a * a)
    sign = -1.0
    if p > decel:
        p = decel
        if a < -decel:
            sign = 1.0
    t1 = abs(a + p) / jerk
    d1 = v * t1 + 0.5 * a * t1 * t1 + sign * jerk * t1 * t1 * t1 / 6.0
    v2 = v + a * t1 + 0.5 * sign * jerk * t1 * t1
    t3 = p / jerk
    v3 = v_end + 0.5 * p * p / jerk
    t2 = max(0.0, (v2 - v3) / p)
    d2 = v2 * t2 - 0.5 * p * t2 * t2
    d3 = v3 * t3 - 0.5 * p * t3 * t3 + jerk * t3 * t3 * t3 / 6.0
    return max(0.0, d1 + d2 + d3)


@kernel
def _feasible(v0: float, a1: float, dt: float, s: float, cap: float, zones: FloatArray, decel: float, jerk: float,
              lag: float, slack: float) -> bool:
    """Whether acceleration a1 held for dt from speed v0 at route position s keeps the chair able to
    meet the speed cap now and every zone ahead, each raised by `slack` m/s, with `lag` ticks of travel in
    hand."""
    v1 = v0 + a1 * dt
    if v1 <= 0.0:
        return True  # standing still meets every limit
    travel = 0.5 * (v0 + v1) * dt
    peak = v1 + (0.5 * a1 * a1 / jerk if a1 > 0.0 else 0.0) - _SLACK  # where speeding up levels off
    if peak > cap + slack:
        return False
    for k in range(zones.shape[0]):
        if zones[k, Z_TO] <= s:
            continue  # passed
        ahead = zones[k, Z_FROM] - s - travel
        if ahead <= 0.0:
            if peak > zones[k, Z_SPEED] + slack:
                return False
        elif braking_distance(v1, a1, zones[k, Z_SPEED] + slack, decel, jerk) > ahead - lag * v1 * dt:
            return False
    return True


@kernel
def _largest_feasible(v0: float, lo: float, hi: float, dt: float, s: float, cap: float, zones: FloatArray,
                      decel: float, jerk: float, lag: float, slack: float) -> float:
    """The largest acceleration in [lo, hi] that is `_feasible`, lo being so (bisection)."""
    low, high = lo, hi
    for _ in range(_BISECTIONS):
        mid = 0.5 * (low + high)
        if _feasible(v0, mid, dt, s, cap, zones, decel, jerk, lag, slack):
            low = mid
        else:
            high = mid
    return low


@kernel
def next_speed(v0: float, a0: float, dt: float, s: float, cap: float, zones: FloatArray, accel: float, decel: float,
               jerk: float) -> tuple[float, float, bool]:
    """The profile's next tick: (speed m/s, acceleration m/s², met) for a chair at speed v0 with
    acceleration a0 at route position s (m), under an instantaneous cap (m/s).

    The acceleration is the largest in [a0 − jerk·dt, a0 + jerk·dt] ∩ [−decel, accel] from which every
    limit can still be met; when none is (a limit came too suddenly, e.g. the route changed), the largest
    from which the limits raised by the least slack can (braking no harder than the comfort limits
    allow), and `met` is False if even the hardest braking misses one.
    """
    if v0 <= 0.0:
        a0 = max(a0, 0.0)  # at rest nothing decelerates
    lo = max(-decel, a0 - jerk * dt)
    hi = min(accel, a0 + jerk * dt)
    if hi < lo:  # a0 outside the limits (a stop from outside): come back towards them
        hi = lo
    # No harder than the chair can ease off from before it comes to rest — easing off from a in steps of
    # jerk·dt loses a²/2·jerk + |a|·dt/2 of speed, and a tick more is kept in hand: braking beyond that ends
    # in a jolt at the stop.
    lo = max(lo, min(hi, -jerk * (math.sqrt(dt * dt + 2.0 * max(v0, 0.0) / jerk) - dt)))
    met = True
    if _feasible(v0, hi, dt, s, cap, zones, decel, jerk, LAG_TICKS, 0.0):
        a1 = hi
    elif _feasible(v0, lo, dt, s, cap, zones, decel, jerk, LAG_TICKS, 0.0):
        a1 = _largest_feasible(v0, lo, hi, dt, s, cap, zones, decel, jerk, LAG_TICKS, 0.0)
    else:
        # No acceleration within the limits meets every speed limit (one came too suddenly): a limit is missed
        # only if even the hardest braking breaks one without the ticks in hand. The profile then follows the
        # limits raised by the least slack that the hardest braking meets — braking as hard as that needs and
        # easing off in time, where braking at the hardest carried on would overshoot to a stop with a jolt.
        met = _feasible(v0, lo, dt, s, cap, zones, decel, jerk, 0.0, 0.0)
        low, high = 0.0, 1.0 + 2.0 * (v0 + abs(lo) * dt + 0.5 * lo * lo / jerk)
        if _feasible(v0, lo, dt, s, cap, zones, decel, jerk, LAG_TICKS, high):
            for _ in range(_BISECTIONS):
                mid = 0.5 * (low + high)
                if _feasible(v0, lo, dt, s, cap, zones, decel, jerk, LAG_TICKS, mid):
                    high = mid
                else:
                    low = mid
            a1 = _largest_feasible(v0, lo, hi, dt, s, cap, zones, decel, jerk, LAG_TICKS, high)
        else:
            a1 = lo
    # Never below rest: within the jerk window, the acceleration that just stops the chair (if it is there).
    a1 = max(a1, min(-v0 / dt, hi))
    v1 = max(0.0, v0 + a1 * dt)
    return v1, a1, met
