# Two commands do everything: `make run` and `make test`. Each creates and fills the
# virtual environment .venv first when it is missing or older than pyproject.toml (or
# than the C source of the compiled plant step, which the install builds).
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: run test clean rt-tools

run: $(STAMP)
	$(VENV)/bin/rt-target run

test: $(STAMP)
	$(VENV)/bin/python -m pytest

$(STAMP): pyproject.toml plant_node/_plant_tick.c plant_node/plant_model.h
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# The C witnesses the timing claims are judged against (cyclictest, for --cyclictest and
# --beside) and the load generator of `soak --load`: Debian's packages, not Python's.
rt-tools:
	command -v cyclictest >/dev/null && command -v stress-ng >/dev/null || apt-get install -y rt-tests stress-ng

clean:
	rm -rf $(VENV) *.egg-info build plant_node/*.so
