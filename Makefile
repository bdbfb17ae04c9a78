# Set-up is part of every target: a fresh clone needs only Python 3.11+ and make.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: test reproduce results benchmark any-task online-basis sigma0 reports unpack pack lint bench docs clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed-test: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $@

test: $(VENV)/.installed-test
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/python -m pytest
	$(MAKE) docs

# The documentation site, offline, into site/ (not committed); a warning (a broken reference,
# a missing page) fails the build.
docs: $(VENV)/.installed-test
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet

reproduce: $(VENV)/.installed-test
	$(BIN)/okbc reproduce

# The full study (sensitivity, tuned settings) behind docs/results/REPORT.md: about 7 minutes on 2 cores.
results: $(VENV)/.installed-test
	$(BIN)/okbc reproduce --full --out results/full --report docs/results

# The full benchmark behind docs/results/BENCHMARK.md (10 tuning runs per setting, 50 report and
# 50 confirmation runs per row, every tuned method's defaults beside it; the committed second
# edition, with 20 confirmation runs and no defaults rows, took 2 h 17 min on 2 cores shared
# with other jobs at 59b0d32); it resumes the units an earlier run finished.
benchmark: $(VENV)/.installed-test
	$(BIN)/okbc benchmark --full --out results/benchmark-full --report docs/results

# docs/results/ANY_TASK.md: okbc.make_agent against every tuned method on 13 tasks (10 tuning
# runs per setting, 20 report runs); it shares the benchmark's units on the benchmark's tasks.
any-task: $(VENV)/.installed-test
	$(BIN)/okbc benchmark --suite any-task --full --out results/benchmark-full --report docs/results

# docs/results/ONLINE_BASIS.md: optimistic state clustering's ablation on tuning seeds (360
# runs, most of them growing thousands of centres on Acrobot and Cart-Pole) and its benchmark
# rows; after `make benchmark`.
ABLATIONS := mountain_car acrobot cartpole_rlglue_reward
online-basis: $(VENV)/.installed-test
	for task in $(ABLATIONS); do \
		$(BIN)/okbc sweep docs/results/online_basis/$$task.toml --out results/ablation-$$task || exit 1; \
	done
	$(BIN)/python docs/results/online_basis/report.py

# docs/results/sigma0/: the sweeps behind KernelClustering's default sigma0 (a few minutes on 2
# cores); their summaries are copied beside the sweep files, and the table choose.py prints is
# the one its README.md quotes.
SIGMA0 := mountain_car acrobot
sigma0: $(VENV)/.installed-test
	for task in $(SIGMA0); do \
		$(BIN)/okbc sweep docs/results/sigma0/$$task.toml --out results/sigma0-$$task || exit 1; \
		cp results/sigma0-$$task/summary.csv docs/results/sigma0/$$task-summary.csv; \
	done
	$(BIN)/python docs/results/sigma0/choose.py

# Every committed report, at one revision: the benchmark first, since ONLINE_BASIS reads it.
reports: benchmark any-task online-basis results sigma0

# The records behind the reports, committed: records/NAME holds results/NAME's finished units,
# a part per `make pack`. `make unpack` restores them, after which `make benchmark` (or
# any-task) finds those units done and resumes from there; `make pack` adds what results/ has
# since (a long regeneration spans machines this way).
RECORDS := benchmark-full $(addprefix ablation-,$(ABLATIONS)) $(addprefix sigma0-,$(SIGMA0))
unpack: $(VENV)/.installed-test
	for name in $(RECORDS); do \
		if [ -d records/$$name ]; then $(BIN)/okbc archive unpack records/$$name results/$$name || exit 1; fi; \
	done
pack: $(VENV)/.installed-test
	for name in $(RECORDS); do \
		if [ -d results/$$name ]; then $(BIN)/okbc archive pack results/$$name records/$$name || exit 1; fi; \
	done

lint: $(VENV)/.installed-test
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

bench: $(VENV)/.installed-test
	$(BIN)/python benchmarks/envs.py
	$(BIN)/python benchmarks/agents.py
	$(BIN)/python benchmarks/sweep.py

clean:
	rm -rf $(VENV) build site src/*.egg-info .pytest_cache
