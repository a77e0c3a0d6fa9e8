# yaml-language-server: $schema=./schema.json
# The report's proposed experiment, its starting point: a hand-set open-loop walk (the defaults of `gait`: 4 cm
# steps of 0.5 s, 1.5 cm lift, 1 cm sway, no hip roll compensation, hips at 0.18 m) played on the simulated Nao
# from standing for 10 s. `walk.distance` is how far the torso went forward, `walk.fell` whether it tipped more
# than 60 degrees; `walk_distance` is the distance less half the sideways drift, 0 after a fall.
name: walk-baseline
description: A hand-set open-loop walk on the simulated Nao, 10 s from standing
seed: 1
stages:
  robot:
    kind: load_robot
    params: { file: robots/nao.urdf }
  walk:
    kind: gait
    inputs: { robot: robot/robot }
  replay:
    kind: simulate
    inputs: { trajectory: walk/trajectory }
    params: { robot: robots/nao.urdf, initial: standing }
