# The README's test command: every test, Rust and Python, from a fresh
# clone. `make test` builds the workspace's tests in release mode (several
# are Monte Carlo studies), then installs the Python package into a fresh
# virtual environment with what its tests need and runs them against the
# command-line tool the first step built.

PYTHON ?= python3
VENV := target/py-venv

.PHONY: test test-rust test-python

test: test-rust test-python

test-rust:
	cargo test --workspace --release

# The CLI the tests run against is the one `cargo test` builds (a
# `cargo build -p ctls-radar` would resolve other features and compile the
# crates again); after test-rust there is nothing left to build.
test-python:
	@date +"[make %T] test-python" >&2
	cargo test --workspace --release --no-run
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet "./ctls-py[test]"
	CTLS_RADAR_CLI=$(CURDIR)/target/release/ctls-radar $(VENV)/bin/python -m pytest -q ctls-py/tests
