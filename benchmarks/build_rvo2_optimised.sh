#!/usr/bin/env bash
# Build the ORCA peer of benchmarks/bench_orca.py, pyrvo (the Python bindings of the RVO2 C++
# library), from its PyPI source distribution with -O3 -DNDEBUG, and install it into a folder of
# its own, so that bench_orca.py --peer-path DIR can time it beside the wheel that
# pip install ".[bench]" installs (which stays as it is).
#
#     benchmarks/build_rvo2_optimised.sh DIR [--lto] [--native]
#     python benchmarks/bench_orca.py --peer-path DIR
#
#   DIR       where the build is installed (pip install --target DIR); created if missing
#   --lto     also link RVO2's library with interprocedural optimisation (its own CMake option
#             ENABLE_INTERPROCEDURAL_OPTIMIZATION) and -fno-semantic-interposition: RVO2 2.0.3
#             defines its Vector2 operators in Vector2.cc and exports them, so without both every
#             vector operation of the step is a call through the PLT (LTO alone inlines none of
#             them, the exported symbols being interposable); the fastest build measured
#   --native  add -march=native (the build then runs only on CPUs like this one)
#
# Environment: PYTHON (default: python3, else python; use the Python that runs the benchmark, the
# extension is built for its ABI), PYRVO_VERSION (default 0.4.3, the version .[bench] pins),
# EXTRA_CXXFLAGS (more compiler flags, after -O3 -DNDEBUG).
# Needs a C++ compiler and the network to PyPI (the sdist and the build requirements: scikit-build-core,
# pybind11, cmake, ninja, as wheels in pip's isolated build environment). Nothing is copied into
# this repository: the source is downloaded into a temporary folder that is removed at the end.
# The compiler's command lines are kept in DIR/pyrvo-build.log, so the flags can be checked.
set -euo pipefail

usage() { sed -n '7,20p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }

target=""
lto=OFF
extra=""
for arg in "$@"; do
    case "$arg" in
        --lto) lto=ON; extra="$extra -fno-semantic-interposition" ;;
        --native) extra="$extra -march=native" ;;
        -h|--help) usage ;;
        -*) echo "unknown option: $arg" >&2; usage ;;
        *) [[ -z "$target" ]] || usage; target="$arg" ;;
    esac
done
[[ -n "$target" ]] || usage

python="${PYTHON:-$(command -v python3 || command -v python)}"
version="${PYRVO_VERSION:-0.4.3}"
flags="-O3 -DNDEBUG${extra}${EXTRA_CXXFLAGS:+ $EXTRA_CXXFLAGS}"

work="$(mktemp -d "${TMPDIR:-/tmp}/pyrvo-build.XXXXXX")"
trap 'rm -rf "$work"' EXIT

echo "== pyrvo $version: the source distribution from PyPI"
# --no-binary pyrvo, not :all: (that would build pip's build requirements, cmake included, from source)
"$python" -m pip download --no-cache-dir --no-deps --no-binary pyrvo "pyrvo==$version" -d "$work/sdist" >"$work/download.log" 2>&1 \
    || { cat "$work/download.log" >&2; exit 1; }
sdist=("$work"/sdist/pyrvo-"$version".tar.gz)
[[ -f "${sdist[0]}" ]] || { echo "no sdist of pyrvo $version was downloaded" >&2; ls -l "$work/sdist" >&2; exit 1; }

echo "== building with CXXFLAGS='$flags', CMAKE_BUILD_TYPE=Release, ENABLE_INTERPROCEDURAL_OPTIMIZATION=$lto"
# CMake takes CXXFLAGS from the environment when it first configures; the Release build type adds
# its own -O3 -DNDEBUG. --no-cache-dir: no wheel from an earlier build with other flags is reused.
CXXFLAGS="$flags" CFLAGS="$flags" "$python" -m pip wheel -v --no-cache-dir --no-deps \
    -C cmake.build-type=Release -C build.verbose=true \
    -C cmake.define.ENABLE_INTERPROCEDURAL_OPTIMIZATION="$lto" \
    -C build-dir="$work/build" -w "$work/wheel" "${sdist[0]}" >"$work/build.log" 2>&1 \
    || { tail -n 60 "$work/build.log" >&2; echo "build failed (log above)" >&2; exit 1; }

# The flags must have reached the compiler: every compile of RVO2's sources carries them.
compiles="$(grep -E -- ' -c [^ ]*pyrvo/src/[A-Za-z0-9]+\.cc' "$work/build.log" || true)"
[[ -n "$compiles" ]] || { echo "no compile command of RVO2's sources in the build log (not verbose?)" >&2; exit 1; }
for flag in $flags; do
    if grep -v -q -F -- " $flag " <<<"$compiles"; then
        echo "a compile of RVO2's sources lacks $flag:" >&2
        grep -v -F -- " $flag " <<<"$compiles" >&2
        exit 1
    fi
done
echo "   $(wc -l <<<"$compiles") compiles of RVO2's sources, each with $flags"

echo "== installing into $target"
mkdir -p "$target"
"$python" -m pip install --no-cache-dir --no-deps --upgrade --target "$target" "$work"/wheel/pyrvo-*.whl >"$work/install.log" 2>&1 \
    || { cat "$work/install.log" >&2; exit 1; }
{
    echo "# pyrvo $version built by benchmarks/build_rvo2_optimised.sh on $(date -u +%Y-%m-%dT%H:%M:%SZ)"
    echo "# CXXFLAGS='$flags' CMAKE_BUILD_TYPE=Release ENABLE_INTERPROCEDURAL_OPTIMIZATION=$lto"
    grep -m 1 -o 'The CXX compiler identification is .*' "$work/build.log" | sed 's/^/# /' || true
    grep -E -- '(g\+\+|c\+\+|clang\+\+).* -(c|o) ' "$work/build.log" || true
} >"$target/pyrvo-build.log"

# It imports from there, and its step runs.
"$python" - "$target" <<'EOF'
import os, sys
target = os.path.realpath(sys.argv[1])
sys.path.insert(0, target)
import pyrvo
where = os.path.realpath(pyrvo.__file__)
assert where.startswith(target + os.sep), f"pyrvo was imported from {where}, not from {target}"
sim = pyrvo.RVOSimulator(0.25, 2.5, 10, 2.0, 2.0, 0.5, 1.0, pyrvo.Vector2(0.0, 0.0))
sim.add_agent((0.0, 0.0))
sim.add_agent((1.5, 0.0))
sim.set_agent_pref_velocity(0, (1.0, 0.0))
sim.set_agent_pref_velocity(1, (-1.0, 0.0))
sim.do_step()
print(f"   imports from {os.path.dirname(where)}; a two-agent do_step runs")
EOF
echo "done: python benchmarks/bench_orca.py --peer-path $target"
