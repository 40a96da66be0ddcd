#!/usr/bin/env bash
# Grid search: ours (`sasl grid-search`) against libsvm's own grid script (Debian libsvm-tools'
# svm-grid, i.e. libsvm's tools/grid.py running `svm-train -v` per job) on the same libsvm data with
# the same ranges, folds, cache size and number of workers. Prints both wall times, both chosen
# (C, gamma) with their cross-validation rates, and how many per-job rates agree; exits 1 when the
# two choose differently.
#
#   tools/bench_grid_search.sh [--data FILE] [--log2c B,E,S] [--log2g B,E,S] [--folds K] [--threads N]
#                              [--clips N] [--frames N] [--wrist right|left] [--rbf] [--out DIR]
#
# --data: any libsvm text (for the corpus: `sasl grid-search --data F.saslfeat L.csv [--data ...]
# --write-libsvm FILE --no-search`). Without it: N procedural clips (tools/make_procedural_clip.py,
# seeds 1..N, default 3 of 200 frames), extracted with the default preset, the wrist's cells as
# labels, written to OUT/data.libsvm. Ranges and folds default to grid.py's own (-5,15,2; 3,-15,-2;
# 5 folds: 110 pairs), threads to the core count (grid.py gets as many local workers). --rbf also
# times our plain RBF path (the kernel not precomputed). Needs $SASL_BUILD_DIR/bin/sasl (default
# build/) and svm-train + svm-grid (tools/install_deps.sh installs libsvm-tools).
set -euo pipefail
cd "$(dirname "$0")/.."
data="" log2c=-5,15,2 log2g=3,-15,-2 folds=5 threads=$(nproc) clips=3 frames=200 wrist=right rbf=0
out=out/bench_grid
while [ $# -gt 0 ]; do
  case "$1" in
    --data) data=$2 ;; --log2c) log2c=$2 ;; --log2g) log2g=$2 ;; --folds) folds=$2 ;; --threads) threads=$2 ;;
    --clips) clips=$2 ;; --frames) frames=$2 ;; --wrist) wrist=$2 ;; --out) out=$2 ;;
    --rbf) rbf=1; shift; continue ;;
    -h|--help) sed -n 2,18p "$0"; exit 0 ;;
    *) echo "bench_grid_search: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
  shift 2
done
sasl=${SASL_BUILD_DIR:-build}/bin/sasl
py=/usr/bin/python3  # Debian's, with numpy and OpenCV for the clip generator
[ -x "$sasl" ] || { echo "bench_grid_search: $sasl not built (set SASL_BUILD_DIR)" >&2; exit 1; }
for tool in /usr/bin/svm-train /usr/bin/svm-grid; do
  [ -x "$tool" ] || { echo "bench_grid_search: $tool missing (apt-get install libsvm-tools)" >&2; exit 1; }
done
mkdir -p "$out"

if [ -z "$data" ]; then
  data=$out/data.libsvm
  pairs=()
  for seed in $(seq 1 "$clips"); do
    clip=$out/clips/clip$seed.mp4
    if [ ! -s "$clip" ]; then
      mkdir -p "$out/clips"
      "$py" tools/make_procedural_clip.py --out "$clip" --labels "${clip%.mp4}.csv" --frames "$frames" --seed "$seed" --quiet
    fi
    pairs+=(--data "$clip" "${clip%.mp4}.csv")
  done
  "$sasl" grid-search "${pairs[@]}" --wrist "$wrist" --write-libsvm "$data" --no-search --quiet
fi
rows=$(grep -c . "$data")
echo "bench_grid_search: $data ($rows rows), log2c $log2c, log2g $log2g, $folds folds, $threads threads/workers"
"$sasl" info | head -1
grep -m1 'model name' /proc/cpuinfo | sed 's/.*: /cpu: /'; echo "cores: $(nproc), load average: $(cut -d' ' -f1-3 /proc/loadavg)"

now() { date +%s.%N; }
run_ours() {  # $1: auto|rbf
  local t0 t1
  t0=$(now)
  "$sasl" grid-search --libsvm "$data" --log2c "$log2c" --log2g "$log2g" --folds "$folds" --threads "$threads" \
      --kernel "$1" > "$out/ours_$1.txt" 2> "$out/ours_$1.log"
  t1=$(now)
  echo "$t0 $t1" | awk '{printf "%.2f", $2 - $1}'
}
t_ours=$(run_ours auto)
t_rbf=""
[ "$rbf" = 1 ] && t_rbf=$(run_ours rbf)

# grid.py as Debian ships it, with as many local workers as our threads (its default is one).
t0=$(now)
"$py" - "$threads" "$data" -log2c "$log2c" -log2g "$log2g" -v "$folds" -m 200 -svmtrain /usr/bin/svm-train \
    -gnuplot null -out "$out/gridpy.out" > "$out/gridpy.txt" <<'EOF'
import importlib.machinery, importlib.util, sys
loader = importlib.machinery.SourceFileLoader("grid", "/usr/bin/svm-grid")
spec = importlib.util.spec_from_loader("grid", loader)
grid = importlib.util.module_from_spec(spec)
loader.exec_module(grid)
grid.nr_local_worker = int(sys.argv[1])
grid.find_parameters(sys.argv[2], sys.argv[3:])
EOF
t1=$(now)
t_grid=$(echo "$t0 $t1" | awk '{printf "%.2f", $2 - $1}')

"$py" - "$out" "$t_ours" "$t_grid" "$t_rbf" <<'EOF'
import math, re, sys
out, t_ours, t_grid, t_rbf = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
def rates(lines, pattern):
    got = {}
    for line in lines:
        m = re.search(pattern, line)
        if m:
            got[(float(m.group(1)), float(m.group(2)))] = m.group(3)
    return got
ours = rates(open(f"{out}/ours_auto.log"), r"\] log2c=(\S+) log2g=(\S+) rate=(\S+) ")
theirs = rates(open(f"{out}/gridpy.out"), r"log2c=(\S+) log2g=(\S+) rate=(\S+)")
best_ours = re.search(r"best: log2c=(\S+) log2g=(\S+) C=(\S+) gamma=(\S+) rate=(\S+)%", open(f"{out}/ours_auto.txt").read())
last = [l for l in open(f"{out}/gridpy.txt").read().splitlines() if l.strip()][-1].split()  # "C gamma rate"
same = sum(1 for k, v in ours.items() if theirs.get(k) == v)
print(f"ours (sasl grid-search, precomputed kernel): {t_ours:8.2f} s   C={best_ours.group(3)} gamma={best_ours.group(4)} "
      f"(log2c={best_ours.group(1)} log2g={best_ours.group(2)}) rate={best_ours.group(5)}%")
if t_rbf:
    best_rbf = re.search(r"best: log2c=(\S+) log2g=(\S+) C=(\S+) gamma=(\S+) rate=(\S+)%", open(f"{out}/ours_rbf.txt").read())
    print(f"ours, plain RBF kernel:                      {float(t_rbf):8.2f} s   C={best_rbf.group(3)} "
          f"gamma={best_rbf.group(4)} rate={best_rbf.group(5)}%")
print(f"grid.py (svm-grid + svm-train -v):            {t_grid:8.2f} s   C={float(last[0]):g} gamma={float(last[1]):g} "
      f"rate={float(last[2]):g}%")
print(f"speed-up {t_grid / t_ours:.1f}x; per-job rates equal: {same}/{len(theirs)}")
chosen_same = (float(best_ours.group(1)) == math.log2(float(last[0])) and
               float(best_ours.group(2)) == math.log2(float(last[1])) and float(best_ours.group(5)) == float(last[2]))
print("same choice: " + ("yes" if chosen_same else "NO"))
sys.exit(0 if chosen_same else 1)
EOF
