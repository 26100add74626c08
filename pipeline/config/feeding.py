"""The DC feeding circuit's schema: substations, their inverters, storages."""
from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from pipeline.config.base import NonNegative, Positive, Share, Strict


class Inverter(Strict):
    """A reversible substation's inverter (docs/model.md sec. 2): above start_V it
    takes current (e - start_V) / droop_ohm from the line, up to a cap, and
    returns ``efficiency`` of the power e I it takes to the grid."""
    start_V: Positive = Field(description="Line voltage above which the inverter takes current, > the EMF [V].")
    droop_ohm: Positive = Field(description="Slope of its droop line: 1 A more per droop_ohm volts more [ohm].")
    efficiency: Share = Field(description="Share of the power it takes from the line that reaches the grid [-].")
    max_power_W: Positive = Field(description=(
        "Its rating: the current is capped at max_power_W / start_V [W]."))
    # The tariff of returned energy against drawn energy: 1 credits it in
    # full, 0 counts it in the report but not in J.
    credit: Annotated[float, Field(ge=0, le=1)] = Field(1.0, description=(
        "Share of the returned energy's value credited to J, against drawn energy [-]."))


class Substation(Strict):
    """A rectifier substation: an EMF behind an internal resistance, with a
    diode, so it never absorbs current; optionally an inverter beside it."""
    position_m: float = Field(description="Line position of the substation [m].")
    emf_V: Positive = Field(description="No-load voltage E_m of the source [V].")
    resistance_ohm: Positive = Field(description="Internal resistance R_m of the source [ohm].")
    inverter: Inverter | None = Field(None, description=(
        "An inverter returning regeneration to the grid (a reversible substation); none by default."))

    @model_validator(mode="after")
    def _inverter_above_emf(self):
        if self.inverter is not None and self.inverter.start_V <= self.emf_V:
            raise ValueError(f"inverter.start_V must be > emf_V, or the rectifier feeds the inverter "
                             f"(got {self.inverter.start_V} <= {self.emf_V})")
        return self


class Storage(Strict):
    """A wayside storage (docs/model.md sec. 2): a node at position_m that charges
    from the line above charge_above_V and discharges into it below
    discharge_below_V, each by a droop line (1 A per droop_ohm volts past the
    threshold) capped at max_power_W, the current tapered linearly to zero
    over the last taper_soc before soc_max (charging) or soc_min
    (discharging). What it holds at the end against its initial_soc is priced
    into J at its discharge efficiency (kernels.costate)."""
    position_m: float = Field(description="Line position of the storage [m].")
    capacity_MJ: Positive = Field(description="Energy it holds at state of charge 1 [MJ].")
    soc_min: Annotated[float, Field(ge=0, lt=1)] = Field(0.1, description="Lowest state of charge [-].")
    soc_max: Annotated[float, Field(gt=0, le=1)] = Field(0.9, description="Highest state of charge [-].")
    initial_soc: Annotated[float, Field(ge=0, le=1)] = Field(0.5, description=(
        "State of charge at the start of the run, in [soc_min, soc_max] [-]."))
    max_power_W: Positive = Field(description="Power limit, charging or discharging: |I| <= max_power_W / e [W].")
    charge_efficiency: Share = Field(0.95, description="Share of the power it draws that is stored [-].")
    discharge_efficiency: Share = Field(0.95, description=(
        "Share of the stored energy it releases that reaches the line [-]."))
    charge_above_V: Positive = Field(description="Line voltage above which it charges [V].")
    discharge_below_V: Positive = Field(description="Line voltage below which it discharges, < charge_above_V [V].")
    droop_ohm: Positive = Field(description="Slope of its droop lines: 1 A more per droop_ohm volts [ohm].")
    taper_soc: Annotated[float, Field(gt=0, le=1)] = Field(0.05, description=(
        "Width of the SOC band before each bound over which its current tapers to zero [-]."))
    control: Literal["rule", "optimised"] = Field("rule", description=(
        "rule: by its voltage thresholds alone; optimised: on top of them, a schedule of charge and "
        "discharge commands, one each per time step, optimised jointly with the trains' controls "
        "(lbfgsb, exact_cg), each raising its path from what the thresholds ask towards its power limit [-]."))
    command_fade_V: Positive = Field(50.0, description=(
        "Optimised control only: its scheduled charging fades to zero over this band as the line falls "
        "to discharge_below_V, its scheduled discharging as the line rises to the highest substation "
        "emf_V [V]."))

    @model_validator(mode="after")
    def _consistent(self):
        problems = []
        if self.soc_max <= self.soc_min:
            problems.append(f"soc_max must be > soc_min (got {self.soc_max} <= {self.soc_min})")
        elif not self.soc_min <= self.initial_soc <= self.soc_max:
            problems.append(f"initial_soc must be in [soc_min, soc_max] = [{self.soc_min}, {self.soc_max}] "
                            f"(got {self.initial_soc})")
        elif self.taper_soc > self.soc_max - self.soc_min:
            problems.append(f"taper_soc must be <= soc_max - soc_min = {self.soc_max - self.soc_min:g} "
                            f"(got {self.taper_soc})")
        if self.charge_above_V <= self.discharge_below_V:
            problems.append(f"charge_above_V must be > discharge_below_V, or it charges and discharges at "
                            f"once (got {self.charge_above_V} <= {self.discharge_below_V})")
        if problems:
            raise ValueError("; ".join(problems))
        return self


class Feeding(Strict):
    """The DC feeding circuit (docs/model.md sec. 2)."""
    line_resistance_ohm_per_m: NonNegative = Field(description=(
        "Loop resistance r per metre of line, feeder plus rail, tracks tied [ohm/m]."))
    min_voltage_V: Positive = Field(description=(
        "Lowest allowed train voltage: traction is cut to keep every pantograph at or above it [V]."))
    substations: list[Substation] = Field(min_length=1, description="The substations feeding the line.")
    storages: list[Storage] = Field(default_factory=list, description="Wayside storages; none by default.")
