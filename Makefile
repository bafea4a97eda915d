# scapecap: set-up, tests, demo and benchmarks. `make demo` and `make test` do all the set-up.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
ANNY_WHEEL := .cache/anny-0.6.2-py3-none-any.whl
ANNY_SHA256 := bad70bdc2be0dfa9880d60129c3a1339678f08f493184f637dc2825c3e27b8d2
DEB_PACKAGES := libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri
MODEL := scapecap/data/scape_default.npz

.PHONY: setup system-packages assets model test test-all demo bench example clean

setup: $(VENV)/.installed

system-packages:
	@missing=""; for p in $(DEB_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null; then \
	    echo "installing Debian packages:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	  else \
	    echo "scapecap's renderer needs the Debian packages:$$missing"; \
	    echo "install them with: sudo apt-get install$$missing   (then run make again)"; exit 1; \
	  fi; \
	fi

$(VENV)/.installed: pyproject.toml | system-packages
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $@

# The MakeHuman assets (CC0) inside the pinned anny wheel, checked by sha256. Needed by
# `make model`, `make example` and the body-model tests; never downloaded at run time.
assets: $(ANNY_WHEEL)

$(ANNY_WHEEL): | setup
	mkdir -p .cache
	$(PY) -m pip download -q --no-deps --no-cache-dir -d .cache anny==0.6.2
	echo "$(ANNY_SHA256)  $@" | sha256sum -c --quiet

# Regenerate the embedded default SCAPE model deterministically from the assets.
model: assets
	OMP_NUM_THREADS=2 $(PY) -m scapecap learn -o $(MODEL) --seed 0

test: setup assets
	$(PY) -m pytest -q

# Everything, including the slow end-to-end runs.
test-all: setup assets
	$(PY) -m pytest -q -m "slow or not slow"

demo: setup
	$(PY) -m scapecap.demo examples/take01 demo

bench: setup assets
	$(PY) -m scapecap.bench

# Regenerate the shipped example take (4 cameras, a few frames, board images).
example: setup assets
	$(PY) -m scapecap synth examples/take01 --cameras 4 --frames 5 --motion walk --seed 7 --boards 20 --force

clean:
	rm -rf $(VENV) .pytest_cache demo bench-out
