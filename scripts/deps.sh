#!/usr/bin/env bash
# make deps: installs the system packages the build needs, and says why.
#
# v4l's bindings are generated at build time by bindgen, which loads libclang
# at run time through clang-sys. clang-sys looks for `libclang.so`,
# `libclang-*.so`, `libclang.so.*` and `libclang-*.so.*` (never
# `libclang-cpp*`, a different library that Debian ships with LLVM itself) in
# $LIBCLANG_PATH or, when that is unset, in `llvm-config --prefix`/lib and
# /usr/lib*, /usr/local/lib* and their subfolders. bindgen also needs clang's
# own headers (stddef.h), which Debian ships apart (libclang-common-N-dev).
# This script checks exactly that pair, so a machine with only
# libclang-cpp.so.N (Debian 12's LLVM runtime) is not mistaken for one that
# can build.
set -euo pipefail

SUDO=""
[ "$(id -u)" = 0 ] || SUDO=sudo

apt_install() {
	local why="$1"
	shift
	echo "deps: installing $* ($why)"
	$SUDO apt-get update -qq
	DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "$@"
}

# Prints the libclang shared libraries clang-sys would consider, one a line.
libclang_candidates() {
	local dirs=()
	if [ -n "${LIBCLANG_PATH:-}" ]; then
		if [ -f "$LIBCLANG_PATH" ]; then
			echo "$LIBCLANG_PATH"
			return
		fi
		dirs=("$LIBCLANG_PATH")
	else
		if command -v llvm-config >/dev/null 2>&1; then
			dirs+=("$(llvm-config --prefix)/lib")
		fi
		shopt -s nullglob
		dirs+=(/usr/local/llvm*/lib* /usr/local/lib*/*/* /usr/local/lib*/* /usr/local/lib*
			/usr/lib*/*/* /usr/lib*/* /usr/lib*)
		shopt -u nullglob
	fi
	local d f
	for d in "${dirs[@]}"; do
		[ -d "$d" ] || continue
		for f in "$d"/libclang.so "$d"/libclang-*.so "$d"/libclang.so.* "$d"/libclang-*.so.*; do
			[ -e "$f" ] || continue
			case "$(basename "$f")" in *-cpp.*) continue ;; esac
			echo "$f"
		done
	done
}

# True when one candidate library exports libclang's C API (clang-sys checks
# the same symbol family) and clang's builtin headers sit beside it.
libclang_usable() {
	local lib real dir
	while IFS= read -r lib; do
		real=$(readlink -f "$lib")
		# Not `nm | grep -q`: grep stops at the first match, nm then dies of
		# SIGPIPE and pipefail makes a usable library look unusable (seen
		# under load).
		if command -v nm >/dev/null 2>&1 &&
			! nm -D "$real" 2>/dev/null | grep -Ec ' T clang_createIndex(@|$)' >/dev/null; then
			continue
		fi
		dir=$(dirname "$real")
		if compgen -G "$dir/clang/*/include/stddef.h" >/dev/null ||
			compgen -G "$dir/../lib/clang/*/include/stddef.h" >/dev/null ||
			compgen -G "/usr/lib/llvm-*/lib/clang/*/include/stddef.h" >/dev/null; then
			echo "deps: libclang for bindgen: $lib"
			return 0
		fi
	done < <(libclang_candidates)
	return 1
}

if ! libclang_usable; then
	apt_install "v4l's bindgen loads libclang and clang's headers; none usable was found" libclang-dev
	libclang_usable || {
		echo "deps: libclang-dev is installed but no libclang usable by bindgen was found;" >&2
		echo "deps: set LIBCLANG_PATH to the folder that holds libclang.so" >&2
		exit 1
	}
fi

command -v cc >/dev/null || apt_install "crates that build C, and the C client" gcc
command -v pkg-config >/dev/null || apt_install "the C client's pkg-config file is checked by its tests" pkg-config
# The Python client's tests make a venv (Debian's python3 has no venv module
# without python3-venv).
if command -v python3 >/dev/null; then
	python3 -c 'import venv, ensurepip' 2>/dev/null ||
		apt_install "the Python client's tests make a venv" python3-venv
else
	apt_install "the Python client and its tests" python3 python3-venv
fi
