# yaml-language-server: $schema=./schema.json
# The report's method (PCA, control points, PSO with simulated fitness) from a demonstration that comes close to a
# roll-over: `lfd generate rollover-timid` writes rollover-keyframes' roll with every joint's move from its first
# posture cut to 70 %. Played as recorded it tips the robot partway toward its side (`replay_demo`). The search is
# rollover-pso-large's (12 particles x 25 iterations, 300 simulations, span 1.0); `pick` re-scores the particles'
# bests that reach 0.9 (the 6 best at most) in 8 perturbed worlds of its own seed and passes on the most robust,
# and `replay` checks that one in 8 other worlds (friction +-20 %, motor gains +-20 %, link masses +-10 %). Success: rollover >= 0.9.
# One search with one seed, the one of seeds 1 to 5 that rolls over: rollover-timid-seeds runs all five.
name: rollover-timid
description: Roll-over control points from a timid demo optimized by PSO with simulated fitness, 12 particles x 25 iterations, the most robust best picked and re-scored in 8 perturbed worlds
seed: 2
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
