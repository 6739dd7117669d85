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

# The main job: noisy-expert demonstrations (DART), where the expert searches for an out-of-view
# station and passes obstacles on their left as a mapless policy can, 300 obstacle-free and 600
# with 2 obstacles (~40 min), behaviour cloning into the paper's network with the detection
# memory in its state (~11 min), a DAgger round and BC again (~32 min), then PPO on the shaped
# reward started from that policy with the BC loss kept (~1 h 10 min on 2 cores), and the
# paper's evaluation of the clones and the PPO policy on 100 tasks. Rerun after a kill: each finished
# step is kept, BC and PPO resume.
DEMOS := data/demos/dart_memory.npz
DEMOS_OBSTACLES := data/demos/dart_memory_obstacles2.npz data/demos/dart_memory_obstacles2_b.npz \
	data/demos/dart_memory_obstacles2_c.npz
RECORD := $(PY) -m mani_dock.expert --action-noise 0.3 --control-mode pd_base_vel_tilt_pos \
	--blind-search --detour-left --detection-memory
BC := runs/bc_memory_obstacles
DAGGER := data/demos/dagger_obstacles2.npz data/demos/dagger_obstacles2_b.npz
BC_DAGGER := runs/bc_dagger_near
# the network also reads the laser's proximity within 1.5 m, and BC draws the steps with an
# obstacle that close 4x as often (`mani_dock.bc --near-range-m --near-weight`)
NEAR := --near-range-m 1.5
RUN := runs/ppo_shaped_memory_free

data/demos/dart_memory.npz: | setup
	$(RECORD) --episodes 300 --seed 60000 --record $@

data/demos/dart_memory_obstacles2.npz: | setup
	$(RECORD) --episodes 150 --obstacles 2 --seed 70000 --record $@

data/demos/dart_memory_obstacles2_b.npz: | setup
	$(RECORD) --episodes 225 --obstacles 2 --seed 71000 --record $@

data/demos/dart_memory_obstacles2_c.npz: | setup
	$(RECORD) --episodes 225 --obstacles 2 --seed 72000 --record $@

$(BC)/done: $(DEMOS) $(DEMOS_OBSTACLES)
	$(PY) -m mani_dock.bc --demos $(DEMOS) $(DEMOS_OBSTACLES) --exp-name $(notdir $(BC)) \
		--epochs 8 $(if $(wildcard $(BC)/ckpt.pt),--resume,)
	$(PY) -m mani_dock.evaluate --checkpoint $(BC)/policy.pt --episodes 100 --seed 100000 \
		--out results/eval/make_train_bc
	touch $@

# DAgger: the cloned policy drives the first 0-30 steps of 300 two-obstacle episodes, the expert
# labels them and takes over (~16 min side by side); BC again on everything with the laser's
# proximity (~16 min)
data/demos/dagger_obstacles2.npz: $(BC)/done
	$(RECORD) --rollout $(BC)/policy.pt --episodes 150 --obstacles 2 --seed 80000 --record $@

data/demos/dagger_obstacles2_b.npz: $(BC)/done
	$(RECORD) --rollout $(BC)/policy.pt --episodes 150 --obstacles 2 --seed 81000 --record $@

$(BC_DAGGER)/done: $(DEMOS) $(DEMOS_OBSTACLES) $(DAGGER)
	$(PY) -m mani_dock.bc --demos $(DEMOS) $(DEMOS_OBSTACLES) $(DAGGER) $(NEAR) --near-weight 3 \
		--exp-name $(notdir $(BC_DAGGER)) --epochs 8 $(if $(wildcard $(BC_DAGGER)/ckpt.pt),--resume,)
	$(PY) -m mani_dock.evaluate --checkpoint $(BC_DAGGER)/policy.pt --episodes 100 --seed 100000 \
		--out results/eval/make_train_bc_dagger
	touch $@

train: setup $(BC_DAGGER)/done
	$(PY) -m mani_dock.ppo --exp-name $(notdir $(RUN)) --detection-memory $(NEAR) \
		--bc-demos $(DEMOS) $(DEMOS_OBSTACLES) $(DAGGER) --bc-coef 0.5 --no-curriculum \
		--learning-rate 1e-4 --total-timesteps 120000 --eval-every 30 --eval-episodes 8 \
		$(if $(wildcard $(RUN)/ckpt.pt),--resume,--init-from $(BC_DAGGER)/policy.pt)
	$(PY) -m mani_dock.evaluate --checkpoint $(RUN)/policy.pt --episodes 100 --seed 100000 \
		--out results/eval/make_train

bench: setup
	$(PY) scripts/bench_env.py

clean:
	rm -rf .venv build dist *.egg-info
