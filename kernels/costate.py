"""Backward sweeps: the exact discrete adjoint (Algorithm I) and the paper's
per-train costates with the circuit multipliers neglected (Algorithm III).

Both differentiate the same discrete objective the forward sweep evaluates:

    J' = dt sum_k sum_m E_m I_m,k                                  (eqn 1)
       + terminal terms (kernels.layout.Terminal)                  (eqn 11)
       + speed_penalty dt sum_k max(0, v_k - v_max(x_k))^2         (eqn 7)

Controls enter at u = 0 with a kink (traction on one side, braking on the
other), so each sweep writes the derivative from above (``out_grad_plus``)
and from below (``out_grad_minus``); they differ only where u = 0.
"""
import numpy as np

from kernels._jit import inline_kernel, kernel
from kernels.circuit import CIRCUIT_WORK_ROWS, place_nodes, solve_path_network
from kernels.train import STEP_DPOWER_DE, STEP_POWER, profile_value, step_train

# step_train result indices of the partials used here.
_DVN_DU, _DVN_DV, _DVN_DE = 9, 10, 11
_DDS_DU, _DDS_DV, _DDS_DE = 12, 13, 14
_DP_DU, _DP_DV = 15, 16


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
def overspeed(j, distance, speed, trains, line):
    """v - v_max(x) where positive, else 0. [m/s]"""
    x = trains.origin_m[j] + trains.direction[j] * distance
    excess = speed - profile_value(x, line.speed_limit_breaks_m, line.speed_limit_mps)
    return excess if excess > 0.0 else 0.0


@inline_kernel
def grade_along_route(j, distance, trains, line):
    x = trains.origin_m[j] + trains.direction[j] * distance
    return trains.direction[j] * profile_value(x, line.grade_breaks_m, line.grade_sin)


@kernel
def sweep_adjoint(trains, feeding, line, numerics, traj, terminal, speed_penalty,
                  out_grad_plus, out_grad_minus):
    """Exact gradient of J' by every u[j, k], through the circuit (Algorithm I).

    Backward over the steps: at each step the circuit's KCL Jacobian (the
    Newton matrix at the solution, symmetric) is solved for the multipliers
    pi with the sensitivity of the step's cost and of the next states to the
    node voltages on the right; pi then prices each train's current, and the
    line-resistance sensitivity -pi^T dF/dR moves the position costates.

    Parameters
    ----------
    trains, feeding, line, numerics : kernels.layout named tuples
    traj : kernels.layout.Trajectory
        A forward run (kernels.integrate.simulate) with controls traj.u.
    terminal : kernels.layout.Terminal
    speed_penalty : float
        Weight of the overspeed term. [J / (m/s)^2 / s]
    out_grad_plus, out_grad_minus : (N, K) float arrays
        dJ'/du from above and below; zero where a train is not running. [J]

    Returns
    -------
    Number of steps whose adjoint circuit was singular at the diode states of
    the solution (taken from the conducting side; pi = 0 if still singular).
    """
    n_trains = trains.mass_kg.shape[0]
    n_sub = feeding.substation_emf_V.shape[0]
    n = n_trains + n_sub
    n_steps = traj.u.shape[1]
    dt = numerics.dt_s
    r_line = feeding.line_resistance_ohm_per_m
    lam_s = np.zeros(n_trains)
    lam_v = np.zeros(n_trains)
    order = np.arange(n)
    slot = np.empty(n, dtype=np.int64)  # sorted position of each node
    train_x = np.empty(n_trains)
    work = np.empty((CIRCUIT_WORK_ROWS + 1, n))
    # Rows by index, not by unpacking: unpacked rows lose their contiguous layout.
    position, node_g, node_j, seg_r = work[0], work[1], work[2], work[3]
    seg_g, seg_j, pi, adjoint_branch, branch = work[4], work[5], work[6], work[7], work[8]
    out_grad_plus[:, :] = 0.0
    out_grad_minus[:, :] = 0.0
    singular_steps = 0

    for k in range(n_steps - 1, -1, -1):
        for j in range(n_trains):
            if trains.arrival_step[j] == k + 1:
                gs, gv = terminal_gradient(j, traj.distance_m[j, k + 1], traj.speed_mps[j, k + 1],
                                           trains, terminal)
                lam_s[j] += gs
                lam_v[j] += gv
        line_positions(trains, traj.distance_m, k, train_x)
        place_nodes(feeding, train_x, position, order, seg_r)
        for p in range(n):
            slot[order[p]] = p

        # KCL Jacobian at the solution, and dJ/de on the right-hand side. A
        # blocked diode whose side of the kink leaves the network singular
        # (the solution sits at E) is taken from its conducting side.
        for attempt in range(2):
            force_conducting = attempt == 1
            for p in range(n):
                node = order[p]
                if node < n_sub:
                    emf = feeding.substation_emf_V[node]
                    resistance = feeding.substation_resistance_ohm[node]
                    if force_conducting or traj.substation_voltage_V[node, k] <= emf:
                        node_g[p] = 1.0 / resistance
                        node_j[p] = -dt * emf / resistance
                    else:
                        node_g[p] = 0.0
                        node_j[p] = 0.0
                else:
                    j = node - n_sub
                    e = traj.voltage_V[j, k]
                    if trains.departure_step[j] <= k < trains.arrival_step[j]:
                        res = step_train(traj.u[j, k], traj.speed_mps[j, k], e,
                                         grade_along_route(j, traj.distance_m[j, k], trains, line),
                                         traj.traction_scale[k], 0, j, trains, dt)
                        power = res[STEP_POWER]
                        dpower_de = res[STEP_DPOWER_DE]
                        node_j[p] = lam_s[j] * res[_DDS_DE] + lam_v[j] * res[_DVN_DE]
                    else:
                        power = trains.aux_power_W[j]
                        dpower_de = 0.0
                        node_j[p] = 0.0
                    node_g[p] = (dpower_de * e - power) / (e * e)
            if solve_path_network(node_g, node_j, seg_r, seg_g, seg_j, pi, adjoint_branch, True):
                break
            singular_steps += 1
            if force_conducting:
                pi[:] = 0.0
                adjoint_branch[:] = 0.0

        # Branch currents of the forward solution, by KCL from the left.
        flow = 0.0
        for p in range(n - 1):
            node = order[p]
            if node < n_sub:
                current = (feeding.substation_emf_V[node] - traj.substation_voltage_V[node, k]) \
                    / feeding.substation_resistance_ohm[node]
                flow += current if current > 0.0 else 0.0
            else:
                flow -= traj.current_A[node - n_sub, k]
            branch[p] = flow

        for j in range(n_trains):
            p = slot[n_sub + j]
            # dJ/dR of a segment is (adjoint branch) x (branch current); moving
            # the train lengthens the segment behind it and shortens the one ahead.
            dline_dx = 0.0
            if p > 0:
                dline_dx += adjoint_branch[p - 1] * branch[p - 1]
            if p < n - 1:
                dline_dx -= adjoint_branch[p] * branch[p]
            new_lam_s = lam_s[j] + trains.direction[j] * r_line * dline_dx
            if trains.departure_step[j] <= k < trains.arrival_step[j]:
                u = traj.u[j, k]
                v = traj.speed_mps[j, k]
                e = traj.voltage_V[j, k]
                grade = grade_along_route(j, traj.distance_m[j, k], trains, line)
                price = pi[p] / e  # -pi dF/dtheta = pi dh/dtheta, h = -P / e
                res = step_train(u, v, e, grade, traj.traction_scale[k], 1, j, trains, dt)
                out_grad_plus[j, k] = lam_s[j] * res[_DDS_DU] + lam_v[j] * res[_DVN_DU] - price * res[_DP_DU]
                if u == 0.0:
                    low = step_train(u, v, e, grade, traj.traction_scale[k], -1, j, trains, dt)
                    out_grad_minus[j, k] = (lam_s[j] * low[_DDS_DU] + lam_v[j] * low[_DVN_DU]
                                            - price * low[_DP_DU])
                else:
                    out_grad_minus[j, k] = out_grad_plus[j, k]
                lam_v[j] = (lam_v[j] * res[_DVN_DV] + lam_s[j] * res[_DDS_DV] - price * res[_DP_DV]
                            + 2.0 * speed_penalty * dt * overspeed(j, traj.distance_m[j, k], v, trains, line))
            lam_s[j] = new_lam_s
    return singular_steps


@kernel
def price_current(trains, feeding, traj, out_price):
    """The price alpha_j = sum_m E_m dI_m/di_j of each train's current at
    every step (eqns 17-18), at the diode states of the forward solution.

    With the trains as current sources, alpha_j is the voltage the conducting
    substations alone would hold at train j's node: E with one conducting
    substation, a resistance-weighted mean of the E_m with several, and 0 when
    every diode blocks (extra current then costs, and earns, nothing). [V]
    """
    n_trains = trains.mass_kg.shape[0]
    n_sub = feeding.substation_emf_V.shape[0]
    n = n_trains + n_sub
    n_steps = traj.u.shape[1]
    order = np.arange(n)
    train_x = np.empty(n_trains)
    work = np.empty((CIRCUIT_WORK_ROWS, n))
    position, node_g, node_j, seg_r = work[0], work[1], work[2], work[3]
    seg_g, seg_j, voltage, branch = work[4], work[5], work[6], work[7]
    for k in range(n_steps):
        line_positions(trains, traj.distance_m, k, train_x)
        place_nodes(feeding, train_x, position, order, seg_r)
        conducting = 0
        for p in range(n):
            node = order[p]
            node_g[p] = 0.0
            node_j[p] = 0.0
            if node < n_sub and traj.substation_voltage_V[node, k] <= feeding.substation_emf_V[node]:
                node_g[p] = 1.0 / feeding.substation_resistance_ohm[node]
                node_j[p] = feeding.substation_emf_V[node] * node_g[p]
                conducting += 1
        if conducting == 0 or not solve_path_network(node_g, node_j, seg_r, seg_g, seg_j, voltage, branch, False):
            out_price[:, k] = 0.0
            continue
        for p in range(n):
            if order[p] >= n_sub:
                out_price[order[p] - n_sub, k] = voltage[p]


@kernel
def integrate_train_frozen(j, u, voltage, price, traction_scale, trains, line, numerics,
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
    cost = 0.0
    for k in range(first, last):
        s = out_distance[k]
        v = out_speed[k]
        res = step_train(u[k], v, voltage[k], grade_along_route(j, s, trains, line),
                         traction_scale[k], 0, j, trains, dt)
        excess = overspeed(j, s, v, trains, line)
        cost += dt * price[k] * res[STEP_POWER] / voltage[k] + speed_penalty * dt * excess * excess
        out_distance[k + 1] = s + res[1]
        out_speed[k + 1] = res[0]
    return cost + terminal_cost(j, out_distance[last], out_speed[last], trains, terminal)


@kernel
def sweep_costate_frozen(j, u, voltage, price, traction_scale, distance, speed, trains, line,
                         numerics, terminal, speed_penalty, out_grad_plus, out_grad_minus):
    """Costates (16) of train j backward at frozen voltages, pi neglected, and
    dU_j/du (Alg. III (c)-(d)). ``distance``, ``speed`` from integrate_train_frozen."""
    dt = numerics.dt_s
    first = trains.departure_step[j]
    last = trains.arrival_step[j]
    out_grad_plus[:] = 0.0
    out_grad_minus[:] = 0.0
    lam_s, lam_v = terminal_gradient(j, distance[last], speed[last], trains, terminal)
    for k in range(last - 1, first - 1, -1):
        s = distance[k]
        v = speed[k]
        grade = grade_along_route(j, s, trains, line)
        weight = dt * price[k] / voltage[k]
        res = step_train(u[k], v, voltage[k], grade, traction_scale[k], 1, j, trains, dt)
        out_grad_plus[k] = weight * res[_DP_DU] + lam_s * res[_DDS_DU] + lam_v * res[_DVN_DU]
        if u[k] == 0.0:
            low = step_train(u[k], v, voltage[k], grade, traction_scale[k], -1, j, trains, dt)
            out_grad_minus[k] = weight * low[_DP_DU] + lam_s * low[_DDS_DU] + lam_v * low[_DVN_DU]
        else:
            out_grad_minus[k] = out_grad_plus[k]
        # Grade and speed limit are piecewise constant in x: s enters only
        # through the next position, so lam_s carries back unchanged.
        lam_v = (weight * res[_DP_DV] + lam_v * res[_DVN_DV] + lam_s * res[_DDS_DV]
                 + 2.0 * speed_penalty * dt * overspeed(j, s, v, trains, line))


@kernel
def objective_value(trains, feeding, line, numerics, traj, terminal, speed_penalty):
    """J' of a forward run: the quantity sweep_adjoint differentiates. [J]"""
    dt = numerics.dt_s
    total = 0.0
    for m in range(feeding.substation_emf_V.shape[0]):
        total += dt * feeding.substation_emf_V[m] * traj.substation_current_A[m].sum()
    for j in range(trains.mass_kg.shape[0]):
        for k in range(trains.departure_step[j], trains.arrival_step[j]):
            excess = overspeed(j, traj.distance_m[j, k], traj.speed_mps[j, k], trains, line)
            total += speed_penalty * dt * excess * excess
        last = trains.arrival_step[j]
        total += terminal_cost(j, traj.distance_m[j, last], traj.speed_mps[j, last], trains, terminal)
    return total
