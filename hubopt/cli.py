"""The command line: ``hubopt plan`` (the whole plan of a hub, verified), ``hubopt verify`` (a written plan
verified again), ``hubopt measure``, ``hubopt calibrate`` and ``hubopt rework`` (after grinding: the scans read
as depth, the process model fitted to them, a corrective plan for what is still missing), ``hubopt batch`` (many
plans on Dask), ``hubopt layout`` (segmentation and sequencing only) and ``hubopt footprint`` (the contact
demo)."""
from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import shutil
import signal
import sys
import tempfile
from pathlib import Path

from .errors import InputError, SolveError
from .params import ProcessParams

log = logging.getLogger("hubopt")


def _params(path: str | None) -> ProcessParams:
    return ProcessParams() if path is None else ProcessParams.from_toml(path)


def _check_out(out: Path, overwrite: bool) -> None:
    """Refuse an output folder that cannot be written, before any work: a file in its place or above it, a
    folder that is not empty (unless ``overwrite``: it is then replaced whole), an ancestor without write
    permission."""
    if out.exists():
        if not out.is_dir():
            raise InputError(f"--out {out}: exists and is not a folder")
        entries = sorted(q.name for q in out.iterdir())
        if entries and not overwrite:
            count = f"{len(entries)} entr{'y' if len(entries) == 1 else 'ies'}"
            raise InputError(f"--out {out}: the folder is not empty ({count}, e.g. {entries[0]}); give a new or empty "
                             "folder, or --overwrite to replace it whole")
        base = out.parent
    else:
        base = out.parent
        while not base.exists() and base != base.parent:
            base = base.parent
        if not base.is_dir():
            raise InputError(f"--out {out}: {base} is a file, so no folder can be made below it")
    if not os.access(base, os.W_OK | os.X_OK):
        raise InputError(f"--out {out}: no permission to write in {base}")


_PUBLISHED: list[Path] = []
"""The folders this run has published (for the message of an interruption)."""
_STAGING: list[tuple[Path, list[Path]]] = []
"""The staging folders of the run (each with the folders made for it), removed when a signal stops it."""


@contextlib.contextmanager
def _staged(out: Path):
    """A temporary folder beside ``out`` to write into; published as ``out`` with one rename when the block ends
    (an existing ``out`` is moved aside first and removed after), removed with the folders made for it when the
    block fails or is interrupted, so that a run leaves a whole folder or nothing."""
    made = []
    parent = out.parent
    while not parent.exists():
        made.append(parent)
        parent = parent.parent
    for d in reversed(made):
        d.mkdir()
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".hubopt-tmp", dir=out.parent))
    entry = (tmp, made)
    _STAGING.append(entry)
    try:
        yield tmp
        with _signals_held():
            if out.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".hubopt-old", dir=out.parent))
                os.rename(out, old / "x")
                os.rename(tmp, out)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.rename(tmp, out)
            _PUBLISHED.append(out)
    except BaseException:
        _unstage(tmp, made)
        raise
    finally:
        _STAGING.remove(entry)


def _unstage(tmp: Path, made: list[Path]) -> None:
    """Remove a staging folder and the folders made for it."""
    shutil.rmtree(tmp, ignore_errors=True)
    for d in made:
        with contextlib.suppress(OSError):
            d.rmdir()


def _stop_now(signum, frame):
    """SIGINT or SIGTERM: the staging folders removed, one line, and the process ends at once with 128 + the
    signal's number.  Raising instead would unwind through whatever runs, and inside a C extension (Ipopt in a
    CasADi call) that prints the extension's own warning and traceback first."""
    for tmp, made in list(_STAGING):
        _unstage(tmp, made)
    _interrupted(Interrupted(signum))
    sys.stderr.flush()
    os._exit(128 + signum)


@contextlib.contextmanager
def _signals_held():
    """SIGINT and SIGTERM held back while a folder is swapped in (delivered after)."""
    sigs = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def cmd_footprint(args: argparse.Namespace) -> None:
    """Contact patch, footprint and one-pass depth on a plane for the given (or the paper's) parameters."""
    import numpy as np

    from .io.plot import plot_contact
    from .model.contact import DiscGrid, Plane, plane_frames, solve_contact
    from .model.feasibility import force_window
    from .model.removal import footprint

    params = _params(args.config)
    out = Path(args.out)
    _check_out(out, args.overwrite)
    if not (math.isfinite(args.feed) and params.v_min_mm_s <= args.feed <= params.v_max_mm_s):
        raise InputError(f"--feed {args.feed:g}: expected a feed in [{params.v_min_mm_s:g}, {params.v_max_mm_s:g}] "
                         "mm/s ([process] v_min_mm_s, v_max_mm_s)")
    bottom = force_window(params, 1.0, 1.0).bottom_n
    for F in args.force:
        if not (math.isfinite(F) and 0 < F <= bottom):
            raise InputError(f"--force {F:g}: expected a force in (0, {bottom:.4g}] N (above it the pad bottoms out "
                             "on a plane)")
    plane = Plane(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    summary = {"params": params.to_dict(), "feed_mm_s": args.feed, "forces": {}}
    with _staged(out) as tmp:
        for F in args.force:
            c = solve_contact(plane_frames(params), plane, params, DiscGrid(), force_n=F)
            fp = footprint(c, params, spacing_mm=0.1)
            length, width = fp.extent()
            prof = fp.pass_profile(args.feed)
            summary["forces"][f"{F:g}N"] = {"h_mm": c.h_mm, "patch_length_mm": length, "patch_width_mm": width,
                                             "peak_pressure_mpa": float(c.pressure_mpa.max()),
                                             "peak_depth_um_per_pass": float(prof.max())}
            fig = plot_contact(c, fp, args.feed, title=f"plane, F = {F:g} N")
            fig.savefig(tmp / f"footprint_{F:g}N.png", dpi=110)
            log.info("F = %g N: h = %.4f mm, patch %.1f x %.1f mm, peak depth %.1f um per pass at %g mm/s",
                     F, c.h_mm, width, length, prof.max(), args.feed)
        (tmp / "footprint.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary["forces"], indent=2))
    print(f"wrote {out}/footprint.json and footprint_*.png")


def cmd_layout(args: argparse.Namespace) -> None:
    """Segment a hub's face, lay passes at a fixed gap in every sub-region and sequence them: the pipeline's
    first stages (:func:`~hubopt.pipeline.plan.layout_face`, :func:`~hubopt.pipeline.plan.sequence_cells`)
    without the removal model."""
    import dataclasses

    from .geometry.passes import count_lifts, layout_cells, zigzag
    from .io.plot import plot_segmentation
    from .pipeline.config import Config
    from .pipeline.plan import layout_face, sequence_cells

    config = Config() if args.config is None else Config.from_toml(args.config)
    out = Path(args.out)
    _check_out(out, args.overwrite)
    config = dataclasses.replace(config, plan=dataclasses.replace(
        config.plan, sweep=args.sweep, sweep_angle_deg=args.angle, r_mm=args.r, pass_gap_mm=args.gap,
        sequencing="auto", seed=args.seed))
    layout = layout_face(args.model, config, scale=args.scale, axis=_axis(args.axis))
    seg, moves = layout.segmentation, config.moves
    cells = layout_cells(seg, layout.lifter, args.gap, 1.0)
    sequenced = sequence_cells(dict(enumerate(cells)), layout, config)
    seq, paths = sequenced.sequence, sequenced.paths
    contact_mm = sum(p.contact_length_mm for p in paths)
    summary = {"model": layout.model, "sweep": args.sweep, "r_mm": args.r, "gap_mm": args.gap,
               "sub_regions": len(seg.cells), "passes": sum(len(c) for c in cells), "lifts": seq.lifts,
               "interval_mm": seq.interval_mm, "interval_s": seq.interval_s,
               "grinding_s_at_contact_feed": contact_mm / moves.contact_feed_mm_s,
               "total_s": contact_mm / moves.contact_feed_mm_s + seq.interval_s,
               "order": seq.order.tolist(), "types": seq.types.tolist(), "sequencing": seq.method,
               "lifts_plain_order": count_lifts([zigzag(c, 1) for c in cells], layout.face.region, args.gap)}
    with _staged(out) as tmp:
        fig = plot_segmentation(seg, paths, [(m.a, m.b) for m in seq.moves[1:] if m.lifted],
                                title=f"{Path(layout.model).name}: {len(seg.cells)} sub-regions, {seq.lifts} lifts, "
                                      f"{summary['total_s']:.0f} s")
        fig.savefig(tmp / "layout.png", dpi=100)
        (tmp / "layout.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps({k: v for k, v in summary.items() if k not in ("order", "types")}, indent=2))
    print(f"wrote {out}/layout.json and layout.png")


def _axis(text: str):
    from .geometry.frame import parse_axis
    return parse_axis(text, "--axis")


def cmd_plan(args: argparse.Namespace) -> int:
    """The whole plan of a hub: face, segmentation, spacing and dwell, sequencing, trajectory, simulation,
    robot program and report, written to --out (all or nothing)."""
    import dataclasses

    from .pipeline.config import Config
    from .pipeline.outcome import plan_and_verify

    config = Config() if args.config is None else Config.from_toml(args.config)
    if args.spacing:
        config = dataclasses.replace(config, plan=dataclasses.replace(config.plan, spacing=args.spacing))
    out = Path(args.out)
    _check_out(out, args.overwrite)
    from tqdm.contrib.logging import logging_redirect_tqdm
    with logging_redirect_tqdm():          # log lines above the progress bars, not through them
        outcome = plan_and_verify(args.model, config, scale=args.scale, axis=_axis(args.axis),
                                  progress=not args.quiet)
    return _publish_outcome(outcome, out, args.force_control)


def _publish_outcome(outcome, out: Path, force_control: bool) -> int:
    """Write a plan's folder (all or nothing), print its figures and the gate's line; the exit status."""
    from .io.folder import write_plan_folder
    figures = outcome.figures
    with _staged(out) as tmp:
        program = write_plan_folder(outcome, tmp, force_control=force_control)
    keys = ("sub_regions", "passes", "lifts", "grinding_s", "total_s", "planning_s")
    print(json.dumps({k: figures[k] for k in keys}, indent=2))
    _print_figures(figures["verify"], figures.get("planner"))
    along, sweep = figures.get("reachable_along_passes_share"), figures.get("reachable_along_sweep_share")
    if along is not None and along < figures["reachable_share"]:
        cross = "" if sweep is None or sweep >= along else f"; {along - sweep:.1%} of the face along the cross passes"
        print(f"reach: {along:.1%} of the face reachable feeding along the passes ({figures['sweep']}{cross}); the "
              f"other {figures['reachable_share'] - along:.1%} that the tool reaches is clear along no pass of the "
              "plan ([plan] cross, min_cell_mm2)")
    held = figures.get("reachable_held_off_share")
    if held:
        print(f"reach: on {held:.1%} of the face the tool is clear but the pad rests on the part around it (a flange "
              "or a ring standing above a spot narrower than the disc) and does not press the spot: not ground, "
              "counted unreachable")
    if "robot" in figures:
        _print_robot(figures["robot"])
    if figures.get("tighten_rounds"):
        print("verify and tighten: points over the guard by round: "
              + ", ".join(str(r["points_over_guard"]) for r in figures["tighten_rounds"]))
    if "rework_of" in figures:
        r = figures["rework_of"]
        print(f"rework of a measured part: {100 * r['within_tol']:.1f} % of its {r['measured_points']} measured points "
              f"were within tolerance, {r['short_points']} short of wanted by more than the tolerance; the figures "
              "above are of measured + rework")
    print(f"wrote {out}/: plan.json, waypoints.csv, {program}, report.html (+ PNGs), summary.json, verify.json, "
          "config.toml")
    return _gate_line(figures["gate"])


def cmd_rework(args: argparse.Namespace) -> int:
    """A corrective plan for a measured part: what its measurement still lacks of the wanted depth, planned,
    verified (measured + rework) and written to --out as hubopt plan writes a plan."""
    from tqdm.contrib.logging import logging_redirect_tqdm

    from .pipeline.config import Config
    from .pipeline.measurement import measured_prior, rework

    plan = _saved_plan(args.outdir)
    _positive(args.scale, "--scale")
    measured = Path(args.measured)
    if not measured.exists():
        raise InputError(f"MEASURED {measured}: neither the folder that hubopt measure wrote nor a scan file")
    config = None if args.config is None else Config.from_toml(args.config)
    out = Path(args.out)
    _check_out(out, args.overwrite)
    with logging_redirect_tqdm():
        prior = measured_prior(plan, measured, args.scale, progress=not args.quiet)
        outcome = rework(plan, prior, config, progress=not args.quiet)
    return _publish_outcome(outcome, out, args.force_control)


def cmd_batch(args: argparse.Namespace) -> int:
    """Many plans on Dask: the manifest's models and study, one task per plan, each written to --out/<name>/ as
    hubopt plan writes it, and the table of all of them (batch.csv, batch.html)."""
    import distributed  # noqa: F401  (its import sets its loggers' levels)

    from .batch import run
    from .batch.manifest import read_manifest
    logging.getLogger("distributed").setLevel(logging.WARNING)      # the cluster's start and stop, not line by line
    jobs = read_manifest(args.manifest)
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers {args.workers}: expected a whole number >= 1")
    if not (args.no_worker_s > 0 and math.isfinite(args.no_worker_s)):
        raise InputError(f"--no-worker-s {args.no_worker_s:g}: expected a number of seconds > 0")
    client = None
    if args.scheduler:
        from dask.distributed import Client
        try:
            client = Client(args.scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--scheduler {args.scheduler}: no Dask scheduler answers there ({exc})") from None
    out = Path(args.out)
    print(f"hubopt batch: {len(jobs)} plans into {out}/")
    try:
        result = run(jobs, out, client=client, workers=args.workers, progress=not args.quiet,
                     on_start=lambda link: print(f"Dask dashboard: {link}"), no_worker_s=args.no_worker_s)
    except (KeyboardInterrupt, Interrupted) as exc:
        status = exc.status if isinstance(exc, Interrupted) else 130
        print(f"hubopt: interrupted; the plans finished before it are in {out}/, and a run of the same manifest "
              "goes on from them", file=sys.stderr)
        return status
    finally:
        if client is not None:
            client.close()
    counts = {s: sum(r["status"] == s for r in result.rows) for s in ("done", "skipped", "failed")}
    print(f"{counts['done']} planned, {counts['skipped']} skipped (done before), {counts['failed']} failed in "
          f"{result.wall_s:.0f} s; wrote {result.csv_path} and {result.html_path}")
    for r in result.failed:
        print(f"hubopt: warning: {r['name']} failed: {r['error']}", file=sys.stderr)
    gated = [r["name"] for r in result.rows if r["status"] != "failed" and r["gate_passed"] is False]
    if gated:
        print(f"hubopt: warning: {len(gated)} plans fail the quality gate: {', '.join(gated)}", file=sys.stderr)
    return 3 if result.failed or gated else 0


def _gate_line(gate: dict) -> int:
    """Print the quality gate's warning as the last line (stderr) and give the exit status: 0 or 3."""
    if gate["passed"]:
        return 0
    print(f"hubopt: warning: the plan fails the quality gate ({'; '.join(gate['reasons'])}); it is written, but "
          "check it before running it", file=sys.stderr)
    return 3


def _print_figures(verify: dict, planner: dict | None) -> None:
    """The verifier's headline figures, with the planner's prediction beside them when known."""
    def beside(key, fmt):
        return f" (planner {fmt.format(planner[key])})" if planner and key in planner else ""
    if "reachable_share" in verify:
        print(f"reach: {verify['reachable_share']:.1%} of the face reachable with the tool clear and pressing it; "
              f"{verify['within_tol_reachable']:.1%} of the reachable face within tolerance; the tool strikes the "
              f"part at {verify['collisions']} of {verify['collision_poses']} poses")
    print(f"verified: {verify['within_tol']:.1%} of the face within tolerance{beside('within_tol', '{:.1%}')}; "
          f"largest over-grind {verify['max_over_um']:.2f} um{beside('max_over_um', '{:.2f}')} at "
          f"{verify['over_points']} of {verify['points']} points; MR {verify['mr_um']:.2f} um, "
          f"RMS {verify['rms_um']:.2f} um{beside('rms_um', '{:.2f}')}")
    if "over_points_new" in verify:
        print(f"rework: {verify['over_points_before']} points were over the limit before it (measured), deepened "
              f"by up to {verify['max_deepened_over_um']:.2f} um; {verify['over_points_new']} other points pushed over")


def _print_robot(robot: dict) -> None:
    """The arm's figures in one line."""
    if robot["min_joint_margin_deg"] is None:
        print(f"robot: the {robot['title']} reaches none of the {robot['waypoints']} waypoints")
        return
    print(f"robot: {robot['title']}, wheel turned {robot['wheel_rotation_deg']:g} deg; "
          f"{robot['waypoints'] - robot['unreachable_waypoints']} of {robot['waypoints']} waypoints reached; "
          f"least joint margin {robot['min_joint_margin_deg']:.1f} deg, axis 5 at least "
          f"{robot['min_wrist_deg']:.1f} deg from the wrist singularity, joint speeds up to "
          f"{robot['max_joint_speed_ratio']:.0%} of their limits")


def cmd_verify(args: argparse.Namespace) -> int:
    """Verify a written plan again: its program replayed on its model by the verifier; writes verify.json,
    depth_map.png and depth_histogram.png into the plan's folder (all or nothing)."""
    from .io.report import write_verify_figures
    from .pipeline.verification import verify_saved

    folder = Path(args.outdir)
    plan = _saved_plan(args.outdir)
    from tqdm.contrib.logging import logging_redirect_tqdm
    with logging_redirect_tqdm():
        _, verified = verify_saved(plan, progress=not args.quiet)
    planner = robot = None
    if (folder / "summary.json").is_file():
        try:
            saved = json.loads((folder / "summary.json").read_text())
            planner, robot = saved.get("planner"), saved.get("robot")
        except (json.JSONDecodeError, AttributeError):
            planner = robot = None
    figures = verified.to_dict()
    with _staged(folder) as tmp:
        for f in folder.iterdir():          # the folder is replaced whole: its other files come along
            (shutil.copytree if f.is_dir() else shutil.copy2)(f, tmp / f.name)
        write_verify_figures(verified.verification, plan.config.process, tmp)
        (tmp / "verify.json").write_text(json.dumps(figures, indent=2))
    _print_figures(figures, planner)
    print(f"wrote {folder}/: verify.json, depth_map.png, depth_histogram.png")
    from .pipeline.summary import quality_gate
    return _gate_line(quality_gate(figures, plan.config.plan.min_within, robot, plan.config.plan.verify_guard_um))


def _saved_plan(outdir: str):
    """The plan of a folder that ``hubopt plan`` wrote, with its model there."""
    from .io.export import load_plan
    folder = Path(outdir)
    if not (folder / "plan.json").is_file():
        raise InputError(f"{folder}: no plan.json there (give the folder that 'hubopt plan --out' wrote)")
    plan = load_plan(folder / "plan.json")
    if not Path(plan.model).is_file():
        raise InputError(f"{folder / 'plan.json'}: its model file {plan.model} is not there")
    return plan


def _positive(value: float | None, flag: str) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise InputError(f"{flag} {value!r}: expected a positive number (the scan's units times it give mm)")


def cmd_measure(args: argparse.Namespace) -> int:
    """Measure a ground part: its scan after grinding (and before, optionally) registered to the plan's part and
    read as removal depth at the verifier's points; measure.json, measured.npz and the figures into --out."""
    from tqdm.contrib.logging import logging_redirect_tqdm

    from .io.report import write_measure_figures
    from .pipeline.measurement import measure_saved, replay_saved

    plan = _saved_plan(args.outdir)
    _positive(args.scale, "--scale")
    _positive(args.before_scale, "--before-scale")
    for path, flag in ((args.after, "AFTER"), (args.before, "--before")):
        if path is not None and not Path(path).is_file():
            raise InputError(f"{flag} {path}: no such scan file")
    out = Path(args.out)
    _check_out(out, args.overwrite)
    with logging_redirect_tqdm():
        replay = replay_saved(plan, progress=not args.quiet)
        m = measure_saved(replay, args.after, args.before, args.scale, args.before_scale)
    figures = m.to_dict()
    figures.update({"plan": str(Path(args.outdir).resolve()), "after": str(args.after), "before": args.before,
                    "scale": args.scale})
    with _staged(out) as tmp:
        (tmp / "measure.json").write_text(json.dumps(figures, indent=2))
        m.save(tmp)
        names = write_measure_figures(m, plan.config.process, tmp)
    s = m.stats
    print(f"measured {100 * m.measured_share:.1f} % of the face: {100 * s.within_tol:.1f} % within tolerance "
          f"(predicted {100 * m.predicted.within_tol:.1f} %), MR {s.mr_um:.2f} um, largest over-grind "
          f"{s.max_over_um:.1f} um; measured - predicted {m.minus_predicted_mean_um:+.2f} um mean, "
          f"{m.minus_predicted_rms_um:.2f} um RMS; scan fit RMS {1000 * m.after.fit_rms_mm:.1f} um")
    print(f"wrote {out}/: measure.json, measured.npz, {', '.join(names)}")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Fit the process model (Preston K, paper wear, landing rise time) to a measurement over the executed
    program; the figures as JSON and a config file with the calibrated values."""
    import dataclasses

    from tqdm.contrib.logging import logging_redirect_tqdm

    from .pipeline.measurement import calibrate_saved, measured_depth, replay_saved

    plan = _saved_plan(args.outdir)
    _positive(args.scale, "--scale")
    measured = Path(args.measured)
    if not measured.exists():
        raise InputError(f"MEASURED {measured}: neither the folder that hubopt measure wrote nor a scan file")
    out_json = Path(args.json)
    out_config = Path(args.config_out) if args.config_out else out_json.with_suffix(".toml")
    for path in (out_json, out_config):
        if path.is_dir():
            raise InputError(f"{path}: is a folder; give a file name")
        if not path.parent.exists():
            raise InputError(f"{path}: its folder {path.parent} does not exist")
    with logging_redirect_tqdm():
        replay = replay_saved(plan, progress=not args.quiet)
        depth = measured_depth(replay, measured, args.scale)
        cal = calibrate_saved(replay, depth)
    calibrated = dataclasses.replace(plan.config, process=cal.process(plan.config.process))
    data = cal.to_dict()
    data.update({"plan": str(Path(args.outdir).resolve()), "measured": str(measured), "config": str(out_config),
                 "plan_preston_k": plan.config.process.preston_k})
    tmp_json, tmp_config = out_json.with_name(f".{out_json.name}.tmp"), out_config.with_name(f".{out_config.name}.tmp")
    try:
        tmp_json.write_text(json.dumps(data, indent=2))
        calibrated.to_toml(tmp_config)
        with _signals_held():
            os.replace(tmp_config, out_config)
            os.replace(tmp_json, out_json)
    finally:
        for t in (tmp_json, tmp_config):
            t.unlink(missing_ok=True)
    lo, hi = cal.preston_k_ci
    line = f"K = {cal.preston_k:.5g} um/(MPa mm) (95 % {lo:.5g}-{hi:.5g}; the plan's {plan.config.process.preston_k:g})"
    if "wear_per_s" in cal.fitted:
        line += f", wear {cal.wear_per_s:.3g} /s"
    if "landing_rise_s" in cal.fitted:
        line += f", force rise {cal.landing_rise_s:.3g} s at touch-down"
    print(f"{line}; residual {cal.fit_rms_um:.2f} um RMS (with the plan's model {cal.plan_rms_um:.2f} um) over "
          f"{cal.points} points")
    print(f"wrote {out_json} and {out_config}")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse, with its usage errors raised as one-line InputErrors."""

    def error(self, message: str):
        raise InputError(f"{self.prog}: {message} (see {self.prog} --help)")


class Interrupted(BaseException):
    """SIGINT or SIGTERM: the run stops, with the signal's exit status (130 or 143).  A BaseException, as
    KeyboardInterrupt is: no ``except Exception`` on the way (a library's, or a stage's fallback) swallows it."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.status = 128 + signum


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


def _out_arguments(sub: argparse.ArgumentParser) -> None:
    """``--out`` and ``--overwrite`` of a command that writes a folder (checked by :func:`_check_out`)."""
    sub.add_argument("--out", default="out", help="output folder (new or empty)")
    sub.add_argument("--overwrite", action="store_true", help="replace a non-empty output folder whole")


def build_parser() -> argparse.ArgumentParser:
    from .batch.engine import NO_WORKER_S
    ap = _Parser(prog="hubopt", description=__doc__)
    ap.add_argument("--quiet", action="store_true", help="only errors")
    sub = ap.add_subparsers(dest="command", required=True)
    fp = sub.add_parser("footprint", help="contact patch and footprint on a plane (the contact demo)")
    fp.add_argument("--config", help="TOML file with a [process] table")
    fp.add_argument("--force", type=float, nargs="+", default=[8.0, 12.0], help="normal forces [N]")
    fp.add_argument("--feed", type=float, default=10.0, help="feed of the one-pass profile [mm/s]")
    _out_arguments(fp)
    fp.set_defaults(func=cmd_footprint)
    lay = sub.add_parser("layout", help="segment a hub face, lay passes and sequence the sub-regions")
    lay.add_argument("model", nargs="?", help="mesh or point cloud in mm (default: the shipped default hub)")
    lay.add_argument("--config", help="TOML file with [process], [moves], [face] and [plan] tables")
    lay.add_argument("--sweep", choices=["arcs", "lines"], default="arcs")
    lay.add_argument("--angle", type=float, default=90.0, help="direction of straight sweeps [deg]")
    lay.add_argument("--r", type=float, default=1.0, help="sweep spacing [mm]")
    lay.add_argument("--gap", type=float, default=10.0, help="pass gap [mm]")
    lay.add_argument("--scale", type=float, default=1.0, help="factor to mm (1000 for a file in metres)")
    lay.add_argument("--axis", default="auto", help="the wheel axis in the file, towards the face (as for plan)")
    lay.add_argument("--seed", type=int, default=0)
    _out_arguments(lay)
    lay.set_defaults(func=cmd_layout)
    pl = sub.add_parser("plan", help="the whole plan of a hub: robot program, simulated result and report")
    pl.add_argument("model", nargs="?", help="mesh or point cloud in mm (default: the shipped default hub)")
    pl.add_argument("--config", help="TOML file with [process], [moves], [face] and [plan] tables")
    pl.add_argument("--spacing", choices=["greedy", "paper_greedy", "global"], help="overrides [plan] spacing")
    pl.add_argument("--scale", type=float, default=1.0, help="factor to mm (1000 for a file in metres)")
    pl.add_argument("--axis", default="auto", help="the wheel axis in the file, towards the face: auto (the axis of "
                    "symmetry and the styled side, found from the mesh), x, y, z, -x, ... or 'ax,ay,az' (default auto)")
    pl.add_argument("--force-control", action="store_true",
                    help="write the contact moves under force control (ABB Force Control pressure moves, or URScript "
                    "force_mode, as the cell's controller takes them)")
    _out_arguments(pl)
    pl.set_defaults(func=cmd_plan)
    ba = sub.add_parser("batch", help="many plans on Dask: the models and study of a manifest (TOML)")
    ba.add_argument("manifest", help="the manifest: [[models]], [config] overrides, [study] lists, [batch]")
    ba.add_argument("--out", required=True, help="folder of the plans (DIR/<name>/) and of batch.csv, batch.html; "
                    "a plan done before with the same inputs is kept and not run again")
    ba.add_argument("--scheduler", help="address of a running Dask scheduler (default: a local cluster)")
    ba.add_argument("--workers", type=int, help="worker processes of the local cluster (default: the cores)")
    ba.add_argument("--no-worker-s", type=float, default=NO_WORKER_S, metavar="S",
                    help=f"seconds the batch waits on a cluster without any worker before it records the plans not "
                         f"finished as failed (default {NO_WORKER_S:g})")
    ba.set_defaults(func=cmd_batch)
    ve = sub.add_parser("verify", help="verify a written plan again (its program replayed on its model)")
    ve.add_argument("outdir", help="the folder that 'hubopt plan --out' wrote")
    ve.set_defaults(func=cmd_verify)
    me = sub.add_parser("measure", help="measure a ground part: scans registered to the plan's part, read as depth")
    me.add_argument("outdir", help="the folder that 'hubopt plan --out' wrote")
    me.add_argument("after", help="the scan after grinding (PLY, PCD, XYZ, STL, OBJ), in the scanner's frame")
    me.add_argument("--before", help="the scan before grinding (default: the CAD model is the reference)")
    me.add_argument("--scale", type=float, default=1.0, help="factor from the scans' units to mm (1000 for metres)")
    me.add_argument("--before-scale", type=float, help="the before scan's factor to mm (default: --scale)")
    _out_arguments(me)
    me.set_defaults(func=cmd_measure)
    ca_ = sub.add_parser("calibrate", help="fit the process model (Preston K, paper wear, landing) to a measurement")
    ca_.add_argument("outdir", help="the folder that 'hubopt plan --out' wrote")
    ca_.add_argument("measured", help="the folder that 'hubopt measure' wrote, or an after-grinding scan file")
    ca_.add_argument("--json", required=True, help="where to write the fitted figures (JSON)")
    ca_.add_argument("--config-out", help="where to write the plan's config with the calibrated values "
                     "(default: the JSON's path with .toml)")
    ca_.add_argument("--scale", type=float, default=1.0, help="a scan file's factor to mm")
    ca_.set_defaults(func=cmd_calibrate)
    rw = sub.add_parser("rework", help="a corrective plan for what a measured part still lacks of the wanted depth")
    rw.add_argument("outdir", help="the folder that 'hubopt plan --out' wrote")
    rw.add_argument("measured", help="the folder that 'hubopt measure' wrote, or an after-grinding scan file")
    rw.add_argument("--config", help="TOML file of the configuration (default: the plan's; e.g. the one that "
                    "'hubopt calibrate' wrote)")
    rw.add_argument("--scale", type=float, default=1.0, help="a scan file's factor to mm")
    rw.add_argument("--force-control", action="store_true", help="as for plan")
    _out_arguments(rw)
    rw.set_defaults(func=cmd_rework)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Run a command; the exit status is 0, 2 (bad input or a failed solve: one line on stderr), 3 (a plan that
    fails the quality gate), 130 or 143 (SIGINT or SIGTERM: one line, nothing written)."""
    # MUMPS's OpenMP threads spin on a shared 2-core machine (measured: system time of a spacing NLP 118 s
    # -> 12 s with one thread); set before CasADi loads.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    previous = signal.signal(signal.SIGTERM, _raise_interrupted)
    previous_int = signal.getsignal(signal.SIGINT)
    _PUBLISHED.clear()
    try:
        args = build_parser().parse_args(argv)
        if args.func is not cmd_batch:        # a batch stops its Dask workers and says what it kept
            signal.signal(signal.SIGTERM, _stop_now)
            signal.signal(signal.SIGINT, _stop_now)
        logging.basicConfig(level=logging.ERROR if args.quiet else logging.INFO, format="%(message)s")
        for noisy in ("trimesh", "matplotlib"):
            logging.getLogger(noisy).setLevel(logging.WARNING)
        return int(args.func(args) or 0)
    except (InputError, SolveError, ValueError, OSError) as exc:
        print(f"hubopt: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Interrupted) as exc:
        return _interrupted(exc)
    except Exception as exc:
        # A signal that arrives inside a C extension (a CasADi call) comes back as that call's error, with the
        # interruption chained to it ("returned a result with an exception set").
        inner = _chained_interruption(exc)
        if inner is None:
            raise
        return _interrupted(inner)
    finally:
        signal.signal(signal.SIGTERM, previous)
        if previous_int is not None:
            signal.signal(signal.SIGINT, previous_int)


def _chained_interruption(exc: BaseException) -> BaseException | None:
    """The KeyboardInterrupt or :class:`Interrupted` that ``exc`` was raised from or during, if any."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, (KeyboardInterrupt, Interrupted)):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def _interrupted(exc: BaseException) -> int:
    """The one line of an interrupted run; its exit status (130 for SIGINT, 143 for SIGTERM)."""
    status = exc.status if isinstance(exc, Interrupted) else 130
    name = "SIGINT" if status == 130 else str(exc)
    done = f"after writing {', '.join(map(str, _PUBLISHED))}" if _PUBLISHED else "nothing was written"
    print(f"hubopt: interrupted ({name}); {done}", file=sys.stderr)
    return status


if __name__ == "__main__":
    sys.exit(main())
