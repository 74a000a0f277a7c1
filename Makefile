# The two commands a newcomer needs:  make demo  (run on a sample part)  and  make test.
# Both create .venv and install o3dgrasp into it on first use.

PYTHON ?= $(shell for p in python3.13 python3.12 python3.11 python3; do \
	$$p -c 'import sys; sys.exit(sys.version_info < (3, 11))' >/dev/null 2>&1 && { echo $$p; break; }; done)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# Our own runs never send Rerun usage data (the SDK's viewer/CLI honour CI) and never
# touch the user's global Rerun settings.
export CI ?= 1

.PHONY: demo test bench samples lint clean

$(STAMP): pyproject.toml
	@test -n "$(PYTHON)" || { echo "o3dgrasp needs Python 3.11 or newer (python3 --version)"; exit 1; }
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV) || { \
		echo "could not create $(VENV): on Debian/Ubuntu install python3-venv (sudo apt-get install python3-venv)"; \
		rm -rf $(VENV); exit 1; }
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $@

demo: $(STAMP)
	@mkdir -p out
	$(BIN)/o3dgrasp grasp samples/parts/plate_holes.stl \
		--gripper samples/grippers/pad_small.toml --gripper samples/grippers/pad_large.toml \
		--out out/grasps.json --rrd out/plate_holes.rrd

# One worker per core; --dist loadfile keeps each test file (and its module fixtures) on
# one worker.  A serial run, for a debugger or a plain traceback: .venv/bin/python -m pytest -n 0
test: $(STAMP)
	$(BIN)/python -m pytest -q -n auto --dist loadfile

bench: $(STAMP)
	$(BIN)/python tools/bench.py

samples: $(STAMP)
	$(BIN)/python tools/make_samples.py
	$(BIN)/python tools/make_step_samples.py
	$(BIN)/python tools/make_measurements.py

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf out .pytest_cache
