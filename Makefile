# layoutd: build, test and run targets. `make test` is the one command a new
# machine needs: it installs the missing system packages itself.
SHELL := /bin/bash
CARGO ?= cargo
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
DATA ?= ../shared/data/lidar-camera-dataset
OUT ?= out

.PHONY: all deps build test fmt-check clippy unit bench eval soak demo install clean

all: build

# v4l's bindgen needs libclang; a C compiler builds the clients' layout check.
deps:
	@if ! ls /usr/lib/llvm-*/lib/libclang.so* >/dev/null 2>&1 && ! ls /usr/lib/*/libclang*.so* >/dev/null 2>&1; then \
		echo "installing libclang-dev (needed by v4l's bindgen)"; \
		$(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq libclang-dev; \
	fi
	@command -v cc >/dev/null || { $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq gcc; }

build: deps
	$(CARGO) build --workspace --all-targets

fmt-check:
	$(CARGO) fmt --all -- --check

clippy: deps
	$(CARGO) clippy --workspace --all-targets -- -D warnings

unit: deps
	$(CARGO) test --workspace --no-fail-fast

# Everything CI runs: formatting, lints with warnings denied, every test.
test: deps fmt-check clippy unit

# Criterion benches (long; figures go in the README).
bench: deps
	$(CARGO) bench --workspace

clean:
	$(CARGO) clean
