# Two entry points: `make demo` (the main job) and `make test`. Both build the venv on their own.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# gymnasium 1.2 (pyproject's floor; the venv has the newest) beside the venv, for `make test-gym12`
GYM12     := 1.2.3
GYM12_DIR := .gym12

.PHONY: demo test test-full test-gym12 bench clean

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (Python 3.11 is required)"; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first, pinned: on this machine kind the CPU wheel lies on disk; anything else downloads CUDA.
	$(PY) -m pip install --quiet torch==2.13.0
	# every extra (learn, bayes, ray, sb3, and the examples' RLlib and TorchRL) and torch==2.13.0 again so that pip keeps it (stable-baselines3 asks for torch too)
	$(PY) -m pip install --quiet -e '.[all,examples,test]' torch==2.13.0
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/plumetrace demo

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(PY) -m pytest -q -n 2 -m "not slow"

test-full: $(STAMP)
	$(PY) -m pytest -q -n 2

$(GYM12_DIR)/gymnasium-$(GYM12).dist-info: | $(STAMP)
	rm -rf $(GYM12_DIR)
	$(PY) -m pip install --quiet --no-deps --target $(GYM12_DIR) gymnasium==$(GYM12)

# the env tests (check_env, the PettingZoo API tests) against gymnasium 1.2, which PYTHONPATH puts first
test-gym12: $(GYM12_DIR)/gymnasium-$(GYM12).dist-info
	PYTHONPATH=$(GYM12_DIR) PLUMETRACE_GYMNASIUM=1.2 $(PY) -m pytest -q -n 2 -m "not slow" \
		tests/envs tests/test_packaging.py::test_gymnasium_is_the_version_asked_for

clean:
	rm -rf $(VENV) $(GYM12_DIR) runs out
