"""A second look along a warm-started sweep.

A chain's first scenario starts cold, and a scenario after one that did not
converge starts cold too; some of those runs stop at the iteration cap. A
converged run can also end at a stationary point that its neighbours show to
be beatable (an optimum more than NEIGHBOUR_RTOL above the line through
theirs). Each such scenario is run again from each converged neighbour's
run that it has not started from, and cold (from its baseline driver) if
it did not start so, and the better run is kept (better:
converged, and lower in energy if the run it replaces converged too). A run
kept can show its own neighbour beatable, so the runner goes in rounds
(pipeline.run.runner.run_again); each round rests on the ones before it alone,
so the tables do not depend on the worker count or on where a killed study
resumed.
"""
from __future__ import annotations

import numpy as np

NEIGHBOUR_RTOL = 0.002  # issue 8: no offset more than 0.2 % above the line through its two neighbours

# A first run that ended like this has nothing a neighbour's start could mend.
_FINAL = ("error", "infeasible")


def above_neighbours(energy_MJ: np.ndarray, rtol: float = NEIGHBOUR_RTOL) -> np.ndarray:
    """Indices of the interior points of a sweep (in axis order) whose energy
    lies more than ``rtol`` above the mean of its two neighbours'."""
    energy_MJ = np.asarray(energy_MJ, dtype=float)
    line = 0.5 * (energy_MJ[:-2] + energy_MJ[2:])
    return np.flatnonzero(energy_MJ[1:-1] > line * (1.0 + rtol)) + 1


COLD = ""  # a run again from no neighbour: the baseline driver's commands (warm_start_from "")


def retries(line: list[dict]) -> list[tuple[str, str]]:
    """(scenario id, neighbour id or COLD) of every run worth running again,
    along one line: its runs' summary rows in axis order (scenario_id,
    status, energy_MJ). Cold as well as from the neighbours: on the phase
    sweep at paper grade, the warm-started runs at offsets 11, 13 and 28 s
    stayed 0.2-0.7 % above their neighbours' line from either neighbour,
    where a cold start ended on it (13 s: 435.59 MJ cold, 437.49 from the
    chain, neighbours 439.35 and 430.84). Which of them were tried already
    is the runner's to know."""
    converged = [row["status"] == "converged" for row in line]
    suspect = {i for i, row in enumerate(line) if not converged[i] and row["status"] not in _FINAL}
    energies = np.array([row["energy_MJ"] for row in line], dtype=float)
    for i in above_neighbours(energies):
        if converged[i - 1] and converged[i] and converged[i + 1]:
            suspect.add(int(i))
    pairs = []
    for i in sorted(suspect):
        neighbours = [line[n]["scenario_id"] for n in (i - 1, i + 1) if 0 <= n < len(line) and converged[n]]
        pairs += [(line[i]["scenario_id"], source) for source in (*neighbours, COLD)]
    return pairs


def better(candidate: dict, incumbent: dict) -> bool:
    """Whether a run again (its summary row) replaces the row it was run for."""
    if candidate["status"] != "converged":
        return False
    return incumbent["status"] != "converged" or candidate["energy_MJ"] < incumbent["energy_MJ"]
