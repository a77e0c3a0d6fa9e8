# yaml-language-server: $schema=./schema.json
# Is a roll-over within the simulated Nao's reach with the URDF's motor efforts? Not from the demo's principal
# subspace (rollover-pso-large), so this swarm searches three keyframe postures of 14 joints (head yaw, shoulders,
# elbows, hips, knees) and the three moves' durations, not held to any demonstration: the robot starts lying on its
# back in the roll-over demo's first posture, moves into each keyframe by a minimum-jerk submovement and holds the
# last; fitness = rollover. 24 particles x 25 iterations (600 simulations). The best motion is then rebuilt
# (`roll`, from the search's own settings) and replayed, also in 8 perturbed worlds (friction +-20 %, motor gains +-20 %, link masses +-10 %).
# Success: rollover >= 0.9.
name: rollover-keyframes
description: A roll-over searched by PSO over three keyframe postures of 14 joints and their durations, with simulated fitness, re-scored in 8 perturbed worlds
seed: 1
stages:
  robot:
    kind: load_robot
    params: { file: robots/nao.urdf }
  pso:
    kind: pso
    params:
      fitness:
        sim: rollover
        robot: robots/nao.urdf
        initial: back
        keyframes:
          # The roll-over demo's first posture: lying on the back, arms along the body.
          rest:
            LShoulderPitch: 1.4
            LShoulderRoll: 0.2
            LElbowYaw: -1.2
            LElbowRoll: -0.4
            LHand: 0.3
            RShoulderPitch: 1.4
            RShoulderRoll: -0.2
            RElbowYaw: 1.2
            RElbowRoll: 0.4
            RHand: 0.3
          joints:
            - HeadYaw
            - LShoulderPitch
            - LShoulderRoll
            - RShoulderPitch
            - RShoulderRoll
            - LElbowRoll
            - RElbowRoll
            - LHipYawPitch
            - LHipRoll
            - LHipPitch
            - LKneePitch
            - RHipRoll
            - RHipPitch
            - RKneePitch
          keys: 3
          durations: [0.2, 1.2]
      goal: maximize
      particles: 24
      iterations: 25
  roll:
    kind: keyframes
    inputs: { robot: robot/robot, best: pso/result }
  replay:
    kind: simulate
    inputs: { trajectory: roll/trajectory }
    params:
      robot: robots/nao.urdf
      initial: back
      robustness: { score: rollover, success: 0.9, worlds: 8 }
