# The roll-over search with 4 particles x 3 iterations, for the Slurm tests: each iteration's 4 simulations run
# as one job array; the lock file must equal a local run's.
name: slurm-pso-4x3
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
      particles: 4
      iterations: 3
      span: 0.5
