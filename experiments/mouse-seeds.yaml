# yaml-language-server: $schema=./schema.json
# The mouse task over demo seeds: does the reproduction reach start, file and bin for every draw of the demos,
# and how many demos and components does that take? (`lfd table experiments/mouse-seeds.yaml`)
# K is fixed at 8 or 16, or chosen from 4, 8, 12, 16 by leave-one-demo-out reproduction error.
name: mouse-seeds
description: Mouse task over 10 demo seeds, 3/5/10 demos, K = 8, 16, or chosen from 4-16 by held-out reproduction; reach for a new start, file and bin
seed: 0
params:
  samples: 200
stages:
  demos:
    kind: synth_demos
    params: { task: mouse, mouse: { demos: 3 } }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params: { samples: "${params.samples}", method: resample }
  constraints:
    kind: task_constraints
    inputs: { demos: aligned/demos }
    params: { objects: [file, bin] }
  gmm:
    kind: gmm
    inputs: { constraints: constraints/constraints }
    # With a list of candidates, K is chosen by how well left-out demos are reproduced (single K: plain fit).
    params: { components: 8, select: reproduction }
  gmr:
    kind: gmr
    inputs: { model: gmm/model }
    params: { samples: "${params.samples}" }
  reproduction:
    kind: reproduce
    inputs: { regression: gmr/regression }
    params:
      start: [0.15, 0.3]
      objects:
        file: [0.5, 0.5]
        bin: [0.85, 0.8]
  figures:
    kind: figures
    inputs:
      constraints: constraints/constraints
      model: gmm/model
      regression: gmr/regression
      trajectory: reproduction/trajectory
matrix:
  seed: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
  demos.mouse.demos: [3, 5, 10]
  gmm.components: [8, 16, [4, 8, 12, 16]]
