# yaml-language-server: $schema=./schema.json
# The Nao's right arm (report, ch. 2.4-2.6): from rest, reach an object from above, hold it, carry it to a goal.
# Six kinesthetic-like demos (joint angles and the hand pose from forward kinematics), reproduced for a new
# object pose and goal, smoothed by a QP and mapped to the arm's five joints by QP inverse kinematics.
name: nao-reach
description: Nao right arm, object then goal, new object pose and goal; K = 2 and K = 3 side by side
seed: 5
params:
  samples: 150
matrix:
  gmm.components: [2, 3]
stages:
  robot:
    kind: load_robot
    params: { file: robots/nao.urdf }
  demos:
    kind: load_demos
    params: { files: data/nao-reach/*.csv }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params: { samples: "${params.samples}", method: resample }
  constraints:
    kind: task_constraints
    inputs: { demos: aligned/demos }
    params: { objects: [object, goal] }
  gmm:
    kind: gmm
    inputs: { constraints: constraints/constraints }
    params: { components: 3 }
  gmr:
    kind: gmr
    inputs: { model: gmm/model }
    params: { samples: "${params.samples}" }
  reproduction:
    kind: reproduce
    inputs: { regression: gmr/regression }
    params:
      # Where the rest posture puts the hand (forward kinematics of 1.4, -0.2, 1.2, 0.5, 0 rad).
      start: [0.1017, -0.1345, -0.0786]
      objects:
        # Turned by 0.3 rad about z: [cos 0.15, 0, 0, sin 0.15].
        object: { position: [0.175, -0.10, 0.03], quaternion: [0.98877, 0.0, 0.0, 0.14944] }
        goal: [0.155, -0.20, 0.08]
  smoothed:
    kind: smooth
    inputs: { trajectory: reproduction/trajectory }
    params: { max_speed: 0.4 }
  joints:
    kind: ik
    inputs: { robot: robot/robot, trajectory: smoothed/trajectory }
    params:
      base: torso
      tip: r_gripper
      locked: { RHand: 0.0 }
      initial: { RShoulderPitch: 1.4, RShoulderRoll: -0.2, RElbowYaw: 1.2, RElbowRoll: 0.5, RWristYaw: 0.0 }
      posture: { RShoulderPitch: 1.0, RShoulderRoll: -0.3, RElbowYaw: 1.2, RElbowRoll: 0.8, RWristYaw: 0.0 }
  # The 2007 method's joint-space half: the demos' joint angles learned over time, combined with the task-space
  # trajectory in `ik` (each weighted by its inverse covariance), so the arm uses its redundancy as demonstrated.
  joint_constraints:
    kind: joint_constraints
    inputs: { demos: aligned/demos }
  joint_gmm:
    kind: gmm
    inputs: { constraints: joint_constraints/constraints }
    params: { components: 3 }
  joint_gmr:
    kind: gmr
    inputs: { model: joint_gmm/model }
    params: { samples: "${params.samples}" }
  joints_2007:
    kind: ik
    inputs: { robot: robot/robot, trajectory: smoothed/trajectory, joint_regression: joint_gmr/regression }
    params:
      base: torso
      tip: r_gripper
      locked: { RHand: 0.0 }
      initial: { RShoulderPitch: 1.4, RShoulderRoll: -0.2, RElbowYaw: 1.2, RElbowRoll: 0.5, RWristYaw: 0.0 }
      posture: { RShoulderPitch: 1.0, RShoulderRoll: -0.3, RElbowYaw: 1.2, RElbowRoll: 0.8, RWristYaw: 0.0 }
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
