"""Rewrite paper_cases_stored.json from a fresh run: `make regression-data`.

Run it when a change is meant to move the paper cases' results; the diff of
the stored file then shows by how much, in review. It holds energies and
iteration counts, not statuses: a fix that makes a method converge must not
break it.
"""
import json
import tempfile
from pathlib import Path

from pipeline.output import io
from pipeline.run import runner
from pipeline.study import loading as study

HERE = Path(__file__).parent
ROOT = HERE.parents[1]


def main() -> None:
    loaded = study.load(ROOT / "studies" / "paper_cases.yaml")
    with tempfile.TemporaryDirectory() as folder, runner.make_executor("processes", 2) as executor:
        summary = runner.run_study(loaded, Path(folder), executor)
    cases = [{"trains[1].departure_s": float(r["trains[1].departure_s"]),
              "method": r["method"],
              "energy_MJ": round(float(r["energy_MJ"]), 4), "iterations": int(r["iterations"])}
             for _, r in summary.iterrows()]
    record = {"study": "paper_cases", "git_revision": io.git_revision(),
              "package_versions": io.package_versions(), "cases": cases}
    (HERE / "paper_cases_stored.json").write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {HERE / 'paper_cases_stored.json'} ({len(cases)} cases)")


if __name__ == "__main__":
    main()
