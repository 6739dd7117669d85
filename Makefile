# Two entry points for a fresh machine: `make test` and `make train`. Both set up first.
PY := .venv/bin/python

.PHONY: setup test test-all lint train bench clean

setup:
	bash scripts/setup.sh

test: setup
	$(PY) -m ruff check mani_dock tests scripts
	$(PY) -m pytest -q

test-all: setup
	$(PY) -m pytest -q -m ""

lint: setup
	$(PY) -m ruff check mani_dock tests scripts

# The main job: noisy-expert demonstrations (DART, ~10 min), behaviour cloning into the paper's
# network (12-20 min), PPO on the shaped reward started from that policy, with the BC loss kept
# (~1 h 10 min on 2 cores), then the paper's evaluation on 100 tasks. Rerun after a kill: each step
# that finished is kept, and BC and PPO resume.
DEMOS := data/demos/dart_tilt_pos.npz
BC := runs/bc_dart
RUN := runs/ppo_shaped_dart

$(DEMOS): | setup
	$(PY) -m mani_dock.expert --episodes 300 --action-noise 0.3 --seed 60000 \
		--control-mode pd_base_vel_tilt_pos --record $(DEMOS)

$(BC)/done: $(DEMOS)
	$(PY) -m mani_dock.bc --demos $(DEMOS) --exp-name bc_dart --epochs 15 \
		$(if $(wildcard $(BC)/ckpt.pt),--resume,)
	touch $@

train: setup $(BC)/done
	$(PY) -m mani_dock.ppo --exp-name ppo_shaped_dart \
		--bc-demos $(DEMOS) --bc-coef 0.5 --no-curriculum --learning-rate 1e-4 \
		--total-timesteps 120000 --eval-every 30 --eval-episodes 8 \
		$(if $(wildcard $(RUN)/ckpt.pt),--resume,--init-from $(BC)/policy.pt)
	$(PY) -m mani_dock.evaluate --checkpoint $(RUN)/policy.pt --episodes 100 --seed 100000 \
		--out results/eval/make_train

bench: setup
	$(PY) scripts/bench_env.py

clean:
	rm -rf .venv build dist *.egg-info
