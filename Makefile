# The two commands a new user types: `make run` and `make test`. Both create .venv when it is
# missing. torch==2.13.0 is installed first because it resolves to the CPU wheel on disk; asking
# for an open range first pulls a multi-GB CUDA build.
PY      := .venv/bin/python
STAMP   := .venv/.installed
TORCH   := torch==2.13.0
AKIT    ?= ../shared/data/A-KIT
DVLPROB_DATA ?= $(AKIT)
export DVLPROB_DATA
# The main job runs on A-KIT when the data is there, on the built-in simulator otherwise.
DATA    ?= $(if $(wildcard $(DVLPROB_DATA)/Trajectory1),akit,sim)
ARGS    ?=

.PHONY: install run test test-slow reproduce report ui server clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv .venv
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet $(TORCH)
	$(PY) -m pip install --quiet -e '.[test,cluster]'
	touch $(STAMP)

run: $(STAMP)
	$(PY) -m dvlprob data=$(DATA) $(ARGS)

# The suite in two tiers (pyproject's `slow` marker): `make test` is the 4-minute loop, `make
# test-slow` the tests that cost more than ~8 s each; CI runs both (.ci/run).
test: $(STAMP)
	$(PY) -m pytest -q -m "not slow" $(ARGS)

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow $(ARGS)

# The paper's sweep (conf/experiment/paper.yaml) as a Hydra multirun on A-KIT, then its report.
reproduce: $(STAMP)
	$(PY) -m dvlprob +experiment=paper data.root=$(DVLPROB_DATA) $(ARGS)

report: $(STAMP)
	$(PY) -m dvlprob report --experiment $(or $(EXPERIMENT),paper) $(if $(URI),--uri $(URI))

ui: $(STAMP)
	@$(PY) -c 'from dvlprob.config import TrackingConfig; from dvlprob.tracking import ui_addresses; \
	print("\n".join(f"runs of {n}: {a}" for n, a in ui_addresses(TrackingConfig(), "http://127.0.0.1:5000").items()))'
	.venv/bin/mlflow ui --backend-store-uri sqlite:///runs/mlflow.db --default-artifact-root runs/mlartifacts --host 127.0.0.1 --port 5000

# The shared store for sweeps on many processes or machines: jobs log with tracking.uri=http://127.0.0.1:$(PORT)
# and send artifacts through it (--artifacts-destination), so they need no shared filesystem for them.
PORT    ?= 5000
# MLFLOW_SERVER_ENABLE_JOB_EXECUTION=false: no GenAI job runner (eight worker processes tracking does not use).
server: $(STAMP)
	MLFLOW_SERVER_ENABLE_JOB_EXECUTION=false .venv/bin/mlflow server --backend-store-uri sqlite:///runs/mlflow.db --artifacts-destination runs/mlartifacts \
		--host 127.0.0.1 --port $(PORT)

clean:
	rm -rf runs/outputs runs/multirun runs/sim
