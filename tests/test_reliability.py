"""Bad and odd input: every case plans honestly or is refused in one line (exit 2), with no traceback and
nothing written; the process is checked for physical sense before planning; interruptions end with one line.

The fuzz tests draw a bounded number of examples (hypothesis) over config values, plan files and meshes."""
from __future__ import annotations

import copy
import dataclasses
import json
import logging
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hubopt.cli import main
from hubopt.errors import InputError
from hubopt.geometry.hubgen import build_hub
from hubopt.geometry.surface import load_surface
from hubopt.io.export import load_plan, plan_from_dict, plan_to_dict, write_rapid, write_waypoints_csv
from hubopt.model.contact import DiscGrid, Plane, plane_frames, solve_contact
from hubopt.model.feasibility import check_force, force_window, least_approach_mm
from hubopt.model.removal import footprint
from hubopt.params import ProcessParams
from hubopt.pipeline.config import _TABLES, Config

from .helpers import SMALL

ROOT = Path(__file__).resolve().parents[1]


def _cli(argv, capsys):
    code = main(["--quiet", *argv])
    err = capsys.readouterr().err.strip()
    return code, err


def _one_line_refusal(code, err):
    assert code == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("hubopt: error:"), err
    assert "Traceback" not in err


# ---------------------------------------------------------------------------------------- the force window

def test_force_window_from_the_contact_and_removal_models():
    p = ProcessParams()
    w = force_window(p, 2.0, 30.0)
    assert w.least_n < p.force_n < w.most_n <= w.bottom_n
    # at the bottoming force the approach is the pad's thickness (force balance on the plane)
    c = solve_contact(plane_frames(p), Plane(np.zeros(3), np.array([0.0, 0.0, 1.0])), p, DiscGrid(30, 180),
                      force_n=w.bottom_n)
    assert c.h_mm == pytest.approx(p.pad_thickness_mm, rel=1e-6)
    # the removed cross-section of one pass (the footprint's pass profile, integrated across, a separate code
    # path) over the gap is the mean depth the window is computed from
    plane = Plane(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    for F in (p.force_n, w.most_n):
        c = solve_contact(plane_frames(p), plane, p, DiscGrid(), force_n=F)
        section_um_mm = footprint(c, p, spacing_mm=0.1).pass_profile(p.v_max_mm_s).sum() * 0.1
        if F == w.most_n:
            assert section_um_mm / 30.0 == pytest.approx(p.target_depth_um + p.max_over_um, rel=0.01)
        lo, hi = force_window(dataclasses.replace(p, force_n=F), 2.0, 30.0).depth_range_um
        assert section_um_mm / 30.0 == pytest.approx(lo, rel=0.01)
        assert section_um_mm * p.v_max_mm_s / p.v_min_mm_s / 2.0 == pytest.approx(hi, rel=0.01)
    # at the least force the densest, slowest passes remove exactly the wanted depth
    half = force_window(dataclasses.replace(p, force_n=w.least_n), 2.0, 30.0).depth_range_um[1]
    assert half == pytest.approx(p.target_depth_um, rel=1e-6)


def test_least_approach_is_the_plane_s_at_the_least_force_and_grows_with_the_wanted_depth():
    """The least approach that grinds the wanted depth where the tool is posed: at the window's least force (the
    densest, slowest passes remove exactly the wanted depth) it is the plane's approach at that force, from the
    force balance (solve_contact, another code path); at a larger force it is below the plane's approach there,
    by (target / deepest)^(1 / beta); and it grows with the wanted depth."""
    p = ProcessParams()
    plane = Plane(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    w = force_window(p, 2.0, 30.0)
    at_least = dataclasses.replace(p, force_n=w.least_n)
    h_least = solve_contact(plane_frames(p), plane, p, DiscGrid(30, 180), force_n=w.least_n).h_mm
    assert least_approach_mm(at_least, 2.0) == pytest.approx(h_least, rel=1e-6)
    h0 = solve_contact(plane_frames(p), plane, p, DiscGrid(30, 180)).h_mm
    share = p.target_depth_um / w.depth_range_um[1]
    assert least_approach_mm(p, 2.0) == pytest.approx(h0 * share ** (1 / p.beta), rel=1e-6)
    targets = (1.0, 10.0, 80.0, 500.0, 5000.0)
    least = [least_approach_mm(dataclasses.replace(p, target_depth_um=t), 2.0) for t in targets]
    assert all(a < b for a, b in zip(least, least[1:])) and least[-1] < h0


@given(force=st.floats(1e-3, 1e4), target=st.floats(5.0, 300.0), v_min=st.floats(0.05, 5.0))
@settings(max_examples=40, deadline=None)
def test_force_check_refuses_exactly_outside_the_window(force, target, v_min):
    p = ProcessParams(force_n=force, target_depth_um=target, v_min_mm_s=v_min)
    w = force_window(p, 2.0, 30.0)
    # the window narrows as the wanted depth grows (monotone in the target)
    assert force_window(dataclasses.replace(p, target_depth_um=1.5 * target), 2.0, 30.0).least_n >= w.least_n
    if w.least_n <= force <= w.most_n:
        assert check_force(p, 2.0, 30.0) == w
    else:
        with pytest.raises(InputError, match=r"force_n"):
            check_force(p, 2.0, 30.0)


def _no_planning(monkeypatch):
    """Make the planning's first stage fail the test: what is refused must be refused before it."""
    import hubopt.pipeline.plan as plan_module

    def started(*args, **kwargs):
        raise AssertionError("the planning started")
    monkeypatch.setattr(plan_module, "layout_face", started)


@pytest.mark.parametrize("force, pattern", [("12 kN", "bottoms out the pad"), ("1e-9", "too small"),
                                            ("900", "too large")])
def test_infeasible_force_is_refused_before_planning(tmp_path, capsys, monkeypatch, force, pattern):
    _no_planning(monkeypatch)
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[process]\nforce_n = "{force}"\n[plan]\nrefine = "off"\n')
    out = tmp_path / "out"
    code, err = _cli(["plan", "--config", str(cfg), "--out", str(out)], capsys)
    _one_line_refusal(code, err)
    assert re.search(pattern, err) and re.search(r"valid with .* N", err), err
    assert not out.exists()


# ---------------------------------------------------------------------------------------- config values

@pytest.mark.parametrize("table, text, pattern", [
    ("process", "force_n = [12, 13]", "force_n.*not a list"),
    ("plan", "seed = 1.5", "seed.*whole number"),
    ("plan", "seed = true", "seed.*whole number"),
    ("plan", "tighten_rounds = 2.0", "tighten_rounds.*whole number"),
    ("face", "visible_only = 0.5", "visible_only.*whole number"),
    ("face", "part = 3", "part.*one of"),
    ("plan", "spacing = [\"greedy\"]", "spacing.*one of"),
    ("moves", "start_mm = [0, 100]", "start_mm.*3 numbers"),
    ("moves", "start_mm = 5", "start_mm.*3 numbers"),
    ("process", "v_min_mm_s = 60", "v_min_mm_s.*below v_max"),
    ("verify", "elements = 1600.0", "elements.*whole number"),
    ("process", "force_n = {a = 1}", "force_n.*not a dict"),
    ("plan", "sim_spacing_mm = 0.001", "sim_spacing_mm = 0.001 .* outside the valid range"),
    ("verify", "elements = 10000000", "elements .* outside the valid range"),
    ("moves", "travel_mm_s = 1e-6", "travel_mm_s .* outside the valid range"),
])
def test_config_values_of_the_wrong_kind_are_refused(tmp_path, capsys, table, text, pattern):
    cfg = tmp_path / "c.toml"
    cfg.write_text(f"[{table}]\n{text}\n")
    out = tmp_path / "out"
    code, err = _cli(["plan", "--config", str(cfg), "--out", str(out)], capsys)
    _one_line_refusal(code, err)
    assert re.search(pattern, err), err
    assert not out.exists()


def test_a_face_without_passes_is_refused_naming_the_setting():
    from hubopt.geometry.surface import surface_from_mesh
    from hubopt.pipeline.plan import plan_hub

    from .helpers import FAST
    cfg = dataclasses.replace(FAST, plan=dataclasses.replace(FAST.plan, min_cell_mm2=1e9))
    with pytest.raises(InputError, match=r"no sub-region of the face gets passes.*min_cell_mm2 = 1e\+09"):
        plan_hub(surface=surface_from_mesh(build_hub(SMALL), "small"), config=cfg)


_values = st.one_of(st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
                    st.text(max_size=12), st.lists(st.floats(-1e3, 1e3), max_size=4), st.none(),
                    st.sampled_from(["12 N", "0.5 m", "3 kg", "greedy", "smooth", "any", "1e-9", "nan mm"]))


@st.composite
def _configs(draw):
    data = {}
    for _ in range(draw(st.integers(1, 4))):
        table = draw(st.sampled_from(sorted(_TABLES) + ["bogus"]))
        fields = [f.name for f in dataclasses.fields(_TABLES.get(table, ProcessParams))] + ["nonsense"]
        v = draw(_values)
        if v is not None:
            data.setdefault(table, {})[draw(st.sampled_from(fields))] = v
    return data


@given(_configs())
@settings(max_examples=150, deadline=None)
def test_any_config_is_a_valid_config_or_one_input_error(data):
    try:
        c = Config.from_dict(data)
    except InputError as exc:
        assert "\n" not in str(exc).strip()
        return
    # what is accepted is of the kind and in the range each field says (the checks run on construction too)
    assert Config.from_dict(json.loads(json.dumps(c.to_dict()))) == c
    for name in _TABLES:
        for f in dataclasses.fields(getattr(c, name)):
            v = getattr(getattr(c, name), f.name)
            assert type(v) is type(f.default) or (isinstance(f.default, float) and type(v) is float), (name, f.name)


# ---------------------------------------------------------------------------------------- plan files

def _leaves(obj, path=()):
    """(path, value) of every leaf and every list of a JSON document."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(obj, list):
        yield path, obj
        if obj and not isinstance(obj[0], (int, float)):
            for i, v in enumerate(obj[:3]):
                yield from _leaves(v, path + (i,))
        elif obj:
            yield path + (0,), obj[0]
    else:
        yield path, obj


@pytest.fixture(scope="module")
def plan_data(planned):
    return plan_to_dict(planned.plan)


def _set(doc, path, value):
    for k in path[:-1]:
        doc = doc[k]
    if value is _DELETE:
        del doc[path[-1]]
    else:
        doc[path[-1]] = value


_DELETE = object()
_junk = st.one_of(st.just(_DELETE), st.just(float("nan")), st.just(float("inf")), st.just(-1), st.just(0),
                  st.just(1e300), st.just("text"), st.just(None), st.just([]), st.just([1.0, 2.0]), st.just({}),
                  st.just(True), st.just([[1.0, 2.0, 3.0]]))


@given(data=st.data())
@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_any_plan_file_loads_whole_or_is_one_input_error(plan_data, tmp_path, data):
    leaves = list(_leaves(plan_data))
    doc = copy.deepcopy(plan_data)
    for _ in range(data.draw(st.integers(1, 2))):
        path, value = data.draw(st.sampled_from(leaves))
        junk = data.draw(_junk)
        if junk is not _DELETE:         # st.just gives one object to every draw: a copy, so that no list is
            junk = copy.deepcopy(junk)  # shared between draws (a JSON document holds no cycle)
        if isinstance(value, list) and value and data.draw(st.booleans()):
            junk = copy.deepcopy(value[:-1])                  # a short array (no list shared with the document)
        try:
            _set(doc, path, junk)
        except (KeyError, IndexError, TypeError):
            pass
    try:
        plan = plan_from_dict(doc)
    except InputError as exc:
        assert "\n" not in str(exc)
        return
    # what loads can be written, with finite numbers only
    write_rapid(plan, tmp_path / "p.mod")
    write_waypoints_csv(plan, _timing(plan), tmp_path / "w.csv")
    text = (tmp_path / "p.mod").read_text().lower() + (tmp_path / "w.csv").read_text().lower()
    assert "nan" not in text and "inf" not in text


def _timing(plan):
    from hubopt.motion.trajectory import time_parameterise
    return time_parameterise(plan.trajectory, plan.config.process)


@pytest.mark.parametrize("change, pattern", [
    (lambda d: [1, 2], "JSON list"),
    (lambda d: d.pop("trajectory") and d, "trajectory is missing"),
    (lambda d: _set(d, ("trajectory", "points_mm", 3, 0), float("nan")) or d, "points_mm holds 1 non-finite"),
    (lambda d: _set(d, ("trajectory", "points_mm", 0, 0), 1e300) or d, r"points_mm\[0\]\[0\] = 1e\+300 mm"),
    (lambda d: _set(d, ("trajectory", "speed_mm_s"), d["trajectory"]["speed_mm_s"][:-5]) or d, "speed_mm_s has shape"),
    (lambda d: _set(d, ("trajectory", "points_mm"), [p[:2] for p in d["trajectory"]["points_mm"]]) or d,
     "points_mm has shape"),
    (lambda d: _set(d, ("model_to_wheel", 0, 0), 2.0) or d, "rigid transform"),
    (lambda d: _set(d, ("model_to_wheel",), [[1e200, -1e200, 0, 0], [1e200, 1e200, 0, 0], [0, 0, 1, 0],
                                             [0, 0, 0, 1]]) or d, "rigid transform"),       # R'R overflows
    (lambda d: _set(d, ("model_to_wheel", 0, 3), 1e200) or d, "translation reaches 1e\\+200 mm"),
    (lambda d: _set(d, ("order",), [0, 0]) or d, "distinct positions"),
])
def test_bad_plan_files_name_the_field(plan_data, tmp_path, capsys, change, pattern):
    folder = tmp_path / "plan"
    folder.mkdir()
    (folder / "plan.json").write_text(json.dumps(change(copy.deepcopy(plan_data))))
    with pytest.raises(InputError, match=pattern):
        load_plan(folder / "plan.json")
    code, err = _cli(["verify", str(folder)], capsys)
    _one_line_refusal(code, err)
    assert sorted(p.name for p in folder.iterdir()) == ["plan.json"]


def test_a_plan_with_a_sub_region_without_passes_loads(plan_data):
    doc = copy.deepcopy(plan_data)
    cell = doc["cells"][0]
    cell.update(levels_mm=[], dwell_per_mm=[], t_extent=[])            # as a sub-region without passes is saved
    plan = plan_from_dict(json.loads(json.dumps(doc)))
    assert plan.cells[0].dwell_per_mm.shape == (0, len(cell["t_stations"])) and plan.cells[0].t_extent.shape == (0, 2)


def test_writers_refuse_non_finite_values(planned, tmp_path):
    plan = planned.plan
    bad = dataclasses.replace(plan.trajectory, points_mm=plan.trajectory.points_mm.copy())
    bad.points_mm[5, 1] = np.inf
    bad_plan = dataclasses.replace(plan, trajectory=bad)
    with pytest.raises(InputError, match="non-finite"):
        write_rapid(bad_plan, tmp_path / "p.mod")
    with pytest.raises(InputError, match="non-finite"):
        write_waypoints_csv(bad_plan, planned.timing, tmp_path / "w.csv")


# ---------------------------------------------------------------------------------------- the output folder

def test_output_folder_is_checked_first_and_replaced_whole(tmp_path, capsys, monkeypatch):
    _no_planning(monkeypatch)
    out = tmp_path / "out"
    out.mkdir()
    (out / "stale.txt").write_text("old")
    code, err = _cli(["plan", "--out", str(out)], capsys)
    _one_line_refusal(code, err)
    assert "not empty" in err and "--overwrite" in err
    assert [p.name for p in out.iterdir()] == ["stale.txt"]
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    code, err = _cli(["plan", "--out", str(a_file / "sub" / "out")], capsys)
    _one_line_refusal(code, err)
    assert "is a file" in err and str(a_file) in err and "tmp" not in err.replace(str(tmp_path), "")
    # --overwrite: the folder is replaced whole (the stale file goes), by one rename beside it
    assert main(["--quiet", "footprint", "--force", "12", "--out", str(out), "--overwrite"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["footprint.json", "footprint_12N.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "out"]
    # a new folder deep down is made, and nothing is left when the run fails
    deep = tmp_path / "x" / "y" / "out"
    code, err = _cli(["footprint", "--force", "1e6", "--out", str(deep)], capsys)
    _one_line_refusal(code, err)
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("argv", [["plan", "--scale", "abc"], ["plan", "--frobnicate"], [],
                                  ["footprint", "--force", "nan"], ["footprint", "--feed", "0"],
                                  ["plan", "--axis", "1,2"], ["plan", "--scale", "-1"]])
def test_usage_errors_are_one_line(tmp_path, capsys, argv):
    code, err = _cli([*argv, "--out", str(tmp_path / "o")] if argv else argv, capsys)
    _one_line_refusal(code, err)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interruption_ends_with_one_line_and_nothing_written(tmp_path, sig, status):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "hubopt.cli", "--quiet", "plan", "--out", str(out)],
                            stderr=subprocess.PIPE, text=True, cwd=str(tmp_path),
                            env=dict(os.environ, OMP_NUM_THREADS="1"),
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))   # as from a terminal
    time.sleep(8.0)                        # into the planning (imports take a few seconds)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert proc.returncode == status, err
    assert len(lines) == 1 and lines[0].startswith("hubopt: interrupted"), err
    assert list(tmp_path.iterdir()) == []


def test_a_signal_inside_a_c_extension_is_still_an_interruption(tmp_path, monkeypatch, capsys):
    """A SIGTERM that arrives inside a CasADi call comes back as that call's SystemError with the interruption
    chained to it: still one line, status 143, nothing written; an error with no interruption in its chain is
    not taken for one."""
    import hubopt.cli as cli

    def wrapped(args):
        try:
            cli._raise_interrupted(signal.SIGTERM, None)
        except BaseException as exc:
            raise SystemError("<built-in function interpolant> returned a result with an exception set") from exc
    monkeypatch.setattr(cli, "cmd_footprint", wrapped)
    out = tmp_path / "out"
    assert main(["--quiet", "footprint", "--out", str(out)]) == 143
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("hubopt: interrupted (SIGTERM)")
    assert not out.exists()

    def plain(args):
        raise SystemError("a bug")
    monkeypatch.setattr(cli, "cmd_footprint", plain)
    with pytest.raises(SystemError, match="a bug"):
        main(["--quiet", "footprint", "--out", str(out)])


# ---------------------------------------------------------------------------------------- meshes

def test_non_finite_vertices_are_dropped_with_a_count(tmp_path, caplog):
    m = build_hub(SMALL)
    v = m.vertices.copy()
    v[[3, 10]] = [np.nan, 0.0, np.inf]
    path = tmp_path / "nan.ply"
    trimesh.Trimesh(v, m.faces, process=False).export(path)
    used = int(np.isin(m.faces, [3, 10]).any(axis=1).sum())
    with caplog.at_level(logging.WARNING):
        s = load_surface(path)
    assert np.isfinite(s.mesh.vertices).all()
    assert f"2 vertices with non-finite coordinates (NaN or inf) dropped, with the {used} triangles" in caplog.text


def _model(tmp_path, name, mesh):
    path = tmp_path / f"{name}.stl"
    mesh.export(path)
    return path


def test_parts_that_are_not_wheels_are_refused_with_why(tmp_path, caplog):
    box = _model(tmp_path, "box", trimesh.creation.box([400.0, 400.0, 60.0]))
    tri = _model(tmp_path, "tri", trimesh.Trimesh([[0, 0, 0], [300, 0, 0], [0, 300, 0]], [[0, 1, 2]]))
    line = _model(tmp_path, "line", trimesh.Trimesh([[0, 0, 0], [100, 0, 0], [200, 0, 0], [300, 0, 0]],
                                                    [[0, 1, 2], [1, 2, 3]], process=False))
    for path in (box, tri):
        for axis in ("auto", (0.0, 0.0, 1.0)):
            with pytest.raises(InputError, match=r"round.*part = \"any\""):
                load_surface(path, axis=axis)
    s = load_surface(box, axis=(0.0, 0.0, 1.0), part="any")           # a test coupon, allowed by the setting
    assert s.mesh.bounds[1, 2] == pytest.approx(30.0)
    with pytest.raises(InputError, match="no area.*on a line"):
        load_surface(line)
    hub = build_hub(SMALL)
    path = _model(tmp_path, "hub", hub)
    with pytest.raises(InputError, match=r"along the axis x.*round about z.*--axis auto"):
        load_surface(path, axis=(1.0, 0.0, 0.0))
    with caplog.at_level(logging.WARNING):
        s = load_surface(path, axis=(0.0, 0.0, -1.0))
    assert "--axis -z points to the back: the styled face is towards z" in caplog.text
    assert "styled face is towards z" in s.frame_why


_finite = st.floats(-300.0, 300.0)


@given(st.lists(st.tuples(_finite, _finite, _finite), min_size=3, max_size=40),
       st.integers(0, 3), st.sampled_from(["auto", "z"]))
@settings(max_examples=40, deadline=None)
def test_any_mesh_loads_as_a_wheel_or_is_one_input_error(points, nans, axis):
    import tempfile
    v = np.array(points, float)
    v[:nans] = np.nan
    faces = np.array([[i, i + 1, i + 2] for i in range(len(v) - 2)])
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "m.ply"
        trimesh.Trimesh(v, faces, process=False).export(path)
        try:
            s = load_surface(path, axis=axis if axis == "auto" else (0.0, 0.0, 1.0))
        except InputError as exc:
            assert "\n" not in str(exc)
            return
    assert np.isfinite(s.mesh.vertices).all() and s.mesh.area > 0
    assert math.isfinite(float(np.max(s.mesh.extents)))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(v) if isinstance(v, str) else str(v)


class _Reached(Exception):
    """The CLI got past its checks to the planning."""


@given(_configs())
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_any_config_file_plans_or_is_refused_in_one_line(tmp_path_factory, monkeypatch, data):
    import hubopt.pipeline.outcome as outcome_module

    def reached(model, config, **kw):
        check_force(config.process, config.plan.gap_min_mm, config.plan.gap_max_mm)   # plan_hub's first check
        raise _Reached
    monkeypatch.setattr(outcome_module, "plan_hub", reached)
    d = tmp_path_factory.mktemp("cfg")
    text = "".join(f"[{t}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in kv.items()) for t, kv in data.items())
    (d / "c.toml").write_text(text)
    import io
    from contextlib import redirect_stderr
    err = io.StringIO()
    try:
        with redirect_stderr(err):
            code = main(["--quiet", "plan", "--config", str(d / "c.toml"), "--out", str(d / "out")])
    except _Reached:
        Config.from_toml(d / "c.toml")          # a config that reaches the planning is a valid one
        return
    _one_line_refusal(code, err.getvalue().strip())
    assert not (d / "out").exists()
    assert sorted(p.name for p in d.iterdir()) == ["c.toml"]
