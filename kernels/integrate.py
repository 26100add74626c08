"""Forward sweep of all trains on one time grid, the circuit solved every step.

Step k: the trains' states at t_k and their commands at step k fix the loads;
the circuit gives every pantograph voltage; each train then moves over the
step at that voltage (eqns 2-5). Commands are replayed from
``traj.traction_command`` and ``traj.brake_command`` or, for trains with the
baseline driver enabled, computed from the driver's rule and written there so
the run can be replayed (and optimised) later. Each storage's state of
charge moves over the step by the power it drew at the step's solution
(kernels.circuit.storage_exchange); a commanded storage follows
``traj.storage_charge_command`` and ``traj.storage_discharge_command``.
"""
import numpy as np

from kernels._jit import inline_kernel, kernel, leaf_kernel
from kernels.circuit import (
    ABSENT,
    CIRCUIT_OK,
    CIRCUIT_SETTLED,
    CIRCUIT_WORK_ROWS,
    MOTION_BRAKE,
    MOTION_CAPACITY,
    MOTION_DS,
    MOTION_ELECTRIC,
    MOTION_GRADE,
    MOTION_POWER,
    MOTION_RESISTANCE,
    MOTION_TRACTIVE,
    MOTION_V_NEXT,
    RUNNING,
    first_order,
    gather_nodes,
    highest,
    solve_circuit,
    standing_power,
    storage_exchange,
    train_state,
)
from kernels.layout import GRAVITY_MPS2, CircuitStep
from kernels.train import profile_index, running_resistance, tunnel_coefficient, voltage_scaled_force

# Bits of Trajectory.step_flags.
STEP_TRACTION_LIMITED = 1  # no solution at full demand: traction cut to hold min voltage
STEP_NO_SOLUTION = 2       # no solution even without traction
STEP_NOT_CONVERGED = 4     # Newton hit its iteration limit at the kept traction (settled within a millivolt or not)

# The baseline driver creeps on after stopping short of its stop by more than this. [m]
STOP_CREEP_M = 0.1

# Baseline driver phases.
PHASE_POWER = 0   # full traction up to the target speed, then hold it
PHASE_COAST = 1
PHASE_BRAKE = 2


@leaf_kernel
def force_to_control(force, traction_max, brake_max):
    """Control that asks for a net drive force (> 0 traction, < 0 brake)."""
    if force >= 0.0:
        return min(1.0, force / traction_max) if traction_max > 0.0 else 1.0
    return max(-1.0, force / brake_max)


@leaf_kernel
def steepest_descent(x, direction, distance, line):
    """The most negative sine of the slope along the route over the next
    ``distance`` (0 if all of it climbs or is level). [-]"""
    breaks = line.grade_breaks_m
    i = profile_index(x, breaks, direction)
    walk = 1 if direction > 0.0 else -1
    steepest = 0.0
    while 0 <= i < line.grade_sin.shape[0]:
        steepest = min(steepest, direction * line.grade_sin[i])
        ahead = breaks[i + 1] - x if direction > 0.0 else x - breaks[i]
        if ahead >= distance:
            break
        i += walk
    return steepest


@leaf_kernel
def limit_ahead(x, direction, v, decel, top_speed, line):
    """The speed a train at x may run so that braking at ``decel`` brings it
    under every lower speed limit ahead by the limit's start, and never above
    its own ``top_speed``. [m/s]"""
    breaks = line.speed_limit_breaks_m
    i = profile_index(x, breaks, direction)
    allowed = min(line.speed_limit_mps[i], top_speed)
    reach = 0.5 * v * v / decel
    walk = 1 if direction > 0.0 else -1
    while True:
        i += walk
        if i < 0 or i >= line.speed_limit_mps.shape[0]:
            return allowed
        distance = breaks[i] - x if direction > 0.0 else x - breaks[i + 1]
        if distance > reach:
            return allowed
        limit = line.speed_limit_mps[i]
        if limit < allowed:
            allowed = min(allowed, (limit * limit + 2.0 * decel * distance) ** 0.5)


@leaf_kernel
def driver_control(j, phase, reached, distance, v, x, e_prev, trains, line, driver, dt):
    """Baseline driver: power to a target speed (hold it up to coast_start_m),
    coast, then brake so as to stop exactly at the end of the route; lower
    speed limits ahead are met by braking at brake_fraction of b_max.

    Returns the control u in [-1, 1]. ``phase`` and ``reached`` are (N,)
    state arrays updated in place.
    """
    i = profile_index(x, line.grade_breaks_m, 1.0)
    grade_sin_route = trains.direction[j] * line.grade_sin[i]
    mass_eff = trains.mass_eff_kg[j]
    brake_max = mass_eff * trains.max_decel_mps2[j]
    resistance, _ = running_resistance(
        v, trains.davis_a_N[j], trains.davis_b_N_per_mps[j], trains.davis_c_N_per_mps2[j])
    resistance += (trains.mass_kg[j] * GRAVITY_MPS2 * line.curve_resistance[i]
                   + tunnel_coefficient(line.tunnel_area_m2[i], j, trains) * v * v)
    opposing = resistance + trains.mass_kg[j] * GRAVITY_MPS2 * grade_sin_route
    traction_max, _, _ = voltage_scaled_force(
        v, e_prev, trains.base_voltage_V[j], trains.traction_speed_mps, trains.traction_force_N,
        trains.traction_offset[j], trains.traction_offset[j + 1])
    to_go = trains.route_length_m[j] - distance
    # Braking to the stop at brake_fraction of b_max, less what the steepest
    # descent on the way to it takes away.
    steepest = steepest_descent(x, trains.direction[j], to_go, line)
    decel = (driver.brake_fraction[j] * trains.max_decel_mps2[j]
             + GRAVITY_MPS2 * steepest * trains.mass_kg[j] / mass_eff)
    if phase[j] != PHASE_BRAKE and (to_go <= 0.0 or v * v >= 2.0 * to_go * max(decel, 0.1)):
        phase[j] = PHASE_BRAKE
    if phase[j] == PHASE_BRAKE:
        if to_go <= 0.0:
            return -1.0
        if v <= 0.0:
            if to_go <= STOP_CREEP_M:
                return -1.0
            phase[j] = PHASE_POWER  # stopped short on a climb: creep on
            return 1.0
        # Constant deceleration v^2 / 2d lands exactly on the stop: the step is exact for it.
        return force_to_control(opposing - mass_eff * v * v / (2.0 * to_go), traction_max, brake_max)
    if phase[j] == PHASE_POWER and reached[j] and distance >= driver.coast_start_m[j]:
        phase[j] = PHASE_COAST
    limit = limit_ahead(x, trains.direction[j], v, driver.brake_fraction[j] * trains.max_decel_mps2[j],
                        trains.max_speed_mps[j], line)
    if phase[j] == PHASE_COAST:
        if v <= limit:
            return 0.0
        return force_to_control(opposing + mass_eff * (limit - v) / dt, traction_max, brake_max)
    target = min(limit, driver.coast_speed_mps[j])
    u = force_to_control(opposing + mass_eff * (target - v) / dt, traction_max, brake_max)
    if u < 1.0:
        reached[j] = True
    return u


@leaf_kernel
def takes_current(state, train_traction, trains, feeding):
    """Whether anything in the circuit at a step can take current from the
    line: a train's traction or auxiliary load, a storage, an inverter.
    Where nothing can, no current flows at the solution (every braking
    train's regeneration squeezed to nothing), which is then the step's only one."""
    if feeding.storage_position_m.shape[0] > 0:
        return True
    for m in range(feeding.inverter_start_V.shape[0]):
        if feeding.inverter_start_V[m] < np.inf:
            return True
    for j in range(state.shape[0]):
        if state[j] == ABSENT:
            continue
        if trains.aux_power_W[j] > 0.0 or (state[j] == RUNNING and train_traction[j].real > 0.0):
            return True
    return False


@leaf_kernel
def solved_margin(status, voltage, n_sub, min_voltage):
    """The lowest train or storage voltage over min_voltage [V] of a
    converged (or settled) solve; nan if the solve did not converge."""
    if status != CIRCUIT_OK and status != CIRCUIT_SETTLED:
        return np.nan
    lowest = np.inf
    for node in range(n_sub, voltage.shape[0]):
        if voltage[node].real < lowest:
            lowest = voltage[node].real
    return lowest - min_voltage


@leaf_kernel
def circuit_acceptable(status, voltage, n_sub, min_voltage):
    return solved_margin(status, voltage, n_sub, min_voltage) >= 0.0


@kernel
def simulate(trains, feeding, line, numerics, driver, traj):
    """Run every train over the whole grid; fills ``traj`` (kernels.layout).

    Returns the number of steps whose circuit was flagged (see STEP_* bits).
    """
    n_trains = trains.mass_kg.shape[0]
    n_sub = feeding.substation_emf_V.shape[0]
    n_store = feeding.storage_position_m.shape[0]
    n = n_trains + n_sub + n_store
    # The work space takes the run's number type: complex commands carry a
    # tangent through the run (kernels.branching).
    number = traj.speed_mps.dtype
    scratch = np.empty((SIMULATE_ROWS, n_trains), number)
    return simulate_into(trains, feeding, line, numerics, driver, traj,
                         np.full(n, feeding.substation_emf_V.max(), number), np.empty(n, number), np.arange(n),
                         np.empty((CIRCUIT_WORK_ROWS, n), number), scratch, np.empty(n_sub, number),
                         np.zeros(n_trains, dtype=np.int64), np.zeros(n_trains, dtype=np.bool_),
                         np.zeros(n_trains, dtype=np.int64), np.zeros(n_trains, dtype=np.bool_),
                         np.empty((4, n_store), number), np.empty(n, number))


# Rows of simulate_into's per-train scratch.
SIMULATE_ROWS = 6


@leaf_kernel
def simulate_into(trains, feeding, line, numerics, driver, traj, voltage, last_voltage, order, work, scratch,
                  sub_current, phase, reached, state, present, storage_scratch, voltage_before_last):
    """simulate() on work space the caller allocated (no allocation here, so
    it compiles without reference counting: see kernels._jit).
    ``last_voltage`` holds the last step's node voltages where a step starts
    from no load, ``voltage_before_last`` those of the step before the last.
    ``storage_scratch`` (4, S) holds the storages' SOC at the step's start,
    the currents they draw and their two commands at the step."""
    n_trains = trains.mass_kg.shape[0]
    n_sub = feeding.substation_emf_V.shape[0]
    n_store = feeding.storage_position_m.shape[0]
    storage_soc = storage_scratch[0]
    storage_current = storage_scratch[1]
    storage_charge = storage_scratch[2]
    storage_discharge = storage_scratch[3]
    for s in range(n_store):
        traj.storage_soc[s, 0] = feeding.storage_initial_soc[s]
    n_steps = traj.traction_command.shape[1]
    dt = numerics.dt_s
    no_load_voltage = highest(feeding.substation_emf_V)
    highest_squeeze_start = highest(trains.squeeze_start_V)
    train_x = scratch[0]
    train_a = scratch[1]
    train_b = scratch[2]
    train_v = scratch[3]
    train_current = scratch[4]
    e_prev = scratch[5]
    # The circuit's inputs and outputs, the arrays refilled and read back each step.
    step = CircuitStep(train_x, train_a, train_b, train_v, state, voltage, order, work, sub_current,
                       train_current, storage_soc, storage_charge, storage_discharge, storage_current)
    for j in range(n_trains):
        e_prev[j] = no_load_voltage
        train_a[j] = 0.0
        train_b[j] = 0.0
        phase[j] = PHASE_POWER
        reached[j] = False
    # Each train starts at rest at its origin, and is there again where it
    # comes into the circuit (its steps before are held after the sweep, by fill_absent).
    traj.distance_m[:, 0] = 0.0
    traj.speed_mps[:, 0] = 0.0
    for j in range(n_trains):
        first = min(max(trains.present_from_step[j], 0), n_steps)
        traj.distance_m[j, first] = 0.0
        traj.speed_mps[j, first] = 0.0
    flagged = 0
    n_active = first_order(order, n_sub, n_trains, n_store)
    for j in range(n_trains):
        present[j] = False
    cold_start = True
    last_was_warm = False
    for k in range(n_steps):
        for s in range(n_store):
            storage_soc[s] = traj.storage_soc[s, k]
            storage_charge[s] = traj.storage_charge_command[s, k]
            storage_discharge[s] = traj.storage_discharge_command[s, k]
        n_active = gather_nodes(order, n_active, k, trains, state, present, n_sub)
        for j in range(n_trains):
            if state[j] == ABSENT:
                # Not touched here: trains are rows of (N, K) arrays, and
                # touching hundreds of absent ones each step would cost a
                # cache line each; fill_absent writes them row by row.
                train_a[j] = 0.0
                train_b[j] = 0.0
                continue
            distance = traj.distance_m[j, k]
            x = trains.origin_m[j] + trains.direction[j] * distance
            train_x[j] = x
            train_v[j] = traj.speed_mps[j, k]
            running = state[j] == RUNNING
            if running and driver.enabled[j]:
                # The driver's rule is not differentiated: its commands are not the optimiser's.
                u = driver_control(j, phase, reached, distance.real, train_v[j].real, x.real, e_prev[j].real,
                                   trains, line, driver, dt)
                traj.traction_command[j, k] = max(u, 0.0)
                traj.brake_command[j, k] = max(-u, 0.0)
            train_a[j] = traj.traction_command[j, k] if running else 0.0
            train_b[j] = traj.brake_command[j, k] if running else 0.0

        # Each step's Newton starts from the last step's voltages, except after
        # a step whose substations were blocked (or at their corner) or whose
        # traction was cut: such a step can have two stable solutions, and from
        # no load the branch depends on its own inputs alone, not on the step
        # before (docs/decisions.md, "Newton starts from no load"). A step
        # where nothing can take current has one solution, so it need not.
        from_no_load = cold_start and takes_current(state, train_a, trains, feeding)
        # Two warm steps in a row: start on the line through their voltages,
        # which the loads move along smoothly between command changes
        # (docs/decisions.md, "Newton starts from no load").
        extrapolate = not cold_start and last_was_warm
        for node in range(voltage.shape[0]):
            last = voltage[node]
            if extrapolate:
                voltage[node] = 2.0 * last - voltage_before_last[node]
            voltage_before_last[node] = last
        last_was_warm = not cold_start
        if from_no_load:
            for node in range(voltage.shape[0]):
                last_voltage[node] = voltage[node]
                voltage[node] = no_load_voltage
        status, iterations, line_loss = solve_circuit(trains, feeding, line, numerics, step, n_active, 1.0)
        for start in range(2):
            if circuit_acceptable(status, voltage, n_sub, feeding.min_voltage_V):
                break
            # Newton can stall at a blocked diode, a regenerating train's
            # surplus lifting the line towards the squeezing band that it
            # cannot see from below: once more from that band, then from where
            # this step did not start (no load, or the last step's voltages:
            # an island of trains floating just above E, whose conductances
            # nearly cancel, is found from there alone).
            for node in range(voltage.shape[0]):
                if start == 0:
                    voltage[node] = highest_squeeze_start
                else:
                    voltage[node] = last_voltage[node] if from_no_load else no_load_voltage
            status, more, line_loss = solve_circuit(trains, feeding, line, numerics, step, n_active, 1.0)
            iterations += more
        scale = 1.0
        flags = 0
        if not circuit_acceptable(status, voltage, n_sub, feeding.min_voltage_V):
            # No acceptable solution at full demand: keep the largest share of
            # traction that holds every train at or above min_voltage_V.
            # Regula falsi on the lowest node's margin over min_voltage_V
            # (Illinois, so both ends of the bracket move), halving where a
            # trial has no solution: a few solves a step where bisection took
            # 31 (a forward run 2.8x faster on a line whose feeding limits 657
            # of its 2880 steps). Each trial's Newton starts from no load:
            # started from the last trial's voltages, it could end on another
            # branch, and the share jumped by 0.04 between commands 1e-7 apart.
            flags |= STEP_TRACTION_LIMITED
            low = 0.0
            high = 1.0
            weight_high = solved_margin(status, voltage, n_sub, feeding.min_voltage_V)  # nan: no solution
            voltage[:] = no_load_voltage
            status, iterations, line_loss = solve_circuit(trains, feeding, line, numerics, step, n_active, 0.0)
            margin_low = solved_margin(status, voltage, n_sub, feeding.min_voltage_V)
            if margin_low >= 0.0:
                weight_low = margin_low  # the secant's, halved when low sticks (Illinois)
                width = 0.5 ** numerics.fallback_bisections
                moved_last = 0  # +1: low moved last, -1: high did
                for _ in range(4 * numerics.fallback_bisections):
                    if high - low <= width or margin_low <= numerics.newton_tolerance_V:
                        break
                    trial = 0.5 * (low + high)
                    if not np.isnan(weight_high):
                        secant = low + (high - low) * weight_low / (weight_low - weight_high)
                        if low < secant < high:
                            trial = secant
                    voltage[:] = no_load_voltage
                    status, more, loss = solve_circuit(trains, feeding, line, numerics, step, n_active, trial)
                    margin = solved_margin(status, voltage, n_sub, feeding.min_voltage_V)
                    if margin >= 0.0:
                        low, iterations, line_loss = trial, more, loss
                        margin_low = weight_low = margin
                        if moved_last == 1:
                            weight_high *= 0.5
                        moved_last = 1
                    else:
                        high = trial
                        weight_high = margin
                        if moved_last == -1:
                            weight_low *= 0.5
                        moved_last = -1
                scale = low
                if moved_last == -1:  # the circuit holds a rejected trial: solve at the kept share
                    voltage[:] = no_load_voltage
                    status, iterations, line_loss = solve_circuit(trains, feeding, line, numerics, step, n_active,
                                                                  scale)
            else:
                flags |= STEP_NO_SOLUTION
                scale = 0.0
        if status != CIRCUIT_OK:
            flags |= STEP_NOT_CONVERGED
        if flags != 0:
            flagged += 1
        traj.step_flags[k] = flags
        cold_start = flags != 0  # see the start of the step
        for m in range(n_sub):
            if voltage[m].real >= feeding.substation_emf_V[m] - numerics.newton_tolerance_V:
                cold_start = True
        traj.traction_scale[k] = scale
        traj.newton_iterations[k] = iterations
        traj.line_loss_W[k] = line_loss
        for m in range(n_sub):
            traj.substation_voltage_V[m, k] = voltage[m]
            traj.substation_current_A[m, k] = sub_current[m]
        for s in range(n_store):
            e = voltage[n_sub + n_trains + s]
            traj.storage_voltage_V[s, k] = e
            ex = storage_exchange(e, storage_soc[s], storage_charge[s], storage_discharge[s], s, feeding)
            traj.storage_current_A[s, k] = ex.current
            traj.storage_charging_W[s, k] = ex.charging
            traj.storage_discharging_W[s, k] = ex.discharging
            traj.storage_soc[s, k + 1] = storage_soc[s] + dt * ex.rate / feeding.storage_capacity_J[s]

        for j in range(n_trains):
            if state[j] == ABSENT:
                voltage[n_sub + j] = no_load_voltage  # the start of its Newton when it comes in
                voltage_before_last[n_sub + j] = no_load_voltage
                continue
            e = voltage[n_sub + j]
            traj.voltage_V[j, k] = e
            traj.current_A[j, k] = train_current[j]
            if state[j] == RUNNING:
                e_prev[j] = e
                node = n_sub + j  # its step at e, as the circuit's last solve took it
                ds = work[MOTION_DS, node]
                traj.speed_mps[j, k + 1] = work[MOTION_V_NEXT, node]
                traj.distance_m[j, k + 1] = traj.distance_m[j, k] + ds
                traj.mean_speed_mps[j, k] = ds / dt
                traj.power_W[j, k] = work[MOTION_POWER, node]
                traj.tractive_force_N[j, k] = work[MOTION_TRACTIVE, node]
                traj.brake_force_N[j, k] = work[MOTION_BRAKE, node]
                traj.electric_brake_force_N[j, k] = work[MOTION_ELECTRIC, node]
                traj.electric_brake_capacity_N[j, k] = work[MOTION_CAPACITY, node]
                traj.resistance_force_N[j, k] = work[MOTION_RESISTANCE, node]
                traj.grade_force_N[j, k] = work[MOTION_GRADE, node]
            else:
                hold(traj, j, k, standing_power(state[j], j, trains))
    fill_absent(trains, traj, no_load_voltage)
    return flagged


@leaf_kernel
def fill_absent(trains, traj, no_load_voltage):
    """The steps a train is out of the circuit: at rest where it is (at its
    origin before, where it stopped after), no current, shown at E."""
    for j in range(trains.mass_kg.shape[0]):
        for k in range(traj.traction_command.shape[1]):
            if train_state(j, k, trains) != ABSENT:
                continue
            traj.voltage_V[j, k] = no_load_voltage
            traj.current_A[j, k] = 0.0
            hold(traj, j, k, 0.0)


@inline_kernel
def hold(traj, j, k, power):
    """Train j does not run over step k: its state carried on, no forces, ``power`` drawn."""
    traj.speed_mps[j, k + 1] = traj.speed_mps[j, k]
    traj.distance_m[j, k + 1] = traj.distance_m[j, k]
    traj.mean_speed_mps[j, k] = 0.0
    traj.power_W[j, k] = power
    traj.tractive_force_N[j, k] = 0.0
    traj.brake_force_N[j, k] = 0.0
    traj.electric_brake_force_N[j, k] = 0.0
    traj.electric_brake_capacity_N[j, k] = 0.0
    traj.resistance_force_N[j, k] = 0.0
    traj.grade_force_N[j, k] = 0.0

