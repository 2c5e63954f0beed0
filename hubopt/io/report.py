"""The report of a plan: the figures of the paper's Fig. 4 and Fig. 6 for our plan (projection with
sub-regions, passes and lifted moves; simulated depth on the face; its histogram against the tolerance) and
the summary table, as PNG files and one HTML page."""
from __future__ import annotations

import html
from pathlib import Path
from typing import Any

from ..pipeline.plan import Planned
from ..verify.simulate import DepthMap
from .plot import plot_depth_histogram, plot_face_depth, plot_segmentation

SUMMARY_ROWS = (("sub_regions", "sub-regions", "{:d}"), ("passes", "passes", "{:d}"), ("lifts", "lifts", "{:d}"),
                ("interval_mm", "interval moves [mm]", "{:.0f}"), ("grinding_s", "grinding time [s]", "{:.0f}"),
                ("total_s", "total time [s]", "{:.0f}"), ("mr_um", "MR [um]", "{:.2f}"),
                ("rms_um", "RMS [um]", "{:.2f}"),
                ("within_tol", "share within tolerance", "{:.1%}"),
                ("max_over_um", "largest over-grind [um]", "{:.2f}"),
                ("bottomed_poses", "poses with the pad bottomed out", "{:d}"),
                ("planning_s", "planning wall time [s]", "{:.1f}"))


def write_report(planned: Planned, depth_map: DepthMap, summary: dict[str, Any], out: Path) -> list[str]:
    """Write layout.png, depth_map.png, depth_histogram.png and report.html into ``out``; return the names."""
    import matplotlib.pyplot as plt
    p = planned.plan.config.process
    seq = planned.sequence
    fig = plot_segmentation(planned.segmentation, list(planned.paths), [(m.a, m.b) for m in seq.moves[1:] if m.lifted],
                            title=f"{len(planned.plan.cells)} sub-regions, {summary['passes']} passes, "
                                  f"{summary['lifts']} lifts")
    fig.savefig(out / "layout.png", dpi=100)
    plt.close(fig)
    fig = plot_face_depth(depth_map.cloud.points_mm, depth_map.depth_um, p.target_depth_um, p.max_over_um,
                          title=f"simulated depth: {depth_map.stats.within_tol:.1%} within tolerance")
    fig.savefig(out / "depth_map.png", dpi=100)
    plt.close(fig)
    fig = plot_depth_histogram(depth_map.depth_um, p.target_depth_um, p.max_over_um)
    fig.savefig(out / "depth_histogram.png", dpi=100)
    plt.close(fig)
    rows = "\n".join(f"<tr><td>{html.escape(label)}</td><td>{fmt.format(summary[key])}</td></tr>"
                     for key, label, fmt in SUMMARY_ROWS if key in summary)
    page = f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>hubopt plan</title>
<style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto}}td{{padding:2px 12px}}
img{{max-width:100%}}</style></head><body>
<h1>hubopt plan: {html.escape(Path(planned.plan.model).name)}</h1>
<p>Spacing: {html.escape(summary['spacing'])}; wanted depth {p.target_depth_um:g} um, over-grind limit
{p.max_over_um:g} um, force {p.force_n:g} N. Figures of the simulated depth come from the independent
simulator (the executed trajectory replayed over {summary.get('cloud_points', 0)} face points).</p>
<table>{rows}</table>
<h2>Sub-regions, passes and lifted moves</h2><img src="layout.png">
<h2>Simulated depth on the face</h2><img src="depth_map.png">
<h2>Depth against the tolerance</h2><img src="depth_histogram.png">
</body></html>
"""
    (out / "report.html").write_text(page)
    return ["layout.png", "depth_map.png", "depth_histogram.png", "report.html"]
