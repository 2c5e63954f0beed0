"""Batch planning on Dask: the manifest's study, a failed plan among good ones, a worker killed mid-plan, and a
re-run that skips what is done."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import cloudpickle
import pytest

from hubopt.batch import run
from hubopt.batch.engine import RESUBMITS, plan_task
from hubopt.batch.example import SMALL_CONFIG, write_example, write_plate
from hubopt.batch.manifest import read_manifest
from hubopt.cli import main
from hubopt.errors import InputError

cloudpickle.register_pickle_by_value(sys.modules[__name__])   # the light tasks below, for the workers

TINY = SMALL_CONFIG


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory) -> Path:
    return write_plate(tmp_path_factory.mktemp("model") / "plate.stl")


def _manifest(folder: Path, text: str) -> Path:
    path = folder / "batch.toml"
    path.write_text(text)
    return path


def test_a_study_expands_as_the_manifest_says(tmp_path, tiny_model):
    (tmp_path / "m.stl").write_bytes(tiny_model.read_bytes())
    grid = read_manifest(_manifest(tmp_path, f"""
[[models]]
path = "m.stl"
axis = "z"
[[models]]
name = "default"
{TINY}
[study]
"process.force_n" = [10, 12, 14]
"plan.spacing" = ["greedy", "global"]
"""))
    assert len(grid) == 2 * 3 * 2
    assert grid[0].name == "m__force_n=10__spacing=greedy" and grid[0].model.endswith("m.stl")
    assert {(j.config["process"]["force_n"], j.config["plan"]["spacing"]) for j in grid[:6]} == {
        (f, s) for f in (10, 12, 14) for s in ("greedy", "global")}
    assert all(j.config["plan"]["refine"] == "off" for j in grid)
    assert grid[6].model is None and grid[6].name.startswith("default__")
    assert len({j.key for j in grid}) == len(grid)
    zipped = read_manifest(_manifest(tmp_path, f"""
[batch]
study = "zip"
[[models]]
path = "m.stl"
{TINY}
[study]
"process.force_n" = [10, 12]
"plan.spacing" = ["greedy", "global"]
"""))
    assert [(j.study["process.force_n"], j.study["plan.spacing"]) for j in zipped] == [(10, "greedy"),
                                                                                      (12, "global")]
    again = read_manifest(tmp_path / "batch.toml")
    assert [j.key for j in again] == [j.key for j in zipped]        # the same inputs, the same keys
    (tmp_path / "m.stl").write_bytes(tiny_model.read_bytes() + b"\n")
    assert read_manifest(tmp_path / "batch.toml")[0].key != zipped[0].key   # the model's content is an input


@pytest.mark.parametrize("text, message", [
    ('[[models]]\n[study]\n"process.force_n" = [10, 12]\n"plan.spacing" = ["greedy"]\n[batch]\nstudy = "zip"',
     "lists of one length"),
    ('[[models]]\n[study]\n"process.force_n" = [10, -1]', "force_n = -1"),
    ('[[models]]\n[study]\nforce_n = [10]', "must be \"table.key\""),
    ('[[models]]\n[study]\n"process.force_n" = 10', "non-empty list"),
    ('[[models]]\npath = "nothere.stl"', "no such file"),
    ('[[models]]\nsize = 3', "takes the keys"),
    ('[models]\npath = "x"', "no \\[\\[models\\]\\]"),
    ('[[models]]\n[config.bogus]\nx = 1', "unknown table \\[bogus\\]"),
    ('[[models]]\n[config.plan]\nbogus = 1', "bogus"),
    ('[[models]]\n[[models]]', "two plans would be named"),
    ('[[models]]\n[batch]\nstudy = "random"', "grid"),
])
def test_a_bad_manifest_is_refused_in_one_line(tmp_path, capsys, text, message):
    path = _manifest(tmp_path, text)
    with pytest.raises(InputError, match=message):
        read_manifest(path)
    assert main(["--quiet", "batch", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hubopt: error:")
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def client():
    from dask.distributed import Client, LocalCluster
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0")
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_a_failed_plan_does_not_stop_the_rest_and_a_rerun_skips(tmp_path, tiny_model, client):
    """A real plan of the small plate beside one of a model file that is not a mesh: the first is written as
    hubopt plan writes it, the second recorded with its error; a run of the same manifest plans nothing and
    keeps the files; a changed force plans that plan again."""
    (tmp_path / "broken.stl").write_text("solid nothing\nthis is not a mesh\n")
    (tmp_path / "plate.stl").write_bytes(tiny_model.read_bytes())
    text = f'[[models]]\npath = "plate.stl"\naxis = "z"\n[[models]]\npath = "broken.stl"\naxis = "z"\n{TINY}'
    manifest = _manifest(tmp_path, text)
    out = tmp_path / "out"
    result = run(manifest, out, client=client)
    rows = {r["name"]: r for r in result.rows}
    assert rows["plate"]["status"] == "done" and rows["broken"]["status"] == "failed"
    assert "broken.stl" in rows["broken"]["error"] or "mesh" in rows["broken"]["error"]
    for name in ("plan.json", "waypoints.csv", "program.mod", "report.html", "summary.json", "verify.json",
                 "config.toml", "batch.json"):
        assert (out / "plate" / name).is_file(), name
    assert sorted(p.name for p in (out / "broken").iterdir()) == ["batch.json"]
    summary = json.loads((out / "plate" / "summary.json").read_text())
    assert rows["plate"]["within_tol_reachable"] == summary["within_tol_reachable"]
    csv_text = result.csv_path.read_text()
    assert csv_text.splitlines()[0].startswith("name,status,model") and "plate/report.html" in csv_text
    assert 'href="plate/report.html"' in result.html_path.read_text()
    stamp = (out / "plate" / "plan.json").stat().st_mtime_ns

    def never(job, out):
        raise AssertionError("a plan done before was run again")
    again = run(manifest, out, client=client, task=failing_only_on(never, "plate"))
    statuses = {r["name"]: r["status"] for r in again.rows}
    assert statuses == {"plate": "skipped", "broken": "failed"}
    assert (out / "plate" / "plan.json").stat().st_mtime_ns == stamp
    manifest.write_text(text.replace("[config.face]", "[config.process]\nforce_n = 14.0\n[config.face]"))
    third = run(manifest, out, client=client)
    assert {r["name"]: r["status"] for r in third.rows}["plate"] == "done"
    assert json.loads((out / "plate" / "plan.json").read_text())["config"]["process"]["force_n"] == 14.0


def failing_only_on(fn, name):
    """A task that calls ``fn`` for the plan ``name`` and lets plan_task record any other plan."""
    def task(job, out):
        return fn(job, out) if job["name"] == name else plan_task(job, out)
    return task


def die_once(job, out):
    """A plan whose first attempt kills its worker's process (as a machine lost mid-plan would)."""
    marker = Path(out) / f"{job['name']}.attempted"
    if not marker.exists():
        marker.write_text(str(os.getpid()))
        os._exit(1)
    Path(out, job["name"]).mkdir(exist_ok=True)
    study = "; ".join(f"{k}={v}" for k, v in job["study"].items())
    return {"name": job["name"], "status": "done", "model": "", "study": study, "within_tol_reachable": 1.0,
            "within_tol_face": 1.0, "max_over_um": 0.0, "over_points": 0, "collisions": 0, "robot_reachable": True,
            "grinding_s": 1.0, "total_s": 1.0, "planning_s": 1.0, "wall_s": 0.0, "gate_passed": True, "error": "",
            "report": "", "pid": os.getpid()}


def test_a_killed_worker_s_plan_still_completes(tmp_path):
    """A study of 2 forces x 2 spacings on the cluster, every plan's first attempt killing its worker: all four
    plans complete, named and configured as the grid says, each in another process than its first attempt.  The
    cluster is the test's own: the shared one's later tests do not wait for the killed workers' restart."""
    from dask.distributed import Client, LocalCluster
    manifest = _manifest(tmp_path, '[[models]]\nname = "a"\n[study]\n"process.force_n" = [10, 14]\n'
                                   '"plan.spacing" = ["greedy", "global"]\n')
    out = tmp_path / "out"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        result = run(manifest, out, client=client, task=die_once)
    assert [r["name"] for r in result.rows] == ["a__force_n=10__spacing=greedy", "a__force_n=10__spacing=global",
                                                "a__force_n=14__spacing=greedy", "a__force_n=14__spacing=global"]
    assert [r["status"] for r in result.rows] == ["done"] * 4
    assert [r["study"] for r in result.rows][1] == "process.force_n=10; plan.spacing=global"
    for r in result.rows:
        first = int((out / f"{r['name']}.attempted").read_text())
        assert r["pid"] != first                # the second attempt ran in another (or a restarted) worker


def die_always(job, out):
    """A plan that kills its worker at every attempt, counting them."""
    with open(Path(out) / f"{job['name']}.attempts", "a") as fh:
        fh.write("x")
    os._exit(1)


def test_a_plan_the_scheduler_gave_up_on_is_run_once_more(tmp_path):
    """A scheduler that gives up on a plan at the first death of a worker it was on (``allowed-failures`` 0;
    deaths that plans queued beside it cause count too): the plan is submitted once more and completes; a plan
    that kills every worker it runs on fails with KilledWorker after that one more attempt."""
    import dask
    from dask.distributed import Client, LocalCluster
    once_dir, always_dir = tmp_path / "once", tmp_path / "always"
    once_dir.mkdir()
    always_dir.mkdir()
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), \
            LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, \
            Client(cluster) as c:
        once = run(_manifest(once_dir, '[[models]]\nname = "a"\n'), client=c, task=die_once)
        always = run(_manifest(always_dir, '[[models]]\nname = "b"\n'), client=c, task=die_always)
    assert [r["status"] for r in once.rows] == ["done"]
    assert [r["status"] for r in always.rows] == ["failed"] and always.rows[0]["error"].startswith("KilledWorker")
    assert (always_dir / "batch_plans" / "b.attempts").read_text() == "x" * (1 + RESUBMITS)


def test_a_cluster_without_workers_fails_the_plans_in_time(tmp_path):
    """A scheduler that no worker joins (as one whose workers were all lost): the batch records every plan as
    failed with the reason once the wait has passed, instead of waiting for ever, and writes its table."""
    from dask.distributed import Client, LocalCluster
    manifest = _manifest(tmp_path, '[[models]]\nname = "a"\n[study]\n"process.force_n" = [10, 14]\n')
    with LocalCluster(n_workers=0, processes=True, dashboard_address=":0") as cluster, Client(cluster) as c:
        result = run(manifest, tmp_path / "out", client=c, task=die_once, no_worker_s=3.0)
    assert [r["status"] for r in result.rows] == ["failed", "failed"]
    assert all("no worker for 3 s" in r["error"] for r in result.rows)
    assert result.csv_path.exists() and result.wall_s < 120.0
    assert not list((tmp_path / "out").glob("*.attempted"))              # no plan ever started


def test_the_example_study_reads():
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        jobs = read_manifest(write_example(d, (10.0, 12.0)))
    assert [j.name for j in jobs] == ["plate__force_n=10", "plate__force_n=12"]
    assert [j.config["process"]["force_n"] for j in jobs] == [10.0, 12.0]
