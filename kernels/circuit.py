"""The DC feeding circuit at one time step (eqn 9).

One conductor along the line coordinate; nodes are the substations and the
trains, sorted by position, neighbours joined by r |dx|. Substations are a
source E behind R with a diode (never absorbs current), optionally with an
inverter that takes current above its start voltage (a droop line up to a
cap) and returns its efficiency of that power to the grid; trains are
voltage-dependent loads i = P(e) / e (sources when regenerating); wayside
storages draw or feed current by their voltage thresholds (storage_current),
raised where their control is optimised by their schedule
(storage_exchange), at the state of charge they hold at the start of the
step.

Newton linearises every node into a Norton equivalent (current J into the
node, conductance G to ground) and solves the path network exactly. The
linear solve is the tridiagonal (Thomas) elimination written in Norton form:
folding the left part of the line into one equivalent and passing it through
a segment of resistance R maps (G, J) to (G, J) / (1 + G R), which stays exact
when two nodes coincide (R = 0), as a train at a substation's station does.
"""

from collections import namedtuple

import numpy as np

from kernels._jit import inline_kernel, leaf_kernel
from kernels.branching import positive_part, zero_like
from kernels.train import step_train

CIRCUIT_OK = 0
CIRCUIT_NOT_CONVERGED = 1
CIRCUIT_SINGULAR = 2
# Newton ran out of iterations circling a solution at a substation's diode
# corner: one of its last _SETTLING_ITERATIONS full steps, taken on either
# side of the corner, below _SETTLED_V, and its trust radius so small over
# them that all of them together moved the voltages by less than that. Taken
# as settled, so that neighbouring commands stay on one branch
# (docs/decisions.md, "A nearly floating line"). The KCL check below still applies.
CIRCUIT_SETTLED = 3
_SETTLED_V = 1e-3
_SETTLING_ITERATIONS = 8
# Rows of the work array (M + N columns, by node) that hold, after a solve,
# each running train's step at the final voltage, so that the forward sweep
# moves the trains without stepping them once more.
MOTION_V_NEXT, MOTION_DS, MOTION_TRACTIVE, MOTION_BRAKE, MOTION_ELECTRIC = 9, 10, 11, 12, 13
MOTION_CAPACITY, MOTION_RESISTANCE, MOTION_GRADE, MOTION_POWER = 14, 15, 16, 17
CIRCUIT_WORK_ROWS = 18


@leaf_kernel
def sort_nodes(position, order, n):
    """Insertion sort of ``order[:n]`` by ``position``: cheap since the order
    from the last step is almost always still right."""
    for a in range(1, n):
        node = order[a]
        x = position[node]
        b = a - 1
        while b >= 0 and position[order[b]].real > x.real:
            order[b + 1] = order[b]
            b -= 1
        order[b + 1] = node


@leaf_kernel
def place_nodes(feeding, train_x, position, order, seg_r, n):
    """Node positions (substations first, then the trains at line positions
    train_x, then the storages), the n nodes in the circuit, ``order[:n]``,
    sorted by them, and the segment resistances between them."""
    n_sub = feeding.substation_emf_V.shape[0]
    n_trains = train_x.shape[0]
    for m in range(n_sub):
        position[m] = feeding.substation_position_m[m]
    for j in range(n_trains):
        position[n_sub + j] = train_x[j]
    for s in range(feeding.storage_position_m.shape[0]):
        position[n_sub + n_trains + s] = feeding.storage_position_m[s]
    sort_nodes(position, order, n)
    for p in range(n - 1):
        seg_r[p] = feeding.line_resistance_ohm_per_m * (position[order[p + 1]] - position[order[p]])


@inline_kernel
def substation_current(e, m, feeding):
    """Current substation m sends into the line at its node voltage e [A],
    and dI/de [A/V]. Below E, a source E behind R through a diode rectifier;
    at E exactly it is taken as conducting (the side where more consumption
    leaves it). Below the inverter's start voltage, nothing. From it, the
    inverter takes current (I < 0) by its droop line, (e - start) / R_droop,
    up to its current cap; at the start exactly it is taken as taking (the
    side where more regeneration leaves it): Newton's steps down from the
    squeezing band, clamped to newton_max_step_V, land there exactly (1750
    to 1650 V), and an idle inverter left the line floating."""
    emf = feeding.substation_emf_V[m]
    if e.real <= emf:
        resistance = feeding.substation_resistance_ohm[m]
        return (emf - e) / resistance, -1.0 / resistance
    start = feeding.inverter_start_V[m]
    if e.real < start:
        return 0.0, 0.0
    droop = feeding.inverter_droop_ohm[m]
    taken = (e - start) / droop
    if taken.real >= feeding.inverter_max_current_A[m]:
        return -feeding.inverter_max_current_A[m], 0.0
    return -taken, -1.0 / droop


@leaf_kernel
def first_order(order, n_sub, n_trains, n_store):
    """The node order before the first step: the fixed nodes (substations,
    then storages), in the circuit from the start, then the trains. Returns
    the number of nodes in the circuit."""
    for m in range(n_sub):
        order[m] = m
    for s in range(n_store):
        order[n_sub + s] = n_sub + n_trains + s
    for j in range(n_trains):
        order[n_sub + n_store + j] = n_sub + j
    return n_sub + n_store


@inline_kernel
def unit_ramp(share, dshare):
    """clip(share, 0, 1) and its derivative, given share's (dshare)."""
    if share.real >= 1.0:
        return 1.0, 0.0
    if share.real <= 0.0:
        return 0.0, 0.0
    return share, dshare


@inline_kernel
def soc_taper(soc, s, feeding):
    """Shares of a storage's charging and discharging current it keeps at
    state of charge soc [-], and their derivatives by soc: 1 away from the
    bounds, falling linearly to 0 over the last taper_soc before soc_max
    (charging) or soc_min (discharging). Continuous, so the current, and J',
    move continuously as the SOC reaches a bound (a cut-off would jump)."""
    width = feeding.storage_taper_soc[s]
    charge, dcharge = unit_ramp((feeding.storage_soc_max[s] - soc) / width, -1.0 / width)
    discharge, ddischarge = unit_ramp((soc - feeding.storage_soc_min[s]) / width, 1.0 / width)
    return charge, dcharge, discharge, ddischarge


@inline_kernel
def storage_current(e, soc, s, feeding):
    """Current storage s draws from the line at its node voltage e [V] and
    state of charge soc [-] (> 0 charging, < 0 discharging) [A], its dI/de
    [A/V] and dI/dsoc [A].

    The control law: above charge_above_V a droop line, (e - charge_above_V)
    / droop_ohm; below discharge_below_V, -(discharge_below_V - e) /
    droop_ohm; idle between. Each is capped at the power limit, |I| <=
    max_power_W / e, and scaled by soc_taper."""
    charge, dcharge, discharge, ddischarge = soc_taper(soc, s, feeding)
    droop = feeding.storage_droop_ohm[s]
    cap = feeding.storage_max_power_W[s] / e
    above = e - feeding.storage_charge_above_V[s]
    if above.real > 0.0:
        if (above / droop).real < cap.real:
            return charge * above / droop, charge / droop, dcharge * above / droop
        return charge * cap, -charge * cap / e, dcharge * cap
    below = feeding.storage_discharge_below_V[s] - e
    if below.real > 0.0:
        if (below / droop).real < cap.real:
            return -discharge * below / droop, discharge / droop, -ddischarge * below / droop
        return -discharge * cap, discharge * cap / e, -ddischarge * cap
    return 0.0, 0.0, 0.0


@inline_kernel
def stored_power(power, e, s, feeding):
    """Rate of change of storage s's stored energy when it draws ``power``
    from the line [W] at node voltage e, and its derivative by that power
    [-]: charge efficiency on the way in, 1 / discharge efficiency on the
    way out. At zero power the side is the one e is nearer to."""
    charging = power.real > 0.0 or (power.real == 0.0 and e.real >= feeding.storage_charge_above_V[s])
    if charging:
        return feeding.storage_charge_efficiency[s] * power, feeding.storage_charge_efficiency[s]
    return power / feeding.storage_discharge_efficiency[s], 1.0 / feeding.storage_discharge_efficiency[s]


@inline_kernel
def highest(values):
    """The largest entry. A loop, not values.max(): numpy's max compiled
    first inside a leaf kernel (no NRT) fails to type (its implementation
    takes a 0-d array), which made which test ran first decide whether the
    storage tests compiled."""
    top = values[0]
    for i in range(1, values.shape[0]):
        top = max(top, values[i])
    return top


@inline_kernel
def command_window(e, s, feeding):
    """Shares of a commanded storage's scheduled charging and discharging
    (beyond its voltage law's) its converter lets through at node voltage e
    [V], and their derivatives by e [1/V]: charging fades linearly to 0 over
    command_fade_V as the line falls to discharge_below_V, discharging as
    it rises to the highest substation EMF. So scheduled charging never
    pulls the line down to where the law discharges, and scheduled
    discharging feeds only a sagging line: above the EMFs no substation
    draws, so nothing but a train could take it. Faded there, a schedule
    cannot lift a line at rest (no taker), where the circuit would have no
    solution or J' a corner the adjoint cannot see: with the window up to
    charge_above_V, the discharge commands' gradient at a line at rest was
    1.7x what central differences gave, and L-BFGS-B stalled at the law's
    optimum."""
    fade = feeding.storage_command_fade_V[s]
    charge, dcharge = unit_ramp((e - feeding.storage_discharge_below_V[s]) / fade, 1.0 / fade)
    discharge, ddischarge = unit_ramp((highest(feeding.substation_emf_V) - e) / fade, -1.0 / fade)
    return charge, dcharge, discharge, ddischarge


# What storage_exchange returns: the current storage s draws from the line
# [A] (> 0 charging), the power through its charging and its discharging
# path [W] (e I = charging - discharging), the rate its stored energy grows
# [W], and the partials of the current and of that rate by the node voltage
# e, the state of charge and the two commands.
StorageExchange = namedtuple("StorageExchange", [
    "current", "charging", "discharging", "rate",
    "di_de", "di_dsoc", "di_dcharge", "di_ddischarge",
    "drate_de", "drate_dsoc", "drate_dcharge", "drate_ddischarge",
])


@inline_kernel
def storage_exchange(e, soc, charge_command, discharge_command, s, feeding):
    """Storage s at node voltage e [V] and state of charge soc [-] over a
    step: by its voltage law (storage_current) and, where commanded, by its
    schedule on top of it.

    A commanded storage keeps its voltage law, which regulates the line
    where the law acts (a storage on power set-points alone leaves the line
    voltage undetermined, or with two solutions, when it is the only taker
    of a regenerating train's surplus), and its schedule raises each path
    towards the tapered power limit: P_c = L_c + a w_c(e) (share_c(SOC)
    P_max - L_c), P_d = L_d + b w_d(e) (share_d(SOC) P_max - L_d), with L_c,
    L_d what the law charges or discharges, a, b the charge and discharge
    commands in [0, 1] and w_c, w_d the command window. I = (P_c - P_d) /
    e; the stored energy grows at eta_c P_c - P_d / eta_d. At a = b = 0 it
    is the voltage law exactly. Raising both paths at once only circulates
    power through both losses (as traction and brake at once do for a
    train), so an optimum uses one at a time; J' is smooth in each command."""
    eta_c = feeding.storage_charge_efficiency[s]
    eta_d = feeding.storage_discharge_efficiency[s]
    law, dlaw_de, dlaw_dsoc = storage_current(e, soc, s, feeding)
    if feeding.storage_commanded[s] == 0.0:
        power = e * law
        rate, drate_dp = stored_power(power, e, s, feeding)
        zero = zero_like(e + soc + charge_command + discharge_command)
        return StorageExchange(law, positive_part(power), positive_part(-power), rate,
                               dlaw_de, dlaw_dsoc, zero, zero,
                               drate_dp * (law + e * dlaw_de), drate_dp * e * dlaw_dsoc, zero, zero)
    # What the law charges (L_c) or discharges (L_d) [W], and their partials.
    law_c = law_d = dlaw_c_de = dlaw_d_de = dlaw_c_dsoc = dlaw_d_dsoc = 0.0
    if law.real > 0.0:
        law_c, dlaw_c_de, dlaw_c_dsoc = e * law, law + e * dlaw_de, e * dlaw_dsoc
    elif law.real < 0.0:
        law_d, dlaw_d_de, dlaw_d_dsoc = -e * law, -(law + e * dlaw_de), -e * dlaw_dsoc
    share_c, dshare_c, share_d, dshare_d = soc_taper(soc, s, feeding)
    window_c, dwindow_c, window_d, dwindow_d = command_window(e, s, feeding)
    limit = feeding.storage_max_power_W[s]
    room_c = share_c * limit - law_c  # >= 0: the law keeps within the tapered limit
    room_d = share_d * limit - law_d
    charging = law_c + charge_command * window_c * room_c
    discharging = law_d + discharge_command * window_d * room_d
    current = (charging - discharging) / e
    dcharging_de = dlaw_c_de + charge_command * (dwindow_c * room_c - window_c * dlaw_c_de)
    ddischarging_de = dlaw_d_de + discharge_command * (dwindow_d * room_d - window_d * dlaw_d_de)
    dcharging_dsoc = dlaw_c_dsoc + charge_command * window_c * (dshare_c * limit - dlaw_c_dsoc)
    ddischarging_dsoc = dlaw_d_dsoc + discharge_command * window_d * (dshare_d * limit - dlaw_d_dsoc)
    return StorageExchange(
        current, charging, discharging, eta_c * charging - discharging / eta_d,
        (dcharging_de - ddischarging_de - current) / e, (dcharging_dsoc - ddischarging_dsoc) / e,
        window_c * room_c / e, -window_d * room_d / e,
        eta_c * dcharging_de - ddischarging_de / eta_d, eta_c * dcharging_dsoc - ddischarging_dsoc / eta_d,
        eta_c * window_c * room_c, -window_d * room_d / eta_d)


@inline_kernel
def substation_price(current, e, m, feeding):
    """dJ/dI of substation m's current at fixed node voltage e [V]: its EMF
    while it draws; while its inverter takes current, the credited share of
    the e I it returns to the grid."""
    if current.real >= 0.0:
        return feeding.substation_emf_V[m]
    return feeding.inverter_credit[m] * feeding.inverter_efficiency[m] * e


@inline_kernel
def substation_cost(e, current, slope, m, feeding):
    """Substation m's term of J per second, price x I [W], and its
    derivative by the node voltage e along I(e) (slope = dI/de) [A]."""
    price = substation_price(current, e, m, feeding)
    if current.real >= 0.0:
        return price * current, price * slope
    share = feeding.inverter_credit[m] * feeding.inverter_efficiency[m]
    return price * current, share * (current + e * slope)


# A network whose whole conductance to ground is below this floats: a train
# braking at a denormal command (1e-311) gives a conductance P/e^2 that
# underflows, and j/g then overflows to an infinite voltage. 1e-12 S is a
# picoampere per volt, far below any train or source.
_FLOATING_S = 1e-12


@leaf_kernel
def solve_path_network(node_g, node_j, seg_r, seg_g, seg_j, out_voltage, out_branch, indefinite, n):
    """Solve a path network, nodes in line order.

    Node p has conductance node_g[p] to ground and a current source node_j[p]
    into it; segment p joins nodes p and p + 1 through seg_r[p] >= 0 (zero
    allowed). Writes node voltages and the branch currents from p to p + 1;
    seg_g, seg_j are work space. Returns False if a pivot is not positive
    (the linearised network is singular or past its voltage-collapse point).
    Only the first n entries of each array are used.
    """
    g_acc = node_g[0]
    j_acc = node_j[0]
    for p in range(n - 1):
        den = 1.0 + g_acc * seg_r[p]
        if den.real == 0.0 or (den.real < 0.0 and not indefinite):
            return False
        seg_g[p] = g_acc / den
        seg_j[p] = j_acc / den
        g_acc = seg_g[p] + node_g[p + 1]
        j_acc = seg_j[p] + node_j[p + 1]
    if abs(g_acc.real) <= _FLOATING_S or (g_acc.real < 0.0 and not indefinite):
        return False
    out_voltage[n - 1] = j_acc / g_acc
    for p in range(n - 2, -1, -1):
        out_branch[p] = seg_j[p] - seg_g[p] * out_voltage[p + 1]
        out_voltage[p] = out_voltage[p + 1] + seg_r[p] * out_branch[p]
    return True


_KCL_TOLERANCE = 1e-6  # share of the largest branch current a solution may leave unbalanced

# A train's state at a step: out of the circuit, standing in it (before its
# run, at a stop, after it: drawing its auxiliary load), or running.
ABSENT = 0
STANDING = 1
RUNNING = 2


@inline_kernel
def train_state(j, k, trains):
    """ABSENT, STANDING or RUNNING: train j at step k."""
    if trains.departure_step[j] <= k < trains.arrival_step[j]:
        return RUNNING
    if trains.present_from_step[j] <= k < trains.present_until_step[j]:
        return STANDING
    return ABSENT


@leaf_kernel
def gather_nodes(order, n_active, k, trains, state, present, n_sub):
    """Every train's state at step k into ``state``; then keep in
    ``order[:n_active]`` only the nodes in the circuit (substations,
    storages, trains not ABSENT), their order kept, and append the trains
    that came in. ``present`` (N,) says which trains were in. Returns the
    new count."""
    n_trains = state.shape[0]
    for j in range(n_trains):
        state[j] = train_state(j, k, trains)
    count = 0
    for p in range(n_active):
        node = order[p]
        if node < n_sub or node >= n_sub + n_trains or state[node - n_sub] != ABSENT:
            order[count] = node
            count += 1
    for j in range(state.shape[0]):
        now = state[j] != ABSENT
        if now and not present[j]:
            order[count] = n_sub + j
            count += 1
        present[j] = now
    return count


@inline_kernel
def standing_power(state, j, trains):
    """Power a train that is not running draws from the line [W]."""
    return trains.aux_power_W[j] if state == STANDING else 0.0


@inline_kernel
def record_motion(work, node, r):
    """Keep train step r (kernels.train.step_train) in the MOTION_* rows of its node."""
    work[MOTION_V_NEXT, node] = r.v_next
    work[MOTION_DS, node] = r.ds
    work[MOTION_TRACTIVE, node] = r.tractive
    work[MOTION_BRAKE, node] = r.brake
    work[MOTION_ELECTRIC, node] = r.electric
    work[MOTION_CAPACITY, node] = r.capacity
    work[MOTION_RESISTANCE, node] = r.resistance
    work[MOTION_GRADE, node] = r.grade_force
    work[MOTION_POWER, node] = r.power


@leaf_kernel
def solve_circuit(trains, feeding, line, numerics, step, n_active, traction_scale):
    """Node voltages of the feeding circuit at one step.

    Parameters
    ----------
    trains, feeding, line, numerics : kernels.layout named tuples
    step : kernels.layout.CircuitStep
        The step's inputs: each train's line position, commands, speed and
        state (ABSENT, STANDING drawing aux power where it stands, or
        RUNNING), each storage's state of charge and commands (read where
        it is commanded); voltage_V, in: Newton's initial guess; order, in:
        node ids sorted by position (kept between calls), the first
        n_active the nodes in the circuit (kernels.circuit.gather_nodes).
        Out: voltage_V the node voltages (substations, trains, storages),
        order re-sorted, the currents of every substation, train and
        storage, and work's MOTION_* rows each running train's step at the
        final voltage, by node.
    n_active : int
    traction_scale : float
        Share of traction demand kept. [-]

    Returns
    -------
    status : int
        CIRCUIT_OK, CIRCUIT_NOT_CONVERGED or CIRCUIT_SINGULAR.
    iterations : int
    line_loss : float
        Joule loss in the line [W], from the branch currents that KCL gives at
        the final voltages.
    """
    # Read once into locals: a leaf kernel (no reference counting) pays
    # nothing for them, and the solve below reads as before the bundle.
    train_x = step.train_x_m
    train_traction = step.train_traction
    train_brake = step.train_brake
    train_v = step.train_speed_mps
    state = step.train_state
    voltage = step.voltage_V
    order = step.order
    work = step.work
    out_substation_current = step.substation_current_A
    out_train_current = step.train_current_A
    storage_soc = step.storage_soc
    storage_charge = step.storage_charge_command
    storage_discharge = step.storage_discharge_command
    out_storage_current = step.storage_current_A
    n_sub = feeding.substation_emf_V.shape[0]
    n_fixed = n_sub + out_train_current.shape[0]  # storage nodes from here on
    n = n_active
    dt = numerics.dt_s
    position = work[0]
    node_g = work[1]
    node_j = work[2]
    seg_g = work[3]
    seg_j = work[4]
    seg_r = work[5]
    solved = work[6]
    branch_work = work[7]
    previous = work[8]
    place_nodes(feeding, train_x, position, order, seg_r, n)

    status = CIRCUIT_NOT_CONVERGED
    iterations = 0
    singular = False
    # Newton's step is scaled to a trust radius, halved whenever a step turns
    # back on the last one: across a kink (a diode switching, squeezing
    # starting, an inverter reaching its cap) plain Newton can cycle between
    # the two sides for ever. The radius grows back after a turn, but never
    # past half of what it could reach before it, or the cycle only widens
    # (a 4-step cycle through an inverter's narrow droop band did).
    trust = numerics.newton_max_step_V
    ceiling = trust
    previous_size = 0.0
    recent_smallest = np.inf  # the smallest full step of the last _SETTLING_ITERATIONS
    window_ceiling = 0.0  # the largest trust ceiling of that window
    motion_fresh = False
    for it in range(numerics.newton_max_iterations):
        iterations = it + 1
        # A network with no conductance at all (diodes blocked, no train
        # current depends on voltage) floats; it then sits at the substations'
        # no-load voltage, so retry with every diode conducting.
        for attempt in range(2):
            force_conducting = attempt == 1
            for p in range(n):
                node = order[p]
                if force_conducting and node >= n_sub:
                    continue  # trains and storages as in the first attempt: only the diodes change
                e = voltage[node]
                if node < n_sub:
                    if force_conducting:
                        node_g[p] = 1.0 / feeding.substation_resistance_ohm[node]
                        node_j[p] = feeding.substation_emf_V[node] * node_g[p]
                    else:
                        current, slope = substation_current(e, node, feeding)
                        node_g[p] = -slope
                        node_j[p] = current - slope * e
                elif node >= n_fixed:
                    s = node - n_fixed
                    ex = storage_exchange(e, storage_soc[s], storage_charge[s], storage_discharge[s], s, feeding)
                    node_g[p] = ex.di_de
                    node_j[p] = ex.di_de * e - ex.current
                else:
                    j = node - n_sub
                    if state[j] == RUNNING:
                        r = step_train(train_traction[j], train_brake[j], train_v[j], e, train_x[j],
                                       traction_scale, j, trains, line, dt)
                        record_motion(work, node, r)
                        power = r.power
                        dpower_de = r.dp_de
                    else:
                        power = standing_power(state[j], j, trains)
                        dpower_de = 0.0
                    # It injects -P/e into its node.
                    node_g[p] = (dpower_de * e - power) / (e * e)
                    node_j[p] = -power / e + node_g[p] * e
            singular = not solve_path_network(node_g, node_j, seg_r, seg_g, seg_j,
                                              solved, branch_work, False, n)
            if not singular:
                break
        if singular:
            status = CIRCUIT_SINGULAR
            break
        largest = 0.0
        turn = 0.0
        total = 0.0
        tangent_moves = False  # a complex run's tangent still changing (never, for real numbers)
        for p in range(n):
            change = solved[p] - voltage[order[p]]
            largest = max(largest, abs(change.real))
            tangent_moves |= change.imag != 0.0
            turn += change * previous[p]
            total += change
        if not total - total == 0.0:
            # An overflowed solve (inf or nan in it): stop at the last finite
            # iterate rather than step into it, or the trains integrate nan.
            singular = True
            status = CIRCUIT_SINGULAR
            break
        if largest <= numerics.newton_tolerance_V:
            # Converged: the voltages stay where every train's step was just
            # taken (within the tolerance of the root), so the MOTION_* rows
            # hold that step and the trains need not be stepped again.
            status = CIRCUIT_OK
            motion_fresh = True
            if tangent_moves:
                # The voltages' real part has converged, not their tangent,
                # which a warm start leaves at the last step's: one more
                # Newton step solves it at the converged point (kernels.branching).
                for p in range(n):
                    voltage[order[p]] = solved[p]
                motion_fresh = False
            break
        if it >= numerics.newton_max_iterations - _SETTLING_ITERATIONS:
            # The ceiling only falls, so its value at the window's first
            # iteration (the largest) bounds every step of the window.
            window_ceiling = max(window_ceiling, ceiling)
            recent_smallest = min(recent_smallest, largest)
        if it > 0 and turn.real < 0.0:
            trust = 0.5 * previous_size
            ceiling *= 0.5
        else:
            trust = min(ceiling, 2.0 * trust)
        scale = min(1.0, trust / largest)
        for p in range(n):
            node = order[p]
            previous[p] = scale * (solved[p] - voltage[node])
            voltage[node] += previous[p]
        previous_size = scale * largest

    if status == CIRCUIT_NOT_CONVERGED and recent_smallest <= _SETTLED_V \
            and _SETTLING_ITERATIONS * window_ceiling <= _SETTLED_V:
        status = CIRCUIT_SETTLED

    # Currents at the final voltages; branch currents from KCL, left to right.
    line_loss = 0.0
    branch = 0.0
    largest_current = 0.0
    for j in range(out_train_current.shape[0]):
        out_train_current[j] = 0.0  # trains out of the circuit draw nothing
    for p in range(n):
        node = order[p]
        e = voltage[node]
        if node < n_sub:
            current, _ = substation_current(e, node, feeding)
            out_substation_current[node] = current
            branch += current
        elif node >= n_fixed:
            s = node - n_fixed
            drawn = storage_exchange(e, storage_soc[s], storage_charge[s], storage_discharge[s], s,
                                     feeding).current
            out_storage_current[s] = drawn
            branch -= drawn
        else:
            j = node - n_sub
            if state[j] == RUNNING:
                if not motion_fresh:
                    r = step_train(train_traction[j], train_brake[j], train_v[j], e, train_x[j], traction_scale,
                                   j, trains, line, dt)
                    record_motion(work, node, r)
                power = work[MOTION_POWER, node]
            else:
                power = standing_power(state[j], j, trains)
            out_train_current[j] = power / e
            branch -= power / e
        if p < n - 1:
            line_loss += seg_r[p] * branch * branch
        largest_current = max(largest_current, abs(branch.real))
    # What is left over past the last node is a KCL error. An answer of the
    # forced-conducting network can have one: a substation "absorbing" what a
    # regenerating train sends while its diode blocks (e > E).
    if status != CIRCUIT_SINGULAR and abs(branch.real) > _KCL_TOLERANCE * (1.0 + largest_current):
        status = CIRCUIT_NOT_CONVERGED
    return status, iterations, line_loss
