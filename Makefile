# The README's commands. `make demo` renders the sample jobs; `make test` runs the tests.
# Both install everything first (system packages with apt when run as root, then a venv).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
APT_PACKAGES := libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libosmesa6 python3-venv \
                redis-server postgresql openimageio-tools chromium

.PHONY: setup system demo test bench schema clean serve

setup: $(STAMP)

system:
	@if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  missing=$$(for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	  if [ -n "$$missing" ]; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	  fi; \
	fi

$(STAMP): pyproject.toml
	$(MAKE) system
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[service,farm,test,bench]"
	# pyrender (test peer only) pins networkx 2.2 and PyOpenGL 3.1.0, which break on
	# Python 3.11 and EGL: install it without its pins, with working versions.
	$(BIN)/pip install -q --no-deps "pyrender==0.1.45"
	$(BIN)/pip install -q "freetype-py>=2.3" "imageio>=2.30" "pyglet>=1.5,<2" "six>=1.16"
	touch $(STAMP)

jobs/assets/head.glb: $(STAMP) $(wildcard service/tsuya/demo/*.py)
	$(BIN)/tsuya demo --out jobs/assets

# The demo avatar (VRM) first, with its contact sheet and key map; then the head sample.
demo: jobs/assets/head.glb
	$(BIN)/tsuya render jobs/avatar_turntable.json
	$(BIN)/tsuya assemble jobs/avatar_turntable.json
	$(BIN)/tsuya render jobs/turntable.json

test: jobs/assets/head.glb
	$(BIN)/pytest -q

serve: jobs/assets/head.glb
	$(BIN)/tsuya serve

schema: $(STAMP)
	$(BIN)/tsuya schema --out docs

clean:
	rm -rf jobs/out jobs/assets tests/_failures
