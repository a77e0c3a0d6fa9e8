# yaml-language-server: $schema=./schema.json
# Behaviour learning, step one (report, ch. 3.1-3.2): a kinesthetic roll-over of the whole Nao from its back to
# its front (25 motors at 25 Hz), reduced by PCA to the components that keep 95 % of the variance, summarized
# by the control points where the latent trajectory turns, and rebuilt from them (monotone cubic in latent space,
# inverse PCA, the URDF's joint limits). The metrics say how far the rebuilt motion is from the demo, per joint.
name: rollover-pca
description: Nao roll-over (back to front), PCA keeping 95 % of the variance, control points, rebuilt servo trajectory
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
    params: { prominence: 0.05, min_separation_secs: 0.1 }
