# The two commands of the README: `make run` (the main job) and `make test`.
# Each creates .venv and installs what it needs on first use (scripts/setup.sh).
.PHONY: run test setup setup-dev

setup:
	bash scripts/setup.sh

setup-dev:
	bash scripts/setup.sh dev

run: setup
	.venv/bin/hubopt plan --out out --overwrite

# Two pytest workers on two cores: each worker's libraries (OpenMP in open3d, OpenBLAS) run one thread, so the
# workers do not oversubscribe the cores.
test: setup-dev
	OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python -m pytest -q -p no:cacheprovider -n 2 --dist loadgroup --durations=25
