# Everything a fresh clone needs: git and Python 3.11.4-3.14. `make repro` and `make test` create .venv.
PYTHON ?= $(shell for p in python3 python3.14 python3.13 python3.12 python3.11; do $$p -c 'import sys; sys.exit(not (3, 11) <= sys.version_info < (3, 15))' 2>/dev/null && { command -v $$p; exit; }; done; echo python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# pyproject.toml's extras to install: `make test EXTRAS=dev,ray` adds the Ray launcher, as CI does.
EXTRAS ?= dev

# The stamp holds the extras it installed: other extras than those reinstall.
ifneq ($(shell cat $(STAMP) 2>/dev/null),$(EXTRAS))
.PHONY: $(STAMP)
endif

.PHONY: install repro test bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[$(EXTRAS)]'
	echo '$(EXTRAS)' > $(STAMP)

# dvc.yaml's commands call `python`: put the venv first on PATH so they run in it.
repro: $(STAMP)
	PATH="$(CURDIR)/$(VENV)/bin:$$PATH" $(VENV)/bin/dvc repro
	@echo ""
	@echo "Done. Results: reports/index.md (report), reports/table1.md, metrics/, reports/figures/"

# The unit suite first (tests not marked `slow`: a few minutes), then the tests marked `slow`
# (tiny pipelines run through DVC and the launchers), each with its own summary and time.
test: $(STAMP)
	$(PY) -m pytest -q -m "not slow"
	$(PY) -m pytest -q -m slow

clean:
	rm -rf $(VENV)
