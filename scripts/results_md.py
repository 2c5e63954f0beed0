"""Write docs/results.md from the benchmarks' JSON files in results/: ``.venv/bin/python scripts/results_md.py``.

Every figure in the page comes from a file a benchmark wrote; a benchmark not run shows as such.  The tests
check that the committed page is what this script makes of the committed JSON files.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
PAGE = ROOT / "docs" / "results.md"


def _f(x: Any, digits: int = 1) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, float)):
        return f"{x:,.{digits}f}" if isinstance(x, float) else f"{x:,d}"
    return str(x)


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in rows]


def contact(d: dict) -> list[str]:
    p = d["plane_12N"]
    out = ["The contact model on a plane at 12 N (the paper's Table 1), against the closed-form patch of a plane:", ""]
    out += _table(["figure", "model", "closed form"], [
        ["approach h [mm]", _f(p["h_mm"], 4), "-"],
        ["patch width [mm]", _f(p["patch_width_mm"], 2), _f(p["patch_width_analytic_mm"], 2)],
        ["patch length [mm]", _f(p["patch_length_mm"], 2), _f(p["patch_length_analytic_mm"], 2)],
        ["contact area [mm^2]", _f(p["contact_area_mm2"], 1), "-"],
        ["peak pressure [MPa]", _f(p["peak_pressure_mpa"], 4), "-"],
        ["peak depth of one pass at 10 mm/s [um]", _f(p["peak_depth_um_per_pass_10mm_s"], 2), "-"]])
    out += ["", "Convergence in the disc's elements (h against the finest grid):", ""]
    out += _table(["elements", "h [mm]", "relative difference"],
                  [[_f(r["elements"]), _f(r["h_mm"], 5), f"{r['rel_diff_to_finest']:.2e}"]
                   for r in d["element_convergence"]])
    return out


def dwell(d: dict) -> list[str]:
    out = [f"One path's dwell NLP ({d['problem']}): Ipopt with exact derivatives against the paper's SLSQP "
           "(finite differences) and the LP bound without the acceleration limit.", ""]
    out += _table(["n", "m", "Ipopt [s]", "iterations", "gap to LP bound", "SLSQP [s]", "speed-up"],
                  [[_f(r["n"]), _f(r["m"]), _f(r["ipopt_s"], 3), _f(r["ipopt_iterations"]),
                    _pct(r["ipopt_gap_to_lp"]), _f(r.get("slsqp_fd_s"), 2), _f(r.get("speedup_vs_slsqp_fd"), 0)]
                   for r in d["sizes"]])
    return out


def segmentation(d: dict) -> list[str]:
    out = [f"Segmentation of the shipped hubs' faces (target: {d.get('target', '-')}):", ""]
    out += _table(["model", "sweep", "r [mm]", "wall [s]", "sub-regions", "curves", "segments"],
                  [[r["model"], r["sweep"], _f(r["r_mm"]), _f(r["wall_s"], 3), _f(r["cells"]), _f(r["curves"]),
                    _f(r["segments"])] for r in d["runs"]])
    return out


def sequencing(d: dict) -> list[str]:
    out = ["Sequencing: the heuristic and the paper's GA + TSP against the exact subset DP.", "",
           "Random instances:", ""]
    out += _table(["sub-regions", "instances", "heuristic within 1 %", "GA + TSP within 1 %", "speed-up"],
                  [[n, _f(s["summary"]["instances"]), _pct(s["summary"]["heuristic_within_1pct"]),
                    _pct(s["summary"]["ga_tsp_within_1pct"]), _f(s["summary"]["speedup_heuristic_vs_ga_tsp"], 0)]
                   for n, s in d["random"].items()])
    out += ["", "The shipped hubs (move time between sub-regions [s]):", ""]
    out += _table(["model", "sweep", "sub-regions", "exact", "heuristic", "GA + TSP"],
                  [[h["model"], h["sweep"], _f(h["n"]), _f(h.get("exact_interval_s"), 1),
                    _f(h["heuristic_interval_s"], 1), _f(h["ga_tsp_interval_s"], 1)] for h in d["hubs"]])
    return out


def table2(d: dict) -> list[str]:
    out = ["The paper's Table 2 (A: plain raster; B: sub-regions in plain order; C: ordered; D: ordered, fewer "
           "sub-regions), on the shipped half hub, beside the paper's figures:", ""]
    rows = []
    for case, r in d["cases"].items():
        p = d["paper"].get(case, {})
        rows.append([case, _f(r.get("regions")), _f(r["lifts"]), _f(r["interval_mm"], 0), _f(r["total_s"], 0),
                     _f(p.get("regions")), _f(p.get("lifts")), _f(p.get("interval_mm")), _f(p.get("total_s"))])
    out += _table(["case", "sub-regions", "lifts", "interval [mm]", "total [s]", "paper: sub-regions", "lifts",
                   "interval [mm]", "total [s]"], rows)
    out += ["", "The paper's order of the cases: " + ", ".join(
        f"{k.replace('_', ' ')}: {_f(v)}" for k, v in d.get("order_holds", {}).items()) + "."]
    return out


def greedy_vs_global(d: dict) -> list[str]:
    out = ["Spacing: the paper's derivative-free greedy, the exact-gradient greedy and the global NLP on the same "
           "runs (a strip of the paper's section 4.2 and a whole ring).", ""]
    out += _table(["case", "method", "MR [um]", "RMS [um]", "within tolerance", "largest over-grind [um]",
                   "grinding [s]", "wall [s]"],
                  [[c["name"], c["method"], _f(c["mr_um"], 2), _f(c["rms_um"], 1), _pct(c["within_tol"]),
                    _f(c["max_over_um"], 2), _f(c["grinding_s"], 1), _f(c["wall_s"], 1)] for c in d["cases"]])
    out += ["", "Targets: " + ", ".join(f"{k.replace('_', ' ')} {_f(v, 3)}" for k, v in d["targets"].items()) + "."]
    return out


def refine(d: dict) -> list[str]:
    out = ["The feed refinement's NLP solved with the Hessian built from its structure and with CasADi's automatic "
           "one, the same start, in one run (best of the repeats):", ""]
    return out + _table(["model", "waypoints", "poses", "structured [s]", "automatic [s]", "ratio", "iterations",
                         "largest feed difference [mm/s]"],
                        [[r["model"], _f(r["waypoints"]), _f(r["poses"]), _f(r["structured_s"], 2),
                          _f(r["automatic_s"], 2), _f(r["speedup"], 2) + "x", " / ".join(map(str, r["iterations"])),
                          f"{r['max_feed_difference_mm_s']:.1e}"] for r in d["rows"]])


def full_plan(d: dict) -> list[str]:
    modes = [m for m in ("greedy", "global") if m in d]
    out = ["The whole plan of the default hub (`models/hub5.ply`), each mode in its own process; the depth figures "
           "are the removal simulator's over its 1 mm cloud of the face.", ""]
    keys = [("wall [s]", "wall_s", 0), ("peak memory [MB]", "peak_mem_mb", 0), ("sub-regions", "sub_regions", 0),
            ("passes", "passes", 0), ("lifts", "lifts", 0), ("grinding [s]", "grinding_s", 0),
            ("total [s]", "total_s", 0), ("MR [um]", "mr_um", 2), ("RMS [um]", "rms_um", 2),
            ("largest over-grind [um]", "max_over_um", 2), ("bottomed poses", "bottomed_poses", 0),
            ("spacing stage [s]", "spacing_s", 1), ("feed refinement [s]", "refine_s", 1)]
    rows = [["within tolerance"] + [_pct(d[m].get("within_tol")) for m in modes]]
    rows += [[name] + [_f(d[m].get(key), dg) for m in modes] for name, key, dg in keys]
    out += _table(["figure"] + modes, rows)
    mvs = d["greedy"].get("model_vs_sim") if "greedy" in d else None
    if mvs:
        out += ["", f"The greedy plan's {mvs['model']} model against the simulator, by distance to the face's edge "
                "(both on the same points):", ""]
        out += _table(["points", "count", "simulated within tolerance", "model within tolerance",
                       "simulated - model [um]"],
                      [[k.replace("_", " "), _f(v["points"]), _pct(v["sim_within_tol"]), _pct(v["model_within_tol"]),
                        f"{v['sim_minus_model_mean_um']:+.2f} +- {v['sim_minus_model_std_um']:.2f}"]
                       for k, v in mvs.items() if isinstance(v, dict)])
    if "targets" in d:
        out += ["", "Targets: " + ", ".join(f"{k.replace('_', ' ')}: {_f(v)}" for k, v in d["targets"].items())
                + "."]
    return out


def verify(d: dict) -> list[str]:
    out = ["The verifier on written plans: its figures, the planner's own prediction beside them, and the change of "
           "its depth when its resolution is halved (half the element size, station and integration steps):", ""]
    rows = []
    for c in d["cases"]:
        fine = c.get("finer", {})
        rows.append([c["model"], c["spacing"], c.get("commit") or "-", _pct(c["within_tol"]),
                     _pct(c.get("planner_within_tol")),
                     _f(c["max_over_um"], 2), _f(c["over_points"]), _f(c.get("planner_max_over_um"), 2),
                     _f(c.get("planner_vs_verifier_rms_um"), 2), _f(c["verify_wall_s"], 0),
                     _f(fine.get("depth_change_rms_um"), 2), _f(fine.get("depth_change_max_um"), 2),
                     {True: "passed", False: "failed"}.get(c.get("gate_passed"), "-")])
    out += _table(["model", "spacing", "commit", "within tol. (verifier)", "within tol. (planner)",
                   "largest over-grind [um]",
                   "points over", "planner's over-grind [um]", "planner - verifier RMS [um]", "verifier [s]",
                   "halved resolution: change RMS [um]", "change max [um]", "quality gate"], rows)
    out += ["", "Targets: " + ", ".join(f"{k.replace('_', ' ')}: {_f(v)}" for k, v in d["targets"].items())]
    return out


def _band_head(band: dict) -> str:
    lo, hi = band["lo_mm"], band["hi_mm"]
    return f"{lo:g}+ mm" if hi is None else f"{lo:g}-{hi:g} mm"


def wheels(d: dict, intro: str = "Every shipped model and the real wheels of `../shared/wheels/`, planned with the "
           "units' scale alone (the wheel frame found by `--axis auto`), judged by the verifier:") -> list[str]:
    out = [intro, ""]
    rows = []
    for r in d["rows"]:
        rows.append([r["model"], r.get("commit") or "-", _f(r["scale"], 4), "yes" if r["planned"] else "no",
                     _f(r["exit"]), _pct(r["reachable_share"]), _pct(r.get("reachable_along_passes_share")),
                     _pct(r["within_tol_reachable"]),
                     _pct(r["within_tol_face"]), _f(r["max_over_um"], 2), _f(r["over_points"]), _f(r["collisions"]),
                     _f(r.get("program_s"), 0), _f(r.get("air_s"), 0), _f(r["wall_s"], 0),
                     (r["error"] or "").replace("|", "/")[:160]])
    out += _table(["model", "commit", "scale", "planned", "exit", "reachable", "reachable along the passes",
                   "within tol. (reachable)",
                   "within tol. (face)", "largest over-grind [um]", "points over", "collisions", "program [s]",
                   "in the air [s]", "wall [s]", "error or warning"], rows)
    out += ["", "Wheel frames found: " + "; ".join(f"{r['model']}: {r['axis']}" for r in d["rows"] if r["axis"])]
    from hubopt.verify.verifier import BAND_TABLES
    for key, what, note in BAND_TABLES:
        banded = [r for r in d["rows"] if r.get(key)]
        if not banded:
            continue
        # a plan's verify.json leaves out a band that holds none of its points: the columns are every row's bands
        heads = sorted({_band_head(b): b["lo_mm"] for r in banded for b in r[key]}.items(), key=lambda kv: kv[1])
        out += ["", f"The reachable face by distance to {what} (`{key}` of each plan's `verify.json`): each band's "
                f"share of the area / share within tolerance / share the program leaves untouched.{note}", ""]
        cells = [{_band_head(b): f"{_pct(b['area_share'])} / {_pct(b['within_tol'])} / {_pct(b['untouched'])}"
                  for b in r[key]} for r in banded]
        out += _table(["model"] + [h for h, _ in heads],
                      [[r["model"]] + [c.get(h, "-") for h, _ in heads] for r, c in zip(banded, cells)])
    if d.get("not_run"):
        out += ["", "Not run: " + ", ".join(d["not_run"])]
    if "targets" in d:
        out += ["", "Targets: " + ", ".join(f"{k.replace('_', ' ')}: {_f(v)}" for k, v in d["targets"].items())]
    return out


def wheels_with_config(d: dict) -> list[str]:
    configs = sorted({"`" + " ".join((r.get("config") or "the defaults").split()) + "`" for r in d["rows"]})
    return wheels(d, f"The same benchmark with the configuration {', '.join(configs)} (each row's `config`); the "
                     "rows of `results/wheels.json` are the defaults'.")


def cell(d: dict) -> list[str]:
    out = [f"The robot cell against the plan of {d['plan']} ({d['waypoints']} waypoints): each arm in the default "
           "cell, then the default arm with the wheel at other distances from its base (the rotation searched "
           "every 5 deg). Margins are the least over the reached waypoints.", ""]
    rows = [[r["case"], "yes" if r["reachable"] else "no", f"{r['unreachable_waypoints']} / {r['waypoints']}",
             _f(r["contact_runs_unreachable"]), _f(r["min_joint_margin_deg"], 1), _f(r["min_wrist_deg"], 1),
             _pct(r["max_joint_speed_ratio"]), _f(r["air_joint_moves"]), _f(r["wheel_rotation_deg"], 0),
             _f(r["wall_s"], 1)] for r in d["rows"]]
    return out + _table(["case", "runs the program", "out of reach", "contact runs out of reach",
                         "least joint margin [deg]", "least abs(axis 5) [deg]", "largest joint speed / limit",
                         "joint moves in the air", "wheel rotation [deg]", "wall [s]"], rows)


def batch(d: dict) -> list[str]:
    out = [f"The small study of `hubopt.batch.example` ({d['plans']} plans of an annular plate at forces "
           f"{', '.join(f'{f:g}' for f in d['forces_n'])} N, coarse settings) on a LocalCluster of 1 and of 2 worker "
           "processes, warmed up before the clock starts, in rounds of (1 worker, 2 workers):", ""]
    out += _table(["round", "1 worker [s]", "2 workers [s]", "speed-up", "statuses"],
                  [[str(i + 1), _f(r["workers_1_s"], 1), _f(r["workers_2_s"], 1), _f(r["speedup"], 2),
                    ", ".join(sorted(set(r["workers_1_status"]) | set(r["workers_2_status"])))]
                   for i, r in enumerate(d["rounds"])])
    out += ["", f"Speed-up on 2 workers, the median of the rounds: {d['speedup']:.2f} (target: at least "
                f"{d['targets']['speedup_at_least']:g})."]
    return out


def calibrate(d: dict) -> list[str]:
    out = ["Simulated ground parts: each planned coarsely, then its program replayed by the verifier with a known "
           "process (K, paper wear, force rise at touch-down) at a finer resolution and on other points than the "
           "plan's; the scan is that surface every 0.3 mm with noise, outliers and a rigid misalignment. Errors "
           "of the fitted coefficients against the true ones; the measured depth against the simulated at the "
           "plan's points (p50, p90 of the absolute error).", ""]
    rows = [[r["case"], _f(r["noise_um"], 0), f"{_f(max(map(abs, r['rotation_deg'])), 0)} deg, "
             f"{_f(max(map(abs, r['translation_mm'])), 0)} mm", r["registration_start"], _f(r["fit_rms_um"], 1),
             f"{_f(r['depth_error_p50_um'], 2)} / {_f(r['depth_error_p90_um'], 2)}",
             f"{100 * r['preston_k_error']:+.2f} %", f"{100 * r['wear_per_s_error']:+.1f} %",
             f"{100 * r['landing_rise_s_error']:+.1f} %", _f(r["fitted"]["fit_rms_um"], 2),
             _f(r["measure_s"], 0)] for r in d["cases"]]
    out += _table(["case", "noise [um]", "misalignment (largest)", "registration start", "scan fit RMS [um]",
                   "depth error p50 / p90 [um]", "K error", "wear rate error", "rise time error",
                   "calibration residual [um]", "measure [s]"], rows)
    t = d["targets"]
    out += ["", f"Targets: K within {100 * t['preston_k_within']:g} %, the wear rate within "
                f"{100 * t['wear_per_s_within']:g} %."]
    if "ignored" in d:
        ig = d["ignored"]
        name = Path(ig["plan"]).name
        out += ["", f"What paper wear and a force rise at touch-down do to the verified result of {name}'s plan "
                f"when the plan ignores them (paper changed: {ig['paper_change']}):", ""]
        out += _table(["process", "within tolerance", "MR [um]", "points over", "largest over-grind [um]"],
                      [[r["case"], _pct(r["within_tol"]), _f(r["mr_um"], 2), _f(r["over_points"]),
                        _f(r["max_over_um"], 1)] for r in ig["rows"]])
    return out


def rework(d: dict) -> list[str]:
    out = ["The loop on simulated parts: planned, ground by a process the plan did not know (lower K, paper wear, "
           "force rise at touch-down; the verifier at a finer resolution, on other points), scanned (5 um noise, 1 % "
           "outliers, misaligned), measured, calibrated, and reworked with the calibrated model. \"True\" is the "
           "rework's program replayed with the true process on the truly ground surface; \"verified\" is what "
           "`hubopt rework` reports.", ""]
    rows = [[r["case"], _pct(r["first_true_within_tol"]), _pct(r["measured_within_tol"]),
             f"{_f(r['rework_force_n'], 2)} N, {r['rework_passes']} passes, {_f(r['rework_grinding_s'], 0)} s "
             f"(first {_f(r['first_grinding_s'], 0)} s)", _pct(r["rework_verified_within_tol"]),
             _pct(r["second_true_within_tol"]), f"{r['first_true_over_points']} / {r['second_true_over_points']}",
             _f(r["second_true_max_over_um"], 1),
             "passed" if r.get("rework_gate_passed") else "; ".join(r.get("rework_gate_reasons", [])) or "failed"]
            for r in d["cases"]]
    return out + _table(["case", "first grind, true", "measured", "rework", "rework, verified",
                         "after rework, true", "points over, true (first / after)",
                         "largest over-grind after [um]", "rework's quality gate"], rows)


SECTIONS: list[tuple[str, str, str, Callable[[dict], list[str]]]] = [
    ("full_plan", "The whole plan", "benchmarks/full_plan.py", full_plan),
    ("greedy_vs_global", "Spacing planners", "benchmarks/greedy_vs_global.py", greedy_vs_global),
    ("table2", "Segmentation and sequencing against the paper's Table 2", "benchmarks/table2.py", table2),
    ("sequencing", "Sequencing", "benchmarks/sequencing.py", sequencing),
    ("segmentation", "Segmentation", "benchmarks/segmentation.py", segmentation),
    ("dwell", "Dwell time along one path", "benchmarks/dwell.py", dwell),
    ("contact", "Contact model", "benchmarks/contact.py", contact),
    ("refine", "Feed refinement", "benchmarks/refine.py", refine),
    ("verify", "Verification", "benchmarks/verify.py", verify),
    ("wheels", "Real wheels", "benchmarks/wheels.py", wheels),
    ("wheels_beside", "Real wheels with the disc beside the passes (`[plan] cross = \"beside\"`)",
     "benchmarks/wheels.py --config", wheels_with_config),
    ("wheels_amax", "Real wheels with a faster change of feed (`[process] a_max_mm_s2 = 100`)",
     "benchmarks/wheels.py --config", wheels_with_config),
    ("cell", "The robot cell", "benchmarks/cell.py", cell),
    ("batch", "Batches on Dask", "benchmarks/batch.py", batch),
    ("calibrate", "Measurement and calibration", "benchmarks/calibrate.py", calibrate),
    ("rework", "Rework of a measured part", "benchmarks/rework.py", rework),
]


def page(results: Path = RESULTS) -> str:
    """The text of docs/results.md from the JSON files in ``results``."""
    out = ["# Measured results", "",
           "Generated by `scripts/results_md.py` from the JSON files that the benchmarks write to `results/`; "
           "each section names its benchmark and file. Run a benchmark, then the script, to bring a section up to "
           "date. Times are wall times on the 2-core machine the benchmark ran on.", ""]
    for name, title, script, fn in SECTIONS:
        path = results / f"{name}.json"
        out += [f"## {title}", "", f"`{script}` -> `results/{name}.json`", ""]
        out += fn(json.loads(path.read_text())) if path.exists() else ["Not run."]
        out += [""]
    return "\n".join(out)


if __name__ == "__main__":
    PAGE.parent.mkdir(exist_ok=True)
    PAGE.write_text(page())
    print(f"wrote {PAGE.relative_to(ROOT)}")
    sys.exit(0)
