"""One train over one time step: characteristics, motion and pantograph power.

The step holds every force but gravity constant over the step (zero-order
hold); gravity does the work M g (h(x_end) - h(x_start)) of the line's
elevation h: the motion is integrated exactly on each grade segment the step
runs over, so nothing jumps when a step's end crosses a grade break, a crest
included (docs/model.md sec. 1). Work and kinetic energy
balance to round-off within the step. Equation numbers are the paper's.

The control is a traction command a and a brake command b, both in [0, 1]
(the paper's u is a - b, Table 1). Taking them apart makes the step smooth in
each: the kink of u = 0 becomes two bounds. A step takes both at once as
given; the optimiser hands it only their net (pipeline.optimize.Problem.expand).
"""
from collections import namedtuple

import numpy as np

from kernels._jit import inline_kernel, leaf_kernel
from kernels.branching import magnitude, positive_part, zero_like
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
Motion = namedtuple("Motion", ["v_next", "ds", "rise", "line_work",
                               "dvn_dv", "dvn_df", "dvn_ds", "dds_dv", "dds_df", "dds_ds"])


@inline_kernel
def bracket(sorted_x, lo, hi, w):
    """The index a in [lo, hi - 1) with sorted_x[a] <= w < sorted_x[a + 1],
    by bisection; lo or hi - 2 at the ends (sorted_x increasing)."""
    w = w.real  # an index: the branch of a tangent run is its real run's (kernels.branching)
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
    if w.real <= knots_x[lo]:
        return knots_y[lo], 0.0
    if w.real >= knots_x[hi - 1]:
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
    if into.real <= 0.0:
        return 1.0, 0.0
    if into.real < 2.0 * smoothing:
        return 1.0 - into * into / (4.0 * smoothing * width), -into / (2.0 * smoothing * width)
    return (end - e) / width, -1.0 / width


@inline_kernel
def smooth_min(demand, cap, blend):
    """min(demand, cap) with its corner rounded over |demand - cap| < blend,
    and its partials by demand and by cap."""
    d = demand - cap
    if d.real <= -blend:
        return demand, 1.0, 0.0
    if d.real >= blend:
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
    if direction < 0.0 and a > 0 and x.real == breaks[a]:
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
def tunnel_coefficient(area, j, trains):
    """The C of the C v^2 train j meets in a tunnel of cross section ``area``
    (0 outside tunnels, or without a tunnel table) [N s^2/m^2]."""
    lo = trains.tunnel_offset[j]
    hi = trains.tunnel_offset[j + 1]
    if area <= 0.0 or hi <= lo:
        return 0.0
    c, _ = interpolate_table(area, trains.tunnel_area_m2, trains.tunnel_c_N_per_mps2, lo, hi)
    return c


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

    On each grade segment the acceleration (force - M g beta) / M_eff is
    constant, so the step is integrated exactly, segment by segment: to the
    next grade break in the time that takes, then on from there. Energy
    balances, M_eff (v_next^2 - v^2) / 2 = force ds - M g (h(x_end) - h(x)),
    and the step is continuous in v, force and x where it crosses a break,
    a crest taken at walking pace included (docs/decisions.md, "Each step
    integrated exactly over its grade segments"). A train whose kinetic
    energy runs out stops where it does; a train at rest that the force
    cannot move stays (brakes and static friction).

    Returns Motion: v_next [m/s], ds [m], rise h(x_end) - h(x) [m], the work
    done against curves and tunnels [J], and the partials of v_next and ds by
    v, force and the route position s.
    """
    mass_eff = trains.mass_eff_kg[j]
    weight = trains.mass_kg[j] * GRAVITY_MPS2
    direction = trains.direction[j]
    breaks = line.grade_breaks_m
    walk = 1 if direction > 0.0 else -1
    i = profile_index(x, breaks, direction)
    h0 = elevation(x, i, line)
    if v.real <= 0.0 and (force - weight * (direction * line.grade_sin[i] + line.curve_resistance[i])).real <= 0.0:
        zero = zero_like(v + force)
        return Motion(zero, zero, zero, zero, zero, zero, zero, zero, zero, zero)
    # Forward-mode partials by (v, force, s) of the speed u and the time
    # left r at the current point, and of the distance covered before it.
    u, u_v, u_f, u_s = v, 1.0, 0.0, 0.0
    r, r_v, r_f, r_s = dt, 0.0, 0.0, 0.0
    gone, gone_s = 0.0, 0.0   # distance to the current point; its partial by s
    a_f = 1.0 / mass_eff      # every segment's acceleration moves so with the force
    work = 0.0                # done against curves and tunnels before the current point [J]
    while True:
        # Curve and tunnel resistance held over the step like the running
        # resistance (the tunnel's C v^2 at the step's start speed), but
        # per segment, so a step across a portal or a curve's end is continuous.
        tunnel_c = tunnel_coefficient(line.tunnel_area_m2[i], j, trains)
        drag = weight * line.curve_resistance[i] + tunnel_c * v * v
        a = (force - weight * direction * line.grade_sin[i] - drag) * a_f
        a_v = -2.0 * tunnel_c * v * a_f
        length = segment_end(x, i, direction, breaks) - gone
        length_s = -1.0 - gone_s  # the first break comes nearer as s grows; later ones do not move
        stops = a.real < 0.0 and (u + a * r).real < 0.0
        reach = u * u / (-2.0 * a) if stops else u * r + 0.5 * a * r * r
        if reach.real <= length.real:
            if stops:
                d_v = u * u_v / (-a) + u * u / (2.0 * a * a) * a_v
                d_f = u * u_f / (-a) + u * u / (2.0 * a * a) * a_f
                d_s = u * u_s / (-a)
                vn, vn_v, vn_f, vn_s = 0.0, 0.0, 0.0, 0.0
            else:
                d_v = u_v * r + (u + a * r) * r_v + 0.5 * a_v * r * r
                d_f = u_f * r + (u + a * r) * r_f + 0.5 * a_f * r * r
                d_s = u_s * r + (u + a * r) * r_s
                vn = u + a * r
                vn_v = u_v + a * r_v + a_v * r
                vn_f = u_f + a_f * r + a * r_f
                vn_s = u_s + a * r_s
            ds = gone + reach
            return Motion(vn, ds, elevation(x + direction * ds, i, line) - h0, work + drag * reach,
                          vn_v, vn_f, vn_s, d_v, d_f, gone_s + d_s)
        # To the break: u_next^2 = u^2 + 2 a length, in the time 2 length / (u + u_next).
        u_next = np.sqrt(positive_part(u * u + 2.0 * a * length))
        if u_next.real <= 0.0:
            u_next = 1e-300  # a train that comes to rest just at the break (a knife edge)
        n_v = (u * u_v + length * a_v) / u_next
        n_f = (u * u_f + length * a_f) / u_next
        n_s = (u * u_s + a * length_s) / u_next
        both = u + u_next
        tau = 2.0 * length / both
        r -= tau   # and its partials: tau = 2 length / both
        r_v += 2.0 * length * (u_v + n_v) / (both * both)
        r_f += 2.0 * length * (u_f + n_f) / (both * both)
        r_s -= 2.0 * length_s / both - 2.0 * length * (u_s + n_s) / (both * both)
        u, u_v, u_f, u_s = u_next, n_v, n_f, n_s
        work += drag * length
        gone += length
        gone_s += length_s
        i += walk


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
    if tractive.real > 0.0 and (tractive * m.ds / dt / eta_m + aux).real > max_current * e.real:
        # Current limit: the force whose held power draws exactly max_current,
        # tractive * ds(tractive) = allowed work, by Newton from the level-line force.
        allowed = (max_current * e - aux) * eta_m * dt
        if allowed.real <= 0.0:
            tractive = 0.0
        else:
            opposing = brake + resistance
            qa = 0.5 * dt * dt / mass_eff
            qb = v * dt - qa * opposing
            tractive = 2.0 * allowed / (qb + np.sqrt(qb * qb + 4.0 * qa * allowed))
            for _ in range(8):
                m = advance_on_line(v, x, tractive - opposing, j, trains, line, dt)
                slope = m.ds + tractive * m.dds_df
                change = (tractive * m.ds - allowed) / slope
                tractive -= change
                if magnitude(change).real <= 1e-12 * tractive.real:
                    break
        m = advance_on_line(v, x, tractive - brake - resistance, j, trains, line, dt)
        if allowed.real <= 0.0:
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
    if ds.real <= 0.0:
        electric = 0.0  # braking at standstill regenerates nothing
    elif (regen - aux).real > max_current * e.real:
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
    grade_force = trains.mass_kg[j] * GRAVITY_MPS2 * (m.rise / ds if ds.real > 0.0 else 0.0)
    # curves and tunnels as part of the running resistance, its mean over the step
    resistance += m.line_work / ds if ds.real > 0.0 else 0.0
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
