"""One train over one time step: characteristics, motion and pantograph power.

The step holds every force but gravity constant over the step (zero-order
hold); gravity does the work M g (h(x_end) - h(x_start)) of the line's
elevation h, so the motion uses the step's mean grade and nothing jumps when a
step's end crosses a grade break (MODEL.md sec. 6). Work and kinetic energy
balance to round-off within the step. Equation numbers are the paper's.

The control is a traction command a and a brake command b, both in [0, 1]
(the paper's u is a - b, Table 1). Taking them apart makes the step smooth in
each: the kink of u = 0 becomes two bounds. A step takes both at once as
given; the optimiser hands it only their net (pipeline.optimize.Problem.expand).
"""
import math
from collections import namedtuple

from kernels._jit import inline_kernel, leaf_kernel
from kernels.layout import GRAVITY_MPS2

# What step_train returns: values, then partials of v_next, ds and P by the
# traction command a, the brake command b, v, e and the route position s.
StepResult = namedtuple("StepResult", [
    "v_next", "ds", "tractive", "brake", "electric", "capacity", "resistance", "grade_force", "power",
    "dvn_da", "dvn_db", "dvn_dv", "dvn_de", "dvn_ds",
    "dds_da", "dds_db", "dds_dv", "dds_de", "dds_ds",
    "dp_da", "dp_db", "dp_dv", "dp_de", "dp_ds",
])

# What advance_on_line returns.
Motion = namedtuple("Motion", ["v_next", "ds", "rise",
                               "dvn_dv", "dvn_df", "dvn_ds", "dds_dv", "dds_df", "dds_ds"])


@inline_kernel
def bracket(sorted_x, lo, hi, w):
    """The index a in [lo, hi - 1) with sorted_x[a] <= w < sorted_x[a + 1],
    by bisection; lo or hi - 2 at the ends (sorted_x increasing)."""
    a = lo
    b = hi - 1
    while b - a > 1:
        m = (a + b) // 2
        if sorted_x[m] <= w:
            a = m
        else:
            b = m
    return a


@inline_kernel
def interpolate_table(w, knots_x, knots_y, lo, hi):
    """Piecewise-linear table knots_*[lo:hi] at w, with its slope.

    Outside the knots the end value holds with zero slope; the model layer
    checks the knots cover every speed a run can reach.
    """
    if w <= knots_x[lo]:
        return knots_y[lo], 0.0
    if w >= knots_x[hi - 1]:
        return knots_y[hi - 1], 0.0
    a = bracket(knots_x, lo, hi, w)
    b = a + 1
    slope = (knots_y[b] - knots_y[a]) / (knots_x[b] - knots_x[a])
    return knots_y[a] + slope * (w - knots_x[a]), slope


@inline_kernel
def voltage_scaled_force(v, e, base_voltage, knots_x, knots_y, lo, hi):
    """F(v, e) = F_base(v e_base / e): corner speeds scale with voltage (Fig. 2a).

    Returns F [N], dF/dv [N s/m], dF/de [N/V].
    """
    w = v * base_voltage / e
    f, slope = interpolate_table(w, knots_x, knots_y, lo, hi)
    return f, slope * base_voltage / e, -slope * w / e


@inline_kernel
def squeeze_factor(e, start, end, smoothing):
    """Share of regenerated current kept at line voltage e (Fig. 2b), and d/de.

    The corner at ``start`` is rounded by a parabola over start +- smoothing
    (the paper's mollifier, sec. 2.4): optima sit on that corner (braking
    moderated just short of squeezing), and a kink there stalls the
    optimisers. Above ``end`` the line continues below zero on purpose: the
    circuit's Newton then sees a restoring slope where a lone regenerating
    train floats the line, and any physical solution has every regenerating
    train at or below ``end`` (a strict voltage maximum needs a source).
    """
    width = end - start
    into = e - start + smoothing
    if into <= 0.0:
        return 1.0, 0.0
    if into < 2.0 * smoothing:
        return 1.0 - into * into / (4.0 * smoothing * width), -into / (2.0 * smoothing * width)
    return (end - e) / width, -1.0 / width


@inline_kernel
def smooth_min(demand, cap, blend):
    """min(demand, cap) with its corner rounded over |demand - cap| < blend,
    and its partials by demand and by cap."""
    d = demand - cap
    if d <= -blend:
        return demand, 1.0, 0.0
    if d >= blend:
        return cap, 0.0, 1.0
    share = (d + blend) / (2.0 * blend)
    return demand - (d + blend) * (d + blend) / (4.0 * blend), 1.0 - share, share


@inline_kernel
def running_resistance(v, a, b, c):
    """Davis form R = A + B v + C v^2 [N], and dR/dv."""
    return a + v * (b + c * v), b + 2.0 * c * v


@inline_kernel
def profile_index(x, breaks, direction):
    """Segment i of a piecewise profile (breaks (P + 1,), the ends +-inf)
    that a train at x moving in ``direction`` runs on next: the value on
    [breaks[i], breaks[i + 1]) forwards, on (breaks[i], breaks[i + 1]] backwards."""
    a = bracket(breaks, 0, breaks.shape[0], x)
    if direction < 0.0 and a > 0 and x == breaks[a]:
        a -= 1
    return a


@inline_kernel
def profile_value(x, breaks, values):
    """Piecewise-constant profile at line position x (end values hold outside)."""
    return values[profile_index(x, breaks, 1.0)]


@inline_kernel
def elevation(x, i, line):
    """h(x) [m] on grade segment i (the integral of the grade profile)."""
    return line.elevation_m[i] + line.grade_sin[i] * (x - line.elevation_anchor_m[i])


@inline_kernel
def segment_end(x, i, direction, breaks):
    """Route distance from x to the end of segment i ahead (inf past the last). [m]"""
    if direction > 0.0:
        return breaks[i + 1] - x
    return x - breaks[i]


@leaf_kernel
def advance_on_line(v, x, force, j, trains, line, dt):
    """Move train j from line position x at speed v under a force held over
    the step (traction minus brake and running resistance) and gravity.

    With a = (v_next - v) / dt and ds = (v + v_next) dt / 2, energy balances:
    M_eff a ds = force ds - M g (h(x_end) - h(x)). On each grade segment ahead
    the rise is alpha + beta ds, so that is a quadratic in ds; the step is its
    smallest root past v dt / 2 (v_next >= 0). If the kinetic energy runs out
    before v dt / 2, the train stops within the step where it does. A train
    at rest that the force cannot move stays (brakes and static friction).

    Returns Motion: v_next [m/s], ds [m], rise h(x_end) - h(x) [m], and the
    partials of v_next and ds by v, force and the route position s.
    """
    mass_eff = trains.mass_eff_kg[j]
    weight = trains.mass_kg[j] * GRAVITY_MPS2
    direction = trains.direction[j]
    breaks = line.grade_breaks_m
    walk = 1 if direction > 0.0 else -1
    first = profile_index(x, breaks, direction)
    h0 = elevation(x, first, line)
    beta0 = direction * line.grade_sin[first]   # rise per metre of route ahead
    if v <= 0.0 and force - weight * beta0 <= 0.0:
        return Motion(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    half = 0.5 * v * dt
    kinetic = 0.5 * mass_eff * v * v
    c = 0.5 * dt * dt / mass_eff
    # Kinetic energy left after ds of route: E(ds) = kinetic + force ds - weight rise(ds).
    stop = False
    if v > 0.0:
        i = first
        while segment_end(x, i, direction, breaks) < half:
            i += walk
        alpha = elevation(x, i, line) - h0 if i != first else 0.0
        stop = kinetic + force * half - weight * (alpha + direction * line.grade_sin[i] * half) <= 0.0
    i = first
    start = 0.0
    while True:
        end = segment_end(x, i, direction, breaks)
        alpha = elevation(x, i, line) - h0 if i != first else 0.0
        beta = direction * line.grade_sin[i]
        if stop:
            reach = min(end, half)
            if kinetic + force * reach - weight * (alpha + beta * reach) <= 0.0:
                slope = force - weight * beta   # dE/dds < 0 where E crosses zero
                ds = (kinetic - weight * alpha) / (-slope)
                return Motion(0.0, ds, alpha + beta * ds, 0.0, 0.0, 0.0,
                              -mass_eff * v / slope, -ds / slope, weight * (beta - beta0) / slope)
        else:
            p = v * dt + c * (force - weight * beta)
            low = max(half, start)
            ds = -1.0
            if i == first:
                if low <= p <= end:   # the other root is 0
                    ds = p
            else:
                r = c * weight * alpha
                disc = p * p - 4.0 * r
                if disc >= 0.0:
                    big = 0.5 * (p + math.copysign(math.sqrt(disc), p))
                    other = r / big if big != 0.0 else 0.0
                    smaller, larger = min(big, other), max(big, other)
                    if low <= smaller <= end:
                        ds = smaller
                    elif low <= larger <= end:
                        ds = larger
            if ds >= 0.0:
                # Implicit derivatives of Q = ds^2 - p ds + c weight alpha(s) = 0.
                q_ds = 2.0 * ds - p
                if q_ds == 0.0:
                    q_ds = 1e-300
                dds_dv = dt * ds / q_ds
                dds_df = c * ds / q_ds
                dds_ds = -c * weight * (beta - beta0) / q_ds
                return Motion(2.0 * ds / dt - v, ds, alpha + beta * ds,
                              2.0 * dds_dv / dt - 1.0, 2.0 * dds_df / dt, 2.0 * dds_ds / dt,
                              dds_dv, dds_df, dds_ds)
        i += walk
        start = end


@inline_kernel
def step_train(a, b, v, e, x, traction_scale, j, trains, line, dt):
    """Train j over one step at traction command a, brake command b, speed v,
    pantograph voltage e and line position x, with the partials the
    circuit's Newton and the adjoint sweeps need.

    Parameters
    ----------
    a, b : float
        Traction and brake commands in [0, 1]; u = a - b (Table 1). [-]
    v : float
        Speed at the start of the step. [m/s]
    e : float
        Pantograph voltage over the step. [V]
    x : float
        Line position at the start of the step. [m]
    traction_scale : float
        Share of the traction demand kept (1 unless the circuit fallback cuts
        it to hold the minimum voltage); held fixed by the partials. [-]
    j : int
        Train index into ``trains``.
    trains, line : kernels.layout named tuples
    dt : float
        Step. [s]

    Returns
    -------
    StepResult: v_next [m/s], ds [m], tractive force [N], total brake force
    [N], electric brake force [N], electric brake capacity before squeezing
    [N], resistance [N], mean grade force over the step [N], pantograph power
    P [W] (eqn 8, < 0 when regenerating); then the partials of v_next, ds and
    P by (a, b, v, e, s), s the route position.
    """
    mass_eff = trains.mass_eff_kg[j]
    eta_m = trains.eta_motoring[j]
    eta_b = trains.eta_braking[j]
    aux = trains.aux_power_W[j]
    max_current = trains.max_current_A[j]
    resistance, dresistance_dv = running_resistance(
        v, trains.davis_a_N[j], trains.davis_b_N_per_mps[j], trains.davis_c_N_per_mps2[j])
    f_max, df_max_dv, df_max_de = voltage_scaled_force(
        v, e, trains.base_voltage_V[j], trains.traction_speed_mps, trains.traction_force_N,
        trains.traction_offset[j], trains.traction_offset[j + 1])
    full_brake = mass_eff * trains.max_decel_mps2[j]
    brake = b * full_brake
    tractive = a * traction_scale * f_max
    dt_da = traction_scale * f_max
    dt_dv = a * traction_scale * df_max_dv
    dt_de = a * traction_scale * df_max_de
    dt_db = 0.0
    dt_ds = 0.0
    m = advance_on_line(v, x, tractive - brake - resistance, j, trains, line, dt)
    if tractive > 0.0 and tractive * m.ds / dt / eta_m + aux > max_current * e:
        # Current limit: the force whose held power draws exactly max_current,
        # tractive * ds(tractive) = allowed work, by Newton from the level-line force.
        allowed = (max_current * e - aux) * eta_m * dt
        if allowed <= 0.0:
            tractive = 0.0
        else:
            opposing = brake + resistance
            qa = 0.5 * dt * dt / mass_eff
            qb = v * dt - qa * opposing
            tractive = 2.0 * allowed / (qb + math.sqrt(qb * qb + 4.0 * qa * allowed))
            for _ in range(8):
                m = advance_on_line(v, x, tractive - opposing, j, trains, line, dt)
                slope = m.ds + tractive * m.dds_df
                change = (tractive * m.ds - allowed) / slope
                tractive -= change
                if abs(change) <= 1e-12 * tractive:
                    break
        m = advance_on_line(v, x, tractive - brake - resistance, j, trains, line, dt)
        if allowed <= 0.0:
            dt_da = 0.0
            dt_dv = 0.0
            dt_de = 0.0
        else:
            # Implicit differentiation of tractive * ds(tractive - brake - R(v), v, s) = allowed(e).
            slope = m.ds + tractive * m.dds_df
            dt_da = 0.0
            dt_dv = -tractive * (m.dds_dv - m.dds_df * dresistance_dv) / slope
            dt_de = max_current * eta_m * dt / slope
            dt_db = tractive * m.dds_df * full_brake / slope
            dt_ds = -tractive * m.dds_ds / slope
    # d(net force)/d(a, b, v, e, s)
    dn_da = dt_da
    dn_db = dt_db - full_brake
    dn_dv = dt_dv - dresistance_dv
    dn_de = dt_de
    dn_ds = dt_ds
    ds = m.ds
    dds_da = m.dds_df * dn_da
    dds_db = m.dds_df * dn_db
    dds_dv = m.dds_dv + m.dds_df * dn_dv
    dds_de = m.dds_df * dn_de
    dds_ds = m.dds_ds + m.dds_df * dn_ds
    dvn_da = m.dvn_df * dn_da
    dvn_db = m.dvn_df * dn_db
    dvn_dv = m.dvn_dv + m.dvn_df * dn_dv
    dvn_de = m.dvn_df * dn_de
    dvn_ds = m.dvn_ds + m.dvn_df * dn_ds

    # Traction power at the pantograph, and its partials.
    motoring = tractive * ds / (dt * eta_m)
    dp_da = (dt_da * ds + tractive * dds_da) / (dt * eta_m)
    dp_db = (dt_db * ds + tractive * dds_db) / (dt * eta_m)
    dp_dv = (dt_dv * ds + tractive * dds_dv) / (dt * eta_m)
    dp_de = (dt_de * ds + tractive * dds_de) / (dt * eta_m)
    dp_ds = (dt_ds * ds + tractive * dds_ds) / (dt * eta_m)

    # Electric brake: the blended demand up to B_max, squeezed by the voltage.
    b_max, db_max_dv, db_max_de = voltage_scaled_force(
        v, e, trains.base_voltage_V[j], trains.brake_speed_mps, trains.brake_force_N,
        trains.brake_offset[j], trains.brake_offset[j + 1])
    capacity, by_demand, by_cap = smooth_min(brake, b_max, trains.electric_blend_N[j])
    dcap_db = by_demand * full_brake
    dcap_dv = by_cap * db_max_dv
    dcap_de = by_cap * db_max_de
    s, dsq_de = squeeze_factor(e, trains.squeeze_start_V[j], trains.squeeze_end_V[j],
                               trains.squeeze_smoothing_V[j])
    electric = s * capacity
    regen = electric * ds * eta_b / dt
    if ds <= 0.0:
        electric = 0.0  # braking at standstill regenerates nothing
    elif regen - aux > max_current * e:
        # Regenerated current at the limit: P = aux - (max_current e + aux).
        electric = (max_current * e + aux) * dt / (ds * eta_b)
        regen = max_current * e + aux
        dp_de -= max_current
    else:
        del_db = s * dcap_db
        del_dv = s * dcap_dv
        del_de = dsq_de * capacity + s * dcap_de
        k = eta_b / dt
        dp_da -= k * electric * dds_da
        dp_db -= k * (del_db * ds + electric * dds_db)
        dp_dv -= k * (del_dv * ds + electric * dds_dv)
        dp_de -= k * (del_de * ds + electric * dds_de)
        dp_ds -= k * electric * dds_ds
    power = motoring - regen + aux
    grade_force = trains.mass_kg[j] * GRAVITY_MPS2 * (m.rise / ds if ds > 0.0 else 0.0)
    return StepResult(m.v_next, ds, tractive, brake, electric, capacity, resistance, grade_force, power,
                      dvn_da, dvn_db, dvn_dv, dvn_de, dvn_ds,
                      dds_da, dds_db, dds_dv, dds_de, dds_ds,
                      dp_da, dp_db, dp_dv, dp_de, dp_ds)


@leaf_kernel
def step_train_call(a, b, v, e, x, traction_scale, j, trains, line, dt):
    """step_train as a real call, for kernels compiled with reference
    counting (kernels.costate): inlined into those, its many tuple reads
    cost an incref and decref each, 2-3x the adjoint's time. The circuit, a
    leaf kernel itself, inlines step_train and saves the call's ~50 ns."""
    return step_train(a, b, v, e, x, traction_scale, j, trains, line, dt)
