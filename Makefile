# Two commands: `make demo` (the main job) and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test bench clean-venv

$(STAMP): setup.py constraints.txt scripts/install-debian-deps.sh
	sh scripts/install-debian-deps.sh
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q -c constraints.txt -e '.[ros,demo,preprocess,dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/pairgs demo

# A suite that collects nothing fails (pytest exits 5): tests that silently vanish must not pass.
test: $(STAMP)
	$(VENV)/bin/python -m pytest -q tests

bench: $(STAMP)
	$(VENV)/bin/python -m pairgs_ros.bench all --out bench_out

clean-venv:
	rm -rf $(VENV)
