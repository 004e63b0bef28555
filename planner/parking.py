"""Parking on a spot that has a heading: the way in, the last turn, and what counts as there.

A mixin of `planner.fleet.Fleet` (it reads and writes the fleet's members and their trips): the way in to a
final turn chosen among `planner.approach`'s (round the chairs standing still too), the stop on the way in
and the straight drive to where the turn ends on the spot, the aim of the last target, another way in when a
chair stopped where its turn would end off the spot, and the refusal of a spot no chair can turn onto.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable
from typing import TYPE_CHECKING

import numpy as np

from planner import kernels
from planner.approach import APPROACH_RADII, ARC_POINTS, MAX_REAPPROACHES, THROUGH_TURN, approaches
from planner.fleet_state import FleetTrip, Member
from planner.routing import MARGINS, NoRoute, Router
from planner.simulation import BRAKE_RADII, normalize_angle


class Parking:
    """The parking rules of `Fleet`; not used on its own."""

    # The fleet's state and the methods of `Fleet` these rules call (planner.fleet).
    routing: bool
    _members: dict[Hashable, Member]

    if TYPE_CHECKING:
        def router(self, radius: float) -> Router: ...
        def occupied(self, x: float, y: float, radius: float, chair_id: Hashable | None = None) -> Hashable | None: ...
        def _set_route(self, member: Member, points: np.ndarray) -> None: ...
        def _route(self, member: Member, start: tuple[float, float], goal: tuple[float, float],
                   also: np.ndarray | None = None, chairs: bool = True, only_parked: bool = False) -> np.ndarray: ...
        def _standing_disks(self, member: Member, goal: tuple[float, float], chairs: bool = True,
                            only_parked: bool = False) -> np.ndarray: ...

    @staticmethod
    def _gap_of(member: Member) -> Callable[[float, float], float]:
        """The gap (m) between the chair's protective disk at a point and the nearest fixed obstacle."""
        ob = member.inflated
        return lambda x, y: float(kernels.clearance(x, y, ob.ox, ob.oy, ob.R, ob.walls))

    def _parking_problem(self, member: Member, goal: tuple[float, float], heading: float) -> str | None:
        """Why the chair could not end on `goal` facing `heading` (no way in among the fixed obstacles, see
        planner.approach), or None. A chair next to the goal only turns there; without routing nothing is
        checked (the paper's runs)."""
        x, y, _ = member.pose
        if not self.routing or math.hypot(goal[0] - x, goal[1] - y) < 0.5 * APPROACH_RADII * member.radius:
            return None
        if approaches(goal, heading, member.radius, member.geometry.eta, self._gap_of(member),
                      self.router(member.radius).sight):
            return None
        return (f"cannot park on the spot at ({goal[0]:g}, {goal[1]:g}) facing {heading:.3g} rad: no room to come "
                f"in and turn onto that heading on it (a chair drives forwards and turns in place)")

    @staticmethod
    def _end_leg_where_the_way_in_bends(trip: FleetTrip) -> None:
        """On an approach to a final turn (`_with_approach`) that turns onto the run-up's line, the leg ends
        where it does: the chair stops there, then turns to face the stop and drives straight to it."""
        if not trip.approach_stops or trip.turn_stop is None or trip.leg != "goal" or trip.targets.shape[0] < 2:
            return
        end = trip.targets[-1]
        if math.hypot(end[0] - trip.turn_stop[0], end[1] - trip.turn_stop[1]) > 1e-9:
            return
        following = trip.approach_stops[0]
        at = np.hypot(trip.targets[:, 0] - following[0], trip.targets[:, 1] - following[1]) <= 1e-9
        keep = int(np.flatnonzero(at)[-1]) + 1 if at.any() else trip.targets.shape[0] - 1
        trip.targets = np.ascontiguousarray(trip.targets[:keep])
        trip.wp = min(trip.wp, keep - 1)

    def _run_up_stop(self, member: Member) -> tuple[float, float]:
        """Where the run-up of an approach ends, seen from the chair stopped at its start: it turns in place to
        face that stop from its axle A₁, then drives straight to it, facing ψ all the way, so its axle goes
        straight from A₁ to the stop − η u(ψ). For that to be A = G − η u(θ_s) (the axle's place for the last
        turn to end on the goal): ψ is the direction from A₁ to A, and the stop A + η u(ψ). The planned stop
        where that stop or the last turn would not be clear.
        """
        trip = member.trip
        assert trip is not None and trip.heading is not None and trip.turn_stop is not None
        x, y, theta = member.pose
        eta = member.geometry.eta
        bx, by = x - eta * math.cos(theta), y - eta * math.sin(theta)
        ax, ay = trip.goal[0] - eta * math.cos(trip.heading), trip.goal[1] - eta * math.sin(trip.heading)
        psi = math.atan2(ay - by, ax - bx)
        sx, sy = ax + eta * math.cos(psi), ay + eta * math.sin(psi)
        ob = member.inflated
        if self._turn_clear(member, psi) and float(kernels.clearance(
                sx, sy, ob.ox, ob.oy, ob.R, ob.walls)) > MARGINS[-1] * member.radius:
            self._face(trip, psi, theta)
            return sx, sy
        return trip.turn_stop

    def _aim_turn(self, member: Member, at_rest: bool = False) -> bool:
        """Move the last target to where a turn in place ends with the centre point on the goal.

        Turning about the axle swings the centre point (η ahead of it) round a circle of radius η: to end
        at the goal G facing θ_s, the axle must stand at A = G − η u(θ_s). On the way (`at_rest` False) the
        chair is sent to A + η u(θ), θ its heading now. Stopped short of that (`at_rest`, its axle B more
        than the tolerance from A), it turns in place to face ψ = the direction from B to A and drives
        straight to A + η u(ψ), which brings the axle onto A (where that, and the last turn from ψ, are
        clear; else as on the way). At most four times; True when the target moved.
        """
        trip = member.trip
        assert trip is not None and trip.heading is not None
        x, y, theta = member.pose
        eta = member.geometry.eta
        gx, gy = trip.goal
        ax, ay = gx - eta * math.cos(trip.heading), gy - eta * math.sin(trip.heading)
        aim = (ax + eta * math.cos(theta), ay + eta * math.sin(theta))
        current = trip.targets[-1]
        if trip.aimed >= 4:
            return False
        ob = member.inflated
        face: float | None = None
        if at_rest:
            bx, by = x - eta * math.cos(theta), y - eta * math.sin(theta)
            if math.hypot(ax - bx, ay - by) <= trip.tolerance:
                return False
            psi = math.atan2(ay - by, ax - bx)
            straight = (ax + eta * math.cos(psi), ay + eta * math.sin(psi))
            if self._turn_clear(member, psi) and float(kernels.clearance(
                    straight[0], straight[1], ob.ox, ob.oy, ob.R, ob.walls)) > MARGINS[-1] * member.radius:
                aim, face = straight, psi
        if face is None and math.hypot(aim[0] - current[0], aim[1] - current[1]) <= trip.tolerance:
            return False
        if float(kernels.clearance(aim[0], aim[1], ob.ox, ob.oy, ob.R, ob.walls)) <= 0.0:
            trip.aimed = 4  # no room there: turn at the goal itself
            return False
        standing = self.occupied(aim[0], aim[1], member.radius, member.id)
        if standing is not None:
            if not self._members[standing].moving:
                trip.aimed = 4  # a parked chair there: turn at the goal itself
            return False  # a chair passing by: aim again on a later tick
        trip.aimed += 1
        trip.targets = np.ascontiguousarray(np.vstack([trip.targets[:-1], [aim]]))
        trip.wp = min(trip.wp, trip.targets.shape[0] - 1)
        if face is not None:
            self._face(trip, face, theta)
        return True

    def _turn_ends_on_goal(self, member: Member) -> bool:
        """Whether a turn in place from here ends with the centre point within what counts as arrived."""
        trip = member.trip
        assert trip is not None and trip.heading is not None
        x, y, theta = member.pose
        eta = member.geometry.eta
        bx, by = x - eta * math.cos(theta), y - eta * math.sin(theta)
        ex, ey = bx + eta * math.cos(trip.heading), by + eta * math.sin(trip.heading)
        return math.hypot(ex - trip.goal[0], ey - trip.goal[1]) <= BRAKE_RADII * trip.tolerance

    def _reapproach(self, member: Member) -> bool:
        """Stopped where the last turn would not end on the spot: drive off and come in again on a fresh
        approach from here (at most MAX_REAPPROACHES times). True when a way in was found."""
        trip = member.trip
        assert trip is not None
        if not self.routing or trip.reapproaches >= MAX_REAPPROACHES:
            return False
        trip.reapproaches += 1
        x, y, _ = member.pose
        try:
            points = self._route(member, (x, y), trip.goal)
        except NoRoute:
            return False
        self._set_route(member, points)
        trip.aimed = 0
        return trip.turn_stop is not None

    @staticmethod
    def _face(trip: FleetTrip, heading: float, theta: float) -> None:
        """Turn in place to `heading` (the shorter way) before the leg's first move."""
        trip.align = (heading, 1 if float(normalize_angle(heading - theta)) >= 0.0 else -1)
        trip.align_checked = True

    def _turn_clear(self, member: Member, psi: float) -> bool:
        """Whether the last turn, from facing ψ with the axle on A to the heading, sweeps only free floor."""
        trip = member.trip
        assert trip is not None and trip.heading is not None
        eta = member.geometry.eta
        ax, ay = trip.goal[0] - eta * math.cos(trip.heading), trip.goal[1] - eta * math.sin(trip.heading)
        turn = float(normalize_angle(trip.heading - psi))
        ob = member.inflated
        return all(float(kernels.clearance(ax + eta * math.cos(psi + s * turn), ay + eta * math.sin(psi + s * turn),
                                           ob.ox, ob.oy, ob.R, ob.walls)) > MARGINS[-1] * member.radius
                   for s in np.linspace(0.0, 1.0, ARC_POINTS))

    def _with_approach(self, member: Member, points: np.ndarray) -> np.ndarray:
        """With a final heading, the route's last stretch (planner.approach): of the ways in whose run-up's
        start is in sight of the point before it (for each turn the longer run-up that is), the cheapest (the
        way there and the turns in place), round the chairs standing still too. The route then ends at a
        lead-in point on the run-up's line (where there is room), the run-up's start and the stop. Where the way
        turns onto that line, the chair stops, turns to face the stop and drives straight to it
        (`_run_up_stop`), so it comes in on the heading the last turn was planned for; driven through, the
        corner would be cut and the chair come in askew. Without any way in, the points are kept as they are
        (the chair turns where it stops, `_aim_turn`).
        """
        trip = member.trip
        assert trip is not None
        trip.approach_stops, trip.turn_stop = [], None
        if trip.heading is None or not self.routing or points.shape[0] == 0:
            return points
        gx, gy = trip.goal
        back = 0.5 * APPROACH_RADII * member.radius
        # Come in from the last point of the way there (the start, or a waypoint) not next to the goal.
        way = np.vstack([[member.pose[:2]], points[:-1]])
        far = np.flatnonzero(np.hypot(way[:, 0] - gx, way[:, 1] - gy) >= back)
        if far.shape[0] == 0 and trip.reapproaches == 0:
            return points  # starting next to the goal: it only turns there
        last_far = int(far[-1]) if far.shape[0] else 0
        previous = (float(way[last_far, 0]), float(way[last_far, 1]))
        kept = points[:last_far]  # the waypoints up to `previous` (the start is not one)
        router = self.router(member.radius)
        need = member.radius * (1.0 + MARGINS[-1])
        # Round the chairs standing still as well as the floor's obstacles.
        chairs = self._standing_disks(member, (gx, gy))
        static_gap = self._gap_of(member)

        def gap(x: float, y: float) -> float:
            near = np.hypot(chairs[:, 0] - x, chairs[:, 1] - y) - chairs[:, 2] - member.radius
            return min(static_gap(x, y), float(near.min())) if chairs.shape[0] else static_gap(x, y)

        def sight(a: tuple[float, float], b: tuple[float, float]) -> float:
            return router.sight(a, b, chairs if chairs.shape[0] else None)

        def clear(x: float, y: float) -> bool:
            return gap(x, y) > MARGINS[-1] * member.radius

        best: tuple[float, list[tuple[float, float]], tuple[float, float]] | None = None
        turns_taken: set[float] = set()
        for way_in in approaches((gx, gy), trip.heading, member.radius, member.geometry.eta, gap, sight):
            if way_in.turn in turns_taken:
                continue  # the longer run-up of this turn is in reach: the straighter way in
            run_up = way_in.run_up
            if math.hypot(run_up[0] - previous[0], run_up[1] - previous[1]) < 0.5 * back:
                run_up, lead = previous, []  # already coming from there
            elif sight(previous, run_up) < need:
                continue
            else:
                ux, uy = math.cos(trip.heading - way_in.turn), math.sin(trip.heading - way_in.turn)
                lead = [(run_up[0] - back * ux, run_up[1] - back * uy)]
                if ((lead[0][0] - previous[0]) * ux + (lead[0][1] - previous[1]) * uy <= 0.0  # behind, not ahead
                        or not clear(*lead[0]) or sight(previous, lead[0]) < need or sight(lead[0], run_up) < need):
                    lead = []
            turns_taken.add(way_in.turn)
            # Cost: the way there and the turns in place (onto the run-up where it starts, and the last one), a
            # radian of turning as much as r_w of driving.
            phi = trip.heading - way_in.turn
            coming = math.atan2(run_up[1] - previous[1], run_up[0] - previous[0])
            onto = abs(float(normalize_angle(phi - coming))) if run_up != previous else 0.0
            cost = (math.hypot(run_up[0] - previous[0], run_up[1] - previous[1]) + way_in.length
                    + (abs(way_in.turn) + onto) * member.radius)
            if best is None or cost < best[0]:
                best = (cost, [*lead, run_up], way_in.stop)
        if best is None:
            return points
        _, lead_in, stop = best
        # Where the way turns onto the run-up's line, the chair stops and turns to face along it; coming in
        # along it already, it drives through.
        first, after = lead_in[0], (lead_in[1] if len(lead_in) > 1 else stop)
        bend = normalize_angle(math.atan2(after[1] - first[1], after[0] - first[0])
                               - math.atan2(first[1] - previous[1], first[0] - previous[0]))
        straight = first == previous or abs(float(bend)) <= THROUGH_TURN
        trip.approach_stops, trip.turn_stop = ([] if straight else [first]), stop
        if kept.shape[0] and tuple(kept[-1]) == lead_in[0]:
            lead_in = lead_in[1:]  # the run-up starts at the last waypoint
        return np.vstack([kept, *([lead_in] if lead_in else []), [stop]])
