"""A real chair reached over rosbridge (protocol v2, JSON over WebSocket), with roslibpy.

roslibpy's asyncio transport runs Autobahn on a loop of its own, in a background thread shared by every
connection of the process: messages arrive there, and publishing from the control plane only schedules
the send on that loop (``call_soon_threadsafe``), so nothing here waits on the network. A pose callback
stores the latest pose and its arrival time; the control plane reads them at its tick.

Frames: the chair publishes the pose of ``base_link`` (its axle midpoint, REP 105) in the floor plan's
frame — a chair localised on the map (AMCL or similar) whose map frame *is* the plan's coordinates
(metres, same origin and axes, yaw from +x counter-clockwise). The planner's point is the chair's centre
point, η ahead of the axle: x_c = x + η cos θ, y_c = y + η sin θ.

Wheel speeds become the base's twist by eq. 6: v = r(ω_R + ω_L)/2, ω = r(ω_R − ω_L)/ς, published on every
tick. A real base keeps its last twist until its own velocity timeout (``cmd_vel_timeout``, 0.5 s in
ros2_control), not for the hold time the controller asks: the control plane grows the safety check by the measured
latency, and the chair's own timeout is what stops it when the service or the link is gone.
"""

from __future__ import annotations

import asyncio
import logging
import math
import statistics
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from service.control.drivers.base import ChairDriver, DriverHealth, LinkLost, LinkState, Pose3

log = logging.getLogger(__name__)

CONNECT_WAIT_S = 5.0  # how long a trip's start waits for the link and a first pose
LATENCY_WINDOW = 200  # round trips kept for the latency figures
MIN_ROUND_TRIPS = 3  # measured before the link's own figure replaces the worst case
RECONNECT_MAX_DELAY_S = 10.0
# The pose subscription's throttle_rate as a share of the control period: a little under one period, so that a
# publisher's own clock never makes the bridge skip a tick's pose.
POSE_THROTTLE_SHARE = 0.8
# A command is matched by the odometry's twist within these (its round trip is then measured).
MATCH_V = 0.02  # m/s
MATCH_OMEGA = 0.05  # rad/s


@dataclass(frozen=True)
class BridgeConfig:
    url: str
    cmd_vel_topic: str = "/cmd_vel"
    stamped: bool = False
    pose_topic: str = "/odom"
    pose_type: str = "nav_msgs/Odometry"
    frame: str = "map"


def _yaw(orientation: dict[str, Any]) -> float:
    x, y, z, w = (float(orientation.get(k, 0.0)) for k in ("x", "y", "z", "w"))
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class BridgedChair(ChairDriver):
    time_scale = 1.0
    keeps_last_command = True  # a base keeps its twist until the next (or its cmd_vel_timeout)

    def __init__(self, chair_id: int, config: BridgeConfig, wheelbase: float, wheel_radius: float, eta: float,
                 link_timeout_s: float, fallback_pose: Pose3, period_s: float = 0.05,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.chair_id = chair_id
        self.config = config
        self.wheelbase = wheelbase
        self.wheel_radius = wheel_radius
        self.eta = eta
        self.link_timeout_s = link_timeout_s
        # Judged at ticks: a pose that will be past the timeout by the next tick is too old already, so the
        # chair is stopped within the timeout, not a tick after it.
        self.pose_age_limit_s = max(0.0, link_timeout_s - period_s)
        self.period_s = period_s
        self._clock = clock
        self._lock = threading.Lock()  # pose fields are written on roslibpy's thread
        self._pose: Pose3 | None = None
        self._fallback_pose = fallback_pose  # where the database last saw it: reported by stop() before any pose
        self._pose_at = -math.inf
        self._twist: tuple[float, float] | None = None
        self._wrong_frame: str | None = None
        self._connected = False
        self._ever_connected = False
        self.losses = 0
        self._pending: deque[tuple[float, float, float]] = deque(maxlen=50)  # (sent at, v, ω) not yet seen
        self._last_sent: tuple[float, float] | None = None
        self._round_trips: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self._ros: Any = None
        self._cmd: Any = None
        self._odom: Any = None

    # ----- connection ------------------------------------------------------------------------------

    def connect(self) -> None:
        """Open the link (returns at once; roslibpy connects and reconnects with backoff in its thread)."""
        if self._ros is not None:
            return
        import roslibpy
        from roslibpy.comm.comm_asyncio import AsyncioRosBridgeClientFactory

        # Class-level in roslibpy: a lost chair is retried at 1 s, ×2.7, at most every 10 s (not 3600).
        AsyncioRosBridgeClientFactory.set_max_delay(RECONNECT_MAX_DELAY_S)
        ros = roslibpy.Ros(self.config.url, transport="asyncio")
        ros.on("ready", self._on_ready)
        ros.on("close", self._on_close)
        self._cmd = roslibpy.Topic(ros, self.config.cmd_vel_topic,
                                   "geometry_msgs/TwistStamped" if self.config.stamped else "geometry_msgs/Twist",
                                   queue_size=1)
        # One pose per control period is all a tick reads: the bridge drops the rest at its end (throttle_rate,
        # ms). At 50 Hz odometry, five chairs' poses kept roslibpy's one thread (shared by every link) busy
        # enough that poses came in up to 0.9 s late and the link watchdog fired (test_bridge_live on a
        # 2-core machine).
        self._odom = roslibpy.Topic(ros, self.config.pose_topic, self.config.pose_type, queue_length=1,
                                    throttle_rate=max(0, math.floor(self.period_s * 1000.0 * POSE_THROTTLE_SHARE)))
        self._odom.subscribe(self._on_pose)
        self._cmd.advertise()
        self._ros = ros
        if ros.is_connected:
            self._on_ready(None)

    def _on_ready(self, _proto: object) -> None:
        with self._lock:
            self._connected = True
            self._ever_connected = True
        log.info("chair %s: link to %s up", self.chair_id, self.config.url)

    def _on_close(self, _proto: object) -> None:
        with self._lock:
            was = self._connected
            self._connected = False
        if was:
            self.losses += 1
            log.warning("chair %s: link to %s lost", self.chair_id, self.config.url)

    def close(self) -> None:
        """Stop the wheels and drop the link (blocking: call off the control loop)."""
        ros, self._ros = self._ros, None
        if ros is None:
            return
        self._publish(0.0, 0.0)
        try:
            ros.off("close", self._on_close)
            # roslibpy has no public way to stop a factory that is reconnecting (close() only acts on an open
            # link): without this, a dropped chair's old settings would be retried for the process's life.
            ros.factory._stop = True
            ros.close(timeout=2.0)
        except Exception:
            log.debug("chair %s: closing the link", self.chair_id, exc_info=True)

    # ----- messages (roslibpy's thread) ---------------------------------------------------------------

    def _on_pose(self, msg: dict[str, Any]) -> None:
        try:
            frame = str(msg.get("header", {}).get("frame_id", ""))
            pose = msg["pose"]["pose"]
            x, y = float(pose["position"]["x"]), float(pose["position"]["y"])
            theta = _yaw(pose["orientation"])
            twist = None
            if "twist" in msg:
                t = msg["twist"]["twist"]
                twist = (float(t["linear"]["x"]), float(t["angular"]["z"]))
        except (KeyError, TypeError, ValueError):
            return  # not a pose: counts as none
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
            return
        now = self._clock()
        with self._lock:
            if self.config.frame and frame and frame != self.config.frame:
                self._wrong_frame = frame
                return
            self._wrong_frame = None
            # The planner's centre point is η ahead of base_link.
            self._pose = (x + self.eta * math.cos(theta), y + self.eta * math.sin(theta), theta)
            self._pose_at = now
            self._twist = twist
            if twist is not None:
                self._match(now, twist)

    def _match(self, now: float, twist: tuple[float, float]) -> None:
        """The round trip of a command: from its publication to the first odometry showing its twist. Of
        several commands the twist matches, the oldest counts (the longer, safe side: the newest may not
        have reached the chair yet); those before it were overtaken and are not measured."""
        while self._pending and now - self._pending[0][0] > 2.0:
            self._pending.popleft()  # never seen (dropped, or overtaken): not measured
        for k in range(len(self._pending)):
            sent_at, v, omega = self._pending[k]
            if abs(twist[0] - v) <= MATCH_V and abs(twist[1] - omega) <= MATCH_OMEGA:
                self._round_trips.append(now - sent_at)
                for _ in range(k + 1):
                    self._pending.popleft()
                return

    # ----- ChairDriver -------------------------------------------------------------------------------

    def now(self) -> float:
        return self._clock()

    def _fresh_pose(self) -> Pose3:
        with self._lock:
            connected, pose, age, wrong = self._connected, self._pose, self._clock() - self._pose_at, self._wrong_frame
        if not connected:
            raise LinkLost(f"lost contact with chair {self.chair_id}: the link to {self.config.url} is down")
        if pose is None or age > self.pose_age_limit_s:
            if wrong is not None:
                raise LinkLost(f"lost contact with chair {self.chair_id}: its pose comes in frame {wrong!r}, "
                               f"not the floor plan's {self.config.frame!r}")
            what = "no pose yet" if pose is None else f"no pose for {age:.2f} s"
            raise LinkLost(f"lost contact with chair {self.chair_id}: {what} (link timeout {self.link_timeout_s:g} s, "
                           f"checked every {self.period_s:g} s)")
        return pose

    async def pose(self) -> Pose3:
        return self._fresh_pose()

    def _publish(self, v: float, omega: float) -> bool:
        import roslibpy

        if self._cmd is None or self._ros is None or not self._ros.is_connected:
            # roslibpy would queue it for the next connection: a stale command must never be sent later.
            return False
        twist = {"linear": {"x": v, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": omega}}
        message: dict[str, object]
        if self.config.stamped:
            now = time.time()
            message = {"header": {"stamp": ros_stamp(now),
                                  "frame_id": "base_link"}, "twist": twist}
        else:
            message = dict(twist)
        self._cmd.publish(roslibpy.Message(message))
        if self._last_sent is None or abs(self._last_sent[0] - v) > MATCH_V or abs(self._last_sent[1] - omega) > (
                MATCH_OMEGA):
            self._pending.append((self._clock(), v, omega))
        self._last_sent = (v, omega)
        return True

    async def command_wheel_speeds(self, v_right: float, v_left: float, hold_s: float) -> None:
        r, s = self.wheel_radius, self.wheelbase
        self._publish(r * (v_right + v_left) / 2.0, r * (v_right - v_left) / s)

    async def stop(self) -> Pose3:
        """Zero velocity (while the link is up); the last pose known, fresh or not (never raises)."""
        self._publish(0.0, 0.0)
        with self._lock:
            pose = self._pose
        return self._fallback_pose if pose is None else pose

    async def wait_ready(self, timeout_s: float = CONNECT_WAIT_S) -> None:  # at a trip's start, not on a floor loop
        """Until the link is up and a fresh pose has come (or the time is up)."""
        self.connect()
        deadline = self._clock() + timeout_s
        while self._clock() < deadline:
            with self._lock:
                if self._connected and self._clock() - self._pose_at <= self.pose_age_limit_s:
                    return
            await asyncio.sleep(0.05)

    async def health(self) -> DriverHealth:
        """Never waits (it runs on a floor's control loop): the link as it is now."""
        try:
            self._fresh_pose()
        except LinkLost as lost:
            return DriverHealth(ok=False, detail=str(lost))
        return DriverHealth(ok=True, detail=f"rosbridge link to {self.config.url} up")

    def link_state(self) -> LinkState:
        with self._lock:
            connected, pose_at, wrong = self._connected, self._pose_at, self._wrong_frame
            trips = list(self._round_trips)
        if connected:
            state = "connected"
        elif self._ros is None:
            state = "idle"
        else:
            state = "connecting" if not self._ever_connected else "lost"
        age = self._clock() - pose_at if math.isfinite(pose_at) else None
        latency = statistics.median(trips) if trips else None
        p99 = sorted(trips)[min(len(trips) - 1, int(0.99 * len(trips)))] if trips else None
        detail = f"pose in frame {wrong!r}, expected {self.config.frame!r}" if wrong else None
        return LinkState(state=state, url=self.config.url, pose_age_s=age, latency_s=latency, latency_p99_s=p99,
                         losses=self.losses, detail=detail)

    def latency_bound_s(self) -> float:
        """The command→pose round trip the safety check allows for: the p99 of those measured, or — before
        MIN_ROUND_TRIPS are, or for a pose type without a twist to measure by — the link timeout, the worst
        the watchdog lets through (the chair then goes slowly rather than on an unknown link)."""
        state = self.link_state()
        with self._lock:
            measured = len(self._round_trips)
        if measured < MIN_ROUND_TRIPS or state.latency_p99_s is None:
            return self.link_timeout_s
        return state.latency_p99_s


def ros_stamp(wall_time: float) -> dict[str, int]:
    """A ROS 2 ``builtin_interfaces/Time`` for a wall-clock time (seconds since the epoch)."""
    return {"sec": int(wall_time), "nanosec": int((wall_time % 1.0) * 1e9)}
