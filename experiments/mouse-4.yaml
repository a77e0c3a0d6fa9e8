# yaml-language-server: $schema=./schema.json
# Mouse task, four demonstrations: learn start → file → bin and reproduce it for new positions.
name: mouse-4
description: Mouse task with 4 demos; reproduction for a new start, file and bin
seed: 4
params:
  samples: 200
stages:
  demos:
    kind: load_demos
    params: { files: data/mouse-4/*.csv }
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
  # Leave one demo out: each demo in turn is held out, K = 8 is fit on the others and the held-out demo is
  # reproduced for its own start, file and bin; the report shows each demo's error.
  held_out:
    kind: gmm
    inputs: { constraints: constraints/constraints }
    params: { components: [8], select: reproduction }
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
