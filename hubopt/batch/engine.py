"""Many plans on Dask's distributed scheduler (:func:`run`): one task per plan, the NLPs built inside the
worker, each plan written to ``DIR/<name>/`` as ``hubopt plan`` writes it, and a table of all of them
(``DIR/batch.csv`` and the sortable ``DIR/batch.html``).

Without a client, a ``LocalCluster`` of worker processes, one thread each (the linear solver's and BLAS's
threads set to one in each worker); with one (``client=`` or ``hubopt batch --scheduler ADDRESS``), an existing
cluster, for example one that dask-jobqueue started on a cluster's queue.  A plan that fails is recorded with
its error (one line) and the rest go on; a worker that dies is replaced and its plan run again by the
scheduler.  The scheduler gives up on a plan after ``distributed.scheduler.allowed-failures`` deaths of the
workers it was on, which counts deaths that plans queued beside it caused; such a plan is submitted once more
(:data:`RESUBMITS`), so that only a plan that kills its own workers again fails.  A plan whose inputs are
unchanged since it was done (:attr:`~hubopt.batch.manifest.PlanJob.key`, kept in ``DIR/<name>/batch.json``) is
not run again.
"""
from __future__ import annotations

import csv
import html
import json
import os
import shutil
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ..errors import InputError
from .manifest import PlanJob, read_manifest

THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""Set in every worker of the local cluster: one thread for the linear solver (MUMPS) and BLAS."""

COLUMNS = ("name", "status", "model", "study", "within_tol_reachable", "within_tol_face", "max_over_um",
           "over_points", "collisions", "robot_reachable", "grinding_s", "total_s", "planning_s", "wall_s",
           "gate_passed", "error", "report")
"""The summary table's columns: the plan, its status (done, skipped, failed), the verifier's figures, the
robot check, the times [s], the quality gate and the report's path (relative to the batch folder)."""


@dataclass(frozen=True)
class BatchResult:
    """The rows of the summary table (one dict per plan, keys :data:`COLUMNS`), its files, the dashboard's
    address and the wall time [s]."""

    rows: list[dict[str, Any]] = field(repr=False)
    csv_path: Path
    html_path: Path
    dashboard: str
    wall_s: float

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["status"] == "failed"]


def _row(job: dict, status: str, figures: dict | None = None, wall_s: float = 0.0, error: str = "") -> dict:
    f = figures or {}
    robot = f.get("robot") or {}
    gate = f.get("gate") or {}
    model = Path(job["model"]).name if job["model"] else "hub5 (default)"
    return {"name": job["name"], "status": status, "model": model,
            "study": "; ".join(f"{k}={v}" for k, v in job["study"].items()),
            "within_tol_reachable": f.get("within_tol_reachable"), "within_tol_face": f.get("within_tol_face"),
            "max_over_um": f.get("max_over_um"), "over_points": f.get("over_points"), "collisions": f.get("collisions"),
            "robot_reachable": robot.get("reachable"), "grinding_s": f.get("grinding_s"), "total_s": f.get("total_s"),
            "planning_s": f.get("planning_s"), "wall_s": wall_s, "gate_passed": gate.get("passed"), "error": error,
            "report": f"{job['name']}/report.html" if status != "failed" else ""}


def plan_task(job: dict, out: str) -> dict:
    """Plan one job (:meth:`PlanJob.to_dict`) in a worker and write its folder ``out/<name>/`` whole (a temporary
    folder beside it, renamed), with ``batch.json`` (its inputs' key, status and row).  A plan that fails
    returns its row with the error and leaves ``out/<name>/batch.json`` saying so."""
    for k, v in THREAD_ENV.items():
        os.environ.setdefault(k, v)
    from ..geometry.frame import parse_axis
    from ..io.folder import write_plan_folder
    from ..pipeline.config import Config
    from ..pipeline.outcome import plan_and_verify
    t0 = time.perf_counter()
    folder = Path(out) / job["name"]
    tmp = folder.with_name(f".{folder.name}.{uuid.uuid4().hex[:8]}.hubopt-tmp")
    tmp.mkdir(parents=True)
    try:
        try:
            outcome = plan_and_verify(job["model"], Config.from_dict(job["config"]), scale=job["scale"],
                                      axis=parse_axis(job["axis"], "axis"))
            write_plan_folder(outcome, tmp, force_control=job["force_control"])
            row = _row(job, "done", outcome.figures, time.perf_counter() - t0)
        except Exception as exc:                     # a failed plan is recorded; the batch goes on
            for f in tmp.iterdir():
                (shutil.rmtree if f.is_dir() else os.remove)(f)
            message = " ".join(str(exc).split()) or type(exc).__name__
            row = _row(job, "failed", None, time.perf_counter() - t0, f"{type(exc).__name__}: {message}"[:500])
        (tmp / "batch.json").write_text(json.dumps({"key": job["key"], "job": job, "row": row}, indent=2,
                                                   default=str))
        if folder.exists():
            shutil.rmtree(folder)
        tmp.rename(folder)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return row


def _done(job: PlanJob, out: Path) -> dict | None:
    """The saved row of a plan done before with the same inputs, or None."""
    marker = out / job.name / "batch.json"
    try:
        saved = json.loads(marker.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if saved.get("key") != job.key or saved.get("row", {}).get("status") != "done":
        return None
    return dict(saved["row"], status="skipped")


def local_cluster(workers: int):
    """A LocalCluster of ``workers`` processes, one thread each, the solvers' threads set to one."""
    from dask.distributed import LocalCluster
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, env=dict(THREAD_ENV),
                        dashboard_address=":0")


NO_WORKER_S = 600.0
"""How long a batch waits on a cluster without a single worker [s] before it records its unfinished plans as
failed (a cluster that lost every worker, or a scheduler that none joined, would otherwise be waited on
forever)."""

RESUBMITS = 1
"""How many times a plan is submitted again after the scheduler gave up on it (``KilledWorker``)."""

_POLL_S = 2.0
"""How often the batch looks at the cluster's workers while plans are running [s]."""


def run(manifest: str | Path | list[PlanJob], out: str | Path | None = None, client=None, workers: int | None = None,
        progress: bool = False, task: Callable[[dict, str], dict] = plan_task,
        on_start: Callable[[str], Any] | None = None, no_worker_s: float = NO_WORKER_S) -> BatchResult:
    """Run a batch: every plan of ``manifest`` (a manifest file or its jobs, :func:`read_manifest`) not done
    before with the same inputs, into ``out`` (default: the folder ``<manifest's name>_plans`` beside a manifest
    file), on ``client`` (a ``dask.distributed.Client``) or on a LocalCluster of
    ``workers`` processes (default: the machine's cores); write ``out/batch.csv`` and ``out/batch.html``.
    ``on_start`` gets the Dask dashboard's address once the cluster is up; ``task`` runs one plan (default
    :func:`plan_task`; the tests give lighter ones).  Temporary folders that a dead worker left are removed.
    When the cluster has had no worker for ``no_worker_s`` seconds, the plans not finished are recorded as failed
    (a run of the same manifest plans them again)."""
    from dask.distributed import Client, KilledWorker, wait
    from tqdm.auto import tqdm
    t0 = time.perf_counter()
    jobs = read_manifest(manifest) if not isinstance(manifest, list) else manifest
    if out is None:
        if isinstance(manifest, list):
            raise InputError("run: give out, the folder of the plans, with a list of jobs")
        out = Path(manifest).with_name(Path(manifest).stem + "_plans")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    for left in out.glob(".*.hubopt-tmp"):
        shutil.rmtree(left, ignore_errors=True)
    rows: dict[str, dict] = {}
    todo = []
    for job in jobs:
        saved = _done(job, out)
        if saved is not None:
            rows[job.name] = saved
        else:
            todo.append(job)
    own = None
    if client is None and todo:
        own = local_cluster(workers or os.cpu_count() or 1)
        client = Client(own)
    dashboard = getattr(client, "dashboard_link", "") if client is not None else ""
    if on_start is not None and dashboard:
        on_start(dashboard)
    try:
        if todo:
            def submit(job: PlanJob, attempt: int = 0):
                again = f"-again{attempt}" if attempt else ""
                return client.submit(task, job.to_dict(), str(out), key=f"plan-{job.name}-{job.key[:12]}{again}",
                                     pure=False)
            futures = {submit(job): job for job in todo}
            submits = {job.name: 0 for job in todo}
            bar = tqdm(total=len(futures), desc="plans", disable=not progress)
            pending = set(futures)
            alone_since = None                             # since when the cluster has had no worker
            while pending:
                try:
                    done, pending = wait(pending, timeout=_POLL_S, return_when="FIRST_COMPLETED")
                except TimeoutError:                   # none finished within the poll
                    done = set()
                for fut in done:
                    job = futures[fut]
                    try:
                        rows[job.name] = fut.result()
                    except Exception as exc:           # the task itself could not run (e.g. its worker died too often)
                        if isinstance(exc, KilledWorker) and submits[job.name] < RESUBMITS:
                            submits[job.name] += 1     # the deaths may have been the plans' queued beside it
                            again = submit(job, submits[job.name])
                            futures[again] = job
                            pending.add(again)
                            continue
                        rows[job.name] = _row(job.to_dict(), "failed", None, 0.0,
                                              f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:500])
                    bar.update(1)
                if not pending:
                    break
                if client.scheduler_info(n_workers=1).get("workers"):
                    alone_since = None
                    continue
                alone_since = time.perf_counter() if alone_since is None else alone_since
                if time.perf_counter() - alone_since >= no_worker_s:
                    for fut in pending:
                        fut.cancel()
                        rows[futures[fut].name] = _row(
                            futures[fut].to_dict(), "failed", None, 0.0,
                            f"the Dask cluster has had no worker for {no_worker_s:g} s (all lost or none joined); "
                            f"a run of the same manifest plans it again")
                        bar.update(1)
                    break
            bar.close()
    finally:
        if own is not None:
            client.close()
            own.close()
    ordered = [rows[j.name] for j in jobs]
    csv_path, html_path = write_table(ordered, out)
    return BatchResult(ordered, csv_path, html_path, dashboard, time.perf_counter() - t0)


def write_table(rows: list[dict], out: Path) -> tuple[Path, Path]:
    """``out/batch.csv`` and ``out/batch.html`` (a table sorted by a click on a column's head, each plan linked
    to its report)."""
    csv_path, html_path = out / "batch.csv", out / "batch.html"
    with open(csv_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in COLUMNS})

    def cell(k: str, v: Any) -> str:
        if v is None:
            return "<td></td>"
        if k == "report" and v:
            return f'<td><a href="{html.escape(str(v))}">report</a></td>'
        if isinstance(v, float):
            text = f"{v:.1%}" if k.startswith("within_tol") else f"{v:.2f}"
            return f'<td data-v="{v}">{text}</td>'
        return f'<td data-v="{html.escape(str(v))}">{html.escape(str(v))}</td>'
    head = "".join(f"<th onclick=\"sortBy({i})\">{html.escape(k)}</th>" for i, k in enumerate(COLUMNS))
    body = "\n".join("<tr>" + "".join(cell(k, r.get(k)) for k in COLUMNS) + "</tr>" for r in rows)
    page = f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>hubopt batch</title>
<style>body{{font-family:sans-serif}}td,th{{padding:2px 10px}}th{{cursor:pointer;background:#eee}}
tr:nth-child(even){{background:#f7f7f7}}</style>
<script>
function sortBy(c) {{
  const t = document.getElementById("plans"), rows = Array.from(t.tBodies[0].rows);
  const up = t.dataset.col == c && t.dataset.dir != "up";
  const val = r => {{ const v = r.cells[c].dataset.v; return v === undefined ? "" : v; }};
  rows.sort((a, b) => {{
    const x = val(a), y = val(b), nx = parseFloat(x), ny = parseFloat(y);
    const d = (!isNaN(nx) && !isNaN(ny)) ? nx - ny : x.localeCompare(y);
    return up ? d : -d; }});
  rows.forEach(r => t.tBodies[0].appendChild(r));
  t.dataset.col = c; t.dataset.dir = up ? "up" : "down";
}}
</script></head><body>
<h1>hubopt batch: {len(rows)} plans</h1>
<p>{sum(r['status'] == 'done' for r in rows)} planned, {sum(r['status'] == 'skipped' for r in rows)} skipped
(done before with the same inputs), {sum(r['status'] == 'failed' for r in rows)} failed. Click a column's head to
sort by it. Shares are of the face area, by the verifier.</p>
<table id="plans"><thead><tr>{head}</tr></thead><tbody>
{body}
</tbody></table></body></html>
"""
    html_path.write_text(page)
    return csv_path, html_path
