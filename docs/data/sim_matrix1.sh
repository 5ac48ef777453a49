#!/bin/bash
# Reproduces docs/data/sim_measure_raw.jsonl with the current CLI: every line uses the halfspace ground except the "cuboid_ground" one.
B=${B:-target/release/sim-measure}
for it in 1 2 4 8; do $B --halfspace-ground --joints impulse --iters $it --reps 5 --label "impulse_i$it"; done
for it in 1 2 4 8; do $B --halfspace-ground --joints multibody --iters $it --reps 3 --robots 1,16 --steps 600 --label "multibody_i$it"; done
$B --halfspace-ground --joints impulse --iters 4 --reps 5 --robots "" --separate 16,64 --cost-only --label "impulse_i4_separate"
$B --halfspace-ground --joints impulse --iters 2 --reps 5 --robots "" --separate 16,64 --cost-only --label "impulse_i2_separate"
for it in 2 4; do
  $B --halfspace-ground --iters $it --reps 5 --no-clustering --label "i${it}_no_clustering"
  $B --halfspace-ground --iters $it --reps 5 --no-recycling --label "i${it}_no_recycling"
  $B --halfspace-ground --iters $it --reps 5 --coulomb --label "i${it}_coulomb"
  $B --halfspace-ground --iters $it --reps 5 --ccd --label "i${it}_ccd"
  $B --halfspace-ground --iters $it --reps 5 --no-gyro --label "i${it}_no_gyro"
  $B --iters $it --reps 5 --label "i${it}_cuboid_ground"
  $B --halfspace-ground --iters $it --reps 5 --no-merge --label "i${it}_no_merge"
  $B --halfspace-ground --iters $it --reps 5 --stab-iters 0 --label "i${it}_stab0"
  $B --halfspace-ground --iters $it --reps 5 --warmstart-joints --label "i${it}_warmstart_joints"
  $B --halfspace-ground --iters $it --reps 5 --armature 0 --label "i${it}_armature0"
  $B --halfspace-ground --iters $it --reps 5 --dt 0.002 --label "i${it}_dt2ms"
done
$B --halfspace-ground --joints multibody --iters 4 --reps 3 --robots 1 --steps 600 --dt 0.002 --label "multibody_i4_dt2ms"
