"""``wheelchair-nav chair-sim``: a simulated ROS chair behind a rosbridge v2 WebSocket, with fault injection.

It stands in for a ROS 2 wheelchair running ``rosbridge_server``: it takes ``advertise``, ``unadvertise``,
``subscribe``, ``unsubscribe`` and ``publish`` operations with the protocol's field names (``op``, ``id``,
``topic``, ``type``, ``msg``), drives its wheels from the ``geometry_msgs/Twist`` (or ``TwistStamped``) it
receives on the command topic — eq. 6 of the paper backwards, ω_R = (v + ως/2)/r, ω_L = (v − ως/2)/r,
both scaled down together to the wheel-speed limit — and publishes ``nav_msgs/Odometry`` of ``base_link``
(the axle midpoint) at 50 Hz. Like ``ros2_control``'s diff drive it stops the wheels by itself
``--cmd-timeout`` (0.5 s) after the last command.

Faults for tests and for trying a deployment without a ROS machine: latency and jitter (per message, each
way, order kept as TCP keeps it), message drop, odometry noise, wheel slip, a frozen pose, a cut link and a
crash. Every command applied and every stop is logged as a JSON line (``--log``), with wall-clock times,
so a test can measure how long the chair kept moving; ``--log-motion`` adds the integrated state itself
(every span of constant wheel speeds, noise-free), the ground truth ``peak_accelerations`` measures the
ride from.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import math
import os
import random
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TextIO

from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed

from service.control.drivers.rosbridge import ros_stamp

log = logging.getLogger("chair-sim")

PHYSICS_HZ = 100.0
POSE_HZ = 50.0
# rosbridge v2 operations a client sends, with the fields the protocol requires of each ("id" is optional).
REQUIRED_FIELDS: dict[str, tuple[str, ...]] = {
    "advertise": ("topic", "type"),
    "unadvertise": ("topic",),
    "subscribe": ("topic",),
    "unsubscribe": ("topic",),
    "publish": ("topic", "msg"),
}


@dataclass
class Faults:
    latency_s: float = 0.0  # added to every message, each way
    jitter_s: float = 0.0  # ± uniformly on top of the latency
    drop: float = 0.0  # probability that a message (either way) is lost
    odom_noise_m: float = 0.0  # σ of Gaussian noise on the published position
    odom_noise_rad: float = 0.0  # σ on the published heading
    slip: float = 0.0  # fraction of the commanded wheel travel lost
    freeze_after_s: float | None = None  # the pose stops being published; the link stays up
    disconnect_after_s: float | None = None  # every connection is closed, new ones refused for `down_for_s`
    down_for_s: float = math.inf
    crash_after_s: float | None = None  # the process exits (code 3)
    from_motion: bool = False  # the fault times count from the first command that moves the wheels, not the start


@dataclass
class ChairState:
    """The chair's base_link in the map frame and the wheel speeds it is applying."""

    x: float
    y: float
    theta: float
    wheelbase: float
    wheel_radius: float
    max_wheel_speed: float
    v_right: float = 0.0  # rad/s
    v_left: float = 0.0
    last_command_at: float = -math.inf  # monotonic

    def set_twist(self, v: float, omega: float) -> None:
        half = omega * self.wheelbase / 2.0
        right, left = (v + half) / self.wheel_radius, (v - half) / self.wheel_radius
        excess = max(abs(right), abs(left)) / self.max_wheel_speed
        if excess > 1.0:  # one factor for both wheels keeps the arc's curvature
            right, left = right / excess, left / excess
        self.v_right, self.v_left = right, left

    def advance(self, duration: float, slip: float) -> None:
        """Exact arc of the unicycle over `duration` s (eq. 6 for the axle midpoint)."""
        keep = 1.0 - slip
        v = self.wheel_radius * (self.v_right + self.v_left) / 2.0 * keep
        omega = self.wheel_radius * (self.v_right - self.v_left) / self.wheelbase * keep
        if abs(omega) < 1e-9:
            self.x += v * duration * math.cos(self.theta)
            self.y += v * duration * math.sin(self.theta)
        else:
            theta1 = self.theta + omega * duration
            self.x += v / omega * (math.sin(theta1) - math.sin(self.theta))
            self.y -= v / omega * (math.cos(theta1) - math.cos(self.theta))
            self.theta = theta1
        self.theta = math.remainder(self.theta, 2.0 * math.pi)

    @property
    def moving(self) -> bool:
        return self.v_right != 0.0 or self.v_left != 0.0

    def twist(self) -> tuple[float, float]:
        v = self.wheel_radius * (self.v_right + self.v_left) / 2.0
        return v, self.wheel_radius * (self.v_right - self.v_left) / self.wheelbase


@dataclass(eq=False)  # one per connection, kept in a set
class Client:
    connection: ServerConnection
    subscriptions: dict[str, str] = field(default_factory=dict)  # topic -> subscribe id
    # topic -> the subscription's throttle_rate, s (rosbridge: the least time between two messages sent)
    throttles: dict[str, float] = field(default_factory=dict)
    last_sent: dict[str, float] = field(default_factory=dict)  # topic -> when its last message was queued
    outbox: asyncio.Queue[tuple[float, str]] = field(default_factory=asyncio.Queue)
    last_delivery: float = -math.inf  # when the last queued message goes out


class ChairSim:
    def __init__(self, state: ChairState, *, cmd_topic: str, pose_topic: str, frame: str, cmd_timeout_s: float,
                 faults: Faults, log_file: TextIO | None, rng: random.Random | None = None,
                 clock: Callable[[], float] = time.monotonic, log_motion: bool = False) -> None:
        self.state = state
        self.cmd_topic = cmd_topic
        self.pose_topic = pose_topic
        self.frame = frame
        self.cmd_timeout_s = cmd_timeout_s
        self.faults = faults
        self.log_file = log_file
        self.rng = rng or random.Random()
        self.clock = clock
        self.started = clock()
        self.moving_since: float | None = None  # when the first command that moves the wheels came
        self.clients: set[Client] = set()
        self.down_until = -math.inf
        self._inbox_free_at = -math.inf  # FIFO delivery time of the last delayed incoming message
        self.server: Server | None = None
        self.ops_seen: set[str] = set()
        self.log_motion = log_motion
        self._integrated_at = self.started  # the state above is the chair's at this instant (monotonic)

    # ----- log -------------------------------------------------------------------------------------

    def event(self, kind: str, **values: Any) -> None:
        if self.log_file is None:
            return
        record = {"t": time.time(), "event": kind, **values}
        self.log_file.write(json.dumps(record) + "\n")
        self.log_file.flush()

    # ----- faults ------------------------------------------------------------------------------------

    def _delay(self) -> float:
        jitter = self.rng.uniform(-self.faults.jitter_s, self.faults.jitter_s) if self.faults.jitter_s else 0.0
        return max(0.0, self.faults.latency_s + jitter)

    def _dropped(self) -> bool:
        return self.faults.drop > 0.0 and self.rng.random() < self.faults.drop

    def _elapsed(self) -> float:
        """Seconds on the faults' clock: since the start, or (``from_motion``) since the first moving command;
        0 before it."""
        if self.faults.from_motion:
            return 0.0 if self.moving_since is None else self.clock() - self.moving_since
        return self.clock() - self.started

    # ----- protocol ---------------------------------------------------------------------------------

    async def handle(self, connection: ServerConnection) -> None:
        if self.clock() < self.down_until:
            await connection.close(code=1013, reason="link down (fault injection)")
            return
        client = Client(connection)
        self.clients.add(client)
        self.event("connected", peer=str(connection.remote_address))
        sender = asyncio.create_task(self._send_loop(client))
        try:
            async for raw in connection:
                if self._dropped():
                    continue
                deliver = max(self.clock() + self._delay(), self._inbox_free_at)
                self._inbox_free_at = deliver
                asyncio.get_running_loop().call_at(deliver, self._receive, client, raw)
        except ConnectionClosed:
            pass
        finally:
            sender.cancel()
            self.clients.discard(client)
            self.event("disconnected")

    def _receive(self, client: Client, raw: str | bytes) -> None:
        try:
            message = json.loads(raw)
            op = message["op"]
        except (ValueError, KeyError, TypeError):
            self.event("bad_message", raw=str(raw)[:200])
            return
        missing = [name for name in REQUIRED_FIELDS.get(op, ()) if name not in message]
        if op not in REQUIRED_FIELDS or missing:
            self.event("protocol_error", op=op, missing=missing)
            return
        if op not in self.ops_seen:
            self.ops_seen.add(op)
            self.event("op_seen", op=op, fields=sorted(message))
        if op == "subscribe":
            client.subscriptions[message["topic"]] = message.get("id", "")
            try:
                throttle = max(0.0, float(message.get("throttle_rate") or 0) / 1000.0)
            except (TypeError, ValueError):
                throttle = 0.0
            client.throttles[message["topic"]] = throttle if math.isfinite(throttle) else 0.0
        elif op == "unsubscribe":
            client.subscriptions.pop(message["topic"], None)
        elif op in ("advertise", "unadvertise"):
            pass
        elif message["topic"] == self.cmd_topic:
            self._command(message["msg"] or {})
        else:
            self.event("ignored", op=op, topic=message["topic"])

    def _command(self, msg: dict[str, Any]) -> None:
        twist = msg.get("twist", msg)  # TwistStamped wraps the Twist
        try:
            v = float(twist["linear"]["x"])
            omega = float(twist["angular"]["z"])
        except (KeyError, TypeError, ValueError):
            self.event("bad_command", msg=str(msg)[:200])
            return
        if not (math.isfinite(v) and math.isfinite(omega)):
            self.event("bad_command", msg=str(msg)[:200])
            return
        # The old wheel speeds up to this instant, the new ones from it: a command takes effect when it
        # arrives, not at the next physics step (up to 10 ms earlier or later).
        self.integrate(self.clock())
        self.state.set_twist(v, omega)
        self.state.last_command_at = self.clock()
        self.event("command", v=v, omega=omega, v_right=self.state.v_right, v_left=self.state.v_left)
        if self.moving_since is None and (v or omega):
            self.moving_since = self.clock()
            self.event("moving")

    def _odometry(self) -> dict[str, Any]:
        s, f = self.state, self.faults
        x = s.x + (self.rng.gauss(0.0, f.odom_noise_m) if f.odom_noise_m else 0.0)
        y = s.y + (self.rng.gauss(0.0, f.odom_noise_m) if f.odom_noise_m else 0.0)
        theta = s.theta + (self.rng.gauss(0.0, f.odom_noise_rad) if f.odom_noise_rad else 0.0)
        v, omega = s.twist()
        now = time.time()
        return {
            "header": {"stamp": ros_stamp(now), "frame_id": self.frame},
            "child_frame_id": "base_link",
            "pose": {
                "pose": {
                    "position": {"x": x, "y": y, "z": 0.0},
                    "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2.0), "w": math.cos(theta / 2.0)},
                },
                "covariance": [0.0] * 36,
            },
            "twist": {
                "twist": {"linear": {"x": v, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": omega}},
                "covariance": [0.0] * 36,
            },
        }

    async def _send_loop(self, client: Client) -> None:
        loop = asyncio.get_running_loop()
        with contextlib.suppress(ConnectionClosed, asyncio.CancelledError):
            while True:
                deliver, text = await client.outbox.get()
                await asyncio.sleep(max(0.0, deliver - loop.time()))
                await client.connection.send(text)

    def _publish_pose(self) -> None:
        frozen = self.faults.freeze_after_s is not None and self._elapsed() >= self.faults.freeze_after_s
        if frozen:
            return
        odometry = None
        for client in list(self.clients):
            subscribe_id = client.subscriptions.get(self.pose_topic)
            if subscribe_id is None:
                continue
            now = self.clock()
            if now - client.last_sent.get(self.pose_topic, -math.inf) < client.throttles.get(self.pose_topic, 0.0):
                continue  # the subscriber asked for no more than one message per throttle_rate
            client.last_sent[self.pose_topic] = now
            if self._dropped():
                continue
            odometry = odometry or self._odometry()
            text = json.dumps({"op": "publish", "id": subscribe_id, "topic": self.pose_topic, "msg": odometry})
            # FIFO, as over TCP: a message never overtakes the one before it.
            client.last_delivery = max(self.clock() + self._delay(), client.last_delivery)
            client.outbox.put_nowait((client.last_delivery, text))

    # ----- time ---------------------------------------------------------------------------------------

    def integrate(self, now: float) -> None:
        """Move the state on to `now` (monotonic) with the wheel speeds being applied, stopping them at the
        base's own velocity timeout."""
        deadline = self.state.last_command_at + self.cmd_timeout_s
        if self.state.moving and deadline < now:
            # The base's own velocity timeout, at its very instant (not at the next physics step).
            self._span(max(0.0, deadline - self._integrated_at))
            self.state.v_right = self.state.v_left = 0.0
            self.event("timeout_stop", since_last_command_s=self.cmd_timeout_s, late_s=now - deadline,
                       at=time.time() - (now - deadline))
            self._span(now - max(deadline, self._integrated_at))
        else:
            self._span(now - self._integrated_at)
        self._integrated_at = now

    def _span(self, duration: float) -> None:
        """Integrate `duration` s at the wheel speeds being applied (logged with ``log_motion``)."""
        if duration <= 0.0:
            return
        self.state.advance(duration, self.faults.slip)
        if self.log_motion:
            v, omega = self.state.twist()
            keep = 1.0 - self.faults.slip
            self.event("motion", span=duration, v=v * keep, omega=omega * keep, x=self.state.x, y=self.state.y,
                       theta=self.state.theta)

    async def physics(self) -> None:
        period = 1.0 / PHYSICS_HZ
        pose_every = max(1, round(PHYSICS_HZ / POSE_HZ))
        self._integrated_at = self.clock()
        tick = 0
        while True:
            await asyncio.sleep(period)
            self.integrate(self.clock())
            tick += 1
            if tick % pose_every == 0:
                self._publish_pose()
            await self._inject_link_faults()

    async def _inject_link_faults(self) -> None:
        f, elapsed = self.faults, self._elapsed()
        if f.crash_after_s is not None and elapsed >= f.crash_after_s:
            self.event("crash", x=self.state.x, y=self.state.y)
            os._exit(3)
        if f.disconnect_after_s is not None and elapsed >= f.disconnect_after_s:
            f.disconnect_after_s = None  # once
            self.down_until = self.clock() + f.down_for_s
            self.event("disconnect", down_for_s=f.down_for_s)
            for client in list(self.clients):
                await client.connection.close(code=1001, reason="link cut (fault injection)")

    async def run(self, host: str, port: int, ready: Callable[[int], None] | None = None) -> None:
        async with serve(self.handle, host, port, max_size=2**20, compression=None) as server:
            self.server = server
            bound = next(iter(server.sockets)).getsockname()[1]
            self.event("listening", port=bound, x=self.state.x, y=self.state.y, theta=self.state.theta)
            if ready is not None:
                ready(bound)
            await self.physics()


@dataclass(frozen=True)
class Ride:
    """What a chair did, measured per control period from chair-sim's integrated state (m, s, rad)."""

    duration_s: float  # from the first motion record to the last
    max_speed: float  # the centre point's, mean over a period
    max_accel: float
    max_decel: float
    max_jerk: float
    max_yaw_rate: float
    max_yaw_accel: float


def ride(events: list[dict[str, Any]], eta: float, period_s: float, resolution_s: float = 0.001) -> Ride:
    """The ride of the centre point (η ahead of base_link) in a ``--log-motion`` log's ``motion`` records.

    Speeds are means over a control period (distance over `period_s`), accelerations the change between two
    consecutive such windows over the period, jerk the change between two accelerations likewise, and every
    window start `resolution_s` apart is tried: a step in the wheel speeds counts over the period it falls in,
    never as distance between two raw samples over the gap between them (a 2 ms gap after a late sample would
    read as a jolt of hundreds of m/s²). What the chair integrates is exact, so no noise enters.
    """
    import numpy as np

    spans = [row for row in events if row.get("event") == "motion"]
    if not spans:
        return Ride(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    span = np.array([float(row["span"]) for row in spans])
    speed = np.hypot([float(row["v"]) for row in spans], [eta * float(row["omega"]) for row in spans])
    yaw = np.array([float(row["omega"]) for row in spans])
    ends = np.concatenate([[0.0], np.cumsum(span)])
    # Distance and heading turned are piecewise linear in time: exact at every grid point.
    distance = np.concatenate([[0.0], np.cumsum(span * speed)])
    turned = np.concatenate([[0.0], np.cumsum(span * yaw)])
    grid = np.arange(0.0, ends[-1] + resolution_s / 2.0, resolution_s)
    n = max(1, round(period_s / resolution_s))

    def windows(values: np.ndarray) -> np.ndarray:
        at = np.interp(grid, ends, values)
        rates: np.ndarray = (at[n:] - at[:-n]) / (n * resolution_s)
        return rates  # the mean rate over each window

    mean_speed = windows(distance)
    mean_yaw = windows(turned)
    accel = (mean_speed[n:] - mean_speed[:-n]) / period_s
    jerk = (accel[n:] - accel[:-n]) / period_s
    yaw_accel = (mean_yaw[n:] - mean_yaw[:-n]) / period_s

    def peak(values: np.ndarray) -> float:
        return float(values.max()) if values.size else 0.0

    return Ride(duration_s=float(ends[-1]), max_speed=peak(mean_speed), max_accel=peak(accel), max_decel=peak(-accel),
                max_jerk=peak(np.abs(jerk)), max_yaw_rate=peak(np.abs(mean_yaw)),
                max_yaw_accel=peak(np.abs(yaw_accel)))


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(prog="wheelchair-nav chair-sim", description=__doc__.split("\n")[0])
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=9090, help="rosbridge port (default 9090; 0 picks a free one)")
    parser.add_argument("--x", type=float, default=0.0, help="base_link x in the map frame, m")
    parser.add_argument("--y", type=float, default=0.0, help="base_link y in the map frame, m")
    parser.add_argument("--theta", type=float, default=0.0, help="heading, rad")
    parser.add_argument("--wheelbase", type=float, default=0.56, help="ς, m")
    parser.add_argument("--wheel-radius", type=float, default=0.17, help="r, m")
    parser.add_argument("--max-wheel-speed", type=float, default=5.9, help="rad/s")
    parser.add_argument("--cmd-topic", default="/cmd_vel")
    parser.add_argument("--pose-topic", default="/odom")
    parser.add_argument("--frame", default="map", help="frame_id of the published pose")
    parser.add_argument("--cmd-timeout", type=float, default=0.5, help="wheels stop this long after the last "
                        "command, s (ros2_control's cmd_vel_timeout)")
    parser.add_argument("--latency-ms", type=float, default=0.0, help="added to every message, each way")
    parser.add_argument("--jitter-ms", type=float, default=0.0, help="± uniformly on top of the latency")
    parser.add_argument("--drop", type=float, default=0.0, help="probability a message is lost (either way)")
    parser.add_argument("--odom-noise", type=float, nargs=2, metavar=("M", "RAD"), default=(0.0, 0.0),
                        help="σ of Gaussian noise on the published position (m) and heading (rad)")
    parser.add_argument("--slip", type=float, default=0.0, help="fraction of commanded wheel travel lost")
    parser.add_argument("--freeze-after", type=float, help="stop publishing the pose after S s (link stays up)")
    parser.add_argument("--disconnect-after", type=float, help="close every connection after S s")
    parser.add_argument("--down-for", type=float, default=math.inf, help="after a disconnect, refuse connections "
                        "for S s (default: for good)")
    parser.add_argument("--crash-after", type=float, help="exit (code 3) after S s")
    parser.add_argument("--faults-from-motion", action="store_true", help="count the --*-after times from the first "
                        "command that moves the wheels (a fault in mid-trip, however long the set-up took)")
    parser.add_argument("--seed", type=int, help="seed of the fault injection's random numbers")
    parser.add_argument("--log", help="append one JSON line per command, stop and link event to this file "
                        "('-' for standard output)")
    parser.add_argument("--log-motion", action="store_true", help="also log the integrated state after every span of "
                        "constant wheel speeds (about 120 lines a second): the chair's true motion, without noise")
    return parser


def _check(arguments: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    positive = {"--wheelbase": arguments.wheelbase, "--wheel-radius": arguments.wheel_radius,
                "--max-wheel-speed": arguments.max_wheel_speed, "--cmd-timeout": arguments.cmd_timeout}
    for name, value in positive.items():
        if not (math.isfinite(value) and value > 0):
            parser.error(f"{name} must be a positive number, got {value}")
    for name, value in {"--drop": arguments.drop, "--slip": arguments.slip}.items():
        if not 0.0 <= value < 1.0:
            parser.error(f"{name} must be in [0, 1), got {value}")
    for name, value in {"--latency-ms": arguments.latency_ms, "--jitter-ms": arguments.jitter_ms}.items():
        if not (math.isfinite(value) and value >= 0):
            parser.error(f"{name} must be ≥ 0, got {value}")


def main(argv: list[str] | None = None, parser: argparse.ArgumentParser | None = None) -> int:
    parser = build_parser(parser)
    arguments = parser.parse_args(argv)
    _check(arguments, parser)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s chair-sim: %(message)s")
    state = ChairState(arguments.x, arguments.y, arguments.theta, arguments.wheelbase, arguments.wheel_radius,
                       arguments.max_wheel_speed)
    faults = Faults(
        latency_s=arguments.latency_ms / 1000.0, jitter_s=arguments.jitter_ms / 1000.0, drop=arguments.drop,
        odom_noise_m=arguments.odom_noise[0], odom_noise_rad=arguments.odom_noise[1], slip=arguments.slip,
        freeze_after_s=arguments.freeze_after, disconnect_after_s=arguments.disconnect_after,
        down_for_s=arguments.down_for, crash_after_s=arguments.crash_after,
        from_motion=arguments.faults_from_motion)
    log_file: TextIO | None = None
    if arguments.log == "-":
        log_file = sys.stdout
    elif arguments.log:
        log_file = open(arguments.log, "a", encoding="utf-8")  # noqa: SIM115 - open for the process's life
    sim = ChairSim(state, cmd_topic=arguments.cmd_topic, pose_topic=arguments.pose_topic, frame=arguments.frame,
                   cmd_timeout_s=arguments.cmd_timeout, faults=faults, log_file=log_file,
                   rng=random.Random(arguments.seed), log_motion=arguments.log_motion)

    def ready(port: int) -> None:
        print(f"chair-sim: rosbridge v2 on ws://{arguments.host}:{port}", flush=True)

    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(sim.run(arguments.host, arguments.port, ready))
    return 0


if __name__ == "__main__":
    sys.exit(main())
