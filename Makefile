# Two commands a user needs (README): `make demo` and `make test`. Both set everything up first.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup vm-deps demo test test-host test-vm bench fuzz lint clean

setup: $(STAMP)

# pip reuses its wheel cache, so the llama-cpp-python build (~10 min on 2 cores) happens once per machine.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install -e '.[test]'
	touch $@

# Debian packages and the kernel for the SocketCAN VM (needs root and apt; skipped where impossible).
vm-deps:
	@vcan_setup/install-vm-deps.sh || echo "make: VM dependencies unavailable; socketcan tests will be skipped"

demo: setup
	$(VENV)/bin/uncap demo --out out/demo

test: setup vm-deps test-host test-vm

test-host:
	$(PY) -m pytest -m "not socketcan"

# The tests marked socketcan, inside a VM with a real vcan0 (this host's kernel has no CAN).
test-vm:
	@if command -v qemu-system-x86_64 >/dev/null && [ -s vm/vmlinux ]; then \
	  VM_CPUS=$${VM_CPUS:-2} VM_TIMEOUT=$${VM_TIMEOUT:-1500} vcan_setup/run-in-vm.sh $(CURDIR)/$(PY) -m pytest -m socketcan -p no:cacheprovider; rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "no socketcan tests collected"; rc=0; fi; exit $$rc; \
	else echo "SKIPPED socketcan tests: no host vcan0 and no VM runner (see vcan_setup/README.md)"; fi

N ?= 20000
fuzz: setup
	$(PY) -m tests.fuzz.fuzz_decoder --inputs $(N)

bench: setup
	$(VENV)/bin/uncap bench --out out/bench.json

clean:
	rm -rf out .pytest_cache
