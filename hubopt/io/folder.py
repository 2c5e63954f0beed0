"""The files of a plan's folder, as ``hubopt plan`` and ``hubopt batch`` write them (:func:`write_plan_folder`)."""
from __future__ import annotations

import json
from pathlib import Path

from ..pipeline.outcome import Outcome
from .export import save_plan, write_program, write_waypoints_csv
from .report import write_report

PLAN_FILES = ("plan.json", "waypoints.csv", "config.toml", "report.html", "summary.json", "verify.json")
"""The files of every plan's folder, beside the robot program and the report's figures."""


def write_plan_folder(outcome: Outcome, folder: str | Path, force_control: bool = False) -> str:
    """Write plan.json, waypoints.csv, the robot program, config.toml, report.html with its figures,
    summary.json and verify.json into ``folder`` (which exists); return the robot program's file name."""
    folder = Path(folder)
    planned = outcome.planned
    save_plan(planned.plan, folder / "plan.json")
    write_waypoints_csv(planned.plan, planned.timing, folder / "waypoints.csv")
    program = write_program(planned.plan, folder, force_control=force_control, robot=planned.robot)
    planned.plan.config.to_toml(folder / "config.toml")
    write_report(planned, outcome.depth_map, outcome.figures, folder, outcome.verified)
    (folder / "summary.json").write_text(json.dumps(outcome.figures, indent=2))
    (folder / "verify.json").write_text(json.dumps(outcome.verified.to_dict(), indent=2))
    return program
