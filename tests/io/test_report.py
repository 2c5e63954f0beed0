"""The summary figures and the report."""
from __future__ import annotations

import numpy as np
import pytest

from hubopt.pipeline.summary import summary


def test_summary_and_report(planned, depth_map, tmp_path):
    """The summary's figures are those of the plan, its timing and its simulation; the report writes its
    figures and page."""
    from hubopt.io.report import write_report
    from hubopt.model.figures import depth_stats
    s = summary(planned, depth_map)
    plan, tm, traj = planned.plan, planned.timing, planned.plan.trajectory
    assert s["passes"] == sum(len(c.levels_mm) for c in plan.cells) > 0
    assert s["sub_regions"] == len(plan.cells)
    assert s["waypoints"] == len(traj)
    assert s["lifts"] == planned.sequence.lifts
    assert s["grinding_s"] == pytest.approx(tm.contact_s) and s["air_s"] == pytest.approx(tm.air_s)
    assert s["total_s"] == pytest.approx(s["grinding_s"] + s["air_s"])
    moves = np.linalg.norm(np.diff(traj.points_mm, axis=0), axis=1)
    assert s["contact_length_mm"] == pytest.approx(moves[traj.contact_moves].sum())
    p = plan.config.process
    want = depth_stats(depth_map.depth_um, p.target_depth_um, p.max_over_um)
    for key in ("mr_um", "rms_um", "within_tol", "max_over_um"):
        assert s[key] == pytest.approx(getattr(want, key)), key
    assert 0.0 <= s["within_tol"] <= 1.0
    assert s["planner"]["cloud_points"] == len(depth_map.cloud) and s["figures"] == "planner"
    names = write_report(planned, depth_map, s, tmp_path)
    for n in names:
        assert (tmp_path / n).stat().st_size > 500
    page = (tmp_path / "report.html").read_text()
    assert "share of the whole face within tolerance" in page and "reach_map.png" in names
    assert "Quality gate failed" not in page                  # no verification: no gate


def test_a_segmentation_plot_without_passes_shows_the_face(half_face):
    """The layout plot's axes cover the face's projection (its patches alone, no passes drawn) and its tight
    bounding box stays the figure's size."""
    from hubopt.geometry.segmentation import Arcs, segment
    from hubopt.io.plot import plot_segmentation
    seg = segment(half_face.region, Arcs(), 4.0)
    fig = plot_segmentation(seg)
    ax = fig.axes[0]
    minx, miny, maxx, maxy = seg.region.bounds
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert x0 <= minx and x1 >= maxx and y0 <= miny and y1 >= maxy
    box = fig.get_tightbbox(fig.canvas.get_renderer())
    assert box.width < 2 * fig.get_figwidth() and box.height < 2 * fig.get_figheight()


def test_the_reach_map_draws_each_point_once_in_its_class():
    """Every face point is drawn once: grey where a pose feeding along the passes reaches it, orange where only a
    pose feeding another way does, blue where a pose is clear but the pad is held off, red where no pose is clear
    (a point reachable another way is neither red nor blue)."""
    import matplotlib.pyplot as plt

    from hubopt.io.plot import plot_reach
    rng = np.random.default_rng(4)
    pts = rng.uniform(-100, 100, (400, 3))
    reachable = rng.random(400) < 0.7
    along = reachable & (rng.random(400) < 0.6)
    held = rng.random(400) < 0.5                       # some of them reachable: those are drawn as reachable
    fig = plot_reach(pts, reachable, along_passes=along, held_off=held)
    drawn = {c.get_label(): len(c.get_offsets()) for c in fig.axes[0].collections}
    plt.close(fig)
    assert drawn == {"reachable, but not feeding along the passes": int((reachable & ~along).sum()),
                     "reachable": int(along.sum()),
                     "clear, but the pad rests on the part around it": int((held & ~reachable).sum()),
                     "unreachable with this tool": int((~reachable & ~held).sum())}
    assert sum(drawn.values()) == len(pts)


def test_the_report_shows_each_band_table_the_verification_holds():
    """The report's band tables: one per band list in the summary's verification (the face's edge, a joint
    between sub-regions), with each band's figures; none without a verification or for a list it lacks."""
    from hubopt.io.report import _band_tables
    band = {"lo_mm": 8.0, "hi_mm": None, "area_share": 0.25, "within_tol": 0.875, "untouched": 0.0625,
            "mean_um": 81.25}
    both = _band_tables({"verify": {"edge_bands": [band], "joint_bands": [{**band, "within_tol": 0.5}],
                                    "joint_bands_off_edge": [band], "off_edge_mm": 4.0}})
    assert both.count("<table>") == 3 and "Only the points at least 4 mm from the face&#x27;s edge." in both
    assert "distance to the face&#x27;s edge [mm]" in both and "distance to a joint between sub-regions [mm]" in both
    assert "<td>8 - </td><td>25.0%</td><td>87.5%</td><td>6.2%</td><td>81.2</td>" in both and "<td>50.0%</td>" in both
    edge_only = _band_tables({"verify": {"edge_bands": [band]}})
    assert edge_only.count("<table>") == 1 and "joint" not in edge_only
    assert _band_tables({}) == "" and _band_tables({"verify": None}) == ""
