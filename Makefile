# Every target makes its own virtual environment from pyproject.toml on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
BENCH_STAMP := $(VENV)/.installed-bench
# imitation 1.0.1 pins gymnasium~=0.29 (irlx needs >= 1.0): it gets an environment of its own, exchanging
# arrays with irlx's through .npz files (bench/peers.py). torch is installed first, pinned, so that pip
# takes the CPU build this machine holds instead of resolving imitation's torch to a CUDA download.
PEERS := .venv-peers
PEERS_STAMP := $(PEERS)/.installed
SINGLE_THREAD := OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1

.PHONY: test test-all stress bench bench-scale bench-peers lint reproduce reproduce-lane-a reproduce-lane-b clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,lint,dask]'
	touch $(STAMP)

$(BENCH_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,lint,dask,bench]'
	touch $(BENCH_STAMP)

test: $(STAMP)  ## the whole default suite on every core (long experiments run their fast presets)
	$(BIN)/python -m pytest -n auto

test-all: $(STAMP)  ## also the slow full-size experiment tests
	$(BIN)/python -m pytest -m 'not stress'

stress: $(STAMP)  ## the long reliability runs: 50 kills, every bit of the first 4 KB of store files flipped, 50 concurrent-create rounds
	$(BIN)/python -m pytest -m stress

bench: $(BENCH_STAMP)  ## side-by-side benchmarks, written to results/bench.json
	$(BIN)/python -m bench

bench-scale: $(BENCH_STAMP)  ## 10^6 and 4 x 10^6 states and a 500 x 500 learn, one at a time (needs 16 GB)
	nice $(BIN)/python -m bench --scale --out results/bench-scale.json

$(PEERS_STAMP):
	$(PYTHON) -m venv $(PEERS)
	$(PEERS)/bin/python -m pip install --quiet --upgrade pip
	$(PEERS)/bin/python -m pip install --quiet torch==2.13.0
	$(PEERS)/bin/python -m pip install --quiet imitation==1.0.1
	touch $(PEERS_STAMP)

bench-peers: $(STAMP) $(PEERS_STAMP)  ## MCE IRL against imitation's (own venv): cross-check, speed, 100 x 100; results/bench-peers.json
	$(SINGLE_THREAD) nice $(BIN)/python -m bench.peers --peers-python $(PEERS)/bin/python --out results/bench-peers.json

lint: $(STAMP)  ## ruff over the code, tests and bench; mypy over the package
	$(BIN)/ruff check irlx tests bench
	$(BIN)/mypy

# make reproduce runs the experiment files in two lanes at once, each file's units in two processes: a file's
# last units leave a core idle (5 repetitions on 2 processes) that the other lane's fill. minigolf.toml runs
# before the mini-golf learners files, which read its model and hole experts from results/.cache
# (irlx.envs.cache). The lanes hold about the same CPU time (docs/experiments.md, "Reproducing").
# One BLAS thread a process: the processes fill the cores, and BLAS threads waiting for a core spin (a 251-square
# lstsq measured at 464 ms of CPU with the default threads under load, 6 ms with one).
REPRODUCE_A := gridworld learners surface clustering learners-frozenlake
REPRODUCE_B := minigolf learners-minigolf learners-minigolf-mce

reproduce: $(STAMP)  ## the paper's Table I, Fig. 3 and Fig. 5 and the learners' tables into results/, and README.md's result tables
	$(MAKE) --no-print-directory -j2 reproduce-lane-a reproduce-lane-b
	$(BIN)/irlx report all results --readme README.md

reproduce-lane-a reproduce-lane-b: $(STAMP)
	set -e; for name in $(if $(filter %-a,$@),$(REPRODUCE_A),$(REPRODUCE_B)); do \
		$(SINGLE_THREAD) $(BIN)/irlx experiment run experiments/$$name.toml --jobs 2; done

clean:
	rm -rf $(VENV) $(PEERS) .pytest_cache .ruff_cache
