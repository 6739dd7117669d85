# Entry points for a fresh machine: `make test` and `make train` (the paper's method); each sets up first.
PY := .venv/bin/python

.PHONY: setup test test-all lint train baselines train-shield bench clean

setup:
	bash scripts/setup.sh

test: setup
	$(PY) -m ruff check mani_dock tests scripts
	$(PY) -m pytest -q --durations=15

test-all: setup
	$(PY) -m pytest -q -m ""

lint: setup
	$(PY) -m ruff check mani_dock tests scripts

# The paper's method, the recipe: PPO on the shaped reward (eq. 3 + 1 on docking, oracle
# detections) from random weights, no demonstrations, no shield, with a start curriculum that
# begins 0.1-0.2 m out, widens and steps back (our addition), 358k env steps in batches of 2048
# (`python -m mani_dock.ppo`'s defaults: runs/ppo_paper, ~1 h on 2 cores); then the paper's
# evaluation of the policy alone on 500 tasks per scenario with the shipped detector in the
# loop, into the run folder. A rerun after a kill resumes the run and its evaluations. Its
# policy ships as models/ppo_paper.pt, with its evaluations in results/eval (docs/results.md
# lists their commands).
PAPER := runs/ppo_paper
EVAL := $(PY) -m mani_dock.evaluate --episodes 500 --seed 100000 --detector model --workers 2

train: setup
	$(PY) -m mani_dock.ppo --no-capture-video $(if $(wildcard $(PAPER)/ckpt.pt),--resume,)
	$(EVAL) --checkpoint $(PAPER)/policy.pt --out $(PAPER)/eval_obstacles0
	$(EVAL) --checkpoint $(PAPER)/policy.pt --obstacles 2 --out $(PAPER)/eval_obstacles2

# The paper's two baselines, the same recipe on the sparse reward: plain PPO, and PPO + BC on
# 300 noisy-expert (DART) demonstrations of the training scenario; then Fig. 5 of the three
# runs and the baselines' evaluations as `make train`'s, into their run folders. Their shipped
# runs predate the recipe's curriculum, batch and GAE lambda, so they keep the options they
# were made with.
DEMOS := data/demos/expert.npz
BASELINE := --curriculum-demote-at 0 --curriculum-first-distance 0.3 0.5 --num-steps 128 \
	--num-minibatches 4 --gae-lambda 0.95
EXPERT := $(PY) -m mani_dock.expert --action-noise 0.3 --detection-memory

$(DEMOS): | setup
	$(EXPERT) --episodes 300 --seed 60000 --record $@

baselines: setup $(DEMOS)
	$(PY) -m mani_dock.ppo --no-capture-video --reward sparse $(BASELINE) \
		--exp-name ppo_sparse \
		$(if $(wildcard runs/ppo_sparse/ckpt.pt),--resume,)
	$(PY) -m mani_dock.ppo --no-capture-video --reward sparse $(BASELINE) \
		--exp-name ppo_bc \
		--bc-demos $(DEMOS) --bc-coef 0.5 $(if $(wildcard runs/ppo_bc/ckpt.pt),--resume,)
	$(PY) -m mani_dock.plot runs/ppo_sparse runs/ppo_bc $(PAPER) \
		--labels "PPO (sparse)" "PPO + BC (sparse)" "PPO + extrinsic rewards (the paper's method)" \
		--out results/fig5.png > results/fig5.json
	for run in ppo_sparse ppo_bc; do \
		$(EVAL) --checkpoint runs/$$run/policy.pt --out runs/$$run/eval_obstacles0 && \
		$(EVAL) --checkpoint runs/$$run/policy.pt --obstacles 2 \
			--out runs/$$run/eval_obstacles2 || exit 1; \
	done

# The deployed system: noisy-expert demonstrations with the laser's memory of the last 3 s in
# the state, 300 obstacle-free and 375 with 2 obstacles (~35 min side by side); behaviour cloning
# into the paper's network, which also reads the laser's proximity within 1.5 m, the steps that
# close drawn 4x as often (~15 min: `models/bc_sd.pt`, deployed through the laser shield), and its
# evaluation through the shield on 100 tasks with the shipped detector in the loop. Then the PPO
# step that did not help: PPO on the shaped reward through the shield, two obstacles, a crash
# costing as much as a docking gives, started from that clone (its critic fitted alone for 10
# iterations) with the BC loss kept (~1.5 h: `models/ppo_shield.pt`), evaluated the same way
# (each evaluation into its run folder).
SD_DEMOS := data/demos/sd_free.npz
SD_DEMOS_OBSTACLES := data/demos/sd_obstacles2.npz data/demos/sd_obstacles2_b.npz
RECORD := $(EXPERT) --laser-memory
BC := runs/bc_sd
RUN := runs/ppo_shield_sd

data/demos/sd_free.npz: | setup
	$(RECORD) --episodes 300 --seed 60000 --record $@

data/demos/sd_obstacles2.npz: | setup
	$(RECORD) --episodes 150 --obstacles 2 --seed 70000 --record $@

data/demos/sd_obstacles2_b.npz: | setup
	$(RECORD) --episodes 225 --obstacles 2 --seed 71000 --record $@

$(BC)/done: $(SD_DEMOS) $(SD_DEMOS_OBSTACLES)
	$(PY) -m mani_dock.bc --demos $(SD_DEMOS) $(SD_DEMOS_OBSTACLES) --near-range-m 1.5 \
		--near-weight 3 --exp-name $(notdir $(BC)) --epochs 8 $(if $(wildcard $(BC)/ckpt.pt),--resume,)
	touch $@

train-shield: setup $(BC)/done
	$(PY) -m mani_dock.evaluate --checkpoint $(BC)/policy.pt --episodes 100 --seed 100000 \
		--detector model --shield --out $(BC)/eval_shield
	$(PY) -m mani_dock.ppo --exp-name $(notdir $(RUN)) --laser-memory \
		--near-range-m 1.5 --obstacles 2 --critic-warmup-iters 10 --collision-penalty 1.0 \
		--bc-demos $(SD_DEMOS) --bc-coef 0.5 --no-curriculum --shield \
		--learning-rate 1e-4 --train-episode-steps 500 --total-timesteps 120000 --eval-every 30 \
		--eval-episodes 8 $(if $(wildcard $(RUN)/ckpt.pt),--resume,--init-from $(BC)/policy.pt)
	$(PY) -m mani_dock.evaluate --checkpoint $(RUN)/policy.pt --episodes 100 --seed 100000 \
		--detector model --shield --out $(RUN)/eval_shield

bench: setup
	$(PY) scripts/bench_env.py

clean:
	rm -rf .venv build dist *.egg-info
