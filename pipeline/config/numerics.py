"""How a scenario is computed: time step and solver settings, the baseline driver, the optimiser."""
from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from pipeline.config.base import Positive, Share, Strict


class Numerics(Strict):
    """Time stepping, smoothing and the circuit solver's settings."""
    time_step_s: Positive = Field(0.1, description=(
        "Simulation time step; departures and run times must be multiples of it [s]."))
    # The paper's mollifiers (sec. 2.4): optima sit on these corners (braking
    # just short of squeezing, the electric brake at its limit), and a kink
    # there stalls the optimisers.
    squeeze_smoothing_V: Positive = Field(2.0, description="Half-width of the rounded corner at squeeze_start_V [V].")
    electric_brake_blend: Annotated[float, Field(gt=0, lt=0.5)] = Field(0.005, description=(
        "Half-width of the rounded corner of min(brake demand, B_max), as a "
        "share of the full blended brake force [-]."))
    newton_tolerance_V: Positive = Field(1e-8, description=(
        "A circuit solve stops when no node voltage moves more than this [V]."))
    newton_max_iterations: Annotated[int, Field(ge=1)] = Field(60, description=(
        "Most Newton iterations per circuit solve [-]."))
    newton_max_step_V: Positive = Field(100.0, description="Largest node-voltage change per Newton iteration [V].")
    fallback_bisections: Annotated[int, Field(ge=1)] = Field(30, description=(
        "When the line cannot carry the full demand, the traction cut is found to "
        "2^-n of it (or to newton_tolerance_V of min_voltage_V), by regula falsi [-]."))


class BaselineDriver(Strict):
    """Full traction, coast (or cruise), brake: tuned per train to arrive on time."""
    brake_fraction: Share = Field(0.9, description=(
        "Share of b_max the driver brakes at, for the stop and for lower speed limits ahead [-]."))
    speed_bisections: Annotated[int, Field(ge=1)] = Field(24, description=(
        "Bisections of each train's cruise speed or coasting point when tuning it to arrive on time [-]."))
    tuning_passes: Annotated[int, Field(ge=1)] = Field(2, description=(
        "Passes of the tuning (all trains bisected together); each later pass, and two more, "
        "re-tunes only the trains still late [-]."))


class Optimizer(Strict):
    """How the optimal controls are found (pipeline.optimize, docs/model.md sec. 5)."""
    method: Literal["lbfgsb", "exact_cg", "algorithm3"] = Field("lbfgsb", description=(
        "Method: L-BFGS-B or conjugate gradients on the exact gradient, or the paper's Algorithm III."))
    max_iterations: Annotated[int, Field(ge=1)] = Field(2000, description=(
        "Most gradient iterations in total, over all outer iterations [-]."))
    max_outer_iterations: Annotated[int, Field(ge=1)] = Field(8, description=(
        "Most outer iterations of the exact methods, each updating the terminal-condition penalties [-]."))
    # Converged (exact methods) when no command moved over its range could
    # lower J' by more than this share of J', to first order (at kinks of J',
    # as probed by moving the commands the gradient names).
    stationarity_rtol: Positive = Field(1e-4, description=(
        "Stationarity tolerance of the exact methods, as a share of J' [-]."))
    # A restart of L-BFGS-B that gains less than this share of J' does not
    # pay; Algorithm III has settled when J' moves by less between iterations.
    energy_rtol: Positive = Field(1e-6, description=(
        "Smallest relative change of J' that still counts: for L-BFGS-B restarts and Algorithm III's stop [-]."))
    # A stationary run of the exact methods is a local minimum only where J'
    # rises both ways along each direction of negative curvature of the
    # reduced Hessian that this many Lanczos steps find (optimize.curvature).
    lanczos_steps: Annotated[int, Field(ge=1)] = Field(40, description=(
        "Lanczos steps (Hessian-vector products) of the exact methods' check for a local minimum [-]."))
    curvature_rtol: Positive = Field(1e-8, description=(
        "Curvature of the reduced Hessian, as a share of J' per unit command squared, below whose negative the "
        "exact methods probe for a saddle [-]."))
    voltage_tolerance_V: Positive = Field(0.1, description=(
        "Algorithm III stops only when no train's voltage changes more than this between iterations [V]."))
    algorithm3_steps: Literal["plain", "diminishing"] = Field("plain", description=(
        "Algorithm III's outer iteration: plain takes every train's line-search step in full (the paper's "
        "scheme); diminishing takes the share min(1, algorithm3_step_scale / k) of it at iteration k, and "
        "updates the terminal multipliers whenever the voltages and J' have settled off target (an augmented "
        "Lagrangian around eqn 11's penalty) [-]."))
    algorithm3_inner_steps: Annotated[int, Field(ge=1)] = Field(1, description=(
        "CG steps each train takes at the frozen voltages in one outer iteration of Algorithm III (the "
        "paper: 1) [-]."))
    algorithm3_step_scale: Positive = Field(500.0, description=(
        "The iteration from which diminishing steps shrink, as algorithm3_step_scale / k [-]."))
    # With no current anywhere the line's voltage is not determined.
    voltage_check_min_current_A: Positive = Field(1.0, description=(
        "The voltage test looks only where a train exchanges at least this much current [A]."))
    control_interval_s: Positive = Field(1.0, description=(
        "Controls are held over intervals of this length from each departure [s]."))
    # A free departure's search (pipeline.optimize.timetable): a scan of its
    # window, then a pattern search down to the resolution.
    departure_scan_s: Positive = Field(10.0, description=(
        "Spacing of the first scan of a free departure's window, rounded to a multiple of "
        "departure_resolution_s [s]."))
    departure_resolution_s: Positive = Field(1.0, description=(
        "The finest spacing at which free departures are compared, rounded to a multiple of "
        "numerics.time_step_s [s]."))
    position_tolerance_m: Positive = Field(0.5, description="Largest terminal position error of a converged run [m].")
    speed_tolerance_mps: Positive = Field(0.05, description="Largest terminal speed of a converged run [m/s].")
    # Eqn (11): p_j1 (s(t_f) - L)^2 + p_j2 v(t_f)^2, the same for every train
    # (Algorithm III). The exact methods' augmented Lagrangian starts from
    # them, softened for a train whose arrival is more sensitive to its
    # commands than the paper's trains' (optimize.scaled_penalty).
    position_penalty_J_per_m2: Positive = Field(1e6, description=(
        "Terminal position penalty weight p_j1 of eqn (11), the same for every train; the exact methods "
        "soften it for trains whose arrival is more sensitive than the paper's [J/m^2]."))
    speed_penalty_J_per_mps2: Positive = Field(1e7, description=(
        "Terminal speed penalty weight p_j2 of eqn (11), the same for every train; the exact methods "
        "soften it for trains whose arrival is more sensitive than the paper's [J/(m/s)^2]."))
    passing_penalty_J_per_m2: Positive = Field(1e6, description=(
        "Weight of a passing point's time window, weight / 2 (metres on the wrong side of the point at "
        "the window's edge)^2 [J/m^2]."))
    # Speed limit (7) as dt * weight * (mean over the step of max(0, v - v_max)^2).
    overspeed_penalty_J_per_mps2_s: Positive = Field(1e7, description=(
        "Weight of the speed-limit penalty, dt * weight * mean of max(0, v - v_max)^2 per step [J/((m/s)^2 s)]."))
