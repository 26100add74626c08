"""One train over one time step: characteristics, motion and pantograph power.

The step holds every force constant over the step (zero-order hold) and moves
the train exactly under that force, so work and kinetic energy balance to
round-off within the step. Equation numbers are the paper's (MODEL.md sec. 1).
"""
import math

from kernels._jit import kernel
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


@kernel
def step_train(u, v, e, grade_sin_route, traction_scale, j, trains, dt):
    """Train j over one step at control u, speed v and pantograph voltage e.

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
        it to hold the minimum voltage). [-]
    j : int
        Train index into ``trains``.
    trains : kernels.layout.Trains
    dt : float
        Step. [s]

    Returns
    -------
    v_next [m/s], ds [m], tractive force [N], total brake force [N],
    electric brake force [N], electric brake capacity before squeezing [N],
    resistance [N], grade force [N], pantograph power P [W] (eqn 8, < 0 when
    regenerating) and dP/de [W/V].
    """
    mass_eff = trains.mass_eff_kg[j]
    resistance, _ = running_resistance(
        v, trains.davis_a_N[j], trains.davis_b_N_per_mps[j], trains.davis_c_N_per_mps2[j])
    grade_force = trains.mass_kg[j] * GRAVITY_MPS2 * grade_sin_route
    opposing = resistance + grade_force
    aux = trains.aux_power_W[j]
    max_current = trains.max_current_A[j]
    tractive = 0.0
    brake = 0.0
    electric = 0.0
    capacity = 0.0
    if u > 0.0:
        lo = trains.traction_offset[j]
        hi = trains.traction_offset[j + 1]
        f_max, _, df_max_de = voltage_scaled_force(
            v, e, trains.base_voltage_V[j], trains.traction_speed_mps, trains.traction_force_N, lo, hi)
        eta = trains.eta_motoring[j]
        tractive = u * traction_scale * f_max
        dtractive_de = u * traction_scale * df_max_de
        v_next, ds, _, _, _, dds_df = advance_motion(v, tractive - opposing, mass_eff, dt)
        power = tractive * ds / dt / eta + aux
        dpower_de = dtractive_de * (ds + tractive * dds_df) / dt / eta
        if power > max_current * e:
            # Current limit: the force whose (held) power draws exactly max_current.
            allowed = (max_current * e - aux) * eta * dt  # mechanical work over the step [J]
            if allowed <= 0.0:
                tractive = 0.0
            else:
                # tractive * ds(tractive) = allowed, ds = v dt + (F - opposing) dt^2 / 2M
                qa = 0.5 * dt * dt / mass_eff
                qb = v * dt - qa * opposing
                tractive = 2.0 * allowed / (qb + math.sqrt(qb * qb + 4.0 * qa * allowed))
            v_next, ds, _, _, _, _ = advance_motion(v, tractive - opposing, mass_eff, dt)
            power = tractive * ds / dt / eta + aux
            dpower_de = max_current
    elif u < 0.0:
        brake = -u * mass_eff * trains.max_decel_mps2[j]
        v_next, ds, _, _, _, _ = advance_motion(v, -brake - opposing, mass_eff, dt)
        lo = trains.brake_offset[j]
        hi = trains.brake_offset[j + 1]
        b_max, _, db_max_de = voltage_scaled_force(
            v, e, trains.base_voltage_V[j], trains.brake_speed_mps, trains.brake_force_N, lo, hi)
        if b_max < brake:
            capacity = b_max
            dcapacity_de = db_max_de
        else:
            capacity = brake
            dcapacity_de = 0.0
        s, ds_de = squeeze_factor(e, trains.squeeze_start_V[j], trains.squeeze_end_V[j])
        electric = s * capacity
        delectric_de = ds_de * capacity + s * dcapacity_de
        eta = trains.eta_braking[j]
        mean_speed = ds / dt
        if mean_speed > 0.0 and electric * mean_speed * eta - aux > max_current * e:
            electric = (max_current * e + aux) / (mean_speed * eta)
            delectric_de = max_current / (mean_speed * eta)
        if mean_speed <= 0.0:
            # Braking at standstill regenerates nothing.
            electric = 0.0
            delectric_de = 0.0
        power = -electric * mean_speed * eta + aux
        dpower_de = -delectric_de * mean_speed * eta
    else:
        v_next, ds, _, _, _, _ = advance_motion(v, -opposing, mass_eff, dt)
        power = aux
        dpower_de = 0.0
    return (v_next, ds, tractive, brake, electric, capacity, resistance, grade_force,
            power, dpower_de)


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
