"""One train over one time step: characteristics, motion and pantograph power.

The step holds every force constant over the step (zero-order hold) and moves
the train exactly under that force, so work and kinetic energy balance to
round-off within the step. Equation numbers are the paper's (MODEL.md sec. 1).
"""
import math

from kernels._jit import inline_kernel, kernel
from kernels.layout import GRAVITY_MPS2


@kernel
def interpolate_table(w, knots_x, knots_y, lo, hi):
    """Piecewise-linear table knots_*[lo:hi] at w, with its slope.

    Outside the knots the end value holds with zero slope; the model layer
    checks the knots cover every speed a run can reach.
    """
    if w <= knots_x[lo]:
        return knots_y[lo], 0.0
    if w >= knots_x[hi - 1]:
        return knots_y[hi - 1], 0.0
    a = lo
    b = hi - 1
    while b - a > 1:
        m = (a + b) // 2
        if knots_x[m] <= w:
            a = m
        else:
            b = m
    slope = (knots_y[b] - knots_y[a]) / (knots_x[b] - knots_x[a])
    return knots_y[a] + slope * (w - knots_x[a]), slope


@kernel
def voltage_scaled_force(v, e, base_voltage, knots_x, knots_y, lo, hi):
    """F(v, e) = F_base(v e_base / e): corner speeds scale with voltage (Fig. 2a).

    Returns F [N], dF/dv [N s/m], dF/de [N/V].
    """
    w = v * base_voltage / e
    f, slope = interpolate_table(w, knots_x, knots_y, lo, hi)
    return f, slope * base_voltage / e, -slope * w / e


@kernel
def squeeze_factor(e, start, end):
    """Share of regenerated current kept at line voltage e (Fig. 2b), and d/de.

    Above ``end`` the line continues below zero on purpose: the circuit's Newton
    then sees a restoring slope where a lone regenerating train floats the
    line, and any physical solution has every regenerating train at or below
    ``end`` (a strict voltage maximum needs a source), so s >= 0 there.
    """
    if e <= start:
        return 1.0, 0.0
    width = end - start
    return (end - e) / width, -1.0 / width


@kernel
def running_resistance(v, a, b, c):
    """Davis form R = A + B v + C v^2 [N], and dR/dv."""
    return a + v * (b + c * v), b + 2.0 * c * v


@kernel
def advance_motion(v, force_net, mass_eff, dt):
    """Move a train under a net force held over the step.

    Returns v_next [m/s], distance ds [m] and their partials
    (dv_next/dv, dv_next/dF, dds/dv, dds/dF). A train at rest with no net
    forward force stays there (brakes and static friction hold it); a train
    that would reverse stops within the step at its exact stopping point.
    """
    if v <= 0.0 and force_net <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    a = force_net / mass_eff
    v_next = v + a * dt
    if v_next >= 0.0:
        return (v_next, (v + 0.5 * a * dt) * dt,
                1.0, dt / mass_eff, dt, 0.5 * dt * dt / mass_eff)
    ds = 0.5 * v * v / (-a)
    return 0.0, ds, 0.0, 0.0, v * mass_eff / (-force_net), ds / (-force_net)


@inline_kernel
def step_train(u, v, e, grade_sin_route, traction_scale, side, j, trains, dt):
    """Train j over one step at control u, speed v and pantograph voltage e,
    with the partials the circuit's Newton and the adjoint sweeps need.

    Parameters
    ----------
    u : float
        Control in [-1, 1] (Table 1). [-]
    v : float
        Speed at the start of the step. [m/s]
    e : float
        Pantograph voltage over the step. [V]
    grade_sin_route : float
        Sine of the slope along the direction of travel. [-]
    traction_scale : float
        Share of the traction demand kept (1 unless the circuit fallback cuts
        it to hold the minimum voltage); held fixed by the partials. [-]
    side : int
        At u = 0 (coasting, a kink) which one-sided partials in u to return:
        >= 0 the motoring side, < 0 the braking side. Values do not depend on it.
    j : int
        Train index into ``trains``.
    trains : kernels.layout.Trains
    dt : float
        Step. [s]

    Returns
    -------
    tuple of 18 floats:
    v_next [m/s], ds [m], tractive force [N], total brake force [N],
    electric brake force [N], electric brake capacity before squeezing [N],
    resistance [N], grade force [N], pantograph power P [W] (eqn 8, < 0 when
    regenerating); then the partials of v_next, ds and P, each by (u, v, e).
    """
    mass_eff = trains.mass_eff_kg[j]
    resistance, dresistance_dv = running_resistance(
        v, trains.davis_a_N[j], trains.davis_b_N_per_mps[j], trains.davis_c_N_per_mps2[j])
    grade_force = trains.mass_kg[j] * GRAVITY_MPS2 * grade_sin_route
    opposing = resistance + grade_force
    aux = trains.aux_power_W[j]
    max_current = trains.max_current_A[j]
    tractive = 0.0
    brake = 0.0
    electric = 0.0
    capacity = 0.0
    if u > 0.0 or (u == 0.0 and side >= 0):
        f_max, df_max_dv, df_max_de = voltage_scaled_force(
            v, e, trains.base_voltage_V[j], trains.traction_speed_mps, trains.traction_force_N,
            trains.traction_offset[j], trains.traction_offset[j + 1])
        eta = trains.eta_motoring[j]
        tractive = u * traction_scale * f_max
        df_du = traction_scale * f_max
        df_dv = u * traction_scale * df_max_dv
        df_de = u * traction_scale * df_max_de
        v_next, ds, dvn_dv0, dvn_df, dds_dv0, dds_df = advance_motion(
            v, tractive - opposing, mass_eff, dt)
        if tractive * ds / dt / eta + aux > max_current * e:
            # Current limit: the force whose held power draws exactly
            # max_current, i.e. tractive * ds(tractive) = allowed work.
            allowed = (max_current * e - aux) * eta * dt
            if allowed <= 0.0:
                tractive = 0.0
                df_du = 0.0
                df_dv = 0.0
                df_de = 0.0
            else:
                qa = 0.5 * dt * dt / mass_eff
                qb = v * dt - qa * opposing
                tractive = 2.0 * allowed / (qb + math.sqrt(qb * qb + 4.0 * qa * allowed))
            v_next, ds, dvn_dv0, dvn_df, dds_dv0, dds_df = advance_motion(
                v, tractive - opposing, mass_eff, dt)
            if allowed > 0.0:
                # Implicit differentiation of tractive * ds(tractive, v) = allowed(e).
                slope = ds + tractive * dds_df
                df_du = 0.0
                df_dv = -tractive * (dds_dv0 - dds_df * dresistance_dv) / slope
                df_de = max_current * eta * dt / slope
        dnet_du = df_du
        dnet_dv = df_dv - dresistance_dv
        dnet_de = df_de
        dvn_du = dvn_df * dnet_du
        dvn_dv = dvn_dv0 + dvn_df * dnet_dv
        dvn_de = dvn_df * dnet_de
        dds_du = dds_df * dnet_du
        dds_dv = dds_dv0 + dds_df * dnet_dv
        dds_de = dds_df * dnet_de
        power = tractive * ds / dt / eta + aux
        dp_du = (df_du * ds + tractive * dds_du) / (dt * eta)
        dp_dv = (df_dv * ds + tractive * dds_dv) / (dt * eta)
        dp_de = (df_de * ds + tractive * dds_de) / (dt * eta)
    else:
        full_brake = mass_eff * trains.max_decel_mps2[j]
        brake = -u * full_brake
        v_next, ds, dvn_dv0, dvn_df, dds_dv0, dds_df = advance_motion(
            v, -brake - opposing, mass_eff, dt)
        # net = -brake - opposing: d(net)/du = full_brake, d(net)/dv = -R'(v)
        dvn_du = dvn_df * full_brake
        dvn_dv = dvn_dv0 - dvn_df * dresistance_dv
        dvn_de = 0.0
        dds_du = dds_df * full_brake
        dds_dv = dds_dv0 - dds_df * dresistance_dv
        dds_de = 0.0
        b_max, db_max_dv, db_max_de = voltage_scaled_force(
            v, e, trains.base_voltage_V[j], trains.brake_speed_mps, trains.brake_force_N,
            trains.brake_offset[j], trains.brake_offset[j + 1])
        if b_max < brake:
            capacity = b_max
            dcap_du = 0.0
            dcap_dv = db_max_dv
            dcap_de = db_max_de
        else:
            capacity = brake
            dcap_du = -full_brake
            dcap_dv = 0.0
            dcap_de = 0.0
        s, dsq_de = squeeze_factor(e, trains.squeeze_start_V[j], trains.squeeze_end_V[j])
        electric = s * capacity
        eta = trains.eta_braking[j]
        if ds <= 0.0:
            # Braking at standstill regenerates nothing.
            electric = 0.0
            power = aux
            dp_du = 0.0
            dp_dv = 0.0
            dp_de = 0.0
        elif electric * ds / dt * eta - aux > max_current * e:
            # Regenerated current at the limit: P = aux - (max_current e + aux).
            electric = (max_current * e + aux) * dt / (ds * eta)
            power = -max_current * e
            dp_du = 0.0
            dp_dv = 0.0
            dp_de = -max_current
        else:
            del_du = s * dcap_du
            del_dv = s * dcap_dv
            del_de = dsq_de * capacity + s * dcap_de
            power = -electric * ds / dt * eta + aux
            dp_du = -(del_du * ds + electric * dds_du) * eta / dt
            dp_dv = -(del_dv * ds + electric * dds_dv) * eta / dt
            dp_de = -(del_de * ds + electric * dds_de) * eta / dt
    return (v_next, ds, tractive, brake, electric, capacity, resistance, grade_force, power,
            dvn_du, dvn_dv, dvn_de, dds_du, dds_dv, dds_de, dp_du, dp_dv, dp_de)


# Indices into step_train's result, for the callers that pick single values.
STEP_POWER = 8
STEP_DPOWER_DE = 17


@kernel
def profile_value(x, breaks, values):
    """Piecewise-constant profile at line position x (end values hold outside)."""
    n = values.shape[0]
    if x < breaks[1] or n == 1:
        return values[0]
    if x >= breaks[n - 1]:
        return values[n - 1]
    a = 1
    b = n - 1
    while b - a > 1:
        m = (a + b) // 2
        if breaks[m] <= x:
            a = m
        else:
            b = m
    return values[a]
