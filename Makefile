# layoutd: build, test and run targets. `make test` is the one command a new
# machine needs: it installs the missing system packages itself.
SHELL := /bin/bash
CARGO ?= cargo
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
DATA ?= ../shared/data/lidar-camera-dataset
OUT ?= out

.PHONY: all deps build client test fmt-check clippy unit bench eval sweep demo soak install install-client clean

all: build

# System packages the build needs (libclang for v4l's bindgen, a C compiler);
# scripts/deps.sh checks what bindgen actually loads and says what it installs.
deps:
	@scripts/deps.sh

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

# Criterion benches (long; figures go in docs/results.md).
bench: deps
	$(CARGO) bench --workspace

# The paper's three scenes through `layoutctl run` and `layoutctl eval`.
eval: deps
	$(CARGO) build --release -p layoutctl --bin layoutctl
	@for s in noncluttered-scene cluttered-scene long-corridor; do \
		echo "== $$s"; \
		target/release/layoutctl run --quiet --dataset $(DATA)/$$s --out $(OUT)/$$s || exit 1; \
		target/release/layoutctl eval --dataset $(DATA)/$$s --out $(OUT)/$$s || true; \
	done

# The alignment sweep (docs/design.md §9.4): N random worlds and mounts (seeded by SEED)
# through the offline engine, scored against the simulator's truth; prints one
# table and writes per-draw rows and scenario files to $(OUT)/sweep. Full
# 1920x1080 images, 100 keyframes a draw: about 30 s of one core per draw.
N ?= 100
SEED ?= 1
sweep:
	$(CARGO) run --release -p layoutd-sim --example sweep -- --n $(N) --seed $(SEED) --out $(OUT)/sweep

# Simulator -> replay-driver -> layoutd -> layoutctl echo, then the offline
# outputs and the errors against the truth. DATA=dir plays a dataset instead.
demo: deps
	scripts/demo.sh

# Simulated driving on a closed loop through layoutd at 5 keyframes/s, faster
# than real time: RSS and dropped keyframes (SOAK_SECONDS of simulated
# driving, default 3600; SOAK_RATE, SOAK_WARMUP_S, OUT; see scripts/soak.sh).
soak: deps
	scripts/soak.sh

# The client library for C and C++ (and Rust): liblayoutd_client.so and .a
# (release), headers clients/c/layoutd_client.h and layoutd_ipc.h. It needs
# no libclang (no v4l), hence no deps.
client:
	$(CARGO) build --release -p layoutd-client

# Installs binaries, units, config and snippets on a robot (as root), and
# the client library with its headers and pkg-config file. The live view
# (layoutd-viz) is built on its own: built with the other binaries, Cargo
# would unify its foxglove websocket feature (tokio) into their dependencies.
PREFIX ?= /usr
LIBDIR ?= $(PREFIX)/lib
INCLUDEDIR ?= $(PREFIX)/include
VERSION := $(shell sed -n 's/^version = "\(.*\)"$$/\1/p' Cargo.toml | head -n1)
install: install-client
	$(CARGO) build --release -p layoutd -p layoutctl -p layoutd-drivers -p layoutd-rplidar-emulator --bins
	install -Dm755 target/release/layoutd target/release/layoutctl target/release/rplidar-driver target/release/camera-driver target/release/replay-driver target/release/rplidar-emulator -t $(DESTDIR)$(PREFIX)/bin
	$(CARGO) build --release -p layoutd-viz --bin layoutd-viz
	install -Dm755 target/release/layoutd-viz -t $(DESTDIR)$(PREFIX)/bin
	install -Dm644 systemd/layoutd.target systemd/layoutd.service systemd/layoutd-rplidar.service systemd/layoutd-camera.service systemd/layoutd-viz.service -t $(DESTDIR)/lib/systemd/system
	install -Dm644 systemd/layoutd.sysusers.conf $(DESTDIR)/usr/lib/sysusers.d/layoutd.conf
	install -Dm644 systemd/layoutd.tmpfiles.conf $(DESTDIR)/usr/lib/tmpfiles.d/layoutd.conf
	install -Dm644 config/layoutd.toml $(DESTDIR)/etc/layoutd/layoutd.toml
	install -Dm644 config/iceoryx2.toml $(DESTDIR)/etc/layoutd/iceoryx2.toml

# The client library alone: `pkg-config --cflags --libs layoutd-client`
# (PKG_CONFIG_PATH=$(PREFIX)/lib/pkgconfig for a PREFIX pkg-config does not search).
install-client: client
	install -Dm755 target/release/liblayoutd_client.so -t $(DESTDIR)$(LIBDIR)
	install -Dm644 target/release/liblayoutd_client.a -t $(DESTDIR)$(LIBDIR)
	install -Dm644 clients/c/layoutd_client.h clients/c/layoutd_ipc.h -t $(DESTDIR)$(INCLUDEDIR)/layoutd
	install -d $(DESTDIR)$(LIBDIR)/pkgconfig
	sed -e 's|@PREFIX@|$(PREFIX)|' -e 's|@LIBDIR@|$(LIBDIR)|' -e 's|@INCLUDEDIR@|$(INCLUDEDIR)|' \
		-e 's|@VERSION@|$(VERSION)|' clients/c/layoutd-client.pc.in > $(DESTDIR)$(LIBDIR)/pkgconfig/layoutd-client.pc

clean:
	$(CARGO) clean
