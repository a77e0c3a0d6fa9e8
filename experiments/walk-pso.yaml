# yaml-language-server: $schema=./schema.json
# The report's proposed experiment (end of ch. 3): particle swarm over the walk parameters, fitness = distance
# walked in 10 s from standing (`walk_distance`: forward travel less half the sideways drift, 0 after a fall),
# starting from the hand-set gait of `walk-baseline` (the first particle). A small budget so that CI can check it:
# 6 particles x 8 iterations; `--set pso.params.particles=20 --set pso.params.iterations=30` for a larger one.
# The best walk is then rebuilt (`best`) and replayed, also in perturbed worlds.
name: walk-pso
description: PSO over step length, height and period, hip roll, torso offset and sway; fitness = distance walked in 10 s
seed: 1
stages:
  pso:
    kind: pso
    params:
      fitness:
        sim: walk_distance
        robot: robots/nao.urdf
        initial: standing
        walk:
          search: [step_length, step_height, step_period, hip_roll, torso_offset, sway]
      goal: maximize
      particles: 6
      iterations: 8
      # step_length, step_height, step_period, hip_roll, torso_offset, sway
      lower: [0.0, 0.005, 0.25, -0.1, -0.02, 0.0]
      upper: [0.08, 0.04, 0.8, 0.1, 0.03, 0.04]
  robot:
    kind: load_robot
    params: { file: robots/nao.urdf }
  best:
    kind: gait
    inputs: { robot: robot/robot, best: pso/result }
    params: { from_pso: [step_length, step_height, step_period, hip_roll, torso_offset, sway] }
  replay:
    kind: simulate
    inputs: { trajectory: best/trajectory }
    params:
      robot: robots/nao.urdf
      initial: standing
      # The optimized walk in 8 perturbed worlds (friction +-20 %, motor gains +-20 %, link masses +-10 %):
      # a success covers 1 m in the 10 s without falling.
      robustness: { score: walk_distance, success: 1.0, worlds: 8 }
