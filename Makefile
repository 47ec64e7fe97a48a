# softarm: `make demo` sets up and runs the simulated end-to-end demo; `make test` runs the tests.
SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
PYTHON ?= python3.11
VENV := .venv
# requirements-runtime.txt for the wearable computer (no torch, no test tools).
REQUIREMENTS ?= requirements.txt
VENV_STAMP := $(VENV)/.installed-$(basename $(notdir $(REQUIREMENTS)))
BUILD_STAMP := install/.softarm-built
# What a colcon rebuild depends on. Python sources are not listed: the build
# links them (--symlink-install), so an edit needs no rebuild.
BUILD_INPUTS := $(shell find src -name package.xml -o -name setup.py -o -name setup.cfg \
	-o -name CMakeLists.txt -o -name '*.msg' -o -name '*.srv' -o -path '*/config/*' \
	-o -path '*/launch/*' -o -path '*/resource/*' 2>/dev/null)
ENV := source env.sh &&
# Tests, the demo and benchmarks never leave this machine, whatever the user's shell says.
LOCAL := export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST &&
# Any Python 3 runs the documentation tools: the venv's if there is one.
PYTHON_ANY := $(if $(wildcard $(VENV)/bin/python),$(VENV)/bin/python,python3)

.PHONY: setup setup-runtime build demo test lint format reference bench clean

setup: $(BUILD_STAMP)

# The wearable computer: nodes, controller and recording, without torch.
setup-runtime:
	$(MAKE) setup REQUIREMENTS=requirements-runtime.txt

$(VENV_STAMP): $(REQUIREMENTS) tools/fix_ros_exports.py
	@test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --disable-pip-version-check -r $(REQUIREMENTS)
	$(VENV)/bin/python tools/fix_ros_exports.py
	@touch $@

$(BUILD_STAMP): $(VENV_STAMP) $(BUILD_INPUTS)
	@# A node executable is a plain script that colcon links into lib/<package>; it will
	@# not replace the console-script wrapper a build before that change wrote there.
	for script in src/*/scripts/*; do \
	  package=$${script#src/}; package=$${package%%/*}; \
	  installed=install/$$package/lib/$$package/$${script##*/}; \
	  [ -L "$$installed" ] || rm -f "$$installed"; \
	done
	source $(VENV)/bin/activate && \
	  CMAKE_PREFIX_PATH=$$VIRTUAL_ENV AMENT_PREFIX_PATH=$$VIRTUAL_ENV \
	  colcon --log-base log build --symlink-install --event-handlers console_cohesion- \
	  --cmake-args -DPython3_EXECUTABLE=$$VIRTUAL_ENV/bin/python -DBUILD_TESTING=OFF
	@touch $@

build: $(BUILD_STAMP)

# The simulated end-to-end demo: campaign, dataset, training, tracking, report (out/demo/).
demo: setup
	$(ENV) $(LOCAL) export ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-61} && softarm_demo $(DEMO_ARGS)

test: setup
	$(ENV) ruff check . && ruff format --check .
	$(ENV) $(LOCAL) python -m pytest

lint:
	$(ENV) ruff check . && ruff format --check .

format:
	$(ENV) ruff format . && ruff check --fix .

# The parameter reference, generated from the declare(...) calls in src/ (no ROS needed).
reference:
	$(PYTHON_ANY) tools/param_reference.py

bench: setup
	$(ENV) $(LOCAL) for b in bench/bench_*.py; do echo "== $$b"; python $$b; done

clean:
	rm -rf build install log
