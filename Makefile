# Controller-synthesis toolchain. `make synth` builds every design in
# designs/; `make test` runs the test suite. Both set everything up on a
# fresh machine (Python 3.11, gcc, pip; apt as root for the cross compiler):
# .venv holds exactly requirements.lock (`make lock` refreshes it).

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DESIGNS := $(wildcard designs/*.toml)
# designs built in parallel by `make synth` (one process each)
JOBS   ?= $(shell nproc 2>/dev/null || echo 1)

.PHONY: all setup lock cross synth test bench docs golden perturb foreign foreign-tune tune fuzz misra fil campaign clean

all: synth

# The environment is exactly requirements.lock (every package, its version and its files'
# sha256; pip, setuptools and wheel included): the venv is made anew from it whenever the lock
# or pyproject.toml changes; pip is first brought to the lock's own pin (an unpinned
# `pip install --upgrade pip` would be whatever pip is newest that day), then everything else
# with --require-hashes --no-deps (nothing resolved here), then this project, editable, built
# by the lock's setuptools (--no-build-isolation: no unpinned build environment either).
LOCK := requirements.lock
$(STAMP): $(LOCK) pyproject.toml
	$(PYTHON) -m venv --clear $(VENV)
	awk '/^pip==/{p=1} p{print} p && !/\\$$/{exit}' $(LOCK) > $(VENV)/pip.lock
	$(PY) -m pip install --quiet --require-hashes --no-deps -r $(VENV)/pip.lock
	$(PY) -m pip install --quiet --require-hashes --no-deps -r $(LOCK)
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	$(PY) -m pip check
	touch $@

# Refresh requirements.lock to what pip resolves today from pyproject.toml's ranges (with the
# test extra) and requirements-build.in, for Python 3.11, with the hashes of every file of each
# pinned version (so the same lock installs on x86_64 and aarch64). pip-tools runs from a
# throwaway venv: it is no part of the locked environment. LOCK_UPGRADE= (empty) keeps the
# current pins where the ranges still allow them (after an edit of pyproject.toml).
LOCK_UPGRADE ?= --upgrade
lock:
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' || \
	  { echo "make lock resolves for the running Python: use Python 3.11 (PYTHON=python3.11)"; exit 1; }
	@tmp=$$(mktemp -d) && trap 'rm -rf "$$tmp"' EXIT && \
	  $(PYTHON) -m venv "$$tmp" && "$$tmp/bin/pip" install --quiet pip-tools && \
	  "$$tmp/bin/pip-compile" --quiet $(LOCK_UPGRADE) --generate-hashes --allow-unsafe --strip-extras \
	    --extra test --no-emit-index-url --no-emit-find-links --no-emit-trusted-host \
	    -o $(LOCK) pyproject.toml requirements-build.in
	@echo "$(LOCK) refreshed: review the diff (git diff $(LOCK)); then make test, and make golden if figures move"

# Debian's arm-none-eabi-gcc + newlib for the Cortex-M4F build, and QEMU
# for the firmware boot test. Installed when missing and running as root;
# otherwise say exactly what to install and carry on (codegen then skips
# the target build, the boot test is skipped; both loudly).
CROSS_PKGS := gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm
cross:
	@if command -v arm-none-eabi-gcc >/dev/null 2>&1 && command -v qemu-system-arm >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then \
	  echo "installing $(CROSS_PKGS) (apt)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	    $(CROSS_PKGS) >/dev/null; \
	else \
	  echo "*** WARNING: arm-none-eabi-gcc or qemu-system-arm not found and not root:"; \
	  echo "*** the Cortex-M4F build and/or the firmware boot test are SKIPPED."; \
	  echo "*** Install them with: sudo apt-get install $(CROSS_PKGS)"; \
	fi

setup: $(STAMP) cross

# every design, full length; a design whose verification fails is not
# installed and makes this target fail
synth: setup
	$(PY) -m verify.driver.pipeline --jobs $(JOBS) --command "make synth" $(DESIGNS)

# firmware in the loop over each robot design's whole duration: the image from its reset
# vector in the emulated TM4C1294 against the simulated plant (make synth runs the first 0.5 s)
fil: setup
	$(PY) -m verify.driver.full_fil $(DESIGNS)

# every design's full robustness campaign (verify.campaigns.campaign: [campaign] runs, 1375 drawn plants each) on a
# local Dask cluster of this machine's cores, or SCHEDULER=tcp://host:8786; reports in build/campaigns/;
# RUNS=64 for a quick look (the report then says the statement needs more runs)
SCHEDULER ?=
RUNS ?=
campaign: setup
	$(PY) -m verify.driver.full_campaign $(if $(SCHEDULER),--scheduler $(SCHEDULER)) $(if $(RUNS),--runs $(RUNS)) $(DESIGNS)

# regenerate the golden figures (designs/golden/*.json) from fresh builds, full length and the
# end-to-end test's window, then measure each figure's spread under the perturbations that stand
# for another machine (verify.campaigns.perturb --record: its tolerance follows from it); review the diff
golden: setup
	$(PY) -m verify.driver.pipeline --jobs $(JOBS) --update-golden --command "make golden" --out build $(DESIGNS)
	$(PY) -m verify.driver.pipeline --jobs $(JOBS) --update-golden --duration 0.5 --command "make golden" --out build/short $(DESIGNS)
	$(PY) -m verify.campaigns.perturb --record --jobs $(JOBS) $(DESIGNS)
	$(PY) -m verify.campaigns.perturb --record --jobs $(JOBS) --duration 0.5 $(DESIGNS)

# every design built full length as another machine would build it (solver tolerances x100 and /100,
# inputs moved by ulps, BLAS on 1 and 4 threads): every gate and golden must pass (make test runs
# the same on the end-to-end window, tests/test_perturbation.py); the table: each figure's spread
# every robot law family on four robots of example-robot-data, default options (build/foreign/table.md)
foreign: setup
	$(PY) -m verify.sweeps.foreign_sweep --out build/foreign

# the same 24 cases, each tuned against the gates (synth-build --tune, a [tune] budget of three minutes a case)
foreign-tune: setup
	$(PY) -m verify.sweeps.foreign_sweep --tune --out build/foreign-tune

# search the free options of designs against the board's gates (verify.driver.tune; each design's [tune] table):
# make tune TUNE=designs/x.toml; writes build/tune/<design>/tuned.toml and the report's table of candidates
TUNE ?= $(DESIGNS)
tune: setup
	$(PY) -m verify.driver.pipeline --tune --out build/tune $(TUNE)

perturb: setup
	$(PY) -m verify.campaigns.perturb --jobs $(JOBS) --table $(DESIGNS)

# every design's generated step under libFuzzer (clang, installed when missing and root),
# FUZZ_SECONDS each; without clang the seeded sanitizer attack, longer than in make test
FUZZ_SECONDS ?= 60
fuzz: setup
	@if ! command -v clang >/dev/null 2>&1 && [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then \
	  echo "installing clang (apt)"; apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq clang >/dev/null; fi
	$(PY) -m verify.attack --seconds $(FUZZ_SECONDS) $(DESIGNS)

# cppcheck's MISRA C:2012 addon over every design's C and firmware (build/misra.md);
# fails on an error-severity finding in our templates
misra: setup
	@if ! command -v cppcheck >/dev/null 2>&1 && [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then \
	  echo "installing cppcheck (apt)"; apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq cppcheck >/dev/null; fi
	$(PY) -m verify.sweeps.misra $(DESIGNS)

# docs/OPTIONS.md from the option schemas, docs/REFUSED_INPUTS.md from the refusal catalogue
docs: setup
	$(PY) -m verify.driver.options_doc
	$(PY) -m verify.driver.refusals

test: setup
	$(PY) -m pytest -q -n auto --dist worksteal

bench: setup
	$(PY) -m verify.sweeps.bench

clean:
	rm -rf build
