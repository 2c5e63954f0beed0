# The two commands of the README: `make run` (the main job) and `make test`.
# Each creates .venv and installs what it needs on first use (scripts/setup.sh).
.PHONY: run test setup setup-dev

setup:
	bash scripts/setup.sh

setup-dev:
	bash scripts/setup.sh dev

run: setup
	.venv/bin/hubopt plan --out out --overwrite

test: setup-dev
	.venv/bin/python -m pytest -q -p no:cacheprovider -n 2 --dist loadgroup --durations=25
