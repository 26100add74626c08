"""Free departures, dwells and running times optimised with the run curves (docs/model.md sec. 7).

An outer search over the free departures of a case (``case.free_departures``),
its free dwells and its free running times (``case.reshaping``, searched the
same way, each in its range); each evaluation is an inner optimisation of
every train's run curve at fixed departures, by the case's method,
warm-started from the optimum of the nearest timetable evaluated so far (a
train's commands are counted from its own departure, so a shifted departure
keeps them; a moved dwell or running time gives a section other control
intervals, and the commands are stretched to fit: WarmStart.fitted). J as a function of a
departure is not convex: its optima sit on kinks of the circuit, and
neighbouring departures' optima scatter by some 0.2 %. So, for each free
departure in turn (coordinate-wise, the others held, until a cycle moves
none):

1. ``scan``: its window at ``optimizer.departure_scan_s``, outward from
   where it stands, each point from its neighbour's optimum;
2. ``refine``: a pattern search from the best point, its step halved down
   to ``optimizer.departure_resolution_s`` whenever neither side is lower;
3. ``polish``: the best departure and its neighbours at the resolution run
   again from each other's optima, as a sweep's runs again do, until the
   best stays put.

Headways (``case.headways``) bound each departure by its leader's and its
follower's. The best usable evaluation is the result; its
``case`` is the case at its departures. Why a search and not the adjoint's
sensitivity dJ'/d(departure): its sign was wrong at a quarter of the paper
line's departures, near the optimum most of all (docs/model.md sec. 7).
"""
from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

from kernels import layout
from pipeline.model.case import CaseModel
from pipeline.optimize.problem import Problem, WarmStart
from pipeline.optimize.results import OptimizationResult

# An inner optimisation: optimize(case, start, warm) on a case whose departures are fixed.
Inner = Callable[..., OptimizationResult]
# (variable, value in time steps), in CaseModel.timetable_s's order: a free
# departure by its train's name, a free dwell or running time by its FreeDwell.name or FreeRunTime.name.
Departures = tuple[tuple[str, int], ...]

MAX_CYCLES = 4      # coordinate-wise cycles over several free departures
MAX_POLISH = 4      # rounds of polish while the best improves
POLISH_RTOL = 1e-4  # a round of polish that lowers the best J by less is the last
POLISH_WIDTH = 2    # the polish's neighbourhood of the best, in resolutions each way
COLD = "cold"       # a start from the baseline driver, not from a neighbour's optimum
COUNTS = ("iterations", "function_evaluations", "gradient_evaluations")  # an inner run's, summed over the search


@dataclasses.dataclass
class Search:
    """The evaluations of one outer search: the best run of each departure
    tried, and which optima each was started from."""
    case: CaseModel
    inner: Inner
    start: layout.Trajectory | None
    warm: WarmStart | None
    runs: dict[Departures, OptimizationResult] = dataclasses.field(default_factory=dict)
    # (departures, the departures started from, that start's J): a start whose
    # run has since improved is a new start.
    tried: set[tuple[Departures, Departures | str, float]] = dataclasses.field(default_factory=set)
    log: list[tuple[str, Departures, float, str]] = dataclasses.field(default_factory=list)  # stage, at, J, status
    spent: dict[str, int] = dataclasses.field(default_factory=lambda: dict.fromkeys(COUNTS, 0))  # over every run
    started: float = dataclasses.field(default_factory=time.perf_counter)

    @property
    def initial(self) -> Departures:
        """The timetable the search starts at: the case's own (the windows' starts)."""
        return tuple((name, self.case.step_of(value)) for name, value in self.case.timetable_s.items())

    def seconds(self, at: Departures) -> dict[str, float]:
        return {name: step * self.case.dt_s for name, step in at}

    def evaluate(self, at: Departures, stage: str, source: Departures | str | None = None
                 ) -> OptimizationResult | None:
        """The run curves optimised at departures ``at``: from the optimum of
        the run at ``source``, or from the baseline driver where it is COLD;
        where it is None, once, from the nearest usable run (cold if there is
        none). None where that start was tried already. Keeps the better run
        of each departure."""
        if source is None and at in self.runs:
            return None
        source = source if source is not None else (self.nearest(at) or COLD)
        key = (at, source, self.value(source) if source != COLD else 0.0)
        if key in self.tried:
            return None
        self.tried.add(key)
        case = self.case.with_timetable(self.seconds(at))
        if source != COLD:
            # A dwell or running time moved gives a section other control
            # intervals: the neighbour's commands are stretched to fit.
            warm = self.runs[source].warm_start()
            result = self.inner(case, warm=warm.fitted(Problem(case).intervals_per_train))
        elif at == self.initial:  # the caller's start is of these departures
            result = self.inner(case, start=self.start, warm=self.warm)
        else:
            result = self.inner(case)
        result = dataclasses.replace(result, case=case)
        for count in COUNTS:
            self.spent[count] += getattr(result, count)
        self.log.append((stage, at, result.energy_MJ, result.status))
        if score(result) < score(self.runs.get(at)):
            self.runs[at] = result
        return result

    def nearest(self, at: Departures) -> Departures | None:
        """The usable run nearest ``at`` in departure (the first of equals), or None."""
        done = [other for other, run in self.runs.items() if usable(run)]
        if not done:
            return None
        return min(done, key=lambda other: sum(abs(a - b) for (_, a), (_, b) in zip(at, other)))

    def best(self) -> Departures:
        return min(self.runs, key=lambda at: score(self.runs[at]))

    def value(self, at: Departures) -> float:
        return score(self.runs.get(at))


def usable(result: OptimizationResult | None) -> bool:
    """Whether a run can be ranked and started from: converged, or stopped
    by its budget while still descending, on target: a scan's point far
    from its neighbour can spend the budget a sweep's neighbour 1 s away
    does not, and be no worse a run curve for it."""
    if result is None:
        return False
    settings = result.case.optimizer
    on_target = (result.terminal_position_error_m <= settings.position_tolerance_m
                 and result.terminal_speed_error_mps <= settings.speed_tolerance_mps)
    return result.converged or (result.status == "max_iterations" and on_target)


def score(result: OptimizationResult | None) -> float:
    """What a run is ranked by: J where it is usable, else above every
    usable run (and among themselves by J). [MJ]"""
    if result is None:
        return math.inf
    return result.energy_MJ if usable(result) else 1e12 + result.energy_MJ


def moved(at: Departures, name: str, step: int) -> Departures:
    """``at`` with the free variable ``name`` (a departure, dwell or running time) at ``step``."""
    return tuple((n, step if n == name else s) for n, s in at)


def step_of(at: Departures, name: str) -> int:
    return dict(at)[name]


def feasible_steps(case: CaseModel, at: Departures, name: str) -> tuple[int, int]:
    """The least and greatest value, in time steps, of the free variable
    ``name``, the others held at ``at``: a dwell's or running time's range; a
    departure's window, narrowed by each headway between a train of its
    group (itself and the trains that move with it, each at its own offset)
    and a train outside it (fixed trains at the case's departures)."""
    ranged = next((f for f in case.reshaping if f.name == name), None)
    if ranged is not None:
        return case.step_of(ranged.min_s), case.step_of(ranged.max_s)
    window = next(f for f in case.free_departures if f.train == name)
    given = {n: case.step_of(s) for n, s in case.departures_s.items()}
    steps = given | dict(at)
    for free in case.free_departures:  # followers where their leaders are at ``at``
        steps |= {f: given[f] + steps[free.train] - given[free.train] for f in free.followers}
    offset = {member: given[member] - given[name] for member in (name, *window.followers)}
    low, high = case.step_of(window.earliest_s), case.step_of(window.latest_s)
    for headway in case.headways:
        gap = int(math.ceil(headway.min_headway_s / case.dt_s - 1e-9))
        if headway.follower in offset and headway.leader not in offset:
            low = max(low, steps[headway.leader] + gap - offset[headway.follower])
        if headway.leader in offset and headway.follower not in offset:
            high = min(high, steps[headway.follower] - gap - offset[headway.leader])
    if low > high:  # other free trains moved so that no shift keeps every headway: stay put
        return steps[name], steps[name]
    return low, high


def spacing_steps(case: CaseModel) -> tuple[int, int]:
    """The scan's spacing and the resolution, in time steps: the
    resolution a whole number of steps (at least one), the scan a whole
    number of resolutions."""
    settings = case.optimizer
    resolution = max(1, round(settings.departure_resolution_s / case.dt_s))
    scan = resolution * max(1, round(settings.departure_scan_s / (resolution * case.dt_s)))
    return scan, resolution


def scan(search: Search, name: str, low: int, high: int, spacing: int) -> None:
    """The free variable ``name`` (a departure, dwell or running time) at every ``spacing`` steps of [low, high]
    through where it stands, and at both ends: upward from there, then
    downward, so that each point starts from its neighbour's optimum."""
    here = step_of(search.best(), name)
    up = list(range(here, high + 1, spacing)) + ([high] if (high - here) % spacing else [])
    down = list(range(here - spacing, low - 1, -spacing)) + ([low] if (here - low) % spacing else [])
    base = search.best()
    for step in up + down:
        search.evaluate(moved(base, name, step), "scan")


def refine(search: Search, name: str, low: int, high: int, spacing: int, resolution: int) -> None:
    """A pattern search on the free variable ``name`` (a departure, dwell or running time) from the best run:
    both sides at the step tried, a move to the lower, the step halved (on
    the resolution's grid) when neither is lower, until it is below the resolution."""
    step = spacing // 2 // resolution * resolution
    while step >= resolution:
        best = search.best()
        here = step_of(best, name)
        for there in (here - step, here + step):
            if low <= there <= high:
                search.evaluate(moved(best, name, there), "refine")
        if search.best() == best:
            step = step // 2 // resolution * resolution


def polish(search: Search, name: str, low: int, high: int, resolution: int) -> None:
    """The best value of the free variable ``name`` (a departure, dwell or running time) and its neighbours within
    POLISH_WIDTH resolutions, each run once from the baseline driver and
    then again from its neighbours' best runs, in rounds while the best
    gains more than POLISH_RTOL: warm starts carried along a scan keep to
    one family of local optima, which near the best can lie 0.5 % above
    another's (the paper line scanned down from 120 s); a cold start
    samples another, and the runs again carry the better along."""
    for _ in range(MAX_POLISH):
        base = search.best()
        here, least = step_of(base, name), search.value(base)
        near = [s for s in range(here - POLISH_WIDTH * resolution, here + POLISH_WIDTH * resolution + 1, resolution)
                if low <= s <= high]
        for step in sorted(near, key=lambda s: abs(s - here)):
            search.evaluate(moved(base, name, step), "polish")
            search.evaluate(moved(base, name, step), "polish", COLD)
        for step in sorted(near, key=lambda s: abs(s - here)):
            for source in (step - resolution, step + resolution):
                if source in near and usable(search.runs.get(moved(base, name, source))):
                    search.evaluate(moved(base, name, step), "polish", moved(base, name, source))
        if search.value(search.best()) >= least * (1.0 - POLISH_RTOL):
            return


def search_departures(case: CaseModel, inner: Inner, start: layout.Trajectory | None = None,
                      warm: WarmStart | None = None) -> Search:
    """The outer search over ``case``'s free timetable variables (module docstring).

    Parameters
    ----------
    case : CaseModel
        A case with free departures, each train's starting at the case's departure.
    inner : callable
        ``inner(case, start=None, warm=None)``: the run curves optimised at
        fixed departures (pipeline.optimize.optimize).
    start, warm
        The start of the first inner optimisation, at the case's departures
        (as pipeline.optimize.optimize takes them).

    Returns
    -------
    Search
        Every run it kept, by departures, and the log of all it ran.
    """
    search = Search(case, inner, start, warm)
    search.evaluate(search.initial, "start")
    spacing, resolution = spacing_steps(case)
    for cycle in range(MAX_CYCLES):
        before = search.best()
        for name in case.timetable_s:
            low, high = feasible_steps(case, search.best(), name)
            if cycle == 0:
                scan(search, name, low, high, spacing)
            refine(search, name, low, high, spacing, resolution)
            polish(search, name, low, high, resolution)
        if search.best() == before or len(case.timetable_s) == 1:
            break
    return search


def optimize_departures(case: CaseModel, inner: Inner, start: layout.Trajectory | None = None,
                        warm: WarmStart | None = None) -> OptimizationResult:
    """The best run of :func:`search_departures`, its ``case`` at the chosen
    departures; its counts and wall time are the whole search's, and its
    message says where the departures ended and how many inner
    optimisations that took. A case cut to trains none of whose
    departures is free (the runner's warm-up keeps the first) is
    optimised as it is."""
    present = case.departures_s
    kept = {name: tuple(f for f in getattr(case, name) if f.train in present)
            for name in ("free_departures", "free_dwells", "free_run_times")}
    kept["free_departures"] = tuple(f._replace(followers=tuple(t for t in f.followers if t in present))
                                    for f in kept["free_departures"])
    if not any(kept.values()):
        return inner(dataclasses.replace(case, free_departures=(), free_dwells=(), free_run_times=()),
                     start=start, warm=warm)
    search = search_departures(dataclasses.replace(case, **kept), inner, start, warm)
    best = search.runs[search.best()]
    chosen = ", ".join(f"{name} {seconds:g} s" for name, seconds in search.seconds(search.best()).items())
    stages = {stage: sum(1 for s, *_ in search.log if s == stage) for stage in ("start", "scan", "refine", "polish")}
    return dataclasses.replace(
        best, **search.spent, wall_s=time.perf_counter() - search.started, timetable_evaluations=len(search.log),
        stop_reason=f"timetable chosen: {chosen}, the best of {len(search.log)} inner optimisations "
                    f"({', '.join(f'{n} {k}' for k, n in stages.items() if n)}); {best.stop_reason}")
