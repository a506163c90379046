# make demo: set up what is missing, then run the main job on the embedded defaults.
# make test: set up what is missing, then run the test suite.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= out/demo

.PHONY: setup demo test lint bench clean

setup: $(STAMP)

MSGS := $(wildcard msg_defs/vabh_msgs/msg/*.msg) msg_defs/vabh_msgs/CMakeLists.txt

$(STAMP): requirements.txt pyproject.toml $(MSGS) tools/build_msgs.sh
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip==24.3.1
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps -e .
	tools/build_msgs.sh $(VENV)
	touch $(STAMP)

demo: setup
	$(VENV)/bin/vabh design --params params/nominal.yaml --out $(OUT)/design
	$(VENV)/bin/vabh bench --params params/nominal.yaml --out $(OUT)/bench-$$(date +%Y%m%d-%H%M%S)

test: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy
	tools/in_netns.sh $(PY) -m pytest -q tests

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

bench: setup
	$(PY) bench/design.py

clean:
	rm -rf $(VENV) out
