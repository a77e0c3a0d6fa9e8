# yaml-language-server: $schema=./schema.json
# The Nao experiments over ten draws of their demonstrations: do nao-reach and nao-obstacle hold beyond the
# shipped demos? Each seed regenerates the demos (6 reaches; 2 passes over each of 5, 8, 12 and 15 cm), and the
# whole chain runs: reproduce -> smooth -> ik. (`lfd table experiments/nao-seeds.yaml`)
name: nao-seeds
description: nao-reach (K = 3, or K chosen by held-out reproduction) and nao-obstacle over 10 demo seeds; executed reach, clearance, joint limits
seed: 0
params:
  samples: 150
matrix:
  seed: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
  # K = 3 as in nao-reach, or chosen from 3-8 by leave-one-demo-out reproduction error (the obstacle branch is shared).
  reach_gmm.components: [3, [3, 4, 5, 6, 8]]
stages:
  robot:
    kind: load_robot
    params: { file: robots/nao.urdf }
  reach_demos:
    kind: synth_demos
    inputs: { robot: robot/robot }
    params: { task: nao_reach }
  reach_aligned:
    kind: align
    inputs: { demos: reach_demos/demos }
    params: { samples: "${params.samples}", method: resample }
  reach_constraints:
    kind: task_constraints
    inputs: { demos: reach_aligned/demos }
    params: { objects: [object, goal] }
  reach_gmm:
    kind: gmm
    inputs: { constraints: reach_constraints/constraints }
    params: { components: 3, select: reproduction }
  reach_gmr:
    kind: gmr
    inputs: { model: reach_gmm/model }
    params: { samples: "${params.samples}" }
  reach_reproduction:
    kind: reproduce
    inputs: { regression: reach_gmr/regression }
    params:
      start: [0.1017, -0.1345, -0.0786]
      objects:
        object: { position: [0.175, -0.10, 0.03], quaternion: [0.98877, 0.0, 0.0, 0.14944] }
        goal: [0.155, -0.20, 0.08]
  reach_smoothed:
    kind: smooth
    inputs: { trajectory: reach_reproduction/trajectory }
    params: { max_speed: 0.4 }
  reach_joints:
    kind: ik
    inputs: { robot: robot/robot, trajectory: reach_smoothed/trajectory }
    params:
      base: torso
      tip: r_gripper
      locked: { RHand: 0.0 }
      initial: { RShoulderPitch: 1.4, RShoulderRoll: -0.2, RElbowYaw: 1.2, RElbowRoll: 0.5, RWristYaw: 0.0 }
      posture: { RShoulderPitch: 1.0, RShoulderRoll: -0.3, RElbowYaw: 1.2, RElbowRoll: 0.8, RWristYaw: 0.0 }
  obstacle_demos:
    kind: synth_demos
    inputs: { robot: robot/robot }
    params: { task: nao_obstacle, nao_obstacle: { demos: 2, heights: [0.05, 0.08, 0.12, 0.15] } }
  obstacle_aligned:
    kind: align
    inputs: { demos: obstacle_demos/demos }
    params: { samples: "${params.samples}", method: resample }
  obstacle_constraints:
    kind: task_constraints
    inputs: { demos: obstacle_aligned/demos }
    params: { objects: [obstacle, goal] }
  obstacle_gmm:
    kind: gmm
    inputs: { constraints: obstacle_constraints/constraints }
    params: { components: [3, 4, 5, 6], select: held_out }
  obstacle_gmr:
    kind: gmr
    inputs: { model: obstacle_gmm/model }
    params: { samples: "${params.samples}" }
  obstacle_reproduction:
    kind: reproduce
    inputs: { regression: obstacle_gmr/regression }
    params:
      start: [0.17, -0.03, 0.015]
      objects:
        obstacle: [0.17, -0.10, 0.10]
        goal: [0.17, -0.18, 0.015]
  obstacle_smoothed:
    kind: smooth
    inputs: { trajectory: obstacle_reproduction/trajectory }
    params: { max_speed: 0.4, goal: [0.17, -0.18, 0.015] }
  obstacle_joints:
    kind: ik
    inputs: { robot: robot/robot, trajectory: obstacle_smoothed/trajectory }
    params:
      base: torso
      tip: r_gripper
      locked: { RHand: 0.0 }
      initial: { RShoulderPitch: 1.2, RShoulderRoll: -0.1, RElbowYaw: 1.2, RElbowRoll: 0.6, RWristYaw: 0.0 }
      posture: { RShoulderPitch: 1.0, RShoulderRoll: -0.3, RElbowYaw: 1.2, RElbowRoll: 0.8, RWristYaw: 0.0 }
      obstacles: { obstacle: { min: [0.15, -0.115, 0.0], max: [0.19, -0.085, 0.10] } }
