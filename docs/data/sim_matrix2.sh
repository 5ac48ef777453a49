#!/bin/bash
# Reproduces docs/data/sim_measure_raw2.jsonl (halfspace ground, the default before the choice).
B=${B:-target/release/sim-measure}
for it in 1 2 4 8; do $B --halfspace-ground --joints impulse --iters $it --reps 5 --label "impulse_i$it"; done
for it in 1 2 4 8; do $B --halfspace-ground --joints multibody --iters $it --reps 3 --robots 1,16 --steps 600 --label "multibody_i$it"; done
$B --halfspace-ground --iters 2 --reps 5 --dt 0.002 --label "impulse_i2_dt2ms"
$B --halfspace-ground --iters 4 --reps 5 --dt 0.002 --label "impulse_i4_dt2ms"
$B --halfspace-ground --iters 1 --reps 5 --dt 0.002 --label "impulse_i1_dt2ms"
$B --halfspace-ground --joints multibody --iters 4 --reps 3 --robots 1 --steps 600 --dt 0.002 --label "multibody_i4_dt2ms"
$B --halfspace-ground --iters 2 --reps 5 --cuboid-ground --no-gyro --label "impulse_i2_cuboid_nogyro"
