# Two entry points: `make demo` (the main job) and `make test`. Both build the venv on their own.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test test-full bench clean

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (Python 3.11 is required)"; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first, pinned: on this machine kind the CPU wheel lies on disk; anything else downloads CUDA.
	$(PY) -m pip install --quiet torch==2.13.0
	# every extra (learn, bayes, ray, sb3) and torch==2.13.0 again so that pip keeps it (stable-baselines3 asks for torch too)
	$(PY) -m pip install --quiet -e '.[all,test]' torch==2.13.0
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/plumetrace demo

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(PY) -m pytest -q -n 2 -m "not slow"

test-full: $(STAMP)
	$(PY) -m pytest -q -n 2

clean:
	rm -rf $(VENV) runs out
