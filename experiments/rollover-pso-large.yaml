# yaml-language-server: $schema=./schema.json
# Beyond the report's 30 simulations: the same search with 12 particles x 25 iterations (300 simulations) in a
# wider box (span 1.0), and the best motion replayed in 8 perturbed worlds (friction +-20 %, motor gains +-20 %,
# link masses +-10 %) to see whether it rolls over only in the one exact world. Success: rollover >= 0.9.
name: rollover-pso-large
description: Roll-over control points optimized by PSO with simulated fitness, 12 particles x 25 iterations, the best motion re-scored in 8 perturbed worlds
seed: 1
stages:
  robot:
    kind: load_robot
    params: { file: robots/nao.urdf }
  demos:
    kind: load_demos
    params: { files: data/rollover/*.csv }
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
  optimized:
    kind: servo_trajectory
    inputs: { points: points/points, best: pso/result }
  replay:
    kind: simulate
    inputs: { trajectory: optimized/trajectory }
    params:
      robot: robots/nao.urdf
      initial: back
      robustness: { score: rollover, success: 0.9, worlds: 8 }
