#!/usr/bin/env bash
# Same-process benchmark of walkvision-model against C++ Pinocchio (issue 9, item 6).
#
#   tools/bench_pinocchio.sh [RUNS] [-- bench options: --seed S --states N --rounds R --calls C]
#
# Needs `pip install pin cmeel-eigen cmeel-urdfdom-headers` (Pinocchio's wheel ships its headers and shared
# libraries under site-packages/cmeel.prefix; Eigen's headers come from cmeel-eigen), g++
# and cargo. Builds tools/bench_pinocchio/wv_ffi (a C-ABI static library over
# walkvision-model, its own cargo workspace) in release, compiles bench.cpp against both
# with the flags a user would use (CXXFLAGS, default -O3 -DNDEBUG; no -march=native on either
# side), runs it RUNS times (default 3) on robots/hrp2/hrp2.urdf + armature.toml and prints
# each run's table and, per row, the median over the runs of the per-run ratio medians with
# their spread (min..max over the runs).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
RUNS="${1:-3}"
shift || true
[[ "${1:-}" == "--" ]] && shift
PREFIX="$(python3 -c 'import cmeel.config as c, pathlib; print(c.CMEEL_PREFIX if hasattr(c, "CMEEL_PREFIX") else "")' 2>/dev/null || true)"
if [[ -z "$PREFIX" || ! -d "$PREFIX/include/pinocchio" ]]; then
  PREFIX="$(python3 -c 'import pinocchio, pathlib; p = pathlib.Path(pinocchio.__file__).resolve(); print(next(a for a in p.parents if a.name == "cmeel.prefix"))')"
fi
[[ -d "$PREFIX/include/pinocchio" ]] || { echo "no Pinocchio headers under $PREFIX (pip install pin)" >&2; exit 1; }
[[ -d "$PREFIX/include/eigen3" ]] || { echo "no Eigen headers under $PREFIX (pip install cmeel-eigen)" >&2; exit 1; }
TARGET="${CARGO_TARGET_DIR:-$ROOT/../target}"
TARGET="$(cd "$(dirname "$TARGET")" && pwd)/$(basename "$TARGET")"
OUT="$TARGET/bench_pinocchio"
mkdir -p "$OUT"
(cd "$ROOT/tools/bench_pinocchio/wv_ffi" && CARGO_TARGET_DIR="$TARGET" cargo build --release --quiet)
CXXFLAGS="${CXXFLAGS:--O3 -DNDEBUG}"
PINV="$(python3 -c 'import pinocchio; print(pinocchio.__version__)')"
echo "# Pinocchio $PINV from $PREFIX; g++ $CXXFLAGS; $(g++ --version | head -1); $(rustc --version)"
# The compile definitions Pinocchio's CMake targets (pinocchio::pinocchio_default,
# pinocchio::pinocchio_parsers) export to their users: the algorithms then come precompiled
# from libpinocchio_default.so (explicit template instantiation), as in a CMake project.
PINDEFS="-DBOOST_MPL_LIMIT_LIST_SIZE=30 -DBOOST_MPL_LIMIT_VECTOR_SIZE=30 -DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS -DBOOST_FUSION_INVOKE_MAX_ARITY=12 -DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION -DPINOCCHIO_WITH_URDFDOM -DPINOCCHIO_URDFDOM_HEADERS_MAJOR_VERSION=3 -DPINOCCHIO_URDFDOM_HEADERS_MINOR_VERSION=0 -DPINOCCHIO_URDFDOM_HEADERS_PATCH_VERSION=0"
echo "# defines: $PINDEFS"
# Pinocchio's headers take minutes to compile: the object is rebuilt only when bench.cpp,
# this script or the flags change; the link with the (re)built walkvision library is redone
# every time.
STAMP="$OUT/bench.o.flags"
FLAGS="$CXXFLAGS $PINDEFS $PREFIX"
if [[ ! -f "$OUT/bench.o" || "$ROOT/tools/bench_pinocchio/bench.cpp" -nt "$OUT/bench.o" \
      || "${BASH_SOURCE[0]}" -nt "$OUT/bench.o" || "$(cat "$STAMP" 2>/dev/null)" != "$FLAGS" ]]; then
  g++ -std=c++17 $CXXFLAGS $PINDEFS -I"$PREFIX/include" -I"$PREFIX/include/eigen3" \
    -I"$PREFIX/include/urdfdom_headers" -c "$ROOT/tools/bench_pinocchio/bench.cpp" -o "$OUT/bench.o"
  echo "$FLAGS" > "$STAMP"
fi
g++ $CXXFLAGS "$OUT/bench.o" -o "$OUT/bench" "$TARGET/release/libwv_ffi.a" \
  -L"$PREFIX/lib" -Wl,-rpath,"$PREFIX/lib" \
  -lpinocchio_parsers -lpinocchio_default -lurdfdom_model -lconsole_bridge -lpthread -ldl -lm
ALL="$OUT/runs.tsv"
: > "$ALL"
for r in $(seq 1 "$RUNS"); do
  echo "# run $r"
  "$OUT/bench" "$ROOT/robots/hrp2/hrp2.urdf" "$ROOT/robots/hrp2/armature.toml" "$@" | tee -a "$ALL"
done
python3 - "$ALL" <<'PY'
import statistics, sys
rows = {}
for line in open(sys.argv[1]):
    f = line.rstrip("\n").split("\t")
    if f[0] != "row" or f[1] == "name":
        continue
    rows.setdefault(f[1], []).append((float(f[2]), float(f[3]), float(f[4]), float(f[7])))
print(f"# summary over {max(len(v) for v in rows.values())} runs: median of the per-run values; ratio spread min..max")
print("| algorithm | walkvision [ns] | Pinocchio C++ [ns] | ratio (median) | ratio spread | max abs diff |")
print("|---|---:|---:|---:|---|---:|")
for name, v in rows.items():
    w = statistics.median(x[0] for x in v)
    p = statistics.median(x[1] for x in v)
    r = [x[2] for x in v]
    d = max(x[3] for x in v)
    print(f"| {name} | {w:.0f} | {p:.0f} | {statistics.median(r):.2f}x | {min(r):.2f}..{max(r):.2f} | {d:.1e} |")
PY
