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
from numba import njit, prange

# Indices into the parameter vector.
# P_AMAX: comfort limit on how fast the sampled controller may speed a wheel up, rad/s² (inf: none).
# P_TURN_DECEL: yaw deceleration a turn in place brakes at as it nears its heading, rad/s².
P_ALPHA, P_CHI, P_S, P_R, P_ETA, P_VRMAX, P_VLMAX, P_AMAX, P_TURN_DECEL = 0, 1, 2, 3, 4, 5, 6, 7, 8
N_PARAMS = 9

# Run outcomes (planner.simulate turns them into Status and a reason).
ARRIVED, STALLED, BLOCKED, TIMEOUT, NONFINITE, RUNNING, STEP_LIMIT = 0, 1, 2, 3, 4, 5, 6

# Wall rows: start point, direction (end − start), 1/|direction|², inflated half-width and its square, β.
W_X1, W_Y1, W_DX, W_DY, W_INV_LEN2, W_R, W_R2, W_BETA = 0, 1, 2, 3, 4, 5, 6, 7
N_WALL_COLS = 8

# Trace columns; C_WP is the index of the waypoint being driven to (0 without a route).
C_T, C_X, C_Y, C_TH, C_VR, C_VL, C_L, C_LDOT, C_WP = 0, 1, 2, 3, 4, 5, 6, 7, 8
N_COLS = 9

# Step refinement (paper) and command scaling (sampled) give up after this many halvings.
MAX_HALVINGS = 40
MAX_SCALINGS = 12

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@njit(**_JIT)
def _closest_on_wall(x, y, walls, k):
    """P(x): the point of wall k's centre line closest to (x, y)."""
    u = ((x - walls[k, W_X1]) * walls[k, W_DX] + (y - walls[k, W_Y1]) * walls[k, W_DY]) * walls[k, W_INV_LEN2]
    u = min(1.0, max(0.0, u))
    return walls[k, W_X1] + u * walls[k, W_DX], walls[k, W_Y1] + u * walls[k, W_DY]


@njit(**_JIT)
def _point_segment_distance2(px, py, x1, y1, dx, dy):
    len2 = dx * dx + dy * dy
    u = 0.0 if len2 == 0.0 else min(1.0, max(0.0, ((px - x1) * dx + (py - y1) * dy) / len2))
    ex = px - (x1 + u * dx)
    ey = py - (y1 + u * dy)
    return ex * ex + ey * ey


@njit(**_JIT)
def _segment_segment_distance2(x0, y0, sx, sy, ax, ay, dx, dy):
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


@njit(**_JIT)
def evaluate(x, y, a, b, alpha, ox, oy, R, R2, beta, walls, x0, y0, margin):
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


@njit(**_JIT)
def clearance(x, y, ox, oy, R, walls):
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


@njit(**_JIT)
def wheel_speeds(f, g, theta, P):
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


@njit(**_JIT)
def velocity(theta, v_right, v_left, P):
    """Eq. 6: ẋ, ẏ, θ̇ of the centre point for wheel angular velocities v_R, v_L."""
    s = P[P_S]
    r = P[P_R]
    eta = P[P_ETA]
    c = math.cos(theta)
    sn = math.sin(theta)
    xd = r / s * (v_right * (s / 2.0 * c - eta * sn) + v_left * (s / 2.0 * c + eta * sn))
    yd = r / s * (v_right * (s / 2.0 * sn + eta * c) + v_left * (s / 2.0 * sn - eta * c))
    return xd, yd, r / s * (v_right - v_left)


@njit(**_JIT)
def arc(x, y, theta, v_right, v_left, duration, P):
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


@njit(**_JIT)
def _caps_clear(x, y, x1, y1, bulge, caps):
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


@njit(**_JIT)
def sampled_tick(x, y, theta, a, b, L, f, g, dt, P, ox, oy, R, R2, beta, walls, previous_speed, caps):
    """One control period of a real chair: command, comfort ramp, safety scaling, exact motion.

    The controller's wheel speeds (eq. 20) are held for `dt`. If they would speed a wheel up faster than
    P_AMAX from `previous_speed` (the larger wheel speed of the last command), both are scaled down to
    the ramp — the same arc, shorter. The command is accepted only if its arc keeps every obstacle's
    W_k > 0 along its whole length (the chord widened by the arc's bulge must clear every inflated
    obstacle), does not raise L, and keeps its distance from every other chair's committed motion
    (`caps`, see `_caps_clear`). Otherwise both wheel speeds are halved, up to MAX_SCALINGS times;
    then the chair holds still. Scaling never changes the sign of dL/dt, and never raises a speed.
    Returns (scale, ramp, v_R, v_L, dL/dt, x1, y1, θ1, L1, f1, g1, W_min1, length, bulge, cap): `scale`
    the factor applied in all (0: blocked), `ramp` the comfort part of it, `cap` the other chair that
    first refused a command (−1: none did).
    """
    v_right, v_left, l_dot = wheel_speeds(f, g, theta, P)
    wanted = max(abs(v_right), abs(v_left))
    ramp = 1.0
    if wanted > 0.0:
        ramp = min(1.0, (previous_speed + P[P_AMAX] * dt) / wanted)
    scale = ramp
    limiter = -1
    for _ in range(MAX_SCALINGS + 1):
        x1, y1, th1, length, bulge = arc(x, y, theta, scale * v_right, scale * v_left, dt, P)
        L1, f1, g1, w1, swept = evaluate(x1, y1, a, b, P[P_ALPHA], ox, oy, R, R2, beta, walls, x, y, bulge)
        finite = math.isfinite(L1) and math.isfinite(f1) and math.isfinite(g1) and math.isfinite(th1)
        if finite and swept > 0.0 and w1 > 0.0 and L1 <= L:
            cap = _caps_clear(x, y, x1, y1, bulge, caps)
            if cap < 0:
                return (scale, ramp, scale * v_right, scale * v_left, scale * l_dot,  # dL/dt is linear in scale
                        x1, y1, th1, L1, f1, g1, w1, length, bulge, limiter)
            if limiter < 0:
                limiter = cap
        scale *= 0.5
    return 0.0, ramp, 0.0, 0.0, 0.0, x, y, theta, L, f, g, 0.0, 0.0, 0.0, limiter


@njit(**_JIT)
def turn_tick(x, y, theta, heading, dt, P, ox, oy, R, R2, beta, walls, previous_speed, caps, direction):
    """One control period of a turn in place towards `heading` (wheels at ±w about the axle centre).

    `direction` +1 turns counter-clockwise, −1 clockwise, 0 the shorter way.

    The centre point, η ahead of the axle, swings on a circle of radius η; the arc is checked against
    obstacles and other chairs exactly as a driving tick's is, and halved until it is clear. w is the
    smaller of the wheel limits, the comfort ramp from `previous_speed`, what turns exactly the
    remaining angle in one period, and the yaw rate from which braking at P_TURN_DECEL stops the chair
    within the angle left, √(2 α |Δθ|). The last bounds the overshoot when a command is applied late (a
    live chair keeps its previous command until the next one arrives): near the heading the chair is
    already slow. Returns (scale, v_R, v_L, x1, y1, θ1, length, bulge,
    cap) with scale 0 when no turn keeps clearance.
    """
    remaining = heading - theta
    remaining = remaining - 2.0 * math.pi * math.floor((remaining + math.pi) / (2.0 * math.pi))
    if direction > 0 and remaining < 0.0:
        remaining += 2.0 * math.pi
    elif direction < 0 and remaining > 0.0:
        remaining -= 2.0 * math.pi
    if remaining == 0.0:
        return 1.0, 0.0, 0.0, x, y, theta, 0.0, 0.0, -1
    # ω = r (v_R − v_L) / ς = 2 r w / ς for v_R = −v_L = w.
    to_wheel = P[P_S] / (2.0 * P[P_R])  # wheel speed per yaw rate
    exact = abs(remaining) * to_wheel / dt
    braking = math.sqrt(2.0 * P[P_TURN_DECEL] * abs(remaining)) * to_wheel
    w = min(exact, braking, P[P_VRMAX], P[P_VLMAX], previous_speed + P[P_AMAX] * dt)
    if remaining < 0.0:
        w = -w
    limiter = -1
    scale = 1.0
    for _ in range(MAX_SCALINGS + 1):
        x1, y1, th1, length, bulge = arc(x, y, theta, scale * w, -scale * w, dt, P)
        _, _, _, w1, swept = evaluate(x1, y1, x1, y1, 0.0, ox, oy, R, R2, beta, walls, x, y, bulge)
        if swept > 0.0 and w1 > 0.0:
            cap = _caps_clear(x, y, x1, y1, bulge, caps)
            if cap < 0:
                return scale, scale * w, -scale * w, x1, y1, th1, length, bulge, limiter
            if limiter < 0:
                limiter = cap
        scale *= 0.5
    return 0.0, 0.0, 0.0, x, y, theta, 0.0, 0.0, limiter


@njit(**_JIT)
def next_waypoint(x, y, wp, targets, switch_radius, ox, oy, R, R2, beta, walls):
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


@njit(**_JIT)
def segment_clearance(x0, y0, x1, y1, ox, oy, r, walls_raw):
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


@njit(**_JIT)
def _grow(buffer):
    bigger = np.empty((buffer.shape[0] * 2, buffer.shape[1]))
    bigger[: buffer.shape[0]] = buffer
    return bigger


@njit(**_JIT)
def run(x, y, theta, targets, switch_radius, P, ox, oy, R, R2, beta, walls, sampled, dt, tolerance, max_time,
        stall_window, stall_distance, max_steps, record):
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

    Returns (outcome, t, steps, adjusted, path_length, min_clearance, max_wheel_speed,
    max_wheel_accel, L_start, L_end, x, y, θ, waypoint, trace) where `adjusted` counts refined steps or
    scaled ticks, `waypoint` is the active target's index and `trace` holds one row per recorded step
    (empty unless `record`).
    """
    alpha = P[P_ALPHA]
    last = targets.shape[0] - 1
    wp = 0
    a = targets[0, 0]
    b = targets[0, 1]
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
    path = 0.0
    min_clear = clearance(x, y, ox, oy, R, walls)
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
    previous_speed = 0.0  # the chair starts at rest
    while True:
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
        if wp == last and math.hypot(x - a, y - b) <= tolerance:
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
        if sampled:
            (scale, ramp, v_right, v_left, l_dot, x1, y1, th1, L1, f1, g1, w1, length, _, _) = sampled_tick(
                x, y, theta, a, b, L, f, g, dt, P, ox, oy, R, R2, beta, walls, previous_speed, NO_CAPS)
            if scale == 0.0:
                outcome = BLOCKED
                break
            if scale < ramp:
                adjusted += 1
            previous_speed = max(abs(v_right), abs(v_left))
            step = dt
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
        t += step
        steps += 1
        path += length
        x, y, theta = x1, y1, th1
        L, f, g = L1, f1, g1
        min_clear = min(min_clear, clearance(x, y, ox, oy, R, walls))
        if record:
            if n == trace.shape[0]:
                trace = _grow(trace)
            trace[n, C_T] = t
            trace[n, C_X] = x
            trace[n, C_Y] = y
            trace[n, C_TH] = theta
            n += 1
    # The last row carries the command the controller gives in the final state (none once arrived or
    # blocked: the chair is held still).
    if outcome in (ARRIVED, BLOCKED):
        v_right, v_left, l_dot = 0.0, 0.0, 0.0
    else:
        v_right, v_left, l_dot = wheel_speeds(f, g, theta, P)
    if record:
        trace[n - 1, C_VR] = v_right
        trace[n - 1, C_VL] = v_left
        trace[n - 1, C_LDOT] = l_dot
        trace[n - 1, C_L] = L
        trace[n - 1, C_WP] = wp
    return (outcome, t, steps, adjusted, path, min_clear, max_speed, max_accel, L_start, L,
            x, y, theta, wp, trace[:n].copy())


@njit(parallel=True, **_JIT)
def run_batch(starts, goals, P, ox, oy, R, R2, beta, walls, sampled, dt, tolerance, max_time,
              stall_window, stall_distance, max_steps):
    """`run` for many initial conditions at once (no traces, no routes), in parallel over rows.

    `starts` is (N, 3) poses, `goals` (N, 2), `max_time` and `max_steps` (N,). Returns an (N, 13) array
    with the columns outcome, t, steps, adjusted, path_length, min_clearance, max_wheel_speed,
    max_wheel_accel, L_start, L_end, x, y, θ.
    """
    n = starts.shape[0]
    out = np.empty((n, 13))
    for i in prange(n):
        res = run(starts[i, 0], starts[i, 1], starts[i, 2], goals[i : i + 1], 0.0, P, ox, oy, R, R2, beta, walls,
                  sampled, dt, tolerance, max_time[i], stall_window, stall_distance, max_steps[i], False)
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
    return out
