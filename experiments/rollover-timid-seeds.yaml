# yaml-language-server: $schema=./schema.json
# rollover-timid for seeds 1 to 5: how often does the report's method (PCA, control points, PSO with simulated
# fitness, 12 particles x 25 iterations) find a roll-over from the timid demo (`lfd generate rollover-timid`:
# rollover-keyframes' roll with every joint's move cut to 70 %), and does the pick hold in 8 perturbed worlds?
# Five 300-simulation searches, about 15 minutes at -j 2: CI skips it (rollover-timid is its seed 2), and
# `lfd check experiments/rollover-timid-seeds.yaml` recomputes its lock. Success: rollover >= 0.9.
name: rollover-timid-seeds
description: rollover-timid over seeds 1 to 5, the most robust best of each search picked and re-scored in 8 perturbed worlds
seed: 1
stages:
  robot:
    kind: load_robot
    params: { file: robots/nao.urdf }
  demos:
    kind: load_demos
    params: { files: data/rollover-timid/*.csv }
  replay_demo:
    kind: simulate
    inputs: { demos: demos/demos }
    params: { robot: robots/nao.urdf, initial: back }
  pca:
    kind: pca
    inputs: { demos: demos/demos }
    params: { components: 0.95 }
  points:
    kind: control_points
    inputs: { basis: pca/basis, latent: pca/latent, demos: demos/demos, robot: robot/robot }
  pso:
    kind: pso
    inputs: { start: points/points }
    params:
      fitness: { sim: rollover, robot: robots/nao.urdf, initial: back }
      goal: maximize
      particles: 12
      iterations: 25
      span: 1.0
  pick:
    kind: pick
    inputs: { search: pso/result, start: points/points }
    params:
      robot: robots/nao.urdf
      candidates: 6
      robustness: { score: rollover, success: 0.9, worlds: 8 }
  optimized:
    kind: servo_trajectory
    inputs: { points: points/points, best: pick/result }
  replay:
    kind: simulate
    inputs: { trajectory: optimized/trajectory }
    params:
      robot: robots/nao.urdf
      initial: back
      robustness: { score: rollover, success: 0.9, worlds: 8 }
matrix:
  seed: [1, 2, 3, 4, 5]
