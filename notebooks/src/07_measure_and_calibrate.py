import sys
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
from nb import write  # noqa: E402

write(Path(__file__).resolve().parents[1] / "07_measure_and_calibrate.ipynb", [
("md", """# 07 · After grinding: measure, calibrate, rework, plan again

The loop a process engineer runs: plan, grind, scan, calibrate the process model on the scan, rework what the
part still lacks, and plan the next parts with the calibrated model. Here the grinding and the scanner are simulated, so that the truth is known: a plate with
an off-centre hole (150 x 110 mm) is planned with the paper's Preston coefficient, then "ground" by the
verifier with a process that removes 12 % more, whose paper wears (K falling 0.3 % per second of grinding) and
whose force rises over 0.25 s at every touch-down, and the paper is not changed. The scan is that surface every 0.5 mm with 5 um of noise,
1 % outliers, turned by a few degrees and shifted by a few mm. On the command line the same steps are
`hubopt measure OUTDIR after.ply --out DIR`, `hubopt calibrate OUTDIR DIR --json cal.json` and
`hubopt rework OUTDIR DIR --config cal.toml --out FIX`."""),
("code", """import dataclasses, tempfile, tomllib
from pathlib import Path
import matplotlib.pyplot as plt
import numpy as np
import trimesh
from hubopt.batch.example import SMALL_CONFIG
from hubopt.errors import InputError
from hubopt.measure.depth import synthetic_scan
from hubopt.pipeline.config import Config
from hubopt.measure.prior import Prior
from hubopt.pipeline.measurement import calibrate_saved, measure_saved, replay_saved, rework
from hubopt.pipeline.plan import plan_hub, verify_trajectory
from hubopt.verify.verifier import Resolution, verify, verify_points

folder = Path(tempfile.mkdtemp())
plate = trimesh.creation.box((150.0, 110.0, 12.0))
plate.apply_translation([0.0, 0.0, -6.0])
hole = trimesh.creation.cylinder(radius=18.0, height=40.0, sections=128)
hole.apply_translation([-28.0, 15.0, 0.0])
plate.difference(hole).export(folder / "plate.stl")
config = Config.from_dict(tomllib.loads(SMALL_CONFIG)["config"])
config = dataclasses.replace(config, verify=Resolution(), plan=dataclasses.replace(config.plan, refine="face"),
                             process=dataclasses.replace(config.process, paper_change="never"))
planned = plan_hub(folder / "plate.stl", config, axis=(0.0, 0.0, 1.0))
print(f"{len(planned.plan.trajectory)} waypoints, K = {config.process.preston_k} um/(MPa mm)")"""),
("md", """## Grinding and scanning, simulated
The true process replayed by the verifier at a finer resolution than the plan's and on its own points; the scan
made from that surface."""),
("code", """true = dataclasses.replace(config.process, preston_k=1.12 * config.process.preston_k, wear_per_s=3e-3,
                           landing_rise_s=0.25)
face = planned.face
truth_points = verify_points(face.region, face.mesh, Resolution(spacing_mm=0.8), seed=7)
truth = verify(planned.plan.trajectory, true, face.part_mesh, truth_points,
               Resolution(elements=3200, step_mm=1.0, h_tol_mm=0.001, sub_mm=0.25))
scan = synthetic_scan(face.part_mesh, truth_points.points_mm, truth.depth_um, spacing_mm=0.5, noise_um=5.0, outliers=0.01,
                      rotation_deg=(2.0, -1.5, 3.0), translation_mm=(3.0, -2.0, 4.0), seed=3)
trimesh.PointCloud(scan).export(folder / "after.ply")
print(f"scan: {len(scan)} points; true depth {truth.stats.within_tol:.1%} within tolerance")"""),
("md", """## Measure
The plan's program replayed by the verifier at the plan's own points (its prediction), the scan registered to
the part where the plan grinds nothing, and the removal read at the points against the CAD model."""),
("code", """replay = replay_saved(planned.plan)
m = measure_saved(replay, folder / "after.ply")
print(f"registration: fit RMS {1000 * m.after.fit_rms_mm:.1f} um ({m.after.start} start), "
      f"{100 * m.after.overlap:.1f} % of the scan on the part")
print(f"measured {m.stats.within_tol:.1%} within tolerance, predicted {m.predicted.within_tol:.1%}; "
      f"measured - predicted {m.minus_predicted_mean_um:+.1f} um mean, {m.minus_predicted_rms_um:.1f} um RMS")
from hubopt.io.plot import plot_face_depth, plot_face_difference
fig, (a, b) = plt.subplots(1, 2, figsize=(13, 4.8))
ok = m.measured
plot_face_depth(m.points_mm[ok], m.depth_um[ok], true.target_depth_um, true.max_over_um, "measured depth", ax=a)
plot_face_difference(m.points_mm, m.depth_um - m.predicted_um, "measured - predicted [um]", ax=b)
fig.tight_layout()
fig"""),
("md", """## Calibrate
K, the wear rate and the rise time fitted by least squares (CasADi, Ipopt) over the executed program."""),
("code", """cal = calibrate_saved(replay, m.depth_um)
for name, t in (("preston_k", true.preston_k), ("wear_per_s", true.wear_per_s),
                ("landing_rise_s", true.landing_rise_s)):
    ci = getattr(cal, name + "_ci")
    print(f"{name:15s} fitted {getattr(cal, name):.5g}  95 % [{ci[0]:.5g}, {ci[1]:.5g}]  true {t:.5g}")
print(f"residual {cal.fit_rms_um:.2f} um RMS, with the plan's model {cal.plan_rms_um:.2f} um")"""),
("md", """## Rework the part
A corrective plan for what the measurement says the part still lacks, planned with the calibrated model: the
measured depth is where every stage starts, sub-regions and waypoints with nothing short are left out, and the
force is lowered so that one fast pass grinds at most 5 um. It is judged here twice: by the verifier as
`hubopt rework` reports it (measured + rework), and replayed with the true process on the true ground
surface."""),
("code", """calibrated = dataclasses.replace(config, process=cal.process(config.process))
judge = dataclasses.replace(config, process=true)
prior = Prior(m.points_mm, m.depth_um)

def report(fix, touch_down):
    f = fix.figures
    print(f"rework: force {fix.planned.plan.config.process.force_n:.3g} N, {f['passes']} passes, "
          f"{f['grinding_s']:.0f} s grinding (the first plan {planned.timing.contact_s:.0f} s)")
    print(f"measured before the rework {f['rework_of']['within_tol']:.1%} within tolerance; verified after "
          f"{f['within_tol']:.1%}; gate: {'; '.join(f['gate']['reasons']) or 'passed'}")
    # the rework's program runs at its own force (lowered for the rework) and touch-down, in the true process
    force = fix.planned.plan.config.process.force_n
    at_force = dataclasses.replace(judge, process=dataclasses.replace(true, force_n=force, touch_down=touch_down))
    after = verify_trajectory(fix.planned.plan.trajectory, face, at_force, 11,
                              prior=Prior(truth_points.points_mm, truth.depth_um))
    print(f"under the true process, on the truly ground surface: {after.stats.within_tol:.1%} within tolerance "
          f"(the first grind {truth.stats.within_tol:.1%})")"""),
("md", """With the force rising over 0.25 s at every touch-down, each hold grinds a spot tens of um deep at a
standstill, deeper than the room the face has left where it is short, and the first grind's own
holds have already over-ground spots along the passes; so a rework whose touch-downs hold (the calibrated
config as it is) keeps nothing, and `rework` refuses it in one line (`hubopt rework` exits with status 2 and
writes nothing). With `[process] touch_down = "moving"` the tool meets the face already moving at the run's
first feed (the robot program's press start moves on at once): the force rises along the way, no spot is
ground, and the rework can fill what the part lacks. The verifier replays the rise on both judgements."""),
("code", """moving = dataclasses.replace(calibrated, process=dataclasses.replace(calibrated.process, touch_down="moving"))
try:
    report(rework(planned.plan, prior, moving), "moving")
except InputError as exc:           # what `hubopt rework` prints as its one line
    print(f"rework refused: {exc}")"""),
("md", """## Plan again with the calibrated model
The part planned with the calibrated coefficients: the feed refinement plans with the K that each pose will
have as the paper wears and with the depth of the touch-downs' holds. Both plans replayed with the true
process."""),
("code", """again = plan_hub(folder / "plate.stl", calibrated, axis=(0.0, 0.0, 1.0))
for label, plan in (("first plan", planned), ("calibrated plan", again)):
    v = verify_trajectory(plan.plan.trajectory, plan.face, judge, 11)
    print(f"{label:16s} under the true process: {v.stats.within_tol:.1%} within tolerance, "
          f"mean depth {np.average(v.depth_um, weights=v.points.area_mm2):.1f} um (wanted {true.target_depth_um:g})")"""),
])
