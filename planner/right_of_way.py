"""Right of way among chairs on one floor: who waits, where, and for whom.

A mixin of `planner.fleet.Fleet` (it reads and writes the fleet's members and claims): narrow stretches
claimed before they are entered and gone through in single file; a chair whose claim is refused waiting in
a refuge off the other's way; a chair held up in the open making way, re-routing round the other, or asking
it to make way; rings of chairs waiting for each other broken. See `planner.fleet`'s docstring, item 3.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from typing import TYPE_CHECKING

import numpy as np

from planner.fleet_state import (
    LEVEL_M,
    SAME_PLACE_RADII,
    FleetSettings,
    Member,
    Phase,
    Wait,
    distance_to_line,
)
from planner.routing import NoRoute, Router
from planner.simulation import Status, stall_parameters
from planner.traffic import Claim, Claims, PassageMap, meeting, point_at, refuge

#: How far from its goal (along its route) a chair asks whether parking there would shut another chair in, m.
PARKING_ORDER_AHEAD_M = 4.0


class RightOfWay:
    """The waiting and making-way rules of `Fleet`; not used on its own."""

    # The fleet's state and the methods of `Fleet` these rules call (planner.fleet).
    settings: FleetSettings
    claims: Claims
    now: float
    routing: bool
    stale_claims_dropped: int
    _members: dict[Hashable, Member]

    if TYPE_CHECKING:
        def others_as_disks(self, chair_id: Hashable | None = None, only_parked: bool = False) -> np.ndarray: ...
        def passages(self, radius: float) -> PassageMap: ...
        def router(self, radius: float) -> Router: ...
        def _end(self, member: Member, status: Status, reason: str) -> None: ...
        def _replan(self, member: Member, note: str | None) -> None: ...
        def _set_route(self, member: Member, points: np.ndarray) -> None: ...
        def _route(self, member: Member, start: tuple[float, float], goal: tuple[float, float],
                   also: np.ndarray | None = None, chairs: bool = True, only_parked: bool = False) -> np.ndarray: ...

    # ----- waiting and claims ----------------------------------------------------------------------

    def _start_waiting(self, member: Member, reason: str, chair: Hashable | None, resume: str) -> None:
        trip = member.trip
        assert trip is not None
        if trip.waiting_since is None:
            trip.waiting_since = self.now
        trip.phase = Phase.WAITING
        trip.waiting_for = reason
        trip.waiting_chair = chair
        trip.resume = resume

    def _stop_waiting(self, member: Member) -> None:
        trip = member.trip
        assert trip is not None
        if trip.waiting_since is not None:
            trip.waited_s += self.now - trip.waiting_since
            trip.waits.append(Wait(trip.waiting_since - trip.started_at, self.now - trip.started_at,
                                   trip.waiting_for or "another chair"))
        trip.waiting_since = None
        trip.waiting_for = None
        trip.waiting_chair = None
        trip.resume = None
        trip.wanted = None
        if trip.phase is Phase.WAITING:
            trip.phase = Phase.DRIVING
        trip.impeded_by = None
        trip.impeded_since = None
        trip.check_t = self.now
        trip.check_xy = (member.pose[0], member.pose[1])

    def _update_claims(self, member: Member) -> None:
        """Let go of stretches behind the chair; ask for the next one when near it; go through a narrow
        stretch shared the same way in single file."""
        trip = member.trip
        assert trip is not None
        for claim in list(trip.held):
            claim.progress = trip.progress
            if claim.done:
                self.claims.release(claim)
                trip.held.remove(claim)
        self._keep_single_file(member)
        if trip.claim is not None:
            trip.claim.progress = trip.progress
            if trip.claim.done:
                self.claims.release(trip.claim)
                trip.claim = None
        if trip.claim is None:
            nxt = next((s for s in trip.stretches if s.end_s > trip.progress
                        and all(c.stretch is not s for c in trip.held)), None)
            if nxt is None or trip.progress < nxt.start_s - self.settings.claim_ahead:
                if trip.phase is Phase.WAITING and trip.resume == "claim":
                    # The stretch waited for is behind the chair now (it was pushed through it, or its
                    # route changed): nothing is left to wait for — a wait kept up would never end.
                    self._resume_route(member, trip.progress)
                return
            trip.claim = self.claims.make(member.id, member.radius, trip.route, nxt, self.now)
            trip.claim.progress = trip.progress
        claim = trip.claim
        if claim.granted:
            return
        if self.now < trip.next_recheck and trip.resume == "claim":
            return
        trip.next_recheck = self.now + self.settings.recheck_s
        if self.claims.request(claim):
            trip.held.append(claim)
            trip.claim = None
            if trip.resume == "claim":
                self._resume_route(member, claim.stretch.start_s)
            return
        blocker = self.claims.blocker(claim)
        if trip.resume == "claim":
            # Still waiting: say, and know, who for now (the first chair waited for may long be gone; a stale
            # id would hide a ring of waits from `_break_cycles` and from a chair making way for this one).
            now_for = f"chair {blocker.chair}" if blocker is not None else "another chair"
            trip.waiting_for = f"waiting for {now_for} to clear {claim.stretch.label}"
            trip.waiting_chair = None if blocker is None else blocker.chair
            return
        other = None if blocker is None else self._members.get(blocker.chair)
        who = f"chair {blocker.chair}" if blocker is not None else "another chair"
        self._start_waiting(member, f"waiting for {who} to clear {claim.stretch.label}", None if other is None
                            else other.id, "claim")
        # Wait before the stretch — or, if that is in the way of the chair waited for, in a refuge near it.
        start = point_at(trip.route, max(claim.stretch.start_s, trip.progress))
        if trip.progress >= claim.stretch.start_s:
            start = np.array([member.pose[0], member.pose[1]])
        # Off the way of the chair waited for: its claimed stretch and wherever it goes after it.
        avoid = [] if blocker is None else [blocker.samples]
        if other is not None and other.trip is not None:
            avoid.append(self._remaining_line(other))
        place = self._waiting_place(member, start, avoid, other)
        self._drive_to_hold(member, place)

    def _chair_to_follow(self, member: Member) -> tuple[Claim, Claim, Member] | None:
        """(this chair's claim, the other's, the other chair) when a chair sharing a narrow stretch the same
        way is to go through it first and is not yet a chair's length ahead: two abreast do not fit a narrow
        place (the one beside is pushed against the jamb and wedged there). Only before the stretch: a chair in it goes
        on. Who goes first is one order for both chairs — the nearer to its stretch, then the earlier claim —
        so two chairs never both wait for the other."""
        trip = member.trip
        assert trip is not None
        for claim in trip.held:
            ahead_of_it = claim.stretch.start_s - trip.progress
            if ahead_of_it <= 0.0:
                continue
            for other in self.claims.all():
                if other.chair == member.id or not other.granted or other.done or other.chair in trip.unfollowed:
                    continue
                spacing = member.radius + other.radius + self.settings.claim_margin
                ahead_of_other = other.stretch.start_s - other.progress
                if ahead_of_other - ahead_of_it >= LEVEL_M or ahead_of_it - ahead_of_other >= spacing:
                    continue  # behind this chair (it follows), or far enough ahead
                if abs(ahead_of_other - ahead_of_it) < LEVEL_M and other.sequence > claim.sequence:
                    continue  # level with it, and this chair claimed first
                leader = self._members.get(other.chair)
                if leader is None or leader.trip is None or (leader.trip.phase is Phase.WAITING and (
                        leader.trip.resume == "passed" or leader.trip.waiting_chair == member.id)):
                    continue  # stepping aside, or waiting for this chair: it is not going through first
                share, oppose = meeting(claim, other, self.settings.claim_margin)
                if share and not oppose:
                    return claim, other, leader
        return None

    def _keep_single_file(self, member: Member) -> None:
        trip = member.trip
        assert trip is not None
        if trip.phase is Phase.WAITING and trip.resume != "follow":
            return
        found = self._chair_to_follow(member)
        if found is None:
            if trip.phase is Phase.WAITING and trip.resume == "follow":
                self._resume_route(member, trip.progress)
            return
        claim, other, leader = found
        reason = f"following chair {other.chair} through {claim.stretch.label}"
        if trip.phase is Phase.WAITING:
            if trip.waiting_chair != other.chair:
                trip.followed_xy = (leader.pose[0], leader.pose[1])
            elif (self.now - (trip.waiting_since or self.now) > 2.0 * self.settings.impeded_after_s
                  and math.dist(trip.followed_xy, leader.pose[:2]) < SAME_PLACE_RADII * leader.radius
                  and leader.trip is not None and leader.trip.phase is not Phase.WAITING):
                # It has not moved since this chair began to follow it, and waits for nothing: it is held
                # (by this chair, perhaps); following it would hold both for good.
                trip.unfollowed.add(other.chair)
                self._resume_route(member, trip.progress)
                return
            trip.waiting_for, trip.waiting_chair = reason, other.chair
            return
        trip.followed_xy = (leader.pose[0], leader.pose[1])
        self._start_waiting(member, reason, other.chair, "follow")
        self._drive_to_hold(member, (member.pose[0], member.pose[1]))  # hold where it is

    def _waiting_place(self, member: Member, near: np.ndarray, avoid: list[np.ndarray],
                       other: Member | None) -> tuple[float, float]:
        keep = member.radius + (other.radius if other is not None else member.radius) + self.settings.claim_margin
        clear = all(distance_to_line(near, line) >= keep for line in avoid if line.shape[0])
        statics = self.others_as_disks(member.id)
        goals = [m.trip.goal for m in self._members.values()
                 if m is not member and m.trip is not None and m.trip.phase is not Phase.DONE]
        if goals:
            statics = np.vstack([statics, [(gx, gy, member.radius) for gx, gy in goals]])
        if clear and self.passages(member.radius).is_narrow(float(near[0]), float(near[1])) is False:
            near_ok = all(math.hypot(near[0] - sx, near[1] - sy) >= sr + member.radius + 0.2
                          for sx, sy, sr in statics)
            if near_ok:
                return float(near[0]), float(near[1])
        router = self.router(member.radius)
        # Only where it can drive to, past the chairs standing still (the one it makes way for included).
        standing = self.others_as_disks(member.id, only_parked=True)
        here = (member.pose[0], member.pose[1])
        found = refuge(router, self.passages(member.radius), (float(near[0]), float(near[1])), avoid, keep + 0.1,
                       statics, reach_from=here, blocking=standing)
        if found is None:
            found = refuge(router, self.passages(member.radius), here, avoid, keep + 0.1, statics,
                           reach_from=here, blocking=standing)
        if found is None:
            return member.pose[0], member.pose[1]
        return found

    def _drive_to_hold(self, member: Member, place: tuple[float, float]) -> None:
        """Drive to `place` (routing round obstacles and standing chairs) and hold there."""
        trip = member.trip
        assert trip is not None
        x, y, _ = member.pose
        if math.hypot(place[0] - x, place[1] - y) <= trip.tolerance:
            points = np.array([place])
        else:
            try:
                points = self._route(member, (x, y), place)
            except NoRoute:
                points = np.array([[x, y]])  # nowhere better to go: hold where it is
        trip.targets = np.ascontiguousarray(points)
        trip.wp = 0
        trip.leg = "hold"

    def _resume_route(self, member: Member, from_s: float) -> None:
        """Back onto the trip's route at arc length `from_s` (after waiting off it), then on to the goal."""
        trip = member.trip
        assert trip is not None
        self._stop_waiting(member)
        rejoin = point_at(trip.route, from_s)
        later = trip.route[trip.lengths > from_s + 1e-9]
        points = np.vstack([[rejoin], later]) if later.shape[0] else np.array([rejoin])
        if points.shape[0] > 1 and math.hypot(*(points[0] - points[1])) < 1e-6:
            points = points[1:]
        x, y, _ = member.pose
        if trip.leg == "hold" and math.hypot(rejoin[0] - x, rejoin[1] - y) > member.radius:
            try:
                back = self._route(member, (x, y), (float(rejoin[0]), float(rejoin[1])))
                points = np.vstack([back[:-1], points]) if back.shape[0] > 1 else points
            except NoRoute:
                pass
        trip.targets = np.ascontiguousarray(points)
        trip.wp = 0
        trip.leg = "goal"

    def _check_wait_over(self, member: Member) -> None:
        trip = member.trip
        assert trip is not None
        if trip.resume in ("claim", "turn", "follow"):
            # _update_claims resumes a claim when granted, and a chair following another through a narrow
            # stretch once that one is ahead; _turn a turn once it is clear.
            return
        if trip.resume == "passed":
            other = self._members.get(trip.waiting_chair)
            if other is None or other.trip is None or other.trip.phase is Phase.DONE:
                self._replan(member, note=None)
                return
            if self._holds_up_a_claim(member):
                # Stepped aside yet still holding a passage another chair now waits to enter: the chair it makes
                # way for (each would wait for the other for good), or one that chair waits for in turn (a ring:
                # harness seed 541, 3 waiting for 6 waiting for 4's passage, 4 making way for 3). It lets go, and
                # claims again when it drives on.
                self._release_claims(member)
            if other.trip.phase is Phase.WAITING and other.trip.waiting_chair == member.id:
                if other.trip.resume == "passed" and self._goes_first(member, other):
                    # Each making way for the other (both told to, a tick apart): each would wait for the
                    # other to pass for good (four-way crossing with commands landing a period late, seed
                    # 221). The one with the right of way drives on; the other keeps out of its way.
                    self._replan(member, note=None)
                return  # it still waits for this chair to be out of its way
            waited = self.now - (trip.waiting_since if trip.waiting_since is not None else self.now)
            if waited >= self.settings.retry_s and not self._in_way_of(member, other):
                self._replan(member, note=None)
            return
        if trip.resume == "arrived":
            if self.now < trip.next_retry:
                return
            trip.next_retry = self.now + self.settings.retry_s
            other = self._members.get(trip.waiting_chair)
            if other is None or other.trip is None or other.trip.phase in (Phase.DONE, Phase.TURNING):
                self._replan(member, note=None)
                return
            shut_in = self._shut_in_by(member)
            if shut_in is None:
                self._replan(member, note=None)
            elif shut_in is not other or self._in_way_of(member, other):
                self._wait_for_arrival(member, shut_in)  # afresh: off the way that chair drives now
            return
        if trip.resume == "retry" and self.now >= trip.next_retry:
            trip.next_retry = self.now + self.settings.retry_s
            other = self._members.get(trip.waiting_chair)
            if other is None or not self._blocks(member, other):
                self._replan(member, note=None)
                return
            self._route_round(member, other)

    # ----- who parks first -------------------------------------------------------------------------

    def _check_parking_order(self, member: Member) -> None:
        """Near its goal, a chair lets go first the chairs it would shut in: parked on its goal, it would leave
        another chair on a trip no way to that chair's goal past the chairs standing still (a place at the back
        of a dining room, a dead end beyond an alcove). It waits off that chair's way until it has arrived."""
        trip = member.trip
        assert trip is not None
        if trip.phase is not Phase.DRIVING or trip.leg != "goal" or self.now < trip.next_order_check:
            return
        trip.next_order_check = self.now + self.settings.retry_s
        if float(trip.lengths[-1]) - trip.progress > PARKING_ORDER_AHEAD_M:
            return
        shut_in = self._shut_in_by(member)
        if shut_in is not None:
            self._wait_for_arrival(member, shut_in)

    def _wait_for_arrival(self, member: Member, other: Member) -> None:
        trip = member.trip
        assert trip is not None
        # Waiting, it holds no passage: the chair it lets go first (or any other) may have to drive through.
        self._release_claims(member)
        self._start_waiting(member, f"letting {other.label} reach its place first", other.id, "arrived")
        trip.next_retry = self.now + self.settings.retry_s
        # It gives the other its right of way for the rest of the trip: held up by each other on the way to
        # where it waits, it makes way, instead of asking the chair it lets go first to make way for it.
        trip.defers_to.add(other.id)
        line = self._remaining_line(other)
        place = self._waiting_place(member, np.array(member.pose[:2]), [line], other)
        self._drive_to_hold(member, place)

    def _shut_in_by(self, member: Member) -> Member | None:
        """The chair on a trip that `member`, parked on its goal, would leave without a way to its own goal
        (which it has now), or None. Two chairs that would shut each other in: the one that goes first parks
        first. A chair that waits for `member` is not waited for (each would wait for the other)."""
        trip = member.trip
        assert trip is not None
        mine = np.array([[trip.goal[0], trip.goal[1], member.radius]])
        for other in self._members.values():
            other_trip = other.trip
            if other is member or other_trip is None or other_trip.phase in (Phase.DONE, Phase.TURNING) \
                    or not other_trip.planned:  # unplanned: its route, off which to wait, is not known yet
                continue
            if other_trip.waiting_chair == member.id or math.dist(other.pose[:2], other_trip.goal) <= other.radius:
                continue
            router = self.router(other.radius)
            standing = self._parked_for_good(member.id, other.id)
            if not router.reaches(other.pose[:2], other_trip.goal, standing):
                continue  # shut in already, by chairs standing still: not this chair's doing
            if router.reaches(other.pose[:2], other_trip.goal, np.vstack([standing, mine])):
                continue
            if self._goes_first(member, other) and not self.router(member.radius).reaches(
                    member.pose[:2], trip.goal,
                    np.vstack([standing, [[other_trip.goal[0], other_trip.goal[1], other.radius]]])):
                continue  # each would shut the other in: this one has the right of way and parks first
            return other
        return None

    def _parked_for_good(self, *leave_out: Hashable) -> np.ndarray:
        """The chairs that stay where they are (parked, or turning on their goal) as disks (x, y, radius): those
        waiting or driving will move, so what they block now says nothing about who parks first."""
        rows = [(m.pose[0], m.pose[1], m.radius) for m in self._members.values() if m.id not in leave_out
                and (m.trip is None or m.trip.phase in (Phase.DONE, Phase.TURNING))]
        return np.array(rows, dtype=float).reshape(-1, 3)

    def _release_claims(self, member: Member) -> None:
        """Let go of every passage `member` holds or has asked for (it claims them again when it drives on)."""
        trip = member.trip
        assert trip is not None
        self.claims.release_chair(member.id)
        trip.claim = None
        trip.held = []

    def _holds_up_a_claim(self, member: Member) -> bool:
        """Whether any other chair waits for a stretch that a claim of `member`'s keeps it out of."""
        return any(self._holds_up_claim_of(member, other) for other in self._members.values() if other is not member)

    def _holds_up_claim_of(self, member: Member, other: Member) -> bool:
        """Whether `other` waits for a stretch that a claim of `member`'s keeps it out of."""
        other_trip = other.trip
        if other_trip is None or other_trip.resume != "claim" or other_trip.claim is None \
                or other_trip.claim.granted:
            return False
        blocker = self.claims.blocker(other_trip.claim)
        return blocker is not None and blocker.chair == member.id

    def _in_way_of(self, member: Member, other: Member) -> bool:
        """Whether `member` stands within reach of what remains of `other`'s route."""
        if other.trip is None:
            return False
        line = self._remaining_line(other)
        keep = member.radius + other.radius + self.settings.claim_margin
        return distance_to_line(np.array(member.pose[:2]), line) < keep

    def _blocks(self, member: Member, other: Member) -> bool:
        """Whether `other` still stands in `member`'s way: near its remaining route, ahead of it."""
        trip = member.trip
        assert trip is not None
        ahead = trip.route[trip.lengths >= trip.progress]
        line = np.vstack([[member.pose[:2]], ahead]) if ahead.shape[0] else np.array([member.pose[:2]])
        keep = member.radius + other.radius + self.settings.pair_margin + 0.05
        return distance_to_line(np.array(other.pose[:2]), line) < keep

    # ----- held up by a chair ----------------------------------------------------------------------

    def _nearest_chair(self, member: Member) -> Member | None:
        best, best_gap = None, math.inf
        for other in self._members.values():
            if other is member:
                continue
            gap = (math.hypot(other.pose[0] - member.pose[0], other.pose[1] - member.pose[1])
                   - other.radius - member.radius)
            if gap < best_gap:
                best, best_gap = other, gap
        return best

    def _chair_ahead(self, member: Member) -> Member | None:
        """The nearest chair within the interaction range that lies towards the chair's target."""
        trip = member.trip
        assert trip is not None
        x, y, _ = member.pose
        a, b = trip.targets[min(trip.wp, trip.targets.shape[0] - 1)]
        hx, hy = a - x, b - y
        norm = math.hypot(hx, hy)
        best, best_gap = None, math.inf
        for other in self._members.values():
            if other is member:
                continue
            dx, dy = other.pose[0] - x, other.pose[1] - y
            gap = math.hypot(dx, dy) - other.radius - member.radius
            if gap > self.settings.interaction_range:
                continue
            if norm > 1e-9 and (dx * hx + dy * hy) / norm < -0.5 * member.radius:
                continue  # behind
            if gap < best_gap:
                best, best_gap = other, gap
        return best

    def _watch_impediment(self, member: Member, moved: bool, limiter: Member | None) -> None:
        trip = member.trip
        assert trip is not None
        if trip.phase is Phase.WAITING and trip.resume in ("claim", "passed", "follow", "arrived"):
            return
        culprit = limiter
        if culprit is None and not moved:
            culprit = self._chair_ahead(member)
        if culprit is None:
            if moved:
                trip.impeded_by = None
                trip.impeded_since = None
            return
        if trip.impeded_by != culprit.id:
            trip.impeded_by = culprit.id
            trip.impeded_since = self.now
            return
        if trip.impeded_since is None or self.now - trip.impeded_since < self.settings.impeded_after_s:
            return
        if trip.phase is Phase.WAITING and trip.resume == "retry":
            return
        trip.impeded_since = self.now
        self._resolve(member, culprit)

    def _watch_stall(self, member: Member) -> None:
        """No progress over a window while nothing else explains it: a local minimum of L; re-route once."""
        trip = member.trip
        assert trip is not None
        window, distance = stall_parameters(member.geometry)
        if self.now - trip.check_t < window:
            return
        x, y, _ = member.pose
        a, b = trip.targets[min(trip.wp, trip.targets.shape[0] - 1)]
        moved = math.hypot(x - trip.check_xy[0], y - trip.check_xy[1])
        left = math.hypot(trip.check_xy[0] - a, trip.check_xy[1] - b)
        trip.check_t, trip.check_xy = self.now, (x, y)
        if moved >= min(distance, 0.5 * left):
            return
        culprit = self._chair_ahead(member)
        if culprit is not None:
            self._resolve(member, culprit)
            return
        if trip.reroutes == 0 and self.routing:
            trip.reroutes += 1
            trip.reroute_note = "; re-routed once after a stall"
            self._replan(member, note=None)
            return
        self._end(member, Status.STALLED,
                  f"stalled at ({x:.4g}, {y:.4g}), {math.hypot(x - trip.goal[0], y - trip.goal[1]):.4g} from the "
                  f"goal: no progress for {window:.3g} s (a local minimum of the Lyapunov function)")

    def _resolve(self, member: Member, other: Member) -> None:
        """`member` has been held up by `other` for a while: make way, re-route round it, or ask it to."""
        trip = member.trip
        assert trip is not None
        other_trip = other.trip
        other_active = other_trip is not None and other_trip.phase is not Phase.DONE
        if other_active and other.moving and self._goes_first(other, member):
            self._make_way(member, other.id)
            return
        self._route_round(member, other)

    def _leaving_goal_of(self, member: Member, other: Member) -> bool:
        """Whether `member` set off from where `other` is bound and is still near it: `other` cannot arrive
        until it has gone, so asking `member` to make way for `other` would only trap both."""
        trip, other_trip = member.trip, other.trip
        if trip is None or other_trip is None or other_trip.phase is Phase.DONE:
            return False
        reach = member.radius + other.radius + self.settings.claim_margin
        goal = other_trip.goal
        return (math.dist(trip.start_xy, goal) < reach
                and math.dist(member.pose[:2], goal) < reach + 2.0 * member.radius)

    def _goes_first(self, member: Member, other: Member) -> bool:
        """Right of way where `member` and `other` meet: a chair leaving the other's goal first; otherwise the
        smaller priority key (routines first, then earlier departure) — unless one gave its right of way
        to the other after that one could not make way for it."""
        if member.trip is not None and other.id in member.trip.defers_to:
            return False
        if other.trip is not None and member.id in other.trip.defers_to:
            return True
        if self._leaving_goal_of(member, other):
            return True
        if self._leaving_goal_of(other, member):
            return False
        if member.trip is None or other.trip is None:
            return other.trip is None
        return member.trip.priority < other.trip.priority

    def _remaining_line(self, member: Member) -> np.ndarray:
        """Where a chair on a trip still means to go: from its pose along the route it wants (the one it
        waits to drive, if it is held up) to its goal."""
        trip = member.trip
        assert trip is not None
        if trip.wanted is not None:
            return np.vstack([[member.pose[:2]], trip.wanted])
        ahead = trip.route[trip.lengths >= trip.progress]
        return np.vstack([[member.pose[:2]], ahead]) if ahead.shape[0] else np.array([member.pose[:2]])

    def _make_way(self, member: Member, for_chair: Hashable) -> None:
        """Move to a refuge off `for_chair`'s remaining route and wait there until it has passed."""
        trip = member.trip
        other = self._members.get(for_chair)
        assert trip is not None
        if other is None or other.trip is None or other.trip.phase is Phase.DONE:
            return
        line = self._remaining_line(other)
        # If a chair waits for a passage this chair holds, this chair gives it up: it will not drive it until
        # the other has passed (and claims it again then); held by a chair waiting in a refuge, it would keep
        # the other out for good — each waiting for the other, directly or round a ring of chairs.
        if self._holds_up_a_claim(member):
            self._release_claims(member)
        if trip.making_way_for != other.id or math.dist(trip.making_way_xy, member.pose[:2]) > member.radius:
            trip.making_way_for, trip.making_way_since = other.id, self.now
            trip.making_way_xy = (member.pose[0], member.pose[1])
        self._start_waiting(member, f"making way for chair {other.id}", other.id, "passed")
        # Off its way, and out of reach of its turn about the axle (the centre point swings round a
        # circle of radius η): a chair hemmed in may have to turn before it can go anywhere.
        eta = other.geometry.eta
        x, y, theta = other.pose
        ax, ay = x - eta * math.cos(theta), y - eta * math.sin(theta)
        angles = np.linspace(0.0, 2.0 * math.pi, 13)
        swing = np.column_stack([ax + eta * np.cos(angles), ay + eta * np.sin(angles)])
        place = self._waiting_place(member, np.array(member.pose[:2]), [line, swing], other)
        self._drive_to_hold(member, place)

    def _cannot_make_way(self, member: Member, other: Member) -> bool:
        """Whether `other`, asked to make way for `member`, has been at it for long enough to be out of the
        way by now and has hardly moved: hemmed in, it cannot, and asking again only keeps both waiting."""
        other_trip = other.trip
        if other_trip is None or other_trip.phase is not Phase.WAITING or other_trip.resume != "passed" \
                or other_trip.making_way_for != member.id:
            return False
        patience = 2.0 * self.settings.retry_s + self.settings.impeded_after_s
        return (self.now - other_trip.making_way_since >= patience
                and math.dist(other_trip.making_way_xy, other.pose[:2]) <= other.radius)

    def _route_round(self, member: Member, other: Member) -> None:
        """A new route round `other` and every chair standing still. If there is none, wait and retry; if
        one exists past the parked chairs alone, the chairs on trips standing on it are in the way — wait
        for the nearest of them (a wait cycle between two chairs is broken in `_break_cycles`)."""
        trip = member.trip
        assert trip is not None
        x, y, _ = member.pose
        extra = [other.pose[0], other.pose[1], other.radius]
        try:
            points = self._route(member, (x, y), trip.goal, also=np.array([extra]))
        except NoRoute:
            blamed = other
            try:
                past_parked = self._route(member, (x, y), trip.goal, only_parked=True)
            except NoRoute:
                past_parked = None
                blocker = self._parked_blocker(member, trip.goal)
                if blocker is not None:
                    self._end(member, Status.REJECTED, blocked_by_reason(blocker))
                    return
            if past_parked is not None:
                trip.wanted = past_parked
                line = np.vstack([[member.pose[:2]], past_parked])
                in_way = [m for m in self._members.values() if m is not member and m.trip is not None
                          and m.trip.phase is not Phase.DONE and not m.moving
                          and distance_to_line(np.array(m.pose[:2]), line) < m.radius + member.radius
                          + self.settings.pair_margin]
                if in_way:
                    blamed = min(in_way, key=lambda m: math.dist(m.pose[:2], member.pose[:2]))
            where = f"({blamed.pose[0]:.1f}, {blamed.pose[1]:.1f})"
            if blamed.trip is not None and blamed.trip.phase is not Phase.DONE:
                if self._goes_first(member, blamed) and self._cannot_make_way(member, blamed):
                    # It cannot get out of this chair's way: this chair gives up its right of way and makes
                    # way for it instead (room to turn included), and it drives on.
                    trip.defers_to.add(blamed.id)
                    blamed.trip.making_way_for = None
                    self._replan(blamed, note=None)
                    self._make_way(member, blamed.id)
                    return
                if self._goes_first(member, blamed):
                    blamed.trip.make_way_for = member.id
                reason = f"waiting for chair {blamed.id} at {where} to make way"
            else:
                reason = f"waiting for chair {blamed.id}, parked at {where}, to move out of the way"
            self._start_waiting(member, reason, blamed.id, "retry")
            trip.next_retry = self.now + self.settings.retry_s
            trip.targets = np.array([[x, y]])
            trip.wp = 0
            trip.leg = "hold"
            return
        self._stop_waiting(member)
        self._set_route(member, points)

    def _parked_blocker(self, member: Member, goal: tuple[float, float]) -> Member | None:
        """With ``parked_stay`` (parked chairs never move), the parked chair that bars `member`'s every way to
        `goal` — the one nearest it on the way past the floor's obstacles alone — or None when a way past the
        parked chairs exists (or parked chairs may move)."""
        if not self.settings.parked_stay:
            return None
        start = (member.pose[0], member.pose[1])
        try:
            self._route(member, start, goal, only_parked=True)
            return None
        except NoRoute:
            pass
        parked = [m for m in self._members.values()
                  if m is not member and (m.trip is None or m.trip.phase is Phase.DONE)]
        if not parked:
            return None
        try:
            line = np.vstack([[start], self._route(member, start, goal, chairs=False)])
        except NoRoute:
            return None
        gaps = [distance_to_line(np.array(m.pose[:2]), line) - m.radius - member.radius for m in parked]
        on_way = [m for m, gap in zip(parked, gaps, strict=True) if gap < self.settings.pair_margin]
        if on_way:
            return min(on_way, key=lambda m: math.dist(m.pose[:2], start))
        return parked[int(np.argmin(gaps))]

    def _drop_stale_claims(self) -> None:
        """A claim outlives its trip only by mistake, and would then block a passage for good: let go of any
        held by a chair no longer on a trip."""
        for claim in self.claims.all():
            member = self._members.get(claim.chair)
            if member is None or member.trip is None or member.trip.phase is Phase.DONE:
                self.stale_claims_dropped += 1
                self.claims.release(claim)

    def _break_cycles(self) -> None:
        """Chairs on trips waiting for each other in a ring (A for B, B for A, or longer). A chair waiting
        for a passage another holds steps aside for that chair (the holder has the right of way);
        otherwise the one with the lowest priority in the ring makes way for the chair that waits for it."""
        waits = {m.id: m.trip.waiting_chair for m in self._members.values()
                 if m.trip is not None and m.trip.phase is Phase.WAITING
                 and m.trip.resume in ("retry", "turn", "claim", "follow") and m.trip.waiting_chair is not None}
        for start in list(waits):
            ring = [start]
            while ring[-1] in waits and len(ring) <= len(waits):
                nxt = waits[ring[-1]]
                if nxt == start:
                    members = [self._members[c] for c in ring]
                    claimants = [m for m in members if m.trip is not None and m.trip.resume == "claim"]
                    if claimants:
                        # It steps aside for the chair holding the passage it claims — or, when it stands off
                        # that chair's way (a longer ring: harness seed 33, 3 claiming 4's passage, 4 following
                        # 2, 2 waiting for 3 to make way), for the chair that waits for it.
                        yielder = claimants[0]
                        holder = self._members[waits[yielder.id]]
                        index = ring.index(yielder.id)
                        self._make_way(yielder, holder.id if self._in_way_of(yielder, holder) else ring[index - 1])
                    else:
                        # The last in right of way (a chair leaving another's goal is never it).
                        lowest = members[0]
                        for candidate in members[1:]:
                            if self._goes_first(lowest, candidate):
                                lowest = candidate
                        index = ring.index(lowest.id)
                        self._make_way(lowest, ring[index - 1])
                    for chair in ring:
                        waits.pop(chair, None)
                    break
                if nxt in ring:
                    break
                ring.append(nxt)


def blocked_by_reason(blocker: Member) -> str:
    """Why a trip that parked chairs bar from its goal ends at once."""
    return (f"no way to the goal: {blocker.label}, parked at ({blocker.pose[0]:.1f}, {blocker.pose[1]:.1f}), "
            f"blocks it and does not move by itself")
