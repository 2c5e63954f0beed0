"""The same batch on 1 and on 2 Dask workers: the small study of ``hubopt.batch.example`` (an annular plate
planned at several forces, coarse settings), each run into a fresh folder on a LocalCluster of worker
processes (one thread each) started and warmed up (hubopt imported in every worker) before the clock starts,
in rounds of (1 worker, 2 workers); the speed-up is the median of the rounds' ratios, every round's times kept.
Target: at least 1.7 times faster on 2 workers than on 1, on the 2-core machine.

    python benchmarks/batch.py --json results/batch.json
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import parser, write_json  # noqa: E402


def _warm() -> bool:
    import hubopt.pipeline.outcome  # noqa: F401
    return True


def main() -> None:
    ap = parser(__doc__, "results/batch.json")
    ap.add_argument("--plans", type=int, default=4, help="plans in the batch (forces 10, 11, ... N)")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of (1 worker, 2 workers), one after the other; "
                    "the speed-up is the median of the rounds' ratios (the machine is shared and noisy)")
    args = ap.parse_args()
    import numpy as np
    from dask.distributed import Client

    from hubopt.batch import run
    from hubopt.batch.engine import local_cluster
    from hubopt.batch.example import write_example
    forces = [10.0 + k for k in range(2 if args.quick else args.plans)]
    out: dict = {"plans": len(forces), "forces_n": forces, "rounds": []}
    with tempfile.TemporaryDirectory() as tmp:
        manifest = write_example(Path(tmp) / "study", forces)
        for rnd in range(args.rounds):
            row: dict = {}
            for workers in (1, 2):
                with local_cluster(workers) as cluster, Client(cluster) as client:
                    client.run(_warm)
                    t0 = time.perf_counter()
                    result = run(manifest, Path(tmp) / f"out{rnd}_{workers}", client=client)
                    wall = time.perf_counter() - t0
                statuses = sorted({r["status"] for r in result.rows})
                print(f"round {rnd + 1}, {workers} worker(s): {len(result.rows)} plans in {wall:.1f} s "
                      f"({', '.join(statuses)})")
                row.update({f"workers_{workers}_s": wall, f"workers_{workers}_status": statuses,
                            f"workers_{workers}_plan_s": [r["wall_s"] for r in result.rows],
                            f"workers_{workers}_within_tol_reachable": [r["within_tol_reachable"]
                                                                        for r in result.rows]})
            row["speedup"] = row["workers_1_s"] / row["workers_2_s"]
            out["rounds"].append(row)
    ratios = sorted(r["speedup"] for r in out["rounds"])
    out.update({k: float(np.median([r[k] for r in out["rounds"]])) for k in ("workers_1_s", "workers_2_s")})
    out["workers_1_status"] = out["rounds"][0]["workers_1_status"]
    out["workers_2_status"] = out["rounds"][0]["workers_2_status"]
    out["speedup"] = float(np.median(ratios))
    out["targets"] = {"speedup_at_least": 1.7}
    print(f"speedup by round {', '.join(f'{r:.2f}' for r in ratios)}; median {out['speedup']:.2f} (target 1.7)")
    write_json(args.json, out)


if __name__ == "__main__":
    main()
