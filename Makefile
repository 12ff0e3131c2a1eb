# Two commands: `make demo` (the main job) and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test bench clean-venv

$(STAMP): setup.py constraints.txt scripts/install-debian-deps.sh
	sh scripts/install-debian-deps.sh
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q -c constraints.txt -e '.[ros,demo,dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/pairgs demo

# pytest exits 5 when it collects nothing: that is "no tests", not a failure of the suite.
test: $(STAMP)
	$(VENV)/bin/python -m pytest -q tests; rc=$$?; [ $$rc -eq 5 ] && echo "no tests collected" && rc=0; exit $$rc

bench: $(STAMP)
	$(VENV)/bin/python -m pairgs_ros.bench all

clean-venv:
	rm -rf $(VENV)
