#!/bin/sh
# Reproduces the embedded model (models/bevheight_synth_tiny_640.bpk) and its depth-based twin
# (same size, same command, seed and budget for stage 1) for the robustness table. Stage 1
# takes about an hour of one CPU core of a 2-core machine per model (flex backend,
# `RAYON_NUM_THREADS=1`; flex scales poorly past one core on this network, so the two runs go
# side by side); stages 2-7 fine-tune the height model on fresh scenes at the 192x320 input
# (about 4.5 h of one core), stages 8-44 at 352x640 (`bevheight_synth_tiny_640`, the same
# weights at twice the resolution, about 5.5 h to stage 16; stages 17-23 on two lines, about
# 20 min per 2400-scene epoch each, two at a time), see models/README.md.
#
#   scripts/train_embedded.sh [WORK_DIR]
set -eu
WORK=${1:-train-embedded}
BIN=${BEVHEIGHT:-cargo run --quiet --}
mkdir -p "$WORK"
$BIN synth --scenes 300 --seed 2026 --width 640 --height 360 --val-fraction 0.1 -o "$WORK/synth300"
for preset in bevheight_synth_tiny bevdepth_synth_tiny; do
  RAYON_NUM_THREADS=1 $BIN train --preset $preset --data "$WORK/synth300" --split train \
    --epochs 20 --batch-size 5 --lr 2e-3 --warmup-steps 100 --seed 0 --checkpoint-every 1 \
    --out "$WORK/$preset" --quiet &
done
wait
for preset in bevheight_synth_tiny bevdepth_synth_tiny; do
  $BIN import "$WORK/$preset/checkpoints/epoch-0020" -o "$WORK/$preset-stage1.bpk"
done
# Stages 2-16: the height model fine-tuned on fresh scenes each time (new seeds), so it sees
# 33 950 distinct training scenes in all.
PRESET=bevheight_synth_tiny
fine_tune() { # data-seed scenes val-fraction init epochs max-steps lr warmup seed out
  $BIN synth --scenes "$2" --seed "$1" --width 640 --height 360 --val-fraction "$3" \
    -o "$WORK/synth-$1"
  RAYON_NUM_THREADS=1 $BIN train --preset $PRESET --data "$WORK/synth-$1" \
    --split train --init "$4" --epochs "$5" --max-steps "$6" --batch-size 5 --lr "$7" \
    --warmup-steps "$8" --seed "$9" --checkpoint-every 1 --out "${10}" --quiet $LOSS_WEIGHTS
}
soup() { # out run-a run-b: the element-wise mean of two sibling runs' epoch-2 checkpoints
  $BIN average "$WORK/$2/checkpoints/epoch-0002" "$WORK/$3/checkpoints/epoch-0002" \
    -o "$WORK/$1.bpk"
}
LOSS_WEIGHTS=
fine_tune 2027 600 0.05 "$WORK/bevheight_synth_tiny/checkpoints/epoch-0020/model.bpk" \
  8 798 1e-3 50 1 "$WORK/stage2"
fine_tune 2028 3000 0.02 "$WORK/stage2/checkpoints/epoch-0007/model.bpk" \
  4 2352 1e-3 50 2 "$WORK/stage3"
fine_tune 2029 2000 0.01 "$WORK/stage3/checkpoints/epoch-0004/model.bpk" \
  3 792 4e-4 30 3 "$WORK/stage4"
fine_tune 2030 2500 0.02 "$WORK/stage4/checkpoints/epoch-0002/model.bpk" \
  3 1470 3e-4 30 4 "$WORK/stage5"
fine_tune 2031 2000 0.01 "$WORK/stage5/checkpoints/epoch-0003/model.bpk" \
  2 396 2e-4 20 5 "$WORK/stage6"
fine_tune 2032 2400 0.01 "$WORK/stage6/checkpoints/epoch-0001/model.bpk" \
  2 476 2e-4 20 6 "$WORK/stage7"
PRESET=bevheight_synth_tiny_640
fine_tune 2033 2400 0.01 "$WORK/stage7/checkpoints/epoch-0001/model.bpk" \
  2 952 3e-4 30 7 "$WORK/stage8"
fine_tune 2034 2400 0.01 "$WORK/stage8/checkpoints/epoch-0002/model.bpk" \
  1 476 2e-4 20 8 "$WORK/stage9"
fine_tune 2035 2400 0.01 "$WORK/stage9/checkpoints/epoch-0001/model.bpk" \
  1 476 1.5e-4 20 9 "$WORK/stage10"
fine_tune 2036 2400 0.01 "$WORK/stage10/checkpoints/epoch-0001/model.bpk" \
  2 952 1.5e-4 20 10 "$WORK/stage11"
fine_tune 2037 2400 0.01 "$WORK/stage11/checkpoints/epoch-0002/model.bpk" \
  1 476 1e-4 20 11 "$WORK/stage12"
fine_tune 2038 2400 0.01 "$WORK/stage12/checkpoints/epoch-0001/model.bpk" \
  1 476 1e-4 20 12 "$WORK/stage13"
# Stages 14-16: the heading (sin, cos) weighs twice as much in the box loss.
LOSS_WEIGHTS="--code-weights 1,1,1,1,1,1,2,2,0.5,0.5"
fine_tune 2039 2400 0.01 "$WORK/stage13/checkpoints/epoch-0001/model.bpk" \
  1 476 1e-4 20 13 "$WORK/stage14"
fine_tune 2040 2400 0.01 "$WORK/stage14/checkpoints/epoch-0001/model.bpk" \
  1 476 1e-4 20 14 "$WORK/stage15"
fine_tune 2041 2400 0.01 "$WORK/stage15/checkpoints/epoch-0001/model.bpk" \
  1 476 1e-4 20 15 "$WORK/stage16"
# Stages 17-23: two lines from stage 18 on, on fresh scenes each. Line a at lr 1e-4 (stage 19
# from 18, 20 from 19, ...), line c at lr 3e-4 with a 30-step warm-up from stage 20 on (19b
# from 18 at 1e-4, 20c from 19b, 21c from 20c, ...).
fine_tune 2042 2400 0.01 "$WORK/stage16/checkpoints/epoch-0001/model.bpk" \
  1 476 1e-4 20 16 "$WORK/stage17"
fine_tune 2043 2400 0.01 "$WORK/stage17/checkpoints/epoch-0001/model.bpk" \
  1 476 1e-4 20 17 "$WORK/stage18"
fine_tune 2044 2400 0.01 "$WORK/stage18/checkpoints/epoch-0001/model.bpk" \
  1 476 1e-4 20 18 "$WORK/stage19"
fine_tune 2045 2400 0.01 "$WORK/stage18/checkpoints/epoch-0001/model.bpk" \
  1 476 1e-4 20 19 "$WORK/stage19b"
prev_a=stage19 prev_c=stage19b
for stage in 20 21 22 23; do
  seed_a=$((2046 + 2 * (stage - 20)))
  fine_tune $seed_a 2400 0.01 "$WORK/$prev_a/checkpoints/epoch-0001/model.bpk" \
    1 476 1e-4 20 $((stage * 10)) "$WORK/stage$stage"
  fine_tune $((seed_a + 1)) 2400 0.01 "$WORK/$prev_c/checkpoints/epoch-0001/model.bpk" \
    1 476 3e-4 30 $((stage * 10 + 1)) "$WORK/stage${stage}c"
  prev_a=stage$stage prev_c=stage${stage}c
done
# Stages 25e, 26g, 27j: one cosine over two epochs each (2400, 3600 and 2400 scenes).
fine_tune 2057 2400 0.01 "$WORK/stage23c/checkpoints/epoch-0001/model.bpk" \
  2 952 3e-4 30 251 "$WORK/stage25e"
fine_tune 2061 3600 0.01 "$WORK/stage25e/checkpoints/epoch-0002/model.bpk" \
  2 1426 3e-4 30 261 "$WORK/stage26g"
fine_tune 2067 2400 0.01 "$WORK/stage26g/checkpoints/epoch-0002/model.bpk" \
  2 952 4e-4 30 272 "$WORK/stage27j"
# Stages 28-44: two (stage 44: three) sibling runs per stage from the same weights (other scenes, seeds and
# rates), then their element-wise mean (`bevheight average`); the next stage starts from the
# best of the three on the selection scenes (from stage 33 on, also the mean of that mean
# and the stage's start).
fine_tune 2069 2400 0.01 "$WORK/stage27j/checkpoints/epoch-0002/model.bpk" \
  2 952 4e-4 30 281 "$WORK/stage28k"
fine_tune 2071 2400 0.01 "$WORK/stage27j/checkpoints/epoch-0002/model.bpk" \
  2 952 5e-4 30 282 "$WORK/stage28l"
soup soup28 stage28k stage28l
fine_tune 2073 3600 0.01 "$WORK/soup28.bpk" 2 1426 5e-4 30 291 "$WORK/stage29m"
fine_tune 2075 3600 0.01 "$WORK/soup28.bpk" 2 1426 4e-4 30 292 "$WORK/stage29n"
fine_tune 2077 3600 0.01 "$WORK/stage29m/checkpoints/epoch-0002/model.bpk" \
  2 1426 5e-4 30 301 "$WORK/stage30o"
fine_tune 2079 3600 0.01 "$WORK/stage29m/checkpoints/epoch-0002/model.bpk" \
  2 1426 6e-4 30 302 "$WORK/stage30p"
fine_tune 2081 2400 0.01 "$WORK/stage30p/checkpoints/epoch-0002/model.bpk" \
  2 952 6e-4 30 311 "$WORK/stage31q"
fine_tune 2083 2400 0.01 "$WORK/stage30p/checkpoints/epoch-0002/model.bpk" \
  2 952 8e-4 30 312 "$WORK/stage31r"
soup soup31 stage31q stage31r
fine_tune 2085 2400 0.01 "$WORK/soup31.bpk" 2 952 8e-4 30 321 "$WORK/stage32s"
fine_tune 2087 2400 0.01 "$WORK/soup31.bpk" 2 952 1e-3 30 322 "$WORK/stage32t"
soup soup32 stage32s stage32t
# Stage 33 starts from the mean of a soup and its children's soup.
$BIN average "$WORK/soup31.bpk" "$WORK/soup32.bpk" -o "$WORK/mix31-32.bpk"
fine_tune 2089 2400 0.01 "$WORK/mix31-32.bpk" 2 952 6e-4 30 331 "$WORK/stage33u"
fine_tune 2091 2400 0.01 "$WORK/mix31-32.bpk" 2 952 1e-3 30 332 "$WORK/stage33v"
soup soup33 stage33u stage33v
$BIN average "$WORK/mix31-32.bpk" "$WORK/soup33.bpk" -o "$WORK/mix31-33.bpk"
fine_tune 2097 2400 0.01 "$WORK/mix31-33.bpk" 2 952 6e-4 30 351 "$WORK/stage35a"
fine_tune 2099 2400 0.01 "$WORK/mix31-33.bpk" 2 952 8e-4 30 352 "$WORK/stage35b"
soup soup35 stage35a stage35b
$BIN average "$WORK/mix31-33.bpk" "$WORK/soup35.bpk" -o "$WORK/mix35.bpk"
fine_tune 2101 2400 0.01 "$WORK/mix35.bpk" 2 952 6e-4 30 361 "$WORK/stage36a"
fine_tune 2103 2400 0.01 "$WORK/mix35.bpk" 2 952 8e-4 30 362 "$WORK/stage36b"
soup soup36 stage36a stage36b
$BIN average "$WORK/mix35.bpk" "$WORK/soup36.bpk" -o "$WORK/mix36.bpk"
# Stage 37 at lower rates (3e-4, 5e-4) than stages 31-36.
fine_tune 2105 2400 0.01 "$WORK/mix36.bpk" 2 952 3e-4 30 371 "$WORK/stage37c"
fine_tune 2107 2400 0.01 "$WORK/mix36.bpk" 2 952 5e-4 30 372 "$WORK/stage37d"
soup soup37 stage37c stage37d
# Stages 38-41 at 2e-4-4e-4.
fine_tune 2109 2400 0.01 "$WORK/soup37.bpk" 2 952 2e-4 30 381 "$WORK/stage38a"
fine_tune 2111 2400 0.01 "$WORK/soup37.bpk" 2 952 4e-4 30 382 "$WORK/stage38b"
soup soup38 stage38a stage38b
$BIN average "$WORK/soup37.bpk" "$WORK/soup38.bpk" -o "$WORK/mix38.bpk"
fine_tune 2113 2400 0.01 "$WORK/mix38.bpk" 2 952 2e-4 30 391 "$WORK/stage39a"
fine_tune 2115 2400 0.01 "$WORK/mix38.bpk" 2 952 3e-4 30 392 "$WORK/stage39b"
fine_tune 2117 2400 0.01 "$WORK/stage39b/checkpoints/epoch-0002/model.bpk" \
  2 952 2e-4 30 401 "$WORK/stage40a"
fine_tune 2119 2400 0.01 "$WORK/stage39b/checkpoints/epoch-0002/model.bpk" \
  2 952 3e-4 30 402 "$WORK/stage40b"
soup soup40 stage40a stage40b
fine_tune 2121 2400 0.01 "$WORK/soup40.bpk" 2 952 2e-4 30 411 "$WORK/stage41a"
fine_tune 2123 2400 0.01 "$WORK/soup40.bpk" 2 952 3e-4 30 412 "$WORK/stage41b"
# Stages 42-43 started from imported packages (`import` of the epoch-2 folder), as they ran.
$BIN import "$WORK/stage41a/checkpoints/epoch-0002" -o "$WORK/stage41a-e2.bpk"
fine_tune 2125 2400 0.01 "$WORK/stage41a-e2.bpk" 2 952 2e-4 30 421 "$WORK/stage42a"
fine_tune 2127 2400 0.01 "$WORK/stage41a-e2.bpk" 2 952 3e-4 30 422 "$WORK/stage42b"
$BIN import "$WORK/stage42a/checkpoints/epoch-0002" -o "$WORK/stage42a-e2.bpk"
fine_tune 2129 2400 0.01 "$WORK/stage42a-e2.bpk" 2 952 2e-4 30 431 "$WORK/stage43a"
fine_tune 2131 2400 0.01 "$WORK/stage42a-e2.bpk" 2 952 3e-4 30 432 "$WORK/stage43b"
soup soup43 stage43a stage43b
$BIN average "$WORK/stage42a-e2.bpk" "$WORK/soup43.bpk" -o "$WORK/mix43.bpk"
# Stage 44: three siblings from mix 43 at 2e-4, 1.5e-4 and 1e-4.
fine_tune 2133 2400 0.01 "$WORK/mix43.bpk" 2 952 2e-4 30 441 "$WORK/stage44a"
fine_tune 2135 2400 0.01 "$WORK/mix43.bpk" 2 952 1.5e-4 30 442 "$WORK/stage44b"
fine_tune 2137 2400 0.01 "$WORK/mix43.bpk" 2 952 1e-4 30 443 "$WORK/stage44c"
# Shipped: stage 44c epoch 2, the best Car moderate on 300 selection scenes (seed 11) among the
# stage 7-45 epochs and the averages tried, see models/README.md (stage 45, from 44c with
# --ema, scored below it and is not needed here).
$BIN import "$WORK/stage44c/checkpoints/epoch-0002" -o "$WORK/bevheight_synth_tiny_640.bpk"
