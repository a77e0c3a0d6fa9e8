# yaml-language-server: $schema=./schema.json
# The Nao's right arm over an obstacle (report, ch. 2.6): demos over boxes 5, 8, 12 and 15 cm high, two each,
# reproduced for a 10 cm box; the executed joint-space path must clear the box all along and reach the goal.
name: nao-obstacle
description: Nao right arm over a box; trained on heights 5, 8, 12, 15 cm, reproduced for 10 cm
seed: 7
params:
  samples: 150
stages:
  robot:
    kind: load_robot
    params: { file: robots/nao.urdf }
  demos:
    kind: load_demos
    params: { files: "data/nao-obstacle-h*/*.csv" }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params: { samples: "${params.samples}", method: resample }
  constraints:
    kind: task_constraints
    inputs: { demos: aligned/demos }
    params: { objects: [obstacle, goal] }
  gmm:
    kind: gmm
    inputs: { constraints: constraints/constraints }
    params: { components: [3, 4, 5, 6], select: held_out }
  gmr:
    kind: gmr
    inputs: { model: gmm/model }
    params: { samples: "${params.samples}" }
  reproduction:
    kind: reproduce
    inputs: { regression: gmr/regression }
    params:
      start: [0.17, -0.03, 0.015]
      objects:
        # The centre of the top face of a 4 cm x 3 cm box, 10 cm high, on the table (z = 0).
        obstacle: [0.17, -0.10, 0.10]
        goal: [0.17, -0.18, 0.015]
  smoothed:
    kind: smooth
    inputs: { trajectory: reproduction/trajectory }
    params: { max_speed: 0.4, goal: [0.17, -0.18, 0.015] }
  joints:
    kind: ik
    inputs: { robot: robot/robot, trajectory: smoothed/trajectory }
    params:
      base: torso
      tip: r_gripper
      locked: { RHand: 0.0 }
      initial: { RShoulderPitch: 1.2, RShoulderRoll: -0.1, RElbowYaw: 1.2, RElbowRoll: 0.6, RWristYaw: 0.0 }
      posture: { RShoulderPitch: 1.0, RShoulderRoll: -0.3, RElbowYaw: 1.2, RElbowRoll: 0.8, RWristYaw: 0.0 }
      obstacles: { obstacle: { min: [0.15, -0.115, 0.0], max: [0.19, -0.085, 0.10] } }
  figures:
    kind: figures
    inputs:
      constraints: constraints/constraints
      model: gmm/model
      regression: gmr/regression
      trajectory: reproduction/trajectory
  arm_figures:
    kind: arm_figures
    inputs: { raw: reproduction/trajectory, smoothed: smoothed/trajectory, joints: joints/joints }
    params: { obstacles: { obstacle: { min: [0.15, -0.115, 0.0], max: [0.19, -0.085, 0.10] } } }
