"""The paper's equations, compiled: the one implementation every caller runs.

CLI, batch runs and the service's live ticks all call these numba functions; there is no second numpy
copy. Loops over obstacles are explicit (numba compiles them to tight machine code, with no
temporaries per call, which is what per-step speed needs).

Parameter vector `P` (float64), indices below: the chair and gains. Disk obstacles: centres `ox, oy`,
inflated radii `R = r_Ok + r_w` and their squares `R2`, and `beta`. Walls (line segments, avoided with
the minimum-distance form W = ½(|x − P(x)|² − (r_w + thickness/2)²) of the authors' later LbCS papers,
whose gradient is x − P(x)): one row per wall in `walls`, columns W_X1 … W_BETA below.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from planner.jit import FloatArray, IntArray, kernel, parallel_kernel
from planner.shaping import NO_ZONES, next_speed

# Indices into the parameter vector.
# P_AMAX: comfort limit on how fast the sampled controller may speed a wheel up, rad/s² (inf: none).
# P_TURN_DECEL: yaw deceleration a turn in place brakes at as it nears its heading, rad/s².
P_ALPHA, P_CHI, P_S, P_R, P_ETA, P_VRMAX, P_VLMAX, P_AMAX, P_TURN_DECEL = 0, 1, 2, 3, 4, 5, 6, 7, 8
# Speed shaping (planner.shaping; P_SHAPE 0 leaves the paper's speeds): cruise m/s, acceleration,
# deceleration and lateral acceleration m/s², jerk m/s³, yaw rate rad/s, yaw acceleration rad/s², the slow
# zone's speed m/s within P_SLOW_GAP m of clearance, and the route look-ahead (carrot distance), m.
(P_SHAPE, P_CRUISE, P_ACCEL, P_DECEL, P_JERK, P_YAW, P_YAW_ACC, P_SLOW, P_SLOW_GAP, P_LOOKAHEAD,
 P_LAT) = 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19
N_PARAMS = 20

# The motion state speed shaping carries from tick to tick (a float64 array of N_MOTION, updated in place):
# the centre point's speed m/s and acceleration m/s², and the yaw rate rad/s.
# M_RESUME is 1 after a tick whose command a safety check or hard cap cut below the profile's speed: the
# profile resumes from the speed that left, not from the cut's braking (carried on under the jerk limit, it
# would stop the chair). A tick that ran the profile's own speed, even one that could not meet every limit
# ahead, is carried on as it is: resuming from no acceleration would let the braking grow by only jerk·dt a
# tick, over a limit for seconds.
M_SPEED, M_ACCEL, M_YAW, M_YAW_ACC, M_RESUME = 0, 1, 2, 3, 4
N_MOTION = 5
# A turn in place brakes to a stop at its heading: the one speed zone of its yaw profile.
TURN_STOP = np.array([[0.0, np.inf, 0.0]])

# Run outcomes (planner.simulate turns them into Status and a reason).
ARRIVED, STALLED, BLOCKED, TIMEOUT, NONFINITE, RUNNING, STEP_LIMIT = 0, 1, 2, 3, 4, 5, 6

# Wall rows: start point, direction (end − start), 1/|direction|², inflated half-width and its square, β.
W_X1, W_Y1, W_DX, W_DY, W_INV_LEN2, W_R, W_R2, W_BETA = 0, 1, 2, 3, 4, 5, 6, 7
N_WALL_COLS = 8

# Trace columns; C_WP is the index of the waypoint being driven to (0 without a route); C_LN is L at the
# end of the step for the step's own target (L there may differ when the target moves on); C_OVR is 1
# where speed shaping's comfort limits were overridden (a safety check or hard cap cut the command).
C_T, C_X, C_Y, C_TH, C_VR, C_VL, C_L, C_LDOT, C_WP, C_LN, C_OVR = 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10
N_COLS = 11

# Step refinement (paper) and command scaling (sampled) give up after this many halvings.
MAX_HALVINGS = 40
MAX_SCALINGS = 12

# What `sampled_tick`, `turn_tick` and `run` return (their docstrings name the fields).
TickResult = tuple[float, float, float, float, float, float, float, float, float, float, float, float, float, float,
                   int, bool]
TurnResult = tuple[float, float, float, float, float, float, float, float, int]
RunResult = tuple[int, float, int, int, float, float, float, float, float, float, float, float, float, int, FloatArray,
                  FloatArray]


@kernel
def _closest_on_wall(x: float, y: float, walls: FloatArray, k: int) -> tuple[float, float]:
    """P(x): the point of wall k's centre line closest to (x, y)."""
    u = ((x - walls[k, W_X1]) * walls[k, W_DX] + (y - walls[k, W_Y1]) * walls[k, W_DY]) * walls[k, W_INV_LEN2]
    u = min(1.0, max(0.0, u))
    return walls[k, W_X1] + u * walls[k, W_DX], walls[k, W_Y1] + u * walls[k, W_DY]


@kernel
def _point_segment_distance2(px: float, py: float, x1: float, y1: float, dx: float, dy: float) -> float:
    len2 = dx * dx + dy * dy
    u = 0.0 if len2 == 0.0 else min(1.0, max(0.0, ((px - x1) * dx + (py - y1) * dy) / len2))
    ex = px - (x1 + u * dx)
    ey = py - (y1 + u * dy)
    return ex * ex + ey * ey


@kernel
def _segment_segment_distance2(x0: float, y0: float, sx: float, sy: float, ax: float, ay: float, dx: float,
                               dy: float) -> float:
    """Squared distance between segments (x0, y0) + [0, 1]·(sx, sy) and (ax, ay) + [0, 1]·(dx, dy)."""
    denom = sx * dy - sy * dx
    if denom != 0.0:
        t = ((ax - x0) * dy - (ay - y0) * dx) / denom
        u = ((ax - x0) * sy - (ay - y0) * sx) / denom
        if 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0:
            return 0.0  # they cross
    best = _point_segment_distance2(x0, y0, ax, ay, dx, dy)
    best = min(best, _point_segment_distance2(x0 + sx, y0 + sy, ax, ay, dx, dy))
    best = min(best, _point_segment_distance2(ax, ay, x0, y0, sx, sy))
    return min(best, _point_segment_distance2(ax + dx, ay + dy, x0, y0, sx, sy))


@kernel
def evaluate(x: float, y: float, a: float, b: float, alpha: float, ox: FloatArray, oy: FloatArray, R: FloatArray,
             R2: FloatArray, beta: FloatArray, walls: FloatArray, x0: float, y0: float,
             margin: float) -> tuple[float, float, float, float, float]:
    """L (eq. 15), f (eq. 17), g (eq. 18) at (x, y) for target (a, b).

    Also returns min_k W_k (eq. 12, disks and walls) and the swept-path certificate
    min_k (d_k² − (R_k + margin)²), d_k the distance from obstacle k to the segment (x0, y0)–(x, y):
    positive means every point within `margin` of that segment is outside every inflated obstacle.
    (x0, y0) = (x, y) and margin 0 test the point alone.
    """
    dx = x - a
    dy = y - b
    H = 0.5 * (dx * dx + dy * dy)  # eq. 14
    rep = 0.0  # Σ β_k / W_k
    sx = 0.0  # Σ β_k (x − o_k1) / W_k²
    sy = 0.0
    w_min = np.inf
    for k in range(ox.size):
        ex = x - ox[k]
        ey = y - oy[k]
        W = 0.5 * (ex * ex + ey * ey - R2[k])
        bw = beta[k] / W
        rep += bw
        q = bw / W
        sx += q * ex
        sy += q * ey
        w_min = min(w_min, W)
    for k in range(walls.shape[0]):
        px, py = _closest_on_wall(x, y, walls, k)
        ex = x - px
        ey = y - py
        W = 0.5 * (ex * ex + ey * ey - walls[k, W_R2])
        bw = walls[k, W_BETA] / W
        rep += bw
        q = bw / W
        sx += q * ex  # ∇W = x − P(x)
        sy += q * ey
        w_min = min(w_min, W)
    L = alpha * H + H * rep
    f = dx * (alpha + rep) - H * sx
    g = dy * (alpha + rep) - H * sy
    seg_x = x - x0
    seg_y = y - y0
    seg2 = seg_x * seg_x + seg_y * seg_y
    if seg2 == 0.0 and margin == 0.0:
        return L, f, g, w_min, 2.0 * w_min  # the point alone: d_k² − R_k² = 2 W_k
    # A second pass, only for a step's end point: the hot gradient loop above stays branch-free.
    swept_min = np.inf
    inv_seg2 = 1.0 / seg2 if seg2 > 0.0 else 0.0
    for k in range(ox.size):
        ex = x - ox[k]
        ey = y - oy[k]
        # Closest point of the segment to o_k: parameter u from the end (x, y) back towards (x0, y0).
        u = min(1.0, max(0.0, (ex * seg_x + ey * seg_y) * inv_seg2))
        cx = ex - u * seg_x
        cy = ey - u * seg_y
        swept_min = min(swept_min, cx * cx + cy * cy - R2[k] - margin * (2.0 * R[k] + margin))
    for k in range(walls.shape[0]):
        wr = walls[k, W_R]
        d2 = _segment_segment_distance2(x0, y0, seg_x, seg_y, walls[k, W_X1], walls[k, W_Y1], walls[k, W_DX],
                                        walls[k, W_DY])
        swept_min = min(swept_min, d2 - (wr + margin) * (wr + margin))
    return L, f, g, w_min, swept_min


@kernel
def clearance(x: float, y: float, ox: FloatArray, oy: FloatArray, R: FloatArray, walls: FloatArray) -> float:
    """The gap between the chair's disk and the nearest obstacle (disk or wall)."""
    best = np.inf
    for k in range(ox.size):
        ex = x - ox[k]
        ey = y - oy[k]
        best = min(best, math.sqrt(ex * ex + ey * ey) - R[k])  # sqrt, not hypot: hypot does not vectorise
    for k in range(walls.shape[0]):
        px, py = _closest_on_wall(x, y, walls, k)
        best = min(best, math.sqrt((x - px) ** 2 + (y - py) ** 2) - walls[k, W_R])
    return best


@kernel
def clearances(xs: FloatArray, ys: FloatArray, ox: FloatArray, oy: FloatArray, R: FloatArray,
               walls: FloatArray) -> FloatArray:
    """``clearance`` at each point (xs[i], ys[i])."""
    out = np.empty(xs.shape[0])
    for i in range(xs.shape[0]):
        out[i] = clearance(xs[i], ys[i], ox, oy, R, walls)
    return out


@kernel
def wheel_speeds(f: float, g: float, theta: float, P: FloatArray) -> tuple[float, float, float]:
    """v_R, v_L (eq. 20) with κ1, κ2 (eqs 22–23), and dL/dt = −(v_R²/κ1 + v_L²/κ2)."""
    s = P[P_S]
    r = P[P_R]
    eta = P[P_ETA]
    c = math.cos(theta)
    sn = math.sin(theta)
    bound = (r / 2.0 + r * eta / s) * (P[P_CHI] + abs(f) + abs(g))
    k1 = P[P_VRMAX] / bound
    k2 = P[P_VLMAX] / bound
    u_right = f * (s / 2.0 * c - eta * sn) + g * (s / 2.0 * sn + eta * c)
    u_left = f * (s / 2.0 * c + eta * sn) + g * (s / 2.0 * sn - eta * c)
    v_right = -k1 * r / s * u_right
    v_left = -k2 * r / s * u_left
    l_dot = -(v_right * v_right / k1 + v_left * v_left / k2)
    return v_right, v_left, l_dot


@kernel
def velocity(theta: float, v_right: float, v_left: float, P: FloatArray) -> tuple[float, float, float]:
    """Eq. 6: ẋ, ẏ, θ̇ of the centre point for wheel angular velocities v_R, v_L."""
    s = P[P_S]
    r = P[P_R]
    eta = P[P_ETA]
    c = math.cos(theta)
    sn = math.sin(theta)
    xd = r / s * (v_right * (s / 2.0 * c - eta * sn) + v_left * (s / 2.0 * c + eta * sn))
    yd = r / s * (v_right * (s / 2.0 * sn + eta * c) + v_left * (s / 2.0 * sn - eta * c))
    return xd, yd, r / s * (v_right - v_left)


@kernel
def arc(x: float, y: float, theta: float, v_right: float, v_left: float, duration: float,
        P: FloatArray) -> tuple[float, float, float, float, float]:
    """Exact solution of eq. 6 for wheel speeds held for `duration`.

    The body turns at ω = r(v_R − v_L)/ς about the instantaneous centre while the axle centre moves at
    v = r(v_R + v_L)/2, so the centre point sweeps a circular arc (a line when ω = 0) at constant
    speed sqrt(v² + η²ω²). Returns the new pose, that arc's length and its largest distance from its
    chord. The sinc form stays exact as ω → 0.
    """
    r = P[P_R]
    eta = P[P_ETA]
    v = 0.5 * r * (v_right + v_left)
    omega = r * (v_right - v_left) / P[P_S]
    turn = omega * duration
    half = 0.5 * turn
    sinc = math.sin(half) / half if abs(half) > 1e-12 else 1.0 - half * half / 6.0
    axle_x = x - eta * math.cos(theta)
    axle_y = y - eta * math.sin(theta)
    chord = v * duration * sinc
    axle_x += chord * math.cos(theta + half)
    axle_y += chord * math.sin(theta + half)
    theta_new = theta + turn
    length = duration * math.sqrt(v * v + eta * eta * omega * omega)
    # How far the arc strays from its chord: the sagitta ρ(1 − cos(Δ/2)) with ρ = length/|Δ| while the
    # arc is at most a half circle (then every arc point is within it of the chord segment); beyond,
    # the diameter 2ρ bounds it.
    sweep = abs(turn)
    if sweep <= 1e-12:
        bulge = length * sweep / 8.0
    elif sweep <= math.pi:
        bulge = length * (1.0 - math.cos(0.5 * sweep)) / sweep
    else:
        bulge = 2.0 * length / sweep
    return axle_x + eta * math.cos(theta_new), axle_y + eta * math.sin(theta_new), theta_new, length, bulge


# Rows of `caps`, the other chairs' committed motion for the safety filter: the segment from where a
# chair is to where its held command ends, the distance its disk may stray from that segment (its arc's
# bulge plus any uncertainty), and the least centre-line distance this chair must keep from the segment
# (r_i + r_j + margin; the caller adds nothing else).
K_X0, K_Y0, K_X1, K_Y1, K_REACH, K_NEED = 0, 1, 2, 3, 4, 5
N_CAP_COLS = 6
NO_CAPS = np.empty((0, N_CAP_COLS))


@kernel
def _caps_clear(x: float, y: float, x1: float, y1: float, bulge: float, caps: FloatArray) -> int:
    """Index of the first other chair whose committed capsule the chord (x, y)–(x1, y1) widened by
    `bulge` comes too close to, or −1 when every pair keeps its distance.

    Distances are between swept regions, so no instant of either motion brings the two disks within
    the margin. A pair already closer than its need (a real chair's pose noise) passes only if this
    motion gets no closer than it is now: never make it worse.
    """
    sx = x1 - x
    sy = y1 - y
    for k in range(caps.shape[0]):
        ax = caps[k, K_X0]
        ay = caps[k, K_Y0]
        dx = caps[k, K_X1] - ax
        dy = caps[k, K_Y1] - ay
        reach = caps[k, K_REACH]
        need = caps[k, K_NEED] + reach
        d2 = _segment_segment_distance2(x, y, sx, sy, ax, ay, dx, dy)
        if d2 > (need + bulge) * (need + bulge):
            continue
        now = math.sqrt(_point_segment_distance2(x, y, ax, ay, dx, dy))
        if now < need and math.sqrt(d2) - bulge >= now - 1e-12 * (1.0 + now):
            continue
        return k
    return -1


@kernel
def shaped_factor(v_right: float, v_left: float, theta: float, dt: float, P: FloatArray, motion: FloatArray, s: float,
                  zones: FloatArray, gap: float) -> tuple[float, bool, bool]:
    """The positive factor σ that speed shaping puts on the LbCS wheel speeds (v_R, v_L) this tick, and
    whether the comfort limits could all be met.

    The centre point's speed becomes the jerk-limited profile's next speed (planner.shaping.next_speed:
    route position `s` m, `zones` ahead) under the caps: cruise; the slow-zone speed while the clearance
    `gap` is under P_SLOW_GAP; the yaw rate, its growth by the yaw acceleration, and the lateral
    acceleration; the wheel-speed limits. The last three are hard: σ never exceeds them, even where the
    profile cannot brake in time (then `met` is False). The third value says whether σ gives the profile's own
    speed (False: a hard cap cut it).
    """
    xd, yd, omega = velocity(theta, v_right, v_left, P)
    u0 = math.sqrt(xd * xd + yd * yd)
    if u0 <= 0.0:
        return 1.0, True, True
    wheel = max(abs(v_right) / P[P_VRMAX], abs(v_left) / P[P_VLMAX])
    hard = u0 / wheel * (1.0 - 1e-12) if wheel > 0.0 else np.inf  # rounding must not cross the limit
    turn = abs(omega)
    growth = np.inf
    if turn > 0.0:
        hard = min(hard, u0 * P[P_YAW] / turn, math.sqrt(P[P_LAT] * u0 / turn))
        # The yaw rate's growth this tick: a cap of this tick alone (it rises by P_YAW_ACC·dt/curvature a
        # tick as the yaw rate grows), so the profile is not asked to stay under it from now on — easing off
        # to under it at the jerk limit would often be impossible, and needless.
        growth = u0 * (abs(motion[M_YAW]) + P[P_YAW_ACC] * dt) / turn
    cap = min(hard, P[P_CRUISE])
    if gap < P[P_SLOW_GAP]:
        cap = min(cap, P[P_SLOW])
    v1, _, met = next_speed(motion[M_SPEED], 0.0 if motion[M_RESUME] > 0.0 else motion[M_ACCEL], dt, s, cap,
                            zones, P[P_ACCEL], P[P_DECEL], P[P_JERK])
    profiled = True
    if v1 > min(hard, growth):
        v1 = min(hard, growth)
        met = False
        profiled = False
    v1 = min(v1, P[P_CRUISE])  # the profile's slack of a µm/s stops here
    sigma = v1 / u0
    # Scaling cannot slow a turn the LbCS direction reverses or eases faster than the yaw acceleration allows
    # (the direction is the law's): such a tick is counted as one the limits gave way on.
    if abs(sigma * omega - motion[M_YAW]) > P[P_YAW_ACC] * dt * (1.0 + 1e-9) + 1e-12:
        met = False
    return sigma, met, profiled


@kernel
def record_motion(motion: FloatArray, speed: float, v_right: float, v_left: float, dt: float, P: FloatArray) -> None:
    """Carry the applied command into `motion`: the centre point's speed (m/s), its change over the control
    period `dt`, and the yaw rate."""
    yaw = P[P_R] * (v_right - v_left) / P[P_S]
    motion[M_ACCEL] = (speed - motion[M_SPEED]) / dt
    motion[M_SPEED] = speed
    motion[M_YAW_ACC] = (yaw - motion[M_YAW]) / dt
    motion[M_YAW] = yaw


@kernel
def can_stop(motion: FloatArray, dt: float, P: FloatArray) -> bool:
    """Whether a stop within the next tick keeps the deceleration and jerk limits (speed shaping): the chair
    has come to rest but for a creep. A residual turn is not waited for (a noisy pose keeps one going); the
    run counts its stop as overridden when it breaks the yaw-acceleration limit."""
    stop = motion[M_SPEED] / dt
    stoppable: bool = stop <= P[P_DECEL] and abs(-stop - motion[M_ACCEL]) <= P[P_JERK] * dt * (1.0 + 1e-9)
    return stoppable


@kernel
def sampled_tick(x: float, y: float, theta: float, a: float, b: float, L: float, f: float, g: float, dt: float,
                 horizon: float, P: FloatArray, ox: FloatArray, oy: FloatArray, R: FloatArray, R2: FloatArray,
                 beta: FloatArray, walls: FloatArray, previous_speed: float, caps: FloatArray, motion: FloatArray,
                 s: float, zones: FloatArray, gap: float) -> TickResult:
    """One control period of a real chair: command, speed shaping, comfort ramp, safety scaling, exact
    motion.

    The controller's wheel speeds (eq. 20) are held for the control period `dt`: the comfort profile and ramp
    step by it, the time between one command and the next. The safety checks cover the arc over `horizon`
    (≥ dt): a chair whose commands land late (a remote chair's round trip) may still be moving on the one
    before when this one lands, so its arc is checked, and its capsule committed, that much longer; and its
    profile brakes from where it will be by then, `horizon − dt` further along at its speed. For a chair
    driven directly, horizon = dt. With speed shaping on (P_SHAPE), they are
    first multiplied by `shaped_factor` (σ > 0, from the motion state `motion`, route position `s`,
    `zones` and clearance `gap`): LbCS still decides the direction. If they would speed a wheel up faster
    than P_AMAX from `previous_speed` (the larger wheel speed of the last command), both are scaled down
    to the ramp — the same arc, shorter. The command is accepted only if its arc keeps every obstacle's
    W_k > 0 along its whole length (the chord widened by the arc's bulge must clear every inflated
    obstacle), does not raise L, and keeps its distance from every other chair's committed motion
    (`caps`, see `_caps_clear`). Otherwise both wheel speeds are halved, up to MAX_SCALINGS times;
    then the chair holds still. Every factor is positive, so the sign of dL/dt never changes, and
    safety scaling never raises a speed.
    Returns (scale, ramp, v_R, v_L, dL/dt, x1, y1, θ1, L1, f1, g1, W_min1, length, bulge, cap, met):
    `scale` the factor applied after shaping (0: blocked), `ramp` the comfort part of it, `cap` the other
    chair that first refused a command (−1: none did), `met` False when shaping could not keep every
    comfort limit (a hard cap or the safety check overrode it); `length` and `bulge` are the arc's over
    `horizon`. `motion` is updated in place.
    """
    v_right, v_left, l_dot = wheel_speeds(f, g, theta, P)
    met = True
    profiled = True
    if P[P_SHAPE] > 0.0:
        ahead = s + motion[M_SPEED] * max(0.0, horizon - dt)  # where the chair is when this command lands
        sigma, met, profiled = shaped_factor(v_right, v_left, theta, dt, P, motion, ahead, zones, gap)
        v_right *= sigma
        v_left *= sigma
        l_dot *= sigma  # dL/dt is linear in the wheel speeds' common factor
    wanted = max(abs(v_right), abs(v_left))
    ramp = 1.0
    if wanted > 0.0:
        ramp = min(1.0, (previous_speed + P[P_AMAX] * dt) / wanted)
    scale = ramp
    limiter = -1
    for _ in range(MAX_SCALINGS + 1):
        x1, y1, th1, length, bulge = arc(x, y, theta, scale * v_right, scale * v_left, horizon, P)
        L1, f1, g1, w1, swept = evaluate(x1, y1, a, b, P[P_ALPHA], ox, oy, R, R2, beta, walls, x, y, bulge)
        finite = math.isfinite(L1) and math.isfinite(f1) and math.isfinite(g1) and math.isfinite(th1)
        if finite and swept > 0.0 and w1 > 0.0 and L1 <= L:
            cap = _caps_clear(x, y, x1, y1, bulge, caps)
            if cap < 0:
                record_motion(motion, length / horizon, scale * v_right, scale * v_left, dt, P)
                motion[M_RESUME] = 0.0 if profiled and scale == ramp else 1.0
                return (scale, ramp, scale * v_right, scale * v_left, scale * l_dot,  # dL/dt is linear in scale
                        x1, y1, th1, L1, f1, g1, w1, length, bulge, limiter, met and scale == ramp)
            if limiter < 0:
                limiter = cap
        scale *= 0.5
    record_motion(motion, 0.0, 0.0, 0.0, dt, P)
    return 0.0, ramp, 0.0, 0.0, 0.0, x, y, theta, L, f, g, 0.0, 0.0, 0.0, limiter, False


@kernel
def turn_tick(x: float, y: float, theta: float, heading: float, dt: float, horizon: float, P: FloatArray,
              ox: FloatArray, oy: FloatArray, R: FloatArray, R2: FloatArray, beta: FloatArray, walls: FloatArray,
              previous_speed: float, caps: FloatArray, direction: int, motion: FloatArray) -> TurnResult:
    """One control period `dt` of a turn in place towards `heading` (wheels at ±w about the axle centre),
    its arc checked over `horizon` (≥ dt) as `sampled_tick`'s is.

    `direction` +1 turns counter-clockwise, −1 clockwise, 0 the shorter way.

    The centre point, η ahead of the axle, swings on a circle of radius η; the arc is checked against
    obstacles and other chairs exactly as a driving tick's is, and halved until it is clear. w is the
    smaller of the wheel limits, the comfort ramp from `previous_speed`, what turns exactly the
    remaining angle in one period, and the yaw rate from which braking at P_TURN_DECEL stops the chair
    within the angle left, √(2 α |Δθ|). The last bounds the overshoot when a command is applied late (a
    live chair keeps its previous command until the next one arrives): near the heading the chair is
    already slow. With speed shaping on, the yaw rate instead follows a jerk-limited profile (from the yaw
    rate and acceleration in `motion`, updated in place) within P_YAW and P_YAW_ACC that comes to rest at
    the heading; the centre point's swing η·θ̇ keeps the linear limits. Returns (scale, v_R, v_L, x1, y1,
    θ1, length, bulge, cap) with scale 0 when no turn keeps clearance.
    """
    remaining = heading - theta
    remaining = remaining - 2.0 * math.pi * math.floor((remaining + math.pi) / (2.0 * math.pi))
    if direction > 0 and remaining < 0.0:
        remaining += 2.0 * math.pi
    elif direction < 0 and remaining > 0.0:
        remaining -= 2.0 * math.pi
    if remaining == 0.0:
        record_motion(motion, 0.0, 0.0, 0.0, dt, P)
        return 1.0, 0.0, 0.0, x, y, theta, 0.0, 0.0, -1
    # ω = r (v_R − v_L) / ς = 2 r w / ς for v_R = −v_L = w.
    to_wheel = P[P_S] / (2.0 * P[P_R])  # wheel speed per yaw rate
    # No more than turns the angle left over the horizon: a late command must not swing past the heading.
    exact = abs(remaining) * to_wheel / horizon
    decel = P[P_TURN_DECEL]
    w = min(exact, P[P_VRMAX], P[P_VLMAX], previous_speed + P[P_AMAX] * dt)
    if P[P_SHAPE] > 0.0:
        # The yaw rate follows a jerk-limited profile that stops at the heading (planner.shaping), as the
        # speed does when driving; the centre point swings at η·θ̇, so its speed and acceleration keep the
        # linear limits too. The yaw jerk allowed is 2·P_YAW_ACC per second (and P_JERK/η).
        eta = P[P_ETA]
        toward = 1.0 if remaining > 0.0 else -1.0
        rate = max(0.0, toward * motion[M_YAW])  # turning the other way: from rest (a reversal)
        rate_accel = toward * motion[M_YAW_ACC] if rate > 0.0 else 0.0
        yaw_cap = min(P[P_YAW], P[P_CRUISE] / eta, math.sqrt(P[P_LAT] / eta), min(P[P_VRMAX], P[P_VLMAX]) / to_wheel)
        # Braking for the heading from where the chair will have turned to when this command lands.
        left = -abs(remaining) + rate * max(0.0, horizon - dt)
        next_rate, _, _ = next_speed(rate, rate_accel, dt, left, yaw_cap, TURN_STOP,
                                     min(P[P_YAW_ACC], P[P_ACCEL] / eta), min(P[P_YAW_ACC], P[P_DECEL] / eta),
                                     min(2.0 * P[P_YAW_ACC], P[P_JERK] / eta))
        w = min(w, min(next_rate, yaw_cap * (1.0 - 1e-12)) * to_wheel)
    else:
        w = min(w, math.sqrt(2.0 * decel * abs(remaining)) * to_wheel)
    if remaining < 0.0:
        w = -w
    limiter = -1
    scale = 1.0
    for _ in range(MAX_SCALINGS + 1):
        x1, y1, th1, length, bulge = arc(x, y, theta, scale * w, -scale * w, horizon, P)
        _, _, _, w1, swept = evaluate(x1, y1, x1, y1, 0.0, ox, oy, R, R2, beta, walls, x, y, bulge)
        if swept > 0.0 and w1 > 0.0:
            cap = _caps_clear(x, y, x1, y1, bulge, caps)
            if cap < 0:
                record_motion(motion, length / horizon, scale * w, -scale * w, dt, P)
                return scale, scale * w, -scale * w, x1, y1, th1, length, bulge, limiter
            if limiter < 0:
                limiter = cap
        scale *= 0.5
    record_motion(motion, 0.0, 0.0, 0.0, dt, P)
    return 0.0, 0.0, 0.0, x, y, theta, 0.0, 0.0, limiter


@kernel
def next_waypoint(x: float, y: float, wp: int, targets: FloatArray, switch_radius: float, ox: FloatArray,
                  oy: FloatArray, R: FloatArray, R2: FloatArray, beta: FloatArray, walls: FloatArray) -> int:
    """The waypoint to drive to from (x, y): move on while within `switch_radius` of the current one and
    the straight segment to the next is clear of every inflated obstacle."""
    last = targets.shape[0] - 1
    while wp < last and math.hypot(x - targets[wp, 0], y - targets[wp, 1]) <= switch_radius:
        _, _, _, _, sight = evaluate(targets[wp + 1, 0], targets[wp + 1, 1], 0.0, 0.0, 0.0, ox, oy, R, R2, beta,
                                     walls, x, y, 0.0)
        if sight <= 0.0:
            break
        wp += 1
    return wp


@kernel
def segment_clearance(x0: float, y0: float, x1: float, y1: float, ox: FloatArray, oy: FloatArray, r: FloatArray,
                      walls_raw: FloatArray) -> float:
    """Least distance from the segment (x0, y0)–(x1, y1) to any obstacle's surface (uninflated radii `r`;
    `walls_raw` rows (x1, y1, x2, y2, thickness, β)). Routing uses it for line of sight."""
    sx = x1 - x0
    sy = y1 - y0
    best = np.inf
    for k in range(ox.size):
        best = min(best, math.sqrt(_point_segment_distance2(ox[k], oy[k], x0, y0, sx, sy)) - r[k])
    for k in range(walls_raw.shape[0]):
        ax, ay = walls_raw[k, 0], walls_raw[k, 1]
        d2 = _segment_segment_distance2(x0, y0, sx, sy, ax, ay, walls_raw[k, 2] - ax, walls_raw[k, 3] - ay)
        best = min(best, math.sqrt(d2) - 0.5 * walls_raw[k, 4])
    return best


@kernel
def point_on_path(path: FloatArray, cum: FloatArray, s: float) -> tuple[float, float, int]:
    """The point at arc length `s` along the polyline `path` (cumulative lengths `cum`), and the index of
    its segment."""
    last = path.shape[0] - 2
    i = 0
    while i < last and s >= cum[i + 1]:  # at a vertex: the segment after it (at the end: the last one)
        i += 1
    length = cum[i + 1] - cum[i]
    u = 0.0 if length <= 0.0 else min(1.0, max(0.0, (s - cum[i]) / length))
    return (path[i, 0] + u * (path[i + 1, 0] - path[i, 0]), path[i, 1] + u * (path[i + 1, 1] - path[i, 1]), i)


@kernel
def progress_on_path(x: float, y: float, path: FloatArray, cum: FloatArray, s_previous: float, window: float,
                     max_advance: float) -> float:
    """Arc length of the point of `path` nearest (x, y), searched from `s_previous` up to `window` m on,
    never less than `s_previous` (progress along a route only grows) nor more than `max_advance` m past it.

    The nearest point jumps where a chair cutting a corner crosses the corner's bisector; the target
    `lookahead` m on would jump with it, turning the LbCS direction faster than the yaw limits allow. The
    callers let progress grow by at most PROGRESS_RATE × the distance the chair moved."""
    best = np.inf
    best_s = s_previous
    for i in range(path.shape[0] - 1):
        if cum[i + 1] < s_previous or cum[i] > s_previous + window:
            continue
        dx = path[i + 1, 0] - path[i, 0]
        dy = path[i + 1, 1] - path[i, 1]
        length = cum[i + 1] - cum[i]
        u = 0.0 if length <= 0.0 else min(1.0, max(0.0, ((x - path[i, 0]) * dx + (y - path[i, 1]) * dy)
                                                   / (length * length)))
        here = cum[i] + u * length
        if here < s_previous:
            here = s_previous
            u = (s_previous - cum[i]) / length
        ex = x - (path[i, 0] + u * dx)
        ey = y - (path[i, 1] + u * dy)
        d2 = ex * ex + ey * ey
        if d2 < best:
            best = d2
            best_s = here
    return min(best_s, s_previous + max_advance)


# How much faster than the chair moves its progress along a route may grow (catching up after a corner).
PROGRESS_RATE = 2.0
# The target rounds a corner over at most this share of each leg next to it, and keeps all but CUT_SLACK m of
# the clearance the corner's two legs keep; CUT_TRIES halvings of the rounding before a corner stays sharp.
CUT_SHARE = 0.5
CUT_SLACK = 0.05
CUT_TRIES = 4
_CUT_SAMPLES = 9


@kernel
def _corner_point(path: FloatArray, j: int, d: float, u: float) -> tuple[float, float]:
    """The point at u ∈ [0, 1] of vertex j's rounding: a quadratic Bézier from d m before the vertex to d m
    after it, with the vertex as its control point (tangent to both legs at its ends)."""
    l1x = path[j, 0] - path[j - 1, 0]
    l1y = path[j, 1] - path[j - 1, 1]
    l2x = path[j + 1, 0] - path[j, 0]
    l2y = path[j + 1, 1] - path[j, 1]
    n1 = math.sqrt(l1x * l1x + l1y * l1y)
    n2 = math.sqrt(l2x * l2x + l2y * l2y)
    t1x = path[j, 0] - d * l1x / n1
    t1y = path[j, 1] - d * l1y / n1
    t2x = path[j, 0] + d * l2x / n2
    t2y = path[j, 1] + d * l2y / n2
    w0 = (1.0 - u) * (1.0 - u)
    w1 = 2.0 * u * (1.0 - u)
    w2 = u * u
    return w0 * t1x + w1 * path[j, 0] + w2 * t2x, w0 * t1y + w1 * path[j, 1] + w2 * t2y


@kernel
def corner_cuts(path: FloatArray, cum: FloatArray, reach: float, ox: FloatArray, oy: FloatArray, R: FloatArray,
                walls: FloatArray) -> FloatArray:
    """Per vertex of the polyline `path`, the distance d (m) either side of it over which the moving target
    rounds the corner instead of turning on the spot (0: sharp; always at the ends). A kink makes the
    target's direction of travel, and with it the LbCS direction, turn at once: a step in the yaw rate the
    chair is asked for. d is at most `reach` (the look-ahead) and CUT_SHARE of each leg, and the rounding
    keeps all but CUT_SLACK of the least clearance the two legs keep over it (halved until it does)."""
    n = path.shape[0]
    cuts = np.zeros(n)
    for j in range(1, n - 1):
        l1 = cum[j] - cum[j - 1]
        l2 = cum[j + 1] - cum[j]
        if l1 <= 0.0 or l2 <= 0.0:
            continue
        d = min(reach, CUT_SHARE * l1, CUT_SHARE * l2)
        for _ in range(CUT_TRIES):
            own = np.inf
            worst = np.inf
            for k in range(_CUT_SAMPLES):
                u = k / (_CUT_SAMPLES - 1.0)
                # The legs' own clearance over the rounded stretch, and the rounding's.
                if u <= 0.5:
                    f = 1.0 - 2.0 * u
                    px = path[j, 0] + f * d * (path[j - 1, 0] - path[j, 0]) / l1
                    py = path[j, 1] + f * d * (path[j - 1, 1] - path[j, 1]) / l1
                else:
                    f = 2.0 * u - 1.0
                    px = path[j, 0] + f * d * (path[j + 1, 0] - path[j, 0]) / l2
                    py = path[j, 1] + f * d * (path[j + 1, 1] - path[j, 1]) / l2
                own = min(own, clearance(px, py, ox, oy, R, walls))
                bx, by = _corner_point(path, j, d, u)
                worst = min(worst, clearance(bx, by, ox, oy, R, walls))
            if worst > 0.0 and worst >= own - CUT_SLACK:
                cuts[j] = d
                break
            d *= 0.5
    return cuts


@kernel
def point_on_route(path: FloatArray, cum: FloatArray, cuts: FloatArray, s: float) -> tuple[float, float, int]:
    """`point_on_path`, with the corners rounded by `cuts` (corner_cuts): within cuts[j] of vertex j along
    the route, the point on its rounding, at the same share of the way."""
    a, b, i = point_on_path(path, cum, s)
    for j in (i, i + 1):
        if 0 < j < path.shape[0] - 1 and cuts[j] > 0.0 and abs(s - cum[j]) < cuts[j]:
            a, b = _corner_point(path, j, cuts[j], (s - cum[j] + cuts[j]) / (2.0 * cuts[j]))
            break
    return a, b, i


@kernel
def carrot(x: float, y: float, path: FloatArray, cum: FloatArray, cuts: FloatArray, s_progress: float, lookahead: float,
           ox: FloatArray, oy: FloatArray, R: FloatArray, R2: FloatArray, beta: FloatArray, walls: FloatArray,
           s_before: float) -> tuple[float, float, float, int]:
    """The target LbCS drives at while following a route: the point `lookahead` m along the route past the
    chair's progress, or nearer (in quarters) while the straight segment to it is not clear of every
    inflated obstacle — but not back behind the last tick's target `s_before` while that is in sight.
    Moving the target smoothly along the route, round its corners (`cuts`, corner_cuts), is what blends one
    leg into the next (no jump in direction or speed at a waypoint). Returns (a, b, s of the target, its
    segment)."""
    total = cum[cum.size - 1]
    a, b, seg = path[0, 0], path[0, 1], 0
    s_target = s_progress
    for k in range(4, -2, -1):
        s_target = min(total, s_progress + lookahead * 0.25 * k) if k >= 0 else s_progress
        if k >= 0 and s_target < s_before:
            s_target = s_before  # try the last target before anything nearer
        a, b, seg = point_on_route(path, cum, cuts, s_target)
        _, _, _, w, sight = evaluate(a, b, 0.0, 0.0, 0.0, ox, oy, R, R2, beta, walls, x, y, 0.0)
        if sight > 0.0 and w > 0.0:
            break
    return a, b, s_target, seg


@kernel
def _grow(buffer: FloatArray) -> FloatArray:
    bigger = np.empty((buffer.shape[0] * 2, buffer.shape[1]))
    bigger[: buffer.shape[0]] = buffer
    return bigger


# Comfort statistics `run` returns (and `run_batch` appends): ticks where shaping could not keep every
# comfort limit, the largest linear acceleration m/s², |jerk| m/s³, |yaw rate| rad/s and |yaw
# acceleration| rad/s² of the centre point's motion (the final stop included), driving ticks with a
# wheel turning backwards (turns in place excluded), and the largest deceleration m/s².
S_UNMET, S_ACCEL, S_JERK, S_YAW, S_YAW_ACC, S_BACKWARDS, S_DECEL = 0, 1, 2, 3, 4, 5, 6
N_STATS = 7

# A turn in place before the first move ends within this of the LbCS direction, rad.
ALIGNED = 0.035


@kernel
def _note_motion(stats: FloatArray, motion: FloatArray, previous_accel: float, previous_yaw: float, dt: float) -> None:
    stats[S_ACCEL] = max(stats[S_ACCEL], motion[M_ACCEL])
    stats[S_DECEL] = max(stats[S_DECEL], -motion[M_ACCEL])
    stats[S_JERK] = max(stats[S_JERK], abs(motion[M_ACCEL] - previous_accel) / dt)
    stats[S_YAW] = max(stats[S_YAW], abs(motion[M_YAW]))
    stats[S_YAW_ACC] = max(stats[S_YAW_ACC], abs(motion[M_YAW] - previous_yaw) / dt)


@kernel
def run(x: float, y: float, theta: float, targets: FloatArray, switch_radius: float, P: FloatArray, ox: FloatArray,
        oy: FloatArray, R: FloatArray, R2: FloatArray, beta: FloatArray, walls: FloatArray, sampled: bool, dt: float,
        tolerance: float, max_time: float, stall_window: float, stall_distance: float, max_steps: int, record: bool,
        zones: FloatArray) -> RunResult:
    """Simulate from (x, y, θ) through `targets` (waypoints, the goal last) until arrival, stall, block or
    timeout.

    The Lyapunov function is built on the active target. The chair switches to the next waypoint once it
    is within `switch_radius` of the current one and the straight segment to the next is clear of every
    inflated obstacle, so motion does not stop at waypoints; L may jump at a switch and decreases
    along each leg. Arrival is within `tolerance` of the last target.

    `sampled` False: the paper's closed loop (eqs 6 + 20) by RK4 with step `dt`, refined by halving
    wherever the step's segment would cut an inflated obstacle, an RK stage would fall inside one, or
    L would rise (then grown back). True: the sampled controller of `sampled_tick` at period `dt`.
    Every recorded point has W_k > 0 for all k. At most `max_steps` steps are taken.

    With speed shaping on (P_SHAPE, sampled only), the speed follows the comfort profile with `zones`
    (route speed limits, planner.shaping; the goal's stop is added here). A route is followed by a target
    moving `carrot`-wise along it instead of switching (the waypoint index is then the target's segment,
    and L is built on each tick's target: C_LN, L at the end of the tick for that target, is ≤ C_L). A
    chair whose first LbCS command would run a wheel backwards first turns in place towards the LbCS
    direction, −∇L, which keeps dL/dt ≤ 0 (the centre point swings towards where L falls); arrival also
    needs the speed down to what one tick of deceleration stops.

    Returns (outcome, t, steps, adjusted, path_length, min_clearance, max_wheel_speed,
    max_wheel_accel, L_start, L_end, x, y, θ, waypoint, stats, trace) where `adjusted` counts refined steps
    or scaled ticks, `waypoint` is the active target's index, `stats` the comfort statistics (S_*) and
    `trace` holds one row per recorded step (empty unless `record`).
    """
    alpha = P[P_ALPHA]
    last = targets.shape[0] - 1
    shaping = sampled and P[P_SHAPE] > 0.0
    follow = shaping and last > 0
    wp = 0
    a = targets[0, 0]
    b = targets[0, 1]
    # The route as a polyline from the start, for the moving target.
    path = np.empty((targets.shape[0] + 1, 2))
    path[0, 0] = x
    path[0, 1] = y
    path[1:] = targets
    cum = np.zeros(path.shape[0])
    for i in range(1, path.shape[0]):
        cum[i] = cum[i - 1] + math.hypot(path[i, 0] - path[i - 1, 0], path[i, 1] - path[i - 1, 1])
    total = cum[cum.size - 1] if follow else math.hypot(x - targets[last, 0], y - targets[last, 1])
    all_zones = np.empty((zones.shape[0] + 1, zones.shape[1] if zones.shape[0] else 3))
    all_zones[: zones.shape[0]] = zones
    all_zones[zones.shape[0], 0] = total
    all_zones[zones.shape[0], 1] = np.inf
    all_zones[zones.shape[0], 2] = 0.0
    progress = 0.0
    s_target = 0.0
    lookahead = P[P_LOOKAHEAD]
    cuts = np.zeros(path.shape[0])
    if follow:
        cuts = corner_cuts(path, cum, lookahead, ox, oy, R, walls)
        a, b, s_target, wp = carrot(x, y, path, cum, cuts, progress, lookahead, ox, oy, R, R2, beta, walls, 0.0)
    L, f, g, _, _ = evaluate(x, y, a, b, alpha, ox, oy, R, R2, beta, walls, x, y, 0.0)
    L_start = L
    trace = np.empty((1024 if record else 1, N_COLS))
    n = 0
    if record:
        trace[0, C_T] = 0.0
        trace[0, C_X] = x
        trace[0, C_Y] = y
        trace[0, C_TH] = theta
        n = 1
    t = 0.0
    steps = 0
    adjusted = 0
    path_length = 0.0
    gap = clearance(x, y, ox, oy, R, walls)
    min_clear = gap
    max_speed = 0.0
    max_accel = 0.0
    prev_vr = np.nan
    prev_vl = np.nan
    prev_t = 0.0
    check_t = 0.0
    check_x = x
    check_y = y
    h = dt
    outcome = RUNNING
    v_right = 0.0
    v_left = 0.0
    l_dot = 0.0
    L1 = L
    previous_speed = 0.0  # the chair starts at rest
    motion = np.zeros(N_MOTION)
    saved = np.zeros(N_MOTION)
    stats = np.zeros(N_STATS)
    last_step = 0.0  # the last step's length, m
    aligning = False
    align_heading = theta
    align_direction = 1
    if shaping:
        vr0, vl0, _ = wheel_speeds(f, g, theta, P)
        aligning = min(vr0, vl0) < 0.0  # the LbCS command would run a wheel backwards: turn first
        # Turning about the axle swings the centre point η ahead of it towards where L falls; the turn
        # ends facing the target from the axle, where the centre point's descent is straight ahead (without
        # obstacles, exactly where −∇L points along the heading). That heading does not move during the
        # turn, so the turn's profile can come to rest on it; the way round is the one where L falls.
        axle_x = x - P[P_ETA] * math.cos(theta)
        axle_y = y - P[P_ETA] * math.sin(theta)
        align_heading = math.atan2(b - axle_y, a - axle_x)
        align_direction = 1 if math.cos(theta) * (-g) - math.sin(theta) * (-f) >= 0.0 else -1
    while True:
        if follow:
            progress = progress_on_path(x, y, path, cum, progress, 2.0 + lookahead, PROGRESS_RATE * last_step)
            a1, b1, s_target, seg = carrot(x, y, path, cum, cuts, progress, lookahead, ox, oy, R, R2, beta,
                                           walls, s_target)
            if a1 != a or b1 != b:
                a, b = a1, b1
                L, f, g, _, _ = evaluate(x, y, a, b, alpha, ox, oy, R, R2, beta, walls, x, y, 0.0)
            if seg != wp:
                wp = seg
                check_t = t
                check_x = x
                check_y = y
        else:
            # Only near the active waypoint is there anything to decide (checked here: it is the hot path).
            switched = wp
            if wp < last and math.hypot(x - a, y - b) <= switch_radius:
                switched = next_waypoint(x, y, wp, targets, switch_radius, ox, oy, R, R2, beta, walls)
            if switched != wp:
                wp = switched
                a = targets[wp, 0]
                b = targets[wp, 1]
                L, f, g, _, _ = evaluate(x, y, a, b, alpha, ox, oy, R, R2, beta, walls, x, y, 0.0)
                check_t = t
                check_x = x
                check_y = y
        if record:
            trace[n - 1, C_L] = L
            trace[n - 1, C_WP] = wp
            trace[n - 1, C_OVR] = 0.0
        to_goal = math.hypot(x - a, y - b)
        if (wp == last and to_goal <= tolerance and (not follow or s_target >= total)
                and (not shaping or can_stop(motion, dt, P))):
            outcome = ARRIVED
            break
        if t >= max_time:
            outcome = TIMEOUT
            break
        if steps >= max_steps:
            # Refined steps so short that simulated time hardly advances: bounded work all the same.
            outcome = STEP_LIMIT
            break
        if t - check_t >= stall_window:
            # No progress: the chair moved less than stall_distance (or, near the target, less than
            # half the way it had left) over a whole window. Converging chairs always do better.
            moved = math.hypot(x - check_x, y - check_y)
            if moved < min(stall_distance, 0.5 * math.hypot(check_x - a, check_y - b)):
                outcome = STALLED
                break
            check_t = t
            check_x = x
            check_y = y
        before_accel = motion[M_ACCEL]
        before_yaw = motion[M_YAW]
        turned = False
        if aligning:
            # The centre point swings on a circle of radius η towards where L falls: dL/dt ≤ 0, checked.
            error = align_heading - theta
            error = error - 2.0 * math.pi * math.floor((error + math.pi) / (2.0 * math.pi))
            aligning = abs(error) > ALIGNED or abs(motion[M_YAW]) > P[P_YAW_ACC] * dt
            if aligning:
                saved[:] = motion
                turn_scale, v_right, v_left, x1, y1, th1, length, _, _ = turn_tick(
                    x, y, theta, align_heading, dt, dt, P, ox, oy, R, R2, beta, walls, previous_speed, NO_CAPS,
                    align_direction if abs(error) > ALIGNED else 0, motion)
                L1, f1, g1, w1, _ = evaluate(x1, y1, a, b, alpha, ox, oy, R, R2, beta, walls, x1, y1, 0.0)
                xd, yd, _ = velocity(theta, v_right, v_left, P)
                l_dot = f * xd + g * yd
                if (turn_scale == 0.0 or not (L1 <= L and math.isfinite(L1)) or l_dot > 0.0
                        or (v_right == 0.0 and v_left == 0.0)):
                    motion[:] = saved  # the turn does not help (any more): drive by LbCS from here
                    aligning = False
                else:
                    previous_speed = max(abs(v_right), abs(v_left))
                    step = dt
                    turned = True
        if turned:
            pass
        elif sampled:
            (scale, ramp, v_right, v_left, l_dot, x1, y1, th1, L1, f1, g1, w1, length, _, _, met) = sampled_tick(
                x, y, theta, a, b, L, f, g, dt, dt, P, ox, oy, R, R2, beta, walls, previous_speed, NO_CAPS, motion,
                total - (to_goal + (total - s_target) if follow else to_goal), all_zones, gap)
            if scale == 0.0:
                # At the goal already, where no move lowers L: arrived, if not as gently as planned.
                at_goal = wp == last and to_goal <= tolerance and (not follow or s_target >= total)
                outcome = ARRIVED if at_goal else BLOCKED
                break
            if scale < ramp:
                adjusted += 1
            if shaping and not met:
                stats[S_UNMET] += 1
                if record:
                    trace[n - 1, C_OVR] = 1.0
            previous_speed = max(abs(v_right), abs(v_left))
            step = dt
            if shaping and min(v_right, v_left) < -1e-9 * max(abs(v_right), abs(v_left)):
                stats[S_BACKWARDS] += 1
        else:
            v_right, v_left, l_dot = wheel_speeds(f, g, theta, P)
            accepted = False
            while not accepted:
                # Classical RK4 on eq. 6 with the feedback of eq. 20; stage points must stay outside
                # every inflated obstacle, where eqs 17–18 would pull the chair inwards.
                k1x, k1y, k1t = velocity(theta, v_right, v_left, P)
                sx, sy, st = x + 0.5 * h * k1x, y + 0.5 * h * k1y, theta + 0.5 * h * k1t
                _, fs, gs, ws, _ = evaluate(sx, sy, a, b, alpha, ox, oy, R, R2, beta, walls, sx, sy, 0.0)
                vr2, vl2, _ = wheel_speeds(fs, gs, st, P)
                k2x, k2y, k2t = velocity(st, vr2, vl2, P)
                sx, sy, st = x + 0.5 * h * k2x, y + 0.5 * h * k2y, theta + 0.5 * h * k2t
                _, fs, gs, ws2, _ = evaluate(sx, sy, a, b, alpha, ox, oy, R, R2, beta, walls, sx, sy, 0.0)
                vr3, vl3, _ = wheel_speeds(fs, gs, st, P)
                k3x, k3y, k3t = velocity(st, vr3, vl3, P)
                sx, sy, st = x + h * k3x, y + h * k3y, theta + h * k3t
                _, fs, gs, ws3, _ = evaluate(sx, sy, a, b, alpha, ox, oy, R, R2, beta, walls, sx, sy, 0.0)
                vr4, vl4, _ = wheel_speeds(fs, gs, st, P)
                k4x, k4y, k4t = velocity(st, vr4, vl4, P)
                x1 = x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
                y1 = y + h / 6.0 * (k1y + 2.0 * k2y + 2.0 * k3y + k4y)
                th1 = theta + h / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)
                length = math.hypot(x1 - x, y1 - y)
                L1, f1, g1, w1, swept = evaluate(x1, y1, a, b, alpha, ox, oy, R, R2, beta, walls, x, y, 0.0)
                accepted = (min(ws, ws2, ws3) > 0.0 and w1 > 0.0 and swept > 0.0 and L1 <= L
                            and math.isfinite(L1) and math.isfinite(f1) and math.isfinite(g1)
                            and math.isfinite(th1))
                if not accepted:
                    h *= 0.5
                    if h < dt * 2.0 ** -MAX_HALVINGS:
                        break
            if not accepted:
                outcome = BLOCKED
                break
            step = h
            if h < dt:
                adjusted += 1
                h = min(dt, 2.0 * h)
        if shaping:
            _note_motion(stats, motion, before_accel, before_yaw, dt)
        # Statistics of the sample just applied (its wheel speeds) and of the state reached.
        max_speed = max(max_speed, abs(v_right), abs(v_left))
        if steps > 0:
            accel = max(abs(v_right - prev_vr), abs(v_left - prev_vl)) / (t - prev_t)
            max_accel = max(max_accel, accel)
        prev_vr = v_right
        prev_vl = v_left
        prev_t = t
        if record:
            trace[n - 1, C_VR] = v_right
            trace[n - 1, C_VL] = v_left
            trace[n - 1, C_LDOT] = l_dot
            trace[n - 1, C_LN] = L1
        t += step
        steps += 1
        path_length += length
        last_step = length
        x, y, theta = x1, y1, th1
        L, f, g = L1, f1, g1
        gap = clearance(x, y, ox, oy, R, walls)
        min_clear = min(min_clear, gap)
        if record:
            if n == trace.shape[0]:
                trace = _grow(trace)
            trace[n, C_T] = t
            trace[n, C_X] = x
            trace[n, C_Y] = y
            trace[n, C_TH] = theta
            n += 1
    # The last row carries the command the controller gives in the final state (none once arrived or
    # blocked, or at the end of any shaped run: the chair is held still).
    # The stop itself counts: from the last speed to rest in one tick. Only an arrival's is planned (the
    # profile brakes for it, and no turn is left) — unless the chair arrived where no move lowers L any
    # more, still moving: that stop, like one ended by a time limit, a stall or a block, is as it is.
    stop_planned = (outcome == ARRIVED and abs(motion[M_YAW]) <= P[P_YAW_ACC] * dt * (1.0 + 1e-9)
                    and (not shaping or can_stop(motion, dt, P)))
    if outcome in (ARRIVED, BLOCKED) or shaping:
        v_right, v_left, l_dot = 0.0, 0.0, 0.0
        if shaping:
            before_accel = motion[M_ACCEL]
            before_yaw = motion[M_YAW]
            record_motion(motion, 0.0, 0.0, 0.0, dt, P)
            if stop_planned:
                _note_motion(stats, motion, before_accel, before_yaw, dt)
            else:
                stats[S_UNMET] += 1
    else:
        v_right, v_left, l_dot = wheel_speeds(f, g, theta, P)
    if record:
        trace[n - 1, C_VR] = v_right
        trace[n - 1, C_VL] = v_left
        trace[n - 1, C_LDOT] = l_dot
        trace[n - 1, C_L] = L
        trace[n - 1, C_LN] = L
        trace[n - 1, C_WP] = wp
        trace[n - 1, C_OVR] = 0.0 if stop_planned or not shaping else 1.0
    return (outcome, t, steps, adjusted, path_length, min_clear, max_speed, max_accel, L_start, L,
            x, y, theta, wp, stats, trace[:n].copy())


@parallel_kernel
def run_batch(starts: FloatArray, goals: FloatArray, P: FloatArray, ox: FloatArray, oy: FloatArray, R: FloatArray,
              R2: FloatArray, beta: FloatArray, walls: FloatArray, sampled: bool, dt: float, tolerance: float,
              max_time: FloatArray, stall_window: float, stall_distance: float, max_steps: IntArray) -> FloatArray:
    """`run` for many initial conditions at once (no traces, no routes), in parallel over rows.

    `starts` is (N, 3) poses, `goals` (N, 2), `max_time` and `max_steps` (N,). Returns an (N, 13 + N_STATS)
    array with the columns outcome, t, steps, adjusted, path_length, min_clearance, max_wheel_speed,
    max_wheel_accel, L_start, L_end, x, y, θ, then the comfort statistics S_*.
    """
    n = starts.shape[0]
    out = np.empty((n, 13 + N_STATS))
    for i in prange(n):
        res = run(starts[i, 0], starts[i, 1], starts[i, 2], goals[i : i + 1], 0.0, P, ox, oy, R, R2, beta, walls,
                  sampled, dt, tolerance, max_time[i], stall_window, stall_distance, max_steps[i], False, NO_ZONES)
        out[i, 0] = res[0]
        out[i, 1] = res[1]
        out[i, 2] = res[2]
        out[i, 3] = res[3]
        out[i, 4] = res[4]
        out[i, 5] = res[5]
        out[i, 6] = res[6]
        out[i, 7] = res[7]
        out[i, 8] = res[8]
        out[i, 9] = res[9]
        out[i, 10] = res[10]
        out[i, 11] = res[11]
        out[i, 12] = res[12]
        for k in range(N_STATS):
            out[i, 13 + k] = res[14][k]
    return out
