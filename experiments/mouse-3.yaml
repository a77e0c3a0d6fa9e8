# yaml-language-server: $schema=./schema.json
# Mouse task, three demonstrations: learn start → file → bin and reproduce it for new positions.
name: mouse-3
description: Mouse task with 3 demos; reproduction for a new start, file and bin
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
        bin: [0.85, 0.8]
      reach_tolerance: 0.02
  figures:
    kind: figures
    inputs:
      constraints: constraints/constraints
      model: gmm/model
      regression: gmr/regression
      trajectory: reproduction/trajectory
