# yaml-language-server: $schema=./schema.json
# The Nao's right arm, as in nao-reach, but the object is moved while the hand is on its way to it: the
# reproduction adapts from the step the object moves, and the smoothed, joint-space motion still reaches it.
name: nao-reach-moved
description: Nao right arm; the object is moved 2.9 cm at t = 0.8 s, on the way to it, and the arm still reaches it
seed: 5
params:
  samples: 150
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
        object:
          - { at_secs: 0.0, position: [0.175, -0.10, 0.03], quaternion: [0.98877, 0.0, 0.0, 0.14944] }
          - { at_secs: 0.8, position: [0.18, -0.08, 0.01], quaternion: [0.98877, 0.0, 0.0, 0.14944] }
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
