# yaml-language-server: $schema=./schema.json
# How often does a keyframe search find a roll-over, and one that survives perturbed worlds? rollover-keyframes is
# one search with one seed; this is the same search (three keyframe postures of 14 joints and the moves'
# durations, fitness = rollover) with a fifth of its budget, 24 particles x 5 iterations (120 simulations), for
# seeds 1 to 5. Of each search the most robust of its 6 best particles' bests is picked (`pick`), rebuilt and
# replayed in 8 perturbed worlds (friction +-20 %, motor gains +-20 %, link masses +-10 %) drawn from its seed. Success: rollover >= 0.9. (`lfd table
# experiments/rollover-keyframes-seeds.yaml`)
name: rollover-keyframes-seeds
description: The keyframe roll-over search over 5 seeds with 120 simulations each; the most robust of each search's best particles picked and re-scored in 8 perturbed worlds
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
      iterations: 5
  # The search's best often holds only in the world it was scored in: the 6 best particles' bests are re-scored
  # in 8 perturbed worlds of this stage's own seed, and the one that succeeds in the most goes on. The replay
  # below scores the pick on worlds of another seed, which it was not chosen on.
  pick:
    kind: pick
    inputs: { search: pso/result }
    params:
      robot: robots/nao.urdf
      candidates: 6
      robustness: { score: rollover, success: 0.9, worlds: 8 }
  roll:
    kind: keyframes
    inputs: { robot: robot/robot, best: pick/result }
  replay:
    kind: simulate
    inputs: { trajectory: roll/trajectory }
    params:
      robot: robots/nao.urdf
      initial: back
      robustness: { score: rollover, success: 0.9, worlds: 8 }
matrix:
  seed: [1, 2, 3, 4, 5]
