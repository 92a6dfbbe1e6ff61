# The README's commands. Each target creates .venv/ with facesdk built in release mode
# when it is missing or out of date, so a fresh clone needs nothing installed by hand.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.facesdk-built
RUST_SOURCES := Cargo.toml $(wildcard Cargo.lock) $(shell find crates -name '*.rs' -o -name Cargo.toml)
OUT ?= out/demo

NODE_STAMP := node_modules/.facesdk-installed
CHROMIUM := /usr/bin/chromium
SUDO = $(if $(filter 0,$(shell id -u)),,sudo)

.PHONY: install demo test test-slow fuzz lint rust-test bench clean

install: $(STAMP) $(NODE_STAMP)

# The Khronos glTF-Validator, and three.js with playwright-core for the renders of
# tools/render_gltf.mjs, used by the tests (versions pinned in package-lock.json); then
# the viewer's copy of three.js in the package (tools/vendor_three.py).
$(NODE_STAMP): package.json package-lock.json | $(CHROMIUM)
	npm ci --no-audit --no-fund --loglevel=error
	$(PYTHON) tools/vendor_three.py
	touch $(NODE_STAMP)

# Debian's Chromium, which playwright-core drives headless (it never downloads a browser).
# Installed only when missing (apt-get, as root or with sudo).
$(CHROMIUM):
	@command -v apt-get >/dev/null || { echo "no apt-get: install Chromium at $(CHROMIUM)" >&2; exit 1; }
	$(SUDO) apt-get update -qq
	$(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet "maturin>=1.7,<2"

# maturin installs the package and its runtime and dev dependencies into the venv.
$(STAMP): $(PY) pyproject.toml $(RUST_SOURCES)
	$(VENV)/bin/maturin develop --release --extras dev --quiet
	touch $(STAMP)

## The whole job on the built-in sample subject: photos, marks, reconstruction, texture, face.glb.
demo: $(STAMP)
	$(VENV)/bin/facesdk demo -o $(OUT)

## Every check CI runs: Rust tests, clippy, rustfmt, ruff, mypy, stubtest and pytest.
test: $(STAMP) $(NODE_STAMP) rust-test lint
	$(PY) -m pytest -q

rust-test:
	cargo fmt --all --check
	cargo clippy --workspace --all-targets --quiet -- -D warnings
	cargo test --workspace --quiet

lint: $(STAMP)
	$(VENV)/bin/ruff check python tests benches examples
	$(VENV)/bin/ruff format --check python tests benches examples
	$(VENV)/bin/mypy
	$(VENV)/bin/python -m mypy.stubtest facesdk._core

## Accuracy sweeps over many synthetic subjects.
test-slow: $(STAMP) $(NODE_STAMP)
	$(PY) -m pytest -q -m slow

## The property-based contract tests with fresh random examples, ten times as many.
fuzz: $(STAMP)
	FACESDK_FUZZ=1 $(PY) -m pytest -q tests/test_contract.py tests/test_cli_contract.py

## Side-by-side benchmarks (ours vs a peer in one process), printing ratios; then criterion.
bench: $(STAMP)
	$(PY) -m pytest -q -m bench benches -s
	cargo bench -p facesdk-rig

clean:
	rm -rf $(VENV) target out node_modules python/facesdk/web/static/vendor
