# Two commands on a fresh machine (Python 3.11 and pip): `make run` and `make test`.
# Both create the local virtual environment .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
SCENARIO ?= scenarios/paper_4x3.yaml

.PHONY: run test show benchmark clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@

run: $(VENV)/.installed
	$(BIN)/tcirl-drake run $(SCENARIO)

test: $(VENV)/.installed
	bash scripts/ensure_chromium.sh
	$(BIN)/python -m pytest -q

show: $(VENV)/.installed
	$(BIN)/tcirl-drake show $(SCENARIO)

benchmark: $(VENV)/.installed
	$(BIN)/python benchmarks/table2.py

clean:
	rm -rf $(VENV) out .pytest_cache
