import sys
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
from nb import write  # noqa: E402

write(Path(__file__).resolve().parents[1] / "08_batch_study.ipynb", [
("md", """# 08 · A force study on Dask

A process engineer's study of the grinding force: the same part planned at several forces, one Dask task per
plan, and the plans' figures side by side. `hubopt.batch.example` writes a small study (an annular plate,
40-90 mm, with coarse planning and verification settings, so that each plan takes seconds); for real wheels,
write a manifest of your own (see the README) and run `hubopt batch study.toml --out DIR`, here or on a
cluster (`--scheduler ADDRESS`)."""),
("code", """import tempfile
from pathlib import Path
import matplotlib.pyplot as plt
from dask.distributed import Client
from hubopt.batch.example import write_example
from hubopt.batch import run
from hubopt.batch.engine import local_cluster

folder = Path(tempfile.mkdtemp())
manifest = write_example(folder / "study", forces_n=(8.0, 12.0, 16.0))
print(manifest.read_text().split("[study]")[1].strip())"""),
("md", """## Run
A LocalCluster of two worker processes (one thread each); `client=None` would start one itself with a worker
per core. Every plan is written to `out/<name>/` as `hubopt plan` writes it; `out/batch.csv` and the sortable
`out/batch.html` list them all."""),
("code", """with local_cluster(2) as cluster, Client(cluster) as client:
    print("dashboard:", client.dashboard_link)
    result = run(manifest, folder / "out", client=client)
for r in result.rows:
    print(f"{r['name']:22s} {r['status']:8s} within tolerance {r['within_tol_reachable']:.1%}, "
          f"largest over-grind {r['max_over_um']:.2f} um, grinding {r['grinding_s']:.0f} s")
print(result.csv_path.read_text().splitlines()[0])"""),
("md", """## Side by side
The verifier's share of the face within tolerance and the grinding time against the force, and each plan's
verified depth map."""),
("code", """force = [float(r["study"].split("=")[1]) for r in result.rows]
fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.5))
a.plot(force, [100 * r["within_tol_reachable"] for r in result.rows], "o-")
a.set_xlabel("force [N]"); a.set_ylabel("within tolerance [% of the face]")
b.plot(force, [r["grinding_s"] for r in result.rows], "o-")
b.set_xlabel("force [N]"); b.set_ylabel("grinding time [s]")
fig.tight_layout()
fig"""),
("code", """fig, axes = plt.subplots(1, len(result.rows), figsize=(5 * len(result.rows), 4.5))
for ax, r in zip(axes, result.rows):
    ax.imshow(plt.imread(folder / "out" / r["name"] / "depth_map.png"))
    ax.set_title(r["study"]); ax.axis("off")
fig.tight_layout()
fig"""),
("md", """## Run again
A second run of the same manifest plans nothing: every plan's inputs (the model file's content, the config,
hubopt's version) are those it was done with."""),
("code", """again = run(manifest, folder / "out")
print([r["status"] for r in again.rows])"""),
])
