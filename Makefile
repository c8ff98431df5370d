# Two entry points, each creating the virtual environment it needs:
#   make demo   run the mother-ship scenario, writing runs/mother_ship/ (log, summary, plots; replaced each time)
#   make test   run the whole test suite
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	$(PY) -m pip install --quiet --no-deps 'MAVProxy>=1.8.70'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/shoal run scenarios/mother_ship.toml --out runs/mother_ship --plots --force

# nftables for tests/test_wire_faults_netns.py (real packet loss between network namespaces):
# installed when missing and running as root; never fails the build (the test then skips, saying why)
NFT_STAMP := $(VENV)/.nftables
$(NFT_STAMP): | $(STAMP)
	@if command -v nft >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq nftables) \
	    || echo "nftables could not be installed: the wire-fault test will skip"; \
	else echo "nftables missing (not root or no apt-get): the wire-fault test will skip"; fi
	@touch $@

test: $(STAMP) $(NFT_STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/bench_batch.py --doc docs/bench_batch.md
	$(PY) benchmarks/bench_jsbsim.py --doc docs/bench_jsbsim.md

clean:
	rm -rf $(VENV) runs .pytest_cache
