# yaml-language-server: $schema=./schema.json
# Obstacle avoidance: pass over an obstacle to reach a goal, learned from demos over obstacles of three heights,
# reproduced for a new height and tilt.
name: obstacle
description: 2-D obstacle avoidance; demos over heights 0.2, 0.3, 0.4; reproduction for height 0.35 tilted by 0.2 rad
seed: 11
params:
  samples: 200
stages:
  demos:
    kind: load_demos
    params: { files: "data/obstacle-h*/*.csv" }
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
    params: { components: [4, 6, 8], select: held_out }
  gmr:
    kind: gmr
    inputs: { model: gmm/model }
    params: { samples: "${params.samples}" }
  reproduction:
    kind: reproduce
    inputs: { regression: gmr/regression }
    params:
      start: [0.0, 0.0]
      objects:
        # The top of a bar of height 0.35 at x = 0.5, tilted by 0.2 rad: (0.5 - 0.35 sin 0.2, 0.35 cos 0.2).
        obstacle: [0.4305, 0.3430]
        goal: [1.0, 0.0]
      # Measured, not enforced: the clearance from the bar (`clearance.obstacle` in the metrics).
      obstacles: { obstacle: { bar_to: [0.5, 0.0], width: 0.03 } }
  smoothed:
    kind: smooth
    inputs: { trajectory: reproduction/trajectory }
    # The bar from its top to its foot, 0.03 wide: every step stays 0.01 (the default clearance) from its edge.
    params: { obstacles: { obstacle: { bar_to: [0.5, 0.0], width: 0.03 } } }
  figures:
    kind: figures
    # The obstacle is a bar standing at x = 0.5; each object is its top.
    params: { shapes: { obstacle: { bar_to: [0.5, 0.0] } } }
    inputs:
      constraints: constraints/constraints
      model: gmm/model
      regression: gmr/regression
      trajectory: reproduction/trajectory
  smoothed_figures:
    kind: figures
    params: { shapes: { obstacle: { bar_to: [0.5, 0.0] } } }
    inputs:
      constraints: constraints/constraints
      model: gmm/model
      regression: gmr/regression
      trajectory: smoothed/trajectory
