#!/usr/bin/env bash
# Classification of unseen scans: trains on two thirds of a corpus's scenes and classifies the
# other third (every third scene, 000002, 000005, ...) with the trained model.
#
#   learner/examples/unseen.sh demo-out/corpus 5 /tmp/unseen
#
# CORPUS is a corpus folder with truth/ (the demo writes one: demo-out/corpus); K the number of
# classes. Prints the training run's table and the classification of the held-out scenes, whose
# topics are named by the training truth (OUT/run/topic_classes.tsv).
set -euo pipefail
corpus=${1:?usage: unseen.sh CORPUS K OUT}
classes=${2:?usage: unseen.sh CORPUS K OUT}
out=${3:?usage: unseen.sh CORPUS K OUT}
learn=${TILTSCAN_LEARN:-tiltscan-learn}

rm -rf "$out/train" "$out/test"
for part in train test; do
    mkdir -p "$out/$part/scenes" "$out/$part/truth"
    cp "$corpus/corpus.toml" "$out/$part/"
done
i=0
for scene in "$corpus"/scenes/*.scan; do
    name=$(basename "$scene" .scan)
    part=train
    if [ $((i % 3)) -eq 2 ]; then part=test; fi
    cp "$scene" "$out/$part/scenes/"
    cp "$corpus/truth/$name.json" "$out/$part/truth/"
    i=$((i + 1))
done
echo "training on $(ls "$out/train/scenes" | wc -l) scenes, classifying $(ls "$out/test/scenes" | wc -l)"
"$learn" run "$out/train" --classes "$classes" --out "$out/run"
"$learn" classify --model "$out/run/model.tslda" "$out"/test/scenes/*.scan --out "$out/labelled"
