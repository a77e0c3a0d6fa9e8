# yaml-language-server: $schema=./schema.json
# The optimized walk of `walk-pso` (its best parameters, copied here; a test checks they are walk-pso's result)
# re-scored in 16 perturbed worlds: friction +-20 %, motor gains +-20 %, link masses +-10 %, and the ground
# sloped by 1 to 2 degrees toward a random direction. A world counts as a success when the walk covers 1 m in the
# 10 s without falling; the metrics give the spread of `walk_distance` (worst, quartiles, median, best).
name: walk-robust
description: The optimized walk on 16 perturbed worlds with a 1-2 degree slope; success rate and distance spread
seed: 7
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
  replay:
    kind: simulate
    inputs: { trajectory: walk/trajectory }
    params:
      robot: robots/nao.urdf
      initial: standing
      robustness: { score: walk_distance, success: 1.0, worlds: 16, slope_deg: 2.0 }
