# RoomRecon for Blender: set-up, demo, tests and the extension package.
# `make demo` and `make test` build everything they need on a fresh machine.

PYTHON_SYSTEM ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SYSTEM_LIBS_STAMP := $(VENV)/.system-libs

BPY_ONLY := .cache/bpy-only
BPY_ONLY_STAMP := $(BPY_ONLY)/.installed
EXTENSION_PLATFORMS ?= linux-x64 windows-x64 macos-arm64 macos-x64

.PHONY: venv system-libs demo test extension extension-linux bpy-only clean gltf-validator

venv: $(STAMP) $(SYSTEM_LIBS_STAMP)

$(STAMP): requirements.txt
	@$(PYTHON_SYSTEM) -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null || \
		{ echo "ERROR: $(PYTHON_SYSTEM) is not Python 3.11, which the bpy 5.0.1 wheels need:"; \
		  echo "       install python3.11 or run make PYTHON_SYSTEM=/path/to/python3.11"; exit 1; }
	$(PYTHON_SYSTEM) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	touch $(STAMP)

# open3d needs libusb-1.0 from the system. Install it as root, otherwise say what is missing.
$(SYSTEM_LIBS_STAMP): $(STAMP)
	@if { ldconfig -p 2>/dev/null || /sbin/ldconfig -p; } | grep -q 'libusb-1.0.so.0'; then \
		echo "libusb-1.0 is present"; \
	elif [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null; then \
		echo "Installing libusb-1.0-0 for open3d"; \
		(apt-get install -y -qq libusb-1.0-0 >/dev/null 2>&1 || \
		 (apt-get update -qq >/dev/null && apt-get install -y -qq libusb-1.0-0 >/dev/null)) || \
		{ echo "ERROR: could not install libusb-1.0-0 with apt-get; install it by hand (open3d needs it)."; exit 1; }; \
	else \
		echo "ERROR: open3d needs the system library libusb-1.0."; \
		echo "       Install it as root: apt-get install libusb-1.0-0  (Debian/Ubuntu)"; \
		exit 1; \
	fi
	touch $(SYSTEM_LIBS_STAMP)

SAMPLE_SCAN := .cache/sample-room
RECAPTURED := .cache/sample-room-recaptured

# The sample room is simulated once (deterministic by seed) and cached in .cache/, and so
# are the photos a user would take along its capture plan (the plan comes from a first run
# that stops after planning).
demo: venv
	@test -f $(SAMPLE_SCAN)/scan.json || $(PY) batch/simulate.py generate --room sample --seed 0 --out $(SAMPLE_SCAN) --overwrite
	@test -f $(RECAPTURED)/scan.json || { \
		$(PY) batch/run.py --scan $(SAMPLE_SCAN) --out .cache/sample-room-plan --stop-after capture_plan && \
		$(PY) batch/simulate.py recapture --scan $(SAMPLE_SCAN) --plan .cache/sample-room-plan/capture_plan.json --out $(RECAPTURED) --overwrite; }
	$(PY) batch/run.py --scan $(SAMPLE_SCAN) --recaptured $(RECAPTURED) --out out/demo

gltf-validator:
	sh batch/install_gltf_validator.sh

# A Python that holds only what Blender bundles (`pip install bpy` and nothing else): the
# extension-install test installs the linux-x64 zip into it, as a designer's Blender would.
bpy-only: $(BPY_ONLY_STAMP)

$(BPY_ONLY_STAMP): requirements.txt
	rm -rf $(BPY_ONLY)
	$(PYTHON_SYSTEM) -m venv $(BPY_ONLY)
	$(BPY_ONLY)/bin/python -m pip install --quiet $$(grep '^bpy==' requirements.txt)
	touch $(BPY_ONLY_STAMP)

# The glTF Validator is optional: without node and npm the tests that use it skip.
test: venv bpy-only extension-linux
	@test -d .cache/node/node_modules/gltf-validator || { command -v npm >/dev/null && \
		sh batch/install_gltf_validator.sh >/dev/null 2>&1 || \
		echo "note: no npm, or its registry is unreachable: glTF validation tests will skip"; }
	$(PY) -m pytest -q --durations=15 tests

# One zip per platform that has wheels for every package, with those wheels inside
# (downloaded here, at build time, into .cache/extension/).
extension: venv
	$(PY) batch/build_extension.py --platforms $(EXTENSION_PLATFORMS) --out dist

extension-linux: venv
	$(PY) batch/build_extension.py --platforms linux-x64 --out dist

clean:
	rm -rf dist out .pytest_cache
