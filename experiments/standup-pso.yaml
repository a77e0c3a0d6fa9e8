# yaml-language-server: $schema=./schema.json
# The report's other whole-body example: getting up from lying on the back, scored by the head's height (`standup`:
# the head's height at the end, 0 when the torso ends tilted more than 60 degrees, i.e. fallen). The demo
# (`lfd generate standup --demos 1 --seed 1`: sit up, draw the feet in, squat, stand) is reduced by PCA to control points, which PSO
# moves; every particle's motion is played on the simulated Nao. 12 particles x 10 iterations (120 simulations);
# the best motion replayed in 8 perturbed worlds. Success: the head at 0.4 m or higher (standing: 0.46 m).
name: standup-pso
description: Stand-up control points optimized by PSO with simulated fitness (head height, 0 when fallen), 12 particles x 10 iterations
seed: 1
stages:
  robot:
    kind: load_robot
    params: { file: robots/nao.urdf }
  demos:
    kind: load_demos
    params: { files: data/standup/*.csv }
  pca:
    kind: pca
    inputs: { demos: demos/demos }
    params: { components: 0.95 }
  points:
    kind: control_points
    inputs: { basis: pca/basis, latent: pca/latent, demos: demos/demos, robot: robot/robot }
  replay_demo:
    kind: simulate
    inputs: { demos: demos/demos }
    params: { robot: robots/nao.urdf, initial: back }
  pso:
    kind: pso
    inputs: { start: points/points }
    params:
      fitness: { sim: standup, robot: robots/nao.urdf, initial: back }
      goal: maximize
      particles: 12
      iterations: 10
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
      robustness: { score: standup, success: 0.4, worlds: 8 }
