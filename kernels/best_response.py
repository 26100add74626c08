"""Algorithm III's steps (b)-(e) for every train in one call, the trains in
parallel (the paper: "simultaneously for every train").

At the circuit's frozen voltages and prices each train j, independently of
the others: (b) runs forward alone (kernels.costate.integrate_train_frozen),
(c) sweeps its costates back with the circuit multipliers neglected
(sweep_costate_frozen), (d) takes its gradient by its interval commands u in
[-1, 1], and (e) takes a Polak-Ribiere+ conjugate-gradient step with
clipping-off: a backtracking Armijo search on clip(u + s d, -1, 1), then
one step to the minimum of the parabola through phi(0), phi'(0), phi(s).
The paper takes one such step per circuit solve; ``inner_steps`` repeats
(b)-(e) at the same frozen circuit.
"""
import numba

from kernels._jit import inline_kernel, parallel_kernel
from kernels.costate import integrate_train_frozen, sweep_costate_frozen

_ARMIJO = 1e-4     # sufficient-decrease constant, as the paper CG's (pipeline.optimize.line_search)
_HALVINGS = 40     # backtracking steps before a search gives up


@inline_kernel
def _spread_train(u, begin, end, first_step, length, a, b):
    """Train's interval u[begin:end] over its steps, as a = max(u, 0), b = max(-u, 0)."""
    for i in range(begin, end):
        for k in range(first_step[i], first_step[i] + length[i]):
            a[k] = max(u[i], 0.0)
            b[k] = max(-u[i], 0.0)


@inline_kernel
def _descent_gradient(plus, minus, u):
    """The gradient in u of one interval a projected descent follows, from
    its one-sided slopes into powering (``plus``) and braking (``minus``):
    at u = 0 the smaller one that descends (the minimum-norm subgradient),
    zero if both rise; zero where descent would leave [-1, 1] (clipping-off)."""
    if u == 0.0:
        if plus < 0.0 and minus > 0.0:
            g = minus if -minus < plus else plus
        elif plus < 0.0:
            g = plus
        elif minus > 0.0:
            g = minus
        else:
            g = 0.0
    else:
        g = plus if u > 0.0 else minus
    if (u >= 1.0 and g < 0.0) or (u <= -1.0 and g > 0.0):
        return 0.0
    return g


@inline_kernel
def _cost(j, trial, begin, end, first_step, length, a, b, voltage, price, traction_scale, trains, line, numerics,
          terminal, speed_penalty, distance, speed):
    """U_j at train j's interval commands ``trial`` (full length, its part read)."""
    _spread_train(trial, begin, end, first_step, length, a, b)
    return integrate_train_frozen(j, a, b, voltage[j], price[j], traction_scale, trains, line, numerics,
                                  terminal, speed_penalty, distance, speed)


@parallel_kernel
def best_responses(u, train_begin, first_step, length, voltage, price, traction_scale, trains, line, numerics,
                   terminal, speed_penalty, inner_steps, g_previous, d_previous, step_previous, out_u, out_moved,
                   a, b, grad_a, grad_b, distance, speed, g, d, trial, refined):
    """``inner_steps`` CG steps of each train on its own share U_j of J' (eqn 18).

    Parameters
    ----------
    u : (I,) float
        Every train's interval commands, train after train. [-]
    train_begin : (N + 1,) int
        Train j's intervals are [train_begin[j], train_begin[j + 1]).
    first_step, length : (I,) int
        Each interval's first step and its number of steps.
    voltage, price : (N, K) float
        The frozen pantograph voltages [V] and prices of current [V]
        (kernels.costate.price_current).
    traction_scale : (K,) float
    trains, line, numerics, terminal : kernels.layout named tuples
    speed_penalty : float
    inner_steps : int
        CG steps each train takes at the frozen voltages (the paper: 1); a
        train stops early where its search finds no decrease.
    g_previous, d_previous : (I,) float
        Each train's last gradient and direction, read where
        step_previous[j] > 0 (else it restarts at steepest descent), and
        written for the next call.
    step_previous : (N,) float
        Each train's last accepted step (0: restart). Written.
    out_u : (I,) float
        The new commands.
    out_moved : (N,) bool
        Whether train j's search found a decrease.
    a, b, grad_a, grad_b : (N, K) float; distance, speed : (N, K + 1) float;
    g, d, trial, refined : (I,) float
        Work space, one row or slice per train.
    """
    n_trains = train_begin.shape[0] - 1
    for j in numba.prange(n_trains):
        begin, end = train_begin[j], train_begin[j + 1]
        for i in range(begin, end):
            out_u[i] = u[i]
        out_moved[j] = False
        if end == begin:
            continue
        for k in range(a.shape[1]):
            a[j, k] = 0.0
            b[j, k] = 0.0
        for _ in range(inner_steps):
            if not _cg_step(j, out_u, begin, end, first_step, length, voltage, price, traction_scale, trains,
                            line, numerics, terminal, speed_penalty, g_previous, d_previous, step_previous,
                            a, b, grad_a, grad_b, distance, speed, g, d, trial, refined):
                break
            out_moved[j] = True


@inline_kernel
def _cg_step(j, u, begin, end, first_step, length, voltage, price, traction_scale, trains, line, numerics,
             terminal, speed_penalty, g_previous, d_previous, step_previous, a, b, grad_a, grad_b, distance,
             speed, g, d, trial, refined):
    """Train j's CG step from u[begin:end], written over it; whether its
    search found a decrease (else step_previous[j] = 0, a restart)."""
    value = _cost(j, u, begin, end, first_step, length, a[j], b[j], voltage, price, traction_scale, trains,
                  line, numerics, terminal, speed_penalty, distance[j], speed[j])
    sweep_costate_frozen(j, a[j], b[j], voltage[j], price[j], traction_scale, distance[j], speed[j], trains,
                         line, numerics, terminal, speed_penalty, grad_a[j], grad_b[j])
    largest = 0.0
    for i in range(begin, end):
        plus = 0.0
        minus = 0.0
        for k in range(first_step[i], first_step[i] + length[i]):
            plus += grad_a[j, k]
            minus -= grad_b[j, k]
        g[i] = _descent_gradient(plus, minus, u[i])
    # Polak-Ribiere+, restarted where it does not descend.
    beta = 0.0
    if step_previous[j] > 0.0:
        denominator = 0.0
        numerator = 0.0
        for i in range(begin, end):
            denominator += g_previous[i] * g_previous[i]
            numerator += g[i] * (g[i] - g_previous[i])
        if denominator > 0.0:
            beta = max(0.0, numerator / denominator)
    slope = 0.0
    for i in range(begin, end):
        d[i] = -g[i] + beta * d_previous[i]
        slope += g[i] * d[i]
    if slope >= 0.0:
        slope = 0.0
        for i in range(begin, end):
            d[i] = -g[i]
            slope += g[i] * d[i]
    for i in range(begin, end):
        largest = max(largest, abs(d[i]))
    step = 2.0 * step_previous[j] if step_previous[j] > 0.0 else (1.0 / largest if largest > 0.0 else 0.0)
    accepted = 0.0
    refined_won = False
    for _ in range(_HALVINGS):
        if step <= 0.0:
            break
        decrease = 0.0
        for i in range(begin, end):
            trial[i] = min(1.0, max(-1.0, u[i] + step * d[i]))
            decrease += g[i] * (trial[i] - u[i])
        trial_value = _cost(j, trial, begin, end, first_step, length, a[j], b[j], voltage, price,
                            traction_scale, trains, line, numerics, terminal, speed_penalty, distance[j],
                            speed[j])
        if trial_value <= value + _ARMIJO * decrease:
            accepted = step
            curvature = trial_value - value - slope * step
            if curvature > 0.0:
                better = -0.5 * slope * step * step / curvature
                if 0.1 * step < better < 10.0 * step and abs(better - step) > 0.05 * step:
                    for i in range(begin, end):
                        refined[i] = min(1.0, max(-1.0, u[i] + better * d[i]))
                    refined_value = _cost(j, refined, begin, end, first_step, length, a[j], b[j], voltage,
                                          price, traction_scale, trains, line, numerics, terminal,
                                          speed_penalty, distance[j], speed[j])
                    if refined_value < trial_value:
                        accepted = better
                        refined_won = True
            break
        step *= 0.5
    if accepted == 0.0:
        step_previous[j] = 0.0
        return False
    for i in range(begin, end):
        u[i] = refined[i] if refined_won else trial[i]
        g_previous[i] = g[i]
        d_previous[i] = d[i]
    step_previous[j] = accepted
    return True
