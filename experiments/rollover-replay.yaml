# yaml-language-server: $schema=./schema.json
# The roll-over demonstration played on the simulated Nao (rapier3d), lying on its back: the report found that the
# recorded motion alone does not roll the robot over ("the Nao was unable to reproduce the task"). The demo as
# recorded, and as rebuilt from its control points (what `pso` starts from), both from the back.
name: rollover-replay
description: The roll-over demo and its control-point reconstruction played in simulation from lying on the back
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
  replay_demo:
    kind: simulate
    inputs: { demos: demos/demos }
    params: { robot: robots/nao.urdf, initial: back }
  replay_points:
    kind: simulate
    inputs: { trajectory: points/trajectory }
    params: { robot: robots/nao.urdf, initial: back }
  # The replayed demo as an MCAP log: every link's pose on /tf, for Foxglove's 3-D panel.
  log:
    kind: export_mcap
    inputs: { run: replay_demo/run }
