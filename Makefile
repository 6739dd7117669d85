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

# The main job: noisy-expert demonstrations (DART) with and without obstacles, where the expert
# searches for an out-of-view station as a mapless policy must (~25 min), behaviour cloning into
# the paper's network with the detection memory in its state (~20 min), PPO on the shaped reward
# with 2 obstacles, started from that policy and keeping the BC loss (~1 h 10 min on 2 cores),
# then the paper's evaluation on 100 tasks. Rerun after a kill: each step that finished is kept,
# BC and PPO resume.
DEMOS := data/demos/dart_memory.npz
DEMOS_OBSTACLES := data/demos/dart_memory_obstacles2.npz
RECORD := $(PY) -m mani_dock.expert --action-noise 0.3 --control-mode pd_base_vel_tilt_pos \
	--blind-search --detection-memory
BC := runs/bc_memory
RUN := runs/ppo_shaped_memory

$(DEMOS): | setup
	$(RECORD) --episodes 300 --seed 60000 --record $@

$(DEMOS_OBSTACLES): | setup
	$(RECORD) --episodes 150 --obstacles 2 --seed 70000 --record $@

$(BC)/done: $(DEMOS) $(DEMOS_OBSTACLES)
	$(PY) -m mani_dock.bc --demos $(DEMOS) $(DEMOS_OBSTACLES) --exp-name bc_memory --epochs 15 \
		$(if $(wildcard $(BC)/ckpt.pt),--resume,)
	touch $@

train: setup $(BC)/done
	$(PY) -m mani_dock.ppo --exp-name ppo_shaped_memory --detection-memory --obstacles 2 \
		--bc-demos $(DEMOS) $(DEMOS_OBSTACLES) --bc-coef 0.5 --no-curriculum \
		--learning-rate 1e-4 --total-timesteps 120000 --eval-every 30 --eval-episodes 8 \
		$(if $(wildcard $(RUN)/ckpt.pt),--resume,--init-from $(BC)/policy.pt)
	$(PY) -m mani_dock.evaluate --checkpoint $(RUN)/policy.pt --episodes 100 --seed 100000 \
		--out results/eval/make_train

bench: setup
	$(PY) scripts/bench_env.py

clean:
	rm -rf .venv build dist *.egg-info
