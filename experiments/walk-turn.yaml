# yaml-language-server: $schema=./schema.json
# Turning: the optimized walk of `walk-pso` (its best parameters, as in `walk-robust`) with a step turn of
# 0.1 rad: both feet yaw through HipYawPitch, which the legs share, so the torso turns over each planted foot.
# 10 s from standing, 40 steps of 0.25 s: 38 full turns and two half ones would add up to 3.9 rad if no foot
# slipped. `walk.heading` is how far the torso turned (rad, left positive).
name: walk-turn
description: The optimized walk turning 0.1 rad per step on the simulated Nao
seed: 1
stages:
  robot:
    kind: load_robot
    params: { file: robots/nao.urdf }
  walk:
    kind: gait
    inputs: { robot: robot/robot }
    params:
      step_length: 0.0771697324704498
      step_height: 0.016324968557979762
      step_period: 0.25
      hip_roll: 0.09272981334631256
      torso_offset: 0.014617281041793502
      sway: 0.01582505857292925
      step_turn: 0.1
  replay:
    kind: simulate
    inputs: { trajectory: walk/trajectory }
    params: { robot: robots/nao.urdf, initial: standing }
