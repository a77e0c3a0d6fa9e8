# yaml-language-server: $schema=./schema.json
# Mouse task: the bin is moved at the very last step; the end of the trajectory jumps to follow it.
name: mouse-bin-moved
description: The bin moves from (0.85, 0.8) to (0.8, 0.45) near the end of the motion
seed: 3
params:
  samples: 200
stages:
  demos:
    kind: load_demos
    params: { files: data/mouse-3/*.csv }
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
    params: { components: 8 }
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
        bin:
          - { at_secs: 0.0, position: [0.85, 0.8] }
          - { at_secs: 2.2, position: [0.8, 0.45] }
  figures:
    kind: figures
    inputs:
      constraints: constraints/constraints
      model: gmm/model
      regression: gmr/regression
      trajectory: reproduction/trajectory
