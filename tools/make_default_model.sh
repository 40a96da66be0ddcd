#!/usr/bin/env bash
# Trains a wrist model on the training subjects of the synthetic corpus (corpus/make_corpus.py):
# extracts the features of every training video with the preset (in parallel; features already
# extracted are reused), then trains both wrist SVMs with a cross-validated grid search over C and
# gamma on a subset of the frames and the final fit on every kept frame. The held-out subjects
# (corpus/subjects.py) are never read.
#
#   tools/make_default_model.sh [--corpus out/corpus] [--preset default] [--out models/default.saslmodel]
#                               [--every 2] [--grid-every 4] [--log2c 3,11,2] [--log2g -15,-9,2]
#                               [--folds 3] [--jobs N] [--features out/features]
#                               [--C X --gamma X] [--mirror] [--videos LIST] [--no-probability]
#                               [--set NAME=VALUE ...]
#
# --C and --gamma: train with these instead of the grid search (tools/validate_by_subject.py picks
# them by holding training subjects out, which the grid search's frame-level folds cannot);
# --mirror: also train on every frame seen in a mirror (sasl train --mirror).
# --no-probability: no probability model, for experiments: about 5x faster to train, the same SVMs,
# but each frame's cell is then libsvm's vote rather than its most probable cell (they differ on a
# few frames), and the viterbi and posterior decoders need probabilities.
# --set NAME=VALUE: an extraction parameter for the features (sasl extract --set; the model records
# it, so every user of the model extracts the same way); the features go to a folder of their own.
# --videos LIST: only the training videos named in LIST (one stem a line, e.g. s01_Away_1), as
# models/default.videos.txt names the shipped model's.
# Videos rendered keeping every K-th frame (make_corpus.py --keep-every K; their .json says so) are
# trained with sasl train --kept-every K, so that the model looks as far back in time on whole videos.
#
# Needs build/bin/sasl (or $SASL_BIN) and a rendered corpus with its index.csv. Running time on the
# 2-core development machine: see README.md ("Data the project generates").
set -euo pipefail
cd "$(dirname "$0")/.."
corpus=out/corpus preset=default out="" every=2 grid_every=4 log2c=3,11,2 log2g=-15,-9,2 folds=3
jobs=$(nproc) features=out/features C="" gamma="" mirror=() videos="" probability=() sets=()
while [ $# -gt 0 ]; do
  case "$1" in
    --corpus) corpus=$2 ;; --preset) preset=$2 ;; --out) out=$2 ;; --every) every=$2 ;;
    --grid-every) grid_every=$2 ;; --log2c) log2c=$2 ;; --log2g) log2g=$2 ;; --folds) folds=$2 ;;
    --jobs) jobs=$2 ;; --features) features=$2 ;; --C) C=$2 ;; --gamma) gamma=$2 ;; --videos) videos=$2 ;;
    --set) sets+=(--set "$2") ;;
    --mirror) mirror=(--mirror); shift; continue ;;
    --no-probability) probability=(--no-probability); shift; continue ;;
    -h|--help) sed -n 2,22p "$0"; exit 0 ;;
    *) echo "make_default_model: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
  shift 2
done
if [ "${C:+set}" != "${gamma:+set}" ]; then
  echo "make_default_model: --C and --gamma go together" >&2; exit 2
fi
# The shipped model is the default preset's; the others are for the accuracy comparison.
if [ -z "$out" ]; then
  if [ "$preset" = default ]; then out=models/default.saslmodel; else out=out/models/$preset.saslmodel; fi
fi
mkdir -p "$(dirname "$out")"
sasl=${SASL_BIN:-build/bin/sasl}
[ -x "$sasl" ] || { echo "make_default_model: build first (cmake --build build), or set SASL_BIN" >&2; exit 1; }
[ -f "$corpus/index.csv" ] || { echo "make_default_model: no $corpus/index.csv (render the corpus: corpus/README.md)" >&2; exit 1; }

featdir=$features/$preset
if [ ${#sets[@]} -gt 0 ]; then
  featdir=$featdir-$(printf '%s\n' "${sets[@]}" | grep -v '^--set$' | tr '\n=' '_-' | tr -cd 'A-Za-z0-9_.-')
fi
mkdir -p "$featdir"
[ -z "$videos" ] || [ -f "$videos" ] || { echo "make_default_model: --videos $videos: no such file" >&2; exit 1; }
# Training videos only, as "video labels" per line; the last line: the frames kept (1, or K).
list=$(/usr/bin/python3 - "$corpus" "$videos" <<'EOF'
import csv, json, os, sys
corpus, videos = sys.argv[1], sys.argv[2]
wanted = None
if videos:
    with open(videos) as f:
        wanted = {ln.strip() for ln in f if ln.strip() and not ln.startswith("#")}
kept, seen = set(), set()
with open(os.path.join(corpus, "index.csv"), newline="") as f:
    for row in csv.DictReader(f):
        stem = os.path.splitext(row["video"])[0]
        if row["split"] != "train" or (wanted is not None and stem not in wanted):
            continue
        seen.add(stem)
        with open(os.path.join(corpus, row["meta"])) as m:
            kept.add(int(json.load(m).get("keep_every", 1)))
        print(os.path.join(corpus, row["video"]), os.path.join(corpus, row["labels"]))
if wanted is not None and wanted - seen:
    missing = sorted(wanted - seen)
    sys.exit(f"make_default_model: {len(missing)} videos of {videos} are not training videos of {corpus} "
             f"(first: {missing[0]}; render them: corpus/README.md)")
if len(kept) > 1:
    sys.exit(f"make_default_model: the training videos keep different frames ({sorted(kept)}); train them apart")
print(kept.pop() if kept else 1)
EOF
) || exit 1
kept_every=$(printf '%s\n' "$list" | tail -n 1)
list=$(printf '%s\n' "$list" | sed '$d')
count=$(printf '%s\n' "$list" | grep -c . || true)
[ "$count" -gt 0 ] || { echo "make_default_model: $corpus/index.csv lists no training videos" >&2; exit 1; }
echo "make_default_model: $count training videos, preset $preset, features in $featdir"

start=$(date +%s)
extract_sets="${sets[*]}"
export sasl featdir preset extract_sets
printf '%s\n' "$list" | cut -d' ' -f1 | xargs -P "$jobs" -I{} sh -c '
  f="$featdir/$(basename "{}" .mp4).saslfeat"
  # Reused only when newer than its video (a video rendered again is extracted again).
  { [ -s "$f" ] && [ "$f" -nt "{}" ]; } || "$sasl" extract "{}" --preset "$preset" $extract_sets --out "$f" --quiet || { echo "extract failed: {}" >&2; exit 255; }'
extracted=$(date +%s)
echo "make_default_model: features extracted in $((extracted - start)) s"

data=()
while read -r video labels; do
  data+=(--data "$featdir/$(basename "$video" .mp4).saslfeat" "$labels")
done <<< "$list"
if [ -n "$C" ]; then
  how=(--C "$C" --gamma "$gamma")
  what="C=$C gamma=$gamma"
else
  how=(--grid-search --grid-every "$grid_every" --log2c "$log2c" --log2g "$log2g" --folds "$folds")
  what="grid search on every $grid_every, $folds folds"
fi
[ ${#mirror[@]} -gt 0 ] && what="$what, mirrored"
[ ${#probability[@]} -gt 0 ] && what="$what, no probabilities"
[ "$kept_every" -gt 1 ] && what="$what, videos keeping every $kept_every frames"
"$sasl" train "${data[@]}" --out "$out" --every "$every" "${how[@]}" "${mirror[@]}" "${probability[@]}" --kept-every "$kept_every" --compress \
    --info "corpus model: $count training videos of $corpus (tools/make_default_model.sh), preset $preset, every $every frames, $what" \
    | grep -v 'labelled processed frames' || { echo "make_default_model: training failed" >&2; exit 1; }
done_at=$(date +%s)
echo "make_default_model: trained in $((done_at - extracted)) s (extraction $((extracted - start)) s); $(du -h "$out" | cut -f1) $out"
