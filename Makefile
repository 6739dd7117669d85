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

# The main job: expert demonstrations (1 min), then PPO on the shaped reward with the start
# curriculum and annealed behaviour cloning (about 2 h 10 min on 2 cores; rerun after a kill
# and it resumes), then the paper's evaluation on 100 tasks.
DEMOS := data/demos/expert_tilt_pos.npz
RUN := runs/ppo_shaped_bc

$(DEMOS): | setup
	$(PY) -m mani_dock.expert --episodes 60 --seed 50000 --control-mode pd_base_vel_tilt_pos \
		--record $(DEMOS)

train: setup $(DEMOS)
	$(PY) -m mani_dock.ppo --exp-name ppo_shaped_bc --total-timesteps 300000 \
		--bc-demos $(DEMOS) --bc-coef 0.5 --bc-steps 150000 \
		$(if $(wildcard $(RUN)/ckpt.pt),--resume,)
	$(PY) -m mani_dock.evaluate --checkpoint $(RUN)/policy.pt --episodes 100 --seed 100000 \
		--out results/eval/make_train

bench: setup
	$(PY) scripts/bench_env.py

clean:
	rm -rf .venv build dist *.egg-info
