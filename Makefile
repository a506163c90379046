# make demo: set up what is missing, then run the main job on the embedded defaults.
# make test: set up what is missing, then run the test suite.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= out/demo

.PHONY: setup netfilter demo test test-guides lint bench clean

setup: $(STAMP) netfilter

# The two-host tests inject link faults with nftables (or iptables) and tc, the watch's
# test runs it in tmux; as root,
# install what is missing from Debian's packages (a user without root gets a clear
# error from `vabh bench --topology two-hosts` instead).
netfilter:
	@if ! command -v nft >/dev/null || ! command -v tc >/dev/null || ! command -v tmux >/dev/null; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	      nftables iptables iproute2 tmux >/dev/null; \
	  else echo "note: nftables/iproute2/tmux missing and not root: two-host and tmux tests will skip"; fi; \
	fi
	@# the microcontroller exports' test cross-compiles and runs them on Cortex-M under QEMU
	@if ! command -v arm-none-eabi-gcc >/dev/null || ! command -v qemu-system-arm >/dev/null \
	    || ! [ -d /usr/lib/arm-none-eabi/newlib ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
	      gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm >/dev/null; \
	  else echo "note: arm-none-eabi-gcc/newlib/qemu-system-arm missing and not root: the Cortex-M tests will skip"; fi; \
	fi

MSGS := $(wildcard msg_defs/vabh_msgs/msg/*.msg) msg_defs/vabh_msgs/CMakeLists.txt

RT_SRC := $(wildcard vabh_core/rt/*.c vabh_core/rt/*.h)

$(STAMP): requirements.txt pyproject.toml $(MSGS) $(RT_SRC) tools/build_msgs.sh
	@command -v cc >/dev/null || command -v gcc >/dev/null || { echo "vabh: a C compiler (cc or gcc) is needed to build the hard loop (vabh_core/rt); on Debian: apt-get install gcc" >&2; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip==24.3.1
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps -e .
	tools/build_msgs.sh $(VENV)
	touch $(STAMP)

# The design at the hard loop's own delay (one sample), then the hard loop over ROS
# measured against its prediction at that same delay: the two tables agree.
DEMO_PARAMS := params/nominal.yaml
demo: setup
	@set -e; fs=$$($(PY) -c "from vabh_core import params; print(params.load('$(DEMO_PARAMS)').sample_rate_hz)"); \
	  run=$(OUT)/bench-$$(date +%Y%m%d-%H%M%S); \
	  echo "== 1. vabh design at the hard loop's delay: one sample at $$fs Hz =="; \
	  $(VENV)/bin/vabh design --params $(DEMO_PARAMS) --delay-s $$($(PY) -c "print(1 / $$fs)") --out $(OUT)/design; \
	  echo "== 2. vabh bench --loop rt: the hard loop over ROS, one sample of delay, measured =="; \
	  $(VENV)/bin/vabh bench --loop rt --params $(DEMO_PARAMS) --out $$run; \
	  echo "demo: done. The design's figures: $(OUT)/design; the run's report: $$run/analysis/report.md, its figures beside it, its bag: $$run/bag"

# pytest-xdist workers (0: one process). Each speaks DDS on its own ROS domain
# (tests/conftest.py); the two-host tests, which share the namespace's interfaces, stay
# on one worker. One BLAS thread each (tests/conftest.py), one worker more than cores:
# with two, the CPU counted to the tests filled 74 % of two cores (the rest mostly tests
# waiting on discovery, a service, a process's start); three took 4-11 % less time.
TEST_WORKERS ?= $(shell echo $$(( $$(nproc) + 1 )))
# more pytest options, e.g. PYTEST_ARGS=--durations=0 for every test's time
PYTEST_ARGS ?=

# The numerical core once more under another CPU's BLAS kernel (OpenBLAS picks one per
# CPU): a tolerance that only this machine's kernel meets fails here too.
SECOND_KERNEL ?= Prescott
# (the eigensolver, the shipped bag, the feedback equivalence, estimation, the C loop,
# the modal identification, the live monitor)
KERNEL_TESTS  := tests/vabh_core/model/test_fem.py tests/vabh_core/records/test_bags.py \
  tests/vabh_core/model/test_formulation.py tests/vabh_core/signals/test_estimation.py \
  tests/vabh_core/rt/test_hardloop.py tests/vabh_core/rt/test_hardloop_arithmetic.py \
  tests/vabh_core/workflows/test_monitor.py \
  tests/vabh_core/signals/test_identify.py::test_lscf_and_lsfd_are_exact_on_a_model_of_their_class \
  tests/vabh_core/signals/test_identify.py::test_sdypy_ema_lscf_agrees_with_our_poles

PYTEST := tools/in_netns.sh $(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadgroup --durations=25

# The suite, less the guides tier: the docs' commands of minutes run as written
# (pytest -m guides, docs/dev/testing.md), each held here by a test of the same
# lines on a short run.
test: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy
	$(PYTEST) -m "not guides" $(PYTEST_ARGS) tests
	OPENBLAS_CORETYPE=$(SECOND_KERNEL) $(PY) -m pytest -q -p no:cacheprovider -n $(TEST_WORKERS) $(KERNEL_TESTS)

# The guides tier alone: before a release, or after a change to a page of docs/.
test-guides: setup
	$(PYTEST) -m guides $(PYTEST_ARGS) tests

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

bench: setup
	$(PY) bench/design.py

clean:
	rm -rf $(VENV) out
