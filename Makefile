# Two entry points for a fresh machine: `make test` and `make train`. Both set up first.
PY := .venv/bin/python

.PHONY: setup test test-all lint train expert bench clean

setup:
	bash scripts/setup.sh

test: setup
	$(PY) -m ruff check mani_dock tests scripts
	$(PY) -m pytest -q

test-all: setup
	$(PY) -m pytest -q -m ""

lint: setup
	$(PY) -m ruff check mani_dock tests scripts

# Until the PPO trainer lands, the main job is the scripted expert through the paper's protocol.
train: setup
	$(PY) -m mani_dock.expert --episodes 20 --seed 0

bench: setup
	$(PY) scripts/bench_env.py

clean:
	rm -rf .venv build dist *.egg-info
