# yaml-language-server: $schema=./schema.json
# The report's experiment (ch. 3.3): the roll-over demo's control points optimized by particle swarm, each
# particle's motion played on the simulated Nao lying on its back and scored by how far it rolled (`rollover`:
# 0 on the back, 1/2 on a side, 1 on the front). 3 particles x 10 iterations: the report's 30 simulations.
name: rollover-pso
description: Roll-over control points optimized by PSO with simulated fitness, 3 particles x 10 iterations (the report's 30 simulations)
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
      particles: 3
      iterations: 10
      span: 0.5
  optimized:
    kind: servo_trajectory
    inputs: { points: points/points, best: pso/result }
  replay:
    kind: simulate
    inputs: { trajectory: optimized/trajectory }
    params: { robot: robots/nao.urdf, initial: back }
