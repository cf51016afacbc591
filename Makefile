# Every target creates .venv itself; nothing else needs installing by hand.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# The tests use the real rerun-sdk (the optional extra `rerun`, about 190 MB); demo goes without.
RERUN_STAMP := $(VENV)/.installed-rerun

.PHONY: demo test bench lint reproduce clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

$(RERUN_STAMP): pyproject.toml $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,rerun]'
	touch $(RERUN_STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/swarm-guidance fly scenarios/thesis/2d-run1.toml --out runs/demo --compare --quiet
	@echo "figures: runs/demo/flown/figures, runs/demo/kinematic/figures; comparison: runs/demo/COMPARE.md"

test: $(RERUN_STAMP)
	bash .ci/ensure-chromium.sh
	$(BIN)/python -m pytest -q -n auto --hypothesis-profile=make-test tests

lint: $(STAMP)
	$(BIN)/ruff check swarm_guidance flight_sim mission tests
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python -m bench

reproduce: $(STAMP)
	$(BIN)/swarm-guidance reproduce --out runs/reproduce

# The README's picture of the operator's view: a 6-aircraft fly --view in headless Chromium.
.PHONY: view-image
view-image: $(STAMP)
	bash .ci/ensure-chromium.sh
	$(BIN)/python -m tests.integration.view.screenshot docs/images/view.png

# Not part of `make test`: builds docker/Dockerfile with buildah on a Debian base made with
# debootstrap and flies compose's demo in the image for a bounded time (root; docker/check.sh).
.PHONY: docker-check
docker-check:
	bash docker/check.sh

clean:
	rm -rf runs build *.egg-info
