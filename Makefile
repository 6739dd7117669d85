# Two entry points for a fresh machine: `make test` and `make train`. Both set up first.
PY := .venv/bin/python

.PHONY: setup test test-all lint train baselines bench clean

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
# station, passes obstacles on their left as a mapless policy can and keeps 0.15 m from them, and
# steers in from anywhere in a funnel in front of the station, with the laser's memory of the
# last 3 s in the state: 300 obstacle-free and 375 with 2 obstacles (~35 min side by side);
# behaviour cloning into the paper's network, which also reads the proximity of the laser and its
# memory within 1.5 m, with the steps that close drawn 4x as often (~15 min: `models/bc_sd.pt`);
# then PPO on the shaped reward through the laser shield, with two obstacles and a crash costing
# as much as a docking gives, started from that policy (its critic fitted alone for the first 10
# iterations) with the BC loss kept on the obstacle-free demonstrations (~1.5 h on 2 cores:
# `models/ppo_shield.pt`), and the paper's evaluation of the clone and, through the shield, of
# the PPO policy on 100 tasks. Rerun after a kill: each finished step is kept; recordings, BC and
# PPO resume.
DEMOS := data/demos/sd_free.npz
DEMOS_OBSTACLES := data/demos/sd_obstacles2.npz data/demos/sd_obstacles2_b.npz
EXPERT := $(PY) -m mani_dock.expert --action-noise 0.3 --control-mode pd_base_vel_tilt_pos \
	--blind-search --detection-memory --laser-memory --smooth-dock
RECORD := $(EXPERT) --detour-left --clearance 0.15
BC := runs/bc_sd
NEAR := --near-range-m 1.5 --near-weight 3
RUN := runs/ppo_shield_sd

data/demos/sd_free.npz: | setup
	$(RECORD) --episodes 300 --seed 60000 --record $@

data/demos/sd_obstacles2.npz: | setup
	$(RECORD) --episodes 150 --obstacles 2 --seed 70000 --record $@

data/demos/sd_obstacles2_b.npz: | setup
	$(RECORD) --episodes 225 --obstacles 2 --seed 71000 --record $@

$(BC)/done: $(DEMOS) $(DEMOS_OBSTACLES)
	$(PY) -m mani_dock.bc --demos $(DEMOS) $(DEMOS_OBSTACLES) $(NEAR) --exp-name $(notdir $(BC)) \
		--epochs 8 $(if $(wildcard $(BC)/ckpt.pt),--resume,)
	$(PY) -m mani_dock.evaluate --checkpoint $(BC)/policy.pt --episodes 100 --seed 100000 \
		--out results/eval/make_train_bc
	touch $@

train: setup $(BC)/done
	$(PY) -m mani_dock.ppo --exp-name $(notdir $(RUN)) --detection-memory --laser-memory \
		--near-range-m 1.5 --obstacles 2 --critic-warmup-iters 10 --collision-penalty 1.0 \
		--bc-demos $(DEMOS) --bc-coef 0.5 --no-curriculum --shield \
		--learning-rate 1e-4 --train-episode-steps 500 --total-timesteps 120000 --eval-every 30 \
		--eval-episodes 8 \
		$(if $(wildcard $(RUN)/ckpt.pt),--resume,--init-from $(BC)/policy.pt)
	$(PY) -m mani_dock.evaluate --checkpoint $(RUN)/policy.pt --episodes 100 --seed 100000 \
		--shield --out results/eval/make_train

# The paper's two baselines on the sparse reward, with the same network, obstacles and PPO budget
# as `make train`'s PPO step, from random weights: plain PPO, and PPO with the BC loss on
# demonstrations of the same expert keeping 0.25 m from obstacles (the set `runs/bc_c25` was
# cloned from; over an hour each on 2 cores: evaluations of a policy that does not dock yet run
# near 1000 steps an episode); then Fig. 5 of the three runs and the paper's evaluation of
# PPO + BC on 200 tasks each, with two obstacles and without (~20 min each)
C25_DEMOS := data/demos/c25_free.npz data/demos/c25_obstacles2.npz data/demos/c25_obstacles2_b.npz
SPARSE := --reward sparse --detection-memory --laser-memory --near-range-m 1.5 --obstacles 2 \
	--no-curriculum --train-episode-steps 500 --total-timesteps 120000 --eval-every 30 --eval-episodes 8
EVAL_BC := $(PY) -m mani_dock.evaluate --checkpoint runs/ppo_bc_c25/policy.pt --episodes 200 \
	--seed 100000 --workers 2

data/demos/c25_free.npz: | setup
	$(EXPERT) --detour-left --clearance 0.25 --episodes 300 --seed 60000 --record $@

data/demos/c25_obstacles2.npz: | setup
	$(EXPERT) --detour-left --clearance 0.25 --episodes 150 --obstacles 2 --seed 70000 --record $@

data/demos/c25_obstacles2_b.npz: | setup
	$(EXPERT) --detour-left --clearance 0.25 --episodes 225 --obstacles 2 --seed 71000 --record $@

baselines: setup $(C25_DEMOS)
	$(PY) -m mani_dock.ppo --exp-name ppo_sparse_lm $(SPARSE) \
		$(if $(wildcard runs/ppo_sparse_lm/ckpt.pt),--resume,)
	$(PY) -m mani_dock.ppo --exp-name ppo_bc_c25 $(SPARSE) --bc-demos $(C25_DEMOS) --bc-coef 0.5 \
		$(if $(wildcard runs/ppo_bc_c25/ckpt.pt),--resume,)
	$(PY) -m mani_dock.plot runs/ppo_sparse_lm runs/ppo_bc_c25 $(RUN) \
		--labels "PPO (sparse)" "PPO + BC (sparse)" "BC, then PPO + BC (shaped, shield)" \
		--out results/fig5_sd.png > results/fig5_sd.json
	$(EVAL_BC) --obstacles 2 --out results/eval/make_baselines_ppo_bc_obstacles2
	$(EVAL_BC) --out results/eval/make_baselines_ppo_bc

bench: setup
	$(PY) scripts/bench_env.py

clean:
	rm -rf .venv build dist *.egg-info
