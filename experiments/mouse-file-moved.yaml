# yaml-language-server: $schema=./schema.json
# Mouse task: the file is moved while the pointer is on its way to it, and the trajectory adapts.
name: mouse-file-moved
description: The file moves from (0.5, 0.5) to (0.45, 0.25) at t = 0.5 s, before it is reached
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
        file:
          - { at_secs: 0.0, position: [0.5, 0.5] }
          - { at_secs: 0.5, position: [0.45, 0.25] }
        bin: [0.85, 0.8]
      reach_tolerance: 0.02
  figures:
    kind: figures
    inputs:
      constraints: constraints/constraints
      model: gmm/model
      regression: gmr/regression
      trajectory: reproduction/trajectory
