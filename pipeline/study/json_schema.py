"""A study file's JSON Schema for editors (studies/schema.json): the
scenario's schema and the study-level blocks, with the keys the importers
resolve when a study is read (open_data, the CSV tables).
"""
from __future__ import annotations

from pipeline.config import Calibration, Reference, Scenario, Service
from pipeline.importers import line_csv


def _without_required(node: object):
    if isinstance(node, dict):
        return {k: _without_required(v) for k, v in node.items() if k != "required"}
    if isinstance(node, list):
        return [_without_required(v) for v in node]
    return node


def study_json_schema() -> dict:
    """JSON Schema of a study file, for editors (studies/schema.json).

    Nothing is required at any level, since base files and train_defaults
    may supply any key; unknown keys are still errors, which is what catches
    typos while typing. The full check is ``python -m pipeline validate``.
    """
    schema = _without_required(Scenario.model_json_schema())
    defs = schema.setdefault("$defs", {})
    defs.update(_without_required(Calibration.model_json_schema(ref_template="#/$defs/{model}"))
                .get("$defs", {}))
    defs["Calibration"] = {k: v for k, v in _without_required(
        Calibration.model_json_schema(ref_template="#/$defs/{model}")).items() if k != "$defs"}
    defs["Reference"] = _without_required(Reference.model_json_schema())
    defs["Service"] = _without_required(Service.model_json_schema())
    axis = {"anyOf": [{"type": "array", "minItems": 1},
                      {"type": "object", "additionalProperties": False,
                       "properties": {k: {"type": "number", "description": text} for k, text in (
                           ("start", "First value of the range."),
                           ("stop", "Last value of the range, included when on the grid."),
                           ("step", "Spacing of the range's values, > 0."))}}]}
    sweep_kinds = {"grid": "Axes combined as a product: dotted path -> values.",
                   "zip": "Axes advanced together, of equal lengths: dotted path -> values."}
    schema["properties"].update({
        "name": {"type": "string", "description": "The study's name; the file name without .yaml if absent."},
        "description": {"type": "string", "description": "What the study is for, in prose."},
        "base": {"anyOf": [{"type": "string"}, {"type": "array", "items": {"type": "string"}}],
                 "description": "Study files (relative to this one) merged under it; this file's own keys win."},
        "train_defaults": {"$ref": "#/$defs/Train",
                           "description": "Train keys merged under every train; each train's own keys win."},
        "sweep": {"type": "object", "additionalProperties": False, "properties": {
            **{kind: {"type": "object", "additionalProperties": axis, "description": text}
               for kind, text in sweep_kinds.items()},
            "warm_start": {"type": "string", "description": (
                "A swept numeric path: scenarios differing only in it run in chains ordered by it "
                "(16 each), each optimised from the optimum of the one before; a run that did not "
                "converge, or ended above its neighbours' line, is run again from a converged neighbour.")}},
            "description": "Values to vary over the study's scenarios (grid and zip combine as a product)."},
        "calibration": {"$ref": "#/$defs/Calibration",
                        "description": "Fit parameters so that cases' optimal energies match their targets."},
        "reference": {"$ref": "#/$defs/Reference",
                      "description": "Published energies to set the results beside."},
        "services": {"type": "array", "items": {"$ref": "#/$defs/Service"}, "description": (
            "Timetable patterns, each generating trains after the explicit ones (every number sweepable)")},
        "open_data": {"type": "object", "additionalProperties": False, "properties": {
            "track": {"type": "string", "description": "A TTOBench track JSON, relative to the study file: "
                      "its grades, speed limits and stops become line keys."},
            "train": {"type": "string", "description": "A TTOBench train JSON, relative to the study file: "
                      "its characteristics become train_defaults."},
            "journey": {"type": "string", "description": "A TTOBench journey JSON, relative to the study file: "
                        "one train (run first, or amended by the study's train of its name) whose stops and "
                        "timing points become stops and passing_points; its track too, unless track is given."}},
            "description": "Open data read into the study (pipeline.importers.ttobench); the study's own keys win."},
    })
    line_csv.add_to_json_schema(schema)
    schema["title"] = "runcurve study"
    return schema
