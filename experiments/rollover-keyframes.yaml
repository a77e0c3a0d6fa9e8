# yaml-language-server: $schema=./schema.json
# Is a roll-over within the simulated Nao's reach with the URDF's motor efforts? Not from the demo's principal
# subspace (rollover-pso-large), but a swarm over three keyframe postures of 14 joints and their durations finds
# one: `cargo run --release -p lfd-stages --example rollover_keyframes -- 24 25 3 experiments/data/rollover-keyframes/roll.csv`
# (600 simulations) wrote data/rollover-keyframes/roll.csv. Here it is played from lying on the back and re-scored in
# 8 perturbed worlds (friction +-20 %, motor gains +-20 %, link masses +-10 %). Success: rollover >= 0.9.
name: rollover-keyframes
description: A roll-over found by a keyframe search in simulation, played from the back and re-scored in 8 perturbed worlds
seed: 1
stages:
  demos:
    kind: load_demos
    params: { files: data/rollover-keyframes/roll.csv }
  replay:
    kind: simulate
    inputs: { demos: demos/demos }
    params:
      robot: robots/nao.urdf
      initial: back
      robustness: { score: rollover, success: 0.9, worlds: 8 }
