"""Backward sweeps: the exact discrete adjoint (Algorithm I) and the paper's
per-train costates with the circuit multipliers neglected (Algorithm III).

Both differentiate the same discrete objective the forward sweep evaluates:

    J' = dt sum_k sum_m c_m(I_m,k) I_m,k                           (eqn 1)
       + terminal terms (kernels.layout.Terminal)                  (eqn 11)
       + speed_penalty dt sum_k mean over step k of
             max(0, v_k - v_max(x))^2                              (eqn 7)
       + sum_s eta_d,s C_s (SOC_s,0 - SOC_s,K)
       + sum_p (max(0, mu_p + rho_p g_p)^2 - mu_p^2) / (2 rho_p),
         g_p = sense_p (s_j(p),k(p) - d_p)

with c_m = E_m while substation m draws and, where its inverter takes
current (I < 0), the credited share of the e_m I it returns to the grid
(kernels.circuit.substation_price). The overspeed term averages over the
route the step covers, so it moves continuously when a step's end crosses a
speed-limit change. The last term prices what the run takes out of each
wayside storage (capacity C_s, state of charge SOC) as if the substations
had delivered it at the storage's discharge efficiency eta_d (and credits
what it leaves in at the same rate), so no run gains by draining a storage.
The last holds the passing points' time windows (kernels.layout.Passing):
a bound on a train's position at one step each.
The controls are the traction and brake commands (kernels.train), and each
sweep writes dJ'/da and dJ'/db. Where the simulator cut traction to hold
min_voltage_V, the exact adjoint follows the share it kept as it moves
(traction_cut_multipliers); Algorithm III's costates take it as fixed.
"""
import numpy as np

from kernels._jit import inline_kernel, kernel
from kernels.branching import lesser, positive_part
from kernels.circuit import (
    ABSENT,
    CIRCUIT_WORK_ROWS,
    RUNNING,
    first_order,
    gather_nodes,
    place_nodes,
    soc_taper,
    solve_path_network,
    standing_power,
    storage_current,
    storage_exchange,
    stored_power,
    substation_cost,
    substation_current,
    substation_price,
)
from kernels.train import profile_index, segment_end, step_train_call

# Per-train scratch of the adjoint, filled by one step_train call per step:
# the node's conductance and right-hand side for the circuit pass, then for
# each of dJ'/da, dJ'/db and the new costates of s and v the part that does
# not depend on pi, and the power partial that pi prices.
_CONDUCTANCE, _RHS = 0, 1
_GRAD_A, _DP_DA, _GRAD_B, _DP_DB, _LAM_S, _DP_DS, _LAM_V, _DP_DV = 2, 3, 4, 5, 6, 7, 8, 9
_SCRATCH = 10


@inline_kernel
def terminal_gradient(j, distance, speed, trains, terminal):
    """d(terminal terms)/d(s, v) of train j at its arrival state."""
    gap = distance - trains.route_length_m[j]
    return (terminal.position_multiplier_J_per_m[j] + terminal.position_weight_J_per_m2[j] * gap,
            terminal.speed_multiplier_J_per_mps[j] + terminal.speed_weight_J_per_mps2[j] * speed)


@inline_kernel
def line_positions(trains, distance, k, out_x):
    """Line positions of the trains at step k of distance (N, K + 1). [m]"""
    for j in range(distance.shape[0]):
        out_x[j] = trains.origin_m[j] + trains.direction[j] * distance[j, k]


@inline_kernel
def terminal_cost(j, distance, speed, trains, terminal):
    """The terminal terms of train j at its arrival state. [J]"""
    gap = distance - trains.route_length_m[j]
    return (terminal.position_multiplier_J_per_m[j] * gap
            + 0.5 * terminal.position_weight_J_per_m2[j] * gap * gap
            + terminal.speed_multiplier_J_per_mps[j] * speed
            + 0.5 * terminal.speed_weight_J_per_mps2[j] * speed * speed)


@inline_kernel
def passing_pull(p, distance, passing):
    """max(0, mu + rho g) of passing bound p, g = sense (s_k - d): the
    term's slope in g, so its part of J' is (pull^2 - mu^2) / (2 rho). [J/m]"""
    g = passing.sense[p] * (distance[passing.train[p], passing.step[p]] - passing.distance_m[p])
    return positive_part(passing.multiplier_J_per_m[p] + passing.weight_J_per_m2[p] * g)


@inline_kernel
def storage_end_price(s, feeding):
    """dJ/dSOC of storage s's final state of charge: the energy it holds
    valued at its discharge efficiency, as substation energy. [J]"""
    return -feeding.storage_discharge_efficiency[s] * feeding.storage_capacity_J[s]


@inline_kernel
def storage_step(s, k, feeding, traj):
    """Storage s at step k of a forward run (kernels.circuit.StorageExchange)."""
    return storage_exchange(traj.storage_voltage_V[s, k], traj.storage_soc[s, k],
                            traj.storage_charge_command[s, k], traj.storage_discharge_command[s, k], s, feeding)


@inline_kernel
def overspeed_mean(v, x, ds, direction, top_speed, line):
    """Mean of max(0, v - v_max)^2 over the route [x, x + direction ds] a
    step covers, v_max the line's limit capped at the train's ``top_speed``,
    and its partials by v, the start s and ds. [m^2/s^2]"""
    breaks = line.speed_limit_breaks_m
    limit = line.speed_limit_mps
    i = profile_index(x, breaks, direction)
    excess = positive_part(v - min(limit[i], top_speed))
    if ds.real <= 0.0:
        return excess * excess, 2.0 * excess, 0.0, 0.0
    first = excess
    walk = 1 if direction > 0.0 else -1
    integral = 0.0
    dintegral_dv = 0.0
    start = 0.0
    while True:
        end = segment_end(x, i, direction, breaks)
        excess = positive_part(v - min(limit[i], top_speed))
        length = lesser(end, ds) - start
        integral += length * excess * excess
        dintegral_dv += 2.0 * length * excess
        if end.real >= ds.real:
            break
        start = end
        i += walk
    mean = integral / ds
    return mean, dintegral_dv / ds, (excess * excess - first * first) / ds, (excess * excess - mean) / ds


# A cut step whose lowest node is this close to min_voltage_V is held by it
# (the simulator finds the share to 1e-8 V of it, kernels.integrate).
_CUT_AT_LIMIT_V = 1e-3


@inline_kernel
def traction_cut_multipliers(k, scale, trains, feeding, traj, states, order, slot, n_active, n_sub,
                             node_g, seg_r, seg_g, seg_j, scratch, pi, adjoint_branch,
                             unit, binding_pi, binding_branch):
    """Corrects pi and the adjoint branch currents of a step whose traction the
    simulator cut to the share ``scale`` that holds the lowest node at
    min_voltage_V (kernels.integrate): the share then moves with every
    command and state, so J sees them through it too.

    With w the circuit's response of that node's voltage e_b to injections
    (the KCL Jacobian solved for a unit at b), every train's traction moves
    by a_j d(scale) (so dX/dscale = (a_j / scale) dX/da_j), and the share
    holds e_b: dscale/dtheta = -(w . dh/dtheta) / (w . dh/dscale), with h
    the nodes' injections. J's total derivative is then that of the
    uncut step with pi - sigma w for pi, sigma = (dJ/dscale) / (w . dh/dscale).
    """
    n_trains = trains.mass_kg.shape[0]
    n_fixed = n_sub + n_trains
    bound = -1
    lowest = np.inf
    for p in range(n_active):
        node = order[p]
        if node < n_sub:
            continue
        e = traj.voltage_V[node - n_sub, k] if node < n_fixed else traj.storage_voltage_V[node - n_fixed, k]
        if e.real < lowest:
            lowest = e.real
            bound = p
    if bound < 0 or lowest - feeding.min_voltage_V > _CUT_AT_LIMIT_V:
        return  # a cut held by the line's collapse, not by min_voltage_V: not differentiated
    for p in range(n_active):
        unit[p] = 0.0
    unit[bound] = 1.0
    if not solve_path_network(node_g, unit, seg_r, seg_g, seg_j, binding_pi, binding_branch, True, n_active):
        return
    dj_dscale = 0.0  # dJ/dscale at fixed commands and states, the voltages following
    de_dscale = 0.0  # w . dh/dscale
    for j in range(n_trains):
        a = traj.traction_command[j, k]
        if states[j] != RUNNING or a == 0.0:
            continue
        p = slot[n_sub + j]
        e = traj.voltage_V[j, k]
        per_scale = a / scale
        dp_da = scratch[j, _DP_DA]
        dj_dscale += per_scale * (scratch[j, _GRAD_A] - pi[p] / e * dp_da)
        de_dscale -= per_scale * binding_pi[p] / e * dp_da
    if de_dscale == 0.0:
        return
    sigma = dj_dscale / de_dscale
    for p in range(n_active):
        pi[p] -= sigma * binding_pi[p]
    for p in range(n_active - 1):
        adjoint_branch[p] -= sigma * binding_branch[p]


@kernel
def sweep_adjoint(trains, feeding, line, numerics, traj, terminal, speed_penalty, passing,
                  out_grad_traction, out_grad_brake, out_grad_charge, out_grad_discharge):
    """Exact gradient of J' by every command a[j, k], b[j, k], and by every
    commanded storage's charge and discharge commands, through the circuit
    (Algorithm I).

    Backward over the steps: at each step the circuit's KCL Jacobian (the
    Newton matrix at the solution, symmetric) is solved for the multipliers
    pi with the sensitivity of the step's cost and of the next states (the
    trains' s and v, the storages' SOC) to the node voltages on the right;
    pi then prices each train's current and each storage's dependence on its
    SOC, and the line-resistance sensitivity -pi^T dF/dR moves the position
    costates. The SOC costate carries the storages' state back across steps;
    with pi it prices a commanded storage's commands: dJ'/dc = lam_soc
    dSOC_k+1/dc - pi dI/dc (-I is the storage's injection).

    Parameters
    ----------
    trains, feeding, line, numerics : kernels.layout named tuples
    traj : kernels.layout.Trajectory
        A forward run (kernels.integrate.simulate).
    terminal : kernels.layout.Terminal
    speed_penalty : float
        Weight of the overspeed term. [J / (m/s)^2 / s]
    passing : kernels.layout.Passing
        The passing points' time windows.
    out_grad_traction, out_grad_brake : (N, K) float arrays
        dJ'/da and dJ'/db; zero where a train is not running. [J]
    out_grad_charge, out_grad_discharge : (S, K) float arrays
        dJ'/d(charge command) and dJ'/d(discharge command); zero for a
        storage on its voltage thresholds. [J]

    Returns
    -------
    Number of steps whose adjoint circuit stayed singular even with every
    diode conducting (pi = 0 there).
    """
    n_trains = trains.mass_kg.shape[0]
    n_sub = feeding.substation_emf_V.shape[0]
    n_store = feeding.storage_position_m.shape[0]
    n_fixed = n_sub + n_trains  # storage nodes from here on
    n = n_fixed + n_store
    n_steps = traj.traction_command.shape[1]
    dt = numerics.dt_s
    r_line = feeding.line_resistance_ohm_per_m
    number = traj.speed_mps.dtype  # complex in a tangent run (kernels.branching)
    lam_s = np.zeros(n_trains, number)
    lam_v = np.zeros(n_trains, number)
    lam_soc = np.empty(n_store, number)  # dJ'/dSOC at the end of the step being swept
    for s in range(n_store):
        lam_soc[s] = storage_end_price(s, feeding)
    order = np.empty(n, dtype=np.int64)
    slot = np.empty(n, dtype=np.int64)  # sorted position of each node
    states = np.empty(n_trains, dtype=np.int64)
    present = np.zeros(n_trains, dtype=np.bool_)
    n_active = first_order(order, n_sub, n_trains, n_store)
    train_x = np.empty(n_trains, number)
    scratch = np.zeros((n_trains, _SCRATCH), number)
    work = np.empty((CIRCUIT_WORK_ROWS + 6, n), number)
    # Rows by index, not by unpacking: unpacked rows lose their contiguous layout.
    position, node_g, node_j, seg_r = work[0], work[1], work[2], work[3]
    seg_g, seg_j, pi, adjoint_branch, branch = work[4], work[5], work[6], work[7], work[8]
    brake_pi, brake_branch = work[9], work[10]
    unit, binding_pi, binding_branch = work[11], work[12], work[13]
    out_grad_traction[:, :] = 0.0
    out_grad_brake[:, :] = 0.0
    out_grad_charge[:, :] = 0.0
    out_grad_discharge[:, :] = 0.0
    singular_steps = 0

    for k in range(n_steps - 1, -1, -1):
        for j in range(n_trains):
            if trains.arrival_step[j] == k + 1:
                gs, gv = terminal_gradient(j, traj.distance_m[j, k + 1], traj.speed_mps[j, k + 1],
                                           trains, terminal)
                lam_s[j] += gs
                lam_v[j] += gv
        for p in range(passing.step.shape[0]):
            if passing.step[p] == k + 1:
                lam_s[passing.train[p]] += passing_pull(p, traj.distance_m, passing) * passing.sense[p]
        line_positions(trains, traj.distance_m, k, train_x)
        n_active = gather_nodes(order, n_active, k, trains, states, present, n_sub)
        place_nodes(feeding, train_x, position, order, seg_r, n_active)
        for p in range(n_active):
            slot[order[p]] = p

        # Each train's d(current)/de and the sensitivity of what follows to e.
        for j in range(n_trains):
            state = states[j]
            if state == ABSENT:
                continue  # not in the circuit, and its rows not touched (cache)
            e = traj.voltage_V[j, k]
            if state == RUNNING:
                res = step_train_call(traj.traction_command[j, k], traj.brake_command[j, k],
                                 traj.speed_mps[j, k], e, train_x[j], traj.traction_scale[k],
                                 j, trains, line, dt)
                _, os_v, os_s, os_ds = overspeed_mean(traj.speed_mps[j, k], train_x[j], res.ds,
                                                      trains.direction[j], trains.max_speed_mps[j], line)
                weight = speed_penalty * dt
                lam_ds = lam_s[j] + weight * os_ds  # what one more metre in this step costs
                scratch[j, _CONDUCTANCE] = (res.dp_de * e - res.power) / (e * e)
                scratch[j, _RHS] = lam_ds * res.dds_de + lam_v[j] * res.dvn_de
                scratch[j, _GRAD_A] = lam_ds * res.dds_da + lam_v[j] * res.dvn_da
                scratch[j, _DP_DA] = res.dp_da
                scratch[j, _GRAD_B] = lam_ds * res.dds_db + lam_v[j] * res.dvn_db
                scratch[j, _DP_DB] = res.dp_db
                scratch[j, _LAM_S] = lam_ds * res.dds_ds + lam_v[j] * res.dvn_ds + weight * os_s
                scratch[j, _DP_DS] = res.dp_ds
                scratch[j, _LAM_V] = lam_ds * res.dds_dv + lam_v[j] * res.dvn_dv + weight * os_v
                scratch[j, _DP_DV] = res.dp_dv
            else:
                scratch[j, _CONDUCTANCE] = -standing_power(state, j, trains) / (e * e)
                scratch[j, _RHS] = 0.0
        # KCL Jacobian at the solution, and dJ/de on the right-hand side. A
        # network with no conductance (diodes blocked or just at E, no train
        # exchanging current) floats: there the derivative is one-sided. More
        # consumption makes the diodes conduct, so traction is priced with
        # every diode conducting; more regeneration finds no taker and is
        # squeezed, so braking is priced at nothing.
        floating = False
        for attempt in range(2):
            force_conducting = attempt == 1
            for p in range(n_active):
                node = order[p]
                if node < n_sub:
                    if force_conducting:
                        slope = -1.0 / feeding.substation_resistance_ohm[node]
                        dcost_de = feeding.substation_emf_V[node] * slope
                    else:
                        e = traj.substation_voltage_V[node, k]
                        current, slope = substation_current(e, node, feeding)
                        _, dcost_de = substation_cost(e, current, slope, node, feeding)
                    node_g[p] = -slope
                    node_j[p] = dt * dcost_de
                elif node >= n_fixed:
                    st = node - n_fixed
                    ex = storage_step(st, k, feeding, traj)
                    node_g[p] = ex.di_de
                    node_j[p] = lam_soc[st] * dt * ex.drate_de / feeding.storage_capacity_J[st]
                else:
                    node_g[p] = scratch[node - n_sub, _CONDUCTANCE]
                    node_j[p] = scratch[node - n_sub, _RHS]
            if solve_path_network(node_g, node_j, seg_r, seg_g, seg_j, pi, adjoint_branch, True, n_active):
                break
            if force_conducting:
                singular_steps += 1
                pi[:] = 0.0
                adjoint_branch[:] = 0.0
            floating = True

        scale = traj.traction_scale[k]
        if not floating and 0.0 < scale.real < 1.0:
            traction_cut_multipliers(k, scale, trains, feeding, traj, states, order, slot, n_active, n_sub,
                                     node_g, seg_r, seg_g, seg_j, scratch, pi, adjoint_branch,
                                     unit, binding_pi, binding_branch)

        # A substation just at E carrying nothing (a network at rest) is
        # conducting for more consumption but blocked for more regeneration:
        # braking is priced with those diodes blocked, and with the inverters
        # that the rising voltage reaches first (before any train's squeezing)
        # taking it, or the storages that start charging first. (Newton
        # leaves such a node within its tolerance of E, on either side: just
        # above, the network floated, and braking is priced the same way.)
        corner = False
        for m in range(n_sub):
            gap = feeding.substation_emf_V[m] - traj.substation_voltage_V[m, k]
            if abs(gap.real) <= numerics.newton_tolerance_V:
                corner = True
        # The line the regeneration meets: at E, or lifted to that inverter's start.
        rest_voltage = 0.0
        brake_floating = floating
        if corner:
            first_inverter = min(feeding.inverter_start_V.min(), trains.squeeze_start_V.min())
            for st in range(n_store):
                charge_share = soc_taper(traj.storage_soc[st, k], st, feeding)[0]
                if feeding.storage_commanded[st] == 0.0 and charge_share.real > 0.0:
                    first_inverter = min(first_inverter, feeding.storage_charge_above_V[st])
            for p in range(n_active):
                node = order[p]
                if node >= n_fixed:
                    st = node - n_fixed
                    if (feeding.storage_commanded[st] == 0.0 and feeding.storage_charge_above_V[st] == first_inverter
                            and traj.storage_current_A[st, k] == 0.0):
                        # an idle storage's first charging ampere, at e = its threshold
                        charge = soc_taper(traj.storage_soc[st, k], st, feeding)[0]
                        node_g[p] = charge / feeding.storage_droop_ohm[st]
                        dsoc_dp = dt * feeding.storage_charge_efficiency[st] / feeding.storage_capacity_J[st]
                        node_j[p] = lam_soc[st] * dsoc_dp * first_inverter * node_g[p]
                        rest_voltage = first_inverter
                elif node < n_sub and ((feeding.substation_emf_V[node] - traj.substation_voltage_V[node, k]).real
                                       <= numerics.newton_tolerance_V):
                    node_g[p] = 0.0
                    node_j[p] = 0.0
                    if feeding.inverter_start_V[node] == first_inverter:
                        # its first ampere: substation_cost as I -> 0-, at e = start
                        node_g[p] = 1.0 / feeding.inverter_droop_ohm[node]
                        share = feeding.inverter_credit[node] * feeding.inverter_efficiency[node]
                        node_j[p] = -dt * share * first_inverter * node_g[p]
                        rest_voltage = first_inverter
            brake_floating = not solve_path_network(node_g, node_j, seg_r, seg_g, seg_j, brake_pi, brake_branch,
                                                    True, n_active)
        # Branch currents of the forward solution, by KCL from the left.
        flow = 0.0
        for p in range(n_active - 1):
            node = order[p]
            if node < n_sub:
                flow += traj.substation_current_A[node, k]
            elif node >= n_fixed:
                flow -= traj.storage_current_A[node - n_fixed, k]
            else:
                flow -= traj.current_A[node - n_sub, k]
            branch[p] = flow

        # Each storage's commands priced, then its SOC costate one step back:
        # SOC_k moves SOC_k+1 directly and through the current the taper lets it draw.
        for st in range(n_store):
            ex = storage_step(st, k, feeding, traj)
            per_rate = dt / feeding.storage_capacity_J[st]
            price = pi[slot[n_fixed + st]]
            if feeding.storage_commanded[st] != 0.0:
                out_grad_charge[st, k] = lam_soc[st] * per_rate * ex.drate_dcharge - price * ex.di_dcharge
                out_grad_discharge[st, k] = lam_soc[st] * per_rate * ex.drate_ddischarge - price * ex.di_ddischarge
            lam_soc[st] = lam_soc[st] * (1.0 + per_rate * ex.drate_dsoc) - price * ex.di_dsoc

        for j in range(n_trains):
            if states[j] == ABSENT:
                continue  # out of the circuit and not moving: its costates pass unchanged
            p = slot[n_sub + j]
            # dJ/dR of a segment is (adjoint branch) x (branch current); moving
            # the train lengthens the segment behind it and shortens the one ahead.
            dline_dx = 0.0
            if p > 0:
                dline_dx += adjoint_branch[p - 1] * branch[p - 1]
            if p < n_active - 1:
                dline_dx -= adjoint_branch[p] * branch[p]
            new_lam_s = lam_s[j] + trains.direction[j] * r_line * dline_dx
            if states[j] == RUNNING:
                price = pi[p] / traj.voltage_V[j, k]  # -pi dF/dtheta = pi dh/dtheta, h = -P / e
                row = scratch[j]
                dp_db = row[_DP_DB]
                if brake_floating:
                    brake_price = 0.0
                elif rest_voltage > 0.0:
                    # the train's regeneration as it is at the line voltage it lifts
                    dp_db = step_train_call(traj.traction_command[j, k], traj.brake_command[j, k],
                                       traj.speed_mps[j, k], rest_voltage, train_x[j], traj.traction_scale[k],
                                       j, trains, line, dt).dp_db
                    brake_price = brake_pi[p] / rest_voltage
                elif corner:
                    brake_price = brake_pi[p] / traj.voltage_V[j, k]
                else:
                    brake_price = price
                out_grad_traction[j, k] = row[_GRAD_A] - price * row[_DP_DA]
                out_grad_brake[j, k] = row[_GRAD_B] - brake_price * dp_db
                new_lam_s += row[_LAM_S] - price * row[_DP_DS]
                lam_v[j] = row[_LAM_V] - price * row[_DP_DV]
            lam_s[j] = new_lam_s
    return singular_steps


@kernel
def price_current(trains, feeding, traj, out_price):
    """The price alpha_j = sum_m c_m dI_m/di_j of each train's current at
    every step (eqns 17-18), at the diode states of the forward solution
    (c_m: E_m, or an inverter's credit per ampere while it returns).

    With the trains as current sources, alpha_j is the voltage the conducting
    substations alone would hold at train j's node: E with one conducting
    substation, a resistance-weighted mean of the E_m with several, and 0 when
    every diode blocks (extra current then costs, and earns, nothing). [V]
    A storage on its droop line counts as a source priced at what its
    energy is worth at the end (its SOC dynamics neglected, like pi).
    """
    n_trains = trains.mass_kg.shape[0]
    n_sub = feeding.substation_emf_V.shape[0]
    n_store = feeding.storage_position_m.shape[0]
    n_fixed = n_sub + n_trains
    n = n_fixed + n_store
    n_steps = traj.traction_command.shape[1]
    order = np.empty(n, dtype=np.int64)
    states = np.empty(n_trains, dtype=np.int64)
    present = np.zeros(n_trains, dtype=np.bool_)
    n_active = first_order(order, n_sub, n_trains, n_store)
    train_x = np.empty(n_trains)
    work = np.empty((CIRCUIT_WORK_ROWS, n))
    position, node_g, node_j, seg_r = work[0], work[1], work[2], work[3]
    seg_g, seg_j, voltage, branch = work[4], work[5], work[6], work[7]
    for k in range(n_steps):
        line_positions(trains, traj.distance_m, k, train_x)
        n_active = gather_nodes(order, n_active, k, trains, states, present, n_sub)
        place_nodes(feeding, train_x, position, order, seg_r, n_active)
        out_price[:, k] = 0.0
        conducting = 0
        for p in range(n_active):
            node = order[p]
            node_g[p] = 0.0
            node_j[p] = 0.0
            if node < n_sub:
                e = traj.substation_voltage_V[node, k]
                current, slope = substation_current(e, node, feeding)
                if slope < 0.0:
                    node_g[p] = -slope
                    node_j[p] = substation_price(current, e, node, feeding) * node_g[p]
                    conducting += 1
            elif node >= n_fixed:
                # A storage on its droop line: an ampere it feeds in is worth
                # what it costs at the end price, e eta_d x (1 / eta_d or eta_c).
                # (Algorithm III refuses commanded storages: pipeline.config.)
                st = node - n_fixed
                e = traj.storage_voltage_V[st, k]
                current, slope, _ = storage_current(e, traj.storage_soc[st, k], st, feeding)
                _, drate_dp = stored_power(e * current, e, st, feeding)
                if feeding.storage_commanded[st] == 0.0 and slope > 0.0:
                    node_g[p] = slope
                    node_j[p] = -storage_end_price(st, feeding) * drate_dp / feeding.storage_capacity_J[st] * e * slope
                    conducting += 1
        if conducting == 0 or not solve_path_network(node_g, node_j, seg_r, seg_g, seg_j, voltage, branch, False,
                                                     n_active):
            continue
        for p in range(n_active):
            if n_sub <= order[p] < n_fixed:
                out_price[order[p] - n_sub, k] = voltage[p]


@kernel
def integrate_train_frozen(j, a, b, voltage, price, traction_scale, trains, line, numerics,
                           terminal, speed_penalty, out_distance, out_speed):
    """Train j alone at frozen voltages, its current priced by alpha (Alg. III (b)).

    Returns U_j = dt sum_k alpha_k P_k / e_k + terminal + overspeed terms [J],
    the train's share of J' (eqn 18) seen with the circuit frozen. Writes the
    states (K + 1,) from the departure on.
    """
    dt = numerics.dt_s
    first = trains.departure_step[j]
    last = trains.arrival_step[j]
    out_distance[:first + 1] = 0.0
    out_speed[:first + 1] = 0.0
    direction = trains.direction[j]
    cost = 0.0
    for k in range(first, last):
        s = out_distance[k]
        v = out_speed[k]
        x = trains.origin_m[j] + direction * s
        res = step_train_call(a[k], b[k], v, voltage[k], x, traction_scale[k], j, trains, line, dt)
        excess2, _, _, _ = overspeed_mean(v, x, res.ds, direction, trains.max_speed_mps[j], line)
        cost += dt * price[k] * res.power / voltage[k] + speed_penalty * dt * excess2
        out_distance[k + 1] = s + res.ds
        out_speed[k + 1] = res.v_next
    return cost + terminal_cost(j, out_distance[last], out_speed[last], trains, terminal)


@kernel
def sweep_costate_frozen(j, a, b, voltage, price, traction_scale, distance, speed, trains, line,
                         numerics, terminal, speed_penalty, out_grad_traction, out_grad_brake):
    """Costates (16) of train j backward at frozen voltages, pi neglected, and
    dU_j/da, dU_j/db (Alg. III (c)-(d)). ``distance``, ``speed`` from
    integrate_train_frozen."""
    dt = numerics.dt_s
    first = trains.departure_step[j]
    last = trains.arrival_step[j]
    direction = trains.direction[j]
    out_grad_traction[:] = 0.0
    out_grad_brake[:] = 0.0
    lam_s, lam_v = terminal_gradient(j, distance[last], speed[last], trains, terminal)
    penalty = speed_penalty * dt
    for k in range(last - 1, first - 1, -1):
        v = speed[k]
        x = trains.origin_m[j] + direction * distance[k]
        weight = dt * price[k] / voltage[k]
        res = step_train_call(a[k], b[k], v, voltage[k], x, traction_scale[k], j, trains, line, dt)
        _, os_v, os_s, os_ds = overspeed_mean(v, x, res.ds, direction, trains.max_speed_mps[j], line)
        lam_ds = lam_s + penalty * os_ds
        out_grad_traction[k] = weight * res.dp_da + lam_ds * res.dds_da + lam_v * res.dvn_da
        out_grad_brake[k] = weight * res.dp_db + lam_ds * res.dds_db + lam_v * res.dvn_db
        lam_s_next = lam_s + weight * res.dp_ds + lam_ds * res.dds_ds + lam_v * res.dvn_ds + penalty * os_s
        lam_v = weight * res.dp_dv + lam_ds * res.dds_dv + lam_v * res.dvn_dv + penalty * os_v
        lam_s = lam_s_next


@kernel
def objective_value(trains, feeding, line, numerics, traj, terminal, speed_penalty, passing):
    """J' of a forward run: the quantity sweep_adjoint differentiates. [J]"""
    dt = numerics.dt_s
    total = 0.0
    for m in range(feeding.substation_emf_V.shape[0]):
        for k in range(traj.substation_current_A.shape[1]):
            current = traj.substation_current_A[m, k]
            total += dt * substation_price(current, traj.substation_voltage_V[m, k], m, feeding) * current
    for s in range(feeding.storage_position_m.shape[0]):
        total += storage_end_price(s, feeding) * (traj.storage_soc[s, -1] - traj.storage_soc[s, 0])
    for j in range(trains.mass_kg.shape[0]):
        for k in range(trains.departure_step[j], trains.arrival_step[j]):
            s = traj.distance_m[j, k]
            x = trains.origin_m[j] + trains.direction[j] * s
            excess2, _, _, _ = overspeed_mean(traj.speed_mps[j, k], x, traj.distance_m[j, k + 1] - s,
                                              trains.direction[j], trains.max_speed_mps[j], line)
            total += speed_penalty * dt * excess2
        last = trains.arrival_step[j]
        total += terminal_cost(j, traj.distance_m[j, last], traj.speed_mps[j, last], trains, terminal)
    for p in range(passing.step.shape[0]):
        pull = passing_pull(p, traj.distance_m, passing)
        mu = passing.multiplier_J_per_m[p]
        total += (pull * pull - mu * mu) / (2.0 * passing.weight_J_per_m2[p])
    return total
